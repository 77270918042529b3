"""The report's tables: cells formatted from a :class:`SuiteResult`, and markdown tables."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from fslab.benchmarks.report.thresholds import finite
from fslab.benchmarks.suite import BenchCase, SuiteResult, method_key

__all__ = ["FAIL_HEAD", "PIV_HEAD", "RENDER_HEAD", "RESULTS_HEAD", "THESIS_HEAD", "ReportTables",
           "header_lines", "markdown_table", "num", "report_tables", "thesis_text"]


def num(v: Any, fmt: str = ".4g") -> str:
    if not finite(v):
        return "–"
    return format(float(v), fmt)


def _err(row: Mapping[str, Any], stem: str) -> str:
    a, r = row.get(f"{stem}_error_mm"), row.get(f"{stem}_error_rel_pct")
    if not finite(a):
        return "–"
    return f"{num(a, '+.4f')} ({num(r, '+.2f')} %)"


def _thesis_for(case: BenchCase | None, method: str) -> list[Any]:
    return [] if case is None else [t for t in case.thesis if t.method == method]


def thesis_text(case: BenchCase | None, method: str) -> str:
    return "; ".join(t.text for t in _thesis_for(case, method))


def _verdict(metric: str, ours: Any, thesis: float) -> str:
    if not finite(ours):
        return "no value"
    if metric == "correlation_sign":
        return "same as thesis" if float(ours) == thesis else "differs from thesis"
    return "better than thesis" if abs(float(ours)) <= thesis else "worse than thesis"


def markdown_table(head: Sequence[str], body: Sequence[Sequence[str]]) -> list[str]:
    def esc(c: str) -> str:
        return c.replace("|", "\\|").replace("\n", " ")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in body]
    return lines


@dataclass(frozen=True)
class ReportTables:
    thesis: tuple[tuple[str, ...], ...]
    results: tuple[tuple[str, ...], ...]
    failures: tuple[tuple[str, ...], ...]
    render: tuple[tuple[str, ...], ...]
    piv: tuple[tuple[str, ...], ...]


THESIS_HEAD = ("case", "method", "thesis (real images)", "source", "metric", "ours", "verdict")
RESULTS_HEAD = ("case", "method", "mode", "status", "mean-height err mm (%)",
                "amplitude err mm (%)", "wavelength err mm (%)", "RMS mm",
                "shape RMS / level µm", "max mm", "correlation (sign)", "displacement RMS px",
                "thesis")
FAIL_HEAD = ("case", "method", "reason")
RENDER_HEAD = ("case", "mode", "images (from cache)", "s / rendered image", "Mrays / s",
               "render s", "recon s", "end to end s", "peak RSS MiB", "run")
PIV_HEAD = ("case", "pair", "crop px", "windows px", "engine", "vectors", "s", "vectors / s",
            "RMS px", "median px", "> 1 px", "fslab / OpenPIV speed", "RMS ratio")
_PIV_ENGINES = (("fslab", "fslab"), ("fslab_one_core", "fslab, one core"),
                ("openpiv", "openpiv"), ("openpiv_best", "openpiv, best tried"))


def _ratio(engine: Mapping[str, Any], peer: Mapping[str, Any] | None, key: str
           ) -> float | None:
    """``engine[key] / peer[key]``, or None where either is missing or the peer's is 0."""
    a = engine.get(key)
    b = None if peer is None else peer.get(key)
    if a is None or b is None or not b:
        return None
    return float(a) / float(b)


def _shape_level(r: Mapping[str, Any]) -> str:
    """The error split into shape RMS and level (µm), "–" where a row lacks them."""
    shape, level = r.get("shape_rms_mm"), r.get("level_error_mm")
    if not (finite(shape) and finite(level)):
        return "–"
    return f"{1e3 * float(shape):.2f} / {1e3 * float(level):+.2f}"


def report_tables(result: SuiteResult) -> ReportTables:
    cases = {c.name: c for c in result.cases}
    thesis: list[tuple[str, ...]] = []
    results: list[tuple[str, ...]] = []
    failures: list[tuple[str, ...]] = []
    for r in result.rows:
        case = cases.get(str(r["case"]))
        mk = method_key(r)
        if r.get("status") == "ok":
            corr = f"{num(r.get('correlation'), '+.3f')} ({num(r.get('correlation_sign'), '+.0f')})"
            results.append((str(r["case"]), mk, str(r.get("mode", "")), "ok",
                            _err(r, "mean_height"), _err(r, "amplitude"), _err(r, "wavelength"),
                            num(r.get("rms_error_mm"), ".4f"), _shape_level(r),
                            num(r.get("max_abs_error_mm"), ".4f"),
                            corr, num(r.get("piv_rms_px"), ".3f"),
                            thesis_text(case, str(r["method"]))))
        else:
            results.append((str(r["case"]), mk, str(r.get("mode", "")), "**FAILED**",
                            *("–",) * 8, thesis_text(case, str(r["method"]))))
            failures.append((str(r["case"]), mk, str(r.get("error", ""))))
        for t in _thesis_for(case, str(r["method"])):
            if r.get("status") != "ok":
                ours, verdict = "failed", "–"
            elif t.metric is None:
                ours = ", ".join(
                    f"{label} {num(r.get(key), fmt)}{unit}" for label, key, fmt, unit in (
                        ("amplitude", "amplitude_error_rel_pct", "+.2f", " %"),
                        ("wavelength", "wavelength_error_rel_pct", "+.2f", " %"),
                        ("RMS", "rms_error_mm", ".4f", " mm"),
                        ("correlation", "correlation", "+.3f", ""))
                    if finite(r.get(key)))
                verdict = "see figures"
            else:
                ours = num(r.get(t.metric), "+.4g")
                verdict = _verdict(t.metric, r.get(t.metric), float(t.value or 0.0))
            thesis.append((str(r["case"]), mk, t.text, t.source, t.metric or "–", ours, verdict))
    render: list[tuple[str, ...]] = []
    for c in result.cases:
        st = result.case_stats.get(c.name, {})
        rs = st.get("render", {}) or {}
        rows = [r for r in result.rows if r["case"] == c.name]
        rec = max((float(r["recon_s"]) for r in rows if finite(r.get("recon_s"))), default=None)
        ren = next((r.get("render_s") for r in rows if finite(r.get("render_s"))), None)
        mrays = None if not finite(rs.get("rays_per_s")) else float(rs["rays_per_s"]) / 1e6
        images = str(rs.get("images", "–"))
        if rs.get("images_cached"):
            images += f" ({rs['images_cached']})"
        render.append((c.name, str(c.spec.params.get("mode", "")), images,
                       num(rs.get("s_per_image"), ".3f"), num(mrays, ".2f"),
                       "reused" if st.get("reused") else num(ren, ".1f"), num(rec, ".1f"),
                       num(st.get("wall_s"), ".1f"),
                       num(st.get("peak_rss_mb"), ".0f"),
                       "reused" if st.get("reused") else "rendered"))
    piv: list[tuple[str, ...]] = []
    for p in result.performance.get("piv_vs_openpiv", []):
        if "error" in p:
            piv.append((str(p.get("case")), str(p.get("camera", "")), "–", "–",
                        f"error: {p['error']}", *("–",) * 8))
            continue
        for engine, label in _PIV_ENGINES:
            if engine not in p:
                continue
            e = p[engine]
            pair = f"{p['camera']}: {p['pair']}"
            windows = "/".join(map(str, e.get("windows_px", p["windows_px"])))
            if "error" in e:
                piv.append((str(p["case"]), pair, str(p["crop_px"]), windows, label,
                            f"error: {e['error']}", *("–",) * 7))
                continue
            over = e.get("over_1px_frac")
            piv.append((str(p["case"]), pair, str(p["crop_px"]), windows, label,
                        str(e.get("n_vectors")), num(e.get("seconds"), ".3f"),
                        num(e.get("vectors_per_s"), ".0f"), num(e.get("rms_px"), ".4f"),
                        num(e.get("median_abs_px"), ".4f"),
                        "–" if over is None else f"{100 * over:.1f} %",
                        num(_ratio(e, p.get("openpiv"), "vectors_per_s"), ".2f")
                        if engine.startswith("fslab") else "",
                        num(_ratio(e, p.get("openpiv"), "rms_px"), ".3f")
                        if engine.startswith("fslab") else ""))
    return ReportTables(tuple(thesis), tuple(results), tuple(failures), tuple(render), tuple(piv))


_ENGINE_LINES = {
    "piv": "piv (the project's PIV, on the random dots)",
    "fcd": "fcd (Fourier demodulation, on each case's checkerboard twin: its period in the "
           "case's title)",
    "flow": "flow (OpenCV dense optical flow, on the random dots)",
}


def header_lines(result: SuiteResult) -> list[tuple[str, str]]:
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
        ("engine", _ENGINE_LINES.get(result.engine, result.engine)),
        ("results", f"{n_ok} of {len(result.rows)} method rows ok, "
                    f"{len(result.rows) - n_ok} failed"),
        ("started (UTC)", result.started),
        ("wall time", f"{result.wall_s:.1f} s ({result.wall_s / 60:.1f} min)"),
        ("machine", f"{m.get('cpu')}, {m.get('cpus_usable')} of {m.get('cpu_count')} cores "
                    f"usable, {num(m.get('memory_gib'), '.1f')} GiB, load at start "
                    f"{m.get('load_average_at_start')}"),
        ("OS, Python", f"{m.get('os')}, Python {m.get('python')}"),
        ("versions", ", ".join(f"{k} {v}" for k, v in pk.items() if v)),
        ("Mitsuba variant", ", ".join(variants) or "–"),
        ("git", f"{git.get('commit') or '–'}"
                f"{' (uncommitted changes)' if git.get('dirty') else ''}"),
    ]
