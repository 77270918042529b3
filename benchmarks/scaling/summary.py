"""What a cost-growth result says: the render's numbers, the growth exponents, the memory
model and its extrapolation, the tables, the Markdown report and the figure.

Every function here reads the result document (:func:`fslab.benchmarks.scaling.run_scaling`)
and runs nothing; :func:`plot_scaling` and :func:`write_scaling` write files.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fslab.benchmarks.scaling.stages import MEMORY_METHOD, STAGES, TITLES

__all__ = ["EXPONENT_TABLE_TEXT", "STAGE_TABLE_TEXT", "exponent_table", "extrapolate_peak_mib",
           "growth_exponent", "memory_model", "plot_scaling", "render_summary", "scaling_markdown",
           "stage_exponents", "stage_table", "write_scaling"]


def render_summary(timings: Mapping[str, Any]) -> dict[str, Any]:
    """The render's numbers from a manifest's ``timings``.

    Returns
    -------
    dict
        ``total_s``, ``images`` (count), ``rendered`` (not from a cache),
        ``per_image_s`` (mean over the rendered images; None if none), ``max_image_s``,
        ``median_image_s`` (the first image also pays for the JIT's start), ``image_s``
        (by ``camera/image``), ``truth_s`` (sum of ``truth_<camera>_s``, None if none)
        and ``truth_camera_s``.

    Examples
    --------
    >>> t = {"images": {"vertical/reference": {"seconds": 2.0, "cached": False},
    ...                 "left/reference": {"seconds": 4.0, "cached": False}},
    ...      "truth_vertical_s": 1.5, "total_s": 9.0}
    >>> s = render_summary(t)
    >>> s["images"], s["per_image_s"], s["truth_s"]
    (2, 3.0, 1.5)
    """
    images = {k: v for k, v in dict(timings.get("images", {})).items()
              if isinstance(v, Mapping)}
    rendered = [float(v["seconds"]) for v in images.values() if not v.get("cached")]
    truth = {k[len("truth_"):-len("_s")]: float(v) for k, v in timings.items()
             if k.startswith("truth_") and k.endswith("_s")}
    return {"total_s": timings.get("total_s"), "images": len(images),
            "rendered": len(rendered),
            "per_image_s": sum(rendered) / len(rendered) if rendered else None,
            "max_image_s": max(rendered) if rendered else None,
            "median_image_s": statistics.median(rendered) if rendered else None,
            "image_s": {k: float(v["seconds"]) for k, v in images.items()},
            "truth_s": sum(truth.values()) if truth else None, "truth_camera_s": truth}


def growth_exponent(pixels_px: Sequence[float], values: Sequence[float | None]
                    ) -> float | None:
    """The log-log slope of ``values`` against ``pixels_px`` between the two largest.

    Parameters
    ----------
    pixels_px : sequence of float
        Pixel counts (any order).
    values : sequence of float or None
        The cost at each; a missing or non-positive value gives no slope.

    Returns
    -------
    float or None
        ``log(v2 / v1) / log(p2 / p1)`` for the two largest pixel counts p1 < p2:
        1 grows like the pixel count (2 in the sensor size N); None when there are
        fewer than two distinct counts or a value is missing.

    Examples
    --------
    >>> growth_exponent([512**2, 1024**2], [10.0, 40.0])
    1.0
    >>> round(growth_exponent([1, 4, 16], [5.0, 2.0, 16.0]), 6)
    1.5
    """
    pts = sorted(zip(pixels_px, values, strict=True), key=lambda pv: pv[0])
    if len(pts) < 2:
        return None
    (p1, v1), (p2, v2) = pts[-2], pts[-1]
    if v1 is None or v2 is None or not (v1 > 0 and v2 > 0 and p2 > p1 > 0):
        return None
    if not (math.isfinite(v1) and math.isfinite(v2)):
        return None
    return math.log(v2 / v1) / math.log(p2 / p1)


def _ok_value(stage: Mapping[str, Any] | None, key: str) -> float | None:
    if not stage or stage.get("status") != "ok":
        return None
    v = stage.get(key)
    return None if v is None else float(v)


def _points(rows: Sequence[Mapping[str, Any]], stage: str, key: str
            ) -> list[tuple[int, float]]:
    """(sensor size, value) of ``stage`` where it ran and ``key`` is positive."""
    out: list[tuple[int, float]] = []
    for r in rows:
        v = _ok_value(r["stages"].get(stage), key)
        if v is not None and v > 0:
            out.append((int(r["resolution_px"]), v))
    return out


def _above(value: float | None, base: float | None) -> float | None:
    if value is None or base is None or value <= base:
        return None
    return value - base


def stage_exponents(doc: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Each stage's growth exponents between the two largest resolutions of ``doc``.

    Returns
    -------
    dict
        Per stage: ``time`` (the stage's own time), ``wall`` (its process from start to
        exit), ``cpu`` (its process's CPU time), ``memory`` (peak RSS),
        ``memory_above_startup`` (peak RSS less the stage's start-up), each an exponent
        in pixels (None where it cannot be fitted), and
        ``between_px``: the two sensor sizes. ``render_per_image`` too (time only).
    """
    rows = sorted(doc.get("rows", []), key=lambda r: r["resolution_px"])
    pixels = [float(r["resolution_px"]) ** 2 for r in rows]
    between = [r["resolution_px"] for r in rows[-2:]] if len(rows) >= 2 else []
    startup = doc.get("startup", {})
    out: dict[str, dict[str, Any]] = {}
    for stage in STAGES:
        cells = [r["stages"].get(stage) for r in rows]
        base = _ok_value(startup.get(stage), "peak_rss_mib")
        out[stage] = {
            "time": growth_exponent(pixels, [_ok_value(c, "work_s") for c in cells]),
            "wall": growth_exponent(pixels, [_ok_value(c, "wall_s") for c in cells]),
            "cpu": growth_exponent(pixels, [_ok_value(c, "cpu_s") for c in cells]),
            "memory": growth_exponent(pixels, [_ok_value(c, "peak_rss_mib") for c in cells]),
            "memory_above_startup": growth_exponent(
                pixels, [_above(_ok_value(c, "peak_rss_mib"), base) for c in cells]),
            "between_px": between,
        }
    per_image = [(_ok_value(r["stages"].get("render"), "work_s") is not None
                  and r["stages"]["render"].get("details", {}).get("per_image_s")) or None
                 for r in rows]
    out["render_per_image"] = {"time": growth_exponent(pixels, per_image),
                               "between_px": between}
    return out


def memory_model(doc: Mapping[str, Any], stage: str) -> tuple[float, float] | None:
    """``stage``'s peak memory as a fixed part and a part proportional to the pixels.

    Through the two largest resolutions measured: ``peak = fixed + per_mpx * Mpx``
    (the per-pixel part not below 0); with one resolution, the fixed part is the stage's
    start-up. None when the stage ran nowhere.

    Returns
    -------
    (float, float) or None
        ``fixed_mib``, ``mib_per_mpx``.

    Examples
    --------
    >>> doc = {"rows": [{"resolution_px": n, "stages": {"render": {
    ...     "status": "ok", "peak_rss_mib": 100.0 + 50.0 * n * n / 1e6}}}
    ...     for n in (1000, 2000)]}
    >>> [round(v, 9) for v in memory_model(doc, "render")]
    [100.0, 50.0]
    """
    rows = sorted(doc.get("rows", []), key=lambda r: r["resolution_px"])
    measured = _points(rows, stage, "peak_rss_mib")
    if not measured:
        return None
    if len(measured) >= 2:
        (n1, m1), (n2, m2) = measured[-2:]
        per = max((m2 - m1) / ((n2 * n2 - n1 * n1) / 1e6), 0.0)
        return m2 - per * n2 * n2 / 1e6, per
    n, peak = measured[-1]
    base = _ok_value(doc.get("startup", {}).get(stage), "peak_rss_mib") or 0.0
    base = min(base, peak)
    return base, (peak - base) / (n * n / 1e6)


def extrapolate_peak_mib(doc: Mapping[str, Any], resolution_px: int) -> dict[str, float]:
    """Each stage's peak memory at ``resolution_px`` by :func:`memory_model`.

    Examples
    --------
    >>> doc = {"rows": [{"resolution_px": 1024, "stages": {"render": {
    ...     "status": "ok", "peak_rss_mib": 300.0}}}],
    ...     "startup": {"render": {"status": "ok", "peak_rss_mib": 100.0}}}
    >>> extrapolate_peak_mib(doc, 2048)
    {'render': 900.0}
    """
    out: dict[str, float] = {}
    for stage in STAGES:
        model = memory_model(doc, stage)
        if model is not None:
            out[stage] = model[0] + model[1] * resolution_px**2 / 1e6
    return out


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return format(v, spec)


def _cell(stage: Mapping[str, Any] | None, key: str, spec: str) -> str:
    if not stage:
        return "–"
    if stage.get("status") != "ok":
        return str(stage.get("status", "–"))
    return _fmt(stage.get(key), spec)


#: What the stage table's numbers are.
STAGE_TABLE_TEXT = (
    "Each stage ran in its own process; **s** is the stage's own time (the render and the "
    "truth: the manifest's `timings`; PIV: the `piv` calls on the vertical flat_reference "
    "-> measurement and the left reference -> measurement pairs; FS-SS, stereo: "
    "`result.json` `seconds.total`), **MiB** its process's peak resident memory (VmHWM). "
    "The truth's time is traced inside the render; its memory is the same trace run on "
    "its own.")
#: What the exponent table's numbers are.
EXPONENT_TABLE_TEXT = (
    "Slope in log-log against the pixel count (in the sensor size N: twice that). Pixel "
    "count growth alone gives **1 in pixels = 2 in N**.")


def _md_table(head: Sequence[str], cells: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head),
            *("| " + " | ".join(row) + " |" for row in cells)]


def stage_table(doc: Mapping[str, Any]) -> tuple[list[str], list[list[str]]]:
    """The table's header and a row per resolution: each stage's time and peak memory,
    the render's image count and seconds per image."""
    rows = sorted(doc.get("rows", []), key=lambda r: r["resolution_px"])
    head = ["N px", "Mpx"]
    for stage in STAGES:
        head += [f"{TITLES[stage]} s", f"{TITLES[stage]} MiB"]
        if stage == "render":
            head += ["images", "s/image"]
    out = []
    for r in rows:
        st = r["stages"]
        cells = [str(r["resolution_px"]), _fmt(r["resolution_px"] ** 2 / 1e6, ".3g")]
        for stage in STAGES:
            c = st.get(stage)
            cells += [_cell(c, "work_s", ".3g"), _cell(c, "peak_rss_mib", ".0f")]
            if stage == "render":
                d = (c or {}).get("details", {})
                ok = bool(c) and c.get("status") == "ok"
                cells += [_fmt(d.get("images") if ok else None, "d"),
                          _fmt(d.get("per_image_s") if ok else None, ".3g")]
        out.append(cells)
    return head, out


def exponent_table(doc: Mapping[str, Any]) -> tuple[str, list[str], list[list[str]]]:
    """Title, header and rows of the growth exponents between the two largest resolutions,
    with each stage's memory model (fixed part, part per megapixel)."""
    fits = doc.get("exponents") or stage_exponents(doc)
    between = fits.get("render", {}).get("between_px") or []
    title = "Growth exponents" + (f" between {between[0]} and {between[1]} px"
                                  if len(between) == 2 else "")
    head = ["stage", "time", "time in N", "process wall", "process CPU", "peak memory",
            "memory above start-up", "fixed MiB", "MiB per Mpx"]
    out = []
    for stage in (*STAGES, "render_per_image"):
        f = fits.get(stage, {})
        t = f.get("time")
        model = memory_model(doc, stage) if stage in STAGES else None
        out.append([TITLES.get(stage, "render, per image"), _fmt(t, ".2f"),
                    _fmt(None if t is None else 2 * t, ".2f"), _fmt(f.get("wall"), ".2f"),
                    _fmt(f.get("cpu"), ".2f"), _fmt(f.get("memory"), ".2f"),
                    _fmt(f.get("memory_above_startup"), ".2f"),
                    _fmt(None if model is None else model[0], ".0f"),
                    _fmt(None if model is None else model[1], ".0f")])
    return title, head, out


def scaling_markdown(doc: Mapping[str, Any]) -> str:
    """The report: the table (a row per resolution), the process times and the exponents.

    Parameters
    ----------
    doc : mapping
        What :func:`fslab.benchmarks.scaling.run_scaling` returns (``DIR/scaling.json``).
    """
    rows = sorted(doc.get("rows", []), key=lambda r: r["resolution_px"])
    head, cells = stage_table(doc)
    lines = [f"# Cost growth with the sensor resolution: {doc.get('scene', '')}", "",
             f"`{doc.get('command', '')}`", "", STAGE_TABLE_TEXT, "",
             *_md_table(head, cells)]
    startup = doc.get("startup", {})
    lines += ["", "Each process from start to exit (s; interpreter start-up and imports "
              "included) and its CPU time; the start-up row imports what the stage imports "
              "and does nothing else.", "",
              "| N px | " + " | ".join(f"{TITLES[s]} wall s | {TITLES[s]} CPU s"
                                       for s in STAGES) + " |",
              "|" + "---:|" * (1 + 2 * len(STAGES))]
    for label, cells_by_stage in ([("start-up", startup)]
                                  + [(str(r["resolution_px"]), r["stages"]) for r in rows]):
        row = [label]
        for stage in STAGES:
            c = cells_by_stage.get(stage)
            row += [_cell(c, "wall_s", ".3g"), _cell(c, "cpu_s", ".3g")]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "Start-up peak memory (MiB): " + ", ".join(
        f"{TITLES[s]} {_cell(startup.get(s), 'peak_rss_mib', '.0f')}" for s in STAGES), ""]
    lines += ["PIV per pair (s) and stereo's own PIV time (both cameras, `result.json` "
              "`seconds.piv`):", "", "| N px | FS-SS vertical | stereo left | stereo's PIV |",
              "|---:|---:|---:|---:|"]
    for r in rows:
        pair = (r["stages"].get("piv") or {}).get("details", {}).get("pair_s", {})
        own = (r["stages"].get("stereo") or {}).get("details", {}).get("seconds", {})
        lines.append(f"| {r['resolution_px']} | {_fmt(pair.get('fsss/vertical'), '.3g')} | "
                     f"{_fmt(pair.get('stereo/left'), '.3g')} | {_fmt(own.get('piv'), '.3g')} |")
    title, head, cells = exponent_table(doc)
    lines += ["", f"## {title}", "", EXPONENT_TABLE_TEXT, "", *_md_table(head, cells)]
    if rows:
        target = 4096 if rows[-1]["resolution_px"] < 4096 else 2 * rows[-1]["resolution_px"]
        peaks = extrapolate_peak_mib(doc, target)
        if peaks:
            lines += ["", "The memory's fixed part and its part per pixel: a line through "
                          "the two largest resolutions (peak = fixed + MiB per Mpx x Mpx). "
                          f"Extrapolated peak at {target} px: " + ", ".join(
                              f"{TITLES[s]} {v / 1024:.2g} GiB" for s, v in peaks.items())
                      + "."]
    machine = doc.get("machine", {})
    if machine:
        loads = [c["details"]["load_1min_before"] for r in rows for c in r["stages"].values()
                 if c.get("details", {}).get("load_1min_before") is not None]
        load = statistics.median(loads) if loads else None
        cores = machine.get("cpus_usable") or machine.get("cpu_count")
        shared = (": above the core count, other work shared the CPUs and the times are "
                  "upper bounds" if load is not None and cores and load > cores else "")
        lines += ["", f"Machine: {machine.get('cpu', '')}, {cores} cores usable, "
                      f"{_fmt(machine.get('memory_gib'), '.1f')} GiB; 1-min load average "
                      f"before the stages (median) {_fmt(load, '.1f')}{shared}."]
    failed = [f"{r['resolution_px']} px {s}: {c.get('error', '')}" for r in rows
              for s, c in r["stages"].items() if c.get("status") == "failed"]
    if failed:
        lines += ["", "Failed stages:", "", *(f"- {f}" for f in failed)]
    lines += ["", f"Memory: {doc.get('memory_method', MEMORY_METHOD)}."]
    return "\n".join(lines) + "\n"


def plot_scaling(doc: Mapping[str, Any], path: Path) -> Path:
    """Two log-log panels against the pixel count: each stage's time and its peak memory,
    with a slope-1 reference (cost proportional to the pixel count); drawn by
    :func:`fslab.benchmarks.report.cost_figures.draw_scaling`."""
    from fslab.benchmarks.report.cost_figures import draw_scaling

    rows = sorted(doc.get("rows", []), key=lambda r: r["resolution_px"])
    panels = {label: {TITLES[stage]: _points(rows, stage, key) for stage in STAGES}
              for key, label in (("work_s", "time [s]"),
                                 ("peak_rss_mib", "peak memory (RSS) [MiB]"))}
    per_image = [(int(r["resolution_px"]), float(d["per_image_s"])) for r in rows
                 if (r["stages"].get("render") or {}).get("status") == "ok"
                 and (d := r["stages"]["render"].get("details", {})).get("per_image_s")]
    return draw_scaling(panels, per_image, [int(r["resolution_px"]) for r in rows],
                        str(doc.get("scene", "")), path)


def write_scaling(doc: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write ``scaling.json``, ``scaling.md`` and ``scaling.png`` into ``out_dir``."""
    from fslab.rundir.jsonio import jsonable

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    full = {**doc, "exponents": stage_exponents(doc)}
    paths = [out / "scaling.json", out / "scaling.md"]
    paths[0].write_text(json.dumps(jsonable(full), indent=1, default=str) + "\n")
    paths[1].write_text(scaling_markdown(full))
    paths.append(plot_scaling(full, out / "scaling.png"))
    return paths
