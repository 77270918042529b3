"""fluidimage as a PIV peer: its sign and axis conventions, and its accuracy on a known field.

The pairs are exact Gaussian-dot renders (:mod:`fslab.benchmarks.synthetic`) of at
most 256 px, so the module runs in a few seconds; it is skipped where fluidimage
is not installed.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from fslab.benchmarks import synthetic as syn
from fslab.benchmarks.peer_fluidimage import fluidimage_raw, fluidimage_signs, run_fluidimage

pytest.importorskip("fluidimage")

FloatArray = npt.NDArray[np.float64]


def _wave(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The field of ``peer_piv``'s benchmark: u = 3 sin(2 pi x / 256), v = 1.5 cos(2 pi y / 256)."""
    k = 2 * np.pi / 256.0
    return 3.0 * np.sin(k * x), 1.5 * np.cos(k * y)


def test_whole_pixel_shift_is_along_columns_and_rows_and_positive() -> None:
    assert fluidimage_signs() == (1.0, 1.0)
    rng = np.random.default_rng(4)
    a = rng.random((128, 128))
    b = np.roll(a, (-1, 2), axis=(0, 1))  # -1 row, +2 columns
    x, y, u, v, extra = fluidimage_raw(a, b, [32, 16], 0.5)
    assert u.shape == v.shape == x.shape == y.shape and extra["passes"] == 2
    assert extra["windows_px"] == [32, 16]
    assert np.all(np.diff(x, axis=1) > 0) and np.all(np.diff(y, axis=0) > 0)
    assert np.nanmedian(u) == pytest.approx(2.0, abs=0.05)
    assert np.nanmedian(v) == pytest.approx(-1.0, abs=0.05)


@pytest.mark.parametrize("shift", [(0.3, -1.7), (1.2, -0.4)])
def test_sub_pixel_shift(shift: tuple[float, float]) -> None:
    a, b = syn.make_pair((192, 192), syn.uniform(*shift), rng=np.random.default_rng(0),
                         max_displacement_px=4.0)
    _, _, u, v, _ = fluidimage_raw(a, b, [64, 32, 16], 0.5)
    # Measured median errors on these two shifts over seeds 0-4: 0.026-0.072 px (its window
    # offset leaves the last residual slightly pulled toward the whole-pixel offset); a sign
    # or axis mistake would be off by 0.6 px or more.
    assert np.median(u) == pytest.approx(shift[0], abs=0.1)
    assert np.median(v) == pytest.approx(shift[1], abs=0.1)


def test_rms_on_a_known_wave_field() -> None:
    a, b = syn.make_pair((256, 256), _wave, rng=np.random.default_rng(1), density=0.06,
                         sigma_px=0.9, max_displacement_px=8.0)
    r = run_fluidimage(a, b, [64, 32, 16], 0.5, _wave, repeat=1)
    assert r["passes"] == 3 and r["n_vectors"] == 31 * 31 and r["n_scored"] == r["n_vectors"]
    assert r["seconds"] > 0 and r["vectors_per_s"] > 0
    # Its x, y are k * step + n / 2, half a pixel past the window centre: scored at the
    # window centre the RMS is lower by 0.004-0.006 px on every seed 0-4.
    assert r["scored_at"].startswith("window centre")
    # Measured RMS over seeds 0-4: 0.137-0.146 px for the final field, 0.140-0.150 px for
    # the last pass's own vectors (0.21-0.22 px with fluidimage's default 2d_gaussian2 fit;
    # OpenPIV's windef, which deforms the images, 0.06 px on seeds 1 and 3). The bound is
    # 1.35x the worst of them.
    assert r["rms_px"] < 0.2
    assert r["raw_last_pass"]["rms_px"] < 0.2
