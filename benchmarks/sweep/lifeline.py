"""A Dask worker plugin: a local cluster's worker processes end with the command's process.

Registered on a :class:`~dask.distributed.LocalCluster` of worker processes
(:mod:`fslab.benchmarks.sweep.runner`); its ``setup`` runs on every worker, also one
the nanny starts again after a worker died, and calls
:func:`fslab.lifeline.worker_start` with the pid of the process that made the cluster.
"""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin

from fslab.lifeline import worker_start

__all__ = ["EndWithParent"]


class EndWithParent(WorkerPlugin):
    """End each worker process when ``parent_pid`` (the cluster's owner) dies.

    Parameters
    ----------
    parent_pid : int
        ``os.getpid()`` of the process that starts the :class:`LocalCluster` (its
        nannies run there and start the worker processes).
    """

    name = "fslab-end-with-parent"

    def __init__(self, parent_pid: int) -> None:
        self.parent_pid = int(parent_pid)

    def setup(self, worker: Any) -> None:
        """Start the watchdog (and the kernel's parent-death signal) in this worker."""
        worker_start(self.parent_pid)
