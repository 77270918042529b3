"""Load a script of ``benchmarks/scripts`` as a module, for the tests of its functions."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parents[2] / "benchmarks" / "scripts"


def load_script(name: str) -> ModuleType:
    """``benchmarks/scripts/{name}.py`` executed as the module ``{name}_script`` (registered in
    ``sys.modules``, where a dataclass of the script looks its module up)."""
    spec = importlib.util.spec_from_file_location(f"{name}_script", SCRIPTS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
