"""The FS-SS driver: height map from an apparent-displacement field.

:func:`fsss_height` applies the linear relation
(:func:`~fslab.reconstruct.fsss.gradient.gradient_from_displacement`),
integrates (:func:`~fslab.reconstruct.integration.integrate_gradient`) and,
by default, iterates the finite-amplitude correction of
:mod:`fslab.reconstruct.fsss.correction`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab import validate as v
from fslab.reconstruct.fsss.correction import correct_height, interface_scale
from fslab.reconstruct.fsss.geometry import FSSSGeometry, SamplePosition
from fslab.reconstruct.fsss.gradient import gradient_from_displacement
from fslab.reconstruct.fsss.level import Level, LevelSettings, level_height
from fslab.reconstruct.integration import IntegrationMethod, integrate_gradient, parse_spacing

__all__ = ["FSSSResult", "fsss_height"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
_SAMPLE_POSITIONS = ("midpoint", "reference", "measurement")
GridPlane = Literal["interface", "pattern"]


@dataclass(frozen=True, eq=False)
class FSSSResult:
    """Output of :func:`fsss_height`.

    Attributes
    ----------
    height_mm : ndarray, shape (ny, nx)
        Absolute liquid thickness h, mm, at the level ``level`` says (the default:
        the mean of a plane wave fitted to a periodic map is h_p, else the mean over
        the valid nodes); NaN where ``mask`` is False.  The interface elevation
        above the pattern is ``height_mm + geometry.stack_thickness_mm``.
    gradient_x, gradient_y : ndarray, shape (ny, nx)
        ∂h/∂x, ∂h/∂y that were integrated (last iteration), dimensionless.
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
        Node coordinates, mm: with the finite-amplitude correction, horizontal
        positions on the interface, the sample nodes scaled about the camera axis
        by 1 − (T + h_p)/L (where their rays cross the interface at rest); without
        it, the sample nodes themselves on the pattern plane (P₀ of the sample
        positions) (``grid_plane``).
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
    n_outside: int = 0
    """Nodes with a valid vector masked by the correction: the ray that sees their
    interface point has its sample position off the measured field (extrapolation)."""
    grid_plane: GridPlane = "pattern"
    """Which plane ``x_mm``, ``y_mm`` are on: ``"interface"`` (the correction's nodes are
    true horizontal positions on the interface) or ``"pattern"`` (the linear method's,
    P₀ of the sample positions on the pattern plane z = 0)."""
    level: Level = field(default_factory=lambda: Level("visible_mean", 0.0))
    """The level used (:mod:`fslab.reconstruct.fsss.level`)."""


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
    level: LevelSettings | None = None,
) -> FSSSResult:
    """FS-SS height map from an apparent-displacement field.

    Parameters
    ----------
    dx_mm, dy_mm : array_like, shape (ny, nx)
        Apparent displacement δr, mm on the pattern plane (conventions of
        :mod:`fslab.reconstruct.fsss`); NaN = missing vector.
    geometry : FSSSGeometry
    spacing_mm : float or (dy, dx)
        Node steps in mm along rows (y) and columns (x); signed when an axis
        runs toward −y / −x.
    mask : array_like of bool, shape (ny, nx), optional
        Valid vectors.
    finite_amplitude_correction : bool
        Invert the exact ray geometry at the true interface points and iterate
        (:mod:`fslab.reconstruct.fsss.correction`); False = the linear FS-SS of
        Moisy et al. / the thesis, slope attributed to the sample node.
    max_iter : int
        Maximum correction iterations (≥ 1).
    tol_mm : float
        Stop when max |Δh| between iterations is below this, mm.
    x_mm : array_like, shape (nx,), optional
    y_mm : array_like, shape (ny,), optional
        Node coordinates, mm, relative to the camera axis (P₀ of the sample
        positions); default a grid centred on the axis.  With the correction the
        output height is given on the interface, at these coordinates times
        1 − (T + h_p)/L (:func:`~fslab.reconstruct.fsss.correction.interface_scale`:
        node for node, the interface points the sample nodes' rays cross at rest,
        14 % nearer the axis for a camera at 0.8 m over a 112 mm stack); without it
        the sample nodes are identified with interface positions, as in the linear
        theory (``FSSSResult.grid_plane``).  With the correction, nodes whose
        interface point is seen from off the measured field are masked
        (``FSSSResult.n_outside``).
    sample_position : {"midpoint", "reference", "measurement"}
        Where each vector sits: at the midpoint (p + q)/2 of its reference and
        measurement image positions (PIV with symmetric window deformation;
        default), at the reference-image position q, or at p.
    subtract_mean : bool
        Remove the mean displacement first (see
        :func:`gradient_from_displacement`).
    method : {"lsq", "spectral"}
        Integration (see :func:`integrate_gradient`).
    level : LevelSettings, optional
        How the constant of the integration is fixed
        (:mod:`fslab.reconstruct.fsss.level`; default ``"auto"``: periodic levelling
        of a plane wave, else the mean h_p over the valid nodes).

    Returns
    -------
    FSSSResult
        Absolute liquid thickness at the level ``FSSSResult.level`` says.
    """
    dx = np.array(dx_mm, dtype=np.float64)
    dy = np.array(dy_mm, dtype=np.float64)
    if dx.shape != dy.shape or dx.ndim != 2:
        raise ValueError(
            f"dx_mm, dy_mm shapes {dx.shape}, {dy.shape}: need two equal 2-D arrays (ny, nx)"
        )
    v.choice("sample_position", sample_position, _SAMPLE_POSITIONS)
    max_iter = v.integer("max_iter", max_iter, ge=1)
    tol_mm = v.real("tol_mm", tol_mm, unit="mm", gt=0)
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
    level = LevelSettings() if level is None else level
    if level.region is not None and level.region.shape != dx.shape:
        raise ValueError(f"level region shape {level.region.shape}: must equal the "
                         f"displacement shape {dx.shape}")
    h = integrate_gradient(gx, gy, spacing_mm=(step_y, step_x), mask=valid, method=method) + h_p
    used: list[Level] = []

    def levelled(hh: FloatArray, x_nodes: FloatArray, y_nodes: FloatArray) -> FloatArray:
        out, lev = level_height(hh, x_nodes, y_nodes, valid, h_p, level)
        used[:] = [lev]
        return out

    # the level sees the nodes where their rays cross the interface at rest (the periodic
    # level extends the fitted wave over the footprint, on the interface)
    scale = interface_scale(geometry)
    h = levelled(h, xs * scale, ys * scale)
    if not finite_amplitude_correction:
        return FSSSResult(h, gx, gy, xs, ys, valid, 0, True, 0.0, geometry.h_star_mm,
                          level=used[0])

    cor = correct_height(
        h, dx, dy, valid, xs, ys, geometry, spacing_mm=(step_y, step_x),
        sample_position=sample_position, max_iter=max_iter, tol_mm=tol_mm, method=method,
        level=lambda hh: levelled(hh, xs * scale, ys * scale),
    )
    return FSSSResult(
        cor.height_mm,
        cor.gradient_x,
        cor.gradient_y,
        cor.x_mm,
        cor.y_mm,
        valid & np.isfinite(cor.height_mm),
        len(cor.history_mm),
        cor.converged,
        cor.history_mm[-1],
        geometry.h_star_mm,
        cor.history_mm,
        n_outside=int(cor.outside.sum()),
        grid_plane="interface",
        level=used[0],
    )
