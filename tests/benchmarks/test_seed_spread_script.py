"""``benchmarks/scripts/seed_spread.py``: what it runs for each seed and how it counts misses."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from fslab.rundir import BenchRow
from tests.benchmarks._scripts import load_script


def test_each_seed_changes_only_the_two_seeds_and_misses_are_counted(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The suite's case with ``render.seed`` and ``sensor.seed`` appended (seed 0 is the suite's
    own run: sensor seed 1), every checked metric of the case reported per seed, and a seed
    counted as a miss where its value breaks the threshold or its method failed."""
    script = load_script("seed_spread")
    seen: list[Any] = []

    def fake_run_case(spec: Any, runs: Path, **_: Any) -> list[BenchRow]:
        seen.append(spec)
        seed = int(spec.overrides[-2].split("=")[1])
        if seed == 2:  # the stereo run failed for this draw
            return [BenchRow(case=spec.name, scene=spec.scene, method="stereo",
                             estimator="-", status="failed", error="x")]
        return [BenchRow.from_json({"case": spec.name, "scene": spec.scene, "method": "stereo",
                                    "estimator": "dz", "status": "ok",
                                    "mean_height_error_rel_pct": 0.5 * seed})]

    monkeypatch.setattr(script, "run_case", fake_run_case)
    table = script.spread("quick", ["tank_droplet"], [0, 1, 2, 3], tmp_path)
    assert [s.overrides[-2:] for s in seen] == [
        (f"render.seed={k}", f"sensor.seed={k + 1}") for k in range(4)]
    base = next(c for c in script.get_suite("quick") if c.name == "tank_droplet").spec
    assert all(s.overrides[:-2] == base.overrides and s.methods == base.methods for s in seen)
    (dz,) = [r for r in table if r["method"] == "stereo/dz"]
    assert dz["values"] == [0.0, 0.5, None, 1.5]
    # the shipped threshold, and one seed over a limit made for the test
    assert dz["max_abs"] > 0
    assert script._misses({**dz, "max_abs": 1.0}) == 2  # the failed draw and 1.5
    assert script._misses({**dz, "max_abs": 2.0}) == 1
    with pytest.raises(SystemExit, match="no case nope"):
        script.spread("quick", ["nope"], [0], tmp_path)
