"""Exact analytic trace: caustic and validity masks, Newton intersection accuracy."""

from __future__ import annotations

import numpy as np

from fslab.render.surfaces import surface_from_config
from fslab.render.trace import intersect_height_field, trace_camera
from fslab.sections import StackConfig
from tests.render._scenes import small_scene


def test_intersection_lies_on_surface(rng: np.random.Generator) -> None:
    s = surface_from_config("cosine", mean_height_mm=10.0, amplitude_mm=1.0, wavelength_mm=7.0,
                            orientation_deg=30.0)
    n = 2000
    origins = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n),
                               np.full(n, 400.0)])
    d = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), -np.ones(n)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = intersect_height_field(origins, d, s, (9.0, 11.0))
    np.testing.assert_allclose(p[:, 2], s.height_mm(p[:, 0], p[:, 1]), atol=1e-10)
    # and p is on the ray
    t = (p - origins) / d
    np.testing.assert_allclose(t[:, 0], t[:, 2], rtol=1e-9)


def test_caustics_flagged_under_crests_of_a_steep_wave() -> None:
    """Vertical view: the refracted ray tilts toward the up-slope side by (1 - 1/n) h', so
    X(x) ~ x + h (1 - 1/n) h'(x) and dX/dx < 0 where h (1 - 1/n) A k^2 cos kx > 1: under the
    crests, which act as converging lenses (cos kx > 1/6.2 here)."""
    wave = {"kind": "cosine", "mean_height_mm": 20.0, "amplitude_mm": 1.5, "wavelength_mm": 8.0}
    scene = small_scene(wave, resolution=128)
    cam = scene.cameras.cameras(["vertical"])["vertical"]
    truth = trace_camera(cam, scene.interface, scene.stack)
    caustic = truth["caustic"]
    assert 0.05 < caustic.mean() < 0.9
    k = 2 * np.pi / 8.0
    x_s = truth["surface_mm"][..., 0]
    strength = 20.0 * (1 - 1 / 1.5) * 1.5 * k**2
    assert np.mean(np.cos(k * x_s[caustic]) > 1 / strength - 0.05) > 0.95
    assert not np.any(truth["valid"] & caustic)


def test_gentle_wave_has_no_caustic_and_full_validity() -> None:
    wave = {"kind": "cosine", "mean_height_mm": 20.0, "amplitude_mm": 0.1, "wavelength_mm": 20.0}
    scene = small_scene(wave, resolution=96)
    for cam in scene.cameras.cameras().values():
        truth = trace_camera(cam, scene.interface, scene.stack)
        assert not truth["caustic"].any()
        assert truth["valid"].all()  # 40 mm slab under a 9.6 mm view


def test_outside_footprint_is_masked() -> None:
    scene = small_scene({"kind": "flat", "height_mm": 5.0})
    stack = StackConfig(kind="solid", index=1.5, footprint_mm=(10.0, 40.0))
    cam = scene.cameras.cameras(["vertical"])["vertical"]
    truth = trace_camera(cam, scene.interface, stack)
    x_flat = truth["landing_flat_mm"][..., 0]
    # the 19.2 mm view over a 10 mm wide slab: pixels well outside |x| > 5 mm are invalid
    assert not truth["valid"][np.abs(x_flat) > 5.2].any()
    assert truth["valid"][np.abs(x_flat) < 4.8].all()
    assert np.isnan(truth["landing_mm"][~truth["valid"]]).all()


def test_landing_only_gives_the_same_landing_and_displacement() -> None:
    """The reference's trace keeps two arrays; they are those of the full trace, bit for bit
    (with a moved reference camera, and rays that leave the slab)."""
    wave = {"kind": "cosine", "mean_height_mm": 20.0, "amplitude_mm": 1.5, "wavelength_mm": 8.0}
    scene = small_scene(wave, resolution=64)
    cams = scene.cameras.cameras()
    stack = StackConfig(kind="solid", index=1.5, footprint_mm=(6.0, 40.0))
    for cam, ref in ((cams["left"], None), (cams["left"], cams["right"])):
        full = trace_camera(cam, scene.interface, stack, reference=ref, rows_per_chunk=20)
        part = trace_camera(cam, scene.interface, stack, reference=ref, rows_per_chunk=20,
                            landing_only=True)
        assert set(part) == {"landing_mm", "disp_px"}
        assert (~full["valid"]).any()
        for name, array in part.items():
            assert np.array_equal(array, full[name], equal_nan=True), name


def _every_ray_every_step(origins: np.ndarray, d: np.ndarray, surface: object, a: np.ndarray,
                          b: np.ndarray, *, max_iter: int = 60, tol_mm: float = 1e-11
                          ) -> np.ndarray:
    """The safeguarded Newton iteration on every ray for every step, stopping a ray only
    within tol_mm of the surface."""
    t = 0.5 * (a + b)
    done = np.zeros(len(t), dtype=bool)
    for _ in range(max_iter):
        p = origins + t[:, None] * d
        ft = p[:, 2] - surface.height_mm(p[:, 0], p[:, 1])  # type: ignore[attr-defined]
        done |= np.abs(ft) < tol_mm
        pos = ft > 0
        a, b = np.where(done, a, np.where(pos, t, a)), np.where(done, b, np.where(pos, b, t))
        hx, hy = surface.gradient(p[:, 0], p[:, 1])  # type: ignore[attr-defined]
        with np.errstate(divide="ignore", invalid="ignore"):
            tn = t - ft / (d[:, 2] - hx * d[:, 0] - hy * d[:, 1])
        bad = ~np.isfinite(tn) | (tn <= np.minimum(a, b)) | (tn >= np.maximum(a, b))
        t = np.where(done, t, np.where(bad, 0.5 * (a + b), tn))
    return origins + t[:, None] * d


def test_newton_stops_rays_only_where_further_steps_change_nothing() -> None:
    """Rays beyond the footprint, where a lens drops below its height range there, never
    meet the surface in their bracket: the iteration stops them where max_iter steps would
    leave them, and every other ray where it comes within tol_mm; the points are those of
    the iteration on every ray for every step, bit for bit."""
    lens = surface_from_config("spherical_cap", center_height_mm=7.0, focal_length_mm=300.0,
                               index=1.5)
    v, u = np.mgrid[-100:101:2, -100:101:2].astype(np.float64)
    target = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    origins = np.tile([5.0, -3.0, 1000.0], (len(target), 1))
    d = target - origins
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    z_range = lens.height_range_mm((100.0, 100.0))
    got = intersect_height_field(origins, d, lens, z_range, n_march=1)
    # a one-step march: the bracket of each ray is its whole height range, or the part of
    # it above the surface's height range where it ends below the surface
    t0 = (z_range[1] + 1e-6 - origins[:, 2]) / d[:, 2]
    t1 = (z_range[0] - 1e-6 - origins[:, 2]) / d[:, 2]
    end = t0 + 1.0 * (t1 - t0)
    p = origins + end[:, None] * d
    below = p[:, 2] - lens.height_mm(p[:, 0], p[:, 1]) <= 0
    t0, t1 = np.where(below, t0, end), np.where(below, end, t1)
    beyond = lens.height_mm(got[:, 0], got[:, 1]) < z_range[0]
    assert 0.1 < beyond.mean() < 0.9
    expected = _every_ray_every_step(origins, d, lens, t0, t1)
    assert np.array_equal(got, expected)
