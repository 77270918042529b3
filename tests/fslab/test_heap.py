"""A command's process serves large arrays from its heap; FSLAB_HEAP=system leaves it alone.

Each check runs in a fresh interpreter, so the test process keeps its own allocator.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# In the child: whether the setting took, and whether a 128 MiB array then lies inside the
# process's [heap] mapping (it is a mapping of its own with the C library's defaults).
_CHILD = """
import numpy as np
from fslab.heap import keep_freed_memory
ok = keep_freed_memory()
a = np.ones(2**24)
address = a.__array_interface__["data"][0]
heap = [line.split()[0] for line in open("/proc/self/maps") if line.rstrip().endswith("[heap]")]
inside = any(int(lo, 16) <= address < int(hi, 16) for lo, hi in (r.split("-") for r in heap))
print(ok, inside)
"""


def _run_child(env_heap: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "FSLAB_HEAP"}
    if env_heap is not None:
        env["FSLAB_HEAP"] = env_heap
    return subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True,
                          text=True, check=True, timeout=120)


def _child(env_heap: str | None) -> str:
    return _run_child(env_heap).stdout.strip()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux")
def test_large_arrays_come_from_the_heap_unless_the_system_heap_is_asked_for() -> None:
    assert _child(None) == "True True"
    assert _child("system") == "False False"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux")
def test_an_unknown_heap_setting_is_one_warning_and_keeps_the_heap() -> None:
    assert _child("keep") == "True True"
    out = _run_child("sytem")
    assert out.stdout.strip() == "True True"
    warned = [line for line in out.stderr.splitlines() if "FSLAB_HEAP='sytem'" in line]
    assert len(warned) == 1 and "keep or system" in warned[0]
    assert "FSLAB_HEAP" not in _run_child(None).stderr
