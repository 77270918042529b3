"""A reconstruction as a MATLAB ``.mat`` file (version 5, through ``scipy.io.savemat``).

Heights, top-level variables: ``x_mm`` (1, nx), ``y_mm`` (1, ny),
``elevation_<estimator>_mm`` (ny, nx), ``true_mm`` when the run has truth, every
method-specific map of ``height.npz`` under its own name (``exact_sigma_mm``,
``dz_mm``, ``mask``, ...); ``h(i, j)`` is at ``(x_mm(j), y_mm(i))`` in MATLAB's 1-based
indexing, NaN marks missing values. ``units`` is a struct giving each of these
variables' unit; ``method``, ``scene``, ``fslab_version``, ``source`` are strings,
``history`` a cell array of strings, and ``grid_plane`` a string where the
reconstruction records it (``'interface'``: ``x_mm``, ``y_mm`` are positions on the
interface; ``'pattern'``: on the pattern plane).

Vectors, three structs per camera:

- ``vectors_<camera>``: PIVMat's vector-field structure (what its ``loadvec`` returns,
  so ``showf(s.vectors_left)`` draws it): ``x`` (1, nx), ``y`` (1, ny) ascending,
  ``vx``, ``vy`` (nx, ny) with ``vx(i, j)`` at ``(x(i), y(j))``, in the frame of the
  OpenPIV text export (:mod:`fslab.exports.openpiv_text`: px, y up, ``vy`` positive up,
  ``ysign = 'Y axis upward'``), 0 where a vector is missing or masked, as PIVMat marks
  missing data; ``namex``, ``namey``, ``namevx``, ``namevy``, ``unitx``, ``unity``,
  ``unitvx``, ``unitvy``, ``name``, ``setname``, ``source``, ``history``,
  ``Attributes``; and fslab's ``typevector`` (nx, ny) and, with truth, ``vx_true``,
  ``vy_true`` in the same layout.
- ``pivlab_<camera>``: the variables of PIVlab's MATLAB export for one frame, in
  PIVlab's uncalibrated convention (image coordinates, y down, ``v`` positive down):
  ``x``, ``y`` (ny, nx) position of each vector in MATLAB's pixel coordinates (pixel
  ``(r, c)`` centred at ``(c, r)``, 1-based), ``u_original``, ``v_original``,
  ``typevector_original`` and the same as ``u_filtered``, ``v_filtered``,
  ``typevector_filtered`` (fslab validates and replaces inside its PIV: there is no
  second filtering), typevector 1 valid, 2 replaced from its neighbours (the value
  kept), 0 masked or without a value (NaN); ``calxy``, ``calu``, ``calv`` (1: not
  calibrated), ``units``.
- ``fslab_<camera>``: the run directory's arrays as they are (image convention, px):
  ``x_px``, ``y_px``, ``u_px``, ``v_px``, ``valid``, ``masked`` where recorded, and
  where present ``u_true_px``, ``v_true_px`` and the per-vector maps (``peak_ratio``,
  ``replaced``, ``exact_residual_mm``, ...).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.io import savemat

from fslab import __version__
from fslab.exports.openpiv_text import VectorStates, openpiv_frame
from fslab.rundir.atomic import atomic_file
from fslab.rundir.results import VectorField

if TYPE_CHECKING:
    from fslab.exports import Reconstruction

__all__ = ["PIVLAB_UNITS", "YSIGN", "typevector", "write"]

#: PIVMat's ``ysign`` for the vector structs.
YSIGN = "Y axis upward"
#: PIVlab's ``units`` of an uncalibrated result.
PIVLAB_UNITS = "[px] respectively [px/frame]"


def typevector(states: VectorStates) -> NDArray[np.float64]:
    """PIVlab's typevector, ``(ny, nx)``: 1 valid, 2 replaced, 0 masked or without value."""
    return np.where(states.written, np.where(states.valid, 1.0, 2.0), 0.0)


def _unit(name: str) -> str:
    """A variable's unit from its name's suffix (``_mm``, ``_px``; else dimensionless)."""
    for suffix, unit in (("_mm", "mm"), ("_px", "px")):
        if name.endswith(suffix):
            return unit
    return "1"


def _source(rec: Reconstruction) -> str:
    where = "" if rec.folder is None else f", {rec.folder}"
    return f"fslab {__version__}: {rec.method} reconstruction of scene {rec.scene}{where}"


def _history(rec: Reconstruction) -> NDArray[np.object_]:
    where = "RUN" if rec.folder is None else str(rec.folder)
    return np.array([f"fslab reconstruct --method {rec.method} ({where})",
                     f"fslab export, fslab {__version__}"], dtype=object)


def _pivmat(rec: Reconstruction, vf: VectorField, states: VectorStates) -> dict[str, Any]:
    xx, yy, u, v = openpiv_frame(vf)
    up = slice(None, None, -1)  # grid rows bottom to top: y ascending

    def layout(a: NDArray[Any]) -> NDArray[Any]:
        return np.ascontiguousarray(np.asarray(a)[up, :].T)

    s: dict[str, Any] = {
        "x": xx[0][None, :], "y": yy[up, 0][None, :], "vx": layout(u), "vy": layout(v),
        "namex": "x", "namey": "y", "namevx": "u_x", "namevy": "u_y",
        "unitx": "px", "unity": "px", "unitvx": "px", "unitvy": "px", "ysign": YSIGN,
        "name": f"{rec.method}_vectors_{vf.camera}", "setname": rec.scene,
        "source": _source(rec), "history": _history(rec),
        "Attributes": (f"camera {vf.camera}; vx, vy: displacement reference -> measurement "
                       "(px, midpoint convention), vy positive up; 0 where missing or "
                       "masked; typevector 1 valid, 2 replaced, 0 masked or missing"
                       + ("" if rec.grid_plane is None else
                          f"; the heights' x_mm, y_mm are on the {rec.grid_plane} plane")),
        "typevector": layout(typevector(states)),
    }
    if vf.u_true_px is not None and vf.v_true_px is not None:
        s["vx_true"] = layout(vf.u_true_px)
        s["vy_true"] = layout(-np.asarray(vf.v_true_px) + 0.0)
    return s


def _pivlab(vf: VectorField, states: VectorStates) -> dict[str, Any]:
    xx, yy = np.meshgrid(np.asarray(vf.x_px) + 1.0, np.asarray(vf.y_px) + 1.0)
    u = np.where(states.written, vf.u_px, np.nan)
    v = np.where(states.written, vf.v_px, np.nan)
    tv = typevector(states)
    return {"x": xx, "y": yy, "u_original": u, "v_original": v, "typevector_original": tv,
            "u_filtered": u, "v_filtered": v, "typevector_filtered": tv,
            "calxy": 1.0, "calu": 1.0, "calv": 1.0, "units": PIVLAB_UNITS}


def _fslab(vf: VectorField) -> dict[str, Any]:
    s: dict[str, Any] = {"x_px": vf.x_px[None, :], "y_px": vf.y_px[None, :],
                         "u_px": vf.u_px, "v_px": vf.v_px, "valid": vf.valid}
    if vf.masked is not None:
        s["masked"] = vf.masked
    if vf.u_true_px is not None and vf.v_true_px is not None:
        s.update(u_true_px=vf.u_true_px, v_true_px=vf.v_true_px)
    s.update({k: np.asarray(v) for k, v in vf.fields.items()})
    return s


def _arrays(rec: Reconstruction) -> dict[str, Any]:
    hm = rec.heights
    heights: dict[str, Any] = {"x_mm": hm.x_mm[None, :], "y_mm": hm.y_mm[None, :]}
    heights.update({f"elevation_{k}_mm": v for k, v in hm.elevation_mm.items()})
    if hm.true_mm is not None:
        heights["true_mm"] = hm.true_mm
    heights.update({k: np.asarray(v) for k, v in hm.fields.items()
                    if k not in heights and k != "grid_plane"})
    out: dict[str, Any] = {"method": rec.method, "scene": rec.scene,
                           "fslab_version": __version__, "source": _source(rec),
                           "history": _history(rec), **heights,
                           "units": {k: _unit(k) for k in heights}}
    if rec.grid_plane is not None:
        out["grid_plane"] = rec.grid_plane
    for vf in rec.vectors:
        states = VectorStates(vf)
        out[f"vectors_{vf.camera}"] = _pivmat(rec, vf, states)
        out[f"pivlab_{vf.camera}"] = _pivlab(vf, states)
        out[f"fslab_{vf.camera}"] = _fslab(vf)
    return out


def write(rec: Reconstruction, path: str | Path) -> Path:
    """Write the ``.mat`` file (atomically); returns the path."""
    out = Path(path)
    with atomic_file(out) as tmp:
        savemat(tmp, _arrays(rec), appendmat=False, do_compression=True,
                long_field_names=True)
    return out
