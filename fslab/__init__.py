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

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    """``fslab.__version__``, read from the installed metadata on first use.

    ``importlib.metadata`` costs about 0.1 s (its e-mail header parser), which the
    start-up of ``fslab --help`` need not pay.
    """
    if name != "__version__":
        raise AttributeError(f"module 'fslab' has no attribute {name!r}")
    from importlib import metadata

    try:
        version = metadata.version("fslab")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        version = "0+unknown"
    globals()["__version__"] = version
    return version
