r"""The thesis's plane models of the pseudo vector, its stereo factors and their inversions.

Flat and locally planar, sloped interfaces (thesis secs. 4.2 and 4.3), each
exact (finite H), paraxial or small-angle (:func:`flat_pseudo_vector`,
:func:`sloped_pseudo_vector`); the paraxial first-order factors of the pseudo
vector per unit height and slope (:func:`stereo_factors`); and the two
estimators built on them, the height from dz (:func:`height_from_dz`, eq. 4.6
inverted) and the slope from (dx, dz) (:func:`slope_from_pseudo_vector`).
Conventions: :mod:`fslab.reconstruct.models2d`.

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from fslab.reconstruct.models2d._base import FloatArray, _angles_rad, _index_ratio, _out, _out2
from fslab.reconstruct.models2d.settings import _SAMPLE_W, Camera2D, FlatModel, SamplePosition
from fslab.reconstruct.models2d.trace import (
    _check_stereo_pair,
    _flat_coeffs,
    _pseudo_vector,
    _solve_increasing,
)
from fslab.validate import choice, field, real, real_array, store

__all__ = [
    "StereoFactors",
    "flat_pseudo_vector",
    "height_from_dz",
    "slope_from_pseudo_vector",
    "sloped_pseudo_vector",
    "stereo_factors",
]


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
    choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _index_ratio(n1, n2)
    h = real_array("height_mm", height_mm, unit="mm", gt=0)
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
    choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _index_ratio(n1, n2)
    h = real_array("height_mm", height_mm, unit="mm", gt=0)
    lim = 90.0 - math.degrees(math.asin(k)) - 1.0
    th = real_array("slope_deg", slope_deg, unit="deg", lt_abs=lim)
    x = np.asarray(x_mm, dtype=np.float64)
    h, th, x = np.broadcast_arrays(h, th, x)
    return _out2(_plane_pseudo_vector(h, np.tan(np.deg2rad(th)), x, camera1, camera2, k, model))


# --------------------------------------------------------------------------- stereo factors


@dataclass(frozen=True)
class StereoFactors:
    """Paraxial linear response of the pseudo vector to height and slope.

    (dx, dz) = h (dx_per_height, dz_per_height) + h_p s (dx_per_slope, dz_per_slope)
    for a slowly varying interface of height h and slope s = dh/dx (OrX), and
    dy = h_p s_y dy_per_slope for a slope s_y = dh/dy (OrY) (module notes, and
    the slope estimator in :mod:`fslab.reconstruct.models2d.transfer`).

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
        store(self, "dz_per_height",
              real(field(self, "dz_per_height"), self.dz_per_height, unit="mm/mm", gt=0))
        for name in ("dx_per_height", "dx_per_slope", "dz_per_slope", "dy_per_slope"):
            store(self, name, real(field(self, name), getattr(self, name), unit="mm/mm"))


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
    choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _index_ratio(n1, n2)
    a1, a2 = _angles_rad("alpha1_deg", alpha1_deg), _angles_rad("alpha2_deg", alpha2_deg)
    if float(a1) == float(a2):
        raise ValueError(f"alpha2_deg={alpha2_deg!r} is out of range: must differ from "
                         f"alpha1_deg={alpha1_deg!r} deg (a stereo pair)")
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
    choice("model", model, ("exact", "paraxial", "small_angle"))
    _check_stereo_pair(camera1, camera2)
    k = _index_ratio(n1, n2)
    dz = real_array("dz_mm", dz_mm, unit="mm", gt=0)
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
    real("mean_height_mm", mean_height_mm, unit="mm", gt=0)
    f = factors
    dx, dz = np.asarray(dx_mm, np.float64), np.asarray(dz_mm, np.float64)
    den = mean_height_mm * (f.dz_per_height * f.dx_per_slope - f.dx_per_height * f.dz_per_slope)
    return _out((f.dz_per_height * dx - f.dx_per_height * dz) / den)

