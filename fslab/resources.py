"""Files shipped inside the package (scenes, sweep specs, thresholds), read with importlib.

The package is installed as files on disk (pip never zips it), so a shipped
file is handed to readers as a :class:`~pathlib.Path`: scene files may name
height maps or meshes relative to themselves.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["package_folder", "resolve_shipped", "shipped_file", "shipped_names"]


def package_folder(package: str, subfolder: str = "") -> Path:
    """The folder of ``package`` (a dotted name) on disk, or one of its data subfolders.

    Raises
    ------
    ValueError
        If the package is not installed as files.
    """
    folder = resources.files(package)
    if not isinstance(folder, Path):
        raise ValueError(f"{package} is not installed as files on disk; reinstall fslab "
                         "with pip")
    return folder / subfolder if subfolder else folder


def shipped_names(package: str, subfolder: str = "") -> list[str]:
    """Stems of the ``*.toml`` files shipped in ``package`` (``subfolder``), sorted."""
    return sorted(p.stem for p in package_folder(package, subfolder).glob("*.toml"))


def shipped_file(package: str, name: str, *, what: str, subfolder: str = "") -> Path:
    """The shipped ``NAME.toml`` (``name`` with or without the suffix).

    Raises
    ------
    ValueError
        ``"no shipped WHAT 'NAME'; shipped: ..."``.
    """
    path = package_folder(package, subfolder) / f"{name.removesuffix('.toml')}.toml"
    if not path.is_file():
        raise ValueError(f"no shipped {what} {name!r}; shipped: "
                         f"{', '.join(shipped_names(package, subfolder))}")
    return path


def resolve_shipped(arg: str | Path, package: str, *, what: str, subfolder: str = "") -> Path:
    """A file named on the command line: an existing path, else a shipped name.

    Raises
    ------
    ValueError
        ``"WHAT 'ARG' not found (a path, or a shipped WHAT: ...)"``.
    """
    path = Path(arg)
    if path.is_file():
        return path
    names = shipped_names(package, subfolder)
    if path.parent == Path(".") and path.name.removesuffix(".toml") in names:
        return shipped_file(package, path.name, what=what, subfolder=subfolder)
    raise ValueError(f"{what} {str(arg)!r} not found (a path, or a shipped {what}: "
                     f"{', '.join(names)})")
