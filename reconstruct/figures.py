"""Figures of a reconstruction: against the exact height, the PIV's quality, the exact
estimator's diagnostics, and a time series' space-time map and animation (matplotlib, Agg,
no pyplot).

The only module of :mod:`fslab.reconstruct` that writes files.  Arrays follow the
convention of :mod:`fslab.reconstruct.metrics`: ``h[i, j]`` at ``(x_mm[j], y_mm[i])``,
mm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.metrics import sections
from fslab.rundir import HeightSeries

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["plot_calibration_residuals", "plot_engine_quality", "plot_exact_diagnostics",
           "plot_height_and_error", "plot_piv_quality", "plot_profiles",
           "plot_series_animation", "plot_spacetime"]


#: Each panel's title just above its axes (matplotlib's own place for axes with their
#: ticks below): given, it is not placed anew on each draw by measuring every axes'
#: labels, a fifth of the drawing's time.
TITLE_Y = 1.0


def _figure(width_in: float, height_in: float, *, title: bool = True,
            left_in: float = 0.75, bottom_in: float = 0.6, right_in: float = 0.35,
            wspace: float = 0.3, hspace: float = 0.35) -> Figure:
    """A figure with a fixed layout: margins in inches (the axis labels' and the title's
    room), the gaps between panels as a share of a panel, whatever the figure's size.

    Matplotlib's constrained layout placed the panels by measuring every label on each
    draw, half the drawing's time; the panels here hold labels of the same kinds each
    time, so fixed margins give them room for less (the colour bars take their share of
    their panel, as ``Figure.colorbar`` does; ``tests/reconstruct/test_figure_layout.py``
    checks that nothing leaves the figure or overlaps)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in))
    top_in = 0.7 if title else 0.4  # the suptitle above the panels' titles
    fig.subplots_adjust(left=left_in / width_in, right=1 - right_in / width_in,
                        bottom=bottom_in / height_in, top=1 - top_in / height_in,
                        wspace=wspace, hspace=hspace)
    return fig


def _save(fig: Figure, path: str | Path, dpi: int) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=dpi)
    return out


def _colorbar(fig: Figure, im: Any, ax: Any, label: str) -> None:
    """The colour bar of ``im`` beside ``ax``; values below 1e-3 or from 1e3 up are
    ticked as a mantissa with the power of ten above the bar, so that the tick labels
    stay as narrow as the figure's fixed right margin allows (an error map of a few
    tenths of a micrometre would otherwise write ``-0.00025`` on every tick)."""
    from matplotlib.ticker import ScalarFormatter

    ticks = ScalarFormatter()
    ticks.set_powerlimits((-3, 3))
    fig.colorbar(im, ax=ax, label=label, shrink=0.85, format=ticks)


def _object_map(fig: Figure, ax: Any, data: NDArray[np.float64], x: NDArray[np.float64],
                y: NDArray[np.float64], name: str, unit: str, cmap: str,
                lim: tuple[float | None, float | None]) -> None:
    """One map on the object grid, x to the right and y up whatever the grids' order."""
    shown = data[:, ::-1] if x[-1] < x[0] else data
    im = ax.imshow(shown, extent=(x.min(), x.max(), y.min(), y.max()),
                   origin="lower" if y[-1] >= y[0] else "upper", cmap=cmap,
                   vmin=lim[0], vmax=lim[1], aspect="equal", interpolation="nearest")
    ax.set_title(name, y=TITLE_Y)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    _colorbar(fig, im, ax, unit)


def _vector_map(fig: Figure, ax: Any, x_px: ArrayLike, y_px: ArrayLike,
                data: NDArray[np.float64], marked: ArrayLike, what: str, *, cmap: str,
                lim: tuple[float | None, float | None], title: str, label: str) -> None:
    """One map on a camera's vector grid (image axes, y down), ``marked`` vectors as red x."""
    xs, ys = np.asarray(x_px, dtype=np.float64), np.asarray(y_px, dtype=np.float64)
    im = ax.imshow(data, extent=(xs.min(), xs.max(), ys.max(), ys.min()), cmap=cmap,
                   vmin=lim[0], vmax=lim[1], aspect="equal", interpolation="nearest")
    iy, ix = np.nonzero(np.asarray(marked, dtype=bool))
    if iy.size:
        ax.plot(xs[ix], ys[iy], "x", color="red", ms=3, label=f"{what} ({iy.size})")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title, fontsize=9, y=TITLE_Y)
    ax.set_xlabel("x [px]")
    ax.set_ylabel("y [px]")
    _colorbar(fig, im, ax, label)


def plot_profiles(
    h_rec_mm: ArrayLike,
    h_true_mm: ArrayLike,
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    path: str | Path,
    *,
    title: str | None = None,
    label: str = "reconstructed",
    dpi: int = 120,
) -> Path:
    """Sections X0, Y0 and mean profiles meanX0, meanY0, reconstructed vs exact.

    Parameters
    ----------
    h_rec_mm, h_true_mm : array_like, shape (ny, nx)
        Heights, mm (NaNs ignored in the means).
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
    path : str or Path
        PNG to write (parent folders are created).
    title : str, optional
        Figure title.
    label : str
        Legend entry of the reconstruction (e.g. the method name).
    dpi : int
        Resolution.

    Returns
    -------
    Path
        The written file.
    """
    sr = sections(h_rec_mm, x_mm, y_mm)
    st = sections(h_true_mm, x_mm, y_mm)
    fig = _figure(11, 7.5, title=bool(title), left_in=1.15, wspace=0.28)
    axes = fig.subplots(2, 2)
    panels = (
        (axes[0, 0], sr.y_mm, st.x0_mm, sr.x0_mm, f"X0 (x = {sr.x0_at_mm:.3g} mm)", "y [mm]"),
        (axes[0, 1], sr.x_mm, st.y0_mm, sr.y0_mm, f"Y0 (y = {sr.y0_at_mm:.3g} mm)", "x [mm]"),
        (axes[1, 0], sr.y_mm, st.mean_x0_mm, sr.mean_x0_mm, "meanX0 (mean over x)", "y [mm]"),
        (axes[1, 1], sr.x_mm, st.mean_y0_mm, sr.mean_y0_mm, "meanY0 (mean over y)", "x [mm]"),
    )
    for ax, s, true, rec, name, xlabel in panels:
        ax.plot(s, true, "-", color="black", lw=1.5, label="exact")
        ax.plot(s, rec, "o-", color="tab:red", ms=2.5, lw=0.8, label=label)
        ax.set_title(name, y=TITLE_Y)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("h [mm]")
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_height_and_error(
    h_rec_mm: ArrayLike,
    h_true_mm: ArrayLike,
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 120,
) -> Path:
    """Maps of the reconstructed height, the exact height and the error rec − exact.

    Parameters
    ----------
    h_rec_mm, h_true_mm : array_like, shape (ny, nx)
        Heights, mm.
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
    path : str or Path
        PNG to write.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The written file.
    """
    rec = np.asarray(h_rec_mm, dtype=np.float64)
    true = np.asarray(h_true_mm, dtype=np.float64)
    x = np.asarray(x_mm, dtype=np.float64)
    y = np.asarray(y_mm, dtype=np.float64)
    err = rec - true
    fig = _figure(15, 4.8, title=bool(title))
    axes = fig.subplots(1, 3)
    finite = np.concatenate([rec[np.isfinite(rec)], true[np.isfinite(true)]])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    emax = float(np.nanmax(np.abs(err))) if np.isfinite(err).any() else 1.0
    emax = emax if emax > 0 else 1.0
    for ax, data, name, cmap, lim in (
        (axes[0], rec, "reconstructed h", "viridis", (vmin, vmax)),
        (axes[1], true, "exact h", "viridis", (vmin, vmax)),
        (axes[2], err, "error (rec − exact)", "RdBu_r", (-emax, emax)),
    ):
        _object_map(fig, ax, data, x, y, name, "mm", cmap, lim)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_exact_diagnostics(
    sigma_mm: ArrayLike,
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    residuals: Sequence[tuple[str, ArrayLike, ArrayLike, ArrayLike, ArrayLike]],
    noise_mm: float,
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """The exact estimator's height uncertainty and each camera's ray residual map.

    Parameters
    ----------
    sigma_mm : array_like, shape (ny, nx)
        One-sigma height uncertainty on the object grid, mm (NaN where no height).
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
    residuals : sequence of (camera, x_px, y_px, residual_mm, masked)
        Per camera: its vector grid (``x_px`` (nx,), ``y_px`` (ny,)), the norm of the ray
        residual on it, mm (NaN where no ray was used), and the rays masked as outliers.
    noise_mm : float
        The fitted per-axis ray noise sigma, mm (the residuals' colour scale ends at 5 of it).
    path : str or Path
        PNG to write.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The written file.
    """
    sig = np.asarray(sigma_mm, dtype=np.float64) * 1e3
    x = np.asarray(x_mm, dtype=np.float64)
    y = np.asarray(y_mm, dtype=np.float64)
    fig = _figure(4.6 * (1 + len(residuals)), 4.4, title=bool(title))
    axes = np.atleast_1d(fig.subplots(1, 1 + len(residuals)))
    _object_map(fig, axes[0], sig, x, y, "height uncertainty (1 sigma)", "µm", "magma",
                (None, None))
    vmax = 5e3 * noise_mm if np.isfinite(noise_mm) and noise_mm > 0 else None
    for ax, (name, xp, yp, norm, masked) in zip(axes[1:], residuals, strict=True):
        _vector_map(fig, ax, xp, yp, np.asarray(norm, dtype=np.float64) * 1e3, masked,
                    "masked", cmap="viridis", lim=(0.0, vmax),
                    title=f"ray residual, camera {name}", label="|landing − target| [µm]")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_piv_quality(
    cameras: Sequence[tuple[str, ArrayLike, ArrayLike, ArrayLike, ArrayLike, float | None]],
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Per camera: the PIV's correlation peak ratio with its replaced vectors marked.

    What a run without truth can show of its quality (also drawn with truth).

    Parameters
    ----------
    cameras : sequence of (camera, x_px, y_px, peak_ratio, replaced, calibration_rms_px)
        Per camera: its vector grid (``x_px`` (nx,), ``y_px`` (ny,)), the peak
        ratio (ny, nx) (NaN where no vector), the vectors replaced by their
        neighbours' median, and the calibration's RMS residual (px) or None.
    path : str or Path
        PNG to write.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The written file.
    """
    fig = _figure(4.8 * len(cameras), 4.4, title=bool(title))
    axes = np.atleast_1d(fig.subplots(1, len(cameras)))
    for ax, (name, xp, yp, ratio, replaced, rms) in zip(axes, cameras, strict=True):
        pr = np.asarray(ratio, dtype=np.float64)
        # A window with no second peak has an infinite ratio (small windows at low resolution
        # often do): the colour scale comes from the finite ratios, the infinite ones are
        # drawn in its top colour and counted in the label.
        finite = pr[np.isfinite(pr)]
        top = float(np.percentile(finite, 99)) if finite.size else None
        n_inf = int(np.count_nonzero(np.isposinf(pr)))
        shown = np.where(np.isposinf(pr), 1.0 if top is None else top, pr)
        if top is not None and top <= 1.0:
            top = None  # every finite ratio at 1: matplotlib's own limits
        cal = "" if rms is None else f", calibration {rms:.3f} px RMS"
        label = "primary / secondary peak"
        if n_inf:
            label += f"\n({n_inf} with no second peak: top colour)"
        _vector_map(fig, ax, xp, yp, shown, replaced, "replaced", cmap="cividis", lim=(1.0, top),
                    title=f"camera {name}: peak ratio{cal}", label=label)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_engine_quality(
    cameras: Sequence[tuple[str, ArrayLike, ArrayLike, Mapping[str, ArrayLike], ArrayLike]],
    path: str | Path,
    *,
    categories: Mapping[str, Sequence[str]] | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Per camera, one row: each of a per-pixel engine's quality arrays (FCD's
    modulation and masked reasons, the flow's round trip), and where it is valid.

    Parameters
    ----------
    cameras : sequence of (camera, x_px, y_px, fields, valid)
        Per camera: the engine's grid (``x_px`` (nx,), ``y_px`` (ny,)), its quality
        arrays by name (each (ny, nx)) and its valid points (ny, nx).
    path : str or Path
        PNG to write.
    categories : mapping of str to sequence of str, optional
        Quality arrays that are codes, with each code's name (FCD's ``reason``): drawn
        as categories, each with its count.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The written file.
    """
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    cats = dict(categories or {})
    ncol = 1 + max(len(f) for _, _, _, f, _ in cameras)
    fig = _figure(4.8 * ncol, 4.4 * len(cameras), title=bool(title))
    axes = np.asarray(fig.subplots(len(cameras), ncol, squeeze=False))
    for row, (name, xp, yp, fields, valid) in zip(axes, cameras, strict=True):
        ok = np.asarray(valid, dtype=bool)
        xs, ys = np.asarray(xp, dtype=np.float64), np.asarray(yp, dtype=np.float64)
        extent = (xs.min(), xs.max(), ys.max(), ys.min())
        for ax in row[len(fields) + 1:]:
            ax.set_axis_off()
        for ax, (key, values) in zip(row[1:], fields.items(), strict=False):
            data = np.asarray(values)
            if key in cats:
                labels = list(cats[key])
                colours = ["#ffffff", "#7f7f7f", "#bdbdbd", "#1f77b4", "#ff7f0e", "#9467bd",
                           "#d62728", "#8c564b", "#e377c2", "#17becf", "#2ca02c"]
                cmap = ListedColormap(colours[:len(labels)])
                ax.imshow(data, extent=extent, cmap=cmap, interpolation="nearest",
                          norm=BoundaryNorm(np.arange(len(labels) + 1) - 0.5, len(labels)))
                counts = np.bincount(data.astype(np.int64).ravel(), minlength=len(labels))
                ax.legend(handles=[Patch(facecolor=colours[i], edgecolor="k",
                                         label=f"{labels[i]} ({counts[i]})")
                                   for i in range(len(labels)) if counts[i]],
                          loc="upper right", fontsize=7)
                ax.set_title(f"camera {name}: {key}", fontsize=9, y=TITLE_Y)
                ax.set_xlabel("x [px]")
                ax.set_ylabel("y [px]")
                continue
            d = data.astype(np.float64)
            fin = np.isfinite(d)
            lim = ((float(np.nanpercentile(d, 1)), float(np.nanpercentile(d, 99)))
                   if fin.any() else (None, None))
            _vector_map(fig, ax, xs, ys, d, np.zeros(d.shape, bool), "", cmap="cividis",
                        lim=lim,
                        title=f"camera {name}: {key}", label=key)
        ax = row[0]
        ax.imshow(ok, extent=extent, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(f"camera {name}: valid {100 * ok.mean():.1f} % of {ok.size}", fontsize=9,
                     y=TITLE_Y)
        ax.set_xlabel("x [px]")
        ax.set_ylabel("y [px]")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def plot_calibration_residuals(
    cameras: Sequence[tuple[str, ArrayLike, ArrayLike, ArrayLike, tuple[int, int]]],
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Per camera: the calibration's residual at every target point, as magnified arrows.

    Parameters
    ----------
    cameras : sequence of (camera, points_px, residual_px, plane, (width, height))
        Per camera: the target points' image positions (N, 2), their residuals
        (detected minus the mapping's projection, N x 2 px), each point's plane
        index (N,) and the image size.
    path : str or Path
        PNG to write.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
        The written file.
    """
    fig = _figure(4.8 * len(cameras), 4.6, title=bool(title))
    axes = np.atleast_1d(fig.subplots(1, len(cameras)))
    for ax, (name, pts, res, plane, (w, h)) in zip(axes, cameras, strict=True):
        uv = np.asarray(pts, dtype=np.float64)
        r = np.asarray(res, dtype=np.float64)
        k = np.asarray(plane)
        norm = np.hypot(r[:, 0], r[:, 1]) if len(r) else np.zeros(0)
        big = float(norm.max()) if norm.size and norm.max() > 0 else 1.0
        scale = 0.06 * max(w, h) / big  # the largest arrow is 6 % of the image
        for j in np.unique(k):
            sel = k == j
            ax.quiver(uv[sel, 0], uv[sel, 1], r[sel, 0] * scale, r[sel, 1] * scale,
                      color=f"C{int(j)}", angles="xy", scale_units="xy", scale=1.0,
                      width=0.004, label=f"plane {int(j)}")
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_aspect("equal")
        rms = float(np.sqrt(np.mean(norm**2))) if norm.size else float("nan")
        ax.set_title(f"camera {name}: {rms:.3f} px RMS, max {big if norm.size else 0:.3f} px\n"
                     f"arrows x {scale:.3g}", y=TITLE_Y)
        ax.set_xlabel("u [px]")
        ax.set_ylabel("v [px]")
        ax.legend(loc="upper right", fontsize="small")
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def _section_axis(cube: HeightSeries, name: str) -> int:
    """The axis a space-time section runs along: 1 (x, the middle row) or 0 (y, the middle
    column), whichever the heights vary more along."""
    ref = cube.true_mm if cube.true_mm is not None else cube.elevation_mm[name]
    mid_row = ref[:, ref.shape[1] // 2, :]
    mid_col = ref[:, :, ref.shape[2] // 2]
    return 1 if np.nanvar(mid_row) >= np.nanvar(mid_col) else 0


def plot_spacetime(cube: HeightSeries, path: str | Path, *, title: str | None = None,
                   dpi: int = 110) -> Path:
    """Space-time maps of a section through the middle of the grid: every estimator's height,
    the exact one and the first estimator's error (with truth).

    Parameters
    ----------
    cube : HeightSeries
        The frames' heights on one grid.
    path : str or Path
        PNG to write.
    title : str, optional
    dpi : int

    Returns
    -------
    Path
    """
    names = list(cube.elevation_mm)
    axis = _section_axis(cube, names[0])
    s, label = (cube.x_mm, "x [mm]") if axis == 1 else (cube.y_mm, "y [mm]")

    def section(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return a[:, a.shape[1] // 2, :] if axis == 1 else a[:, :, a.shape[2] // 2]

    where = cube.y_mm[len(cube.y_mm) // 2] if axis == 1 else cube.x_mm[len(cube.x_mm) // 2]
    at = f"{'y' if axis == 1 else 'x'} = {round(float(where), 3) + 0.0:g} mm"
    maps = [(f"{n}", section(cube.elevation_mm[n]), "viridis") for n in names]
    if cube.true_mm is not None:
        true = section(cube.true_mm)
        maps.append(("exact", true, "viridis"))
        maps.append((f"{names[0]} - exact", maps[0][1] - true, "RdBu_r"))
    heights = np.concatenate([m[1].ravel() for m in maps if m[2] == "viridis"])
    lim = (float(np.nanmin(heights)), float(np.nanmax(heights)))
    t = cube.time_s
    dt = float(np.mean(np.diff(t))) if len(t) > 1 else 1.0
    extent = (float(s.min()), float(s.max()), float(t[0] - dt / 2), float(t[-1] + dt / 2))
    fig = _figure(4.2 * len(maps), 4.2, title=bool(title))
    axes = np.atleast_1d(fig.subplots(1, len(maps)))
    for ax, (name, data, cmap) in zip(axes, maps, strict=True):
        shown = data[:, ::-1] if s[-1] < s[0] else data
        span = _symmetric(data) if cmap == "RdBu_r" else lim
        im = ax.imshow(shown, extent=extent, origin="lower", aspect="auto", cmap=cmap,
                       vmin=span[0], vmax=span[1], interpolation="nearest")
        ax.set_title(name, y=TITLE_Y)
        ax.set_xlabel(label)
        ax.set_ylabel("t [s]")
        _colorbar(fig, im, ax, "mm")
    fig.suptitle(f"{title + ': ' if title else ''}section at {at}, {len(t)} frames")
    return _save(fig, path, dpi)


def plot_series_animation(cube: HeightSeries, path: str | Path, *, title: str | None = None,
                          fps: int = 5, dpi: int = 72) -> Path:
    """An animated GIF of the first estimator's height map, frame by frame (and its error).

    Parameters
    ----------
    cube : HeightSeries
    path : str or Path
        GIF to write (Pillow, through matplotlib's writer).
    title : str, optional
    fps : int
        Playback frames per second.
    dpi : int

    Returns
    -------
    Path
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    name = next(iter(cube.elevation_mm))
    h = cube.elevation_mm[name]
    panels = [(name, h, "viridis")]
    if cube.true_mm is not None:
        panels.append((f"{name} - exact", h - cube.true_mm, "RdBu_r"))
    fig = _figure(4.6 * len(panels), 4.2, title=bool(title))
    FigureCanvasAgg(fig)
    axes = np.atleast_1d(fig.subplots(1, len(panels)))
    images = []
    x, y = cube.x_mm, cube.y_mm
    extent = (float(x.min()), float(x.max()), float(y.min()), float(y.max()))
    for ax, (label, data, cmap) in zip(axes, panels, strict=True):
        lim = (_symmetric(data) if cmap == "RdBu_r"
               else (float(np.nanmin(data)), float(np.nanmax(data))))
        im = ax.imshow(_oriented(data[0], x, y), extent=extent, origin="lower", cmap=cmap,
                       vmin=lim[0], vmax=lim[1], aspect="equal", interpolation="nearest")
        ax.set_title(label, y=TITLE_Y)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        _colorbar(fig, im, ax, "mm")
        images.append((im, data))
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(out), dpi):
        for k, t in enumerate(cube.time_s):
            for im, data in images:
                im.set_data(_oriented(data[k], x, y))
            fig.suptitle(f"{title + ', ' if title else ''}frame {int(cube.frame[k])}, "
                         f"t = {t:.4g} s")
            writer.grab_frame()
    return out


def _symmetric(data: NDArray[np.float64]) -> tuple[float | None, float | None]:
    """Colour limits (-e, e) around zero for an error map (e its largest magnitude)."""
    e = float(np.nanmax(np.abs(data))) if np.isfinite(data).any() else 1.0
    return (-e, e)


def _oriented(data: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """A map with x increasing to the right and y upwards (for ``origin="lower"``)."""
    shown = data[:, ::-1] if x[-1] < x[0] else data
    return shown[::-1] if y[-1] < y[0] else shown
