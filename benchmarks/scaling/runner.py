"""The cost-growth run (every stage at every resolution) and its command line."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from fslab.benchmarks.scaling.children import ChildOutcome, run_child
from fslab.benchmarks.scaling.stages import (
    CAMERAS,
    DEFAULT_RESOLUTIONS_PX,
    DEFAULT_SCENE,
    MEMORY_METHOD,
    MIN_RESOLUTION_PX,
    PIV_PAIRS,
    RUN_ORDER,
    STAGES,
)
from fslab.benchmarks.scaling.summary import extrapolate_peak_mib, render_summary, write_scaling

__all__ = ["check_options", "run_command", "run_scaling"]

# --------------------------------------------------------------------------- options


def check_options(resolutions_px: Iterable[int], scene: str) -> tuple[tuple[int, ...], Path]:
    """The resolutions (sorted, each once) and the scene file, or a one-line error.

    Parameters
    ----------
    resolutions_px : iterable of int
        Sensor sizes N (N x N px), each at least :data:`MIN_RESOLUTION_PX`.
    scene : str
        A scene file or the name of a shipped scene; not a time series.

    Raises
    ------
    ValueError
        One line naming the bad value and what is allowed.

    Examples
    --------
    >>> check_options([1024, 512, 1024], "plexiglas_wave_orx")[0]
    (512, 1024)
    """
    from fslab.scenes import resolve_scene
    from fslab.tomlfile import read_toml

    given = list(resolutions_px)
    if not given:
        raise ValueError("--resolutions: give at least one sensor size in px")
    small = [n for n in given if n < MIN_RESOLUTION_PX]
    if small:
        raise ValueError(f"--resolutions {small[0]}: a sensor needs at least "
                         f"{MIN_RESOLUTION_PX} px (the PIV's 8 px windows, the target's dots)")
    try:
        path = resolve_scene(scene)
    except ValueError as exc:
        raise ValueError(f"--scene: {exc}".splitlines()[0]) from None
    try:
        series = "series" in read_toml(path, "scene file")
    except (OSError, ValueError) as exc:
        raise ValueError(f"--scene {scene}: {exc}".splitlines()[0]) from None
    if series:
        raise ValueError(f"--scene {scene}: a time series (its frames are reconstructed in "
                         "several processes); give a scene with one measurement")
    return tuple(sorted(set(given))), path


# --------------------------------------------------------------------------- the run


def _record(outcome: ChildOutcome, log: Path, work_s: float | None,
            details: Mapping[str, Any] | None = None) -> dict[str, Any]:
    rec: dict[str, Any] = {
        "status": "ok" if outcome.ok else "failed", "wall_s": outcome.wall_s,
        "cpu_s": outcome.cpu_s, "peak_rss_mib": outcome.peak_rss_mib,
        "rss_source": outcome.report.get("rss_source"),
        "wait4_maxrss_mib": outcome.wait4_maxrss_mib,
        "work_s": work_s if work_s is not None else outcome.report.get("seconds_s"),
        "details": dict(details or {}), "log": str(log)}
    if not outcome.ok:
        rec["error"] = outcome.error(log)
    return rec


def _skipped(reason: str) -> dict[str, Any]:
    return {"status": "skipped", "error": reason, "details": {}}


def _result_details(run_dir: Path, method: str) -> tuple[float | None, dict[str, Any]]:
    from fslab.rundir import load_run

    try:
        res = load_run(run_dir).result(method)
    except (OSError, ValueError) as exc:
        return None, {"result_error": str(exc).splitlines()[0]}
    errors = {name: est.metrics.get("amplitude_error_rel_pct")
              for name, est in res.estimators.items()}
    return res.seconds.get("total"), {
        "seconds": dict(res.seconds), "window_px": res.settings.get("window_px"),
        "estimators": {n: e.status for n, e in res.estimators.items()},
        "amplitude_error_rel_pct": errors}


def _available_mib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _stage(stage: str, n: int, scene_path: Path, root: Path, done: Mapping[str, Any], *,
           figures: bool) -> dict[str, Any]:
    """Run ``stage`` at sensor size ``n`` in its process; ``done``: the stages before it."""
    run_dir = root / "runs" / str(n)
    logs = root / "logs"
    log = logs / f"{n}_{stage}.log"
    if stage == "render":
        args = ["render", str(scene_path), "-o", str(run_dir), "--resolution", str(n),
                "--mode", "geometric", "--cameras", *CAMERAS, "--overwrite", "-q"]
        oc = run_child("cli", args, log)
        summary: dict[str, Any] = {}
        if oc.ok:
            from fslab.rundir import load_run

            summary = render_summary(load_run(run_dir).manifest.timings)
        return _record(oc, log, summary.get("total_s"), summary)
    if stage == "truth":
        oc = run_child("truth", {"scene": str(scene_path), "resolution_px": n}, log)
        own = oc.report.get("result", {})
        render = done["render"]
        manifest_s = render["details"].get("truth_s") if render["status"] == "ok" else None
        return _record(oc, log, manifest_s if manifest_s is not None else own.get("work_s"),
                       {"manifest_truth_s": manifest_s,
                        "manifest_camera_s": render["details"].get("truth_camera_s"),
                        "standalone_trace_s": own.get("work_s"),
                        "standalone_camera_s": own.get("trace_s")})
    if stage in ("fsss", "stereo"):
        if done["render"]["status"] != "ok":
            return _skipped("no run: the render failed")
        args = ["reconstruct", str(run_dir), "--method", stage, "-q",
                *([] if figures else ["--no-figures"])]
        oc = run_child("cli", args, log)
        total, details = _result_details(run_dir, stage) if oc.ok else (None, {})
        return _record(oc, log, total, details)
    if not any(done[m]["status"] == "ok" for m, _ in PIV_PAIRS):
        return _skipped("no reconstruction to take the PIV settings from")
    inputs = root / "piv-inputs" / str(n)
    prep_log = logs / f"{n}_piv_inputs.log"
    try:
        prep = run_child("piv_inputs", {"run": str(run_dir), "out": str(inputs)}, prep_log)
        if not prep.ok:
            return _record(prep, prep_log, None)
        oc = run_child("piv", {"run": str(run_dir), "inputs": str(inputs)}, log)
    finally:
        shutil.rmtree(inputs, ignore_errors=True)
    own = oc.report.get("result", {})
    return _record(oc, log, own.get("work_s"), {"pair_s": own.get("pair_s"),
                                                "vectors": own.get("vectors"),
                                                "inputs_wall_s": prep.wall_s})


def _resolution(n: int, scene_path: Path, root: Path, *, figures: bool,
                bar: Any) -> dict[str, dict[str, Any]]:
    """Every stage at sensor size ``n``, shown on the progress bar ``bar``."""
    from fslab.progress import stage as say_stage

    stages: dict[str, dict[str, Any]] = {}
    for stage in RUN_ORDER:
        say_stage(bar, f"{n} px {stage}")
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
        stages[stage] = _stage(stage, n, scene_path, root, stages, figures=figures)
        stages[stage]["details"]["load_1min_before"] = load
        if stages[stage]["status"] == "failed":
            bar.write(f"scaling: {n} px {stage} failed: {stages[stage].get('error', '')}")
        bar.update()
    return {stage: stages[stage] for stage in STAGES}


def run_scaling(out_dir: str | Path, *, resolutions_px: Sequence[int] = DEFAULT_RESOLUTIONS_PX,
                scene: str = DEFAULT_SCENE, keep_runs: bool = False, figures: bool = True,
                progress: bool = True, command: str = "") -> dict[str, Any]:
    """Render and reconstruct ``scene`` at each resolution and measure every stage.

    Parameters
    ----------
    out_dir : str or Path
        Runs go to ``out_dir/runs/<N>/``, each process's output to ``out_dir/logs/``.
    resolutions_px : sequence of int
        Sensor sizes N (N x N px, the scene's field of view).
    scene : str
        Scene file or shipped scene name (not a time series).
    keep_runs : bool
        Keep ``out_dir/runs/<N>/`` (otherwise each is deleted after its resolution).
    figures : bool
        Let the reconstructions draw their figures (as ``fslab reconstruct`` does).
    progress : bool
        A progress bar over the stages.
    command : str
        The command line, recorded.

    Returns
    -------
    dict
        ``scene``, ``resolutions_px``, ``rows`` (per resolution: ``resolution_px``,
        ``pixels_px``, ``stages``: per stage ``status``, ``work_s``, ``wall_s``,
        ``cpu_s``, ``peak_rss_mib``, ``wait4_maxrss_mib``, ``details``), ``startup``
        (per stage), ``machine``, ``memory_method``, ``wall_s``.

    Raises
    ------
    ValueError
        A bad resolution or scene (:func:`check_options`), before anything runs.
    """
    from fslab.benchmarks.suite.machine import machine_info
    from fslab.progress import progress_bar
    from fslab.progress import stage as say_stage

    sizes, scene_path = check_options(resolutions_px, scene)
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    doc: dict[str, Any] = {"scene": scene_path.stem, "scene_file": str(scene_path),
                           "resolutions_px": list(sizes), "cameras": list(CAMERAS),
                           "mode": "geometric", "figures": figures, "command": command,
                           "memory_method": MEMORY_METHOD, "machine": machine_info(root),
                           "startup": {}, "rows": []}
    total = len(STAGES) + len(sizes) * len(RUN_ORDER)
    with progress_bar(total=total, desc="scaling", unit="stage", enabled=progress) as bar:
        for stage in STAGES:
            say_stage(bar, f"start-up {stage}")
            log = root / "logs" / f"startup_{stage}.log"
            doc["startup"][stage] = _record(run_child("startup", {"stage": stage}, log),
                                            log, None)
            bar.update()
        for n in sizes:
            predicted = extrapolate_peak_mib(doc, n) if doc["rows"] else {}
            free = _available_mib()
            if predicted and free is not None and max(predicted.values()) > free:
                bar.write(f"scaling: warning: {n} px may need about "
                          f"{max(predicted.values()) / 1024:.1f} GiB, more than the "
                          f"{free / 1024:.1f} GiB available")
            stages = _resolution(n, scene_path, root, figures=figures, bar=bar)
            doc["rows"].append({"resolution_px": n, "pixels_px": n * n, "stages": stages})
            if not keep_runs:
                shutil.rmtree(root / "runs" / str(n), ignore_errors=True)
    for folder in (root / "runs", root / "piv-inputs"):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    doc["wall_s"] = time.perf_counter() - t0
    return doc


# --------------------------------------------------------------------------- command line


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench scaling`` (:mod:`fslab.cli.bench_tools`); returns the exit
    status: 0 when every stage ran, 1 when one failed (the report is still written).

    Raises
    ------
    ValueError
        A bad resolution or scene (:func:`check_options`), or no ``scaling.json`` to
        report from.
    """
    if args.report_only:
        try:
            doc = json.loads((args.out / "scaling.json").read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"--report-only: {exc}") from None
        for path in write_scaling(doc, args.out):
            print(f"wrote {path}")
        return 0
    doc = run_scaling(args.out, resolutions_px=args.resolutions, scene=args.scene,
                      keep_runs=args.keep_runs, figures=not args.no_figures,
                      progress=not args.quiet, command=command)
    for path in write_scaling(doc, args.out):
        print(f"wrote {path}")
    failed = [f"{r['resolution_px']} px {s}" for r in doc["rows"]
              for s, c in r["stages"].items() if c.get("status") != "ok"]
    if failed:
        print(f"fslab bench scaling: {len(failed)} stage(s) did not run: {', '.join(failed)}",
              file=sys.stderr)
        return 1
    return 0
