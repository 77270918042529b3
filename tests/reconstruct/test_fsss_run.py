"""FS-SS end to end on a small rendered Plexiglas-like wave (256 px, 0.1 mm/px)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import HeightMaps, load_run
from fslab.rundir.jsonio import jsonable
from tests.render._scenes import small_scene_dict


@pytest.fixture(scope="module", params=[0.0, 90.0], ids=["OrX", "OrY"])
def wave_run(request, tmp_path_factory):
    iface = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
             "wavelength_mm": 10.0, "orientation_deg": request.param}
    data = small_scene_dict(iface, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0  # 0.1 mm/px at 256 px
    out = tmp_path_factory.mktemp("fsss") / "wave"
    render_run(scene_from_dict(data), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return out, request.param


def _window(orientation: float) -> tuple[int, int]:
    return (24, 16) if orientation == 0.0 else (16, 24)  # short side along the wave


def test_fsss_recovers_wave(wave_run) -> None:
    out, orientation = wave_run
    plain = reconstruct_fsss(out, FSSSRunSettings(window_px=_window(orientation),
                                                  finite_amplitude_correction=False),
                             progress=False, figures=False)
    corr = reconstruct_fsss(out, FSSSRunSettings(window_px=_window(orientation)),
                            progress=False)
    m0, m1 = plain.estimators["fsss"].metrics, corr.estimators["fsss"].metrics
    assert m1.correlation_sign == 1 and m1.correlation > 0.99
    # 16 px windows span 1.6 mm = 0.16 wavelength; with iterative deformation the measured
    # attenuation is ~0.2 %, and 1 % bounds it with margin for the 4-spp anti-aliasing noise
    assert abs(m1.amplitude_error_rel_pct) < 1.0
    # the finite-amplitude correction removes the slope-position error that stretches the
    # wave by ~(1 - 1/n) h A k^2 ~ 0.7 % here: measured 0.66 % without, 0.05 % with it
    assert abs(m0.wavelength_error_rel_pct) > 0.3
    assert abs(m1.wavelength_error_rel_pct) < 0.2
    piv = corr.piv_interior["vertical"]
    # rendered 4-spp images, 4-px dots: the engine's error against the midpoint truth
    assert piv.rms_px < 0.06 and abs(piv.bias_u_px) < 0.01
    files = {p.name for p in (out / "recon" / "fsss").iterdir()}
    assert {"height.npz", "vectors_vertical.npz", "result.json", "profiles.png",
            "height_error.png"} <= files
    written = load_run(out).result("fsss")
    assert written.estimators["fsss"].metrics.amplitude_error_rel_pct == \
        m1.amplitude_error_rel_pct
    assert written.piv_interior["vertical"] == piv
    # read through the records and written again: the file the method wrote, byte for byte
    text = (out / "recon" / "fsss" / "result.json").read_text()
    assert json.dumps(jsonable(written.to_dict()), indent=2, allow_nan=False) + "\n" == text


def test_cli_reconstruct(wave_run, capsys) -> None:
    out, orientation = wave_run
    win = "16x24" if orientation == 0.0 else "24x16"
    assert main(["reconstruct", str(out), "--method", "fsss", "--window", win, "-q",
                 "--no-figures"]) == 0
    assert "amplitude" in capsys.readouterr().out


def test_reconstruct_errors(tmp_path, capsys) -> None:
    assert main(["reconstruct", str(tmp_path), "-q"]) == 2
    assert "not a complete fslab run" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["reconstruct", str(tmp_path), "--window", "axb"])
    with pytest.raises(ValueError, match="overlap"):
        FSSSRunSettings(overlap=1.5)


def test_fsss_on_a_run_without_truth(wave_run, tmp_path, capsys) -> None:
    """A lab's own images: no truth folder, ``has_truth`` false -> heights, no errors."""
    import json
    import shutil

    out, orientation = wave_run
    lab = tmp_path / "lab"
    shutil.copytree(out, lab, ignore=shutil.ignore_patterns("truth", "recon"))
    manifest = json.loads((lab / "manifest.json").read_text())
    manifest["has_truth"] = False
    (lab / "manifest.json").write_text(json.dumps(manifest))
    res = reconstruct_fsss(lab, FSSSRunSettings(window_px=_window(orientation), roi="none"),
                           progress=False)
    assert not res.has_truth and not res.piv and not res.estimators["fsss"].metrics
    maps = HeightMaps.read(lab / "recon" / "fsss")
    assert maps.true_mm is None
    h = maps.elevation_mm["fsss"]
    assert res.estimators["fsss"].n_valid == int(np.isfinite(h).sum()) > 0
    # the height is still the wave's: FS-SS levels it at the flat reference (10 mm) and
    # the 0.3 mm amplitude shows as a ~0.6 mm peak-to-peak range
    assert abs(np.nanmean(h) - 10.0) < 0.05
    assert 0.5 < np.nanmax(h) - np.nanmin(h) < 0.7
    assert main(["reconstruct", str(lab), "--window", "16x24" if orientation else "24x16",
                 "-q"]) == 0
    assert "the run has no truth" in capsys.readouterr().out
    # the exact displacement needs the truth: one line, nothing written
    before = sorted(p.name for p in (lab / "recon").rglob("*"))
    assert main(["reconstruct", str(lab), "--method", "fsss", "--displacement", "truth",
                 "-q"]) == 2
    assert "fsss.displacement = 'truth'" in capsys.readouterr().err
    assert sorted(p.name for p in (lab / "recon").rglob("*")) == before
    with pytest.raises(ValueError, match=r"fsss\.displacement"):
        FSSSRunSettings(displacement="exact")  # type: ignore[arg-type]


def test_fsss_from_the_exact_displacement(wave_run) -> None:
    """``displacement = "truth"``: the height from the exact displacement at the engine's
    vectors (FS-SS's own error), while the engine's error is still the engine's."""
    out, orientation = wave_run
    engine = reconstruct_fsss(out, FSSSRunSettings(window_px=_window(orientation)),
                              progress=False, figures=False)
    exact = reconstruct_fsss(out, FSSSRunSettings(window_px=_window(orientation),
                                                  displacement="truth"),
                             progress=False, figures=False)
    assert exact.settings.displacement == "truth"
    assert exact.piv_interior["vertical"] == engine.piv_interior["vertical"]
    assert exact.piv_interior["vertical"].rms_px > 0
    m = exact.estimators["fsss"].metrics
    # FS-SS's own error on this steep wave (slope 0.19): measured +0.28 % in amplitude
    # and +0.045 % in wavelength at both orientations (the engine's field: +0.21 %,
    # +0.05 %). The integration rule's fourth-order error at kappa step = 0.5 (0.8 mm
    # vectors, 10 mm wave) is about -0.07 %; the rest is not explained yet. The bounds
    # are the engine test's (1 %, 0.2 %) halved: the exact field must do no worse.
    assert abs(m.amplitude_error_rel_pct) < 0.5
    assert abs(m.wavelength_error_rel_pct) < 0.1
    vectors = np.load(out / "recon" / "fsss" / "vectors_vertical.npz")
    ok = np.isfinite(vectors["u_px"])
    assert np.allclose(vectors["u_px"][ok], vectors["u_true_px"][ok])
