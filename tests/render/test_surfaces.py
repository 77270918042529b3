"""Tests for fslab.render.surfaces: analytic interface height fields."""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
import trimesh

from fslab.render.surfaces import (
    SURFACE_KINDS,
    CircularRipple,
    Cosine,
    CylindricalConcave,
    ExpandingRipple,
    Flat,
    HeightMap,
    MeshSurface,
    SphericalCap,
    Surface,
    Tilted,
    TravellingCosine,
    TwoSource,
    gridded,
    surface_from_config,
)

FOOTPRINT = (60.0, 40.0)


def _write_exr(path: Path, channels: dict[str, np.ndarray]) -> None:
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: v.astype(np.float32) for k, v in channels.items()}).write(str(path))


def _cosine_map(n: int = 61, orientation_deg: float = 25.0) -> tuple[Cosine, HeightMap]:
    c = Cosine(10.0, 0.5, 20.0, orientation_deg=orientation_deg, phase_deg=17.0)
    x = np.linspace(-35.0, 35.0, n)
    gx, gy = np.meshgrid(x, x)
    return c, HeightMap.from_array(c.height_mm(gx, gy), (-35.0, 35.0, -35.0, 35.0))


@pytest.fixture(scope="module")
def icosphere_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, trimesh.Trimesh]:
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=50.0)
    sphere.apply_translation((0.0, 0.0, -30.0))
    path = tmp_path_factory.mktemp("mesh") / "cap.ply"
    sphere.export(str(path))
    return path, sphere


def _analytic_surfaces() -> dict[str, Surface]:
    return {
        "flat": Flat(12.0),
        "cosine": Cosine(20.0, 0.5, 20.0, orientation_deg=30.0, phase_deg=40.0),
        "spherical_cap": SphericalCap(20.0, focal_length_mm=300.0, center_x_mm=3.0),
        "cylindrical_concave": CylindricalConcave(5.0, radius_mm=150.0, orientation_deg=20.0),
        "circular_ripple": CircularRipple(10.0, 0.5, 20.0, center_x_mm=4.0, envelope_mm=30.0),
        "circular_ripple_exp": CircularRipple(
            10.0,
            0.5,
            20.0,
            center_y_mm=-25.0,
            phase_deg=60.0,
            envelope_mm=25.0,
            envelope="exponential",
        ),
        "two_source": TwoSource(10.0, 0.4, 15.0, 25.0, orientation_deg=35.0, envelope_mm=40.0),
        "travelling_cosine": TravellingCosine(20.0, 0.5, 20.0, orientation_deg=30.0,
                                              time_s=0.013, depth_mm=7.4),
        "expanding_ripple": ExpandingRipple(10.0, 0.5, 3.0, center_x_mm=4.0, time_s=0.03,
                                            depth_mm=5.3),
    }


def _all_surfaces(icosphere: Path) -> dict[str, Surface]:
    out = _analytic_surfaces()
    out["heightmap"] = _cosine_map()[1]
    out["mesh"] = MeshSurface(str(icosphere), (-32.0, 32.0, -22.0, 22.0), samples=(65, 45))
    return out


SURFACE_NAMES = [*_analytic_surfaces(), "heightmap", "mesh"]


@pytest.fixture(scope="module")
def all_surfaces(icosphere_file: tuple[Path, trimesh.Trimesh]) -> dict[str, Surface]:
    return _all_surfaces(icosphere_file[0])


def _points(rng: np.random.Generator, n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    return (
        rng.uniform(-FOOTPRINT[0] / 2, FOOTPRINT[0] / 2, n),
        rng.uniform(-FOOTPRINT[1] / 2, FOOTPRINT[1] / 2, n),
    )


# --------------------------------------------------------------------------------------
# generic properties, every kind
# --------------------------------------------------------------------------------------


def test_registry_covers_every_kind() -> None:
    assert set(SURFACE_KINDS) == {
        "flat",
        "cosine",
        "spherical_cap",
        "cylindrical_concave",
        "circular_ripple",
        "two_source",
        "travelling_cosine",
        "expanding_ripple",
        "heightmap",
        "mesh",
    }
    for kind, cls in SURFACE_KINDS.items():
        assert cls.kind == kind


@pytest.mark.parametrize("name", SURFACE_NAMES)
def test_gradient_matches_central_differences(
    name: str, all_surfaces: dict[str, Surface], rng: np.random.Generator
) -> None:
    s = all_surfaces[name]
    x, y = _points(rng)
    step = 1e-4
    fd_x = (s.height_mm(x + step, y) - s.height_mm(x - step, y)) / (2 * step)
    fd_y = (s.height_mm(x, y + step) - s.height_mm(x, y - step)) / (2 * step)
    gx, gy = s.gradient(x, y)
    # FD truncation (step² |h'''|/6) and rounding (eps |h| / step) are both < 1e-8 here.
    np.testing.assert_allclose(gx, fd_x, rtol=1e-6, atol=2e-8)
    np.testing.assert_allclose(gy, fd_y, rtol=1e-6, atol=2e-8)


@pytest.mark.parametrize("name", SURFACE_NAMES)
def test_outputs_broadcast_as_float64(name: str, all_surfaces: dict[str, Surface]) -> None:
    s = all_surfaces[name]
    x = np.linspace(-5.0, 5.0, 3)
    y = np.linspace(-2.0, 2.0, 4)[:, None]
    h = s.height_mm(x, y)
    gx, gy = s.gradient(x, y)
    n = s.normal(x, y)
    assert h.shape == gx.shape == gy.shape == (4, 3)
    assert h.dtype == gx.dtype == np.float64
    assert n.shape == (4, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0)
    np.testing.assert_allclose(n[..., 0] / n[..., 2], -gx)
    assert isinstance(s.height_mm(0.0, 0.0), np.ndarray)
    assert isinstance(s.mean_height_mm, float)


@pytest.mark.parametrize("name", SURFACE_NAMES)
def test_height_range_brackets_dense_samples(name: str, all_surfaces: dict[str, Surface]) -> None:
    s = all_surfaces[name]
    lo, hi = s.height_range_mm(FOOTPRINT)
    n = 301
    gx, gy = np.meshgrid(
        np.linspace(-FOOTPRINT[0] / 2, FOOTPRINT[0] / 2, n),
        np.linspace(-FOOTPRINT[1] / 2, FOOTPRINT[1] / 2, n),
    )
    h = s.height_mm(gx, gy)
    assert lo <= h.min() + 1e-9 and hi >= h.max() - 1e-9
    # A grid of cell diagonal d misses an extremum by at most (1/8) M d².
    d2 = (FOOTPRINT[0] / (n - 1)) ** 2 + (FOOTPRINT[1] / (n - 1)) ** 2
    slack = s.curvature_bound_per_mm(FOOTPRINT) * d2 / 8 + 1e-9
    assert lo >= h.min() - slack and hi <= h.max() + slack


@pytest.mark.parametrize("name", SURFACE_NAMES)
def test_curvature_bound_bounds_the_hessian(
    name: str, all_surfaces: dict[str, Surface], rng: np.random.Generator
) -> None:
    s = all_surfaces[name]
    bound = s.curvature_bound_per_mm(FOOTPRINT)
    x, y = _points(rng, 3000)
    step = 1e-4
    hxx = (s.gradient(x + step, y)[0] - s.gradient(x - step, y)[0]) / (2 * step)
    hyy = (s.gradient(x, y + step)[1] - s.gradient(x, y - step)[1]) / (2 * step)
    hxy = (s.gradient(x, y + step)[0] - s.gradient(x, y - step)[0]) / (2 * step)
    norm = np.abs(0.5 * (hxx + hyy)) + np.hypot(0.5 * (hxx - hyy), hxy)
    assert norm.max() <= bound * (1 + 1e-6) + 1e-7
    if name != "flat":
        # Not uselessly loose either (two-source sums two bounds; splines pad by 25 %).
        assert bound <= 3.0 * norm.max()


@pytest.mark.parametrize("name", list(_analytic_surfaces()))
def test_config_round_trip(name: str) -> None:
    s = _analytic_surfaces()[name]
    again = surface_from_config(**s.to_config())
    assert again == s and hash(again) == hash(s)


# --------------------------------------------------------------------------------------
# known values
# --------------------------------------------------------------------------------------


def test_flat_accepts_height_mm_alias() -> None:
    s = surface_from_config("flat", height_mm=20.0)
    assert s == Flat(20.0) and s.mean_height_mm == 20.0
    np.testing.assert_array_equal(s.height_mm([1.0, 2.0], 3.0), [20.0, 20.0])
    assert s.curvature_bound_per_mm((100.0, 100.0)) == 0.0


def test_cosine_crest_and_trough_at_phase_zero() -> None:
    s = Cosine(20.0, 0.5, 20.0)
    y = np.linspace(-50.0, 50.0, 7)
    np.testing.assert_allclose(s.height_mm(0.0, y), 20.5)
    np.testing.assert_allclose(s.height_mm(10.0, y), 19.5)
    np.testing.assert_allclose(s.gradient(0.0, y), 0.0, atol=1e-15)
    gx, _ = s.gradient(5.0, 0.0)  # steepest point, slope −A k
    assert gx == pytest.approx(-0.5 * 2 * math.pi / 20.0)
    assert s.curvature_bound_per_mm((100.0, 100.0)) == pytest.approx(0.5 * (2 * math.pi / 20) ** 2)
    assert s.mean_height_mm == 20.0


def test_cosine_orientation_orx_ory(rng: np.random.Generator) -> None:
    x, y = rng.uniform(-50, 50, (2, 50))
    orx = Cosine(20.0, 0.5, 20.0, orientation_deg=0.0)
    ory = Cosine(20.0, 0.5, 20.0, orientation_deg=90.0)
    np.testing.assert_allclose(orx.height_mm(x, y), orx.height_mm(x, 0.0))  # crests ∥ y
    np.testing.assert_allclose(orx.gradient(x, y)[1], 0.0, atol=1e-15)
    np.testing.assert_allclose(ory.height_mm(x, y), ory.height_mm(0.0, y), atol=1e-12)
    np.testing.assert_allclose(ory.gradient(x, y)[0], 0.0, atol=1e-15)
    np.testing.assert_allclose(ory.height_mm(x, y), orx.height_mm(y, x), atol=1e-12)


def test_cosine_height_range_partial_period() -> None:
    s = Cosine(20.0, 0.5, 20.0, phase_deg=45.0)
    # x in ±2 mm: phase 45° ± 36°, monotonic there, no crest or trough inside.
    lo, hi = s.height_range_mm((4.0, 100.0))
    k = 2 * math.pi / 20.0
    assert lo == pytest.approx(20 + 0.5 * math.cos(2 * k + math.pi / 4))
    assert hi == pytest.approx(20 + 0.5 * math.cos(-2 * k + math.pi / 4))
    assert Cosine(20.0, 0.5, 20.0).height_range_mm((100.0, 100.0)) == (19.5, 20.5)


def test_spherical_cap_from_focal_length() -> None:
    s = SphericalCap(30.0, focal_length_mm=300.0, index=1.5)
    assert s.curvature_radius_mm == 150.0
    assert s.mean_height_mm == 30.0
    assert s.height_mm(0.0, 0.0) == 30.0
    np.testing.assert_array_equal(s.gradient(0.0, 0.0), 0.0)
    assert s.height_mm(90.0, 0.0) == pytest.approx(30.0 - (150.0 - 120.0))  # 3-4-5 triangle
    assert s.height_mm(0.0, -90.0) == pytest.approx(0.0, abs=1e-12)
    assert SphericalCap(30.0, radius_mm=150.0) == SphericalCap(30.0, radius_mm=150.0)
    lo, hi = s.height_range_mm((100.0, 100.0))
    assert hi == 30.0
    assert lo == pytest.approx(30.0 - (150.0 - math.sqrt(150.0**2 - 5000.0)))
    shifted = SphericalCap(5.0, radius_mm=150.0, center_x_mm=10.0, center_y_mm=-4.0)
    assert shifted.height_mm(10.0, -4.0) == 5.0


def test_cylindrical_concave_profile_and_orientation(rng: np.random.Generator) -> None:
    s = CylindricalConcave(5.0, focal_length_mm=-300.0)
    assert s.curvature_radius_mm == 150.0
    x, y = rng.uniform(-50, 50, (2, 20))
    np.testing.assert_allclose(s.height_mm(0.0, y), 5.0)  # thinnest on the axis x = 0
    assert s.height_mm(90.0, 7.0) == pytest.approx(5.0 + 30.0)
    np.testing.assert_allclose(s.height_mm(x, y), s.height_mm(x, 0.0))
    rot = CylindricalConcave(5.0, radius_mm=150.0, orientation_deg=90.0)
    np.testing.assert_allclose(rot.height_mm(x, y), s.height_mm(y, x))
    lo, hi = s.height_range_mm((100.0, 60.0))
    assert (lo, hi) == pytest.approx((5.0, 5.0 + 150.0 - math.sqrt(150.0**2 - 50.0**2)))


def test_circular_ripple_thesis_case() -> None:
    s = CircularRipple(10.0, 0.5, 20.0)
    assert s.height_mm(0.0, 0.0) == 10.5
    assert s.height_mm(6.0, 8.0) == pytest.approx(9.5)  # r = 10 = λ/2
    gx, gy = s.gradient(0.0, 0.0)
    assert gx == 0.0 and gy == 0.0
    assert s.gradient(1e-9, 0.0)[0] == pytest.approx(0.0, abs=1e-9)
    assert s.height_range_mm((100.0, 100.0)) == pytest.approx((9.5, 10.5))
    assert s.curvature_bound_per_mm((100.0, 100.0)) >= 0.5 * (2 * math.pi / 20) ** 2


def test_circular_ripple_envelopes() -> None:
    k = 2 * math.pi / 20.0
    g = CircularRipple(10.0, 0.5, 20.0, envelope_mm=30.0)
    assert g.height_mm(30.0, 0.0) == pytest.approx(10.0 + 0.5 * math.exp(-1) * math.cos(30 * k))
    e = CircularRipple(10.0, 0.5, 20.0, envelope_mm=30.0, envelope="exponential")
    assert e.height_mm(0.0, 30.0) == pytest.approx(10.0 + 0.5 * math.exp(-1) * math.cos(30 * k))


def test_cone_tip_has_unbounded_curvature() -> None:
    kinked = CircularRipple(10.0, 0.5, 20.0, phase_deg=30.0)
    assert math.isinf(kinked.curvature_bound_per_mm((10.0, 10.0)))
    assert kinked.gradient(0.0, 0.0) == (0.0, 0.0)
    # Off-centre footprint that excludes the tip: finite.
    away = CircularRipple(10.0, 0.5, 20.0, phase_deg=30.0, center_x_mm=30.0)
    assert math.isfinite(away.curvature_bound_per_mm((10.0, 10.0)))


def test_two_source_is_sum_of_two_ripples(rng: np.random.Generator) -> None:
    s = TwoSource(10.0, 0.4, 15.0, 25.0, orientation_deg=35.0, phase_deg=20.0, envelope_mm=40.0)
    (ax, ay), (bx, by) = s.sources_mm
    assert math.hypot(bx - ax, by - ay) == pytest.approx(25.0)
    assert math.degrees(math.atan2(by - ay, bx - ax)) == pytest.approx(35.0)
    r1 = CircularRipple(10.0, 0.4, 15.0, ax, ay, phase_deg=20.0, envelope_mm=40.0)
    r2 = CircularRipple(10.0, 0.4, 15.0, bx, by, phase_deg=20.0, envelope_mm=40.0)
    x, y = rng.uniform(-30, 30, (2, 100))
    np.testing.assert_allclose(s.height_mm(x, y), r1.height_mm(x, y) + r2.height_mm(x, y) - 10.0)
    np.testing.assert_allclose(s.gradient(x, y)[1], r1.gradient(x, y)[1] + r2.gradient(x, y)[1])
    np.testing.assert_allclose(s.height_mm(x, y), s.height_mm(-x, -y))  # point symmetry


# --------------------------------------------------------------------------------------
# height maps
# --------------------------------------------------------------------------------------


def test_heightmap_spline_reproduces_cosine(rng: np.random.Generator) -> None:
    c, hm = _cosine_map(n=61, orientation_deg=25.0)
    d = 70.0 / 60
    k, a = c.wavenumber_per_mm, c.amplitude_mm
    th = math.radians(c.orientation_deg)
    # Cubic spline interpolation error per direction (Hall & Meyer 1976):
    # |f − s| <= 5/384 |f''''| Δ⁴ and |f' − s'| <= 1/24 |f''''| Δ³, with
    # f'''' = A k⁴ cos⁴θ along x and A k⁴ sin⁴θ along y (tensor product: summed).
    e4 = a * k**4 * (math.cos(th) ** 4 + math.sin(th) ** 4)
    e3 = a * k**4 * (abs(math.cos(th)) ** 3 + abs(math.sin(th)) ** 3)
    bound_h, bound_g = 5 / 384 * e4 * d**4, 1 / 24 * e3 * d**3
    x, y = rng.uniform(-35.0, 35.0, (2, 20000))
    err_h = np.abs(hm.height_mm(x, y) - c.height_mm(x, y))
    err_g = np.hypot(*(np.subtract(hm.gradient(x, y), c.gradient(x, y))))
    inner = (np.abs(x) < 35 - 3 * d) & (np.abs(y) < 35 - 3 * d)
    assert err_h[inner].max() <= bound_h
    assert err_g[inner].max() <= bound_g
    # FITPACK's not-a-knot ends are worse near the borders (measured ≈ 2× and 4×).
    assert err_h.max() <= 3 * bound_h
    assert err_g.max() <= 6 * bound_g
    assert hm.mean_height_mm == pytest.approx(10.0, abs=0.02)


def test_heightmap_mean_and_scale() -> None:
    data = np.arange(20.0).reshape(4, 5)
    hm = HeightMap.from_array(data, (0.0, 4.0, 0.0, 3.0), scale=2.0)
    assert hm.mean_height_mm == pytest.approx(2.0 * 9.5)
    assert hm.height_mm(4.0, 3.0) == pytest.approx(2.0 * 19.0)
    assert hm.height_mm(0.0, 0.0) == pytest.approx(0.0, abs=1e-12)  # row 0 = lowest y
    assert hm.height_mm(1.0, 0.0) == pytest.approx(2.0)  # column index along x
    shifted = HeightMap.from_array(data, (0.0, 4.0, 0.0, 3.0), mean_height_mm=5.0, scale=0.5)
    assert shifted.height_mm(4.0, 3.0) == pytest.approx(5.0 + 0.5 * (19.0 - 9.5))
    assert shifted.mean_height_mm == 5.0
    assert hash(hm) != hash(shifted)


def test_heightmap_npy_and_exr_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    c = Cosine(8.0, 0.3, 12.0, orientation_deg=60.0)
    xs, ys = np.linspace(-10, 10, 41), np.linspace(-6, 8, 29)
    data = c.height_mm(*np.meshgrid(xs, ys))  # (29, 41), row 0 = lowest y
    extent = (-10.0, 10.0, -6.0, 8.0)
    np.save(tmp_path / "h.npy", data)
    _write_exr(tmp_path / "h.exr", {"Z": data})
    ref = HeightMap.from_array(data, extent)
    npy = HeightMap(str(tmp_path / "h.npy"), extent)
    exr = surface_from_config("heightmap", path=str(tmp_path / "h.exr"), extent_mm=list(extent))
    x, y = rng.uniform(-10, 10, 200), rng.uniform(-6, 8, 200)
    np.testing.assert_array_equal(npy.height_mm(x, y), ref.height_mm(x, y))
    np.testing.assert_allclose(exr.height_mm(x, y), ref.height_mm(x, y), rtol=2e-7)  # float32
    assert npy.height_mm(-10.0, -6.0) == pytest.approx(data[0, 0])
    assert npy.height_mm(10.0, 8.0) == pytest.approx(data[-1, -1])
    assert npy == HeightMap(str(tmp_path / "h.npy"), extent)


def test_heightmap_file_is_cached_by_mtime(tmp_path: Path) -> None:
    path = tmp_path / "h.npy"
    np.save(path, np.full((5, 5), 3.0))
    first = HeightMap(str(path), (0.0, 1.0, 0.0, 1.0))
    hits = gridded._read_height_file.cache_info().hits
    assert HeightMap(str(path), (0.0, 1.0, 0.0, 1.0)) == first
    assert gridded._read_height_file.cache_info().hits == hits + 1
    np.save(path, np.full((5, 5), 4.0))
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    again = HeightMap(str(path), (0.0, 1.0, 0.0, 1.0))
    assert again != first
    assert again.mean_height_mm == 4.0 and first.mean_height_mm == 3.0


def test_heightmap_errors(tmp_path: Path) -> None:
    ext = (0.0, 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*file not found"):
        HeightMap(str(tmp_path / "missing.npy"), ext)
    np.save(tmp_path / "v.npy", np.ones(10))
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*must be 2-D"):
        HeightMap(str(tmp_path / "v.npy"), ext)
    bad = np.ones((6, 6))
    bad[2, 3] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*1 NaN"):
        HeightMap(str(tmp_path / "nan.npy"), ext)
    np.save(tmp_path / "ok.npy", np.ones((6, 6)))
    bad_extents = [
        ((1.0, 0.0, 0.0, 1.0), r"=\(1\.0, 0\.0, 0\.0, 1\.0\) is out of range: must be increasing"),
        ((0.0, 1.0, 0.0), r"=\(0\.0, 1\.0, 0\.0\) is invalid: must be four numbers"),
        ((0.0, math.nan, 0.0, 1.0), r"=\(0\.0, nan, 0\.0, 1\.0\) is out of range: must be finite"),
    ]
    for extent, message in bad_extents:
        with pytest.raises(ValueError, match=r"HeightMap\.extent_mm" + message):
            HeightMap(str(tmp_path / "ok.npy"), extent)  # type: ignore[arg-type]
    (tmp_path / "h.txt").write_text("1")
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*\.npy or \.exr"):
        HeightMap(str(tmp_path / "h.txt"), ext)
    _write_exr(tmp_path / "rgb.exr", {"R": bad, "G": bad, "B": bad})
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*exactly one channel"):
        HeightMap(str(tmp_path / "rgb.exr"), ext)
    with pytest.raises(ValueError, match=r"HeightMap\.mean_height_mm=.* must be > 0 mm"):
        HeightMap.from_array(np.zeros((5, 5)), ext)
    with pytest.raises(ValueError, match=r"HeightMap\.path=.*>= 4 samples"):
        HeightMap.from_array(np.ones((3, 5)), ext)
    hm = HeightMap(str(tmp_path / "ok.npy"), ext)
    with pytest.raises(ValueError, match=r"HeightMap\.extent_mm=.*must cover the centred"):
        hm.height_range_mm((1.0, 1.0))


# --------------------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------------------


def test_mesh_box_gives_its_top(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(60.0, 40.0, 10.0))
    box.apply_translation((0.0, 0.0, 10.0))  # top at z = 15
    path = tmp_path / "box.stl"
    box.export(str(path))
    s = MeshSurface(str(path), (-25.0, 25.0, -15.0, 15.0), samples=(51, 31))
    assert s.mean_height_mm == pytest.approx(15.0)
    np.testing.assert_allclose(s.height_mm(*np.meshgrid([-25, 0, 25], [-15, 3, 15])), 15.0)
    assert s.height_range_mm((50.0, 30.0)) == pytest.approx((15.0, 15.0))
    again = surface_from_config(
        "mesh", path=str(path), extent_mm=[-25, 25, -15, 15], samples=[51, 31]
    )
    assert again == s


def test_mesh_icosphere_heights(icosphere_file: tuple[Path, trimesh.Trimesh]) -> None:
    path, sphere = icosphere_file
    s = MeshSurface(str(path), (-20.0, 20.0, -20.0, 20.0), samples=(81, 81))
    # The facets lie inside the sphere by at most R − min(distance of a face plane),
    # measured along the normal; vertically that is / n_z, n_z >= cos(asin(r_max / R)).
    centre = np.array([0.0, 0.0, -30.0])
    plane_dist = np.einsum("ij,ij->i", sphere.triangles_center - centre, sphere.face_normals)
    sag = (50.0 - plane_dist.min()) / math.sqrt(1.0 - (20.0 * math.sqrt(2.0) / 50.0) ** 2)
    g = np.linspace(-20.0, 20.0, 41)
    gx, gy = np.meshgrid(g, g)
    exact = np.sqrt(50.0**2 - gx**2 - gy**2) - 30.0
    err = s.height_mm(gx, gy) - exact
    assert err.max() <= 1e-9 and err.min() >= -sag  # nodes lie on the facets, below the sphere
    xm = (g[:-1] + g[1:]) / 2
    mid = np.meshgrid(xm, xm)
    err_mid = s.height_mm(*mid) - (np.sqrt(2500.0 - mid[0] ** 2 - mid[1] ** 2) - 30.0)
    assert np.abs(err_mid).max() <= 1.25 * sag  # spline overshoot at facet creases


def test_mesh_with_holes_raises(tmp_path: Path) -> None:
    box = trimesh.creation.box(extents=(20.0, 20.0, 5.0))
    path = tmp_path / "small.stl"
    box.export(str(path))
    with pytest.raises(ValueError, match=r"MeshSurface\.path=.*holes.*hit nothing"):
        MeshSurface(str(path), (-15.0, 15.0, -15.0, 15.0), samples=(16, 16))
    with pytest.raises(ValueError, match=r"MeshSurface\.path=.*file not found"):
        MeshSurface(str(tmp_path / "none.stl"), (-1.0, 1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match=r"MeshSurface\.samples=.*two integers >= 4"):
        MeshSurface(str(path), (-1.0, 1.0, -1.0, 1.0), samples=(3, 8))


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def test_bad_value_message_format() -> None:
    with pytest.raises(ValueError) as info:
        Cosine(20.0, 0.5, -3.0)
    assert str(info.value) == "Cosine.wavelength_mm=-3.0 is out of range: must be > 0 mm"


BAD: list[tuple[Callable[[], object], str]] = [
    (lambda: Flat(0.0), r"Flat\.mean_height_mm=0\.0 .* > 0 mm"),
    (lambda: Cosine(20.0, -0.5, 20.0), r"Cosine\.amplitude_mm=-0\.5 .* >= 0 mm"),
    (lambda: Cosine(20.0, 0.5, 20.0, phase_deg=math.nan), r"Cosine\.phase_deg=nan .* finite deg"),
    (lambda: Cosine(20.0, "a", 20.0), r"Cosine\.amplitude_mm='a' is invalid"),  # type: ignore[arg-type]
    (lambda: SphericalCap(5.0), r"exactly one"),
    (lambda: SphericalCap(5.0, radius_mm=1.0, focal_length_mm=2.0), r"exactly one"),
    (lambda: SphericalCap(5.0, focal_length_mm=-300.0), r"SphericalCap\.focal_length_mm"),
    (lambda: SphericalCap(5.0, focal_length_mm=300.0, index=1.0), r"SphericalCap\.index=1\.0"),
    (lambda: CylindricalConcave(5.0, radius_mm=-1.0), r"CylindricalConcave\.radius_mm=-1\.0"),
    (
        lambda: CircularRipple(10.0, 0.5, 20.0, envelope_mm=0.0),
        r"CircularRipple\.envelope_mm=0\.0 .* > 0 mm",
    ),
    (
        lambda: CircularRipple(10.0, 0.5, 20.0, envelope="box"),  # type: ignore[arg-type]
        r"CircularRipple\.envelope='box' is invalid: must be one of 'gaussian', 'exponential'",
    ),
    (lambda: TwoSource(10.0, 0.5, 20.0, -1.0), r"TwoSource\.separation_mm=-1\.0 .* >= 0 mm"),
    (lambda: surface_from_config("wave"), r"kind='wave' is unknown: allowed kinds are flat, cos"),
    (
        lambda: surface_from_config(
            "cosine", mean_height_mm=1, amplitude_mm=1, wavelength_mm=1, wavelenght_mm=2
        ),
        r"Cosine got unknown field\(s\) 'wavelenght_mm': allowed fields are mean_height_mm",
    ),
    (lambda: surface_from_config("cosine", mean_height_mm=1.0), r"Cosine is missing field"),
    (
        lambda: SphericalCap(5.0, radius_mm=50.0).height_range_mm((100.0, 100.0)),
        r"SphericalCap radius of curvature R = 50 mm: must stay within r < R",
    ),
    (
        lambda: CylindricalConcave(5.0, radius_mm=40.0).height_range_mm((100.0, 10.0)),
        r"\|s\| = 50 mm .* R = 40 mm: must stay within \|s\| < R",
    ),
    (lambda: Flat(1.0).height_range_mm((0.0, 1.0)), r"footprint_mm=.* > 0 mm"),
]


@pytest.mark.parametrize(("make", "pattern"), BAD)
def test_bad_values_raise(make: Callable[[], object], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        make()


def test_surfaces_are_frozen_and_hashable() -> None:
    s = Cosine(20.0, 0.5, 20.0)
    with pytest.raises(AttributeError):
        s.amplitude_mm = 1.0  # type: ignore[misc]
    assert len({s, Cosine(20, 0.5, 20), Cosine(20.0, 0.5, 20.0, phase_deg=1.0)}) == 2
    _, hm = _cosine_map(n=21)
    assert hm in {hm}


def test_a_tilted_surface_is_its_base_plus_a_plane(rng: np.random.Generator) -> None:
    base = Cosine(mean_height_mm=10.0, amplitude_mm=0.3, wavelength_mm=10.0)
    t = Tilted(base, slope_x=0.01, slope_y=-0.02)
    x, y = rng.uniform(-20, 20, 50), rng.uniform(-20, 20, 50)
    np.testing.assert_allclose(t.height_mm(x, y), base.height_mm(x, y) + 0.01 * x - 0.02 * y)
    gx, gy = t.gradient(x, y)
    bx, by = base.gradient(x, y)
    np.testing.assert_allclose(gx, bx + 0.01)
    np.testing.assert_allclose(gy, by - 0.02)
    lo, hi = t.height_range_mm((40.0, 40.0))
    assert (lo, hi) == pytest.approx((9.7 - 0.6, 10.3 + 0.6))
    assert t.curvature_bound_per_mm((40.0, 40.0)) == base.curvature_bound_per_mm((40.0, 40.0))
    assert t.to_config() == base.to_config() and t.mean_height_mm == 10.0
    moving = Tilted(TravellingCosine(mean_height_mm=10.0, amplitude_mm=0.3, wavelength_mm=10.0),
                    slope_x=0.01)
    later = moving.at_time(0.01)
    assert isinstance(later, Tilted) and later.slope_x == 0.01
    np.testing.assert_allclose(later.height_mm(x, y),
                               moving.base.at_time(0.01).height_mm(x, y) + 0.01 * x)
    with pytest.raises(ValueError, match=r"Tilted.slope_x=0.5 is out of range"):
        Tilted(base, slope_x=0.5)
