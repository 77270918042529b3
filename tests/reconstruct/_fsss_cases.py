"""FS-SS of small rendered cases with imperfections, shared by the imperfection tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.render.image_cache import ImageCache
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import ReconResult
from tests.render._scenes import small_scene_dict

#: The OrX wave (A 0.3 mm, wavelength 10 mm over a 10 mm layer of n = 1.49).
WAVE = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3, "wavelength_mm": 10.0}


def fsss_case(run: Path, interface: dict[str, Any], imperfections: dict[str, Any],
              image_cache: Path | None = None) -> ReconResult:
    """Render ``interface`` with ``imperfections`` for the vertical camera (256 px at
    0.1 mm/px: flat reference and measurement) into ``run`` and reconstruct it with FS-SS
    (24 x 16 px windows). With ``image_cache``, an image whose recipe is in that folder
    (the test run's, :func:`tests.conftest.image_cache_dir`) is read from it, bit for bit."""
    data = small_scene_dict(interface, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    data["imperfections"] = imperfections
    render_run(scene_from_dict(data), run, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False,
               image_cache=None if image_cache is None else ImageCache(image_cache))
    return reconstruct_fsss(run, FSSSRunSettings(window_px=(24, 16)), progress=False,
                            figures=False)
