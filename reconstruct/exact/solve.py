"""The exact refraction-stereo inversion: the surface whose refracted rays land where seen.

Each observation is one camera ray (through a measurement pixel ``p``) and the
pattern point ``X`` the reference image shows at the matching reference pixel:
refracted at the unknown surface and through the known layers below, the ray
must land on ``X``. The surface is a uniform bicubic B-spline
(:mod:`fslab.reconstruct.exact.spline`); optionally the liquid's index is one
more unknown. The residuals ``L(p; c) - X`` (mm on the pattern plane) are
minimised by Levenberg-Marquardt with the sparse Jacobian

    dL/dc = dL/dt dt/dc + dL/dg dg/dc,    dt/dc = B(s) / (w_z - g . w_xy),
    dg/dc = grad B(s) + H(s) w_xy dt/dc,

(``t``: distance along the ray to the crossing point ``s``, ``g``, ``H``: the
surface's slope and curvature there, ``B``: the spline basis; implicit
differentiation of ``z(t) = h(x(t), y(t))``), each row touching the 16
coefficients around the crossing point. A small curvature penalty fixes the
coefficients no ray reaches. Rays whose residual stays far above the noise
(caustics, total internal reflection, PIV outliers) are masked and the
surface solved again. The height's uncertainty comes from propagating the
fitted noise through the linearised problem (Monte-Carlo draws reusing one
factorisation).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import splu

from fslab import validate as v
from fslab.reconstruct.exact.forward import Crossing, Optics, crossing, landing, landing_partials
from fslab.reconstruct.exact.spline import SplineGrid

__all__ = ["ExactSettings", "ExactSolution", "Observations", "solve_surface", "start_misfit"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: A residual is never called an outlier below this (mm): 0.02 px at the reference
#: camera, about the PIV noise there, well above the spline's own approximation error.
_MIN_OUTLIER_MM = 1e-3
#: Preconditioned conjugate-gradient iterations before a fresh factorisation.
_CG_ITER = 25
#: Fits, each followed by masking the outliers it reveals (the last one masks nothing).
_MASKING_ROUNDS = 3
#: Median of the norm of a 2-D Gaussian residual in units of its per-axis sigma.
_RAYLEIGH_MEDIAN = math.sqrt(2 * math.log(2))


@dataclass(frozen=True)
class ExactSettings:
    """How the exact inversion is run.

    Parameters
    ----------
    knot_spacing_mm : float or None
        Spline knot spacing; ``None``: twice the PIV vector spacing on the pattern
        (about one knot per PIV window at 50 % overlap, the PIV's own resolution),
        and at most a tenth of the wavelength when the surface's is known, but
        never below the vector spacing (finer knots than data leave surface modes
        that no ray fixes, and the level drifts with them).
    max_iter : int
        Levenberg-Marquardt iterations at most (per masking round).
    tol_mm : float
        Converged when no coefficient changes by more than this, or the cost by
        less than a part in 1e10.
    smoothing : float
        Weight of the curvature penalty against the residuals (both in mm): small,
        so that it only fixes what no ray sees (its effect on a sampled wave is
        below 1e-6 of the amplitude).
    fit_index : bool
        Also estimate the liquid's refractive index.
    outlier_sigma : float
        Rays whose residual exceeds this many noise sigmas are masked.
    start : {"auto", "slope", "flat"}
        Start surface: the slope estimator's heights, or a flat surface at their
        mean (the dz estimator's mean level); ``"auto"``: whichever of the two
        lands the rays closer to their targets (:func:`start_misfit`).
    uncertainty_draws : int
        Monte-Carlo draws for the height's uncertainty (0: none).
    seed : int
        Seed of those draws.
    """

    knot_spacing_mm: float | None = None
    max_iter: int = 40
    tol_mm: float = 1e-5
    smoothing: float = 1e-2
    fit_index: bool = False
    outlier_sigma: float = 5.0
    start: Literal["auto", "slope", "flat"] = "auto"
    uncertainty_draws: int = 32
    seed: int = 0

    def __post_init__(self) -> None:
        c = "exact"
        if self.knot_spacing_mm is not None:
            v.store(self, "knot_spacing_mm", v.real(f"{c}.knot_spacing_mm",
                                                    self.knot_spacing_mm, unit="mm", gt=0))
        v.store(self, "max_iter", v.integer(f"{c}.max_iter", self.max_iter, ge=1, le=500))
        v.store(self, "tol_mm", v.real(f"{c}.tol_mm", self.tol_mm, unit="mm", gt=0))
        v.store(self, "smoothing", v.real(f"{c}.smoothing", self.smoothing, ge=0))
        v.store(self, "fit_index", v.boolean(f"{c}.fit_index", self.fit_index))
        v.store(self, "outlier_sigma", v.real(f"{c}.outlier_sigma", self.outlier_sigma, gt=1))
        v.choice(f"{c}.start", self.start, ("auto", "slope", "flat"))
        v.store(self, "uncertainty_draws", v.integer(f"{c}.uncertainty_draws",
                                                     self.uncertainty_draws, ge=0, le=1000))
        v.store(self, "seed", v.integer(f"{c}.seed", self.seed, ge=0))


@dataclass(frozen=True, eq=False)
class Observations:
    """One ray per PIV vector and camera, and the pattern point it must land on.

    Attributes
    ----------
    camera : ndarray (N,) int
        Which camera each ray belongs to (index into ``names``).
    origin, direction : ndarray (N, 3)
        A point of the ray above the interface and its unit direction, downward.
    target_mm : ndarray (N, 2)
        The pattern point on z = 0 the reference image shows for that ray.
    names : tuple of str
        Camera names.
    cell : ndarray (N,) int
        Where the ray's PIV vector sits in its camera's vector grid (flat index),
        for residual maps.
    """

    camera: NDArray[np.int64]
    origin: FloatArray
    direction: FloatArray
    target_mm: FloatArray
    names: tuple[str, ...]
    cell: NDArray[np.int64]

    def __post_init__(self) -> None:
        n = len(self.camera)
        shapes = {"origin": (n, 3), "direction": (n, 3), "target_mm": (n, 2), "cell": (n,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"Observations.{name}: shape {getattr(self, name).shape}, "
                                 f"expected {shape}")
        if not np.all(self.direction[:, 2] < 0):
            raise ValueError("Observations.direction: every ray must point down (z < 0)")


@dataclass(frozen=True, eq=False)
class ExactSolution:
    """The surface found, how well it reproduces the observations, and its uncertainty.

    Attributes
    ----------
    grid, coef : the spline surface
    index_liquid, index_sigma : float
        The liquid's index (fitted or given) and its uncertainty (0 if given).
    index_level_correlation : float
        When the index is fitted: the correlation of its error with the error of
        the mean level (Monte-Carlo). Near +-1 the data cannot tell a deeper,
        weaker refractor from a shallower, stronger one (a flat surface, to first
        order ``h (1 - 1/n)`` only), and both may be off; NaN when not fitted.
    residual_mm : ndarray (N, 2)
        Landing minus target per ray at the solution (NaN where the ray was not used).
    used, masked : ndarray (N,) bool
        Rays in the final fit; rays masked as outliers.
    crossing_mm : ndarray (N, 2)
        Where each ray crosses the surface (NaN where it does not).
    noise_mm : float
        Residual noise per axis, fitted (the observations' sigma).
    iterations : int
    converged : bool
    draws : ndarray (K, size)
        Coefficient perturbations of the Monte-Carlo draws.
    """

    grid: SplineGrid
    coef: FloatArray
    index_liquid: float
    index_sigma: float
    index_level_correlation: float
    residual_mm: FloatArray
    used: BoolArray
    masked: BoolArray
    crossing_mm: FloatArray
    noise_mm: float
    iterations: int
    converged: bool
    draws: FloatArray

    def height(self, x_mm: FloatArray, y_mm: FloatArray) -> FloatArray:
        """Elevation at points (NaN outside the grid)."""
        return self.grid.evaluate(self.coef, np.ravel(x_mm), np.ravel(y_mm))[0].reshape(
            np.shape(x_mm))

    def height_sigma(self, x_mm: FloatArray, y_mm: FloatArray) -> FloatArray:
        """One-sigma uncertainty of the elevation at points (NaN without draws)."""
        shape = np.shape(x_mm)
        if not len(self.draws):
            return np.full(shape, np.nan)
        b = self.grid.basis(np.ravel(x_mm), np.ravel(y_mm))
        samples = np.stack([b.apply(b.value, d) for d in self.draws])
        return np.where(b.inside, samples.std(axis=0), np.nan).reshape(shape)


def _jacobian(obs: Observations, cr: Crossing, optics: Optics, rows: NDArray[np.int64],
              size: int, fit_index: bool) -> tuple[FloatArray, sp.csr_matrix]:
    """Residuals (2R,) and the sparse Jacobian (2R, size [+1]) of the rays ``rows``."""
    o, w = obs.origin[rows], obs.direction[rows]
    t, g, hess = cr.t[rows], cr.slope[rows], cr.hessian[rows]
    land, d_t, d_g, d_n = landing_partials(o, w, t, g, optics, index=fit_index)
    resid = (land - obs.target_mm[rows]).reshape(-1)
    b = cr.basis
    denom = w[:, 2] - np.einsum("ni,ni->n", g, w[:, :2])
    dt_dc = b.value[rows] / denom[:, None]  # (R, 16)
    hw = np.einsum("nab,nb->na", hess, w[:, :2])  # H w_xy (R, 2)
    dg_dc = [b.dx[rows] + hw[:, 0:1] * dt_dc, b.dy[rows] + hw[:, 1:2] * dt_dc]
    blocks = []
    for a in range(2):
        blocks.append(d_t[:, a:a + 1] * dt_dc + d_g[:, a, 0:1] * dg_dc[0]
                      + d_g[:, a, 1:2] * dg_dc[1])
    vals = np.stack(blocks, axis=1).reshape(-1)  # (R, 2, 16) -> row 2r + a
    idx = np.repeat(b.index[rows][:, None, :], 2, axis=1).reshape(-1)
    row_ids = np.repeat(np.arange(2 * len(rows)), 16)
    ncol = size + (1 if fit_index else 0)
    jac = sp.csr_matrix((vals, (row_ids, idx)), shape=(2 * len(rows), ncol))
    if fit_index and d_n is not None:
        col = sp.csr_matrix((d_n.reshape(-1), (np.arange(2 * len(rows)),
                                               np.full(2 * len(rows), size))),
                            shape=(2 * len(rows), ncol))
        jac = (jac + col).tocsr()
    return resid, jac


def _state(obs: Observations, grid: SplineGrid, coef: FloatArray, optics: Optics,
           t0: FloatArray, use: BoolArray) -> tuple[Crossing, FloatArray, BoolArray]:
    """Crossings, residuals (N, 2; NaN where unusable) and which rays can be used."""
    cr = crossing(obs.origin, obs.direction, grid, coef, t0)
    land, ok = landing(obs.origin, obs.direction, cr.t, cr.slope, optics)
    ok &= cr.ok & use
    resid = np.where(ok[:, None], land - obs.target_mm, np.nan)
    return cr, resid, ok


def solve_surface(obs: Observations, grid: SplineGrid, coef0: FloatArray, optics: Optics,
                  settings: ExactSettings = ExactSettings()) -> ExactSolution:
    """The spline surface (and the index, when asked) whose refracted rays land on the targets.

    Parameters
    ----------
    obs : Observations
    grid : SplineGrid
        The knot grid (its interior must cover the crossing points).
    coef0 : ndarray (grid.size,)
        Start surface.
    optics : Optics
        The media; ``index_liquid`` is the start value when ``settings.fit_index``.
    settings : ExactSettings

    Returns
    -------
    ExactSolution

    Raises
    ------
    ValueError
        If too few rays cross the start surface inside the grid.
    """
    coef = np.array(coef0, dtype=np.float64)
    index = optics.index_liquid
    size = grid.size
    penalty = grid.smoothing() * settings.smoothing
    pen_surface = (penalty.T @ penalty).tocsc()
    use = np.ones(len(obs.camera), dtype=bool)
    masked = np.zeros(len(obs.camera), dtype=bool)
    # start each ray at the start surface's mean level
    level = float(np.nanmean(coef))
    t0 = (obs.origin[:, 2] - level) / -obs.direction[:, 2]
    iterations, converged = 0, False
    # the surface first, at the given index; then, when asked, the index with it: from a
    # poor start the index would otherwise take up the level's error (to first order the
    # rays depend on depth and index only through h (1 - 1/n)) and crawl back slowly
    for fit_index in (False, True) if settings.fit_index else (False,):
        stage = dataclasses.replace(settings, fit_index=fit_index)
        pen_ata = (sp.block_diag([pen_surface, sp.csc_matrix((1, 1))], format="csc")
                   if fit_index else pen_surface)
        for _round in range(_MASKING_ROUNDS):
            coef, index, it, converged, t0 = _levenberg_marquardt(
                obs, grid, coef, optics, index, t0, use, pen_ata, stage)
            iterations += it
            if fit_index and _round == 0:
                # rays masked at the given index are examined again once the index is free:
                # at a wrong index the residuals of good rays are large too
                use[:] = True
                masked[:] = False
            cr, resid, ok = _state(obs, grid, coef, optics.with_index(index), t0, use)
            noise = _noise(resid[ok])
            norm = np.linalg.norm(np.nan_to_num(resid), axis=1)
            bad = ok & (norm > max(settings.outlier_sigma * noise, _MIN_OUTLIER_MM))
            if not bad.any():
                break
            masked |= bad
            use &= ~bad
    cr, resid, ok = _state(obs, grid, coef, optics.with_index(index), t0, use)
    noise = _noise(resid[ok])
    draws, index_sigma, corr = _uncertainty(obs, cr, optics.with_index(index), ok, size,
                                            pen_ata, noise, settings)
    return ExactSolution(
        grid=grid, coef=coef, index_liquid=index, index_sigma=index_sigma,
        index_level_correlation=corr, residual_mm=resid,
        used=ok, masked=masked, crossing_mm=np.where(cr.ok[:, None], cr.point[:, :2], np.nan),
        noise_mm=noise, iterations=iterations, converged=converged, draws=draws)


def start_misfit(obs: Observations, grid: SplineGrid, coef: FloatArray,
                 optics: Optics) -> float:
    """How far a start surface is from the observations: the median over all rays of
    the landing residual's length (mm), a ray that misses the surface or the grid
    counting as infinitely far.

    The median ignores the rays a poor start loses, as long as they are fewer than
    half; a start that loses more is infinitely far.
    """
    level = float(np.mean(coef))
    t0 = (obs.origin[:, 2] - level) / -obs.direction[:, 2]
    _, resid, ok = _state(obs, grid, coef, optics, t0, np.ones(len(obs.camera), dtype=bool))
    norm = np.where(ok, np.linalg.norm(np.nan_to_num(resid), axis=1), np.inf)
    return float(np.median(norm)) if len(norm) else math.inf


def _noise(resid: FloatArray) -> float:
    """Robust per-axis sigma of 2-D residuals (from the median of their norm)."""
    if not len(resid):
        return math.nan
    return float(np.median(np.linalg.norm(resid, axis=1)) / _RAYLEIGH_MEDIAN)


class _Solver:
    """Solves ``(A + lam D) x = b`` for the slowly changing matrices of the iterations.

    A factorisation (SuperLU) of one matrix preconditions conjugate gradients on
    the next ones; when they stop converging quickly the matrix is factorised
    again. A sparse direct solve of every step costs most of the inversion's time
    otherwise.
    """

    def __init__(self) -> None:
        self.lu: Any = None

    def solve(self, mat: sp.csc_matrix, rhs: FloatArray) -> FloatArray:
        from scipy.sparse.linalg import LinearOperator, cg

        if self.lu is not None:
            pre = LinearOperator(mat.shape, matvec=self.lu.solve, dtype=np.float64)
            x, info = cg(mat, rhs, M=pre, rtol=1e-9, maxiter=_CG_ITER)
            if info == 0:
                return np.asarray(x, np.float64)
        self.lu = splu(mat.tocsc())
        return np.asarray(self.lu.solve(rhs), np.float64)


def _levenberg_marquardt(obs: Observations, grid: SplineGrid, coef: FloatArray, optics: Optics,
                         index: float, t0: FloatArray, use: BoolArray, pen_ata: sp.csc_matrix,
                         settings: ExactSettings
                         ) -> tuple[FloatArray, float, int, bool, FloatArray]:
    size = grid.size
    lam = 1e-3
    solver = _Solver()

    def params() -> FloatArray:
        return np.append(coef, index) if settings.fit_index else coef

    def cost_of(resid: FloatArray, p: FloatArray) -> float:
        return float(np.nansum(resid**2) + p @ (pen_ata @ p))

    cr, resid, ok = _state(obs, grid, coef, optics.with_index(index), t0, use)
    if ok.sum() < 4:
        raise ValueError(f"exact: only {int(ok.sum())} rays cross the start surface inside "
                         "the spline grid")
    for it in range(1, settings.max_iter + 1):
        rows = np.flatnonzero(ok)
        r, jac = _jacobian(obs, cr, optics.with_index(index), rows, size, settings.fit_index)
        p = params()
        ata = (jac.T @ jac).tocsc() + pen_ata
        grad = jac.T @ r + pen_ata @ p
        diag = ata.diagonal()
        damp = sp.diags(np.maximum(diag, 1e-12 * max(diag.max(), 1e-30)), format="csc")
        accepted = False
        for _ in range(12):
            step = -solver.solve((ata + lam * damp).tocsc(), grad)
            trial = p + step
            c_new = trial[:size]
            n_new = float(trial[size]) if settings.fit_index else index
            cr_new, resid_new, ok_new = _state(obs, grid, c_new, optics.with_index(n_new),
                                               cr.t, use)
            # A step must keep every ray usable before it and lower the cost on those rays.
            # Were rays allowed to drop out (and others to come back with large residuals
            # in the next iteration), the cost of one fixed set of rays would not decrease
            # from step to step: from a poor start the iterations then wander with steps of
            # hundreds of mm, and round-off (another BLAS kernel) decides where they end.
            # A shorter (more damped) step keeps the rays that a long one loses.
            new_cost = cost_of(resid_new[ok], trial)
            old_cost = cost_of(resid[ok], p)
            if new_cost <= old_cost and not (ok & ~ok_new).any():
                accepted = True
                break
            lam *= 10
        if not accepted:
            return coef, index, it, False, cr.t
        coef, index = c_new, n_new
        cr, resid, ok, t0 = cr_new, resid_new, ok_new, cr_new.t
        # Marquardt's damping shortens a step, and the decrease it brings, by about
        # 1 + lam: a short step at a large damping is the damping's, not a minimum's
        # (a start that loses rays with every long step ends so), so both tests scale by it
        undamped = 1.0 + lam
        lam = max(lam / 10, 1e-9)
        if (undamped * np.max(np.abs(step)) < settings.tol_mm
                or undamped * (old_cost - new_cost) <= 1e-10 * max(old_cost, 1e-300)):
            return coef, index, it, True, t0
    return coef, index, settings.max_iter, False, t0


def _uncertainty(obs: Observations, cr: Crossing, optics: Optics, ok: BoolArray, size: int,
                 pen_ata: sp.csc_matrix, noise: float, settings: ExactSettings
                 ) -> tuple[FloatArray, float, float]:
    """Monte-Carlo coefficient perturbations for the fitted noise; the index's sigma and
    its correlation with the mean level (NaN without an index fit)."""
    k = settings.uncertainty_draws
    if k == 0 or not math.isfinite(noise) or ok.sum() < 4:
        return np.zeros((0, size)), 0.0, math.nan
    rows = np.flatnonzero(ok)
    _, jac = _jacobian(obs, cr, optics, rows, size, settings.fit_index)
    lu = splu(((jac.T @ jac).tocsc() + pen_ata).tocsc())
    rng = np.random.default_rng(settings.seed)
    eps = rng.normal(0.0, noise, size=(jac.shape[0], k))
    delta = lu.solve(np.asarray(jac.T @ eps))  # (size [+1], K)
    draws = delta[:size].T
    if not settings.fit_index:
        return draws, 0.0, math.nan
    level = draws.mean(axis=1)
    corr = float(np.corrcoef(delta[size], level)[0, 1]) if k > 2 else math.nan
    return draws, float(np.std(delta[size])), corr
