"""Start-up a user feels: ``fslab --help``, each subcommand's ``--help``, FCD against PIV.

Each number is the median wall time of ``--repeat`` runs of the command in a fresh
process (``subprocess``, so the interpreter's start and every import are counted, as a
user at a terminal pays them), printed next to its target and the median CPU time
(user + system of all its threads; the ratio of the engines in CPU time too):

- ``fslab --help`` within 0.3 s, and each ``fslab COMMAND --help`` within 0.5 s;
- with ``--fcd-run`` and ``--piv-run``: the whole ``fslab reconstruct RUN --method fsss``
  with ``--engine fcd`` on a checkerboard run (e.g. ``plexiglas_wave_orx_checkerboard``)
  at least 4x faster than ``--engine piv`` on the random-dot twin (``plexiglas_wave_orx``)
  at the same resolution. Both commands write ``RUN/recon/fsss`` (replaced on each run).
  Next to them, the floor of such a command (:func:`floor_code`): the interpreter, the
  libraries FS-SS computes with, the run's images and truth read, a result written; no
  command that reads and scores a run is faster, so ``PIV / floor`` bounds the ratio.

The machine may be shared: the load average before and after is printed with the
numbers, and the median of several runs is what is compared. The FCD and PIV commands
run in turn (FCD, PIV, FCD, PIV, ...), so that a change of the load meets both alike;
the ratio is the median of each pair's ratio.

Run::

    .venv/bin/python benchmarks/scripts/startup.py --repeat 7
    .venv/bin/python benchmarks/scripts/startup.py --repeat 3 --fcd-run /tmp/cb1024 \\
        --piv-run /tmp/dots1024
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Timing", "floor_code", "main", "median_wall_s", "paired_s"]

#: The targets (s) of the help texts.
MAIN_HELP_S = 0.3
COMMAND_HELP_S = 0.5
#: The least ratio of the PIV command's wall time, and of its CPU time, to the FCD
#: command's.
FCD_SPEED_RATIO = 4.0


@dataclass(frozen=True)
class Timing:
    """One measured command: its median wall time and the target it is held to."""

    label: str
    median_s: float
    target: str
    met: bool
    #: Median CPU time (user + system, all threads) of the command, s: on a shared machine
    #: it moves less with the load than the wall time does.
    cpu_s: float | None = None


def _timed(argv: Sequence[str]) -> tuple[float, float]:
    """Wall and CPU time (s) of one run of ``argv`` in a fresh process.

    Raises
    ------
    ValueError
        When the command fails (its exit status and last line of stderr).
    """
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    res = subprocess.run(list(argv), capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or [""])[-1]
        raise ValueError(f"{' '.join(argv)} exited {res.returncode}: {tail}")
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def median_wall_s(argv: Sequence[str], repeat: int) -> tuple[float, float]:
    """Median wall and CPU time (s) of ``repeat`` runs of ``argv``, a fresh process each.

    Raises
    ------
    ValueError
        When ``repeat`` is under 1, or the command fails (its exit status and last line
        of stderr).
    """
    return paired_s([argv], repeat)[0][:2]


def paired_s(argvs: Sequence[Sequence[str]], repeat: int
             ) -> list[tuple[float, float, list[float], list[float]]]:
    """Each command's median wall and CPU time (s) and every run's, over ``repeat``
    rounds in which the commands run in turn, a fresh process each.

    Raises
    ------
    ValueError
        When ``repeat`` is under 1, or a command fails.
    """
    if repeat < 1:
        raise ValueError(f"repeat={repeat} is out of range: must be >= 1")
    runs: list[list[tuple[float, float]]] = [[] for _ in argvs]
    for _ in range(repeat):
        for argv, out in zip(argvs, runs, strict=True):
            out.append(_timed(argv))
    return [(statistics.median(w for w, _ in out), statistics.median(c for _, c in out),
             [w for w, _ in out], [c for _, c in out]) for out in runs]


def _fslab(*args: str) -> list[str]:
    return [sys.executable, "-m", "fslab", *args]


def help_timings(repeat: int) -> list[Timing]:
    """``fslab --help`` and every subcommand's (and ``fslab bench`` tool's) ``--help``
    against their targets."""
    from fslab.cli.app import COMMANDS
    from fslab.cli.bench_tools import TOOLS

    # the interpreter's own start (site, the editable install's finder), for scale on a
    # shared machine: what fslab adds is the difference
    wall, cpu = median_wall_s([sys.executable, "-c", "pass"], repeat)
    out = [Timing("python -c pass", wall, "", True, cpu)]
    wall, cpu = median_wall_s(_fslab("--help"), repeat)
    out.append(Timing("fslab --help", wall, f"<= {MAIN_HELP_S} s", wall <= MAIN_HELP_S, cpu))
    for name in [*COMMANDS, *(f"bench {tool}" for tool in TOOLS)]:
        wall, cpu = median_wall_s(_fslab(*name.split(), "--help"), repeat)
        out.append(Timing(f"fslab {name} --help", wall, f"<= {COMMAND_HELP_S} s",
                          wall <= COMMAND_HELP_S, cpu))
    return out


def engine_timings(fcd_run: Path, piv_run: Path, repeat: int,
                   extra: Sequence[str] = ()) -> list[Timing]:
    """The whole FS-SS command with FCD on ``fcd_run`` and with PIV on ``piv_run``, in
    turn; the ratios are the medians of each pair's (wall and CPU)."""
    (fcd_s, fcd_cpu, fcd_walls, fcd_cpus), (piv_s, piv_cpu, piv_walls, piv_cpus) = paired_s(
        [_fslab("reconstruct", str(fcd_run), "--method", "fsss", "--engine", "fcd", "-q",
                *extra),
         _fslab("reconstruct", str(piv_run), "--method", "fsss", "--engine", "piv", "-q",
                *extra)], repeat)
    ratio = statistics.median(p / f for p, f in zip(piv_walls, fcd_walls, strict=True))
    cpu_ratio = statistics.median(p / f for p, f in zip(piv_cpus, fcd_cpus, strict=True))
    shown = " ".join(extra)
    return [Timing(f"reconstruct fsss fcd {shown}".rstrip(), fcd_s, "", True, fcd_cpu),
            Timing(f"reconstruct fsss piv {shown}".rstrip(), piv_s, "", True, piv_cpu),
            Timing(f"piv / fcd {shown}".rstrip(), ratio, f">= {FCD_SPEED_RATIO}x",
                   min(ratio, cpu_ratio) >= FCD_SPEED_RATIO, cpu_ratio)]


def floor_code(run: Path, out: Path) -> str:
    """Python source of what every FS-SS command on ``run`` pays before its own work.

    The interpreter, NumPy, the SciPy modules FS-SS computes with (``ndimage``, ``fft``,
    ``interpolate``, ``optimize``, ``sparse.linalg``: the engines, the integration, the
    level's and the scores' fits), OpenCV, the run's manifest, its two vertical-camera
    images and its truth (the landing maps and the height) read, and one array written
    to ``out`` as the command writes its maps.
    """
    return ("import numpy as np, cv2, scipy.ndimage, scipy.fft, scipy.interpolate, "
            "scipy.optimize, scipy.sparse.linalg\n"
            "from fslab.rundir import load_run\n"
            f"run = load_run({str(run)!r})\n"
            "ref = run.image('vertical', 'flat_reference')\n"
            "meas = run.image('vertical', 'measurement')\n"
            "t = run.truth('vertical')\n"
            "arrays = (t.landing_flatref_mm, t.landing_mm, t.valid, run.height_truth())\n"
            f"np.savez({str(out)!r}, x=np.asarray(ref[::16, ::16], dtype=np.float64))\n")


def floor_timing(run: Path, repeat: int) -> Timing:
    """The median of ``repeat`` fresh processes running :func:`floor_code` on ``run``."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        wall, cpu = median_wall_s([sys.executable, "-c",
                                   floor_code(run, Path(tmp) / "floor.npz")], repeat)
    return Timing("floor (python, numpy/scipy/cv2, read the run)", wall, "", True, cpu)


def main(argv: Sequence[str] | None = None) -> int:
    """Print each timing against its target; exit 1 when one is missed."""
    parser = argparse.ArgumentParser(prog="benchmarks/scripts/startup.py",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per command (median)")
    parser.add_argument("--fcd-run", type=Path, help="checkerboard run for the FCD command")
    parser.add_argument("--piv-run", type=Path, help="random-dot run for the PIV command")
    parser.add_argument("--no-help", action="store_true", help="skip the --help timings")
    args = parser.parse_args(argv)
    if (args.fcd_run is None) != (args.piv_run is None):
        parser.error("--fcd-run and --piv-run go together")
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"({os.cpu_count()} CPUs)")
    timings = [] if args.no_help else help_timings(args.repeat)
    if args.fcd_run is not None:
        timings += engine_timings(args.fcd_run, args.piv_run, args.repeat)
        timings += engine_timings(args.fcd_run, args.piv_run, args.repeat, ["--no-figures"])
        timings.append(floor_timing(args.piv_run, args.repeat))
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    width = max(len(t.label) for t in timings)
    print(f"{'command':{width}s}  {'wall':>8s}  {'cpu':>8s}  {'target':>9s}")
    for t in timings:
        unit = "x" if t.label.startswith("piv / fcd") else " s"
        verdict = "" if not t.target else ("met" if t.met else "MISSED")
        cpu = "" if t.cpu_s is None else f"{t.cpu_s:7.3f}{unit}"
        print(f"{t.label:{width}s}  {t.median_s:7.3f}{unit}  {cpu:>8s}  {t.target:>9s}  "
              f"{verdict}")
    return 0 if all(t.met for t in timings) else 1


if __name__ == "__main__":
    sys.exit(main())
