"""Compiled (numba) kernels of the PIV: B-spline resampling and the correlation peak.

Every kernel is compiled with ``nogil=True`` (it runs without Python's global
interpreter lock, so the threads of :mod:`fslab.reconstruct.piv` and
:mod:`fslab.reconstruct._deform` that call it on different blocks of rows or chunks
of windows run on different cores at once) and ``cache=True`` (the machine code is
kept next to this file's ``__pycache__`` and a later process loads it instead of
compiling again).  The kernels are serial: the callers split the work into blocks
and run them on a thread pool, which works under any numba threading layer and from
any number of caller threads (a ``parallel=True`` kernel entered by two Python
threads at once aborts the process under numba's default ``workqueue`` layer).

The resampling reproduces ``scipy.ndimage.map_coordinates(coeff, ..., order=k,
prefilter=False, mode="mirror")`` for ``k`` in 1, 3, 5: the same fold of an
out-of-range coordinate and of the spline's support into the image, the same
B-spline weights, in double precision (``tests/reconstruct/test_piv_kernels.py``
compares the two).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

__all__ = [
    "KERNELS",
    "centre_windows",
    "centre_windows_at",
    "peak_search",
    "sample_pair",
    "spline_coefficients",
]




@numba.njit(inline="always", nogil=True, cache=True)
def _fold_coordinate(x: float, n: int) -> float:
    """A coordinate folded into ``[0, n - 1]`` as SciPy's ``mirror`` mode folds it."""
    if n <= 1:
        return 0.0
    period = 2.0 * n - 2.0
    if x < 0.0:
        x = period * math.floor(-x / period) + x
        x = x + period if x <= 1.0 - n else -x
    elif x > n - 1.0:
        x -= period * math.floor(x / period)
        if x >= n:
            x = period - x
    return x


@numba.njit(inline="always", nogil=True, cache=True)
def _fold_index(i: int, n: int) -> int:
    """An index of the spline support folded into ``[0, n)`` (``mirror``: -1 -> 1)."""
    if n <= 1:
        return 0
    period = 2 * n - 2
    i = i % period  # Python semantics: 0 <= i < period
    if i >= n:
        i = period - i
    return i


@numba.njit(inline="always", nogil=True, cache=True)
def _bspline5(u: float) -> float:
    """Centred quintic B-spline ``beta5(u)`` (truncated-power form)."""
    s = 0.0
    binom = (1.0, 6.0, 15.0, 20.0, 15.0, 6.0, 1.0)
    for k in range(7):
        t = u + 3.0 - k
        if t > 0.0:
            s += (-1.0) ** k * binom[k] * t**5
    return s / 120.0


@numba.njit(inline="always", nogil=True, cache=True)
def _weights(t: float, order: int, w: npt.NDArray[np.float64]) -> None:
    """B-spline weights of the ``order + 1`` nodes from ``floor(x) - order // 2`` on,
    ``t = x - floor(x)``."""
    if order == 1:
        w[0] = 1.0 - t
        w[1] = t
    elif order == 3:
        z = 1.0 - t
        w[0] = z * z * z / 6.0
        w[1] = (t * t * (t - 2.0) * 3.0 + 4.0) / 6.0
        w[2] = (z * z * (z - 2.0) * 3.0 + 4.0) / 6.0
        w[3] = 1.0 - w[0] - w[1] - w[2]
    else:
        total = 0.0
        for j in range(order):
            w[j] = _bspline5(t + 2.0 - j)
            total += w[j]
        w[order] = 1.0 - total


@numba.njit(inline="always", nogil=True, cache=True)
def _interpolate(coeff: npt.NDArray[np.float32], y: float, x: float, order: int,
                 wy: npt.NDArray[np.float64], wx: npt.NDArray[np.float64],
                 iy: npt.NDArray[np.int64], ix: npt.NDArray[np.int64]) -> float:
    """Spline of ``order`` on the coefficients ``coeff`` at ``(y, x)`` (mirror boundary)."""
    h, w = coeff.shape
    y = _fold_coordinate(y, h)
    x = _fold_coordinate(x, w)
    fy = math.floor(y)
    fx = math.floor(x)
    _weights(y - fy, order, wy)
    _weights(x - fx, order, wx)
    y0 = int(fy) - order // 2
    x0 = int(fx) - order // 2
    for k in range(order + 1):
        iy[k] = _fold_index(y0 + k, h)
        ix[k] = _fold_index(x0 + k, w)
    acc = 0.0
    for k in range(order + 1):
        row = 0.0
        r = iy[k]
        for m in range(order + 1):
            row += wx[m] * coeff[r, ix[m]]
        acc += wy[k] * row
    return acc


@numba.njit(nogil=True, cache=True)
def _interpolate_at(coeff: npt.NDArray[np.float32], y: float, x: float, order: int,
                    wy: npt.NDArray[np.float64], wx: npt.NDArray[np.float64],
                    iy: npt.NDArray[np.int64], ix: npt.NDArray[np.int64]) -> float:
    """:func:`_interpolate` as a call of its own, not inlined: the pixels near the edges
    and the orders other than 3 take it, and the cubic loop of :func:`sample_pair` stays
    small."""
    return _interpolate(coeff, y, x, order, wy, wx, iy, ix)


@numba.njit(inline="always", nogil=True, cache=True)
def _cubic_inside(coeff: npt.NDArray[np.float32], y: float, x: float) -> float:
    """Cubic B-spline at ``(y, x)`` whose 4 x 4 support lies inside the image (no fold)."""
    fy = math.floor(y)
    fx = math.floor(x)
    t = y - fy
    z = 1.0 - t
    y0 = z * z * z / 6.0
    y1 = (t * t * (t - 2.0) * 3.0 + 4.0) / 6.0
    y2 = (z * z * (z - 2.0) * 3.0 + 4.0) / 6.0
    y3 = 1.0 - y0 - y1 - y2
    t = x - fx
    z = 1.0 - t
    x0 = z * z * z / 6.0
    x1 = (t * t * (t - 2.0) * 3.0 + 4.0) / 6.0
    x2 = (z * z * (z - 2.0) * 3.0 + 4.0) / 6.0
    x3 = 1.0 - x0 - x1 - x2
    r = int(fy) - 1
    c = int(fx) - 1
    acc = 0.0
    for k, wk in enumerate((y0, y1, y2, y3)):
        acc += wk * (x0 * coeff[r + k, c] + x1 * coeff[r + k, c + 1]
                     + x2 * coeff[r + k, c + 2] + x3 * coeff[r + k, c + 3])
    return acc


@numba.njit(nogil=True, cache=True)
def sample_pair(coeff_a: npt.NDArray[np.float32], coeff_b: npt.NDArray[np.float32],
                half_u: npt.NDArray[np.float64], half_v: npt.NDArray[np.float64],
                row0: int, col0: int, order: int, valid: npt.NDArray[np.bool_],
                use_valid: bool, out_a: npt.NDArray[np.float32],
                out_b: npt.NDArray[np.float32], ok_a: npt.NDArray[np.bool_],
                ok_b: npt.NDArray[np.bool_]) -> None:
    """Symmetric resampling of a block: ``A(x - d/2)`` and ``B(x + d/2)``.

    Parameters
    ----------
    coeff_a, coeff_b : (H, W) float32
        B-spline coefficients of the two images (order 3, 5) or the images (order 1).
    half_u, half_v : (R, C) float64
        Half the predictor displacement at the pixels ``row0 + i``, ``col0 + j``.
    row0, col0 : int
        Image row and column of the block's first pixel.
    order : int
        B-spline order, 1, 3 or 5.
    valid : (H, W) bool
        Valid pattern (read only where ``use_valid``), at the nearest source pixel.
    use_valid : bool
        Whether ``valid`` is used.
    out_a, out_b : (R, C) float32
        The resampled images (written).
    ok_a, ok_b : (R, C) bool
        Whether the source point lies inside the image (``-0.5 .. size - 0.5``) and, with
        ``use_valid``, on a valid pixel (written).
    """
    h, w = coeff_a.shape
    nr, nc = half_u.shape
    wy = np.empty(6)
    wx = np.empty(6)
    iy = np.empty(6, dtype=np.int64)
    ix = np.empty(6, dtype=np.int64)
    cubic = order == 3
    for i in range(nr):
        row = float(row0 + i)
        for j in range(nc):
            col = float(col0 + j)
            dy = half_v[i, j]
            dx = half_u[i, j]
            ya, xa, yb, xb = row - dy, col - dx, row + dy, col + dx
            # order 3 with the 4 x 4 support inside the image: no fold, and the source
            # inside the image (most pixels)
            if cubic and 1.0 <= ya < h - 3.0 and 1.0 <= xa < w - 3.0:
                out_a[i, j] = _cubic_inside(coeff_a, ya, xa)
                ok_a[i, j] = not use_valid or _source_ok(ya, xa, h, w, valid, use_valid)
            else:
                out_a[i, j] = _interpolate_at(coeff_a, ya, xa, order, wy, wx, iy, ix)
                ok_a[i, j] = _source_ok(ya, xa, h, w, valid, use_valid)
            if cubic and 1.0 <= yb < h - 3.0 and 1.0 <= xb < w - 3.0:
                out_b[i, j] = _cubic_inside(coeff_b, yb, xb)
                ok_b[i, j] = not use_valid or _source_ok(yb, xb, h, w, valid, use_valid)
            else:
                out_b[i, j] = _interpolate_at(coeff_b, yb, xb, order, wy, wx, iy, ix)
                ok_b[i, j] = _source_ok(yb, xb, h, w, valid, use_valid)


@numba.njit(inline="always", nogil=True, cache=True)
def _source_ok(y: float, x: float, h: int, w: int, valid: npt.NDArray[np.bool_],
               use_valid: bool) -> bool:
    """Inside the image (``-0.5 .. size - 0.5``) and, with ``use_valid``, on a valid pixel
    (the nearest one)."""
    inside = (y >= -0.5) and (y <= h - 0.5) and (x >= -0.5) and (x <= w - 0.5)
    if inside and use_valid:
        ry = min(max(int(np.rint(y)), 0), h - 1)
        rx = min(max(int(np.rint(x)), 0), w - 1)
        inside = valid[ry, rx]
    return inside


@numba.njit(inline="always", nogil=True, cache=True)
def _five_products(a: npt.NDArray[np.float32], b: npt.NDArray[np.float32], n: int,
                   ly: int, lx: int, padded: npt.NDArray[np.float32],
                   five: npt.NDArray[np.float64]) -> None:
    """``sum a(x) b(x + s) / n(s)`` over the pixels where both windows ``n`` overlap at the
    lag ``s = (ly, lx)`` and its four neighbours, into ``five[:, n]`` (up, centre, down,
    left, right; NaN for a lag beyond the window).

    One pass over ``a``: window ``b`` is copied into ``padded`` (``(h + 4, w + 4)``) inside
    a border of zeros, so that the five products at every pixel of ``a`` whose centre lag
    reaches within one pixel of ``b`` are the overlap sums, the pixels beyond ``b`` adding
    zero; five independent chains of additions the CPU overlaps.
    """
    _, h, w = a.shape
    padded[:, :] = 0.0
    for i in range(h):
        for j in range(w):
            padded[i + 2, j + 2] = b[n, i, j]
    s_up = s_c = s_dn = s_l = s_r = 0.0
    for i in range(max(0, -ly - 1), min(h, h - ly + 1)):
        r = i + ly + 2
        for j in range(max(0, -lx - 1), min(w, w - lx + 1)):
            av = float(a[n, i, j])
            c = j + lx + 2
            s_up += av * padded[r - 1, c]
            s_c += av * padded[r, c]
            s_dn += av * padded[r + 1, c]
            s_l += av * padded[r, c - 1]
            s_r += av * padded[r, c + 1]
    _overlap_mean(five, 0, n, s_up, ly - 1, lx, h, w)
    _overlap_mean(five, 1, n, s_c, ly, lx, h, w)
    _overlap_mean(five, 2, n, s_dn, ly + 1, lx, h, w)
    _overlap_mean(five, 3, n, s_l, ly, lx - 1, h, w)
    _overlap_mean(five, 4, n, s_r, ly, lx + 1, h, w)


@numba.njit(inline="always", nogil=True, cache=True)
def _overlap_mean(five: npt.NDArray[np.float64], m: int, n: int, total: float, ly: int,
                  lx: int, h: int, w: int) -> None:
    """``five[m, n]``: the sum ``total`` at lag ``(ly, lx)`` over its ``(h - |ly|)(w - |lx|)``
    overlapping pixels (NaN for a lag beyond the window)."""
    if abs(ly) >= h or abs(lx) >= w:
        five[m, n] = math.nan
    else:
        five[m, n] = total / ((h - abs(ly)) * (w - abs(lx)))


@numba.njit(nogil=True, cache=True, fastmath={"nnan", "nsz"})
def _row_max(row: npt.NDArray[np.floating]) -> float:
    """The highest value of a row of a correlation plane (``-inf`` for an empty row).

    A plain reduction the compiler vectorises: the planes come from finite windows, so
    they hold no NaN (``nnan``), and the sign of a zero maximum does not matter
    (``nsz``).
    """
    m = row[0]
    for j in range(1, row.size):
        m = max(m, row[j])
    return m


@numba.njit(nogil=True, cache=True)
def peak_search(plane: npt.NDArray[np.floating], a: npt.NDArray[np.float32],
                b: npt.NDArray[np.float32], radius: int
                ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64],
                           npt.NDArray[np.float64], npt.NDArray[np.float64],
                           npt.NDArray[np.float64]]:
    """Integer peak, second peak and the five linear correlations around the peak.

    Parameters
    ----------
    plane : (N, P, Q)
        Correlation planes (FFT index order: lag 0 at index 0).
    a, b : (N, h, w) float32
        The centred windows the planes were made from.
    radius : int
        Half-size of the block around the highest peak that the second peak excludes
        (cyclic, as the plane is).

    Returns
    -------
    sy, sx : (N,) int64
        Signed lag of the highest value (the first one, as ``numpy.argmax``).
    peak, second : (N,) float64
        The highest value and the highest one outside the block (``-inf`` if none).
    five : (5, N) float64
        Linear correlation per overlapping pixel at the peak's lag and its four
        neighbours: up, centre, down, left, right (NaN beyond the window).
    """
    n, p, q = plane.shape
    sy = np.empty(n, dtype=np.int64)
    sx = np.empty(n, dtype=np.int64)
    peak = np.empty(n)
    second = np.empty(n)
    five = np.empty((5, n))
    rowmax = np.empty(p, dtype=plane.dtype)
    padded = np.empty((a.shape[1] + 4, a.shape[2] + 4), dtype=np.float32)
    for k in range(n):
        # one pass over the plane: the maximum of every row
        for i in range(p):
            rowmax[i] = _row_max(plane[k, i])
        # the first row holding the highest value, then its first column (numpy.argmax)
        by = 0
        for i in range(1, p):
            if rowmax[i] > rowmax[by]:
                by = i
        best = rowmax[by]
        bx = 0
        for j in range(q):
            if plane[k, by, j] == best:
                bx = j
                break
        # the second peak: the rows away from the block by their maximum, the rows
        # through it by their columns outside it
        other = -math.inf
        for i in range(p):
            dy = i - by if i >= by else i - by + p  # (i - by) % p, without a division
            if dy <= radius or dy >= p - radius:
                for j in range(q):
                    dx = j - bx if j >= bx else j - bx + q  # (j - bx) % q
                    if dx <= radius or dx >= q - radius:
                        continue
                    val = plane[k, i, j]
                    if val > other:
                        other = val
            elif rowmax[i] > other:
                other = rowmax[i]
        ly = ((by + p // 2) % p) - p // 2
        lx = ((bx + q // 2) % q) - q // 2
        sy[k] = ly
        sx[k] = lx
        peak[k] = best
        second[k] = other
        _five_products(a, b, k, ly, lx, padded, five)
    return sy, sx, peak, second, five


@numba.njit(nogil=True, cache=True)
def centre_windows(win: npt.NDArray[np.floating]
                   ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """Each window minus its mean, as float32, and its energy ``sum a²`` (sums in float64).

    Parameters
    ----------
    win : (N, h, w) grey values, C-contiguous

    Returns
    -------
    centred : (N, h, w) float32
    energy : (N,) float64
    """
    n, h, w = win.shape
    # the stack as one image of N windows one above the other
    return centre_windows_at(win.reshape(n * h, w), np.arange(n) * h,
                             np.zeros(n, dtype=np.int64), h, w)


@numba.njit(nogil=True, cache=True)
def centre_windows_at(image: npt.NDArray[np.floating], tops: npt.NDArray[np.intp],
                      lefts: npt.NDArray[np.intp], h: int, w: int
                      ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """:func:`centre_windows` of the ``(h, w)`` windows of ``image`` with top-left corners
    ``(tops, lefts)``, read from the image in the same pass (no copy of the windows first).

    The corners must lie inside the image with the whole window (the caller checks).

    Returns
    -------
    centred : (N, h, w) float32
    energy : (N,) float64
    """
    n = tops.size
    out = np.empty((n, h, w), dtype=np.float32)
    energy = np.empty(n)
    for k in range(n):
        t = tops[k]
        lft = lefts[k]
        # four partial sums over the columns j % 4: independent chains the CPU overlaps
        s0 = s1 = s2 = s3 = 0.0
        for i in range(h):
            row = image[t + i, lft:lft + w]
            j = 0
            while j + 4 <= w:
                s0 += row[j]
                s1 += row[j + 1]
                s2 += row[j + 2]
                s3 += row[j + 3]
                j += 4
            while j < w:
                s0 += row[j]
                j += 1
        mean = ((s0 + s1) + (s2 + s3)) / (h * w)
        s0 = s1 = s2 = s3 = 0.0
        for i in range(h):
            row = image[t + i, lft:lft + w]
            dst = out[k, i]
            j = 0
            while j + 4 <= w:
                v0 = row[j] - mean
                v1 = row[j + 1] - mean
                v2 = row[j + 2] - mean
                v3 = row[j + 3] - mean
                dst[j] = v0
                dst[j + 1] = v1
                dst[j + 2] = v2
                dst[j + 3] = v3
                s0 += v0 * v0
                s1 += v1 * v1
                s2 += v2 * v2
                s3 += v3 * v3
                j += 4
            while j < w:
                v0 = row[j] - mean
                dst[j] = v0
                s0 += v0 * v0
                j += 1
        energy[k] = (s0 + s1) + (s2 + s3)
    return out, energy


@numba.njit(nogil=True, cache=True)
def spline_coefficients(image: npt.NDArray[np.floating], order: int
                        ) -> npt.NDArray[np.float32]:
    """B-spline coefficients (order 3 or 5, ``mirror``) of an image, as float32.

    ``scipy.ndimage.spline_filter(image, order, mode="mirror", output=np.float32)``: the
    columns are filtered first and stored as float32, then the rows, as SciPy does.
    """
    h, w = image.shape
    if order == 3:
        poles = np.array([math.sqrt(3.0) - 2.0])
    else:
        poles = np.array([
            math.sqrt(67.5 - math.sqrt(4436.25)) + math.sqrt(26.25) - 6.5,
            math.sqrt(67.5 + math.sqrt(4436.25)) - math.sqrt(26.25) - 6.5,
        ])
    out = np.empty((h, w), dtype=np.float32)
    # _LANES lines at once, each line a column of the buffer: the recursions run along
    # the buffer's rows over contiguous lanes (vectorised)
    buf = np.empty((max(h, w), _LANES))
    for j0 in range(0, w, _LANES):
        lanes = min(_LANES, w - j0)
        for i in range(h):
            for m in range(lanes):
                buf[i, m] = image[i, j0 + m]
        _filter_lanes(buf[:h, :lanes], poles)
        for i in range(h):
            for m in range(lanes):
                out[i, j0 + m] = buf[i, m]
    for i0 in range(0, h, _LANES):
        lanes = min(_LANES, h - i0)
        for m in range(lanes):
            for j in range(w):
                buf[j, m] = out[i0 + m, j]
        _filter_lanes(buf[:w, :lanes], poles)
        for m in range(lanes):
            for j in range(w):
                out[i0 + m, j] = buf[j, m]
    return out


#: Lines the prefilter runs through its recursions at once.
_LANES = 16


@numba.njit(inline="always", nogil=True, cache=True)
def _filter_lanes(lines: npt.NDArray[np.float64], poles: npt.NDArray[np.float64]) -> None:
    """B-spline interpolation prefilter of every column of ``lines`` (n, L) in place, all L
    at once, ``mirror`` boundary: gain, then per pole the causal and anti-causal
    first-order recursions with their exact mirror initialisations (Unser 1999, IEEE
    Signal Process. Mag. 16(6), 22-38; SciPy's ``ni_splines.c``)."""
    n, lanes = lines.shape
    if n <= 1:
        return
    gain = 1.0
    for z in poles:
        gain *= (1.0 - z) * (1.0 - 1.0 / z)
    for i in range(n):
        for m in range(lanes):
            lines[i, m] *= gain
    c0 = np.empty(lanes)
    for z in poles:
        z_n_1 = z ** (n - 1)
        for m in range(lanes):
            c0[m] = lines[0, m] + z_n_1 * lines[n - 1, m]
        z_i = z
        for i in range(1, n - 1):
            for m in range(lanes):
                c0[m] += z_i * (lines[i, m] + z_n_1 * lines[n - 1 - i, m])
            z_i *= z
        for m in range(lanes):
            lines[0, m] = c0[m] / (1.0 - z_n_1 * z_n_1)
        for i in range(1, n):
            for m in range(lanes):
                lines[i, m] += z * lines[i - 1, m]
        for m in range(lanes):
            lines[n - 1, m] = (z * lines[n - 2, m] + lines[n - 1, m]) * z / (z * z - 1.0)
        for i in range(n - 2, -1, -1):
            for m in range(lanes):
                lines[i, m] = z * (lines[i + 1, m] - lines[i, m])


#: The public compiled kernels (their dispatchers: ``targetoptions`` holds ``nogil``).
KERNELS = (sample_pair, peak_search, centre_windows, centre_windows_at, spline_coefficients)
