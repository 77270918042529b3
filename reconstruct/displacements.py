"""The displacement record every engine returns: a field on a grid of pixel positions,
and what the per-pixel engines share.

Engines (:mod:`fslab.reconstruct.piv`, :mod:`fslab.reconstruct.fcd`,
:mod:`fslab.reconstruct.flow`) subclass :class:`DisplacementField` with what is theirs
(PIV's peak ratios and passes, FCD's modulation and carriers, the flow's round trip);
what reads a field (the reconstructions, the scoring) needs only these. The per-pixel
engines share their input checks (:func:`image_pair`), the resampling onto the pairs'
midpoints (:func:`to_midpoints`), the flat-field normalisation that makes their checks
blind to the illumination (:func:`flat_field`), the test that a field explains the images
(:func:`mismatch`), the stepped grid they return (:func:`on_grid`) and the prior shift
(:func:`with_prior`). Conventions: pixel centres at integer coordinates, ``u`` along columns (x)
and ``v`` along rows (y), the displacement ``d = p - q`` of the pair placed at its
midpoint ``(p + q) / 2``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Literal, TypedDict

import cv2
import numpy as np
import numpy.typing as npt
import scipy.fft as sfft
from scipy import ndimage

from fslab import choices

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "ENGINES",
    "DisplacementField",
    "Engine",
    "GridFields",
    "as_image",
    "flat_field",
    "grid_lines",
    "image_pair",
    "mismatch",
    "on_grid",
    "pixel_grid",
    "to_midpoints",
    "with_prior",
]

F32 = npt.NDArray[np.float32]

#: The displacement engines the methods can run.
Engine = Literal["piv", "fcd", "flow"]
ENGINES = choices.ENGINES  # the names live where the parser reads them cheaply
#: The midpoint resampling stops when no position moves by more than this (px).
CONVERGED_PX = 1e-4


@dataclass(frozen=True, kw_only=True)
class DisplacementField:
    """A displacement field on a grid (all arrays read-only).

    Attributes
    ----------
    x_px : (nx,) float64
        Column coordinate of the grid's points (px; (0, 0) the centre of the top-left
        pixel).
    y_px : (ny,) float64
        Row coordinate of the grid's points (px).
    u_px, v_px : (ny, nx) float64
        Displacement along x (columns) and y (rows), px, positive toward larger index;
        NaN where the engine returns none.
    valid : (ny, nx) bool
        A measured displacement the engine's checks passed.
    masked : dict of str to int
        What the engine dropped, by reason: pixels for the per-pixel engines (FCD, the
        flow), vectors for PIV; empty where the engine does not count.
    warnings : tuple of str
        One line per region the engine dropped, with its count and reason, and any
        other warning of the run (:func:`fslab.reconstruct.engines.displacements`
        records them here).
    """

    x_px: FloatArray
    y_px: FloatArray
    u_px: FloatArray
    v_px: FloatArray
    valid: BoolArray
    masked: dict[str, int] = dataclasses.field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, np.ndarray):
                val.flags.writeable = False

    @property
    def support_px(self) -> tuple[int, int]:
        """The image region ``(height, width)`` one displacement depends on (px): a PIV
        window, FCD's band-pass kernel."""
        raise NotImplementedError(f"{type(self).__name__} does not say its support")

    def quality_fields(self) -> dict[str, npt.NDArray[np.generic]]:
        """The engine's own per-point quality arrays, by name (for the vector file)."""
        return {}

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(ny, nx)``."""
        return (self.y_px.size, self.x_px.size)

    @property
    def grid_px(self) -> tuple[FloatArray, FloatArray]:
        """2-D ``(x, y)`` coordinates of every point, each ``(ny, nx)``."""
        xg, yg = np.meshgrid(self.x_px, self.y_px)
        return xg, yg


def pixel_grid(shape: tuple[int, int]) -> tuple[F32, F32]:
    """Every pixel's column and row coordinate, each ``shape`` (float32)."""
    ny, nx = shape
    return (np.arange(nx, dtype=np.float32)[None, :].repeat(ny, 0),
            np.arange(ny, dtype=np.float32)[:, None].repeat(nx, 1))


def remap(field_: F32, x: F32, y: F32) -> F32:
    """``field_`` at the sub-pixel positions ``(x, y)`` (bilinear, edge values beyond)."""
    return np.asarray(cv2.remap(field_, x, y, interpolation=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE), dtype=np.float32)


def grid_lines(shape: tuple[int, int], step_px: int
               ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """The rows and columns of every ``step_px``-th pixel, centred in an image of
    ``shape``: the grid a per-pixel engine returns."""
    ny, nx = shape
    return (np.arange((ny - 1) % step_px // 2, ny, step_px),
            np.arange((nx - 1) % step_px // 2, nx, step_px))


def to_midpoints(u: F32, w: F32, good: BoolArray, *, at: Literal["measurement", "reference"],
                 iterations: int = 8, step_px: int = 1) -> tuple[F32, F32, BoolArray]:
    """A per-pixel field given at the pair's measurement points (or reference points),
    resampled onto the midpoints at the pixels of the grid :func:`grid_lines` gives.

    A midpoint ``x`` belongs to the measurement point ``r = x + d(r) / 2`` (the
    reference point ``q = x - d(q) / 2``), found by fixed-point iteration with bilinear
    samples, which converges while ``|grad d| / 2 < 1``.

    Parameters
    ----------
    u, w : (ny, nx) float32
        The field along columns and rows at every pixel (its points).
    good : (ny, nx) bool
        Where it is trusted.
    at : {"measurement", "reference"}
        Which point of the pair the field is given at.
    iterations : int
        Most iterations (they stop when nothing moves by ``CONVERGED_PX``).
    step_px : int
        The grid's step: the midpoints are found at its points only.

    Returns
    -------
    u_mid, w_mid : (len(rows), len(cols)) float32
    valid : (len(rows), len(cols)) bool
        Where every pixel the bilinear sample leans on is good and inside the image.
    """
    ny, nx = u.shape
    sign = 0.5 if at == "measurement" else -0.5
    rows, cols = grid_lines((ny, nx), step_px)
    xs = np.broadcast_to(cols.astype(np.float32)[None, :], (rows.size, cols.size))
    ys = np.broadcast_to(rows.astype(np.float32)[:, None], (rows.size, cols.size))
    uf = np.where(good, u, 0.0).astype(np.float32)
    wf = np.where(good, w, 0.0).astype(np.float32)
    at_grid = np.ix_(rows, cols)
    rx, ry = xs + sign * uf[at_grid], ys + sign * wf[at_grid]
    for _ in range(iterations):
        nx_, ny_ = xs + sign * remap(uf, rx, ry), ys + sign * remap(wf, rx, ry)
        change = float(np.max(np.abs(nx_ - rx) + np.abs(ny_ - ry), initial=0.0))
        rx, ry = nx_, ny_
        if change < CONVERGED_PX:
            break
    valid = remap(good.astype(np.float32), rx, ry) > 1.0 - 1e-6
    valid &= (rx >= 0) & (rx <= nx - 1) & (ry >= 0) & (ry <= ny - 1)
    return remap(uf, rx, ry), remap(wf, rx, ry), valid


#: Above this RMS radius (px) :func:`_blur` filters in Fourier space: OpenCV's kernel
#: grows with the radius (8 sigma + 1 taps), the transform does not. On 2048 px: 0.49 s
#: against 0.10 s at 41 px, about even at 20 px; the two agree to 1e-4 of the contrast.
FFT_BLUR_SIGMA_PX = 20.0

#: A blur at least twice this RMS radius (px) is done on the image reduced by the largest
#: integer factor that leaves it this radius or more (pixel areas averaged, blurred,
#: bilinearly enlarged back): the block average adds ``factor²/12`` px² to the blur's
#: variance and the enlargement's error scales with ``(factor / sigma)²``, both a few 1e-4
#: or less at 24 px.  On the shipped checkerboard at 1024 px (FCD's 118 px flat field:
#: factor 4) the result differs from the transform's by 5e-5 of its largest value at most
#: (the transform and OpenCV's direct filter, both float32, differ by 4e-5), and FCD's
#: displacements by 2.4e-5 px at most (1.5e-5 px at 512 px, factor 2); it costs 5 ms
#: instead of 90-150 ms.
REDUCED_BLUR_SIGMA_PX = 24.0


def _blur(a: F32, sigma: float) -> F32:
    """A Gaussian blur of RMS radius ``sigma`` px, mirrored at the edges."""
    if sigma <= FFT_BLUR_SIGMA_PX:
        return np.asarray(cv2.GaussianBlur(a, (0, 0), sigmaX=sigma, sigmaY=sigma,
                                           borderType=cv2.BORDER_REFLECT), dtype=np.float32)
    ny, nx = a.shape
    # a reduced image of 8 px a side at least, so that its mirrored edges stay edges
    factor = min(int(sigma // REDUCED_BLUR_SIGMA_PX), ny // 8, nx // 8)
    if factor >= 2:
        # the reduced grid spans the same extent as the image (OpenCV's pixel-area
        # average and its bilinear enlargement share the pixel-centre convention), so
        # its mirrored edges are the image's
        small = cv2.resize(np.asarray(a, np.float32), (round(nx / factor), round(ny / factor)),
                           interpolation=cv2.INTER_AREA)
        s = sigma * small.shape[1] / nx, sigma * small.shape[0] / ny
        small = cv2.GaussianBlur(small, (0, 0), sigmaX=s[0], sigmaY=s[1],
                                 borderType=cv2.BORDER_REFLECT)
        return np.asarray(cv2.resize(small, (nx, ny), interpolation=cv2.INTER_LINEAR),
                          dtype=np.float32)
    return _fft_blur(a, sigma)


def _fft_blur(a: F32, sigma: float) -> F32:
    """:func:`_blur` in Fourier space (the image mirrored by 4 sigma, OpenCV's kernel reach,
    so that the transform's wrap-around meets only the mirror), the Gaussian's exact
    transfer function."""
    ny, nx = a.shape
    pad = min(math.ceil(4 * sigma), ny - 1, nx - 1)
    big = cv2.copyMakeBorder(np.asarray(a, np.float32), pad, pad, pad, pad,
                             cv2.BORDER_REFLECT)
    size = (sfft.next_fast_len(big.shape[0], real=True),
            sfft.next_fast_len(big.shape[1], real=True))  # zeros beyond the mirror
    fy = sfft.fftfreq(size[0]).astype(np.float32)
    fx = sfft.rfftfreq(size[1]).astype(np.float32)
    gain = np.exp(-2 * (np.pi * sigma) ** 2 * (fy[:, None] ** 2 + fx[None, :] ** 2))
    out = sfft.irfft2(sfft.rfft2(big, s=size, workers=-1) * gain, s=size, workers=-1)
    return np.ascontiguousarray(out[pad:pad + ny, pad:pad + nx], dtype=np.float32)


#: :func:`flat_field`: where an image's local RMS contrast is under this share of its
#: 90th percentile over the image, it is divided by that floor instead (a region without
#: pattern, beyond a slab or a lost backdrop, is not blown up to full contrast: it keeps
#: its contrast relative to the image's, which the engines' checks then see as low).
FLAT_FIELD_FLOOR = 0.2


def flat_field(image: F32, sigma_px: float) -> F32:
    """``image`` less its local mean, over its local RMS contrast: blind to a gain and
    an offset, global or varying over much more than ``sigma_px`` (a backlight's
    falloff, a flicker, another exposure).

    Both local statistics are Gaussian averages of RMS radius ``sigma_px``, which the
    engines choose as several of their kernels, so that the contrast the field itself
    changes (a backdrop compressed or blurred by a ripple) is not normalised away. A
    contrast under ``FLAT_FIELD_FLOOR`` of the image's 90th percentile is divided by that
    floor instead.

    Parameters
    ----------
    image : (ny, nx) float32
    sigma_px : float
        RMS radius of the local averages (px, > 0).

    Returns
    -------
    (ny, nx) float32
        Zero local mean, unit local RMS contrast wherever the image has contrast.
    """
    a = np.asarray(image, np.float32)
    high = a - _blur(a, sigma_px)
    rms = np.sqrt(np.maximum(_blur(high * high, sigma_px), 0.0))
    top = float(np.percentile(rms, 90))
    if top <= 0.0:
        return np.zeros_like(a)
    return np.asarray(high / np.maximum(rms, FLAT_FIELD_FLOOR * top), dtype=np.float32)


def mismatch(image: F32, moved: F32, good: BoolArray, sigma_px: float) -> F32:
    """How far a field fails to explain an image: the local RMS difference between
    ``image`` and the other image ``moved`` by the field onto it, over ``image``'s local
    RMS contrast, both Gaussian averages of RMS radius ``sigma_px`` (the difference over
    the ``good`` pixels only). 0 for a field that explains the pair; about 1.4 for one
    that matches nothing (two unrelated textures). The engines give it their images
    after :func:`flat_field`, so that a pair of different brightness matches."""
    weight = _blur(good.astype(np.float32), sigma_px)
    contrast = _blur((image - _blur(image, sigma_px)) ** 2, sigma_px)
    miss = _blur(np.where(good, (image - moved) ** 2, 0.0).astype(np.float32), sigma_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(np.sqrt(miss / weight / contrast), dtype=np.float32)


def as_image(engine: str, name: str, img: npt.ArrayLike, *, min_px: int) -> F32:
    """One image as float32, checked: 2-D, at least ``min_px`` each way, finite (one line
    naming the engine and the image)."""
    a = np.asarray(img)
    if a.ndim != 2 or min(a.shape) < min_px:
        raise ValueError(f"{engine}: {name} must be a 2-D image of at least {min_px} px "
                         f"each way, got shape {a.shape}")
    f = a.astype(np.float32)
    if not np.isfinite(f).all():
        raise ValueError(f"{engine}: {name} has non-finite pixels")
    return f


def image_pair(engine: str, reference: npt.ArrayLike, measurement: npt.ArrayLike,
               mask: npt.ArrayLike | None, *, min_px: int) -> tuple[F32, F32, BoolArray]:
    """The two images as float32 and the mask of pixels to return, checked (one line
    naming the engine).

    Raises
    ------
    ValueError
        An image that is not 2-D, smaller than ``min_px`` either way, or not finite; shapes
        that differ.
    """
    ref = as_image(engine, "reference", reference, min_px=min_px)
    meas = as_image(engine, "measurement", measurement, min_px=min_px)
    if meas.shape != ref.shape:
        raise ValueError(f"{engine}: measurement shape {meas.shape} differs from the "
                         f"reference's {ref.shape}")
    keep = np.ones(ref.shape, bool) if mask is None else np.asarray(mask, bool)
    if keep.shape != ref.shape:
        raise ValueError(f"{engine}: mask shape {keep.shape} differs from the images' "
                         f"{ref.shape}")
    return ref, meas, keep


class GridFields(TypedDict):
    """The :class:`DisplacementField` arguments :func:`on_grid` gives."""

    x_px: FloatArray
    y_px: FloatArray
    u_px: FloatArray
    v_px: FloatArray
    valid: BoolArray


def on_grid(u_mid: F32, w_mid: F32, valid: BoolArray,
            lines: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]) -> GridFields:
    """The midpoint field of :func:`to_midpoints` as a grid (sample any per-pixel array
    alike with ``np.ix_(*lines)``).

    Parameters
    ----------
    u_mid, w_mid, valid : (len(rows), len(cols)) arrays
        From :func:`to_midpoints`.
    lines : (rows, cols)
        The grid's rows and columns (:func:`grid_lines` with the step given to
        :func:`to_midpoints`).

    Returns
    -------
    GridFields
        ``x_px``, ``y_px``, ``u_px``, ``v_px`` (NaN where not valid) and ``valid``: the
        :class:`DisplacementField` arguments.
    """
    rows, cols = lines
    return GridFields(x_px=cols.astype(np.float64), y_px=rows.astype(np.float64),
                      u_px=np.where(valid, u_mid, np.nan).astype(np.float64),
                      v_px=np.where(valid, w_mid, np.nan).astype(np.float64),
                      valid=np.asarray(valid, bool))


def _shifted(img: F32, dx: float, dy: float) -> F32:
    """``out(x, y) = img(x - dx, y - dy)``, mirrored beyond the edges: whole pixels by
    indexing, a fraction of one by a cubic B-spline (exact positions, no quantisation; its
    mild low-pass is the same for both images of a pair and moves no phase)."""
    if not (dx or dy):
        return img
    if float(dx).is_integer() and float(dy).is_integer():
        ix, iy = int(dx), int(dy)
        pad = max(abs(ix), abs(iy))
        big = np.pad(img, pad, mode="reflect")
        ny, nx = img.shape
        return np.ascontiguousarray(big[pad - iy:pad - iy + ny, pad - ix:pad - ix + nx])
    return np.asarray(ndimage.shift(img, (dy, dx), order=3, mode="mirror"), dtype=np.float32)


EngineRun = Callable[[F32, F32, "BoolArray | None"], DisplacementField]


def with_prior(run: EngineRun, reference: F32, measurement: F32, mask: BoolArray | None,
               prior_px: tuple[float, float], *, subpixel: bool = False
               ) -> DisplacementField:
    """An engine run on the pair brought together by a prior displacement, the prior
    added back.

    For an engine that needs displacements small against its backdrop (FCD's half a
    period) or its search (an optical flow's patches), a pair whose whole field is
    shifted by a known amount (a stereo camera's view through a flat layer) is first
    brought together: each image moves by half the prior in opposite directions, so that
    the pairs' midpoints stay where they were; what is found is the rest, and the prior is
    added back. The pixels the moves bring in from beyond the edges are not returned.
    The moves are whole pixels (no interpolation: the flow's dots, sampled near their
    Nyquist limit, would take the interpolation's error: a 0.7 px cubic shift of each
    image of a 20 mm flat's stereo pair moved its level by 0.1 %), or with ``subpixel``
    exact (a cubic B-spline: FCD's carriers, several pixels long, lose nothing to it, and
    a residual of up to a pixel is a sixth of a 7 px period that FCD then has not).

    Parameters
    ----------
    run : callable
        ``run(reference, measurement, mask) -> DisplacementField``.
    reference, measurement : (ny, nx) float32
    mask : (ny, nx) bool or None
        Pixels (midpoints) to return.
    prior_px : (float, float)
        The prior displacement along columns and rows (px).
    subpixel : bool
        Move the images by exactly half the prior each, not by whole pixels.
    """
    if subpixel:  # half the prior each way; under 1e-3 px it is left to the engine
        ax, ay = (0.0 if abs(p) < 2e-3 else p / 2 for p in prior_px)
    else:
        ax, ay = (float(round(p / 2)) for p in prior_px)
    if not (ax or ay):
        return run(reference, measurement, mask)
    ny, nx = reference.shape
    keep = np.ones((ny, nx), bool) if mask is None else np.asarray(mask, bool).copy()
    bx, by = math.ceil(abs(ax)), math.ceil(abs(ay))
    keep[:by, :], keep[ny - by:, :], keep[:, :bx], keep[:, nx - bx:] = False, False, False, False
    res = run(_shifted(reference, ax, ay), _shifted(measurement, -ax, -ay), keep)
    return dataclasses.replace(res, u_px=res.u_px + 2 * ax, v_px=res.v_px + 2 * ay)
