"""Scene description: TOML files loaded into frozen, validated dataclasses.

A scene file has the sections ``[interface]``, ``[stack]``, ``[pattern]``,
``[calibration]``, ``[cameras]``, ``[render]``, ``[sensor]`` and ``[series]`` (all but
``[interface]`` optional; ``[series]`` films an interface that changes in time as
frames; every field defaults to the reference setup, see
``docs/scenes.md``). The plain-data sections are :mod:`fslab.sections`; the
interface and the pattern are the renderer's own (:mod:`fslab.render.surfaces`,
:mod:`fslab.render.patterns`). Example::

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
from typing import Any

import numpy as np

from fslab.render.patterns import (
    CalibrationTarget,
    Checkerboard,
    CheckerboardTarget,
    Pattern,
    RandomDots,
    pattern_from_config,
)
from fslab.render.surfaces import Surface, Tilted, surface_from_config
from fslab.resolution import (
    MIN_TARGET_DOT_PX,
    REFERENCE_DOT_MM,
    REFERENCE_MM_PER_PX,
    default_dot_mm,
    dot_warning,
    target_layout,
    target_warning,
)
from fslab.rundir.manifest import ScaledSetting
from fslab.sections import (
    MIN_CLEARANCE_MM,
    CalibrationSetup,
    CameraSetup,
    Imperfections,
    RenderSettings,
    SensorSettings,
    SeriesSettings,
    StackConfig,
)
from fslab.tomlfile import build_section, parse_toml_value, read_toml, table, tuples
from fslab.validate import file_name

__all__ = [
    "Scene",
    "apply_overrides",
    "calibration_target",
    "load_scene",
    "scene_from_dict",
]

#: Pattern sizes that are sizes in pixels: (field, size at the reference camera) per kind.
_REFERENCE_SIZE: dict[str, tuple[str, float]] = {
    "random_dots": ("dot_diameter_mm", REFERENCE_DOT_MM),
    "checkerboard": ("period_mm", Checkerboard().period_mm),
}
#: Smallest fraction of a camera image that must show the pattern.
MIN_PATTERN_FRACTION = 0.25


def calibration_target(setup: CalibrationSetup) -> CalibrationTarget | CheckerboardTarget:
    """The calibration target pattern of a scene's ``[calibration]`` section.

    Raises
    ------
    ValueError
        If the grid does not fit the target (one line naming the field).
    """
    if setup.target == "checkerboard":
        try:
            return CheckerboardTarget(size_mm=setup.size_mm, rows=setup.rows, cols=setup.cols,
                                      pitch_mm=setup.pitch_mm)
        except ValueError as exc:
            raise ValueError(str(exc).replace("CheckerboardTarget.", "calibration.", 1)
                             ) from None
    return CalibrationTarget(
        size_mm=setup.size_mm, rows=setup.rows, cols=setup.cols,
        dot_diameter_mm=setup.dot_diameter_mm, pitch_mm=setup.pitch_mm,
        markers=setup.markers,
    )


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
    imperfections: Imperfections = field(default_factory=Imperfections)
    description: str = ""
    scaling: tuple[ScaledSetting, ...] = ()
    series: SeriesSettings | None = None
    source: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    #: The measured surfaces, one per frame (one without a series), as the images see
    #: them: ``interface`` with the ``[imperfections]`` tilt.
    frames: tuple[Surface, ...] = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        calibration_target(self.calibration)  # the grid fits the target
        self.imperfections.check_cameras(list(self.cameras.camera_angles()))
        if self.imperfections.sensor_noise and self.render.mode != "geometric":
            raise ValueError("imperfections.sensor_noise: physical mode digitises every image "
                             "with the [sensor] model itself; the noise scale is for "
                             "geometric mode")
        if self.imperfections.sensor_bits and self.render.mode != "geometric":
            raise ValueError("imperfections.sensor_bits: physical mode digitises every image at "
                             "sensor.bit_depth; the rounding is for geometric mode")
        for cam in self.cameras.cameras().values():
            if self.imperfections.lensed(cam).distorted and self.render.mode != "geometric":
                raise ValueError(f"imperfections.lens_distortion.{cam.name}: a lens's distortion "
                                 "is rendered in geometric mode only (render.mode = "
                                 "\"geometric\")")
        if self.imperfections.focus_error_mm and (self.render.mode != "physical"
                                                  or self.cameras.lens != "thinlens"):
            raise ValueError("imperfections.focus_error_mm: a lens focused off the pattern is "
                             "rendered by physical mode's thin lens (render.mode = "
                             "\"physical\", cameras.lens = \"thinlens\"); in geometric mode "
                             "imperfections.blur_px stands for the blur")
        if self.imperfections.pattern_dot_gain_pct and not isinstance(self.pattern, RandomDots):
            raise ValueError(f"imperfections.pattern_dot_gain_pct: a pattern of kind "
                             f"{self.pattern.kind!r} has no dots; the dot gain is for "
                             "random_dots patterns")
        if self.series is None:
            frames: tuple[Surface, ...] = (self.interface,)
        else:
            frames = tuple(self.interface.at_time(t) for t in self.series.times_s())
        slope_x, slope_y = self.imperfections.interface_slopes
        if slope_x or slope_y:  # the surfaces as they really are: the truth
            frames = tuple(Tilted(f, slope_x=slope_x, slope_y=slope_y) for f in frames)
        object.__setattr__(self, "frames", frames)
        lo, hi = self.height_range_mm()
        base = self.stack.base_z_mm
        if lo <= base + MIN_CLEARANCE_MM:
            raise ValueError(
                f"interface: lowest height {lo:.4g} mm pierces the slab bottom at z = {base:.4g} "
                f"mm: must stay > {base + MIN_CLEARANCE_MM:.4g} mm over the footprint"
                + ("" if self.series is None else " (in some frame)")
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

    def height_range_mm(self) -> tuple[float, float]:
        """(min, max) interface height over the footprint, over every frame (mm)."""
        ranges = [f.height_range_mm(self.stack.footprint_mm) for f in self.frames]
        return min(r[0] for r in ranges), max(r[1] for r in ranges)

    @property
    def texel_mm(self) -> float:
        """Pattern texel size: the pixel footprint divided by the oversampling."""
        return self.cameras.mm_per_px / self.render.texel_oversample

    def warnings(self) -> list[str]:
        """One line for each setting out of what the reconstruction can use at this resolution."""
        out = []
        dot = getattr(self.pattern, "dot_diameter_mm", None)
        if isinstance(dot, float):
            w = dot_warning(dot, self.cameras.mm_per_px)
            if w:
                out.append(w)
        w = (target_warning(self.calibration.dot_diameter_mm, self.cameras.mm_per_px)
             if self.calibration.target == "dots" else None)
        if w:
            out.append(w)
        return out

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
                    "sensor", "imperfections"):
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
    "imperfections": Imperfections,
}


#: The sections of a scene file that are tables.
_TABLES = ("interface", "pattern", "series", *_SECTIONS)


def _kind_section(factory: Any, section: str, data: Mapping[str, Any], default: str) -> Any:
    table(section, data)
    fields = {k: tuples(v) for k, v in data.items() if k != "kind"}
    try:
        return factory(str(data.get("kind", default)), **fields)
    except ValueError as exc:
        raise ValueError(_in_section(str(exc), section)) from None


def _in_section(message: str, section: str) -> str:
    """A kind's error as the scene file spells it: ``Cosine.amplitude_mm=...`` becomes
    ``interface.amplitude_mm=...``, ``Cosine got unknown field(s)`` ``interface (cosine) ...``."""
    head, dot, rest = message.partition(".")
    if dot and head.isidentifier() and head[:1].isupper() and " " not in head:
        return f"{section}.{rest}"
    head, space, rest = message.partition(" got ")
    if space and head.isidentifier() and head[:1].isupper():
        return f"[{section}] ({head}) got {rest}"
    return message


def _pattern_defaults(data: Mapping[str, Any], mm_px: float
                      ) -> tuple[dict[str, Any], list[ScaledSetting]]:
    """The ``[pattern]`` table with its unset size at the reference size in pixels."""
    pattern = dict(data.get("pattern", {}))
    own = _REFERENCE_SIZE.get(str(pattern.get("kind", "random_dots")))
    if own is None or own[0] in pattern:
        return pattern, []
    name, ref = own
    value = default_dot_mm(mm_px, ref)
    if math.isclose(value, ref, rel_tol=1e-9):
        return pattern, []
    pattern[name] = value
    why = (f"{ref / REFERENCE_MM_PER_PX:.2g} px at {mm_px:.3g} mm/px, as at the reference "
           "camera")
    return pattern, [ScaledSetting(f"pattern.{name}", ref, value, why)]


def _target_defaults(calib: CalibrationSetup, given: Mapping[str, Any], mm_px: float
                     ) -> tuple[CalibrationSetup, list[ScaledSetting]]:
    """The target with dots the camera resolves, unless the scene sets its layout."""
    keys = ("dot_diameter_mm", "pitch_mm", "rows", "cols")
    if any(k in given for k in keys) or calib.target != "dots":
        return calib, []
    layout = target_layout(calib.dot_diameter_mm, calib.pitch_mm, calib.rows, calib.cols,
                           calib.size_mm, mm_px)
    if layout is None:
        return calib, []
    old = (calib.dot_diameter_mm, calib.pitch_mm, calib.rows, calib.cols)
    why = (f"target dots of {calib.dot_diameter_mm / mm_px:.2g} px are not found reliably at "
           f"{mm_px:.3g} mm/px (need {MIN_TARGET_DOT_PX:g} px)")
    scaled = [ScaledSetting(f"calibration.{k}", a, b, why)
              for k, a, b in zip(keys, old, layout, strict=True) if a != b]
    dot, pitch, rows, cols = layout
    return dataclasses.replace(calib, dot_diameter_mm=dot, pitch_mm=pitch, rows=rows,
                               cols=cols), scaled


#: Target planes of a rendered scene that sets neither ``planes_mm`` nor ``shift_mm``: from
#: the pattern to the interface's highest point, rounded up to a whole mm. The calibration
#: then fixes each camera's line of sight over the whole depth its rays cross: with the
#: thesis's two planes 1.87 mm apart the pinhole fit's camera distance comes out ~10 mm
#: (0.6 %) long at 512 px on a 16 mm layer and the exact estimator's level -9 um off (a
#: flat reference does not see it: the flat's level is right); planes over 0-20 mm cut the
#: distance error to 0.9 mm. Three planes let the Soloff polynomial be quadratic in z.
DEFAULT_PLANES = 3


def _plane_defaults(calib: CalibrationSetup, given: Mapping[str, Any], interface: Any,
                    footprint_mm: tuple[float, float]) -> CalibrationSetup:
    """The target planes spanning the layer, unless the scene sets its planes or shift, or
    its target has no markers (``markers = "none"``: the target is indexed from one origin
    point given in the image, which must lie within half a pitch of the origin dot on every
    plane; a tilted camera sees the dot move by z tan(angle) between planes, 3.7 mm over
    21 mm at 10 deg, so an unmarked target keeps the thesis's two planes ``shift_mm`` apart)."""
    if "planes_mm" in given or "shift_mm" in given or calib.markers == "none":
        return calib
    top = float(np.ceil(interface.height_range_mm(footprint_mm)[1]))
    top = min(max(top, calib.shift_mm), 100.0)
    planes = tuple(float(z) for z in np.linspace(0.0, top, DEFAULT_PLANES))
    return dataclasses.replace(calib, planes_mm=planes)


def scene_from_dict(data: Mapping[str, Any], *, base_dir: Path | None = None,
                    resolution_px: int | None = None) -> Scene:
    """Build a validated :class:`Scene` from a parsed TOML mapping.

    Parameters
    ----------
    data : mapping
        The scene tables (see module docstring).
    base_dir : Path, optional
        Directory against which relative file paths (height maps, meshes) resolve.
    resolution_px : int, optional
        Render at this sensor size, keeping the field of view (8..16384 px).
        The pattern's unset sizes follow the pixel size (:mod:`fslab.resolution`),
        at any resolution; what was changed is in :attr:`Scene.scaling`.
    """
    allowed = {"name", "description", "interface", "pattern", "series", *_SECTIONS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ValueError(
            f"{unknown[0]}: unknown scene section; allowed: {', '.join(sorted(allowed))}"
        )
    if "interface" not in data:
        raise ValueError("interface: missing section [interface] (kind = 'flat' | 'cosine' | ...)")
    for section in _TABLES:
        if section in data:
            table(section, data[section])
    iface = dict(data["interface"])
    if base_dir is not None and "path" in iface and not Path(iface["path"]).is_absolute():
        iface["path"] = str((base_dir / iface["path"]).resolve())
    interface = _kind_section(surface_from_config, "interface", iface, "flat")
    series = None
    if "series" in data:
        series = build_section(SeriesSettings, "series", data["series"])
        if "time_s" in iface:
            raise ValueError("interface.time_s: a [series] starts at series.start_s (frame k "
                             "at start_s + k / frame_rate_hz): set that instead")
        try:
            interface = interface.at_time(series.start_s)
        except ValueError as exc:
            raise ValueError(f"[series]: {exc}") from None
    sections = {k: build_section(cls, k, data.get(k, {})) for k, cls in _SECTIONS.items()}
    if resolution_px is not None:
        sections["cameras"] = sections["cameras"].with_resolution(resolution_px)
    mm_px = sections["cameras"].mm_per_px
    pattern_table, scaled = _pattern_defaults(data, mm_px)
    pattern = _kind_section(pattern_from_config, "pattern", pattern_table, "random_dots")
    sections["calibration"], scaled_target = _target_defaults(
        sections["calibration"], data.get("calibration", {}), mm_px)
    scaled += scaled_target
    sections["calibration"] = _plane_defaults(
        sections["calibration"], data.get("calibration", {}), interface,
        sections["stack"].footprint_mm)
    return Scene(
        name=file_name("name", data.get("name", "scene")),  # names run folders and files
        description=str(data.get("description", "")),
        interface=interface,
        pattern=pattern,
        scaling=tuple(scaled),
        series=series,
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
            if parts[0] in _TABLES:
                raise ValueError(f"--set {item!r}: [{parts[0]}] is a section, not a field: "
                                 f"use --set {parts[0]}.FIELD=VALUE")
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
        Render at this sensor size, keeping the field of view (8..16384 px).
    """
    p = Path(path)
    data = apply_overrides(read_toml(p, "scene file"), overrides)
    data.setdefault("name", p.stem)
    return scene_from_dict(data, base_dir=p.parent, resolution_px=resolution_px)
