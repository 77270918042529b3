"""Wave interfaces: the flat level, the plane cosine wave and circular waves.

:class:`Flat` (h = mean), :class:`Cosine` (a plane wave, OrX at 0°, OrY at 90°),
:class:`CircularRipple` (a circular wave, thesis app. B) and :class:`TwoSource`
(two interfering circular waves), all with exact analytic gradients and
curvature bounds.

>>> float(Cosine(20.0, 0.5, 20.0).height_mm(5.0, 0.0))
20.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize

from fslab.render.surfaces.base import (
    FloatArray,
    Surface,
    _asfloat,
    _distance_range,
    _grid_extrema,
    _out,
)
from fslab.validate import choice, field, optional_real, real, real_pair, store

__all__ = ["CircularRipple", "Cosine", "Envelope", "Flat", "TwoSource"]

Envelope = Literal["gaussian", "exponential"]

_ENVELOPES: tuple[str, ...] = ("gaussian", "exponential")


# --------------------------------------------------------------------------------------
# flat and plane wave
# --------------------------------------------------------------------------------------


def _check_wave(obj: Surface) -> None:
    """Check and store the fields of every wave: mean level > 0, amplitude >= 0, wavelength > 0."""
    for name, gt, ge in (
        ("mean_height_mm", 0.0, None),
        ("amplitude_mm", None, 0.0),
        ("wavelength_mm", 0.0, None),
    ):
        store(obj, name, real(field(obj, name), getattr(obj, name), unit="mm", gt=gt, ge=ge))


@dataclass(frozen=True)
class Flat(Surface):
    """A horizontal interface, h = mean_height_mm.

    In scene files the level may also be given as ``height_mm``.

    Parameters
    ----------
    mean_height_mm : float
        Level above the pattern plane (mm), > 0.
    """

    kind: ClassVar[str] = "flat"
    _aliases: ClassVar[dict[str, str]] = {"height_mm": "mean_height_mm"}
    mean_height_mm: float

    def __post_init__(self) -> None:
        store(self, "mean_height_mm",
              real(field(self, "mean_height_mm"), self.mean_height_mm, unit="mm", gt=0.0))

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, _ = _asfloat(x_mm, y_mm)
        return _out(np.full_like(x, self.mean_height_mm))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, _ = _asfloat(x_mm, y_mm)
        return np.zeros_like(x), np.zeros_like(x)

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        real_pair("Flat.height_range_mm.footprint_mm", footprint_mm, unit="mm",
                  gt=0.0, names="(width, height)")
        return self.mean_height_mm, self.mean_height_mm

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        real_pair("Flat.curvature_bound_per_mm.footprint_mm", footprint_mm, unit="mm",
                  gt=0.0, names="(width, height)")
        return 0.0


@dataclass(frozen=True)
class Cosine(Surface):
    """A plane cosine wave, h = mean + A cos(k (x cos θ + y sin θ) + φ), k = 2π/λ.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    orientation_deg : float, optional
        Direction θ of the wave vector from +x (deg).  0° = OrX (varies along
        x, crests parallel to y), 90° = OrY.
    phase_deg : float, optional
        Phase φ (deg); 0° puts a crest through the origin.
    """

    kind: ClassVar[str] = "cosine"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    orientation_deg: float = 0.0
    phase_deg: float = 0.0

    def __post_init__(self) -> None:
        _check_wave(self)
        for name in ("orientation_deg", "phase_deg"):
            store(self, name, real(field(self, name), getattr(self, name), unit="deg"))

    @property
    def wavenumber_per_mm(self) -> float:
        """k = 2π/λ (rad/mm)."""
        return 2.0 * math.pi / self.wavelength_mm

    def _phase(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        th = math.radians(self.orientation_deg)
        s = x * math.cos(th) + y * math.sin(th)
        return self.wavenumber_per_mm * s + math.radians(self.phase_deg)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        return _out(self.mean_height_mm + self.amplitude_mm * np.cos(self._phase(x_mm, y_mm)))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        th = math.radians(self.orientation_deg)
        d = -self.amplitude_mm * self.wavenumber_per_mm * np.sin(self._phase(x_mm, y_mm))
        return _out(d * math.cos(th)), _out(d * math.sin(th))

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fx, fy = real_pair("Cosine.height_range_mm.footprint_mm", footprint_mm, unit="mm",
                           gt=0.0, names="(width, height)")
        th = math.radians(self.orientation_deg)
        half = 0.5 * (fx * abs(math.cos(th)) + fy * abs(math.sin(th)))
        k, phi = self.wavenumber_per_mm, math.radians(self.phase_deg)
        lo, hi = -k * half + phi, k * half + phi  # the phase covers [lo, hi] on the footprint
        c = [math.cos(lo), math.cos(hi)]
        top = max(c) if math.floor(hi / (2 * math.pi)) * 2 * math.pi < lo else 1.0
        has_trough = math.floor((hi - math.pi) / (2 * math.pi)) * 2 * math.pi + math.pi >= lo
        bottom = -1.0 if has_trough else min(c)
        a = self.amplitude_mm
        return self.mean_height_mm + a * bottom, self.mean_height_mm + a * top

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        real_pair("Cosine.curvature_bound_per_mm.footprint_mm", footprint_mm, unit="mm",
                  gt=0.0, names="(width, height)")
        return self.amplitude_mm * self.wavenumber_per_mm**2



# --------------------------------------------------------------------------------------
# circular waves
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Radial:
    """Radial profile g(r) = E(r) cos(k r + φ) of a circular wave, unit amplitude."""

    k: float
    phi: float
    envelope_mm: float | None
    envelope: str

    def envelope_terms(self, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """E, E', E'' at r."""
        if self.envelope_mm is None:
            one = np.ones_like(r)
            return one, np.zeros_like(r), np.zeros_like(r)
        ell = self.envelope_mm
        if self.envelope == "gaussian":
            e = np.exp(-((r / ell) ** 2))
            return e, -2.0 * r / ell**2 * e, (4.0 * r**2 / ell**4 - 2.0 / ell**2) * e
        e = np.exp(-r / ell)
        return e, -e / ell, e / ell**2

    def terms(self, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """g, g', g'' at r."""
        e, e1, e2 = self.envelope_terms(r)
        c, s = np.cos(self.k * r + self.phi), np.sin(self.k * r + self.phi)
        g = e * c
        g1 = e1 * c - self.k * e * s
        g2 = e2 * c - 2.0 * self.k * e1 * s - self.k**2 * e * c
        return g, g1, g2

    @property
    def length_scale_mm(self) -> float:
        """Shortest length over which the profile changes (mm)."""
        wl = 2.0 * math.pi / self.k
        return wl if self.envelope_mm is None else min(wl, self.envelope_mm)

    def slope_at_origin(self) -> float:
        """g'(0): non-zero means a cone tip (kink) at r = 0."""
        _, g1, _ = self.terms(np.zeros(1))
        return float(g1[0])

    def value_range(self, rmin: float, rmax: float) -> tuple[float, float]:
        """(min, max) of g over [rmin, rmax]: dense sampling refined by a bounded search."""
        step = self.length_scale_mm / 64.0
        n = max(1025, math.ceil((rmax - rmin) / step) + 1)
        r = np.linspace(rmin, rmax, n)
        g = self.terms(r)[0]
        out = []
        for sign in (1.0, -1.0):  # minimum, then maximum
            i = int(np.argmin(sign * g))
            best = float(sign * g[i])
            lo, hi = r[max(i - 1, 0)], r[min(i + 1, n - 1)]
            if hi > lo:
                res = optimize.minimize_scalar(
                    lambda t, s=sign: s * float(self.terms(np.array([t]))[0][0]),
                    bounds=(lo, hi),
                    method="bounded",
                    options={"xatol": 1e-10 * max(1.0, hi)},
                )
                best = min(best, float(res.fun))
            out.append(sign * best)
        return out[0], out[1]

    def curvature_bound(self, rmin: float, rmax: float) -> float:
        """Upper bound of max(|g''|, |g'/r|) (the radial Hessian's eigenvalues) on [rmin, rmax].

        Sampled at a step of 1/512 of the shortest length scale (which misses a
        peak by a relative ~(2π/512)²/8 ≈ 2·10⁻⁵) and padded by 1 %; ``inf`` if
        the range includes a kink at r = 0.
        """
        limit0 = 0.0
        if rmin == 0.0:
            if abs(self.slope_at_origin()) > 1e-12 * (self.k + 1.0 / (self.envelope_mm or 1e300)):
                return math.inf
            limit0 = abs(float(self.terms(np.zeros(1))[2][0]))  # g'/r -> g''(0)
        step = self.length_scale_mm / 512.0
        lo = rmin if rmin > 0.0 else step
        n = max(2049, math.ceil((rmax - lo) / step) + 1)
        r = np.linspace(lo, max(rmax, lo), n)
        _, g1, g2 = self.terms(r)
        peak = max(float(np.max(np.abs(g2))), float(np.max(np.abs(g1 / r))), limit0)
        return 1.01 * peak


def _radial_check(obj: Any) -> None:
    """Check and store the fields of a circular wave (:func:`_check_wave`'s and the envelope)."""
    _check_wave(obj)
    store(obj, "phase_deg", real(field(obj, "phase_deg"), obj.phase_deg, unit="deg"))
    store(obj, "envelope_mm",
          optional_real(field(obj, "envelope_mm"), obj.envelope_mm, unit="mm", gt=0.0))
    choice(field(obj, "envelope"), obj.envelope, _ENVELOPES)


def _radial_gradient(
    profile: _Radial, dx: FloatArray, dy: FloatArray, amplitude: float
) -> tuple[FloatArray, FloatArray]:
    r = np.hypot(dx, dy)
    _, g1, _ = profile.terms(r)
    safe = np.where(r > 0.0, r, 1.0)
    # At r = 0 exactly the gradient is set to 0: the limit for a smooth crest or
    # trough, the mean of the directional limits at a cone tip.
    f = np.where(r > 0.0, amplitude * g1 / safe, 0.0)
    return _out(f * dx), _out(f * dy)


@dataclass(frozen=True)
class CircularRipple(Surface):
    """A circular wave, h = mean + A E(r) cos(k r + φ), k = 2π/λ.

    r is the distance from (center_x_mm, center_y_mm).  The envelope is E = 1
    when ``envelope_mm`` is None, else E = exp(−(r/L)²) (``"gaussian"``) or
    E = exp(−r/L) (``"exponential"``), L = envelope_mm.  The thesis appendix B
    circular wave is mean 10, A 0.5, λ 20 mm.

    The gradient is analytic and finite everywhere; at r = 0 it is 0.  When
    g'(0) ≠ 0 (phase not a multiple of 180°, or an exponential envelope) the
    surface has a cone tip at the centre and ``curvature_bound_per_mm`` is
    infinite over a footprint that contains it.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    center_x_mm, center_y_mm : float, optional
        Source position (mm).
    phase_deg : float, optional
        Phase φ (deg); 0 puts a crest at the centre.
    envelope_mm : float, optional
        Envelope length L (mm), > 0; None for a constant amplitude.
    envelope : {"gaussian", "exponential"}, optional
        Envelope shape.
    """

    kind: ClassVar[str] = "circular_ripple"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    center_x_mm: float = 0.0
    center_y_mm: float = 0.0
    phase_deg: float = 0.0
    envelope_mm: float | None = None
    envelope: Envelope = "gaussian"

    def __post_init__(self) -> None:
        _radial_check(self)
        store(self, "center_x_mm", real(field(self, "center_x_mm"), self.center_x_mm, unit="mm"))
        store(self, "center_y_mm", real(field(self, "center_y_mm"), self.center_y_mm, unit="mm"))

    @property
    def _profile(self) -> _Radial:
        return _Radial(
            2.0 * math.pi / self.wavelength_mm,
            math.radians(self.phase_deg),
            self.envelope_mm,
            self.envelope,
        )

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        r = np.hypot(x - self.center_x_mm, y - self.center_y_mm)
        return _out(self.mean_height_mm + self.amplitude_mm * self._profile.terms(r)[0])

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        return _radial_gradient(
            self._profile, x - self.center_x_mm, y - self.center_y_mm, self.amplitude_mm
        )

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fp = real_pair("CircularRipple.height_range_mm.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
        gmin, gmax = self._profile.value_range(
            *_distance_range(self.center_x_mm, self.center_y_mm, fp)
        )
        a = self.amplitude_mm
        return self.mean_height_mm + a * gmin, self.mean_height_mm + a * gmax

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        fp = real_pair("CircularRipple.curvature_bound_per_mm.footprint_mm", footprint_mm,
                       unit="mm", gt=0.0, names="(width, height)")
        if self.amplitude_mm == 0.0:
            return 0.0
        rng = _distance_range(self.center_x_mm, self.center_y_mm, fp)
        return self.amplitude_mm * self._profile.curvature_bound(*rng)


@dataclass(frozen=True)
class TwoSource(Surface):
    """Two interfering circular waves of equal amplitude.

    h = mean + A [E(r₁) cos(k r₁ + φ) + E(r₂) cos(k r₂ + φ)], with the sources at
    ±(separation/2)(cos θ, sin θ) and E as in :class:`CircularRipple`.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A of each source (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    separation_mm : float
        Distance between the sources (mm), >= 0.
    orientation_deg : float, optional
        Direction θ (deg) from +x of the line through the sources.
    phase_deg : float, optional
        Phase φ (deg) of both sources.
    envelope_mm : float, optional
        Envelope length L (mm), > 0; None for a constant amplitude.
    envelope : {"gaussian", "exponential"}, optional
        Envelope shape.
    """

    kind: ClassVar[str] = "two_source"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    separation_mm: float
    orientation_deg: float = 0.0
    phase_deg: float = 0.0
    envelope_mm: float | None = None
    envelope: Envelope = "gaussian"

    def __post_init__(self) -> None:
        _radial_check(self)
        store(self, "separation_mm",
              real(field(self, "separation_mm"), self.separation_mm, unit="mm", ge=0.0))
        store(self, "orientation_deg",
              real(field(self, "orientation_deg"), self.orientation_deg, unit="deg"))

    @property
    def _profile(self) -> _Radial:
        return _Radial(
            2.0 * math.pi / self.wavelength_mm,
            math.radians(self.phase_deg),
            self.envelope_mm,
            self.envelope,
        )

    @property
    def sources_mm(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Positions (x, y) of the two sources (mm)."""
        th = math.radians(self.orientation_deg)
        ox, oy = 0.5 * self.separation_mm * math.cos(th), 0.5 * self.separation_mm * math.sin(th)
        return (-ox, -oy), (ox, oy)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        prof = self._profile
        total = np.zeros_like(x)
        for sx, sy in self.sources_mm:
            total += prof.terms(np.hypot(x - sx, y - sy))[0]
        return _out(self.mean_height_mm + self.amplitude_mm * total)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        gx, gy = np.zeros_like(x), np.zeros_like(x)
        for sx, sy in self.sources_mm:
            ax, ay = _radial_gradient(self._profile, x - sx, y - sy, self.amplitude_mm)
            gx += ax
            gy += ay
        return gx, gy

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fx, fy = real_pair("TwoSource.height_range_mm.footprint_mm", footprint_mm, unit="mm",
                           gt=0.0, names="(width, height)")
        if self.amplitude_mm == 0.0:
            return self.mean_height_mm, self.mean_height_mm
        step = self._profile.length_scale_mm / 16.0
        nx = min(2049, max(65, math.ceil(fx / step) + 1))
        ny = min(2049, max(65, math.ceil(fy / step) + 1))
        xs, ys = np.linspace(-fx / 2, fx / 2, nx), np.linspace(-fy / 2, fy / 2, ny)
        return _grid_extrema(self, xs, ys, self.height_mm(*np.meshgrid(xs, ys)))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        # The Hessian is the sum of two radial Hessians: the sum of their bounds bounds it.
        fp = real_pair("TwoSource.curvature_bound_per_mm.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
        if self.amplitude_mm == 0.0:
            return 0.0
        prof = self._profile
        total = 0.0
        for sx, sy in self.sources_mm:
            total += prof.curvature_bound(*_distance_range(sx, sy, fp))
        return self.amplitude_mm * total

