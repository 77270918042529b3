"""The reconstruction's figures on a fixed layout: the same panels, each with its labels
inside the figure and clear of the other panels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.reconstruct import figures
from fslab.reconstruct.fcd import REASONS

X_MM = np.linspace(-50.0, 50.0, 40)
Y_MM = np.linspace(-40.0, 40.0, 30)
# heights near 20.5 mm that vary in the fourth decimal: the longest tick labels a section
# of a flat region draws (20.4891), the widest the margins must hold
TRUE_MM = 20.0 + 0.489 * np.cos(2 * np.pi * X_MM / 20.0)[None, :] + 0 * Y_MM[:, None]
REC_MM = TRUE_MM + 1e-4 * np.sin(Y_MM)[:, None]
#: Error amplitudes (mm) whose colour bars write the widest tick labels the right margin
#: must hold: a tenth of a micrometre to centimetres (a few tenths of a micrometre
#: ticked in plain decimals wrote "-0.00025" past the figure's edge).
ERROR_AMPLITUDES_MM = (2.5e-4, 0.05, 4e3)


@pytest.fixture
def drawn(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    """The figures :func:`figures._save` writes, kept to look at."""
    seen: list[Any] = []
    save = figures._save

    def spy(fig: Any, path: Any, dpi: int) -> Path:
        out = save(fig, path, dpi)
        seen.append(fig)
        return out

    monkeypatch.setattr(figures, "_save", spy)
    return seen


def _titles(fig: Any) -> list[str]:
    return [ax.get_title() for ax in fig.axes if ax.get_label() != "<colorbar>"
            and ax.axison]


def _check_layout(fig: Any) -> None:
    """Every panel (labels, ticks, title, colour bar) within the figure; the panels'
    boxes do not overlap one another."""
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    boxes = []
    for ax in fig.axes:
        if not ax.axison:
            continue
        b = ax.get_tightbbox(renderer)
        # a pixel of slack: the box is rounded to whole pixels
        assert b.x0 >= box.x0 - 1 and b.y0 >= box.y0 - 1, ax.get_title()
        assert b.x1 <= box.x1 + 1 and b.y1 <= box.y1 + 1, ax.get_title()
        if ax.get_label() != "<colorbar>":
            boxes.append((ax.get_title(), b))
    for i, (na, a) in enumerate(boxes):
        for nb, b in boxes[i + 1:]:
            assert not a.overlaps(b), (na, nb)
    if fig._suptitle is not None:
        top = fig._suptitle.get_window_extent(renderer)
        assert all(top.y0 >= b.y1 - 1 for _, b in boxes), "the title over the panels"


@pytest.mark.parametrize("amplitude_mm", ERROR_AMPLITUDES_MM)
def test_error_maps_keep_their_colour_bars_inside(tmp_path: Path, drawn: list[Any],
                                                  amplitude_mm: float) -> None:
    rec = TRUE_MM + amplitude_mm * np.sin(Y_MM)[:, None]
    figures.plot_height_and_error(rec, TRUE_MM, X_MM, Y_MM, tmp_path / "height_error.png",
                                  title="OrX")
    _check_layout(drawn[0])


def test_profiles_and_maps(tmp_path: Path, drawn: list[Any]) -> None:
    figures.plot_profiles(REC_MM, TRUE_MM, X_MM, Y_MM, tmp_path / "profiles.png", title="OrX")
    figures.plot_height_and_error(REC_MM, TRUE_MM, X_MM, Y_MM, tmp_path / "height_error.png",
                                  title="OrX")
    profiles, maps = drawn
    assert [t.split(" (")[0] for t in _titles(profiles)] == ["X0", "Y0", "meanX0", "meanY0"]
    assert _titles(maps) == ["reconstructed h", "exact h", "error (rec − exact)"]
    assert sum(ax.get_label() == "<colorbar>" for ax in maps.axes) == 3
    for fig in drawn:
        assert fig.get_layout_engine() is None  # the fixed layout: nothing measured anew
        _check_layout(fig)
    assert (tmp_path / "profiles.png").stat().st_size > 10_000


def test_quality_figures(tmp_path: Path, drawn: list[Any]) -> None:
    x_px, y_px = np.arange(0, 1024, 14.0), np.arange(0, 1024, 14.0)
    shape = (y_px.size, x_px.size)
    rng = np.random.default_rng(0)
    reason = rng.integers(0, len(REASONS), shape).astype(np.uint8)
    figures.plot_engine_quality(
        [("vertical", x_px, y_px, {"modulation": rng.random(shape), "reason": reason},
          reason == 0)], tmp_path / "quality.png", categories={"reason": REASONS},
        title="FS-SS fcd quality")
    figures.plot_piv_quality([("vertical", x_px, y_px, 1 + rng.random(shape),
                               rng.random(shape) < 0.01, 0.02)], tmp_path / "piv.png",
                             title="FS-SS PIV quality")
    uv = rng.random((50, 2)) * 1024
    figures.plot_calibration_residuals(
        [("vertical", uv, 0.01 * rng.standard_normal((50, 2)), np.arange(50) % 3,
          (1024, 1024))], tmp_path / "calibration.png", title="Calibration residuals")
    fcd_quality, piv_quality, calibration = drawn
    assert _titles(fcd_quality) == ["camera vertical: valid "
                                    f"{100 * (reason == 0).mean():.1f} % of {reason.size}",
                                    "camera vertical: modulation", "camera vertical: reason"]
    assert _titles(piv_quality) == ["camera vertical: peak ratio, calibration 0.020 px RMS"]
    assert _titles(calibration)[0].startswith("camera vertical: ")
    for fig in drawn:
        _check_layout(fig)
