"""One benchmark case: render a scene (or reuse its run), run methods, score, as tidy rows.

Shared by ``fslab bench`` (the thesis suite) and ``fslab sweep`` (parameter
studies): a case never raises; a failure becomes rows with ``status="failed"``
and the reason, so the other cases still run.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from fslab.rundir import BenchRow, ReconResult, RowScores, is_run
from fslab.rundir.benchrows import SCORE_COLUMNS
from fslab.validate import file_name

__all__ = ["METRIC_KEYS", "CaseSpec", "Method", "ensure_run", "run_case"]

Method = Literal["fsss", "stereo"]

#: Metric columns of each row (:class:`~fslab.rundir.RowScores`), in order.
METRIC_KEYS = SCORE_COLUMNS


@dataclass(frozen=True)
class CaseSpec:
    """A case: scene file, overrides and the methods to run.

    Parameters
    ----------
    name : str
        Unique case name (the run directory is ``<runs>/<name>``).
    scene : str
        Scene file name in ``scenes/`` (or a path).
    overrides : tuple of str
        ``SECTION.FIELD=VALUE`` scene overrides.
    methods : tuple of {"fsss", "stereo"}
    resolution_px : int, optional
        Sensor size (same field of view).
    fsss : dict
        Keyword arguments of :class:`fslab.reconstruct.fsss_run.FSSSRunSettings`.
    stereo : dict
        Keyword arguments of :class:`fslab.reconstruct.stereo_run.StereoRunSettings`.
    params : dict
        Extra columns copied into every row (e.g. the swept parameters).
    """

    name: str
    scene: str
    overrides: tuple[str, ...] = ()
    methods: tuple[Method, ...] = ("fsss", "stereo")
    resolution_px: int | None = None
    fsss: dict[str, Any] = field(default_factory=dict)
    stereo: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        file_name("CaseSpec.name", self.name)  # the run directory <runs>/<name>
        bad = [m for m in self.methods if m not in ("fsss", "stereo")]
        if bad or not self.methods:
            raise ValueError(f"CaseSpec.methods={self.methods!r}: allowed 'fsss', 'stereo'")

    def scene_path(self) -> Path:
        """The scene file (:func:`fslab.scenes.resolve_scene`)."""
        from fslab.scenes import resolve_scene

        return resolve_scene(self.scene)


def _render_plan(methods: Sequence[str], fsss: Mapping[str, Any] | None = None
                 ) -> tuple[list[str], list[str]]:
    cams: list[str] = []
    images: list[str] = []
    if "fsss" in methods:
        cams.append("vertical")
        if (fsss or {}).get("calibration") == "pinhole":  # calibrated from the target
            images += ["calib_z0", "calib_z1"]
        images += ["flat_reference", "measurement"]
    if "stereo" in methods:
        cams += ["left", "right"]
        images += ["calib_z0", "calib_z1", "reference", "measurement"]
    return cams, list(dict.fromkeys(images))


def ensure_run(spec: CaseSpec, runs: Path, *, reuse: bool, progress: bool,
               image_cache: bool = True) -> tuple[Path, float]:
    """Render ``spec`` into ``runs/<name>`` (the cameras and images its methods need).

    With ``reuse``, a finished run already there is kept. With ``image_cache``, the
    images go through the runs folder's image cache (``runs/.image-cache``,
    :mod:`fslab.render.image_cache`): an image another case rendered with the same
    recipe is taken from there. Returns the run directory and the seconds spent
    rendering (0 when reused).
    """
    from fslab.render.image_cache import CACHE_FOLDER, ImageCache
    from fslab.render.run import render_run
    from fslab.render.scene import load_scene

    out = runs / spec.name
    if reuse and is_run(out):
        return out, 0.0
    scene = load_scene(spec.scene_path(), overrides=spec.overrides,
                       resolution_px=spec.resolution_px)
    cams, images = _render_plan(spec.methods, spec.fsss)
    t0 = time.perf_counter()
    render_run(scene, out, cameras=cams, images=images, overwrite=True, progress=progress,
               previews=True, image_cache=ImageCache(runs / CACHE_FOLDER) if image_cache else None)
    return out, time.perf_counter() - t0


def _row(spec: CaseSpec, method: str, estimator: str, **extra: Any) -> BenchRow:
    return BenchRow(case=spec.name, scene=spec.scene, method=method, estimator=estimator,
                    params=dict(spec.params), **extra)


def _reconstruct(spec: CaseSpec, method: str, run_dir: Path, figures: bool) -> ReconResult:
    if method == "fsss":
        from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss

        return reconstruct_fsss(run_dir, FSSSRunSettings(**spec.fsss), progress=False,
                                figures=figures)
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    return reconstruct_stereo(run_dir, StereoRunSettings(**spec.stereo), progress=False,
                              figures=figures)


def run_case(
    spec: CaseSpec,
    runs_dir: str | Path,
    *,
    reuse: bool = True,
    progress: bool = False,
    figures: bool = True,
    image_cache: bool = True,
) -> list[BenchRow]:
    """Render (or reuse) and reconstruct one case; never raises.

    ``image_cache``: render through the runs folder's image cache (:func:`ensure_run`).

    Returns
    -------
    list of BenchRow
        One row per method and estimator (``fsss``/``-``, ``stereo``/``dz``,
        ``stereo``/``slope``) with its scores, ``status`` ("ok" or "failed"), ``error``
        (one line), ``render_s``, ``recon_s``, ``piv_rms_px`` and ``run_dir``.
    """
    runs = Path(runs_dir)
    runs.mkdir(parents=True, exist_ok=True)
    try:
        run_dir, render_s = ensure_run(spec, runs, reuse=reuse, progress=progress,
                                       image_cache=image_cache)
    except Exception as exc:  # reported; the suite goes on
        reason = f"render: {type(exc).__name__}: {exc}".splitlines()[0]
        return [_row(spec, m, "-", status="failed", error=reason) for m in spec.methods]
    rows: list[BenchRow] = []
    for method in spec.methods:
        t0 = time.perf_counter()
        try:
            result = _reconstruct(spec, method, run_dir, figures)
            seconds = time.perf_counter() - t0
            piv = result.piv_rms_px()
            for est_name, est in result.estimators.items():
                rows.append(_row(spec, method, "-" if method == "fsss" else est_name,
                                 status=est.status, error=est.error, render_s=render_s,
                                 recon_s=seconds, piv_rms_px=piv, run_dir=str(run_dir),
                                 scores=RowScores.from_metrics(est.metrics, est.n_valid)))
        except Exception as exc:  # reported; the suite goes on
            reason = f"{method}: {type(exc).__name__}: {exc}".splitlines()[0]
            rows.append(_row(spec, method, "-", status="failed", error=reason,
                             render_s=render_s, run_dir=str(run_dir),
                             traceback=traceback.format_exc(limit=3)))
    return rows
