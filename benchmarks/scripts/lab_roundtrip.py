"""A lab's path at full size: render, keep only what a lab has, import, reconstruct, compare.

Renders a scene (default the OrX wave, 2048 px), keeps only its 16-bit TIFFs under a lab's
own file names, writes the setup file a lab would write from what it knows of the
experiment (the stack, the target, the nominal camera angles, a mask polygon around the
slab per camera; no manifest, no EXR, no truth), imports it with ``fslab import``, runs
both methods on the rendered and the imported run, and does the same with a target
without fslab's markers, located by two points given a pixel or two off. Prints and
writes ``OUT/lab_roundtrip.md`` and ``.json``: per method and estimator the RMS
difference between the imported and the rendered run's heights, against the rendered
run's own error from the exact surface.

    python benchmarks/scripts/lab_roundtrip.py --resolution 2048 -o /tmp/lab_roundtrip
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from fslab.cli import main
from fslab.rundir import HeightMaps, load_run

__all__ = ["LAB_NAMES", "REFERENCE", "main_"]

#: Each rendered image under the name a lab's own files might have.
LAB_NAMES = {"reference": "ref",
             "flat_reference": "flat", "measurement": "meas_0001"}
#: The reference image each camera's method uses.
REFERENCE = {"vertical": "flat_reference", "left": "reference", "right": "reference"}


def _run(args: list[str]) -> None:
    t0 = time.perf_counter()
    if main(args) != 0:
        raise SystemExit(f"failed: fslab {' '.join(args)}")
    print(f"  {time.perf_counter() - t0:7.1f} s  fslab {' '.join(args)}", flush=True)


def _planes(run_dir: Path) -> int:
    """How many target planes the rendered run has (its ``calib_z<k>`` images)."""
    return len(load_run(run_dir).scene.calibration.plane_heights_mm)


def _copy_lab(orig: Path, target_run: Path, lab: Path) -> None:
    """TIFFs only, renamed; the target images from ``target_run``."""
    shutil.rmtree(lab, ignore_errors=True)
    for cam in load_run(orig).cameras:
        (lab / cam).mkdir(parents=True)
        targets = {f"calib_z{k}": f"target_z{k}" for k in range(_planes(target_run))}
        for image, own in {**targets, **LAB_NAMES}.items():
            src = (target_run if image.startswith("calib") else orig) / "images" / cam
            if (src / f"{image}.tif").is_file():
                shutil.copy(src / f"{image}.tif", lab / cam / f"{own}.tif")


def _polygon(cam: Any, footprint_mm: tuple[float, float], z_mm: float, inset: float) -> str:
    """The slab's top outline in the image, shrunk by ``inset`` of its size (a drawn mask)."""
    fx, fy = (0.5 * (1.0 - inset) * f for f in footprint_mm)
    corners = np.array([[-fx, -fy, z_mm], [fx, -fy, z_mm], [fx, fy, z_mm], [-fx, fy, z_mm]])
    uv = np.clip(cam.project(corners), 0, [cam.width_px - 1, cam.height_px - 1])
    return "[" + ", ".join(f"[{u:.0f}, {v:.0f}]" for u, v in uv) + "]"


def _setup(orig: Path, target_run: Path, lab: Path, markers: str) -> Path:
    """The setup file a lab writes from what it knows (read here off the scene's values;
    the target's from the run its target images come from)."""
    run = load_run(orig)
    sc = run.scene
    iface, st = sc.interface, sc.stack
    cal = load_run(target_run).scene.calibration
    lines = [f'name = "{sc.name}-lab"', "[interface]",
             f"mean_height_mm = {iface.footprint_mean_mm:.4f}", f'kind = "{iface.kind}"']
    for key in ("wavelength_mm", "orientation_deg"):
        if key in iface.params:
            lines.append(f"{key} = {iface.params[key]}")
    lines += ["[stack]", f'kind = "{st.kind}"', f"index = {st.index}",
              f"footprint_mm = [{st.footprint_mm[0]}, {st.footprint_mm[1]}]"]
    if st.kind == "tank":
        lines += [f"air_gap_mm = {st.air_gap_mm}", f"glass_thickness_mm = {st.glass_thickness_mm}",
                  f"glass_index = {st.glass_index}"]
    dot = sc.pattern.number("dot_diameter_mm")
    if dot is not None:
        lines += ["[pattern]", f"dot_diameter_mm = {dot}"]
    planes = ", ".join(f"{z}" for z in cal.plane_heights_mm)
    lines += ["[target]", f"rows = {cal.rows}", f"cols = {cal.cols}",
              f"pitch_mm = {cal.pitch_mm}", f"dot_diameter_mm = {cal.dot_diameter_mm}",
              f"planes_mm = [{planes}]", f'markers = "{markers}"']
    for name, cam in run.cameras.items():
        d = name
        lines += [f"[cameras.{name}]", f"angle_deg = {cam.angle_deg:.0f}",
                  "calibration = [" + ", ".join(f'"{d}/target_z{k}.tif"'
                                                for k in range(len(cal.plane_heights_mm))) + "]",
                  f'measurement = "{d}/meas_*.tif"',
                  f'{REFERENCE[name]} = "{d}/{LAB_NAMES[REFERENCE[name]]}.tif"',
                  f"mask_polygon_px = {_polygon(cam, st.footprint_mm, iface.mean_height_mm, 0.04)}"]
        if markers == "none":  # read off the target image by hand, a pixel or two off
            origin = cam.project(np.array([[0.0, 0.0, 0.0]]))[0] + (1.2, -0.8)
            x_point = cam.project(np.array([[2 * cal.pitch_mm, 0.0, 0.0]]))[0] + (-1.0, 1.5)
            lines += [f"target_origin_px = [{origin[0]:.1f}, {origin[1]:.1f}]",
                      f"target_x_px = [{x_point[0]:.1f}, {x_point[1]:.1f}]"]
    path = lab / "setup.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean(a**2)))


def _compare(runs: dict[str, Path], method: str) -> list[dict[str, Any]]:
    """Per estimator: the rendered run's error, and each import's difference from it, as a
    level (mean) and a shape (RMS about that mean), µm."""
    orig = HeightMaps.read(runs["rendered"] / "recon" / method)
    rows = []
    for est, h in orig.elevation_mm.items():
        assert orig.true_mm is not None
        row: dict[str, Any] = {"method": method, "estimator": est,
                               "error_um": 1e3 * _rms(h - orig.true_mm)}
        for label in ("imported", "imported_unmarked"):
            other = HeightMaps.read(runs[label] / "recon" / method)
            if other.elevation_mm[est].shape != h.shape:
                row[f"{label}_level_um"] = row[f"{label}_shape_um"] = None
                continue
            d = other.elevation_mm[est] - h
            row[f"{label}_level_um"] = 1e3 * float(np.nanmean(d))
            row[f"{label}_shape_um"] = 1e3 * _rms(d - np.nanmean(d))
        rows.append(row)
    return rows


def main_(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="plexiglas_wave_orx")
    p.add_argument("--resolution", type=int, default=2048)
    p.add_argument("-o", "--out", type=Path, required=True)
    p.add_argument("--set", dest="overrides", action="append", default=[])
    p.add_argument("--reuse", action="store_true",
                   help="keep the renders and imports already in OUT; reconstruct again")
    args = p.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    common = ["--resolution", str(args.resolution), "-q", "--overwrite",
              *(a for s in args.overrides for a in ("--set", s))]
    t0 = time.perf_counter()
    fresh = not args.reuse
    if fresh or not (out / "rendered" / "manifest.json").is_file():
        _run(["render", args.scene, "-o", str(out / "rendered"), *common])
        # --images calib_z1 renders every target plane after the first
        _run(["render", args.scene, "-o", str(out / "unmarked_target"), *common, "--images",
              "calib_z0", "calib_z1", "--set", "calibration.markers=none", "--no-mesh-check"])
        fresh = True
    runs = {"rendered": out / "rendered"}
    for label, target, markers in (("imported", "rendered", "origin_and_axis"),
                                   ("imported_unmarked", "unmarked_target", "none")):
        lab = out / f"lab_{label}"
        if fresh or not (out / label / "manifest.json").is_file():
            _copy_lab(out / "rendered", out / target, lab)
            setup = _setup(out / "rendered", out / target, lab, markers)
            _run(["import", str(setup), "--images", str(lab),
                  "-o", str(out / label), "-q", "--overwrite"])
        runs[label] = out / label
    # the rendered run is reconstructed with the lab's masks too, so that every run
    # correlates the same pixels (FS-SS's level is the mean over them)
    # (the run's masks/<camera>.png keep their non-zero pixels); each method is given the
    # masks of the cameras it uses
    def masks(cams: tuple[str, ...]) -> list[str]:
        return [*(a for cam in cams for a in (
            "--mask", f"{cam}={out / 'imported' / 'masks' / f'{cam}.png'}")),
            "--mask-sense", "keep"]

    for label, run in runs.items():
        rendered = label == "rendered"
        _run(["reconstruct", str(run), "--method", "fsss", "-q", "--no-figures",
              *(masks(("vertical",)) if rendered else [])])
        _run(["reconstruct", str(run), "--method", "stereo", "--estimator", "all", "-q",
              "--no-figures", *(masks(("left", "right")) if rendered else [])])
    rows = _compare(runs, "fsss") + _compare(runs, "stereo")
    calib = {label: {c: q.residual_rms_px for c, q in load_run(r).result("stereo")
                     .calibration.items()} for label, r in runs.items()}
    record = {"scene": args.scene, "resolution_px": args.resolution, "overrides": args.overrides,
              "rows": rows, "stereo_calibration_rms_px": calib,
              "wall_s": time.perf_counter() - t0, "rendered_now": fresh}
    (out / "lab_roundtrip.json").write_text(json.dumps(record, indent=2) + "\n")
    lines = [f"# Lab round trip: {args.scene} at {args.resolution} px", "",
             "Heights of the imported runs minus the rendered run's (both with the lab's "
             "masks), as a level (the mean difference) and a shape (its RMS about that mean); "
             "µm.", "",
             "| method | estimator | rendered: error from the exact surface | imported: level "
             "| imported: shape | unmarked target: level | unmarked target: shape |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        def cell(v: float | None) -> str:
            return "–" if v is None else f"{v:+.2f}"

        lines.append(f"| {r['method']} | {r['estimator']} | {r['error_um']:.2f} | "
                     f"{cell(r['imported_level_um'])} | {cell(r['imported_shape_um'])} | "
                     f"{cell(r['imported_unmarked_level_um'])} | "
                     f"{cell(r['imported_unmarked_shape_um'])} |")
    lines += ["", "Stereo calibration residual, px RMS: " + "; ".join(
        f"{label} " + ", ".join(f"{c} {v:.4f}" for c, v in cams.items())
        for label, cams in calib.items()), "",
        f"Wall time {record['wall_s'] / 60:.1f} min"
        + ("." if fresh else " (the renders and imports of an earlier run reused).")]
    (out / "lab_roundtrip.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())
