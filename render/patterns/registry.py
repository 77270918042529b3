"""The pattern kinds of scene files: :data:`PATTERN_KINDS` and :func:`pattern_from_config`."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeAlias

from fslab.render.patterns.calibration import CalibrationTarget
from fslab.render.patterns.checkerboard import Checkerboard
from fslab.render.patterns.random_dots import RandomDots

__all__ = ["PATTERN_KINDS", "Pattern", "pattern_from_config"]

Pattern: TypeAlias = RandomDots | Checkerboard | CalibrationTarget

#: Pattern kind -> class.
PATTERN_KINDS: dict[str, type[Pattern]] = {
    cls.kind: cls for cls in (RandomDots, Checkerboard, CalibrationTarget)
}


def pattern_from_config(kind: str, **fields: Any) -> Pattern:
    """Build a pattern from its kind and fields (e.g. a scene file's ``[pattern]`` table).

    Parameters
    ----------
    kind : str
        One of :data:`PATTERN_KINDS` (``"random_dots"``, ``"checkerboard"``,
        ``"calibration_target"``).
    **fields
        The class's fields; omitted ones take their defaults. Sequences (e.g.
        ``size_mm = [100, 100]`` from TOML) are accepted.

    Returns
    -------
    Pattern
        The validated pattern.

    Raises
    ------
    ValueError
        For an unknown kind or field, or a field out of range.

    Examples
    --------
    >>> pattern_from_config("checkerboard", size_mm=[10, 10], period_mm=2.0)
    Checkerboard(size_mm=(10.0, 10.0), period_mm=2.0)
    """
    cls = PATTERN_KINDS.get(kind)
    if cls is None:
        raise ValueError(
            f"pattern.kind={kind!r} is unknown: allowed {', '.join(repr(k) for k in PATTERN_KINDS)}"
        )
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise ValueError(
            f"pattern.{unknown[0]} is not a field of kind {kind!r}: allowed {', '.join(names)}"
        )
    return cls(**fields)
