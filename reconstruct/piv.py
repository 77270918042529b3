"""Multi-pass PIV with symmetric window deformation.

Pipeline (one call of :func:`piv`):

1. Coarse-to-fine passes: window sizes from ``initial_window_px`` (default
   twice the final window) down to ``window_px``, spaced geometrically.  The first
   pass correlates the undeformed images.
2. Every later pass interpolates the previous displacement field to every
   pixel (bicubic spline), deforms both images symmetrically by ``∓d/2``
   (:mod:`fslab.reconstruct._deform`), correlates the deformed windows
   (:mod:`fslab.reconstruct._correlation`, all windows of a chunk in one FFT) and adds
   the measured correction to the predictor at the grid point.
3. After every pass: normalized median test (Westerweel & Scarano 2005,
   3 x 3, eps = 0.1 px, threshold 2) on the *correction* to the predictor,
   with a curvature check that keeps clean wave crests, and replacement of
   outliers from their neighbours (:mod:`fslab.reconstruct._validation`).  The
   predictor of the next pass is smoothed by a 3 x 3 binomial filter (not
   between refinement passes).
4. Refinement passes at the final window size until the RMS change of the
   field between two passes is below ``convergence_px`` or ``max_refine``
   passes have run.
5. Over a periodic backdrop (found in image A, :mod:`fslab.reconstruct.periodic`),
   the vectors beyond a quarter period along its carriers are flagged as ones that
   may have jumped a whole period, and a warning says so.

``windows_px`` replaces the schedule of step 1 by the given windows, one per pass.

Conventions
-----------
* Pixel coordinates: (0, 0) is the *centre* of the top-left pixel; ``x`` runs
  along columns (to the right), ``y`` along rows (down).  Arrays are indexed
  ``[row, col] = [y, x]``.
* Windows are ``(height, width) = (rows, cols)``: ``window_px=(36, 50)`` is 36 px
  along y and 50 px along x.
* Displacement ``d = p - q`` from a point ``q`` of image A to the point ``p`` of
  image B that shows the same pattern point; ``u`` along x (columns), ``v``
  along y (rows), positive toward larger index, in px.
* With symmetric deformation the vector at grid point ``m`` is the
  displacement whose *midpoint* ``(p + q)/2`` is ``m`` (see
  ``docs/conventions.md``).  Compare it with the truth at the midpoint, not
  at ``q`` or ``p``.
"""

from __future__ import annotations

import contextlib
import functools
import math
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields
from typing import Literal, TypeVar, get_args

import cv2
import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from fslab import pivsettings as ps
from fslab import validate as v
from fslab.cpus import usable_cpus
from fslab.pivsettings import window_sequence
from fslab.progress import progress_bar, stage
from fslab.reconstruct._correlation import (
    CorrelationMode,
    SubpixelMethod,
    correlate_image_windows,
    correlate_windows,
    plane_shape,
)
from fslab.reconstruct._deform import GridInterpolant, binomial_smooth, deform_symmetric, prefilter
from fslab.reconstruct._validation import fill_nan, iterative_median_test, replace_outliers
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.periodic import PeriodicBackdrop, find_periodic_backdrop

__all__ = [
    "PIVQualityError",
    "PIVResult",
    "PIVSettings",
    "PeriodicBackdropWarning",
    "piv",
    "piv_grid",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
_T = TypeVar("_T", bound=np.generic)
_R = TypeVar("_R")

DeformationMethod = Literal["symmetric", "offset"]
ValidationMethod = Literal["normalized_median", "none"]
QualityAction = Literal["raise", "warn", "off"]

#: Correlation-plane pixels per chunk of windows: 4 MB per float32 stack, which keeps a
#: chunk's arrays in the CPU's caches (measured fastest at 16-64 px windows); a chunk's
#: temporaries are about 25 MB, one chunk per thread.
_CHUNK_PIXELS = 2**20


class PeriodicBackdropWarning(RuntimeWarning):
    """The reference shows a periodic backdrop and some vectors move by more than a
    quarter of its period: they may have jumped a whole period
    (:mod:`fslab.reconstruct.periodic`)."""


class PIVQualityError(ValueError):
    """The image pair does not correlate: the vectors would be noise.

    Raised (``quality_check="raise"``) when the median peak ratio of the final
    pass is below ``min_median_peak_ratio`` or more than
    ``max_outlier_fraction`` of the vectors fail validation, e.g. for two
    unrelated images, a displacement far beyond the initial window, or a
    corrupted frame.
    """


def _number(where: str, value: object, *, unbounded: bool = False, unit: str = "",
            gt: float | None = None, ge: float | None = None, lt: float | None = None,
            le: float | None = None) -> None:
    """:func:`fslab.validate.real`; ``unbounded`` also accepts +inf (no upper bound)."""
    if unbounded and isinstance(value, float | np.floating) and value == math.inf:
        return
    v.real(where, value, unit=unit, gt=gt, ge=ge, lt=lt, le=le)


#: Refinement passes after the geometric schedule when none are asked for.
DEFAULT_REFINE = 4

@dataclass(frozen=True, kw_only=True)
class PIVSettings:
    """Settings of :func:`piv` (frozen, validated at construction).

    Parameters
    ----------
    window_px : (int, int)
        Final interrogation window ``(height, width)`` in px: height along rows
        (y), width along columns (x).  Rectangular windows are allowed, e.g.
        ``(36, 50)``.  Each side >= :data:`fslab.pivsettings.MIN_WINDOW_PX` (4).
        Default :data:`fslab.pivsettings.ENGINE_WINDOW_PX`, the engine's alone: the
        methods choose theirs from the scene (:data:`fslab.pivsettings.THESIS_WINDOW_PX`).
    overlap : float
        Fractional overlap of neighbouring windows, ``0 <= overlap < 1``.  The
        grid step is ``round(size * (1 - overlap))`` px per axis (>= 1).
    n_passes : int
        Coarse-to-fine passes including the first one at the final size
        (1 = single pass).  1..8.
    initial_window_px : (int, int) or None
        Window of the first pass (each side >= the final one).  Default
        ``2 * window_px`` (a displacement range of about half the final
        window); intermediate passes are spaced geometrically, e.g. 64, 45,
        32 px for three passes.  A coarse window larger than the image is clipped to it.
    windows_px : tuple of (int, int) or None
        The window ``(height, width)`` of every coarse-to-fine pass, first to last,
        instead of the geometric schedule: ``((64, 64), (32, 32), (16, 16))`` is
        OpenPIV's default.  Each side >= 4 and no larger than the pass before's; a
        square window may be given as one number (``(64, 32, 16)``,
        :func:`fslab.pivsettings.window_sequence`).  ``window_px``, ``n_passes`` and
        ``initial_window_px`` then follow from it (left at their defaults or given
        the same values; others are refused).  Exactly these passes run unless
        ``max_refine`` asks for refinement passes after the last.
    max_refine : int or None
        Extra passes at the final window size (0..20), stopped early when the
        RMS change of the field between two passes is below ``convergence_px``.
        None: 4 after the geometric schedule, 0 after a given ``windows_px`` (the
        passes a user lists are the passes that run, as OpenPIV's ``windef`` runs
        them).
    convergence_px : float
        Convergence threshold of the refinement (px, > 0).
    subpixel : {"gauss3", "parabolic", "centroid"}
        3-point peak estimator.  ``gauss3`` is unbiased for Gaussian-like
        correlation peaks (dot images of 2-4 px).
    correlation : {"circular", "linear"}
        ``circular``: FFT of the window size.  ``linear``: zero-padded to avoid
        wrap-around (lags up to half the window, overlap-normalised), about 3x
        slower; worth it for large first-pass displacements.
    deformation : {"symmetric", "offset"}
        ``symmetric``: both images deformed by ∓d/2 with a B-spline.
        ``offset``: integer window offset only (no interpolation; for
        comparison: it cannot follow gradients inside a window).
    smooth_predictor : bool
        Smooth the predictor with a 3 x 3 binomial filter after the coarse
        passes and the first pass at the final size (not after refinement
        passes).  A window cannot measure displacement modes at the grid's
        Nyquist wavelength, so first-pass noise there would otherwise persist
        through every refinement (cf. Schrijer & Scarano 2008, Exp. Fluids 45,
        927-941).  Linear fields pass unchanged.
    fast_coarse_passes : bool
        Deform the images of the coarse passes (window larger than the final)
        with OpenCV's cubic convolution (``cv2.remap``), about 10x faster than
        the B-spline and biased by up to 0.04 px; those passes only make the
        predictor, and every pass at the final size uses the B-spline.
    interpolation_order : {1, 3, 5}
        B-spline order of the image deformation at the final window size
        (3 = cubic, prefiltered once per image).  ``cv2.remap`` (INTER_CUBIC)
        is not offered there: its 1/32 px position quantisation and Keys kernel
        give a 5x larger shift-dependent bias (0.037 px vs 0.007 px, see
        :mod:`fslab.reconstruct._deform`); order 5 cuts the B-spline's to 0.002 px
        at about twice the deformation cost.
    validation : {"normalized_median", "none"}
        Outlier detection after every pass.
    median_threshold : float
        Threshold of the normalized median test (> 0; Westerweel & Scarano: 2).
    median_eps_px : float
        Noise level eps of the test (px, >= 0; paper: 0.1).
    median_radius : int
        Neighbourhood half-size (1 = 3 x 3), 1..3.
    validation_iterations : int
        Rounds of the test, each removing the outliers found so far (1..10).
    median_curvature_check : bool
        Keep a flagged vector that lies on a smooth (cubic) line through its
        unflagged neighbours (see
        :func:`fslab.reconstruct._validation.normalized_median_test`).  False gives
        the published test unchanged, which on clean data flags the crests of
        waves with more than ~0.2 px neighbour-to-neighbour curvature.
    replace_outliers : bool
        Final output only: True puts the neighbour median in place of each
        outlier (``PIVResult.replaced``), False leaves NaN.  Intermediate passes
        always replace, since the next predictor needs a full field.
    min_peak_ratio : float or None
        Vectors whose peak ratio is below this (>= 1) are outliers too.
    min_valid_fraction : float
        Windows with a smaller fraction of valid (unmasked, in-image) pixels give
        no vector (NaN), ``0 < f <= 1``.
    chunk_windows : int
        Most windows correlated at once (>= 1); also capped at about 2**20
        correlation-plane pixels per chunk (cache-sized).  Chunks run on one
        thread per CPU.
    quality_check : {"raise", "warn", "off"}
        What to do when the pair does not correlate (see :class:`PIVQualityError`).
    min_median_peak_ratio : float
        Quality threshold on the median peak ratio of the final pass (>= 1).
    max_outlier_fraction : float
        Quality threshold on the fraction of outliers in the final pass, (0, 1].
    periodic_check : {"warn", "raise", "off"}
        Look for a periodic backdrop in ``image_a``
        (:func:`fslab.reconstruct.periodic.find_periodic_backdrop`, one FFT of a
        512 px crop) and flag the vectors that may have jumped a whole period
        (``PIVResult.period_jump``); where there are any, warn
        (:class:`PeriodicBackdropWarning`, also in ``PIVResult.warnings``) or raise
        :class:`PIVQualityError`.  The vectors themselves are not changed.
    """

    window_px: tuple[int, int] = ps.ENGINE_WINDOW_PX
    overlap: float = ps.OVERLAP.default
    n_passes: int = ps.N_PASSES.default
    initial_window_px: tuple[int, int] | None = None
    windows_px: tuple[tuple[int, int], ...] | None = None
    max_refine: int | None = ps.REFINE.default
    convergence_px: float = 0.01
    subpixel: SubpixelMethod = "gauss3"
    correlation: CorrelationMode = "circular"
    deformation: DeformationMethod = "symmetric"
    smooth_predictor: bool = True
    fast_coarse_passes: bool = True
    interpolation_order: Literal[1, 3, 5] = 3
    validation: ValidationMethod = "normalized_median"
    median_threshold: float = ps.MEDIAN_THRESHOLD.default
    median_eps_px: float = 0.1
    median_radius: int = ps.MEDIAN_RADIUS.default
    validation_iterations: int = 3
    median_curvature_check: bool = True
    replace_outliers: bool = ps.REPLACE_OUTLIERS.default
    min_peak_ratio: float | None = ps.MIN_PEAK_RATIO.default
    min_valid_fraction: float = 0.5
    chunk_windows: int = 4096
    quality_check: QualityAction = "raise"
    min_median_peak_ratio: float = 1.5
    max_outlier_fraction: float = 0.5
    periodic_check: QualityAction = "warn"

    def __post_init__(self) -> None:
        def f(name: str) -> str:
            return v.field(self, name)

        v.store(self, "window_px", ps.window(f("window_px"), self.window_px))
        if self.windows_px is not None:
            self._store_windows(f("windows_px"))
        if self.initial_window_px is not None:
            init = ps.window(f("initial_window_px"), self.initial_window_px)
            if init[0] < self.window_px[0] or init[1] < self.window_px[1]:
                raise ValueError(f"{f('initial_window_px')}={self.initial_window_px!r} is out of "
                                 f"range: must be >= window_px {self.window_px} on each side")
            if self.n_passes < 2 and init != self.window_px:
                raise ValueError(f"{f('initial_window_px')}={self.initial_window_px!r} is out of "
                                 "range: must be None or equal to window_px when n_passes = 1")
            v.store(self, "initial_window_px", init)
        v.normalise(self, ((s.name, s.check) for s in (ps.OVERLAP, ps.N_PASSES, ps.REFINE,
                                                        ps.MEDIAN_THRESHOLD, ps.MEDIAN_RADIUS,
                                                        ps.MIN_PEAK_RATIO)), "PIVSettings")
        if self.max_refine is None:
            v.store(self, "max_refine", 0 if self.windows_px is not None else DEFAULT_REFINE)
        _number(f("convergence_px"), self.convergence_px, unbounded=True, unit="px", gt=0.0)
        for name, kind in (("subpixel", SubpixelMethod), ("correlation", CorrelationMode),
                           ("deformation", DeformationMethod)):
            v.choice(f(name), getattr(self, name), get_args(kind))
        if self.interpolation_order not in (1, 3, 5) or isinstance(self.interpolation_order, bool):
            raise ValueError(f"{f('interpolation_order')}={self.interpolation_order!r} is "
                             "invalid: must be 1, 3 or 5 (B-spline order)")
        v.choice(f("validation"), self.validation, get_args(ValidationMethod))
        _number(f("median_eps_px"), self.median_eps_px, unbounded=True, unit="px", ge=0.0)
        v.integer(f("validation_iterations"), self.validation_iterations, ge=1, le=10)
        for flag in ("replace_outliers", "smooth_predictor", "fast_coarse_passes",
                     "median_curvature_check"):
            v.store(self, flag, v.boolean(f(flag), getattr(self, flag)))
        _number(f("min_valid_fraction"), self.min_valid_fraction, gt=0.0, le=1.0)
        v.integer(f("chunk_windows"), self.chunk_windows, ge=1, le=2**31)
        v.choice(f("quality_check"), self.quality_check, get_args(QualityAction))
        v.choice(f("periodic_check"), self.periodic_check, get_args(QualityAction))
        _number(f("min_median_peak_ratio"), self.min_median_peak_ratio, unbounded=True, ge=1.0)
        _number(f("max_outlier_fraction"), self.max_outlier_fraction, gt=0.0, le=1.0)

    @property
    def refinement_passes(self) -> int:
        """The most refinement passes after the last window (``max_refine`` resolved)."""
        return int(self.max_refine or 0)

    def _store_windows(self, where: str) -> None:
        """Store ``windows_px`` and the ``window_px``, ``n_passes`` and ``initial_window_px``
        it implies; a different value given for one of them is refused."""
        seq = window_sequence(where, self.windows_px)
        defaults = {f.name: f.default for f in fields(PIVSettings)}
        implied = {"window_px": seq[-1], "n_passes": len(seq),
                   "initial_window_px": seq[0] if len(seq) > 1 else None}
        for name, value in implied.items():
            given = getattr(self, name)
            if given != defaults[name] and given != value and not (
                    name == "initial_window_px" and given == seq[0]):
                raise ValueError(f"{v.field(self, name)}={given!r} is invalid with windows_px "
                                 f"{list(seq)}: must be left out or {value!r}")
            v.store(self, name, value)
        v.store(self, "windows_px", seq)

    def pass_windows(self, shape: tuple[int, int]) -> list[tuple[int, int]]:
        """The window ``(height, width)`` of every coarse-to-fine pass on an image of
        ``shape`` (rows, cols), first to last, before the refinement passes.

        ``windows_px`` when given, else ``n_passes`` windows from ``initial_window_px``
        (default twice ``window_px``) down to ``window_px``, spaced geometrically; a
        coarse window larger than the image is clipped to it.

        >>> PIVSettings(window_px=(36, 36)).pass_windows((512, 512))
        [(72, 72), (51, 51), (36, 36)]
        >>> PIVSettings(windows_px=(64, 32, 16)).pass_windows((512, 512))
        [(64, 64), (32, 32), (16, 16)]
        """
        return _pass_windows(self, shape)

    def step_px(self, window: tuple[int, int]) -> tuple[int, int]:
        """Grid step ``(rows, cols)`` of a pass with ``window``: ``round(size (1 - overlap))``,
        at least 1 px."""
        return (_step(window[0], self.overlap), _step(window[1], self.overlap))

    def describe(self, shape: tuple[int, int]) -> str:
        """The schedule in words: every pass's window (WIDTHxHEIGHT px) and step, and the
        refinement passes.

        >>> PIVSettings(windows_px=(64, 32, 16)).describe((512, 512))
        'PIV passes 64x64 px (step 32), 32x32 (step 16), 16x16 (step 8), no refinement pass'
        >>> PIVSettings(windows_px=(64, 32, 16), max_refine=2).describe((512, 512))
        'PIV passes 64x64 px (step 32), 32x32 (step 16), 16x16 (step 8), then up to 2 ...'
        """
        return _describe(self, self.pass_windows(shape), None)


@dataclass(frozen=True, kw_only=True)
class PIVResult(DisplacementField):
    """Displacement field on the PIV grid (all arrays read-only).

    Attributes
    ----------
    x_px : (nx,) float64
        Column coordinate of the window centres (px; (0, 0) = centre of the
        top-left pixel).
    y_px : (ny,) float64
        Row coordinate of the window centres (px).
    u_px, v_px : (ny, nx) float64
        Displacement along x (columns) and y (rows), px, positive toward larger
        index; the midpoint-convention ``d = p - q`` of the pair.  NaN where no
        vector exists (masked window, or an outlier when
        ``settings.replace_outliers`` is False or it could not be replaced).
    valid : (ny, nx) bool
        A measured vector that passed validation.
    replaced : (ny, nx) bool
        An outlier whose value was replaced by the median of its neighbours.
    peak_ratio : (ny, nx) float64
        Primary over secondary correlation peak of the final pass (NaN where
        no vector was measured).
    settings : PIVSettings
        The settings used.
    pass_windows_px : tuple of (int, int)
        Window ``(height, width)`` of every pass that ran, in order.
    rms_change_px : tuple of float
        RMS change of the field for each refinement pass (convergence history).
    periodic : PeriodicBackdrop or None
        The periodic backdrop ``image_a`` shows, or None (random dots; or
        ``settings.periodic_check = "off"``).
    period_jump : (ny, nx) bool or None
        With a periodic backdrop: the vectors that move by more than a quarter of its
        period along one of its carriers, which may have jumped a whole period.
    """

    replaced: BoolArray
    peak_ratio: FloatArray
    settings: PIVSettings
    pass_windows_px: tuple[tuple[int, int], ...] = field(default=())
    rms_change_px: tuple[float, ...] = field(default=())
    periodic: PeriodicBackdrop | None = None
    period_jump: BoolArray | None = None

    @property
    def support_px(self) -> tuple[int, int]:
        """The final window ``(height, width)``."""
        return self.settings.window_px

    def quality_fields(self) -> dict[str, npt.NDArray[np.generic]]:
        """The final pass's peak ratios and the replaced outliers (and, over a periodic
        backdrop, the vectors that may have jumped a period)."""
        out: dict[str, npt.NDArray[np.generic]] = {"peak_ratio": self.peak_ratio,
                                                   "replaced": self.replaced}
        if self.period_jump is not None:
            out["period_jump"] = self.period_jump
        return out

    @property
    def coarse_windows_px(self) -> tuple[tuple[int, int], ...]:
        """The coarse-to-fine passes that ran (every pass before the refinement passes)."""
        return self.pass_windows_px[:len(self.pass_windows_px) - len(self.rms_change_px)]

    def schedule(self) -> dict[str, object]:
        """The passes that ran, JSON-ready: each coarse-to-fine pass's window and step
        ``[rows, cols]`` in px, the refinement passes and their RMS changes, and
        :meth:`describe`'s words."""
        s = self.settings
        return {
            "passes": [{"window_px": list(w), "step_px": list(s.step_px(w))}
                       for w in self.coarse_windows_px],
            "refinement_passes": len(self.rms_change_px),
            "max_refine": s.max_refine,
            "rms_change_px": list(self.rms_change_px),
            "converged": bool(self.rms_change_px
                              and self.rms_change_px[-1] < s.convergence_px),
            "text": self.describe(),
        }

    def describe(self) -> str:
        """The passes that ran, in words (every window WIDTHxHEIGHT px, its step, the
        refinement passes)."""
        return _describe(self.settings, list(self.coarse_windows_px), self.rms_change_px)


@dataclass(frozen=True)
class _Grid:
    """Window layout of one pass: window ``(h, w)`` and top-left corners."""

    window: tuple[int, int]
    top: npt.NDArray[np.intp]  # (ny,)
    left: npt.NDArray[np.intp]  # (nx,)

    @property
    def y_px(self) -> FloatArray:
        return np.asarray(self.top + 0.5 * (self.window[0] - 1), dtype=np.float64)

    @property
    def x_px(self) -> FloatArray:
        return np.asarray(self.left + 0.5 * (self.window[1] - 1), dtype=np.float64)

    @property
    def row_range(self) -> tuple[int, int]:
        return int(self.top[0]), int(self.top[-1]) + self.window[0]

    @property
    def col_range(self) -> tuple[int, int]:
        return int(self.left[0]), int(self.left[-1]) + self.window[1]


def _step(size: int, overlap: float) -> int:
    return max(1, round(size * (1.0 - overlap)))


def _axis_layout(n_px: int, size: int, overlap: float) -> npt.NDArray[np.intp]:
    step = _step(size, overlap)
    count = (n_px - size) // step + 1
    span = (count - 1) * step + size
    start = (n_px - span) // 2  # centre the grid: equal margins within 1 px
    return start + step * np.arange(count, dtype=np.intp)


def _make_grid(shape: tuple[int, int], window: tuple[int, int], overlap: float) -> _Grid:
    return _Grid(window, _axis_layout(shape[0], window[0], overlap),
                 _axis_layout(shape[1], window[1], overlap))


def piv_grid(
    image_shape: tuple[int, int], *, window_px: tuple[int, int], overlap: float
) -> tuple[FloatArray, FloatArray]:
    """Window centres :func:`piv` uses for the final pass.

    Parameters
    ----------
    image_shape : (rows, cols)
    window_px : (height, width) in px
    overlap : fraction, ``0 <= overlap < 1``

    Returns
    -------
    x_px : (nx,) column coordinates of the window centres (px)
    y_px : (ny,) row coordinates of the window centres (px)

    Examples
    --------
    >>> x, y = piv_grid((128, 128), window_px=(32, 32), overlap=0.5)
    >>> x[:3], y.size
    (array([15.5, 31.5, 47.5]), 7)
    """
    s = PIVSettings(window_px=window_px, overlap=overlap, n_passes=1)
    _check_window_fits(image_shape, s.window_px)
    g = _make_grid(image_shape, s.window_px, s.overlap)
    return g.x_px, g.y_px


def _check_window_fits(shape: tuple[int, int], window: tuple[int, int]) -> None:
    if window[0] > shape[0] or window[1] > shape[1]:
        raise ValueError(
            f"window_px {window} (height, width) is larger than the image {shape} (rows, cols)"
        )


def _pass_windows(settings: PIVSettings, shape: tuple[int, int]) -> list[tuple[int, int]]:
    if settings.windows_px is not None:
        return [(min(shape[0], h), min(shape[1], w)) for h, w in settings.windows_px]
    n = settings.n_passes
    final = settings.window_px
    init = settings.initial_window_px or (2 * final[0], 2 * final[1])
    out: list[tuple[int, int]] = []
    for i in range(n):
        t = i / (n - 1) if n > 1 else 1.0
        size = tuple(
            min(shape[k], max(final[k], round(init[k] * (final[k] / init[k]) ** t)))
            for k in range(2)
        )
        out.append((size[0], size[1]))
    return out


def _wxh(window: tuple[int, int]) -> str:
    return f"{window[1]}x{window[0]}"


def _describe(settings: PIVSettings, windows: list[tuple[int, int]],
              ran: tuple[float, ...] | None) -> str:
    """Passes in words: planned (``ran`` None) or as run (``ran`` the refinement's RMS
    changes)."""
    def step(w: tuple[int, int]) -> str:
        sy, sx = settings.step_px(w)
        return f"{sx}" if sx == sy else f"{sx}x{sy}"

    head = ", ".join(f"{_wxh(w)}{' px' if k == 0 else ''} (step {step(w)})"
                     for k, w in enumerate(windows))
    final = _wxh(windows[-1])
    crit = f"< {settings.convergence_px:g} px RMS"
    if ran is None:
        if settings.refinement_passes == 0:
            return f"PIV passes {head}, no refinement pass"
        return (f"PIV passes {head}, then up to {settings.refinement_passes} refinement passes at "
                f"{final} until the field changes by {crit}")
    if not ran:
        return f"PIV passes {head}, no refinement pass"
    changes = ", ".join(f"{r:.3f}" for r in ran)
    done = ("converged" if ran[-1] < settings.convergence_px
            else f"not converged to {crit} after max_refine = {settings.refinement_passes}")
    plural = "es" if len(ran) > 1 else ""
    return (f"PIV passes {head}, then {len(ran)} refinement pass{plural} at {final} "
            f"(RMS change {changes} px: {done})")


def _as_image(name: str, img: npt.ArrayLike) -> npt.NDArray[np.float32]:
    arr = np.asarray(img)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D grey image; got shape {arr.shape}")
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.number)):
        raise ValueError(f"{name} must be numeric grey values; got dtype {arr.dtype}")
    if np.iscomplexobj(arr):
        raise ValueError(f"{name} must be real; got dtype {arr.dtype}")
    out = arr.astype(np.float32)
    if not np.all(np.isfinite(out)):
        bad = int(np.count_nonzero(~np.isfinite(out)))
        raise ValueError(f"{name} has {bad} NaN/inf pixels; clean or mask them before PIV")
    return out


def _check_inputs(
    image_a: npt.ArrayLike, image_b: npt.ArrayLike, mask: npt.ArrayLike | None
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], BoolArray | None]:
    a = _as_image("image_a", image_a)
    b = _as_image("image_b", image_b)
    if a.shape != b.shape:
        raise ValueError(f"image_a {a.shape} and image_b {b.shape} have different shapes")
    m: BoolArray | None = None
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != a.shape:
            raise ValueError(f"mask {m.shape} must have the image shape {a.shape}")
        if m.dtype != bool:
            raise ValueError(f"mask must be boolean (True = valid pattern); got dtype {m.dtype}")
        if not m.any():
            raise ValueError("mask is all False: no valid pattern to correlate")
        if m.all():
            m = None
    for name, img in (("image_a", a), ("image_b", b)):
        vals = img if m is None else img[m]
        if float(vals.max()) == float(vals.min()):
            raise ValueError(
                f"{name} is blank (constant value {float(vals.min()):g}"
                f"{'' if m is None else ' inside the mask'}): nothing to correlate"
            )
    return a, b, m


def _gather(img: npt.NDArray[_T], tops: npt.NDArray[np.intp],
            lefts: npt.NDArray[np.intp], window: tuple[int, int]) -> npt.NDArray[_T]:
    """``(N, h, w)`` copy of the windows with top-left corners ``(tops, lefts)``."""
    view = sliding_window_view(img, window)
    out: npt.NDArray[_T] = view[tops, lefts]
    return out


def _window_sums(img: BoolArray, tops: npt.NDArray[np.intp], lefts: npt.NDArray[np.intp],
                 window: tuple[int, int]) -> npt.NDArray[np.int64]:
    """Number of True pixels in each window, from an integral image."""
    h, w = window
    sat = cv2.integral(np.ascontiguousarray(img).view(np.uint8), sdepth=cv2.CV_32S).astype(np.int64)
    out: npt.NDArray[np.int64] = (sat[tops + h, lefts + w] - sat[tops, lefts + w]
                                  - sat[tops + h, lefts] + sat[tops, lefts])
    return out


@dataclass
class _PassOutput:
    u: FloatArray  # (ny, nx) after validation; outliers replaced, masked NaN
    v: FloatArray
    u_raw: FloatArray  # before replacement (outliers NaN)
    v_raw: FloatArray
    usable: BoolArray
    outlier: BoolArray
    replaced: BoolArray
    peak_ratio: FloatArray


def _correlate_grid(
    img_a: npt.NDArray[np.float32],
    img_b: npt.NDArray[np.float32],
    wgt_a: BoolArray | None,
    wgt_b: BoolArray | None,
    grid: _Grid,
    settings: PIVSettings,
    offset_a: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None = None,
    offset_b: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None = None,
    *,
    pool: ThreadPoolExecutor | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """Correlate every window of ``grid`` (the chunks on ``pool``, or in this thread);
    returns ``du, dv, peak_ratio, usable``."""
    ny, nx = grid.top.size, grid.left.size
    h, w = grid.window
    p, q = plane_shape(grid.window, settings.correlation)
    per_chunk = int(max(1, min(settings.chunk_windows, _CHUNK_PIXELS // (p * q))))
    du = np.full(ny * nx, np.nan)
    dv = np.full(ny * nx, np.nan)
    pr = np.full(ny * nx, np.nan)
    usable = np.zeros(ny * nx, dtype=bool)
    iy, ix = np.divmod(np.arange(ny * nx), nx)
    ta, la = grid.top[iy], grid.left[ix]
    tb, lb = ta, la
    if offset_a is not None and offset_b is not None:
        ta, la = ta + offset_a[0][iy, ix], la + offset_a[1][iy, ix]
        tb, lb = tb + offset_b[0][iy, ix], lb + offset_b[1][iy, ix]
    # Valid-pixel counts from integral images: fully valid windows take the
    # fast unweighted path, nearly empty ones are skipped, only the partial
    # ones (image edges, mask rims) gather their masks.
    full_count = h * w
    count = np.full(ny * nx, full_count)
    if offset_a is None and wgt_a is not None and wgt_b is not None:
        count = _window_sums(wgt_a & wgt_b, ta, la, grid.window)  # same windows in A and B
    else:
        for wgt, t, lft in ((wgt_a, ta, la), (wgt_b, tb, lb)):
            if wgt is not None:
                count = np.minimum(count, _window_sums(wgt, t, lft, grid.window))
    full = count == full_count
    partial = ~full & (count >= settings.min_valid_fraction * full_count)
    tasks = [(group[s : s + per_chunk], weighted)
             for group, weighted in ((np.flatnonzero(full), False),
                                     (np.flatnonzero(partial), True))
             for s in range(0, group.size, per_chunk)]
    cpus = usable_cpus()
    threads = min(len(tasks), cpus) if pool is not None else 1
    # one FFT thread in each of several chunk threads (or on one CPU); else the FFTs' own
    fft_workers = 1 if threads > 1 or cpus == 1 else cpus

    def correlate(task: tuple[npt.NDArray[np.intp], bool]) -> None:
        idx, weighted = task
        both: BoolArray | None = None
        if weighted:
            # After deformation pixel (i, j) of both windows shows the same
            # pattern point, so a pixel counts only where valid in both.
            ones = np.ones((idx.size, h, w), dtype=bool)
            ma = ones if wgt_a is None else _gather(wgt_a, ta[idx], la[idx], grid.window)
            mb = ones if wgt_b is None else _gather(wgt_b, tb[idx], lb[idx], grid.window)
            both = ma & mb
            res = correlate_windows(_gather(img_a, ta[idx], la[idx], grid.window),
                                    _gather(img_b, tb[idx], lb[idx], grid.window),
                                    weight_a=both, weight_b=both, mode=settings.correlation,
                                    subpixel=settings.subpixel, workers=fft_workers)
        else:  # the windows are read and centred in one compiled pass
            res = correlate_image_windows(img_a, img_b, (ta[idx], la[idx]), (tb[idx], lb[idx]),
                                          grid.window, mode=settings.correlation,
                                          subpixel=settings.subpixel, workers=fft_workers)
        ok = res.usable.copy()
        if both is not None:
            ok &= both.mean(axis=(1, 2)) >= settings.min_valid_fraction
        du[idx] = np.where(ok, res.dx_px, np.nan)
        dv[idx] = np.where(ok, res.dy_px, np.nan)
        pr[idx] = np.where(ok, res.peak_ratio, np.nan)
        usable[idx] = ok

    if pool is not None and threads > 1:  # the kernels and pocketfft release the GIL
        list(pool.map(correlate, tasks))
    else:
        for task in tasks:
            correlate(task)
    shape = (ny, nx)
    return du.reshape(shape), dv.reshape(shape), pr.reshape(shape), usable.reshape(shape)


def _validate(pu: FloatArray | float, pv: FloatArray | float, du: FloatArray, dv: FloatArray,
              pr: FloatArray, usable: BoolArray, settings: PIVSettings) -> _PassOutput:
    """Validate and replace on the *correction* ``(du, dv)`` to the predictor ``(pu, pv)``.

    The vector is ``d = p + du``.  Testing ``du`` rather than ``d`` removes the
    large-scale structure the predictor already holds: with exact synthetic
    data the 3 x 3 test on ``d`` itself flags the crest of every smooth wave
    whose neighbour-to-neighbour curvature exceeds ~2 eps (0.2 px), and the
    neighbour median that replaces it is then biased by that curvature.  An
    outlier becomes ``p + median(du of its neighbours)``.  In the first pass
    ``p = 0``: the classic test on ``d``.
    """
    outlier = np.zeros(du.shape, dtype=bool)
    if settings.min_peak_ratio is not None:
        outlier |= usable & ~(pr >= settings.min_peak_ratio)
    uo = np.where(outlier, np.nan, du)
    vo = np.where(outlier, np.nan, dv)
    if settings.validation == "normalized_median":
        outlier |= iterative_median_test(
            uo, vo, iterations=settings.validation_iterations,
            threshold=settings.median_threshold, eps_px=settings.median_eps_px,
            radius=settings.median_radius, curvature_check=settings.median_curvature_check,
        )
        uo = np.where(outlier, np.nan, du)
        vo = np.where(outlier, np.nan, dv)
    ur, vr, replaced = replace_outliers(uo, vo, outlier, radius=settings.median_radius)
    return _PassOutput(pu + ur, pv + vr, pu + uo, pv + vo, usable, outlier, replaced, pr)


def _predictor(
    grid: _Grid, out: _PassOutput, *, smooth: bool
) -> tuple[GridInterpolant, GridInterpolant]:
    u, v = fill_nan(out.u), fill_nan(out.v)
    if smooth:
        u, v = binomial_smooth(u), binomial_smooth(v)
    return GridInterpolant(grid.y_px, grid.x_px, u), GridInterpolant(grid.y_px, grid.x_px, v)


def piv(
    image_a: npt.ArrayLike,
    image_b: npt.ArrayLike,
    *,
    settings: PIVSettings | None = None,
    mask: npt.ArrayLike | None = None,
    progress: bool = False,
) -> PIVResult:
    """Displacement field between two images by multi-pass deforming-window PIV.

    Parameters
    ----------
    image_a, image_b : (H, W) array
        Reference and measurement image (grey values, any real dtype, finite).
    settings : PIVSettings, optional
        Defaults to ``PIVSettings()`` (32 x 32 px final window, 50 % overlap,
        3 passes from 64 x 64 px, up to 4 refinement passes).
    mask : (H, W) bool, optional
        True where the pattern is valid in both images.  Windows with less than
        ``settings.min_valid_fraction`` valid pixels give NaN and take no part in
        validation or replacement.
    progress : bool
        Show a tqdm progress bar (one step per pass).

    Returns
    -------
    PIVResult
        Grid centres, ``u``/``v`` (px; midpoint convention), flags.

    Raises
    ------
    ValueError
        Images not 2-D, of different shapes, with NaN/inf, blank (constant),
        a mask of the wrong shape / dtype / all False, or a window larger than
        the image.
    PIVQualityError
        (a ``ValueError``) the pair does not correlate and
        ``settings.quality_check == "raise"``; with ``"warn"`` a
        ``RuntimeWarning`` is issued instead and the result returned.  Also where
        vectors over a periodic backdrop may have jumped a period and
        ``settings.periodic_check == "raise"``.

    Warns
    -----
    PeriodicBackdropWarning
        ``image_a`` shows a periodic backdrop and some vectors move by more than a
        quarter of its period (``settings.periodic_check == "warn"``, the default).

    Examples
    --------
    >>> from scipy.ndimage import gaussian_filter
    >>> a = gaussian_filter(np.random.default_rng(0).random((96, 96)), 1.0)
    >>> b = np.roll(a, (1, 2), axis=(0, 1))          # B = A moved by v=1, u=2
    >>> r = piv(a, b, settings=PIVSettings(window_px=(24, 24), n_passes=2))
    >>> round(float(np.median(r.u_px)), 2), round(float(np.median(r.v_px)), 2)
    (2.0, 1.0)
    """
    settings = PIVSettings() if settings is None else settings
    if not isinstance(settings, PIVSettings):
        raise TypeError(f"settings must be a PIVSettings; got {type(settings).__name__}")
    a, b, m = _check_inputs(image_a, image_b, mask)
    _check_window_fits(a.shape, settings.window_px)
    windows = _pass_windows(settings, (a.shape[0], a.shape[1]))
    # One pool of one thread per CPU for the whole call (none on one CPU): the chunks of
    # windows and the blocks of rows of every pass run on it, and the work that needs no
    # earlier pass (the periodic-backdrop check, the B-spline prefilter of both images)
    # is queued on it first, so it runs beside the first pass and its validation.
    cpus = usable_cpus()
    with ThreadPoolExecutor(max_workers=cpus) if cpus > 1 else contextlib.nullcontext() as pool:
        return _run(a, b, m, windows, settings, pool, progress)


def _run(a: npt.NDArray[np.float32], b: npt.NDArray[np.float32], m: BoolArray | None,
         windows: list[tuple[int, int]], settings: PIVSettings,
         pool: ThreadPoolExecutor | None, progress: bool) -> PIVResult:
    """The passes of :func:`piv` on checked inputs, on ``pool`` (None: this thread)."""
    def later(fn: Callable[..., _R], *args: object) -> Callable[[], _R]:
        """``fn(*args)`` started on the pool now (in this thread when first asked for, and
        once, without one); the call returned gives its result."""
        if pool is None:
            return functools.cache(functools.partial(fn, *args))
        return pool.submit(fn, *args).result

    periodic_of = (None if settings.periodic_check == "off"
                   else later(find_periodic_backdrop, a, m))
    total = len(windows) + settings.refinement_passes
    order = settings.interpolation_order
    deforms = settings.deformation == "symmetric" and total > 1
    coeff_of = (later(prefilter, a, order), later(prefilter, b, order)) if deforms else None

    def run_pass(window: tuple[int, int],
                 pred: tuple[GridInterpolant, GridInterpolant] | None) -> tuple[_Grid, _PassOutput]:
        grid = _make_grid((a.shape[0], a.shape[1]), window, settings.overlap)
        if pred is None:
            du, dv, pr, usable = _correlate_grid(a, b, m, m, grid, settings, pool=pool)
            return grid, _validate(0.0, 0.0, du, dv, pr, usable, settings)
        pu = pred[0](grid.y_px, grid.x_px)
        pv = pred[1](grid.y_px, grid.x_px)
        if settings.deformation == "symmetric":
            assert coeff_of is not None
            if settings.fast_coarse_passes and window != windows[-1]:
                src, src_order = (a, b), 0  # cv2 cubic convolution on the raw images
            else:
                src, src_order = (coeff_of[0](), coeff_of[1]()), order
            ad, bd, va, vb = deform_symmetric(
                src[0], src[1], pred[0], pred[1], order=src_order,
                valid=m, row_range=grid.row_range, col_range=grid.col_range, pool=pool,
            )
            du, dv, pr, usable = _correlate_grid(ad, bd, va, vb, grid, settings, pool=pool)
            return grid, _validate(pu, pv, du, dv, pr, usable, settings)
        # Integer window offset, split between the two images.
        sy = np.rint(pv).astype(np.intp)
        sx = np.rint(pu).astype(np.intp)
        oa = (-(sy // 2), -(sx // 2))
        ob = (sy + oa[0], sx + oa[1])
        pad = int(max(np.abs(sy).max(), np.abs(sx).max())) + 1
        ap = np.pad(a, pad)
        bp = np.pad(b, pad)
        vm = np.ones(a.shape, dtype=bool) if m is None else m
        vp = np.pad(vm, pad)  # outside the image: invalid
        shifted = _Grid(grid.window, grid.top + pad, grid.left + pad)
        du, dv, pr, usable = _correlate_grid(ap, bp, vp, vp, shifted, settings, oa, ob,
                                             pool=pool)
        return grid, _validate(pu, pv, sx - pu + du, sy - pv + dv, pr, usable, settings)

    history: list[float] = []
    ran: list[tuple[int, int]] = []
    with progress_bar(total=total, enabled=progress, desc="PIV", unit="pass") as bar:
        pred = None
        grid = out = None
        for window in windows:
            grid, out = run_pass(window, pred)
            ran.append(window)
            bar.update()
            pred = _predictor(grid, out, smooth=settings.smooth_predictor)
        assert grid is not None and out is not None and pred is not None
        for _ in range(settings.refinement_passes):
            grid, new = run_pass(windows[-1], pred)
            ran.append(windows[-1])
            both = np.isfinite(new.u_raw) & np.isfinite(out.u_raw)
            change = (new.u - out.u) ** 2 + (new.v - out.v) ** 2
            rms = float(np.sqrt(np.mean(change[both]))) if both.any() else math.inf
            history.append(rms)
            bar.set_postfix(rms_change_px=f"{rms:.4f}")
            bar.update()
            out = new
            if rms < settings.convergence_px:
                break
            pred = _predictor(grid, out, smooth=False)
        # off a terminal the bar is silent: one line for the whole correlation instead
        stage(bar, f"{len(ran)} passes, last window {_wxh(ran[-1])} px, "
                   f"{int(np.count_nonzero(np.isfinite(out.u_raw)))} valid vectors")

    periodic = None if periodic_of is None else periodic_of()
    jump = None if periodic is None else periodic.may_have_jumped(out.u, out.v) & out.usable
    _quality(out, settings, "" if periodic is None else
             f"; the reference shows a periodic backdrop ({periodic.describe()}): {_USE_FCD}")
    said: tuple[str, ...] = ()
    if periodic is not None and jump is not None and jump.any():
        largest = float(np.nanmax(np.abs(periodic.fractions(out.u, out.v))[:, jump]))
        said = (_periodic_message(periodic, int(jump.sum()), int(out.usable.sum()), largest),)
        if settings.periodic_check == "raise":
            raise PIVQualityError(said[0])
        warnings.warn(said[0], PeriodicBackdropWarning, stacklevel=3)
    if settings.replace_outliers:
        u, v, replaced = out.u, out.v, out.replaced
    else:
        u, v, replaced = out.u_raw, out.v_raw, np.zeros(out.u.shape, dtype=bool)
    return PIVResult(
        x_px=np.asarray(grid.x_px, dtype=np.float64),
        y_px=np.asarray(grid.y_px, dtype=np.float64),
        u_px=np.array(u, dtype=np.float64),
        v_px=np.array(v, dtype=np.float64),
        valid=out.usable & ~out.outlier,
        replaced=np.array(replaced, dtype=bool),
        peak_ratio=np.array(out.peak_ratio, dtype=np.float64),
        settings=settings,
        pass_windows_px=tuple(ran),
        rms_change_px=tuple(history),
        periodic=periodic,
        period_jump=jump,
        warnings=said,
    )


_USE_FCD = "use the fcd engine (--engine fcd), which demodulates a periodic backdrop"


def _periodic_message(periodic: PeriodicBackdrop, n_jump: int, n: int, largest: float) -> str:
    """One line: the periodic backdrop, the vectors that may have jumped, what to use."""
    return (f"PIV: the reference shows a periodic backdrop ({periodic.describe()}), which "
            f"correlates alike at a displacement and at one a period from it; {n_jump} of "
            f"{n} vectors ({100 * n_jump / max(n, 1):.0f} %) move by more than a quarter "
            f"period along it (up to {largest:.2f} of one) and may have jumped a whole "
            f"period: {_USE_FCD}")


def _quality(out: _PassOutput, settings: PIVSettings, hint: str = "") -> None:
    n = int(out.usable.sum())
    if n == 0:
        msg = (f"no interrogation window has >= {settings.min_valid_fraction:.0%} valid "
               "pixels with contrast in both images")
        raise PIVQualityError(msg)
    if settings.quality_check == "off":
        return
    med_pr = float(np.median(out.peak_ratio[out.usable]))
    frac = float(out.outlier[out.usable].mean())
    if med_pr >= settings.min_median_peak_ratio and frac <= settings.max_outlier_fraction:
        return
    msg = (
        f"image pair does not correlate: median peak ratio {med_pr:.2f} "
        f"(need >= {settings.min_median_peak_ratio:g}), outliers {frac:.0%} "
        f"(allowed <= {settings.max_outlier_fraction:.0%}) of {n} vectors; "
        "unrelated/corrupted images or displacement beyond the initial window?"
        f"{hint}"
    )
    if settings.quality_check == "raise":
        raise PIVQualityError(msg)
    warnings.warn(msg, RuntimeWarning, stacklevel=4)
