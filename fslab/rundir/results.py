"""``recon/<method>/``: a reconstruction's result, as typed records with one reader and writer.

Every method writes the same shape, whatever it computed:

- ``result.json`` (:class:`ReconResult`): the settings, one entry per height
  estimator (FS-SS has one, ``"fsss"``; Stereo-PIV-SS ``"dz"`` and
  ``"slope"``) with its status and its errors against the exact surface,
  the PIV error against the exact displacement per camera, calibration
  residuals per camera, timings, warnings;
- ``height.npz`` (:class:`HeightMaps`): the object grid and one elevation map
  per estimator (``elevation_<estimator>_mm``), the true elevation when the
  run has truth, and method-specific fields;
- ``vectors_<camera>.npz`` (:class:`VectorField`): the PIV vectors of each
  camera and, with truth, the exact displacement at the same points;
- PNG figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fslab.rundir.jsonio import fields_dict, jsonable, numbers_record, read_json, write_json
from fslab.rundir.layout import FORMAT_VERSION, FORMAT_VERSION_STILL, RESULT
from fslab.rundir.records import Diagnostics, ResultSettings
from fslab.rundir.scores import Metrics
from fslab.rundir.truth import TruthError, read_npz, write_npz
from fslab.validate import file_name

__all__ = [
    "CalibrationQuality",
    "EstimatorResult",
    "HeightMaps",
    "PivStats",
    "ReconResult",
    "ResultError",
    "VectorField",
    "read_result",
    "write_result",
]

FloatArray = NDArray[np.float64]


class ResultError(ValueError):
    """A reconstruction result that cannot be read (one line naming the file)."""


@dataclass(frozen=True)
class PivStats:
    """PIV vectors against the exact displacement at the same points (px).

    ``n_vectors`` counts the vectors compared; the rest are NaN when it is 0.
    """

    n_vectors: int = 0
    rms_px: float = math.nan
    rms_u_px: float = math.nan
    rms_v_px: float = math.nan
    bias_u_px: float = math.nan
    bias_v_px: float = math.nan
    max_abs_px: float = math.nan

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PivStats:
        return numbers_record(cls, data)

    def to_dict(self) -> dict[str, Any]:
        return fields_dict(self)


@dataclass(frozen=True)
class CalibrationQuality:
    """How well a camera's mapping reproduces its target dots (px)."""

    model: str
    residual_rms_px: float
    residual_max_px: float

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CalibrationQuality:
        return cls(str(data["model"]), float(data["residual_rms_px"]),
                   float(data["residual_max_px"]))

    def to_dict(self) -> dict[str, Any]:
        return fields_dict(self)


@dataclass(frozen=True)
class EstimatorResult:
    """One height estimator's outcome.

    Parameters
    ----------
    status : {"ok", "failed"}
    metrics : Metrics or None
        Errors of the height against the exact surface (``rms_error_mm``,
        ``amplitude_error_rel_pct``, ... and its fits and sections); None when the run
        has no truth or the estimator failed (written ``{}``).
    error : str
        Why it failed (one line).
    n_valid : int
        Grid points with a height.
    """

    status: Literal["ok", "failed"] = "ok"
    metrics: Metrics | None = None
    error: str = ""
    n_valid: int = 0

    def value(self, name: str) -> float | None:
        """A scalar metric, ``None`` when absent, failed or not finite."""
        return None if self.metrics is None else self.metrics.value(name)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EstimatorResult:
        status = data.get("status", "ok")
        if status not in ("ok", "failed"):
            raise ResultError(f"estimator status={status!r}: must be 'ok' or 'failed'")
        metrics = data.get("metrics") or None
        return cls(status=status, metrics=None if metrics is None else Metrics.from_json(metrics),
                   error=str(data.get("error", "")), n_valid=int(data.get("n_valid", 0)))

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "error": self.error, "n_valid": self.n_valid,
                "metrics": {} if self.metrics is None else self.metrics.to_json()}


@dataclass(frozen=True)
class ReconResult:
    """A reconstruction's ``result.json``.

    Parameters
    ----------
    method : str
        ``"fsss"`` or ``"stereo"``.
    scene : str
        The run's scene name.
    run : str
        The run directory reconstructed.
    settings : ResultSettings
        The method's settings as used (defaults resolved).
    estimators : mapping of str to EstimatorResult
        One per height estimator, in the order computed.
    has_truth : bool
        Whether the run had truth (metrics and PIV errors are empty without).
    piv, piv_interior : mapping of str to PivStats
        Per camera: every vector, and the windows entirely inside the region.
    calibration : mapping of str to CalibrationQuality
        Per camera (methods that calibrate).
    seconds : mapping of str to float
        Time per phase (``"total"`` always).
    warnings : tuple of str
        One line each, also printed when the method ran.
    diagnostics : Diagnostics
        Method-specific numbers (FS-SS: geometry, correction iterations;
        stereo: disparity, mean dz).
    """

    method: str
    scene: str
    run: str
    settings: ResultSettings
    estimators: Mapping[str, EstimatorResult]
    has_truth: bool = True
    piv: Mapping[str, PivStats] = field(default_factory=dict)
    piv_interior: Mapping[str, PivStats] = field(default_factory=dict)
    calibration: Mapping[str, CalibrationQuality] = field(default_factory=dict)
    seconds: Mapping[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    diagnostics: Diagnostics = field(default_factory=Diagnostics)

    def piv_rms_px(self) -> float | None:
        """The worst camera's interior PIV RMS error, ``None`` without truth."""
        values = [p.rms_px for p in self.piv_interior.values() if p.n_vectors]
        return max(values) if values else None

    def to_dict(self) -> dict[str, Any]:
        return jsonable({
            "format_version": FORMAT_VERSION_STILL,
            "method": self.method, "scene": self.scene, "run": self.run,
            "settings": self.settings.to_json(),
            "has_truth": self.has_truth,
            "estimators": {k: e.to_dict() for k, e in self.estimators.items()},
            "piv": {k: p.to_dict() for k, p in self.piv.items()},
            "piv_interior": {k: p.to_dict() for k, p in self.piv_interior.items()},
            "calibration": {k: c.to_dict() for k, c in self.calibration.items()},
            "seconds": dict(self.seconds),
            "warnings": list(self.warnings),
            "diagnostics": self.diagnostics.to_json(),
        })

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReconResult:
        version = data.get("format_version")
        if not isinstance(version, int) or version > FORMAT_VERSION or version < 2:
            raise ResultError(f"format_version={version!r}: this fslab reads results of "
                              f"format 2..{FORMAT_VERSION}; reconstruct again")
        try:
            return cls(
                method=str(data["method"]), scene=str(data["scene"]), run=str(data["run"]),
                settings=ResultSettings.from_json(data.get("settings", {})),
                estimators={file_name("estimators", k): EstimatorResult.from_dict(e)
                            for k, e in data["estimators"].items()},
                has_truth=bool(data.get("has_truth", True)),
                piv={k: PivStats.from_dict(p) for k, p in data.get("piv", {}).items()},
                piv_interior={k: PivStats.from_dict(p)
                              for k, p in data.get("piv_interior", {}).items()},
                calibration={k: CalibrationQuality.from_dict(c)
                             for k, c in data.get("calibration", {}).items()},
                seconds={k: float(v) for k, v in data.get("seconds", {}).items()},
                warnings=tuple(str(w) for w in data.get("warnings", ())),
                diagnostics=Diagnostics.from_json(data.get("diagnostics", {})),
            )
        except (KeyError, TypeError, AttributeError) as exc:
            raise ResultError(f"missing or malformed {exc}") from None
        except ValueError as exc:  # a record's one line
            raise ResultError(str(exc)) from None


def write_result(folder: Path, result: ReconResult) -> Path:
    """Write ``folder/result.json``."""
    return write_json(folder / RESULT, result.to_dict())


def read_result(folder: Path) -> ReconResult:
    """Read ``folder/result.json``.

    Raises
    ------
    ResultError
        One line naming the file: missing, not JSON, or of another format.
    """
    path = folder / RESULT
    try:
        data = read_json(path, "reconstruction result")
        return ReconResult.from_dict(data)
    except ResultError as exc:
        raise ResultError(f"{path}: {exc}") from None
    except ValueError as exc:
        raise ResultError(str(exc)) from None


def elevation_arrays(elevation_mm: Mapping[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
    """Elevation maps under their file keys, ``elevation_<estimator>_mm``."""
    return {f"elevation_{k}_mm": v for k, v in elevation_mm.items()}


def pop_elevations(arrays: dict[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
    """Take the ``elevation_<estimator>_mm`` arrays out of ``arrays``, by estimator.

    Raises
    ------
    ResultError
        An estimator key that is not a plain name (it names figure and export files).
    """
    keys = [k for k in arrays if k.startswith("elevation_") and k.endswith("_mm")]
    try:
        return {file_name("estimators", k[len("elevation_"):-len("_mm")]): arrays.pop(k)
                for k in keys}
    except ValueError as exc:
        raise ResultError(str(exc)) from None


@dataclass(frozen=True, eq=False)
class HeightMaps:
    """``height.npz``: elevation maps on the object grid, ``[i, j]`` at ``(x_mm[j], y_mm[i])``.

    Parameters
    ----------
    x_mm, y_mm : ndarray (nx,), (ny,)
    elevation_mm : mapping of str to ndarray (ny, nx)
        Interface elevation above the pattern plane per estimator (NaN: none).
    true_mm : ndarray (ny, nx) or None
        The exact elevation at the same points (runs with truth).
    fields : mapping of str to ndarray
        Method-specific maps (``mask``; stereo ``dx_mm``, ``dy_mm``, ``dz_mm``, ...).
    """

    x_mm: FloatArray
    y_mm: FloatArray
    elevation_mm: Mapping[str, FloatArray]
    true_mm: FloatArray | None = None
    fields: Mapping[str, NDArray[Any]] = field(default_factory=dict)

    FILE = "height.npz"

    def write(self, folder: Path) -> Path:
        arrays: dict[str, NDArray[Any]] = {"x_mm": self.x_mm, "y_mm": self.y_mm}
        arrays.update(elevation_arrays(self.elevation_mm))
        if self.true_mm is not None:
            arrays["true_mm"] = self.true_mm
        clash = set(self.fields) & set(arrays)
        if clash:
            raise ValueError(f"height.npz: field {sorted(clash)[0]!r} is a reserved name")
        arrays.update(self.fields)
        write_npz(folder / self.FILE, arrays)
        return folder / self.FILE

    @classmethod
    def read(cls, folder: Path) -> HeightMaps:
        try:
            a = read_npz(folder / cls.FILE, required=("x_mm", "y_mm"))
        except TruthError as exc:
            raise ResultError(str(exc)) from None
        elevation = pop_elevations(a)
        return cls(x_mm=a.pop("x_mm"), y_mm=a.pop("y_mm"), elevation_mm=elevation,
                   true_mm=a.pop("true_mm", None), fields=a)


@dataclass(frozen=True, eq=False)
class VectorField:
    """``vectors_<camera>.npz``: one camera's PIV vectors on their grid (px).

    ``u_px[i, j]``, ``v_px[i, j]`` at ``(x_px[j], y_px[i])`` (pixel centres at
    integers, v along rows); ``u_true_px``, ``v_true_px`` the exact displacement
    at the same points in the same convention (midpoint), when the run has truth.
    ``masked[i, j]``: the vector's position lies on a pixel the reconstruction masked
    out (the camera's mask, the truth's region of interest, the still region), whether
    or not its window still gave a value; None in files written before it was recorded.
    ``fields["replaced"]`` (PIV) marks the outliers whose value was replaced.
    """

    camera: str
    x_px: FloatArray
    y_px: FloatArray
    u_px: FloatArray
    v_px: FloatArray
    valid: NDArray[np.bool_]
    u_true_px: FloatArray | None = None
    v_true_px: FloatArray | None = None
    fields: Mapping[str, NDArray[Any]] = field(default_factory=dict)
    masked: NDArray[np.bool_] | None = None

    @staticmethod
    def file(camera: str) -> str:
        return f"vectors_{camera}.npz"

    def write(self, folder: Path) -> Path:
        arrays: dict[str, NDArray[Any]] = {"x_px": self.x_px, "y_px": self.y_px,
                                           "u_px": self.u_px, "v_px": self.v_px,
                                           "valid": self.valid}
        if self.u_true_px is not None and self.v_true_px is not None:
            arrays.update(u_true_px=self.u_true_px, v_true_px=self.v_true_px)
        if self.masked is not None:
            arrays["masked"] = self.masked
        arrays.update(self.fields)
        path = folder / self.file(self.camera)
        write_npz(path, arrays)
        return path

    @classmethod
    def read(cls, folder: Path, camera: str) -> VectorField:
        try:
            a = read_npz(folder / cls.file(camera),
                         required=("x_px", "y_px", "u_px", "v_px", "valid"))
        except TruthError as exc:
            raise ResultError(str(exc)) from None
        return cls(camera=camera, x_px=a.pop("x_px"), y_px=a.pop("y_px"), u_px=a.pop("u_px"),
                   v_px=a.pop("v_px"), valid=a.pop("valid"), u_true_px=a.pop("u_true_px", None),
                   v_true_px=a.pop("v_true_px", None), masked=a.pop("masked", None),
                   fields=a)
