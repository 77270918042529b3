"""fslab: synthetic refraction-based free-surface measurement with exact truth.

One namespace in four layers, each importing only the ones below
(``docs/architecture.md``):

- the core: :mod:`fslab.rundir` (the run directory), :mod:`fslab.sections`
  (plain-data scene sections), :mod:`fslab.camera`, :mod:`fslab.resolution`,
  :mod:`fslab.validate`, :mod:`fslab.scenes` (shipped scene files);
- :mod:`fslab.render` (Mitsuba rendering and the exact truth) and
  :mod:`fslab.reconstruct` (PIV, FS-SS, Stereo-PIV-SS, scoring; no Mitsuba);
- :mod:`fslab.benchmarks` (suites, sweeps, reports);
- :mod:`fslab.cli` (the ``fslab`` command).

Importing :mod:`fslab` itself loads nothing heavy.
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("fslab")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
