"""Scene sections that are plain data: [stack], [calibration], [cameras], [render], [sensor],
[series], [imperfections].

They are read from scene files (:mod:`fslab.render.scene`) and written to and
read back from run directories (:mod:`fslab.rundir`), so they live in the core,
below both the renderer and the reconstruction. The interface and the pattern
are not plain data (their typed forms are the renderer's analytic surfaces and
rasterisers); the run directory keeps them as a kind and its parameters.

Every section is a frozen dataclass validated when built: a field of the wrong
type ("no" for a yes/no field, 2.5 for a count, a word for an index) or out of
range raises :class:`ValueError` with one line that names ``section.field``,
the value and what is allowed (:mod:`fslab.validate`).

>>> StackConfig(index=1.33).index
1.33
>>> RenderSettings(spp=2.5)
Traceback (most recent call last):
...
ValueError: render.spp=2.5 is invalid: must be a whole number
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fslab import validate as v
from fslab.camera import PinholeCamera, tilted_camera
from fslab.limits import check_size

__all__ = [
    "IMAGE_DIRECTIONS",
    "IMAGE_DIRECTION_UV",
    "MAX_PIV_PASSES",
    "MIN_CLEARANCE_MM",
    "TARGET_MARKERS",
    "CalibrationSetup",
    "CameraSetup",
    "ImageDirection",
    "Imperfections",
    "Lens",
    "Mode",
    "OpticalPlane",
    "PIVValidation",
    "RenderSettings",
    "SensorSettings",
    "SeriesSettings",
    "StackConfig",
    "StackKind",
    "TargetKind",
    "TargetMarkers",
    "window_sequence",
]

FloatMatrix = NDArray[np.float64]
Mode = Literal["geometric", "physical"]
Lens = Literal["pinhole", "thinlens"]
StackKind = Literal["solid", "tank"]
TargetMarkers = Literal["origin_and_axis", "centre_dot", "none"]
ImageDirection = Literal["+u", "-u", "+v", "-v"]
TargetKind = Literal["dots", "checkerboard"]
#: How a calibration target may mark its origin and axes (``calibration.markers``).
TARGET_MARKERS: tuple[str, ...] = ("origin_and_axis", "centre_dot", "none")
#: Image directions as (du, dv): +u along the columns (right), +v down the rows.
IMAGE_DIRECTION_UV: dict[str, tuple[float, float]] = {
    "+u": (1.0, 0.0), "-u": (-1.0, 0.0), "+v": (0.0, 1.0), "-v": (0.0, -1.0)}
#: Their names (``calibration.x_axis_image``).
IMAGE_DIRECTIONS: tuple[str, ...] = tuple(IMAGE_DIRECTION_UV)

#: Smallest vertical clearance (mm) between stacked faces and the pattern plane;
#: far above Mitsuba's ray-spawn offset (about 5 um at |p| = 50 mm): a face closer
#: than that to the pattern loses the rays that leave it.
MIN_CLEARANCE_MM = 0.05
#: Largest radial distortion a lens imperfection may have at the sensor's corner (a
#: fraction): far beyond a measuring lens's 0.1-0.5 %, and small enough that
#: :func:`fslab.camera.undistort_normalised` converges to round-off.
MAX_CORNER_DISTORTION = 0.02


@dataclass(frozen=True)
class OpticalPlane:
    """A flat horizontal face crossed by rays below the interface.

    Parameters
    ----------
    z_mm : float
        Height of the face.
    index_above, index_below : float
        Refractive indices on either side.
    """

    z_mm: float
    index_above: float
    index_below: float


@dataclass(frozen=True)
class StackConfig:
    """What lies between the interface and the pattern.

    ``kind="solid"``: a transparent solid (Plexiglas, glass, a lens) of index
    ``index`` resting on the pattern; the interface is its top face.
    ``kind="tank"``: the water tank: an air gap over the pattern, a glass
    plate, and a liquid of index ``index`` on the plate; the interface is the
    liquid surface (its heights are absolute, measured from the pattern).

    Parameters
    ----------
    kind : {"solid", "tank"}
    index : float
        Index of the solid or liquid under the interface.
    index_above : float
        Index above the interface (air, 1.0).
    footprint_mm : (float, float)
        Size of the slab (x, y), centred on the origin. The Plexiglas profiles
        of the reference study are 100 x 100 mm; pixels whose ray misses it
        are masked.
    air_gap_mm, glass_thickness_mm, glass_index : float
        Tank only: air gap between pattern and glass, glass thickness and index.
    """

    kind: StackKind = "solid"
    index: float = 1.49
    index_above: float = 1.0
    footprint_mm: tuple[float, float] = (100.0, 100.0)
    air_gap_mm: float = 7.6
    glass_thickness_mm: float = 5.0
    glass_index: float = 1.52

    def __post_init__(self) -> None:
        v.choice("stack.kind", self.kind, ("solid", "tank"))
        for name in ("index", "index_above", "glass_index"):
            v.store(self, name, v.refractive_index(f"stack.{name}", getattr(self, name)))
        v.store(self, "footprint_mm", v.real_pair("stack.footprint_mm", self.footprint_mm,
                                                  unit="mm", gt=0, le=1000))
        tank = self.kind == "tank"
        for name in ("air_gap_mm", "glass_thickness_mm"):
            value = v.real(f"stack.{name}", getattr(self, name), unit="mm",
                           ge=MIN_CLEARANCE_MM if tank else None)
            v.store(self, name, value)

    @property
    def base_z_mm(self) -> float:
        """Height of the bottom of the medium that carries the interface."""
        return self.air_gap_mm + self.glass_thickness_mm if self.kind == "tank" else 0.0

    def planes(self) -> tuple[OpticalPlane, ...]:
        """Flat faces below the interface, top to bottom (empty for a solid)."""
        if self.kind == "solid":
            return ()
        return (
            OpticalPlane(self.base_z_mm, self.index, self.glass_index),
            OpticalPlane(self.air_gap_mm, self.glass_index, self.index_above),
        )

    def layers_below(self) -> tuple[tuple[float, float], ...]:
        """Fixed layers between the liquid and the pattern, top to bottom: (thickness mm, index).

        Empty for a solid; the tank's glass plate and air gap.
        """
        if self.kind == "solid":
            return ()
        return ((self.glass_thickness_mm, self.glass_index),
                (self.air_gap_mm, self.index_above))


@dataclass(frozen=True)
class CalibrationSetup:
    """Calibration target images: the target at z = 0 and at z = ``shift_mm``.

    Parameters
    ----------
    shift_mm : float
        Height of the second target plane (the reference study's shift plate:
        1.87 mm).
    rows, cols : int
        Dots of the target grid (odd, so a dot sits on the origin); of a
        checkerboard, its inner corners along y and x (>= 3; odd puts a corner
        on the origin, the board's centre).
    dot_diameter_mm, pitch_mm : float
        Dot diameter and grid pitch (a checkerboard: the side of a square; no dots).
    size_mm : (float, float)
        Printed target size (x, y).
    planes_mm : tuple of float
        Heights of every target plane, one image ``calib_z<k>`` each (k = 0,
        1, ...), at least two distinct; empty (the default): the two planes
        ``(0, shift_mm)``.
    markers : {"origin_and_axis", "centre_dot", "none"}
        How the target marks its origin and +x axis: fslab's two enlarged dots
        (the origin dot twice, the +x dot 1.5 times the diameter: found
        automatically), a larger centre dot only (the origin; +x is the lattice
        direction nearest ``x_axis_image``), or nothing (the origin and a point
        on +x are given by hand per camera).
    x_axis_image : {"+u", "-u", "+v", "-v"}
        With ``markers = "centre_dot"``: the image direction the target's +x
        axis points closest to (columns +u, rows +v), the same for every camera.
    target : {"dots", "checkerboard"}
        The target's kind: a dot grid (``rows`` x ``cols`` dots, ``markers`` as
        above), or a checkerboard of ``(cols + 1) x (rows + 1)`` squares with a
        light margin (no markers: its origin is the centre corner, or a corner
        given by hand per camera; +x the lattice direction nearest
        ``x_axis_image``).
    distortion : bool
        Fit OpenCV's lens distortion (k1, k2, p1, p2, k3) in the pinhole
        calibration (a rendered pinhole has none: off by default).
    centroid_noise_px : float
        An imperfection of the calibration (0: none): Gaussian noise of this RMS
        (px, per coordinate, at most 1) added to every detected target dot or
        corner before the fit, the detection noise of real target images. Each
        magnitude draws its own realisation, per camera and plane, from
        ``centroid_noise_seed``.
    centroid_noise_seed : int
        Seed of that noise.

    Whether the grid fits the target (and its marker dots) is checked where
    the target is drawn (:func:`fslab.render.scene.calibration_target`).
    """

    shift_mm: float = 1.87
    rows: int = 23
    cols: int = 23
    dot_diameter_mm: float = 1.0
    pitch_mm: float = 5.0
    size_mm: tuple[float, float] = (120.0, 120.0)
    planes_mm: tuple[float, ...] = ()
    markers: TargetMarkers = "origin_and_axis"
    x_axis_image: ImageDirection = "+u"
    target: TargetKind = "dots"
    distortion: bool = False
    centroid_noise_px: float = 0.0
    centroid_noise_seed: int = 0

    def __post_init__(self) -> None:
        c = "calibration"
        v.store(self, "centroid_noise_px", v.real(f"{c}.centroid_noise_px",
                                                  self.centroid_noise_px, unit="px", ge=0,
                                                  le=1))
        v.store(self, "centroid_noise_seed", v.integer(f"{c}.centroid_noise_seed",
                                                       self.centroid_noise_seed, ge=0))
        v.store(self, "shift_mm", v.real(f"{c}.shift_mm", self.shift_mm, unit="mm",
                                         ge=MIN_CLEARANCE_MM, le=100))
        v.choice(f"{c}.target", self.target, ("dots", "checkerboard"))
        for name in ("rows", "cols"):
            n = v.integer(f"{c}.{name}", getattr(self, name), ge=3, le=1001)
            if n % 2 == 0 and self.target == "dots":
                raise ValueError(f"{c}.{name}={n} is out of range: must be odd (a dot sits on "
                                 "the origin), 3..1001")
            v.store(self, name, n)
        for name in ("dot_diameter_mm", "pitch_mm"):
            v.store(self, name, v.real(f"{c}.{name}", getattr(self, name), unit="mm", gt=0))
        v.store(self, "size_mm", v.real_pair(f"{c}.size_mm", self.size_mm, unit="mm", gt=0,
                                             le=10000))
        if isinstance(self.planes_mm, str | bytes) or not isinstance(self.planes_mm, Sequence):
            raise ValueError(f"{c}.planes_mm={self.planes_mm!r} is invalid: must be a list of "
                             "plane heights in mm")
        # counted before each plane is checked: every plane is a target image per camera
        check_size(f"{c}.planes_mm", len(self.planes_mm), "FSLAB_MAX_TARGETS")
        planes = tuple(v.real(f"{c}.planes_mm[{k}]", z, unit="mm", ge=-100, le=100)
                       for k, z in enumerate(self.planes_mm))
        if planes and len(set(planes)) < 2:
            raise ValueError(f"{c}.planes_mm={list(planes)!r} is invalid: needs at least two "
                             "different heights (or none: the planes 0 and shift_mm)")
        v.store(self, "planes_mm", planes)
        v.choice(f"{c}.markers", self.markers, TARGET_MARKERS)
        v.choice(f"{c}.x_axis_image", self.x_axis_image, IMAGE_DIRECTIONS)
        v.store(self, "distortion", v.boolean(f"{c}.distortion", self.distortion))

    @property
    def plane_heights_mm(self) -> tuple[float, ...]:
        """Height of each target plane (mm): image ``calib_z<k>`` shows plane k."""
        return self.planes_mm if self.planes_mm else (0.0, self.shift_mm)


@dataclass(frozen=True)
class CameraSetup:
    """The vertical camera and the stereo pair (all pinhole by default).

    Each camera looks at the origin from ``distance_mm`` along its view axis.
    Camera angle alpha is measured from the vertical, positive toward +x (a
    camera at +alpha sits at x > 0). The pinhole's image distance is the thin
    lens one focused on the pattern, v = f D / (D - f), so the scale matches a
    real lens of focal length ``focal_length_mm`` at this distance.

    Parameters
    ----------
    distance_mm : float
        Pinhole (lens) to the pattern centre (reference setup: 1600 mm).
    focal_length_mm : float
        Lens focal length (200 mm).
    pixel_pitch_um : float
        Pixel pitch at ``resolution_px`` (7.4 um: a 2048 x 2048 px PIV camera,
        about 0.052 mm/px on the pattern).
    resolution_px : int
        Square sensor size (2048). Changing it with :meth:`with_resolution`
        keeps the field of view.
    stereo_angles_deg : (float, float)
        Angles of the "left" and "right" cameras (reference setup: +-10 deg).
    vertical : bool
        Whether the vertical FS-SS camera is rendered.
    lens : {"pinhole", "thinlens"}
        Physical mode only: thin lens at ``f_number`` focused on the pattern.
    f_number : float
        Aperture (f/11).
    """

    distance_mm: float = 1600.0
    focal_length_mm: float = 200.0
    pixel_pitch_um: float = 7.4
    resolution_px: int = 2048
    stereo_angles_deg: tuple[float, float] = (-10.0, 10.0)
    vertical: bool = True
    lens: Lens = "pinhole"
    f_number: float = 11.0

    def __post_init__(self) -> None:
        c = "cameras"
        v.store(self, "distance_mm", v.real(f"{c}.distance_mm", self.distance_mm, unit="mm",
                                            ge=100, le=1e5))
        v.store(self, "focal_length_mm", v.real(f"{c}.focal_length_mm", self.focal_length_mm,
                                                unit="mm", gt=0, lt=self.distance_mm / 2))
        v.store(self, "pixel_pitch_um", v.real(f"{c}.pixel_pitch_um", self.pixel_pitch_um,
                                               unit="um", ge=0.1, le=1000))
        v.store(self, "resolution_px", v.integer(f"{c}.resolution_px", self.resolution_px,
                                                 ge=8, le=16384))
        v.store(self, "stereo_angles_deg", v.real_pair(
            f"{c}.stereo_angles_deg", self.stereo_angles_deg, unit="deg", ge=-60, le=60,
            names="(left, right)"))
        v.store(self, "vertical", v.boolean(f"{c}.vertical", self.vertical))
        v.choice(f"{c}.lens", self.lens, ("pinhole", "thinlens"))
        v.store(self, "f_number", v.real(f"{c}.f_number", self.f_number, ge=1, le=64))

    @property
    def image_distance_mm(self) -> float:
        """Thin-lens image distance for a pattern at ``distance_mm``."""
        f, d = self.focal_length_mm, self.distance_mm
        return f * d / (d - f)

    @property
    def mm_per_px(self) -> float:
        """Pixel footprint on the pattern for the vertical camera (mm)."""
        return self.pixel_pitch_um * 1e-3 * self.distance_mm / self.image_distance_mm

    def with_resolution(self, resolution_px: int) -> CameraSetup:
        """Same sensor size and field of view, ``resolution_px`` pixels across."""
        n = v.integer("--resolution", resolution_px, ge=8, le=16384)
        pitch = self.pixel_pitch_um * self.resolution_px / n
        return dataclasses.replace(self, resolution_px=n, pixel_pitch_um=pitch)

    def camera_angles(self) -> dict[str, float]:
        """Camera names and angles (deg), in render order."""
        angles: dict[str, float] = {}
        if self.vertical:
            angles["vertical"] = 0.0
        angles["left"], angles["right"] = self.stereo_angles_deg
        return angles

    def camera(self, name: str, angle_deg: float) -> PinholeCamera:
        """The pinhole camera at ``angle_deg`` looking at the origin."""
        return tilted_camera(name, angle_deg=angle_deg, distance_mm=self.distance_mm,
                             image_distance_mm=self.image_distance_mm,
                             pixel_pitch_um=self.pixel_pitch_um,
                             width_px=self.resolution_px, height_px=self.resolution_px)

    def cameras(self, only: Sequence[str] | None = None) -> dict[str, PinholeCamera]:
        """All cameras (or those named in ``only``) by name."""
        angles = self.camera_angles()
        if only:
            unknown = [n for n in only if n not in angles]
            if unknown:
                raise ValueError(
                    f"cameras={list(only)!r}: unknown camera {unknown[0]!r}; "
                    f"allowed: {', '.join(angles)}"
                )
            angles = {n: angles[n] for n in only}
        return {n: self.camera(n, a) for n, a in angles.items()}


@dataclass(frozen=True)
class RenderSettings:
    """How images are rendered.

    Parameters
    ----------
    mode : {"geometric", "physical"}
        Geometric: deterministic refracted-branch tracer, noise free.
        Physical: Mitsuba's path tracer (Fresnel), thin lens if asked, sensor noise.
    spp : int
        Samples per pixel (a fixed, seeded stratified pattern in geometric mode).
    seed : int
        Seed of the sample pattern (and of the path tracer).
    texel_oversample : float
        Pattern texels per camera-pixel footprint (>= 2 so dot edges are resolved).
    mesh_tolerance_mm : float
        Allowed height error of the tessellated interface.
    max_depth : int
        Maximum number of interface crossings followed per ray.
    """

    mode: Mode = "geometric"
    spp: int = 16
    seed: int = 0
    texel_oversample: float = 4.0
    mesh_tolerance_mm: float = 2e-4
    max_depth: int = 12

    def __post_init__(self) -> None:
        c = "render"
        v.choice(f"{c}.mode", self.mode, ("geometric", "physical"))
        v.store(self, "spp", v.integer(f"{c}.spp", self.spp, ge=1, le=4096))
        v.store(self, "seed", v.integer(f"{c}.seed", self.seed, ge=0))
        v.store(self, "texel_oversample", v.real(f"{c}.texel_oversample", self.texel_oversample,
                                                 ge=2, le=16))
        v.store(self, "mesh_tolerance_mm", v.real(f"{c}.mesh_tolerance_mm",
                                                  self.mesh_tolerance_mm, unit="mm", ge=1e-6,
                                                  le=0.1))
        v.store(self, "max_depth", v.integer(f"{c}.max_depth", self.max_depth, ge=2, le=64))


@dataclass(frozen=True)
class SensorSettings:
    """Camera sensor model for physical mode (photon shot noise, read noise, ADC).

    Parameters
    ----------
    full_well_e : float
        Full-well capacity (electrons).
    exposure : float
        Electrons collected at pattern radiance 1, as a fraction of the full well.
    read_noise_e : float
        Gaussian read noise (electrons RMS).
    bit_depth : int
        ADC bits (the digital number is stored in a 16-bit TIFF).
    seed : int
        Noise seed.
    """

    full_well_e: float = 20000.0
    exposure: float = 0.8
    read_noise_e: float = 8.0
    bit_depth: int = 12
    seed: int = 1

    def __post_init__(self) -> None:
        c = "sensor"
        v.store(self, "full_well_e", v.real(f"{c}.full_well_e", self.full_well_e,
                                            unit="electrons", ge=100, le=1e7))
        v.store(self, "exposure", v.real(f"{c}.exposure", self.exposure, gt=0, le=10))
        v.store(self, "read_noise_e", v.real(f"{c}.read_noise_e", self.read_noise_e,
                                             unit="electrons", ge=0, le=1000))
        bits = v.integer(f"{c}.bit_depth", self.bit_depth)
        if bits not in (8, 10, 12, 14, 16):
            raise ValueError(f"{c}.bit_depth={bits!r} is out of range: must be 8, 10, 12, 14 "
                             "or 16 bits")
        v.store(self, "bit_depth", bits)
        v.store(self, "seed", v.integer(f"{c}.seed", self.seed, ge=0))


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

    def target(self, setup: CalibrationSetup) -> CalibrationSetup:
        """The target as printed: ``setup`` scaled by ``target_scale_pct``."""
        if not self.target_scale_pct:
            return setup
        k = 1.0 + self.target_scale_pct / 100.0
        return dataclasses.replace(setup, pitch_mm=setup.pitch_mm * k,
                                   dot_diameter_mm=setup.dot_diameter_mm * k,
                                   size_mm=(setup.size_mm[0] * k, setup.size_mm[1] * k))

    def plane_heights_mm(self, setup: CalibrationSetup) -> tuple[float, ...]:
        """Where the target planes really are: after the first, ``target_plane_error_mm`` higher."""
        planes = setup.plane_heights_mm
        return (planes[0], *(z + self.target_plane_error_mm for z in planes[1:]))


@dataclass(frozen=True)
class SeriesSettings:
    """A time series: the measurement is filmed as frames at a frame rate.

    Frame k is taken at ``start_s + n_k / frame_rate_hz``, where ``n_k`` is its
    number: ``numbers[k]`` (a lab's files, numbered in their names, may skip some),
    else k. Every frame shares the run's calibration and reference images.

    Parameters
    ----------
    frames : int
        Number of measurement frames, 1..10000.
    frame_rate_hz : float
        Frames per second, > 0.
    start_s : float
        Time of frame number 0 (s).
    numbers : tuple of int
        The frames' numbers, increasing (empty: 0, 1, ..., frames - 1).
    """

    frames: int = 20
    frame_rate_hz: float = 100.0
    start_s: float = 0.0
    numbers: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        c = "series"
        v.store(self, "frames", v.integer(f"{c}.frames", self.frames, ge=1, le=10000))
        v.store(self, "frame_rate_hz", v.real(f"{c}.frame_rate_hz", self.frame_rate_hz,
                                              unit="Hz", gt=0, le=1e7))
        v.store(self, "start_s", v.real(f"{c}.start_s", self.start_s, unit="s"))
        if isinstance(self.numbers, str) or not isinstance(self.numbers, Sequence):
            raise ValueError(f"{c}.numbers={self.numbers!r} is invalid: must be a list of "
                             "frame numbers")
        nums = tuple(v.integer(f"{c}.numbers[{k}]", n, ge=0)
                     for k, n in enumerate(self.numbers))
        if nums and len(nums) != self.frames:
            raise ValueError(f"{c}.numbers has {len(nums)} numbers for {self.frames} frames")
        if any(b <= a for a, b in itertools.pairwise(nums)):
            raise ValueError(f"{c}.numbers={list(nums)} is invalid: must increase")
        v.store(self, "numbers", nums)

    def frame_numbers(self) -> tuple[int, ...]:
        """The number of every frame (``numbers``, else 0, 1, ...)."""
        return self.numbers or tuple(range(self.frames))

    def times_s(self) -> tuple[float, ...]:
        """The instant of every frame (s): ``start_s + number / frame_rate_hz``."""
        return tuple(self.start_s + n / self.frame_rate_hz for n in self.frame_numbers())


#: Most coarse-to-fine passes a window sequence may have (as ``PIVSettings.n_passes``).
MAX_PIV_PASSES = 8


def window_sequence(where: str, value: object, *, ge: int = 4
                    ) -> tuple[tuple[int, int], ...]:
    """PIV windows, one per coarse-to-fine pass, as ``(height, width)`` pairs in px.

    Each item is a square window's side (``64``), ``"WIDTHxHEIGHT"`` (``"64x48"``, the
    command line's form) or a ``[height, width]`` pair (what a run's manifest stores).
    Every side is ``>= ge`` and no larger than the same side of the pass before.

    >>> window_sequence("piv.windows_px", [64, "32x24", [16, 16]])
    ((64, 64), (24, 32), (16, 16))
    >>> window_sequence("piv.windows_px", [16, 32])
    Traceback (most recent call last):
    ...
    ValueError: piv.windows_px=[16, 32] is out of range: each window must be no larger ...
    """
    rule = ("a list of 1 to 8 windows, each a side in px (64), 'WIDTHxHEIGHT' ('64x48') or "
            "[height, width]")
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray)
            or not 1 <= len(value) <= MAX_PIV_PASSES):
        raise ValueError(f"{where}={value!r} is invalid: must be {rule}")
    out: list[tuple[int, int]] = []
    for k, item in enumerate(value, start=1):
        pair: object = item
        if isinstance(item, str):
            parts = item.lower().split("x")
            if len(parts) == 1:
                parts = parts * 2
            if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
                raise ValueError(f"{where}={value!r} is invalid: item {k} {item!r} must be "
                                 f"{rule.split(', each ', 1)[1]}")
            pair = (int(parts[1]), int(parts[0]))
        elif not isinstance(item, Sequence | np.ndarray):
            pair = (item, item)
        try:
            h, w = v.whole_pair(where, pair, ge=ge)
        except ValueError as exc:
            kind = "invalid" if "is invalid" in str(exc) else "out of range"
            raise ValueError(f"{where}={value!r} is {kind}: item {k} {item!r} must be whole "
                             f"numbers >= {ge} px") from None
        if out and (h > out[-1][0] or w > out[-1][1]):
            raise ValueError(f"{where}={value!r} is out of range: each window must be no "
                             f"larger than the one before (coarse to fine); item {k} is "
                             f"{w}x{h} after {out[-1][1]}x{out[-1][0]} (WIDTHxHEIGHT px)")
        out.append((h, w))
    return tuple(out)


@dataclass(frozen=True)
class PIVValidation:
    """The ``[piv]`` section of a setup file: the PIV's windows and how its vectors are
    validated.

    Parameters
    ----------
    windows_px : tuple of (int, int) or None
        The window ``(height, width)`` of every coarse-to-fine pass, first to last (e.g.
        OpenPIV's default 64, 32, 16 px; :func:`window_sequence` reads it); the last is
        the final window, after which the refinement passes run at it. ``None``: the
        method's own window and schedule.
    max_refine : int or None
        Refinement passes at the final window after the coarse-to-fine ones, each
        deforming the images by the last pass's field, stopped early when the field
        changes by less than 0.01 px RMS (0..20). ``None``: none after a given
        ``windows_px`` (exactly its passes, as OpenPIV's ``windef`` runs them), else the
        method's default (4).
    median_threshold : float
        Threshold of the normalized median test (> 0; Westerweel & Scarano
        2005: 2).
    median_radius : int
        Its neighbourhood half-size, 1..3 (1: 3 x 3 vectors).
    min_peak_ratio : float or None
        Vectors whose correlation peak ratio (primary over secondary) is below
        this (>= 1) are outliers too; ``None``: no peak-ratio test.
    replace_outliers : bool
        Put the neighbours' median in place of an outlier (True), or leave it
        out (NaN).
    """

    median_threshold: float = 2.0
    median_radius: int = 1
    min_peak_ratio: float | None = None
    replace_outliers: bool = True
    windows_px: tuple[tuple[int, int], ...] | None = None
    max_refine: int | None = None

    def __post_init__(self) -> None:
        c = "piv"
        if self.max_refine is not None:
            v.store(self, "max_refine", v.integer(f"{c}.max_refine", self.max_refine, ge=0,
                                                  le=20))
        if self.windows_px is not None:
            v.store(self, "windows_px", window_sequence(f"{c}.windows_px", self.windows_px))
        v.store(self, "median_threshold", v.real(f"{c}.median_threshold",
                                                 self.median_threshold, gt=0, le=100))
        v.store(self, "median_radius", v.integer(f"{c}.median_radius", self.median_radius,
                                                 ge=1, le=3))
        v.store(self, "min_peak_ratio", v.optional_real(f"{c}.min_peak_ratio",
                                                        self.min_peak_ratio, ge=1, le=100))
        v.store(self, "replace_outliers", v.boolean(f"{c}.replace_outliers",
                                                    self.replace_outliers))
