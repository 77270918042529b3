"""Rendered scenes: calibration marker orientation, waves, the tank, physical mode, sensor match."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from fslab.render.backend import mitsuba
from fslab.render.mitsuba_scene import perspective_sensor
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import load_run
from tests.render._scenes import small_scene, small_scene_dict

WAVE = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.5, "wavelength_mm": 10.0}


def _blobs(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroids (u, v) and areas of the dark blobs of a target image."""
    labels, n = ndimage.label(image < 0.5)
    idx = np.arange(1, n + 1)
    area = ndimage.sum(np.ones_like(image), labels, idx)
    # Weighted centroid over the blob grown by 2 px, so that the grey edge pixels count in
    # full (a centroid cut at the threshold is biased by up to ~0.05 px).
    grown = ndimage.grey_dilation(labels, size=(5, 5))
    cy, cx = np.array(ndimage.center_of_mass(1.0 - image, grown, idx)).T
    return np.column_stack([cx, cy]), area


@pytest.mark.parametrize("camera", ["vertical", "left"])
def test_calibration_target_orientation_and_position(tmp_path, camera: str) -> None:
    """The origin dot is where the camera model projects (0, 0), the +x marker at +x."""
    scene = small_scene({"kind": "flat", "height_mm": 5.0}, spp=16)
    out = render_run(scene, tmp_path / "cal", cameras=[camera], images=["calib_z0", "calib_z1"],
                     progress=False, check_mesh=False)
    run = load_run(out)
    cam = run.cameras[camera]
    for name, z in zip(("calib_z0", "calib_z1"), scene.calibration.plane_heights_mm[:2],
                       strict=True):
        centres, area = _blobs(run.image(camera, name))
        order = np.argsort(area)[::-1]
        origin, xmark = centres[order[0]], centres[order[1]]
        expected0 = cam.project([0.0, 0.0, z])
        expected1 = cam.project([scene.calibration.pitch_mm, 0.0, z])
        # 16 spp: the pixel integral of a dot edge is good to ~1/16 of an edge pixel, which
        # moves an 8-16 px blob's centroid by ~0.003 px (measured); 0.01 px leaves margin
        np.testing.assert_allclose(origin, expected0, atol=0.01)
        np.testing.assert_allclose(xmark, expected1, atol=0.01)
        assert area[order[0]] > 3 * np.median(area)  # the doubled origin dot


def test_wave_mesh_render_matches_analytic_trace(tmp_path) -> None:
    """Mesh render vs float64 analytic trace of the same wave, vertical and tilted."""
    scene = small_scene(WAVE, angles=(-15.0, 15.0))
    out = render_run(scene, tmp_path / "wave", cameras=["vertical", "right"],
                     images=["measurement"], progress=False)
    checks = load_run(out).manifest.mesh_check
    for cam in ("vertical", "right"):
        c = checks[cam]
        assert c.pixels_compared > 0.95 * 192 * 192
        # mesh tolerance 2e-4 mm in height; slope error of the tessellation with analytic
        # vertex normals -> landing error ~ h * dslope * (1 - 1/n): < 0.01 px at 0.1 mm/px
        assert c.p99_px < 0.01, c
        assert c.pixels_over_0p01px < 0.01 * c.pixels_compared, c
    mesh = load_run(out).manifest.mesh["cosine"]
    assert mesh["max_height_error_mm"] <= 2e-4


def test_tank_stack_matches_analytic_trace(tmp_path) -> None:
    """Air gap + glass + water: the layered mesh render agrees with the layered trace."""
    data = small_scene_dict({"kind": "flat", "height_mm": 17.9}, index=1.33)
    data["stack"] = {"kind": "tank", "index": 1.33, "air_gap_mm": 7.6, "glass_thickness_mm": 5.0,
                     "glass_index": 1.52, "footprint_mm": [40.0, 40.0]}
    scene = scene_from_dict(data)
    out = render_run(scene, tmp_path / "tank", cameras=["right"], images=["measurement"],
                     progress=False)
    run = load_run(out)
    c = run.manifest.mesh_check["right"]
    assert c.p99_px < 1e-3, c
    t = run.truth("right")
    # closed form for three flat layers: sum of h_k tan(theta_k) against the no-interface ray
    cam = run.cameras["right"]
    d = cam.ray_directions(cam.cx_px, cam.cy_px)
    s = np.hypot(d[0], d[1])
    tan = [np.tan(np.arcsin(s / n)) for n in (1.33, 1.52, 1.0)]
    shift = 5.3 * tan[0] + 5.0 * tan[1] + 7.6 * tan[2] - 17.9 * np.tan(np.arcsin(s))
    mid = cam.height_px // 2
    dx = t.landing_mm[mid, mid, 0] - t.landing_flat_mm[mid, mid, 0]
    assert dx == pytest.approx(-shift, abs=1e-3)  # pixel centre vs image centre: 0.5 px apart


def test_mitsuba_sensor_matches_camera_model() -> None:
    """The physical-mode Mitsuba sensor shoots the same rays as the pinhole model."""
    mi = mitsuba()
    scene = small_scene({"kind": "flat", "height_mm": 5.0})
    cam = scene.cameras.cameras(["right"])["right"]
    sensor = mi.load_dict(perspective_sensor(cam, spp=1, seed=0))
    u = np.array([0.0, 17.0, 95.5, 191.0])
    v = np.array([0.0, 140.0, 95.5, 3.0])
    # Mitsuba's film position of pixel centre (u, v) is ((u + 0.5) / W, (v + 0.5) / H)
    pos = mi.Point2f((u + 0.5) / cam.width_px, (v + 0.5) / cam.height_px)
    ray, _ = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5, 0.5))
    got = np.array([np.asarray(ray.d.x), np.asarray(ray.d.y), np.asarray(ray.d.z)]).T
    np.testing.assert_allclose(got, cam.ray_directions(u, v), atol=2e-6)


def test_physical_mode_renders_noisy_dots(tmp_path) -> None:
    data = small_scene_dict({"kind": "flat", "height_mm": 5.0}, spp=16)
    data["render"]["mode"] = "physical"
    scene = scene_from_dict(data)
    out = render_run(scene, tmp_path / "phys", cameras=["vertical"],
                     images=["reference", "measurement"], progress=False, check_mesh=False)
    run = load_run(out)
    dn = run.image("vertical", "measurement", fmt="tif")
    assert dn.dtype == np.uint16 and dn.max() <= 2**12 - 1
    ref = run.image("vertical", "reference")
    meas = run.image("vertical", "measurement")
    # dots (open, ~0.8 of full scale after exposure) and black background both present
    assert np.percentile(ref, 95) > 0.6 and np.percentile(ref, 5) < 0.05
    # Fresnel: one air/solid face transmits 1 - ((n - 1)/(n + 1))^2 = 0.96 at n = 1.5 near
    # normal incidence; the mean over 37 000 pixels carries < 0.5 % Monte-Carlo noise
    t_expected = 1 - ((1.5 - 1) / (1.5 + 1)) ** 2
    assert meas.mean() / ref.mean() == pytest.approx(t_expected, abs=0.01)


def test_user_height_map_scene_renders(tmp_path) -> None:
    """A .npy height map next to a scene file (relative path) renders and agrees with its
    own analytic (spline) trace."""
    from fslab.render.scene import load_scene

    x = np.linspace(-25, 25, 201)
    xx, yy = np.meshgrid(x, x)
    np.save(tmp_path / "bump.npy", 8.0 + 0.4 * np.exp(-(xx**2 + yy**2) / 40.0))
    data = small_scene_dict({"kind": "flat", "height_mm": 5.0})
    lines = ['name = "bump"', "[interface]", 'kind = "heightmap"', 'path = "bump.npy"',
             "extent_mm = [-25.0, 25.0, -25.0, 25.0]"]
    for section in ("stack", "pattern", "calibration", "cameras", "render"):
        lines.append(f"[{section}]")
        for key, value in data[section].items():
            lines.append(f"{key} = {value!r}".replace("'", '"'))
    (tmp_path / "bump.toml").write_text("\n".join(lines) + "\n")
    scene = load_scene(tmp_path / "bump.toml")
    assert scene.interface.height_mm(0.0, 0.0) == pytest.approx(8.4, abs=1e-3)
    out = render_run(scene, tmp_path / "run", cameras=["right"], images=["measurement"],
                     progress=False)
    c = load_run(out).manifest.mesh_check["right"]
    assert c.p99_px < 0.01, c


def test_thin_lens_focused_on_the_pattern(tmp_path) -> None:
    """Physical mode with the f/11 thin lens focused on the pattern: as sharp as the pinhole
    where the pattern is in focus (vertical camera), and the aperture is the lens's f / 2N."""
    data = small_scene_dict({"kind": "flat", "height_mm": 5.0}, spp=32, resolution=96)
    data["render"]["mode"] = "physical"
    data["sensor"] = {"read_noise_e": 0.0, "full_well_e": 1e6}
    images = {}
    for lens in ("pinhole", "thinlens"):
        data["cameras"]["lens"] = lens
        out = render_run(scene_from_dict(data), tmp_path / lens, cameras=["vertical"],
                         images=["reference"], progress=False, check_mesh=False)
        images[lens] = load_run(out).image("vertical", "reference")
    a, b = images["pinhole"], images["thinlens"]
    # in-focus plane: the blur circle is 0 on the axis and < 0.05 px at the field edge
    # (depth variation of a flat pattern seen straight on), so the images agree up to noise
    assert np.corrcoef(a.ravel(), b.ravel())[0, 1] > 0.97
    assert b.mean() == pytest.approx(a.mean(), rel=0.02)
    cam = scene_from_dict(data).cameras
    sensor = perspective_sensor(cam.cameras(["vertical"])["vertical"], spp=4, seed=0,
                                aperture_radius_mm=cam.focal_length_mm / (2 * cam.f_number),
                                focus_distance_mm=cam.distance_mm)
    assert sensor["type"] == "thinlens"
    assert sensor["aperture_radius"] == pytest.approx(200.0 / 22.0)


def _disc_kernel(diameter_px: float) -> np.ndarray:
    """A uniform disc's area per pixel (8 x 8 supersampled), normalised."""
    r = diameter_px / 2
    k = int(np.ceil(r)) + 1
    yy, xx = np.mgrid[-k:k + 1, -k:k + 1]
    sub = (np.arange(8) + 0.5) / 8 - 0.5
    disc = sum(((xx + dx) ** 2 + (yy + dy) ** 2 <= r * r).astype(np.float64)
               for dy in sub for dx in sub)
    return np.asarray(disc / disc.sum())


def test_a_lens_focused_off_the_pattern_blurs_it_by_its_circle(tmp_path) -> None:
    """Focused dF = 100 mm beyond the pattern (D = 1600 mm, f/11: a = 9.09 mm), a pattern
    point is a disc of 2 a dF / D = 1.14 mm on the focus plane, f_px / (D + dF) px per mm
    there (5.35 px at this scene's 0.2 mm/px): the defocused image is the focused one
    convolved with that disc, better than with one 10 % smaller or larger."""
    import cv2

    data = small_scene_dict({"kind": "flat", "height_mm": 5.0}, spp=128, resolution=96)
    data["render"]["mode"] = "physical"
    data["cameras"]["lens"] = "thinlens"
    data["sensor"] = {"read_noise_e": 0.0, "full_well_e": 1e7, "bit_depth": 16}
    images = {}
    for name, focus in (("sharp", 0.0), ("defocused", 100.0)):
        data["imperfections"] = {"focus_error_mm": focus}
        out = render_run(scene_from_dict(data), tmp_path / name, cameras=["vertical"],
                         images=["reference"], progress=False, check_mesh=False)
        images[name] = np.asarray(load_run(out).image("vertical", "reference"), np.float64)
    scene = scene_from_dict(data)
    cam = scene.cameras.cameras(["vertical"])["vertical"]
    a = scene.cameras.focal_length_mm / (2 * scene.cameras.f_number)
    diameter_px = 2 * a * 100.0 / 1600.0 * cam.fx_px / 1700.0
    inner = (slice(12, -12), slice(12, -12))

    def miss(d: float) -> float:
        blurred = cv2.filter2D(images["sharp"], -1, _disc_kernel(d),
                               borderType=cv2.BORDER_REFLECT)
        return float(np.std((images["defocused"] - blurred)[inner]))

    change = float(np.std((images["defocused"] - images["sharp"])[inner]))
    # measured at 256 samples per pixel: 0.0215 at the predicted 5.35 px (the two images'
    # sampling noise: two seeds of the sharp one differ by 0.019), 0.023 at 5.0 and 5.7
    # px, 0.030 and 0.034 at 4.5 and 6.5, against a change of 0.27
    assert miss(diameter_px) < min(miss(0.9 * diameter_px), miss(1.1 * diameter_px))
    assert miss(diameter_px) < 0.15 * change
    data["cameras"]["lens"] = "pinhole"
    with pytest.raises(ValueError, match=r"focus_error_mm: a lens focused off the pattern"):
        scene_from_dict(data)
