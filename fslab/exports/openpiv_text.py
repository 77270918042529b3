"""PIV vectors as the tab-separated columns OpenPIV writes (``openpiv.tools.save``).

Columns ``x y u v flags mask`` (one row per vector, rows of the grid one after the
other), header line ``# x<TAB>y<TAB>u<TAB>v<TAB>flags<TAB>mask``, numbers as ``%.4e``:
the layout of OpenPIV's own files, in the frame its standard pipeline
(``openpiv.windef``) saves them in, so that its scripts and readers take them as their
own:

- positions in OpenPIV's pixel units: a window of ``w`` pixels starting at column 0
  is at ``x = w / 2`` (``openpiv.pyprocess.get_coordinates``), fslab's ``x_px + 0.5``;
- y up, as ``openpiv.tools.transform_coordinates`` leaves it before saving: the rows
  of the grid keep their order and their y values are reversed,
  ``y = y_min + y_max - y_down``, and ``v`` changes sign (positive up). fslab's grid is
  centred on the image (equal margins within one pixel), so this puts the origin at
  the image's bottom-left corner within a pixel, as OpenPIV's does;
- ``u``, ``v``: the displacement reference -> measurement at that position, px
  (midpoint convention);
- ``flags``: 0 a valid vector, 2 an outlier whose value was replaced from its
  neighbours (its replaced value is written), 1 an invalid vector without a value
  (written as 0, as OpenPIV fills missing vectors), the meanings of
  ``openpiv.tools.save``; OpenPIV's readers take every non-zero flag as "not a valid
  measurement";
- ``mask``: 1 where the vector's position lies on a pixel the reconstruction masked
  out (:attr:`fslab.rundir.VectorField.masked`; 0 throughout for files written before
  it was recorded), as OpenPIV's ``grid_mask``; its u, v are written as 0, as OpenPIV
  writes its masked vectors.

Comment lines after the header (readers skip ``#`` lines) state the convention and,
where the reconstruction records it, which plane its heights' grid is on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from fslab.rundir.atomic import atomic_file
from fslab.rundir.results import VectorField

__all__ = [
    "COLUMNS",
    "CONVENTION",
    "FLAG_INVALID",
    "FLAG_REPLACED",
    "FLAG_VALID",
    "VectorStates",
    "openpiv_frame",
    "write",
]

COLUMNS = ("x", "y", "u", "v", "flags", "mask")

#: ``flags`` values, as ``openpiv.tools.save`` documents them.
FLAG_VALID, FLAG_INVALID, FLAG_REPLACED = 0, 1, 2

#: The comment line that states the file's frame.
CONVENTION = ("OpenPIV frame: x right, y up (y = y_min + y_max - image row position, as "
              "openpiv.tools.transform_coordinates), px with a window's centre at half its "
              "size from its edge; u, v px, v positive up; flags 0 valid, 1 invalid "
              "(u = v = 0), 2 replaced from its neighbours; mask 1 on masked-out pixels")

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class VectorStates:
    """What each vector of a :class:`~fslab.rundir.VectorField` is (all ``(ny, nx)``).

    Attributes
    ----------
    valid : bool
        A measured value that passed validation.
    replaced : bool
        An outlier whose value the reconstruction replaced from its neighbours
        (``fields["replaced"]``; none for engines without outlier replacement).
    masked : bool
        On a masked-out pixel (:attr:`~fslab.rundir.VectorField.masked`; all False where
        the file does not record it).
    """

    def __init__(self, vf: VectorField) -> None:
        has_value = np.isfinite(vf.u_px) & np.isfinite(vf.v_px)
        self.valid: BoolArray = np.asarray(vf.valid, dtype=bool) & has_value
        replaced = vf.fields.get("replaced")
        self.replaced: BoolArray = (np.zeros(has_value.shape, dtype=bool) if replaced is None
                                    else np.asarray(replaced, dtype=bool)
                                    & has_value & ~self.valid)
        self.masked: BoolArray = (np.zeros(has_value.shape, dtype=bool) if vf.masked is None
                                  else np.asarray(vf.masked, dtype=bool))

    @property
    def written(self) -> BoolArray:
        """A value to write: valid or replaced, and not masked out (OpenPIV writes its
        masked vectors as 0, PIVlab as NaN)."""
        return (self.valid | self.replaced) & ~self.masked

    @property
    def flags(self) -> NDArray[np.int_]:
        """OpenPIV's flags: 0 valid, 2 replaced, 1 otherwise."""
        return np.where(self.valid, FLAG_VALID,
                        np.where(self.replaced, FLAG_REPLACED, FLAG_INVALID))


def openpiv_frame(vf: VectorField) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``x, y, u, v`` (each ``(ny, nx)``) in the frame OpenPIV saves: positions + 0.5 px,
    y reversed over the grid (y up), v negated; u, v 0 where a vector is masked out or
    has no value (neither valid nor replaced), as OpenPIV writes them. Rows keep the
    grid's order (row 0 the image's top)."""
    states = VectorStates(vf)
    x = np.asarray(vf.x_px, dtype=np.float64) + 0.5
    y_down = np.asarray(vf.y_px, dtype=np.float64) + 0.5
    y_up = y_down.min() + y_down.max() - y_down if y_down.size else y_down
    xx, yy = np.meshgrid(x, y_up)
    u = np.where(states.written, vf.u_px, 0.0)
    v = np.where(states.written, -np.asarray(vf.v_px, dtype=np.float64), 0.0)
    return xx, yy, u, v + 0.0  # + 0.0: no negative zeros


def write(vf: VectorField, path: str | Path, *, grid_plane: str | None = None) -> Path:
    """Write one camera's vectors to ``path`` (atomically); returns the path.

    ``grid_plane`` (``"interface"`` or ``"pattern"``) adds a comment line saying which
    plane the reconstruction's height grid ``x_mm``, ``y_mm`` is on.
    """
    xx, yy, u, v = openpiv_frame(vf)
    states = VectorStates(vf)
    table = np.column_stack([xx.ravel(), yy.ravel(), u.ravel(), v.ravel(),
                             states.flags.astype(np.float64).ravel(),
                             states.masked.astype(np.float64).ravel()])
    out = Path(path)
    with atomic_file(out) as tmp:
        header = "\t".join(COLUMNS) + "\n" + CONVENTION
        if grid_plane is not None:
            header += (f"\nheights of this reconstruction: x_mm, y_mm on the {grid_plane} "
                       "plane; these vectors: image pixels")
        np.savetxt(tmp, table, fmt="%.4e", delimiter="\t", header=header)
    return out
