"""A time series end to end: a 20-frame travelling wave rendered, reconstructed, scored.

The wave (amplitude 0.3 mm, wavelength 10 mm, on 10 mm of water) is filmed by the
vertical camera at 400 frames/s over a 19.2 mm field (192 px, 0.1 mm/px, 4 px
dots). Every frame is reconstructed by FS-SS and scored against its own exact
surface; the crests must move at the phase speed of the capillary-gravity
dispersion relation. The frames are also imported as a lab's numbered TIFFs
(a frame glob) and must give the rendered run's heights.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.render.surfaces import TravellingCosine
from fslab.rundir import HeightMaps, HeightSeries, frame_dir, load_run, read_series
from tests.render._scenes import small_scene_dict

WAVE = {"kind": "travelling_cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
        "wavelength_mm": 10.0, "depth_mm": 10.0}
FRAMES, RATE_HZ = 20, 400.0


def _scene_dict(resolution: int, frames: int) -> dict:
    data = small_scene_dict(WAVE, resolution=resolution, index=1.33)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0  # 0.1 mm/px at any size
    data["series"] = {"frames": frames, "frame_rate_hz": RATE_HZ}
    return data


@pytest.fixture(scope="module")
def series_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("series") / "wave"
    render_run(scene_from_dict(_scene_dict(192, FRAMES)), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return out


@pytest.fixture(scope="module")
def reconstructed(series_run: Path) -> Path:
    assert main(["reconstruct", str(series_run), "--method", "fsss", "--window", "16x24",
                 "--jobs", "2", "-q"]) == 0
    return series_run / "recon" / "fsss"


def _phase(h: np.ndarray, x_mm: np.ndarray, k: float) -> float:
    """The phase of the wave cos(k x - phase) fitted to the mean profile along x."""
    prof = np.nanmean(h, axis=0)
    ok = np.isfinite(prof)
    basis = np.stack([np.cos(k * x_mm), np.sin(k * x_mm), np.ones_like(x_mm)], axis=1)[ok]
    c = np.linalg.lstsq(basis, prof[ok], rcond=None)[0]
    return float(np.arctan2(c[1], c[0]))


def test_the_run_holds_frames_and_their_truth(series_run: Path) -> None:
    run = load_run(series_run)
    assert run.series is not None and run.series.frames == FRAMES
    assert run.manifest.format_version == 3
    assert run.manifest.images == ("flat_reference",
                                   *(f"measurement_{k:04d}" for k in range(FRAMES)))
    with pytest.raises(ValueError, match="is a time series of 20 frames"):
        run.image("vertical", "measurement")
    with pytest.raises(ValueError, match=r"no frame 20 \(frames 0..19\)"):
        run.at_frame(20)
    first, later = run.at_frame(0), run.at_frame(7)
    assert later.time_s == pytest.approx(7 / RATE_HZ)
    assert later.scene.interface.params["time_s"] == pytest.approx(7 / RATE_HZ)
    np.testing.assert_array_equal(later.image("vertical", "measurement"),
                                  run.image("vertical", "measurement_0007"))
    t0, t7 = first.truth("vertical"), later.truth("vertical")
    np.testing.assert_array_equal(t0.landing_flatref_mm, t7.landing_flatref_mm)  # shared
    assert np.nanmax(np.abs(t0.landing_mm - t7.landing_mm)) > 0.01
    # the height truth of frame 7 is the wave at t = 7 / 400 s
    h = later.height_truth()
    wave = TravellingCosine(**{k: v for k, v in WAVE.items() if k != "kind"})
    xx, yy = np.meshgrid(h.x_mm, h.y_mm)
    np.testing.assert_allclose(h.height_mm, wave.at_time(7 / RATE_HZ).height_mm(xx, yy),
                               atol=1e-5)  # float32 storage


def test_twenty_frames_reconstruct_with_errors_per_frame(reconstructed: Path,
                                                         series_run: Path) -> None:
    result = read_series(reconstructed)
    assert result.frames == tuple(range(FRAMES)) and result.estimators == ("fsss",)
    assert result.jobs == 2 and result.has_truth
    for row in result.rows:
        # 16 px windows are 0.16 wavelength: the amplitude loss measured over the frames is
        # -0.40..+0.08 % (it changes with where the crests sit in the 1.9-wavelength field)
        assert abs(row.amplitude_error_rel_pct) < 0.6, row
        assert abs(row.wavelength_error_rel_pct) < 0.1, row  # measured <= 0.05 %
        assert row.piv_rms_px < 0.05, row  # measured 0.020-0.026 px
    with open(reconstructed / "errors.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == FRAMES and float(table[3]["time_s"]) == pytest.approx(3 / RATE_HZ)
    cube = HeightSeries.read(reconstructed)
    assert cube.elevation_mm["fsss"].shape[0] == FRAMES and cube.true_mm is not None
    np.testing.assert_allclose(cube.time_s, np.arange(FRAMES) / RATE_HZ)
    # the crests move at the dispersion relation's phase speed (248 mm/s here): the
    # fitted phases of the 20 frames lie on a line whose slope gives it to 0.01 %
    wave = TravellingCosine(**{k: v for k, v in WAVE.items() if k != "kind"})
    k = 2 * math.pi / wave.wavelength_mm
    phases = np.unwrap([_phase(h, cube.x_mm, k) for h in cube.elevation_mm["fsss"]])
    omega, _ = np.polyfit(cube.time_s, phases, 1)
    assert omega / k == pytest.approx(wave.speed_mm_per_s, rel=1e-3)
    for name in ("spacetime.png", "animation.gif"):
        assert (reconstructed / name).stat().st_size > 1000
    from PIL import Image  # matplotlib's own image library

    with Image.open(reconstructed / "animation.gif") as gif:
        assert gif.n_frames == FRAMES
    # each frame is an ordinary reconstruction of its own
    frame = load_run(series_run).at_frame(5)
    one = HeightMaps.read(frame_dir(reconstructed, 5))
    np.testing.assert_array_equal(one.elevation_mm["fsss"], cube.elevation_mm["fsss"][5])
    assert frame.time_s == cube.time_s[5]


def test_frames_in_one_process_are_the_frames_in_several(reconstructed: Path,
                                                         series_run: Path, tmp_path: Path,
                                                         capsys) -> None:
    parallel = {k: HeightMaps.read(frame_dir(reconstructed, k)).elevation_mm["fsss"]
                for k in (0, 13)}
    copy = tmp_path / "run"
    shutil.copytree(series_run, copy, ignore=shutil.ignore_patterns("recon"))
    assert main(["reconstruct", str(copy), "--window", "16x24", "--frames", "0,13",
                 "--jobs", "1", "-q", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "errors against the exact surface per frame" in out and "2 frames" in out
    for k, h in parallel.items():
        np.testing.assert_array_equal(
            HeightMaps.read(frame_dir(copy / "recon" / "fsss", k)).elevation_mm["fsss"], h)
    assert main(["reconstruct", str(copy), "--frames", "20", "-q"]) == 2
    assert "--frames '20': the run has frames 0..19, not 20" in capsys.readouterr().err


def test_import_takes_numbered_frames(series_run: Path, reconstructed: Path,
                                      tmp_path: Path, capsys) -> None:
    """A lab's frames img_0.tif ... img_19.tif (natural order) with a nominal camera."""
    lab = tmp_path / "lab"
    (lab / "frames").mkdir(parents=True)
    images = series_run / "images" / "vertical"
    for k in range(FRAMES):
        shutil.copy(images / f"measurement_{k:04d}.tif", lab / "frames" / f"img_{k}.tif")
    shutil.copy(images / "flat_reference.tif", lab / "flat.tif")
    cams = load_run(series_run).scene.cameras
    setup = lab / "setup.toml"
    lines = ['name = "wave-lab"', "[interface]", "mean_height_mm = 10.0",
             'kind = "cosine"', "wavelength_mm = 10.0",
             "[stack]", 'kind = "solid"', "index = 1.33", "footprint_mm = [40, 40]",
             "[cameras.vertical]", f"distance_mm = {cams.distance_mm}",
             f"focal_length_mm = {cams.focal_length_mm}",
             f"pixel_pitch_um = {cams.pixel_pitch_um}",
             'flat_reference = "flat.tif"', 'measurement = "frames/img_*.tif"']
    setup.write_text("\n".join(lines) + "\n")
    assert main(["import", str(setup), "--images", str(lab), "-o", str(tmp_path / "x"),
                 "-q"]) == 2
    assert "matches 20 files (img_0.tif, img_1.tif, ...): a time series needs [series] " \
           "frame_rate_hz" in capsys.readouterr().err
    setup.write_text("\n".join([*lines, "[series]", f"frame_rate_hz = {RATE_HZ}"]) + "\n")
    assert main(["import", str(setup), "--images", str(lab), "-o", str(tmp_path / "imp"),
                 "-q"]) == 0
    run = load_run(tmp_path / "imp")
    assert run.series is not None and run.series.frames == FRAMES and not run.has_truth
    assert run.manifest.lab is not None
    assert Path(run.manifest.lab.sources["vertical"]["measurement_0010"]).name == "img_10.tif"
    assert main(["reconstruct", str(tmp_path / "imp"), "--window", "16x24", "--frames",
                 "0:4", "-q", "--no-figures"]) == 0
    assert "the run has no truth: no errors" in capsys.readouterr().out
    imported = HeightSeries.read(tmp_path / "imp" / "recon" / "fsss")
    rendered = HeightSeries.read(reconstructed)
    # the same frames (the nominal camera is the exact one here): only the TIFFs' 16-bit
    # quantisation differs from the rendered run's float images
    diff = imported.elevation_mm["fsss"] - rendered.elevation_mm["fsss"][:4]
    assert float(np.sqrt(np.nanmean(diff**2))) < 1e-3  # mm


def test_stereo_series_and_the_mesh_check(tmp_path: Path, capsys) -> None:
    out = tmp_path / "stereo"
    data = _scene_dict(128, 2)
    render_run(scene_from_dict(data), out, progress=False, check_mesh=True)
    run = load_run(out)
    assert set(run.manifest.mesh_check) == {"vertical", "left", "right"}
    assert all(c.p99_px < 0.01 for c in run.manifest.mesh_check.values())
    assert main(["reconstruct", str(out), "--method", "stereo", "-q", "--no-figures"]) == 0
    result = read_series(out / "recon" / "stereo")
    assert [(r.frame, r.estimator) for r in result.rows] == [
        (0, "dz"), (0, "slope"), (1, "dz"), (1, "slope")]
    assert all(r.status == "ok" and math.isfinite(r.rms_error_mm) for r in result.rows)


def test_export_of_a_series(reconstructed: Path, series_run: Path, tmp_path: Path) -> None:
    import xarray as xr
    from scipy.io import loadmat

    from fslab.exports import netcdf
    from tests.fslab.test_exports import cf_failures

    assert main(["export", str(series_run), "--method", "fsss", "-o", str(tmp_path)]) == 0
    with xr.open_dataset(tmp_path / "fsss_series.nc", engine="scipy",
                         decode_times=False) as ds:
        assert ds["elevation_fsss"].dims == ("time", "y", "x")
        assert ds["time"].attrs["units"] == netcdf.TIME_UNITS and ds.sizes["time"] == FRAMES
        assert ds.attrs["grid_plane"] == "interface"
        cube = HeightSeries.read(reconstructed)
        np.testing.assert_array_equal(ds["elevation_fsss"].values, cube.elevation_mm["fsss"])
        np.testing.assert_array_equal(ds["frame"].values, np.arange(FRAMES))
    # the time series' file as the CF checker reads it (why §2.4: tests/fslab/test_exports.py)
    assert cf_failures(tmp_path / "fsss_series.nc") == {"§2.4 Dimensions": 2}
    mat = loadmat(tmp_path / "fsss_0007.mat")
    np.testing.assert_array_equal(mat["elevation_fsss_mm"], cube.elevation_mm["fsss"][7])
    assert (tmp_path / "fsss_vectors_vertical_0019.txt").is_file()


def test_the_expanding_ripple_frames(tmp_path: Path) -> None:
    """The ripple from a released hump (A 0.3 mm, radius 1.5 mm) at 5, 10 and 15 ms, 160 px."""
    ripple = {"kind": "expanding_ripple", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
              "source_radius_mm": 1.5, "depth_mm": 10.0}
    data = small_scene_dict(ripple, resolution=160, index=1.33)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    data["series"] = {"frames": 3, "frame_rate_hz": 200.0, "start_s": 0.005}
    out = tmp_path / "ripple"
    render_run(scene_from_dict(data), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=True)
    mesh = load_run(out).manifest.mesh_check["vertical"]
    assert mesh.pixels_compared > 0 and mesh.p99_px < 0.01  # the worst frame's mesh
    assert main(["reconstruct", str(out), "-q", "--jobs", "1", "--no-figures"]) == 0
    cube = HeightSeries.read(out / "recon" / "fsss")
    assert cube.true_mm is not None
    for k in range(3):
        err = cube.elevation_mm["fsss"][k] - cube.true_mm[k]
        shape = err - np.nanmean(err)
        swing = float(np.nanmax(np.abs(cube.true_mm[k] - 10.0)))  # 82, 57, 44 um
        # the rings' shape to 1.2-1.3 um RMS (measured), 1.6-2.8 % of the frame's swing
        assert float(np.sqrt(np.nanmean(shape**2))) < 0.05 * swing, k
        # FS-SS levels the view at the liquid's rest level, but the hump's volume raises the
        # mean over this 16 mm view by 9-10 um: the level error is that excess
        excess = float(np.nanmean(cube.true_mm[k])) - 10.0
        assert float(np.nanmean(err)) == pytest.approx(-excess, abs=2e-3), k
