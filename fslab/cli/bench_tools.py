"""``fslab bench TOOL``: the benchmarks beside the suite, each a subcommand of ``fslab bench``.

``peer`` (fslab's PIV against OpenPIV and fluidimage on one pair), ``real-pairs`` (the
same on OpenPIV's recorded pairs), ``scaling`` (time and memory against the sensor
resolution), ``engines`` (the displacement engines side by side), ``thresholds`` (the
regression thresholds of a finished run), ``study`` (a finished sweep's study figure)
and ``budgets`` (several error budgets confronted with their Monte Carlo). They sit under
``fslab bench`` because each makes or reads a benchmark result folder (``fslab bench
--scaling DIR`` and ``--budgets DIR`` report the folders that ``scaling`` and
``budgets`` read); ``fslab sweep SPEC`` and ``fslab budget SCENE`` take a spec or scene by
name as their first word, which a subcommand word there would shadow.

Each tool's parser is built here, from :mod:`fslab.cli.flags`, and imports nothing
heavy; its run checks the numbers (:func:`fslab.cli.options.check_numbers`) and hands a
namespace of its own options to the benchmark's ``run_command``.
"""

from __future__ import annotations

import argparse
import shlex
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fslab import choices
from fslab.cli import flags
from fslab.cli.options import Bounds, check_numbers, each_at_least

__all__ = ["TOOLS", "Tool", "add_tools", "run_tool"]


def _wrap(text: str) -> str:
    """Each line of ``text`` filled to 88 columns, continuation lines indented."""
    return "\n".join(textwrap.fill(line, 88, subsequent_indent="  " if i else "")
                     for i, line in enumerate(text.splitlines()))


@dataclass(frozen=True)
class Tool:
    """One ``fslab bench`` tool.

    Parameters
    ----------
    help : str
        Its line in ``fslab bench --help``.
    description, epilog : str
        Its ``--help`` text.
    configure : callable
        Adds its options to a parser.
    bounds : tuple of Bounds
        The range of each numeric option (:func:`fslab.cli.options.check_numbers`).
    module : str
        The benchmark module whose ``run_command(args, command) -> exit status`` runs it,
        with the tool's own options and its canonical command line.
    each_bounds : tuple of (str, int)
        The lowest value of each element of a list option.
    """

    help: str
    description: str
    epilog: str
    configure: Callable[[argparse.ArgumentParser], None]
    bounds: tuple[Bounds, ...]
    module: str
    each_bounds: tuple[tuple[str, int], ...] = ()


# --------------------------------------------------------------------------- peer


def _peer(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", type=int, default=1024, metavar="N",
                   help="synthetic pair: image side (px), default 1024")
    p.add_argument("--window", type=int, default=32, metavar="N",
                   help="final window side (px), default 32")
    p.add_argument("--passes", type=int, default=3, metavar="N",
                   help="coarse-to-fine passes, each halving the window (default 3)")
    p.add_argument("--overlap", type=float, default=0.5, metavar="F",
                   help="window overlap fraction (default 0.5)")
    p.add_argument("--amplitude", type=float, default=3.0, metavar="PX",
                   help="synthetic pair: u amplitude (px); v is half (default 3)")
    p.add_argument("--wavelength", type=float, default=256.0, metavar="PX",
                   help="synthetic pair: wavelength (px, default 256)")
    flags.add_seed(p, 1, "synthetic pair: the dots' seed")
    flags.add_repeat(p, 3)
    flags.add_run(p, "use a rendered pair of this run directory instead of a synthetic one, "
                     "scored inside the region seen through the interface")
    p.add_argument("--camera", default="vertical",
                   help="--run: the camera (default vertical)")
    p.add_argument("--reference", default="flat_reference", choices=choices.PEER_REFERENCES,
                   help="--run: the reference image (default flat_reference; the stereo "
                        "cameras' is reference)")
    p.add_argument("--no-openpiv", action="store_true", help="skip the OpenPIV run")
    p.add_argument("--no-fluidimage", action="store_true",
                   help="skip the fluidimage run (the second peer: window offset, no image "
                        "deformation; fslab.benchmarks.peer_fluidimage)")
    p.add_argument("--compile-time", action="store_true",
                   help="also time the numba kernels' compilation and their cached load "
                        "(two fresh processes with an empty cache folder)")
    flags.add_json(p)


_PEER = Tool(
    help="fslab's PIV against OpenPIV and fluidimage on one pair",
    description=_wrap(
        "Time and score fslab's PIV against OpenPIV's windef multipass and fluidimage's "
        "WorkPIV on the same image pair, with the same windows (WINDOW * 2**(PASSES-1) down "
        "to WINDOW), overlap and passes: a synthetic pair of exact Gaussian dots with a "
        "known sine displacement, or with --run a camera's reference and measurement of a "
        "run directory, scored against the run's exact displacement. fslab runs with the "
        "peers' passes, on one core, with one more pass and with its default refinement. "
        "Prints accuracy (RMS and bias against the truth) and speed (vectors per second of "
        "the best of --repeat runs, CPU seconds, the load average) side by side, with the "
        "ratios to OpenPIV from the same run. The method: python -m pydoc "
        "fslab.benchmarks.peer_piv."),
    epilog="examples:\n"
           "  fslab bench peer --size 1024 --window 32 --passes 3\n"
           "  fslab bench peer --size 2048 --json out.json\n"
           "  fslab bench peer --run runs/orx --window 16 --repeat 5",
    configure=_peer,
    bounds=(("size", 32, 16384), ("window", 4, None), ("passes", 1, 8), ("overlap", 0, 0.9),
            ("amplitude", 0, None), ("wavelength", 2, None), ("seed", 0, None),
            ("repeat", 1, None)),
    module="fslab.benchmarks.peer_piv",
)


def _real_pairs(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pairs", nargs="+", choices=choices.REAL_PAIRS,
                   default=list(choices.REAL_PAIRS), help="the pairs (default both)")
    p.add_argument("--refine", nargs="+", type=int, default=[0, 4], metavar="N",
                   help="fslab's max_refine values to run (default 0 4: OpenPIV's passes, "
                        "and fslab's default refinement)")
    p.add_argument("--own", action="store_true",
                   help="also fslab's own schedule to the same final window (16 px: 32, 23, "
                        "16 px)")
    flags.add_json(p)


_REAL_PAIRS = Tool(
    help="fslab's PIV against OpenPIV on OpenPIV's recorded pairs",
    description=_wrap(
        "fslab's PIV against OpenPIV's windef multipass with its default settings (windows "
        "64, 32, 16 px, 50 % overlap) on the two real recordings OpenPIV ships (test1: "
        "511 x 369 px; test4: 1720 x 2304 px, a tank with a stirrer, which is left out). "
        "No truth: prints the RMS difference of u and v over every compared point and "
        "over those both engines keep. The method: python -m pydoc "
        "fslab.benchmarks.real_pairs."),
    epilog="examples:\n"
           "  fslab bench real-pairs                     # both pairs (~40 s)\n"
           "  fslab bench real-pairs --own               # and fslab's own schedule\n"
           "  fslab bench real-pairs --pairs test1 --json out.json",
    configure=_real_pairs,
    bounds=(),
    module="fslab.benchmarks.real_pairs",
    each_bounds=(("refine", 0),),
)

# --------------------------------------------------------------------------- scaling

#: What 4096 px needs, from the peaks measured at 512 and 1024 px
#: (:func:`fslab.benchmarks.scaling.memory_model`).
HELP_4096 = ("4096 px needs about 7 GiB (the render's peak, 6.0 GiB measured; FS-SS and "
             "stereo about 2.5 GiB each), extrapolated from the 512 and 1024 px peaks as a "
             "fixed part plus a part per pixel (about 0.4 GiB per Mpx for the render; 2048 px: "
             "about 2.4 GiB); once 2048 px is measured, about 3x its peak")


def _scaling(p: argparse.ArgumentParser) -> None:
    flags.add_out(p, "output folder: scaling.json, scaling.md, scaling.png, logs/ (each "
                     "process's output) and runs/<N>/ (the run directories)", required=True)
    p.add_argument("--resolutions", nargs="+", type=flags.positive_int,
                   default=list(choices.SCALING_RESOLUTIONS_PX), metavar="N",
                   help="sensor sizes N in px, each at least "
                        f"{choices.SCALING_MIN_RESOLUTION_PX} (default: "
                        + " ".join(map(str, choices.SCALING_RESOLUTIONS_PX)) + ")")
    p.add_argument("--scene", default=choices.SCALING_SCENE,
                   help="scene file or shipped scene name, not a time series "
                        f"(default {choices.SCALING_SCENE})")
    flags.add_keep_runs(p, "keep DIR/runs/<N>/ (default: each is deleted once its resolution "
                           "is measured; at 4096 px a run holds several GiB)")
    flags.add_no_figures(p, "reconstruct without the PNG figures (fslab reconstruct "
                            "--no-figures); default: with them, as fslab reconstruct does")
    flags.add_report_only(p, "scaling.md and scaling.png", "DIR/scaling.json")
    flags.add_quiet(p)


_SCALING = Tool(
    help="time and memory of each stage against the sensor resolution",
    description=_wrap(
        "How time and memory grow with the sensor resolution. For each N, render the "
        "scene with the vertical camera and the stereo pair in geometric mode (fslab "
        "render --resolution N: N x N px, the same field of view) and reconstruct it "
        "with FS-SS and with stereo (default estimators). Each stage (render, exact "
        "truth, PIV, FS-SS, stereo) runs in a process of its own; its time and peak "
        "resident memory (the process's VmHWM) are recorded. Writes DIR/scaling.json, "
        "DIR/scaling.md (a row per resolution, the growth exponents between the two "
        "largest) and DIR/scaling.png (time and memory against pixels, log-log)."),
    epilog="\n".join(_wrap(line) for line in (
        f"memory: {HELP_4096}. A resolution whose extrapolated "
        "peak exceeds the memory available gets a warning first.\n"
        "time: 512 and 1024 px take about 1.5 min on 2 cores; each doubling of N about "
        "3-4x more (roughly 3 min at 2048 px, 12 min at 4096 px).\n"
        "exit status: 0 when every stage ran, 1 when one failed (the report is still "
        "written), 2 for a bad option.\n"
        "example: fslab bench scaling --out /tmp/scaling --resolutions 512 1024").splitlines()),
    configure=_scaling,
    bounds=(),  # --resolutions: fslab.benchmarks.scaling.check_options
    module="fslab.benchmarks.scaling.runner",
)

# --------------------------------------------------------------------------- engines


def _engines(p: argparse.ArgumentParser) -> None:
    flags.add_out(p, "the comparison's folder; runs go to DIR/runs", required=True)
    flags.add_scale(p, "thesis: the reference camera, 2048 px (about an hour on 2 cores); "
                       "quick: 256 px (a few minutes)", default="thesis")
    p.add_argument("--engines", nargs="+", choices=choices.ENGINES,
                   default=list(choices.ENGINES), help="the engines (default all)")
    p.add_argument("--cases", nargs="+", choices=choices.COMPARISON_CASES,
                   default=list(choices.COMPARISON_CASES), metavar="CASE",
                   help="these cases only (default all: "
                        + ", ".join(choices.COMPARISON_CASES) + ")")
    p.add_argument("--wavelengths-px", nargs="*", type=int,
                   default=list(choices.COMPARISON_WAVELENGTHS_PX), metavar="N",
                   help="the resolution sweep's wavelengths in px (default "
                        + " ".join(map(str, choices.COMPARISON_WAVELENGTHS_PX))
                        + "; none: no sweep)")
    flags.add_reuse(p, "reuse finished runs rendered from exactly the same scene")
    flags.add_repeat(p, 3)
    flags.add_report_only(p, "engines.md and engines.png", "DIR/engines.json")
    p.add_argument("--retime", action="store_true",
                   help="time the engines again on DIR's runs (on a quiet machine, after "
                        "an engine changed), update DIR/engines.json and rewrite the report")
    flags.add_quiet(p)


_ENGINES = Tool(
    help="the displacement engines side by side",
    description=_wrap(
        "Run every displacement engine (PIV, FCD, optical flow) on the thesis cases that "
        "tell them apart, a wavelength sweep for their spatial resolution and a timed "
        "pair; write DIR/engines.md, engines.json and engines.png."),
    epilog="examples:\n"
           "  fslab bench engines --out benchmarks/results/engines     # 2048 px, ~1.5 h\n"
           "  fslab bench engines --out /tmp/engines --scale quick --engines piv fcd\n"
           "  fslab bench engines --out benchmarks/results/engines --report-only",
    configure=_engines,
    bounds=(("repeat", 1, None),),
    module="fslab.benchmarks.engine_comparison",
    each_bounds=(("wavelengths_px", 2),),  # two px a period at least
)

# --------------------------------------------------------------------------- thresholds


def _thresholds(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, metavar="DIR",
                   help="report folder of fslab bench (holds results.json), or that file")
    flags.add_suite(p, "suite name for the headers (default: the run's)")
    p.add_argument("--factor", type=float, default=2.0,
                   help="threshold = FACTOR x |measured|, more than 1 (default 2)")


_THRESHOLDS = Tool(
    help="print the regression thresholds (TOML) of a finished fslab bench run",
    description=_wrap(
        "Print the regression-thresholds block (TOML) of a finished fslab bench run: each "
        "checked metric at FACTOR x its measured value, floored, with the measured value "
        "and the thesis's number as comments. Paste it over the suite's block in "
        "benchmarks/thresholds.toml."),
    epilog="example:\n"
           "  fslab bench thresholds benchmarks/results/thesis_2048 > block.toml",
    configure=_thresholds,
    bounds=(("factor", 1, None),),  # more than 1: DeriveSettings
    module="fslab.benchmarks.derive_thresholds",
)

# --------------------------------------------------------------------------- study


def _study(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep_out", type=Path, metavar="SWEEP_OUT",
                   help="a finished sweep's output folder (fslab sweep --out)")
    flags.add_out(p, "where the figure and findings.md go (default: SWEEP_OUT; another "
                     "folder also gets results.csv without the machine's columns)")
    p.add_argument("--study", choices=choices.STUDIES, help="study (default: the spec's)")


_STUDY = Tool(
    help="draw a finished sweep's study figure and findings",
    description=_wrap(
        "Draw a sweep study's figure and findings from a finished sweep (its spec.toml "
        "and results.csv): writes DIR/<study>.png and DIR/findings.md. fslab sweep draws "
        "it at the end already when the spec names a study; this draws it again, or "
        "another study. The studies: python -m pydoc fslab.benchmarks.report.studies."),
    epilog="example:\n"
           "  fslab bench study runs/sweeps/orx_reversal --out "
           "benchmarks/results/sweeps/orx_reversal",
    configure=_study,
    bounds=(),
    module="fslab.benchmarks.report.studies",
)

# --------------------------------------------------------------------------- budgets


def _budgets(p: argparse.ArgumentParser) -> None:
    p.add_argument("folder", type=Path, metavar="FOLDER",
                   help="the folder whose subfolders hold the budgets (fslab budget -o "
                        "FOLDER/CASE)")


_BUDGETS = Tool(
    help="confront several error budgets with their measured errors",
    description=_wrap(
        "Confront the measured errors of several budgets (fslab budget outputs) with "
        "their Monte Carlo and derive the tolerances for 1 %: writes FOLDER/summary.md, "
        "summary.json and confrontation.png. fslab bench --budgets FOLDER adds the same "
        "to the benchmark report."),
    epilog="example:\n"
           "  fslab bench budgets benchmarks/results/budget",
    configure=_budgets,
    bounds=(),
    module="fslab.benchmarks.budget_summary",
)

#: The tools, in ``fslab bench --help`` order.
TOOLS: dict[str, Tool] = {"peer": _PEER, "real-pairs": _REAL_PAIRS, "scaling": _SCALING,
                          "engines": _ENGINES, "thresholds": _THRESHOLDS, "study": _STUDY,
                          "budgets": _BUDGETS}


def add_tools(subparsers: Any) -> None:
    """Add every tool of :data:`TOOLS` to ``fslab bench``'s subparsers."""
    for name, tool in TOOLS.items():
        p = subparsers.add_parser(name, help=tool.help, description=tool.description,
                                  epilog=tool.epilog,
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        tool.configure(p)


def _own(name: str, args: argparse.Namespace) -> tuple[argparse.Namespace, str]:
    """The tool's own options out of ``args`` (which holds the suite's defaults too) and
    the canonical command line they make."""
    p = argparse.ArgumentParser(add_help=False)
    TOOLS[name].configure(p)
    own = argparse.Namespace()
    parts = ["fslab", "bench", name]
    options: list[str] = []
    for action in p._actions:
        value = getattr(args, action.dest)
        setattr(own, action.dest, value)
        if not action.option_strings:  # a positional, in order
            parts.append(str(value))
        elif value != action.default:
            flag = action.option_strings[-1]  # the long spelling
            if isinstance(value, bool):
                options.append(flag)
            elif isinstance(value, list):
                options += [flag, *map(str, value)]
            else:
                options += [flag, str(value)]
    return own, shlex.join(parts + options)


def run_tool(name: str, args: argparse.Namespace) -> int:
    """Run the tool ``name`` with parsed arguments; returns its exit status.

    Raises
    ------
    ValueError
        A number out of its range, or the tool's own one-line refusal.
    """
    import importlib

    tool = TOOLS[name]
    own, command = _own(name, args)
    check_numbers(own, tool.bounds)
    for dest, lowest in tool.each_bounds:
        each_at_least(own, dest, lowest)
    run_command: Callable[[argparse.Namespace, str], int] = importlib.import_module(
        tool.module).run_command
    return run_command(own, command)
