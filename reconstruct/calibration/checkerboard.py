r"""Checkerboard targets: inner corners found, refined and indexed on the board's lattice.

Pure numpy/OpenCV (no Mitsuba, no renderer): it works on real camera images. The
result is a :class:`~fslab.reconstruct.calibration.indexing.GridMatch`, as for a
dot target, so a checkerboard plane image serves the same calibration.
:class:`CheckerboardSpec` is the board and how its axes are fixed.

What the image must show
------------------------
The **whole board**, every inner corner of it, with a light margin around the
outer squares: OpenCV's detectors find a board of the given size only, never a
part of one. A board cut by the image edge, hidden in part, or of another size
than ``corners_x`` x ``corners_y`` fails with a one-line
:class:`~fslab.reconstruct.calibration.CalibrationError` saying which (a
visible part of another size is named with its size).

Finding the corners
-------------------
1. The image (float in about [0, 1], or integers of any depth) is stretched to
   8 bits between its 0.1 and 99.9 percentiles for OpenCV only; the
   measurement below reads the unclipped image.
2. ``cv2.findChessboardCornersSBWithMeta`` with ``CALIB_CB_LARGER``, so that a
   board larger than the given size is reported as such instead of a part of
   it being returned; if it fails, ``cv2.findChessboardCorners`` and
   ``cv2.cornerSubPix``, checked in the same way.
3. Every corner is refined by point symmetry. A checkerboard corner, blurred
   by any point-symmetric point-spread function and pixel, is point-symmetric
   about the corner whatever the perspective (the two edges are straight lines
   through it, opposite sectors have one colour). So the corner ``c`` is where
   the first moment ``Σ w(p − c) (I(p) − Ī) (p − c)`` over the pixels ``p``
   vanishes, ``w`` a Gaussian of width 0.2 × the shortest square side at the
   corner (1..8 px), tapered to zero at 3.5 widths, ``Ī`` its weighted mean;
   Newton iterations from OpenCV's position. On exactly rendered boards (16-20
   px squares, 64 samples per pixel, cameras vertical and at 35°) OpenCV's
   positions are off by 0.02-0.07 px RMS and up to 0.3 px
   (``findChessboardCornersSB``), 0.05-0.08 px RMS (``cornerSubPix``);
   refined, 0.007-0.010 px RMS without noise (the sampling of sharp edges on
   the pixel grid; less with optical blur), 0.013-0.015 px RMS with 1 %
   noise. What is not point-symmetric biases it: a brightness gradient (0.02
   px for a brightness changing by 20 % across a 320 px image with 20 px
   squares, 0.05 px for 50 %; it grows with the square of the width) and a
   lens distortion that bends the edges within the window.

Indexing
--------
Lattice indices ``(i, j)`` (object ``x = i·pitch_mm``, ``y = j·pitch_mm``),
``(0, 0)`` the origin corner:

1. origin: the corner at the centre of the board (``origin="centre"``; an odd
   number of inner corners along both axes), or the corner nearest a pixel
   given by hand (``origin="pixel"``, ``origin_px``; within half a square of it);
2. +x: of the four lattice directions at the origin, the one closest to the
   image direction ``x_axis`` (``"+u"``, ``"-u"``, ``"+v"``, ``"-v"``); it must
   be within 40° of it (a board at 45° is ambiguous); for a board of
   ``corners_x != corners_y`` that direction must have ``corners_x`` corners,
   so a hint turned by 90° is caught;
3. +y from right-handedness, as for a dot target
   (:mod:`~fslab.reconstruct.calibration.indexing`): seen from the cameras on
   the +z side, ``e_x × e_y`` in ``(u, v)`` is negative (``mirrored`` flips it);
4. corners whose refinement fails (no convergence, a window leaving the image)
   or that a global fit (homography plus a cubic correction) rejects, residual
   above ``max(outlier_sigma × robust σ, outlier_floor_px)``, are dropped
   (``n_outliers``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.calibration._common import CalibrationError, FloatArray
from fslab.reconstruct.calibration.indexing import GridMatch, _global_fit
from fslab.sections import IMAGE_DIRECTION_UV, IMAGE_DIRECTIONS, ImageDirection
from fslab.validate import boolean, choice, field, integer, real, real_pair, store

__all__ = ["CheckerboardOrigin", "CheckerboardSpec", "find_checkerboard"]

CheckerboardOrigin = Literal["centre", "pixel"]

_MAX_AXIS_DEG = 40.0  # largest angle between x_axis and the chosen lattice direction
_STRETCH_PERCENT = 0.1  # the 8-bit copy for OpenCV spans these percentiles
_WIDTH_FRACTION = 0.2  # refinement window width / local square side
_WIDTH_PX = (1.0, 8.0)  # its bounds (px)
_CUT = 3.5  # window cut (widths)


# ----------------------------------------------------------------------------- board


@dataclass(frozen=True)
class CheckerboardSpec:
    """A checkerboard calibration target and how its object axes are fixed.

    Parameters
    ----------
    corners_x, corners_y : int
        Inner corners (where four squares meet) along the board's x and y
        axes, >= 3 each; a board of 10 x 8 squares has 9 x 7.
    pitch_mm : float
        Side of a square (mm), > 0.
    origin : {"centre", "pixel"}
        Which inner corner is (0, 0, 0): the one at the centre of the board
        (``corners_x`` and ``corners_y`` odd), or the one nearest
        ``origin_px``.
    origin_px : (float, float) or None
        ``(u, v)`` (px) near the origin corner (within half a square), for
        ``origin="pixel"`` only; per camera, as the board appears in it.
    x_axis : {"+u", "-u", "+v", "-v"}
        Image direction that the board's +x axis runs closest to (within
        40°); +y follows from right-handedness.
    """

    corners_x: int
    corners_y: int
    pitch_mm: float
    origin: CheckerboardOrigin = "centre"
    origin_px: tuple[float, float] | None = None
    x_axis: ImageDirection = "+u"

    def __post_init__(self) -> None:
        for name in ("corners_x", "corners_y"):
            store(self, name, integer(field(self, name), getattr(self, name), ge=3, le=1000))
        store(self, "pitch_mm", real(field(self, "pitch_mm"), self.pitch_mm, unit="mm", gt=0))
        choice(field(self, "origin"), self.origin, ("centre", "pixel"))
        choice(field(self, "x_axis"), self.x_axis, IMAGE_DIRECTIONS)
        if self.origin == "centre":
            if self.origin_px is not None:
                raise ValueError(f"{field(self, 'origin_px')}={self.origin_px!r} is invalid: "
                                 "must be None for origin='centre' (give origin='pixel')")
            if self.corners_x % 2 == 0 or self.corners_y % 2 == 0:
                raise ValueError(f"{field(self, 'origin')}='centre' is invalid for "
                                 f"{self.corners_x} x {self.corners_y} inner corners: a centre "
                                 "corner needs odd counts (give origin='pixel' and origin_px)")
        else:
            if self.origin_px is None:
                raise ValueError(f"{field(self, 'origin_px')}=None is invalid: must be (u, v) "
                                 "in px for origin='pixel'")
            store(self, "origin_px", real_pair(field(self, "origin_px"), self.origin_px,
                                               unit="px", names="(u, v)"))


# ----------------------------------------------------------------------------- image


def _fail(msg: str) -> CalibrationError:
    return CalibrationError(f"find_checkerboard: {msg}")


def _prepare(image: ArrayLike) -> tuple[NDArray[np.uint8], FloatArray]:
    """The 8-bit copy for OpenCV, and the image scaled alike (percentiles 0..1, unclipped)."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) < 8:
        raise ValueError(f"find_checkerboard: image of shape {img.shape}: allowed a 2-D grey "
                         "image of at least 8 x 8 px")
    if not np.all(np.isfinite(img)):
        raise _fail("the image contains NaN or infinite values")
    lo, hi = (float(v) for v in np.percentile(img, [_STRETCH_PERCENT, 100 - _STRETCH_PERCENT]))
    if not hi > lo:
        raise _fail("the image is blank (no contrast): no board in it")
    f = (img - lo) / (hi - lo)
    u8 = np.rint(np.clip(f, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.ascontiguousarray(u8), f


def _sb(u8: NDArray[np.uint8], size: tuple[int, int]) -> FloatArray | None:
    """``findChessboardCornersSB`` (board larger than ``size`` allowed): grid (rows, cols, 2)."""
    import cv2

    ok, corners, meta = cv2.findChessboardCornersSBWithMeta(
        u8, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_LARGER)
    if not ok or meta is None:
        return None
    rows, cols = int(meta.shape[0]), int(meta.shape[1])
    return np.asarray(corners, dtype=np.float64).reshape(rows, cols, 2)


def _counts_xy(grid: FloatArray, spec: CheckerboardSpec) -> tuple[int, int]:
    """Inner corners of a grid along the board axis nearest ``x_axis`` and along the other."""
    hint = np.asarray(IMAGE_DIRECTION_UV[spec.x_axis])
    along_cols = np.mean(np.diff(grid, axis=1), axis=(0, 1))
    along_rows = np.mean(np.diff(grid, axis=0), axis=(0, 1))
    c_cols = abs(float(along_cols @ hint)) / max(float(np.linalg.norm(along_cols)), 1e-300)
    c_rows = abs(float(along_rows @ hint)) / max(float(np.linalg.norm(along_rows)), 1e-300)
    rows, cols = grid.shape[:2]
    return (cols, rows) if c_cols >= c_rows else (rows, cols)


def _wrong_size(grid: FloatArray, spec: CheckerboardSpec) -> CalibrationError:
    nx, ny = _counts_xy(grid, spec)
    return _fail(f"the board in the image shows {nx} x {ny} inner corners (x along "
                 f"x_axis={spec.x_axis!r}), not the {spec.corners_x} x {spec.corners_y} given: a "
                 "wrong corners_x, corners_y, or part of the board outside the image")


def _detect(u8: NDArray[np.uint8], f: FloatArray, spec: CheckerboardSpec) -> FloatArray:
    """OpenCV's inner corners as a grid (rows, cols, 2) px, row-major as OpenCV returns them."""
    import cv2

    size = (spec.corners_x, spec.corners_y)
    want = sorted(size)
    grid = _sb(u8, size)
    if grid is not None:
        if sorted(grid.shape[:2]) != want:
            raise _wrong_size(grid, spec)
        return grid
    ok, corners = cv2.findChessboardCorners(
        u8, size, flags=(cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
                         | cv2.CALIB_CB_FAST_CHECK))
    # any board of 4 x 4 or more (a 3 x 3 probe also finds boards in pure noise)
    probe = _sb(u8, (4, 4))
    if probe is not None and sorted(probe.shape[:2]) != want:
        raise _wrong_size(probe, spec)
    if not ok or corners is None:
        raise _fail(f"no checkerboard of {spec.corners_x} x {spec.corners_y} inner corners "
                    "found (the whole board, with a light margin around it, must be in view)")
    grid = np.asarray(corners, dtype=np.float64).reshape(size[1], size[0], 2)
    side = float(np.median(np.linalg.norm(np.diff(grid, axis=1), axis=2)))
    half = max(2, round(0.2 * side))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)
    fine = cv2.cornerSubPix(f.astype(np.float32), grid.reshape(-1, 1, 2).astype(np.float32),
                            (half, half), (-1, -1), crit)
    return np.asarray(fine, dtype=np.float64).reshape(grid.shape)


# ----------------------------------------------------------------------------- refinement


def _local_side(grid: FloatArray) -> FloatArray:
    """Shortest distance (px) of every corner to a lattice neighbour, shape (rows, cols)."""
    rows, cols = grid.shape[:2]
    side = np.full((rows, cols), np.inf)
    da = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    db = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    side[:, :-1] = np.minimum(side[:, :-1], da)
    side[:, 1:] = np.minimum(side[:, 1:], da)
    side[:-1, :] = np.minimum(side[:-1, :], db)
    side[1:, :] = np.minimum(side[1:, :], db)
    return side


def _refine(f: FloatArray, pts: FloatArray, side: FloatArray,
            iterations: int = 30) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Point-symmetry refinement of corners ``pts`` (N, 2); returns them and which converged."""
    h, w = f.shape
    n = len(pts)
    width = np.clip(_WIDTH_FRACTION * side, *_WIDTH_PX)
    r = math.ceil(_CUT * float(width.max())) + 1
    dv, du = (a.ravel() for a in np.mgrid[-r:r + 1, -r:r + 1])
    cut = math.exp(-0.5 * _CUT**2)
    s2 = (width**2)[:, None]
    out = pts.copy()
    good = np.ones(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    for _ in range(iterations):
        act = good & ~done
        if not np.any(act):
            break
        c = out[act]
        iu, iv = np.rint(c[:, 0]).astype(np.int64), np.rint(c[:, 1]).astype(np.int64)
        uu, vv = iu[:, None] + du[None, :], iv[:, None] + dv[None, :]
        x, y = uu - c[:, :1], vv - c[:, 1:]
        gauss = np.exp(-0.5 * (x * x + y * y) / s2[act])
        wgt = np.maximum(gauss - cut, 0.0)
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        cut_off = np.any((wgt > 0) & ~inside, axis=1)
        z = f[np.clip(vv, 0, h - 1), np.clip(uu, 0, w - 1)]
        z = z - (np.sum(wgt * z, axis=1) / np.sum(wgt, axis=1))[:, None]
        mx, my = np.sum(wgt * z * x, axis=1), np.sum(wgt * z * y, axis=1)
        # d/dc of sum z w(s) s with s = p - c: -(w + s_a dw/ds_b), dw/ds = -gauss s / width^2
        gz = gauss * z / s2[act]
        jxx = -np.sum(wgt * z, axis=1) + np.sum(gz * x * x, axis=1)
        jyy = -np.sum(wgt * z, axis=1) + np.sum(gz * y * y, axis=1)
        jxy = np.sum(gz * x * y, axis=1)
        det = jxx * jyy - jxy * jxy
        scale = np.sum(wgt * np.abs(z), axis=1)
        solvable = np.abs(det) > 1e-6 * scale**2
        safe = np.where(solvable, det, 1.0)
        step = -np.stack([(jyy * mx - jxy * my) / safe, (jxx * my - jxy * mx) / safe], axis=1)
        norm = np.linalg.norm(step, axis=1)
        limit = 0.5 * width[act]
        step *= np.minimum(1.0, limit / np.maximum(norm, 1e-300))[:, None]
        idx = np.flatnonzero(act)
        bad = cut_off | ~solvable
        good[idx[bad]] = False
        out[idx[~bad]] += step[~bad]
        done[idx[~bad & (norm < 1e-4)]] = True
    moved = np.linalg.norm(out - pts, axis=1)
    return out, good & done & (moved < 0.25 * side)


# ----------------------------------------------------------------------------- indexing


def _lattice_step(grid: FloatArray, b: int, a: int, axis: int) -> FloatArray:
    """Image vector (px) of one lattice step along ``axis`` (1: a, within rows; 0: b) at (b, a)."""
    n = grid.shape[axis]
    k = a if axis == 1 else b

    def at(m: int) -> FloatArray:
        return grid[b, m] if axis == 1 else grid[m, a]

    if 0 < k < n - 1:
        return 0.5 * (at(k + 1) - at(k - 1))
    return at(1) - at(0) if k == 0 else at(n - 1) - at(n - 2)


def _cross(p: FloatArray, q: FloatArray) -> float:
    return float(p[0] * q[1] - p[1] * q[0])


def _indices(grid: FloatArray, spec: CheckerboardSpec,
             mirrored: bool) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Lattice indices i, j (rows, cols) of the grid's corners (origin, x hint, handedness)."""
    rows, cols = grid.shape[:2]
    if spec.origin == "centre":
        b0, a0 = (rows - 1) // 2, (cols - 1) // 2
    else:
        assert spec.origin_px is not None
        d = np.linalg.norm(grid - np.asarray(spec.origin_px), axis=2)
        b0, a0 = (int(v) for v in np.unravel_index(int(np.argmin(d)), d.shape))
        half = 0.5 * float(_local_side(grid)[b0, a0])
        if d[b0, a0] > half:
            raise _fail(f"origin_px={spec.origin_px} is {d[b0, a0]:.1f} px from the nearest "
                        f"inner corner (allowed half a square, {half:.1f} px): not on the board")
    steps = {1: _lattice_step(grid, b0, a0, 1), 0: _lattice_step(grid, b0, a0, 0)}
    hint = np.asarray(IMAGE_DIRECTION_UV[spec.x_axis])
    best: tuple[float, int, int] = (-2.0, 1, 1)
    for axis, vec in steps.items():
        for sign in (1, -1):
            cos = sign * float(vec @ hint) / float(np.linalg.norm(vec))
            if cos > best[0]:
                best = (cos, axis, sign)
    cos, axis_x, sign_x = best
    angle = math.degrees(math.acos(min(1.0, cos)))
    if angle > _MAX_AXIS_DEG:
        raise _fail(f"x_axis={spec.x_axis!r} is ambiguous: the board's nearest axis is "
                    f"{angle:.0f} deg from it (allowed {_MAX_AXIS_DEG:g}): turn the board")
    n_along_x = cols if axis_x == 1 else rows
    if n_along_x != spec.corners_x:
        raise _fail(f"the board's axis nearest x_axis={spec.x_axis!r} has {n_along_x} inner "
                    f"corners, not corners_x={spec.corners_x}: swap corners_x and corners_y, "
                    "or give the x_axis the board's x runs along")
    e_x = sign_x * steps[axis_x]
    other = steps[1 - axis_x]
    hand = 1.0 if mirrored else -1.0  # sign of e_x x e_y in (u, v)
    cr = _cross(e_x, other)
    if abs(cr) < 0.2 * float(np.linalg.norm(e_x) * np.linalg.norm(other)):
        raise _fail("the board's lattice axes at the origin corner are nearly parallel")
    sign_y = 1 if cr * hand > 0 else -1
    bb, aa = np.mgrid[0:rows, 0:cols]
    along_a, along_b = aa - a0, bb - b0
    if axis_x == 1:
        i, j = sign_x * along_a, sign_y * along_b
    else:
        i, j = sign_x * along_b, sign_y * along_a
    return i.astype(np.int64), j.astype(np.int64)


def find_checkerboard(
    image: ArrayLike,
    spec: CheckerboardSpec,
    *,
    mirrored: bool = False,
    outlier_sigma: float = 6.0,
    outlier_floor_px: float = 0.1,
) -> GridMatch:
    """Find, refine and index the inner corners of a checkerboard target image.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Grey image: float (about 0..1, any range) or integers (8, 12, 16 bit),
        showing the whole board (see the module docstring).
    spec : CheckerboardSpec
        The board, its origin corner and its +x direction in the image.
    mirrored : bool
        The image is mirrored (board seen from below or via a mirror): the
        handedness test is reversed, as in
        :func:`~fslab.reconstruct.calibration.index_grid`.
    outlier_sigma, outlier_floor_px : float
        Outlier threshold ``max(outlier_sigma × 1.4826 × median residual,
        outlier_floor_px)`` against the global fit (px).

    Returns
    -------
    GridMatch
        ``image_px`` the refined corners, ordered by j, then i; ``indices``
        ``(i, j)`` with ``(0, 0)`` the origin corner and ``(1, 0)`` one square
        along +x; ``object_mm = (i, j) · pitch_mm``; ``dot_ids`` the corner's
        place on the board, ``(j − j_min) · n_x + (i − i_min)`` over all its
        inner corners; ``n_detected`` the inner corners OpenCV found,
        ``n_outliers`` those dropped (refinement failed or rejected by the
        global fit).

    Raises
    ------
    CalibrationError
        No board, or one of another size, in the image; an ambiguous or
        contradictory ``x_axis``; ``origin_px`` off the board; corners that
        cannot be refined (one-line reason).
    ValueError
        Bad settings, or an image that is not 2-D.
    """
    if not isinstance(spec, CheckerboardSpec):
        raise ValueError(f"find_checkerboard.spec={spec!r} is invalid: must be a "
                         "CheckerboardSpec")
    flip = boolean("find_checkerboard.mirrored", mirrored)
    real("find_checkerboard.outlier_sigma", outlier_sigma, gt=0)
    real("find_checkerboard.outlier_floor_px", outlier_floor_px, unit="px", ge=0)
    u8, f = _prepare(image)
    grid = _detect(u8, f, spec)
    rows, cols = grid.shape[:2]
    n = rows * cols
    side = _local_side(grid)
    fine, ok = _refine(f, grid.reshape(-1, 2), side.ravel())
    if np.count_nonzero(ok) < max(4, n // 2):
        raise _fail(f"only {np.count_nonzero(ok)} of {n} corners could be refined: the board "
                    "is too blurred, too small or too unevenly lit")
    grid = np.where(ok.reshape(rows, cols)[:, :, None], fine.reshape(rows, cols, 2), grid)
    i_grid, j_grid = _indices(grid, spec, flip)
    ij = np.column_stack([i_grid.ravel(), j_grid.ravel()])
    ids = (ij[:, 1] - ij[:, 1].min()) * spec.corners_x + (ij[:, 0] - ij[:, 0].min())
    uv = grid.reshape(-1, 2)
    keep = ok.copy()
    resid = np.full(n, np.inf)
    for _ in range(10):
        resid_k = _global_fit(ij[keep].astype(np.float64), uv[keep])
        resid = np.full(n, np.inf)
        resid[keep] = resid_k
        thr = max(outlier_sigma * 1.4826 * float(np.median(resid_k)), outlier_floor_px)
        new_keep = keep & (resid <= thr)
        if np.array_equal(new_keep, keep) or np.count_nonzero(new_keep) < max(4, n // 2):
            break
        keep = new_keep
    order = np.lexsort((ij[keep, 0], ij[keep, 1]))  # rows of increasing j, i increasing within
    ij_k, ids_k = ij[keep][order], ids[keep][order].astype(np.int64)
    return GridMatch(
        image_px=uv[keep][order].copy(),
        indices=ij_k,
        object_mm=ij_k.astype(np.float64) * spec.pitch_mm,
        dot_ids=ids_k,
        residual_px=resid[keep][order],
        n_detected=n,
        n_outliers=int(n - np.count_nonzero(keep)),
    )
