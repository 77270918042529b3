"""``fslab export``: a reconstruction in the formats other PIV and analysis tools read."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``export`` subcommand."""
    from fslab.choices import EXPORT_FORMATS as FORMATS

    p: argparse.ArgumentParser = sub.add_parser(
        "export",
        help="write a reconstruction as OpenPIV text, MATLAB .mat or NetCDF",
        description=(
            "Write what `fslab reconstruct` left in RUN/recon/<method>/ in the formats PIV "
            "users exchange, into OUT (the run directory is not changed). txt: one file per "
            "camera, the columns x y u v flags mask of OpenPIV's text files in OpenPIV's frame "
            "(px, y up, v up; flags 0 valid, 1 invalid, 2 replaced; mask 1 masked out). mat: "
            "a MATLAB file with the heights (x_mm, y_mm, elevation_<estimator>_mm, ...) and "
            "units, and per camera PIVMat's vector struct and PIVlab's variables. "
            "nc: NetCDF 3, CF-1.8, with units and coordinates (xarray, ParaView, MATLAB ncread). "
            "A time series: every frame's files, named with the frame number (_0007), and "
            "<method>_series.nc with the heights on (time, y, x). OUT must be a new or empty "
            "folder or one an earlier export wrote (it holds .fslab-export.json, the list of "
            "its files); any other folder is not touched. The files land together or, if "
            "anything fails, not at all."
        ),
        epilog="example: fslab export runs/orx --method stereo --format nc mat -o exports/orx",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", type=Path, help="run directory (reconstructed)")
    p.add_argument("--method", choices=["fsss", "stereo"], default="fsss",
                   help="which reconstruction (default fsss)")
    p.add_argument("--format", nargs="+", choices=FORMATS, default=list(FORMATS),
                   dest="formats", help="formats to write (default: all)")
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the files an earlier export wrote in OUT (never other files)")
    return p


def _command(args: argparse.Namespace) -> str:
    """The command line, as the NetCDF files' ``history`` records it."""
    words = ["fslab", "export", str(args.run), "--method", args.method, "--format",
             *args.formats, "-o", str(args.out), *(["--overwrite"] if args.overwrite else [])]
    return shlex.join(words)


def run(args: argparse.Namespace) -> int:
    """Run ``fslab export``; returns the exit status."""
    from fslab.exports import export, export_series, load_reconstruction
    from fslab.rundir import load_run

    r = load_run(args.run)
    if r.series is not None:
        paths = export_series(r.recon_dir(args.method), args.method, r.scene.name, args.out,
                              args.formats, overwrite=args.overwrite, command=_command(args))
        print(f"wrote {len(paths)} files to {args.out} (each frame's, ending in its number"
              + (f", and {args.method}_series.nc with a time axis)" if "nc" in args.formats
                 else ")"))
        return 0
    rec = load_reconstruction(r.recon_dir(args.method), args.method, r.scene.name)
    for path in export(rec, args.out, args.formats, overwrite=args.overwrite,
                       command=_command(args)):
        print(f"wrote {path}")
    return 0
