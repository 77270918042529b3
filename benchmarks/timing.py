"""Best-of-N wall-clock timing, with the CPU time of the best run, for the peer benchmarks.

The CPUs may be shared: the best wall clock of ``repeat`` runs is the least disturbed,
and the CPU time of the process over that run is the work, whatever the sharing.
"""

from __future__ import annotations

import math
import time
from typing import Any

__all__ = ["best_time", "best_time_cpu"]


def best_time(fn: Any, repeat: int) -> tuple[Any, float]:
    """Result of ``fn()`` and its best wall-clock time over ``repeat`` runs (shared CPUs)."""
    out, best, _ = best_time_cpu(fn, repeat)
    return out, best


def best_time_cpu(fn: Any, repeat: int) -> tuple[Any, float, float]:
    """Result of ``fn()``, its best wall-clock time over ``repeat`` runs (shared CPUs) and
    the CPU time of the process's threads over that run (the work, whatever the sharing)."""
    best = math.inf
    cpu = math.nan
    out = None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        c0 = time.process_time()
        out = fn()
        dt = time.perf_counter() - t0
        if dt < best:
            best, cpu = dt, time.process_time() - c0
    return out, best, cpu
