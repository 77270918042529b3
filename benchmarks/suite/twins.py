"""Checkerboard twins of the suite's cases: the same setup over a checkerboard, for FCD.

Fourier demodulation (:mod:`fslab.reconstruct.fcd`) measures a displacement as
the phase of the checkerboard's carriers, known modulo a period; it masks a
pixel whose phase moved by more than ``max_period_fraction`` (0.4) of one. So a
case's twin needs a period that the case's largest displacement stays within,
and one the camera resolves. :func:`checkerboard_period_mm` chooses it from the
exact trace of the case's cameras (:func:`fslab.render.trace.trace_camera`,
numpy only, a fraction of a second at the 128 px used here):

- FS-SS: the shift on the pattern between the flat reference (through the
  level interface) and the measurement, at the same pixel;
- Stereo-PIV-SS: the shift between the reference (no interface) and the
  measurement, less the flat layer's shift at the origin (the prior the engine
  runs with, :func:`fslab.reconstruct.engines.displacements`).

A checkerboard's carriers lie along the diagonals, ``k = (+-1, +-1) 2 pi / P``,
so a shift ``d`` moves their phases by ``2 pi (|dx| + |dy|) / P`` at most; the
phase moved per carrier is unchanged by the camera's local linear map (``k``
maps by ``A^-T``, ``d`` by ``A``), so the pattern-plane shift in mm is the
right measure for any camera angle.

A twin is rendered with at least :data:`MIN_SPP` samples per pixel. Geometric mode
samples every pixel at the same sub-pixel points (:mod:`fslab.render.tracer`), so a
periodic backdrop's sharp edges alias coherently against them into a moiré that
random dots do not show: FCD on the convex lens at 256 px is off by 0.058 px RMS at
4 samples and 0.012 px at 16 (PIV on the dots at 4: 0.020 px).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fslab.render.scene import Scene
from fslab.render.trace import trace_camera

__all__ = ["CheckerboardTwin", "checkerboard_period_mm", "largest_shift_mm"]

#: The share of FCD's limit (``max_period_fraction``) a twin's largest shift may use: the
#: trace at 128 px can miss the peak of a feature finer than its pixels.
MARGIN = 0.9
#: A twin's period spans at least this many pixels: above FCD's own warning
#: (:data:`fslab.reconstruct.fcd.MIN_PERIOD_PX`, 6 px, where the squares' harmonics alias
#: into the carriers' bands), with room for a backdrop the interface compresses.
MIN_PERIOD_PX = 8.0
#: Periods are rounded up to this step (mm).
PERIOD_STEP_MM = 0.1
#: Sensor size (px) of the trace the shifts are taken from (the field of view is kept).
TRACE_PX = 128
#: The fewest samples per pixel a twin is rendered with.
MIN_SPP = 16


@dataclass(frozen=True)
class CheckerboardTwin:
    """A case's checkerboard twin.

    Parameters
    ----------
    period_mm : float
        The checkerboard's period (two squares, mm).
    largest_shift_mm : float
        The largest ``|dx| + |dy|`` on the pattern the engine must measure (mm).
    spp : int
        Samples per pixel (the scene's, at least :data:`MIN_SPP`).
    overrides : tuple of str
        The scene overrides that put the twin's checkerboard in place of the dots (and
        raise the samples per pixel).
    """

    period_mm: float
    largest_shift_mm: float
    spp: int
    overrides: tuple[str, ...]


def largest_shift_mm(scene: Scene, methods: Sequence[str]) -> float:
    """The largest ``|dx| + |dy|`` (mm, on the pattern) that FCD must measure in a scene.

    Parameters
    ----------
    scene : Scene
        The case's scene (any resolution; traced at :data:`TRACE_PX`).
    methods : sequence of {"fsss", "stereo"}
        The methods the case runs: FS-SS's vertical camera, the stereo pair.

    Returns
    -------
    float
        Over every camera's pixels with a valid exact trace (no total internal
        reflection, no crossing rays, on the slab).
    """
    cams = scene.cameras.with_resolution(TRACE_PX).cameras()
    flat = scene.flat_interface()
    largest = 0.0
    for method in methods:
        for name in (("vertical",) if method == "fsss" else ("left", "right")):
            cam = cams[name]
            meas = trace_camera(cam, scene.frames[0], scene.stack)
            level = trace_camera(cam, flat, scene.stack)
            if method == "fsss":
                shift = meas["landing_mm"] - level["landing_mm"]
            else:
                seen = level["landing_flat_mm"].reshape(-1, 2)
                centre = int(np.nanargmin(np.hypot(seen[:, 0], seen[:, 1])))
                prior = (level["landing_mm"] - level["landing_flat_mm"]).reshape(-1, 2)[centre]
                shift = meas["landing_mm"] - meas["landing_flat_mm"] - prior
            reach = np.abs(shift).sum(axis=-1)[meas["valid"]]
            if reach.size:
                largest = max(largest, float(np.nanmax(reach)))
    return largest


def checkerboard_period_mm(scene: Scene, methods: Sequence[str], *,
                           max_period_fraction: float = 0.4) -> CheckerboardTwin:
    """The checkerboard twin of a scene: a period its largest shift stays within.

    Parameters
    ----------
    scene : Scene
        The case's scene, at the resolution it is rendered at (for
        :data:`MIN_PERIOD_PX`).
    methods : sequence of {"fsss", "stereo"}
    max_period_fraction : float
        FCD's limit (:attr:`fslab.reconstruct.fcd.FCDSettings.max_period_fraction`).

    Returns
    -------
    CheckerboardTwin
        Period ``max(largest / (MARGIN * max_period_fraction), MIN_PERIOD_PX *
        mm_per_px)``, rounded up to :data:`PERIOD_STEP_MM`; samples per pixel at least
        :data:`MIN_SPP`.

    Examples
    --------
    >>> from fslab.render.scene import scene_from_dict
    >>> s = scene_from_dict({"name": "w", "interface": {"kind": "cosine",
    ...     "mean_height_mm": 20.0, "amplitude_mm": 0.5, "wavelength_mm": 20.0},
    ...     "stack": {"kind": "solid", "index": 1.49}})
    >>> twin = checkerboard_period_mm(s, ["fsss"])
    >>> round(twin.largest_shift_mm, 2), twin.period_mm
    (1.03, 2.9)
    """
    largest = largest_shift_mm(scene, methods)
    need = max(largest / (MARGIN * max_period_fraction), MIN_PERIOD_PX * scene.cameras.mm_per_px)
    period = math.ceil(round(need / PERIOD_STEP_MM, 6)) * PERIOD_STEP_MM
    period = round(period, 6)
    spp = max(scene.render.spp, MIN_SPP)
    overrides = ('pattern.kind="checkerboard"', f"pattern.period_mm={period:g}",
                 *((f"render.spp={spp}",) if spp != scene.render.spp else ()))
    return CheckerboardTwin(period_mm=period, largest_shift_mm=largest, spp=spp,
                            overrides=overrides)
