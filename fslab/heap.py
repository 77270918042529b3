"""Whether a fslab command's process keeps the memory it frees for its next arrays.

With the C library's defaults every array above glibc's mmap threshold (at most 32 MiB:
a 2048 px float64 field is 32-96 MiB) is mapped fresh from the kernel and unmapped when
freed, so each new intermediate pays a page fault for every 4 KiB page it touches first.
A render or a reconstruction makes hundreds of such short-lived arrays.  Served from the
heap instead, and kept there when freed, they reuse pages that are already mapped.

Measured on a 2-core virtual machine, where page faults are dear: a 2048 px stereo render
took 59 s instead of 79 s and its reconstruction 22 s instead of 27 s, for a peak
resident memory 2-4 % higher.  The freed memory goes back to the system when the process
ends (or when more than ``TRIM_THRESHOLD_BYTES`` of it lies at the top of the heap), which
is why only the command-line processes and their workers ask for it, never an import.
"""

from __future__ import annotations

import ctypes
import os
import sys
import warnings

__all__ = ["ENV", "TRIM_THRESHOLD_BYTES", "keep_freed_memory"]

#: Environment variable; ``FSLAB_HEAP=system`` keeps the C library's own behaviour,
#: ``keep`` (or unset) asks for the kept heap.
ENV = "FSLAB_HEAP"

_CHOICES = ("keep", "system")

#: Free memory at the top of the heap beyond this is handed back (mallopt takes an int).
TRIM_THRESHOLD_BYTES = 2**31 - 1

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4


def keep_freed_memory() -> bool:
    """Serve large arrays from the heap and keep freed memory there, for this process.

    glibc only (``mallopt``: no memory-mapped allocations, trim threshold
    ``TRIM_THRESHOLD_BYTES``); elsewhere, or with ``FSLAB_HEAP=system`` in the
    environment, nothing changes.  Any other value of ``FSLAB_HEAP`` than ``keep``
    or ``system`` is warned about in one line (and the heap kept).  Safe to call more
    than once.

    Returns
    -------
    bool
        Whether the setting is in effect.
    """
    choice = os.environ.get(ENV, "").strip().lower()
    if choice not in ("", *_CHOICES):
        warnings.warn(f"{ENV}={os.environ[ENV]!r} is not understood: use "
                      f"{' or '.join(_CHOICES)}; the heap is kept", RuntimeWarning, stacklevel=2)
    if choice == "system" or not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt  # the process's own C library
    except (OSError, AttributeError):  # no mallopt: not glibc
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_MAX, 0) == 1 and
                mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1)
