"""The run directory: typed records round-trip, old formats migrate, bad files are one line,
nothing of the user's is replaced, stale partial copies are cleaned."""

from __future__ import annotations

import json
import math
import os
import pickle
import socket
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from fslab.rundir import (
    CameraTruth,
    Diagnostics,
    EstimatorResult,
    HeightMaps,
    Manifest,
    MeshCheck,
    Metrics,
    PivStats,
    ReconResult,
    ResultError,
    ResultSettings,
    RunTimings,
    RunWriter,
    ScaledSetting,
    SceneRecord,
    VectorField,
    atomic_dir,
    is_run,
    load_run,
    read_result,
    write_exr,
    write_result,
    write_tiff,
)
from fslab.rundir.imageio import read_exr, read_tiff
from fslab.rundir.truth import read_npz, write_npz
from fslab.sections import CameraSetup

SCENE = {"name": "t", "description": "a test",
         "interface": {"kind": "cosine", "mean_height_mm": 20.0, "footprint_mean_mm": 20.0,
                       "amplitude_mm": 0.5, "wavelength_mm": 20.0, "orientation_deg": 90.0},
         "stack": {"kind": "tank", "index": 1.33, "footprint_mm": [100, 100]},
         "pattern": {"kind": "random_dots", "dot_diameter_mm": 0.2},
         "cameras": {"resolution_px": 64, "pixel_pitch_um": 236.8}}


def _manifest() -> Manifest:
    scene = SceneRecord.from_dict(SCENE)
    return Manifest(scene=scene, cameras=scene.cameras.cameras(), variant="llvm_ad_mono",
                    scaling=(ScaledSetting("pattern.dot_diameter_mm", 0.2, 0.8, "dots 1 px"),),
                    texel_mm=0.01, mesh_check={"vertical": MeshCheck(10, median_px=1e-3)},
                    timings=RunTimings(total_s=1.5), versions={"fslab": "0.1.0"})


def _write_run(path: Path, manifest: Manifest | None = None) -> Path:
    with RunWriter(path) as w:
        w.image("vertical", "reference", np.full((8, 8), 0.5, np.float32))
        return w.commit(manifest or _manifest())


def test_manifest_round_trip_keeps_every_record(tmp_path: Path) -> None:
    m = _manifest()
    back = Manifest.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back.scene == m.scene
    assert back.scene.stack.kind == "tank" and back.scene.stack.footprint_mm == (100.0, 100.0)
    assert back.scene.interface.wavelength_mm == 20.0
    assert back.scene.interface.orientation_deg == 90.0
    assert back.scene.depth_mm == pytest.approx(20.0 - 7.6 - 5.0)
    assert back.scaling == m.scaling
    assert back.mesh_check["vertical"].pixels_compared == 10
    assert np.isnan(back.mesh_check["vertical"].p99_px)  # NaN is written as null
    assert list(back.cameras) == ["vertical", "left", "right"]
    for name, cam in m.cameras.items():
        np.testing.assert_allclose(back.cameras[name].rotation, cam.rotation)
        np.testing.assert_allclose(back.cameras[name].centre_mm, cam.centre_mm)
    run = load_run(_write_run(tmp_path / "run", m))
    assert run.manifest.format_version == 2 and run.has_truth
    assert "NaN" not in (tmp_path / "run" / "manifest.json").read_text()


def test_a_first_format_manifest_is_migrated(tmp_path: Path) -> None:
    """Format 1 (``"fslab_run": 1``, no scaling, no has_truth) reads as the current format."""
    scene = SceneRecord.from_dict(SCENE)
    v1 = {"fslab_run": 1, "scene": SCENE, "variant": "llvm_ad_mono", "mode": "geometric",
          "cameras": {n: c.to_dict() for n, c in CameraSetup(resolution_px=64).cameras().items()},
          "images": ["reference"], "pattern": {"texel_mm": 0.01, "texture_shape": [10, 10]},
          "mesh_check": {"vertical": {"pixels_compared": 5, "median_px": 1e-4,
                                      "pixels_over_0.01px": 2}},
          "timings": {"total_s": 2.0}, "versions": {"fslab": "0.1.0"}}
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "manifest.json").write_text(json.dumps(v1))
    run = load_run(tmp_path / "old")
    assert run.manifest.format_version == 1 and run.has_truth
    assert run.scene == scene and run.manifest.images == ("reference",)
    assert run.manifest.mesh_check["vertical"].pixels_over_0p01px == 2
    assert is_run(tmp_path / "old")


@pytest.mark.parametrize("change, needle", [
    (lambda d: d.update(format_version=99), "written by a newer fslab (run format 99)"),
    (lambda d: d.pop("scene"), "missing 'scene'"),
    (lambda d: d["scene"].pop("interface"), "scene: missing 'interface'"),
    (lambda d: d["scene"]["stack"].update(index="plexiglas"), "scene.stack: stack.index="),
    (lambda d: d["scene"]["render"].update(spp=2.5), "render.spp=2.5 is invalid"),
    (lambda d: d.pop("format"), "not an fslab run manifest"),
])
def test_a_bad_manifest_is_one_line_naming_the_file(tmp_path: Path, change, needle) -> None:
    path = _write_run(tmp_path / "run")
    data = json.loads((path / "manifest.json").read_text())
    change(data)
    (path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(ValueError) as info:
        load_run(path)
    msg = str(info.value)
    assert needle in msg and "\n" not in msg
    assert msg.startswith(str(path / "manifest.json"))


def test_unreadable_files_are_named(tmp_path: Path) -> None:
    path = _write_run(tmp_path / "run")
    (path / "manifest.json").write_text('{"format": "fslab-run", ')  # cut short
    with pytest.raises(ValueError, match=r"manifest\.json: not a readable JSON file"):
        load_run(path)
    exr = tmp_path / "x.exr"
    write_exr(exr, np.ones((16, 16), np.float32))
    exr.write_bytes(exr.read_bytes()[:40])  # truncated
    from fslab.rundir import read_exr

    with pytest.raises(ValueError) as info:
        read_exr(exr)
    assert str(info.value).startswith(f"{exr}: not a readable EXR image")
    assert "\n" not in str(info.value)


def test_truth_is_typed_and_its_absence_is_one_line(tmp_path: Path) -> None:
    shape = (4, 5)
    arrays = {n: np.zeros((*shape, 2)) for n in ("landing_mm", "landing_flat_mm",
                                                 "landing_flatref_mm", "disp_px",
                                                 "disp_flatref_px")}
    arrays["surface_mm"] = np.zeros((*shape, 3))
    arrays.update({n: np.ones(shape, bool) for n in ("valid", "tir", "outside", "caustic")})
    with RunWriter(tmp_path / "run") as w:
        w.camera_truth("vertical", CameraTruth(**arrays))
        w.commit(_manifest())
    run = load_run(tmp_path / "run")
    assert run.truth("vertical").valid.shape == shape
    with pytest.raises(ValueError, match=r"no truth file truth/left\.npz"):
        run.truth("left")
    with pytest.raises(ValueError, match=r"no truth file truth/height\.npz"):
        run.height_truth()


def test_truth_arrays_are_read_on_first_use(tmp_path: Path) -> None:
    """A camera's truth reads only the arrays asked for, and gives the written ones back."""
    rng = np.random.default_rng(3)
    shape = (6, 7)
    arrays = {n: rng.normal(size=(*shape, 2)) for n in ("landing_mm", "landing_flat_mm",
                                                       "landing_flatref_mm", "disp_px",
                                                       "disp_flatref_px")}
    arrays["surface_mm"] = rng.normal(size=(*shape, 3))
    arrays.update({n: rng.random(shape) > 0.5 for n in ("valid", "tir", "outside", "caustic")})
    with RunWriter(tmp_path / "run") as w:
        w.camera_truth("vertical", CameraTruth(**arrays))
        w.commit(_manifest())
    truth = load_run(tmp_path / "run").truth("vertical")
    source = truth._arrays  # type: ignore[attr-defined]
    assert source.loaded == frozenset()
    assert np.array_equal(truth.landing(through="flat"), arrays["landing_flat_mm"])
    assert source.loaded == {"landing_flat_mm"}
    back = pickle.loads(pickle.dumps(truth))  # process pools send truths
    for name, array in arrays.items():
        assert np.array_equal(getattr(back, name), array), name
        assert np.array_equal(getattr(truth, name), array), name
    with pytest.raises(AttributeError, match="no attribute 'landing_x'"):
        truth.landing_x  # type: ignore[attr-defined]  # noqa: B018
    path = tmp_path / "run" / "truth" / "vertical.npz"
    with zipfile.ZipFile(path, "w") as archive:  # an array short of the others
        for name, array in arrays.items():
            if name != "tir":
                with archive.open(f"{name}.npy", "w") as f:
                    np.lib.format.write_array(f, array)
    with pytest.raises(ValueError, match=r"vertical\.npz: missing array 'tir'"):
        load_run(tmp_path / "run").truth("vertical")


def test_npz_deflates_only_the_members_that_shrink(tmp_path: Path) -> None:
    """Noise-like floats are stored, masks and NaN-filled grids deflated; all read back."""
    rng = np.random.default_rng(4)
    grid = np.full((300, 300), np.nan)
    grid[100:110, 100:110] = rng.normal(size=(10, 10))
    arrays = {"landing_mm": rng.normal(size=(300, 300, 2)), "valid": rng.random((300, 300)) > 0.9,
              "height_mm": grid, "x_mm": np.linspace(0.0, 1.0, 7), "scalar": np.array(2.5),
              "empty": np.zeros((0, 3)), "names": np.array(["left", "right"])}
    path = tmp_path / "t.npz"
    write_npz(path, arrays)
    with zipfile.ZipFile(path) as archive:
        kind = {i.filename.removesuffix(".npy"): i.compress_type for i in archive.infolist()}
    assert kind["landing_mm"] == zipfile.ZIP_STORED
    assert kind["valid"] == kind["height_mm"] == zipfile.ZIP_DEFLATED
    back = read_npz(path)
    assert back.keys() == arrays.keys()
    for name, array in arrays.items():
        assert back[name].shape == array.shape and back[name].dtype == array.dtype, name
        assert np.array_equal(back[name], array, equal_nan=array.dtype.kind == "f"), name


def test_images_are_written_uncompressed_and_read_back_exactly(tmp_path: Path) -> None:
    """EXR and TIFF images are stored without compression; compressed ones still read."""
    import OpenEXR
    import tifffile

    image = np.random.default_rng(5).random((40, 56), dtype=np.float32)
    write_exr(tmp_path / "a.exr", image)
    write_tiff(tmp_path / "a.tif", image)
    with OpenEXR.File(str(tmp_path / "a.exr")) as f:
        assert f.header()["compression"] == OpenEXR.NO_COMPRESSION
    with tifffile.TiffFile(tmp_path / "a.tif") as tif:
        assert tif.pages[0].compression == tifffile.COMPRESSION.NONE
    assert np.array_equal(read_exr(tmp_path / "a.exr"), image)
    assert np.array_equal(read_tiff(tmp_path / "a.tif"), np.rint(image * 65535.0).astype(np.uint16))
    tifffile.imwrite(tmp_path / "z.tif", read_tiff(tmp_path / "a.tif"), compression="zlib")
    assert np.array_equal(read_tiff(tmp_path / "z.tif"), read_tiff(tmp_path / "a.tif"))


# --------------------------------------------------------------------------- results


def _metrics(rms_mm: float) -> Metrics:
    """A flat surface's scores: no wave, the largest error not computed (NaN)."""
    return Metrics(wave="none", n_valid=10, n_nan_rec=0, rms_error_mm=rms_mm,
                   max_abs_error_mm=math.nan, mean_height_true_mm=20.0,
                   mean_height_rec_mm=20.0, mean_height_error_mm=0.0,
                   mean_height_error_rel_pct=0.0, correlation=math.nan, correlation_sign=0)


def test_result_records_round_trip(tmp_path: Path) -> None:
    res = ReconResult(
        method="stereo", scene="t", run="r", settings=ResultSettings(window_px=(36, 36)),
        estimators={"dz": EstimatorResult(metrics=_metrics(0.01), n_valid=10),
                    "slope": EstimatorResult(status="failed", error="too few points")},
        piv={"left": PivStats(5, 0.1)}, piv_interior={"left": PivStats(4, 0.05)},
        seconds={"total": 3.0}, warnings=("dots are 1.0 px",),
        diagnostics=Diagnostics(mean_dz_mm=1.0))
    write_result(tmp_path, res)
    back = read_result(tmp_path)
    assert back.estimators["dz"].value("rms_error_mm") == 0.01
    assert back.estimators["dz"].value("max_abs_error_mm") is None  # NaN comes back as absent
    with pytest.raises(ValueError, match="'x' is not a scalar score"):
        back.estimators["dz"].value("x")
    assert back.settings.window_px == (36, 36) and back.diagnostics.mean_dz_mm == 1.0
    assert back.estimators["slope"].status == "failed"
    assert back.piv_interior == res.piv_interior and back.warnings == res.warnings
    assert back.piv_rms_px() == 0.05
    maps = HeightMaps(np.arange(3.0), np.arange(2.0), {"dz": np.ones((2, 3))},
                      true_mm=np.zeros((2, 3)), fields={"dz_mm": np.ones((2, 3))})
    maps.write(tmp_path)
    m2 = HeightMaps.read(tmp_path)
    assert set(m2.elevation_mm) == {"dz"} and set(m2.fields) == {"dz_mm"}
    vf = VectorField("left", np.arange(3.0), np.arange(2.0), np.ones((2, 3)), np.ones((2, 3)),
                     np.ones((2, 3), bool))
    vf.write(tmp_path)
    assert VectorField.read(tmp_path, "left").u_true_px is None


def test_an_old_or_missing_result_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(ResultError, match="no reconstruction result"):
        read_result(tmp_path)
    (tmp_path / "result.json").write_text(json.dumps({"method": "fsss"}))
    with pytest.raises(ResultError, match="reconstruct again"):
        read_result(tmp_path)


# --------------------------------------------------------------------------- nothing lost


def test_overwrite_replaces_only_an_fslab_run(tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.docx").write_text("years of work")
    with pytest.raises(ValueError) as info:
        RunWriter(mine, overwrite=True)
    assert "is not an fslab run" in str(info.value) and "\n" not in str(info.value)
    assert (mine / "thesis.docx").read_text() == "years of work"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no partial left
    run = _write_run(tmp_path / "run")
    with pytest.raises(ValueError, match="already exists"):
        RunWriter(run)
    with RunWriter(run, overwrite=True) as w:
        w.commit(_manifest())
    empty = tmp_path / "empty"
    empty.mkdir()
    _write_run(empty)  # an empty folder holds nothing to lose
    assert is_run(empty)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "mine", "run"]


def test_a_file_is_never_replaced(tmp_path: Path) -> None:
    f = tmp_path / "notes.txt"
    f.write_text("keep")
    for target in (f, f / "run"):
        with pytest.raises(ValueError) as info:
            RunWriter(target, overwrite=True)
        assert "is a file" in str(info.value) and "\n" not in str(info.value)
    assert f.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_unwritable_folder_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "access", lambda path, mode: False)
    with pytest.raises(ValueError) as info:
        RunWriter(tmp_path / "run")
    assert "is not writable" in str(info.value) and "\n" not in str(info.value)


def _dead_pid() -> int:
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    return int(proc.stdout)


def test_stale_partial_copies_are_removed_and_reported(tmp_path: Path) -> None:
    host = socket.gethostname().split(".")[0].replace("-", "_")
    dead = _dead_pid()
    stale = [tmp_path / f".run.partial-{host}-{dead}-abc", tmp_path / f".run.old-{host}-{dead}"]
    alive = tmp_path / f".run.partial-{host}-{os.getpid()}-xyz"
    other_host = tmp_path / f".run.partial-otherhost-{dead}-abc"
    other_name = tmp_path / f".runs.partial-{host}-{dead}-abc"
    for d in [*stale, alive, other_host, other_name]:
        d.mkdir()
        (d / "image.exr").write_text("half written")
    said: list[str] = []
    with RunWriter(tmp_path / "run", report=said.append) as w:
        w.commit(_manifest())
    assert not any(d.exists() for d in stale)
    assert alive.exists() and other_host.exists() and other_name.exists()
    assert len(said) == 2 and all("interrupted" in s for s in said)
    (tmp_path / f".rec.partial-{host}-{dead}-q").mkdir()
    with atomic_dir(tmp_path / "rec", report=said.append) as tmp:
        (tmp / "a").write_text("x")
    assert not (tmp_path / f".rec.partial-{host}-{dead}-q").exists() and len(said) == 3


def test_a_killed_render_leaves_a_partial_that_the_next_run_removes(tmp_path: Path) -> None:
    """A process killed while writing leaves only a hidden partial copy, cleaned next time."""
    code = ("import os, sys, numpy as np; from fslab.rundir import RunWriter; "
            "w = RunWriter(sys.argv[1]); "
            "w.image('vertical', 'reference', np.zeros((4, 4), np.float32)); os._exit(9)")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path / "run")], check=False)
    assert proc.returncode == 9
    left = [p.name for p in tmp_path.iterdir()]
    assert len(left) == 1 and left[0].startswith(".run.partial-")
    said: list[str] = []
    with RunWriter(tmp_path / "run", report=said.append) as w:
        w.commit(_manifest())
    assert [p.name for p in tmp_path.iterdir()] == ["run"] and len(said) == 1


def test_atomic_file_replaces_in_one_step_and_cleans_stale_copies(tmp_path: Path) -> None:
    import stat

    from fslab.rundir import atomic_file

    host = socket.gethostname().split(".")[0].replace("-", "_")
    stale = tmp_path / f".case.json.partial-{host}-{_dead_pid()}-abc"
    stale.write_text("{half")
    said: list[str] = []
    with atomic_file(tmp_path / "case.json", report=said.append) as tmp:
        tmp.write_text('{"ok": true}')
    assert (tmp_path / "case.json").read_text() == '{"ok": true}'
    assert stat.S_IMODE((tmp_path / "case.json").stat().st_mode) == 0o644
    assert not stale.exists() and len(said) == 1
    with pytest.raises(RuntimeError), atomic_file(tmp_path / "case.json") as tmp:
        tmp.write_text("broken")
        raise RuntimeError("killed")
    assert (tmp_path / "case.json").read_text() == '{"ok": true}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case.json"]
