"""The exact 2-D ray trace and the stereo pseudo-vector solve (thesis sec. 3 and ch. 4).

The numerical core (ray–surface crossing by a safeguarded Newton step, vector
Snell, a bracketed root find), the forward and inverse traces of a camera ray
through an interface z = h(x) (:func:`trace_2d`, :func:`apparent_position`,
:func:`apparent_displacement`), and the stereo solve of two cameras'
apparent displacements for the pseudo vector (:func:`pseudo_vector_2d`).
This trace is the reference every model of :mod:`fslab.reconstruct.models2d`
is checked against.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from fslab.reconstruct.models2d._base import _MAX_ITER, FloatArray, HeightFn, _index_ratio, _out
from fslab.reconstruct.models2d.settings import (
    _SAMPLE_W,
    Camera2D,
    SamplePosition,
    StereoSolve,
    Surface2D,
)
from fslab.validate import choice

__all__ = ["apparent_displacement", "apparent_position", "pseudo_vector_2d", "trace_2d"]

# --------------------------------------------------------------------------- numerical core


def _ray_ux(angle: FloatArray, distance: float, x_mm: FloatArray) -> FloatArray:
    """dx/dz of the camera ray through (x, 0) (x = x0 + ux z along the ray)."""
    if math.isinf(distance):
        return np.broadcast_to(np.tan(angle), np.broadcast(angle, x_mm).shape).copy()
    return (distance * np.sin(angle) - x_mm) / (distance * np.cos(angle))


def _intersect(
    x0: FloatArray,
    ux: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
) -> tuple[FloatArray, FloatArray]:
    """Crossing of the rays x = x0 + ux z with z = h(x): safeguarded Newton in z.

    Returns (x_c, z_c), mm, shape of the broadcast inputs; NaN where not found.
    """
    shape = np.broadcast(x0, ux).shape
    lo = np.broadcast_to(np.asarray(zmin, dtype=np.float64), shape).copy()
    hi = np.broadcast_to(np.asarray(zmax, dtype=np.float64), shape).copy()
    z = 0.5 * (lo + hi)
    scale = 1.0 + float(np.nanmax(np.abs(hi))) if hi.size else 1.0
    for _ in range(_MAX_ITER):
        x = x0 + ux * z
        f = z - height(x)
        df = 1.0 - slope(x) * ux
        above = f > 0
        hi = np.where(above, z, hi)
        lo = np.where(above, lo, z)
        with np.errstate(divide="ignore", invalid="ignore"):
            zn = z - f / df
        bad = ~((zn >= lo) & (zn <= hi))
        zn = np.where(bad, 0.5 * (lo + hi), zn)
        step = np.abs(zn - z)
        z = zn
        if not step.size or float(np.max(step)) <= 1e-14 * scale:
            break
    x = x0 + ux * z
    ok = np.abs(z - height(x)) <= 1e-9 * scale
    return np.where(ok, x, np.nan), np.where(ok, z, np.nan)


def _refract_land(
    xc: FloatArray, zc: FloatArray, ux: FloatArray, s: FloatArray, k: float
) -> FloatArray:
    """Snell (vector form) at the crossing for the downward ray of slope ux, then land on z = 0."""
    nd = np.sqrt(1.0 + ux * ux)
    dx, dz = -ux / nd, -1.0 / nd
    nn = np.sqrt(1.0 + s * s)
    nx, nz = -s / nn, 1.0 / nn
    cos_i = -(dx * nx + dz * nz)
    cos_t = np.sqrt(1.0 - k * k * (1.0 - cos_i * cos_i))
    tx = k * dx + (k * cos_i - cos_t) * nx
    tz = k * dz + (k * cos_i - cos_t) * nz
    return xc + tx * (zc / -tz)


def _landing(
    angle: FloatArray,
    distance: float,
    apparent_x: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
) -> FloatArray:
    ux = _ray_ux(angle, distance, apparent_x)
    xc, zc = _intersect(apparent_x, ux, height, slope, zmin, zmax)
    return _refract_land(xc, zc, ux, slope(xc), k)


def _solve_increasing(
    fun: Callable[[FloatArray], FloatArray],
    guess: FloatArray,
    width: FloatArray,
    *,
    xtol: float,
) -> FloatArray:
    """Vectorised Illinois regula falsi for increasing ``fun`` around ``guess`` ± ``width``."""
    lo, hi = guess - width, guess + width
    flo, fhi = fun(lo), fun(hi)
    for _ in range(30):  # expand the bracket where needed
        need_lo, need_hi = ~(flo <= 0), ~(fhi >= 0)
        if not (np.any(need_lo) or np.any(need_hi)):
            break
        width = 2.0 * width
        lo = np.where(need_lo, guess - width, lo)
        hi = np.where(need_hi, guess + width, hi)
        flo = np.where(need_lo, fun(lo), flo)
        fhi = np.where(need_hi, fun(hi), fhi)
    a, fa, b, fb = lo, flo, hi, fhi
    c_old = np.full_like(a, np.nan)
    c = 0.5 * (a + b)
    for _ in range(_MAX_ITER):
        with np.errstate(divide="ignore", invalid="ignore"):
            c = b - fb * (b - a) / (fb - fa)
        mid = 0.5 * (a + b)
        inside = (c - np.minimum(a, b)) * (np.maximum(a, b) - c) >= 0
        c = np.where(np.isfinite(c) & inside, c, mid)
        fc = fun(c)
        flip = fc * fb < 0
        a = np.where(flip, b, a)
        fa = np.where(flip, fb, 0.5 * fa)
        b, fb = c, fc
        conv = (np.abs(c - c_old) <= xtol) | (fc == 0) | (np.abs(b - a) <= xtol)
        if bool(np.all(conv | ~np.isfinite(c))):
            break
        c_old = c
    return c


def _flat_coeffs(
    angle: FloatArray, k: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(t, g, f̃, tan i_r) of a camera at angle a (radians): t = tan a, g = t − tan i_r,
    f̃ = −sec² i_r (1 − k cos a / cos i_r)."""
    r = np.arcsin(k * np.sin(angle))
    t, tr = np.tan(angle), np.tan(r)
    ft = -(1.0 - k * np.cos(angle) / np.cos(r)) / np.cos(r) ** 2
    return t, t - tr, ft, tr


# --------------------------------------------------------------------------- ray trace


def trace_2d(
    camera: Camera2D,
    apparent_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
) -> FloatArray:
    """Exact 2-D trace: where the camera ray aimed at (X, 0) lands through the interface.

    Parameters
    ----------
    camera : Camera2D
        Pinhole (or parallel projection).
    apparent_x_mm : array_like, shape (...)
        X, mm: the point of z = 0 the ray would hit without interface (it fixes
        the ray: through the pinhole and (X, 0); for a parallel camera the ray of
        direction (sin a, cos a) through (X, 0)).
    surface : Surface2D
        Interface z = h(x).
    n2 : float
        Index below the interface (> n1).
    n1 : float, optional
        Index above (1.0).

    Returns
    -------
    ndarray, shape (...)
        Landing x on z = 0, mm.  Crossing by a safeguarded Newton root find
        bracketed by [z_min, z_max], vector Snell with the normal (−h', 1).
    """
    k = _index_ratio(n1, n2)
    x = np.asarray(apparent_x_mm, dtype=np.float64)
    a = np.asarray(camera.angle_rad)
    land = _landing(a, camera.distance_mm, x, surface.height, surface.slope,
                    surface.z_min_mm, surface.z_max_mm, k)
    return _out(land)


def _sampled_apparent(
    angle: FloatArray,
    distance: float,
    sample_x: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
    w: float,
) -> tuple[FloatArray, FloatArray]:
    """Solve w X + (1 − w) L(X) = sample_x for X; return (X, x_p = L(X))."""
    sample_x = np.asarray(sample_x, dtype=np.float64)
    zmid = 0.5 * (np.asarray(zmin) + np.asarray(zmax))
    _t, g, _f, _tr = _flat_coeffs(np.asarray(angle), k)
    guess = np.broadcast_to(sample_x - (1.0 - w) * zmid * g, np.broadcast(sample_x, g, zmid).shape)
    width = np.broadcast_to(
        (1.0 - w) * np.asarray(zmax) * (np.abs(np.tan(angle)) + 0.5) + 0.5, guess.shape
    )
    if w == 1.0:
        xa = np.broadcast_to(sample_x, guess.shape).copy()
        return xa, _landing(angle, distance, xa, height, slope, zmin, zmax, k)

    def fun(xa: FloatArray) -> FloatArray:
        lx = _landing(angle, distance, xa, height, slope, zmin, zmax, k)
        return w * xa + (1.0 - w) * lx - sample_x

    xa = _solve_increasing(fun, guess.copy(), width.copy(), xtol=1e-12)
    return xa, _landing(angle, distance, xa, height, slope, zmin, zmax, k)


def apparent_position(
    camera: Camera2D,
    pattern_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
) -> FloatArray:
    """Inverse trace: where the camera sees the pattern point x_p (no-interface position X).

    Finds the camera ray (root find on its aim X, equivalently its angle) whose
    trace through the interface lands at x_p.

    Parameters
    ----------
    camera, surface, n2, n1
        As in :func:`trace_2d`.
    pattern_x_mm : array_like, shape (...)
        Pattern points x_p, mm.

    Returns
    -------
    ndarray, shape (...)
        Apparent positions X, mm; δ = X − x_p is the camera's apparent displacement.
    """
    k = _index_ratio(n1, n2)
    xa, _ = _sampled_apparent(
        np.asarray(camera.angle_rad), camera.distance_mm, np.asarray(pattern_x_mm, np.float64),
        surface.height, surface.slope, surface.z_min_mm, surface.z_max_mm, k, 0.0,
    )
    return _out(xa)


def apparent_displacement(
    camera: Camera2D,
    sample_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
    sample_position: SamplePosition = "reference",
) -> FloatArray:
    """Apparent displacement δ = X − x_p of the pattern, reported at given sample positions.

    Parameters
    ----------
    camera, surface, n2, n1
        As in :func:`trace_2d`.
    sample_x_mm : array_like, shape (...)
        Where δ is reported, mm: at the pattern point x_p (``"reference"``), at
        the apparent position X (``"measurement"``) or at (x_p + X)/2
        (``"midpoint"``, symmetric-deformation PIV).
    sample_position : {"reference", "midpoint", "measurement"}

    Returns
    -------
    ndarray, shape (...)
        δ, mm (flat interface: −h (tan a − tan i_r), away from the camera).
    """
    choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _index_ratio(n1, n2)
    xa, xp = _sampled_apparent(
        np.asarray(camera.angle_rad), camera.distance_mm, np.asarray(sample_x_mm, np.float64),
        surface.height, surface.slope, surface.z_min_mm, surface.z_max_mm, k,
        _SAMPLE_W[sample_position],
    )
    return _out(xa - xp)


# --------------------------------------------------------------------------- stereo solve


def _check_stereo_pair(camera1: Camera2D, camera2: Camera2D) -> None:
    """Two cameras at different angles (a stereo pair)."""
    if camera1.angle_deg == camera2.angle_deg:
        raise ValueError(f"camera2.angle_deg={camera2.angle_deg!r} is out of range: must differ "
                         f"from camera1.angle_deg={camera1.angle_deg!r} deg (a stereo pair)")


def _pseudo_vector(
    x: FloatArray,
    d1: FloatArray,
    d2: FloatArray,
    a1: FloatArray,
    a2: FloatArray,
    dist1: float,
    dist2: float,
    solve: str,
    w: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    def _dir(a: FloatArray, dist: float, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        if math.isinf(dist):
            return np.sin(a) + 0.0 * p, np.cos(a) + 0.0 * p
        return dist * np.sin(a) - p, dist * np.cos(a) + 0.0 * p

    def _meet(p1: FloatArray, p2: FloatArray) -> tuple[FloatArray, FloatArray]:
        # p1 + t1 v1 = p2 + t2 v2  ->  t1 = cross(p2 - p1, v2) / cross(v1, v2)
        vx1, vz1 = _dir(a1, dist1, p1)
        vx2, vz2 = _dir(a2, dist2, p2)
        t1 = ((p2 - p1) * vz2) / (vx1 * vz2 - vz1 * vx2)
        return p1 + t1 * vx1, t1 * vz1

    if solve == "linearised":
        vx1, vz1 = _dir(a1, dist1, x)
        vx2, vz2 = _dir(a2, dist2, x)
        r1, r2 = vx1 / vz1, vx2 / vz2
        dz = (d2 - d1) / (r1 - r2)
        return d1 + dz * r1, dz
    mx, mz = _meet(x + (1.0 - w) * d1, x + (1.0 - w) * d2)  # measurement rays
    if w == 0.0:
        return mx - x, mz
    rx, rz = _meet(x - w * d1, x - w * d2)  # reference rays
    return mx - rx, mz - rz


def pseudo_vector_2d(
    x_mm: ArrayLike,
    delta1_mm: ArrayLike,
    delta2_mm: ArrayLike,
    camera1: Camera2D,
    camera2: Camera2D,
    *,
    solve: StereoSolve = "exact",
    sample_position: SamplePosition = "reference",
) -> tuple[FloatArray, FloatArray]:
    """Stereo pseudo vector (dx, dz) from two cameras' apparent displacements (thesis fig. 3.5).

    Parameters
    ----------
    x_mm : array_like, shape (...)
        Grid point on z = 0 where both displacements are reported, mm.
    delta1_mm, delta2_mm : array_like, shape (...)
        Apparent displacements δ₁, δ₂ along x on z = 0, mm, of cameras 1 and 2.
    camera1, camera2 : Camera2D
        The two cameras (their angles must differ).
    solve : {"exact", "linearised"}
        ``"exact"``: camera c's measurement ray passes through
        q_c + δ_c and its reference ray through q_c = x − w δ_c (w = 0, ½, 1 for
        ``sample_position``); the pseudo vector is the meeting point of the
        measurement rays minus that of the reference rays (reference sampling:
        the lines from each pinhole through (x + δ_c, 0), eqs. 4.4–4.5).
        ``"linearised"``: δ_c = dx − dz (C_x − x)/C_z, the projection's gradient
        at (x, 0), as a one-step Soloff 4 × 3 solve; it overestimates (dx, dz) by
        C_z/(C_z − dz).  Both are identical for parallel cameras, where
        δ_c = dx − dz tan a_c.
    sample_position : {"reference", "midpoint", "measurement"}
        Where the displacements are reported (exact solve only).  Treating
        midpoint or measurement vectors as reference ones biases dz (−0.22 % and
        −0.44 % for the thesis flat); the ray-pair construction is not exact
        either (+0.21 %, +0.41 %): resample to reference points for an exact solve.

    Returns
    -------
    dx, dz : ndarray, shape (...)
        Pseudo vector, mm; dz > 0 when the pattern appears raised, dx > 0 toward +x.
    """
    choice("solve", solve, ("exact", "linearised"))
    choice("sample_position", sample_position, tuple(_SAMPLE_W))
    _check_stereo_pair(camera1, camera2)
    x, d1, d2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (x_mm, delta1_mm, delta2_mm))
    )
    dx, dz = _pseudo_vector(
        x, d1, d2, np.asarray(camera1.angle_rad), np.asarray(camera2.angle_rad),
        camera1.distance_mm, camera2.distance_mm, solve, _SAMPLE_W[sample_position],
    )
    return _out(dx), _out(dz)
