"""What every part of the calibration shares: its error, array types and point checks."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class CalibrationError(ValueError):
    """A calibration image or point set cannot be used (one-line reason)."""


def _points(xyz_mm: ArrayLike, name: str = "xyz_mm") -> FloatArray:
    p = np.asarray(xyz_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} of shape {p.shape}: allowed (N, 3) object points (mm)")
    return p


def _normalise(p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Hartley normalisation: returns (T (3x3), normalised points)."""
    m = p.mean(axis=0)
    s = np.sqrt(2.0) / max(float(np.mean(np.linalg.norm(p - m, axis=1))), 1e-12)
    t = np.array([[s, 0.0, -s * m[0]], [0.0, s, -s * m[1]], [0.0, 0.0, 1.0]])
    return t, (p - m) * s
