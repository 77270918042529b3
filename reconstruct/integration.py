"""Height from its gradient on a regular grid: least-squares integration.

Shared by FS-SS (the gradient from the apparent displacement) and the stereo
slope estimator (the gradient carried by the pseudo vectors dx, dy). Pure
arrays in, array out.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.fft import dctn, idctn
from scipy.sparse.linalg import spsolve

__all__ = ["IntegrationMethod", "integrate_gradient", "parse_spacing"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntegrationMethod = Literal["lsq", "spectral"]


def _edge_rhs(g: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """Mean of g over each interval [j, j+1] along the last axis.

    4th-order (cubic) rule (−g₋₁ + 13 g₀ + 13 g₁ − g₂)/24 where the four
    nodes are valid, trapezoid (g₀ + g₁)/2 where only the two ends are.

    Returns
    -------
    b : ndarray, shape (..., n − 1)
    edge_valid : ndarray of bool, shape (..., n − 1)
    """
    g0, g1 = g[..., :-1], g[..., 1:]
    edge_valid = valid[..., :-1] & valid[..., 1:]
    b = 0.5 * (g0 + g1)
    n = g.shape[-1]
    if n >= 4:
        inner = edge_valid[..., 1:-1] & valid[..., :-3] & valid[..., 3:]
        cubic = (-g[..., :-3] + 13.0 * g[..., 1:-2] + 13.0 * g[..., 2:-1] - g[..., 3:]) / 24.0
        b[..., 1:-1] = np.where(inner, cubic, b[..., 1:-1])
    return np.where(edge_valid, b, 0.0), edge_valid


def parse_spacing(spacing_mm: float | tuple[float, float]) -> tuple[float, float]:
    """Grid steps ``(dy, dx)`` in mm from one number or a pair; finite and non-zero."""
    if isinstance(spacing_mm, int | float):
        dy = dx = float(spacing_mm)
    else:
        try:
            dy, dx = (float(s) for s in spacing_mm)
        except (TypeError, ValueError):
            raise ValueError(
                f"spacing_mm = {spacing_mm!r}: need a number or a pair (dy, dx) in mm"
            ) from None
    for name, s in (("dy", dy), ("dx", dx)):
        if not (math.isfinite(s) and s != 0.0):
            raise ValueError(f"spacing_mm {name} = {s!r} mm: must be finite and non-zero")
    return dy, dx


def integrate_gradient(
    gx: ArrayLike,
    gy: ArrayLike,
    *,
    spacing_mm: float | tuple[float, float],
    mask: ArrayLike | None = None,
    method: IntegrationMethod = "lsq",
) -> FloatArray:
    """Height from its gradient on a regular grid, up to a constant.

    Minimises Σ_x-edges ((h_{j+1} − h_j)/Δx − b_x)² + Σ_y-edges (… Δy …)²,
    each edge term the mismatch of a forward difference with the mean of the
    measured gradient over that interval.  The interval mean b is taken with a
    4th-order 4-point rule where four consecutive valid nodes exist and the
    trapezoid rule next to boundaries and holes, so a sampled cosine keeps its
    amplitude to O((κΔ)⁴) instead of the trapezoid's −(κΔ)²/12 (0.75 % at
    κΔ = 0.3, PIV spacing on the thesis wave).

    ``"lsq"`` (default) solves the normal equations of that problem over the
    valid nodes with a sparse direct solver (one pinned node per connected
    region); it handles masks, holes and missing vectors.  ``"spectral"``
    solves the same normal equations on a full grid by a DCT-II Poisson solve
    (Frankot–Chellappa on the even-mirrored field, with the forward-difference
    eigenvalues instead of iκ, i.e. Neumann boundaries): O(N log N) and equal
    to ``"lsq"`` to round-off when nothing is masked, but it needs every node
    valid.  lsq is the default because real PIV fields have masked and
    rejected vectors.

    Parameters
    ----------
    gx, gy : array_like, shape (ny, nx)
        ∂h/∂x, ∂h/∂y at the nodes, dimensionless; h[i, j] sits at
        (x₀ + j Δx, y₀ + i Δy).  NaN = missing.
    spacing_mm : float or (dy, dx)
        Node steps in mm from index i to i+1 (y) and j to j+1 (x); a negative
        step means the axis runs toward −y / −x (e.g. image rows going down).
    mask : array_like of bool, shape (ny, nx), optional
        True where the gradient is valid; combined with finiteness.
    method : {"lsq", "spectral"}

    Returns
    -------
    h : ndarray, shape (ny, nx)
        Height, mm, zero mean over each 4-connected valid region; NaN at
        invalid nodes.
    """
    gx_a = np.array(gx, dtype=np.float64)
    gy_a = np.array(gy, dtype=np.float64)
    if gx_a.shape != gy_a.shape or gx_a.ndim != 2:
        raise ValueError(f"gx, gy shapes {gx_a.shape}, {gy_a.shape}: need two equal 2-D arrays")
    dy, dx = parse_spacing(spacing_mm)
    valid = np.isfinite(gx_a) & np.isfinite(gy_a)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != gx_a.shape:
            raise ValueError(f"mask shape {m.shape}: must equal the gradient shape {gx_a.shape}")
        valid &= m
    if method not in ("lsq", "spectral"):
        raise ValueError(f"method = {method!r}: allowed 'lsq', 'spectral'")
    gxz = np.where(valid, gx_a, 0.0)
    gyz = np.where(valid, gy_a, 0.0)
    bx, ex = _edge_rhs(gxz, valid)
    byt, eyt = _edge_rhs(gyz.T, valid.T)
    by, ey = byt.T, eyt.T
    if method == "spectral":
        if not valid.all():
            raise ValueError(
                f"method = 'spectral': needs every node valid, {int((~valid).sum())} are "
                "masked or NaN; use method='lsq'"
            )
        h = _solve_dct(bx, by, dx, dy)
    else:
        h = _solve_lsq(bx, ex, by, ey, valid, dx, dy)
    return h


def _solve_dct(bx: FloatArray, by: FloatArray, dx: float, dy: float) -> FloatArray:
    ny, nx = bx.shape[0], by.shape[1]
    rhs = np.zeros((ny, nx))
    # Gᵀ b with G the forward difference scaled by 1/Δ.
    rhs[:, 1:] += bx / dx
    rhs[:, :-1] -= bx / dx
    rhs[1:, :] += by / dy
    rhs[:-1, :] -= by / dy
    lam_x = (2.0 - 2.0 * np.cos(np.pi * np.arange(nx) / nx)) / dx**2
    lam_y = (2.0 - 2.0 * np.cos(np.pi * np.arange(ny) / ny)) / dy**2
    lam = lam_y[:, None] + lam_x[None, :]
    coef = dctn(rhs, type=2, norm="ortho")
    lam[0, 0] = 1.0
    coef /= lam
    coef[0, 0] = 0.0
    return np.asarray(idctn(coef, type=2, norm="ortho"), dtype=np.float64)


def _solve_lsq(
    bx: FloatArray,
    ex: BoolArray,
    by: FloatArray,
    ey: BoolArray,
    valid: BoolArray,
    dx: float,
    dy: float,
) -> FloatArray:
    ny, nx = valid.shape
    h = np.full((ny, nx), np.nan)
    n_valid = int(valid.sum())
    if n_valid == 0:
        return h
    index = np.full((ny, nx), -1, dtype=np.int64)
    index[valid] = np.arange(n_valid)
    rows: list[FloatArray] = []
    cols: list[NDArray[np.int64]] = []
    vals: list[FloatArray] = []
    rhs_parts: list[FloatArray] = []
    offset = 0
    for b, e, a0, a1, step in (
        (bx, ex, index[:, :-1], index[:, 1:], dx),
        (by, ey, index[:-1, :], index[1:, :], dy),
    ):
        i0, i1, bb = a0[e], a1[e], b[e]
        n = bb.size
        r = np.arange(offset, offset + n, dtype=np.float64)
        rows += [r, r]
        cols += [i0, i1]
        vals += [np.full(n, -1.0 / step), np.full(n, 1.0 / step)]
        rhs_parts.append(bb)
        offset += n
    g_mat = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows).astype(np.int64), np.concatenate(cols))),
        shape=(offset, n_valid),
    )
    a_mat = (g_mat.T @ g_mat).tocsc()
    rhs = g_mat.T @ np.concatenate(rhs_parts) if offset else np.zeros(n_valid)
    labels, n_regions = ndimage.label(valid)
    lab = labels[valid]
    pin_weight = 1.0 / min(dx * dx, dy * dy)
    # one pinned node per region (its first node) removes the constant null space
    _, first = np.unique(lab, return_index=True)
    pins = sp.csc_matrix(
        (np.full(first.size, pin_weight), (first, first)), shape=(n_valid, n_valid)
    )
    sol = np.asarray(spsolve(a_mat + pins, rhs), dtype=np.float64).reshape(-1)
    for k in range(1, n_regions + 1):
        sel = lab == k
        sol[sel] -= sol[sel].mean()
    h[valid] = sol
    return h
