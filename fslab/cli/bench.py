"""``fslab bench``: run a benchmark suite, write its report, check it against thresholds.

Exit status: 0 done (and, with
``--check``, every threshold met), 1 ``--check`` found a case or metric worse
than its threshold (each named on stderr), 2 bad input (one line on stderr),
130 interrupted.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fslab.cli import flags
from fslab.cli.bench_tools import TOOLS, add_tools, run_tool
from fslab.cli.options import check_numbers, option_name

__all__ = ["add_parser", "run"]

_PROG = "fslab bench"


def _configure(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    from fslab.choices import ENGINES

    flags.add_suite(p, "quick (default): every thesis case at 256 px, a few minutes, so that "
                       "a first run shows what the suite does; thesis: the same cases at the "
                       "thesis camera (2048 px; 19-28 min with --jobs 2 on 2 cores, more on "
                       "slower ones), asked for by name", default="quick")
    flags.add_resolution(p, "sensor N x N px, same field of view; PIV windows scale with it "
                            "(default: the suite's, 2048 or 256)")
    p.add_argument("--engine", choices=ENGINES, default="piv",
                   help="displacement engine of every method: piv (default), fcd (Fourier "
                        "demodulation, on each case's checkerboard twin: the same setup over "
                        "a checkerboard whose period the case's largest displacement, from "
                        "the exact trace, stays within) or flow (OpenCV dense optical flow, "
                        "on the random dots)")
    flags.add_out(p, "report folder; runs go to DIR/runs/<case> (default runs/bench/<suite>, "
                     "runs/bench/<suite>-<engine> for another engine than piv). Only a new or "
                     "empty folder, or one an earlier fslab bench wrote, is written; "
                     "anything else is refused")
    flags.add_overwrite(p, "start over in an earlier fslab bench folder: remove its report, "
                           "results, figures and runs (image cache included) first; other "
                           "files in it are kept")
    p.add_argument("--only", nargs="+", action="extend", metavar="CASE",
                   help="run only these cases (see --list)")
    p.add_argument("--check", action="store_true",
                   help="exit 1 naming each case and metric worse than its threshold (and each "
                        "failed case)")
    p.add_argument("--thresholds", type=Path, metavar="FILE",
                   help="versioned thresholds file for --check (default: the one shipped "
                        "with fslab, benchmarks/thresholds.toml in the source tree)")
    p.add_argument("--jobs", type=flags.positive_int, default=1, metavar="N",
                   help="cases at once, each in its own process (default 1: in this process)")
    flags.add_reuse(p, "reuse a finished run of a case when it was rendered from exactly the "
                       "same scene (otherwise render again)")
    p.add_argument("--no-image-cache", action="store_true",
                   help="render every image of every case (by default an image that another "
                        "case rendered with the same recipe, e.g. the calibration targets and "
                        "the reference of the same cameras, is taken bit for bit from "
                        "OUT/runs/.image-cache)")
    p.add_argument("--no-peer", action="store_true",
                   help="skip the fslab-vs-OpenPIV PIV timing of the performance section (run "
                        "with the piv engine only)")
    flags.add_no_figures(p, "skip the report's 3-D / contour and fig. 5.16 figures (the runs' "
                            "own figures are still copied)")
    p.add_argument("--budgets", type=Path, metavar="DIR",
                   help="also report the error budgets in DIR's subfolders (fslab budget "
                        "outputs, e.g. benchmarks/results/budget): each thesis error against "
                        "its Monte Carlo, and the tolerances for 1 %%")
    p.add_argument("--scaling", type=Path, metavar="DIR",
                   help="also report the cost growth with the sensor resolution in DIR "
                        "(fslab bench scaling --out DIR, e.g. "
                        "benchmarks/results/scaling): time and peak memory of render, truth, "
                        "PIV, FS-SS and stereo at each resolution, with the log-log figure")
    p.add_argument("--list", action="store_true", help="list the suite's cases and exit")
    flags.add_quiet(p)
    return p


_DESCRIPTION = (
    "Render (or reuse) every case of a benchmark suite, run each method that applies (FS-SS; "
    "Stereo-PIV-SS with the dz, slope and exact estimators), score it against the exact "
    "surface and write DIR/report.md, DIR/report.html (self-contained), DIR/results.json and "
    "DIR/results.csv, with the thesis's numbers beside ours, figures, a performance section "
    "(render, PIV vs OpenPIV, end to end, memory) and, with --check, the regression check. A "
    "case that fails to render or reconstruct is reported as failed with its reason; the "
    "others still run. The other benchmarks are its tools: fslab bench TOOL --help."
)
_DESCRIPTION = textwrap.fill(_DESCRIPTION, 88)
_EPILOG = ("examples: fslab bench                       # the quick suite, 256 px\n"
           "          fslab bench --suite quick --only wave_ory_a10 flat20_a10 --check\n"
           "          fslab bench --suite quick --engine fcd\n"
           "          fslab bench --suite thesis --out benchmarks/results/thesis_2048 --reuse\n"
           "          fslab bench peer --run runs/orx --window 16   # a tool: TOOL --help")


class _Tools(argparse._SubParsersAction):
    """``fslab bench``'s tools; a suite option given before a tool's name is refused
    (one line) instead of being ignored."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        #: The suite options' defaults, by dest (set once the suite's options exist).
        self.suite_defaults: dict[str, object] = {}

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: str | Sequence[Any] | None, option_string: str | None = None
                 ) -> None:
        assert isinstance(values, list)
        for dest, default in self.suite_defaults.items():
            if getattr(namespace, dest, default) != default:
                parser.error(f"{option_name(dest)}: an option of the suite run; fslab bench "
                             f"{values[0]} reads only the options after its name")
        super().__call__(parser, namespace, values, option_string)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``bench`` subcommand to an ``argparse`` subparsers object.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()``.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (dispatch with :func:`run`).
    """
    p = subparsers.add_parser("bench", help="run the benchmark suite and write its report",
                              description=_DESCRIPTION, epilog=_EPILOG,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    _configure(p)
    tools = p.add_subparsers(dest="bench_tool", metavar="TOOL", action=_Tools,
                             title="tools (each with its own --help; without one, the suite "
                                   "runs)")
    assert isinstance(tools, _Tools)
    tools.suite_defaults = {a.dest: a.default for a in p._actions
                            if a.option_strings and a.dest != "help"}
    add_tools(tools)
    return p


def _command(args: argparse.Namespace) -> str:
    """The canonical command line of these arguments."""
    parts = ["fslab", "bench", "--suite", args.suite]
    if args.engine != "piv":
        parts += ["--engine", args.engine]
    if args.resolution:
        parts += ["--resolution", str(args.resolution)]
    parts += ["--out", str(args.out)]
    if args.only:
        parts += ["--only", *args.only]
    if args.check:
        parts.append("--check")
        if args.thresholds is not None:
            parts += ["--thresholds", str(args.thresholds)]
    if args.jobs != 1:
        parts += ["--jobs", str(args.jobs)]
    for flag in ("reuse", "overwrite", "no_image_cache", "no_peer", "no_figures"):
        if getattr(args, flag):
            parts.append("--" + flag.replace("_", "-"))
    for option in ("budgets", "scaling"):  # the report sections they add
        if getattr(args, option) is not None:
            parts += ["--" + option, str(getattr(args, option))]
    return shlex.join(parts)


def _error(msg: str, prog: str = _PROG) -> int:
    print(f"{prog}: error: {msg}".splitlines()[0], file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Run ``fslab bench`` with parsed arguments.

    Returns
    -------
    int
        0 done, 1 ``--check`` failed, 2 bad input, 130 interrupted.
    """
    if getattr(args, "bench_tool", None) in TOOLS:
        try:
            return run_tool(args.bench_tool, args)
        except ValueError as exc:
            return _error(str(exc), f"{_PROG} {args.bench_tool}")
    check_numbers(args, (("resolution", 8, 16384),))  # the scene's sensor range
    from fslab import __version__
    from fslab.benchmarks.report import check, load_thresholds, write_report
    from fslab.benchmarks.shipped import thresholds_path
    from fslab.benchmarks.suite import get_suite, run_suite
    from fslab.rundir.outfolder import prepare_output_folder

    if args.thresholds is not None and not args.check:
        return _error(f"--thresholds {args.thresholds}: only --check reads it; it would be "
                      "ignored here, leave it out or add --check")
    if args.no_peer and args.engine != "piv":
        return _error(f"--no-peer: the OpenPIV timing runs with --engine piv only; it would be "
                      f"ignored with --engine {args.engine}, leave it out")
    if args.check and args.engine != "piv":
        return _error(f"--check: the thresholds are the PIV engine's; run --engine "
                      f"{args.engine} without --check")
    try:
        cases = get_suite(args.suite, resolution_px=args.resolution, engine=args.engine)
    except ValueError as exc:
        return _error(str(exc))
    names = [c.name for c in cases]
    if args.list:
        for c in cases:
            print(f"{c.name:18s} {'+'.join(c.spec.methods):12s} {c.title}")
        return 0
    if args.only:
        unknown = [n for n in args.only if n not in names]
        if unknown:
            return _error(f"--only: no case {', '.join(map(repr, unknown))} in suite "
                          f"{args.suite} (fslab bench --suite {args.suite} --list)")
        cases = tuple(c for c in cases if c.name in set(args.only))
    if args.out is None:
        folder = args.suite if args.engine == "piv" else f"{args.suite}-{args.engine}"
        args.out = Path("runs") / "bench" / folder
    thresholds = None
    if args.check:
        try:
            thresholds = load_thresholds(args.thresholds or thresholds_path(), args.suite,
                                         cases=names)
        except ValueError as exc:
            return _error(str(exc))
    if args.budgets is not None:
        from fslab.benchmarks.budget_summary import load_budgets

        try:
            load_budgets(args.budgets)  # refused before hours of work, not after
        except ValueError as exc:
            return _error(f"--budgets: {exc}")
    if args.scaling is not None:
        from fslab.benchmarks.report.writers import scaling_summary

        try:
            scaling_summary(args.scaling)  # refused before hours of work, not after
        except ValueError as exc:
            return _error(f"--scaling: {exc}")
    out = Path(args.out)
    try:
        if args.overwrite and args.reuse:
            raise ValueError("--overwrite removes the runs that --reuse would reuse: give one")
        removed = prepare_output_folder(out, "bench", overwrite=args.overwrite,
                                        fslab_version=__version__)
    except ValueError as exc:
        return _error(str(exc))
    if removed:
        print(f"{_PROG}: --overwrite: removed {', '.join(p.name for p in removed)} from {out}",
              file=sys.stderr)
    command = _command(args)
    print(f"{_PROG}: suite {args.suite}, engine {args.engine}, {len(cases)} cases -> {out}",
          file=sys.stderr)
    t0 = time.perf_counter()
    try:
        result = run_suite(cases, out, suite=args.suite, resolution_px=args.resolution,
                           reuse=args.reuse, jobs=args.jobs, progress=not args.quiet,
                           peer=not args.no_peer and args.engine == "piv", command=command,
                           engine=args.engine, image_cache=not args.no_image_cache)
        chk = None if thresholds is None else check(result.rows, thresholds,
                                                    resolution_px=args.resolution)
        paths = write_report(result, out, check_result=chk, figures=not args.no_figures,
                             budgets=args.budgets, scaling=args.scaling)
    except ValueError as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        print(f"{_PROG}: interrupted", file=sys.stderr)
        return 130
    n_ok = sum(r.ok for r in result.rows)
    print(f"{len(result.cases)} cases, {n_ok} of {len(result.rows)} method rows ok, "
          f"{time.perf_counter() - t0:.0f} s")
    for r in result.failed:
        print(f"  FAILED {r.case} {r.method_key}: {r.error}")
    print(f"wrote {paths['md']}, {paths['html'].name}, {paths['json'].name}, "
          f"{paths['csv'].name}")
    if chk is not None:
        if chk.note:
            print(f"check: note: {chk.note}", file=sys.stderr)
        for k in chk.known:
            print(f"check: {k}", file=sys.stderr)
        for v in chk.violations:
            print(f"check: {v.line()}", file=sys.stderr)
        if not chk.passed:
            print(f"{_PROG}: check failed: {len(chk.violations)} case/metric(s) worse than "
                  f"{chk.thresholds.path}", file=sys.stderr)
            return 1
        print(f"check passed: {chk.n_checked} thresholds met")
    return 0
