"""The displacement record every engine returns: a field on a grid of pixel positions.

Engines (:mod:`fslab.reconstruct.piv`, :mod:`fslab.reconstruct.fcd`) subclass
:class:`DisplacementField` with what is theirs (PIV's peak ratios and passes, FCD's
modulation and carriers); what reads a field (the reconstructions, the scoring) needs
only these. Conventions: pixel centres at integer coordinates, ``u`` along columns (x)
and ``v`` along rows (y), the displacement ``d = p - q`` of the pair placed at its
midpoint ``(p + q) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["ENGINES", "DisplacementField", "Engine"]

#: The displacement engines the methods can run.
Engine = Literal["piv", "fcd"]
ENGINES: tuple[str, ...] = ("piv", "fcd")


@dataclass(frozen=True, kw_only=True)
class DisplacementField:
    """A displacement field on a grid (all arrays read-only).

    Attributes
    ----------
    x_px : (nx,) float64
        Column coordinate of the grid's points (px; (0, 0) the centre of the top-left
        pixel).
    y_px : (ny,) float64
        Row coordinate of the grid's points (px).
    u_px, v_px : (ny, nx) float64
        Displacement along x (columns) and y (rows), px, positive toward larger index;
        NaN where the engine returns none.
    valid : (ny, nx) bool
        A measured displacement the engine's checks passed.
    """

    x_px: FloatArray
    y_px: FloatArray
    u_px: FloatArray
    v_px: FloatArray
    valid: BoolArray

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, np.ndarray):
                val.flags.writeable = False

    @property
    def support_px(self) -> tuple[int, int]:
        """The image region ``(height, width)`` one displacement depends on (px): a PIV
        window, FCD's band-pass kernel."""
        raise NotImplementedError(f"{type(self).__name__} does not say its support")

    def quality_fields(self) -> dict[str, npt.NDArray[np.generic]]:
        """The engine's own per-point quality arrays, by name (for the vector file)."""
        return {}

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(ny, nx)``."""
        return (self.y_px.size, self.x_px.size)

    @property
    def grid_px(self) -> tuple[FloatArray, FloatArray]:
        """2-D ``(x, y)`` coordinates of every point, each ``(ny, nx)``."""
        xg, yg = np.meshgrid(self.x_px, self.y_px)
        return xg, yg
