"""The named choices the command line offers, in a module that imports nothing.

The parser of every subcommand is built for ``fslab --help`` as well as for a run, so
its ``choices`` lists must not cost the import of the packages that use them (the
benchmark catalogue, the displacement engines, the exporters: NumPy, SciPy, OpenCV).
Those packages take their names from here, so the command line and the code that
runs a choice cannot disagree.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["ENGINES", "EXPORT_FORMATS", "FSSS_LEVELS", "STEREO_LEVELS", "SUITES", "SuiteName"]

#: The displacement engines the methods can run (:mod:`fslab.reconstruct.displacements`).
ENGINES: tuple[str, ...] = ("piv", "fcd", "flow")

#: The benchmark suites (:mod:`fslab.benchmarks.suite.catalogue`).
SuiteName = Literal["thesis", "quick"]
SUITES: tuple[SuiteName, ...] = ("thesis", "quick")

#: Export formats by name, in the order they are written (:mod:`fslab.exports`).
EXPORT_FORMATS: tuple[str, ...] = ("txt", "mat", "nc")

#: How FS-SS fixes its integration constant (:mod:`fslab.reconstruct.fsss.level`).
FSSS_LEVELS: tuple[str, ...] = ("auto", "visible_mean", "periodic", "known_region")

#: What sets stereo's absolute level (:mod:`fslab.reconstruct.stereo_run`).
STEREO_LEVELS: tuple[str, ...] = ("calibration", "flat_reference")
