"""fslab.benchmarks: the thesis suites, parameter sweeps, reports and data sets.

Joins rendering and reconstruction: :mod:`~fslab.benchmarks.cases` renders (or
reuses) one case and runs its methods, :mod:`~fslab.benchmarks.suite` runs the
thesis cases, :mod:`~fslab.benchmarks.report` writes the report and checks the
regression thresholds, :mod:`~fslab.benchmarks.sweep` runs parameter studies on
Dask, :mod:`~fslab.benchmarks.report.studies` draws their figures,
:mod:`~fslab.benchmarks.dataset` exports learning data sets and
:mod:`~fslab.benchmarks.peer_piv` compares the PIV with OpenPIV.
"""

__all__: list[str] = []
