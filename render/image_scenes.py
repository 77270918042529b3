"""Each image's scene as Mitsuba 3 files (``fslab render --export-scene``): the scene
dictionary of the image with its sensor and integrator, and a comment that says how the run
made the image from it. The files are written by :class:`fslab.render.scene_export.SceneExport`.
"""

from __future__ import annotations

import json
from typing import Any

from fslab.camera import PinholeCamera
from fslab.render.imaging import physical_integrator, physical_setup
from fslab.render.jobs import ImageJob, landing_tolerance_px, pattern_offset_mm, start_z_mm
from fslab.render.recipe import film_recipe
from fslab.render.scene import Scene
from fslab.render.scene_export import SceneExport
from fslab.render.scenecache import SceneCache

__all__ = ["export_image_scene", "scene_comment"]


def scene_comment(scene: Scene, camera: str, job: ImageJob, stream: int, variant: str,
                   traced_texture: str | None = None) -> str:
    """How the run made ``images/<camera>/<job>.exr`` from its exported scene (an XML comment);
    ``traced_texture``: in geometric mode, the pattern radiance fslab's tracer saw where it
    is not this file's (a solid's: this file's is raised by n^2)."""
    r = scene.render
    image = f"images/{camera}/{job.name}.exr"
    lines = [f"The scene of {image} in the fslab run of scene {scene.name!r}",
             f"(Mitsuba {variant}; mm, z up, pattern plane at z = {job.z_mm!r} mm)."]
    if r.mode == "geometric":
        n2 = scene.stack.index**2
        lines += [
            f"{image} is fslab's geometric mode (fslab.render.tracer.render_geometric):",
            f"the pinhole rays of camera {camera!r} (manifest.json) traced through this file",
            f"along the refracted branch only, spp={r.spp}, seed={r.seed}, max_depth="
            f"{r.max_depth},",
            f"each ray started on z = {start_z_mm(scene, job.interface)!r} mm"
            + (f", with the pattern radiance of {traced_texture} in place of this file's."
               if traced_texture else "."),
            *([f"landing_tolerance_px = {landing_tolerance_px(scene, job)!r}: the samples of "
               "a pixel land where its corners' rays bilinearly say."]
              if landing_tolerance_px(scene, job) else []),
            "mitsuba.render(scene) of this file renders the same image up to sampling noise",
            "and the Fresnel loss that geometric mode leaves out (4 % at an air/n=1.5 face at",
            "normal incidence): Mitsuba's dielectric divides the radiance by n^2 where a ray",
            "leaves a medium of index n into air, so the radiance under a solid is raised by",
            f"its index squared ({n2!r}) here, as physical mode does. The sensor is physical",
            "mode's with a multijitter sampler (stratified, as the tracer's fixed sub-pixel",
            "pattern), the integrator Mitsuba's path tracer.",
        ]
    else:
        levels = 2**scene.sensor.bit_depth - 1
        lines += [
            f"{image} is mitsuba.render(scene, integrator=fslab.render.path_tracer."
            f"path_integrator({physical_integrator(scene).max_depth}),",
            f"seed={r.seed + stream}) of this file ({r.spp} samples per pixel): Mitsuba's path",
            "tracer with each ray spawned at a surface started along the ray; this file's",
            "path integrator moves it off along the normal by (1 + max|p|) * 8.9e-5 mm, and a",
            "ray refracted into a solid lands that times tan(theta_t) short. Then",
            "through fslab's sensor model:",
            "fslab.render.sensor.apply_sensor(radiance, the [sensor] of manifest.json,",
            f"stream={stream}) / {levels}.",
        ]
    imp = scene.imperfections
    if imp.blur_px or imp.sensor_noise:
        lines.append(f"The image was then degraded (fslab.render.sensor.degrade, before the "
                     f"sensor in physical mode): blur_px={imp.blur_px!r}, noise_scale="
                     f"{imp.sensor_noise!r}, stream={stream}.")
    filmed = film_recipe(scene, job)
    if filmed or any(pattern_offset_mm(scene, job)):
        lines.append("The image then went through the film's effects of its [imperfections] "
                     f"(fslab.render.film): {json.dumps(filmed)}"
                     + (", the pattern moved by backdrop_shift_mm (in this file too)."
                        if any(pattern_offset_mm(scene, job)) else "."))
    return "\n".join(lines)


def export_image_scene(
    export: SceneExport,
    plain: dict[str, tuple[dict[str, Any], str | None]],
    scene: Scene,
    cache: SceneCache,
    camera: tuple[str, PinholeCamera],
    job: ImageJob,
    stream: int,
    variant: str,
) -> None:
    """Write ``scene/<camera>/<job>.xml``: the image's scene with its sensor and integrator.

    ``plain`` keeps each image's scene with its meshes and textures already
    written (the same for every camera), and in geometric mode through a solid the
    file of the radiance the tracer saw (the scene's is raised by n^2 for Mitsuba's
    path tracer).
    """
    geometric = scene.render.mode == "geometric"
    if job.name not in plain:
        desc = export.plain(job.name, cache.description(job, path_traced=True))
        traced = None
        if geometric and cache.in_solid(job, path_traced=True):
            # the radiance fslab's tracer saw, which the file holds raised by n^2
            radiance = export.plain(f"{job.name}_geometric", cache.description(job))[
                "pattern"]["emitter"]["radiance"]
            traced = str(radiance["filename"])
        plain[job.name] = (desc, traced)
    desc, traced_texture = plain[job.name]
    sensor, integrator = physical_setup(scene, camera[1], stream)
    if geometric:
        sensor = {**sensor, "sampler": {**sensor["sampler"], "type": "multijitter"}}
    export.add(camera[0], job.name,
               {**desc, "sensor": sensor, "integrator": integrator},
               comment=scene_comment(scene, camera[0], job, stream, variant, traced_texture))
