"""The interface base class :class:`Surface` and the numeric helpers its kinds share.

A surface is a height field ``z = h(x, y)`` over the pattern plane (z up, the
pattern plane at z = 0, the origin at the centre of the field of view, lengths
in millimetres, angles in degrees); see :mod:`fslab.render.surfaces` for the
kinds.  Pure numpy/scipy; nothing here imports Mitsuba.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

__all__ = ["FloatArray", "Surface"]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# numeric helpers
# --------------------------------------------------------------------------------------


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

    @property
    def evolves(self) -> bool:
        """Whether the surface changes in time (it has a ``time_s`` field)."""
        return any(f.name == "time_s" for f in dataclasses.fields(self))

    def at_time(self, time_s: float) -> Surface:
        """The same surface at time ``time_s`` (s).

        Raises
        ------
        ValueError
            If the surface does not change in time (one line naming its kind).
        """
        if not self.evolves:
            raise ValueError(f"interface kind {self.kind!r} does not change in time: a time "
                             "series needs one that does (travelling_cosine, expanding_ripple)")
        return dataclasses.replace(self, time_s=time_s)  # type: ignore[call-arg]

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

