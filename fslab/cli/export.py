"""``fslab export``: a reconstruction in the formats other PIV and analysis tools read."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from fslab.cli import flags

__all__ = ["add_parser", "run", "series_summary"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand."""
    from fslab.choices import EXPORT_FORMATS as FORMATS

    p: argparse.ArgumentParser = sub.add_parser(
        "export",
        help="write a reconstruction as OpenPIV text, MATLAB .mat or NetCDF",
        description=(
            "Write what `fslab reconstruct` left in RUN/recon/<method>/ in the formats PIV "
            "users exchange, into DIR (the run directory is not changed). txt: one file per "
            "camera, the columns x y u v flags mask of OpenPIV's text files in OpenPIV's frame "
            "(px, y up, v up; flags 0 valid, 1 invalid, 2 replaced; mask 1 masked out). mat: "
            "a MATLAB file with the heights (x_mm, y_mm, elevation_<estimator>_mm, ...) and "
            "units, and per camera PIVMat's vector struct and PIVlab's variables. "
            "nc: NetCDF 3, CF-1.8, with units and coordinates (xarray, ParaView, MATLAB ncread). "
            "A time series: every frame's files, named with the frame number (_0007), and "
            "<method>_series.nc with the heights on (time, y, x). DIR must be a new or empty "
            "folder or one an earlier export wrote (it holds .fslab-output.json, the list of "
            "its files); any other folder is not touched. The files land together or, if "
            "anything fails, not at all."
        ),
        epilog="example: fslab export runs/orx --method stereo --format nc mat -o exports/orx",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", type=Path, help="run directory (reconstructed)")
    p.add_argument("--method", choices=["fsss", "stereo"], default="fsss",
                   help="which reconstruction (default fsss)")
    # extend: `--format nc --format mat` writes both (a second --format would replace the first)
    p.add_argument("--format", nargs="+", choices=FORMATS, action="extend", default=None,
                   dest="formats", help="formats to write (default: all)")
    flags.add_out(p, "output folder", required=True, short=True)
    flags.add_overwrite(p, "replace the files an earlier export wrote in DIR (never other "
                           "files)")
    return p


def _command(args: argparse.Namespace) -> str:
    """The command line, as the NetCDF files' ``history`` records it."""
    words = ["fslab", "export", str(args.run), "--method", args.method, "--format",
             *args.formats, "-o", str(args.out), *(["--overwrite"] if args.overwrite else [])]
    return shlex.join(words)


def series_summary(paths: list[Path], method: str, out: Path) -> str:
    """What a time series' export wrote, as the one line it prints: the frames' files (if
    any format but ``nc`` was asked) and ``<method>_series.nc`` (if ``nc`` was)."""
    series_nc = [p for p in paths if p.name == f"{method}_series.nc"]
    what = ([f"{len(paths) - len(series_nc)} frame files, each name ending in its frame's "
             "number"] if len(paths) > len(series_nc) else [])
    what += [f"{p.name} with a time axis" for p in series_nc]
    return f"wrote {len(paths)} file{'s' * (len(paths) != 1)} to {out}: {', and '.join(what)}"


def _outside_run(out: Path, run: Path) -> None:
    """Refuse an ``-o`` that is the run directory or inside it: an export leaves the run as
    it was (a folder of files in ``recon/`` would be taken for part of the run)."""
    o, r = out.resolve(), run.resolve()
    if o == r or r in o.parents:
        raise ValueError(f"-o {str(out)!r} is inside the run directory {str(run)!r}: an "
                         "export does not change the run; choose a folder outside it")


def run(args: argparse.Namespace) -> int:
    """Run ``fslab export``; returns the exit status."""
    from fslab.exports import FORMATS, export, export_series, load_reconstruction
    from fslab.rundir import load_run

    if args.formats is None:
        args.formats = list(FORMATS)
    args.formats = list(dict.fromkeys(args.formats))  # each once, in the order given
    r = load_run(args.run)
    _outside_run(args.out, args.run)
    if r.series is not None:
        paths = export_series(r.recon_dir(args.method), args.method, r.scene.name, args.out,
                              args.formats, overwrite=args.overwrite, command=_command(args))
        print(series_summary(paths, args.method, args.out))
        return 0
    rec = load_reconstruction(r.recon_dir(args.method), args.method, r.scene.name)
    for path in export(rec, args.out, args.formats, overwrite=args.overwrite,
                       command=_command(args)):
        print(f"wrote {path}")
    return 0
