"""JSON files of a run directory (manifest, results): one writer and one reader."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, fields
from pathlib import Path
from typing import Any, ClassVar, Self, TypeVar, cast

import numpy as np

__all__ = ["JsonRecord", "fields_dict", "jsonable", "number", "numbers_record", "read_json",
           "record_from_json", "write_json"]

R = TypeVar("R")


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays as Python values, paths as strings and
    NaN or infinities as ``None`` (JSON has no NaN), recursively."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: Path, data: Mapping[str, Any]) -> Path:
    """Write ``data`` (made :func:`jsonable`) as indented JSON."""
    path.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
    return path


def read_json(path: Path, what: str) -> dict[str, Any]:
    """A JSON object from ``path``.

    Raises
    ------
    ValueError
        ``"no WHAT PATH"``, ``"PATH: not a readable JSON file (...)"`` or
        ``"PATH: expected a JSON object"``.
    """
    if not path.is_file():
        raise ValueError(f"no {what} {path}")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable JSON file ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def number(table: Mapping[str, Any], name: str) -> float | None:
    """``table[name]`` as a float when it is a number (not a bool), else ``None``."""
    value = table.get(name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value)


def numbers_record(cls: type[R], data: Mapping[str, Any]) -> R:
    """A dataclass of numbers from JSON: ``None`` (JSON's NaN) as NaN, other keys ignored."""
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    values: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in data.items()
                              if k in names}
    return cls(**values)


def fields_dict(record: Any) -> dict[str, Any]:
    """A dataclass's fields by name (its JSON form before :func:`jsonable`)."""
    return {f.name: getattr(record, f.name) for f in fields(record)}


def record_from_json(cls: type[R], data: object, where: str,
                     nested: Mapping[str, Callable[[Any], Any]] | None = None) -> R:
    """A frozen dataclass from its JSON object: the one reader behind every record's ``from_json``.

    A field missing from ``data`` gets its default (the value a file written before the
    field existed stands for); a ``null`` is NaN for a ``float`` field (JSON has no NaN)
    and ``None`` for an optional one; ``nested`` converts the fields that are records
    themselves. Keys the record does not have are ignored: a newer fslab's additions.

    Raises
    ------
    ValueError
        One line naming ``where`` and the field: not a JSON object, or a field without a
        default missing.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    values: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        if f.name not in data:
            if f.default is MISSING and f.default_factory is MISSING:
                raise ValueError(f"{where}: missing {f.name!r}")
            continue
        value = data[f.name]
        if nested is not None and f.name in nested and value is not None:
            value = nested[f.name](value)
        elif value is None and str(f.type).startswith("float") and "None" not in str(f.type):
            value = math.nan
        values[f.name] = value
    return cls(**values)


class JsonRecord:
    """A frozen dataclass that is one JSON object: its one reader and one writer.

    ``from_json`` reads it with :func:`record_from_json` (``_json_where`` names it in a
    message, ``_json_nested()`` reads its fields that are records); ``to_json`` writes its
    fields, nested records as objects, tuples as lists, NaN as ``None``.
    """

    _json_where: ClassVar[str] = ""

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {}

    @classmethod
    def from_json(cls, data: object) -> Self:
        """Read the record :meth:`to_json` wrote.

        Raises
        ------
        ValueError
            One line: not a JSON object, or a field without a default missing.
        """
        return record_from_json(cls, data, cls._json_where or cls.__name__, cls._json_nested())

    def to_json(self) -> dict[str, Any]:
        """The JSON object (NaN as ``None``)."""
        return cast(dict[str, Any], jsonable(asdict(cast(Any, self))))
