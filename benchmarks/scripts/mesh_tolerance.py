"""The interface mesh's error in pixels, with its tolerance fixed in mm and scaled with the pixel.

Run as ``.venv/bin/python benchmarks/scripts/mesh_tolerance.py [--resolutions 256 512]
[--scenes plexiglas_wave_orx ...] [--cameras vertical left]``.

Each shipped scene with a curved interface renders its measurement image at each resolution
twice: with the mesh tolerance fixed at the default 2e-4 mm (the reference camera's), and
scaled with the pixel, 2e-4 mm x (mm/px) / (the reference camera's mm/px), which keeps the
reference camera's tolerance in pixels. For each the table gives the top mesh's faces, the
run's mesh check (the mesh render's central rays against the analytic trace: 99th percentile
and largest landing error, in pixels, per camera) and the render's CPU seconds. A ray that
passes between two triangles shows in the largest error (one central ray 2.5 px off on the
circular wave at 512 px before the scenes were built with Embree's robust traversal).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from fslab.render.run import render_run
from fslab.render.scene import load_scene
from fslab.resolution import REFERENCE_MM_PER_PX
from fslab.rundir import load_run
from fslab.scenes import scene_path
from fslab.sections import RenderSettings

__all__ = ["main"]

#: ``render.mesh_tolerance_mm``'s default: the reference camera's tolerance.
FIXED_TOLERANCE_MM = RenderSettings().mesh_tolerance_mm

#: The shipped scenes whose interface is meshed finely (a flat is two faces).
SCENES = ("plexiglas_wave_orx", "plexiglas_wave_ory", "plexiglas_wave_oblique",
          "circular_wave_appB", "tank_droplet_ripple", "tank_two_source",
          "lens_spherical_convex", "lens_cylindrical_concave")


def measure(scene_name: str, resolution_px: int, cameras: list[str], fixed: bool,
            folder: Path) -> dict[str, Any]:
    """Render the measurement once and read its mesh statistics and mesh check."""
    scene = load_scene(scene_path(scene_name), resolution_px=resolution_px)
    tolerance_mm = FIXED_TOLERANCE_MM
    if not fixed:
        tolerance_mm = float(f"{tolerance_mm * scene.cameras.mm_per_px / REFERENCE_MM_PER_PX:.6g}")
    scene = load_scene(scene_path(scene_name), resolution_px=resolution_px,
                       overrides=[f"render.mesh_tolerance_mm={tolerance_mm}"])
    out = folder / f"{scene_name}_{resolution_px}_{'fixed' if fixed else 'scaled'}"
    t0 = time.process_time()
    render_run(scene, out, cameras=cameras, images=["measurement"], progress=False,
               previews=False)
    cpu_s = time.process_time() - t0
    manifest = load_run(out).manifest
    (stats,) = [v for k, v in manifest.mesh.items() if k != "flat_reference"]
    mm_px = scene.cameras.mm_per_px
    return {
        "scene": scene_name, "resolution_px": resolution_px,
        "tolerance": "fixed" if fixed else "scaled",
        "tolerance_mm": scene.render.mesh_tolerance_mm, "faces": int(stats["top_faces"]),
        "p99_px": {c: m.p99_px for c, m in manifest.mesh_check.items()},
        "max_px": {c: m.max_mm / mm_px for c, m in manifest.mesh_check.items()},
        "render_cpu_s": cpu_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolutions", type=int, nargs="+", default=[256, 512])
    parser.add_argument("--scenes", nargs="+", default=list(SCENES))
    parser.add_argument("--cameras", nargs="+", default=["vertical", "left", "right"])
    parser.add_argument("--json", type=Path, help="also write the rows here")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    print("| scene | px | tolerance | mm | faces | p99 px | max px | render CPU s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.scenes:
            for res in args.resolutions:
                for fixed in (True, False):
                    r = measure(name, res, args.cameras, fixed, Path(tmp))
                    rows.append(r)
                    p99 = " / ".join(f"{v:.4f}" for v in r["p99_px"].values())
                    top = " / ".join(f"{v:.4f}" for v in r["max_px"].values())
                    print(f"| {name} | {res} | {r['tolerance']} | {r['tolerance_mm']:.4g} | "
                          f"{r['faces']} | {p99} | {top} | {r['render_cpu_s']:.1f} |",
                          flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
