"""OpenCV's dense optical flow against exact displacements: a smooth random texture moved
by analytic fields (:mod:`tests.reconstruct._pairs`), and FS-SS on a rendered random-dot
pair through the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.flow import FlowResult, FlowSettings, flow
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import VectorField, load_run
from tests.reconstruct._pairs import Field, N, pair, speckle
from tests.render._scenes import small_scene_dict

TEXTURE = speckle()
EVERY_PIXEL = FlowSettings(step_px=1)


def _rms(r: FlowResult, ut: np.ndarray, vt: np.ndarray, border: int = 16) -> float:
    e = np.hypot(r.u_px - ut, r.v_px - vt)[border:-border, border:-border]
    return float(np.sqrt(np.nanmean(e**2)))


@pytest.mark.parametrize(("method", "bound"), [("dis", 0.03), ("farneback", 0.04)])
def test_a_uniform_shift(method: str, bound: float) -> None:
    ref, meas, ut, vt = pair(lambda x, y: (0.7 + 0 * x, -0.4 + 0 * x), TEXTURE)
    r = flow(ref, meas, FlowSettings(method=method, step_px=1))  # type: ignore[arg-type]
    # measured 0.0115 (DIS, on 8-bit images) and 0.0136 px (Farneback) RMS
    assert _rms(r, ut, vt) < bound
    assert r.valid[16:-16, 16:-16].mean() > 0.95


def test_a_smooth_field_at_the_midpoints() -> None:
    field_: Field = lambda x, y: (np.sin(2 * np.pi * x / 64) + 0.3,  # noqa: E731
                                  0.5 * np.cos(2 * np.pi * y / 80))
    ref, meas, ut, vt = pair(field_, TEXTURE)
    r = flow(ref, meas, EVERY_PIXEL)
    # measured 0.053 px RMS for a 1 px wave of 64 px: DIS's patches and its variational
    # smoothing flatten the wave's crests (Farneback: 0.11)
    assert _rms(r, ut, vt) < 0.1
    assert r.support_px == (8, 8) and set(r.quality_fields()) == {"round_trip_px"}


def test_what_does_not_come_back_is_masked() -> None:
    """A measurement unrelated to the reference: the flow back does not return."""
    ref, _, _, _ = pair(lambda x, y: (0 * x, 0 * x), TEXTURE)
    other = speckle(seed=7)(*np.meshgrid(np.arange(N, dtype=float), np.arange(N, dtype=float)))
    with pytest.warns(RuntimeWarning) as caught:
        r = flow(ref, other, EVERY_PIXEL)
    # measured: 0.03 % of the pixels valid, the flow back landing 6.5 px (median) off
    assert r.valid.mean() < 0.01
    assert float(np.nanmedian(r.round_trip_px)) > EVERY_PIXEL.max_round_trip_px
    # each reason a warning line with its count, the counts the result's
    said = [str(w.message) for w in caught]
    n = r.masked["round_trip"]
    assert n > 0.5 * N * N and any(s.startswith(f"flow: {n} px (") and "come back" in s
                                   for s in said)
    assert set(r.masked) == {"outside", "round_trip", "unexplained", "mask"}


def test_the_grid_and_bad_input() -> None:
    ref, meas, _, _ = pair(lambda x, y: (0.5 + 0 * x, 0 * x), TEXTURE)
    r = flow(ref, meas)
    assert np.all(np.diff(r.x_px) == 4) and r.shape == (len(r.y_px), len(r.x_px))
    for kwargs, match in (({"method": "lk"}, r"flow.method"),
                          ({"stride_px": 20}, r"stride_px=20 is out of range"),
                          ({"max_round_trip_px": 0}, r"max_round_trip_px=0")):
        with pytest.raises(ValueError, match=match) as info:
            FlowSettings(**kwargs)  # type: ignore[arg-type]
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"measurement shape \(16, 16\) differs"):
        flow(ref, np.zeros((16, 16)))


def test_fsss_with_flow_from_the_command_line(tmp_path: Path) -> None:
    """FS-SS's pair of a 0.05 mm, 10 mm cosine over 10 mm of n = 1.49 (256 px at
    0.1 mm/px, 0.4 mm dots, up to 1 px of displacement)."""
    data = small_scene_dict({"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.05,
                             "wavelength_mm": 10.0}, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    run = tmp_path / "run"
    render_run(scene_from_dict(data), run, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    assert main(["reconstruct", str(run), "--method", "fsss", "--engine", "flow", "-q"]) == 0
    result = load_run(run).result("fsss")
    assert result.settings.engine == "flow"
    # what the flow dropped is in result.json, and its quality is drawn
    engine = result.diagnostics.engine
    assert engine["engine"] == "flow" and set(engine["masked"]) >= {"round_trip", "outside"}
    assert set(engine["warnings"]) <= set(result.warnings)
    assert (run / "recon" / "fsss" / "quality.png").is_file()
    metrics = result.estimators["fsss"].metrics
    # measured -1.68 % amplitude, +0.01 % wavelength, 0.029 px RMS (PIV on the same pair:
    # -0.06 %, -0.02 %, 0.013 px); the bounds are three times those
    assert abs(metrics.amplitude_error_rel_pct) < 5.0
    assert abs(metrics.wavelength_error_rel_pct) < 0.1
    assert result.piv_interior["vertical"].rms_px < 0.09
    assert "round_trip_px" in VectorField.read(run / "recon" / "fsss", "vertical").fields
