"""The error budget end to end on a tiny FS-SS case, and its table of magnitudes.

FS-SS of the OrX wave at 256 px (a 106 mm view, the defaults scaled), calibrated from
its target images, with two imperfections whose effect a hand calculation gives: a
target printed larger by s shrinks every length by k = 1 / (1 + s), so the wavelength by
k and the integrated heights by k**2 (about -2 % amplitude per % of print scale); an
index assumed too high by dn shrinks h* ~ (1 - 1/n) h_p, so the amplitude by
d ln(1 - 1/n) / dn = 1 / (n (n - 1)) = -137 % per unit at n = 1.49.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from fslab.benchmarks.budget import Imperfection, budget_specs, load_imperfections, sensitivities
from fslab.benchmarks.sweep import expand_cases
from fslab.cli import main


def test_the_magnitudes_table_has_a_source_for_every_entry() -> None:
    imps = load_imperfections()
    assert len(imps) >= 8 and all(i.source and i.plausible > 0 for i in imps)
    oat, mc = budget_specs("plexiglas_wave_orx", "fsss", imps)
    fsss = [i for i in imps if "fsss" in i.methods]
    assert oat.n_planned == 1 + 4 * len(fsss) and mc.n_planned == 24
    cases = expand_cases(oat)  # every imperfection's assignment is a valid case
    assert all(c.fsss["calibration"] == "pinhole" for c in cases)
    assert oat.resolution_px == 512  # quick; the thesis scale keeps the scene's sensor
    # a noise has no sign: 0..plausible; in pixels, it follows the sensor (0.05 px at 2048)
    noise = next(i for i in imps if i.name == "centroid_noise").at(512)
    assert not noise.signed and noise.band == "0..0.0125 px"
    plate = next(i for i in imps if i.name == "plate_thickness")
    assert plate.at(512) is plate
    oat, mc = budget_specs("plexiglas_wave_orx", "fsss", [i.at(512) for i in imps])
    assert next(a for a in oat.axes if a.name == noise.name).values == pytest.approx(
        (0.003125, 0.00625, 0.009375, 0.0125))
    assert next(a for a in mc.axes if a.name == noise.name).low == 0.0
    thesis, _ = budget_specs("flat_plexiglas_20mm", "stereo", imps, scale="thesis",
                             estimator="slope")
    assert thesis.resolution_px is None and dict(thesis.stereo)["estimator"] == "slope"
    assert all(c.stereo["estimator"] == "slope" for c in expand_cases(thesis))


def test_the_physical_table_loads() -> None:
    from fslab.benchmarks.budget import load_imperfections
    from fslab.resources import package_folder

    table = load_imperfections(package_folder("fslab.benchmarks", "budgets") / "physical.toml")
    assert [i.name for i in table] == ["focus"] and table[0].plausible == 5.0


def test_a_tiny_budget(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "budget"
    # a print scale band well above the calibration's noise at 256 px (the shipped
    # table's is a glass target's 0.005 %)
    table = tmp_path / "table.toml"
    # (the index's band given for a 512 px sensor, to check that it follows the sensor)
    table.write_text("\n".join(
        f'[[imperfection]]\nname = "{name}"\ndescription = "d"\nset = ["{field}={{v}}"]\n'
        f'unit = "u"\nplausible = {band}\nmethods = ["fsss"]\nsource = "s"\n{extra}'
        for name, field, band, extra in (
            ("target_scale", "imperfections.target_scale_pct", 1.0, ""),
            ("fsss_index", "fsss.index_error", 0.006, "reference_px = 512\n"))))
    # one Dask worker: the other core runs the test run's other worker, and a sweep starts
    # one worker process (its imports) instead of two
    assert main(["budget", "plexiglas_wave_orx", "--method", "fsss", "--resolution", "256",
                 "--table", str(table), "--mc", "3", "--workers", "1", "-q",
                 "--measured", "amplitude_error_rel_pct=3", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Monte Carlo amplitude_error_rel_pct" in printed
    data = json.loads((out / "budget.json").read_text())
    sens = {(s["imperfection"], s["metric"]): s for s in data["sensitivities"]}
    scale = sens[("target_scale", "amplitude_error_rel_pct")]
    # k**2 - 1 = -1.99 % and k - 1 = -0.99 % per % of scale; measured -1.996 and -0.994,
    # the points within 7 % and 11 % of the change of the line (the calibration's noise at
    # 256 px): the tolerances
    assert scale["per_unit"] == pytest.approx(-1.99, abs=0.2)
    assert sens[("target_scale", "wavelength_error_rel_pct")]["per_unit"] == pytest.approx(
        -0.99, abs=0.12)
    index = sens[("fsss_index", "amplitude_error_rel_pct")]
    assert index["per_unit"] == pytest.approx(-100 / (1.49 * 0.49), rel=0.05)  # -137 %
    assert index["linearity"] < 0.05  # measured 0.00
    assert {m["metric"]: m["n"] for m in data["monte_carlo"]}["amplitude_error_rel_pct"] == 3
    # the baseline is the case without imperfections: the method's own error, here small
    assert abs(data["baseline"]["amplitude_error_rel_pct"]) < 0.5
    assert data["resolution_px"] == 256 and data["overrides"] == []
    assert {i["name"]: i["plausible"] for i in data["imperfections"]}["fsss_index"] == 0.003
    assert "cases reaching it" in (out / "budget.md").read_text()
    for name in ("budget.md", "sensitivities.csv", "monte_carlo.csv", "tornado.png",
                 "monte_carlo.png"):
        assert (out / name).stat().st_size > 100
    # every case's run was dropped once its rows were recorded (--keep-runs keeps them), and
    # the image cache at the end
    for sweep in ("oat", "mc"):
        left = list((out / sweep / "runs").glob("*")) + list((out / sweep / "runs").glob(".*"))
        assert left == [], left
        assert len(list((out / sweep / "cases").glob("*.json"))) >= 3
    assert main(["budget", "plexiglas_wave_orx", "--method", "fsss", "--imperfections",
                 "nope", "-o", str(tmp_path / "x")]) == 2
    assert "'nope' is not in the table" in capsys.readouterr().err
    assert main(["budget", "plexiglas_wave_orx", "--method", "fsss", "--measured", "rms=1",
                 "-o", str(tmp_path / "x")]) == 2
    assert "expected METRIC=VALUE" in capsys.readouterr().err


def test_an_unsigned_imperfection_has_no_minus_end() -> None:
    imp = Imperfection(name="noise", description="", set=("calibration.centroid_noise_px={v}",),
                       unit="px", plausible=0.04, methods=("fsss",), source="s", signed=False)
    rows = [{"method": "fsss", "estimator": "-", "status": "ok", "noise": x,
             "rms_error_mm": 0.01 + 0.5 * x} for x in (0.0, *imp.steps)]
    (s,) = [s for s in sensitivities(rows, [imp], "fsss", "-") if s.metric == "rms_error_mm"]
    assert math.isnan(s.at_minus) and s.at_plus == pytest.approx(0.02)
    assert s.per_unit == pytest.approx(0.5) and s.largest_change == pytest.approx(0.02)
