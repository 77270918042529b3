"""Records that keep what they do not type: a reader and a writer for JSON objects whose
keys come back as read.

A keyed record has typed fields and two more: ``other`` (the keys it does not type, as
written) and ``keys`` (the order of the keys it was read from). :func:`keyed_from_json`
reads one, :func:`keyed_to_json` writes it, so that a file read and written again holds
the same keys, values and order; a field that an older file lacks gets its default and is
not written back, and a record built in code writes the fields it sets.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, fields
from typing import Any, Self, TypeVar

from fslab.rundir.jsonio import JsonRecord, jsonable, record_from_json

__all__ = ["KeyedRecord", "as_tuple", "keyed_from_json", "keyed_to_json", "typed_fields"]

R = TypeVar("R")

_KEPT = ("other", "keys")  # the fields every keyed record has besides its typed ones


def typed_fields(cls: type) -> tuple[str, ...]:
    """The typed fields of a keyed record (all but ``other`` and ``keys``)."""
    return tuple(f.name for f in fields(cls) if f.name not in _KEPT)


def keyed_from_json(cls: type[R], data: object, where: str,
                    nested: Mapping[str, Callable[[Any], Any]] | None = None) -> R:
    """A keyed record (typed fields, ``other``, ``keys``) from its JSON object.

    The typed fields are read as :func:`~fslab.rundir.jsonio.record_from_json` reads them;
    every other key goes, as written, into ``other``; ``keys`` remembers their order.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    typed = typed_fields(cls)
    other = {str(k): v for k, v in data.items() if k not in typed}
    record = record_from_json(cls, {k: v for k, v in data.items() if k in typed}, where, nested)
    return dataclasses.replace(record, other=other,  # type: ignore[type-var]
                               keys=tuple(str(k) for k in data))


def _default(f: Any) -> Any:
    return f.default_factory() if f.default is MISSING else f.default


def keyed_to_json(record: Any, values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A keyed record's JSON object: its keys in the order read, then the typed fields it was
    not read with that differ from their defaults; ``values`` overrides a typed field's JSON
    form."""
    typed = typed_fields(type(record))
    own = {n: getattr(record, n) for n in typed}
    changed = [f.name for f in fields(record) if f.name in own and f.name not in record.keys
               and getattr(record, f.name) != _default(f)]
    own.update(values or {})
    order = list(record.keys) + changed
    order += [k for k in record.other if k not in order]
    out = {k: (own[k] if k in own else record.other[k]) for k in order}
    return jsonable(out)


def as_tuple(value: Iterable[Any]) -> tuple[Any, ...]:
    """A JSON list as a tuple (a nested reader)."""
    return tuple(value)


class KeyedRecord(JsonRecord):
    """A keyed record's one reader and one writer: :func:`keyed_from_json` and
    :func:`keyed_to_json` (``_json_values()``: the JSON form of its fields that are
    records)."""

    @classmethod
    def from_json(cls, data: object) -> Self:
        """Read the record :meth:`to_json` wrote (or the mapping its writer assembled)."""
        return keyed_from_json(cls, data, cls._json_where or cls.__name__, cls._json_nested())

    def _json_values(self) -> Mapping[str, Any]:
        return {}

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self, self._json_values())
