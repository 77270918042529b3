"""A reconstruction as CF-1.8 NetCDF (xarray; NetCDF 3, scipy engine).

One file: the heights on dimensions ``(y, x)`` with coordinate variables ``x``, ``y`` in
mm, variables ``elevation_<estimator>`` (``units = "mm"``), ``elevation_true`` when the
run has truth, and the method-specific maps of ``height.npz``; per camera the PIV vectors
on its own dimensions ``(y_<camera>, x_<camera>)``: ``u_<camera>``, ``v_<camera>``,
``valid_<camera>`` (a CF flag variable, 1 valid, 0 invalid; NetCDF 3 has no booleans)
and the per-vector maps. A map with a trailing axis of 2 (the exact estimator's
residual) becomes two variables, ``<name>_x_<camera>`` and ``<name>_y_<camera>``: no
string coordinate, so readers that pick the variable with the most dimensions
(ParaView's NetCDF CF reader) see the height grid. Image pixels are not a unit of
udunits: such variables carry ``units = "1"`` and a ``long_name`` saying pixels.

A time series (:func:`write_series`) is one file with every frame's heights on
``(time, y, x)``: coordinate ``time`` (CF units ``seconds since ...``, from the scene's
t = 0; the date is nominal) and ``frame``, variables ``elevation_<estimator>`` and
``elevation_true``.

Both files carry the CF global attributes ``Conventions``, ``title``, ``source``,
``history`` (fslab's version and the command that wrote the file) and ``grid_plane``
(which plane the grid's ``x``, ``y`` are on) where the reconstruction records it.
Only data variables have a ``_FillValue`` (NaN); coordinates have none.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fslab.rundir.atomic import atomic_file

if TYPE_CHECKING:
    from fslab.exports import Reconstruction
    from fslab.rundir.series import HeightSeries

__all__ = ["CONVENTIONS", "TIME_UNITS", "dataset", "series_dataset", "write", "write_series"]

#: The CF version the files follow.
CONVENTIONS = "CF-1.8"

#: Units of a time series' ``time``: CF asks for a reference date; the values are the
#: scene's time in seconds, so the date is nominal (the start of the Unix epoch).
TIME_UNITS = "seconds since 1970-01-01 00:00:00"

_PLANES = {"interface": "horizontal positions on the interface",
           "pattern": "where the rays land on the pattern plane without the interface"}


def _unit(name: str) -> tuple[str, str]:
    """(udunits unit, what the long name adds) of a ``height.npz``/vector field name."""
    if name.endswith("_mm"):
        return "mm", ""
    if name.endswith("_px"):
        return "1", ", image pixels"
    return "1", ""


def _strip(name: str) -> str:
    return name[:-3] if name.endswith(("_mm", "_px")) else name


def _variable(dims: tuple[str, ...], values: Any, long_name: str, units: str
              ) -> tuple[tuple[str, ...], Any, dict[str, Any]]:
    """A data variable: booleans as an int8 flag variable (1 true, 0 false)."""
    a = np.asarray(values)
    if a.dtype == bool:
        return dims, a.astype(np.int8), {
            "long_name": long_name, "flag_values": np.array([0, 1], dtype=np.int8),
            "flag_meanings": "false true"}
    return dims, a, {"long_name": long_name, "units": units}


def _split(dims: tuple[str, ...], name: str, values: Any, long_name: str, units: str,
           camera: str = "") -> dict[str, tuple[tuple[str, ...], Any, dict[str, Any]]]:
    """One variable per map on ``dims``: a trailing axis of components becomes one variable
    each, ``<name>_x``, ``<name>_y`` (``_z``; more than three: ``_0``, ``_1``, ...)."""
    a = np.asarray(values)
    tail = f"_{camera}" if camera else ""
    if a.ndim == len(dims):
        return {f"{name}{tail}": _variable(dims, a, long_name, units)}
    if a.ndim != len(dims) + 1:
        raise ValueError(f"NetCDF export: field {name!r} of shape {a.shape}: expected a map "
                         f"on {dims}, or one with a trailing axis of components")
    n = a.shape[-1]
    parts = list("xyz"[:n]) if n <= 3 else [str(i) for i in range(n)]
    return {f"{name}_{p}{tail}": _variable(dims, a[..., i], f"{long_name}, {p} component",
                                           units)
            for i, p in enumerate(parts)}


def _coordinate(dim: str, values: Any, long_name: str, units: str,
                **more: str) -> tuple[str, Any, dict[str, Any]]:
    """A coordinate on ``dim``: long name, units and ``more`` attributes."""
    return dim, np.asarray(values), {"long_name": long_name, "units": units, **more}


def _globals(title: str, method: str, scene: str, command: str, grid_plane: str | None,
             comment: str) -> dict[str, str]:
    from fslab import __version__

    now = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    attrs = {"Conventions": CONVENTIONS, "title": title,
             "source": f"fslab {__version__}, {method} reconstruction of the run's images",
             "history": f"{now}: {command} (fslab {__version__})",
             "method": method, "scene": scene, "comment": comment}
    if grid_plane is not None:
        attrs["grid_plane"] = grid_plane
        attrs["comment"] += (f"; x, y are on the {grid_plane} plane "
                             f"({_PLANES.get(grid_plane, grid_plane)})")
    return attrs


def _grid_coords(x_mm: Any, y_mm: Any, plane: str | None) -> dict[str, Any]:
    where = "" if plane is None else f" on the {plane} plane"
    # no `axis`: with one, ParaView's reader takes x, y for longitude and latitude
    return {"x": _coordinate("x", x_mm, f"x position{where}", "mm",
                             standard_name="projection_x_coordinate"),
            "y": _coordinate("y", y_mm, f"y position{where}", "mm",
                             standard_name="projection_y_coordinate")}


def _encoding(ds: Any) -> dict[str, dict[str, Any]]:
    """No ``_FillValue`` on coordinates; NaN on floating-point data variables."""
    enc: dict[str, dict[str, Any]] = {name: {"_FillValue": None} for name in ds.coords}
    for name, var in ds.data_vars.items():
        enc[str(name)] = {"_FillValue": np.nan if var.dtype.kind == "f" else None}
    return enc


def _heights(dims: tuple[str, ...], elevation_mm: Mapping[str, Any], true_mm: Any | None
             ) -> dict[str, Any]:
    data: dict[str, Any] = {
        f"elevation_{k}": _variable(dims, v, f"interface elevation above the pattern "
                                             f"plane ({k} estimator)", "mm")
        for k, v in elevation_mm.items()}
    if true_mm is not None:
        data["elevation_true"] = _variable(dims, true_mm, "exact interface elevation above "
                                                          "the pattern plane", "mm")
    return data


def dataset(rec: Reconstruction, command: str = "fslab export") -> Any:
    """The reconstruction as an :class:`xarray.Dataset` (what :func:`write` stores).

    Parameters
    ----------
    rec : Reconstruction
    command : str
        The command that writes the file, for the ``history`` attribute.
    """
    import xarray as xr

    hm = rec.heights
    grid = ("y", "x")
    data = _heights(grid, hm.elevation_mm, hm.true_mm)  # first: the grid readers pick
    for k, v in hm.fields.items():
        if np.ndim(v) >= 2:  # a 0-d record (grid_plane) is an attribute
            unit, note = _unit(k)
            data.update(_split(grid, _strip(k), v, f"{_strip(k)}{note}", unit))
    coords = _grid_coords(hm.x_mm, hm.y_mm, rec.grid_plane)
    for vf in rec.vectors:
        c = vf.camera
        dims = (f"y_{c}", f"x_{c}")
        coords[f"x_{c}"] = _coordinate(f"x_{c}", vf.x_px, f"column in camera {c}'s image, "
                                       "image pixels (x to the right)", "1")
        coords[f"y_{c}"] = _coordinate(f"y_{c}", vf.y_px, f"row in camera {c}'s image, "
                                       "image pixels (y down)", "1")
        data[f"u_{c}"] = _variable(dims, vf.u_px, f"displacement along x_{c}, image pixels",
                                   "1")
        data[f"v_{c}"] = _variable(dims, vf.v_px, f"displacement along y_{c}, image pixels",
                                   "1")
        valid = _variable(dims, vf.valid, f"vector of camera {c} is valid", "1")
        valid[2]["flag_meanings"] = "invalid valid"
        data[f"valid_{c}"] = valid
        if vf.u_true_px is not None and vf.v_true_px is not None:
            data[f"u_true_{c}"] = _variable(dims, vf.u_true_px, f"exact displacement along "
                                            f"x_{c}, image pixels", "1")
            data[f"v_true_{c}"] = _variable(dims, vf.v_true_px, f"exact displacement along "
                                            f"y_{c}, image pixels", "1")
        for k, v in vf.fields.items():
            unit, note = _unit(k)
            data.update(_split(dims, _strip(k), v, f"{_strip(k)} of camera {c}{note}", unit,
                               camera=c))
    attrs = _globals(f"fslab {rec.method} reconstruction of {rec.scene}", rec.method,
                     rec.scene, command, rec.grid_plane,
                     "heights [i, j] at (x[j], y[i]), mm, z up from the pattern plane; "
                     "vectors in image pixels, y down the rows")
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _store(ds: Any, path: str | Path) -> Path:
    out = Path(path)
    with atomic_file(out) as tmp:
        ds.to_netcdf(tmp, engine="scipy", format="NETCDF3_64BIT", encoding=_encoding(ds))
    return out


def write(rec: Reconstruction, path: str | Path, command: str = "fslab export") -> Path:
    """Write the NetCDF file (atomically); returns the path."""
    return _store(dataset(rec, command), path)


def series_dataset(cube: HeightSeries, method: str, scene: str,
                   command: str = "fslab export", grid_plane: str | None = None) -> Any:
    """A time series' heights as an :class:`xarray.Dataset` on (time, y, x)."""
    import xarray as xr

    data = _heights(("time", "y", "x"), cube.elevation_mm, cube.true_mm)
    coords = {"time": _coordinate("time", np.asarray(cube.time_s, dtype=np.float64),
                                  "time from the scene's t = 0 (the reference date is "
                                  "nominal)", TIME_UNITS, standard_name="time",
                                  axis="T", calendar="standard"),
              "frame": _coordinate("time", np.asarray(cube.frame, dtype=np.int32),
                                   "frame number", "1"),
              **_grid_coords(cube.x_mm, cube.y_mm, grid_plane)}
    attrs = _globals(f"fslab {method} reconstruction of {scene}, time series", method,
                     scene, command, grid_plane,
                     "heights [t, i, j] at (time[t], y[i], x[j]), mm, z up from the "
                     "pattern plane")
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_series(cube: HeightSeries, method: str, scene: str, path: str | Path,
                 command: str = "fslab export", grid_plane: str | None = None) -> Path:
    """Write a time series' NetCDF file (atomically); returns the path."""
    return _store(series_dataset(cube, method, scene, command, grid_plane), path)
