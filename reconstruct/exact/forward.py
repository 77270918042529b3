"""The forward model of the inversion: a camera ray, refracted at the surface, lands on z = 0.

A ray leaves ``origin`` along the unit ``direction`` (downward), crosses the
interface ``z = h(x, y)`` at ``s = origin + t direction``, refracts there
(vector Snell law, normal from the surface slope ``g = grad h``), goes down
through the liquid to its bottom at ``z = base`` and through the flat layers
below (glass, air gap: the horizontal direction is kept, ``n sin psi`` is
invariant), and lands at ``L`` on the pattern plane. Pure numpy, vectorised
over rays; float64 throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fslab.reconstruct.exact.spline import Basis, SplineGrid

__all__ = ["Crossing", "Optics", "crossing", "landing", "landing_partials"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: Finite-difference steps of the local partials (mm along the ray, slope, index):
#: central differences, so the truncation error is ~step**2 times a third derivative
#: of the landing point, far below 1e-9 mm for these surfaces.
_STEP_T_MM = 1e-3
_STEP_SLOPE = 1e-6
_STEP_INDEX = 1e-6


@dataclass(frozen=True)
class Optics:
    """The media a ray crosses: above the interface, the liquid, the flat layers below.

    Parameters
    ----------
    index_above, index_liquid : float
        Indices above and below the interface.
    base_mm : float
        Height of the liquid's bottom above the pattern (0 for a solid on it).
    layers_below : tuple of (thickness_mm, index)
        Flat layers between the liquid and the pattern, top to bottom.
    """

    index_above: float
    index_liquid: float
    base_mm: float = 0.0
    layers_below: tuple[tuple[float, float], ...] = ()

    def with_index(self, index_liquid: float) -> Optics:
        return Optics(self.index_above, index_liquid, self.base_mm, self.layers_below)


def landing(origin: FloatArray, direction: FloatArray, t: FloatArray, slope: FloatArray,
            optics: Optics) -> tuple[FloatArray, BoolArray]:
    """Where each ray lands on z = 0 after refracting at ``origin + t direction``.

    Parameters
    ----------
    origin, direction : ndarray (N, 3)
        Ray origins and unit directions (pointing down, ``direction[:, 2] < 0``).
    t : ndarray (N,)
        Distance along the ray to the interface (mm).
    slope : ndarray (N, 2)
        Surface slope ``(h_x, h_y)`` at the crossing point.
    optics : Optics

    Returns
    -------
    landing_mm : ndarray (N, 2)
    ok : ndarray (N,) bool
        False at total internal reflection, or where the ray does not get down.
    """
    s = origin + t[:, None] * direction
    normal = np.concatenate([-slope, np.ones((len(slope), 1))], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    cos_i = -np.einsum("ni,ni->n", direction, normal)
    eta = optics.index_above / optics.index_liquid
    rad = 1.0 - eta**2 * (1.0 - cos_i**2)
    ok = (rad > 0) & (cos_i > 0)
    root = np.sqrt(np.where(ok, rad, 1.0))
    w = eta * direction + (eta * cos_i - root)[:, None] * normal
    depth = s[:, 2] - optics.base_mm
    ok &= (w[:, 2] < 0) & (depth > 0)
    wz = np.where(ok, -w[:, 2], 1.0)
    land = s[:, :2] + w[:, :2] * (depth / wz)[:, None]
    if optics.layers_below:
        sin_l = np.linalg.norm(w[:, :2], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            e = np.where(sin_l[:, None] > 0, w[:, :2] / sin_l[:, None], 0.0)
        for thickness, index in optics.layers_below:
            sin_k = optics.index_liquid * sin_l / index
            ok &= sin_k < 1
            tan_k = sin_k / np.sqrt(np.where(sin_k < 1, 1 - sin_k**2, 1.0))
            land = land + (thickness * tan_k)[:, None] * e
    return land, ok


@dataclass(frozen=True, eq=False)
class Crossing:
    """Where rays cross the spline surface, and the surface there.

    ``t`` along each ray; the basis at the crossing point; the height, slope
    (N, 2) and curvature (N, 2, 2); ``ok`` where the Newton iteration converged
    inside the grid.
    """

    t: FloatArray
    point: FloatArray  # (N, 3)
    basis: Basis
    slope: FloatArray
    hessian: FloatArray
    ok: BoolArray


def crossing(origin: FloatArray, direction: FloatArray, grid: SplineGrid, coef: FloatArray,
             t0: FloatArray, *, tol_mm: float = 1e-10, max_iter: int = 30) -> Crossing:
    """The ray parameter ``t`` where ``origin + t direction`` meets ``z = h(x, y)`` (Newton).

    ``F(t) = z(t) - h(x(t), y(t))``, ``F'(t) = w_z - grad h . w_xy``; started from ``t0``.
    """
    t = np.array(t0, dtype=np.float64)
    done = np.zeros(len(t), dtype=bool)
    for _ in range(max_iter):
        p = origin + t[:, None] * direction
        b = grid.basis(p[:, 0], p[:, 1], order=1)
        h = b.apply(b.value, coef)
        g = np.stack([b.apply(b.dx, coef), b.apply(b.dy, coef)], axis=1)
        f = p[:, 2] - h
        fp = direction[:, 2] - np.einsum("ni,ni->n", g, direction[:, :2])
        step = np.where(b.inside & (fp < 0), f / np.where(fp < 0, fp, -1.0), 0.0)
        t = t - step
        done = b.inside & (np.abs(step) < tol_mm)
        if done.all():
            break
    p = origin + t[:, None] * direction
    b = grid.basis(p[:, 0], p[:, 1])
    g = np.stack([b.apply(b.dx, coef), b.apply(b.dy, coef)], axis=1)
    hxx, hxy, hyy = (b.apply(w, coef) for w in (b.dxx, b.dxy, b.dyy))
    hess = np.stack([np.stack([hxx, hxy], -1), np.stack([hxy, hyy], -1)], axis=1)
    resid = np.abs(p[:, 2] - b.apply(b.value, coef))
    return Crossing(t=t, point=p, basis=b, slope=g, hessian=hess,
                    ok=b.inside & (resid < 1e-7) & done)


def landing_partials(origin: FloatArray, direction: FloatArray, t: FloatArray,
                     slope: FloatArray, optics: Optics, *, index: bool = False
                     ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None]:
    """The landing point and its partials in ``t``, the slope and (optionally) the index.

    Returns
    -------
    land : ndarray (N, 2)
    d_t : ndarray (N, 2)
        dL/dt with the slope held (the crossing point moved along the ray).
    d_slope : ndarray (N, 2, 2)
        ``d_slope[n, a, b] = dL_a / d g_b``.
    d_index : ndarray (N, 2) or None
        dL / d(index_liquid) when ``index``.
    """
    land, _ = landing(origin, direction, t, slope, optics)

    def diff(fn_plus: FloatArray, fn_minus: FloatArray, step: float) -> FloatArray:
        return (fn_plus - fn_minus) / (2 * step)

    d_t = diff(landing(origin, direction, t + _STEP_T_MM, slope, optics)[0],
               landing(origin, direction, t - _STEP_T_MM, slope, optics)[0], _STEP_T_MM)
    d_slope = np.empty((len(t), 2, 2))
    for b in range(2):
        e = np.zeros(2)
        e[b] = _STEP_SLOPE
        d_slope[:, :, b] = diff(landing(origin, direction, t, slope + e, optics)[0],
                                landing(origin, direction, t, slope - e, optics)[0],
                                _STEP_SLOPE)
    d_index = None
    if index:
        n = optics.index_liquid
        d_index = diff(landing(origin, direction, t, slope, optics.with_index(n + _STEP_INDEX))[0],
                       landing(origin, direction, t, slope, optics.with_index(n - _STEP_INDEX))[0],
                       _STEP_INDEX)
    return land, d_t, d_slope, d_index
