"""Stereo-PIV-SS on the thesis cases at full size, against the exact surface and the 2-D model.

Run as ``.venv/bin/python benchmarks/scripts/bench_stereo.py [--resolution 2048]
[--only CASE ...]``.

Every case is rendered (geometric mode, stereo pair only; reused from
``--runs`` when there), calibrated from its target images (pinhole model by
default), reconstructed with both estimators, and scored. For the OrX wave the
dz estimator's signed amplitude ratio is compared with the exact 2-D ray model
(:func:`fslab.reconstruct.models2d.amplitude_ratio_exact`, same geometry, reference
sampling as the pipeline uses). Results: ``--json`` and a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from fslab.benchmarks.cases import CaseSpec, ensure_run
from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

__all__ = ["CASES", "main"]


def _angles(a: float) -> str:
    return f"cameras.stereo_angles_deg=[{-a}, {a}]"


#: name -> (scene file, overrides, thesis number for the same case)
CASES: dict[str, tuple[str, tuple[str, ...], str]] = {
    "flat20_a5": ("flat_plexiglas_20mm", (_angles(5.0),), "0.097 % mean height"),
    "flat20_a10": ("flat_plexiglas_20mm", (_angles(10.0),), "0.353 % mean height"),
    "flat20_a15": ("flat_plexiglas_20mm", (_angles(15.0),), "-"),
    "flat20_a23.5": ("flat_plexiglas_20mm", (_angles(23.5),), "0.073 % mean height"),
    "flat_glass_1p88": ("flat_glass_1p88mm", (), "0.2447 mm"),
    "flat_glass_10": ("flat_glass_10mm", (), "0.1623 mm"),
    "wave_ory": ("plexiglas_wave_ory", (), "amplitude 8 %, wavelength 2.5 %"),
    "wave_orx": ("plexiglas_wave_orx", (), "amplitude reversed, much too large"),
    "lens_convex": ("lens_spherical_convex", (), "max profile error 0.08-0.29 mm"),
    "lens_concave": ("lens_cylindrical_concave", (), "max profile error 0.08-0.29 mm"),
}


def _ensure_run(case: str, resolution: int, runs: Path) -> Path:
    name, overrides, _ = CASES[case]
    spec = CaseSpec(name=f"stereo_{case}_{resolution}", scene=name, overrides=overrides,
                    methods=("stereo",), resolution_px=resolution)
    return ensure_run(spec, runs, reuse=True, progress=True)[0]


def _model_ratio(run: Path) -> float | None:
    from fslab.reconstruct.models2d import amplitude_ratio_exact
    from fslab.rundir import load_run

    scene = load_run(run).scene
    iface = scene.interface
    if iface.kind != "cosine":
        return None
    left, right = scene.cameras.stereo_angles_deg
    g = amplitude_ratio_exact(
        iface.mean_height_mm, float(iface.params["amplitude_mm"]),
        float(iface.params["wavelength_mm"]),
        right, scene.stack.index, estimator="dz",
        orientation="OrX" if iface.orientation_deg == 0 else "OrY",
        alpha2_deg=left, distance_mm=scene.cameras.distance_mm, sample_position="reference",
    )
    return float(complex(g).real)


def _fmt(v: Any, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--resolution", type=int, default=2048)
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"))
    ap.add_argument("--only", nargs="+", choices=sorted(CASES), default=None)
    ap.add_argument("--calibration", choices=["pinhole", "soloff", "exact"], default="pinhole")
    ap.add_argument("--window", type=int, default=36)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    rows = []
    for case in args.only or list(CASES):
        t0 = time.perf_counter()
        try:
            run = _ensure_run(case, args.resolution, args.runs)
            t_render = time.perf_counter() - t0
            res = reconstruct_stereo(run, StereoRunSettings(
                window_px=(args.window, args.window), calibration=args.calibration),
                progress=False)
        except Exception as exc:
            rows.append({"case": case, "error": f"{type(exc).__name__}: {exc}"})
            print(f"{case}: FAILED {exc}")
            continue
        row: dict[str, Any] = {"case": case, "thesis": CASES[case][2],
                               "render_s": t_render, "recon_s": res.seconds["total"],
                               "calibration": {c: q.to_dict()
                                               for c, q in res.calibration.items()},
                               "piv": {c: s.to_dict() for c, s in res.piv.items()},
                               "piv_interior": {c: s.to_dict()
                                                for c, s in res.piv_interior.items()},
                               "disparity_rms_px": res.diagnostics["disparity_rms_px"]}
        for est, outcome in res.estimators.items():
            row[est] = {k: outcome.metrics.get(k) for k in (
                "rms_error_mm", "max_abs_error_mm", "mean_height_true_mm", "mean_height_rec_mm",
                "mean_height_error_mm", "mean_height_error_rel_pct", "amplitude_true_mm",
                "amplitude_rec_mm", "amplitude_error_rel_pct", "wavelength_error_rel_pct",
                "correlation_sign")}
        ratio = _model_ratio(run)
        if ratio is not None:
            row["model_dz_amplitude_ratio"] = ratio
            a_true = row["dz"]["amplitude_true_mm"]
            a_rec = row["dz"]["amplitude_rec_mm"]
            if a_true:
                row["measured_dz_amplitude_ratio"] = a_rec / a_true
        rows.append(row)
        print(json.dumps(row, default=float))
    print()
    print("| case | estimator | mean height err | RMS mm | max mm | amplitude % | wavelength % "
          "| thesis |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "error" in r:
            print(f"| {r['case']} | FAILED | {r['error']} | | | | | |")
            continue
        for est in ("dz", "slope"):
            m = r[est]
            f = _fmt
            print(f"| {r['case']} | {est} | {f(m['mean_height_error_mm'], '+.4f')} mm "
                  f"({f(m['mean_height_error_rel_pct'], '+.3f')} %) | "
                  f"{f(m['rms_error_mm'], '.4f')} | {f(m['max_abs_error_mm'], '.4f')} | "
                  f"{f(m['amplitude_error_rel_pct'], '+.2f')} | "
                  f"{f(m['wavelength_error_rel_pct'], '+.2f')} | {r['thesis']} |")
        if "model_dz_amplitude_ratio" in r:
            measured = r.get("measured_dz_amplitude_ratio", float("nan"))
            print(f"| {r['case']} | dz ratio | measured {measured:+.2f}"
                  f" vs 2-D model {r['model_dz_amplitude_ratio']:+.2f} | | | | | |")
    result = {"resolution_px": args.resolution, "calibration": args.calibration, "cases": rows}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2, default=float))
    return result


if __name__ == "__main__":
    main()
