"""A camera's scale from the period of a checkerboard in its image.

The boards are box-filtered (8 x 8 samples a pixel) checkerboards of a known period
in px, turned and shifted off the pixel grid, with 2 % noise: the scale must be the
period's to 0.1 %. The estimate is the carriers' phase advance across the image
(about N = 256 / 11 = 23 periods at the test's size): 0.1 % is a phase error of
2 pi N 0.001 = 0.14 rad accumulated over the image, several times what the
estimate shows on these boards (under 0.01 %, see ``MIN_PERIOD_PX``).
"""

from __future__ import annotations

import numpy as np
import pytest

from fslab.reconstruct.backdrop_scale import MIN_PERIOD_PX, checkerboard_scale
from tests.reconstruct._boards import board

#: Relative scale error allowed: see the module docstring.
SCALE_TOLERANCE = 1e-3


@pytest.mark.parametrize(("period_px", "angle_deg"),
                         [(MIN_PERIOD_PX, 0.0), (11.3, 7.0), (17.0, -20.0), (24.0, 30.0)])
def test_scale_of_a_known_board(period_px: float, angle_deg: float) -> None:
    period_mm = 2.2
    found = checkerboard_scale(board(256, period_px, angle_deg), period_mm)
    expected = period_px / period_mm
    assert abs(found.px_per_mm / expected - 1) < SCALE_TOLERANCE, found
    # the board's turn: a fraction of a degree on 256 px (the sides' directions)
    assert abs(found.sides_deg - angle_deg) < 0.05, found
    assert abs(found.anisotropy_pct) < 100 * SCALE_TOLERANCE, found


def test_a_board_seen_askew_has_two_periods() -> None:
    found = checkerboard_scale(board(256, 12.0, 0.0, stretch=1.03), 1.0)
    assert abs(found.period_px[0] / 12.0 - 1) < SCALE_TOLERANCE, found
    assert abs(found.period_px[1] / (12.0 * 1.03) - 1) < SCALE_TOLERANCE, found
    assert abs(found.anisotropy_pct - 100 * (1 / 1.03 - 1)) < 0.1, found


def test_random_dots_have_no_period(rng: np.random.Generator) -> None:
    dots = rng.random((128, 128))
    with pytest.raises(ValueError, match="no periodic backdrop"):
        checkerboard_scale(dots, 2.0)
    with pytest.raises(ValueError, match="period_mm=0"):
        checkerboard_scale(board(64, 10.0, 0.0), 0)
