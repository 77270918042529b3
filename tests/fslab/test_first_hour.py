"""A new user's first commands: where the docs are, the default suite, progress in a log,
and an argument error that comes alone."""

from __future__ import annotations

import io
import tomllib
from pathlib import Path
from typing import Any

import pytest

from fslab.cli import main as fslab_main
from fslab.cli.app import build_parser

REPO = Path(__file__).resolve().parents[2]


def test_the_top_level_help_says_where_the_docs_are(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        fslab_main(["--help"])
    out = capsys.readouterr().out
    assert "documentation:" in out and "fslab docs" in out


def test_fslab_docs_lists_prints_and_locates_every_shipped_page(
        capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.docs import page_names

    pages = sorted(p.stem for p in (REPO / "docs").glob("*.md"))
    assert page_names() == pages and "physics" in pages
    assert fslab_main(["docs"]) == 0
    listing = capsys.readouterr().out
    assert all(name in listing for name in pages)
    assert "The physics behind fslab" in listing  # each page with its title
    assert fslab_main(["docs", "setup-file"]) == 0
    assert capsys.readouterr().out == (REPO / "docs" / "setup-file.md").read_text()
    assert fslab_main(["docs", "physics.md", "--path"]) == 0
    assert Path(capsys.readouterr().out.strip()).samefile(REPO / "docs" / "physics.md")
    for bad in ("nosuch", "../README"):
        assert fslab_main(["docs", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and repr(bad) in err and "physics" in err
    # a wheel ships them: the pages are package data of fslab.docs
    setuptools = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"]["fslab.docs"] == "docs"
    assert setuptools["package-data"]["fslab.docs"] == ["*.md"]


def test_bench_runs_the_quick_suite_unless_asked(capsys: pytest.CaptureFixture[str]) -> None:
    """The 19-28 min thesis suite is never a first command's surprise."""
    assert build_parser().parse_args(["bench"]).suite == "quick"
    with pytest.raises(SystemExit):
        fslab_main(["bench", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "quick (default)" in text and "thesis:" in text


def test_the_progress_helper_follows_tqdms_rule_for_a_stream(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from fslab.progress import progress_bar, stage

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    for stream, bar_shown in ((io.StringIO(), False), (Terminal(), True)):
        err = io.StringIO()
        monkeypatch.setattr(sys, "stderr", err)
        with progress_bar(total=3, desc="work", file=stream, mininterval=0) as bar:
            for k in range(3):
                stage(bar, f"step {k}")
                bar.update()
        assert ("\r" in stream.getvalue()) is bar_shown
        assert err.getvalue() == ("" if bar_shown else "work: step 0\nwork: step 1\nwork: step 2\n")
    quiet = io.StringIO()
    monkeypatch.setattr(sys, "stderr", quiet)
    with progress_bar(total=1, desc="work", enabled=False) as bar:
        stage(bar, "step")
        bar.update()
    assert quiet.getvalue() == ""


@pytest.fixture(scope="module")
def tiny_render(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """A 64 px render of the vertical camera, its standard error captured (not a terminal)."""
    import contextlib

    out = tmp_path_factory.mktemp("first") / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert fslab_main(["render", "plexiglas_wave_ory", "-o", str(out), "--resolution", "64",
                           "--cameras", "vertical", "--images", "reference", "measurement",
                           "--no-mesh-check"]) == 0
    return out, err.getvalue()


def test_progress_in_a_log_is_one_line_per_stage(tiny_render: tuple[Path, str]) -> None:
    _, err = tiny_render
    assert "\r" not in err  # no bar redraws
    lines = err.splitlines()
    assert "render plexiglas_wave_ory: vertical/reference" in lines
    assert "render plexiglas_wave_ory: vertical/measurement" in lines


@pytest.mark.parametrize("extra", [["--variant", "nosuch"], []])
def test_an_argument_error_comes_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       tiny_render: tuple[Path, str], extra: list[str]) -> None:
    """At 64 px the render has resolution notices to give (dots enlarged); a bad variant or
    an output folder that is not fslab's makes them moot: one line, exit 2."""
    run, err = tiny_render
    assert "instead of" in err  # the notices this render gives when it runs
    target = tmp_path / "new" if extra else run.parent / "mine"
    if not extra:
        target.mkdir()
        (target / "notes.txt").write_text("mine")
    assert fslab_main(["render", "plexiglas_wave_ory", "-o", str(target), "--resolution", "64",
                       "--cameras", "vertical", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab render: error:") and len(err.splitlines()) == 1
    assert not (tmp_path / "new").exists()


def test_a_bench_in_a_log_says_each_case_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.benchmarks.suite import get_suite, run_suite, runner

    def no_render(spec: Any, runs: str, reuse: bool, cache: bool) -> Any:
        return runner._failed_rows(spec, "not rendered by this test"), {"wall_s": 0.0}

    monkeypatch.setattr(runner, "_run_one", no_render)
    cases = get_suite("quick")[:2]
    run_suite(cases, tmp_path, suite="quick", progress=True, peer=False, command="test")
    err = capsys.readouterr().err
    assert "\r" not in err
    assert [ln for ln in err.splitlines() if " done (" in ln] == [
        f"fslab bench quick: {cases[0].name} done (1 of 2)",
        f"fslab bench quick: {cases[1].name} done (2 of 2)"]


def test_a_reader_that_goes_away_is_no_traceback() -> None:
    """``fslab docs | head -1``: stdout closed before fslab writes; it stops quietly (141, as
    a Unix filter killed by SIGPIPE reports), with nothing on stderr."""
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "fslab", "docs"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()          # before the interpreter has started: every write fails
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and err == ""
