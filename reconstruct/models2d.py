r"""Exact and approximate 2-D ray models of Stereo-PIV-SS (thesis ch. 4 and sec. 5.4).

A numerical 2-D ray trace (the reference), the stereo "pseudo vector" solve,
the thesis's flat- and sloped-interface models (exact, paraxial, small-angle),
the crest/trough amplitude-reversal criterion of sec. 5.4, and a first-order
transfer model of the OrX amplitude reversal, with the exact trace of an OrX
(and OrY) cosine wave to check it.  Pure numpy, vectorised, no Mitsuba.

Coordinates and names (project convention)
------------------------------------------
* x–z plane, z up, the pattern plane is z = 0, millimetres and degrees (radians
  only inside).  Medium of index n₂ between the pattern and the interface
  z = h(x) (h is the liquid/solid thickness), medium n₁ (air, 1.0) above;
  k = n₁/n₂ < 1.
* A camera is a pinhole at distance H (``distance_mm``, default 1600 mm) from
  the origin along its view axis, at angle a from the vertical, positive
  toward +x: C = (H sin a, H cos a).  ``distance_mm = inf`` is a parallel
  projection along (sin a, cos a): the thesis's *paraxial* approximation.
  Camera 1 is the thesis's *right* camera (a₁ = +α), camera 2 its *left*
  camera (a₂ = −α) unless given otherwise.
* Slopes: s = dh/dx = tan θ; θ > 0 means the surface *rises toward +x*.
* Apparent position X of a pattern point x_p for a camera: the point of z = 0
  where that camera would see x_p if there were no interface (the camera ray
  that lands at x_p through the interface, continued straight to z = 0).
  Apparent displacement δ = X − x_p (what a PIV of reference → measurement
  image, mapped to the pattern plane by the z = 0 calibration, measures).
  *Flat interface: δ_c = −h g(a_c) with g(a) = tan a − tan i_r(a),
  sin i_r = k sin a: the pattern appears shifted away from the camera.*
* Sample position (``SamplePosition``, same names as ``fslab.reconstruct.fsss``):
  where δ is reported on z = 0 — ``"reference"`` (at x_p, the pattern point:
  the thesis's construction of fig. 3.5), ``"measurement"`` (at X), or
  ``"midpoint"`` (at (x_p + X)/2: what a PIV with symmetric window
  deformation reports).  It matters for OrX: see below.
* Pseudo vector (dx, dz) at a grid point x: the displacement from (x, 0) of
  the virtual particle whose projection in camera c is x + δ_c.  Parallel
  projection of the point (x + dx, dz) along camera c's axis lands at
  x + dx − dz tan a_c, hence the stereo relation

      δ_c = dx − dz · tan a_c          (parallel projection)

  so dz = (δ₂ − δ₁)/(tan a₁ − tan a₂), dx = (δ₁ tan a₂ − δ₂ tan a₁)/(tan a₂ − tan a₁);
  symmetric cameras: dz = (δ₂ − δ₁)/(2 tan α), dx = (δ₁ + δ₂)/2.
  dz > 0 (the particle appears raised), dx > 0 toward +x.

Finite H: what the stereo solve must respect (thesis flat, 20 mm, n = 1.49, α = ±10°)
------------------------------------------------------------------------------------
* The exact solve intersects the rays from each pinhole through (x + δ_c, 0)
  (eqs. 4.4–4.5); with reference-sampled δ it reproduces the exact flat model
  to 1e-15.  Its one-step linearisation at (x, 0), δ_c = dx − dz (C_x − x)/C_z
  (``solve="linearised"``, a 4 × 3 Soloff solve with the mapping gradients at
  z = 0), overestimates (dx, dz) by C_z/(C_z − dz): +0.43 %.  Iterate with the
  gradients at the half-displaced point, or intersect the rays.
* Midpoint-sampled δ (symmetric-deformation PIV) fed to the reference-point
  intersection: dz −0.22 % (measurement-sampled: −0.44 %).  Either resample
  each camera's field to the reference points first (δ_ref(x) = δ(x + w δ_ref(x)),
  then the solve is exact), or invert with the flat model for the same
  sampling and solve.
* Eq. 4.6 inverted on the exact dz: +0.014 % on the axis but +0.18 % at
  x = ±50 mm (dz is parabolic in x, ∝ (x/H)²); for a mean-height error
  ≤ 0.05 % over the field use ``height_from_dz(model="exact", x_mm=x)``.
* The surface point under a pattern-plane point x is at about x (1 − h/C_z)
  plus the crossing offsets: reconstructed wavelengths on the pattern grid are
  1.27 % too long (h = 20 mm) unless mapped back to interface coordinates.

Mapping to the thesis's figures (ch. 4)
---------------------------------------
Thesis L ↔ H; px ↔ x; b₁ = L sin α − px, a₁ = L cos α − h (see typos);
right camera (subscript 1) ↔ a = +α; left (2) ↔ a = −α.  Its crossing
offsets are x₁ (right camera crosses at px + x₁) and x₂ (left: px − x₂).  Its
sloped interface is h(px) = (D − px) tan θ_thesis, i.e. it *falls* toward +x:
project slope θ = −θ_thesis at the point px, with height h = (D − px) tan θ_thesis.
Thesis "y" of eqs. 4.4–4.5 and 4.13–4.14 is our z.

Flat interface (sec. 4.2, eqs. 4.1–4.8), derived again
------------------------------------------------------
Exact (finite H): camera c's ray through the pattern point x_p leaves it at
angle i_r,c from the vertical, crosses z = h at x_p + h tan i_r,c, and goes to
the pinhole at angle i_i,c with n₁ sin i_i = n₂ sin i_r (eq. 4.3); one
unknown per camera, found by a bracketed root find on the ray angle
(eqs. 4.1–4.3).  The pseudo vector is the intersection of the two air rays
continued below the interface (eqs. 4.4–4.5).  Paraxial (i_i = α): the two
air rays pass through (±h tan i_r, h) at ±α, and meet at x = 0,

    dz = h (tan α − tan i_r) / tan α,   dx = 0              (eq. 4.6, symmetric)
    dz = h (g₁ − g₂)/(t₁ − t₂),  dx = h (g₂ t₁ − g₁ t₂)/(t₂ − t₁)   (any a₁, a₂)

with t_c = tan a_c, g_c = tan a_c − tan i_r,c.  Small angle: dz = (1 − k) h
(eq. 4.8), dx = 0.  Next order: dz/h = 1 − k + k(1 − k²) α²/2 + O(α⁴), so eq.
4.8 is low by k(1 + k)α²/2 relative (1.7 % at 10°; 9.0 % at 23.5°, where the
O(α⁴) terms count).  The exact dz is parabolic in x about the axis
(∝ (x/H)², +0.011 mm at x = 50 mm for the thesis flat) and exceeds eq. 4.6 on
the axis by h c_z'(α) h g cos α / H (c_z' = dc_z/da, 0.96 µm); the exact dx is
odd and nearly linear in x (∝ x/H, 7 µm at 50 mm).

Sloped, locally planar interface (sec. 4.3, eqs. 4.9–4.25)
----------------------------------------------------------
Interface z = h + s (ξ − x) through (x, h).  The upward normal is tilted by
−θ from the vertical, so the air ray of camera c is at a_c − (−θ) = a_c + θ from
the normal and the medium ray at φ_c = −θ + asin(k sin(a_c + θ)) from the
vertical (thesis eqs. 4.15, 4.20–4.21 with θ_thesis = −θ).  It crosses the
plane at z_c = h/(1 − s tan φ_c) and appears at δ_c = z_c (tan φ_c − tan a_c).
Small angles: δ_c = −(1 − k) h (a_c + θ), hence

    dz = (1 − k) h,     dx = −(1 − k) h θ                  (eqs. 4.24, 4.25)

(4.25 in the thesis's sign: dx = (D − px) θ²(1 − k) = h θ_thesis (1 − k); its
dropped term is k α² h θ).  A locally planar slope contaminates dz only at
second order (dz is even in θ for symmetric cameras: fig. 4.9); to first order
in θ at finite angles, δ_c = −h g_c + h θ f_c with

    f(a) = f̃(a) − g(a) tan i_r(a),  f̃(a) = −sec² i_r (1 − k cos a / cos i_r),

f̃ the change of the refraction angle with θ, −g tan i_r the change of the
crossing height along the plane; f is even in a, so dx = h f(α) θ and
f → −(1 − k) for small angles.

Why OrX goes wrong: first-order transfer (DESIGN.md, derived again)
------------------------------------------------------------------
For h = h_p + A cos κx (A κ ≪ 1, paraxial), camera c sees the surface at its
own crossing point x + d_c, d_c = h_p [(1 − w) tan i_r,c + w tan a_c] where w =
0, ½, 1 for the reference, midpoint and measurement sample positions, and

    δ_c(x) = −h(x + d_c) g_c + h_p f̃_c h'(x + d_c).

In phasor form, δ_c = Re[A e^{iκx} P_c], P_c = e^{iκ d_c}(−g_c + iκ h_p f̃_c), and
the dz estimator h_dz = dz/c_z (c_z = (g₁ − g₂)/(t₁ − t₂), eq. 4.6 inverted)
transfers the cosine with

    G_dz(κ) = (P₂ − P₁)/(g₁ − g₂)
            = cos κd + κ h_p (f̃/g) sin κd            (symmetric, d = d₁ = −d₂)
            ≈ cos κd − (κ h_p / α) sin κd           (small angles)

which is DESIGN.md's formula with d = h_p tan α *only for the measurement
sample position*; reference: d = h_p tan i_r, midpoint: d = h_p (tan α + tan i_r)/2,
and −f̃/g = sec² i_r (1 − k cos α/cos i_r)/(tan α − tan i_r) replaces 1/α (+0.3 %
at 10°).  For small κ d, G ≈ 1 − κ² h_p d (−f̃/g): the estimator reads
h + h_p d (−f̃/g) h'' — the two cameras see slopes 2d apart, i.e. curvature,
amplified by 1/α.  Reversal (G = 0) at cot κd = κ h_p (−f̃/g):
h_p ≈ λ/(2π) √(α/tan α) (measurement), λ/(2π√k) (reference).  OrY: both
cameras cross the wave at the same y, so G = 1 to first order.

Slope estimator: with δ_c = −h g_c + h_p F_c s at κ → 0, F_c = f̃_c − g_c d_c/h_p,
the pseudo vector is (dx, dz) = h (c_x, c_z) + h_p s (F_x, F_z); eliminating h,

    s = (c_z dx − c_x dz) / (h̄ (c_z F_x − c_x F_z))     (symmetric: s = dx/(h̄ F))

with h̄ the mean height (the mean of h_dz: no flat reference image needed),
and integrating s gives the shape.  Its transfer is
G_s = (c_z Q_x − c_x Q_z)/(iκ h_p (c_z F_x − c_x F_z)) with (Q_x, Q_z) the phasors
of (dx, dz); symmetric: G_s = (h_p f̃ cos κd − g sin(κd)/κ)/(h_p f̃ − g d) → 1 as
κ → 0.  Both G_dz and G_s → 1 exactly (to first order) when each camera's
displacement is taken at its own crossing, x − d_c (``register=True``, d_c
from h̄): the crossing-point registration removes the first-order OrX error.
It is robust for the slope estimator (1.00 for the thesis wave) but not for
the dz estimator, whose gain amplifies any error of h̄: a relative error ε
leaves offsets −ε d and G ≈ 1 + ε κ² h_p d (−f̃/g) (≈ 1 + 33 ε for the thesis
wave).  The mean of the displacements carries an O(A²) bias (−0.84 % for the
thesis wave), so with h̄ from the data G_dz = 0.71 (A = 0.5 mm), 0.93 (0.25),
0.99 (0.1); with the true h_p (``mean_height_known``) 0.986 at A = 0.5 mm.

Crest/trough criterion (sec. 5.4, eqs. 5.4–5.7)
-----------------------------------------------
Symmetric paraxial cameras view the apex x = 0 of a triangular crest
h = h_p + A − s|x| or trough h = h_p − A + s|x| (s = tan θ = A/L_λ, L_λ = λ/4).
Camera 1 crosses the facet at x_a with medium ray φ_a = θ + asin(k sin(α − θ))
(crest) or φ_b = −θ + asin(k sin(α + θ)) (trough):

    x_a = (h_p + A)/(cot φ_a + s),   x_b = (h_p − A)/(cot φ_b − s),
    dz = z(x) − x cot α   at x_a, x_b           (eqs. 5.4–5.7)

Reversal when dz_trough > dz_crest.  To first order in A the height ratio is
1 − h_p (tan i_r − f̃/g)/L_λ ≈ 1 − h_p /(α L_λ), i.e. reversal for
h_p > ≈ α λ/4 (0.86 mm for λ = 20 mm, 10°): a triangle wave keeps its full
slope up to the apex, so this criterion is far more pessimistic than the
cosine one (3.9 mm with reference sampling).

Typos found in the printed equations (transcription as given)
-------------------------------------------------------------
* eq. 4.1: a₁,₂ = L cos α should be L cos α − h (the vertical distance from
  the crossing to the pinhole, as used in M₁, M₂ of eqs. 4.4–4.5).  Taken
  literally it gives dz = 6.858 mm instead of 6.691 mm (+2.5 %) for the thesis
  flat — larger than every effect plotted in figs. 4.2–4.5, so the thesis's
  code cannot have used it (its CAD check would have failed).
* eq. 4.2: "h₁" is the interface height h (h_a, h_b of fig. 4.1).
* sec. 4.2: "the i₂ value" is i_r; "k … is 1.5 for a glass water interface"
  means n₂/n₁ (k = n₁/n₂ < 1).
* sec. 4.3, a₁: (D − px + x₁) tan θ should be (D − px − x₁) tan θ (the height at
  the right camera's crossing px + x₁, as in eqs. 4.10 and 4.14).
* eqs. 4.24–4.25 use (D − px) θ for the height, i.e. tan θ ≈ θ (−0.7 % at 8°);
  4.25 also drops a k α² θ² (D − px) term of the same derivation (fourth order).
* eq. 5.5: x_b = (h_p − L_λ tan θ)/(cot(i_r,b + θ) + tan θ) should read
  (h_p − L_λ tan θ)/(cot(i_r,b − θ) − tan θ) — the trough facet tilts the normal
  the other way, consistent with i_i,b = α + θ.  As printed it gives a
  negative dz_b (−11.1 mm instead of +10.4 mm at h_p = 20 mm).

Numbers for the thesis OrX wave (h_p = 20, A = 0.5, λ = 20 mm, n = 1.49, ±10°, H = 1600 mm)
-----------------------------------------------------------------------------------------
dz estimator, exact trace (first-order G): reference −23.2 (−23.5), midpoint
−28.2 (−28.2), measurement −32.1 (−31.9) — reversed and ~14 mm instead of
0.5 mm.  Slope estimator: 0.73 (0.74), 0.60 (0.61), 0.45 (0.46); registered at
the crossings: 0.99–1.01 (slope), 0.66–0.76 (dz, h̄ from the data), 0.98–0.99
(dz, h_p known).  OrY: 0.98 (dz), 0.99 (slope).  Mean of the dz height:
−0.84 % (second order in A, parallel projection; the finite-H solve adds its
own sample-position bias, see above).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Camera2D",
    "CrestTrough",
    "Estimator",
    "FlatModel",
    "Orientation",
    "SamplePosition",
    "StereoFactors",
    "StereoSolve",
    "Surface2D",
    "amplitude_ratio_exact",
    "apparent_displacement",
    "apparent_position",
    "crest_trough_dz",
    "flat_pseudo_vector",
    "height_from_dz",
    "pseudo_vector_2d",
    "reversal_mean_height_mm",
    "slope_from_pseudo_vector",
    "sloped_pseudo_vector",
    "stereo_factors",
    "trace_2d",
    "transfer_dz",
    "transfer_slope",
]

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]
HeightFn = Callable[[FloatArray], FloatArray]
"""``f(x_mm) -> array``: a height (mm) or slope (dimensionless) of the interface."""

SamplePosition = Literal["reference", "midpoint", "measurement"]
FlatModel = Literal["exact", "paraxial", "small_angle"]
StereoSolve = Literal["exact", "linearised"]
Estimator = Literal["dz", "slope"]
Orientation = Literal["OrX", "OrY"]

#: Fraction w of δ from the pattern point to the sample position: s = x_p + w δ.
_SAMPLE_W: dict[str, float] = {"reference": 0.0, "midpoint": 0.5, "measurement": 1.0}
_INDEX_RANGE = (1.0, 4.0)
_MAX_ANGLE_DEG = 80.0
_MAX_ITER = 200
_REGISTER_ITER = 8


# --------------------------------------------------------------------------- validation


def _check_finite(name: str, value: float, unit: str) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{name} = {value!r} {unit}: must be a finite number")


def _check_positive(name: str, value: float, unit: str) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} = {value!r} {unit}: must be a finite number > 0")


def _check_indices(n1: float, n2: float) -> float:
    lo, hi = _INDEX_RANGE
    for name, v in (("n1", n1), ("n2", n2)):
        if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{name} = {v!r} (refractive index): allowed range is [{lo}, {hi}]")
    if not n2 > n1:
        raise ValueError(f"n2 = {n2!r} (refractive index): must exceed n1 = {n1!r}")
    return float(n1) / float(n2)


def _check_choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} = {value!r}: allowed {', '.join(map(repr, allowed))}")


def _angles_rad(name: str, value: ArrayLike) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if not (np.all(np.isfinite(a)) and np.all(np.abs(a) < _MAX_ANGLE_DEG)):
        raise ValueError(
            f"{name} = {value!r} deg: allowed range is (-{_MAX_ANGLE_DEG}, {_MAX_ANGLE_DEG})"
        )
    return np.deg2rad(a)


def _positive_array(name: str, value: ArrayLike, unit: str) -> FloatArray:
    a = np.asarray(value, dtype=np.float64)
    if not (np.all(np.isfinite(a)) and np.all(a > 0)):
        raise ValueError(f"{name} = {value!r} {unit}: must be finite and > 0")
    return a


def _out(a: NDArray[Any]) -> Any:
    """A 0-d result as a numpy scalar (numpy's own convention), else the array."""
    return np.asarray(a)[()]


def _out2(t: tuple[FloatArray, FloatArray]) -> tuple[Any, Any]:
    return _out(t[0]), _out(t[1])


# --------------------------------------------------------------------------- settings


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
        a = self.angle_deg
        if not (isinstance(a, int | float) and math.isfinite(a) and abs(a) < _MAX_ANGLE_DEG):
            raise ValueError(
                f"angle_deg = {a!r} deg: allowed range is (-{_MAX_ANGLE_DEG}, {_MAX_ANGLE_DEG})"
            )
        d = self.distance_mm
        if not (isinstance(d, int | float) and not math.isnan(d) and d > 0):
            raise ValueError(
                f"distance_mm = {d!r} mm: must be > 0 (math.inf for a parallel projection)"
            )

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
            raise ValueError(f"height = {self.height!r}: must be a callable h(x_mm) -> mm")
        if not callable(self.slope):
            raise ValueError(f"slope = {self.slope!r}: must be a callable h'(x_mm)")
        _check_positive("z_min_mm", self.z_min_mm, "mm")
        _check_positive("z_max_mm", self.z_max_mm, "mm")
        if self.z_max_mm < self.z_min_mm:
            raise ValueError(
                f"z_max_mm = {self.z_max_mm!r} mm: must be >= z_min_mm = {self.z_min_mm!r} mm"
            )

    @classmethod
    def flat(cls, height_mm: float) -> Surface2D:
        """Flat interface z = ``height_mm`` (> 0)."""
        _check_positive("height_mm", height_mm, "mm")
        h = float(height_mm)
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
        _check_positive("height_mm", height_mm, "mm")
        _check_finite("x0_mm", x0_mm, "mm")
        _check_positive("half_width_mm", half_width_mm, "mm")
        if not (isinstance(slope_deg, int | float) and abs(slope_deg) < 60.0):
            raise ValueError(f"slope_deg = {slope_deg!r} deg: allowed range is (-60, 60)")
        s = math.tan(math.radians(slope_deg))
        lo = height_mm - abs(s) * half_width_mm
        if lo <= 0:
            raise ValueError(
                f"half_width_mm = {half_width_mm!r} mm: the plane reaches z = {lo:.3g} mm <= 0 "
                f"within it; allowed < {height_mm / max(abs(s), 1e-300):.6g} mm"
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
        _check_positive("mean_height_mm", mean_height_mm, "mm")
        _check_finite("amplitude_mm", amplitude_mm, "mm")
        _check_positive("wavelength_mm", wavelength_mm, "mm")
        _check_finite("phase_deg", phase_deg, "deg")
        if abs(amplitude_mm) >= mean_height_mm:
            raise ValueError(
                f"amplitude_mm = {amplitude_mm!r} mm: |A| must be < mean_height_mm = "
                f"{mean_height_mm!r} mm"
            )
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
        _check_positive("mean_height_mm", mean_height_mm, "mm")
        _check_finite("amplitude_mm", amplitude_mm, "mm")
        _check_positive("wavelength_mm", wavelength_mm, "mm")
        if abs(amplitude_mm) >= mean_height_mm:
            raise ValueError(
                f"amplitude_mm = {amplitude_mm!r} mm: |A| must be < mean_height_mm = "
                f"{mean_height_mm!r} mm"
            )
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


# --------------------------------------------------------------------------- numerical core


def _ray_ux(angle: FloatArray, distance: float, x_mm: FloatArray) -> FloatArray:
    """dx/dz of the camera ray through (x, 0) (x = x0 + ux z along the ray)."""
    if math.isinf(distance):
        return np.broadcast_to(np.tan(angle), np.broadcast(angle, x_mm).shape).copy()
    return (distance * np.sin(angle) - x_mm) / (distance * np.cos(angle))


def _intersect(
    x0: FloatArray,
    ux: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
) -> tuple[FloatArray, FloatArray]:
    """Crossing of the rays x = x0 + ux z with z = h(x): safeguarded Newton in z.

    Returns (x_c, z_c), mm, shape of the broadcast inputs; NaN where not found.
    """
    shape = np.broadcast(x0, ux).shape
    lo = np.broadcast_to(np.asarray(zmin, dtype=np.float64), shape).copy()
    hi = np.broadcast_to(np.asarray(zmax, dtype=np.float64), shape).copy()
    z = 0.5 * (lo + hi)
    scale = 1.0 + float(np.nanmax(np.abs(hi))) if hi.size else 1.0
    for _ in range(_MAX_ITER):
        x = x0 + ux * z
        f = z - height(x)
        df = 1.0 - slope(x) * ux
        above = f > 0
        hi = np.where(above, z, hi)
        lo = np.where(above, lo, z)
        with np.errstate(divide="ignore", invalid="ignore"):
            zn = z - f / df
        bad = ~((zn >= lo) & (zn <= hi))
        zn = np.where(bad, 0.5 * (lo + hi), zn)
        step = np.abs(zn - z)
        z = zn
        if not step.size or float(np.max(step)) <= 1e-14 * scale:
            break
    x = x0 + ux * z
    ok = np.abs(z - height(x)) <= 1e-9 * scale
    return np.where(ok, x, np.nan), np.where(ok, z, np.nan)


def _refract_land(
    xc: FloatArray, zc: FloatArray, ux: FloatArray, s: FloatArray, k: float
) -> FloatArray:
    """Snell (vector form) at the crossing for the downward ray of slope ux, then land on z = 0."""
    nd = np.sqrt(1.0 + ux * ux)
    dx, dz = -ux / nd, -1.0 / nd
    nn = np.sqrt(1.0 + s * s)
    nx, nz = -s / nn, 1.0 / nn
    cos_i = -(dx * nx + dz * nz)
    cos_t = np.sqrt(1.0 - k * k * (1.0 - cos_i * cos_i))
    tx = k * dx + (k * cos_i - cos_t) * nx
    tz = k * dz + (k * cos_i - cos_t) * nz
    return xc + tx * (zc / -tz)


def _landing(
    angle: FloatArray,
    distance: float,
    apparent_x: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
) -> FloatArray:
    ux = _ray_ux(angle, distance, apparent_x)
    xc, zc = _intersect(apparent_x, ux, height, slope, zmin, zmax)
    return _refract_land(xc, zc, ux, slope(xc), k)


def _solve_increasing(
    fun: Callable[[FloatArray], FloatArray],
    guess: FloatArray,
    width: FloatArray,
    *,
    xtol: float,
) -> FloatArray:
    """Vectorised Illinois regula falsi for increasing ``fun`` around ``guess`` ± ``width``."""
    lo, hi = guess - width, guess + width
    flo, fhi = fun(lo), fun(hi)
    for _ in range(30):  # expand the bracket where needed
        need_lo, need_hi = ~(flo <= 0), ~(fhi >= 0)
        if not (np.any(need_lo) or np.any(need_hi)):
            break
        width = 2.0 * width
        lo = np.where(need_lo, guess - width, lo)
        hi = np.where(need_hi, guess + width, hi)
        flo = np.where(need_lo, fun(lo), flo)
        fhi = np.where(need_hi, fun(hi), fhi)
    a, fa, b, fb = lo, flo, hi, fhi
    c_old = np.full_like(a, np.nan)
    c = 0.5 * (a + b)
    for _ in range(_MAX_ITER):
        with np.errstate(divide="ignore", invalid="ignore"):
            c = b - fb * (b - a) / (fb - fa)
        mid = 0.5 * (a + b)
        inside = (c - np.minimum(a, b)) * (np.maximum(a, b) - c) >= 0
        c = np.where(np.isfinite(c) & inside, c, mid)
        fc = fun(c)
        flip = fc * fb < 0
        a = np.where(flip, b, a)
        fa = np.where(flip, fb, 0.5 * fa)
        b, fb = c, fc
        conv = (np.abs(c - c_old) <= xtol) | (fc == 0) | (np.abs(b - a) <= xtol)
        if bool(np.all(conv | ~np.isfinite(c))):
            break
        c_old = c
    return c


def _flat_coeffs(
    angle: FloatArray, k: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(t, g, f̃, tan i_r) of a camera at angle a (radians): t = tan a, g = t − tan i_r,
    f̃ = −sec² i_r (1 − k cos a / cos i_r)."""
    r = np.arcsin(k * np.sin(angle))
    t, tr = np.tan(angle), np.tan(r)
    ft = -(1.0 - k * np.cos(angle) / np.cos(r)) / np.cos(r) ** 2
    return t, t - tr, ft, tr


# --------------------------------------------------------------------------- ray trace


def trace_2d(
    camera: Camera2D,
    apparent_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
) -> FloatArray:
    """Exact 2-D trace: where the camera ray aimed at (X, 0) lands through the interface.

    Parameters
    ----------
    camera : Camera2D
        Pinhole (or parallel projection).
    apparent_x_mm : array_like, shape (...)
        X, mm: the point of z = 0 the ray would hit without interface (it fixes
        the ray: through the pinhole and (X, 0); for a parallel camera the ray of
        direction (sin a, cos a) through (X, 0)).
    surface : Surface2D
        Interface z = h(x).
    n2 : float
        Index below the interface (> n1).
    n1 : float, optional
        Index above (1.0).

    Returns
    -------
    ndarray, shape (...)
        Landing x on z = 0, mm.  Crossing by a safeguarded Newton root find
        bracketed by [z_min, z_max], vector Snell with the normal (−h', 1).
    """
    k = _check_indices(n1, n2)
    x = np.asarray(apparent_x_mm, dtype=np.float64)
    a = np.asarray(camera.angle_rad)
    land = _landing(a, camera.distance_mm, x, surface.height, surface.slope,
                    surface.z_min_mm, surface.z_max_mm, k)
    return _out(land)


def _sampled_apparent(
    angle: FloatArray,
    distance: float,
    sample_x: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
    w: float,
) -> tuple[FloatArray, FloatArray]:
    """Solve w X + (1 − w) L(X) = sample_x for X; return (X, x_p = L(X))."""
    sample_x = np.asarray(sample_x, dtype=np.float64)
    zmid = 0.5 * (np.asarray(zmin) + np.asarray(zmax))
    _t, g, _f, _tr = _flat_coeffs(np.asarray(angle), k)
    guess = np.broadcast_to(sample_x - (1.0 - w) * zmid * g, np.broadcast(sample_x, g, zmid).shape)
    width = np.broadcast_to(
        (1.0 - w) * np.asarray(zmax) * (np.abs(np.tan(angle)) + 0.5) + 0.5, guess.shape
    )
    if w == 1.0:
        xa = np.broadcast_to(sample_x, guess.shape).copy()
        return xa, _landing(angle, distance, xa, height, slope, zmin, zmax, k)

    def fun(xa: FloatArray) -> FloatArray:
        lx = _landing(angle, distance, xa, height, slope, zmin, zmax, k)
        return w * xa + (1.0 - w) * lx - sample_x

    xa = _solve_increasing(fun, guess.copy(), width.copy(), xtol=1e-12)
    return xa, _landing(angle, distance, xa, height, slope, zmin, zmax, k)


def apparent_position(
    camera: Camera2D,
    pattern_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
) -> FloatArray:
    """Inverse trace: where the camera sees the pattern point x_p (no-interface position X).

    Finds the camera ray (root find on its aim X, equivalently its angle) whose
    trace through the interface lands at x_p.

    Parameters
    ----------
    camera, surface, n2, n1
        As in :func:`trace_2d`.
    pattern_x_mm : array_like, shape (...)
        Pattern points x_p, mm.

    Returns
    -------
    ndarray, shape (...)
        Apparent positions X, mm; δ = X − x_p is the camera's apparent displacement.
    """
    k = _check_indices(n1, n2)
    xa, _ = _sampled_apparent(
        np.asarray(camera.angle_rad), camera.distance_mm, np.asarray(pattern_x_mm, np.float64),
        surface.height, surface.slope, surface.z_min_mm, surface.z_max_mm, k, 0.0,
    )
    return _out(xa)


def apparent_displacement(
    camera: Camera2D,
    sample_x_mm: ArrayLike,
    surface: Surface2D,
    n2: float,
    *,
    n1: float = 1.0,
    sample_position: SamplePosition = "reference",
) -> FloatArray:
    """Apparent displacement δ = X − x_p of the pattern, reported at given sample positions.

    Parameters
    ----------
    camera, surface, n2, n1
        As in :func:`trace_2d`.
    sample_x_mm : array_like, shape (...)
        Where δ is reported, mm: at the pattern point x_p (``"reference"``), at
        the apparent position X (``"measurement"``) or at (x_p + X)/2
        (``"midpoint"``, symmetric-deformation PIV).
    sample_position : {"reference", "midpoint", "measurement"}

    Returns
    -------
    ndarray, shape (...)
        δ, mm (flat interface: −h (tan a − tan i_r), away from the camera).
    """
    _check_choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _check_indices(n1, n2)
    xa, xp = _sampled_apparent(
        np.asarray(camera.angle_rad), camera.distance_mm, np.asarray(sample_x_mm, np.float64),
        surface.height, surface.slope, surface.z_min_mm, surface.z_max_mm, k,
        _SAMPLE_W[sample_position],
    )
    return _out(xa - xp)


# --------------------------------------------------------------------------- stereo solve


def _pseudo_vector(
    x: FloatArray,
    d1: FloatArray,
    d2: FloatArray,
    a1: FloatArray,
    a2: FloatArray,
    dist1: float,
    dist2: float,
    solve: str,
    w: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    def _dir(a: FloatArray, dist: float, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        if math.isinf(dist):
            return np.sin(a) + 0.0 * p, np.cos(a) + 0.0 * p
        return dist * np.sin(a) - p, dist * np.cos(a) + 0.0 * p

    def _meet(p1: FloatArray, p2: FloatArray) -> tuple[FloatArray, FloatArray]:
        # p1 + t1 v1 = p2 + t2 v2  ->  t1 = cross(p2 - p1, v2) / cross(v1, v2)
        vx1, vz1 = _dir(a1, dist1, p1)
        vx2, vz2 = _dir(a2, dist2, p2)
        t1 = ((p2 - p1) * vz2) / (vx1 * vz2 - vz1 * vx2)
        return p1 + t1 * vx1, t1 * vz1

    if solve == "linearised":
        vx1, vz1 = _dir(a1, dist1, x)
        vx2, vz2 = _dir(a2, dist2, x)
        r1, r2 = vx1 / vz1, vx2 / vz2
        dz = (d2 - d1) / (r1 - r2)
        return d1 + dz * r1, dz
    mx, mz = _meet(x + (1.0 - w) * d1, x + (1.0 - w) * d2)  # measurement rays
    if w == 0.0:
        return mx - x, mz
    rx, rz = _meet(x - w * d1, x - w * d2)  # reference rays
    return mx - rx, mz - rz


def pseudo_vector_2d(
    x_mm: ArrayLike,
    delta1_mm: ArrayLike,
    delta2_mm: ArrayLike,
    camera1: Camera2D,
    camera2: Camera2D,
    *,
    solve: StereoSolve = "exact",
    sample_position: SamplePosition = "reference",
) -> tuple[FloatArray, FloatArray]:
    """Stereo pseudo vector (dx, dz) from two cameras' apparent displacements (thesis fig. 3.5).

    Parameters
    ----------
    x_mm : array_like, shape (...)
        Grid point on z = 0 where both displacements are reported, mm.
    delta1_mm, delta2_mm : array_like, shape (...)
        Apparent displacements δ₁, δ₂ along x on z = 0, mm, of cameras 1 and 2.
    camera1, camera2 : Camera2D
        The two cameras (their angles must differ).
    solve : {"exact", "linearised"}
        ``"exact"``: camera c's measurement ray passes through
        q_c + δ_c and its reference ray through q_c = x − w δ_c (w = 0, ½, 1 for
        ``sample_position``); the pseudo vector is the meeting point of the
        measurement rays minus that of the reference rays (reference sampling:
        the lines from each pinhole through (x + δ_c, 0), eqs. 4.4–4.5).
        ``"linearised"``: δ_c = dx − dz (C_x − x)/C_z, the projection's gradient
        at (x, 0), as a one-step Soloff 4 × 3 solve; it overestimates (dx, dz) by
        C_z/(C_z − dz).  Both are identical for parallel cameras, where
        δ_c = dx − dz tan a_c.
    sample_position : {"reference", "midpoint", "measurement"}
        Where the displacements are reported (exact solve only).  Treating
        midpoint or measurement vectors as reference ones biases dz (−0.22 % and
        −0.44 % for the thesis flat); the ray-pair construction is not exact
        either (+0.21 %, +0.41 %): resample to reference points for an exact solve.

    Returns
    -------
    dx, dz : ndarray, shape (...)
        Pseudo vector, mm; dz > 0 when the pattern appears raised, dx > 0 toward +x.
    """
    _check_choice("solve", solve, ("exact", "linearised"))
    _check_choice("sample_position", sample_position, tuple(_SAMPLE_W))
    _check_stereo_pair(camera1, camera2)
    x, d1, d2 = np.broadcast_arrays(
        *(np.asarray(v, dtype=np.float64) for v in (x_mm, delta1_mm, delta2_mm))
    )
    dx, dz = _pseudo_vector(
        x, d1, d2, np.asarray(camera1.angle_rad), np.asarray(camera2.angle_rad),
        camera1.distance_mm, camera2.distance_mm, solve, _SAMPLE_W[sample_position],
    )
    return _out(dx), _out(dz)


# --------------------------------------------------------------------------- plane models


def _plane_delta(
    angle: float,
    distance: float,
    h: FloatArray,
    s: FloatArray,
    x: FloatArray,
    k: float,
) -> FloatArray:
    """δ of the pattern point x under the plane z = h + s (ξ − x): exact (pinhole, root find on
    the medium ray angle φ) or explicit for a parallel camera."""
    beta = -np.arctan(s)  # angle of the upward normal from the vertical
    if math.isinf(distance):
        phi = beta + np.arcsin(k * np.sin(angle - beta))
    else:
        cx, cz = distance * math.sin(angle), distance * math.cos(angle)

        def neg_residual(p: FloatArray) -> FloatArray:
            zc = h / (1.0 - s * np.tan(p))
            xc = x + zc * np.tan(p)
            psi = np.arctan2(cx - xc, cz - zc)
            return np.sin(p - beta) - k * np.sin(psi - beta)

        ir = math.asin(k)
        guess = np.broadcast_to(beta + np.arcsin(k * np.sin(angle - beta)),
                                np.broadcast(h, s, x).shape).copy()
        width = np.full_like(guess, 0.05)
        phi = _solve_increasing(neg_residual, guess, width, xtol=1e-15)
        phi = np.clip(phi, beta - ir, beta + ir)
    zc = h / (1.0 - s * np.tan(phi))
    xc = x + zc * np.tan(phi)
    if math.isinf(distance):
        ta = math.tan(angle)
    else:
        ta = (distance * math.sin(angle) - xc) / (distance * math.cos(angle) - zc)
    return xc - zc * ta - x


def _plane_pseudo_vector(
    h: FloatArray,
    s: FloatArray,
    x: FloatArray,
    camera1: Camera2D,
    camera2: Camera2D,
    k: float,
    model: str,
) -> tuple[FloatArray, FloatArray]:
    if model == "small_angle":
        return -(1.0 - k) * h * np.arctan(s) + 0.0 * x, (1.0 - k) * h + 0.0 * x + 0.0 * s
    d1_, d2_ = (camera1.distance_mm, camera2.distance_mm) if model == "exact" else (math.inf,) * 2
    d1 = _plane_delta(camera1.angle_rad, d1_, h, s, x, k)
    d2 = _plane_delta(camera2.angle_rad, d2_, h, s, x, k)
    a1, a2 = np.asarray(camera1.angle_rad), np.asarray(camera2.angle_rad)
    return _pseudo_vector(x, d1, d2, a1, a2, d1_, d2_, "exact")


def _check_stereo_pair(camera1: Camera2D, camera2: Camera2D) -> None:
    if camera1.angle_deg == camera2.angle_deg:
        raise ValueError(
            f"camera2.angle_deg = {camera2.angle_deg!r} deg: must differ from camera1's"
        )


def flat_pseudo_vector(
    height_mm: ArrayLike,
    x_mm: ArrayLike,
    camera1: Camera2D,
    camera2: Camera2D,
    n2: float,
    *,
    n1: float = 1.0,
    model: FlatModel = "exact",
) -> tuple[FloatArray, FloatArray]:
    """Pseudo vector of a pattern point under a flat interface (thesis sec. 4.2).

    Parameters
    ----------
    height_mm : array_like, shape (...)
        Interface height h, mm, > 0.
    x_mm : array_like, shape (...)
        Pattern point (thesis px), mm.
    camera1, camera2 : Camera2D
        Stereo pair (thesis: right = +α, left = −α).
    n2, n1 : float
        Indices below / above the interface.
    model : {"exact", "paraxial", "small_angle"}
        ``"exact"``: pinholes at their distances, crossing by root finding
        (eqs. 4.1–4.3 with a = L cos α − h) and ray intersection (eqs. 4.4–4.5).
        ``"paraxial"``: parallel cameras, eq. 4.6 (symmetric; general form in the
        module notes).  ``"small_angle"``: dz = (1 − k) h, dx = 0 (eq. 4.8).

    Returns
    -------
    dx, dz : ndarray, shape (...)
        mm.  Errors: paraxial vs exact ~ h (x/H)² and h² α²/H; small-angle vs
        paraxial dz ≈ −k (1 − k²) α² h / 2.
    """
    _check_choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _check_indices(n1, n2)
    h = _positive_array("height_mm", height_mm, "mm")
    x = np.asarray(x_mm, dtype=np.float64)
    h, x = np.broadcast_arrays(h, x)
    return _out2(_plane_pseudo_vector(h, np.zeros_like(h), x, camera1, camera2, k, model))


def sloped_pseudo_vector(
    height_mm: ArrayLike,
    slope_deg: ArrayLike,
    x_mm: ArrayLike,
    camera1: Camera2D,
    camera2: Camera2D,
    n2: float,
    *,
    n1: float = 1.0,
    model: FlatModel = "exact",
) -> tuple[FloatArray, FloatArray]:
    """Pseudo vector under a locally planar, sloped interface (thesis sec. 4.3).

    Parameters
    ----------
    height_mm : array_like, shape (...)
        Height h of the plane above the pattern point, mm, > 0 (thesis (D − px) tan θ).
    slope_deg : array_like, shape (...)
        Slope angle θ, degrees, > 0 rising toward +x (thesis θ = −θ here);
        |θ| < 90° − asin(n1/n2).
    x_mm : array_like, shape (...)
        Pattern point, mm.
    camera1, camera2, n2, n1
        As in :func:`flat_pseudo_vector`.
    model : {"exact", "paraxial", "small_angle"}
        Exact: eqs. 4.9–4.14 (root find on the medium ray angle); paraxial:
        eqs. 4.15–4.17 (explicit); small angle: eqs. 4.24–4.25,
        dz = (1 − k) h, dx = −(1 − k) h θ.

    Returns
    -------
    dx, dz : ndarray, shape (...)
        mm.  dz is even in θ for symmetric cameras (slope enters dz at O(θ²));
        dx ≈ h f(α) θ with f → −(1 − k).
    """
    _check_choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _check_indices(n1, n2)
    h = _positive_array("height_mm", height_mm, "mm")
    th = np.asarray(slope_deg, dtype=np.float64)
    lim = 90.0 - math.degrees(math.asin(k)) - 1.0
    if not (np.all(np.isfinite(th)) and np.all(np.abs(th) < lim)):
        raise ValueError(f"slope_deg = {slope_deg!r} deg: allowed range is (-{lim:.1f}, {lim:.1f})")
    x = np.asarray(x_mm, dtype=np.float64)
    h, th, x = np.broadcast_arrays(h, th, x)
    return _out2(_plane_pseudo_vector(h, np.tan(np.deg2rad(th)), x, camera1, camera2, k, model))


# --------------------------------------------------------------------------- stereo factors


@dataclass(frozen=True)
class StereoFactors:
    """Paraxial linear response of the pseudo vector to height and slope (module notes).

    (dx, dz) = h (dx_per_height, dz_per_height) + h_p s (dx_per_slope, dz_per_slope)
    for a slowly varying interface of height h and slope s = dh/dx (OrX), and
    dy = h_p s_y dy_per_slope for a slope s_y = dh/dy (OrY).

    Parameters
    ----------
    dz_per_height : float
        c_z = (g₁ − g₂)/(t₁ − t₂) (symmetric: (tan α − tan i_r)/tan α, eq. 4.6), > 0.
    dx_per_height : float
        c_x = (g₂ t₁ − g₁ t₂)/(t₂ − t₁) (0 for symmetric cameras).
    dx_per_slope, dz_per_slope : float
        F_x, F_z: mm of dx, dz per mm of mean height per unit slope, for the
        sample position and registration they were computed for.
    dy_per_slope : float
        mean of −(1 − k cos a_c / cos i_r,c): dy per mm of height per unit y-slope.
    """

    dz_per_height: float
    dx_per_height: float
    dx_per_slope: float
    dz_per_slope: float
    dy_per_slope: float

    def __post_init__(self) -> None:
        for name in ("dz_per_height", "dx_per_height", "dx_per_slope", "dz_per_slope",
                     "dy_per_slope"):
            _check_finite(name, getattr(self, name), "(mm/mm)")
        if not self.dz_per_height > 0:
            raise ValueError(f"dz_per_height = {self.dz_per_height!r} (mm/mm): must be > 0")


def _factors_arrays(
    a1: FloatArray, a2: FloatArray, k: float, w: float, register: bool
) -> tuple[FloatArray, ...]:
    t1, g1, f1, r1 = _flat_coeffs(a1, k)
    t2, g2, f2, r2 = _flat_coeffs(a2, k)
    cz = (g1 - g2) / (t1 - t2)
    cx = (g2 * t1 - g1 * t2) / (t2 - t1)
    o1 = 0.0 if register else (1.0 - w) * r1 + w * t1  # d_c / h_p
    o2 = 0.0 if register else (1.0 - w) * r2 + w * t2
    F1, F2 = f1 - g1 * o1, f2 - g2 * o2
    Fz = (F2 - F1) / (t1 - t2)
    Fx = (F1 * t2 - F2 * t1) / (t2 - t1)
    fy = 0.5 * (-(1.0 - k * np.cos(a1) / np.cos(np.arcsin(k * np.sin(a1))))
                - (1.0 - k * np.cos(a2) / np.cos(np.arcsin(k * np.sin(a2)))))
    return cz, cx, Fx, Fz, fy


def stereo_factors(
    alpha1_deg: float,
    alpha2_deg: float,
    n2: float,
    *,
    n1: float = 1.0,
    sample_position: SamplePosition = "midpoint",
    register: bool = False,
) -> StereoFactors:
    """Height and slope factors of the pseudo vector for a camera pair (paraxial, first order).

    Parameters
    ----------
    alpha1_deg, alpha2_deg : float
        Camera angles, degrees (e.g. +10, −10).
    n2, n1 : float
        Indices.
    sample_position : {"reference", "midpoint", "measurement"}
        Where the displacements are reported (sets the crossing offsets d_c).
    register : bool
        True if each camera's displacement is taken at its own crossing point
        (x − d_c), which removes the offsets.

    Returns
    -------
    StereoFactors
    """
    _check_choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _check_indices(n1, n2)
    a1, a2 = _angles_rad("alpha1_deg", alpha1_deg), _angles_rad("alpha2_deg", alpha2_deg)
    if float(a1) == float(a2):
        raise ValueError(f"alpha2_deg = {alpha2_deg!r} deg: must differ from alpha1_deg")
    vals = _factors_arrays(a1, a2, k, _SAMPLE_W[sample_position], register)
    return StereoFactors(*(float(v) for v in vals))


def height_from_dz(
    dz_mm: ArrayLike,
    camera1: Camera2D,
    camera2: Camera2D,
    n2: float,
    *,
    n1: float = 1.0,
    model: FlatModel = "paraxial",
    x_mm: ArrayLike = 0.0,
) -> FloatArray:
    """Interface height from dz (eq. 4.6 inverted, any camera angles).

    Parameters
    ----------
    dz_mm : array_like, shape (...)
        dz, mm, > 0.
    camera1, camera2 : Camera2D
        Stereo pair.
    n2, n1 : float
        Indices.
    model : {"exact", "paraxial", "small_angle"}
        ``"paraxial"``: h = dz / c_z, c_z = (g₁ − g₂)/(t₁ − t₂); symmetric cameras:
        h = dz tan α/(tan α − tan i_r).  ``"small_angle"``: h = dz/(1 − k)
        (eq. 4.8).  ``"exact"``: root of the exact finite-H flat model
        (:func:`flat_pseudo_vector`) at the pattern point ``x_mm``.
    x_mm : array_like, shape (...)
        Pattern point, mm (exact model only).

    Returns
    -------
    ndarray, shape (...)
        h, mm.
    """
    _check_choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _check_indices(n1, n2)
    dz = _positive_array("dz_mm", dz_mm, "mm")
    if model == "small_angle":
        return _out(dz / (1.0 - k))
    a1, a2 = np.asarray(camera1.angle_rad), np.asarray(camera2.angle_rad)
    cz = _factors_arrays(a1, a2, k, 0.0, True)[0]
    h0 = dz / cz
    if model == "paraxial":
        return _out(h0)
    x = np.asarray(x_mm, dtype=np.float64)
    dz, x = np.broadcast_arrays(dz, x)
    h0 = np.broadcast_to(h0, dz.shape)

    def fun(h: FloatArray) -> FloatArray:
        hh = np.maximum(h, 1e-9)
        return _plane_pseudo_vector(hh, np.zeros_like(hh), x, camera1, camera2, k, "exact")[1] - dz

    return _out(_solve_increasing(fun, h0.copy(), 0.02 * h0 + 1e-6, xtol=1e-13))


def slope_from_pseudo_vector(
    dx_mm: ArrayLike,
    dz_mm: ArrayLike,
    mean_height_mm: float,
    factors: StereoFactors,
) -> FloatArray:
    """Surface slope dh/dx carried by the pseudo vector (the slope estimator).

    s = (c_z dx − c_x dz) / (h̄ (c_z F_x − c_x F_z)); symmetric cameras:
    s = dx / (h̄ F_x), F_x → −(1 − k) for small angles (cf. FS-SS).

    Parameters
    ----------
    dx_mm, dz_mm : array_like, shape (...)
        Pseudo vector, mm.
    mean_height_mm : float
        h̄, mm (e.g. the mean of the dz estimator).
    factors : StereoFactors
        From :func:`stereo_factors` for the same cameras and sample position.

    Returns
    -------
    ndarray, shape (...)
        dh/dx, dimensionless; integrate (and add h̄) for the height.
    """
    _check_positive("mean_height_mm", mean_height_mm, "mm")
    f = factors
    dx, dz = np.asarray(dx_mm, np.float64), np.asarray(dz_mm, np.float64)
    den = mean_height_mm * (f.dz_per_height * f.dx_per_slope - f.dx_per_height * f.dz_per_slope)
    return _out((f.dz_per_height * dx - f.dx_per_height * dz) / den)


# --------------------------------------------------------------------------- transfer model


def _transfer(
    kappa: ArrayLike,
    mean_height_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    n1: float,
    alpha2_deg: ArrayLike | None,
    sample_position: str,
    register: bool,
) -> tuple[ComplexArray, ComplexArray]:
    _check_choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _check_indices(n1, n2)
    kap = np.asarray(kappa, dtype=np.float64)
    if not (np.all(np.isfinite(kap)) and np.all(kap >= 0)):
        raise ValueError(f"kappa = {kappa!r} rad/mm: must be finite and >= 0")
    hp = _positive_array("mean_height_mm", mean_height_mm, "mm")
    a1 = _angles_rad("alpha_deg", alpha_deg)
    a2 = -a1 if alpha2_deg is None else _angles_rad("alpha2_deg", alpha2_deg)
    if np.any(a1 == a2):
        raise ValueError(f"alpha2_deg = {alpha2_deg!r} deg: must differ from alpha_deg")
    w = _SAMPLE_W[sample_position]
    t1, g1, f1, r1 = _flat_coeffs(a1, k)
    t2, g2, f2, r2 = _flat_coeffs(a2, k)
    d1 = 0.0 if register else hp * ((1.0 - w) * r1 + w * t1)
    d2 = 0.0 if register else hp * ((1.0 - w) * r2 + w * t2)
    p1 = np.exp(1j * kap * d1) * (-g1 + 1j * kap * hp * f1)
    p2 = np.exp(1j * kap * d2) * (-g2 + 1j * kap * hp * f2)
    g_dz = (p2 - p1) / (g1 - g2)
    cz, cx, fx, fz, _fy = _factors_arrays(a1, a2, k, w, register)
    qz = (p2 - p1) / (t1 - t2)
    qx = (p1 * t2 - p2 * t1) / (t2 - t1)
    num = cz * qx - cx * qz
    den = hp * (cz * fx - cx * fz)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_s = np.where(kap > 0, num / (1j * np.where(kap > 0, kap, 1.0) * den), 1.0 + 0j)
    return np.asarray(g_dz, np.complex128), np.asarray(g_s, np.complex128)


def transfer_dz(
    kappa_per_mm: ArrayLike,
    mean_height_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
    alpha2_deg: ArrayLike | None = None,
    sample_position: SamplePosition = "midpoint",
    register: bool = False,
) -> ComplexArray:
    """First-order OrX transfer G_dz(κ) of the dz height estimator (eq. 4.6 inverted).

    The reconstructed perturbation of h = h_p + Re(A e^{iκx}) is Re(G A e^{iκx}):
    Re G is the signed amplitude ratio (< 0: reversal), Im G a quadrature
    (phase) error (0 for symmetric cameras).

    Parameters
    ----------
    kappa_per_mm : array_like
        Wavenumber κ = 2π/λ, rad/mm, >= 0.
    mean_height_mm : array_like
        h_p, mm.
    alpha_deg : array_like
        Camera 1 angle α, degrees.
    n2 : float
        Index below the interface.
    n1 : float, optional
        Index above (1.0).
    alpha2_deg : array_like, optional
        Camera 2 angle (default −α).
    sample_position : {"reference", "midpoint", "measurement"}
        Where the displacements are reported; sets d_c.
    register : bool
        Take each camera's displacement at its own crossing (G → 1).

    Returns
    -------
    ndarray of complex, broadcast shape
        G_dz = (P₂ − P₁)/(g₁ − g₂), P_c = e^{iκd_c}(−g_c + iκ h_p f̃_c); symmetric:
        cos κd + κ h_p (f̃/g) sin κd ≈ cos κd − (κ h_p/α) sin κd.  Valid to
        first order in A κ and paraxial.
    """
    g_dz, _g_s = _transfer(kappa_per_mm, mean_height_mm, alpha_deg, n2, n1, alpha2_deg,
                           sample_position, register)
    return _out(g_dz)


def transfer_slope(
    kappa_per_mm: ArrayLike,
    mean_height_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
    alpha2_deg: ArrayLike | None = None,
    sample_position: SamplePosition = "midpoint",
    register: bool = False,
) -> ComplexArray:
    """First-order OrX transfer G_s(κ) of the slope estimator (integrated dx-slope).

    Same parameters and meaning as :func:`transfer_dz`.  Symmetric cameras:
    G_s = (h_p f̃ cos κd − g sin(κd)/κ)/(h_p f̃ − g d) → 1 for κ → 0 (the slope
    factor F = f̃ − g d/h_p is that of :func:`stereo_factors`); ≈ cos κd, the
    average of the slopes at the two crossings 2d apart, unless ``register``.

    Returns
    -------
    ndarray of complex, broadcast shape
    """
    _g_dz, g_s = _transfer(kappa_per_mm, mean_height_mm, alpha_deg, n2, n1, alpha2_deg,
                           sample_position, register)
    return _out(g_s)


# --------------------------------------------------------------------------- crest / trough


@dataclass(frozen=True)
class CrestTrough:
    """dz at the apex of a triangular crest and trough (thesis sec. 5.4, eqs. 5.4–5.7).

    Parameters
    ----------
    dz_crest_mm, dz_trough_mm : ndarray
        dz_a, dz_b, mm.
    height_ratio : ndarray
        (h_dz(crest) − h_dz(trough)) / (2A), heights from eq. 4.6 inverted:
        1 is exact, < 0 an amplitude reversal.
    on_facet : ndarray of bool
        False where the ray crosses beyond the facet (x > λ/4): the model's
        triangle then does not describe the ray.
    """

    dz_crest_mm: FloatArray
    dz_trough_mm: FloatArray
    height_ratio: FloatArray
    on_facet: NDArray[np.bool_]

    def __post_init__(self) -> None:
        shapes = {np.shape(v) for v in (self.dz_crest_mm, self.dz_trough_mm,
                                        self.height_ratio, self.on_facet)}
        if len(shapes) != 1:
            raise ValueError(f"CrestTrough fields shapes {sorted(shapes)}: must all be equal")

    @property
    def reversed(self) -> NDArray[np.bool_]:
        """True where the trough reads higher than the crest (dz_b > dz_a)."""
        return np.asarray(self.dz_trough_mm > self.dz_crest_mm)


def crest_trough_dz(
    mean_height_mm: ArrayLike,
    wavelength_mm: ArrayLike,
    amplitude_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
) -> CrestTrough:
    """The crest/trough amplitude-reversal criterion of thesis sec. 5.4 (paraxial, symmetric).

    Parameters
    ----------
    mean_height_mm : array_like
        h_p, mm.
    wavelength_mm : array_like
        λ, mm; the facet half-width is L_λ = λ/4 (thesis).
    amplitude_mm : array_like
        A, mm, 0 < A < h_p; facet slope tan θ = A/L_λ = 4A/λ (triangle wave of
        the same amplitude and wavelength; the thesis used θ = 2°, 8°).
    alpha_deg : array_like
        Symmetric camera angle α, degrees.
    n2, n1 : float
        Indices.

    Returns
    -------
    CrestTrough
        Eqs. 5.4, 5.6 and corrected 5.5, 5.7 (module notes); first order in A:
        height_ratio ≈ 1 − h_p (tan i_r − f̃/g)/L_λ ≈ 1 − h_p/(α L_λ).
    """
    k = _check_indices(n1, n2)
    hp = _positive_array("mean_height_mm", mean_height_mm, "mm")
    lam = _positive_array("wavelength_mm", wavelength_mm, "mm")
    amp = _positive_array("amplitude_mm", amplitude_mm, "mm")
    a = _angles_rad("alpha_deg", alpha_deg)
    if np.any(a <= 0):
        raise ValueError(f"alpha_deg = {alpha_deg!r} deg: must be > 0 (symmetric pair ±α)")
    if np.any(amp >= hp):
        raise ValueError(f"amplitude_mm = {amplitude_mm!r} mm: must be < mean_height_mm")
    hp, lam, amp, a = np.broadcast_arrays(hp, lam, amp, a)
    ll = lam / 4.0
    s = amp / ll
    th = np.arctan(s)
    phi_a = th + np.arcsin(k * np.sin(a - th))   # i_r,a + θ
    phi_b = -th + np.arcsin(k * np.sin(a + th))  # i_r,b − θ
    xa = (hp + amp) / (1.0 / np.tan(phi_a) + s)  # eq. 5.4
    xb = (hp - amp) / (1.0 / np.tan(phi_b) - s)  # eq. 5.5, corrected
    dza = hp + amp - s * xa - xa / np.tan(a)     # eq. 5.6
    dzb = hp - amp + s * xb - xb / np.tan(a)     # eq. 5.7
    cz = (np.tan(a) - np.tan(np.arcsin(k * np.sin(a)))) / np.tan(a)
    ratio = (dza - dzb) / (2.0 * amp * cz)
    return CrestTrough(dza, dzb, ratio, (xa <= ll) & (xb <= ll))


def reversal_mean_height_mm(
    wavelength_mm: float,
    alpha_deg: float,
    n2: float,
    *,
    n1: float = 1.0,
    model: Literal["cosine", "triangle"] = "cosine",
    sample_position: SamplePosition = "midpoint",
    amplitude_mm: float = 0.5,
    max_height_mm: float | None = None,
) -> float:
    """Smallest mean height h_p at which the dz estimator reverses the amplitude.

    Parameters
    ----------
    wavelength_mm : float
        λ, mm.
    alpha_deg : float
        Symmetric camera angle, degrees, > 0.
    n2, n1 : float
        Indices.
    model : {"cosine", "triangle"}
        ``"cosine"``: first zero of Re G_dz (:func:`transfer_dz`, with
        ``sample_position``); ``"triangle"``: zero of the sec. 5.4 crest/trough
        ratio (:func:`crest_trough_dz`, reference sampling, ``amplitude_mm``).
    max_height_mm : float, optional
        Search up to this h_p (default 5 λ).

    Returns
    -------
    float
        h_p, mm (NaN if none below ``max_height_mm``).
    """
    _check_choice("model", model, ("cosine", "triangle"))
    _check_positive("wavelength_mm", wavelength_mm, "mm")
    top = 5.0 * wavelength_mm if max_height_mm is None else max_height_mm
    _check_positive("max_height_mm", top, "mm")
    kap = 2.0 * math.pi / wavelength_mm

    def ratio(hp: FloatArray) -> FloatArray:
        if model == "cosine":
            return transfer_dz(kap, hp, alpha_deg, n2, n1=n1, sample_position=sample_position).real
        hh = np.maximum(hp, 1.0001 * amplitude_mm)
        return crest_trough_dz(hh, wavelength_mm, amplitude_mm, alpha_deg, n2, n1=n1).height_ratio

    lo_h = 1.0001 * amplitude_mm if model == "triangle" else 1e-6 * wavelength_mm
    grid = np.geomspace(lo_h, top, 2000)
    r = ratio(grid)
    idx = np.flatnonzero((r[:-1] > 0) & (r[1:] <= 0))
    if not idx.size:
        return math.nan
    lo, hi = float(grid[idx[0]]), float(grid[idx[0] + 1])
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if float(ratio(np.asarray(mid))) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- exact OrX / OrY


def _ory_landing(
    angle: FloatArray,
    distance: float,
    xa: FloatArray,
    ya: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
) -> tuple[FloatArray, FloatArray]:
    """3-D trace for a surface h(y) and a camera in the x–z plane (at y = 0)."""
    if math.isinf(distance):
        vx = np.tan(angle) + 0.0 * xa
        vy = 0.0 * ya
    else:
        cz = distance * np.cos(angle)
        vx = (distance * np.sin(angle) - xa) / cz
        vy = -ya / cz
    _, zc = _intersect(ya, vy, height, slope, zmin, zmax)
    xc, yc = xa + vx * zc, ya + vy * zc
    s = slope(yc)
    nd = np.sqrt(1.0 + vx * vx + vy * vy)
    dx, dy, dz = -vx / nd, -vy / nd, -1.0 / nd
    nn = np.sqrt(1.0 + s * s)
    ny, nz = -s / nn, 1.0 / nn
    cos_i = -(dy * ny + dz * nz)
    cos_t = np.sqrt(1.0 - k * k * (1.0 - cos_i * cos_i))
    tx = k * dx
    ty = k * dy + (k * cos_i - cos_t) * ny
    tz = k * dz + (k * cos_i - cos_t) * nz
    f = zc / -tz
    return xc + tx * f, yc + ty * f


def _ory_sampled_delta(
    angle: FloatArray,
    distance: float,
    ys: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
    w: float,
) -> tuple[FloatArray, FloatArray]:
    """(δx, δy) sampled at (0, ys) with sample position weight w: Newton, FD Jacobian."""
    zmid = 0.5 * (np.asarray(zmin) + np.asarray(zmax))
    _t, g, _f, _tr = _flat_coeffs(np.asarray(angle), k)
    shape = np.broadcast(ys, g, zmid).shape
    xa = np.broadcast_to(-(1.0 - w) * zmid * g, shape).copy()
    ya = np.broadcast_to(ys, shape).copy()
    eps = 1e-5
    for _ in range(40):
        lx, ly = _ory_landing(angle, distance, xa, ya, height, slope, zmin, zmax, k)
        rx, ry = w * xa + (1 - w) * lx, w * ya + (1 - w) * ly - ys
        lxx, lyx = _ory_landing(angle, distance, xa + eps, ya, height, slope, zmin, zmax, k)
        lxy, lyy = _ory_landing(angle, distance, xa, ya + eps, height, slope, zmin, zmax, k)
        j11 = w + (1 - w) * (lxx - lx) / eps
        j21 = (1 - w) * (lyx - ly) / eps
        j12 = (1 - w) * (lxy - lx) / eps
        j22 = w + (1 - w) * (lyy - ly) / eps
        det = j11 * j22 - j12 * j21
        sx = (j22 * rx - j12 * ry) / det
        sy = (j11 * ry - j21 * rx) / det
        xa, ya = xa - sx, ya - sy
        if float(np.max(np.abs(sx) + np.abs(sy))) < 1e-12:
            break
    lx, ly = _ory_landing(angle, distance, xa, ya, height, slope, zmin, zmax, k)
    return xa - lx, ya - ly


def _fit_harmonic(
    x: FloatArray, y: FloatArray, kap: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least squares y ≈ c0 + c1 x + cc cos κx + cs sin κx + (second harmonic) along the last
    axis; returns (c0, cc, cs).  The linear term absorbs the perspective trend of asymmetric
    pairs; the second harmonic (the O(A²) part) must be in the basis so it does not leak
    into the linear term and from there into the fundamental."""
    c, s = np.cos(kap * x), np.sin(kap * x)
    c2, s2 = 2.0 * c * c - 1.0, 2.0 * s * c
    one = np.ones_like(c)
    basis = np.stack(np.broadcast_arrays(one, x, c, s, c2, s2), axis=-1)  # (..., n, 6)
    ata = np.einsum("...ni,...nj->...ij", basis, basis)
    aty = np.einsum("...ni,...n->...i", basis, y)
    coef = np.linalg.solve(ata, aty[..., None])[..., 0]
    return coef[..., 0], coef[..., 2], coef[..., 3]


def amplitude_ratio_exact(
    mean_height_mm: ArrayLike,
    amplitude_mm: ArrayLike,
    wavelength_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
    estimator: Estimator = "dz",
    orientation: Orientation = "OrX",
    alpha2_deg: ArrayLike | None = None,
    distance_mm: float = 1600.0,
    sample_position: SamplePosition = "midpoint",
    register: bool = False,
    mean_height_known: bool = False,
    n_wavelengths: int = 2,
    points_per_wavelength: int = 48,
) -> ComplexArray:
    """Reconstructed/true amplitude of a cosine wave, from the exact ray trace (vectorised).

    Traces h = h_p + A cos κx (OrX; OrY: h = h_p + A cos κy, 3-D trace of the
    in-plane cameras) for both cameras at n_wavelengths × points_per_wavelength
    sample positions, forms the exact pseudo vectors, converts them to a
    height and fits the fundamental harmonic.

    Parameters
    ----------
    mean_height_mm, amplitude_mm, wavelength_mm, alpha_deg : array_like
        h_p (mm), A (mm, 0 < A < h_p), λ (mm), camera 1 angle α (degrees, > 0
        toward +x); broadcast together to the output shape.
    n2 : float
        Index below the interface.
    n1 : float, optional
        Index above (1.0).
    estimator : {"dz", "slope"}
        ``"dz"``: h = dz / c_z (eq. 4.6 inverted); ``"slope"``: the slope
        from (dx, dz) (:func:`slope_from_pseudo_vector`, OrY: from dy), with
        h̄ = mean of the dz estimate, integrated (fundamental harmonic of the
        slope integrated analytically).
    orientation : {"OrX", "OrY"}
        Wave crests parallel to y (OrX, slope in the camera plane) or to x.
    alpha2_deg : array_like, optional
        Camera 2 angle (default −α).
    distance_mm : float
        Pinhole distance H, mm (``inf``: parallel projection).
    sample_position : {"reference", "midpoint", "measurement"}
        Where each camera's displacement is reported (PIV convention).
    register : bool
        Take camera c's displacement where its ray crosses the mean interface
        z = h̄ at x (d_c from the flat model at h̄, finite H included) and invert
        the local first-order response δ'_c = −g_c h' + h̄ f̃_c s (local view
        angles) for the height and slope perturbations.
    mean_height_known : bool
        With ``register``: use the true h_p as h̄ (e.g. from a flat reference or
        the liquid volume) instead of the data's own mean, which carries an
        O(A²) bias that the dz estimator's gain amplifies.
    n_wavelengths, points_per_wavelength : int
        Sampling (the fit uses whole wavelengths centred on x = 0, a crest).

    Returns
    -------
    ndarray of complex, broadcast shape
        Ratio R such that the reconstructed perturbation is Re(R A e^{iκx}):
        Re R is the signed amplitude ratio (< 0: reversal), Im R the quadrature.
        Compare with :func:`transfer_dz` / :func:`transfer_slope`.
    """
    _check_choice("estimator", estimator, ("dz", "slope"))
    _check_choice("orientation", orientation, ("OrX", "OrY"))
    _check_choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _check_indices(n1, n2)
    if not (isinstance(distance_mm, int | float) and distance_mm > 0):
        raise ValueError(f"distance_mm = {distance_mm!r} mm: must be > 0 (inf allowed)")
    for name, v, lo in (("n_wavelengths", n_wavelengths, 1),
                        ("points_per_wavelength", points_per_wavelength, 8)):
        if not (isinstance(v, int) and v >= lo):
            raise ValueError(f"{name} = {v!r}: must be an integer >= {lo}")
    hp = _positive_array("mean_height_mm", mean_height_mm, "mm")
    amp = _positive_array("amplitude_mm", amplitude_mm, "mm")
    lam = _positive_array("wavelength_mm", wavelength_mm, "mm")
    a1 = _angles_rad("alpha_deg", alpha_deg)
    a2 = -a1 if alpha2_deg is None else _angles_rad("alpha2_deg", alpha2_deg)
    if np.any(amp >= hp):
        raise ValueError(f"amplitude_mm = {amplitude_mm!r} mm: must be < mean_height_mm")
    if np.any(a1 == a2):
        raise ValueError(f"alpha2_deg = {alpha2_deg!r} deg: must differ from alpha_deg")
    hp, amp, lam, a1, a2 = np.broadcast_arrays(hp, amp, lam, a1, a2)
    w = _SAMPLE_W[sample_position]
    n = n_wavelengths * points_per_wavelength
    u = (np.arange(n) + 0.5) / points_per_wavelength - 0.5 * n_wavelengths
    hp_, amp_, lam_ = hp[..., None], amp[..., None], lam[..., None]
    a1_, a2_ = a1[..., None], a2[..., None]
    kap = 2.0 * np.pi / lam_
    x = lam_ * u  # (..., n)
    zmin, zmax = hp_ - amp_, hp_ + amp_

    def height(xx: FloatArray) -> FloatArray:
        return hp_ + amp_ * np.cos(kap * xx)

    def slope(xx: FloatArray) -> FloatArray:
        return -amp_ * kap * np.sin(kap * xx)

    cz, cx, fx, fz, fy = (v[..., None] for v in _factors_arrays(a1, a2, k, w, register))
    dist = float(distance_mm)
    # the surface point under a pattern-plane point x is at x (1 - h/C_z) (+ offsets): fit the
    # pattern-plane profile with the correspondingly stretched wavenumber
    inv_cz = 0.0 if math.isinf(dist) else 0.5 / (dist * np.cos(a1_)) + 0.5 / (dist * np.cos(a2_))

    if orientation == "OrY":
        d1x, d1y = _ory_sampled_delta(a1_, dist, x, height, slope, zmin, zmax, k, w)
        d2x, d2y = _ory_sampled_delta(a2_, dist, x, height, slope, zmin, zmax, k, w)
        _dx, dz = _pseudo_vector(np.zeros_like(x), d1x, d2x, a1_, a2_, dist, dist, "exact", w)
        h_dz = dz / cz
        hbar = np.mean(h_dz, axis=-1, keepdims=True)
        kfit = kap * (1.0 - hbar * inv_cz)
        if estimator == "dz":
            _c0, cc, cs = _fit_harmonic(x, h_dz, kfit)
        else:
            s_est = 0.5 * (d1y + d2y) / (hbar * fy)
            _c0, bc, bs = _fit_harmonic(x, s_est, kfit)
            cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
        return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]

    def delta(angle: FloatArray, xs: FloatArray, hf: HeightFn, sf: HeightFn,
              lo: FloatArray, hi: FloatArray) -> FloatArray:
        xa, xp = _sampled_apparent(angle, dist, xs, hf, sf, lo, hi, k, w)
        return xa - xp

    d1 = delta(a1_, x, height, slope, zmin, zmax)
    d2 = delta(a2_, x, height, slope, zmin, zmax)
    dx, dz = _pseudo_vector(x, d1, d2, a1_, a2_, dist, dist, "exact", w)
    hbar = np.mean(dz / cz, axis=-1, keepdims=True)
    if register:
        # take camera c's displacement at the sample point whose measurement ray crosses the
        # mean interface z = h̄ at x (flat model at h̄, finite H), subtract the flat-h̄
        # displacement there, and invert the local first-order response
        # δ'_c = −g_c h' + h̄ f̃_c s (local view angles from (x, h̄) to each pinhole).
        def hflat(xx: FloatArray) -> FloatArray:
            return hbar + 0.0 * xx

        def sflat(xx: FloatArray) -> FloatArray:
            return 0.0 * xx

        def registered(hb: FloatArray) -> tuple[FloatArray, FloatArray]:
            per, gl, fl = [], [], []
            for ang in (a1_, a2_):
                _t, _g, _f, tr = _flat_coeffs(ang, k)
                xs = x - hb * ((1.0 - w) * tr + w * np.tan(ang))
                for _ in range(4 if not math.isinf(dist) else 0):
                    xa, _xp = _sampled_apparent(ang, dist, xs, hflat, sflat, hb, hb, k, w)
                    xs = xs + (x - xa - hb * _ray_ux(ang, dist, xa))
                per.append(delta(ang, xs, height, slope, zmin, zmax)
                           - delta(ang, xs, hflat, sflat, hb, hb))
                if math.isinf(dist):
                    loc = ang + 0.0 * x
                else:
                    loc = np.arctan((dist * np.sin(ang) - x) / (dist * np.cos(ang) - hb))
                _t, g_loc, f_loc, _tr = _flat_coeffs(loc, k)
                gl.append(g_loc)
                fl.append(f_loc)
            det = gl[0] * fl[1] - gl[1] * fl[0]
            h_reg = hb + (fl[0] * per[1] - fl[1] * per[0]) / det
            return h_reg, (gl[1] * per[0] - gl[0] * per[1]) / (-hb * det)

        if mean_height_known:
            hbar = hp_ + 0.0 * hbar
        else:  # h̄ consistent with the registered estimate (finite H): a fixed point
            for _ in range(_REGISTER_ITER):
                hp_est, s_reg = registered(hbar)
                hnew = np.mean(hp_est, axis=-1, keepdims=True)
                done = float(np.max(np.abs(hnew - hbar))) < 1e-10
                hbar = hnew
                if done:
                    break
        hp_est, s_reg = registered(hbar)
        if estimator == "slope":
            _c0, bc, bs = _fit_harmonic(x, s_reg, kap)
            cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
        else:
            _c0, cc, cs = _fit_harmonic(x, hp_est, kap)
        return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]
    hp_est = dz / cz
    kfit = kap * (1.0 - hbar * inv_cz)
    if estimator == "dz":
        _c0, cc, cs = _fit_harmonic(x, hp_est, kfit)
    else:
        s_est = (cz * dx - cx * dz) / (hbar * (cz * fx - cx * fz))
        _c0, bc, bs = _fit_harmonic(x, s_est, kfit)
        cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
    return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]
