r"""A vertical camera's scale from its own image of a periodic backdrop, or of a target.

What FCD users do instead of photographing a target: the checkerboard under the
liquid has a known period, so the period it has in the camera's reference image is
the camera's scale on the pattern plane (px per mm). With the camera's distance to
the pattern that fixes a vertical pinhole: its focal length in px is the scale times
the distance.

The period is found from the image's two carrier wavevectors: FCD's
:func:`fslab.reconstruct.fcd.find_carriers` finds them to the FFT's bin, and each is
refined to a fraction of a bin by the mean phase step of the carrier's analytic
signal (the band around its peak, back in image space), weighted by its amplitude:
the phase advance across the whole image over its width. A checkerboard of period
:math:`P` (two squares) along its sides has its fundamental peaks on the diagonals,
:math:`\mathbf k_\pm = (2\pi/P)(1, \pm 1)` in its own axes, so the sum and the
difference of the two carriers lie along its sides, each of length :math:`4\pi/P`.
Their two periods differ when the camera does not look square-on (a tilt of θ about
a side shortens the other by cos θ: 1 % at 8°).

A random-dot backdrop has no period: then one image of the calibration target laid
on the pattern plane gives the scale (:func:`target_scale`), from the affine map of
its grid (found as for a calibration) to its image points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import fft as sfft

from fslab.reconstruct.calibration import (
    CalibrationOptions,
    CheckerboardSpec,
    GridMatch,
    TargetSpec,
    detect_dots,
    find_checkerboard,
    index_grid,
)
from fslab.reconstruct.fcd import find_carriers
from fslab.sections import CalibrationSetup

__all__ = ["MIN_PERIOD_PX", "BackdropScale", "TargetScale", "checkerboard_scale",
           "target_scale"]

#: Periods under this (px) bias the scale: the squares' higher harmonics alias onto
#: the carriers. Measured on box-filtered checkerboards at 256 and 512 px with 2 %
#: noise, turned by 0, 7, 20 and 30 deg: under 0.01 % from 8 px to 40 px, 0.05-0.19 %
#: at 6.5 px (a board along the pixel axes).
MIN_PERIOD_PX = 8.0

#: The band kept around each carrier, as a fraction of its length: it holds the peak
#: spread by the window (a few bins) and leaves out the other carrier (sqrt 2 times
#: as far), the mean (1 times) and the squares' harmonics (sqrt 5 - 1 = 1.24 times).
BAND_FRACTION = 0.5


@dataclass(frozen=True)
class BackdropScale:
    """A checkerboard's scale in one image.

    Attributes
    ----------
    px_per_mm : float
        The scale on the pattern's plane as seen: the geometric mean of the two
        sides' periods over ``period_mm``.
    period_px : (float, float)
        The pattern's period (two squares) along its two sides, in px.
    sides_deg : float
        The direction of the first side from the image's +u axis, counter-clockwise
        seen with v down (-45..45 deg).
    anisotropy_pct : float
        How much longer the first side's period is than the second's (0 when the
        camera looks square-on).
    """

    px_per_mm: float
    period_px: tuple[float, float]
    sides_deg: float
    anisotropy_pct: float


def _refined(spectrum: npt.NDArray[np.complex128], k: tuple[float, float]
             ) -> tuple[float, float]:
    """The carrier near ``k`` (rad/px): its analytic signal's mean phase step along u, v."""
    ny, nx = spectrum.shape
    kx = 2 * np.pi * np.fft.fftfreq(nx)
    ky = 2 * np.pi * np.fft.fftfreq(ny)
    band = np.hypot(kx[None, :] - k[0], ky[:, None] - k[1]) < BAND_FRACTION * math.hypot(*k)
    g = sfft.ifft2(spectrum * band, workers=-1)
    # sum over the image of g(r + e) conj g(r): the phase steps weighted by the amplitude
    step_u = np.angle(np.sum(g[:, 1:] * np.conj(g[:, :-1])))
    step_v = np.angle(np.sum(g[1:, :] * np.conj(g[:-1, :])))
    return float(step_u), float(step_v)


def checkerboard_scale(image: npt.ArrayLike, period_mm: float) -> BackdropScale:
    """The scale (px/mm) of a checkerboard of period ``period_mm`` in ``image``.

    Parameters
    ----------
    image : (ny, nx) array
        The checkerboard, without refraction (a reference image) or through a flat
        layer (then the scale is that of the apparent pattern).
    period_mm : float
        The checkerboard's period along its sides (two squares), mm.

    Returns
    -------
    BackdropScale

    Raises
    ------
    ValueError
        One line when the image shows no periodic pattern.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise ValueError(f"checkerboard_scale: image must be 2-D, got shape {img.shape}")
    if not (math.isfinite(period_mm) and period_mm > 0):
        raise ValueError(f"checkerboard_scale: period_mm={period_mm!r} must be > 0")
    k1, k2 = find_carriers(img)
    ny, nx = img.shape
    window = np.outer(np.hanning(ny), np.hanning(nx))
    spectrum = sfft.fft2((img - img.mean()) * window, workers=-1)
    a = np.array(_refined(spectrum, k1))
    b = np.array(_refined(spectrum, k2))
    side1, side2 = a - b, a + b  # along the squares' sides, each 4 pi / period long
    if abs(side1[1]) > abs(side1[0]):  # the first side the one nearer +u
        side1, side2 = side2, side1
    p1, p2 = (4 * np.pi / float(np.hypot(*s)) for s in (side1, side2))
    angle = math.degrees(math.atan2(-side1[1], side1[0]))  # v down: counter-clockwise +
    angle = (angle + 90.0) % 180.0 - 90.0
    return BackdropScale(px_per_mm=math.sqrt(p1 * p2) / period_mm, period_px=(p1, p2),
                         sides_deg=angle, anisotropy_pct=100.0 * (p1 / p2 - 1.0))


@dataclass(frozen=True)
class TargetScale:
    """The scale of one image of the calibration target on the pattern plane.

    Attributes
    ----------
    px_per_mm : float
        The geometric mean of the affine map's two singular values (px per mm).
    anisotropy_pct : float
        How much the larger singular value exceeds the smaller (0: square-on).
    points : int
        The target points (dots or corners) found.
    residual_rms_px : float
        The points' RMS distance from the affine map: a few hundredths of a px for a
        vertical camera without distortion; more for a tilted or distorting one.
    """

    px_per_mm: float
    anisotropy_pct: float
    points: int
    residual_rms_px: float


def target_scale(image: npt.ArrayLike, setup: CalibrationSetup, *,
                 origin_px: tuple[float, float] | None = None,
                 x_point_px: tuple[float, float] | None = None) -> TargetScale:
    """The scale (px/mm) of an image of the target ``setup`` describes, lying at z = 0.

    The target's points are found and indexed as for a calibration
    (:func:`~fslab.reconstruct.calibration.find_checkerboard`, or
    :func:`~fslab.reconstruct.calibration.detect_dots` and
    :func:`~fslab.reconstruct.calibration.index_grid` with the default options), and
    the affine map from their target coordinates (mm) to the image (px) is fitted by
    least squares: a vertical pinhole maps a plane parallel to its sensor affinely.

    Raises
    ------
    CalibrationError
        The target is not found (one line).
    """
    opts = CalibrationOptions()
    match: GridMatch
    if setup.target == "checkerboard":
        spec = CheckerboardSpec(corners_x=setup.cols, corners_y=setup.rows,
                                pitch_mm=setup.pitch_mm,
                                origin="centre" if origin_px is None else "pixel",
                                origin_px=origin_px, x_axis=setup.x_axis_image)
        match = find_checkerboard(image, spec, mirrored=opts.mirrored)
    else:
        det = opts.detection
        dots = detect_dots(image, dark_dots=det.dark_dots, threshold=det.threshold,
                           block_px=det.block_px, min_area_px=det.min_area_px,
                           max_area_px=det.max_area_px, grow_px=det.grow_px,
                           border_px=det.border_px, min_contrast=det.min_contrast)
        match = index_grid(dots, TargetSpec.from_setup(setup),
                           search_fraction=opts.search_fraction, min_dots=opts.min_dots,
                           mirrored=opts.mirrored, origin_px=origin_px, x_point_px=x_point_px)
    obj = np.column_stack([match.object_mm, np.ones(len(match))])
    coef, *_ = np.linalg.lstsq(obj, match.image_px, rcond=None)  # (3, 2): [J^T; offset]
    resid = match.image_px - obj @ coef
    sv = np.linalg.svd(coef[:2].T, compute_uv=False)
    return TargetScale(px_per_mm=float(np.sqrt(sv[0] * sv[1])),
                       anisotropy_pct=float(100.0 * (sv[0] / sv[1] - 1.0)), points=len(match),
                       residual_rms_px=float(np.sqrt(np.mean(np.sum(resid**2, axis=1)))))
