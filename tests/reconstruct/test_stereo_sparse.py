"""Stereo heights from too few pseudo vectors: no height, and no numpy warning."""

from __future__ import annotations

import warnings

import numpy as np

from fslab.reconstruct.calibration import ExactMapping
from fslab.reconstruct.stereo import StereoStack, pseudo_vectors, stereo_heights
from tests.reconstruct.test_stereo import _camera, _field_for


def test_too_few_vectors_for_a_height_give_nan_without_a_warning() -> None:
    maps = [ExactMapping(_camera(-10.0)), ExactMapping(_camera(12.0))]
    disp = np.array([0.0, 0.0, 3.0])
    x = np.linspace(-0.8, 0.8, 9)
    pv = pseudo_vectors(maps, [_field_for(mp, disp) for mp in maps], x, x)
    mask = np.zeros(pv.valid.shape, dtype=bool)
    mask[4, 3:6] = True  # 3 points: fewer than the 4 a cubic resampling needs
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "Mean of empty slice" was one
        out = stereo_heights(pv, StereoStack(1.49), mask=mask)
    assert np.isnan(out["dz"]).all() and np.isnan(out["slope"]).all()
    # the same vectors, all of them, taken where they are: heights
    full = stereo_heights(pv, StereoStack(1.49), register=False)
    assert np.isfinite(full["slope"]).any() and np.isfinite(full["dz"]).any()
