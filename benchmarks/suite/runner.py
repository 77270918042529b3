"""Running a suite: every case in this process or a process pool, with its time and peak RSS."""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fslab.benchmarks.cases import CaseSpec, run_case
from fslab.benchmarks.suite.catalogue import BASE_RESOLUTION, BenchCase
from fslab.benchmarks.suite.machine import machine_info
from fslab.benchmarks.suite.peer import peer_performance
from fslab.lifeline import worker_start
from fslab.rundir.atomic import make_folder

__all__ = ["SuiteResult", "reusable_run", "run_suite"]


@dataclass(frozen=True)
class SuiteResult:
    """Everything one suite run produced (what :mod:`fslab.benchmarks.report` writes).

    Parameters
    ----------
    suite : str
        ``thesis``, ``quick`` or a custom label.
    resolution_px : int or None
        ``--resolution`` (None: each suite's own size).
    cases : tuple of BenchCase
        The cases, in order.
    rows : tuple of dict
        One row per case, method and estimator (see
        :func:`fslab.benchmarks.cases.run_case`), with ``case_wall_s`` and
        ``peak_rss_mb`` added.
    case_stats : dict
        Per case: ``wall_s`` (end to end), ``peak_rss_mb`` and ``rss_start_mb``
        (sampled resident memory of the process running it), ``reused``, and
        ``render`` (images, seconds per image, camera rays per second, from the
        run's manifest).
    performance : dict
        ``piv_vs_openpiv``: fslab and OpenPIV on the same rendered pairs.
    machine : dict
        Host, CPU, memory, Python and package versions, git commit.
    started : str
        ISO time stamp (UTC).
    wall_s : float
        Whole run, seconds.
    out_dir : str
        Report folder (runs are in ``out_dir/runs``).
    command : str
        The command line that made it.
    engine : str
        The displacement engine every method ran on.
    """

    suite: str
    resolution_px: int | None
    cases: tuple[BenchCase, ...]
    rows: tuple[dict[str, Any], ...]
    case_stats: dict[str, dict[str, Any]]
    performance: dict[str, Any]
    machine: dict[str, Any]
    started: str
    wall_s: float
    out_dir: str
    command: str = ""
    engine: str = "piv"

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The failed rows."""
        return [r for r in self.rows if r.get("status") != "ok"]


def _rss_mb() -> float | None:
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return None


@contextlib.contextmanager
def _peak_rss(interval_s: float = 0.05) -> Iterator[dict[str, float | None]]:
    """Sample this process's resident memory while the block runs (MiB).

    Yields a dict that holds ``start_mb`` and, after the block, ``peak_mb``
    (the largest sample; on systems without ``/proc``, the process's
    lifetime peak from :func:`resource.getrusage`).
    """
    box: dict[str, float | None] = {"start_mb": _rss_mb(), "peak_mb": None}
    peak = [box["start_mb"] or 0.0]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(interval_s):
            v = _rss_mb()
            if v is not None and v > peak[0]:
                peak[0] = v

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield box
    finally:
        stop.set()
        thread.join()
        end = _rss_mb()
        if box["start_mb"] is None or end is None:
            try:
                import resource

                box["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            except (ImportError, OSError):
                box["peak_mb"] = None
        else:
            box["peak_mb"] = max(peak[0], end)


def _render_stats(run_dir: Path) -> dict[str, Any]:
    """Images rendered and taken from the image cache, seconds per rendered image and
    camera rays per second, from a run's manifest."""
    from fslab.rundir import load_run

    try:
        m = load_run(run_dir).manifest
    except ValueError:
        return {}
    images = m.timings.get("images", {})
    rendered = [v for v in images.values() if not v.get("cached") and "seconds" in v]
    secs = [float(v["seconds"]) for v in rendered]
    rays = [float(v.get("camera_rays", 0)) for v in rendered]
    total = sum(secs)
    return {
        "mode": m.mode, "variant": m.variant, "images": len(images),
        "images_rendered": len(rendered), "images_cached": len(images) - len(rendered),
        "seconds_total": total, "s_per_image": total / len(secs) if secs else None,
        "camera_rays": sum(rays), "rays_per_s": sum(rays) / total if total > 0 else None,
        "run_total_s": m.timings.get("total_s"),
        "resolution_px": next((c.width_px for c in m.cameras.values()), None),
    }


def reusable_run(spec: CaseSpec, runs: Path) -> tuple[bool, str]:
    """Whether ``runs/<name>`` was rendered from exactly this scene, with the images needed."""
    from fslab.render.scene import load_scene
    from fslab.rundir import SceneRecord, is_run, load_run

    if not is_run(runs / spec.name):
        return False, "no finished run"
    try:
        scene = load_scene(spec.scene_path(), overrides=spec.overrides,
                           resolution_px=spec.resolution_px)
        want = SceneRecord.from_dict(scene.to_dict())
        manifest = load_run(runs / spec.name).manifest
    except (ValueError, OSError) as exc:
        return False, f"cannot compare: {exc}"
    if manifest.scene != want:
        return False, "scene changed"
    need = {"fsss": {"flat_reference", "measurement"},
            "stereo": {"calib_z0", "calib_z1", "reference", "measurement"}}
    if any(not need[meth] <= set(manifest.images) for meth in spec.methods):
        return False, "images missing"
    return True, "reused"


def _run_one(spec: CaseSpec, runs: str, reuse: bool, image_cache: bool = True
             ) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run one case (in this process or a worker); never raises."""
    t0 = time.perf_counter()
    with _peak_rss() as mem, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            rows = run_case(spec, runs, reuse=reuse, progress=False, figures=True,
                            image_cache=image_cache)
        except Exception as exc:
            rows = _failed_rows(spec, f"{type(exc).__name__}: {exc}".splitlines()[0])
    seen = list(dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:"
                              f"{w.lineno})" for w in caught))
    stats = {"wall_s": time.perf_counter() - t0, "peak_rss_mb": mem["peak_mb"],
             "rss_start_mb": mem["start_mb"], "pid": os.getpid(), "warnings": seen[:20]}
    return rows, stats


def _failed_rows(spec: CaseSpec, reason: str) -> list[dict[str, Any]]:
    return [{"case": spec.name, "scene": spec.scene, "method": m, "estimator": "-",
             **spec.params, "status": "failed", "error": reason} for m in spec.methods]


def run_suite(
    cases: Sequence[BenchCase],
    out_dir: str | Path,
    *,
    suite: str = "custom",
    resolution_px: int | None = None,
    reuse: bool = False,
    jobs: int = 1,
    progress: bool = True,
    peer: bool = True,
    command: str = "",
    engine: str = "piv",
    image_cache: bool = True,
) -> SuiteResult:
    """Render (or reuse) and reconstruct every case; a failing case does not stop the others.

    Parameters
    ----------
    cases : sequence of BenchCase
        From :func:`get_suite` (or hand-made).
    out_dir : str or Path
        Report folder; run directories go to ``out_dir/runs/<case>``.
    suite : str
        Label for the report (and the thresholds section used by ``--check``).
    resolution_px : int, optional
        The ``--resolution`` the cases were built with (for the report).
    reuse : bool
        Reuse a finished run directory when its manifest's scene is exactly
        this case's scene and has the images the methods need; otherwise
        render again.
    jobs : int
        Cases run at once. 1: in this process (a case's peak RSS then includes what
        the earlier cases left in the heap). More: a fresh process (``spawn``) for
        every case, so a crash in one is reported as that case's failure and each
        case's peak RSS is its own.
    progress : bool
        A progress bar over the cases.
    peer : bool
        Also time fslab's PIV against OpenPIV on two rendered pairs.
    command : str
        The command line, for the report.
    engine : str
        The engine the cases were built for (:func:`~fslab.benchmarks.suite.get_suite`),
        for the report.
    image_cache : bool
        Render through ``out_dir/runs/.image-cache`` (:mod:`fslab.render.image_cache`):
        an image that another case (of this run or an earlier one) rendered with the
        same recipe is taken from there, bit for bit.

    Returns
    -------
    SuiteResult
    """
    if jobs < 1:
        raise ValueError(f"--jobs {jobs}: need at least 1")
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise ValueError(f"case names must be unique: {names}")
    from fslab.progress import progress_bar, stage

    out = Path(out_dir)
    runs = out / "runs"
    make_folder(runs, flag="--out")  # a folder that cannot be written: one line, no work
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    machine = machine_info(out)
    t0 = time.perf_counter()
    plan: dict[str, tuple[bool, str]] = {}
    for c in cases:
        plan[c.name] = reusable_run(c.spec, runs) if reuse else (False, "not asked")
    results: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
    bar = progress_bar(total=len(cases), desc=f"fslab bench {suite}", unit="case",
                       enabled=progress)
    try:
        if jobs == 1:
            for c in cases:
                bar.set_postfix_str(c.name)
                results[c.name] = _run_one(c.spec, str(runs), plan[c.name][0], image_cache)
                bar.update()
                stage(bar, f"{c.name} done ({len(results)} of {len(cases)})")
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("spawn")
            # One process per case (max_tasks_per_child): a case's peak RSS is its own,
            # not raised by what an earlier case left in the worker's heap.
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, max_tasks_per_child=1,
                                     initializer=worker_start,
                                     initargs=(os.getpid(),)) as pool:
                futures: dict[Future[Any], BenchCase] = {
                    pool.submit(_run_one, c.spec, str(runs), plan[c.name][0], image_cache): c
                    for c in cases}
                for fut in as_completed(futures):
                    c = futures[fut]
                    try:
                        results[c.name] = fut.result()
                    except Exception as exc:
                        reason = f"worker: {type(exc).__name__}: {exc}".splitlines()[0]
                        results[c.name] = (_failed_rows(c.spec, reason), {"wall_s": None})
                    bar.update()
                    stage(bar, f"{c.name} done ({len(results)} of {len(cases)})")
    finally:
        bar.close()
    rows: list[dict[str, Any]] = []
    stats: dict[str, dict[str, Any]] = {}
    for c in cases:
        case_rows, st = results[c.name]
        run_dir = next((Path(r["run_dir"]) for r in case_rows if r.get("run_dir")), None)
        st = {**st, "reused": plan[c.name][0], "reuse_note": plan[c.name][1],
              "render": _render_stats(run_dir) if run_dir else {}}
        stats[c.name] = st
        for r in case_rows:
            rows.append({**r, "case_wall_s": st.get("wall_s"),
                         "peak_rss_mb": st.get("peak_rss_mb")})
    base = BASE_RESOLUTION.get(suite, 2048)
    perf = peer_performance(cases, rows, base, resolution_px) if peer else {}
    return SuiteResult(suite=suite, resolution_px=resolution_px, cases=tuple(cases),
                       rows=tuple(rows), case_stats=stats, performance=perf, machine=machine,
                       started=started, wall_s=time.perf_counter() - t0, out_dir=str(out),
                       command=command, engine=engine)
