"""Defaults that follow the pixel size, and the warnings when a setting does not.

The reference setup (a 2048 px camera at 1600 mm, about 0.052 mm/px on the
pattern) fixes sizes that are really sizes *in pixels*: random dots of
0.2 mm are 3.9 px, the FS-SS PIV windows of 36 x 50 px span 1.9 x 2.6 mm. A
scene rendered at another resolution keeps its field of view, so a default
kept in millimetres would shrink in pixels (0.2 mm dots are 0.97 px at
512 px, too small for any PIV) and one kept in pixels would grow on the
surface (a 36 px window spans 7.4 mm at 512 px, a third of a 20 mm wave). So:

- a pattern whose dot size (or checkerboard period) the scene does not set
  gets the reference size *in pixels* of its camera (:func:`default_dot_mm`);
- a calibration target whose dots would be too small to detect gets larger
  dots (:func:`target_layout`);
- the PIV windows a method chooses by itself keep their footprint on the
  pattern, and are kept small against the wavelength (:func:`window_px`);
- a setting given explicitly is used as given, with a one-line warning when
  it is out of what works (:func:`dot_warning`, :func:`window_warning`).

Every change is recorded (the run's ``manifest.json`` ``scaling``; a
reconstruction's ``result.json`` settings and warnings).

>>> round(default_dot_mm(REFERENCE_MM_PER_PX), 6)
0.2
>>> round(default_dot_mm(4 * REFERENCE_MM_PER_PX), 6)
0.8
>>> window_px(36, 0.2)  # 36 reference px = 1.87 mm, at 0.2 mm/px
9
"""

from __future__ import annotations

import math

from fslab.sections import CameraSetup

__all__ = [
    "MIN_DEFAULT_WINDOW_PX",
    "MIN_DOT_PX",
    "MIN_TARGET_DOT_PX",
    "REFERENCE_DOT_MM",
    "REFERENCE_MM_PER_PX",
    "default_dot_mm",
    "dot_warning",
    "target_layout",
    "target_warning",
    "window_px",
    "window_warning",
]

#: Pixel footprint of the reference camera (the default ``[cameras]``) on the pattern.
REFERENCE_MM_PER_PX = CameraSetup().mm_per_px
#: The reference setup's random dots (0.2 mm, about 3.9 px at the reference camera).
REFERENCE_DOT_MM = 0.2
#: Dots smaller than this (px) are undersampled: PIV peaks lock to whole pixels.
MIN_DOT_PX = 2.5
#: Calibration-target dots smaller than this (px) are not found reliably.
MIN_TARGET_DOT_PX = 4.0
#: Smallest PIV window a default may choose (px); any window, a default or not, is at
#: least :data:`fslab.pivsettings.MIN_WINDOW_PX`.
MIN_DEFAULT_WINDOW_PX = 8
#: A PIV window longer than this fraction of the wavelength attenuates the wave
#: by more than about 1 % (measured on the reference wave at 256 and 512 px).
MAX_WINDOW_PER_WAVELENGTH = 0.2
#: The default window along a wave, as a fraction of the wavelength (the
#: reference: 36 px = 1.87 mm on a 20 mm wave).
WINDOW_PER_WAVELENGTH = 0.093


def default_dot_mm(mm_per_px: float, reference_mm: float = REFERENCE_DOT_MM) -> float:
    """A pattern size that has the reference size *in pixels* at ``mm_per_px``.

    Parameters
    ----------
    mm_per_px : float
        The camera's pixel footprint on the pattern.
    reference_mm : float
        The size at the reference camera (dots 0.2 mm; a checkerboard's period).
    """
    return _round(reference_mm * mm_per_px / REFERENCE_MM_PER_PX)


def _round(value: float) -> float:
    """To 6 significant digits: a size a person would write (0.8, not 0.8000000000000002)."""
    return float(f"{value:.6g}")


def target_layout(dot_mm: float, pitch_mm: float, rows: int, cols: int,
                  size_mm: tuple[float, float], mm_per_px: float
                  ) -> tuple[float, float, int, int] | None:
    """A calibration target whose dots the camera can resolve, or ``None`` if it already can.

    Dots smaller than :data:`MIN_TARGET_DOT_PX` are enlarged to it; the pitch
    grows with them (2.5 dot diameters: the origin marker dot is twice as
    large and must not touch its neighbours) and the grid keeps as many rows
    and columns as still fit the target.

    Returns
    -------
    (dot_diameter_mm, pitch_mm, rows, cols) or None
    """
    if dot_mm / mm_per_px >= MIN_TARGET_DOT_PX:
        return None
    dot = _round(MIN_TARGET_DOT_PX * mm_per_px)
    pitch = max(pitch_mm, _round(2.5 * dot))

    def fit(n: int, size: float) -> int:
        while n > 3 and (n - 1) * pitch + 2 * dot > size:
            n -= 2
        return n

    return dot, pitch, fit(rows, size_mm[1]), fit(cols, size_mm[0])


def window_px(reference_px: int, mm_per_px: float, *, wavelength_mm: float | None = None
              ) -> int:
    """A default PIV window side: the reference window's footprint at this pixel size.

    ``reference_px`` pixels of the reference camera, in mm, then in pixels at
    ``mm_per_px``; a side along a wave of ``wavelength_mm`` is also at most
    :data:`WINDOW_PER_WAVELENGTH` wavelengths; never below :data:`MIN_DEFAULT_WINDOW_PX`.
    """
    size_mm = reference_px * REFERENCE_MM_PER_PX
    if wavelength_mm is not None:
        size_mm = min(size_mm, WINDOW_PER_WAVELENGTH * wavelength_mm)
    return max(MIN_DEFAULT_WINDOW_PX, round(size_mm / mm_per_px))


def dot_warning(dot_mm: float, mm_per_px: float, where: str = "pattern.dot_diameter_mm"
                ) -> str | None:
    """One line when dots of ``dot_mm`` are below :data:`MIN_DOT_PX` at this pixel size."""
    px = dot_mm / mm_per_px
    if px >= MIN_DOT_PX:
        return None
    return (f"{where}={dot_mm:g} mm is {px:.2g} px at {mm_per_px:.3g} mm/px, under "
            f"{MIN_DOT_PX:g} px: PIV on undersampled dots is biased toward whole pixels; use "
            f"dots of {MIN_DOT_PX * mm_per_px:.2g} mm or more, or a higher resolution")


def target_warning(dot_mm: float, mm_per_px: float) -> str | None:
    """One line when calibration-target dots are below :data:`MIN_TARGET_DOT_PX`."""
    px = dot_mm / mm_per_px
    if px >= MIN_TARGET_DOT_PX:
        return None
    return (f"calibration.dot_diameter_mm={dot_mm:g} mm is {px:.2g} px at {mm_per_px:.3g} "
            f"mm/px, under {MIN_TARGET_DOT_PX:g} px: the target's dots may not be found; use "
            f"dots of {MIN_TARGET_DOT_PX * mm_per_px:.2g} mm or more (pitch_mm above twice "
            "that), or a higher resolution")


def window_warning(window: int, mm_per_px: float, wavelength_mm: float | None,
                   what: str = "PIV window") -> str | None:
    """One line when a window longer than a fifth of the wavelength attenuates the wave."""
    if wavelength_mm is None or not math.isfinite(wavelength_mm) or wavelength_mm <= 0:
        return None
    frac = window * mm_per_px / wavelength_mm
    if frac <= MAX_WINDOW_PER_WAVELENGTH:
        return None
    fit = math.floor(MAX_WINDOW_PER_WAVELENGTH * wavelength_mm / mm_per_px)
    advice = (f"use windows of {fit} px or less along the wave"
              if fit >= MIN_DEFAULT_WINDOW_PX else
              f"the wave is only {wavelength_mm / mm_per_px:.0f} px long: render at a higher "
              "resolution")
    return (f"{what} of {window} px spans {window * mm_per_px:.3g} mm, {frac:.2f} of the "
            f"{wavelength_mm:g} mm wavelength (more than {MAX_WINDOW_PER_WAVELENGTH:g}): the "
            f"wave's amplitude is attenuated; {advice}")
