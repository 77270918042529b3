"""Interfaces that change in time: the dispersion relation, the travelling wave, the ripple."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, special

from fslab.render.scene import scene_from_dict
from fslab.render.surfaces import ExpandingRipple, TravellingCosine, surface_from_config
from fslab.render.surfaces.dispersion import (
    Liquid,
    angular_frequency_rad_per_s,
    group_speed_mm_per_s,
    phase_speed_mm_per_s,
)
from tests.render._scenes import small_scene_dict


def test_dispersion_limits() -> None:
    water = Liquid()
    k = np.linspace(0.05, 3.0, 20000)
    c = phase_speed_mm_per_s(k, water)
    # deep water: the slowest capillary-gravity wave, (4 g sigma / rho)^(1/4) = 231.3 mm/s at
    # 2 pi sqrt(sigma / (rho g)) = 17.1 mm, in closed form
    g, sigma, rho = 9.81, 0.0728, 998.2
    assert c.min() == pytest.approx((4 * g * sigma / rho) ** 0.25 * 1e3, rel=1e-6)
    assert 2 * math.pi / k[np.argmin(c)] == pytest.approx(
        2 * math.pi * math.sqrt(sigma / (rho * g)) * 1e3, rel=1e-3)
    # shallow water, long waves: c -> sqrt(g d)
    shallow = Liquid(depth_mm=5.0, surface_tension_n_per_m=0.0)
    assert float(phase_speed_mm_per_s(1e-4, shallow)) == pytest.approx(
        math.sqrt(9.81 * 5e-3) * 1e3, rel=1e-6)
    # the group speed is d omega / dk (central difference, relative step 1e-6)
    for liquid in (water, Liquid(depth_mm=7.4)):
        for kk in (0.1, 0.5, 2.0):
            h = 1e-6 * kk
            fd = (angular_frequency_rad_per_s(kk + h, liquid)
                  - angular_frequency_rad_per_s(kk - h, liquid)) / (2 * h)
            assert float(group_speed_mm_per_s(kk, liquid)) == pytest.approx(float(fd), rel=1e-6)
    with pytest.raises(ValueError, match="no restoring force"):
        Liquid(surface_tension_n_per_m=0.0, gravity_m_per_s2=0.0)


def test_travelling_cosine_moves_at_the_phase_speed() -> None:
    w = TravellingCosine(20.0, 0.3, 20.0, orientation_deg=30.0, depth_mm=7.4)
    c = w.speed_mm_per_s
    assert c == pytest.approx(float(phase_speed_mm_per_s(2 * math.pi / 20.0, Liquid(7.4))))
    t = 0.013
    later = w.at_time(t)
    x, y = np.meshgrid(np.linspace(-30, 30, 7), np.linspace(-20, 20, 5))
    dx, dy = c * t * math.cos(math.radians(30)), c * t * math.sin(math.radians(30))
    np.testing.assert_allclose(later.height_mm(x + dx, y + dy), w.height_mm(x, y), atol=1e-12)
    np.testing.assert_allclose(later.gradient(x + dx, y + dy), w.gradient(x, y), atol=1e-12)
    rail = TravellingCosine(20.0, 0.3, 20.0, phase_speed_mm_per_s=-50.0, time_s=0.1)
    np.testing.assert_allclose(rail.height_mm(x - 5.0, y), rail.at_time(0.0).height_mm(x, y),
                               atol=1e-12)
    assert w.at_time(0.0) == w and w.evolves
    with pytest.raises(ValueError, match="does not change in time"):
        surface_from_config("cosine", mean_height_mm=20.0, amplitude_mm=0.3,
                            wavelength_mm=20.0).at_time(0.1)


def test_ripple_starts_as_the_hump_and_keeps_its_spectrum() -> None:
    a, b = 0.5, 3.0
    r = np.linspace(0.0, 40.0, 801)
    start = ExpandingRipple(17.9, a, b, depth_mm=5.3)
    # t = 0: the released Gaussian hump, to the quadrature's 1e-13 spectrum floor
    np.testing.assert_allclose(start.height_mm(r, 0.0) - 17.9, a * np.exp(-(r / b) ** 2),
                               atol=1e-12)
    t = 0.03
    ripple = start.at_time(t)
    assert isinstance(ripple, ExpandingRipple)
    # its Hankel transform at time t is the hump's, each wavenumber turned by cos(omega t):
    # the linear capillary-gravity waves of the dispersion relation. The ripple reaches
    # ~25 mm at 30 ms; the transform over r < 150 mm by the trapezoid rule at 0.005 mm.
    rr = np.linspace(0.0, 150.0, 30001)
    h = ripple.height_mm(rr, 0.0) - 17.9
    for k in (0.2, 0.5, 1.0):
        got = np.trapezoid(h * special.j0(k * rr) * rr, rr)
        want = (a * b**2 / 2 * math.exp(-(k * b) ** 2 / 4)
                * math.cos(float(angular_frequency_rad_per_s(k, ripple.liquid)) * t))
        assert got == pytest.approx(want, abs=2e-5 * a * b**2 / 2)


def test_ripple_table_is_exact_smooth_and_order_independent() -> None:
    ripple = ExpandingRipple(10.0, 0.5, 2.0, center_x_mm=1.0, time_s=0.05)
    liquid = ripple.liquid
    for r in (0.0, 5.0, 30.0):
        def integrand(k: float, r: float = r) -> float:
            return float(0.5 * 0.5 * 4 * math.exp(-k * k)
                         * math.cos(float(angular_frequency_rad_per_s(k, liquid)) * 0.05)
                         * special.j0(k * r) * k)

        want, _ = integrate.quad(integrand, 0.0, 12.0, limit=4000)
        assert float(ripple.height_mm(1.0 + r, 0.0)) - 10.0 == pytest.approx(want, abs=1e-9)
    x = np.array([1.0, 1.3, 6.0, 18.3, -20.0])
    y = np.array([0.0, 0.1, -2.0, 4.0, 9.0])
    gx, gy = ripple.gradient(x, y)
    eps = 1e-6
    np.testing.assert_allclose(gx, (ripple.height_mm(x + eps, y) - ripple.height_mm(x - eps, y))
                               / (2 * eps), atol=1e-8)
    np.testing.assert_allclose(gy, (ripple.height_mm(x, y + eps) - ripple.height_mm(x, y - eps))
                               / (2 * eps), atol=1e-8)
    # the same surface evaluated far first, then near, gives the same numbers bit for bit
    fresh = ExpandingRipple(10.0, 0.5, 2.0, center_x_mm=1.0, time_s=0.05)
    fresh.height_mm(80.0, 0.0)
    np.testing.assert_array_equal(fresh.height_mm(x, y),
                                  ExpandingRipple(10.0, 0.5, 2.0, center_x_mm=1.0,
                                                  time_s=0.05).height_mm(x, y))
    lo, hi = ripple.height_range_mm((60.0, 60.0))
    samples = ripple.height_mm(*np.meshgrid(np.linspace(-30, 30, 301), np.linspace(-30, 30, 301)))
    assert lo <= samples.min() + 1e-12 and hi >= samples.max() - 1e-12
    with pytest.raises(ValueError, match=r"ExpandingRipple.source_radius_mm"):
        ExpandingRipple(10.0, 0.5, 0.0)
    with pytest.raises(ValueError, match=r"ExpandingRipple.density_kg_per_m3"):
        ExpandingRipple(10.0, 0.5, 2.0, density_kg_per_m3=-1.0)


def _series_scene(interface: dict, **series: object) -> dict:
    data = small_scene_dict(interface, resolution=64, index=1.33)
    data["series"] = {"frames": 3, "frame_rate_hz": 100.0, **series}
    return data


def test_scene_series() -> None:
    wave = {"kind": "travelling_cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
            "wavelength_mm": 10.0}
    scene = scene_from_dict(_series_scene(wave, start_s=0.5))
    assert scene.series is not None and scene.series.times_s() == (0.5, 0.51, 0.52)
    assert [f.time_s for f in scene.frames] == [0.5, 0.51, 0.52]
    assert scene.interface.time_s == 0.5
    static = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
              "wavelength_mm": 10.0}
    with pytest.raises(ValueError, match=r"\[series\]: interface kind 'cosine' does not change"):
        scene_from_dict(_series_scene(static))
    with pytest.raises(ValueError, match=r"interface.time_s: a \[series\] starts at"):
        scene_from_dict(_series_scene({**wave, "time_s": 1.0}))
    with pytest.raises(ValueError, match=r"series.frame_rate_hz=0 is out of range"):
        scene_from_dict(_series_scene(wave, frame_rate_hz=0))
    with pytest.raises(ValueError, match=r"series.fps: unknown field"):
        scene_from_dict(_series_scene(wave, fps=3))
