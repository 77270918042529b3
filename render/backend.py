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
2. ``llvm_ad_mono`` with libLLVM >= 16 found automatically;
3. otherwise a :class:`BackendError` that says what to install.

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
    "BackendError",
    "find_libllvm",
    "mitsuba",
    "renderer_versions",
    "select_variant",
]

MIN_LLVM_MAJOR: Final = 16
_INSTALL_HINT: Final = (
    "install a libLLVM >= 16 (Debian/Ubuntu: `apt-get install libllvm19`) or set "
    "DRJIT_LIBLLVM_PATH to one, or use a GPU with a cuda_* variant"
)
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
    match = re.search(r"libLLVM[-.]?(\d+)", name) or re.search(r"llvm-(\d+)", path)
    return int(match.group(1)) if match else None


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
        ``DRJIT_LIBLLVM_PATH`` wins when it is set and points to a file.
    """
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and os.path.isfile(env):
        major = _llvm_major(env)
        if major is None or major >= min_major:
            return env
    candidates: list[tuple[int, str]] = []
    for pattern in _SEARCH_GLOBS:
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
def _import_mitsuba() -> ModuleType:
    import mitsuba as mi

    return mi


def mitsuba(variant: str | None = None) -> ModuleType:
    """The ``mitsuba`` module with a variant selected (see :func:`select_variant`)."""
    select_variant(variant)
    return _import_mitsuba()


def renderer_versions() -> dict[str, str]:
    """Python's version and those of the packages a rendered image comes from ("unknown"
    for one not installed): what a run's manifest records and an image cache keys by."""
    import platform
    from importlib import metadata

    out = {"python": platform.python_version()}
    for pkg in ("fslab", "mitsuba", "drjit", "numpy", "scipy", "trimesh"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "unknown"
    return out
