"""Thresholds derived from a run: values, floors, failures, and a file --check can read."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from fslab.benchmarks.derive_thresholds import DeriveSettings, derive_block, round_up_2sig
from fslab.benchmarks.report import load_thresholds
from fslab.cli import main as fslab_main


def _row(case: str, kind: str, method: str, estimator: str = "-", status: str = "ok",
         **metrics: Any) -> dict[str, Any]:
    return {"case": case, "kind": kind, "method": method, "estimator": estimator,
            "status": status, "error": metrics.pop("error", ""), **metrics}


def _results() -> dict[str, Any]:
    return {
        "suite": "thesis", "resolution_px": None, "started": "2026-12-13T09:00:00+00:00",
        "command": "fslab bench --suite thesis",
        "cases": [{"name": "wave_ory_a10", "stats": {"render": {"resolution_px": 2048}}, "thesis": [
            {"method": "fsss", "metric": "amplitude_error_rel_pct", "value": 3.0,
             "text": "amplitude error 3 %", "source": "fig. 5.2"}]}],
        "rows": [
            _row("wave_ory_a10", "wave", "fsss", amplitude_error_rel_pct=-0.4,
                 wavelength_error_rel_pct=0.001, mean_height_error_rel_pct=0.0162,
                 rms_error_mm=0.0034, correlation_sign=1),
            _row("wave_orx_a10", "wave", "stereo", "dz", amplitude_error_rel_pct=-2494.0,
                 wavelength_error_rel_pct=-0.31, mean_height_error_rel_pct=0.02,
                 correlation_sign=-1),
            _row("flat20_a10", "flat", "stereo", "slope", mean_height_error_mm=-0.0123,
                 rms_error_mm=0.0131),
            _row("wave_orx_a10", "wave", "stereo", "exact", amplitude_error_rel_pct=-0.008,
                 wavelength_error_rel_pct=-0.001, mean_height_error_rel_pct=-0.0008,
                 rms_error_mm=0.00032, correlation_sign=1),
            _row("wave_oblique_a10", "wave", "stereo", "dz", amplitude_error_rel_pct=-1349.0,
                 wavelength_error_rel_pct=-0.93, correlation_sign=-1),
            _row("tank_droplet", "tank", "stereo", "dz", status="failed",
                 error='stereo: ValueError: "no node"\nsecond line'),
            _row("tank_droplet", "tank", "stereo", "slope", status="failed", error="same"),
        ],
    }


def test_round_up_2sig() -> None:
    assert round_up_2sig(0.01234) == pytest.approx(0.013)
    assert round_up_2sig(0.5) == pytest.approx(0.5)  # exact values are not bumped
    assert round_up_2sig(2494.0 * 2) == pytest.approx(5000.0)
    assert round_up_2sig(0.0) == 0.0
    with pytest.raises(ValueError):
        round_up_2sig(-1.0)


def test_block_values_floors_and_failures(tmp_path: Path) -> None:
    text = derive_block(_results(), DeriveSettings(suite="thesis"))
    f = tmp_path / "t.toml"
    f.write_text("version = 1\n" + text)
    th = load_thresholds(f, "thesis", cases=["wave_ory_a10", "wave_orx_a10", "flat20_a10",
                                             "tank_droplet", "wave_oblique_a10"])
    assert th.resolution_px == 2048
    lim = th.limits
    # 2x the measured magnitude, rounded up to 2 digits
    assert lim[("wave_ory_a10", "fsss", "amplitude_error_rel_pct")].max_abs == pytest.approx(0.8)
    assert lim[("flat20_a10", "stereo/slope", "mean_height_error_mm")].max_abs == \
        pytest.approx(0.025)
    assert lim[("flat20_a10", "stereo/slope", "rms_error_mm")].max_abs == pytest.approx(0.027)
    # floored where 2x the value asks for more than the method resolves
    assert lim[("wave_ory_a10", "fsss", "wavelength_error_rel_pct")].max_abs == \
        pytest.approx(0.25)
    assert lim[("wave_ory_a10", "fsss", "rms_error_mm")].max_abs == pytest.approx(0.0068)
    assert lim[("wave_ory_a10", "fsss", "correlation_sign")].min == 1
    # the OrX dz amplitude is the physical reversal: not a regression target, nor is its sign
    assert ("wave_orx_a10", "stereo/dz", "amplitude_error_rel_pct") not in lim
    assert ("wave_orx_a10", "stereo/dz", "correlation_sign") not in lim
    assert lim[("wave_orx_a10", "stereo/dz", "wavelength_error_rel_pct")].max_abs == \
        pytest.approx(0.62)
    # the exact estimator is held to its amplitude, wavelength, level and sign on OrX
    assert {m for c, k, m in lim if (c, k) == ("wave_orx_a10", "stereo/exact")} == {
        "amplitude_error_rel_pct", "wavelength_error_rel_pct", "mean_height_error_rel_pct",
        "rms_error_mm", "correlation_sign"}
    # the dz estimator is no estimator of an oblique wave (its OrX part reverses)
    assert not any((c, k) == ("wave_oblique_a10", "stereo/dz") for c, k, _ in lim)
    # a failed method becomes one known failure with the run's reason on one line
    assert list(th.known_failures) == [("tank_droplet", "stereo")]
    assert "\n" not in th.known_failures[("tank_droplet", "stereo")]
    # the measured value and the thesis's number are in the comment
    line = next(s for s in text.splitlines() if s.startswith("amplitude_error_rel_pct = 0.8"))
    assert "-0.4" in line and "thesis amplitude error 3 %" in line


def test_settings_and_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="factor"):
        DeriveSettings(suite="thesis", factor=1.0)
    with pytest.raises(ValueError, match="suite"):
        DeriveSettings(suite="a.b")
    with pytest.raises(ValueError, match="no rows"):
        derive_block({"rows": []}, DeriveSettings(suite="thesis"))
    (tmp_path / "results.json").write_text(json.dumps(_results()))
    assert fslab_main(["bench", "thresholds", str(tmp_path)]) == 0
    assert "[thesis.wave_ory_a10.\"fsss\"]" in capsys.readouterr().out
    assert fslab_main(["bench", "thresholds", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fslab bench thresholds: error: ") and "missing" in err
    assert len(err.strip().splitlines()) == 1
    assert fslab_main(["bench", "thresholds", str(tmp_path), "--factor", "0.5"]) == 2
    assert "--factor=0.5 is out of range" in capsys.readouterr().err
