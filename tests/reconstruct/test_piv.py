"""PIV displacement engine against analytic ground truth.

Images are exact renders of Gaussian dots (:mod:`fslab.benchmarks.synthetic`; e⁻² diameter
4 sigma = 3.6 px, ~0.06 dots/px², no noise) with a known displacement in the
midpoint convention, so the truth at a grid point is the imposed field there.

Where the tolerances come from
------------------------------
* Deformation PIV on clean, well-resolved (2-4 px) particle images reaches a
  random error of 0.01-0.02 px and a peak-locking bias below 0.01 px with the
  3-point Gaussian fit (Raffel et al. 2018, *Particle Image Velocimetry*, 3rd
  ed., ch. 6.3-6.4; Westerweel 1997, Meas. Sci. Technol. 8, 1379).  The issue
  asks for <= 0.02 px RMS on smooth fields; that is the bar used.  Measured
  here: RMS <= 0.012 px and |bias| <= 0.008 px over shifts 0..1 px.
* Without deformation a top-hat window of width w averages a wave of
  wavelength L, so the measured amplitude is ``sinc(pi w / L)`` times the true
  one (4.2 % low for w = 32, L = 200 px): an analytic lower bound on the error.
* A single pass cannot find a displacement beyond half the window (the
  correlation plane is periodic over the window); the quarter-window rule
  (Keane & Adrian 1990) is the practical limit.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view
from scipy import ndimage

from fslab.benchmarks import synthetic as syn
from fslab.reconstruct._correlation import _linear_five, correlate_windows
from fslab.reconstruct._deform import GridInterpolant, binomial_smooth
from fslab.reconstruct._validation import (
    directional_estimates,
    fill_nan,
    iterative_median_test,
    normalized_median_test,
    replace_outliers,
)
from fslab.reconstruct.piv import PIVQualityError, PIVResult, PIVSettings, piv, piv_grid


def _rms(a: np.ndarray) -> float:
    a = np.asarray(a)
    return float(np.sqrt(np.mean(a[np.isfinite(a)] ** 2)))


Field = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def _errors(res: PIVResult, field: Field) -> tuple[np.ndarray, np.ndarray]:
    xg, yg = res.grid_px
    ut, vt = field(xg, yg)
    return res.u_px - ut, res.v_px - vt


# --------------------------------------------------------------------------- helper


def test_synthetic_dots_are_exact(rng: np.random.Generator) -> None:
    """The helper's dots sit where they are asked to (intensity centroid)."""
    xy = np.array([[20.3, 11.7], [40.55, 30.05]])
    img = syn.render_dots((48, 64), xy, sigma_px=0.9)
    for x0, y0 in xy:
        ys, xs = np.mgrid[int(y0) - 6 : int(y0) + 7, int(x0) - 6 : int(x0) + 7]
        w = img[ys, xs]
        assert abs((w * xs).sum() / w.sum() - x0) < 1e-6
        assert abs((w * ys).sum() / w.sum() - y0) < 1e-6
    # Midpoint convention: A and B are the same dots moved by -d/2 and +d/2.
    a, b = syn.make_pair((64, 64), syn.uniform(0.0, 0.0), rng=rng)
    np.testing.assert_allclose(a, b)


# --------------------------------------------------------------------------- conventions


def test_sign_and_axis_convention(rng: np.random.Generator) -> None:
    """u is along columns (x), v along rows (y); positive = toward larger index."""
    a, b = syn.make_pair((128, 160), syn.uniform(1.5, -2.25), rng=rng)
    res = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2))
    assert abs(np.median(res.u_px) - 1.5) < 0.02
    assert abs(np.median(res.v_px) + 2.25) < 0.02
    # Integer shift by np.roll: B(y, x) = A(y - 1, x - 3).
    c = rng.random((96, 128))
    res = piv(c, np.roll(c, (1, 3), axis=(0, 1)), settings=PIVSettings(window_px=(24, 24)))
    # White-noise pixels are not band-limited, so the B-spline deformation by
    # 1.5 px per image is only good to a few 0.001 px here.
    inner = (slice(1, -1), slice(1, -1))
    np.testing.assert_allclose(res.u_px[inner], 3.0, atol=0.01)
    np.testing.assert_allclose(res.v_px[inner], 1.0, atol=0.01)


def test_grid_coordinates_and_rectangular_layout() -> None:
    """Window (height, width) = (rows, cols); centres at top + (h-1)/2, px."""
    x, y = piv_grid((130, 200), window_px=(24, 40), overlap=0.5)
    assert np.allclose(np.diff(x), 20) and np.allclose(np.diff(y), 12)
    assert x.size == (200 - 40) // 20 + 1 and y.size == (130 - 24) // 12 + 1
    # Grid centred: left margin (x[0] - 19.5) and right margin equal within 1 px.
    left = x[0] - 19.5
    right = 199 - (x[-1] + 19.5)
    assert abs(left - right) <= 1 and left == int(left)
    assert y[0] - 11.5 == int(y[0] - 11.5)


def test_result_is_read_only(rng: np.random.Generator) -> None:
    a, b = syn.make_pair((96, 96), syn.uniform(0.4, 0.2), rng=rng)
    res = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=1, max_refine=0))
    with pytest.raises(ValueError, match="read-only"):
        res.u_px[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.u_px = res.v_px  # type: ignore[misc]
    assert res.shape == res.u_px.shape == res.valid.shape == res.peak_ratio.shape


# --------------------------------------------------------------------------- accuracy


def test_subpixel_shifts_with_deformation_flat_peak_locking(rng: np.random.Generator) -> None:
    """Uniform shifts 0..1 px: RMS < 0.02 px and a flat peak-locking curve."""
    shifts = np.round(np.arange(0.0, 1.01, 0.1), 2)
    settings = PIVSettings(window_px=(32, 32), n_passes=1, max_refine=4)
    bias, rms = [], []
    for s in shifts:
        a, b = syn.make_pair((128, 192), syn.uniform(s, 0.5 * s), rng=rng)
        res = piv(a, b, settings=settings)
        eu, ev = res.u_px - s, res.v_px - 0.5 * s
        bias.append(float(np.mean(eu)))
        rms.append(_rms(np.hypot(eu, ev)))
    bias_a = np.array(bias)
    # Issue target 0.02 px RMS; measured max 0.012 px.
    assert max(rms) < 0.02, rms
    # Peak locking: with deformation + gauss3 the error vs fractional shift is
    # flat to 0.01 px (measured max |bias| 0.007 px, from the cubic B-spline's
    # interpolation error at +-d/2; it vanishes at 0 and 1 px).
    assert np.max(np.abs(bias_a)) < 0.012, bias_a
    assert abs(bias_a[0]) < 1e-3 and abs(bias_a[-1]) < 3e-3


def test_subpixel_estimators_peak_locking() -> None:
    """gauss3 is unbiased on Gaussian-like peaks; parabolic and centroid lock.

    Correlation of exact shifts (no deformation), zero-padded mode so the
    in-plane-loss bias is divided out and only the estimator's bias remains.
    """
    frac = np.arange(0.1, 0.95, 0.1)
    amp = {}
    for method in ("gauss3", "parabolic", "centroid"):
        bias = []
        for i, d in enumerate(frac):
            a, b = syn.make_pair((256, 256), syn.uniform(d, 0.0),
                                 rng=np.random.default_rng(100 + i))
            wa = sliding_window_view(a, (32, 32))[::16, ::16].reshape(-1, 32, 32)
            wb = sliding_window_view(b, (32, 32))[::16, ::16].reshape(-1, 32, 32)
            r = correlate_windows(wa, wb, mode="linear", subpixel=method)
            bias.append(np.mean(r.dx_px) - d)
        amp[method] = float(np.sqrt(np.mean(np.square(bias))))
    # Measured RMS bias: gauss3 ~0.005, parabolic ~0.02, centroid ~0.17 px.
    assert amp["gauss3"] < 0.01, amp
    assert amp["parabolic"] > 2 * amp["gauss3"], amp
    assert amp["centroid"] > 0.1, amp


def test_large_integer_shift_needs_multipass(rng: np.random.Generator) -> None:
    """A 20 px shift (> half the 32 px final window) needs coarse-to-fine passes."""
    a, b = syn.make_pair((256, 256), syn.uniform(20.0, -12.0), rng=rng)
    single = PIVSettings(window_px=(32, 32), n_passes=1, max_refine=0)
    with pytest.raises(PIVQualityError, match="does not correlate"):
        piv(a, b, settings=single)
    bad = piv(a, b, settings=dataclasses.replace(single, quality_check="off"))
    assert np.median(np.abs(bad.u_px - 20.0)) > 5.0
    multi = PIVSettings(window_px=(32, 32), n_passes=3, initial_window_px=(128, 128))
    res = piv(a, b, settings=multi)
    assert res.pass_windows_px[:3] == ((128, 128), (64, 64), (32, 32))
    assert np.max(np.abs(res.u_px - 20.0)) < 0.02
    assert np.max(np.abs(res.v_px + 12.0)) < 0.02
    assert res.valid.all()


def test_smooth_field_needs_deformation(rng: np.random.Generator) -> None:
    """u = 3 sin(2 pi x / 200): < 0.05 px RMS only with window deformation."""
    field = syn.sinusoid_u(3.0, 200.0)
    a, b = syn.make_pair((256, 256), field, rng=rng)
    deformed = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2))
    eu, ev = _errors(deformed, field)
    rms_def = _rms(np.hypot(eu, ev))
    assert rms_def < 0.03, rms_def  # measured ~0.014 px
    assert abs(np.mean(eu)) < 0.005
    # Amplitude from a least-squares sinusoid fit of the measured u: within 0.5 %.
    xg, _ = deformed.grid_px
    k = 2 * np.pi / 200.0
    basis = np.column_stack([np.sin(k * xg.ravel()), np.cos(k * xg.ravel())])
    coef, *_ = np.linalg.lstsq(basis, deformed.u_px.ravel(), rcond=None)
    assert abs(np.hypot(*coef) - 3.0) < 0.015

    single = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=1, max_refine=0))
    rms_single = _rms(np.hypot(*_errors(single, field)))
    # Analytic: a 32 px top-hat loses 1 - sinc(32/200) = 4.2 % of the amplitude,
    # an RMS error of 3 * 0.042 / sqrt(2) = 0.089 px before any other error.
    assert rms_single > 0.06, rms_single
    offset = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2,
                                            deformation="offset"))
    rms_offset = _rms(np.hypot(*_errors(offset, field)))
    assert rms_single > 3 * rms_def and rms_offset > 3 * rms_def, (rms_offset, rms_def)


def test_rectangular_windows(rng: np.random.Generator) -> None:
    """(height, width) = (24, 40) windows; u varies along x, v along y."""
    k = 2 * np.pi / 256.0

    def field(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return 2.0 * np.sin(k * x), 1.5 * np.cos(k * 1.3 * y)

    a, b = syn.make_pair((160, 256), field, rng=rng)
    settings = PIVSettings(window_px=(24, 40), n_passes=2)
    res = piv(a, b, settings=settings)
    x, y = piv_grid(a.shape, window_px=(24, 40), overlap=0.5)
    np.testing.assert_array_equal(res.x_px, x)
    np.testing.assert_array_equal(res.y_px, y)
    assert res.u_px.shape == (y.size, x.size)
    assert res.pass_windows_px[0] == (48, 80)
    eu, ev = _errors(res, field)
    assert _rms(eu) < 0.02 and _rms(ev) < 0.02, (_rms(eu), _rms(ev))


def test_chunking_does_not_change_the_result(rng: np.random.Generator) -> None:
    a, b = syn.make_pair((128, 160), syn.sinusoid_u(2.0, 128.0), rng=rng)
    base = PIVSettings(window_px=(32, 32), n_passes=2, max_refine=1)
    r1 = piv(a, b, settings=base)
    r2 = piv(a, b, settings=dataclasses.replace(base, chunk_windows=7))
    np.testing.assert_allclose(r1.u_px, r2.u_px, atol=1e-6)
    np.testing.assert_allclose(r1.v_px, r2.v_px, atol=1e-6)


def test_refinement_converges(rng: np.random.Generator) -> None:
    a, b = syn.make_pair((128, 128), syn.sinusoid_u(3.0, 160.0), rng=rng)
    s = PIVSettings(window_px=(32, 32), n_passes=3, max_refine=6, convergence_px=0.01)
    res = piv(a, b, settings=s)
    hist = res.rms_change_px
    assert res.pass_windows_px[:3] == ((64, 64), (45, 45), (32, 32))
    assert len(res.pass_windows_px) == 3 + len(hist)
    assert hist[-1] < 0.01 or len(hist) == 6
    assert hist[-1] < hist[0]


# --------------------------------------------------------------------------- validation


def _smooth_grid(
    ny: int = 20, nx: int = 30, *, amplitude: float = 4.0, steps: float = 12.0
) -> tuple[np.ndarray, np.ndarray]:
    """A 1-D wave of ``steps`` grid points per wavelength, plus a gentle v gradient."""
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    return amplitude * np.sin(2 * np.pi * xx / steps), 1.0 + 0.05 * yy


def test_normalized_median_flags_injected_outliers(rng: np.random.Generator) -> None:
    # Crest curvature 3 (1 - cos 22.5°) = 0.23 px between neighbours: the plain
    # 3 x 3 test flags every crest, the curvature check must clear them.
    u, v = _smooth_grid(amplitude=3.0, steps=16.0)
    u = u + rng.normal(0, 0.02, u.shape)
    uo, vo = u.copy(), v.copy()
    spots = [(5, 5), (0, 0), (19, 29), (0, 14), (10, 2), (12, 20), (12, 21), (13, 20),
             (13, 21)]  # isolated, corners, edge, and a 2 x 2 cluster
    for i, (r, c) in enumerate(spots):
        uo[r, c] += (2.0 + i % 3) * (-1) ** i
        vo[r, c] -= 1.5
    flagged = iterative_median_test(uo, vo, threshold=2.0, eps_px=0.1)
    expect = np.zeros(u.shape, dtype=bool)
    for r, c in spots:
        expect[r, c] = True
    np.testing.assert_array_equal(flagged, expect)
    # Replacement from the neighbours restores the smooth field.
    ur, vr, rep = replace_outliers(uo, vo, flagged)
    np.testing.assert_array_equal(rep, expect)
    # Cubic line estimates: a few % of the 3 px amplitude at 16 steps/wavelength.
    assert np.max(np.abs(ur - u)[expect]) < 0.4
    assert np.max(np.abs(vr - v)[expect]) < 0.05


def test_median_test_keeps_clean_wave_crests() -> None:
    """Smooth 1-D wave: no false positives at the crests or the grid edges."""
    u, v = _smooth_grid()  # 4 px, 12 steps per wavelength: 0.54 px crest curvature
    assert not normalized_median_test(u, v).any()
    # The plain 3 x 3 test (the published one) flags the crests of this wave.
    assert normalized_median_test(u, v, curvature_check=False).any()
    # Odd reflection at the edges: a linear gradient is never flagged.
    yy, xx = np.mgrid[0:8, 0:9].astype(float)
    assert not normalized_median_test(3.0 * xx, -2.0 * yy, curvature_check=False).any()


def test_nan_entries_are_ignored() -> None:
    u, v = _smooth_grid()
    u[4:8, 10:15] = np.nan
    v[4:8, 10:15] = np.nan
    assert not normalized_median_test(u, v).any()
    filled = fill_nan(u)
    assert np.isfinite(filled).all()
    np.testing.assert_array_equal(filled[np.isfinite(u)], u[np.isfinite(u)])
    cub, lin, one = directional_estimates(u)
    assert cub.shape == lin.shape == one.shape == (*u.shape, 4)


def test_piv_replaces_a_corrupted_region(rng: np.random.Generator) -> None:
    """Windows that see unrelated dots in B are found and replaced."""
    field = syn.sinusoid_u(2.0, 256.0)
    a, b = syn.make_pair((192, 256), field, rng=rng)
    other, _ = syn.make_pair((192, 256), field, rng=np.random.default_rng(99))
    b[80:128, 100:148] = other[80:128, 100:148]
    res = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2))
    # Windows lying entirely inside the corrupted block.
    inside = ((res.y_px[:, None] - 15.5 >= 80) & (res.y_px[:, None] + 16.5 <= 128)
              & (res.x_px[None, :] - 15.5 >= 100) & (res.x_px[None, :] + 16.5 <= 148))
    assert inside.sum() >= 2
    assert res.replaced[inside].all() and not res.valid[inside].any()
    eu, ev = _errors(res, field)
    # Replaced from neighbours that are themselves half-corrupted windows
    # (errors up to ~0.45 px there), against outliers of several px.
    assert np.max(np.hypot(eu, ev)[inside]) < 0.75
    far = np.ones(res.shape, dtype=bool)
    far[2:9, 4:11] = False
    assert _rms(np.hypot(eu, ev)[far]) < 0.02
    # Without replacement the outliers are NaN, not silently kept.
    raw = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2,
                                         replace_outliers=False))
    assert np.isnan(raw.u_px[~raw.valid]).all() and not raw.replaced.any()


def test_mask_excludes_patternless_region(rng: np.random.Generator) -> None:
    field = syn.sinusoid_u(2.0, 256.0)
    a, b = syn.make_pair((192, 256), field, rng=rng)
    mask = np.ones(a.shape, dtype=bool)
    mask[:, 96:160] = False
    a[~mask] = 0.0
    b[~mask] = 0.0
    res = piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=2), mask=mask)
    # Windows with < 50 % valid pixels give no vector and are not "replaced";
    # windows right at 50 % may go either way after deformation.
    lo = np.clip(res.x_px - 15.5, 0, None)
    frac = np.array([mask[0, int(x0) : int(x0) + 32].mean() for x0 in lo])
    masked_cols, good = frac < 0.4, frac > 0.6
    assert masked_cols.sum() >= 3 and good.sum() >= 9
    assert np.isnan(res.u_px[:, masked_cols]).all()
    assert not res.valid[:, masked_cols].any() and not res.replaced.any()
    assert np.isfinite(res.u_px[:, good]).all() and res.valid[:, good].all()
    eu, ev = _errors(res, field)
    assert _rms(np.hypot(eu, ev)[:, good]) < 0.03
    assert np.max(np.hypot(eu, ev)[:, good]) < 0.12  # rim columns next to the mask


# --------------------------------------------------------------------------- clear errors


def test_bad_images_raise_clear_errors(rng: np.random.Generator) -> None:
    a = rng.random((64, 64))
    cases = [
        ((a, a[:, :60]), "different shapes"),
        ((a[None], a[None]), "2-D"),
        ((a, np.where(a > 0.99, np.nan, a)), "NaN/inf"),
        ((a, np.where(a > 0.99, np.inf, a)), "NaN/inf"),
        ((a, np.full_like(a, 7.0)), "blank"),
        ((a.astype(bool), a.astype(bool)), "numeric"),
    ]
    for (ia, ib), msg in cases:
        with pytest.raises(ValueError, match=msg) as err:
            piv(ia, ib, settings=PIVSettings(window_px=(16, 16)))
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="larger than the image"):
        piv(a, a, settings=PIVSettings(window_px=(32, 80)))
    with pytest.raises(ValueError, match="mask"):
        piv(a, a, mask=np.ones((64, 63), dtype=bool))
    with pytest.raises(ValueError, match="boolean"):
        piv(a, a, mask=np.ones((64, 64)))
    with pytest.raises(ValueError, match="all False"):
        piv(a, a, mask=np.zeros((64, 64), dtype=bool))
    with pytest.raises(TypeError, match="PIVSettings"):
        piv(a, a, settings={"window_px": (16, 16)})  # type: ignore[arg-type]


def test_uncorrelated_pair_is_detected(rng: np.random.Generator) -> None:
    a, _ = syn.make_pair((128, 128), syn.uniform(0, 0), rng=rng)
    b, _ = syn.make_pair((128, 128), syn.uniform(0, 0), rng=rng)
    with pytest.raises(PIVQualityError, match="median peak ratio") as err:
        piv(a, b)
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)
    with pytest.warns(RuntimeWarning, match="does not correlate"):
        res = piv(a, b, settings=PIVSettings(quality_check="warn"))
    assert np.nanmedian(res.peak_ratio) < 1.5
    # A correlated pair passes the same check with a wide margin.
    c, d = syn.make_pair((128, 128), syn.uniform(0.3, 0.1), rng=rng)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        good = piv(c, d)
    assert np.median(good.peak_ratio) > 3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"window_px": (3, 32)}, "window_px"),
        ({"window_px": 32}, "window_px"),
        ({"window_px": (32.0, 32)}, "window_px"),
        ({"overlap": 1.0}, "overlap"),
        ({"overlap": -0.1}, "overlap"),
        ({"n_passes": 0}, "n_passes"),
        ({"max_refine": -1}, "max_refine"),
        ({"convergence_px": 0.0}, "convergence_px"),
        ({"subpixel": "gauss"}, "subpixel"),
        ({"correlation": "fft"}, "correlation"),
        ({"interpolation_order": 2}, "interpolation_order"),
        ({"median_threshold": 0}, "median_threshold"),
        ({"median_eps_px": float("nan")}, "median_eps_px"),
        ({"min_peak_ratio": 0.5}, "min_peak_ratio"),
        ({"min_valid_fraction": 0.0}, "min_valid_fraction"),
        ({"chunk_windows": 0}, "chunk_windows"),
        ({"initial_window_px": (16, 64)}, "initial_window_px"),
        ({"n_passes": 1, "initial_window_px": (64, 64)}, "initial_window_px"),
        ({"quality_check": "ignore"}, "quality_check"),
        ({"periodic_check": "ignore"}, "periodic_check"),
        ({"replace_outliers": 1}, "replace_outliers"),
    ],
)
def test_settings_are_validated(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=rf"PIVSettings\.{field}=") as err:
        PIVSettings(**kwargs)  # type: ignore[arg-type]
    msg = str(err.value)
    assert f"{field}={kwargs[field]!r} is " in msg  # names the field and the value
    assert "\n" not in msg and ": must be " in msg


def test_settings_are_frozen_and_keyword_only() -> None:
    s = PIVSettings(window_px=[36, 50])  # type: ignore[arg-type]
    assert s.window_px == (36, 50)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.overlap = 0.75  # type: ignore[misc]
    with pytest.raises(TypeError):
        PIVSettings((32, 32))  # type: ignore[call-arg]


# --------------------------------------------------------------------------- building blocks


def test_correlation_integer_shift_and_peak_ratio(rng: np.random.Generator) -> None:
    """Windows cut from a smooth random image, the second moved by (v, u) = (2, -5) px.

    Both modes fit the sub-pixel peak on the linear correlation per overlapping pixel, so
    neither is biased toward zero lag: the median is the shift to 0.01 px.  A single
    window's fit is off by up to ~0.1 px, because its neighbouring lags are averaged over
    overlaps that differ by one row or column of the 24 x 40 px window.  The circular
    plane's fit used to be biased by 0.06-0.09 px toward zero here.
    """
    big = ndimage.gaussian_filter(rng.random((50, 80, 100)), (0, 1.0, 1.0))
    a = big[:, 20:44, 30:70]
    b = big[:, 18:42, 35:75]  # b(x) = a(x - (2, -5))
    for mode in ("circular", "linear"):
        r = correlate_windows(a, b, mode=mode)
        assert abs(np.median(r.dx_px) + 5.0) < 0.01 and abs(np.median(r.dy_px) - 2.0) < 0.01
        np.testing.assert_allclose(r.dx_px, -5.0, atol=0.15)
        np.testing.assert_allclose(r.dy_px, 2.0, atol=0.15)
        assert np.all(r.peak_ratio > 2)
    noise = correlate_windows(a, rng.random(a.shape))
    assert np.median(noise.peak_ratio) < 1.5
    blank = correlate_windows(np.ones((2, 16, 16)), rng.random((2, 16, 16)))
    assert not blank.usable.any() and np.isnan(blank.dx_px).all()


def test_linear_correlation_at_the_peak_matches_its_definition(rng: np.random.Generator) -> None:
    """The sub-pixel fit's five lags: sum of a(x) b(x + s) over the overlap, per pixel."""
    a = rng.random((40, 8, 12)).astype(np.float32)
    b = rng.random((40, 8, 12)).astype(np.float32)
    sy = rng.integers(-4, 5, 40)
    sx = rng.integers(-6, 7, 40)
    sy[:10], sx[:10] = 0, 0  # a group of windows sharing a lag
    got = _linear_five(a, b, sy, sx)
    for k, (ky, kx) in enumerate(((-1, 0), (0, 0), (1, 0), (0, -1), (0, 1))):
        for n in range(40):
            ly, lx = sy[n] + ky, sx[n] + kx
            tot, cnt = 0.0, 0
            for i in range(8):
                for j in range(12):
                    if 0 <= i + ly < 8 and 0 <= j + lx < 12:
                        tot += float(a[n, i, j]) * float(b[n, i + ly, j + lx])
                        cnt += 1
            assert got[k][n] == pytest.approx(tot / cnt, rel=1e-5)


def test_predictor_interpolant_is_exact_for_quadratics() -> None:
    """Bicubic spline + 2nd-order edge continuation reproduce a quadratic field."""
    yc = np.arange(15.5, 100, 16.0)
    xc = np.arange(19.5, 150, 20.0)

    def f(y: np.ndarray, x: np.ndarray) -> np.ndarray:
        return 0.3 + 0.02 * x - 0.01 * y + 1e-4 * x**2 - 2e-4 * y**2 + 5e-5 * x * y

    gi = GridInterpolant(yc, xc, f(yc[:, None], xc[None, :]))
    yq = np.arange(0, 112, dtype=float)
    xq = np.arange(0, 160, dtype=float)
    np.testing.assert_allclose(gi(yq, xq), f(yq[:, None], xq[None, :]), atol=1e-9)
    # Smoothing leaves linear fields unchanged (odd reflection at the edges).
    lin = 2.0 * yc[:, None] - 0.5 * xc[None, :]
    np.testing.assert_allclose(binomial_smooth(lin), lin, atol=1e-12)


def test_progress_bar(rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = syn.make_pair((96, 96), syn.uniform(0.5, 0.0), rng=rng)
    piv(a, b, settings=PIVSettings(window_px=(32, 32), n_passes=1, max_refine=1),
        progress=True)
    err = capsys.readouterr().err  # not a terminal: one line for the whole correlation
    assert err.startswith("PIV: ") and err.count("\n") == 1 and "\r" not in err
