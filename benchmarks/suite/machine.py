"""What a suite ran on: host, CPU, memory, OS, package versions, git commit."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

from fslab.cpus import usable_cpus

__all__ = ["machine_info"]


def _package_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except (OSError, ValueError):
        pass
    return None


def _git(out: Path | None = None) -> dict[str, Any]:
    """Commit of the checkout and whether tracked files differ from it.

    The report folder ``out`` is left out of the comparison: a committed report
    being regenerated is the run's output, not a change to what made it.
    """
    root = Path(__file__).resolve().parents[2]  # the source checkout, when there is one
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return {"commit": None, "dirty": None}  # an installed package: its version says it
    spec = ["--", "."]
    if out is not None:
        try:
            spec.append(f":(exclude){out.resolve().relative_to(root)}")
        except ValueError:  # report outside the checkout
            pass
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *spec],
                               cwd=root, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": bool(dirty)}


def machine_info(report_dir: Path | None = None) -> dict[str, Any]:
    """Host, CPU, memory, OS, Python and package versions, git commit, load average.

    ``report_dir`` (the run's output) does not count as an uncommitted change.
    """
    cores_usable = usable_cpus()
    try:
        load: list[float] | None = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    packages = ("fslab", "mitsuba", "drjit", "numpy", "scipy", "matplotlib",
                "opencv-python-headless", "openpiv", "tqdm", "dask")
    return {
        "host": platform.node(), "os": platform.platform(), "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(), "cpus_usable": cores_usable,
        "memory_gib": _memory_gib(), "load_average_at_start": load,
        "python": sys.version.split()[0],
        "packages": {p: _package_version(p) for p in packages},
        "git": _git(report_dir),
    }
