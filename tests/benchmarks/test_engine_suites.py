"""The suites and the comparison on every displacement engine: checkerboard twins, the
``--engine`` option, the spatial resolution and the comparison's report."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fslab.benchmarks import engine_comparison as ec
from fslab.benchmarks.suite import case_on_engine, get_suite
from fslab.benchmarks.suite.twins import (
    MIN_PERIOD_PX,
    MIN_SPP,
    checkerboard_period_mm,
    largest_shift_mm,
)
from fslab.cli import main as fslab_main
from fslab.reconstruct.fcd import FCDSettings, fcd
from fslab.reconstruct.truth import roi_mask
from fslab.render.run import render_run
from fslab.render.scene import load_scene, scene_from_dict
from fslab.rundir import load_run

WAVE = {"kind": "cosine", "mean_height_mm": 20.0, "amplitude_mm": 0.5, "wavelength_mm": 20.0}


def test_the_largest_shift_is_the_refraction_at_the_steepest_slope() -> None:
    scene = scene_from_dict({"name": "w", "interface": WAVE,
                             "stack": {"kind": "solid", "index": 1.49}})
    # a vertical ray on the slope A k = 0.157 at the mean height 20 mm turns by
    # theta_i - theta_t and lands 20 tan(theta_i - theta_t) = 1.0303 mm away; the
    # pinhole's rays are up to 0.033 rad off vertical and the 128 px trace samples the
    # slope's peak within 0.4 mm (0.8 % lower there): 1 %
    ti = math.atan(0.5 * 2 * math.pi / 20)
    by_hand = 20 * math.tan(ti - math.asin(math.sin(ti) / 1.49))
    assert largest_shift_mm(scene, ["fsss"]) == pytest.approx(by_hand, rel=0.01)
    twin = checkerboard_period_mm(scene, ["fsss"])
    assert twin.period_mm >= twin.largest_shift_mm / (0.9 * 0.4)
    assert twin.period_mm == pytest.approx(2.9)
    # through the tilted pair the flat layer's own shift changes across the field
    assert largest_shift_mm(scene, ["stereo"]) > largest_shift_mm(scene, ["fsss"])


def test_a_twin_resolves_its_period_and_samples() -> None:
    flat = scene_from_dict({"name": "f", "interface": {"kind": "flat", "height_mm": 1.88},
                            "stack": {"kind": "solid", "index": 1.52},
                            "cameras": {"resolution_px": 256}, "render": {"spp": 4}})
    twin = checkerboard_period_mm(flat, ["stereo"])
    # a thin flat moves the pattern little: the period is the camera's floor
    assert twin.period_mm == pytest.approx(math.ceil(
        10 * MIN_PERIOD_PX * flat.cameras.mm_per_px) / 10)
    assert twin.spp == MIN_SPP and f"render.spp={MIN_SPP}" in twin.overrides


def test_a_case_on_each_engine() -> None:
    case = next(c for c in get_suite("quick") if c.name == "wave_orx_a10")
    fcd_case = case_on_engine(case, "fcd")
    ov = fcd_case.spec.overrides
    assert 'pattern.kind="checkerboard"' in ov
    assert not any(o.startswith("pattern.dot_diameter_mm=") for o in ov)
    assert fcd_case.spec.fsss["engine"] == fcd_case.spec.stereo["engine"] == "fcd"
    period = fcd_case.spec.params["pattern_period_mm"]
    assert f"pattern.period_mm={period:g}" in ov and f"{period:g} mm checkerboard" in \
        fcd_case.title
    scene = load_scene(fcd_case.spec.scene_path(), overrides=ov)
    assert scene.pattern.kind == "checkerboard" and scene.render.spp == MIN_SPP
    flow_case = case_on_engine(case, "flow")
    assert flow_case.spec.overrides == case.spec.overrides
    assert flow_case.spec.fsss["engine"] == "flow" and flow_case.spec.params["engine"] == "flow"
    on_piv = case_on_engine(case, "piv")
    assert on_piv.spec.overrides == case.spec.overrides and on_piv.title == case.title
    assert on_piv.spec.fsss["engine"] == "piv"
    with pytest.raises(ValueError, match=r"--engine 'lk'") as info:
        case_on_engine(case, "lk")
    assert "\n" not in str(info.value)
    assert [c.spec.params["engine"] for c in get_suite("quick", engine="flow")] == \
        ["flow"] * len(get_suite("quick"))


def _fcd_on(scene_overrides: tuple[str, ...], tmp: Path, name: str
            ) -> tuple[dict[str, int], list[str]]:
    case = next(c for c in get_suite("quick") if c.name == "wave_orx_a10")
    scene = load_scene(case.spec.scene_path(), overrides=scene_overrides)
    render_run(scene, tmp / name, cameras=["vertical"], images=["flat_reference",
                                                                "measurement"],
               progress=False)
    run = load_run(tmp / name)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = fcd(run.image("vertical", "flat_reference"), run.image("vertical", "measurement"),
                FCDSettings(), mask=roi_mask(run.truth("vertical")))
    return r.masked, [str(w.message) for w in caught]


def test_fcd_masks_nothing_on_the_twin_and_warns_on_a_shorter_period(tmp_path: Path) -> None:
    """The rendered OrX wave at 256 px: FS-SS's largest shift is 1.03 mm."""
    twin = case_on_engine(next(c for c in get_suite("quick") if c.name == "wave_orx_a10"),
                          "fcd")
    masked, said = _fcd_on(twin.spec.overrides, tmp_path, "twin")
    assert masked["beyond_period"] == 0 and not any("carrier period" in s for s in said)
    # a 2 mm period: the shift is 0.52 of it, beyond FCD's 0.4
    short = tuple(o for o in twin.spec.overrides if not o.startswith("pattern.period_mm="))
    masked, said = _fcd_on((*short, "pattern.period_mm=2.0"), tmp_path, "short")
    assert masked["beyond_period"] > 0 and any("carrier period" in s for s in said)


def test_bench_engine_option_refuses_check_and_lists(capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    assert fslab_main(["bench", "--suite", "quick", "--engine", "fcd", "--check"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--check" in err and "\n" not in err
    assert fslab_main(["bench", "--suite", "quick", "--engine", "fcd", "--list"]) == 0
    out = capsys.readouterr().out
    assert "wave_orx_a10" in out and "checkerboard" in out


# --------------------------------------------------------------------------- the comparison

def test_spatial_resolution_from_a_sweep() -> None:
    lam = [2.0, 4.0, 8.0, 16.0]
    res, bounded = ec.spatial_resolution_mm(lam, [-40, -10, -2, -0.5])
    # -2 % at 8 mm and -10 % at 4 mm: 5 % is 3/8 of the way in log wavelength
    assert bounded and res == pytest.approx(8 * (4 / 8) ** (3 / 8))
    assert ec.spatial_resolution_mm(lam, [-1, -1, -2, -0.5]) == (2.0, False)
    assert ec.spatial_resolution_mm(lam, [-1, -1, -2, -9]) == (None, True)
    # a failure above a resolved wavelength ends the resolved run there
    res, _ = ec.spatial_resolution_mm(lam, [-1, -30, -2, -0.5])
    assert 4.0 < res < 8.0
    assert ec.spatial_resolution_mm(lam, [-1, float("nan"), -2, -0.5])[0] == 8.0


def test_the_sweep_keeps_the_displacement_gradient() -> None:
    items = ec.resolution_cases("quick", ["piv", "fcd"], wavelengths_px=(16, 64, 1000))
    piv = [i for i in items if i.engine == "piv"]
    assert [i.case.spec.params["wavelength_px"] for i in piv] == [16, 64]  # 1000 px: > field
    for i in piv:
        lam = i.wavelength_mm
        assert f"interface.amplitude_mm={ec.SWEEP_A20_MM * (lam / 20) ** 2:.6g}" in \
            i.case.spec.overrides
    periods = [i.case.spec.params["pattern_period_mm"] for i in items if i.engine == "fcd"]
    assert periods[0] <= periods[1]  # a smaller displacement, a period down to the floor


def test_the_comparison_runs_and_reports(tmp_path: Path) -> None:
    doc = ec.run_comparison(tmp_path, scale="quick", engines=("piv", "fcd"),
                            cases=("wave_orx_a10",), wavelengths_px=(64,), progress=False,
                            repeat=1)
    rows = [r for r in doc["rows"] if r.get("status") == "ok"]
    assert {(r["engine"], r["group"]) for r in rows} == {
        ("piv", "cases"), ("fcd", "cases"), ("piv", "resolution"), ("fcd", "resolution")}
    # PIV and FCD each within 2 % of the OrX wave's amplitude at 256 px (measured +0.10 %
    # and -0.69 %)
    for e in ("piv", "fcd"):
        amp = ec._pick(rows, "wave_orx_a10", e, "fsss", "-", "amplitude_error_rel_pct")
        assert amp is not None and abs(amp) < 2.0
    assert all(doc["timing_s"][e] > 0 for e in ("piv", "fcd"))
    assert (tmp_path / "runs" / "checkerboard" / "wave_orx_a10").is_dir()
    paths = ec.write_comparison(doc, tmp_path, "test")
    md = paths[0].read_text()
    assert "| OrX FS-SS amplitude error % |" in md and "spatial resolution" in md
    assert json.loads(paths[1].read_text())["engines"] == ["piv", "fcd"]
    assert paths[2].stat().st_size > 10_000
    paths[0].unlink()
    assert fslab_main(["bench", "engines", "--out", str(tmp_path), "--report-only"]
                      ) == 0  # from the json alone
    assert paths[0].read_text() == md
    assert fslab_main(["bench", "engines", "--out", str(tmp_path / "none"), "--report-only"]
                      ) == 2
    assert np.isfinite([r["amplitude_error_rel_pct"] for r in rows]).all()
