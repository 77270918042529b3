"""An interface inclined against the pattern: :class:`Tilted`, any surface plus a plane.

A plate whose faces are not parallel, or a liquid over a tank bottom that is not
level, is the designed surface with a plane added about the footprint's centre,
``h(x, y) = base(x, y) + sx x + sy y``. Scenes build it from ``[imperfections]
interface_tilt_deg``; it is not a scene-file kind of its own (the designed surface
is), so the manifest records the designed surface and the tilt beside it.

>>> from fslab.render.surfaces.waves import Flat
>>> t = Tilted(Flat(5.0), slope_x=0.01, slope_y=0.0)
>>> float(t.height_mm(10.0, 3.0))
5.1
>>> t.height_range_mm((100.0, 100.0))
(4.5, 5.5)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

from numpy.typing import ArrayLike

from fslab.render.surfaces.base import FloatArray, Surface, _asfloat, _out
from fslab.validate import real, store

__all__ = ["Tilted"]


@dataclass(frozen=True)
class Tilted(Surface):
    """``base`` plus the plane ``slope_x x + slope_y y`` (zero at the origin).

    Parameters
    ----------
    base : Surface
        The designed interface.
    slope_x, slope_y : float
        The added slopes dh/dx and dh/dy (dimensionless, ``|slope| <= 0.1``).
    """

    kind: ClassVar[str] = "tilted"
    base: Surface
    slope_x: float = 0.0
    slope_y: float = 0.0

    def __post_init__(self) -> None:
        for name in ("slope_x", "slope_y"):
            store(self, name, real(f"Tilted.{name}", getattr(self, name), ge=-0.1, le=0.1))

    @property
    def mean_height_mm(self) -> float:
        """The designed surface's nominal level (the plane is zero at the origin)."""
        return self.base.mean_height_mm

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        return _out(self.base.height_mm(x, y) + self.slope_x * x + self.slope_y * y)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        gx, gy = self.base.gradient(x_mm, y_mm)
        return _out(gx + self.slope_x), _out(gy + self.slope_y)

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        """A bound: the base's range widened by the plane's half span (exact for a flat)."""
        lo, hi = self.base.height_range_mm(footprint_mm)
        span = abs(self.slope_x) * footprint_mm[0] / 2 + abs(self.slope_y) * footprint_mm[1] / 2
        return lo - span, hi + span

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        return self.base.curvature_bound_per_mm(footprint_mm)  # a plane adds no curvature

    @property
    def evolves(self) -> bool:
        return self.base.evolves

    def at_time(self, time_s: float) -> Surface:
        """The base at ``time_s``, tilted alike."""
        return dataclasses.replace(self, base=self.base.at_time(time_s))

    def to_config(self) -> dict[str, Any]:
        """The designed surface's scene-file form (the tilt is an imperfection)."""
        return self.base.to_config()
