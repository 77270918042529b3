"""Gridded user interfaces: a height map from ``.npy`` / ``.exr`` and a triangle mesh.

:class:`HeightMap` interpolates a user array, :class:`MeshSurface` samples a
user triangle mesh by vertical rays from above; both become the same bicubic
spline over a regular grid spanning ``extent_mm``.  Files are read once
(caches keyed by path, mtime and size).

>>> hm = HeightMap.from_array(np.full((5, 5), 2.0), (-1.0, 1.0, -1.0, 1.0))
>>> hm.mean_height_mm, hm.data_shape
(2.0, (5, 5))
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import RectBivariateSpline

from fslab.limits import check_size
from fslab.render.surfaces.base import (
    FloatArray,
    Surface,
    _asfloat,
    _grid_extrema,
    _hessian_norm,
)
from fslab.validate import extent, optional_real, real, real_pair, store
from fslab.validate import field as where

__all__ = ["HeightMap", "MeshSurface"]

_HEIGHTMAP_SUFFIXES: tuple[str, ...] = (".npy", ".exr")
_MEMORY_PREFIX = "<memory:"
_MIN_SPLINE_SAMPLES = 4  # a cubic spline (kx = ky = 3) needs at least 4 nodes per axis

#: Arrays of :meth:`HeightMap.from_array`, by their ``<memory:SHA1>`` path.
_MEMORY_ARRAYS: dict[str, FloatArray] = {}


def _file_key(owner: str, path: str) -> tuple[str, int, int]:
    """(absolute path, mtime_ns, size), the cache key of a file; ValueError if missing."""
    try:
        st = os.stat(path)
    except OSError:
        raise ValueError(f"{owner}.path={path!r} is invalid: file not found") from None
    if not os.path.isfile(path):
        raise ValueError(f"{owner}.path={path!r} is invalid: not a regular file")
    return os.path.abspath(path), st.st_mtime_ns, st.st_size


def _check_height_file(path: str) -> None:
    """Size a height file from its header (float64 once read) before reading it."""
    try:
        if path.lower().endswith(".npy"):
            shape = tuple(np.load(path, mmap_mode="r", allow_pickle=False).shape)
        else:
            import OpenEXR

            with OpenEXR.File(path, header_only=True) as f:
                (x0, y0), (x1, y1) = (tuple(c) for c in f.header()["dataWindow"])
                shape = (int(y1) - int(y0) + 1, int(x1) - int(x0) + 1,
                         max(len(f.channels()), 1))
    except Exception:  # unreadable: the reader below names the reason
        return
    check_size(f"HeightMap.path={path!r}: a {' x '.join(map(str, shape))} height array",
               math.prod(shape) * np.dtype(np.float64).itemsize, "FSLAB_MAX_IMAGE_BYTES")


@functools.lru_cache(maxsize=8)
def _read_height_file(path: str, mtime_ns: int, size: int) -> FloatArray:
    """Read a height array from ``.npy`` or single-channel ``.exr`` (cached by mtime)."""
    del mtime_ns, size  # part of the cache key only
    _check_height_file(path)
    if path.lower().endswith(".npy"):
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: cannot read .npy ({exc})"
            ) from None
    else:
        import OpenEXR

        try:
            channels = OpenEXR.File(path, separate_channels=True).channels()
        except Exception as exc:  # OpenEXR raises plain RuntimeError/Exception
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: cannot read EXR ({exc})"
            ) from None
        if len(channels) != 1:
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: the EXR must have exactly one channel, "
                f"found {sorted(channels)}"
            )
        data = next(iter(channels.values())).pixels
    arr = np.array(data, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _rasterize_top(
    vertices: FloatArray, faces: NDArray[np.integer[Any]], xs: FloatArray, ys: FloatArray
) -> FloatArray:
    """Highest hit of vertical rays at the grid nodes (ys × xs) on a triangle mesh.

    Vertical rays from above intersect a triangle where the node's (x, y) lies
    inside the triangle's xy projection; the hit height is the barycentric
    interpolation of the vertex z.  Triangles seen edge-on (zero projected
    area) are skipped.  Nodes without a hit are NaN.  Shape ``(len(ys), len(xs))``.
    """
    ny, nx = len(ys), len(xs)
    top = np.full(ny * nx, -np.inf)
    tri = vertices[faces]  # (F, 3, 3)
    x0, y0 = tri[:, 0, 0], tri[:, 0, 1]
    e1x, e1y = tri[:, 1, 0] - x0, tri[:, 1, 1] - y0
    e2x, e2y = tri[:, 2, 0] - x0, tri[:, 2, 1] - y0
    det = e1x * e2y - e2x * e1y
    # Skip triangles seen edge-on: projected area tiny against their edge lengths.
    keep = np.abs(det) > 1e-12 * (e1x**2 + e1y**2 + e2x**2 + e2y**2)
    tri, det = tri[keep], det[keep]
    x0, y0, e1x, e1y, e2x, e2y = x0[keep], y0[keep], e1x[keep], e1y[keep], e2x[keep], e2y[keep]
    dxs, dys = xs[1] - xs[0], ys[1] - ys[0]
    i0 = np.clip(np.ceil((tri[:, :, 0].min(1) - xs[0]) / dxs - 1e-9), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor((tri[:, :, 0].max(1) - xs[0]) / dxs + 1e-9), -1, nx - 1).astype(np.int64)
    j0 = np.clip(np.ceil((tri[:, :, 1].min(1) - ys[0]) / dys - 1e-9), 0, ny).astype(np.int64)
    j1 = np.clip(np.floor((tri[:, :, 1].max(1) - ys[0]) / dys + 1e-9), -1, ny - 1).astype(np.int64)
    cx, cy = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    counts = cx * cy
    nz = np.flatnonzero(counts)
    budget = 4_000_000
    start = 0
    cum = np.cumsum(counts[nz])
    while start < len(nz):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + budget, side="right")), start + 1)
        t = nz[start:stop]
        reps = counts[t]
        tt = np.repeat(t, reps)
        local = np.arange(int(reps.sum())) - np.repeat(np.cumsum(reps) - reps, reps)
        ii = i0[tt] + local % cx[tt]
        jj = j0[tt] + local // cx[tt]
        px, py = xs[ii] - x0[tt], ys[jj] - y0[tt]
        u = (px * e2y[tt] - e2x[tt] * py) / det[tt]
        v = (e1x[tt] * py - px * e1y[tt]) / det[tt]
        eps = 1e-9
        inside = (u >= -eps) & (v >= -eps) & (u + v <= 1.0 + eps)
        z0 = tri[tt, 0, 2]
        z = z0 + u * (tri[tt, 1, 2] - z0) + v * (tri[tt, 2, 2] - z0)
        np.maximum.at(top, (jj * nx + ii)[inside], z[inside])
        start = stop
    top[~np.isfinite(top)] = np.nan
    return top.reshape(ny, nx)


@functools.lru_cache(maxsize=4)
def _read_mesh_heights(
    path: str, mtime_ns: int, size: int, extent: tuple[float, ...], samples: tuple[int, int]
) -> FloatArray:
    """Rasterise a trimesh-readable file into a height grid (cached by mtime)."""
    del mtime_ns, size  # part of the cache key only
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(
            f"MeshSurface.path={path!r} is invalid: cannot read mesh ({exc})"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"MeshSurface.path={path!r} is invalid: no triangles in the file")
    xs = np.linspace(extent[0], extent[1], samples[0])
    ys = np.linspace(extent[2], extent[3], samples[1])
    heights = _rasterize_top(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), xs, ys
    )
    holes = int(np.count_nonzero(np.isnan(heights)))
    if holes:
        raise ValueError(
            f"MeshSurface.path={path!r} is invalid: the mesh leaves holes in "
            f"extent_mm={extent!r}: {holes} of {heights.size} vertical rays hit nothing"
        )
    heights.setflags(write=False)
    return heights


class _GriddedSurface(Surface):
    """Shared spline machinery of :class:`HeightMap` and :class:`MeshSurface`.

    Requires fields ``extent_mm`` and ``mean_height_mm`` and a private
    ``_spline`` (RectBivariateSpline over (y, x) nodes) set in ``__post_init__``.
    """

    path: str
    extent_mm: tuple[float, float, float, float]
    _spline: RectBivariateSpline
    _shape: tuple[int, int]

    def _set_data(self, data: FloatArray) -> None:
        owner = type(self).__name__
        if data.ndim != 2:
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array must be "
                f"2-D, got shape {data.shape}"
            )
        if min(data.shape) < _MIN_SPLINE_SAMPLES:
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array has shape "
                f"{data.shape}, needs >= {_MIN_SPLINE_SAMPLES} samples per axis for a cubic spline"
            )
        if not np.all(np.isfinite(data)):
            bad = int(np.count_nonzero(~np.isfinite(data)))
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array holds "
                f"{bad} NaN/inf values"
            )
        x0, x1, y0, y1 = self.extent_mm
        ys = np.linspace(y0, y1, data.shape[0])
        xs = np.linspace(x0, x1, data.shape[1])
        store(self, "_spline", RectBivariateSpline(ys, xs, data, kx=3, ky=3, s=0))
        store(self, "_shape", data.shape)

    def _eval(self, x_mm: ArrayLike, y_mm: ArrayLike, dx: int, dy: int) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        # The spline's first coordinate is y (rows), its second x (columns).
        out = self._spline.ev(y.ravel(), x.ravel(), dx=dy, dy=dx)
        return np.asarray(out, dtype=np.float64).reshape(x.shape)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        """Spline height (mm); outside ``extent_mm`` the border value is repeated."""
        return self._eval(x_mm, y_mm, 0, 0)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Derivatives of the spline (exact for the interpolant), dimensionless."""
        return self._eval(x_mm, y_mm, 1, 0), self._eval(x_mm, y_mm, 0, 1)

    def _footprint_grid(
        self, owner: str, footprint_mm: tuple[float, float], refine: int
    ) -> tuple[FloatArray, FloatArray]:
        fx, fy = real_pair(f"{owner}.footprint_mm", footprint_mm, unit="mm",
                           gt=0.0, names="(width, height)")
        x0, x1, y0, y1 = self.extent_mm
        tol = 1e-9 * max(abs(v) for v in self.extent_mm)
        if -fx / 2 < x0 - tol or fx / 2 > x1 + tol or -fy / 2 < y0 - tol or fy / 2 > y1 + tol:
            raise ValueError(
                f"{type(self).__name__}.extent_mm={self.extent_mm!r} is out of range: must "
                f"cover the centred footprint {fx:g} × {fy:g} mm "
                f"(x in ±{fx / 2:g}, y in ±{fy / 2:g} mm)"
            )
        ny, nx = self._shape
        nsx = min(8193, refine * math.ceil(fx / (x1 - x0) * (nx - 1)) + 1)
        nsy = min(8193, refine * math.ceil(fy / (y1 - y0) * (ny - 1)) + 1)
        xs = np.linspace(-fx / 2, fx / 2, max(nsx, 2))
        ys = np.linspace(-fy / 2, fy / 2, max(nsy, 2))
        # Include the data nodes inside the footprint.
        xn = np.linspace(x0, x1, nx)
        yn = np.linspace(y0, y1, ny)
        xs = np.union1d(xs, xn[(xn >= -fx / 2) & (xn <= fx / 2)])
        ys = np.union1d(ys, yn[(yn >= -fy / 2) & (yn <= fy / 2)])
        return xs, ys

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        """(min, max) of the spline: a grid 4× finer than the data, refined by local search."""
        xs, ys = self._footprint_grid(
            f"{type(self).__name__}.height_range_mm", footprint_mm, refine=4
        )
        return _grid_extrema(self, xs, ys, self._spline(ys, xs))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        """Max Hessian norm of the spline, sampled 4× finer than the data, padded by 25 %.

        Within a cell a bicubic spline's second derivatives are linear in one
        coordinate and cubic in the other, so the sampled maximum is close to
        the true one; the 25 % pad covers the remainder.
        """
        xs, ys = self._footprint_grid(
            f"{type(self).__name__}.curvature_bound_per_mm", footprint_mm, refine=4
        )
        hxx = self._spline(ys, xs, dx=0, dy=2)
        hyy = self._spline(ys, xs, dx=2, dy=0)
        hxy = self._spline(ys, xs, dx=1, dy=1)
        return 1.25 * float(np.max(_hessian_norm(hxx, hyy, hxy)))


@dataclass(frozen=True)
class HeightMap(_GriddedSurface):
    """A user height map, interpolated by a bicubic spline.

    The array's samples lie on a regular grid spanning ``extent_mm`` with the
    first and last samples on its borders: column i at
    x = x0 + i (x1 − x0)/(nx − 1), row j at y = y0 + j (y1 − y0)/(ny − 1), so
    **row 0 is the lowest y** (for ``.exr`` too, whose row 0 is the top scanline
    in image viewers: viewers show the map flipped).  Heights:

    * ``mean_height_mm`` None: h = scale · data, and ``mean_height_mm`` is set
      to scale · mean(data);
    * ``mean_height_mm`` given: h = mean_height_mm + scale · (data − mean(data)).

    The interpolant is ``scipy.interpolate.RectBivariateSpline`` (kx = ky = 3,
    s = 0); its derivatives are the gradient.  Outside ``extent_mm`` the border
    value is repeated (``height_range_mm`` rejects footprints that leave it).
    Files are read once: a cache keyed by path, mtime and size.

    Parameters
    ----------
    path : str
        ``.npy`` (2-D float array) or ``.exr`` (exactly one channel) file.
        Relative paths resolve against the working directory.
    extent_mm : (float, float, float, float)
        (x0, x1, y0, y1) of the sample grid (mm), increasing.
    mean_height_mm : float, optional
        Mean level (mm), > 0; default from the data, see above.
    scale : float, optional
        Factor applied to the data (dimensionless), finite and ≠ 0.
    """

    kind: ClassVar[str] = "heightmap"
    path: str
    extent_mm: tuple[float, float, float, float]
    mean_height_mm: float | None = None  # type: ignore[assignment]
    scale: float = 1.0
    _source: tuple[Any, ...] = field(init=False, repr=False, default=())
    _spline: RectBivariateSpline = field(init=False, repr=False, compare=False, default=None)
    _shape: tuple[int, int] = field(init=False, repr=False, compare=False, default=(0, 0))

    def __post_init__(self) -> None:
        if not isinstance(self.path, str | os.PathLike):
            raise ValueError(f"HeightMap.path={self.path!r} is invalid: must be a file path")
        store(self, "path", os.fspath(self.path))
        store(self, "extent_mm", extent(where(self, "extent_mm"), self.extent_mm))
        store(self, "scale", real(where(self, "scale"), self.scale, nonzero=True))
        store(self, "mean_height_mm",
              optional_real(where(self, "mean_height_mm"), self.mean_height_mm, unit="mm"))
        if self.path.startswith(_MEMORY_PREFIX):
            if self.path not in _MEMORY_ARRAYS:
                raise ValueError(
                    f"HeightMap.path={self.path!r} is invalid: no such in-memory array"
                )
            data = _MEMORY_ARRAYS[self.path]
            source: tuple[Any, ...] = (self.path,)
        else:
            if not self.path.lower().endswith(_HEIGHTMAP_SUFFIXES):
                raise ValueError(
                    f"HeightMap.path={self.path!r} is invalid: must end in "
                    + " or ".join(_HEIGHTMAP_SUFFIXES)
                )
            source = _file_key("HeightMap", self.path)
            data = _read_height_file(*source)
        store(self, "_source", source)
        if data.ndim == 2 and data.size and np.all(np.isfinite(data)):
            mean = float(np.mean(data))
            if self.mean_height_mm is None:
                heights = self.scale * data
                store(self, "mean_height_mm", self.scale * mean)
            else:
                heights = self.mean_height_mm + self.scale * (data - mean)
        else:
            heights = data  # _set_data reports what is wrong with it
        self._set_data(heights)
        assert self.mean_height_mm is not None
        if not self.mean_height_mm > 0.0:
            raise ValueError(
                f"HeightMap.mean_height_mm={self.mean_height_mm!r} is out of range: must be > 0 mm"
                " (by default scale × the array mean; set it to lift the map above the pattern)"
            )

    @classmethod
    def from_array(
        cls,
        array: ArrayLike,
        extent_mm: tuple[float, float, float, float],
        *,
        mean_height_mm: float | None = None,
        scale: float = 1.0,
    ) -> HeightMap:
        """A height map from an in-memory array, writing no file.

        The array (same conventions as the file, row 0 = lowest y) is kept in a
        module-level registry under ``path = "<memory:SHA1>"``, so the result is
        still a frozen, hashable dataclass; such a path cannot be re-read by
        another process (save the array to ``.npy`` for scene files).
        """
        arr = np.array(array, dtype=np.float64)
        arr.setflags(write=False)
        digest = hashlib.sha1(arr.tobytes() + repr(arr.shape).encode()).hexdigest()
        key = f"{_MEMORY_PREFIX}{digest}>"
        _MEMORY_ARRAYS.setdefault(key, arr)
        return cls(key, extent_mm, mean_height_mm=mean_height_mm, scale=scale)

    @property
    def data_shape(self) -> tuple[int, int]:
        """(rows along y, columns along x) of the sample grid."""
        return self._shape


@dataclass(frozen=True)
class MeshSurface(_GriddedSurface):
    """A user triangle mesh, seen from above, turned into a :class:`HeightMap`-like surface.

    The mesh (any file ``trimesh.load`` reads: a watertight solid or an open
    surface, in mm, z up) is sampled by vertical rays from above at the nodes of
    a ``samples`` grid spanning ``extent_mm`` (first and last nodes on the
    borders); the highest hit is the height.  The grid is then interpolated by
    the same bicubic spline as :class:`HeightMap`.  ``mean_height_mm`` is the
    mean of the sampled heights.  Files are read once (cache keyed by path,
    mtime, size, extent and samples).

    Parameters
    ----------
    path : str
        Mesh file.
    extent_mm : (float, float, float, float)
        (x0, x1, y0, y1) of the sampling grid (mm), increasing.
    samples : (int, int), optional
        Number of rays along x and along y, each >= 4.

    Raises
    ------
    ValueError
        If the file is missing or unreadable, or a ray finds no surface (a hole).
    """

    kind: ClassVar[str] = "mesh"
    path: str
    extent_mm: tuple[float, float, float, float]
    samples: tuple[int, int] = (512, 512)
    _source: tuple[Any, ...] = field(init=False, repr=False, default=())
    _spline: RectBivariateSpline = field(init=False, repr=False, compare=False, default=None)
    _shape: tuple[int, int] = field(init=False, repr=False, compare=False, default=(0, 0))
    _mean: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.path, str | os.PathLike):
            raise ValueError(f"MeshSurface.path={self.path!r} is invalid: must be a file path")
        store(self, "path", os.fspath(self.path))
        store(self, "extent_mm", extent(where(self, "extent_mm"), self.extent_mm))
        try:
            samples = tuple(int(v) for v in self.samples)
            ok = len(samples) == 2 and all(
                float(v) == int(v) and not isinstance(v, bool) for v in self.samples
            )
        except (TypeError, ValueError):
            ok = False
        if not ok or min(samples) < _MIN_SPLINE_SAMPLES:
            raise ValueError(
                f"MeshSurface.samples={self.samples!r} is out of range: must be two integers "
                f">= {_MIN_SPLINE_SAMPLES} (rays along x, along y)"
            )
        store(self, "samples", samples)
        # sized before the file is read: per ray the height grid, the rasterised copy and
        # the spline's coefficients, float64 each
        check_size(f"MeshSurface.samples={list(samples)!r}",
                   math.prod(samples) * 3 * np.dtype(np.float64).itemsize, "FSLAB_MAX_MESH_BYTES")
        source = _file_key("MeshSurface", self.path)
        store(self, "_source", source)
        heights = _read_mesh_heights(*source, self.extent_mm, samples)
        self._set_data(heights)
        store(self, "_mean", float(np.mean(heights)))
        if not self._mean > 0.0:
            raise ValueError(
                f"MeshSurface.path={self.path!r} is invalid: mean height {self._mean:g} mm, "
                "must be > 0 mm (above the pattern plane)"
            )

    @property
    def mean_height_mm(self) -> float:
        """Mean of the sampled heights (mm)."""
        return self._mean

