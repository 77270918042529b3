"""The sweep studies redrawn from the committed results give the committed findings."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from fslab.benchmarks.report.studies import make_study

ROOT = Path(__file__).resolve().parents[2]


def _findings(path: Path) -> list[str]:
    """The findings without the two regenerate commands (they name the output folder)."""
    return [line for line in path.read_text().splitlines()
            if not line.startswith(("fslab sweep", "fslab bench study"))]


@pytest.mark.parametrize("study", [
    "setup",
    pytest.param("orx_reversal", marks=pytest.mark.slow),
    pytest.param("orientation", marks=pytest.mark.slow),
])
def test_study_from_committed_results(tmp_path: Path, study: str) -> None:
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    shutil.copy(ROOT / "benchmarks" / "sweeps" / f"{study}.toml", sweep / "spec.toml")
    committed = ROOT / "benchmarks" / "results" / "sweeps" / study
    shutil.copy(committed / "results.csv", sweep / "results.csv")
    written = make_study(sweep, tmp_path / "out")
    assert {p.name for p in written} >= {"findings.md", "results.csv"}
    assert (tmp_path / "out" / next(p.name for p in written if p.suffix == ".png")).stat(
    ).st_size > 10_000
    assert _findings(tmp_path / "out" / "findings.md") == _findings(committed / "findings.md")
