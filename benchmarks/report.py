"""The benchmark report: tables, figures, thresholds, from one :class:`SuiteResult`.

:func:`write_report` writes, into the suite's output folder,

``report.md``
    Header (command, machine, versions), the thesis's numbers beside ours, a
    results table per case and method, the failures with their reasons, the
    regression check, the performance section and the figures (linked from
    ``figures/``).
``report.html``
    The same, self-contained: the figures embedded as base64 PNG, no external
    file, script or style sheet.
``results.json``
    Everything: cases, rows, per-case timings and memory, performance,
    machine, check.
``results.csv``
    One row per case, method and estimator (:data:`CSV_COLUMNS`).
``figures/<case>/*.png``
    The reconstruction's figures (sections X0 and Y0 and the mean profiles
    against the exact profile, height and error maps, dx / dy / dz pseudo
    vector contours) copied from the runs, plus a 3-D and contour map of each
    reconstructed height and, where FS-SS and Stereo-PIV-SS ran on the same
    case, the FS-SS height beside dz, dx and dy as the thesis's fig. 5.16.

The thresholds of ``fslab bench --check`` live in a versioned TOML file
(``benchmarks/thresholds.toml``); :func:`load_thresholds` reads it and
:func:`check` lists each case and metric that is worse.
"""

from __future__ import annotations

import base64
import csv
import html
import io
import json
import math
import shutil
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from fslab.benchmarks.cases import METRIC_KEYS
from fslab.benchmarks.suite import BenchCase, SuiteResult, method_key
from fslab.tomlfile import read_toml

__all__ = [
    "CSV_COLUMNS",
    "CheckResult",
    "Limit",
    "Thresholds",
    "Violation",
    "check",
    "load_thresholds",
    "write_report",
]

#: Columns of ``results.csv``.
CSV_COLUMNS: tuple[str, ...] = (
    "case", "kind", "mode", "angle_deg", "method", "estimator", "status", "error",
    *METRIC_KEYS, "piv_rms_px", "render_s", "recon_s", "case_wall_s", "peak_rss_mb", "thesis",
    "run_dir",
)

#: Metrics a threshold may name.
CHECKABLE: tuple[str, ...] = (*METRIC_KEYS, "piv_rms_px")
_METHOD_KEYS = ("fsss", "stereo", "stereo/dz", "stereo/slope")
_THRESHOLDS_VERSION = 1


# --------------------------------------------------------------------------- thresholds

@dataclass(frozen=True)
class Limit:
    """An allowed range of one metric.

    Parameters
    ----------
    max_abs : float, optional
        The metric's magnitude must not exceed this (signed errors count by
        their size).
    min : float, optional
        The metric must be at least this (e.g. ``correlation_sign = 1``).
    """

    max_abs: float | None = None
    min: float | None = None

    def __post_init__(self) -> None:
        if self.max_abs is None and self.min is None:
            raise ValueError("Limit: need max_abs or min")
        if self.max_abs is not None and not self.max_abs >= 0:
            raise ValueError(f"Limit.max_abs={self.max_abs!r}: need >= 0")

    def ok(self, value: float) -> bool:
        """Whether ``value`` is within the limit."""
        if self.max_abs is not None and abs(value) > self.max_abs:
            return False
        return not (self.min is not None and value < self.min)

    def describe(self) -> str:
        """``|x| <= 0.5``, ``>= 1`` or both."""
        parts = []
        if self.max_abs is not None:
            parts.append(f"|x| <= {self.max_abs:g}")
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        return " and ".join(parts)


@dataclass(frozen=True)
class Thresholds:
    """The thresholds of one suite, from a versioned TOML file.

    Parameters
    ----------
    path : str
        The file.
    version : int
        Its ``version``.
    suite : str
    resolution_px : int or None
        The sensor size the limits were set at (a note if the run differs).
    limits : dict
        ``(case, method key, metric) -> Limit``; method keys ``fsss``,
        ``stereo/dz``, ``stereo/slope``.
    known_failures : dict
        ``(case, method) -> reason``: a failure of that method is expected
        (``known_failure = "..."`` in ``[SUITE.CASE.fsss]`` or
        ``[SUITE.CASE.stereo]``); ``--check`` reports it without failing.
    """

    path: str
    version: int
    suite: str
    resolution_px: int | None
    limits: dict[tuple[str, str, str], Limit]
    known_failures: dict[tuple[str, str], str] = field(default_factory=dict)


def _limit(value: Any, where: str) -> Limit:
    if isinstance(value, bool) or not isinstance(value, int | float | dict):
        raise ValueError(f"{where} = {value!r}: expected a number (max |x|) or "
                         "{ max = X } / { min = X }")
    if isinstance(value, dict):
        bad = set(value) - {"max", "min"}
        if bad:
            raise ValueError(f"{where}: unknown keys {sorted(bad)}; allowed max, min")
        nums = [v for v in value.values() if isinstance(v, bool) or
                not isinstance(v, int | float)]
        if nums:
            raise ValueError(f"{where} = {value!r}: max and min must be numbers")
        mx, mn = value.get("max"), value.get("min")
        try:
            return Limit(max_abs=None if mx is None else float(mx),
                         min=None if mn is None else float(mn))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    try:
        return Limit(max_abs=float(value))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def _shown_path(path: str | Path) -> str:
    """``path`` relative to the working directory when inside it (reports are shared)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


def load_thresholds(path: str | Path, suite: str, *,
                    cases: Sequence[str] | None = None) -> Thresholds:
    """Read a suite's thresholds.

    Parameters
    ----------
    path : str or Path
        TOML file: ``version = 1``, then ``[SUITE.CASE."METHOD"]`` tables
        (METHOD ``fsss``, ``stereo/dz``, ``stereo/slope``) of ``metric = X``
        (``|metric| <= X``) or ``metric = { min = X }``, or
        ``known_failure = "reason"`` in ``[SUITE.CASE.fsss]`` /
        ``[SUITE.CASE.stereo]``; an optional ``resolution_px`` in ``[SUITE]``.
    suite : str
        Which suite's section to read.
    cases : sequence of str, optional
        The suite's case names: a thresholds table for any other case is an
        error (a renamed case would otherwise go unchecked).

    Returns
    -------
    Thresholds

    Raises
    ------
    ValueError
        Missing or invalid file, unknown version, case, method or metric.
    """
    p = Path(path)
    data = read_toml(p, "thresholds file")
    version = data.get("version")
    if version != _THRESHOLDS_VERSION:
        raise ValueError(f"thresholds file {str(p)!r}: version = {version!r}; this fslab reads "
                         f"version {_THRESHOLDS_VERSION}")
    section = data.get(suite, {})
    if not isinstance(section, dict):
        raise ValueError(f"thresholds file {str(p)!r}: [{suite}] is not a table")
    res = section.get("resolution_px")
    limits: dict[tuple[str, str, str], Limit] = {}
    known_failures: dict[tuple[str, str], str] = {}
    known = set(cases) if cases is not None else None
    for case, methods in section.items():
        if case in ("resolution_px", "note"):
            continue
        where = f"{p.name}: [{suite}.{case}]"
        if not isinstance(methods, dict):
            raise ValueError(f"{where}: expected a table of methods")
        if known is not None and case not in known:
            raise ValueError(f"{where}: no case {case!r} in suite {suite}")
        for mkey, metrics in methods.items():
            w = f'{p.name}: [{suite}.{case}."{mkey}"]'
            if mkey not in _METHOD_KEYS:
                raise ValueError(f"{w}: method must be one of {', '.join(_METHOD_KEYS)}")
            if not isinstance(metrics, dict):
                raise ValueError(f"{w}: expected a table of metrics")
            for metric, value in metrics.items():
                if metric == "known_failure" and mkey in ("fsss", "stereo"):
                    if not isinstance(value, str) or not value.strip():
                        raise ValueError(f"{w} known_failure: expected the reason as a string")
                    known_failures[(case, mkey)] = value.strip()
                    continue
                if mkey == "stereo":
                    raise ValueError(f'{w} {metric}: [..."stereo"] holds only known_failure; '
                                     'put metrics under "stereo/dz" or "stereo/slope"')
                if metric not in CHECKABLE:
                    raise ValueError(f"{w} {metric}: unknown metric; allowed "
                                     f"{', '.join(CHECKABLE)}")
                limits[(case, mkey, metric)] = _limit(value, f"{w} {metric}")
    return Thresholds(path=str(p), version=int(version), suite=suite,
                      resolution_px=int(res) if isinstance(res, int) else None, limits=limits,
                      known_failures=known_failures)


@dataclass(frozen=True)
class Violation:
    """One case and metric worse than its threshold (or a failed case).

    Parameters
    ----------
    case, method, metric : str
        ``metric`` is ``status`` for a failed case or method.
    value : float or None
    limit : str
        The limit, as text.
    reason : str
        One line.
    """

    case: str
    method: str
    metric: str
    value: float | None
    limit: str
    reason: str

    def line(self) -> str:
        """One line for the terminal."""
        return f"{self.case} {self.method} {self.metric}: {self.reason}"


@dataclass(frozen=True)
class CheckResult:
    """What ``--check`` found.

    Parameters
    ----------
    thresholds : Thresholds
    violations : tuple of Violation
    n_checked : int
        Thresholds that applied to this run.
    note : str
        E.g. that the run's resolution differs from the thresholds'.
    known : tuple of str
        Expected failures that happened (``known_failure``), and known
        failures that now pass (to be removed from the file), one line each.
    """

    thresholds: Thresholds
    violations: tuple[Violation, ...]
    n_checked: int
    note: str = ""
    known: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        """No violation."""
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        t = self.thresholds
        return {"thresholds": t.path, "version": t.version, "suite": t.suite,
                "thresholds_resolution_px": t.resolution_px, "n_checked": self.n_checked,
                "passed": self.passed, "note": self.note, "known": list(self.known),
                "violations": [asdict(v) for v in self.violations]}


def _finite(v: Any) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def check(rows: Sequence[Mapping[str, Any]], thresholds: Thresholds, *,
          resolution_px: int | None = None) -> CheckResult:
    """Compare a run's rows with the thresholds.

    Every failed case or method is a violation (metric ``status``) unless the
    file names it a ``known_failure``; every threshold of a case that ran is
    checked; thresholds of cases that did not run (``--only``) are skipped.

    Parameters
    ----------
    rows : sequence of dict
        :attr:`SuiteResult.rows`.
    thresholds : Thresholds
    resolution_px : int, optional
        The run's ``--resolution`` (for the note).

    Returns
    -------
    CheckResult
    """
    out: list[Violation] = []
    known: list[str] = []
    failed: set[tuple[str, str]] = set()
    by_key: dict[tuple[str, str], Mapping[str, Any]] = {}
    ran = {str(r["case"]) for r in rows}
    for r in rows:
        cm = (str(r["case"]), str(r["method"]))
        if r.get("status") != "ok":
            if cm in failed:
                continue
            failed.add(cm)
            reason = f"failed: {r.get('error') or 'no reason given'}"
            if cm in thresholds.known_failures:
                known.append(f"{cm[0]} {cm[1]}: known failure ({thresholds.known_failures[cm]})"
                             f", {reason}")
            else:
                out.append(Violation(cm[0], method_key(r), "status", None, "ok", reason))
        else:
            by_key[(cm[0], method_key(r))] = r
    for (case, method), why in sorted(thresholds.known_failures.items()):
        if case in ran and (case, method) not in failed:
            known.append(f"{case} {method}: listed as known failure ({why}) but passed now; "
                         "remove known_failure and set thresholds")
    n = 0
    for (case, mkey, metric), lim in sorted(thresholds.limits.items()):
        if case not in ran or (case, mkey.split("/")[0]) in failed:
            continue
        n += 1
        row = by_key.get((case, mkey))
        if row is None:
            out.append(Violation(case, mkey, metric, None, lim.describe(),
                                 "no result for this method"))
            continue
        v = row.get(metric)
        if not _finite(v):
            out.append(Violation(case, mkey, metric, None, lim.describe(),
                                 f"no value (threshold {lim.describe()})"))
            continue
        x = float(v)
        if not lim.ok(x):
            out.append(Violation(case, mkey, metric, x, lim.describe(),
                                 f"{x:.6g} is worse than the threshold {lim.describe()}"))
    note = ""
    if thresholds.resolution_px and resolution_px and resolution_px != thresholds.resolution_px:
        note = (f"thresholds were set at {thresholds.resolution_px} px; this run is at "
                f"{resolution_px} px")
    return CheckResult(thresholds=thresholds, violations=tuple(out), n_checked=n, note=note,
                       known=tuple(known))


# --------------------------------------------------------------------------- formatting

def _f(v: Any, fmt: str = ".4g") -> str:
    if not _finite(v):
        return "–"
    return format(float(v), fmt)


def _err(row: Mapping[str, Any], stem: str) -> str:
    a, r = row.get(f"{stem}_error_mm"), row.get(f"{stem}_error_rel_pct")
    if not _finite(a):
        return "–"
    return f"{_f(a, '+.4f')} ({_f(r, '+.2f')} %)"


def _thesis_for(case: BenchCase | None, method: str) -> list[Any]:
    return [] if case is None else [t for t in case.thesis if t.method == method]


def _thesis_text(case: BenchCase | None, method: str) -> str:
    return "; ".join(t.text for t in _thesis_for(case, method))


def _verdict(metric: str, ours: Any, thesis: float) -> str:
    if not _finite(ours):
        return "no value"
    if metric == "correlation_sign":
        return "same as thesis" if float(ours) == thesis else "differs from thesis"
    return "better than thesis" if abs(float(ours)) <= thesis else "worse than thesis"


def _table(head: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    def esc(c: str) -> str:
        return c.replace("|", "\\|").replace("\n", " ")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in body]
    return lines


@dataclass(frozen=True)
class _Tables:
    thesis: tuple[tuple[str, ...], ...]
    results: tuple[tuple[str, ...], ...]
    failures: tuple[tuple[str, ...], ...]
    render: tuple[tuple[str, ...], ...]
    piv: tuple[tuple[str, ...], ...]


_THESIS_HEAD = ("case", "method", "thesis (real images)", "source", "metric", "ours", "verdict")
_RESULTS_HEAD = ("case", "method", "mode", "status", "mean-height err mm (%)",
                 "amplitude err mm (%)", "wavelength err mm (%)", "RMS mm", "max mm",
                 "correlation (sign)", "PIV RMS px", "thesis")
_FAIL_HEAD = ("case", "method", "reason")
_RENDER_HEAD = ("case", "mode", "images", "s / image", "Mrays / s", "render s", "recon s",
                "end to end s", "peak RSS MiB", "run")
_PIV_HEAD = ("case", "pair", "crop px", "windows px", "engine", "vectors", "s", "vectors / s",
             "RMS px", "fslab / OpenPIV speed", "RMS ratio")


def _tables(result: SuiteResult) -> _Tables:
    cases = {c.name: c for c in result.cases}
    thesis: list[tuple[str, ...]] = []
    results: list[tuple[str, ...]] = []
    failures: list[tuple[str, ...]] = []
    for r in result.rows:
        case = cases.get(str(r["case"]))
        mk = method_key(r)
        if r.get("status") == "ok":
            corr = f"{_f(r.get('correlation'), '+.3f')} ({_f(r.get('correlation_sign'), '+.0f')})"
            results.append((str(r["case"]), mk, str(r.get("mode", "")), "ok",
                            _err(r, "mean_height"), _err(r, "amplitude"), _err(r, "wavelength"),
                            _f(r.get("rms_error_mm"), ".4f"), _f(r.get("max_abs_error_mm"), ".4f"),
                            corr, _f(r.get("piv_rms_px"), ".3f"),
                            _thesis_text(case, str(r["method"]))))
        else:
            results.append((str(r["case"]), mk, str(r.get("mode", "")), "**FAILED**",
                            *("–",) * 7, _thesis_text(case, str(r["method"]))))
            failures.append((str(r["case"]), mk, str(r.get("error", ""))))
        for t in _thesis_for(case, str(r["method"])):
            if r.get("status") != "ok":
                ours, verdict = "failed", "–"
            elif t.metric is None:
                ours = ", ".join(
                    f"{label} {_f(r.get(key), fmt)}{unit}" for label, key, fmt, unit in (
                        ("amplitude", "amplitude_error_rel_pct", "+.2f", " %"),
                        ("wavelength", "wavelength_error_rel_pct", "+.2f", " %"),
                        ("RMS", "rms_error_mm", ".4f", " mm"),
                        ("correlation", "correlation", "+.3f", ""))
                    if _finite(r.get(key)))
                verdict = "see figures"
            else:
                ours = _f(r.get(t.metric), "+.4g")
                verdict = _verdict(t.metric, r.get(t.metric), float(t.value or 0.0))
            thesis.append((str(r["case"]), mk, t.text, t.source, t.metric or "–", ours, verdict))
    render: list[tuple[str, ...]] = []
    for c in result.cases:
        st = result.case_stats.get(c.name, {})
        rs = st.get("render", {}) or {}
        rows = [r for r in result.rows if r["case"] == c.name]
        rec = max((float(r["recon_s"]) for r in rows if _finite(r.get("recon_s"))), default=None)
        ren = next((r.get("render_s") for r in rows if _finite(r.get("render_s"))), None)
        mrays = None if not _finite(rs.get("rays_per_s")) else float(rs["rays_per_s"]) / 1e6
        render.append((c.name, str(c.spec.params.get("mode", "")), str(rs.get("images", "–")),
                       _f(rs.get("s_per_image"), ".3f"), _f(mrays, ".2f"),
                       _f(ren, ".1f"), _f(rec, ".1f"), _f(st.get("wall_s"), ".1f"),
                       _f(st.get("peak_rss_mb"), ".0f"),
                       "reused" if st.get("reused") else "rendered"))
    piv: list[tuple[str, ...]] = []
    for p in result.performance.get("piv_vs_openpiv", []):
        if "error" in p:
            piv.append((str(p.get("case")), str(p.get("camera", "")), "–", "–",
                        f"error: {p['error']}", *("–",) * 6))
            continue
        for engine in ("fslab", "openpiv"):
            e = p.get(engine, {})
            if "error" in e:
                piv.append((str(p["case"]), f"{p['camera']}: {p['pair']}", str(p["crop_px"]),
                            "/".join(map(str, p["windows_px"])), engine, f"error: {e['error']}",
                            *("–",) * 5))
                continue
            piv.append((str(p["case"]), f"{p['camera']}: {p['pair']}", str(p["crop_px"]),
                        "/".join(map(str, p["windows_px"])), engine, str(e.get("n_vectors")),
                        _f(e.get("seconds"), ".3f"), _f(e.get("vectors_per_s"), ".0f"),
                        _f(e.get("rms_px"), ".4f"),
                        _f(p.get("speed_ratio"), ".2f") if engine == "fslab" else "",
                        _f(p.get("error_ratio"), ".3f") if engine == "fslab" else ""))
    return _Tables(tuple(thesis), tuple(results), tuple(failures), tuple(render), tuple(piv))


def _header_lines(result: SuiteResult) -> list[tuple[str, str]]:
    m = result.machine
    pk = m.get("packages", {})
    git = m.get("git", {})
    variants = sorted({str(s.get("render", {}).get("variant")) for s in result.case_stats.values()
                       if s.get("render", {}).get("variant")})
    n_ok = sum(r.get("status") == "ok" for r in result.rows)
    res = result.resolution_px or next(
        (s.get("render", {}).get("resolution_px") for s in result.case_stats.values()
         if s.get("render", {}).get("resolution_px")), None)
    return [
        ("command", f"`{result.command}`" if result.command else "–"),
        ("suite", f"{result.suite}, {len(result.cases)} cases, sensor {res or '–'} px"),
        ("results", f"{n_ok} of {len(result.rows)} method rows ok, "
                    f"{len(result.rows) - n_ok} failed"),
        ("started (UTC)", result.started),
        ("wall time", f"{result.wall_s:.1f} s ({result.wall_s / 60:.1f} min)"),
        ("machine", f"{m.get('cpu')}, {m.get('cpus_usable')} of {m.get('cpu_count')} cores "
                    f"usable, {_f(m.get('memory_gib'), '.1f')} GiB, load at start "
                    f"{m.get('load_average_at_start')}"),
        ("OS, Python", f"{m.get('os')}, Python {m.get('python')}"),
        ("versions", ", ".join(f"{k} {v}" for k, v in pk.items() if v)),
        ("Mitsuba variant", ", ".join(variants) or "–"),
        ("git", f"{git.get('commit') or '–'}"
                f"{' (uncommitted changes)' if git.get('dirty') else ''}"),
    ]


# --------------------------------------------------------------------------- figures

def _save(fig: Any, path: Path, dpi: int = 90) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    return _compact_png(buf, path)


def _maps3d(x: Any, y: Any, h: Any, true: Any, path: Path, title: str) -> Path:
    """3-D view and contour map of a reconstructed height, contour of the exact one (fig. 5.15)."""
    from matplotlib.figure import Figure

    h = np.asarray(h, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    fig = Figure(figsize=(15, 4.6))
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.12, top=0.86, wspace=0.4)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    xx, yy = np.meshgrid(x, y)
    step = max(1, int(np.ceil(max(h.shape) / 40)))  # at most ~40 x 40 facets
    ax.plot_surface(xx[::step, ::step], yy[::step, ::step], h[::step, ::step], cmap="viridis",
                    linewidth=0, antialiased=False)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("h [mm]")
    ax.set_title("reconstructed h (3-D)")
    finite = np.concatenate([h[np.isfinite(h)], true[np.isfinite(true)]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    levels = np.linspace(lo, hi if hi > lo else lo + 1e-6, 21)
    ok = np.isfinite(h)
    for k, (data, name) in enumerate(((h, "reconstructed h (contours)"),
                                      (true, "exact h (contours)"))):
        a = fig.add_subplot(1, 3, k + 2)
        if np.isfinite(data).any():
            cs = a.contourf(x, y, data, levels=levels, cmap="viridis")
            fig.colorbar(cs, ax=a, label="h [mm]")
        _frame_map(a, x, y, ok, name)  # both panels over the reconstructed region
    fig.suptitle(title)
    return _save(fig, path)


def _fig516(fsss: Mapping[str, Any], stereo: Mapping[str, Any], path: Path, title: str) -> Path:
    """FS-SS height beside the stereo pseudo vectors dz, dx, dy (thesis fig. 5.16)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 9))
    fig.subplots_adjust(left=0.07, right=0.96, bottom=0.06, top=0.92, wspace=0.3, hspace=0.3)
    panels = (("FS-SS height h [mm]", fsss["x_mm"], fsss["y_mm"],
               np.where(fsss["mask"], fsss["elevation_mm"], np.nan)),
              ("Stereo dz [mm]", stereo["x_mm"], stereo["y_mm"], stereo["dz_mm"]),
              ("Stereo dx [mm]", stereo["x_mm"], stereo["y_mm"], stereo["dx_mm"]),
              ("Stereo dy [mm]", stereo["x_mm"], stereo["y_mm"], stereo["dy_mm"]))
    for k, (name, x, y, data) in enumerate(panels):
        a = fig.add_subplot(2, 2, k + 1)
        d = np.asarray(data, dtype=np.float64)
        ok = np.isfinite(d)
        if ok.any():
            cs = a.contourf(x, y, d, levels=20, cmap="RdBu_r")
            fig.colorbar(cs, ax=a)
        _frame_map(a, x, y, ok, name)
    fig.suptitle(title)
    return _save(fig, path)


def _frame_map(a: Any, x: Any, y: Any, ok: Any, name: str) -> None:
    """Title, mm labels, equal aspect, limits cropped to the finite region ``ok``."""
    if ok.any():
        xs = np.asarray(x)[np.flatnonzero(ok.any(axis=0))]
        ys = np.asarray(y)[np.flatnonzero(ok.any(axis=1))]
        a.set_xlim(float(xs.min()), float(xs.max()))
        a.set_ylim(float(ys.min()), float(ys.max()))
    a.set_title(name)
    a.set_xlabel("x [mm]")
    a.set_ylabel("y [mm]")
    a.set_aspect("equal")


#: Figures in the report are at most this wide (px).
_MAX_WIDTH_PX = 1100


def _compact_png(src: Path | io.BytesIO, dst: Path) -> Path:
    """Write a PNG at most :data:`_MAX_WIDTH_PX` wide as a 256-colour palette image.

    Plots survive the palette; the report stays a few MB. Without Pillow the
    file is copied as it is.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        from PIL import Image

        with Image.open(src) as im:
            rgb = im.convert("RGB")
            if rgb.width > _MAX_WIDTH_PX:
                h = round(rgb.height * _MAX_WIDTH_PX / rgb.width)
                rgb = rgb.resize((_MAX_WIDTH_PX, h), Image.Resampling.BILINEAR,
                                 reducing_gap=2.0)
            rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(dst)
    except (ImportError, OSError, ValueError):
        if isinstance(src, io.BytesIO):
            dst.write_bytes(src.getvalue())
        else:
            shutil.copyfile(src, dst)
    return dst


#: Side of the native-resolution crop shown of each measurement image (px).
_CROP_PX = 384


def _central_crop_png(src: Path, dst: Path, size_px: int = _CROP_PX) -> Path:
    """Write the central ``size_px`` square of a preview at full resolution, as grey.

    Random dots do not compress: a whole 2048 px preview, downsampled, is a grey
    blur of ~1 MB, while a crop at native resolution shows the dots and their
    distortion in ~100 kB. Without Pillow the file is copied as it is.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        from PIL import Image

        with Image.open(src) as im:
            grey = im.convert("L")
            w, h = grey.size
            side = min(size_px, w, h)
            left, top = (w - side) // 2, (h - side) // 2
            grey.crop((left, top, left + side, top + side)).save(dst, optimize=True)
    except (ImportError, OSError, ValueError):
        shutil.copyfile(src, dst)
    return dst


_RECON_FIGURES = {
    "fsss": (("profiles.png", "FS-SS: sections X0, Y0 and mean profiles vs exact"),
             ("height_error.png", "FS-SS: height, exact and error maps")),
    "stereo": (("pseudo_vectors.png", "Stereo: dx, dy, dz pseudo-vector contours"),
               ("profiles_dz.png", "Stereo dz: sections and mean profiles vs exact"),
               ("height_error_dz.png", "Stereo dz: height, exact and error maps"),
               ("profiles_slope.png", "Stereo slope: sections and mean profiles vs exact"),
               ("height_error_slope.png", "Stereo slope: height, exact and error maps")),
}


def _case_figures(result: SuiteResult, out: Path, *,
                  make: bool) -> dict[str, list[tuple[str, Path]]]:
    """Per case: (caption, file under ``out/figures``) in report order."""
    figs: dict[str, list[tuple[str, Path]]] = {}
    root = out / "figures"
    for c in result.cases:
        rows = [r for r in result.rows if r["case"] == c.name]
        run_dir = next((Path(r["run_dir"]) for r in rows if r.get("run_dir")), None)
        ok = {str(r["method"]) for r in rows if r.get("status") == "ok"}
        items: list[tuple[str, Path]] = []
        if run_dir is None:
            figs[c.name] = items
            continue
        dst = root / c.name
        cam = "vertical" if "fsss" in c.spec.methods else "left"
        prev = run_dir / "previews" / f"{cam}_measurement.png"
        if prev.is_file():
            items.append((f"{cam} camera, measurement image (central {_CROP_PX} px at full "
                          "resolution)",
                          _central_crop_png(prev, dst / f"{cam}_measurement.png")))
        loaded: dict[str, Any] = {}
        for method in ("fsss", "stereo"):
            if method not in ok:
                continue
            rdir = run_dir / "recon" / method
            for name, caption in _RECON_FIGURES[method]:
                if (rdir / name).is_file():
                    items.append((caption, _compact_png(rdir / name, dst / f"{method}_{name}")))
            npz = rdir / "height.npz"
            if not (make and npz.is_file()):
                continue
            try:
                with np.load(npz) as d:
                    loaded[method] = {k: d[k] for k in d.files}
                data = loaded[method]
                ests = (("fsss", "elevation_mm"),) if method == "fsss" else (
                    ("stereo/dz", "elevation_dz_mm"), ("stereo/slope", "elevation_slope_mm"))
                for label, key in ests:
                    if key not in data:
                        continue
                    h = data[key]
                    if "mask" in data:
                        h = np.where(data["mask"], h, np.nan)
                    name = label.replace("/", "_")
                    p = _maps3d(data["x_mm"], data["y_mm"], h, data["true_mm"],
                                dst / f"{name}_maps3d.png", f"{label}, {c.name}: {c.title}")
                    items.append((f"{label}: 3-D and contour maps, reconstructed vs exact", p))
            except Exception as exc:
                items.append((f"{method}: figure failed ({type(exc).__name__}: {exc})", Path()))
        if make and "fsss" in loaded and "stereo" in loaded:
            try:
                p = _fig516(loaded["fsss"], loaded["stereo"], dst / "fig516_fsss_vs_dxdydz.png",
                            f"{c.name}: FS-SS height vs Stereo-PIV-SS dz, dx, dy (fig. 5.16)")
                items.append(("FS-SS height beside stereo dz, dx, dy (as thesis fig. 5.16)", p))
            except Exception as exc:
                items.append((f"fig. 5.16 failed ({type(exc).__name__}: {exc})", Path()))
        figs[c.name] = items
    return figs


# --------------------------------------------------------------------------- writers

def _md(result: SuiteResult, t: _Tables, figs: Mapping[str, list[tuple[str, Path]]],
        chk: CheckResult | None, out: Path) -> str:
    lines = [f"# fslab benchmark: suite `{result.suite}`", ""]
    lines += _table(("", ""), _header_lines(result))
    lines += ["", "Errors are reconstructed minus exact (signed); relative errors in % of the "
              "exact value. The thesis's numbers were measured on real images; ours on "
              "synthetic images against the exact surface. `stereo/dz` is the thesis's "
              "estimator (eq. 4.6), `stereo/slope` integrates the slope carried by dx, dy.", ""]
    lines += ["## Thesis numbers beside ours", ""]
    lines += _table(_THESIS_HEAD, t.thesis) if t.thesis else ["(no thesis numbers)"]
    lines += ["", "## Results", ""]
    lines += _table(_RESULTS_HEAD, t.results)
    lines += ["", "## Failures", ""]
    lines += _table(_FAIL_HEAD, t.failures) if t.failures else ["None."]
    lines += ["", "## Regression check", ""]
    lines += _check_lines(chk)
    lines += ["", "## Performance", "",
              "Rendering from each run's manifest (seconds per rendered image, camera rays per "
              "second); render and reconstruction seconds from this run (0 when the render was "
              "reused); end to end per case; peak resident memory of the process that ran the "
              "case (sampled every 50 ms).", ""]
    lines += _table(_RENDER_HEAD, t.render)
    lines += ["", "### PIV: fslab vs OpenPIV on the same rendered image pairs", "",
              "Central crop, the same window sequence, 50 % overlap and passes for both; "
              "vectors per second is the best of "
              f"{result.performance.get('repeat', '–')} runs; RMS error against the exact "
              "midpoint displacement.", ""]
    lines += _table(_PIV_HEAD, t.piv) if t.piv else ["(not run)"]
    lines += ["", "## Figures", ""]
    for c in result.cases:
        lines += [f"### {c.name}: {c.title}", ""]
        items = figs.get(c.name, [])
        if not items:
            lines += ["(no figures: the case failed)", ""]
        for caption, p in items:
            if p == Path():
                lines += [f"- {caption}", ""]
            else:
                lines += [f"**{caption}**", "", f"![{caption}]({p.relative_to(out).as_posix()})",
                          ""]
    return "\n".join(lines) + "\n"


def _check_lines(chk: CheckResult | None) -> list[str]:
    if chk is None:
        return ["Not run (`fslab bench --check`)."]
    lines = [f"Thresholds `{_shown_path(chk.thresholds.path)}` "
             f"(version {chk.thresholds.version}, suite "
             f"{chk.thresholds.suite}): {chk.n_checked} applied, "
             f"{len(chk.violations)} violations: **{'PASSED' if chk.passed else 'FAILED'}**."]
    if chk.note:
        lines += ["", f"Note: {chk.note}."]
    if chk.known:
        lines += [""] + [f"- {k}" for k in chk.known]
    if chk.violations:
        lines += [""]
        lines += _table(("case", "method", "metric", "value", "threshold", "reason"),
                        [(v.case, v.method, v.metric, _f(v.value, ".6g"), v.limit, v.reason)
                         for v in chk.violations])
    return lines


_CSS = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1400px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:.85em}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:left;vertical-align:top}
th{background:#f0f0f0}tr.failed td{background:#fde8e8}
code{background:#f4f4f4;padding:0 .2em}img{max-width:100%;border:1px solid #ddd}
details{margin:.5em 0;border:1px solid #ddd;padding:.3em .6em}summary{font-weight:bold}
figure{margin:1em 0}figcaption{font-size:.9em;color:#555}
.pass{color:#070;font-weight:bold}.fail{color:#b00;font-weight:bold}
"""


def _html_table(head: Sequence[str], body: Sequence[Sequence[str]], *,
                failed_col: int | None = None) -> str:
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for r in body:
        cls = ' class="failed"' if failed_col is not None and "FAILED" in r[failed_col] else ""
        cells = "".join(f"<td>{html.escape(c.replace('**', ''))}</td>" for c in r)
        out.append(f"<tr{cls}>{cells}</tr>")
    out.append("</table>")
    return "\n".join(out)


def _data_uri(p: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(p.read_bytes()).decode("ascii")


def _html(result: SuiteResult, t: _Tables, figs: Mapping[str, list[tuple[str, Path]]],
          chk: CheckResult | None) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>fslab benchmark: {e(result.suite)}</title>", f"<style>{_CSS}</style>",
             "</head><body>", f"<h1>fslab benchmark: suite <code>{e(result.suite)}</code></h1>"]
    parts.append(_html_table(("", ""), [(k, v.strip("`")) for k, v in _header_lines(result)]))
    parts.append("<p>Errors are reconstructed minus exact (signed); relative errors in % of the "
                 "exact value. The thesis measured real images; ours are synthetic, scored "
                 "against the exact surface. <code>stereo/dz</code> is the thesis's estimator "
                 "(eq. 4.6), <code>stereo/slope</code> integrates the slope carried by dx, "
                 "dy.</p>")
    parts += ["<h2>Thesis numbers beside ours</h2>", _html_table(_THESIS_HEAD, t.thesis)]
    parts += ["<h2>Results</h2>", _html_table(_RESULTS_HEAD, t.results, failed_col=3)]
    parts.append("<h2>Failures</h2>")
    parts.append(_html_table(_FAIL_HEAD, t.failures) if t.failures else "<p>None.</p>")
    parts.append("<h2>Regression check</h2>")
    if chk is None:
        parts.append("<p>Not run (<code>fslab bench --check</code>).</p>")
    else:
        cls, word = ("pass", "PASSED") if chk.passed else ("fail", "FAILED")
        parts.append(f"<p>Thresholds <code>{e(_shown_path(chk.thresholds.path))}</code> (version "
                     f"{chk.thresholds.version}): {chk.n_checked} applied, "
                     f"{len(chk.violations)} violations: <span class=\"{cls}\">{word}</span>"
                     f"{'. ' + e(chk.note) if chk.note else ''}</p>")
        if chk.known:
            parts.append("<ul>" + "".join(f"<li>{e(k)}</li>" for k in chk.known) + "</ul>")
        if chk.violations:
            parts.append(_html_table(
                ("case", "method", "metric", "value", "threshold", "reason"),
                [(v.case, v.method, v.metric, _f(v.value, ".6g"), v.limit, v.reason)
                 for v in chk.violations]))
    parts += ["<h2>Performance</h2>",
              "<p>Seconds per rendered image and camera rays per second from each run's "
              "manifest; end to end per case; peak resident memory of the process that ran "
              "the case.</p>", _html_table(_RENDER_HEAD, t.render),
              "<h3>PIV: fslab vs OpenPIV on the same rendered image pairs</h3>",
              _html_table(_PIV_HEAD, t.piv) if t.piv else "<p>(not run)</p>",
              "<h2>Figures</h2>"]
    for c in result.cases:
        failed = any(r.get("status") != "ok" for r in result.rows if r["case"] == c.name)
        mark = " (FAILED)" if failed else ""
        parts.append(f"<details><summary>{e(c.name)}: {e(c.title)}{mark}</summary>")
        items = figs.get(c.name, [])
        if not items:
            parts.append("<p>No figures: the case failed.</p>")
        for caption, p in items:
            if p == Path() or not p.is_file():
                parts.append(f"<p>{e(caption)}</p>")
                continue
            parts.append(f'<figure><img alt="{e(caption)}" src="{_data_uri(p)}">'
                         f"<figcaption>{e(caption)}</figcaption></figure>")
        parts.append("</details>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    if isinstance(v, Path):
        return str(v)
    return v


def _write_csv(result: SuiteResult, path: Path) -> None:
    cases = {c.name: c for c in result.cases}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS), extrasaction="ignore",
                       lineterminator="\n")
    w.writeheader()
    for r in result.rows:
        row = {k: r.get(k) for k in CSV_COLUMNS}
        row["thesis"] = _thesis_text(cases.get(str(r["case"])), str(r["method"]))
        for k, v in row.items():
            if isinstance(v, float) and not math.isfinite(v):
                row[k] = ""
            elif v is None:
                row[k] = ""
        w.writerow(row)
    path.write_text(buf.getvalue())


def write_report(
    result: SuiteResult,
    out_dir: str | Path | None = None,
    *,
    check_result: CheckResult | None = None,
    figures: bool = True,
) -> dict[str, Path]:
    """Write report.md, report.html, results.json, results.csv and figures/.

    Parameters
    ----------
    result : SuiteResult
        From :func:`fslab.benchmarks.suite.run_suite`.
    out_dir : str or Path, optional
        Default: ``result.out_dir``.
    check_result : CheckResult, optional
        The regression check, shown in the report and stored in results.json.
    figures : bool
        Also draw the 3-D / contour maps and the fig. 5.16 comparison (the
        runs' own figures are copied in any case).

    Returns
    -------
    dict
        ``md``, ``html``, ``json``, ``csv`` -> path.
    """
    out = Path(out_dir if out_dir is not None else result.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # NaNs outside the masks
        figs = _case_figures(result, out, make=figures)
    tables = _tables(result)
    paths = {"md": out / "report.md", "html": out / "report.html",
             "json": out / "results.json", "csv": out / "results.csv"}
    paths["md"].write_text(_md(result, tables, figs, check_result, out))
    paths["html"].write_text(_html(result, tables, figs, check_result))
    doc = {
        "schema": "fslab-bench/1", "suite": result.suite, "resolution_px": result.resolution_px,
        "command": result.command, "started": result.started, "wall_s": result.wall_s,
        "machine": result.machine,
        "cases": [{**c.to_dict(), "stats": result.case_stats.get(c.name, {})}
                  for c in result.cases],
        "rows": list(result.rows), "performance": result.performance,
        "check": check_result.to_dict() if check_result is not None else None,
        "figures": {k: [str(p.relative_to(out)) for _, p in v if p != Path()]
                    for k, v in figs.items()},
    }
    paths["json"].write_text(json.dumps(_jsonable(doc), indent=2, default=str) + "\n")
    _write_csv(result, paths["csv"])
    return paths
