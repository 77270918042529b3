"""The per-pixel engines' shared tools: the midpoint resampling onto a grid and the
local statistics of the mismatch test."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fslab.reconstruct.displacements import (
    FFT_BLUR_SIGMA_PX,
    _blur,
    grid_lines,
    on_grid,
    to_midpoints,
)


def test_midpoints_on_a_grid_are_the_per_pixel_ones_there() -> None:
    ny, nx = 96, 128
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float32)
    u = (1.5 * np.sin(2 * np.pi * x / 50)).astype(np.float32)
    w = (0.7 * np.cos(2 * np.pi * y / 40)).astype(np.float32)
    good = np.ones((ny, nx), bool)
    good[40:44, 60:70] = False
    every = to_midpoints(u, w, good, at="measurement")
    rows, cols = grid_lines((ny, nx), 5)
    assert rows[0] == (ny - 1) % 5 // 2 and cols[0] == (nx - 1) % 5 // 2  # centred
    stepped = to_midpoints(u, w, good, at="measurement", step_px=5)
    at = np.ix_(rows, cols)
    for a, b in zip(every, stepped, strict=True):
        assert b.shape == (rows.size, cols.size)
        np.testing.assert_allclose(b, a[at], atol=2e-4)  # CONVERGED_PX, to float32
    grid = on_grid(*stepped, (rows, cols))
    assert np.isnan(grid["u_px"][~grid["valid"]]).all() and not grid["valid"].all()
    np.testing.assert_array_equal(grid["x_px"], cols)


@pytest.mark.parametrize("sigma", [FFT_BLUR_SIGMA_PX + 1, 41.0])
def test_a_wide_blur_in_fourier_space_is_opencvs(sigma: float) -> None:
    rng = np.random.default_rng(0)
    a = rng.random((300, 260)).astype(np.float32)
    a[:, :80] += 2.0  # an edge, and the mirrored borders
    ref = cv2.GaussianBlur(a, (0, 0), sigmaX=sigma, sigmaY=sigma,
                           borderType=cv2.BORDER_REFLECT)
    # OpenCV truncates its kernel at 4 sigma (a tail of 6e-5); float32 round-off
    assert np.abs(_blur(a, sigma) - ref).max() < 3e-4 * float(a.std())
