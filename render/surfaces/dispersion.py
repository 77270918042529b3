"""Linear capillary-gravity waves on a liquid of finite depth: the dispersion relation.

ω² = (g k + σ k³ / ρ) tanh(k d), for wavenumber k, depth d, gravity g, surface
tension σ and density ρ (inviscid, irrotational, flat bottom, small slopes).
Wavenumbers are in rad/mm as everywhere in fslab; the liquid's properties in
SI units as they are tabulated.  The defaults are water at 20 °C.

>>> round(float(phase_speed_mm_per_s(2 * 3.141592653589793 / 17.1, Liquid())), 1)  # slowest
231.3
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.validate import field, optional_real, real, store

__all__ = ["Liquid", "angular_frequency_rad_per_s", "group_speed_mm_per_s",
           "phase_speed_mm_per_s"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Liquid:
    """A liquid layer for the dispersion relation.

    Parameters
    ----------
    depth_mm : float or None
        Depth of the liquid (mm), > 0; ``None``: deep water (tanh(k d) = 1).
    surface_tension_n_per_m : float
        σ (N/m), >= 0; water at 20 °C: 0.0728.
    density_kg_per_m3 : float
        ρ (kg/m³), > 0; water at 20 °C: 998.2.
    gravity_m_per_s2 : float
        g (m/s²), >= 0.
    """

    depth_mm: float | None = None
    surface_tension_n_per_m: float = 0.0728
    density_kg_per_m3: float = 998.2
    gravity_m_per_s2: float = 9.81

    def __post_init__(self) -> None:
        store(self, "depth_mm",
              optional_real(field(self, "depth_mm"), self.depth_mm, unit="mm", gt=0.0))
        store(self, "surface_tension_n_per_m",
              real(field(self, "surface_tension_n_per_m"), self.surface_tension_n_per_m,
                   unit="N/m", ge=0.0))
        store(self, "density_kg_per_m3",
              real(field(self, "density_kg_per_m3"), self.density_kg_per_m3, unit="kg/m^3",
                   gt=0.0))
        store(self, "gravity_m_per_s2",
              real(field(self, "gravity_m_per_s2"), self.gravity_m_per_s2, unit="m/s^2",
                   ge=0.0))
        if self.gravity_m_per_s2 == 0.0 and self.surface_tension_n_per_m == 0.0:
            raise ValueError("Liquid: gravity_m_per_s2 and surface_tension_n_per_m are both 0: "
                             "no restoring force, no waves")


def _terms(k_per_mm: ArrayLike, liquid: Liquid) -> tuple[FloatArray, FloatArray, FloatArray]:
    """k (1/m), the restoring term g k + σ k³/ρ (1/s²) and tanh(k d) (1 in deep water)."""
    k = np.asarray(k_per_mm, dtype=np.float64) * 1e3
    restoring = (liquid.gravity_m_per_s2 * k
                 + liquid.surface_tension_n_per_m / liquid.density_kg_per_m3 * k**3)
    depth = 1.0 if liquid.depth_mm is None else np.tanh(k * liquid.depth_mm * 1e-3)
    return k, restoring, np.asarray(depth, dtype=np.float64)


def angular_frequency_rad_per_s(k_per_mm: ArrayLike, liquid: Liquid) -> FloatArray:
    """ω(k) (rad/s) of waves of wavenumber ``k_per_mm`` (rad/mm, >= 0) on ``liquid``."""
    _, restoring, depth = _terms(k_per_mm, liquid)
    return np.asarray(np.sqrt(restoring * depth), dtype=np.float64)


def phase_speed_mm_per_s(k_per_mm: ArrayLike, liquid: Liquid) -> FloatArray:
    """ω / k (mm/s) at wavenumber ``k_per_mm`` (rad/mm, > 0)."""
    k = np.asarray(k_per_mm, dtype=np.float64)
    return np.asarray(angular_frequency_rad_per_s(k, liquid) / k, dtype=np.float64)


def group_speed_mm_per_s(k_per_mm: ArrayLike, liquid: Liquid) -> FloatArray:
    """dω/dk (mm/s) at wavenumber ``k_per_mm`` (rad/mm, > 0): how fast energy travels."""
    k_m, restoring, depth = _terms(k_per_mm, liquid)
    omega = np.sqrt(restoring * depth)
    d_restoring = (liquid.gravity_m_per_s2
                   + 3.0 * liquid.surface_tension_n_per_m / liquid.density_kg_per_m3 * k_m**2)
    if liquid.depth_mm is None:
        d_depth = np.zeros_like(k_m)
    else:
        d = liquid.depth_mm * 1e-3
        d_depth = d / np.cosh(k_m * d) ** 2
    d_omega2 = d_restoring * depth + restoring * d_depth  # d(ω²)/dk, k in 1/m
    return np.asarray(d_omega2 / (2.0 * omega) * 1e3, dtype=np.float64)
