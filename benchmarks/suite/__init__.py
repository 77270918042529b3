"""The benchmark suites: every case of the thesis, run by every method that applies.

Two suites hold the same cases:

``thesis``
    The thesis's camera (2048 x 2048 px at 0.0518 mm/px, a 106 mm field of view) and PIV
    windows; the real numbers (about 35 min with ``--jobs 2`` on 2 cores).
``quick``
    Each case shrunk to 256 x 256 px at 0.2 mm/px (51.2 mm field of view,
    0.8 mm dots, 80 mm pattern and slab, an 11 x 11 target at 5 mm pitch, 4
    samples per pixel) with windows to match; a few minutes on 2 cores. The
    same physics at a coarser sampling: its numbers are loose, its structure
    is the thesis suite's. (A 19.2 mm field of view is too small: the two
    stereo cameras cross a 20 mm slab h tan(alpha) to either side of the
    centre, 8.7 mm at 23.5 deg, and the view they share vanishes.)

Cases (names as in ``--only``): ``flat20_a05 .. flat20_a23p5`` (20 mm
Plexiglas flat at 5, 10, 15 and 23.5 deg), ``flat_glass_1p88``,
``flat_glass_10``, ``wave_orx_a05 .. wave_orx_a23p5`` and ``wave_ory_*``
(Plexiglas wave at each angle; FS-SS once per orientation, on the 10 deg
case: the vertical camera does not depend on the stereo angle),
``lens_convex``, ``lens_concave``, ``circular_appB``, ``tank_droplet``,
``tank_two_source`` and, in physical mode (path tracer, Fresnel, sensor
noise), ``flat20_a10_phys``, ``wave_ory_a10_phys`` and ``tank_droplet_phys``.
FS-SS is not run on the flats (a flat has no slope: FS-SS returns its reference
height by construction).

:func:`run_suite` renders (or reuses) and reconstructs each case with
:func:`fslab.benchmarks.cases.run_case`, which never raises, so a failing case is
reported with its reason while the others run on; it records the end-to-end
time and peak memory of each case, the machine, and compares fslab's PIV with
OpenPIV on image pairs of the same run. :mod:`fslab.benchmarks.report` writes the
report.

Modules: :mod:`~fslab.benchmarks.suite.catalogue` (the cases, :func:`get_suite`),
:mod:`~fslab.benchmarks.suite.runner` (:func:`run_suite`),
:mod:`~fslab.benchmarks.suite.machine` (:func:`machine_info`),
:mod:`~fslab.benchmarks.suite.peer` (fslab's PIV against OpenPIV) and
:mod:`~fslab.benchmarks.suite.twins` (the checkerboard twins FCD runs on,
``fslab bench --engine fcd``).
"""

from fslab.benchmarks.suite.catalogue import (
    BASE_RESOLUTION,
    QUICK_OVERRIDES,
    SUITES,
    BenchCase,
    SuiteName,
    ThesisRef,
    case_on_engine,
    get_suite,
    method_key,
)
from fslab.benchmarks.suite.machine import machine_info
from fslab.benchmarks.suite.runner import SuiteResult, run_suite

__all__ = [
    "BASE_RESOLUTION",
    "QUICK_OVERRIDES",
    "SUITES",
    "BenchCase",
    "SuiteName",
    "SuiteResult",
    "ThesisRef",
    "case_on_engine",
    "get_suite",
    "machine_info",
    "method_key",
    "run_suite",
]
