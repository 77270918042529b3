"""Worker processes that end when the process that started them dies.

A process pool's workers (``fslab reconstruct --jobs``, ``fslab bench --jobs``)
and a local Dask cluster's (``fslab sweep``, ``fslab budget``) are children of
the command's process. When that process is killed (SIGKILL, the out-of-memory
killer, a closed terminal) nothing shuts them down: they are reparented and keep
their memory. :func:`end_with_parent`, run in each worker when it starts, ends the
worker within a moment of its parent's death, two ways:

* on Linux, ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills the worker when
  its parent exits;
* everywhere, a daemon thread that checks every :data:`POLL_S` seconds whether the
  worker's parent is still the process that started it (``os.getppid()``), and
  ends the worker (``os._exit``) when it is not.

:func:`worker_start` is a process pool's ``initializer``: this, and
:func:`fslab.heap.keep_freed_memory`.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading

from fslab.heap import keep_freed_memory

__all__ = ["POLL_S", "end_with_parent", "worker_start"]

#: How often the watchdog thread looks at its parent (s): a killed parent's workers are
#: gone within this (and at once where the kernel's parent-death signal is set).
POLL_S = 0.5

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_EXIT_STATUS = 128 + 9  # as if killed by SIGKILL
_started: set[int] = set()  # the parents this process already watches
_lock = threading.Lock()


def _watch(parent_pid: int) -> None:
    event = threading.Event()
    while not event.wait(POLL_S):
        if os.getppid() != parent_pid:
            os._exit(_EXIT_STATUS)


def end_with_parent(parent_pid: int | None = None) -> bool:
    """End this process when ``parent_pid`` (default: its parent now) is no longer its parent.

    Safe to call more than once (one watchdog per process). Where the parent is already
    gone when it is called, the process ends at once.

    Parameters
    ----------
    parent_pid : int, optional
        The process that started this one (a pool's owner passes its ``os.getpid()``,
        so that a parent that died before the worker got here is noticed).

    Returns
    -------
    bool
        Whether the kernel's parent-death signal is set too (Linux), besides the watchdog.
    """
    parent = os.getppid() if parent_pid is None else int(parent_pid)
    with _lock:
        if parent in _started:
            return sys.platform.startswith("linux")
        _started.add(parent)
    kernel = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            kernel = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):  # no prctl: the watchdog alone
            kernel = False
    if os.getppid() != parent:  # died before the signal was set
        os._exit(_EXIT_STATUS)
    threading.Thread(target=_watch, args=(parent,), name="fslab-end-with-parent",
                     daemon=True).start()
    return kernel


def worker_start(parent_pid: int) -> None:
    """A process pool's ``initializer``: end with ``parent_pid``; keep freed memory.

    Pass ``initargs=(os.getpid(),)`` from the process that makes the pool.
    """
    end_with_parent(parent_pid)
    keep_freed_memory()
