"""A lab's input that would give a silently wrong run: each refused in one line, or warned.

Small synthetic images (random 8-bit patterns, 64 px) with a nominal camera: the
checks concern the files' names and the setup's values, not what the images show.
Frames are numbered by their names (times follow the numbers; cameras must agree),
hand-given target points must lie in the image and on a dot, a stack's layers are
the lab's (no default), and unreadable setup files are named.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import tifffile

from fslab.cli import main
from fslab.labsetup import read_setup, setup_from_dict
from fslab.reconstruct.calibration import CalibrationError, TargetSpec, index_grid
from fslab.reconstruct.calibration.detection import Dots
from fslab.reconstruct.labimport import frame_number, import_run
from fslab.rundir import load_run
from fslab.sections import SeriesSettings

N = 64  # px
NOMINAL = ["distance_mm = 1000", "focal_length_mm = 50", "pixel_pitch_um = 10"]
STACK = ["[stack]", 'kind = "solid"', "index = 1.49"]
RATE_HZ = 100.0


def _write(folder: Path, names: list[str], rng: np.random.Generator) -> None:
    for name in names:
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        tifffile.imwrite(folder / name, rng.integers(0, 256, (N, N)).astype(np.uint8))


def _camera(name: str, frames: str, *, angle_deg: float = 0.0) -> list[str]:
    return [f"[cameras.{name}]", f"angle_deg = {angle_deg}", *NOMINAL,
            f'{"flat_reference" if name == "vertical" else "reference"} = "ref.tif"',
            f'measurement = "{frames}"']


def _setup(folder: Path, *lines: str) -> Path:
    path = folder / "setup.toml"
    path.write_text("\n".join(["[interface]", "mean_height_mm = 20.0", *lines]) + "\n")
    return path


def _refused(setup: Path, images: Path, out: Path, expect: str,
             capsys: pytest.CaptureFixture[str]) -> str:
    """``fslab import`` exits 2 with one error line containing ``expect``; nothing at ``out``."""
    capsys.readouterr()
    assert main(["import", str(setup), "--images", str(images), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and expect in err[0], err
    assert not out.exists()
    return err[0]


# -- frame numbers ---------------------------------------------------------------------------

def test_frame_number_is_the_last_run_of_digits() -> None:
    assert frame_number(Path("cam2_img_0042.tif")) == 42
    assert frame_number(Path("run7/img.10.tif")) == 10  # the stem only
    assert frame_number(Path("film.tif")) is None


def test_frames_are_timed_by_their_numbers(tmp_path: Path, rng: np.random.Generator) -> None:
    _write(tmp_path, ["ref.tif", "f/img_10.tif", "f/img_0.tif", "f/img_3.tif", "f/img_1.tif"],
           rng)
    setup = _setup(tmp_path, *STACK, "[series]", f"frame_rate_hz = {RATE_HZ}",
                   *_camera("vertical", "f/img_*.tif"))
    lines: list[str] = []
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False,
                              report=lines.append))
    series = run.series
    assert series is not None and series.numbers == (0, 1, 3, 10)
    # t = number / rate: 0, 10, 30, 100 ms (by position it would be 0, 10, 20, 30 ms)
    np.testing.assert_allclose(series.times_s(), [0.0, 0.01, 0.03, 0.10], rtol=0, atol=1e-12)
    assert run.at_frame(3).time_s == pytest.approx(0.10, abs=1e-12)
    lab = run.manifest.lab
    assert lab is not None
    assert [Path(lab.sources["vertical"][f"measurement_{k:04d}"]).name for k in range(4)] == [
        "img_0.tif", "img_1.tif", "img_3.tif", "img_10.tif"]  # natural order
    gaps = [ln for ln in lines if "skips" in ln]
    assert gaps == ["warning: the time series skips 7 frame numbers (2, 4, 5, 6, 7, 8, 9) "
                    "between 0 and 10: each frame keeps its number's time"]


def test_a_reconstructed_series_keeps_the_numbers_and_times(tmp_path: Path,
                                                          rng: np.random.Generator) -> None:
    import csv

    import cv2

    from fslab.rundir import read_series

    flat = cv2.GaussianBlur(rng.random((N, N)), (0, 0), 1.0)
    flat = (255 * (flat - flat.min()) / np.ptp(flat)).astype(np.uint8)
    (tmp_path / "f").mkdir()
    tifffile.imwrite(tmp_path / "ref.tif", flat)
    for n in (0, 1, 3, 10):
        tifffile.imwrite(tmp_path / "f" / f"img_{n}.tif", np.roll(flat, 1, axis=1))
    setup = _setup(tmp_path, *STACK, "[series]", f"frame_rate_hz = {RATE_HZ}",
                   *_camera("vertical", "f/img_*.tif"))
    run = import_run(setup, tmp_path, tmp_path / "run", progress=False)
    assert main(["reconstruct", str(run), "--method", "fsss", "--jobs", "1", "-q",
                 "--no-figures"]) == 0
    result = read_series(run / "recon" / "fsss")
    assert [(r.frame, r.number) for r in result.rows] == [(0, 0), (1, 1), (2, 3), (3, 10)]
    np.testing.assert_allclose([r.time_s for r in result.rows], [0.0, 0.01, 0.03, 0.10],
                               rtol=0, atol=1e-12)
    with open(run / "recon" / "fsss" / "errors.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [row["number"] for row in table] == ["0", "1", "3", "10"]


def test_start_s_is_the_time_of_frame_number_zero(tmp_path: Path,
                                                   rng: np.random.Generator) -> None:
    _write(tmp_path, ["ref.tif", "f/img_5.tif", "f/img_6.tif"], rng)
    setup = _setup(tmp_path, *STACK, "[series]", "frame_rate_hz = 50.0", "start_s = 1.0",
                   *_camera("vertical", "f/img_*.tif"))
    series = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False)).series
    assert series is not None
    np.testing.assert_allclose(series.times_s(), [1.1, 1.12], rtol=0, atol=1e-12)


def test_cameras_whose_frame_numbers_differ_are_refused(tmp_path: Path,
                                                        rng: np.random.Generator,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    _write(tmp_path, ["ref.tif", *(f"left/img_{k}.tif" for k in (0, 1, 3, 7)),
                      *(f"right/img_{k}.tif" for k in (0, 1, 3, 10))], rng)
    setup = _setup(tmp_path, *STACK, "[series]", f"frame_rate_hz = {RATE_HZ}",
                   *_camera("left", "left/img_*.tif", angle_deg=-10),
                   *_camera("right", "right/img_*.tif", angle_deg=10))
    _refused(setup, tmp_path, tmp_path / "run",
             "the measurement frames differ between cameras at frame 3: left has 7 "
             "(img_7.tif), right has 10 (img_10.tif)", capsys)
    # one frame fewer: named too
    (tmp_path / "right" / "img_10.tif").unlink()
    _refused(setup, tmp_path, tmp_path / "run", "left has 7 (img_7.tif), right ends after 3 "
             "frames", capsys)


def test_frame_files_without_or_with_the_same_number(tmp_path: Path,
                                                     rng: np.random.Generator,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    _write(tmp_path, ["ref.tif", "f/img_01.tif", "f/img_1.tif", "g/img.tif", "g/img_2.tif"],
           rng)
    series = ["[series]", f"frame_rate_hz = {RATE_HZ}"]
    _refused(_setup(tmp_path, *STACK, *series, *_camera("vertical", "f/img_*.tif")),
             tmp_path, tmp_path / "run", "' are both frame 1: one file a frame number",
             capsys)
    _refused(_setup(tmp_path, *STACK, *series, *_camera("vertical", "g/img*.tif")),
             tmp_path, tmp_path / "run", "'img.tif' has no frame number", capsys)


def test_a_series_of_one_unnumbered_file_is_frame_zero(tmp_path: Path,
                                                       rng: np.random.Generator) -> None:
    _write(tmp_path, ["ref.tif", "meas.tif"], rng)
    setup = _setup(tmp_path, *STACK, "[series]", f"frame_rate_hz = {RATE_HZ}",
                   *_camera("vertical", "meas.tif"))
    series = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False)).series
    assert series is not None and series.numbers == (0,)


def test_series_numbers_are_checked() -> None:
    assert SeriesSettings(frames=3, numbers=(2, 5, 9)).times_s() == pytest.approx(
        (0.02, 0.05, 0.09))
    assert SeriesSettings(frames=2).frame_numbers() == (0, 1)
    with pytest.raises(ValueError, match=r"series\.numbers has 2 numbers for 3 frames"):
        SeriesSettings(frames=3, numbers=(0, 1))
    with pytest.raises(ValueError, match=r"series\.numbers=\[0, 3, 3\] is invalid: must "
                                         "increase"):
        SeriesSettings(frames=3, numbers=(0, 3, 3))
    with pytest.raises(ValueError, match=r"series\.numbers\[1\]=-1 is out of range"):
        SeriesSettings(frames=2, numbers=(0, -1))


# -- hand-given target points ----------------------------------------------------------------

def test_a_target_origin_outside_the_image_is_refused(tmp_path: Path,
                                                      rng: np.random.Generator,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    _write(tmp_path, ["ref.tif", "meas.tif", "t0.tif", "t1.tif"], rng)
    body = [*STACK, "[target]", 'markers = "none"', *_camera("vertical", "meas.tif"),
            'calibration = ["t0.tif", "t1.tif"]']
    _refused(_setup(tmp_path, *body, "target_origin_px = [5000, -3]",
                    "target_x_px = [40, 32]"), tmp_path, tmp_path / "run",
             "cameras.vertical.target_origin_px=[5000, -3] is outside its images (64 x 64 px:",
             capsys)
    _refused(_setup(tmp_path, *body, "target_origin_px = [32, 32]",
                    "target_x_px = [64, 32]"), tmp_path, tmp_path / "run",
             "cameras.vertical.target_x_px=[64, 32] is outside its images", capsys)


def _lattice(pitch_px: float = 10.0, shape: tuple[int, int] = (100, 120)) -> Dots:
    """Dots on a square lattice (a 9 x 9 target at ``pitch_px``), centred in the image."""
    h, w = shape
    i, j = np.meshgrid(np.arange(-4, 5), np.arange(-4, 5))
    centres = np.column_stack([w / 2 + pitch_px * i.ravel(), h / 2 + pitch_px * j.ravel()])
    n = len(centres)
    return Dots(centres_px=centres, areas_px2=np.full(n, 12.0),
                pixel_counts=np.full(n, 12, dtype=np.int64), image_shape=shape,
                threshold=0.5, n_rejected=0)


def test_index_grid_refuses_an_origin_point_off_its_dot() -> None:
    dots = _lattice()
    target = TargetSpec(rows=9, cols=9, pitch_mm=4.0, dot_diameter_mm=1.0, markers="none")
    # 3 px off the origin dot (a pitch is 10 px): the dot is taken
    match = index_grid(dots, target, origin_px=(63.0, 48.0), x_point_px=(80.0, 50.0))
    assert len(match) == 81
    # 6 px off, between two dots: more than half a pitch from the nearest
    with pytest.raises(CalibrationError, match=r"origin_px=\(65, 55\) is 7\.1 px from the "
                                               r"nearest dot, at \(60\.0, 50\.0\), more than "
                                               r"half the pitch \(10\.0 px here\)"):
        index_grid(dots, target, origin_px=(65.0, 55.0), x_point_px=(80.0, 55.0))
    with pytest.raises(CalibrationError, match=r"origin_px=\(5000, -3\) is outside the image "
                                               r"\(120 x 100 px"):
        index_grid(dots, target, origin_px=(5000.0, -3.0), x_point_px=(80.0, 50.0))


# -- the stack -------------------------------------------------------------------------------

BASE = {"interface": {"mean_height_mm": 20.0},
        "cameras": {"vertical": {"measurement": "m.tif", "flat_reference": "f.tif"}}}
TANK = {"kind": "tank", "index": 1.33, "air_gap_mm": 7.6, "glass_thickness_mm": 5.0,
        "glass_index": 1.52}


@pytest.mark.parametrize(("stack", "expect"), [
    (None, r"\[stack\] is missing: give kind \('solid' or 'tank'\) and index"),
    ({"footprint_mm": [30, 30]}, r"\[stack\]: a stack needs kind, index"),
    ({"kind": "solid"}, r"\[stack\]: kind = 'solid' needs index"),
    ({"kind": "tank", "index": 1.33},
     r"\[stack\]: kind = 'tank' needs air_gap_mm, glass_thickness_mm, glass_index"),
    ({**TANK, "air_gap_mm": -1.0}, r"stack\.air_gap_mm=-1(\.0)? is out of range: must be >= "),
    ({**TANK, "air_gap_mm": 10.0, "glass_thickness_mm": 12.0},
     r"interface\.mean_height_mm=20 is not above the tank's glass top at stack\.air_gap_mm "
     r"\+ stack\.glass_thickness_mm = 22 mm"),
])
def test_a_stack_without_its_layers_or_impossible_is_refused(stack: dict | None,
                                                             expect: str) -> None:
    data = dict(BASE) if stack is None else {**BASE, "stack": stack}
    with pytest.raises(ValueError, match=expect):
        setup_from_dict(data)


def test_a_complete_tank_reads() -> None:
    setup = setup_from_dict({**BASE, "stack": TANK})
    assert setup.stack.layers_below() == ((5.0, 1.52), (7.6, 1.0))
    assert setup.stack.base_z_mm == pytest.approx(12.6)


# -- messages that name the file or the field ------------------------------------------------

def test_a_setup_file_not_in_utf8_is_named(tmp_path: Path) -> None:
    text = "\n".join(["# Réservoir", "[interface]", "mean_height_mm = 20.0", *STACK,
                      "[cameras.vertical]", 'measurement = "m.tif"',
                      'flat_reference = "f.tif"', "distance_mm = 1000"]) + "\n"
    path = tmp_path / "setup.toml"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError, match=rf"setup file '{path}': not UTF-8 text \(byte 0xe9 "
                                         r"at offset 3\): TOML files are UTF-8"):
        read_setup(path)
    path.write_bytes(text.encode("utf-16"))
    with pytest.raises(ValueError, match=rf"setup file '{path}': UTF-16 text"):
        read_setup(path)
    path.write_bytes(text.encode("utf-8-sig"))  # with a byte-order mark: read
    assert read_setup(path).mean_height_mm == 20.0


@pytest.mark.parametrize(("field", "value", "expect"), [
    ("rows", math.nan, r"^target\.rows=nan is invalid: must be a whole number"),
    ("cols", math.nan, r"^target\.cols=nan is invalid: must be a whole number"),
    ("pitch_mm", math.nan, r"^target\.pitch_mm=nan is out of range: must be finite"),
    # the setup's own section and field, not the run's calibration section's
    ("planes_mm", [0.0, math.nan], r"^target\.planes_mm\[1\]=nan is out of range"),
    ("planes_mm", [5.0, 5.0], r"^target\.planes_mm=\[5\.0, 5\.0\] is invalid: needs at "
                              "least two different heights"),
    ("kind", "rings", r"^target\.kind='rings' is invalid"),
])
def test_a_bad_target_field_is_named(field: str, value: object, expect: str) -> None:
    with pytest.raises(ValueError, match=expect):
        setup_from_dict({**BASE, "stack": {"kind": "solid", "index": 1.49},
                         "target": {field: value}})


def test_a_piv_grid_of_one_row_is_named(tmp_path: Path, rng: np.random.Generator,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    """Images 12 px tall give one row of vectors: no height step to integrate over."""
    import cv2

    flat = cv2.GaussianBlur(rng.random((12, 128)), (0, 0), 1.0)
    flat = (255 * (flat - flat.min()) / np.ptp(flat)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "ref.tif", flat)
    tifffile.imwrite(tmp_path / "meas.tif", np.roll(flat, 1, axis=1))
    setup = _setup(tmp_path, *STACK, *_camera("vertical", "meas.tif"))
    assert main(["import", str(setup), "--images", str(tmp_path), "-o", str(tmp_path / "run"),
                 "-q"]) == 0
    capsys.readouterr()
    assert main(["reconstruct", str(tmp_path / "run"), "--method", "fsss", "-q",
                 "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "camera 'vertical': its PIV grid is 24 x 1 vectors on its " \
        "128 x 12 px images: the heights need at least 2 x 2" in err[0], err


def test_a_singular_calibration_names_the_camera_and_files(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """Whatever degenerate point set reaches a solver, the error says what was calibrated."""
    import fslab.reconstruct.calibration.calibrate as calibrate
    from fslab.sections import CalibrationSetup

    def singular(*_args: object, **_kw: object) -> None:
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(calibrate, "calibrate_planes", singular)
    images = [np.zeros((N, N), np.float32)] * 2
    with pytest.raises(CalibrationError, match=r"camera 'left': the target images \(a\.tif, "
                                               r"b\.tif\) on planes_mm = \[0\.0, 1\.87\] give a "
                                               r"singular system \(Singular matrix\)"):
        calibrate.calibrate_target_images(images, CalibrationSetup(), name="left",
                                          labels=["a.tif", "b.tif"])


def test_stereo_on_nominal_cameras_says_they_have_no_target_images(
        tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    _write(tmp_path, ["ref.tif", "meas.tif"], rng)
    setup = _setup(tmp_path, *STACK, *_camera("left", "meas.tif", angle_deg=-10),
                   *_camera("right", "meas.tif", angle_deg=10))
    assert main(["import", str(setup), "--images", str(tmp_path), "-o", str(tmp_path / "run"),
                 "-q"]) == 0
    capsys.readouterr()
    assert main(["reconstruct", str(tmp_path / "run"), "--method", "stereo", "-q",
                 "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "camera 'left' has no target images (its camera is 'nominal', " \
        "from the setup file): a 'pinhole' calibration needs the target images" in err[0], err


# -- files that are not camera images, and text the setup misreads ---------------------------

def test_a_folder_named_as_an_image_or_as_the_setup_is_named(
        tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    _write(tmp_path, ["meas.tif"], rng)
    (tmp_path / "ref.tif").mkdir()
    setup = _setup(tmp_path, *STACK, *_camera("vertical", "meas.tif"))
    _refused(setup, tmp_path, tmp_path / "run",
             f"cameras.vertical.flat_reference: {str(tmp_path / 'ref.tif')!r} is a folder, "
             "not an image file", capsys)
    _refused(tmp_path, tmp_path, tmp_path / "run",
             f"setup file {str(tmp_path)!r} is a folder: name the TOML file in it", capsys)


@pytest.mark.parametrize("value", [0, 4095])
def test_a_blank_image_is_refused(value: int, tmp_path: Path, rng: np.random.Generator,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A frame of one value (no light, a capped lens) has no pattern: refused, not imported."""
    _write(tmp_path, ["meas.tif"], rng)
    tifffile.imwrite(tmp_path / "ref.tif", np.full((N, N), value, np.uint16))
    setup = _setup(tmp_path, *STACK, *_camera("vertical", "meas.tif"))
    _refused(setup, tmp_path, tmp_path / "run",
             f"ref.tif: every pixel is {value}: a blank frame", capsys)


def test_a_planar_colour_tiff_is_named_as_three_channels(
        tmp_path: Path, rng: np.random.Generator, capsys: pytest.CaptureFixture[str]) -> None:
    _write(tmp_path, ["meas.tif"], rng)
    planes = rng.integers(0, 256, (3, N, N)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "ref.tif", planes, photometric="rgb", planarconfig="separate")
    setup = _setup(tmp_path, *STACK, *_camera("vertical", "meas.tif"))
    _refused(setup, tmp_path, tmp_path / "run", "ref.tif: a 3-channel image", capsys)


@pytest.mark.parametrize(("top", "interface", "expect"), [
    ([], ['kind = "cosnie"', "wavelength_mm = 20.0"],
     "interface.kind='cosnie' is invalid with interface.wavelength_mm"),
    ([], ["wavelength_mm = 20.0"], "interface.kind='unknown' is invalid with"),
    ([], ["kind = 3"], "interface.kind=3 is invalid: must be a string"),
    (["name = 5"], [], "name=5 is invalid: must be a string (in quotes)"),
    (["description = 2026-03-12"], [], "description=datetime.date(2026, 3, 12) is invalid"),
    ([], ['kind = "cosine"', "wavelength_mm = 20.0"], None),
])
def test_interface_kind_and_texts_are_checked(top: list[str], interface: list[str],
                                              expect: str | None, tmp_path: Path) -> None:
    """A wavelength sets the PIV window only for a wave: with another kind it would be
    ignored, so it is refused; ``name`` and ``description`` are strings, not numbers."""
    path = tmp_path / "setup.toml"
    path.write_text("\n".join([*top, "[interface]", "mean_height_mm = 20.0", *interface, *STACK,
                               *_camera("vertical", "meas.tif")]) + "\n")
    if expect is None:
        assert read_setup(path).interface["kind"] == "cosine"
        return
    with pytest.raises(ValueError, match=re.escape(expect)):
        read_setup(path)
