"""What every part of the calibration shares: its error, array types, point checks, homography."""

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


def fit_homography(src: FloatArray, dst: FloatArray) -> FloatArray:
    """Normalised DLT homography ``dst ~ H src`` (least squares), shape (3, 3)."""
    ts, a = _normalise(np.asarray(src, dtype=np.float64))
    td, b = _normalise(np.asarray(dst, dtype=np.float64))
    n = len(a)
    m = np.zeros((2 * n, 9))
    one = np.ones(n)
    m[0::2, 0:3] = np.column_stack([a, one])
    m[0::2, 6:9] = -b[:, :1] * np.column_stack([a, one])
    m[1::2, 3:6] = np.column_stack([a, one])
    m[1::2, 6:9] = -b[:, 1:2] * np.column_stack([a, one])
    _, _, vt = np.linalg.svd(m, full_matrices=False)
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    return h / h[2, 2]


def apply_homography(h: FloatArray, p: FloatArray) -> FloatArray:
    """``H`` applied to points ``p`` (N, 2) → (N, 2)."""
    q = np.column_stack([p, np.ones(len(p))]) @ h.T
    return q[:, :2] / q[:, 2:3]
