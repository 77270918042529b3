"""The film's and the print's entries of the magnitudes table: off at 0, the named real
value at the plausible magnitude, a valid scene at every step between."""

from __future__ import annotations

import pytest

from fslab.benchmarks.budget import budget_specs, load_imperfections
from fslab.benchmarks.sweep import expand_cases
from fslab.render.scene import load_scene

#: Each entry, and what its plausible magnitude means in ``[imperfections]``.
AT_PLAUSIBLE = {
    "measurement_exposure": ("measurement_gain_pct", 50.0),
    "backlight_drift": ("measurement_gain_field_pct", 3.0),
    "backdrop_shift": ("backdrop_shift_mm", (0.05, 0.0)),
    "consumer_gamma": ("sensor_gamma", 1 / 2.2),
    "black_level": ("sensor_offset", 0.02),
    "saturation": ("sensor_saturation", 0.9),
    "quantisation": ("sensor_bits", 8),
    "jpeg": ("jpeg_quality", 90),
    "floating_disc": ("occluder_disc_mm", (15.0, 10.0, 2.0)),
    "needle": ("occluder_needle_mm", (-0.5, 0.5, -60.0, 0.0)),
    "print_blur": ("print_blur_mm", 0.05),
    "print_contrast": ("print_contrast", 0.9),
}


@pytest.mark.parametrize("name", sorted(AT_PLAUSIBLE))
def test_a_film_entry_is_off_at_zero_and_real_at_its_plausible_magnitude(name: str) -> None:
    entry = next(i for i in load_imperfections() if i.name == name)
    oat, _ = budget_specs("plexiglas_wave_orx", "fsss", [entry], n_mc=2)
    field, want = AT_PLAUSIBLE[name]
    seen = {}
    for case in expand_cases(oat):
        scene = load_scene(case.scene_path(), overrides=case.overrides, resolution_px=64)
        seen[case.params.get(name, 0.0)] = scene.imperfections
    assert not seen[0.0].active  # the baseline has none
    assert getattr(seen[entry.plausible], field) == pytest.approx(want)
    assert all(imp.active for v, imp in seen.items() if v)
