"""Analytic interface height fields ``z = h(x, y)``.

Every interface of a scene (the free surface of a liquid, the top of a
Plexiglas wave, a lens) is a height field over the pattern plane: z up, the
pattern plane at z = 0, the origin at the centre of the field of view, lengths
in millimetres and angles in degrees.  A :class:`Surface` gives heights, exact
analytic gradients, its nominal mean level (for the flat-interface reference
image), its height range and a curvature bound over a centred footprint (used
by :mod:`fslab.render.mesh` to choose the tessellation).

Kinds (``SURFACE_KINDS``, built from scene files with :func:`surface_from_config`):

============================  ==========================================================
``flat``                      :class:`Flat`, h = mean
``cosine``                    :class:`Cosine`, a plane cosine wave (OrX at 0°, OrY at 90°)
``spherical_cap``             :class:`SphericalCap`, plano-convex spherical lens
``cylindrical_concave``       :class:`CylindricalConcave`, plano-concave cylinder lens
``circular_ripple``           :class:`CircularRipple`, a circular wave (thesis app. B)
``two_source``                :class:`TwoSource`, two interfering circular waves
``heightmap``                 :class:`HeightMap`, user heights from ``.npy`` / ``.exr``
``mesh``                      :class:`MeshSurface`, a user triangle mesh, seen from above
============================  ==========================================================

Pure numpy/scipy; nothing here imports Mitsuba.

Examples
--------
>>> s = surface_from_config("cosine", mean_height_mm=20.0, amplitude_mm=0.5,
...                         wavelength_mm=20.0)
>>> float(s.height_mm(0.0, 0.0))
20.5
>>> s.height_range_mm((100.0, 100.0))
(19.5, 20.5)
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize
from scipy.interpolate import RectBivariateSpline

__all__ = [
    "SURFACE_KINDS",
    "CircularRipple",
    "Cosine",
    "CylindricalConcave",
    "Flat",
    "HeightMap",
    "MeshSurface",
    "SphericalCap",
    "Surface",
    "TwoSource",
    "surface_from_config",
]

FloatArray = NDArray[np.float64]
Envelope = Literal["gaussian", "exponential"]

_ENVELOPES: tuple[str, ...] = ("gaussian", "exponential")
_HEIGHTMAP_SUFFIXES: tuple[str, ...] = (".npy", ".exr")
_MEMORY_PREFIX = "<memory:"
_MIN_SPLINE_SAMPLES = 4  # a cubic spline (kx = ky = 3) needs at least 4 nodes per axis


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------


def _where(obj: object, name: str) -> str:
    return f"{type(obj).__name__}.{name}"


def _real_field(
    obj: object,
    name: str,
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    nonzero: bool = False,
    optional: bool = False,
) -> None:
    """Check that field ``name`` is a finite real number in range; store it as float."""
    value = getattr(obj, name)
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        kind = "a real number or None" if optional else "a real number"
        raise ValueError(
            f"{_where(obj, name)}={value!r} is invalid: must be {kind}"
            + (f" in {unit}" if unit else "")
        )
    v = float(value)
    suffix = f" {unit}" if unit else ""
    if not math.isfinite(v):
        raise ValueError(f"{_where(obj, name)}={v!r} is out of range: must be finite{suffix}")
    if gt is not None and not v > gt:
        raise ValueError(f"{_where(obj, name)}={v!r} is out of range: must be > {gt:g}{suffix}")
    if ge is not None and not v >= ge:
        raise ValueError(f"{_where(obj, name)}={v!r} is out of range: must be >= {ge:g}{suffix}")
    if nonzero and v == 0.0:
        raise ValueError(f"{_where(obj, name)}={v!r} is out of range: must be != 0{suffix}")
    object.__setattr__(obj, name, v)


def _choice_field(obj: object, name: str, allowed: tuple[str, ...]) -> None:
    value = getattr(obj, name)
    if value not in allowed:
        raise ValueError(
            f"{_where(obj, name)}={value!r} is invalid: must be one of "
            + ", ".join(repr(a) for a in allowed)
        )


def _extent_field(obj: object, name: str = "extent_mm") -> None:
    value = getattr(obj, name)
    try:
        ext = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{_where(obj, name)}={value!r} is invalid: must be (x0, x1, y0, y1) in mm"
        ) from None
    if len(ext) != 4 or not all(math.isfinite(v) for v in ext):
        raise ValueError(
            f"{_where(obj, name)}={value!r} is invalid: must be 4 finite numbers "
            "(x0, x1, y0, y1) in mm"
        )
    if not (ext[0] < ext[1] and ext[2] < ext[3]):
        raise ValueError(
            f"{_where(obj, name)}={ext!r} is out of range: must be increasing, "
            "x0 < x1 and y0 < y1 (mm)"
        )
    object.__setattr__(obj, name, ext)


def _check_footprint(owner: str, footprint_mm: tuple[float, float]) -> tuple[float, float]:
    try:
        fx, fy = (float(v) for v in footprint_mm)
    except (TypeError, ValueError):
        raise ValueError(
            f"{owner}: footprint_mm={footprint_mm!r} is invalid: must be (width, height) in mm"
        ) from None
    for v in (fx, fy):
        if not (math.isfinite(v) and v > 0.0):
            raise ValueError(
                f"{owner}: footprint_mm={footprint_mm!r} is out of range: "
                "both sides must be finite and > 0 mm"
            )
    return fx, fy


def _asfloat(*arrays: ArrayLike) -> list[FloatArray]:
    return [np.asarray(a, dtype=np.float64) for a in np.broadcast_arrays(*arrays)]


def _out(a: ArrayLike) -> FloatArray:
    """As a float64 ndarray (0-d for scalar inputs, never a numpy scalar)."""
    return np.asarray(a, dtype=np.float64)


def _distance_range(cx: float, cy: float, footprint_mm: tuple[float, float]) -> tuple[float, float]:
    """(min, max) distance from (cx, cy) to the points of the centred footprint."""
    hx, hy = footprint_mm[0] / 2.0, footprint_mm[1] / 2.0
    dx = max(abs(cx) - hx, 0.0)
    dy = max(abs(cy) - hy, 0.0)
    rmax = math.hypot(abs(cx) + hx, abs(cy) + hy)
    return math.hypot(dx, dy), rmax


def _hessian_norm(hxx: FloatArray, hyy: FloatArray, hxy: FloatArray) -> FloatArray:
    """Spectral norm of the symmetric 2 × 2 Hessian (largest |eigenvalue|)."""
    half_trace = 0.5 * (hxx + hyy)
    radius = np.hypot(0.5 * (hxx - hyy), hxy)
    return np.asarray(np.abs(half_trace) + radius, dtype=np.float64)


def _grid_extrema(
    surface: Surface, xs: FloatArray, ys: FloatArray, h: FloatArray, *, starts: int = 8
) -> tuple[float, float]:
    """(min, max) of h over the box spanned by xs × ys.

    ``h`` (shape (len(ys), len(xs))) samples the surface on that grid; the
    ``starts`` best samples of each extreme are refined by a bounded L-BFGS-B
    search with the analytic gradient.
    """
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
    flat = h.ravel()
    bounds = [(float(xs[0]), float(xs[-1])), (float(ys[0]), float(ys[-1]))]
    result = []
    for sign in (1.0, -1.0):  # minimum, then maximum
        order = np.argsort(sign * flat)[:starts]
        best = float(sign * flat[order[0]])

        def fun(p: FloatArray, s: float = sign) -> tuple[float, FloatArray]:
            hx, hy = surface.gradient(p[0], p[1])
            value = s * float(surface.height_mm(p[0], p[1]))
            return value, s * np.array([float(hx), float(hy)])

        for i in order:
            res = optimize.minimize(fun, [gx[i], gy[i]], jac=True, method="L-BFGS-B", bounds=bounds)
            best = min(best, float(res.fun))
        result.append(sign * best)
    return result[0], result[1]


# --------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Surface(ABC):
    """An interface height field ``z = h(x, y)`` in mm above the pattern plane.

    Subclasses are frozen dataclasses, validated at construction.

    Attributes
    ----------
    kind : str
        Registry name of the class (class variable), as used in scene files.
    mean_height_mm : float
        Nominal mean level of the interface (mm): the height of the flat
        interface used for the FS-SS reference image.  A field or a property.
    """

    kind: ClassVar[str]

    if TYPE_CHECKING:

        @property
        def mean_height_mm(self) -> float:
            """Nominal mean level of the interface (mm)."""
            ...

    @abstractmethod
    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        """Interface height.

        Parameters
        ----------
        x_mm, y_mm : array_like
            Positions (mm), any broadcastable shapes.

        Returns
        -------
        ndarray of float64
            h(x, y) (mm), with the broadcast shape of the inputs.
        """

    @abstractmethod
    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Exact analytic slopes (∂h/∂x, ∂h/∂y), dimensionless, broadcast shape."""

    @abstractmethod
    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        """(min, max) of h (mm) over the centred footprint ``|x| <= w/2, |y| <= h/2``.

        Parameters
        ----------
        footprint_mm : (float, float)
            Footprint width along x and height along y (mm).

        Raises
        ------
        ValueError
            If the surface is not defined over the whole footprint.
        """

    @abstractmethod
    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        """Upper bound of the Hessian's spectral norm over the centred footprint (1/mm).

        This is ``max |∂²h/∂u²|`` over all unit directions u, so it also bounds
        each of ``|h_xx|``, ``|h_yy|`` and ``|h_xy|``.  ``inf`` where h has a
        kink (e.g. a cone tip).  Used by :func:`fslab.render.mesh.build_slab` to
        choose the grid spacing.
        """

    def normal(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        """Unit upward normal ``(−h_x, −h_y, 1) / |·|``, shape ``broadcast + (3,)``."""
        gx, gy = self.gradient(x_mm, y_mm)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return np.asarray(n / np.linalg.norm(n, axis=-1, keepdims=True), dtype=np.float64)

    def to_config(self) -> dict[str, Any]:
        """The scene-file form, ``{"kind": ..., **fields}``, for manifests."""
        out: dict[str, Any] = {"kind": self.kind}
        for f in dataclasses.fields(self):
            if f.init:
                value = getattr(self, f.name)
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


# --------------------------------------------------------------------------------------
# flat and plane wave
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Flat(Surface):
    """A horizontal interface, h = mean_height_mm.

    In scene files the level may also be given as ``height_mm``.

    Parameters
    ----------
    mean_height_mm : float
        Level above the pattern plane (mm), > 0.
    """

    kind: ClassVar[str] = "flat"
    _aliases: ClassVar[dict[str, str]] = {"height_mm": "mean_height_mm"}
    mean_height_mm: float

    def __post_init__(self) -> None:
        _real_field(self, "mean_height_mm", "mm", gt=0.0)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, _ = _asfloat(x_mm, y_mm)
        return _out(np.full_like(x, self.mean_height_mm))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, _ = _asfloat(x_mm, y_mm)
        return np.zeros_like(x), np.zeros_like(x)

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        _check_footprint("Flat.height_range_mm", footprint_mm)
        return self.mean_height_mm, self.mean_height_mm

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        _check_footprint("Flat.curvature_bound_per_mm", footprint_mm)
        return 0.0


@dataclass(frozen=True)
class Cosine(Surface):
    """A plane cosine wave, h = mean + A cos(k (x cos θ + y sin θ) + φ), k = 2π/λ.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    orientation_deg : float, optional
        Direction θ of the wave vector from +x (deg).  0° = OrX (varies along
        x, crests parallel to y), 90° = OrY.
    phase_deg : float, optional
        Phase φ (deg); 0° puts a crest through the origin.
    """

    kind: ClassVar[str] = "cosine"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    orientation_deg: float = 0.0
    phase_deg: float = 0.0

    def __post_init__(self) -> None:
        _real_field(self, "mean_height_mm", "mm", gt=0.0)
        _real_field(self, "amplitude_mm", "mm", ge=0.0)
        _real_field(self, "wavelength_mm", "mm", gt=0.0)
        _real_field(self, "orientation_deg", "deg")
        _real_field(self, "phase_deg", "deg")

    @property
    def wavenumber_per_mm(self) -> float:
        """k = 2π/λ (rad/mm)."""
        return 2.0 * math.pi / self.wavelength_mm

    def _phase(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        th = math.radians(self.orientation_deg)
        s = x * math.cos(th) + y * math.sin(th)
        return self.wavenumber_per_mm * s + math.radians(self.phase_deg)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        return _out(self.mean_height_mm + self.amplitude_mm * np.cos(self._phase(x_mm, y_mm)))

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        th = math.radians(self.orientation_deg)
        d = -self.amplitude_mm * self.wavenumber_per_mm * np.sin(self._phase(x_mm, y_mm))
        return _out(d * math.cos(th)), _out(d * math.sin(th))

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fx, fy = _check_footprint("Cosine.height_range_mm", footprint_mm)
        th = math.radians(self.orientation_deg)
        half = 0.5 * (fx * abs(math.cos(th)) + fy * abs(math.sin(th)))
        k, phi = self.wavenumber_per_mm, math.radians(self.phase_deg)
        lo, hi = -k * half + phi, k * half + phi  # the phase covers [lo, hi] on the footprint
        c = [math.cos(lo), math.cos(hi)]
        top = max(c) if math.floor(hi / (2 * math.pi)) * 2 * math.pi < lo else 1.0
        has_trough = math.floor((hi - math.pi) / (2 * math.pi)) * 2 * math.pi + math.pi >= lo
        bottom = -1.0 if has_trough else min(c)
        a = self.amplitude_mm
        return self.mean_height_mm + a * bottom, self.mean_height_mm + a * top

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        _check_footprint("Cosine.curvature_bound_per_mm", footprint_mm)
        return self.amplitude_mm * self.wavenumber_per_mm**2


# --------------------------------------------------------------------------------------
# lenses
# --------------------------------------------------------------------------------------


def _lens_radius(obj: Any) -> None:
    """Validate the radius / focal length pair of a plano lens (exactly one given)."""
    name = type(obj).__name__
    radius, focal = obj.radius_mm, obj.focal_length_mm
    if (radius is None) == (focal is None):
        raise ValueError(
            f"{name}.radius_mm={radius!r} and {name}.focal_length_mm={focal!r} are invalid: "
            "give exactly one of them (mm)"
        )
    _real_field(obj, "radius_mm", "mm", gt=0.0, optional=True)
    _real_field(obj, "focal_length_mm", "mm", nonzero=True, optional=True)
    _real_field(obj, "index", "", gt=1.0)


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
        _real_field(self, "center_height_mm", "mm", gt=0.0)
        _lens_radius(self)
        if self.focal_length_mm is not None and self.focal_length_mm < 0.0:
            raise ValueError(
                f"SphericalCap.focal_length_mm={self.focal_length_mm!r} is out of range: "
                "must be > 0 mm (a plano-convex lens converges)"
            )
        _real_field(self, "center_x_mm", "mm")
        _real_field(self, "center_y_mm", "mm")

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
        fp = _check_footprint(owner, footprint_mm)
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
        _real_field(self, "center_height_mm", "mm", gt=0.0)
        _lens_radius(self)
        _real_field(self, "orientation_deg", "deg")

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
        fx, fy = _check_footprint(owner, footprint_mm)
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


# --------------------------------------------------------------------------------------
# circular waves
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Radial:
    """Radial profile g(r) = E(r) cos(k r + φ) of a circular wave, unit amplitude."""

    k: float
    phi: float
    envelope_mm: float | None
    envelope: str

    def envelope_terms(self, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """E, E', E'' at r."""
        if self.envelope_mm is None:
            one = np.ones_like(r)
            return one, np.zeros_like(r), np.zeros_like(r)
        ell = self.envelope_mm
        if self.envelope == "gaussian":
            e = np.exp(-((r / ell) ** 2))
            return e, -2.0 * r / ell**2 * e, (4.0 * r**2 / ell**4 - 2.0 / ell**2) * e
        e = np.exp(-r / ell)
        return e, -e / ell, e / ell**2

    def terms(self, r: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """g, g', g'' at r."""
        e, e1, e2 = self.envelope_terms(r)
        c, s = np.cos(self.k * r + self.phi), np.sin(self.k * r + self.phi)
        g = e * c
        g1 = e1 * c - self.k * e * s
        g2 = e2 * c - 2.0 * self.k * e1 * s - self.k**2 * e * c
        return g, g1, g2

    @property
    def length_scale_mm(self) -> float:
        """Shortest length over which the profile changes (mm)."""
        wl = 2.0 * math.pi / self.k
        return wl if self.envelope_mm is None else min(wl, self.envelope_mm)

    def slope_at_origin(self) -> float:
        """g'(0): non-zero means a cone tip (kink) at r = 0."""
        _, g1, _ = self.terms(np.zeros(1))
        return float(g1[0])

    def value_range(self, rmin: float, rmax: float) -> tuple[float, float]:
        """(min, max) of g over [rmin, rmax]: dense sampling refined by a bounded search."""
        step = self.length_scale_mm / 64.0
        n = max(1025, math.ceil((rmax - rmin) / step) + 1)
        r = np.linspace(rmin, rmax, n)
        g = self.terms(r)[0]
        out = []
        for sign in (1.0, -1.0):  # minimum, then maximum
            i = int(np.argmin(sign * g))
            best = float(sign * g[i])
            lo, hi = r[max(i - 1, 0)], r[min(i + 1, n - 1)]
            if hi > lo:
                res = optimize.minimize_scalar(
                    lambda t, s=sign: s * float(self.terms(np.array([t]))[0][0]),
                    bounds=(lo, hi),
                    method="bounded",
                    options={"xatol": 1e-10 * max(1.0, hi)},
                )
                best = min(best, float(res.fun))
            out.append(sign * best)
        return out[0], out[1]

    def curvature_bound(self, rmin: float, rmax: float) -> float:
        """Upper bound of max(|g''|, |g'/r|) (the radial Hessian's eigenvalues) on [rmin, rmax].

        Sampled at a step of 1/512 of the shortest length scale (which misses a
        peak by a relative ~(2π/512)²/8 ≈ 2·10⁻⁵) and padded by 1 %; ``inf`` if
        the range includes a kink at r = 0.
        """
        limit0 = 0.0
        if rmin == 0.0:
            if abs(self.slope_at_origin()) > 1e-12 * (self.k + 1.0 / (self.envelope_mm or 1e300)):
                return math.inf
            limit0 = abs(float(self.terms(np.zeros(1))[2][0]))  # g'/r -> g''(0)
        step = self.length_scale_mm / 512.0
        lo = rmin if rmin > 0.0 else step
        n = max(2049, math.ceil((rmax - lo) / step) + 1)
        r = np.linspace(lo, max(rmax, lo), n)
        _, g1, g2 = self.terms(r)
        peak = max(float(np.max(np.abs(g2))), float(np.max(np.abs(g1 / r))), limit0)
        return 1.01 * peak


def _radial_check(obj: Any) -> None:
    _real_field(obj, "mean_height_mm", "mm", gt=0.0)
    _real_field(obj, "amplitude_mm", "mm", ge=0.0)
    _real_field(obj, "wavelength_mm", "mm", gt=0.0)
    _real_field(obj, "phase_deg", "deg")
    _real_field(obj, "envelope_mm", "mm", gt=0.0, optional=True)
    _choice_field(obj, "envelope", _ENVELOPES)


def _radial_gradient(
    profile: _Radial, dx: FloatArray, dy: FloatArray, amplitude: float
) -> tuple[FloatArray, FloatArray]:
    r = np.hypot(dx, dy)
    _, g1, _ = profile.terms(r)
    safe = np.where(r > 0.0, r, 1.0)
    # At r = 0 exactly the gradient is set to 0: the limit for a smooth crest or
    # trough, the mean of the directional limits at a cone tip.
    f = np.where(r > 0.0, amplitude * g1 / safe, 0.0)
    return _out(f * dx), _out(f * dy)


@dataclass(frozen=True)
class CircularRipple(Surface):
    """A circular wave, h = mean + A E(r) cos(k r + φ), k = 2π/λ.

    r is the distance from (center_x_mm, center_y_mm).  The envelope is E = 1
    when ``envelope_mm`` is None, else E = exp(−(r/L)²) (``"gaussian"``) or
    E = exp(−r/L) (``"exponential"``), L = envelope_mm.  The thesis appendix B
    circular wave is mean 10, A 0.5, λ 20 mm.

    The gradient is analytic and finite everywhere; at r = 0 it is 0.  When
    g'(0) ≠ 0 (phase not a multiple of 180°, or an exponential envelope) the
    surface has a cone tip at the centre and ``curvature_bound_per_mm`` is
    infinite over a footprint that contains it.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    center_x_mm, center_y_mm : float, optional
        Source position (mm).
    phase_deg : float, optional
        Phase φ (deg); 0 puts a crest at the centre.
    envelope_mm : float, optional
        Envelope length L (mm), > 0; None for a constant amplitude.
    envelope : {"gaussian", "exponential"}, optional
        Envelope shape.
    """

    kind: ClassVar[str] = "circular_ripple"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    center_x_mm: float = 0.0
    center_y_mm: float = 0.0
    phase_deg: float = 0.0
    envelope_mm: float | None = None
    envelope: Envelope = "gaussian"

    def __post_init__(self) -> None:
        _radial_check(self)
        _real_field(self, "center_x_mm", "mm")
        _real_field(self, "center_y_mm", "mm")

    @property
    def _profile(self) -> _Radial:
        return _Radial(
            2.0 * math.pi / self.wavelength_mm,
            math.radians(self.phase_deg),
            self.envelope_mm,
            self.envelope,
        )

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        r = np.hypot(x - self.center_x_mm, y - self.center_y_mm)
        return _out(self.mean_height_mm + self.amplitude_mm * self._profile.terms(r)[0])

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        return _radial_gradient(
            self._profile, x - self.center_x_mm, y - self.center_y_mm, self.amplitude_mm
        )

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fp = _check_footprint("CircularRipple.height_range_mm", footprint_mm)
        gmin, gmax = self._profile.value_range(
            *_distance_range(self.center_x_mm, self.center_y_mm, fp)
        )
        a = self.amplitude_mm
        return self.mean_height_mm + a * gmin, self.mean_height_mm + a * gmax

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        fp = _check_footprint("CircularRipple.curvature_bound_per_mm", footprint_mm)
        if self.amplitude_mm == 0.0:
            return 0.0
        rng = _distance_range(self.center_x_mm, self.center_y_mm, fp)
        return self.amplitude_mm * self._profile.curvature_bound(*rng)


@dataclass(frozen=True)
class TwoSource(Surface):
    """Two interfering circular waves of equal amplitude.

    h = mean + A [E(r₁) cos(k r₁ + φ) + E(r₂) cos(k r₂ + φ)], with the sources at
    ±(separation/2)(cos θ, sin θ) and E as in :class:`CircularRipple`.

    Parameters
    ----------
    mean_height_mm : float
        Mean level (mm), > 0.
    amplitude_mm : float
        Amplitude A of each source (mm), >= 0.
    wavelength_mm : float
        Wavelength λ (mm), > 0.
    separation_mm : float
        Distance between the sources (mm), >= 0.
    orientation_deg : float, optional
        Direction θ (deg) from +x of the line through the sources.
    phase_deg : float, optional
        Phase φ (deg) of both sources.
    envelope_mm : float, optional
        Envelope length L (mm), > 0; None for a constant amplitude.
    envelope : {"gaussian", "exponential"}, optional
        Envelope shape.
    """

    kind: ClassVar[str] = "two_source"
    mean_height_mm: float
    amplitude_mm: float
    wavelength_mm: float
    separation_mm: float
    orientation_deg: float = 0.0
    phase_deg: float = 0.0
    envelope_mm: float | None = None
    envelope: Envelope = "gaussian"

    def __post_init__(self) -> None:
        _radial_check(self)
        _real_field(self, "separation_mm", "mm", ge=0.0)
        _real_field(self, "orientation_deg", "deg")

    @property
    def _profile(self) -> _Radial:
        return _Radial(
            2.0 * math.pi / self.wavelength_mm,
            math.radians(self.phase_deg),
            self.envelope_mm,
            self.envelope,
        )

    @property
    def sources_mm(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Positions (x, y) of the two sources (mm)."""
        th = math.radians(self.orientation_deg)
        ox, oy = 0.5 * self.separation_mm * math.cos(th), 0.5 * self.separation_mm * math.sin(th)
        return (-ox, -oy), (ox, oy)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        prof = self._profile
        total = np.zeros_like(x)
        for sx, sy in self.sources_mm:
            total += prof.terms(np.hypot(x - sx, y - sy))[0]
        return _out(self.mean_height_mm + self.amplitude_mm * total)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        x, y = _asfloat(x_mm, y_mm)
        gx, gy = np.zeros_like(x), np.zeros_like(x)
        for sx, sy in self.sources_mm:
            ax, ay = _radial_gradient(self._profile, x - sx, y - sy, self.amplitude_mm)
            gx += ax
            gy += ay
        return gx, gy

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        fx, fy = _check_footprint("TwoSource.height_range_mm", footprint_mm)
        if self.amplitude_mm == 0.0:
            return self.mean_height_mm, self.mean_height_mm
        step = self._profile.length_scale_mm / 16.0
        nx = min(2049, max(65, math.ceil(fx / step) + 1))
        ny = min(2049, max(65, math.ceil(fy / step) + 1))
        xs, ys = np.linspace(-fx / 2, fx / 2, nx), np.linspace(-fy / 2, fy / 2, ny)
        return _grid_extrema(self, xs, ys, self.height_mm(*np.meshgrid(xs, ys)))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        # The Hessian is the sum of two radial Hessians: the sum of their bounds bounds it.
        fp = _check_footprint("TwoSource.curvature_bound_per_mm", footprint_mm)
        if self.amplitude_mm == 0.0:
            return 0.0
        prof = self._profile
        total = 0.0
        for sx, sy in self.sources_mm:
            total += prof.curvature_bound(*_distance_range(sx, sy, fp))
        return self.amplitude_mm * total


# --------------------------------------------------------------------------------------
# gridded user surfaces (height map, mesh)
# --------------------------------------------------------------------------------------

_MEMORY_ARRAYS: dict[str, FloatArray] = {}


def _file_key(owner: str, path: str) -> tuple[str, int, int]:
    """(absolute path, mtime_ns, size), the cache key of a file; ValueError if missing."""
    try:
        st = os.stat(path)
    except OSError:
        raise ValueError(f"{owner}.path={path!r} is invalid: file not found") from None
    if not os.path.isfile(path):
        raise ValueError(f"{owner}.path={path!r} is invalid: not a regular file")
    return os.path.abspath(path), st.st_mtime_ns, st.st_size


@functools.lru_cache(maxsize=8)
def _read_height_file(path: str, mtime_ns: int, size: int) -> FloatArray:
    """Read a height array from ``.npy`` or single-channel ``.exr`` (cached by mtime)."""
    del mtime_ns, size  # part of the cache key only
    if path.lower().endswith(".npy"):
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: cannot read .npy ({exc})"
            ) from None
    else:
        import OpenEXR

        try:
            channels = OpenEXR.File(path, separate_channels=True).channels()
        except Exception as exc:  # OpenEXR raises plain RuntimeError/Exception
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: cannot read EXR ({exc})"
            ) from None
        if len(channels) != 1:
            raise ValueError(
                f"HeightMap.path={path!r} is invalid: the EXR must have exactly one channel, "
                f"found {sorted(channels)}"
            )
        data = next(iter(channels.values())).pixels
    arr = np.array(data, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _rasterize_top(
    vertices: FloatArray, faces: NDArray[np.integer[Any]], xs: FloatArray, ys: FloatArray
) -> FloatArray:
    """Highest hit of vertical rays at the grid nodes (ys × xs) on a triangle mesh.

    Vertical rays from above intersect a triangle where the node's (x, y) lies
    inside the triangle's xy projection; the hit height is the barycentric
    interpolation of the vertex z.  Triangles seen edge-on (zero projected
    area) are skipped.  Nodes without a hit are NaN.  Shape ``(len(ys), len(xs))``.
    """
    ny, nx = len(ys), len(xs)
    top = np.full(ny * nx, -np.inf)
    tri = vertices[faces]  # (F, 3, 3)
    x0, y0 = tri[:, 0, 0], tri[:, 0, 1]
    e1x, e1y = tri[:, 1, 0] - x0, tri[:, 1, 1] - y0
    e2x, e2y = tri[:, 2, 0] - x0, tri[:, 2, 1] - y0
    det = e1x * e2y - e2x * e1y
    # Skip triangles seen edge-on: projected area tiny against their edge lengths.
    keep = np.abs(det) > 1e-12 * (e1x**2 + e1y**2 + e2x**2 + e2y**2)
    tri, det = tri[keep], det[keep]
    x0, y0, e1x, e1y, e2x, e2y = x0[keep], y0[keep], e1x[keep], e1y[keep], e2x[keep], e2y[keep]
    dxs, dys = xs[1] - xs[0], ys[1] - ys[0]
    i0 = np.clip(np.ceil((tri[:, :, 0].min(1) - xs[0]) / dxs - 1e-9), 0, nx).astype(np.int64)
    i1 = np.clip(np.floor((tri[:, :, 0].max(1) - xs[0]) / dxs + 1e-9), -1, nx - 1).astype(np.int64)
    j0 = np.clip(np.ceil((tri[:, :, 1].min(1) - ys[0]) / dys - 1e-9), 0, ny).astype(np.int64)
    j1 = np.clip(np.floor((tri[:, :, 1].max(1) - ys[0]) / dys + 1e-9), -1, ny - 1).astype(np.int64)
    cx, cy = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
    counts = cx * cy
    nz = np.flatnonzero(counts)
    budget = 4_000_000
    start = 0
    cum = np.cumsum(counts[nz])
    while start < len(nz):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + budget, side="right")), start + 1)
        t = nz[start:stop]
        reps = counts[t]
        tt = np.repeat(t, reps)
        local = np.arange(int(reps.sum())) - np.repeat(np.cumsum(reps) - reps, reps)
        ii = i0[tt] + local % cx[tt]
        jj = j0[tt] + local // cx[tt]
        px, py = xs[ii] - x0[tt], ys[jj] - y0[tt]
        u = (px * e2y[tt] - e2x[tt] * py) / det[tt]
        v = (e1x[tt] * py - px * e1y[tt]) / det[tt]
        eps = 1e-9
        inside = (u >= -eps) & (v >= -eps) & (u + v <= 1.0 + eps)
        z0 = tri[tt, 0, 2]
        z = z0 + u * (tri[tt, 1, 2] - z0) + v * (tri[tt, 2, 2] - z0)
        np.maximum.at(top, (jj * nx + ii)[inside], z[inside])
        start = stop
    top[~np.isfinite(top)] = np.nan
    return top.reshape(ny, nx)


@functools.lru_cache(maxsize=4)
def _read_mesh_heights(
    path: str, mtime_ns: int, size: int, extent: tuple[float, ...], samples: tuple[int, int]
) -> FloatArray:
    """Rasterise a trimesh-readable file into a height grid (cached by mtime)."""
    del mtime_ns, size  # part of the cache key only
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(
            f"MeshSurface.path={path!r} is invalid: cannot read mesh ({exc})"
        ) from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"MeshSurface.path={path!r} is invalid: no triangles in the file")
    xs = np.linspace(extent[0], extent[1], samples[0])
    ys = np.linspace(extent[2], extent[3], samples[1])
    heights = _rasterize_top(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), xs, ys
    )
    holes = int(np.count_nonzero(np.isnan(heights)))
    if holes:
        raise ValueError(
            f"MeshSurface.path={path!r} is invalid: the mesh leaves holes in "
            f"extent_mm={extent!r}: {holes} of {heights.size} vertical rays hit nothing"
        )
    heights.setflags(write=False)
    return heights


class _GriddedSurface(Surface):
    """Shared spline machinery of :class:`HeightMap` and :class:`MeshSurface`.

    Requires fields ``extent_mm`` and ``mean_height_mm`` and a private
    ``_spline`` (RectBivariateSpline over (y, x) nodes) set in ``__post_init__``.
    """

    path: str
    extent_mm: tuple[float, float, float, float]
    _spline: RectBivariateSpline
    _shape: tuple[int, int]

    def _set_data(self, data: FloatArray) -> None:
        owner = type(self).__name__
        if data.ndim != 2:
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array must be "
                f"2-D, got shape {data.shape}"
            )
        if min(data.shape) < _MIN_SPLINE_SAMPLES:
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array has shape "
                f"{data.shape}, needs >= {_MIN_SPLINE_SAMPLES} samples per axis for a cubic spline"
            )
        if not np.all(np.isfinite(data)):
            bad = int(np.count_nonzero(~np.isfinite(data)))
            raise ValueError(
                f"{owner}.path={self.path!r} is invalid: the height array holds "
                f"{bad} NaN/inf values"
            )
        x0, x1, y0, y1 = self.extent_mm
        ys = np.linspace(y0, y1, data.shape[0])
        xs = np.linspace(x0, x1, data.shape[1])
        object.__setattr__(self, "_spline", RectBivariateSpline(ys, xs, data, kx=3, ky=3, s=0))
        object.__setattr__(self, "_shape", data.shape)

    def _eval(self, x_mm: ArrayLike, y_mm: ArrayLike, dx: int, dy: int) -> FloatArray:
        x, y = _asfloat(x_mm, y_mm)
        # The spline's first coordinate is y (rows), its second x (columns).
        out = self._spline.ev(y.ravel(), x.ravel(), dx=dy, dy=dx)
        return np.asarray(out, dtype=np.float64).reshape(x.shape)

    def height_mm(self, x_mm: ArrayLike, y_mm: ArrayLike) -> FloatArray:
        """Spline height (mm); outside ``extent_mm`` the border value is repeated."""
        return self._eval(x_mm, y_mm, 0, 0)

    def gradient(self, x_mm: ArrayLike, y_mm: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Derivatives of the spline (exact for the interpolant), dimensionless."""
        return self._eval(x_mm, y_mm, 1, 0), self._eval(x_mm, y_mm, 0, 1)

    def _footprint_grid(
        self, owner: str, footprint_mm: tuple[float, float], refine: int
    ) -> tuple[FloatArray, FloatArray]:
        fx, fy = _check_footprint(owner, footprint_mm)
        x0, x1, y0, y1 = self.extent_mm
        tol = 1e-9 * max(abs(v) for v in self.extent_mm)
        if -fx / 2 < x0 - tol or fx / 2 > x1 + tol or -fy / 2 < y0 - tol or fy / 2 > y1 + tol:
            raise ValueError(
                f"{type(self).__name__}.extent_mm={self.extent_mm!r} is out of range: must "
                f"cover the centred footprint {fx:g} × {fy:g} mm "
                f"(x in ±{fx / 2:g}, y in ±{fy / 2:g} mm)"
            )
        ny, nx = self._shape
        nsx = min(8193, refine * math.ceil(fx / (x1 - x0) * (nx - 1)) + 1)
        nsy = min(8193, refine * math.ceil(fy / (y1 - y0) * (ny - 1)) + 1)
        xs = np.linspace(-fx / 2, fx / 2, max(nsx, 2))
        ys = np.linspace(-fy / 2, fy / 2, max(nsy, 2))
        # Include the data nodes inside the footprint.
        xn = np.linspace(x0, x1, nx)
        yn = np.linspace(y0, y1, ny)
        xs = np.union1d(xs, xn[(xn >= -fx / 2) & (xn <= fx / 2)])
        ys = np.union1d(ys, yn[(yn >= -fy / 2) & (yn <= fy / 2)])
        return xs, ys

    def height_range_mm(self, footprint_mm: tuple[float, float]) -> tuple[float, float]:
        """(min, max) of the spline: a grid 4× finer than the data, refined by local search."""
        xs, ys = self._footprint_grid(
            f"{type(self).__name__}.height_range_mm", footprint_mm, refine=4
        )
        return _grid_extrema(self, xs, ys, self._spline(ys, xs))

    def curvature_bound_per_mm(self, footprint_mm: tuple[float, float]) -> float:
        """Max Hessian norm of the spline, sampled 4× finer than the data, padded by 25 %.

        Within a cell a bicubic spline's second derivatives are linear in one
        coordinate and cubic in the other, so the sampled maximum is close to
        the true one; the 25 % pad covers the remainder.
        """
        xs, ys = self._footprint_grid(
            f"{type(self).__name__}.curvature_bound_per_mm", footprint_mm, refine=4
        )
        hxx = self._spline(ys, xs, dx=0, dy=2)
        hyy = self._spline(ys, xs, dx=2, dy=0)
        hxy = self._spline(ys, xs, dx=1, dy=1)
        return 1.25 * float(np.max(_hessian_norm(hxx, hyy, hxy)))


@dataclass(frozen=True)
class HeightMap(_GriddedSurface):
    """A user height map, interpolated by a bicubic spline.

    The array's samples lie on a regular grid spanning ``extent_mm`` with the
    first and last samples on its borders: column i at
    x = x0 + i (x1 − x0)/(nx − 1), row j at y = y0 + j (y1 − y0)/(ny − 1), so
    **row 0 is the lowest y** (for ``.exr`` too, whose row 0 is the top scanline
    in image viewers: viewers show the map flipped).  Heights:

    * ``mean_height_mm`` None: h = scale · data, and ``mean_height_mm`` is set
      to scale · mean(data);
    * ``mean_height_mm`` given: h = mean_height_mm + scale · (data − mean(data)).

    The interpolant is ``scipy.interpolate.RectBivariateSpline`` (kx = ky = 3,
    s = 0); its derivatives are the gradient.  Outside ``extent_mm`` the border
    value is repeated (``height_range_mm`` rejects footprints that leave it).
    Files are read once: a cache keyed by path, mtime and size.

    Parameters
    ----------
    path : str
        ``.npy`` (2-D float array) or ``.exr`` (exactly one channel) file.
        Relative paths resolve against the working directory.
    extent_mm : (float, float, float, float)
        (x0, x1, y0, y1) of the sample grid (mm), increasing.
    mean_height_mm : float, optional
        Mean level (mm), > 0; default from the data, see above.
    scale : float, optional
        Factor applied to the data (dimensionless), finite and ≠ 0.
    """

    kind: ClassVar[str] = "heightmap"
    path: str
    extent_mm: tuple[float, float, float, float]
    mean_height_mm: float | None = None  # type: ignore[assignment]
    scale: float = 1.0
    _source: tuple[Any, ...] = field(init=False, repr=False, default=())
    _spline: RectBivariateSpline = field(init=False, repr=False, compare=False, default=None)
    _shape: tuple[int, int] = field(init=False, repr=False, compare=False, default=(0, 0))

    def __post_init__(self) -> None:
        if not isinstance(self.path, str | os.PathLike):
            raise ValueError(f"HeightMap.path={self.path!r} is invalid: must be a file path")
        object.__setattr__(self, "path", os.fspath(self.path))
        _extent_field(self)
        _real_field(self, "scale", "", nonzero=True)
        _real_field(self, "mean_height_mm", "mm", optional=True)
        if self.path.startswith(_MEMORY_PREFIX):
            if self.path not in _MEMORY_ARRAYS:
                raise ValueError(
                    f"HeightMap.path={self.path!r} is invalid: no such in-memory array"
                )
            data = _MEMORY_ARRAYS[self.path]
            source: tuple[Any, ...] = (self.path,)
        else:
            if not self.path.lower().endswith(_HEIGHTMAP_SUFFIXES):
                raise ValueError(
                    f"HeightMap.path={self.path!r} is invalid: must end in "
                    + " or ".join(_HEIGHTMAP_SUFFIXES)
                )
            source = _file_key("HeightMap", self.path)
            data = _read_height_file(*source)
        object.__setattr__(self, "_source", source)
        if data.ndim == 2 and data.size and np.all(np.isfinite(data)):
            mean = float(np.mean(data))
            if self.mean_height_mm is None:
                heights = self.scale * data
                object.__setattr__(self, "mean_height_mm", self.scale * mean)
            else:
                heights = self.mean_height_mm + self.scale * (data - mean)
        else:
            heights = data  # _set_data reports what is wrong with it
        self._set_data(heights)
        assert self.mean_height_mm is not None
        if not self.mean_height_mm > 0.0:
            raise ValueError(
                f"HeightMap.mean_height_mm={self.mean_height_mm!r} is out of range: must be > 0 mm"
                " (by default scale × the array mean; set it to lift the map above the pattern)"
            )

    @classmethod
    def from_array(
        cls,
        array: ArrayLike,
        extent_mm: tuple[float, float, float, float],
        *,
        mean_height_mm: float | None = None,
        scale: float = 1.0,
    ) -> HeightMap:
        """A height map from an in-memory array, writing no file.

        The array (same conventions as the file, row 0 = lowest y) is kept in a
        module-level registry under ``path = "<memory:SHA1>"``, so the result is
        still a frozen, hashable dataclass; such a path cannot be re-read by
        another process (save the array to ``.npy`` for scene files).
        """
        arr = np.array(array, dtype=np.float64)
        arr.setflags(write=False)
        digest = hashlib.sha1(arr.tobytes() + repr(arr.shape).encode()).hexdigest()
        key = f"{_MEMORY_PREFIX}{digest}>"
        _MEMORY_ARRAYS.setdefault(key, arr)
        return cls(key, extent_mm, mean_height_mm=mean_height_mm, scale=scale)

    @property
    def data_shape(self) -> tuple[int, int]:
        """(rows along y, columns along x) of the sample grid."""
        return self._shape


@dataclass(frozen=True)
class MeshSurface(_GriddedSurface):
    """A user triangle mesh, seen from above, turned into a :class:`HeightMap`-like surface.

    The mesh (any file ``trimesh.load`` reads: a watertight solid or an open
    surface, in mm, z up) is sampled by vertical rays from above at the nodes of
    a ``samples`` grid spanning ``extent_mm`` (first and last nodes on the
    borders); the highest hit is the height.  The grid is then interpolated by
    the same bicubic spline as :class:`HeightMap`.  ``mean_height_mm`` is the
    mean of the sampled heights.  Files are read once (cache keyed by path,
    mtime, size, extent and samples).

    Parameters
    ----------
    path : str
        Mesh file.
    extent_mm : (float, float, float, float)
        (x0, x1, y0, y1) of the sampling grid (mm), increasing.
    samples : (int, int), optional
        Number of rays along x and along y, each >= 4.

    Raises
    ------
    ValueError
        If the file is missing or unreadable, or a ray finds no surface (a hole).
    """

    kind: ClassVar[str] = "mesh"
    path: str
    extent_mm: tuple[float, float, float, float]
    samples: tuple[int, int] = (512, 512)
    _source: tuple[Any, ...] = field(init=False, repr=False, default=())
    _spline: RectBivariateSpline = field(init=False, repr=False, compare=False, default=None)
    _shape: tuple[int, int] = field(init=False, repr=False, compare=False, default=(0, 0))
    _mean: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.path, str | os.PathLike):
            raise ValueError(f"MeshSurface.path={self.path!r} is invalid: must be a file path")
        object.__setattr__(self, "path", os.fspath(self.path))
        _extent_field(self)
        try:
            samples = tuple(int(v) for v in self.samples)
            ok = len(samples) == 2 and all(
                float(v) == int(v) and not isinstance(v, bool) for v in self.samples
            )
        except (TypeError, ValueError):
            ok = False
        if not ok or min(samples) < _MIN_SPLINE_SAMPLES:
            raise ValueError(
                f"MeshSurface.samples={self.samples!r} is out of range: must be two integers "
                f">= {_MIN_SPLINE_SAMPLES} (rays along x, along y)"
            )
        object.__setattr__(self, "samples", samples)
        source = _file_key("MeshSurface", self.path)
        object.__setattr__(self, "_source", source)
        heights = _read_mesh_heights(*source, self.extent_mm, samples)
        self._set_data(heights)
        object.__setattr__(self, "_mean", float(np.mean(heights)))
        if not self._mean > 0.0:
            raise ValueError(
                f"MeshSurface.path={self.path!r} is invalid: mean height {self._mean:g} mm, "
                "must be > 0 mm (above the pattern plane)"
            )

    @property
    def mean_height_mm(self) -> float:
        """Mean of the sampled heights (mm)."""
        return self._mean


# --------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------

SURFACE_KINDS: dict[str, type[Surface]] = {
    cls.kind: cls
    for cls in (
        Flat,
        Cosine,
        SphericalCap,
        CylindricalConcave,
        CircularRipple,
        TwoSource,
        HeightMap,
        MeshSurface,
    )
}


def surface_from_config(kind: str, **fields: Any) -> Surface:
    """Build a surface from its scene-file form.

    Parameters
    ----------
    kind : str
        One of ``SURFACE_KINDS``.
    **fields
        The class's fields (lists are accepted for tuples, e.g. ``extent_mm``).
        ``flat`` also accepts ``height_mm`` for ``mean_height_mm``.

    Returns
    -------
    Surface

    Raises
    ------
    ValueError
        Unknown kind (listing the allowed ones), unknown or missing fields
        (listing the allowed ones), or a bad value.

    Examples
    --------
    >>> surface_from_config("flat", height_mm=20.0)
    Flat(mean_height_mm=20.0)
    """
    if kind not in SURFACE_KINDS:
        raise ValueError(
            f"surface kind={kind!r} is unknown: allowed kinds are " + ", ".join(SURFACE_KINDS)
        )
    cls = SURFACE_KINDS[kind]
    aliases: dict[str, str] = getattr(cls, "_aliases", {})
    for alias, target in aliases.items():
        if alias in fields:
            if target in fields:
                raise ValueError(
                    f"{cls.__name__}: give {target!r} or its alias {alias!r}, not both"
                )
            fields[target] = fields.pop(alias)
    init_fields = [f for f in dataclasses.fields(cls) if f.init]
    allowed = [f.name for f in init_fields]
    unknown = sorted(set(fields) - set(allowed))
    if unknown:
        raise ValueError(
            f"{cls.__name__} got unknown field(s) {', '.join(map(repr, unknown))}: allowed "
            f"fields are {', '.join(allowed + list(aliases))}"
        )
    missing = [
        f.name
        for f in init_fields
        if f.name not in fields
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ValueError(
            f"{cls.__name__} is missing field(s) {', '.join(map(repr, missing))}: required "
            f"fields are {', '.join(missing)}"
        )
    build: Callable[..., Surface] = cls
    return build(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
