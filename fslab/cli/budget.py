"""``fslab budget``: an error budget of a scene and method (see :mod:`fslab.benchmarks.budget`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from fslab.cli import flags
from fslab.cli.options import check_numbers, distinct_keys

__all__ = ["add_parser", "run"]

_DESCRIPTION = """\
An error budget: which imperfection of a real setup (a camera bumped after its
calibration, a shift plate thicker than stated, a target printed too large or not
level, a wrong refractive index or depth in the reconstruction, ...) moves the
reconstruction of SCENE by METHOD, and by how much. The plausible magnitudes and
their sources are the table benchmarks/budgets/magnitudes.toml. Two sweeps run on
the sweep engine (a local Dask cluster, resumable): each imperfection alone at
-1, -1/2, +1/2, +1 times its plausible magnitude (sensitivities and their
linearity), then a Monte Carlo over all of them at once (each uniform over its
band). Writes OUT/budget.md, budget.json, sensitivities.csv, monte_carlo.csv,
tornado.png and monte_carlo.png; the sweeps in OUT/oat and OUT/mc."""

_EPILOG = """\
examples:
  fslab budget plexiglas_wave_orx --method fsss -o runs/budget/orx_fsss
  fslab budget flat_plexiglas_20mm --method stereo --estimator dz --mc 40 \\
      --measured mean_height_error_rel_pct=0.353 -o runs/budget/flat_stereo
  fslab budget plexiglas_wave_orx --method fsss --scale thesis -o runs/budget/orx_2048"""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``budget`` subcommand."""
    p: argparse.ArgumentParser = sub.add_parser(
        "budget", help="error budget: sensitivities to a setup's imperfections, Monte Carlo",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", help="scene file, or the name of a shipped scene")
    p.add_argument("--method", choices=["fsss", "stereo"], required=True)
    p.add_argument("--estimator", choices=["dz", "slope", "exact"],
                   help="stereo: the height estimator followed (default dz, the thesis's)")
    flags.add_scale(p, "quick: 512 px cameras, minutes; thesis: the scene's 2048 px",
                    default="quick")
    flags.add_resolution(p, "sensor N x N px instead of the scale's, keeping the field of view")
    p.add_argument("--mc", type=int, default=24, metavar="N",
                   help="Monte Carlo cases (default 24)")
    flags.add_seed(p, 0, "Monte Carlo seed")
    p.add_argument("--imperfections", nargs="+", action="extend", metavar="NAME",
                   help="only these imperfections of the table (default: all that act on "
                        "the method)")
    p.add_argument("--measured", action="append", default=[], metavar="METRIC=VALUE",
                   help="a measured error to mark on the Monte Carlo figure, e.g. "
                        "amplitude_error_rel_pct=3 (repeatable)")
    flags.add_set(p, "an extra scene override (repeatable)")
    p.add_argument("--table", type=Path, help="another magnitudes table (TOML)")
    flags.add_workers(p, "local Dask workers")
    flags.add_out(p, "output folder: new, empty, or an earlier budget's (which it resumes)",
                  required=True, short=True)
    flags.add_overwrite(p, "start an earlier budget in DIR over: removes only the budget's own "
                           "files (oat/, mc/, budget.*, the csv tables and figures)")
    flags.add_keep_runs(p, "keep every case's run directory (images, truth, reconstructions; "
                           "about 2.3 GB for a quick stereo budget) under DIR/oat/runs and "
                           "DIR/mc/runs; by default each is removed once its rows are recorded")
    flags.add_quiet(p, "no progress bars")
    return p


def _measured(items: list[str]) -> dict[str, float]:
    from fslab.benchmarks.budget import METRICS

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in METRICS:
            raise ValueError(f"--measured {item!r}: expected METRIC=VALUE with METRIC one of "
                             + ", ".join(METRICS))
        try:
            out[key] = float(value)
        except ValueError:
            raise ValueError(f"--measured {item!r}: {value!r} is not a number") from None
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``fslab budget``; returns the exit status."""
    from fslab.benchmarks.budget import run_budget

    if args.mc < 2:
        raise ValueError(f"--mc {args.mc}: need at least 2 Monte Carlo cases")
    # the sensor's range is the scene's (fslab.sections.CameraSetup.with_resolution)
    check_numbers(args, (("resolution", 8, 16384), ("workers", 1, None), ("seed", 0, None)))
    distinct_keys("--set", args.overrides)
    distinct_keys("--measured", args.measured)
    from fslab.rundir.outfolder import check_output_folder

    check_output_folder(args.out, "budget", flag="-o")  # a folder of the user's: refused now
    budget, paths = run_budget(
        args.scene, args.method, args.out, estimator=args.estimator, scale=args.scale,
        n_mc=args.mc, seed=args.seed, workers=args.workers, names=args.imperfections,
        measured=_measured(args.measured), overrides=args.overrides, table=args.table,
        resolution_px=args.resolution, progress=not args.quiet, keep_runs=args.keep_runs,
        overwrite=args.overwrite)
    top = sorted(budget.sensitivities, key=lambda s: -abs(s.at_plausible))
    for metric in ("amplitude_error_rel_pct", "mean_height_error_rel_pct"):
        ranked = [s for s in top if s.metric == metric]
        if ranked:
            lead = ", ".join(f"{s.imperfection} {s.at_plausible:+.3g}" for s in ranked[:3])
            print(f"{metric} at the plausible magnitudes: {lead}")
    for m in budget.monte_carlo:
        print(f"Monte Carlo {m.metric}: median {m.p50:+.4g}, 5-95 % [{m.p05:+.4g}, "
              f"{m.p95:+.4g}] ({m.n} cases)")
    for p in paths:
        print(f"wrote {p}")
    return 0
