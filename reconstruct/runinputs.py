"""What both methods take from a run besides its images: masks and the PIV validation.

A run of a lab's own images may carry a mask per camera (``masks/<camera>.png``,
from the setup file) and the PIV validation its setup asks for; the command
line may add a mask file and change the validation. :func:`piv_validation`
and :func:`camera_mask` resolve both in one place, so FS-SS and
Stereo-PIV-SS treat them alike.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.rundir import Run, read_mask
from fslab.sections import PIVValidation

__all__ = ["camera_mask", "piv_validation", "validation_fields"]


def piv_validation(run: Run, given: PIVValidation | None,
                   overrides: Mapping[str, Any] | None = None) -> PIVValidation:
    """The validation to use: ``given``, else the run's setup's, else the defaults.

    ``overrides`` (field name to value, ``None`` values ignored) replace
    single fields of it (the command line's flags).
    """
    base = given
    if base is None:
        lab = run.manifest.lab
        base = lab.piv if lab is not None else PIVValidation()
    changes = {k: val for k, val in (overrides or {}).items() if val is not None}
    return dataclasses.replace(base, **changes) if changes else base


def validation_fields(validation: PIVValidation) -> dict[str, Any]:
    """The :class:`fslab.reconstruct.piv.PIVSettings` fields a validation sets."""
    return {"median_threshold": validation.median_threshold,
            "median_radius": validation.median_radius,
            "min_peak_ratio": validation.min_peak_ratio,
            "replace_outliers": validation.replace_outliers}


def camera_mask(run: Run, camera: str, mask_files: Mapping[str, str],
                roi: NDArray[np.bool_] | None) -> NDArray[np.bool_] | None:
    """The pixels of ``camera`` to correlate: the region of interest, the run's and the user's mask.

    Parameters
    ----------
    run : Run
    camera : str
    mask_files : mapping of str to str
        Mask image files by camera (the command line's ``--mask``); they
        replace the run's own mask of that camera.
    roi : ndarray of bool, optional
        The region the truth allows (rendered runs), or None.

    Raises
    ------
    ValueError
        One line: an unreadable mask, or one of the wrong size.
    """
    shape = (run.cameras[camera].height_px, run.cameras[camera].width_px)
    if camera in mask_files:
        p = Path(mask_files[camera])
        if not p.is_file():
            raise ValueError(f"--mask {camera}={p}: file not found")
        user: NDArray[np.bool_] | None = read_mask(p)
        where = f"--mask {camera}={p}"
    else:
        user = run.mask(camera)
        where = f"run {run.path}: masks/{camera}.png"
    if user is not None and user.shape != shape:
        raise ValueError(f"{where} is {user.shape[1]}x{user.shape[0]} px, camera {camera!r} "
                         f"has {shape[1]}x{shape[0]} px")
    if user is None:
        return roi
    return user if roi is None else user & roi
