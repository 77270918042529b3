"""Backdrop textures for the backlit pattern plane z = 0.

Pure numpy/scipy; no Mitsuba. Four patterns, each a frozen, validated
dataclass with a ``kind`` and a ``size_mm`` (full extent, centred on the
origin):

- :class:`RandomDots` -- the thesis pattern: transparent dots on black;
- :class:`Checkerboard` -- squares of side ``period_mm / 2``;
- :class:`CalibrationTarget` -- the thesis calibration target: black dots on a
  light background, with an origin/axis marker;
- :class:`CheckerboardTarget` -- a checkerboard calibration target on a light margin.

Coordinates are in mm with the origin at the pattern centre, x to the right,
y up (z up, toward the cameras).

Array convention
----------------
``rasterize(texel_mm)`` returns a float32 array of shape ``(ny, nx)`` with

- ``nx = round(size_x / texel_mm)``, ``ny = round(size_y / texel_mm)``
  (Python's ``round``; at least 1). The *effective* texel is
  ``size_x / nx`` by ``size_y / ny``, so the array spans ``size_mm`` exactly
  (it can differ from ``texel_mm`` by up to half a texel over the whole
  extent, and the two axes can differ slightly);
- element ``[i, j]`` is the texel whose centre lies at
  ``x = -size_x/2 + (j + 0.5) * size_x/nx``,
  ``y = -size_y/2 + (i + 0.5) * size_y/ny``:
  columns increase with +x, and **row 0 is the lowest y** (the array is a map
  of the plane seen from above with the origin at the bottom left; display it
  with ``origin="lower"``). :func:`texel_centers_mm` gives these coordinates.
- the value of a texel is the **area fraction** of the texel that transmits
  light (1 = light, 0 = black): the pattern box-filtered over the texel.

Accuracy: the coverage is computed analytically, not by supersampling. A
disc's coverage of a texel is the exact area of the disc-rectangle
intersection (closed form, inclusion-exclusion over the texel corners), and
the checkerboard's is the exact integral of its separable square wave. The
only errors are float64 round-off (< 1e-9 of a texel) and the final rounding
to float32 (< 6e-8), far below the 1/32 that a 4x4 supersampling would give.
Dots never overlap, so coverages of dots that share a texel add exactly.
Dots extending past the pattern edge are clipped exactly.

Speed: dots are stamped as per-dot patches, vectorised over dots, in row
bands, so the working memory is bounded (a few tens of MB besides the output
array). The thesis pattern (120 x 120 mm, 0.2 mm dots, 40 %) at a texel of
0.013 mm (9231 x 9231 texels, 183 346 dots) takes about 1.5 s to place the
dots and 4 s to rasterise on one core, with a peak memory under 0.5 GB.
"""

from __future__ import annotations

from fslab.render.patterns.backlight import backlit
from fslab.render.patterns.calibration import CalibrationTarget
from fslab.render.patterns.checkerboard import Checkerboard, CheckerboardTarget
from fslab.render.patterns.random_dots import RSA_JAMMING_COVERAGE, RandomDots
from fslab.render.patterns.raster import MAX_TEXELS, raster_shape, texel_centers_mm
from fslab.render.patterns.registry import PATTERN_KINDS, Pattern, pattern_from_config

__all__ = [
    "MAX_TEXELS",
    "PATTERN_KINDS",
    "RSA_JAMMING_COVERAGE",
    "CalibrationTarget",
    "Checkerboard",
    "CheckerboardTarget",
    "Pattern",
    "RandomDots",
    "backlit",
    "pattern_from_config",
    "raster_shape",
    "texel_centers_mm",
]
