"""FS-SS on a run directory: PIV of the vertical camera, height map, scores, figures.

Pure core :func:`fsss_from_images` (images and camera in, height map out) and
the I/O edge :func:`reconstruct_fsss` (reads a run, writes ``recon/fsss/``).

Displacement in mm: a PIV vector d (px) at grid point m (midpoint convention,
see :mod:`fslab.reconstruct.correspondence`) becomes δr = P0(m + d/2) − P0(m − d/2), with P0
the camera ray's intersection with the pattern plane z = 0 (the calibration
of the reference plane), placed at P0(m).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from fslab import validate as v
from fslab.camera import PinholeCamera
from fslab.reconstruct.advice import input_warnings
from fslab.reconstruct.correspondence import displacement_between
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.engines import EngineSettings, engine_diagnostics, engine_settings
from fslab.reconstruct.fsss import FSSSGeometry, FSSSResult, Layer, LevelSettings, fsss_height
from fslab.reconstruct.fsss.level import LevelKind
from fslab.reconstruct.metrics import Metrics, score
from fslab.reconstruct.motion import (
    CameraMotion,
    UniformPart,
    compensated_displacements,
    motion_warning,
)
from fslab.reconstruct.piv import PIVResult, PIVSettings
from fslab.reconstruct.run_settings import RunSettingsBase, resolve_calibration
from fslab.reconstruct.runinputs import (
    camera_mask,
    frame_diagnostics,
    mask_warning,
    pass_fields,
    still_region,
    validation_fields,
    vectors_in_mask,
    without_still,
)
from fslab.reconstruct.truth import piv_error, roi_mask, true_height, wave_kind, window_coverage
from fslab.rundir import (
    CalibrationQuality,
    CameraTruth,
    Diagnostics,
    EstimatorResult,
    HeightMaps,
    PivStats,
    ReconResult,
    ResultSettings,
    Run,
    SceneRecord,
    VectorField,
    atomic_dir,
    check_target,
    load_run,
    write_result,
)
from fslab.runsettings import FSSS_CALIBRATIONS, FSSS_LEVEL, MEAN_HEIGHT_ERROR, STILL_MOTION

if TYPE_CHECKING:
    # the calibration package (target detection, indexing, scipy.spatial) is loaded where
    # a camera is calibrated or distorted, not for a run's exact or nominal camera
    from fslab.reconstruct.calibration import CalibrationResult, PinholeMapping

__all__ = [
    "FSSSCamera",
    "FSSSOutput",
    "FSSSRunSettings",
    "exact_displacement",
    "fsss_camera",
    "fsss_from_images",
    "fsss_geometry_from_scene",
    "reconstruct_fsss",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class FSSSRunSettings(RunSettingsBase):
    """How FS-SS is run on a run directory.

    The fields FS-SS shares with Stereo-PIV-SS are :class:`RunSettingsBase`'s
    (``window_px``, ``overlap``, ``n_passes``, ``calibration``, ``roi``,
    ``displacement``, ``validation``, ``mask_files``, ``mask_sense``, ``index_error``,
    ``engine``, ``fcd``, ``flow``, ``still_mask_files``); ``window_px`` = None is the
    thesis's FS-SS window at the thesis camera, 36 px along a cosine wave and 50 px
    across it (36 x 36 otherwise), at the run's pixel size. FS-SS's own:

    Parameters
    ----------
    calibration : {"auto", "exact", "pinhole"}
        The camera's mapping onto the pattern plane: the run's exact camera (a rendered
        run), the pinhole fitted to its target images (with lens distortion when
        ``calibration.distortion`` says), or ``"auto"``: exact with truth, else pinhole
        where the camera has target images, else the run's (nominal) camera
        (:func:`fslab.reconstruct.run_settings.resolve_calibration`).
    finite_amplitude_correction : bool
        Remap the slope to the interface crossing point and iterate.
    camera : str
        The vertical camera's name.
    mean_height_error_mm : float
        The mean height FS-SS assumes is the run's plus this (mm; a thickness
        tolerance; 0: the true one).
    remove_mean_displacement : bool
        Subtract the mean displacement of the valid field before integrating it (a
        camera or backdrop that moved between the images; right only where the
        surface's mean slope is zero: a whole number of wavelengths across the field).
    still_motion : {"turn", "slide"}
        How the film moved, where a still region gives the motion: ``"turn"`` (the camera
        turned: the same shift in pixels at every depth) or ``"slide"`` (the camera or
        the backdrop moved sideways: under the interface the shift is ``L / (L - D)``
        times the still region's, the flat stack making the pattern look ``D`` closer).
    level : {"auto", "visible_mean", "periodic", "known_region"}
        How the constant of the integrated height is fixed
        (:mod:`fslab.reconstruct.fsss.level`): ``"auto"`` levels a plane wave over whole
        periods and any other field by its mean over the valid nodes (``"visible_mean"``);
        ``"known_region"`` sets the mean thickness over ``level_polygon_px`` to
        ``level_mm``.
    level_polygon_px : tuple of (float, float)
        With ``level = "known_region"``: a polygon (u, v) in the vertical camera's image
        around a region of known liquid thickness (a flat margin, a gauge point); the
        height nodes whose PIV vectors lie inside it.
    level_mm : float or None
        With ``level = "known_region"``: the liquid thickness h there, mm.
    """

    SECTION: ClassVar[str] = "fsss"
    CALIBRATIONS: ClassVar[tuple[str, ...]] = FSSS_CALIBRATIONS
    AUTO_EXACT: ClassVar[bool] = True
    AUTO_NOMINAL: ClassVar[bool] = True

    calibration: Literal["auto", "exact", "pinhole"] = "auto"
    finite_amplitude_correction: bool = True
    camera: str = "vertical"
    mean_height_error_mm: float = MEAN_HEIGHT_ERROR.default
    remove_mean_displacement: bool = False
    still_motion: Literal["turn", "slide"] = "turn"
    level: LevelKind = "auto"
    level_polygon_px: tuple[tuple[float, float], ...] = ()
    level_mm: float | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        c = self.SECTION
        v.normalise(self, (
            *((s.name, s.check) for s in (MEAN_HEIGHT_ERROR, STILL_MOTION, FSSS_LEVEL)),
            ("finite_amplitude_correction", v.boolean),
            ("remove_mean_displacement", v.boolean),
            ("level_polygon_px", _polygon)), c)
        poly = self.level_polygon_px
        if self.level == "known_region":
            if len(poly) < 3 or self.level_mm is None:
                raise ValueError(f"{c}.level = 'known_region' needs level_polygon_px (at "
                                 f"least 3 points, has {len(poly)}) and level_mm")
            v.store(self, "level_mm", v.real(f"{c}.level_mm", self.level_mm, unit="mm", gt=0))
        elif poly or self.level_mm is not None:
            raise ValueError(f"{c}.level_polygon_px and {c}.level_mm are read only with "
                             f"{c}.level = 'known_region' (level is {self.level!r})")
        if self.remove_mean_displacement and self.camera in self.still_mask_files:
            raise ValueError(f"{c}: give still_mask_files or remove_mean_displacement, "
                             "not both")


def _polygon(where: str, value: object) -> tuple[tuple[float, float], ...]:
    """Polygon points ``(u, v)`` px, each checked (``where[k]``)."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise ValueError(f"{where}={value!r} is invalid: must be a list of points (u, v) px")
    return tuple(v.real_pair(f"{where}[{k}]", p, unit="px", names="(u, v)")
                 for k, p in enumerate(value))


def fsss_geometry_from_scene(scene: SceneRecord, camera: PinholeCamera, *,
                             index_error: float = 0.0,
                             mean_height_error_mm: float = 0.0) -> FSSSGeometry:
    """FS-SS geometry (depth, indices, layers, camera distance) from a resolved scene.

    ``index_error`` and ``mean_height_error_mm`` are added to the scene's index and
    depth: what a reconstruction assumes when it gets them wrong.
    """
    stack = scene.stack
    return FSSSGeometry(
        mean_height_mm=scene.depth_mm + mean_height_error_mm,
        index_liquid=stack.index + index_error,
        index_above=stack.index_above,
        layers_below=tuple(Layer(t, n) for t, n in stack.layers_below()),
        camera_distance_mm=float(camera.centre_mm[2]),
    )


@dataclass(frozen=True)
class FSSSOutput:
    """FS-SS result (y increasing along rows): ``dx_mm``, ``dy_mm`` at the sample nodes on the
    pattern plane, the height at ``x_mm``, ``y_mm`` (``result.grid_plane``)."""

    result: FSSSResult
    piv: DisplacementField  # the engine's (PIV, FCD or the flow)
    elevation_mm: FloatArray  # (ny, nx) interface elevation above the pattern
    dx_mm: FloatArray
    dy_mm: FloatArray
    x_mm: FloatArray
    y_mm: FloatArray
    motion: CameraMotion | None = None  # the camera or backdrop motion removed
    uniform: UniformPart | None = None  # the engine's field's uniform part, before removal
    engine: DisplacementField | None = None  # the engine's own field where ``piv`` replaced it


def fsss_from_images(
    reference: NDArray[Any],
    measurement: NDArray[Any],
    camera: PinholeCamera,
    geometry: FSSSGeometry,
    *,
    piv_settings: EngineSettings,
    finite_amplitude_correction: bool = True,
    mask: NDArray[np.bool_] | None = None,
    progress: bool = False,
    mapping: PinholeMapping | None = None,
    still: NDArray[np.bool_] | None = None,
    still_where: str = "still region",
    remove_mean: bool = False,
    still_motion: Literal["turn", "slide"] = "turn",
    exact: Callable[[DisplacementField], DisplacementField] | None = None,
    level: LevelKind = "auto",
    level_polygon_px: tuple[tuple[float, float], ...] = (),
    level_mm: float | None = None,
    footprint_mm: tuple[float, float] | None = None,
) -> FSSSOutput:
    """FS-SS height from a flat-interface reference and a measurement image.

    Parameters
    ----------
    reference, measurement : ndarray, shape (H, W)
        Vertical-camera images (flat interface at the mean height; deformed).
    camera : PinholeCamera
        The calibrated vertical camera (its z = 0 mapping converts px to mm).
    geometry : FSSSGeometry
    piv_settings : PIVSettings, FCDSettings or FlowSettings
        The displacement engine's settings: PIV's, FCD's for a checkerboard, or the
        optical flow's.
    finite_amplitude_correction : bool
    mask : ndarray of bool, optional
        Pixels with pattern (True) in the measurement image.
    progress : bool
    mapping : PinholeMapping, optional
        The calibrated camera with its lens distortion: image positions go
        onto the pattern plane through it (``camera`` is then its pinhole).
    still : ndarray of bool, optional
        Pixels not under the interface: the uniform shift the engine finds there is
        subtracted from the field (:func:`fslab.reconstruct.motion.compensate`).
    still_where : str
        How the still region is named in an error.
    remove_mean : bool
        Subtract the field's mean displacement instead.
    still_motion : {"turn", "slide"}
        How the film moved (:class:`FSSSRunSettings`).
    exact : callable, optional
        Replaces the engine's field by another at the same vectors (the exact one of a
        rendered run, :func:`exact_displacement`) before the height is computed.

    Returns
    -------
    FSSSOutput
    """
    if abs(camera.angle_deg) > 1.0:
        raise ValueError(
            f"FS-SS needs a vertical camera: {camera.name!r} is tilted {camera.angle_deg:.1f} deg"
        )
    res, motion, uniform = compensated_displacements(
        piv_settings, reference, measurement, camera=camera.name, mask=mask, still=still,
        still_where=still_where, remove_mean=remove_mean, progress=progress,
        still_scale=1.0 if still_motion == "turn" else 1.0 / (
            1.0 - geometry.apparent_depth_shift_mm / geometry.camera_distance_mm))
    own = res
    if exact is not None:
        res = exact(res)
    uu, vv = np.meshgrid(res.x_px, res.y_px)
    d = np.stack([res.u_px, res.v_px], axis=-1)
    p_plus = _on_pattern(camera, mapping, uu + d[..., 0] / 2, vv + d[..., 1] / 2)
    p_minus = _on_pattern(camera, mapping, uu - d[..., 0] / 2, vv - d[..., 1] / 2)
    centre = _on_pattern(camera, mapping, uu, vv)
    delta = p_plus - p_minus
    # rows of the image run toward -y: flip so y increases with the row index
    region = None
    if level == "known_region":
        from matplotlib.path import Path as Polygon

        if len(level_polygon_px) < 3:
            raise ValueError(f"level = 'known_region': level_polygon_px has "
                             f"{len(level_polygon_px)} points, a polygon needs at least 3")

        pts = np.column_stack([uu.ravel(), vv.ravel()])
        region = Polygon(np.asarray(level_polygon_px)).contains_points(pts).reshape(uu.shape)
    if centre[0, 0, 1] > centre[-1, 0, 1]:
        delta, centre = delta[::-1], centre[::-1]
        valid = res.valid[::-1]
        region = None if region is None else region[::-1]
    else:
        valid = res.valid
    # A calibrated camera is never exactly vertical: its grid on the pattern is a slight
    # homography of the PIV grid. The height is integrated on the uniform grid nearest it
    # (exact for an ideal vertical camera; a 1 deg tilt changes the spacing by ~1e-4).
    ny, nx = centre.shape[:2]
    if ny < 2 or nx < 2:
        h, w = np.shape(reference)[:2]
        raise ValueError(f"camera {camera.name!r}: its PIV grid is {nx} x {ny} vectors on its "
                         f"{w} x {h} px images: the heights need at least 2 x 2; use a "
                         "smaller window (--window) or taller/wider images")
    x_mm = _uniform(np.nanmean(centre[..., 0], axis=0))
    y_mm = _uniform(np.nanmean(centre[..., 1], axis=1))
    spacing = (float(np.mean(np.diff(y_mm))), float(np.mean(np.diff(x_mm))))
    fs = fsss_height(delta[..., 0], delta[..., 1], geometry, spacing_mm=spacing,
                     mask=valid, finite_amplitude_correction=finite_amplitude_correction,
                     x_mm=x_mm, y_mm=y_mm, sample_position="midpoint",
                     level=LevelSettings(level, level_mm if region is not None else None,
                                         region, footprint_mm))
    return FSSSOutput(result=fs, piv=res, elevation_mm=fs.height_mm + geometry.stack_thickness_mm,
                      dx_mm=delta[..., 0], dy_mm=delta[..., 1], x_mm=fs.x_mm, y_mm=fs.y_mm,
                      motion=motion, uniform=uniform, engine=None if exact is None else own)


def exact_displacement(truth: CameraTruth) -> Callable[[DisplacementField], DisplacementField]:
    """The field with its vectors replaced by the exact midpoint displacement of ``truth``
    (flat reference to measurement) where both are valid."""
    def replace(res: DisplacementField) -> DisplacementField:
        uu, vv = np.meshgrid(res.x_px, res.y_px)
        d = displacement_between(truth.landing_flatref_mm, truth.landing_mm, uu, vv,
                                 convention="midpoint")
        ok = res.valid & np.isfinite(d).all(axis=-1)
        return dataclasses.replace(res, u_px=np.where(ok, d[..., 0], np.nan),
                                   v_px=np.where(ok, d[..., 1], np.nan), valid=ok)
    return replace


def _uniform(values: FloatArray) -> FloatArray:
    """The evenly spaced values nearest ``values`` (a least-squares line over the index)."""
    k = np.arange(len(values), dtype=np.float64)
    if len(values) < 2:
        return np.asarray(values, dtype=np.float64)
    slope, offset = np.polyfit(k, values, 1)
    return np.asarray(offset + slope * k, dtype=np.float64)


def _on_pattern(camera: PinholeCamera, mapping: PinholeMapping | None, u_px: FloatArray,
                v_px: FloatArray) -> FloatArray:
    """Where image points land on the pattern plane z = 0 (mm), shape (..., 3)."""
    if mapping is None or not mapping.has_distortion:
        return camera.intersect_plane(u_px, v_px, 0.0)
    from fslab.reconstruct.calibration import image_to_object

    uv = np.stack([np.ravel(u_px), np.ravel(v_px)], axis=1)
    ok = np.isfinite(uv).all(axis=1)
    xy = np.full((len(uv), 2), np.nan)
    xy[ok] = image_to_object(mapping, uv[ok], z_mm=0.0)
    out = np.concatenate([xy, np.zeros((len(uv), 1))], axis=1)
    return out.reshape(*np.shape(u_px), 3)


@dataclass(frozen=True)
class FSSSCamera:
    """The vertical camera FS-SS uses: what it is, its lens distortion and calibration quality."""

    camera: PinholeCamera
    kind: Literal["exact", "pinhole", "nominal"]
    mapping: PinholeMapping | None = None
    warnings: tuple[str, ...] = ()
    calibration: CalibrationResult | None = None

    @property
    def quality(self) -> CalibrationQuality | None:
        """The calibration's residuals (None: not calibrated from target images)."""
        c = self.calibration
        return None if c is None else CalibrationQuality("pinhole", c.residual_rms_px,
                                                         c.residual_max_px)


def fsss_camera(run: Run, settings: FSSSRunSettings) -> FSSSCamera:
    """The run's exact camera, the pinhole calibrated from its target images, or the nominal one.

    Raises
    ------
    ValueError
        ``calibration = "exact"`` on a run without truth, or a target not found.
    """
    name = settings.camera
    model = resolve_calibration(run, settings)
    if model == "nominal":
        lab = run.manifest.lab
        if lab is not None and lab.camera_source.get(name) in ("backdrop", "scale_target"):
            return FSSSCamera(run.cameras[name], "nominal", warnings=(
                f"camera {name!r} has no target planes: FS-SS uses the vertical camera "
                "scaled at import (by the checkerboard backdrop's period or one target "
                "image), whose focal length is only as good as the setup's distance_mm",))
        return FSSSCamera(run.cameras[name], "nominal", warnings=(
            f"camera {name!r} has no target images: FS-SS uses the setup's nominal "
            "camera, whose scale is only as good as its distance, focal length and "
            "pixel pitch",))
    if model == "exact":
        return FSSSCamera(run.cameras[name], "exact")
    from fslab.reconstruct.calibration import PinholeMapping, calibrate_run

    res = calibrate_run(run, model="pinhole", cameras=[name])[name]
    if not isinstance(res.mapping, PinholeMapping):  # calibrated as a pinhole above
        raise TypeError(f"camera {name!r}: expected a pinhole calibration")
    return FSSSCamera(res.mapping.camera, "pinhole", res.mapping, calibration=res)


def reconstruct_fsss(
    run_dir: str | Path | Run,
    settings: FSSSRunSettings = FSSSRunSettings(),
    *,
    progress: bool = True,
    figures: bool = True,
    out_dir: Path | None = None,
    camera: FSSSCamera | None = None,
) -> ReconResult:
    """Run FS-SS on a run directory and write ``recon/fsss/`` atomically.

    Writes ``result.json``, ``height.npz`` (elevation ``fsss``, true elevation
    and ``mask``, ``dx_mm``, ``dy_mm``), ``vectors_<camera>.npz`` and, with
    ``figures``, ``profiles.png`` and ``height_error.png``. A run without truth
    (a lab's own images) gets the height and the PIV, no errors.

    Parameters
    ----------
    run_dir : str, Path or Run
        The run, or a frame of a time series (:meth:`fslab.rundir.Run.at_frame`).
    settings : FSSSRunSettings
    progress, figures : bool
        Show a progress bar; draw the figures.
    out_dir : Path, optional
        Write here instead of ``recon/fsss/`` (a frame of a time series).
    camera : FSSSCamera, optional
        The camera from :func:`fsss_camera` (calibrated once for every frame).

    Returns
    -------
    ReconResult
        What ``result.json`` holds.
    """
    run = run_dir if isinstance(run_dir, Run) else load_run(run_dir)
    check_target(Path(out_dir or run.recon_dir("fsss")))  # writable? before the work
    if settings.camera not in run.cameras:
        raise ValueError(f"run {run.path}: no camera {settings.camera!r} "
                         f"(has {', '.join(run.cameras)}); FS-SS needs the vertical camera")
    if settings.displacement == "truth" and not run.has_truth:
        raise ValueError(f"run {run.path}: fsss.displacement = 'truth' needs a run with "
                         "truth (rendered by fslab); this one has none")
    t0 = time.perf_counter()
    used = camera or fsss_camera(run, settings)
    cam = used.camera
    t_cal = time.perf_counter() - t0
    scene = run.scene
    geometry = fsss_geometry_from_scene(scene, cam, index_error=settings.index_error,
                                        mean_height_error_mm=settings.mean_height_error_mm)
    mm_px = cam.mm_per_px()
    validation, window = settings.piv_windows(run, mm_px)
    warnings = (*used.warnings,
                *(input_warnings(scene, mm_px, window) if settings.engine == "piv" else ()))
    engine = engine_settings(settings, PIVSettings(
        overlap=settings.overlap, **pass_fields(validation, window, settings.n_passes),
        **validation_fields(validation)))
    ref = run.image(settings.camera, "flat_reference")
    meas = run.image(settings.camera, "measurement")
    truth = run.truth(settings.camera) if run.has_truth else None
    roi = roi_mask(truth) if settings.roi == "truth" and truth is not None else None
    roi, mask_notes = camera_mask(run, settings.camera, settings.mask_files, roi,
                                  sense=settings.mask_sense)
    still, still_where = still_region(run, settings.camera, settings.still_mask_files)
    if still is None and settings.still_motion != "turn":
        raise ValueError(f"fsss.still_motion={settings.still_motion!r} needs a still region "
                         f"(--still-mask, or the setup's still_mask or still_polygon_px) of "
                         f"camera {settings.camera!r}")
    if still is not None and settings.remove_mean_displacement:
        raise ValueError(f"{still_where}: the run marks a still region; give it or "
                         "remove_mean_displacement (--remove-mean-displacement), not both")
    warnings = (*warnings, *mask_notes, *mask_warning(run, settings.camera, roi))
    roi = without_still(roi, still)
    t0 = time.perf_counter()
    out = fsss_from_images(ref, meas, cam, geometry, piv_settings=engine,
                           finite_amplitude_correction=settings.finite_amplitude_correction,
                           mask=roi, progress=progress, mapping=used.mapping, still=still,
                           still_where=still_where,
                           remove_mean=settings.remove_mean_displacement,
                           still_motion=settings.still_motion,
                           exact=exact_displacement(truth) if truth is not None
                           and settings.displacement == "truth" else None,
                           level=settings.level, level_polygon_px=settings.level_polygon_px,
                           level_mm=settings.level_mm,
                           # a rendered slab's footprint is the interface's extent; a lab's
                           # setup's is the stereo grid's region, not its tank's: there the
                           # fitted wave's own mean is h_p (a tank of whole periods, or
                           # large against the wavelength)
                           footprint_mm=None if run.manifest.lab is not None
                           else scene.stack.footprint_mm)
    seconds = time.perf_counter() - t0
    if out.motion is None and out.uniform is not None and out.uniform.reads_as_slope:
        warnings = (*warnings, motion_warning(settings.camera, out.uniform, mm_per_px=mm_px,
                                              h_star_mm=geometry.h_star_mm))
    warnings = (*warnings, *out.piv.warnings)

    true_mm = None
    mask = out.result.mask
    d_true = None
    piv_all: dict[str, PivStats] = {}
    piv_inside: dict[str, PivStats] = {}
    estimate = EstimatorResult(n_valid=int(mask.sum()))
    if truth is not None:
        uu, vv = np.meshgrid(out.piv.x_px, out.piv.y_px)
        d_true = displacement_between(truth.landing_flatref_mm, truth.landing_mm, uu, vv,
                                      convention="midpoint")
        true_mm = true_height(run, out.x_mm, out.y_mm)
        mask = mask & np.isfinite(true_mm)
        metrics: Metrics = score(out.elevation_mm, true_mm, out.x_mm, out.y_mm, mask=mask,
                                 wave=wave_kind(scene))
        estimate = EstimatorResult(metrics=metrics, n_valid=int(mask.sum()))
        inside = window_coverage(roi if roi is not None else roi_mask(truth), out.piv) > 0.999
        own = out.engine or out.piv  # the engine's error, also when the truth replaced it
        piv_all[settings.camera] = PivStats.from_dict(piv_error(own, d_true))
        piv_inside[settings.camera] = PivStats.from_dict(piv_error(own, d_true,
                                                                   select=inside))
    result = ReconResult(
        method="fsss", scene=scene.name, run=str(run.path),
        settings=ResultSettings.from_json({**asdict(settings),
                  "window_px": list(window) if settings.engine == "piv" else None,
                  "validation": asdict(validation), "calibration": used.kind,
                  "piv_passes": ({settings.camera: out.piv.schedule()}
                                 if isinstance(out.piv, PIVResult) else None)}),
        estimators={"fsss": estimate}, has_truth=truth is not None,
        piv=piv_all, piv_interior=piv_inside,
        calibration={} if used.quality is None else {settings.camera: used.quality},
        seconds={"calibration": t_cal, "piv_and_height": seconds, "total": seconds + t_cal},
        warnings=warnings,
        diagnostics=Diagnostics.from_json({
                     "h_p_mm": geometry.mean_height_mm, "h_star_mm": geometry.h_star_mm,
                     "camera_distance_mm": geometry.camera_distance_mm,
                     "n_iterations": out.result.n_iterations,
                     "converged": out.result.converged,
                     "grid_plane": out.result.grid_plane,
                     "n_outside_field": out.result.n_outside,
                     "level": out.result.level.to_dict(),
                     "camera_motion": {} if out.motion is None
                     else {settings.camera: out.motion.to_dict()},
                     "engine": engine_diagnostics(out.piv, roi), **frame_diagnostics(run)}),
    )
    with atomic_dir(out_dir or run.recon_dir("fsss")) as tmp:
        HeightMaps(x_mm=out.x_mm, y_mm=out.y_mm, elevation_mm={"fsss": out.elevation_mm},
                   true_mm=true_mm, fields={"mask": mask, "dx_mm": out.dx_mm,
                                            "dy_mm": out.dy_mm,
                                            "grid_plane": np.array(out.result.grid_plane)}
                   ).write(tmp)
        VectorField(camera=settings.camera, x_px=out.piv.x_px, y_px=out.piv.y_px,
                    u_px=out.piv.u_px, v_px=out.piv.v_px, valid=out.piv.valid,
                    u_true_px=None if d_true is None else d_true[..., 0],
                    v_true_px=None if d_true is None else d_true[..., 1],
                    fields=out.piv.quality_fields(),
                    masked=vectors_in_mask(roi, out.piv.x_px, out.piv.y_px)).write(tmp)
        write_result(tmp, result)
        if figures and isinstance(out.piv, PIVResult):
            from fslab.reconstruct.figures import plot_piv_quality

            plot_piv_quality([(settings.camera, out.piv.x_px, out.piv.y_px, out.piv.peak_ratio,
                               out.piv.replaced,
                               None if used.quality is None else used.quality.residual_rms_px)],
                             tmp / "quality.png", title=f"FS-SS PIV quality, {scene.name}")
        elif figures:
            _engine_figure(out.piv, settings.camera, tmp / "quality.png",
                           f"FS-SS {settings.engine} quality, {scene.name}")
        if figures and used.calibration is not None:
            from fslab.reconstruct.figures import plot_calibration_residuals

            uv, res, plane = used.calibration.residual_points()
            plot_calibration_residuals([(settings.camera, uv, res, plane,
                                         (cam.width_px, cam.height_px))],
                                       tmp / "calibration.png",
                                       title=f"Calibration residuals, {scene.name}")
        if figures and true_mm is not None:
            from fslab.reconstruct.figures import plot_height_and_error, plot_profiles

            h_plot = np.where(mask, out.elevation_mm, np.nan)
            title = f"FS-SS, {scene.name}"
            plot_profiles(h_plot, true_mm, out.x_mm, out.y_mm, tmp / "profiles.png", title=title)
            plot_height_and_error(h_plot, true_mm, out.x_mm, out.y_mm, tmp / "height_error.png",
                                  title=title)
    return result


def _engine_figure(res: DisplacementField, camera: str, path: Path, title: str) -> None:
    """``quality.png`` of a per-pixel engine: its quality arrays and where it is valid."""
    from fslab.reconstruct.fcd import REASONS
    from fslab.reconstruct.figures import plot_engine_quality

    plot_engine_quality([(camera, res.x_px, res.y_px, res.quality_fields(), res.valid)], path,
                        categories={"reason": REASONS}, title=title)
