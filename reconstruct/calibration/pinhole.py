r"""The pinhole mapping (DLT, then OpenCV's refinement) and the exact camera of a run.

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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from fslab.camera import PinholeCamera
from fslab.reconstruct.calibration._common import (
    CalibrationError,
    FloatArray,
    _normalise,
    _points,
)
from fslab.validate import store

__all__ = ["ExactMapping", "PinholeMapping", "dlt_camera"]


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
            raise ValueError(f"PinholeMapping.camera={self.camera!r} is invalid: must be a "
                             "PinholeCamera")
        d = np.asarray(self.distortion, dtype=np.float64).reshape(-1)
        if d.shape != (5,) or not np.all(np.isfinite(d)):
            raise ValueError(f"PinholeMapping.distortion={d.tolist()}: allowed five finite "
                             "values (k1, k2, p1, p2, k3)")
        store(self, "distortion", d)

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
            raise ValueError(f"ExactMapping.camera={self.camera!r} is invalid: must be a "
                             "PinholeCamera")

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

