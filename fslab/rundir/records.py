"""The records read by name elsewhere: a result's settings and diagnostics, a run's timings, a
benchmark row, each with one reader (``from_json``) and one writer (``to_json``).

Each keeps, beside its typed fields, what it does not type (``other``, written back as read)
and the order of the keys it was read from (``keys``), so that a file read and written again
holds the same keys, values and order; a field that an older file lacks gets its default
and is not written back. A record built from a writer's mapping (``from_json`` of the
mapping the reconstruction assembles) writes exactly that mapping.

- :class:`ResultSettings`: ``result.json``'s ``settings`` (the method's settings as used);
- :class:`Diagnostics`: ``result.json``'s ``diagnostics``;
- :class:`RunTimings`: ``manifest.json``'s ``timings``;
- :class:`BenchRow`: one row of ``fslab bench``'s ``results.json`` (a case, a method and an
  estimator: its scores :class:`RowScores`, times and status); :class:`CaseStats`: a case's
  ``stats`` there (its cost and its render's numbers, :class:`RenderStats`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, TypeVar

from fslab.rundir.jsonio import jsonable, record_from_json
from fslab.rundir.scores import Metrics

__all__ = [
    "BenchRow",
    "CaseCost",
    "CaseStats",
    "Diagnostics",
    "ImageTiming",
    "PivPass",
    "PivPasses",
    "RenderStats",
    "ResultSettings",
    "RowScores",
    "RunTimings",
    "StepTiming",
]

R = TypeVar("R")

_KEPT = ("other", "keys")  # the fields every keyed record has besides its typed ones


def _typed(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.name not in _KEPT)


def keyed_from_json(cls: type[R], data: object, where: str,
                    nested: Mapping[str, Callable[[Any], Any]] | None = None) -> R:
    """A keyed record (typed fields, ``other``, ``keys``) from its JSON object.

    The typed fields are read as :func:`~fslab.rundir.jsonio.record_from_json` reads them;
    every other key goes, as written, into ``other``; ``keys`` remembers their order.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(data).__name__}")
    typed = _typed(cls)
    other = {str(k): v for k, v in data.items() if k not in typed}
    record = record_from_json(cls, {k: v for k, v in data.items() if k in typed}, where, nested)
    return type(record)(**{**{n: getattr(record, n) for n in typed}, "other": other,
                           "keys": tuple(str(k) for k in data)})


def _default(f: Any) -> Any:
    return f.default_factory() if f.default is MISSING else f.default


def keyed_to_json(record: Any, values: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A keyed record's JSON object: its keys in the order read, then the typed fields it was
    not read with that differ from their defaults; ``values`` overrides a typed field's JSON
    form."""
    typed = _typed(type(record))
    own = {n: getattr(record, n) for n in typed}
    changed = [f.name for f in fields(record) if f.name in own and f.name not in record.keys
               and getattr(record, f.name) != _default(f)]
    own.update(values or {})
    order = list(record.keys) + changed
    order += [k for k in record.other if k not in order]
    out = {k: (own[k] if k in own else record.other[k]) for k in order}
    return jsonable(out)


def _tuple(value: Iterable[Any]) -> tuple[Any, ...]:
    return tuple(value)


# --------------------------------------------------------------------------------------
# manifest.json: timings
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepTiming:
    """A step the image cache may have done before (a backdrop's raster, a flat trace)."""

    seconds: float = math.nan
    cached: bool = False
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> StepTiming:
        """Read the record :meth:`to_json` wrote."""
        return keyed_from_json(cls, data, "timings step")

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self)


@dataclass(frozen=True)
class ImageTiming:
    """One rendered image's time (s); ``camera_rays`` and ``rays_per_s`` when rendered,
    ``cache_key`` when it went through the image cache."""

    seconds: float = math.nan
    cached: bool = False
    camera_rays: int | None = None
    rays_per_s: float | None = None
    cache_key: str | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> ImageTiming:
        """Read the record :meth:`to_json` wrote."""
        return keyed_from_json(cls, data, "timings image")

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self)


@dataclass(frozen=True)
class RunTimings:
    """``manifest.json``'s ``timings``: where a render's time went (s).

    Parameters
    ----------
    total_s : float or None
        The whole render (None: not recorded).
    images : mapping of str to ImageTiming
        Per ``<camera>/<image>``, in render order.
    rasters, flat_traces : mapping of str to StepTiming
        Per backdrop, per camera.
    truth_s : mapping of str to float
        The exact truth's trace per camera (written ``truth_<camera>_s``).
    mesh_s : mapping of str to float
        Each interface kind's mesh (written ``mesh_<kind>_s``).
    export_scene_s : float or None
        ``--export-scene``.
    other : mapping
        Keys this fslab does not type, as written.
    """

    total_s: float | None = None
    images: Mapping[str, ImageTiming] = field(default_factory=dict)
    rasters: Mapping[str, StepTiming] = field(default_factory=dict)
    flat_traces: Mapping[str, StepTiming] = field(default_factory=dict)
    truth_s: Mapping[str, float] = field(default_factory=dict)
    mesh_s: Mapping[str, float] = field(default_factory=dict)
    export_scene_s: float | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @staticmethod
    def _per(prefix: str, key: str) -> str | None:
        """The camera or kind of a ``<prefix>_<name>_s`` key, else None."""
        if key.startswith(prefix + "_") and key.endswith("_s") and len(key) > len(prefix) + 3:
            return key[len(prefix) + 1:-2]
        return None

    @classmethod
    def from_json(cls, data: object) -> RunTimings:
        """Read ``timings`` as :meth:`to_json` (or the render) wrote it.

        Raises
        ------
        ValueError
            Not a JSON object, or a time that is not a number.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"timings: expected a JSON object, got {type(data).__name__}")
        per: dict[str, dict[str, float]] = {"truth": {}, "mesh": {}}
        rest: dict[str, Any] = {}
        for k, v in data.items():
            for prefix, table in per.items():
                name = cls._per(prefix, str(k))
                if name is not None:
                    table[name] = math.nan if v is None else float(v)
                    break
            else:
                rest[str(k)] = v
        step = lambda t: {str(n): StepTiming.from_json(s) for n, s in t.items()}  # noqa: E731
        record = keyed_from_json(cls, rest, "timings", {
            "images": lambda t: {str(n): ImageTiming.from_json(s) for n, s in t.items()},
            "rasters": step, "flat_traces": step})
        return type(record)(**{**{n: getattr(record, n) for n in _typed(cls)},
                               "truth_s": per["truth"], "mesh_s": per["mesh"],
                               "other": record.other, "keys": tuple(str(k) for k in data)})

    def to_json(self) -> dict[str, Any]:
        """The JSON object ``manifest.json`` keeps, keys as read."""
        flat = {f"truth_{n}_s": s for n, s in self.truth_s.items()}
        flat.update({f"mesh_{n}_s": s for n, s in self.mesh_s.items()})
        values: dict[str, Any] = {
            "images": {n: t.to_json() for n, t in self.images.items()},
            "rasters": {n: t.to_json() for n, t in self.rasters.items()},
            "flat_traces": {n: t.to_json() for n, t in self.flat_traces.items()},
            "truth_s": None, "mesh_s": None}
        plain = keyed_to_json(type(self)(**{**{n: getattr(self, n) for n in _typed(type(self))},
                                            "truth_s": {}, "mesh_s": {},
                                            "other": {**self.other, **flat},
                                            "keys": self.keys}), values)
        return plain


# --------------------------------------------------------------------------------------
# result.json: settings and diagnostics
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PivPass:
    """One coarse-to-fine PIV pass: its window and step, ``(rows, cols)`` px."""

    window_px: tuple[int, ...]
    step_px: tuple[int, ...]

    @classmethod
    def from_json(cls, data: object) -> PivPass:
        """Read the record :meth:`to_json` wrote."""
        return record_from_json(cls, data, "piv_passes.passes",
                                {"window_px": _tuple, "step_px": _tuple})

    def to_json(self) -> dict[str, Any]:
        """``{"window_px": [rows, cols], "step_px": [rows, cols]}``."""
        return {"window_px": list(self.window_px), "step_px": list(self.step_px)}


@dataclass(frozen=True)
class PivPasses:
    """The PIV passes one camera ran (``settings.piv_passes.<camera>``).

    ``refinement_passes`` after the coarse-to-fine ``passes`` (of at most ``max_refine``),
    each's RMS change (px), whether the last one met the convergence, and ``text``: the
    passes in words.
    """

    passes: tuple[PivPass, ...] = ()
    refinement_passes: int = 0
    max_refine: int = 0
    rms_change_px: tuple[float, ...] = ()
    converged: bool = False
    text: str = ""
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> PivPasses:
        """Read the record :meth:`to_json` wrote."""
        return keyed_from_json(cls, data, "piv_passes", {
            "passes": lambda ps: tuple(PivPass.from_json(p) for p in ps),
            "rms_change_px": lambda v: tuple(math.nan if x is None else float(x) for x in v)})

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self, {"passes": [p.to_json() for p in self.passes]})


@dataclass(frozen=True)
class ResultSettings:
    """``result.json``'s ``settings``: the method's settings as used, defaults resolved.

    Typed are the fields read outside the method; the rest of the method's settings is in
    ``other`` as the method wrote it (its settings class owns their meaning).

    Parameters
    ----------
    engine : str
        The displacement engine (``"piv"``, ``"fcd"``, ``"flow"``; files older than the
        engines: ``"piv"``).
    camera : str or None
        FS-SS's camera.
    cameras : tuple of str
        Stereo's cameras.
    window_px : tuple of int or None
        The final PIV window ``(rows, cols)`` (None: not PIV).
    initial_window_px : int or None
        Stereo's first PIV window.
    overlap : float or None
    n_passes : int or None
    validation : mapping
        The PIV validation as used (its fields, as :class:`PIVValidation` names them).
    roi : str or None
        ``"truth"``: the truth's region of interest.
    mask_files : mapping of str to str
        Per camera.
    mask_sense : str
    calibration : str or None
        The calibration used (FS-SS: the kind it ended up with).
    displacement : str or None
        FS-SS: where the displacements came from (``"truth"``: the exact ones).
    piv_passes : mapping of str to PivPasses or None
        Per camera, the passes PIV ran (None: no PIV).
    """

    engine: str = "piv"
    camera: str | None = None
    cameras: tuple[str, ...] = ()
    window_px: tuple[int, ...] | None = None
    initial_window_px: int | None = None
    overlap: float | None = None
    n_passes: int | None = None
    validation: Mapping[str, Any] = field(default_factory=dict)
    roi: str | None = None
    mask_files: Mapping[str, str] = field(default_factory=dict)
    mask_sense: str = "keep"
    calibration: str | None = None
    displacement: str | None = None
    piv_passes: Mapping[str, PivPasses] | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @property
    def first_camera(self) -> str:
        """FS-SS's camera or stereo's first."""
        if self.camera is not None:
            return self.camera
        if not self.cameras:
            raise ValueError("settings: neither 'camera' nor 'cameras'")
        return self.cameras[0]

    @classmethod
    def from_json(cls, data: object) -> ResultSettings:
        """Read ``settings`` as the method (or :meth:`to_json`) wrote it."""
        return keyed_from_json(cls, data, "settings", {
            "cameras": _tuple, "window_px": _tuple,
            "validation": dict, "mask_files": dict,
            "piv_passes": lambda t: {str(c): PivPasses.from_json(p) for c, p in t.items()}})

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        passes = (None if self.piv_passes is None
                  else {c: p.to_json() for c, p in self.piv_passes.items()})
        return keyed_to_json(self, {"piv_passes": passes})


@dataclass(frozen=True)
class Diagnostics:
    """``result.json``'s ``diagnostics``: the method's own numbers.

    Typed are the ones read outside the method; the rest is in ``other`` as written.

    Parameters
    ----------
    level : mapping or None
        FS-SS: how the level was fixed (``level``: its kind, ``offset_mm``, the test's
        numbers).
    level_constraint : str or None
        Stereo: ``"calibration"`` or ``"flat_reference"``.
    level_flat_mm : float or None
        Stereo with ``"flat_reference"``: the flat interface's level.
    level_offset_mm : mapping of str to float or None
        Per estimator, the offset subtracted (None: no height of the flat interface).
    engine : mapping
        The engine's counts and warnings (FS-SS: of its camera; stereo: per camera).
    camera_motion : mapping of str to mapping
        Per camera, the camera motion found (empty: none asked).
    disparity_rms_px, mean_dz_mm : float or None
        Stereo.
    exact_index, exact_index_sigma : float or None
        Stereo's exact estimator: the liquid's index it solved for, and its 1-sigma.
    exact_converged : bool or None
        Whether the exact estimator's solve converged.
    exact_rays : int or None
        The rays it used.
    h_star_mm : float or None
        FS-SS: the effective height h* of its geometry.
    grid_plane : str or None
        The plane the object grid lies on (``"interface"`` or ``"pattern"``).
    frame : int or None
        A time series' frame.
    time_s : float or None
        That frame's instant.
    """

    level: Mapping[str, Any] | None = None
    level_constraint: str | None = None
    level_flat_mm: float | None = None
    level_offset_mm: Mapping[str, float | None] = field(default_factory=dict)
    engine: Mapping[str, Any] = field(default_factory=dict)
    camera_motion: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    disparity_rms_px: float | None = None
    mean_dz_mm: float | None = None
    exact_index: float | None = None
    exact_index_sigma: float | None = None
    exact_converged: bool | None = None
    exact_rays: int | None = None
    h_star_mm: float | None = None
    grid_plane: str | None = None
    frame: int | None = None
    time_s: float | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> Diagnostics:
        """Read ``diagnostics`` as the method (or :meth:`to_json`) wrote it."""
        return keyed_from_json(cls, data, "diagnostics", {
            "level": dict, "engine": dict, "level_offset_mm": dict,
            "camera_motion": lambda t: {str(c): dict(m) for c, m in t.items()}})

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self)


# --------------------------------------------------------------------------------------
# fslab bench: one row of results.json
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RowScores:
    """A benchmark row's score columns: :class:`~fslab.rundir.scores.Metrics`' scalars, in
    the columns' order (``n_valid``: the estimator's count also when it has no metrics)."""

    rms_error_mm: float | None = None
    max_abs_error_mm: float | None = None
    mean_height_true_mm: float | None = None
    mean_height_rec_mm: float | None = None
    mean_height_error_mm: float | None = None
    mean_height_error_rel_pct: float | None = None
    amplitude_true_mm: float | None = None
    amplitude_rec_mm: float | None = None
    amplitude_error_mm: float | None = None
    amplitude_error_rel_pct: float | None = None
    wavelength_true_mm: float | None = None
    wavelength_rec_mm: float | None = None
    wavelength_error_mm: float | None = None
    wavelength_error_rel_pct: float | None = None
    correlation: float | None = None
    correlation_sign: int | None = None
    n_valid: int | None = None
    shape_rms_mm: float | None = None
    level_error_mm: float | None = None
    level_error_rel_pct: float | None = None
    #: The columns a row read from a file had (a file older than a column lacks it, and
    #: is written without it); None: every column.
    keys: tuple[str, ...] | None = field(default=None, compare=False, repr=False)

    @classmethod
    def from_metrics(cls, metrics: Metrics | None, n_valid: int) -> RowScores:
        """The columns of an estimator's metrics (None: only its count)."""
        if metrics is None:
            return cls(n_valid=n_valid)
        return dataclasses.replace(cls.from_json(metrics.to_json()), keys=None)

    @classmethod
    def from_json(cls, data: object) -> RowScores:
        """The columns from a row (``null``: no value); other keys are the row's."""
        if not isinstance(data, Mapping):
            raise ValueError(f"row scores: expected a JSON object, got {type(data).__name__}")
        return cls(**{n: data.get(n) for n in SCORE_COLUMNS},
                   keys=tuple(n for n in SCORE_COLUMNS if n in data))

    def to_json(self) -> dict[str, Any]:
        """The columns, in order (NaN as ``None``)."""
        names = SCORE_COLUMNS if self.keys is None else self.keys
        return jsonable({n: getattr(self, n) for n in names})

    def value(self, name: str) -> float | None:
        """The column ``name`` as a float, ``None`` when empty or not finite.

        Raises
        ------
        ValueError
            ``name`` is not a score column.
        """
        if name not in SCORE_COLUMNS:
            raise ValueError(f"metric {name!r} is not a score column: allowed "
                             f"{', '.join(SCORE_COLUMNS)}")
        v = getattr(self, name)
        if v is None or isinstance(v, bool) or not math.isfinite(v):
            return None
        return float(v)


#: The score columns of a benchmark row, in order.
SCORE_COLUMNS = tuple(f.name for f in fields(RowScores) if f.name != "keys")


@dataclass(frozen=True)
class CaseCost:
    """What a whole case cost, added to each of its rows by ``fslab bench``: its wall time
    (s) and the peak resident memory of the process that ran it (MiB); None: not measured."""

    case_wall_s: float | None = None
    peak_rss_mb: float | None = None


#: The row keys that are not the case's own columns (``params``), in the order written.
_ROW_KEYS = ("case", "scene", "method", "estimator", "status", "error", "render_s", "recon_s",
             "piv_rms_px", "run_dir", *SCORE_COLUMNS, "traceback", "case_wall_s",
             "peak_rss_mb")


@dataclass(frozen=True)
class BenchRow:
    """One row of a benchmark: a case, a method and an estimator.

    Parameters
    ----------
    case, scene, method : str
    estimator : str
        ``"-"`` for FS-SS (one estimator) and for a method that failed as a whole.
    params : mapping
        The case's own columns (suite, kind, mode, the swept parameters, ...), as given.
    status : {"ok", "failed"}
    error : str
        Why it failed (one line).
    render_s : float or None
        Seconds spent rendering (0: reused); None: the render failed (not written).
    recon_s, piv_rms_px : float or None
        The reconstruction's seconds and its worst camera's interior PIV RMS error (px);
        written with ``scores``.
    run_dir : str or None
        The run directory (None: the render failed).
    scores : RowScores or None
        The estimator's score columns; None: the method failed before scoring (not
        written).
    traceback : str or None
        The last frames of a method that raised.
    cost : CaseCost or None
        Added by ``fslab bench`` (not by ``fslab sweep``).
    """

    case: str
    scene: str
    method: str
    estimator: str
    params: Mapping[str, Any] = field(default_factory=dict)
    status: str = "ok"
    error: str = ""
    render_s: float | None = None
    recon_s: float | None = None
    piv_rms_px: float | None = None
    run_dir: str | None = None
    scores: RowScores | None = None
    traceback: str | None = None
    cost: CaseCost | None = None

    @property
    def ok(self) -> bool:
        """The estimator ran and was scored."""
        return self.status == "ok"

    @property
    def method_key(self) -> str:
        """``fsss``, ``stereo/dz``, ``stereo/slope`` (or ``stereo`` for a failed stereo run)."""
        est = self.estimator or "-"
        return self.method if est == "-" else f"{self.method}/{est}"

    def value(self, name: str) -> float | None:
        """A score column or ``piv_rms_px``, ``render_s``, ``recon_s`` as a float (None:
        empty)."""
        if name in ("piv_rms_px", "render_s", "recon_s"):
            v = getattr(self, name)
            return None if v is None or not math.isfinite(v) else float(v)
        return None if self.scores is None else self.scores.value(name)

    def with_cost(self, cost: CaseCost) -> BenchRow:
        """This row with its case's cost."""
        return BenchRow(**{**{f.name: getattr(self, f.name) for f in fields(self)},
                           "cost": cost})

    @classmethod
    def from_json(cls, data: object) -> BenchRow:
        """Read a row :meth:`to_json` wrote (a key it does not know is one of ``params``).

        Raises
        ------
        ValueError
            Not a JSON object, or ``case`` or ``method`` missing (``scene`` is then ``""``,
            ``estimator`` ``"-"``).
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"row: expected a JSON object, got {type(data).__name__}")
        for k in ("case", "method"):
            if k not in data:
                raise ValueError(f"row: missing {k!r}")
        scored = any(k in data for k in SCORE_COLUMNS)
        costed = "case_wall_s" in data or "peak_rss_mb" in data
        return cls(
            case=str(data["case"]), scene=str(data.get("scene", "")),
            method=str(data["method"]), estimator=str(data.get("estimator") or "-"),
            params={str(k): v for k, v in data.items() if k not in _ROW_KEYS},
            status=str(data.get("status", "ok")), error=str(data.get("error", "")),
            render_s=data.get("render_s"), recon_s=data.get("recon_s"),
            piv_rms_px=data.get("piv_rms_px"), run_dir=data.get("run_dir"),
            scores=RowScores.from_json(data) if scored else None,
            traceback=data.get("traceback"),
            cost=CaseCost(data.get("case_wall_s"), data.get("peak_rss_mb")) if costed else None)

    def to_json(self) -> dict[str, Any]:
        """The row as ``results.json`` keeps it (NaN as ``None``)."""
        out: dict[str, Any] = {"case": self.case, "scene": self.scene, "method": self.method,
                               "estimator": self.estimator, **self.params,
                               "status": self.status, "error": self.error}
        if self.render_s is not None:
            out["render_s"] = self.render_s
        if self.scores is not None:
            out.update(recon_s=self.recon_s, piv_rms_px=self.piv_rms_px)
        if self.run_dir is not None:
            out["run_dir"] = self.run_dir
        if self.scores is not None:
            out.update(self.scores.to_json())
        if self.traceback is not None:
            out["traceback"] = self.traceback
        if self.cost is not None:
            out.update(case_wall_s=self.cost.case_wall_s, peak_rss_mb=self.cost.peak_rss_mb)
        return jsonable(out)


@dataclass(frozen=True)
class RenderStats:
    """A case's render, from its run's manifest (``results.json``'s ``cases[].stats.render``):
    images in all, rendered and taken from the image cache, seconds of the rendered ones
    (in all and per image), their camera rays and rays per second, the whole render's
    seconds and the sensor size (px)."""

    mode: str | None = None
    variant: str | None = None
    images: int | None = None
    images_rendered: int | None = None
    images_cached: int | None = None
    seconds_total: float | None = None
    s_per_image: float | None = None
    camera_rays: float | None = None
    rays_per_s: float | None = None
    run_total_s: float | None = None
    resolution_px: int | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> RenderStats:
        """Read the record :meth:`to_json` wrote (``{}``: a run whose manifest was unread)."""
        return keyed_from_json(cls, data, "stats.render")

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self)


@dataclass(frozen=True)
class CaseStats:
    """What running one case of ``fslab bench`` cost (``results.json``'s ``cases[].stats``).

    Parameters
    ----------
    wall_s : float or None
        End to end (None: its worker died).
    peak_rss_mb, rss_start_mb : float or None
        The resident memory of the process that ran it: its peak and at the start (MiB).
    pid : int or None
    warnings : tuple of str
        The Python warnings it raised, each once (at most 20).
    reused : bool
        Its run directory was reused (``--reuse``), ``reuse_note`` says why or why not.
    render : RenderStats
    """

    wall_s: float | None = None
    peak_rss_mb: float | None = None
    rss_start_mb: float | None = None
    pid: int | None = None
    warnings: tuple[str, ...] = ()
    reused: bool = False
    reuse_note: str = ""
    render: RenderStats = field(default_factory=RenderStats)
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @classmethod
    def from_json(cls, data: object) -> CaseStats:
        """Read the record :meth:`to_json` wrote."""
        return keyed_from_json(cls, data, "stats", {"warnings": _tuple,
                                                    "render": RenderStats.from_json})

    def to_json(self) -> dict[str, Any]:
        """The JSON object, keys as read."""
        return keyed_to_json(self, {"render": self.render.to_json()})
