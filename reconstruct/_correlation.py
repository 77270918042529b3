"""Batched FFT cross-correlation of interrogation windows with sub-pixel peak fit.

All windows of a chunk are correlated at once: an ``(N, h, w)`` stack goes
through one batched ``scipy.fft.rfft2`` per image (:func:`_cross_plane`); the
integer peak, the second peak and the direct five-point correlation around the peak
come from one compiled pass over the planes
(:func:`fslab.reconstruct._kernels.peak_search`, without the GIL); the 3-point
sub-pixel fit and the peak ratio are vectorised over ``N``.  No Python loop runs per
window.

Sign convention: the correlation plane is ``R(s) = sum_x a(x) b(x + s)``, so
when window ``b`` shows the pattern of ``a`` moved by ``+d`` (``b(x) = a(x - d)``)
the peak is at ``s = d``.  Lags ``s = (s_y, s_x)`` are in px, ``s_x`` along
columns, ``s_y`` along rows, positive toward larger index.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
import numpy.typing as npt
import scipy.fft

# The compiled kernels (numba) are imported where they run, so that importing the PIV's
# settings and types (as the FCD and flow commands do) does not load numba.

__all__ = [
    "CorrelationMode",
    "SubpixelMethod",
    "WindowCorrelation",
    "correlate_image_windows",
    "correlate_windows",
    "plane_shape",
    "subpixel_offset",
]

SubpixelMethod = Literal["gauss3", "parabolic", "centroid"]
CorrelationMode = Literal["circular", "linear"]

FloatArray = npt.NDArray[np.floating]
BoolArray = npt.NDArray[np.bool_]

#: Half-size of the square excluded around the highest peak when looking for the
#: second peak (a 5 x 5 block: the main peak of a 3-4 px dot is 2-3 px wide).
PEAK_EXCLUSION_RADIUS = 2


@dataclass(frozen=True)
class WindowCorrelation:
    """Peak of the correlation of ``N`` window pairs.

    Attributes
    ----------
    dx_px, dy_px : (N,) float64
        Displacement of window b relative to window a (px; x along columns, y
        along rows, positive toward larger index).  NaN where ``usable`` is False.
    peak_ratio : (N,) float64
        Highest peak over the highest value outside a 5 x 5 block around it
        (>= 1; ~1 for uncorrelated windows).  NaN where not usable.
    peak_height : (N,) float64
        Normalised correlation coefficient at the integer peak (<= ~1).
    usable : (N,) bool
        False for windows with zero variance (blank, or fully masked).
    """

    dx_px: npt.NDArray[np.float64]
    dy_px: npt.NDArray[np.float64]
    peak_ratio: npt.NDArray[np.float64]
    peak_height: npt.NDArray[np.float64]
    usable: BoolArray


def plane_shape(window: tuple[int, int], mode: CorrelationMode) -> tuple[int, int]:
    """FFT size ``(P, Q)`` used for an ``(h, w)`` window.

    ``"circular"`` uses the window size itself.  ``"linear"`` zero-pads to a fast
    FFT length >= 1.5 times the window, which keeps every lag with
    ``|s| <= size // 2`` free of wrap-around.
    """
    h, w = window
    if mode == "circular":
        return h, w
    return (
        scipy.fft.next_fast_len(h + h // 2 + 1, real=True),
        scipy.fft.next_fast_len(w + w // 2 + 1, real=True),
    )


@lru_cache(maxsize=32)
def _linear_weight(
    window: tuple[int, int], plane: tuple[int, int]
) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """Per-lag factor undoing the triangular overlap bias of zero-padded correlation.

    Returns ``h w / ((h - |s_y|) (w - |s_x|))`` for ``|s| <= size // 2`` (0 outside)
    and the boolean mask of the lags outside that search region.
    """
    h, w = window
    p, q = plane
    sy = _signed_lags(p)
    sx = _signed_lags(q)
    fy = np.where(np.abs(sy) <= h // 2, h / np.maximum(h - np.abs(sy), 1), np.nan)
    fx = np.where(np.abs(sx) <= w // 2, w / np.maximum(w - np.abs(sx), 1), np.nan)
    wgt = fy[:, None] * fx[None, :]
    outside = ~np.isfinite(wgt)
    return np.where(outside, 0.0, wgt).astype(np.float32), outside


def _signed_lags(n: int) -> npt.NDArray[np.int64]:
    """Lag of each FFT index: ``0, 1, ..., -2, -1`` (range ``[-n//2, n - n//2 - 1]``)."""
    k = np.arange(n)
    return ((k + n // 2) % n) - n // 2


def _centre(
    win: FloatArray, weight: BoolArray | None
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """Subtract each window's mean over its valid pixels; zero the invalid ones.

    Returns the centred ``(N, h, w)`` float32 stack and its energy ``sum a²`` (N,).
    """
    if weight is None:  # one compiled pass, without the GIL
        from fslab.reconstruct._kernels import centre_windows

        centred, energy64 = centre_windows(np.ascontiguousarray(win))
        return centred, energy64
    a = np.array(win, dtype=np.float32)  # a private copy, modified in place below
    m = weight.astype(np.float32)
    n = m.sum(axis=(1, 2), keepdims=True)
    a -= (a * m).sum(axis=(1, 2), keepdims=True) / np.maximum(n, 1.0)
    a *= m
    energy = np.einsum("nij,nij->n", a, a).astype(np.float64)
    return a, energy


def _linear_five(
    a: npt.NDArray[np.float32], b: npt.NDArray[np.float32],
    sy: npt.NDArray[np.int64], sx: npt.NDArray[np.int64],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Linear correlation per overlapping pixel at each window's lag ``(sy, sx)`` and its four
    neighbours: ``(up, centre, down, left, right)``, each ``(N,)``.

    The NumPy reference of what :func:`fslab.reconstruct._kernels.peak_search` computes
    (the tests compare the two).

    ``R(s) = sum a(x) b(x + s) / n(s)`` over the ``n(s) = (h - |s_y|)(w - |s_x|)`` pixels
    ``x`` with ``x`` and ``x + s`` both in the window: no wrap-around, and no bias toward
    zero lag from the shrinking overlap.  The windows are grouped by their lag, so each
    group is five products of array slices.
    """
    n, h, w = a.shape
    out = np.empty((5, n), dtype=np.float64)
    lags = sy * (2 * w + 1) + sx
    order = np.argsort(lags, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(lags[order]) != 0])
    steps = ((-1, 0), (0, 0), (1, 0), (0, -1), (0, 1))
    for sel in np.split(order, starts[1:]):
        y0 = int(sy[sel[0]])
        x0 = int(sx[sel[0]])
        ag = a[sel] if sel.size < n else a
        bg = b[sel] if sel.size < n else b
        for k, (ky, kx) in enumerate(steps):
            ly, lx = y0 + ky, x0 + kx
            if abs(ly) >= h or abs(lx) >= w:
                out[k, sel] = np.nan
                continue
            pa = ag[:, max(0, -ly):h - max(0, ly), max(0, -lx):w - max(0, lx)]
            pb = bg[:, max(0, ly):h - max(0, -ly), max(0, lx):w - max(0, -lx)]
            out[k, sel] = np.einsum("nij,nij->n", pa, pb) / ((h - abs(ly)) * (w - abs(lx)))
    return out[0], out[1], out[2], out[3], out[4]


def subpixel_offset(
    left: FloatArray, centre: FloatArray, right: FloatArray, method: SubpixelMethod
) -> npt.NDArray[np.float64]:
    """Sub-pixel offset of a peak from three samples at lags -1, 0, +1 (vectorised).

    ``gauss3`` fits a Gaussian through the three values (exact for a Gaussian
    peak; falls back to ``parabolic`` where a value is <= 0), ``parabolic`` a
    parabola, ``centroid`` takes the 3-point centre of mass of the positive
    parts.  Offsets are clipped to ``[-1, 1]``; a degenerate fit gives 0.
    """
    lm = np.asarray(left, dtype=np.float64)
    c = np.asarray(centre, dtype=np.float64)
    r = np.asarray(right, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        den_p = 2.0 * (lm - 2.0 * c + r)
        par = np.where(den_p < 0, (lm - r) / den_p, 0.0)
        if method == "parabolic":
            off = par
        elif method == "gauss3":
            pos = (lm > 0) & (c > 0) & (r > 0)
            ll = np.log(np.where(pos, lm, 1.0))
            lc = np.log(np.where(pos, c, 1.0))
            lr = np.log(np.where(pos, r, 1.0))
            den_g = 2.0 * (ll - 2.0 * lc + lr)
            gau = np.where(den_g < 0, (ll - lr) / den_g, 0.0)
            off = np.where(pos, gau, par)
        elif method == "centroid":
            lp, cp, rp = np.maximum(lm, 0), np.maximum(c, 0), np.maximum(r, 0)
            tot = lp + cp + rp
            off = np.where(tot > 0, (rp - lp) / tot, 0.0)
        else:  # pragma: no cover - guarded by PIVSettings
            raise ValueError(f"subpixel = {method!r}: allowed 'gauss3', 'parabolic', 'centroid'")
    off = np.where(np.isfinite(off), off, 0.0)
    return np.clip(off, -1.0, 1.0)


def _cross_plane(a: npt.NDArray[np.float32], b: npt.NDArray[np.float32],
                 plane: tuple[int, int], workers: int) -> npt.NDArray[np.float32]:
    """Cyclic cross-correlation planes ``R(s) = sum_x a(x) b(x + s)`` of two ``(N, h, w)``
    float32 stacks, zero-padded to ``plane`` ``(P, Q)``: ``irfft2(conj(rfft2 a) rfft2 b)``
    by ``scipy.fft`` (pocketfft, without the GIL) on ``workers`` threads, in float32."""
    fa = scipy.fft.rfft2(a, s=plane, workers=workers)
    fb = scipy.fft.rfft2(b, s=plane, workers=workers)
    fb *= np.conjugate(fa, out=fa)  # in place: no temporary spectrum
    del fa
    out: npt.NDArray[np.float32] = scipy.fft.irfft2(fb, s=plane, workers=workers,
                                                    overwrite_x=True)
    return out


def correlate_windows(
    win_a: FloatArray,
    win_b: FloatArray,
    *,
    weight_a: BoolArray | None = None,
    weight_b: BoolArray | None = None,
    mode: CorrelationMode = "circular",
    subpixel: SubpixelMethod = "gauss3",
    workers: int = -1,
) -> WindowCorrelation:
    """Cross-correlate ``N`` window pairs and locate the peak to sub-pixel accuracy.

    Parameters
    ----------
    win_a, win_b : (N, h, w) array
        Interrogation windows of the first and second image (grey values).
    weight_a, weight_b : (N, h, w) bool, optional
        True where a pixel is valid (pattern present, inside the image).  The
        window mean is taken over the valid pixels and invalid pixels are set to
        zero, so they add nothing to the correlation.
    mode : {"circular", "linear"}
        The plane the integer peak is searched in.  ``circular``: FFT of the window
        size, periodic correlation (lags ``-h//2 .. h - h//2 - 1``).  ``linear``:
        zero-padded (no wrap-around), lags limited to ``|s| <= size // 2`` and divided
        by the overlap fraction ``(1 - |s_y|/h)(1 - |s_x|/w)``, which removes the bias
        toward zero displacement that zero padding otherwise gives.
    subpixel : {"gauss3", "parabolic", "centroid"}
        Estimator applied separately along rows and columns, in both modes to the
        linear correlation per overlapping pixel at the integer peak and its four
        neighbours (computed directly, not read from the plane): neither wrap-around
        nor the shrinking overlap biases it.
    workers : int
        Threads of the FFTs (``scipy.fft``'s ``workers``; -1: one per CPU).

    Returns
    -------
    WindowCorrelation
        Displacement of b relative to a (px), peak ratio, peak height, usability.

    Notes
    -----
    The plane is normalised by ``sqrt(sum a² sum b²)`` so the peak height is a
    correlation coefficient.  Memory: about ``24 N P Q`` bytes (``plane_shape``).
    """
    if win_a.shape != win_b.shape or win_a.ndim != 3:
        raise ValueError(
            f"window stacks must both be (N, h, w); got {win_a.shape} and {win_b.shape}"
        )
    a, ea = _centre(win_a, weight_a)
    b, eb = _centre(win_b, weight_b)
    return _correlate_centred(a, ea, b, eb, mode, subpixel, workers)


def correlate_image_windows(
    image_a: npt.NDArray[np.float32],
    image_b: npt.NDArray[np.float32],
    corners_a: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]],
    corners_b: tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]],
    window: tuple[int, int],
    *,
    mode: CorrelationMode = "circular",
    subpixel: SubpixelMethod = "gauss3",
    workers: int = -1,
) -> WindowCorrelation:
    """:func:`correlate_windows` of the unmasked ``window`` ``(h, w)`` of two images at
    top-left corners ``(tops, lefts)``, read and centred in one compiled pass
    (:func:`fslab.reconstruct._kernels.centre_windows_at`) instead of copied out first.

    Raises
    ------
    ValueError
        A window reaching beyond its image, or corner arrays of different lengths.
    """
    from fslab.reconstruct._kernels import centre_windows_at

    h, w = window
    stacks = []
    for name, img, (tops, lefts) in (("a", image_a, corners_a), ("b", image_b, corners_b)):
        if tops.shape != lefts.shape or tops.shape != corners_a[0].shape:
            raise ValueError(f"image {name}: corner arrays of shapes {tops.shape} and "
                             f"{lefts.shape}; need one shape {corners_a[0].shape}")
        if tops.size and (tops.min() < 0 or lefts.min() < 0 or tops.max() + h > img.shape[0]
                          or lefts.max() + w > img.shape[1]):
            raise ValueError(f"image {name} {img.shape}: a {h}x{w} px window at the corners "
                             "given reaches beyond it")
        stacks.append(centre_windows_at(img, tops, lefts, h, w))
    (a, ea), (b, eb) = stacks
    return _correlate_centred(a, ea, b, eb, mode, subpixel, workers)


def _correlate_centred(
    a: npt.NDArray[np.float32], ea: npt.NDArray[np.float64],
    b: npt.NDArray[np.float32], eb: npt.NDArray[np.float64],
    mode: CorrelationMode, subpixel: SubpixelMethod, workers: int,
) -> WindowCorrelation:
    """The correlation of centred window stacks ``a``, ``b`` with energies ``ea``, ``eb``."""
    from fslab.reconstruct._kernels import peak_search

    _, h, w = a.shape
    usable = (ea > 0) & (eb > 0)
    p, q = plane_shape((h, w), mode)
    plane = _cross_plane(a, b, (p, q), workers)
    if mode == "linear":
        wgt, outside = _linear_weight((h, w), (p, q))
        plane *= wgt[None, :, :]
        plane[:, outside] = -np.inf

    # Integer peak from the plane; the sub-pixel fit from the linear correlation there;
    # the second peak: the maximum outside a (2r+1)² block around the first (one
    # compiled pass over the planes, without the GIL).
    sy, sx, peak, second, five = peak_search(plane, a, b, PEAK_EXCLUSION_RADIUS)
    del plane
    up, centre, down, left, right = five
    dy = sy + subpixel_offset(up, centre, down, subpixel)
    dx = sx + subpixel_offset(left, centre, right, subpixel)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(second > 0, peak / second, np.inf)
    ratio = np.where(peak > 0, ratio, 0.0)
    # Normalised so that the peak height is a correlation coefficient.
    height = peak / np.sqrt(np.where(usable, ea * eb, 1.0))

    nan = np.float64(np.nan)
    return WindowCorrelation(
        dx_px=np.where(usable, dx, nan),
        dy_px=np.where(usable, dy, nan),
        peak_ratio=np.where(usable, ratio, nan),
        peak_height=np.where(usable, height, nan),
        usable=usable,
    )
