"""The ``fslab`` command line: the top layer, above every package it drives.

Subcommands: ``render`` (scene file to run directory), ``import`` (a lab's
setup file and camera images to run directory), ``reconstruct`` (run
directory to height map and scores), ``export`` (a reconstruction in the
formats other tools read), ``bench`` (the thesis suite and its report; with a
tool, the other benchmarks: ``fslab bench peer | real-pairs | scaling | engines |
thresholds | study | budgets``, :mod:`fslab.cli.bench_tools`), ``sweep``
(parameter studies on Dask), ``budget`` (an error budget) and ``demo`` (the
default scene end to end). Each lives in its own module of this package with an
``add_parser(subparsers)`` and a ``run(args) -> int``; the options several share
are defined once in :mod:`fslab.cli.flags`. Every subcommand has
``--help``; bad input gives a one-line reason and exit status 2, and leaves
no half-written output.
"""

from __future__ import annotations

from fslab.cli.app import main

__all__ = ["main"]
