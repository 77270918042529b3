"""A checkerboard calibration target, rendered and imported: a run calibrated from its corners.

The OrX wave at 128 px (0.25 mm/px, a 32 mm view of a 30 mm slab) with a board of
8 x 8 squares of 3 mm (7 x 7 inner corners, the centre one at the origin) on both
target planes, 16 samples per pixel (at 2 the anti-aliasing pattern moves the
corners by 0.15 px RMS in the tilted views; at 16 by 0.008 px).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.calibration import calibrate_run
from fslab.rundir import HeightMaps, load_run

SMALL = [
    "--set", "cameras.resolution_px=128", "--set", "cameras.pixel_pitch_um=26.8",
    "--set", "pattern.size_mm=[50, 50]", "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[30, 30]", "--set", "calibration.size_mm=[50, 50]",
    "--set", 'calibration.target="checkerboard"', "--set", "calibration.rows=7",
    "--set", "calibration.cols=7", "--set", "calibration.pitch_mm=3.0",
    # two target planes 1.87 mm apart (the thesis's), the two target files the lab's setup
    # names: in this 50 mm field a plane high in the layer leaves a tilted camera's view
    "--set", "calibration.shift_mm=1.87",
    "--set", "interface.amplitude_mm=0.3", "--spp", "16", "-q",
]
NAMES = {"calib_z0": "board_z0", "calib_z1": "board_z1", "reference": "ref",
         "flat_reference": "flat", "measurement": "meas"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("board")
    assert main(["render", "plexiglas_wave_orx", "-o", str(root / "orig"), *SMALL]) == 0
    lab = root / "lab"
    for cam in ("vertical", "left", "right"):
        (lab / cam).mkdir(parents=True)
        for image, own in NAMES.items():
            shutil.copy(root / "orig" / "images" / cam / f"{image}.tif", lab / cam / f"{own}.tif")
    setup = lab / "setup.toml"
    setup.write_text(_setup(load_run(root / "orig").scene.interface.footprint_mean_mm))
    assert main(["import", str(setup), "--images", str(lab), "-o", str(root / "imp"),
                 "-q"]) == 0
    for run in ("orig", "imp"):
        assert main(["reconstruct", str(root / run), "--method", "stereo", "--estimator",
                     "exact", "-q", "--no-figures"]) == 0
    return {"orig": root / "orig", "imp": root / "imp", "lab": lab}


def _setup(mean_mm: float, extra: str = "") -> str:
    lines = ['name = "board-lab"', "[interface]", f"mean_height_mm = {mean_mm:.4f}",
             'kind = "cosine"', "wavelength_mm = 20.0",
             "[stack]", 'kind = "solid"', "index = 1.49", "footprint_mm = [30, 30]",
             "[target]", 'kind = "checkerboard"', "rows = 7", "cols = 7", "pitch_mm = 3.0",
             "planes_mm = [0.0, 1.87]", extra]
    for cam, angle in (("vertical", 0), ("left", -10), ("right", 10)):
        ref = "flat" if cam == "vertical" else "ref"
        lines += [f"[cameras.{cam}]", f"angle_deg = {angle}",
                  f'calibration = ["{cam}/board_z0.tif", "{cam}/board_z1.tif"]',
                  f'measurement = "{cam}/meas.tif"',
                  f'{"flat_reference" if cam == "vertical" else "reference"} = "{cam}/{ref}.tif"']
    return "\n".join(lines) + "\n"


def test_rendered_board_calibrates_every_camera(runs: dict[str, Path]) -> None:
    run = load_run(runs["orig"])
    pts = np.array([[x, y, z] for x in np.linspace(-9, 9, 7) for y in np.linspace(-9, 9, 7)
                    for z in (0.0, 1.87)])
    for cam, res in calibrate_run(run, model="pinhole").items():
        assert all(len(p.match) == 49 for p in res.planes)
        uv, resid, plane = res.residual_points()  # what calibration.png draws
        assert uv.shape == resid.shape == (98, 2) and list(np.bincount(plane)) == [49, 49]
        assert np.sqrt(np.mean(np.sum(resid**2, axis=1))) == pytest.approx(res.residual_rms_px)
        assert res.residual_rms_px < 0.02, cam  # measured 0.002-0.004 px
        err = np.linalg.norm(res.mapping.project(pts) - run.cameras[cam].project(pts), axis=1)
        assert err.max() < 0.05, cam  # against the exact camera; measured <= 0.015 px


def test_imported_board_run_gives_the_rendered_heights(runs: dict[str, Path]) -> None:
    imp = load_run(runs["imp"])
    assert imp.scene.calibration.target == "checkerboard"
    assert max(imp.manifest.lab.calibration_rms_px.values()) < 0.02  # type: ignore[union-attr]
    orig = HeightMaps.read(runs["orig"] / "recon" / "stereo")
    got = HeightMaps.read(runs["imp"] / "recon" / "stereo")
    key = "exact"
    both = np.isfinite(orig.elevation_mm[key]) & np.isfinite(got.elevation_mm[key])
    assert orig.true_mm is not None and both.sum() > 0.8 * np.isfinite(orig.elevation_mm[key]).sum()
    diff = (got.elevation_mm[key] - orig.elevation_mm[key])[both]
    own = float(np.sqrt(np.mean((orig.elevation_mm[key] - orig.true_mm)[both] ** 2)))
    # measured: the same shape (the difference varies by 0.26 um RMS against an error of
    # 10.8 um) and a level 2.9 um apart. The TIFFs move the corners by 7e-6 px, yet the two
    # pinhole fits differ by 0.08 px in focal length: with two planes 1.87 mm apart seen
    # from 1600 mm the fit hardly constrains the depth, and the level follows it.
    assert float(np.std(diff)) < 0.05 * own, (float(np.std(diff)), own)
    assert abs(float(np.mean(diff))) < 0.5 * own, (float(np.mean(diff)), own)


def test_board_errors_are_one_line(runs: dict[str, Path], tmp_path: Path, capsys) -> None:
    lab = runs["lab"]

    def fails(text: str, expect: str) -> None:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        capsys.readouterr()
        assert main(["import", str(bad), "--images", str(lab), "-o", str(tmp_path / "x"),
                     "-q"]) == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert expect in err, err
        assert not (tmp_path / "x").exists()

    good = _setup(20.0)
    fails(good.replace("rows = 7", "rows = 6"), "has no centre corner: give the origin corner")
    fails(good.replace('angle_deg = -10', 'angle_deg = -10\ntarget_x_px = [10, 10]'),
          "cameras.left.target_x_px: a checkerboard's +x is the lattice direction")
    fails(good.replace("left/board_z0.tif", "left/ref.tif"), "camera 'left': plane z = 0 mm (")
    fails(good.replace("cols = 7", "cols = 9"), "camera 'vertical': plane z = 0 mm (")
