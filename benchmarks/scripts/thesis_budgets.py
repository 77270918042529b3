"""The error budget of every thesis case with a measured real-image error, and their summary.

Run as ``.venv/bin/python benchmarks/scripts/thesis_budgets.py [--scale quick|thesis]
[--out DIR] [--only CASE ...] [--imperfections NAME ... --tag TAG] [--mc N]
[--workers N]``.

Each case is one ``fslab budget`` (:func:`fslab.benchmarks.budget.run_budget`, resumable:
a second run skips the finished sweep cases) into ``DIR/<case>_<method>_<scale>/`` with
the thesis's measured errors marked; then ``fslab bench budgets
DIR`` confronts them and derives the tolerances for 1 % (``DIR/summary.md``). At the quick
scale (512 px) a stereo case takes about 12 min on 2 cores, all of them about 1.6 h; the
thesis scale (2048 px) about sixteen times that. A part of the table (``--imperfections``)
goes to ``DIR/<case>_<method>_<scale>_<TAG>/``, without the measured errors: its
sensitivities join the tolerances, not the confrontation.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from fslab.benchmarks.budget import run_budget
from fslab.benchmarks.budget_summary import write_summary

__all__ = ["CASES", "main"]


def _angles(a: float) -> str:
    return f"cameras.stereo_angles_deg=[{-a:g}, {a:g}]"


#: name -> (scene, method, overrides, the thesis's measured errors by metric)
CASES: dict[str, tuple[str, str, tuple[str, ...], dict[str, float]]] = {
    "orx": ("plexiglas_wave_orx", "fsss", (),
            {"amplitude_error_rel_pct": 3.0, "wavelength_error_rel_pct": 3.38,
             "mean_height_error_rel_pct": 2.0}),
    "flat20_a05": ("flat_plexiglas_20mm", "stereo", (_angles(5.0),),
                   {"mean_height_error_rel_pct": 0.097}),
    "flat20_a10": ("flat_plexiglas_20mm", "stereo", (),
                   {"mean_height_error_rel_pct": 0.353}),
    "flat20_a23p5": ("flat_plexiglas_20mm", "stereo", (_angles(23.5),),
                     {"mean_height_error_rel_pct": 0.073}),
    "glass1p88": ("flat_glass_1p88mm", "stereo", (), {"mean_height_error_mm": 0.2447}),
    "glass10": ("flat_glass_10mm", "stereo", (), {"mean_height_error_mm": 0.1623}),
    "ory": ("plexiglas_wave_ory", "stereo", (),
            {"amplitude_error_rel_pct": 8.0, "wavelength_error_rel_pct": 2.5}),
    "lens_concave": ("lens_cylindrical_concave", "stereo", (), {"max_abs_error_mm": 0.1788}),
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scale", choices=["quick", "thesis"], default="quick",
                   help="quick: 512 px (5-12 min a case on 2 cores); thesis: the reference "
                        "setup's 2048 px (hours a case)")
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/budget"),
                   help="the budgets' folders and the summary (default "
                        "benchmarks/results/budget)")
    p.add_argument("--only", nargs="+", choices=sorted(CASES), metavar="CASE",
                   help="these cases only: " + ", ".join(sorted(CASES)))
    p.add_argument("--imperfections", nargs="+", metavar="NAME",
                   help="a subset of the magnitudes table (default: every entry)")
    p.add_argument("--tag", help="with --imperfections: the folders' suffix")
    p.add_argument("--mc", type=int, default=24, help="Monte Carlo cases (default 24)")
    p.add_argument("--workers", type=int, default=2, help="local Dask workers (default 2)")
    p.add_argument("--keep-runs", action="store_true",
                   help="keep every case's run directory (2.3 GB a quick stereo budget)")
    args = p.parse_args(argv)
    if bool(args.tag) != bool(args.imperfections):
        p.error("--imperfections and --tag go together (a part of the table, its folders)")
    for name in args.only or CASES:
        scene, method, overrides, measured = CASES[name]
        folder = args.out / "_".join([name, method, args.scale, *([args.tag] if args.tag else [])])
        t0 = time.perf_counter()
        budget, _ = run_budget(scene, method, folder, scale=args.scale, workers=args.workers,
                               names=args.imperfections,
                               measured=None if args.tag else measured,
                               overrides=overrides, progress=True, n_mc=args.mc,
                               keep_runs=args.keep_runs)
        print(f"{name}: {len(budget.imperfections)} imperfections, "
              f"{time.perf_counter() - t0:.0f} s -> {folder}")
    for path in write_summary(args.out):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
