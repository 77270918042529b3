"""Derive regression thresholds from a finished benchmark run.

``fslab bench --check`` compares a run with the thresholds in
``benchmarks/thresholds.toml``.  Those numbers must come from a measured run,
not from guesses: this module reads a run's ``results.json`` and writes the
TOML block of one suite, each threshold ``factor`` times the magnitude of the
measured value (rounded up to two significant digits), floored so that a
threshold never asks for more than the method can resolve, and commented with
the value it came from and, where the thesis has a number for that metric, the
thesis's number.  A method that failed in the run becomes a ``known_failure``
with the run's reason.

Which metrics are checked depends on the case: a flat has no amplitude, the
dz estimator's amplitude on an OrX wave is the physical reversal (not a
regression target, only its wavelength is), a lens is scored by RMS and max
error, and so on (:data:`PLAN`).

Usage::

    fslab bench thresholds benchmarks/results/thesis_2048 > block.toml

The output replaces the suite's block in ``benchmarks/thresholds.toml`` by
hand, so that a reviewer sees every change in the diff.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from fslab.benchmarks.suite import method_key

__all__ = ["DEFAULT_FLOORS", "PLAN", "DeriveSettings", "derive_block", "round_up_2sig",
           "run_command"]

#: Metrics checked per (case kind or wave orientation, method key). ``corr`` stands for
#: ``correlation_sign = { min = 1 }``: a reversed or flat result fails.
PLAN: dict[str, dict[str, tuple[str, ...]]] = {
    "flat": {
        "stereo/dz": ("mean_height_error_mm", "rms_error_mm"),
        "stereo/slope": ("mean_height_error_mm", "rms_error_mm"),
        "stereo/exact": ("mean_height_error_mm", "rms_error_mm"),
    },
    "ory": {
        "fsss": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                 "mean_height_error_rel_pct", "rms_error_mm", "corr"),
        "stereo/dz": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "rms_error_mm",
                      "corr"),
        "stereo/slope": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "rms_error_mm",
                         "corr"),
        "stereo/exact": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
    },
    "orx": {
        "fsss": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                 "mean_height_error_rel_pct", "rms_error_mm", "corr"),
        # the dz amplitude is the physical reversal (ch. 5.4): only its wavelength is a target
        "stereo/dz": ("wavelength_error_rel_pct", "mean_height_error_rel_pct"),
        "stereo/slope": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "rms_error_mm",
                         "corr"),
        "stereo/exact": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
    },
    "oblique": {
        # the dz estimator is no estimator here (the OrX part of the wave reverses)
        "stereo/slope": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "corr"),
        "stereo/exact": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
    },
    "lens": {
        "fsss": ("rms_error_mm", "max_abs_error_mm"),
        "stereo/dz": ("rms_error_mm", "max_abs_error_mm"),
        "stereo/slope": ("rms_error_mm", "max_abs_error_mm"),
        "stereo/exact": ("rms_error_mm", "max_abs_error_mm"),
    },
    "circular": {
        "fsss": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "rms_error_mm", "corr"),
        "stereo/dz": ("mean_height_error_rel_pct",),
        "stereo/slope": ("amplitude_error_rel_pct", "wavelength_error_rel_pct", "rms_error_mm",
                         "corr"),
        "stereo/exact": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
    },
    "tank": {
        "fsss": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                 "mean_height_error_rel_pct", "rms_error_mm", "corr"),
        # dz: the ripple's amplitude is reversed like OrX (thesis fig. 5.15): only its level
        "stereo/dz": ("mean_height_error_rel_pct",),
        "stereo/slope": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
        "stereo/exact": ("amplitude_error_rel_pct", "wavelength_error_rel_pct",
                         "mean_height_error_rel_pct", "rms_error_mm", "corr"),
    },
}

#: Smallest threshold per metric (units of the metric: % or mm): about half of the acceptance
#: bars of the issues (amplitude 1 %, wavelength 0.5 %, flat mean height 0.05 %, glass-flat
#: mean height 10 um), so that the check flags a regression long before a bar is lost but
#: does not fail on the few 1e-3 px that float32 rendering on another CPU, GPU or LLVM moves
#: a deterministic geometric-mode result.
DEFAULT_FLOORS: dict[str, float] = {
    "amplitude_error_rel_pct": 0.5,
    "wavelength_error_rel_pct": 0.25,
    "mean_height_error_rel_pct": 0.025,
    "mean_height_error_mm": 0.005,
    "rms_error_mm": 0.005,
    "max_abs_error_mm": 0.01,
    "amplitude_error_mm": 0.005,
}


@dataclass(frozen=True)
class DeriveSettings:
    """How thresholds are derived from measured values.

    Parameters
    ----------
    suite : str
        Suite name written into the section headers (``[SUITE.CASE."METHOD"]``).
    factor : float
        Threshold = ``factor`` x |measured value|, before the floor; > 1.
    floors : mapping of str to float
        Minimum threshold per metric (see :data:`DEFAULT_FLOORS`).
    """

    suite: str
    factor: float = 2.0
    floors: Mapping[str, float] = field(default_factory=lambda: dict(DEFAULT_FLOORS))

    def __post_init__(self) -> None:
        if not self.suite or not self.suite.replace("_", "").isalnum():
            raise ValueError(f"suite={self.suite!r}: need a plain name (letters, digits, _)")
        if not (math.isfinite(self.factor) and self.factor > 1.0):
            raise ValueError(f"factor={self.factor!r}: need a finite number > 1")
        bad = [k for k, v in self.floors.items() if not (math.isfinite(v) and v >= 0.0)]
        if bad:
            raise ValueError(f"floors[{bad[0]!r}]={self.floors[bad[0]]!r}: need a finite "
                             "number >= 0")


def round_up_2sig(x: float) -> float:
    """Round ``x`` >= 0 up to two significant digits (0.01234 -> 0.013)."""
    if x < 0 or not math.isfinite(x):
        raise ValueError(f"round_up_2sig({x!r}): need a finite number >= 0")
    if x == 0:
        return 0.0
    e = math.floor(math.log10(x)) - 1
    # round() removes the binary noise of the division before ceil sees it
    return float(math.ceil(round(x / 10.0**e, 9)) * 10.0**e)


def _plan_key(case: str, kind: str) -> str:
    if kind == "wave":
        return "orx" if "orx" in case else "oblique" if "oblique" in case else "ory"
    return kind


def _thesis_note(case: Mapping[str, Any], method: str, metric: str) -> str:
    for ref in case.get("thesis", ()):
        if ref.get("metric") == metric and method.startswith(str(ref.get("method"))):
            return f"; thesis {ref.get('text')} ({ref.get('source')}, real images)"
    return ""


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def derive_block(results: Mapping[str, Any], settings: DeriveSettings) -> str:
    """The TOML block of thresholds for the run ``results`` (a parsed results.json).

    Parameters
    ----------
    results : mapping
        ``results.json`` of ``fslab bench``: needs ``rows`` (one per case and
        method), ``cases`` (with ``name`` and ``thesis``), ``started`` and
        ``command``.
    settings : DeriveSettings

    Returns
    -------
    str
        TOML text: the ``[SUITE]`` table with ``resolution_px`` and one table
        per case and method; every value is commented with its origin.
    """
    rows: Sequence[Mapping[str, Any]] = results.get("rows") or ()
    if not rows:
        raise ValueError("results: no rows (did the run finish?)")
    cases = {c["name"]: c for c in results.get("cases", ())}
    date = str(results.get("started", ""))[:10] or "unknown date"
    s = settings.suite
    lines = [
        f"# Derived by `fslab bench thresholds` from "
        f"`{results.get('command')}`",
        f"# ({date}): each threshold is {settings.factor:g}x |measured value|, rounded up to two "
        "significant digits,",
        "# floored at:",
        *(f"#   {k} {_fmt(v)}" for k, v in settings.floors.items()),
        f"[{s}]",
    ]
    res = results.get("resolution_px") or next(
        (c.get("stats", {}).get("render", {}).get("resolution_px") for c in cases.values()
         if c.get("stats", {}).get("render", {}).get("resolution_px")), None)
    if res:
        lines.append(f"resolution_px = {int(res)}")
    failed: set[tuple[str, str]] = set()
    for row in rows:
        case, kind, mkey = str(row["case"]), str(row["kind"]), method_key(row)
        if row.get("status") != "ok":
            key = (case, str(row["method"]))
            if key in failed:
                continue
            failed.add(key)
            reason = " ".join(str(row.get("error") or "failed").split())[:200].replace('"', "'")
            lines += ["", f"[{s}.{case}.{row['method']}]",
                      f'known_failure = "{reason}"  # run {date}: failed; see the report']
            continue
        metrics = PLAN.get(_plan_key(case, kind), {}).get(mkey, ())
        body: list[str] = []
        for m in metrics:
            if m == "corr":
                v = row.get("correlation_sign")
                if v == 1:
                    body.append(f"correlation_sign = {{ min = 1 }}  # run {date}: +1; a "
                                "reversed or flat result fails")
                continue
            v = row.get(m)
            if v is None or not math.isfinite(float(v)):
                continue
            floor = float(settings.floors.get(m, 0.0))
            lim = round_up_2sig(max(settings.factor * abs(float(v)), floor))
            note = _thesis_note(cases.get(case, {}), mkey, m)
            body.append(f"{m} = {_fmt(lim)}  # run {date}: {float(v):+.4g}"
                        f"{note}")
        if body:
            lines += ["", f'[{s}.{case}."{mkey}"]', *body]
    return "\n".join(lines) + "\n"


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench thresholds`` (:mod:`fslab.cli.bench_tools`): print the
    thresholds block of a finished run; returns the exit status.

    Raises
    ------
    ValueError
        No readable ``results.json``, or one without rows, naming the file.
    """
    path = args.run / "results.json" if args.run.is_dir() else args.run
    try:
        results = json.loads(path.read_text())
        settings = DeriveSettings(suite=args.suite or str(results.get("suite")),
                                  factor=args.factor)
        sys.stdout.write(derive_block(results, settings))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    return 0
