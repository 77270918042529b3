"""Build the ``fslab`` namespace as a tree of symbolic links, for tools that read sources.

The source folders render/, reconstruct/, benchmarks/ and scenes/ are the
subpackages fslab.render, fslab.reconstruct, fslab.benchmarks and
fslab.scenes (``[tool.setuptools.package-dir]`` in pyproject.toml). Python
finds them through the installed package; a static type checker reads
folders and cannot. This script mirrors the mapping as links under
``build/namespace/`` (default), so that ``mypy`` sees every module under its
one importable name. It is rebuilt on every ``make lint``.

Usage: ``python scripts/link_tree.py [OUT]``; prints the folder it wrote.
"""

from __future__ import annotations

import shutil
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def build(out: Path) -> Path:
    """Write the link tree under ``out`` (replacing it) and return it."""
    mapping = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-dir"]
    if out.exists():
        shutil.rmtree(out)
    for package, folder in sorted(mapping.items(), key=lambda kv: kv[0].count(".")):
        target = out.joinpath(*package.split("."))
        if package.count(".") == 0:
            target.mkdir(parents=True)
            for entry in (ROOT / folder).iterdir():
                if entry.name != "__pycache__":
                    (target / entry.name).symlink_to(entry)
        else:
            target.symlink_to(ROOT / folder, target_is_directory=True)
    return out


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "build" / "namespace"))
