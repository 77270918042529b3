"""Physical mode's path tracer against Mitsuba's ``path``: render time and landing shift.

Run as ``.venv/bin/python benchmarks/scripts/bench_path_tracer.py [--resolution 512]``.

The scene is the thesis's flat Plexiglas block (``flat_plexiglas_20mm``, 20 mm, n = 1.49) as
physical mode builds it, seen by the right stereo camera (10°) at ``--resolution`` px and
``--spp``. Both integrators render the same measurement image ``--pairs`` times, in turn
(``path`` first in even pairs, last in odd ones), so a busy host slows both alike; the
CPU seconds of each render (all threads of the process) and their medians are reported, with
their ratio. The images' difference is measured by PIV (64 px windows): the along-ray
spawn moves the pattern by ``path``'s landing shortfall, (1 + max|p|) * RayEpsilon *
tan(theta_t) over the pixel's footprint, and by nothing else.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from fslab.reconstruct.piv import PIVSettings, piv
from fslab.render.backend import mitsuba, select_variant
from fslab.render.mitsuba_scene import (
    load_scene_dict,
    mesh_parts,
    perspective_sensor,
    radiance_texture,
    scene_dict,
)
from fslab.render.path_tracer import path_integrator
from fslab.render.scene import load_scene
from fslab.render.scenecache import radiance_in_solid
from fslab.scenes import scene_path

__all__ = ["main"]


def _render(mi_scene: Any, sensor: Any, integrator: Any, spp: int) -> tuple[np.ndarray, float]:
    """One image and the process's CPU seconds for it."""
    mi = mitsuba()
    cpu = time.process_time()
    img = np.asarray(mi.render(mi_scene, sensor=sensor, integrator=integrator, spp=spp,
                               seed=0))
    return img.reshape(img.shape[0], img.shape[1]), time.process_time() - cpu


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", type=int, default=512)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    variant = select_variant(args.variant)
    mi = mitsuba()
    scene = load_scene(scene_path("flat_plexiglas_20mm"), resolution_px=args.resolution)
    cam = scene.cameras.cameras(["right"])["right"]
    texture = radiance_in_solid(scene.pattern.rasterize(scene.texel_mm), scene.pattern.size_mm,
                                scene.stack)
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=scene.render.mesh_tolerance_mm)
    mi_scene = load_scene_dict(scene_dict(None, scene.pattern.size_mm, parts=parts,
                                          radiance=radiance_texture(texture)))
    sensor = mi.load_dict(perspective_sensor(cam, spp=args.spp, seed=0))
    depth = scene.render.max_depth + 4
    integrators = {"path": mi.load_dict({"type": "path", "max_depth": depth}),
                   "along_ray": path_integrator(depth)}
    images: dict[str, np.ndarray] = {}
    for name, integ in integrators.items():  # JIT warm-up
        images[name], _ = _render(mi_scene, sensor, integ, args.spp)
    cpu: dict[str, list[float]] = {name: [] for name in integrators}
    for i in range(args.pairs):
        for name in (list(integrators) if i % 2 == 0 else list(integrators)[::-1]):
            _, seconds = _render(mi_scene, sensor, integrators[name], args.spp)
            cpu[name].append(seconds)
    med = {name: float(np.median(v)) for name, v in cpu.items()}
    field = piv(images["path"], images["along_ray"],
                settings=PIVSettings(window_px=(64, 64), n_passes=2))
    out = {
        "variant": variant, "resolution_px": args.resolution, "spp": args.spp,
        "pairs": args.pairs, "cpu_s": cpu, "median_cpu_s": med,
        "along_ray_over_path": med["along_ray"] / med["path"],
        "shift_along_ray_minus_path_px": {
            "u_median": float(np.nanmedian(field.u_px)),
            "v_median": float(np.nanmedian(field.v_px))},
        "loadavg": Path("/proc/loadavg").read_text().split()[:3]
        if Path("/proc/loadavg").exists() else None,
    }
    print(json.dumps(out, indent=1))
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
