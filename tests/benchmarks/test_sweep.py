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
    wave_gain,
    write_table,
)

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


def _dying_case(spec: CaseSpec, runs_dir: str, **kwargs: Any) -> list[dict[str, Any]]:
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


def test_table_round_trip(tmp_path: Path) -> None:
    rows = [{"case": "a", "method": "fsss", "estimator": "-", "status": "ok", "error": "",
             "alpha": 5, "win": [16, 16], "rms_error_mm": 0.01, "run_dir": "/x"},
            {"case": "b", "method": "fsss", "estimator": "-", "status": "failed",
             "error": "boom, with a comma", "alpha": 10, "traceback": "tb"}]
    (path,) = write_table(rows, tmp_path)
    back = read_table(path)
    assert [r["case"] for r in back] == ["a", "b"]
    assert back[0]["win"] == [16, 16] and back[0]["alpha"] == 5
    assert back[1]["rms_error_mm"] is None and back[1]["error"] == "boom, with a comma"
    assert "traceback" not in back[0]
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["case", "method", "estimator", "status", "error", "alpha", "win",
                      "rms_error_mm", "run_dir"]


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
    with pytest.raises(ValueError, match="already exists"):
        export_sweep_dataset(tiny_sweep["out"], tmp_path / "ds", progress=False)
