"""``fslab import``: a lab's setup file and camera images to a run directory."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fslab.cli import flags

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``import`` subcommand."""
    p: argparse.ArgumentParser = sub.add_parser(
        "import",
        help="build a run directory from your own camera images and a setup file",
        description=(
            "Read a setup file (TOML: the cameras and which image files are theirs, the stack, "
            "the calibration target and its plane heights, PIV validation, masks; see "
            "`fslab docs setup-file`) and the images it names (TIFF 8/16-bit, PNG, EXR; names or "
            "globs relative to --images), check them, calibrate every camera from its target "
            "images, and write a run directory without truth that `fslab reconstruct` reads. "
            "Nothing is written unless every check passes."
        ),
        epilog=("example: fslab import tank.toml --images /data/2026-03-12 -o runs/tank\n"
                "         fslab reconstruct runs/tank --method stereo"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("setup", type=Path, help="setup file (TOML)")
    p.add_argument("--images", type=Path, required=True, metavar="DIR",
                   help="folder the setup's image names are relative to")
    flags.add_out(p, "run directory to write", required=True, short=True)
    flags.add_overwrite(p, "replace an existing run directory (never anything else)")
    flags.add_quiet(p)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``fslab import``; returns the exit status."""
    from fslab.reconstruct.labimport import import_run

    out = import_run(args.setup, args.images, args.out, overwrite=args.overwrite,
                     progress=not args.quiet,
                     report=lambda line: print(f"fslab import: {line}", file=sys.stderr))
    print(f"wrote {out}")
    return 0
