"""FS-SS: equivalent height, h*, sign convention, integration, exact round trips."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pytest
from scipy.optimize import brentq

from fslab.reconstruct.fsss import (
    FSSSGeometry,
    Layer,
    SamplePosition,
    equivalent_height_mm,
    fsss_height,
    gradient_from_displacement,
)
from fslab.reconstruct.fsss.correction import _forward_displacement, _trace_landing
from fslab.reconstruct.integration import IntegrationMethod, integrate_gradient
from fslab.reconstruct.metrics import score

PLEXI = FSSSGeometry(mean_height_mm=20.0, index_liquid=1.49)  # thesis Plexiglas wave
TANK_LAYERS = (Layer(7.6, 1.0), Layer(5.0, 1.52))  # air gap, tank glass
TANK = FSSSGeometry(mean_height_mm=5.3, index_liquid=1.33, layers_below=TANK_LAYERS)


def _num(value: float | None) -> float:
    """A metric that must be present."""
    assert value is not None
    return value


def cosine_x(mean: float, amp: float, wavelength: float):
    """OrX cosine h = mean + A cos(κx) and its exact gradient."""
    k = 2 * np.pi / wavelength

    def f(x, y):
        return mean + amp * np.cos(k * x), -amp * k * np.sin(k * x), np.zeros_like(x)

    return f


# ----------------------------------------------------------------------------- geometry


def test_equivalent_height_thesis_tank() -> None:
    # thesis eq. 5.3: h_pm = h_p + (n2/n_g) h_g + (n2/n1) h_a
    hand = 5.3 + 1.33 / 1.52 * 5.0 + 1.33 / 1.0 * 7.6
    stack = [Layer(7.6, 1.0), Layer(5.0, 1.52), Layer(5.3, 1.33)]
    assert equivalent_height_mm(stack) == pytest.approx(hand, rel=1e-12)
    assert equivalent_height_mm(stack[::-1], index_reference=1.33) == pytest.approx(hand)
    assert TANK.equivalent_height_mm == pytest.approx(hand, rel=1e-12)
    assert hand == pytest.approx(19.783, abs=1e-9)


def test_h_star_hand_calculation() -> None:
    alpha = 1 - 1 / 1.49
    assert PLEXI.alpha == pytest.approx(alpha)
    hand = 1 / (1 / (alpha * 20.0) - 1 / 1600.0)  # Moisy / thesis eq. 2.1
    assert PLEXI.h_star_mm == pytest.approx(hand, rel=1e-12)
    assert PLEXI.h_star_thesis_mm == pytest.approx(hand, rel=1e-12)
    # tank: derived form alpha h_pm / (1 - D/L), D = sum t (1 - n1/n)
    a2 = 1 - 1 / 1.33
    h_pm = 5.3 + 1.33 / 1.52 * 5.0 + 1.33 * 7.6
    d = 5.3 * a2 + 5.0 * (1 - 1 / 1.52) + 7.6 * 0.0
    assert TANK.apparent_depth_shift_mm == pytest.approx(d)
    assert TANK.h_star_mm == pytest.approx(a2 * h_pm / (1 - d / 1600.0), rel=1e-12)
    assert TANK.h_star_thesis_mm == pytest.approx(1 / (1 / (a2 * h_pm) - 1 / 1600.0), rel=1e-12)


@pytest.mark.parametrize("geometry", [PLEXI, TANK], ids=["plexiglas", "water-tank"])
def test_h_star_against_exact_trace(geometry: FSSSGeometry) -> None:
    """A tiny tilt θ on the optical axis: exact −δr/θ must equal h*."""
    theta = 1e-6

    def plane(x, y):
        return geometry.mean_height_mm + theta * x, np.full_like(x, theta), np.zeros_like(x)

    g = np.array([-1.0, 0.0, 1.0])
    dx, dy = _forward_displacement(g, g, geometry, plane, sample_position="measurement")
    measured = -dx[1, 1] / theta
    assert measured == pytest.approx(geometry.h_star_mm, rel=1e-6)
    assert abs(dy[1, 1]) < 1e-15
    if geometry.layers_below:  # the literal thesis formula is 0.12 % off with layers
        assert abs(measured / geometry.h_star_thesis_mm - 1) > 1e-3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(mean_height_mm=-1.0, index_liquid=1.33), "mean_height_mm"),
        (dict(mean_height_mm=5.0, index_liquid=0.5), "index_liquid"),
        (dict(mean_height_mm=5.0, index_liquid=1.0), "index_liquid"),
        (dict(mean_height_mm=5.0, index_liquid=1.33, camera_distance_mm=4.0), "camera_distance_mm"),
        (dict(mean_height_mm=5.0, index_liquid=1.33, layers_below=(1.0,)), "layers_below"),
    ],
)
def test_geometry_validation(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        FSSSGeometry(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="thickness_mm"):
        Layer(0.0, 1.5)


# ----------------------------------------------------------------------------- sign


def test_sign_convention_independent_2d_snell() -> None:
    """Surface rising toward +x: the pattern seen on the axis appears shifted toward −x.

    Independent scalar 2-D trace (angles, not vectors) on the optical axis.
    """
    theta = 0.05  # dh/dx
    g = PLEXI
    n1, n2, hp, ell = 1.0, 1.49, g.mean_height_mm, g.camera_distance_mm
    # measurement pixel on the axis (p = 0): vertical ray, interface at h_p
    phi = math.atan(theta)  # incidence angle from the normal
    dev = phi - math.asin(n1 / n2 * math.sin(phi))  # deviation toward +x
    m = hp * math.tan(dev)
    assert m > 0  # the axis pixel sees a pattern point at +x

    def flat_landing(x0: float) -> float:
        beta = math.atan(x0 / ell)
        return x0 * (1 - hp / ell) + hp * math.tan(math.asin(n1 / n2 * math.sin(beta)))

    q = brentq(lambda x0: flat_landing(x0) - m, -10, 10, xtol=1e-15)
    delta = 0.0 - q  # δr = p − q
    assert delta < 0  # apparent shift toward −x (downhill)
    gx, _ = gradient_from_displacement([[delta]], [[0.0]], g)
    assert gx[0, 0] > 0
    assert gx[0, 0] == pytest.approx(theta, rel=0.01)  # linear theory, 5 % slope

    def plane(x, y):
        return hp + theta * x, np.full_like(x, theta), np.zeros_like(x)

    # the vector trace used by the forward model agrees with the scalar one
    lx, _ = _trace_landing(np.array([0.0]), np.array([0.0]), g, plane)
    assert lx[0] == pytest.approx(m, abs=1e-12)
    axis = np.array([-1.0, 0.0, 1.0])
    dx, _ = _forward_displacement(axis, axis, g, plane, sample_position="measurement")
    assert dx[1, 1] == pytest.approx(delta, abs=1e-10)


# ----------------------------------------------------------------------------- integration


def _oblique_cosine(ny: int, nx: int, dy: float, dx: float):
    y = (np.arange(ny) - 20) * dy
    x = (np.arange(nx) - 30) * dx
    xx, yy = np.meshgrid(x, y)
    k = 2 * np.pi / 20.0
    kx, ky = k * math.cos(0.5), k * math.sin(0.5)
    ph = kx * xx + ky * yy + 0.3
    amp = 0.5
    return ph, amp * np.cos(ph), -amp * kx * np.sin(ph), -amp * ky * np.sin(ph), amp


def _amplitude(h: np.ndarray, ph: np.ndarray) -> float:
    ok = np.isfinite(h)
    design = np.column_stack([np.ones(ok.sum()), np.cos(ph[ok]), np.sin(ph[ok])])
    c, *_ = np.linalg.lstsq(design, h[ok], rcond=None)
    return float(np.hypot(c[1], c[2]))


@pytest.mark.parametrize("shape", [(63, 64), (64, 63)])
@pytest.mark.parametrize("method", ["lsq", "spectral"])
def test_integrate_cosine_odd_even(shape: tuple[int, int], method: str) -> None:
    """Analytic gradients, non-square grid, Δy ≠ Δx (κΔx up to 0.5): absolute amplitude."""
    dy, dx = 1.3, 1.6
    ph, h, gx, gy, amp = _oblique_cosine(*shape, dy, dx)
    meth = cast(IntegrationMethod, method)
    rec = integrate_gradient(gx, gy, spacing_mm=(dy, dx), method=meth)
    assert abs(np.mean(rec)) < 1e-12
    assert abs(_amplitude(rec, ph) / amp - 1) < 0.005
    shape_rms = np.sqrt(np.mean((rec - (h - h.mean())) ** 2))
    assert shape_rms < 0.004 * amp


def test_integrate_lsq_equals_spectral_and_signed_spacing() -> None:
    _, _, gx, gy, _ = _oblique_cosine(31, 40, 1.1, 1.7)
    a = integrate_gradient(gx, gy, spacing_mm=(1.1, 1.7), method="lsq")
    b = integrate_gradient(gx, gy, spacing_mm=(1.1, 1.7), method="spectral")
    assert np.max(np.abs(a - b)) < 1e-10
    # rows stored top-down (y decreasing): same surface with a negative step
    c = integrate_gradient(gx[::-1], gy[::-1], spacing_mm=(-1.1, 1.7))
    assert np.max(np.abs(c[::-1] - a)) < 1e-10


def test_integrate_higher_order_beats_trapezoid() -> None:
    """The 4-point interval rule: trapezoid alone would lose (κΔ)²/12 of the amplitude."""
    dx = 2.0
    k = 2 * np.pi / 20.0
    x = np.arange(60) * dx
    ph = np.broadcast_to(k * x, (8, 60))
    gx = -0.5 * k * np.sin(ph)
    rec = integrate_gradient(gx, np.zeros_like(gx), spacing_mm=(1.0, dx))
    trapezoid_loss = (k * dx) ** 2 / 12  # 3.3 %
    assert abs(_amplitude(rec, ph) / 0.5 - 1) < 0.1 * trapezoid_loss


def test_integrate_mask_hole_and_regions() -> None:
    ph, h, gx, gy, amp = _oblique_cosine(40, 50, 1.2, 1.4)
    mask = np.ones(h.shape, dtype=bool)
    mask[15:25, 20:32] = False  # hole
    gx = gx.copy()
    gx[5, 5] = np.nan  # a rejected vector
    rec = integrate_gradient(gx, gy, spacing_mm=(1.2, 1.4), mask=mask)
    ok = mask & np.isfinite(gx)
    assert np.isnan(rec[~ok]).all() and np.isfinite(rec[ok]).all()
    truth = h[ok] - h[ok].mean()
    assert np.sqrt(np.mean((rec[ok] - truth) ** 2)) < 0.004 * amp
    assert abs(_amplitude(rec, ph) / amp - 1) < 0.005
    # two disconnected regions: each gets zero mean
    split = np.ones(h.shape, dtype=bool)
    split[:, 24:26] = False
    rec2 = integrate_gradient(gx, gy, spacing_mm=(1.2, 1.4), mask=split & np.isfinite(gx))
    assert abs(np.nanmean(rec2[:, :24])) < 1e-12 and abs(np.nanmean(rec2[:, 26:])) < 1e-12
    with pytest.raises(ValueError, match="spectral"):
        integrate_gradient(gx, gy, spacing_mm=(1.2, 1.4), mask=mask, method="spectral")


# ----------------------------------------------------------------------------- round trips

# thesis Plexiglas wave, OrX: A = 0.5 mm, λ = 20 mm, h_p = 20 mm, n = 1.49, L = 1600 mm
X_WAVE = np.arange(-50.0, 50.0, 1.0) + 0.5  # ≈ PIV spacing (18 px × 0.0532 mm/px ≈ 0.96 mm)
Y_WAVE = np.arange(-6.0, 6.0, 1.0) + 0.5


@pytest.mark.parametrize(
    ("sample_position", "orientation"),
    [("midpoint", "OrX"), ("reference", "OrX"), ("midpoint", "OrY")],
)
def test_round_trip_exact_cosine(sample_position: str, orientation: str) -> None:
    """Exact 3-D trace → fsss_height, with and without the finite-amplitude correction.

    Measured (midpoint vectors): linear FS-SS amplitude +0.73 %, wavelength
    +1.22 %, RMS 0.042 mm (perspective scale 1/(1 − h_p/L) ≈ +1.27 % plus
    about −0.5 % from the finite amplitude); corrected −0.017 %, 0.000 %,
    RMS 6e-5 mm.  Reference-position vectors: −0.28 %, +1.19 % → −0.019 %.
    """
    hf = cosine_x(20.0, 0.5, 20.0)
    xs, ys = X_WAVE, Y_WAVE
    if orientation == "OrY":  # same wave along y: swap the roles of x and y
        hx = hf

        def hf(x, y):
            h, gy, gx = hx(y, x)
            return h, gx, gy

        xs, ys = Y_WAVE, X_WAVE
    pos = cast(SamplePosition, sample_position)
    dx, dy = _forward_displacement(xs, ys, PLEXI, hf, sample_position=pos)
    out = {}
    truths = {}
    for corr in (False, True):
        res = fsss_height(
            dx,
            dy,
            PLEXI,
            spacing_mm=1.0,
            x_mm=xs,
            y_mm=ys,
            finite_amplitude_correction=corr,
            sample_position=pos,
        )
        # the truth at the result's nodes: the sample nodes themselves for the linear
        # method, the interface points their rays cross with the correction
        truth = hf(*np.meshgrid(res.x_mm, res.y_mm))[0]
        out[corr] = (res, score(res.height_mm, truth, res.x_mm, res.y_mm, wave="cosine"))
        truths[corr] = truth
    (r0, m0), (r1, m1) = out[False], out[True]
    # the interface nodes (the sample nodes' field times 1 - h_p/L) span a fraction of a
    # wavelength less than five, where the true mean is not h_p; the default level fits
    # the plane wave and sets its mean, the truth's, to h_p (no footprint given)
    err = out[True][0].height_mm - truths[True]
    rms_shape = float(np.sqrt(np.mean((err - err.mean()) ** 2)))
    print(
        f"\n[{orientation}, {sample_position}] linear: "
        f"amplitude {m0.amplitude_error_rel_pct:+.3f} %, "
        f"wavelength {m0.wavelength_error_rel_pct:+.3f} %, RMS {m0.rms_error_mm:.2e} mm; "
        f"corrected: {m1.amplitude_error_rel_pct:+.4f} %, "
        f"{m1.wavelength_error_rel_pct:+.4f} %, RMS {m1.rms_error_mm:.2e} mm "
        f"({r1.n_iterations} iterations)"
    )
    assert m1.main_profile == ("meanY0" if orientation == "OrX" else "meanX0")
    assert m1.correlation_sign == 1
    # linear theory: the errors the correction removes are real
    assert abs(_num(m0.wavelength_error_rel_pct)) > 1.0
    assert m0.rms_error_mm > 0.03
    # corrected: limited by discretisation only
    assert abs(_num(m1.amplitude_error_rel_pct)) < 0.05
    assert abs(_num(m1.wavelength_error_rel_pct)) < 0.01
    assert rms_shape < 3e-4
    # the level: the visible mean is off by the true mean's offset from h_p over the nodes
    # (6 µm here); the periodic level leaves the fitted mean's error, bounded by the
    # discretisation's shape error above
    ok = r1.mask
    assert r1.level.kind == "periodic" and r0.level.kind == "periodic"
    assert abs(truths[True][ok].mean() - PLEXI.mean_height_mm) > 10 * abs(err[ok].mean())
    assert abs(err[ok].mean()) < rms_shape
    assert r1.converged and r1.n_iterations <= 6 and r0.n_iterations == 0
    assert rms_shape < 0.02 * m0.rms_error_mm


def test_round_trip_circular_wave_3d() -> None:
    """Appendix B circular wave (mean 10, A 0.5, λ 20 mm), off-centre: non-separable 3-D."""
    amp, k, hp, xc, yc = 0.5, 2 * np.pi / 20.0, 10.0, 3.0, -2.0

    def hf(x, y):
        r = np.hypot(x - xc, y - yc)
        d = -amp * k * np.sin(k * r) / np.maximum(r, 1e-12)
        return hp + amp * np.cos(k * r), d * (x - xc), d * (y - yc)

    geom = FSSSGeometry(mean_height_mm=hp, index_liquid=1.49)
    x = np.linspace(-40, 40, 51)
    y = np.linspace(-40, 40, 51)[:-1] + 0.8
    dx, dy = _forward_displacement(x, y, geom, hf)
    res = fsss_height(dx, dy, geom, spacing_mm=(1.6, 1.6), x_mm=x, y_mm=y)
    truth = hf(*np.meshgrid(res.x_mm, res.y_mm))[0]
    m = score(res.height_mm, truth, res.x_mm, res.y_mm, wave="circular")
    assert m.circular_rec is not None
    assert abs(_num(m.amplitude_error_rel_pct)) < 0.1
    assert abs(_num(m.wavelength_error_rel_pct)) < 0.05
    assert math.hypot(m.circular_rec.center_x_mm - xc, m.circular_rec.center_y_mm - yc) < 0.01
    err = res.height_mm - truth
    assert np.sqrt(np.mean((err - err.mean()) ** 2)) < 1.5e-3
    plain = fsss_height(
        dx, dy, geom, spacing_mm=1.6, x_mm=x, y_mm=y, finite_amplitude_correction=False
    )
    e0 = plain.height_mm - hf(*np.meshgrid(x, y))[0]
    assert np.sqrt(np.mean((e0 - e0.mean()) ** 2)) > 10 * np.sqrt(np.mean((err - err.mean()) ** 2))


def test_round_trip_water_tank_layers() -> None:
    """Layers below (air gap + glass) in the exact inversion; mask with a hole."""
    hf = cosine_x(5.3, 0.1, 15.0)
    x = np.arange(-30.0, 30.0, 0.75) + 0.375
    y = np.arange(-4.0, 4.0, 0.75)
    dx, dy = _forward_displacement(x, y, TANK, hf)
    mask = np.ones(dx.shape, dtype=bool)
    mask[4:7, 30:36] = False
    res = fsss_height(dx, dy, TANK, spacing_mm=0.75, x_mm=x, y_mm=y, mask=mask)
    assert np.isnan(res.height_mm[~mask]).all()
    truth = hf(*np.meshgrid(res.x_mm, res.y_mm))[0]
    m = score(res.height_mm, truth, res.x_mm, res.y_mm, wave="cosine")
    assert abs(_num(m.amplitude_error_rel_pct)) < 0.1
    assert abs(_num(m.wavelength_error_rel_pct)) < 0.05
    assert m.n_nan_rec == int((~mask).sum())


def test_round_trip_close_camera_deep_tank() -> None:
    """A camera at 0.8 m over a 112 mm stack (air 57 mm, acrylic 12 mm, water 43 mm) and a
    circular ripple of 9.4 mm, 0.02 mm, on the 1.25 mm grid of 4 px vectors at 0.314 mm/px.

    The camera sees the interface 14 % smaller than the pattern plane (1 - 112/800): the
    corrected nodes must be the interface points the sample nodes' rays cross, or the
    outer 14 % of the nodes are seen from off the field and their extrapolated slopes
    spoil the level and the edges (+10.8 % amplitude, 8e-3 mm RMS without the scaling).
    What is left is the integration rule's fourth-order error at kappa * step = 0.72:
    -0.26 % in amplitude, -0.01 % at half the step.
    """
    amp, wavelength, hp = 0.02, 9.4, 43.0
    k = 2 * np.pi / wavelength
    geom = FSSSGeometry(mean_height_mm=hp, index_liquid=1.33, camera_distance_mm=800.0,
                        layers_below=(Layer(57.0, 1.0), Layer(12.0, 1.49)))

    def hf(x, y):
        r = np.hypot(x, y)
        d = -amp * k * np.sin(k * r) / np.maximum(r, 1e-12)
        return hp + amp * np.cos(k * r), d * x, d * y

    step = 1.25
    x = (np.arange(64) - 31.5) * step
    dx, dy = _forward_displacement(x, x, geom, hf)
    res = fsss_height(dx, dy, geom, spacing_mm=step, x_mm=x, y_mm=x)
    assert np.allclose(res.x_mm, x * (1 - 112.0 / 800.0))
    assert res.n_outside == 0 and res.mask.all()
    truth = hf(*np.meshgrid(res.x_mm, res.y_mm))[0]
    m = score(res.height_mm, truth, res.x_mm, res.y_mm, wave="circular")
    assert abs(_num(m.amplitude_error_rel_pct)) < 0.5
    assert abs(_num(m.wavelength_error_rel_pct)) < 0.05
    err = res.height_mm - truth
    assert np.sqrt(np.mean((err - err.mean()) ** 2)) < 0.01 * amp


def test_rows_stored_top_down() -> None:
    """y_mm decreasing (image rows) with a negative row step: same surface, flipped."""
    hf = cosine_x(20.0, 0.5, 20.0)
    x = np.arange(-20.0, 20.0, 1.0) + 0.5
    y = np.arange(-4.0, 4.0, 1.0) + 0.5
    dx, dy = _forward_displacement(x, y, PLEXI, hf)
    up = fsss_height(dx, dy, PLEXI, spacing_mm=1.0, x_mm=x, y_mm=y)
    down = fsss_height(dx[::-1], dy[::-1], PLEXI, spacing_mm=(-1.0, 1.0), x_mm=x, y_mm=y[::-1])
    assert np.max(np.abs(down.height_mm[::-1] - up.height_mm)) < 1e-9
    with pytest.raises(ValueError, match="y_mm"):
        fsss_height(dx, dy, PLEXI, spacing_mm=1.0, x_mm=x, y_mm=y[::-1])


def test_subtract_mean_and_linear_gradient() -> None:
    """Linear relation on an exact small wave; a uniform offset (tilted camera) is removed."""
    hf = cosine_x(20.0, 0.01, 20.0)
    x = np.arange(-20.0, 20.0, 1.0) + 0.5
    y = np.arange(-3.0, 3.0, 1.0) + 0.5
    dx, dy = _forward_displacement(x, y, PLEXI, hf, sample_position="measurement")
    gx, gy = gradient_from_displacement(dx + 0.3, dy - 0.2, PLEXI, subtract_mean=True)
    xx, yy = np.meshgrid(x, y)
    # nodes as P0: slope at the crossing point x (1 − h/L)
    exact = hf(xx * (1 - 20.0 / 1600.0), yy)[1]
    assert np.max(np.abs(gx - exact)) < 2e-3 * np.max(np.abs(exact))
    # off-axis rays see the height itself (δr_y ≈ α η y/L): second order, tiny
    assert np.max(np.abs(gy)) < 1e-3 * np.max(np.abs(exact))


def test_fsss_bad_inputs() -> None:
    d = np.zeros((8, 9))
    with pytest.raises(ValueError, match="shapes"):
        fsss_height(d, d[:, :-1], PLEXI, spacing_mm=1.0)
    with pytest.raises(ValueError, match="x_mm"):
        fsss_height(d, d, PLEXI, spacing_mm=1.0, x_mm=np.arange(9) ** 1.5)
    with pytest.raises(ValueError, match="sample_position"):
        fsss_height(d, d, PLEXI, spacing_mm=1.0, sample_position="centre")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="spacing_mm"):
        fsss_height(d, d, PLEXI, spacing_mm=(0.0, 1.0))
    with pytest.raises(ValueError, match="no valid"):
        fsss_height(d * np.nan, d, PLEXI, spacing_mm=1.0)
    flat = fsss_height(d, d, PLEXI, spacing_mm=1.0)
    assert np.allclose(flat.height_mm, 20.0) and flat.converged


def test_correction_masks_nodes_seen_from_off_the_field() -> None:
    """The corrected nodes are the sample nodes scaled by 1 - (T + h_p)/L about the axis:
    the interface points their rays cross at rest. The node x is seen by the camera ray
    of p = x L / (L - T - h) and its vector sits at r = p - c dr: where r lands more than
    half a step beyond the outermost vectors the slope would come from the splines'
    extrapolation, and the node is masked.

    The thesis Plexiglas wave (18 mm) on a 1 mm grid out to |x| = 49.5 mm at L = 1600 mm,
    vectors at the reference position (c = 1): the scaled nodes' rays come back to the
    sample nodes to within the wave's own depth change (0.5 mm x 49.5/1600), and c dr
    (1.1 mm at the outer columns, where the wave is steepest) moves r by more than half a
    step on the side where dr points outward.
    """
    hf = cosine_x(20.0, 0.5, 18.0)  # steepest (dr of 1.1 mm) at the outer columns
    xs, ys = X_WAVE, Y_WAVE
    dx, dy = _forward_displacement(xs, ys, PLEXI, hf, sample_position="reference")
    res = fsss_height(dx, dy, PLEXI, spacing_mm=1.0, x_mm=xs, y_mm=ys,
                      sample_position="reference")
    scale = 1.0 - (PLEXI.stack_thickness_mm + PLEXI.mean_height_mm) / PLEXI.camera_distance_mm
    assert np.allclose(res.x_mm, xs * scale) and np.allclose(res.y_mm, ys * scale)
    lost = ~res.mask
    assert res.grid_plane == "interface" and res.n_outside == int(lost.sum()) > 0
    assert np.isnan(res.height_mm[lost]).all() and np.isfinite(res.height_mm[~lost]).all()
    # the masked nodes are the ones whose sample position is off the field, found here
    # from the exact surface: p of the interface point, then r + dr(r) = p with the
    # exact reference-position displacement at r (fixed point)
    y0 = res.y_mm[len(ys) // 2]
    x = res.x_mm.copy()
    z = PLEXI.stack_thickness_mm + hf(x, np.full_like(x, y0))[0]
    p = x * PLEXI.camera_distance_mm / (PLEXI.camera_distance_mm - z)
    r = p.copy()
    for _ in range(30):
        r = p - _forward_displacement(r, np.array([ys[len(ys) // 2]]), PLEXI, hf,
                                      sample_position="reference")[0][0]
    cell = (r - xs[0]) / 1.0  # fractional node index
    decided = np.abs(np.abs(cell - (len(xs) - 1) / 2) - len(xs) / 2) > 1e-3
    off = (np.rint(cell) < 0) | (np.rint(cell) > len(xs) - 1)
    row = lost[len(ys) // 2]
    assert off.any() and (row[decided] == off[decided]).all()
    assert not lost[:, 2:-2].any()  # only next to the outer columns here
    # the linear method's nodes are on the pattern plane, and nothing is masked
    plain = fsss_height(dx, dy, PLEXI, spacing_mm=1.0, x_mm=xs, y_mm=ys,
                        finite_amplitude_correction=False, sample_position="reference")
    assert plain.grid_plane == "pattern" and plain.n_outside == 0 and plain.mask.all()
    assert np.array_equal(plain.x_mm, xs)
    # a hole in the field: the nodes seen through it are masked too
    hole = np.ones(dx.shape, dtype=bool)
    hole[:, 50:53] = False
    holed = fsss_height(dx, dy, PLEXI, spacing_mm=1.0, x_mm=xs, y_mm=ys, mask=hole,
                        sample_position="reference")
    assert holed.n_outside >= res.n_outside
    assert not holed.mask[:, 50:53].any()
