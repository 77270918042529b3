"""A reconstruction as NetCDF with units and coordinates (xarray; NetCDF 3, scipy engine).

One file: the heights on dimensions ``(y, x)`` with coordinates ``x``, ``y`` in mm,
variables ``elevation_<estimator>`` (attribute ``units = "mm"``), ``elevation_true``
when the run has truth, and the method-specific maps of ``height.npz``; per camera the
PIV vectors on its own dimensions ``(y_<camera>, x_<camera>)`` in pixels:
``u_<camera>``, ``v_<camera>``, ``valid_<camera>`` (1 valid, 0 invalid; NetCDF 3 has no
booleans) and the per-vector maps (a trailing axis of 2, as the exact estimator's
residual, becomes the dimension ``component`` = x, y). Opens in xarray, ParaView,
MATLAB's ``ncread`` or any NetCDF reader; NaN is the fill value.

A time series (:func:`write_series`) is one file with every frame's heights on
``(time, y, x)``: coordinates ``time`` (s) and ``frame``, variables
``elevation_<estimator>`` and ``elevation_true``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fslab.rundir.atomic import atomic_file

if TYPE_CHECKING:
    from fslab.exports import Reconstruction
    from fslab.rundir.series import HeightSeries

__all__ = ["dataset", "series_dataset", "write", "write_series"]


def _unit(name: str) -> str:
    for suffix, unit in (("_mm", "mm"), ("_px", "px")):
        if name.endswith(suffix):
            return unit
    return "1"


def _strip(name: str) -> str:
    return name[:-3] if name.endswith(("_mm", "_px")) else name


def _stored(values: Any) -> Any:
    """An array as NetCDF 3 can hold it: booleans as int8 (1 true, 0 false)."""
    a = np.asarray(values)
    return a.astype(np.int8) if a.dtype == bool else a


def dataset(rec: Reconstruction) -> Any:
    """The reconstruction as an :class:`xarray.Dataset` (what :func:`write` stores)."""
    import xarray as xr

    hm = rec.heights
    grid = ("y", "x")
    data: dict[str, Any] = {}
    for k, v in hm.elevation_mm.items():
        data[f"elevation_{k}"] = (grid, v, {"units": "mm",
                                            "long_name": f"interface elevation ({k})"})
    if hm.true_mm is not None:
        data["elevation_true"] = (grid, hm.true_mm, {"units": "mm",
                                                     "long_name": "exact elevation"})
    for k, v in hm.fields.items():
        if np.ndim(v) == 2:  # a 0-d record (grid_plane) is an attribute
            data[_strip(k)] = (grid, _stored(v), {"units": _unit(k)})
    coords: dict[str, Any] = {"x": ("x", hm.x_mm, {"units": "mm"}),
                              "y": ("y", hm.y_mm, {"units": "mm"}),
                              "component": ("component", ["x", "y"])}
    for vf in rec.vectors:
        c = vf.camera
        dims = (f"y_{c}", f"x_{c}")
        coords[f"x_{c}"] = (f"x_{c}", vf.x_px, {"units": "px"})
        coords[f"y_{c}"] = (f"y_{c}", vf.y_px, {"units": "px"})
        items: list[tuple[str, Any, str]] = [
            ("u", vf.u_px, "px"), ("v", vf.v_px, "px"), ("valid", vf.valid, "1")]
        if vf.u_true_px is not None and vf.v_true_px is not None:
            items += [("u_true", vf.u_true_px, "px"), ("v_true", vf.v_true_px, "px")]
        items += [(_strip(k), v, _unit(k)) for k, v in vf.fields.items()]
        for k, v, unit in items:
            a = _stored(v)
            d = (*dims, "component") if a.ndim == 3 else dims
            data[f"{k}_{c}"] = (d, a, {"units": unit})
    return xr.Dataset(data, coords=coords,
                      attrs={"method": rec.method, "scene": rec.scene,
                             "source": "fslab reconstruction",
                             "conventions": "heights [i, j] at (x[j], y[i]), mm, z up from "
                                            "the pattern plane; vectors in image pixels, "
                                            "y down the rows",
                             **({} if rec.grid_plane is None
                                else {"grid_plane": rec.grid_plane})})


def write(rec: Reconstruction, path: str | Path) -> Path:
    """Write the NetCDF file (atomically); returns the path."""
    out = Path(path)
    ds = dataset(rec)
    with atomic_file(out) as tmp:
        ds.to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")
    return out


def series_dataset(cube: HeightSeries, method: str, scene: str) -> Any:
    """A time series' heights as an :class:`xarray.Dataset` on (time, y, x)."""
    import xarray as xr

    dims = ("time", "y", "x")
    data: dict[str, Any] = {
        f"elevation_{k}": (dims, v, {"units": "mm", "long_name": f"interface elevation ({k})"})
        for k, v in cube.elevation_mm.items()}
    if cube.true_mm is not None:
        data["elevation_true"] = (dims, cube.true_mm, {"units": "mm",
                                                       "long_name": "exact elevation"})
    coords = {"time": ("time", cube.time_s, {"units": "s"}),
              "frame": ("time", cube.frame.astype(np.int32), {"units": "1"}),
              "x": ("x", cube.x_mm, {"units": "mm"}), "y": ("y", cube.y_mm, {"units": "mm"})}
    return xr.Dataset(data, coords=coords,
                      attrs={"method": method, "scene": scene,
                             "source": "fslab reconstruction, time series",
                             "conventions": "heights [t, i, j] at (time[t], y[i], x[j]), mm, "
                                            "z up from the pattern plane"})


def write_series(cube: HeightSeries, method: str, scene: str, path: str | Path) -> Path:
    """Write a time series' NetCDF file (atomically); returns the path."""
    out = Path(path)
    ds = series_dataset(cube, method, scene)
    with atomic_file(out) as tmp:
        ds.to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT")
    return out
