r"""First-order transfer model of the OrX amplitude reversal (the dz and slope estimators).

:func:`transfer_dz` and :func:`transfer_slope` give the complex gain with which
the dz height estimator (eq. 4.6 inverted) and the slope estimator pass a
small cosine perturbation of the interface, paraxial and to first order in
A κ; :func:`fslab.reconstruct.models2d.amplitude_ratio_exact` is the exact
trace that checks them.  Conventions: :mod:`fslab.reconstruct.models2d`.

Why OrX goes wrong: first-order transfer (derived again)
--------------------------------------------------------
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

which is the often-quoted small-angle formula with d = h_p tan α *only for the
measurement sample position*; reference: d = h_p tan i_r, midpoint: d = h_p (tan α + tan i_r)/2,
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
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from fslab.reconstruct.models2d._base import ComplexArray, _angles_rad, _index_ratio, _out
from fslab.reconstruct.models2d.planes import _factors_arrays
from fslab.reconstruct.models2d.settings import _SAMPLE_W, SamplePosition
from fslab.reconstruct.models2d.trace import _flat_coeffs
from fslab.validate import choice, real_array

__all__ = ["transfer_dz", "transfer_slope"]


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
    choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _index_ratio(n1, n2)
    kap = real_array("kappa_per_mm", kappa, unit="rad/mm")
    if not np.all(kap >= 0):
        raise ValueError(f"kappa_per_mm={kappa!r} is out of range: must be >= 0 rad/mm")
    hp = real_array("mean_height_mm", mean_height_mm, unit="mm", gt=0)
    a1 = _angles_rad("alpha_deg", alpha_deg)
    a2 = -a1 if alpha2_deg is None else _angles_rad("alpha2_deg", alpha2_deg)
    if np.any(a1 == a2):
        raise ValueError(f"alpha2_deg={alpha2_deg!r} is out of range: must differ from "
                         f"alpha_deg={alpha_deg!r} deg (a stereo pair)")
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

