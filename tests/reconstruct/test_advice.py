"""Defaults that follow the pixel size, and the warnings when a setting does not."""

from __future__ import annotations

import pytest

from fslab.reconstruct.advice import default_window, input_warnings
from fslab.resolution import (
    REFERENCE_MM_PER_PX,
    default_dot_mm,
    dot_warning,
    target_layout,
    window_px,
    window_warning,
)
from fslab.rundir import SceneRecord


def _scene(kind: str = "cosine", orientation: float = 90.0, dot_mm: float = 0.2) -> SceneRecord:
    iface = {"kind": kind, "mean_height_mm": 20.0, "amplitude_mm": 0.5,
             "wavelength_mm": 20.0, "orientation_deg": orientation}
    return SceneRecord.from_dict({"name": "s", "interface": iface,
                                  "pattern": {"kind": "random_dots", "dot_diameter_mm": dot_mm}})


def test_the_reference_camera_keeps_the_reference_windows_and_dots() -> None:
    assert default_dot_mm(REFERENCE_MM_PER_PX) == pytest.approx(0.2)
    assert default_window(_scene(orientation=90.0), REFERENCE_MM_PER_PX,
                          reference_px=(36, 50)) == (36, 50)  # OrY: short side along rows
    assert default_window(_scene(orientation=0.0), REFERENCE_MM_PER_PX,
                          reference_px=(36, 50)) == (50, 36)  # OrX: short side along columns
    assert default_window(_scene(kind="flat"), REFERENCE_MM_PER_PX) == (36, 36)
    assert input_warnings(_scene(), REFERENCE_MM_PER_PX, (36, 50)) == ()


@pytest.mark.parametrize("resolution, fsss, stereo", [
    (1024, (18, 25), (18, 18)), (512, (9, 12), (9, 9)), (256, (8, 8), (8, 8)),
])
def test_windows_keep_their_footprint_at_lower_resolution(resolution: int, fsss: tuple[int, int],
                                                          stereo: tuple[int, int]) -> None:
    mm_px = REFERENCE_MM_PER_PX * 2048 / resolution
    assert default_window(_scene(), mm_px, reference_px=(36, 50)) == fsss
    assert default_window(_scene(), mm_px) == stereo
    assert default_dot_mm(mm_px) == pytest.approx(0.2 * 2048 / resolution)


def test_windows_stay_short_against_a_short_wave() -> None:
    """A 6 mm wave at the reference camera: 0.093 wavelengths is 0.56 mm, 11 px."""
    assert window_px(36, REFERENCE_MM_PER_PX, wavelength_mm=6.0) == 11
    assert window_px(50, REFERENCE_MM_PER_PX) == 50  # across the wave: unchanged


def test_warnings_name_the_setting_and_what_would_work() -> None:
    w = dot_warning(0.2, 0.207)
    assert w is not None and w.startswith("pattern.dot_diameter_mm=0.2 mm is 0.97 px")
    assert "0.52 mm or more" in w
    assert dot_warning(0.8, 0.207) is None
    long = window_warning(36, 0.207, 20.0)
    assert long is not None and "0.37 of the 20 mm wavelength" in long
    assert "windows of 19 px or less" in long
    assert window_warning(9, 0.207, 20.0) is None and window_warning(36, 0.207, None) is None
    short_wave = window_warning(8, 0.553, 20.0)
    assert short_wave is not None and "render at a higher resolution" in short_wave
    both = input_warnings(_scene(dot_mm=0.2), 0.207, (36, 50))
    assert len(both) == 2 and both[0].startswith("pattern.dot_diameter_mm")


def test_target_layout_enlarges_unresolved_dots_and_keeps_the_grid_on_the_target() -> None:
    assert target_layout(1.0, 5.0, 23, 23, (120.0, 120.0), REFERENCE_MM_PER_PX) is None
    dot, pitch, rows, cols = target_layout(1.0, 5.0, 23, 23, (120.0, 120.0), 0.553)
    assert dot / 0.553 == pytest.approx(4.0, rel=1e-4)
    assert pitch > 2 * dot  # the origin marker dot is twice as large
    assert rows == cols and rows % 2 == 1 and (rows - 1) * pitch + 2 * dot <= 120.0
