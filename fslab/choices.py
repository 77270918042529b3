"""The named choices the command line offers, in a module that imports nothing.

The parser of every subcommand is built for ``fslab --help`` as well as for a run, so
its ``choices`` lists must not cost the import of the packages that use them (the
benchmark catalogue, the displacement engines, the exporters: NumPy, SciPy, OpenCV).
Those packages take their names from here, so the command line and the code that
runs a choice cannot disagree.
"""

from __future__ import annotations

from typing import Literal

__all__ = ["COMPARISON_CASES", "COMPARISON_WAVELENGTHS_PX", "ENGINES", "EXPORT_FORMATS",
           "FSSS_LEVELS", "PEER_REFERENCES", "REAL_PAIRS", "SCALING_MIN_RESOLUTION_PX",
           "SCALING_RESOLUTIONS_PX", "SCALING_SCENE", "STEREO_LEVELS", "STUDIES", "SUITES",
           "SuiteName"]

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

#: The study figures a sweep can draw (:mod:`fslab.benchmarks.report.studies`).
STUDIES: tuple[str, ...] = ("reversal_map", "orientation", "setup")

#: The reference images a rendered PIV peer pair can start from
#: (:data:`fslab.benchmarks.peer_piv.REFERENCE_LANDING`).
PEER_REFERENCES: tuple[str, ...] = ("flat_reference", "reference")

#: OpenPIV's recorded pairs (:data:`fslab.benchmarks.real_pairs.PAIRS`).
REAL_PAIRS: tuple[str, ...] = ("test1", "test4")

#: The suite cases the engine comparison runs (:data:`fslab.benchmarks.engine_comparison.CASES`)
#: and the wavelengths (px) of its resolution sweep.
COMPARISON_CASES: tuple[str, ...] = ("wave_orx_a10", "wave_ory_a10", "lens_convex",
                                     "lens_concave", "tank_droplet", "wave_ory_a10_phys")
COMPARISON_WAVELENGTHS_PX: tuple[int, ...] = (16, 24, 32, 48, 64, 96, 128, 192, 256)

#: The cost-growth benchmark's sensors (px), its smallest (8 px PIV windows, a 7 x 7
#: target) and its scene (:mod:`fslab.benchmarks.scaling.stages`).
SCALING_RESOLUTIONS_PX: tuple[int, ...] = (512, 1024, 2048, 4096)
SCALING_MIN_RESOLUTION_PX = 64
SCALING_SCENE = "plexiglas_wave_orx"
