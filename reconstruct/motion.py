r"""Camera or backdrop motion between the reference and the measurement image.

A camera (or the pattern behind the liquid) that moves between the two images adds its
own displacement to every vector, and a method that integrates the field (FS-SS) reads a
uniform displacement as a uniform slope: a tilt of :math:`\arctan(|\bar d| / h^*)`. Two
remedies, applied to the :class:`~fslab.reconstruct.displacements.DisplacementField` an
engine returns (PIV, FCD, the flow alike), before any method reads it:

* :func:`motion_from_still` (the better one): the motion is the displacement seen in a
  region the user marks as not under the interface (a wall, a dry margin, the table
  outside the tank), where the images would agree without it. It is estimated as a
  *uniform shift*: the robust mean of the vectors whose whole support (a PIV window,
  FCD's kernel) lies in the region. A rotation or a change of scale is not modelled: the
  shift is what a camera that translates, or a backdrop that slides, gives.
* :func:`motion_from_mean`: the mean displacement of the valid field (Moisy et al.
  2009; thesis 5.2.1). It removes the surface's own mean slope too, so it is right
  only where that is zero: a whole number of wavelengths across the field, a level
  mean surface.

:func:`uniform_part` tells when a field has a uniform part no level surface can give,
for the warning a method prints when neither remedy is asked for (:func:`motion_warning`).
:func:`compensated_displacements` runs the engine and the chosen remedy: the one place
every method and engine goes through.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.engines import EngineSettings, displacements
from fslab.reconstruct.fcd import FCDSettings
from fslab.reconstruct.flow import FlowSettings
from fslab.reconstruct.integration import integrate_gradient
from fslab.reconstruct.truth import window_coverage

__all__ = [
    "CameraMotion",
    "UniformPart",
    "compensated_displacements",
    "motion_from_mean",
    "motion_from_still",
    "motion_warning",
    "remove_motion",
    "still_motion",
    "still_vectors",
    "uniform_part",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Fewest still vectors a motion is estimated from: a robust mean of fewer is one or two
#: vectors' error, and the region is then hardly larger than the engine's support.
MIN_STILL_VECTORS = 5
#: A still vector's support must lie this much inside the still region (the fraction
#: ``window_coverage`` gives; the same test as the PIV's interior statistics).
STILL_COVERAGE = 0.999
#: The uniform-part test integrates at most this many grid points along each axis (the
#: field is subsampled: the relief it bounds is a large-scale quantity).
RELIEF_NODES = 128


@dataclass(frozen=True)
class CameraMotion:
    """The motion found in one camera's field (and subtracted from it).

    Attributes
    ----------
    camera : str
    source : {"still", "mean"}
        From the still region's vectors (their robust mean) or the mean of the valid field.
    u_px, v_px : float
        The uniform shift along columns and rows, px (reference to measurement).
    n_vectors : int
        Vectors it was estimated from.
    spread_px : float
        RMS of those vectors about it, px (the still region's noise and any motion that
        is not a shift).
    scale : float
        What the shift found was multiplied by to be the one removed (1: the same shift
        at every depth, a camera that turned; a camera or backdrop that slid is seen
        larger through the stack than beside it, see :func:`compensated_displacements`).
    """

    camera: str
    source: Literal["still", "mean"]
    u_px: float
    v_px: float
    n_vectors: int
    spread_px: float
    scale: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """The record ``result.json`` keeps (``diagnostics.camera_motion``)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class UniformPart:
    """The uniform part of a displacement field, and what a level surface can give.

    Attributes
    ----------
    u_px, v_px : float
        Mean displacement of the valid vectors along columns and rows, px.
    bound_u_px, bound_v_px : float
        The largest mean a level surface of the field's own relief can give along each
        axis (:func:`uniform_part`), px.
    standard_error_px : float
        Standard error of the mean, px.
    """

    u_px: float
    v_px: float
    bound_u_px: float
    bound_v_px: float
    standard_error_px: float

    @property
    def reads_as_slope(self) -> bool:
        """Whether the mean is more than a level surface can give along either axis and
        more than three standard errors (a measured, not a noise, mean)."""
        over = abs(self.u_px) > self.bound_u_px or abs(self.v_px) > self.bound_v_px
        return over and math.hypot(self.u_px, self.v_px) > 3.0 * self.standard_error_px


def _valid(field: DisplacementField) -> BoolArray:
    return np.asarray(field.valid & np.isfinite(field.u_px) & np.isfinite(field.v_px), bool)


def remove_motion(field: DisplacementField, motion: CameraMotion) -> DisplacementField:
    """``field`` less the uniform shift ``motion``, in the reference image's frame (same
    record type, same validity).

    A vector pairs a reference point q with a measurement point p' = p + s, p where the
    measurement would show it without the motion s: its displacement is d' - s and its
    midpoint (p + q) / 2 = m' - s / 2. So the grid moves by half the motion too (a whole
    grid, still regular), which matters wherever the field varies across it (a stereo
    camera's flat-layer shift varies with the view angle: 0.1 % of dz for a 1 px motion).
    """
    return dataclasses.replace(field, x_px=field.x_px - 0.5 * motion.u_px,
                               y_px=field.y_px - 0.5 * motion.v_px,
                               u_px=field.u_px - motion.u_px, v_px=field.v_px - motion.v_px)


def motion_from_mean(field: DisplacementField, camera: str) -> CameraMotion:
    """The mean displacement of the valid vectors as the motion (right only where the
    surface's mean slope over them is zero).

    Raises
    ------
    ValueError
        No valid vector.
    """
    ok = _valid(field)
    if not ok.any():
        raise ValueError(f"camera {camera!r}: no valid vector to take the mean displacement of")
    u, w = field.u_px[ok], field.v_px[ok]
    mu, mv = float(u.mean()), float(w.mean())
    spread = float(np.sqrt(np.mean((u - mu) ** 2 + (w - mv) ** 2)))
    return CameraMotion(camera, "mean", mu, mv, int(ok.sum()), spread)


def still_vectors(field: DisplacementField, still: BoolArray) -> BoolArray:
    """The valid vectors of ``field`` whose whole support lies in the ``still`` pixels."""
    return _valid(field) & (window_coverage(still, field) > STILL_COVERAGE)


def motion_from_still(field: DisplacementField, still: BoolArray, camera: str,
                      *, where: str = "still region") -> CameraMotion:
    """The uniform shift seen in the region not under the interface: the robust mean of
    the vectors whose support lies in it.

    Parameters
    ----------
    field : DisplacementField
        The engine's field over (at least) the still region.
    still : (H, W) bool
        The still pixels.
    camera : str
    where : str
        How the region is named in an error (its file or setup field).

    Raises
    ------
    ValueError
        Fewer than :data:`MIN_STILL_VECTORS` vectors lie in the region.
    """
    sel = still_vectors(field, still)
    n = int(sel.sum())
    if n < MIN_STILL_VECTORS:
        h, w = field.support_px
        raise ValueError(f"{where}: camera {camera!r}: {n} displacement vectors lie wholly in "
                         f"it, need at least {MIN_STILL_VECTORS}: make it larger than the "
                         f"engine's support ({w}x{h} px) or mark a larger region")
    u, w_ = field.u_px[sel], field.v_px[sel]
    # the mean of the vectors within 4 median distances of their median (4.7 sigma of
    # isotropic Gaussian noise, whose median radial distance is 1.18 sigma): the median
    # alone follows an engine's ripple at the backdrop's period where the region holds
    # few periods (FCD: 0.02-0.06 px on a 96 px band), the plain mean a PIV outlier
    dist = np.hypot(u - np.median(u), w_ - np.median(w_))
    keep = dist <= 4.0 * float(np.median(dist)) + 1e-12
    mu, mv = float(u[keep].mean()), float(w_[keep].mean())
    spread = float(np.sqrt(np.mean((u - mu) ** 2 + (w_ - mv) ** 2)))
    return CameraMotion(camera, "still", mu, mv, n, spread)


def uniform_part(field: DisplacementField) -> UniformPart:
    r"""The mean of a field and the largest mean a level surface could give it.

    A displacement field that a surface makes is (to first order) a gradient,
    :math:`d = \nabla\phi` (FS-SS: :math:`\phi = -h^* h`), and its mean over a field of
    width :math:`W` is the difference of :math:`\phi` between the field's edges over
    :math:`W`. A level surface (an undulation about a horizontal mean, no tilt of its
    own) gives a mean only through the part of a wavelength at the edges, so about its
    relief :math:`R` over :math:`W` at most. :math:`R` is measured as the relief of the
    potential of the field less its mean (that removes any uniform part, a tilt or a
    motion alike), along each grid line of the axis: the bound along x is the rows'
    relief over their width, averaged (a wave along x has no relief along y, so any mean
    of v is more than it can give). Removing the mean plane from a level wave raises
    its relief: over 2.5 wavelengths a sine's mean is 0.62 of the bound, so a level
    wave at least about a wavelength across the field stays within it. A mean beyond the
    bound is a tilt of the surface, a motion of the camera or backdrop, or a surface
    longer than the field (half a wavelength is indistinguishable from a tilt); the
    images alone cannot tell which.

    Returns
    -------
    UniformPart
    """
    ok = _valid(field)
    n = int(ok.sum())
    if n < 2:
        return UniformPart(0.0, 0.0, math.inf, math.inf, math.inf)
    mu, mv = float(field.u_px[ok].mean()), float(field.v_px[ok].mean())
    ny, nx = field.shape
    sy, sx = max(1, -(-ny // RELIEF_NODES)), max(1, -(-nx // RELIEF_NODES))
    rows, cols = slice(None, None, sy), slice(None, None, sx)
    sub = ok[rows, cols]
    bound_u = bound_v = math.inf
    if sub.sum() >= 4 and min(sub.shape) >= 2:
        xs, ys = field.x_px[cols], field.y_px[rows]
        phi = integrate_gradient(np.where(sub, field.u_px[rows, cols] - mu, np.nan),
                                 np.where(sub, field.v_px[rows, cols] - mv, np.nan),
                                 spacing_mm=(float(np.mean(np.diff(ys))),
                                             float(np.mean(np.diff(xs)))), mask=sub)
        bound_u = _line_bound(phi, sub, xs)
        bound_v = _line_bound(phi.T, sub.T, ys)
    du, dv = field.u_px[ok] - mu, field.v_px[ok] - mv
    # the vectors are correlated over the support, so this understates the error of the
    # mean; it only keeps a noise-level mean of a flat field from warning
    sem = float(np.sqrt(np.mean(du**2 + dv**2) / n))
    return UniformPart(mu, mv, bound_u, bound_v, sem)


def _line_bound(phi: FloatArray, ok: BoolArray, coords: FloatArray) -> float:
    """The largest mean of ∂φ/∂(axis 1) a level surface of relief ``phi`` gives: along each
    line, its relief over its extent, averaged with the line's valid points as weights."""
    total = weight = 0.0
    for line, good in zip(phi, ok, strict=True):
        good = good & np.isfinite(line)
        k = int(good.sum())
        if k < 2:
            continue
        extent = float(np.ptp(coords[good]))
        if extent > 0:
            total += k * float(np.ptp(line[good])) / extent
            weight += k
    return total / weight if weight else math.inf


def motion_warning(camera: str, part: UniformPart, *, mm_per_px: float,
                   h_star_mm: float) -> str:
    """One line: the uniform part (px), the tilt FS-SS makes of it, and the options."""
    d_mm = math.hypot(part.u_px, part.v_px) * mm_per_px
    tilt_deg = math.degrees(math.atan(d_mm / h_star_mm))
    return (f"camera {camera!r}: the displacement has a uniform part ({part.u_px:+.3f}, "
            f"{part.v_px:+.3f}) px, more than a level surface of this relief can give "
            f"(|mean| <= ({part.bound_u_px:.3f}, {part.bound_v_px:.3f}) px): it is read as a "
            f"tilt of {tilt_deg:.3f} deg; if the camera or the backdrop moved, mark a region "
            "not under the interface (--still-mask, still_polygon_px or still_mask in the "
            "setup) or, over a whole number of wavelengths, --remove-mean-displacement")


def still_motion(engine: EngineSettings, reference: NDArray[Any], measurement: NDArray[Any],
                 still: BoolArray, camera: str, *, where: str = "still region") -> CameraMotion:
    """The motion the engine sees in the still region of a pair (:func:`motion_from_still`).

    The engine runs on the still pixels alone, without a prior (they are not under the
    interface: no flat layer shifts them). A per-pixel engine (FCD, the flow) returns
    every pixel there: its residual ripple at the backdrop's period then averages out
    over the region instead of being sampled on a coarse grid.
    """
    if isinstance(engine, FCDSettings | FlowSettings):
        engine = dataclasses.replace(engine, step_px=1)
    seen = displacements(engine, reference, measurement, mask=still)
    return motion_from_still(seen, still, camera, where=where)


def compensated_displacements(
    engine: EngineSettings,
    reference: NDArray[Any],
    measurement: NDArray[Any],
    *,
    camera: str,
    mask: BoolArray | None = None,
    still: BoolArray | None = None,
    still_where: str = "still region",
    remove_mean: bool = False,
    prior_px: tuple[float, float] = (0.0, 0.0),
    still_scale: float = 1.0,
    progress: bool = False,
) -> tuple[DisplacementField, CameraMotion | None, UniformPart]:
    """One pair's displacements with the camera or backdrop motion removed: the one place
    every method and engine goes through.

    With ``still`` the motion is found first (:func:`still_motion`), the engine then runs
    on the pair brought together by it (added to ``prior_px``: FCD and the flow keep
    their small-displacement limits; PIV's passes find it anyway) and it is subtracted
    from the field; with ``remove_mean`` the field's own mean is subtracted; with
    neither the field is the engine's.

    Parameters
    ----------
    engine : PIVSettings, FCDSettings or FlowSettings
    reference, measurement : ndarray, shape (H, W)
    camera : str
        The camera's name (for the record and errors).
    mask : ndarray of bool, optional
        Pixels the method uses (the still region is not among them).
    still : ndarray of bool, optional
        Pixels not under the interface.
    still_where : str
        The still region's name in an error (its file or setup field).
    remove_mean : bool
        Subtract the mean displacement of the valid field.
    prior_px : (float, float)
        The displacement expected without motion (a stereo camera's flat layer).
    still_scale : float
        The still region's shift times this is the motion under the interface: 1 where
        the film moved by the same pixels at every depth (a camera that turned); for a
        camera or a backdrop that slid sideways, the pattern seen through a flat stack
        that makes it look D closer moves by L / (L - D) times the pixels it moves by
        beside the stack (:attr:`fslab.reconstruct.fsss.FSSSGeometry.apparent_depth_shift_mm`).
    progress : bool

    Returns
    -------
    field : DisplacementField
        The engine's field less the motion.
    motion : CameraMotion or None
        The motion removed.
    uniform : UniformPart
        The uniform part of the engine's field before the motion was removed (for the
        warning when no motion option is given).

    Raises
    ------
    ValueError
        Both remedies asked for, or a still region too small for the engine.
    """
    if still is not None and remove_mean:
        raise ValueError(f"{still_where}: camera {camera!r}: give a still region or remove "
                         "the mean displacement, not both")
    motion = None
    if still is not None:
        motion = still_motion(engine, reference, measurement, still, camera, where=still_where)
        if still_scale != 1.0:
            motion = dataclasses.replace(motion, u_px=motion.u_px * still_scale,
                                         v_px=motion.v_px * still_scale, scale=still_scale)
        prior_px = (prior_px[0] + motion.u_px, prior_px[1] + motion.v_px)
    field = displacements(engine, reference, measurement, mask=mask, progress=progress,
                          prior_px=prior_px)
    uniform = uniform_part(field)
    if remove_mean:
        motion = motion_from_mean(field, camera)
    if motion is not None:
        field = remove_motion(field, motion)
    return field, motion, uniform
