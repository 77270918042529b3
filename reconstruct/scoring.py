"""Truth on a reconstruction grid, read from a run directory (shared by every method)."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import RegularGridInterpolator

from fslab.rundir import Run

__all__ = ["true_height", "wave_kind"]


def wave_kind(scene: dict[str, Any]) -> Literal["cosine", "circular", "none"]:
    """Which wave fit the metrics use for a scene's interface."""
    kind = scene["interface"].get("kind", "")
    if kind == "cosine":
        return "cosine"
    if kind == "circular_ripple":
        return "circular"
    return "none"


def true_height(run: Run, x_mm: NDArray[np.float64], y_mm: NDArray[np.float64]
                ) -> NDArray[np.float64]:
    """Exact interface elevation (mm) at the grid ``y_mm`` x ``x_mm`` (cubic interpolation
    of ``truth/height.npz``, sampled at the camera's pixel footprint; NaN outside it)."""
    t = run.truth("height")
    interp = RegularGridInterpolator((t["y_mm"], t["x_mm"]), t["height_mm"].astype(np.float64),
                                     method="cubic", bounds_error=False, fill_value=np.nan)
    yy, xx = np.meshgrid(y_mm, x_mm, indexing="ij")
    return np.asarray(interp(np.stack([yy, xx], axis=-1)))
