"""Checkerboard targets: corners found, refined and indexed; a pinhole calibration from them.

The board (9 x 7 inner corners, 2 mm squares, black 0.1 on white 0.85 with a
white margin) is rendered exactly: every pixel is the mean of 64 samples on an
N-rooks pattern (64 distinct offsets along u and along v, zero mean), each
traced to the target plane through the image-to-plane homography of a
:class:`fslab.camera.PinholeCamera`; Gaussian noise of 0.01 (1.3 % of the
contrast) is added. 320 x 256 px, 300 mm away, f = 3000 px: 10 px/mm, squares
of 20 px (16 px across the tilt). Both cameras are rolled by 6 deg, so that
no edge runs along the pixel grid (an aligned, centred board is trivially
exact).

Measured corner error against ``PinholeCamera.project``: 0.013-0.015 px RMS,
0.028-0.034 px max on these four images, at most 0.019 px RMS and 0.042 px max over
ten noise seeds; OpenCV's own corners (``findChessboardCornersSB``) are off by
0.023-0.066 px RMS, up to 0.32 px. The refinement's error is the noise (about
0.01 px RMS for 1 % noise) plus the sampling of sharp edges on the pixel grid
(0.007-0.010 px RMS on these boards without noise), so the tests ask for
< 0.025 px RMS and < 0.06 px max.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from fslab.camera import PinholeCamera, look_at_rotation
from fslab.reconstruct.calibration import (
    CalibrationError,
    CheckerboardSpec,
    GridMatch,
    PinholeMapping,
    checkerboard,
    find_checkerboard,
)

PITCH_MM = 2.0
NX, NY = 9, 7  # inner corners along x and y
SHIFT_MM = 2.0
SIZE = (320, 256)  # width, height (px)
ROLL_DEG = 6.0


def _camera(name: str, tilt_deg: float, up) -> PinholeCamera:
    t = math.radians(tilt_deg)
    c = 300.0 * np.array([math.sin(t), 0.0, math.cos(t)])
    w, h = SIZE
    return PinholeCamera(name, w, h, 3000.0, 3000.0, (w - 1) / 2, (h - 1) / 2,
                         look_at_rotation(c, [0.0, 0.0, 0.0], up), c)


_ROLL = math.radians(ROLL_DEG)
#: Straight down, image up ~ +y: the board's +x runs along +u.
VERTICAL = _camera("vertical", 0.0, [-math.sin(_ROLL), math.cos(_ROLL), 0.0])
#: 35 deg toward +x (turned about y), image up ~ +x: the board's +x runs along -v.
TILTED = _camera("tilted", 35.0, [math.cos(_ROLL), math.sin(_ROLL), 0.0])
HINTS = {"vertical": "+u", "tilted": "-v"}
CAMERAS = {"vertical": VERTICAL, "tilted": TILTED}


def _render(cam: PinholeCamera, z_mm: float, *, seed: int, samples: int = 64,
            noise: float = 0.01) -> np.ndarray:
    """The board at height ``z_mm`` seen by ``cam``, float32 (H, W)."""
    k, rot, c = cam.intrinsics, cam.rotation, cam.centre_mm
    plane_to_image = k @ np.column_stack([rot[:, 0], rot[:, 1], rot[:, 2] * z_mm - rot @ c])
    hinv = np.linalg.inv(plane_to_image)
    rng = np.random.default_rng(seed)
    off_u = (rng.permutation(samples) + 0.5) / samples - 0.5
    off_v = (np.arange(samples) + 0.5) / samples - 0.5
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    dark = np.zeros_like(u)
    for du, dv in zip(off_u, off_v, strict=True):
        uu, vv = u + du, v + dv
        wq = hinv[2, 0] * uu + hinv[2, 1] * vv + hinv[2, 2]
        a = (hinv[0, 0] * uu + hinv[0, 1] * vv + hinv[0, 2]) / wq / PITCH_MM
        b = (hinv[1, 0] * uu + hinv[1, 1] * vv + hinv[1, 2]) / wq / PITCH_MM
        on = (np.abs(a) < (NX + 1) / 2) & (np.abs(b) < (NY + 1) / 2)
        dark += on & ((np.floor(a) + np.floor(b)) % 2 == 0)
    img = 0.85 - 0.75 * dark / samples + rng.normal(0.0, noise, u.shape)
    return img.astype(np.float32)


@pytest.fixture(scope="module")
def images() -> dict[tuple[str, float], np.ndarray]:
    """(camera, z_mm) -> image, for both cameras on the planes z = 0 and z = 2 mm."""
    return {(name, z): _render(cam, z, seed=s)
            for s, (name, cam, z) in enumerate((n, c, z) for n, c in CAMERAS.items()
                                               for z in (0.0, SHIFT_MM))}


def _spec(name: str, **kw) -> CheckerboardSpec:
    return CheckerboardSpec(corners_x=NX, corners_y=NY, pitch_mm=PITCH_MM,
                            x_axis=HINTS[name], **kw)


def _error_px(match: GridMatch, cam: PinholeCamera, z_mm: float,
              shift_mm=(0.0, 0.0)) -> np.ndarray:
    """|found - projected| (px) of every corner at its lattice position (+ shift_mm)."""
    xyz = match.object_xyz_mm(z_mm)
    xyz[:, :2] += shift_mm
    return np.linalg.norm(match.image_px - cam.project(xyz), axis=1)


# ----------------------------------------------------------------------------- corners


@pytest.mark.parametrize("name", list(CAMERAS))
@pytest.mark.parametrize("z_mm", [0.0, SHIFT_MM])
def test_corners_and_indices_match_the_projection(images, name: str, z_mm: float) -> None:
    cam = CAMERAS[name]
    match = find_checkerboard(images[name, z_mm], _spec(name))
    assert len(match) == NX * NY == match.n_detected and match.n_outliers == 0
    expected = {(i, j) for i in range(-(NX // 2), NX // 2 + 1)
                for j in range(-(NY // 2), NY // 2 + 1)}
    assert {tuple(ij) for ij in match.indices} == expected
    # rows of increasing j, i increasing within
    assert np.all(np.lexsort((match.indices[:, 0], match.indices[:, 1])) == np.arange(len(match)))
    np.testing.assert_array_equal(match.object_mm, match.indices * PITCH_MM)
    np.testing.assert_array_equal(np.sort(match.dot_ids), np.arange(NX * NY))
    # the origin corner is the image of world (0, 0, z), +x of (pitch, 0, z), +y of (0, pitch, z)
    for ij, xyz in (((0, 0), (0.0, 0.0)), ((1, 0), (PITCH_MM, 0.0)), ((0, 1), (0.0, PITCH_MM))):
        at = match.image_px[np.all(match.indices == ij, axis=1)][0]
        assert np.linalg.norm(at - cam.project([[*xyz, z_mm]])[0]) < 0.06
    err = _error_px(match, cam, z_mm)
    assert np.sqrt(np.mean(err**2)) < 0.025, np.sqrt(np.mean(err**2))
    assert err.max() < 0.06, err.max()
    assert np.sqrt(np.mean(match.residual_px**2)) < 0.025


def test_integer_and_rescaled_images_give_the_same_corners(images) -> None:
    """16-bit integers (digital numbers) and floats beyond [0, 1] are read unclipped."""
    img = images["tilted", 0.0]
    ref = find_checkerboard(img, _spec("tilted"))
    dn = np.rint(200.0 + 3000.0 * img.astype(np.float64)).astype(np.uint16)
    wide = 1.6 * img - 0.3  # about -0.2 .. 1.1
    for other in (dn, wide):
        match = find_checkerboard(other, _spec("tilted"))
        np.testing.assert_array_equal(match.indices, ref.indices)
        assert np.abs(match.image_px - ref.image_px).max() < 2e-3


def test_fallback_detector(images, monkeypatch) -> None:
    """Where findChessboardCornersSB fails: findChessboardCorners + cornerSubPix, then refined."""
    monkeypatch.setattr(checkerboard, "_sb", lambda u8, size: None)
    for name, cam in CAMERAS.items():
        match = find_checkerboard(images[name, 0.0], _spec(name))
        assert len(match) == NX * NY and match.n_outliers == 0
        err = _error_px(match, cam, 0.0)
        assert np.sqrt(np.mean(err**2)) < 0.025 and err.max() < 0.06


def test_mirrored_image(images) -> None:
    """Seen through a mirror (u flipped) the handedness test is reversed."""
    img = images["vertical", 0.0][:, ::-1]
    spec = CheckerboardSpec(NX, NY, PITCH_MM, x_axis="-u")  # +x, along +u, now runs along -u
    match = find_checkerboard(img, spec, mirrored=True)
    truth = VERTICAL.project(match.object_xyz_mm(0.0))
    truth[:, 0] = SIZE[0] - 1 - truth[:, 0]
    assert len(match) == NX * NY
    assert np.linalg.norm(match.image_px - truth, axis=1).max() < 0.06
    # without the flag the same corners come out with +y reversed
    plain = find_checkerboard(img, spec)
    mirrored_ij = {tuple(p): tuple(ij) for p, ij in zip(match.image_px, match.indices,
                                                         strict=True)}
    assert len(mirrored_ij) == len(plain) == NX * NY
    for p, (i, j) in zip(plain.image_px, plain.indices, strict=True):
        assert mirrored_ij[tuple(p)] == (i, -j)


def test_origin_from_a_pixel(images) -> None:
    """origin='pixel': the inner corner nearest origin_px is (0, 0), wherever on the board."""
    cam = TILTED
    corner = np.array([2 * PITCH_MM, -PITCH_MM])  # world position of the new origin
    near = cam.project([[*corner, 0.0]])[0] + [3.0, -4.0]  # 5 px off
    match = find_checkerboard(images["tilted", 0.0],
                              _spec("tilted", origin="pixel", origin_px=tuple(near)))
    assert len(match) == NX * NY
    np.testing.assert_array_equal(match.indices.min(axis=0), [-(NX // 2) - 2, -(NY // 2) + 1])
    assert _error_px(match, cam, 0.0, shift_mm=corner).max() < 0.06
    # the board's even counts need no centre corner with a pixel origin
    CheckerboardSpec(8, 6, 2.0, origin="pixel", origin_px=(10.0, 20.0))
    # a pixel between the corners (centre of a square) is refused
    middle = cam.project([[PITCH_MM / 2, PITCH_MM / 2, 0.0]])[0]
    with pytest.raises(CalibrationError, match="from the nearest inner corner"):
        find_checkerboard(images["tilted", 0.0],
                          _spec("tilted", origin="pixel", origin_px=tuple(middle)))


# ----------------------------------------------------------------------------- calibration


def test_pinhole_calibration_from_two_checkerboard_planes(images) -> None:
    """PinholeMapping.fit on the corners of z = 0 and z = 2 mm recovers each camera.

    The mapping is well determined in the calibrated volume (measured
    0.005-0.013 px max from the exact camera over the probe points). The
    distance along the viewing axis is not: it shows only in the parallax
    between the planes, sigma_D = sqrt(2) sigma D^2 / (dz sqrt(sum |p - mean|^2))
    = 1.6 mm here (sigma 0.013 px, D = 300 mm, dz = 2 mm, spread 460-520 px);
    measured 0.6-5.3 mm over ten noise seeds, f off by up to 1.8 % with it,
    while f / D is fixed by the image scale (measured to 6e-5).
    """
    for name, cam in CAMERAS.items():
        matches = [(z, find_checkerboard(images[name, z], _spec(name))) for z in (0.0, SHIFT_MM)]
        obj = np.vstack([m.object_xyz_mm(z) for z, m in matches])
        img = np.vstack([m.image_px for _, m in matches])
        fit = PinholeMapping.fit(obj, img, image_size_px=SIZE, name=name)
        resid = np.linalg.norm(fit.project(obj) - img, axis=1)
        assert np.sqrt(np.mean(resid**2)) < 0.025 and resid.max() < 0.06
        g = np.linspace(-8.0, 8.0, 9)
        for z in (-0.5, 1.0, 2.5):
            xx, yy = np.meshgrid(g, 0.75 * g)
            pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)])
            assert np.linalg.norm(fit.project(pts) - cam.project(pts), axis=1).max() < 0.04
        est = fit.to_camera()
        dist = float(np.linalg.norm(cam.centre_mm))
        assert np.linalg.norm(est.centre_mm - cam.centre_mm) < 10.0
        assert est.fx_px == pytest.approx(cam.fx_px, rel=0.03)
        assert est.fy_px == pytest.approx(cam.fy_px, rel=0.03)
        assert est.fx_px / float(np.linalg.norm(est.centre_mm)) == pytest.approx(
            cam.fx_px / dist, rel=2e-4)
        assert np.degrees(np.arccos(np.clip(est.forward @ cam.forward, -1, 1))) < 0.5


# ----------------------------------------------------------------------------- errors


def test_spec_is_validated() -> None:
    with pytest.raises(ValueError, match=r"origin='centre' is invalid for 8 x 7 inner corners"):
        CheckerboardSpec(8, 7, 2.0)
    with pytest.raises(ValueError, match=r"corners_y=2 is out of range"):
        CheckerboardSpec(9, 2, 2.0)
    with pytest.raises(ValueError, match=r"pitch_mm=0 is out of range"):
        CheckerboardSpec(9, 7, 0)
    with pytest.raises(ValueError, match=r"x_axis='x' is invalid"):
        CheckerboardSpec(9, 7, 2.0, x_axis="x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"origin_px=None is invalid"):
        CheckerboardSpec(9, 7, 2.0, origin="pixel")
    with pytest.raises(ValueError, match=r"must be None for origin='centre'"):
        CheckerboardSpec(9, 7, 2.0, origin_px=(1.0, 2.0))
    with pytest.raises(ValueError, match=r"allowed a 2-D grey image"):
        find_checkerboard(np.zeros((4, 5, 3)), CheckerboardSpec(9, 7, 2.0))


def test_one_line_errors(images) -> None:
    img = images["vertical", 0.0]

    def message(image, spec: CheckerboardSpec) -> str:
        with pytest.raises(CalibrationError) as info:
            find_checkerboard(image, spec)
        text = str(info.value)
        assert "\n" not in text and text.startswith("find_checkerboard: ")
        return text

    spec = _spec("vertical")
    speckle = ndimage.gaussian_filter(np.random.default_rng(3).random((128, 160)), 1.5)
    assert "no checkerboard of 9 x 7 inner corners found" in message(speckle, spec)
    assert "blank" in message(np.full(img.shape, 0.4), spec)
    assert "nan" in message(np.where(img > 0.5, np.nan, img), spec).lower()
    # a wrong size, smaller or larger than the board, is named with the board's size
    for cols, rows in ((7, 5), (11, 9)):
        text = message(img, CheckerboardSpec(cols, rows, PITCH_MM))
        assert "shows 9 x 7 inner corners" in text and f"not the {cols} x {rows} given" in text
    # part of the board outside the image
    text = message(img[:, :240], spec)
    assert "shows 8 x 7 inner corners" in text and "part of the board outside the image" in text
    # x along the board's short axis: the counts do not fit the hint
    text = message(img, CheckerboardSpec(NX, NY, PITCH_MM, x_axis="+v"))
    assert "has 7 inner corners, not corners_x=9" in text
    # a board turned by 45 deg leaves x_axis ambiguous
    turned = _render(_camera("turned", 0.0, [-1.0, 1.0, 0.0]), 0.0, seed=9, samples=16)
    assert "ambiguous" in message(turned, spec)
