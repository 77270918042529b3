"""The fslab command line: help, errors with one-line reasons, a small render."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from fslab.cli import main
from fslab.rundir import load_run

ROOT = Path(__file__).resolve().parents[2]
SMALL = [
    "--set", "cameras.resolution_px=96",
    "--set", "cameras.pixel_pitch_um=28.57",  # 0.2 mm/px at 96 px -> 19.2 mm view
    "--set", "pattern.size_mm=[40, 40]",
    "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[40, 40]",
    "--set", "calibration.size_mm=[40, 40]",
    "--set", "calibration.rows=7", "--set", "calibration.cols=7",
    "--set", "calibration.pitch_mm=4.0", "--set", "calibration.dot_diameter_mm=1.2",
    "--spp", "2", "-q",
]


def test_help_mentions_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["render", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for opt in ("--resolution", "--spp", "--mode", "--variant", "--cameras", "--set",
                "--overwrite", "--images", "--export-scene"):
        assert opt in out


def test_version_names_fslab_and_the_renderer(capsys: pytest.CaptureFixture[str]) -> None:
    """``fslab --version`` exits 0 with fslab's, Mitsuba's and Dr.Jit's versions and the
    variant a render would use; ``reconstruct --help`` names the files it writes."""
    from importlib import metadata

    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"fslab {metadata.version('fslab')} (")
    assert f"mitsuba {metadata.version('mitsuba')}" in out
    assert f"drjit {metadata.version('drjit')}" in out and "variant " in out
    with pytest.raises(SystemExit):
        main(["reconstruct", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "result.json" in text and "metrics.json" not in text


def test_console_script_runs() -> None:
    res = subprocess.run([sys.executable, "-m", "fslab.cli", "--help"], capture_output=True,
                         text=True, cwd=ROOT, check=False)
    assert res.returncode == 0 and "render" in res.stdout


def test_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scene = ROOT / "scenes" / "plexiglas_wave_orx.toml"
    code = main(["render", str(scene), "-o", str(tmp_path / "x"), "--set", "stack.index=0.5"])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("fslab render: error: stack.index=0.5") and "\n" not in err
    assert not (tmp_path / "x").exists()
    assert main(["render", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "y")]) == 2


def test_render_small_scene_and_refuse_overwrite(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    scene = ROOT / "scenes" / "plexiglas_wave_ory.toml"
    out = tmp_path / "run"
    args = ["render", str(scene), "-o", str(out), *SMALL, "--cameras", "vertical", "right",
            "--images", "reference", "measurement", "--set", "interface.amplitude_mm=0.3"]
    assert main(args) == 0
    run = load_run(out)
    assert set(run.cameras) == {"vertical", "right"}
    assert run.scene.interface.amplitude_mm == 0.3
    assert run.image("right", "measurement").shape == (96, 96)
    assert (out / "previews" / "right_measurement.png").is_file()
    timings = run.manifest.timings.images
    assert timings["right/measurement"].camera_rays == 96 * 96 * 2
    before = (out / "manifest.json").read_text()
    capsys.readouterr()
    assert main(args) == 2  # exists: refused, untouched
    assert "already exists" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == before
    assert main([*args, "--overwrite"]) == 0


def test_render_through_an_image_cache(tmp_path: Path) -> None:
    """``--image-cache DIR``: a second run of the same scene takes every image from DIR, bit
    for bit, and a run without it renders them all."""
    import numpy as np

    scene = ROOT / "scenes" / "plexiglas_wave_ory.toml"
    args = [str(scene), *SMALL, "--cameras", "vertical", "--images", "flat_reference",
            "measurement", "--no-previews", "--no-mesh-check", "-q"]
    cache = ["--image-cache", str(tmp_path / "cache")]
    for name, extra in (("plain", []), ("first", cache), ("again", cache)):
        assert main(["render", *args, "-o", str(tmp_path / name), *extra]) == 0
    cached = {name: {k for k, t in load_run(tmp_path / name).manifest.timings.images.items()
                     if t.cached} for name in ("plain", "first", "again")}
    assert cached == {"plain": set(), "first": set(),
                      "again": {"vertical/flat_reference", "vertical/measurement"}}
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    plain, again = load_run(tmp_path / "plain"), load_run(tmp_path / "again")
    for image in ("flat_reference", "measurement"):
        assert np.array_equal(plain.image("vertical", image), again.image("vertical", image))


def _nothing_written(parent: Path, expected: set[str]) -> None:
    """No output and no hidden partial copy appeared in ``parent``."""
    assert {p.name for p in parent.iterdir()} == expected


@pytest.mark.parametrize("args, field", [
    (["--resolution", "0"], "--resolution=0 is out of range"),
    (["--resolution", "-5"], "--resolution=-5 is out of range"),
    (["--set", "render.spp=2.5"], "render.spp=2.5 is invalid"),
    (["--spp", "0"], "render.spp=0 is out of range"),
    (["--set", "render.max_depth=3.5"], "render.max_depth=3.5 is invalid"),
    (["--set", "interface=5"], "[interface] is a section"),
    (["--set", 'cameras.vertical="no"'], "cameras.vertical='no' is invalid"),
    (["--set", "cameras.vertical=no"], "cameras.vertical='no' is invalid"),
    (["--set", 'stack.index="plexiglas"'], "stack.index='plexiglas' is invalid"),
    (["--set", "stack.footprint_mm=100.0"], "stack.footprint_mm=100.0 is invalid"),
    (["--set", "render.spp=abc"], "render.spp='abc' is invalid"),
    (["--set", "pattern.dot_diameter_mm=-1"], "pattern.dot_diameter_mm=-1 is out of range"),
    (["--set", "interface.amplitude_mm=-1"], "interface.amplitude_mm=-1 is out of range"),
    (["--set", "calibration.rows=4"], "calibration.rows=4 is out of range: must be odd"),
])
def test_bad_value_is_one_line_naming_the_field(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str],
                                                args: list[str], field: str) -> None:
    code = main(["render", "plexiglas_wave_orx", "-o", str(tmp_path / "x"), "-q", *args])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith("fslab render: error: ") and "\n" not in err
    assert field in err, err
    _nothing_written(tmp_path, set())


def test_output_below_a_file_or_in_a_locked_folder_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "notes.txt").write_text("keep")
    assert main(["render", "plexiglas_wave_orx", "-o", str(tmp_path / "notes.txt" / "run"),
                 *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a file, not a folder" in err and "\n" not in err
    assert main(["render", "plexiglas_wave_orx", "-o", str(tmp_path / "notes.txt"),
                 "--overwrite", *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a file, not a run directory" in err and "\n" not in err
    assert (tmp_path / "notes.txt").read_text() == "keep"
    locked = tmp_path / "locked"
    locked.mkdir()
    monkeypatch.setattr(os, "access", lambda path, mode: Path(path) != locked)
    assert main(["render", "plexiglas_wave_orx", "-o", str(locked / "run"), *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "is not writable" in err and "\n" not in err
    _nothing_written(tmp_path, {"notes.txt", "locked"})
    _nothing_written(locked, set())


def test_overwrite_never_deletes_a_users_folder(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "results"
    mine.mkdir()
    (mine / "thesis.tex").write_text("\\chapter{Results}")
    assert main(["render", "plexiglas_wave_orx", "-o", str(mine), "--overwrite", *SMALL]) == 2
    err = capsys.readouterr().err.strip()
    assert "is not an fslab run" in err and "\n" not in err
    assert [p.name for p in mine.iterdir()] == ["thesis.tex"]
    _nothing_written(tmp_path, {"results"})


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(out), *SMALL, "--cameras", "vertical",
                 "--images", "flat_reference", "measurement"]) == 0
    return out


@pytest.mark.parametrize("damage, needle", [
    (lambda d: d.pop("scene"), "manifest.json: missing 'scene'"),
    (lambda d: d["scene"].pop("interface"), "manifest.json: scene: missing 'interface'"),
])
def test_reconstruct_a_damaged_manifest_is_one_line(
        small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        damage: Any, needle: str) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    data = json.loads((run / "manifest.json").read_text())
    damage(data)
    (run / "manifest.json").write_text(json.dumps(data))
    assert main(["reconstruct", str(run), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab reconstruct: error: ") and needle in err and "\n" not in err
    assert not (run / "recon").exists()


def test_reconstruct_unreadable_files_name_the_file(small_run: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    (run / "manifest.json").write_text("{not json")
    assert main(["reconstruct", str(run), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{run / 'manifest.json'}: not a readable JSON file" in err and "\n" not in err
    shutil.copy(small_run / "manifest.json", run / "manifest.json")
    exr = run / "images" / "vertical" / "measurement.exr"
    exr.write_bytes(exr.read_bytes()[:200])
    assert main(["reconstruct", str(run), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{exr}: not a readable EXR image" in err and "\n" not in err
    assert not (run / "recon").exists()


def test_defaults_follow_the_resolution(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    """At 64 px (a 106 mm field) the default dots keep their 3.9 px and the scaling is
    recorded; dots set explicitly are used as given, with a warning that carries through."""
    out = tmp_path / "scaled"
    assert main(["render", "plexiglas_wave_orx", "-o", str(out), "--resolution", "64",
                 "--cameras", "vertical", "--images", "reference", "-q"]) == 0
    err = capsys.readouterr().err
    assert "pattern.dot_diameter_mm = 6.4 instead of 0.2" in err
    run = load_run(out)
    scaled = {s.field: s for s in run.manifest.scaling}
    assert scaled["pattern.dot_diameter_mm"].value == pytest.approx(6.4)
    assert run.scene.pattern.number("dot_diameter_mm") == pytest.approx(6.4)
    assert "calibration.dot_diameter_mm" in scaled  # 1 mm target dots: 0.6 px at 64 px
    explicit = tmp_path / "explicit"
    assert main(["render", "plexiglas_wave_orx", "-o", str(explicit), "--resolution", "64",
                 "--cameras", "vertical", "--images", "reference", "-q",
                 "--set", "pattern.dot_diameter_mm=0.4"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    # the target's layout is still scaled (it is not set), then one warning for the dots
    assert all(line.startswith("fslab render: calibration.") for line in err[:-1])
    assert err[-1].startswith("fslab render: warning: pattern.dot_diameter_mm=0.4 mm is 0.24 px")
    assert not any(s.field.startswith("pattern") for s in load_run(explicit).manifest.scaling)


def test_a_window_too_long_for_the_wave_is_warned_and_recorded(
        small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    # 0.2 mm/px: a 32 px window spans 6.4 mm, a third of the 20 mm wavelength
    assert main(["reconstruct", str(run), "--window", "32x32", "-q", "--no-figures"]) == 0
    captured = capsys.readouterr()
    warns = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warns) == 1 and warns[0].startswith("fslab reconstruct: warning: PIV window")
    assert "of the 20 mm wavelength" in warns[0]
    assert load_run(run).result("fsss").warnings == (warns[0].split("warning: ", 1)[1],)


def test_calibration_dots_too_small_to_find_are_named(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Target dots of 1 px: the calibration says so, instead of failing on the geometry."""
    out = tmp_path / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(out), "--resolution", "192", "-q",
                 "--cameras", "left", "right", "--images", "calib_z0", "calib_z1", "reference",
                 "measurement", "--set", "calibration.dot_diameter_mm=0.6",
                 "--no-mesh-check", "--no-previews"]) == 0
    assert "calibration.dot_diameter_mm=0.6 mm is 1.1 px" in capsys.readouterr().err
    assert main(["reconstruct", str(out), "--method", "stereo", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab reconstruct: error: camera 'left': the calibration target's "
                          "dots are 1.1 px across") and "\n" not in err
