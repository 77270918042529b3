"""The regression thresholds of ``fslab bench --check``: the versioned TOML file and the check.

:func:`load_thresholds` reads ``benchmarks/thresholds.toml`` (or another file
of the same version) and :func:`check` lists each case and metric of a run
that is worse than its threshold, and each failed case.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeGuard

from fslab.benchmarks.cases import METRIC_KEYS
from fslab.benchmarks.suite import method_key
from fslab.tomlfile import read_toml

__all__ = ["CHECKABLE", "CheckResult", "Limit", "Thresholds", "Violation", "check", "finite",
           "load_thresholds"]

#: Metrics a threshold may name.
CHECKABLE: tuple[str, ...] = (*METRIC_KEYS, "piv_rms_px")
_METHOD_KEYS = ("fsss", "stereo", "stereo/dz", "stereo/slope", "stereo/exact")
_THRESHOLDS_VERSION = 1


@dataclass(frozen=True)
class Limit:
    """An allowed range of one metric.

    Parameters
    ----------
    max_abs : float, optional
        The metric's magnitude must not exceed this (signed errors count by
        their size).
    min : float, optional
        The metric must be at least this (e.g. ``correlation_sign = 1``).
    """

    max_abs: float | None = None
    min: float | None = None

    def __post_init__(self) -> None:
        if self.max_abs is None and self.min is None:
            raise ValueError("Limit: need max_abs or min")
        if self.max_abs is not None and not self.max_abs >= 0:
            raise ValueError(f"Limit.max_abs={self.max_abs!r}: need >= 0")

    def ok(self, value: float) -> bool:
        """Whether ``value`` is within the limit."""
        if self.max_abs is not None and abs(value) > self.max_abs:
            return False
        return not (self.min is not None and value < self.min)

    def describe(self) -> str:
        """``|x| <= 0.5``, ``>= 1`` or both."""
        parts = []
        if self.max_abs is not None:
            parts.append(f"|x| <= {self.max_abs:g}")
        if self.min is not None:
            parts.append(f">= {self.min:g}")
        return " and ".join(parts)


@dataclass(frozen=True)
class Thresholds:
    """The thresholds of one suite, from a versioned TOML file.

    Parameters
    ----------
    path : str
        The file.
    version : int
        Its ``version``.
    suite : str
    resolution_px : int or None
        The sensor size the limits were set at (a note if the run differs).
    limits : dict
        ``(case, method key, metric) -> Limit``; method keys ``fsss``,
        ``stereo/dz``, ``stereo/slope``.
    known_failures : dict
        ``(case, method) -> reason``: a failure of that method is expected
        (``known_failure = "..."`` in ``[SUITE.CASE.fsss]`` or
        ``[SUITE.CASE.stereo]``); ``--check`` reports it without failing.
    """

    path: str
    version: int
    suite: str
    resolution_px: int | None
    limits: dict[tuple[str, str, str], Limit]
    known_failures: dict[tuple[str, str], str] = field(default_factory=dict)


def _limit(value: Any, where: str) -> Limit:
    if isinstance(value, bool) or not isinstance(value, int | float | dict):
        raise ValueError(f"{where} = {value!r}: expected a number (max |x|) or "
                         "{ max = X } / { min = X }")
    if isinstance(value, dict):
        bad = set(value) - {"max", "min"}
        if bad:
            raise ValueError(f"{where}: unknown keys {sorted(bad)}; allowed max, min")
        nums = [v for v in value.values() if isinstance(v, bool) or
                not isinstance(v, int | float)]
        if nums:
            raise ValueError(f"{where} = {value!r}: max and min must be numbers")
        mx, mn = value.get("max"), value.get("min")
        try:
            return Limit(max_abs=None if mx is None else float(mx),
                         min=None if mn is None else float(mn))
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None
    try:
        return Limit(max_abs=float(value))
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_thresholds(path: str | Path, suite: str, *,
                    cases: Sequence[str] | None = None) -> Thresholds:
    """Read a suite's thresholds.

    Parameters
    ----------
    path : str or Path
        TOML file: ``version = 1``, then ``[SUITE.CASE."METHOD"]`` tables
        (METHOD ``fsss``, ``stereo/dz``, ``stereo/slope``) of ``metric = X``
        (``|metric| <= X``) or ``metric = { min = X }``, or
        ``known_failure = "reason"`` in ``[SUITE.CASE.fsss]`` /
        ``[SUITE.CASE.stereo]``; an optional ``resolution_px`` in ``[SUITE]``.
    suite : str
        Which suite's section to read.
    cases : sequence of str, optional
        The suite's case names: a thresholds table for any other case is an
        error (a renamed case would otherwise go unchecked).

    Returns
    -------
    Thresholds

    Raises
    ------
    ValueError
        Missing or invalid file, unknown version, case, method or metric.
    """
    p = Path(path)
    data = read_toml(p, "thresholds file")
    version = data.get("version")
    if version != _THRESHOLDS_VERSION:
        raise ValueError(f"thresholds file {str(p)!r}: version = {version!r}; this fslab reads "
                         f"version {_THRESHOLDS_VERSION}")
    section = data.get(suite, {})
    if not isinstance(section, dict):
        raise ValueError(f"thresholds file {str(p)!r}: [{suite}] is not a table")
    res = section.get("resolution_px")
    limits: dict[tuple[str, str, str], Limit] = {}
    known_failures: dict[tuple[str, str], str] = {}
    known = set(cases) if cases is not None else None
    for case, methods in section.items():
        if case in ("resolution_px", "note"):
            continue
        where = f"{p.name}: [{suite}.{case}]"
        if not isinstance(methods, dict):
            raise ValueError(f"{where}: expected a table of methods")
        if known is not None and case not in known:
            raise ValueError(f"{where}: no case {case!r} in suite {suite}")
        for mkey, metrics in methods.items():
            w = f'{p.name}: [{suite}.{case}."{mkey}"]'
            if mkey not in _METHOD_KEYS:
                raise ValueError(f"{w}: method must be one of {', '.join(_METHOD_KEYS)}")
            if not isinstance(metrics, dict):
                raise ValueError(f"{w}: expected a table of metrics")
            for metric, value in metrics.items():
                if metric == "known_failure" and mkey in ("fsss", "stereo"):
                    if not isinstance(value, str) or not value.strip():
                        raise ValueError(f"{w} known_failure: expected the reason as a string")
                    known_failures[(case, mkey)] = value.strip()
                    continue
                if mkey == "stereo":
                    raise ValueError(f'{w} {metric}: [..."stereo"] holds only known_failure; '
                                     'put metrics under "stereo/dz", "stereo/slope" or '
                                     '"stereo/exact"')
                if metric not in CHECKABLE:
                    raise ValueError(f"{w} {metric}: unknown metric; allowed "
                                     f"{', '.join(CHECKABLE)}")
                limits[(case, mkey, metric)] = _limit(value, f"{w} {metric}")
    return Thresholds(path=str(p), version=int(version), suite=suite,
                      resolution_px=int(res) if isinstance(res, int) else None, limits=limits,
                      known_failures=known_failures)


@dataclass(frozen=True)
class Violation:
    """One case and metric worse than its threshold (or a failed case).

    Parameters
    ----------
    case, method, metric : str
        ``metric`` is ``status`` for a failed case or method.
    value : float or None
    limit : str
        The limit, as text.
    reason : str
        One line.
    """

    case: str
    method: str
    metric: str
    value: float | None
    limit: str
    reason: str

    def line(self) -> str:
        """One line for the terminal."""
        return f"{self.case} {self.method} {self.metric}: {self.reason}"


@dataclass(frozen=True)
class CheckResult:
    """What ``--check`` found.

    Parameters
    ----------
    thresholds : Thresholds
    violations : tuple of Violation
    n_checked : int
        Thresholds that applied to this run.
    note : str
        E.g. that the run's resolution differs from the thresholds'.
    known : tuple of str
        Expected failures that happened (``known_failure``), and known
        failures that now pass (to be removed from the file), one line each.
    """

    thresholds: Thresholds
    violations: tuple[Violation, ...]
    n_checked: int
    note: str = ""
    known: tuple[str, ...] = ()

    @property
    def passed(self) -> bool:
        """No violation."""
        return not self.violations

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        t = self.thresholds
        return {"thresholds": t.path, "version": t.version, "suite": t.suite,
                "thresholds_resolution_px": t.resolution_px, "n_checked": self.n_checked,
                "passed": self.passed, "note": self.note, "known": list(self.known),
                "violations": [asdict(v) for v in self.violations]}


def finite(v: Any) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def check(rows: Sequence[Mapping[str, Any]], thresholds: Thresholds, *,
          resolution_px: int | None = None) -> CheckResult:
    """Compare a run's rows with the thresholds.

    Every failed case or method is a violation (metric ``status``) unless the
    file names it a ``known_failure``; every threshold of a case that ran is
    checked; thresholds of cases that did not run (``--only``) are skipped.

    Parameters
    ----------
    rows : sequence of dict
        :attr:`SuiteResult.rows`.
    thresholds : Thresholds
    resolution_px : int, optional
        The run's ``--resolution`` (for the note).

    Returns
    -------
    CheckResult
    """
    out: list[Violation] = []
    known: list[str] = []
    failed: set[tuple[str, str]] = set()
    by_key: dict[tuple[str, str], Mapping[str, Any]] = {}
    ran = {str(r["case"]) for r in rows}
    for r in rows:
        cm = (str(r["case"]), str(r["method"]))
        if r.get("status") != "ok":
            if cm in failed:
                continue
            failed.add(cm)
            reason = f"failed: {r.get('error') or 'no reason given'}"
            if cm in thresholds.known_failures:
                known.append(f"{cm[0]} {cm[1]}: known failure ({thresholds.known_failures[cm]})"
                             f", {reason}")
            else:
                out.append(Violation(cm[0], method_key(r), "status", None, "ok", reason))
        else:
            by_key[(cm[0], method_key(r))] = r
    for (case, method), why in sorted(thresholds.known_failures.items()):
        if case in ran and (case, method) not in failed:
            known.append(f"{case} {method}: listed as known failure ({why}) but passed now; "
                         "remove known_failure and set thresholds")
    n = 0
    for (case, mkey, metric), lim in sorted(thresholds.limits.items()):
        if case not in ran or (case, mkey.split("/")[0]) in failed:
            continue
        n += 1
        row = by_key.get((case, mkey))
        if row is None:
            out.append(Violation(case, mkey, metric, None, lim.describe(),
                                 "no result for this method"))
            continue
        v = row.get(metric)
        if not finite(v):
            out.append(Violation(case, mkey, metric, None, lim.describe(),
                                 f"no value (threshold {lim.describe()})"))
            continue
        x = float(v)
        if not lim.ok(x):
            out.append(Violation(case, mkey, metric, x, lim.describe(),
                                 f"{x:.6g} is worse than the threshold {lim.describe()}"))
    note = ""
    if thresholds.resolution_px and resolution_px and resolution_px != thresholds.resolution_px:
        note = (f"thresholds were set at {thresholds.resolution_px} px; this run is at "
                f"{resolution_px} px")
    return CheckResult(thresholds=thresholds, violations=tuple(out), n_checked=n, note=note,
                       known=tuple(known))
