"""Imperfections of a real setup, rendered where they act: each changes what a hand
calculation says it should, and nothing else.

- A camera that turns by d between the reference and the measurement: the pattern looks
  displaced by L tan d, which FS-SS reads as a uniform slope -L tan d / h*.
- A camera moved after its calibration: FS-SS maps the moved camera's pixels with the
  calibrated one. Raised by dL, it sees the pattern smaller by k = L / (L + dL): the
  displacements and their positions shrink by k, the integrated heights by k**2.
  Turned by d about y, it looks (L - h) tan d further along x at the interface.
- A shift plate thicker by e than stated: the calibration sees plane 1 at z1 + e but
  takes it for z1. A pinhole keeps its scale on z = 0, m = f / L, and matches the
  scale ratio between the planes, L / (L - z1 - e): it lands at L' = L z1 / (z1 + e),
  and every height it triangulates is compressed by about z1 / (z1 + e).
- A target printed larger by s: every calibrated length across the view is shorter by
  1 / (1 + s); heights, which the plate's known thickness calibrates, stay.
- A target tilted by t: the stereo methods measure the thickness above the pattern
  along the rays, which the tilt does not change: a level flat stays level.
- A lens with radial distortion k1: a dot the ideal pinhole sees at normalised radius r
  appears at r (1 + k1 r^2), its centroid moved by that; a pinhole calibration without
  distortion leaves it in the residual, one that fits distortion takes it out.
- Noise of s px on each detected centroid: a least-squares fit keeps
  sqrt(2 s^2 (1 - p / 2n)) of it in its RMS residual.
- A reconstruction that assumes the wrong index or depth: FS-SS's h* ~ (1 - 1/n) h_p and
  the stereo layers' apparent depth 1 - tan(r)/tan(i) scale the heights by their ratios.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.calibration import calibrate_run
from fslab.reconstruct.calibration.calibrate import CalibrationOptions
from fslab.reconstruct.calibration.detection import detect_dots
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.render.scene import scene_from_dict
from fslab.rundir import HeightMaps, ReconResult, load_run
from fslab.sections import Imperfections
from tests.reconstruct._fsss_cases import WAVE, fsss_case
from tests.render._scenes import small_scene_dict

#: The stereo flat (20 mm Plexiglas, +-10 deg) at 256 px, 0.125 mm/px, a 10 mm shift plate.
FLAT = [
    "--set", "cameras.resolution_px=256", "--set", "cameras.pixel_pitch_um=13.4",
    "--set", "pattern.size_mm=[50, 50]", "--set", "pattern.dot_diameter_mm=0.4",
    "--set", "stack.footprint_mm=[30, 30]", "--set", "calibration.size_mm=[50, 50]",
    "--set", "calibration.rows=9", "--set", "calibration.cols=9",
    "--set", "calibration.pitch_mm=4.0", "--set", "calibration.dot_diameter_mm=1.2",
    "--set", "calibration.shift_mm=10.0", "--spp", "8", "-q", "--no-mesh-check",
    "--images", "calib_z0", "calib_z1", "reference", "measurement",
]
FLAT_CASES = {"nominal": [], "plate_plus": ["target_plane_error_mm=0.1"],
              "plate_minus": ["target_plane_error_mm=-0.1"], "tilt": ["target_tilt_deg=0.5"],
              "scale": ["target_scale_pct=1.0"], "wedge": ["interface_tilt_deg=[0.5, 0]"]}


@pytest.fixture(scope="module")
def flats(tmp_path_factory: pytest.TempPathFactory, image_cache_dir: Path) -> dict[str, Path]:
    """The stereo flat with each imperfection of the target or the interface, rendered
    through the run's image cache: what an imperfection leaves alone (the reference of every
    case, the measurement of the target's cases, the nominal target of the wedge) is
    rendered once."""
    root = tmp_path_factory.mktemp("imperfect")
    out = {}
    for name, sets in FLAT_CASES.items():
        args = [a for s in sets for a in ("--set", f"imperfections.{s}")]
        assert main(["render", "flat_plexiglas_20mm", "-o", str(root / name), *FLAT,
                     "--image-cache", str(image_cache_dir), *args]) == 0
        assert main(["reconstruct", str(root / name), "--method", "stereo", "--estimator",
                     "all", "-q", "--no-figures"]) == 0
        out[name] = root / name
    return out


def _mean_error_pct(run: Path, estimator: str) -> float:
    value = load_run(run).result("stereo").estimators[estimator].value(
        "mean_height_error_rel_pct")
    assert value is not None
    return value


def test_the_settings_are_recorded_and_checked(flats: dict[str, Path]) -> None:
    scene = load_run(flats["plate_plus"]).scene
    assert scene.imperfections.target_plane_error_mm == 0.1 and scene.imperfections.active
    assert not load_run(flats["nominal"]).scene.imperfections.active
    # the manifest keeps the cameras of the target images, the planes their nominal heights
    assert scene.calibration.plane_heights_mm == (0.0, 10.0)
    with pytest.raises(ValueError, match=r"imperfections.camera_shift_mm.up: no such camera"):
        scene_from_dict({**small_scene_dict({"kind": "flat", "height_mm": 10.0}),
                         "imperfections": {"camera_shift_mm": {"up": [0, 0, 1]}}})
    with pytest.raises(ValueError, match=r"camera_rotation_deg.left\[1\]=20 is out of range"):
        Imperfections(camera_rotation_deg={"left": (0, 20, 0)})
    with pytest.raises(ValueError, match=r"camera_shift_mm=3 is invalid: must be a table"):
        Imperfections(camera_shift_mm=3)  # type: ignore[arg-type]


def test_a_thicker_shift_plate_compresses_the_heights(flats: dict[str, Path]) -> None:
    z1, e = 10.0, 0.1
    nominal = {c: r.mapping.camera for c, r in calibrate_run(
        load_run(flats["nominal"]), model="pinhole", cameras=["vertical"]).items()}
    plus = calibrate_run(load_run(flats["plate_plus"]), model="pinhole", cameras=["vertical"])
    # the calibrated distance: L z1 / (z1 + e), 15.8 mm closer (measured 15.9)
    want = 1600.0 * z1 / (z1 + e) - 1600.0
    got = float(plus["vertical"].mapping.camera.centre_mm[2]
                - nominal["vertical"].centre_mm[2])
    assert got == pytest.approx(want, rel=0.05)
    for case, err in (("plate_plus", e), ("plate_minus", -e)):
        want_pct = 100.0 * (z1 / (z1 + err) - 1.0)  # -0.990 %, +1.010 %
        for est in ("dz", "slope", "exact"):
            change = _mean_error_pct(flats[case], est) - _mean_error_pct(flats["nominal"], est)
            # measured -1.027 % and +1.048 %: 3.7 % more than the estimate in both signs, a
            # first-order term it leaves out (the tilted cameras' zero-skew pinhole cannot
            # take the compression exactly); 10 % of the change bounds it
            assert change == pytest.approx(want_pct, rel=0.10), (case, est, change)


def test_a_larger_print_shortens_every_length(flats: dict[str, Path]) -> None:
    nominal = calibrate_run(load_run(flats["nominal"]), model="pinhole")
    scaled = calibrate_run(load_run(flats["scale"]), model="pinhole")
    for cam in nominal:
        ratio = (scaled[cam].mapping.camera.mm_per_px()
                 / nominal[cam].mapping.camera.mm_per_px())
        assert ratio == pytest.approx(1.0 / 1.01, abs=1e-4), cam  # measured 0.99009-0.99011
    change = _mean_error_pct(flats["scale"], "exact") - _mean_error_pct(flats["nominal"], "exact")
    assert abs(change) < 0.1  # measured +0.035 %: not the 1 % of the lengths


def test_a_tilted_target_leaves_a_level_flat_level(flats: dict[str, Path]) -> None:
    for case in ("nominal", "tilt"):
        h = HeightMaps.read(flats[case] / "recon" / "stereo")
        e = h.elevation_mm["exact"]
        xx, yy = np.meshgrid(h.x_mm, h.y_mm)
        ok = np.isfinite(e)
        c = np.linalg.lstsq(np.stack([np.ones(ok.sum()), xx[ok], yy[ok]], axis=1), e[ok],
                            rcond=None)[0]
        # measured: 0.001 deg either way, against the target's 0.5 deg
        assert abs(math.degrees(math.atan(c[2]))) < 0.01 and abs(c[1]) < 2e-4, (case, c)
    change = _mean_error_pct(flats["tilt"], "exact") - _mean_error_pct(flats["nominal"], "exact")
    assert abs(change) < 0.02  # measured -0.007 %


def test_an_inclined_flat_is_measured_inclined(flats: dict[str, Path]) -> None:
    """A flat whose top rises by tan 0.5 deg along x (a wedge): the estimators that
    triangulate each point (slope, exact) find the slope to the PIV's resolution."""
    slopes = {}
    for case in ("nominal", "wedge"):
        h = HeightMaps.read(flats[case] / "recon" / "stereo")
        xx, yy = np.meshgrid(h.x_mm, h.y_mm)
        for est in ("slope", "exact"):
            e = h.elevation_mm[est]
            ok = np.isfinite(e)
            c = np.linalg.lstsq(np.stack([np.ones(ok.sum()), xx[ok], yy[ok]], axis=1), e[ok],
                                rcond=None)[0]
            slopes[case, est] = (float(c[1]), float(c[2]))
    want = math.tan(math.radians(0.5))
    for est in ("slope", "exact"):
        # measured -0.5 % and -0.3 %; dz, which reads the layer's apparent depth along the
        # rays, takes the wedge's refraction for depth: +19 % (the budget's business)
        assert slopes["wedge", est][0] - slopes["nominal", est][0] == pytest.approx(
            want, rel=0.01), est
        assert abs(slopes["wedge", est][1] - slopes["nominal", est][1]) < 1e-4, est


@pytest.fixture(scope="module")
def waves(tmp_path_factory: pytest.TempPathFactory, nominal_wave: tuple[Path, ReconResult],
          image_cache_dir: Path) -> dict[str, Any]:
    """FS-SS of the OrX wave (A 0.3, wavelength 10 mm, 256 px at 0.1 mm/px), camera moved,
    beside the shared case without imperfections."""
    root = tmp_path_factory.mktemp("moved")
    nominal_run, nominal_result = nominal_wave
    out: dict[str, Any] = {"nominal": HeightMaps.read(nominal_run / "recon" / "fsss"),
                           "nominal_result": nominal_result}
    for name, imp in (("raised", {"camera_shift_mm": {"vertical": [0, 0, 16]}}),
                      ("turned", {"camera_rotation_deg": {"vertical": [0, 0.05, 0]}}),
                      ("shaken", {"camera_motion_deg": {"vertical": [0, 0.001, 0]}})):
        result = fsss_case(root / name, WAVE, imp, image_cache_dir)
        out[name] = HeightMaps.read(root / name / "recon" / "fsss")
        out[f"{name}_result"] = result
    return out


def _fit(h: HeightMaps, which: str) -> tuple[float, float, float]:
    """Amplitude, wavelength and crest position along x of the mean profile (mm)."""
    from fslab.reconstruct.fits import fit_sinusoid

    field = h.true_mm if which == "true" else h.elevation_mm["fsss"]
    assert field is not None
    fit = fit_sinusoid(h.x_mm, np.nanmean(field, axis=0), wavelength_guess_mm=10.0)
    crest = -fit.phase_rad * fit.wavelength_mm / (2 * math.pi)  # cos(2 pi s / wl + phase) = 1
    return fit.amplitude_mm, fit.wavelength_mm, crest


def test_a_raised_camera_shrinks_the_wave(waves: dict[str, Any]) -> None:
    k = 1600.0 / 1616.0
    a0, w0, _ = _fit(waves["nominal"], "rec")
    a1, w1, _ = _fit(waves["raised"], "rec")
    # measured -1.996 % and -0.998 % against k**2 - 1 = -1.970 % and k - 1 = -0.990 %
    assert 100 * (a1 / a0 - 1) == pytest.approx(100 * (k**2 - 1), abs=0.1)
    assert 100 * (w1 / w0 - 1) == pytest.approx(100 * (k - 1), abs=0.05)


def test_a_turned_camera_moves_the_wave(waves: dict[str, Any]) -> None:
    shift = {}
    for name in ("nominal", "turned"):
        _, wl, rec = _fit(waves[name], "rec")
        _, _, true = _fit(waves[name], "true")
        shift[name] = (rec - true + wl / 2) % wl - wl / 2
    # (L - h) tan d = 1590 mm x tan 0.05 deg = 1.3875 mm (measured 1.3874)
    want = 1590.0 * math.tan(math.radians(0.05))
    assert shift["turned"] - shift["nominal"] == pytest.approx(want, abs=0.01)
    a0, _, _ = _fit(waves["nominal"], "rec")
    a1, _, _ = _fit(waves["turned"], "rec")
    assert a1 / a0 == pytest.approx(1.0, abs=2e-3)  # and nothing else


def _refraction_ratio(n: float, angle_deg: float) -> float:
    """1 - tan(r) / tan(i): how much shallower a layer looks along a ray at incidence i."""
    i = math.radians(angle_deg)
    return 1.0 - math.tan(math.asin(math.sin(i) / n)) / math.tan(i)


def test_a_wrong_index_or_depth_in_fsss(nominal_wave: tuple[Path, ReconResult],
                                        tmp_path: Path) -> None:
    """FS-SS's slope is the displacement over h* ~ (1 - 1/n) h_p: a wrong n or h_p scales
    the heights by the ratio of the two h*; a wrong h_p also moves the level by its error."""
    # the OrX wave (n = 1.49, 10 mm deep) as rendered and reconstructed without
    # imperfections (24 x 16 px windows), reconstructed again on a copy with wrong settings
    nominal_run, nominal_result = nominal_wave
    m = nominal_result.estimators["fsss"].metrics
    out = {"nominal": (m.amplitude_error_rel_pct, m.mean_height_error_rel_pct)}
    wave = tmp_path / "wave"
    shutil.copytree(nominal_run, wave, ignore=shutil.ignore_patterns("recon"))
    for name, extra in (("index", {"index_error": 0.01}),
                        ("depth", {"mean_height_error_mm": 0.2})):
        r = reconstruct_fsss(wave, FSSSRunSettings(window_px=(24, 16), **extra),
                             progress=False, figures=False)
        m = r.estimators["fsss"].metrics
        out[name] = (m.amplitude_error_rel_pct, m.mean_height_error_rel_pct)
    alpha = {n: 1.0 - 1.0 / n for n in (1.49, 1.50)}
    want_index = 100.0 * (alpha[1.49] / alpha[1.50] - 1.0)  # -1.342 %
    want_depth = 100.0 * (10.0 / 10.2 - 1.0)  # -1.961 %
    assert out["index"][0] - out["nominal"][0] == pytest.approx(want_index, abs=0.05)
    assert out["depth"][0] - out["nominal"][0] == pytest.approx(want_depth, abs=0.05)
    assert out["index"][1] == pytest.approx(out["nominal"][1], abs=0.01)  # the level stays
    assert out["depth"][1] - out["nominal"][1] == pytest.approx(2.0, abs=0.05)  # +0.2 mm


def test_a_wrong_index_in_stereo(flats: dict[str, Path], tmp_path: Path) -> None:
    """The stereo estimators turn the flat's apparent depth into a thickness through
    1 - tan(r)/tan(i) at the cameras' 10 deg: a higher assumed index makes it thicker."""
    run = tmp_path / "flat"
    shutil.copytree(flats["nominal"], run, ignore=shutil.ignore_patterns("recon"))
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    wrong = reconstruct_stereo(run, StereoRunSettings(estimator="all", calibration="pinhole",
                                                      index_error=0.01),
                               progress=False, figures=False)
    want = 100.0 * (_refraction_ratio(1.49, 10.0) / _refraction_ratio(1.50, 10.0) - 1.0)
    for est in ("dz", "slope", "exact"):
        change = (wrong.estimators[est].value("mean_height_error_rel_pct") or 0.0) \
            - _mean_error_pct(flats["nominal"], est)
        assert change == pytest.approx(want, abs=0.05), (est, change, want)  # -1.22 %


def test_a_camera_that_moves_before_the_measurement_tilts_the_surface(
        waves: dict[str, Any]) -> None:
    """Turned by d between the flat reference and the measurement, the camera sees the whole
    pattern displaced by L tan d on the pattern plane; FS-SS reads it as a uniform slope
    -L tan d / h*: a tilt of the whole surface, 0.0085 for 0.001 deg here."""
    tilt = {}
    for name in ("nominal", "shaken"):
        h = waves[name]
        e = h.elevation_mm["fsss"] - h.true_mm
        xx, yy = np.meshgrid(h.x_mm, h.y_mm)
        ok = np.isfinite(e)
        c = np.linalg.lstsq(np.stack([np.ones(ok.sum()), xx[ok], yy[ok]], axis=1), e[ok],
                            rcond=None)[0]
        tilt[name] = (float(c[1]), float(c[2]))
    h_star = waves["shaken_result"].diagnostics.h_star_mm
    want = -1600.0 * math.tan(math.radians(0.001)) / h_star
    # measured -0.008483 against -0.008474
    assert tilt["shaken"][0] - tilt["nominal"][0] == pytest.approx(want, rel=0.01)
    assert abs(tilt["shaken"][1] - tilt["nominal"][1]) < 1e-4
    # the truth follows the reference camera: the PIV's error against it is unchanged
    piv = {n: waves[f"{n}_result"].piv_interior["vertical"].rms_px for n in ("nominal", "shaken")}
    assert piv["shaken"] == pytest.approx(piv["nominal"], abs=0.005)


#: 0.5 % radial distortion at the sensor's corner of the 256 px vertical camera (0.9 px
#: there; the target's outer dots move by up to 0.19 px).
LENS_CORNER = 0.005


@pytest.fixture(scope="module")
def lenses(tmp_path_factory: pytest.TempPathFactory, image_cache_dir: Path) -> dict[str, Any]:
    """The vertical camera's target images through an ideal lens (the nominal flat's, from
    the run's image cache where :func:`flats` rendered them) and through a distorting one."""
    root = tmp_path_factory.mktemp("lens")
    args = [a for a in FLAT if a not in ("--images", "calib_z0", "calib_z1", "reference",
                                         "measurement")]
    ideal = root / "ideal"
    assert main(["render", "flat_plexiglas_20mm", "-o", str(ideal), *args, "--cameras",
                 "vertical", "--images", "calib_z0", "calib_z1", "--image-cache",
                 str(image_cache_dir)]) == 0
    cam = load_run(ideal).cameras["vertical"]
    corner_r2 = ((cam.width_px - 1) / 2 / cam.fx_px) ** 2 + ((cam.height_px - 1) / 2
                                                           / cam.fy_px) ** 2
    k1 = LENS_CORNER / corner_r2
    lens = root / "lens"
    assert main(["render", "flat_plexiglas_20mm", "-o", str(lens), *args, "--cameras",
                 "vertical", "--images", "calib_z0", "calib_z1", "--set",
                 f"imperfections.lens_distortion={{vertical = [{k1!r}, 0]}}"]) == 0
    return {"ideal": load_run(ideal), "lens": load_run(lens), "k1": k1}


def test_a_distorting_lens_moves_each_dot_radially(lenses: dict[str, Any]) -> None:
    """Every target dot moves from its ideal image position by k1 r^2 times its distance
    from the principal point (the centroid of a dot a fraction of a percent larger is
    its centre's image to far below the 0.005 px detection noise)."""
    ideal, lens, k1 = lenses["ideal"], lenses["lens"], lenses["k1"]
    cam = ideal.cameras["vertical"]
    assert not lens.cameras["vertical"].distorted  # the run's camera stays ideal
    assert lens.scene.imperfections.lens_distortion == {"vertical": (k1, 0.0)}
    a = detect_dots(ideal.image("vertical", "calib_z0")).centres_px
    b = detect_dots(lens.image("vertical", "calib_z0")).centres_px
    pairs = np.argmin(np.linalg.norm(a[:, None] - b[None], axis=2), axis=1)
    xn = (a[:, 0] - cam.cx_px) / cam.fx_px
    yn = (a[:, 1] - cam.cy_px) / cam.fy_px
    r2 = xn**2 + yn**2
    want = np.stack([cam.fx_px * xn, cam.fy_px * yn], axis=1) * (k1 * r2)[:, None]
    got = b[pairs] - a
    far = r2 > 0.25 * r2.max()  # moved by up to 0.19 px
    assert far.sum() >= 12
    # measured: ratio 1.0004, residual 0.002 px (the detection's noise, 1 % of the shift)
    ratio = float(np.sum(got[far] * want[far]) / np.sum(want[far] ** 2))
    assert ratio == pytest.approx(1.0, abs=0.02)
    assert float(np.sqrt(np.mean((got - want) ** 2))) < 0.01


def test_a_distortion_is_left_in_a_pinhole_residual_and_fitted_away(
        lenses: dict[str, Any]) -> None:
    """Without a distortion model the pinhole fit's residual grows tenfold (the radial
    shift's part that no pinhole takes up: 0.05 px RMS here); with one it falls back to
    the ideal lens's 0.005 px, and the fitted k1 is the rendered one."""
    rms = {}
    for name in ("ideal", "lens"):
        for dist in (False, True):
            res = calibrate_run(lenses[name], model="pinhole",
                                options=CalibrationOptions(distortion=dist))["vertical"]
            rms[name, dist] = res.residual_rms_px
            if name == "lens" and dist:
                k1_fit = float(res.mapping.distortion[0])  # type: ignore[attr-defined]
    assert rms["lens", False] > 5 * rms["ideal", False]
    assert rms["lens", True] < 1.5 * rms["ideal", True]
    # k1 is correlated with the higher orders over a small field of view: measured 2.5 % off
    assert k1_fit == pytest.approx(lenses["k1"], rel=0.1)


def test_centroid_noise_shows_in_the_calibration_residual(lenses: dict[str, Any]) -> None:
    """Gaussian noise of s px per coordinate on each of the n detected dots leaves a least-
    squares pinhole fit (p = 10 parameters over 2n coordinates) an RMS residual of
    sqrt(2 s^2 (1 - p / 2n) + r0^2), r0 the noise-free residual; the same magnitude
    draws the same realisation, the scene's setting reaches the calibration."""
    run = lenses["ideal"]
    clean = calibrate_run(run, model="pinhole")["vertical"]
    n = sum(len(p.match.image_px) for p in clean.planes)
    s = 0.1
    noisy = calibrate_run(run, model="pinhole", options=CalibrationOptions(
        centroid_noise_px=s))["vertical"]
    want = math.sqrt(2 * s**2 * (1 - 10 / (2 * n)) + clean.residual_rms_px**2)
    # the chi distribution of 2n - p degrees of freedom: a relative spread of 1/sqrt(2(2n - p)),
    # 7.5 % for the 50 dots here; measured 0.1368 px against 0.1342
    spread = 1 / math.sqrt(2 * (2 * n - 10))
    assert noisy.residual_rms_px == pytest.approx(want, rel=3 * spread), (n, want)
    again = calibrate_run(run, model="pinhole", options=CalibrationOptions(
        centroid_noise_px=s))["vertical"]
    assert again.residual_rms_px == noisy.residual_rms_px
    from fslab.reconstruct.calibration import calibrate_target_images

    setup = dataclasses.replace(run.scene.calibration, centroid_noise_px=s)
    images = [run.image("vertical", f"calib_z{k}") for k in range(2)]
    via_scene = calibrate_target_images(images, setup, name="vertical")
    assert via_scene.residual_rms_px == noisy.residual_rms_px
