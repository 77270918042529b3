"""The thesis cases' budgets script: every case's scene, overrides and measured metrics are
valid, so its sweeps expand, and its arguments are checked."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

from fslab.benchmarks.budget import METRICS, budget_specs, load_imperfections
from fslab.benchmarks.sweep import expand_cases

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "scripts" / "thesis_budgets.py"


def _script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("thesis_budgets", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_case_expands() -> None:
    cases = _script().CASES
    imps = [i.at(512) for i in load_imperfections()]
    assert len(cases) == 8
    for name, (scene, method, overrides, measured) in cases.items():
        assert measured and set(measured) <= set(METRICS), name
        oat, mc = budget_specs(scene, method, imps, overrides=overrides)
        assert len(expand_cases(oat)) == oat.n_planned and len(expand_cases(mc)) == 24, name


def test_a_part_of_the_table_needs_a_tag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        _script().main(["--imperfections", "blur"])
    assert "go together" in capsys.readouterr().err
