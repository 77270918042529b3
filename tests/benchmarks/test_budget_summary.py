"""The budgets' summary: measured errors confronted with their Monte Carlo, and the
tolerances for 1 %, on two hand-made budgets whose answers are counted by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from fslab.benchmarks.budget_summary import confront, load_budgets, tolerances
from fslab.cli import main as fslab_main


def _sens(name: str, metric: str, at_minus: float, at_plus: float) -> dict[str, Any]:
    return {"imperfection": name, "metric": metric, "per_unit": 0.0, "at_plausible": at_plus,
            "linearity": 0.0, "values": [], "errors": [], "at_minus": at_minus,
            "at_plus": at_plus}


def _budget(method: str, measured: dict[str, float], values: list[float],
            sens: list[dict[str, Any]], metric: str) -> dict[str, Any]:
    return {"scene": "s", "method": method, "estimator": "dz" if method == "stereo" else "-",
            "scale": "quick", "resolution_px": 512, "overrides": [],
            "imperfections": [{"name": "plate", "unit": "mm", "plausible": 0.02},
                              {"name": "index", "unit": "1", "plausible": 0.003}],
            "sensitivities": sens, "measured": measured, "baseline": {metric: 0.01},
            "monte_carlo": [{"metric": metric, "n": len(values), "mean": 0, "std": 0,
                             "p05": min(values), "p50": 0, "p95": max(values),
                             "values": values}], "failed_cases": 0}


@pytest.fixture()
def folder(tmp_path: Path) -> Path:
    m = "mean_height_error_rel_pct"
    cases = {
        # 2 of 20 cases (10 %) reach 0.35 in magnitude: explained
        "flat": _budget("stereo", {m: 0.35}, [0.1] * 18 + [-0.4, 0.5],
                        [_sens("plate", m, 1.1, -1.0), _sens("index", m, 0.4, -0.4)], m),
        # 1 of 40 (2.5 %) reaches 0.097: at the edge; plate costs 0.5 here
        "flat5": _budget("stereo", {m: 0.097}, [0.01] * 39 + [0.1],
                         [_sens("plate", m, -0.5, 0.5), _sens("index", m, 0.1, -0.1)], m),
        # the method's own error (0.01) already reaches 0.005
        "own": _budget("stereo", {m: 0.005}, [0.1] * 20, [_sens("plate", m, 0.1, -0.1)], m),
        # nothing reaches 3 %: not explained
        "wave": _budget("fsss", {"amplitude_error_rel_pct": 3.0}, [0.5, -0.6, 0.2],
                        [_sens("index", "amplitude_error_rel_pct", 0.4, -0.41),
                         _sens("plate", "amplitude_error_rel_pct", 0.0, 0.0)],
                        "amplitude_error_rel_pct"),
    }
    for name, b in cases.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "budget.json").write_text(json.dumps(b))
    return tmp_path


def test_each_measured_error_gets_a_verdict(folder: Path) -> None:
    conf = {c.case: c for c in confront(load_budgets(folder))}
    assert (conf["flat"].n_reaching, conf["flat"].n, conf["flat"].verdict) == (2, 20,
                                                                              "explained")
    assert (conf["flat5"].n_reaching, conf["flat5"].verdict) == (1, "at the edge")
    assert (conf["wave"].n_reaching, conf["wave"].verdict) == (0, "not explained")
    assert conf["wave"].largest == 0.6 and conf["flat"].own == 0.01
    assert conf["own"].verdict == "the method alone"
    assert conf["flat"].dominant.startswith("plate (+1.1 / -1)")
    assert conf["wave"].dominant.startswith("index")


def test_the_tolerance_for_one_percent_is_the_worst_case(folder: Path) -> None:
    tols = {(t.method, t.imperfection): t for t in tolerances(load_budgets(folder))}
    plate = tols["stereo", "plate"]
    # worst over the two stereo cases: 1.1 % at 0.02 mm, so 1 % at 0.02 / 1.1
    assert plate.worst_case == "flat" and plate.worst_change_pct == 1.1
    assert plate.tolerance_for_1pct == pytest.approx(0.02 / 1.1) and plate.must_control
    assert tols["stereo", "index"].tolerance_for_1pct == pytest.approx(0.003 / 0.4)
    assert tols["stereo", "index"].must_control  # 0.4 > 0.25 of the 1 %
    assert math.isinf(tols["fsss", "plate"].tolerance_for_1pct)
    assert not tols["fsss", "plate"].must_control


def test_the_summary_is_written(folder: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert fslab_main(["bench", "budgets", str(folder)]) == 0
    md = (folder / "summary.md").read_text()
    assert "| flat | stereo/dz | mean_height_error_rel_pct | 0.35 |" in md
    assert "**not explained**" in md and "[flat5](flat5/budget.md)" in md
    data = json.loads((folder / "summary.json").read_text())
    assert len(data["confrontation"]) == 4
    assert (folder / "confrontation.png").stat().st_size > 1000
    assert fslab_main(["bench", "budgets", str(folder / "nothing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fslab bench budgets: error: ") and "no such folder" in err
    with pytest.raises(SystemExit):
        fslab_main(["bench", "budgets"])


def test_a_tolerance_far_beyond_the_band_is_not_a_number() -> None:
    """A change of 0.0002 % at 0.01 deg scales to 41 deg for 1 %: a straight line that far
    from where it was measured says nothing, so the table says it is far beyond."""
    from fslab.benchmarks.budget_summary import FAR_BEYOND, Tolerance, tolerance_rows

    def row(tol: float) -> str:
        t = Tolerance(method="fsss", imperfection="interface_wedge", unit="deg",
                      plausible=0.01, worst_change_pct=0.01 / tol, worst_case="c",
                      worst_metric="m", tolerance_for_1pct=tol, must_control=False)
        return tolerance_rows([t])[0][5]

    assert row(41.2) == f"beyond {FAR_BEYOND:g} x plausible"
    assert row(0.5) == "±0.5 deg"
    assert row(math.inf) == "–"
