"""Linear FS-SS relation: the height gradient from the apparent displacement.

∇h = −δr / h* at the sample nodes (Moisy, Rabaud & Salsac 2009; thesis
eq. 2.1), with h* from :attr:`~fslab.reconstruct.fsss.geometry.FSSSGeometry.h_star_mm`.
The sign convention is derived in :mod:`fslab.reconstruct.fsss`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.fsss.geometry import FSSSGeometry

__all__ = ["gradient_from_displacement"]

FloatArray = NDArray[np.float64]


def gradient_from_displacement(
    dx_mm: ArrayLike,
    dy_mm: ArrayLike,
    geometry: FSSSGeometry,
    *,
    subtract_mean: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """Linear FS-SS relation ∇h = −δr / h*.

    Parameters
    ----------
    dx_mm, dy_mm : array_like, shape (ny, nx)
        Apparent displacement δr of the pattern (measurement relative to
        reference image), mm on the pattern plane, x right, y up (see
        :mod:`fslab.reconstruct.fsss`).  NaN marks missing vectors and propagates.
    geometry : FSSSGeometry
    subtract_mean : bool
        Remove the mean of each component first (compensates a slightly
        tilted camera or vibrations; thesis 5.2.1 following Moisy et al.).
        It also removes any true mean slope.

    Returns
    -------
    gx, gy : ndarray, shape (ny, nx)
        ∂h/∂x and ∂h/∂y at the sample nodes, dimensionless.

    Notes
    -----
    A surface rising toward +x shifts the apparent pattern toward −x
    (δr_x < 0), hence the minus sign; h* > 0 when n₂ > n₁.
    """
    dx = np.array(dx_mm, dtype=np.float64)
    dy = np.array(dy_mm, dtype=np.float64)
    if dx.shape != dy.shape or dx.ndim != 2:
        raise ValueError(
            f"dx_mm, dy_mm shapes {dx.shape}, {dy.shape}: need two equal 2-D arrays (ny, nx)"
        )
    if subtract_mean:
        dx = dx - _nanmean_or_zero(dx)
        dy = dy - _nanmean_or_zero(dy)
    h_star = geometry.h_star_mm
    return -dx / h_star, -dy / h_star


def _nanmean_or_zero(a: FloatArray) -> float:
    finite = np.isfinite(a)
    return float(a[finite].mean()) if finite.any() else 0.0
