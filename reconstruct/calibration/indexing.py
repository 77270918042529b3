r"""Grid indexing of detected dots on the target lattice, from its marker dots or hints.

Pure numpy/scipy (no Mitsuba, no renderer): it works on real camera images;
no clicking.  :class:`TargetSpec` is the target geometry the indexing needs.

Indexing
--------
Integer lattice indices ``(i, j)`` (object ``x = i·pitch``, ``y = j·pitch``),
``(0, 0)`` the origin marker dot:

1. origin = the largest dot (area ≈ ``origin_marker_scale²`` = 4 × its
   neighbours'), +x = the largest of its four nearest neighbours (≈ 2.25 ×).
   A target with only a larger centre dot: +x = the neighbour nearest a given
   image direction; a target without markers: the origin and a point on +x
   are given by hand (the nearest dots are taken);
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

import numpy as np
from scipy.spatial import cKDTree

from fslab.reconstruct.calibration._common import (
    CalibrationError,
    FloatArray,
    IntArray,
    apply_homography,
    fit_homography,
)
from fslab.reconstruct.calibration.detection import Dots
from fslab.reconstruct.calibration.grid_growth import grow_lattice
from fslab.sections import (
    IMAGE_DIRECTION_UV,
    IMAGE_DIRECTIONS,
    TARGET_MARKERS,
    CalibrationSetup,
    ImageDirection,
    TargetMarkers,
)
from fslab.validate import choice, field, integer, real, real_pair, store

__all__ = ["GridMatch", "TargetSpec", "index_grid"]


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
    markers : {"origin_and_axis", "centre_dot", "none"}
        What marks the origin and the +x axis: the origin dot and the +x dot
        enlarged (fslab's target), only the origin (centre) dot enlarged, or
        nothing (the origin and +x come from :func:`index_grid`'s hints).
    origin_marker_scale, axis_marker_scale : float
        Their diameters relative to ``dot_diameter_mm`` (2.0 and 1.5, as
        :class:`fslab.render.patterns.CalibrationTarget`); ``origin > axis > 1``.
    x_axis_image : {"+u", "-u", "+v", "-v"}
        The image direction the target's +x axis points closest to, where no
        marker or hand-given point fixes it.
    """

    rows: int = 23
    cols: int = 23
    pitch_mm: float = 5.0
    dot_diameter_mm: float = 1.0
    markers: TargetMarkers = "origin_and_axis"
    origin_marker_scale: float = 2.0
    axis_marker_scale: float = 1.5
    x_axis_image: ImageDirection = "+u"

    def __post_init__(self) -> None:
        for name in ("rows", "cols"):
            value = getattr(self, name)
            n = integer(field(self, name), value, ge=3, le=100001)
            if n % 2 == 0:
                raise ValueError(f"{field(self, name)}={value!r} is out of range: must be odd "
                                 "(the origin is the centre dot)")
            store(self, name, n)
        p = real(field(self, "pitch_mm"), self.pitch_mm, unit="mm", gt=0)
        store(self, "pitch_mm", p)
        d = real(field(self, "dot_diameter_mm"), self.dot_diameter_mm, unit="mm", gt=0)
        if not d <= p:
            raise ValueError(f"{field(self, 'dot_diameter_mm')}={self.dot_diameter_mm!r} is out "
                             f"of range: must be <= pitch_mm={p:g} mm")
        store(self, "dot_diameter_mm", d)
        choice(field(self, "markers"), self.markers, TARGET_MARKERS)
        choice(field(self, "x_axis_image"), self.x_axis_image, IMAGE_DIRECTIONS)
        a = real(field(self, "axis_marker_scale"), self.axis_marker_scale, gt=1)
        o = real(field(self, "origin_marker_scale"), self.origin_marker_scale)
        if not o > a:
            raise ValueError(f"{field(self, 'origin_marker_scale')}={self.origin_marker_scale!r} "
                             f"is out of range: must be > axis_marker_scale={a:g}")
        store(self, "axis_marker_scale", a)
        store(self, "origin_marker_scale", o)

    @classmethod
    def from_setup(cls, setup: CalibrationSetup) -> TargetSpec:
        """The target of a scene's ``[calibration]`` section (``run.scene.calibration``).

        Uses ``rows``, ``cols``, ``pitch_mm``, ``dot_diameter_mm``, ``markers`` and
        ``x_axis_image``.
        """
        return cls(rows=setup.rows, cols=setup.cols, pitch_mm=setup.pitch_mm,
                   dot_diameter_mm=setup.dot_diameter_mm, markers=setup.markers,
                   x_axis_image=setup.x_axis_image)

    @property
    def half_cols(self) -> int:
        """Largest |i| (column index along x)."""
        return (self.cols - 1) // 2

    @property
    def half_rows(self) -> int:
        """Largest |j| (row index along y)."""
        return (self.rows - 1) // 2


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


def _inside_image(what: str, point: tuple[float, float] | None,
                  shape: tuple[int, int]) -> None:
    """Refuse a hand-given point outside the image (pixel centres at 0..W-1, 0..H-1)."""
    if point is None:
        return
    h, w = shape
    u, v = point
    if not (-0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5):
        raise _fail(f"{what}=({u:g}, {v:g}) is outside the image ({w} x {h} px: u in -0.5.."
                    f"{w - 0.5:g}, v in -0.5..{h - 0.5:g})")


def index_grid(
    dots: Dots,
    target: TargetSpec,
    *,
    search_fraction: float = 0.35,
    min_dots: int = 9,
    outlier_sigma: float = 6.0,
    outlier_floor_px: float = 0.1,
    mirrored: bool = False,
    origin_px: tuple[float, float] | None = None,
    x_point_px: tuple[float, float] | None = None,
) -> GridMatch:
    """Index the dots of a target image on the target lattice.

    Parameters
    ----------
    dots : Dots
        From :func:`detect_dots`.
    target : TargetSpec
        Target geometry. ``target.markers``: ``"origin_and_axis"`` finds the
        origin and +x from the enlarged dots; ``"centre_dot"`` the origin from
        the enlarged dot and +x as the lattice direction nearest
        ``target.x_axis_image``; ``"none"`` takes the dot nearest ``origin_px``
        as the origin (without it: the dot nearest the centre of the dots, only
        meaningful for a single camera, e.g. a mm/px scale) and +x toward
        ``x_point_px`` (without it: ``target.x_axis_image``).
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
    origin_px, x_point_px : (float, float), optional
        ``markers = "none"``: where the origin dot is in the image, and a
        point along the target's +x axis from it (px, e.g. read off the image
        by hand; the nearest dot is taken, so a few px off is fine).

    Returns
    -------
    GridMatch

    Raises
    ------
    CalibrationError
        No marker, too few dots, or no lattice (one-line reason).
    """
    sf = real("index_grid.search_fraction", search_fraction, ge=0.05, le=0.5)
    md = integer("index_grid.min_dots", min_dots, ge=4)
    real("index_grid.outlier_sigma", outlier_sigma, gt=0)
    real("index_grid.outlier_floor_px", outlier_floor_px, unit="px", ge=0)
    pts = dots.centres_px
    areas = dots.areas_px2
    n = len(pts)
    if origin_px is not None:
        origin_px = real_pair("index_grid.origin_px", origin_px, unit="px")
    if x_point_px is not None:
        x_point_px = real_pair("index_grid.x_point_px", x_point_px, unit="px")
    if target.markers == "none":
        _inside_image("origin_px", origin_px, dots.image_shape)
        _inside_image("x_point_px", x_point_px, dots.image_shape)
    if n < md:
        raise _fail(f"only {n} dots detected (need >= {md}): not a target image, or the "
                    "wrong dark_dots setting")
    tree = cKDTree(pts)
    k_nn = min(9, n)
    _, idx_nn = tree.query(pts, k=k_nn)
    hand = 1.0 if mirrored else -1.0  # sign of e_x x e_y in (u, v)

    toward = np.asarray(IMAGE_DIRECTION_UV[target.x_axis_image])
    if target.markers == "origin_and_axis":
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
        if target.markers == "centre_dot":
            origin = int(np.argmax(areas))
            a_ref = float(np.median(areas[idx_nn[origin, 1:]]))
            so = target.origin_marker_scale ** 2
            lo, hi = math.sqrt(so), so * math.sqrt(so)
            if not lo <= areas[origin] / a_ref <= hi:
                raise _fail(f"no centre dot: the largest dot has {areas[origin] / a_ref:.2f} x "
                            f"the area of its neighbours (the centre dot: {so:.2f} x, accepted "
                            f"{lo:.2f}..{hi:.2f})")
        else:
            at = np.asarray(origin_px) if origin_px is not None else pts.mean(axis=0)
            origin = int(np.argmin(np.linalg.norm(pts - at, axis=1)))
        near4 = idx_nn[origin, 1:5]
        if origin_px is not None and x_point_px is not None and target.markers == "none":
            toward = np.asarray(x_point_px) - np.asarray(origin_px)
            if float(np.linalg.norm(toward)) == 0.0:
                raise _fail("x_point_px equals origin_px: give a point along +x from the origin")
        d = pts[near4] - pts[origin]
        axis = int(near4[np.argmax(d @ toward / (np.linalg.norm(d, axis=1)
                                                 * float(np.linalg.norm(toward))))])
    e_x = pts[axis] - pts[origin]
    step = float(np.linalg.norm(e_x))
    if step <= 0:
        raise _fail("the origin and +x dots coincide")
    if target.markers == "none" and origin_px is not None:
        # farther than half a pitch, the point is nearer another lattice site than this
        # dot's: the dot taken is not the one meant (a dot missing there, or a wrong point)
        off = float(np.linalg.norm(pts[origin] - np.asarray(origin_px)))
        if off > 0.5 * step:
            raise _fail(f"origin_px=({origin_px[0]:g}, {origin_px[1]:g}) is {off:.1f} px from "
                        f"the nearest dot, at ({pts[origin][0]:.1f}, {pts[origin][1]:.1f}), more "
                        f"than half the pitch ({step:.1f} px here): give the origin dot's "
                        "centre")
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

    found: dict[tuple[int, int], int] = {(0, 0): origin, (1, 0): axis}
    grow_lattice(found, pts, tree, e_x, e_y, step, (target.half_cols, target.half_rows), sf)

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
