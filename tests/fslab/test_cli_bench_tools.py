"""``fslab bench TOOL``: every tool's help, its one-line errors, its shared options.

The tools' real runs on tiny inputs are in the tests of their benchmarks
(``tests/benchmarks/test_peer_piv.py``, ``test_scaling.py``, ``test_engine_suites.py``,
``test_derive_thresholds.py``, ``test_budget_summary.py``,
``tests/reconstruct/test_piv_real_pairs.py``); :func:`test_a_study_is_drawn_by_the_command`
runs ``study`` here on a committed sweep's table.
"""

from __future__ import annotations

import argparse
import importlib
import shutil
from pathlib import Path

import pytest

from fslab import choices
from fslab.cli import main
from fslab.cli.app import build_parser
from fslab.cli.bench_tools import TOOLS

ROOT = Path(__file__).resolve().parents[2]


def _help(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("tool", list(TOOLS))
def test_every_tool_explains_itself(tool: str, capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(["bench", tool], capsys)
    assert text.startswith(f"usage: fslab bench {tool}")
    assert "example" in text  # how to run it, in its own words
    p = argparse.ArgumentParser(add_help=False)
    TOOLS[tool].configure(p)
    for action in p._actions:  # every option is listed with its help
        assert action.help, action.dest
        assert (action.option_strings[-1] if action.option_strings else action.metavar) in text


def test_the_suite_help_lists_the_tools(capsys: pytest.CaptureFixture[str]) -> None:
    text = _help(["bench"], capsys)
    for tool, spec in TOOLS.items():
        assert f"{tool} {' '.join(spec.help.split())}" in text


@pytest.mark.parametrize(("argv", "says"), [
    (["bench", "peer", "--size", "8"], "fslab bench peer: error: --size=8 is out of range"),
    (["bench", "peer", "--repeat", "0"], "--repeat=0 is out of range: must be >= 1"),
    (["bench", "peer", "--overlap", "1"],
     "--overlap=1.0 is out of range: must be 0 <= value <= 0.9"),
    (["bench", "peer", "--size", "64", "--window", "32", "--passes", "3", "--no-openpiv",
      "--no-fluidimage"], "the first pass's 128 px window is larger than the --size 64 px"),
    (["bench", "real-pairs", "--refine", "0", "-1"], "--refine=-1 is out of range"),
    (["bench", "engines", "--out", "X", "--repeat", "0"], "--repeat=0 is out of range"),
    (["bench", "engines", "--out", "X", "--wavelengths-px", "1"],
     "--wavelengths-px=1 is out of range: must be >= 2"),
    (["bench", "thresholds", "X", "--factor", "0"], "--factor=0.0 is out of range"),
    (["bench", "study", "no/such/sweep"], "fslab bench study: error: 'no/such/sweep': no "
                                          "spec.toml"),
])
def test_a_bad_number_is_one_line(argv: list[str], says: str, tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and says in err
    assert not any(tmp_path.iterdir())  # refused before anything was written


@pytest.mark.parametrize("argv", [
    ["bench", "peer", "--no-such-flag"],
    ["bench", "peer", "--size", "big"],
    ["bench", "scaling"],  # --out is required
    ["bench", "engines", "--out", "X", "--engines", "nosuch"],
    ["bench", "thresholds"],
    ["bench", "nosuch"],
    ["bench", "--check", "peer"],  # a suite option before a tool would be ignored
    ["bench", "--jobs", "2", "scaling", "--out", "X"],
])
def test_a_bad_flag_is_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    # an unknown option is the top parser's to report (as for every fslab command)
    assert len(err.strip().splitlines()) == 1 and err.startswith("fslab")
    assert "(see fslab" in err and "--help)" in err


def test_a_suite_option_before_a_tool_says_whose_it_is(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    with pytest.raises(SystemExit):
        main(["bench", "--reuse", "engines", "--out", "X"])
    assert "--reuse: an option of the suite run; fslab bench engines reads only the options " \
           "after its name" in capsys.readouterr().err


def test_without_a_tool_the_suite_runs_as_before() -> None:
    args = build_parser().parse_args(["bench", "--suite", "quick", "--out", "X", "--check",
                                      "--jobs", "2"])
    assert args.bench_tool is None and args.suite == "quick" and args.jobs == 2
    assert args.check and args.out == Path("X")
    # a tool's own --out is the tool's, not the suite's
    args = build_parser().parse_args(["bench", "engines", "--out", "Y", "--scale", "quick"])
    assert args.bench_tool == "engines" and args.out == Path("Y")


def test_the_choices_are_the_benchmarks_own() -> None:
    """The parsers' choices (fslab.choices, cheap to import) name what the modules run."""
    from fslab.benchmarks import engine_comparison, peer_piv, real_pairs
    from fslab.benchmarks.scaling import stages
    from fslab.benchmarks.sweep import STUDIES

    assert tuple(peer_piv.REFERENCE_LANDING) == choices.PEER_REFERENCES
    assert tuple(real_pairs.PAIRS) == choices.REAL_PAIRS
    assert tuple(engine_comparison.CASES) == choices.COMPARISON_CASES
    assert engine_comparison.SWEEP_WAVELENGTHS_PX == choices.COMPARISON_WAVELENGTHS_PX
    assert stages.DEFAULT_RESOLUTIONS_PX == choices.SCALING_RESOLUTIONS_PX
    assert STUDIES == choices.STUDIES
    for tool in TOOLS.values():  # each tool names a module that runs it
        assert callable(importlib.import_module(tool.module).run_command), tool.module


def test_a_shared_option_is_spelled_alike_everywhere() -> None:
    """--out, --repeat, --json, --quiet, ... have one type and metavar in every command."""
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    bench = commands["bench"]
    tools = bench._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    seen: dict[str, tuple[object, object, object]] = {}
    for name, p in [*commands.items(), *tools.items()]:
        for action in p._actions:
            if action.dest not in ("out", "repeat", "json", "quiet", "reuse", "seed",
                                   "workers", "overwrite", "keep_runs", "no_figures", "run",
                                   "report_only", "scale", "suite", "resolution",
                                   "overrides", "variant"):
                continue
            if not action.option_strings:
                continue
            shape = (action.type, action.metavar, type(action).__name__)
            assert seen.setdefault(action.dest, shape) == shape, (name, action.dest)
    assert {"out", "repeat", "json", "quiet"} <= set(seen)


def test_a_study_is_drawn_by_the_command(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    shutil.copy(ROOT / "benchmarks" / "sweeps" / "setup.toml", sweep / "spec.toml")
    shutil.copy(ROOT / "benchmarks" / "results" / "sweeps" / "setup" / "results.csv",
                sweep / "results.csv")
    assert main(["bench", "study", str(sweep), "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "setup.png").stat().st_size > 10_000
    findings = (tmp_path / "out" / "findings.md").read_text()
    assert "fslab bench study runs/sweeps/setup --out benchmarks/results/sweeps/setup" in findings
    assert f"wrote {tmp_path / 'out' / 'findings.md'}" in capsys.readouterr().out
