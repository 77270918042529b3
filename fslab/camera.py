"""Pinhole camera model shared by the renderer and the reconstruction.

Pure numpy; no Mitsuba. Conventions (OpenCV's):

- world coordinates in mm, z up, pattern plane z = 0;
- camera frame: x to the image right, y to the image bottom, z forward;
  ``x_cam = R @ (X - C)`` with ``R`` the world-to-camera rotation whose rows
  are the camera's right, down and forward axes in world coordinates;
- pixel coordinates ``(u, v)`` = (column, row) with the **centre of the
  top-left pixel at (0, 0)**; ``u = fx * x/z + cx``, ``v = fy * y/z + cy``;
  the principal point of a centred sensor is ``((W - 1)/2, (H - 1)/2)``;
- a lens's radial distortion is OpenCV's (Brown's) on normalised coordinates:
  ``(x, y) -> (x, y) * (1 + k1 r^2 + k2 r^4)`` with ``r^2 = x^2 + y^2``, applied
  between the ideal ray and the pixel (zero for an ideal pinhole).

A camera that looks straight down with ``up = +y`` sees the pattern as a map:
columns increase with +x, rows increase with -y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PinholeCamera", "distort_normalised", "look_at_rotation", "tilted_camera",
           "undistort_normalised"]

FloatArray = NDArray[np.float64]
#: Fixed-point steps of :func:`undistort_normalised`: each shrinks the error by about
#: the derivative of the distortion, ``2 k1 r^2 + 4 k2 r^4``, below 0.1 for a lens
#: within 2 % at its corners, so twelve steps leave below 1e-13 of the radius.
UNDISTORT_STEPS = 12


def distort_normalised(x: Any, y: Any, k1: float, k2: float) -> tuple[Any, Any]:
    """Ideal normalised image coordinates to distorted ones (numpy or Dr.Jit arrays)."""
    r2 = x * x + y * y
    s = 1.0 + k1 * r2 + k2 * r2 * r2
    return x * s, y * s


def undistort_normalised(xd: Any, yd: Any, k1: float, k2: float) -> tuple[Any, Any]:
    """Inverse of :func:`distort_normalised` by fixed-point steps (numpy or Dr.Jit arrays)."""
    x, y = xd, yd
    for _ in range(UNDISTORT_STEPS):
        r2 = x * x + y * y
        s = 1.0 + k1 * r2 + k2 * r2 * r2
        x, y = xd / s, yd / s
    return x, y


def look_at_rotation(centre_mm: ArrayLike, target_mm: ArrayLike, up: ArrayLike) -> FloatArray:
    """World-to-camera rotation of a camera at ``centre_mm`` looking at ``target_mm``.

    Parameters
    ----------
    centre_mm, target_mm : array_like, shape (3,)
        Camera centre and the point it looks at (mm).
    up : array_like, shape (3,)
        World direction that appears toward the top of the image.

    Returns
    -------
    ndarray, shape (3, 3)
        Rows: right, down, forward (unit vectors in world coordinates).
    """
    c = np.asarray(centre_mm, dtype=np.float64)
    t = np.asarray(target_mm, dtype=np.float64)
    forward = t - c
    forward /= np.linalg.norm(forward)
    up_v = np.asarray(up, dtype=np.float64)
    right = np.cross(forward, up_v)
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise ValueError("look_at_rotation: 'up' is parallel to the viewing direction")
    right /= norm
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """An ideal pinhole camera.

    Parameters
    ----------
    name : str
        Camera name (``"vertical"``, ``"left"``, ``"right"``...).
    width_px, height_px : int
        Sensor size in pixels.
    fx_px, fy_px : float
        Focal lengths in pixels (image distance / pixel pitch).
    cx_px, cy_px : float
        Principal point (pixel-centre convention, see module docstring).
    rotation : ndarray, shape (3, 3)
        World-to-camera rotation (rows: right, down, forward).
    centre_mm : ndarray, shape (3,)
        Camera centre (pinhole) in world mm.
    k1, k2 : float
        The lens's radial distortion (module docstring; 0: none).
    """

    name: str
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    rotation: FloatArray
    centre_mm: FloatArray
    k1: float = 0.0
    k2: float = 0.0

    def __post_init__(self) -> None:
        if self.width_px < 1 or self.height_px < 1:
            raise ValueError(
                f"PinholeCamera.width_px/height_px={self.width_px}x{self.height_px} px: "
                "must be >= 1"
            )
        if self.fx_px <= 0 or self.fy_px <= 0:
            raise ValueError(f"PinholeCamera.fx_px={self.fx_px}: focal length must be > 0 px")
        rot = np.asarray(self.rotation, dtype=np.float64)
        if rot.shape != (3, 3) or not np.allclose(rot @ rot.T, np.eye(3), atol=1e-9):
            raise ValueError("PinholeCamera.rotation must be a 3x3 orthonormal matrix")
        object.__setattr__(self, "rotation", rot)
        object.__setattr__(self, "centre_mm", np.asarray(self.centre_mm, dtype=np.float64))
        if not (math.isfinite(self.k1) and math.isfinite(self.k2)):
            raise ValueError(f"PinholeCamera.k1, k2={self.k1}, {self.k2}: must be finite")

    @property
    def distorted(self) -> bool:
        """Whether the lens has radial distortion."""
        return bool(self.k1 or self.k2)

    @property
    def intrinsics(self) -> FloatArray:
        """Camera matrix K, shape (3, 3), in pixels."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @property
    def forward(self) -> FloatArray:
        """Unit viewing direction in world coordinates, shape (3,)."""
        return self.rotation[2]

    @property
    def angle_deg(self) -> float:
        """Tilt of the viewing axis from the vertical, positive when the camera sits at +x."""
        f = self.forward
        return float(np.degrees(np.arctan2(-f[0], -f[2])))

    def project(self, points_mm: ArrayLike) -> FloatArray:
        """Project world points to pixel coordinates.

        Parameters
        ----------
        points_mm : array_like, shape (..., 3)

        Returns
        -------
        ndarray, shape (..., 2)
            ``(u, v)`` in px (column, row).
        """
        p = np.asarray(points_mm, dtype=np.float64)
        cam = (p - self.centre_mm) @ self.rotation.T
        z = cam[..., 2]
        x, y = cam[..., 0] / z, cam[..., 1] / z
        if self.distorted:
            x, y = distort_normalised(x, y, self.k1, self.k2)
        return np.stack([self.fx_px * x + self.cx_px, self.fy_px * y + self.cy_px], axis=-1)

    def ray_directions(self, u_px: ArrayLike, v_px: ArrayLike) -> FloatArray:
        """Unit world directions of the rays through pixel positions ``(u, v)``.

        Parameters
        ----------
        u_px, v_px : array_like
            Pixel coordinates (broadcast together).

        Returns
        -------
        ndarray, shape (..., 3)
        """
        u = np.asarray(u_px, dtype=np.float64)
        v = np.asarray(v_px, dtype=np.float64)
        u, v = np.broadcast_arrays(u, v)
        x, y = (u - self.cx_px) / self.fx_px, (v - self.cy_px) / self.fy_px
        if self.distorted:
            x, y = undistort_normalised(x, y, self.k1, self.k2)
        r = self.rotation  # d = R^T (x, y, 1), one component at a time
        d = np.empty((*x.shape, 3))
        for k in range(3):
            d[..., k] = x * r[0, k] + y * r[1, k] + r[2, k]
        d /= np.sqrt(np.einsum("...k,...k->...", d, d))[..., None]
        return d

    def pixel_grid(self) -> tuple[FloatArray, FloatArray]:
        """Pixel-centre coordinates ``(u, v)``, each shape (H, W)."""
        u, v = np.meshgrid(
            np.arange(self.width_px, dtype=np.float64),
            np.arange(self.height_px, dtype=np.float64),
        )
        return u, v

    def intersect_plane(self, u_px: ArrayLike, v_px: ArrayLike, z_mm: float = 0.0) -> FloatArray:
        """Where the rays through ``(u, v)`` meet the plane ``z = z_mm`` (no interface).

        Returns
        -------
        ndarray, shape (..., 2)
            ``(x, y)`` in mm.
        """
        d = self.ray_directions(u_px, v_px)
        t = (z_mm - self.centre_mm[2]) / d[..., 2]
        return self.centre_mm[:2] + t[..., None] * d[..., :2]

    def mm_per_px(self, z_mm: float = 0.0) -> float:
        """Pixel footprint on the plane ``z = z_mm`` at the image centre (mm per px).

        The geometric mean of the steps one pixel along u and along v make on
        the plane (they differ by ``cos`` of the tilt for a tilted camera).
        """
        u, v = (self.width_px - 1) / 2, (self.height_px - 1) / 2
        p = self.intersect_plane(np.array([u, u + 1, u]), np.array([v, v, v + 1]), z_mm)
        return float(np.sqrt(np.linalg.norm(p[1] - p[0]) * np.linalg.norm(p[2] - p[0])))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (intrinsics, rotation, centre; a distortion if any)."""
        out: dict[str, Any] = {
            "name": self.name,
            "model": "pinhole",
            "width_px": self.width_px,
            "height_px": self.height_px,
            "fx_px": self.fx_px,
            "fy_px": self.fy_px,
            "cx_px": self.cx_px,
            "cy_px": self.cy_px,
            "K": self.intrinsics.tolist(),
            "R_world_to_camera": self.rotation.tolist(),
            "centre_mm": self.centre_mm.tolist(),
            "angle_deg": self.angle_deg,
            "pixel_convention": "centre of the top-left pixel at (0, 0); u = column, v = row",
        }
        if self.distorted:
            out["radial_distortion_k1_k2"] = [self.k1, self.k2]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PinholeCamera:
        """Inverse of :meth:`to_dict`."""
        return cls(
            name=str(data["name"]),
            width_px=int(data["width_px"]),
            height_px=int(data["height_px"]),
            fx_px=float(data["fx_px"]),
            fy_px=float(data["fy_px"]),
            cx_px=float(data["cx_px"]),
            cy_px=float(data["cy_px"]),
            rotation=np.asarray(data["R_world_to_camera"], dtype=np.float64),
            centre_mm=np.asarray(data["centre_mm"], dtype=np.float64),
            k1=float(data.get("radial_distortion_k1_k2", (0.0, 0.0))[0]),
            k2=float(data.get("radial_distortion_k1_k2", (0.0, 0.0))[1]),
        )


def tilted_camera(name: str, *, angle_deg: float, distance_mm: float, image_distance_mm: float,
                  pixel_pitch_um: float, width_px: int, height_px: int) -> PinholeCamera:
    """A pinhole looking at the origin, tilted by ``angle_deg`` about y (toward +x).

    The camera sits ``distance_mm`` from the origin along its view axis, in the
    x-z plane (at x > 0 for a positive angle), with +y toward the top of the
    image, square pixels of ``pixel_pitch_um`` at ``image_distance_mm`` behind
    the pinhole and the principal point at the sensor centre.
    """
    a = math.radians(angle_deg)
    centre = distance_mm * np.array([math.sin(a), 0.0, math.cos(a)])
    f_px = image_distance_mm / (pixel_pitch_um * 1e-3)
    return PinholeCamera(
        name=name, width_px=width_px, height_px=height_px, fx_px=f_px, fy_px=f_px,
        cx_px=(width_px - 1) / 2, cy_px=(height_px - 1) / 2,
        rotation=look_at_rotation(centre, np.zeros(3), up=(0.0, 1.0, 0.0)),
        centre_mm=centre,
    )
