"""Interfaces that change in time: linear capillary-gravity waves on a liquid.

:class:`TravellingCosine` is a plane cosine wave moving at the phase speed of
the dispersion relation (or at a given speed); :class:`ExpandingRipple` is the
circular ripple that spreads from a Gaussian hump of liquid released at rest
at t = 0 (the linear Cauchy-Poisson problem, the classic model of the rings
after a drop impact).  Each is a :class:`~fslab.render.surfaces.Surface` at
its ``time_s``; :meth:`~fslab.render.surfaces.Surface.at_time` gives another
instant, and a scene's ``[series]`` renders one frame per instant.  The
liquid is :class:`~fslab.render.surfaces.dispersion.Liquid` (water at 20 °C,
deep unless ``depth_mm`` is given).

>>> w = TravellingCosine(20.0, 0.5, 17.1)       # deep water: the slowest wave, 231 mm/s
>>> round(w.speed_mm_per_s, 1)
231.3
>>> later = w.at_time(0.01)                     # 2.3 mm further along +x
>>> bool(abs(later.height_mm(2.313, 0.0) - w.height_mm(0.0, 0.0)) < 1e-3)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike
from scipy import interpolate, special

from fslab.render.surfaces.base import FloatArray, Surface, _asfloat, _distance_range, _out
from fslab.render.surfaces.dispersion import (
    Liquid,
    angular_frequency_rad_per_s,
    group_speed_mm_per_s,
)
from fslab.render.surfaces.waves import Cosine
from fslab.validate import field as where
from fslab.validate import optional_real, real, real_pair, store

__all__ = ["ExpandingRipple", "TravellingCosine"]


def _check_liquid(obj: Any) -> None:
    """Check the liquid's fields (through :class:`Liquid`, named as the surface's)."""
    try:
        obj.liquid  # noqa: B018 - builds and validates the Liquid
    except ValueError as exc:
        raise ValueError(str(exc).replace("Liquid", type(obj).__name__, 1)) from None


def _liquid(obj: Any) -> Liquid:
    """The :class:`Liquid` of a wave's ``depth_mm`` and fluid-property fields."""
    return Liquid(obj.depth_mm, obj.surface_tension_n_per_m, obj.density_kg_per_m3,
                  obj.gravity_m_per_s2)


def _check_time(obj: Any) -> None:
    store(obj, "time_s", real(where(obj, "time_s"), obj.time_s, unit="s"))


@dataclass(frozen=True)
class TravellingCosine(Surface):
    """A plane cosine wave travelling along its wave vector.

    h = mean + A cos(k (x cos θ + y sin θ) − ω t + φ), k = 2π/λ, with ω from the
    capillary-gravity dispersion relation of the liquid, or ω = 2π c/λ for a
    given phase speed c (a machined wave moved on a rail).

    Parameters
    ----------
    mean_height_mm, amplitude_mm, wavelength_mm, orientation_deg, phase_deg
        As :class:`~fslab.render.surfaces.Cosine` (at t = 0).
    time_s : float, optional
        The instant (s).
    phase_speed_mm_per_s : float, optional
        Phase speed c (mm/s; negative: towards −θ); None: from the dispersion relation.
    depth_mm : float, optional
        Liquid depth (mm); None: deep water.
    surface_tension_n_per_m, density_kg_per_m3, gravity_m_per_s2 : float, optional
        The liquid (default water at 20 °C).
    """

    kind: ClassVar[str] = "travelling_cosine"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    orientation_deg: float = 0.0
    phase_deg: float = 0.0
    time_s: float = 0.0
    phase_speed_mm_per_s: float | None = None
    depth_mm: float | None = None
    surface_tension_n_per_m: float = 0.0728
    density_kg_per_m3: float = 998.2
    gravity_m_per_s2: float = 9.81

    def __post_init__(self) -> None:
        self._still  # noqa: B018 - validates the wave's own fields as a Cosine
        _check_time(self)
        store(self, "phase_speed_mm_per_s", optional_real(
            where(self, "phase_speed_mm_per_s"), self.phase_speed_mm_per_s, unit="mm/s"))
        _check_liquid(self)

    @property
    def liquid(self) -> Liquid:
        """The liquid the wave travels on."""
        return _liquid(self)

    @property
    def angular_frequency_rad_per_s(self) -> float:
        """ω (rad/s)."""
        k = 2.0 * math.pi / self.wavelength_mm
        if self.phase_speed_mm_per_s is not None:
            return k * self.phase_speed_mm_per_s
        return float(angular_frequency_rad_per_s(k, self.liquid))

    @property
    def speed_mm_per_s(self) -> float:
        """The speed the crests move at (mm/s)."""
        return self.angular_frequency_rad_per_s * self.wavelength_mm / (2.0 * math.pi)

    @property
    def period_s(self) -> float:
        """Wave period 2π/ω (s); inf for a wave that does not move."""
        omega = abs(self.angular_frequency_rad_per_s)
        return math.inf if omega == 0.0 else 2.0 * math.pi / omega

    @property
    def _still(self) -> Cosine:
        """The plane cosine wave this one is at ``time_s``."""
        return Cosine(self.mean_height_mm, self.amplitude_mm, self.wavelength_mm,
                      self.orientation_deg, self.phase_deg)

    @property
    def _now(self) -> Cosine:
        moved = math.degrees(self.angular_frequency_rad_per_s * self.time_s)
        return Cosine(self.mean_height_mm, self.amplitude_mm, self.wavelength_mm,
                      self.orientation_deg, math.fmod(self.phase_deg - moved, 360.0))

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        return self._now.height_mm(x_mm, y_mm)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        return self._now.gradient(x_mm, y_mm)

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        return self._now.height_range_mm(footprint_mm)

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        return self._now.curvature_bound_per_mm(footprint_mm)


# fixed so that a surface's values never depend on where it was evaluated first
_SPECTRUM_FLOOR = 1e-13     # the hump's spectrum is cut where it falls below this fraction
_NODES_PER_WAVELENGTH = 32  # radial table step: the shortest wavelength present / 32
_CHUNK_NODES = 512          # the radial table is computed in chunks of this many nodes
_GAUSS_NODES = 8            # Gauss-Legendre nodes per quadrature panel (≤ π of phase)


@dataclass(frozen=True)
class ExpandingRipple(Surface):
    """The circular ripple spreading from a hump of liquid released at rest at t = 0.

    At t = 0 the surface is h = mean + A exp(−(r/b)²) (r from the centre, b the
    source radius); it is let go at rest and spreads as linear capillary-gravity
    waves (the Cauchy-Poisson problem):

    h(r, t) = mean + ∫₀^∞ (A b²/2) exp(−k²b²/4) cos(ω(k) t) J₀(k r) k dk,

    with ω(k) the dispersion relation of the liquid.  Short capillary waves run
    ahead, long gravity waves behind.  The integral is evaluated by
    Gauss-Legendre quadrature (spectrum cut at 1e-13 of its peak, panels of at
    most π phase) on a radial table of 32 nodes per shortest wavelength, with
    its first two radial derivatives, and the surface *is* the quintic Hermite
    spline through that table: heights, exact gradients and curvature all come
    from it (its difference from the integral is below 1e-8 A).

    Parameters
    ----------
    mean_height_mm : float
        Level of the liquid at rest (mm), > 0.
    amplitude_mm : float
        A: height of the hump at t = 0 (mm; negative: a depression).
    source_radius_mm : float
        b (mm), > 0: the hump's 1/e radius.
    center_x_mm, center_y_mm : float, optional
        The centre (mm).
    time_s : float, optional
        The instant (s), >= 0.
    depth_mm : float, optional
        Liquid depth (mm); None: deep water.
    surface_tension_n_per_m, density_kg_per_m3, gravity_m_per_s2 : float, optional
        The liquid (default water at 20 °C).
    """

    kind: ClassVar[str] = "expanding_ripple"
    mean_height_mm: float
    amplitude_mm: float
    source_radius_mm: float
    center_x_mm: float = 0.0
    center_y_mm: float = 0.0
    time_s: float = 0.0
    depth_mm: float | None = None
    surface_tension_n_per_m: float = 0.0728
    density_kg_per_m3: float = 998.2
    gravity_m_per_s2: float = 9.81
    _table: dict[str, Any] = field(default_factory=dict, init=False, compare=False,
                                   repr=False)

    def __post_init__(self) -> None:
        store(self, "mean_height_mm", real(where(self, "mean_height_mm"), self.mean_height_mm,
                                           unit="mm", gt=0.0))
        store(self, "amplitude_mm", real(where(self, "amplitude_mm"), self.amplitude_mm,
                                         unit="mm"))
        store(self, "source_radius_mm", real(where(self, "source_radius_mm"),
                                             self.source_radius_mm, unit="mm", gt=0.0))
        for name in ("center_x_mm", "center_y_mm"):
            store(self, name, real(where(self, name), getattr(self, name), unit="mm"))
        store(self, "time_s", real(where(self, "time_s"), self.time_s, unit="s", ge=0.0))
        _check_liquid(self)

    @property
    def liquid(self) -> Liquid:
        """The liquid the ripple spreads on."""
        return _liquid(self)

    @property
    def k_max_per_mm(self) -> float:
        """Largest wavenumber kept (rad/mm): where the hump's spectrum falls to 1e-13."""
        return 2.0 * math.sqrt(-math.log(_SPECTRUM_FLOOR)) / self.source_radius_mm

    @property
    def step_mm(self) -> float:
        """Radial table step (mm)."""
        return 2.0 * math.pi / self.k_max_per_mm / _NODES_PER_WAVELENGTH

    def _chunk(self, j: int) -> FloatArray:
        """Table chunk ``j``: rows (r, h − mean, dh/dr, d²h/dr²) for its nodes."""
        b, kmax, t = self.source_radius_mm, self.k_max_per_mm, self.time_s
        r = self.step_mm * np.arange(j * _CHUNK_NODES, (j + 1) * _CHUNK_NODES, dtype=np.float64)
        ks = np.linspace(0.0, kmax, 1025)[1:]
        fastest = float(np.max(group_speed_mm_per_s(ks, self.liquid)))
        span = kmax * (float(r[-1]) + fastest * t)  # phase the integrand turns through
        panels = max(16, math.ceil(span / math.pi))
        x, w = np.polynomial.legendre.leggauss(_GAUSS_NODES)
        edges = np.linspace(0.0, kmax, panels + 1)
        half = 0.5 * np.diff(edges)
        k = (edges[:-1, None] + half[:, None] * (x[None, :] + 1.0)).ravel()
        weight = (half[:, None] * w[None, :]).ravel()
        spectrum = 0.5 * self.amplitude_mm * b**2 * np.exp(-0.25 * (k * b) ** 2)
        a = weight * spectrum * np.cos(angular_frequency_rad_per_s(k, self.liquid) * t) * k
        kr = r[:, None] * k[None, :]
        j0, j1 = special.j0(kr), special.j1(kr)
        h = j0 @ a
        dh = -(j1 @ (a * k))
        safe = np.where(kr > 0.0, kr, 1.0)
        ratio = np.where(kr > 0.0, j1 / safe, 0.5)  # J1(x)/x -> 1/2 at x = 0
        d2h = -((j0 - ratio) @ (a * k**2))
        return np.stack([r, h, dh, d2h])

    def _spline(self, r_max_mm: float) -> interpolate.BPoly:
        """The radial profile's spline, covering at least [0, ``r_max_mm``]."""
        need = math.floor(max(r_max_mm, 0.0) / self.step_mm) + 2  # nodes needed
        chunks = math.ceil(need / _CHUNK_NODES)
        table = self._table
        if table.get("chunks", 0) < chunks:
            for j in range(len(table.get("data", [])), chunks):
                table.setdefault("data", []).append(self._chunk(j))
            data = np.concatenate(table["data"], axis=1)
            table["spline"] = interpolate.BPoly.from_derivatives(data[0], data[1:].T)
            table["chunks"] = chunks
        spline: interpolate.BPoly = table["spline"]
        return spline

    def _radius(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray,
                                                                   FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        dx, dy = x - self.center_x_mm, y - self.center_y_mm
        return dx, dy, np.hypot(dx, dy)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        _, _, r = self._radius(x_mm, y_mm)
        top = float(np.max(r)) if r.size else 0.0
        return _out(self.mean_height_mm + self._spline(top)(r))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        dx, dy, r = self._radius(x_mm, y_mm)
        top = float(np.max(r)) if r.size else 0.0
        spline = self._spline(top)
        slope = spline.derivative()(r)
        curvature0 = float(spline.derivative(2)(0.0))
        safe = np.where(r > 0.0, r, 1.0)
        f = np.where(r > 0.0, slope / safe, curvature0)  # dh/dr / r -> h''(0) at the centre
        return _out(f * dx), _out(f * dy)

    def _samples(self, footprint_mm: tuple[float, float], name: str
                 ) -> tuple[FloatArray, interpolate.BPoly]:
        fp = real_pair(f"ExpandingRipple.{name}.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
        rmin, rmax = _distance_range(self.center_x_mm, self.center_y_mm, fp)
        n = max(2, math.ceil((rmax - rmin) / self.step_mm) * 8 + 1)
        return np.linspace(rmin, rmax, n), self._spline(rmax)

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        """Exact: the spline at the ends of the footprint's radii and at its critical points."""
        r, spline = self._samples(footprint_mm, "height_range_mm")
        slope = interpolate.PPoly.from_bernstein_basis(spline.derivative())
        roots = slope.roots(extrapolate=False)
        inside = roots[(roots >= r[0]) & (roots <= r[-1])]
        h = spline(np.concatenate([r[[0, -1]], inside]))
        return self.mean_height_mm + float(h.min()), self.mean_height_mm + float(h.max())

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        """max(|h''|, |h'/r|) over the footprint, sampled 8 times per table step, + 5 %."""
        r, spline = self._samples(footprint_mm, "curvature_bound_per_mm")
        d2 = np.abs(spline.derivative(2)(r))
        safe = np.where(r > 0.0, r, 1.0)
        d1r = np.where(r > 0.0, np.abs(spline.derivative()(r)) / safe, d2)
        return 1.05 * float(max(d2.max(), d1r.max()))
