"""Command-line options are used as given or refused: never read as "the default", never
silently ignored by a method or engine that does not use them."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from fslab.cli import main
from fslab.cli.app import build_parser
from fslab.cli.reconstruct import check_options

ROOT = Path(__file__).resolve().parents[2]
SMALL = [
    "--set", "cameras.resolution_px=96",
    "--set", "cameras.pixel_pitch_um=28.57",  # 0.2 mm/px at 96 px -> 19.2 mm view
    "--set", "pattern.size_mm=[40, 40]",
    "--set", "pattern.dot_diameter_mm=0.8",
    "--set", "stack.footprint_mm=[40, 40]",
    "--spp", "2", "-q",
]


def _one_line_error(capsys: pytest.CaptureFixture[str], command: str, needle: str) -> None:
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"fslab {command}: error: ") and "\n" not in err, err
    assert needle in err, err


@pytest.mark.parametrize("args, needle", [
    (["--resolution", "0"], "--resolution=0 is out of range: must be 8..16384"),
    (["--resolution", "-3"], "--resolution=-3 is out of range"),
    (["--workers", "0"], "--workers=0 is out of range: must be >= 1"),
    (["--seed", "-1"], "--seed=-1 is out of range: must be >= 0"),
])
def test_budget_numbers_are_used_or_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                            args: list[str], needle: str) -> None:
    out = tmp_path / "budget"
    assert main(["budget", "plexiglas_wave_orx", "--method", "fsss", "-o", str(out), "-q",
                 *args]) == 2
    _one_line_error(capsys, "budget", needle)
    assert not out.exists()


@pytest.mark.parametrize("args, needle", [
    (["--workers", "0"], "--workers=0 is out of range: must be >= 1"),
    (["--threads", "0"], "--threads=0 is out of range: must be >= 1"),
    (["--allowed-failures", "-1"], "--allowed-failures=-1 is out of range: must be >= 0"),
])
def test_sweep_numbers_are_used_or_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           args: list[str], needle: str) -> None:
    out = tmp_path / "sweep"
    assert main(["sweep", "orx_reversal", "--out", str(out), "-q", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab sweep: error: ") and "\n" not in err and needle in err, err
    assert not out.exists()


def _args(*argv: str):  # type: ignore[no-untyped-def]
    return build_parser().parse_args(["reconstruct", "RUN", *argv])


@pytest.mark.parametrize("argv, needle", [
    # the other method's
    (["--method", "fsss", "--estimator", "dz"], "--estimator dz: only --method stereo"),
    (["--method", "fsss", "--cameras", "left", "right"],
     "--cameras left right: only --method stereo"),
    (["--method", "fsss", "--fit-index"], "--fit-index: only --method stereo --estimator"),
    (["--method", "stereo", "--estimator", "dz", "--fit-index"],
     "--fit-index: only --method stereo --estimator exact or all"),
    (["--method", "stereo", "--no-correction"], "--no-correction: only --method fsss"),
    (["--method", "stereo", "--still-motion", "turn"], "--still-motion turn: only --method "
                                                       "fsss with a still region"),
    (["--method", "fsss", "--still-motion", "slide"], "--still-motion slide: only --method "
                                                      "fsss with a still region"),
    (["--method", "stereo", "--remove-mean-displacement"], "--remove-mean-displacement: fsss "
                                                           "only"),
    # the other engine's
    (["--engine", "piv", "--fcd-radius", "0.5"], "--fcd-radius 0.5: only --engine fcd"),
    (["--engine", "flow", "--fcd-unwrap"], "--fcd-unwrap: only --engine fcd"),
    (["--engine", "fcd", "--flow-method", "farneback"],
     "--flow-method farneback: only --engine flow"),
    (["--engine", "fcd", "--windows", "64", "32"], "--windows 64 32: a PIV option"),
    (["--engine", "flow", "--overlap", "0.75"], "--overlap 0.75: a PIV option"),
    (["--engine", "fcd", "--median-threshold", "3"], "--median-threshold 3.0: a PIV option"),
    (["--engine", "flow", "--replace", "off"], "--replace off: a PIV option"),
    (["--mask-sense", "keep"], "--mask-sense keep: it says how to read the --mask files"),
    (["--mask", "m.png"], "--mask m.png: give --mask-sense keep"),
    # numbers used as given, never as "the default"
    (["--passes", "0"], "--passes=0 is out of range: must be 1..8"),
    (["--jobs", "0"], "--jobs=0 is out of range: must be >= 1"),
    (["--refine", "-1"], "--refine=-1 is out of range: must be 0..20"),
    (["--median-radius", "0"], "--median-radius=0 is out of range: must be 1..3"),
])
def test_reconstruct_refuses_an_option_it_would_ignore(argv: list[str], needle: str) -> None:
    with pytest.raises(ValueError, match=re.escape(needle)):
        check_options(_args(*argv))


@pytest.mark.parametrize("argv", [
    ["--method", "fsss", "--no-correction", "--window", "36x50", "--overlap", "0.5"],
    ["--method", "fsss", "--engine", "fcd", "--fcd-radius", "0.5", "--fcd-unwrap"],
    ["--method", "stereo", "--engine", "flow", "--flow-method", "farneback"],
    ["--method", "stereo", "--estimator", "exact", "--fit-index", "--cameras", "left",
     "right", "vertical"],
    ["--method", "fsss", "--still-mask", "s.png", "--still-motion", "slide"],
    ["--mask", "m.png", "--mask-sense", "exclude", "--passes", "1", "--refine", "0"],
])
def test_reconstruct_takes_the_options_its_method_and_engine_read(argv: list[str]) -> None:
    check_options(_args(*argv))


def test_still_motion_with_the_runs_own_still_region() -> None:
    check_options(_args("--still-motion", "slide"), has_still_region=True)


def _shipped_examples() -> list[str]:
    """Every ``fslab reconstruct`` command in the README's and the docs' code blocks and in
    ``fslab reconstruct --help``'s examples."""
    texts = [p.read_text() for p in (ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")))]
    blocks = [b for t in texts for b in re.findall(r"```[a-z]*\n(.*?)```", t, re.S)]
    sub = build_parser()._subparsers._group_actions[0].choices["reconstruct"]  # type: ignore
    blocks.append(sub.epilog or "")
    out = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            m = re.search(r"fslab reconstruct (.*)", line.split("#")[0])
            if m:
                out.append(m.group(1))
    return out


def test_shipped_examples_pass_the_option_checks() -> None:
    examples = _shipped_examples()
    assert len(examples) >= 8  # the README's, the docs' and --help's
    for example in examples:
        check_options(build_parser().parse_args(["reconstruct", *shlex.split(example)]))


@pytest.fixture(scope="module")
def vertical_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("options") / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(out), *SMALL, "--cameras",
                 "vertical", "--images", "flat_reference", "measurement",
                 "--no-previews"]) == 0
    return out


@pytest.mark.parametrize("argv, needle", [
    (["--mask", "vertcal=m.png", "--mask-sense", "keep"],
     "--mask vertcal=m.png: the run has no camera 'vertcal'; its cameras: vertical"),
    (["--still-mask", "verticl=s.png"],
     "--still-mask verticl=s.png: the run has no camera 'verticl'; its cameras: vertical"),
    (["--method", "fsss", "--estimator", "dz"], "--estimator dz: only --method stereo"),
    (["--engine", "piv", "--fcd-radius", "0.6"], "--fcd-radius 0.6: only --engine fcd"),
    (["--still-motion", "slide"], "--still-motion slide: only --method fsss with a still"),
    (["--mask", "m.png", "--mask", "vertical=n.png", "--mask-sense", "keep"],
     "--mask: camera 'vertical' is given twice ('m.png', then 'n.png')"),
    (["--still-mask", "s.png", "--still-mask", "vertical=t.png"],
     "--still-mask: camera 'vertical' is given twice"),
])
def test_reconstruct_refusals_are_one_line_and_write_nothing(
        vertical_run: Path, capsys: pytest.CaptureFixture[str], argv: list[str],
        needle: str) -> None:
    assert main(["reconstruct", str(vertical_run), "-q", "--no-figures", *argv]) == 2
    _one_line_error(capsys, "reconstruct", needle)
    assert not (vertical_run / "recon").exists()


@pytest.mark.parametrize("argv", [
    [], ["bogus"], ["render", "plexiglas_wave_orx", "-o", "x", "--resolution", "2x"],
    ["bench", "--jobs", "0"], ["reconstruct"], ["bench", "--suite", "bogus"],
])
def test_usage_errors_are_one_line(capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and ": error: " in err and "--help)" in err, err


@pytest.mark.parametrize("argv, needle", [
    (["--set", "interface.amplitude_mm=1", "--set", "interface.amplitude_mm = 2"],
     "--set interface.amplitude_mm is given twice ('interface.amplitude_mm=1', then "
     "'interface.amplitude_mm = 2')"),
    (["--spp", "4", "--set", "render.spp=8"],
     "--set render.spp is given twice ('--spp 4', then 'render.spp=8')"),
    (["--mode", "physical", "--set", "render.mode=geometric"],
     "--set render.mode is given twice"),
])
def test_render_refuses_a_field_set_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          argv: list[str], needle: str) -> None:
    out = tmp_path / "run"
    assert main(["render", "plexiglas_wave_orx", "-o", str(out), "-q", *argv]) == 2
    _one_line_error(capsys, "render", needle)
    assert not out.exists()


@pytest.mark.parametrize("argv, needle", [
    (["--set", "stack.index=1.4", "--set", "stack.index=1.5"], "--set stack.index is given"),
    (["--measured", "amplitude_error_rel_pct=1", "--measured", "amplitude_error_rel_pct=2"],
     "--measured amplitude_error_rel_pct is given twice"),
])
def test_budget_refuses_a_key_given_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          argv: list[str], needle: str) -> None:
    out = tmp_path / "budget"
    assert main(["budget", "plexiglas_wave_orx", "--method", "fsss", "-o", str(out), "-q",
                 *argv]) == 2
    _one_line_error(capsys, "budget", needle)
    assert not out.exists()


@pytest.mark.parametrize("argv, needle", [
    (["--thresholds", "t.toml"], "--thresholds t.toml: only --check reads it"),
    (["--engine", "fcd", "--no-peer"], "--no-peer: the OpenPIV timing runs with --engine piv"),
])
def test_bench_refuses_an_option_it_would_ignore(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 argv: list[str], needle: str) -> None:
    out = tmp_path / "bench"
    assert main(["bench", "--out", str(out), "-q", *argv]) == 2
    _one_line_error(capsys, "bench", needle)
    assert not out.exists()


@pytest.mark.parametrize("made", [False, True])
def test_sweep_refused_before_any_case_leaves_no_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        made: bool) -> None:
    import fslab.benchmarks.sweep as sweep

    def unreachable(*args: object, **kwargs: object) -> None:
        # what run_sweep raises when the scheduler does not answer
        raise ValueError("--scheduler 'tcp://127.0.0.1:1': cannot connect: timed out")

    monkeypatch.setattr(sweep, "run_sweep", unreachable)
    out = tmp_path / "sweep"
    if made:
        out.mkdir()
    assert main(["sweep", "orx_reversal", "--out", str(out), "-q",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    _one_line_error(capsys, "sweep", "cannot connect")
    assert out.exists() == made
    assert not made or not any(out.iterdir())


@pytest.mark.parametrize("argv, dest, expected", [
    (["render", "s", "-o", "o", "--cameras", "left", "--cameras", "right"], "cameras",
     ["left", "right"]),
    (["render", "s", "-o", "o", "--images", "reference", "--images", "measurement"], "images",
     ["reference", "measurement"]),
    (["reconstruct", "r", "--windows", "32", "--windows", "16"], "windows", ["32", "16"]),
    (["reconstruct", "r", "--cameras", "left", "--cameras", "right"], "cameras",
     ["left", "right"]),
    (["bench", "--only", "a", "--only", "b"], "only", ["a", "b"]),
    (["budget", "s", "--method", "fsss", "-o", "o", "--imperfections", "a",
      "--imperfections", "b"], "imperfections", ["a", "b"]),
])
def test_a_list_option_given_twice_keeps_both(argv: list[str], dest: str,
                                              expected: list[str]) -> None:
    """A list option given twice adds up (argparse's default keeps only the last)."""
    assert getattr(build_parser().parse_args(argv), dest) == expected
