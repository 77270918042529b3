"""Compiled (numba) kernels of the PIV's vector validation: the neighbour medians of the
normalized median test (:mod:`fslab.reconstruct._validation`).

Compiled as the kernels of :mod:`fslab.reconstruct._kernels` are (``nogil=True``,
``cache=True``, serial); each reproduces the NumPy arithmetic it replaces bit for bit
(``tests/reconstruct/test_piv_kernels.py`` compares the two).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["KERNELS", "median_test_scores", "nanmedian_rows"]


@numba.njit(nogil=True, cache=True)
def nanmedian_rows(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Median of each row ignoring NaN (NaN where all are NaN), as ``np.nanmedian``.

    The rows are short (the 8-48 neighbours of a grid point): an insertion sort of the
    finite entries, then the mean of the two middle ones (the one middle one for an odd
    count), the same arithmetic as ``np.nanmedian``.
    """
    n, k = a.shape
    out = np.empty(n)
    buf = np.empty(k)
    for r in range(n):
        out[r] = _nanmedian(a[r], buf)
    return out


@numba.njit(inline="always", nogil=True, cache=True)
def _nanmedian(values: npt.NDArray[np.float64], buf: npt.NDArray[np.float64]) -> float:
    """``np.nanmedian`` of a short row: insertion sort of its finite entries into ``buf``,
    then the middle one, or the mean of the two middle ones; NaN where all are NaN."""
    m = 0
    for c in range(values.size):
        val = values[c]
        if val == val:  # not NaN
            j = m
            while j > 0 and buf[j - 1] > val:
                buf[j] = buf[j - 1]
                j -= 1
            buf[j] = val
            m += 1
    if m == 0:
        return math.nan
    return 0.5 * (buf[(m - 1) // 2] + buf[m // 2])


@numba.njit(inline="always", nogil=True, cache=True)
def _median_residual(value: float, nb: npt.NDArray[np.float64], eps_px: float,
                     dist: npt.NDArray[np.float64], buf: npt.NDArray[np.float64]
                     ) -> tuple[float, float]:
    """``(value - median) / norm`` and ``norm = median |nb - median| + eps`` of one
    component and its neighbours ``nb`` (NaN ignored); ``dist``, ``buf`` scratch."""
    med = _nanmedian(nb, buf)
    for c in range(nb.size):
        dist[c] = abs(nb[c] - med)
    norm = _nanmedian(dist, buf) + eps_px
    return (value - med) / norm, norm


@numba.njit(nogil=True, cache=True)
def median_test_scores(pu: npt.NDArray[np.float64], pv: npt.NDArray[np.float64],
                       radius: int, eps_px: float, todo: npt.NDArray[np.bool_],
                       score: npt.NDArray[np.float64], norm_u: npt.NDArray[np.float64],
                       norm_v: npt.NDArray[np.float64], count: npt.NDArray[np.int64]) -> None:
    """The normalized median test's residuals (Westerweel & Scarano 2005) at the grid
    points ``todo``, in one pass.

    Parameters
    ----------
    pu, pv : (ny + 2 r, nx + 2 r) float64
        The two displacement components padded by ``radius`` on every side (NaN = none).
    radius : int
        Neighbourhood half-size ``r`` (the ``(2r+1)² - 1`` neighbours, centre excluded).
    eps_px : float
        The noise level added to the median residual.
    todo : (ny, nx) bool
        The points to compute; the others are left as they are.
    score : (ny, nx) float64
        ``((u - u_m) / (r_u + eps))² + ((v - v_m) / (r_v + eps))²``: ``u_m`` the median of
        the neighbours, ``r_u`` the median of their distances to it, NaN ignored (written).
    norm_u, norm_v : (ny, nx) float64
        ``r_u + eps`` and ``r_v + eps`` (written).
    count : (ny, nx) int64
        Neighbours with both components finite (written).
    """
    ny, nx = todo.shape
    k = (2 * radius + 1) ** 2 - 1
    nb_u = np.empty(k)
    nb_v = np.empty(k)
    dist = np.empty(k)
    buf = np.empty(k)
    for i in range(ny):
        for j in range(nx):
            if not todo[i, j]:
                continue
            m = 0
            finite = 0
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    if dy == 0 and dx == 0:
                        continue
                    nb_u[m] = pu[radius + i + dy, radius + j + dx]
                    nb_v[m] = pv[radius + i + dy, radius + j + dx]
                    if math.isfinite(nb_u[m]) and math.isfinite(nb_v[m]):
                        finite += 1
                    m += 1
            count[i, j] = finite
            z_u, norm_u[i, j] = _median_residual(pu[radius + i, radius + j], nb_u, eps_px,
                                                 dist, buf)
            z_v, norm_v[i, j] = _median_residual(pv[radius + i, radius + j], nb_v, eps_px,
                                                 dist, buf)
            score[i, j] = (0.0 + z_u * z_u) + z_v * z_v


#: The public compiled kernels (their dispatchers: ``targetoptions`` holds ``nogil``).
KERNELS = (nanmedian_rows, median_test_scores)
