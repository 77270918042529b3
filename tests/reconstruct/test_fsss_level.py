"""The level of an FS-SS height map: periodic, visible mean, known region."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fslab.cli import main
from fslab.reconstruct.fsss import LevelSettings, level_height
from fslab.reconstruct.fsss.level import PERIODIC_SHARE, footprint_wave_mean, periodic_fit
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.reconstruct.metrics import score, shape_and_level
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import HeightMaps, load_run
from tests.render._scenes import small_scene_dict

H_P = 10.0
A = 0.3


def _grid(n: int = 64, span_mm: float = 26.0) -> tuple[np.ndarray, np.ndarray]:
    x = np.linspace(-span_mm / 2, span_mm / 2, n)
    return x, x.copy()


def _wave(x: np.ndarray, y: np.ndarray, lam: float, theta_deg: float, phi: float,
          c0: float) -> np.ndarray:
    xx, yy = np.meshgrid(x, y)
    th = math.radians(theta_deg)
    return c0 + A * np.cos(2 * np.pi / lam * (xx * math.cos(th) + yy * math.sin(th)) + phi)


@pytest.mark.parametrize(("lam", "theta", "phi"), [(7.0, 90.0, 0.4), (9.3, 0.0, -1.1),
                                                  (6.1, 30.0, 2.0)])
def test_periodic_level_puts_the_footprint_mean_at_h_p(lam, theta, phi) -> None:
    x, y = _grid()
    footprint = (40.0, 40.0)
    true = _wave(x, y, lam, theta, phi, 0.0)
    # the truth's level: its mean over the footprint is h_p
    true += H_P - footprint_wave_mean({"amplitude_mm": A, "wavelength_mm": lam,
                                       "orientation_deg": theta, "phase_rad": phi}, footprint)
    mask = np.ones(true.shape, bool)
    integrated = true - true.mean() + 123.0  # any constant
    h, lev = level_height(integrated, x, y, mask, H_P, LevelSettings(footprint_mm=footprint))
    assert lev.kind == "periodic" and lev.parameters["explained_share"] > 0.999999
    # an exact cosine: the fit's mean is exact to its round-off (1e-9 mm)
    assert abs(float(np.mean(h - true))) < 1e-9
    visible, vis = level_height(integrated, x, y, mask, H_P,
                                LevelSettings("visible_mean"))
    assert vis.kind == "visible_mean"
    # the visible mean is off by the wave's mean over the window minus its footprint mean
    # (0.8 to 30 µm in these cases, far above the fit's 1e-9 mm), which the offset removes
    bias = float(np.mean(visible - true))
    assert abs(bias) > 1e-4 and abs(lev.offset_mm + bias) < 1e-9


def test_periodic_level_without_footprint_is_the_wave_mean() -> None:
    x, y = _grid()
    true = _wave(x, y, 7.0, 90.0, 0.4, H_P)
    h, lev = level_height(true - 5.0, x, y, np.ones(true.shape, bool), H_P, LevelSettings())
    assert lev.kind == "periodic" and abs(float(np.mean(h - true))) < 1e-9


def test_footprint_wave_mean_matches_a_fine_midpoint_sum() -> None:
    wave = {"amplitude_mm": A, "wavelength_mm": 7.0, "orientation_deg": 30.0,
            "phase_rad": 0.7}
    c = (np.arange(2000) + 0.5) / 2000 - 0.5
    x, y = c * 40.0, c * 30.0
    direct = float(np.mean(_wave(x, y, 7.0, 30.0, 0.7, 0.0)))
    # midpoint rule of 2000 cells: error ~ (k dx)^2 / 24 of the term, below 1e-7 mm
    assert abs(footprint_wave_mean(wave, (40.0, 30.0)) - direct) < 1e-7


def test_auto_falls_back_to_the_visible_mean_off_a_wave() -> None:
    x, y = _grid()
    xx, yy = np.meshgrid(x, y)
    r = np.hypot(xx - 3.0, yy + 2.0)
    ripple = H_P + A * np.cos(2 * np.pi * r / 5.0) * np.exp(-r / 8.0)
    mask = np.ones(ripple.shape, bool)
    h, lev = level_height(ripple + 1.0, x, y, mask, H_P, LevelSettings())
    assert lev.kind == "visible_mean" and lev.offset_mm == 0.0
    assert lev.parameters["explained_share"] < PERIODIC_SHARE
    assert abs(float(h.mean()) - H_P) < 1e-12
    with pytest.raises(ValueError, match="not a plane wave"):
        level_height(ripple, x, y, mask, H_P, LevelSettings("periodic"))


def test_less_than_a_wavelength_is_not_periodic() -> None:
    x, y = _grid(span_mm=10.0)
    wave = _wave(x, y, 14.0, 0.0, 0.3, H_P)
    fitted = periodic_fit(wave, x, y, np.ones(wave.shape, bool))
    assert fitted is not None
    assert fitted[1]["periods_spanned"] < 1.0 and not fitted[1]["periodic"]


def test_known_region_sets_its_mean() -> None:
    x, y = _grid()
    wave = _wave(x, y, 7.0, 90.0, 0.4, 0.0)
    region = np.zeros(wave.shape, bool)
    region[10:14, 20:30] = True
    h, lev = level_height(wave, x, y, np.ones(wave.shape, bool), H_P,
                          LevelSettings("known_region", level_mm=9.9, region=region))
    assert lev.kind == "known_region" and lev.parameters["n_nodes"] == 40
    assert abs(float(h[region].mean()) - 9.9) < 1e-12
    with pytest.raises(ValueError, match="covers no valid node"):
        level_height(wave, x, y, ~region, H_P,
                     LevelSettings("known_region", level_mm=9.9, region=region))


def test_level_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="needs level_mm and a region"):
        LevelSettings("known_region", level_mm=1.0)
    with pytest.raises(ValueError, match="only with level = 'known_region'"):
        LevelSettings("periodic", level_mm=1.0)
    with pytest.raises(ValueError, match="level"):
        LevelSettings("mean")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="level_polygon_px"):
        FSSSRunSettings(level="known_region", level_mm=5.0)
    with pytest.raises(ValueError, match=r"only with fsss\.level = 'known_region'"):
        FSSSRunSettings(level_mm=5.0)


def test_shape_and_level_split_the_error() -> None:
    rng = np.random.default_rng(4)
    true = rng.normal(size=(20, 30))
    rec = true + 0.01 * rng.normal(size=true.shape) + 0.05
    rec[3, 4] = np.nan
    shape, level = shape_and_level(rec, true)
    e = (rec - true)[np.isfinite(rec)]
    assert level == pytest.approx(e.mean(), abs=1e-15)
    assert shape == pytest.approx(e.std(), abs=1e-15)
    m = score(rec, true, np.arange(30.0), np.arange(20.0))
    assert m.level_error_mm == level and m.shape_rms_mm == shape
    assert m.rms_error_mm ** 2 == pytest.approx(shape ** 2 + level ** 2, rel=1e-12)
    with pytest.raises(ValueError, match="no node"):
        shape_and_level(rec, true, np.zeros(true.shape, bool))


# --------------------------------------------------------------------------------------
# rendered: a wave over a non-whole number of wavelengths
# --------------------------------------------------------------------------------------

#: 256 px at 0.1 mm/px see 25.6 mm: 3.66 wavelengths of 7 mm across a 40 mm footprint.
LAMBDA_MM = 7.0


@pytest.fixture(scope="module")
def wave_run(tmp_path_factory):
    iface = {"kind": "cosine", "mean_height_mm": H_P, "amplitude_mm": A,
             "wavelength_mm": LAMBDA_MM, "orientation_deg": 90.0}
    data = small_scene_dict(iface, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0  # 0.1 mm/px at 256 px
    out = tmp_path_factory.mktemp("level") / "wave"
    render_run(scene_from_dict(data), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return out


def _level_error(out, **kw):
    res = reconstruct_fsss(out, FSSSRunSettings(window_px=(16, 24), **kw), progress=False,
                           figures=False)
    return res, res.estimators["fsss"].metrics


def test_rendered_wave_is_levelled_over_whole_periods(wave_run) -> None:
    res, m = _level_error(wave_run)
    _, vis = _level_error(wave_run, level="visible_mean")
    lev = res.diagnostics.level
    assert lev["level"] == "periodic" and lev["explained_share"] > 0.99
    assert m.shape_rms_mm == pytest.approx(vis.shape_rms_mm, rel=1e-3)
    # the visible window's mean misses the footprint's by an A λ/(π W)-order term (12.5 µm
    # measured); the periodic level's residue is the fitted mean's error: at 256 px the
    # shape error (13 µm RMS: 16 px windows span 0.23 wavelength) over n ~ 570 nodes gives
    # the mean a standard error of shape/sqrt(n) ~ 0.6 µm were it independent per node;
    # three of them bound it (measured -0.08 µm)
    assert abs(vis.level_error_mm) > 0.005
    assert abs(m.level_error_mm) < 3 * m.shape_rms_mm / math.sqrt(m.n_valid)
    hm = HeightMaps.read(wave_run / "recon" / "fsss")
    assert hm.true_mm is not None


def test_known_region_over_the_whole_field_is_the_visible_mean(wave_run) -> None:
    whole = ((-10.0, -10.0), (300.0, -10.0), (300.0, 300.0), (-10.0, 300.0))
    h_p = load_run(wave_run).scene.depth_mm  # the footprint's mean: 10 mm + 13 µm here
    res, m = _level_error(wave_run, level="known_region", level_polygon_px=whole,
                          level_mm=h_p)
    _, vis = _level_error(wave_run, level="visible_mean")
    assert res.diagnostics.level["level"] == "known_region"
    assert m.level_error_mm == pytest.approx(vis.level_error_mm, abs=1e-9)


def test_cli_level_options(wave_run, capsys) -> None:
    assert main(["reconstruct", str(wave_run), "--window", "24x16", "-q", "--no-figures",
                 "--level", "visible_mean"]) == 0
    assert "level" in capsys.readouterr().out
    assert main(["reconstruct", str(wave_run), "-q", "--level-mm", "3"]) == 2
    assert "--level known_region" in capsys.readouterr().err
    assert main(["reconstruct", str(wave_run), "-q", "--level", "known_region",
                 "--level-mm", "3", "--level-polygon", "1,2", "x"]) == 2
    assert "--level-polygon 'x'" in capsys.readouterr().err


def test_periodic_level_keeps_a_tilted_interface() -> None:
    x, y = _grid()
    xx, yy = np.meshgrid(x, y)
    footprint = (40.0, 40.0)
    wave = {"amplitude_mm": A, "wavelength_mm": 7.0, "orientation_deg": 90.0,
            "phase_rad": 0.4}
    # a plane through the axis has no mean over a footprint centred on it
    true = (_wave(x, y, 7.0, 90.0, 0.4, H_P - footprint_wave_mean(wave, footprint))
            + 2e-3 * xx - 1e-3 * yy)
    h, lev = level_height(true + 0.7, x, y, np.ones(true.shape, bool), H_P,
                          LevelSettings(footprint_mm=footprint))
    assert lev.kind == "periodic"
    assert lev.parameters["tilt_x"] == pytest.approx(2e-3, abs=1e-9)
    assert abs(float(np.mean(h - true))) < 1e-9
