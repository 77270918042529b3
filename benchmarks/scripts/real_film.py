"""A lab's FCD film, rendered with what its camera did to it, reconstructed with every default.

The film: a water tank filmed from 0.8 m by a vertical 8-bit camera, air 57 mm, acrylic
12 mm (n = 1.49), water 43 mm, a 2.2 mm checkerboard (7.1 px at 512 px over a 161 mm
view), circular ripples of 9.4 mm (30 px at 1024 px) and 0.02 mm. The measurement is half
as bright as the reference (``measurement_gain_pct = -50``) and both images are 8-bit
(``sensor_bits = 8``), as that camera's were. Then FS-SS with FCD
(``fslab reconstruct RUN --method fsss --engine fcd``, every default): the valid share and
the errors against the exact surface.

With ``--shift`` the film also moves by about (0.8, 1.5) px between the reference and the
measurement, twice: the backdrop slides (``backdrop_shift_mm``, a translation, which the
stack's apparent depth magnifies by D / (D - sum t (1 - 1/n)) = 1.9 % under the tank) and
the camera turns (``camera_motion_deg``, the same shift in pixels at every depth). The
tank's footprint is narrowed to 120 mm across x so that bands at the image's left and
right edges see the pattern beside the tank (a region not under the interface); FS-SS
runs without a motion option and with ``--still-mask`` on those bands, with either
``--still-motion`` (``turn``: the same pixels at every depth; ``slide``: scaled by
L / (L - D) under the stack), and the angle between the planes fitted to the
reconstructed and the exact heights is printed.

    python benchmarks/scripts/real_film.py -o /tmp/film
    python benchmarks/scripts/real_film.py -o /tmp/film --resolution 1024 --shift
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from fslab.cli import main
from fslab.rundir import HeightMaps, load_run
from fslab.rundir.imageio import write_mask

__all__ = ["DISTANCE_MM", "FOCAL_MM", "LEVEL_MM", "NARROW_MM", "SHIFT_PX", "cli", "mm_per_px",
           "reconstruct", "render", "row", "scene_text", "still_bands", "tilt_error_deg"]

#: Lens to pattern (mm) and focal length (mm): 0.314 mm/px on the pattern at 512 px.
DISTANCE_MM = 800.0
FOCAL_MM = 18.4
#: Height of the interface above the pattern (57 + 12 + 43 mm).
LEVEL_MM = 112.0
#: The backdrop's move between reference and film, in pixels of the pattern plane.
SHIFT_PX = (0.8, 1.5)
#: The tank's width across x with ``--shift``, so that the image's edges see beside it.
NARROW_MM = 120.0


def scene_text(resolution: int, *, motion: str = "") -> str:
    """The film's scene file; ``motion`` an ``[imperfections]`` line that moves the film,
    with the tank narrowed to leave bands beside it."""
    footprint = [NARROW_MM, 400.0] if motion else [400.0, 400.0]
    return f"""name = "tank_film"
description = "a tank filmed from 0.8 m by an 8-bit camera, the film half as bright"

[interface]
kind = "circular_ripple"
mean_height_mm = {LEVEL_MM}
amplitude_mm = 0.02
wavelength_mm = 9.4

[stack]
kind = "tank"
index = 1.33
air_gap_mm = 57.0
glass_thickness_mm = 12.0
glass_index = 1.49
footprint_mm = {footprint}

[pattern]
kind = "checkerboard"
period_mm = 2.2
size_mm = [400.0, 400.0]

[cameras]
distance_mm = {DISTANCE_MM}
focal_length_mm = {FOCAL_MM}
resolution_px = {resolution}

[imperfections]
measurement_gain_pct = -50.0
sensor_bits = 8
{motion}
"""


def mm_per_px(run: Path) -> float:
    """The pattern plane's pixel (mm) of the run's vertical camera."""
    cam = load_run(run).cameras["vertical"]
    return float(cam.centre_mm[2] / cam.fx_px)


def render(out: Path, resolution: int, motion: str = "") -> Path:
    out.mkdir(parents=True, exist_ok=True)
    scene = out / "scene.toml"
    scene.write_text(scene_text(resolution, motion=motion))
    run = out / "run"
    assert main(["render", str(scene), "-o", str(run), "--cameras", "vertical", "--images",
                 "flat_reference", "measurement", "--no-previews", "-q", "--overwrite"]) == 0
    return run


def reconstruct(run: Path, *extra: str) -> dict[str, object]:
    assert main(["reconstruct", str(run), "--method", "fsss", "--engine", "fcd", "-q",
                 "--no-figures", *extra]) == 0
    result = json.loads((run / "recon" / "fsss" / "result.json").read_text())
    return dict(result)


def tilt_error_deg(run: Path) -> float:
    """The angle between the planes fitted to the reconstructed and the exact heights."""
    hm = HeightMaps.read(run / "recon" / "fsss")
    assert hm.true_mm is not None
    m = hm.fields["mask"].astype(bool) & np.isfinite(hm.true_mm)
    xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
    a = np.column_stack([np.ones(m.sum()), xx[m], yy[m]])
    got = np.linalg.lstsq(a, hm.elevation_mm["fsss"][m], rcond=None)[0]
    true = np.linalg.lstsq(a, hm.true_mm[m], rcond=None)[0]
    n1 = np.array([-got[1], -got[2], 1.0])
    n2 = np.array([-true[1], -true[2], 1.0])
    c = float(n1 @ n2 / np.linalg.norm(n1) / np.linalg.norm(n2))
    return math.degrees(math.acos(min(1.0, c)))


def still_bands(run: Path, resolution: int, mm_px: float) -> Path:
    """A still mask of the columns that see the pattern beside the narrowed tank: a ray to
    pattern x crosses the interface level at x (D - h) / D, beside the footprint when that
    is beyond its half width; a margin of 8 px keeps FCD's kernel off the tank's edge."""
    edge_px = NARROW_MM / 2 * DISTANCE_MM / (DISTANCE_MM - LEVEL_MM) / mm_px
    cols = np.abs(np.arange(resolution) - (resolution - 1) / 2) > edge_px + 8
    if not cols.any():
        raise ValueError(f"no column sees beside the {NARROW_MM:g} mm tank at {resolution} px")
    mask = np.broadcast_to(cols[None, :], (resolution, resolution)).copy()
    path = run.parent / "still.png"
    write_mask(path, mask)
    return path


def row(label: str, result: dict[str, object], tilt: float | None = None) -> str:
    diag = result["diagnostics"]
    assert isinstance(diag, dict)
    est = result["estimators"]
    assert isinstance(est, dict)
    m = est["fsss"]["metrics"]
    text = (f"  {label:<34} valid {diag['engine']['valid_pct']:5.1f} %, amplitude "
            f"{m['amplitude_error_rel_pct']:+.2f} %, mean {m['mean_height_error_mm'] * 1e3:+.2f} "
            f"um, RMS {m['rms_error_mm'] * 1e3:.2f} um")
    if tilt is not None:
        text += f", plane {tilt:.4f} deg from the exact one"
    return text


def cli(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument("--resolution", type=int, default=512, help="sensor px (default 512)")
    p.add_argument("--shift", action="store_true",
                   help="also the film whose backdrop moved by (0.8, 1.5) px")
    args = p.parse_args(argv)
    run = render(args.out / "film", args.resolution)
    print(f"tank film at {args.resolution} px, half as bright, 8-bit, FCD with every default")
    print(row("film", reconstruct(run)))
    if args.shift:
        mm_px = mm_per_px(run)
        f_px = load_run(run).cameras["vertical"].fx_px
        moves = {
            # the backdrop slid: a translation, seen larger through the stack than beside it
            "backdrop shifted": f"backdrop_shift_mm = [{SHIFT_PX[0] * mm_px:.6f}, "
                                f"{SHIFT_PX[1] * mm_px:.6f}]",
            # the camera turned: the same shift in pixels at every depth
            "camera turned": "camera_motion_deg = {vertical = ["
                             f"{math.degrees(SHIFT_PX[1] / f_px):.6f}, "
                             f"{math.degrees(SHIFT_PX[0] / f_px):.6f}, 0]}}"}
        for k, (label, line) in enumerate(moves.items()):
            moved = render(args.out / f"moved{k}", args.resolution, line)
            still = still_bands(moved, args.resolution, mm_px)
            plain = reconstruct(moved)
            print(row(f"{label}, no option", plain, tilt_error_deg(moved)))
            for how in ("turn", "slide"):
                fixed = reconstruct(moved, "--still-mask", f"vertical={still}",
                                    "--still-motion", how)
                motion = fixed["diagnostics"]["camera_motion"]["vertical"]  # type: ignore[index]
                print(row(f"{label}, still mask, {how}", fixed, tilt_error_deg(moved))
                      + f"; motion ({motion['u_px']:+.3f}, {motion['v_px']:+.3f}) px")
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
