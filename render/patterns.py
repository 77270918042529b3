"""Backdrop textures for the backlit pattern plane z = 0.

Pure numpy/scipy; no Mitsuba. Three patterns, each a frozen, validated
dataclass with a ``kind`` and a ``size_mm`` (full extent, centred on the
origin):

- :class:`RandomDots` -- the thesis pattern: transparent dots on black;
- :class:`Checkerboard` -- squares of side ``period_mm / 2``;
- :class:`CalibrationTarget` -- the thesis calibration target: black dots on a
  light background, with an origin/axis marker.

Coordinates are in mm with the origin at the pattern centre, x to the right,
y up (z up, toward the cameras).

Array convention
----------------
``rasterize(texel_mm)`` returns a float32 array of shape ``(ny, nx)`` with

- ``nx = round(size_x / texel_mm)``, ``ny = round(size_y / texel_mm)``
  (Python's ``round``; at least 1). The *effective* texel is
  ``size_x / nx`` by ``size_y / ny``, so the array spans ``size_mm`` exactly
  (it can differ from ``texel_mm`` by up to half a texel over the whole
  extent, and the two axes can differ slightly);
- element ``[i, j]`` is the texel whose centre lies at
  ``x = -size_x/2 + (j + 0.5) * size_x/nx``,
  ``y = -size_y/2 + (i + 0.5) * size_y/ny``:
  columns increase with +x, and **row 0 is the lowest y** (the array is a map
  of the plane seen from above with the origin at the bottom left; display it
  with ``origin="lower"``). :func:`texel_centers_mm` gives these coordinates.
- the value of a texel is the **area fraction** of the texel that transmits
  light (1 = light, 0 = black): the pattern box-filtered over the texel.

Accuracy: the coverage is computed analytically, not by supersampling. A
disc's coverage of a texel is the exact area of the disc-rectangle
intersection (closed form, inclusion-exclusion over the texel corners), and
the checkerboard's is the exact integral of its separable square wave. The
only errors are float64 round-off (< 1e-9 of a texel) and the final rounding
to float32 (< 6e-8), far below the 1/32 that a 4x4 supersampling would give.
Dots never overlap, so coverages of dots that share a texel add exactly.
Dots extending past the pattern edge are clipped exactly.

Speed: dots are stamped as per-dot patches, vectorised over dots, in row
bands, so the working memory is bounded (a few tens of MB besides the output
array). The thesis pattern (120 x 120 mm, 0.2 mm dots, 40 %) at a texel of
0.013 mm (9231 x 9231 texels, 183 346 dots) takes about 1.5 s to place the
dots and 4 s to rasterise on one core, with a peak memory under 0.5 GB.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from numbers import Integral, Real
from typing import Any, ClassVar, TypeAlias

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

__all__ = [
    "MAX_TEXELS",
    "PATTERN_KINDS",
    "RSA_JAMMING_COVERAGE",
    "CalibrationTarget",
    "Checkerboard",
    "Pattern",
    "RandomDots",
    "pattern_from_config",
    "raster_shape",
    "texel_centers_mm",
]

FloatArray = NDArray[np.float64]

#: Largest raster ``rasterize`` accepts (ny * nx texels; 1.6 GB as float32).
MAX_TEXELS = 400_000_000

#: Saturation coverage of random sequential addition of equal discs in the
#: plane (Feder 1980; Hinrichsen, Feder & Jossang 1986: 0.5472).
RSA_JAMMING_COVERAGE = 0.547

_MAX_DOTS = 20_000_000  # RandomDots: at most this many dots (320 MB of centres)
_PATCH_ELEMENTS = 1 << 20  # corner values per stamping chunk (8 MB per float64 array)
_BAND_ELEMENTS = 1 << 23  # texels per row band of the accumulator (64 MB as float64)
_RSA_BATCH = 65536  # candidates per random-sequential-addition batch
_RSA_MAX_LEVEL = 40  # cell refinements before the remaining free area counts as none


# ----------------------------------------------------------------------------- validation


def _fail(cls: str, name: str, value: object, allowed: str) -> ValueError:
    return ValueError(f"{cls}.{name}={value!r} is out of range: allowed {allowed}")


def _real(cls: str, name: str, value: object, allowed: str) -> float:
    """``value`` as a finite float, else the field's ValueError."""
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
        raise _fail(cls, name, value, allowed)
    return float(value)


def _integer(cls: str, name: str, value: object, allowed: str) -> int:
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise _fail(cls, name, value, allowed)
    return int(value)


def _size(cls: str, value: object) -> tuple[float, float]:
    allowed = "two finite values > 0 (mm), (size_x, size_y)"
    if isinstance(value, str | bytes) or not isinstance(value, Sequence) or len(value) != 2:
        raise _fail(cls, "size_mm", value, allowed)
    sx, sy = (_real(cls, "size_mm", v, allowed) for v in value)
    if not (sx > 0 and sy > 0):
        raise _fail(cls, "size_mm", value, allowed)
    return (sx, sy)


def _set(obj: object, name: str, value: object) -> None:
    """Store a normalised field value on a frozen dataclass (in ``__post_init__`` only)."""
    object.__setattr__(obj, name, value)


# ----------------------------------------------------------------------------- raster grid


def raster_shape(size_mm: tuple[float, float], texel_mm: float) -> tuple[int, int]:
    """Shape ``(ny, nx)`` of the raster of a pattern of extent ``size_mm``.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y) in mm.
    texel_mm : float
        Requested texel size (mm); the effective texel is ``size / n``.

    Returns
    -------
    (int, int)
        ``(round(size_y / texel_mm), round(size_x / texel_mm))``, each at least 1.

    Raises
    ------
    ValueError
        If ``texel_mm`` is not a finite positive number or the raster would
        exceed :data:`MAX_TEXELS`.
    """
    t = _real("rasterize", "texel_mm", texel_mm, "texel_mm > 0 (mm)")
    if not t > 0:
        raise _fail("rasterize", "texel_mm", texel_mm, "texel_mm > 0 (mm)")
    sx, sy = size_mm
    nx = max(1, round(sx / t))
    ny = max(1, round(sy / t))
    if nx * ny > MAX_TEXELS:
        raise ValueError(
            f"rasterize.texel_mm={texel_mm!r} is out of range: it gives {ny} x {nx} texels for "
            f"size_mm={size_mm}; allowed at most {MAX_TEXELS} texels "
            f"(texel_mm >= {math.sqrt(sx * sy / MAX_TEXELS):.3g} mm)"
        )
    return ny, nx


def texel_centers_mm(
    size_mm: tuple[float, float], texel_mm: float
) -> tuple[FloatArray, FloatArray]:
    """Coordinates of the texel centres of a raster (see the module docstring).

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y) in mm, centred on the origin.
    texel_mm : float
        Requested texel size (mm).

    Returns
    -------
    x : ndarray, shape (nx,)
        x of the centre of column ``j`` (mm), increasing.
    y : ndarray, shape (ny,)
        y of the centre of row ``i`` (mm), increasing: row 0 is the lowest y.
    """
    ny, nx = raster_shape(size_mm, texel_mm)
    sx, sy = size_mm
    x = -sx / 2 + (np.arange(nx, dtype=np.float64) + 0.5) * (sx / nx)
    y = -sy / 2 + (np.arange(ny, dtype=np.float64) + 0.5) * (sy / ny)
    return x, y


# ----------------------------------------------------------------------------- disc coverage


def _corner_areas(
    edges: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per-edge terms of the disc-quadrant area (see :func:`_disc_patch_coverage`).

    Parameters
    ----------
    edges : ndarray, shape (k, m)
        Texel-edge coordinates relative to each disc centre (mm).
    r : ndarray, shape (k, 1)
        Disc radii (mm).

    Returns
    -------
    sign, u, g, w : ndarray, shape (k, m)
        ``sign(e)``, ``u = min(|e|, r)``, ``g = G(u)`` and
        ``w = u * x_u - G(x_u)`` with ``x_u = sqrt(r^2 - u^2)``, where
        ``G(x) = integral_0^x sqrt(r^2 - t^2) dt``.
    """
    r2 = r * r
    u = np.minimum(np.abs(edges), r)
    root = np.sqrt(np.maximum(r2 - u * u, 0.0))  # x_u = sqrt(r^2 - u^2)
    asin_u = np.arcsin(np.clip(u / r, 0.0, 1.0))
    g = 0.5 * (u * root + r2 * asin_u)
    # G(x_u) = 0.5 * (x_u * u + r^2 * asin(x_u / r)), asin(x_u / r) = pi/2 - asin(u / r)
    w = u * root - 0.5 * (root * u + r2 * (0.5 * np.pi - asin_u))
    return np.sign(edges), u, g, w


def _disc_patch_coverage(x_edges: FloatArray, y_edges: FloatArray, r: FloatArray) -> FloatArray:
    """Exact areas of disc-texel intersections over per-disc texel patches.

    The area of a disc of radius ``r`` (centred at 0) inside the corner
    rectangle ``0 <= X <= a, 0 <= Y <= b`` (``a, b >= 0``, clipped to ``r``) is
    ``Q(a, b) = a b`` if ``a^2 + b^2 <= r^2``, else
    ``b x_b + G(a) - G(x_b)`` with ``x_b = sqrt(r^2 - b^2)``. With the signed
    version ``Q_s(a, b) = sign(a) sign(b) Q(|a|, |b|)`` (an antiderivative of
    the disc's indicator in both variables), a texel's area is the
    inclusion-exclusion of ``Q_s`` over its four corners.

    Parameters
    ----------
    x_edges : ndarray, shape (k, mx + 1)
        Column-edge x coordinates relative to each disc centre (mm).
    y_edges : ndarray, shape (k, my + 1)
        Row-edge y coordinates relative to each disc centre (mm).
    r : ndarray, shape (k,)
        Disc radii (mm).

    Returns
    -------
    ndarray, shape (k, my, mx)
        Intersection areas (mm^2).
    """
    rr = r[:, None]
    sa, ua, ga, _ = _corner_areas(x_edges, rr)
    sb, ub, _, wb = _corner_areas(y_edges, rr)
    a = ua[:, None, :]
    b = ub[:, :, None]
    inside = a * a + b * b <= (rr * rr)[:, :, None]
    q = np.where(inside, a * b, wb[:, :, None] + ga[:, None, :])
    q *= sb[:, :, None] * sa[:, None, :]
    return q[:, 1:, 1:] - q[:, :-1, 1:] - q[:, 1:, :-1] + q[:, :-1, :-1]


def _disc_coverage(
    centers_mm: FloatArray,
    radii_mm: FloatArray,
    size_mm: tuple[float, float],
    shape: tuple[int, int],
) -> NDArray[np.float32]:
    """Rasterise non-overlapping discs as exact texel coverage fractions.

    Parameters
    ----------
    centers_mm : ndarray, shape (n, 2)
        Disc centres (x, y) in mm.
    radii_mm : ndarray, shape (n,)
        Disc radii (mm), > 0. The discs must not overlap (coverages add).
    size_mm : (float, float)
        Raster extent, centred on the origin (mm).
    shape : (int, int)
        Raster shape ``(ny, nx)`` (module docstring convention).

    Returns
    -------
    ndarray, shape (ny, nx), float32
        Fraction of each texel covered by discs, in [0, 1]; discs are clipped
        at the raster edge.
    """
    ny, nx = shape
    sx, sy = size_mm
    tx, ty = sx / nx, sy / ny
    out = np.zeros((ny, nx), dtype=np.float32)
    if len(radii_mm) == 0:
        return out
    cx = np.asarray(centers_mm[:, 0], dtype=np.float64)
    cy = np.asarray(centers_mm[:, 1], dtype=np.float64)
    r = np.asarray(radii_mm, dtype=np.float64)
    rmax = float(r.max())
    mx = math.ceil(2 * rmax / tx) + 1  # texels a patch spans, whatever its alignment
    my = math.ceil(2 * rmax / ty) + 1
    j0 = np.floor((cx - r + sx / 2) / tx).astype(np.int64)
    i0 = np.floor((cy - r + sy / 2) / ty).astype(np.int64)
    keep = (j0 < nx) & (j0 + mx > 0) & (i0 < ny) & (i0 + my > 0)
    order = np.flatnonzero(keep)[np.argsort(i0[keep], kind="stable")]
    cx, cy, r, j0, i0 = cx[order], cy[order], r[order], j0[order], i0[order]
    texel_area = tx * ty
    kx = np.arange(mx + 1)
    ky = np.arange(my + 1)
    chunk = max(1, _PATCH_ELEMENTS // ((mx + 1) * (my + 1)))
    band = max(my, min(max(256, 4 * my), _BAND_ELEMENTS // nx))
    for r0 in range(0, ny, band):
        r1 = min(ny, r0 + band)
        lo = int(np.searchsorted(i0, r0 - my, side="right"))  # patches reaching row r0
        hi = int(np.searchsorted(i0, r1, side="left"))  # patches starting before r1
        if hi <= lo:
            continue
        acc = np.zeros((r1 - r0) * nx, dtype=np.float64)
        for c0 in range(lo, hi, chunk):
            s = slice(c0, min(hi, c0 + chunk))
            cols = j0[s, None] + kx  # (k, mx + 1) column-edge indices
            rows = i0[s, None] + ky  # (k, my + 1) row-edge indices
            area = _disc_patch_coverage(
                -sx / 2 + cols * tx - cx[s, None], -sy / 2 + rows * ty - cy[s, None], r[s]
            )
            cols, rows = cols[:, :-1], rows[:, :-1]
            ok = ((rows >= r0) & (rows < r1))[:, :, None] & ((cols >= 0) & (cols < nx))[:, None, :]
            flat = (rows - r0)[:, :, None] * nx + cols[:, None, :]
            acc += np.bincount(flat[ok], weights=area[ok], minlength=acc.size)
        acc /= texel_area
        np.clip(acc, 0.0, 1.0, out=acc)
        out[r0:r1] = acc.reshape(r1 - r0, nx)
    return out


# ----------------------------------------------------------------------------- random dots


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
    dot_diameter_mm: float = 0.2
    min_spacing_frac: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        c = type(self).__name__
        _set(self, "size_mm", _size(c, self.size_mm))
        dens = "0 < density < 0.55 (fraction of area)"
        density = _real(c, "density", self.density, dens)
        if not 0 < density < 0.55:
            raise _fail(c, "density", self.density, dens)
        d_allowed = f"0 < dot_diameter_mm < {min(self.size_mm):g} (mm; smaller than size_mm)"
        d = _real(c, "dot_diameter_mm", self.dot_diameter_mm, d_allowed)
        if not 0 < d < min(self.size_mm):
            raise _fail(c, "dot_diameter_mm", self.dot_diameter_mm, d_allowed)
        s_allowed = "0 <= min_spacing_frac <= 10 (fraction of the dot diameter)"
        s = _real(c, "min_spacing_frac", self.min_spacing_frac, s_allowed)
        if not 0 <= s <= 10:
            raise _fail(c, "min_spacing_frac", self.min_spacing_frac, s_allowed)
        seed = _integer(c, "seed", self.seed, "integers >= 0")
        if seed < 0:
            raise _fail(c, "seed", self.seed, "integers >= 0")
        _set(self, "density", density)
        _set(self, "dot_diameter_mm", d)
        _set(self, "min_spacing_frac", s)
        _set(self, "seed", seed)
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

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the dots (1 = dot, transmitting; 0 = black).

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see the module docstring for the
            array convention and the effective texel.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Area fraction of each texel covered by dots, in [0, 1].
        """
        shape = raster_shape(self.size_mm, texel_mm)
        centers = self.dot_centers_mm()
        radii = np.full(len(centers), self.dot_diameter_mm / 2)
        return _disc_coverage(centers, radii, self.size_mm, shape)

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self)


# ----------------------------------------------------------------------------- checkerboard


def _square_wave_mean(edges: FloatArray, half_mm: float) -> FloatArray:
    """Mean over each interval ``[edges[k], edges[k+1]]`` of the square wave
    ``+1`` on ``[0, h)``, ``-1`` on ``[h, 2h)`` (period ``2h``)."""
    h = half_mm
    tri = h - np.abs(np.mod(edges, 2 * h) - h)  # antiderivative of the square wave
    return np.diff(tri) / np.diff(edges)


@dataclass(frozen=True)
class Checkerboard:
    """Checkerboard of squares of side ``period_mm / 2``, alternately 1 and 0.

    Four squares meet at the origin; the square in the quadrant x > 0, y > 0
    is light (1), so light squares are those with
    ``floor(2x / period) + floor(2y / period)`` even.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y), centred on the origin (mm).
    period_mm : float
        Period of the pattern along x and y (two squares), > 0 (mm).
    """

    kind: ClassVar[str] = "checkerboard"

    size_mm: tuple[float, float] = (120.0, 120.0)
    period_mm: float = 1.0

    def __post_init__(self) -> None:
        c = type(self).__name__
        _set(self, "size_mm", _size(c, self.size_mm))
        allowed = "period_mm > 0 (mm)"
        p = _real(c, "period_mm", self.period_mm, allowed)
        if not p > 0:
            raise _fail(c, "period_mm", self.period_mm, allowed)
        _set(self, "period_mm", p)

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the light squares.

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see the module docstring.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Light area fraction of each texel, in [0, 1].
        """
        ny, nx = raster_shape(self.size_mm, texel_mm)
        sx, sy = self.size_mm
        h = self.period_mm / 2
        ex = -sx / 2 + np.arange(nx + 1, dtype=np.float64) * (sx / nx)
        ey = -sy / 2 + np.arange(ny + 1, dtype=np.float64) * (sy / ny)
        wx = _square_wave_mean(ex, h).astype(np.float32)
        wy = _square_wave_mean(ey, h).astype(np.float32)
        # light = (1 + s(x) s(y)) / 2, and the box filter of s(x) s(y) is separable
        out = np.multiply.outer(wy, wx)
        out += 1.0
        out *= 0.5
        np.clip(out, 0.0, 1.0, out=out)
        return out

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self)


# ----------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class CalibrationTarget:
    """Calibration target: black dots on a light background (background 1, dots 0).

    A ``rows x cols`` grid of dots at ``pitch_mm`` centred on the origin, the
    centre dot at (0, 0). With ``marker=True`` two dots fix the origin and the
    axes, so that the grid can be indexed without clicking:

    - the **origin** dot (0, 0) has diameter ``2 * dot_diameter_mm``;
    - the **+x** dot (``pitch_mm``, 0), one step along +x, has diameter
      ``1.5 * dot_diameter_mm``;
    - all other dots have ``dot_diameter_mm``.

    +y then follows from right-handedness with z up (toward the cameras):
    seen from above, +y is +x turned 90 degrees counter-clockwise.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y), centred on the origin (mm); the grid
        with its dots must fit inside.
    rows, cols : int
        Number of dot rows (along y) and columns (along x): odd, >= 3.
    dot_diameter_mm : float
        Diameter of the ordinary dots (mm).
    pitch_mm : float
        Centre distance between neighbouring dots (mm); more than
        ``2 * dot_diameter_mm`` with the marker (the origin dot is doubled),
        more than ``dot_diameter_mm`` without.
    marker : bool
        Enlarge the origin and +x dots as described above.
    """

    kind: ClassVar[str] = "calibration_target"
    #: Diameter of the origin dot relative to ``dot_diameter_mm``.
    origin_marker_scale: ClassVar[float] = 2.0
    #: Diameter of the +x dot relative to ``dot_diameter_mm``.
    axis_marker_scale: ClassVar[float] = 1.5

    size_mm: tuple[float, float] = (120.0, 120.0)
    rows: int = 23
    cols: int = 23
    dot_diameter_mm: float = 1.0
    pitch_mm: float = 5.0
    marker: bool = True

    def __post_init__(self) -> None:
        c = type(self).__name__
        _set(self, "size_mm", _size(c, self.size_mm))
        for name in ("rows", "cols"):
            value = getattr(self, name)
            allowed = f"odd integers >= 3 ({name[:-1]} count)"
            n = _integer(c, name, value, allowed)
            if n < 3 or n % 2 == 0:
                raise _fail(c, name, value, allowed)
            _set(self, name, n)
        d_allowed = "dot_diameter_mm > 0 (mm)"
        d = _real(c, "dot_diameter_mm", self.dot_diameter_mm, d_allowed)
        if not d > 0:
            raise _fail(c, "dot_diameter_mm", self.dot_diameter_mm, d_allowed)
        if not isinstance(self.marker, bool | np.bool_):
            raise _fail(c, "marker", self.marker, "True or False")
        _set(self, "marker", bool(self.marker))
        factor = self.origin_marker_scale if self.marker else 1.0
        p_allowed = (
            f"pitch_mm > {factor:g} x dot_diameter_mm = {factor * d:g} mm (dots must not overlap"
            + ("; the origin marker dot has twice the diameter)" if self.marker else ")")
        )
        p = _real(c, "pitch_mm", self.pitch_mm, p_allowed)
        if not p > factor * d:
            raise _fail(c, "pitch_mm", self.pitch_mm, p_allowed)
        _set(self, "dot_diameter_mm", d)
        _set(self, "pitch_mm", p)
        pts = self.grid_points_mm()
        rad = self.dot_diameters_mm() / 2
        need_x = 2 * float(np.max(np.abs(pts[:, 0]) + rad))
        need_y = 2 * float(np.max(np.abs(pts[:, 1]) + rad))
        if need_x > self.size_mm[0] or need_y > self.size_mm[1]:
            raise ValueError(
                f"{c}.size_mm={self.size_mm} is too small: the {self.rows} x {self.cols} grid "
                f"(pitch {p:g} mm, dots {d:g} mm) spans {need_x:g} x {need_y:g} mm and does not "
                f"fit; allowed size_mm >= ({need_x:g}, {need_y:g}) (mm), or fewer rows/cols"
            )

    def grid_points_mm(self) -> FloatArray:
        """Object coordinates of the dot centres on the plane z = 0.

        Returns
        -------
        ndarray, shape (rows * cols, 2)
            (x, y) in mm, row-major: point ``k = i * cols + j`` has
            ``y = (i - (rows - 1)/2) * pitch`` (rows in increasing y) and
            ``x = (j - (cols - 1)/2) * pitch`` (increasing x within a row).
            The origin dot is ``k = (rows // 2) * cols + cols // 2``; the +x
            marker dot is the next one.
        """
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_mm
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.pitch_mm
        yy, xx = np.meshgrid(y, x, indexing="ij")
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def dot_diameters_mm(self) -> FloatArray:
        """Diameter of each dot, in the order of :meth:`grid_points_mm`.

        Returns
        -------
        ndarray, shape (rows * cols,)
            Diameters (mm): ``dot_diameter_mm`` except the marker dots.
        """
        dia = np.full(self.rows * self.cols, self.dot_diameter_mm)
        if self.marker:
            origin = (self.rows // 2) * self.cols + self.cols // 2
            dia[origin] *= self.origin_marker_scale
            dia[origin + 1] *= self.axis_marker_scale
        return dia

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the light background (dots are 0).

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see the module docstring.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Light area fraction of each texel (1 minus the dot coverage), in [0, 1].
        """
        shape = raster_shape(self.size_mm, texel_mm)
        dots = _disc_coverage(
            self.grid_points_mm(), self.dot_diameters_mm() / 2, self.size_mm, shape
        )
        np.subtract(np.float32(1.0), dots, out=dots)
        return dots

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self)


# ----------------------------------------------------------------------------- registry

Pattern: TypeAlias = RandomDots | Checkerboard | CalibrationTarget

#: Pattern kind -> class.
PATTERN_KINDS: dict[str, type[Pattern]] = {
    cls.kind: cls for cls in (RandomDots, Checkerboard, CalibrationTarget)
}


def _to_config(pattern: Pattern) -> dict[str, Any]:
    fields = {f.name: getattr(pattern, f.name) for f in dataclasses.fields(pattern)}
    return {"kind": pattern.kind, **fields}


def pattern_from_config(kind: str, **fields: Any) -> Pattern:
    """Build a pattern from its kind and fields (e.g. a scene file's ``[pattern]`` table).

    Parameters
    ----------
    kind : str
        One of :data:`PATTERN_KINDS` (``"random_dots"``, ``"checkerboard"``,
        ``"calibration_target"``).
    **fields
        The class's fields; omitted ones take their defaults. Sequences (e.g.
        ``size_mm = [100, 100]`` from TOML) are accepted.

    Returns
    -------
    Pattern
        The validated pattern.

    Raises
    ------
    ValueError
        For an unknown kind or field, or a field out of range.

    Examples
    --------
    >>> pattern_from_config("checkerboard", size_mm=[10, 10], period_mm=2.0)
    Checkerboard(size_mm=(10.0, 10.0), period_mm=2.0)
    """
    cls = PATTERN_KINDS.get(kind)
    if cls is None:
        raise ValueError(
            f"pattern.kind={kind!r} is unknown: allowed {', '.join(repr(k) for k in PATTERN_KINDS)}"
        )
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(fields) - set(names))
    if unknown:
        raise ValueError(
            f"pattern.{unknown[0]} is not a field of kind {kind!r}: allowed {', '.join(names)}"
        )
    return cls(**fields)
