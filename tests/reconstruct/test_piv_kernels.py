"""The compiled PIV kernels (:mod:`fslab.reconstruct._kernels`) against their SciPy/NumPy
references, and their running without the GIL.

Where the tolerances come from
------------------------------
* Resampling: the kernel evaluates the same B-spline on the same float32 coefficients in
  double precision as ``scipy.ndimage.map_coordinates``; the only difference is the order
  of the additions, so the float32 outputs agree to a few float32 ulps (``rtol`` 1e-6 of
  the image's range).
* Predictor spline: FITPACK's ``bispev`` and the kernel sum the same 16 products in
  double precision: 1e-12 of the field's range.
* Whole PIV: the displacement may differ from the SciPy path's by the float rounding
  above carried through the sub-pixel fit; the bar is 1e-4 px, a hundred times below
  the 0.01 px random error of deformation PIV on clean dot images (Raffel et al. 2018,
  ch. 6.3).
"""

from __future__ import annotations

import threading
import warnings

import numpy as np
import pytest
from numba.core.caching import NullCache
from scipy import ndimage

from fslab.benchmarks import synthetic as syn
from fslab.reconstruct import (
    _correlation,
    _deform,
    _kernels,
    _spline_kernels,
    _validation_kernels,
)
from fslab.reconstruct._correlation import _linear_five, _signed_lags
from fslab.reconstruct._deform import GridInterpolant, prefilter
from fslab.reconstruct.piv import PIVSettings, piv


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    rng = np.random.default_rng(3)
    return ndimage.gaussian_filter(rng.random((70, 83)), 1.2)


def _half_fields(shape: tuple[int, int], scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Half-displacements that send some source points beyond the image (mirror fold)."""
    y, x = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float64)
    return (scale * np.sin(y / 9.0) * np.cos(x / 13.0),
            0.7 * scale * np.cos(y / 7.0 + x / 17.0))


@pytest.mark.parametrize("order", [1, 3, 5])
@pytest.mark.parametrize("scale", [0.4, 6.0])
def test_sample_pair_matches_map_coordinates(image: np.ndarray, order: int,
                                             scale: float) -> None:
    coeff = prefilter(image, order)
    hu, hv = _half_fields(image.shape, scale)
    valid = np.random.default_rng(4).random(image.shape) > 0.2
    rows = np.arange(image.shape[0], dtype=np.float64)[:, None]
    cols = np.arange(image.shape[1], dtype=np.float64)[None, :]
    ref_a, ok_a_ref = _deform._sample(coeff, valid, rows - hv, cols - hu, order)
    ref_b, ok_b_ref = _deform._sample(coeff, valid, rows + hv, cols + hu, order)
    a = np.empty(image.shape, np.float32)
    b = np.empty(image.shape, np.float32)
    ok_a = np.empty(image.shape, bool)
    ok_b = np.empty(image.shape, bool)
    _kernels.sample_pair(coeff, coeff, hu, hv, 0, 0, order, valid, True, a, b, ok_a, ok_b)
    tol = 1e-6 * float(np.ptp(image))
    np.testing.assert_allclose(a, ref_a, rtol=0, atol=tol)
    np.testing.assert_allclose(b, ref_b, rtol=0, atol=tol)
    np.testing.assert_array_equal(ok_a, ok_a_ref)
    np.testing.assert_array_equal(ok_b, ok_b_ref)
    if scale > 1:  # the large field reaches outside the image: the fold is exercised
        assert not ok_a.all() and not ok_b.all()


@pytest.mark.parametrize("ny, nx", [(2, 5), (3, 4), (9, 12), (1, 6)])
def test_grid_interpolant_matches_fitpack(ny: int, nx: int) -> None:
    y = 10.0 + 16.0 * np.arange(ny)
    x = 5.0 + 12.0 * np.arange(nx)
    z = np.sin(y[:, None] / 20.0) + np.cos(x[None, :] / 15.0) * y[:, None] / 50.0
    g = GridInterpolant(y, x, z)
    yq = np.linspace(y[0], y[-1], 37)
    xq = np.linspace(x[0], x[-1], 41)
    ref = g._spline(yq, xq)
    np.testing.assert_allclose(g._inside(yq, xq), ref, rtol=0,
                               atol=1e-12 * max(1.0, float(np.ptp(z))))


def _peak_reference(plane: np.ndarray, a: np.ndarray, b: np.ndarray, radius: int
                    ) -> tuple[np.ndarray, ...]:
    """NumPy reference of :func:`fslab.reconstruct._kernels.peak_search`."""
    n, p, q = plane.shape
    flat = plane.reshape(n, p * q).copy()
    idx = np.argmax(flat, axis=1)
    rows = np.arange(n)
    peak = flat[rows, idx].astype(np.float64)
    iy, ix = np.divmod(idx, q)
    sy, sx = _signed_lags(p)[iy], _signed_lags(q)[ix]
    five = np.stack(_linear_five(a, b, sy, sx))
    off = np.arange(-radius, radius + 1)
    ey = (iy[:, None, None] + off[None, :, None]) % p
    ex = (ix[:, None, None] + off[None, None, :]) % q
    excluded = flat.reshape(n, p, q)
    excluded[rows[:, None, None], ey, ex] = -np.inf
    second = flat.max(axis=1).astype(np.float64)
    return sy, sx, peak, second, five


@pytest.mark.parametrize("mode", ["circular", "linear"])
def test_peak_search_matches_numpy(mode: str) -> None:
    rng = np.random.default_rng(5)
    base = ndimage.gaussian_filter(rng.random((40, 24, 24)), (0, 1, 1))
    shift = rng.integers(-5, 6, size=(40, 2))
    b = np.stack([np.roll(w, tuple(s), axis=(0, 1)) for w, s in zip(base, shift, strict=True)])
    a32 = (base - base.mean(axis=(1, 2), keepdims=True)).astype(np.float32)
    b32 = (b - b.mean(axis=(1, 2), keepdims=True)).astype(np.float32)
    p, q = _correlation.plane_shape((24, 24), mode)  # type: ignore[arg-type]
    import scipy.fft

    plane = scipy.fft.irfft2(scipy.fft.rfft2(b32, s=(p, q)) * np.conj(
        scipy.fft.rfft2(a32, s=(p, q))), s=(p, q)).astype(np.float32)
    got = _kernels.peak_search(plane, a32, b32, 2)
    ref = _peak_reference(plane, a32, b32, 2)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])
    np.testing.assert_array_equal(got[2], ref[2])
    np.testing.assert_array_equal(got[3], ref[3])
    # float64 sums in the kernel, float32 einsum in the reference
    np.testing.assert_allclose(got[4], ref[4], rtol=1e-5, atol=1e-6 * float(np.abs(ref[4]).max()))
    if mode == "circular":
        np.testing.assert_array_equal(got[0], shift[:, 0])
        np.testing.assert_array_equal(got[1], shift[:, 1])


def _field(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return 2.5 * np.sin(2 * np.pi * x / 128), 1.2 * np.cos(2 * np.pi * y / 128)


@pytest.fixture(scope="module")
def pair() -> tuple[np.ndarray, np.ndarray]:
    return syn.make_pair((256, 256), _field, rng=np.random.default_rng(11),
                         max_displacement_px=8.0)


def _scipy_sample_pair(coeff_a: np.ndarray, coeff_b: np.ndarray, hu: np.ndarray,
                       hv: np.ndarray, row0: int, col0: int, order: int, valid: np.ndarray,
                       use_valid: bool, out_a: np.ndarray, out_b: np.ndarray,
                       ok_a: np.ndarray, ok_b: np.ndarray) -> None:
    rows = row0 + np.arange(hu.shape[0], dtype=np.float64)[:, None]
    cols = col0 + np.arange(hu.shape[1], dtype=np.float64)[None, :]
    m = valid if use_valid else None
    out_a[...], ok_a[...] = _deform._sample(coeff_a, m, rows - hv, cols - hu, order)
    out_b[...], ok_b[...] = _deform._sample(coeff_b, m, rows + hv, cols + hu, order)


@pytest.mark.parametrize("settings", [
    PIVSettings(window_px=(16, 16), n_passes=3, initial_window_px=(64, 64), max_refine=0),
    PIVSettings(window_px=(24, 24), interpolation_order=5, correlation="linear"),
], ids=["w16-cubic", "w24-quintic-linear"])
def test_piv_matches_the_scipy_path(pair: tuple[np.ndarray, np.ndarray],
                                    settings: PIVSettings,
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole PIV with the kernels against the same PIV with SciPy's map_coordinates,
    FITPACK and the NumPy peak search in their place."""
    a, b = pair
    mask = np.ones(a.shape, dtype=bool)
    mask[100:130, 40:90] = False  # partial windows and source points off the pattern
    fast = piv(a, b, settings=settings, mask=mask)
    with monkeypatch.context() as mp:
        # the modules import their kernels where they run: patch them at the source
        mp.setattr(_kernels, "sample_pair", _scipy_sample_pair)
        mp.setattr(GridInterpolant, "_inside", lambda self, yc, xc: self._spline(yc, xc))
        mp.setattr(_kernels, "peak_search", _peak_reference)
        ref = piv(a, b, settings=settings, mask=mask)
    assert np.array_equal(np.isnan(fast.u_px), np.isnan(ref.u_px))
    assert np.isfinite(fast.u_px).sum() > 0.8 * fast.u_px.size
    assert np.nanmax(np.abs(fast.u_px - ref.u_px)) < 1e-4
    assert np.nanmax(np.abs(fast.v_px - ref.v_px)) < 1e-4


def test_kernels_compile_without_the_gil_and_are_cached() -> None:
    for kernel in _kernels.KERNELS + _spline_kernels.KERNELS + _validation_kernels.KERNELS:
        assert kernel.targetoptions["nogil"] is True, kernel.py_func.__name__
        # cache=True gives the dispatcher an on-disk cache instead of numba's NullCache
        assert not isinstance(kernel._cache, NullCache), kernel.py_func.__name__


def test_sample_pair_from_threads_at_once(image: np.ndarray) -> None:
    """Four threads resampling at once give the serial result (no shared scratch)."""
    coeff = prefilter(image, 3)
    hu, hv = _half_fields(image.shape, 2.0)
    valid = np.ones((1, 1), dtype=bool)

    def run() -> tuple[np.ndarray, np.ndarray]:
        a = np.empty(image.shape, np.float32)
        b = np.empty(image.shape, np.float32)
        oa = np.empty(image.shape, bool)
        ob = np.empty(image.shape, bool)
        _kernels.sample_pair(coeff, coeff, hu, hv, 0, 0, 3, valid, False, a, b, oa, ob)
        return a, b

    serial = run()
    results: list[tuple[np.ndarray, np.ndarray]] = []
    lock = threading.Lock()

    def worker() -> None:
        out = run()
        with lock:
            results.append(out)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 4
    for a, b in results:
        np.testing.assert_array_equal(a, serial[0])
        np.testing.assert_array_equal(b, serial[1])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_centre_windows_matches_numpy(dtype: type) -> None:
    rng = np.random.default_rng(6)
    win = (100.0 * rng.random((30, 16, 20)) + 50.0).astype(dtype)
    centred, energy = _kernels.centre_windows(win)
    ref = (win - win.astype(np.float64).mean(axis=(1, 2), keepdims=True)).astype(np.float32)
    # one float32 rounding of values of size ~50: a few 1e-6 relative
    np.testing.assert_allclose(centred, ref, rtol=0, atol=1e-5)
    # the energy sums in float64; the float32 rounding of each value (relative 6e-8)
    # is all that may separate it from the energy of the windows returned
    c64 = centred.astype(np.float64)
    np.testing.assert_allclose(energy, np.einsum("nij,nij->n", c64, c64), rtol=1e-6)
    assert centred.dtype == np.float32 and np.abs(centred.mean(axis=(1, 2))).max() < 1e-4


@pytest.mark.parametrize("k", [1, 8, 24])
def test_nanmedian_matches_numpy(k: int) -> None:
    from fslab.reconstruct._validation import _nanmedian_last

    rng = np.random.default_rng(7)
    a = rng.normal(size=(13, 11, k))
    a[rng.random(a.shape) < 0.3] = np.nan
    a[0, 0, :] = np.nan  # all NaN: NaN
    a[1, 1, :] = 2.5  # ties
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the all-NaN slice
        ref = np.nanmedian(a, axis=-1)
    np.testing.assert_array_equal(_nanmedian_last(a), ref)  # bit for bit, NaN where NaN


@pytest.mark.parametrize("order", [3, 5])
@pytest.mark.parametrize("shape", [(70, 83), (1, 9), (2, 5)])
def test_prefilter_matches_spline_filter(order: int, shape: tuple[int, int]) -> None:
    img = np.random.default_rng(8).random(shape) * 200.0
    ref = ndimage.spline_filter(img, order=order, mode="mirror", output=np.float32)
    # the same recursions in double precision, rounded to float32 after each axis:
    # a float32 ulp of the coefficients at most
    np.testing.assert_allclose(prefilter(img, order), ref, rtol=0,
                               atol=2.0 * float(np.spacing(np.float32(np.abs(ref).max()))))


def test_centre_windows_at_reads_the_windows_of_centre_windows() -> None:
    """Reading and centring the windows in one pass gives the copied windows' values bit
    for bit (the same float64 sums in the same order)."""
    rng = np.random.default_rng(9)
    img = (100.0 * rng.random((61, 53)) + 20.0).astype(np.float32)
    tops = rng.integers(0, 61 - 12, size=25)
    lefts = rng.integers(0, 53 - 9, size=25)
    win = np.stack([img[t:t + 12, lft:lft + 9] for t, lft in zip(tops, lefts, strict=True)])
    ref = _kernels.centre_windows(win)
    got = _kernels.centre_windows_at(img, tops, lefts, 12, 9)
    np.testing.assert_array_equal(got[0], ref[0])
    np.testing.assert_array_equal(got[1], ref[1])


def test_correlate_image_windows_matches_correlate_windows() -> None:
    rng = np.random.default_rng(10)
    img_a = ndimage.gaussian_filter(rng.random((80, 90)), 1.0).astype(np.float32)
    img_b = np.roll(img_a, (2, -3), axis=(0, 1))
    tops, lefts = (c.ravel() for c in np.meshgrid(np.arange(0, 80 - 16 + 1, 8),
                                                   np.arange(0, 90 - 16 + 1, 8), indexing="ij"))
    wa = np.stack([img_a[t:t + 16, lft:lft + 16] for t, lft in zip(tops, lefts, strict=True)])
    wb = np.stack([img_b[t:t + 16, lft:lft + 16] for t, lft in zip(tops, lefts, strict=True)])
    for mode in ("circular", "linear"):
        ref = _correlation.correlate_windows(wa, wb, mode=mode)  # type: ignore[arg-type]
        got = _correlation.correlate_image_windows(img_a, img_b, (tops, lefts), (tops, lefts),
                                                   (16, 16), mode=mode)  # type: ignore[arg-type]
        for name in ("dx_px", "dy_px", "peak_ratio", "peak_height", "usable"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), err_msg=name)
    # the windows are the right ones: the integer peak is the shift (away from the edge
    # the roll brings in; the sub-pixel part carries the random pattern's asymmetry)
    inner = (tops >= 2) & (lefts + 16 + 3 <= 90)
    np.testing.assert_array_equal(np.rint(got.dy_px[inner]), 2.0)
    np.testing.assert_array_equal(np.rint(got.dx_px[inner]), -3.0)


def test_correlate_image_windows_refuses_windows_beyond_the_image() -> None:
    img = np.zeros((40, 40), np.float32)
    ok = (np.array([0, 24]), np.array([0, 24]))
    with pytest.raises(ValueError, match="reaches beyond"):
        _correlation.correlate_image_windows(img, img, ok, (np.array([0, 25]), ok[1]), (16, 16))
    with pytest.raises(ValueError, match="reaches beyond"):
        _correlation.correlate_image_windows(img, img, (np.array([-1, 0]), ok[1]), ok, (16, 16))


def test_peak_search_takes_the_first_of_equal_maxima() -> None:
    """Ties go to the first index in row-major order (``numpy.argmax``), and the second
    peak is the tie outside the excluded block."""
    plane = np.zeros((1, 16, 16), np.float32)
    plane[0, 9, 3] = plane[0, 4, 12] = plane[0, 4, 13] = 5.0
    plane[0, 5, 11] = 4.0  # inside the block around (4, 12): not the second peak
    a = np.ones((1, 16, 16), np.float32)
    sy, sx, peak, second, _ = _kernels.peak_search(plane, a, a, 2)
    assert (int(sy[0]), int(sx[0])) == (4, -4)  # index (4, 12): lag (4, 12 - 16)
    assert peak[0] == 5.0 and second[0] == 5.0  # the maximum at (9, 3)
    plane[0, 9, 3] = 1.0
    _, _, _, second, _ = _kernels.peak_search(plane, a, a, 2)
    assert second[0] == 1.0


@pytest.mark.parametrize("shape, radius", [((31, 27), 1), ((5, 1), 1), ((2, 7), 2),
                                           ((14, 12), 3)])
def test_median_test_scores_match_numpy(shape: tuple[int, int], radius: int) -> None:
    """The compiled residuals of the normalized median test are the NumPy path's bit for
    bit (the same medians, the same arithmetic), NaN neighbours and short axes included."""
    from fslab.reconstruct._validation import _median_test_scores, _odd_pad

    rng = np.random.default_rng(12)
    u = rng.normal(size=shape)
    v = rng.normal(size=shape)
    u[rng.random(shape) < 0.2] = np.nan
    v[rng.random(shape) < 0.1] = np.nan
    got = (np.empty(shape), np.empty(shape), np.empty(shape), np.empty(shape, np.int64))
    _validation_kernels.median_test_scores(_odd_pad(u, radius),
                                           _odd_pad(v, radius), radius, 0.1,
                                           np.ones(shape, dtype=bool), *got)
    ref = _median_test_scores(u, v, radius, 0.1)
    for name, g, r in zip(("score", "norm_u", "norm_v", "count"), got, ref, strict=True):
        np.testing.assert_array_equal(g, r, err_msg=name)
    assert np.isfinite(got[0]).any() and np.isnan(got[0]).any()


@pytest.mark.parametrize("radius", [1, 2])
def test_median_test_rescored_near_removed_vectors_only(radius: int) -> None:
    """Recomputing the residuals only within ``radius`` of the vectors removed (those at
    the grid's edge and corners included, whose odd reflection changes too) gives those of
    the whole grid, bit for bit."""
    from fslab.reconstruct._validation import _median_test_scores, _Scores

    rng = np.random.default_rng(13)
    u = rng.normal(size=(17, 15))
    v = rng.normal(size=(17, 15))
    scores = _Scores(u.shape)
    scores.update(u, v, radius, 0.1, None)
    removed = rng.random(u.shape) < 0.08
    removed[0, 0] = removed[-1, 7] = removed[4, -1] = True
    u[removed] = np.nan
    v[removed] = np.nan
    scores.update(u, v, radius, 0.1, removed)
    ref = _median_test_scores(u, v, radius, 0.1)
    got = (scores.score, scores.norm_u, scores.norm_v, scores.count)
    for name, g, r in zip(("score", "norm_u", "norm_v", "count"), got, ref, strict=True):
        np.testing.assert_array_equal(g, r, err_msg=name)
