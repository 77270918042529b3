"""The reconstruction methods' settings as definitions: those FS-SS and Stereo-PIV-SS
share, and each one's own.

Each is a :class:`fslab.spec.Setting` (name, default, kind, bounds, unit, help):
the methods' settings dataclasses (:class:`fslab.reconstruct.run_settings.RunSettingsBase`,
``FSSSRunSettings``, ``StereoRunSettings``) take their defaults and checks from
here, and ``fslab reconstruct`` its options' help, choices and ranges, so that the
command line and the code cannot disagree. The PIV's own settings (window, overlap,
passes, validation) are :mod:`fslab.pivsettings`'s. This module imports nothing
heavy: the parser reads it for ``fslab --help``.
"""

from __future__ import annotations

from typing import Any

from fslab.choices import ENGINES, FSSS_LEVELS, STEREO_LEVELS
from fslab.spec import Setting

__all__ = [
    "CALIBRATION",
    "CAMERAS",
    "DISPLACEMENT",
    "ENGINE",
    "ESTIMATOR",
    "FSSS_CALIBRATIONS",
    "FSSS_LEVEL",
    "INDEX_ERROR",
    "MASK_SENSE",
    "MEAN_HEIGHT_ERROR",
    "ROI",
    "SHARED",
    "STEREO_LEVEL",
    "STILL_MOTION",
]

CALIBRATION: Setting[str] = Setting(
    "calibration", "auto", "the cameras' mapping onto the pattern: from the target images "
    "(pinhole, with lens distortion when the run's calibration.distortion says; soloff: "
    "stereo only) or a rendered run's exact cameras; auto: stereo pinhole, fsss the exact "
    "camera of a rendered run and pinhole on a lab's images", "choice",
    choices=("auto", "pinhole", "soloff", "exact"))
#: The calibrations FS-SS allows: its geometry needs a pinhole camera's distance.
FSSS_CALIBRATIONS: tuple[str, ...] = ("auto", "exact", "pinhole")
ROI: Setting[str] = Setting(
    "roi", "truth", "region of interest: truth masks the pixels whose ray misses the "
    "interface's top face, none correlates every pixel", "choice", choices=("truth", "none"))
DISPLACEMENT: Setting[str] = Setting(
    "displacement", "piv", "compute the heights from the images' PIV or engine, or, on a "
    "rendered run, from the exact displacement at the same vectors (the method's own error, "
    "without the engine's)", "choice", choices=("piv", "truth"))
MASK_SENSE: Setting[str] = Setting(
    "mask_sense", "keep", "what the non-zero pixels of a mask file are: the pixels to "
    "correlate (keep) or those left out (exclude)", "choice", choices=("keep", "exclude"))
INDEX_ERROR: Setting[float] = Setting(
    "index_error", 0.0, "the liquid's refractive index the method assumes is the run's plus "
    "this", "real", ge=-0.5, le=0.5)
ENGINE: Setting[str] = Setting(
    "engine", "piv", "displacement engine (fslab docs engines)", "choice", choices=ENGINES)

#: The shared settings checked by their definitions, in the order they are checked.
SHARED: tuple[Setting[Any], ...] = (ENGINE, ROI, DISPLACEMENT, MASK_SENSE, INDEX_ERROR)

# FS-SS's own
MEAN_HEIGHT_ERROR: Setting[float] = Setting(
    "mean_height_error_mm", 0.0, "the mean height FS-SS assumes is the run's plus this",
    "real", unit="mm", ge=-100, le=100)
STILL_MOTION: Setting[str] = Setting(
    "still_motion", "turn", "how the film moved, where a still region gives the motion",
    "choice", choices=("turn", "slide"))
FSSS_LEVEL: Setting[str] = Setting(
    "level", "auto", "how the integrated height's constant is fixed", "choice",
    choices=FSSS_LEVELS)

# Stereo-PIV-SS's own
ESTIMATOR: Setting[str] = Setting(
    "estimator", "both", "height estimators", "choice",
    choices=("dz", "slope", "both", "exact", "all"))
STEREO_LEVEL: Setting[str] = Setting(
    "level", "calibration", "what sets the absolute level", "choice", choices=STEREO_LEVELS)
#: The stereo pair by default (the first two cameras: dz and slope).
CAMERAS: tuple[str, ...] = ("left", "right")
