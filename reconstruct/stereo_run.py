"""Stereo-PIV-SS on a run directory: calibration, PIV per camera, pseudo vectors, heights.

I/O edge around :mod:`fslab.reconstruct.stereo`. Writes ``recon/stereo/`` atomically:
``height.npz`` (object grid, both estimators' elevations, the truth, dx, dy,
dz, disparity), ``result.json`` (per estimator, against the exact surface),
and figures (dx / dy / dz contour maps as the thesis's fig. 5.16, profiles and
error maps per estimator).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from fslab import pivsettings as ps
from fslab import validate as v
from fslab.reconstruct.advice import input_warnings, wavelength_mm
from fslab.reconstruct.calibration import (
    CalibrationResult,
    calibrate_run,
    local_scale_mm_per_px,
)
from fslab.reconstruct.correspondence import displacement_between
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.engines import engine_diagnostics, engine_settings
from fslab.reconstruct.exact import ExactHeights, ExactSettings, Optics, exact_heights
from fslab.reconstruct.metrics import score
from fslab.reconstruct.motion import CameraMotion, compensated_displacements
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
from fslab.reconstruct.stereo import (
    PseudoVectors,
    StereoStack,
    apparent_flat_shift,
    pseudo_vectors,
    ray_tangent,
    stereo_heights,
)
from fslab.reconstruct.truth import piv_error, roi_mask, true_height, wave_kind, window_coverage
from fslab.rundir import (
    CalibrationQuality,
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
from fslab.runsettings import CAMERAS, ESTIMATOR, STEREO_LEVEL

__all__ = [
    "StereoRunSettings",
    "reconstruct_stereo",
    "stereo_calibration",
    "stereo_model",
    "stereo_stack_from_scene",
]

Estimator = Literal["dz", "slope", "both", "exact", "all"]
#: The height estimators each ``estimator`` setting runs.
ESTIMATORS: dict[str, tuple[str, ...]] = {"dz": ("dz",), "slope": ("slope",),
                                          "both": ("dz", "slope"), "exact": ("exact",),
                                          "all": ("dz", "slope", "exact")}
CalibrationModel = Literal["exact", "pinhole", "soloff"]
LevelConstraint = Literal["calibration", "flat_reference"]


@dataclass(frozen=True)
class StereoRunSettings(RunSettingsBase):
    """How Stereo-PIV-SS is run on a run directory.

    The fields it shares with FS-SS are :class:`RunSettingsBase`'s (``window_px``,
    ``overlap``, ``n_passes``, ``calibration``, ``roi``, ``displacement``,
    ``validation``, ``mask_files``, ``mask_sense``, ``index_error``, ``engine``, ``fcd``,
    ``flow``, ``still_mask_files``); ``window_px`` = None is 36 x 36 px at the thesis
    camera (thesis: 36-100 px), at the run's pixel size. With ``engine`` FCD or the flow,
    the pair is first brought together by the displacement a flat layer at the scene's
    mean height gives (their limits are small displacements), the rest found by the
    engine. Its own:

    Parameters
    ----------
    calibration : {"auto", "pinhole", "soloff", "exact"}
        Mapping function from the calibration-target images (pinhole: OpenCV camera
        model, exact for a rendered pinhole; soloff: the polynomial of Soloff et al.
        1997, linear in z with two planes), or the manifest's exact cameras (separates
        calibration error from method error). ``"auto"``: pinhole
        (:func:`fslab.reconstruct.run_settings.resolve_calibration`).
    estimator : {"dz", "slope", "both", "exact", "all"}
        Height from dz (thesis eq. 4.6 inverted), from the slope carried by
        (dx, dy) integrated and levelled by the mean of the dz height, both;
        ``exact``: the surface whose refracted rays reproduce what every camera
        saw (:mod:`fslab.reconstruct.exact`, started from the slope estimate);
        ``all``: the three.
    cameras : tuple of str
        The cameras: the first two are the stereo pair of dz and slope; the
        exact estimator uses every camera given (a third, e.g. the vertical
        one, adds its rays).
    initial_window_px : (int, int), int or None
        First-pass PIV window (height, width) px, each side >= 4 and >= the final
        window's (an int: a square). ``None``: twice the final window, or larger when
        the flat-interface displacement expected from the scene's mean height and camera
        angle needs it (at least 4x that shift: a flat 20 mm slab at 23.5 deg moves the
        pattern ~60 px at 2048 px).
    exact : ExactSettings
        Settings of the exact estimator (knot spacing, index fit, ...).
    level : {"calibration", "flat_reference"}
        What sets the absolute level. ``calibration`` (default): the calibrated cameras
        alone; right to ~1 um when the target planes span the layer (the rendered
        default), biased by the camera distance when they are only a few mm apart
        (docs/physics.md, "The absolute level"). ``flat_reference``: the same cameras
        and estimators also reconstruct the ``flat_reference`` image, the interface
        flat at its known level at rest (``interface.mean_height_mm``: a liquid at
        rest, a flat plate of known thickness); what each gets wrong there, averaged
        over the points it reports on the measurement, is subtracted from its heights.
        That cancels a calibration's depth bias but adds the flat's own error (the
        PIV of one uniform shift: +9 to +11 um at 512 px): for thin target volumes.
    """

    SECTION: ClassVar[str] = "stereo"

    calibration: Literal["auto", "pinhole", "soloff", "exact"] = "auto"
    estimator: Estimator = "both"
    cameras: tuple[str, ...] = CAMERAS
    initial_window_px: tuple[int, int] | None = None
    exact: ExactSettings = field(default_factory=ExactSettings)
    level: LevelConstraint = "calibration"

    def __post_init__(self) -> None:
        super().__post_init__()
        c = self.SECTION
        v.normalise(self, ((s.name, s.check) for s in (ESTIMATOR, STEREO_LEVEL)), c)
        if self.initial_window_px is not None:
            given = self.initial_window_px
            first = ps.window(f"{c}.initial_window_px",
                              (given, given) if isinstance(given, int) else given)
            if self.window_px is not None and (first[0] < self.window_px[0]
                                               or first[1] < self.window_px[1]):
                raise ValueError(f"{c}.initial_window_px={given!r} is out of range: must be "
                                 f">= the final window {self.window_px} px on each side")
            v.store(self, "initial_window_px", first)
        if (isinstance(self.cameras, str) or len(self.cameras) < 2
                or len(set(self.cameras)) != len(self.cameras)):
            raise ValueError(f"{c}.cameras={self.cameras!r} is invalid: must be two or more "
                             "different camera names")
        v.store(self, "cameras", tuple(str(n) for n in self.cameras))
        if isinstance(self.exact, Mapping):  # from a sweep spec or case table
            v.store(self, "exact", ExactSettings(**self.exact))
        if not isinstance(self.exact, ExactSettings):
            raise ValueError(f"{c}.exact={self.exact!r} is invalid: must be exact settings")


def stereo_stack_from_scene(scene: SceneRecord, *, index_error: float = 0.0) -> StereoStack:
    """Indices and fixed layers of a resolved scene's stack (the liquid's index plus
    ``index_error``: what a reconstruction assumes when it gets it wrong)."""
    st = scene.stack
    return StereoStack(index_liquid=st.index + index_error, index_above=st.index_above,
                       layers_below=st.layers_below())


def _initial_window(settings: StereoRunSettings, window: tuple[int, int], mappings: list[Any],
                    stack: StereoStack, depth_mm: float, image_px: int) -> tuple[int, int]:
    """First-pass window (height, width): 2x the final one, or 4x the expected
    flat-interface shift (square)."""
    if settings.initial_window_px is not None:
        return settings.initial_window_px
    need = int(np.ceil(4 * _flat_shift_px(mappings, stack, depth_mm) / 8.0) * 8)
    side = int(min(max(2 * max(window), need), image_px // 2))
    return side, side


def _flat_shift_px(mappings: list[Any], stack: StereoStack, depth_mm: float) -> float:
    """The largest apparent shift (px) a flat layer at ``depth_mm`` gives the cameras."""
    shift_px = 0.0
    for mp in mappings:
        t = ray_tangent(mp, np.zeros((1, 3)))
        shift_mm = float(np.linalg.norm(apparent_flat_shift(t, stack, depth_mm)))
        shift_px = max(shift_px, shift_mm / float(local_scale_mm_per_px(mp, np.zeros((1, 3)))[0]))
    return shift_px


def _flat_prior_px(mapping: Any, stack: StereoStack, depth_mm: float) -> tuple[float, float]:
    """The image displacement (px) a flat layer at ``depth_mm`` gives at the origin: the
    apparent shift on the pattern through the camera's jacobian."""
    origin = np.zeros((1, 3))
    delta = apparent_flat_shift(ray_tangent(mapping, origin), stack, depth_mm)[0]
    d = mapping.jacobian(origin)[0][:, :2] @ delta
    return float(d[0]), float(d[1])


def _with_displacement(res: DisplacementField, d: NDArray[np.float64]) -> DisplacementField:
    """The PIV result with its vectors replaced by ``d`` (ny, nx, 2) where both are valid."""
    ok = res.valid & np.isfinite(d).all(axis=-1)
    return dataclasses.replace(res, u_px=np.where(ok, d[..., 0], np.nan),
                               v_px=np.where(ok, d[..., 1], np.nan), valid=ok)


def _object_grid(run: Run, fields: list[DisplacementField], mappings: list[Any]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A regular grid over the slab footprint at the PIV vector spacing."""
    fx, fy = run.scene.stack.footprint_mm
    scale = float(np.mean([local_scale_mm_per_px(m, np.zeros((1, 3)))[0] for m in mappings]))
    step_px = float(np.mean([np.diff(f.x_px).mean() for f in fields]))
    step = step_px * scale
    nx = int(np.floor(fx / step)) + 1
    ny = int(np.floor(fy / step)) + 1
    x = (np.arange(nx, dtype=np.float64) - (nx - 1) / 2) * step
    y = (np.arange(ny, dtype=np.float64) - (ny - 1) / 2) * step
    return x, y


def _calibration_figure(calib: Mapping[str, CalibrationResult], cameras: tuple[str, ...],
                        run: Run, path: Path) -> None:
    """``calibration.png``: each camera's target residuals (none for exact cameras)."""
    from fslab.reconstruct.figures import plot_calibration_residuals

    shown = []
    for c in cameras:
        if calib[c].planes:
            uv, res, plane = calib[c].residual_points()
            cam = run.cameras[c]
            shown.append((c, uv, res, plane, (cam.width_px, cam.height_px)))
    if shown:
        plot_calibration_residuals(shown, path,
                                   title=f"Calibration residuals, {run.scene.name}")


def _contours(pv: PseudoVectors, path: Path, title: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 4), dpi=110)
    for k, (name, data) in enumerate((("dx", pv.dx_mm), ("dy", pv.dy_mm), ("dz", pv.dz_mm))):
        ax = fig.add_subplot(1, 3, k + 1)
        d = np.where(pv.valid, data, np.nan)
        cs = ax.contourf(pv.x_mm, pv.y_mm, d, levels=20, cmap="RdBu_r")
        fig.colorbar(cs, ax=ax, label=f"{name} [mm]")
        ax.set_title(f"{name} (pseudo vector)")
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_aspect("equal")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)


def _exact(settings: StereoRunSettings, mappings: list[Any], fields: list[DisplacementField],
           stack: StereoStack, x_mm: NDArray[np.float64], y_mm: NDArray[np.float64],
           heights: dict[str, NDArray[np.float64]], wavelength: float | None) -> ExactHeights:
    """The exact estimator, started from the slope estimate (the dz one where it has none)."""
    start = heights["slope"]
    if np.isfinite(start).sum() < 0.5 * np.isfinite(heights["dz"]).sum():
        start = heights["dz"]
    optics = Optics(index_above=stack.index_above, index_liquid=stack.index_liquid,
                    base_mm=stack.base_mm, layers_below=stack.layers_below)
    return exact_heights(mappings, fields, settings.cameras, optics, x_mm, y_mm, start,
                         settings=settings.exact, wavelength_mm=wavelength)


def _exact_warnings(ex: ExactHeights, outlier_sigma: float) -> tuple[str, ...]:
    sol = ex.solution
    out = []
    for name, (masked, total) in ex.masked_per_camera().items():
        if masked:
            out.append(f"exact: camera {name!r}: {masked} of {total} rays masked, their "
                       f"residual over {outlier_sigma:g} sigma "
                       f"(sigma {sol.noise_mm * 1e3:.2g} um): "
                       "caustics, total internal reflection or PIV outliers")
    if abs(sol.index_level_correlation) > 0.95:
        out.append(f"exact: the fitted index {sol.index_liquid:.4f} trades off against the "
                   f"mean level (correlation {sol.index_level_correlation:+.2f}): this surface "
                   "cannot tell a deeper, weaker refractor from a shallower, stronger one (a "
                   "flat surface, or slopes across the cameras' plane); both may be off")
    if not sol.converged:
        out.append(f"exact: the inversion stopped after {sol.iterations} iterations without "
                   "converging; its heights may be off")
    return tuple(out)


def _exact_diagnostics(ex: ExactHeights) -> dict[str, Any]:
    sol = ex.solution
    return {"exact_iterations": sol.iterations, "exact_converged": sol.converged,
            "exact_noise_mm": sol.noise_mm, "exact_index": sol.index_liquid,
            "exact_index_sigma": sol.index_sigma,
            "exact_index_level_correlation": sol.index_level_correlation,
            "exact_rays": int(sol.used.sum()),
            "exact_masked": int(sol.masked.sum()), "exact_start": ex.start,
            "exact_knots": [sol.grid.nx, sol.grid.ny],
            "exact_sigma_median_mm": float(np.nanmedian(ex.sigma_mm))
            if np.isfinite(ex.sigma_mm).any() else None}


def _level_constraint(run: Run, settings: StereoRunSettings) -> str:
    """The level constraint ``settings.level`` asks for, checked against the run."""
    missing = [c for c in settings.cameras if not run.has_image(c, "flat_reference")]
    if settings.level == "flat_reference" and missing:
        raise ValueError(f"run {run.path}: stereo.level = 'flat_reference' needs the "
                         f"flat_reference image of every camera; camera {missing[0]!r} has "
                         "none (allowed: 'calibration')")
    return settings.level


@dataclass(frozen=True)
class _FlatLevel:
    """The estimators' heights of the ``flat_reference`` interface, at its known level."""

    level_mm: float
    heights: dict[str, NDArray[np.float64]]

    def bias_mm(self, estimator: str, where: NDArray[np.bool_]) -> float:
        """Mean error of ``estimator`` on the flat over ``where`` (its own finite points
        there); NaN where it has none."""
        h = self.heights[estimator]
        sel = where & np.isfinite(h)
        return float(np.mean(h[sel]) - self.level_mm) if sel.any() else float("nan")


def _flat_level(run: Run, settings: StereoRunSettings, engine: Any, mappings: list[Any],
                stack: StereoStack, masks: Mapping[str, Any], x_mm: NDArray[np.float64],
                y_mm: NDArray[np.float64], estimators: tuple[str, ...],
                wavelength: float | None) -> _FlatLevel:
    """Every estimator run on reference -> ``flat_reference`` with the same cameras,
    engine and masks: the flat interface at the run's level at rest."""
    fields: list[DisplacementField] = []
    for cam, mp in zip(settings.cameras, mappings, strict=True):
        still, still_where = still_region(run, cam, settings.still_mask_files)
        res, _, _ = compensated_displacements(
            engine, run.image(cam, "reference"), run.image(cam, "flat_reference"),
            camera=cam, mask=masks[cam], still=still, still_where=still_where,
            progress=False, prior_px=_flat_prior_px(mp, stack, run.scene.depth_mm))
        if settings.displacement == "truth":
            truth = run.truth(cam)
            uu, vv = np.meshgrid(res.x_px, res.y_px)
            res = _with_displacement(res, displacement_between(
                truth.landing_flat_mm, truth.landing_flatref_mm, uu, vv,
                convention="midpoint"))
        fields.append(res)
    pv = pseudo_vectors(mappings, fields, x_mm, y_mm)
    heights = stereo_heights(pv, stack)
    if "exact" in estimators:
        heights["exact"] = _exact(settings, mappings, fields, stack, x_mm, y_mm, heights,
                                  wavelength).elevation_mm
    return _FlatLevel(level_mm=float(run.scene.interface.footprint_mean_mm),
                      heights={k: heights[k] for k in estimators})


def stereo_calibration(run: Run, settings: StereoRunSettings) -> dict[str, CalibrationResult]:
    """Each camera's mapping as ``settings.calibration`` says (from the target images;
    ``"auto"`` resolved by :func:`fslab.reconstruct.run_settings.resolve_calibration`)."""
    return calibrate_run(run, model=stereo_model(run, settings),
                         cameras=list(settings.cameras))


def stereo_model(run: Run, settings: StereoRunSettings) -> CalibrationModel:
    """The calibration model of ``settings`` on ``run`` (``"auto"`` resolved)."""
    model = resolve_calibration(run, settings)
    assert model != "nominal"  # no nominal fallback for a stereo pair
    return model


def reconstruct_stereo(
    run_dir: str | Path | Run,
    settings: StereoRunSettings = StereoRunSettings(),
    *,
    progress: bool = True,
    figures: bool = True,
    out_dir: Path | None = None,
    calibration: Mapping[str, CalibrationResult] | None = None,
) -> ReconResult:
    """Run Stereo-PIV-SS on a run directory and write ``recon/stereo/`` atomically.

    Writes ``result.json``, ``height.npz`` (elevations ``dz`` and ``slope``, the
    pseudo vectors, the registered slopes), ``vectors_<camera>.npz`` and, with
    ``figures``, the pseudo-vector contours and per estimator the profiles
    and the height error. A run without truth gets heights, PIV and
    calibration quality, no errors.

    Parameters
    ----------
    run_dir : str, Path or Run
        The run, or a frame of a time series (:meth:`fslab.rundir.Run.at_frame`).
    settings : StereoRunSettings
    progress, figures : bool
        Show a progress bar; draw the figures.
    out_dir : Path, optional
        Write here instead of ``recon/stereo/`` (a frame of a time series).
    calibration : mapping of str to CalibrationResult, optional
        From :func:`stereo_calibration` (calibrated once for every frame).

    Returns
    -------
    ReconResult
        What ``result.json`` holds.
    """
    run = run_dir if isinstance(run_dir, Run) else load_run(run_dir)
    check_target(Path(out_dir or run.recon_dir("stereo")))  # writable? before the work
    missing = [c for c in settings.cameras if c not in run.cameras]
    if missing:
        raise ValueError(f"run {run.path}: no camera {missing[0]!r} (has "
                         f"{', '.join(run.cameras)}); Stereo-PIV-SS needs a stereo pair")
    if settings.displacement == "truth" and not run.has_truth:
        raise ValueError(f"run {run.path}: stereo.displacement = 'truth' needs a run with "
                         "truth (rendered by fslab); this one has none")
    level_constraint = _level_constraint(run, settings)
    t0 = time.perf_counter()
    model = stereo_model(run, settings)
    calib = calibration or stereo_calibration(run, settings)
    t_cal = time.perf_counter() - t0
    mappings = [calib[c].mapping for c in settings.cameras]
    stack = stereo_stack_from_scene(run.scene, index_error=settings.index_error)
    mm_px = float(np.mean([local_scale_mm_per_px(m, np.zeros((1, 3)))[0] for m in mappings]))
    validation, window = settings.piv_windows(run, mm_px)
    warnings = input_warnings(run.scene, mm_px, window) if settings.engine == "piv" else ()
    first = _initial_window(settings, window, mappings, stack, run.scene.depth_mm,
                            min(run.cameras[settings.cameras[0]].width_px,
                                run.cameras[settings.cameras[0]].height_px))
    if validation.windows_px is not None:
        first = validation.windows_px[0]
        shift = _flat_shift_px(mappings, stack, run.scene.depth_mm)
        if settings.engine == "piv" and min(validation.windows_px[0]) < 4 * shift:
            # a window finds a shift reliably up to a quarter of its size (Keane & Adrian
            # 1990), the rule the default first window follows
            warnings = (*warnings, f"PIV windows_px: the first window, "
                        f"{validation.windows_px[0][1]}x{validation.windows_px[0][0]} px, is "
                        f"under four times the {shift:.1f} px the flat layer shifts the "
                        "pattern by: its correlation may not find that shift (the default "
                        "first window is at least four times it)")
    engine = engine_settings(settings, PIVSettings(
        overlap=settings.overlap, **pass_fields(validation, window, settings.n_passes,
                                                first),
        **validation_fields(validation)))
    fields: list[DisplacementField] = []
    vectors: list[VectorField] = []
    piv_stats: dict[str, PivStats] = {}
    piv_interior: dict[str, PivStats] = {}
    motions: dict[str, CameraMotion] = {}
    engine_info: dict[str, Any] = {}
    masks: dict[str, Any] = {}
    t0 = time.perf_counter()
    for cam in settings.cameras:
        truth = run.truth(cam) if run.has_truth else None
        mask = roi_mask(truth) if settings.roi == "truth" and truth is not None else None
        mask, mask_notes = camera_mask(run, cam, settings.mask_files, mask,
                                       sense=settings.mask_sense)
        warnings = (*warnings, *mask_notes, *mask_warning(run, cam, mask))
        still, still_where = still_region(run, cam, settings.still_mask_files)
        mask = without_still(mask, still)
        masks[cam] = mask
        ref, meas = run.image(cam, "reference"), run.image(cam, "measurement")
        res, motion, _ = compensated_displacements(
            engine, ref, meas, camera=cam, mask=mask, still=still, still_where=still_where,
            progress=progress, prior_px=_flat_prior_px(mappings[settings.cameras.index(cam)],
                                                       stack, run.scene.depth_mm))
        if motion is not None:
            motions[cam] = motion
        fields.append(res)
        warnings = (*warnings, *(f"camera {cam!r}: {w}" for w in res.warnings))
        engine_info[cam] = engine_diagnostics(res, mask)
        d_true = None
        if truth is not None:
            uu, vv = np.meshgrid(res.x_px, res.y_px)
            d_true = displacement_between(truth.landing_flat_mm, truth.landing_mm, uu, vv,
                                          convention="midpoint")
            piv_stats[cam] = PivStats.from_dict(piv_error(res, d_true))
            inside = window_coverage(mask if mask is not None else roi_mask(truth), res) > 0.999
            piv_interior[cam] = PivStats.from_dict(piv_error(res, d_true, select=inside))
            if settings.displacement == "truth":
                res = _with_displacement(res, d_true)
                fields[-1] = res
        vectors.append(VectorField(
            camera=cam, x_px=res.x_px, y_px=res.y_px, u_px=res.u_px, v_px=res.v_px,
            valid=res.valid, u_true_px=None if d_true is None else d_true[..., 0],
            v_true_px=None if d_true is None else d_true[..., 1],
            fields=res.quality_fields(), masked=vectors_in_mask(mask, res.x_px, res.y_px)))
    t_piv = time.perf_counter() - t0
    x_mm, y_mm = _object_grid(run, fields, mappings)
    pv = pseudo_vectors(mappings, fields, x_mm, y_mm)
    heights = stereo_heights(pv, stack)
    true_mm = true_height(run, x_mm, y_mm) if run.has_truth else None
    wave = wave_kind(run.scene)
    estimators = ESTIMATORS[settings.estimator]
    extra: dict[str, NDArray[Any]] = {}
    seconds: dict[str, float] = {"calibration": t_cal, "piv": t_piv}
    diagnostics: dict[str, Any] = {}
    ex: ExactHeights | None = None
    if "exact" in estimators:
        t1 = time.perf_counter()
        ex = _exact(settings, mappings, fields, stack, x_mm, y_mm, heights,
                    wavelength_mm(run.scene))
        seconds["exact"] = time.perf_counter() - t1
        heights["exact"] = ex.elevation_mm
        extra["exact_sigma_mm"] = ex.sigma_mm
        for k, vf in enumerate(vectors):
            vectors[k] = dataclasses.replace(vf, fields={
                **vf.fields, "exact_residual_mm": ex.residual_map(k, vf.u_px.shape)})
        warnings = (*warnings, *_exact_warnings(ex, settings.exact.outlier_sigma))
        diagnostics.update(_exact_diagnostics(ex))
    level_info: dict[str, Any] = {"level_constraint": level_constraint}
    if level_constraint == "flat_reference":
        t1 = time.perf_counter()
        flat = _flat_level(run, settings, engine, mappings, stack, masks, x_mm, y_mm,
                           estimators, wavelength_mm(run.scene))
        seconds["flat_reference"] = time.perf_counter() - t1
        offsets = {}
        for est in estimators:
            bias = flat.bias_mm(est, np.isfinite(heights[est]))
            offsets[est] = bias if np.isfinite(bias) else None
            if np.isfinite(bias):
                heights[est] = heights[est] - bias
            else:
                warnings = (*warnings, f"level: the {est} estimator has no height of the "
                            "flat_reference interface where it has one of the measurement: "
                            "its level is the calibration's")
        level_info.update(level_flat_mm=flat.level_mm, level_offset_mm=offsets)
    outcomes: dict[str, EstimatorResult] = {}
    for est in estimators:
        ok = np.isfinite(heights[est])
        if true_mm is None:
            outcomes[est] = EstimatorResult(n_valid=int(ok.sum()))
            continue
        ok &= np.isfinite(true_mm)
        try:
            metrics = score(heights[est], true_mm, x_mm, y_mm, mask=ok, wave=wave)
            outcomes[est] = EstimatorResult(metrics=metrics, n_valid=int(ok.sum()))
        except ValueError as exc:  # one estimator failing must not discard the other
            outcomes[est] = EstimatorResult(status="failed", error=str(exc).splitlines()[0],
                                            n_valid=int(ok.sum()))
    result = ReconResult(
        method="stereo", scene=run.scene.name, run=str(run.path),
        settings=ResultSettings.from_json({**asdict(settings),
                  "window_px": list(window) if settings.engine == "piv" else None,
                  # the first window's side: result.json keeps one number
                  "initial_window_px": max(first) if settings.engine == "piv" else None,
                  "validation": asdict(validation), "calibration": model,
                  "piv_passes": {c: f.schedule() for c, f in zip(settings.cameras, fields,
                                                                 strict=True)
                                 if isinstance(f, PIVResult)} or None}),
        estimators=outcomes, has_truth=true_mm is not None,
        piv=piv_stats, piv_interior=piv_interior,
        calibration={c: CalibrationQuality(model, calib[c].residual_rms_px,
                                           calib[c].residual_max_px)
                     for c in settings.cameras},
        seconds={**seconds, "total": time.perf_counter() - t0 + t_cal},
        warnings=warnings,
        diagnostics=Diagnostics.from_json({
                     "disparity_rms_px": float(np.sqrt(np.nanmean(pv.residual_px**2))),
                     "mean_dz_mm": float(np.nanmean(pv.dz_mm)), **level_info, **diagnostics,
                     "camera_motion": {c: m.to_dict() for c, m in motions.items()},
                     "engine": engine_info, "grid_plane": "interface",
                     **frame_diagnostics(run)}),
    )
    with atomic_dir(out_dir or run.recon_dir("stereo")) as tmp:
        HeightMaps(
            x_mm=x_mm, y_mm=y_mm,
            elevation_mm={k: heights[k] for k in ("dz", "slope", "exact") if k in heights},
            true_mm=true_mm,
            fields={"dx_mm": pv.dx_mm, "dy_mm": pv.dy_mm, "dz_mm": pv.dz_mm,
                    "disparity_px": pv.residual_px, "slope_x": heights["slope_x"],
                    "slope_y": heights["slope_y"], "grid_plane": np.array("interface"),
                    **extra},
        ).write(tmp)
        for vf in vectors:
            vf.write(tmp)
        write_result(tmp, result)
        if figures:
            from fslab.reconstruct.figures import plot_piv_quality

            _contours(pv, tmp / "pseudo_vectors.png", f"Stereo-PIV-SS, {run.scene.name}")
        if figures and settings.engine == "piv":
            plot_piv_quality([(vf.camera, vf.x_px, vf.y_px, vf.fields["peak_ratio"],
                               vf.fields["replaced"], calib[vf.camera].residual_rms_px
                               if np.isfinite(calib[vf.camera].residual_rms_px) else None)
                              for vf in vectors], tmp / "quality.png",
                             title=f"Stereo-PIV-SS PIV quality, {run.scene.name}")
            _calibration_figure(calib, settings.cameras, run, tmp / "calibration.png")
        elif figures:
            from fslab.reconstruct.fcd import REASONS
            from fslab.reconstruct.figures import plot_engine_quality

            plot_engine_quality([(vf.camera, vf.x_px, vf.y_px,
                                  {k: a for k, a in vf.fields.items()
                                   if k != "exact_residual_mm"}, vf.valid)
                                 for vf in vectors], tmp / "quality.png",
                                categories={"reason": REASONS},
                                title=f"Stereo-PIV-SS {settings.engine} quality, "
                                      f"{run.scene.name}")
        if figures and ex is not None:
            from fslab.reconstruct.figures import plot_exact_diagnostics

            plot_exact_diagnostics(
                ex.sigma_mm, x_mm, y_mm,
                [(vf.camera, vf.x_px, vf.y_px,
                  np.linalg.norm(vf.fields["exact_residual_mm"], axis=-1),
                  ex.masked_map(k, vf.u_px.shape)) for k, vf in enumerate(vectors)],
                ex.solution.noise_mm, tmp / "exact_diagnostics.png",
                title=f"Exact estimator, {run.scene.name}")
        if figures and true_mm is not None:
            from fslab.reconstruct.figures import plot_height_and_error, plot_profiles

            for est in estimators:
                title = f"Stereo-PIV-SS ({est} estimator), {run.scene.name}"
                plot_profiles(heights[est], true_mm, x_mm, y_mm, tmp / f"profiles_{est}.png",
                              title=title)
                plot_height_and_error(heights[est], true_mm, x_mm, y_mm,
                                      tmp / f"height_error_{est}.png", title=title)
    return result
