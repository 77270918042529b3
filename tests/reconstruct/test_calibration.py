"""Calibration: dot detection, automatic grid indexing, Soloff / pinhole / exact mappings.

Rendered with the geometric tracer at 192 px, 0.1 mm/px (the small test scenes),
16 spp. The target is 7 x 7 dots of 0.7 mm at 2.5 mm pitch (the small scene's
default 4 mm pitch over 40 mm shows only 5 x 5 dots in the 19.2 mm view; it is
used for the partially visible case). Dots are 7 px across, markers 14 and
10.5 px; the second plane is at z = 1.87 mm (the thesis shift plate).
Measured centroid error against ``PinholeCamera.project``: 0.001 px RMS
(vertical), 0.003-0.004 px RMS, 0.0065 px max (cameras at +-20 deg).
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from fslab.camera import PinholeCamera, look_at_rotation
from fslab.reconstruct.calibration import (
    CalibrationError,
    CalibrationOptions,
    DotDetection,
    ExactMapping,
    PinholeMapping,
    SoloffMapping,
    TargetSpec,
    calibrate_camera,
    calibrate_planes,
    calibrate_run,
    detect_dots,
    image_to_object,
    index_grid,
    local_scale_mm_per_px,
    mapping_from_dict,
    soloff_terms,
)
from fslab.render.patterns import CalibrationTarget
from fslab.rundir import Run, load_run
from fslab.sections import CalibrationSetup

SHIFT_MM = 1.87
PITCH_MM = 2.5
DOT_MM = 0.7
TARGET = TargetSpec(rows=7, cols=7, pitch_mm=PITCH_MM, dot_diameter_mm=DOT_MM)
CAMERAS = ("vertical", "left", "right")


def _scene_dict(**kw):
    from tests.render._scenes import small_scene_dict

    d = small_scene_dict({"kind": "flat", "height_mm": 5.0}, angles=(-20.0, 20.0), spp=16, **kw)
    d["calibration"].update({"pitch_mm": PITCH_MM, "dot_diameter_mm": DOT_MM,
                             "size_mm": [20.0, 20.0], "shift_mm": SHIFT_MM})
    return d


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Run:
    from fslab.render.run import render_run
    from fslab.render.scene import scene_from_dict

    out = tmp_path_factory.mktemp("calib") / "run"
    render_run(scene_from_dict(_scene_dict()), out, images=["calib_z0", "calib_z1", "reference"],
               progress=False, previews=False, check_mesh=False)
    return load_run(out)


@pytest.fixture(scope="module")
def render_target():
    """``f(target, camera, z_mm) -> image``: the target alone at height z, 16 spp."""
    from fslab.render.backend import select_variant
    from fslab.render.mitsuba_scene import build_scene
    from fslab.render.tracer import render_geometric

    select_variant(None)
    # keyed by the target's value (a frozen dataclass): an id() would be reused by a new
    # target once the old one is freed, and hand it the old target's raster
    cache: dict[CalibrationTarget, np.ndarray] = {}

    def render(target: CalibrationTarget, camera: PinholeCamera, z_mm: float) -> np.ndarray:
        if target not in cache:
            cache[target] = target.rasterize(0.025)
        scene = build_scene(cache[target], target.size_mm, pattern_z_mm=z_mm)
        out = render_geometric(scene, camera, spp=16, seed=0, max_depth=8,
                               start_z_mm=z_mm + 5.0)
        return np.asarray(out["image"], dtype=np.float32)

    return render


def _camera(name: str, centre_mm, up, *, n: int = 192) -> PinholeCamera:
    c = np.asarray(centre_mm, dtype=np.float64)
    return PinholeCamera(name, n, n, 16000.0, 16000.0, (n - 1) / 2, (n - 1) / 2,
                         look_at_rotation(c, [0.0, 0.0, 0.0], up), c)


def _match_error(match, cam: PinholeCamera, z_mm: float) -> np.ndarray:
    """|detected - projected| (px) of each indexed dot at its lattice position."""
    return np.linalg.norm(match.image_px - cam.project(match.object_xyz_mm(z_mm)), axis=1)


def _probe_points(z_mm: float) -> np.ndarray:
    """Points between the dots and slightly outside the 15 mm grid (+-8.6 mm), (N, 3)."""
    g = np.linspace(-8.6, 8.6, 15) + 0.37  # never on a dot: 1.23 mm steps, offset
    xx, yy = np.meshgrid(g, g[::-1] - 0.2)
    return np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z_mm)])


def _u_zz_max(cam: PinholeCamera, pts: np.ndarray) -> float:
    """max |d^2 (u, v) / dz^2| (px/mm^2) of the exact camera (second difference)."""
    h = 0.5
    dz = np.array([0.0, 0.0, h])
    up, um = pts + dz, pts - dz
    d2 = (cam.project(up) - 2 * cam.project(pts) + cam.project(um)) / h**2
    return float(np.abs(d2).max())


# ----------------------------------------------------------------------------- handedness


def test_image_handedness_rule_for_cameras_above_the_target(rng) -> None:
    """e_x x e_y < 0 in (u, v) for any camera looking at the target's front (z up).

    Derivation: a camera looking straight down with up = +y maps +x to +u and
    +y to -v, so (1, 0) x (0, -1) = -1. Any rotation about the viewing axis or
    tilt that keeps the target's front in view is a continuous deformation
    that never makes the image of the lattice degenerate, so the sign stays.
    """
    for _ in range(200):
        tilt = np.radians(rng.uniform(0, 60))
        az = rng.uniform(0, 2 * np.pi)
        centre = 1600.0 * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az),
                                    np.cos(tilt)])
        roll = rng.uniform(0, 2 * np.pi)
        up = np.array([np.cos(roll), np.sin(roll), 0.3 * rng.standard_normal()])
        if np.linalg.norm(np.cross(up, centre)) < 1e-3 * np.linalg.norm(centre):
            continue
        cam = _camera("c", centre, up)
        o, ex, ey = cam.project([[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
        a, b = ex - o, ey - o
        assert a[0] * b[1] - a[1] * b[0] < 0
        # seen through a mirror (u flipped) the sign reverses
        assert -a[0] * b[1] + a[1] * b[0] > 0


# ----------------------------------------------------------------------------- detection


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("plane", ["calib_z0", "calib_z1"])
def test_detect_and_index_all_dots(run, camera: str, plane: str) -> None:
    cam = run.cameras[camera]
    z = 0.0 if plane == "calib_z0" else SHIFT_MM
    dots = detect_dots(run.image(camera, plane))
    assert len(dots) == 49
    match = index_grid(dots, TARGET)
    assert len(match) == 49 and match.n_outliers == 0
    assert {tuple(ij) for ij in match.indices} == {(i, j) for i in range(-3, 4)
                                                   for j in range(-3, 4)}
    np.testing.assert_array_equal(match.object_mm, match.indices * PITCH_MM)
    err = _match_error(match, cam, z)
    assert err.max() < 0.01, err.max()
    assert np.sqrt(np.mean(err**2)) < 0.006
    # markers: area ratios 4 and 2.25 (integrated darkness, not the threshold count)
    ordinary = np.median(dots.areas_px2)
    origin = match.dot_ids[np.all(match.indices == [0, 0], axis=1)][0]
    axis = match.dot_ids[np.all(match.indices == [1, 0], axis=1)][0]
    assert dots.areas_px2[origin] / ordinary == pytest.approx(4.0, rel=0.03)
    assert dots.areas_px2[axis] / ordinary == pytest.approx(2.25, rel=0.03)
    # the ordinary dot's area: pi (0.35 mm * 10 px/mm)^2 = 38.5 px^2 for the vertical camera
    if camera == "vertical":
        assert ordinary == pytest.approx(np.pi * 3.5**2, rel=0.01)


def test_detection_inverted_and_vignetted_images(run) -> None:
    cam = run.cameras["right"]
    img = run.image("right", "calib_z0").astype(np.float64)
    ref = index_grid(detect_dots(img), TARGET)
    # bright dots on a dark background
    inv = index_grid(detect_dots(1.0 - img, dark_dots=False), TARGET)
    np.testing.assert_allclose(inv.image_px, ref.image_px, atol=1e-9)
    # the centroid cut at the threshold (no growth) misses the anti-aliased rim
    cut = index_grid(detect_dots(img, grow_px=0), TARGET)
    assert _match_error(cut, cam, 0.0).max() > 0.03 > 0.01 > _match_error(ref, cam, 0.0).max()
    # the 16-bit TIFF (digital numbers 0..65535) as a camera delivers it
    tif = index_grid(detect_dots(run.image("right", "calib_z0", fmt="tif")), TARGET)
    np.testing.assert_allclose(tif.image_px, ref.image_px, atol=1e-4)
    # uneven illumination (0.35 .. 1.0 across the image) and an offset, adaptive threshold
    v, u = np.mgrid[0:192, 0:192]
    shade = 0.35 + 0.65 * np.exp(-((u - 40.0) ** 2 + (v - 150.0) ** 2) / (2 * 120.0**2))
    vig = index_grid(detect_dots(0.02 + img * shade, threshold="adaptive"), TARGET)
    assert len(vig) == 49
    assert _match_error(vig, cam, 0.0).max() < 0.02


def test_index_grid_rolled_and_mirrored_camera(render_target) -> None:
    """Camera tilted 25 deg toward -y and rolled 30 deg: indices from the marker, not the rows."""
    target = CalibrationTarget(size_mm=(20.0, 20.0), rows=7, cols=7, dot_diameter_mm=DOT_MM,
                               pitch_mm=PITCH_MM)
    a = np.radians(25.0)
    cam = _camera("rolled", [0.0, -1600 * np.sin(a), 1600 * np.cos(a)],
                  [np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0])
    img = render_target(target, cam, 0.0)
    match = index_grid(detect_dots(img), TARGET)
    assert len(match) >= 40  # corners leave the rotated view
    assert _match_error(match, cam, 0.0).max() < 0.01
    # mirrored image (u -> W - 1 - u): correct only with mirrored=True
    flipped = np.ascontiguousarray(img[:, ::-1])
    m2 = index_grid(detect_dots(flipped), TARGET, mirrored=True)
    truth = cam.project(m2.object_xyz_mm(0.0))
    truth[:, 0] = 191 - truth[:, 0]
    assert np.linalg.norm(m2.image_px - truth, axis=1).max() < 0.01
    m3 = index_grid(detect_dots(flipped), TARGET)  # wrong handedness: y indices reversed
    truth3 = cam.project(m3.object_xyz_mm(0.0))
    truth3[:, 0] = 191 - truth3[:, 0]
    assert np.median(np.linalg.norm(m3.image_px - truth3, axis=1)) > 10.0


def test_index_grid_target_larger_than_the_view(render_target) -> None:
    """A 9 x 9 target at 3.2 mm pitch (25.6 mm grid) in the 19.2 mm view: rows cut."""
    target = CalibrationTarget(size_mm=(40.0, 40.0), rows=9, cols=9, dot_diameter_mm=0.8,
                               pitch_mm=3.2)
    a = np.radians(20.0)
    cam = _camera("right", [1600 * np.sin(a), 0.0, 1600 * np.cos(a)], [0.0, 1.0, 0.0])
    img = render_target(target, cam, 0.0)
    dots = detect_dots(img)
    match = index_grid(dots, TargetSpec(rows=9, cols=9, pitch_mm=3.2, dot_diameter_mm=0.8))
    assert len(match) == len(dots) >= 20
    assert dots.n_rejected >= 1  # dots cut by the image border
    assert _match_error(match, cam, 0.0).max() < 0.01


def test_index_grid_without_marker_is_relative(render_target) -> None:
    target = CalibrationTarget(size_mm=(20.0, 20.0), rows=7, cols=7, dot_diameter_mm=DOT_MM,
                               pitch_mm=PITCH_MM, markers="none")
    cam = _camera("vertical", [0.0, 0.0, 1600.0], [0.0, 1.0, 0.0])
    dots = detect_dots(render_target(target, cam, 0.0))
    # the centre dot and +u as +x: the true frame for this view
    match = index_grid(dots, replace(TARGET, markers="none"))
    assert len(match) == 49
    assert _match_error(match, cam, 0.0).max() < 0.01


# ----------------------------------------------------------------------------- mappings


def _design(mp: SoloffMapping, xyz: np.ndarray) -> np.ndarray:
    p = (xyz - mp.offset_mm) / mp.scale_mm
    return np.stack([p[:, 0] ** a * p[:, 1] ** b * p[:, 2] ** c for a, b, c in mp.terms], axis=1)


@pytest.mark.parametrize("camera", CAMERAS)
def test_soloff_calibration_agrees_with_exact_camera(run, camera: str) -> None:
    """Tolerance = model error + the detection error carried into the fit.

    Model: Soloff's two-plane map is linear in z, the perspective map is not.
    Along z at fixed (x, y) the exact image moves on a curve with
    |d^2 uv/dz^2| = u_zz (about 2 f sin(a) cos(a) / D^2 = 4e-3 px/mm^2 at 20 deg,
    2e-5 vertical), so linear interpolation between the planes is off by
    u_zz |z (z - dz)| / 2: 1.8e-3 px at z = 0.9, 1.5e-3 at z = 2.2 and -0.3; the
    cubic in x, y is exact to 1e-6 px over this field (see the pure test).
    Data: the centroids are off by up to 0.0065 px (partly systematic, the
    same texel phases on both planes), which a smooth fit reproduces at most
    at that size inside the grid (0.006 px allowed), plus the random part
    amplified where the probe extrapolates past the outer dots (3 x the
    prediction standard deviation of the least-squares fit, 0.0025 px at
    the corners). Measured max |Soloff - exact| over x, y in +-9 mm (1.5 mm
    past the outer dots), z in -0.3..2.2 mm: 0.0033 px (vertical), 0.0068 /
    0.0091 px (left / right, at z = 2.2 and the extrapolated corner); inside
    the grid and between the planes 0.0014 / 0.0030 / 0.0030 px. The dz column
    of the jacobian at z = 0 is off by 5e-3 of 3.46 px/mm (0.15 %; the model
    part is cos(a) dz / D = 0.11 %).
    """
    cam = run.cameras[camera]
    res = calibrate_run(run, model="soloff", cameras=[camera])[camera]
    mp = res.mapping
    assert isinstance(mp, SoloffMapping) and mp.z_order == 1 and len(mp.terms) == 16
    assert len(res.planes) == 2 and all(len(p.match) == 49 for p in res.planes)
    assert res.residual_rms_px < 0.005 and res.residual_max_px < 0.01
    assert res.consistency_rms_px < 0.005
    obj = np.vstack([p.object_xyz_mm for p in res.planes])
    a = _design(mp, obj)
    cov = np.linalg.inv(a.T @ a)
    n, t = a.shape
    sigma = res.residual_rms_px / np.sqrt(2) * np.sqrt(n / (n - t))
    for z in (-0.3, 0.0, 0.9, SHIFT_MM, 2.2):
        pts = _probe_points(z)
        ap = _design(mp, pts)
        pred_std = sigma * np.sqrt(np.sum(ap @ cov * ap, axis=1))
        model = 0.5 * _u_zz_max(cam, pts) * abs(z * (z - SHIFT_MM))
        err = np.linalg.norm(mp.project(pts) - cam.project(pts), axis=1)
        assert np.all(err < model + 0.006 + 3 * np.sqrt(2) * pred_std), (z, err.max())
        inside = np.all(np.abs(pts[:, :2]) <= 3 * PITCH_MM, axis=1)
        if 0 <= z <= SHIFT_MM:
            assert err[inside].max() < 0.006
        # gradient: d/dx, d/dy of 10 px/mm to 2e-3 px/mm; d/dz is the chord slope
        # between the planes, off from the tangent by u_zz |z - dz/2| (+ noise)
        jerr = np.abs(mp.jacobian(pts) - ExactMapping(cam).jacobian(pts))
        assert jerr[:, :, :2].max() < 2e-3
        assert jerr[:, :, 2].max() < _u_zz_max(cam, pts) * abs(z - SHIFT_MM / 2) + 6e-3


@pytest.mark.parametrize("camera", CAMERAS)
def test_pinhole_calibration_recovers_camera(run, camera: str) -> None:
    """Pinhole (DLT + cv2.calibrateCamera) on the two planes.

    The mapping is well determined (measured max |pinhole - exact| 0.0013 /
    0.0033 / 0.0020 px over the probe volume, jacobian to 4e-4 px/mm). The
    camera's distance along its axis is not: it shows only in the parallax
    between the planes, an expansion of the image about the camera's nadir by
    the factor dz / D.
    Fitting that factor to N dots at image positions p with centroid noise
    sigma per coordinate gives sigma_D / D = sqrt(2) sigma D / (dz sqrt(sum
    |p - mean|^2)): 2.5 mm for the vertical camera (sigma 0.00065 px), 9 mm for
    the tilted ones (0.0023 px), where the covariance of the fit says 2.5 and
    8.5-9.3 mm. The focal length scales with the distance (f / D is fixed by
    the image scale to 2e-5), the principal point trades against the rotation
    (std 5-38 px over this 0.7 deg field). Across the axis the centre is
    determined to 0.01-0.04 mm (std; measured errors 0.02-0.045 mm).
    """
    cam = run.cameras[camera]
    res = calibrate_run(run, model="pinhole", cameras=[camera])[camera]
    mp = res.mapping
    assert isinstance(mp, PinholeMapping) and not mp.has_distortion
    assert res.residual_rms_px < 0.005 and res.residual_max_px < 0.01
    for z in (-0.3, 0.9, 2.2):
        pts = _probe_points(z)
        assert np.linalg.norm(mp.project(pts) - cam.project(pts), axis=1).max() < 0.005
        assert np.abs(mp.jacobian(pts) - ExactMapping(cam).jacobian(pts)).max() < 2e-3
    std = res.parameter_std
    est = mp.to_camera()
    axis = cam.forward
    d_c = est.centre_mm - cam.centre_mm
    along = float(d_c @ axis)
    across = float(np.linalg.norm(d_c - along * axis))
    # the analytic along-axis uncertainty from the two-plane parallax
    p0 = res.planes[0].match.image_px
    spread = np.sqrt(np.sum((p0 - p0.mean(axis=0)) ** 2))
    dist = float(np.linalg.norm(cam.centre_mm))
    sigma_d = np.sqrt(2) * std["sigma_px"] * dist**2 / (SHIFT_MM * spread)
    assert 0.5 < std["centre_along_axis_mm"] / sigma_d < 2.0
    assert std["centre_along_axis_mm"] > 50 * std["centre_across_axis_mm"]
    assert abs(along) < 4 * std["centre_along_axis_mm"] + 0.1
    assert across < 4 * std["centre_across_axis_mm"] + 0.02
    # intrinsics
    assert abs(est.fx_px - cam.fx_px) < 4 * std["fx_px"] + 1.0
    assert abs(est.fy_px - cam.fy_px) < 4 * std["fy_px"] + 1.0
    assert abs(est.cx_px - cam.cx_px) < 4 * std["cx_px"] + 0.5
    assert abs(est.cy_px - cam.cy_px) < 4 * std["cy_px"] + 0.5
    scale = est.fx_px / float(np.linalg.norm(est.centre_mm))
    assert scale == pytest.approx(cam.fx_px / dist, rel=2e-4)


def test_pinhole_with_known_principal_point_and_square_pixels(run) -> None:
    """Fixing what a rendered (and most real) camera has: the view axis to 0.003 deg.

    Measured 0.0015 / 0.0004 deg (vertical / right); f still scales with the
    poorly determined distance (std 27-51 px of 16000).
    """
    opts = CalibrationOptions(fix_aspect_ratio=True, fix_principal_point=True)
    for name, res in calibrate_run(run, model="pinhole", options=opts,
                                   cameras=["vertical", "right"]).items():
        cam, est = run.cameras[name], res.mapping.to_camera()
        assert est.cx_px == cam.cx_px and est.fx_px == est.fy_px
        angle = np.degrees(np.arccos(np.clip(est.forward @ cam.forward, -1, 1)))
        assert angle < 0.003
        assert abs(est.fx_px - cam.fx_px) < 4 * res.parameter_std["fx_px"] + 1.0
        assert res.parameter_std["fx_px"] / cam.fx_px < 0.01  # K to better than 1 %


def test_three_planes_quadratic_z(render_target) -> None:
    """Three planes: z_order 2 (19 Soloff terms), rendered camera at 23.5 deg."""
    target = CalibrationTarget(size_mm=(20.0, 20.0), rows=7, cols=7, dot_diameter_mm=DOT_MM,
                               pitch_mm=PITCH_MM)
    a = np.radians(23.5)
    cam = _camera("right", [1600 * np.sin(a), 0.0, 1600 * np.cos(a)], [0.0, 1.0, 0.0])
    planes = [(render_target(target, cam, z), z) for z in (0.0, 1.87, 3.74)]
    res = calibrate_planes(planes, target=TARGET, model="soloff")
    mp = res.mapping
    assert isinstance(mp, SoloffMapping) and mp.z_order == 2 and len(mp.terms) == 19
    assert res.residual_rms_px < 0.005
    for z in (0.9, 2.8):
        pts = _probe_points(z)
        assert np.linalg.norm(mp.project(pts) - cam.project(pts), axis=1).max() < 0.01


def test_soloff_terms_and_pure_fit() -> None:
    """Soloff's terms; on exact points the fit error is the model error alone."""
    names = ["".join(f"{v}^{k}" for v, k in zip("xyz", t, strict=True) if k)
             for t in soloff_terms(3, 2)]
    assert names == ["", "x^1", "y^1", "z^1", "x^2", "x^1y^1", "y^2", "x^1z^1", "y^1z^1",
                     "z^2", "x^3", "x^2y^1", "x^1y^2", "y^3", "x^2z^1", "x^1y^1z^1",
                     "y^2z^1", "x^1z^2", "y^1z^2"]
    assert soloff_terms(3, 1) == tuple(t for t in soloff_terms(3, 2) if t[2] <= 1)
    a = np.radians(20.0)
    cam = _camera("c", [1600 * np.sin(a), 0.0, 1600 * np.cos(a)], [0.0, 1.0, 0.0])
    g = np.arange(-3, 4) * PITCH_MM
    xx, yy = np.meshgrid(g, g)

    def planes(zs):
        return np.vstack([np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
                          for z in zs])

    two = planes([0.0, SHIFT_MM])
    three = planes([0.0, SHIFT_MM / 2, SHIFT_MM])
    m1 = SoloffMapping.fit(two, cam.project(two))
    m2 = SoloffMapping.fit(three, cam.project(three))
    assert (m1.z_order, m2.z_order) == (1, 2)
    for z in (-0.3, 0.9, 2.2):
        pts = _probe_points(z)
        bound = 0.5 * _u_zz_max(cam, pts) * abs(z * (z - SHIFT_MM))
        e1 = np.linalg.norm(m1.project(pts) - cam.project(pts), axis=1).max()
        e2 = np.linalg.norm(m2.project(pts) - cam.project(pts), axis=1).max()
        assert e1 < 1.05 * bound + 1e-5
        assert e2 < 2e-5
    with pytest.raises(CalibrationError, match="planes"):
        SoloffMapping.fit(two, cam.project(two), z_order=2)
    with pytest.raises(CalibrationError, match="cannot determine"):
        SoloffMapping.fit(two[:12], cam.project(two[:12]))


def test_pinhole_fit_with_lens_distortion(rng) -> None:
    """Pure arrays: a wide-angle camera with barrel distortion, 0.02 px noise, two planes."""
    a = np.radians(25.0)
    centre = np.array([400 * np.sin(a), 0.0, 400 * np.cos(a)])
    cam = PinholeCamera("wide", 1000, 800, 1500.0, 1500.0, 510.0, 390.0,
                        look_at_rotation(centre, [0, 0, 0], [0, 1, 0]), centre)
    true = PinholeMapping(cam, np.array([-0.12, 0.05, 1e-3, -5e-4, 0.0]))
    g = np.arange(-10, 11) * 10.0
    xx, yy = np.meshgrid(g, g)
    obj = np.vstack([np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
                     for z in (0.0, 10.0)])
    uv = true.project(obj)
    seen = np.all((uv > 0) & (uv < [999, 799]), axis=1)
    obj, uv = obj[seen], uv[seen]
    noisy = uv + 0.02 * rng.standard_normal(uv.shape)
    plain = PinholeMapping.fit(obj, noisy, image_size_px=(1000, 800))
    fitted = PinholeMapping.fit(obj, noisy, image_size_px=(1000, 800), distortion=True)
    assert np.linalg.norm(plain.project(obj) - uv, axis=1).max() > 1.0  # 3.6 px
    assert np.linalg.norm(fitted.project(obj) - uv, axis=1).max() < 0.03  # 0.013 px
    assert fitted.distortion[0] == pytest.approx(-0.12, abs=0.01)
    np.testing.assert_allclose(fitted.camera.centre_mm, centre, atol=0.2)


def test_jacobians_match_finite_differences(run) -> None:
    cam = run.cameras["left"]
    pts = _probe_points(0.6)[::7]
    dist = PinholeMapping(cam, np.array([0.8, -40.0, 1e-3, -2e-3, 300.0]))
    soloff = calibrate_run(run, model="soloff", cameras=["left"])["left"].mapping
    for mp in (ExactMapping(cam), PinholeMapping(cam), dist, soloff):
        h = 1e-3
        fd = np.stack([(mp.project(pts + h * e) - mp.project(pts - h * e)) / (2 * h)
                       for e in np.eye(3)], axis=2)
        jac = mp.jacobian(pts)
        assert jac.shape == (len(pts), 2, 3)
        np.testing.assert_allclose(jac, fd, atol=1e-6, err_msg=mp.model)
    # the distortion is really applied
    assert np.abs(dist.project(pts) - cam.project(pts)).max() > 1e-3


def test_mapping_round_trip_and_inverse(run) -> None:
    pts = _probe_points(0.9)
    for model in ("soloff", "pinhole", "exact"):
        mp = calibrate_run(run, model=model, cameras=["right"])["right"].mapping
        back = mapping_from_dict(json.loads(json.dumps(mp.to_dict())))
        assert back.model == model
        np.testing.assert_allclose(back.project(pts), mp.project(pts), atol=1e-9)
        xy = image_to_object(mp, mp.project(pts), z_mm=0.9)
        np.testing.assert_allclose(xy, pts[:, :2], atol=1e-8)
        scale = local_scale_mm_per_px(mp, pts)
        # sqrt of the pixel footprint: 0.1 mm/px, x stretched by 1/cos(20 deg) -> 0.103
        assert np.all(np.abs(scale - 0.1) < 0.01)
    with pytest.raises(ValueError, match="unknown"):
        mapping_from_dict({"model": "tsai"})


def test_calibrate_run_models(run) -> None:
    exact = calibrate_run(run, model="exact")
    assert set(exact) == set(CAMERAS)
    assert all(isinstance(r.mapping, ExactMapping) and np.isnan(r.residual_rms_px)
               for r in exact.values())
    res = calibrate_run(run, model="soloff", cameras=["vertical"])
    summary = json.loads(json.dumps(res["vertical"].to_dict()))
    assert summary["planes"][1]["z_mm"] == SHIFT_MM and summary["planes"][0]["dots_indexed"] == 49
    with pytest.raises(ValueError, match="not in the run"):
        calibrate_run(run, model="soloff", cameras=["top"])


# ----------------------------------------------------------------------------- errors


def test_ungridable_images_give_clear_errors(run, render_target, rng) -> None:
    z0, z1 = run.image("vertical", "calib_z0"), run.image("vertical", "calib_z1")
    random_dots = run.image("vertical", "reference")  # light dots on black
    cases = {
        "blank": (np.ones_like(z0), "blank"),
        "noise": (1.0 + 1e-3 * rng.standard_normal(z0.shape), "blank"),
        "random dots": (random_dots, "dots detected"),
        "random dots inverted": (1.0 - random_dots, "no origin marker"),
    }
    for label, (img, msg) in cases.items():
        with pytest.raises(CalibrationError, match=msg) as info:
            calibrate_camera(img, z1, target=TARGET, shift_mm=SHIFT_MM)
        assert "\n" not in str(info.value), label
        assert "z = 0 mm" in str(info.value)
    # the random pattern as bright dots: many blobs, no lattice
    with pytest.raises(CalibrationError):
        index_grid(detect_dots(random_dots, dark_dots=False), TARGET)
    # a target without the marker when the spec says it has one
    plain = CalibrationTarget(size_mm=(20.0, 20.0), rows=7, cols=7, dot_diameter_mm=DOT_MM,
                              pitch_mm=PITCH_MM, markers="none")
    cam = run.cameras["vertical"]
    with pytest.raises(CalibrationError, match="no origin marker"):
        calibrate_camera(render_target(plain, cam, 0.0), render_target(plain, cam, SHIFT_MM),
                         target=TARGET, shift_mm=SHIFT_MM)
    # fewer dots than the caller requires
    with pytest.raises(CalibrationError, match="only"):
        index_grid(detect_dots(z0), TARGET, min_dots=60)


def test_mismatched_plane_images(run) -> None:
    z0, z1 = run.image("vertical", "calib_z0"), run.image("vertical", "calib_z1")
    for model in ("soloff", "pinhole"):
        # z1 of another camera (20 deg): no single camera sees both
        with pytest.raises(CalibrationError, match="inconsistent"):
            calibrate_camera(z0, run.image("right", "calib_z1"), target=TARGET,
                             shift_mm=SHIFT_MM, model=model)
        # planes swapped: the parallax says the camera is below the target
        with pytest.raises(CalibrationError, match="swapped"):
            calibrate_camera(z1, z0, target=TARGET, shift_mm=SHIFT_MM, model=model)
    with pytest.raises(CalibrationError, match="swapped"):
        calibrate_camera(run.image("left", "calib_z1"), run.image("left", "calib_z0"),
                         target=TARGET, shift_mm=SHIFT_MM)
    with pytest.raises(CalibrationError, match="shape"):
        calibrate_camera(z0, z1[:-1], target=TARGET, shift_mm=SHIFT_MM)
    with pytest.raises(CalibrationError, match="two different planes"):
        calibrate_planes([(z0, 0.0), (z0, 0.0)], target=TARGET)
    with pytest.raises(ValueError, match="shift_mm"):
        calibrate_camera(z0, z1, target=TARGET, shift_mm=0.0)


def test_settings_validation() -> None:
    with pytest.raises(ValueError, match=r"TargetSpec.rows=4 .*odd"):
        TargetSpec(rows=4, cols=7, pitch_mm=2.5, dot_diameter_mm=0.7)
    with pytest.raises(ValueError, match="dot_diameter_mm"):
        TargetSpec(rows=7, cols=7, pitch_mm=2.5, dot_diameter_mm=3.0)
    with pytest.raises(ValueError, match="threshold"):
        DotDetection(threshold="mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="grow_px"):
        detect_dots(np.ones((8, 8)), grow_px=-1)
    with pytest.raises(ValueError, match="max_residual_px"):
        CalibrationOptions(max_residual_px=0.0)
    with pytest.raises(ValueError, match="z_order"):
        CalibrationOptions(z_order=5)
    assert TargetSpec.from_setup(CalibrationSetup()) == TargetSpec()
    small = CalibrationSetup(rows=7, cols=9, pitch_mm=4.0, dot_diameter_mm=1.2)
    assert TargetSpec.from_setup(replace(small, markers="none")) == TargetSpec(
        rows=7, cols=9, pitch_mm=4.0, dot_diameter_mm=1.2, markers="none")


# ----------------------------------------------------------------------------- growth


def _plain():
    """``benchmarks/scripts/bench_index_grid.py``: the growth with NumPy's general solvers."""
    from tests.benchmarks._scripts import load_script

    return load_script("bench_index_grid")


def _window(found_rows: dict, q) -> np.ndarray:
    """``_predict``'s (11, 11) window of rows around ``q`` from a site -> row dict."""
    return np.array([[found_rows.get((q[0] + di, q[1] + dj), -1) for dj in range(-5, 6)]
                     for di in range(-5, 6)], dtype=np.int64)


def _with_missing_and_stray_dots(dots, pitch_px: float):
    """``dots`` less two ordinary ones, plus a stray dot 0.3 pitch off a removed one's place
    (indexed there, then rejected by the global fit) and two far outside the grid."""
    from fslab.reconstruct.calibration import Dots

    c, a = dots.centres_px, dots.areas_px2
    order = np.argsort(a)
    gone = order[[0, len(order) // 2]]  # two ordinary dots, not the markers
    keep = np.setdiff1d(np.arange(len(c)), gone)
    far = [c[:, 0].max() + 1.5 * pitch_px, c[:, 1].min()]
    stray = np.array([c[gone[0]] + [0.3 * pitch_px, 0.0], [2.0, 2.0], far])
    centres = np.vstack([c[keep], stray])
    areas = np.concatenate([a[keep], np.full(3, np.median(a))])
    return Dots(centres_px=centres, areas_px2=areas,
                pixel_counts=np.round(areas).astype(np.int64), image_shape=dots.image_shape,
                threshold=dots.threshold)


def test_grid_growth_matches_the_plain_reference(run, render_target) -> None:
    """The grown indexing is the plain predictor's, match for match, on every target image
    here: the three cameras (0 and +-20 deg) on both planes, a tilted and rolled view and its
    mirror, a target cut by the image border, one without markers and one with dots missing
    and stray. Each prediction agrees with the plain one to rounding: 1e-9 px is far below
    what could change a match (a dot is taken within 0.35 of a 25 px lattice step of it, and
    the next one is a step away), so a match that differs would be a fast predictor's error.
    """
    from fslab.reconstruct.calibration import grid_growth

    plain = _plain()
    a = np.radians(25.0)
    rolled = _camera("rolled", [0.0, -1600 * np.sin(a), 1600 * np.cos(a)],
                     [np.cos(np.radians(30)), np.sin(np.radians(30)), 0.0])
    small = CalibrationTarget(size_mm=(20.0, 20.0), rows=7, cols=7, dot_diameter_mm=DOT_MM,
                              pitch_mm=PITCH_MM)
    rolled_img = render_target(small, rolled, 0.0)
    a = np.radians(20.0)
    right = _camera("right", [1600 * np.sin(a), 0.0, 1600 * np.cos(a)], [0.0, 1.0, 0.0])
    big = CalibrationTarget(size_mm=(40.0, 40.0), rows=9, cols=9, dot_diameter_mm=0.8,
                            pitch_mm=3.2)
    no_markers = replace(small, markers="none")
    z0 = detect_dots(run.image("vertical", "calib_z0"))
    cases = [(detect_dots(run.image(c, p)), TARGET, {}) for c in CAMERAS
             for p in ("calib_z0", "calib_z1")]
    cases += [
        (detect_dots(rolled_img), TARGET, {}),
        (detect_dots(np.ascontiguousarray(rolled_img[:, ::-1])), TARGET, {"mirrored": True}),
        (detect_dots(render_target(big, right, 0.0)),
         TargetSpec(rows=9, cols=9, pitch_mm=3.2, dot_diameter_mm=0.8), {}),
        (detect_dots(render_target(no_markers, run.cameras["vertical"], 0.0)),
         replace(TARGET, markers="none"), {}),
        (_with_missing_and_stray_dots(z0, PITCH_MM / 0.1), TARGET, {}),
    ]
    n_stray = 0
    for k, (dots, spec, kw) in enumerate(cases):
        fast = index_grid(dots, spec, **kw)
        deltas: list = []

        def observe(q, found, uv, e_x, e_y, step, pred, loc_step, deltas=deltas):
            # the fast predictor on the same indexed points
            rows = {site: row for row, site in enumerate(found)}
            got, got_step = grid_growth._predict(q, _window(rows, q), uv, e_x, e_y, step)
            deltas.append((float(np.abs(got - pred).max()), abs(got_step - loc_step)))

        with plain.plain_growth(observe):
            ref = index_grid(dots, spec, **kw)
        np.testing.assert_array_equal(fast.indices, ref.indices, err_msg=f"case {k}")
        np.testing.assert_array_equal(fast.dot_ids, ref.dot_ids, err_msg=f"case {k}")
        np.testing.assert_array_equal(fast.image_px, ref.image_px)
        np.testing.assert_array_equal(fast.object_mm, ref.object_mm)
        np.testing.assert_allclose(fast.residual_px, ref.residual_px, rtol=0, atol=1e-9)
        assert fast.n_outliers == ref.n_outliers
        d_pred, d_step = np.array(deltas).max(axis=0)
        assert d_pred < 1e-9 and d_step < 1e-9, (k, d_pred, d_step)
        n_stray = fast.n_outliers
    # the last case: both missing dots' places are empty or rejected, the stray one rejected
    assert n_stray >= 1 and len(fast) == 49 - 2


def test_grid_growth_degenerate_homography_takes_the_svd(monkeypatch) -> None:
    """Five points on a line and one off it, all within 2 steps: an affine map, but no unique
    homography; the prediction is then the SVD's, bit for bit."""
    from fslab.reconstruct.calibration import grid_growth
    from fslab.reconstruct.calibration._common import fit_homography

    sites = [(i, -1) for i in range(-2, 3)] + [(0, 1)]
    rng = np.random.default_rng(3)
    uv = np.array([[100.0 + 20.0 * i + 1.5 * j, 80.0 - 19.0 * j + 0.4 * i] for i, j in sites])
    uv += 0.01 * rng.standard_normal(uv.shape)
    ij = np.array(sites, dtype=np.float64)
    q = (0, 0)
    dq = np.abs(ij - q).max(axis=1)
    e_x, e_y = np.array([20.0, 0.4]), np.array([1.5, -19.0])
    ref, ref_step = _plain().plain_predict(q, ij, uv, dq, e_x, e_y, 20.0)
    svd_calls = []

    def counted(src, dst):
        svd_calls.append(len(src))
        return fit_homography(src, dst)

    monkeypatch.setattr(grid_growth, "fit_homography", counted)
    rows = {s: r for r, s in enumerate(sites)}
    fast, fast_step = grid_growth._predict(q, _window(rows, q), uv, e_x, e_y, 20.0)
    assert svd_calls == [6]
    np.testing.assert_array_equal(fast, ref)
    assert fast_step == pytest.approx(ref_step, rel=1e-12)
