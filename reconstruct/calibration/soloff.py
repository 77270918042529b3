r"""The Soloff polynomial mapping object → image (Soloff, Adrian & Liu 1997).

``SoloffMapping`` (Soloff, Adrian & Liu 1997): per image coordinate a
polynomial whose monomials ``x^a y^b z^c`` have ``a + b <= xy_order``,
``c <= z_order`` and ``a + b + c <= xy_order``. For the default cubic in x, y
these are the Soloff terms

* ``z_order = 2`` (three or more planes), 19 terms:
  1, x, y, z, x², xy, y², xz, yz, z², x³, x²y, xy², y³, x²z, xyz, y²z, xz², yz²;
* ``z_order = 1`` (two planes), 16 terms: the above without z², xz², yz².

The monomials are taken in coordinates normalised to [-1, 1] over the
calibrated volume (for conditioning); this set of monomials is closed under
shifts and scalings of each axis, so the normalisation does not change the
function space. The map is linear in z with two planes: valid between the
planes and a little outside, not far from them. Its ∂(u, v)/∂z is the chord
slope between the planes, whereas the perspective image moves on a curve:
at z = 0 the chord differs from the tangent by ``cos α · Δz / D`` relative
(0.11 % for 1.87 mm at 1600 mm, any α; measured 0.15 % with detection
noise at 20°). A dz from a Soloff-two-plane stereo solve carries that
relative error. ``z_order = 2`` (three planes) or the pinhole model remove
it (pinhole: 0.008 %).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fslab.reconstruct.calibration._common import CalibrationError, FloatArray, _points
from fslab.validate import field, integer, store

__all__ = ["SoloffMapping", "soloff_terms"]


def soloff_terms(xy_order: int = 3, z_order: int = 2) -> tuple[tuple[int, int, int], ...]:
    """Exponents ``(a, b, c)`` of the monomials ``x^a y^b z^c`` of a Soloff polynomial.

    Monomials with ``a + b <= xy_order``, ``c <= z_order``, ``a + b + c <= xy_order``,
    ordered by total degree, then by the power of z, then by decreasing power
    of x (Soloff's a0..a18 order for the cubic/quadratic-z case).

    Examples
    --------
    >>> len(soloff_terms(3, 2)), len(soloff_terms(3, 1))
    (19, 16)
    """
    out = [
        (a, d - a - c, c)
        for d in range(xy_order + 1)
        for c in range(min(z_order, d) + 1)
        for a in range(d - c, -1, -1)
    ]
    return tuple(out)


def _monomials(p: FloatArray, terms: Sequence[tuple[int, int, int]]) -> FloatArray:
    """Design matrix (N, T) of normalised points p (N, 3)."""
    return np.stack([p[:, 0] ** a * p[:, 1] ** b * p[:, 2] ** c for a, b, c in terms], axis=1)


def _dpow(x: FloatArray, k: int) -> FloatArray:
    """d/dx x^k."""
    return k * x ** (k - 1) if k > 0 else np.zeros_like(x)


@dataclass(frozen=True, eq=False)
class SoloffMapping:
    """Soloff polynomial mapping (see the module docstring for the terms).

    Parameters
    ----------
    xy_order : int
        Highest total power of x and y (1..5; Soloff: 3).
    z_order : int
        Highest power of z (0..xy_order; 1 for two planes, 2 for three or more).
    coefficients : ndarray, shape (T, 2)
        Coefficients of the terms of :func:`soloff_terms` for u and v (px),
        in normalised coordinates ``(xyz - offset_mm) / scale_mm``.
    offset_mm, scale_mm : ndarray, shape (3,)
        Normalisation (mm); ``scale_mm > 0``.
    z_range_mm : (float, float)
        Calibrated z range (mm); outside it the map is an extrapolation.
    image_size_px : (int, int) or None
        ``(width, height)`` of the calibration images.
    name : str
        Camera name.
    """

    xy_order: int
    z_order: int
    coefficients: FloatArray
    offset_mm: FloatArray
    scale_mm: FloatArray
    z_range_mm: tuple[float, float] = (0.0, 0.0)
    image_size_px: tuple[int, int] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        c = "SoloffMapping"
        xy = integer(field(self, "xy_order"), self.xy_order, ge=1, le=5)
        zo = integer(field(self, "z_order"), self.z_order, ge=0)
        if zo > xy:
            raise ValueError(f"{field(self, 'z_order')}={self.z_order!r} is out of range: must "
                             f"be 0..xy_order={xy}")
        n_terms = len(soloff_terms(xy, zo))
        coef = np.asarray(self.coefficients, dtype=np.float64)
        if coef.shape != (n_terms, 2) or not np.all(np.isfinite(coef)):
            raise ValueError(f"{c}.coefficients of shape {coef.shape}: allowed finite "
                             f"({n_terms}, 2) px for xy_order={self.xy_order}, "
                             f"z_order={self.z_order}")
        off = np.asarray(self.offset_mm, dtype=np.float64).reshape(-1)
        sc = np.asarray(self.scale_mm, dtype=np.float64).reshape(-1)
        if off.shape != (3,) or sc.shape != (3,) or not np.all(sc > 0):
            raise ValueError(f"{c}.offset_mm/scale_mm={off.tolist()}/{sc.tolist()}: allowed "
                             "three values each (mm), scale_mm > 0")
        store(self, "xy_order", xy)
        store(self, "z_order", zo)
        store(self, "coefficients", coef)
        store(self, "offset_mm", off)
        store(self, "scale_mm", sc)
        store(self, "z_range_mm", (float(self.z_range_mm[0]), float(self.z_range_mm[1])))
        if self.image_size_px is not None:
            store(self, "image_size_px", (int(self.image_size_px[0]), int(self.image_size_px[1])))

    @property
    def model(self) -> str:
        """``"soloff"``."""
        return "soloff"

    @property
    def terms(self) -> tuple[tuple[int, int, int], ...]:
        """Exponents (a, b, c) of the terms, in the order of :attr:`coefficients`."""
        return soloff_terms(self.xy_order, self.z_order)

    @classmethod
    def fit(
        cls,
        object_mm: ArrayLike,
        image_px: ArrayLike,
        *,
        xy_order: int = 3,
        z_order: int | None = None,
        image_size_px: tuple[int, int] | None = None,
        name: str = "",
    ) -> SoloffMapping:
        """Least-squares fit to matched points.

        Parameters
        ----------
        object_mm : array_like, shape (N, 3)
            Object points (mm) on two or more planes z = const.
        image_px : array_like, shape (N, 2)
            Their image positions (px).
        xy_order : int
            Power in x, y (Soloff: 3).
        z_order : int, optional
            Power in z; default ``min(2, planes - 1)``; at most ``planes - 1``.
        image_size_px : (int, int), optional
            ``(width, height)``, stored for reference.
        name : str
            Camera name.

        Raises
        ------
        CalibrationError
            Too few points or planes for the terms (rank-deficient fit).
        """
        obj = _points(object_mm, "object_mm")
        img = np.asarray(image_px, dtype=np.float64)
        if img.shape != (len(obj), 2):
            raise ValueError(f"image_px of shape {img.shape}: allowed ({len(obj)}, 2) px")
        n_planes = len(np.unique(np.round(obj[:, 2], 9)))
        zo = min(2, n_planes - 1) if z_order is None else z_order
        if not isinstance(zo, int | np.integer) or not 0 <= zo <= max(n_planes - 1, 0):
            raise CalibrationError(f"SoloffMapping.fit: z_order={z_order!r} needs at least "
                                   f"{int(zo) + 1} target planes, got {n_planes}")
        terms = soloff_terms(xy_order, int(zo))
        lo, hi = obj.min(axis=0), obj.max(axis=0)
        offset = 0.5 * (lo + hi)
        scale = np.where(hi - lo > 0, 0.5 * (hi - lo), 1.0)
        a = _monomials((obj - offset) / scale, terms)
        if len(obj) < len(terms) or np.linalg.matrix_rank(a) < len(terms):
            raise CalibrationError(f"SoloffMapping.fit: {len(obj)} points on {n_planes} planes "
                                   f"cannot determine the {len(terms)} terms (xy_order="
                                   f"{xy_order}, z_order={zo}): more dots or planes needed")
        coef = np.asarray(np.linalg.lstsq(a, img, rcond=None)[0], dtype=np.float64)
        return cls(xy_order=xy_order, z_order=int(zo), coefficients=coef, offset_mm=offset,
                   scale_mm=scale, z_range_mm=(float(lo[2]), float(hi[2])),
                   image_size_px=image_size_px, name=name)

    def project(self, xyz_mm: ArrayLike) -> FloatArray:
        """Image positions, shape (N, 2) px, of object points (N, 3) mm."""
        p = (_points(xyz_mm) - self.offset_mm) / self.scale_mm
        return np.asarray(_monomials(p, self.terms) @ self.coefficients)

    def jacobian(self, xyz_mm: ArrayLike) -> FloatArray:
        """``∂(u, v)/∂(x, y, z)``, shape (N, 2, 3), px/mm (analytic)."""
        p = (_points(xyz_mm) - self.offset_mm) / self.scale_mm
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        terms = self.terms
        dx = np.stack([_dpow(x, a) * y**b * z**c for a, b, c in terms], axis=1)
        dy = np.stack([x**a * _dpow(y, b) * z**c for a, b, c in terms], axis=1)
        dz = np.stack([x**a * y**b * _dpow(z, c) for a, b, c in terms], axis=1)
        cols = [d @ self.coefficients / s for d, s in zip((dx, dy, dz), self.scale_mm,
                                                           strict=True)]
        return np.stack(cols, axis=2)  # (N, 2, 3)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {
            "model": "soloff",
            "name": self.name,
            "xy_order": self.xy_order,
            "z_order": self.z_order,
            "terms": [list(t) for t in self.terms],
            "coefficients_px": self.coefficients.tolist(),
            "offset_mm": self.offset_mm.tolist(),
            "scale_mm": self.scale_mm.tolist(),
            "z_range_mm": list(self.z_range_mm),
            "image_size_px": None if self.image_size_px is None else list(self.image_size_px),
            "normalisation": "monomials of (xyz - offset_mm) / scale_mm",
        }

