"""TOML input shared by scenes, sweep specs and benchmark thresholds.

Each file kind is read the same way: a missing file or a syntax error is one
line that names the kind of file and its path, and nothing else is touched.
Its sections are checked the same way too (:func:`build_section`): a value that
is not a table, or an unknown field, is one line naming the section.

Tables and arrays nest at most :data:`MAX_DEPTH` deep (the scenes, setups,
sweeps and thresholds fslab ships nest at most 5 levels). Deeper input is
one line too, not a ``RecursionError`` of the parser or of the code that walks
the values.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

__all__ = ["MAX_DEPTH", "build_section", "check_fields", "parse_toml_value", "read_toml",
           "table", "tuples"]

#: Deepest nesting of tables and arrays accepted (the files fslab ships need at most 5).
MAX_DEPTH = 32


def _depth(value: Any) -> int:
    """How deep tables and arrays nest in ``value`` (a scalar: 0), without recursion."""
    deepest = 0
    stack = [(value, 0)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, dict):
            children: Iterable[Any] = item.values()
        elif isinstance(item, list):
            children = item
        else:
            continue
        deepest = max(deepest, level + 1)
        if deepest > MAX_DEPTH:
            break
        stack.extend((c, level + 1) for c in children)
    return deepest


def _loads(text: str) -> dict[str, Any]:
    """``tomllib.loads``, refusing nesting deeper than :data:`MAX_DEPTH` in one line."""
    too_deep = f"tables or arrays nested more than {MAX_DEPTH} deep"
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise ValueError(too_deep) from None
    if _depth(data) > MAX_DEPTH:
        raise ValueError(too_deep)
    return data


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
    if p.is_dir():
        raise ValueError(f"{what} {str(p)!r} is a folder: name the TOML file in it")
    if not p.is_file():
        raise ValueError(f"{what} {str(p)!r} not found")
    try:
        return _loads(p.read_text(encoding="utf-8-sig"))  # a BOM is harmless
    except UnicodeDecodeError as exc:
        # TOML is UTF-8 by definition; a Latin-1 or UTF-16 file fails here
        head = exc.object[:2]
        seen = ("UTF-16 text (it starts with a byte-order mark)"
                if head in (b"\xff\xfe", b"\xfe\xff") else
                f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})")
        raise ValueError(f"{what} {str(p)!r}: {seen}: TOML files are UTF-8; save it as "
                         "UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{what} {str(p)!r}: invalid TOML: {exc}") from None
    except ValueError as exc:
        raise ValueError(f"{what} {str(p)!r}: {exc}") from None


def parse_toml_value(text: str) -> Any:
    """``text`` as a TOML value (``3``, ``[1, 2]``, ``"a"``), or ``text`` itself if it is not one.

    Used for ``FIELD=VALUE`` overrides on the command line, where a bare word
    is a string.

    Raises
    ------
    ValueError
        ``"value '[[[...': tables or arrays nested more than 32 deep"``.
    """
    try:
        return _loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
    except ValueError as exc:
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise ValueError(f"value {shown!r}: {exc}") from None


def tuples(value: Any) -> Any:
    """TOML arrays (lists) as tuples, recursively: the frozen settings hold tuples."""
    return tuple(tuples(v) for v in value) if isinstance(value, list) else value


def table(section: str, value: object) -> Mapping[str, Any]:
    """``value`` if it is a TOML table; else ``ValueError`` ``"[SECTION] must be a table, ..."``."""
    if not isinstance(value, Mapping):
        raise ValueError(f"[{section}] must be a table, got {type(value).__name__}")
    return value


def check_fields(section: str, data: Mapping[str, Any], allowed: Iterable[str]) -> None:
    """Refuse a field of ``data`` not in ``allowed``.

    Raises
    ------
    ValueError
        ``"SECTION.FIELD: unknown field; allowed: ..."``.
    """
    names = set(allowed)
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{section}.{unknown[0]}: unknown field; allowed: "
                         f"{', '.join(sorted(names))}")


def build_section(cls: type, section: str, data: object) -> Any:
    """The frozen settings dataclass ``cls`` built from the table ``data`` of ``[section]``.

    Raises
    ------
    ValueError
        One line: not a table, an unknown field, or the dataclass's own check.
    """
    t = table(section, data)
    check_fields(section, t, (f.name for f in dataclasses.fields(cls) if f.init))
    try:
        return cls(**{k: tuples(v) for k, v in t.items()})
    except TypeError as exc:
        raise ValueError(f"[{section}]: {exc}") from None
