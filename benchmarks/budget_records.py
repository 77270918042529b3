"""The records of an error budget: a sensitivity, a Monte Carlo distribution, a measured
error confronted with it.

Plain frozen values, shared by the budget's run (:mod:`fslab.benchmarks.budget`), its
summary over several cases (:mod:`fslab.benchmarks.budget_summary`) and their figures
(:mod:`fslab.benchmarks.report.budget_figures`), which import them from here and not
from each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Confrontation", "MonteCarlo", "Sensitivity"]


@dataclass(frozen=True)
class Sensitivity:
    """How one error metric follows one imperfection (one-at-a-time).

    Attributes
    ----------
    imperfection, metric : str
    per_unit : float
        Slope of the straight-line fit: metric change per unit of imperfection.
    at_plausible : float
        ``per_unit * plausible``: the change at the plausible magnitude.
    linearity : float
        Largest departure of the points from the line, over ``|at_plausible|``
        (0: linear; NaN when the change is nil; large for an error that grows
        both ways, as an RMS does: then read ``at_minus`` and ``at_plus``).
    at_minus, at_plus : float
        The measured change from the baseline at -plausible (NaN for an
        imperfection without a sign) and +plausible.
    values, errors : tuple of float
        The magnitudes (the baseline's 0 included) and the metric at each.
    """

    imperfection: str
    metric: str
    per_unit: float
    at_plausible: float
    linearity: float
    values: tuple[float, ...]
    errors: tuple[float, ...]
    at_minus: float = math.nan
    at_plus: float = math.nan

    @property
    def largest_change(self) -> float:
        """The larger magnitude of the two measured changes (0 if neither is finite)."""
        return max((abs(v) for v in (self.at_minus, self.at_plus) if math.isfinite(v)),
                   default=0.0)


@dataclass(frozen=True)
class MonteCarlo:
    """The distribution of one error metric over the Monte Carlo cases."""

    metric: str
    n: int
    mean: float
    std: float
    p05: float
    p50: float
    p95: float
    values: tuple[float, ...]

    def n_reaching(self, measured: float) -> int:
        """How many cases have an error at least as large as ``measured`` in magnitude:
        how often the imperfections alone reach a measured error (whose sign a source
        seldom gives)."""
        return int(np.sum(np.abs(np.asarray(self.values)) >= abs(measured)))


@dataclass(frozen=True)
class Confrontation:
    """One measured error against its case's Monte Carlo.

    Attributes
    ----------
    case : str
        The budget's folder name.
    method, estimator, metric : str
    measured : float
        The measured error (a source's, e.g. the thesis's real-image value).
    own : float
        The method's own error: the budget's case without imperfections (NaN if absent).
    n_reaching, n : int
        Monte Carlo cases whose error is at least as large in magnitude, and all cases.
    p05, p50, p95, largest : float
        The Monte Carlo's quantiles and its largest error in magnitude.
    dominant : str
        The imperfection that moves the metric most (one at a time), with its change.
    verdict : str
        ``"explained"``, ``"at the edge"``, ``"not explained"`` or ``"the method alone"``.
    """

    case: str
    method: str
    estimator: str
    metric: str
    measured: float
    own: float
    n_reaching: int
    n: int
    p05: float
    p50: float
    p95: float
    largest: float
    dominant: str
    verdict: str
