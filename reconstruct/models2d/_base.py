"""Shared pieces of the 2-D ray models: array types, limits, argument checks, outputs.

The checks are those of :mod:`fslab.validate`; what is specific to the models
is the index pair (n₂ must exceed n₁), the pinhole distance (``math.inf``
allowed: a parallel projection) and the view angles (|a| < 80°, converted to
radians).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from numbers import Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.validate import real, real_array, refractive_index

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
HeightFn = Callable[[FloatArray], FloatArray]
"""``f(x_mm) -> array``: a height (mm) or slope (dimensionless) of the interface."""

_MAX_ANGLE_DEG = 80.0
_MAX_ITER = 200
_REGISTER_ITER = 8


def _index_ratio(n1: float, n2: float) -> float:
    """k = n₁/n₂ of two refractive indices with n₂ > n₁ (the medium below is denser)."""
    v1 = refractive_index("n1", n1)
    v2 = refractive_index("n2", n2)
    if not v2 > v1:
        raise ValueError(f"n2={n2!r} is out of range: must be > n1={n1!r} (refractive index)")
    return v1 / v2


def _distance_mm(where: str, value: object) -> float:
    """A pinhole distance, mm: > 0, or ``math.inf`` for a parallel projection."""
    if isinstance(value, Real) and not isinstance(value, bool) and value == math.inf:
        return math.inf
    try:
        return real(where, value, unit="mm", gt=0)
    except ValueError as exc:
        raise ValueError(f"{exc}, or inf (a parallel projection)") from None


def _angles_rad(where: str, value: ArrayLike) -> FloatArray:
    """View angles given in degrees, |a| < 80°, as radians."""
    return np.deg2rad(real_array(where, value, unit="deg", lt_abs=_MAX_ANGLE_DEG))


def _out(a: NDArray[Any]) -> Any:
    """A 0-d result as a numpy scalar (numpy's own convention), else the array."""
    return np.asarray(a)[()]


def _out2(t: tuple[FloatArray, FloatArray]) -> tuple[Any, Any]:
    return _out(t[0]), _out(t[1])
