r"""Exact and approximate 2-D ray models of Stereo-PIV-SS (thesis ch. 4 and sec. 5.4).

A numerical 2-D ray trace (the reference), the stereo "pseudo vector" solve,
the thesis's flat- and sloped-interface models (exact, paraxial, small-angle),
the crest/trough amplitude-reversal criterion of sec. 5.4, and a first-order
transfer model of the OrX amplitude reversal, with the exact trace of an OrX
(and OrY) cosine wave to check it.  Pure numpy, vectorised, no Mitsuba.

Modules
-------
* :mod:`~fslab.reconstruct.models2d.settings`: :class:`Camera2D`,
  :class:`Surface2D` and the names of the sample positions and models;
* :mod:`~fslab.reconstruct.models2d.trace`: the exact 2-D ray trace (the
  reference) and the stereo pseudo-vector solve;
* :mod:`~fslab.reconstruct.models2d.planes`: the thesis's flat and sloped
  plane models, the stereo factors, and the height and slope estimators;
* :mod:`~fslab.reconstruct.models2d.transfer`: the first-order transfer model
  of the OrX amplitude reversal;
* :mod:`~fslab.reconstruct.models2d.reversal`: the crest/trough criterion, the
  reversal mean height, and the exact trace of a cosine wave.

Each module's notes derive its models; the conventions, the finite-H
caveats of the stereo solve, the mapping to the thesis's figures, the typos of
its printed equations and the numbers for its OrX wave are here.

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
  deformation reports).  It matters for OrX (:mod:`~fslab.reconstruct.models2d.transfer`)
  and for the finite-H solve (below).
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

from fslab.reconstruct.models2d.planes import (
    StereoFactors,
    flat_pseudo_vector,
    height_from_dz,
    slope_from_pseudo_vector,
    sloped_pseudo_vector,
    stereo_factors,
)
from fslab.reconstruct.models2d.reversal import (
    CrestTrough,
    amplitude_ratio_exact,
    crest_trough_dz,
    reversal_mean_height_mm,
)
from fslab.reconstruct.models2d.settings import (
    Camera2D,
    Estimator,
    FlatModel,
    Orientation,
    SamplePosition,
    StereoSolve,
    Surface2D,
)
from fslab.reconstruct.models2d.trace import (
    apparent_displacement,
    apparent_position,
    pseudo_vector_2d,
    trace_2d,
)
from fslab.reconstruct.models2d.transfer import transfer_dz, transfer_slope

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
