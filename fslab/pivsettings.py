"""The PIV's settings every path reads: one definition for each.

The command line (``fslab reconstruct``), a setup file's ``[piv]``
(:mod:`fslab.labsetup`), the methods' settings (``FSSSRunSettings``,
``StereoRunSettings``, their shared ``RunSettingsBase``), the PIV engine's
``PIVSettings`` and the suites all take a setting's default, bounds and unit from
the :class:`fslab.spec.Setting` here, so that none is written twice.

A window is ``(height, width)`` in px on every path inside fslab: rows, then
columns, as NumPy indexes an image. The command line writes it ``WIDTHxHEIGHT``
(``--window 36x50``: 36 px wide, 50 px high), the way image sizes are spoken of;
:func:`parse_wxh` and :func:`wxh` convert at that edge only.

>>> parse_wxh("--window", "36x50")
(50, 36)
>>> wxh((50, 36))
'36x50'
>>> WINDOW.check("fsss.window_px", (3, 32))
Traceback (most recent call last):
...
ValueError: fsss.window_px=(3, 32) is out of range: must be >= 4 px each (height, width)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fslab.spec import Setting

__all__ = [
    "ENGINE_WINDOW_PX",
    "MAX_PIV_PASSES",
    "MAX_REFINE",
    "MEDIAN_RADIUS",
    "MEDIAN_THRESHOLD",
    "MIN_PEAK_RATIO",
    "MIN_WINDOW_PX",
    "N_PASSES",
    "OVERLAP",
    "REFINE",
    "REPLACE_OUTLIERS",
    "THESIS_WINDOW_PX",
    "WINDOW",
    "PIVValidation",
    "parse_wxh",
    "window",
    "window_sequence",
    "wxh",
]

#: Smallest window side (px) on every path: a 3-point sub-pixel peak fit needs a
#: correlation plane with a neighbour on each side of the peak and room for a shift
#: (a quarter of the window, Keane & Adrian 1990): 4 px is the least that has both.
#: The methods' default windows are larger (:func:`fslab.resolution.window_px` never
#: picks one under :data:`fslab.resolution.MIN_DEFAULT_WINDOW_PX`).
MIN_WINDOW_PX = 4
#: Most coarse-to-fine passes a schedule may have.
MAX_PIV_PASSES = 8
#: Most refinement passes at the final window.
MAX_REFINE = 20

#: The thesis's final windows (height, width) in px at its camera (2048 px, 0.039 mm/px),
#: from which a method's default window follows at a run's pixel size
#: (:func:`fslab.reconstruct.advice.default_window`): FS-SS 36 px along a cosine wave and
#: 50 px across it, Stereo-PIV-SS 36 px square (ch. 5). Given as (along, across) the wave.
THESIS_WINDOW_PX: dict[str, tuple[int, int]] = {"fsss": (36, 50), "stereo": (36, 36)}
#: The PIV engine's own final window when called without a method (``PIVSettings()``):
#: no scene to scale a thesis window from.
ENGINE_WINDOW_PX: tuple[int, int] = (32, 32)

WINDOW: Setting[tuple[int, int] | None] = Setting(
    "window_px", None, "final PIV window", "pair", unit="px", ge=MIN_WINDOW_PX,
    optional=True)
OVERLAP: Setting[float] = Setting("overlap", 0.5, "PIV window overlap", "real", ge=0, lt=1)
N_PASSES: Setting[int] = Setting("n_passes", 3, "coarse-to-fine PIV passes", "integer", ge=1,
                                 le=MAX_PIV_PASSES)
REFINE: Setting[int | None] = Setting(
    "max_refine", None, "PIV refinement passes at the final window", "integer", ge=0,
    le=MAX_REFINE, optional=True)
MEDIAN_THRESHOLD: Setting[float] = Setting(
    "median_threshold", 2.0, "threshold of the normalized median test (Westerweel & "
    "Scarano 2005: 2; inf turns it off)", "real", gt=0, infinite=True)
MEDIAN_RADIUS: Setting[int] = Setting(
    "median_radius", 1, "neighbourhood half-size of the median test (1: 3 x 3 vectors)",
    "integer", ge=1, le=3)
MIN_PEAK_RATIO: Setting[float | None] = Setting(
    "min_peak_ratio", None, "vectors whose correlation peak ratio is below it are outliers",
    "real", ge=1, optional=True, infinite=True)
REPLACE_OUTLIERS: Setting[bool] = Setting(
    "replace_outliers", True, "replace outliers by their neighbours' median", "boolean")


def parse_wxh(where: str, text: str) -> tuple[int, int]:
    """A window written ``WIDTHxHEIGHT`` (``"36x50"``) or one side (``"32"``, square) as
    ``(height, width)`` px, checked (:data:`WINDOW`); one-line :class:`ValueError` naming
    ``where`` otherwise."""
    split = _split_wxh(text)
    if split is None:
        raise ValueError(f"{where} {text!r}: expected WIDTHxHEIGHT in px, e.g. 36x50")
    if min(split) < MIN_WINDOW_PX:  # named as written, not as the pair it becomes
        raise ValueError(f"{where} {text!r} is out of range: each side must be >= "
                         f"{MIN_WINDOW_PX} px (WIDTHxHEIGHT)")
    return window(where, split)


def window(where: str, value: object) -> tuple[int, int]:
    """A window ``(height, width)`` px, each side >= :data:`MIN_WINDOW_PX` (not None)."""
    from fslab import validate as v  # NumPy: only once a value is checked

    return v.whole_pair(where, value, ge=MIN_WINDOW_PX)


def _split_wxh(text: str) -> tuple[int, int] | None:
    """``"WxH"`` or ``"S"`` as ``(height, width)``, unchecked; None if it is neither."""
    parts = text.lower().split("x")
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        return None
    return int(parts[1]), int(parts[0])


def wxh(window: Sequence[int]) -> str:
    """A window ``(height, width)`` as the command line writes it, ``WIDTHxHEIGHT``."""
    return f"{window[1]}x{window[0]}"


def window_sequence(where: str, value: object, *, ge: int = MIN_WINDOW_PX
                    ) -> tuple[tuple[int, int], ...]:
    """PIV windows, one per coarse-to-fine pass, as ``(height, width)`` pairs in px.

    Each item is a square window's side (``64``), ``"WIDTHxHEIGHT"`` (``"64x48"``, the
    command line's form) or a ``[height, width]`` pair (what a run's manifest stores).
    Every side is ``>= ge`` and no larger than the same side of the pass before.

    >>> window_sequence("piv.windows_px", [64, "32x24", [16, 16]])
    ((64, 64), (24, 32), (16, 16))
    >>> window_sequence("piv.windows_px", [16, 32])
    Traceback (most recent call last):
    ...
    ValueError: piv.windows_px=[16, 32] is out of range: each window must be no larger ...
    """
    import numpy as np  # only once a value is checked: this module serves the parser

    from fslab import validate as v

    rule = ("a list of 1 to 8 windows, each a side in px (64), 'WIDTHxHEIGHT' ('64x48') or "
            "[height, width]")
    if (isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray)
            or not 1 <= len(value) <= MAX_PIV_PASSES):
        raise ValueError(f"{where}={value!r} is invalid: must be {rule}")
    out: list[tuple[int, int]] = []
    for k, item in enumerate(value, start=1):
        pair: object = item
        if isinstance(item, str):
            pair = _split_wxh(item)
            if pair is None:
                raise ValueError(f"{where}={value!r} is invalid: item {k} {item!r} must be "
                                 f"{rule.split(', each ', 1)[1]}")
        elif not isinstance(item, Sequence | np.ndarray):
            pair = (item, item)
        try:
            h, w = v.whole_pair(where, pair, ge=ge)
        except ValueError as exc:
            kind = "invalid" if "is invalid" in str(exc) else "out of range"
            raise ValueError(f"{where}={value!r} is {kind}: item {k} {item!r} must be whole "
                             f"numbers >= {ge} px") from None
        if out and (h > out[-1][0] or w > out[-1][1]):
            raise ValueError(f"{where}={value!r} is out of range: each window must be no "
                             f"larger than the one before (coarse to fine); item {k} is "
                             f"{w}x{h} after {out[-1][1]}x{out[-1][0]} (WIDTHxHEIGHT px)")
        out.append((h, w))
    return tuple(out)


@dataclass(frozen=True)
class PIVValidation:
    """The ``[piv]`` section of a setup file: the PIV's windows and how its vectors are
    validated.

    Parameters
    ----------
    windows_px : tuple of (int, int) or None
        The window ``(height, width)`` of every coarse-to-fine pass, first to last (e.g.
        OpenPIV's default 64, 32, 16 px; :func:`window_sequence` reads it); the last is
        the final window, after which the refinement passes run at it. ``None``: the
        method's own window and schedule.
    max_refine : int or None
        Refinement passes at the final window after the coarse-to-fine ones, each
        deforming the images by the last pass's field, stopped early when the field
        changes by less than 0.01 px RMS (0..20). ``None``: none after a given
        ``windows_px`` (exactly its passes, as OpenPIV's ``windef`` runs them), else the
        method's default (4).
    median_threshold : float
        Threshold of the normalized median test (> 0; Westerweel & Scarano
        2005: 2).
    median_radius : int
        Its neighbourhood half-size, 1..3 (1: 3 x 3 vectors).
    min_peak_ratio : float or None
        Vectors whose correlation peak ratio (primary over secondary) is below
        this (>= 1) are outliers too; ``None``: no peak-ratio test.
    replace_outliers : bool
        Put the neighbours' median in place of an outlier (True), or leave it
        out (NaN).
    """

    median_threshold: float = MEDIAN_THRESHOLD.default
    median_radius: int = MEDIAN_RADIUS.default
    min_peak_ratio: float | None = MIN_PEAK_RATIO.default
    replace_outliers: bool = REPLACE_OUTLIERS.default
    windows_px: tuple[tuple[int, int], ...] | None = None
    max_refine: int | None = REFINE.default

    def __post_init__(self) -> None:
        from fslab import validate as v

        if self.windows_px is not None:
            v.store(self, "windows_px", window_sequence("piv.windows_px", self.windows_px))
        v.normalise(self, ((s.name, s.check) for s in (
            REFINE, MEDIAN_THRESHOLD, MEDIAN_RADIUS, MIN_PEAK_RATIO, REPLACE_OUTLIERS)), "piv")
