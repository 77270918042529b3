"""The setup file of a lab's own experiment: what ``fslab import`` needs to know.

A setup file (TOML) describes what a lab knows about its experiment: the
cameras (which image files belong to which camera, their nominal angle and
distance, pixel pitch and focal length where known), the stack under the
interface, the calibration target and the heights of its planes, the PIV
validation, and masks. ``docs/setup-file.md`` is the reference;
:func:`read_setup` reads one into frozen, validated records. Every wrong or
unknown field is one line naming ``[section].field``, the value and what is
allowed; file names are only checked against the disk by the import
(:mod:`fslab.reconstruct.labimport`).

>>> setup = setup_from_dict({"interface": {"mean_height_mm": 20.0},
...                          "stack": {"kind": "solid", "index": 1.49},
...                          "target": {"planes_mm": [0.0, 2.0]},
...                          "cameras": {"vertical": {"measurement": "m.tif",
...                                                   "flat_reference": "f.tif"}}})
>>> setup.calibration.plane_heights_mm, list(setup.cameras)
((0.0, 2.0), ['vertical'])
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from fslab import validate as v
from fslab.camera import PinholeCamera, tilted_camera
from fslab.sections import CalibrationSetup, PIVValidation, StackConfig
from fslab.tomlfile import build_section, check_fields, read_toml, table, tuples

__all__ = ["CameraEntry", "LabSetup", "PatternEntry", "read_setup", "setup_from_dict"]

#: Image roles a camera may list in the setup file, besides ``calibration``.
IMAGE_ROLES = ("reference", "flat_reference", "measurement")
#: Fields of ``[target]`` and the ``[calibration]`` fields they set.
_TARGET_FIELDS = {"kind": "target", "rows": "rows", "cols": "cols", "pitch_mm": "pitch_mm",
                  "dot_diameter_mm": "dot_diameter_mm", "size_mm": "size_mm",
                  "planes_mm": "planes_mm", "markers": "markers",
                  "x_axis_image": "x_axis_image", "distortion": "distortion"}
#: Fields of ``[interface]``: its level at rest, and what the reconstruction uses of a
#: wave the lab knows (the PIV window along it, the wave's figures).
_INTERFACE_FIELDS = ("mean_height_mm", "kind", "wavelength_mm", "amplitude_mm",
                     "orientation_deg")
#: Fields ``[stack]`` must give, per kind (``kind`` itself too: no default).
_STACK_FIELDS = {"solid": ("kind", "index"),
                 "tank": ("kind", "index", "air_gap_mm", "glass_thickness_mm", "glass_index")}
#: Fields of ``[pattern]``.
_PATTERN_FIELDS = ("kind", "period_mm", "square_mm", "dot_diameter_mm")


def _pair_px(where: str, value: object) -> tuple[float, float] | None:
    if value is None:
        return None
    return v.real_pair(where, value, unit="px", names="(u, v)")


@dataclass(frozen=True)
class CameraEntry:
    """One camera of a setup file (``[cameras.NAME]``).

    Parameters
    ----------
    name : str
        The camera's name in the run (``vertical`` for FS-SS, ``left`` and
        ``right`` for Stereo-PIV-SS by default).
    calibration : tuple of str
        Target image files, one per plane of ``[target].planes_mm``, in
        that order (relative to the images folder; a glob must match one file).
    scale_target : str or None
        Or, for a vertical camera: one image of the target lying on the pattern
        plane (z = 0), whose pitch gives the camera's scale (with ``distance_mm``).
    reference, flat_reference, measurement : str or None
        Image files: the pattern without the interface (stereo), through the
        flat interface at rest (FS-SS), through the interface.
    angle_deg : float
        Nominal tilt of the view axis from the vertical, positive toward +x.
    distance_mm, focal_length_mm, pixel_pitch_um : float or None
        Nominal lens-to-pattern distance, focal length and pixel pitch, where
        known (a camera without target images needs all three).
    target_origin_px, target_x_px : (float, float) or None
        A dot target without markers: where its origin dot is in this camera's
        target images, and a point along +x from it (px, by hand). A
        checkerboard: its origin corner only (default the centre corner).
    mask : str or None
        A mask image file, the camera's size, read in the sense ``mask_sense`` says.
    mask_sense : {"keep", "exclude"} or None
        Required with ``mask``: its non-zero pixels are the pixels to use (``keep``)
        or those left out (``exclude``, OpenPIV's and PIVlab's sense).
    mask_polygon_px : tuple of (float, float)
        Or a polygon (u, v) around the pixels to use.
    still_mask : str or None
        An image file (non-zero: a region not under the interface: a wall, a dry
        margin, the table outside the tank), the camera's size: the displacement there is
        the camera's or the backdrop's motion between the images, removed from the field.
    still_polygon_px : tuple of (float, float)
        Or a polygon (u, v) around that region.
    """

    name: str
    calibration: tuple[str, ...] = ()
    scale_target: str | None = None
    reference: str | None = None
    flat_reference: str | None = None
    measurement: str | None = None
    angle_deg: float = 0.0
    distance_mm: float | None = None
    focal_length_mm: float | None = None
    pixel_pitch_um: float | None = None
    target_origin_px: tuple[float, float] | None = None
    target_x_px: tuple[float, float] | None = None
    mask: str | None = None
    mask_sense: str | None = None
    mask_polygon_px: tuple[tuple[float, float], ...] = ()
    still_mask: str | None = None
    still_polygon_px: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        c = f"cameras.{self.name}"
        if isinstance(self.calibration, str):
            v.store(self, "calibration", (self.calibration,))
        v.store(self, "calibration", tuple(self._file(f"calibration[{k}]", f)
                                           for k, f in enumerate(self.calibration)))
        for role in (*IMAGE_ROLES, "mask", "still_mask", "scale_target"):
            value = getattr(self, role)
            if value is not None:
                v.store(self, role, self._file(role, value))
        v.store(self, "angle_deg", v.real(f"{c}.angle_deg", self.angle_deg, unit="deg",
                                          ge=-80, le=80))
        v.store(self, "distance_mm", v.optional_real(f"{c}.distance_mm", self.distance_mm,
                                                     unit="mm", gt=0))
        v.store(self, "focal_length_mm", v.optional_real(
            f"{c}.focal_length_mm", self.focal_length_mm, unit="mm", gt=0))
        v.store(self, "pixel_pitch_um", v.optional_real(
            f"{c}.pixel_pitch_um", self.pixel_pitch_um, unit="um", gt=0))
        if (self.distance_mm is not None and self.focal_length_mm is not None
                and not self.focal_length_mm < self.distance_mm / 2):
            raise ValueError(f"{c}.focal_length_mm={self.focal_length_mm:g} is out of range: "
                             f"must be < distance_mm / 2 = {self.distance_mm / 2:g} mm")
        v.store(self, "target_origin_px", _pair_px(f"{c}.target_origin_px",
                                                   self.target_origin_px))
        v.store(self, "target_x_px", _pair_px(f"{c}.target_x_px", self.target_x_px))
        for file, polygon in (("mask", "mask_polygon_px"), ("still_mask", "still_polygon_px")):
            poly = getattr(self, polygon)
            if isinstance(poly, str) or not isinstance(poly, Sequence):
                raise ValueError(f"{c}.{polygon}={poly!r} is invalid: must be a list of "
                                 "[u, v] points in px")
            pts = tuple(v.real_pair(f"{c}.{polygon}[{k}]", p, unit="px", names="(u, v)")
                        for k, p in enumerate(poly))
            if pts and len(pts) < 3:
                raise ValueError(f"{c}.{polygon} has {len(pts)} points: a polygon needs at "
                                 "least 3")
            if pts and getattr(self, file) is not None:
                raise ValueError(f"{c}: give {file} or {polygon}, not both")
            v.store(self, polygon, pts)
        if self.mask is not None:
            if self.mask_sense is None:
                raise ValueError(f"{c}.mask: give {c}.mask_sense = \"keep\" (non-zero: pixels "
                                 "to correlate) or \"exclude\" (non-zero: pixels left out, as "
                                 "OpenPIV's and PIVlab's masks)")
            v.choice(f"{c}.mask_sense", self.mask_sense, ("keep", "exclude"))
        elif self.mask_sense is not None:
            raise ValueError(f"{c}.mask_sense={self.mask_sense!r}: it says how to read "
                             f"{c}.mask, which is not given")
        if self.scale_target is not None:
            if self.calibration:
                raise ValueError(f"{c}: give calibration (target images on every plane) or "
                                 "scale_target (one on the pattern plane), not both")
            if self.distance_mm is None or self.angle_deg != 0:
                raise ValueError(f"{c}.scale_target: a scale from one target image is for a "
                                 "vertical camera (angle_deg = 0) of a known distance_mm")
        if not (self.measurement or self.calibration):
            raise ValueError(f"{c}: no images: give at least measurement (and reference or "
                             "flat_reference) and the calibration target images")

    def _file(self, role: str, value: object) -> str:
        if not isinstance(value, str) or not value.strip():
            raise ValueError(f"cameras.{self.name}.{role}={value!r} is invalid: must be a file "
                             "name (or a glob) relative to the images folder")
        return value

    @property
    def images(self) -> dict[str, str]:
        """The image roles this camera has and their file names (not the calibration)."""
        return {r: f for r in IMAGE_ROLES if (f := getattr(self, r)) is not None}

    def nominal_camera(self, width_px: int, height_px: int) -> PinholeCamera | None:
        """The pinhole camera the nominal values describe, or None when one is unknown.

        It looks at the origin from ``distance_mm`` along its axis, tilted by
        ``angle_deg`` about y, with the thin-lens image distance
        ``f D / (D - f)`` over the pixel pitch as its focal length in px.
        """
        d, f, pitch = self.distance_mm, self.focal_length_mm, self.pixel_pitch_um
        if d is None or f is None or pitch is None:
            return None
        return tilted_camera(self.name, angle_deg=self.angle_deg, distance_mm=d,
                             image_distance_mm=f * d / (d - f), pixel_pitch_um=pitch,
                             width_px=width_px, height_px=height_px)


@dataclass(frozen=True)
class PatternEntry:
    """The backdrop pattern of a setup file (``[pattern]``).

    Parameters
    ----------
    kind : {"dots", "checkerboard"}
        A random-dot pattern, or a checkerboard (FCD's backdrop).
    period_mm : float or None
        A checkerboard's period along its squares' sides (two squares). With it, a
        vertical camera without target images takes its scale from the period it sees
        in its reference image.
    dot_diameter_mm : float or None
        The dots' diameter (checks their size in px).
    """

    kind: str = "dots"
    period_mm: float | None = None
    dot_diameter_mm: float | None = None

    def __post_init__(self) -> None:
        v.store(self, "kind", v.choice("pattern.kind", self.kind, ("dots", "checkerboard")))
        v.store(self, "period_mm", v.optional_real("pattern.period_mm", self.period_mm,
                                                   unit="mm", gt=0))
        v.store(self, "dot_diameter_mm", v.optional_real(
            "pattern.dot_diameter_mm", self.dot_diameter_mm, unit="mm", gt=0))
        if self.kind == "checkerboard":
            if self.period_mm is None:
                raise ValueError("[pattern] kind = 'checkerboard' needs period_mm (two "
                                 "squares) or square_mm (one square's side)")
            if self.dot_diameter_mm is not None:
                raise ValueError("pattern.dot_diameter_mm: a checkerboard has no dots")
        elif self.period_mm is not None:
            raise ValueError(f"pattern.period_mm={self.period_mm:g}: a random-dot pattern "
                             "has no period; say kind = 'checkerboard'")

    @classmethod
    def from_table(cls, data: object) -> PatternEntry:
        """The ``[pattern]`` table: ``square_mm`` is half of ``period_mm``."""
        t = dict(table("pattern", data))
        check_fields("pattern", t, _PATTERN_FIELDS)
        if "square_mm" in t:
            if "period_mm" in t:
                raise ValueError("[pattern]: give period_mm or square_mm, not both")
            t["period_mm"] = 2 * v.real("pattern.square_mm", t.pop("square_mm"), unit="mm",
                                        gt=0)
        return cls(**t)

    @property
    def record_kind(self) -> str:
        """The kind as a run's ``scene.pattern`` names it (``random_dots``, ``checkerboard``)."""
        return "random_dots" if self.kind == "dots" else self.kind

    @property
    def params(self) -> dict[str, float]:
        """The fields given, for the run's ``scene.pattern`` record."""
        return {k: x for k in ("period_mm", "dot_diameter_mm")
                if (x := getattr(self, k)) is not None}


@dataclass(frozen=True)
class LabSetup:
    """A setup file, read and validated.

    Parameters
    ----------
    cameras : mapping of str to CameraEntry
    mean_height_mm : float
        The interface's level at rest above the pattern plane (mm): the FS-SS
        reference height and the stereo estimators' start.
    interface : mapping
        What else the lab knows of the interface (``kind``, and e.g. a machined
        wave's ``wavelength_mm``, ``orientation_deg``), kept as given; the kind
        is ``"unknown"`` unless said.
    stack : StackConfig
    calibration : CalibrationSetup
        The target (``[target]``): its grid, markers and plane heights.
    piv : PIVValidation
    bit_depth : int or None
        Bits per pixel of the camera files, when fewer than their type holds
        (a 12-bit camera writing 16-bit TIFFs); None: the files' type.
    pattern : PatternEntry
        The backdrop (``[pattern]``): a random-dot pattern (its ``dot_diameter_mm``
        checks the dots' size in px) or a checkerboard of a known period.
    name, description : str
    source : str
        The file it was read from.
    frame_rate_hz : float or None
        ``[series]``: the measurement globs are the frames of a time series at
        this rate (None: one measurement per camera).
    start_s : float
        ``[series]``: the time of the first frame (s).
    """

    cameras: Mapping[str, CameraEntry]
    mean_height_mm: float
    interface: Mapping[str, Any] = field(default_factory=dict)
    stack: StackConfig = field(default_factory=StackConfig)
    calibration: CalibrationSetup = field(default_factory=CalibrationSetup)
    piv: PIVValidation = field(default_factory=PIVValidation)
    bit_depth: int | None = None
    pattern: PatternEntry = field(default_factory=PatternEntry)
    name: str = "experiment"
    description: str = ""
    source: str = ""
    frame_rate_hz: float | None = None
    start_s: float = 0.0

    def __post_init__(self) -> None:
        v.store(self, "mean_height_mm", v.real("interface.mean_height_mm", self.mean_height_mm,
                                               unit="mm", gt=0, le=1000))
        v.store(self, "frame_rate_hz", v.optional_real("series.frame_rate_hz",
                                                       self.frame_rate_hz, unit="Hz", gt=0))
        v.store(self, "start_s", v.real("series.start_s", self.start_s, unit="s"))
        if self.bit_depth is not None:
            v.store(self, "bit_depth", v.integer("images.bit_depth", self.bit_depth,
                                                 ge=1, le=16))
        if not self.cameras:
            raise ValueError("[cameras]: no camera: add a [cameras.NAME] table per camera")
        if self.stack.kind == "tank" and not self.mean_height_mm > self.stack.base_z_mm:
            raise ValueError(
                f"interface.mean_height_mm={self.mean_height_mm:g} is not above the tank's "
                f"glass top at stack.air_gap_mm + stack.glass_thickness_mm = "
                f"{self.stack.base_z_mm:g} mm: the level is measured from the pattern plane")
        n_planes = len(self.calibration.plane_heights_mm)
        for cam in self.cameras.values():
            if cam.calibration and len(cam.calibration) != n_planes:
                raise ValueError(f"cameras.{cam.name}.calibration lists {len(cam.calibration)} "
                                 f"target images for {n_planes} planes ([target].planes_mm "
                                 f"= {list(self.calibration.plane_heights_mm)}): one per plane")
            where = f"cameras.{cam.name}"
            if self.calibration.target == "checkerboard":
                if cam.target_x_px is not None:
                    raise ValueError(f"{where}.target_x_px: a checkerboard's +x is the lattice "
                                     "direction nearest [target].x_axis_image; give only "
                                     "target_origin_px (its origin corner), if any")
                continue
            if (cam.target_origin_px is None) != (cam.target_x_px is None):
                raise ValueError(f"{where}: give both target_origin_px and target_x_px (the "
                                 "origin dot and a point along +x), or neither")
            if self.calibration.markers == "none" and (cam.calibration or cam.scale_target) \
                    and cam.target_origin_px is None:
                raise ValueError(f"{where}: the target has no markers ([target]."
                                 "markers = 'none'): give target_origin_px and target_x_px "
                                 "(the origin dot and a point along +x in its target images)")


def _stack(data: object) -> StackConfig:
    """``[stack]``: what lies under the interface, every layer of it given.

    A scene file may leave a tank's layers at the reference setup's (7.6 mm of air,
    5 mm of glass); a lab's setup may not: the heights follow the layers (the
    apparent-depth shift of the flat reference, the rays' paths), and a default
    that is not the lab's tank gives a wrong wave without a word.
    """
    if data is None:
        raise ValueError("[stack] is missing: give kind ('solid' or 'tank') and index "
                         "(and a tank's air_gap_mm, glass_thickness_mm, glass_index)")
    t = table("stack", data)
    kind = t.get("kind")
    # an unknown kind is StackConfig's to refuse
    need = (("kind", "index") if kind is None
            else _STACK_FIELDS.get(kind, ()) if isinstance(kind, str) else ())
    missing = [k for k in need if k not in t]
    if missing:
        what = f"kind = {kind!r}" if "kind" not in missing else "a stack"
        raise ValueError(f"[stack]: {what} needs {', '.join(missing)}: the layers under the "
                         "interface are the lab's, there is no default")
    stack: StackConfig = build_section(StackConfig, "stack", t)
    return stack


def _target(calib: Mapping[str, Any]) -> CalibrationSetup:
    """``[target]`` as the run's calibration section; its errors name the setup's fields."""
    try:
        return CalibrationSetup(**calib)
    except ValueError as exc:
        text = str(exc)
        # CalibrationSetup names its own fields (calibration.kind is the setup's target.kind)
        for name, own in sorted(_TARGET_FIELDS.items(), key=lambda t: -len(t[1])):
            if re.match(rf"calibration\.{own}\b", text):
                text = f"target.{name}{text[len('calibration.') + len(own):]}"
                break
        raise ValueError(text) from None


def setup_from_dict(data: Mapping[str, Any], source: str = "") -> LabSetup:
    """A setup from its parsed TOML tables (see ``docs/setup-file.md``).

    Raises
    ------
    ValueError
        One line naming the section and field.
    """
    check_fields("setup", data, ("name", "description", "interface", "stack", "target", "piv",
                                 "images", "pattern", "cameras", "series"))
    series_t = table("series", data.get("series", {}))
    check_fields("series", series_t, ("frame_rate_hz", "start_s"))
    interface = dict(table("interface", data.get("interface", {})))
    check_fields("interface", interface, _INTERFACE_FIELDS)
    if "wavelength_mm" in interface:
        interface["wavelength_mm"] = v.real("interface.wavelength_mm",
                                            interface["wavelength_mm"], unit="mm", gt=0)
    if "amplitude_mm" in interface:
        interface["amplitude_mm"] = v.real("interface.amplitude_mm", interface["amplitude_mm"],
                                           unit="mm", ge=0)
    if "orientation_deg" in interface:
        interface["orientation_deg"] = v.real("interface.orientation_deg",
                                              interface["orientation_deg"], unit="deg")
    if "mean_height_mm" not in interface:
        raise ValueError("[interface].mean_height_mm is missing: the interface's level at "
                         "rest above the pattern plane, in mm")
    mean = interface.pop("mean_height_mm")
    interface.setdefault("kind", "unknown")
    interface["kind"] = _interface_kind(interface)
    target_t = table("target", data.get("target", {}))
    check_fields("target", target_t, _TARGET_FIELDS)
    calib = {_TARGET_FIELDS[k]: tuples(val) for k, val in target_t.items()}
    if "size_mm" not in calib and ("rows" in calib or "cols" in calib or "pitch_mm" in calib):
        # checked here: the printed size is computed from them before CalibrationSetup is
        pitch = v.real("target.pitch_mm", calib.get("pitch_mm", CalibrationSetup.pitch_mm),
                       unit="mm", gt=0)
        cols = v.integer("target.cols", calib.get("cols", CalibrationSetup.cols), ge=1)
        rows = v.integer("target.rows", calib.get("rows", CalibrationSetup.rows), ge=1)
        calib["size_mm"] = (pitch * (cols + 1), pitch * (rows + 1))
    images_t = table("images", data.get("images", {}))
    check_fields("images", images_t, ("bit_depth",))
    names = [f.name for f in fields(CameraEntry) if f.name != "name"]
    cameras = {}
    for name, entry in table("cameras", data.get("cameras", {})).items():
        # a camera's name becomes folder and file names of the run
        v.file_name("cameras", name)
        t = table(f"cameras.{name}", entry)
        check_fields(f"cameras.{name}", t, names)
        cameras[str(name)] = CameraEntry(name=str(name), **{k: tuples(x) for k, x in t.items()})
    return LabSetup(
        cameras=cameras, mean_height_mm=mean, interface=interface,
        stack=_stack(data.get("stack")),
        calibration=_target(calib),
        piv=build_section(PIVValidation, "piv", data.get("piv", {})),
        bit_depth=images_t.get("bit_depth"),
        pattern=PatternEntry.from_table(data.get("pattern", {})),
        name=_text("name", data.get("name", Path(source).stem if source else "experiment")),
        description=_text("description", data.get("description", "")), source=source,
        frame_rate_hz=series_t.get("frame_rate_hz"), start_s=series_t.get("start_s", 0.0),
    )


def _text(where: str, value: object) -> str:
    """A text field (``name``, ``description``): a TOML string, not a number taken as one."""
    if not isinstance(value, str):
        raise ValueError(f"{where}={value!r} is invalid: must be a string (in quotes)")
    return value


def _interface_kind(interface: Mapping[str, Any]) -> str:
    """``interface.kind``: a string; a wave kind when the wave's wavelength is given.

    The wavelength sets the PIV window only for an interface the run records as a wave
    (:attr:`fslab.rundir.InterfaceRecord.wave`): with any other kind it would be ignored.
    """
    from fslab.rundir.manifest import InterfaceRecord

    kind = interface["kind"]
    if not isinstance(kind, str):
        raise ValueError(f"interface.kind={kind!r} is invalid: must be a string (in quotes)")
    waves = (*InterfaceRecord.PLANE_WAVES, *InterfaceRecord.CIRCULAR_WAVES)
    if "wavelength_mm" in interface and kind not in waves:
        raise ValueError(f"interface.kind={kind!r} is invalid with interface.wavelength_mm: "
                         f"a wave's wavelength needs one of {', '.join(map(repr, waves))}")
    return kind


def read_setup(path: str | Path) -> LabSetup:
    """Read and validate a setup file.

    Raises
    ------
    ValueError
        One line: ``"setup file 'PATH': [section].field ..."``.
    """
    data = read_toml(path, "setup file")
    try:
        return setup_from_dict(data, source=str(path))
    except (ValueError, TypeError) as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ValueError(f"setup file {str(path)!r}: {text}") from None
