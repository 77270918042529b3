"""Stereo-PIV synthetic Schlieren: pseudo vectors and the two height estimators.

Pure array-in/array-out (no I/O); :mod:`fslab.reconstruct.stereo_run` is the edge.

Pseudo vectors (thesis ch. 3.1.2, 3.2.2). Each camera c images the pattern
through the interface; its PIV (reference without interface -> measurement)
gives an image displacement d_c. For an object-grid point X on z = 0 the
camera sees the pattern point X at q_c = M_c(X) in the reference image and at
p_c = q_c + d_c(q_c) in the measurement image. The *pseudo vector* D = (dx, dy,
dz) is the displacement of a virtual particle that both cameras would see at
p_c: it solves M_c(X + D) = p_c, c = 1, 2 (4 equations, 3 unknowns), here by
Gauss-Newton on the exact mapping (the linear 4 x 3 solve with the jacobian
at X is the first iteration; dz ~ 7 mm changes the jacobian by ~dz/D ~ 0.4 %,
too much for 0.05 % height accuracy). The residual (px) is the disparity.

Apparent displacement on the pattern plane. With T_c the horizontal tangent of
camera c's ray at X (2-vector pointing toward the camera, |T_c| = tan of the
ray's angle from the vertical), a virtual particle at X + D is seen where its
ray meets z = 0: delta_c = (dx, dy) - dz T_c (first order in dz / D).

Interface model (derived from the geometry; checked in the tests against the
exact trace). A ray of incidence angle a (tan a = |T|) through a flat stack of
layers k (thickness h_k, index n_k, liquid on top with index n_l, air above
with n_a) lands short of its straight continuation by

    delta_flat = sum_k h_k (tan psi_k - tan a) e,      n_a sin a = n_k sin psi_k,

e = T / |T|. A surface slope theta adds, to first order, S theta with the 2 x 2
matrix S = G_par e e^T + G_perp e_perp e_perp^T,

    G_par  = (eta cos a / cos r - 1) sum_k h_k n_l cos r / (n_k cos^3 psi_k)
    G_perp = -(cos r - eta cos a) sum_k h_k n_l / (n_k cos psi_k)

with eta = n_a / n_l and r = psi_liquid. For a vertical camera both reduce to
-(1 - 1/n) h = -h*, the FS-SS relation.

Estimators.
- ``dz``: the difference of the two cameras' x-equations eliminates dx:
  dz (T_1x - T_2x) = [F_1x - F_2x](h) where F is delta_flat per unit of the
  liquid depth plus the fixed layers; solved for the liquid depth h at every
  grid point (thesis eq. 4.6 inverted, general for asymmetric angles and
  layered stacks). Slope terms cancel only when G_1 = G_2 and both cameras see
  the same surface point — they see it 2 h tan psi apart, the OrX failure.
- ``slope``: per point, the 4 equations S_c theta + T_c z* = (dx, dy) - F_c(h_mean)
  are solved for the slope (theta_x, theta_y) with a free nuisance z*, so dz's
  value never enters; the slope is integrated by least squares and the mean
  level is set by the mean of the ``dz`` estimate (the absolute height that
  needs no flat reference).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fslab import validate as v
from fslab.reconstruct.calibration import Mapping, image_to_object
from fslab.reconstruct.correspondence import sample_field
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.integration import integrate_gradient

__all__ = [
    "PseudoVectors",
    "StereoStack",
    "apparent_flat_shift",
    "crossing_offset",
    "depth_from_dz",
    "displacement_at_reference",
    "pseudo_vectors",
    "ray_tangent",
    "slope_from_pseudo_vectors",
    "slope_matrix",
    "stereo_heights",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class StereoStack:
    """Indices and fixed layers between the interface and the pattern.

    Parameters
    ----------
    index_liquid : float
        Index of the medium under the interface (n_l).
    index_above : float
        Index above the interface (n_a, air).
    layers_below : tuple of (thickness_mm, index)
        Fixed flat layers under the liquid (glass, air gap), top to bottom.
    """

    index_liquid: float
    index_above: float = 1.0
    layers_below: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        v.refractive_index(v.field(self, "index_liquid"), self.index_liquid)
        where = v.field(self, "index_above")
        v.refractive_index(where, self.index_above)
        if not self.index_above <= self.index_liquid:
            raise ValueError(f"{where}={self.index_above!r} is out of range: must be <= "
                             f"index_liquid={self.index_liquid!r}")
        layers = v.field(self, "layers_below")
        for i, (t, n) in enumerate(self.layers_below):
            v.real(f"{layers}[{i}].thickness_mm", t, unit="mm", ge=0)
            v.refractive_index(f"{layers}[{i}].index", n)

    @property
    def base_mm(self) -> float:
        """Height of the liquid's bottom above the pattern."""
        return float(sum(t for t, _ in self.layers_below))


@dataclass(frozen=True)
class PseudoVectors:
    """Stereo pseudo vectors on the object grid (rows: y_mm, columns: x_mm)."""

    x_mm: FloatArray  # (nx,)
    y_mm: FloatArray  # (ny,)
    dx_mm: FloatArray  # (ny, nx)
    dy_mm: FloatArray
    dz_mm: FloatArray
    residual_px: FloatArray  # RMS over the 4 equations (disparity)
    valid: NDArray[np.bool_]
    apparent_mm: FloatArray  # (C, ny, nx, 2): delta_c = L_c - X on z = 0
    tangent: FloatArray  # (C, ny, nx, 2): T_c of the measurement ray (toward the camera)


def displacement_at_reference(res: DisplacementField, u_px: FloatArray, v_px: FloatArray, *,
                              max_iter: int = 20) -> FloatArray:
    """A PIV field (midpoint convention) sampled at reference-image positions q.

    Solves m = q + d(m)/2 by fixed-point iteration with cubic interpolation
    of the vector grid; returns d (..., 2) px, NaN outside or near invalid vectors.
    """
    x0, y0 = float(res.x_px[0]), float(res.y_px[0])
    sx = float(res.x_px[1] - res.x_px[0]) if res.x_px.size > 1 else 1.0
    sy = float(res.y_px[1] - res.y_px[0]) if res.y_px.size > 1 else 1.0
    field = np.stack([np.where(res.valid, res.u_px, np.nan),
                      np.where(res.valid, res.v_px, np.nan)], axis=-1)
    q = np.stack([np.asarray(u_px, np.float64), np.asarray(v_px, np.float64)], axis=-1)
    m = q.copy()
    d = np.zeros_like(q)
    for _ in range(max_iter):
        d = sample_field(field, (m[..., 0] - x0) / sx, (m[..., 1] - y0) / sy, order=3)
        m_new = q + d / 2
        done = np.nanmax(np.abs(m_new - m), initial=0.0) < 1e-6
        m = m_new
        if done:
            break
    return d


def pseudo_vectors(
    mappings: Sequence[Mapping],
    fields: Sequence[DisplacementField],
    x_mm: FloatArray,
    y_mm: FloatArray,
    *,
    n_iter: int = 4,
) -> PseudoVectors:
    """Pseudo vectors D with M_c(X + D) = M_c(X) + d_c on the grid z = 0.

    Parameters
    ----------
    mappings : sequence of Mapping
        Object-to-image mapping of each camera (2 or more).
    fields : sequence of DisplacementField
        Each camera's reference -> measurement PIV (same order).
    x_mm, y_mm : ndarray
        Object grid axes (mm).
    n_iter : int
        Gauss-Newton iterations (the first is the linear 4 x 3 solve).

    Returns
    -------
    PseudoVectors
    """
    if len(mappings) != len(fields) or len(mappings) < 2:
        raise ValueError(f"pseudo_vectors: need >= 2 cameras with one PIV field each, got "
                         f"{len(mappings)} mappings and {len(fields)} fields")
    xx, yy = np.meshgrid(x_mm, y_mm)
    x = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    targets = []
    for mp, res in zip(mappings, fields, strict=True):
        q = mp.project(x)
        d = displacement_at_reference(res, q[:, 0], q[:, 1])
        targets.append(q + d)
    target = np.concatenate(targets, axis=1)  # (N, 2C)
    ok = np.asarray(np.isfinite(target).all(axis=1), dtype=bool)
    disp = np.zeros((len(x), 3))
    for _ in range(n_iter):
        p = x + disp
        pred = np.concatenate([mp.project(p) for mp in mappings], axis=1)
        jac = np.concatenate([mp.jacobian(p) for mp in mappings], axis=1)  # (N, 2C, 3)
        r = np.where(ok[:, None], target - pred, 0.0)
        jtj = np.einsum("nki,nkj->nij", jac, jac)
        jtr = np.einsum("nki,nk->ni", jac, r)
        disp = disp + np.linalg.solve(jtj, jtr[:, :, None])[:, :, 0]
    pred = np.concatenate([mp.project(x + disp) for mp in mappings], axis=1)
    resid = np.sqrt(np.mean((target - pred) ** 2, axis=1))
    shape = xx.shape
    disp[~ok] = np.nan
    resid[~ok] = np.nan
    apparent, tangent = [], []
    for mp, p_c in zip(mappings, targets, strict=True):
        land = np.full((len(x), 2), np.nan)
        land[ok] = image_to_object(mp, p_c[ok], z_mm=0.0)
        apparent.append((land - x[:, :2]).reshape(*shape, 2))
        tangent.append(ray_tangent(mp, np.column_stack([land, np.zeros(len(x))])).reshape(
            *shape, 2))
    return PseudoVectors(
        x_mm=np.asarray(x_mm, np.float64), y_mm=np.asarray(y_mm, np.float64),
        dx_mm=disp[:, 0].reshape(shape), dy_mm=disp[:, 1].reshape(shape),
        dz_mm=disp[:, 2].reshape(shape), residual_px=resid.reshape(shape),
        valid=ok.reshape(shape), apparent_mm=np.stack(apparent), tangent=np.stack(tangent),
    )


def ray_tangent(mapping: Mapping, xyz_mm: FloatArray) -> FloatArray:
    """Horizontal tangent T (N, 2) of the camera ray through each point, toward the camera.

    The ray direction w is the null vector of the mapping's 2 x 3 jacobian (moving
    along the ray does not move the image point), so this works for any mapping
    (Soloff too) and is exact for a pinhole. T = w_xy / w_z with w_z > 0.
    """
    pts = np.asarray(xyz_mm, np.float64)
    out = np.full((len(pts), 2), np.nan)
    ok = np.isfinite(pts).all(axis=1)
    if ok.any():
        jac = mapping.jacobian(pts[ok])
        w = np.cross(jac[:, 0, :], jac[:, 1, :])
        out[ok] = w[:, :2] / w[:, 2:3]
    return out


def _layers(stack: StereoStack, depth_mm: FloatArray | float) -> list[tuple[FloatArray, float]]:
    out: list[tuple[FloatArray, float]] = [(np.asarray(depth_mm, np.float64), stack.index_liquid)]
    out += [(np.asarray(t, np.float64), n) for t, n in stack.layers_below]
    return out


def apparent_flat_shift(t_vec: FloatArray, stack: StereoStack, depth_mm: FloatArray | float
                        ) -> FloatArray:
    """delta_flat (..., 2) mm: apparent minus true landing for a flat stack.

    The straight continuation of the air ray lands (sum_k h_k) T beyond the
    crossing point, the refracted ray lands :func:`crossing_offset` beyond it.
    """
    total_mm = np.asarray(depth_mm, np.float64) + stack.base_mm
    return crossing_offset(t_vec, stack, depth_mm) - total_mm[..., None] * t_vec


def slope_matrix(t_vec: FloatArray, stack: StereoStack, depth_mm: FloatArray | float
                 ) -> FloatArray:
    """S (..., 2, 2): first-order apparent shift per unit surface slope (mm)."""
    tan_a = np.linalg.norm(t_vec, axis=-1)
    cos_a = 1 / np.sqrt(1 + tan_a**2)
    sin_a = tan_a * cos_a
    n_l, n_a = stack.index_liquid, stack.index_above
    eta = n_a / n_l
    sin_r = eta * sin_a
    cos_r = np.sqrt(1 - sin_r**2)
    g_par = np.zeros_like(tan_a)
    g_perp = np.zeros_like(tan_a)
    for h, n in _layers(stack, depth_mm):
        s = n_a * sin_a / n
        cos_k = np.sqrt(1 - s**2)
        g_par = g_par + h * n_l * cos_r / (n * cos_k**3)
        g_perp = g_perp + h * n_l / (n * cos_k)
    g_par = (eta * cos_a / cos_r - 1) * g_par
    g_perp = -(cos_r - eta * cos_a) * g_perp
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(tan_a[..., None] > 1e-12, t_vec / tan_a[..., None],
                     np.array([1.0, 0.0]))
    e_perp = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    return (g_par[..., None, None] * e[..., :, None] * e[..., None, :]
            + g_perp[..., None, None] * e_perp[..., :, None] * e_perp[..., None, :])


def depth_from_dz(
    dz_mm: FloatArray,
    tangents: FloatArray,
    stack: StereoStack,
) -> FloatArray:
    """Liquid depth from dz (thesis eq. 4.6 inverted, asymmetric cameras, layered stack).

    With delta_c,x = dx - dz T_c,x and delta_c,x = a_c h + b_c (a_c: flat shift per
    mm of liquid, b_c: the fixed layers), the difference of the first two
    cameras' x-equations gives h = (-dz (T_1x - T_2x) - (b_1 - b_2)) / (a_1 - a_2).
    For symmetric cameras and one layer this is h = dz tan a / (tan a - tan r),
    sin r = (n_a / n_l) sin a.

    Parameters
    ----------
    dz_mm : ndarray (ny, nx)
    tangents : ndarray (C, ny, nx, 2)
        Ray tangents of the cameras (:attr:`PseudoVectors.tangent`).
    stack : StereoStack

    Returns
    -------
    ndarray (ny, nx)
        Liquid depth h (mm); the interface elevation is h + ``stack.base_mm``.
    """
    t1, t2 = tangents[0], tangents[1]
    b1 = apparent_flat_shift(t1, stack, 0.0)[..., 0]
    b2 = apparent_flat_shift(t2, stack, 0.0)[..., 0]
    a1 = apparent_flat_shift(t1, stack, 1.0)[..., 0] - b1
    a2 = apparent_flat_shift(t2, stack, 1.0)[..., 0] - b2
    return np.asarray((-dz_mm * (t1[..., 0] - t2[..., 0]) - (b1 - b2)) / (a1 - a2))


def crossing_offset(t_vec: FloatArray, stack: StereoStack, depth_mm: FloatArray | float
                    ) -> FloatArray:
    """Horizontal offset (..., 2) mm from a pattern point to where its ray crosses the interface.

    The ray seen by a camera descends away from it by sum_k h_k tan psi_k, so the
    crossing point is X + sum_k h_k tan psi_k e (e = T / |T|, toward the camera).
    """
    tan_a = np.linalg.norm(t_vec, axis=-1)
    sin_a = tan_a / np.sqrt(1 + tan_a**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(tan_a[..., None] > 0, t_vec / tan_a[..., None], 0.0)
    total = np.zeros_like(tan_a)
    for h, n in _layers(stack, depth_mm):
        s = stack.index_above * sin_a / n
        total = total + h * s / np.sqrt(1 - s**2)
    return total[..., None] * e


def _sample_grid(field: FloatArray, pv: PseudoVectors, xy: FloatArray) -> FloatArray:
    """Cubic interpolation of a (ny, nx, k) grid field at (..., 2) positions in mm."""
    sx = float(pv.x_mm[1] - pv.x_mm[0])
    sy = float(pv.y_mm[1] - pv.y_mm[0])
    # cubic, but only samples touching a NaN node's cell are NaN (the nearest-value fill
    # extrapolates smoothly): a margin of 3 nodes would cost ~4 mm of every edge
    return sample_field(field, (xy[..., 0] - pv.x_mm[0]) / sx, (xy[..., 1] - pv.y_mm[0]) / sy,
                        order=3, nan_margin=1)


def slope_from_pseudo_vectors(
    pv: PseudoVectors,
    stack: StereoStack,
    depth_mm: float,
    *,
    register: bool = True,
) -> tuple[FloatArray, FloatArray]:
    """Surface slope (dh/dx, dh/dy) on the grid, independent of dz's value.

    At each surface point S the cameras' apparent displacements delta_c are
    taken where their rays through S land, X_c = S - offset_c (``register``;
    without it, at X_c = S as the plain pseudo vector does — the two cameras
    then see slopes 2 h tan psi apart, which attenuates the wave like
    cos(kappa h tan psi)). Then S_c theta + T_c z* = delta_c - F_c(depth) for every
    camera c (2 equations each) is solved in the least-squares sense for
    (theta_x, theta_y, z*), z* a free nuisance that absorbs dz.
    """
    xx, yy = np.meshgrid(pv.x_mm, pv.y_mm)
    grid = np.stack([xx, yy], axis=-1)
    total_mm = depth_mm + stack.base_mm
    rows_a = []
    rows_b = []
    for delta, t in zip(pv.apparent_mm, pv.tangent, strict=True):
        if register:
            # the pattern point X_c whose ray crosses the interface at S: S = X_c + offset,
            # offset = delta + H T (the apparent landing moved back up the air ray), which
            # includes the slope's own deflection; fixed point from the flat-model guess
            fields = np.concatenate([delta, t], axis=-1)
            where = grid - crossing_offset(t, stack, depth_mm)
            for _ in range(3):
                both = _sample_grid(fields, pv, where)
                where = grid - (both[..., :2] + total_mm * both[..., 2:])
            both = _sample_grid(fields, pv, where)
            delta, t = both[..., :2], both[..., 2:]
        s = slope_matrix(t, stack, depth_mm)
        rows_a.append(np.concatenate([s, t[..., :, None]], axis=-1))  # (..., 2, 3)
        rows_b.append(delta - apparent_flat_shift(t, stack, depth_mm))
    a_all = np.concatenate(rows_a, axis=-2)  # (..., 2C, 3)
    b_all = np.concatenate(rows_b, axis=-1)  # (..., 2C)
    ok = np.isfinite(b_all).all(axis=-1) & np.isfinite(a_all).all(axis=(-1, -2))
    b_all = np.where(ok[..., None], b_all, 0.0)
    a_all = np.where(ok[..., None, None], a_all, np.eye(a_all.shape[-2], 3))
    ata = np.einsum("...ki,...kj->...ij", a_all, a_all)
    atb = np.einsum("...ki,...k->...i", a_all, b_all)
    sol = np.linalg.solve(ata, atb[..., None])[..., 0]
    return np.where(ok, sol[..., 0], np.nan), np.where(ok, sol[..., 1], np.nan)


def _to_surface_grid(values: FloatArray, pv: PseudoVectors, stack: StereoStack,
                     depth_mm: FloatArray) -> FloatArray:
    """Resample values known at pattern points X onto the regular grid of surface points.

    A dz height at X belongs to the mean of the cameras' crossing points,
    A_c = X + delta_c + H T_c (the apparent landing moved back up the air ray to the
    interface; about x (1 - h / D) in perspective, plus the slope's deflection).
    Without this the wavelength comes out ~1 % long and OrY amplitudes are biased.
    """
    from scipy.interpolate import griddata

    xx, yy = np.meshgrid(pv.x_mm, pv.y_mm)
    total = (np.asarray(depth_mm, np.float64) + stack.base_mm)[..., None]
    off = np.mean([d + total * t for d, t in zip(pv.apparent_mm, pv.tangent, strict=True)],
                  axis=0)
    px, py = xx + off[..., 0], yy + off[..., 1]
    ok = np.isfinite(values) & np.isfinite(px) & np.isfinite(py)
    if ok.sum() < 4:
        return np.full_like(values, np.nan)
    out = griddata((px[ok], py[ok]), values[ok], (xx, yy), method="cubic")
    return np.asarray(out, dtype=np.float64)


def stereo_heights(
    pv: PseudoVectors,
    stack: StereoStack,
    *,
    mask: NDArray[np.bool_] | None = None,
    register: bool = True,
) -> dict[str, FloatArray]:
    """Both estimators' interface elevation above the pattern (mm) on the object grid.

    Returns
    -------
    dict
        ``dz`` and ``slope`` elevations (ny, nx), and the slope components
        ``slope_x``, ``slope_y``.
    """
    valid = pv.valid & np.isfinite(pv.dz_mm)
    if mask is not None:
        valid &= mask
    if not valid.any():
        raise ValueError("stereo: no valid pseudo vector (check the PIV and the mapping)")
    depth = depth_from_dz(pv.dz_mm, pv.tangent, stack)
    depth = np.where(valid, depth, np.nan)
    elev_dz = _to_surface_grid(depth, pv, stack, depth) + stack.base_mm
    mean_depth = float(np.nanmean(depth))
    gx, gy = slope_from_pseudo_vectors(pv, stack, mean_depth, register=register)
    ok = np.isfinite(gx) & np.isfinite(gy) & np.isfinite(elev_dz)
    if mask is not None:
        ok &= mask
    if not ok.any():  # no point has both slopes and a dz height: no slope height either
        elev_slope = np.full(ok.shape, np.nan)
        return {"dz": elev_dz, "slope": elev_slope, "slope_x": gx, "slope_y": gy}
    spacing = (float(np.mean(np.diff(pv.y_mm))), float(np.mean(np.diff(pv.x_mm))))
    shape = integrate_gradient(np.where(ok, gx, np.nan), np.where(ok, gy, np.nan),
                               spacing_mm=spacing, mask=ok)
    shape = shape - np.nanmean(np.where(ok, shape, np.nan))
    elev_slope = np.where(ok, shape + mean_depth + stack.base_mm, np.nan)
    return {"dz": elev_dz, "slope": elev_slope, "slope_x": gx, "slope_y": gy}
