r"""Figures and findings of the sweep studies, from ``results.csv`` and the 2-D ray models.

Three studies (``[sweep] study = ...`` in ``benchmarks/sweeps/*.toml``):

``reversal_map``
    OrX cosine waves, Stereo-PIV-SS: signed amplitude ratio (Re of the complex
    gain of the fundamental, column ``amplitude_ratio``) of the dz and the
    registered slope estimator over h_p/λ and the camera angle α, with the
    first-order transfer (:func:`fslab.reconstruct.models2d.transfer_dz`,
    :func:`~fslab.reconstruct.models2d.transfer_slope`) and the exact 2-D ray model
    (:func:`~fslab.reconstruct.models2d.amplitude_ratio_exact`) on the same axes,
    both for the pipeline's conventions (displacements sampled at the reference
    points; slope estimator registered at the crossings).
``orientation``
    Wave orientation θ from OrX (0°) to OrY (90°): amplitude ratio and RMS
    error of FS-SS and both stereo estimators. Models: the cameras lie in the
    x–z plane, so to first order only the wavenumber component κ cos θ along x
    is affected: G_dz(θ) = G_dz(κ cos θ), and the integrated slope estimator
    weights its x and y gains by cos²θ and sin²θ; "exact" evaluates the exact
    OrX model at the projected wavelength λ/cos θ (and the exact OrY model).
``setup``
    Setup design: error vs camera angle and distance (focal length scaled
    with the distance, so the field of view stays the same), for each depth.

Run::

    fslab bench study SWEEP_OUT [--out DIR] [--study NAME]

writes ``DIR/<study>.png``, ``DIR/findings.md`` and (when DIR is not
SWEEP_OUT) a copy of ``results.csv`` without the machine-specific columns
(``run_dir``, ``worker``).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.benchmarks.sweep import (
    STUDIES,
    SweepSpec,
    expand_cases,
    load_spec,
    read_table,
    write_table,
)
from fslab.rundir import SceneRecord

__all__ = ["make_study", "orientation_figure", "reversal_map_figure", "run_command",
           "setup_figure"]

FloatArray = NDArray[np.float64]
Row = dict[str, Any]
_COLORS = ("#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d")
_LABELS = {("fsss", "-"): "FS-SS", ("stereo", "dz"): "stereo dz", ("stereo", "exact"):
           "stereo exact", ("stereo", "slope"):
           "stereo slope"}


# --------------------------------------------------------------------------- helpers


def _base_scene(spec: SweepSpec) -> SceneRecord:
    """The resolved scene of the sweep's first case (values the axes do not change)."""
    from fslab.render.scene import load_scene

    case = expand_cases(spec, validate=False)[0]
    scene = load_scene(case.scene_path(), overrides=case.overrides,
                       resolution_px=case.resolution_px)
    return SceneRecord.from_dict(scene.to_dict())


def _value(row: Mapping[str, Any], field: str, scene: SceneRecord) -> Any:
    """The row's value of a swept ``SECTION.FIELD``, else the base scene's."""
    if row.get(field) is not None:
        return row[field]
    return scene.value(field)


def _wave(scene: SceneRecord) -> tuple[float, float, float, float]:
    """The base wave and setup: wavelength, amplitude (mm), index, camera distance (mm)."""
    return (float(scene.value("interface.wavelength_mm")),
            float(scene.value("interface.amplitude_mm")), scene.stack.index,
            scene.cameras.distance_mm)


def _alpha(row: Mapping[str, Any], scene: SceneRecord) -> float:
    angles = _value(row, "cameras.stereo_angles_deg", scene)
    return float(max(angles))


def _ok(rows: Sequence[Row], method: str, estimator: str) -> list[Row]:
    return [r for r in rows if r.get("method") == method and r.get("estimator") == estimator
            and r.get("status") == "ok" and r.get("amplitude_ratio") is not None]


def _zero_crossing(x: Sequence[float], y: Sequence[float]) -> float:
    """First x where y goes from > 0 to <= 0 (linear interpolation); NaN if none."""
    for i in range(len(x) - 1):
        if y[i] > 0 >= y[i + 1]:
            return float(x[i] + (x[i + 1] - x[i]) * y[i] / (y[i] - y[i + 1]))
    return math.nan


def _models(est: str, hp: FloatArray, lam: float, amp: float, alpha: FloatArray, n2: float,
            distance: float) -> tuple[FloatArray, FloatArray]:
    """(first-order, exact) signed amplitude ratio of an OrX cosine, pipeline conventions."""
    from fslab.reconstruct.models2d import amplitude_ratio_exact, transfer_dz, transfer_slope

    kap = 2.0 * math.pi / lam
    if est == "dz":
        first = transfer_dz(kap, hp, alpha, n2, sample_position="reference")
    else:
        first = transfer_slope(kap, hp, alpha, n2, sample_position="reference", register=True)
    exact = amplitude_ratio_exact(hp, amp, lam, alpha, n2, estimator="dz" if est == "dz"
                                  else "slope", orientation="OrX", distance_mm=distance,
                                  sample_position="reference", register=est == "slope")
    return np.real(first).astype(np.float64), np.real(exact).astype(np.float64)


def _new_figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110)


# --------------------------------------------------------------------------- reversal map


def reversal_map_figure(rows: Sequence[Row], scene: SceneRecord, out_png: Path
                        ) -> list[str]:
    """Draw the OrX amplitude-reversal study; returns the findings (markdown lines).

    Parameters
    ----------
    rows : sequence of dict
        ``results.csv`` rows with ``alpha_deg`` (or ``cameras.stereo_angles_deg``),
        ``interface.mean_height_mm`` and ``amplitude_ratio``.
    scene : SceneRecord
        Resolved base scene (wavelength, amplitude, index, distance).
    out_png : Path
    """
    from matplotlib.colors import SymLogNorm

    lam, amp, n2, dist = _wave(scene)
    data: dict[str, dict[float, list[tuple[float, float]]]] = {}
    for est in ("dz", "slope", "exact"):
        per: dict[float, list[tuple[float, float]]] = {}
        for r in _ok(rows, "stereo", est):
            hp = float(_value(r, "interface.mean_height_mm", scene))
            per.setdefault(_alpha(r, scene), []).append((hp / lam, float(r["amplitude_ratio"])))
        data[est] = {a: sorted(v) for a, v in sorted(per.items())}
    alphas = sorted(set(data["dz"]) | set(data["slope"]))
    if not alphas:
        raise ValueError("reversal_map: no ok stereo row with amplitude_ratio in the table")
    all_q = [q for est in data.values() for v in est.values() for q, _ in v]
    q_lo, q_hi = min(all_q), max(all_q)
    q_fine = np.linspace(max(q_lo * 0.5, 1.05 * amp / lam), q_hi * 1.02, 90)
    a_arr = np.asarray(alphas, np.float64)
    curves = {est: _models(est, q_fine[:, None] * lam, lam, amp, a_arr[None, :], n2, dist)
              for est in ("dz", "slope")}
    fig = _new_figure(13.5, 10.0)
    axes = fig.subplots(2, 2)
    for k, est in enumerate(("dz", "slope")):
        ax = axes[0, k]
        first, exact = curves[est]
        for j, a in enumerate(alphas):
            c = _COLORS[j % len(_COLORS)]
            ax.plot(q_fine, exact[:, j], "-", color=c, lw=1.4)
            ax.plot(q_fine, first[:, j], "--", color=c, lw=1.0)
            if a in data[est]:
                q, g = zip(*data[est][a], strict=True)
                ax.plot(q, g, "o", color=c, ms=4.5, label=f"α = {a:g}°")
            if est == "slope" and a in data["exact"]:
                q, g = zip(*data["exact"][a], strict=True)
                ax.plot(q, g, "^", color=c, ms=4.5, mfc="none")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.axhline(1.0, color="0.6", lw=0.6, ls=":")
        ax.set_xlabel("h_p / λ")
        ax.set_ylabel("signed amplitude ratio A_rec / A_true")
        if est == "dz":
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_title("stereo dz estimator (eq. 4.6 inverted), OrX")
        else:
            shown = [g for e in ("slope", "exact") for v in data[e].values() for _, g in v]
            if data["exact"]:
                ax.set_title("stereo slope (registered, dots) and exact (triangles), OrX")
                ax.plot([], [], "k^", mfc="none", label="exact estimator (expect 1)")
            else:
                ax.set_title("stereo slope estimator (registered), OrX")
            ax.set_ylim(min(0.8, float(np.nanmin(shown)) - 0.02), 1.1)
        ax.plot([], [], "k-", lw=1.4, label="exact 2-D ray model")
        ax.plot([], [], "k--", lw=1.0, label="first-order transfer")
        ax.legend(fontsize=8, loc="lower left" if est == "dz" else "lower right")
        ax.grid(alpha=0.3)
    # map of the measured dz ratio with the reversal contours of the models
    ax = axes[1, 0]
    qs = sorted({q for v in data["dz"].values() for q, _ in v})
    grid = np.full((len(alphas), len(qs)), np.nan)
    for j, a in enumerate(alphas):
        for q_pt, g_pt in data["dz"].get(a, []):
            grid[j, qs.index(q_pt)] = g_pt
    lim = float(np.nanmax(np.abs(grid)))
    mesh = ax.pcolormesh(qs, alphas, grid, shading="nearest", cmap="RdBu",
                         norm=SymLogNorm(linthresh=0.5, vmin=-lim, vmax=lim))
    fig.colorbar(mesh, ax=ax, label="measured dz amplitude ratio")
    first, exact = curves["dz"]
    ax.contour(q_fine, alphas, exact.T, levels=[0.0], colors="k", linewidths=1.6)
    ax.contour(q_fine, alphas, first.T, levels=[0.0], colors="k", linewidths=1.0,
               linestyles="--")
    if np.isfinite(grid).sum() > 3 and len(alphas) > 1:
        ax.contour(qs, alphas, grid, levels=[0.0], colors="#ffdd00", linewidths=1.4)
    ax.plot([], [], "k-", label="reversal, exact model")
    ax.plot([], [], "k--", label="reversal, first order")
    ax.plot([], [], "-", color="#ffdd00", label="reversal, measured")
    ax.legend(fontsize=8, loc="upper right")
    ax.set_xlabel("h_p / λ")
    ax.set_ylabel("camera angle α [deg]")
    ax.set_title("dz estimator: amplitude ratio map (blue > 0, red < 0 reversed)")
    # measured minus exact
    ax = axes[1, 1]
    devs: dict[str, list[float]] = {"dz": [], "slope": []}
    gains: dict[str, list[float]] = {}
    for est, marker in (("dz", "o"), ("slope", "s")):
        for j, a in enumerate(alphas):
            if a not in data[est]:
                continue
            q_arr, g_arr = (np.asarray(v) for v in zip(*data[est][a], strict=True))
            _, ex = _models(est, q_arr * lam, lam, amp, np.full_like(q_arr, a), n2, dist)
            rel = (g_arr - ex) / np.maximum(1.0, np.abs(ex))
            devs[est] += list(rel)
            big = np.abs(ex) >= 1.0
            gains.setdefault(est, []).extend(list(g_arr[big] / ex[big]))
            ax.plot(q_arr, rel, marker + ("-" if est == "dz" else ":"), color=_COLORS[j % 7],
                    ms=3.5, lw=0.8, label=f"{est}, α = {a:g}°")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("h_p / λ")
    ax.set_ylabel("(measured − exact) / max(1, |exact|)")
    ax.set_title("measurement vs exact 2-D model")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    fig.suptitle(f"Stereo-PIV-SS amplitude reversal, OrX cosine λ = {lam:g} mm, A = {amp:g} mm, "
                 f"n = {n2:g}, distance {dist:g} mm; {len(_ok(rows, 'stereo', 'dz'))} cases "
                 "(rendered, geometric mode)")
    fig.tight_layout()
    fig.savefig(out_png)
    lines = _reversal_findings(data, curves, q_fine, alphas, devs, lam, amp, n2, dist)
    for est, values in gains.items():
        if values:
            lines.append(f"- {est}, where |exact| >= 1: measured / exact median "
                         f"{np.median(values):.3f} (min {min(values):.3f}, max "
                         f"{max(values):.3f}, {len(values)} cases).")
    exact_ratios = [g for v in data["exact"].values() for _, g in v]
    if exact_ratios:
        inside = sum(0.98 <= g <= 1.02 for g in exact_ratios)
        lines.append(f"- exact estimator: amplitude ratio median {np.median(exact_ratios):.4f} "
                     f"(min {min(exact_ratios):.4f}, max {max(exact_ratios):.4f}); within "
                     f"0.98-1.02 in {inside} of {len(exact_ratios)} cases. It does not reverse: "
                     "it inverts the refraction instead of linearising it.")
    return lines


def _reversal_findings(data: Mapping[str, Mapping[float, list[tuple[float, float]]]],
                       curves: Mapping[str, tuple[FloatArray, FloatArray]], q_fine: FloatArray,
                       alphas: Sequence[float], devs: Mapping[str, list[float]], lam: float,
                       amp: float, n2: float, dist: float) -> list[str]:
    from fslab.reconstruct.models2d import reversal_mean_height_mm

    lines = ["| α [deg] | reversal h_p/λ: measured | exact 2-D | first order | dz ratio at the "
             "largest h_p/λ: measured / exact | slope ratio: mean (min–max) |",
             "|---|---|---|---|---|---|"]
    _first, exact = curves["dz"]
    for j, a in enumerate(alphas):
        pts = data["dz"].get(a, [])
        meas = _zero_crossing([q for q, _ in pts], [g for _, g in pts]) if pts else math.nan
        ex = _zero_crossing(list(q_fine), list(exact[:, j]))
        fo = reversal_mean_height_mm(lam, a, n2, sample_position="reference") / lam
        last = "–"
        if pts:
            q_last, g_last = pts[-1]
            _fo, ex_last = _models("dz", np.asarray(q_last * lam), lam, amp, np.asarray(a), n2,
                                   dist)
            last = f"{g_last:+.2f} / {float(ex_last):+.2f} (h_p/λ = {q_last:.2f})"
        sl = [g for _, g in data["slope"].get(a, [])]
        sl_txt = f"{np.mean(sl):.3f} ({min(sl):.3f}–{max(sl):.3f})" if sl else "–"
        lines.append(f"| {a:g} | {meas:.3f} | {ex:.3f} | {fo:.3f} | {last} | {sl_txt} |")
    lines.append("")
    for est in ("dz", "slope"):
        d = np.abs(np.asarray(devs[est]))
        if d.size:
            lines.append(f"- {est}: |measured − exact| / max(1, |exact|): median "
                         f"{np.median(d):.3f}, max {d.max():.3f} over {d.size} cases.")
    return lines


# --------------------------------------------------------------------------- orientation


def _orientation_models(est: str, theta_deg: FloatArray, hp: float, lam: float, amp: float,
                        alpha: float, n2: float, dist: float) -> tuple[FloatArray, FloatArray]:
    from fslab.reconstruct.models2d import amplitude_ratio_exact

    th = np.radians(theta_deg)
    c = np.cos(th)
    first = np.empty_like(theta_deg)
    exact = np.empty_like(theta_deg)
    ory_slope = float(np.real(amplitude_ratio_exact(hp, amp, lam, alpha, n2, estimator="slope",
                                                    orientation="OrY", distance_mm=dist,
                                                    sample_position="reference")))
    ory_dz = float(np.real(amplitude_ratio_exact(hp, amp, lam, alpha, n2, estimator="dz",
                                                 orientation="OrY", distance_mm=dist,
                                                 sample_position="reference")))
    for i, ci in enumerate(c):
        if ci < 1e-6:
            first[i] = 1.0
            exact[i] = ory_dz if est == "dz" else ory_slope
            continue
        fo, ex = _models(est, np.asarray(hp), lam / ci, amp, np.asarray(alpha), n2, dist)
        if est == "dz":
            first[i], exact[i] = float(fo), float(ex)
        else:
            first[i] = ci**2 * float(fo) + (1 - ci**2) * 1.0
            exact[i] = ci**2 * float(ex) + (1 - ci**2) * ory_slope
    return first, exact


def orientation_figure(rows: Sequence[Row], scene: SceneRecord, out_png: Path
                       ) -> list[str]:
    """Draw the orientation study (θ = 0° OrX … 90° OrY); returns the findings."""
    lam, amp, n2, dist = _wave(scene)
    methods = [(m, e) for m, e in _LABELS if _ok(rows, m, e)]
    if not methods:
        raise ValueError("orientation: no ok row with amplitude_ratio in the table")
    depths = sorted({float(_value(r, "interface.mean_height_mm", scene))
                     for m, e in methods for r in _ok(rows, m, e)})
    alpha = _alpha(_ok(rows, *methods[0])[0], scene)
    exact = ("stereo", "exact") in methods
    fig = _new_figure(20.0 if exact else 14.0, 9.5)
    axes = fig.subplots(2, 3 if exact else 2)
    panels = {("stereo", "dz"): axes[0, 0], ("stereo", "slope"): axes[0, 1],
              ("fsss", "-"): axes[1, 0]}
    if exact:
        panels[("stereo", "exact")] = axes[0, 2]
        axes[1, 2].set_visible(False)
    th_fine = np.linspace(0.0, 90.0, 46)
    lines = ["| method | h_p/λ | ratio at 0° (OrX) | 45° | 90° (OrY) | RMS error / A at 0° | "
             "at 90° |", "|---|---|---|---|---|---|---|"]
    for key, ax in panels.items():
        if key not in methods:
            ax.set_visible(False)
            continue
        for j, hp in enumerate(depths):
            c = _COLORS[j % len(_COLORS)]
            pts = sorted((float(_value(r, "interface.orientation_deg", scene)),
                          float(r["amplitude_ratio"]), float(r["rms_error_mm"]) / amp)
                         for r in _ok(rows, *key)
                         if float(_value(r, "interface.mean_height_mm", scene)) == hp)
            if not pts:
                continue
            th, g, e = (np.asarray(v) for v in zip(*pts, strict=True))
            ax.plot(th, g, "o", color=c, ms=5, label=f"h_p/λ = {hp / lam:.2f}")
            if key[0] == "stereo" and key[1] != "exact":
                fo, ex = _orientation_models(key[1], th_fine, hp, lam, amp, alpha, n2, dist)
                ax.plot(th_fine, ex, "-", color=c, lw=1.3)
                ax.plot(th_fine, fo, "--", color=c, lw=0.9)
            axes[1, 1].plot(th, e, ("o-", "s--", "^:", "d-.")[list(panels).index(key)],
                            color=c, ms=4, lw=0.9,
                            label=f"{_LABELS[key]}, h_p/λ = {hp / lam:.2f}")

            def at(t: float, arr: FloatArray, th: FloatArray = th) -> str:
                k = np.flatnonzero(np.isclose(th, t))
                return f"{arr[k[0]]:+.3f}" if k.size else "–"

            lines.append(f"| {_LABELS[key]} | {hp / lam:.2f} | {at(0, g)} | {at(45, g)} | "
                         f"{at(90, g)} | {at(0, e).lstrip('+')} | {at(90, e).lstrip('+')} |")
        ax.axhline(1.0, color="0.6", lw=0.6, ls=":")
        ax.axhline(0.0, color="k", lw=0.6)
        if key[0] == "stereo" and key[1] != "exact":
            ax.plot([], [], "k-", label="exact 2-D (projected λ/cos θ)")
            ax.plot([], [], "k--", label="first order, κ cos θ")
        if key == ("stereo", "dz"):
            ax.set_yscale("symlog", linthresh=1.0)
        else:
            seen = [float(r["amplitude_ratio"]) for r in _ok(rows, *key)]
            ax.set_ylim(min(0.8, min(seen) - 0.05), max(1.1, max(seen) + 0.05))
        ax.set_title(f"{_LABELS[key]}: amplitude ratio vs orientation")
        ax.set_xlabel("wave orientation θ [deg] (0 = OrX, 90 = OrY)")
        ax.set_ylabel("signed amplitude ratio")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes[1, 1]
    ax.set_yscale("log")
    ax.set_title("RMS height error / amplitude")
    ax.set_xlabel("wave orientation θ [deg]")
    ax.set_ylabel("RMS error / A")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"Orientation dependence: cosine λ = {lam:g} mm, A = {amp:g} mm, n = {n2:g}, "
                 f"stereo α = ±{alpha:g}°, distance {dist:g} mm")
    fig.tight_layout()
    fig.savefig(out_png)
    return lines


# --------------------------------------------------------------------------- setup design


def setup_figure(rows: Sequence[Row], scene: SceneRecord, out_png: Path) -> list[str]:
    """Draw the setup-design study (error vs angle and distance per depth); returns findings."""
    lam, amp, _, _ = _wave(scene)
    methods = [(m, e) for m, e in _LABELS if _ok(rows, m, e)]
    if not methods:
        raise ValueError("setup: no ok row with amplitude_ratio in the table")
    depths = sorted({float(_value(r, "interface.mean_height_mm", scene))
                     for m, e in methods for r in _ok(rows, m, e)})
    dists = sorted({float(_value(r, "cameras.distance_mm", scene))
                    for m, e in methods for r in _ok(rows, m, e)})
    fig = _new_figure(5.0 * len(methods), 4.2 * len(depths))
    axes = np.atleast_2d(fig.subplots(len(depths), len(methods), squeeze=False))
    lines = ["| h_p/λ | method | best (α, D) | RMS error / A there | amplitude ratio there | "
             "worst RMS error / A |", "|---|---|---|---|---|---|"]
    for i, hp in enumerate(depths):
        for k, key in enumerate(methods):
            ax = axes[i, k]
            sel = [r for r in _ok(rows, *key)
                   if float(_value(r, "interface.mean_height_mm", scene)) == hp]
            best: tuple[float, float, float, float] | None = None
            worst = 0.0
            for j, d in enumerate(dists):
                pts = sorted((_alpha(r, scene), float(r["rms_error_mm"]) / amp,
                              float(r["amplitude_ratio"])) for r in sel
                             if float(_value(r, "cameras.distance_mm", scene)) == d)
                if not pts:
                    continue
                a, e, g = (np.asarray(v) for v in zip(*pts, strict=True))
                if key[0] == "fsss":
                    ax.plot([d], [float(np.median(e))], "o", color=_COLORS[j % 7], ms=6,
                            label=f"D = {d:g} mm")
                else:
                    ax.plot(a, e, "o-", color=_COLORS[j % 7], ms=4, lw=1.0,
                            label=f"D = {d:g} mm")
                m = int(np.argmin(e))
                if best is None or e[m] < best[2]:
                    best = (float(a[m]), d, float(e[m]), float(g[m]))
                worst = max(worst, float(e.max()))
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
            ax.set_ylabel("RMS error / A")
            ax.set_xlabel("distance D [mm]" if key[0] == "fsss" else "camera angle α [deg]")
            ax.set_title(f"{_LABELS[key]}, h_p/λ = {hp / lam:.2f}")
            ax.legend(fontsize=7)
            if best is not None:
                where = (f"D = {best[1]:g} mm" if key[0] == "fsss"
                         else f"α = {best[0]:g}°, D = {best[1]:g} mm")
                lines.append(f"| {hp / lam:.2f} | {_LABELS[key]} | {where} | {best[2]:.3f} | "
                             f"{best[3]:+.3f} | {worst:.3f} |")
    fig.suptitle(f"Setup design: cosine λ = {lam:g} mm, A = {amp:g} mm, OrX; focal length "
                 "scaled with D (same field of view)")
    fig.tight_layout()
    fig.savefig(out_png)
    return lines


# --------------------------------------------------------------------------- entry points

_FIGURES: dict[str, Callable[[Sequence[Row], SceneRecord, Path], list[str]]] = {
    "reversal_map": reversal_map_figure, "orientation": orientation_figure,
    "setup": setup_figure,
}


def make_study(sweep_out: str | Path, out_dir: str | Path, *, study: str | None = None
               ) -> list[Path]:
    """Figure and findings of a finished sweep.

    Parameters
    ----------
    sweep_out : str or Path
        Sweep output directory (``spec.toml``, ``results.csv``).
    out_dir : str or Path
        Where ``<study>.png`` and ``findings.md`` go; ``results.csv`` is
        copied there when it is another directory.
    study : str, optional
        Override the spec's ``study``.

    Returns
    -------
    list of Path
        Files written.
    """
    src = Path(sweep_out)
    out = Path(out_dir)
    spec_path = src / "spec.toml"
    if not spec_path.is_file():
        raise ValueError(f"{str(src)!r}: no spec.toml (not a sweep output directory)")
    spec = load_spec(spec_path)
    name = study or spec.study
    if name not in STUDIES:
        raise ValueError(f"study={name!r}: allowed {', '.join(STUDIES)} (set [sweep] study or "
                         "pass --study)")
    rows = read_table(src)
    scene = _base_scene(spec)
    out.mkdir(parents=True, exist_ok=True)
    png = out / f"{name}.png"
    findings = _FIGURES[name](rows, scene, png)
    n_cases = len({r["case"] for r in rows})
    n_failed = len({r["case"] for r in rows if r.get("status") != "ok"})
    md = out / "findings.md"
    text = [f"# Study {name}: {spec.description or spec.name}", "",
            f"Sweep `{spec.name}` ({n_cases} cases, {n_failed} with a failed row), figure "
            f"`{png.name}`. Regenerate:", "", "```sh",
            f"fslab sweep benchmarks/sweeps/{spec.name}.toml --out runs/sweeps/{spec.name}",
            f"fslab bench study runs/sweeps/{spec.name} --out "
            f"benchmarks/results/sweeps/{spec.name}", "```", "", *findings, ""]
    md.write_text("\n".join(text))
    written = [png, md]
    if out.resolve() != src.resolve():  # a copy for the repository: no machine paths
        portable = [{k: v for k, v in r.items() if k not in ("run_dir", "worker")}
                    for r in rows]
        written += write_table(portable, out)
    return written


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench study`` (:mod:`fslab.cli.bench_tools`); returns the exit
    status (a folder that is no sweep's output: :class:`ValueError`)."""
    for path in make_study(args.sweep_out, args.out or args.sweep_out, study=args.study):
        print(f"wrote {path}")
    return 0
