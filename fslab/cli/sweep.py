"""``fslab sweep``: run a parameter sweep on Dask (see :mod:`fslab.benchmarks.sweep`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from fslab.cli import flags
from fslab.cli.options import check_numbers

__all__ = ["add_parser", "run"]

_DESCRIPTION = """\
Run a parameter sweep: a base scene plus axes over any scene field or method
parameter (the shipped specs: benchmarks/sweeps/*.toml; the format:
`python -m pydoc fslab.benchmarks.sweep`),
as a grid, a seeded random sample or one axis at a time around a baseline. Each
case (render + reconstruction + scores) is one Dask task, on a local cluster started here (--workers
processes, one thread each) or on a running scheduler (--scheduler). A case
that fails or whose worker dies is recorded with its error and the sweep goes
on. Results: OUT/cases/<case>.json (one per finished case, written
atomically), the tidy table OUT/results.csv (one row per case and
method/estimator; results.parquet too when pyarrow is installed), OUT/sweep.json
(time per case), run directories under OUT/runs/, and the study figure when the
spec names one. Re-running the same command resumes: finished cases are skipped.
Exit status: 0 when every case has a result (failed cases are results, listed
in the table), 2 on a bad spec, 130 when interrupted (re-run to resume)."""

_EPILOG = """\
examples:
  fslab sweep benchmarks/sweeps/orx_reversal.toml --out runs/sweeps/orx_reversal
  fslab sweep orx_reversal                   # the same shipped spec, by name
  fslab sweep benchmarks/sweeps/orientation.toml --workers 2 --export-dataset runs/ds
  fslab sweep SPEC.toml --scheduler tcp://10.0.0.5:8786 --runs /mnt/cluster/runs
  fslab sweep SPEC.toml --dry-run            # list the cases, run nothing"""


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an ``argparse`` subparsers object."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "sweep", help="run a parameter sweep (grid or random) on Dask, resumable",
        description=_DESCRIPTION, epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("spec", help="sweep spec (TOML), or the name of a shipped one "
                                "(orx_reversal, orx_reversal_truth, orientation, setup; "
                                "benchmarks/sweeps/)")
    flags.add_out(p, "output directory (default runs/sweeps/<sweep name>). Only a new or "
                     "empty folder, or one an earlier fslab sweep wrote (which is resumed), "
                     "is written; anything else is refused")
    flags.add_overwrite(p, "start an earlier fslab sweep folder over instead of resuming it: "
                           "remove its cases, runs, tables and sweep.json first; other files "
                           "in it are kept")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running dask.distributed scheduler, e.g. "
                        "tcp://host:8786 (default: a LocalCluster on this machine)")
    flags.add_workers(p, "local cluster: worker processes")
    p.add_argument("--threads", type=int, default=1, metavar="N",
                   help="threads per worker and Dr.Jit threads per case (default 1)")
    p.add_argument("--runs", type=Path, metavar="DIR",
                   help="run directories (default OUT/runs; with --scheduler a path the "
                        "workers share)")
    p.add_argument("--export-dataset", type=Path, metavar="DIR",
                   help="after the sweep, export the finished cases as a learning data set "
                        "(images, truth height and displacement, parameters; see "
                        "benchmarks/dataset.py); an earlier export there is replaced")
    p.add_argument("--retry-failed", action="store_true",
                   help="also re-run cases whose recorded result is a failure")
    p.add_argument("--allowed-failures", type=int, default=1, metavar="N",
                   help="local cluster: worker deaths one case may cause before it is "
                        "recorded as failed (default 1)")
    p.add_argument("--no-study", action="store_true",
                   help="skip the study figure named in the spec")
    p.add_argument("--dry-run", action="store_true",
                   help="validate the spec, list the cases and which are finished; run nothing")
    flags.add_quiet(p)
    return p


def _default_out(name: str) -> Path:
    return Path("runs") / "sweeps" / name


def _dry_run(args: argparse.Namespace) -> int:
    from fslab.benchmarks.shipped import resolve_sweep
    from fslab.benchmarks.sweep import expand_cases, load_spec
    from fslab.rundir.outfolder import check_output_folder

    spec = load_spec(resolve_sweep(args.spec))
    out = args.out or _default_out(spec.name)
    cases = expand_cases(spec)
    check_output_folder(out, "sweep")  # what the real run would refuse, refused here too
    done = 0
    for case in cases:
        finished = (not args.overwrite
                    and (out / "cases" / f"{case.name}.json").is_file())
        done += finished
        shown = {k: v for k, v in case.params.items() if k not in ("sweep",)}
        print(f"{case.name}  {'done' if finished else 'todo'}  {shown}")
    print(f"sweep {spec.name}: {len(cases)} cases ({spec.n_planned} planned), {done} finished, "
          f"{len(cases) - done} to run; out {out}")
    return 0


def _undo_fresh_folder(out: Path, *, keep: bool) -> None:
    """Remove what a sweep wrote in ``out`` before any case finished: the folder itself
    when this command made it, else (``keep``: it was empty) its contents."""
    import shutil

    if not keep:
        shutil.rmtree(out, ignore_errors=True)
        return
    for child in out.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)


def run(args: argparse.Namespace) -> int:
    """Execute ``fslab sweep`` with parsed arguments; returns the exit status."""
    try:
        return _run(args)
    except ValueError as exc:
        print(f"fslab sweep: error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from fslab.benchmarks.shipped import resolve_sweep
    from fslab.benchmarks.sweep import expand_cases, load_spec, run_sweep

    check_numbers(args, (("workers", 1, None), ("threads", 1, None),
                         ("allowed_failures", 0, None)))
    if args.dry_run:
        return _dry_run(args)
    spec = load_spec(resolve_sweep(args.spec))
    out: Path = args.out or _default_out(spec.name)
    if args.export_dataset is not None:  # refuse a bad target now, not after the sweep
        from fslab.benchmarks.dataset import check_export_target

        check_export_target(args.export_dataset, overwrite=True)
    from fslab import __version__
    from fslab.benchmarks.sweep.runner import check_scheduler_address
    from fslab.rundir.outfolder import prepare_output_folder

    # refused before the folder is made: a bad case, a bad scheduler address
    expand_cases(spec)
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)

    existed = out.exists()
    fresh = not existed or (out.is_dir() and not any(out.iterdir()))
    for removed in prepare_output_folder(out, "sweep", overwrite=args.overwrite,
                                         fslab_version=__version__):
        print(f"fslab sweep: --overwrite: removed {removed}", file=sys.stderr)
    try:
        summary = run_sweep(
            spec, out, scheduler=args.scheduler, workers=args.workers,
            threads_per_worker=args.threads, runs_dir=args.runs,
            retry_failed=args.retry_failed, allowed_failures=args.allowed_failures,
            progress=not args.quiet,
        )
    except ValueError:
        # refused before any case finished (a scheduler that does not answer): a folder
        # this command made, or found empty, is left as it was
        if fresh and not any((out / "cases").glob("*.json")):
            _undo_fresh_folder(out, keep=existed)
        raise
    except KeyboardInterrupt:
        print(f"fslab sweep: interrupted; finished cases are kept in {out / 'cases'} (see "
              f"{out / 'sweep.json'}); run the same command again to resume", file=sys.stderr)
        return 130
    if summary.n_run:
        per = f"{summary.seconds_per_case:.2f} s per case"
        comp = summary.compute_s_per_case
        if math.isfinite(comp):
            per += f", {comp:.2f} s compute per case on a worker"
        ran = (f"ran {summary.n_run} in {summary.wall_s:.1f} s on {summary.workers} "
               f"workers ({per})")
        if summary.retried:
            ran += f", {summary.retried} run again after their worker died"
    else:
        ran = "nothing to run"
    print(f"sweep {spec.name}: {summary.n_cases} cases, {summary.n_skipped} already finished, "
          f"{ran}; {summary.n_ok} ok, {summary.n_failed} failed")
    for table in summary.tables:
        print(f"wrote {table}")
    if spec.study and not args.no_study and summary.tables:
        from fslab.benchmarks.report.studies import make_study

        try:
            for path in make_study(out, out):
                print(f"wrote {path}")
        except ValueError as exc:  # the sweep itself is done: say why, keep status 0
            print(f"fslab sweep: study figure skipped: {exc}", file=sys.stderr)
    if args.export_dataset is not None:
        from fslab.benchmarks.dataset import export_sweep_dataset

        ds: Path = args.export_dataset
        # a data set written by an earlier run of this command is replaced; anything else
        # at that path was refused before the sweep ran
        info = export_sweep_dataset(out, ds, progress=not args.quiet, overwrite=True,
                                    report=lambda line: print(f"fslab sweep: {line}",
                                                              file=sys.stderr))
        print(f"wrote data set {info.path}: {info.n_samples} samples, "
              f"{info.bytes_total / 1e6:.1f} MB ({info.bytes_per_sample / 1e6:.2f} MB per sample)")
    return 0
