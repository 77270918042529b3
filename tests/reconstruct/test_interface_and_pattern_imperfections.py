"""The interface's tilt, the pattern's dot gain and an uneven backlight, rendered where
they act: each changes what a hand calculation says it should, and nothing else.

- An interface inclined by a (a wedge of liquid or plate over the pattern): the truth is
  the inclined surface, and FS-SS, whose slopes are the displacements over h*, finds the
  added slope tan a on top of the wave, the wave itself unchanged.
- Dots printed wider by g about their designed centres: the pattern transmits
  (1 + g)^2 as much light (while no two dots touch), and the displacements, which follow
  the centres, stay.
- A backlight dimmer by f at the panel's corners, as (r / R)^2: every pixel is dimmer by
  1 - f (r / R)^2 at the pattern point it sees, and the displacements stay.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.reconstruct.fits import fit_sinusoid
from fslab.rundir import HeightMaps, ReconResult, load_run
from tests.reconstruct._fsss_cases import WAVE, fsss_case

TILT_DEG = 0.5
DOT_GAIN_PCT = 2.0  # below the pattern's 3 % spacing: no two dots touch
FALLOFF_PCT = 30.0

CASES: dict[str, dict[str, Any]] = {
    "nominal": {},
    "wedge": {"interface_tilt_deg": [TILT_DEG, 0.0]},
    "dot_gain": {"pattern_dot_gain_pct": DOT_GAIN_PCT},
    "backlight": {"backlight_falloff_pct": FALLOFF_PCT},
    "flat_wedge": {"interface_tilt_deg": [TILT_DEG, 0.0]},  # a flat interface, inclined
}


@pytest.fixture(scope="module")
def waves(tmp_path_factory: pytest.TempPathFactory, nominal_wave: tuple[Path, ReconResult],
          image_cache_dir: Path) -> dict[str, Any]:
    """FS-SS of the OrX wave (A 0.3, wavelength 10 mm, 256 px at 0.1 mm/px), and of a
    10 mm flat; the case without imperfections is the shared one."""
    root = tmp_path_factory.mktemp("setup")
    nominal_run, nominal_result = nominal_wave
    out: dict[str, Any] = {"nominal": {"run": load_run(nominal_run), "result": nominal_result,
                                       "maps": HeightMaps.read(nominal_run / "recon" / "fsss")}}
    for name, imp in CASES.items():
        if name in out:
            continue
        flat = {"kind": "flat", "height_mm": 10.0}
        result = fsss_case(root / name, flat if name.startswith("flat") else WAVE, imp,
                           image_cache_dir)
        out[name] = {"run": load_run(root / name), "result": result,
                     "maps": HeightMaps.read(root / name / "recon" / "fsss")}
    return out


def _plane(h: HeightMaps, field: np.ndarray) -> tuple[float, float, float]:
    """Least-squares plane (mean, slope x, slope y) of a height map."""
    xx, yy = np.meshgrid(h.x_mm, h.y_mm)
    ok = np.isfinite(field)
    c = np.linalg.lstsq(np.stack([np.ones(ok.sum()), xx[ok], yy[ok]], axis=1), field[ok],
                        rcond=None)[0]
    return float(c[0]), float(c[1]), float(c[2])


def _wave(h: HeightMaps, field: np.ndarray) -> tuple[float, float]:
    """Amplitude and wavelength (mm) of the mean profile along x, its plane taken out."""
    _, sx, sy = _plane(h, field)
    xx, yy = np.meshgrid(h.x_mm, h.y_mm)
    fit = fit_sinusoid(h.x_mm, np.nanmean(field - sx * xx - sy * yy, axis=0),
                       wavelength_guess_mm=10.0)
    return fit.amplitude_mm, fit.wavelength_mm


def _image(case: dict[str, Any], name: str) -> np.ndarray:
    return np.asarray(case["run"].image("vertical", name), dtype=np.float64)


def test_the_settings_are_recorded(waves: dict[str, Any]) -> None:
    for name, imp in CASES.items():
        recorded = waves[name]["run"].scene.imperfections
        assert recorded.active == bool(imp), name
    assert waves["wedge"]["run"].scene.imperfections.interface_tilt_deg == (TILT_DEG, 0.0)
    assert waves["wedge"]["run"].scene.interface.kind == "cosine"  # the designed surface


def test_an_inclined_interface_adds_its_slope_and_nothing_else(waves: dict[str, Any]) -> None:
    slope = math.tan(math.radians(TILT_DEG))  # 0.008727
    nominal, wedge = waves["nominal"]["maps"], waves["wedge"]["maps"]
    assert wedge.true_mm is not None and nominal.true_mm is not None
    # the truth is the inclined surface: its plane's slope is the tilt's, to the fit's
    # round-off over whole wavelengths
    assert _plane(wedge, wedge.true_mm)[1] - _plane(nominal, nominal.true_mm)[1] == \
        pytest.approx(slope, rel=1e-6)
    rec = {n: _plane(waves[n]["maps"], waves[n]["maps"].elevation_mm["fsss"])
           for n in ("nominal", "wedge", "flat_wedge")}
    # FS-SS finds it. On the flat, a uniform slope s moves every dot by -h* s (0.29 px),
    # which the linear relation turns back into s up to its second order in the slope
    # (s^2 ~ 1e-4 of it); what the PIV adds is its mean error on that shift, which a
    # sub-pixel estimator makes systematic for a shift of the same fraction of a pixel
    # everywhere (measured -0.0034 px, 1.2 % of it): the slope comes back as
    # s - (the PIV's mean error) mm_per_px / h* (measured to 0.02 %)
    # (image u along +x, v along -y)
    flat = waves["flat_wedge"]
    piv = flat["result"].piv_interior["vertical"]
    scale = flat["run"].scene.cameras.mm_per_px / flat["result"].diagnostics.h_star_mm
    assert rec["flat_wedge"][1] == pytest.approx(slope - piv.bias_u_px * scale, rel=1e-3)
    assert rec["flat_wedge"][2] == pytest.approx(piv.bias_v_px * scale, abs=1e-3 * slope)
    # on the wave, the same slope on top of it: the PIV's error there varies with the
    # wave's phase, its plane no longer its mean (measured +0.8 % of the slope)
    assert rec["wedge"][1] - rec["nominal"][1] == pytest.approx(slope, rel=0.02)
    assert abs(rec["wedge"][2] - rec["nominal"][2]) < 1e-4
    # the level: FS-SS sets the mean to the flat reference's, which the tilt keeps
    assert rec["wedge"][0] == pytest.approx(rec["nominal"][0], abs=1e-3)
    # the wave stays: amplitude and wavelength with the plane taken out
    a0, w0 = _wave(nominal, nominal.elevation_mm["fsss"])
    a1, w1 = _wave(wedge, wedge.elevation_mm["fsss"])
    # measured 1.0003 and 1.00005: the PIV's noise between two displacement fields
    assert a1 / a0 == pytest.approx(1.0, abs=3e-3) and w1 / w0 == pytest.approx(1.0, abs=1e-4)


def test_a_dot_gain_brightens_the_pattern_and_leaves_the_displacements(
        waves: dict[str, Any]) -> None:
    want = (1.0 + DOT_GAIN_PCT / 100.0) ** 2  # 1.0404: every dot's area, no overlaps
    for image in ("flat_reference", "measurement"):
        ratio = _image(waves["dot_gain"], image).mean() / _image(waves["nominal"], image).mean()
        # the dots cut by the view's edge grow by the same ratio on average: a few
        # dots' worth of 65k pixels, < 1e-3 (measured 1.04031 and 1.04043)
        assert ratio == pytest.approx(want, abs=1e-3), image
    piv = {n: waves[n]["result"].piv_interior["vertical"].rms_px for n in ("nominal", "dot_gain")}
    # the same centres, so the same displacements: the PIV error moves by its noise
    # between two textures (measured 0.0449 -> 0.0456 px at 256 px)
    assert piv["dot_gain"] == pytest.approx(piv["nominal"], abs=0.01)
    a0, _ = _wave(waves["nominal"]["maps"], waves["nominal"]["maps"].elevation_mm["fsss"])
    a1, _ = _wave(waves["dot_gain"]["maps"], waves["dot_gain"]["maps"].elevation_mm["fsss"])
    assert a1 / a0 == pytest.approx(1.0, abs=5e-3)  # measured 0.99997


def test_an_uneven_backlight_dims_each_pixel_by_its_pattern_point(
        waves: dict[str, Any]) -> None:
    run = waves["backlight"]["run"]
    truth = run.truth("vertical")
    landing = truth.landing_flatref_mm  # the pattern point each flat-reference pixel sees
    size = run.scene.pattern.params["size_mm"]
    r2 = (landing[..., 0] ** 2 + landing[..., 1] ** 2) / ((size[0] / 2) ** 2
                                                         + (size[1] / 2) ** 2)
    want = 1.0 - FALLOFF_PCT / 100.0 * r2
    lit, flat = _image(waves["backlight"], "flat_reference"), _image(waves["nominal"],
                                                                     "flat_reference")
    bright = flat > 0.3  # pixels that see enough of a dot for a ratio
    ratio = lit[bright] / flat[bright]
    # a pixel's ratio is the backlight over the lit part of its footprint, up to half a
    # pixel (0.05 mm) off the point its centre sees: f 2 r (0.05 mm) / R^2 < 7e-4 at the
    # view's edge (measured 4.7e-4 at most)
    assert np.max(np.abs(ratio - want[bright])) < 1e-3
    assert want[bright].min() < 0.995  # the view reaches where it is dimmer
    piv = {n: waves[n]["result"].piv_interior["vertical"].rms_px
           for n in ("nominal", "backlight")}
    assert piv["backlight"] == pytest.approx(piv["nominal"], abs=0.01)  # 0.0455 px
