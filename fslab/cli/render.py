"""``fslab render``: a scene file to a run directory."""

from __future__ import annotations

import argparse
import sys

from fslab.cli import flags
from fslab.cli.options import distinct_keys

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``render`` subcommand."""
    p: argparse.ArgumentParser = sub.add_parser(
        "render",
        help="render a scene file into a run directory",
        description=(
            "Render the images of every camera (calibration target at z = 0 and z = shift, "
            "reference without interface, flat-interface reference at the mean height, "
            "measurement through the interface), trace the exact truth, and write the run "
            "directory DIR atomically (manifest.json, images/, truth/, previews/). A scene "
            "with [series] is a time series: one measurement per frame (measurement_0000, "
            "...) with its own truth, sharing the target and reference images."
        ),
        epilog=(
            "example: fslab render scenes/plexiglas_wave_orx.toml -o runs/orx --resolution 512 "
            "--set interface.amplitude_mm=0.3\n"
            "         fslab render plexiglas_wave_ory -o runs/ory   (a shipped scene by name)\n"
            "         fslab render travelling_wave_series -o runs/tw --resolution 512 "
            "--cameras vertical   (20 frames)"
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scene", help="scene file (TOML), or the name of a shipped scene "
                                 "(plexiglas_wave_orx, ...)")
    flags.add_out(p, "run directory to create", required=True, short=True)
    flags.add_resolution(p, "sensor size N x N px, keeping the field of view (default: scene, "
                            "2048)")
    p.add_argument("--spp", type=int, metavar="N", help="samples per pixel (default: scene, 16)")
    p.add_argument("--mode", choices=["geometric", "physical"],
                   help="geometric: deterministic refracted rays, noise free; physical: "
                        "Mitsuba path tracer with Fresnel, optional thin lens, sensor noise")
    flags.add_variant(p, "Mitsuba variant (default: cuda_ad_mono if a GPU works, else "
                         "llvm_ad_mono, which needs a libLLVM >= 16; scalar_rgb needs none: "
                         "slow, the same geometric images)")
    p.add_argument("--cameras", nargs="+", action="extend", metavar="CAM",
                   help="subset of cameras: vertical left right (default: all)")
    p.add_argument("--images", nargs="+", action="extend", metavar="NAME",
                   help="subset of images: calib_z0 calib_z1 reference flat_reference "
                        "measurement (a time series: every frame) (default: all)")
    flags.add_set(p, "override a scene field, e.g. interface.mean_height_mm=12 (repeatable; "
                     "validated like the file)")
    flags.add_overwrite(p, "replace an existing run directory")
    p.add_argument("--no-previews", action="store_true", help="skip the PNG previews")
    p.add_argument("--no-mesh-check", action="store_true",
                   help="skip the mesh-vs-analytic central-ray cross-check")
    p.add_argument("--image-cache", metavar="DIR",
                   help="take each image whose recipe is already in DIR from there and keep "
                        "every image rendered there (fslab.render.image_cache; bit-identical "
                        "images; several renders may share DIR at once)")
    p.add_argument("--export-scene", action="store_true",
                   help="also write the scene of each image as Mitsuba 3 files: "
                        "DIR/scene/<camera>/<image>.xml (mitsuba.load_file opens it) with its "
                        "meshes (PLY) and pattern texture (EXR) under DIR/scene/")
    flags.add_quiet(p)
    return p


def _overrides(args: argparse.Namespace) -> list[str]:
    given: dict[str, str] = {}
    if args.spp is not None:
        given["render.spp"] = f"--spp {args.spp}"
    if args.mode is not None:
        given["render.mode"] = f"--mode {args.mode}"
    distinct_keys("--set", args.overrides, given)
    out = list(args.overrides)
    if args.spp is not None:
        out.append(f"render.spp={args.spp}")
    if args.mode is not None:
        out.append(f'render.mode="{args.mode}"')
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``fslab render``; returns the exit status."""
    from fslab.render.image_cache import ImageCache
    from fslab.render.run import render_run
    from fslab.render.scene import load_scene
    from fslab.scenes import resolve_scene

    scene = load_scene(resolve_scene(args.scene), overrides=_overrides(args),
                       resolution_px=args.resolution)

    def notices() -> None:  # once the arguments are checked: an error comes alone
        for s in scene.scaling:
            print(f"fslab render: {s.line()}", file=sys.stderr)
        for w in scene.warnings():
            print(f"fslab render: warning: {w}", file=sys.stderr)

    kwargs = {} if args.images is None else {"images": args.images}
    cache = None if args.image_cache is None else ImageCache(args.image_cache)
    out = render_run(scene, args.out, cameras=args.cameras, variant=args.variant,
                     overwrite=args.overwrite, progress=not args.quiet,
                     previews=not args.no_previews, check_mesh=not args.no_mesh_check,
                     export_scene=args.export_scene, on_start=notices, image_cache=cache,
                     **kwargs)
    print(f"wrote {out}")
    return 0
