r"""Calibrating cameras: target images on two or more planes → a mapping per camera.

:func:`calibrate_planes` detects and indexes the dots (or the checkerboard
corners, :mod:`~fslab.reconstruct.calibration.checkerboard`) of each plane image,
checks that the planes belong together (a linear pinhole fit to all of them)
and fits the mapping; :func:`calibrate_camera` is the thesis's two-plane case
(sec. 3.1.2: z = 0 and the shift plate), :func:`calibrate_run` calibrates the
cameras of a run from its ``calib_z0`` / ``calib_z1`` images (or wraps the
manifest's exact cameras), and :func:`local_scale_mm_per_px` gives the mm/px
scale of a mapping.

What the checks cannot see
--------------------------
Plane images from two cameras at ±α of a symmetric target look alike up to
the keystone: mixing them leaves a DLT residual of only ~0.07 px (192 px
scene), below ``max_consistency_px``. Images from cameras at different
|α| (e.g. the vertical and a tilted one) and swapped planes are caught.
"""

from __future__ import annotations

import dataclasses
import math
import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.calibration._common import CalibrationError, FloatArray
from fslab.reconstruct.calibration.checkerboard import CheckerboardSpec, find_checkerboard
from fslab.reconstruct.calibration.detection import DotDetection, Dots, detect_dots
from fslab.reconstruct.calibration.indexing import GridMatch, TargetSpec, index_grid
from fslab.reconstruct.calibration.mapping import Mapping
from fslab.reconstruct.calibration.pinhole import (
    ExactMapping,
    PinholeMapping,
    _pinhole_std,
    dlt_camera,
)
from fslab.reconstruct.calibration.soloff import SoloffMapping
from fslab.resolution import MIN_TARGET_DOT_PX
from fslab.rundir import calib_image
from fslab.sections import CalibrationSetup
from fslab.validate import boolean, choice, integer, real, real_array, store
from fslab.validate import field as field_name

if TYPE_CHECKING:
    from fslab.rundir import Run

__all__ = [
    "CalibrationModel",
    "CalibrationOptions",
    "CalibrationResult",
    "MappingModel",
    "PlaneFit",
    "calibrate_camera",
    "calibrate_planes",
    "calibrate_run",
    "calibrate_target_images",
    "local_scale_mm_per_px",
]

CalibrationModel = Literal["soloff", "pinhole"]
MappingModel = Literal["soloff", "pinhole", "exact"]


def local_scale_mm_per_px(mapping: Mapping, xyz_mm: ArrayLike) -> FloatArray:
    """Local object scale ``1 / sqrt(|det ∂(u, v)/∂(x, y)|)`` (mm/px), shape (N,).

    The mm/px relation of the thesis's FS-SS (sec. 5.2.1) at each point.
    """
    jac = mapping.jacobian(xyz_mm)[:, :, :2]
    return np.asarray(1.0 / np.sqrt(np.abs(np.linalg.det(jac))), dtype=np.float64)


# ----------------------------------------------------------------------------- calibration


@dataclass(frozen=True)
class CalibrationOptions:
    """Settings of :func:`calibrate_planes` beyond the model.

    Parameters
    ----------
    detection : DotDetection
        Dot detection settings.
    search_fraction : float
        Lattice search radius as a fraction of the local step (0.05..0.5).
    min_dots : int
        Fewest indexed dots per plane (>= 4).
    xy_order : int
        Soloff: power in x, y (1..5; 3).
    z_order : int or None
        Soloff: power in z (None: ``min(2, planes - 1)``).
    distortion : bool
        Pinhole: fit k1, k2, p1, p2, k3.
    fix_aspect_ratio, fix_principal_point : bool
        Pinhole: keep fx = fy; keep the principal point at the image centre.
    max_consistency_px : float
        Largest RMS residual (px, > 0) of a linear pinhole (DLT) fit to all
        planes together; beyond it the plane images cannot come from one
        camera (wrong image, moved camera, wrong z). Lens distortion raises
        this residual: increase it for strongly distorting lenses.
    max_residual_px : float
        Largest RMS reprojection residual (px, > 0) of the fitted model.
    mirrored : bool
        Images are mirrored (see :func:`index_grid`).
    centroid_noise_px : float
        Gaussian noise of this RMS (px per coordinate, 0..1) added to every
        detected dot or corner before the fit: the detection noise of real
        target images, an imperfection for error budgets (0: none). Each
        magnitude, camera name and plane draws its own realisation.
    noise_seed : int
        Seed of that noise.
    """

    detection: DotDetection = field(default_factory=DotDetection)
    search_fraction: float = 0.35
    min_dots: int = 9
    xy_order: int = 3
    z_order: int | None = None
    distortion: bool = False
    fix_aspect_ratio: bool = False
    fix_principal_point: bool = False
    max_consistency_px: float = 3.0
    max_residual_px: float = 1.0
    mirrored: bool = False
    centroid_noise_px: float = 0.0
    noise_seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.detection, DotDetection):
            raise ValueError(f"{field_name(self, 'detection')}={self.detection!r} is invalid: "
                             "must be a DotDetection")
        store(self, "search_fraction", real(field_name(self, "search_fraction"),
                                            self.search_fraction, ge=0.05, le=0.5))
        store(self, "min_dots", integer(field_name(self, "min_dots"), self.min_dots, ge=4))
        xy = integer(field_name(self, "xy_order"), self.xy_order, ge=1, le=5)
        store(self, "xy_order", xy)
        if self.z_order is not None:
            zo = integer(field_name(self, "z_order"), self.z_order, ge=0)
            if zo > xy:
                raise ValueError(f"{field_name(self, 'z_order')}={self.z_order!r} is out of "
                                 f"range: must be None or 0..xy_order={xy}")
            store(self, "z_order", zo)
        for name in ("max_consistency_px", "max_residual_px"):
            store(self, name, real(field_name(self, name), getattr(self, name), unit="px", gt=0))
        for name in ("distortion", "fix_aspect_ratio", "fix_principal_point", "mirrored"):
            store(self, name, boolean(field_name(self, name), getattr(self, name)))
        store(self, "centroid_noise_px", real(field_name(self, "centroid_noise_px"),
                                              self.centroid_noise_px, unit="px", ge=0, le=1))
        store(self, "noise_seed", integer(field_name(self, "noise_seed"), self.noise_seed,
                                          ge=0))

    def noisy(self, match: GridMatch, *, name: str, plane: int) -> GridMatch:
        """``match`` with the centroid noise added (itself when there is none)."""
        if not self.centroid_noise_px:
            return match
        # a realisation per magnitude, camera and plane: the same case gives the same draw
        key = [self.noise_seed, plane, zlib.crc32(name.encode()),
               zlib.crc32(struct.pack("<d", self.centroid_noise_px))]
        noise = np.random.default_rng(key).normal(0.0, self.centroid_noise_px,
                                                  match.image_px.shape)
        return dataclasses.replace(match, image_px=match.image_px + noise)


@dataclass(frozen=True, eq=False)
class PlaneFit:
    """One target plane of a calibration.

    Attributes
    ----------
    z_mm : float
        Height of the plane (mm).
    match : GridMatch
        Indexed dots (image px, lattice indices, object mm).
    residual_px : ndarray, shape (N, 2)
        Image position minus the mapping's projection (px).
    """

    z_mm: float
    match: GridMatch
    residual_px: FloatArray

    @property
    def object_xyz_mm(self) -> FloatArray:
        """Object points (N, 3) mm."""
        return self.match.object_xyz_mm(self.z_mm)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """A calibrated camera.

    Attributes
    ----------
    mapping : Mapping
        Object → image mapping (use ``mapping.project`` / ``mapping.jacobian``).
    planes : tuple of PlaneFit
        Per target plane: matched points and residuals (empty for "exact").
    residual_rms_px, residual_max_px : float
        Reprojection residual over all points (px; NaN for "exact").
    consistency_rms_px : float
        RMS residual of the linear DLT pinhole fit to all planes (px; NaN
        for "exact"): a model-free check that the planes belong together.
    parameter_std : dict
        Pinhole only: standard deviations (``fx_px``, ``fy_px``, ``cx_px``,
        ``cy_px``, ``rotation_deg`` (3,), ``centre_mm`` (3,),
        ``centre_along_axis_mm`` (along the viewing axis),
        ``centre_across_axis_mm`` (largest across it), ``sigma_px`` (per
        coordinate)) from the fit covariance; a fixed principal point has NaN
        and a fixed aspect ratio gives ``fy_px = fx_px * fy / fx``.
    """

    mapping: Mapping
    planes: tuple[PlaneFit, ...] = ()
    residual_rms_px: float = math.nan
    residual_max_px: float = math.nan
    consistency_rms_px: float = math.nan
    parameter_std: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.mapping, Mapping):
            raise ValueError(f"{field_name(self, 'mapping')}={self.mapping!r} is invalid: must be "
                             "a Mapping")
        store(self, "planes", tuple(self.planes))

    @property
    def model(self) -> str:
        """The mapping's model."""
        return self.mapping.model

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (mapping, residuals, per-plane counts)."""
        std = {k: (v.tolist() if isinstance(v, np.ndarray) else v)
               for k, v in self.parameter_std.items()}
        return {
            "mapping": self.mapping.to_dict(),
            "residual_rms_px": self.residual_rms_px,
            "residual_max_px": self.residual_max_px,
            "consistency_rms_px": self.consistency_rms_px,
            "parameter_std": std,
            "planes": [
                {"z_mm": pl.z_mm, "dots_indexed": len(pl.match),
                 "dots_detected": pl.match.n_detected, "outliers": pl.match.n_outliers,
                 "residual_rms_px": float(np.sqrt(np.mean(np.sum(pl.residual_px**2, axis=1))))}
                for pl in self.planes
            ],
        }

    def residual_points(self) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
        """Every target point of every plane: image position (N, 2) px, residual (N, 2) px
        and plane index (N,); empty arrays for "exact"."""
        if not self.planes:
            return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
        uv = np.vstack([p.match.image_px for p in self.planes])
        res = np.vstack([p.residual_px for p in self.planes])
        plane = np.concatenate([np.full(len(p.match.image_px), k, dtype=np.int64)
                                for k, p in enumerate(self.planes)])
        return uv, res, plane


def _detect(image: ArrayLike, det: DotDetection) -> Dots:
    return detect_dots(image, dark_dots=det.dark_dots, threshold=det.threshold,
                       block_px=det.block_px, min_area_px=det.min_area_px,
                       max_area_px=det.max_area_px, grow_px=det.grow_px,
                       border_px=det.border_px, min_contrast=det.min_contrast)


def calibrate_planes(
    planes: Sequence[tuple[ArrayLike, float]],
    *,
    target: TargetSpec | CheckerboardSpec,
    model: CalibrationModel = "soloff",
    options: CalibrationOptions | None = None,
    name: str = "",
    origin_px: tuple[float, float] | None = None,
    x_point_px: tuple[float, float] | None = None,
    labels: Sequence[str] | None = None,
) -> CalibrationResult:
    """Calibrate one camera from target images on two or more planes.

    Parameters
    ----------
    planes : sequence of (image, z_mm)
        Target images (H, W) with the height of the target plane (mm), at
        least two distinct heights; the target must not move in x, y
        between them.
    target : TargetSpec or CheckerboardSpec
        The target: a dot grid, or a checkerboard (its corners found by
        :func:`~fslab.reconstruct.calibration.find_checkerboard`).
    model : {"soloff", "pinhole"}
        Mapping function.
    options : CalibrationOptions, optional
        Detection, indexing and fit settings.
    name : str
        Camera name (stored in the mapping).
    origin_px, x_point_px : (float, float), optional
        A dot target without markers: its origin dot and a point along +x in
        this camera's images (px, by hand; see :func:`index_grid`).
    labels : sequence of str, optional
        What each plane image is (e.g. its file), named with the plane in errors.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        Ungridable image, too few planes or dots, planes that do not belong
        together, or a residual above ``options.max_residual_px``.
    """
    opts = options if options is not None else CalibrationOptions()
    choice("calibrate_planes.model", model, ("soloff", "pinhole"))
    if not isinstance(target, TargetSpec | CheckerboardSpec):
        raise ValueError(f"calibrate_planes.target={target!r} is invalid: must be a TargetSpec "
                         "or a CheckerboardSpec")
    items = list(planes)
    zs = [float(z) for _, z in items]
    if len(set(zs)) < 2:
        raise CalibrationError(f"calibrate_planes: target planes at z = {zs} mm: need images "
                               "on at least two different planes")
    real_array("calibrate_planes.z_mm", zs, unit="mm")
    shapes = {np.shape(img) for img, _ in items}
    if len(shapes) != 1:
        raise CalibrationError(f"calibrate_planes: the plane images differ in shape "
                               f"{sorted(shapes)}: all must come from the same camera")
    h, w = next(iter(shapes))[:2]
    if labels is not None and len(labels) != len(items):
        raise ValueError(f"calibrate_planes: {len(labels)} labels for {len(items)} planes")
    fits: list[tuple[float, GridMatch]] = []
    for k, (img, z) in enumerate(items):
        try:
            if isinstance(target, CheckerboardSpec):
                match = find_checkerboard(img, target, mirrored=opts.mirrored)
            else:
                match = index_grid(_detect(img, opts.detection), target,
                                   search_fraction=opts.search_fraction, min_dots=opts.min_dots,
                                   mirrored=opts.mirrored, origin_px=origin_px,
                                   x_point_px=x_point_px)
        except CalibrationError as exc:
            label = "" if labels is None else f" ({labels[k]})"
            raise CalibrationError(f"plane z = {z:g} mm{label}: {exc}") from None
        fits.append((float(z), opts.noisy(match, name=name, plane=k)))
    obj = np.vstack([m.object_xyz_mm(z) for z, m in fits])
    img_pts = np.vstack([m.image_px for _, m in fits])
    size = (int(w), int(h))
    try:
        dlt = dlt_camera(obj, img_pts, image_size_px=size, name=name)
    except CalibrationError as exc:
        raise CalibrationError(f"calibrate_planes: plane images inconsistent: {exc}") from None
    consistency = float(np.sqrt(np.mean(np.sum((dlt.project(obj) - img_pts) ** 2, axis=1))))
    if consistency > opts.max_consistency_px:
        raise CalibrationError(
            f"calibrate_planes: plane images inconsistent: no single pinhole camera fits them "
            f"(DLT residual {consistency:.3g} px > max_consistency_px "
            f"{opts.max_consistency_px:g}): images from different cameras, or wrong z?")
    mapping: SoloffMapping | PinholeMapping
    std: dict[str, Any] = {}
    if model == "soloff":
        mapping = SoloffMapping.fit(obj, img_pts, xy_order=opts.xy_order, z_order=opts.z_order,
                                    image_size_px=size, name=name)
    else:
        mapping = PinholeMapping.fit(obj, img_pts, image_size_px=size,
                                     distortion=opts.distortion,
                                     fix_aspect_ratio=opts.fix_aspect_ratio,
                                     fix_principal_point=opts.fix_principal_point, name=name)
        fixed = (["aspect"] if opts.fix_aspect_ratio else []) + (
            ["cx_px", "cy_px"] if opts.fix_principal_point else [])
        std = _pinhole_std(mapping, obj, img_pts, fixed=fixed)
    resid_all = img_pts - mapping.project(obj)
    norm = np.linalg.norm(resid_all, axis=1)
    rms = float(np.sqrt(np.mean(norm**2)))
    if rms > opts.max_residual_px:
        raise CalibrationError(f"calibrate_planes: {model} residual {rms:.3g} px RMS > "
                               f"max_residual_px {opts.max_residual_px:g}")
    out: list[PlaneFit] = []
    start = 0
    for z, m in fits:
        out.append(PlaneFit(z_mm=z, match=m, residual_px=resid_all[start:start + len(m)]))
        start += len(m)
    return CalibrationResult(mapping=mapping, planes=tuple(out), residual_rms_px=rms,
                             residual_max_px=float(norm.max()), consistency_rms_px=consistency,
                             parameter_std=std)


def calibrate_camera(
    image_z0: ArrayLike,
    image_z1: ArrayLike,
    *,
    target: TargetSpec,
    shift_mm: float,
    model: CalibrationModel = "soloff",
    options: CalibrationOptions | None = None,
    name: str = "",
) -> CalibrationResult:
    """Calibrate one camera from the target at z = 0 and at z = ``shift_mm`` (thesis 3.1.2).

    Parameters
    ----------
    image_z0, image_z1 : array_like, shape (H, W)
        Target images on the two planes.
    target : TargetSpec
        The target (``TargetSpec.from_setup(run.scene.calibration)``).
    shift_mm : float
        Height of the second plane (mm, non-zero; thesis: 1.87).
    model : {"soloff", "pinhole"}
        Mapping function.
    options : CalibrationOptions, optional
        Detection, indexing and fit settings.
    name : str
        Camera name.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    CalibrationError
        See :func:`calibrate_planes`.
    """
    shift = real("calibrate_camera.shift_mm", shift_mm, unit="mm", nonzero=True)
    return calibrate_planes([(image_z0, 0.0), (image_z1, shift)], target=target,
                            model=model, options=options, name=name)


#: Calibration-target dots smaller than this (px) are refused before detection.
TARGET_DOT_PX_LIMIT = 2.0


def _calibrate_checkerboard(images: Sequence[ArrayLike], setup: CalibrationSetup, *,
                            model: CalibrationModel, options: CalibrationOptions | None,
                            name: str, origin_px: tuple[float, float] | None,
                            labels: Sequence[str] | None) -> CalibrationResult:
    """:func:`calibrate_target_images` for a checkerboard target."""
    if origin_px is None and (setup.rows % 2 == 0 or setup.cols % 2 == 0):
        raise CalibrationError(
            f"camera {name!r}: a checkerboard of {setup.cols} x {setup.rows} inner corners has "
            "no centre corner: give the origin corner by hand (target_origin_px)")
    spec = CheckerboardSpec(corners_x=setup.cols, corners_y=setup.rows,
                            pitch_mm=setup.pitch_mm,
                            origin="centre" if origin_px is None else "pixel",
                            origin_px=origin_px, x_axis=setup.x_axis_image)
    try:
        return calibrate_planes(
            list(zip(images, setup.plane_heights_mm, strict=True)), target=spec, model=model,
            options=options if options is not None else CalibrationOptions(
                distortion=setup.distortion, centroid_noise_px=setup.centroid_noise_px,
                noise_seed=setup.centroid_noise_seed),
            name=name, labels=labels)
    except CalibrationError as exc:
        raise CalibrationError(f"camera {name!r}: {exc}") from None


def calibrate_run(
    run: Run,
    *,
    model: MappingModel = "soloff",
    cameras: Sequence[str] | None = None,
    options: CalibrationOptions | None = None,
) -> dict[str, CalibrationResult]:
    """Calibrate the cameras of a run from its target images ``calib_z<k>``.

    The planes are ``run.scene.calibration.plane_heights_mm`` (two or more);
    a target without markers takes each camera's origin and +x point from the
    run's ``lab`` record (given by hand in the setup file).

    Parameters
    ----------
    run : fslab.rundir.Run
        From :func:`fslab.rundir.load_run`.
    model : {"soloff", "pinhole", "exact"}
        ``"exact"`` wraps the manifest's cameras (:class:`ExactMapping`,
        no images read, residuals NaN); only a rendered run (with truth) has
        exact cameras.
    cameras : sequence of str, optional
        Subset of the run's cameras (default all).
    options : CalibrationOptions, optional
        Settings for "soloff" and "pinhole" (default: lens distortion as
        ``run.scene.calibration.distortion`` says).

    Returns
    -------
    dict of str to CalibrationResult
        Per camera name.
    """
    choice("calibrate_run.model", model, ("soloff", "pinhole", "exact"))
    names = list(run.cameras) if cameras is None else list(cameras)
    unknown = [c for c in names if c not in run.cameras]
    if unknown:
        raise ValueError(f"calibrate_run: camera {unknown[0]!r} is not in the run: allowed "
                         + ", ".join(run.cameras))
    if model == "exact":
        if not run.has_truth:
            raise ValueError(f"run {run.path}: calibration 'exact' needs a rendered run; the "
                             "cameras of a lab's images are only known from their target "
                             "images: use 'pinhole' or 'soloff'")
        return {c: CalibrationResult(mapping=ExactMapping(run.cameras[c])) for c in names}
    lab = run.manifest.lab
    out: dict[str, CalibrationResult] = {}
    for c in names:
        source = None if lab is None else lab.camera_source.get(c)
        if source is not None and source != "calibrated":
            raise ValueError(f"run {run.path}: camera {c!r} has no target images (its camera "
                             f"is {source!r}, from the setup file): a {model!r} calibration "
                             "needs the target images on every plane; give it calibration "
                             "files in the setup and import again")
        images = [run.image(c, calib_image(k))
                  for k in range(len(run.scene.calibration.plane_heights_mm))]
        out[c] = calibrate_target_images(
            images, run.scene.calibration, model=model, options=options, name=c,
            mm_per_px=run.cameras[c].mm_per_px(),
            origin_px=None if lab is None else lab.target_point(c, "origin"),
            x_point_px=None if lab is None else lab.target_point(c, "x_point"))
    return out


def calibrate_target_images(
    images: Sequence[ArrayLike],
    setup: CalibrationSetup,
    *,
    model: CalibrationModel = "pinhole",
    options: CalibrationOptions | None = None,
    name: str = "",
    mm_per_px: float | None = None,
    origin_px: tuple[float, float] | None = None,
    x_point_px: tuple[float, float] | None = None,
    labels: Sequence[str] | None = None,
) -> CalibrationResult:
    """Calibrate one camera from its images of the target a ``[calibration]`` section describes.

    Parameters
    ----------
    images : sequence of array_like, shape (H, W)
        One image per plane of ``setup.plane_heights_mm``, in that order.
    setup : CalibrationSetup
        The target (grid, markers) and its plane heights.
    model : {"soloff", "pinhole"}
    options : CalibrationOptions, optional
        Default: lens distortion as ``setup.distortion`` says.
    name : str
        The camera's name (in the mapping and in errors).
    mm_per_px : float, optional
        The camera's scale on the pattern, where known: dots too small to be
        found are refused before detection, and a failure says when they are
        small.
    origin_px, x_point_px : (float, float), optional
        A dot target without markers: see :func:`calibrate_planes`. A
        checkerboard takes ``origin_px`` as its origin corner (default: the
        centre corner) and +x from ``setup.x_axis_image``.
    labels : sequence of str, optional
        What each image is (its file), named in errors.

    Raises
    ------
    CalibrationError
        One line starting ``camera 'NAME':`` (see :func:`calibrate_planes`).
    """
    heights = setup.plane_heights_mm
    if len(images) != len(heights):
        raise ValueError(f"camera {name!r}: {len(images)} target images for {len(heights)} "
                         f"planes (calibration.planes_mm = {list(heights)})")
    try:
        return _calibrate_target_images(images, setup, model=model, options=options, name=name,
                                        mm_per_px=mm_per_px, origin_px=origin_px,
                                        x_point_px=x_point_px, labels=labels)
    except np.linalg.LinAlgError as exc:
        # a degenerate point set (one plane's points on a line, two planes at one height)
        # that no check before the solver caught: name what was being calibrated
        files = "" if labels is None else f" ({', '.join(labels)})"
        raise CalibrationError(
            f"camera {name!r}: the target images{files} on planes_mm = {list(heights)} give "
            f"a singular system ({exc}): their points do not determine a camera") from None


def _calibrate_target_images(
    images: Sequence[ArrayLike],
    setup: CalibrationSetup,
    *,
    model: CalibrationModel,
    options: CalibrationOptions | None,
    name: str,
    mm_per_px: float | None,
    origin_px: tuple[float, float] | None,
    x_point_px: tuple[float, float] | None,
    labels: Sequence[str] | None,
) -> CalibrationResult:
    """:func:`calibrate_target_images` once the images are counted."""
    heights = setup.plane_heights_mm
    if setup.target == "checkerboard":
        return _calibrate_checkerboard(images, setup, model=model, options=options, name=name,
                                       origin_px=origin_px, labels=labels)
    dot_px = None if mm_per_px is None else setup.dot_diameter_mm / mm_per_px
    if dot_px is not None and dot_px < TARGET_DOT_PX_LIMIT:
        raise CalibrationError(
            f"camera {name!r}: the calibration target's dots are {dot_px:.2g} px across at "
            f"this resolution, too small to be found (need {TARGET_DOT_PX_LIMIT:g} px, "
            f"better {MIN_TARGET_DOT_PX:g}): use larger target dots "
            "(calibration.dot_diameter_mm, with pitch_mm above twice that) or a higher "
            "resolution")
    try:
        return calibrate_planes(
            list(zip(images, heights, strict=True)), target=TargetSpec.from_setup(setup),
            model=model,
            options=options if options is not None else CalibrationOptions(
                distortion=setup.distortion, centroid_noise_px=setup.centroid_noise_px,
                noise_seed=setup.centroid_noise_seed),
            name=name, origin_px=origin_px, x_point_px=x_point_px, labels=labels)
    except CalibrationError as exc:
        small = (f" (the target's dots are {dot_px:.2g} px across here; below "
                 f"{MIN_TARGET_DOT_PX:g} px they may not be found)"
                 if dot_px is not None and dot_px < MIN_TARGET_DOT_PX else "")
        raise CalibrationError(f"camera {name!r}: {exc}{small}") from None
