"""Render a scene into a run directory: images per camera, exact truth, manifest.

This is the I/O edge of :mod:`fslab.render`: it rasterises the pattern, builds the
Mitsuba scenes, renders every image of every camera, traces the exact truth,
cross-checks the mesh render against it, and writes the run atomically.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render import film
from fslab.render.backend import mitsuba, renderer_versions, select_variant
from fslab.render.image_cache import ImageCache, recipe_key
from fslab.render.mesh import mesh_error
from fslab.render.mitsuba_scene import (
    load_scene_dict,
    mesh_parts,
    perspective_sensor,
    radiance_texture,
    scene_dict,
)
from fslab.render.patterns import RandomDots, backlit
from fslab.render.scene import Scene, calibration_target
from fslab.render.scene_export import SceneExport
from fslab.render.sensor import apply_sensor, degrade, digitise
from fslab.render.surfaces import Surface
from fslab.render.trace import trace_camera
from fslab.render.tracer import render_geometric
from fslab.rundir import (
    IMAGE_NAMES,
    MEASUREMENT,
    CameraTruth,
    HeightTruth,
    Manifest,
    MeshCheck,
    RunTimings,
    RunWriter,
    SceneRecord,
    frame_image,
)
from fslab.sections import CalibrationSetup

__all__ = ["IMPERFECTIONS_IN_RECIPE", "CameraTruths", "ImageJob", "mesh_check", "render_images",
           "render_run"]


@dataclass(frozen=True)
class ImageJob:
    """One image kind: what backdrop, at which height, through which interface.

    ``frame`` is the frame of a time series a measurement image shows (None otherwise).
    """

    name: str
    backdrop: str  # "pattern" | "target"
    z_mm: float
    interface: Surface | None
    frame: int | None = None

    @property
    def measures(self) -> bool:
        """Whether the image looks through the interface being measured."""
        return self.name == MEASUREMENT or self.frame is not None


def _jobs(scene: Scene, names: Sequence[str]) -> list[ImageJob]:
    """The images to render; ``calib_z1`` stands for every target plane after the first,
    ``measurement`` for every frame of a time series."""
    planes = scene.imperfections.plane_heights_mm(scene.calibration)  # where they really are
    calib = [ImageJob(f"calib_z{k}", "target", z, None) for k, z in enumerate(planes)]
    if scene.series is None:
        measured = [ImageJob(MEASUREMENT, "pattern", 0.0, scene.frames[0])]
    else:
        measured = [ImageJob(frame_image(k), "pattern", 0.0, surface, frame=k)
                    for k, surface in enumerate(scene.frames)]
    all_jobs = {
        "calib_z0": [calib[0]],
        "calib_z1": calib[1:],
        "reference": [ImageJob("reference", "pattern", 0.0, None)],
        "flat_reference": [ImageJob("flat_reference", "pattern", 0.0, scene.flat_interface())],
        MEASUREMENT: measured,
    }
    unknown = [n for n in names if n not in all_jobs]
    if unknown:
        raise ValueError(f"images={list(names)!r}: unknown {unknown[0]!r}; allowed: "
                         + ", ".join(IMAGE_NAMES))
    return [job for n in names for job in all_jobs[n]]


def _start_z(scene: Scene, interface: Surface | None) -> float:
    """Where the rays of an image through ``interface`` (None: no interface) start: 5 mm
    above the highest thing in that image's scene, the interface or a target plane."""
    top = interface.height_range_mm(scene.stack.footprint_mm)[1] if interface else 0.0
    return max(top, *scene.calibration.plane_heights_mm) + 5.0


class _SceneCache:
    """Textures, meshes and Mitsuba scenes, built once per run; with ``store``, the
    backdrops' rasters once per image cache."""

    def __init__(self, scene: Scene, timings: dict[str, Any],
                 store: ImageCache | None = None) -> None:
        self.scene = scene
        self.timings = timings
        self.store = store
        self._textures: dict[str, NDArray[np.float32]] = {}
        # keyed by id(), with the surface itself kept in the value: while the cache holds
        # it, its id cannot be reused by another object
        self._parts: dict[int, tuple[Surface, Any]] = {}
        self._mi: dict[tuple[str, float, int, tuple[float, float]], Any] = {}
        self._radiance: dict[tuple[str, bool], Any] = {}
        self._digests: dict[int, str] = {}
        self.mesh_stats: dict[str, Any] = {}

    def texture(self, backdrop: str) -> NDArray[np.float32]:
        """The backdrop as printed (maybe with a dot gain) under the backlight (from the
        store when it holds it)."""
        if backdrop not in self._textures:
            t0 = time.perf_counter()
            cached = False
            if self.store is None:
                texture = self._rasterize(backdrop)
            else:
                kept, cached = self.store.arrays(
                    {"raster": _backdrop_recipe(self.scene, self, backdrop)}, ["raster"],
                    lambda: {"raster": self._rasterize(backdrop)})
                texture = kept["raster"]
            self._textures[backdrop] = texture
            self.timings.setdefault("rasters", {})[backdrop] = {
                "seconds": time.perf_counter() - t0, "cached": cached}
        return self._textures[backdrop]

    def _rasterize(self, backdrop: str) -> NDArray[np.float32]:
        imp = self.scene.imperfections
        if backdrop == "pattern":
            size = self.scene.pattern.size_mm
            if isinstance(self.scene.pattern, RandomDots):
                texture = self.scene.pattern.rasterize(
                    self.scene.texel_mm, dot_scale=1.0 + imp.pattern_dot_gain_pct / 100.0)
            else:
                texture = self.scene.pattern.rasterize(self.scene.texel_mm)
            texture = film.printed(texture, self.scene.texel_mm, blur_mm=imp.print_blur_mm,
                                   contrast=imp.print_contrast)
        else:
            size = self.target().size_mm
            texture = calibration_target(self.target()).rasterize(self.scene.texel_mm)
        return backlit(texture, size, imp.backlight_falloff_pct,
                       panel_mm=self.scene.pattern.size_mm)

    def parts(self, surface: Surface | None) -> Any:
        if surface is None:
            return None
        key = id(surface)
        if key not in self._parts or self._parts[key][0] is not surface:
            t0 = time.perf_counter()
            parts = mesh_parts(surface, self.scene.stack,
                               tolerance_mm=self.scene.render.mesh_tolerance_mm)
            self.timings[f"mesh_{surface.kind}_s"] = time.perf_counter() - t0
            top = parts[0][0]
            err = mesh_error(surface, top)
            name = (surface.kind if any(surface is f for f in self.scene.frames)
                    else "flat_reference")
            worst = self.mesh_stats.get(name, {}).get("max_height_error_mm", -1.0)
            if name != "flat_reference" and worst >= float(err["max_height_error_mm"]):
                self._parts[key] = (surface, parts)  # frames: the stats keep the worst
                return parts
            self.mesh_stats[name] = {
                "top_vertices": len(top.vertices_mm),
                "top_faces": len(top.faces),
                **{k: float(v) for k, v in err.items()},
            }
            self._parts[key] = (surface, parts)
        return self._parts[key][1]

    def parts_digest(self, surface: Surface) -> str:
        """Digest of the meshes and dielectrics of ``surface``'s stack (what the renderer
        sees of it)."""
        parts = self.parts(surface)
        if id(parts) not in self._digests:
            h = hashlib.sha256()
            for part, bsdf in parts:
                h.update(json.dumps([part.name, bsdf], sort_keys=True).encode())
                for array in (part.vertices_mm, part.faces, part.normals):
                    h.update(str(array.dtype).encode() + str(array.shape).encode())
                    h.update(np.ascontiguousarray(array).tobytes())
            self._digests[id(parts)] = h.hexdigest()
        return self._digests[id(parts)]

    def release(self, surface: Surface) -> None:
        """Forget the meshes and Mitsuba scenes of ``surface`` (a frame that is done)."""
        entry = self._parts.pop(id(surface), None)
        if entry is not None:
            self._mi = {k: v for k, v in self._mi.items() if k[2] != id(entry[1])}
            self._digests.pop(id(entry[1]), None)

    def retire(self, done: ImageJob, remaining: Sequence[ImageJob], *, keep_arrays: bool) -> None:
        """Forget the Mitsuba scene of ``done`` (its images are finished), and each texture
        that no job in ``remaining`` needs.

        A backdrop's raster is kept while a remaining job needs it in a form whose
        Mitsuba texture is not built yet, or always with ``keep_arrays`` (the scene
        export writes the rasters).
        """
        self._mi.pop(self._scene_key(done), None)
        need = {(j.backdrop, self._in_solid(j)) for j in remaining}
        for key in [k for k in self._radiance if k not in need]:
            del self._radiance[key]
        for backdrop in list(self._textures):
            forms = [k for k in need if k[0] == backdrop]
            if not forms or (not keep_arrays and all(k in self._radiance for k in forms)):
                del self._textures[backdrop]
        try:  # give the memory of the scene and textures back to the system
            import drjit as dr

            dr.flush_malloc_cache()
        except (ImportError, AttributeError):
            pass

    def target(self) -> CalibrationSetup:
        """The calibration target as printed (``[imperfections]``: maybe scaled)."""
        return self.scene.imperfections.target(self.scene.calibration)

    def _in_solid(self, job: ImageJob, *, path_traced: bool = False) -> bool:
        """Whether the backdrop's radiance is seen from inside a solid (physical mode, or
        ``path_traced``: a scene for Mitsuba's path tracer in either mode)."""
        return ((path_traced or self.scene.render.mode == "physical")
                and job.interface is not None and self.scene.stack.kind == "solid")

    def _size(self, job: ImageJob) -> tuple[float, float]:
        return self.target().size_mm if job.backdrop == "target" else self.scene.pattern.size_mm

    def _emitted(self, job: ImageJob, *, path_traced: bool = False) -> NDArray[np.float32]:
        """The radiance the backdrop of ``job`` emits (``path_traced``: as
        :meth:`description`)."""
        texture = self.texture(job.backdrop)
        if self._in_solid(job, path_traced=path_traced):
            texture = _radiance_in_solid(texture, self._size(job), self.scene.stack)
        return texture

    def description(self, job: ImageJob, radiance: Any = None, *,
                    path_traced: bool = False) -> dict[str, Any]:
        """The scene dictionary of ``job`` (:func:`scene_dict`; built anew, not kept);
        ``radiance``: the backdrop's Mitsuba texture, when there is one already;
        ``path_traced``: the scene that Mitsuba's path tracer renders the image from in
        geometric mode too (the radiance under a solid raised by n^2, as physical mode's)."""
        texture = self._emitted(job, path_traced=path_traced) if radiance is None else None
        return scene_dict(texture, self._size(job), pattern_z_mm=job.z_mm,
                          parts=self.parts(job.interface),
                          pattern_tilt_deg=self.scene.imperfections.target_tilt_deg
                          if job.backdrop == "target" else 0.0, radiance=radiance,
                          pattern_offset_mm=_pattern_offset_mm(self.scene, job))

    def _scene_key(self, job: ImageJob) -> tuple[str, float, int, tuple[float, float]]:
        return (job.backdrop, job.z_mm, id(self.parts(job.interface)),
                _pattern_offset_mm(self.scene, job))

    def mitsuba_scene(self, job: ImageJob) -> Any:
        """The Mitsuba scene of ``job``; the scenes with the same backdrop share its texture."""
        key = self._scene_key(job)
        if key not in self._mi:
            shared = (job.backdrop, self._in_solid(job))
            if shared not in self._radiance:
                self._radiance[shared] = radiance_texture(self._emitted(job))
            self._mi[key] = load_scene_dict(self.description(job, self._radiance[shared]))
        return self._mi[key]


def _pattern_offset_mm(scene: Scene, job: ImageJob) -> tuple[float, float]:
    """Where the pattern of ``job`` is moved to (``backdrop_shift_mm``: measurement images
    only)."""
    if job.backdrop == "pattern" and job.measures:
        return scene.imperfections.backdrop_shift_mm
    return (0.0, 0.0)


def _occluder_heights_mm(scene: Scene, job: ImageJob) -> tuple[float, float] | None:
    """The heights of the occluders in ``job``'s image (the interface's at each one's
    centre), or None where the image has none (not a measurement, or none set)."""
    imp = scene.imperfections
    disc, needle = imp.occluder_disc_mm, imp.occluder_needle_mm
    if not job.measures or job.interface is None or not (disc[2] or any(needle)):
        return None
    x0, x1, y0, y1 = needle
    z = job.interface.height_mm(np.array([disc[0], (x0 + x1) / 2]),
                                np.array([disc[1], (y0 + y1) / 2]))
    return float(z[0]), float(z[1])


def _measured_radiance(scene: Scene, camera: PinholeCamera, job: ImageJob,
                       radiance: NDArray[np.floating], full_scale: float) -> tuple[
    NDArray[np.floating], NDArray[np.float64] | None
]:
    """The radiance of ``job`` with its occluders painted in (``full_scale``: the radiance
    of full scale), and its exposure's gain (None: 1)."""
    imp = scene.imperfections
    heights = _occluder_heights_mm(scene, job)
    if heights is not None:
        cover = film.occluder_coverage(camera, disc_mm=imp.occluder_disc_mm,
                                       needle_mm=imp.occluder_needle_mm,
                                       z_disc_mm=heights[0], z_needle_mm=heights[1])
        radiance = film.occlude(radiance, cover, imp.occluder_level * full_scale)
    gain = (film.gain_field(radiance.shape, imp.measurement_gain_pct,
                            imp.measurement_gain_field_pct, imp.measurement_gain_field_deg)
            if job.measures else None)
    return radiance, gain


def _radiance_in_solid(
    texture: NDArray[np.float32], size_mm: tuple[float, float], stack: Any
) -> NDArray[np.float32]:
    """Pattern radiance as seen from inside a solid resting on it (physical mode).

    The solid has no bottom face (trap 1 of :mod:`fslab.render.mesh`), so the emitter sits inside
    the dielectric. The backlight's radiance entering a medium of index n from
    air is multiplied by n^2 (radiance is conserved as L / n^2); the path
    tracer divides by n^2 again when the ray leaves through the top. Without
    this the solid would look n^2 times too dark. Fresnel loss at the pattern
    face is neglected (the pattern is in optical contact with the solid).
    """
    ny, nx = texture.shape
    x = (np.arange(nx) + 0.5) * size_mm[0] / nx - size_mm[0] / 2
    y = (np.arange(ny) + 0.5) * size_mm[1] / ny - size_mm[1] / 2
    inside = (np.abs(y)[:, None] <= stack.footprint_mm[1] / 2) & (
        np.abs(x)[None, :] <= stack.footprint_mm[0] / 2
    )
    return np.where(inside, texture * np.float32(stack.index**2), texture).astype(np.float32)


def _physical_setup(scene: Scene, camera: PinholeCamera, stream: int) -> tuple[
    dict[str, Any], dict[str, Any]
]:
    """The sensor and integrator dictionaries physical mode renders image ``stream`` with."""
    cams = scene.cameras
    aperture = (cams.focal_length_mm / (2 * cams.f_number) if cams.lens == "thinlens" else None)
    sensor = perspective_sensor(
        camera, spp=scene.render.spp, seed=scene.render.seed + stream,
        aperture_radius_mm=aperture,
        focus_distance_mm=cams.distance_mm + scene.imperfections.focus_error_mm,
    )
    return sensor, {"type": "path", "max_depth": scene.render.max_depth + 4}


def _render_physical(scene: Scene, mi_scene: Any, camera: PinholeCamera, stream: int,
                     job: ImageJob) -> tuple[NDArray[np.float32], NDArray[np.uint16]]:
    mi = mitsuba()
    sensor_dict, integrator_dict = _physical_setup(scene, camera, stream)
    sensor = mi.load_dict(sensor_dict)
    integrator = mi.load_dict(integrator_dict)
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
    cache: _SceneCache,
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
                               start_z_mm=_start_z(scene, job.interface),
                               progress=progress)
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


#: Where each field of ``[imperfections]`` enters an image's recipe (:func:`_image_recipe`);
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


def _backdrop_recipe(scene: Scene, cache: _SceneCache, backdrop: str) -> dict[str, Any]:
    """What the raster of ``backdrop`` ("pattern" or "target") is made from, JSON-ready:
    the pattern, or the target as printed, its texel, dot gain and backlight."""
    imp = scene.imperfections
    out: dict[str, Any] = {"texel_mm": scene.texel_mm, "panel_mm": list(scene.pattern.size_mm),
                           "backlight_falloff_pct": imp.backlight_falloff_pct}
    if backdrop == "target":
        printed = calibration_target(cache.target())
        out["target"] = {"kind": type(printed).__name__, **dataclasses.asdict(printed)}
    else:
        out["pattern"] = scene.to_dict()["pattern"]
        if isinstance(scene.pattern, RandomDots):
            out["dot_gain_pct"] = imp.pattern_dot_gain_pct
        if imp.print_blur_mm or imp.print_contrast != 1:  # absent when off: the keys stay
            out["print"] = {"blur_mm": imp.print_blur_mm, "contrast": imp.print_contrast}
    return out


def _film_recipe(scene: Scene, job: ImageJob) -> dict[str, Any]:
    """The film's effects on the image of ``job`` (:mod:`fslab.render.film`), JSON-ready;
    empty when none acts (the recipes of images without them stay as they were)."""
    imp = scene.imperfections
    out: dict[str, Any] = {}
    if job.measures and (imp.measurement_gain_pct or imp.measurement_gain_field_pct):
        out["gain"] = [imp.measurement_gain_pct, imp.measurement_gain_field_pct,
                       imp.measurement_gain_field_deg]
    heights = _occluder_heights_mm(scene, job)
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


def _image_recipe(scene: Scene, cache: _SceneCache, camera: PinholeCamera, job: ImageJob,
                  stream: int, variant: str) -> dict[str, Any]:
    """Everything the image of ``job`` seen by ``camera`` is made from, JSON-ready (the
    :mod:`~fslab.render.image_cache` key of the image).

    The camera as it took the image; the backdrop as printed and lit; the meshes and
    the stack when it looks through an interface; the render, sensor and degradation
    settings; where geometric mode starts its rays; physical mode's lens; the noise
    stream where noise enters (physical mode, or ``sensor_noise``).
    """
    imp = scene.imperfections
    sections = scene.to_dict()
    backdrop = {"z_mm": job.z_mm, **_backdrop_recipe(scene, cache, job.backdrop)}
    if job.backdrop == "target":
        backdrop["tilt_deg"] = imp.target_tilt_deg
    if any(_pattern_offset_mm(scene, job)):
        backdrop["offset_mm"] = list(_pattern_offset_mm(scene, job))
    recipe: dict[str, Any] = {
        "camera": camera.to_dict(),
        "backdrop": backdrop,
        "interface": None if job.interface is None else {
            "meshes": cache.parts_digest(job.interface), "stack": sections["stack"]},
        "render": sections["render"],
        "variant": variant,
        "degrade": {"blur_px": imp.blur_px, "noise_scale": imp.sensor_noise,
                    "sensor": sections["sensor"]},
    }
    if scene.render.mode == "geometric":
        recipe["start_z_mm"] = _start_z(scene, job.interface)
        noisy = imp.sensor_noise > 0
    else:
        cams = sections["cameras"]
        recipe["lens"] = {k: cams[k] for k in ("lens", "focal_length_mm", "f_number",
                                               "distance_mm")}
        recipe["lens"]["focus_error_mm"] = imp.focus_error_mm
        noisy = True
    recipe["stream"] = stream if noisy else None
    filmed = _film_recipe(scene, job)
    if filmed:
        recipe["film"] = filmed
    return recipe


def _render_or_reuse(
    scene: Scene, cache: _SceneCache, camera: PinholeCamera, job: ImageJob, stream: int,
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
    recipe = _image_recipe(scene, cache, camera, job, stream, variant)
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


def mesh_check(
    scene: Scene, cache: _SceneCache, camera: PinholeCamera, truth: CameraTruth,
    job: ImageJob | None = None,
) -> MeshCheck:
    """Central-ray landing points of the mesh render against the analytic trace.

    Statistics (mm and px) over pixels valid in both, and how many pixels
    disagree by more than 0.01 px. ``job`` is the measurement image whose
    interface is checked (default: the scene's).
    """
    job = job or _jobs(scene, [MEASUREMENT])[0]
    out = render_geometric(cache.mitsuba_scene(job), camera, spp=1, seed=0,
                           max_depth=scene.render.max_depth,
                           start_z_mm=_start_z(scene, job.interface),
                           return_landing=True)
    both = truth.valid & out["reached"]
    diff = np.linalg.norm(out["landing_mm"].astype(np.float64) - truth.landing_mm, axis=2)[both]
    px = scene.cameras.mm_per_px
    if diff.size == 0:
        return MeshCheck(pixels_compared=0)
    return MeshCheck(
        pixels_compared=int(diff.size),
        median_mm=float(np.median(diff)),
        p99_mm=float(np.percentile(diff, 99)),
        max_mm=float(diff.max()),
        median_px=float(np.median(diff) / px),
        p99_px=float(np.percentile(diff, 99) / px),
        pixels_over_0p01px=int(np.count_nonzero(diff > 0.01 * px)),
        reached_not_valid=int(np.count_nonzero(out["reached"] & ~truth.valid)),
    )


def _scene_comment(scene: Scene, camera: str, job: ImageJob, stream: int, variant: str,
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
            f"each ray started on z = {_start_z(scene, job.interface)!r} mm"
            + (f", with the pattern radiance of {traced_texture} in place of this file's."
               if traced_texture else "."),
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
            f"{image} is mitsuba.render(scene, seed={r.seed + stream}) of this file",
            f"({r.spp} samples per pixel) through fslab's sensor model:",
            "fslab.render.sensor.apply_sensor(radiance, the [sensor] of manifest.json,",
            f"stream={stream}) / {levels}.",
        ]
    imp = scene.imperfections
    if imp.blur_px or imp.sensor_noise:
        lines.append(f"The image was then degraded (fslab.render.sensor.degrade, before the "
                     f"sensor in physical mode): blur_px={imp.blur_px!r}, noise_scale="
                     f"{imp.sensor_noise!r}, stream={stream}.")
    filmed = _film_recipe(scene, job)
    if filmed or any(_pattern_offset_mm(scene, job)):
        lines.append("The image then went through the film's effects of its [imperfections] "
                     f"(fslab.render.film): {json.dumps(filmed)}"
                     + (", the pattern moved by backdrop_shift_mm (in this file too)."
                        if any(_pattern_offset_mm(scene, job)) else "."))
    return "\n".join(lines)


def _export_image_scene(
    export: SceneExport,
    plain: dict[str, tuple[dict[str, Any], str | None]],
    scene: Scene,
    cache: _SceneCache,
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
        if geometric and cache._in_solid(job, path_traced=True):
            # the radiance fslab's tracer saw, which the file holds raised by n^2
            radiance = export.plain(f"{job.name}_geometric", cache.description(job))[
                "pattern"]["emitter"]["radiance"]
            traced = str(radiance["filename"])
        plain[job.name] = (desc, traced)
    desc, traced_texture = plain[job.name]
    sensor, integrator = _physical_setup(scene, camera[1], stream)
    if geometric:
        sensor = {**sensor, "sampler": {**sensor["sampler"], "type": "multijitter"}}
    export.add(camera[0], job.name,
               {**desc, "sensor": sensor, "integrator": integrator},
               comment=_scene_comment(scene, camera[0], job, stream, variant, traced_texture))


def _say(line: str) -> None:
    """One line for the user on stderr (what was cleaned up, and why)."""
    print(f"fslab: {line}", file=sys.stderr)


def _height_truth(scene: Scene, surface: Surface) -> HeightTruth:
    fx, fy = scene.stack.footprint_mm
    step = scene.cameras.mm_per_px
    nx, ny = round(fx / step) + 1, round(fy / step) + 1
    x = np.linspace(-fx / 2, fx / 2, nx)
    y = np.linspace(-fy / 2, fy / 2, ny)
    xx, yy = np.meshgrid(x, y)
    return HeightTruth(x, y, surface.height_mm(xx, yy).astype(np.float32))


class CameraTruths:
    """The exact trace of each camera through a measured interface; the flat reference's once
    (with ``store``, once per image cache)."""

    def __init__(self, scene: Scene, timings: dict[str, Any],
                 store: ImageCache | None = None) -> None:
        self.scene = scene
        self.timings = timings
        self.store = store
        self._flat: dict[str, dict[str, Any]] = {}

    def camera(self, name: str, camera: PinholeCamera, surface: Surface,
               reference: PinholeCamera) -> CameraTruth:
        """The truth of ``camera``'s measurement; ``reference`` took the reference images."""
        t0 = time.perf_counter()
        if name not in self._flat:  # kept for every frame: only what the truth takes from it
            self._flat[name] = self._flat_trace(name, reference)
        truth = trace_camera(camera, surface, self.scene.stack, reference=reference)
        flat_ref = self._flat[name]
        key = f"truth_{name}_s"
        self.timings[key] = self.timings.get(key, 0.0) + time.perf_counter() - t0
        return CameraTruth(**truth, landing_flatref_mm=flat_ref["landing_mm"],
                           disp_flatref_px=flat_ref["disp_px"])

    def _flat_trace(self, name: str, reference: PinholeCamera) -> dict[str, Any]:
        """``landing_mm`` and ``disp_px`` of ``reference`` through the flat interface (from the
        store when it holds them)."""
        t0 = time.perf_counter()
        flat = self.scene.flat_interface()
        cached = False
        out: dict[str, Any]
        if self.store is None:
            out = trace_camera(reference, flat, self.scene.stack, landing_only=True)
        else:
            recipe = {"flat_trace": {"camera": reference.to_dict(), "interface": flat.to_config(),
                                     "stack": self.scene.to_dict()["stack"]}}
            out, cached = self.store.arrays(
                recipe, ["landing_mm", "disp_px"],
                lambda: trace_camera(reference, flat, self.scene.stack, landing_only=True))
        self.timings.setdefault("flat_traces", {})[name] = {
            "seconds": time.perf_counter() - t0, "cached": cached}
        return out


def _worse(a: MeshCheck | None, b: MeshCheck) -> MeshCheck:
    """The mesh check with the larger 99th percentile (a time series keeps its worst frame)."""
    if a is None or not (a.p99_mm >= b.p99_mm):
        return b
    return a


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
    jobs = _jobs(scene, images)
    # the truth follows the interface being measured, rendered or not
    measured = [j for j in jobs if j.measures] or _jobs(scene, [MEASUREMENT])
    with RunWriter(out_dir, overwrite=overwrite, report=_say) as writer:
        active_variant = select_variant(variant)
        if on_start is not None:
            on_start()
        timings: dict[str, Any] = {"images": {}}
        cache = _SceneCache(scene, timings, image_cache)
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
                        image, dn, record = _render_or_reuse(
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
                            _export_image_scene(export, exported, scene, cache, (name, cam), job,
                                                stream, active_variant)
                            timings["export_scene_s"] = (timings.get("export_scene_s", 0.0)
                                                         + time.perf_counter() - t0)
                    if job.measures and job.interface is not None:
                        truth = truths.camera(name, cam, job.interface, posed[name])
                        writer.camera_truth(name, truth, frame=job.frame)
                        if check_mesh:
                            checks[name] = _worse(checks.get(name),
                                                  mesh_check(scene, cache, cam, truth, job))
                            bar.update(n)
                        del truth  # written: not held while the next camera is traced
                cache.retire(job, [j for j, _ in steps[step + 1:]], keep_arrays=export_scene)
                if job.measures and job.interface is not None:
                    writer.height_truth(_height_truth(scene, job.interface), frame=job.frame)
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
