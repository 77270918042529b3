"""A checkerboard backdrop, rasterised as the exact box filter of its square wave."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from fslab.render.patterns.raster import FloatArray, _to_config, raster_shape
from fslab.validate import field, real, real_pair, store

__all__ = ["Checkerboard"]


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
