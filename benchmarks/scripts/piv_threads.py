"""Where fslab's PIV spends its CPU on two threads against one core, thread by thread.

One rendered pair (``fslab bench peer``'s: ``--run RUN``, windows ``4w/2w/w``, 3 passes,
no refinement) is correlated in turn on all CPUs and held to one (``one_core``), ``--repeat``
rounds.  Each run gives its wall clock and the CPU seconds of the process's threads split
three ways: the main thread's (``time.thread_time``), the threads that existed before the
call (OpenBLAS's, tqdm's: read from ``/proc/self/task`` in clock ticks, 10 ms on most
Linux systems; elsewhere 0) and the rest, the PIV's own pool threads (all minus the two,
so within a tick of 0 on one core).  Medians are printed, with the best wall
clock and the idle CPUs just before the runs.

With ``--quiet-idle X`` a run starts only once at least ``X`` CPUs were idle over half a
second (``/proc/stat``; at most ``--quiet-timeout`` s of waiting), so that on a shared
machine the runs meet idle CPUs rather than whatever the other processes leave.

Run::

    .venv/bin/python benchmarks/scripts/piv_threads.py --run RUN --repeat 9 --quiet-idle 1.7
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import threading
import time
import warnings
from pathlib import Path

from fslab.benchmarks.peer_piv import one_core, rendered_pair
from fslab.reconstruct.piv import PIVSettings, piv

_TASKS = Path("/proc/self/task")


def _task_cpu_s() -> dict[str, float]:
    """User + system seconds of each thread of this process (empty off Linux)."""
    if not _TASKS.is_dir():
        return {}
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for task in _TASKS.iterdir():
        with contextlib.suppress(OSError):
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            out[task.name] = (int(fields[11]) + int(fields[12])) / tick
    return out


def _idle_cpus(window_s: float) -> float:
    """CPUs idle over the next ``window_s`` seconds (``/proc/stat``; nan off Linux)."""
    stat = Path("/proc/stat")
    if not stat.exists():
        return float("nan")

    def read() -> tuple[int, int]:
        v = [int(x) for x in stat.read_text().split("\n", 1)[0].split()[1:]]
        return v[3] + v[4], sum(v)

    i0, t0 = read()
    time.sleep(window_s)
    i1, t1 = read()
    return (os.cpu_count() or 1) * (i1 - i0) / max(t1 - t0, 1)


def _wait_quiet(min_idle: float, timeout_s: float) -> float:
    """Idle CPUs once at least ``min_idle`` were idle over 0.5 s, or after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while True:
        idle = _idle_cpus(0.5)
        if not idle < min_idle or time.monotonic() > end:
            return idle


def main() -> None:
    """Parse the arguments, run the rounds, print the medians."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--run", type=Path, required=True, help="a rendered run (fslab render)")
    ap.add_argument("--camera", default="vertical")
    ap.add_argument("--reference", default="flat_reference")
    ap.add_argument("--window", type=int, default=16, help="final window (px)")
    ap.add_argument("--repeat", type=int, default=9, help="rounds of both variants")
    ap.add_argument("--quiet-idle", type=float, default=0.0,
                    help="idle CPUs to wait for before each run (0: do not wait)")
    ap.add_argument("--quiet-timeout", type=float, default=30.0, help="seconds of waiting")
    args = ap.parse_args()
    a, b, _ = rendered_pair(args.run, args.camera, args.reference, args.window)
    w = args.window
    settings = PIVSettings(window_px=(w, w), n_passes=3, initial_window_px=(4 * w, 4 * w),
                           max_refine=0)
    warnings.simplefilter("ignore")
    piv(a, b, settings=settings)  # compiled kernels and caches
    names = ("two threads", "one core")
    rows: dict[str, list[tuple[float, ...]]] = {name: [] for name in names}
    for _ in range(args.repeat):
        for name in names:
            idle = _wait_quiet(args.quiet_idle, args.quiet_timeout) if args.quiet_idle else 0.0
            with one_core() if name == "one core" else contextlib.nullcontext():
                before = _task_cpu_s()
                w0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
                piv(a, b, settings=settings)
                m1, c1, w1 = time.thread_time(), time.process_time(), time.perf_counter()
                after = _task_cpu_s()
            me = str(threading.get_native_id())
            others = sum(after[t] - before[t] for t in before if t in after and t != me)
            rows[name].append((w1 - w0, c1 - c0, m1 - m0, others, idle))
    print(f"{args.run} {args.camera}, windows {4 * w}/{2 * w}/{w} px; medians of "
          f"{args.repeat} runs each, alternating")
    for name in names:
        wall, cpu, main_s, other_s, idle = (statistics.median(c) for c in zip(*rows[name],
                                                                              strict=True))
        best = min(r[0] for r in rows[name])
        print(f"{name:12s} wall {wall:.3f} s (best {best:.3f}), CPU {cpu:.3f} s = main thread "
              f"{main_s:.3f} + pool {cpu - main_s - other_s:.3f} + other threads {other_s:.3f}"
              f"; idle CPUs before {idle:.2f}")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    tick = 1 / os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else float("nan")
    print(f"(other threads in ticks of {tick:.3f} s; ", end="")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
