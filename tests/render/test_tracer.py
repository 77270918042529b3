"""Geometric-mode sampling: landing points interpolated between the traced pixel corners."""

from __future__ import annotations

import numpy as np
import pytest

from fslab.render.mitsuba_scene import build_scene, mesh_parts
from fslab.render.tracer import (
    LANDING_TOLERANCE_PX,
    MIN_INTERPOLATED_SPP,
    interpolable_pixels,
    render_geometric,
)
from tests.render._scenes import small_scene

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
