"""Start-up: ``--help`` and the public packages import nothing heavy; lazy names resolve.

A test of modules, not of time (timing on a shared machine is ``benchmarks/startup.py``'s
job): each check runs in a fresh interpreter and reads its ``sys.modules``.
"""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from fslab.cli.app import COMMANDS
from fslab.cli.bench_tools import TOOLS
from tests._namespace import ROOT

#: What a start-up must not pay for: the renderer, the numerics and imaging stacks, the
#: plotting and the parallel/array libraries. NumPy is listed too: even it is not needed
#: to print a help text or to bind the lazy public names.
HEAVY = ("mitsuba", "drjit", "numpy", "scipy", "matplotlib", "cv2", "skimage", "dask",
         "xarray", "openpiv", "trimesh", "PIL", "tifffile", "numba")

_PROBE = """
import contextlib, io, json, sys
{setup}
heavy = {heavy!r}
print(json.dumps(sorted({{m.partition(".")[0] for m in sys.modules}} & set(heavy))))
"""


def _heavy_after(setup: str) -> list[str]:
    code = _PROBE.format(setup=setup, heavy=HEAVY)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120)
    return json.loads(res.stdout.splitlines()[-1])


_HELP = """
from fslab.cli.app import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main({argv!r})
    except SystemExit as exc:
        assert exc.code == 0, exc.code
"""


@pytest.mark.parametrize("command", ["", *COMMANDS, *(f"bench {tool}" for tool in TOOLS)])
def test_help_imports_no_heavy_module(command: str) -> None:
    argv = [*command.split(), "--help"]
    assert _heavy_after(_HELP.format(argv=argv)) == [], f"fslab {' '.join(argv)}"


def test_importing_the_packages_imports_no_heavy_module() -> None:
    setup = ("import fslab, fslab.reconstruct, fslab.render, fslab.benchmarks, fslab.cli, "
             "fslab.choices\nfslab.__version__")
    assert _heavy_after(setup) == []


def _stub(package: str) -> tuple[dict[str, str], list[str]]:
    """The stub's name -> submodule map and its ``__all__``."""
    path = ROOT / package / "__init__.pyi"
    tree = ast.parse(path.read_text())
    names: dict[str, str] = {}
    listed: list[str] = []
    for node in tree.body:
        if isinstance(node, ast.ImportFrom):
            assert node.level == 1 and node.module, ast.unparse(node)
            names.update({a.name: node.module for a in node.names})
        elif isinstance(node, ast.Assign) and ast.unparse(node.targets[0]) == "__all__":
            listed = ast.literal_eval(node.value)
    return names, listed


@pytest.mark.parametrize("package", ["reconstruct", "render"])
def test_lazy_public_names_are_the_stubs_and_resolve(package: str) -> None:
    module = importlib.import_module(f"fslab.{package}")
    names, listed = _stub(package)
    assert sorted(listed) == sorted(names) == module.__all__ == sorted(dir(module))
    for name, submodule in names.items():
        source = importlib.import_module(f"fslab.{package}.{submodule}")
        assert getattr(module, name) is getattr(source, name), name
    with pytest.raises(AttributeError, match="no_such_name"):
        module.no_such_name  # noqa: B018


def test_a_function_named_as_its_module_stays_the_function() -> None:
    """``fslab.reconstruct.fcd`` is the function even once the module ``fcd`` is imported
    (the import machinery sets the package attribute to the module; the lazy loader keeps
    the function)."""
    import fslab.reconstruct as r

    for name in ("fcd", "flow", "piv"):
        importlib.import_module(f"fslab.reconstruct.{name}")
        assert callable(getattr(r, name)), f"fslab.reconstruct.{name} is the module"


def test_the_package_is_marked_typed() -> None:
    assert (Path(importlib.import_module("fslab").__file__).parent / "py.typed").is_file()
