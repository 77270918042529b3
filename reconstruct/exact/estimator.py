"""The ``exact`` stereo estimator: from the cameras' PIV and mappings to a height map.

For each camera and each valid PIV vector (midpoint ``m``, displacement ``d``,
reference -> measurement) the measurement pixel is ``p = m + d/2`` and the
reference pixel ``q = m - d/2``. The reference image has no interface, so the
mapping takes ``q`` to the pattern point ``X`` on z = 0; the camera ray through
``p`` (the line through its points at z = 0 and at a height above the surface,
from the same mapping) must, refracted at the surface, land on ``X``. Every
camera given adds its rays: two make the level determined, a third (the
vertical camera) adds slope information where the others are weakest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.reconstruct.calibration import Mapping, image_to_object
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.exact.forward import Optics
from fslab.reconstruct.exact.solve import (
    ExactSettings,
    ExactSolution,
    Observations,
    solve_surface,
    start_misfit,
)
from fslab.reconstruct.exact.spline import SplineGrid

__all__ = ["ExactHeights", "exact_heights", "observations_from_piv"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def observations_from_piv(mappings: Sequence[Mapping], fields: Sequence[DisplacementField],
                          names: Sequence[str], *, z_top_mm: float) -> Observations:
    """One ray per valid PIV vector of each camera, with the pattern point it must reach.

    Parameters
    ----------
    mappings, fields, names : sequences of equal length
        Each camera's object -> image mapping, reference -> measurement PIV and name.
    z_top_mm : float
        A height above the whole interface: the ray is the line through the
        points the mapping puts at ``z = 0`` and ``z = z_top_mm`` for the pixel.
    """
    cams, origins, dirs, targets, cells = [], [], [], [], []
    for k, (mp, res) in enumerate(zip(mappings, fields, strict=True)):
        mx, my = np.meshgrid(res.x_px, res.y_px)
        ok = res.valid & np.isfinite(res.u_px) & np.isfinite(res.v_px)
        cell = np.flatnonzero(ok.ravel())
        m = np.column_stack([mx[ok], my[ok]])
        d = np.column_stack([res.u_px[ok], res.v_px[ok]])
        p, q = m + d / 2, m - d / 2
        target = image_to_object(mp, q, z_mm=0.0)
        low = image_to_object(mp, p, z_mm=0.0)
        high = image_to_object(mp, p, z_mm=z_top_mm)
        origin = np.column_stack([high, np.full(len(high), z_top_mm)])
        direction = np.column_stack([low - high, np.full(len(low), -z_top_mm)])
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        good = np.isfinite(target).all(axis=1) & np.isfinite(direction).all(axis=1)
        cams.append(np.full(int(good.sum()), k, dtype=np.int64))
        origins.append(origin[good])
        dirs.append(direction[good])
        targets.append(target[good])
        cells.append(cell[good])
    return Observations(camera=np.concatenate(cams), origin=np.concatenate(origins),
                        direction=np.concatenate(dirs), target_mm=np.concatenate(targets),
                        names=tuple(names), cell=np.concatenate(cells))


@dataclass(frozen=True, eq=False)
class ExactHeights:
    """The exact estimator's result on the object grid.

    Attributes
    ----------
    elevation_mm, sigma_mm : ndarray (ny, nx)
        Interface elevation above the pattern and its one-sigma uncertainty
        (NaN where fewer than two cameras' rays cross within one knot spacing, or
        the uncertainty is over :data:`UNCERTAIN` times its median).
    solution : ExactSolution
        The solver's full result (rays, residuals, index, iterations).
    observations : Observations
    start : str
        Which start surface was used (``"slope"`` or ``"flat"``).
    """

    elevation_mm: FloatArray
    sigma_mm: FloatArray
    solution: ExactSolution
    observations: Observations
    start: str

    def _on_vector_grid(self, per_ray: NDArray[Any], camera: int, shape: tuple[int, int],
                        fill: Any) -> NDArray[Any]:
        """One camera's rays' values placed on its vector grid (ny, nx, ...), ``fill``
        where it has no ray."""
        out = np.full((shape[0] * shape[1], *per_ray.shape[1:]), fill, dtype=per_ray.dtype)
        mine = self.observations.camera == camera
        out[self.observations.cell[mine]] = per_ray[mine]
        return out.reshape(*shape, *per_ray.shape[1:])

    def residual_map(self, camera: int, shape: tuple[int, int]) -> FloatArray:
        """The residual (landing minus target, mm) of one camera's rays on its vector grid,
        (ny, nx, 2); NaN where the vector was invalid or its ray not used."""
        return self._on_vector_grid(self.solution.residual_mm, camera, shape, np.nan)

    def masked_map(self, camera: int, shape: tuple[int, int]) -> BoolArray:
        """Which of one camera's vectors (ny, nx) had their ray masked as an outlier."""
        return self._on_vector_grid(self.solution.masked, camera, shape, False)

    def masked_per_camera(self) -> dict[str, tuple[int, int]]:
        """Per camera name: (rays masked as outliers, rays of that camera)."""
        return {name: (int(self.solution.masked[self.observations.camera == k].sum()),
                       int((self.observations.camera == k).sum()))
                for k, name in enumerate(self.observations.names)}


#: Knots per wavelength at least, when the surface's wavelength is known: a cubic spline
#: then represents the wave to about 3e-4 of its amplitude (at 4 knots per wavelength the
#: error is a few percent).
KNOTS_PER_WAVELENGTH = 10


#: Fewest finite start heights for a spline fit of the start surface (one knot cell's
#: 4 x 4 coefficients).
_MIN_START_POINTS = 16


#: Heights whose uncertainty exceeds this many times the median are not reported: the
#: edges of the region the rays cover, where the spline is held from one side only.
UNCERTAIN = 5.0


def exact_heights(mappings: Sequence[Mapping], fields: Sequence[DisplacementField],
                  names: Sequence[str], optics: Optics, x_mm: FloatArray, y_mm: FloatArray,
                  start_mm: FloatArray, *, settings: ExactSettings | None = None,
                  wavelength_mm: float | None = None) -> ExactHeights:
    """Invert every camera's rays for the surface, reported on the object grid.

    Parameters
    ----------
    mappings, fields, names : sequences of equal length (2 or more cameras)
    optics : Optics
        Indices and the layers under the liquid (``index_liquid`` is the start
        value when the index is fitted).
    x_mm, y_mm : ndarray
        The object grid (the same as the other estimators').
    start_mm : ndarray (ny, nx)
        Start surface on that grid (e.g. the slope estimator's elevation). With
        ``settings.start == "flat"``, or when it has fewer than 16 finite heights,
        a flat surface at its finite mean is the start instead; with ``"auto"``
        whichever of the two lands the rays closer to their targets.
    settings : ExactSettings, optional
    wavelength_mm : float, optional
        The surface's wavelength, when known: the default knot spacing is then at
        most 1/:data:`KNOTS_PER_WAVELENGTH` of it, but not below the grid spacing.
    """
    settings = settings or ExactSettings()
    if len(mappings) < 2:
        raise ValueError(f"exact: needs at least two cameras, got {len(mappings)}")
    finite = np.isfinite(start_mm)
    if not finite.any():
        raise ValueError("exact: the start surface has no finite height")
    start: str = settings.start if finite.sum() >= _MIN_START_POINTS else "flat"
    level = float(np.nanmean(start_mm))
    vector_spacing = float(np.mean(np.diff(x_mm)))
    spacing = settings.knot_spacing_mm or 2 * vector_spacing
    if settings.knot_spacing_mm is None and wavelength_mm:
        spacing = max(vector_spacing, min(spacing, wavelength_mm / KNOTS_PER_WAVELENGTH))
    grid = SplineGrid.covering(x_mm, y_mm, spacing)
    xx, yy = np.meshgrid(x_mm, y_mm)
    z_top = float(np.nanmax(start_mm)) + 0.25 * abs(level) + 3.0
    obs = observations_from_piv(mappings, fields, names, z_top_mm=z_top)
    starts = {"flat": np.full(grid.size, level)}
    if start != "flat":
        starts["slope"] = grid.fit(xx, yy, start_mm)
    if start == "auto":
        # a slope estimator's heights can be far off where the slopes are steep (and its
        # extrapolation beyond them further still), a flat surface where the wave is deep:
        # the iterations start from the one whose rays land nearer their targets
        start = min(starts, key=lambda k: start_misfit(obs, grid, starts[k], optics))
    coef0 = starts[start]
    sol = solve_surface(obs, grid, coef0, optics, settings)
    elevation = sol.height(xx, yy)
    sigma = sol.height_sigma(xx, yy)
    seen = _coverage(sol, obs, xx, yy, spacing)
    if np.isfinite(sigma[seen]).any():  # edges the rays barely constrain
        seen &= ~(sigma > UNCERTAIN * np.nanmedian(sigma[seen]))
    return ExactHeights(elevation_mm=np.where(seen, elevation, np.nan),
                        sigma_mm=np.where(seen, sigma, np.nan), solution=sol,
                        observations=obs, start=start)


def _coverage(sol: ExactSolution, obs: Observations, xx: FloatArray, yy: FloatArray,
              spacing: float) -> NDArray[np.bool_]:
    """Grid points with used rays of at least two cameras crossing within one knot spacing.

    Where only one camera sees the surface its level is not determined (one view
    gives slopes, the second the parallax that fixes the level).
    """
    from scipy.spatial import cKDTree

    query = np.column_stack([xx.ravel(), yy.ravel()])
    seen = np.zeros(len(query), dtype=np.int64)
    for k in range(len(obs.names)):
        pts = sol.crossing_mm[sol.used & (obs.camera == k)]
        if len(pts):
            dist, _ = cKDTree(pts).query(query, distance_upper_bound=spacing)
            seen += np.isfinite(dist)
    return (seen >= 2).reshape(xx.shape)
