"""Render speed: geometric tracer vs Mitsuba's stock path tracer at equal image noise.

Run as ``.venv/bin/python benchmarks/scripts/bench_render.py [--resolution 2048]``.

1. One full-size geometric-mode image (vertical camera, measurement through
   the Plexiglas wave): seconds and camera rays per second; and the same image as a run
   renders it, with the samples' landing points interpolated between the traced pixel
   corners (``render_geometric``'s ``landing_tolerance_px``): seconds (wall and CPU), the
   share of pixels traced in full, and its difference from the traced image.
2. The same scene with Mitsuba's ``path`` integrator at ``--path-spp``:
   seconds and camera samples per second; and the same render of the scene as
   physical mode builds it, with fslab's pattern texture in place of the ``bitmap``
   (``fslab.render.mitsuba_scene.radiance_texture``): the same image bit for bit,
   and its seconds beside the stock scene's.
3. Image noise on a central crop (``--crop`` px), each image against its own
   converged version (geometric at ``--ref-spp``, path at ``--path-ref-spp``):
   the geometric tracer's remaining error is anti-aliasing only; the path
   tracer's is Monte-Carlo noise, which falls as 1/sqrt(spp). The spp at which
   the path tracer reaches the geometric tracer's error is extrapolated from
   the measured noise, and its full-size time from the measured samples/s.

Errors are relative RMS (RMS difference / mean image) so Fresnel losses in the
path tracer do not bias the comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from fslab.camera import PinholeCamera
from fslab.render.backend import mitsuba, select_variant
from fslab.render.mitsuba_scene import (
    build_scene,
    load_scene_dict,
    mesh_parts,
    perspective_sensor,
    radiance_texture,
    scene_dict,
)
from fslab.render.scene import load_scene
from fslab.render.tracer import LANDING_TOLERANCE_PX, render_geometric
from fslab.scenes import DEFAULT_SCENE, scene_path

__all__ = ["main"]


def _crop(cam: PinholeCamera, size: int) -> tuple[PinholeCamera, int]:
    c0 = (cam.width_px - size) // 2
    return dataclasses.replace(cam, width_px=size, height_px=size, cx_px=cam.cx_px - c0,
                               cy_px=cam.cy_px - c0), c0


def _path(mi_scene: Any, cam: PinholeCamera, spp: int, seed: int,
          crop: tuple[int, int] | None = None) -> tuple[np.ndarray, float]:
    mi = mitsuba()
    desc = perspective_sensor(cam, spp=spp, seed=seed)
    if crop is not None:
        desc["film"].update(crop_offset_x=crop[0], crop_offset_y=crop[0], crop_width=crop[1],
                            crop_height=crop[1])
    sensor = mi.load_dict(desc)
    integ = mi.load_dict({"type": "path", "max_depth": 16})
    t0 = time.perf_counter()
    img = np.asarray(mi.render(mi_scene, sensor=sensor, integrator=integ, spp=spp, seed=seed))
    return img.reshape(img.shape[0], img.shape[1]), time.perf_counter() - t0


def _rel_rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.mean(b))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", type=int, default=2048)
    ap.add_argument("--spp", type=int, default=16, help="geometric spp (default 16)")
    ap.add_argument("--path-spp", type=int, default=16)
    ap.add_argument("--crop", type=int, default=256)
    ap.add_argument("--ref-spp", type=int, default=1024)
    ap.add_argument("--path-ref-spp", type=int, default=2048)
    ap.add_argument("--variant", default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    variant = select_variant(args.variant)
    scene = load_scene(scene_path(DEFAULT_SCENE), resolution_px=args.resolution)
    cam = scene.cameras.cameras(["vertical"])["vertical"]
    t0 = time.perf_counter()
    texture = scene.pattern.rasterize(scene.texel_mm)
    t_tex = time.perf_counter() - t0
    t0 = time.perf_counter()
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=scene.render.mesh_tolerance_mm)
    mi_scene = build_scene(texture, scene.pattern.size_mm, parts=parts)
    t_scene = time.perf_counter() - t0
    start_z = scene.interface.height_range_mm(scene.stack.footprint_mm)[1] + 5.0

    def geo(c: PinholeCamera, spp: int, tol: float = 0.0) -> tuple[np.ndarray, float]:
        t = time.perf_counter()
        img = render_geometric(mi_scene, c, spp=spp, seed=0, max_depth=12,
                               start_z_mm=start_z, landing_tolerance_px=tol)["image"]
        return img, time.perf_counter() - t

    geo(_crop(cam, 64)[0], args.spp)  # JIT warm-up
    geo(_crop(cam, 64)[0], args.spp, LANDING_TOLERANCE_PX)
    cpu = time.process_time()
    g_full, t_geo = geo(cam, args.spp)
    cpu_geo = time.process_time() - cpu
    cpu = time.process_time()
    t = time.perf_counter()
    fast = render_geometric(mi_scene, cam, spp=args.spp, seed=0, max_depth=12,
                            start_z_mm=start_z, landing_tolerance_px=LANDING_TOLERANCE_PX)
    t_fast, cpu_fast = time.perf_counter() - t, time.process_time() - cpu
    steps = (fast["image"].astype(np.float64) - g_full) * 255.0
    interpolated = {"landing_tolerance_px": LANDING_TOLERANCE_PX, "seconds": t_fast,
                    "cpu_seconds": cpu_fast, "traced_cpu_seconds": cpu_geo,
                    "pixels_traced_pct": 100.0 * float(fast["traced"].mean()),
                    "max_diff_8bit": float(np.abs(steps).max()),
                    "rms_diff_8bit": float(np.sqrt(np.mean(steps**2)))}
    del g_full, fast, steps
    rays = cam.width_px * cam.height_px * args.spp
    _path(mi_scene, _crop(cam, 64)[0], 4, 0)  # warm-up
    stock, t_path = _path(mi_scene, cam, args.path_spp, 0)
    samples = cam.width_px * cam.height_px * args.path_spp
    # physical mode's scene: fslab's pattern texture, no sampling distribution of the texels
    panel_scene = load_scene_dict(scene_dict(None, scene.pattern.size_mm, parts=parts,
                                             radiance=radiance_texture(texture)))
    _path(panel_scene, _crop(cam, 64)[0], 4, 0)  # warm-up
    panel, t_panel = _path(panel_scene, cam, args.path_spp, 0)
    if not np.array_equal(panel, stock):
        raise SystemExit("bench_render: the scene with fslab's pattern texture rendered a "
                         "different image from the stock scene's")
    del panel_scene, panel

    ccam, c0 = _crop(cam, args.crop)
    g_ref, _ = geo(ccam, args.ref_spp)
    g, _ = geo(ccam, args.spp)
    e_geo = _rel_rms(g, g_ref)
    p_ref, _ = _path(mi_scene, cam, args.path_ref_spp, 7, crop=(c0, args.crop))
    noise = {}
    for n in (args.path_spp, 4 * args.path_spp, 16 * args.path_spp):
        p, _ = _path(mi_scene, cam, n, 11, crop=(c0, args.crop))
        # P_n - P_ref has variance s^2/n + s^2/n_ref (independent seeds): remove the reference's
        noise[n] = _rel_rms(p, p_ref) / float(np.sqrt(1 + n / args.path_ref_spp))
    n_hi = max(noise)
    spp_equal = n_hi * (noise[n_hi] / e_geo) ** 2
    result = {
        "variant": variant,
        "resolution_px": args.resolution,
        "texture_texels": list(texture.shape),
        "rasterize_s": t_tex,
        "scene_build_s": t_scene,
        "geometric": {"spp": args.spp, "seconds": t_geo, "camera_rays_per_s": rays / t_geo,
                      "crop_rel_rms_error": e_geo},
        "geometric_interpolated": interpolated,
        "path": {"spp": args.path_spp, "seconds": t_path, "camera_samples_per_s": samples / t_path,
                 "crop_rel_rms_noise": noise},
        "path_fslab_texture": {"spp": args.path_spp, "seconds": t_panel,
                               "camera_samples_per_s": samples / t_panel,
                               "same_image": True, "speedup": t_path / t_panel},
        "path_spp_for_equal_noise": spp_equal,
        "path_seconds_for_equal_noise_extrapolated": t_path * spp_equal / args.path_spp,
    }
    result["speedup_at_equal_noise"] = (
        result["path_seconds_for_equal_noise_extrapolated"] / t_geo
    )
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
