"""Exact 3-D Snell trace of the analytic interface (float64, numpy).

This is the ground truth: it never looks at the mesh. A ray from the camera
is intersected with the analytic height field z = h(x, y) by a safeguarded
Newton iteration, refracted with the analytic normal, then refracted through
the flat faces of the stack (glass plate, air gap) down to the pattern plane
z = 0. The mesh render is checked against it (see ``fslab.render.run``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render.surfaces import Surface
from fslab.sections import StackConfig

__all__ = ["TraceResult", "intersect_height_field", "refract", "trace_camera", "trace_rays"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def refract(
    d: FloatArray, n: FloatArray, eta: float | FloatArray
) -> tuple[FloatArray, BoolArray]:
    """Vector Snell's law.

    Parameters
    ----------
    d : ndarray, shape (N, 3)
        Unit incident directions.
    n : ndarray, shape (N, 3)
        Unit normals on the incident side (``d . n < 0``).
    eta : float or ndarray (N,)
        Ratio n_incident / n_transmitted.

    Returns
    -------
    t : ndarray, shape (N, 3)
        Unit refracted directions (NaN where totally reflected).
    tir : ndarray of bool, shape (N,)
        Total internal reflection.
    """
    cos_i = -np.einsum("ij,ij->i", d, n)
    eta_arr = np.broadcast_to(np.asarray(eta, dtype=np.float64), cos_i.shape)
    k = 1.0 - eta_arr**2 * (1.0 - cos_i**2)
    tir = k < 0
    sq = np.sqrt(np.where(tir, np.nan, k))
    t = eta_arr[:, None] * d + (eta_arr * cos_i - sq)[:, None] * n
    return t, tir


def intersect_height_field(
    origins: FloatArray,
    dirs: FloatArray,
    surface: Surface,
    z_range_mm: tuple[float, float],
    *,
    n_march: int = 24,
    max_iter: int = 60,
    tol_mm: float = 1e-11,
) -> FloatArray:
    """First intersection of downward rays with z = h(x, y).

    A coarse march brackets the first sign change of f(t) = z(t) - h(x(t), y(t))
    between the planes z = max h and z = min h, then a Newton iteration kept
    inside the bracket (bisection when it leaves it) converges to ``tol_mm``
    (each ray stops when it is there, or after ``max_iter`` steps: at once where a step
    leaves its t and bracket unchanged, as every later one would). Where min h = max h
    over the region the interface is the plane z = h there, met in one step.

    Parameters
    ----------
    origins, dirs : ndarray, shape (N, 3)
        Ray origins (above the surface) and unit directions with dz < 0.
    surface : Surface
    z_range_mm : (float, float)
        Lower and upper bound of h over the region of interest.

    Returns
    -------
    ndarray, shape (N, 3)
        Intersection points.
    """
    if z_range_mm[0] == z_range_mm[1]:  # a level interface over the footprint: a plane
        t = (z_range_mm[0] - origins[:, 2]) / dirs[:, 2]
        return origins + t[:, None] * dirs
    lo_z, hi_z = z_range_mm[0] - 1e-6, z_range_mm[1] + 1e-6
    # One contiguous column per coordinate: the loops below gather and combine 1-D arrays.
    ox, oy, oz = (np.ascontiguousarray(origins[:, k]) for k in range(3))
    dx, dy, dz = (np.ascontiguousarray(dirs[:, k]) for k in range(3))
    t0 = (hi_z - oz) / dz
    t1 = (lo_z - oz) / dz

    # Coarse march: first sign change, f(t0) >= 0 and f(t1) <= 0 by construction. Each
    # step looks only at the rays not bracketed yet, kept compacted.
    a = t0.copy()
    b = t1.copy()
    rays = np.arange(len(a))
    cols = (t0, t1 - t0, ox, oy, oz, dx, dy, dz)
    for s in np.linspace(0.0, 1.0, n_march + 1)[1:]:
        r0, span, rx, ry, rz, ex, ey, ez = cols
        t = r0 + s * span
        below = (rz + t * ez) - surface.height_mm(rx + t * ex, ry + t * ey) <= 0
        b[rays[below]] = t[below]
        above = ~below
        a[rays[above]] = t[above]
        rays = rays[above]
        if rays.size == 0:
            break
        cols = tuple(c[above] for c in cols)
    # Newton kept inside the bracket (bisection when it leaves it), on the rays not yet
    # within tol_mm of the surface, kept compacted like the march's. A ray whose step left
    # its state (t and the bracket) as it was would repeat that step to max_iter (a ray
    # that never meets the surface in its bracket, beyond the footprint where a lens drops
    # below its height range: a bracket of zero width): it stops there with the t it would
    # end with.
    t = 0.5 * (a + b)
    rays = np.arange(len(a))
    tr, ta, tb = t.copy(), a, b
    ray_cols: tuple[NDArray[np.float64], ...] = (ox, oy, oz, dx, dy, dz)
    for _ in range(max_iter):
        rx, ry, rz, ex, ey, ez = ray_cols
        px, py = rx + tr * ex, ry + tr * ey
        ft = (rz + tr * ez) - surface.height_mm(px, py)
        open_ = ~(np.abs(ft) < tol_mm)
        if not open_.all():
            t[rays[~open_]] = tr[~open_]
            rays = rays[open_]
            px, py, ft, tr, ta, tb = (c[open_] for c in (px, py, ft, tr, ta, tb))
            ray_cols = tuple(c[open_] for c in ray_cols)
            rx, ry, rz, ex, ey, ez = ray_cols
        if rays.size == 0:
            break
        pos = ft > 0
        na = np.where(pos, tr, ta)
        nb = np.where(pos, tb, tr)
        hx, hy = surface.gradient(px, py)
        dfdt = ez - hx * ex - hy * ey
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = tr - ft / dfdt
        bad = ~np.isfinite(tn) | (tn <= np.minimum(na, nb)) | (tn >= np.maximum(na, nb))
        nt = np.where(bad, 0.5 * (na + nb), tn)
        moving = ~((nt == tr) & (na == ta) & (nb == tb))
        tr, ta, tb = nt, na, nb
        if not moving.all():
            t[rays[~moving]] = tr[~moving]
            rays = rays[moving]
            tr, ta, tb = (c[moving] for c in (tr, ta, tb))
            ray_cols = tuple(c[moving] for c in ray_cols)
            if rays.size == 0:
                break
    t[rays] = tr
    return origins + t[:, None] * dirs


@dataclass(frozen=True)
class TraceResult:
    """Where rays land on the pattern plane.

    Attributes
    ----------
    landing_mm : ndarray, shape (N, 2)
        (x, y) on z = 0 through the interface (NaN where invalid).
    surface_mm : ndarray, shape (N, 3)
        Where the ray crosses the interface.
    tir : ndarray of bool, shape (N,)
        Total internal reflection somewhere on the path.
    outside : ndarray of bool, shape (N,)
        The ray misses the slab's top face or leaves through a wall.
    """

    landing_mm: FloatArray
    surface_mm: FloatArray
    tir: BoolArray
    outside: BoolArray

    @property
    def valid(self) -> BoolArray:
        """Rays that reach the pattern through the top face only."""
        return ~(self.tir | self.outside) & np.all(np.isfinite(self.landing_mm), axis=1)


def _inside(xy: FloatArray, footprint_mm: tuple[float, float]) -> BoolArray:
    return (np.abs(xy[:, 0]) <= footprint_mm[0] / 2) & (np.abs(xy[:, 1]) <= footprint_mm[1] / 2)


def trace_rays(
    origins: FloatArray,
    dirs: FloatArray,
    surface: Surface,
    stack: StackConfig,
) -> TraceResult:
    """Trace rays through the interface and the stack to z = 0.

    Parameters
    ----------
    origins, dirs : ndarray, shape (N, 3)
        Ray origins above the interface and unit directions (dz < 0).
    surface : Surface
        The analytic interface.
    stack : StackConfig
        Indices, footprint and flat faces below the interface.

    Returns
    -------
    TraceResult
    """
    z_range = surface.height_range_mm(stack.footprint_mm)
    p = intersect_height_field(origins, dirs, surface, z_range)
    outside = ~_inside(p[:, :2], stack.footprint_mm)
    hx, hy = surface.gradient(p[:, 0], p[:, 1])
    normal = np.stack([-hx, -hy, np.ones_like(hx)], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    d, tir = refract(dirs, normal, stack.index_above / stack.index)
    pos = p
    up = np.array([0.0, 0.0, 1.0])
    for plane in stack.planes():
        t = (plane.z_mm - pos[:, 2]) / d[:, 2]
        pos = pos + t[:, None] * d
        outside |= ~_inside(pos[:, :2], stack.footprint_mm)
        d, tir_k = refract(d, np.broadcast_to(up, d.shape), plane.index_above / plane.index_below)
        tir |= tir_k
    t = -pos[:, 2] / d[:, 2]
    landing = pos[:, :2] + t[:, None] * d[:, :2]
    if stack.kind == "solid":
        outside |= ~_inside(landing, stack.footprint_mm)
    with np.errstate(invalid="ignore"):
        outside |= ~(d[:, 2] < 0)
    landing = np.where((tir | outside)[:, None], np.nan, landing)
    return TraceResult(landing_mm=landing, surface_mm=p, tir=tir, outside=outside)


def trace_camera(
    camera: PinholeCamera,
    surface: Surface,
    stack: StackConfig,
    *,
    reference: PinholeCamera | None = None,
    rows_per_chunk: int = 256,
    landing_only: bool = False,
) -> dict[str, NDArray[Any]]:
    """Exact per-pixel truth for one camera (central ray of every pixel).

    ``reference`` is the camera the reference image was taken with, when it moved
    before the measurement (default ``camera``): ``landing_flat_mm`` and ``disp_px``
    are then its pixels'.

    Returns
    -------
    dict
        ``landing_mm`` (H, W, 2) through the interface, ``landing_flat_mm``
        (H, W, 2) without it, ``surface_mm`` (H, W, 3) crossing point,
        ``disp_px`` (H, W, 2) = p - q: the pixel p minus the reference pixel q
        that sees the same pattern point (sampled at the measurement pixel p),
        ``valid``, ``tir``, ``outside``, ``caustic`` (H, W) bool masks, where
        ``caustic`` marks pixels whose pixel-to-pattern Jacobian changes sign
        relative to the interface-free view (rays cross).  With ``landing_only``
        just ``landing_mm`` and ``disp_px`` (the same values), at about half the
        cost and memory: what a reference through a flat interface needs.
    """
    h, w = camera.height_px, camera.width_px
    ref = camera if reference is None else reference
    landing = np.empty((h, w, 2))
    disp = np.empty((h, w, 2))
    if not landing_only:
        surf = np.empty((h, w, 3))
        tir = np.empty((h, w), dtype=bool)
        outside = np.empty((h, w), dtype=bool)
        own_flat = np.empty((h, w, 2))  # camera.intersect_plane(u, v, 0), from the same rays
        flat = own_flat if ref is camera else np.empty((h, w, 2))
    c = camera.centre_mm
    for r0 in range(0, h, rows_per_chunk):  # each chunk's rays and results, then the next
        r1 = min(h, r0 + rows_per_chunk)
        cols, rows_ = np.meshgrid(np.arange(w, dtype=np.float64),
                                  np.arange(r0, r1, dtype=np.float64))
        u, v = cols.ravel(), rows_.ravel()
        dirs = camera.ray_directions(u, v)
        origins = np.broadcast_to(c, dirs.shape)
        res = trace_rays(np.ascontiguousarray(origins), dirs, surface, stack)
        rows = (r1 - r0, w)
        landing[r0:r1] = res.landing_mm.reshape(*rows, 2)
        q = ref.project(np.concatenate([res.landing_mm, np.zeros((len(u), 1))], axis=1))
        disp[r0:r1] = (np.stack([u, v], axis=-1) - q).reshape(*rows, 2)
        if landing_only:
            continue
        surf[r0:r1] = res.surface_mm.reshape(*rows, 3)
        tir[r0:r1] = res.tir.reshape(rows)
        outside[r0:r1] = res.outside.reshape(rows)
        t = (0.0 - c[2]) / dirs[:, 2]
        own_flat[r0:r1] = (c[:2] + t[:, None] * dirs[:, :2]).reshape(*rows, 2)
        if ref is not camera:
            flat[r0:r1] = ref.intersect_plane(u, v, 0.0).reshape(*rows, 2)
    if landing_only:
        return {"landing_mm": landing, "disp_px": disp}
    caustic = _jacobian_sign_flip(landing, own_flat)  # rays that cross, this camera's own
    valid = ~(tir | outside | caustic) & np.all(np.isfinite(landing), axis=2)
    return {
        "landing_mm": landing,
        "landing_flat_mm": flat,
        "surface_mm": surf,
        "disp_px": disp,
        "valid": valid,
        "tir": tir,
        "outside": outside,
        "caustic": caustic,
    }


def _jacobian_sign_flip(landing: FloatArray, flat: FloatArray) -> BoolArray:
    """Pixels where det d(x, y)/d(u, v) has the opposite sign (or is 0) vs the flat view."""

    def det(m: FloatArray) -> FloatArray:
        xu = np.gradient(m[..., 0], axis=1)
        xv = np.gradient(m[..., 0], axis=0)
        yu = np.gradient(m[..., 1], axis=1)
        yv = np.gradient(m[..., 1], axis=0)
        return xu * yv - xv * yu

    with np.errstate(invalid="ignore"):
        flip = det(landing) * det(flat) <= 0
    return flip & np.all(np.isfinite(landing), axis=2)
