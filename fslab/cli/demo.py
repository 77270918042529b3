"""``fslab demo``: the default scene rendered, reconstructed with FS-SS and summarised."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fslab.cli import flags
from fslab.cli.reconstruct import summary

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``demo`` subcommand."""
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="render the default scene (Plexiglas wave OrX), reconstruct it, summarise",
        description=(
            "Render the shipped scene plexiglas_wave_orx (mean 20 mm, amplitude 0.5 mm, "
            "wavelength 20 mm, n = 1.49) with the vertical camera and the +-10 deg stereo "
            "pair, run FS-SS on the vertical camera, and print the errors against the exact "
            "surface and where the run, previews and figures are."
        ),
    )
    flags.add_out(p, "output directory (default demo-out)", short=True, default=Path("demo-out"))
    flags.add_resolution(p, "sensor size (default 1024 for a quick demo; 2048 is the thesis "
                            "camera)", default=1024)
    flags.add_variant(p, "Mitsuba variant (default: automatic)")
    flags.add_quiet(p)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``fslab demo``; returns the exit status."""
    from fslab.reconstruct.fsss_run import reconstruct_fsss
    from fslab.render.run import render_run
    from fslab.render.scene import load_scene
    from fslab.rundir import load_run
    from fslab.scenes import DEFAULT_SCENE, scene_path

    scene = load_scene(scene_path(DEFAULT_SCENE), resolution_px=args.resolution)

    def notices() -> None:  # once the arguments are checked: an error comes alone
        for s in scene.scaling:
            print(f"fslab demo: {s.line()}", file=sys.stderr)

    run_dir = args.out / "render"
    render_run(scene, run_dir, variant=args.variant, overwrite=True, progress=not args.quiet,
               on_start=notices)
    manifest = load_run(run_dir).manifest
    print(f"rendered {scene.name} at {args.resolution} px with {manifest.variant} "
          f"in {manifest.timings['total_s']:.1f} s -> {run_dir}")
    print(f"  previews: {run_dir / 'previews'}")
    for cam, check in manifest.mesh_check.items():
        print(f"  mesh vs analytic trace ({cam}): median {check.median_px:.2e} px, "
              f"p99 {check.p99_px:.2e} px over {check.pixels_compared} pixels")
    result = reconstruct_fsss(run_dir, progress=not args.quiet)
    for line in summary(result):
        print(line)
    for w in result.warnings:
        print(f"fslab demo: warning: {w}", file=sys.stderr)
    print(f"  figures: {run_dir / 'recon' / 'fsss'}")
    return 0
