"""Sweeps: spec validation, case expansion, the wave gain, and a tiny sweep on a LocalCluster.

The tiny sweep (4 FS-SS cases at 96 px, 2 worker processes) checks the table, that
an injected failing case (a PIV window larger than the image) and a case whose
worker dies are recorded while the others finish, and that a second run resumes
without recomputing anything.
"""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.benchmarks.cases import CaseSpec, run_case
from fslab.benchmarks.sweep import (
    expand_cases,
    load_spec,
    read_table,
    run_sweep,
    spec_from_dict,
    write_table,
)
from fslab.reconstruct.metrics import wave_gain
from fslab.rundir import BenchRow

SMALL_96 = [
    "cameras.resolution_px=96", "cameras.pixel_pitch_um=28.5714", "pattern.size_mm=[40, 40]",
    "pattern.dot_diameter_mm=0.8", "stack.footprint_mm=[40, 40]", "render.spp=2",
    "interface.wavelength_mm=10", "interface.mean_height_mm=3",
]

TINY = f"""
[sweep]
name = "tiny"
scene = "plexiglas_wave_orx"
methods = ["fsss"]
overrides = {json.dumps(SMALL_96)}
[sweep.fsss]
window_px = [16, 16]
[[axis]]
name = "k"
values = [0, 1, 2, 3]
# k = 3: a 200 px window on a 96 px image -> the reconstruction fails (injected failure)
set = ["interface.amplitude_mm={{0.1 + 0.05 * k}}", "fsss.window_px=[{{16 + 184 * (k // 3)}}, 16]"]
"""


def _dying_case(spec: CaseSpec, runs_dir: str, **kwargs: Any) -> list[BenchRow]:
    """run_case, except that case k = 2 kills its worker process."""
    if spec.params.get("k") == 2:
        os._exit(3)
    return run_case(spec, runs_dir, **kwargs)


def _spec(tmp: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- spec


def test_grid_expands_templates_constants_and_method_parameters() -> None:
    spec = spec_from_dict({
        "sweep": {"name": "g", "scene": "plexiglas_wave_orx", "methods": ["stereo"],
                  "constants": {"wavelength_mm": 6.0},
                  "overrides": ["interface.wavelength_mm={wavelength_mm}"]},
        "axis": [
            {"name": "alpha_deg", "values": [5, 10],
             "set": ["cameras.stereo_angles_deg=[-{alpha_deg}, {v}]"]},
            {"name": "q", "linspace": [0.1, 0.3, 3],
             "set": ["interface.mean_height_mm={q * wavelength_mm}"]},
            {"field": "stereo.window_px", "values": [[16, 16]]},
        ],
    })
    cases = expand_cases(spec)
    assert len(cases) == spec.n_planned == 6
    last = cases[-1]
    assert "cameras.stereo_angles_deg=[-10, 10]" in last.overrides
    assert "interface.mean_height_mm=1.8" in last.overrides
    assert "interface.wavelength_mm=6" in last.overrides
    assert last.stereo == {"window_px": (16, 16)}
    assert last.params["q"] == pytest.approx(0.3)
    assert last.params["interface.mean_height_mm"] == pytest.approx(1.8)
    assert "stereo_window_px" not in last.params  # field shorthand: the field column only
    assert last.params["stereo.window_px"] == [16, 16]
    assert len({c.name for c in cases}) == 6
    assert [c.name for c in expand_cases(spec)] == [c.name for c in cases]  # stable names


def test_the_engine_is_a_sweep_axis() -> None:
    spec = spec_from_dict({
        "sweep": {"name": "e", "scene": "plexiglas_wave_orx", "methods": ["fsss"],
                  "fsss": {"fcd": {"filter_radius": 0.4}}},
        "axis": [{"field": "fsss.engine", "values": ["piv", "fcd", "flow"]}],
    })
    cases = expand_cases(spec)
    assert [c.fsss["engine"] for c in cases] == ["piv", "fcd", "flow"]
    assert [c.params["fsss.engine"] for c in cases] == ["piv", "fcd", "flow"]
    from fslab.reconstruct.fcd import FCDSettings
    from fslab.reconstruct.fsss_run import FSSSRunSettings

    assert FSSSRunSettings(**cases[1].fsss).fcd == FCDSettings(filter_radius=0.4)
    with pytest.raises(ValueError, match=r"fsss.engine"):
        expand_cases(spec_from_dict({
            "sweep": {"name": "e", "scene": "plexiglas_wave_orx", "methods": ["fsss"]},
            "axis": [{"field": "fsss.engine", "values": ["lucas-kanade"]}]}))


def test_random_sampling_is_seeded_and_in_range() -> None:
    def make(seed: int) -> list[CaseSpec]:
        return expand_cases(spec_from_dict({
            "sweep": {"name": "r", "scene": "plexiglas_wave_orx", "sampling": "random",
                      "n_cases": 5, "seed": seed},
            "axis": [{"field": "interface.amplitude_mm", "range": [0.1, 0.4], "log": True},
                     {"field": "interface.orientation_deg", "values": [0, 45, 90]}],
        }))

    a, b, c = make(1), make(1), make(2)
    assert [x.name for x in a] == [x.name for x in b]
    assert [x.name for x in a] != [x.name for x in c]
    amps = [x.params["interface.amplitude_mm"] for x in a]
    assert all(0.1 <= v <= 0.4 for v in amps)
    assert {x.params["interface.orientation_deg"] for x in a + c} <= {0, 45, 90}


def test_one_at_a_time_varies_each_axis_from_the_baseline() -> None:
    spec = spec_from_dict({
        "sweep": {"name": "oat", "scene": "flat_plexiglas_20mm", "sampling": "one_at_a_time",
                  "methods": ["stereo"]},
        "axis": [
            {"field": "imperfections.target_plane_error_mm", "values": [-0.1, 0.0, 0.1],
             "baseline": 0.0},
            {"field": "stereo.index_error", "values": [-0.01, 0.01], "baseline": 0.0},
        ],
    })
    cases = expand_cases(spec)
    assert len(cases) == spec.n_planned == 5  # the baseline, 2 plate errors, 2 index errors
    got = [(c.params["imperfections.target_plane_error_mm"], c.params["stereo.index_error"])
           for c in cases]
    assert got == [(0.0, 0.0), (-0.1, 0.0), (0.1, 0.0), (0.0, -0.01), (0.0, 0.01)]
    assert cases[1].overrides == ("imperfections.target_plane_error_mm=-0.1",)
    assert cases[3].stereo == {"index_error": -0.01}
    with pytest.raises(ValueError, match="needs baseline = the value it keeps"):
        spec_from_dict({"sweep": {"name": "oat", "scene": "flat_plexiglas_20mm",
                                  "sampling": "one_at_a_time"},
                        "axis": [{"field": "imperfections.target_tilt_deg", "values": [1.0]}]})


BAD_SPECS = [
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx", "colour": 1}}, "sweep.colour"),
    ({"sweep": {"name": "b", "scene": "nope"}}, "not found"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx"},
      "axis": [{"name": "a", "values": [1], "set": ["lens.f=1"]}]}, "unknown section 'lens'"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx"},
      "axis": [{"name": "a", "range": [0, 1], "set": ["interface.amplitude_mm={v}"]}]},
     "needs sampling='random'"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx"},
      "axis": [{"name": "a", "values": [1], "set": ["interface.amplitude_mm={b * 2}"]}]},
     "unknown name 'b'"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx"},
      "axis": [{"field": "interface.amplitude_mm", "values": [-1.0]}]}, "amplitude_mm"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx", "methods": ["fsss"]},
      "axis": [{"field": "fsss.window", "values": [16]}]}, "fsss.window: unknown parameter"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx", "sampling": "random"}},
     "n_cases"),
    ({"sweep": {"name": "b", "scene": "plexiglas_wave_orx"},
      "axis": [{"name": "method", "values": [1], "set": ["interface.amplitude_mm={v}"]}]},
     "axis.name='method'"),
]


@pytest.mark.parametrize(("data", "needle"), BAD_SPECS)
def test_bad_spec_is_one_line_value_error(data: dict[str, Any], needle: str) -> None:
    with pytest.raises(ValueError) as info:
        expand_cases(spec_from_dict(data, source="bad.toml"))
    msg = str(info.value)
    assert needle in msg
    assert "\n" not in msg
    assert msg.startswith("bad.toml")


def test_cli_bad_spec_exits_2_with_one_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main as fslab_main

    def main(argv: list[str]) -> int:
        return fslab_main(["sweep", *argv])

    path = _spec(tmp_path, '[sweep]\nname = "x"\nscene = "plexiglas_wave_orx"\n'
                           '[[axis]]\nfield = "interface.amplitude_mm"\nvalues = [-1]\n')
    assert main([str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab sweep: error:") and "amplitude_mm" in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()
    assert main([str(tmp_path / "missing.toml")]) == 2


@pytest.mark.parametrize("template, needle", [
    ("{9**9**9**9}", "too large"),
    ("{2**300}", "too large"),
    ("{'a' * 10**6}", "too long"),
    ("{1e308 * 10}", "not finite"),
])
def test_template_evaluator_is_bounded(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                       template: str, needle: str) -> None:
    """A huge expression is refused before it is computed: exit 2 and one line, no hang."""
    from fslab.cli import main as fslab_main

    path = _spec(tmp_path, '[sweep]\nname = "x"\nscene = "plexiglas_wave_orx"\n'
                           '[[axis]]\nname = "k"\nvalues = [1]\n'
                           f'set = ["interface.amplitude_mm={template}"]\n')
    assert fslab_main(["sweep", str(path), "--dry-run", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab sweep: error:") and needle in err
    assert len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:99999", "127.0.0.1:8786",
                                     "tcp://:8786", "tcp://host:port", "http://h:80"])
def test_bad_scheduler_address_is_refused_before_connecting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str) -> None:
    from fslab.cli import main as fslab_main

    path = _spec(tmp_path, '[sweep]\nname = "x"\nscene = "plexiglas_wave_orx"\n'
                           '[[axis]]\nfield = "interface.amplitude_mm"\nvalues = [0.1]\n')
    out = tmp_path / "out"
    assert fslab_main(["sweep", str(path), "--scheduler", address, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"fslab sweep: error: --scheduler {address!r}:")
    assert len(err.splitlines()) == 1
    assert not out.exists()


def _flaky_case(spec: CaseSpec, runs_dir: str, **kwargs: Any) -> list[BenchRow]:
    """Kills its worker the first time it runs, succeeds the second time (no rendering)."""
    marker = Path(runs_dir) / f"{spec.name}.tried"
    if spec.params.get("k") == 1 and not marker.exists():
        marker.write_text("died here once")
        os._exit(3)
    return [BenchRow(case=spec.name, scene=spec.scene, method="fsss", estimator="-",
                     params=spec.params)]


def test_a_case_run_again_after_its_worker_died_is_recorded(tmp_path: Path) -> None:
    spec = load_spec(_spec(tmp_path, '[sweep]\nname = "flaky"\nscene = "plexiglas_wave_orx"\n'
                                     'methods = ["fsss"]\n[[axis]]\nname = "k"\n'
                                     'values = [0, 1]\nset = ["interface.amplitude_mm='
                                     '{0.1 + 0.1 * k}"]\n'))
    out = tmp_path / "out"
    summary = run_sweep(spec, out, workers=2, allowed_failures=1, progress=False,
                        case_fn=_flaky_case)
    assert (summary.n_ok, summary.n_failed, summary.retried) == (2, 0, 1)
    assert summary.workers >= 2 and 1 <= summary.workers_used <= summary.workers
    records = {json.loads(p.read_text())["params"]["k"]: json.loads(p.read_text())
               for p in (out / "cases").glob("*.json")}
    assert (records[0]["attempts"], records[0]["worker_deaths"]) == (1, 0)
    assert (records[1]["attempts"], records[1]["worker_deaths"]) == (2, 1)
    assert {r["k"]: r["attempts"] for r in read_table(out)} == {0: 1, 1: 2}
    sweep_json = json.loads((out / "sweep.json").read_text())
    assert sweep_json["retried"] == 1 and sweep_json["workers_used"] == summary.workers_used


# --------------------------------------------------------------------------- gain, table


@pytest.mark.parametrize("orientation", [0.0, 30.0, 90.0])
def test_wave_gain_recovers_a_known_complex_gain(orientation: float,
                                                 rng: np.random.Generator) -> None:
    x = np.linspace(-10, 10, 41)
    y = np.linspace(-8, 8, 33)
    xx, yy = np.meshgrid(x, y)
    th = math.radians(orientation)
    phase = 2 * math.pi / 6.0 * (xx * math.cos(th) + yy * math.sin(th))
    true = 3.0 + 0.2 * np.cos(phase)
    g = -2.5 + 0.4j  # rec = Re(g A e^{i phase})
    rec = 3.1 + 0.01 * xx + 0.2 * (g.real * np.cos(phase) - g.imag * np.sin(phase))
    rec = rec + rng.normal(0, 1e-3, rec.shape)
    rec[:3] = np.nan
    got = wave_gain(x, y, rec, true, 6.0, orientation)
    assert got is not None
    assert abs(got - g) < 0.01
    assert wave_gain(x, y, np.full_like(rec, np.nan), true, 6.0, orientation) is None


TABLE_ROWS = [{"case": "a", "method": "fsss", "estimator": "-", "status": "ok", "error": "",
               "alpha": 5, "win": [16, 16], "rms_error_mm": 0.01, "run_dir": "/x"},
              {"case": "b", "method": "fsss", "estimator": "-", "status": "failed",
               "error": "boom, with a comma", "alpha": 10, "traceback": "tb"}]
TABLE_HEADER = ["case", "method", "estimator", "status", "error", "alpha", "win",
                "rms_error_mm", "run_dir"]


def _parquet() -> Any:
    """``pyarrow.parquet``, or None: write_table adds results.parquet only when it imports."""
    try:
        import pyarrow.parquet as pq  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        return None
    return pq


def test_table_round_trip(tmp_path: Path) -> None:
    pq = _parquet()
    written = write_table(TABLE_ROWS, tmp_path)
    path = tmp_path / "results.csv"
    assert written == [path] + ([tmp_path / "results.parquet"] if pq is not None else [])
    back = read_table(path)
    assert [r["case"] for r in back] == ["a", "b"]
    assert back[0]["win"] == [16, 16] and back[0]["alpha"] == 5
    assert back[1]["rms_error_mm"] is None and back[1]["error"] == "boom, with a comma"
    assert "traceback" not in back[0]
    header = path.read_text().splitlines()[0].split(",")
    assert header == TABLE_HEADER
    if pq is None:
        return
    table = pq.read_table(written[1])
    assert table.column_names == TABLE_HEADER
    assert table.to_pylist() == [
        {**{k: r.get(k) for k in TABLE_HEADER}, "win": None if "win" not in r else "[16, 16]"}
        for r in TABLE_ROWS]


def test_table_columns_do_not_depend_on_the_first_row(tmp_path: Path) -> None:
    pq = _parquet()
    written = write_table(TABLE_ROWS[::-1], tmp_path)  # the failed row, without metrics, first
    header = written[0].read_text().splitlines()[0].split(",")
    assert sorted(header) == sorted(TABLE_HEADER)
    assert [r["rms_error_mm"] for r in read_table(written[0])] == [None, 0.01]
    if pq is not None:
        table = pq.read_table(written[1])
        assert table.column_names == header
        assert table.column("rms_error_mm").to_pylist() == [None, 0.01]


def test_table_files_have_the_same_mode(tmp_path: Path) -> None:
    written = write_table(TABLE_ROWS, tmp_path)
    assert len(written) == (1 if _parquet() is None else 2)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in written}
    assert set(modes.values()) == {0o644}, modes


# --------------------------------------------------------------------------- tiny sweep


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("sweep")
    spec = load_spec(_spec(tmp, TINY))
    out = tmp / "out"
    # one worker per case: Dask may hand a worker a second task while it runs the first,
    # and the dying case would take that innocent one down with it (seen in CI-like runs)
    first = run_sweep(spec, out, workers=4, allowed_failures=0, progress=False,
                      case_fn=_dying_case)
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    second = run_sweep(spec, out, workers=2, allowed_failures=0, progress=False,
                       case_fn=_dying_case)
    return {"spec": spec, "out": out, "first": first, "second": second, "mtimes": mtimes}


def test_tiny_sweep_table_failures_and_worker_death(tiny_sweep: dict[str, Any]) -> None:
    first, out = tiny_sweep["first"], tiny_sweep["out"]
    assert (first.n_cases, first.n_run, first.n_skipped) == (4, 4, 0)
    assert (first.n_ok, first.n_failed) == (2, 2)
    assert first.workers == 4 and first.seconds_per_case > 0
    rows = {r["k"]: r for r in read_table(out / "results.csv")}
    assert sorted(rows) == [0, 1, 2, 3]
    for k in (0, 1):  # finished, scored, with parameters and metrics as columns
        r = rows[k]
        assert r["status"] == "ok" and r["method"] == "fsss"
        assert r["interface.amplitude_mm"] == pytest.approx(0.1 + 0.05 * k)
        assert r["amplitude_true_mm"] == pytest.approx(0.1 + 0.05 * k, rel=0.02)
        assert 0.7 < r["amplitude_ratio"] < 1.2
        assert r["rms_error_mm"] < 0.05
        assert Path(r["run_dir"], "manifest.json").is_file()
    assert rows[2]["status"] == "failed" and "KilledWorker" in rows[2]["error"]
    assert rows[2]["failure"] == "worker"
    assert rows[3]["status"] == "failed" and "larger than the image" in rows[3]["error"]
    assert rows[3]["failure"] == "case"
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["remaining"] == 0


def test_tiny_sweep_resume_recomputes_nothing(tiny_sweep: dict[str, Any]) -> None:
    second, out = tiny_sweep["second"], tiny_sweep["out"]
    assert (second.n_skipped, second.n_run) == (4, 0)
    now = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    assert now == tiny_sweep["mtimes"]
    assert len(read_table(out)) == 4


def test_retry_failed_reruns_only_failed_cases(tiny_sweep: dict[str, Any],
                                               tmp_path: Path) -> None:
    import shutil

    out = tmp_path / "out"
    shutil.copytree(tiny_sweep["out"] / "cases", out / "cases")
    before = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    again = run_sweep(tiny_sweep["spec"], out, workers=1, progress=False, retry_failed=True,
                      runs_dir=tiny_sweep["out"] / "runs")
    assert (again.n_skipped, again.n_run) == (2, 2)
    assert (again.n_ok, again.n_failed) == (3, 1)  # the worker-death case now finishes
    after = {p.name: p.stat().st_mtime_ns for p in (out / "cases").glob("*.json")}
    assert sum(after[n] != before[n] for n in before) == 2


def test_dataset_export_and_loader(tiny_sweep: dict[str, Any], tmp_path: Path) -> None:
    from fslab.benchmarks.dataset import export_sweep_dataset, load_dataset

    info = export_sweep_dataset(tiny_sweep["out"], tmp_path / "ds", progress=False)
    assert info.n_samples == 3  # k = 2 never rendered (its worker died)
    assert info.bytes_total > info.bytes_per_sample * 3 > 0
    ds = load_dataset(tmp_path / "ds")
    assert len(ds) == 3
    assert sorted(i for name in ("train", "val", "test") for i in ds.split(name)) == [0, 1, 2]
    s = ds[0]
    assert s.params["k"] == 0 and s.id == "s000000"
    assert s.images["vertical"]["measurement"].shape == (96, 96)
    assert s.images["vertical"]["measurement"].dtype == np.float32
    assert s.truth["vertical"]["disp_px"].shape == (96, 96, 2)
    assert s.truth["vertical"]["valid"].dtype == bool
    assert s.height_mm.shape == (s.y_mm.size, s.x_mm.size)
    assert np.nanmax(s.height_mm) == pytest.approx(3.1, abs=1e-3)
    assert s.cameras["vertical"]["K"].shape == (3, 3)
    assert "samples/<id>.npz" in (tmp_path / "ds" / "README.md").read_text()
    with pytest.raises(ValueError, match="holds a data set already"):
        export_sweep_dataset(tiny_sweep["out"], tmp_path / "ds", progress=False)
    again = export_sweep_dataset(tiny_sweep["out"], tmp_path / "ds", progress=False,
                                 overwrite=True)
    assert again.n_samples == 3
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    for overwrite in (False, True):  # a user's folder is never replaced
        with pytest.raises(ValueError, match="is not an fslab data set"):
            export_sweep_dataset(tiny_sweep["out"], mine, progress=False, overwrite=overwrite)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "mine"]


def test_cli_export_dataset_into_a_user_folder_is_refused_before_the_sweep(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main as fslab_main

    path = _spec(tmp_path, '[sweep]\nname = "x"\nscene = "plexiglas_wave_orx"\n'
                           '[[axis]]\nfield = "interface.amplitude_mm"\nvalues = [0.1]\n')
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    out = tmp_path / "out"
    assert fslab_main(["sweep", str(path), "--out", str(out), "--export-dataset",
                       str(mine), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab sweep: error: data set folder") and len(err.splitlines()) == 1
    assert "overwrite" not in err and "not an fslab data set" in err
    assert not out.exists() and [p.name for p in mine.iterdir()] == ["notes.txt"]
