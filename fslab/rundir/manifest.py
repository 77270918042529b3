"""``manifest.json``: what a run is, as typed records with one reader and one writer.

The manifest holds the scene as it was resolved (every field, defaults
included), the cameras (intrinsics and pose), what the renderer scaled with
the resolution, the versions of the software, the mesh cross-check and the
timings. :meth:`Manifest.from_dict` reads any version this fslab knows
(older ones are migrated) and refuses newer ones with one line;
:meth:`Manifest.to_dict` writes the current version
(:data:`fslab.rundir.layout.FORMAT_VERSION`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Literal

from fslab.camera import PinholeCamera
from fslab.rundir.jsonio import fields_dict, number, numbers_record
from fslab.rundir.lab import LabRecord
from fslab.rundir.layout import FORMAT_NAME, FORMAT_VERSION, FORMAT_VERSION_STILL, IMAGE_NAMES
from fslab.rundir.timings import RunTimings
from fslab.sections import (
    CalibrationSetup,
    CameraSetup,
    Imperfections,
    RenderSettings,
    SensorSettings,
    SeriesSettings,
    StackConfig,
)

__all__ = [
    "InterfaceRecord",
    "Manifest",
    "ManifestError",
    "MeshCheck",
    "PatternRecord",
    "ScaledSetting",
    "SceneRecord",
]


class ManifestError(ValueError):
    """A manifest that cannot be read (one line naming the file and what is wrong)."""


def _table(where: str, data: object) -> Mapping[str, Any]:
    if not isinstance(data, Mapping):
        raise ManifestError(f"{where}: expected a table, got {type(data).__name__}")
    return data


def _tuples(value: Any) -> Any:
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _lists(value: Any) -> Any:
    return [_lists(v) for v in value] if isinstance(value, tuple) else value


def _section(cls: type, where: str, data: object) -> Any:
    table = _table(where, data)
    names = {f.name for f in fields(cls) if f.init}
    unknown = sorted(set(table) - names)
    if unknown:
        raise ManifestError(f"{where}.{unknown[0]}: unknown field (written by another version "
                            "of fslab?)")
    try:
        return cls(**{k: _tuples(v) for k, v in table.items()})
    except ValueError as exc:
        raise ManifestError(f"{where}: {exc}") from None


def _number(value: object) -> float:
    """A recorded number; ``None`` (how JSON stores NaN) and absence are NaN."""
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ManifestError(f"{value!r} is not a number")
    return float(value)


def _timings(data: object) -> RunTimings:
    try:
        return RunTimings.from_json(data)
    except (TypeError, ValueError) as exc:
        raise ManifestError(f"timings: {exc}") from None


def _public(obj: Any) -> dict[str, Any]:
    return {f.name: _lists(getattr(obj, f.name)) for f in fields(obj) if f.init}


@dataclass(frozen=True)
class InterfaceRecord:
    """The interface as recorded: its kind, its level and its own parameters.

    Parameters
    ----------
    kind : str
        ``"flat"``, ``"cosine"``, ``"spherical_cap"``, ... (see ``docs/scenes.md``).
    mean_height_mm : float
        The nominal mean height (a lens: its centre height).
    footprint_mean_mm : float
        Mean height over the slab footprint: the liquid level at rest and the
        FS-SS reference.
    params : mapping
        The other fields of ``[interface]`` as resolved (``amplitude_mm``,
        ``wavelength_mm``, ``orientation_deg``, ...).
    """

    kind: str
    mean_height_mm: float
    footprint_mean_mm: float
    params: Mapping[str, Any] = field(default_factory=dict)

    def number(self, name: str) -> float | None:
        """A numeric parameter (``"wavelength_mm"``...), or ``None`` when the interface has none."""
        return number(self.params, name)

    #: Interface kinds that are plane waves, and circular waves of one wavelength.
    PLANE_WAVES: ClassVar[tuple[str, ...]] = ("cosine", "travelling_cosine")
    CIRCULAR_WAVES: ClassVar[tuple[str, ...]] = ("circular_ripple",)

    @property
    def wave(self) -> Literal["plane", "circular"] | None:
        """What kind of wave of one wavelength the interface is, ``None`` if it is not one."""
        if self.kind in self.PLANE_WAVES:
            return "plane"
        if self.kind in self.CIRCULAR_WAVES:
            return "circular"
        return None

    @property
    def wavelength_mm(self) -> float | None:
        """The wave's wavelength, ``None`` for interfaces that are not waves."""
        return self.number("wavelength_mm")

    @property
    def amplitude_mm(self) -> float | None:
        """The wave's amplitude, ``None`` for interfaces that are not waves."""
        return self.number("amplitude_mm")

    @property
    def orientation_deg(self) -> float | None:
        """Direction the wave varies along, from +x (0: OrX, 90: OrY); ``None`` if none."""
        return self.number("orientation_deg")

    @classmethod
    def from_dict(cls, data: object, where: str = "scene.interface") -> InterfaceRecord:
        table = dict(_table(where, data))
        try:
            kind = str(table.pop("kind"))
            mean = float(table.pop("mean_height_mm"))
            fmean = float(table.pop("footprint_mean_mm", mean))
        except KeyError as exc:
            raise ManifestError(f"{where}: missing {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise ManifestError(f"{where}: mean_height_mm and footprint_mean_mm must be "
                                "numbers") from None
        if not (math.isfinite(mean) and math.isfinite(fmean)):
            raise ManifestError(f"{where}: mean heights must be finite")
        return cls(kind=kind, mean_height_mm=mean, footprint_mean_mm=fmean, params=table)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **{k: _lists(v) for k, v in self.params.items()},
                "mean_height_mm": self.mean_height_mm,
                "footprint_mean_mm": self.footprint_mean_mm}


@dataclass(frozen=True)
class PatternRecord:
    """The backdrop pattern as recorded: its kind and parameters."""

    kind: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def number(self, name: str) -> float | None:
        """A numeric parameter (``"dot_diameter_mm"``...), or ``None``."""
        return number(self.params, name)

    @classmethod
    def from_dict(cls, data: object, where: str = "scene.pattern") -> PatternRecord:
        table = dict(_table(where, data))
        return cls(kind=str(table.pop("kind", "random_dots")), params=table)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **{k: _lists(v) for k, v in self.params.items()}}


_SECTION_NAMES = ("interface", "stack", "pattern", "calibration", "cameras", "render", "sensor",
                  "imperfections")


@dataclass(frozen=True)
class SceneRecord:
    """The resolved scene: the plain-data sections typed, interface and pattern as records."""

    name: str
    interface: InterfaceRecord
    stack: StackConfig = field(default_factory=StackConfig)
    pattern: PatternRecord = field(default_factory=lambda: PatternRecord("random_dots"))
    calibration: CalibrationSetup = field(default_factory=CalibrationSetup)
    cameras: CameraSetup = field(default_factory=CameraSetup)
    render: RenderSettings = field(default_factory=RenderSettings)
    sensor: SensorSettings = field(default_factory=SensorSettings)
    imperfections: Imperfections = field(default_factory=Imperfections)
    description: str = ""

    @property
    def depth_mm(self) -> float:
        """Mean liquid (or solid) depth above the bottom of its medium."""
        return self.interface.footprint_mean_mm - self.stack.base_z_mm

    def value(self, field_name: str) -> Any:
        """A field by its scene-file name, ``"SECTION.FIELD"`` (``"interface.wavelength_mm"``).

        Raises
        ------
        ValueError
            If the scene has no such field.
        """
        section, _, name = field_name.partition(".")
        record = getattr(self, section, None) if section in _SECTION_NAMES else None
        if record is None or not name:
            raise ValueError(f"{field_name!r}: not a scene field (SECTION.FIELD with SECTION "
                             f"one of {', '.join(_SECTION_NAMES)})")
        if isinstance(record, InterfaceRecord | PatternRecord):
            if hasattr(record, name) and name != "params":
                return getattr(record, name)
            if name in record.params:
                return record.params[name]
        elif name in {f.name for f in fields(record) if f.init}:
            return getattr(record, name)
        raise ValueError(f"{field_name!r}: the scene's [{section}] has no field {name!r}")

    @classmethod
    def from_dict(cls, data: object, where: str = "scene") -> SceneRecord:
        table = _table(where, data)
        if "interface" not in table:
            raise ManifestError(f"{where}: missing 'interface'")
        sections = {name: _section(sec_cls, f"{where}.{name}", table[name])
                    for name, sec_cls in (("stack", StackConfig),
                                          ("calibration", CalibrationSetup),
                                          ("cameras", CameraSetup),
                                          ("render", RenderSettings),
                                          ("sensor", SensorSettings),
                                          ("imperfections", Imperfections)) if name in table}
        return cls(
            name=str(table.get("name", "scene")),
            description=str(table.get("description", "")),
            interface=InterfaceRecord.from_dict(table["interface"], f"{where}.interface"),
            pattern=PatternRecord.from_dict(table.get("pattern", {}), f"{where}.pattern"),
            **sections,
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "description": self.description,
            "interface": self.interface.to_dict(), "stack": _public(self.stack),
            "pattern": self.pattern.to_dict(), "calibration": _public(self.calibration),
            "cameras": _public(self.cameras), "render": _public(self.render),
            "sensor": _public(self.sensor), "imperfections": _public(self.imperfections),
        }


@dataclass(frozen=True)
class ScaledSetting:
    """A default the renderer or a method changed to suit the resolution.

    Parameters
    ----------
    field : str
        ``SECTION.FIELD`` (e.g. ``"pattern.dot_diameter_mm"``).
    nominal : object
        The value at the design resolution.
    value : object
        The value used.
    reason : str
        Why, in one line.
    """

    field: str
    nominal: Any
    value: Any
    reason: str

    @classmethod
    def from_dict(cls, data: object) -> ScaledSetting:
        t = _table("scaling", data)
        try:
            return cls(str(t["field"]), _tuples(t["nominal"]), _tuples(t["value"]),
                       str(t.get("reason", "")))
        except KeyError as exc:
            raise ManifestError(f"scaling: entry without {exc.args[0]!r}") from None

    def line(self) -> str:
        """``"FIELD = VALUE instead of NOMINAL: REASON"``, for the user."""
        return f"{self.field} = {self.value:g} instead of {self.nominal:g}: {self.reason}"

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "nominal": _lists(self.nominal),
                "value": _lists(self.value), "reason": self.reason}


@dataclass(frozen=True)
class MeshCheck:
    """The mesh render's central rays against the analytic trace, for one camera.

    Distances between landing points on the pattern plane over the pixels
    valid in both (mm and px); ``pixels_compared`` is 0 when none were.
    """

    pixels_compared: int
    median_mm: float = math.nan
    p99_mm: float = math.nan
    max_mm: float = math.nan
    median_px: float = math.nan
    p99_px: float = math.nan
    pixels_over_0p01px: int = 0
    reached_not_valid: int = 0

    @classmethod
    def from_dict(cls, data: object) -> MeshCheck:
        t = dict(_table("mesh_check", data))
        if "pixels_over_0.01px" in t:  # the key's first spelling
            t["pixels_over_0p01px"] = t.pop("pixels_over_0.01px")
        return numbers_record(cls, t)

    def to_dict(self) -> dict[str, Any]:
        return fields_dict(self)


@dataclass(frozen=True)
class Manifest:
    """A run directory's ``manifest.json``.

    Parameters
    ----------
    scene : SceneRecord
    cameras : dict of str to PinholeCamera
        The rendered cameras, by name, in render order.
    images : tuple of str
        The image names each camera has (:data:`fslab.rundir.layout.IMAGE_NAMES`).
    has_truth : bool
        Whether ``truth/`` holds the exact surface and correspondences
        (rendered runs do; runs of a lab's own images do not).
    variant, mode : str
        Mitsuba variant and render mode (``"geometric"``, ``"physical"``).
    scaling : tuple of ScaledSetting
        Defaults changed to suit the resolution.
    texel_mm : float
        Pattern texel size used by the renderer.
    mesh_check : dict of str to MeshCheck
    timings : RunTimings
        Where the render's time went.
    mesh, versions, truth_conventions : mapping
        Diagnostics, kept as written.
    lab : LabRecord or None
        A run of a lab's own images (``fslab import``): where they came from.
    series : SeriesSettings or None
        A time series: the measurement images are the frames ``measurement_0000``, ...
    format_version : int
        The version this manifest was read from (written: always the current).
    """

    scene: SceneRecord
    cameras: Mapping[str, PinholeCamera]
    images: tuple[str, ...] = IMAGE_NAMES
    has_truth: bool = True
    variant: str = ""
    mode: str = "geometric"
    scaling: tuple[ScaledSetting, ...] = ()
    texel_mm: float = math.nan
    mesh_check: Mapping[str, MeshCheck] = field(default_factory=dict)
    mesh: Mapping[str, Any] = field(default_factory=dict)
    timings: RunTimings = field(default_factory=RunTimings)
    versions: Mapping[str, str] = field(default_factory=dict)
    truth_conventions: Mapping[str, str] = field(default_factory=dict)
    lab: LabRecord | None = None
    series: SeriesSettings | None = None
    format_version: int = FORMAT_VERSION

    @property
    def mm_per_px_vertical(self) -> float:
        """Pixel footprint of the vertical camera on the pattern (mm)."""
        return self.scene.cameras.mm_per_px

    @classmethod
    def from_dict(cls, data: object, source: str = "manifest.json") -> Manifest:
        """Read a manifest of any known version.

        Raises
        ------
        ManifestError
            One line naming ``source`` and what is missing or wrong, or saying
            that a newer fslab wrote it.
        """
        try:
            return cls._from_dict(data)
        except ManifestError as exc:
            raise ManifestError(f"{source}: {exc}") from None

    @classmethod
    def _from_dict(cls, data: object) -> Manifest:
        t = _table("manifest", data)
        if t.get("format") == FORMAT_NAME:
            version = t.get("format_version")
            if not isinstance(version, int) or isinstance(version, bool):
                raise ManifestError(f"format_version={version!r} is not a whole number")
            if version > FORMAT_VERSION:
                raise ManifestError(f"written by a newer fslab (run format {version}); this "
                                    f"fslab reads formats 1..{FORMAT_VERSION}: upgrade fslab")
        elif t.get("fslab_run") == 1:
            version = 1  # migrated below: no scaling, truth always present
        else:
            raise ManifestError("not an fslab run manifest (no 'format': "
                                f"{FORMAT_NAME!r})")
        for key in ("scene", "cameras"):
            if key not in t:
                raise ManifestError(f"missing {key!r}")
        try:
            cameras = {str(n): PinholeCamera.from_dict(dict(_table(f"cameras.{n}", c)))
                       for n, c in _table("cameras", t["cameras"]).items()}
        except (KeyError, TypeError, ValueError) as exc:
            raise ManifestError(f"cameras: {exc}") from None
        images = tuple(str(i) for i in t.get("images", IMAGE_NAMES))
        pattern = t.get("pattern", {})
        try:
            lab = LabRecord.from_dict(t["lab"]) if t.get("lab") is not None else None
        except ValueError as exc:
            raise ManifestError(str(exc)) from None
        return cls(
            scene=SceneRecord.from_dict(t["scene"]),
            cameras=cameras,
            images=images,
            has_truth=bool(t.get("has_truth", True)),
            variant=str(t.get("variant", "")),
            mode=str(t.get("mode", "geometric")),
            scaling=tuple(ScaledSetting.from_dict(s) for s in t.get("scaling", ())),
            texel_mm=_number(_table("pattern", pattern).get("texel_mm")),
            mesh_check={str(n): MeshCheck.from_dict(c)
                        for n, c in _table("mesh_check", t.get("mesh_check", {})).items()},
            mesh=dict(_table("mesh", t.get("mesh", {}))),
            timings=_timings(t.get("timings", {})),
            versions={str(k): str(v) for k, v in _table("versions", t.get("versions", {})).items()},
            truth_conventions=dict(_table("truth_conventions", t.get("truth_conventions", {}))),
            lab=lab,
            series=(None if t.get("series") is None
                    else _section(SeriesSettings, "series", t["series"])),
            format_version=version,
        )

    def to_dict(self) -> dict[str, Any]:
        """The current format's JSON-ready mapping."""
        return {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION_STILL if self.series is None else FORMAT_VERSION,
            "scene": self.scene.to_dict(),
            "cameras": {name: cam.to_dict() for name, cam in self.cameras.items()},
            "images": list(self.images),
            "has_truth": self.has_truth,
            "variant": self.variant,
            "mode": self.mode,
            "scaling": [s.to_dict() for s in self.scaling],
            "pattern": {"texel_mm": self.texel_mm},
            "mm_per_px_vertical": self.mm_per_px_vertical,
            "mesh_check": {n: c.to_dict() for n, c in self.mesh_check.items()},
            "mesh": dict(self.mesh),
            "timings": self.timings.to_json(),
            "versions": dict(self.versions),
            "truth_conventions": dict(self.truth_conventions),
            "lab": None if self.lab is None else self.lab.to_dict(),
            "series": None if self.series is None else _public(self.series),
        }
