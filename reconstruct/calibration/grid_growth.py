"""Growing a target's grid indexing from its first dots, ring by ring.

:func:`grow_lattice` is step 3 of :func:`~fslab.reconstruct.calibration.index_grid`:
each free lattice site next to the indexed ones is predicted from the indexed
dots around it (:func:`_predict`: a homography, or an affine map, fitted within a
few lattice steps) and takes the nearest dot when it is free and near enough.

The local fits are the small least-squares problems of that step, solved with
as little per-call work as the result allows: the sums over a window of
lattice sites come from per-site products that depend only on which sites hold
a dot (cached), one matrix product gives all of them, the affine map solves
its 3 x 3 normal equations in closed form and the homography's normalised DLT
takes its null vector from the 9 x 9 ``MᵀM`` instead of an SVD of the
``2n x 9`` matrix. The predictions agree with
:func:`~fslab.reconstruct.calibration._common.fit_homography` and a
least-squares affine fit to rounding (< 1e-9 px); a degenerate point set,
where they might not, goes to the SVD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack
from scipy.spatial import cKDTree

from fslab.reconstruct.calibration._common import (
    FloatArray,
    IntArray,
    _normalise,
    apply_homography,
    fit_homography,
)

__all__ = ["grow_lattice"]


# The window of a prediction: the lattice sites within _REACH steps (Chebyshev) of the
# predicted one, as offsets (di, dj) from it at [di + _REACH, dj + _REACH].
_REACH = 5
_WIN_I, _WIN_J = np.meshgrid(np.arange(-_REACH, _REACH + 1), np.arange(-_REACH, _REACH + 1),
                             indexing="ij")
_WIN_OFF = np.stack([_WIN_I, _WIN_J], axis=-1).astype(np.float64)
_WIN_CHEB = np.maximum(np.abs(_WIN_I), np.abs(_WIN_J))
# The DLT's 9 x 9 normal matrix MᵀM = [[K0, 0, -K1], [0, K0, -K2], [-K1, -K2, K3]] with
# K_w = Σ w â âᵀ (â the normalised source point, w = 1, b_u, b_v, |b|² of the normalised
# image point): which column of _Pattern.products each block comes from, and its weight row.
_MTM_COL = np.array([[9, 18, 9], [18, 9, 9], [9, 9, 9]])
_MTM_ROW = np.array([[0, 0, 1], [0, 0, 2], [1, 2, 3]])
_R9 = np.arange(9)
_MTM_INDEX = (27 * _MTM_ROW[_R9[:, None] // 3, _R9[None, :] // 3]
              + _MTM_COL[_R9[:, None] // 3, _R9[None, :] // 3]
              + 3 * (_R9[:, None] % 3) + _R9[None, :] % 3)
# Smallest-eigenvalue gap of MᵀM, relative to its trace (>= its largest eigenvalue), below
# which its eigenvector is not trusted and the SVD decides. The eigenvector's rounding error
# is about eps x lambda_max / gap (lambda = sigma² of M), so above the floor it is < 1e-11
# in the normalised homography: < 1e-9 px in the prediction for a lattice step of up to a
# few hundred px, where a dot is taken within ``search_fraction`` (>= 0.05) of a step.
_DLT_GAP = 1e-4
_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class _Pattern:
    """What the local fits need of the sites that hold points, given which ones do.

    Attributes
    ----------
    products : ndarray, shape (n, 27)
        Per point: ``a aᵀ`` of ``a = (di, dj, 1)`` (the raw lattice offsets),
        ``â âᵀ`` of the Hartley-normalised ``â = (s (d - m), 1)``, nine zeros;
        each flattened row by row.
    inverse : tuple of 6 float
        ``G⁻¹ = (Σ a aᵀ)⁻¹`` as ``(i00, i01, i02, i11, i12, i22)`` (symmetric).
    site : (float, float)
        The predicted site (offset 0) normalised: ``-s m``.
    """

    products: FloatArray
    inverse: tuple[float, float, float, float, float, float]
    site: tuple[float, float]


@lru_cache(maxsize=1024)  # a few hundred patterns per target; <= 26 kB each
def _pattern(radius: int, occupied: bytes) -> _Pattern | None:
    """The :class:`_Pattern` of the sites ``occupied`` (a bool mask's bytes), None on a line.

    ``Σ a aᵀ`` has integer entries, so it and its determinant are exact: zero
    exactly when the points lie on a line.
    """
    cut = slice(_REACH - radius, _REACH + radius + 1)
    side = 2 * radius + 1
    near = np.frombuffer(occupied, dtype=bool).reshape(side, side)
    off = _WIN_OFF[cut, cut][near]
    n = len(off)
    a = np.column_stack([off, np.ones(n)])
    g00, g01, g02, _, g11, g12, _, _, g22 = (a.T @ a).ravel().tolist()
    c00, c01, c02 = g11 * g22 - g12 * g12, g02 * g12 - g01 * g22, g01 * g12 - g02 * g11
    det = g00 * c00 + g01 * c01 + g02 * c02
    if det == 0.0:
        return None
    c11, c12, c22 = g00 * g22 - g02 * g02, g01 * g02 - g00 * g12, g00 * g11 - g01 * g01
    t, an = _normalise(off)
    ah = np.column_stack([an, np.ones(n)])
    products = np.zeros((n, 27))
    products[:, :9] = (a[:, :, None] * a[:, None, :]).reshape(n, 9)
    products[:, 9:18] = (ah[:, :, None] * ah[:, None, :]).reshape(n, 9)
    products.flags.writeable = False
    return _Pattern(products, (c00 / det, c01 / det, c02 / det, c11 / det, c12 / det, c22 / det),
                    (float(t[0, 2]), float(t[1, 2])))


def _local_fit(pattern: _Pattern, dst: FloatArray,
               homography: bool) -> tuple[float, tuple[float, float] | None]:
    """The local lattice step and the prediction at lattice offset 0, px.

    Parameters
    ----------
    pattern : _Pattern
        The sites of the points (not on a line).
    dst : ndarray, shape (n, 2)
        Their image positions (px), in the pattern's order.
    homography : bool
        Predict with :func:`fit_homography`'s normalised DLT, else with the
        least-squares affine map ``dst = [off, 1] @ A``.

    Returns
    -------
    (step, (u, v)) : the shorter of the affine map's two lattice vectors (px)
    and the predicted image position (px); ``(u, v)`` is None where the
    homography's null vector is not separated (``_DLT_GAP``): the SVD decides.

    Notes
    -----
    Every sum is one product ``W.T @ pattern.products`` with ``W = (1, b_u,
    b_v, |b|²)``, ``b = s_b (dst - mean(dst))`` (the image side's Hartley
    normalisation, sign folded in): the affine map's normal equations and
    the DLT's ``MᵀM``, whose null vector is the eigenvector of the smallest
    eigenvalue (LAPACK ``dsyevr``, two eigenpairs) in place of the SVD of the
    ``2n x 9`` matrix ``M``: the same least-squares solution, up to rounding.
    """
    n = len(dst)
    m_d = dst.sum(axis=0) / n
    e = dst - m_d
    r2 = np.einsum("ij,ij->i", e, e)
    s_d = _SQRT2 * n / max(float(np.sqrt(r2).sum()), 1e-12 * n)
    w = np.empty((n, 4))
    w[:, 0] = 1.0
    np.multiply(e, -s_d, out=w[:, 1:3])
    np.multiply(r2, s_d * s_d, out=w[:, 3])
    mom = w.T @ pattern.products
    (_, _, _, _, _, _, _, _, _, k00, _, _, _, k11, _, _, _, k22, *_), ru, rv, k3 = mom.tolist()
    i00, i01, i02, i11, i12, i22 = pattern.inverse
    # A = G⁻¹ Σ a eᵀ, Σ a e_u = -(Σ a b_u) / s_b (the third column of Σ b_u a aᵀ)
    r0u, r1u, r2u, r0v, r1v, r2v = ru[2], ru[5], ru[8], rv[2], rv[5], rv[8]
    step = min(math.hypot(i00 * r0u + i01 * r1u + i02 * r2u, i00 * r0v + i01 * r1v + i02 * r2v),
               math.hypot(i01 * r0u + i11 * r1u + i12 * r2u, i01 * r0v + i11 * r1v + i12 * r2v)
               ) / s_d
    mu, mv = m_d.tolist()
    if not homography:
        return step, (mu - (i02 * r0u + i12 * r1u + i22 * r2u) / s_d,
                      mv - (i02 * r0v + i12 * r1v + i22 * r2v) / s_d)
    mtm = mom.ravel()[_MTM_INDEX]  # symmetric: its transpose is a Fortran-ordered copy
    lam, vec, _, _, info = lapack.dsyevr(mtm.T, range="I", il=1, iu=2)
    trace = 2.0 * (k00 + k11 + k22) + k3[9] + k3[13] + k3[17]
    if info != 0 or not lam[1] - lam[0] > _DLT_GAP * trace:
        return step, None
    h0, h1, h2, h3, h4, h5, h6, h7, h8 = vec[:, 0].tolist()
    qx, qy = pattern.site
    z = (h6 * qx + h7 * qy + h8) * s_d
    return step, (mu + (h0 * qx + h1 * qy + h2) / z, mv + (h3 * qx + h4 * qy + h5) / z)


def _predict(q: tuple[int, int], win: IntArray, uv: FloatArray, e_x: FloatArray,
             e_y: FloatArray, step: float) -> tuple[FloatArray, float]:
    """Predicted image position of lattice point ``q`` and the local lattice step (px).

    A homography (>= 6 points) or an affine map (>= 3) fitted to the indexed
    points within 2, 3 or 5 lattice steps (Chebyshev) of ``q``; with fewer, a
    step along the initial axes from the nearest indexed point (the first
    indexed of equally near ones).

    Parameters
    ----------
    q : (int, int)
        The lattice site.
    win : ndarray, shape (11, 11), int
        The indexed points around ``q``: ``win[di + 5, dj + 5]`` is the row of
        ``uv`` of site ``q + (di, dj)``, -1 where none; rows in the order indexed.
    uv : ndarray, shape (m, 2)
        Image positions of the indexed points (px).
    e_x, e_y : ndarray, shape (2,)
        The lattice axes at the origin (px).
    step : float
        ``|e_x|`` (px).
    """
    hit = win >= 0
    for radius in (2, 3, 5):
        cut = slice(_REACH - radius, _REACH + radius + 1)
        near = hit[cut, cut]
        cnt = int(np.count_nonzero(near))
        if cnt < 3:
            continue
        pattern = _pattern(radius, near.tobytes())
        if pattern is None:  # on a line
            continue
        rows = win[cut, cut][near]
        loc_step, pred = _local_fit(pattern, uv[rows], cnt >= 6)
        if pred is None:  # the homography of a degenerate point set: as the SVD finds it
            order = np.argsort(rows)
            qa = np.array([[q[0], q[1]]], dtype=np.float64)
            src = qa + _WIN_OFF[cut, cut][near][order]
            return apply_homography(fit_homography(src, uv[rows[order]]), qa)[0], loc_step
        return np.array(pred), loc_step
    rows, dist = win[hit], _WIN_CHEB[hit]
    nb = int(rows[dist == dist.min()].min())
    base = np.asarray(q, dtype=np.float64) + _WIN_OFF[win == nb][0]
    return uv[nb] + (q[0] - base[0]) * e_x + (q[1] - base[1]) * e_y, step


class _DotCells:
    """The dots binned in square cells: the nearest dot closer than a radius.

    Parameters
    ----------
    pts : ndarray, shape (N, 2)
        Dot centres (px).
    tree : cKDTree
        Of ``pts``; answers where the radius spans more than 2 cells.
    cell_px : float
        Cell side (px), > 0.
    """

    def __init__(self, pts: FloatArray, tree: cKDTree, cell_px: float) -> None:
        self.tree, self.cell = tree, cell_px
        self.xy = pts.tolist()
        self.cells: dict[tuple[int, int], list[int]] = {}
        for k, (cu, cv) in enumerate(np.floor(pts / cell_px).astype(np.int64).tolist()):
            self.cells.setdefault((cu, cv), []).append(k)

    def nearest(self, p: FloatArray, radius_px: float) -> int | None:
        """The dot nearest ``p`` if it is closer than ``radius_px``, else None.

        The nearest of the dots closer than the radius is the nearest of all
        when there is one, so only the cells the radius reaches are searched.
        """
        u, v = float(p[0]), float(p[1])
        c = self.cell
        if not (math.isfinite(u) and math.isfinite(v) and radius_px <= 2.0 * c):
            dist, k = self.tree.query(p, k=1)
            return int(k) if dist < radius_px else None
        best, best_d2 = None, radius_px * radius_px
        for cu in range(math.floor((u - radius_px) / c), math.floor((u + radius_px) / c) + 1):
            for cv in range(math.floor((v - radius_px) / c), math.floor((v + radius_px) / c) + 1):
                for k in self.cells.get((cu, cv), ()):
                    x, y = self.xy[k]
                    d2 = (x - u) * (x - u) + (y - v) * (y - v)
                    if d2 < best_d2:
                        best, best_d2 = k, d2
        return best


class _Slots:
    """Which indexed point sits at each lattice site: a grid of their rows, grown as needed."""

    def __init__(self, half: int = 8) -> None:
        self.half = half
        self.grid = np.full((2 * half + 1, 2 * half + 1), -1, dtype=np.int64)

    def _hold(self, q: tuple[int, int]) -> None:
        """Enlarge the grid (at least doubled) until it holds ``q``'s whole window."""
        need = max(abs(q[0]), abs(q[1])) + _REACH
        if need > self.half:
            half = max(2 * self.half, need)
            grid = np.full((2 * half + 1, 2 * half + 1), -1, dtype=np.int64)
            d = half - self.half
            grid[d:d + 2 * self.half + 1, d:d + 2 * self.half + 1] = self.grid
            self.half, self.grid = half, grid

    def add(self, q: tuple[int, int], row: int) -> None:
        """Put point ``row`` at site ``q``."""
        self._hold(q)
        self.grid[q[0] + self.half, q[1] + self.half] = row

    def window(self, q: tuple[int, int]) -> IntArray:
        """The (11, 11) rows around ``q`` (``_predict``'s ``win``; a view)."""
        self._hold(q)
        i, j = q[0] + self.half, q[1] + self.half
        return self.grid[i - _REACH:i + _REACH + 1, j - _REACH:j + _REACH + 1]


def grow_lattice(found: dict[tuple[int, int], int], pts: FloatArray, tree: cKDTree,
                 e_x: FloatArray, e_y: FloatArray, step: float, half: tuple[int, int],
                 search_fraction: float) -> None:
    """Grow ``found`` (lattice site -> dot) ring by ring from its first sites.

    Each round takes the free 4-neighbours of the sites indexed so far
    (``|i| <= half[0]``, ``|j| <= half[1]``), by ``|i| + |j|``, then ``(i, j)``,
    predicts each (:func:`_predict`) and takes the nearest dot when it is free
    and within ``search_fraction`` of the local step; each one taken joins the
    fits of the ones after it. A site that failed is tried again only once
    the number of indexed points within 5 steps changed. Stops when a round
    adds none.
    """
    hc, hr = half
    uv = np.empty((len(pts), 2))
    slots = _Slots()
    cells = _DotCells(pts, tree, step)
    used = set(found.values())
    for row, (q, k) in enumerate(found.items()):
        uv[row] = pts[k]
        slots.add(q, row)

    def free_neighbours(sites: list[tuple[int, int]]) -> set[tuple[int, int]]:
        out = set()
        for i, j in sites:
            for q in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if q not in found and abs(q[0]) <= hc and abs(q[1]) <= hr:
                    out.add(q)
        return out

    tried: dict[tuple[int, int], int] = {}
    cand = free_neighbours(list(found))
    while cand:
        added: list[tuple[int, int]] = []
        for q in sorted(cand, key=lambda t: (abs(t[0]) + abs(t[1]), t)):
            win = slots.window(q)
            n_near = int(np.count_nonzero(win >= 0))
            if tried.get(q) == n_near:  # failed before with the same neighbours
                continue
            tried[q] = n_near
            pred, loc_step = _predict(q, win, uv, e_x, e_y, step)
            dot = cells.nearest(pred, search_fraction * loc_step)
            if dot is not None and dot not in used:
                uv[len(found)] = pts[dot]
                slots.add(q, len(found))
                found[q] = dot
                used.add(dot)
                added.append(q)
        if not added:
            break
        cand = (cand - set(added)) | free_neighbours(added)
