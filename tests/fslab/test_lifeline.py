"""Worker processes end when the process that started them is killed."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fslab.lifeline import POLL_S

ROOT = Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="reads /proc to tell a live worker from a gone one")

# A parent that starts two pool workers busy for a minute (a frame's reconstruction),
# prints their pids and waits.
_POOL = """
import os, sys, time
import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from fslab.lifeline import worker_start

def busy(_):
    os.write(1, f"{{os.getpid()}}\\n".encode())  # one write: the two workers share the pipe
    time.sleep(600)

if __name__ == "__main__":
    init = {init}
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=2, mp_context=ctx, **init)
    for k in range(2):
        pool.submit(busy, k)
    time.sleep(600)
"""

# A parent with a local Dask cluster of two worker processes, as ``fslab sweep`` makes.
_DASK = """
import os, threading, time, logging
from dask.distributed import Client, LocalCluster
from fslab.benchmarks.sweep.lifeline import EndWithParent

if __name__ == "__main__":
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    client = Client(cluster)
    if {plugin}:
        client.register_plugin(EndWithParent(os.getpid()))
        watching = client.run(lambda: [t.name for t in threading.enumerate()]
                              .count("fslab-end-with-parent"))
        assert set(watching.values()) == {{1}}, watching  # one watchdog in every worker
    for pid in client.run(os.getpid).values():
        print(pid, flush=True)
    time.sleep(600)
"""


def _alive(pid: int) -> bool:
    """A process that runs (a zombie waiting for its new parent to reap it has ended)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _workers_after_parent_killed(script: str, folder: Path, n: int, wait_s: float
                                 ) -> list[int]:
    """Start ``script`` (as a file in ``folder``: spawned workers import its functions), read
    ``n`` worker pids, SIGKILL it; the workers alive after ``wait_s``."""
    path = folder / "parent.py"
    path.write_text(script)
    proc = subprocess.Popen([sys.executable, str(path)], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    pids: list[int] = []
    try:
        assert proc.stdout is not None
        lines: queue.Queue[str] = queue.Queue()
        stdout = proc.stdout
        def read() -> None:
            for line in stdout:
                lines.put(line)
            lines.put("")  # the parent ended

        threading.Thread(target=read, daemon=True).start()
        while len(pids) < n:
            # the start is not what is measured: a local cluster takes a minute or more on
            # a busy machine
            try:
                line = lines.get(timeout=_START_S)
            except queue.Empty:
                raise AssertionError("the workers did not start") from None
            assert line, "the parent ended before its workers started"
            pids.append(int(line))
        assert all(_alive(p) for p in pids)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and any(_alive(p) for p in pids):
            time.sleep(0.1)
        return [p for p in pids if _alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        for p in pids:  # workers of a run without the lifeline: end them here
            if _alive(p):
                os.kill(p, signal.SIGKILL)


_START_S = 300.0

# within a few of the watchdog's polls (the kernel's signal is at once)
_GONE_S = 10 * POLL_S


def test_pool_workers_end_with_their_killed_parent(tmp_path: Path) -> None:
    init = "dict(initializer=worker_start, initargs=(os.getpid(),))"
    assert _workers_after_parent_killed(_POOL.format(init=init), tmp_path, 2, _GONE_S) == []


def test_pool_workers_without_the_lifeline_outlive_their_parent(tmp_path: Path) -> None:
    """The control: the same pool without it keeps its busy workers (so the test above
    measures the lifeline, not the pool's own shutdown)."""
    assert len(_workers_after_parent_killed(_POOL.format(init="{}"), tmp_path, 2,
                                            _GONE_S)) == 2


def test_dask_workers_end_with_their_killed_parent(tmp_path: Path) -> None:
    """Distributed's own worker processes also watch a pipe from their parent, in a thread
    that needs the interpreter lock; the plugin adds the kernel's signal, which ends a worker
    busy in code that holds it too. Here: the plugin registers and the workers end."""
    assert _workers_after_parent_killed(_DASK.format(plugin=True), tmp_path, 2, _GONE_S) == []


def test_the_watchdog_is_started_once_and_says_whether_the_kernel_helps() -> None:
    # in a child of this process: the test runner itself is left as it is
    code = ("import threading, os\n"
            "from fslab.lifeline import end_with_parent\n"
            "a = end_with_parent(os.getppid()); b = end_with_parent()\n"
            "n = [t.name for t in threading.enumerate()].count('fslab-end-with-parent')\n"
            "print(a, b, n)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout.split()
    linux = str(sys.platform.startswith("linux"))
    assert out == [linux, linux, "1"]
