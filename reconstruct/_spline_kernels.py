"""Compiled (numba) kernel of the PIV's predictor: the tensor-product spline through the
previous pass's field, evaluated at every pixel
(:class:`fslab.reconstruct._deform.GridInterpolant`).

Compiled as the kernels of :mod:`fslab.reconstruct._kernels` are (``nogil=True``,
``cache=True``, serial), with FITPACK's ``bispev`` values to rounding
(``tests/reconstruct/test_piv_kernels.py`` compares the two).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

__all__ = ["KERNELS", "tensor_spline"]


@numba.njit(inline="always", nogil=True, cache=True)
def _basis(t: npt.NDArray[np.float64], k: int, x: float, out: npt.NDArray[np.float64]) -> int:
    """The ``k + 1`` non-zero B-splines of degree ``k`` on knots ``t`` at ``x`` (Cox-de Boor,
    de Boor's ``bsplvb``); returns the index of the first one.  ``x`` in ``[t[k], t[n]]``."""
    n = t.size - k - 1
    span = k
    while span < n - 1 and t[span + 1] <= x:
        span += 1
    left = np.empty(k + 1)
    right = np.empty(k + 1)
    out[0] = 1.0
    for j in range(1, k + 1):
        left[j] = x - t[span + 1 - j]
        right[j] = t[span + j] - x
        saved = 0.0
        for r in range(j):
            temp = out[r] / (right[r + 1] + left[j - r])
            out[r] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        out[j] = saved
    return span - k


@numba.njit(nogil=True, cache=True)
def tensor_spline(ty: npt.NDArray[np.float64], tx: npt.NDArray[np.float64],
                  coef: npt.NDArray[np.float64], ky: int, kx: int,
                  yq: npt.NDArray[np.float64], xq: npt.NDArray[np.float64]
                  ) -> npt.NDArray[np.float64]:
    """Tensor-product spline ``sum c[a, b] B_a(y) B_b(x)`` on the grid ``yq x xq``.

    Parameters
    ----------
    ty, tx : knots along rows and columns (FITPACK's ``tck[0]``, ``tck[1]``)
    coef : (len(ty) - ky - 1, len(tx) - kx - 1) coefficients
    ky, kx : degrees along rows and columns
    yq, xq : query rows and columns, inside the knots' base intervals

    Returns
    -------
    (len(yq), len(xq)) float64, FITPACK's ``bispev`` values to rounding.
    """
    nx = xq.size
    bx = np.empty((nx, kx + 1))
    first_x = np.empty(nx, dtype=np.int64)
    for j in range(nx):
        first_x[j] = _basis(tx, kx, xq[j], bx[j])
    by = np.empty(ky + 1)
    line = np.empty(coef.shape[1])
    out = np.empty((yq.size, nx))
    for i in range(yq.size):
        fy = _basis(ty, ky, yq[i], by)
        for m in range(coef.shape[1]):
            acc = 0.0
            for a in range(ky + 1):
                acc += by[a] * coef[fy + a, m]
            line[m] = acc
        if kx == 3:  # cubic (every grid of 4 or more columns): the loop below, unrolled
            for j in range(nx):
                fx = first_x[j]
                out[i, j] = ((((0.0 + bx[j, 0] * line[fx]) + bx[j, 1] * line[fx + 1])
                              + bx[j, 2] * line[fx + 2]) + bx[j, 3] * line[fx + 3])
            continue
        for j in range(nx):
            acc = 0.0
            fx = first_x[j]
            for b in range(kx + 1):
                acc += bx[j, b] * line[fx + b]
            out[i, j] = acc
    return out


#: The public compiled kernels (their dispatchers: ``targetoptions`` holds ``nogil``).
KERNELS = (tensor_spline,)
