"""The displacement engines side by side on the same truth: accuracy, spatial resolution, speed.

Run as ``fslab bench engines --out DIR [--scale thesis|quick]``.
Every engine (:data:`fslab.reconstruct.displacements.ENGINES`) runs

- the thesis cases that tell engines apart (:data:`CASES`): the FS-SS waves OrX and
  OrY (amplitude, wavelength), both lenses (the largest error), the tank's droplet
  ripple (amplitude), and the OrY wave in physical mode (path tracer, sensor noise
  and blur); FCD on each case's checkerboard twin
  (:func:`fslab.benchmarks.suite.case_on_engine`), PIV and the flow on the dots;
- a wavelength sweep (:func:`resolution_cases`): the OrX wave at the scale's camera
  with amplitudes ``A = A20 (lambda / 20 mm)^2``, so that the displacement's gradient
  (about 0.1) is the same at every wavelength and only the engine's filtering
  changes; the spatial resolution is the shortest wavelength above which the
  amplitude stays within 5 % (:func:`spatial_resolution_mm`);
- the time of one FS-SS pair (the OrX wave's, on its own pattern), best of three, in
  this process.

A rendered image pair serves every engine on its pattern (the dots' runs are
rendered once for PIV and the flow). It writes ``DIR/engines.md``,
``DIR/engines.json`` and ``DIR/engines.png``; the runs go to
``DIR/runs/<dots|checkerboard>/<case>``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fslab.benchmarks.cases import CaseSpec, Method, run_case
from fslab.benchmarks.suite import BASE_RESOLUTION, BenchCase, case_on_engine, get_suite
from fslab.benchmarks.suite.runner import reusable_run
from fslab.choices import COMPARISON_WAVELENGTHS_PX
from fslab.reconstruct.displacements import ENGINES

__all__ = ["CASES", "ComparisonCase", "resolution_cases", "run_command", "run_comparison",
           "spatial_resolution_mm", "time_engines", "write_comparison"]

#: The suite cases compared, each with the methods run on it.
CASES: dict[str, tuple[Method, ...]] = {
    "wave_orx_a10": ("fsss",), "wave_ory_a10": ("fsss",),
    "lens_convex": ("fsss", "stereo"), "lens_concave": ("fsss", "stereo"),
    "tank_droplet": ("fsss", "stereo"), "wave_ory_a10_phys": ("fsss",),
}
#: Wavelengths of the resolution sweep, in the scale's pixels (kept when at least two fit
#: the field of view).
SWEEP_WAVELENGTHS_PX: tuple[int, ...] = COMPARISON_WAVELENGTHS_PX
#: The sweep's amplitude at a 20 mm wavelength (mm): slope 0.047, a displacement gradient
#: of about 0.1 through the 20 mm Plexiglas (``h* = 6.6 mm``) at every wavelength.
SWEEP_A20_MM = 0.15
#: The amplitude error (%) within which a wavelength counts as resolved.
RESOLVED_PCT = 5.0


@dataclass(frozen=True)
class ComparisonCase:
    """One case of the comparison on one engine.

    Parameters
    ----------
    case : BenchCase
        The case, on ``engine`` (FCD's on its checkerboard twin).
    engine : str
    pattern : {"dots", "checkerboard"}
        The backdrop, which names the runs folder (cases on one pattern share runs).
    group : {"cases", "resolution"}
    wavelength_mm : float, optional
        The sweep's wavelength (resolution cases).
    """

    case: BenchCase
    engine: str
    pattern: str
    group: str
    wavelength_mm: float | None = None


def _pattern(engine: str) -> str:
    return "checkerboard" if engine == "fcd" else "dots"


def _restricted(case: BenchCase, methods: tuple[Method, ...]) -> BenchCase:
    return dataclasses.replace(case, spec=dataclasses.replace(case.spec, methods=methods))


def suite_cases(scale: str, engines: Sequence[str], names: Sequence[str] = tuple(CASES)
                ) -> list[ComparisonCase]:
    """The cases ``names`` of :data:`CASES` in the ``scale`` suite, on each engine."""
    unknown = [n for n in names if n not in CASES]
    if unknown:
        raise ValueError(f"cases {unknown!r}: allowed {', '.join(CASES)}")
    base = {c.name: c for c in get_suite(scale)}
    return [ComparisonCase(case_on_engine(_restricted(base[name], CASES[name]), e), e,
                           _pattern(e), "cases")
            for e in engines for name in names]


def resolution_cases(scale: str, engines: Sequence[str],
                     wavelengths_px: Sequence[int] = SWEEP_WAVELENGTHS_PX
                     ) -> list[ComparisonCase]:
    """The wavelength sweep: the scale's OrX FS-SS case at each of ``wavelengths_px``
    (converted to mm at the scale's camera), on each engine.

    The amplitude is ``SWEEP_A20_MM (lambda / 20 mm)^2``, so that the displacement's
    gradient stays the same; FCD's twin period follows the wave's (smaller)
    displacement down to its 8 px floor.
    """
    from fslab.render.scene import load_scene

    orx = next(c for c in get_suite(scale) if c.name == "wave_orx_a10")
    orx = _restricted(orx, ("fsss",))
    scene = load_scene(orx.spec.scene_path(), overrides=orx.spec.overrides,
                       resolution_px=orx.spec.resolution_px)
    mm_px = scene.cameras.mm_per_px
    field_mm = mm_px * scene.cameras.resolution_px
    out: list[ComparisonCase] = []
    for lam_px in wavelengths_px:
        lam = round(lam_px * mm_px, 4)
        if 2 * lam > field_mm:
            continue
        amp = SWEEP_A20_MM * (lam / 20.0) ** 2
        spec = dataclasses.replace(
            orx.spec, name=f"res_{lam_px:03d}px",
            overrides=(*orx.spec.overrides, f"interface.wavelength_mm={lam:g}",
                       f"interface.amplitude_mm={amp:.6g}"),
            params={**orx.spec.params, "wavelength_px": lam_px, "wavelength_mm": lam})
        case = dataclasses.replace(orx, spec=spec, thesis=(),
                                   title=f"OrX wave, lambda {lam:g} mm ({lam_px} px), "
                                         f"A {amp:.3g} mm")
        out += [ComparisonCase(case_on_engine(case, e), e, _pattern(e), "resolution", lam)
                for e in engines]
    return out


def spatial_resolution_mm(wavelengths_mm: Sequence[float], amplitude_error_pct: Sequence[float],
                          *, within_pct: float = RESOLVED_PCT) -> tuple[float | None, bool]:
    """The shortest wavelength above which every amplitude error is within ``within_pct``.

    Parameters
    ----------
    wavelengths_mm, amplitude_error_pct : sequence of float
        The sweep (any order; a NaN error counts as not resolved).
    within_pct : float

    Returns
    -------
    (float or None, bool)
        The wavelength where the error crosses ``within_pct`` (linear in log
        wavelength between the shortest resolved and the next shorter one), and
        whether it is bounded: False when even the shortest is resolved (the
        value is then that wavelength, an upper bound). None when the longest is
        not resolved.

    Examples
    --------
    >>> res, bounded = spatial_resolution_mm([2, 4, 8, 16], [-40, -10, -2, -0.5])
    >>> round(res, 2), bounded  # 3/8 of the way from 8 to 4 mm in log wavelength
    (6.17, True)
    """
    order = np.argsort(np.asarray(wavelengths_mm, float))[::-1]
    lam = np.asarray(wavelengths_mm, float)[order]
    err = np.abs(np.asarray(amplitude_error_pct, float)[order])
    ok = np.isfinite(err) & (err <= within_pct)
    if lam.size == 0 or not ok[0]:
        return None, True
    last = int(np.argmin(ok)) - 1 if not ok.all() else lam.size - 1
    if last == lam.size - 1:
        return float(lam[last]), False
    a, b = lam[last], lam[last + 1]  # resolved, not resolved
    ea, eb = err[last], err[last + 1]
    if not np.isfinite(eb) or eb <= ea:
        return float(a), True
    t = (within_pct - ea) / (eb - ea)
    return float(math.exp(math.log(a) + t * (math.log(b) - math.log(a)))), True


def _time_pair(run_dir: Path, spec: CaseSpec, repeat: int) -> float:
    """Best-of-``repeat`` seconds of a case's engine on its run's FS-SS pair, with the
    settings FS-SS gives it."""
    from fslab.reconstruct.engines import displacements, engine_settings
    from fslab.reconstruct.fsss_run import FSSSRunSettings
    from fslab.reconstruct.piv import PIVSettings
    from fslab.reconstruct.runinputs import piv_validation, validation_fields
    from fslab.rundir import load_run

    run = load_run(run_dir)
    s = FSSSRunSettings(**spec.fsss)
    if s.window_px is None:
        raise ValueError("the timed case needs its FS-SS window")
    settings = engine_settings(s, PIVSettings(
        window_px=s.window_px, overlap=s.overlap, n_passes=s.n_passes,
        **validation_fields(piv_validation(run, s.validation))))
    ref, meas = run.image(s.camera, "flat_reference"), run.image(s.camera, "measurement")
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        displacements(settings, ref, meas)
        best = min(best, time.perf_counter() - t0)
    return best


def run_comparison(out_dir: str | Path, *, scale: str = "thesis",
                   engines: Sequence[str] = ENGINES, cases: Sequence[str] = tuple(CASES),
                   wavelengths_px: Sequence[int] = SWEEP_WAVELENGTHS_PX, reuse: bool = False,
                   progress: bool = True, repeat: int = 3) -> dict[str, Any]:
    """Run every comparison case on every engine, the sweep and the timing.

    Parameters
    ----------
    out_dir : str or Path
        Runs go to ``out_dir/runs/<pattern>/<case>``.
    scale : {"thesis", "quick"}
        The suite whose cameras and windows are used (2048 or 256 px).
    engines : sequence of str
    cases : sequence of str
        Which of :data:`CASES` (the timing needs ``wave_orx_a10``).
    wavelengths_px : sequence of int
        The resolution sweep's wavelengths (:func:`resolution_cases`).
    reuse : bool
        Reuse a finished run rendered from exactly the same scene (otherwise
        each pattern's case is rendered once, in this call).
    progress : bool
    repeat : int
        Timing repeats (best of).

    Returns
    -------
    dict
        ``rows`` (one per case, engine, method and estimator, with ``group``,
        ``pattern``), ``timing_s`` per engine, ``scale``, ``engines``, ``wall_s``.
    """
    from fslab.progress import progress_bar, stage

    bad = [e for e in engines if e not in ENGINES]
    if bad or not engines:
        raise ValueError(f"engines {list(engines)!r}: allowed {', '.join(ENGINES)}")
    root = Path(out_dir)
    items = [*suite_cases(scale, engines, cases),
             *resolution_cases(scale, engines, wavelengths_px)]
    if not items:
        raise ValueError("nothing to run: no case and no wavelength")
    t0 = time.perf_counter()
    rendered: set[tuple[str, str]] = set()
    rows: list[dict[str, Any]] = []
    bar = progress_bar(items, desc="engines", unit="case", enabled=progress)
    for item in bar:
        stage(bar, f"{item.case.name} ({item.engine}, {item.pattern})")
        runs = root / "runs" / item.pattern
        key = (item.pattern, item.case.name)
        again = key in rendered or (reuse and reusable_run(item.case.spec, runs)[0])
        for r in run_case(item.case.spec, runs, reuse=again, figures=False):
            rows.append({**r, "engine": item.engine, "pattern": item.pattern,
                         "group": item.group, "wavelength_mm": item.wavelength_mm})
        rendered.add(key)
    timing: dict[str, float | None] = {}
    if "wave_orx_a10" in cases:
        timing, failures = time_engines(root, scale=scale, engines=engines, repeat=repeat)
        rows += failures
    return {"scale": scale, "engines": list(engines), "rows": rows, "timing_s": timing,
            "timing_repeat": repeat, "resolution_px": BASE_RESOLUTION[scale],
            "wall_s": time.perf_counter() - t0}


def time_engines(out_dir: str | Path, *, scale: str = "thesis",
                 engines: Sequence[str] = ENGINES, repeat: int = 3
                 ) -> tuple[dict[str, float | None], list[dict[str, Any]]]:
    """Each engine's best-of-``repeat`` seconds on the OrX wave's FS-SS pair of its
    pattern, from the comparison's runs in ``out_dir/runs``.

    Returns
    -------
    (dict, list)
        Seconds per engine (None where it failed) and a failed row for each failure.
    """
    root = Path(out_dir)
    timing: dict[str, float | None] = {}
    failures: list[dict[str, Any]] = []
    for item in suite_cases(scale, engines, ("wave_orx_a10",)):
        run_dir = root / "runs" / item.pattern / item.case.name
        try:
            timing[item.engine] = _time_pair(run_dir, item.case.spec, repeat)
        except (ValueError, OSError) as exc:
            timing[item.engine] = None
            failures.append({"case": "timing", "engine": item.engine, "status": "failed",
                             "error": str(exc).splitlines()[0]})
    return timing, failures


# --------------------------------------------------------------------------- summary


def _pick(rows: Sequence[Mapping[str, Any]], case: str, engine: str, method: str,
          estimator: str, metric: str) -> float | None:
    for r in rows:
        if (r.get("case"), r.get("engine"), r.get("method"), r.get("estimator")) == (
                case, engine, method, estimator) and r.get("status") == "ok":
            v = r.get(metric)
            return None if v is None else float(v)
    return None


#: The headline rows: (label, case, method, estimator, metric).
HEADLINE: tuple[tuple[str, str, str, str, str], ...] = (
    ("OrX FS-SS amplitude error %", "wave_orx_a10", "fsss", "-", "amplitude_error_rel_pct"),
    ("OrX FS-SS wavelength error %", "wave_orx_a10", "fsss", "-", "wavelength_error_rel_pct"),
    ("OrY FS-SS amplitude error %", "wave_ory_a10", "fsss", "-", "amplitude_error_rel_pct"),
    ("OrY FS-SS wavelength error %", "wave_ory_a10", "fsss", "-", "wavelength_error_rel_pct"),
    ("OrY FS-SS amplitude error %, physical mode", "wave_ory_a10_phys", "fsss", "-",
     "amplitude_error_rel_pct"),
    ("OrY FS-SS wavelength error %, physical mode", "wave_ory_a10_phys", "fsss", "-",
     "wavelength_error_rel_pct"),
    ("convex lens, FS-SS, largest error mm", "lens_convex", "fsss", "-", "max_abs_error_mm"),
    ("convex lens, stereo dz, largest error mm", "lens_convex", "stereo", "dz",
     "max_abs_error_mm"),
    ("convex lens, stereo exact, largest error mm", "lens_convex", "stereo", "exact",
     "max_abs_error_mm"),
    ("concave lens, FS-SS, largest error mm", "lens_concave", "fsss", "-", "max_abs_error_mm"),
    ("concave lens, stereo dz, largest error mm", "lens_concave", "stereo", "dz",
     "max_abs_error_mm"),
    ("concave lens, stereo exact, largest error mm", "lens_concave", "stereo", "exact",
     "max_abs_error_mm"),
    ("tank droplet, FS-SS, amplitude error %", "tank_droplet", "fsss", "-",
     "amplitude_error_rel_pct"),
    ("tank droplet, stereo exact, amplitude error %", "tank_droplet", "stereo", "exact",
     "amplitude_error_rel_pct"),
    ("displacement RMS px, OrX FS-SS", "wave_orx_a10", "fsss", "-", "piv_rms_px"),
)


def _resolution(rows: Sequence[Mapping[str, Any]], engine: str
                ) -> tuple[list[float], list[float], float | None, bool]:
    pts = sorted((float(r["wavelength_mm"]), float(r["amplitude_error_rel_pct"])
                  if r.get("status") == "ok" and r.get("amplitude_error_rel_pct") is not None
                  else math.nan)
                 for r in rows if r.get("group") == "resolution" and r.get("engine") == engine)
    lam = [p[0] for p in pts]
    err = [p[1] for p in pts]
    res, bounded = spatial_resolution_mm(lam, err)
    return lam, err, res, bounded


def _fmt(v: float | None, spec: str = "+.3f") -> str:
    return "–" if v is None or not math.isfinite(v) else format(v, spec)


def _markdown(doc: Mapping[str, Any], command: str) -> str:
    engines = list(doc["engines"])
    rows = doc["rows"]
    head = "| what | " + " | ".join(engines) + " |"
    rule = "|---|" + "---|" * len(engines)
    lines = ["# Displacement engines on the same truth", "",
             f"`{command}`: {doc['scale']} scale ({doc['resolution_px']} px), "
             f"{doc['wall_s'] / 60:.0f} min on this machine. Errors are reconstructed minus "
             "exact; FCD runs on each case's checkerboard twin (its period in the table "
             "below), PIV and the flow on the random dots.", "", "## Headline", "", head, rule]
    for label, case, method, est, metric in HEADLINE:
        vals = [_pick(rows, case, e, method, est, metric) for e in engines]
        spec = "+.3f" if metric.endswith("pct") else ".4f"
        lines.append(f"| {label} | " + " | ".join(_fmt(v, spec) for v in vals) + " |")
    res_cells, time_cells = [], []
    for e in engines:
        _, _, res, bounded = _resolution(rows, e)
        res_cells.append("–" if res is None else (f"{res:.2f}" if bounded else f"<= {res:.2f}"))
        t = doc["timing_s"].get(e)
        time_cells.append(_fmt(t, ".2f"))
    lines.append("| spatial resolution mm (amplitude within 5 %) | " + " | ".join(res_cells)
                 + " |")
    lines.append(f"| seconds per {doc['resolution_px']} px FS-SS pair (best of "
                 f"{doc['timing_repeat']}) | " + " | ".join(time_cells) + " |")
    if doc.get("timing_command"):
        lines += ["", f"Timed again by `{doc['timing_command']}`, on the same runs."]
    lines += ["", "![engines](engines.png)", "", "## Resolution sweep", "",
              "The OrX wave at the scale's camera, amplitude "
              f"{SWEEP_A20_MM:g} mm x (lambda / 20 mm)^2 (the same displacement gradient at "
              "every wavelength); FS-SS's amplitude error in %.", "",
              "| wavelength mm | " + " | ".join(engines) + " |", rule]
    sweeps = {e: _resolution(rows, e) for e in engines}
    for i, lam in enumerate(sweeps[engines[0]][0]):
        lines.append(f"| {lam:g} | " + " | ".join(
            _fmt(sweeps[e][1][i] if i < len(sweeps[e][1]) else None, "+.2f")
            for e in engines) + " |")
    lines += ["", "## Every row", "",
              "| case | engine | method | status | amplitude % | wavelength % | mean height % "
              "| largest mm | RMS mm | displacement RMS px | checkerboard period mm |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r.get("case") == "timing":
            continue
        meth = r.get("method", "") + ("" if r.get("estimator") in ("-", None)
                                      else "/" + str(r["estimator"]))
        status = r.get("status", "") if r.get("status") == "ok" else \
            f"{r.get('status')}: {r.get('error', '')}"
        lines.append(
            f"| {r.get('case')} | {r.get('engine')} | {meth} | {status} | "
            f"{_fmt(r.get('amplitude_error_rel_pct'), '+.3f')} | "
            f"{_fmt(r.get('wavelength_error_rel_pct'), '+.3f')} | "
            f"{_fmt(r.get('mean_height_error_rel_pct'), '+.3f')} | "
            f"{_fmt(r.get('max_abs_error_mm'), '.4f')} | {_fmt(r.get('rms_error_mm'), '.4f')} | "
            f"{_fmt(r.get('piv_rms_px'), '.4f')} | {_fmt(r.get('pattern_period_mm'), 'g')} |")
    return "\n".join(lines) + "\n"


def plot_comparison(doc: Mapping[str, Any], path: Path) -> Path:
    """The resolution sweep (amplitude error against wavelength, per engine) beside the
    headline errors (per engine, log scale); drawn by
    :func:`fslab.benchmarks.report.cost_figures.draw_comparison`."""
    from fslab.benchmarks.report.cost_figures import draw_comparison

    engines = list(doc["engines"])
    rows = doc["rows"]
    sweep = {e: _resolution(rows, e)[:3] for e in engines}
    picks = [h for h in HEADLINE if h[4] in ("amplitude_error_rel_pct", "max_abs_error_mm")]
    bars = {e: [abs(_pick(rows, c, e, m, est, met) or math.nan) for _, c, m, est, met in picks]
            for e in engines}
    return draw_comparison(sweep, RESOLVED_PCT, bars,
                           [p[0].replace(" error", "") for p in picks], path)


def write_comparison(doc: Mapping[str, Any], out_dir: str | Path, command: str = ""
                     ) -> list[Path]:
    """Write ``engines.md``, ``engines.json`` and ``engines.png`` into ``out_dir``."""
    from fslab.rundir.jsonio import jsonable

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "engines.md", out / "engines.json"]
    paths[0].write_text(_markdown(doc, command))
    paths[1].write_text(json.dumps(jsonable({**doc, "command": command}), indent=1,
                                   default=str) + "\n")
    with np.errstate(all="ignore"):
        paths.append(plot_comparison(doc, out / "engines.png"))
    return paths


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench engines`` (:mod:`fslab.cli.bench_tools`); returns the exit
    status.

    Raises
    ------
    ValueError
        A bad option, or (``--report-only``, ``--retime``) no ``engines.json`` to read.
    """
    if args.report_only or args.retime:
        flag = "--retime" if args.retime else "--report-only"
        try:
            doc = json.loads((args.out / "engines.json").read_text())
            if args.retime:
                timing, _ = time_engines(args.out, scale=doc["scale"], engines=doc["engines"],
                                         repeat=args.repeat)
                doc = {**doc, "timing_s": timing, "timing_repeat": args.repeat,
                       "timing_command": command}
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{flag}: {exc}") from None
        for path in write_comparison(doc, args.out, str(doc.get("command", command))):
            print(f"wrote {path}")
        return 0
    doc = run_comparison(args.out, scale=args.scale, engines=args.engines,
                         cases=args.cases, wavelengths_px=args.wavelengths_px,
                         reuse=args.reuse, progress=not args.quiet, repeat=args.repeat)
    for path in write_comparison(doc, args.out, command):
        print(f"wrote {path}")
    return 0
