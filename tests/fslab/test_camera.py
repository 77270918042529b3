"""Pinhole camera model: projection, rays and conventions."""

from __future__ import annotations

import numpy as np
import pytest

from fslab.camera import PinholeCamera, look_at_rotation


def _camera(angle_deg: float = 0.0, n: int = 64) -> PinholeCamera:
    a = np.radians(angle_deg)
    centre = 1600.0 * np.array([np.sin(a), 0.0, np.cos(a)])
    return PinholeCamera(
        name="c", width_px=n, height_px=n, fx_px=30000.0, fy_px=30000.0,
        cx_px=(n - 1) / 2, cy_px=(n - 1) / 2,
        rotation=look_at_rotation(centre, np.zeros(3), (0.0, 1.0, 0.0)), centre_mm=centre,
    )


def test_vertical_camera_sees_a_map() -> None:
    cam = _camera()
    u0, v0 = cam.project([0.0, 0.0, 0.0])
    u1, v1 = cam.project([1.0, 0.0, 0.0])
    u2, v2 = cam.project([0.0, 1.0, 0.0])
    assert (u0, v0) == pytest.approx(((64 - 1) / 2, (64 - 1) / 2))
    assert u1 > u0 and v1 == pytest.approx(v0)  # +x to the right
    assert v2 < v0 and u2 == pytest.approx(u0)  # +y up


def test_project_inverts_rays(rng: np.random.Generator) -> None:
    cam = _camera(17.0)
    u = rng.uniform(0, 63, 50)
    v = rng.uniform(0, 63, 50)
    z = rng.uniform(-5, 30, 50)
    xy = np.stack([cam.intersect_plane(ui, vi, zi) for ui, vi, zi in zip(u, v, z, strict=True)])
    back = cam.project(np.column_stack([xy, z]))
    np.testing.assert_allclose(back, np.column_stack([u, v]), atol=1e-8)


@pytest.mark.parametrize("k1, k2", [(-20.0, 0.0), (20.0, -5000.0)])
def test_a_distorted_lens_projects_its_rays_back(rng: np.random.Generator, k1: float,
                                                 k2: float) -> None:
    """With radial distortion the rays and the projection stay inverse to round-off, and
    a pixel at normalised radius r_d sees the ideal direction at r with r (1 + k1 r^2
    + k2 r^4) = r_d (OpenCV's model, here 2 % at the corner)."""
    import dataclasses

    cam = dataclasses.replace(_camera(17.0), k1=k1, k2=k2)
    assert cam.distorted and not _camera().distorted
    u, v = rng.uniform(0, 63, 50), rng.uniform(0, 63, 50)
    xy = cam.intersect_plane(u, v, 3.0)
    back = cam.project(np.column_stack([xy, np.full(50, 3.0)]))
    np.testing.assert_allclose(back, np.column_stack([u, v]), atol=1e-8)
    d = cam.ray_directions(0.0, 0.0) @ cam.rotation.T  # the corner pixel, camera frame
    r = float(np.hypot(d[0], d[1]) / d[2])
    r_d = float(np.hypot(31.5, 31.5) / 30000.0)
    assert r * (1 + k1 * r**2 + k2 * r**4) == pytest.approx(r_d, rel=1e-12)
    back_cam = PinholeCamera.from_dict(cam.to_dict())
    assert (back_cam.k1, back_cam.k2) == (k1, k2)
    assert "radial_distortion_k1_k2" not in _camera().to_dict()


def test_angle_sign_convention() -> None:
    cam = _camera(10.0)
    assert cam.centre_mm[0] > 0
    assert cam.angle_deg == pytest.approx(10.0)
    assert _camera(-23.5).angle_deg == pytest.approx(-23.5)


def test_dict_round_trip() -> None:
    cam = _camera(5.0)
    back = PinholeCamera.from_dict(cam.to_dict())
    np.testing.assert_allclose(back.intrinsics, cam.intrinsics)
    np.testing.assert_allclose(back.rotation, cam.rotation)
    np.testing.assert_allclose(back.centre_mm, cam.centre_mm)


def test_bad_rotation_rejected() -> None:
    with pytest.raises(ValueError, match="rotation"):
        PinholeCamera(name="x", width_px=8, height_px=8, fx_px=1, fy_px=1, cx_px=0, cy_px=0,
                      rotation=np.ones((3, 3)), centre_mm=np.zeros(3))
