"""PIV vectors as the tab-separated columns OpenPIV writes (``openpiv.tools.save``).

Columns ``x y u v flags mask`` (one row per vector, rows of the grid one after the
other), header line ``# x<TAB>y<TAB>u<TAB>v<TAB>flags<TAB>mask``, numbers as ``%.4e``:
the layout of OpenPIV's own files, so its scripts and PIVlab-style readers load them.
Units are pixels in fslab's image convention (x to the right, y down along the rows,
pixel centres at integers; u, v the displacement reference -> measurement, midpoint
convention); ``flags`` is 0 for a valid vector and 1 for an invalid one (its u, v are
written as 0, as OpenPIV does for masked vectors); ``mask`` is 0 throughout. Where the
reconstruction records which plane its heights' grid is on, a second comment line says
it (readers skip ``#`` lines).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fslab.rundir.atomic import atomic_file
from fslab.rundir.results import VectorField

__all__ = ["COLUMNS", "write"]

COLUMNS = ("x", "y", "u", "v", "flags", "mask")


def write(vf: VectorField, path: str | Path, *, grid_plane: str | None = None) -> Path:
    """Write one camera's vectors to ``path`` (atomically); returns the path.

    ``grid_plane`` (``"interface"`` or ``"pattern"``) adds a comment line saying which
    plane the reconstruction's height grid ``x_mm``, ``y_mm`` is on.
    """
    xx, yy = np.meshgrid(vf.x_px, vf.y_px)
    ok = np.asarray(vf.valid, dtype=bool) & np.isfinite(vf.u_px) & np.isfinite(vf.v_px)
    table = np.column_stack([xx.ravel(), yy.ravel(),
                             np.where(ok, vf.u_px, 0.0).ravel(),
                             np.where(ok, vf.v_px, 0.0).ravel(),
                             (~ok).astype(np.float64).ravel(), np.zeros(ok.size)])
    out = Path(path)
    with atomic_file(out) as tmp:
        header = "\t".join(COLUMNS)
        if grid_plane is not None:
            header += (f"\nheights of this reconstruction: x_mm, y_mm on the {grid_plane} "
                       "plane; these vectors: image pixels")
        np.savetxt(tmp, table, fmt="%.4e", delimiter="\t", header=header)
    return out
