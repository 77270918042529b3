"""Scene files: loading, defaults, overrides and one-line errors for bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fslab.render.scene import apply_overrides, load_scene, scene_from_dict
from tests.render._scenes import small_scene_dict

SCENES = sorted((Path(__file__).resolve().parents[2] / "scenes").glob("*.toml"))


@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_shipped_scenes_load(path: Path) -> None:
    scene = load_scene(path)
    assert scene.name == path.stem
    assert set(scene.cameras.camera_angles()) == {"vertical", "left", "right"}
    d = scene.to_dict()
    assert d["interface"]["kind"] == scene.interface.kind


def test_thesis_defaults() -> None:
    scene = load_scene(Path(SCENES[0]).parent / "plexiglas_wave_orx.toml")
    cams = scene.cameras
    assert cams.distance_mm == 1600 and cams.focal_length_mm == 200
    assert cams.resolution_px == 2048
    # 7.4 um pixels at 1600 mm with f = 200 mm: ~0.052 mm/px (thesis calibration: 0.0532)
    assert cams.mm_per_px == pytest.approx(0.0518, abs=5e-4)
    assert scene.calibration.shift_mm == 1.87
    assert scene.pattern.density == 0.40 and scene.pattern.dot_diameter_mm == 0.2


def test_target_planes_span_the_layer_unless_the_scene_sets_them() -> None:
    from fslab.render.scene import DEFAULT_PLANES

    path = Path(SCENES[0]).parent / "plexiglas_wave_orx.toml"
    wave = load_scene(path, overrides=["interface.mean_height_mm=16",
                                       "interface.amplitude_mm=0.6"])
    # from the pattern to the crest (16.6 mm) rounded up to a whole mm
    assert wave.calibration.plane_heights_mm == tuple(np.linspace(0.0, 17.0, DEFAULT_PLANES))
    shift = load_scene(path, overrides=["calibration.shift_mm=1.87"])
    assert shift.calibration.plane_heights_mm == (0.0, 1.87)
    given = load_scene(path, overrides=["calibration.planes_mm=[0, 2, 4, 6]"])
    assert given.calibration.plane_heights_mm == (0.0, 2.0, 4.0, 6.0)
    # a target without markers is indexed from one hand-given point on every plane: the
    # thesis's two close planes, where the origin dot moves less than half a pitch
    unmarked = load_scene(path, overrides=["calibration.markers=none"])
    assert unmarked.calibration.plane_heights_mm == (0.0, unmarked.calibration.shift_mm)


def test_resolution_keeps_field_of_view() -> None:
    scene = load_scene(Path(SCENES[0]).parent / "plexiglas_wave_orx.toml", resolution_px=512)
    assert scene.cameras.resolution_px == 512
    assert scene.cameras.mm_per_px * 512 == pytest.approx(0.0518 * 2048, rel=1e-2)


def test_set_override_is_validated() -> None:
    base = small_scene_dict({"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.5,
                             "wavelength_mm": 20.0})
    data = apply_overrides(base, ["interface.mean_height_mm=12", "stack.index=1.33",
                                  "cameras.stereo_angles_deg=[-5, 5]"])
    scene = scene_from_dict(data)
    assert scene.interface.mean_height_mm == 12.0
    assert scene.stack.index == 1.33
    assert scene.cameras.stereo_angles_deg == (-5.0, 5.0)
    assert base["interface"]["mean_height_mm"] == 10.0  # the input is not mutated


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (["stack.index=0.8"], r"stack\.index=0\.8 .*1 <= n <= 4"),
        (["interface.height_mm=-2"], r"height_mm"),
        (["interface.height_mm=0.01"], r"pierces the slab bottom"),
        (["stack.thickness_mm=3"], r"stack\.thickness_mm: unknown field"),
        (["cameras.pixel_pitch_um=200"], r"camera 'vertical' does not see the pattern"),
        (["cameras.distance_mm=100", "cameras.focal_length_mm=20",
          "interface.height_mm=150"], r"not above the interface|distance_mm"),
        (["render.mode=\"fancy\""], r"render\.mode"),
        (["cameras.resolution_px=3"], r"resolution_px"),
        (["bogus=1"], r"bogus: unknown scene section"),
        (["imperfections.lens_distortion={right = [1e5, 0]}"],
         r"lens_distortion\.right=\[100000, 0\] is out of range: .* at the sensor's corner"),
        (["imperfections.lens_distortion={right = [0.1]}"], r"must be \[k1, k2\]"),
        (["imperfections.lens_distortion={middle = [0.1, 0]}"], r"middle: no such camera"),
        (["imperfections.lens_distortion={right = [0.1, 0]}", "render.mode=\"physical\""],
         r"geometric mode only"),
        (["imperfections.sensor_noise=1", "render.mode=\"physical\""],
         r"sensor_noise: physical mode digitises"),
        (["imperfections.blur_px=-1"], r"blur_px=-1 .*out of range"),
        (["imperfections.interface_tilt_deg=[6, 0]"], r"interface_tilt_deg.* out of range"),
        (["imperfections.interface_tilt_deg=0.1"], r"interface_tilt_deg=0.1 is invalid"),
        (["imperfections.pattern_dot_gain_pct=60"], r"pattern_dot_gain_pct=60 .*out of range"),
        (["imperfections.backlight_falloff_pct=-5"], r"backlight_falloff_pct=-5 .*out of range"),
        (["imperfections.sensor_bits=9"], r"sensor_bits=9 is out of range: must be 0 \(off\)"),
        (["imperfections.sensor_bits=8", "render.mode=\"physical\""],
         r"sensor_bits: physical mode digitises"),
        (["imperfections.occluder_disc_mm=[1, 2]"],
         r"occluder_disc_mm=.1, 2. is invalid: must be three"),
        (["imperfections.print_contrast=1.5"], r"print_contrast=1.5 .*out of range"),
    ],
)
def test_bad_input_one_line_error(overrides: list[str], match: str) -> None:
    base = small_scene_dict({"kind": "flat", "height_mm": 5.0})
    with pytest.raises(ValueError, match=match) as info:
        scene_from_dict(apply_overrides(base, overrides))
    assert "\n" not in str(info.value)


def test_missing_interface_and_file() -> None:
    with pytest.raises(ValueError, match="interface"):
        scene_from_dict({"name": "x"})
    with pytest.raises(ValueError, match="not found"):
        load_scene("/nonexistent/scene.toml")
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        apply_overrides({}, ["novalue"])


def test_a_dot_gain_needs_dots() -> None:
    data = small_scene_dict({"kind": "flat", "height_mm": 5.0})
    data["pattern"] = {"kind": "checkerboard", "size_mm": [40.0, 40.0], "period_mm": 1.0}
    data["imperfections"] = {"pattern_dot_gain_pct": 5.0}
    with pytest.raises(ValueError, match=r"pattern of kind 'checkerboard' has no dots"):
        scene_from_dict(data)


def test_an_inclined_interface_is_what_the_images_see() -> None:
    base = small_scene_dict({"kind": "cosine", "mean_height_mm": 5.0, "amplitude_mm": 0.2,
                             "wavelength_mm": 10.0})
    level = scene_from_dict(base)
    scene = scene_from_dict(apply_overrides(base, ["imperfections.interface_tilt_deg=[1, -2]"]))
    surface = scene.frames[0]
    assert scene.interface == level.interface  # the designed surface, as recorded
    sx, sy = math.tan(math.radians(1.0)), math.tan(math.radians(-2.0))
    assert surface.height_mm(3.0, 4.0) == pytest.approx(
        float(level.interface.height_mm(3.0, 4.0)) + 3.0 * sx + 4.0 * sy)
    # the footprint's mean, the flat reference's level, stays
    assert scene.footprint_mean_mm == pytest.approx(level.footprint_mean_mm, abs=1e-12)
    lo, hi = scene.height_range_mm()
    assert hi - lo > level.height_range_mm()[1] - level.height_range_mm()[0]
    assert list(scene.to_dict()["imperfections"]["interface_tilt_deg"]) == [1.0, -2.0]
