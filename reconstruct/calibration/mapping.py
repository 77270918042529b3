"""What a camera mapping is (object → image), reading one back, and inverting it on a plane.

Every mapping (:class:`~fslab.reconstruct.calibration.soloff.SoloffMapping`,
:class:`~fslab.reconstruct.calibration.pinhole.PinholeMapping`,
:class:`~fslab.reconstruct.calibration.pinhole.ExactMapping`) has
``project(xyz_mm) -> uv_px`` and ``jacobian(xyz_mm)`` (the :class:`Mapping`
protocol); :func:`mapping_from_dict` inverts their ``to_dict`` and
:func:`image_to_object` finds the object point of an image point on a plane.
"""

from __future__ import annotations

from collections.abc import Mapping as MappingABC
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from fslab.camera import PinholeCamera
from fslab.reconstruct.calibration._common import FloatArray
from fslab.reconstruct.calibration.pinhole import ExactMapping, PinholeMapping
from fslab.reconstruct.calibration.soloff import SoloffMapping

__all__ = ["Mapping", "image_to_object", "mapping_from_dict"]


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


# ----------------------------------------------------------------------------- inverse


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

