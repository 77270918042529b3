"""FS-SS accuracy on the rendered Plexiglas wave, and fslab PIV vs OpenPIV on the same images.

Run as ``.venv/bin/python benchmarks/scripts/bench_fsss.py [--resolution 2048]``.

1. Renders the vertical camera's flat reference and measurement of
   ``scenes/plexiglas_wave_orx.toml`` and ``..._ory.toml`` (geometric mode;
   reused from ``--runs`` when already there), runs FS-SS with the thesis's
   rectangular windows (36 px along the wave, 50 px across, 50 % overlap), with
   and without the finite-amplitude correction, and scores the height against
   the exact surface (mean height, amplitude and wavelength of the meanY0 /
   meanX0 profile). The PIV error against the exact midpoint displacement is
   reported too.
2. On the OrX pair, a central crop inside the slab goes through fslab's PIV
   and OpenPIV's ``windef`` with the same square windows (128/64/32 px), the
   same overlap and passes; vectors per second (best of ``--repeat``) and RMS
   error against the exact displacement, and their ratios, from one run. The
   thesis wave's FS-SS field (+-20 px, gradient up to 0.38 px/px) is hard for a
   128 px first pass, so the comparison is also made on the same scene with a
   0.1 mm amplitude (+-4 px), a field both engines are built for.

Results go to ``--json`` and a Markdown table on stdout.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from fslab.benchmarks.cases import CaseSpec, ensure_run
from fslab.benchmarks.peer_piv import run_fslab, run_openpiv
from fslab.reconstruct.correspondence import DisplacementField, correspondence
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.reconstruct.piv import PIVSettings
from fslab.rundir import load_run

__all__ = ["THESIS", "main"]

THESIS = {"amplitude_error_rel_pct": 3.0, "wavelength_error_rel_pct": 3.38,
          "mean_height_error_rel_pct": 2.0}


def _ensure_run(name: str, resolution: int, runs: Path, overrides: tuple[str, ...] = (),
                tag: str = "") -> Path:
    spec = CaseSpec(name=f"{name}{tag}_{resolution}", scene=name, overrides=overrides,
                    methods=("fsss",), resolution_px=resolution)
    return ensure_run(spec, runs, reuse=True, progress=True)[0]


def _fsss_rows(run_dir: Path) -> list[dict[str, Any]]:
    rows = []
    for corr in (False, True):
        res = reconstruct_fsss(run_dir, FSSSRunSettings(finite_amplitude_correction=corr),
                               progress=False)
        m = res.estimators["fsss"].metrics
        piv = res.piv_interior["vertical"]
        rows.append({
            "scene": res.scene, "correction": corr, "window_px": res.settings["window_px"],
            "amplitude_error_rel_pct": m["amplitude_error_rel_pct"],
            "wavelength_error_rel_pct": m["wavelength_error_rel_pct"],
            "mean_height_error_rel_pct": m["mean_height_error_rel_pct"],
            "rms_error_mm": m["rms_error_mm"], "max_abs_error_mm": m["max_abs_error_mm"],
            "correlation_sign": m["correlation_sign"],
            "piv_rms_px": piv.rms_px, "piv_bias_u_px": piv.bias_u_px,
            "seconds": res.seconds["total"],
        })
    return rows


def _piv_vs_openpiv(run_dir: Path, crop: int, repeat: int) -> dict[str, Any]:
    run = load_run(run_dir)
    a = run.image("vertical", "flat_reference").astype(np.float64)
    b = run.image("vertical", "measurement").astype(np.float64)
    truth = run.truth("vertical")
    field = DisplacementField(correspondence(truth.landing_flatref_mm, truth.landing_mm))
    c0 = (a.shape[0] - crop) // 2
    a, b = a[c0:c0 + crop, c0:c0 + crop], b[c0:c0 + crop, c0:c0 + crop]

    def exact(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = field.at(np.asarray(x) + c0, np.asarray(y) + c0, convention="midpoint")
        return d[..., 0], d[..., 1]

    windows = [128, 64, 32]
    same = PIVSettings(window_px=(32, 32), overlap=0.5, n_passes=3,
                       initial_window_px=(128, 128), max_refine=0)
    refined = PIVSettings(window_px=(32, 32), overlap=0.5, n_passes=3,
                          initial_window_px=(128, 128))
    fs_same = run_fslab(a, b, same, exact, repeat=repeat)
    fs_ref = run_fslab(a, b, refined, exact, repeat=repeat)
    op = run_openpiv(a, b, windows, 0.5, exact, repeat=repeat)
    return {
        "crop_px": crop, "windows_px": windows,
        "fslab_same_passes": fs_same, "fslab_refined": fs_ref, "openpiv": op,
        "speed_ratio_same_passes": fs_same["vectors_per_s"] / op["vectors_per_s"],
        "error_ratio_same_passes": fs_same["rms_px"] / op["rms_px"],
        "speed_ratio_refined": fs_ref["vectors_per_s"] / op["vectors_per_s"],
        "error_ratio_refined": fs_ref["rms_px"] / op["rms_px"],
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", type=int, default=2048)
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"),
                    help="where rendered runs are kept and reused")
    ap.add_argument("--crop", type=int, default=1024, help="PIV comparison crop (px)")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    runs = {}
    for name in ("plexiglas_wave_orx", "plexiglas_wave_ory"):
        runs[name] = _ensure_run(name, args.resolution, args.runs)
        rows += _fsss_rows(runs[name])
    crop = min(args.crop, args.resolution - 2 * int(0.08 * args.resolution))
    mild = _ensure_run("plexiglas_wave_orx", args.resolution, args.runs,
                       overrides=("interface.amplitude_mm=0.1",), tag="_a0.1")
    comparisons = {
        "thesis wave (A = 0.5 mm)": _piv_vs_openpiv(runs["plexiglas_wave_orx"], crop,
                                                     args.repeat),
        "mild wave (A = 0.1 mm)": _piv_vs_openpiv(mild, crop, args.repeat),
    }
    result = {"resolution_px": args.resolution, "fsss": rows, "thesis": THESIS,
              "piv_vs_openpiv": comparisons, "total_s": time.perf_counter() - t0}

    print("| scene | correction | amplitude % | wavelength % | mean height % | RMS mm | "
          "PIV RMS px |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['scene']} | {'on' if r['correction'] else 'off'} | "
              f"{r['amplitude_error_rel_pct']:+.3f} | {r['wavelength_error_rel_pct']:+.3f} | "
              f"{r['mean_height_error_rel_pct']:+.3f} | {r['rms_error_mm']:.4f} | "
              f"{r['piv_rms_px']:.4f} |")
    print(f"| thesis (real images) | | {THESIS['amplitude_error_rel_pct']} | "
          f"{THESIS['wavelength_error_rel_pct']} | {THESIS['mean_height_error_rel_pct']} | | |")
    for label, piv in comparisons.items():
        print()
        print(f"PIV, {label}, {crop}^2 crop, windows 128/64/32, 50 % overlap:")
        print("| engine | vectors/s | RMS px | bias u px |")
        print("|---|---|---|---|")
        for key in ("fslab_same_passes", "fslab_refined", "openpiv"):
            e = piv[key]
            print(f"| {key} | {e['vectors_per_s']:.0f} | {e['rms_px']:.4f} | "
                  f"{e['bias_u_px']:+.4f} |")
        print(f"speed ratio fslab/OpenPIV: {piv['speed_ratio_same_passes']:.2f} (same passes), "
              f"{piv['speed_ratio_refined']:.2f} (refined); error ratio "
              f"{piv['error_ratio_same_passes']:.3f} / {piv['error_ratio_refined']:.3f}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
