"""Checks for settings and arguments: one wording for every bad value in fslab.

Every check takes ``where`` (the field as the user wrote it, e.g.
``"stack.index"`` in a scene file, or ``"Cosine.amplitude_mm"`` for a
dataclass) and the value, and returns the value normalised (a ``float``, an
``int``, a tuple) or raises :class:`ValueError` with one line::

    stack.index=0.5 is out of range: must be >= 1 (refractive index)
    render.spp=2.5 is invalid: must be a whole number

"is invalid" means the value has the wrong type (a string for a number, 2.5
for a count, "no" for a yes/no field); "is out of range" means the type is
right and the value is not allowed. Booleans are never numbers here, and
strings are never booleans.

>>> real("interface.amplitude_mm", 0.5, unit="mm", ge=0)
0.5
>>> integer("render.spp", 2.5, ge=1)
Traceback (most recent call last):
...
ValueError: render.spp=2.5 is invalid: must be a whole number
>>> boolean("cameras.vertical", "no")
Traceback (most recent call last):
...
ValueError: cameras.vertical='no' is invalid: must be true or false
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Iterable, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.bounds import bounds_text

__all__ = [
    "INDEX_RANGE",
    "boolean",
    "choice",
    "extent",
    "field",
    "file_name",
    "integer",
    "normalise",
    "optional_real",
    "real",
    "real_array",
    "real_pair",
    "refractive_index",
    "store",
    "whole_pair",
]

#: Refractive indices fslab accepts (air to beyond diamond).
INDEX_RANGE = (1.0, 4.0)


def field(obj: object, name: str) -> str:
    """``"ClassName.name"``: the ``where`` of a dataclass field."""
    return f"{type(obj).__name__}.{name}"


def store(obj: object, name: str, value: object) -> None:
    """Store a normalised field value on a frozen dataclass (in ``__post_init__`` only)."""
    object.__setattr__(obj, name, value)


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""


def _invalid(where: str, value: object, must: str) -> ValueError:
    return ValueError(f"{where}={value!r} is invalid: must be {must}")


def _out_of_range(where: str, value: object, must: str) -> ValueError:
    return ValueError(f"{where}={value!r} is out of range: must be {must}")


def _is_real(value: object) -> bool:
    return not isinstance(value, bool | np.bool_) and isinstance(value, Real)


def real(
    where: str,
    value: object,
    *,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    nonzero: bool = False,
) -> float:
    """``value`` as a finite ``float`` within the bounds given.

    Parameters
    ----------
    where : str
        The field, for the message.
    value : object
        An int or float (not a bool, not a string).
    unit : str
        Unit for the message (``"mm"``, ``"deg"``).
    gt, ge, lt, le : float, optional
        Strict and inclusive lower and upper bounds.
    nonzero : bool
        Refuse 0.

    Raises
    ------
    ValueError
        One line naming ``where``, the value and the rule.
    """
    if not _is_real(value):
        raise _invalid(where, value, "a number" + (f" in {unit}" if unit else ""))
    v = float(value)  # type: ignore[arg-type]
    u = _unit(unit)
    if not math.isfinite(v):
        raise _out_of_range(where, value, f"finite{u}")
    inside = ((gt is None or v > gt) and (ge is None or v >= ge)
              and (lt is None or v < lt) and (le is None or v <= le))
    if not inside:
        raise _out_of_range(where, value, bounds_text(gt=gt, ge=ge, lt=lt, le=le) + u)
    if nonzero and v == 0.0:
        raise _out_of_range(where, value, f"!= 0{u}")
    return v


def optional_real(where: str, value: object, **bounds: Any) -> float | None:
    """``None``, or :func:`real` of ``value``."""
    return None if value is None else real(where, value, **bounds)


def integer(where: str, value: object, *, ge: int | None = None, le: int | None = None) -> int:
    """``value`` as an ``int`` (a whole number, not 2.5, not a bool) within ``[ge, le]``.

    >>> integer("render.max_depth", 12, ge=2, le=64)
    12
    >>> integer("render.max_depth", 99, ge=2, le=64)
    Traceback (most recent call last):
    ...
    ValueError: render.max_depth=99 is out of range: must be 2..64
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral):
        raise _invalid(where, value, "a whole number")
    v = int(value)
    if (ge is not None and v < ge) or (le is not None and v > le):
        if ge is not None and le is not None:
            rule = f"{ge}..{le}"
        else:
            rule = f">= {ge}" if ge is not None else f"<= {le}"
        raise _out_of_range(where, value, rule)
    return v


def boolean(where: str, value: object) -> bool:
    """``value`` if it is ``True`` or ``False`` (a string such as ``"no"`` is refused)."""
    if not isinstance(value, bool | np.bool_):
        raise _invalid(where, value, "true or false")
    return bool(value)


def choice(where: str, value: object, allowed: Sequence[str]) -> str:
    """``value`` if it is one of the ``allowed`` strings.

    >>> choice("render.mode", "fancy", ("geometric", "physical"))
    Traceback (most recent call last):
    ...
    ValueError: render.mode='fancy' is invalid: must be one of 'geometric', 'physical'
    """
    if not isinstance(value, str) or value not in allowed:
        raise _invalid(where, value, "one of " + ", ".join(repr(a) for a in allowed))
    return value


#: A name that becomes a file or folder name: a letter or digit, then up to 99 letters,
#: digits, ``_``, ``-`` and ``.`` (no separator, never ``..`` itself, nothing absolute).
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")


def file_name(where: str, value: object) -> str:
    """``value`` if it can name a file or folder of fslab's own: a camera, a scene, a case.

    >>> file_name("cameras", "left")
    'left'
    >>> file_name("cameras", "../evil")
    Traceback (most recent call last):
    ...
    ValueError: cameras='../evil' is invalid: must be a plain name: letters, digits, '_', '-', '.'
    """
    if not isinstance(value, str) or not _FILE_NAME.fullmatch(value):
        raise _invalid(where, value, "a plain name: letters, digits, '_', '-', '.'")
    return value


def refractive_index(where: str, value: object) -> float:
    """A refractive index in :data:`INDEX_RANGE`."""
    lo, hi = INDEX_RANGE
    if not _is_real(value):
        raise _invalid(where, value, "a refractive index (a number)")
    v = float(value)  # type: ignore[arg-type]
    if not (math.isfinite(v) and lo <= v <= hi):
        raise _out_of_range(where, value, f"{lo:g} <= n <= {hi:g} (refractive index)")
    return v


def real_pair(where: str, value: object, *, unit: str = "", gt: float | None = None,
              ge: float | None = None, le: float | None = None,
              names: str = "(x, y)") -> tuple[float, float]:
    """Two numbers ``names`` (e.g. a footprint's (width, height)), each within the bounds.

    >>> real_pair("stack.footprint_mm", [100, 80], unit="mm", gt=0)
    (100.0, 80.0)
    >>> real_pair("stack.footprint_mm", 100.0, unit="mm", gt=0)
    Traceback (most recent call last):
    ...
    ValueError: stack.footprint_mm=100.0 is invalid: must be two numbers (x, y) in mm
    """
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray)
            or len(value) != 2):
        raise _invalid(where, value, f"two numbers {names}" + (f" in {unit}" if unit else ""))
    a, b = value
    try:
        return (real(where, a, unit=unit, gt=gt, ge=ge, le=le),
                real(where, b, unit=unit, gt=gt, ge=ge, le=le))
    except ValueError as exc:
        rule = str(exc).split(": must be ", 1)[1]
        kind = "invalid" if "is invalid" in str(exc) else "out of range"
        raise ValueError(f"{where}={value!r} is {kind}: both must be {rule}") from None


def extent(where: str, value: object, *, unit: str = "mm") -> tuple[float, float, float, float]:
    """Four numbers (x0, x1, y0, y1): a box on the plane, increasing along x and along y.

    >>> extent("map.extent_mm", [-50, 50, -40, 40])
    (-50.0, 50.0, -40.0, 40.0)
    >>> extent("map.extent_mm", [0, 1, 0])
    Traceback (most recent call last):
    ...
    ValueError: map.extent_mm=[0, 1, 0] is invalid: must be four numbers (x0, x1, y0, y1) in mm
    """
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray)
            or len(value) != 4 or not all(_is_real(v) for v in value)):
        raise _invalid(where, value,
                       "four numbers (x0, x1, y0, y1)" + (f" in {unit}" if unit else ""))
    x0, x1, y0, y1 = (float(v) for v in value)
    if not all(math.isfinite(v) for v in (x0, x1, y0, y1)):
        raise _out_of_range(where, value, f"finite{_unit(unit)}")
    if not (x0 < x1 and y0 < y1):
        raise _out_of_range(where, value,
                            "increasing, x0 < x1 and y0 < y1" + (f" ({unit})" if unit else ""))
    return x0, x1, y0, y1


def whole_pair(where: str, value: object, *, ge: int | None = None,
               names: str = "(height, width)", unit: str = "px") -> tuple[int, int]:
    """Two whole numbers ``names`` (e.g. a PIV window's (height, width) in px), each ``>= ge``.

    >>> whole_pair("fsss.window_px", [36, 50], ge=4)
    (36, 50)
    >>> whole_pair("fsss.window_px", (3, 50), ge=4)
    Traceback (most recent call last):
    ...
    ValueError: fsss.window_px=(3, 50) is out of range: must be >= 4 px each (height, width)
    """
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray)
            or len(value) != 2):
        raise _invalid(where, value, f"two whole numbers {names} in {unit}")
    try:
        return integer(where, value[0], ge=ge), integer(where, value[1], ge=ge)
    except ValueError as exc:
        rule = str(exc).split(": must be ", 1)[1]
        kind = "invalid" if "is invalid" in str(exc) else "out of range"
        unit_text = f" {unit}" if kind == "out of range" else ""
        raise ValueError(f"{where}={value!r} is {kind}: must be {rule}{unit_text} each "
                         f"{names}") from None


def real_array(where: str, value: ArrayLike, *, unit: str = "", gt: float | None = None,
               lt_abs: float | None = None) -> NDArray[np.float64]:
    """``value`` as a finite float64 array, every element ``> gt`` / ``|x| < lt_abs``."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _invalid(where, value, "numbers" + (f" in {unit}" if unit else "")) from None
    u = _unit(unit)
    if not np.all(np.isfinite(a)):
        raise _out_of_range(where, value, f"finite{u}")
    if gt is not None and not np.all(a > gt):
        raise _out_of_range(where, value, f"> {gt:g}{u}")
    if lt_abs is not None and not np.all(np.abs(a) < lt_abs):
        raise _out_of_range(where, value, f"-{lt_abs:g} < value < {lt_abs:g}{u}")
    return a


def normalise(obj: object, checks: Iterable[tuple[str, Callable[[str, Any], Any]]],
              section: str) -> None:
    """Run ``checks`` on the fields of the frozen dataclass ``obj`` and store what they
    return (in ``__post_init__`` only): each named ``SECTION.field`` in its message."""
    if not dataclasses.is_dataclass(obj):
        raise TypeError(f"{type(obj).__name__} is not a dataclass")
    for name, check in checks:
        store(obj, name, check(f"{section}.{name}", getattr(obj, name)))
