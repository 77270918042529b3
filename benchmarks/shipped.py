"""The benchmark files shipped with the package: regression thresholds and sweep specs.

>>> thresholds_path().name
'thresholds.toml'
>>> "orx_reversal" in sweep_names()
True
"""

from __future__ import annotations

from pathlib import Path

from fslab.resources import package_folder, resolve_shipped, shipped_names

__all__ = ["resolve_sweep", "sweep_names", "thresholds_path"]

_PACKAGE = "fslab.benchmarks"


def thresholds_path() -> Path:
    """The versioned regression thresholds of the suites (``thresholds.toml``)."""
    return package_folder(_PACKAGE) / "thresholds.toml"


def sweep_names() -> list[str]:
    """Names of the shipped sweep specs (``sweeps/*.toml``), sorted."""
    return shipped_names(_PACKAGE, "sweeps")


def resolve_sweep(arg: str | Path) -> Path:
    """A sweep spec on the command line: an existing file, else a shipped spec's name."""
    return resolve_shipped(arg, _PACKAGE, what="sweep spec", subfolder="sweeps")
