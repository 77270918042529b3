"""Physical mode's path tracer: rays refracted into a solid land where Snell's law puts them.

The pattern is a linear ramp in x, so the radiance a path brings back is the x of its
landing point; the same rays through a uniform panel with the same seed (the same Fresnel
choices) divide it out. Each ray starts 1 mm above the interface on its float64 camera line,
so its float32 origin does not carry the 1600 mm camera distance's rounding.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fslab.render.backend import mitsuba
from fslab.render.imaging import physical_integrator
from fslab.render.mitsuba_scene import build_scene, mesh_parts
from fslab.render.scene import scene_from_dict
from tests.render._scenes import small_scene_dict

HEIGHT_MM = 20.0
INDEX = 1.49
SIZE_MM = 120.0

#: Landing error allowed (mm): twice the sum of the float32 roundings, each about 6e-8 of
#: the 120 mm panel (7e-6 mm): the ramp's value, its texel fraction, the barycentric hit on
#: the block's 120 mm triangles and the hit on the panel. Mitsuba's ``path`` lands these rays
#: (1 + max|p|) * RayEpsilon * tan(theta_t) short: 2.2e-4 mm at the centre, 5.7e-4 at 45 mm.
LANDING_TOL_MM = 5e-5


def _setup() -> tuple[Any, Any, Any, np.ndarray, np.ndarray]:
    """The flat 20 mm block's scenes (ramp and uniform panel), the 10° camera's rays, their
    float64 landing x and the x step of the refracted ray per mm of depth."""
    mi = mitsuba()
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
    ray = mi.Ray3f(mi.Point3f(*o32.T), mi.Vector3f(*d32.T))
    return scenes[0], scenes[1], ray, land_x, np.column_stack([hit, step_x])


def _landing_x(integrator: Any, ramp_scene: Any, flat_scene: Any, ray: Any, n: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Landing x (mm) of each ray through the ramp, and which rays were refracted."""
    mi = mitsuba()
    values = []
    for mi_scene in (ramp_scene, flat_scene):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(7, n)
        spec, _, _ = integrator.sample(mi_scene, sampler, ray, None, mi.Bool(True))
        values.append(np.asarray(mi.unpolarized_spectrum(spec)).ravel())
    ramp, flat = values
    through = flat > 0
    u = np.where(through, ramp / np.where(through, flat, 1.0), np.nan)
    # texel centres span the panel less half a texel at each side (bilinear, clamped)
    half = SIZE_MM / 1024 / 2
    return -SIZE_MM / 2 + half + u * (SIZE_MM - 2 * half), through


def test_physical_rays_land_where_snell_puts_them() -> None:
    ramp_scene, flat_scene, ray, land_x, _ = _setup()
    data = small_scene_dict({"kind": "flat", "height_mm": HEIGHT_MM}, index=INDEX)
    data["render"]["mode"] = "physical"
    integrator = physical_integrator(scene_from_dict(data))
    got, through = _landing_x(integrator, ramp_scene, flat_scene, ray, len(land_x))
    # the Fresnel choice sends about 4 % of the rays back up (they see no light)
    assert 0.9 < through.mean() < 1.0
    err = got[through] - land_x[through]
    assert np.abs(err).max() < LANDING_TOL_MM, np.abs(err).max()


def test_mitsubas_path_lands_short_by_its_spawn_offset() -> None:
    """What physical mode's own tracer avoids: Mitsuba's ``path`` starts the refracted ray
    (1 + max|p|) * RayEpsilon below the interface, so it lands short by that times
    tan(theta_t), toward the camera."""
    mi = mitsuba()
    ramp_scene, flat_scene, ray, land_x, hit_step = _setup()
    path = mi.load_dict({"type": "path", "max_depth": 16})
    got, through = _landing_x(path, ramp_scene, flat_scene, ray, len(land_x))
    hit, step_x = hit_step[:, :3], hit_step[:, 3]
    offset = (1.0 + np.abs(hit).max(axis=1)) * float(mi.math.RayEpsilon)
    short = (got - land_x)[through] / -step_x[through]  # mm of depth the ray lost
    np.testing.assert_allclose(short, offset[through],
                               atol=LANDING_TOL_MM / np.abs(step_x).min())
