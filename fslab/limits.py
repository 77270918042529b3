"""Limits on the size of a request, checked before the work is done.

A request is sized from what it declares, before anything is allocated or
rendered: a sweep's case count from its axes' lengths, an image's bytes from
its file header, a scene's calibration target count from ``planes_mm``, a
mesh's bytes from its vertex counts. Past a limit it is refused in one line
that gives the size, the limit and the environment variable that raises it.

The defaults are generous for real use and far below what a machine cannot
hold:

=========================  ==============  ==================================================
variable                   default         what it bounds
=========================  ==============  ==================================================
``FSLAB_MAX_CASES``        100 000         cases of a sweep (and values of one sweep axis)
``FSLAB_MAX_IMAGE_BYTES``  2 GiB           one decoded image (a 16384 px float32 image is 1 GiB)
``FSLAB_MAX_TARGETS``      100             calibration target planes per camera (2 to 20 in use)
``FSLAB_MAX_MESH_BYTES``   4 GiB           the arrays of one mesh (a 4097² top grid: 2.3 GiB)
=========================  ==============  ==================================================

>>> check_size("sweep", 12, "FSLAB_MAX_CASES", what="cases")
12
"""

from __future__ import annotations

import os
from dataclasses import dataclass

__all__ = ["LIMITS", "Limit", "check_size", "limit", "show_bytes"]


@dataclass(frozen=True)
class Limit:
    """One limit: its environment variable, default and unit.

    Attributes
    ----------
    env : str
        Environment variable that sets it (a whole number > 0).
    default : int
        Value when the variable is unset.
    unit : str
        ``"bytes"`` or a count's noun (``"cases"``), for messages.
    """

    env: str
    default: int
    unit: str


_GIB = 1 << 30

#: Every limit, by its environment variable.
LIMITS: dict[str, Limit] = {
    # A sweep of 10^5 cases at a few seconds each is days of rendering: past any study.
    "FSLAB_MAX_CASES": Limit("FSLAB_MAX_CASES", 100_000, "cases"),
    # 2 GiB holds a 16384 x 16384 float32 image (1 GiB) or a 32768 px 8-bit one (1 GiB).
    "FSLAB_MAX_IMAGE_BYTES": Limit("FSLAB_MAX_IMAGE_BYTES", 2 * _GIB, "bytes"),
    # Calibrations use two to twenty target planes; each one is a render per camera.
    "FSLAB_MAX_TARGETS": Limit("FSLAB_MAX_TARGETS", 100, "target planes"),
    # The renderer's own cap (4097^2 top vertices, 33.5 M triangles) peaks at 2.3 GiB.
    "FSLAB_MAX_MESH_BYTES": Limit("FSLAB_MAX_MESH_BYTES", 4 * _GIB, "bytes"),
}


def limit(env: str) -> int:
    """The limit set by the environment variable ``env``, or its default.

    Raises
    ------
    ValueError
        ``"FSLAB_MAX_...='x' is invalid: must be a whole number > 0"``.
    """
    spec = LIMITS[env]
    text = os.environ.get(env, "").strip().replace("_", "")
    if not text:
        return spec.default
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"{env}={os.environ[env]!r} is invalid: must be a whole number > 0")
    return int(text)


def show_bytes(n: int) -> str:
    """``n`` bytes in words: ``"74.5 GiB"``, ``"512 B"``."""
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if size < 1024 or unit == "PiB":
            return f"{int(size)} {unit}" if unit == "B" else f"{size:.3g} {unit}"
        size /= 1024
    raise AssertionError("unreachable")


def check_size(where: str, size: int, env: str, *, what: str = "") -> int:
    """``size`` if it is within the limit ``env``; else a one-line ``ValueError``.

    Parameters
    ----------
    where : str
        The request, as the user wrote it (a file, a field with its value).
    size : int
        Its size, in the limit's unit (bytes or a count).
    env : str
        The limit's environment variable (a key of :data:`LIMITS`).
    what : str
        What is counted, for the message (default: the limit's unit).

    Raises
    ------
    ValueError
        ``"WHERE: 10^6 cases, above the limit of 100000 (raise it with
        FSLAB_MAX_CASES)"``.
    """
    cap = limit(env)
    if size <= cap:
        return size
    spec = LIMITS[env]
    if spec.unit == "bytes":
        shown, capped = show_bytes(size), show_bytes(cap)
    else:
        noun = what or spec.unit
        shown, capped = f"{_count(size)} {noun}", f"{cap}"
    raise ValueError(f"{where}: {shown}, above the limit of {capped} "
                     f"(raise it with {env})")


def _count(n: int) -> str:
    """A count in words: exact below 10^9, else as a power of ten (``1e+20``)."""
    return str(n) if n < 10**9 else f"{float(n):.3g}"
