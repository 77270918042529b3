"""The thesis pattern: random transparent dots on black, placed by random sequential addition.

:class:`RandomDots` places equal dots uniformly, none closer than a minimum
gap (:func:`_random_sequential_addition`, vectorised and exact), and
rasterises them as exact texel coverage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from fslab.render.patterns.raster import (
    _PATCH_ELEMENTS,
    FloatArray,
    _disc_coverage,
    _to_config,
    raster_shape,
)
from fslab.resolution import REFERENCE_DOT_MM
from fslab.validate import field, integer, real, real_pair, store

__all__ = ["RSA_JAMMING_COVERAGE", "RandomDots"]

#: Saturation coverage of random sequential addition of equal discs in the
#: plane (Feder 1980; Hinrichsen, Feder & Jossang 1986: 0.5472).
RSA_JAMMING_COVERAGE = 0.547

_MAX_DOTS = 20_000_000  # RandomDots: at most this many dots (320 MB of centres)
_RSA_BATCH = 65536  # candidates per random-sequential-addition batch
_RSA_MAX_LEVEL = 40  # cell refinements before the remaining free area counts as none


class _Jammed(Exception):
    """Random sequential addition saturated before reaching its target count."""

    def __init__(self, placed: int) -> None:
        super().__init__(placed)
        self.placed = placed


_NEIGHBOURS = np.array(
    [(dy, dx) for dy in range(-2, 3) for dx in range(-2, 3) if abs(dy) + abs(dx) < 4],
    dtype=np.int64,
)  # 5 x 5 block without its corners: all cells that can hold a point within D


def _resolve_batch(pts: FloatArray, dist_mm: float) -> NDArray[np.bool_]:
    """Which of a batch of mutually unchecked candidates sequential addition accepts.

    Candidate ``j`` is accepted iff no accepted candidate ``i < j`` lies closer
    than ``dist_mm``: exactly what adding them one by one would give.

    Parameters
    ----------
    pts : ndarray, shape (m, 2)
        Candidates in their order of addition (mm).
    dist_mm : float
        Minimum centre distance (mm).

    Returns
    -------
    ndarray of bool, shape (m,)
    """
    m = len(pts)
    status = np.ones(m, dtype=np.int8)  # 0 undecided, 1 accepted, 2 rejected
    if m < 2:
        return status == 1
    pairs = cKDTree(pts).query_pairs(dist_mm, output_type="ndarray")
    if len(pairs):
        d2 = ((pts[pairs[:, 0]] - pts[pairs[:, 1]]) ** 2).sum(axis=1)
        pairs = pairs[d2 < dist_mm * dist_mm]
    if len(pairs) == 0:
        return status == 1
    first = pairs.min(axis=1)
    later = pairs.max(axis=1)
    status[later] = 0
    while True:
        undecided = status == 0
        if not undecided.any():
            return status == 1
        blocked = np.zeros(m, dtype=bool)
        blocked[later[status[first] == 1]] = True
        waiting = np.zeros(m, dtype=bool)
        waiting[later[status[first] == 0]] = True
        status[undecided & blocked] = 2
        status[undecided & ~blocked & ~waiting] = 1


def _random_sequential_addition(
    size_mm: tuple[float, float], n_target: int, dist_mm: float, seed: int
) -> FloatArray:
    """Place ``n_target`` points uniformly in a box, none closer than ``dist_mm``.

    Random sequential addition: candidates uniform in the box are kept when no
    kept point lies within ``dist_mm``. A background grid of cells of side
    ``dist_mm / sqrt(2)`` (one point per cell at most) finds neighbours; the
    candidates come in vectorised batches resolved exactly as if added one by
    one (:func:`_resolve_batch`). When few candidates survive, the free cells
    are split in four and the children entirely inside some point's
    exclusion disc are dropped (Ebeida et al. 2011, maximal Poisson-disk
    sampling); drawing candidates uniformly from the remaining cells samples
    the same distribution (uniform over the free area) much faster near
    saturation, and an empty cell list means the box is saturated.

    Parameters
    ----------
    size_mm : (float, float)
        Box (size_x, size_y), centred on the origin (mm).
    n_target : int
        Number of points.
    dist_mm : float
        Minimum distance between any two points (mm).
    seed : int
        Seed of ``np.random.default_rng``.

    Returns
    -------
    ndarray, shape (n_target, 2)
        Points (x, y) in mm, in order of addition.

    Raises
    ------
    _Jammed
        If the box saturates before ``n_target`` points are placed.
    """
    rng = np.random.default_rng(seed)
    sx, sy = size_mm
    x0, y0 = -sx / 2, -sy / 2
    d2 = dist_mm * dist_mm
    cell = dist_mm / math.sqrt(2.0)
    gx, gy = max(1, math.ceil(sx / cell)), max(1, math.ceil(sy / cell))
    pad = 2
    grid = np.full((gy + 2 * pad, gx + 2 * pad), -1, dtype=np.int64)
    pts = np.zeros((n_target + 1, 2))  # the spare last row is what grid's -1 fetches
    n = 0
    level = 0  # live cells have side cell / 2**level
    live_y, live_x = np.divmod(np.arange(gx * gy, dtype=np.int64), gx)
    rate = 1.0

    def near(bx: NDArray[np.int64], by: NDArray[np.int64]) -> tuple[NDArray[np.int64], FloatArray]:
        idx = grid[by[:, None] + _NEIGHBOURS[:, 0] + pad, bx[:, None] + _NEIGHBOURS[:, 1] + pad]
        return idx, pts[idx]

    while n < n_target:
        if len(live_x) == 0 or level > _RSA_MAX_LEVEL:
            raise _Jammed(n)
        need = n_target - n
        m = int(min(_RSA_BATCH, max(1024, 1.5 * need / rate)))
        h = cell / (1 << level)
        pick = rng.integers(len(live_x), size=m)
        u = rng.random((m, 2))
        cxs = x0 + (live_x[pick] + u[:, 0]) * h
        cys = y0 + (live_y[pick] + u[:, 1]) * h
        bx, by = live_x[pick] >> level, live_y[pick] >> level
        idx, q = near(bx, by)
        hit = (idx >= 0) & ((q[..., 0] - cxs[:, None]) ** 2 + (q[..., 1] - cys[:, None]) ** 2 < d2)
        free = np.flatnonzero(~hit.any(axis=1) & (cxs <= x0 + sx) & (cys <= y0 + sy))
        cand = np.stack([cxs[free], cys[free]], axis=1)
        accepted = np.flatnonzero(_resolve_batch(cand, dist_mm))[:need]
        k = len(accepted)
        pts[n : n + k] = cand[accepted]
        grid[by[free[accepted]] + pad, bx[free[accepted]] + pad] = np.arange(n, n + k)
        n += k
        rate = max(k / m, 1e-9)
        survival = len(free) / m
        # Refine when the candidates still to draw cost more than refining the live cells.
        if n < n_target and need / max(survival, 1e-12) > 4 * len(live_x):
            level += 1
            h = cell / (1 << level)
            xs = (2 * live_x[:, None] + np.array([0, 1, 0, 1])).ravel()
            ys = (2 * live_y[:, None] + np.array([0, 0, 1, 1])).ravel()
            keep = np.empty(len(xs), dtype=bool)
            step = max(1, _PATCH_ELEMENTS // len(_NEIGHBOURS))
            for a in range(0, len(xs), step):
                xa, ya = xs[a : a + step], ys[a : a + step]
                idx, q = near(xa >> level, ya >> level)
                xl, yl = x0 + xa * h, y0 + ya * h
                dxl, dyl = q[..., 0] - xl[:, None], q[..., 1] - yl[:, None]
                far2 = np.maximum(dxl**2, (dxl - h) ** 2) + np.maximum(dyl**2, (dyl - h) ** 2)
                covered = ((idx >= 0) & (far2 < d2)).any(axis=1)  # all 4 corners within D
                keep[a : a + step] = ~covered & (xl <= x0 + sx) & (yl <= y0 + sy)
            live_x, live_y = xs[keep], ys[keep]
            rate = 1.0
    return pts[:n_target]


@lru_cache(maxsize=4)
def _random_dot_centers(
    size_mm: tuple[float, float], n_dots: int, dist_mm: float, seed: int
) -> FloatArray:
    """Cached, read-only :func:`_random_sequential_addition`."""
    pts = _random_sequential_addition(size_mm, n_dots, dist_mm, seed)
    pts.flags.writeable = False
    return pts


@dataclass(frozen=True)
class RandomDots:
    """Random dot pattern: transparent dots on black (dots = 1, background = 0).

    Dots of equal diameter are placed by random sequential addition: centres
    uniform over the pattern extent, each kept only if its edge is at least
    ``min_spacing_frac * dot_diameter_mm`` from every other dot's edge, until
    ``N = round(density * A / (pi d^2 / 4))`` dots are placed (``A`` the
    pattern area, ``d`` the dot diameter). Dots near the edge extend past it
    and are clipped, so the rasterised coverage falls short of ``density``:
    by ``density * d P / (3 pi A)`` for uniform centres (``P`` the
    perimeter), about twice that because random sequential addition packs
    centres more densely along a hard edge. Measured: 0.39948 for the
    default 120 mm pattern, 0.39713 for 20 mm.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y), centred on the origin (mm).
    density : float
        Fraction of the area covered by dots, ``0 < density < 0.55`` and
        below the jamming limit ``0.547 / (1 + min_spacing_frac)**2`` of random
        sequential addition (0.5156 for the default spacing).
    dot_diameter_mm : float
        Dot diameter ``d`` (mm).
    min_spacing_frac : float
        Minimum gap between the edges of two dots as a fraction of ``d``: any
        two centres are at least ``d * (1 + min_spacing_frac)`` apart.
    seed : int
        Seed of ``np.random.default_rng``: equal settings give identical dots.

    Examples
    --------
    >>> dots = RandomDots(size_mm=(5.0, 5.0), seed=1)
    >>> dots.dot_centers_mm().shape
    (318, 2)
    >>> dots.rasterize(0.05).shape
    (100, 100)
    """

    kind: ClassVar[str] = "random_dots"

    size_mm: tuple[float, float] = (120.0, 120.0)
    density: float = 0.40
    dot_diameter_mm: float = REFERENCE_DOT_MM
    min_spacing_frac: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        c = type(self).__name__
        store(self, "size_mm", real_pair(field(self, "size_mm"), self.size_mm, unit="mm", gt=0.0,
                                         names="(size_x, size_y)"))
        density = real(field(self, "density"), self.density, gt=0.0, lt=0.55)
        d = real(field(self, "dot_diameter_mm"), self.dot_diameter_mm, unit="mm", gt=0.0,
                 lt=min(self.size_mm))
        s = real(field(self, "min_spacing_frac"), self.min_spacing_frac, ge=0.0, le=10.0)
        seed = integer(field(self, "seed"), self.seed, ge=0)
        store(self, "density", density)
        store(self, "dot_diameter_mm", d)
        store(self, "min_spacing_frac", s)
        store(self, "seed", seed)
        limit = RSA_JAMMING_COVERAGE / (1 + s) ** 2
        if density >= limit:
            raise ValueError(
                f"{c}.density={self.density!r} cannot be reached: random sequential addition "
                f"jams near 0.547/(1 + min_spacing_frac)^2 = {limit:.4f} coverage with "
                f"min_spacing_frac={s:g}; allowed 0 < density < {limit:.4f} (fraction of area)"
            )
        n = self.n_dots
        if not 1 <= n <= _MAX_DOTS:
            raise ValueError(
                f"{c}.density={self.density!r} gives {n} dots of {d:g} mm on "
                f"{self.size_mm[0]:g} x {self.size_mm[1]:g} mm; allowed 1 to {_MAX_DOTS} dots"
            )

    @property
    def n_dots(self) -> int:
        """Number of dots ``round(density * A / (pi d^2 / 4))``."""
        area = self.size_mm[0] * self.size_mm[1]
        return round(self.density * area / (math.pi * self.dot_diameter_mm**2 / 4))

    @property
    def min_center_distance_mm(self) -> float:
        """Smallest allowed distance between two dot centres, ``d (1 + min_spacing_frac)`` (mm)."""
        return self.dot_diameter_mm * (1 + self.min_spacing_frac)

    def dot_centers_mm(self) -> FloatArray:
        """Dot centres, computed once per settings and cached.

        Returns
        -------
        ndarray, shape (n_dots, 2), read-only
            Centres (x, y) in mm, inside the pattern extent, in order of placement.

        Raises
        ------
        ValueError
            If random sequential addition saturates (jams) before ``n_dots``
            dots are placed.
        """
        try:
            return _random_dot_centers(
                self.size_mm, self.n_dots, self.min_center_distance_mm, self.seed
            )
        except _Jammed as jam:
            area = self.size_mm[0] * self.size_mm[1]
            reached = jam.placed * math.pi * self.dot_diameter_mm**2 / 4 / area
            raise ValueError(
                f"RandomDots.density={self.density!r} cannot be reached: random sequential "
                f"addition jammed after {jam.placed} of {self.n_dots} dots (coverage "
                f"{reached:.4f}; it jams near 0.547/(1 + min_spacing_frac)^2 = "
                f"{RSA_JAMMING_COVERAGE / (1 + self.min_spacing_frac) ** 2:.4f}); "
                "lower density or min_spacing_frac"
            ) from None

    def rasterize(self, texel_mm: float, *, dot_scale: float = 1.0) -> NDArray[np.float32]:
        """Exact texel coverage of the dots (1 = dot, transmitting; 0 = black).

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see :mod:`fslab.render.patterns` for the
            array convention and the effective texel.
        dot_scale : float
            The dots as printed: this many times the designed diameter about the
            designed centres (a print's dot gain), > 0. Dots grown into a neighbour
            (``dot_scale > 1 + min_spacing_frac``) merge: a texel's coverage is the
            sum of the dots' up to 1, exact where the overlap covers whole texels.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Area fraction of each texel covered by dots, in [0, 1].
        """
        scale = real("dot_scale", dot_scale, gt=0.0, le=10.0)
        shape = raster_shape(self.size_mm, texel_mm)
        centers = self.dot_centers_mm()
        radii = np.full(len(centers), scale * self.dot_diameter_mm / 2)
        return _disc_coverage(centers, radii, self.size_mm, shape)

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self.kind, self)
