"""Exact correspondence and the midpoint convention."""

from __future__ import annotations

import numpy as np
import pytest

from fslab.reconstruct.correspondence import (
    DisplacementField,
    correspondence,
    displacement_at,
)

H, W = 64, 80
AMP, K = 3.0, 2 * np.pi / 40.0


def _maps() -> tuple[np.ndarray, np.ndarray]:
    """Reference landing = pixel position (0.1 mm/px); measurement sees p - d(p)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    ref = np.stack([0.1 * u, 0.1 * v], axis=-1)
    d_u = AMP * np.sin(K * u)
    meas = np.stack([0.1 * (u - d_u), 0.1 * v], axis=-1)
    return ref, meas


def test_correspondence_inverts_the_reference_map() -> None:
    ref, meas = _maps()
    q = correspondence(ref, meas)
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    inside = (q[..., 0] > 0) & (q[..., 0] < W - 1)
    np.testing.assert_allclose(q[..., 0][inside], (u - AMP * np.sin(K * u))[inside], atol=1e-9)
    np.testing.assert_allclose(q[..., 1][inside], v[inside], atol=1e-9)


@pytest.mark.parametrize("convention", ["midpoint", "measurement", "reference"])
def test_displacement_conventions(convention: str) -> None:
    ref, meas = _maps()
    q = correspondence(ref, meas)
    p_u = np.linspace(10, 70, 25)
    d_true = AMP * np.sin(K * p_u)  # d at measurement position p
    pos = {"measurement": p_u, "midpoint": p_u - d_true / 2, "reference": p_u - d_true}
    got = displacement_at(q, pos[convention], np.full_like(p_u, 30.0), convention=convention)
    # cubic-spline sampling of a 3 px sine of 40 px wavelength: error ~ A (k)^4 / 384 ~ 5e-6 px
    np.testing.assert_allclose(got[:, 0], d_true, atol=1e-4)
    np.testing.assert_allclose(got[:, 1], 0.0, atol=1e-9)
    if convention != "measurement":
        wrong = displacement_at(q, pos[convention], np.full_like(p_u, 30.0),
                                convention="measurement")
        assert np.max(np.abs(wrong[:, 0] - d_true)) > 0.1  # the conventions differ


def test_one_prepared_field_samples_like_fresh_ones_at_every_call() -> None:
    """A DisplacementField sampled many times gives what displacement_at gives each time."""
    ref, meas = _maps()
    q = correspondence(ref, meas)
    field = DisplacementField(q)
    rng = np.random.default_rng(2)
    for convention in ("midpoint", "reference", "measurement", "midpoint"):
        u, v = rng.uniform(5, 75, 40), rng.uniform(5, 59, 40)
        assert np.array_equal(field.at(u, v, convention=convention),
                              displacement_at(q, u, v, convention=convention), equal_nan=True)


def test_rendered_flat_slab_correspondence_matches_projection() -> None:
    """On a rendered camera, correspondence() reproduces the renderer's disp_px."""
    from fslab.render.trace import trace_camera
    from tests.render._scenes import small_scene

    wave = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3, "wavelength_mm": 8.0}
    scene = small_scene(wave, resolution=96)
    cam = scene.cameras.cameras(["right"])["right"]
    t = trace_camera(cam, scene.interface, scene.stack)
    q = correspondence(t["landing_flat_mm"], t["landing_mm"])
    v, u = np.mgrid[0:96, 0:96].astype(np.float64)
    d = np.stack([u, v], axis=-1) - q
    ok = t["valid"] & np.isfinite(d).all(axis=2)
    assert ok.mean() > 0.9
    # the no-interface view of a pinhole is a homography: bilinear inversion error ~1e-4 px
    np.testing.assert_allclose(d[ok], t["disp_px"][ok], atol=1e-3)


@pytest.mark.parametrize("convention", ["midpoint", "measurement", "reference"])
def test_pointwise_displacement_matches_full_field(convention: str) -> None:
    from fslab.reconstruct.correspondence import displacement_between

    ref, meas = _maps()
    q = correspondence(ref, meas)
    u = np.linspace(12, 68, 15)
    v = np.full_like(u, 30.0)
    full = displacement_at(q, u, v, convention=convention)
    point = displacement_between(ref, meas, u, v, convention=convention)
    np.testing.assert_allclose(point, full, atol=1e-4)


def test_pointwise_displacement_is_nan_on_holes_and_exact_away_from_them() -> None:
    """Maps with NaN where rays do not land (a band along one side, filled flat inside the
    splines, and a hole): points there come back NaN, with no error from the flat filled
    maps; points far from them keep their value."""
    from fslab.reconstruct.correspondence import displacement_between

    ref, meas = _maps()
    holed_ref, holed_meas = ref.copy(), meas.copy()
    for m in (holed_ref, holed_meas):
        m[:, 60:] = np.nan
        m[20:30, 20:30] = np.nan
    u, v = np.meshgrid(np.arange(4.0, W - 4, 2.0), np.arange(4.0, H - 4, 2.0))
    whole = displacement_between(ref, meas, u, v)
    holed = displacement_between(holed_ref, holed_meas, u, v)
    off = (u >= 60) | ((u >= 20) & (u < 30) & (v >= 20) & (v < 30))
    assert np.isnan(holed[off]).all()
    # >= 16 px from both (the spline prefilter's reach decays as 0.27^n: 1e-9 there)
    far = (u <= 44) & (np.maximum(np.abs(u - 24.5) - 5, np.abs(v - 24.5) - 5) >= 16)
    assert far.sum() > 50
    np.testing.assert_allclose(holed[far], whole[far], atol=1e-6)
