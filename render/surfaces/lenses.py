"""Plano lenses as interfaces: a spherical cap and a concave cylinder.

:class:`SphericalCap` (plano-convex spherical lens) and
:class:`CylindricalConcave` (plano-concave cylindrical lens), flat side down,
each given by its radius of curvature or by its focal length and index
(thin-lens lensmaker's equation).

>>> SphericalCap(10.0, focal_length_mm=300.0).curvature_radius_mm
150.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from fslab.render.surfaces.base import FloatArray, Surface, _asfloat, _distance_range, _out
from fslab.validate import field, optional_real, real, real_pair, store

__all__ = ["CylindricalConcave", "SphericalCap"]


def _lens_radius(obj: Any) -> None:
    """Validate the radius / focal length pair of a plano lens (exactly one given)."""
    name = type(obj).__name__
    radius, focal = obj.radius_mm, obj.focal_length_mm
    if (radius is None) == (focal is None):
        raise ValueError(
            f"{name}.radius_mm={radius!r} and {name}.focal_length_mm={focal!r} are invalid: "
            "give exactly one of them (mm)"
        )
    store(obj, "radius_mm",
          optional_real(field(obj, "radius_mm"), obj.radius_mm, unit="mm", gt=0.0))
    store(obj, "focal_length_mm", optional_real(field(obj, "focal_length_mm"), obj.focal_length_mm,
                                                unit="mm", nonzero=True))
    store(obj, "index", real(field(obj, "index"), obj.index, gt=1.0))


@dataclass(frozen=True)
class SphericalCap(Surface):
    """Plano-convex spherical lens, flat side down.

    h = center_height − (R − sqrt(R² − r²)), r = distance from (center_x, center_y).

    Parameters
    ----------
    center_height_mm : float
        Apex height (mm), > 0; also the nominal mean level.
    radius_mm : float, optional
        Radius of curvature R (mm), > 0.
    focal_length_mm : float, optional
        Focal length f (mm), > 0; then R = f (n − 1) (lensmaker's equation for
        a thin plano-convex lens; f = 300, n = 1.5 gives R = 150).  Give exactly
        one of ``radius_mm`` and ``focal_length_mm``.
    index : float, optional
        Refractive index n of the lens, > 1 (used only with ``focal_length_mm``).
    center_x_mm, center_y_mm : float, optional
        Position of the apex (mm).
    """

    kind: ClassVar[str] = "spherical_cap"
    center_height_mm: float
    radius_mm: float | None = None
    focal_length_mm: float | None = None
    index: float = 1.5
    center_x_mm: float = 0.0
    center_y_mm: float = 0.0

    def __post_init__(self) -> None:
        store(self, "center_height_mm",
              real(field(self, "center_height_mm"), self.center_height_mm, unit="mm", gt=0.0))
        _lens_radius(self)
        if self.focal_length_mm is not None and self.focal_length_mm < 0.0:
            raise ValueError(
                f"SphericalCap.focal_length_mm={self.focal_length_mm!r} is out of range: "
                "must be > 0 mm (a plano-convex lens converges)"
            )
        store(self, "center_x_mm", real(field(self, "center_x_mm"), self.center_x_mm, unit="mm"))
        store(self, "center_y_mm", real(field(self, "center_y_mm"), self.center_y_mm, unit="mm"))

    @property
    def curvature_radius_mm(self) -> float:
        """Radius of curvature R (mm), given or from the focal length."""
        if self.radius_mm is not None:
            return self.radius_mm
        assert self.focal_length_mm is not None
        return abs(self.focal_length_mm) * (self.index - 1.0)

    @property
    def mean_height_mm(self) -> float:
        """The apex height (mm)."""
        return self.center_height_mm

    def _root(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        dx, dy = x - self.center_x_mm, y - self.center_y_mm
        r_ = self.curvature_radius_mm
        with np.errstate(invalid="ignore"):
            root = np.sqrt(r_ * r_ - dx * dx - dy * dy)  # NaN outside the sphere
        return dx, dy, root

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        _, _, root = self._root(x_mm, y_mm)
        return _out(self.center_height_mm - (self.curvature_radius_mm - root))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        dx, dy, root = self._root(x_mm, y_mm)
        with np.errstate(divide="ignore", invalid="ignore"):
            return _out(-dx / root), _out(-dy / root)

    def _r_range(self, owner: str, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fp = real_pair(f"{owner}.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
        rmin, rmax = _distance_range(self.center_x_mm, self.center_y_mm, fp)
        r_ = self.curvature_radius_mm
        if rmax >= r_:
            raise ValueError(
                f"{owner}: footprint_mm={fp!r} reaches r = {rmax:g} mm from the apex, beyond "
                f"SphericalCap radius of curvature R = {r_:g} mm: must stay within r < R"
            )
        return rmin, rmax

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        rmin, rmax = self._r_range("SphericalCap.height_range_mm", footprint_mm)
        r_ = self.curvature_radius_mm
        c = self.center_height_mm
        return c - (r_ - math.sqrt(r_**2 - rmax**2)), c - (r_ - math.sqrt(r_**2 - rmin**2))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        # Hessian eigenvalues: radial −R²/(R²−r²)^{3/2}, tangential −1/(R²−r²)^{1/2}.
        _, rmax = self._r_range("SphericalCap.curvature_bound_per_mm", footprint_mm)
        r_ = self.curvature_radius_mm
        return r_**2 / (r_**2 - rmax**2) ** 1.5


@dataclass(frozen=True)
class CylindricalConcave(Surface):
    """Plano-concave cylindrical lens, flat side down, curved in one direction.

    With s = x cos θ + y sin θ:  h = center_height + (R − sqrt(R² − s²)), thinnest
    on the axis s = 0 (through the origin) and thicker away from it.

    Parameters
    ----------
    center_height_mm : float
        Height on the axis (mm), > 0; also the nominal mean level.
    radius_mm : float, optional
        Radius of curvature R (mm), > 0.
    focal_length_mm : float, optional
        Focal length (mm), ≠ 0; only its magnitude is used, R = |f| (n − 1)
        (a diverging lens has f < 0 by the usual sign convention; either sign
        is accepted).  Give exactly one of ``radius_mm`` and ``focal_length_mm``.
    index : float, optional
        Refractive index n, > 1 (used only with ``focal_length_mm``).
    orientation_deg : float, optional
        Direction θ (deg) from +x along which the surface is curved; 0° curves
        along x (the cylinder axis is parallel to y).
    """

    kind: ClassVar[str] = "cylindrical_concave"
    center_height_mm: float
    radius_mm: float | None = None
    focal_length_mm: float | None = None
    index: float = 1.5
    orientation_deg: float = 0.0

    def __post_init__(self) -> None:
        store(self, "center_height_mm",
              real(field(self, "center_height_mm"), self.center_height_mm, unit="mm", gt=0.0))
        _lens_radius(self)
        store(self, "orientation_deg",
              real(field(self, "orientation_deg"), self.orientation_deg, unit="deg"))

    @property
    def curvature_radius_mm(self) -> float:
        """Radius of curvature R (mm), given or from the focal length."""
        if self.radius_mm is not None:
            return self.radius_mm
        assert self.focal_length_mm is not None
        return abs(self.focal_length_mm) * (self.index - 1.0)

    @property
    def mean_height_mm(self) -> float:
        """The height on the axis (mm)."""
        return self.center_height_mm

    def _s_root(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        th = math.radians(self.orientation_deg)
        s = x * math.cos(th) + y * math.sin(th)
        r_ = self.curvature_radius_mm
        with np.errstate(invalid="ignore"):
            return s, np.sqrt(r_ * r_ - s * s)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        _, root = self._s_root(x_mm, y_mm)
        return _out(self.center_height_mm + (self.curvature_radius_mm - root))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        s, root = self._s_root(x_mm, y_mm)
        th = math.radians(self.orientation_deg)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = s / root
        return _out(d * math.cos(th)), _out(d * math.sin(th))

    def _s_max(self, owner: str, footprint_mm: tuple[float, float]) -> float:
        fx, fy = real_pair(f"{owner}.footprint_mm", footprint_mm, unit="mm",
                           gt=0.0, names="(width, height)")
        th = math.radians(self.orientation_deg)
        smax = 0.5 * (fx * abs(math.cos(th)) + fy * abs(math.sin(th)))
        r_ = self.curvature_radius_mm
        if smax >= r_:
            raise ValueError(
                f"{owner}: footprint_mm={(fx, fy)!r} reaches |s| = {smax:g} mm from the axis, "
                f"beyond CylindricalConcave radius of curvature R = {r_:g} mm: "
                "must stay within |s| < R"
            )
        return smax

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        smax = self._s_max("CylindricalConcave.height_range_mm", footprint_mm)
        r_ = self.curvature_radius_mm
        return self.center_height_mm, self.center_height_mm + (r_ - math.sqrt(r_**2 - smax**2))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        smax = self._s_max("CylindricalConcave.curvature_bound_per_mm", footprint_mm)
        r_ = self.curvature_radius_mm
        return r_**2 / (r_**2 - smax**2) ** 1.5

