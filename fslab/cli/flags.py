"""The options several subcommands share, each defined once.

A shared option has one spelling, one type, one metavar and one default rule
everywhere it appears (``--out DIR``, ``--repeat N``, ``--json FILE``, ...); only its
help text, which says what the option means to that command, is the command's own.
Numbers are parsed here and range-checked by the command with
:func:`fslab.cli.options.check_numbers`, so that a bad value is one line naming the
option, its value and the range.

This module imports nothing heavy: every parser is built for ``--help`` too.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from fslab.choices import SUITES

__all__ = ["add_json", "add_keep_runs", "add_no_figures", "add_out", "add_overwrite",
           "add_quiet", "add_repeat", "add_report_only", "add_resolution", "add_reuse",
           "add_run", "add_scale", "add_seed", "add_set", "add_suite", "add_variant",
           "add_workers", "positive_int"]


def positive_int(text: str) -> int:
    """An argparse ``type``: a whole number of at least 1 (``--jobs 0`` is refused)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: need at least 1")
    return value


def add_out(p: argparse.ArgumentParser, help: str, *, required: bool = False,
            short: bool = False, default: Path | None = None) -> None:
    """``--out DIR`` (and ``-o`` when ``short``): the folder a command writes."""
    names = ("-o", "--out") if short else ("--out",)
    p.add_argument(*names, type=Path, required=required, default=default, metavar="DIR",
                   help=help)


def add_run(p: argparse.ArgumentParser, help: str) -> None:
    """``--run RUN``: a run directory (``fslab render`` or ``fslab import`` output)."""
    p.add_argument("--run", type=Path, metavar="RUN", help=help)


def add_json(p: argparse.ArgumentParser) -> None:
    """``--json FILE``: also write the results as JSON."""
    p.add_argument("--json", type=Path, metavar="FILE",
                   help="also write the results to FILE (JSON)")


def add_repeat(p: argparse.ArgumentParser, default: int) -> None:
    """``--repeat N``: timing repeats, the best kept (the CPUs may be shared)."""
    p.add_argument("--repeat", type=int, default=default, metavar="N",
                   help=f"time each engine N times after a warm-up and keep the best "
                        f"(default {default}; the CPUs may be shared)")


def add_resolution(p: argparse.ArgumentParser, help: str, default: int | None = None) -> None:
    """``--resolution N``: the sensor N x N px, the same field of view."""
    p.add_argument("--resolution", type=int, default=default, metavar="N", help=help)


def add_suite(p: argparse.ArgumentParser, help: str, default: str | None = None) -> None:
    """``--suite {thesis,quick}``: a benchmark suite by name (:data:`fslab.choices.SUITES`)."""
    p.add_argument("--suite", choices=SUITES, default=default, help=help)


def add_scale(p: argparse.ArgumentParser, help: str, default: str) -> None:
    """``--scale {thesis,quick}``: the thesis's cameras, or the quick suite's smaller ones."""
    p.add_argument("--scale", choices=SUITES, default=default, help=help)


def add_seed(p: argparse.ArgumentParser, default: int, help: str) -> None:
    """``--seed N``: a random generator's seed."""
    p.add_argument("--seed", type=int, default=default, metavar="N",
                   help=f"{help} (default {default})")


def add_workers(p: argparse.ArgumentParser, help: str, default: int = 2) -> None:
    """``--workers N``: processes of the local Dask cluster."""
    p.add_argument("--workers", type=int, default=default, metavar="N",
                   help=f"{help} (default {default})")


def add_reuse(p: argparse.ArgumentParser, help: str) -> None:
    """``--reuse``: reuse a finished run rendered from exactly the same scene."""
    p.add_argument("--reuse", action="store_true", help=help)


def add_overwrite(p: argparse.ArgumentParser, help: str) -> None:
    """``--overwrite``: start an earlier output of the same command over."""
    p.add_argument("--overwrite", action="store_true", help=help)


def add_keep_runs(p: argparse.ArgumentParser, help: str) -> None:
    """``--keep-runs``: keep the run directories a command would remove."""
    p.add_argument("--keep-runs", action="store_true", help=help)


def add_no_figures(p: argparse.ArgumentParser, help: str) -> None:
    """``--no-figures``: skip the PNG figures."""
    p.add_argument("--no-figures", action="store_true", help=help)


def add_report_only(p: argparse.ArgumentParser, what: str, source: str) -> None:
    """``--report-only``: write the report ``what`` again from ``source``, running nothing."""
    p.add_argument("--report-only", action="store_true",
                   help=f"write {what} again from {source}, running nothing")


def add_set(p: argparse.ArgumentParser, help: str) -> None:
    """``--set FIELD=VALUE`` (repeatable, into ``overrides``): a scene field overridden."""
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="FIELD=VALUE", help=help)


def add_variant(p: argparse.ArgumentParser, help: str) -> None:
    """``--variant NAME``: the Mitsuba variant to render with."""
    p.add_argument("--variant", metavar="NAME", help=help)


def add_quiet(p: argparse.ArgumentParser, help: str = "no progress bar") -> None:
    """``-q``/``--quiet``: no progress bar."""
    p.add_argument("-q", "--quiet", action="store_true", help=help)
