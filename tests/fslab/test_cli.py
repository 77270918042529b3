"""The fslab command line: help, errors with one-line reasons, a small render."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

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
                "--overwrite", "--images"):
        assert opt in out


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
    timings = run.manifest.timings["images"]
    assert timings["right/measurement"]["camera_rays"] == 96 * 96 * 2
    before = (out / "manifest.json").read_text()
    capsys.readouterr()
    assert main(args) == 2  # exists: refused, untouched
    assert "already exists" in capsys.readouterr().err
    assert (out / "manifest.json").read_text() == before
    assert main([*args, "--overwrite"]) == 0
