"""The benchmark harness: suites, report structure, failed cases, thresholds and --check.

One tiny subset of the quick suite is rendered once per module (an FS-SS wave
whose stereo run is given an invalid window, a stereo flat, and a case whose
scene override is invalid); the rest checks the report it gives and the
exit codes of ``fslab bench``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from fslab.benchmarks import suite
from fslab.benchmarks.cases import METRIC_KEYS
from fslab.benchmarks.report import CSV_COLUMNS, check, load_thresholds, write_report
from fslab.benchmarks.suite import BenchCase, get_suite, run_suite
from fslab.cli import main as fslab_main
from fslab.rundir import BenchRow, RowScores

REPO = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- no rendering

def test_suites_hold_every_thesis_case() -> None:
    for name in ("thesis", "quick"):
        cases = {c.name: c for c in get_suite(name)}
        for a in ("a05", "a10", "a15", "a23p5"):
            assert cases[f"flat20_{a}"].spec.methods == ("stereo",)
            for orient in ("orx", "ory"):
                assert "stereo" in cases[f"wave_{orient}_{a}"].spec.methods
        for n in ("flat_glass_1p88", "flat_glass_10", "lens_convex", "lens_concave",
                  "circular_appB", "tank_droplet", "tank_two_source"):
            assert n in cases
        for n in ("wave_orx_a10", "wave_ory_a10", "tank_droplet", "tank_two_source",
                  "circular_appB"):
            assert cases[n].spec.methods == ("fsss", "stereo")
        phys = [c for c in cases.values() if c.spec.params["mode"] == "physical"]
        assert {c.name for c in phys} >= {"flat20_a10_phys", "wave_ory_a10_phys",
                                          "tank_droplet_phys"}
        assert all('render.mode="physical"' in c.spec.overrides for c in phys)
        assert "cameras.stereo_angles_deg=[-23.5, 23.5]" in cases["flat20_a23p5"].spec.overrides


def test_thesis_table_numbers_are_attached() -> None:
    cases = {c.name: c for c in get_suite("thesis")}

    def value(case: str, method: str, metric: str) -> float | None:
        return next((t.value for t in cases[case].thesis
                     if t.method == method and t.metric == metric), None)

    assert value("wave_orx_a10", "fsss", "wavelength_error_rel_pct") == 3.38
    assert value("flat20_a23p5", "stereo", "mean_height_error_rel_pct") == 0.073
    assert value("flat20_a10", "stereo", "mean_height_error_rel_pct") == 0.353
    assert value("flat20_a05", "stereo", "mean_height_error_rel_pct") == 0.097
    assert value("flat_glass_1p88", "stereo", "mean_height_error_mm") == 0.2447
    assert value("flat_glass_10", "stereo", "mean_height_error_mm") == 0.1623
    assert value("flat20_a10", "stereo", "mean_height_error_mm") == 0.0138
    assert value("wave_ory_a15", "stereo", "amplitude_error_rel_pct") == 8.0
    assert value("wave_orx_a05", "stereo", "correlation_sign") == -1.0
    assert value("lens_concave", "stereo", "max_abs_error_mm") == 0.1788


def test_resolution_scales_windows_and_is_validated() -> None:
    base = {c.name: c for c in get_suite("quick")}
    half = {c.name: c for c in get_suite("quick", resolution_px=128)}
    assert half["flat20_a10"].spec.resolution_px == 128
    w0 = base["wave_ory_a10"].spec.fsss["window_px"]
    w1 = half["wave_ory_a10"].spec.fsss["window_px"]
    assert all(b <= a for a, b in zip(w0, w1, strict=True)) and min(w1) >= 12
    with pytest.raises(ValueError, match="--resolution"):
        get_suite("quick", resolution_px=8)
    with pytest.raises(ValueError, match="suite"):
        get_suite("nope")


def _rows() -> list[BenchRow]:
    return [
        BenchRow("a", "s", "fsss", "-",
                 scores=RowScores(amplitude_error_rel_pct=-2.0, correlation_sign=1)),
        BenchRow("a", "s", "stereo", "dz",
                 scores=RowScores(amplitude_error_rel_pct=None, correlation_sign=-1)),
        BenchRow("b", "s", "stereo", "-", status="failed",
                 error="render: ValueError: stack.index=0.5 is out of range"),
    ]


def test_thresholds_file_and_check(tmp_path: Path) -> None:
    f = tmp_path / "t.toml"
    f.write_text('version = 1\n[quick]\nresolution_px = 256\n'
                 '[quick.a.fsss]\namplitude_error_rel_pct = 3.0  # passes\n'
                 'correlation_sign = { min = 1 }\n'
                 '[quick.a."stereo/dz"]\namplitude_error_rel_pct = 1.0  # no value\n'
                 'correlation_sign = { min = 1 }  # fails\n'
                 '[quick.c.fsss]\nrms_error_mm = 0.1  # case not run: skipped\n')
    th = load_thresholds(f, "quick")
    assert th.version == 1 and th.resolution_px == 256 and len(th.limits) == 5
    res = check(_rows(), th, resolution_px=128)
    got = {(v.case, v.method, v.metric) for v in res.violations}
    assert got == {("a", "stereo/dz", "amplitude_error_rel_pct"),
                   ("a", "stereo/dz", "correlation_sign"), ("b", "stereo", "status")}
    assert res.n_checked == 4 and not res.passed and "256 px" in res.note
    assert "stack.index=0.5" in next(v.reason for v in res.violations if v.case == "b")
    with pytest.raises(ValueError, match="no case 'a'"):
        load_thresholds(f, "quick", cases=["b"])
    for bad, msg in (('version = 2\n', "version"),
                     ('version = 1\n[quick.a.fsss]\nnot_a_metric = 1\n', "unknown metric"),
                     ('version = 1\n[quick.a.fs]\nrms_error_mm = 1\n', "method must be"),
                     ('version = 1\n[quick.a.fsss]\nrms_error_mm = "x"\n', "expected a number"),
                     ('version = 1\n[quick.a.fsss\n', "invalid TOML")):
        f.write_text(bad)
        with pytest.raises(ValueError, match=msg):
            load_thresholds(f, "quick")
    with pytest.raises(ValueError, match="not found"):
        load_thresholds(tmp_path / "missing.toml", "quick")


def test_known_failure_does_not_fail_check(tmp_path: Path) -> None:
    f = tmp_path / "t.toml"
    f.write_text('version = 1\n[quick.b.stereo]\nknown_failure = "tank stereo: reversed"\n'
                 '[quick.a.fsss]\nknown_failure = "was broken"\n')
    res = check(_rows(), load_thresholds(f, "quick"))
    assert res.passed and len(res.known) == 2
    assert "tank stereo: reversed" in res.known[1] or "tank stereo: reversed" in res.known[0]
    assert any("passed now" in k for k in res.known)
    f.write_text('version = 1\n[quick.b.stereo]\nrms_error_mm = 1\n')
    with pytest.raises(ValueError, match="only known_failure"):
        load_thresholds(f, "quick")


def test_shipped_thresholds_parse() -> None:
    for name in ("thesis", "quick"):
        th = load_thresholds(REPO / "benchmarks" / "thresholds.toml", name,
                             cases=[c.name for c in get_suite(name)])
        assert th.limits, name


# --------------------------------------------------------------------------- tiny run

def _tiny_cases() -> list[BenchCase]:
    quick = {c.name: c for c in get_suite("quick")}
    wave = quick["wave_ory_a10"]
    wave = dataclasses.replace(wave, spec=dataclasses.replace(
        wave.spec, stereo={"window_px": (3, 3)}))  # under the smallest window: stereo fails
    flat = quick["flat_glass_10"]
    bad = dataclasses.replace(flat, spec=dataclasses.replace(
        flat.spec, name="bad_index", overrides=(*flat.spec.overrides, "stack.index=0.5")))
    return [wave, flat, bad]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, dict[str, Path], Path]:
    out = tmp_path_factory.mktemp("bench")
    result = run_suite(_tiny_cases(), out, suite="quick", progress=False, peer=True,
                       command="pytest tiny")
    paths = write_report(result, out)
    return result, paths, out


def test_failed_cases_reported_while_others_run(tiny: Any) -> None:
    result, _, _ = tiny
    by = {(r.case, r.method, r.estimator): r for r in result.rows}
    bad = by[("bad_index", "stereo", "-")]
    assert bad.status == "failed" and "stack.index=0.5" in bad.error
    assert "\n" not in bad.error
    stereo_fail = by[("wave_ory_a10", "stereo", "-")]
    assert stereo_fail.status == "failed" and "window_px" in stereo_fail.error
    fsss = by[("wave_ory_a10", "fsss", "-")]
    amplitude = fsss.value("amplitude_error_rel_pct")
    assert fsss.ok and amplitude is not None and math.isfinite(amplitude)
    assert abs(amplitude) < 30 and fsss.value("correlation_sign") == 1
    for est in ("dz", "slope", "exact"):
        r = by[("flat_glass_10", "stereo", est)]
        mean_error = r.value("mean_height_error_mm")
        assert r.ok and mean_error is not None and abs(mean_error) < 1.0
    stats = result.case_stats["flat_glass_10"]
    assert stats.peak_rss_mb is not None and stats.peak_rss_mb > 0
    assert stats.render.rays_per_s is not None and stats.render.rays_per_s > 0


def test_report_files_and_columns(tiny: Any) -> None:
    result, paths, out = tiny
    for key in ("md", "html", "json", "csv"):
        assert paths[key].is_file() and paths[key].stat().st_size > 0
    with paths["csv"].open() as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames or ()) == CSV_COLUMNS
        rows = list(reader)
    assert len(rows) == len(result.rows)
    bad = [r for r in rows if r["case"] == "bad_index"]
    assert bad and all(r["status"] == "failed" and "stack.index" in r["error"] for r in bad)
    ok = [r for r in rows if r["status"] == "ok"]
    # FS-SS of the wave; the three stereo estimators (dz, slope, exact) of the glass flat
    assert len(ok) == 4 and all(float(r["rms_error_mm"]) >= 0 for r in ok)
    assert any("3.38 %" in r["thesis"] for r in rows if r["case"] == "wave_ory_a10")
    doc = json.loads(paths["json"].read_text())
    for key in ("schema", "suite", "command", "machine", "cases", "rows", "performance",
                "wall_s"):
        assert key in doc
    assert doc["machine"]["packages"]["mitsuba"]
    assert {c["name"] for c in doc["cases"]} == {"wave_ory_a10", "flat_glass_10", "bad_index"}
    assert all(set(METRIC_KEYS) <= set(r) for r in doc["rows"] if r["status"] == "ok")
    pairs = doc["performance"]["piv_vs_openpiv"]
    assert pairs and "fslab" in pairs[0], pairs[0]  # the pair ran (its error otherwise)
    assert pairs[0]["fslab"]["vectors_per_s"] > 0
    md = paths["md"].read_text()
    for heading in ("## Thesis numbers beside ours", "## Results", "## Failures",
                    "## Performance", "## Figures"):
        assert heading in md
    wave_row = next(r for r in doc["rows"] if r["case"] == "wave_ory_a10"
                    and r["method"] == "fsss")
    assert wave_row["rms_error_mm"] ** 2 == pytest.approx(
        wave_row["shape_rms_mm"] ** 2 + wave_row["level_error_mm"] ** 2, rel=1e-9)
    assert "shape RMS / level µm" in md
    failures = md.split("## Failures")[1].split("##")[0]
    assert "bad_index" in failures and "stack.index=0.5" in failures
    for link in re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md):
        assert (out / link).is_file(), link
    assert (out / "figures" / "wave_ory_a10" / "fsss_maps3d.png").is_file()


def test_the_report_shows_the_error_budgets(tiny: Any, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    result, _, _ = tiny
    paths = write_report(result, tmp_path, figures=False,
                         budgets=REPO / "benchmarks" / "results" / "budget")
    md = paths["md"].read_text()
    assert "## Error budgets" in md and "| orx_fsss_quick | fsss | amplitude_error_rel_pct" in md
    assert "tolerance for 1 %" in md
    assert "Error budgets" in paths["html"].read_text()
    assert fslab_main(["bench", "--budgets", str(tmp_path / "none"), "--only", "flat20_a05"]) == 2
    assert "--budgets:" in capsys.readouterr().err


def test_the_report_shows_the_cost_growth(tiny: Any, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.benchmarks import scaling as sc

    result, _, _ = tiny
    rows = []
    for n in (512, 1024):
        stages = {s: {"status": "ok", "work_s": n / 100, "wall_s": n / 100 + 1.0,
                      "cpu_s": n / 100, "peak_rss_mib": 100.0 + n / 10, "details": {}}
                  for s in sc.STAGES}
        stages["render"]["details"] = {"images": 15, "per_image_s": n / 1500}
        rows.append({"resolution_px": n, "pixels_px": n * n, "stages": stages})
    growth = tmp_path / "growth"
    sc.write_scaling({"scene": "plexiglas_wave_orx", "command": "test", "rows": rows,
                      "startup": {}}, growth)
    out = tmp_path / "report"
    paths = write_report(result, out, figures=False, scaling=growth)
    md = paths["md"].read_text()
    assert "### Cost growth with the sensor resolution" in md
    assert "| 1024 | 1.05 | 10.2 | 202 | 15 | 0.683 |" in md  # the 1024 px row's render cells
    assert "Growth exponents between 512 and 1024 px" in md
    assert "| render | 0.50 | 1.00 |" in md  # time doubles for 4x the pixels: exponent 0.5
    assert (out / "figures" / "scaling.png").is_file() and "figures/scaling.png" in md
    text = paths["html"].read_text()
    assert "Cost growth with the sensor resolution" in text and "1.05" in text
    assert fslab_main(["bench", "--scaling", str(tmp_path / "none"), "--only",
                       "flat20_a05"]) == 2
    err = capsys.readouterr().err
    assert "--scaling:" in err and "scaling.json" in err and "\n" not in err.strip()


def test_html_is_self_contained(tiny: Any) -> None:
    _, paths, _ = tiny
    text = paths["html"].read_text()
    srcs = re.findall(r'src="([^"]*)"', text)
    assert len(srcs) >= 5 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not re.search(r'href="(?!#)', text) and "<link" not in text and "<script" not in text
    assert "bad_index" in text and "stack.index=0.5" in text


def _write(path: Path, body: str) -> Path:
    path.write_text("version = 1\n" + body)
    return path


def test_cli_check_exit_codes(tiny: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                              capsys: pytest.CaptureFixture[str]) -> None:
    _, _, out = tiny
    cases = _tiny_cases()
    cases[0] = dataclasses.replace(cases[0], spec=dataclasses.replace(
        cases[0].spec, methods=("fsss",)))  # its render is reused, FS-SS only
    monkeypatch.setattr(suite, "get_suite",
                        lambda name, resolution_px=None, engine="piv": tuple(cases))
    common = ["--suite", "quick", "--out", str(out), "--reuse", "--no-peer", "--no-figures",
              "-q", "--check"]
    good = _write(tmp_path / "good.toml", '[quick.wave_ory_a10.fsss]\n'
                  'amplitude_error_rel_pct = 30.0\ncorrelation_sign = { min = 1 }\n')
    strict = _write(tmp_path / "strict.toml", '[quick.wave_ory_a10.fsss]\n'
                    'amplitude_error_rel_pct = 1e-9\n')
    # (a check that passes on the reused wave, exit 0, is the shipped quick case's test)
    args = [*common, "--only", "wave_ory_a10"]
    assert fslab_main(["bench", *args, "--thresholds", str(strict)]) == 1
    err = capsys.readouterr().err
    assert "wave_ory_a10 fsss amplitude_error_rel_pct" in err and "check failed" in err
    doc = json.loads((out / "results.json").read_text())
    assert doc["check"]["passed"] is False and "--check" in doc["command"]

    assert fslab_main(["bench", *common, "--only", "bad_index", "--thresholds", str(good)]) == 1
    err = capsys.readouterr().err
    assert "bad_index stereo status: failed: render: ValueError: stack.index=0.5" in err

    for argv in ([*common, "--only", "nosuch"],
                 [*common, "--only", "bad_index", "--thresholds", str(tmp_path / "no.toml")],
                 [*common, "--only", "bad_index", "--thresholds",
                  str(_write(tmp_path / "bad.toml", '[quick.wave_ory_a10.fsss]\nfoo = 1\n'))]):
        assert fslab_main(["bench", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("fslab bench: error:") and "\n" not in err
    with pytest.raises(SystemExit) as info:
        fslab_main(["bench", "--jobs", "0"])
    assert info.value.code == 2


def test_a_shipped_quick_case_meets_every_shipped_threshold(tiny: Any) -> None:
    """The regression check as the README runs it, on a shipped case and the shipped
    thresholds: the OrY wave at 256 px, FS-SS and every stereo estimator (its render is
    the module's; only the reconstruction runs). A method change that moves a number over
    its threshold fails here."""
    _, _, out = tiny
    assert fslab_main(["bench", "--suite", "quick", "--out", str(out), "--reuse", "--no-peer",
                       "--no-figures", "-q", "--check", "--only", "wave_ory_a10"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["check"]["passed"] is True and doc["check"]["n_checked"] == 18
    assert {r["estimator"] for r in doc["rows"] if r["status"] == "ok"} == {
        "-", "dz", "slope", "exact"}
    render_rows = [[c.strip() for c in line.strip("|").split("|")]
                   for line in (out / "report.md").read_text().splitlines()
                   if line.startswith("| wave_ory_a10 |") and line.rstrip().endswith("|")]
    reused = [cells for cells in render_rows if cells[-1] == "reused"]
    assert reused and reused[0][5] == "reused"  # render s: not "0.0" for a reused run


def test_a_shipped_tank_case_meets_every_shipped_threshold(tmp_path: Path) -> None:
    """The same check on the droplet ripple in the tank, rendered here (about a minute on 2
    cores): large slopes, steep displacement gradients across the PIV windows and the exact
    estimator's fitted amplitude, so a change of the PIV's sub-pixel fit or its validation
    that moves the tank's numbers fails the default run, not only the quick suite."""
    assert fslab_main(["bench", "--suite", "quick", "--out", str(tmp_path), "--no-peer",
                       "--no-figures", "-q", "--check", "--only", "tank_droplet"]) == 0
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["check"]["passed"] is True and doc["check"]["n_checked"] == 16


def test_the_reports_command_names_the_sections_it_adds() -> None:
    import argparse

    from fslab.cli import bench as bench_cli

    parser = bench_cli._configure(argparse.ArgumentParser())
    args = parser.parse_args(["--suite", "thesis", "--out", "out/t", "--jobs", "2", "--check",
                              "--scaling", "benchmarks/results/scaling"])
    assert bench_cli._command(args) == ("fslab bench --suite thesis --out out/t --check --jobs 2 "
                                        "--scaling benchmarks/results/scaling")
    args = parser.parse_args(["--suite", "quick", "--budgets", "b", "--no-peer"])
    assert bench_cli._command(args).endswith("--no-peer --budgets b")
