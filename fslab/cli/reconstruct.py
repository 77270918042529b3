"""``fslab reconstruct``: a run directory to a height map and its scores."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fslab import pivsettings as ps
from fslab.choices import FSSS_LEVELS, STEREO_LEVELS
from fslab.cli.options import Bounds, check_numbers, check_settings, given, refuse_unused
from fslab.runsettings import CALIBRATION, DISPLACEMENT
from fslab.spec import Setting

if TYPE_CHECKING:
    from fslab.reconstruct.fcd import FCDSettings
    from fslab.reconstruct.flow import FlowSettings
    from fslab.reconstruct.fsss_run import FSSSRunSettings
    from fslab.reconstruct.stereo_run import StereoRunSettings
    from fslab.rundir import ReconResult, Run, SeriesResult
    from fslab.sections import PIVValidation

__all__ = ["OPTION_SETTINGS", "add_parser", "check_options", "run", "series_table", "summary"]

#: The options that set a PIV setting, by their dest, and the setting they set (its
#: default, bounds and unit in their help and their check).
OPTION_SETTINGS: dict[str, Setting[Any]] = {
    "window": ps.WINDOW, "overlap": ps.OVERLAP, "passes": ps.N_PASSES, "refine": ps.REFINE,
    "median_threshold": ps.MEDIAN_THRESHOLD, "median_radius": ps.MEDIAN_RADIUS,
    "min_peak_ratio": ps.MIN_PEAK_RATIO, "replace": ps.REPLACE_OUTLIERS}


def _window(text: str) -> tuple[int, int]:
    """``--window WxH`` (width x height, px) as the (height, width) every other path reads:
    the one conversion (:func:`fslab.pivsettings.parse_wxh`)."""
    try:
        return ps.parse_wxh("--window", text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``reconstruct`` subcommand."""
    p: argparse.ArgumentParser = sub.add_parser(
        "reconstruct",
        help="reconstruct the interface height from a run directory",
        description=(
            "Run a reconstruction method on a run directory (rendered by `fslab render`, or "
            "real images laid out the same way) and write RUN/recon/<method>/: height.npz, "
            "vectors_<camera>.npz, result.json (settings, warnings, and errors against the "
            "exact surface when the run has truth) and figures. fsss: Free-Surface "
            "Synthetic Schlieren (Moisy et al. 2009) with the vertical camera, "
            "flat_reference -> measurement. stereo: Stereo-PIV synthetic Schlieren with the "
            "left/right pair, reference -> measurement, calibrated from the target images; "
            "no flat reference needed."
        ),
        epilog=("examples: fslab reconstruct runs/orx --method fsss --window 36x50\n"
                "          fslab reconstruct runs/lab --windows 64 32 16\n"
                "          fslab reconstruct runs/orx_checker --method fsss --engine fcd\n"
                "          fslab reconstruct runs/flat --method stereo --calibration pinhole"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", type=Path, help="run directory")
    p.add_argument("--method", choices=["fsss", "stereo"], default="fsss",
                   help="reconstruction method (default fsss)")
    p.add_argument("--engine", choices=["piv", "fcd", "flow"], default="piv",
                   help="displacement engine (fslab docs engines): piv (default; a "
                        "random-dot backdrop), fcd (fast checkerboard demodulation of a "
                        "checkerboard backdrop, per pixel) or flow (OpenCV's dense optical "
                        "flow of a random-dot backdrop); stereo runs fcd and flow on the pair "
                        "brought together by a flat layer's displacement")
    p.add_argument("--flow-method", choices=["dis", "farneback"], default=None,
                   help="flow: Dense Inverse Search (default) or Farneback")
    p.add_argument("--fcd-radius", type=_radius, default=None, metavar="R",
                   help="fcd: band-pass radius as a fraction of each carrier's wavenumber, "
                        "at most 0.7, or auto (default: as wide as the carriers allow, 0.7 "
                        "for a checkerboard seen square-on; the resolution is about a "
                        "period over R)")
    p.add_argument("--fcd-unwrap", action="store_true", default=None,
                   help="fcd: unwrap the phases to follow displacements beyond 0.4 of a "
                        "period that grow from small ones (default: mask them)")
    fs_along, fs_across = ps.THESIS_WINDOW_PX["fsss"]
    st = ps.wxh(ps.THESIS_WINDOW_PX["stereo"])
    p.add_argument("--window", type=_window, metavar="WxH",
                   help=f"final PIV window WIDTHxHEIGHT in px, each side >= "
                        f"{ps.MIN_WINDOW_PX} (default: the thesis window at the thesis camera, "
                        f"fsss {fs_along} px along a cosine wave and {fs_across} across, else "
                        f"{st}, kept at the same size in mm at the run's pixel size and short "
                        "against the wavelength)")
    p.add_argument("--windows", nargs="+", action="extend", metavar="W",
                   help="PIV: the window of every coarse-to-fine pass, first to last, in px: "
                        "a side (square) or WIDTHxHEIGHT, e.g. --windows 64 32 16 (OpenPIV's "
                        "default); each pass's grid steps by its window x (1 - overlap); exactly "
                        "these passes run, unless --refine adds some at the last. Replaces "
                        "--window "
                        "and --passes and the run's setup's windows_px (default: --passes "
                        "windows from twice the final one, or for stereo larger where the "
                        "flat layer's shift needs it, down to it, spaced geometrically: 2w, "
                        "1.41w, w for 3). The passes that ran are printed")
    p.add_argument("--overlap", type=float, default=None, help=ps.OVERLAP.help())
    p.add_argument("--passes", type=int, help=ps.N_PASSES.help() + "; see --windows")
    p.add_argument("--refine", type=int, metavar="N",
                   help="PIV: refinement passes at the final window after the coarse-to-fine "
                        "ones, stopped early when the field changes by < 0.01 px RMS, "
                        f"{ps.REFINE.range_text()} (default: the run's setup, else none "
                        "after --windows, which "
                        "are then exactly the passes that run, as OpenPIV's windef runs them, "
                        "and 4 after the default schedule)")
    p.add_argument("--no-correction", action="store_true", default=None,
                   help="fsss: plain linear FS-SS, no finite-amplitude correction")
    p.add_argument("--estimator", choices=["dz", "slope", "both", "exact", "all"],
                   default=None,
                   help="stereo: height from dz (the first-order stereo relation), from the "
                        "slope carried by dx, dy (levelled by the mean of dz), both "
                        "(default); exact: the surface whose refracted rays reproduce what "
                        "every camera saw (no linearisation, any orientation); all: the three")
    p.add_argument("--fit-index", action="store_true", default=None,
                   help="stereo, exact estimator: also estimate the liquid's refractive index "
                        "(the scene's is the start)")
    p.add_argument("--cameras", nargs="+", action="extend", metavar="CAM",
                   help="stereo: cameras to use (default: left right); the first two are the "
                        "pair of dz and slope, the exact estimator uses all (e.g. left right "
                        "vertical)")
    p.add_argument("--calibration", choices=CALIBRATION.choices, default=CALIBRATION.default,
                   help=CALIBRATION.help())
    p.add_argument("--displacement", choices=DISPLACEMENT.choices,
                   default=DISPLACEMENT.default, help=DISPLACEMENT.help())
    p.add_argument("--mask", action="append", default=[], metavar="[CAMERA=]FILE",
                   help="a mask image, the camera's size, in the sense --mask-sense says "
                        "(required with it); replaces the run's mask of that camera. Without "
                        "CAMERA= it is the method's first camera's (fsss: vertical). Repeat "
                        "per camera")
    p.add_argument("--mask-sense", choices=["keep", "exclude"],
                   help="what the non-zero pixels of every --mask file are: exclude (left "
                        "out, the sense of OpenPIV's and PIVlab's masks) or keep (the pixels "
                        "to correlate, the sense of the run's masks/<camera>.png and "
                        "height.npz's mask). No default: a mask read in the wrong sense "
                        "correlates exactly the pixels it was meant to leave out")
    p.add_argument("--still-mask", action="append", default=[], metavar="[CAMERA=]FILE",
                   help="a region not under the interface (non-zero pixels: a wall, a dry "
                        "margin, the table outside the tank), the camera's size; replaces the "
                        "run's (the setup's still_mask or still_polygon_px). The uniform shift "
                        "the engine finds there is the camera's or backdrop's motion between "
                        "reference and measurement, subtracted from that camera's field; it "
                        "is left out of the heights. Without CAMERA= the method's first "
                        "camera's. Repeat per camera")
    p.add_argument("--still-motion", choices=["turn", "slide"], default=None,
                   help="fsss with a still region: how the film moved, turn (the camera "
                        "turned: the same shift in pixels at every depth; default) or slide "
                        "(the camera or the backdrop moved sideways: seen through the stack "
                        "the pattern moves by L / (L - D) times the still region's pixels, "
                        "D the stack's apparent-depth shift: 1.9 %% more under 112 mm of "
                        "air, acrylic and water at 0.8 m)")
    p.add_argument("--remove-mean-displacement", action="store_true", default=None,
                   help="fsss: subtract the mean displacement of the valid field (a camera "
                        "or backdrop that moved). Correct only where the surface's mean "
                        "slope is zero, a whole number of wavelengths across the field; else "
                        "it tilts the surface: prefer --still-mask")
    p.add_argument("--level", choices=[*FSSS_LEVELS, *STEREO_LEVELS], default=None,
                   help="what fixes the absolute level. fsss: how the integrated height's "
                        "constant is fixed: auto (default) levels a plane wave by its mean "
                        "over the slab's footprint = the mean depth, any other field by its "
                        "mean over the valid heights (visible_mean); periodic: the plane "
                        "wave's level, refused off a wave; known_region: the depth "
                        "--level-mm over --level-polygon. stereo: calibration (default; "
                        "target planes spanning the layer fix it), or flat_reference: the "
                        "flat_reference images are reconstructed too (the interface flat at "
                        "its known level at rest, interface.mean_height_mm) and their error "
                        "is subtracted (for target planes only a few mm apart)")
    p.add_argument("--level-polygon", nargs="+", action="extend", default=None, metavar="U,V",
                   help="fsss --level known_region: a polygon (pixels of the vertical "
                        "camera, at least 3 points U,V) around a region of known depth")
    p.add_argument("--level-mm", type=float, default=None, metavar="H",
                   help="fsss --level known_region: the liquid depth there, mm")
    for dest, metavar in (("median_threshold", "T"), ("median_radius", "R"),
                          ("min_peak_ratio", "P")):
        spec = OPTION_SETTINGS[dest]
        shown = "no peak-ratio test" if spec.default is None else str(spec.default)
        p.add_argument(f"--{dest.replace('_', '-')}", metavar=metavar,
                       type=int if spec.kind == "integer" else float,
                       help="PIV: " + spec.help(f"the run's setup, else {shown}"))
    p.add_argument("--replace", choices=["on", "off"],
                   help="PIV: replace outliers by their neighbours' median (on) or leave "
                        "them out (off) (default: the run's setup, else "
                        f"{'on' if ps.REPLACE_OUTLIERS.default else 'off'})")
    p.add_argument("--frames", metavar="A:B",
                   help="a time series: the frames to reconstruct (A:B is A..B-1, A:B:STEP, "
                        "a list 3,5,8, or all; default all)")
    p.add_argument("--jobs", type=int, metavar="N",
                   help="a time series: frames reconstructed at once, in separate processes "
                        "(default: one per core)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    return p


def _masks(items: list[str], first_camera: str, option: str = "--mask") -> dict[str, str]:
    """``--mask [CAMERA=]FILE`` (or ``option``'s) values by camera."""
    out: dict[str, str] = {}
    for item in items:
        cam, sep, path = item.partition("=")
        if not sep:
            cam, path = first_camera, item
        if not cam or not path:
            raise ValueError(f"{option} {item!r}: expected [CAMERA=]FILE")
        if cam in out:  # the last would silently replace the first
            raise ValueError(f"{option}: camera {cam!r} is given twice ({out[cam]!r}, then "
                             f"{path!r}): one file per camera")
        out[cam] = path
    return out


def _validation(args: argparse.Namespace, run: Run) -> PIVValidation:
    """The run's PIV validation with the command line's flags applied."""
    from fslab.pivsettings import window_sequence
    from fslab.reconstruct.runinputs import piv_validation

    windows = None
    if args.windows is not None:
        if args.window is not None or args.passes is not None:
            raise ValueError("--windows gives every pass's window: leave out --window and "
                             "--passes")
        windows = window_sequence("--windows", [int(w) if w.isdigit() else w
                                                for w in args.windows])
    flags = {"median_threshold": args.median_threshold, "median_radius": args.median_radius,
             "min_peak_ratio": args.min_peak_ratio,
             "replace_outliers": None if args.replace is None else args.replace == "on",
             "windows_px": windows, "max_refine": args.refine}
    validation = piv_validation(run, None, flags)
    if (windows is None and (args.window is not None or args.passes is not None)
            and validation.windows_px is not None):
        # the command line's window or passes override the setup's window sequence
        import dataclasses  # here, not at the top: `fslab --help` need not import it

        validation = dataclasses.replace(validation, windows_px=None)
    return validation


#: The numeric options that set no setting of the definitions (:data:`OPTION_SETTINGS`).
_NUMBERS: tuple[Bounds, ...] = (("jobs", 1, None),)

_PIV_OPTIONS = ("window", "windows", "overlap", "passes", "refine", "median_threshold",
                "median_radius", "min_peak_ratio", "replace")


def check_options(args: argparse.Namespace, *, has_still_region: bool = False) -> None:
    """Refuse a number out of range, and an option the chosen method or engine does not read.

    Parameters
    ----------
    args : argparse.Namespace
        ``fslab reconstruct``'s arguments.
    has_still_region : bool
        Whether the run has a still region of the vertical camera (then FS-SS reads
        ``--still-motion`` without ``--still-mask``).

    Raises
    ------
    ValueError
        One line naming the option, its value and the method or engine it belongs to.
    """
    check_numbers(args, _NUMBERS)
    check_settings(args, {d: spec for d, spec in OPTION_SETTINGS.items()
                          if spec.kind in ("real", "integer")})
    fsss = (lambda a: a.method == "fsss", "only --method fsss reads it")
    stereo = (lambda a: a.method == "stereo", "only --method stereo reads it")
    owners: dict[str, tuple[Callable[[argparse.Namespace], bool], str]] = {
        "fcd_radius": (lambda a: a.engine == "fcd", "only --engine fcd reads it"),
        "fcd_unwrap": (lambda a: a.engine == "fcd", "only --engine fcd reads it"),
        "flow_method": (lambda a: a.engine == "flow", "only --engine flow reads it"),
        **{d: (lambda a: a.engine == "piv", "a PIV option: only --engine piv reads it")
           for d in _PIV_OPTIONS},
        "no_correction": fsss,
        "level_polygon": (lambda a: a.method == "fsss" and a.level == "known_region",
                          "only --method fsss --level known_region reads it"),
        "level_mm": (lambda a: a.method == "fsss" and a.level == "known_region",
                     "only --method fsss --level known_region reads it"),
        "still_motion": (lambda a: a.method == "fsss" and (bool(a.still_mask)
                                                           or has_still_region),
                         "only --method fsss with a still region (--still-mask, or the "
                         "run's masks/still/vertical.png) reads it"),
        "estimator": stereo,
        "cameras": stereo,
        "fit_index": (lambda a: a.method == "stereo" and a.estimator in ("exact", "all"),
                      "only --method stereo --estimator exact or all reads it"),
        "mask_sense": (lambda a: bool(a.mask), "it says how to read the --mask files: give "
                       "--mask too"),
    }
    if args.method == "stereo" and args.remove_mean_displacement:
        raise ValueError("--remove-mean-displacement: fsss only; stereo's mean "
                         "displacement carries the depth (dz): mark a region not under "
                         "the interface with --still-mask instead")
    refuse_unused(args, owners)
    levels = FSSS_LEVELS if args.method == "fsss" else STEREO_LEVELS
    if args.level is not None and args.level not in levels:
        raise ValueError(f"--level {args.level}: --method {args.method} takes "
                         f"{', '.join(levels)}")
    if args.mask and args.mask_sense is None:
        raise ValueError(f"--mask {args.mask[0]}: give --mask-sense keep (non-zero: pixels "
                         "to correlate) or exclude (non-zero: pixels left out, as OpenPIV's "
                         "and PIVlab's masks)")


def _used_cameras(settings: FSSSRunSettings | StereoRunSettings) -> tuple[str, ...]:
    if hasattr(settings, "cameras"):  # not isinstance: FS-SS imports no stereo module
        return tuple(settings.cameras)
    return (settings.camera,)


def run(args: argparse.Namespace) -> int:
    """Run ``fslab reconstruct``; returns the exit status."""
    from fslab.reconstruct.runinputs import check_mask_cameras
    from fslab.rundir import load_run

    result: ReconResult
    loaded = load_run(args.run)
    check_options(args, has_still_region="vertical" in loaded.cameras
                  and loaded.still_mask("vertical") is not None)
    series = loaded.series
    if series is None and (args.frames is not None or args.jobs is not None):
        raise ValueError(f"--frames/--jobs: run {args.run} is not a time series")
    validation = _validation(args, loaded)
    settings = _settings(args, validation)
    for option, files in (("--mask", settings.mask_files),
                          ("--still-mask", settings.still_mask_files)):
        check_mask_cameras(files, _used_cameras(settings), tuple(loaded.cameras), option)
    if series is not None:
        from fslab.reconstruct.series_run import parse_frames, reconstruct_series

        frames = None if args.frames is None else parse_frames(args.frames, series.frames)
        out = reconstruct_series(args.run, args.method, settings, frames=frames,
                                 jobs=args.jobs, progress=not args.quiet,
                                 figures=not args.no_figures)
        for line in series_table(out):
            print(line)
        for w in out.warnings:
            print(f"fslab reconstruct: warning: {w}", file=sys.stderr)
        print(f"wrote {Path(args.run) / 'recon' / args.method} ({len(out.frames)} frames, "
              f"{out.seconds['total']:.1f} s, {out.jobs} at once)")
        return 0
    if args.method == "stereo":
        from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

        assert isinstance(settings, StereoRunSettings)
        result = reconstruct_stereo(args.run, settings, progress=not args.quiet,
                                    figures=not args.no_figures)
    else:
        from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss

        assert isinstance(settings, FSSSRunSettings)
        result = reconstruct_fsss(args.run, settings, progress=not args.quiet,
                                  figures=not args.no_figures)
    for line in (*summary(result), *engine_lines(result)):
        print(line)
    for cam, passes in (result.settings.piv_passes or {}).items():
        print(f"{cam}: {passes.text}")
    for w in result.warnings:
        print(f"fslab reconstruct: warning: {w}", file=sys.stderr)
    print(f"wrote {Path(args.run) / 'recon' / result.method}")
    return 0


def _radius(text: str) -> float | None:
    """``--fcd-radius``: a number, or "auto" (None: chosen from the carriers)."""
    if text.strip().lower() == "auto":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or auto, got {text!r}") from None


def _fcd(args: argparse.Namespace) -> FCDSettings:
    from fslab.reconstruct.fcd import FCDSettings

    return FCDSettings(filter_radius=args.fcd_radius, unwrap=bool(args.fcd_unwrap))


def _flow(args: argparse.Namespace) -> FlowSettings:
    from fslab.reconstruct.flow import FlowSettings

    return FlowSettings(**given(method=args.flow_method))


def _settings(args: argparse.Namespace, validation: PIVValidation
              ) -> FSSSRunSettings | StereoRunSettings:
    """The method's settings from the command line: the options given, the settings' own
    defaults for the others (never repeated here)."""
    shared: dict[str, Any] = {
        **given(window_px=args.window, overlap=args.overlap, n_passes=args.passes,
                mask_sense=args.mask_sense, level=args.level),
        "calibration": args.calibration, "validation": validation,
        "displacement": args.displacement, "engine": args.engine, "fcd": _fcd(args),
        "flow": _flow(args)}
    if args.method == "stereo":
        from fslab.reconstruct.exact import ExactSettings
        from fslab.reconstruct.stereo_run import StereoRunSettings
        from fslab.runsettings import CAMERAS

        cameras = tuple(args.cameras or CAMERAS)
        return StereoRunSettings(**shared, **given(estimator=args.estimator),
                                 cameras=cameras, mask_files=_masks(args.mask, cameras[0]),
                                 exact=ExactSettings(fit_index=bool(args.fit_index)),
                                 still_mask_files=_masks(args.still_mask, cameras[0],
                                                         "--still-mask"))
    from fslab.reconstruct.fsss_run import FSSSRunSettings
    from fslab.runsettings import FSSS_CALIBRATIONS

    if args.calibration not in FSSS_CALIBRATIONS:
        raise ValueError(f"--calibration {args.calibration}: FS-SS needs a pinhole camera (its "
                         f"distance to the pattern): use {', '.join(FSSS_CALIBRATIONS)}")
    return FSSSRunSettings(**shared, **given(still_motion=args.still_motion,
                                             level_mm=args.level_mm),
                           finite_amplitude_correction=not args.no_correction,
                           mask_files=_masks(args.mask, "vertical"),
                           remove_mean_displacement=bool(args.remove_mean_displacement),
                           still_mask_files=_masks(args.still_mask, "vertical",
                                                   "--still-mask"),
                           level_polygon_px=_polygon(args.level_polygon))


def _polygon(points: list[str] | None) -> tuple[tuple[float, float], ...]:
    """``["U,V", ...]`` as pixel pairs (one-line ``ValueError`` naming a bad point)."""
    out = []
    for p in points or ():
        try:
            u, w = (float(q) for q in p.split(","))
        except ValueError:
            raise ValueError(f"--level-polygon {p!r}: each point is U,V in pixels "
                             "(e.g. 10,20)") from None
        out.append((u, w))
    return tuple(out)


def series_table(result: SeriesResult) -> list[str]:
    """A time series' per-frame errors as a fixed-width table, one line per frame and estimator."""
    if not result.has_truth:
        head = f"{'frame':>5} {'t [s]':>9} {'estimator':<9} {'heights':>8}"
        return [f"{result.method} on {result.scene}: the run has no truth: no errors", head,
                *(f"{r.frame:>5} {r.time_s:>9.4f} {r.estimator:<9} {r.n_valid:>8}"
                  for r in result.rows)]
    head = (f"{'frame':>5} {'t [s]':>9} {'estimator':<9} {'RMS [mm]':>9} {'max [mm]':>9} "
            f"{'mean %':>8} {'ampl. %':>8} {'wavel. %':>8} {'PIV px':>7}")
    lines = [f"{result.method} on {result.scene}: errors against the exact surface per frame",
             head]
    for r in result.rows:
        if r.status == "failed":
            lines.append(f"{r.frame:>5} {r.time_s:>9.4f} {r.estimator:<9} FAILED")
            continue
        lines.append(f"{r.frame:>5} {r.time_s:>9.4f} {r.estimator:<9} "
                     f"{_cell(r.rms_error_mm, 9, '.4f')} {_cell(r.max_abs_error_mm, 9, '.4f')} "
                     f"{_cell(r.mean_height_error_rel_pct, 8, '+.3f')} "
                     f"{_cell(r.amplitude_error_rel_pct, 8, '+.2f')} "
                     f"{_cell(r.wavelength_error_rel_pct, 8, '+.2f')} "
                     f"{_cell(r.piv_rms_px, 7, '.3f')}")
    return lines


def _cell(value: float, width: int, fmt: str) -> str:
    """A table cell: the number, or "-" where there is none (not a wave, no truth)."""
    text = "-" if value != value else format(value, fmt)  # NaN is not equal to itself
    return f"{text:>{width}}"


def engine_lines(result: ReconResult) -> list[str]:
    """One line per FCD field: the band-pass it used, and whether it chose it."""
    info = result.diagnostics.engine
    per_camera = info.items() if "engine" not in info else [("", info)]
    lines = []
    for cam, d in per_camera:
        if isinstance(d, dict) and d.get("engine") == "fcd":
            how = "chosen from the carriers" if d["filter_radius_auto"] else "as set"
            lines.append(f"fcd{f' ({cam})' if cam else ''}: band-pass radius "
                         f"{d['filter_radius']:.2f} |k| ({how}), kernel {d['kernel_px']:.1f} px, "
                         f"period {d['period_px']:.1f} px, {d['valid_pct']:.1f} % valid")
    return lines


def summary(result: ReconResult) -> list[str]:
    """One line per height estimator: its errors against the exact surface."""
    lines = []
    for name, est in result.estimators.items():
        label = result.method if name == result.method else f"{result.method}/{name}"
        head = f"{label} on {result.scene}: "
        if est.status == "failed":
            lines.append(head + f"FAILED: {est.error}")
            continue
        if not result.has_truth:
            lines.append(head + f"{est.n_valid} heights (the run has no truth: no errors)")
            continue
        parts = [f"RMS error {est.value('rms_error_mm') or float('nan'):.4f} mm"]
        shape, level = est.value("shape_rms_mm"), est.value("level_error_mm")
        if shape is not None and level is not None:  # results written before the split lack them
            how = result.diagnostics.level_constraint
            parts.append(f"shape RMS {1e3 * shape:.2f} um, level {1e3 * level:+.2f} um"
                         + (f" (from {how})" if how else ""))
        parts.append(f"mean height error {est.value('mean_height_error_rel_pct') or 0.0:+.3f} %")
        for key, what in (("amplitude_error_rel_pct", "amplitude"),
                          ("wavelength_error_rel_pct", "wavelength")):
            value = est.value(key)
            if value is not None:
                parts.append(f"{what} {value:+.2f} %")
        piv = result.piv_rms_px()
        if piv is not None:
            parts.append(f"PIV RMS {piv:.3f} px")
        if est.value("correlation_sign") == -1:
            parts.append("AMPLITUDE REVERSED")
        index, sigma = result.diagnostics.exact_index, result.diagnostics.exact_index_sigma
        if name == "exact" and sigma:
            parts.append(f"index {index:.4f} +- {sigma:.4f}")
        lines.append(head + ", ".join(parts))
    return lines
