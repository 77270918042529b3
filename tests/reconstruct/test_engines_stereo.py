"""Stereo-PIV-SS on FCD (a checkerboard) and on optical flow (random dots): the 20 mm
Plexiglas flat at +-10 deg, 256 px at 0.125 mm/px, through the command line."""

from __future__ import annotations

from pathlib import Path

import pytest

from fslab.cli import main
from fslab.rundir import load_run

SMALL = ["--set", "cameras.resolution_px=256", "--set", "cameras.pixel_pitch_um=13.4",
         "--set", "pattern.size_mm=[50, 50]", "--set", "stack.footprint_mm=[30, 30]",
         "--set", "calibration.size_mm=[50, 50]", "--set", "calibration.rows=9",
         "--set", "calibration.cols=9", "--set", "calibration.pitch_mm=4.0",
         "--set", "calibration.dot_diameter_mm=1.2", "--set", "calibration.shift_mm=10.0",
         "--spp", "8", "-q", "--no-mesh-check", "--cameras", "left", "right",
         "--images", "calib_z0", "calib_z1", "reference", "measurement"]
PATTERNS = {"fcd": ["--set", 'pattern.kind="checkerboard"', "--set", "pattern.period_mm=1.0"],
            "flow": ["--set", "pattern.dot_diameter_mm=0.4"]}


@pytest.mark.parametrize("engine", ["fcd", "flow"])
def test_a_flat_on_each_engine(engine: str, tmp_path: Path) -> None:
    """The flat moves every view by 1.18 mm on the pattern, 20 mm (tan 10 deg - tan r)
    with sin r = sin 10 deg / 1.49: 9.4 px, more than half the checkerboard's 8 px period;
    fcd and flow run on the pair brought together by that shift."""
    run = tmp_path / engine
    assert main(["render", "flat_plexiglas_20mm", "-o", str(run), *SMALL,
                 *PATTERNS[engine]]) == 0
    assert main(["reconstruct", str(run), "--method", "stereo", "--engine", engine,
                 "--estimator", "all", "-q", "--no-figures"]) == 0
    result = load_run(run).result("stereo")
    assert result.settings.engine == engine and result.settings.window_px is None
    # what each camera's engine dropped, recorded per camera
    assert {c: d["engine"] for c, d in result.diagnostics.engine.items()} == {
        "left": engine, "right": engine}
    # measured: fcd -0.002 / -0.000 / +0.003 % (dz, slope, exact) with 0.040 px RMS
    # displacements at the automatic 0.7 |k| (+0.004 / -0.002 / -0.003 %, 0.029 px at
    # 0.5 |k|); flow -0.002 / -0.001 / -0.001 % with 0.016 px (PIV on the same dots:
    # +0.067 / +0.064 / +0.070 %, 0.014 px). 0.05 % is 10 um of the 20 mm
    for est in ("dz", "slope", "exact"):
        error = result.estimators[est].value("mean_height_error_rel_pct")
        assert error is not None and abs(error) < 0.05, (engine, est, error)
    for cam, stats in result.piv_interior.items():
        assert stats.rms_px < 0.06 and abs(stats.bias_u_px) < 0.02, (engine, cam, stats)
