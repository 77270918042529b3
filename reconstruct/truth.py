"""A run's exact truth where a method needs it: height on its grid, region, PIV error.

Shared by every reconstruction method (FS-SS, Stereo-PIV-SS), so neither
imports the other. Only runs that carry truth (rendered ones) are scored.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import make_interp_spline

from fslab.reconstruct.displacements import DisplacementField
from fslab.rundir import CameraTruth, Run, SceneRecord

FloatArray = NDArray[np.float64]

__all__ = [
    "piv_error",
    "roi_mask",
    "true_height",
    "vector_errors",
    "wave_kind",
    "window_coverage",
]


def wave_kind(scene: SceneRecord) -> Literal["cosine", "circular", "none"]:
    """Which wave fit the metrics use for a scene's interface."""
    wave = scene.interface.wave
    if wave == "plane":
        return "cosine"
    if wave == "circular":
        return "circular"
    return "none"


def true_height(run: Run, x_mm: NDArray[np.float64], y_mm: NDArray[np.float64]
                ) -> NDArray[np.float64]:
    """Exact interface elevation (mm) at the grid ``y_mm`` x ``x_mm``: the cubic spline of
    ``truth/height.npz`` (sampled at the camera's pixel footprint; NaN outside it).

    The spline is the tensor-product not-a-knot cubic through every sample, built one
    axis at a time (a banded solve per axis: 1 s at 2048 px), so it passes through the
    samples to round-off.
    """
    t = run.height_truth()
    along_y = make_interp_spline(t.y_mm, t.height_mm.astype(np.float64), k=3, axis=0)
    out = np.asarray(make_interp_spline(t.x_mm, along_y(y_mm), k=3, axis=1)(x_mm))
    out[(y_mm < t.y_mm[0]) | (y_mm > t.y_mm[-1]), :] = np.nan
    out[:, (x_mm < t.x_mm[0]) | (x_mm > t.x_mm[-1])] = np.nan
    return out


def roi_mask(truth: CameraTruth, *, erode_px: int = 2) -> NDArray[np.bool_]:
    """Pixels seen through the interface's top face in both images (eroded).

    Parameters
    ----------
    truth : CameraTruth
        A camera's truth (``valid``, ``landing_flatref_mm``).
    erode_px : int
        Erosion, so that windows do not straddle the slab's edge.
    """
    from scipy.ndimage import binary_erosion

    m = truth.valid & np.isfinite(truth.landing_flatref_mm).all(axis=-1)
    return np.asarray(binary_erosion(m, iterations=erode_px), dtype=bool) if erode_px else m


def window_coverage(mask: NDArray[np.bool_], res: DisplacementField) -> FloatArray:
    """Fraction of the support of each displacement (a PIV window, FCD's kernel) inside
    ``mask``."""
    from scipy.ndimage import uniform_filter

    h, w = res.support_px
    frac = uniform_filter(mask.astype(np.float64), size=(h, w), mode="constant", cval=0.0)
    rows = np.clip(np.rint(res.y_px).astype(int), 0, mask.shape[0] - 1)
    cols = np.clip(np.rint(res.x_px).astype(int), 0, mask.shape[1] - 1)
    return frac[np.ix_(rows, cols)]


def vector_errors(u_px: FloatArray, v_px: FloatArray, u_true_px: FloatArray,
                  v_true_px: FloatArray, *, select: NDArray[np.bool_] | None = None
                  ) -> dict[str, float]:
    """RMS, bias, median and largest error (px) of vectors against the exact ones at the same
    points, and the fraction of vectors off by more than 1 px (``over_1px_frac``).

    Points where either is not finite, or outside ``select``, are left out;
    ``n_vectors`` counts the points used.
    """
    ok = (np.isfinite(u_px) & np.isfinite(v_px) & np.isfinite(u_true_px)
          & np.isfinite(v_true_px))
    if select is not None:
        ok &= select
    if not ok.any():
        return {"n_vectors": 0}
    eu = (u_px - u_true_px)[ok]
    ev = (v_px - v_true_px)[ok]
    size = np.hypot(eu, ev)
    return {
        "n_vectors": int(ok.sum()),
        "rms_u_px": float(np.sqrt(np.mean(eu**2))),
        "rms_v_px": float(np.sqrt(np.mean(ev**2))),
        "rms_px": float(np.sqrt(np.mean(eu**2 + ev**2))),
        "bias_u_px": float(eu.mean()),
        "bias_v_px": float(ev.mean()),
        "max_abs_px": float(np.max(size)),
        "median_abs_px": float(np.median(size)),
        "over_1px_frac": float(np.mean(size > 1.0)),
    }


def piv_error(
    res: DisplacementField, d_true: FloatArray, *, select: NDArray[np.bool_] | None = None
) -> dict[str, float]:
    """:func:`vector_errors` of the valid PIV vectors against ``d_true`` (..., 2) px.

    ``select`` restricts the statistics (e.g. to windows entirely inside the region).
    """
    keep = res.valid if select is None else res.valid & select
    return vector_errors(res.u_px, res.v_px, d_true[..., 0], d_true[..., 1], select=keep)
