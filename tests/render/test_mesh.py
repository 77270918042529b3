"""Tests for fslab.render.mesh: slab and plate meshes for the renderer."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fslab.render.mesh import (
    MAX_VERTICES_PER_SIDE,
    MeshPart,
    build_plate,
    build_slab,
    grid_shape,
    mesh_error,
    to_trimesh,
)
from fslab.render.surfaces import CircularRipple, Cosine, Flat, SphericalCap, Surface

WAVE = Cosine(20.0, 0.5, 20.0)  # the thesis Plexiglas wave, OrX


def _cosine_volume(s: Cosine, fx: float, fy: float) -> float:
    """∫∫ h over the centred fx × fy footprint (phase 0): separable sin/cos integrals."""
    th = math.radians(s.orientation_deg)
    a, b = s.wavenumber_per_mm * math.cos(th), s.wavenumber_per_mm * math.sin(th)

    def half_int(k: float, half: float) -> float:
        return 2 * half if k == 0 else 2 * math.sin(k * half) / k

    # cos(ax + by) = cos ax cos by − sin ax sin by; the sin terms are odd and vanish.
    return s.mean_height_mm * fx * fy + s.amplitude_mm * half_int(a, fx / 2) * half_int(b, fy / 2)


@pytest.mark.parametrize(
    ("surface", "footprint"),
    [
        (Flat(12.7), (30.0, 20.0)),
        (Cosine(20.0, 0.5, 20.0), (40.0, 20.0)),
        (Cosine(10.0, 0.5, 20.0, orientation_deg=30.0), (30.0, 24.0)),
    ],
)
def test_closed_slab_is_watertight_with_the_right_volume(
    surface: Surface, footprint: tuple[float, float]
) -> None:
    tol = 1e-4
    parts = build_slab(surface, footprint_mm=footprint, max_height_error_mm=tol, closed_bottom=True)
    assert set(parts) == {"top", "walls", "bottom"}
    tm = to_trimesh(parts)
    assert tm.is_watertight and tm.is_winding_consistent
    area = footprint[0] * footprint[1]
    if isinstance(surface, Cosine):
        exact = _cosine_volume(surface, *footprint)
    else:
        exact = surface.mean_height_mm * area
    assert tm.volume > 0
    # The volume is ∫ of the piecewise-linear top, within max error × area of ∫ h.
    assert tm.volume == pytest.approx(exact, abs=tol * area)
    if isinstance(surface, Flat):
        assert tm.volume == pytest.approx(exact, rel=1e-12)


def test_open_slab_is_the_default_and_has_no_face_on_the_pattern() -> None:
    parts = build_slab(WAVE, footprint_mm=(20.0, 20.0), spacing_mm=1.0)
    assert set(parts) == {"top", "walls"}
    tm = to_trimesh(parts)
    assert not tm.is_watertight
    # No triangle lies in the pattern plane; the walls only touch it along their bottom edge.
    for part in parts.values():
        tri_z = part.vertices_mm[part.faces][:, :, 2]
        assert np.all(tri_z.max(axis=1) > 0.05)


@pytest.mark.parametrize("closed", [False, True])
def test_normals_point_outward(closed: bool) -> None:
    s = Cosine(20.0, 0.5, 20.0, orientation_deg=40.0)
    parts = build_slab(s, footprint_mm=(20.0, 16.0), spacing_mm=1.0, closed_bottom=closed)
    centre = np.array([0.0, 0.0, 10.0])
    for name, part in parts.items():
        fn = part.face_normals
        np.testing.assert_allclose(np.linalg.norm(part.normals, axis=1), 1.0)
        if name == "top":
            assert np.all(fn[:, 2] > 0) and np.all(part.normals[:, 2] > 0)
            continue
        centroid = part.vertices_mm[part.faces].mean(axis=1)
        assert np.all(np.einsum("ij,ij->i", fn, centroid - centre) > 0)
        # Split vertices: every vertex of a wall/bottom face carries that face's normal.
        for k in range(3):
            np.testing.assert_allclose(part.normals[part.faces[:, k]], fn, atol=1e-12)


def test_walls_close_the_top_edge_exactly() -> None:
    parts = build_slab(WAVE, footprint_mm=(20.0, 10.0), spacing_mm=0.7, bottom_z_mm=-1.0)
    top, walls = parts["top"], parts["walls"]
    top_edge = {tuple(v) for v in top.vertices_mm if abs(v[0]) == 10.0 or abs(v[1]) == 5.0}
    wall_top = {tuple(v) for v in walls.vertices_mm if v[2] != -1.0}
    assert wall_top == top_edge  # bit-identical positions, so merging closes the mesh
    assert np.min(walls.vertices_mm[:, 2]) == -1.0
    assert top.faces.dtype == walls.faces.dtype == np.int32
    assert top.vertices_mm.dtype == np.float64


def test_top_vertex_normals_are_the_analytic_normals() -> None:
    s = CircularRipple(10.0, 0.5, 20.0, center_x_mm=3.0, envelope_mm=30.0)
    top = build_slab(s, footprint_mm=(30.0, 30.0), spacing_mm=0.5)["top"]
    v = top.vertices_mm
    gx, gy = s.gradient(v[:, 0], v[:, 1])
    np.testing.assert_array_equal(top.normals, s.normal(v[:, 0], v[:, 1]))
    np.testing.assert_allclose(top.normals[:, 0] / top.normals[:, 2], -gx, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(top.normals[:, 1] / top.normals[:, 2], -gy, rtol=1e-14, atol=1e-15)
    np.testing.assert_array_equal(v[:, 2], s.height_mm(v[:, 0], v[:, 1]))


def test_grid_shape_meets_the_bound_with_the_fewest_vertices() -> None:
    tol, fp = 1e-4, (100.0, 60.0)
    m = WAVE.curvature_bound_per_mm(fp)
    nx, ny = grid_shape(WAVE, footprint_mm=fp, max_height_error_mm=tol)
    dx, dy = fp[0] / (nx - 1), fp[1] / (ny - 1)
    assert m * (dx**2 + dy**2) / 8 <= tol
    # One vertex fewer per side would break the square-cell rule Δ <= 2 √(tol / M).
    assert fp[0] / (nx - 2) > 2 * math.sqrt(tol / m)
    assert fp[1] / (ny - 2) > 2 * math.sqrt(tol / m)
    assert grid_shape(Flat(5.0), footprint_mm=fp) == (2, 2)
    assert grid_shape(WAVE, footprint_mm=(10.0, 4.0), spacing_mm=1.0) == (11, 5)
    assert grid_shape(WAVE, footprint_mm=(10.0, 4.0), spacing_mm=0.99) == (12, 6)


def test_mesh_error_meets_the_tolerance() -> None:
    s = Cosine(20.0, 0.5, 20.0, orientation_deg=45.0)  # the diagonal-aligned worst case
    tol = 1e-4
    top = build_slab(s, footprint_mm=(20.0, 20.0), max_height_error_mm=tol)["top"]
    err = mesh_error(s, top, samples_per_triangle=7)
    assert err["max_height_error_mm"] <= tol
    assert err["max_height_error_mm"] >= 0.5 * tol  # the bound is not loose by more than 2×
    assert 0 < err["rms_height_error_mm"] < err["max_height_error_mm"]
    assert err["max_normal_error_deg"] < 0.01
    assert err["samples"] == 7 * len(top.faces)


def test_mesh_error_scales_with_spacing_squared() -> None:
    # Linear interpolation of A cos(kx) over a cell of width Δ errs by at most
    # A (1 − cos(kΔ/2)) = A (kΔ)²/8 · (1 − (kΔ)²/48 + …); between Δ = 1 and 0.5 mm
    # (kΔ = 0.31, 0.16) the ratio is 4 · (1 − 0.15 %), and the sampled points sit
    # within Δ/2 of a crest, which changes the max by at most 1 − cos(kΔ/2) = 1.2 %.
    # So the ratio must be 4 within 2 %; 5 % leaves room.
    errs = []
    for spacing in (1.0, 0.5):
        top = build_slab(WAVE, footprint_mm=(20.0, 10.0), spacing_mm=spacing)["top"]
        errs.append(mesh_error(WAVE, top))
    ratio = errs[0]["max_height_error_mm"] / errs[1]["max_height_error_mm"]
    assert ratio == pytest.approx(4.0, rel=0.05)
    rms_ratio = errs[0]["rms_height_error_mm"] / errs[1]["rms_height_error_mm"]
    assert rms_ratio == pytest.approx(4.0, rel=0.05)


def test_mesh_error_rejects_bad_sampling() -> None:
    top = build_slab(WAVE, footprint_mm=(4.0, 4.0), spacing_mm=1.0)["top"]
    with pytest.raises(ValueError, match=r"mesh_error\.samples_per_triangle=5 .* 1, 4, 7"):
        mesh_error(WAVE, top, samples_per_triangle=5)  # type: ignore[arg-type]


def test_pierced_slab_raises() -> None:
    low = Cosine(0.5, 0.48, 20.0)
    with pytest.raises(ValueError, match=r"interface Cosine\(.*pierces the slab bottom.*0\.02"):
        build_slab(low, footprint_mm=(20.0, 20.0), spacing_mm=1.0)
    with pytest.raises(ValueError, match=r"pierces"):
        build_slab(Flat(5.0), bottom_z_mm=4.96)
    build_slab(Flat(5.0), bottom_z_mm=4.9)  # 0.1 mm clearance is fine
    cap = SphericalCap(5.0, focal_length_mm=300.0)  # sag at the corners of 100 × 100: 17.7 mm
    with pytest.raises(ValueError, match=r"SphericalCap.*pierces.*-12\.7"):
        build_slab(cap, spacing_mm=5.0)


def test_vertex_count_cap_raises() -> None:
    with pytest.raises(ValueError, match=rf"above the {MAX_VERTICES_PER_SIDE} × .* cap"):
        build_slab(WAVE, max_height_error_mm=1e-8)
    with pytest.raises(ValueError, match=r"spacing_mm=0\.01 mm needs a 10001 × 10001"):
        build_slab(WAVE, spacing_mm=0.01)


def test_kinked_surface_needs_explicit_spacing() -> None:
    cone = CircularRipple(10.0, 0.5, 20.0, phase_deg=45.0)
    with pytest.raises(ValueError, match=r"unbounded curvature .* pass spacing_mm"):
        build_slab(cone, footprint_mm=(10.0, 10.0))
    parts = build_slab(cone, footprint_mm=(10.0, 10.0), spacing_mm=0.5)
    assert len(parts["top"].vertices_mm) == 21 * 21


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"footprint_mm": (0.0, 10.0)}, r"build_slab\.footprint_mm=.* > 0 mm"),
        ({"spacing_mm": -1.0}, r"build_slab\.spacing_mm=-1\.0 .* > 0 mm"),
        ({"max_height_error_mm": 0.0}, r"build_slab\.max_height_error_mm=0\.0 .* > 0 mm"),
        ({"bottom_z_mm": math.inf}, r"build_slab\.bottom_z_mm=inf .* finite"),
    ],
)
def test_build_slab_bad_arguments(kwargs: dict[str, object], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        build_slab(WAVE, **kwargs)  # type: ignore[arg-type]


def test_plate_parts_watertight_and_normals() -> None:
    parts = build_plate(7.6, 12.6, footprint_mm=(120.0, 100.0))
    assert set(parts) == {"top", "walls", "bottom"}
    tm = to_trimesh(parts)
    assert tm.is_watertight
    assert tm.volume == pytest.approx(5.0 * 120.0 * 100.0, rel=1e-12)
    np.testing.assert_array_equal(parts["top"].face_normals, [[0, 0, 1]] * 2)
    np.testing.assert_array_equal(parts["bottom"].face_normals, [[0, 0, -1]] * 2)
    np.testing.assert_array_equal(parts["top"].normals[:, 2], 1.0)
    np.testing.assert_array_equal(parts["bottom"].normals[:, 2], -1.0)
    walls = parts["walls"]
    assert len(walls.vertices_mm) == 16 and len(walls.faces) == 8
    centroid = walls.vertices_mm[walls.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", walls.face_normals, centroid) > 0)
    with pytest.raises(ValueError, match=r"build_plate\.z_top_mm=1\.0 .* > z_bottom_mm=2\.0"):
        build_plate(2.0, 1.0)


def test_mesh_part_validates_shapes() -> None:
    v = np.zeros((3, 3))
    with pytest.raises(ValueError, match=r"MeshPart\.faces holds indices 0\.\.3"):
        MeshPart("x", v, np.array([[0, 1, 3]]), v)
    with pytest.raises(ValueError, match=r"MeshPart\.normals has shape \(2, 3\)"):
        MeshPart("x", v, np.array([[0, 1, 2]]), np.zeros((2, 3)))
    part = MeshPart("x", v, np.array([[0, 1, 2]]), v)
    assert part.faces.dtype == np.int32 and not part.vertices_mm.flags.writeable
