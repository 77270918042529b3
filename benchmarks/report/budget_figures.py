"""The error budget's figures: a tornado chart of the contributions and the Monte Carlo
histograms (matplotlib, Agg, no pyplot)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fslab.benchmarks.report.figures import save_figure

if TYPE_CHECKING:
    from fslab.benchmarks.budget_records import Confrontation, MonteCarlo, Sensitivity

__all__ = ["plot_confrontation", "plot_monte_carlo", "plot_tornado"]

_LABELS = {"mean_height_error_rel_pct": "mean height error [%]",
           "amplitude_error_rel_pct": "amplitude error [%]",
           "wavelength_error_rel_pct": "wavelength error [%]",
           "mean_height_error_mm": "mean height error [mm]",
           "rms_error_mm": "RMS error [mm]",
           "max_abs_error_mm": "largest error [mm]"}


def plot_tornado(sens: Sequence[Sensitivity], bands: Mapping[str, str], path: Path, *,
                 title: str = "") -> Path:
    """Per metric, each imperfection's change of the error at -plausible and +plausible,
    largest first.

    Parameters
    ----------
    sens : sequence of Sensitivity
    bands : mapping of str to str
        Each imperfection's band as a label (``"±0.02 mm"``).
    path : Path
        PNG to write.
    title : str

    Returns
    -------
    Path
    """
    from matplotlib.figure import Figure

    metrics = [m for m in _LABELS if any(s.metric == m for s in sens)]
    cols = min(max(len(metrics), 1), 2)
    rows_n = -(-max(len(metrics), 1) // cols)
    per = 0.45 * max((sum(s.metric == m for s in sens) for m in metrics), default=1) + 1.6
    fig = Figure(figsize=(6.5 * cols, per * rows_n), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows_n, cols)).ravel()
    for ax in axes[len(metrics):]:
        ax.set_axis_off()
    for ax, metric in zip(axes, metrics, strict=False):
        rows = sorted((s for s in sens if s.metric == metric), key=lambda s: s.largest_change)
        y = np.arange(len(rows))
        lo = [s.at_minus if np.isfinite(s.at_minus) else 0.0 for s in rows]  # no sign: none
        hi = [s.at_plus for s in rows]
        ax.barh(y, lo, color="tab:blue", label="at -plausible")
        ax.barh(y, hi, color="tab:orange", alpha=0.8, label="at +plausible")
        ax.set_yticks(y, [f"{s.imperfection} ({bands.get(s.imperfection, '')})" for s in rows],
                      fontsize="small")
        ax.axvline(0.0, color="black", lw=0.8)
        ax.set_xlabel(f"change of the {_LABELS[metric]}")
        ax.grid(True, axis="x", alpha=0.3)
        ax.legend(loc="lower right", fontsize="small")
    if title:
        fig.suptitle(f"Error budget, one imperfection at a time: {title}")
    return save_figure(fig, path, dpi=110)


def plot_monte_carlo(mcs: Sequence[MonteCarlo], measured: Mapping[str, float], path: Path, *,
                     title: str = "") -> Path:
    """Per metric, the histogram of the Monte Carlo errors with its median and 5-95 % band,
    and a measured value where one is given.

    Parameters
    ----------
    mcs : sequence of MonteCarlo
    measured : mapping of str to float
        Measured errors by metric (e.g. the thesis's), marked in red (the opposite value
        dashed: a source seldom gives the sign).
    path : Path
        PNG to write.
    title : str

    Returns
    -------
    Path
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.8 * max(len(mcs), 1), 3.8), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, max(len(mcs), 1)))
    for ax, m in zip(axes, mcs, strict=False):
        v = np.asarray(m.values)
        ax.hist(v, bins=max(5, min(30, v.size // 2)), color="tab:gray", alpha=0.8)
        ax.axvline(m.p50, color="black", lw=1.2, label="median")
        ax.axvspan(m.p05, m.p95, color="tab:blue", alpha=0.15, label="5-95 %")
        meas: Any = measured.get(m.metric)
        if meas is not None:
            ax.axvline(float(meas), color="tab:red", lw=2.0, label=f"measured {meas:g}")
            # a source seldom gives the sign: the opposite value, dashed
            ax.axvline(-float(meas), color="tab:red", lw=1.2, ls="--")
        ax.set_xlabel(_LABELS.get(m.metric, m.metric))
        ax.set_ylabel("cases")
        ax.set_title(f"{m.n} cases", fontsize="small")
        ax.legend(fontsize="small")
    if title:
        fig.suptitle(f"Monte Carlo over every imperfection: {title}")
    return save_figure(fig, path, dpi=110)


def plot_confrontation(conf: Sequence[Confrontation], values: Sequence[Sequence[float]],
                       path: Path) -> Path:
    """Per measured error, the magnitudes of its Monte Carlo's cases (gray ticks), the
    method's own error (cross) and the measured one (red), on a log axis.

    Parameters
    ----------
    conf : sequence of Confrontation
    values : sequence of sequence of float
        Each confrontation's Monte Carlo errors.
    path : Path
        PNG to write.

    Returns
    -------
    Path
    """
    import math

    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 0.45 * max(len(conf), 1) + 1.4), layout="constrained")
    ax = fig.subplots()
    floor = 1e-5  # a zero error drawn at the axis's left end
    for k, (c, vals) in enumerate(zip(conf, values, strict=True)):
        v = np.abs(np.asarray(vals, dtype=float))
        ax.plot(np.maximum(v, floor), np.full(v.size, k), "|", color="tab:gray", ms=8,
                label="Monte Carlo cases" if k == 0 else None)
        ax.plot([abs(c.measured)], [k], "o", color="tab:red", ms=7,
                label="measured" if k == 0 else None)
        if math.isfinite(c.own):
            ax.plot([max(abs(c.own), floor)], [k], "x", color="black",
                    label="method alone" if k == 0 else None)
    ax.set_yticks(range(len(conf)), [f"{c.case}: {c.metric}" for c in conf],
                  fontsize="small")
    ax.set_xscale("log")
    ax.set_xlabel("|error| (% or mm, as the metric)")
    ax.grid(True, axis="x", which="both", alpha=0.3)
    ax.invert_yaxis()
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    fig.suptitle("Measured errors against the budgets' Monte Carlo")
    return save_figure(fig, path, dpi=110)
