"""A lab's path: rendered TIFFs and a handwritten setup file, imported and reconstructed.

The run is rendered, then only what a lab would have is kept (the 16-bit TIFF
images under the lab's own file names and a setup file written from the
scene's values: no manifest, no EXR, no truth). It is imported, reconstructed
with both methods, and its heights are compared with the rendered run's: the
import (TIFF quantisation, the pinhole calibrated from the target images)
must add far less than the methods' own error against the exact surface at
this size. A target without fslab's markers, located by hand-given points,
must give the same heights as the marked one.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.labsetup import read_setup
from fslab.reconstruct.labimport import import_run, read_camera_image
from fslab.rundir import load_run

#: 128 px at 0.25 mm/px: a 32 mm view of a 30 mm slab, a 9 x 9 target at 4 mm pitch.
SMALL = [
    "--set", "cameras.resolution_px=128", "--set", "cameras.pixel_pitch_um=26.8",
    "--set", "pattern.size_mm=[50, 50]", "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[30, 30]", "--set", "calibration.size_mm=[50, 50]",
    "--set", "calibration.rows=9", "--set", "calibration.cols=9",
    "--set", "calibration.pitch_mm=4.0", "--set", "calibration.dot_diameter_mm=1.2",
    # two target planes 1.87 mm apart (the thesis's), the two target files the lab's setup
    # names: in this 50 mm field a plane high in the layer leaves a tilted camera's view
    "--set", "calibration.shift_mm=1.87",
    "--set", "interface.amplitude_mm=0.3", "--spp", "2", "-q",
]
CAMERAS = ("vertical", "left", "right")


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((a - b) ** 2)))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The rendered run (three cameras) and the same calibration without markers."""
    root = tmp_path_factory.mktemp("lab")
    assert main(["render", "plexiglas_wave_orx", "-o", str(root / "orig"), *SMALL]) == 0
    assert main(["render", "plexiglas_wave_orx", "-o", str(root / "plain"), *SMALL,
                 "--cameras", "left", "right", "--images", "calib_z0", "calib_z1",
                 "--set", "calibration.markers=none"]) == 0
    return root


def _lab_folder(root: Path, calib_from: str = "orig") -> Path:
    """What a lab keeps: TIFFs under its own names, nothing else of the run."""
    lab = root / f"lab_{calib_from}"
    shutil.rmtree(lab, ignore_errors=True)
    names = {"calib_z0": "target_z0", "calib_z1": "target_z1", "reference": "ref",
             "flat_reference": "flat", "measurement": "meas_0001"}
    for cam in CAMERAS:
        (lab / f"cam_{cam}").mkdir(parents=True)
        for image, own in names.items():
            src = root / (calib_from if image.startswith("calib") and cam != "vertical"
                          else "orig") / "images" / cam / f"{image}.tif"
            shutil.copy(src, lab / f"cam_{cam}" / f"{own}.tif")
    return lab


def _setup(root: Path, lab: Path, *, markers: str = "origin_and_axis") -> Path:
    """A setup file written by hand from what the lab knows of the scene."""
    scene = load_run(root / "orig").scene
    lines = [
        'name = "orx-lab"',
        "[interface]",
        # the level at rest, as measured; the flat reference was taken at it
        f"mean_height_mm = {scene.interface.footprint_mean_mm:.4f}",
        'kind = "cosine"', "wavelength_mm = 20.0", "orientation_deg = 0.0",
        "[stack]", 'kind = "solid"', "index = 1.49", "footprint_mm = [30, 30]",
        "[pattern]", "dot_diameter_mm = 0.8",
        "[target]", "rows = 9", "cols = 9", "pitch_mm = 4.0", "dot_diameter_mm = 1.2",
        "planes_mm = [0.0, 1.87]", f'markers = "{markers}"',
    ]
    cams = load_run(root / "orig").cameras
    for cam, angle in zip(CAMERAS, (0, -10, 10), strict=True):
        d = f"cam_{cam}"
        lines += [f"[cameras.{cam}]", f"angle_deg = {angle}",
                  f'calibration = ["{d}/target_z0.tif", "{d}/target_z1.tif"]',
                  f'measurement = "{d}/meas_*.tif"',
                  f'{"flat_reference" if cam == "vertical" else "reference"} = '
                  f'"{d}/{"flat" if cam == "vertical" else "ref"}.tif"']
        if markers == "none":
            # read off the target image by hand: a pixel or two off the dot centres
            origin = cams[cam].project(np.array([[0.0, 0.0, 0.0]]))[0] + (1.2, -0.8)
            x_point = cams[cam].project(np.array([[8.0, 0.0, 0.0]]))[0] + (-1.0, 1.5)
            lines += [f"target_origin_px = [{origin[0]:.1f}, {origin[1]:.1f}]",
                      f"target_x_px = [{x_point[0]:.1f}, {x_point[1]:.1f}]"]
    path = lab / "setup.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def reconstructed(rendered: Path) -> dict[str, Path]:
    """The rendered run, its import, and the import of the unmarked target, reconstructed."""
    lab = _lab_folder(rendered)
    assert main(["import", str(_setup(rendered, lab)), "--images", str(lab), "-o",
                 str(rendered / "imp"), "-q"]) == 0
    plain = _lab_folder(rendered, "plain")
    assert main(["import", str(_setup(rendered, plain, markers="none")), "--images",
                 str(plain), "-o", str(rendered / "imp_plain"), "-q"]) == 0
    runs = {"orig": rendered / "orig", "imp": rendered / "imp",
            "imp_plain": rendered / "imp_plain"}
    # the figures of the import only: its tests look at them, the other runs' numbers
    figures = {key: [] if key == "imp" else ["--no-figures"] for key in runs}
    for key, run in runs.items():
        assert main(["reconstruct", str(run), "--method", "stereo", "--estimator", "all",
                     "-q", *figures[key]]) == 0
    for key in ("orig", "imp"):
        assert main(["reconstruct", str(runs[key]), "--method", "fsss", "-q",
                     *figures[key]]) == 0
    return runs


def test_import_has_no_truth_and_keeps_the_files(reconstructed: dict[str, Path]) -> None:
    run = load_run(reconstructed["imp"])
    assert not run.has_truth and run.manifest.lab is not None
    # the periodic level extends the wave over a rendered slab's footprint; a lab's setup
    # names no tank outline (its footprint_mm is the stereo grid's), so its wave's own
    # mean is h_p
    orig = load_run(reconstructed["orig"])
    lev_orig = orig.result("fsss").diagnostics.level
    lev_imp = run.result("fsss").diagnostics.level
    assert lev_orig["level"] == lev_imp["level"] == "periodic"
    assert tuple(lev_orig["footprint_mm"]) == orig.scene.stack.footprint_mm
    assert lev_imp["footprint_mm"] is None and lev_imp["footprint_wave_mean_mm"] == 0.0
    assert set(run.cameras) == set(CAMERAS)
    assert run.manifest.lab.camera_source == {c: "calibrated" for c in CAMERAS}
    assert max(run.manifest.lab.calibration_rms_px.values()) < 0.1  # px, a rendered target
    src = Path(run.manifest.lab.sources["left"]["measurement"])
    assert src.name == "meas_0001.tif"  # the glob resolved to the lab's file
    # the TIFF copy keeps the lab's numbers; the reconstruction reads them / 65535
    raw = read_camera_image(src).raw
    np.testing.assert_array_equal(run.image("left", "measurement", fmt="tif"), raw)
    np.testing.assert_allclose(run.image("left", "measurement"), raw / 65535.0, atol=1e-7)
    result = run.result("stereo")
    assert not result.has_truth and result.calibration["left"].residual_rms_px < 0.1
    assert any("camera 'left' has no mask" in w for w in result.warnings)
    # the quality a run without truth can show: peak ratios, replaced vectors, a figure
    vec = np.load(run.recon_dir("stereo") / "vectors_left.npz")
    ok = vec["valid"]
    assert ok.any() and (vec["peak_ratio"][ok] >= 1.0).all() and vec["replaced"].dtype == bool
    for method in ("stereo", "fsss"):
        for figure in ("quality.png", "calibration.png"):  # calibrated from the targets
            assert (run.recon_dir(method) / figure).is_file()


@pytest.mark.parametrize(("method", "estimator"), [("fsss", "fsss"), ("stereo", "exact")])
def test_imported_heights_match_the_rendered_run(reconstructed: dict[str, Path], method: str,
                                                 estimator: str) -> None:
    orig = np.load(reconstructed["orig"] / "recon" / method / "height.npz")
    imp = np.load(reconstructed["imp"] / "recon" / method / "height.npz")
    np.testing.assert_allclose(imp["x_mm"], orig["x_mm"], atol=0.02)  # mm: grid of vectors
    key = f"elevation_{estimator}_mm"
    both = np.isfinite(orig[key]) & np.isfinite(imp[key])
    assert both.sum() > 0.8 * np.isfinite(orig[key]).sum()
    offset = 0.0
    if method == "fsss":
        # A lab's FS-SS levels the fitted wave's own mean at mean_height_mm (a liquid's level
        # at rest); the rendered run levels the wave's mean over the slab's footprint there.
        # The setup gives the footprint mean as its level, so the two differ by the wave's
        # footprint mean less its own: -64 um on this 30 mm slab (A lambda / (pi X) at most).
        iface = load_run(reconstructed["orig"]).scene.interface
        offset = iface.footprint_mean_mm - iface.mean_height_mm
    d = imp[key][both] - orig[key][both]
    own_error = _rms(orig[key][both], orig["true_mm"][both])
    # the shape: measured at 128 px, FS-SS 0.3 um against a 31 um error; exact 20 um against
    # 480 um. FS-SS's slope-to-height scale follows the absolute level (the finite-amplitude
    # correction), so a level moved by the offset scales the wave by offset / h: on this wave
    # 64 um / 20 mm of its 0.3 mm amplitude, 1 um at the crests (0.54 um RMS measured)
    scale = abs(offset) / float(np.nanmean(orig["true_mm"])) * float(np.nanmax(
        np.abs(orig["true_mm"] - np.nanmean(orig["true_mm"]))))
    assert float(d.std()) < 0.25 * own_error + scale, (d.std(), own_error, scale)
    # the level: the offset is computed from the fitted wave in each run, so it carries the
    # fit's amplitude and phase errors, about 1 % at 128 px (0.5 um of the 64 um measured)
    assert abs(d.mean() - offset) < 0.02 * abs(offset) + 0.25 * own_error, (d.mean(), offset)


def test_a_target_without_markers_located_by_hand(reconstructed: dict[str, Path]) -> None:
    marked = np.load(reconstructed["imp"] / "recon" / "stereo" / "height.npz")
    plain = np.load(reconstructed["imp_plain"] / "recon" / "stereo" / "height.npz")
    orig = np.load(reconstructed["orig"] / "recon" / "stereo" / "height.npz")
    key = "elevation_exact_mm"
    both = np.isfinite(marked[key]) & np.isfinite(plain[key])
    diff = _rms(plain[key][both], marked[key][both])
    assert diff < 0.25 * _rms(orig[key][both], orig["true_mm"][both])
    res = load_run(reconstructed["imp_plain"]).result("stereo").calibration
    assert res["left"].residual_rms_px < 0.1 and res["right"].residual_rms_px < 0.1


def test_import_errors_are_one_line_and_write_nothing(rendered: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    lab = _lab_folder(rendered)
    setup = _setup(rendered, lab)
    text = setup.read_text()
    out = tmp_path / "run"

    def fails(body: str, expect: str) -> None:
        bad = tmp_path / "bad.toml"
        bad.write_text(body)
        capsys.readouterr()
        assert main(["import", str(bad), "--images", str(lab), "-o", str(out), "-q"]) == 2
        lines = capsys.readouterr().err.strip().splitlines()
        errors = [ln for ln in lines if ": error: " in ln]  # the others: cameras calibrated
        assert len(errors) == 1 and errors == lines[-1:] and expect in errors[0], lines
        assert not out.exists()

    fails(text.replace("cam_left/ref.tif", "cam_left/missing.tif"), "missing.tif")
    fails(text.replace('"cam_right/meas_*.tif"', '"cam_right/*.tif"'), "matches 5 files")
    fails(text + "[images]\nbit_depth = 12\n", "above 12-bit")
    fails(text.replace("planes_mm = [0.0, 1.87]", "planes_mm = [0.0, 1.87, 3.74]"),
          "2 target images for 3 planes")
    fails(text.replace("rows = 9", "rowz = 9"), "target.rowz: unknown field; allowed:")
    fails(text.replace('markers = "origin_and_axis"', 'markers = "none"'),
          "give target_origin_px and target_x_px")
    # a random-dot image where the target should be
    fails(text.replace("cam_left/target_z0.tif", "cam_left/ref.tif"),
          "camera 'left': plane z = 0 mm (")
    # a pattern, not a blank frame (that is refused first): only its size is wrong
    small = np.random.default_rng(1).integers(0, 65536, (64, 64)).astype(np.uint16)
    import tifffile

    tifffile.imwrite(lab / "cam_left" / "small.tif", small)
    fails(text.replace("cam_left/ref.tif", "cam_left/small.tif"), "64x64 px")
    rgb = np.zeros((128, 128, 3), dtype=np.uint8)
    tifffile.imwrite(lab / "cam_left" / "rgb.tif", rgb)
    fails(text.replace("cam_left/ref.tif", "cam_left/rgb.tif"), "3-channel image")


def test_setup_and_cli_options(reconstructed: dict[str, Path], tmp_path: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    # a copy: the reconstructions below replace the run's FS-SS result, which other tests
    # of the shared fixture read
    run = tmp_path / "imp"
    shutil.copytree(reconstructed["imp"], run, symlinks=True)
    # a mask from the command line: only the left half of the vertical camera correlates
    mask = np.zeros((128, 128), dtype=np.uint8)
    mask[:, :64] = 255
    import cv2

    cv2.imwrite(str(tmp_path / "half.png"), mask)
    half = f"vertical={tmp_path / 'half.png'}"
    # the file's sense is said: without it, or a camera the run does not have, is refused
    for extra, needle in (([], "give --mask-sense keep"),
                          (["--mask-sense", "keep", "--mask", f"vertcal={tmp_path}/half.png"],
                           "the run has no camera 'vertcal'; its cameras: ")):
        assert main(["reconstruct", str(run), "--method", "fsss", "--mask", half, *extra,
                     "-q", "--no-figures"]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1, err
    # exclude (OpenPIV's and PIVlab's sense): the left half is left out
    assert main(["reconstruct", str(run), "--method", "fsss", "--mask", half,
                 "--mask-sense", "exclude", "-q", "--no-figures"]) == 0
    vec = np.load(run / "recon" / "fsss" / "vectors_vertical.npz")
    assert not np.isfinite(vec["u_px"][:, vec["x_px"] < 64 - 16]).any()
    assert np.isfinite(vec["u_px"][:, vec["x_px"] > 96]).all()
    assert main(["reconstruct", str(run), "--method", "fsss", "--mask", half,
                 "--mask-sense", "keep", "--median-threshold", "3",
                 "--replace", "off", "-q", "--no-figures"]) == 0
    res = load_run(run).result("fsss")
    assert res.settings.validation == {"median_threshold": 3.0, "median_radius": 1,
                                          "min_peak_ratio": None, "replace_outliers": False,
                                          "windows_px": None, "max_refine": None}
    vec = np.load(run / "recon" / "fsss" / "vectors_vertical.npz")
    right = vec["x_px"] > 64 + 16  # windows entirely in the masked half
    assert not np.isfinite(vec["u_px"][:, right]).any()
    assert np.isfinite(vec["u_px"][:, vec["x_px"] < 32]).all()
    # the setup's [piv] is the default; a polygon mask is stored with the run
    lab = _lab_folder(reconstructed["orig"].parent)
    setup = _setup(reconstructed["orig"].parent, lab)
    setup.write_text(setup.read_text().replace(
        "[cameras.vertical]", "[piv]\nmin_peak_ratio = 1.3\nreplace_outliers = false\n"
        "[cameras.vertical]\nmask_polygon_px = [[0, 0], [90, 0], [90, 127], [0, 127]]"))
    assert read_setup(setup).piv.min_peak_ratio == 1.3
    out = import_run(setup, lab, tmp_path / "masked", progress=False)
    masked = load_run(out)
    assert masked.manifest.lab is not None and masked.manifest.lab.masks == ("vertical",)
    m = masked.mask("vertical")
    assert m is not None and m[:, :90].all() and not m[:, 92:].any()
    assert main(["reconstruct", str(out), "--method", "fsss", "-q", "--no-figures"]) == 0
    assert masked.result("fsss").settings.validation["min_peak_ratio"] == 1.3
    assert not any("no mask" in w for w in masked.result("fsss").warnings)
    # a mask file in OpenPIV's and PIVlab's sense: its non-zero pixels are left out; the
    # run's masks/vertical.png keeps the others. A file that marks a speck, read so, keeps
    # almost every pixel: said in one warning line
    cv2.imwrite(str(lab / "half.png"), mask)
    speck = np.zeros_like(mask)
    speck[:4, :4] = 255
    cv2.imwrite(str(lab / "speck.png"), speck)
    base = _setup(reconstructed["orig"].parent, lab).read_text()
    for name, sense in (("half", "exclude"), ("speck", "exclude")):
        setup.write_text(base.replace("[cameras.vertical]", f'[cameras.vertical]\nmask = '
                                      f'"{name}.png"\nmask_sense = "{sense}"'))
        said: list[str] = []
        out = import_run(setup, lab, tmp_path / name, progress=False, report=said.append)
        m = load_run(out).mask("vertical")
        assert m is not None and np.array_equal(m, cv2.imread(str(lab / f"{name}.png"),
                                                              cv2.IMREAD_GRAYSCALE) == 0)
        warned = [w for w in said if "may" in w or "inverted" in w]
        assert len(warned) == (name == "speck"), said
    setup.write_text(base.replace("[cameras.vertical]", '[cameras.vertical]\nmask = "half.png"'))
    with pytest.raises(ValueError, match=r"cameras\.vertical\.mask: give cameras\.vertical\."
                                         r"mask_sense"):
        import_run(setup, lab, tmp_path / "no_sense", progress=False)
    assert not (tmp_path / "no_sense").exists()


def test_three_target_planes_with_lens_distortion(tmp_path: Path) -> None:
    """A target on three planes, imported with OpenCV's distortion model fitted."""
    out = tmp_path / "three"
    assert main(["render", "plexiglas_wave_orx", "-o", str(out), *SMALL, "--cameras", "left",
                 "--images", "calib_z0", "calib_z1", "reference", "measurement",
                 "--set", "calibration.planes_mm=[0.0, 1.87, 3.74]"]) == 0
    run = load_run(out)
    assert run.manifest.images[:3] == ("calib_z0", "calib_z1", "calib_z2")
    lab = tmp_path / "lab"
    lab.mkdir()
    for name in run.manifest.images:
        shutil.copy(out / "images" / "left" / f"{name}.tif", lab / f"{name}.tif")
    (lab / "setup.toml").write_text(
        "[interface]\nmean_height_mm = 19.94\n"
        "[stack]\nkind = \"solid\"\nindex = 1.49\nfootprint_mm = [30, 30]\n"
        "[target]\nrows = 9\ncols = 9\npitch_mm = 4.0\ndot_diameter_mm = 1.2\n"
        "planes_mm = [0.0, 1.87, 3.74]\ndistortion = true\n"
        "[cameras.left]\nangle_deg = -10\n"
        'calibration = ["calib_z0.tif", "calib_z1.tif", "calib_z2.tif"]\n'
        'reference = "reference.tif"\nmeasurement = "measurement.tif"\n')
    imp = load_run(import_run(lab / "setup.toml", lab, tmp_path / "imp", progress=False))
    assert imp.manifest.lab is not None
    assert imp.manifest.lab.calibration_rms_px["left"] < 0.1
    # the distortion fitted to a distortion-free pinhole stays negligible across the view
    from fslab.reconstruct.calibration import PinholeMapping, calibrate_run, image_to_object

    res = calibrate_run(imp, model="pinhole")["left"]
    assert len(res.planes) == 3 and isinstance(res.mapping, PinholeMapping)
    uv = np.array([[0.0, 0.0], [127.0, 127.0], [64.0, 20.0]])
    true_cam = run.cameras["left"]
    xy_true = np.array([true_cam.intersect_plane(u, v, 0.0)[:2] for u, v in uv])
    xy = image_to_object(res.mapping, uv, z_mm=0.0)
    assert np.abs(xy - xy_true).max() < 0.05, (xy, xy_true)  # mm: 0.2 px at 0.25 mm/px
