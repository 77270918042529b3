"""The ``fslab`` parser and the dispatch to its subcommands."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from fslab.cli import bench, budget, demo, export, importer, reconstruct, render, sweep
from fslab.heap import keep_freed_memory

__all__ = ["main"]

#: Subcommand modules, in ``--help`` order; each has ``add_parser`` and ``run``.
_COMMANDS = {"render": render, "import": importer, "reconstruct": reconstruct,
             "export": export, "bench": bench, "sweep": sweep, "budget": budget, "demo": demo}


def build_parser() -> argparse.ArgumentParser:
    """The ``fslab`` argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="fslab",
        description="Synthetic refraction-based free-surface measurement: render Mitsuba 3 "
                    "scenes of refractive interfaces over a backlit dot pattern with exact "
                    "truth, reconstruct the surface (FS-SS, Stereo-PIV-SS) and score it.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in _COMMANDS.values():
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fslab`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    from fslab.render.backend import BackendError

    keep_freed_memory()

    try:
        return _COMMANDS[args.command].run(args)
    except (ValueError, BackendError) as exc:
        print(f"fslab {args.command}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fslab {args.command}: interrupted; nothing partial was kept", file=sys.stderr)
        return 130
