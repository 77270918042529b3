"""Scene sections that are plain data: [stack], [calibration], [cameras], [render], [sensor],
[series]; with [imperfections] (:mod:`fslab.imperfections`) and a setup file's [piv]
(:mod:`fslab.pivsettings`) re-exported from their own modules.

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
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from typing import Literal

from fslab import validate as v
from fslab.camera import PinholeCamera, tilted_camera
from fslab.imperfections import MAX_CORNER_DISTORTION, Imperfections
from fslab.limits import check_size
from fslab.pivsettings import MAX_PIV_PASSES, PIVValidation, window_sequence

__all__ = [
    "IMAGE_DIRECTIONS",
    "IMAGE_DIRECTION_UV",
    "MAX_CORNER_DISTORTION",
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
        v.normalise(self, (
            ("distance_mm", partial(v.real, unit="mm", ge=100, le=1e5)),
            # checked after distance_mm, which bounds it
            ("focal_length_mm", lambda w, x: v.real(w, x, unit="mm", gt=0,
                                                    lt=self.distance_mm / 2)),
            ("pixel_pitch_um", partial(v.real, unit="um", ge=0.1, le=1000)),
            ("resolution_px", partial(v.integer, ge=8, le=16384)),
            ("stereo_angles_deg", partial(v.real_pair, unit="deg", ge=-60, le=60,
                                          names="(left, right)")),
            ("vertical", v.boolean),
            ("lens", partial(v.choice, allowed=("pinhole", "thinlens"))),
            ("f_number", partial(v.real, ge=1, le=64))), c)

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
        v.normalise(self, (
            ("mode", partial(v.choice, allowed=("geometric", "physical"))),
            ("spp", partial(v.integer, ge=1, le=4096)),
            ("seed", partial(v.integer, ge=0)),
            ("texel_oversample", partial(v.real, ge=2, le=16)),
            ("mesh_tolerance_mm", partial(v.real, unit="mm", ge=1e-6, le=0.1)),
            ("max_depth", partial(v.integer, ge=2, le=64))), c)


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
        v.normalise(self, (
            ("full_well_e", partial(v.real, unit="electrons", ge=100, le=1e7)),
            ("exposure", partial(v.real, gt=0, le=10)),
            ("read_noise_e", partial(v.real, unit="electrons", ge=0, le=1000))), c)
        bits = v.integer(f"{c}.bit_depth", self.bit_depth)
        if bits not in (8, 10, 12, 14, 16):
            raise ValueError(f"{c}.bit_depth={bits!r} is out of range: must be 8, 10, 12, 14 "
                             "or 16 bits")
        v.store(self, "bit_depth", bits)
        v.store(self, "seed", v.integer(f"{c}.seed", self.seed, ge=0))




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
        v.normalise(self, (
            ("frames", partial(v.integer, ge=1, le=10000)),
            ("frame_rate_hz", partial(v.real, unit="Hz", gt=0, le=1e7)),
            ("start_s", partial(v.real, unit="s"))), c)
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
