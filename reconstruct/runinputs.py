"""What both methods take from a run besides its images: masks and the PIV validation.

A run of a lab's own images may carry a mask per camera (``masks/<camera>.png``,
from the setup file) and the PIV validation its setup asks for; the command
line may add a mask file and change the validation. :func:`piv_validation`
and :func:`camera_mask` resolve both in one place, so FS-SS and
Stereo-PIV-SS treat them alike.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.rundir import Run, read_mask
from fslab.sections import PIVValidation
from fslab.validate import choice

__all__ = [
    "MASK_SENSES",
    "NEGLIGIBLE_EXCLUDED_PCT",
    "SUSPECT_MASK_PCT",
    "camera_mask",
    "check_mask",
    "check_mask_cameras",
    "frame_diagnostics",
    "mask_file",
    "mask_warning",
    "pass_fields",
    "piv_validation",
    "still_region",
    "suspect_mask",
    "validation_fields",
    "vectors_in_mask",
    "window_choice",
    "without_still",
]


#: What a mask file's non-zero pixels are: the pixels to use (``keep``: fslab's
#: ``masks/<camera>.png``, ``height.npz``'s ``mask``) or those left out (``exclude``:
#: OpenPIV's and PIVlab's masks).
MASK_SENSES = ("keep", "exclude")

#: A mask file that keeps under this share of the camera's pixels is warned about as
#: possibly inverted (%). A region of interest a PIV field is measured in covers a good part
#: of the image (the slab or the liquid seen through it); a file that leaves out only a small
#: feature (a reflection, a bubble, a marker) and is read in the wrong sense keeps that
#: feature alone, a few per cent of the image: 5 % is a square of 0.22 times the image's
#: side, a handful of final PIV windows.
SUSPECT_MASK_PCT = 5.0

#: A mask file that leaves out under this share of the pixels is warned about too (%): 0.5 %
#: of a 1024 px image is a 72 px square, about four final windows of 36 px, too little for a
#: mask anyone meant; the file likely marks, in the other sense, a tiny region of interest.
NEGLIGIBLE_EXCLUDED_PCT = 0.5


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


def frame_diagnostics(run: Run) -> dict[str, Any]:
    """Which frame of a time series a reconstruction is of (its index and instant), or nothing."""
    if run.frame is None:
        return {}
    return {"frame": run.frame, "time_s": run.time_s}


def validation_fields(validation: PIVValidation) -> dict[str, Any]:
    """The :class:`fslab.reconstruct.piv.PIVSettings` fields a validation sets (same names),
    but its window sequence (:func:`pass_fields`)."""
    out = dataclasses.asdict(validation)
    del out["windows_px"]
    return out


def window_choice(validation: PIVValidation, window_px: tuple[int, int] | None
                  ) -> PIVValidation:
    """The validation without its window sequence where the caller gives a window: a method's
    ``window_px`` overrides the setup's ``[piv] windows_px``, as a command line's flag does."""
    if window_px is None or validation.windows_px is None:
        return validation
    return dataclasses.replace(validation, windows_px=None)


def pass_fields(validation: PIVValidation, window_px: tuple[int, int], n_passes: int,
                initial_window_px: tuple[int, int] | None = None) -> dict[str, Any]:
    """The :class:`fslab.reconstruct.piv.PIVSettings` fields of the pass schedule: the
    validation's ``windows_px`` when it has one, else the method's window, passes and first
    window."""
    if validation.windows_px is not None:
        return {"windows_px": validation.windows_px}
    return {"window_px": window_px, "n_passes": n_passes, "initial_window_px": initial_window_px}


def camera_mask(run: Run, camera: str, mask_files: Mapping[str, str],
                roi: NDArray[np.bool_] | None, *, sense: str = "keep"
                ) -> tuple[NDArray[np.bool_] | None, tuple[str, ...]]:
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
    sense : {"keep", "exclude"}
        What the non-zero pixels of a ``mask_files`` file are (:data:`MASK_SENSES`); the
        run's own ``masks/<camera>.png`` always keeps its non-zero pixels.

    Returns
    -------
    mask : ndarray of bool or None
        True where the method correlates; None: every pixel.
    warnings : tuple of str
        One line when a file of ``mask_files`` keeps or leaves out almost every pixel
        (:func:`suspect_mask`).

    Raises
    ------
    ValueError
        One line: an unreadable mask, one of the wrong size, or one that keeps no pixel.
    """
    shape = (run.cameras[camera].height_px, run.cameras[camera].width_px)
    notes: tuple[str, ...] = ()
    if camera in mask_files:
        p = Path(mask_files[camera])
        where = f"--mask {camera}={p}"
        user: NDArray[np.bool_] | None = mask_file(p, shape, where, sense=sense)
        assert user is not None
        notes = suspect_mask(user, where, sense)
    else:
        user = run.mask(camera)
        if user is not None:
            check_mask(user, shape, f"run {run.path}: masks/{camera}.png")
    if user is None:
        return roi, notes
    return (user if roi is None else user & roi), notes


def check_mask_cameras(files: Mapping[str, str], used: Sequence[str], existing: Sequence[str],
                       option: str) -> None:
    """Refuse a mask file of a camera the method does not use (one line naming it).

    Parameters
    ----------
    files : mapping of str to str
        Mask files by camera (``--mask CAMERA=FILE``'s).
    used : sequence of str
        The cameras the method correlates.
    existing : sequence of str
        The run's cameras.
    option : str
        The option to name (``--mask``, ``--still-mask``).

    Raises
    ------
    ValueError
        ``--mask vertcal=m.png: the run has no camera 'vertcal'; its cameras: vertical,
        left, right``, or one the method does not use.
    """
    for cam, path in files.items():
        if cam not in existing:
            raise ValueError(f"{option} {cam}={path}: the run has no camera {cam!r}; its "
                             f"cameras: {', '.join(existing)}")
        if cam not in used:
            raise ValueError(f"{option} {cam}={path}: the method does not use camera {cam!r} "
                             f"(it uses {', '.join(used)}): the mask would be ignored")


def still_region(run: Run, camera: str, still_files: Mapping[str, str]
                 ) -> tuple[NDArray[np.bool_] | None, str]:
    """The region of ``camera`` not under the interface, and how to name it in an error.

    Parameters
    ----------
    run : Run
    camera : str
    still_files : mapping of str to str
        Still-region image files by camera (the command line's ``--still-mask``); they
        replace the run's own (``masks/still/<camera>.png``, from the setup file's
        ``still_mask`` or ``still_polygon_px``).

    Raises
    ------
    ValueError
        One line: an unreadable file, one of the wrong size or with no non-zero pixel.
    """
    shape = (run.cameras[camera].height_px, run.cameras[camera].width_px)
    if camera in still_files:
        p = Path(still_files[camera])
        where = f"--still-mask {camera}={p}"
        return mask_file(p, shape, where), where
    where = f"run {run.path}: masks/still/{camera}.png"
    still = run.still_mask(camera)
    if still is not None:
        check_mask(still, shape, where)
    return still, where


def without_still(mask: NDArray[np.bool_] | None, still: NDArray[np.bool_] | None
                  ) -> NDArray[np.bool_] | None:
    """The pixels a method correlates less the still region (not under the interface, it
    has no slope to measure)."""
    if still is None:
        return mask
    keep = ~still if mask is None else mask & ~still
    if not keep.any():
        raise ValueError("the still region covers every pixel the method would correlate: "
                         "it must mark only a region not under the interface")
    return keep


def vectors_in_mask(mask: NDArray[np.bool_] | None, x_px: NDArray[np.float64],
                    y_px: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Which vectors of the grid ``(x_px, y_px)`` lie on a pixel ``mask`` leaves out.

    ``mask`` is True on the pixels a method correlates (None: every pixel). A vector at
    a half-integer position (an even window's centre) touches two pixels along that
    axis; it is masked when any pixel it touches is, as an image mask sampled at the
    vector's position marks it. Positions off the image count as masked.

    Returns
    -------
    (ny, nx) bool
    """
    x = np.asarray(x_px, dtype=np.float64)
    y = np.asarray(y_px, dtype=np.float64)
    out = np.zeros((y.size, x.size), dtype=bool)
    if mask is None:
        return out
    h, w = mask.shape
    for rows in (np.floor(y), np.ceil(y)):
        for cols in (np.floor(x), np.ceil(x)):
            r, c = rows.astype(np.intp), cols.astype(np.intp)
            r_in, c_in = (r >= 0) & (r < h), (c >= 0) & (c < w)
            inside = r_in[:, None] & c_in[None, :]
            hit = np.ones(out.shape, dtype=bool)
            hit[inside] = ~mask[np.ix_(np.clip(r, 0, h - 1), np.clip(c, 0, w - 1))][inside]
            out |= hit
    return out


def mask_warning(run: Run, camera: str, mask: NDArray[np.bool_] | None) -> tuple[str, ...]:
    """A warning when a run without truth correlates every pixel of ``camera`` (no mask)."""
    if mask is not None or run.has_truth:
        return ()
    return (f"camera {camera!r} has no mask: every pixel is correlated, those outside the "
            "liquid or slab too, and their vectors enter the heights; give a mask around it "
            "(the setup's mask or mask_polygon_px, or --mask)",)


def check_mask(mask: NDArray[np.bool_], shape: tuple[int, int], where: str) -> None:
    """Refuse a mask of the wrong size or one that masks every pixel (one line naming ``where``)."""
    if mask.shape != shape:
        raise ValueError(f"{where} is {mask.shape[1]}x{mask.shape[0]} px, the camera's images "
                         f"are {shape[1]}x{shape[0]} px")
    if not mask.any():
        raise ValueError(f"{where} masks every pixel (no non-zero pixel)")


def mask_file(path: Path, shape: tuple[int, int], where: str, *, sense: str = "keep"
              ) -> NDArray[np.bool_]:
    """A mask image file as the pixels to use, checked against the camera's size.

    ``sense`` says what the file's non-zero pixels are: ``keep`` (the pixels to use) or
    ``exclude`` (those left out, OpenPIV's and PIVlab's sense); the result is True where
    the pixels are used either way.
    """
    choice(f"{where}: mask sense", sense, MASK_SENSES)
    if not path.is_file():
        raise ValueError(f"{where}: file not found")
    mask = read_mask(path)
    if sense == "exclude":
        mask = ~mask
    check_mask(mask, shape, f"{where} ({sense})")
    return mask


def suspect_mask(mask: NDArray[np.bool_], where: str, sense: str) -> tuple[str, ...]:
    """One line when a mask keeps, or leaves out, almost every pixel: it may be inverted.

    Parameters
    ----------
    mask : ndarray of bool
        The pixels used (True), as read in ``sense``.
    where : str
        The file, as named in the warning.
    sense : {"keep", "exclude"}
        The sense it was read in.

    Returns
    -------
    tuple of str
        Empty, or one warning naming the share kept and the other sense.
    """
    kept_pct = 100.0 * float(np.count_nonzero(mask)) / mask.size
    if SUSPECT_MASK_PCT <= kept_pct <= 100.0 - NEGLIGIBLE_EXCLUDED_PCT:
        return ()
    other = "keep" if sense == "exclude" else "exclude"
    what = "almost no pixel" if kept_pct < SUSPECT_MASK_PCT else (
        "every pixel" if kept_pct == 100.0 else "almost every pixel")
    return (f"{where}: read as {sense} (non-zero: "
            f"{'pixels to correlate' if sense == 'keep' else 'pixels left out'}), it keeps "
            f"{what} ({kept_pct:.1f} %): if the file marks the other pixels, it is inverted "
            f"(mask sense {other})",)
