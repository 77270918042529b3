"""Synthetic image pairs with exact displacements, for the displacement engines' tests.

``I(r) = I0(r - u(r))`` with an analytic ``u`` given at the measurement point ``r``; the
truth at the pair's midpoint ``x`` is ``u(r)`` with ``r = x + u(r) / 2``, solved by fixed
point.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import ndimage
from scipy.interpolate import RegularGridInterpolator

N = 256
Y, X = np.mgrid[0:N, 0:N].astype(np.float64)
Field = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
Pattern = Callable[[np.ndarray, np.ndarray], np.ndarray]


def speckle(seed: int = 1, blur_px: float = 1.2) -> Pattern:
    """A smooth random texture (blurred uniform noise), cubic between its samples."""
    rng = np.random.default_rng(seed)
    tex = ndimage.gaussian_filter(rng.random((N + 64, N + 64)), blur_px)
    axis = np.arange(N + 64) - 32.0
    interp = RegularGridInterpolator((axis, axis), tex, method="cubic")
    return lambda x, y: np.asarray(interp(np.stack([y, x], axis=-1)))


def pair(field_: Field, pattern: Pattern
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Reference, measurement and the truth (u, v) at the midpoints of the pixel grid."""
    u, v = field_(X, Y)
    rx, ry = X.copy(), Y.copy()
    for _ in range(100):
        uu, vv = field_(rx, ry)
        rx, ry = X + uu / 2, Y + vv / 2
    ut, vt = field_(rx, ry)
    return pattern(X, Y), pattern(X - u, Y - v), ut, vt
