"""The ``fslab`` command line.

Subcommands: ``render`` (scene file to run directory), ``reconstruct`` (run
directory to height map and scores), ``bench`` (the thesis suite and its
report), ``sweep`` (parameter studies on Dask) and ``demo`` (the default scene
end to end). Every subcommand has ``--help``; bad input gives a
one-line reason and exit status 2, and leaves no half-written output.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

__all__ = ["main"]

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
DEFAULT_SCENE = SCENES_DIR / "plexiglas_wave_orx.toml"


def _add_render(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "render",
        help="render a scene file into a run directory",
        description=(
            "Render the images of every camera (calibration target at z = 0 and z = shift, "
            "reference without interface, flat-interface reference at the mean height, "
            "measurement through the interface), trace the exact truth, and write the run "
            "directory OUT atomically (manifest.json, images/, truth/, previews/)."
        ),
        epilog=(
            "example: fslab render scenes/plexiglas_wave_orx.toml -o runs/orx --resolution 512 "
            "--set interface.amplitude_mm=0.3"
        ),
    )
    p.add_argument("scene", type=Path, help="scene file (TOML), see scenes/")
    p.add_argument("-o", "--out", type=Path, required=True, help="run directory to create")
    p.add_argument("--resolution", type=int, metavar="N",
                   help="sensor size N x N px, keeping the field of view (default: scene, 2048)")
    p.add_argument("--spp", type=int, metavar="N", help="samples per pixel (default: scene, 16)")
    p.add_argument("--mode", choices=["geometric", "physical"],
                   help="geometric: deterministic refracted rays, noise free; physical: "
                        "Mitsuba path tracer with Fresnel, optional thin lens, sensor noise")
    p.add_argument("--variant", help="Mitsuba variant (default: cuda_ad_mono if a GPU works, "
                                     "else llvm_ad_mono)")
    p.add_argument("--cameras", nargs="+", metavar="CAM",
                   help="subset of cameras: vertical left right (default: all)")
    p.add_argument("--images", nargs="+", metavar="NAME",
                   help="subset of images: calib_z0 calib_z1 reference flat_reference "
                        "measurement (default: all)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a scene field, e.g. interface.mean_height_mm=12 (repeatable; "
                        "validated like the file)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing run directory")
    p.add_argument("--no-previews", action="store_true", help="skip the PNG previews")
    p.add_argument("--no-mesh-check", action="store_true",
                   help="skip the mesh-vs-analytic central-ray cross-check")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _window(text: str) -> tuple[int, int]:
    """Parse ``WxH`` (width x height, px) into PIV's (height, width)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--window {text!r}: expected WIDTHxHEIGHT in px, e.g. 36x50"
        ) from None
    return (h, w)


def _add_reconstruct(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reconstruct",
        help="reconstruct the interface height from a run directory",
        description=(
            "Run a reconstruction method on a run directory (rendered by `fslab render`, or "
            "real images laid out the same way) and write RUN/recon/<method>/: height map, "
            "PIV vectors, metrics.json (errors against the exact surface when the run has "
            "truth) and figures. fsss: Free-Surface Synthetic Schlieren (Moisy et al. 2009) "
            "with the vertical camera, flat_reference -> measurement. stereo: Stereo-PIV "
            "synthetic Schlieren with the left/right pair, reference -> measurement, "
            "calibrated from the target images; no flat reference needed."
        ),
        epilog=("examples: fslab reconstruct runs/orx --method fsss --window 36x50\n"
                "          fslab reconstruct runs/flat --method stereo --calibration pinhole"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", type=Path, help="run directory")
    p.add_argument("--method", choices=["fsss", "stereo"], default="fsss",
                   help="reconstruction method (default fsss)")
    p.add_argument("--window", type=_window, metavar="WxH",
                   help="final PIV window width x height in px (fsss default: 36 along the "
                        "wave, 50 across it for a cosine wave, else 36x36; stereo: 36x36)")
    p.add_argument("--overlap", type=float, default=0.5, help="window overlap (default 0.5)")
    p.add_argument("--passes", type=int, default=3, help="coarse-to-fine PIV passes (default 3)")
    p.add_argument("--no-correction", action="store_true",
                   help="fsss: plain linear FS-SS, no finite-amplitude correction")
    p.add_argument("--estimator", choices=["dz", "slope", "both"], default="both",
                   help="stereo: height from dz (thesis eq. 4.6), from the slope carried by "
                        "dx, dy (levelled by the mean of dz), or both (default)")
    p.add_argument("--calibration", choices=["pinhole", "soloff", "exact"], default="pinhole",
                   help="stereo: mapping function from the target images (pinhole, soloff) or "
                        "the run's exact cameras (default pinhole)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    if args.method == "stereo":
        from reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

        st = StereoRunSettings(window_px=args.window or (36, 36), overlap=args.overlap,
                               n_passes=args.passes, estimator=args.estimator,
                               calibration=args.calibration)
        report = reconstruct_stereo(args.run, st, progress=not args.quiet,
                                    figures=not args.no_figures)
        for est, m in report["metrics"].items():
            print(_summary({**report, "method": f"stereo/{est}", "metrics": m}))
    else:
        from reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss

        settings = FSSSRunSettings(window_px=args.window, overlap=args.overlap,
                                   n_passes=args.passes,
                                   finite_amplitude_correction=not args.no_correction)
        report = reconstruct_fsss(args.run, settings, progress=not args.quiet,
                                  figures=not args.no_figures)
        print(_summary(report))
    print(f"wrote {Path(args.run) / 'recon' / report['method']}")
    return 0


def _summary(report: dict[str, object]) -> str:
    m = report["metrics"]
    assert isinstance(m, dict)
    if m.get("status") == "failed":
        return f"{report['method']} on {report['scene']}: FAILED: {m.get('error')}"
    parts = [f"RMS error {m['rms_error_mm']:.4f} mm",
             f"mean height error {m['mean_height_error_rel_pct']:+.3f} %"]
    if m.get("amplitude_error_rel_pct") is not None:
        parts.append(f"amplitude {m['amplitude_error_rel_pct']:+.2f} %")
    if m.get("wavelength_error_rel_pct") is not None:
        parts.append(f"wavelength {m['wavelength_error_rel_pct']:+.2f} %")
    piv = report.get("piv_error_vs_truth")
    if isinstance(piv, dict) and "rms_px" in piv:
        parts.append(f"PIV RMS {piv['rms_px']:.3f} px")
    if m.get("correlation_sign") == -1:
        parts.append("AMPLITUDE REVERSED")
    return f"{report['method']} on {report['scene']}: " + ", ".join(parts)


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="render the default scene (Plexiglas wave OrX), reconstruct it, summarise",
        description=(
            "Render scenes/plexiglas_wave_orx.toml (mean 20 mm, amplitude 0.5 mm, wavelength "
            "20 mm, n = 1.49) with the vertical camera and the +-10 deg stereo pair, run FS-SS "
            "on the vertical camera, and print the errors against the exact surface and where "
            "the run, previews and figures are."
        ),
    )
    p.add_argument("-o", "--out", type=Path, default=Path("demo-out"), help="output directory")
    p.add_argument("--resolution", type=int, default=1024, metavar="N",
                   help="sensor size (default 1024 for a quick demo; 2048 is the thesis camera)")
    p.add_argument("--variant", help="Mitsuba variant (default: automatic)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _overrides(args: argparse.Namespace) -> list[str]:
    out = list(args.overrides)
    if args.spp is not None:
        out.append(f"render.spp={args.spp}")
    if args.mode is not None:
        out.append(f'render.mode="{args.mode}"')
    return out


def _cmd_render(args: argparse.Namespace) -> int:
    from render.run import render_run
    from render.scene import load_scene

    scene = load_scene(args.scene, overrides=_overrides(args), resolution_px=args.resolution)
    kwargs = {} if args.images is None else {"images": args.images}
    out = render_run(scene, args.out, cameras=args.cameras, variant=args.variant,
                     overwrite=args.overwrite, progress=not args.quiet,
                     previews=not args.no_previews, check_mesh=not args.no_mesh_check, **kwargs)
    print(f"wrote {out}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from fslab.rundir import load_run
    from reconstruct.fsss_run import reconstruct_fsss
    from render.run import render_run
    from render.scene import load_scene

    scene = load_scene(DEFAULT_SCENE, resolution_px=args.resolution)
    run_dir = args.out / "render"
    render_run(scene, run_dir, variant=args.variant, overwrite=True, progress=not args.quiet)
    run = load_run(run_dir)
    t = run.manifest["timings"]
    print(f"rendered {scene.name} at {args.resolution} px with {run.manifest['variant']} "
          f"in {t['total_s']:.1f} s -> {run_dir}")
    print(f"  previews: {run_dir / 'previews'}")
    for cam, check in run.manifest["mesh_check"].items():
        print(f"  mesh vs analytic trace ({cam}): median {check['median_px']:.2e} px, "
              f"p99 {check['p99_px']:.2e} px over {check['pixels_compared']} pixels")
    report = reconstruct_fsss(run_dir, progress=not args.quiet)
    print(_summary(report))
    print(f"  figures: {run_dir / 'recon' / 'fsss'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``fslab`` console script."""
    parser = argparse.ArgumentParser(
        prog="fslab",
        description="Synthetic refraction-based free-surface measurement: render Mitsuba 3 "
                    "scenes of refractive interfaces over a backlit dot pattern with exact truth.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_render(sub)
    _add_reconstruct(sub)
    from benchmarks import cli_bench, cli_sweep

    cli_bench.add_parser(sub)
    cli_sweep.add_parser(sub)
    _add_demo(sub)
    args = parser.parse_args(argv)
    handlers = {"render": _cmd_render, "reconstruct": _cmd_reconstruct, "demo": _cmd_demo,
                "sweep": cli_sweep.run, "bench": cli_bench.run}
    from render.backend import BackendError

    try:
        return handlers[args.command](args)
    except (ValueError, BackendError) as exc:
        print(f"fslab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fslab {args.command}: interrupted; nothing partial was kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
