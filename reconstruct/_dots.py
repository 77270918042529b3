r"""Dot detection and automatic grid indexing for calibration-target images.

Pure numpy/scipy (no Mitsuba, no renderer): it works on real camera images.
Public names are re-exported by :mod:`fslab.reconstruct.calibration`.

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

Indexing
--------
Integer lattice indices ``(i, j)`` (object ``x = i·pitch``, ``y = j·pitch``),
``(0, 0)`` the origin marker dot:

1. origin = the largest dot (area ≈ ``origin_marker_scale²`` = 4 × its
   neighbours'), +x = the largest of its four nearest neighbours (≈ 2.25 ×);
2. +y from right-handedness. Seen from the +z side (the cameras), +y is +x
   turned 90° counter-clockwise. The image v axis points *down*, so in
   ``(u, v)`` the turn is clockwise: for a camera looking straight down with
   up = +y, +x → (1, 0) and +y → (0, −1). The 2-D cross product
   ``e_x × e_y = e_x,u e_y,v − e_x,v e_y,u`` of the image axes is therefore
   **negative** for every camera that sees the target's front side, whatever
   its rotation and tilt (``mirrored=True`` flips it for a view through a
   mirror or from below);
3. grow the lattice ring by ring: the image position of an unindexed
   neighbour is predicted by a homography (≥ 6 points), else an affine map,
   fitted to the indexed dots within a few lattice steps of it; the nearest
   free dot within ``search_fraction`` × the local lattice step is accepted;
4. reject outliers against a global fit (homography plus a cubic
   polynomial correction for lens distortion): residual above
   ``max(outlier_sigma × robust σ, outlier_floor_px)``, iterated;
5. fail (:class:`CalibrationError`) when there is no marker, too few dots, or
   the dots do not form a lattice (fewer than half of the detected dots of
   ordinary size inside the indexed region were indexed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "CalibrationError",
    "DotDetection",
    "Dots",
    "GridMatch",
    "TargetSpec",
    "ThresholdMethod",
    "detect_dots",
    "index_grid",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
ThresholdMethod = Literal["otsu", "adaptive"]

_RING_PX = 2  # width of the background ring outside a grown blob


class CalibrationError(ValueError):
    """A calibration image or point set cannot be used (one-line reason)."""


def _bad(cls: str, name: str, value: object, allowed: str) -> ValueError:
    return ValueError(f"{cls}.{name}={value!r} is out of range: allowed {allowed}")


def _real(cls: str, name: str, value: object, allowed: str, lo: float, hi: float = math.inf,
          *, lo_open: bool = False) -> float:
    ok = isinstance(value, int | float | np.floating | np.integer) and not isinstance(value, bool)
    v = float(value) if ok else math.nan  # type: ignore[arg-type]
    if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
        raise _bad(cls, name, value, allowed)
    return v


def _int(cls: str, name: str, value: object, allowed: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise _bad(cls, name, value, allowed)
    return int(value)


# ----------------------------------------------------------------------------- target


@dataclass(frozen=True)
class TargetSpec:
    """Geometry of a dot calibration target (what the indexing needs to know).

    Parameters
    ----------
    rows, cols : int
        Dot rows (along y) and columns (along x); odd, >= 3: the origin dot is
        the centre one, so indices run over ``|i| <= (cols - 1)/2``,
        ``|j| <= (rows - 1)/2``. A target larger than the field of view is
        fine (the visible part is indexed).
    pitch_mm : float
        Centre distance of neighbouring dots (mm), > 0.
    dot_diameter_mm : float
        Diameter of the ordinary dots (mm), in (0, pitch_mm).
    marker : bool
        Whether the origin dot and the +x dot are enlarged (default True).
    origin_marker_scale, axis_marker_scale : float
        Their diameters relative to ``dot_diameter_mm`` (2.0 and 1.5, as
        :class:`fslab.render.patterns.CalibrationTarget`); ``origin > axis > 1``.
    """

    rows: int = 23
    cols: int = 23
    pitch_mm: float = 5.0
    dot_diameter_mm: float = 1.0
    marker: bool = True
    origin_marker_scale: float = 2.0
    axis_marker_scale: float = 1.5

    def __post_init__(self) -> None:
        c = "TargetSpec"
        for name in ("rows", "cols"):
            value = getattr(self, name)
            n = _int(c, name, value, "odd integers 3..100001", 3, 100001)
            if n % 2 == 0:
                raise _bad(c, name, value, "odd integers 3..100001 (the origin is the centre dot)")
            object.__setattr__(self, name, n)
        p = _real(c, "pitch_mm", self.pitch_mm, "pitch_mm > 0 (mm)", 0.0, lo_open=True)
        object.__setattr__(self, "pitch_mm", p)
        d = _real(c, "dot_diameter_mm", self.dot_diameter_mm,
                  f"0 < dot_diameter_mm < pitch_mm = {p:g} mm", 0.0, p, lo_open=True)
        object.__setattr__(self, "dot_diameter_mm", d)
        if not isinstance(self.marker, bool | np.bool_):
            raise _bad(c, "marker", self.marker, "True or False")
        object.__setattr__(self, "marker", bool(self.marker))
        a = _real(c, "axis_marker_scale", self.axis_marker_scale,
                  "axis_marker_scale > 1 (relative diameter)", 1.0, lo_open=True)
        o = _real(c, "origin_marker_scale", self.origin_marker_scale,
                  f"origin_marker_scale > axis_marker_scale = {a:g} (relative diameter)", a,
                  lo_open=True)
        object.__setattr__(self, "axis_marker_scale", a)
        object.__setattr__(self, "origin_marker_scale", o)

    @classmethod
    def from_scene(cls, calibration: dict[str, object]) -> TargetSpec:
        """From a scene's ``[calibration]`` table (``run.scene["calibration"]``).

        Reads ``rows``, ``cols``, ``pitch_mm``, ``dot_diameter_mm`` (and
        ``marker`` if present); other keys (``shift_mm``, ``size_mm``) are ignored.
        """
        try:
            kw = {k: calibration[k] for k in ("rows", "cols", "pitch_mm", "dot_diameter_mm")}
        except KeyError as exc:
            raise ValueError(f"calibration table lacks {exc.args[0]!r}: need rows, cols, "
                             "pitch_mm, dot_diameter_mm") from None
        return cls(**kw, marker=calibration.get("marker", True))  # type: ignore[arg-type]

    @property
    def half_cols(self) -> int:
        """Largest |i| (column index along x)."""
        return (self.cols - 1) // 2

    @property
    def half_rows(self) -> int:
        """Largest |j| (row index along y)."""
        return (self.rows - 1) // 2


# ----------------------------------------------------------------------------- detection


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
        c = "DotDetection"
        if not isinstance(self.dark_dots, bool | np.bool_):
            raise _bad(c, "dark_dots", self.dark_dots, "True or False")
        if self.threshold not in ("otsu", "adaptive"):
            raise _bad(c, "threshold", self.threshold, "'otsu' or 'adaptive'")
        _int(c, "block_px", self.block_px, "integers 3..4097 (px)", 3, 4097)
        lo = _real(c, "min_area_px", self.min_area_px, "min_area_px >= 1 (px^2)", 1.0)
        if self.max_area_px is not None:
            _real(c, "max_area_px", self.max_area_px, f"max_area_px > min_area_px = {lo:g} px^2",
                  lo, lo_open=True)
        _int(c, "grow_px", self.grow_px, "integers 0..50 (px)", 0, 50)
        _int(c, "border_px", self.border_px, "integers 0..1000 (px)", 0, 1000)
        _real(c, "min_contrast", self.min_contrast, "0 < min_contrast <= 1", 0.0, 1.0,
              lo_open=True)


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


# ----------------------------------------------------------------------------- indexing


@dataclass(frozen=True, eq=False)
class GridMatch:
    """Dots of one image matched to the target lattice.

    Attributes
    ----------
    image_px : ndarray, shape (N, 2)
        Dot centres ``(u, v)`` (px), ordered by j, then i (as
        :meth:`fslab.render.patterns.CalibrationTarget.grid_points_mm`).
    indices : ndarray, shape (N, 2), int
        Lattice indices ``(i, j)``: ``(0, 0)`` the origin dot, ``(1, 0)`` the
        +x marker; i along x, j along y.
    object_mm : ndarray, shape (N, 2)
        ``(x, y) = (i, j) · pitch_mm`` (mm).
    dot_ids : ndarray, shape (N,), int
        Rows of the :class:`Dots` they came from.
    residual_px : ndarray, shape (N,)
        Distance to the global lattice fit (homography + cubic correction), px.
    n_detected : int
        Dots given to the indexing.
    n_outliers : int
        Dots indexed, then rejected by the global fit.
    """

    image_px: FloatArray
    indices: IntArray
    object_mm: FloatArray
    dot_ids: IntArray
    residual_px: FloatArray
    n_detected: int
    n_outliers: int

    def __len__(self) -> int:
        return len(self.image_px)

    def object_xyz_mm(self, z_mm: float) -> FloatArray:
        """Object points on the plane ``z = z_mm``, shape (N, 3), mm."""
        return np.column_stack([self.object_mm, np.full(len(self), float(z_mm))])


def _normalise(p: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Hartley normalisation: returns (T (3x3), normalised points)."""
    m = p.mean(axis=0)
    s = np.sqrt(2.0) / max(float(np.mean(np.linalg.norm(p - m, axis=1))), 1e-12)
    t = np.array([[s, 0.0, -s * m[0]], [0.0, s, -s * m[1]], [0.0, 0.0, 1.0]])
    return t, (p - m) * s


def fit_homography(src: FloatArray, dst: FloatArray) -> FloatArray:
    """Normalised DLT homography ``dst ~ H src`` (least squares), shape (3, 3)."""
    ts, a = _normalise(np.asarray(src, dtype=np.float64))
    td, b = _normalise(np.asarray(dst, dtype=np.float64))
    n = len(a)
    m = np.zeros((2 * n, 9))
    one = np.ones(n)
    m[0::2, 0:3] = np.column_stack([a, one])
    m[0::2, 6:9] = -b[:, :1] * np.column_stack([a, one])
    m[1::2, 3:6] = np.column_stack([a, one])
    m[1::2, 6:9] = -b[:, 1:2] * np.column_stack([a, one])
    _, _, vt = np.linalg.svd(m, full_matrices=False)
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    return h / h[2, 2]


def apply_homography(h: FloatArray, p: FloatArray) -> FloatArray:
    """``H`` applied to points ``p`` (N, 2) → (N, 2)."""
    q = np.column_stack([p, np.ones(len(p))]) @ h.T
    return q[:, :2] / q[:, 2:3]


def _affine(src: FloatArray, dst: FloatArray) -> FloatArray | None:
    """Least-squares affine map (3 x 2 matrix A, dst = [src, 1] @ A), None if degenerate."""
    a = np.column_stack([src, np.ones(len(src))])
    if np.linalg.matrix_rank(a) < 3:
        return None
    sol, *_ = np.linalg.lstsq(a, dst, rcond=None)
    return np.asarray(sol)


def _poly3(p: FloatArray) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    return np.column_stack([np.ones_like(x), x, y, x * x, x * y, y * y,
                            x**3, x * x * y, x * y * y, y**3])


def _global_fit(ij: FloatArray, uv: FloatArray) -> FloatArray:
    """Residuals (N,) px of a homography + cubic correction fit of uv over ij."""
    h = fit_homography(ij, uv)
    pred = apply_homography(h, ij)
    if len(ij) >= 20:
        m = ij.mean(axis=0)
        s = max(float(np.abs(ij - m).max()), 1.0)
        a = _poly3((ij - m) / s)
        if np.linalg.matrix_rank(a) == a.shape[1]:
            coef, *_ = np.linalg.lstsq(a, uv - pred, rcond=None)
            pred = pred + a @ coef
    return np.asarray(np.linalg.norm(uv - pred, axis=1))


def _cross(a: FloatArray, b: FloatArray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _fail(msg: str) -> CalibrationError:
    return CalibrationError(f"index_grid: {msg}")


def _predict(q: tuple[int, int], ij: FloatArray, uv: FloatArray, dq: FloatArray,
             e_x: FloatArray, e_y: FloatArray, step: float) -> tuple[FloatArray, float]:
    """Predicted image position of lattice point ``q`` and the local lattice step (px).

    A homography (>= 6 points) or an affine map (>= 3) fitted to the indexed
    points within 2, 3 or 5 lattice steps (Chebyshev) of ``q``; with fewer, a
    step along the initial axes from the nearest indexed point.
    """
    qa = np.array([[q[0], q[1]]], dtype=np.float64)
    for radius in (2, 3, 5):
        near = dq <= radius
        cnt = int(np.count_nonzero(near))
        if cnt < 3:
            continue
        src, dst = ij[near], uv[near]
        aff = _affine(src, dst)
        if aff is None:
            continue
        loc_step = float(min(np.linalg.norm(aff[0]), np.linalg.norm(aff[1])))
        if cnt >= 6:
            return apply_homography(fit_homography(src, dst), qa)[0], loc_step
        return np.array([q[0], q[1], 1.0]) @ aff, loc_step
    nb = int(np.argmin(dq))
    base = ij[nb]
    return uv[nb] + (q[0] - base[0]) * e_x + (q[1] - base[1]) * e_y, step


def index_grid(
    dots: Dots,
    target: TargetSpec,
    *,
    search_fraction: float = 0.35,
    min_dots: int = 9,
    outlier_sigma: float = 6.0,
    outlier_floor_px: float = 0.1,
    mirrored: bool = False,
) -> GridMatch:
    """Index the dots of a target image on the target lattice (no clicking).

    Parameters
    ----------
    dots : Dots
        From :func:`detect_dots`.
    target : TargetSpec
        Target geometry; ``target.marker`` False indexes relative to the dot
        nearest the centre of the dots with +x the image direction closest
        to +u (only meaningful for a single camera, e.g. a mm/px scale).
    search_fraction : float
        Accept the nearest dot within this fraction of the local lattice
        step of the predicted position (0.05..0.5).
    min_dots : int
        Fewest dots to index (>= 4).
    outlier_sigma, outlier_floor_px : float
        Outlier threshold ``max(outlier_sigma × 1.4826 × median residual,
        outlier_floor_px)`` against the global fit (px).
    mirrored : bool
        The image is mirrored (target seen from below or via a mirror): the
        handedness test is reversed.

    Returns
    -------
    GridMatch

    Raises
    ------
    CalibrationError
        No marker, too few dots, or no lattice (one-line reason).
    """
    sf = _real("index_grid", "search_fraction", search_fraction, "0.05..0.5", 0.05, 0.5)
    md = _int("index_grid", "min_dots", min_dots, "integers >= 4", 4, 10**9)
    _real("index_grid", "outlier_sigma", outlier_sigma, "outlier_sigma > 0", 0.0, lo_open=True)
    _real("index_grid", "outlier_floor_px", outlier_floor_px, "outlier_floor_px >= 0 (px)", 0.0)
    pts = dots.centres_px
    areas = dots.areas_px2
    n = len(pts)
    if n < md:
        raise _fail(f"only {n} dots detected (need >= {md}): not a target image, or the "
                    "wrong dark_dots setting")
    tree = cKDTree(pts)
    k_nn = min(9, n)
    _, idx_nn = tree.query(pts, k=k_nn)
    hand = 1.0 if mirrored else -1.0  # sign of e_x x e_y in (u, v)

    if target.marker:
        origin = int(np.argmax(areas))
        neigh = idx_nn[origin, 1:]
        near4 = neigh[:4]
        axis = int(near4[np.argmax(areas[near4])])
        ordinary = np.array([k for k in neigh if k != axis])
        a_ref = float(np.median(areas[ordinary]))
        r_o = areas[origin] / a_ref
        r_a = areas[axis] / a_ref
        so, sa = target.origin_marker_scale ** 2, target.axis_marker_scale ** 2
        o_lo, o_hi = math.sqrt(so * sa), so * math.sqrt(so / sa)
        a_lo, a_hi = math.sqrt(sa), math.sqrt(so * sa)
        if not o_lo <= r_o <= o_hi:
            raise _fail(f"no origin marker: the largest dot has {r_o:.2f} x the area of its "
                        f"neighbours (the marker: {so:.2f} x, accepted {o_lo:.2f}..{o_hi:.2f})")
        if not a_lo <= r_a <= a_hi:
            raise _fail(f"no +x marker next to the origin dot: its largest neighbour has "
                        f"{r_a:.2f} x the ordinary area (the marker: {sa:.2f} x, accepted "
                        f"{a_lo:.2f}..{a_hi:.2f})")
    else:
        origin = int(np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1)))
        near4 = idx_nn[origin, 1:5]
        d = pts[near4] - pts[origin]
        axis = int(near4[np.argmax(d[:, 0] / np.linalg.norm(d, axis=1))])
    e_x = pts[axis] - pts[origin]
    step = float(np.linalg.norm(e_x))
    if step <= 0:
        raise _fail("the origin and +x dots coincide")
    # +y: of the four nearest neighbours, a perpendicular one on the right side.
    e_y: FloatArray | None = None
    for k in near4:
        d = pts[k] - pts[origin]
        ln = float(np.linalg.norm(d))
        if not 0.5 * step <= ln <= 2.0 * step:
            continue
        sin = _cross(e_x, d) / (step * ln)
        if abs(sin) > 0.7:
            e_y = d if sin * hand > 0 else -d
            break
    if e_y is None:  # no side neighbour: turn e_x by 90 degrees
        e_y = hand * np.array([-e_x[1], e_x[0]])
    if abs(_cross(e_x, e_y)) < 0.2 * step * float(np.linalg.norm(e_y)):
        raise _fail("cannot find the lattice axes around the origin dot")

    hc, hr = target.half_cols, target.half_rows
    found: dict[tuple[int, int], int] = {(0, 0): origin, (1, 0): axis}
    used = {origin, axis}
    tried: dict[tuple[int, int], int] = {}
    steps = ((1, 0), (-1, 0), (0, 1), (0, -1))
    while True:
        cand: set[tuple[int, int]] = set()
        for i, j in found:
            for di, dj in steps:
                q = (i + di, j + dj)
                if q not in found and abs(q[0]) <= hc and abs(q[1]) <= hr:
                    cand.add(q)
        if not cand:
            break
        ij_all = np.array(list(found.keys()), dtype=np.float64)
        uv_all = pts[np.array(list(found.values()))]
        added = 0
        for q in sorted(cand, key=lambda t: (abs(t[0]) + abs(t[1]), t)):
            dq = np.abs(ij_all - np.array(q, dtype=np.float64)).max(axis=1)
            n_near = int(np.count_nonzero(dq <= 5))
            if tried.get(q) == n_near:  # failed before with the same neighbours
                continue
            tried[q] = n_near
            pred, loc_step = _predict(q, ij_all, uv_all, dq, e_x, e_y, step)
            dist, k = tree.query(pred, k=1)
            if dist < sf * loc_step and int(k) not in used:
                found[q] = int(k)
                used.add(int(k))
                ij_all = np.vstack([ij_all, np.array(q, dtype=np.float64)])
                uv_all = np.vstack([uv_all, pts[int(k)]])
                added += 1
        if added == 0:
            break

    ij = np.array(list(found.keys()), dtype=np.int64)
    ids = np.array(list(found.values()), dtype=np.int64)
    n_found = len(ids)
    keep = np.ones(n_found, dtype=bool)
    resid = np.zeros(n_found)
    for _ in range(10):
        if np.count_nonzero(keep) < max(md, 5):
            break
        resid_k = _global_fit(ij[keep].astype(np.float64), pts[ids[keep]])
        resid = np.full(n_found, np.inf)
        resid[keep] = resid_k
        sigma = 1.4826 * float(np.median(resid_k))
        thr = max(outlier_sigma * sigma, outlier_floor_px)
        new_keep = keep & (resid <= thr)
        if np.array_equal(new_keep, keep):
            break
        keep = new_keep
    n_out = int(n_found - np.count_nonzero(keep))
    ij, ids, resid = ij[keep], ids[keep], resid[keep]
    order = np.lexsort((ij[:, 0], ij[:, 1]))  # rows of increasing j, i increasing within
    ij, ids, resid = ij[order], ids[order], resid[order]
    if len(ids) < md:
        raise _fail(f"only {len(ids)} of {n} dots fit a lattice (need >= {md}): not a target "
                    "image, or a wrong TargetSpec")
    # Lattice test: most ordinary-sized dots inside the indexed region must be indexed.
    a_med = float(np.median(areas[ids]))
    ordinary = (areas > 0.5 * a_med) & (areas < 2.0 * a_med)
    lo_uv, hi_uv = pts[ids].min(axis=0), pts[ids].max(axis=0)
    inside = ordinary & np.all((pts >= lo_uv) & (pts <= hi_uv), axis=1)
    n_inside = int(np.count_nonzero(inside))
    n_hit = int(np.count_nonzero(inside[ids]))
    if n_inside > 0 and n_hit < 0.5 * n_inside:
        raise _fail(f"the dots do not form a lattice: only {n_hit} of {n_inside} dots in the "
                    "indexed region fit it (a random pattern, or a wrong TargetSpec)")
    return GridMatch(
        image_px=pts[ids].copy(),
        indices=ij,
        object_mm=ij.astype(np.float64) * target.pitch_mm,
        dot_ids=ids,
        residual_px=resid,
        n_detected=n,
        n_outliers=n_out,
    )
