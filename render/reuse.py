"""An image from the image cache when its recipe was rendered before, else rendered and kept
there (:mod:`fslab.render.image_cache`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render.image_cache import ImageCache, recipe_key
from fslab.render.imaging import render_images
from fslab.render.jobs import ImageJob
from fslab.render.recipe import image_recipe
from fslab.render.scene import Scene
from fslab.render.scenecache import SceneCache

__all__ = ["render_or_reuse"]


def render_or_reuse(
    scene: Scene, cache: SceneCache, camera: PinholeCamera, job: ImageJob, stream: int,
    images: ImageCache | None, variant: str, progress: Callable[[int], None],
) -> tuple[NDArray[np.float32], NDArray[np.uint16] | None, dict[str, Any]]:
    """The image of ``job`` from ``images`` when it holds it, else rendered (and kept there).

    Returns the float image, the digital numbers (physical mode) and the image's timing
    record (``seconds``, ``cached``, and ``camera_rays`` when rendered).
    """
    if images is None:
        image, dn, seconds = render_images(scene, cache, camera, job, stream=stream,
                                           progress=progress)
        return image, dn, {"seconds": seconds, "cached": False}
    meshes = None if job.interface is None else cache.parts_digest(job.interface)
    recipe = image_recipe(scene, camera, job, stream, variant, meshes)
    key = recipe_key(recipe)
    t0 = time.perf_counter()
    with images.claim(key):
        hit = images.load(key)
        if hit is not None:
            progress(camera.height_px)
            return hit.image, hit.dn, {"seconds": time.perf_counter() - t0, "cached": True,
                                       "cache_key": key}
        image, dn, seconds = render_images(scene, cache, camera, job, stream=stream,
                                           progress=progress)
        images.store(key, image, dn, recipe)
    return image, dn, {"seconds": seconds, "cached": False, "cache_key": key}
