"""The CPUs this process may use (its affinity where the system has one)."""

from __future__ import annotations

import os

__all__ = ["usable_cpus"]


def usable_cpus() -> int:
    """Number of CPUs this process may run on (>= 1).

    The process's affinity (``os.sched_getaffinity``) where there is one, so a process
    pinned to some cores, by a batch system or ``taskset``, starts no more threads than
    it has cores; ``os.cpu_count()`` elsewhere.
    """
    get = getattr(os, "sched_getaffinity", None)
    if get is not None:
        return max(1, len(get(0)))
    return max(1, os.cpu_count() or 1)
