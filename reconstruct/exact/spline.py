"""A uniform bicubic B-spline surface: heights, slopes and curvatures linear in its coefficients.

``h(x, y) = sum_ij c[j, i] B((x - x0)/dx - i) B((y - y0)/dy - j)`` with the
cubic B-spline ``B`` on knots spaced ``dx`` (x) and ``dy`` (y). Each point
depends on the 4 x 4 coefficients around it, so the design matrices are
sparse (16 non-zeros per row); the slopes and curvatures of the surface are
those of one smooth function, consistent with its heights by construction.

Coefficient ``k = j * nx + i`` belongs to the knot at ``(x0 + i dx, y0 + j dy)``
(``i = 0 .. nx - 1``); a point needs the knots ``floor(u) - 1 .. floor(u) + 2``,
so the data must stay one knot inside the grid's first and last knots.

>>> grid = SplineGrid(x0_mm=-3.0, y0_mm=-3.0, dx_mm=1.0, dy_mm=1.0, nx=7, ny=7)
>>> c = np.full(grid.size, 2.0)          # a constant surface
>>> h, hx, hy = grid.evaluate(c, np.array([0.3]), np.array([-0.4]))[:3]
>>> round(float(h[0]), 12), round(float(hx[0]), 12), round(float(hy[0]), 12)
(2.0, 0.0, 0.0)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from fslab import validate as v

__all__ = ["EDGE_TOL_CELLS", "Basis", "SplineGrid"]

FloatArray = NDArray[np.float64]

#: Knot cells of tolerance at the interior's edges: a span this close to a whole number of
#: cells counts as that number, and a point this close outside the interior as inside.
#: Far above the round-off of a span (about 1e-12 cells), far below anything else.
EDGE_TOL_CELLS = 1e-6


def _weights(u: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The 4 cubic B-spline weights of a local coordinate ``u`` in [0, 1] (up to
    :data:`EDGE_TOL_CELLS` beyond in the grid's first and last cells) and their first and
    second derivatives in ``u``, each (N, 4)."""
    u2, u3 = u * u, u * u * u
    w = np.stack([(1 - u) ** 3, 3 * u3 - 6 * u2 + 4, -3 * u3 + 3 * u2 + 3 * u + 1, u3],
                 axis=-1) / 6.0
    d1 = np.stack([-(1 - u) ** 2, 3 * u2 - 4 * u, -3 * u2 + 2 * u + 1, u2], axis=-1) / 2.0
    d2 = np.stack([1 - u, 3 * u - 2, -3 * u + 1, u], axis=-1)
    return w, d1, d2


@dataclass(frozen=True, eq=False)
class Basis:
    """The spline's basis at N points: 16 coefficient indices and weights per point.

    ``value @ c`` is ``sum_k weights[n, k] * c[index[n, k]]``; ``dx``, ``dy`` are
    the slope weights (per mm), ``dxx``, ``dxy``, ``dyy`` the curvature weights.
    ``inside`` marks the points the grid covers (the others have zero weights).
    """

    index: NDArray[np.int64]  # (N, 16)
    value: FloatArray  # (N, 16)
    dx: FloatArray
    dy: FloatArray
    dxx: FloatArray
    dxy: FloatArray
    dyy: FloatArray
    inside: NDArray[np.bool_]  # (N,)

    def apply(self, weights: FloatArray, c: FloatArray) -> FloatArray:
        """``sum_k weights[:, k] c[index[:, k]]`` (N,)."""
        return np.einsum("nk,nk->n", weights, c[self.index])

    def matrix(self, weights: FloatArray, size: int) -> sp.csr_matrix:
        """The sparse (N, size) matrix of ``weights`` (rows: points, columns: coefficients)."""
        n = len(weights)
        rows = np.repeat(np.arange(n), 16)
        return sp.csr_matrix((weights.ravel(), (rows, self.index.ravel())), shape=(n, size))


@dataclass(frozen=True)
class SplineGrid:
    """The knot grid of a uniform bicubic B-spline surface.

    Parameters
    ----------
    x0_mm, y0_mm : float
        First knot.
    dx_mm, dy_mm : float
        Knot spacing (> 0).
    nx, ny : int
        Knots (and coefficients) along x and y (>= 4).
    """

    x0_mm: float
    y0_mm: float
    dx_mm: float
    dy_mm: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        for name in ("x0_mm", "y0_mm"):
            v.store(self, name, v.real(v.field(self, name), getattr(self, name), unit="mm"))
        for name in ("dx_mm", "dy_mm"):
            v.store(self, name, v.real(v.field(self, name), getattr(self, name), unit="mm",
                                       gt=0))
        for name in ("nx", "ny"):
            v.store(self, name, v.integer(v.field(self, name), getattr(self, name), ge=4))

    @classmethod
    def covering(cls, x_mm: FloatArray, y_mm: FloatArray, spacing_mm: float) -> SplineGrid:
        """A grid whose interior (one knot in from each edge) covers ``x_mm`` x ``y_mm``.

        An object grid often spans a whole number of knot cells by construction (the
        default knot spacing is twice the vector spacing, or the vector spacing), so
        that its outermost points lie on the interior's edge. The count of cells and
        the test of which points are inside both allow :data:`EDGE_TOL_CELLS` for
        that: otherwise the last bit of round-off, which differs between CPUs and
        BLAS builds, would decide the grid's size and whether the outer ring of
        heights is reported.
        """
        x_lo, x_hi = float(np.min(x_mm)), float(np.max(x_mm))
        y_lo, y_hi = float(np.min(y_mm)), float(np.max(y_mm))
        nx = int(np.ceil((x_hi - x_lo) / spacing_mm - EDGE_TOL_CELLS)) + 3
        ny = int(np.ceil((y_hi - y_lo) / spacing_mm - EDGE_TOL_CELLS)) + 3
        # centre the covered span in the grid's interior
        x0 = (x_lo + x_hi) / 2 - (nx - 1) * spacing_mm / 2
        y0 = (y_lo + y_hi) / 2 - (ny - 1) * spacing_mm / 2
        return cls(x0, y0, spacing_mm, spacing_mm, max(nx, 4), max(ny, 4))

    @property
    def size(self) -> int:
        """Number of coefficients."""
        return self.nx * self.ny

    @property
    def knots_x_mm(self) -> FloatArray:
        return np.asarray(self.x0_mm + self.dx_mm * np.arange(self.nx), dtype=np.float64)

    @property
    def knots_y_mm(self) -> FloatArray:
        return np.asarray(self.y0_mm + self.dy_mm * np.arange(self.ny), dtype=np.float64)

    def basis(self, x_mm: FloatArray, y_mm: FloatArray, *, order: int = 2) -> Basis:
        """The basis at the points ``(x_mm, y_mm)`` (1-D arrays of equal length).

        ``order`` 0: heights only, 1: and slopes, 2: and curvatures (the weights
        of the orders not asked for are zeros).
        """
        ux = (np.asarray(x_mm, np.float64) - self.x0_mm) / self.dx_mm
        uy = (np.asarray(y_mm, np.float64) - self.y0_mm) / self.dy_mm
        tol = EDGE_TOL_CELLS
        inside = ((ux >= 1 - tol) & (ux <= self.nx - 2 + tol)
                  & (uy >= 1 - tol) & (uy <= self.ny - 2 + tol)
                  & np.isfinite(ux) & np.isfinite(uy))
        # the first and last cells also hold the points on (or within tol of) their edges
        ix = np.clip(np.floor(np.where(inside, ux, 1.0)), 1, self.nx - 3).astype(np.int64)
        iy = np.clip(np.floor(np.where(inside, uy, 1.0)), 1, self.ny - 3).astype(np.int64)
        wx, dwx, d2wx = _weights(np.where(inside, ux - ix, 0.0))
        wy, dwy, d2wy = _weights(np.where(inside, uy - iy, 0.0))
        offs = np.arange(-1, 3)
        cols = ix[:, None] + offs[None, :]  # (N, 4)
        rows = iy[:, None] + offs[None, :]
        index = (rows[:, :, None] * self.nx + cols[:, None, :]).reshape(-1, 16)

        def outer(a: FloatArray, b: FloatArray, scale: float) -> FloatArray:
            out = (b[:, :, None] * a[:, None, :]).reshape(-1, 16) * scale
            return np.where(inside[:, None], out, 0.0)

        hx, hy = 1.0 / self.dx_mm, 1.0 / self.dy_mm
        zero = np.zeros((len(ux), 16))
        first = order >= 1
        second = order >= 2
        return Basis(index=index, value=outer(wx, wy, 1.0),
                     dx=outer(dwx, wy, hx) if first else zero,
                     dy=outer(wx, dwy, hy) if first else zero,
                     dxx=outer(d2wx, wy, hx * hx) if second else zero,
                     dxy=outer(dwx, dwy, hx * hy) if second else zero,
                     dyy=outer(wx, d2wy, hy * hy) if second else zero,
                     inside=inside)

    def evaluate(self, c: FloatArray, x_mm: FloatArray, y_mm: FloatArray
                 ) -> tuple[FloatArray, ...]:
        """``h, h_x, h_y, h_xx, h_xy, h_yy`` at the points (NaN outside the grid)."""
        b = self.basis(x_mm, y_mm)
        out = tuple(b.apply(w, c) for w in (b.value, b.dx, b.dy, b.dxx, b.dxy, b.dyy))
        return tuple(np.where(b.inside, a, np.nan) for a in out)

    def smoothing(self) -> sp.csr_matrix:
        """Second differences of the coefficients along x and y, stacked (a curvature penalty).

        Each row is ``c[k-1] - 2 c[k] + c[k+1]`` along one axis: for a spline, about
        ``spacing**2`` times the surface's curvature there, so a small weight on it
        fixes coefficients no data reaches without biasing those it does.
        """
        def second(n: int) -> sp.csr_matrix:
            return sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n), format="csr")

        ex, ey = sp.identity(self.nx, format="csr"), sp.identity(self.ny, format="csr")
        return sp.vstack([sp.kron(ey, second(self.nx)), sp.kron(second(self.ny), ex)]).tocsr()

    def fit(self, x_mm: FloatArray, y_mm: FloatArray, h_mm: FloatArray, *,
            smoothing: float = 1e-3) -> FloatArray:
        """Coefficients of the spline nearest to the samples (least squares, lightly smoothed).

        Points outside the grid or with a NaN height are ignored; coefficients no
        sample reaches follow the smoothing (a plane through their neighbours).
        """
        from scipy.sparse.linalg import spsolve

        x, y, h = (np.asarray(a, np.float64).ravel() for a in (x_mm, y_mm, h_mm))
        finite = np.isfinite(h)
        b = self.basis(x[finite], y[finite], order=0)
        if not b.inside.any():
            raise ValueError("spline fit: no sample inside the grid")
        a = b.matrix(b.value, self.size)[b.inside]
        h = h[finite][b.inside]
        r = self.smoothing() * smoothing
        lhs = (a.T @ a + r.T @ r).tocsc()
        # the mean level: a plane's coefficients are not penalised, so pin it softly
        lhs = lhs + sp.identity(self.size, format="csc") * (1e-15 * lhs.diagonal().max())
        return np.asarray(spsolve(lhs, a.T @ h), np.float64)
