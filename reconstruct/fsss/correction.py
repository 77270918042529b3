r"""Exact FS-SS ray geometry and the finite-amplitude (nonlinear) correction.

Float64 3-D Snell traces through the stack of :class:`FSSSGeometry`
(conventions of :mod:`fslab.reconstruct.fsss`): the landing point of a camera
ray on the pattern plane (:func:`_trace_landing`), the exact apparent
displacement of an ideal PIV over a known interface (:func:`_forward_displacement`,
the truth of the tests), and the inversion of that geometry that corrects the
linear FS-SS height (:func:`correct_height`).

Finite-amplitude (nonlinear) correction
---------------------------------------
The linear relation attributes the slope to the sample node r.  In truth the
measurement ray that produced the vector at r is the ray of image position
p = r + c δr (c = 1, ½, 0 for vectors at the reference, midpoint or
measurement position), and it crosses the interface at
x_s = p (1 − (T + h(x_s))/L) — displaced by about c δr (≈ 1 mm for the
thesis wave) and scaled toward the camera axis by the perspective factor.
Linearisation also drops the slope nonlinearity of Snell's law and the
variation of the liquid depth h = h_p + η along the wave.
:func:`~fslab.reconstruct.fsss.height.fsss_height` with
``finite_amplitude_correction=True`` inverts the exact ray geometry instead,
pulling the data back to every output node x, a true horizontal position on
the interface: the sample node scaled about the camera axis by
1 − (T + h_p)/L (:func:`interface_scale`), where the sample node's ray crosses
the interface at rest, so that the nodes cover what the camera sees of the
interface and each sees its data near its own sample node:

1. with the current height estimate h(x), the ray from the pinhole through
   the interface point (x, T + h(x)) has P₀ = p = x L / (L − T − h(x));
2. solve r + c δr(r) = p for the sample position r (fixed point, δr
   interpolated by bicubic splines), giving δr and q = p − δr;
3. the pattern point seen is M = F_flat(q), the exact landing of the
   reference pixel q through the flat stack;
4. the refracted ray goes from (x, T + h) to M: its angle γ₂ in the liquid
   follows from |M − x| = h tan γ₂ + Σ t_i tan γ_i (Newton), its direction t
   from M − x; the incident direction d is the camera ray to p;
5. vector Snell n₁ d × N = n₂ t × N gives the normal N ∥ n₁ d − n₂ t and
   ∂h/∂x = −N_x / N_z, ∂h/∂y = −N_y / N_z exactly;
6. integrate, fix the constant (``level``: :mod:`fslab.reconstruct.fsss.level`; by
   default the mean h_p over the valid nodes), repeat from 1 until the
   height changes by less than ``tol_mm``.

The only approximation left is the discretisation (interpolation and
integration) and whatever error the measured δr carries.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

from fslab.reconstruct.fsss.geometry import P_OFFSET, FSSSGeometry, SamplePosition
from fslab.reconstruct.integration import IntegrationMethod, integrate_gradient

__all__ = ["CorrectedHeight", "HeightFunction", "correct_height", "interface_scale"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
HeightFunction = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]
"""``f(x_mm, y_mm) -> (h_mm, dh/dx, dh/dy)``: liquid thickness and its gradient."""


# --------------------------------------------------------------------------------------
# exact ray geometry (shared by the forward model and the nonlinear correction)
# --------------------------------------------------------------------------------------


def _lateral_travel(
    sin2: FloatArray, h_mm: FloatArray, geometry: FSSSGeometry
) -> tuple[FloatArray, FloatArray]:
    """Lateral distance from the interface to z = 0 and its derivative in sin γ₂.

    Parameters
    ----------
    sin2 : ndarray
        sin γ₂ of the ray in the liquid (angle from the vertical), ≥ 0.
    h_mm : ndarray
        Liquid thickness crossed, mm.

    Returns
    -------
    dist, ddist : ndarray
        Lateral travel (mm) and d(dist)/d(sin γ₂) (mm); NaN beyond total
        internal reflection in a layer.
    """
    n2 = geometry.index_liquid
    c2 = np.sqrt(np.where(np.abs(sin2) < 1.0, 1.0 - sin2**2, np.nan))
    dist = h_mm * sin2 / c2
    ddist = h_mm / c2**3
    for layer in geometry.layers_below:
        ratio = n2 / layer.index
        s = ratio * sin2
        c = np.sqrt(np.where(np.abs(s) < 1.0, 1.0 - s**2, np.nan))
        dist = dist + layer.thickness_mm * s / c
        ddist = ddist + layer.thickness_mm * ratio / c**3
    return dist, ddist


def _trace_landing(
    px: FloatArray,
    py: FloatArray,
    geometry: FSSSGeometry,
    height_fn: HeightFunction | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Exact landing point on z = 0 of camera rays (float64 Snell trace).

    Parameters
    ----------
    px, py : ndarray, same shape
        P₀ of the rays: where each would land without any interface, mm.
    geometry : FSSSGeometry
    height_fn : callable, optional
        ``f(x, y) -> (h, dh/dx, dh/dy)`` for the liquid thickness; ``None``
        is the flat interface at ``geometry.mean_height_mm``.

    Returns
    -------
    x, y : ndarray
        Landing points, mm (NaN on total internal reflection).
    """
    ell = geometry.camera_distance_mm
    t_below = geometry.stack_thickness_mm
    n1, n2 = geometry.index_above, geometry.index_liquid
    px = np.asarray(px, dtype=np.float64)
    py = np.asarray(py, dtype=np.float64)
    if height_fn is None:
        h = np.full(px.shape, geometry.mean_height_mm)
        hx = np.zeros(px.shape)
        hy = np.zeros(px.shape)
        xs, ys = px * (1.0 - (t_below + h) / ell), py * (1.0 - (t_below + h) / ell)
    else:
        z = np.full(px.shape, t_below + geometry.mean_height_mm)
        for _ in range(100):
            xs, ys = px * (1.0 - z / ell), py * (1.0 - z / ell)
            h, hx, hy = (np.asarray(a, dtype=np.float64) for a in height_fn(xs, ys))
            z_new = t_below + h
            done = np.nanmax(np.abs(z_new - z), initial=0.0) < 1e-13
            z = z_new
            if done:
                break
        else:
            raise RuntimeError("ray/interface intersection did not converge")
        xs, ys = px * (1.0 - z / ell), py * (1.0 - z / ell)
        h, hx, hy = (np.asarray(a, dtype=np.float64) for a in height_fn(xs, ys))
    d = np.stack([px, py, np.full(px.shape, -ell)])
    d /= np.linalg.norm(d, axis=0)
    nrm = np.stack([-hx, -hy, np.ones(px.shape)])
    nrm /= np.linalg.norm(nrm, axis=0)
    eta = n1 / n2
    cos_i = -np.sum(d * nrm, axis=0)
    k = 1.0 - eta**2 * (1.0 - cos_i**2)
    root = np.sqrt(np.where(k >= 0, k, np.nan))
    t = eta * d + (eta * cos_i - root) * nrm
    t_h = np.hypot(t[0], t[1])
    sin2 = t_h / np.linalg.norm(t, axis=0)
    dist, _ = _lateral_travel(sin2, h, geometry)
    with np.errstate(invalid="ignore", divide="ignore"):
        ux = np.where(t_h > 0, t[0] / t_h, 0.0)
        uy = np.where(t_h > 0, t[1] / t_h, 0.0)
    return xs + dist * ux, ys + dist * uy


def _forward_displacement(
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    geometry: FSSSGeometry,
    height_fn: HeightFunction,
    *,
    sample_position: SamplePosition = "midpoint",
    tol_mm: float = 1e-12,
    max_iter: int = 200,
) -> tuple[FloatArray, FloatArray]:
    """Exact apparent displacement δr of an ideal PIV, on a grid (test truth).

    For every node r the reference position q and the measurement position p
    (both P₀, mm) that see the same pattern point are found with
    p = r + c δr, q = r − (1 − c) δr (c = 1, ½, 0 for ``"reference"``,
    ``"midpoint"``, ``"measurement"``) by solving
    F_wave(p) = F_flat(q) with exact 3-D Snell traces (:func:`_trace_landing`)
    and the fixed-point step δr ← δr − G / (1 − D/L).

    Parameters
    ----------
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
        Node positions (P₀), mm.
    geometry : FSSSGeometry
        Flat reference at ``mean_height_mm``.
    height_fn : callable
        Measured interface, ``f(x, y) -> (h, dh/dx, dh/dy)``.
    sample_position : {"reference", "midpoint", "measurement"}

    Returns
    -------
    dx_mm, dy_mm : ndarray, shape (ny, nx)
        δr = p − q, mm.

    Raises
    ------
    RuntimeError
        If the fixed point does not converge (caustics: several pattern
        points per pixel).
    """
    c = P_OFFSET[sample_position]
    xx, yy = np.meshgrid(np.asarray(x_mm, float), np.asarray(y_mm, float))
    scale = 1.0 - geometry.apparent_depth_shift_mm / geometry.camera_distance_mm
    ddx = np.zeros_like(xx)
    ddy = np.zeros_like(yy)
    for _ in range(max_iter):
        wx, wy = _trace_landing(xx + c * ddx, yy + c * ddy, geometry, height_fn)
        fx, fy = _trace_landing(xx - (1 - c) * ddx, yy - (1 - c) * ddy, geometry)
        gx, gy = wx - fx, wy - fy
        ddx = ddx - gx / scale
        ddy = ddy - gy / scale
        if max(np.nanmax(np.abs(gx)), np.nanmax(np.abs(gy))) < tol_mm:
            return ddx, ddy
    raise RuntimeError("exact displacement did not converge (caustics?)")


# --------------------------------------------------------------------------------------
# nonlinear correction
# --------------------------------------------------------------------------------------


def _pad_odd(a: FloatArray, n: int) -> FloatArray:
    """Pad by odd reflection about the edge values (linear continuation)."""
    out = a
    for axis in (0, 1):
        m = min(n, out.shape[axis] - 1)
        out = np.pad(
            out,
            [(m, m) if ax == axis else (0, 0) for ax in (0, 1)],
            mode="reflect",
            reflect_type="odd",
        )
    return out


def _spline(values: FloatArray, x: FloatArray, y: FloatArray) -> RectBivariateSpline:
    pad = 3
    v = _pad_odd(values, pad)
    my = (v.shape[0] - values.shape[0]) // 2
    mx = (v.shape[1] - values.shape[1]) // 2
    dxs, dys = x[1] - x[0], y[1] - y[0]
    xe = x[0] + dxs * np.arange(-mx, x.size + mx)
    ye = y[0] + dys * np.arange(-my, y.size + my)
    if dxs < 0:
        xe, v = xe[::-1], v[:, ::-1]
    if dys < 0:
        ye, v = ye[::-1], v[::-1, :]
    return RectBivariateSpline(ye, xe, v, kx=3, ky=3)


def _fill_nearest(a: FloatArray, valid: BoolArray) -> FloatArray:
    if valid.all():
        return a
    idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
    return np.asarray(a[tuple(idx)], dtype=np.float64)


def _exact_gradient(
    h_mm: FloatArray,
    xx: FloatArray,
    yy: FloatArray,
    spl_x: RectBivariateSpline,
    spl_y: RectBivariateSpline,
    geometry: FSSSGeometry,
    c: float,
    supported: Callable[[FloatArray, FloatArray], BoolArray],
) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Exact gradient at interface points (xx, yy) given the liquid depth there.

    Steps 1–5 of the correction in the module docstring; all inputs 1-D over
    the valid nodes. Also returns ``supported(rx, ry)`` at the sample positions found:
    False where the ray of the interface point falls off the measured field (its
    gradient comes from the splines' extrapolation).
    """
    ell = geometry.camera_distance_mm
    n1, n2 = geometry.index_above, geometry.index_liquid
    z_s = geometry.stack_thickness_mm + h_mm
    f = ell / (ell - z_s)
    px, py = xx * f, yy * f
    rx, ry = px.copy(), py.copy()
    # r + c δr(r) = p; contracts while c |∇δr| < 1 (no caustic); points that do
    # not settle are returned as NaN (excluded from the integration).
    change = np.full(px.shape, np.inf)
    for _ in range(100):
        ddx, ddy = spl_x.ev(ry, rx), spl_y.ev(ry, rx)
        rx_new, ry_new = px - c * ddx, py - c * ddy
        change = np.maximum(np.abs(rx_new - rx), np.abs(ry_new - ry))
        rx, ry = rx_new, ry_new
        if np.max(change, initial=0.0) < 1e-11:
            break
    ddx, ddy = spl_x.ev(ry, rx), spl_y.ev(ry, rx)
    unsettled = ~(change < 1e-8)
    ddx[unsettled] = np.nan
    on_field = supported(rx, ry)
    mx, my = _trace_landing(px - ddx, py - ddy, geometry)
    ux, uy = mx - xx, my - yy
    u = np.hypot(ux, uy)
    # sin γ₂ from the lateral travel: Newton from the paraxial guess (convex f).
    h_eq = h_mm + sum(lay.thickness_mm * n2 / lay.index for lay in geometry.layers_below)
    s_max = min([1.0] + [lay.index / n2 for lay in geometry.layers_below])
    s = np.minimum(u / h_eq, 0.999999 * s_max)
    for _ in range(50):
        dist, ddist = _lateral_travel(s, h_mm, geometry)
        step = (dist - u) / ddist
        s = np.clip(s - step, 0.0, 0.999999 * s_max)
        if np.nanmax(np.abs(step), initial=0.0) < 1e-15:
            break
    with np.errstate(invalid="ignore", divide="ignore"):
        ex = np.where(u > 0, ux / u, 0.0)
        ey = np.where(u > 0, uy / u, 0.0)
    cz = np.sqrt(1.0 - s**2)
    tx, ty, tz = s * ex, s * ey, -cz
    dn = np.sqrt(px**2 + py**2 + ell**2)
    dxv, dyv, dzv = px / dn, py / dn, -ell / dn
    nx_, ny_, nz_ = n1 * dxv - n2 * tx, n1 * dyv - n2 * ty, n1 * dzv - n2 * tz
    return -nx_ / nz_, -ny_ / nz_, on_field


def interface_scale(geometry: FSSSGeometry) -> float:
    """1 − (T + h_p)/L: where the camera ray of a pattern-plane point (its P₀) crosses the
    flat interface at rest, as a fraction of that point's distance from the axis.

    The correction's output nodes are the sample nodes scaled by it (about the camera
    axis): the interface points that the sample nodes' rays cross, so that they cover
    what the camera sees of the interface, node for node.
    """
    top = geometry.stack_thickness_mm + geometry.mean_height_mm
    return 1.0 - top / geometry.camera_distance_mm


class CorrectedHeight(NamedTuple):
    """Output of :func:`correct_height`."""

    height_mm: FloatArray
    gradient_x: FloatArray
    gradient_y: FloatArray
    x_mm: FloatArray
    """Node coordinates on the interface, mm: the sample nodes' x times :func:`interface_scale`."""
    y_mm: FloatArray
    history_mm: tuple[float, ...]
    converged: bool
    outside: BoolArray


def correct_height(
    h_mm: FloatArray,
    dx_mm: FloatArray,
    dy_mm: FloatArray,
    valid: BoolArray,
    x_mm: FloatArray,
    y_mm: FloatArray,
    geometry: FSSSGeometry,
    *,
    spacing_mm: tuple[float, float],
    sample_position: SamplePosition,
    max_iter: int,
    tol_mm: float,
    method: IntegrationMethod,
    level: Callable[[FloatArray], FloatArray] | None = None,
) -> CorrectedHeight:
    """Finite-amplitude correction of an FS-SS height map (steps 1–6 of the module docstring).

    A node whose interface point is seen by a ray whose sample position r lies off the
    measured field (more than half a step beyond the outermost vectors, or nearest to a
    node with no valid vector) has no measured slope: its height is extrapolated, and it
    is masked in the result (``outside``). Such nodes still take part in the
    integration, so the level (the mean of h − h_p over the valid nodes) is the same
    whether they are masked or not. The output nodes are the sample nodes scaled by
    :func:`interface_scale`, so the ray of a node comes back to its own sample node at
    rest (p = x L / (L − z)); the wave's depth change and c δr move it off that.

    Parameters
    ----------
    h_mm : ndarray, shape (ny, nx)
        Starting liquid thickness (the linear FS-SS height), mm.
    dx_mm, dy_mm : ndarray, shape (ny, nx)
        Apparent displacement δr, mm; NaN where ``valid`` is False.
    valid : ndarray of bool, shape (ny, nx)
        Valid vectors.
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
        Uniform node coordinates, mm.
    geometry : FSSSGeometry
    spacing_mm : (dy, dx)
        Signed node steps, mm.
    sample_position : {"reference", "midpoint", "measurement"}
        Where each vector sits.
    max_iter : int
        Maximum iterations (>= 1).
    tol_mm : float
        Stop when max |Δh| between iterations is below this, mm.
    method : {"lsq", "spectral"}
        Integration.
    level : callable, optional
        Fixes the constant of every integration (the thickness with mean h_p over the
        valid nodes in, the levelled thickness out: :mod:`fslab.reconstruct.fsss.level`);
        default the mean h_p over the valid nodes.

    Returns
    -------
    CorrectedHeight
        ``height_mm``, ``gradient_x``, ``gradient_y`` (ny, nx): the corrected thickness
        and the gradient integrated last; ``x_mm``, ``y_mm``: the output nodes on the
        interface (``x_mm``, ``y_mm`` times :func:`interface_scale`), and:
    history_mm : tuple of float
        Max |Δh| of every iteration, mm.
    converged : bool
        Whether the last change was below ``tol_mm``.
    outside : ndarray of bool, shape (ny, nx)
        Valid nodes masked (NaN in ``height_mm`` and the gradients) because their
        sample position lies off the measured field in the last iteration.
    """
    ny, nx = dx_mm.shape
    if nx < 4 or ny < 4:
        raise ValueError(
            f"grid {ny} x {nx}: the finite-amplitude correction needs at least 4 x 4 nodes"
        )
    h = h_mm
    h_p = geometry.mean_height_mm
    spl_x = _spline(_fill_nearest(dx_mm, valid), x_mm, y_mm)
    spl_y = _spline(_fill_nearest(dy_mm, valid), x_mm, y_mm)
    scale = interface_scale(geometry)
    x_out, y_out = x_mm * scale, y_mm * scale
    out_spacing = (spacing_mm[0] * scale, spacing_mm[1] * scale)
    xx, yy = np.meshgrid(x_out, y_out)
    c = P_OFFSET[sample_position]
    step_y, step_x = spacing_mm

    def supported(rx: FloatArray, ry: FloatArray) -> BoolArray:
        # each vector stands for its grid cell (half a step either way: its window, at
        # least a step wide, covers it); a sample position is on the measured field when
        # its nearest node is a valid one
        j = np.rint(np.nan_to_num((rx - x_mm[0]) / step_x, nan=-1.0))
        i = np.rint(np.nan_to_num((ry - y_mm[0]) / step_y, nan=-1.0))
        ok = (j >= 0) & (j <= nx - 1) & (i >= 0) & (i <= ny - 1)
        jj = np.clip(j, 0, nx - 1).astype(np.intp)
        ii = np.clip(i, 0, ny - 1).astype(np.intp)
        return np.asarray(ok & valid[ii, jj], dtype=bool)

    history: list[float] = []
    converged = False
    gx = gy = np.full(dx_mm.shape, np.nan)
    for _ in range(max_iter):
        gxv, gyv, on_field = _exact_gradient(h[valid], xx[valid], yy[valid], spl_x, spl_y,
                                             geometry, c, supported)
        gx = np.full(dx_mm.shape, np.nan)
        gy = np.full(dx_mm.shape, np.nan)
        gx[valid], gy[valid] = gxv, gyv
        h_new = integrate_gradient(gx, gy, spacing_mm=out_spacing, mask=valid,
                                   method=method) + h_p
        if level is not None:
            h_new = level(h_new)
        change = float(np.nanmax(np.abs(h_new - h)))
        history.append(change)
        h = h_new
        if change < tol_mm:
            converged = True
            break
    outside = np.zeros(valid.shape, dtype=bool)
    if history:
        outside[valid] = ~on_field
    h = np.where(outside, np.nan, h)
    gx = np.where(outside, np.nan, gx)
    gy = np.where(outside, np.nan, gy)
    return CorrectedHeight(h, gx, gy, x_out, y_out, tuple(history), converged, outside)
