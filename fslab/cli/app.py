"""The ``fslab`` parser and the dispatch to its subcommands."""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
import typing
from collections.abc import Sequence

from fslab.cli import bench, budget, demo, docs, export, importer, reconstruct, render, sweep
from fslab.heap import keep_freed_memory

__all__ = ["COMMANDS", "build_parser", "main", "version_text"]

#: Subcommand modules, in ``--help`` order; each has ``add_parser`` and ``run``.
COMMANDS = {"render": render, "import": importer, "reconstruct": reconstruct,
             "export": export, "bench": bench, "sweep": sweep, "budget": budget, "demo": demo,
             "docs": docs}


_EPILOG = """\
documentation: installed with fslab; `fslab docs` lists the pages (architecture, physics,
setup-file, run-directory, ...), `fslab docs PAGE` prints one, `fslab docs PAGE --path`
says where it is. `fslab COMMAND --help` for each command; start with `fslab demo`."""


def version_text() -> str:
    """fslab's version and the renderer's: the Mitsuba and Dr.Jit versions and the variant
    a render would use now (or why none works); a second line warns when Mitsuba or Dr.Jit
    is outside the tested range (:func:`fslab.render.backend.version_warning`)."""
    from fslab.render.backend import (
        BackendError,
        renderer_versions,
        select_variant,
        version_warning,
    )

    v = renderer_versions()
    try:
        variant = select_variant()
    except BackendError as exc:
        variant = f"none usable: {exc}".splitlines()[0]
    text = (f"fslab {v['fslab']} (Python {v['python']}; mitsuba {v['mitsuba']}, drjit "
            f"{v['drjit']}, variant {variant})")
    warning = version_warning(v)
    return text if warning is None else f"{text}\n{warning}"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line on stderr, exit status 2: the
    error and where the usage is (``fslab render --help``), not the usage block."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


class _Version(argparse.Action):
    """``--version``: print :func:`version_text` and exit 0."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0,
                         help="print fslab's version, Mitsuba's and Dr.Jit's, and the "
                              "Mitsuba variant a render would use, and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: object, option_string: str | None = None) -> None:
        print(version_text())
        parser.exit(0)


def build_parser() -> argparse.ArgumentParser:
    """The ``fslab`` argument parser with every subcommand."""
    parser = _Parser(
        prog="fslab",
        description=textwrap.fill(
            "Synthetic refraction-based free-surface measurement: render Mitsuba 3 scenes of "
            "refractive interfaces over a backlit dot pattern with exact truth, reconstruct "
            "the surface (FS-SS, Stereo-PIV-SS) and score it.", 88),
        epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action=_Version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fslab`` console script; returns the exit status."""
    args = build_parser().parse_args(argv)
    from fslab.render.backend import BackendError

    keep_freed_memory()

    try:
        return COMMANDS[args.command].run(args)
    except (ValueError, BackendError) as exc:
        print(f"fslab {args.command}: error: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fslab {args.command}: interrupted; nothing partial was kept", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (``fslab docs | head``): as a Unix filter does,
        # stop quietly; point stdout at /dev/null so the interpreter's flush at exit
        # does not raise a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
