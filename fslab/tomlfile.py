"""TOML input shared by scenes, sweep specs and benchmark thresholds.

Each file kind is read the same way: a missing file or a syntax error is one
line that names the kind of file and its path, and nothing else is touched.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

__all__ = ["parse_toml_value", "read_toml"]


def read_toml(path: str | Path, what: str) -> dict[str, Any]:
    """The parsed TOML file ``path``.

    Parameters
    ----------
    path : str or Path
    what : str
        The kind of file for the error message, e.g. ``"scene file"``.

    Raises
    ------
    ValueError
        ``"{what} 'PATH' not found"`` or ``"{what} 'PATH': invalid TOML: ..."``.
    """
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{what} {str(p)!r} not found")
    try:
        return tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what} {str(p)!r}: invalid TOML: {exc}") from None


def parse_toml_value(text: str) -> Any:
    """``text`` as a TOML value (``3``, ``[1, 2]``, ``"a"``), or ``text`` itself if it is not one.

    Used for ``FIELD=VALUE`` overrides on the command line, where a bare word
    is a string.
    """
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
