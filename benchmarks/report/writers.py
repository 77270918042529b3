"""Writing the report: report.md, report.html, results.json and results.csv."""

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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fslab.benchmarks.cases import METRIC_KEYS
from fslab.benchmarks.report.figures import case_figures
from fslab.benchmarks.report.tables import (
    FAIL_HEAD,
    PIV_HEAD,
    RENDER_HEAD,
    RESULTS_HEAD,
    THESIS_HEAD,
    ReportTables,
    header_lines,
    markdown_table,
    num,
    report_tables,
    thesis_text,
)
from fslab.benchmarks.report.thresholds import CheckResult
from fslab.benchmarks.suite import SuiteResult
from fslab.rundir.jsonio import jsonable

__all__ = ["CSV_COLUMNS", "scaling_summary", "write_report"]

#: Columns of ``results.csv``.
CSV_COLUMNS: tuple[str, ...] = (
    "case", "kind", "mode", "angle_deg", "method", "estimator", "engine", "status", "error",
    *METRIC_KEYS, "piv_rms_px", "render_s", "recon_s", "case_wall_s", "peak_rss_mb", "thesis",
    "pattern_period_mm", "run_dir",
)


def _shown_path(path: str | Path) -> str:
    """``path`` relative to the working directory when inside it (reports are shared)."""
    p = Path(path)
    try:
        return str(p.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(p)


@dataclass(frozen=True)
class _Budgets:
    """The error budgets a report shows beside the suite (from their folder)."""

    folder: Path
    confrontation: list[list[str]]
    tolerances: list[list[str]]

    @classmethod
    def load(cls, folder: str | Path) -> _Budgets:
        from fslab.benchmarks.budget_summary import (
            confront,
            confrontation_rows,
            load_budgets,
            tolerance_rows,
            tolerances,
        )

        budgets = load_budgets(folder)
        return cls(Path(folder), confrontation_rows(confront(budgets)),
                   tolerance_rows(tolerances(budgets)))


@dataclass(frozen=True)
class _Scaling:
    """The cost-growth tables and figure a report shows (from ``fslab.benchmarks.scaling``)."""

    folder: Path
    scene: str
    stages: tuple[list[str], list[list[str]]]
    exponents: tuple[str, list[str], list[list[str]]]
    figure: Path | None

    @classmethod
    def load(cls, folder: str | Path) -> _Scaling:
        from fslab.benchmarks.scaling import exponent_table, stage_table

        path = Path(folder) / "scaling.json"
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"{path}: not a readable scaling result "
                             f"(fslab bench scaling --out {folder}): "
                             f"{exc}".splitlines()[0]) from None
        fig = Path(folder) / "scaling.png"
        return cls(Path(folder), str(doc.get("scene", "")), stage_table(doc),
                   exponent_table(doc), fig if fig.is_file() else None)


def _scaling_md(sc: _Scaling | None) -> list[str]:
    from fslab.benchmarks.scaling import EXPONENT_TABLE_TEXT, STAGE_TABLE_TEXT

    if sc is None:
        return []
    title, head, rows = sc.exponents
    lines = ["### Cost growth with the sensor resolution", "",
             f"From `{_shown_path(sc.folder)}` (`fslab bench scaling`), scene "
             f"`{sc.scene}`, every stage in its own process. " + STAGE_TABLE_TEXT, "",
             *markdown_table(*sc.stages), "", f"{title}. {EXPONENT_TABLE_TEXT}", "",
             *markdown_table(head, rows), ""]
    if sc.figure is not None:
        lines += [f"![cost growth](figures/{_SCALING_FIGURE})", ""]
    return lines


#: The cost-growth figure's name in the report's ``figures/``.
_SCALING_FIGURE = "scaling.png"


def scaling_summary(folder: str | Path) -> _Scaling:
    """The cost-growth result in ``folder`` as the report shows it.

    Raises
    ------
    ValueError
        ``folder/scaling.json`` is missing or unreadable (one line).
    """
    return _Scaling.load(folder)


def _piv_notes(result: SuiteResult) -> list[str]:
    """What the PIV comparison's pairs ask of an engine, and where each engine's error sits."""
    out = []
    for p in result.performance.get("piv_vs_openpiv", []):
        f, o = p.get("fslab", {}), p.get("openpiv", {})
        if "error" in p or "over_1px_frac" not in o or "over_1px_frac" not in f:
            continue
        final, first = p["windows_px"][-1], p["windows_px"][0]
        grad = float(p["exact_max_gradient"])
        out.append(
            f"{p['case']}, {p['camera']}: the exact displacement reaches "
            f"{p['exact_max_px']:.1f} px and changes by up to {grad:.2f} px per px "
            f"({grad * final:.0f} px across a final {final} px window, {grad * first:.0f} px "
            f"across a first {first} px one). Vectors off by more than 1 px: fslab "
            f"{100 * f['over_1px_frac']:.1f} %, OpenPIV {100 * o['over_1px_frac']:.1f} %; "
            f"median errors {f['median_abs_px']:.3f} and {o['median_abs_px']:.3f} px.")
    if out:
        out.append(
            "Where the displacement changes by that much across the first window, its "
            "correlation peak is split and weak (OpenPIV's peak-to-mean ratios there are "
            "1.1-1.4) and the first pass is widely wrong; the later, deformed passes recover "
            "such a vector only from a right enough predictor. The RMS counts the vectors an "
            "engine did not recover (the '> 1 px' column), the median compares the engines "
            "where both hold. The row 'openpiv, best tried' is the best of the window "
            "sequences we tried for OpenPIV on these pairs "
            "(`fslab.benchmarks.suite.peer.openpiv_best_windows`).")
    return out


def _cache_line(result: SuiteResult) -> str:
    """One line: how many of the suite's images were rendered and how many reused."""
    stats = [st.get("render", {}) or {} for st in result.case_stats.values()
             if not st.get("reused")]
    total = sum(int(rs.get("images", 0)) for rs in stats)
    cached = sum(int(rs.get("images_cached", 0)) for rs in stats)
    if not total:
        return "No image was rendered in this run (every run was reused)."
    return (f"Images of the cases rendered in this run: {total}, of which {cached} "
            f"({100.0 * cached / total:.0f} %) came from the image cache and "
            f"{total - cached} were rendered.")


def _budget_md(b: _Budgets | None) -> list[str]:
    from fslab.benchmarks.budget_summary import (
        CONFRONTATION_HEAD,
        CONFRONTATION_TEXT,
        TOLERANCE_HEAD,
        TOLERANCE_TEXT,
    )

    if b is None:
        return []
    return ["## Error budgets: the setup's share of the thesis's errors", "",
            f"From `{_shown_path(b.folder)}` (`fslab budget`; summary "
            "`fslab bench budgets`). " + CONFRONTATION_TEXT, "",
            *markdown_table(CONFRONTATION_HEAD, b.confrontation), "", TOLERANCE_TEXT, "",
            *markdown_table(TOLERANCE_HEAD, b.tolerances), ""]


def _md(result: SuiteResult, t: ReportTables, figs: Mapping[str, list[tuple[str, Path]]],
        chk: CheckResult | None, out: Path, budgets: _Budgets | None = None,
        scaling: _Scaling | None = None) -> str:
    lines = [f"# fslab benchmark: suite `{result.suite}`", ""]
    lines += markdown_table(("", ""), header_lines(result))
    lines += ["", "Errors are reconstructed minus exact (signed); relative errors in % of the "
              "exact value. The thesis's numbers were measured on real images; ours on "
              "synthetic images against the exact surface. `stereo/dz` is the thesis's "
              "estimator (eq. 4.6), `stereo/slope` integrates the slope carried by dx, dy.", ""]
    lines += ["## Thesis numbers beside ours", ""]
    lines += markdown_table(THESIS_HEAD, t.thesis) if t.thesis else ["(no thesis numbers)"]
    lines += ["", *_budget_md(budgets), "## Results", ""]
    lines += markdown_table(RESULTS_HEAD, t.results)
    lines += ["", "## Failures", ""]
    lines += markdown_table(FAIL_HEAD, t.failures) if t.failures else ["None."]
    lines += ["", "## Regression check", ""]
    lines += _check_lines(chk)
    lines += ["", "## Performance", "",
              "Rendering from each run's manifest: the images of the case, in brackets how "
              "many of them came bit for bit from the image cache (rendered before by another "
              "case with the same recipe: cameras, backdrop, interface, settings); seconds per "
              "rendered image and camera rays per second over the images rendered. Render and "
              "reconstruction seconds from this run (0 when the render was reused); end to end "
              "per case; peak resident memory of the process that ran the case (sampled every "
              "50 ms).", ""]
    lines += markdown_table(RENDER_HEAD, t.render)
    lines += ["", _cache_line(result)]
    lines += ["", "### PIV: fslab vs OpenPIV on the same rendered image pairs", "",
              "Central crop, the same window sequence, 50 % overlap and passes for both; "
              "vectors per second is the best of "
              f"{result.performance.get('repeat', '–')} runs; RMS error against the exact "
              "midpoint displacement. fslab correlates and deforms on one thread per CPU; "
              "'fslab, one core' is the same run held to one CPU, as OpenPIV runs.", ""]
    lines += markdown_table(PIV_HEAD, t.piv) if t.piv else ["(not run)"]
    lines += ["", *(x for note in _piv_notes(result) for x in (note, "")),
              *_scaling_md(scaling), "## Figures", ""]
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
        lines += markdown_table(("case", "method", "metric", "value", "threshold", "reason"),
                        [(v.case, v.method, v.metric, num(v.value, ".6g"), v.limit, v.reason)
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


def _html(result: SuiteResult, t: ReportTables, figs: Mapping[str, list[tuple[str, Path]]],
          chk: CheckResult | None, budgets: _Budgets | None = None,
          scaling: _Scaling | None = None) -> str:
    e = html.escape
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>fslab benchmark: {e(result.suite)}</title>", f"<style>{_CSS}</style>",
             "</head><body>", f"<h1>fslab benchmark: suite <code>{e(result.suite)}</code></h1>"]
    parts.append(_html_table(("", ""), [(k, v.strip("`")) for k, v in header_lines(result)]))
    parts.append("<p>Errors are reconstructed minus exact (signed); relative errors in % of the "
                 "exact value. The thesis measured real images; ours are synthetic, scored "
                 "against the exact surface. <code>stereo/dz</code> is the thesis's estimator "
                 "(eq. 4.6), <code>stereo/slope</code> integrates the slope carried by dx, "
                 "dy.</p>")
    parts += ["<h2>Thesis numbers beside ours</h2>", _html_table(THESIS_HEAD, t.thesis)]
    if budgets is not None:
        from fslab.benchmarks.budget_summary import CONFRONTATION_HEAD, TOLERANCE_HEAD

        parts += ["<h2>Error budgets: the setup's share of the thesis's errors</h2>",
                  f"<p>From <code>{e(_shown_path(budgets.folder))}</code>.</p>",
                  _html_table(CONFRONTATION_HEAD, budgets.confrontation),
                  _html_table(TOLERANCE_HEAD, budgets.tolerances)]
    parts += ["<h2>Results</h2>", _html_table(RESULTS_HEAD, t.results, failed_col=3)]
    parts.append("<h2>Failures</h2>")
    parts.append(_html_table(FAIL_HEAD, t.failures) if t.failures else "<p>None.</p>")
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
                [(v.case, v.method, v.metric, num(v.value, ".6g"), v.limit, v.reason)
                 for v in chk.violations]))
    parts += ["<h2>Performance</h2>",
              "<p>The images of each case, in brackets how many came bit for bit from the "
              "image cache; seconds per rendered image and camera rays per second from each "
              "run's manifest; end to end per case; peak resident memory of the process that "
              "ran the case.</p>", _html_table(RENDER_HEAD, t.render),
              f"<p>{e(_cache_line(result))}</p>",
              "<h3>PIV: fslab vs OpenPIV on the same rendered image pairs</h3>",
              _html_table(PIV_HEAD, t.piv) if t.piv else "<p>(not run)</p>",
              *(f"<p>{e(note)}</p>" for note in _piv_notes(result))]
    if scaling is not None:
        from fslab.benchmarks.scaling import EXPONENT_TABLE_TEXT, STAGE_TABLE_TEXT

        title, head, rows = scaling.exponents
        parts += ["<h3>Cost growth with the sensor resolution</h3>",
                  f"<p>From <code>{e(_shown_path(scaling.folder))}</code>, scene "
                  f"<code>{e(scaling.scene)}</code>, every stage in its own process. "
                  f"{e(STAGE_TABLE_TEXT.replace('**', ''))}</p>",
                  _html_table(*scaling.stages),
                  f"<p>{e(title)}. {e(EXPONENT_TABLE_TEXT.replace('**', ''))}</p>",
                  _html_table(head, rows)]
        if scaling.figure is not None:
            parts.append(f'<figure><img alt="cost growth" src="{_data_uri(scaling.figure)}">'
                         "</figure>")
    parts.append("<h2>Figures</h2>")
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


def _write_csv(result: SuiteResult, path: Path) -> None:
    cases = {c.name: c for c in result.cases}
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS), extrasaction="ignore",
                       lineterminator="\n")
    w.writeheader()
    for r in result.rows:
        row = {k: r.get(k) for k in CSV_COLUMNS}
        row["thesis"] = thesis_text(cases.get(str(r["case"])), str(r["method"]))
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
    budgets: str | Path | None = None,
    scaling: str | Path | None = None,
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
    budgets : str or Path, optional
        A folder of error budgets (``fslab budget`` outputs in its subfolders): their
        confrontation with the thesis's errors and the tolerances for 1 % are shown.
    scaling : str or Path, optional
        A folder written by ``fslab bench scaling``: its time and memory
        table, growth exponents and log-log figure go into the performance section.

    Returns
    -------
    dict
        ``md``, ``html``, ``json``, ``csv`` -> path.
    """
    out = Path(out_dir if out_dir is not None else result.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # NaNs outside the masks
        figs = case_figures(result, out, make=figures)
    tables = report_tables(result)
    shown = None if budgets is None else _Budgets.load(budgets)
    growth = None if scaling is None else scaling_summary(scaling)
    if growth is not None and growth.figure is not None:
        (out / "figures").mkdir(exist_ok=True)
        shutil.copyfile(growth.figure, out / "figures" / _SCALING_FIGURE)
    paths = {"md": out / "report.md", "html": out / "report.html",
             "json": out / "results.json", "csv": out / "results.csv"}
    paths["md"].write_text(_md(result, tables, figs, check_result, out, shown, growth))
    paths["html"].write_text(_html(result, tables, figs, check_result, shown, growth))
    doc = {
        "schema": "fslab-bench/1", "suite": result.suite, "engine": result.engine,
        "resolution_px": result.resolution_px,
        "command": result.command, "started": result.started, "wall_s": result.wall_s,
        "machine": result.machine,
        "cases": [{**c.to_dict(), "stats": result.case_stats.get(c.name, {})}
                  for c in result.cases],
        "rows": list(result.rows), "performance": result.performance,
        "check": check_result.to_dict() if check_result is not None else None,
        "figures": {k: [str(p.relative_to(out)) for _, p in v if p != Path()]
                    for k, v in figs.items()},
    }
    paths["json"].write_text(json.dumps(jsonable(doc), indent=2, default=str) + "\n")
    _write_csv(result, paths["csv"])
    return paths
