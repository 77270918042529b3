"""Error budgets: which imperfection of a real setup moves a reconstruction, and by how much.

A budget takes a scene, a method and the table of plausible imperfections
(``benchmarks/budgets/magnitudes.toml``: each with the sweep assignments that apply
it, its plausible magnitude and its source) and runs two sweeps on the sweep engine
(:mod:`fslab.benchmarks.sweep`):

- one imperfection at a time (``sampling = "one_at_a_time"``): the baseline (none)
  and each imperfection at -1, -1/2, +1/2 and +1 times its plausible magnitude;
  per imperfection and error metric a straight-line fit gives the **sensitivity**
  (error per unit of imperfection), its **linearity** (the largest departure from
  the line, relative to the change at the plausible magnitude) and the
  **contribution** at the plausible magnitude;
- a **Monte Carlo** over all of them at once, each drawn uniformly from
  -plausible..+plausible (a tolerance band read as a uniform distribution): the
  expected distribution of each error.

:func:`run_budget` runs both and writes ``budget.md``, ``sensitivities.csv``,
``monte_carlo.csv``, ``budget.json`` and the figures (``tornado.png``,
``monte_carlo.png``; :mod:`fslab.benchmarks.report.budget_figures`).
"""

from __future__ import annotations

import csv
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fslab import __version__
from fslab.benchmarks.budget_records import MonteCarlo, Sensitivity
from fslab.benchmarks.sweep import Axis, SweepSpec, read_table, run_sweep
from fslab.resources import package_folder
from fslab.rundir.outfolder import prepare_output_folder
from fslab.tomlfile import read_toml

__all__ = ["METRICS", "SCALES", "Budget", "Imperfection", "MonteCarlo", "Sensitivity",
           "band_label", "baseline", "budget_specs", "load_imperfections", "monte_carlo",
           "run_budget", "sensitivities"]

#: The error metrics a budget follows (columns of the sweep table).
METRICS = ("mean_height_error_rel_pct", "mean_height_error_mm", "amplitude_error_rel_pct",
           "wavelength_error_rel_pct", "rms_error_mm", "max_abs_error_mm")
#: Sensor size per scale, the field of view kept: "quick" renders at 512 px (the
#: defaults follow the resolution), "thesis" at the scene's own (2048 px).
SCALES: dict[str, int | None] = {"quick": 512, "thesis": None}
#: One-at-a-time steps, in units of the plausible magnitude.
STEPS = (-1.0, -0.5, 0.5, 1.0)
#: The steps of an imperfection that has no sign (a noise's RMS): 0..plausible.
UNSIGNED_STEPS = (0.25, 0.5, 0.75, 1.0)
#: The estimator a budget follows by default: FS-SS's own, the thesis's dz for stereo.
DEFAULT_ESTIMATOR = {"fsss": "-", "stereo": "dz"}


def band_label(magnitude: str, unit: str, *, signed: bool = True) -> str:
    """A band of ``magnitude`` as a label: ``"±0.02 mm"``, or ``"0..0.02 px"`` without a
    sign; a ratio (unit ``"1"``) shows no unit."""
    shown = "" if unit in ("", "1") else f" {unit}"
    return f"{'±' if signed else '0..'}{magnitude}{shown}"


@dataclass(frozen=True)
class Imperfection:
    """One row of the magnitudes table.

    Parameters
    ----------
    name : str
        Identifier (a sweep axis and a column).
    description : str
    set : tuple of str
        Sweep assignments ``SECTION.FIELD=TEMPLATE`` with ``{v}`` the signed magnitude.
    unit : str
    plausible : float
        The plausible magnitude (> 0): the budget spans -plausible..+plausible.
    methods : tuple of str
        The methods it acts on.
    source : str
        Where the number comes from.
    signed : bool
        False for a magnitude without a sign (a noise's RMS): the budget spans
        0..plausible.
    reference_px : int, optional
        A magnitude in pixels (a blur, a noise) that scales with the sensor: the
        plausible value is for a sensor this many pixels across, and a budget takes
        it in proportion to its own (:meth:`at`).
    """

    name: str
    description: str
    set: tuple[str, ...]
    unit: str
    plausible: float
    methods: tuple[str, ...]
    source: str
    signed: bool = True
    reference_px: int | None = None

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"imperfection.name={self.name!r}: need an identifier")
        if not (isinstance(self.plausible, int | float) and self.plausible > 0):
            raise ValueError(f"imperfection {self.name}: plausible={self.plausible!r}: need > 0")
        bad = [m for m in self.methods if m not in ("fsss", "stereo")]
        if bad or not self.methods:
            raise ValueError(f"imperfection {self.name}: methods={list(self.methods)!r}: "
                             "allowed 'fsss', 'stereo'")
        if not self.source:
            raise ValueError(f"imperfection {self.name}: give its source")
        if not isinstance(self.signed, bool):
            raise ValueError(f"imperfection {self.name}: signed={self.signed!r}: need true or "
                             "false")
        if self.reference_px is not None and not (isinstance(self.reference_px, int)
                                                  and self.reference_px >= 8):
            raise ValueError(f"imperfection {self.name}: reference_px={self.reference_px!r}: "
                             "need a sensor size in px (>= 8)")

    def at(self, resolution_px: int) -> Imperfection:
        """This imperfection on a sensor ``resolution_px`` across (itself if it does not
        scale with the sensor)."""
        if self.reference_px is None or resolution_px == self.reference_px:
            return self
        return replace(self, plausible=self.plausible * (resolution_px / self.reference_px),
                       reference_px=resolution_px)

    @property
    def band(self) -> str:
        """The band as a label: ``"±0.02 mm"``, or ``"0..0.02 px"`` without a sign."""
        return band_label(f"{self.plausible:g}", self.unit, signed=self.signed)

    @property
    def steps(self) -> tuple[float, ...]:
        """The one-at-a-time magnitudes."""
        return tuple(float(k * self.plausible)
                     for k in (STEPS if self.signed else UNSIGNED_STEPS))


def load_imperfections(path: str | Path | None = None) -> tuple[Imperfection, ...]:
    """The magnitudes table (default the shipped ``benchmarks/budgets/magnitudes.toml``).

    Raises
    ------
    ValueError
        One line naming the entry and the field.
    """
    p = Path(path) if path is not None else package_folder(
        "fslab.benchmarks", "budgets") / "magnitudes.toml"
    data = read_toml(p, "magnitudes table")
    fields = {"name", "description", "set", "unit", "plausible", "methods", "source", "signed",
              "reference_px"}
    out = []
    for i, raw in enumerate(data.get("imperfection", [])):
        unknown = sorted(set(raw) - fields)
        if unknown:
            raise ValueError(f"{p}: imperfection[{i}].{unknown[0]}: unknown field; allowed: "
                             + ", ".join(sorted(fields)))
        try:
            out.append(Imperfection(
                name=str(raw["name"]), description=str(raw.get("description", "")),
                set=tuple(raw["set"]), unit=str(raw.get("unit", "")),
                plausible=float(raw["plausible"]), methods=tuple(raw["methods"]),
                source=str(raw.get("source", "")), signed=raw.get("signed", True),
                reference_px=raw.get("reference_px")))
        except KeyError as exc:
            raise ValueError(f"{p}: imperfection[{i}]: missing {exc.args[0]!r}") from None
    names = [i.name for i in out]
    if len(set(names)) != len(names):
        raise ValueError(f"{p}: imperfection names must be unique")
    return tuple(out)


def budget_specs(scene: str, method: str, imperfections: Sequence[Imperfection], *,
                 scale: str = "quick", n_mc: int = 24, seed: int = 0,
                 overrides: Sequence[str] = (), resolution_px: int | None = None,
                 estimator: str = "dz") -> tuple[SweepSpec, SweepSpec]:
    """The one-at-a-time sweep and the Monte Carlo sweep of a budget.

    Both calibrate from the target images (pinhole), as a lab does, so that the
    target's imperfections act, and run the stereo ``estimator`` followed only.
    ``resolution_px`` replaces the scale's sensor size.
    """
    if scale not in SCALES:
        raise ValueError(f"--scale {scale!r}: allowed {', '.join(SCALES)}")
    if method not in ("fsss", "stereo"):
        raise ValueError(f"--method {method!r}: allowed fsss, stereo")
    used = [i for i in imperfections if method in i.methods]
    if not used:
        raise ValueError(f"no imperfection of the table acts on {method}")
    base = {"methods": (method,), "overrides": tuple(overrides),
            "resolution_px": SCALES[scale] if resolution_px is None else resolution_px,
            "fsss": (("calibration", "pinhole"),),
            "stereo": (("calibration", "pinhole"), ("estimator", estimator))}
    stem = f"budget-{Path(scene).stem}-{method}"
    oat = SweepSpec(name=f"{stem}-oat", scene=scene, sampling="one_at_a_time",
                    axes=tuple(Axis(name=i.name, set=i.set,
                                    values=i.steps,
                                    baseline=0.0) for i in used),
                    **base)  # type: ignore[arg-type]
    mc = SweepSpec(name=f"{stem}-mc", scene=scene, sampling="random", n_cases=n_mc, seed=seed,
                   axes=tuple(Axis(name=i.name, set=i.set,
                                   low=-i.plausible if i.signed else 0.0, high=i.plausible)
                              for i in used),
                   **base)  # type: ignore[arg-type]
    return oat, mc


def _rows_of(rows: Sequence[Mapping[str, Any]], method: str, estimator: str, *,
             ok: bool = True) -> list[Mapping[str, Any]]:
    """The rows of ``method``'s ``estimator`` (with ``ok``, only those that did not fail)."""
    return [r for r in rows if r.get("method") == method and str(r.get("estimator")) ==
            estimator and (not ok or r.get("status") == "ok")]


def _value(row: Mapping[str, Any], metric: str) -> float | None:
    """A row's finite value of ``metric`` (None when missing or not finite)."""
    v = row.get(metric)
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else None


def _axes(rows: Sequence[Mapping[str, Any]], imperfections: Sequence[Imperfection]
          ) -> list[str]:
    """The imperfections that are columns of the sweep's rows."""
    return [i.name for i in imperfections if i.name in (rows[0] if rows else {})]


def _at_zero(row: Mapping[str, Any], names: Sequence[str]) -> bool:
    """Whether every imperfection ``names`` is off in ``row``."""
    return all(float(row[n]) == 0.0 for n in names)


def sensitivities(rows: Sequence[Mapping[str, Any]], imperfections: Sequence[Imperfection],
                  method: str, estimator: str) -> list[Sensitivity]:
    """Sensitivities from the one-at-a-time sweep's table."""
    mine = _rows_of(rows, method, estimator)
    names = _axes(mine, imperfections)
    out = []
    for imp in imperfections:
        if imp.name not in names:
            continue
        pts = [r for r in mine if _at_zero(r, [n for n in names if n != imp.name])]
        for metric in METRICS:
            xy = sorted((float(r[imp.name]), v) for r in pts
                        if (v := _value(r, metric)) is not None)
            if len(xy) < 2:
                continue
            x, y = np.array([p[0] for p in xy]), np.array([p[1] for p in xy])
            slope, offset = np.polyfit(x, y, 1)
            change = float(slope * imp.plausible)
            dev = float(np.max(np.abs(y - (offset + slope * x))))
            nil = abs(change) < 1e-9  # no effect: a linearity would be noise over zero
            base = float(y[np.argmin(np.abs(x))])
            out.append(Sensitivity(imp.name, metric, float(slope), change,
                                   math.nan if nil else dev / abs(change),
                                   tuple(float(v) for v in x), tuple(float(v) for v in y),
                                   at_minus=float(y[0]) - base if imp.signed else math.nan,
                                   at_plus=float(y[-1]) - base))
    return out


def baseline(rows: Sequence[Mapping[str, Any]], imperfections: Sequence[Imperfection],
             method: str, estimator: str) -> dict[str, float]:
    """Each metric without any imperfection: the one-at-a-time sweep's baseline case."""
    mine = _rows_of(rows, method, estimator)
    names = _axes(mine, imperfections)
    base = next((r for r in mine if _at_zero(r, names)), None)
    if base is None:
        return {}
    return {m: v for m in METRICS if (v := _value(base, m)) is not None}


def monte_carlo(rows: Sequence[Mapping[str, Any]], method: str, estimator: str
                ) -> list[MonteCarlo]:
    """Each metric's distribution over the Monte Carlo sweep's table."""
    mine = _rows_of(rows, method, estimator)
    out = []
    for metric in METRICS:
        v = np.array([x for r in mine if (x := _value(r, metric)) is not None])
        if v.size == 0:
            continue
        p05, p50, p95 = (float(q) for q in np.percentile(v, [5, 50, 95]))
        out.append(MonteCarlo(metric, int(v.size), float(v.mean()),
                              float(v.std(ddof=1)) if v.size > 1 else math.nan, p05, p50, p95,
                              tuple(float(x) for x in v)))
    return out


@dataclass(frozen=True)
class Budget:
    """A budget's results (what ``budget.json`` holds)."""

    scene: str
    method: str
    estimator: str
    scale: str
    imperfections: tuple[Imperfection, ...]
    sensitivities: tuple[Sensitivity, ...]
    monte_carlo: tuple[MonteCarlo, ...]
    measured: Mapping[str, float]
    failed_cases: int
    resolution_px: int | None = None
    overrides: tuple[str, ...] = ()
    baseline: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self), default=float))


def _fmt(v: float, unit: str = "") -> str:
    return "–" if not math.isfinite(v) else f"{v:+.4g}{unit}"


def _markdown(b: Budget) -> str:
    units = {i.name: i.unit for i in b.imperfections}
    bands = {i.name: i.band for i in b.imperfections}
    est = "" if b.estimator == "-" else f", estimator {b.estimator}"
    setup = "".join(f", `--set {o}`" for o in b.overrides)
    size = "" if b.resolution_px is None else f"{b.resolution_px} px"
    base = ", ".join(f"{m} {_fmt(v)}" for m, v in b.baseline.items())
    lines = [f"# Error budget: {b.scene}, {b.method}{est} ({b.scale} scale)", "",
             f"Sensor {size or 'of the scene'}{setup}. Without any imperfection (the "
             f"method's own error at this size): {base or 'none'}.", "",
             "Each imperfection alone at -1, -1/2, +1/2, +1 times its plausible magnitude "
             "(the baseline has none); the change of each error from the baseline at the "
             "band's two ends, the sensitivity per unit of the straight line through the "
             "points and its linearity (largest departure from the line over the change "
             "it gives at the plausible magnitude; large: the error grows both ways, as an "
             "RMS does). Sources: `benchmarks/budgets/magnitudes.toml`.", "",
             "| imperfection | plausible | metric | change at -plausible / +plausible | "
             "per unit | linearity |", "|---|---|---|---|---|---|"]
    ranked = sorted(b.sensitivities, key=lambda s: (s.metric, -s.largest_change))
    for s in ranked:
        lines.append(f"| {s.imperfection} | {bands[s.imperfection]}"
                     f" | {s.metric} | {_fmt(s.at_minus)} / {_fmt(s.at_plus)} | "
                     f"{_fmt(s.per_unit)} per "
                     f"{units[s.imperfection]} | "
                     f"{'–' if not math.isfinite(s.linearity) else f'{s.linearity:.2f}'} |")
    lines += ["", f"Monte Carlo: every imperfection at once, each uniform over its band "
              f"({b.monte_carlo[0].n if b.monte_carlo else 0} cases):", "",
              "| metric | mean | std | 5 % | median | 95 % | measured | cases reaching it |",
              "|---|---|---|---|---|---|---|---|"]
    for m in b.monte_carlo:
        meas = b.measured.get(m.metric)
        reach = "" if meas is None else f"{m.n_reaching(meas)} of {m.n}"
        lines.append(f"| {m.metric} | {_fmt(m.mean)} | {m.std:.4g} | {_fmt(m.p05)} | "
                     f"{_fmt(m.p50)} | {_fmt(m.p95)} | {'' if meas is None else _fmt(meas)} | "
                     f"{reach} |")
    if b.measured:
        lines += ["", "A case reaches a measured error when its error is at least as large "
                  "in magnitude (a source seldom gives the sign)."]
    if b.failed_cases:
        lines += ["", f"{b.failed_cases} case rows failed and are left out (see the sweeps' "
                  "results.csv)."]
    return "\n".join(lines) + "\n"


def _write(b: Budget, out: Path) -> list[Path]:
    from fslab.benchmarks.report.budget_figures import plot_monte_carlo, plot_tornado

    paths = [out / "budget.md", out / "budget.json", out / "sensitivities.csv",
             out / "monte_carlo.csv"]
    paths[0].write_text(_markdown(b))
    paths[1].write_text(json.dumps(b.to_dict(), indent=1) + "\n")
    with paths[2].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["imperfection", "metric", "per_unit", "at_plausible", "linearity",
                    "at_minus", "at_plus"])
        for s in b.sensitivities:
            w.writerow([s.imperfection, s.metric, f"{s.per_unit:.6g}", f"{s.at_plausible:.6g}",
                        f"{s.linearity:.4g}", f"{s.at_minus:.6g}", f"{s.at_plus:.6g}"])
    with paths[3].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["metric", "n", "mean", "std", "p05", "p50", "p95"])
        for m in b.monte_carlo:
            w.writerow([m.metric, m.n, *(f"{v:.6g}" for v in (m.mean, m.std, m.p05, m.p50,
                                                              m.p95))])
    title = f"{b.scene}, {b.method}" + ("" if b.estimator == "-" else f" ({b.estimator})")
    bands = {i.name: i.band for i in b.imperfections}
    paths.append(plot_tornado(b.sensitivities, bands, out / "tornado.png", title=title))
    paths.append(plot_monte_carlo(b.monte_carlo, b.measured, out / "monte_carlo.png",
                                  title=title))
    return paths


def _scene_resolution(scene_path: str, overrides: Sequence[str]) -> int:
    """The sensor size of a scene as given (px)."""
    from fslab.render.scene import load_scene

    return load_scene(scene_path, overrides=overrides).cameras.resolution_px


def run_budget(scene: str, method: str, out: str | Path, *, estimator: str | None = None,
               scale: str = "quick", n_mc: int = 24, seed: int = 0, workers: int = 2,
               names: Sequence[str] | None = None, measured: Mapping[str, float] | None = None,
               overrides: Sequence[str] = (), table: str | Path | None = None,
               resolution_px: int | None = None, progress: bool = True,
               keep_runs: bool = False, overwrite: bool = False) -> tuple[Budget, list[Path]]:
    """Run a budget (both sweeps, resumable: failed cases are tried again) and write its
    results into ``out``.

    Parameters
    ----------
    scene : str
        A scene file or the name of a shipped one.
    method : {"fsss", "stereo"}
    out : str or Path
        Output folder: the sweeps in ``oat/`` and ``mc/``, the budget's files at the top.
    estimator : str, optional
        Stereo: ``dz`` (default), ``slope`` or ``exact``.
    scale : {"quick", "thesis"}
    n_mc : int
        Monte Carlo cases.
    seed : int
        Monte Carlo seed.
    workers : int
        Local Dask workers.
    names : sequence of str, optional
        The imperfections to include (default every one that acts on the method).
    measured : mapping of str to float, optional
        Measured errors to mark on the Monte Carlo figure, by metric.
    overrides : sequence of str
        Extra scene overrides (``SECTION.FIELD=VALUE``), after the scale's.
    table : str or Path, optional
        Another magnitudes table.
    resolution_px : int, optional
        Sensor size instead of the scale's (the field of view kept).
    keep_runs : bool
        Keep every case's run directory under ``oat/runs`` and ``mc/runs`` (2.3 GB for a
        quick stereo budget); by default each is dropped once its rows are recorded.
    overwrite : bool
        Start an earlier budget in ``out`` over (only its own files are removed); without
        it, an earlier budget's folder is resumed, and a folder with anything else is refused.

    Returns
    -------
    (Budget, list of Path)
    """
    from fslab.scenes import resolve_scene

    est = estimator or DEFAULT_ESTIMATOR.get(method, "-")
    if method == "fsss" and est not in ("-", "fsss"):
        raise ValueError(f"--estimator {est!r}: FS-SS has one estimator")
    if method == "stereo" and est not in ("dz", "slope", "exact"):
        raise ValueError(f"--estimator {est!r}: allowed dz, slope, exact")
    est = "-" if method == "fsss" else est
    imps = load_imperfections(table)
    if names:
        unknown = [n for n in names if n not in {i.name for i in imps}]
        if unknown:
            raise ValueError(f"--imperfections: {unknown[0]!r} is not in the table; allowed: "
                             + ", ".join(i.name for i in imps))
        imps = tuple(i for i in imps if i.name in names)
    scene_path = str(resolve_scene(scene))
    size = (resolution_px if resolution_px is not None else
            SCALES[scale] or _scene_resolution(scene_path, overrides))
    imps = tuple(i.at(size) for i in imps)
    oat, mc = budget_specs(scene_path, method, imps, scale=scale, n_mc=n_mc, seed=seed,
                           overrides=overrides, resolution_px=resolution_px,
                           estimator=est if method == "stereo" else "dz")
    folder = Path(out)
    # new, empty or an earlier budget's (which this one resumes); anything else is refused
    removed = prepare_output_folder(folder, "budget", overwrite=overwrite,
                                    fslab_version=__version__)
    if removed and progress:
        print(f"budget: --overwrite: removed {', '.join(p.name for p in removed)} from "
              f"{folder}", file=sys.stderr)
    # a budget run again retries its failed cases (a full disk, a killed worker)
    run_sweep(oat, folder / "oat", workers=workers, progress=progress, retry_failed=True,
              keep_runs=keep_runs)
    run_sweep(mc, folder / "mc", workers=workers, progress=progress, retry_failed=True,
              keep_runs=keep_runs)
    oat_rows, mc_rows = read_table(folder / "oat"), read_table(folder / "mc")
    mine = _rows_of(oat_rows, method, est, ok=False)
    if not any(r.get("status") == "ok" for r in mine):
        first = next((str(r.get("error")) for r in mine if r.get("error")), "no rows")
        raise ValueError(f"every case of the budget failed ({folder / 'oat' / 'results.csv'}): "
                         f"{first}")
    used = tuple(i for i in imps if method in i.methods)
    # a case that failed as a whole has one row per method, without an estimator
    failed = sum(r.get("status") != "ok" for r in [*oat_rows, *mc_rows]
                 if r.get("method") == method and str(r.get("estimator")) in (est, "-"))
    budget = Budget(scene=Path(scene).stem, method=method, estimator=est, scale=scale,
                    imperfections=used,
                    sensitivities=tuple(sensitivities(oat_rows, used, method, est)),
                    monte_carlo=tuple(monte_carlo(mc_rows, method, est)),
                    measured=dict(measured or {}), failed_cases=failed,
                    resolution_px=size, overrides=tuple(overrides),
                    baseline=baseline(oat_rows, used, method, est))
    return budget, _write(budget, folder)
