"""The raster grid of the pattern plane and the exact coverage of discs on it.

:func:`raster_shape` and :func:`texel_centers_mm` define the array every
pattern's ``rasterize`` returns (the convention of :mod:`fslab.render.patterns`:
float32, shape ``(ny, nx)``, row 0 at the lowest y, each texel the transmitting
area fraction); :func:`_disc_coverage` stamps non-overlapping discs as exact
texel coverage, for :class:`~fslab.render.patterns.RandomDots` and
:class:`~fslab.render.patterns.CalibrationTarget`.

>>> raster_shape((10.0, 5.0), 0.5)
(10, 20)
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fslab.validate import real

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["MAX_TEXELS", "FloatArray", "raster_shape", "texel_centers_mm"]

FloatArray = NDArray[np.float64]

#: Largest raster ``rasterize`` accepts (ny * nx texels; 1.6 GB as float32).
MAX_TEXELS = 400_000_000

_PATCH_ELEMENTS = 1 << 20  # corner values per stamping chunk (8 MB per float64 array)
_BAND_ELEMENTS = 1 << 23  # texels per row band of the accumulator (64 MB as float64)


# ----------------------------------------------------------------------------- raster grid


def raster_shape(size_mm: tuple[float, float], texel_mm: float) -> tuple[int, int]:
    """Shape ``(ny, nx)`` of the raster of a pattern of extent ``size_mm``.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y) in mm.
    texel_mm : float
        Requested texel size (mm); the effective texel is ``size / n``.

    Returns
    -------
    (int, int)
        ``(round(size_y / texel_mm), round(size_x / texel_mm))``, each at least 1.

    Raises
    ------
    ValueError
        If ``texel_mm`` is not a finite positive number or the raster would
        exceed :data:`MAX_TEXELS`.
    """
    t = real("rasterize.texel_mm", texel_mm, unit="mm", gt=0.0)
    sx, sy = size_mm
    nx = max(1, round(sx / t))
    ny = max(1, round(sy / t))
    if nx * ny > MAX_TEXELS:
        raise ValueError(
            f"rasterize.texel_mm={texel_mm!r} is out of range: it gives {ny} x {nx} texels for "
            f"size_mm={size_mm}; allowed at most {MAX_TEXELS} texels "
            f"(texel_mm >= {math.sqrt(sx * sy / MAX_TEXELS):.3g} mm)"
        )
    return ny, nx


def texel_centers_mm(
    size_mm: tuple[float, float], texel_mm: float
) -> tuple[FloatArray, FloatArray]:
    """Coordinates of the texel centres of a raster (see :mod:`fslab.render.patterns`).

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y) in mm, centred on the origin.
    texel_mm : float
        Requested texel size (mm).

    Returns
    -------
    x : ndarray, shape (nx,)
        x of the centre of column ``j`` (mm), increasing.
    y : ndarray, shape (ny,)
        y of the centre of row ``i`` (mm), increasing: row 0 is the lowest y.
    """
    ny, nx = raster_shape(size_mm, texel_mm)
    sx, sy = size_mm
    x = -sx / 2 + (np.arange(nx, dtype=np.float64) + 0.5) * (sx / nx)
    y = -sy / 2 + (np.arange(ny, dtype=np.float64) + 0.5) * (sy / ny)
    return x, y


# ----------------------------------------------------------------------------- disc coverage


def _corner_areas(
    edges: FloatArray, r: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per-edge terms of the disc-quadrant area (see :func:`_disc_patch_coverage`).

    Parameters
    ----------
    edges : ndarray, shape (k, m)
        Texel-edge coordinates relative to each disc centre (mm).
    r : ndarray, shape (k, 1)
        Disc radii (mm).

    Returns
    -------
    sign, u, g, w : ndarray, shape (k, m)
        ``sign(e)``, ``u = min(|e|, r)``, ``g = G(u)`` and
        ``w = u * x_u - G(x_u)`` with ``x_u = sqrt(r^2 - u^2)``, where
        ``G(x) = integral_0^x sqrt(r^2 - t^2) dt``.
    """
    r2 = r * r
    u = np.minimum(np.abs(edges), r)
    root = np.sqrt(np.maximum(r2 - u * u, 0.0))  # x_u = sqrt(r^2 - u^2)
    asin_u = np.arcsin(np.clip(u / r, 0.0, 1.0))
    g = 0.5 * (u * root + r2 * asin_u)
    # G(x_u) = 0.5 * (x_u * u + r^2 * asin(x_u / r)), asin(x_u / r) = pi/2 - asin(u / r)
    w = u * root - 0.5 * (root * u + r2 * (0.5 * np.pi - asin_u))
    return np.sign(edges), u, g, w


def _disc_patch_coverage(x_edges: FloatArray, y_edges: FloatArray, r: FloatArray) -> FloatArray:
    """Exact areas of disc-texel intersections over per-disc texel patches.

    The area of a disc of radius ``r`` (centred at 0) inside the corner
    rectangle ``0 <= X <= a, 0 <= Y <= b`` (``a, b >= 0``, clipped to ``r``) is
    ``Q(a, b) = a b`` if ``a^2 + b^2 <= r^2``, else
    ``b x_b + G(a) - G(x_b)`` with ``x_b = sqrt(r^2 - b^2)``. With the signed
    version ``Q_s(a, b) = sign(a) sign(b) Q(|a|, |b|)`` (an antiderivative of
    the disc's indicator in both variables), a texel's area is the
    inclusion-exclusion of ``Q_s`` over its four corners.

    Parameters
    ----------
    x_edges : ndarray, shape (k, mx + 1)
        Column-edge x coordinates relative to each disc centre (mm).
    y_edges : ndarray, shape (k, my + 1)
        Row-edge y coordinates relative to each disc centre (mm).
    r : ndarray, shape (k,)
        Disc radii (mm).

    Returns
    -------
    ndarray, shape (k, my, mx)
        Intersection areas (mm^2).
    """
    rr = r[:, None]
    sa, ua, ga, _ = _corner_areas(x_edges, rr)
    sb, ub, _, wb = _corner_areas(y_edges, rr)
    a = ua[:, None, :]
    b = ub[:, :, None]
    inside = a * a + b * b <= (rr * rr)[:, :, None]
    q = np.where(inside, a * b, wb[:, :, None] + ga[:, None, :])
    q *= sb[:, :, None] * sa[:, None, :]
    return q[:, 1:, 1:] - q[:, :-1, 1:] - q[:, 1:, :-1] + q[:, :-1, :-1]


def _disc_coverage(
    centers_mm: FloatArray,
    radii_mm: FloatArray,
    size_mm: tuple[float, float],
    shape: tuple[int, int],
) -> NDArray[np.float32]:
    """Rasterise non-overlapping discs as exact texel coverage fractions.

    Parameters
    ----------
    centers_mm : ndarray, shape (n, 2)
        Disc centres (x, y) in mm.
    radii_mm : ndarray, shape (n,)
        Disc radii (mm), > 0. The discs must not overlap (coverages add).
    size_mm : (float, float)
        Raster extent, centred on the origin (mm).
    shape : (int, int)
        Raster shape ``(ny, nx)`` (the convention of :mod:`fslab.render.patterns`).

    Returns
    -------
    ndarray, shape (ny, nx), float32
        Fraction of each texel covered by discs, in [0, 1]; discs are clipped
        at the raster edge.
    """
    ny, nx = shape
    sx, sy = size_mm
    tx, ty = sx / nx, sy / ny
    out = np.zeros((ny, nx), dtype=np.float32)
    if len(radii_mm) == 0:
        return out
    cx = np.asarray(centers_mm[:, 0], dtype=np.float64)
    cy = np.asarray(centers_mm[:, 1], dtype=np.float64)
    r = np.asarray(radii_mm, dtype=np.float64)
    rmax = float(r.max())
    mx = math.ceil(2 * rmax / tx) + 1  # texels a patch spans, whatever its alignment
    my = math.ceil(2 * rmax / ty) + 1
    j0 = np.floor((cx - r + sx / 2) / tx).astype(np.int64)
    i0 = np.floor((cy - r + sy / 2) / ty).astype(np.int64)
    keep = (j0 < nx) & (j0 + mx > 0) & (i0 < ny) & (i0 + my > 0)
    order = np.flatnonzero(keep)[np.argsort(i0[keep], kind="stable")]
    cx, cy, r, j0, i0 = cx[order], cy[order], r[order], j0[order], i0[order]
    texel_area = tx * ty
    kx = np.arange(mx + 1)
    ky = np.arange(my + 1)
    chunk = max(1, _PATCH_ELEMENTS // ((mx + 1) * (my + 1)))
    band = max(my, min(max(256, 4 * my), _BAND_ELEMENTS // nx))
    for r0 in range(0, ny, band):
        r1 = min(ny, r0 + band)
        lo = int(np.searchsorted(i0, r0 - my, side="right"))  # patches reaching row r0
        hi = int(np.searchsorted(i0, r1, side="left"))  # patches starting before r1
        if hi <= lo:
            continue
        acc = np.zeros((r1 - r0) * nx, dtype=np.float64)
        for c0 in range(lo, hi, chunk):
            s = slice(c0, min(hi, c0 + chunk))
            cols = j0[s, None] + kx  # (k, mx + 1) column-edge indices
            rows = i0[s, None] + ky  # (k, my + 1) row-edge indices
            area = _disc_patch_coverage(
                -sx / 2 + cols * tx - cx[s, None], -sy / 2 + rows * ty - cy[s, None], r[s]
            )
            cols, rows = cols[:, :-1], rows[:, :-1]
            ok = ((rows >= r0) & (rows < r1))[:, :, None] & ((cols >= 0) & (cols < nx))[:, None, :]
            flat = (rows - r0)[:, :, None] * nx + cols[:, None, :]
            acc += np.bincount(flat[ok], weights=area[ok], minlength=acc.size)
        acc /= texel_area
        np.clip(acc, 0.0, 1.0, out=acc)
        out[r0:r1] = acc.reshape(r1 - r0, nx)
    return out


# ----------------------------------------------------------------------------- scene-file form


def _to_config(kind: str, pattern: DataclassInstance) -> dict[str, Any]:
    """``{"kind": kind, **fields}`` of a pattern, the inverse of ``pattern_from_config``."""
    fields = {f.name: getattr(pattern, f.name) for f in dataclasses.fields(pattern)}
    return {"kind": kind, **fields}
