"""What a real film has that a rendered image has not: the camera's and the print's effects.

Pure numpy (and OpenCV for JPEG) image-space operations, each the model of one
``[imperfections]`` field (:class:`fslab.sections.Imperfections`), applied by
:mod:`fslab.render.imaging` and :mod:`fslab.render.scenecache` where it acts:

- on the printed pattern's raster, in every image (:func:`printed`):
  ``print_blur_mm`` and ``print_contrast``;
- on the radiance of the measurement images (:func:`occluder_coverage`, :func:`occlude`,
  :func:`gain_field`): an opaque object in view, and the exposure's change;
- on every digitised image (:func:`develop`): the sensor's response (``sensor_gamma``,
  ``sensor_offset``, ``sensor_saturation``), its rounding to ``sensor_bits``
  (:func:`fslab.render.sensor.digitise`, the ADC of physical mode) and a lossy JPEG.

Images are in full-scale units: geometric mode's pattern radiance 1 is full scale,
as physical mode's ``DN / (2**bit_depth - 1)``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render.sensor import digitise, gaussian_blur
from fslab.sections import Imperfections

__all__ = ["OCCLUDER_SAMPLES", "develop", "gain_field", "jpeg", "occlude", "occluder_coverage",
           "printed", "respond"]

#: Sub-pixel samples per axis with which an occluder's coverage of a pixel is found: its
#: edge's coverage is then right to 1 / (2 * 4) of a pixel's width (a step of 1/16).
OCCLUDER_SAMPLES = 4

#: Points on an occluder's outline projected to find the pixels it may cover (a disc's
#: outline is within 1 - cos(pi / 256) = 8e-5 of its radius between two of them).
_OUTLINE_POINTS = 256


def printed(texture: NDArray[np.float32], texel_mm: float, *, blur_mm: float = 0.0,
            contrast: float = 1.0) -> NDArray[np.float32]:
    """The pattern as printed: blurred on the pattern plane, at a lower contrast.

    Parameters
    ----------
    texture : ndarray, shape (H, W)
        The designed transmission (0: black, 1: clear), ``texel_mm`` per texel.
    texel_mm : float
    blur_mm : float
        RMS radius of a Gaussian blur (mm; 0: none), on the spectrum below 2 texels
        (:func:`fslab.render.sensor.gaussian_blur`: a blur below a texel still acts),
        with a sampled kernel (``scipy.ndimage.gaussian_filter``) from 2 texels on.
    contrast : float
        Every texel transmits ``1 - contrast * (1 - t)`` (a black dot ``1 - contrast``).

    Returns
    -------
    ndarray of float32
        ``texture`` itself when neither acts.
    """
    if blur_mm <= 0 and contrast == 1:
        return texture
    sigma = blur_mm / texel_mm
    out: NDArray[np.floating]
    if sigma >= 2:  # in float32: a thesis-scale raster is 9000 texels across
        from scipy.ndimage import gaussian_filter

        out = gaussian_filter(np.asarray(texture, dtype=np.float32), sigma, mode="mirror")
    elif sigma > 0:
        out = gaussian_blur(np.asarray(texture, dtype=np.float64), sigma)
    else:
        out = np.asarray(texture, dtype=np.float64)
    if contrast != 1:
        out = 1.0 - contrast * (1.0 - out)
    return out.astype(np.float32)


def gain_field(shape: tuple[int, int], gain_pct: float, field_pct: float = 0.0,
               field_deg: float = 0.0) -> NDArray[np.float64] | None:
    """The measurement's exposure factor at each pixel; None where it is 1 everywhere.

    ``(1 + gain_pct / 100) * (1 + field_pct / 100 * t)``, ``t`` the pixel's position
    along the direction ``field_deg`` (from +u towards +v) scaled to -1/2 .. 1/2 between
    the image's first and last pixel centres along it: a peak-to-peak of ``field_pct`` %
    of the mean factor.

    >>> g = gain_field((2, 3), -50.0, 10.0)
    >>> g.round(4).tolist()
    [[0.475, 0.5, 0.525], [0.475, 0.5, 0.525]]
    """
    if not gain_pct and not field_pct:
        return None
    h, w = shape
    mean = 1.0 + gain_pct / 100.0
    if not field_pct:
        return np.full(shape, mean)
    a = math.radians(field_deg)
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    t = u * math.cos(a) + v * math.sin(a)
    lo, hi = float(t.min()), float(t.max())
    t = (t - lo) / (hi - lo) - 0.5 if hi > lo else np.zeros_like(t)
    return mean * (1.0 + field_pct / 100.0 * t)


def respond(image: NDArray[np.floating], *, gamma: float = 1.0, offset: float = 0.0,
            saturation: float = 1.0) -> NDArray[np.float64]:
    """The sensor's response: ``min(offset + max(I, 0) ** gamma, saturation)``.

    >>> respond(np.array([0.0, 0.25, 1.0]), gamma=0.5, offset=0.1, saturation=0.9).tolist()
    [0.1, 0.6, 0.9]
    """
    out = np.maximum(np.asarray(image, dtype=np.float64), 0.0)
    if gamma != 1:
        out = out**gamma
    return np.minimum(out + offset, saturation)


def jpeg(image: NDArray[np.floating], quality: int) -> NDArray[np.float32]:
    """``image`` (full scale 1) encoded as an 8-bit greyscale JPEG of ``quality`` (1..100)
    by OpenCV and decoded again: its levels are ``k / 255``."""
    import cv2

    eight = digitise(np.asarray(image, dtype=np.float64), 8).astype(np.uint8)
    ok, data = cv2.imencode(".jpg", eight, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"imperfections.jpeg_quality={quality}: OpenCV could not encode the "
                         "image as JPEG")
    decoded = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    if decoded is None:
        raise ValueError(f"imperfections.jpeg_quality={quality}: OpenCV could not decode its "
                         "own JPEG")
    return (decoded.astype(np.float32) / np.float32(255.0)).astype(np.float32)


def develop(image: NDArray[np.floating], imperfections: Imperfections, *,
            bits: int | None = None) -> NDArray[np.float32]:
    """A digitised image through the film's effects: the response, rounding to ``bits``
    levels (default ``imperfections.sensor_bits``; 0: none), then the JPEG.

    ``image`` comes back as it is (a float32 array is not copied) when none acts.
    """
    imp = imperfections
    bits = imp.sensor_bits if bits is None else bits
    responds = imp.sensor_gamma != 1 or imp.sensor_offset or imp.sensor_saturation != 1
    if not (responds or bits or imp.jpeg_quality):
        return np.asarray(image, dtype=np.float32)
    out = np.asarray(image, dtype=np.float64)
    if responds:
        out = respond(out, gamma=imp.sensor_gamma, offset=imp.sensor_offset,
                      saturation=imp.sensor_saturation)
    if bits:
        out = digitise(out, bits) / float(2**bits - 1)
    if imp.jpeg_quality:
        return jpeg(out, imp.jpeg_quality)
    return out.astype(np.float32)


def _outline(disc_mm: tuple[float, float, float], needle_mm: tuple[float, float, float, float],
             z_disc_mm: float, z_needle_mm: float) -> NDArray[np.float64]:
    """Points on the occluders' outlines (mm, world), shape (N, 3)."""
    out = [np.empty((0, 3))]
    x, y, r = disc_mm
    if r > 0:
        a = np.linspace(0.0, 2 * np.pi, _OUTLINE_POINTS, endpoint=False)
        out.append(np.stack([x + r * np.cos(a), y + r * np.sin(a),
                             np.full_like(a, z_disc_mm)], axis=1))
    if any(needle_mm):
        x0, x1, y0, y1 = needle_mm
        s = np.linspace(0.0, 1.0, _OUTLINE_POINTS // 4)
        xs = np.concatenate([x0 + (x1 - x0) * s, np.full_like(s, x1), x1 - (x1 - x0) * s,
                             np.full_like(s, x0)])
        ys = np.concatenate([np.full_like(s, y0), y0 + (y1 - y0) * s, np.full_like(s, y1),
                             y1 - (y1 - y0) * s])
        out.append(np.stack([xs, ys, np.full_like(xs, z_needle_mm)], axis=1))
    return np.concatenate(out)


def occluder_coverage(
    camera: PinholeCamera, *, disc_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    needle_mm: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    z_disc_mm: float = 0.0, z_needle_mm: float = 0.0, samples: int = OCCLUDER_SAMPLES,
) -> NDArray[np.float64]:
    """The fraction of each pixel that the opaque occluders hide from ``camera``.

    Each occluder is a horizontal disc ``[x, y, radius]`` or rectangle ``[x0, x1, y0, y1]``
    (all 0: none) on its plane ``z = z_*_mm``, seen directly in air: the fraction of
    ``samples`` x ``samples`` points of each pixel whose rays (through the camera's lens
    distortion, if any: :meth:`fslab.camera.PinholeCamera.intersect_plane`) meet its plane
    inside one of them. Only the pixels near the projection of the outlines are sampled.

    Returns
    -------
    ndarray, shape (H, W)
        0 (clear) .. 1 (hidden).
    """
    h, w = camera.height_px, camera.width_px
    cover = np.zeros((h, w))
    points = _outline(disc_mm, needle_mm, z_disc_mm, z_needle_mm)
    if not len(points):
        return cover
    uv = camera.project(points)
    u0 = max(int(np.floor(uv[:, 0].min())) - 2, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + 2, w - 1)
    v0 = max(int(np.floor(uv[:, 1].min())) - 2, 0)
    v1 = min(int(np.ceil(uv[:, 1].max())) + 2, h - 1)
    if u1 < u0 or v1 < v0:
        return cover  # out of view
    offsets = (np.arange(samples) + 0.5) / samples - 0.5
    su = (np.arange(u0, u1 + 1)[:, None] + offsets[None, :]).reshape(-1)
    sv = (np.arange(v0, v1 + 1)[:, None] + offsets[None, :]).reshape(-1)
    uu, vv = np.meshgrid(su, sv)
    inside = np.zeros(uu.shape, dtype=bool)
    x, y, r = disc_mm
    if r > 0:
        hit = camera.intersect_plane(uu, vv, z_disc_mm)
        inside |= (hit[..., 0] - x) ** 2 + (hit[..., 1] - y) ** 2 <= r * r
    if any(needle_mm):
        x0, x1, y0, y1 = needle_mm
        hit = camera.intersect_plane(uu, vv, z_needle_mm)
        inside |= ((hit[..., 0] >= x0) & (hit[..., 0] <= x1)
                   & (hit[..., 1] >= y0) & (hit[..., 1] <= y1))
    cover[v0:v1 + 1, u0:u1 + 1] = inside.reshape(
        v1 - v0 + 1, samples, u1 - u0 + 1, samples).mean(axis=(1, 3))
    return cover


def occlude(image: NDArray[np.floating], coverage: NDArray[np.floating],
            level: float) -> NDArray[np.float32]:
    """``image`` with each pixel's covered fraction at ``level``:
    ``(1 - c) I + c level``."""
    c = np.asarray(coverage, dtype=np.float64)
    return ((1.0 - c) * np.asarray(image, dtype=np.float64) + c * level).astype(np.float32)
