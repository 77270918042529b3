"""Synthetic checkerboards of a known period, shared by the backdrop-scale tests."""

from __future__ import annotations

import numpy as np


def board(n: int, period_px: float, angle_deg: float, *, stretch: float = 1.0,
          noise: float = 0.02, seed: int = 0,
          shift_px: tuple[float, float] = (0.3, 0.7)) -> np.ndarray:
    """A box-filtered checkerboard of ``period_px`` turned by ``angle_deg`` (v down)."""
    ss = 8
    o = (np.arange(n * ss) + 0.5) / ss - 0.5
    u, v = np.meshgrid(o, o)
    t = np.radians(angle_deg)
    # image (u, v) to board (x, y): turned by +angle counter-clockwise as seen (v down)
    x = np.cos(t) * u - np.sin(t) * v + shift_px[0]
    y = (np.sin(t) * u + np.cos(t) * v) / stretch + shift_px[1]
    half = period_px / 2
    light = (np.floor(x / half) + np.floor(y / half)) % 2 == 0
    img = 0.2 + 0.6 * light.reshape(n, ss, n, ss).mean(axis=(1, 3))
    return img + noise * np.random.default_rng(seed).standard_normal(img.shape)
