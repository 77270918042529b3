"""The thesis calibration target: a grid of black dots with an origin/axis marker."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from fslab.render.patterns.raster import FloatArray, _disc_coverage, _to_config, raster_shape
from fslab.sections import TARGET_MARKERS, TargetMarkers
from fslab.validate import choice, field, integer, real, real_pair, store

__all__ = ["CalibrationTarget"]


@dataclass(frozen=True)
class CalibrationTarget:
    """Calibration target: black dots on a light background (background 1, dots 0).

    A ``rows x cols`` grid of dots at ``pitch_mm`` centred on the origin, the
    centre dot at (0, 0). With ``markers="origin_and_axis"`` (the default) two
    dots fix the origin and the axes, so that the grid can be indexed without
    clicking:

    - the **origin** dot (0, 0) has diameter ``2 * dot_diameter_mm``;
    - the **+x** dot (``pitch_mm``, 0), one step along +x, has diameter
      ``1.5 * dot_diameter_mm``;
    - all other dots have ``dot_diameter_mm``.

    +y then follows from right-handedness with z up (toward the cameras):
    seen from above, +y is +x turned 90 degrees counter-clockwise. With
    ``markers="centre_dot"`` only the origin dot is enlarged; with ``"none"``
    all dots are alike (a plain grid, as many commercial targets).

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y), centred on the origin (mm); the grid
        with its dots must fit inside.
    rows, cols : int
        Number of dot rows (along y) and columns (along x): odd, >= 3.
    dot_diameter_mm : float
        Diameter of the ordinary dots (mm).
    pitch_mm : float
        Centre distance between neighbouring dots (mm); more than
        ``2 * dot_diameter_mm`` with the marker (the origin dot is doubled),
        more than ``dot_diameter_mm`` without.
    markers : {"origin_and_axis", "centre_dot", "none"}
        Which dots are enlarged, as described above.
    """

    kind: ClassVar[str] = "calibration_target"
    #: Diameter of the origin dot relative to ``dot_diameter_mm``.
    origin_marker_scale: ClassVar[float] = 2.0
    #: Diameter of the +x dot relative to ``dot_diameter_mm``.
    axis_marker_scale: ClassVar[float] = 1.5

    size_mm: tuple[float, float] = (120.0, 120.0)
    rows: int = 23
    cols: int = 23
    dot_diameter_mm: float = 1.0
    pitch_mm: float = 5.0
    markers: TargetMarkers = "origin_and_axis"

    def __post_init__(self) -> None:
        c = type(self).__name__
        store(self, "size_mm", real_pair(field(self, "size_mm"), self.size_mm, unit="mm", gt=0.0,
                                         names="(size_x, size_y)"))
        for name in ("rows", "cols"):
            value = getattr(self, name)
            n = integer(field(self, name), value)
            if n < 3 or n % 2 == 0:
                raise ValueError(
                    f"{field(self, name)}={value!r} is out of range: must be odd and >= 3 "
                    f"({name[:-1]} count)"
                )
            store(self, name, n)
        d = real(field(self, "dot_diameter_mm"), self.dot_diameter_mm, unit="mm", gt=0.0)
        choice(field(self, "markers"), self.markers, TARGET_MARKERS)
        factor = self.origin_marker_scale if self.markers != "none" else 1.0
        p = real(field(self, "pitch_mm"), self.pitch_mm, unit="mm")
        if not p > factor * d:
            raise ValueError(
                f"{field(self, 'pitch_mm')}={self.pitch_mm!r} is out of range: must be > "
                f"{factor:g} x dot_diameter_mm = {factor * d:g} mm (dots must not overlap"
                + ("; the origin marker dot has twice the diameter)"
                   if self.markers != "none" else ")")
            )
        store(self, "dot_diameter_mm", d)
        store(self, "pitch_mm", p)
        pts = self.grid_points_mm()
        rad = self.dot_diameters_mm() / 2
        need_x = 2 * float(np.max(np.abs(pts[:, 0]) + rad))
        need_y = 2 * float(np.max(np.abs(pts[:, 1]) + rad))
        if need_x > self.size_mm[0] or need_y > self.size_mm[1]:
            raise ValueError(
                f"{c}.size_mm={self.size_mm} is too small: the {self.rows} x {self.cols} grid "
                f"(pitch {p:g} mm, dots {d:g} mm) spans {need_x:g} x {need_y:g} mm and does not "
                f"fit; allowed size_mm >= ({need_x:g}, {need_y:g}) (mm), or fewer rows/cols"
            )

    def grid_points_mm(self) -> FloatArray:
        """Object coordinates of the dot centres on the plane z = 0.

        Returns
        -------
        ndarray, shape (rows * cols, 2)
            (x, y) in mm, row-major: point ``k = i * cols + j`` has
            ``y = (i - (rows - 1)/2) * pitch`` (rows in increasing y) and
            ``x = (j - (cols - 1)/2) * pitch`` (increasing x within a row).
            The origin dot is ``k = (rows // 2) * cols + cols // 2``; the +x
            marker dot is the next one.
        """
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_mm
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.pitch_mm
        yy, xx = np.meshgrid(y, x, indexing="ij")
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def dot_diameters_mm(self) -> FloatArray:
        """Diameter of each dot, in the order of :meth:`grid_points_mm`.

        Returns
        -------
        ndarray, shape (rows * cols,)
            Diameters (mm): ``dot_diameter_mm`` except the marker dots.
        """
        dia = np.full(self.rows * self.cols, self.dot_diameter_mm)
        origin = (self.rows // 2) * self.cols + self.cols // 2
        if self.markers != "none":
            dia[origin] *= self.origin_marker_scale
        if self.markers == "origin_and_axis":
            dia[origin + 1] *= self.axis_marker_scale
        return dia

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the light background (dots are 0).

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see :mod:`fslab.render.patterns`.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Light area fraction of each texel (1 minus the dot coverage), in [0, 1].
        """
        shape = raster_shape(self.size_mm, texel_mm)
        dots = _disc_coverage(
            self.grid_points_mm(), self.dot_diameters_mm() / 2, self.size_mm, shape
        )
        np.subtract(np.float32(1.0), dots, out=dots)
        return dots

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self.kind, self)
