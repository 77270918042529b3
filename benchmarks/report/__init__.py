"""The benchmark report: tables, figures, thresholds, from one :class:`SuiteResult`.

:func:`write_report` writes, into the suite's output folder,

``report.md``
    Header (command, machine, versions), the thesis's numbers beside ours, a
    results table per case and method, the failures with their reasons, the
    regression check, the performance section and the figures (linked from
    ``figures/``).
``report.html``
    The same, self-contained: the figures embedded as base64 PNG, no external
    file, script or style sheet.
``results.json``
    Everything: cases, rows, per-case timings and memory, performance,
    machine, check.
``results.csv``
    One row per case, method and estimator (:data:`CSV_COLUMNS`).
``figures/<case>/*.png``
    The reconstruction's figures (sections X0 and Y0 and the mean profiles
    against the exact profile, height and error maps, dx / dy / dz pseudo
    vector contours) copied from the runs, plus a 3-D and contour map of each
    reconstructed height and, where FS-SS and Stereo-PIV-SS ran on the same
    case, the FS-SS height beside dz, dx and dy as the thesis's fig. 5.16.

The thresholds of ``fslab bench --check`` live in a versioned TOML file
(``benchmarks/thresholds.toml``); :func:`load_thresholds` reads it and
:func:`check` lists each case and metric that is worse.

Modules: :mod:`~fslab.benchmarks.report.thresholds` (the thresholds file and
the check), :mod:`~fslab.benchmarks.report.tables` (the tables),
:mod:`~fslab.benchmarks.report.figures` (the figures) and
:mod:`~fslab.benchmarks.report.writers` (:func:`write_report`).
"""

from fslab.benchmarks.report.thresholds import (
    CheckResult,
    Limit,
    Thresholds,
    Violation,
    check,
    load_thresholds,
)
from fslab.benchmarks.report.writers import CSV_COLUMNS, write_report

__all__ = [
    "CSV_COLUMNS",
    "CheckResult",
    "Limit",
    "Thresholds",
    "Violation",
    "check",
    "load_thresholds",
    "write_report",
]
