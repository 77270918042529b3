"""Exact refraction-stereo inversion: the surface whose refracted rays land where the cameras saw.

:mod:`~fslab.reconstruct.exact.spline` (the surface: a uniform bicubic
B-spline), :mod:`~fslab.reconstruct.exact.forward` (a ray refracted at the
surface and through the layers below, landing on the pattern plane) and
:mod:`~fslab.reconstruct.exact.solve` (Levenberg-Marquardt on all rays of all
cameras, with a sparse Jacobian). Pure numpy/scipy: it needs the cameras'
mappings, the PIV and the stack, never the truth.
"""

from fslab.reconstruct.exact.estimator import ExactHeights, exact_heights, observations_from_piv
from fslab.reconstruct.exact.forward import Optics
from fslab.reconstruct.exact.solve import (
    ExactSettings,
    ExactSolution,
    Observations,
    solve_surface,
)
from fslab.reconstruct.exact.spline import SplineGrid

__all__ = ["ExactHeights", "ExactSettings", "ExactSolution", "Observations", "Optics",
           "SplineGrid", "exact_heights", "observations_from_piv", "solve_surface"]
