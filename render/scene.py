"""Scene description: TOML files loaded into frozen, validated dataclasses.

A scene file has the sections ``[interface]``, ``[stack]``, ``[pattern]``,
``[calibration]``, ``[cameras]``, ``[render]`` and ``[sensor]`` (all but
``[interface]`` optional; every field has the thesis default, see
``../shared/DESIGN.md``). Example::

    name = "plexiglas_wave_orx"
    [interface]
    kind = "cosine"
    mean_height_mm = 20.0
    amplitude_mm = 0.5
    wavelength_mm = 20.0
    orientation_deg = 0.0
    [stack]
    kind = "solid"
    index = 1.49

Any field can be overridden with ``FIELD=VALUE`` strings such as
``interface.mean_height_mm=12`` (see :func:`apply_overrides`); the result is
validated like the file. A bad value raises :class:`ValueError` with a
one-line message naming the field, the value, the unit and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np

from fslab.camera import PinholeCamera, look_at_rotation
from fslab.render.patterns import CalibrationTarget, Pattern, pattern_from_config
from fslab.render.surfaces import Surface, surface_from_config
from fslab.tomlfile import parse_toml_value, read_toml

__all__ = [
    "CalibrationSetup",
    "CameraSetup",
    "OpticalPlane",
    "RenderSettings",
    "Scene",
    "SensorSettings",
    "StackConfig",
    "apply_overrides",
    "load_scene",
    "scene_from_dict",
]

Mode = Literal["geometric", "physical"]
Lens = Literal["pinhole", "thinlens"]
StackKind = Literal["solid", "tank"]

#: Smallest vertical clearance (mm) between stacked faces and the pattern plane;
#: far above Mitsuba's ray-spawn offset (~5 um at |p| = 50 mm), see DESIGN.md trap (1).
MIN_CLEARANCE_MM = 0.05
#: Smallest fraction of a camera image that must show the pattern.
MIN_PATTERN_FRACTION = 0.25


def _check(cond: bool, cls: str, name: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ValueError(f"{cls}.{name}={value!r} is out of range: {allowed}")


def _index_ok(n: float) -> bool:
    return math.isfinite(n) and 1.0 <= n <= 4.0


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
    ``kind="tank"``: the thesis water tank: an air gap over the pattern, a
    glass plate, and a liquid of index ``index`` on the plate; the interface is
    the liquid surface (its heights are absolute, measured from the pattern).

    Parameters
    ----------
    kind : {"solid", "tank"}
    index : float
        Index of the solid or liquid under the interface.
    index_above : float
        Index above the interface (air, 1.0).
    footprint_mm : (float, float)
        Size of the slab (x, y), centred on the origin. The thesis Plexiglas
        profiles are 100 x 100 mm; pixels whose ray misses it are masked.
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
        c = "stack"
        _check(self.kind in get_args(StackKind), c, "kind", self.kind, "'solid' or 'tank'")
        _check(_index_ok(self.index), c, "index", self.index, "refractive index 1 <= n <= 4")
        _check(_index_ok(self.index_above), c, "index_above", self.index_above, "1 <= n <= 4")
        _check(_index_ok(self.glass_index), c, "glass_index", self.glass_index, "1 <= n <= 4")
        _check(
            len(self.footprint_mm) == 2 and all(0 < f <= 1000 for f in self.footprint_mm),
            c, "footprint_mm", self.footprint_mm, "two sizes 0 < s <= 1000 mm",
        )
        if self.kind == "tank":
            _check(self.air_gap_mm >= MIN_CLEARANCE_MM, c, "air_gap_mm", self.air_gap_mm,
                   f"must be >= {MIN_CLEARANCE_MM} mm (use kind='solid' for no gap)")
            _check(self.glass_thickness_mm >= MIN_CLEARANCE_MM, c, "glass_thickness_mm",
                   self.glass_thickness_mm, f"must be >= {MIN_CLEARANCE_MM} mm")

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


@dataclass(frozen=True)
class CalibrationSetup:
    """Calibration target images: the target at z = 0 and at z = ``shift_mm``.

    Parameters
    ----------
    shift_mm : float
        Height of the second target plane (the thesis shift plate: 1.87 mm).
    rows, cols, dot_diameter_mm, pitch_mm : see :class:`fslab.render.patterns.CalibrationTarget`.
    """

    shift_mm: float = 1.87
    rows: int = 23
    cols: int = 23
    dot_diameter_mm: float = 1.0
    pitch_mm: float = 5.0
    size_mm: tuple[float, float] = (120.0, 120.0)

    def __post_init__(self) -> None:
        _check(MIN_CLEARANCE_MM <= self.shift_mm <= 100, "calibration", "shift_mm",
               self.shift_mm, f"{MIN_CLEARANCE_MM} <= shift <= 100 mm")
        self.target()  # validates the grid

    def target(self) -> CalibrationTarget:
        """The target pattern."""
        return CalibrationTarget(
            size_mm=self.size_mm, rows=self.rows, cols=self.cols,
            dot_diameter_mm=self.dot_diameter_mm, pitch_mm=self.pitch_mm,
        )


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
        Pinhole (lens) to the pattern centre (thesis: 1600 mm).
    focal_length_mm : float
        Lens focal length (200 mm).
    pixel_pitch_um : float
        Pixel pitch at ``resolution_px`` (7.4 um: LaVision Imager pro X 4M,
        about 0.052 mm/px on the pattern).
    resolution_px : int
        Square sensor size (2048). Changing it with :meth:`with_resolution`
        keeps the field of view.
    stereo_angles_deg : (float, float)
        Angles of the "left" and "right" cameras (thesis: +-10 deg).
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
        _check(100 <= self.distance_mm <= 1e5, c, "distance_mm", self.distance_mm,
               "100 <= D <= 100000 mm")
        _check(0 < self.focal_length_mm < self.distance_mm / 2, c, "focal_length_mm",
               self.focal_length_mm, f"0 < f < distance/2 = {self.distance_mm / 2} mm")
        _check(0.1 <= self.pixel_pitch_um <= 1000, c, "pixel_pitch_um", self.pixel_pitch_um,
               "0.1 <= pitch <= 1000 um")
        _check(isinstance(self.resolution_px, int) and 8 <= self.resolution_px <= 16384, c,
               "resolution_px", self.resolution_px, "integer 8..16384 px")
        _check(len(self.stereo_angles_deg) == 2
               and all(-60 <= a <= 60 for a in self.stereo_angles_deg), c,
               "stereo_angles_deg", self.stereo_angles_deg, "two angles -60..60 deg")
        _check(self.lens in get_args(Lens), c, "lens", self.lens, "'pinhole' or 'thinlens'")
        _check(1.0 <= self.f_number <= 64, c, "f_number", self.f_number, "1 <= N <= 64")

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
        pitch = self.pixel_pitch_um * self.resolution_px / resolution_px
        return dataclasses.replace(self, resolution_px=resolution_px, pixel_pitch_um=pitch)

    def camera_angles(self) -> dict[str, float]:
        """Camera names and angles (deg), in render order."""
        angles: dict[str, float] = {}
        if self.vertical:
            angles["vertical"] = 0.0
        angles["left"], angles["right"] = self.stereo_angles_deg
        return angles

    def camera(self, name: str, angle_deg: float) -> PinholeCamera:
        """The pinhole camera at ``angle_deg`` looking at the origin."""
        a = math.radians(angle_deg)
        centre = self.distance_mm * np.array([math.sin(a), 0.0, math.cos(a)])
        f_px = self.image_distance_mm / (self.pixel_pitch_um * 1e-3)
        n = self.resolution_px
        return PinholeCamera(
            name=name, width_px=n, height_px=n, fx_px=f_px, fy_px=f_px,
            cx_px=(n - 1) / 2, cy_px=(n - 1) / 2,
            rotation=look_at_rotation(centre, np.zeros(3), up=(0.0, 1.0, 0.0)),
            centre_mm=centre,
        )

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
        _check(self.mode in get_args(Mode), c, "mode", self.mode, "'geometric' or 'physical'")
        _check(1 <= self.spp <= 4096, c, "spp", self.spp, "1..4096 samples per pixel")
        _check(self.seed >= 0, c, "seed", self.seed, "integer >= 0")
        _check(2.0 <= self.texel_oversample <= 16, c, "texel_oversample",
               self.texel_oversample, "2..16 texels per pixel footprint")
        _check(1e-6 <= self.mesh_tolerance_mm <= 0.1, c, "mesh_tolerance_mm",
               self.mesh_tolerance_mm, "1e-6..0.1 mm")
        _check(2 <= self.max_depth <= 64, c, "max_depth", self.max_depth, "2..64")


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
        _check(100 <= self.full_well_e <= 1e7, c, "full_well_e", self.full_well_e,
               "100..1e7 electrons")
        _check(0 < self.exposure <= 10, c, "exposure", self.exposure, "0 < exposure <= 10")
        _check(0 <= self.read_noise_e <= 1000, c, "read_noise_e", self.read_noise_e,
               "0..1000 electrons")
        _check(self.bit_depth in (8, 10, 12, 14, 16), c, "bit_depth", self.bit_depth,
               "8, 10, 12, 14 or 16 bits")


@dataclass(frozen=True)
class Scene:
    """A complete, validated scene."""

    name: str
    interface: Surface
    stack: StackConfig = field(default_factory=StackConfig)
    pattern: Pattern = field(
        default_factory=lambda: pattern_from_config("random_dots")
    )
    calibration: CalibrationSetup = field(default_factory=CalibrationSetup)
    cameras: CameraSetup = field(default_factory=CameraSetup)
    render: RenderSettings = field(default_factory=RenderSettings)
    sensor: SensorSettings = field(default_factory=SensorSettings)
    description: str = ""
    source: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        lo, hi = self.interface.height_range_mm(self.stack.footprint_mm)
        base = self.stack.base_z_mm
        if lo <= base + MIN_CLEARANCE_MM:
            raise ValueError(
                f"interface: lowest height {lo:.4g} mm pierces the slab bottom at z = {base:.4g} "
                f"mm: must stay > {base + MIN_CLEARANCE_MM:.4g} mm over the footprint"
            )
        for cam in self.cameras.cameras().values():
            if cam.centre_mm[2] <= hi + 1.0:
                raise ValueError(
                    f"cameras.distance_mm={self.cameras.distance_mm}: camera {cam.name!r} at "
                    f"z = {cam.centre_mm[2]:.1f} mm is not above the interface (max {hi:.1f} mm)"
                )
            u = np.linspace(0, cam.width_px - 1, 17)
            uu, vv = np.meshgrid(u, u)
            xy = cam.intersect_plane(uu, vv, 0.0)
            sx, sy = self.pattern.size_mm
            seen = float(np.mean((np.abs(xy[..., 0]) <= sx / 2) & (np.abs(xy[..., 1]) <= sy / 2)))
            if seen < MIN_PATTERN_FRACTION:
                raise ValueError(
                    f"cameras: camera {cam.name!r} does not see the pattern: it covers "
                    f"{100 * seen:.0f} % of the image (allowed >= {100 * MIN_PATTERN_FRACTION:.0f} "
                    f"%; field of view {np.ptp(xy[..., 0]):.0f} mm vs the {sx:g} x {sy:g} mm "
                    "pattern)"
                )

    @property
    def texel_mm(self) -> float:
        """Pattern texel size: the pixel footprint divided by the oversampling."""
        return self.cameras.mm_per_px / self.render.texel_oversample

    def with_resolution(self, resolution_px: int) -> Scene:
        """The same scene with ``resolution_px`` pixels across (same field of view)."""
        return dataclasses.replace(self, cameras=self.cameras.with_resolution(resolution_px))

    @property
    def footprint_mean_mm(self) -> float:
        """Mean interface height over the slab footprint (midpoint rule, 400 x 400 cells).

        The level of the liquid at rest (volume conservation) and the FS-SS
        reference; equal to the nominal mean for waves over whole wavelengths,
        but not for a lens, whose nominal "mean" is its centre height.
        """
        fx, fy = self.stack.footprint_mm
        c = (np.arange(400) + 0.5) / 400 - 0.5
        xx, yy = np.meshgrid(c * fx, c * fy)
        return float(np.mean(self.interface.height_mm(xx, yy)))

    def flat_interface(self) -> Surface:
        """Flat interface at the footprint-mean height: the FS-SS reference."""
        return surface_from_config("flat", height_mm=self.footprint_mean_mm)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene (every field, defaults included), JSON-ready."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for key in ("interface", "stack", "pattern", "calibration", "cameras", "render",
                    "sensor"):
            obj = getattr(self, key)
            data = {"kind": obj.kind} if hasattr(obj, "kind") else {}
            data.update(_public_fields(obj))
            out[key] = data
        out["interface"]["mean_height_mm"] = float(self.interface.mean_height_mm)
        out["interface"]["footprint_mean_mm"] = self.footprint_mean_mm
        return out


def _public_fields(obj: Any) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if f.name.startswith("_") or not f.init:
            continue
        value = getattr(obj, f.name)
        if isinstance(value, Path):
            value = str(value)
        elif isinstance(value, tuple):
            value = list(value)
        result[f.name] = value
    return result


_SECTIONS: dict[str, type] = {
    "stack": StackConfig,
    "calibration": CalibrationSetup,
    "cameras": CameraSetup,
    "render": RenderSettings,
    "sensor": SensorSettings,
}


def _tuplify(value: Any) -> Any:
    return tuple(_tuplify(v) for v in value) if isinstance(value, list) else value


def _build_section(cls: type, section: str, data: Mapping[str, Any]) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"[{section}] must be a table, got {type(data).__name__}")
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(
            f"{section}.{unknown[0]}: unknown field; allowed: {', '.join(sorted(names))}"
        )
    kwargs = {k: _tuplify(v) for k, v in data.items()}
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ValueError(f"[{section}]: {exc}") from None


def _kind_section(factory: Any, section: str, data: Mapping[str, Any], default: str) -> Any:
    if not isinstance(data, Mapping):
        raise ValueError(f"[{section}] must be a table, got {type(data).__name__}")
    fields = {k: _tuplify(v) for k, v in data.items() if k != "kind"}
    return factory(str(data.get("kind", default)), **fields)


def scene_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None) -> Scene:
    """Build a validated :class:`Scene` from a parsed TOML mapping.

    Parameters
    ----------
    data : mapping
        The scene tables (see module docstring).
    base_dir : Path, optional
        Directory against which relative file paths (height maps, meshes) resolve.
    """
    allowed = {"name", "description", "interface", "pattern", *_SECTIONS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown scene section; allowed: {', '.join(sorted(allowed))}"
        )
    if "interface" not in data:
        raise ValueError("interface: missing section [interface] (kind = 'flat' | 'cosine' | ...)")
    iface = dict(data["interface"])
    if base_dir is not None and "path" in iface and not Path(iface["path"]).is_absolute():
        iface["path"] = str((base_dir / iface["path"]).resolve())
    interface = _kind_section(surface_from_config, "interface", iface, "flat")
    pattern = _kind_section(pattern_from_config, "pattern", data.get("pattern", {}), "random_dots")
    sections = {k: _build_section(cls, k, data.get(k, {})) for k, cls in _SECTIONS.items()}
    return Scene(
        name=str(data.get("name", "scene")),
        description=str(data.get("description", "")),
        interface=interface,
        pattern=pattern,
        source=dict(data),
        **sections,
    )


def apply_overrides(data: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """Apply ``SECTION.FIELD=VALUE`` overrides to a raw scene mapping.

    Values are parsed as TOML literals (``12``, ``1.5``, ``[5, 5]``, ``"flat"``);
    anything else is taken as a string. Validation happens when the scene is
    built, exactly as for the file.
    """
    out: dict[str, Any] = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in data.items()}
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(
                f"--set {item!r}: expected FIELD=VALUE, e.g. interface.mean_height_mm=12"
            )
        parts = key.strip().split(".")
        if len(parts) == 1:
            out[parts[0]] = parse_toml_value(value.strip())
            continue
        if len(parts) != 2:
            raise ValueError(f"--set {item!r}: FIELD must be SECTION.NAME (one dot)")
        section, name = parts
        table = out.setdefault(section, {})
        if not isinstance(table, dict):
            raise ValueError(f"--set {item!r}: {section} is not a table")
        table[name] = parse_toml_value(value.strip())
    return out


def load_scene(
    path: str | Path,
    *,
    overrides: Sequence[str] = (),
    resolution_px: int | None = None,
) -> Scene:
    """Read and validate a scene file.

    Parameters
    ----------
    path : str or Path
        A TOML scene file.
    overrides : sequence of str
        ``SECTION.FIELD=VALUE`` overrides (see :func:`apply_overrides`).
    resolution_px : int, optional
        Render at this sensor size, keeping the field of view.
    """
    p = Path(path)
    data = apply_overrides(read_toml(p, "scene file"), overrides)
    data.setdefault("name", p.stem)
    scene = scene_from_dict(data, base_dir=p.parent)
    return scene.with_resolution(resolution_px) if resolution_px else scene
