r"""Camera calibration from dot-target images: mapping functions object → image.

Pure numpy/scipy/OpenCV (never Mitsuba or :mod:`fslab.render`): it calibrates real
cameras the same way as rendered ones. The thesis (sec. 3.1.2) calibrates each
Stereo-PIV camera from images of a dot target at z = 0 and at z = Δz (a
1.87 mm shift plate); here the grid is indexed automatically from the
target's marker dots (:mod:`fslab.reconstruct._dots`), no clicking.

Conventions
-----------
* Object ``(x, y, z)`` in mm, z up, the target's origin dot at (0, 0, 0), +x
  toward its +x marker dot, second plane at ``z = shift_mm``.
* Image ``(u, v)`` in px = (column, row), the centre of the top-left pixel at
  (0, 0) (as :class:`fslab.camera.PinholeCamera` and OpenCV).
* Every mapping has ``project(xyz_mm) -> uv_px`` ((N, 3) → (N, 2)) and
  ``jacobian(xyz_mm)`` ((N, 3) → (N, 2, 3), ``J[n, a, b] = ∂uv_a / ∂xyz_b``
  in px/mm): the gradient ∇F of the thesis's stereo system (fig. 3.3).

Models
------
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

``PinholeMapping``: a DLT on the non-coplanar 3-D points of the planes for K,
R, t (``cv2.decomposeProjectionMatrix``), refined by ``cv2.calibrateCamera``
with ``CALIB_USE_INTRINSIC_GUESS`` (one view of all 3-D points; lens
distortion k1, k2, p1, p2, k3 optional, off by default since a rendered
pinhole has none). Convertible to :class:`fslab.camera.PinholeCamera`.
With a thin target volume (Δz = 1.87 mm at 1600 mm) the camera's distance
along its viewing axis (and with it the focal length, which scales with it)
is determined only through the tiny parallax between the planes, so it is
uncertain by orders of magnitude more than across the axis;
:attr:`CalibrationResult.parameter_std` gives the standard deviations from
the fit's covariance. The *mapping* itself is well determined in the
calibrated volume regardless.

``ExactMapping``: the manifest's exact camera (no calibration error), to
separate calibration error from method error.

Using a mapping on the object grid (stereo solve)
-------------------------------------------------
>>> xyz = np.column_stack([xg.ravel(), yg.ravel(), np.zeros(xg.size)])  # doctest: +SKIP
>>> uv = mapping.project(xyz)       # (N, 2): where to sample the PIV field   # doctest: +SKIP
>>> grad = mapping.jacobian(xyz)    # (N, 2, 3) px/mm: d(u, v)/d(x, y, z)    # doctest: +SKIP

What the checks cannot see
--------------------------
Plane images from two cameras at ±α of a symmetric target look alike up to
the keystone: mixing them leaves a DLT residual of only ~0.07 px (192 px
scene), below ``max_consistency_px``. Images from cameras at different
|α| (e.g. the vertical and a tilted one) and swapped planes are caught.
"""

from __future__ import annotations

import math
from collections.abc import Mapping as MappingABC
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.camera import PinholeCamera
from fslab.reconstruct._dots import (
    CalibrationError,
    DotDetection,
    Dots,
    GridMatch,
    TargetSpec,
    ThresholdMethod,
    _normalise,
    detect_dots,
    index_grid,
)

if TYPE_CHECKING:
    from fslab.rundir import Run

__all__ = [
    "CalibrationError",
    "CalibrationModel",
    "CalibrationOptions",
    "CalibrationResult",
    "DotDetection",
    "Dots",
    "ExactMapping",
    "GridMatch",
    "Mapping",
    "MappingModel",
    "PinholeMapping",
    "PlaneFit",
    "SoloffMapping",
    "TargetSpec",
    "ThresholdMethod",
    "calibrate_camera",
    "calibrate_planes",
    "calibrate_run",
    "detect_dots",
    "dlt_camera",
    "image_to_object",
    "index_grid",
    "local_scale_mm_per_px",
    "mapping_from_dict",
    "soloff_terms",
]

FloatArray = NDArray[np.float64]
CalibrationModel = Literal["soloff", "pinhole"]
MappingModel = Literal["soloff", "pinhole", "exact"]


def _points(xyz_mm: ArrayLike, name: str = "xyz_mm") -> FloatArray:
    p = np.asarray(xyz_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} of shape {p.shape}: allowed (N, 3) object points (mm)")
    return p


# ----------------------------------------------------------------------------- protocol


@runtime_checkable
class Mapping(Protocol):
    """A camera's mapping function from object space to the image."""

    @property
    def model(self) -> str:
        """``"soloff"``, ``"pinhole"`` or ``"exact"``."""
        ...

    def project(self, xyz_mm: ArrayLike) -> FloatArray:
        """Image positions (N, 2) px of object points (N, 3) mm."""
        ...

    def jacobian(self, xyz_mm: ArrayLike) -> FloatArray:
        """``∂(u, v)/∂(x, y, z)`` at object points (N, 3) mm, shape (N, 2, 3), px/mm."""
        ...

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description; :func:`mapping_from_dict` inverts it."""
        ...


# ----------------------------------------------------------------------------- Soloff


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
        if isinstance(self.xy_order, bool) or not isinstance(self.xy_order, int | np.integer) \
                or not 1 <= self.xy_order <= 5:
            raise ValueError(f"{c}.xy_order={self.xy_order!r} is out of range: allowed 1..5")
        if isinstance(self.z_order, bool) or not isinstance(self.z_order, int | np.integer) \
                or not 0 <= self.z_order <= self.xy_order:
            raise ValueError(f"{c}.z_order={self.z_order!r} is out of range: allowed "
                             f"0..xy_order={self.xy_order}")
        n_terms = len(soloff_terms(int(self.xy_order), int(self.z_order)))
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
        object.__setattr__(self, "xy_order", int(self.xy_order))
        object.__setattr__(self, "z_order", int(self.z_order))
        object.__setattr__(self, "coefficients", coef)
        object.__setattr__(self, "offset_mm", off)
        object.__setattr__(self, "scale_mm", sc)
        object.__setattr__(self, "z_range_mm", (float(self.z_range_mm[0]),
                                                float(self.z_range_mm[1])))
        if self.image_size_px is not None:
            object.__setattr__(self, "image_size_px", (int(self.image_size_px[0]),
                                                       int(self.image_size_px[1])))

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


# ----------------------------------------------------------------------------- pinhole


def _pinhole_jacobian(cam: PinholeCamera, p: FloatArray) -> FloatArray:
    """Analytic ∂(u, v)/∂X of an undistorted pinhole, (N, 2, 3)."""
    r = cam.rotation
    xc = (p - cam.centre_mm) @ r.T
    zc = xc[:, 2:3]
    du = cam.fx_px * (r[0][None, :] / zc - xc[:, 0:1] * r[2][None, :] / zc**2)
    dv = cam.fy_px * (r[1][None, :] / zc - xc[:, 1:2] * r[2][None, :] / zc**2)
    return np.stack([du, dv], axis=1)


def _distort(xn: FloatArray, yn: FloatArray, d: FloatArray) -> tuple[FloatArray, ...]:
    """OpenCV distortion (k1, k2, p1, p2, k3) of normalised coordinates and its 2x2 jacobian."""
    k1, k2, p1, p2, k3 = d
    r2 = xn * xn + yn * yn
    rad = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    drad = k1 + 2 * k2 * r2 + 3 * k3 * r2**2  # d rad / d r2
    xd = xn * rad + 2 * p1 * xn * yn + p2 * (r2 + 2 * xn * xn)
    yd = yn * rad + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xn * yn
    dxx = rad + xn * drad * 2 * xn + 2 * p1 * yn + p2 * 6 * xn
    dxy = xn * drad * 2 * yn + 2 * p1 * xn + p2 * 2 * yn
    dyx = yn * drad * 2 * xn + p1 * 2 * xn + 2 * p2 * yn
    dyy = rad + yn * drad * 2 * yn + p1 * 6 * yn + 2 * p2 * xn
    return xd, yd, dxx, dxy, dyx, dyy


@dataclass(frozen=True, eq=False)
class PinholeMapping:
    """Pinhole camera (K, R, C) with optional OpenCV lens distortion.

    Parameters
    ----------
    camera : PinholeCamera
        Intrinsics and pose (world mm, OpenCV pixel convention).
    distortion : ndarray, shape (5,)
        OpenCV ``(k1, k2, p1, p2, k3)``; zeros: none.
    """

    camera: PinholeCamera
    distortion: FloatArray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        if not isinstance(self.camera, PinholeCamera):
            raise ValueError(f"PinholeMapping.camera={self.camera!r}: allowed a PinholeCamera")
        d = np.asarray(self.distortion, dtype=np.float64).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise ValueError(f"PinholeMapping.distortion={d.tolist()}: allowed five finite "
                             "values (k1, k2, p1, p2, k3)")
        object.__setattr__(self, "distortion", d)

    @property
    def model(self) -> str:
        """``"pinhole"``."""
        return "pinhole"

    @property
    def has_distortion(self) -> bool:
        """Whether any distortion coefficient is non-zero."""
        return bool(np.any(self.distortion != 0))

    @classmethod
    def fit(
        cls,
        object_mm: ArrayLike,
        image_px: ArrayLike,
        *,
        image_size_px: tuple[int, int],
        distortion: bool = False,
        fix_aspect_ratio: bool = False,
        fix_principal_point: bool = False,
        name: str = "",
    ) -> PinholeMapping:
        """DLT initialisation, then ``cv2.calibrateCamera`` on all points as one view.

        A DLT principal point outside the image (possible for a narrow field,
        where it trades against the rotation) is replaced by the image centre
        and the pose re-estimated with ``cv2.solvePnP`` before the refinement.

        Parameters
        ----------
        object_mm : array_like, shape (N, 3)
            Object points (mm), not all coplanar (two or more planes).
        image_px : array_like, shape (N, 2)
            Image positions (px).
        image_size_px : (int, int)
            ``(width, height)`` of the images (px).
        distortion : bool
            Fit k1, k2, p1, p2, k3 (default: none).
        fix_aspect_ratio : bool
            Keep fx = fy (square pixels).
        fix_principal_point : bool
            Keep the principal point at the image centre ``((W-1)/2, (H-1)/2)``.
        name : str
            Camera name.

        Raises
        ------
        CalibrationError
            Coplanar or too few points, or no camera in front of them.
        """
        import cv2

        obj = _points(object_mm, "object_mm")
        img = np.asarray(image_px, dtype=np.float64)
        if img.shape != (len(obj), 2):
            raise ValueError(f"image_px of shape {img.shape}: allowed ({len(obj)}, 2) px")
        w, h = int(image_size_px[0]), int(image_size_px[1])
        init = dlt_camera(obj, img, image_size_px=(w, h), name=name)
        k = init.intrinsics.copy()
        k[0, 1] = 0.0
        if fix_aspect_ratio:
            k[0, 0] = k[1, 1] = 0.5 * (k[0, 0] + k[1, 1])
        outside = not (0 <= k[0, 2] <= w - 1 and 0 <= k[1, 2] <= h - 1)
        if fix_principal_point or outside:
            # OpenCV needs the principal point inside the image; with a narrow field of
            # view the DLT's is poorly determined (traded against the rotation).
            k[0, 2], k[1, 2] = (w - 1) / 2, (h - 1) / 2
        flags = cv2.CALIB_USE_INTRINSIC_GUESS
        if fix_aspect_ratio:
            flags |= cv2.CALIB_FIX_ASPECT_RATIO
        if fix_principal_point:
            flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
        if not distortion:
            flags |= (cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3
                      | cv2.CALIB_ZERO_TANGENT_DIST)
        # Work in a frame at the centroid of the points, turned by the DLT rotation R0 so
        # that the rotation to refine is near identity (float32 inside OpenCV; a rotation
        # vector near pi, e.g. a camera looking down, is badly conditioned).
        centroid = obj.mean(axis=0)
        r0 = init.rotation
        op = ((obj - centroid) @ r0.T).astype(np.float32).reshape(-1, 1, 3)
        ip = img.astype(np.float32).reshape(-1, 1, 2)
        rvec0 = np.zeros((3, 1))
        tvec0 = -r0 @ (init.centre_mm - centroid)
        tvec0 = tvec0.reshape(3, 1)
        try:
            if outside:
                _, rv, tv = cv2.solvePnP(op, ip, k, np.zeros(5), rvec0, tvec0,
                                         useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
                rvec0 = np.asarray(rv, dtype=np.float64)
                tvec0 = np.asarray(tv, dtype=np.float64)
            criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-15)
            _, k_out, d_out, rvecs, tvecs = cv2.calibrateCamera(
                [op], [ip], (w, h), k, np.zeros(5), rvecs=[rvec0], tvecs=[tvec0],
                flags=flags | cv2.CALIB_USE_EXTRINSIC_GUESS, criteria=criteria)
        except cv2.error as exc:
            msg = str(exc).strip().splitlines()[-1]
            raise CalibrationError(f"PinholeMapping.fit: OpenCV failed: {msg}") from None
        rot_local, _ = cv2.Rodrigues(rvecs[0])
        rot = rot_local @ r0
        centre = -rot.T @ np.asarray(tvecs[0], dtype=np.float64).reshape(3) + centroid
        cam = PinholeCamera(name=name, width_px=w, height_px=h, fx_px=float(k_out[0, 0]),
                            fy_px=float(k_out[1, 1]), cx_px=float(k_out[0, 2]),
                            cy_px=float(k_out[1, 2]), rotation=_orthonormal(rot),
                            centre_mm=centre)
        dist = np.asarray(d_out, dtype=np.float64).reshape(-1)[:5]
        return cls(camera=cam, distortion=dist if distortion else np.zeros(5))

    def project(self, xyz_mm: ArrayLike) -> FloatArray:
        """Image positions, shape (N, 2) px, of object points (N, 3) mm."""
        p = _points(xyz_mm)
        if not self.has_distortion:
            return self.camera.project(p)
        c = self.camera
        xc = (p - c.centre_mm) @ c.rotation.T
        xd, yd, *_ = _distort(xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2], self.distortion)
        return np.stack([c.fx_px * xd + c.cx_px, c.fy_px * yd + c.cy_px], axis=1)

    def jacobian(self, xyz_mm: ArrayLike) -> FloatArray:
        """``∂(u, v)/∂(x, y, z)``, shape (N, 2, 3), px/mm (analytic)."""
        p = _points(xyz_mm)
        c = self.camera
        if not self.has_distortion:
            return _pinhole_jacobian(c, p)
        r = c.rotation
        xc = (p - c.centre_mm) @ r.T
        zc = xc[:, 2:3]
        dxn = r[0][None, :] / zc - xc[:, 0:1] * r[2][None, :] / zc**2
        dyn = r[1][None, :] / zc - xc[:, 1:2] * r[2][None, :] / zc**2
        _, _, dxx, dxy, dyx, dyy = _distort(xc[:, 0] / xc[:, 2], xc[:, 1] / xc[:, 2],
                                            self.distortion)
        du = c.fx_px * (dxx[:, None] * dxn + dxy[:, None] * dyn)
        dv = c.fy_px * (dyx[:, None] * dxn + dyy[:, None] * dyn)
        return np.stack([du, dv], axis=1)

    def to_camera(self) -> PinholeCamera:
        """The fitted camera (ignores distortion; check :attr:`has_distortion`)."""
        return self.camera

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"model": "pinhole", "camera": self.camera.to_dict(),
                "distortion_k1_k2_p1_p2_k3": self.distortion.tolist()}


def _orthonormal(r: FloatArray) -> FloatArray:
    u, _, vt = np.linalg.svd(np.asarray(r, dtype=np.float64))
    return np.asarray(u @ vt)


def _dlt(obj: FloatArray, img: FloatArray) -> FloatArray:
    """Normalised DLT projection matrix P (3, 4), sign chosen so that depths are positive."""
    n = len(obj)
    m3 = obj.mean(axis=0)
    s3 = math.sqrt(3.0) / max(float(np.mean(np.linalg.norm(obj - m3, axis=1))), 1e-12)
    t3 = np.diag([s3, s3, s3, 1.0])
    t3[:3, 3] = -s3 * m3
    t2, b = _normalise(img)
    a = np.column_stack([(obj - m3) * s3, np.ones(n)])
    m = np.zeros((2 * n, 12))
    m[0::2, 0:4] = a
    m[0::2, 8:12] = -b[:, :1] * a
    m[1::2, 4:8] = a
    m[1::2, 8:12] = -b[:, 1:2] * a
    _, _, vt = np.linalg.svd(m, full_matrices=False)
    pn = vt[-1].reshape(3, 4)
    p = np.linalg.solve(t2, pn @ t3)
    depth = np.column_stack([obj, np.ones(n)]) @ p[2]
    if np.median(depth) < 0:
        p = -p
    return np.asarray(p / np.linalg.norm(p[2, :3]))


def dlt_camera(
    object_mm: ArrayLike, image_px: ArrayLike, *, image_size_px: tuple[int, int], name: str = ""
) -> PinholeCamera:
    """Pinhole camera from a linear DLT on non-coplanar points (no refinement).

    Parameters
    ----------
    object_mm : array_like, shape (N, 3)
        N >= 6 object points (mm), not all on one plane.
    image_px : array_like, shape (N, 2)
        Image positions (px).
    image_size_px : (int, int)
        ``(width, height)``.
    name : str
        Camera name.

    Raises
    ------
    CalibrationError
        Too few or coplanar points, or a projection matrix that is no camera
        seeing the points from the front (e.g. plane images swapped or from
        different cameras).
    """
    import cv2

    obj = _points(object_mm, "object_mm")
    img = np.asarray(image_px, dtype=np.float64)
    if len(obj) < 6:
        raise CalibrationError(f"dlt_camera: {len(obj)} points; need >= 6 non-coplanar points")
    centred = obj - obj.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[2] <= 1e-9 * sv[0]:
        raise CalibrationError("dlt_camera: the object points are coplanar: a pinhole fit needs "
                               "two or more target planes")
    p = _dlt(obj, img)
    if np.linalg.det(p[:, :3]) <= 0:
        raise CalibrationError("dlt_camera: the points fit no camera that sees the target's "
                               "front (mirrored geometry): images from different cameras, "
                               "planes swapped, wrong shift sign, or a mirrored image?")
    k, r, c_h, *_ = cv2.decomposeProjectionMatrix(p)
    k = np.asarray(k, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    sign = np.diag(np.sign(np.diag(k)))
    k, r = k @ sign, sign @ r
    k = k / k[2, 2]
    c = np.asarray(c_h, dtype=np.float64).reshape(4)
    centre = c[:3] / c[3]
    if np.linalg.det(r) < 0 or k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CalibrationError("dlt_camera: the projection matrix does not decompose into a "
                               "proper camera")
    return PinholeCamera(name=name, width_px=int(image_size_px[0]),
                         height_px=int(image_size_px[1]), fx_px=float(k[0, 0]),
                         fy_px=float(k[1, 1]), cx_px=float(k[0, 2]), cy_px=float(k[1, 2]),
                         rotation=_orthonormal(r), centre_mm=centre)


def _pinhole_std(mapping: PinholeMapping, obj: FloatArray, img: FloatArray,
                 *, fixed: Sequence[str] = ()) -> dict[str, Any]:
    """Standard deviations of the pinhole parameters from the fit covariance.

    Parameters (fx, fy, cx, cy, small rotation, centre) are perturbed by
    central differences of the reprojection; ``σ² = SSR / (2N - p)``. Lens
    distortion, if fitted, is held at its values (its correlation with the
    intrinsics is not included).
    """
    import cv2

    cam = mapping.camera
    # The rotation is perturbed as R = Rodrigues(w) @ R_fit with w = 0 at the solution.
    base = np.concatenate([[cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px], np.zeros(3),
                           cam.centre_mm])
    names = ["fx_px", "fy_px", "cx_px", "cy_px", "r0", "r1", "r2", "cx_mm", "cy_mm", "cz_mm"]
    free = np.array([nm not in fixed for nm in names])
    if "aspect" in fixed:
        free[1] = False

    def proj(q: FloatArray) -> FloatArray:
        fx = q[0]
        fy = q[0] * cam.fy_px / cam.fx_px if "aspect" in fixed else q[1]
        rot = cv2.Rodrigues(q[4:7].reshape(3, 1))[0] @ cam.rotation
        c = PinholeCamera(name="", width_px=cam.width_px, height_px=cam.height_px, fx_px=fx,
                          fy_px=fy, cx_px=q[2], cy_px=q[3], rotation=_orthonormal(rot),
                          centre_mm=q[7:10])
        return PinholeMapping(c, mapping.distortion).project(obj).ravel()

    steps = np.array([1e-3 * cam.fx_px, 1e-3 * cam.fy_px, 1e-2, 1e-2, 1e-6, 1e-6, 1e-6,
                      1e-3, 1e-3, 1e-3])
    jac = np.zeros((2 * len(obj), len(base)))
    for i in np.nonzero(free)[0]:
        dq = np.zeros_like(base)
        dq[i] = steps[i]
        jac[:, i] = (proj(base + dq) - proj(base - dq)) / (2 * steps[i])
    resid = img.ravel() - proj(base)
    jf = jac[:, free]
    dof = max(len(resid) - jf.shape[1], 1)
    sigma2 = float(resid @ resid) / dof
    cov = np.full((len(base), len(base)), np.nan)
    col = np.linalg.norm(jf, axis=0)
    col[col == 0] = 1.0
    js = jf / col  # column scaling: the normal matrix is ill-conditioned (f vs distance)
    cov[np.ix_(free, free)] = sigma2 * np.linalg.inv(js.T @ js) / np.outer(col, col)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    cov_c = cov[7:10, 7:10]
    axis = cam.rotation[2]
    perp = np.eye(3) - np.outer(axis, axis)
    across = float(np.sqrt(max(float(np.linalg.eigvalsh(perp @ cov_c @ perp).max()), 0.0)))
    return {
        "fx_px": float(std[0]),
        "fy_px": float(std[1]) if free[1] else float(std[0]) * cam.fy_px / cam.fx_px,
        "cx_px": float(std[2]), "cy_px": float(std[3]),
        "rotation_deg": np.degrees(std[4:7]),
        "centre_mm": std[7:10],
        "centre_along_axis_mm": float(math.sqrt(max(float(axis @ cov_c @ axis), 0.0))),
        "centre_across_axis_mm": across,
        "sigma_px": math.sqrt(sigma2),
    }


# ----------------------------------------------------------------------------- exact


@dataclass(frozen=True, eq=False)
class ExactMapping:
    """The exact camera of a run's manifest (no calibration error).

    Parameters
    ----------
    camera : PinholeCamera
    """

    camera: PinholeCamera

    def __post_init__(self) -> None:
        if not isinstance(self.camera, PinholeCamera):
            raise ValueError(f"ExactMapping.camera={self.camera!r}: allowed a PinholeCamera")

    @property
    def model(self) -> str:
        """``"exact"``."""
        return "exact"

    def project(self, xyz_mm: ArrayLike) -> FloatArray:
        """Image positions, shape (N, 2) px, of object points (N, 3) mm."""
        return self.camera.project(_points(xyz_mm))

    def jacobian(self, xyz_mm: ArrayLike) -> FloatArray:
        """``∂(u, v)/∂(x, y, z)``, shape (N, 2, 3), px/mm (analytic)."""
        return _pinhole_jacobian(self.camera, _points(xyz_mm))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {"model": "exact", "camera": self.camera.to_dict()}


def mapping_from_dict(data: MappingABC[str, Any]) -> SoloffMapping | PinholeMapping | ExactMapping:
    """Inverse of the mappings' ``to_dict``.

    Raises
    ------
    ValueError
        Unknown ``model``.
    """
    model = data.get("model")
    if model == "soloff":
        size = data.get("image_size_px")
        return SoloffMapping(
            xy_order=int(data["xy_order"]), z_order=int(data["z_order"]),
            coefficients=np.asarray(data["coefficients_px"], dtype=np.float64),
            offset_mm=np.asarray(data["offset_mm"]), scale_mm=np.asarray(data["scale_mm"]),
            z_range_mm=(float(data["z_range_mm"][0]), float(data["z_range_mm"][1])),
            image_size_px=None if size is None else (int(size[0]), int(size[1])),
            name=str(data.get("name", "")),
        )
    if model == "pinhole":
        return PinholeMapping(PinholeCamera.from_dict(data["camera"]),
                              np.asarray(data.get("distortion_k1_k2_p1_p2_k3", np.zeros(5))))
    if model == "exact":
        return ExactMapping(PinholeCamera.from_dict(data["camera"]))
    raise ValueError(f"mapping model={model!r} is unknown: allowed 'soloff', 'pinhole', 'exact'")


# ----------------------------------------------------------------------------- helpers


def image_to_object(
    mapping: Mapping,
    uv_px: ArrayLike,
    *,
    z_mm: float | ArrayLike = 0.0,
    tol_px: float = 1e-9,
    max_iter: int = 30,
) -> FloatArray:
    """Invert a mapping on the plane(s) ``z = z_mm``: the (x, y) that project to ``uv_px``.

    Newton's method on (x, y) with the mapping's jacobian, started from its
    linearisation at (0, 0, z).

    Parameters
    ----------
    mapping : Mapping
    uv_px : array_like, shape (N, 2)
        Image positions (px).
    z_mm : float or array_like, shape (N,)
        Plane height(s) (mm).
    tol_px : float
        Stop when every point reprojects within this (px).
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    ndarray, shape (N, 2)
        ``(x, y)`` in mm (NaN where Newton did not converge).
    """
    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    n = len(uv)
    z = np.broadcast_to(np.asarray(z_mm, dtype=np.float64), (n,)).copy()
    p0 = np.column_stack([np.zeros(n), np.zeros(n), z])
    j0 = mapping.jacobian(p0)[:, :, :2]
    xy = np.linalg.solve(j0, (uv - mapping.project(p0))[:, :, None])[:, :, 0]
    for _ in range(max_iter):
        p = np.column_stack([xy, z])
        r = uv - mapping.project(p)
        err = np.linalg.norm(r, axis=1)
        if np.all(err <= tol_px):
            break
        jac = mapping.jacobian(p)[:, :, :2]
        xy = xy + np.linalg.solve(jac, r[:, :, None])[:, :, 0]
    p = np.column_stack([xy, z])
    err = np.linalg.norm(uv - mapping.project(p), axis=1)
    out = np.array(xy, dtype=np.float64)
    out[~(err <= max(tol_px, 1e-6))] = np.nan
    return out


def local_scale_mm_per_px(mapping: Mapping, xyz_mm: ArrayLike) -> FloatArray:
    """Local object scale ``1 / sqrt(|det ∂(u, v)/∂(x, y)|)`` (mm/px), shape (N,).

    The mm/px relation of the thesis's FS-SS (sec. 5.2.1) at each point.
    """
    jac = mapping.jacobian(xyz_mm)[:, :, :2]
    return np.asarray(1.0 / np.sqrt(np.abs(np.linalg.det(jac))), dtype=np.float64)


# ----------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of :func:`calibrate_planes` beyond the model.

    Parameters
    ----------
    detection : DotDetection
        Dot detection settings.
    search_fraction : float
        Lattice search radius as a fraction of the local step (0.05..0.5).
    min_dots : int
        Fewest indexed dots per plane (>= 4).
    xy_order : int
        Soloff: power in x, y (1..5; 3).
    z_order : int or None
        Soloff: power in z (None: ``min(2, planes - 1)``).
    distortion : bool
        Pinhole: fit k1, k2, p1, p2, k3.
    fix_aspect_ratio, fix_principal_point : bool
        Pinhole: keep fx = fy; keep the principal point at the image centre.
    max_consistency_px : float
        Largest RMS residual (px, > 0) of a linear pinhole (DLT) fit to all
        planes together; beyond it the plane images cannot come from one
        camera (wrong image, moved camera, wrong z). Lens distortion raises
        this residual: increase it for strongly distorting lenses.
    max_residual_px : float
        Largest RMS reprojection residual (px, > 0) of the fitted model.
    mirrored : bool
        Images are mirrored (see :func:`index_grid`).
    """

    detection: DotDetection = field(default_factory=DotDetection)
    search_fraction: float = 0.35
    min_dots: int = 9
    xy_order: int = 3
    z_order: int | None = None
    distortion: bool = False
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    max_consistency_px: float = 3.0
    max_residual_px: float = 1.0
    mirrored: bool = False

    def __post_init__(self) -> None:
        c = "CalibrationOptions"
        if not isinstance(self.detection, DotDetection):
            raise ValueError(f"{c}.detection={self.detection!r}: allowed a DotDetection")
        if not (isinstance(self.search_fraction, int | float)
                and 0.05 <= self.search_fraction <= 0.5):
            raise ValueError(f"{c}.search_fraction={self.search_fraction!r} is out of range: "
                             "allowed 0.05..0.5 (fraction of the lattice step)")
        if isinstance(self.min_dots, bool) or not isinstance(self.min_dots, int) \
                or self.min_dots < 4:
            raise ValueError(f"{c}.min_dots={self.min_dots!r} is out of range: allowed "
                             "integers >= 4")
        if isinstance(self.xy_order, bool) or not isinstance(self.xy_order, int) \
                or not 1 <= self.xy_order <= 5:
            raise ValueError(f"{c}.xy_order={self.xy_order!r} is out of range: allowed 1..5")
        if self.z_order is not None and (isinstance(self.z_order, bool)
                                         or not isinstance(self.z_order, int)
                                         or not 0 <= self.z_order <= self.xy_order):
            raise ValueError(f"{c}.z_order={self.z_order!r} is out of range: allowed None or "
                             f"0..xy_order={self.xy_order}")
        for name in ("max_consistency_px", "max_residual_px"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ValueError(f"{c}.{name}={v!r} is out of range: allowed > 0 (px)")
        for name in ("distortion", "fix_aspect_ratio", "fix_principal_point", "mirrored"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{c}.{name}={getattr(self, name)!r}: allowed True or False")


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """One target plane of a calibration.

    Attributes
    ----------
    z_mm : float
        Height of the plane (mm).
    match : GridMatch
        Indexed dots (image px, lattice indices, object mm).
    residual_px : ndarray, shape (N, 2)
        Image position minus the mapping's projection (px).
    """

    z_mm: float
    match: GridMatch
    residual_px: FloatArray

    @property
    def object_xyz_mm(self) -> FloatArray:
        """Object points (N, 3) mm."""
        return self.match.object_xyz_mm(self.z_mm)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibrated camera.

    Attributes
    ----------
    mapping : Mapping
        Object → image mapping (use ``mapping.project`` / ``mapping.jacobian``).
    planes : tuple of PlaneFit
        Per target plane: matched points and residuals (empty for "exact").
    residual_rms_px, residual_max_px : float
        Reprojection residual over all points (px; NaN for "exact").
    consistency_rms_px : float
        RMS residual of the linear DLT pinhole fit to all planes (px; NaN
        for "exact"): a model-free check that the planes belong together.
    parameter_std : dict
        Pinhole only: standard deviations (``fx_px``, ``fy_px``, ``cx_px``,
        ``cy_px``, ``rotation_deg`` (3,), ``centre_mm`` (3,),
        ``centre_along_axis_mm`` (along the viewing axis),
        ``centre_across_axis_mm`` (largest across it), ``sigma_px`` (per
        coordinate)) from the fit covariance; a fixed principal point has NaN
        and a fixed aspect ratio gives ``fy_px = fx_px * fy / fx``.
    """

    mapping: Mapping
    planes: tuple[PlaneFit, ...] = ()
    residual_rms_px: float = math.nan
    residual_max_px: float = math.nan
    consistency_rms_px: float = math.nan
    parameter_std: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.mapping, Mapping):
            raise ValueError(f"CalibrationResult.mapping={self.mapping!r}: allowed a Mapping")
        object.__setattr__(self, "planes", tuple(self.planes))

    @property
    def model(self) -> str:
        """The mapping's model."""
        return self.mapping.model

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (mapping, residuals, per-plane counts)."""
        std = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
               for k, v in self.parameter_std.items()}
        return {
            "mapping": self.mapping.to_dict(),
            "residual_rms_px": self.residual_rms_px,
            "residual_max_px": self.residual_max_px,
            "consistency_rms_px": self.consistency_rms_px,
            "parameter_std": std,
            "planes": [
                {"z_mm": pl.z_mm, "dots_indexed": len(pl.match),
                 "dots_detected": pl.match.n_detected, "outliers": pl.match.n_outliers,
                 "residual_rms_px": float(np.sqrt(np.mean(np.sum(pl.residual_px**2, axis=1))))}
                for pl in self.planes
            ],
        }


def _detect(image: ArrayLike, det: DotDetection) -> Dots:
    return detect_dots(image, dark_dots=det.dark_dots, threshold=det.threshold,
                       block_px=det.block_px, min_area_px=det.min_area_px,
                       max_area_px=det.max_area_px, grow_px=det.grow_px,
                       border_px=det.border_px, min_contrast=det.min_contrast)


def calibrate_planes(
    planes: Sequence[tuple[ArrayLike, float]],
    *,
    target: TargetSpec,
    model: CalibrationModel = "soloff",
    options: CalibrationOptions | None = None,
    name: str = "",
) -> CalibrationResult:
    """Calibrate one camera from target images on two or more planes.

    Parameters
    ----------
    planes : sequence of (image, z_mm)
        Target images (H, W) with the height of the target plane (mm), at
        least two distinct heights; the target must not move in x, y
        between them.
    target : TargetSpec
        The target.
    model : {"soloff", "pinhole"}
        Mapping function.
    options : CalibrationOptions, optional
        Detection, indexing and fit settings.
    name : str
        Camera name (stored in the mapping).

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Ungridable image, too few planes or dots, planes that do not belong
        together, or a residual above ``options.max_residual_px``.
    """
    opts = options if options is not None else CalibrationOptions()
    if model not in ("soloff", "pinhole"):
        raise ValueError(f"calibrate_planes: model={model!r}: allowed 'soloff' or 'pinhole'")
    if not isinstance(target, TargetSpec):
        raise ValueError(f"calibrate_planes: target={target!r}: allowed a TargetSpec")
    items = list(planes)
    zs = [float(z) for _, z in items]
    if len(set(zs)) < 2:
        raise CalibrationError(f"calibrate_planes: target planes at z = {zs} mm: need images "
                               "on at least two different planes")
    if not all(math.isfinite(z) for z in zs):
        raise ValueError(f"calibrate_planes: z_mm = {zs}: allowed finite heights (mm)")
    shapes = {np.shape(img) for img, _ in items}
    if len(shapes) != 1:
        raise CalibrationError(f"calibrate_planes: the plane images differ in shape "
                               f"{sorted(shapes)}: all must come from the same camera")
    h, w = next(iter(shapes))[:2]
    fits: list[tuple[float, GridMatch]] = []
    for img, z in items:
        try:
            match = index_grid(_detect(img, opts.detection), target,
                               search_fraction=opts.search_fraction, min_dots=opts.min_dots,
                               mirrored=opts.mirrored)
        except CalibrationError as exc:
            raise CalibrationError(f"plane z = {z:g} mm: {exc}") from None
        fits.append((float(z), match))
    obj = np.vstack([m.object_xyz_mm(z) for z, m in fits])
    img_pts = np.vstack([m.image_px for _, m in fits])
    size = (int(w), int(h))
    try:
        dlt = dlt_camera(obj, img_pts, image_size_px=size, name=name)
    except CalibrationError as exc:
        raise CalibrationError(f"calibrate_planes: plane images inconsistent: {exc}") from None
    consistency = float(np.sqrt(np.mean(np.sum((dlt.project(obj) - img_pts) ** 2, axis=1))))
    if consistency > opts.max_consistency_px:
        raise CalibrationError(
            f"calibrate_planes: plane images inconsistent: no single pinhole camera fits them "
            f"(DLT residual {consistency:.3g} px > max_consistency_px "
            f"{opts.max_consistency_px:g}): images from different cameras, or wrong z?")
    mapping: SoloffMapping | PinholeMapping
    std: dict[str, Any] = {}
    if model == "soloff":
        mapping = SoloffMapping.fit(obj, img_pts, xy_order=opts.xy_order, z_order=opts.z_order,
                                    image_size_px=size, name=name)
    else:
        mapping = PinholeMapping.fit(obj, img_pts, image_size_px=size,
                                     distortion=opts.distortion,
                                     fix_aspect_ratio=opts.fix_aspect_ratio,
                                     fix_principal_point=opts.fix_principal_point, name=name)
        fixed = (["aspect"] if opts.fix_aspect_ratio else []) + (
            ["cx_px", "cy_px"] if opts.fix_principal_point else [])
        std = _pinhole_std(mapping, obj, img_pts, fixed=fixed)
    resid_all = img_pts - mapping.project(obj)
    norm = np.linalg.norm(resid_all, axis=1)
    rms = float(np.sqrt(np.mean(norm**2)))
    if rms > opts.max_residual_px:
        raise CalibrationError(f"calibrate_planes: {model} residual {rms:.3g} px RMS > "
                               f"max_residual_px {opts.max_residual_px:g}")
    out: list[PlaneFit] = []
    start = 0
    for z, m in fits:
        out.append(PlaneFit(z_mm=z, match=m, residual_px=resid_all[start:start + len(m)]))
        start += len(m)
    return CalibrationResult(mapping=mapping, planes=tuple(out), residual_rms_px=rms,
                             residual_max_px=float(norm.max()), consistency_rms_px=consistency,
                             parameter_std=std)


def calibrate_camera(
    image_z0: ArrayLike,
    image_z1: ArrayLike,
    *,
    target: TargetSpec,
    shift_mm: float,
    model: CalibrationModel = "soloff",
    options: CalibrationOptions | None = None,
    name: str = "",
) -> CalibrationResult:
    """Calibrate one camera from the target at z = 0 and at z = ``shift_mm`` (thesis 3.1.2).

    Parameters
    ----------
    image_z0, image_z1 : array_like, shape (H, W)
        Target images on the two planes.
    target : TargetSpec
        The target (``TargetSpec.from_scene(run.scene["calibration"])``).
    shift_mm : float
        Height of the second plane (mm, non-zero; thesis: 1.87).
    model : {"soloff", "pinhole"}
        Mapping function.
    options : CalibrationOptions, optional
        Detection, indexing and fit settings.
    name : str
        Camera name.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        See :func:`calibrate_planes`.
    """
    if not (isinstance(shift_mm, int | float) and math.isfinite(shift_mm) and shift_mm != 0):
        raise ValueError(f"calibrate_camera: shift_mm={shift_mm!r} is out of range: allowed a "
                         "finite non-zero height (mm)")
    return calibrate_planes([(image_z0, 0.0), (image_z1, float(shift_mm))], target=target,
                            model=model, options=options, name=name)


def calibrate_run(
    run: Run,
    *,
    model: MappingModel = "soloff",
    cameras: Sequence[str] | None = None,
    options: CalibrationOptions | None = None,
) -> dict[str, CalibrationResult]:
    """Calibrate the cameras of a run from its ``calib_z0`` / ``calib_z1`` images.

    Parameters
    ----------
    run : fslab.rundir.Run
        From :func:`fslab.rundir.load_run`.
    model : {"soloff", "pinhole", "exact"}
        ``"exact"`` wraps the manifest's cameras (:class:`ExactMapping`,
        no images read, residuals NaN).
    cameras : sequence of str, optional
        Subset of the run's cameras (default all).
    options : CalibrationOptions, optional
        Settings for "soloff" and "pinhole".

    Returns
    -------
    dict of str to CalibrationResult
        Per camera name.
    """
    if model not in ("soloff", "pinhole", "exact"):
        raise ValueError(f"calibrate_run: model={model!r}: allowed 'soloff', 'pinhole', "
                         "'exact'")
    names = list(run.cameras) if cameras is None else list(cameras)
    unknown = [c for c in names if c not in run.cameras]
    if unknown:
        raise ValueError(f"calibrate_run: camera {unknown[0]!r} is not in the run: allowed "
                         + ", ".join(run.cameras))
    if model == "exact":
        return {c: CalibrationResult(mapping=ExactMapping(run.cameras[c])) for c in names}
    calib = run.scene.get("calibration")
    if not calib:
        raise ValueError(f"calibrate_run: run {run.path} has no [calibration] table")
    target = TargetSpec.from_scene(calib)
    shift = float(calib["shift_mm"])
    out: dict[str, CalibrationResult] = {}
    for c in names:
        try:
            out[c] = calibrate_camera(run.image(c, "calib_z0"), run.image(c, "calib_z1"),
                                      target=target, shift_mm=shift, model=model,
                                      options=options, name=c)
        except CalibrationError as exc:
            raise CalibrationError(f"camera {c!r}: {exc}") from None
    return out
