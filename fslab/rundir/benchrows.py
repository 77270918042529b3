"""``fslab bench``'s ``results.json``: a row (a case, a method and an estimator: its scores,
times and status) and a case's stats, as typed records with one reader (``from_json``) and
one writer (``to_json``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from fslab.rundir.jsonio import jsonable
from fslab.rundir.keyed import KeyedRecord, as_tuple
from fslab.rundir.scores import Metrics

__all__ = ["SCORE_COLUMNS", "BenchRow", "CaseCost", "CaseStats", "RenderStats", "RowScores"]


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
class RenderStats(KeyedRecord):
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

    _json_where: ClassVar[str] = "stats.render"


@dataclass(frozen=True)
class CaseStats(KeyedRecord):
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

    _json_where: ClassVar[str] = "stats"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"warnings": as_tuple, "render": RenderStats.from_json}

    def _json_values(self) -> Mapping[str, Any]:
        return {"render": self.render.to_json()}
