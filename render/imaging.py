"""Render one image of a run: the Mitsuba scene through fslab's tracer (geometric mode) or
Mitsuba's path tracer (physical mode), then the film and the sensor.

:func:`render_images` is the one entry; the order in which the film's effects, the blur,
the gain and the sensor act is in :doc:`scenes` (``[imperfections]``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render import film
from fslab.render.backend import mitsuba
from fslab.render.jobs import ImageJob, landing_tolerance_px, occluder_heights_mm, start_z_mm
from fslab.render.mitsuba_scene import perspective_sensor
from fslab.render.path_tracer import path_integrator
from fslab.render.scene import Scene
from fslab.render.scenecache import SceneCache
from fslab.render.sensor import apply_sensor, degrade, digitise
from fslab.render.tracer import render_geometric

__all__ = ["physical_integrator", "physical_setup", "render_images"]


def _measured_radiance(scene: Scene, camera: PinholeCamera, job: ImageJob,
                       radiance: NDArray[np.floating], full_scale: float) -> tuple[
    NDArray[np.floating], NDArray[np.float64] | None
]:
    """The radiance of ``job`` with its occluders painted in (``full_scale``: the radiance
    of full scale), and its exposure's gain (None: 1)."""
    imp = scene.imperfections
    heights = occluder_heights_mm(scene, job)
    if heights is not None:
        cover = film.occluder_coverage(camera, disc_mm=imp.occluder_disc_mm,
                                       needle_mm=imp.occluder_needle_mm,
                                       z_disc_mm=heights[0], z_needle_mm=heights[1])
        radiance = film.occlude(radiance, cover, imp.occluder_level * full_scale)
    gain = (film.gain_field(radiance.shape, imp.measurement_gain_pct,
                            imp.measurement_gain_field_pct, imp.measurement_gain_field_deg)
            if job.measures else None)
    return radiance, gain



def physical_setup(scene: Scene, camera: PinholeCamera, stream: int) -> tuple[
    dict[str, Any], dict[str, Any]
]:
    """The sensor and integrator dictionaries of physical mode's image ``stream``.

    The integrator is Mitsuba's ``path`` with the depth physical mode traces to, as the
    exported scene writes it; the image itself is rendered by :func:`path_integrator` of
    that depth, which starts the rays spawned at a surface along the ray (``path`` moves
    them off it along the normal: a landing up to 0.6 µm short through a 20 mm solid at 10°).
    """
    cams = scene.cameras
    aperture = (cams.focal_length_mm / (2 * cams.f_number) if cams.lens == "thinlens" else None)
    sensor = perspective_sensor(
        camera, spp=scene.render.spp, seed=scene.render.seed + stream,
        aperture_radius_mm=aperture,
        focus_distance_mm=cams.distance_mm + scene.imperfections.focus_error_mm,
    )
    return sensor, {"type": "path", "max_depth": physical_integrator(scene).max_depth}


def physical_integrator(scene: Scene) -> Any:
    """The integrator physical mode renders with: :func:`path_integrator` to the depth of
    :func:`physical_setup`'s integrator dictionary."""
    return path_integrator(scene.render.max_depth + 4)


def _render_physical(scene: Scene, mi_scene: Any, camera: PinholeCamera, stream: int,
                     job: ImageJob) -> tuple[NDArray[np.float32], NDArray[np.uint16]]:
    """Physical mode's image ``stream``: Mitsuba's path tracer, the film, the blur and the
    sensor; returns the float image and its digital numbers."""
    mi = mitsuba()
    sensor = mi.load_dict(physical_setup(scene, camera, stream)[0])
    integrator = physical_integrator(scene)
    img = np.asarray(mi.render(mi_scene, sensor=sensor, integrator=integrator,
                               spp=scene.render.spp, seed=scene.render.seed + stream))
    imp = scene.imperfections
    rendered, gain = _measured_radiance(scene, camera, job,
                                        img.reshape(camera.height_px, camera.width_px),
                                        1.0 / scene.sensor.exposure)
    radiance = degrade(rendered, scene.sensor, blur_px=imp.blur_px, gain=gain)
    dn = apply_sensor(radiance, scene.sensor, stream=stream)
    levels = 2**scene.sensor.bit_depth - 1
    image = dn.astype(np.float32) / levels
    developed = film.develop(image, imp, bits=0)
    if developed is not image:  # the camera's response and JPEG, digitised again
        dn = digitise(developed, scene.sensor.bit_depth)
        image = dn.astype(np.float32) / levels
    return image, dn


def render_images(
    scene: Scene,
    cache: SceneCache,
    camera: PinholeCamera,
    job: ImageJob,
    *,
    stream: int,
    progress: Callable[[int], None] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.uint16] | None, float]:
    """Render one image; returns (float image, digital numbers or None, seconds)."""
    mi_scene = cache.mitsuba_scene(job)
    t0 = time.perf_counter()
    if scene.render.mode == "geometric":
        out = render_geometric(mi_scene, camera, spp=scene.render.spp, seed=scene.render.seed,
                               max_depth=scene.render.max_depth,
                               start_z_mm=start_z_mm(scene, job.interface),
                               progress=progress,
                               landing_tolerance_px=landing_tolerance_px(scene, job),
                               pattern_z_mm=job.z_mm)
        imp = scene.imperfections
        rendered, gain = _measured_radiance(scene, camera, job, out["image"], 1.0)
        image = degrade(rendered, scene.sensor, blur_px=imp.blur_px,
                        noise_scale=imp.sensor_noise, stream=stream, gain=gain)
        image, dn = film.develop(image, imp), None
    else:
        image, dn = _render_physical(scene, mi_scene, camera, stream, job)
        if progress is not None:
            progress(camera.height_px)
    return image, dn, time.perf_counter() - t0

