"""Running a sweep on Dask: one task per case, results recorded as they finish, resume."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from fslab.benchmarks.cases import CaseSpec, run_case
from fslab.benchmarks.sweep.spec import SweepSpec, expand_cases
from fslab.benchmarks.sweep.table import atomic_write_text, write_table
from fslab.reconstruct.metrics import wave_gain
from fslab.rundir.atomic import make_folder
from fslab.rundir.jsonio import jsonable

__all__ = ["CaseFn", "SweepSummary", "check_scheduler_address", "run_sweep"]

CaseFn = Callable[..., list[dict[str, Any]]]
"""``fn(spec, runs_dir, *, reuse, progress, figures) -> rows``, like :func:`run_case`."""


def _add_gains(rows: list[dict[str, Any]]) -> None:
    """Each ok row of a plane cosine wave gets its complex amplitude ratio (wave_gain)."""
    from fslab.rundir import HeightMaps, load_run

    for row in rows:
        if row.get("status") != "ok" or not row.get("run_dir"):
            continue
        estimator = row["method"] if row.get("estimator") in (None, "-") else row["estimator"]
        try:
            run = load_run(row["run_dir"])
            iface = run.scene.interface
            if iface.kind != "cosine" or iface.wavelength_mm is None:
                return
            maps = HeightMaps.read(run.recon_dir(row["method"]))
            if estimator not in maps.elevation_mm or maps.true_mm is None:
                continue
            g = wave_gain(maps.x_mm, maps.y_mm, maps.elevation_mm[estimator], maps.true_mm,
                          iface.wavelength_mm, iface.orientation_deg or 0.0)
        except (OSError, ValueError, np.linalg.LinAlgError):
            continue
        if g is not None:
            row["amplitude_ratio"] = g.real
            row["amplitude_ratio_im"] = g.imag


# --------------------------------------------------------------------------- worker task


def _limit_threads(threads: int) -> None:
    """Keep Dr.Jit's CPU thread pool to the worker's share of the machine."""
    try:
        from fslab.render.backend import set_thread_count

        set_thread_count(threads)
    except Exception:  # the case itself reports a broken backend
        pass


def _run_task(case: CaseSpec, runs_dir: str, figures: bool, threads: int,
              case_fn: CaseFn | None, keep_runs: bool = True) -> dict[str, Any]:
    """One case on a worker: run it, add the wave gains, drop its run directory unless
    ``keep_runs``; never raises for a case failure."""
    t0 = time.perf_counter()
    if threads > 0:
        _limit_threads(threads)
    fn = run_case if case_fn is None else case_fn
    rows = fn(case, runs_dir, reuse=True, progress=False, figures=figures)
    _add_gains(rows)
    if not keep_runs:
        for folder in {str(r["run_dir"]) for r in rows if r.get("run_dir")}:
            shutil.rmtree(folder, ignore_errors=True)
    return {"rows": rows, "wall_s": time.perf_counter() - t0,
            "worker": f"{socket.gethostname()}:{os.getpid()}", "worker_name": _worker_name()}


_SCHEMES = ("tcp", "tls", "ucx", "ws", "wss")


def check_scheduler_address(address: str) -> None:
    """Refuse, in one line and before any connection, an address no scheduler can have.

    ``SCHEME://HOST:PORT`` with a Dask scheme and a port 1..65535.

    Raises
    ------
    ValueError
        ``"--scheduler 'ADDRESS': ..."``.
    """
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    problem = ""
    if not sep or scheme not in _SCHEMES:
        problem = f"expected SCHEME://HOST:PORT with SCHEME one of {', '.join(_SCHEMES)}"
    elif not colon or not host.strip("[]"):
        problem = "expected HOST:PORT after the scheme, e.g. tcp://10.0.0.5:8786"
    elif not port.isdigit() or not 1 <= int(port) <= 65535:
        problem = f"port {port!r} is not a number 1..65535"
    if problem:
        raise ValueError(f"--scheduler {address!r}: {problem}")


def _worker_name() -> str:
    """The Dask worker's name (stable across restarts of a local worker), else host:pid."""
    try:
        from distributed import get_worker

        return str(get_worker().name)
    except (ImportError, ValueError):  # not on a worker (tests call the task directly)
        return f"{socket.gethostname()}:{os.getpid()}"


def _worker_deaths(dask_scheduler: Any, key: str) -> int:
    """Runs on the scheduler: how many workers died while running task ``key``."""
    task = dask_scheduler.tasks.get(key)
    return 0 if task is None else int(task.suspicious)


# --------------------------------------------------------------------------- case records


def _case_status(rows: Sequence[Mapping[str, Any]]) -> str:
    states = {r.get("status") for r in rows}
    if states == {"ok"}:
        return "ok"
    return "partial" if "ok" in states else "failed"


def _case_record(case: CaseSpec, rows: list[dict[str, Any]], wall_s: float, worker: str,
                 failure: str, attempts: int, worker_deaths: int) -> dict[str, Any]:
    return {"case": case.name, "params": case.params, "spec": dataclasses.asdict(case),
            "status": _case_status(rows), "failure": failure, "wall_s": wall_s,
            "worker": worker, "attempts": attempts, "worker_deaths": worker_deaths,
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), "rows": rows}


def _failed_rows(case: CaseSpec, error: str) -> list[dict[str, Any]]:
    return [{"case": case.name, "scene": case.scene, "method": m, "estimator": "-",
             **case.params, "status": "failed", "error": error} for m in case.methods]


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep call did.

    Attributes
    ----------
    out : Path
        Output directory.
    n_cases : int
        Cases in the spec (after merging identical ones).
    n_skipped : int
        Cases found finished (resume) and not run again.
    n_run : int
        Cases run by this call.
    n_ok, n_failed : int
        Over all cases with a result file: fully ok / with a failed row.
    wall_s : float
        Wall time of this call's execution (cluster start to last result), s.
    seconds_per_case : float
        ``wall_s / n_run`` (NaN if nothing ran): throughput on this cluster.
    compute_s_per_case : float
        Mean wall time of a case on its worker (render + reconstruction), s.
    workers : int
        Most workers the scheduler had at once during the call (more may join a
        remote scheduler while it runs).
    workers_used : int
        Workers that finished at least one case.
    retried : int
        Cases run again because a worker died while running them.
    tables : tuple of Path
        Table files written.
    interrupted : bool
        The call was interrupted (SIGINT/SIGTERM); re-run to resume.
    """

    out: Path
    n_cases: int
    n_skipped: int
    n_run: int
    n_ok: int
    n_failed: int
    wall_s: float
    seconds_per_case: float
    compute_s_per_case: float
    workers: int
    tables: tuple[Path, ...] = field(default_factory=tuple)
    workers_used: int = 0
    retried: int = 0
    interrupted: bool = False

    @property
    def remaining(self) -> int:
        """Cases without a result file."""
        return self.n_cases - self.n_ok - self.n_failed


def _load_record(path: Path, name: str) -> dict[str, Any] | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("case") == name else None


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (``timeout``, ``kill``) raises KeyboardInterrupt so the cluster shuts down."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    threads_per_worker: int = 1,
    processes: bool = True,
    runs_dir: str | Path | None = None,
    retry_failed: bool = False,
    allowed_failures: int = 1,
    progress: bool = True,
    case_fn: CaseFn | None = None,
    keep_runs: bool = True,
) -> SweepSummary:
    """Run (or resume) a sweep on Dask and write its results.

    Parameters
    ----------
    spec : SweepSpec
    out : str or Path
        Output directory (see :mod:`fslab.benchmarks.sweep`).
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler; default: a
        :class:`~dask.distributed.LocalCluster` started here and closed at the end.
    workers : int
        LocalCluster: number of workers (default 2).
    threads_per_worker : int
        LocalCluster threads per worker, and Dr.Jit's thread pool size in each
        case (0: leave Dr.Jit alone).
    processes : bool
        LocalCluster: worker processes (default) or threads of this process.
    runs_dir : str or Path, optional
        Where the run directories go (default ``out/runs``); must be shared
        with the workers of a remote scheduler.
    retry_failed : bool
        Also re-run cases whose result file records a failure.
    allowed_failures : int
        LocalCluster: worker deaths a task may cause before it is declared
        failed (``KilledWorker``); a remote scheduler uses its own setting.
    progress : bool
        tqdm bar with cases done, failed and remaining.
    case_fn : callable, optional
        Replaces :func:`fslab.benchmarks.cases.run_case` (tests; must be importable
        by the workers).
    keep_runs : bool
        Keep each case's run directory (images, truth, reconstructions); False drops it
        once its rows are recorded, so that a long sweep holds one run per worker on disk
        (the rows keep the path it had), and drops the runs folder's image cache
        (:mod:`fslab.render.image_cache`) at the end.

    Returns
    -------
    SweepSummary

    Raises
    ------
    KeyboardInterrupt
        On SIGINT/SIGTERM, after the finished cases' files and the table are
        written and the local cluster is closed.
    """
    if workers < 1 or threads_per_worker < 0 or allowed_failures < 0:
        raise ValueError(f"workers={workers}, threads_per_worker={threads_per_worker}, "
                         f"allowed_failures={allowed_failures}: need >= 1, >= 0, >= 0")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    out = Path(out)
    cases = expand_cases(spec)
    cases_dir = out / "cases"
    runs = Path(runs_dir) if runs_dir is not None else out / "runs"
    for folder in (cases_dir, runs):  # a folder that cannot be written: one line, no work
        make_folder(folder, flag="--out" if folder.is_relative_to(out) else "runs_dir")
    src = Path(spec.source)
    if src.is_file() and not (out / "spec.toml").resolve() == src.resolve():
        shutil.copyfile(src, out / "spec.toml")
    records: dict[str, dict[str, Any]] = {}
    todo: list[CaseSpec] = []
    for case in cases:
        rec = _load_record(cases_dir / f"{case.name}.json", case.name)
        if rec is not None and (rec.get("status") == "ok" or not retry_failed):
            records[case.name] = rec
        else:
            todo.append(case)
    n_skipped = len(records)
    wall = 0.0
    n_workers = n_used = n_retried = 0
    cluster_info: dict[str, int] = {}
    interrupted = False
    run_times: list[float] = []
    if todo:
        t0 = time.perf_counter()
        try:
            with _sigterm_as_interrupt():
                _execute(todo, records, cases_dir, runs, spec.figures, scheduler, workers,
                         threads_per_worker, processes, allowed_failures, progress, case_fn,
                         len(cases), run_times, cluster_info, keep_runs)
        except KeyboardInterrupt:
            interrupted = True
        n_workers = cluster_info.get("workers", 0)
        n_used = cluster_info.get("workers_used", 0)
        n_retried = cluster_info.get("retried", 0)
        wall = time.perf_counter() - t0
        if not keep_runs:  # the runs' images live on in the image cache: drop it too
            from fslab.render.image_cache import CACHE_FOLDER

            shutil.rmtree(runs / CACHE_FOLDER, ignore_errors=True)
    rows = [r for c in cases if c.name in records for r in records[c.name]["rows"]]
    tables = tuple(write_table(rows, out)) if rows else ()
    n_ok = sum(1 for rec in records.values() if rec.get("status") == "ok")
    n_run = len(run_times)
    finite = [t for t in run_times if math.isfinite(t)]
    summary = SweepSummary(
        out=out, n_cases=len(cases), n_skipped=n_skipped, n_run=n_run, n_ok=n_ok,
        n_failed=len(records) - n_ok, wall_s=wall,
        seconds_per_case=wall / n_run if n_run else math.nan,
        compute_s_per_case=float(np.mean(finite)) if finite else math.nan,
        workers=n_workers, tables=tables, interrupted=interrupted, workers_used=n_used,
        retried=n_retried,
    )
    atomic_write_text(out / "sweep.json", json.dumps(
        {**{k: (str(v) if isinstance(v, Path) else v) for k, v in
            dataclasses.asdict(summary).items() if k != "tables"},
         "tables": [str(t) for t in tables], "remaining": summary.remaining,
         "spec": spec.source, "scheduler": scheduler or "LocalCluster",
         "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}, indent=2, default=str))
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _execute(todo: list[CaseSpec], records: dict[str, dict[str, Any]], cases_dir: Path,
             runs: Path, figures: bool, scheduler: str | None, workers: int, threads: int,
             processes: bool, allowed_failures: int, progress: bool, case_fn: CaseFn | None,
             n_total: int, run_times: list[float], info: dict[str, int],
             keep_runs: bool = True) -> None:
    import logging
    import uuid

    import dask
    from dask.distributed import Client, LocalCluster, as_completed

    from fslab.progress import progress_bar, stage

    cluster: LocalCluster | None = None
    # saturation 1.0: a worker holds only the case it runs, so a dying worker takes no
    # queued innocent case with it (each would count one failure toward KilledWorker)
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures,
                          "distributed.scheduler.worker-saturation": 1.0}):
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=max(1, threads),
                                   processes=processes, dashboard_address=None,
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
            if processes:  # workers of our own: they keep freed memory, end with this one
                from fslab.benchmarks.sweep.lifeline import EndWithParent

                client.register_plugin(EndWithParent(os.getpid()))
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler {scheduler!r}: cannot connect: {exc}") from None
    info["workers"] = len(client.nthreads())
    used: set[str] = set()
    retried = 0
    by_key: dict[str, CaseSpec] = {}
    futures = []
    tag = uuid.uuid4().hex[:6]
    n_ok = sum(1 for r in records.values() if r.get("status") == "ok")
    n_bad = len(records) - n_ok
    bar = progress_bar(total=n_total, initial=len(records), unit="case", enabled=progress,
                       desc="sweep", dynamic_ncols=True)

    def post() -> None:
        bar.set_postfix(done=n_ok, failed=n_bad, remaining=n_total - n_ok - n_bad,
                        refresh=False)

    post()
    bar.refresh()
    try:
        for case in todo:
            key = f"case-{case.name}-{tag}"
            fut = client.submit(_run_task, case, str(runs.resolve()), figures, threads, case_fn,
                                keep_runs, key=key, pure=False, retries=0)
            by_key[str(fut.key)] = case
            futures.append(fut)
        for fut in as_completed(futures):
            case = by_key[str(fut.key)]
            deaths = int(client.run_on_scheduler(_worker_deaths, key=str(fut.key)))
            try:
                res = fut.result()
                rows, wall, worker, failure = res["rows"], res["wall_s"], res["worker"], ""
                used.add(str(res.get("worker_name", worker)))
                run_times.append(float(wall))
                attempts = deaths + 1
            except Exception as exc:  # KilledWorker and friends: recorded, the sweep goes on
                reason = f"worker: {type(exc).__name__}: {exc}".splitlines()[0][:300]
                rows, wall, worker, failure = _failed_rows(case, reason), math.nan, "", "worker"
                run_times.append(math.nan)
                attempts = max(deaths, 1)
            retried += attempts > 1
            info["workers"] = max(info["workers"], len(client.nthreads()))
            info["workers_used"], info["retried"] = len(used), retried
            failure = failure or ("" if _case_status(rows) == "ok" else "case")
            for row in rows:
                row.update(case_wall_s=wall, worker=worker, failure=failure, attempts=attempts)
            rec = _case_record(case, rows, wall, worker, failure, attempts, deaths)
            atomic_write_text(cases_dir / f"{case.name}.json",
                              json.dumps(jsonable(rec), indent=1))
            records[case.name] = rec
            if rec["status"] == "ok":
                n_ok += 1
            else:
                n_bad += 1
                bar.write(f"  case {case.name} {rec['status']}: "
                          f"{next((r['error'] for r in rows if r.get('error')), '')}")
            post()
            bar.update(1)
            if bar.fslab_stage_lines:  # off a terminal: one line per case
                stage(bar, f"{case.name} {rec['status']} ({n_ok + n_bad} of {n_total})")
            fut.release()
    finally:
        bar.close()
        for fut in futures:
            if not fut.done():
                fut.cancel()
        client.close()
        if cluster is not None:
            cluster.close()
