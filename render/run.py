"""Render a scene into a run directory: images per camera, exact truth, manifest.

This is the I/O edge of :mod:`fslab.render`: :func:`render_run` renders every image of
every camera and traces the exact truth, in an order that holds one frame's meshes at a
time, and writes the run atomically through :class:`fslab.rundir.RunWriter`. The parts it
puts together live in modules of their own:

- :mod:`~fslab.render.jobs`: what images a run renders (:class:`ImageJob`);
- :mod:`~fslab.render.scenecache`: the textures, meshes and Mitsuba scenes, built once;
- :mod:`~fslab.render.imaging`: one image, through the film and the sensor;
- :mod:`~fslab.render.recipe` and :mod:`~fslab.render.reuse`: an image's recipe, and the
  image cache's use of it;
- :mod:`~fslab.render.truths`: the exact truth and the mesh check;
- :mod:`~fslab.render.image_scenes`: each image's scene as Mitsuba 3 files.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fslab.render.backend import renderer_versions, select_variant
from fslab.render.image_cache import ImageCache
from fslab.render.image_scenes import export_image_scene
from fslab.render.imaging import render_images
from fslab.render.jobs import ImageJob, image_jobs
from fslab.render.recipe import IMPERFECTIONS_IN_RECIPE
from fslab.render.reuse import render_or_reuse
from fslab.render.scene import Scene
from fslab.render.scene_export import SceneExport
from fslab.render.scenecache import SceneCache
from fslab.render.truths import (
    CameraTruths,
    StoredCheck,
    height_truth,
    mesh_check,
    worse_check,
)
from fslab.rundir import IMAGE_NAMES, MEASUREMENT, Manifest, MeshCheck, RunWriter, SceneRecord
from fslab.rundir.timings import RunTimings

# the names this module offered before its parts had modules of their own
__all__ = ["IMPERFECTIONS_IN_RECIPE", "CameraTruths", "ImageJob", "mesh_check", "render_images",
           "render_run"]


def _say(line: str) -> None:
    """One line for the user on stderr (what was cleaned up, and why)."""
    print(f"fslab: {line}", file=sys.stderr)


def render_run(
    scene: Scene,
    out_dir: str | Path,
    *,
    cameras: Sequence[str] | None = None,
    images: Sequence[str] = IMAGE_NAMES,
    variant: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
    previews: bool = True,
    check_mesh: bool = True,
    export_scene: bool = False,
    image_cache: ImageCache | None = None,
    on_start: Callable[[], None] | None = None,
) -> Path:
    """Render ``scene`` into the run directory ``out_dir`` (atomically).

    Parameters
    ----------
    scene : Scene
    out_dir : str or Path
    cameras : sequence of str, optional
        Subset of cameras ("vertical", "left", "right"); default all.
    images : sequence of str
        Subset of :data:`fslab.rundir.IMAGE_NAMES`.
    variant : str, optional
        Mitsuba variant (default: automatic, see :mod:`fslab.render.backend`).
    overwrite : bool
        Replace an existing run.
    progress : bool
        Show a progress bar.
    previews : bool
        Write 8-bit PNG previews.
    check_mesh : bool
        Cross-check the mesh render's central rays against the analytic trace.
    export_scene : bool
        Also write the scene of every image as Mitsuba 3 XML, its meshes as PLY and
        its textures as OpenEXR, under ``scene/`` (:mod:`fslab.render.scene_export`).
    image_cache : ImageCache, optional
        Take every image whose recipe it holds from it, and keep there the ones
        rendered (:mod:`fslab.render.image_cache`); the manifest's timings say which
        images came from it.
    on_start : callable, optional
        Called once every argument is checked (cameras, images, the output folder, the
        Mitsuba variant), before the first image: a command prints its notices there, so
        that an argument error is never preceded by notices it makes moot.

    Returns
    -------
    Path
        The run directory.
    """
    from fslab.progress import progress_bar, stage

    cams = scene.cameras.cameras(cameras)  # nominal: what the manifest records
    imp = scene.imperfections
    lensed = {n: imp.lensed(c) for n, c in cams.items()}  # as the target images were taken
    posed = {n: imp.moved(c) for n, c in lensed.items()}  # then, maybe moved
    measuring = {n: imp.moved(c, measurement=True) for n, c in lensed.items()}
    if export_scene and any(c.distorted for c in lensed.values()):
        raise ValueError("--export-scene: a Mitsuba perspective sensor has no lens distortion; "
                         "render imperfections.lens_distortion without --export-scene")
    jobs = image_jobs(scene, images)
    # the truth follows the interface being measured, rendered or not
    measured = [j for j in jobs if j.measures] or image_jobs(scene, [MEASUREMENT])
    with RunWriter(out_dir, overwrite=overwrite, report=_say) as writer:
        active_variant = select_variant(variant)
        if on_start is not None:
            on_start()
        timings: dict[str, Any] = {"images": {}}
        cache = SceneCache(scene, timings, image_cache)
        truths = CameraTruths(scene, timings, image_cache)
        t_start = time.perf_counter()
        n = next(iter(cams.values())).height_px
        total = n * len(cams) * (len(jobs) + (len(measured) if check_mesh else 0))
        checks: dict[str, MeshCheck] = {}
        export = SceneExport(writer.scene_file) if export_scene else None
        exported: dict[str, tuple[dict[str, Any], str | None]] = {}
        streams = max(16, len(jobs))  # per camera; 16 keeps the streams of every earlier run
        shown = [j for j in jobs if not j.measures]
        # the images that do not see the measured interface, then each measured one (a frame
        # of a time series) with its truth, so that one frame's meshes are held at a time
        steps = [(j, True) for j in shown] + [(j, any(j is i for i in jobs)) for j in measured]
        with progress_bar(total=total, desc=f"render {scene.name}", unit="row",
                          enabled=progress, leave=False) as bar:
            for step, (job, is_image) in enumerate(steps):
                for ci, name in enumerate(cams):
                    cam = (lensed[name] if job.backdrop == "target"
                           else measuring[name] if job.measures else posed[name])
                    if is_image:
                        stage(bar, f"{name}/{job.name}")
                        stream = ci * streams + jobs.index(job)
                        image, dn, record = render_or_reuse(
                            scene, cache, cam, job, stream, image_cache, active_variant,
                            bar.update)
                        writer.image(name, job.name, image, tiff_image=dn)
                        if previews:
                            writer.preview(name, job.name, image)
                        if not record["cached"]:
                            rays = cam.width_px * cam.height_px * scene.render.spp
                            record.update(camera_rays=rays, rays_per_s=rays / record["seconds"])
                        timings["images"][f"{name}/{job.name}"] = record
                        if export is not None:
                            t0 = time.perf_counter()
                            export_image_scene(export, exported, scene, cache, (name, cam), job,
                                               stream, active_variant)
                            timings["export_scene_s"] = (timings.get("export_scene_s", 0.0)
                                                         + time.perf_counter() - t0)
                    if job.measures and job.interface is not None:
                        truth = truths.camera(name, cam, job.interface, posed[name])
                        writer.camera_truth(name, truth, frame=job.frame)
                        if check_mesh:
                            stored = (None if image_cache is None else
                                      StoredCheck(image_cache, posed[name], active_variant))
                            checks[name] = worse_check(checks.get(name), mesh_check(
                                scene, cache, cam, truth, job, stored=stored))
                            bar.update(n)
                        del truth  # written: not held while the next camera is traced
                cache.retire(job, [j for j, _ in steps[step + 1:]], keep_arrays=export_scene)
                if job.measures and job.interface is not None:
                    writer.height_truth(height_truth(scene, job.interface), frame=job.frame)
                    if job.frame is not None:
                        cache.release(job.interface)
        timings["total_s"] = time.perf_counter() - t_start
        manifest = Manifest(
            scene=SceneRecord.from_dict(scene.to_dict()),
            cameras=cams,
            images=tuple(j.name for j in jobs),
            series=scene.series,
            has_truth=True,
            scaling=scene.scaling,
            variant=active_variant,
            mode=scene.render.mode,
            texel_mm=scene.texel_mm,
            mesh_check=checks,
            mesh=cache.mesh_stats,
            timings=RunTimings.from_json(timings),
            versions=renderer_versions(),
            truth_conventions={
                "disp_px": "p - q: measurement pixel p minus the reference pixel q that sees "
                           "the same pattern point, sampled at p",
                "landing_mm": "central ray of each pixel on z = 0 through the interface",
                "landing_flat_mm": "central ray on z = 0 without any interface",
                "landing_flatref_mm": "central ray through the flat interface at the mean height",
            },
        )
        return writer.commit(manifest)
