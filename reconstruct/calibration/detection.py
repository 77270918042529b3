r"""Dot detection in calibration-target images: sub-pixel dot centres and areas.

Pure numpy/scipy (no Mitsuba, no renderer): it works on real camera images.

Pixel convention: ``(u, v)`` = (column, row), the centre of the top-left
pixel at (0, 0) (as :class:`fslab.camera.PinholeCamera`).

Detection
---------
1. Dots are made the dark class (``dark_dots=False`` negates the image).
2. Threshold: Otsu's on the whole image (``"otsu"``), or Otsu's on the image
   divided by a morphological background (grey closing over ``block_px``,
   ``"adaptive"``; for vignetting and uneven back-lighting).
3. Label the dark pixels (8-connected), drop blobs whose pixel count is out of
   ``[min_area_px, max_area_px]`` or that come within ``border_px`` of the
   image edge once grown (cut dots have biased centres).
4. Grow every blob by ``grow_px`` (each pixel goes to its nearest blob, so
   neighbours never merge); the local background ``b(u, v)`` is a plane
   fitted to a two-pixel ring outside it, the dot level ``d`` the median of
   the blobs' darkest values. The centre is the weighted centroid
   ``Σ w p / Σ w`` over the grown blob with ``w = (b − I) / (b − d)``, the
   fraction of each pixel covered by the dot (unclipped, so background noise
   averages out). Normalising by the local contrast removes the bias of an
   illumination gradient across the dot (0.06 px for a 2 %/px gradient
   over a 7 px dot without it). A centroid cut at the threshold misses
   the anti-aliased rim: on 16-spp renders of 7 px dots seen at 20° it is
   off by 0.05 px RMS, 0.08 px max (``grow_px=0``); grown by 1-3 px,
   0.001-0.004 px RMS, 0.006 px max. The area (px²) is ``Σ w``:
   the dot's area, independent of blur, which the marker test compares.

Perspective bias: the centroid of the image of a disc (an ellipse) is not the
image of its centre; the offset is of order ``r² sin α / D`` on the object (r
dot radius, α the tilt, D the distance). Computed exactly for the thesis
setup (1 mm dots, 1600 mm, 0.053 mm/px): 0.0011 px at α = 23.5°, 0.0016 px
at 45°, almost uniform over the field (so the mapping absorbs it as a
5·10⁻⁵ mm shift); 0.00025 px for the 192 px test scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from fslab.reconstruct.calibration._common import CalibrationError, FloatArray, IntArray
from fslab.validate import boolean, choice, field, integer, real, store

__all__ = ["DotDetection", "Dots", "ThresholdMethod", "detect_dots"]

ThresholdMethod = Literal["otsu", "adaptive"]

_RING_PX = 2  # width of the background ring outside a grown blob


@dataclass(frozen=True)
class DotDetection:
    """Settings of :func:`detect_dots` (see there).

    Parameters
    ----------
    dark_dots : bool
        Dots darker than the background (True: black dots on a light
        target, the thesis target) or brighter (False).
    threshold : {"otsu", "adaptive"}
        Global Otsu threshold, or Otsu on the background-normalised image.
    block_px : int
        Size of the background estimate of ``"adaptive"`` (px, 3..4097); a
        few dot diameters.
    min_area_px, max_area_px : float
        Accepted blob sizes (thresholded pixel count, px²); ``max_area_px``
        None: 2 % of the image.
    grow_px : int
        Growth of a blob before the weighted centroid (px, 0..50).
    border_px : int
        Reject blobs whose grown region comes closer than this to the edge
        (px, 0..1000).
    min_contrast : float
        Smallest (max − min) / max(|max|, |min|) of the image (0..1]; below
        it the image counts as blank.
    """

    dark_dots: bool = True
    threshold: ThresholdMethod = "otsu"
    block_px: int = 41
    min_area_px: float = 3.0
    max_area_px: float | None = None
    grow_px: int = 2
    border_px: int = 1
    min_contrast: float = 0.05

    def __post_init__(self) -> None:
        store(self, "dark_dots", boolean(field(self, "dark_dots"), self.dark_dots))
        choice(field(self, "threshold"), self.threshold, ("otsu", "adaptive"))
        store(self, "block_px", integer(field(self, "block_px"), self.block_px, ge=3, le=4097))
        lo = real(field(self, "min_area_px"), self.min_area_px, unit="px^2", ge=1)
        store(self, "min_area_px", lo)
        if self.max_area_px is not None:
            hi = real(field(self, "max_area_px"), self.max_area_px, unit="px^2")
            if not hi > lo:
                raise ValueError(f"{field(self, 'max_area_px')}={self.max_area_px!r} is out of "
                                 f"range: must be > min_area_px={lo:g} px^2")
            store(self, "max_area_px", hi)
        store(self, "grow_px", integer(field(self, "grow_px"), self.grow_px, ge=0, le=50))
        store(self, "border_px", integer(field(self, "border_px"), self.border_px, ge=0, le=1000))
        store(self, "min_contrast",
              real(field(self, "min_contrast"), self.min_contrast, gt=0, le=1))


@dataclass(frozen=True, eq=False)
class Dots:
    """Dots found in one image.

    Attributes
    ----------
    centres_px : ndarray, shape (N, 2)
        Sub-pixel centres ``(u, v)`` (px).
    areas_px2 : ndarray, shape (N,)
        Integrated darkness / local contrast (px²): the dot area for dark
        dots on a light background, independent of blur.
    pixel_counts : ndarray, shape (N,)
        Thresholded pixels of each blob.
    image_shape : (int, int)
        ``(height, width)`` of the image (px).
    threshold : float
        The threshold used (image units; of the normalised image for
        ``"adaptive"``).
    n_rejected : int
        Blobs dropped for size or for touching the border.
    """

    centres_px: FloatArray
    areas_px2: FloatArray
    pixel_counts: IntArray
    image_shape: tuple[int, int]
    threshold: float
    n_rejected: int = 0

    def __post_init__(self) -> None:
        c = np.asarray(self.centres_px, dtype=np.float64).reshape(-1, 2)
        a = np.asarray(self.areas_px2, dtype=np.float64).reshape(-1)
        n = np.asarray(self.pixel_counts, dtype=np.int64).reshape(-1)
        if not (len(c) == len(a) == len(n)):
            raise ValueError(f"Dots: centres_px {c.shape}, areas_px2 {a.shape} and pixel_counts "
                             f"{n.shape} must have the same length N")
        if not np.all(np.isfinite(c)):
            raise ValueError("Dots.centres_px contains non-finite values: allowed finite px")
        object.__setattr__(self, "centres_px", c)
        object.__setattr__(self, "areas_px2", a)
        object.__setattr__(self, "pixel_counts", n)
        object.__setattr__(self, "image_shape", (int(self.image_shape[0]),
                                                 int(self.image_shape[1])))

    def __len__(self) -> int:
        return len(self.centres_px)


def _otsu(values: FloatArray, bins: int = 1024) -> float:
    """Otsu's threshold of ``values`` (between-class variance maximum)."""
    lo, hi = float(values.min()), float(values.max())
    hist, edges = np.histogram(values, bins=bins, range=(lo, hi))
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist).astype(np.float64)
    w1 = w0[-1] - w0
    s0 = np.cumsum(hist * centres)
    m0 = s0 / np.maximum(w0, 1)
    m1 = (s0[-1] - s0) / np.maximum(w1, 1)
    between = w0 * w1 * (m0 - m1) ** 2
    k = int(np.argmax(between[:-1]))
    return float(edges[k + 1])


def _ring_planes(f: FloatArray, labels: NDArray[np.int32], ring: NDArray[np.int32],
                 n: int) -> FloatArray:
    """Least-squares background plane of every blob from its ring of pixels.

    Returns
    -------
    ndarray, shape (n + 1, 5)
        Per label ``(b0, b_u, b_v, u0, v0)``: ``b(u, v) = b0 + b_u (u - u0) + b_v (v - v0)``
        with (u0, v0) the centroid of the blob's thresholded pixels. Labels with a
        degenerate ring get a flat plane at the median of all ring pixels.
    """
    out = np.zeros((n + 1, 5))
    vb, ub = np.nonzero(labels)
    lb = labels[vb, ub]
    cnt = np.maximum(np.bincount(lb, minlength=n + 1), 1)
    out[:, 3] = np.bincount(lb, weights=ub, minlength=n + 1) / cnt
    out[:, 4] = np.bincount(lb, weights=vb, minlength=n + 1) / cnt
    vr, ur = np.nonzero(ring)
    lr = ring[vr, ur]
    fr = f[vr, ur]
    du, dv = ur - out[lr, 3], vr - out[lr, 4]

    def s(w: FloatArray) -> FloatArray:
        return np.asarray(np.bincount(lr, weights=w, minlength=n + 1), dtype=np.float64)

    one = np.ones_like(du)
    a = np.empty((n + 1, 3, 3))
    cols = (one, du, dv)
    for i in range(3):
        for j in range(i, 3):
            a[:, i, j] = a[:, j, i] = s(cols[i] * cols[j])
    b = np.stack([s(fr * c) for c in cols], axis=1)
    fallback = float(np.median(fr)) if fr.size else float(np.median(f))
    ok = a[:, 0, 0] >= 6
    ok[ok] = np.linalg.cond(a[ok]) < 1e8
    out[:, 0] = fallback
    if np.any(ok):
        out[ok, :3] = np.linalg.solve(a[ok], b[ok][:, :, None])[:, :, 0]
    return out


def detect_dots(
    image: ArrayLike,
    *,
    dark_dots: bool = True,
    threshold: ThresholdMethod = "otsu",
    block_px: int = 41,
    min_area_px: float = 3.0,
    max_area_px: float | None = None,
    grow_px: int = 2,
    border_px: int = 1,
    min_contrast: float = 0.05,
) -> Dots:
    """Find dots and their sub-pixel centres in a target image.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image (any real dtype and scale; float EXR or 16-bit TIFF).
    dark_dots, threshold, block_px, min_area_px, max_area_px, grow_px, border_px, min_contrast
        See :class:`DotDetection` (validated there).

    Returns
    -------
    Dots
        Ordered by decreasing area.

    Raises
    ------
    CalibrationError
        For a blank (contrast-less) or non-finite image.
    ValueError
        For bad settings or an image that is not 2-D.
    """
    opts = DotDetection(dark_dots=dark_dots, threshold=threshold, block_px=block_px,
                        min_area_px=min_area_px, max_area_px=max_area_px, grow_px=grow_px,
                        border_px=border_px, min_contrast=min_contrast)
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) < 3:
        raise ValueError(f"detect_dots: image of shape {img.shape}: allowed a 2-D grey image "
                         "of at least 3 x 3 px")
    if not np.all(np.isfinite(img)):
        raise CalibrationError("detect_dots: the image contains NaN or infinite values")
    f = img if opts.dark_dots else -img
    lo, hi = float(f.min()), float(f.max())
    scale = max(abs(lo), abs(hi), 1e-300)
    if (hi - lo) / scale < opts.min_contrast:
        raise CalibrationError(f"detect_dots: the image is blank (contrast {(hi - lo) / scale:.3g}"
                               f" < min_contrast {opts.min_contrast:g})")
    if opts.threshold == "adaptive":
        bg = ndimage.grey_closing(f, size=(opts.block_px, opts.block_px), mode="nearest")
        bg = ndimage.uniform_filter(bg, size=opts.block_px // 2 * 2 + 1, mode="nearest")
        g = (f - lo) / np.maximum(bg - lo, 1e-12 * scale)
    else:
        g = f
    thr = _otsu(g.ravel())
    mask = g < thr
    labels, n = ndimage.label(mask, structure=np.ones((3, 3), dtype=bool))
    h, w = img.shape
    empty = Dots(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64), (h, w), thr, 0)
    if n == 0:
        return empty
    ids = np.arange(1, n + 1)
    counts = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    max_area = opts.max_area_px if opts.max_area_px is not None else 0.02 * h * w
    keep = (counts >= opts.min_area_px) & (counts <= max_area)
    margin = opts.grow_px + _RING_PX + opts.border_px
    for k, sl in enumerate(ndimage.find_objects(labels)):
        if sl is None or not keep[k]:
            continue
        r, c = sl
        if r.start < margin or c.start < margin or r.stop > h - margin or c.stop > w - margin:
            keep[k] = False
    n_rejected = int(n - np.count_nonzero(keep))
    if not np.any(keep):
        return Dots(empty.centres_px, empty.areas_px2, empty.pixel_counts, (h, w), thr,
                    n_rejected)
    # Grow each blob into its Voronoi cell, up to grow_px (+ the ring for the background).
    dist, (ri, ci) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    nearest = labels[ri, ci]
    grown = np.where(dist <= opts.grow_px + 1e-9, nearest, 0)
    ring = np.where((dist > opts.grow_px + 1e-9) & (dist <= opts.grow_px + _RING_PX + 1e-9),
                    nearest, 0)
    kept = ids[keep]
    dark = np.asarray(ndimage.minimum(f, labels=labels, index=kept), dtype=np.float64)
    dot_level = float(np.median(dark))
    plane = _ring_planes(f, labels, ring, n)
    # Weighted centroids over the grown blobs: w = (b - f) / (b - d), b the blob's local
    # background plane, d the dot level (the coverage of each pixel by the dot).
    sel = grown > 0
    lab = grown[sel]
    vv, uu = np.nonzero(sel)
    c0, cu, cv, ru, rv = (plane[:, k][lab] for k in range(5))
    bg = c0 + cu * (uu - ru) + cv * (vv - rv)
    contrast = bg - dot_level
    wgt = (bg - f[sel]) / np.where(contrast > 0, contrast, np.inf)
    sw = np.bincount(lab, weights=wgt, minlength=n + 1)[kept]
    su = np.bincount(lab, weights=wgt * uu, minlength=n + 1)[kept]
    sv = np.bincount(lab, weights=wgt * vv, minlength=n + 1)[kept]
    good = (sw > 0) & (plane[kept, 0] > dot_level)
    centres = np.stack([su[good] / sw[good], sv[good] / sw[good]], axis=1)
    areas = sw[good]
    pix = counts[keep][good].astype(np.int64)
    order = np.argsort(-areas, kind="stable")
    return Dots(centres[order], areas[order], pix[order], (h, w), thr,
                n_rejected + int(np.count_nonzero(~good)))
