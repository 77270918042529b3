"""FS-SS with the FCD engine on a rendered checkerboard, through the command line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.fcd import FCDSettings
from fslab.reconstruct.fsss_run import FSSSRunSettings
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import HeightMaps, VectorField, load_run
from tests.render._scenes import small_scene_dict

#: A 0.05 mm cosine of 10 mm over 10 mm of n = 1.49 (up to 1 px at 0.1 mm/px, 256 px).
WAVE = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.05, "wavelength_mm": 10.0}


def _render(root: Path, pattern: dict[str, object]) -> Path:
    data = small_scene_dict(WAVE, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    data["pattern"] = pattern
    render_run(scene_from_dict(data), root, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return root


@pytest.fixture(scope="module")
def checker(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _render(tmp_path_factory.mktemp("fcd") / "run",
                   {"kind": "checkerboard", "size_mm": [40.0, 40.0], "period_mm": 0.8})


def test_fsss_with_fcd_from_the_command_line(checker: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["reconstruct", str(checker), "--method", "fsss", "--engine", "fcd", "-q"]) == 0
    result = load_run(checker).result("fsss")
    # the band-pass chosen from the carriers, said and recorded with what FCD dropped
    engine = result.diagnostics.engine
    assert engine["filter_radius"] == pytest.approx(0.7) and engine["filter_radius_auto"]
    assert engine["masked"]["edge"] > 0 and engine["valid_pct"] > 80
    assert set(engine["warnings"]) <= set(result.warnings)
    assert (checker / "recon" / "fsss" / "quality.png").is_file()
    assert result.settings.engine == "fcd" and result.settings.window_px is None
    metrics = result.estimators["fsss"].metrics
    # a wave of 100 px that the 8 px kernel resolves, its displacements up to 1 px with
    # the engine's floor of about 0.015 px (docs/engines.md): measured -0.62 % amplitude,
    # +0.05 % wavelength and 0.017 px RMS at 256 px (0.5 |k|: -0.61 %, +0.08 %,
    # 0.016 px); the bounds are about three times those
    assert abs(metrics.amplitude_error_rel_pct) < 2.0
    assert abs(metrics.wavelength_error_rel_pct) < 0.32
    piv = result.piv_interior["vertical"]
    assert piv.rms_px < 0.06 and piv.n_vectors > 1000
    vectors = VectorField.read(checker / "recon" / "fsss", "vertical")
    # half the 8.1 px kernel of 0.7 |k| on 8 px squares
    assert {"modulation", "reason"} <= set(vectors.fields) and np.all(np.diff(vectors.x_px) == 4)
    h = HeightMaps.read(checker / "recon" / "fsss")
    assert np.isfinite(h.elevation_mm["fsss"][h.fields["mask"]]).all()
    out = capsys.readouterr().out
    assert "wrote" in out and "fcd: band-pass radius 0.70 |k| (chosen from the carriers)" in out


def test_fcd_refuses_what_it_cannot_do(checker: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    dots = _render(tmp_path / "dots", {"kind": "random_dots", "size_mm": [40.0, 40.0],
                                       "dot_diameter_mm": 0.4})
    assert main(["reconstruct", str(dots), "--method", "fsss", "--engine", "fcd", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no periodic backdrop" in err[0]
    # the band-pass: a number up to 0.7 or auto
    assert main(["reconstruct", str(checker), "--engine", "fcd", "--fcd-radius", "0.9",
                 "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fcd.filter_radius=0.9 is out of range" in err[0]
    with pytest.raises(SystemExit):
        main(["reconstruct", str(checker), "--engine", "fcd", "--fcd-radius", "wide"])
    assert "expected a number or auto, got 'wide'" in capsys.readouterr().err


def test_the_band_pass_from_the_command_line(checker: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    for given, radius, how in (("0.5", 0.5, "as set"), ("auto", 0.7, "chosen from the")):
        assert main(["reconstruct", str(checker), "--engine", "fcd", "--fcd-radius", given,
                     "-q", "--no-figures"]) == 0
        result = load_run(checker).result("fsss")
        assert result.diagnostics.engine["filter_radius"] == pytest.approx(radius)
        assert result.settings.other["fcd"]["filter_radius"] == (None if given == "auto" else 0.5)
        assert f"fcd: band-pass radius {radius:.2f} |k| ({how}" in capsys.readouterr().out


def test_engine_settings_from_a_table() -> None:
    s = FSSSRunSettings(engine="fcd", fcd={"filter_radius": 0.4})  # type: ignore[arg-type]
    assert s.fcd == FCDSettings(filter_radius=0.4)
    with pytest.raises(ValueError, match=r"fsss.fcd.radius: unknown field"):
        FSSSRunSettings(fcd={"radius": 0.4})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"fsss.engine"):
        FSSSRunSettings(engine="lucas-kanade")  # type: ignore[arg-type]
