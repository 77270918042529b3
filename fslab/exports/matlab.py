"""A reconstruction as a MATLAB ``.mat`` file (version 5, through ``scipy.io.savemat``).

Top-level variables: ``x_mm`` (1, nx), ``y_mm`` (1, ny), ``elevation_<estimator>_mm``
(ny, nx), ``true_mm`` when the run has truth, every method-specific map of
``height.npz`` under its own name (``exact_sigma_mm``, ``dz_mm``, ``mask``, ...), and per
camera a struct ``vectors_<camera>`` with fields ``x_px``, ``y_px``, ``u_px``, ``v_px``,
``valid`` and, where present, ``u_true_px``, ``v_true_px`` and the per-vector maps.
NaN marks missing values, as in the run directory; ``h(i, j)`` is at
``(x_mm(j), y_mm(i))`` in MATLAB's 1-based indexing. ``method`` and ``scene`` are strings,
and so is ``grid_plane`` where the reconstruction records it (``'interface'``: ``x_mm``,
``y_mm`` are positions on the interface; ``'pattern'``: on the pattern plane).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.io import savemat

from fslab.rundir.atomic import atomic_file

if TYPE_CHECKING:
    from fslab.exports import Reconstruction

__all__ = ["write"]


def _arrays(rec: Reconstruction) -> dict[str, Any]:
    hm = rec.heights
    out: dict[str, Any] = {"method": rec.method, "scene": rec.scene,
                           "x_mm": hm.x_mm[None, :], "y_mm": hm.y_mm[None, :]}
    out.update({f"elevation_{k}_mm": v for k, v in hm.elevation_mm.items()})
    if hm.true_mm is not None:
        out["true_mm"] = hm.true_mm
    out.update({k: np.asarray(v) for k, v in hm.fields.items() if k not in out})
    for vf in rec.vectors:
        s: dict[str, Any] = {"x_px": vf.x_px[None, :], "y_px": vf.y_px[None, :],
                             "u_px": vf.u_px, "v_px": vf.v_px, "valid": vf.valid}
        if vf.u_true_px is not None and vf.v_true_px is not None:
            s.update(u_true_px=vf.u_true_px, v_true_px=vf.v_true_px)
        s.update({k: np.asarray(v) for k, v in vf.fields.items()})
        out[f"vectors_{vf.camera}"] = s
    return out


def write(rec: Reconstruction, path: str | Path) -> Path:
    """Write the ``.mat`` file (atomically); returns the path."""
    out = Path(path)
    with atomic_file(out) as tmp:
        savemat(tmp, _arrays(rec), appendmat=False, do_compression=True,
                long_field_names=True)
    return out
