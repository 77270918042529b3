"""Vector validation: normalized median test and replacement of outliers.

The normalized median test of Westerweel & Scarano (2005, Exp. Fluids 39,
1096-1100) compares each vector with the median of its neighbours, scaled by
the median residual of those neighbours::

    r0* = |U0 - Um| / (rm + eps),   rm = median_i |Ui - Um|

for each component (``Um``: median of the neighbours, centre excluded).  The
two components are combined as ``sqrt(r_u*² + r_v*²)``; a vector is an outlier
when that exceeds the threshold (2 with eps = 0.1 px and a 3 x 3 neighbourhood
in the paper) and, by default, also disagrees with a curvature-exact
reference built from its neighbours (see ``normalized_median_test``).  NaN
entries (masked windows, earlier outliers) are ignored as neighbours and never
flagged.  At the edge of the grid the neighbourhood is
completed by linear extrapolation (odd reflection), see ``_neighbours``; at the
rim of an interior masked region it is not (one-sided neighbourhood).

All functions work on ``(ny, nx)`` fields in px and are vectorised over the grid.
"""

from __future__ import annotations

import warnings

import numpy as np
import numpy.typing as npt
from scipy import ndimage

# The compiled kernel (numba) is imported where it runs: importing this module does not
# load numba.

__all__ = [
    "curvature_estimate",
    "directional_estimates",
    "fill_nan",
    "iterative_median_test",
    "normalized_median_test",
    "replace_outliers",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
#: Fewest neighbours with both components finite for a vector to be tested (fewer: kept).
_MIN_NEIGHBOURS = 3

#: Grid points as (row indices, column indices).
_Points = tuple[npt.NDArray[np.intp], ...]


def _neighbours(field: FloatArray, radius: int, points: _Points | None = None) -> FloatArray:
    """Stack the ``(2r+1)² - 1`` neighbours of every grid point: ``(ny, nx, K)``, or of the
    grid points ``points`` only: ``(n_points, K)``.

    Beyond the grid edge the field is continued by odd reflection,
    ``u(-k) = 2 u(0) - u(k)`` (linear extrapolation), so a vector on the edge of
    a smooth gradient sees a neighbourhood as balanced as an interior one; with
    NaN padding instead, three of its five neighbours would lie up-gradient and
    the test would flag every edge vector of a strong gradient.  Axes shorter
    than ``radius + 1`` are padded with NaN.
    """
    ny, nx = field.shape
    f = _odd_pad(field, radius)
    steps = [(dy, dx) for dy in range(-radius, radius + 1) for dx in range(-radius, radius + 1)
             if (dy, dx) != (0, 0)]
    if points is not None:
        return np.stack([f[radius + dy + points[0], radius + dx + points[1]]
                         for dy, dx in steps], axis=-1)
    return np.stack([f[radius + dy : radius + dy + ny, radius + dx : radius + dx + nx]
                     for dy, dx in steps], axis=-1)


def _nanmedian_last(a: FloatArray) -> FloatArray:
    """Median over the last axis ignoring NaN (NaN where all are NaN), as ``np.nanmedian``.

    The axis is short here (the 8-24 neighbours of a grid point): a compiled kernel
    (:func:`fslab.reconstruct._validation_kernels.nanmedian_rows`, without the GIL) sorts each
    row's finite entries and reads the middle; the results are bit for bit those of
    ``np.nanmedian``.
    """
    from fslab.reconstruct._validation_kernels import nanmedian_rows

    arr = np.asarray(a, dtype=np.float64)
    flat = np.ascontiguousarray(arr.reshape(-1, arr.shape[-1]))
    out: FloatArray = nanmedian_rows(flat).reshape(arr.shape[:-1])
    return out


def normalized_median_test(
    u: FloatArray,
    v: FloatArray,
    *,
    threshold: float = 2.0,
    eps_px: float = 0.1,
    radius: int = 1,
    min_neighbours: int = _MIN_NEIGHBOURS,
    curvature_check: bool = True,
) -> BoolArray:
    """Flag outliers with the normalized median test (Westerweel & Scarano 2005).

    Parameters
    ----------
    u, v : (ny, nx) float
        Displacement components (px); NaN = no vector.
    threshold : float
        Normalised residual above which a vector is an outlier (paper: 2).
    eps_px : float
        Acceptable fluctuation level (px) added to the median residual (paper: 0.1).
    radius : int
        Neighbourhood half-size: 1 gives the 3 x 3 neighbourhood.
    min_neighbours : int
        Vectors with fewer valid neighbours are not tested (not flagged).
    curvature_check : bool
        Confirm each flagged vector against a curvature-exact reference: the
        :func:`curvature_estimate` built from the unflagged vectors, with the same normalisation
        ``rm + eps``.  A vector that
        agrees with it (normalised residual <= threshold) is kept.  The plain
        3 x 3 median is biased at the crest of a smooth wave by the
        neighbour-to-neighbour curvature, which on clean data exceeds
        ``threshold * eps`` (0.2 px) once a wave of a few px amplitude is
        sampled with fewer than ~15 points per wavelength; without the check
        every crest would be "replaced" by a worse value.  A true outlier
        disagrees with both references and stays flagged, clusters included
        (their members are excluded from the second reference as long as
        another line through the point is left).

    Returns
    -------
    (ny, nx) bool
        True = outlier.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    scores = _Scores(u.shape)
    scores.update(u, v, radius, eps_px, None)
    return scores.flag(u, v, threshold, min_neighbours, curvature_check)


class _Scores:
    """The normalized median test's residuals of every grid point: the score
    ``r_u*² + r_v*²``, the normalisations ``rm + eps`` and the count of neighbours with
    both components finite, computed by one compiled pass (without the GIL) over the
    grid or over the points near those that changed."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.score = np.empty(shape)
        self.norm_u = np.empty(shape)
        self.norm_v = np.empty(shape)
        self.count = np.empty(shape, dtype=np.int64)

    def update(self, u: FloatArray, v: FloatArray, radius: int, eps_px: float,
               changed: BoolArray | None) -> None:
        """Recompute at every point (``changed`` None), or only at the points within
        ``radius`` of a ``changed`` one: the rest see the same neighbours (the odd
        reflection beyond the edge included) and keep their values, bit for bit."""
        from fslab.reconstruct._validation_kernels import median_test_scores

        todo = (np.ones(u.shape, dtype=bool) if changed is None else ndimage.binary_dilation(
            changed, structure=np.ones((2 * radius + 1, 2 * radius + 1), dtype=bool)))
        median_test_scores(_odd_pad(u, radius), _odd_pad(v, radius),
                           radius, float(eps_px), todo, self.score, self.norm_u,
                           self.norm_v, self.count)

    def flag(self, u: FloatArray, v: FloatArray, threshold: float, min_neighbours: int,
             curvature_check: bool) -> BoolArray:
        """The outliers of :func:`normalized_median_test` from these residuals."""
        with np.errstate(invalid="ignore"):
            bad = np.sqrt(self.score) > threshold
        bad &= np.isfinite(u) & np.isfinite(v) & (self.count >= min_neighbours)
        if curvature_check and bad.any():
            bad &= ~_agrees_with_a_line(u, v, bad, self.norm_u, self.norm_v, threshold)
        return bad


def _median_test_scores(u: FloatArray, v: FloatArray, radius: int, eps_px: float
                        ) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.int64]]:
    """The normalised residual ``r_u*² + r_v*²`` of every grid point, the two
    normalisations ``rm + eps`` and the count of neighbours with both components finite:
    the NumPy reference of :func:`fslab.reconstruct._validation_kernels.median_test_scores`."""
    nu = _neighbours(u, radius)
    nv = _neighbours(v, radius)
    count = np.sum(np.isfinite(nu) & np.isfinite(nv), axis=-1)
    score = np.zeros(u.shape)
    norms = []
    for comp, nb in ((u, nu), (v, nv)):
        med = _nanmedian_last(nb)
        res = _nanmedian_last(np.abs(nb - med[..., None]))
        norms.append(res + eps_px)
        score += ((comp - med) / norms[-1]) ** 2
    return score, norms[0], norms[1], count


def _agrees_with_a_line(u: FloatArray, v: FloatArray, bad: BoolArray, nu: FloatArray,
                        nv: FloatArray, threshold: float) -> BoolArray:
    """Candidates lying on a smooth line through their neighbours.

    For every flagged vector, the normalised distance to each line estimate of
    :func:`directional_estimates` (all orders) built from the *unflagged*
    vectors, and to the two-sided ones built from all vectors but itself
    (needed where a whole crest row is flagged); True where the closest one
    is within ``threshold``.  A true outlier is far from every line through
    good neighbours; a clean crest lies on at least one of them (along the
    crest, or the cubic across it).
    """
    pts = np.nonzero(bad)  # only the candidates: a few per cent of the grid
    strict_u = np.concatenate(directional_estimates(np.where(bad, np.nan, u), pts), axis=-1)
    strict_v = np.concatenate(directional_estimates(np.where(bad, np.nan, v), pts), axis=-1)
    lenient_u = np.concatenate(directional_estimates(u, pts)[:2], axis=-1)
    lenient_v = np.concatenate(directional_estimates(v, pts)[:2], axis=-1)
    uc, vc = u[pts][:, None], v[pts][:, None]
    su, sv = nu[pts][:, None], nv[pts][:, None]
    best = np.full(uc.shape[0], np.inf)
    for eu, ev in ((strict_u, strict_v), (lenient_u, lenient_v)):
        d = np.hypot((uc - eu) / su, (vc - ev) / sv)
        d = np.where(np.isfinite(d), d, np.inf)
        best = np.minimum(best, d.min(axis=-1))
    agrees = np.zeros(u.shape, dtype=bool)
    agrees[pts] = best <= threshold
    return bad & agrees


def iterative_median_test(
    u: FloatArray,
    v: FloatArray,
    *,
    iterations: int = 3,
    threshold: float = 2.0,
    eps_px: float = 0.1,
    radius: int = 1,
    curvature_check: bool = True,
) -> BoolArray:
    """Repeat the normalized median test, removing the outliers found so far.

    Clusters of outliers hide each other from a single test; after removing the
    worst, the next round sees clean neighbourhoods.  Stops early when a round
    finds nothing new.

    Returns
    -------
    (ny, nx) bool
        True = outlier (in any round).
    """
    uu = np.array(u, dtype=np.float64)
    vv = np.array(v, dtype=np.float64)
    flagged = np.zeros(uu.shape, dtype=bool)
    scores = _Scores(uu.shape)
    new: BoolArray | None = None
    for _ in range(max(1, iterations)):
        # after the first round only the neighbourhoods of the removed vectors change
        scores.update(uu, vv, radius, eps_px, new)
        new = scores.flag(uu, vv, threshold, _MIN_NEIGHBOURS, curvature_check)
        if not new.any():
            break
        flagged |= new
        uu[new] = np.nan
        vv[new] = np.nan
    return flagged


def _odd_pad(field: FloatArray, width: int) -> FloatArray:
    """Pad by odd reflection (linear extrapolation) where an axis is long enough."""
    f = np.asarray(field, dtype=np.float64)
    for axis in (0, 1):
        pw = [(0, 0), (0, 0)]
        pw[axis] = (width, width)
        if f.shape[axis] > width:
            f = np.pad(f, pw, mode="reflect", reflect_type="odd")
        else:
            f = np.pad(f, pw, constant_values=np.nan)
    return f


def directional_estimates(
    field: FloatArray, points: _Points | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Estimates of every grid value from its neighbours along 4 lines.

    Along each line through the point (row, column, both diagonals):

    * ``cubic``: ``(4 (u₋₁ + u₊₁) - (u₋₂ + u₊₂)) / 6`` from ±1 and ±2 steps,
      exact for cubics;
    * ``linear``: ``(u₋₁ + u₊₁) / 2``, exact for linear fields;
    * ``one_sided``: ``2 u₊₁ - u₊₂`` or ``2 u₋₁ - u₋₂`` (grid edges, holes).

    The centre value itself is never used; a line lacking the points gives
    NaN.  Unlike the neighbour median, the cubic estimate is not biased at
    the crest of a smooth wave: for a sinusoid sampled with 10 points per
    wavelength it is 2.4 % low at the crest, the 3 x 3 median of a 1-D wave
    19 %.

    Parameters
    ----------
    field : (ny, nx) float
        The gridded values; NaN = none.
    points : (rows, cols), optional
        Only these grid points (index arrays of equal length).

    Returns
    -------
    cubic, linear, one_sided : each (ny, nx, 4) float64, or (n_points, 4) with ``points``
    """
    ny, nx = field.shape
    f = np.pad(np.asarray(field, dtype=np.float64), 2, constant_values=np.nan)
    cub, lin, one = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        def at(k: int, dy: int = dy, dx: int = dx) -> FloatArray:
            if points is not None:
                picked: FloatArray = f[2 + k * dy + points[0], 2 + k * dx + points[1]]
                return picked
            return f[2 + k * dy : 2 + k * dy + ny, 2 + k * dx : 2 + k * dx + nx]

        p1, m1, p2, m2 = at(1), at(-1), at(2), at(-2)
        cub.append((4.0 * (p1 + m1) - (p2 + m2)) / 6.0)
        lin.append(0.5 * (p1 + m1))
        fwd = 2.0 * p1 - p2
        one.append(np.where(np.isfinite(fwd), fwd, 2.0 * m1 - m2))
    return np.stack(cub, axis=-1), np.stack(lin, axis=-1), np.stack(one, axis=-1)


def curvature_estimate(field: FloatArray, fallback: FloatArray | None = None,
                       points: _Points | None = None) -> FloatArray:
    """Best curvature-exact estimate of each value from its neighbours: ``(ny, nx)``.

    The median of the cubic line estimates of :func:`directional_estimates`
    where any exists, else of the linear ones, else of the one-sided ones
    (NaN where there is none).  With ``fallback`` (the same field with fewer
    NaNs), each level is tried on ``field`` first and then on ``fallback``
    before going down to the next level.  With ``points``, only at those grid points:
    ``(n_points,)``.
    """
    levels = [directional_estimates(field, points)]
    if fallback is not None:
        levels.append(directional_estimates(fallback, points))
    best = np.full(field.shape if points is None else points[0].shape, np.nan)
    for k in range(3):
        for lv in levels:
            med = _nanmedian_last(lv[k])
            best = np.where(np.isfinite(best), best, med)
    return best


def replace_outliers(
    u: FloatArray,
    v: FloatArray,
    outliers: BoolArray,
    *,
    radius: int = 1,
    max_iter: int = 50,
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Replace outliers from their valid neighbours, iteratively.

    Each round fills the outliers that can be estimated from neighbours valid
    at the start of the round: the :func:`curvature_estimate` where any exists,
    else the median of the valid neighbours within
    ``radius``.  Holes are thus filled from their rim inward.  Entries that
    are NaN and not outliers (masked windows) are never filled and never used.

    Returns
    -------
    u_new, v_new : (ny, nx) float64
        Fields with replaced values (outliers left NaN if they could not be filled).
    replaced : (ny, nx) bool
        True where a value was replaced.
    """
    uu = np.array(u, dtype=np.float64)
    vv = np.array(v, dtype=np.float64)
    todo = np.asarray(outliers, dtype=bool).copy()
    uu[todo] = np.nan
    vv[todo] = np.nan
    replaced = np.zeros(uu.shape, dtype=bool)
    for _ in range(max_iter):
        if not todo.any():
            break
        pts = np.nonzero(todo)
        mu = curvature_estimate(uu, points=pts)
        mv = curvature_estimate(vv, points=pts)
        med_u = _nanmedian_last(_neighbours(uu, radius, pts))
        med_v = _nanmedian_last(_neighbours(vv, radius, pts))
        use_dir = np.isfinite(mu) & np.isfinite(mv)
        mu = np.where(use_dir, mu, med_u)
        mv = np.where(use_dir, mv, med_v)
        ok = np.isfinite(mu) & np.isfinite(mv)
        if not ok.any():
            break
        fill = (pts[0][ok], pts[1][ok])
        uu[fill] = mu[ok]  # every estimate of a round uses the values from before it
        vv[fill] = mv[ok]
        replaced[fill] = True
        todo[fill] = False
    return uu, vv, replaced


def fill_nan(field: FloatArray, *, rings: int = 2) -> FloatArray:
    """Fill every NaN of a field for use as a deformation predictor.

    The first ``rings`` rings of a hole are filled by linear extrapolation
    from its rim (``2 u₁ - u₂`` along each grid axis with two valid points,
    averaged over the axes; the mean of the valid 4-neighbours otherwise), so
    the predictor keeps its gradient where the pixels of a valid window near a
    masked region lie between a valid and a masked grid node; the rest gets
    the nearest filled value.  The filled values are never reported.  An
    all-NaN field becomes zeros.
    """
    out = np.array(field, dtype=np.float64)
    miss = ~np.isfinite(out)
    if not miss.any():
        return out
    if miss.all():
        return np.zeros_like(out)
    ny, nx = out.shape
    for _ in range(rings):
        miss = ~np.isfinite(out)
        if not miss.any():
            return out
        pad = np.pad(out, 2, constant_values=np.nan)

        def at(dy: int, dx: int, p: FloatArray = pad) -> FloatArray:
            return p[2 + dy : 2 + dy + ny, 2 + dx : 2 + dx + nx]

        ext = np.stack([2.0 * at(dy, dx) - at(2 * dy, 2 * dx)
                        for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0))], axis=-1)
        nb = np.stack([at(dy, dx) for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0))], axis=-1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            est: FloatArray = np.asarray(np.where(np.isfinite(ext).any(-1),
                                                  np.nanmean(ext, -1), np.nanmean(nb, -1)),
                                         dtype=np.float64)
        ring = miss & np.isfinite(est)
        if not ring.any():
            break
        out[ring] = est[ring]
    miss = ~np.isfinite(out)
    if miss.any():
        idx = ndimage.distance_transform_edt(miss, return_distances=False, return_indices=True)
        out = out[tuple(idx)]
    return out
