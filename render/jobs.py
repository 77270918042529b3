"""What images a run renders: one :class:`ImageJob` per image, and where each one's rays
start, pattern sits and occluders stand.

Pure: these read a :class:`~fslab.render.scene.Scene` and return plain values; the
renderer (:mod:`fslab.render.scenecache`, :mod:`fslab.render.imaging`), the cache's
recipes (:mod:`fslab.render.recipe`) and the run (:mod:`fslab.render.run`) share them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fslab.render.scene import Scene
from fslab.render.surfaces import Surface
from fslab.render.tracer import LANDING_TOLERANCE_PX, MIN_INTERPOLATED_SPP
from fslab.rundir import IMAGE_NAMES, MEASUREMENT, frame_image
from fslab.sections import CalibrationSetup

__all__ = ["ImageJob", "image_jobs", "landing_tolerance_px", "occluder_heights_mm",
           "pattern_offset_mm", "printed_target", "start_z_mm"]


@dataclass(frozen=True)
class ImageJob:
    """One image kind: what backdrop, at which height, through which interface.

    ``frame`` is the frame of a time series a measurement image shows (None otherwise).
    """

    name: str
    backdrop: str  # "pattern" | "target"
    z_mm: float
    interface: Surface | None
    frame: int | None = None

    @property
    def measures(self) -> bool:
        """Whether the image looks through the interface being measured."""
        return self.name == MEASUREMENT or self.frame is not None


def image_jobs(scene: Scene, names: Sequence[str]) -> list[ImageJob]:
    """The images to render; ``calib_z1`` stands for every target plane after the first,
    ``measurement`` for every frame of a time series.

    Raises
    ------
    ValueError
        A name that is not one of :data:`fslab.rundir.IMAGE_NAMES`.
    """
    planes = scene.imperfections.plane_heights_mm(scene.calibration.plane_heights_mm)
    calib = [ImageJob(f"calib_z{k}", "target", z, None) for k, z in enumerate(planes)]
    if scene.series is None:
        measured = [ImageJob(MEASUREMENT, "pattern", 0.0, scene.frames[0])]
    else:
        measured = [ImageJob(frame_image(k), "pattern", 0.0, surface, frame=k)
                    for k, surface in enumerate(scene.frames)]
    all_jobs = {
        "calib_z0": [calib[0]],
        "calib_z1": calib[1:],
        "reference": [ImageJob("reference", "pattern", 0.0, None)],
        "flat_reference": [ImageJob("flat_reference", "pattern", 0.0, scene.flat_interface())],
        MEASUREMENT: measured,
    }
    unknown = [n for n in names if n not in all_jobs]
    if unknown:
        raise ValueError(f"images={list(names)!r}: unknown {unknown[0]!r}; allowed: "
                         + ", ".join(IMAGE_NAMES))
    return [job for n in names for job in all_jobs[n]]


def start_z_mm(scene: Scene, interface: Surface | None) -> float:
    """Where the rays of an image through ``interface`` (None: no interface) start: 5 mm
    above the highest thing in that image's scene, the interface or a target plane."""
    top = interface.height_range_mm(scene.stack.footprint_mm)[1] if interface else 0.0
    return max(top, *scene.calibration.plane_heights_mm) + 5.0


def printed_target(scene: Scene) -> CalibrationSetup:
    """The calibration target as printed (``[imperfections]``: maybe scaled)."""
    setup, k = scene.calibration, scene.imperfections.target_scale
    if k == 1.0:
        return setup
    return dataclasses.replace(setup, pitch_mm=setup.pitch_mm * k,
                               dot_diameter_mm=setup.dot_diameter_mm * k,
                               size_mm=(setup.size_mm[0] * k, setup.size_mm[1] * k))


def pattern_offset_mm(scene: Scene, job: ImageJob) -> tuple[float, float]:
    """Where the pattern of ``job`` is moved to (``backdrop_shift_mm``: measurement images
    only)."""
    if job.backdrop == "pattern" and job.measures:
        return scene.imperfections.backdrop_shift_mm
    return (0.0, 0.0)


def occluder_heights_mm(scene: Scene, job: ImageJob) -> tuple[float, float] | None:
    """The heights of the occluders in ``job``'s image (the interface's at each one's
    centre), or None where the image has none (not a measurement, or none set)."""
    imp = scene.imperfections
    disc, needle = imp.occluder_disc_mm, imp.occluder_needle_mm
    if not job.measures or job.interface is None or not (disc[2] or any(needle)):
        return None
    x0, x1, y0, y1 = needle
    z = job.interface.height_mm(np.array([disc[0], (x0 + x1) / 2]),
                                np.array([disc[1], (y0 + y1) / 2]))
    return float(z[0]), float(z[1])


def landing_tolerance_px(scene: Scene, job: ImageJob) -> float:
    """How geometric mode samples the image of ``job``: through an interface and at enough
    samples per pixel, each sample's landing point is interpolated between its pixel's
    traced corners to this many pixels (:func:`~fslab.render.tracer.render_geometric`);
    0: every sample traced."""
    if job.interface is None or scene.render.spp < MIN_INTERPOLATED_SPP:
        return 0.0
    return LANDING_TOLERANCE_PX
