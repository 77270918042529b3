"""Tests of fslab.reconstruct.models2d: every model against the numerical 2-D ray trace.

Tolerances follow each model's approximation order (paraxial ∝ 1/H on the axis
and (x/H)² across the field, small angle ∝ α², first-order transfer ∝ (Aκ)²),
checked by halving the small parameter where the leading term is not known in
closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fslab.reconstruct.models2d import (
    Camera2D,
    StereoFactors,
    Surface2D,
    amplitude_ratio_exact,
    apparent_displacement,
    apparent_position,
    crest_trough_dz,
    flat_pseudo_vector,
    height_from_dz,
    pseudo_vector_2d,
    reversal_mean_height_mm,
    slope_from_pseudo_vector,
    sloped_pseudo_vector,
    stereo_factors,
    trace_2d,
    transfer_dz,
    transfer_slope,
)

N_PLEX = 1.49
K = 1.0 / N_PLEX
H_MM = 1600.0
RIGHT, LEFT = Camera2D(10.0, H_MM), Camera2D(-10.0, H_MM)
RIGHT_PAR, LEFT_PAR = Camera2D(10.0, math.inf), Camera2D(-10.0, math.inf)
KAPPA = 2.0 * math.pi / 20.0  # thesis Plexiglas wave, λ = 20 mm


def _tan_r(alpha_rad: float) -> float:
    return math.tan(math.asin(K * math.sin(alpha_rad)))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("factory", "needle"),
    [
        (lambda: Camera2D(95.0), "angle_deg"),
        (lambda: Camera2D(10.0, -1.0), "distance_mm"),
        (lambda: Surface2D.flat(-2.0), "height_mm"),
        (lambda: Surface2D.cosine(1.0, 2.0, 20.0), "amplitude_mm"),
        (lambda: Surface2D.plane(5.0, 10.0, half_width_mm=100.0), "half_width_mm"),
        (lambda: flat_pseudo_vector(20.0, 0.0, RIGHT, RIGHT, N_PLEX), "camera2.angle_deg"),
        (lambda: flat_pseudo_vector(20.0, 0.0, RIGHT, LEFT, 0.9), "n2"),
        (lambda: flat_pseudo_vector(20.0, 0.0, RIGHT, LEFT, N_PLEX, model="exakt"), "model"),
        (lambda: transfer_dz(KAPPA, 20.0, 10.0, N_PLEX, sample_position="centre"),
         "sample_position"),
        (lambda: amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, estimator="dy"),
         "estimator"),
        (lambda: StereoFactors(-1.0, 0.0, 0.0, 0.0, 0.0), "dz_per_height"),
    ],
)
def test_bad_settings_raise_a_clear_value_error(factory, needle):
    with pytest.raises(ValueError, match=needle):
        factory()


# --------------------------------------------------------------------------- ray trace


@pytest.mark.parametrize("camera", [RIGHT, LEFT, RIGHT_PAR, Camera2D(23.5, 900.0)])
def test_inverse_trace_round_trips(camera):
    surf = Surface2D.cosine(20.0, 0.5, 20.0, phase_deg=30.0)
    xp = np.linspace(-30.0, 30.0, 41)
    xa = apparent_position(camera, xp, surf, N_PLEX)
    assert np.max(np.abs(trace_2d(camera, xa, surf, N_PLEX) - xp)) < 1e-10


def test_trace_of_a_flat_interface_is_closed_form_snell():
    a = math.radians(23.5)
    xa = np.array([-10.0, 0.0, 7.0])
    land = trace_2d(Camera2D(23.5, math.inf), xa, Surface2D.flat(12.7), 1.52)
    tan_r = math.tan(math.asin(math.sin(a) / 1.52))
    # the ray through (X, 0) crosses z = h at X + h tan a and lands at X + h (tan a − tan r)
    np.testing.assert_allclose(land, xa + 12.7 * (math.tan(a) - tan_r), atol=1e-12)
    # δ = X − x_p < 0: the pattern appears shifted away from the camera at +x
    assert np.all(apparent_displacement(RIGHT, xa, Surface2D.flat(12.7), 1.52) < 0)


def test_sample_positions_relate_by_the_displacement():
    surf = Surface2D.cosine(20.0, 0.5, 20.0)
    xp = np.linspace(-10.0, 10.0, 11)
    xa = apparent_position(RIGHT, xp, surf, N_PLEX)
    for name, w in (("reference", 0.0), ("midpoint", 0.5), ("measurement", 1.0)):
        d = apparent_displacement(RIGHT, xp + w * (xa - xp), surf, N_PLEX, sample_position=name)
        np.testing.assert_allclose(d, xa - xp, atol=1e-9)


# --------------------------------------------------------------------------- stereo solve


def test_pseudo_vector_parallel_sign_convention():
    dx, dz = 0.3, 2.0
    cams = (Camera2D(15.0, math.inf), Camera2D(-5.0, math.inf))
    deltas = [dx - dz * math.tan(c.angle_rad) for c in cams]  # δ_c = dx − dz tan a_c
    got = pseudo_vector_2d(4.0, deltas[0], deltas[1], *cams)
    np.testing.assert_allclose(got, (dx, dz), atol=1e-13)


def test_pseudo_vector_exact_and_linearised_with_pinholes():
    x0, dx, dz = 12.0, 0.4, 6.7
    deltas = []
    for cam in (RIGHT, LEFT):
        cx, cz = cam.position_mm  # project (x0 + dx, dz) from the pinhole onto z = 0
        deltas.append(cx + (x0 + dx - cx) * cz / (cz - dz) - x0)
    np.testing.assert_allclose(pseudo_vector_2d(x0, *deltas, RIGHT, LEFT), (dx, dz), atol=1e-12)
    lin = pseudo_vector_2d(x0, *deltas, RIGHT, LEFT, solve="linearised")
    cz = RIGHT.position_mm[1]
    np.testing.assert_allclose(lin, (dx * cz / (cz - dz), dz * cz / (cz - dz)), rtol=1e-12)


def test_treating_midpoint_vectors_as_reference_ones_biases_dz():
    surf = Surface2D.flat(20.0)
    truth = flat_pseudo_vector(20.0, 0.0, RIGHT, LEFT, N_PLEX)[1]
    d = [apparent_displacement(c, 0.0, surf, N_PLEX, sample_position="midpoint")
         for c in (RIGHT, LEFT)]
    naive = pseudo_vector_2d(0.0, *d, RIGHT, LEFT)[1] / truth - 1.0
    assert -2.5e-3 < naive < -1.9e-3  # the −0.22 % quoted in pseudo_vector_2d
    ref = [apparent_displacement(c, 0.0, surf, N_PLEX) for c in (RIGHT, LEFT)]
    assert abs(pseudo_vector_2d(0.0, *ref, RIGHT, LEFT)[1] - truth) < 1e-12


# --------------------------------------------------------------------------- flat interface


def _thesis_flat(px: float, alpha_deg: float, h: float, *, printed: bool) -> tuple[float, float]:
    """Eqs. 4.1–4.5 transcribed literally (printed: a = L cos α; corrected: L cos α − h)."""
    a, L = math.radians(alpha_deg), H_MM
    b1, b2 = L * math.sin(a) - px, L * math.sin(a) + px
    aa = L * math.cos(a) - (0.0 if printed else h)
    x1 = brentq(lambda x: math.sin(math.atan((b1 - x) / aa)) - math.sin(math.atan(x / h)) / K,
                0.0, h, xtol=1e-15)
    x2 = brentq(lambda x: math.sin(math.atan((b2 - x) / aa)) - math.sin(math.atan(x / h)) / K,
                0.0, h, xtol=1e-15)
    m2 = (h - L * math.cos(a)) / (L * math.sin(a) + px - x2)
    m1 = (L * math.cos(a) - h) / (L * math.sin(a) - px - x1)
    xq, zq = np.linalg.solve([[1.0, -1.0 / m2], [1.0, -1.0 / m1]],
                             [px - x2 - h / m2, px + x1 - h / m1])
    return float(xq - px), float(zq)


@pytest.mark.parametrize("px", [-50.0, 0.0, 30.0])
def test_flat_exact_matches_trace_and_thesis_equations(px):
    surf = Surface2D.flat(20.0)
    d = [apparent_displacement(c, px, surf, N_PLEX) for c in (RIGHT, LEFT)]
    traced = pseudo_vector_2d(px, *d, RIGHT, LEFT)
    model = flat_pseudo_vector(20.0, px, RIGHT, LEFT, N_PLEX)
    np.testing.assert_allclose(model, traced, atol=1e-9)
    np.testing.assert_allclose(model, _thesis_flat(px, 10.0, 20.0, printed=False), atol=1e-9)
    # the printed a = L cos α (eq. 4.1) is off by ~0.17 mm (2.5 %): a transcription typo
    assert _thesis_flat(px, 10.0, 20.0, printed=True)[1] - model[1] > 0.15


@pytest.mark.parametrize("h", [1.88, 10.0, 20.0])
def test_flat_exact_dz_inverts_to_height(h):
    x = np.array([-50.0, 0.0, 35.0])
    for cams in ((RIGHT, LEFT), (Camera2D(23.5), Camera2D(-5.0))):
        dz = flat_pseudo_vector(h, x, *cams, N_PLEX)[1]
        back = height_from_dz(dz, *cams, N_PLEX, model="exact", x_mm=x)
        assert np.max(np.abs(back - h)) < 1e-9


def test_flat_paraxial_error_on_axis_scales_as_h_over_H():
    h, a = 20.0, math.radians(10.0)
    par = flat_pseudo_vector(h, 0.0, RIGHT, LEFT, N_PLEX, model="paraxial")[1]
    np.testing.assert_allclose(par, h * (math.tan(a) - _tan_r(a)) / math.tan(a), rtol=1e-14)
    # leading term: the air ray from the crossing to the pinhole is steeper by
    # Δa = h g cos α / H, and dc_z/da = k sin a (1 − k²)/(1 − k² sin² a)^1.5   (eq. 4.6)
    g = math.tan(a) - _tan_r(a)
    dcz = K * math.sin(a) * (1 - K**2) / (1 - K**2 * math.sin(a) ** 2) ** 1.5
    errs = []
    for dist in (H_MM, 2 * H_MM):
        cams = Camera2D(10.0, dist), Camera2D(-10.0, dist)
        err = flat_pseudo_vector(h, 0.0, *cams, N_PLEX)[1] - par
        np.testing.assert_allclose(err, h * dcz * h * g * math.cos(a) / dist, rtol=0.02)
        errs.append(err)
    assert 1.95 < errs[0] / errs[1] < 2.05


def test_flat_exact_across_the_field_is_paraxial_at_the_local_angles():
    """dz(x) − dz(0) ∝ (x/H)² (parabolic, fig. 4.2) and dx ∝ x/H (linear, fig. 4.3)."""
    h = 20.0
    x = np.array([12.5, 25.0, 50.0])
    dx, dz = flat_pseudo_vector(h, x, RIGHT, LEFT, N_PLEX)
    dz0 = flat_pseudo_vector(h, 0.0, RIGHT, LEFT, N_PLEX)[1]
    curv = dz - dz0
    np.testing.assert_allclose(curv[1:] / curv[:-1], 4.0, rtol=0.01)
    dx_small = flat_pseudo_vector(h, np.array([-6.25, 6.25, 12.5]), RIGHT, LEFT, N_PLEX)[0]
    assert abs(dx_small[0] + dx_small[1]) < 1e-13  # odd in x
    np.testing.assert_allclose(dx_small[2] / dx_small[1], 2.0, rtol=0.01)  # linear near axis
    # the local view angles from each pattern point to the pinholes carry both effects
    for xi, dxi, dzi in zip(x, dx, dz, strict=True):
        loc = [Camera2D(math.degrees(math.atan2(c.position_mm[0] - xi, c.position_mm[1])),
                        math.inf) for c in (RIGHT, LEFT)]
        pdx, pdz = flat_pseudo_vector(h, xi, *loc, N_PLEX, model="paraxial")
        assert abs(dzi - pdz - (dz0 - flat_pseudo_vector(h, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX,
                                                             model="paraxial")[1])) < 2e-4
        assert abs(dxi - pdx) < 0.05 * abs(dxi)


def test_flat_small_angle_error_is_quadratic_in_alpha():
    h = 20.0
    errs = []
    for deg in (10.0, 5.0):
        cams = Camera2D(deg, math.inf), Camera2D(-deg, math.inf)
        small = flat_pseudo_vector(h, 0.0, *cams, N_PLEX, model="small_angle")
        par = flat_pseudo_vector(h, 0.0, *cams, N_PLEX, model="paraxial")
        np.testing.assert_allclose(small[1], (1 - K) * h, rtol=1e-14)   # eq. 4.8
        assert small[0] == 0.0 and abs(par[0]) < 1e-13
        a = math.radians(deg)
        err = small[1] - par[1]  # −k (1 − k²) α² h / 2 + O(α⁴)
        np.testing.assert_allclose(err, -K * (1 - K**2) * a**2 * h / 2, rtol=0.01)
        errs.append(err)
    assert 3.9 < errs[0] / errs[1] < 4.1


def test_height_from_dz_models():
    h = 10.0
    dz = flat_pseudo_vector(h, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")[1]
    assert abs(height_from_dz(dz, RIGHT, LEFT, N_PLEX) - h) < 1e-12
    assert abs(height_from_dz((1 - K) * h, RIGHT, LEFT, N_PLEX, model="small_angle") - h) < 1e-12
    asym = Camera2D(15.0, math.inf), Camera2D(-5.0, math.inf)
    dz = flat_pseudo_vector(h, 0.0, *asym, N_PLEX, model="paraxial")[1]
    assert abs(height_from_dz(dz, *asym, N_PLEX) - h) < 1e-12


# --------------------------------------------------------------------------- sloped interface


@pytest.mark.parametrize("theta", [-8.0, 3.0, 12.0])
def test_sloped_exact_matches_trace(theta):
    h = 5.0
    for xi in (-30.0, 0.0, 30.0):
        surf = Surface2D.plane(h, theta, x0_mm=xi, half_width_mm=20.0)
        d = [apparent_displacement(c, xi, surf, N_PLEX) for c in (RIGHT, LEFT)]
        np.testing.assert_allclose(sloped_pseudo_vector(h, theta, xi, RIGHT, LEFT, N_PLEX),
                                   pseudo_vector_2d(xi, *d, RIGHT, LEFT), atol=1e-9)


def test_sloped_paraxial_reproduces_thesis_eqs_4_16_4_17():
    """Thesis fig. 4.7 case: θ = 8°, D = 50 mm, α = 10°; its θ falls toward +x."""
    th, a, D = math.radians(8.0), math.radians(10.0), 50.0
    px = np.linspace(-40.0, 40.0, 9)
    t = math.tan(th)
    ir1, ir2 = math.asin(K * math.sin(a - th)), math.asin(K * math.sin(a + th))  # 4.15, 4.3
    T1, T2 = math.tan(ir1 + th), math.tan(ir2 - th)
    x1 = (D - px) * t * T1 / (1 + t * T1)  # eq. 4.10
    x2 = (D - px) * t * T2 / (1 - t * T2)  # eq. 4.12
    dz = 0.5 * (2 * (D - px) * t + (x2 - x1) * t - (x1 + x2) / math.tan(a))  # eq. 4.16
    dx = math.tan(a) * t * (x1 + x2) / 2 + (x1 - x2) / 2  # eq. 4.17
    got = sloped_pseudo_vector((D - px) * t, -8.0, px, RIGHT, LEFT, N_PLEX, model="paraxial")
    np.testing.assert_allclose(got, (dx, dz), atol=1e-12)
    # small angle (4.24, 4.25): dz = (1 − k) h, dx = (1 − k) h θ_thesis
    sdx, sdz = sloped_pseudo_vector((D - px) * t, -8.0, px, RIGHT, LEFT, N_PLEX,
                                    model="small_angle")
    np.testing.assert_allclose(sdz, (1 - K) * (D - px) * t, rtol=1e-12)
    np.testing.assert_allclose(sdx, (1 - K) * (D - px) * t * th, rtol=1e-12)


def test_slope_enters_dz_at_second_order_and_dx_at_first():
    h = 10.0
    dz0 = sloped_pseudo_vector(h, 0.0, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")[1]
    cont = []
    for th in (8.0, 4.0):
        dzp = sloped_pseudo_vector(h, th, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")[1]
        dzm = sloped_pseudo_vector(h, -th, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")[1]
        assert abs(dzp - dzm) < 1e-12  # even in θ
        cont.append(dzp - dz0)
    assert 3.9 < cont[0] / cont[1] < 4.1
    # dx = h f(α) θ for small θ, f = f̃ − g tan i_r (= the reference-sampling slope factor)
    f = stereo_factors(10.0, -10.0, N_PLEX, sample_position="reference").dx_per_slope
    th = math.radians(0.25)
    dx = sloped_pseudo_vector(h, 0.25, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")[0]
    np.testing.assert_allclose(dx / (h * math.tan(th)), f, rtol=1e-4)
    assert -(1 - K) * 1.06 < f < -(1 - K)


def test_sloped_small_angle_error_is_second_order():
    errs = []
    for al, th in ((10.0, 8.0), (5.0, 4.0)):
        cams = Camera2D(al, math.inf), Camera2D(-al, math.inf)
        pdx, pdz = sloped_pseudo_vector(10.0, th, 0.0, *cams, N_PLEX, model="paraxial")
        sdx, sdz = sloped_pseudo_vector(10.0, th, 0.0, *cams, N_PLEX, model="small_angle")
        errs.append((sdz - pdz, sdx / pdx - 1))
    assert 3.8 < errs[0][0] / errs[1][0] < 4.2
    assert 3.8 < errs[0][1] / errs[1][1] < 4.2


def test_sloped_paraxial_error_scales_as_one_over_H():
    errs = []
    par = sloped_pseudo_vector(10.0, 6.0, 0.0, RIGHT_PAR, LEFT_PAR, N_PLEX, model="paraxial")
    for dist in (H_MM, 2 * H_MM):
        ex = sloped_pseudo_vector(10.0, 6.0, 0.0, Camera2D(10.0, dist), Camera2D(-10.0, dist),
                                  N_PLEX)
        errs.append(np.subtract(ex, par))
    np.testing.assert_allclose(errs[0] / errs[1], 2.0, rtol=0.03)


# --------------------------------------------------------------------------- transfer model


@pytest.mark.parametrize(
    ("position", "expected"),
    [("reference", -23.5), ("midpoint", -28.2), ("measurement", -31.9)],
)
def test_thesis_orx_case_reverses_the_amplitude(position, expected):
    """h_p = 20 mm, n = 1.49, A = 0.5 mm, λ = 20 mm, α = ±10°, H = 1600 mm."""
    g = transfer_dz(KAPPA, 20.0, 10.0, N_PLEX, sample_position=position)
    r = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, sample_position=position)
    assert abs(g.imag) < 1e-12 and abs(r.imag) < 1e-6
    assert abs(g.real - expected) < 0.05
    assert r.real < -10.0  # reversed and much too large, as the thesis saw (sec. 5.2.2)
    assert abs(r - g) < 2 * (0.5 * KAPPA) ** 2 * abs(g)


def test_transfer_error_is_second_order_in_amplitude():
    for est, tf in (("dz", transfer_dz), ("slope", transfer_slope)):
        g = tf(KAPPA, 20.0, 10.0, N_PLEX)
        e = [abs(amplitude_ratio_exact(20.0, a, 20.0, 10.0, N_PLEX, estimator=est,
                                       distance_mm=math.inf) - g) for a in (0.4, 0.2)]
        assert 3.7 < e[0] / e[1] < 4.3


def test_transfer_small_angle_limit_is_the_design_formula():
    """G ≈ cos κd − (κ h_p/α) sin κd with d = h_p tan α (measurement sample position)."""
    hp = 3.0
    errs = []
    for deg in (4.0, 2.0):
        a = math.radians(deg)
        g = transfer_dz(KAPPA, hp, deg, N_PLEX, sample_position="measurement").real
        d = hp * math.tan(a)
        design = math.cos(KAPPA * d) - KAPPA * hp / a * math.sin(KAPPA * d)
        errs.append(g - design)
    assert 3.5 < errs[0] / errs[1] < 4.5
    # and the reversal (G = 0) near h_p = λ/2π √(α/tan α) for that sample position
    hrev = reversal_mean_height_mm(20.0, 2.0, N_PLEX, sample_position="measurement")
    assert abs(hrev - 20.0 / (2 * math.pi)) < 0.02 * hrev


def test_asymmetric_pair_transfer_is_complex_and_matches_the_trace():
    for est, tf in (("dz", transfer_dz), ("slope", transfer_slope)):
        g = tf(KAPPA, 5.0, 15.0, N_PLEX, alpha2_deg=-5.0)
        r = amplitude_ratio_exact(5.0, 0.1, 20.0, 15.0, N_PLEX, alpha2_deg=-5.0, estimator=est)
        assert abs(r - g) < 0.01
    assert abs(transfer_dz(KAPPA, 5.0, 15.0, N_PLEX, alpha2_deg=-5.0).imag) > 0.1


def test_ory_is_recovered():
    r = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, orientation="OrY")
    assert abs(r - 1) < 0.03  # second order in A κ: ~2 % at A κ = 0.16
    e = [abs(amplitude_ratio_exact(20.0, a, 20.0, 10.0, N_PLEX, orientation="OrY",
                                   distance_mm=math.inf) - 1) for a in (0.5, 0.25)]
    assert 3.6 < e[0] / e[1] < 4.4
    rs = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, orientation="OrY", estimator="slope")
    assert abs(rs - 1) < 0.01


def test_slope_estimator_ratio():
    # thin layer: the slope estimator is right; the factor is the ray-geometry one
    thin = amplitude_ratio_exact(1.0, 0.05, 20.0, 10.0, N_PLEX, estimator="slope")
    assert abs(thin - 1) < 0.01
    # thesis case: each camera sees the slope at its own crossing, 2d apart: G_s ≈ cos κd
    g = transfer_slope(KAPPA, 20.0, 10.0, N_PLEX)
    r = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, estimator="slope")
    assert abs(r - g) < 0.02 and 0.55 < r.real < 0.65
    # registered at the crossing points the slope estimator is within a few %
    reg = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, estimator="slope", register=True)
    assert abs(reg - 1) < 0.03


def test_registration_removes_the_first_order_error():
    assert abs(transfer_dz(KAPPA, 20.0, 10.0, N_PLEX, register=True) - 1) < 1e-12
    r = amplitude_ratio_exact(20.0, 0.025, 20.0, 10.0, N_PLEX, register=True,
                              distance_mm=math.inf)
    assert abs(r - 1) < 0.005
    # at the thesis amplitude it works if h̄ is known; the data's own mean is biased O(A²)
    known = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, register=True,
                                  mean_height_known=True)
    assert abs(known - 1) < 0.02
    own = amplitude_ratio_exact(20.0, 0.5, 20.0, 10.0, N_PLEX, register=True)
    assert 0.6 < own.real < 0.8


def test_slope_from_pseudo_vector_of_a_plane():
    cams = Camera2D(15.0, math.inf), Camera2D(-8.0, math.inf)
    f = stereo_factors(15.0, -8.0, N_PLEX, sample_position="reference")
    th = 0.3
    dx, dz = sloped_pseudo_vector(10.0, th, 0.0, *cams, N_PLEX, model="paraxial")
    s = slope_from_pseudo_vector(dx, dz, 10.0, f)
    np.testing.assert_allclose(s, math.tan(math.radians(th)), rtol=2e-3)


def test_ratio_map_is_vectorised_and_matches_the_transfer_model():
    hp = np.linspace(0.05, 2.0, 40)[:, None] * 20.0
    alpha = np.array([5.0, 10.0, 15.0, 23.5])[None, :]
    # one call for the whole (h_p, alpha) map: broadcasting, no loop per point
    r = amplitude_ratio_exact(hp, 0.5, 20.0, alpha, N_PLEX)
    rs = amplitude_ratio_exact(hp, 0.5, 20.0, alpha, N_PLEX, estimator="slope")
    assert r.shape == rs.shape == (40, 4)
    # the transfer model is first order in A κ and paraxial: error ≲ gain · ((A κ)² + 2 h_p/H),
    # the gain of the dz estimator being 1 + κ h_p / tan α (its slope amplification)
    small = (0.5 * KAPPA) ** 2 + 2 * hp / H_MM
    gain = 1 + KAPPA * hp / np.tan(np.radians(alpha))
    assert np.all(np.abs(r - transfer_dz(KAPPA, hp, alpha, N_PLEX)) <= gain * small)
    assert np.all(np.abs(rs - transfer_slope(KAPPA, hp, alpha, N_PLEX)) <= small)


# --------------------------------------------------------------------------- crest / trough


@pytest.mark.parametrize("hp", [0.6, 2.0, 5.0, 20.0])
def test_crest_trough_equations_match_a_triangle_wave_trace(hp):
    tri = Surface2D.triangle(hp, 0.5, 20.0)
    x = np.array([0.0, 10.0])  # crest apex, trough apex
    d = [apparent_displacement(c, x, tri, N_PLEX) for c in (RIGHT_PAR, LEFT_PAR)]
    dz = pseudo_vector_2d(x, *d, RIGHT_PAR, LEFT_PAR)[1]
    ct = crest_trough_dz(hp, 20.0, 0.5, 10.0, N_PLEX)
    assert bool(ct.on_facet)
    np.testing.assert_allclose([ct.dz_crest_mm, ct.dz_trough_mm], dz, atol=1e-9)
    # eq. 5.5 as printed, x_b = (h_p − L tan θ)/(cot(i_r,b + θ) + tan θ), disagrees
    a, th = math.radians(10.0), math.atan(0.1)
    irb = math.asin(K * math.sin(a + th))
    xb = (hp - 0.5) / (1 / math.tan(irb + th) + math.tan(th))
    assert abs(hp - (5.0 - xb) * math.tan(th) - xb / math.tan(a) - dz[1]) > 0.1


def test_crest_trough_first_order_ratio():
    hp, amp = 0.5, 0.002
    a = math.radians(10.0)
    tan_r = _tan_r(a)
    f = stereo_factors(10.0, -10.0, N_PLEX, sample_position="reference", register=True)
    g = math.tan(a) - tan_r
    expected = 1 - hp * (tan_r - f.dx_per_slope / g) / 5.0
    ct = crest_trough_dz(hp, 20.0, amp, 10.0, N_PLEX)
    assert abs(ct.height_ratio - expected) < 2e-3


def _crest_minus_trough_from_cosine_trace(hp: float, amp: float) -> float:
    surf = Surface2D.cosine(hp, amp, 20.0)
    x = np.array([0.0, 10.0])
    d = [apparent_displacement(c, x, surf, N_PLEX) for c in (RIGHT, LEFT)]
    h = height_from_dz(pseudo_vector_2d(x, *d, RIGHT, LEFT)[1], RIGHT, LEFT, N_PLEX)
    return float(h[0] - h[1])


def test_crest_trough_criterion_against_the_cosine_trace():
    # thesis case: both the criterion and the exact cosine trace reverse
    assert bool(crest_trough_dz(20.0, 20.0, 0.5, 10.0, N_PLEX).reversed)
    assert _crest_minus_trough_from_cosine_trace(20.0, 0.5) < 0
    # thin layer: neither reverses
    assert not bool(crest_trough_dz(0.3, 20.0, 0.1, 10.0, N_PLEX).reversed)
    assert _crest_minus_trough_from_cosine_trace(0.3, 0.1) > 0
    # in between the triangle is pessimistic: it keeps its full slope up to the apex
    h_tri = reversal_mean_height_mm(20.0, 10.0, N_PLEX, model="triangle")
    h_cos = reversal_mean_height_mm(20.0, 10.0, N_PLEX, sample_position="reference")
    assert 0.8 < h_tri < 0.95 and 3.7 < h_cos < 4.0
    assert bool(crest_trough_dz(2.0, 20.0, 0.5, 10.0, N_PLEX).reversed)
    assert _crest_minus_trough_from_cosine_trace(2.0, 0.5) > 0
    # the cosine threshold of the transfer model is that of the exact trace
    assert _crest_minus_trough_from_cosine_trace(0.97 * h_cos, 0.1) > 0
    assert _crest_minus_trough_from_cosine_trace(1.03 * h_cos, 0.1) < 0
