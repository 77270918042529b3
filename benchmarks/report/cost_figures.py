"""The figures of the cost-growth benchmark and of the engine comparison (matplotlib, Agg,
no pyplot), drawn from plain series that :mod:`fslab.benchmarks.scaling.summary` and
:mod:`fslab.benchmarks.engine_comparison` compute from their results."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fslab.benchmarks.report.figures import save_figure

__all__ = ["draw_comparison", "draw_scaling"]

#: (sensor size N in px, value) points of one curve.
Points = Sequence[tuple[int, float]]


def draw_scaling(panels: Mapping[str, Mapping[str, Points]], per_image: Points,
                 sizes_px: Sequence[int], scene: str, path: Path) -> Path:
    """Two log-log panels against the pixel count: each stage's time and its peak memory,
    with a slope-1 reference (cost proportional to the pixel count).

    Parameters
    ----------
    panels : mapping of str to mapping of str to points
        ``{"time [s]": {stage title: points}, "peak memory (RSS) [MiB]": {...}}``, in
        panel order, the time panel first.
    per_image : points
        The render's time per image (on the time panel).
    sizes_px : sequence of int
        The sensor sizes measured, smallest first.
    scene : str
        Named in the title.
    path : Path
        PNG to write.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    fig = Figure(figsize=(11, 4.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for k, (ax, (label, curves)) in enumerate(zip(axes, panels.items(), strict=True)):
        firsts: list[float] = []
        for title, pts in curves.items():
            if pts:
                ax.loglog([n * n for n, _ in pts], [v for _, v in pts], "o-", label=title)
                firsts.append(pts[0][1])
        if k == 0 and per_image:
            ax.loglog([n * n for n, _ in per_image], [v for _, v in per_image], "s--",
                      color="0.4", label="render, per image")
        if firsts and sizes_px:
            p0 = sizes_px[0] ** 2
            p1 = sizes_px[-1] ** 2
            p1 = p1 if p1 > p0 else 4 * p0
            y0 = math.exp(sum(math.log(v) for v in firsts) / len(firsts))
            ax.loglog([p0, p1], [y0, y0 * p1 / p0], ":", color="k", lw=1.2,
                      label="slope 1 (∝ pixels)")
        if sizes_px:
            ax.set_xticks([n * n for n in sizes_px], [f"{n}²" for n in sizes_px])
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("pixels per image (N² for an N x N px sensor)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("time per stage", fontsize=10)
    axes[1].set_title("peak memory per stage (its own process)", fontsize=10)
    fig.suptitle(f"Cost growth with the sensor resolution, {scene}", fontsize=11)
    return save_figure(fig, path)


def draw_comparison(sweep: Mapping[str, tuple[Sequence[float], Sequence[float], float | None]],
                    resolved_pct: float, bars: Mapping[str, Sequence[float]],
                    bar_labels: Sequence[str], path: Path) -> Path:
    """The resolution sweep (amplitude error against wavelength, per engine) beside the
    headline errors (per engine, log scale).

    Parameters
    ----------
    sweep : mapping of str to (sequence of float, sequence of float, float or None)
        Per engine: the wavelengths (mm), the FS-SS amplitude error (%) at each and the
        smallest wavelength resolved (None: none).
    resolved_pct : float
        The error band within which a wavelength counts as resolved (shaded).
    bars : mapping of str to sequence of float
        Per engine, the magnitude of each headline error (NaN: not measured).
    bar_labels : sequence of str
        The headline errors' names.
    path : Path
        PNG to write.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    engines = list(sweep)
    fig = Figure(figsize=(12, 4.6), layout="constrained")
    ax, bx = fig.subplots(1, 2, width_ratios=(1, 1.3))
    for e, (lam, err, res) in sweep.items():
        line = ax.semilogx(lam, err, "o-", label=e)[0]
        if res is not None:
            ax.axvline(res, color=line.get_color(), lw=0.8, ls=":")
    ax.axhspan(-resolved_pct, resolved_pct, color="0.9", zorder=0)
    ticks = sorted({lam for lams, _, _ in sweep.values() for lam in lams})
    ax.set_xticks(ticks, [f"{t:.3g}" for t in ticks], fontsize=8)
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("wavelength [mm]")
    ax.set_ylabel("FS-SS amplitude error [%]")
    ax.set_ylim(-60, 20)
    ax.set_title("resolution (dotted: within 5 %)", fontsize=10)
    ax.legend()
    y = np.arange(len(bar_labels))
    height = 0.8 / max(len(engines), 1)
    for k, e in enumerate(engines):
        bx.barh(y + (k - (len(engines) - 1) / 2) * height, bars[e], height, label=e)
    bx.set_yticks(y, list(bar_labels), fontsize=8)
    bx.invert_yaxis()
    bx.set_xscale("log")
    bx.set_xlabel("|error| (% or mm, as labelled)")
    bx.set_title("the thesis cases", fontsize=10)
    bx.legend()
    return save_figure(fig, path)
