"""benchmarks/scripts/piv_threads.py: each thread's CPU seconds and the idle CPUs it reads."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from types import ModuleType

import pytest

from tests.benchmarks._scripts import load_script

pytestmark = pytest.mark.skipif(not Path("/proc/self/task").is_dir(),
                                reason="reads /proc (Linux)")


def _script() -> ModuleType:
    return load_script("piv_threads")


def test_a_busy_thread_is_counted_as_its_own() -> None:
    script = _script()
    before = script._task_cpu_s()
    assert str(threading.get_native_id()) in before  # the calling thread is listed
    seen: dict[str, float] = {}
    burn_s = 0.2

    def burn() -> None:
        t0 = time.thread_time()
        while time.thread_time() - t0 < burn_s:
            pass
        seen.update(script._task_cpu_s())
        seen["me"] = float(threading.get_native_id())

    worker = threading.Thread(target=burn)
    worker.start()
    worker.join()
    tid = str(int(seen["me"]))
    # /proc counts in clock ticks (1 / SC_CLK_TCK s): the burnt time to within two of them
    tick = 1 / os.sysconf("SC_CLK_TCK")
    assert tid not in before
    assert seen[tid] == pytest.approx(burn_s, abs=2 * tick)


def test_idle_cpus_are_within_the_machine() -> None:
    idle = _script()._idle_cpus(0.05)
    assert 0.0 <= idle <= (os.cpu_count() or 1)
