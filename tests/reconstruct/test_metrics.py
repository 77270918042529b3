"""Metrics: sinusoid / circular fits, sections, scores, figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fslab.reconstruct.figures import plot_height_and_error, plot_profiles
from fslab.reconstruct.metrics import (
    Metrics,
    ProfileMetrics,
    fit_circular_wave,
    fit_plane_wave,
    fit_sinusoid,
    score,
    sections,
    shape_and_level,
)

X = np.arange(-50.0, 50.0, 1.0) + 0.5
Y = np.arange(-10.0, 10.0, 1.0) + 0.5


def _round_trips(m: Metrics) -> None:
    """The record comes back from its JSON text with every nested fit, field by field."""
    back = Metrics.from_json(json.loads(json.dumps(m.to_json(), allow_nan=False)))
    assert back.to_json() == m.to_json()
    assert [type(p) for p in back.profiles] == [ProfileMetrics] * len(m.profiles)
    for name in ("circular_true", "plane_true"):
        assert type(getattr(back, name)) is type(getattr(m, name))
    if m.profiles:
        assert back.profiles[0].true_fit == m.profiles[0].true_fit  # finite: equal


def wave_x(mean: float, amp: float, lam: float, phase: float = 0.0) -> np.ndarray:
    xx, _ = np.meshgrid(X, Y)
    return mean + amp * np.cos(2 * np.pi * xx / lam + phase)


def test_fit_sinusoid_with_noise(rng: np.random.Generator) -> None:
    s = np.sort(rng.uniform(-50, 50, 400))  # non-uniform samples
    sigma = 0.01
    h = 20.0 + 0.5 * np.cos(2 * np.pi * s / 20.0 + 0.7) + rng.normal(0, sigma, s.size)
    fit = fit_sinusoid(s, h)
    # tolerances ~ 5 standard errors: σ_A ≈ σ √(2/N), σ_λ ≈ σ_A λ² √3 / (π A L)
    assert fit.amplitude_mm == pytest.approx(0.5, abs=5 * sigma * math.sqrt(2 / s.size))
    assert fit.mean_mm == pytest.approx(20.0, abs=5 * sigma / math.sqrt(s.size))
    assert fit.wavelength_mm == pytest.approx(20.0, abs=0.01)
    assert math.remainder(fit.phase_rad - 0.7, 2 * math.pi) == pytest.approx(0.0, abs=0.02)
    assert fit.rms_residual_mm == pytest.approx(sigma, rel=0.15)
    assert fit.n_points == s.size
    model = fit(s)
    assert np.sqrt(np.mean((model - h) ** 2)) == pytest.approx(fit.rms_residual_mm)


def test_fit_sinusoid_guess_order_and_nan(rng: np.random.Generator) -> None:
    s = np.linspace(0, 37, 60)  # less than two periods of λ = 23 mm
    h = 1.0 - 0.3 * np.sin(2 * np.pi * s / 23.0)
    h[[3, 17]] = np.nan
    perm = rng.permutation(s.size)
    fit = fit_sinusoid(s[perm], h[perm], wavelength_guess_mm=25.0)
    assert fit.wavelength_mm == pytest.approx(23.0, rel=1e-8)
    assert fit.amplitude_mm == pytest.approx(0.3, rel=1e-8)
    # −0.3 sin(κs) = 0.3 cos(κs + π/2)
    assert fit.phase_rad == pytest.approx(math.pi / 2, abs=1e-8)
    assert fit.n_points == 58
    with pytest.raises(ValueError, match="at least 5"):
        fit_sinusoid([0, 1, 2, 3], [0, 1, 0, 1])


def test_sections_known_grid() -> None:
    x = np.array([-3.0, -1.0, 0.4, 2.0, 5.0])
    y = np.array([-2.0, -0.2, 1.0, 4.0])
    h = 100.0 * np.arange(4)[:, None] + np.arange(5)[None, :]  # h[i, j] = 100 i + j
    sec = sections(h, x, y)
    assert sec.x0_at_mm == 0.4 and sec.y0_at_mm == -0.2
    np.testing.assert_array_equal(sec.x0_mm, [2, 102, 202, 302])  # column j = 2, along y
    np.testing.assert_array_equal(sec.y0_mm, [100, 101, 102, 103, 104])  # row i = 1, along x
    np.testing.assert_allclose(sec.mean_x0_mm, [2, 102, 202, 302])  # mean over x
    np.testing.assert_allclose(sec.mean_y0_mm, [150, 151, 152, 153, 154])  # mean over y
    h2 = h.astype(float)
    h2[0, 0] = np.nan
    assert sections(h2, x, y).mean_y0_mm[0] == pytest.approx((100 + 200 + 300) / 3)
    with pytest.raises(ValueError, match="x_mm"):
        sections(h, y, x)


def test_score_relative_errors_as_documented() -> None:
    true = wave_x(20.0, 0.5, 20.0)
    rec = wave_x(20.2, 0.55, 20.4, phase=0.1)
    m = score(rec, true, X, Y, wave="cosine")
    assert m.main_profile == "meanY0"
    assert [p.name for p in m.profiles] == ["Y0", "meanY0"]
    assert m.amplitude_true_mm == pytest.approx(0.5, rel=1e-9)
    assert m.amplitude_rec_mm == pytest.approx(0.55, rel=1e-9)
    assert m.amplitude_error_mm == pytest.approx(0.05, rel=1e-7)
    assert m.amplitude_error_rel_pct == pytest.approx(10.0, rel=1e-7)
    assert m.wavelength_error_mm == pytest.approx(0.4, rel=1e-7)
    assert m.wavelength_error_rel_pct == pytest.approx(2.0, rel=1e-7)
    mt, mr = true.mean(), rec.mean()
    assert m.mean_height_error_mm == pytest.approx(mr - mt)
    assert m.mean_height_error_rel_pct == pytest.approx(100 * (mr - mt) / mt)
    err = rec - true
    assert m.rms_error_mm == pytest.approx(np.sqrt(np.mean(err**2)))
    assert m.max_abs_error_mm == pytest.approx(np.abs(err).max())
    assert m.correlation_sign == 1 and 0 < m.correlation < 1
    _round_trips(m)


def test_shape_and_level_split_a_shifted_noisy_map(rng: np.random.Generator) -> None:
    true = wave_x(20.0, 0.5, 20.0)
    noise = rng.normal(0.0, 0.01, true.shape)
    rec = true + 0.03 + noise
    shape, level = shape_and_level(rec, true)
    assert level == pytest.approx(0.03 + noise.mean(), abs=1e-12)
    assert shape == pytest.approx(noise.std(), rel=1e-9)  # the offset is not shape
    # score reports the same split over its scored nodes (a NaN excluded)
    rec[0, 0] = np.nan
    m = score(rec, true, X, Y, wave="cosine")
    sel = np.isfinite(rec)
    assert m.level_error_mm == pytest.approx(np.mean(rec[sel] - true[sel]), abs=1e-12)
    assert m.level_error_mm == pytest.approx(m.mean_height_error_mm, abs=1e-12)
    assert m.level_error_rel_pct == pytest.approx(100 * m.level_error_mm / true[sel].mean())
    assert m.shape_rms_mm == pytest.approx(np.std(rec[sel] - true[sel]), rel=1e-9)
    with pytest.raises(ValueError, match="finite"):
        shape_and_level(np.full_like(rec, np.nan), true)


def test_score_amplitude_reversal() -> None:
    true = wave_x(20.0, 0.5, 20.0)
    rec = 2 * 20.0 - true  # antiphase, same magnitude
    m = score(rec, true, X, Y, wave="cosine")
    assert m.correlation_sign == -1
    assert m.correlation == pytest.approx(-1.0)
    assert m.amplitude_rec_mm == pytest.approx(-0.5, rel=1e-9)
    assert m.amplitude_error_mm == pytest.approx(-1.0, rel=1e-9)
    assert m.amplitude_error_rel_pct == pytest.approx(-200.0, rel=1e-9)
    assert all(p.correlation < 0 for p in m.profiles)


def test_score_ory_nan_and_mask() -> None:
    _, yy = np.meshgrid(X, Y)
    true = 5.0 + 0.2 * np.cos(2 * np.pi * yy / 8.0)  # OrY
    rec = true.copy()
    rec[3, 40] = np.nan
    mask = np.ones(true.shape, dtype=bool)
    mask[:, :10] = False
    m = score(rec, true, X, Y, wave="cosine", mask=mask)
    assert m.main_profile == "meanX0" and m.profiles[0].name == "X0"
    assert m.n_nan_rec == 1 and m.n_valid == mask.sum() - 1
    assert m.rms_error_mm == 0.0
    assert m.wavelength_rec_mm == pytest.approx(8.0, rel=1e-9)
    m0 = score(rec, true, X, Y)
    assert m0.amplitude_true_mm is None and m0.profiles == ()
    flat = score(np.full_like(true, 5.0), np.full_like(true, 5.0), X, Y)
    assert flat.correlation_sign == 0
    assert flat.to_json()["correlation"] is None
    # A flat truth read through its spline carries round-off (~1e-15 of its level); a
    # reconstruction's noise must not correlate with it into a sign, least of all a reversal.
    rng = np.random.default_rng(3)
    noisy_flat = 20.0 * (1.0 + 1e-15 * rng.standard_normal(true.shape))
    rec_noise = 20.0 + 1e-3 * rng.standard_normal(true.shape)
    assert not np.all(noisy_flat == 20.0)
    for sign in (1.0, -1.0):  # correlated either way with the round-off: still no sign
        m = score(20.0 + sign * (noisy_flat - 20.0) * 1e12 + rec_noise, noisy_flat, X, Y)
        assert m.correlation_sign == 0 and m.to_json()["correlation"] is None
        assert m.rms_error_mm > 0.0


def test_fit_circular_wave(rng: np.random.Generator) -> None:
    x = np.linspace(-50, 50, 81)
    y = np.linspace(-45, 45, 71)
    xx, yy = np.meshgrid(x, y)
    r = np.hypot(xx - 4.0, yy + 7.0)
    h = 10.0 + 0.5 * np.cos(2 * np.pi * r / 20.0 + 0.4) + rng.normal(0, 0.01, r.shape)
    fit = fit_circular_wave(x, y, h)
    assert fit.center_x_mm == pytest.approx(4.0, abs=0.02)
    assert fit.center_y_mm == pytest.approx(-7.0, abs=0.02)
    assert fit.amplitude_mm == pytest.approx(0.5, abs=0.002)
    assert fit.wavelength_mm == pytest.approx(20.0, abs=0.01)
    assert fit.mean_mm == pytest.approx(10.0, abs=0.002)
    assert math.remainder(fit.phase_rad - 0.4, 2 * math.pi) == pytest.approx(0, abs=0.02)
    m = score(h, 10.0 + 0.5 * np.cos(2 * np.pi * r / 20.0 + 0.4), x, y, wave="circular")
    assert m.main_profile == "2d"
    _round_trips(m)
    assert m.amplitude_error_rel_pct is not None and abs(m.amplitude_error_rel_pct) < 0.5


def test_fit_plane_wave_oblique_with_noise_and_nan(rng: np.random.Generator) -> None:
    x = np.linspace(-40, 40, 81)
    y = np.linspace(-30, 30, 61)
    xx, yy = np.meshgrid(x, y)
    th = math.radians(120.0)
    phase = 2 * np.pi * (xx * math.cos(th) + yy * math.sin(th)) / 14.0 - 2.5
    sigma = 0.01
    h = 3.0 + 0.4 * np.cos(phase) + rng.normal(0, sigma, xx.shape)
    h[:, :12] = np.nan
    fit = fit_plane_wave(x, y, h)
    n = int(np.isfinite(h).sum())
    assert fit.n_points == n
    # ~5 standard errors of the amplitude, sigma sqrt(2/N); wavelength and angle far tighter
    assert fit.amplitude_mm == pytest.approx(0.4, abs=5 * sigma * math.sqrt(2 / n))
    assert fit.wavelength_mm == pytest.approx(14.0, rel=1e-3)
    assert fit.orientation_deg == pytest.approx(120.0, abs=0.05)
    assert math.remainder(fit.phase_rad + 2.5, 2 * math.pi) == pytest.approx(0.0, abs=0.02)
    assert fit.rms_residual_mm == pytest.approx(sigma, rel=0.15)
    with pytest.raises(ValueError, match="both"):
        fit_plane_wave(x, y, h, wavelength_guess_mm=14.0)


def test_score_oblique_cosine_uses_the_plane_wave_fit() -> None:
    x = np.linspace(-50, 50, 101)
    y = np.linspace(-40, 40, 81)
    xx, yy = np.meshgrid(x, y)
    s45 = (xx + yy) / math.sqrt(2)
    true = 20.0 + 0.5 * np.cos(2 * np.pi * s45 / 20.0)
    rec = 20.0 + 0.515 * np.cos(2 * np.pi * s45 / 20.2)
    m = score(rec, true, x, y, wave="cosine")
    # meanY0 of a 45 deg wave averages about 4 projected wavelengths: almost nothing is left
    assert m.main_profile == "2d"
    assert m.plane_true is not None and m.plane_rec is not None
    assert m.plane_true.orientation_deg == pytest.approx(45.0, abs=1e-6)
    assert m.amplitude_true_mm == pytest.approx(0.5, rel=1e-9)
    assert m.wavelength_error_rel_pct == pytest.approx(1.0, rel=1e-3)
    assert m.amplitude_error_rel_pct == pytest.approx(3.0, rel=1e-3)
    assert len(m.profiles) == 2  # the section and mean profile are still reported
    _round_trips(m)


def test_figures_write_png(tmp_path: Path) -> None:
    true = wave_x(20.0, 0.5, 20.0)
    rec = wave_x(20.05, 0.48, 20.3)
    rec[2, 3] = np.nan
    p1 = plot_profiles(rec, true, X, Y, tmp_path / "fig" / "profiles.png", title="OrX", dpi=70)
    p2 = plot_height_and_error(rec, true, X, Y, tmp_path / "maps.png", title="OrX", dpi=70)
    for p in (p1, p2):
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
