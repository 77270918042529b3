"""The typed records of result.json, manifest.json and results.json: one reader, one writer,
the same bytes as before, old files still readable."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pytest

from fslab.rundir import (
    BenchRow,
    CaseCost,
    CaseStats,
    Diagnostics,
    Metrics,
    ReconResult,
    RenderStats,
    ResultSettings,
    RowScores,
    RunTimings,
    read_result,
    write_result,
)
from fslab.rundir.benchrows import SCORE_COLUMNS
from fslab.rundir.jsonio import jsonable

REPO = Path(__file__).resolve().parents[2]
COMMITTED = [REPO / "benchmarks" / "results" / s / "results.json"
             for s in ("quick_256", "thesis_2048")]

_PASSES = {"passes": [{"window_px": [32, 32], "step_px": [16, 16]},
                      {"window_px": [16, 16], "step_px": [8, 8]}],
           "refinement_passes": 2, "max_refine": 4, "rms_change_px": [0.05, 0.004],
           "converged": True, "text": "PIV passes 32x32 px (step 16), 16x16 (step 8)"}


def _fsss_settings() -> dict[str, Any]:
    """What FS-SS writes as ``settings``: its settings class, then what it resolved."""
    from fslab.reconstruct.fsss_run import FSSSRunSettings
    from fslab.sections import PIVValidation

    return {**asdict(FSSSRunSettings()), "window_px": [16, 16],
            "validation": asdict(PIVValidation()), "calibration": "pinhole",
            "piv_passes": {"vertical": _PASSES}}


def _stereo_settings() -> dict[str, Any]:
    from fslab.reconstruct.stereo_run import StereoRunSettings
    from fslab.sections import PIVValidation

    return {**asdict(StereoRunSettings()), "window_px": None, "initial_window_px": None,
            "validation": asdict(PIVValidation()), "piv_passes": None}


def _fsss_diagnostics() -> dict[str, Any]:
    return {"h_p_mm": 20.0, "h_star_mm": 11.5, "camera_distance_mm": 1000.0,
            "n_iterations": 3, "converged": True, "grid_plane": "interface",
            "n_outside_field": 0, "level": {"level": "periodic", "offset_mm": 0.01,
                                            "explained_share": 0.999},
            "camera_motion": {}, "engine": {"valid_pct": 99.5, "masked": {"mask": 3},
                                            "warnings": [], "engine": "piv"}}


def _stereo_diagnostics() -> dict[str, Any]:
    return {"disparity_rms_px": 0.02, "mean_dz_mm": 19.9, "level_constraint": "flat_reference",
            "level_flat_mm": 10.0, "level_offset_mm": {"dz": 0.001, "exact": None},
            "exact_iterations": 4, "exact_converged": True, "exact_index": 1.4901,
            "exact_index_sigma": 0.0004, "exact_knots": [9, 9], "exact_sigma_median_mm": None,
            "camera_motion": {"left": {"source": "mean", "u_px": 0.1, "v_px": 0.0}},
            "engine": {"left": {"valid_pct": 98.0, "masked": {}, "warnings": [], "engine": "fcd",
                                "filter_radius": 0.5}},
            "grid_plane": "interface", "frame": 2, "time_s": 0.02}


def _metrics() -> dict[str, Any]:
    fit = {"mean_mm": 20.0, "amplitude_mm": 0.5, "wavelength_mm": 20.0, "phase_rad": 0.1,
           "rms_residual_mm": 0.001, "n_points": 40}
    profile = {"name": "meanY0", "axis": "x", "true_fit": fit, "rec_fit": fit,
               "correlation": 0.999, "amplitude_true_mm": 0.5, "amplitude_rec_mm": 0.49,
               "amplitude_error_mm": -0.01, "amplitude_error_rel_pct": -2.0,
               "wavelength_true_mm": 20.0, "wavelength_rec_mm": 20.1,
               "wavelength_error_mm": 0.1, "wavelength_error_rel_pct": 0.5,
               "mean_true_mm": 20.0, "mean_rec_mm": 20.01, "mean_error_mm": 0.01}
    return {"wave": "cosine", "n_valid": 400, "n_nan_rec": 2, "rms_error_mm": 0.01,
            "max_abs_error_mm": 0.04, "mean_height_true_mm": 20.0, "mean_height_rec_mm": 20.01,
            "mean_height_error_mm": 0.01, "mean_height_error_rel_pct": 0.05,
            "correlation": 0.999, "correlation_sign": 1, "shape_rms_mm": 0.008,
            "level_error_mm": 0.006, "level_error_rel_pct": 0.03, "amplitude_true_mm": 0.5,
            "amplitude_rec_mm": 0.49, "amplitude_error_mm": -0.01,
            "amplitude_error_rel_pct": -2.0, "wavelength_true_mm": 20.0,
            "wavelength_rec_mm": 20.1, "wavelength_error_mm": 0.1,
            "wavelength_error_rel_pct": 0.5, "main_profile": "meanY0",
            "profiles": [profile, {**profile, "name": "Y0"}], "circular_true": None,
            "circular_rec": None, "plane_true": None, "plane_rec": None}


def _result_json(method: str) -> dict[str, Any]:
    """A result.json as the writer made it before the records (the same keys, in order)."""
    settings, diagnostics = ((_fsss_settings(), _fsss_diagnostics()) if method == "fsss"
                             else (_stereo_settings(), _stereo_diagnostics()))
    piv = {"n_vectors": 100, "rms_px": 0.01, "rms_u_px": 0.007, "rms_v_px": 0.007,
           "bias_u_px": 0.001, "bias_v_px": None, "max_abs_px": 0.05}
    return jsonable({
        "format_version": 2, "method": method, "scene": "plexiglas_wave_ory", "run": "runs/a",
        "settings": settings, "has_truth": True,
        "estimators": {"fsss": {"status": "ok", "error": "", "n_valid": 400,
                                "metrics": _metrics()},
                       "slope": {"status": "failed", "error": "too few", "n_valid": 3,
                                 "metrics": {}}},
        "piv": {"vertical": piv}, "piv_interior": {"vertical": piv},
        "calibration": {"vertical": {"model": "pinhole", "residual_rms_px": 0.1,
                                     "residual_max_px": 0.3}},
        "seconds": {"calibration": 0.5, "total": 3.0}, "warnings": ["dots are 1.0 px"],
        "diagnostics": diagnostics,
    })


@pytest.mark.parametrize("method", ["fsss", "stereo"])
def test_a_result_is_written_with_the_same_bytes(tmp_path: Path, method: str) -> None:
    """The writer's mappings, read into the records and written, give the file the writer
    wrote before the records: the same text, key for key and in order."""
    before = json.dumps(_result_json(method), indent=2) + "\n"
    (tmp_path / "result.json").write_text(before)
    res = read_result(tmp_path)
    write_result(tmp_path, res)
    assert (tmp_path / "result.json").read_text() == before
    assert res.estimators["slope"].metrics is None and res.estimators["slope"].value(
        "rms_error_mm") is None


def test_result_records_are_read_as_attributes() -> None:
    fsss = ReconResult.from_dict(_result_json("fsss"))
    s = fsss.settings
    assert s.engine == "piv" and s.camera == "vertical" and s.first_camera == "vertical"
    assert s.window_px == (16, 16) and s.calibration == "pinhole"
    assert s.validation == _fsss_settings()["validation"]
    passes = (s.piv_passes or {})["vertical"]
    assert [p.window_px for p in passes.passes] == [(32, 32), (16, 16)]
    assert passes.refinement_passes == 2 and passes.converged and passes.text.startswith("PIV")
    d = fsss.diagnostics
    assert d.level is not None and d.level["level"] == "periodic" and d.h_star_mm == 11.5
    assert d.grid_plane == "interface" and d.engine["valid_pct"] == 99.5
    assert d.other["n_iterations"] == 3  # untyped: kept as written
    m = fsss.estimators["fsss"].metrics
    assert m is not None and m.profiles[1].name == "Y0" and m.profiles[0].true_fit.n_points == 40
    assert m.value("amplitude_error_rel_pct") == -2.0
    assert math.isnan(fsss.piv["vertical"].bias_v_px)
    stereo = ReconResult.from_dict(_result_json("stereo"))
    assert stereo.settings.cameras == ("left", "right") and stereo.settings.window_px is None
    assert stereo.settings.first_camera == "left" and stereo.settings.piv_passes is None
    d = stereo.diagnostics
    assert d.level_constraint == "flat_reference" and d.level_flat_mm == 10.0
    assert d.level_offset_mm == {"dz": 0.001, "exact": None}
    assert (d.exact_index, d.exact_index_sigma, d.exact_converged) == (1.4901, 0.0004, True)
    assert d.camera_motion["left"]["source"] == "mean" and (d.frame, d.time_s) == (2, 0.02)


def test_an_old_result_gets_the_documented_defaults(tmp_path: Path) -> None:
    """A result.json written before the engines, the level split and the diagnostics that
    are typed now: each missing field is its default, and nothing is added on writing."""
    old = _result_json("fsss")
    for key in ("engine", "piv_passes", "calibration"):
        del old["settings"][key]
    old["settings"]["retired_option"] = 3  # a key no record types: kept
    for key in ("shape_rms_mm", "level_error_mm", "level_error_rel_pct"):
        del old["estimators"]["fsss"]["metrics"][key]
    old["diagnostics"] = {"h_p_mm": 20.0}
    (tmp_path / "result.json").write_text(json.dumps(old, indent=2) + "\n")
    res = read_result(tmp_path)
    assert res.settings.engine == "piv" and res.settings.piv_passes is None
    assert res.settings.other["retired_option"] == 3
    est = res.estimators["fsss"]
    assert est.value("shape_rms_mm") is None and est.metrics is not None
    assert math.isnan(est.metrics.level_error_mm)
    assert res.diagnostics.level is None and res.diagnostics.engine == {}
    again = res.to_dict()
    assert "engine" not in again["settings"] and again["diagnostics"] == {"h_p_mm": 20.0}
    assert again["settings"]["retired_option"] == 3
    assert "shape_rms_mm" in again["estimators"]["fsss"]["metrics"]  # written: null
    assert again["estimators"]["fsss"]["metrics"]["shape_rms_mm"] is None


@pytest.mark.parametrize(("part", "value", "match"), [
    ("settings", "fast", r"^settings: expected a JSON object, got str$"),
    ("diagnostics", [1], r"^diagnostics: expected a JSON object, got list$"),
])
def test_a_malformed_record_is_one_line_naming_the_file(tmp_path: Path, part: str,
                                                        value: object, match: str) -> None:
    bad = _result_json("fsss")
    bad[part] = value
    (tmp_path / "result.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=match.replace("^", "^.*result.json: ")) as info:
        read_result(tmp_path)
    assert "\n" not in str(info.value)
    bad = _result_json("fsss")
    del bad["estimators"]["fsss"]["metrics"]["rms_error_mm"]  # no default: refused
    (tmp_path / "result.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match=r"result.json: metrics: missing 'rms_error_mm'$"):
        read_result(tmp_path)


def test_metrics_value_names_only_scalar_scores() -> None:
    m = Metrics.from_json(_metrics())
    assert m.value("correlation_sign") == 1.0 and m.value("amplitude_error_rel_pct") == -2.0
    with pytest.raises(ValueError, match=r"^metric 'profiles' is not a scalar score: allowed "):
        m.value("profiles")


def _render_timings() -> dict[str, Any]:
    """``timings`` as the render fills them, in its order."""
    return {"images": {"vertical/reference": {"seconds": 2.0, "cached": False,
                                              "cache_key": "ab12", "camera_rays": 65536,
                                              "rays_per_s": 32768.0},
                       "vertical/measurement": {"seconds": 0.01, "cached": True}},
            "rasters": {"pattern": {"seconds": 0.3, "cached": False}},
            "mesh_cosine_s": 0.2, "truth_vertical_s": 1.5,
            "flat_traces": {"vertical": {"seconds": 0.4, "cached": True}},
            "export_scene_s": 0.7, "truth_left_s": 1.0, "gpu_s": 9.0, "total_s": 7.0}


def test_run_timings_round_trip_in_order() -> None:
    data = _render_timings()
    t = RunTimings.from_json(json.loads(json.dumps(data)))
    assert json.dumps(t.to_json()) == json.dumps(data)  # keys, values and order
    assert t.total_s == 7.0 and t.export_scene_s == 0.7 and t.other == {"gpu_s": 9.0}
    assert t.truth_s == {"vertical": 1.5, "left": 1.0} and t.mesh_s == {"cosine": 0.2}
    image = t.images["vertical/reference"]
    assert (image.seconds, image.cached, image.camera_rays, image.cache_key) == (
        2.0, False, 65536, "ab12")
    assert t.images["vertical/measurement"].camera_rays is None
    assert t.rasters["pattern"].seconds == 0.3 and t.flat_traces["vertical"].cached
    old = RunTimings.from_json({"total_s": 4.0})  # a run rendered before the image cache
    assert old.images == {} and old.rasters == {} and old.to_json() == {"total_s": 4.0}
    built = RunTimings(total_s=1.5, truth_s={"left": 0.5})
    assert built.to_json() == {"total_s": 1.5, "truth_left_s": 0.5}
    with pytest.raises(ValueError, match=r"^timings: expected a JSON object, got list$"):
        RunTimings.from_json([])


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: p.parent.name)
def test_the_committed_results_read_back_field_by_field(path: Path) -> None:
    """Every row of a committed ``results.json`` comes back through :class:`BenchRow` with
    the same keys, values and order; its scores are the row's columns."""
    doc = json.loads(path.read_text())
    assert doc["rows"]
    for raw in doc["rows"]:
        row = BenchRow.from_json(raw)
        assert json.dumps(row.to_json()) == json.dumps(raw)
        assert row.case == raw["case"] and row.method_key.startswith(raw["method"])
        if row.ok:
            assert row.scores is not None and row.cost is not None
            assert row.value("rms_error_mm") == raw["rms_error_mm"]
            assert row.scores.n_valid == raw["n_valid"]
            assert set(row.params) == {k for k in raw if k not in (
                *SCORE_COLUMNS, "case", "scene", "method", "estimator", "status", "error",
                "render_s", "recon_s", "piv_rms_px", "run_dir", "case_wall_s",
                "peak_rss_mb")}


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: p.parent.name)
def test_the_committed_case_stats_read_back_field_by_field(path: Path) -> None:
    for case in json.loads(path.read_text())["cases"]:
        stats = CaseStats.from_json(case["stats"])
        assert json.dumps(stats.to_json()) == json.dumps(case["stats"])
        assert stats.wall_s == case["stats"]["wall_s"] and stats.render.images == case[
            "stats"]["render"]["images"]
        assert stats.reused is case["stats"]["reused"]
    lost = CaseStats.from_json({"wall_s": None, "reused": False, "reuse_note": "not asked",
                                "render": {}})  # a case whose worker died
    assert lost.render == RenderStats() and lost.to_json()["render"] == {}


def test_the_quick_suites_csv_is_written_from_the_records_as_committed() -> None:
    """results.csv made from the committed results.json's rows, through the records, is the
    committed results.csv byte for byte."""
    from fslab.benchmarks.report.writers import _write_csv
    from fslab.benchmarks.suite import SuiteResult, get_suite

    folder = REPO / "benchmarks" / "results" / "quick_256"
    doc = json.loads((folder / "results.json").read_text())
    cases = get_suite("quick")
    ran = {c["name"] for c in doc["cases"]}
    result = SuiteResult(suite="quick", resolution_px=None,
                         cases=tuple(c for c in cases if c.name in ran),
                         rows=tuple(BenchRow.from_json(r) for r in doc["rows"]), case_stats={},
                         performance={}, machine={}, started="", wall_s=0.0, out_dir="")
    out = Path(folder / "results.csv").read_text()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        _write_csv(result, Path(tmp) / "results.csv")
        assert (Path(tmp) / "results.csv").read_text() == out


def test_bench_rows_of_each_outcome_round_trip() -> None:
    """An ok row, an estimator that failed, a method that raised, a render that failed:
    each keeps exactly its keys."""
    scores = RowScores(rms_error_mm=0.01, n_valid=40, correlation_sign=1)
    rows = [
        BenchRow("a", "s", "stereo", "dz", params={"kind": "wave", "angle_deg": 10.0},
                 render_s=1.0, recon_s=2.0, piv_rms_px=0.02, run_dir="runs/a", scores=scores,
                 cost=CaseCost(4.0, 300.0)),
        BenchRow("a", "s", "stereo", "slope", status="failed", error="too few", render_s=1.0,
                 recon_s=2.0, run_dir="runs/a", scores=RowScores.from_metrics(None, 3)),
        BenchRow("a", "s", "fsss", "-", status="failed", error="fsss: ValueError: x",
                 render_s=0.0, run_dir="runs/a", traceback="Traceback ...",
                 cost=CaseCost(None, None)),
        BenchRow("b", "s", "fsss", "-", status="failed", error="render: ValueError: y"),
    ]
    for row in rows:
        back = BenchRow.from_json(json.loads(json.dumps(row.to_json())))
        assert back == row
    assert list(rows[3].to_json()) == ["case", "scene", "method", "estimator", "status",
                                       "error"]
    assert list(rows[2].to_json())[-4:] == ["run_dir", "traceback", "case_wall_s",
                                            "peak_rss_mb"]
    assert rows[1].scores is not None and rows[1].value("n_valid") == 3.0
    assert rows[1].value("rms_error_mm") is None and rows[3].value("rms_error_mm") is None
    assert rows[0].value("piv_rms_px") == 0.02 and rows[0].method_key == "stereo/dz"
    assert rows[2].method_key == "fsss"
    with pytest.raises(ValueError, match=r"^metric 'nope' is not a score column: allowed "):
        rows[0].value("nope")
    with pytest.raises(ValueError, match=r"^row: missing 'case'$"):
        BenchRow.from_json({"method": "fsss"})


def test_settings_and_diagnostics_built_in_code_write_only_what_is_set() -> None:
    s = ResultSettings(engine="fcd", camera="vertical", other={"fcd": {"filter_radius": 0.5}})
    assert s.to_json() == {"engine": "fcd", "camera": "vertical", "fcd": {"filter_radius": 0.5}}
    back = ResultSettings.from_json(json.loads(json.dumps(s.to_json())))
    assert back == s
    d = Diagnostics(mean_dz_mm=1.0)
    assert Diagnostics.from_json(d.to_json()) == d and d.to_json()["mean_dz_mm"] == 1.0


def test_a_rows_score_columns_are_the_scalar_scores() -> None:
    """The row's columns are Metrics' scalar scores (all but the count of NaN nodes, which
    the rows never had): a score added to one and not the other fails here."""
    from fslab.rundir.scores import _SCALARS

    assert set(SCORE_COLUMNS) == set(_SCALARS) - {"n_nan_rec"}
    m = Metrics.from_json(_metrics())
    scores = RowScores.from_metrics(m, n_valid=0)
    assert all(scores.value(n) == m.value(n) for n in SCORE_COLUMNS)
    assert list(scores.to_json()) == list(SCORE_COLUMNS)
