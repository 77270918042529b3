"""Physical mode's path tracer: rays refracted into a solid land where Snell's law puts them.

The pattern is a linear ramp in x, so the radiance a path brings back is the x of its
landing point; the same rays through a uniform panel with the same seed (the same Fresnel
choices) divide it out. Each ray starts 1 mm above the interface on its float64 camera line,
so its float32 origin does not carry the 1600 mm camera distance's rounding.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fslab.render.backend import mitsuba
from fslab.render.imaging import physical_integrator
from fslab.render.mitsuba_scene import build_scene, mesh_parts
from fslab.render.scene import scene_from_dict
from tests.render._scenes import small_scene_dict
from tests.render.test_backend import _without_llvm

HEIGHT_MM = 20.0
INDEX = 1.49
SIZE_MM = 120.0

#: Landing error allowed (mm): twice the sum of the float32 roundings, each about 6e-8 of
#: the 120 mm panel (7e-6 mm): the ramp's value, its texel fraction, the barycentric hit on
#: the block's 120 mm triangles and the hit on the panel. Mitsuba's ``path`` lands these rays
#: (1 + max|p|) * RayEpsilon * tan(theta_t) short: 2.2e-4 mm at the centre, 5.7e-4 at 45 mm.
LANDING_TOL_MM = 5e-5


def _setup() -> tuple[Any, Any, np.ndarray, np.ndarray, np.ndarray]:
    """The flat 20 mm block's scenes (ramp and uniform panel), the 10° camera's float32 rays
    (origins and directions, N x 6), their float64 landing x, and their hits on the
    interface with the x step of the refracted ray per mm of depth (N x 4)."""
    data = small_scene_dict({"kind": "flat", "height_mm": HEIGHT_MM}, index=INDEX, spp=4)
    data["stack"]["footprint_mm"] = [SIZE_MM, SIZE_MM]
    data["render"]["mode"] = "physical"
    scene = scene_from_dict(data)
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=1e-3)
    ramp = np.tile(np.linspace(0.0, 1.0, 1024, dtype=np.float32), (8, 1))
    scenes = [build_scene(tex, (SIZE_MM, SIZE_MM), parts=parts)
              for tex in (ramp, np.ones_like(ramp))]
    # the right camera, 10° off the vertical, over +-45 mm of the interface
    cam = scene.cameras.cameras(["right"])["right"]
    c = np.asarray(cam.centre_mm, dtype=np.float64)
    x = np.linspace(-45.0, 45.0, 91)
    xx, yy = np.meshgrid(x, x[::9])
    target = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, HEIGHT_MM)], axis=1)
    d = target - c
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = target - d * (1.0 / -d[:, 2:3])  # 1 mm above the interface
    o32, d32 = o.astype(np.float32), d.astype(np.float32)
    # float64 Snell's law of the float32 ray: hit, refract, down to the pattern
    o64, d64 = o32.astype(np.float64), d32.astype(np.float64)
    d64 /= np.linalg.norm(d64, axis=1, keepdims=True)
    hit = o64 + d64 * ((HEIGHT_MM - o64[:, 2]) / d64[:, 2])[:, None]
    sin_t = np.hypot(d64[:, 0], d64[:, 1]) / INDEX
    tan_t = sin_t / np.sqrt(1.0 - sin_t**2)
    step_x = tan_t * d64[:, 0] / np.hypot(d64[:, 0], d64[:, 1])
    land_x = hit[:, 0] + HEIGHT_MM * step_x
    return scenes[0], scenes[1], np.hstack([o32, d32]), land_x, np.column_stack([hit, step_x])


def _radiance(integrator: Any, mi_scene: Any, rays: np.ndarray) -> np.ndarray:
    """What ``integrator`` brings back along each ray, the sampler seeded alike for every
    scene (a ``scalar_*`` variant: one ray at a time, each with its own seed)."""
    import drjit as dr

    mi = mitsuba()
    sampler = mi.load_dict({"type": "independent"})
    if dr.is_jit_v(mi.Float):
        sampler.seed(7, len(rays))
        ray = mi.Ray3f(mi.Point3f(*rays[:, :3].T), mi.Vector3f(*rays[:, 3:].T))
        spec, _, _ = integrator.sample(mi_scene, sampler, ray, None, mi.Bool(True))
        return np.asarray(mi.unpolarized_spectrum(spec)).ravel()
    out = np.empty(len(rays))
    for i, r in enumerate(rays.astype(float)):
        sampler.seed(7 + i)
        spec, _, _ = integrator.sample(mi_scene, sampler,
                                       mi.Ray3f(mi.Point3f(*r[:3]), mi.Vector3f(*r[3:])),
                                       None, True)
        out[i] = mi.unpolarized_spectrum(spec)[0]
    return out


def _landing_x(integrator: Any, ramp_scene: Any, flat_scene: Any, rays: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Landing x (mm) of each ray through the ramp, and which rays were refracted."""
    ramp, flat = (_radiance(integrator, s, rays) for s in (ramp_scene, flat_scene))
    through = flat > 0
    u = np.where(through, ramp / np.where(through, flat, 1.0), np.nan)
    # texel centres span the panel less half a texel at each side (bilinear, clamped)
    half = SIZE_MM / 1024 / 2
    return -SIZE_MM / 2 + half + u * (SIZE_MM - 2 * half), through


def test_physical_rays_land_where_snell_puts_them() -> None:
    ramp_scene, flat_scene, rays, land_x, _ = _setup()
    data = small_scene_dict({"kind": "flat", "height_mm": HEIGHT_MM}, index=INDEX)
    data["render"]["mode"] = "physical"
    integrator = physical_integrator(scene_from_dict(data))
    got, through = _landing_x(integrator, ramp_scene, flat_scene, rays)
    # the Fresnel choice sends about 4 % of the rays back up (they see no light)
    assert 0.9 < through.mean() < 1.0
    err = got[through] - land_x[through]
    assert np.abs(err).max() < LANDING_TOL_MM, np.abs(err).max()


def test_mitsubas_path_lands_short_by_its_spawn_offset() -> None:
    """What physical mode's own tracer avoids: Mitsuba's ``path`` starts the refracted ray
    (1 + max|p|) * RayEpsilon below the interface, so it lands short by that times
    tan(theta_t), toward the camera."""
    mi = mitsuba()
    ramp_scene, flat_scene, rays, land_x, hit_step = _setup()
    path = mi.load_dict({"type": "path", "max_depth": 16})
    got, through = _landing_x(path, ramp_scene, flat_scene, rays)
    hit, step_x = hit_step[:, :3], hit_step[:, 3]
    offset = (1.0 + np.abs(hit).max(axis=1)) * float(mi.math.RayEpsilon)
    short = (got - land_x)[through] / -step_x[through]  # mm of depth the ray lost
    np.testing.assert_allclose(short, offset[through],
                               atol=LANDING_TOL_MM / np.abs(step_x).min())


def test_scalar_variant_lands_them_alike(tmp_path: Path) -> None:
    """``scalar_*`` variants (no libLLVM) run the same path tracer one ray at a time: a ray
    that leaves the scene ends its path there (it has no BSDF to ask)."""
    done = _without_llvm(
        "from fslab.render.backend import select_variant\n"
        "assert select_variant('scalar_rgb') == 'scalar_rgb'\n"
        "from tests.render.test_path_tracer import test_physical_rays_land_where_snell_puts_them"
        " as landing\n"
        "landing()\n", tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
