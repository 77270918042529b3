"""Symmetric (central-difference) image deformation for multi-pass PIV.

Given a predictor displacement ``d(x)`` on the PIV grid, both images are
resampled half-way toward each other::

    A'(x) = A(x - d(x)/2),      B'(x) = B(x + d(x)/2)

so a window of ``A'`` and the same window of ``B'`` see the same pattern when
``d`` is right, and the correction measured between them belongs to the
window centre ``x``, the midpoint of the pair (Wereley & Meinhart 2001;
Scarano 2002).  The predictor is interpolated from the grid to every pixel
with a bicubic interpolating spline (second-order Taylor continuation beyond
the outer grid centres).  Pixels are resampled with a B-spline of order 1, 3 or 5
on coefficients prefiltered once per image (``spline_filter``'s values), by the
compiled kernel :func:`fslab.reconstruct._kernels.sample_pair`, which gives
``scipy.ndimage.map_coordinates``'s values (``_sample`` keeps that SciPy path, the
reference of the tests and OpenCV's path of the coarse passes).  The kernel and the
predictor's spline (:func:`fslab.reconstruct._spline_kernels.tensor_spline`, FITPACK's values)
run without the GIL, so the blocks of rows deform on all cores at once.

Why B-splines rather than ``cv2.remap(INTER_CUBIC)``: OpenCV quantises the
sub-pixel position to 1/32 px (``INTER_BITS = 5``) and uses the Keys
(a = -0.75) cubic-convolution kernel.  Measured on exact dot images (e⁻²
diameter 3.6 px, 32 px windows, converged refinement), the error of a uniform
shift as a function of the shift (the deformation's "peak locking") peaks at
-0.037 px with ``cv2.remap``, +0.043 px with bilinear and +0.007 px with the
cubic B-spline (+0.002 px with order 5); see also Astarita & Cardone 2005
(Exp. Fluids 38, 233-243).  OpenCV is still used, where speed matters more
than accuracy, for the coarse passes whose result is only a predictor.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.interpolate import RectBivariateSpline

from fslab.cpus import usable_cpus

# The compiled kernels (numba) are imported where they run: importing this module (the
# PIV's types) does not load numba.

__all__ = ["GridInterpolant", "binomial_smooth", "deform_symmetric", "prefilter"]

FloatArray = npt.NDArray[np.floating]
BoolArray = npt.NDArray[np.bool_]

#: Rows per deformation block: bounds the temporary coordinate arrays
#: (about 40 bytes per pixel of a block) independently of the image size.
BLOCK_ROWS = 256


class GridInterpolant:
    """Smooth interpolation of a gridded field to arbitrary pixel rows/columns.

    Parameters
    ----------
    y_px : (ny,) increasing row coordinates of the grid (px)
    x_px : (nx,) increasing column coordinates of the grid (px)
    values : (ny, nx) finite values

    Notes
    -----
    An interpolating tensor-product spline (cubic when the grid has >= 4 points
    along an axis, lower order otherwise) inside the grid.  Beyond the
    outermost grid centres (the outer half of the edge windows) the field is
    continued by its second-order Taylor expansion at the nearest edge point:
    a constant continuation would bias edge vectors in any gradient, a linear
    one in any curvature (about 0.03 px at the edge of a 3 px, 200 px
    wavelength sinusoid with 32 px windows).  Extrapolated values are clipped
    to the grid's value range widened by 25 % of it on each side.
    """

    def __init__(
        self, y_px: npt.ArrayLike, x_px: npt.ArrayLike, values: npt.ArrayLike
    ) -> None:
        y = np.asarray(y_px, dtype=np.float64)
        x = np.asarray(x_px, dtype=np.float64)
        z = np.asarray(values, dtype=np.float64)
        if z.shape != (y.size, x.size):
            raise ValueError(f"values shape {z.shape} does not match grid ({y.size}, {x.size})")
        if not np.all(np.isfinite(z)):
            raise ValueError("GridInterpolant needs finite values (fill NaNs first)")
        if y.size == 1:  # constant along y: two nodes with equal values
            y = np.array([y[0] - 1.0, y[0] + 1.0])
            z = np.vstack([z, z])
        if x.size == 1:
            x = np.array([x[0] - 1.0, x[0] + 1.0])
            z = np.hstack([z, z])
        lo, hi = float(z.min()), float(z.max())
        margin = 0.25 * (hi - lo)
        self._v_lim = (lo - margin, hi + margin)
        self._y_lim = (float(y[0]), float(y[-1]))
        self._x_lim = (float(x[0]), float(x[-1]))
        self._ky, self._kx = min(3, y.size - 1), min(3, x.size - 1)
        self._spline = RectBivariateSpline(y, x, z, kx=self._ky, ky=self._kx, s=0)
        ty, tx, c = self._spline.tck
        self._knots = (np.asarray(ty), np.asarray(tx))
        self._coef = np.asarray(c).reshape(ty.size - self._ky - 1, tx.size - self._kx - 1)

    def _inside(
        self, yc: npt.NDArray[np.float64], xc: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """The spline on the tensor grid ``yc x xc`` (inside the grid's span): FITPACK's
        ``bispev`` values, from a compiled kernel that runs without the GIL."""
        from fslab.reconstruct._spline_kernels import tensor_spline

        ky, kx = self._ky, self._kx
        return tensor_spline(self._knots[0], self._knots[1], self._coef, ky, kx, yc, xc)

    def _slope(
        self,
        axis: int,
        yq: npt.NDArray[np.float64],
        xq: npt.NDArray[np.float64],
        direction: npt.NDArray[np.float64],
    ) -> npt.NDArray[np.float64]:
        """First derivative along ``axis`` (0 = y, 1 = x) at edge points ``(yq, xq)``."""
        spl = self._spline
        k = self._ky if axis == 0 else self._kx
        if k >= 2:
            return spl(yq, xq, dx=1) if axis == 0 else spl(yq, xq, dy=1)
        # Piecewise linear: one-sided difference back into the grid (exact).
        step = 0.5
        if axis == 0:
            back = yq - np.sign(direction) * step
            f0 = spl(yq, xq)
            f1 = np.stack([spl(b, xq)[0] for b in back])
            res: npt.NDArray[np.float64] = (f0 - f1) / (np.sign(direction)[:, None] * step)
            return res
        back = xq - np.sign(direction) * step
        f0 = spl(yq, xq)
        f1 = np.stack([spl(yq, b)[:, 0] for b in back], axis=1)
        res = (f0 - f1) / (np.sign(direction)[None, :] * step)
        return res

    def __call__(self, y_px: npt.ArrayLike, x_px: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Evaluate on the tensor grid ``y_px x x_px``: returns ``(len(y), len(x))``."""
        yq = np.atleast_1d(np.asarray(y_px, dtype=np.float64))
        xq = np.atleast_1d(np.asarray(x_px, dtype=np.float64))
        yc = np.clip(yq, *self._y_lim)
        xc = np.clip(xq, *self._x_lim)
        out = self._inside(yc, xc)
        dy = yq - yc
        dx = xq - xc
        rows = np.flatnonzero(dy)
        cols = np.flatnonzero(dx)
        # Second-order Taylor continuation from the nearest grid edge point.
        # FITPACK differentiates only below the spline degree: a linear axis
        # (2 grid points) takes its slope by a finite difference, and second
        # derivatives are used only on cubic axes.
        spl = self._spline
        if rows.size:
            d = dy[rows, None]
            out[rows, :] += self._slope(0, yc[rows], xc, dy[rows]) * d
            if self._ky >= 3:
                out[rows, :] += 0.5 * spl(yc[rows], xc, dx=2) * d**2
        if cols.size:
            d = dx[None, cols]
            out[:, cols] += self._slope(1, yc, xc[cols], dx[cols]) * d
            if self._kx >= 3:
                out[:, cols] += 0.5 * spl(yc, xc[cols], dy=2) * d**2
        if rows.size and cols.size and self._ky >= 2 and self._kx >= 2:
            out[np.ix_(rows, cols)] += (
                spl(yc[rows], xc[cols], dx=1, dy=1) * dy[rows, None] * dx[None, cols]
            )
        # Extrapolation is bounded: within 25 % of the grid's value range beyond
        # it (a linear gradient continued half a step stays well inside), so a
        # badly resolved coarse grid cannot throw the predictor off the image.
        if rows.size:
            out[rows, :] = np.clip(out[rows, :], *self._v_lim)
        if cols.size:
            out[:, cols] = np.clip(out[:, cols], *self._v_lim)
        return out


def binomial_smooth(values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """3 x 3 binomial filter ``[1 2 1]/4`` per axis of a finite gridded field.

    Used on the predictor between passes.  A correlation window averages the
    residual over itself, so a displacement mode at the grid's Nyquist
    wavelength (window = 2 steps at 50 % overlap) is invisible to the next
    correction and would survive every pass; the binomial filter removes it
    (transfer ``cos²(k h / 2)``: 0 at Nyquist, > 0.94 for wavelengths > 12
    steps).  The grid is extended by odd reflection so linear fields pass
    unchanged, at the edges too.  Axes with fewer than 3 points are left alone.
    """
    z = np.asarray(values, dtype=np.float64)
    for axis in (0, 1):
        if z.shape[axis] < 3:
            continue
        width = [(0, 0), (0, 0)]
        width[axis] = (1, 1)
        p = np.pad(z, width, mode="reflect", reflect_type="odd")
        lo = [slice(None), slice(None)]
        mid = [slice(None), slice(None)]
        hi = [slice(None), slice(None)]
        lo[axis], mid[axis], hi[axis] = slice(0, -2), slice(1, -1), slice(2, None)
        z = 0.25 * p[tuple(lo)] + 0.5 * p[tuple(mid)] + 0.25 * p[tuple(hi)]
    return z


def prefilter(image: FloatArray, order: int) -> npt.NDArray[np.float32]:
    """B-spline coefficients of an image (once per image, reused by every pass).

    ``scipy.ndimage.spline_filter(image, order, mode="mirror", output=np.float32)``'s
    values, from the compiled :func:`fslab.reconstruct._kernels.spline_coefficients`,
    which runs without the GIL (the two images of a pair are filtered on two cores).
    """
    if order <= 1:
        return np.asarray(image, dtype=np.float32)
    from fslab.reconstruct._kernels import spline_coefficients

    out: npt.NDArray[np.float32] = spline_coefficients(np.ascontiguousarray(image), order)
    return out


def _sample(
    coeff: npt.NDArray[np.float32],
    valid: BoolArray | None,
    yy: npt.NDArray[np.float64],
    xx: npt.NDArray[np.float64],
    order: int,
) -> tuple[npt.NDArray[np.float32], BoolArray]:
    """Resample at ``(yy, xx)``; validity = inside the image and in ``valid``.

    ``order`` 1, 3, 5: B-spline of that order on prefiltered coefficients
    (``scipy.ndimage.map_coordinates``: the reference the compiled
    :func:`fslab.reconstruct._kernels.sample_pair` is tested against);
    ``order`` 0 (internal code): ``cv2.remap`` cubic convolution on the raw image.
    """
    h, w = coeff.shape
    img: npt.NDArray[np.float32]
    if order == 0:
        img = np.asarray(
            cv2.remap(coeff, xx.astype(np.float32), yy.astype(np.float32),
                      interpolation=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT_101),
            dtype=np.float32,
        )
    else:
        img = ndimage.map_coordinates(
            coeff, (yy, xx), order=order, prefilter=False, mode="mirror", output=np.float32
        )
    inside = (yy >= -0.5) & (yy <= h - 0.5) & (xx >= -0.5) & (xx <= w - 0.5)
    if valid is not None:
        iy = np.clip(np.rint(yy).astype(np.intp), 0, h - 1)
        ix = np.clip(np.rint(xx).astype(np.intp), 0, w - 1)
        inside &= valid[iy, ix]
    return img, np.asarray(inside, dtype=bool)


def deform_symmetric(
    coeff_a: npt.NDArray[np.float32],
    coeff_b: npt.NDArray[np.float32],
    u_field: GridInterpolant,
    v_field: GridInterpolant,
    *,
    order: int,
    valid: BoolArray | None = None,
    row_range: tuple[int, int] | None = None,
    col_range: tuple[int, int] | None = None,
    pool: ThreadPoolExecutor | None = None,
) -> tuple[
    npt.NDArray[np.float32], npt.NDArray[np.float32], BoolArray | None, BoolArray | None
]:
    """Deform both images symmetrically by ``-d/2`` (A) and ``+d/2`` (B).

    Parameters
    ----------
    coeff_a, coeff_b : (H, W) float32
        Output of :func:`prefilter` for image A and B (same ``order``).
    u_field, v_field : GridInterpolant
        Predictor ``u`` (along columns) and ``v`` (along rows), px.
    order : int
        B-spline order of the image interpolation (1, 3 or 5), or 0 for
        OpenCV's cubic convolution (``cv2.remap``, INTER_CUBIC), about 10x
        faster and biased by up to 0.04 px; then ``coeff_a``/``coeff_b`` are the
        raw images.
    valid : (H, W) bool, optional
        True where the pattern is valid (the mask, shared by both images).
    row_range, col_range : (start, stop), optional
        Only this part of the image is deformed (the area the windows cover);
        the rest of the output is zero / invalid and is not looked at when
        deciding whether every pixel is valid.
    pool : ThreadPoolExecutor, optional
        Where the blocks of rows run (the caller's pool); default a pool of one thread
        per CPU (up to 8) for this call.

    Returns
    -------
    a_def, b_def : (H, W) float32
        ``A(x - d/2)`` and ``B(x + d/2)``.
    valid_a, valid_b : (H, W) bool or None
        Pixels whose source lies inside the image (and in ``valid``); ``None``
        when every pixel is valid.
    """
    h, w = coeff_a.shape
    r0, r1 = row_range if row_range is not None else (0, h)
    c0, c1 = col_range if col_range is not None else (0, w)
    a_def = np.zeros((h, w), dtype=np.float32)
    b_def = np.zeros((h, w), dtype=np.float32)
    va = np.zeros((h, w), dtype=bool)
    vb = np.zeros((h, w), dtype=bool)
    cols = np.arange(c0, c1, dtype=np.float64)

    use_valid = valid is not None
    valid_arr = valid if valid is not None else np.ones((1, 1), dtype=bool)

    def block(start: int) -> None:
        stop = min(start + BLOCK_ROWS, r1)
        rows = np.arange(start, stop, dtype=np.float64)
        hu = 0.5 * u_field(rows, cols)
        hv = 0.5 * v_field(rows, cols)
        if order == 0:
            a, ma = _sample(coeff_a, valid, rows[:, None] - hv, cols[None, :] - hu, order)
            b, mb = _sample(coeff_b, valid, rows[:, None] + hv, cols[None, :] + hu, order)
            a_def[start:stop, c0:c1] = a
            b_def[start:stop, c0:c1] = b
            va[start:stop, c0:c1] = ma
            vb[start:stop, c0:c1] = mb
            return
        from fslab.reconstruct._kernels import sample_pair

        shape = hu.shape
        a = np.empty(shape, dtype=np.float32)
        b = np.empty(shape, dtype=np.float32)
        ma = np.empty(shape, dtype=bool)
        mb = np.empty(shape, dtype=bool)
        sample_pair(coeff_a, coeff_b, hu, hv, start, c0, order, valid_arr, use_valid,
                    a, b, ma, mb)
        a_def[start:stop, c0:c1] = a
        b_def[start:stop, c0:c1] = b
        va[start:stop, c0:c1] = ma
        vb[start:stop, c0:c1] = mb

    starts = list(range(r0, r1, BLOCK_ROWS))
    workers = min(len(starts), usable_cpus(), 8)
    if pool is not None and len(starts) > 1:
        list(pool.map(block, starts))
    elif workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as own:
            list(own.map(block, starts))
    else:
        for s in starts:
            block(s)
    # Outside the deformed range nothing is read by the windows.
    return (
        a_def,
        b_def,
        None if va[r0:r1, c0:c1].all() else va,
        None if vb[r0:r1, c0:c1].all() else vb,
    )
