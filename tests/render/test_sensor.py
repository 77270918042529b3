"""The sensor's noise and a lens's blur on geometric-mode images, against hand formulas.

A pixel of radiance L collects Poisson(L e W) electrons (exposure e, full well W) plus
read noise r, so in radiance units its noise has the variance (L e W + r^2) / (e W)^2
(and the quantisation step's q^2 / 12, q = 1 / ((2^bits - 1) e)); ``noise_scale`` s
multiplies the noise by s. A Gaussian blur of sigma turns a step into an error function
whose derivative is a Gaussian of standard deviation sigma, and keeps
exp(-2 pi^2 sigma^2 f^2) of a cosine of f cycles per pixel.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.render.sensor import degrade
from fslab.rundir import load_run
from fslab.sections import SensorSettings
from tests.render._scenes import small_scene_dict


def _noise_sd(radiance: np.ndarray, s: SensorSettings, scale: float) -> float:
    ew = s.exposure * s.full_well_e
    q = 1.0 / ((2**s.bit_depth - 1) * s.exposure)
    return float(scale * np.sqrt(np.mean((radiance * ew + s.read_noise_e**2) / ew**2
                                         + q**2 / 12)))


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_the_noise_is_the_sensors(scale: float) -> None:
    s = SensorSettings()
    flat = np.full((200, 200), 0.5)
    out = degrade(flat, s, noise_scale=scale, stream=4)
    want = _noise_sd(flat, s, scale)  # 0.005612 per unit of scale
    # the sample standard deviation of 40000 draws: 0.35 % of itself
    assert float(np.std(out - flat)) == pytest.approx(want, rel=0.02)
    assert abs(float(np.mean(out - flat))) < 4 * want / 200  # unbiased (4 standard errors)
    np.testing.assert_array_equal(out, degrade(flat, s, noise_scale=scale, stream=4))
    other = degrade(flat, s, noise_scale=scale, stream=5) - flat
    assert abs(float(np.corrcoef((out - flat).ravel(), other.ravel())[0, 1])) < 0.02
    np.testing.assert_array_equal(degrade(flat, s), flat.astype(np.float32))


@pytest.mark.parametrize(("freq", "sigma"), [(0.25, 0.1), (0.5, 0.1), (0.1, 1.0), (1 / 3, 0.4)])
def test_a_blur_attenuates_a_cosine_by_its_transfer_function(freq: float, sigma: float) -> None:
    """A cosine of f cycles per pixel keeps exp(-2 pi^2 sigma^2 f^2) of its amplitude, also
    for a blur well below a pixel (0.952 at the Nyquist frequency for 0.1 px), away from
    the mirrored edges."""
    x = np.arange(96)
    wave = np.tile(np.cos(2 * np.pi * freq * x), (8, 1))
    out = degrade(wave, SensorSettings(), blur_px=sigma).astype(np.float64)[4, 16:80]
    amplitude = float(np.sum(out * wave[4, 16:80]) / np.sum(wave[4, 16:80] ** 2))
    assert amplitude == pytest.approx(math.exp(-2 * math.pi**2 * sigma**2 * freq**2),
                                      abs=5e-4)  # measured within 2e-4 (float32)


def test_a_blur_spreads_an_edge_by_its_sigma() -> None:
    step = np.zeros((64, 200))
    step[:, 100:] = 1.0
    out = degrade(step, SensorSettings(), blur_px=1.5).astype(np.float64)
    profile = np.diff(out[32])  # a sampled Gaussian of sigma 1.5 px (its centre at 99.5)
    x = np.arange(profile.size) + 0.5
    mean = float(np.sum(x * profile) / np.sum(profile))
    sd = float(np.sqrt(np.sum((x - mean) ** 2 * profile) / np.sum(profile)))
    assert mean == pytest.approx(99.5, abs=1e-4)
    assert sd == pytest.approx(1.5, rel=0.01)  # a 1 px difference adds 1/12 px^2: 0.9 %


def test_a_run_gets_the_noise_and_blur_of_its_imperfections(tmp_path: Path) -> None:
    """Every image of a rendered run is the noise-free render blurred, then noisy by the
    sensor model (a different draw per image); the truth does not change."""
    wave = {"kind": "cosine", "mean_height_mm": 5.0, "amplitude_mm": 0.5,
            "wavelength_mm": 10.0}
    runs = {}
    for name, imp in (("clean", {}), ("blurred", {"blur_px": 0.8}),
                      ("noisy", {"sensor_noise": 2.0})):
        data = small_scene_dict(wave, resolution=64, spp=2)
        data["imperfections"] = imp
        render_run(scene_from_dict(data), tmp_path / name, cameras=["vertical"],
                   images=["calib_z0", "reference", "measurement"], progress=False,
                   previews=False, check_mesh=False)
        runs[name] = load_run(tmp_path / name)
    for image in ("calib_z0", "measurement"):
        clean = runs["clean"].image("vertical", image).astype(np.float64)
        blurred = runs["blurred"].image("vertical", image).astype(np.float64)
        np.testing.assert_allclose(blurred, degrade(clean, runs["blurred"].scene.sensor,
                                                    blur_px=0.8), atol=1e-6)
        assert float(np.mean(blurred)) == pytest.approx(float(np.mean(clean)), abs=2e-3)
        assert float(np.std(blurred)) < float(np.std(clean))
        noise = runs["noisy"].image("vertical", image).astype(np.float64) - clean
        assert float(np.std(noise)) == pytest.approx(
            _noise_sd(clean, runs["noisy"].scene.sensor, 2.0), rel=0.05)  # 4096 pixels
    a = runs["noisy"].image("vertical", "reference") - runs["clean"].image("vertical",
                                                                          "reference")
    b = runs["noisy"].image("vertical", "measurement") - runs["clean"].image("vertical",
                                                                            "measurement")
    assert abs(float(np.corrcoef(a.ravel(), b.ravel())[0, 1])) < 0.1  # independent draws
    np.testing.assert_array_equal(runs["noisy"].truth("vertical").disp_px,
                                  runs["clean"].truth("vertical").disp_px)
    assert runs["noisy"].scene.imperfections.sensor_noise == 2.0
