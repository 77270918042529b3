"""The image cache: an image is rendered once per recipe and handed back bit for bit."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from fslab.render.image_cache import ARRAY_FOLDER, ImageCache, recipe_key
from fslab.render.run import IMPERFECTIONS_IN_RECIPE, render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import ImageTiming, load_run
from fslab.sections import Imperfections
from tests.render._scenes import small_scene_dict

IMAGES = ["calib_z0", "reference", "flat_reference", "measurement"]
CAMERAS = ["vertical", "right"]


def _scene(amplitude_mm: float = 0.3, **sections: dict[str, object]):
    data = small_scene_dict({"kind": "cosine", "mean_height_mm": 10.0,
                             "amplitude_mm": amplitude_mm, "wavelength_mm": 10.0},
                            resolution=96)
    for name, values in sections.items():
        data[name] = {**data.get(name, {}), **values}
    return scene_from_dict(data)


def _render(scene, out: Path, cache: ImageCache | None) -> Mapping[str, ImageTiming]:
    render_run(scene, out, cameras=CAMERAS, images=IMAGES, progress=False, previews=False,
               check_mesh=False, image_cache=cache)
    return load_run(out).manifest.timings.images


def _cached(timings: Mapping[str, ImageTiming]) -> set[str]:
    return {name for name, t in timings.items() if t.cached}


def test_reused_images_are_bit_identical_to_rendered_ones(tmp_path: Path) -> None:
    cache = ImageCache(tmp_path / "cache")
    plain = _render(_scene(), tmp_path / "plain", None)
    first = _render(_scene(), tmp_path / "first", cache)
    again = _render(_scene(), tmp_path / "again", ImageCache(tmp_path / "cache"))
    assert not _cached(plain) and not _cached(first)
    assert _cached(again) == set(plain)  # every image of the same scene: 2 cameras x 4
    assert cache.misses == len(plain) and cache.hits == 0
    a, c = load_run(tmp_path / "plain"), load_run(tmp_path / "again")
    for cam in CAMERAS:
        for name in IMAGES:
            assert np.array_equal(a.image(cam, name), c.image(cam, name)), f"{cam}/{name}"
    entry = json.loads(next((tmp_path / "cache").glob("*.json")).read_text())
    assert {"camera", "backdrop", "interface", "render", "degrade"} <= set(entry)


def test_only_images_with_the_same_recipe_are_shared(tmp_path: Path) -> None:
    cache = ImageCache(tmp_path / "cache")
    _render(_scene(), tmp_path / "a", cache)
    # another wave: the images that do not look through it are the same images
    other = _cached(_render(_scene(amplitude_mm=0.5), tmp_path / "b", cache))
    assert {f"{c}/{n}" for c in CAMERAS for n in ("calib_z0", "reference")} <= other
    assert not {f"{c}/measurement" for c in CAMERAS} & other
    # blur changes every image; so does the number of samples
    assert not _cached(_render(_scene(imperfections={"blur_px": 0.7}), tmp_path / "c", cache))
    assert not _cached(_render(_scene(render={"spp": 2}), tmp_path / "d", cache))


def test_every_imperfection_has_a_place_in_the_recipe() -> None:
    assert set(IMPERFECTIONS_IN_RECIPE) == {f.name for f in dataclasses.fields(Imperfections)}


def test_the_key_follows_the_recipe_and_not_its_order() -> None:
    a = recipe_key({"camera": {"fx_px": 1.0, "cx_px": 2.0}, "stream": None})
    assert a == recipe_key({"stream": None, "camera": {"cx_px": 2.0, "fx_px": 1.0}})
    assert a != recipe_key({"camera": {"fx_px": 1.0 + 1e-15, "cx_px": 2.0}, "stream": None})
    assert len(a) == 32


def test_a_damaged_entry_is_rendered_again(tmp_path: Path) -> None:
    cache = ImageCache(tmp_path)
    image = np.arange(12, dtype=np.float32).reshape(3, 4)
    cache.store("k" * 32, image, None, {"what": "test"})
    hit = cache.load("k" * 32)
    assert hit is not None and np.array_equal(hit.image, image) and hit.dn is None
    (tmp_path / f"{'k' * 32}.npz").write_bytes(b"not an npz")
    assert cache.load("k" * 32) is None
    assert (cache.hits, cache.misses) == (1, 1)


def test_rasters_and_flat_traces_are_kept_and_reused_bit_for_bit(tmp_path: Path) -> None:
    cache = ImageCache(tmp_path / "cache")
    _render(_scene(), tmp_path / "a", cache)
    timings = load_run(tmp_path / "a").manifest.timings
    assert timings.rasters.keys() == {"pattern", "target"}
    assert timings.flat_traces.keys() == set(CAMERAS)
    # 2 rasters, the flat trace's landing and displacement of each camera, and the five
    # numbers of the mesh error of each interface (the wave's and the flat reference's)
    arrays = tmp_path / "cache" / ARRAY_FOLDER
    assert _kinds(arrays) == {"raster": 2, "flat_trace": 2 * len(CAMERAS), "mesh_error": 10}
    # another wave of the same mean height: its measurement is new, rendered from the kept
    # pattern raster, and its truth takes the flat reference's trace from the cache
    _render(_scene(amplitude_mm=0.5), tmp_path / "b", cache)
    timings = load_run(tmp_path / "b").manifest.timings
    assert timings.rasters.keys() == {"pattern"} and timings.rasters["pattern"].cached
    assert all(t.cached for t in timings.flat_traces.values())
    _render(_scene(amplitude_mm=0.5), tmp_path / "plain", None)
    b, plain = load_run(tmp_path / "b"), load_run(tmp_path / "plain")
    for cam in CAMERAS:
        assert np.array_equal(b.image(cam, "measurement"), plain.image(cam, "measurement")), cam
        for name in ("landing_flatref_mm", "disp_flatref_px", "landing_mm", "disp_px"):
            assert np.array_equal(getattr(b.truth(cam), name), getattr(plain.truth(cam), name),
                                  equal_nan=True), f"{cam} {name}"
    # a damaged entry is made again
    for npy in arrays.glob("*.npy"):
        npy.write_bytes(b"not an array")
    _render(_scene(amplitude_mm=0.7), tmp_path / "c", cache)
    timings = load_run(tmp_path / "c").manifest.timings
    assert not timings.rasters["pattern"].cached
    assert not any(t.cached for t in timings.flat_traces.values())
    # good again: the pattern's raster, each camera's flat trace, and both interfaces'
    # mesh errors (the new wave's and the flat reference's, whose entry was damaged)
    assert sum(cache.load_array(f.stem) is not None for f in arrays.glob("*.npy")) == (
        1 + 2 * 2 + 2 * 5)


def _kinds(arrays: Path) -> dict[str, int]:
    """How many arrays of each kind of recipe the folder holds."""
    out: dict[str, int] = {}
    for entry in arrays.glob("*.json"):
        kind = next(k for k in json.loads(entry.read_text()) if k != "array")
        out[kind] = out.get(kind, 0) + 1
    return out


def test_mesh_checks_are_kept_for_the_same_meshes_and_the_same_cameras(tmp_path: Path) -> None:
    def checked(amplitude_mm: float, out: str, cache: ImageCache | None):
        render_run(_scene(amplitude_mm), tmp_path / out, cameras=CAMERAS, images=IMAGES,
                   progress=False, previews=False, image_cache=cache)
        manifest = load_run(tmp_path / out).manifest
        return manifest.mesh_check, manifest.mesh

    cache = ImageCache(tmp_path / "cache")
    plain = checked(0.3, "plain", None)
    assert checked(0.3, "first", cache) == plain
    arrays = tmp_path / "cache" / ARRAY_FOLDER
    kept = _kinds(arrays)
    assert kept["mesh_check"] == 8 * len(CAMERAS)  # the check's eight numbers per camera
    assert checked(0.3, "again", cache) == plain and _kinds(arrays) == kept
    # another wave: its own meshes, checked anew, not the first wave's numbers
    other = checked(0.5, "other", cache)
    assert other == checked(0.5, "other_plain", None) and other != plain
    assert _kinds(arrays)["mesh_check"] == 2 * 8 * len(CAMERAS)


@pytest.mark.parametrize("mode", ["geometric", "physical"])
def test_noise_streams_enter_the_recipe_where_noise_does(tmp_path: Path, mode: str) -> None:
    scene = _scene(render={"mode": mode, "spp": 2})
    timings = _render(scene, tmp_path / "run", ImageCache(tmp_path / "cache"))
    recipes = [json.loads(p.read_text()) for p in (tmp_path / "cache").glob("*.json")]
    assert len(recipes) == len(timings)
    streams = {r["stream"] for r in recipes}
    if mode == "geometric":  # noise-free: the image does not depend on its stream
        assert streams == {None}
    else:  # each image its own stream
        assert None not in streams and len(streams) == len(timings)


@pytest.mark.parametrize("mode", ["geometric", "physical"])
def test_interpolated_sampling_enters_the_recipe_of_images_through_an_interface(
        tmp_path: Path, mode: str) -> None:
    from fslab.render.tracer import LANDING_TOLERANCE_PX, MIN_INTERPOLATED_SPP

    for spp in (MIN_INTERPOLATED_SPP, MIN_INTERPOLATED_SPP // 2):
        cache = tmp_path / f"cache{spp}"
        _render(_scene(render={"mode": mode, "spp": spp}), tmp_path / f"run{spp}",
                ImageCache(cache))
        recipes = [json.loads(p.read_text()) for p in cache.glob("*.json")]
        through = [r["interface"] for r in recipes if r["interface"] is not None]
        assert len(through) == 2 * len(CAMERAS)  # flat_reference and measurement
        # geometric mode at enough samples interpolates the samples' landing points, the path
        # tracer does not; the other images keep the recipe (and key) they had
        tolerances = {i.get("landing_tolerance_px") for i in through}
        interpolated = mode == "geometric" and spp >= MIN_INTERPOLATED_SPP
        assert tolerances == ({LANDING_TOLERANCE_PX} if interpolated else {None})
        assert all("landing_tolerance_px" not in json.dumps(r) for r in recipes
                   if r["interface"] is None)
