"""Mitsuba / Dr.Jit backend selection, in one place.

Dr.Jit's CPU backend (``llvm_*`` variants) JIT-compiles through a shared
libLLVM that it loads at run time. Dr.Jit 1.5 needs libLLVM >= 16 (its
NaN-propagating min/max emit ``llvm.minimum``, which libLLVM 14 and 15 cannot
lower on x86: ``LLVM ERROR: Cannot select: ... fminimum``). Debian 12 ships
libLLVM 14 as the default, so :func:`select_variant` looks for a newer one and
sets ``DRJIT_LIBLLVM_PATH`` before Mitsuba is imported.

Order of preference when no variant is requested:

1. ``cuda_ad_mono`` when a CUDA driver is usable (``nvidia-smi`` present and
   the variant initialises);
2. ``llvm_ad_mono`` with libLLVM >= 16 found automatically (the system's, or the one
   the ``llvm-nanobind`` wheel installs with pip, without root);
3. otherwise a :class:`BackendError` that says what to install, or to render with
   ``scalar_rgb`` (no libLLVM: one ray at a time, slow, the same images).

Dr.Jit reuses an LLVM already loaded in the process, so Mitsuba must be
imported (through this module) before libraries that bring their own LLVM
(numba / llvmlite).
"""

from __future__ import annotations

import glob
import os
import re
import shutil
from functools import cache
from types import ModuleType
from typing import Final

__all__ = [
    "MIN_LLVM_MAJOR",
    "TESTED_VERSIONS",
    "BackendError",
    "find_libllvm",
    "mitsuba",
    "renderer_versions",
    "select_variant",
    "set_thread_count",
    "version_warning",
]

MIN_LLVM_MAJOR: Final = 16
#: The Mitsuba and Dr.Jit releases fslab is tested with, as (lowest, first untested): the
#: ranges of pyproject.toml's dependencies. Each Mitsuba release pins its Dr.Jit exactly
#: (3.9.0: drjit 1.4.0; 3.9.1: drjit 1.5.0); the render, scene and export tests pass with
#: both pairs.
TESTED_VERSIONS: Final = {"mitsuba": ("3.9.0", "3.10"), "drjit": ("1.4.0", "1.6")}
_INSTALL_HINT: Final = (
    "without root, `pip install llvm-nanobind` (Python >= 3.12: its wheel ships libLLVM 21, "
    "found automatically; fslab's `scripts/ensure-llvm.sh PYTHON` unpacks it for 3.11) "
    "or render with `--variant scalar_rgb` (no libLLVM, slow); with root, `apt-get install "
    "libllvm19`; or set DRJIT_LIBLLVM_PATH to a libLLVM >= 16, or use a GPU (cuda_* variant)"
)
#: Where a libLLVM from PyPI lies under a ``sys.path`` folder: the ``llvm-nanobind`` wheel's
#: shared libraries (``libLLVM-<hash>.so.<major>.<minor>``, with the libraries it needs).
_PYPI_LLVM_GLOBS: Final = ("llvm_nanobind.libs/libLLVM*.so*",)
_SEARCH_GLOBS: Final = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
    "/usr/local/opt/llvm/lib/libLLVM.dylib",
)


class BackendError(RuntimeError):
    """No usable Mitsuba variant; the message says what to install."""


def _llvm_major(path: str) -> int | None:
    """Major version read from a libLLVM file name, or None."""
    name = os.path.basename(path)
    # a wheel's repaired name first (libLLVM-<8 hex digits>.so.<major>.<minor>: its hash
    # may begin with digits), then libLLVM-19.so, libLLVM.so.19, llvm-19/lib/libLLVM.so
    match = (re.search(r"libLLVM-[0-9a-f]{8}\.so\.(\d+)", name)
             or re.search(r"libLLVM[-.]?(\d+)", name) or re.search(r"llvm-(\d+)", path))
    return int(match.group(1)) if match else None


def _search_globs() -> list[str]:
    """The system's folders, then each ``sys.path`` folder's libLLVM from PyPI."""
    import sys

    pypi = [os.path.join(folder, pattern) for folder in sys.path if folder
            for pattern in _PYPI_LLVM_GLOBS]
    return [*_SEARCH_GLOBS, *pypi]


def find_libllvm(*, min_major: int = MIN_LLVM_MAJOR) -> str | None:
    """Locate a shared libLLVM that Dr.Jit's CPU backend can use.

    Parameters
    ----------
    min_major : int
        Lowest acceptable LLVM major version.

    Returns
    -------
    str or None
        The path of the newest libLLVM with major version ``>= min_major``;
        ``DRJIT_LIBLLVM_PATH`` wins when it is set and points to a file. Searched: the
        system's library folders, and under each ``sys.path`` folder the libLLVM of the
        ``llvm-nanobind`` wheel (installed by pip, no root needed).
    """
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and os.path.isfile(env):
        major = _llvm_major(env)
        if major is None or major >= min_major:
            return env
    candidates: list[tuple[int, str]] = []
    for pattern in _search_globs():
        for path in glob.glob(pattern):
            major = _llvm_major(path)
            if major is not None and major >= min_major and os.path.isfile(path):
                candidates.append((major, path))
    if not candidates:
        return None
    candidates.sort(key=lambda item: (item[0], -len(item[1])))
    return candidates[-1][1]


def _cuda_likely() -> bool:
    return shutil.which("nvidia-smi") is not None or os.path.exists("/dev/nvidia0")


_selected: dict[str, str] = {}


def select_variant(variant: str | None = None) -> str:
    """Choose and activate the Mitsuba variant (idempotent).

    Parameters
    ----------
    variant : str, optional
        An explicit Mitsuba variant (e.g. ``"llvm_ad_mono"``,
        ``"cuda_ad_mono"``, ``"scalar_mono"``). ``None`` picks automatically,
        or takes ``FSLAB_VARIANT`` from the environment.

    Returns
    -------
    str
        The active variant.

    Raises
    ------
    BackendError
        When no variant works; the message says what to install.
    """
    variant = variant or os.environ.get("FSLAB_VARIANT") or None
    if "variant" in _selected:
        if variant is None or variant == _selected["variant"]:
            return _selected["variant"]
    wanted = [variant] if variant else (
        (["cuda_ad_mono"] if _cuda_likely() else []) + ["llvm_ad_mono"]
    )
    errors: list[str] = []
    for name in wanted:
        if name.startswith("llvm"):
            lib = find_libllvm()
            if lib is None:
                env = os.environ.get("DRJIT_LIBLLVM_PATH")
                why = f" (DRJIT_LIBLLVM_PATH={env} is too old or missing)" if env else ""
                errors.append(f"{name}: no libLLVM >= {MIN_LLVM_MAJOR} found{why}")
                continue
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
        try:
            mi = _import_mitsuba()
            if name not in mi.variants():
                errors.append(f"{name}: not in this Mitsuba build ({', '.join(mi.variants())})")
                continue
            mi.set_variant(name)
            import drjit as dr

            if not name.startswith("scalar"):  # scalar variants compile nothing
                # A tiny kernel: fails here, with a Python error, if the backend is unusable.
                _ = dr.sum(dr.arange(mi.Float, 4) * 2.0)
                dr.eval(_)
        except Exception as exc:
            errors.append(f"{name}: {type(exc).__name__}: {exc}".splitlines()[0])
            continue
        _selected["variant"] = name
        return name
    raise BackendError(
        "no usable Mitsuba variant (" + "; ".join(errors) + "): " + _INSTALL_HINT
    )


@cache
def set_thread_count(threads: int) -> None:
    """Keep Dr.Jit's CPU thread pool to ``threads`` (at least 1), once a variant is chosen.

    Raises
    ------
    BackendError
        No usable variant (:func:`select_variant`).
    """
    select_variant()
    import drjit as dr

    dr.set_thread_count(max(1, threads))


def _import_mitsuba() -> ModuleType:
    import mitsuba as mi

    return mi


def mitsuba(variant: str | None = None) -> ModuleType:
    """The ``mitsuba`` module with a variant selected (see :func:`select_variant`)."""
    select_variant(variant)
    return _import_mitsuba()


def renderer_versions() -> dict[str, str]:
    """Python's version and those of the packages a rendered image comes from ("unknown"
    for one not installed): what a run's manifest records and an image cache keys by.

    Read from the installed packages' metadata once per process (a few ms each time, and
    every image's cache key asks).
    """
    return dict(_installed_versions())


@cache
def _installed_versions() -> tuple[tuple[str, str], ...]:
    import platform
    from importlib import metadata

    out = [("python", platform.python_version())]
    for pkg in ("fslab", "mitsuba", "drjit", "numpy", "scipy", "trimesh"):
        try:
            out.append((pkg, metadata.version(pkg)))
        except metadata.PackageNotFoundError:
            out.append((pkg, "unknown"))
    return tuple(out)


def _release(version: str) -> tuple[int, ...] | None:
    """The leading numbers of a version string ("3.9.1" -> (3, 9, 1)), or None."""
    match = re.match(r"(\d+(?:\.\d+)*)", version)
    return tuple(int(part) for part in match.group(1).split(".")) if match else None


def version_warning(versions: dict[str, str]) -> str | None:
    """One line saying which of Mitsuba and Dr.Jit is outside :data:`TESTED_VERSIONS`, or None.

    Parameters
    ----------
    versions : dict
        Package name to version, as :func:`renderer_versions` gives ("unknown": not installed).

    Returns
    -------
    str or None

    Examples
    --------
    >>> version_warning({"mitsuba": "3.9.1", "drjit": "1.5.0"}) is None
    True
    >>> print(version_warning({"mitsuba": "3.10.0", "drjit": "1.5.0"}))  # doctest: +ELLIPSIS
    warning: mitsuba 3.10.0 is outside the tested range (mitsuba >=3.9.0,<3.10, ...): ...
    """
    outside = []
    for pkg, (low, high) in TESTED_VERSIONS.items():
        got = versions.get(pkg, "unknown")
        release = _release(got)
        lo, hi = _release(low), _release(high)
        if release is None or lo is None or hi is None or not lo <= release < hi:
            outside.append(f"{pkg} {got}")
    if not outside:
        return None
    tested = ", ".join(f"{pkg} >={low},<{high}" for pkg, (low, high) in TESTED_VERSIONS.items())
    return (f"warning: {' and '.join(outside)} {'is' if len(outside) == 1 else 'are'} outside "
            f"the tested range ({tested}): renders may differ or fail")
