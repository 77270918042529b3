"""benchmarks/scripts/startup.py: the commands compared run in turn, each timed alone."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from tests.benchmarks._scripts import load_script


def _script() -> ModuleType:
    return load_script("startup")


def test_the_commands_alternate(tmp_path: Path) -> None:
    log = tmp_path / "order.txt"

    def mark(letter: str) -> list[str]:
        return [sys.executable, "-c", f"open({str(log)!r}, 'a').write({letter!r})"]

    out = _script().paired_s([mark("a"), mark("b")], 3)
    assert log.read_text() == "ababab"  # a change of the load meets both alike
    for wall_s, cpu_s, walls, cpus in out:
        assert len(walls) == len(cpus) == 3 and wall_s in walls and cpu_s in cpus
        assert all(w > 0 for w in walls)


def test_a_failing_command_and_a_bad_repeat_are_one_line() -> None:
    script = _script()
    with pytest.raises(ValueError, match=r"exited 3: boom$"):
        fails = "import sys; sys.stderr.write('boom\\n'); sys.exit(3)"
        script.paired_s([[sys.executable, "-c", fails]], 1)
    with pytest.raises(ValueError, match=r"repeat=0 is out of range"):
        script.median_wall_s([sys.executable, "-c", "pass"], 0)


def test_the_floor_reads_what_the_command_reads(tmp_path: Path) -> None:
    # the floor reads the run's images and its truth, as the scored command does: without
    # the truth it fails
    from fslab.render.run import render_run
    from fslab.render.scene import scene_from_dict
    from tests.render._scenes import small_scene_dict

    wave = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.05,
            "wavelength_mm": 5.0}
    run = render_run(scene_from_dict(small_scene_dict(wave, resolution=48)), tmp_path / "run",
                     cameras=["vertical"], images=["flat_reference", "measurement"],
                     progress=False, check_mesh=False)
    script = _script()
    out = tmp_path / "floor.npz"
    subprocess.run([sys.executable, "-c", script.floor_code(run, out)], check=True)
    assert out.is_file()
    (run / "truth" / "vertical.npz").unlink()
    with pytest.raises(ValueError, match="exited 1"):
        script.paired_s([[sys.executable, "-c", script.floor_code(run, out)]], 1)
