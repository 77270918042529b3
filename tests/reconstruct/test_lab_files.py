"""Lab files through ``fslab import``: every format, films in one file, strict setup files.

Small synthetic images (a random pattern, or a checkerboard of a known period)
are written with each format's own writer, imported with
:func:`fslab.reconstruct.labimport.import_run` and read back from the run: the
run's TIFF copy holds the file's numbers, the reconstruction's floats those
numbers over ``2**bits - 1``, with the bit depth the file declares.
"""

from __future__ import annotations

import copy
import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from fslab.cli import main
from fslab.labsetup import setup_from_dict
from fslab.reconstruct.labimport import import_run
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import load_run, write_exr
from tests.reconstruct._boards import board
from tests.render._scenes import small_scene_dict

N = 64  # px: the import checks types and sizes, not what the images show
NOMINAL = ['distance_mm = 1000', 'focal_length_mm = 50', 'pixel_pitch_um = 10']


def _setup(folder: Path, camera: list[str], extra: str = "", *,
           mean_height_mm: float = 20.0) -> Path:
    path = folder / "setup.toml"
    stack = [] if "[stack]" in extra else ["[stack]", 'kind = "solid"', "index = 1.49"]
    path.write_text("\n".join(["[interface]", f"mean_height_mm = {mean_height_mm}", *stack,
                               extra, "[cameras.vertical]", *camera]) + "\n")
    return path


def _png_sbit(path: Path, data: np.ndarray, bits: int) -> None:
    ok, buf = cv2.imencode(".png", data)
    assert ok
    png = buf.tobytes()
    chunk = b"sBIT" + bytes([bits])
    sbit = struct.pack(">I", 1) + chunk + struct.pack(">I", zlib.crc32(chunk))
    path.write_bytes(png[:33] + sbit + png[33:])  # after the signature and IHDR


def _cv2(path: Path, data: np.ndarray) -> None:
    assert cv2.imwrite(str(path), data)


#: name, suffix, bits in the file, its writer
FORMATS: list[tuple[str, str, int, Callable[[Path, np.ndarray], None]]] = [
    ("bmp", ".bmp", 8, _cv2),
    ("jpeg", ".jpg", 8, _cv2),
    ("png16", ".png", 16, _cv2),
    ("png12-sbit", ".png", 12, lambda p, d: _png_sbit(p, d, 12)),
    ("tiff8", ".tif", 8, tifffile.imwrite),
    ("tiff10-packed", ".tif", 10, lambda p, d: tifffile.imwrite(p, d, bitspersample=10)),
    ("tiff12-packed", ".tif", 12, lambda p, d: tifffile.imwrite(p, d, bitspersample=12)),
    ("tiff16-zlib", ".tif", 16, lambda p, d: tifffile.imwrite(p, d, compression="zlib")),
]


@pytest.mark.parametrize(("name", "suffix", "bits", "write"), FORMATS, ids=[f[0] for f in FORMATS])
def test_each_format_is_imported_with_its_bits(tmp_path: Path, rng: np.random.Generator,
                                               name: str, suffix: str, bits: int,
                                               write: Callable[[Path, np.ndarray], None]
                                               ) -> None:
    dtype = np.uint8 if bits == 8 else np.uint16
    images = {role: rng.integers(0, 2**bits, (N, N)).astype(dtype)
              for role in ("flat", "meas")}
    for role, data in images.items():
        write(tmp_path / f"{role}{suffix}", data)
    setup = _setup(tmp_path, [*NOMINAL, f'flat_reference = "flat{suffix}"',
                              f'measurement = "meas{suffix}"'])
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False))
    assert run.manifest.lab is not None and run.manifest.lab.bit_depth == {"vertical": bits}
    for role, image in (("flat", "flat_reference"), ("meas", "measurement")):
        raw = images[role]
        if suffix == ".jpg":  # lossy: the numbers are the decoder's
            raw = cv2.imread(str(tmp_path / f"{role}{suffix}"), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(run.image("vertical", image, fmt="tif"), raw)
        np.testing.assert_allclose(run.image("vertical", image), raw / (2**bits - 1),
                                   rtol=1e-6)


def test_floating_point_exr(tmp_path: Path, rng: np.random.Generator) -> None:
    data = {r: rng.random((N, N), dtype=np.float32) for r in ("flat", "meas")}
    for role, img in data.items():
        write_exr(tmp_path / f"{role}.exr", img)
    setup = _setup(tmp_path, [*NOMINAL, 'flat_reference = "flat.exr"',
                              'measurement = "meas.exr"'])
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False))
    assert run.manifest.lab is not None and run.manifest.lab.bit_depth == {"vertical": 32}
    np.testing.assert_array_equal(run.image("vertical", "measurement"), data["meas"])


def test_a_film_in_one_tiff_is_a_time_series(tmp_path: Path, rng: np.random.Generator
                                             ) -> None:
    film = rng.integers(0, 4096, (4, N, N)).astype(np.uint16)
    tifffile.imwrite(tmp_path / "film.tif", film, photometric="minisblack", bitspersample=12)
    tifffile.imwrite(tmp_path / "flat.tif", film[0], bitspersample=12)
    camera = [*NOMINAL, 'flat_reference = "flat.tif"', 'measurement = "film.tif"']
    setup = _setup(tmp_path, camera, "[series]\nframe_rate_hz = 100.0")
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False))
    assert run.manifest.series is not None and run.manifest.series.frames == 4
    lab = run.manifest.lab
    assert lab is not None and lab.bit_depth == {"vertical": 12}
    for k in range(4):
        assert lab.sources["vertical"][f"measurement_{k:04d}"] == \
            f"{tmp_path / 'film.tif'}#page={k}"
    # without [series] the pages are refused, as several files matched by a glob are
    out = tmp_path / "refused"
    with pytest.raises(ValueError, match=r"'film\.tif' is a multi-page TIFF of 4 pages: a "
                                         r"time series needs \[series\] frame_rate_hz"):
        import_run(_setup(tmp_path, camera), tmp_path, out, progress=False)
    # a film is only for the measurement
    with pytest.raises(ValueError, match=r"film\.tif: a multi-page TIFF of 4 pages; only a "
                                         "measurement may be a film"):
        import_run(_setup(tmp_path, [*NOMINAL, 'flat_reference = "film.tif"',
                                     'measurement = "flat.tif"']), tmp_path, out,
                   progress=False)
    assert not out.exists()


def test_film_frames_are_counted_across_cameras(tmp_path: Path,
                                                rng: np.random.Generator) -> None:
    film = rng.integers(0, 256, (3, N, N)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "film3.tif", film, photometric="minisblack")
    tifffile.imwrite(tmp_path / "film2.tif", film[:2], photometric="minisblack")
    cv2.imwrite(str(tmp_path / "ref.bmp"), film[0])
    setup = _setup(tmp_path, [*NOMINAL, 'flat_reference = "ref.bmp"',
                              'measurement = "film3.tif"'],
                   "[series]\nframe_rate_hz = 50.0")
    setup.write_text(setup.read_text() + "\n".join(
        ["[cameras.left]", "angle_deg = -10", *NOMINAL, 'reference = "ref.bmp"',
         'measurement = "film2.tif"']) + "\n")
    with pytest.raises(ValueError, match=r"differ between cameras at frame 2: vertical has 2 "
                                         r"\(film3\.tif#page=2\), left ends after 2 frames"):
        import_run(setup, tmp_path, tmp_path / "run", progress=False)


def test_grey_written_as_colour_bmp_or_jpeg(tmp_path: Path, rng: np.random.Generator) -> None:
    grey = rng.integers(0, 256, (N, N)).astype(np.uint8)
    for suffix in (".bmp", ".jpg"):
        cv2.imwrite(str(tmp_path / f"rgb{suffix}"), np.dstack([grey] * 3))
        setup = _setup(tmp_path, [*NOMINAL, f'flat_reference = "rgb{suffix}"',
                                  f'measurement = "rgb{suffix}"'])
        run = load_run(import_run(setup, tmp_path, tmp_path / f"run{suffix}",
                                  progress=False))
        expected = cv2.imread(str(tmp_path / f"rgb{suffix}"), cv2.IMREAD_UNCHANGED)
        assert expected.ndim == 3 and (expected[..., 1:] == expected[..., :1]).all()
        np.testing.assert_array_equal(run.image("vertical", "measurement", fmt="tif"),
                                      expected[..., 0])
    # real colour stays refused
    colour = np.dstack([grey, grey, 255 - grey])
    cv2.imwrite(str(tmp_path / "colour.bmp"), colour)
    setup = _setup(tmp_path, [*NOMINAL, 'flat_reference = "colour.bmp"',
                              'measurement = "colour.bmp"'])
    with pytest.raises(ValueError, match=r"colour\.bmp: a 3-channel image"):
        import_run(setup, tmp_path, tmp_path / "colour", progress=False)


def test_a_literal_name_wins_over_the_glob(tmp_path: Path, rng: np.random.Generator) -> None:
    literal = rng.integers(0, 256, (N, N)).astype(np.uint8)
    tifffile.imwrite(tmp_path / "ref[1].tif", literal)
    tifffile.imwrite(tmp_path / "ref1.tif", 255 - literal)  # what the glob would match
    setup = _setup(tmp_path, [*NOMINAL, 'flat_reference = "ref[1].tif"',
                              'measurement = "ref[1].tif"'])
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", progress=False))
    assert run.manifest.lab is not None
    assert Path(run.manifest.lab.sources["vertical"]["measurement"]).name == "ref[1].tif"
    np.testing.assert_array_equal(run.image("vertical", "measurement", fmt="tif"), literal)
    # without that file the name is a glob again
    (tmp_path / "ref[1].tif").unlink()
    run = load_run(import_run(setup, tmp_path, tmp_path / "run", overwrite=True,
                              progress=False))
    assert run.manifest.lab is not None
    assert Path(run.manifest.lab.sources["vertical"]["measurement"]).name == "ref1.tif"


# -- the scale of a vertical camera from the checkerboard backdrop --------------------------

PERIOD_PX, PERIOD_MM, DISTANCE_MM = 12.0, 2.4, 800.0  # 5 px/mm
#: The scale's relative error allowed: the carriers' frequency over the image's
#: N = 256 / 12 = 21 periods (tests/reconstruct/test_backdrop_scale.py).
SCALE_TOLERANCE = 1e-3


@pytest.fixture(scope="module")
def checkerboard_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("backdrop")
    for name, shift in (("ref", (0.3, 0.7)), ("meas", (1.3, 0.2))):
        img = board(256, PERIOD_PX, 4.0, shift_px=shift)
        tifffile.imwrite(folder / f"{name}.tif",
                         np.clip(np.rint(img * 4095), 0, 4095).astype(np.uint16),
                         bitspersample=12)
    return folder


@pytest.mark.parametrize("role", ["reference", "flat_reference"])
def test_scale_from_the_checkerboard(checkerboard_folder: Path, tmp_path: Path,
                                     role: str, capsys: pytest.CaptureFixture[str]) -> None:
    folder = checkerboard_folder
    setup = folder / f"setup_{role}.toml"
    setup.write_text("\n".join([
        "[interface]", "mean_height_mm = 20.0", "[stack]", 'kind = "solid"', "index = 1.49",
        "[pattern]", 'kind = "checkerboard"', f"square_mm = {PERIOD_MM / 2}",
        "[cameras.vertical]", f"distance_mm = {DISTANCE_MM}", f'{role} = "ref.tif"',
        'measurement = "meas.tif"']) + "\n")
    out = tmp_path / "run"
    assert main(["import", str(setup), "--images", str(folder), "-o", str(out), "-q"]) == 0
    run = load_run(out)
    lab = run.manifest.lab
    assert lab is not None and lab.camera_source == {"vertical": "backdrop"}
    scale = lab.measured_scale["vertical"]
    # a flat reference sees the pattern through 20 mm of index 1.49: the apparent-depth
    # shift D = h (1 - 1/n) magnifies it by 1 / (1 - D/L)
    factor = 1 - 20.0 * (1 - 1 / 1.49) / DISTANCE_MM if role == "flat_reference" else 1.0
    px_per_mm = PERIOD_PX / PERIOD_MM * factor
    assert scale["image"] == role and scale["depth_factor"] == pytest.approx(factor, rel=1e-12)
    assert abs(scale["px_per_mm"] / px_per_mm - 1) < SCALE_TOLERANCE, scale
    cam = run.cameras["vertical"]
    assert abs(cam.fx_px / (px_per_mm * DISTANCE_MM) - 1) < SCALE_TOLERANCE
    assert cam.centre_mm[2] == pytest.approx(DISTANCE_MM) and cam.angle_deg == 0.0
    assert cam.mm_per_px() == pytest.approx(1 / scale["px_per_mm"], rel=1e-9)
    assert run.scene.pattern.kind == "checkerboard"
    assert run.scene.pattern.number("period_mm") == PERIOD_MM
    err = capsys.readouterr().err
    assert f"scale {scale['px_per_mm']:.5g} px/mm on the pattern plane" in err, err
    assert f"in its {role}" in err


def test_backdrop_scale_needs_a_vertical_camera_and_a_period(checkerboard_folder: Path,
                                                             tmp_path: Path) -> None:
    folder = checkerboard_folder
    base = ["[interface]", "mean_height_mm = 20.0", "[pattern]", 'kind = "checkerboard"',
            "period_mm = 2.4", "[cameras.vertical]", "distance_mm = 800",
            'reference = "ref.tif"', 'measurement = "meas.tif"']
    out = tmp_path / "run"

    def refused(lines: list[str], expect: str) -> None:
        setup = tmp_path / "setup.toml"
        setup.write_text("\n".join(["[stack]", 'kind = "solid"', "index = 1.49", *lines]) + "\n")
        with pytest.raises(ValueError, match=expect):
            import_run(setup, folder, out, progress=False)
        assert not out.exists()

    refused([*base, "angle_deg = 10"], r"cameras\.vertical\.angle_deg=10: a scale from the "
                                       "backdrop is for a vertical camera")
    refused([ln for ln in base if ln != "distance_mm = 800"],
            "or distance_mm with a \\[pattern\\] kind = 'checkerboard' and period_mm, or "
            "with a scale_target image")
    refused([ln for ln in base if not ln.startswith("period_mm")],
            "kind = 'checkerboard' needs period_mm")
    refused([*base[:4], "period_mm = 2.4", "square_mm = 1.2", *base[5:]],
            "give period_mm or square_mm, not both")
    # random dots where the checkerboard should be
    rng = np.random.default_rng(1)
    tifffile.imwrite(tmp_path / "dots.tif", rng.integers(0, 4096, (256, 256)).astype(np.uint16),
                     bitspersample=12)
    refused([ln.replace('"ref.tif"', f'"{tmp_path / "dots.tif"}"') for ln in base],
            r"cameras\.vertical\.reference \(.*dots\.tif\): fcd: the reference shows no "
            "periodic backdrop")


# -- strict setup files ---------------------------------------------------------------------

VALID = {
    "name": "x", "description": "y",
    "interface": {"mean_height_mm": 20.0, "kind": "cosine", "wavelength_mm": 20.0,
                  "amplitude_mm": 0.5, "orientation_deg": 0.0},
    "stack": {"kind": "solid", "index": 1.49},
    "pattern": {"kind": "dots", "dot_diameter_mm": 0.2},
    "target": {"rows": 9, "cols": 9, "pitch_mm": 4.0, "planes_mm": [0.0, 1.87]},
    "piv": {"median_threshold": 2.0},
    "images": {"bit_depth": 12},
    "series": {"frame_rate_hz": 10.0},
    "cameras": {"vertical": {"measurement": "m.tif", "flat_reference": "f.tif"}},
}


def _sections(data: dict) -> list[tuple[str, ...]]:
    """Every table of the setup, as a path of keys (the file itself: ())."""
    out: list[tuple[str, ...]] = [()]
    for key, value in data.items():
        if key == "cameras":
            out += [("cameras", name) for name in value]
        elif isinstance(value, dict):
            out.append((key,))
    return out


def test_the_valid_setup_reads() -> None:
    setup = setup_from_dict(VALID)
    assert setup.pattern.dot_diameter_mm == 0.2 and setup.interface["wavelength_mm"] == 20.0


@pytest.mark.parametrize("where", _sections(VALID), ids=lambda w: ".".join(w) or "top")
def test_a_misspelt_field_is_refused_in_every_section(where: tuple[str, ...]) -> None:
    data = copy.deepcopy(VALID)
    table = data
    for key in where:
        table = table[key]
    table["wavelenght_mm"] = 1.0
    section = ".".join(where) or "setup"
    with pytest.raises(ValueError, match=rf"^{section}\.wavelenght_mm: unknown field; "
                                         "allowed: ") as info:
        setup_from_dict(data)
    assert "\n" not in str(info.value)


def test_scale_from_a_rendered_checkerboard(tmp_path: Path) -> None:
    """A rendered checkerboard's reference: the imported camera has the rendered one's scale.

    256 px at 0.1 mm/px of a 1.2 mm period (12 px) from 1600 mm: measured 2e-8 relative.
    The bound is the 0.1 % of the synthetic boards.
    """
    wave = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.05,
            "wavelength_mm": 10.0}
    data = small_scene_dict(wave, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    data["pattern"] = {"kind": "checkerboard", "size_mm": [40.0, 40.0], "period_mm": 1.2}
    rendered = render_run(scene_from_dict(data), tmp_path / "orig", cameras=["vertical"],
                          images=["reference", "flat_reference", "measurement"],
                          progress=False,
                          check_mesh=False)
    true_cam = load_run(rendered).cameras["vertical"]
    lab = tmp_path / "lab"
    lab.mkdir()
    for name in ("reference", "flat_reference", "measurement"):
        (lab / f"{name}.tif").write_bytes(
            (rendered / "images" / "vertical" / f"{name}.tif").read_bytes())
    distance = float(true_cam.centre_mm[2])
    setup = _setup(lab, [f"distance_mm = {distance}", 'reference = "reference.tif"',
                         'flat_reference = "flat_reference.tif"',
                         'measurement = "measurement.tif"'],
                   '[stack]\nkind = "solid"\nindex = 1.49\n'
                   '[pattern]\nkind = "checkerboard"\nperiod_mm = 1.2',
                   mean_height_mm=10.0)
    run = load_run(import_run(setup, lab, tmp_path / "imp", progress=False))
    cam = run.cameras["vertical"]
    assert abs(cam.mm_per_px() / true_cam.mm_per_px() - 1) < SCALE_TOLERANCE
    assert abs(cam.fx_px / true_cam.fx_px - 1) < SCALE_TOLERANCE
    # FS-SS says where its camera came from
    assert main(["reconstruct", str(run.path), "--method", "fsss", "--engine", "fcd", "-q",
                 "--no-figures"]) == 0
    assert any("scaled at import (by the checkerboard backdrop's period" in w
               for w in run.result("fsss").warnings)


#: A vertical camera over fslab's dot target, 128 px (as tests/reconstruct/test_labimport.py).
TARGET_SCENE = [
    "--set", "cameras.resolution_px=128", "--set", "cameras.pixel_pitch_um=26.8",
    "--set", "pattern.size_mm=[50, 50]", "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[30, 30]", "--set", "calibration.size_mm=[50, 50]",
    "--set", "calibration.rows=9", "--set", "calibration.cols=9",
    "--set", "calibration.pitch_mm=4.0", "--set", "calibration.dot_diameter_mm=1.2",
    "--spp", "2", "-q", "--cameras", "vertical",
    "--images", "calib_z0", "flat_reference", "measurement",
]


def test_scale_from_one_target_image(tmp_path: Path) -> None:
    """One rendered target image on the pattern plane scales a vertical camera.

    The scale is the slope of the affine fit to N = 25 dots over a span of about
    85 px, each centroid off by 0.05 px RMS (the fit's residual, measured): its
    relative error is about 0.05 / (85 sqrt(25) / 2) = 2.4e-4 (measured 2.8e-4); the
    bound, 0.1 %, is four times that.
    """
    assert main(["render", "plexiglas_wave_orx", "-o", str(tmp_path / "orig"),
                 *TARGET_SCENE]) == 0
    rendered = load_run(tmp_path / "orig")
    true_cam = rendered.cameras["vertical"]
    lab = tmp_path / "lab"
    lab.mkdir()
    for name in ("calib_z0", "flat_reference", "measurement"):
        (lab / f"{name}.tif").write_bytes(
            (rendered.path / "images" / "vertical" / f"{name}.tif").read_bytes())
    camera = [f"distance_mm = {float(true_cam.centre_mm[2])}", 'scale_target = "calib_z0.tif"',
              'flat_reference = "flat_reference.tif"', 'measurement = "measurement.tif"']
    target = "[target]\nrows = 9\ncols = 9\npitch_mm = 4.0\ndot_diameter_mm = 1.2"
    setup = _setup(lab, camera, target)
    lines: list[str] = []
    run = load_run(import_run(setup, lab, tmp_path / "imp", progress=False,
                              report=lines.append))
    lab_record = run.manifest.lab
    assert lab_record is not None and lab_record.camera_source == {"vertical": "scale_target"}
    scale = lab_record.measured_scale["vertical"]
    assert scale["image"] == "scale_target" and scale["points"] == 25
    assert scale["residual_rms_px"] < 0.2  # px: rendered dots, a vertical pinhole
    assert abs(run.cameras["vertical"].mm_per_px() / true_cam.mm_per_px() - 1) < 1e-3
    assert any("from 25 target points in" in ln and "calib_z0.tif" in ln for ln in lines), lines
    assert "calib_z0" not in run.manifest.images  # a scale image, not a calibration plane
    # one target image or the planes' images, not both; only for a vertical camera
    for bad, expect in (
            ([*camera, 'calibration = ["calib_z0.tif", "calib_z0.tif"]'],
             "give calibration .* or scale_target .*, not both"),
            ([*camera, "angle_deg = 5"], "scale_target: a scale from one target image is for "
                                         "a vertical camera"),
            ([ln for ln in camera if not ln.startswith("distance_mm")],
             "of a known distance_mm")):
        with pytest.raises(ValueError, match=expect):
            import_run(_setup(lab, bad, target), lab, tmp_path / "bad", progress=False)
    assert not (tmp_path / "bad").exists()


def test_backdrop_scale_warnings(tmp_path: Path) -> None:
    """A board seen askew, a short period, a nominal camera that disagrees: one line each."""
    for name, img in (("ref", board(256, 7.0, 0.0, stretch=1.02)),
                      ("meas", board(256, 7.0, 0.0, stretch=1.02, shift_px=(1.0, 0.5)))):
        tifffile.imwrite(tmp_path / f"{name}.tif", np.rint(img * 255).astype(np.uint8))
    # f = 50 mm at 800 mm with 10 um pixels: 50 * 800 / 750 / 0.01 / 800 = 6.67 px/mm
    # against 7 px / 1 mm = 7 px/mm measured: 5 % apart
    setup = _setup(tmp_path, ["distance_mm = 800", "focal_length_mm = 50",
                              "pixel_pitch_um = 10", 'reference = "ref.tif"',
                              'measurement = "meas.tif"'],
                   '[pattern]\nkind = "checkerboard"\nperiod_mm = 1.0')
    lines: list[str] = []
    import_run(setup, tmp_path, tmp_path / "run", progress=False, report=lines.append)
    warnings = [ln for ln in lines if ": warning: " in ln]
    assert len(warnings) == 3, lines
    assert "under 8 px" in warnings[0]
    assert "differs by -1.9" in warnings[1] and "not look square-on" in warnings[1]
    assert "% off the measured one, which is used" in warnings[2]


def test_a_camera_name_is_never_a_path(tmp_path: Path, capsys) -> None:
    """A camera's name becomes the run's folder and file names: one that is a path (``..``,
    a separator, absolute) is refused in one line, and nothing is written anywhere."""
    from fslab.cli import main as fslab_main

    images = tmp_path / "img"
    images.mkdir()
    for bad in ("../../evil", "/tmp/evil", "a/b", ".hidden"):
        setup = tmp_path / "setup.toml"
        setup.write_text(f"""
[interface]
mean_height_mm = 10.0

[stack]
kind = "solid"
index = 1.49

[cameras."{bad}"]
flat_reference = "a.tif"
measurement = "b.tif"
distance_mm = 1000.0
focal_length_mm = 50.0
pixel_pitch_um = 10.0
""")
        out = tmp_path / "run"
        assert fslab_main(["import", str(setup), "--images", str(images), "-o", str(out),
                           "-q"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"cameras={bad!r} is invalid: must be a plain name" in err[0]
        assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
            "img", "setup.toml"]
    # and every path of a run is made of plain names
    from fslab.rundir.layout import image_path, mask_path, recon_dir

    for make in (lambda: image_path(tmp_path, "../x", "measurement"),
                 lambda: mask_path(tmp_path, "a/b"), lambda: recon_dir(tmp_path, "..")):
        with pytest.raises(ValueError, match="must be a plain name"):
            make()
