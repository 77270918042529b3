"""Checkerboards: a backdrop and a calibration target, rasterised as exact box filters of
their square waves."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from fslab.render.patterns.raster import FloatArray, _to_config, raster_shape
from fslab.validate import field, integer, real, real_pair, store

__all__ = ["Checkerboard", "CheckerboardTarget"]


def _square_wave_mean(edges: FloatArray, half_mm: float) -> FloatArray:
    """Mean over each interval ``[edges[k], edges[k+1]]`` of the square wave
    ``+1`` on ``[0, h)``, ``-1`` on ``[h, 2h)`` (period ``2h``)."""
    h = half_mm
    tri = h - np.abs(np.mod(edges, 2 * h) - h)  # antiderivative of the square wave
    return np.diff(tri) / np.diff(edges)


@dataclass(frozen=True)
class Checkerboard:
    """Checkerboard of squares of side ``period_mm / 2``, alternately 1 and 0.

    Four squares meet at the origin; the square in the quadrant x > 0, y > 0
    is light (1), so light squares are those with
    ``floor(2x / period) + floor(2y / period)`` even.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent (size_x, size_y), centred on the origin (mm).
    period_mm : float
        Period of the pattern along x and y (two squares), > 0 (mm).
    """

    kind: ClassVar[str] = "checkerboard"

    size_mm: tuple[float, float] = (120.0, 120.0)
    period_mm: float = 1.0

    def __post_init__(self) -> None:
        store(self, "size_mm", real_pair(field(self, "size_mm"), self.size_mm, unit="mm", gt=0.0,
                                         names="(size_x, size_y)"))
        store(self, "period_mm", real(field(self, "period_mm"), self.period_mm, unit="mm", gt=0.0))

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the light squares.

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see :mod:`fslab.render.patterns`.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Light area fraction of each texel, in [0, 1].
        """
        ny, nx = raster_shape(self.size_mm, texel_mm)
        sx, sy = self.size_mm
        h = self.period_mm / 2
        ex = -sx / 2 + np.arange(nx + 1, dtype=np.float64) * (sx / nx)
        ey = -sy / 2 + np.arange(ny + 1, dtype=np.float64) * (sy / ny)
        wx = _square_wave_mean(ex, h).astype(np.float32)
        wy = _square_wave_mean(ey, h).astype(np.float32)
        # light = (1 + s(x) s(y)) / 2, and the box filter of s(x) s(y) is separable
        out = np.multiply.outer(wy, wx)
        out += 1.0
        out *= 0.5
        np.clip(out, 0.0, 1.0, out=out)
        return out

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, the inverse of :func:`pattern_from_config`."""
        return _to_config(self.kind, self)


@dataclass(frozen=True)
class CheckerboardTarget:
    """A checkerboard calibration target: ``(cols + 1) x (rows + 1)`` squares on a light margin.

    The board is centred on the origin; its inner corners (where four squares
    meet) are at ``((i - (cols - 1)/2) pitch, (j - (rows - 1)/2) pitch)``, so
    with odd counts the centre corner is the origin. The corner square at the
    board's lowest x and y is dark (0); light squares and the margin are 1.

    Parameters
    ----------
    size_mm : (float, float)
        Full extent of the target (x, y), centred on the origin (mm); the board
        and a margin of one square must fit inside.
    rows, cols : int
        Inner corners along y and x, >= 3.
    pitch_mm : float
        Side of a square (mm), > 0.
    """

    kind: ClassVar[str] = "checkerboard_target"

    size_mm: tuple[float, float] = (120.0, 120.0)
    rows: int = 11
    cols: int = 11
    pitch_mm: float = 5.0

    def __post_init__(self) -> None:
        store(self, "size_mm", real_pair(field(self, "size_mm"), self.size_mm, unit="mm", gt=0.0,
                                         names="(size_x, size_y)"))
        for name in ("rows", "cols"):
            store(self, name, integer(field(self, name), getattr(self, name), ge=3, le=1001))
        store(self, "pitch_mm", real(field(self, "pitch_mm"), self.pitch_mm, unit="mm", gt=0.0))
        need = ((self.cols + 3) * self.pitch_mm, (self.rows + 3) * self.pitch_mm)
        if need[0] > self.size_mm[0] or need[1] > self.size_mm[1]:
            raise ValueError(
                f"{type(self).__name__}.size_mm={self.size_mm} is too small: the board of "
                f"{self.cols} x {self.rows} inner corners at {self.pitch_mm:g} mm with a margin "
                f"of one square needs ({need[0]:g}, {need[1]:g}) mm; fewer rows/cols or a "
                "smaller pitch_mm")

    def corners_mm(self) -> FloatArray:
        """(x, y) of the inner corners (mm), row-major: j (along y) outer, i (along x) inner."""
        x = (np.arange(self.cols) - (self.cols - 1) / 2) * self.pitch_mm
        y = (np.arange(self.rows) - (self.rows - 1) / 2) * self.pitch_mm
        yy, xx = np.meshgrid(y, x, indexing="ij")
        return np.stack([xx.ravel(), yy.ravel()], axis=1)

    def rasterize(self, texel_mm: float) -> NDArray[np.float32]:
        """Exact texel coverage of the light area (the margin and the light squares).

        Parameters
        ----------
        texel_mm : float
            Requested texel size (mm); see :mod:`fslab.render.patterns`.

        Returns
        -------
        ndarray, shape (ny, nx), float32
            Light area fraction of each texel, in [0, 1].
        """
        ny, nx = raster_shape(self.size_mm, texel_mm)
        sx, sy = self.size_mm
        p = self.pitch_mm

        def axis(edges: FloatArray, squares: int) -> tuple[FloatArray, FloatArray]:
            # over each texel: the fraction on the board, and the mean of the square wave
            # (+1 on the first square) times the board's indicator
            lo = -0.5 * squares * p
            inside = np.clip(edges, lo, -lo)
            width = np.diff(edges)
            tri = p - np.abs(np.mod(inside - lo, 2 * p) - p)  # antiderivative on the board
            return np.diff(inside) / width, np.diff(tri) / width

        bx, wx = axis(-sx / 2 + np.arange(nx + 1, dtype=np.float64) * (sx / nx), self.cols + 1)
        by, wy = axis(-sy / 2 + np.arange(ny + 1, dtype=np.float64) * (sy / ny), self.rows + 1)
        # dark where both square waves have one sign: (board + s(x) s(y)) / 2, separable
        dark = 0.5 * (np.multiply.outer(by, bx) + np.multiply.outer(wy, wx))
        return np.clip(1.0 - dark, 0.0, 1.0).astype(np.float32)

    def to_config(self) -> dict[str, Any]:
        """``{"kind": ..., **fields}``, for manifests."""
        return _to_config(self.kind, self)
