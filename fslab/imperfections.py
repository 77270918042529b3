"""The scene's ``[imperfections]``: what a real setup gets wrong, applied where it acts in
the render (the cameras' lens, pose and motion, the target as printed and placed, the
film's exposure, sensor response and compression, occluders, the print).

A render topic kept in the core: the run directory records it (:mod:`fslab.rundir`)
and the renderer applies it (:mod:`fslab.render.film`, ``render.run``). Validated
when built, like every scene section (:mod:`fslab.sections`, which re-exports it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fslab import validate as v
from fslab.camera import PinholeCamera

__all__ = ["MAX_CORNER_DISTORTION", "Imperfections"]

FloatMatrix = NDArray[np.float64]

#: Largest radial distortion a lens imperfection may have at the sensor's corner (a
#: fraction): far beyond a measuring lens's 0.1-0.5 %, and small enough that
#: :func:`fslab.camera.undistort_normalised` converges to round-off.
MAX_CORNER_DISTORTION = 0.02


def _rotation_deg(angles_deg: Sequence[float]) -> FloatMatrix:
    """The rotation Rz Ry Rx of small angles about the world x, y and z axes (deg)."""
    ax, ay, az = (math.radians(a) for a in angles_deg)
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return np.asarray(rz @ ry @ rx, dtype=np.float64)


def _per_camera(where: str, value: object, limit: float, unit: str = "", *,
                components: str = "[x, y, z]", example: str = "[0, 0.1, 0]"
                ) -> dict[str, tuple[float, ...]]:
    """A table ``{camera: COMPONENTS}`` of small vectors, each component within
    ``±limit``, checked."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}={value!r} is invalid: must be a table {{CAMERA = "
                         f"{components}}}, e.g. {{ right = {example} }}")
    n = components.count(",") + 1
    out: dict[str, tuple[float, ...]] = {}
    for cam, vec in value.items():
        if isinstance(vec, str | bytes) or not isinstance(vec, Sequence) or len(vec) != n:
            raise ValueError(f"{where}.{cam}={vec!r} is invalid: must be {components}"
                             + (f" in {unit}" if unit else ""))
        out[str(cam)] = tuple(v.real(f"{where}.{cam}[{k}]", c, unit=unit, ge=-limit, le=limit)
                              for k, c in enumerate(vec))
    return out


@dataclass(frozen=True)
class Imperfections:
    """What a real setup gets wrong, applied where it acts in the render (all off by default).

    The truth stays the exact surface, and the manifest's cameras stay the nominal
    ideal pinholes the target images were meant to be taken with (what a perfect
    calibration finds): an imperfection shows in the reconstruction as what it
    would do in a lab.

    Parameters
    ----------
    camera_rotation_deg : mapping of str to (float, float, float)
        Per camera, a rotation about its own centre by these angles about the
        world x, y and z axes (deg, applied z after y after x), after the
        target images were taken: the reference, flat-reference and
        measurement images see through the moved camera. ``|angle| <= 10``.
    camera_shift_mm : mapping of str to (float, float, float)
        Per camera, a translation of its centre (mm, world axes) after the
        target images, as above. ``|shift| <= 1000``.
    camera_motion_deg : mapping of str to (float, float, float)
        Per camera, a rotation between its reference images and its measurement
        images (vibration, a camera touched in between): the measurement images
        only, on top of the above. ``|angle| <= 10``.
    target_plane_error_mm : float
        Every target plane after the first is this much higher than its
        nominal height (a shift plate thicker than stated), ``|error| <= 10``.
    target_tilt_deg : float
        The target is tilted about the world x axis through the origin by this
        angle on every plane, ``|tilt| <= 10``.
    target_scale_pct : float
        The printed target is this much larger than nominal (pitch, dots and
        size), ``|scale| <= 10``.
    lens_distortion : mapping of str to (float, float)
        Per camera, its lens's radial distortion ``[k1, k2]`` (OpenCV's model on
        normalised coordinates, :mod:`fslab.camera`) in every image, target images
        included; geometric mode only. The run's cameras stay ideal pinholes: a
        reconstruction calibrates it away (``calibration.distortion``) or carries
        it. At most ``MAX_CORNER_DISTORTION`` at the sensor's corner.
    blur_px : float
        RMS radius (px, 0..5) of a Gaussian blur of every image, in either mode:
        a lens's diffraction (0.42 lambda N on the sensor) or defocus.
    sensor_noise : float
        Geometric mode: the multiple (0..10) of the ``[sensor]`` model's noise (shot,
        read, quantisation) added to every image, each image its own draw; 0 keeps
        geometric images noise free (physical mode digitises with the sensor itself).
    interface_tilt_deg : (float, float)
        The interface's top rises by ``tan`` of these angles per mm along x and along y
        (deg, ``|angle| <= 5``) about the footprint's centre, every frame: a plate whose
        faces are not parallel, a liquid over a tank bottom that is not level. It is
        part of the truth (the exact surface is the inclined one); the flat reference
        image stays level, at the same footprint-mean height.
    pattern_dot_gain_pct : float
        The random-dot pattern's dots are printed this much wider than designed
        (diameter, %, -50..50), every centre where it was designed: a print's dot gain
        or loss, which moves its coverage (density) by ``(1 + gain)^2``. Dots that grow
        into a neighbour merge. Random-dot patterns only.
    backlight_falloff_pct : float
        The backlight under the pattern and the target is this much dimmer (%, 0..90)
        at the pattern's corners than at its centre, falling off with the square of
        the distance from the centre: a light panel's edges, a lamp's cos^4.
    focus_error_mm : float
        Physical mode with ``cameras.lens = "thinlens"``: every lens is focused this much
        beyond the pattern (mm along its axis, -500..500), every image: the pattern
        point at distance D is a disc of diameter ``2 a |dF| / D`` on the focus plane
        (``a = f / 2N``), ``2 a |dF| / D * f_px / (D + dF)`` pixels.
    measurement_gain_pct : float
        The measurement images are this much brighter than the reference images
        (%, -95..400: -50 is half as bright; an exposure, gain or backlight changed
        between them), applied to the radiance before the sensor's noise.
    measurement_gain_field_pct : float
        On top, a gain that varies linearly across the measurement images, this
        peak-to-peak (% of the mean gain, 0..100) from one corner to the opposite one
        (a backlight that drifts or flickers unevenly), of mean 1.
    measurement_gain_field_deg : float
        The direction in the image (deg from the +u axis towards +v, -360..360) along
        which that gain rises.
    backdrop_shift_mm : (float, float)
        The pattern is moved by this much (mm, world x and y on the pattern plane,
        ``|shift| <= 50``) in the measurement images only (the backdrop or the table
        bumped between the reference and the film); the truth stays the unmoved one,
        so the shift shows as an extra displacement, as in a lab.
    sensor_gamma : float
        Every image's response ``I -> I ** gamma`` (0.1..10; 1: linear, as a
        machine-vision camera; a consumer camera about 1/2.2), in full-scale units.
    sensor_offset : float
        A black level added to every image (fraction of full scale, 0..0.5).
    sensor_saturation : float
        Every image is clipped at this level (fraction of full scale, 0.05..1; 1: not
        clipped by this field): a full well or an ADC reached below the brightest dot.
    sensor_bits : int
        Geometric mode: every image rounded to ``2 ** sensor_bits - 1`` levels of full
        scale (8, 10, 12, 14 or 16; 0: not rounded, a float image). Physical mode
        digitises at ``[sensor] bit_depth`` instead, with the same function.
    jpeg_quality : int
        Every image encoded and decoded as an 8-bit JPEG of this quality (1..100; 0:
        no JPEG).
    occluder_disc_mm : (float, float, float)
        An opaque disc ``[x, y, radius]`` (mm; radius 0: none) floating at the
        interface's height at its centre, in the measurement images only, seen directly
        in air by each camera (its pinhole and lens distortion) and painted at
        ``occluder_level`` by the fraction of each pixel it covers.
    occluder_needle_mm : (float, float, float, float)
        An opaque rectangle ``[x0, x1, y0, y1]`` (mm; all 0: none), a needle dipped in,
        at the interface's height at its centre, as the disc.
    occluder_level : float
        The brightness of the occluders (fraction of full scale, 0..1; 0: black).
    print_blur_mm : float
        RMS radius (mm, 0..5) of a Gaussian blur of the printed pattern on the pattern
        plane (a laser print's toner, a film's emulsion), the same print in the reference
        and the measurement images.
    print_contrast : float
        The printed pattern's contrast (0 < c <= 1; 1: as designed): every point of the
        pattern transmits ``1 - c (1 - t)`` of its designed transmission ``t``, so a
        black dot transmits ``1 - c`` (an ink that is not opaque).
    """

    camera_rotation_deg: Mapping[str, tuple[float, float, float]] = dataclasses.field(
        default_factory=dict)
    camera_shift_mm: Mapping[str, tuple[float, float, float]] = dataclasses.field(
        default_factory=dict)
    camera_motion_deg: Mapping[str, tuple[float, float, float]] = dataclasses.field(
        default_factory=dict)
    target_plane_error_mm: float = 0.0
    target_tilt_deg: float = 0.0
    target_scale_pct: float = 0.0
    lens_distortion: Mapping[str, tuple[float, float]] = dataclasses.field(
        default_factory=dict)
    blur_px: float = 0.0
    sensor_noise: float = 0.0
    interface_tilt_deg: tuple[float, float] = (0.0, 0.0)
    pattern_dot_gain_pct: float = 0.0
    backlight_falloff_pct: float = 0.0
    focus_error_mm: float = 0.0
    measurement_gain_pct: float = 0.0
    measurement_gain_field_pct: float = 0.0
    measurement_gain_field_deg: float = 0.0
    backdrop_shift_mm: tuple[float, float] = (0.0, 0.0)
    sensor_gamma: float = 1.0
    sensor_offset: float = 0.0
    sensor_saturation: float = 1.0
    sensor_bits: int = 0
    jpeg_quality: int = 0
    occluder_disc_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    occluder_needle_mm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    occluder_level: float = 0.0
    print_blur_mm: float = 0.0
    print_contrast: float = 1.0

    def __post_init__(self) -> None:
        c = "imperfections"
        self._film_checks(c)
        v.store(self, "focus_error_mm", v.real(f"{c}.focus_error_mm", self.focus_error_mm,
                                               unit="mm", ge=-500, le=500))
        v.store(self, "interface_tilt_deg", v.real_pair(
            f"{c}.interface_tilt_deg", self.interface_tilt_deg, unit="deg", ge=-5, le=5,
            names="(along x, along y)"))
        v.store(self, "pattern_dot_gain_pct", v.real(
            f"{c}.pattern_dot_gain_pct", self.pattern_dot_gain_pct, unit="%", ge=-50, le=50))
        v.store(self, "backlight_falloff_pct", v.real(
            f"{c}.backlight_falloff_pct", self.backlight_falloff_pct, unit="%", ge=0, le=90))
        v.store(self, "blur_px", v.real(f"{c}.blur_px", self.blur_px, unit="px", ge=0, le=5))
        v.store(self, "sensor_noise", v.real(f"{c}.sensor_noise", self.sensor_noise, ge=0,
                                             le=10))
        # the range at the sensor's corner is checked against the camera (lensed)
        v.store(self, "lens_distortion", _per_camera(
            f"{c}.lens_distortion", self.lens_distortion, 1e6, components="[k1, k2]",
            example="[0.4, 0]"))
        v.store(self, "camera_rotation_deg", _per_camera(
            f"{c}.camera_rotation_deg", self.camera_rotation_deg, 10.0, "deg"))
        v.store(self, "camera_shift_mm", _per_camera(
            f"{c}.camera_shift_mm", self.camera_shift_mm, 1000.0, "mm"))
        v.store(self, "camera_motion_deg", _per_camera(
            f"{c}.camera_motion_deg", self.camera_motion_deg, 10.0, "deg"))
        for name, unit in (("target_plane_error_mm", "mm"), ("target_tilt_deg", "deg"),
                           ("target_scale_pct", "%")):
            v.store(self, name, v.real(f"{c}.{name}", getattr(self, name), unit=unit,
                                       ge=-10, le=10))

    def _film_checks(self, c: str) -> None:
        """Check the fields of the film and the print (:mod:`fslab.render.film`)."""
        for name, unit, lo, hi in (
                ("measurement_gain_pct", "%", -95, 400),
                ("measurement_gain_field_pct", "%", 0, 100),
                ("measurement_gain_field_deg", "deg", -360, 360),
                ("sensor_gamma", "", 0.1, 10), ("sensor_offset", "", 0, 0.5),
                ("sensor_saturation", "", 0.05, 1), ("occluder_level", "", 0, 1),
                ("print_blur_mm", "mm", 0, 5)):
            v.store(self, name, v.real(f"{c}.{name}", getattr(self, name), unit=unit, ge=lo,
                                       le=hi))
        v.store(self, "print_contrast", v.real(f"{c}.print_contrast", self.print_contrast,
                                               gt=0, le=1))
        v.store(self, "backdrop_shift_mm", v.real_pair(
            f"{c}.backdrop_shift_mm", self.backdrop_shift_mm, unit="mm", ge=-50, le=50))
        bits = v.integer(f"{c}.sensor_bits", self.sensor_bits)
        if bits not in (0, 8, 10, 12, 14, 16):
            raise ValueError(f"{c}.sensor_bits={bits!r} is out of range: must be 0 (off), 8, "
                             "10, 12, 14 or 16")
        v.store(self, "sensor_bits", bits)
        v.store(self, "jpeg_quality", v.integer(f"{c}.jpeg_quality", self.jpeg_quality,
                                                ge=0, le=100))
        disc = self.occluder_disc_mm
        if (isinstance(disc, str | bytes) or not isinstance(disc, Sequence | np.ndarray)
                or len(disc) != 3):
            raise ValueError(f"{c}.occluder_disc_mm={disc!r} is invalid: must be three numbers "
                             "[x, y, radius] in mm")
        x, y = v.real_pair(f"{c}.occluder_disc_mm", disc[:2], unit="mm", ge=-1e4, le=1e4)
        radius = v.real(f"{c}.occluder_disc_mm[2]", disc[2], unit="mm", ge=0, le=1e4)
        v.store(self, "occluder_disc_mm", (x, y, radius))
        needle = self.occluder_needle_mm
        if (isinstance(needle, str | bytes) or not isinstance(needle, Sequence | np.ndarray)
                or len(needle) != 4 or any(needle)):
            v.store(self, "occluder_needle_mm", v.extent(f"{c}.occluder_needle_mm", needle))
        else:
            v.store(self, "occluder_needle_mm", (0.0, 0.0, 0.0, 0.0))

    @property
    def film_active(self) -> bool:
        """Whether an imperfection of the film or the print (the fields after
        ``focus_error_mm``) is on."""
        return bool(self.measurement_gain_pct or self.measurement_gain_field_pct
                    or any(self.backdrop_shift_mm) or self.sensor_gamma != 1
                    or self.sensor_offset or self.sensor_saturation != 1 or self.sensor_bits
                    or self.jpeg_quality or self.occluder_disc_mm[2]
                    or any(self.occluder_needle_mm) or self.print_blur_mm
                    or self.print_contrast != 1)

    @property
    def active(self) -> bool:
        """Whether any imperfection is on."""
        return bool(any(any(x) for x in self.camera_rotation_deg.values())
                    or any(any(x) for x in self.camera_shift_mm.values())
                    or any(any(x) for x in self.camera_motion_deg.values())
                    or self.target_plane_error_mm or self.target_tilt_deg
                    or self.target_scale_pct or self.blur_px or self.sensor_noise
                    or any(any(x) for x in self.lens_distortion.values())
                    or any(self.interface_tilt_deg) or self.pattern_dot_gain_pct
                    or self.backlight_falloff_pct or self.focus_error_mm or self.film_active)

    @property
    def interface_slopes(self) -> tuple[float, float]:
        """The slopes ``(dh/dx, dh/dy)`` the interface's tilt adds."""
        ax, ay = self.interface_tilt_deg
        return math.tan(math.radians(ax)), math.tan(math.radians(ay))

    def check_cameras(self, names: Sequence[str]) -> None:
        """Refuse a camera the scene does not have (one line)."""
        for field_name in ("camera_rotation_deg", "camera_shift_mm", "camera_motion_deg",
                           "lens_distortion"):
            unknown = [c for c in getattr(self, field_name) if c not in names]
            if unknown:
                raise ValueError(f"imperfections.{field_name}.{unknown[0]}: no such camera; "
                                 f"allowed: {', '.join(names)}")

    def lensed(self, camera: PinholeCamera) -> PinholeCamera:
        """``camera`` with its lens's distortion: as it takes every image."""
        k1, k2 = self.lens_distortion.get(camera.name, (0.0, 0.0))
        if not (k1 or k2):
            return camera
        r2 = max(((u - camera.cx_px) / camera.fx_px) ** 2 + ((w - camera.cy_px) / camera.fy_px) ** 2
                 for u in (0, camera.width_px - 1) for w in (0, camera.height_px - 1))
        corner = k1 * r2 + k2 * r2 * r2
        if abs(corner) > MAX_CORNER_DISTORTION:
            raise ValueError(
                f"imperfections.lens_distortion.{camera.name}=[{k1:g}, {k2:g}] is out of range: "
                f"{100 * corner:+.3g} % at the sensor's corner, allowed within "
                f"±{100 * MAX_CORNER_DISTORTION:g} %")
        return dataclasses.replace(camera, k1=k1, k2=k2)

    def moved(self, camera: PinholeCamera, *, measurement: bool = False) -> PinholeCamera:
        """``camera`` as it took the images after the target's (rotated about its centre,
        then shifted); with ``measurement``, as it took the measurement images (then
        turned by ``camera_motion_deg`` too)."""
        zero = (0.0, 0.0, 0.0)
        angles = self.camera_rotation_deg.get(camera.name, zero)
        shift = self.camera_shift_mm.get(camera.name, zero)
        motion = self.camera_motion_deg.get(camera.name, zero) if measurement else zero
        if not any(angles) and not any(shift) and not any(motion):
            return camera
        # the camera's axes (the rows of R, in world coordinates) turn with the body:
        # first by the rotation after calibration, then by the motion before the measurement
        rotation = camera.rotation @ _rotation_deg(angles).T @ _rotation_deg(motion).T
        return dataclasses.replace(camera, rotation=rotation,
                                   centre_mm=camera.centre_mm + np.asarray(shift))

    @property
    def target_scale(self) -> float:
        """How much larger the printed target is than designed (``target_scale_pct``): 1.0
        for a true print."""
        return 1.0 + self.target_scale_pct / 100.0

    def plane_heights_mm(self, designed_mm: Sequence[float]) -> tuple[float, ...]:
        """Where the target planes designed at ``designed_mm`` really are: after the first,
        ``target_plane_error_mm`` higher."""
        return (designed_mm[0], *(z + self.target_plane_error_mm for z in designed_mm[1:]))
