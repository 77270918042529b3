"""The cost-growth benchmark: the whole run at tiny sensors, and its pure summaries."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from fslab.benchmarks import scaling as sc
from fslab.cli import main as fslab_main

TINY_PX = (64, 96)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any], int]:
    """The benchmark at 64 and 96 px, run once for the tests that read it."""
    out = tmp_path_factory.mktemp("scaling")
    rc = fslab_main(["bench", "scaling", "--out", str(out), "--resolutions", *map(str, TINY_PX),
                     "--no-figures", "-q"])
    return out, json.loads((out / "scaling.json").read_text()), rc


def _doc(pixel_costs: dict[int, dict[str, tuple[float, float]]],
         startup_mib: float = 50.0) -> dict[str, Any]:
    """A report with stage (time, memory) per sensor size, as :func:`run_scaling` gives."""
    rows = []
    for n, stages in pixel_costs.items():
        cells = {s: {"status": "ok", "work_s": t, "wall_s": t + 1.0, "cpu_s": t,
                     "peak_rss_mib": m, "details": {}} for s, (t, m) in stages.items()}
        cells["render"]["details"] = {"images": 15, "per_image_s": stages["render"][0] / 15}
        rows.append({"resolution_px": n, "pixels_px": n * n, "stages": cells})
    startup = {s: {"status": "ok", "peak_rss_mib": startup_mib, "wall_s": 1.0, "cpu_s": 1.0}
               for s in sc.STAGES}
    return {"scene": "synthetic", "command": "test", "rows": rows, "startup": startup}


def _power_law(exponent: float, start: float = 2.0) -> dict[int, dict[str, tuple[float, float]]]:
    """Every stage's time and memory above 50 MiB growing as pixels**exponent."""
    return {n: {s: (start * (n * n / 64**2) ** exponent,
                    50.0 + 10 * (n * n / 64**2) ** exponent) for s in sc.STAGES}
            for n in (64, 128, 256)}


# --------------------------------------------------------------------------- the whole run


def test_the_whole_benchmark_runs_every_stage_in_its_own_process(
        tiny: tuple[Path, dict[str, Any], int]) -> None:
    out, doc, rc = tiny
    assert rc == 0
    assert [r["resolution_px"] for r in doc["rows"]] == list(TINY_PX)
    for r in doc["rows"]:
        assert r["pixels_px"] == r["resolution_px"] ** 2
        assert list(r["stages"]) == list(sc.STAGES)
        for stage, cell in r["stages"].items():
            assert cell["status"] == "ok", (stage, cell.get("error"))
            assert cell["work_s"] > 0 and cell["wall_s"] > 0, stage
            assert cell["peak_rss_mib"] > 0 and cell["rss_source"] == "VmHWM", stage
            # the stage's own work runs inside its process (the truth's time is the
            # render's; its own process traces the same)
            own = cell["details"]["standalone_trace_s"] if stage == "truth" else cell["work_s"]
            assert cell["wall_s"] >= own > 0, stage
            assert Path(cell["log"]).is_file()
        render = r["stages"]["render"]["details"]
        # 3 cameras x 6 images: 3 target planes across the layer, reference, flat, measurement
        assert render["images"] == 18 == render["rendered"]
        assert 0 < render["per_image_s"] <= render["max_image_s"]
        truth = r["stages"]["truth"]["details"]
        assert truth["manifest_truth_s"] == r["stages"]["truth"]["work_s"]
        assert set(truth["manifest_camera_s"]) == set(truth["standalone_camera_s"]) == {
            "vertical", "left", "right"}
        assert set(r["stages"]["piv"]["details"]["pair_s"]) == {"fsss/vertical",
                                                                "stereo/left"}
        assert r["stages"]["stereo"]["details"]["seconds"]["piv"] > 0
    for stage in sc.STAGES:
        assert doc["startup"][stage]["status"] == "ok"
        assert doc["startup"][stage]["peak_rss_mib"] > 0
    # the runs are gone, the logs kept
    assert not (out / "runs").exists() and not (out / "piv-inputs").exists()
    assert (out / "logs" / "96_render.log").is_file()
    assert (out / "scaling.png").stat().st_size > 10_000


def test_more_pixels_never_need_much_less_memory(tiny: tuple[Path, dict[str, Any], int]
                                                 ) -> None:
    _, doc, _ = tiny
    small, large = doc["rows"]
    for stage in sc.STAGES:
        a = small["stages"][stage]["peak_rss_mib"]
        b = large["stages"][stage]["peak_rss_mib"]
        # 2.25x the pixels: the images only add, so a drop beyond the allocator's noise
        # would mean another process (or none) was measured
        assert b >= 0.95 * a, (stage, a, b)
        # a stage's work needs more than its imports
        assert a >= 0.95 * doc["startup"][stage]["peak_rss_mib"], stage


def test_each_stage_measures_its_own_process(tiny: tuple[Path, dict[str, Any], int]) -> None:
    _, doc, _ = tiny
    peaks = {s: doc["rows"][-1]["stages"][s]["peak_rss_mib"] for s in sc.STAGES}
    # the render (Mitsuba, its JIT) needs more than the bare trace of the truth: one
    # number for every stage would be a shared measurement
    assert peaks["render"] > peaks["truth"]
    assert len({round(v) for v in peaks.values()}) > 1


def test_the_table_has_a_row_per_resolution_and_every_stage(
        tiny: tuple[Path, dict[str, Any], int]) -> None:
    out, doc, _ = tiny
    md = (out / "scaling.md").read_text()
    head = next(line for line in md.splitlines() if line.startswith("| N px | Mpx"))
    for stage in sc.STAGES:
        assert f"| {sc.TITLES[stage]} s | {sc.TITLES[stage]} MiB |" in head
    assert "| images | s/image |" in head
    for n in TINY_PX:
        row = next(line for line in md.splitlines() if line.startswith(f"| {n} | "))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == len(head.strip("|").split("|"))
        assert "–" not in cells and "failed" not in cells
        assert cells[4] == "18"  # images
    assert "Growth exponents between 64 and 96 px" in md
    assert "1 in pixels = 2 in N" in md
    fits = doc["exponents"]
    assert set(fits) == {*sc.STAGES, "render_per_image"}
    assert all(fits[s]["memory"] is not None for s in sc.STAGES)


def test_the_report_is_written_again_from_its_json(tiny: tuple[Path, dict[str, Any], int]
                                                    ) -> None:
    out, _, _ = tiny
    before = (out / "scaling.md").read_text()
    (out / "scaling.md").unlink()
    (out / "scaling.png").unlink()
    assert fslab_main(["bench", "scaling", "--out", str(out), "--report-only"]) == 0
    assert (out / "scaling.md").read_text() == before
    assert (out / "scaling.png").is_file()


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize(("argv", "says"), [
    (["--resolutions", "32"], "at least 64 px"),
    (["--resolutions", "big"], "expected a whole number"),
    (["--scene", "no_such_scene"], "scene file 'no_such_scene' not found"),
    (["--scene", "travelling_wave_series"], "a time series"),
])
def test_a_bad_option_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                  argv: list[str], says: str) -> None:
    with pytest.raises(SystemExit) as exc:
        rc = fslab_main(["bench", "scaling", "--out", str(tmp_path), *argv, "-q"])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and says in err
    assert err.startswith("fslab bench scaling: error: ")
    assert not any(tmp_path.iterdir())  # nothing ran


def test_the_help_explains_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        fslab_main(["bench", "scaling", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for option in ("--out", "--resolutions", "--scene", "--keep-runs", "--no-figures",
                   "--report-only", "--quiet"):
        assert option in text
    assert "4096 px needs about" in text and "GiB" in text


def test_check_options_sorts_and_refuses() -> None:
    sizes, path = sc.check_options([1024, 256, 1024], "plexiglas_wave_orx")
    assert sizes == (256, 1024) and path.name == "plexiglas_wave_orx.toml"
    with pytest.raises(ValueError, match="at least 64"):
        sc.check_options([63], "plexiglas_wave_orx")
    with pytest.raises(ValueError, match="at least one"):
        sc.check_options([], "plexiglas_wave_orx")


# --------------------------------------------------------------------------- pure parts


@pytest.mark.parametrize("exponent", [0.5, 1.0, 1.37, 2.0])
def test_the_exponent_fit_is_exact_on_a_power_law(exponent: float) -> None:
    pixels = [512**2, 1024**2, 2048**2]
    values = [3.0 * p**exponent for p in pixels]
    assert sc.growth_exponent(pixels, values) == pytest.approx(exponent, rel=1e-12)
    # only the two largest count, in any order
    values[0] = 1e9
    assert sc.growth_exponent(pixels[::-1], values[::-1]) == pytest.approx(exponent,
                                                                          rel=1e-12)


def test_the_exponent_needs_two_positive_values() -> None:
    assert sc.growth_exponent([1.0], [2.0]) is None
    assert sc.growth_exponent([1.0, 4.0], [2.0, None]) is None
    assert sc.growth_exponent([1.0, 4.0], [2.0, 0.0]) is None
    assert sc.growth_exponent([4.0, 4.0], [2.0, 3.0]) is None
    assert sc.growth_exponent([1.0, 4.0], [2.0, math.nan]) is None


def test_stage_exponents_on_synthetic_numbers() -> None:
    fits = sc.stage_exponents(_doc(_power_law(1.25)))
    for stage in sc.STAGES:
        assert fits[stage]["time"] == pytest.approx(1.25, rel=1e-12)
        assert fits[stage]["memory_above_startup"] == pytest.approx(1.25, rel=1e-12)
        # the start-up's 50 MiB slows the raw memory's growth
        assert 0 < fits[stage]["memory"] < 1.25
        assert fits[stage]["between_px"] == [128, 256]
    assert fits["render_per_image"]["time"] == pytest.approx(1.25, rel=1e-12)


def test_a_failed_stage_has_no_exponent_and_shows_in_the_table() -> None:
    doc = _doc(_power_law(1.0))
    doc["rows"][-1]["stages"]["stereo"] = {"status": "failed", "error": "boom", "details": {}}
    fits = sc.stage_exponents(doc)
    assert fits["stereo"]["time"] is None and fits["fsss"]["time"] == pytest.approx(1.0)
    md = sc.scaling_markdown({**doc, "exponents": fits})
    assert "| failed | failed |" in md and "256 px stereo: boom" in md


def test_the_table_holds_the_numbers() -> None:
    doc = _doc(_power_law(1.0))
    md = sc.scaling_markdown(doc)
    row = next(line for line in md.splitlines() if line.startswith("| 256 | "))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # 256 px: 16x the pixels of 64 px: 32 s and 50 + 160 MiB, 15 images of 32/15 s
    assert cells[:6] == ["256", "0.0655", "32", "210", "15", "2.13"]
    fit_row = next(line for line in md.splitlines() if line.startswith("| render | "))
    assert fit_row.split("|")[2:4] == [" 1.00 ", " 2.00 "]  # pixels, N


def test_the_peak_extrapolates_above_the_startup() -> None:
    doc = _doc(_power_law(1.0))
    # 256 px: 160 MiB above the start-up; 4096 px has 256x the pixels
    assert sc.extrapolate_peak_mib(doc, 4096)["render"] == pytest.approx(50 + 160 * 256)


def test_render_summary_counts_images_and_cache() -> None:
    timings = {"images": {"a/x": {"seconds": 1.0, "cached": False},
                          "a/y": {"seconds": 0.01, "cached": True},
                          "b/x": {"seconds": 3.0, "cached": False}},
               "truth_a_s": 0.5, "truth_b_s": 0.25, "total_s": 7.0}
    s = sc.render_summary(timings)
    assert (s["images"], s["rendered"], s["per_image_s"], s["max_image_s"]) == (3, 2, 2.0, 3.0)
    assert s["truth_s"] == 0.75 and s["truth_camera_s"] == {"a": 0.5, "b": 0.25}
    assert sc.render_summary({})["per_image_s"] is None


def test_the_figure_is_drawn_from_synthetic_numbers(tmp_path: Path) -> None:
    path = sc.plot_scaling(_doc(_power_law(1.0)), tmp_path / "s.png")
    assert path.is_file() and path.stat().st_size > 10_000


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="needs /proc")
def test_a_child_reports_its_own_peak_not_its_parents(tmp_path: Path) -> None:
    """The peak is the child's own, not its parent's (which wait4's ``ru_maxrss`` carries)."""
    ballast = bytearray(300 * 2**20)  # make this process's peak large
    for i in range(0, len(ballast), 4096):
        ballast[i] = 1
    oc = sc.run_child("startup", {"stage": "piv"}, tmp_path / "child.log")
    assert oc.ok and oc.report["rss_source"] == "VmHWM"
    # the child imports numpy and fslab's PIV only; this process holds over 300 MiB
    assert oc.peak_rss_mib is not None and oc.peak_rss_mib < 250
    del ballast
