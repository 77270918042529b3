"""The film's and the print's imperfections in rendered runs, against hand calculations.

One small flat scene (a 10 mm solid of n = 1.5 on the pattern, 192 px at 0.1 mm/px, the
vertical camera) rendered once as it is and once per imperfection, sharing one image cache.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.render import film
from fslab.render.image_cache import ImageCache
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.render.sensor import digitise
from fslab.rundir import load_run
from tests.render._scenes import small_scene_dict

IMAGES = ["reference", "flat_reference", "measurement"]
HEIGHT_MM = 10.0
RESOLUTION = 192

#: What each render sets in ``[imperfections]``.
CASES: dict[str, dict[str, Any]] = {
    "plain": {},
    "gain": {"measurement_gain_pct": -50.0, "measurement_gain_field_pct": 8.0,
             "measurement_gain_field_deg": 120.0},
    "shift": {"backdrop_shift_mm": [0.25, -0.13]},
    "whole_shift": {"backdrop_shift_mm": [0.5, 0.0]},
    "occluder": {"occluder_disc_mm": [1.0, -2.0, 1.5], "occluder_level": 0.3},
    "print": {"print_contrast": 0.6, "sensor_gamma": 1 / 2.2, "sensor_offset": 0.02,
              "sensor_bits": 8},
    "jpeg": {"jpeg_quality": 90},
}


def _scene(mode: str = "geometric", **imperfections: Any):
    data = small_scene_dict({"kind": "flat", "mean_height_mm": HEIGHT_MM}, resolution=RESOLUTION)
    data["imperfections"] = imperfections
    data["render"]["mode"] = mode
    return scene_from_dict(data)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    root = tmp_path_factory.mktemp("film")
    cache = ImageCache(root / "cache")
    out = {}
    for name, imperfections in CASES.items():
        render_run(_scene(**imperfections), root / name, cameras=["vertical"], images=IMAGES,
                   progress=False, previews=False, check_mesh=False, image_cache=cache)
        out[name] = load_run(root / name)
    return out


def _image(runs: dict[str, Any], case: str, name: str) -> np.ndarray:
    return np.asarray(runs[case].image("vertical", name), dtype=np.float64)


def _cached(runs: dict[str, Any], case: str) -> set[str]:
    timings = runs[case].manifest.timings["images"]
    return {k.split("/")[1] for k, t in timings.items() if t["cached"]}


def test_the_manifest_records_each_imperfection(runs: dict[str, Any]) -> None:
    for name, imperfections in CASES.items():
        recorded = runs[name].manifest.scene.imperfections
        assert recorded == _scene(**imperfections).imperfections, name
        assert recorded.active == bool(imperfections), name


def test_the_gain_multiplies_the_measurement_only(runs: dict[str, Any]) -> None:
    gain = film.gain_field((RESOLUTION, RESOLUTION), -50.0, 8.0, 120.0)
    assert gain is not None
    np.testing.assert_allclose(_image(runs, "gain", "measurement"),
                               _image(runs, "plain", "measurement") * gain, rtol=2e-7)
    for name in ("reference", "flat_reference"):  # the same images: taken from the cache
        np.testing.assert_array_equal(_image(runs, "gain", name), _image(runs, "plain", name))
    assert _cached(runs, "gain") == {"reference", "flat_reference"}


@pytest.mark.parametrize("case", ["shift", "whole_shift"])
def test_a_backdrop_shift_is_a_uniform_displacement_of_its_projection(
        runs: dict[str, Any], case: str) -> None:
    from fslab.reconstruct.piv import piv

    dx, dy = CASES[case]["backdrop_shift_mm"]
    scene = _scene()
    cam = scene.cameras.cameras(["vertical"])["vertical"]
    # a flat layer of thickness h and index n raises the pattern's image by h (1 - 1/n)
    # (paraxial), so the vertical camera at D sees it at f_px / (D - h (1 - 1/n)) px per mm
    # (1.0018 / 0.1 mm; over the view's 0.35 deg the paraxial scale holds to 1e-5); the
    # image's v axis runs against y
    n = scene.stack.index
    scale = cam.fx_px / (cam.centre_mm[2] - HEIGHT_MM * (1 - 1 / n))
    truth = runs[case].truth("vertical").landing_flatref_mm
    assert 1 / float(np.mean(np.diff(truth[RESOLUTION // 2, :, 0]))) == pytest.approx(
        scale, rel=1e-4)
    ref = _image(runs, case, "flat_reference")
    field = piv(ref, _image(runs, case, "measurement"))
    # the PIV's mean error on a uniform shift at 4 px dots and 4 samples per pixel: up to
    # 0.02 px on a fraction of a pixel (measured 0.008 and 0.018 px here), 0.001 px on whole
    # pixels
    assert float(np.median(field.u_px)) == pytest.approx(dx * scale, abs=0.03)
    assert float(np.median(field.v_px)) == pytest.approx(-dy * scale, abs=0.03)
    np.testing.assert_array_equal(ref, _image(runs, "plain", "flat_reference"))
    assert _cached(runs, case) == {"reference", "flat_reference"}


def test_an_occluder_hides_its_projection_at_its_level(runs: dict[str, Any]) -> None:
    x, y, r = CASES["occluder"]["occluder_disc_mm"]
    cam = _scene().cameras.cameras(["vertical"])["vertical"]
    seen, plain = _image(runs, "occluder", "measurement"), _image(runs, "plain", "measurement")
    centre = cam.project(np.array([[x, y, HEIGHT_MM]]))[0]
    r_px = r * cam.fx_px / (cam.centre_mm[2] - HEIGHT_MM)  # seen directly, in air
    v, u = np.indices(seen.shape)
    dist = np.hypot(u - centre[0], v - centre[1])
    np.testing.assert_allclose(seen[dist < r_px - 1], 0.3, rtol=1e-6)
    np.testing.assert_array_equal(seen[dist > r_px + 1], plain[dist > r_px + 1])
    hidden = (plain - seen) / (plain - 0.3)  # the covered fraction, where it can be read
    readable = np.abs(plain - 0.3) > 0.1
    # the disc's area (the part of it whose pixels can be read), to what the 4 x 4 samples
    # of its some 130 edge pixels allow, 1/8 of a pixel each: 2.3 % of its 700 px^2 at most,
    # partly cancelling (measured +0.07 %)
    assert float(np.where(readable, hidden, 0).sum()) == pytest.approx(
        math.pi * r_px**2 * readable[dist < r_px].mean(), rel=0.025)
    for name in ("reference", "flat_reference"):
        np.testing.assert_array_equal(_image(runs, "occluder", name), _image(runs, "plain", name))
    assert _cached(runs, "occluder") == {"reference", "flat_reference"}


def test_a_faint_print_through_a_gamma_and_8_bits(runs: dict[str, Any]) -> None:
    for name in IMAGES:
        plain = _image(runs, "plain", name)
        # the geometric image averages the print's transmission: linear in it
        printed = 1 - 0.6 * (1 - plain)
        want = digitise(0.02 + printed ** (1 / 2.2), 8) / 255
        got = _image(runs, "print", name)
        # float32 round-off can move a value across a level's edge: one level, rarely
        assert np.max(np.abs(got - want)) <= 1 / 255 + 1e-6
        assert np.mean(got != want.astype(np.float32)) < 0.01
    # a flat's measurement is its flat reference's image (the same recipe): from the cache
    assert _cached(runs, "print") == {"measurement"}


def test_jpeg_is_applied_to_every_image(runs: dict[str, Any]) -> None:
    for name in IMAGES:
        got = _image(runs, "jpeg", name)
        np.testing.assert_array_equal(got, film.jpeg(_image(runs, "plain", name), 90))
        assert not np.array_equal(got, digitise(_image(runs, "plain", name), 8) / 255)
    assert _cached(runs, "jpeg") == {"measurement"}


def test_physical_mode_takes_the_gain_before_its_sensor(tmp_path: Path) -> None:
    means = {}
    for gain in (0.0, -50.0):
        scene = _scene("physical", measurement_gain_pct=gain, sensor_gamma=1.0)
        render_run(scene, tmp_path / str(gain), cameras=["vertical"],
                   images=["reference", "measurement"], progress=False, previews=False,
                   check_mesh=False)
        run = load_run(tmp_path / str(gain))
        means[gain] = (float(np.mean(run.image("vertical", "measurement"))),
                       float(np.mean(run.image("vertical", "reference"))))
    # the same stream: the reference is the same image; the measurement half as bright, to
    # its shot noise over 16384 pixels (1e-4 of the mean)
    assert means[-50.0][1] == means[0.0][1]
    assert means[-50.0][0] / means[0.0][0] == pytest.approx(0.5, rel=1e-3)


def test_physical_mode_develops_its_digitised_image_and_paints_occluders(
        tmp_path: Path) -> None:
    """JPEG in physical mode: the sensor's image, through OpenCV's round trip, digitised
    again at the sensor's bits; an occluder at level 0.3 of full scale reads 0.3 there."""
    runs = {}
    for name, imperfections in (("plain", {}), ("jpeg", {"jpeg_quality": 90}),
                                ("occluder", CASES["occluder"])):
        render_run(_scene("physical", **imperfections), tmp_path / name, cameras=["vertical"],
                   images=["measurement"], progress=False, previews=False, check_mesh=False)
        runs[name] = load_run(tmp_path / name)
    bits = _scene().sensor.bit_depth
    plain = np.asarray(runs["plain"].image("vertical", "measurement"), dtype=np.float64)
    want = digitise(film.jpeg(plain, 90), bits) / (2**bits - 1)
    np.testing.assert_allclose(runs["jpeg"].image("vertical", "measurement"), want, rtol=1e-6)
    x, y, r = CASES["occluder"]["occluder_disc_mm"]
    cam = _scene().cameras.cameras(["vertical"])["vertical"]
    centre = cam.project(np.array([[x, y, HEIGHT_MM]]))[0]
    r_px = r * cam.fx_px / (cam.centre_mm[2] - HEIGHT_MM)
    v, u = np.indices(plain.shape)
    inside = np.hypot(u - centre[0], v - centre[1]) < r_px - 1
    seen = np.asarray(runs["occluder"].image("vertical", "measurement"), dtype=np.float64)
    # 0.3 of full scale is 0.3 * 20000 electrons: shot noise 0.0039 per pixel, 1.5e-4 over
    # the disc's 650 pixels; the 12-bit level 2.4e-4
    assert float(seen[inside].mean()) == pytest.approx(0.3, abs=1e-3)
    # outside, the same light: its own noise draws (Poisson sampling takes as many random
    # numbers as each pixel's mean asks), so the same mean to four standard errors
    outside = np.hypot(u - centre[0], v - centre[1]) > r_px + 1
    diff = seen[outside] - plain[outside]
    assert abs(float(diff.mean())) < 4 * float(diff.std()) / math.sqrt(diff.size)


def test_physical_mode_refuses_sensor_bits() -> None:
    with pytest.raises(ValueError, match=r"imperfections\.sensor_bits: physical mode"):
        _scene("physical", sensor_bits=8)


def test_each_film_field_changes_the_recipe_of_the_images_it_acts_on() -> None:
    """A changed film or print field never reuses a cached image: it is in the recipe of
    every image it acts on, and only there (the others stay cached)."""
    from fslab.render import jobs, recipe

    # each field, a value, and whether it acts on the reference images too
    fields: dict[str, tuple[Any, bool]] = {
        "measurement_gain_pct": (-50.0, False), "measurement_gain_field_pct": (3.0, False),
        "backdrop_shift_mm": ([0.05, 0.0], False), "sensor_gamma": (0.45, True),
        "sensor_offset": (0.02, True), "sensor_saturation": (0.9, True),
        "sensor_bits": (8, True), "jpeg_quality": (90, True),
        "occluder_disc_mm": ([0.0, 0.0, 2.0], False),
        "occluder_needle_mm": ([0.0, 1.0, 0.0, 5.0], False),
        "print_blur_mm": (0.05, True), "print_contrast": (0.7, True),
    }

    def keys(**imperfections: Any) -> dict[str, Any]:
        scene = _scene(**imperfections)
        out = {}
        for job in jobs.image_jobs(scene, ["reference", "measurement"]):
            out[job.name] = (recipe.film_recipe(scene, job),
                             recipe.backdrop_recipe(scene, "pattern"),
                             jobs.pattern_offset_mm(scene, job))
        return out

    plain = keys()
    assert plain["measurement"] == plain["reference"] == ({}, plain["reference"][1], (0.0, 0.0))
    for name, (value, everywhere) in fields.items():
        changed = keys(**{name: value})
        assert changed["measurement"] != plain["measurement"], name
        assert (changed["reference"] != plain["reference"]) == everywhere, name
    # the gain's direction with a gain field, and the occluders' level with an occluder
    base = {"measurement_gain_field_pct": 3.0, "occluder_disc_mm": [0.0, 0.0, 2.0]}
    for name, value in (("measurement_gain_field_deg", 90.0), ("occluder_level", 0.5)):
        assert keys(**base, **{name: value})["measurement"] != keys(**base)["measurement"]
    assert set(fields) | {"measurement_gain_field_deg", "occluder_level"} == {
        k for k, where in recipe.IMPERFECTIONS_IN_RECIPE.items()
        if where.startswith(("film", "backdrop offset", "backdrop print"))}
