"""The recipe of an image: everything it is made from, JSON-ready, the key under which
:class:`~fslab.render.image_cache.ImageCache` keeps it.

Pure: a recipe is read off the scene, the camera and the image's job; two images with the
same recipe are the same bytes (:mod:`fslab.render.image_cache`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from fslab.camera import PinholeCamera
from fslab.render.jobs import (
    ImageJob,
    landing_tolerance_px,
    occluder_heights_mm,
    pattern_offset_mm,
    printed_target,
    start_z_mm,
)
from fslab.render.patterns import RandomDots
from fslab.render.scene import Scene, calibration_target

__all__ = ["IMPERFECTIONS_IN_RECIPE", "backdrop_recipe", "film_recipe", "image_recipe"]

#: Where each field of ``[imperfections]`` enters an image's recipe (:func:`image_recipe`);
#: a new field is placed here, or the tests fail.
IMPERFECTIONS_IN_RECIPE: dict[str, str] = {
    "camera_rotation_deg": "camera", "camera_shift_mm": "camera",
    "camera_motion_deg": "camera", "lens_distortion": "camera",
    "target_plane_error_mm": "backdrop z_mm", "target_tilt_deg": "backdrop tilt_deg",
    "target_scale_pct": "backdrop target (as printed)",
    "pattern_dot_gain_pct": "backdrop dot_gain_pct",
    "backlight_falloff_pct": "backdrop backlight_falloff_pct",
    "interface_tilt_deg": "interface meshes", "blur_px": "degrade blur_px",
    "sensor_noise": "degrade noise_scale", "focus_error_mm": "lens (physical mode)",
    "measurement_gain_pct": "film gain", "measurement_gain_field_pct": "film gain",
    "measurement_gain_field_deg": "film gain", "backdrop_shift_mm": "backdrop offset_mm",
    "sensor_gamma": "film response", "sensor_offset": "film response",
    "sensor_saturation": "film response", "sensor_bits": "film bits",
    "jpeg_quality": "film jpeg_quality", "occluder_disc_mm": "film occluder",
    "occluder_needle_mm": "film occluder", "occluder_level": "film occluder",
    "print_blur_mm": "backdrop print", "print_contrast": "backdrop print",
}


def backdrop_recipe(scene: Scene, backdrop: str) -> dict[str, Any]:
    """What the raster of ``backdrop`` ("pattern" or "target") is made from, JSON-ready:
    the pattern, or the target as printed, its texel, dot gain and backlight."""
    imp = scene.imperfections
    out: dict[str, Any] = {"texel_mm": scene.texel_mm, "panel_mm": list(scene.pattern.size_mm),
                           "backlight_falloff_pct": imp.backlight_falloff_pct}
    if backdrop == "target":
        printed = calibration_target(printed_target(scene))
        out["target"] = {"kind": type(printed).__name__, **dataclasses.asdict(printed)}
    else:
        out["pattern"] = scene.to_dict()["pattern"]
        if isinstance(scene.pattern, RandomDots):
            out["dot_gain_pct"] = imp.pattern_dot_gain_pct
        if imp.print_blur_mm or imp.print_contrast != 1:  # absent when off: the keys stay
            out["print"] = {"blur_mm": imp.print_blur_mm, "contrast": imp.print_contrast}
    return out


def film_recipe(scene: Scene, job: ImageJob) -> dict[str, Any]:
    """The film's effects on the image of ``job`` (:mod:`fslab.render.film`), JSON-ready;
    empty when none acts (the recipes of images without them stay as they were)."""
    imp = scene.imperfections
    out: dict[str, Any] = {}
    if job.measures and (imp.measurement_gain_pct or imp.measurement_gain_field_pct):
        out["gain"] = [imp.measurement_gain_pct, imp.measurement_gain_field_pct,
                       imp.measurement_gain_field_deg]
    heights = occluder_heights_mm(scene, job)
    if heights is not None:
        out["occluder"] = {"disc_mm": list(imp.occluder_disc_mm),
                           "needle_mm": list(imp.occluder_needle_mm),
                           "z_mm": list(heights), "level": imp.occluder_level}
    if imp.sensor_gamma != 1 or imp.sensor_offset or imp.sensor_saturation != 1:
        out["response"] = [imp.sensor_gamma, imp.sensor_offset, imp.sensor_saturation]
    if imp.sensor_bits:
        out["bits"] = imp.sensor_bits
    if imp.jpeg_quality:
        out["jpeg_quality"] = imp.jpeg_quality
    return out


def image_recipe(scene: Scene, camera: PinholeCamera, job: ImageJob, stream: int,
                 variant: str, meshes: str | None) -> dict[str, Any]:
    """Everything the image of ``job`` seen by ``camera`` is made from, JSON-ready (the
    :mod:`~fslab.render.image_cache` key of the image).

    The camera as it took the image; the backdrop as printed and lit; the meshes and
    the stack when it looks through an interface; the render, sensor and degradation
    settings; where geometric mode starts its rays; physical mode's lens; the noise
    stream where noise enters (physical mode, or ``sensor_noise``). ``meshes`` is the
    digest of the interface's meshes
    (:meth:`~fslab.render.scenecache.SceneCache.parts_digest`; None: no interface).
    """
    imp = scene.imperfections
    sections = scene.to_dict()
    backdrop = {"z_mm": job.z_mm, **backdrop_recipe(scene, job.backdrop)}
    if job.backdrop == "target":
        backdrop["tilt_deg"] = imp.target_tilt_deg
    if any(pattern_offset_mm(scene, job)):
        backdrop["offset_mm"] = list(pattern_offset_mm(scene, job))
    recipe: dict[str, Any] = {
        "camera": camera.to_dict(),
        "backdrop": backdrop,
        "interface": None if job.interface is None else {
            "meshes": meshes, "stack": sections["stack"],
            **({"landing_tolerance_px": landing_tolerance_px(scene, job)}
               if scene.render.mode == "geometric" and landing_tolerance_px(scene, job)
               else {})},
        "render": sections["render"],
        "variant": variant,
        "degrade": {"blur_px": imp.blur_px, "noise_scale": imp.sensor_noise,
                    "sensor": sections["sensor"]},
    }
    if scene.render.mode == "geometric":
        recipe["start_z_mm"] = start_z_mm(scene, job.interface)
        noisy = imp.sensor_noise > 0
    else:
        cams = sections["cameras"]
        recipe["lens"] = {k: cams[k] for k in ("lens", "focal_length_mm", "f_number",
                                               "distance_mm")}
        recipe["lens"]["focus_error_mm"] = imp.focus_error_mm
        noisy = True
    recipe["stream"] = stream if noisy else None
    filmed = film_recipe(scene, job)
    if filmed:
        recipe["film"] = filmed
    return recipe

