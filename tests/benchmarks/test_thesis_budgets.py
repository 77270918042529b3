"""The thesis cases' budgets script: every case's scene, overrides and measured metrics are
valid, so its sweeps expand, and its arguments are checked."""

from __future__ import annotations

from types import ModuleType

import pytest

from fslab.benchmarks.budget import METRICS, budget_specs, load_imperfections
from fslab.benchmarks.sweep import expand_cases
from tests.benchmarks._scripts import load_script


def _script() -> ModuleType:
    return load_script("thesis_budgets")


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
