"""What a run builds once and renders many images from: the backdrops' textures, the
interface's meshes and the Mitsuba scenes.

:class:`SceneCache` holds them for one run (with an
:class:`~fslab.render.image_cache.ImageCache`, the backdrops' rasters for every run that
shares it) and lets each go as soon as no image left to render needs it.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.render import film
from fslab.render.image_cache import ImageCache
from fslab.render.jobs import ImageJob, pattern_offset_mm, printed_target
from fslab.render.mesh import MESH_ERROR_FIELDS, mesh_error
from fslab.render.mitsuba_scene import load_scene_dict, mesh_parts, radiance_texture, scene_dict
from fslab.render.patterns import RandomDots, backlit
from fslab.render.recipe import backdrop_recipe
from fslab.render.scene import Scene, calibration_target
from fslab.render.surfaces import Surface
from fslab.sections import CalibrationSetup

__all__ = ["SceneCache", "radiance_in_solid"]


class SceneCache:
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
                    {"raster": backdrop_recipe(self.scene, backdrop)}, ["raster"],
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
        """The meshes and dielectrics of ``surface``'s stack (None: no interface), built
        once; the manifest's mesh statistics keep each interface's (a series: its worst
        frame's)."""
        if surface is None:
            return None
        key = id(surface)
        if key not in self._parts or self._parts[key][0] is not surface:
            t0 = time.perf_counter()
            parts = mesh_parts(surface, self.scene.stack,
                               tolerance_mm=self.scene.render.mesh_tolerance_mm)
            self.timings[f"mesh_{surface.kind}_s"] = time.perf_counter() - t0
            top = parts[0][0]
            err = self._mesh_error(surface, parts)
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

    def _mesh_error(self, surface: Surface, parts: Any) -> dict[str, float]:
        """:func:`mesh_error` of the top mesh in ``parts`` against ``surface`` (from the
        store when it holds it: the same meshes of the same surface)."""
        top = parts[0][0]
        if self.store is None:
            return mesh_error(surface, top)
        recipe = {"mesh_error": {"meshes": self._digest(parts), "surface": surface.to_config()}}
        kept, _ = self.store.arrays(recipe, list(MESH_ERROR_FIELDS), lambda: {
            k: np.asarray(v, dtype=np.float64) for k, v in mesh_error(surface, top).items()})
        return {k: float(kept[k]) for k in MESH_ERROR_FIELDS}

    def _digest(self, parts: Any) -> str:
        if id(parts) not in self._digests:
            h = hashlib.sha256()
            for part, bsdf in parts:
                h.update(json.dumps([part.name, bsdf], sort_keys=True).encode())
                for array in (part.vertices_mm, part.faces, part.normals):
                    h.update(str(array.dtype).encode() + str(array.shape).encode())
                    h.update(np.ascontiguousarray(array).tobytes())
            self._digests[id(parts)] = h.hexdigest()
        return self._digests[id(parts)]

    def parts_digest(self, surface: Surface) -> str:
        """Digest of the meshes and dielectrics of ``surface``'s stack (what the renderer
        sees of it)."""
        return self._digest(self.parts(surface))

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
        need = {(j.backdrop, self.in_solid(j)) for j in remaining}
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
        return printed_target(self.scene)

    def in_solid(self, job: ImageJob, *, path_traced: bool = False) -> bool:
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
        if self.in_solid(job, path_traced=path_traced):
            texture = radiance_in_solid(texture, self._size(job), self.scene.stack)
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
                          pattern_offset_mm=pattern_offset_mm(self.scene, job))

    def _scene_key(self, job: ImageJob) -> tuple[str, float, int, tuple[float, float]]:
        return (job.backdrop, job.z_mm, id(self.parts(job.interface)),
                pattern_offset_mm(self.scene, job))

    def mitsuba_scene(self, job: ImageJob) -> Any:
        """The Mitsuba scene of ``job``; the scenes with the same backdrop share its texture."""
        key = self._scene_key(job)
        if key not in self._mi:
            shared = (job.backdrop, self.in_solid(job))
            if shared not in self._radiance:
                self._radiance[shared] = radiance_texture(self._emitted(job))
            self._mi[key] = load_scene_dict(self.description(job, self._radiance[shared]))
        return self._mi[key]



def radiance_in_solid(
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
