r"""Free-Surface Synthetic Schlieren (FS-SS; Moisy, Rabaud & Salsac 2009).

Heights of a refracting interface from the apparent displacement of a dot
pattern seen through it by one (vertical) camera, relative to a reference
image taken through the flat interface at rest.

Geometry and conventions
------------------------
* z is up; the pattern plane is z = 0; the camera pinhole is at
  (0, 0, L) on the optical axis, which passes through the origin of x, y
  (the centre of the field of view).  Millimetres everywhere.
* Stack, from the pattern upward: optional flat layers
  (``FSSSGeometry.layers_below``: glass, air gap, ...), then the liquid (or
  solid) of index n₂ whose top is the measured interface, then the medium of
  index n₁ (air) up to the camera.  The *height* h(x, y) is the thickness of
  the liquid (its mean is h_p, ``mean_height_mm``); the interface elevation
  above the pattern is h + T with T the total thickness of the layers below.
* Arrays are indexed ``a[i, j]`` at ``(x_mm[j], y_mm[i])``: rows follow y,
  columns follow x.  Gradients are (∂h/∂x, ∂h/∂y), dimensionless.
* Apparent displacement δr = (dx_mm, dy_mm): the pattern point M that the
  reference image shows at image position q is shown by the measurement image
  at p; δr = P₀(p) − P₀(q), where P₀ maps an image position to the point
  where its ray would land on z = 0 *without* any interface (the z = 0
  calibration scale: pixel displacement × mm/px).  x to the right, y up.

Sign check (2-D Snell, vertical ray): a surface rising toward +x
(∂h/∂x = θ > 0) has its normal tilted toward −x; a vertical ray refracts
toward the normal's downward continuation, i.e. toward +x, by (1 − n₁/n₂)θ,
so the pixel above x_s sees the pattern point x_s + α h θ.  That point was
seen at x_s + α h θ in the reference image (L → ∞), so the apparent displacement is
δr = −α h θ: *the pattern appears shifted toward −x, downhill*, and
∇h = −δr / h* with h* > 0.  ``tests/reconstruct/test_fsss.py`` checks it
with the exact ray trace :func:`_forward_displacement`.

Layered stack (paraxial)
------------------------
A ray in the liquid at a small angle γ₂ from the vertical crosses flat layer
i (thickness t_i, index n_i) at γ_i with n_i sin γ_i = n₂ sin γ₂, so
γ_i ≈ (n₂/n_i) γ₂ and its lateral travel is Σ t_i γ_i = γ₂ Σ t_i n₂/n_i.  For
lateral shifts the stack is therefore equivalent to extra liquid:

    h_pm = h_p + Σ_i (n₂ / n_i) t_i                (thesis eq. 5.3)

(order of the layers is irrelevant, also exactly, since n sin γ is the same
in every flat layer).

h* with a finite camera distance
--------------------------------
Camera ray of direction β = X₀/L (X₀ = P₀ of the pixel).  Flat reference: it
crosses the interface at X₀(1 − (T + h_p)/L) and lands at
X₀(1 − D/L) with the apparent-depth shift D = Σ_all t (1 − n₁/n) (liquid
included).  Wavy interface h = h_p + η of slope θ: the liquid ray is at
kβ + αθ (k = n₁/n₂, α = 1 − k) and lands at
X₀(1 − D/L) − αβη + αθ(h_pm + η).  Equating the landing points of the
measurement pixel p and the reference pixel q, keeping first-order terms and
dropping αβη (relative size β η / (h_pm θ) ~ β / (κ h_pm), 0.5 % at the edge
of the thesis field),

    δr = p − q = −α h_pm θ / (1 − D/L)   ⇒   h* = α h_pm / (1 − D/L).

Without layers D = α h_p and this is Moisy's 1/h* = 1/(α h_p) − 1/L (thesis
eq. 2.1).  With layers the literal substitution h_p → h_pm in eq. 2.1 gives
1/(α h_pm) − 1/L, which differs by (α h_pm − D)/L relative (0.12 % for the
thesis water tank); :attr:`FSSSGeometry.h_star_mm` uses the derived form
(checked against the exact trace in the tests) and
:attr:`FSSSGeometry.h_star_thesis_mm` the literal one.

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
:func:`fsss_height` with ``finite_amplitude_correction=True`` inverts the
exact ray geometry instead, pulling the data back to every output node x
(taken as a true horizontal position on the interface):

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
6. integrate, add h_p with zero mean of h − h_p, repeat from 1 until the
   height changes by less than ``tol_mm``.

The only approximation left is the discretisation (interpolation and
integration) and whatever error the measured δr carries.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

from fslab.reconstruct.integration import IntegrationMethod, integrate_gradient, parse_spacing

__all__ = [
    "FSSSGeometry",
    "FSSSResult",
    "Layer",
    "SamplePosition",
    "equivalent_height_mm",
    "fsss_height",
    "gradient_from_displacement",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
SamplePosition = Literal["reference", "midpoint", "measurement"]
HeightFunction = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray, FloatArray]]
"""``f(x_mm, y_mm) -> (h_mm, dh/dx, dh/dy)``: liquid thickness and its gradient."""

_INDEX_RANGE = (1.0, 4.0)
#: Fraction of δr from the sample node r to the measurement position p.
_P_OFFSET: dict[str, float] = {"reference": 1.0, "midpoint": 0.5, "measurement": 0.0}


def _check_positive(name: str, value: float, unit: str) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} {unit}: must be a finite number > 0")


def _check_index(name: str, value: float) -> None:
    lo, hi = _INDEX_RANGE
    if not (isinstance(value, int | float) and math.isfinite(value) and lo <= value <= hi):
        raise ValueError(f"{name} = {value!r} (refractive index): allowed range is [{lo}, {hi}]")


@dataclass(frozen=True)
class Layer:
    """A flat, horizontal layer of the stack.

    Parameters
    ----------
    thickness_mm : float
        Thickness, mm, > 0.
    index : float
        Refractive index, in [1, 4].
    """

    thickness_mm: float
    index: float

    def __post_init__(self) -> None:
        _check_positive("thickness_mm", self.thickness_mm, "mm")
        _check_index("index", self.index)


def equivalent_height_mm(layers: Sequence[Layer], *, index_reference: float | None = None) -> float:
    """Paraxially equivalent thickness of a layered stack (thesis eq. 5.3).

    A ray at a small angle γ in the reference medium travels laterally
    ``γ · h_eq`` through the whole stack, with

        h_eq = Σ_i t_i · n_ref / n_i.

    For the thesis water tank (pattern, air gap h_a, glass h_g, water h_p,
    reference = water) this is h_pm = h_p + (n₂/n_g) h_g + (n₂/n₁) h_a.

    Parameters
    ----------
    layers : sequence of Layer
        The stack, any order (the result does not depend on it).
    index_reference : float, optional
        Index of the reference medium; default the index of the last layer
        (the top one, i.e. the liquid when listed from the pattern upward).

    Returns
    -------
    float
        Equivalent thickness, mm.

    Examples
    --------
    >>> tank = [Layer(7.6, 1.0), Layer(5.0, 1.52), Layer(5.3, 1.33)]
    >>> round(equivalent_height_mm(tank), 4)
    19.783
    """
    layers = tuple(layers)
    if not layers:
        raise ValueError("layers = (): need at least one Layer")
    for layer in layers:
        if not isinstance(layer, Layer):
            raise ValueError(f"layers: {layer!r} is not a Layer(thickness_mm, index)")
    n_ref = layers[-1].index if index_reference is None else index_reference
    _check_index("index_reference", n_ref)
    return float(sum(layer.thickness_mm * n_ref / layer.index for layer in layers))


@dataclass(frozen=True)
class FSSSGeometry:
    """Optical geometry of an FS-SS experiment with a vertical camera.

    Parameters
    ----------
    mean_height_mm : float
        h_p: thickness of the liquid (or solid) above the layers below, at
        rest, mm, > 0.
    index_liquid : float
        n₂, index of the medium whose top is the measured interface.
    index_above : float
        n₁, index above the interface (1.0 = air; default).
    layers_below : tuple of Layer
        Flat layers between the pattern and the liquid (e.g. air gap and tank
        glass), any order; default none (liquid directly on the pattern).
    camera_distance_mm : float
        L: camera pinhole to pattern plane, mm (default 1600); must exceed
        the interface elevation T + h_p.
    """

    mean_height_mm: float
    index_liquid: float
    index_above: float = 1.0
    layers_below: tuple[Layer, ...] = ()
    camera_distance_mm: float = 1600.0

    def __post_init__(self) -> None:
        _check_positive("mean_height_mm", self.mean_height_mm, "mm")
        _check_index("index_liquid", self.index_liquid)
        _check_index("index_above", self.index_above)
        if self.index_liquid == self.index_above:
            raise ValueError(
                f"index_liquid = {self.index_liquid!r}: must differ from index_above "
                f"= {self.index_above!r} (no refraction, alpha = 0)"
            )
        layers = tuple(self.layers_below)
        for layer in layers:
            if not isinstance(layer, Layer):
                raise ValueError(f"layers_below: {layer!r} is not a Layer(thickness_mm, index)")
        object.__setattr__(self, "layers_below", layers)
        _check_positive("camera_distance_mm", self.camera_distance_mm, "mm")
        top = self.stack_thickness_mm + self.mean_height_mm
        if self.camera_distance_mm <= top:
            raise ValueError(
                f"camera_distance_mm = {self.camera_distance_mm!r} mm: must exceed the "
                f"interface elevation {top:.6g} mm"
            )

    @property
    def alpha(self) -> float:
        """α = 1 − n₁/n₂."""
        return 1.0 - self.index_above / self.index_liquid

    @property
    def stack_thickness_mm(self) -> float:
        """T: total thickness of the layers below the liquid, mm."""
        return float(sum(layer.thickness_mm for layer in self.layers_below))

    @property
    def equivalent_height_mm(self) -> float:
        """h_pm = h_p + Σ (n₂/n_i) t_i, mm (thesis eq. 5.3)."""
        return equivalent_height_mm(
            (*self.layers_below, Layer(self.mean_height_mm, self.index_liquid))
        )

    @property
    def apparent_depth_shift_mm(self) -> float:
        """D = Σ t (1 − n₁/n) over all layers and the liquid, mm.

        A flat stack makes the pattern look D closer: the reference image is
        magnified by 1 / (1 − D/L) with respect to the z = 0 calibration.
        """
        n1 = self.index_above
        d = self.mean_height_mm * (1.0 - n1 / self.index_liquid)
        return d + sum(lay.thickness_mm * (1.0 - n1 / lay.index) for lay in self.layers_below)

    @property
    def h_star_mm(self) -> float:
        """h* = α h_pm / (1 − D/L), mm (paraxial; see module docstring).

        Equal to Moisy's 1/h* = 1/(α h_p) − 1/L when there are no layers.
        """
        ell = self.camera_distance_mm
        return self.alpha * self.equivalent_height_mm / (1.0 - self.apparent_depth_shift_mm / ell)

    @property
    def h_star_thesis_mm(self) -> float:
        """h* from 1/h* = 1/(α h_pm) − 1/L, mm (thesis eqs. 2.1 and 5.3 literally)."""
        inv = 1.0 / (self.alpha * self.equivalent_height_mm) - 1.0 / self.camera_distance_mm
        return 1.0 / inv


@dataclass(frozen=True, eq=False)
class FSSSResult:
    """Output of :func:`fsss_height`.

    Attributes
    ----------
    height_mm : ndarray, shape (ny, nx)
        Absolute liquid thickness h, mm (mean of h − h_p is zero over the
        valid nodes); NaN where ``mask`` is False.  The interface elevation
        above the pattern is ``height_mm + geometry.stack_thickness_mm``.
    gradient_x, gradient_y : ndarray, shape (ny, nx)
        ∂h/∂x, ∂h/∂y that were integrated (last iteration), dimensionless.
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
        Node coordinates, mm.
    mask : ndarray of bool, shape (ny, nx)
        Valid nodes.
    n_iterations : int
        Correction iterations done (0 without the correction).
    converged : bool
        Whether the last height change was below ``tol_mm`` (True without
        the correction).
    last_change_mm : float
        Max |Δh| of the last iteration, mm (0 without the correction).
    h_star_mm : float
        h* used by the linear relation, mm.
    """

    height_mm: FloatArray
    gradient_x: FloatArray
    gradient_y: FloatArray
    x_mm: FloatArray
    y_mm: FloatArray
    mask: BoolArray
    n_iterations: int
    converged: bool
    last_change_mm: float
    h_star_mm: float
    history_mm: tuple[float, ...] = field(default=())
    """Max |Δh| of every correction iteration, mm."""


# --------------------------------------------------------------------------------------
# linear relation
# --------------------------------------------------------------------------------------


def gradient_from_displacement(
    dx_mm: ArrayLike,
    dy_mm: ArrayLike,
    geometry: FSSSGeometry,
    *,
    subtract_mean: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """Linear FS-SS relation ∇h = −δr / h*.

    Parameters
    ----------
    dx_mm, dy_mm : array_like, shape (ny, nx)
        Apparent displacement δr of the pattern (measurement relative to
        reference image), mm on the pattern plane, x right, y up (see the
        module docstring).  NaN marks missing vectors and propagates.
    geometry : FSSSGeometry
    subtract_mean : bool
        Remove the mean of each component first (compensates a slightly
        tilted camera or vibrations; thesis 5.2.1 following Moisy et al.).
        It also removes any true mean slope.

    Returns
    -------
    gx, gy : ndarray, shape (ny, nx)
        ∂h/∂x and ∂h/∂y at the sample nodes, dimensionless.

    Notes
    -----
    A surface rising toward +x shifts the apparent pattern toward −x
    (δr_x < 0), hence the minus sign; h* > 0 when n₂ > n₁.
    """
    dx = np.array(dx_mm, dtype=np.float64)
    dy = np.array(dy_mm, dtype=np.float64)
    if dx.shape != dy.shape or dx.ndim != 2:
        raise ValueError(
            f"dx_mm, dy_mm shapes {dx.shape}, {dy.shape}: need two equal 2-D arrays (ny, nx)"
        )
    if subtract_mean:
        dx = dx - _nanmean_or_zero(dx)
        dy = dy - _nanmean_or_zero(dy)
    h_star = geometry.h_star_mm
    return -dx / h_star, -dy / h_star


def _nanmean_or_zero(a: FloatArray) -> float:
    finite = np.isfinite(a)
    return float(a[finite].mean()) if finite.any() else 0.0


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
    c2 = np.sqrt(1.0 - sin2**2)
    dist = h_mm * sin2 / c2
    ddist = h_mm / c2**3
    for layer in geometry.layers_below:
        ratio = n2 / layer.index
        s = ratio * sin2
        c = np.sqrt(np.where(s < 1.0, 1.0 - s**2, np.nan))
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
    c = _P_OFFSET[sample_position]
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
) -> tuple[FloatArray, FloatArray]:
    """Exact gradient at interface points (xx, yy) given the liquid depth there.

    Steps 1–5 of the correction in the module docstring; all inputs 1-D over
    the valid nodes.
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
    return -nx_ / nz_, -ny_ / nz_


# --------------------------------------------------------------------------------------
# full method
# --------------------------------------------------------------------------------------


def _grid_coords(coords: ArrayLike | None, n: int, step: float, name: str) -> FloatArray:
    if coords is None:
        return np.asarray((np.arange(n) - 0.5 * (n - 1)) * step, dtype=np.float64)
    a = np.asarray(coords, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{name} shape {a.shape}: must be ({n},) to match the displacement")
    if n > 1:
        steps = np.diff(a)
        if not np.allclose(steps, step, rtol=1e-6, atol=1e-9 * abs(step)):
            raise ValueError(
                f"{name} steps {steps.min():.6g}..{steps.max():.6g} mm: must be uniform and "
                f"equal to the spacing {step:.6g} mm"
            )
    return a


def fsss_height(
    dx_mm: ArrayLike,
    dy_mm: ArrayLike,
    geometry: FSSSGeometry,
    *,
    spacing_mm: float | tuple[float, float],
    mask: ArrayLike | None = None,
    finite_amplitude_correction: bool = True,
    max_iter: int = 10,
    tol_mm: float = 1e-5,
    x_mm: ArrayLike | None = None,
    y_mm: ArrayLike | None = None,
    sample_position: SamplePosition = "midpoint",
    subtract_mean: bool = False,
    method: IntegrationMethod = "lsq",
) -> FSSSResult:
    """FS-SS height map from an apparent-displacement field.

    Parameters
    ----------
    dx_mm, dy_mm : array_like, shape (ny, nx)
        Apparent displacement δr, mm on the pattern plane (module docstring);
        NaN = missing vector.
    geometry : FSSSGeometry
    spacing_mm : float or (dy, dx)
        Node steps in mm along rows (y) and columns (x); signed when an axis
        runs toward −y / −x.
    mask : array_like of bool, shape (ny, nx), optional
        Valid vectors.
    finite_amplitude_correction : bool
        Invert the exact ray geometry at the true interface points and iterate
        (module docstring); False = the linear FS-SS of Moisy et al. / the
        thesis, slope attributed to the sample node.
    max_iter : int
        Maximum correction iterations (≥ 1).
    tol_mm : float
        Stop when max |Δh| between iterations is below this, mm.
    x_mm : array_like, shape (nx,), optional
    y_mm : array_like, shape (ny,), optional
        Node coordinates, mm, relative to the camera axis (P₀ of the sample
        positions); default a grid centred on the axis.  The output height is
        given at the same numbers taken as true horizontal positions on the
        interface (with the correction; without it the two are identified, as
        in the linear theory).
    sample_position : {"midpoint", "reference", "measurement"}
        Where each vector sits: at the midpoint (p + q)/2 of its reference and
        measurement image positions (PIV with symmetric window deformation;
        default), at the reference-image position q, or at p.
    subtract_mean : bool
        Remove the mean displacement first (see
        :func:`gradient_from_displacement`).
    method : {"lsq", "spectral"}
        Integration (see :func:`integrate_gradient`).

    Returns
    -------
    FSSSResult
        Absolute liquid thickness with mean h_p over the valid nodes.
    """
    dx = np.array(dx_mm, dtype=np.float64)
    dy = np.array(dy_mm, dtype=np.float64)
    if dx.shape != dy.shape or dx.ndim != 2:
        raise ValueError(
            f"dx_mm, dy_mm shapes {dx.shape}, {dy.shape}: need two equal 2-D arrays (ny, nx)"
        )
    if sample_position not in _P_OFFSET:
        raise ValueError(
            f"sample_position = {sample_position!r}: allowed 'midpoint', 'reference', 'measurement'"
        )
    if not (isinstance(max_iter, int) and max_iter >= 1):
        raise ValueError(f"max_iter = {max_iter!r}: must be an integer >= 1")
    if not (math.isfinite(tol_mm) and tol_mm > 0):
        raise ValueError(f"tol_mm = {tol_mm!r} mm: must be finite and > 0")
    step_y, step_x = parse_spacing(spacing_mm)
    ny, nx = dx.shape
    xs = _grid_coords(x_mm, nx, step_x, "x_mm")
    ys = _grid_coords(y_mm, ny, step_y, "y_mm")
    valid = np.isfinite(dx) & np.isfinite(dy)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != dx.shape:
            raise ValueError(f"mask shape {m.shape}: must equal the displacement shape {dx.shape}")
        valid &= m
    if not valid.any():
        raise ValueError("no valid displacement vector (all masked or NaN)")
    if subtract_mean:
        dx = dx - float(dx[valid].mean())
        dy = dy - float(dy[valid].mean())
    dx = np.where(valid, dx, np.nan)
    dy = np.where(valid, dy, np.nan)
    h_p = geometry.mean_height_mm

    gx, gy = gradient_from_displacement(dx, dy, geometry)
    h = integrate_gradient(gx, gy, spacing_mm=(step_y, step_x), mask=valid, method=method) + h_p
    if not finite_amplitude_correction:
        return FSSSResult(h, gx, gy, xs, ys, valid, 0, True, 0.0, geometry.h_star_mm)

    if nx < 4 or ny < 4:
        raise ValueError(
            f"grid {ny} x {nx}: the finite-amplitude correction needs at least 4 x 4 nodes"
        )
    spl_x = _spline(_fill_nearest(dx, valid), xs, ys)
    spl_y = _spline(_fill_nearest(dy, valid), xs, ys)
    xx, yy = np.meshgrid(xs, ys)
    c = _P_OFFSET[sample_position]
    history: list[float] = []
    converged = False
    for _ in range(max_iter):
        gxv, gyv = _exact_gradient(h[valid], xx[valid], yy[valid], spl_x, spl_y, geometry, c)
        gx = np.full(dx.shape, np.nan)
        gy = np.full(dx.shape, np.nan)
        gx[valid], gy[valid] = gxv, gyv
        h_new = (
            integrate_gradient(gx, gy, spacing_mm=(step_y, step_x), mask=valid, method=method) + h_p
        )
        change = float(np.nanmax(np.abs(h_new - h)))
        history.append(change)
        h = h_new
        if change < tol_mm:
            converged = True
            break
    return FSSSResult(
        h,
        gx,
        gy,
        xs,
        ys,
        valid & np.isfinite(h),
        len(history),
        converged,
        history[-1],
        geometry.h_star_mm,
        tuple(history),
    )
