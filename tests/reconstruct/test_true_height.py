"""The exact height where the scoring needs it: the spline through the truth's samples."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from fslab.reconstruct.truth import true_height
from fslab.rundir import HeightTruth


def _run(x: np.ndarray, y: np.ndarray, h: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(height_truth=lambda: HeightTruth(x, y, h))


def test_the_spline_passes_through_the_samples_and_reproduces_cubics() -> None:
    x = np.linspace(-3.0, 3.0, 61)
    y = np.linspace(-2.0, 2.0, 41)
    yy, xx = np.meshgrid(y, x, indexing="ij")

    def cubic(x_mm: np.ndarray, y_mm: np.ndarray) -> np.ndarray:
        return 0.02 * x_mm**3 - 0.05 * x_mm * y_mm**2 + 0.3 * y_mm + 20.0

    run = _run(x, y, cubic(xx, yy))
    # at the samples: the samples, to round-off
    assert np.abs(true_height(run, x[::7], y[::5]) - cubic(xx, yy)[::5, ::7]).max() < 1e-12
    # between them: a not-a-knot cubic spline is exact for a cubic
    xq, yq = np.linspace(-2.95, 2.93, 17), np.linspace(-1.97, 1.99, 13)
    yyq, xxq = np.meshgrid(yq, xq, indexing="ij")
    assert np.abs(true_height(run, xq, yq) - cubic(xxq, yyq)).max() < 1e-12


def test_outside_the_samples_is_nan() -> None:
    x = np.linspace(0.0, 1.0, 11)
    run = _run(x, x, np.ones((11, 11)))
    out = true_height(run, np.array([-0.1, 0.5, 1.2]), np.array([0.5, 1.01]))
    assert np.isnan(out[1]).all() and np.isnan(out[:, [0, 2]]).all()
    assert out[0, 1] == 1.0
