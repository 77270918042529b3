"""A camera that moved between reference and measurement: the FS-SS tilt without and with
each remedy.

Renders a scene's vertical camera (default the OrX wave at 512 px), shifts its measurement
by a motion (default (0.8, 1.5) px, cubic spline) in two copies of the run: one as it is,
one with a band at the left edge replaced by the shifted flat reference (a region not
under the interface, as a dry margin would be). FS-SS then runs from the band's far side
on (a mask) without an option, with ``--remove-mean-displacement`` and with
``--still-mask`` on the band, and the angle between the planes fitted to the
reconstructed and the exact heights is printed for each, with the motion found.

    python benchmarks/scripts/camera_motion.py -o /tmp/motion
    python benchmarks/scripts/camera_motion.py --scene plexiglas_wave_orx_checkerboard \\
        --engine fcd --fcd-unwrap -o /tmp/motion_fcd
"""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from fslab.cli import main
from fslab.reconstruct.fcd import FCDSettings
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.rundir import HeightMaps, load_run
from fslab.rundir.imageio import write_exr, write_mask
from fslab.rundir.layout import image_path

__all__ = ["parse", "run"]


def _tilt_error_deg(run: Path) -> float:
    hm = HeightMaps.read(run / "recon" / "fsss")
    m = hm.fields["mask"].astype(bool)
    assert hm.true_mm is not None
    xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
    a = np.column_stack([np.ones(m.sum()), xx[m], yy[m]])
    rec = np.linalg.lstsq(a, hm.elevation_mm["fsss"][m], rcond=None)[0]
    true = np.linalg.lstsq(a, hm.true_mm[m], rcond=None)[0]
    return math.degrees(math.atan(math.hypot(rec[1] - true[1], rec[2] - true[2])))


def run(args: argparse.Namespace) -> None:
    out = Path(args.out)
    src = out / "render"
    if not src.exists():
        assert main(["render", args.scene, "-o", str(src), "--resolution", str(args.resolution),
                     "--cameras", "vertical", "--images", "flat_reference", "measurement",
                     "-q"]) == 0
    rendered = load_run(src)
    ref = rendered.image("vertical", "flat_reference")
    meas = rendered.image("vertical", "measurement")
    still = np.zeros(ref.shape, bool)
    still[:, :args.band_px] = True
    roi = np.zeros(ref.shape, bool)
    roi[:, args.band_px + args.gap_px:] = True
    write_mask(out / "roi.png", roi)
    write_mask(out / "still.png", still)
    runs = {}
    for name, image in (("moved", meas), ("moved_band", np.where(still, ref, meas))):
        d = out / name
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(src, d, ignore=shutil.ignore_patterns("recon"))
        shifted = ndimage.shift(image.astype(np.float64), (args.motion_px[1], args.motion_px[0]),
                                order=3, mode="nearest")
        write_exr(image_path(d, "vertical", "measurement", "exr"), shifted.astype(np.float32))
        runs[name] = d
    cases: list[tuple[str, Path, dict[str, Any]]] = [
        ("unmoved", src, {}), ("moved, no option", runs["moved"], {}),
        ("moved, remove mean", runs["moved"], {"remove_mean_displacement": True}),
        ("moved, still mask", runs["moved_band"],
         {"still_mask_files": {"vertical": str(out / "still.png")}})]
    print(f"{args.scene} at {args.resolution} px, {args.engine}, motion {tuple(args.motion_px)} "
          f"px, band {args.band_px} px, heights from column {args.band_px + args.gap_px}")
    for label, folder, extra in cases:
        res = reconstruct_fsss(folder, FSSSRunSettings(
            engine=args.engine, fcd=FCDSettings(unwrap=args.fcd_unwrap),
            mask_files={"vertical": str(out / "roi.png")}, **extra), progress=False,
            figures=False)
        motion = res.diagnostics["camera_motion"].get("vertical")
        found = "" if motion is None else (f", motion ({motion['u_px']:.4f}, "
                                           f"{motion['v_px']:.4f}) px from "
                                           f"{motion['n_vectors']} vectors")
        print(f"  {label:<20} plane {_tilt_error_deg(folder):.4f} deg from the exact one, "
              f"RMS {res.estimators['fsss'].value('rms_error_mm'):.4f} mm, "
              f"{len(res.warnings)} warning(s){found}")


def parse() -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="plexiglas_wave_orx")
    p.add_argument("--resolution", type=int, default=512)
    p.add_argument("--engine", choices=["piv", "fcd", "flow"], default="piv")
    p.add_argument("--fcd-unwrap", action="store_true")
    p.add_argument("--motion-px", type=float, nargs=2, default=(0.8, 1.5), metavar=("U", "V"))
    p.add_argument("--band-px", type=int, default=96)
    p.add_argument("--gap-px", type=int, default=32)
    p.add_argument("-o", "--out", required=True)
    return p.parse_args()


if __name__ == "__main__":
    run(parse())
