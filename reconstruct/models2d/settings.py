"""Settings of the 2-D ray models: the cameras and the interface.

:class:`Camera2D` is a pinhole (or a parallel projection) in the x–z plane
looking at the origin; :class:`Surface2D` an interface z = h(x) with its slope,
with constructors for the thesis's flat, planar, cosine and triangle
interfaces.  The sample positions and the model names are the string
literals below (conventions: :mod:`fslab.reconstruct.models2d`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from fslab.reconstruct.models2d._base import _MAX_ANGLE_DEG, FloatArray, HeightFn, _distance_mm
from fslab.validate import field, real, store

__all__ = [
    "Camera2D",
    "Estimator",
    "FlatModel",
    "Orientation",
    "SamplePosition",
    "StereoSolve",
    "Surface2D",
]

SamplePosition = Literal["reference", "midpoint", "measurement"]
FlatModel = Literal["exact", "paraxial", "small_angle"]
StereoSolve = Literal["exact", "linearised"]
Estimator = Literal["dz", "slope"]
Orientation = Literal["OrX", "OrY"]

#: Fraction w of δ from the pattern point to the sample position: s = x_p + w δ.
_SAMPLE_W: dict[str, float] = {"reference": 0.0, "midpoint": 0.5, "measurement": 1.0}


@dataclass(frozen=True)
class Camera2D:
    """A pinhole camera in the x–z plane, looking at the origin.

    Parameters
    ----------
    angle_deg : float
        View angle a from the vertical, degrees, positive toward +x (the
        camera sits at +x for a > 0); allowed (−80, 80).
    distance_mm : float
        Pinhole distance H from the origin along the view axis, mm, > 0;
        ``math.inf`` gives a parallel projection along (sin a, cos a) (the
        thesis's paraxial approximation).

    Examples
    --------
    >>> [round(v, 3) for v in Camera2D(10.0).position_mm]
    [277.837, 1575.692]
    """

    angle_deg: float
    distance_mm: float = 1600.0

    def __post_init__(self) -> None:
        store(self, "angle_deg", real(field(self, "angle_deg"), self.angle_deg, unit="deg",
                                      gt=-_MAX_ANGLE_DEG, lt=_MAX_ANGLE_DEG))
        store(self, "distance_mm", _distance_mm(field(self, "distance_mm"), self.distance_mm))

    @property
    def angle_rad(self) -> float:
        """View angle, radians."""
        return math.radians(self.angle_deg)

    @property
    def parallel(self) -> bool:
        """True for a parallel projection (``distance_mm = inf``)."""
        return math.isinf(self.distance_mm)

    @property
    def position_mm(self) -> tuple[float, float]:
        """Pinhole (x, z), mm; (±inf, inf) for a parallel projection."""
        if self.parallel:
            return (math.copysign(math.inf, self.angle_deg) if self.angle_deg else 0.0, math.inf)
        a = self.angle_rad
        return (self.distance_mm * math.sin(a), self.distance_mm * math.cos(a))


@dataclass(frozen=True, eq=False)
class Surface2D:
    """An interface z = h(x) above the pattern, with its slope.

    Parameters
    ----------
    height : callable
        ``height(x_mm) -> h_mm``, vectorised; the thickness of the medium n₂.
    slope : callable
        ``slope(x_mm) -> dh/dx``, vectorised, dimensionless.
    z_min_mm, z_max_mm : float
        Bounds of h over the region the rays cross, mm, 0 < z_min ≤ z_max; they
        bracket the ray–surface intersection.

    Notes
    -----
    Rays are assumed to cross the surface once (|h'| tan(a) < 1 and no
    caustic below it), as for every case of the thesis.
    """

    height: HeightFn
    slope: HeightFn
    z_min_mm: float
    z_max_mm: float

    def __post_init__(self) -> None:
        if not callable(self.height):
            raise ValueError(f"{field(self, 'height')}={self.height!r} is invalid: must be a "
                             "callable h(x_mm) -> mm")
        if not callable(self.slope):
            raise ValueError(f"{field(self, 'slope')}={self.slope!r} is invalid: must be a "
                             "callable h'(x_mm)")
        z_min = real(field(self, "z_min_mm"), self.z_min_mm, unit="mm", gt=0)
        z_max = real(field(self, "z_max_mm"), self.z_max_mm, unit="mm", gt=0)
        if z_max < z_min:
            raise ValueError(f"{field(self, 'z_max_mm')}={self.z_max_mm!r} is out of range: "
                             f"must be >= z_min_mm={self.z_min_mm!r} mm")
        store(self, "z_min_mm", z_min)
        store(self, "z_max_mm", z_max)

    @classmethod
    def flat(cls, height_mm: float) -> Surface2D:
        """Flat interface z = ``height_mm`` (> 0)."""
        h = real("height_mm", height_mm, unit="mm", gt=0)
        return cls(
            lambda x: np.full_like(np.asarray(x, dtype=np.float64), h),
            lambda x: np.zeros_like(np.asarray(x, dtype=np.float64)),
            h,
            h,
        )

    @classmethod
    def plane(
        cls, height_mm: float, slope_deg: float, *, x0_mm: float = 0.0, half_width_mm: float = 200.0
    ) -> Surface2D:
        """Plane of height ``height_mm`` at ``x0_mm`` and slope angle ``slope_deg`` (> 0 rising
        toward +x), valid over ``x0_mm ± half_width_mm`` where it must stay above z = 0."""
        real("height_mm", height_mm, unit="mm", gt=0)
        real("x0_mm", x0_mm, unit="mm")
        real("half_width_mm", half_width_mm, unit="mm", gt=0)
        real("slope_deg", slope_deg, unit="deg", gt=-60.0, lt=60.0)
        s = math.tan(math.radians(slope_deg))
        lo = height_mm - abs(s) * half_width_mm
        if lo <= 0:
            raise ValueError(
                f"half_width_mm={half_width_mm!r} is out of range: must be < "
                f"{height_mm / max(abs(s), 1e-300):.6g} mm (the plane reaches z = {lo:.3g} mm "
                "<= 0 within it)"
            )
        h0, x0 = float(height_mm), float(x0_mm)
        return cls(
            lambda x: h0 + s * (np.asarray(x, dtype=np.float64) - x0),
            lambda x: np.full_like(np.asarray(x, dtype=np.float64), s),
            lo,
            height_mm + abs(s) * half_width_mm,
        )

    @classmethod
    def cosine(
        cls,
        mean_height_mm: float,
        amplitude_mm: float,
        wavelength_mm: float,
        *,
        phase_deg: float = 0.0,
    ) -> Surface2D:
        """h = h_p + A cos(2πx/λ + φ): an OrX wave seen by cameras in the x–z plane."""
        real("mean_height_mm", mean_height_mm, unit="mm", gt=0)
        real("amplitude_mm", amplitude_mm, unit="mm")
        real("wavelength_mm", wavelength_mm, unit="mm", gt=0)
        real("phase_deg", phase_deg, unit="deg")
        if abs(amplitude_mm) >= mean_height_mm:
            raise ValueError(f"amplitude_mm={amplitude_mm!r} is out of range: must be "
                             f"|A| < mean_height_mm={mean_height_mm!r} mm")
        hp, amp = float(mean_height_mm), float(amplitude_mm)
        kap, ph = 2.0 * math.pi / wavelength_mm, math.radians(phase_deg)
        return cls(
            lambda x: hp + amp * np.cos(kap * np.asarray(x, dtype=np.float64) + ph),
            lambda x: -amp * kap * np.sin(kap * np.asarray(x, dtype=np.float64) + ph),
            hp - abs(amp),
            hp + abs(amp),
        )

    @classmethod
    def triangle(
        cls, mean_height_mm: float, amplitude_mm: float, wavelength_mm: float
    ) -> Surface2D:
        """Triangle wave of period λ with a crest h_p + A at x = 0 and troughs h_p − A at
        x = ±λ/2 (slope ∓4A/λ): the crest/trough model of thesis sec. 5.4."""
        real("mean_height_mm", mean_height_mm, unit="mm", gt=0)
        real("amplitude_mm", amplitude_mm, unit="mm")
        real("wavelength_mm", wavelength_mm, unit="mm", gt=0)
        if abs(amplitude_mm) >= mean_height_mm:
            raise ValueError(f"amplitude_mm={amplitude_mm!r} is out of range: must be "
                             f"|A| < mean_height_mm={mean_height_mm!r} mm")
        hp, amp, lam = float(mean_height_mm), float(amplitude_mm), float(wavelength_mm)

        def _u(x: FloatArray) -> FloatArray:  # distance to the nearest crest, in [0, λ/2]
            xx = np.asarray(x, dtype=np.float64)
            return np.abs(xx - lam * np.round(xx / lam))

        def _sign(x: FloatArray) -> FloatArray:
            xx = np.asarray(x, dtype=np.float64)
            return np.sign(xx - lam * np.round(xx / lam))

        return cls(
            lambda x: hp + amp * (1.0 - 4.0 * _u(x) / lam),
            lambda x: -4.0 * amp / lam * _sign(x),
            hp - abs(amp),
            hp + abs(amp),
        )

