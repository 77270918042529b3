"""PIV's window sequence: ``PIVSettings.windows_px``, the ``[piv] windows_px`` of a setup
file, ``fslab reconstruct --windows`` and ``--refine``, and the schedule they report.

Synthetic pairs are exact renders of Gaussian dots (:mod:`fslab.benchmarks.synthetic`) with
a uniform shift, so every pass's vectors are known; the command line runs on a 96 px render
of the OrY wave (0.2 mm/px).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from fslab.benchmarks import synthetic as syn
from fslab.cli import main
from fslab.reconstruct.piv import PIVSettings, piv
from fslab.rundir.lab import LabRecord
from fslab.sections import PIVValidation
from fslab.tomlfile import build_section

SMALL = [
    "--set", "cameras.resolution_px=96",
    "--set", "cameras.pixel_pitch_um=28.57",  # 0.2 mm/px at 96 px -> 19.2 mm view
    "--set", "pattern.size_mm=[40, 40]",
    "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[40, 40]",
    "--spp", "2", "-q",
]


@pytest.fixture(scope="module")
def shifted_pair() -> tuple[np.ndarray, np.ndarray]:
    """A 160 px pair of dots moved by (u, v) = (3.3, -1.6) px."""
    def shift(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full_like(x, 3.3), np.full_like(y, -1.6)

    return syn.make_pair((160, 160), shift, rng=np.random.default_rng(7), density=0.06,
                         sigma_px=0.9, max_displacement_px=6.0)


def test_the_given_windows_run_in_order(shifted_pair: tuple[np.ndarray, np.ndarray]) -> None:
    a, b = shifted_pair
    s = PIVSettings(windows_px=(48, "40x32", 16), max_refine=0)
    assert (s.window_px, s.n_passes, s.initial_window_px) == ((16, 16), 3, (48, 48))
    res = piv(a, b, settings=s)
    assert res.pass_windows_px == ((48, 48), (32, 40), (16, 16))
    # every vector of a uniform shift is found; 0.02 px is deformation PIV's random error
    # on clean 3.6 px dots (tests/reconstruct/test_piv.py), 16 px windows give ~2x that
    assert np.nanmax(np.abs(res.u_px - 3.3)) < 0.05 and np.nanmax(np.abs(res.v_px + 1.6)) < 0.05
    sched = res.schedule()
    assert [p["window_px"] for p in sched["passes"]] == [[48, 48], [32, 40], [16, 16]]
    assert [p["step_px"] for p in sched["passes"]] == [[24, 24], [16, 20], [8, 8]]
    assert sched["refinement_passes"] == 0
    assert sched["text"] == ("PIV passes 48x48 px (step 24), 40x32 (step 20x16), 16x16 "
                             "(step 8), no refinement pass")
    ref = piv(a, b, settings=PIVSettings(windows_px=(48, 32, 16), max_refine=2))
    assert ref.coarse_windows_px == ((48, 48), (32, 32), (16, 16))
    assert len(ref.pass_windows_px) == 3 + len(ref.rms_change_px) >= 4
    assert f"then {len(ref.rms_change_px)} refinement pass" in ref.describe()


def test_a_sequence_equal_to_the_default_schedule_gives_the_same_vectors(
        shifted_pair: tuple[np.ndarray, np.ndarray]) -> None:
    """The default (3 passes from twice the window, spaced geometrically, then up to 4
    refinement passes) is 64, 45, 32 px: given as a sequence with the same refinement it
    runs the same passes and gives the same vectors, bit for bit; without ``max_refine`` a
    sequence runs exactly its own passes."""
    a, b = shifted_pair
    default = PIVSettings()
    assert default.pass_windows(a.shape) == [(64, 64), (45, 45), (32, 32)]
    assert default.max_refine == 4
    r0 = piv(a, b, settings=default)
    r1 = piv(a, b, settings=PIVSettings(windows_px=(64, 45, 32), max_refine=4))
    assert r0.pass_windows_px == r1.pass_windows_px
    exact = piv(a, b, settings=PIVSettings(windows_px=(64, 45, 32)))
    assert exact.settings.max_refine == 0
    assert exact.pass_windows_px == ((64, 64), (45, 45), (32, 32))
    np.testing.assert_array_equal(r0.u_px, r1.u_px)
    np.testing.assert_array_equal(r0.v_px, r1.v_px)
    # a window larger than the image is clipped to it, as the geometric schedule's are
    assert PIVSettings(windows_px=(256, 32)).pass_windows((160, 200)) == [(160, 200), (32, 32)]


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"windows_px": (16, 32)}, "PIVSettings.windows_px=(16, 32) is out of range: each window "
                               "must be no larger than the one before"),
    ({"windows_px": ()}, "PIVSettings.windows_px=() is invalid"),
    ({"windows_px": (64,) * 9}, "is invalid: must be a list of 1 to 8 windows"),
    ({"windows_px": (64, 3)}, "item 2 3 must be whole numbers >= 4 px"),
    ({"windows_px": ("64x",)}, "item 1 '64x' must be"),
    ({"windows_px": (64, 32), "window_px": (24, 24)},
     "PIVSettings.window_px=(24, 24) is invalid with windows_px [(64, 64), (32, 32)]: must be "
     "left out or (32, 32)"),
    ({"windows_px": (64, 32), "n_passes": 4}, "PIVSettings.n_passes=4 is invalid"),
    ({"windows_px": (64, 32), "initial_window_px": (48, 48)},
     "PIVSettings.initial_window_px=(48, 48) is invalid"),
])
def test_bad_sequences_are_one_line(kwargs: dict[str, object], needle: str) -> None:
    with pytest.raises(ValueError) as err:
        PIVSettings(**kwargs)  # type: ignore[arg-type]
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_consistent_values_are_accepted() -> None:
    s = PIVSettings(windows_px=((64, 64), (32, 32)), window_px=(32, 32), n_passes=2,
                    initial_window_px=(64, 64))
    assert s.windows_px == ((64, 64), (32, 32))
    assert PIVSettings(windows_px=(16,)).initial_window_px is None  # one pass


def test_the_setup_section_and_the_manifest_keep_the_sequence() -> None:
    """``[piv] windows_px`` of a setup file (sides, WIDTHxHEIGHT) is stored as (height, width)
    pairs and read back from the manifest's lab record unchanged."""
    piv_t = build_section(PIVValidation, "piv", {"windows_px": [64, "48x32", 16],
                                                 "max_refine": 0})
    assert piv_t.windows_px == ((64, 64), (32, 48), (16, 16)) and piv_t.max_refine == 0
    rec = LabRecord(setup_file="lab.toml", piv=piv_t)
    back = LabRecord.from_dict(json.loads(json.dumps(rec.to_dict())))
    assert back.piv == piv_t
    # no refinement asked for: the method's default, which a given sequence makes none
    assert PIVValidation().windows_px is None and PIVValidation().max_refine is None
    with pytest.raises(ValueError, match=r"^piv\.windows_px=\(16, 64\) is out of range"):
        build_section(PIVValidation, "piv", {"windows_px": [16, 64]})
    with pytest.raises(ValueError, match=r"^piv\.max_refine=-1 is out of range"):
        PIVValidation(max_refine=-1)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("windows") / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(out), *SMALL, "--cameras", "vertical",
                 "--images", "flat_reference", "measurement"]) == 0
    return out


def test_cli_windows_run_print_and_record_the_schedule(
        small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    assert main(["reconstruct", str(run), "--windows", "32", "16", "--refine", "0", "-q",
                 "--no-figures"]) == 0
    out = capsys.readouterr().out
    line = "vertical: PIV passes 32x32 px (step 16), 16x16 (step 8), no refinement pass"
    assert line in out.splitlines()
    settings = json.loads((run / "recon" / "fsss" / "result.json").read_text())["settings"]
    passes = settings["piv_passes"]["vertical"]
    assert [p["window_px"] for p in passes["passes"]] == [[32, 32], [16, 16]]
    assert passes["refinement_passes"] == 0 and passes["max_refine"] == 0
    assert settings["window_px"] == [16, 16]
    assert settings["validation"]["windows_px"] == [[32, 32], [16, 16]]
    # without --windows: the method's own schedule, refinement included, also recorded
    assert main(["reconstruct", str(run), "-q", "--no-figures"]) == 0
    out = capsys.readouterr().out
    settings = json.loads((run / "recon" / "fsss" / "result.json").read_text())["settings"]
    passes = settings["piv_passes"]["vertical"]
    assert settings["validation"]["windows_px"] is None and passes["max_refine"] == 4
    assert len(passes["passes"]) == 3 and passes["text"] in out


@pytest.mark.parametrize(("extra", "needle"), [
    (["--windows", "32", "16", "--window", "16x16"], "--windows gives every pass's window"),
    (["--windows", "32", "16", "--passes", "2"], "--windows gives every pass's window"),
    (["--windows", "16", "32"], "--windows=[16, 32] is out of range"),
    (["--windows", "32", "a"], "--windows=[32, 'a'] is invalid"),
    (["--refine", "21"], "--refine=21 is out of range"),
])
def test_cli_bad_windows_are_one_line_and_write_nothing(
        small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        extra: list[str], needle: str) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    assert main(["reconstruct", str(run), "-q", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab reconstruct: error: ") and needle in err and "\n" not in err
    assert not (run / "recon").exists()


def test_a_setups_sequence_is_the_default_the_command_line_overrides(
        small_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["lab"] = LabRecord(setup_file="lab.toml", piv=PIVValidation(
        windows_px=((24, 24), (12, 12)), max_refine=0)).to_dict()
    (run / "manifest.json").write_text(json.dumps(manifest))

    def passes(*extra: str) -> list[list[int]]:
        assert main(["reconstruct", str(run), "-q", "--no-figures", *extra]) == 0
        capsys.readouterr()
        s = json.loads((run / "recon" / "fsss" / "result.json").read_text())["settings"]
        return [p["window_px"] for p in s["piv_passes"]["vertical"]["passes"]]

    assert passes() == [[24, 24], [12, 12]]
    assert passes("--windows", "32", "16") == [[32, 32], [16, 16]]
    assert passes("--window", "16x16") == [[32, 32], [23, 23], [16, 16]]
    own = passes("--passes", "2")  # the method's own window, in two passes
    assert len(own) == 2 and own[0] != [24, 24] and own[-1] != [12, 12]


@pytest.fixture(scope="module")
def stereo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("windows_stereo") / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(out), *SMALL, "--cameras", "left",
                 "right", "--images", "reference", "measurement"]) == 0
    return out


def test_stereo_runs_the_sequence_and_warns_of_a_first_window_too_small(
        stereo_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The flat 20 mm slab at 10 deg shifts the pattern by 1.18 mm, 5.9 px at 0.2 mm/px: a
    16 px first window is under four times that (the quarter rule), a 24 px one is not."""
    base = ["reconstruct", str(stereo_run), "--method", "stereo", "--calibration", "exact",
            "-q", "--no-figures", "--refine", "0"]
    assert main([*base, "--windows", "24", "12"]) == 0
    captured = capsys.readouterr()
    assert "first window" not in captured.err
    s = json.loads((stereo_run / "recon" / "stereo" / "result.json").read_text())["settings"]
    assert {c: [p["window_px"] for p in v["passes"]] for c, v in s["piv_passes"].items()} == {
        "left": [[24, 24], [12, 12]], "right": [[24, 24], [12, 12]]}
    assert s["initial_window_px"] == 24
    assert main([*base, "--windows", "16", "12"]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "first window" in line]
    assert len(warned) == 1
    assert "the first window, 16x16 px, is under four times the 5.9 px" in warned[0]
