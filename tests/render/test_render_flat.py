"""Flat slab: truth vs closed-form Snell, mesh render vs truth, image shift vs truth."""

from __future__ import annotations

import numpy as np
import pytest

from fslab.render.run import render_run
from fslab.render.trace import trace_camera
from fslab.rundir import load_run
from tests.render._scenes import small_scene

THICKNESS_MM = 5.0
INDEX = 1.5


def _closed_form_landing(cam, h: float, n: float) -> np.ndarray:
    """Landing points through a flat slab of thickness h, index n, resting on z = 0.

    The ray meets z = h at P at incidence theta_i; inside, sin(theta_t) =
    sin(theta_i) / n; it lands h tan(theta_t) further along its horizontal
    direction.
    """
    u, v = cam.pixel_grid()
    d = cam.ray_directions(u, v)
    t = (h - cam.centre_mm[2]) / d[..., 2]
    p = cam.centre_mm[:2] + t[..., None] * d[..., :2]
    horiz = np.linalg.norm(d[..., :2], axis=-1)
    sin_i = horiz  # |d| = 1
    sin_t = sin_i / n
    tan_t = sin_t / np.sqrt(1 - sin_t**2)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(horiz[..., None] > 0, d[..., :2] / horiz[..., None], 0.0)
    return p + h * tan_t[..., None] * unit


@pytest.fixture(scope="module")
def flat_scene():
    return small_scene({"kind": "flat", "height_mm": THICKNESS_MM}, index=INDEX)


@pytest.fixture(scope="module")
def flat_run(flat_scene, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "flat"
    render_run(flat_scene, out, cameras=["vertical", "right"],
               images=["reference", "measurement"], progress=False)
    return load_run(out)


@pytest.mark.parametrize("camera", ["vertical", "right", "left"])
def test_truth_landing_matches_closed_form_snell(flat_scene, camera: str) -> None:
    cam = flat_scene.cameras.cameras([camera])[camera]
    truth = trace_camera(cam, flat_scene.interface, flat_scene.stack)
    expected = _closed_form_landing(cam, THICKNESS_MM, INDEX)
    valid = truth["valid"]
    assert valid.mean() > 0.99  # the 40 mm slab covers the 19.2 mm view
    # float64 Newton trace vs closed form: round-off only
    np.testing.assert_allclose(truth["landing_mm"][valid], expected[valid], atol=1e-9)
    # and the shift really is there: for a tilted camera about h (tan i - tan t) = 0.29 mm
    shift = truth["landing_mm"] - truth["landing_flat_mm"]
    if camera != "vertical":
        assert np.nanmedian(np.abs(shift[..., 0])) > 0.25


def test_mesh_render_landing_matches_truth(flat_run) -> None:
    for camera in ("vertical", "right"):
        check = flat_run.manifest.mesh_check[camera]
        assert check.pixels_compared > 0.99 * 192 * 192
        # Mitsuba traces in float32: at |p| ~ 20 mm, 1 ulp ~ 2e-6 mm; allow 1e-3 px (1e-4 mm)
        assert check.p99_px < 1e-3, check


def _best_offset(ref: np.ndarray, meas: np.ndarray, disp: np.ndarray, axis: int) -> float:
    """Extra shift (px) along ``axis`` that best aligns ref warped by the truth with meas."""
    from scipy.ndimage import map_coordinates

    h, w = meas.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    inner = (slice(16, -16), slice(16, -16))
    offsets = np.linspace(-0.1, 0.1, 9)
    rms = []
    for off in offsets:
        du = disp[..., 0] - (off if axis == 0 else 0.0)
        dv = disp[..., 1] - (off if axis == 1 else 0.0)
        warped = map_coordinates(ref, [v - dv, u - du], order=3, mode="nearest")
        rms.append(np.sqrt(np.mean((warped - meas)[inner] ** 2)))
    c2, c1, _ = np.polyfit(offsets, np.square(rms), 2)
    return float(-c1 / (2 * c2))


@pytest.mark.parametrize("camera", ["vertical", "right"])
def test_image_shift_matches_truth(flat_run, camera: str) -> None:
    """The reference image warped by the truth displacement reproduces the measurement.

    The residual of ``measurement(p) - reference(p - d(p))`` is minimal at zero
    extra offset: the dots moved in the rendered images by the truth shift.
    """
    ref = flat_run.image(camera, "reference").astype(np.float64)
    meas = flat_run.image(camera, "measurement").astype(np.float64)
    disp = flat_run.truth(camera).disp_px
    for axis in (0, 1):
        # 0.01 px: the residual is a parabola in the offset whose minimum is set by
        # cubic-interpolation error of 4-px dots, well below 0.01 px.
        assert abs(_best_offset(ref, meas, disp, axis)) < 0.01
    if camera == "right":
        # h (tan i - tan t) / (0.1 mm/px) = 2.9 px at 10 deg: a real shift
        assert np.nanmedian(disp[..., 0]) == pytest.approx(-2.94, abs=0.05)


def test_geometric_mode_is_deterministic(flat_scene, tmp_path) -> None:
    a = render_run(flat_scene, tmp_path / "a", cameras=["right"], images=["measurement"],
                   progress=False, previews=False, check_mesh=False)
    b = render_run(flat_scene, tmp_path / "b", cameras=["right"], images=["measurement"],
                   progress=False, previews=False, check_mesh=False)
    ia = load_run(a).image("right", "measurement")
    ib = load_run(b).image("right", "measurement")
    assert ia.std() > 0.1  # a real dot image
    assert np.array_equal(ia, ib)
    assert np.array_equal(load_run(a).image("right", "measurement", fmt="tif"),
                          load_run(b).image("right", "measurement", fmt="tif"))


def test_failed_render_leaves_nothing(flat_scene, tmp_path, monkeypatch) -> None:
    import fslab.render.truths as truths_mod

    def boom(*args, **kwargs):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(truths_mod, "trace_camera", boom)
    with pytest.raises(RuntimeError):
        render_run(flat_scene, tmp_path / "out", cameras=["vertical"], images=["reference"],
                   progress=False)
    assert list(tmp_path.iterdir()) == []
