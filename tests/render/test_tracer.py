"""Geometric-mode sampling: landing points interpolated between the traced pixel corners."""

from __future__ import annotations

import numpy as np
import pytest

from fslab.render import tracer
from fslab.render.backend import mitsuba
from fslab.render.mitsuba_scene import build_scene, load_scene_dict, mesh_parts, scene_dict
from fslab.render.scene import scene_from_dict
from fslab.render.tracer import (
    LANDING_TOLERANCE_PX,
    MIN_INTERPOLATED_SPP,
    interpolable_pixels,
    render_geometric,
)
from tests.render._scenes import small_scene, small_scene_dict

#: A gentle wave: its landing map bends by (1/8) L_uu ~ 4e-4 px over a 0.15 mm pixel
WAVE = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.2, "wavelength_mm": 20.0}


def _grid(n: int, fx: object, fy: object) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0 : n + 1, 0 : n + 1].astype(np.float64)
    return np.asarray(fx(u, v)), np.asarray(fy(u, v))  # type: ignore[operator]


def test_affine_landing_is_interpolable_inside_the_outer_ring() -> None:
    lx, ly = _grid(12, lambda u, v: 0.1 * u + 0.02 * v + 3.0, lambda u, v: -0.01 * u + 0.1 * v)
    ok = interpolable_pixels(lx, ly, 1e-9)
    assert ok.shape == (12, 12)
    assert ok[1:-1, 1:-1].all()  # an affine map is bilinear: no error at all
    assert not ok[0].any() and not ok[-1].any() and not ok[:, 0].any() and not ok[:, -1].any()


def test_bilinear_term_is_exact_and_curvature_is_bounded() -> None:
    # L_uv is what bilinear interpolation reproduces: no error
    lx, ly = _grid(10, lambda u, v: 0.1 * u + 0.003 * u * v, lambda u, v: 0.1 * v)
    assert interpolable_pixels(lx, ly, 1e-9)[1:-1, 1:-1].all()
    # x = 0.1 u + c u^2: second difference 2c mm, pixel step >= 0.1 mm -> error (1/8)(2c)/0.1 px
    c = 1e-4
    lx, ly = _grid(10, lambda u, v: 0.1 * u + c * u**2, lambda u, v: 0.1 * v)
    bound_px = 2 * c / 8 / 0.1
    assert interpolable_pixels(lx, ly, 1.001 * bound_px)[1:-1, 1:-1].all()
    assert not interpolable_pixels(lx, ly, 0.999 * bound_px)[1:-1, 1:-1].any()


def _bound_by_definition(lx: np.ndarray, ly: np.ndarray, tolerance_px: float) -> np.ndarray:
    """interpolable_pixels' bound written out on the stacked (x, y) landing points."""
    land = np.stack([lx, ly], axis=-1).astype(np.float64)
    curv = np.full(land.shape[:2], np.inf)
    d2u = np.linalg.norm(land[:, :-2] - 2.0 * land[:, 1:-1] + land[:, 2:], axis=-1)
    d2v = np.linalg.norm(land[:-2] - 2.0 * land[1:-1] + land[2:], axis=-1)
    curv[1:-1, 1:-1] = d2u[1:-1] + d2v[:, 1:-1]
    worst = np.maximum.reduce([curv[:-1, :-1], curv[:-1, 1:], curv[1:, :-1], curv[1:, 1:]])
    su = np.linalg.norm(land[:, 1:] - land[:, :-1], axis=-1)
    sv = np.linalg.norm(land[1:] - land[:-1], axis=-1)
    step = np.minimum.reduce([su[:-1], su[1:], sv[:, :-1], sv[:, 1:]])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(worst / (8.0 * step) <= tolerance_px)


def test_bound_is_the_stacked_norms_bit_for_bit() -> None:
    """The bound taken of x and y apart decides every pixel as the norms of the stacked
    landing points do, at the tolerance's edge too (float32 landing points with noise at
    their round-off, NaN corners, a jump)."""
    rng = np.random.default_rng(0)
    lx, ly = _grid(300, lambda u, v: 0.05 * u + 0.3 * np.sin(u / 40) + 1e-6 * u * v,
                   lambda u, v: 0.05 * v + 0.01 * np.cos(v / 30))
    lx = (lx + 2e-6 * rng.standard_normal(lx.shape)).astype(np.float32)
    ly = ly.astype(np.float32)
    lx[40, 70] = np.nan
    lx[:, 200:] += 3.0
    for tolerance_px in (1e-4, 5e-4, LANDING_TOLERANCE_PX, 1e-2):
        expected = _bound_by_definition(lx, ly, tolerance_px)
        assert 0.05 < expected.mean() < 0.995  # both kinds of pixel
        assert np.array_equal(interpolable_pixels(lx, ly, tolerance_px), expected)


def test_unreached_corners_and_jumps_are_traced() -> None:
    lx, ly = _grid(10, lambda u, v: 0.1 * u, lambda u, v: 0.1 * v)
    lx[5, 5] = np.nan  # a corner ray that missed the pattern
    ok = interpolable_pixels(lx, ly, LANDING_TOLERANCE_PX)
    assert not ok[4:6, 4:6].any()  # the four pixels of that corner
    assert ok[1:3, 1:3].all() and ok[7:9, 7:9].all()
    lx, ly = _grid(10, lambda u, v: 0.1 * u + 2.0 * (u > 5.5), lambda u, v: 0.1 * v)  # a wall
    ok = interpolable_pixels(lx, ly, LANDING_TOLERANCE_PX)
    assert not ok[1:-1, 4:7].any() and ok[1:-1, 1:3].all() and ok[1:-1, 8:9].all()


@pytest.fixture(scope="module")
def wave_images() -> dict[str, object]:
    """The same 128 px, 16 spp image of a cosine wave, every sample traced and interpolated."""
    scene = small_scene(WAVE, resolution=128, spp=16, angles=(-15.0, 15.0))
    texture = scene.pattern.rasterize(scene.texel_mm)
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=scene.render.mesh_tolerance_mm)
    mi_scene = build_scene(texture, scene.pattern.size_mm, parts=parts)
    cam = scene.cameras.cameras(["right"])["right"]
    kw = {"spp": 16, "seed": 0, "max_depth": 12, "start_z_mm": 20.0}
    return {"scene": scene, "mi_scene": mi_scene, "camera": cam,
            "traced": render_geometric(mi_scene, cam, **kw),
            "fast": render_geometric(mi_scene, cam, landing_tolerance_px=LANDING_TOLERANCE_PX,
                                     **kw)}


def test_interpolated_samples_match_the_traced_ones(wave_images: dict[str, object]) -> None:
    scene = wave_images["scene"]
    traced = wave_images["traced"]["image"]  # type: ignore[index]
    fast = wave_images["fast"]
    assert fast["traced"].mean() < 0.05  # type: ignore[index]  # the outer ring, about 3 %
    assert not fast["traced"][1:-1, 1:-1].any()  # type: ignore[index]  # a smooth wave
    ring = fast["traced"]  # type: ignore[index]
    # pixels traced in both: the same rays, the same numbers
    assert np.array_equal(fast["image"][ring], traced[ring])  # type: ignore[index]
    # Elsewhere a sample's landing point moves by the interpolation error (< 2e-3 px of
    # 0.1 mm) plus the facet error of the traced rays (the mesh check's 2e-4 mm and below at
    # mesh tolerance 2e-4 mm): under 1e-3 mm. The bilinear pattern texture changes by at most
    # 1 per texel (texel_mm = 0.025 mm), so a pixel by at most 1e-3 / 0.025 = 0.04.
    diff = np.abs(fast["image"] - traced)  # type: ignore[index,operator]
    bound = 1e-3 / scene.texel_mm  # type: ignore[attr-defined]
    assert diff.max() < bound, diff.max()
    assert np.sqrt(np.mean(diff**2)) < 0.1 * bound


def test_few_samples_are_all_traced(wave_images: dict[str, object]) -> None:
    """Below MIN_INTERPOLATED_SPP the corner rays would cost more than they save: the image is
    the traced one, bit for bit."""
    kw = {"spp": MIN_INTERPOLATED_SPP // 2, "seed": 0, "max_depth": 12, "start_z_mm": 20.0}
    args = (wave_images["mi_scene"], wave_images["camera"])
    fast = render_geometric(*args, landing_tolerance_px=LANDING_TOLERANCE_PX, **kw)
    assert "traced" not in fast
    assert np.array_equal(fast["image"], render_geometric(*args, **kw)["image"])


def _vertical_rays(x_mm: object, y_mm: object, z_mm: float) -> object:
    """Rays straight down onto the pattern from just above it (0.01 mm: far above Mitsuba's
    ray offset, below every interface)."""
    mi = mitsuba()
    import drjit as dr

    x, y = mi.Float(x_mm), mi.Float(y_mm)
    return mi.Ray3f(mi.Point3f(x, y, dr.full(mi.Float, z_mm + 0.01, dr.width(x))),
                    mi.Vector3f(0.0, 0.0, -1.0))


def _uv_bound(texture: np.ndarray) -> float:
    """How far the pattern lookup may be from a vertical ray's: the two compute the float32
    uv in [0, 1] by different steps, each to a few ulp (2^-24 in [0.5, 1)); 8 ulp of uv,
    times the texels across the pattern, times the largest change of the bilinear texture
    from one texel to the next."""
    jump = max(np.abs(np.diff(texture, axis=0)).max(), np.abs(np.diff(texture, axis=1)).max())
    return float(8 * 2.0**-24 * max(texture.shape) * jump)


@pytest.mark.parametrize("stack", ["solid", "tank"])
def test_pattern_lookup_is_the_vertical_ray_trace(stack: str) -> None:
    """The pattern's emitter evaluated at (x, y) reads what a vertical ray through the whole
    scene reads, to the float32 uv round-off: over the footprint, next to its walls (a
    solid's, the tank's glass plate) and beyond the pattern's edge (no radiance)."""
    data = small_scene_dict(WAVE, resolution=64)
    if stack == "tank":
        data["interface"] = {**WAVE, "mean_height_mm": 17.9}
        data["stack"] = {"kind": "tank", "index": 1.33, "air_gap_mm": 7.6,
                         "glass_thickness_mm": 5.0, "glass_index": 1.52,
                         "footprint_mm": [30.0, 30.0]}
    scene = scene_from_dict(data)
    texture = scene.pattern.rasterize(scene.texel_mm)
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=scene.render.mesh_tolerance_mm)
    mi_scene = build_scene(texture, scene.pattern.size_mm, parts=parts)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-22.0, 22.0, (2, 200_000)).astype(np.float32)  # the pattern: +-20 mm
    edge = np.linspace(-16.0, 16.0, 1001, dtype=np.float32)  # along the walls, at +-15 mm
    x = np.concatenate([x, edge, edge, np.full_like(edge, 15.0), np.full_like(edge, -15.0)])
    y = np.concatenate([y, np.full_like(edge, 15.0), np.full_like(edge, -15.0), edge, edge])
    expected = np.asarray(tracer._trace(mi_scene, _vertical_rays(x, y, 0.0), 1)[0])
    mi = mitsuba()
    got = np.asarray(tracer._pattern_radiance(tracer._pattern_shape(mi_scene, 0.0),
                                              mi.Float(x), mi.Float(y)))
    outside = (np.abs(x) > 20.0) | (np.abs(y) > 20.0)
    assert (expected[outside] == 0).all() and (got[outside] == 0).all()
    assert (expected[~outside] > 0).any()
    diff = np.abs(got - expected)
    assert diff.max() <= _uv_bound(texture), (diff.max(), _uv_bound(texture))
    assert np.mean(diff == 0) > 0.5  # mostly the same bits


def test_interpolated_image_reads_the_pattern_as_vertical_rays(
    wave_images: dict[str, object], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The interpolated image whose samples read the pattern by the emitter at their landing
    points is the one whose samples trace vertical rays onto it through the whole scene, to
    the uv round-off (a pixel's mean of samples within the bound of each)."""
    mi_scene = wave_images["mi_scene"]
    scene = wave_images["scene"]
    texture = scene.pattern.rasterize(scene.texel_mm)  # type: ignore[attr-defined]
    kw = {"spp": 16, "seed": 0, "max_depth": 12, "start_z_mm": 20.0,
          "landing_tolerance_px": LANDING_TOLERANCE_PX}
    monkeypatch.setattr(tracer, "_pattern_radiance", lambda shape, x, y: tracer._trace(
        mi_scene, _vertical_rays(x, y, 0.0), 1)[0])
    by_rays = render_geometric(mi_scene, wave_images["camera"], **kw)
    fast = wave_images["fast"]
    assert not fast["traced"].all()  # type: ignore[index]
    ring = fast["traced"]  # type: ignore[index]
    assert np.array_equal(by_rays["image"][ring], fast["image"][ring])  # type: ignore[index]
    diff = np.abs(by_rays["image"] - fast["image"])  # type: ignore[index,operator]
    assert 0 < diff.max() <= _uv_bound(texture), diff.max()


def test_pattern_lookup_needs_one_level_pattern_where_given() -> None:
    mi = mitsuba()
    with pytest.raises(ValueError, match="0 emitter shapes"):
        tracer._pattern_shape(mi.load_dict({"type": "scene"}), 0.0)
    texture = np.ones((8, 8), dtype=np.float32)
    level = build_scene(texture, (10.0, 10.0), pattern_z_mm=2.0)
    assert tracer._pattern_shape(level, 2.0) is not None
    with pytest.raises(ValueError, match=r"not level at z = 0\.0 mm"):
        tracer._pattern_shape(level, 0.0)
    tilted = load_scene_dict(scene_dict(texture, (10.0, 10.0), pattern_tilt_deg=3.0))
    with pytest.raises(ValueError, match="not level"):
        tracer._pattern_shape(tilted, 0.0)
