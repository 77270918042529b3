"""The budgets of several cases side by side: each measured error confronted with its
Monte Carlo, and the tolerances a lab must hold to reach 1 %.

Reads the ``budget.json`` that :func:`fslab.benchmarks.budget.run_budget` writes in each
case's folder and writes ``summary.md``, ``summary.json`` and ``confrontation.png`` into
the folder above them::

    fslab bench budgets benchmarks/results/budget

Two readings per method:

- **Confrontation.** For every measured error a budget carries: how many Monte Carlo
  cases reach it (an error at least as large in magnitude), the method's own error
  without imperfections, and the imperfection that moves that metric most. A measured
  error reached by at least :data:`EXPLAINED_SHARE` of the cases is *explained* by the
  modelled imperfections at plausible magnitudes; by some but fewer, *at the edge*; by
  none, *not explained*; one that the method's own error at the budget's sensor size
  already reaches, *the method alone* (the budget cannot tell).
- **Tolerances for 1 %.** For each imperfection, the magnitude at which it alone moves
  a relative error (%) by 1 percentage point, from its largest change at the band's
  ends scaled linearly, the most demanding over the method's cases. An imperfection whose
  plausible magnitude already takes more than :data:`CONTROL_SHARE` of that 1 % is one a
  lab must control.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from fslab.benchmarks.budget import band_label
from fslab.benchmarks.budget_records import Confrontation, MonteCarlo, Sensitivity
from fslab.benchmarks.report.tables import markdown_table

__all__ = ["CONFRONTATION_HEAD", "CONTROL_SHARE", "EXPLAINED_SHARE", "TOLERANCE_HEAD",
           "Confrontation", "Tolerance", "confront", "confrontation_rows", "load_budgets",
           "run_command", "tolerance_rows", "tolerances", "write_summary"]

#: Share of the Monte Carlo cases that must reach a measured error for it to count as
#: explained (one case in twenty: the 95 % quantile of the magnitude reaches it).
EXPLAINED_SHARE = 0.05
#: Share of the 1 % that an imperfection's plausible magnitude may take before a lab must
#: control it.
CONTROL_SHARE = 0.25
#: Tolerances beyond this many plausible magnitudes are not printed as numbers: the
#: straight line through a change that small does not reach that far.
FAR_BEYOND = 100.0
#: The relative errors whose 1 % the tolerances are for.
RELATIVE_METRICS = ("mean_height_error_rel_pct", "amplitude_error_rel_pct",
                    "wavelength_error_rel_pct")


@dataclass(frozen=True)
class Tolerance:
    """How tightly one imperfection must be held for one method to stay within 1 %.

    Attributes
    ----------
    method, imperfection, unit : str
    plausible : float
        The table's plausible magnitude.
    worst_change_pct : float
        Its largest change of a relative error at the plausible magnitude (percentage
        points), over the method's cases and metrics.
    worst_case, worst_metric : str
        Where that change was measured.
    tolerance_for_1pct : float
        The magnitude that moves that error by 1 point, scaled linearly (inf: no change).
    must_control : bool
        Whether the plausible magnitude takes more than :data:`CONTROL_SHARE` of the 1 %.
    signed : bool
        False for a magnitude without a sign (a noise's RMS).
    """

    method: str
    imperfection: str
    unit: str
    plausible: float
    worst_change_pct: float
    worst_case: str
    worst_metric: str
    tolerance_for_1pct: float
    must_control: bool
    signed: bool = True


def load_budgets(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Every ``budget.json`` one level below ``folder``, by its folder's name."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"{root}: no such folder of budgets")
    out = {p.parent.name: json.loads(p.read_text()) for p in sorted(root.glob("*/budget.json"))}
    if not out:
        raise ValueError(f"{root}: no budget (no */budget.json below it); run `fslab budget` "
                         "into its subfolders")
    return out


def _num(v: Any) -> float:
    """A JSON number (None, a non-finite value written as null, is NaN)."""
    return math.nan if v is None else float(v)


def _sensitivities(b: Mapping[str, Any]) -> list[Sensitivity]:
    """A budget's sensitivities, as :func:`~fslab.benchmarks.budget.run_budget` made them."""
    return [Sensitivity(**{**s, "at_minus": _num(s.get("at_minus")),
                           "at_plus": _num(s.get("at_plus"))}) for s in b["sensitivities"]]


def confront(budgets: Mapping[str, Mapping[str, Any]]) -> list[Confrontation]:
    """Each measured error of each budget against the budget's Monte Carlo."""
    out = []
    for case, b in budgets.items():
        mcs = {m["metric"]: MonteCarlo(**m) for m in b["monte_carlo"]}
        sens = _sensitivities(b)
        for metric, measured in b.get("measured", {}).items():
            mc = mcs.get(metric)
            if mc is None:
                continue
            values = [float(v) for v in mc.values]
            reach = mc.n_reaching(float(measured))
            ranked = sorted((s for s in sens if s.metric == metric),
                            key=lambda s: s.largest_change, reverse=True)
            dominant = "–" if not ranked else (
                f"{ranked[0].imperfection} ({_g(ranked[0].at_minus)} / "
                f"{_g(ranked[0].at_plus)})")
            share = reach / len(values) if values else 0.0
            own = _num(b.get("baseline", {}).get(metric))
            verdict = ("the method alone" if math.isfinite(own) and abs(own) >= abs(measured)
                       else "explained" if share >= EXPLAINED_SHARE
                       else "at the edge" if reach else "not explained")
            out.append(Confrontation(
                case=case, method=b["method"], estimator=b["estimator"], metric=metric,
                measured=float(measured), own=own,
                n_reaching=reach, n=len(values), p05=mc.p05, p50=mc.p50,
                p95=mc.p95, largest=max((abs(v) for v in values), default=math.nan),
                dominant=dominant, verdict=verdict))
    return out


def tolerances(budgets: Mapping[str, Mapping[str, Any]]) -> list[Tolerance]:
    """Per method and imperfection, the magnitude that costs 1 % on its worst case."""
    worst: dict[tuple[str, str], tuple[float, str, str, Mapping[str, Any]]] = {}
    for case, b in budgets.items():
        imps = {i["name"]: i for i in b["imperfections"]}
        for s in _sensitivities(b):
            if s.metric not in RELATIVE_METRICS:
                continue
            key = (b["method"], s.imperfection)
            change = s.largest_change
            if key not in worst or change > worst[key][0]:
                worst[key] = (change, case, s.metric, imps[s.imperfection])
    out = []
    for (method, name), (change, case, metric, imp) in sorted(worst.items()):
        plausible = float(imp["plausible"])
        tol = plausible / change if change > 0 else math.inf
        out.append(Tolerance(method=method, imperfection=name, unit=str(imp["unit"]),
                             plausible=plausible, worst_change_pct=change, worst_case=case,
                             worst_metric=metric, tolerance_for_1pct=tol,
                             must_control=change > CONTROL_SHARE,
                             signed=bool(imp.get("signed", True))))
    return sorted(out, key=lambda t: (t.method, -t.worst_change_pct))


def _g(v: float) -> str:
    return "–" if not math.isfinite(v) else f"{v:+.3g}"


#: Columns of the confrontation table (:func:`confrontation_rows`).
CONFRONTATION_HEAD = ("case", "method", "metric", "measured", "own error",
                      "Monte Carlo 5 / 50 / 95 %", "largest", "reaching it", "verdict",
                      "dominant (change at -/+ plausible)")
#: Columns of the tolerance table (:func:`tolerance_rows`).
TOLERANCE_HEAD = ("method", "imperfection", "plausible", "worst change [%]", "where",
                  "tolerance for 1 %", "control")
#: What the two tables say, for a report.
CONFRONTATION_TEXT = (
    "Each case's budget varies every imperfection of `benchmarks/budgets/magnitudes.toml` "
    "over its plausible band, alone and all at once (Monte Carlo). A measured error is "
    f"*explained* when at least {EXPLAINED_SHARE:.0%} of the Monte Carlo cases reach it in "
    "magnitude, *at the edge* when fewer do, *not explained* when none does, and *the "
    "method alone* when the method's own error (the case without imperfections, at the "
    "budget's sensor size) already reaches it.")
TOLERANCE_TEXT = (
    "Per method, each imperfection's largest change of a relative error at its plausible "
    "magnitude over the method's cases, and the magnitude at which it alone costs 1 "
    "percentage point (scaled linearly from that change; changes of a few 0.01 % are within "
    "the reconstruction's own scatter between cases). *Control*: the plausible magnitude "
    f"takes more than {CONTROL_SHARE:.0%} of the 1 %.")


def confrontation_rows(conf: Sequence[Confrontation]) -> list[list[str]]:
    """The confrontation as table rows (:data:`CONFRONTATION_HEAD`)."""
    rows = []
    for c in conf:
        est = "" if c.estimator == "-" else f"/{c.estimator}"
        rows.append([c.case, f"{c.method}{est}", c.metric, f"{c.measured:g}", _g(c.own),
                     f"{_g(c.p05)} / {_g(c.p50)} / {_g(c.p95)}", f"{c.largest:.3g}",
                     f"{c.n_reaching} of {c.n}", f"**{c.verdict}**", c.dominant])
    return rows


def tolerance_rows(tols: Sequence[Tolerance]) -> list[list[str]]:
    """The tolerances as table rows (:data:`TOLERANCE_HEAD`)."""
    rows = []
    for t in tols:
        if not math.isfinite(t.tolerance_for_1pct):
            tol = "–"
        elif t.tolerance_for_1pct > FAR_BEYOND * t.plausible:
            # a straight line from a change this small says nothing that far out
            tol = f"beyond {FAR_BEYOND:g} x plausible"
        else:
            tol = band_label(f"{t.tolerance_for_1pct:.3g}", t.unit, signed=t.signed)
        rows.append([t.method, t.imperfection,
                     band_label(f"{t.plausible:g}", t.unit, signed=t.signed),
                     f"{t.worst_change_pct:.3g}", f"{t.worst_case} ({t.worst_metric})",
                     tol, "**yes**" if t.must_control else "no"])
    return rows


def _markdown(conf: Sequence[Confrontation], tols: Sequence[Tolerance],
              budgets: Mapping[str, Mapping[str, Any]]) -> str:
    lines = ["# Error budgets: the thesis's measured errors against the modelled "
             "imperfections", "", CONFRONTATION_TEXT, "", "## Confrontation", "",
             *markdown_table(CONFRONTATION_HEAD, confrontation_rows(conf)),
             "", "![confrontation](confrontation.png)", "",
             "## What to control for 1 %", "", TOLERANCE_TEXT, "",
             *markdown_table(TOLERANCE_HEAD, tolerance_rows(tols)), "", "## Cases", ""]
    for case, b in budgets.items():
        setup = ", ".join(f"`--set {o}`" for o in b.get("overrides", [])) or "as shipped"
        lines.append(f"- [{case}]({case}/budget.md): {b['scene']} ({setup}), {b['method']}"
                     f"{'' if b['estimator'] == '-' else '/' + b['estimator']}, "
                     f"{b.get('resolution_px') or 'the scene'} px")
    return "\n".join(lines) + "\n"


def _finite(obj: Any) -> Any:
    """``obj`` with every non-finite float as None (strict JSON)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def write_summary(folder: str | Path) -> list[Path]:
    """Write ``summary.md``, ``summary.json`` and ``confrontation.png`` into ``folder``."""
    root = Path(folder)
    budgets = load_budgets(root)
    conf, tols = confront(budgets), tolerances(budgets)
    paths = [root / "summary.md", root / "summary.json"]
    paths[0].write_text(_markdown(conf, tols, budgets))
    data = {"confrontation": [asdict(c) for c in conf], "tolerances": [asdict(t) for t in tols]}
    paths[1].write_text(json.dumps(_finite(data), indent=1) + "\n")
    if conf:
        from fslab.benchmarks.report.budget_figures import plot_confrontation

        mcs = [next(m["values"] for m in budgets[c.case]["monte_carlo"] if m["metric"] == c.metric)
               for c in conf]
        paths.append(plot_confrontation(conf, mcs, root / "confrontation.png"))
    return paths


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench budgets`` (:mod:`fslab.cli.bench_tools`); returns the exit
    status (a folder without budgets: :class:`ValueError`)."""
    for path in write_summary(args.folder):
        print(f"wrote {path}")
    return 0
