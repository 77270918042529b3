"""quality.png: the PIV's peak ratios on a finite colour scale, infinite ones said."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.reconstruct import figures


def test_infinite_peak_ratios_get_the_top_colour_and_no_warning(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Windows with no second peak (ratio inf, as small windows at 256 px give) must not
    stretch the colour scale to infinity, nor leak a numpy warning."""
    seen: list[dict[str, Any]] = []
    draw = figures._vector_map

    def spy(fig: Any, ax: Any, x: Any, y: Any, data: Any, *args: Any, **kw: Any) -> None:
        seen.append({"data": np.array(data), **kw})
        draw(fig, ax, x, y, data, *args, **kw)

    monkeypatch.setattr(figures, "_vector_map", spy)
    rng = np.random.default_rng(3)
    ratio = 1.0 + rng.gamma(2.0, 1.0, (12, 16))
    ratio[0, :5] = np.inf
    ratio[3, 3] = np.nan  # no vector there
    replaced = np.zeros(ratio.shape, dtype=bool)
    replaced[5, 5] = True
    x, y = np.arange(16) * 8.0, np.arange(12) * 8.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        figures.plot_piv_quality([("vertical", x, y, ratio, replaced, None),
                                  ("all_inf", x, y, np.full_like(ratio, np.inf), replaced, 0.1)],
                                 tmp_path / "quality.png")
    assert (tmp_path / "quality.png").stat().st_size > 0
    first, second = seen
    top = float(np.percentile(ratio[np.isfinite(ratio)], 99))
    assert first["lim"] == (1.0, top)  # from the finite ratios
    assert np.all(first["data"][0, :5] == top)  # the infinite ones in the top colour
    assert np.isnan(first["data"][3, 3])
    assert "5 with no second peak: top colour" in first["label"]
    assert np.all(np.isfinite(second["data"])) and "192 with no second peak" in second["label"]
