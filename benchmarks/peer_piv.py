"""PIV engine benchmark: fslab vs OpenPIV and fluidimage on the same image pair.

One synthetic pair of exact Gaussian dots (:mod:`fslab.benchmarks.synthetic`)
with a smooth known displacement (midpoint convention)::

    u = A sin(2 pi x / lambda),   v = (A / 2) cos(2 pi y / lambda)

goes through ``fslab.reconstruct.piv``, through OpenPIV's ``windef`` multipass
(symmetric deformation, cubic B-spline, Gaussian sub-pixel fit) and through
fluidimage's ``WorkPIV`` (window offset, :mod:`fslab.benchmarks.peer_fluidimage`),
all with the same window sizes (``window * 2**(passes-1)`` down to ``window``),
50 % overlap and the same number of passes.  fslab is run with no refinement pass
(exactly the same number of passes as the peers), on one core, with one more pass
at the final window, and with its default convergence-controlled refinement.
Accuracy (RMS and bias of the error against the exact displacement at each window
centre) and speed (vectors per second of the final grid, best wall clock of
``--repeat`` runs after a warm-up, since the CPUs may be shared) are reported side
by side, with the ratio fslab / OpenPIV from the same run.  fslab's compiled kernels
(:mod:`fslab.reconstruct._kernels`) are serial and run without the GIL on one thread per
CPU of the process; "one core" pins the process to one CPU (its affinity), so every
pool has one thread.  The kernels' compile time, paid once (``cache=True`` keeps the
machine code for later processes), is timed apart in two fresh processes
(``--compile-time``), and the load
average is printed beside the timings (the CPUs may be shared).

With ``--run RUN`` the pair is a rendered one instead: a camera's reference and
measurement images of a run directory, scored against the run's exact displacement
(midpoint convention) at the vectors whose final window lies wholly in the region
seen through the interface (``fslab.reconstruct.truth.roi_mask``), the same vectors
for both engines.

Run::

    .venv/bin/fslab bench peer --size 1024 --window 32 --passes 3
    .venv/bin/fslab bench peer --size 2048 --json out.json
    .venv/bin/fslab bench peer --run runs/orx --window 16 --repeat 5

OpenPIV's window centres are ``k * step + size / 2``, half a pixel off the
centre ``k * step + (size - 1) / 2`` of the pixels it correlates; it is scored at
whichever of the two gives it the lower RMS (the table says which).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fslab.benchmarks import synthetic as syn
from fslab.benchmarks.timing import best_time_cpu
from fslab.reconstruct.piv import PIVSettings, piv
from fslab.reconstruct.truth import vector_errors
from fslab.rundir.truth import Landing

__all__ = ["PEERS_HINT", "REFERENCE_LANDING", "FloatArray", "compile_seconds", "missing_peer",
           "one_core", "paired_times", "rendered_pair", "run_command", "run_fslab", "run_openpiv"]

FloatArray = npt.NDArray[np.float64]

def _field(amplitude: float, wavelength: float) -> Any:
    k = 2 * np.pi / wavelength

    def f(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return amplitude * np.sin(k * x), 0.5 * amplitude * np.cos(k * y)

    return f


#: The exact landing each reference image is compared with (``CameraTruth.landing``).
REFERENCE_LANDING: dict[str, Landing] = {"flat_reference": "flatref", "reference": "flat"}


def rendered_pair(run_dir: Path, camera: str, reference: str, window_px: int
                  ) -> tuple[FloatArray, FloatArray, Any]:
    """A run's ``reference -> measurement`` pair of ``camera`` and its exact displacement.

    Returns the two images (float64) and ``truth(x, y) -> (u, v)`` in px, midpoint
    convention, NaN where a ``window_px`` window centred there is not wholly inside the
    region seen through the interface (those vectors are not scored).
    """
    from scipy.ndimage import uniform_filter

    from fslab.reconstruct.correspondence import DisplacementField, correspondence
    from fslab.reconstruct.truth import roi_mask
    from fslab.rundir import load_run

    if reference not in REFERENCE_LANDING:
        raise ValueError(f"reference {reference!r} is not one of {sorted(REFERENCE_LANDING)}")
    run = load_run(run_dir)
    a = run.image(camera, reference).astype(np.float64)
    b = run.image(camera, "measurement").astype(np.float64)
    cam = run.truth(camera)
    field = DisplacementField(correspondence(cam.landing(REFERENCE_LANDING[reference]),
                                             cam.landing_mm))
    inside = uniform_filter(roi_mask(cam, erode_px=0).astype(np.float64), size=window_px,
                            mode="constant") > 1.0 - 1e-9

    def truth(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        d = field.at(x, y, convention="midpoint")
        rows = np.clip(np.rint(y).astype(int), 0, inside.shape[0] - 1)
        cols = np.clip(np.rint(x).astype(int), 0, inside.shape[1] - 1)
        keep = inside[rows, cols]
        return np.where(keep, d[..., 0], np.nan), np.where(keep, d[..., 1], np.nan)

    return a, b, truth


@contextlib.contextmanager
def one_core() -> Iterator[None]:
    """Run the block on one CPU (this process's affinity), as a single-threaded peer does.

    fslab's PIV correlates chunks of windows and deforms blocks of rows on one thread per
    CPU it may use; OpenPIV runs on one.  Where the affinity cannot be set, nothing changes.
    """
    get = getattr(os, "sched_getaffinity", None)
    put = getattr(os, "sched_setaffinity", None)
    if get is None or put is None:
        yield
        return
    cpus = get(0)
    put(0, {min(cpus)})
    try:
        yield
    finally:
        put(0, cpus)


def paired_times(engines: dict[str, Any], rounds: int) -> dict[str, dict[str, float]]:
    """Best wall clock of each engine over ``rounds`` rounds that run every engine once,
    in turn (fslab, OpenPIV, fslab, ...), so load on shared CPUs falls on all alike; with
    the CPU seconds of the process's threads in that best run and the load average.

    ``engines`` maps a name to a call of no arguments (each is run once first, untimed:
    compilation and caches).  A name ending in ``", one core"`` runs under
    :func:`one_core`.
    """
    def timed(name: str, fn: Any) -> tuple[float, float]:
        with one_core() if name.endswith(", one core") else contextlib.nullcontext():
            _, dt, cpu = best_time_cpu(fn, 1)
        return dt, cpu

    for name, fn in engines.items():
        timed(name, fn)
    best = {name: {"seconds": math.inf, "cpu_seconds": math.nan} for name in engines}
    for _ in range(max(1, rounds)):
        for name, fn in engines.items():
            dt, cpu = timed(name, fn)
            if dt < best[name]["seconds"]:
                best[name] = {"seconds": dt, "cpu_seconds": cpu}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    for row in best.values():
        row["load_average"] = load
    return best


def run_fslab(a: FloatArray, b: FloatArray, settings: PIVSettings, truth: Any,
              repeat: int = 1) -> dict[str, Any]:
    piv(a[:256, :256], b[:256, :256], settings=PIVSettings(window_px=(32, 32), n_passes=2))
    res, dt, cpu = best_time_cpu(lambda: piv(a, b, settings=settings), repeat)
    xg, yg = res.grid_px
    ut, vt = truth(xg, yg)
    out: dict[str, Any] = dict(vector_errors(res.u_px, res.v_px, ut, vt))
    out.update(n_scored=out["n_vectors"], n_vectors=int(res.u_px.size), seconds=dt,
               cpu_seconds=cpu,
               vectors_per_s=res.u_px.size / dt, passes=len(res.pass_windows_px),
               replaced=int(res.replaced.sum()))
    return out


_JIT_PROBE = (
    "import time; t0 = time.perf_counter(); import numpy as np; "
    "from fslab.reconstruct.piv import PIVSettings, piv; "
    "a = np.random.default_rng(0).random((128, 128)); b = np.roll(a, (1, 2), axis=(0, 1)); "
    "piv(a, b, settings=PIVSettings(window_px=(16, 16))); "
    "print(time.perf_counter() - t0)"
)


def compile_seconds() -> dict[str, float]:
    """Seconds of a fresh process's first PIV (import + a 128 px pair) with an empty numba
    cache (the kernels compile) and of a second process that finds them cached.

    ``NUMBA_CACHE_DIR`` points both at a new temporary folder, so the project's own
    cache is neither used nor touched.
    """
    import subprocess
    import tempfile

    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("compile_s", "cached_s"):
            done = subprocess.run([sys.executable, "-c", _JIT_PROBE], env=env, check=True,
                                  capture_output=True, text=True)
            out[name] = float(done.stdout.strip().splitlines()[-1])
    return out


def _openpiv_settings(windows: list[int], overlap: float) -> Any:
    from openpiv import windef

    s = windef.PIVSettings()
    s.windowsizes = tuple(windows)
    s.overlap = tuple(round(w * overlap) for w in windows)
    s.num_iterations = len(windows)
    s.deformation_method = "symmetric"
    s.interpolation_order = 3
    s.subpixel_method = "gaussian"
    s.correlation_method = "circular"
    s.min_max_u_disp = (-50, 50)
    s.min_max_v_disp = (-50, 50)
    s.show_plot = False
    s.show_all_plots = False
    return s


def _openpiv_raw(a: FloatArray, b: FloatArray, windows: list[int], overlap: float) -> Any:
    """OpenPIV multipass in image coordinates (rows down), no transform."""
    from openpiv import windef

    s = _openpiv_settings(windows, overlap)
    x, y, u, v, s2n = windef.first_pass(a, b, s)
    mask = np.zeros_like(u, dtype=bool)
    u = np.ma.masked_array(u, mask=mask)
    v = np.ma.masked_array(v, mask=mask)
    from openpiv import filters, validation

    flags = validation.typical_validation(u, v, s2n, s)
    u, v = filters.replace_outliers(u, v, flags, method=s.filter_method,
                                    max_iter=s.max_filter_iteration,
                                    kernel_size=s.filter_kernel_size)
    for i in range(1, s.num_iterations):
        x, y, u, v, _, flags = windef.multipass_img_deform(a, b, i, x, y, u, v, s)
    return x, y, np.ma.filled(u, np.nan), np.ma.filled(v, np.nan), flags


def _openpiv_v_sign() -> float:
    """Sign that turns OpenPIV's internal v into +rows (checked on a known shift)."""
    rng = np.random.default_rng(0)
    a = rng.random((128, 128))
    b = np.roll(a, 2, axis=0)  # +2 px along rows
    _, _, _, v, _ = _openpiv_raw(a, b, [32], 0.5)
    return float(np.sign(np.nanmedian(v)))


#: How a pip user gets the PIV peers (the ``peers`` extra of the distribution).
PEERS_HINT = "pip install 'fslab[peers]'"


def missing_peer(exc: ImportError) -> str:
    """One line saying which peer package is missing and how to install it.

    Parameters
    ----------
    exc : ImportError
        The error of importing the peer (``exc.name`` names the package).
    """
    name = (exc.name or str(exc)).split(".")[0]
    return f"{name} is not installed (the PIV peers: {PEERS_HINT})"


def run_openpiv(a: FloatArray, b: FloatArray, windows: list[int], overlap: float,
                truth: Any, repeat: int = 1) -> dict[str, Any]:
    sign = _openpiv_v_sign()  # also the warm-up
    (x, y, u, v, flags), dt, cpu = best_time_cpu(
        lambda: _openpiv_raw(a, b, windows, overlap), repeat)
    v = sign * v
    best: dict[str, Any] | None = None
    for name, shift in (("window centre (k*step+(n-1)/2)", -0.5), ("OpenPIV's x, y", 0.0)):
        ut, vt = truth(x + shift, y + shift)
        e: dict[str, Any] = dict(vector_errors(u, v, ut, vt))
        e["scored_at"] = name
        if best is None or e["rms_px"] < best["rms_px"]:
            best = e
    assert best is not None
    best.update(n_scored=best["n_vectors"], n_vectors=int(u.size), seconds=dt, cpu_seconds=cpu,
                vectors_per_s=u.size / dt, passes=len(windows),
                replaced=int(np.count_nonzero(flags)))
    return best


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench peer`` (:mod:`fslab.cli.bench_tools`): compare, print, and
    write ``--json``; returns the exit status.

    Raises
    ------
    ValueError
        A peer that is not installed, or windows larger than the synthetic image.
    """
    import importlib

    for peer, skip in (("openpiv", args.no_openpiv), ("fluidimage", args.no_fluidimage)):
        try:
            if not skip:
                importlib.import_module(peer)
        except ImportError as exc:  # said before any work, in one line
            raise ValueError(f"{missing_peer(exc)}; or pass --no-{peer}") from None
    largest = args.window * 2 ** (args.passes - 1)
    if args.run is None and largest > args.size:
        raise ValueError(f"--window {args.window} --passes {args.passes}: the first pass's "
                         f"{largest} px window is larger than the --size {args.size} px image")

    t0 = time.perf_counter()
    if args.run is not None:
        a, b, truth = rendered_pair(args.run, args.camera, args.reference, args.window)
        field = f"{args.run} {args.camera}: {args.reference} -> measurement"
        print(f"{field}, {a.shape[1]}x{a.shape[0]} px")
    else:
        truth = _field(args.amplitude, args.wavelength)
        rng = np.random.default_rng(args.seed)
        a, b = syn.make_pair((args.size, args.size), truth, rng=rng, density=0.06,
                             sigma_px=0.9, max_displacement_px=2 * args.amplitude + 2)
        field = (f"field u = {args.amplitude:g} sin(2 pi x/{args.wavelength:g}), v = "
                 f"{args.amplitude / 2:g} cos(2 pi y/{args.wavelength:g}) px")
        print(f"synthetic pair {args.size}x{args.size}: {time.perf_counter() - t0:.1f} s to "
              "render")
    windows = [args.window * 2 ** (args.passes - 1 - i) for i in range(args.passes)]

    rows: dict[str, dict[str, Any]] = {}
    init = (windows[0], windows[0])
    same = PIVSettings(window_px=(args.window, args.window), overlap=args.overlap,
                       n_passes=args.passes, initial_window_px=init, max_refine=0)
    rows["fslab (same passes)"] = run_fslab(a, b, same, truth, args.repeat)
    with one_core():
        rows["fslab, one core"] = run_fslab(a, b, same, truth, args.repeat)
    plus1 = dataclasses.replace(same, max_refine=1)
    rows["fslab (+1 pass)"] = run_fslab(a, b, plus1, truth, args.repeat)
    conv = PIVSettings(window_px=(args.window, args.window), overlap=args.overlap,
                       n_passes=args.passes, initial_window_px=init)
    rows["fslab (+refine)"] = run_fslab(a, b, conv, truth, args.repeat)
    if not args.no_openpiv:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows["openpiv windef"] = run_openpiv(a, b, windows, args.overlap, truth,
                                                 args.repeat)
    if not args.no_fluidimage:
        from fslab.benchmarks.peer_fluidimage import run_fluidimage

        rows["fluidimage"] = run_fluidimage(a, b, windows, args.overlap, truth, args.repeat)

    print(f"\nwindows {windows} px, overlap {args.overlap:.0%}, {field}\n")
    head = (f"{'method':22s} {'passes':>6s} {'vectors':>8s} {'scored':>7s} {'time s':>8s} "
            f"{'CPU s':>7s} "
            f"{'vec/s':>9s} {'RMS px':>8s} {'median':>8s} {'bias u':>8s} {'bias v':>8s} "
            f"{'max px':>7s}")
    print(head)
    print("-" * len(head))
    for name, r in rows.items():
        print(f"{name:22s} {r['passes']:6d} {r['n_vectors']:8d} {r['n_scored']:7d} "
              f"{r['seconds']:8.3f} {r.get('cpu_seconds', math.nan):7.3f} "
              f"{r['vectors_per_s']:9.0f} {r['rms_px']:8.4f} "
              f"{r['median_abs_px']:8.4f} {r['bias_u_px']:+8.4f} {r['bias_v_px']:+8.4f} "
              f"{r['max_abs_px']:7.3f}")
    ratios: dict[str, float] = {}
    if "fluidimage" in rows:
        print(f"\nfluidimage scored at {rows['fluidimage']['scored_at']}")
    if "openpiv windef" in rows:
        o = rows["openpiv windef"]
        print(f"\nOpenPIV scored at {o['scored_at']}")
        for name in ("fslab (same passes)", "fslab, one core", "fslab (+1 pass)",
                     "fslab (+refine)"):
            f = rows[name]
            ratios[f"{name} speed x"] = f["vectors_per_s"] / o["vectors_per_s"]
            ratios[f"{name} RMS ratio"] = f["rms_px"] / o["rms_px"]
            ratios[f"{name} CPU x"] = o["cpu_seconds"] / f["cpu_seconds"]
            print(f"{name}: {ratios[f'{name} speed x']:.2f}x the vectors/s of OpenPIV "
                  f"({ratios[f'{name} CPU x']:.2f}x per CPU second), "
                  f"RMS error {ratios[f'{name} RMS ratio']:.2f}x OpenPIV's")
    jit: dict[str, float] = {}
    if args.compile_time:
        jit = compile_seconds()
        print(f"\nnumba kernels, a fresh process's first PIV (128 px): {jit['compile_s']:.1f} s "
              f"compiling them, {jit['cached_s']:.1f} s with them cached")
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    if load is not None:
        print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on "
              f"{os.cpu_count()} CPUs")
    if args.json is not None:
        args.json.write_text(json.dumps({"command": command,
                                         "args": {k: str(v) for k, v in vars(args).items()},
                                         "windows_px": windows, "results": rows,
                                         "ratios": ratios, "jit": jit,
                                         "load_average": load}, indent=2))
        print(f"\nwrote {args.json}")
    return 0

