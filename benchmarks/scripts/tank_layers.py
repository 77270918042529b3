"""FS-SS of a tank reconstructed with its own layers and with the reference setup's.

Renders a cosine wave (amplitude 0.1 mm, wavelength 8 mm) over 5.3 mm of water in a
tank of 20 mm air and 10 mm glass (256 px at 0.1 mm/px, vertical camera only), then
reconstructs it twice: with the run's stack, and with the stack's layers replaced by
the reference setup's (7.6 mm air, 5 mm glass), what a setup file without its tank's
layers used to get. Prints the FS-SS errors of both (``docs/setup-file.md``).

    python benchmarks/scripts/tank_layers.py -o /tmp/tank_layers
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from fslab.cli import main
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import load_run

__all__ = ["PITCH_UM", "main_", "scene"]

#: 0.1 mm/px on the pattern at 1600 mm with f = 200 mm (magnification 1/7), 256 px.
PITCH_UM = 0.1 / 7.0 * 1000.0 * 192 / 256


def scene(air_gap_mm: float = 20.0, glass_mm: float = 10.0, water_mm: float = 5.3) -> dict:
    return {
        "name": "tank-layers",
        "interface": {"kind": "cosine", "mean_height_mm": air_gap_mm + glass_mm + water_mm,
                      "amplitude_mm": 0.1, "wavelength_mm": 8.0},
        "stack": {"kind": "tank", "index": 1.33, "air_gap_mm": air_gap_mm,
                  "glass_thickness_mm": glass_mm, "glass_index": 1.52,
                  "footprint_mm": [40.0, 40.0]},
        "pattern": {"kind": "random_dots", "size_mm": [40.0, 40.0], "dot_diameter_mm": 0.4,
                    "seed": 3},
        "calibration": {"size_mm": [40.0, 40.0], "rows": 7, "cols": 7, "pitch_mm": 4.0,
                        "dot_diameter_mm": 0.8},
        "cameras": {"resolution_px": 256, "pixel_pitch_um": PITCH_UM},
        "render": {"spp": 4, "texel_oversample": 4.0},
    }


def main_(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--out", type=Path, required=True)
    args = p.parse_args(argv)
    shutil.rmtree(args.out, ignore_errors=True)
    own = args.out / "own_layers"
    render_run(scene_from_dict(scene()), own, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    default = args.out / "reference_layers"
    shutil.copytree(own, default)
    manifest = default / "manifest.json"
    data = json.loads(manifest.read_text())
    data["scene"]["stack"].update({"air_gap_mm": 7.6, "glass_thickness_mm": 5.0})
    manifest.write_text(json.dumps(data))
    for run in (own, default):
        if main(["reconstruct", str(run), "--method", "fsss", "-q", "--no-figures"]) != 0:
            return 1
        est = load_run(run).result("fsss").estimators["fsss"]
        print(f"{run.name:>17}: RMS error {1000 * (est.value('rms_error_mm') or 0):.1f} um, "
              f"amplitude {est.value('amplitude_error_rel_pct') or 0:+.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_())
