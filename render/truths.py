"""The exact truth of a run: each camera's float64 trace through the measured interface, the
heights on the truth grid, and the check of the mesh render against the trace.

The trace itself is :func:`fslab.render.trace.trace_camera`; here it is run the way a run
needs it (the flat reference's trace once per camera, or once per image cache) and cut into
the records :mod:`fslab.rundir` writes.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fslab.camera import PinholeCamera
from fslab.render.image_cache import ImageCache
from fslab.render.jobs import ImageJob, image_jobs, start_z_mm
from fslab.render.recipe import image_recipe
from fslab.render.scene import Scene
from fslab.render.scenecache import SceneCache
from fslab.render.surfaces import Surface
from fslab.render.trace import trace_camera
from fslab.render.tracer import render_geometric
from fslab.rundir import MEASUREMENT, CameraTruth, HeightTruth, MeshCheck

__all__ = ["CameraTruths", "StoredCheck", "height_truth", "mesh_check", "worse_check"]


def height_truth(scene: Scene, surface: Surface) -> HeightTruth:
    """The heights of ``surface`` on the truth grid: the footprint at the cameras' pixel
    pitch, its edges included."""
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


@dataclass(frozen=True)
class StoredCheck:
    """Where :func:`mesh_check` keeps its result, and what it needs besides the image's
    recipe for the key.

    Parameters
    ----------
    store : ImageCache
    reference : PinholeCamera
        The camera that took the reference images (the truth's correspondences).
    variant : str
        The Mitsuba variant the check renders with.
    """

    store: ImageCache
    reference: PinholeCamera
    variant: str


def worse_check(a: MeshCheck | None, b: MeshCheck) -> MeshCheck:
    """The mesh check with the larger 99th percentile (a time series keeps its worst frame)."""
    if a is None or not (a.p99_mm >= b.p99_mm):
        return b
    return a



def mesh_check(
    scene: Scene, cache: SceneCache, camera: PinholeCamera, truth: CameraTruth,
    job: ImageJob | None = None, *, stored: StoredCheck | None = None,
) -> MeshCheck:
    """Central-ray landing points of the mesh render against the analytic trace.

    Statistics (mm and px) over pixels valid in both, and how many pixels
    disagree by more than 0.01 px. ``job`` is the measurement image whose
    interface is checked (default: the scene's). With ``stored``, the check is taken
    from its store when a run checked the same image's meshes before: the key is the
    image's recipe (the camera, the meshes, the stack, the render settings), the
    reference camera and the analytic interface, which fix both landings.
    """
    job = job or image_jobs(scene, [MEASUREMENT])[0]
    if stored is not None:
        meshes = None if job.interface is None else cache.parts_digest(job.interface)
        recipe = {"mesh_check": {
            "image": image_recipe(scene, camera, job, 0, stored.variant, meshes),
            "reference": stored.reference.to_dict(),
            "interface": None if job.interface is None else job.interface.to_config()}}
        names = [f.name for f in dataclasses.fields(MeshCheck)]
        kept, _ = stored.store.arrays(recipe, names, lambda: {
            k: np.asarray(v, dtype=np.int64 if isinstance(v, int) else np.float64) for k, v in
            mesh_check(scene, cache, camera, truth, job).to_dict().items()})
        return MeshCheck.from_dict({k: kept[k].item() for k in names})
    out = render_geometric(cache.mitsuba_scene(job), camera, spp=1, seed=0,
                           max_depth=scene.render.max_depth,
                           start_z_mm=start_z_mm(scene, job.interface),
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

