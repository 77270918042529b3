"""A time series on a run directory: every frame reconstructed, one table, one height cube.

The cameras are calibrated once (every frame shares the run's target and
reference images); each frame is then an ordinary reconstruction of
:mod:`fslab.reconstruct.fsss_run` or :mod:`fslab.reconstruct.stereo_run` on
:meth:`fslab.rundir.Run.at_frame`, written to ``recon/<method>/frames/<k>/``,
frames in parallel processes where asked.  The whole of ``recon/<method>/``
is written atomically, with ``series.json``, ``errors.csv``, ``series.npz``
(:mod:`fslab.rundir.series`) and the figures ``spacetime.png`` and
``animation.gif``.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from fslab.cpus import usable_cpus
from fslab.lifeline import worker_start
from fslab.reconstruct.fsss_run import FSSSRunSettings, fsss_camera, reconstruct_fsss
from fslab.reconstruct.stereo_run import (
    StereoRunSettings,
    reconstruct_stereo,
    stereo_calibration,
)
from fslab.rundir import (
    HeightMaps,
    HeightSeries,
    ReconResult,
    Run,
    SeriesResult,
    atomic_dir,
    check_target,
    frame_dir,
    frame_rows,
    load_run,
)

__all__ = ["default_jobs", "parse_frames", "reconstruct_series"]

Settings = FSSSRunSettings | StereoRunSettings


def parse_frames(text: str, n_frames: int) -> tuple[int, ...]:
    """Frames from ``"A:B"`` (A..B-1), ``"A:B:STEP"``, ``"3,5,8"`` or ``"all"``.

    Raises
    ------
    ValueError
        A malformed list, or a frame outside 0..n_frames-1 (one line).
    """
    text = text.strip()
    try:
        if text == "all":
            chosen = tuple(range(n_frames))
        elif ":" in text:
            parts = [int(p) if p else None for p in text.split(":")]
            if len(parts) > 3:
                raise ValueError
            chosen = tuple(range(n_frames)[slice(*parts)])
        else:
            chosen = tuple(int(p) for p in text.split(","))
    except ValueError:
        raise ValueError(f"--frames {text!r}: expected A:B, A:B:STEP, a list 3,5,8 or all"
                         ) from None
    bad = [k for k in chosen if not 0 <= k < n_frames]
    if bad or not chosen:
        raise ValueError(f"--frames {text!r}: the run has frames 0..{n_frames - 1}"
                         + (f", not {bad[0]}" if bad else "; this selects none"))
    return tuple(dict.fromkeys(chosen))


def default_jobs(n_frames: int) -> int:
    """Frames at once: one per core, at most one per frame."""
    return max(1, min(usable_cpus(), n_frames))


def _frame(method: str, frame_run: Run, settings: Settings, out: str, calibration: Any
           ) -> ReconResult:
    """One frame's reconstruction (a process pool's task: plain arguments only)."""
    if method == "fsss":
        assert isinstance(settings, FSSSRunSettings)
        return reconstruct_fsss(frame_run, settings, progress=False, figures=False,
                                out_dir=Path(out), camera=calibration)
    assert isinstance(settings, StereoRunSettings)
    return reconstruct_stereo(frame_run, settings, progress=False, figures=False,
                              out_dir=Path(out), calibration=calibration)


def _calibrate(method: str, run: Run, settings: Settings) -> Any:
    if method == "fsss":
        assert isinstance(settings, FSSSRunSettings)
        return fsss_camera(run, settings)
    assert isinstance(settings, StereoRunSettings)
    return stereo_calibration(run, settings)


def _run_frames(method: str, run: Run, settings: Settings, frames: Sequence[int], tmp: Path,
                calibration: Any, jobs: int, tick: Callable[[int], None]
                ) -> dict[int, ReconResult]:
    results: dict[int, ReconResult] = {}
    if jobs == 1:
        for k in frames:
            results[k] = _frame(method, run.at_frame(k), settings, str(frame_dir(tmp, k)),
                                calibration)
            tick(k)
        return results
    # spawn: the parent may hold Dr.Jit's threads (a render in the same process)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx,
                             initializer=worker_start,
                             initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(_frame, method, run.at_frame(k), settings,
                               str(frame_dir(tmp, k)), calibration): k for k in frames}
        for fut in as_completed(futures):
            k = futures[fut]
            try:
                results[k] = fut.result()
            except ValueError as exc:
                raise ValueError(f"frame {k}: {exc}") from None
            except BrokenProcessPool:
                raise ValueError(
                    f"frame {k}: a worker process died (out of memory, or a script that "
                    "starts processes without `if __name__ == \"__main__\":`): use fewer "
                    "--jobs, or --jobs 1") from None
            tick(k)
    return results


def reconstruct_series(
    run_dir: str | Path,
    method: str,
    settings: Settings,
    *,
    frames: Sequence[int] | None = None,
    jobs: int | None = None,
    progress: bool = True,
    figures: bool = True,
) -> SeriesResult:
    """Reconstruct every frame of a time series and write ``recon/<method>/`` atomically.

    Parameters
    ----------
    run_dir : str or Path
        A run whose manifest has a ``series``.
    method : {"fsss", "stereo"}
    settings : FSSSRunSettings or StereoRunSettings
        The method's settings, the same for every frame.
    frames : sequence of int, optional
        The frames to reconstruct (default all).
    jobs : int, optional
        Frames reconstructed at once, in separate processes (default
        :func:`default_jobs`; 1: in this process).
    progress, figures : bool
        A progress bar over the frames; ``spacetime.png`` and ``animation.gif``.

    Returns
    -------
    SeriesResult
        What ``series.json`` holds.

    Raises
    ------
    ValueError
        Not a time series, an unknown frame, or a frame that fails (one line naming it).
    """
    from fslab.progress import progress_bar, stage

    run = load_run(run_dir)
    if run.series is None:
        raise ValueError(f"run {run.path} is not a time series: reconstruct it without "
                         "--frames/--jobs")
    if method not in ("fsss", "stereo"):
        raise ValueError(f"method={method!r}: allowed 'fsss', 'stereo'")
    chosen = tuple(frames) if frames is not None else tuple(range(run.series.frames))
    for k in chosen:
        run.at_frame(k)  # refuses a frame the run does not have
    n_jobs = default_jobs(len(chosen)) if jobs is None else jobs
    if n_jobs < 1:
        raise ValueError(f"--jobs {n_jobs}: need at least 1")
    n_jobs = min(n_jobs, len(chosen))
    check_target(run.recon_dir(method))  # writable? before the work
    t0 = time.perf_counter()
    calibration = _calibrate(method, run.at_frame(chosen[0]), settings)
    t_cal = time.perf_counter() - t0
    times = run.series.times_s()
    with atomic_dir(run.recon_dir(method)) as tmp, progress_bar(
            total=len(chosen), desc=f"{method} {run.scene.name}", unit="frame",
            enabled=progress, leave=False) as bar:
        t1 = time.perf_counter()

        finished: list[int] = []  # a disabled bar counts nothing

        def done(k: int) -> None:
            bar.update()
            finished.append(k)
            stage(bar, f"frame {k} done ({len(finished)} of {len(chosen)})")

        results = _run_frames(method, run, settings, chosen, tmp, calibration, n_jobs, done)
        t_frames = time.perf_counter() - t1
        maps = [HeightMaps.read(frame_dir(tmp, k)) for k in chosen]
        cube = HeightSeries.stack(chosen, [times[k] for k in chosen], maps)
        cube.write(tmp)
        numbers = run.series.frame_numbers()
        rows = [row for k in chosen
                for row in frame_rows(k, times[k], results[k], number=numbers[k])]
        first = results[chosen[0]]
        warnings = tuple(dict.fromkeys(w for k in chosen for w in results[k].warnings))
        result = SeriesResult(
            method=method, scene=run.scene.name, run=str(run.path), settings=first.settings,
            frame_rate_hz=run.series.frame_rate_hz, rows=tuple(rows),
            has_truth=first.has_truth, jobs=n_jobs, warnings=warnings,
            seconds={"calibration": t_cal, "frames": t_frames,
                     "total": time.perf_counter() - t0})
        result.write(tmp)
        if figures:
            from fslab.reconstruct.figures import plot_series_animation, plot_spacetime

            title = f"{'FS-SS' if method == 'fsss' else 'Stereo-PIV-SS'}, {run.scene.name}"
            plot_spacetime(cube, tmp / "spacetime.png", title=title)
            plot_series_animation(cube, tmp / "animation.gif", title=title)
    return result
