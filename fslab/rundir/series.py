"""A time series' reconstruction in ``recon/<method>/``: every frame's heights with a time axis.

Besides one complete reconstruction per frame in ``frames/<k>/`` (``result.json``,
``height.npz``, ``vectors_<camera>.npz``), a time series' reconstruction holds

- ``series.json`` (:class:`SeriesResult`): the settings and one row per frame and
  height estimator (:class:`FrameRow`): its instant and, with truth, its errors;
- ``errors.csv``: the same rows as a table (one header line, comma separated);
- ``series.npz`` (:class:`HeightSeries`): the heights of every frame on the one
  grid, ``[t, i, j]`` at ``(time_s[t], y_mm[i], x_mm[j])``, and the exact ones.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.rundir.jsonio import jsonable, read_json, write_json
from fslab.rundir.layout import FORMAT_VERSION
from fslab.rundir.records import ResultSettings
from fslab.rundir.results import ReconResult, ResultError, elevation_arrays, pop_elevations
from fslab.rundir.truth import TruthError, read_npz, write_npz

__all__ = ["FrameRow", "HeightSeries", "SeriesResult", "frame_dir", "frame_rows",
           "read_series"]

FloatArray = NDArray[np.float64]

SERIES = "series.json"
ERRORS = "errors.csv"


def frame_dir(folder: Path, frame: int) -> Path:
    """``frames/<frame>/`` (``frames/0007``): one frame's complete reconstruction."""
    return folder / "frames" / f"{frame:04d}"


@dataclass(frozen=True)
class FrameRow:
    """One frame's outcome for one height estimator (errors NaN without truth).

    Parameters
    ----------
    frame : int
        The frame's index in the run (``frames/0007/``, ``measurement_0007``).
    time_s : float
        Its instant, ``start_s + number / frame_rate_hz``.
    estimator : str
    status : {"ok", "failed"}
    n_valid : int
        Grid points with a height.
    rms_error_mm, max_abs_error_mm : float
        Against the exact surface of the frame.
    mean_height_error_rel_pct, amplitude_error_rel_pct, wavelength_error_rel_pct : float
        Of the wave fit (NaN where the interface is not a wave).
    piv_rms_px : float
        The worst camera's interior PIV error against the exact displacement.
    number : int or None
        The frame's number (a lab's: from its file's name; else its index). None: a
        result written before frames had numbers.
    """

    frame: int
    time_s: float
    estimator: str
    status: str = "ok"
    n_valid: int = 0
    rms_error_mm: float = math.nan
    max_abs_error_mm: float = math.nan
    mean_height_error_rel_pct: float = math.nan
    amplitude_error_rel_pct: float = math.nan
    wavelength_error_rel_pct: float = math.nan
    piv_rms_px: float = math.nan
    number: int | None = None

    @classmethod
    def columns(cls) -> tuple[str, ...]:
        """The column names of ``errors.csv``, in order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> FrameRow:
        values: dict[str, Any] = {
            f.name: (None if f.name == "number" else math.nan) if data[f.name] is None
            else data[f.name] for f in fields(cls) if f.name in data}
        try:
            return cls(**values)
        except TypeError as exc:
            raise ResultError(f"frame row: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def frame_rows(frame: int, time_s: float, result: ReconResult, *,
               number: int | None = None) -> list[FrameRow]:
    """The rows of one frame's reconstruction, one per height estimator.

    ``number``: the frame's number (default its index ``frame``).
    """
    piv = result.piv_rms_px()
    rows = []
    for name, est in result.estimators.items():
        def metric(key: str, est: Any = est) -> float:
            value = est.value(key)
            return math.nan if value is None else value

        rows.append(FrameRow(
            frame=frame, time_s=time_s, estimator=name, status=est.status,
            n_valid=est.n_valid, rms_error_mm=metric("rms_error_mm"),
            max_abs_error_mm=metric("max_abs_error_mm"),
            mean_height_error_rel_pct=metric("mean_height_error_rel_pct"),
            amplitude_error_rel_pct=metric("amplitude_error_rel_pct"),
            wavelength_error_rel_pct=metric("wavelength_error_rel_pct"),
            piv_rms_px=math.nan if piv is None else piv,
            number=frame if number is None else number))
    return rows


@dataclass(frozen=True)
class SeriesResult:
    """A time series' ``series.json``.

    Parameters
    ----------
    method, scene, run : str
        As :class:`~fslab.rundir.ReconResult`.
    settings : ResultSettings
        The method's settings as used (its first frame's).
    frame_rate_hz : float
    rows : tuple of FrameRow
        Per frame and estimator, in frame order.
    has_truth : bool
    seconds : mapping of str to float
        ``"calibration"``, ``"frames"`` (wall time of all frames), ``"total"``.
    jobs : int
        Frames reconstructed at once.
    warnings : tuple of str
        The frames' warnings, each once.
    """

    method: str
    scene: str
    run: str
    settings: ResultSettings
    frame_rate_hz: float
    rows: tuple[FrameRow, ...]
    has_truth: bool = True
    seconds: Mapping[str, float] = field(default_factory=dict)
    jobs: int = 1
    warnings: tuple[str, ...] = ()

    @property
    def frames(self) -> tuple[int, ...]:
        """The frames reconstructed, in order."""
        return tuple(dict.fromkeys(r.frame for r in self.rows))

    @property
    def estimators(self) -> tuple[str, ...]:
        """The height estimators, in order."""
        return tuple(dict.fromkeys(r.estimator for r in self.rows))

    def to_dict(self) -> dict[str, Any]:
        return jsonable({
            "format_version": FORMAT_VERSION, "method": self.method, "scene": self.scene,
            "run": self.run, "settings": self.settings.to_json(),
            "frame_rate_hz": self.frame_rate_hz, "has_truth": self.has_truth,
            "seconds": dict(self.seconds), "jobs": self.jobs,
            "warnings": list(self.warnings), "rows": [r.to_dict() for r in self.rows],
        })

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SeriesResult:
        try:
            return cls(
                method=str(data["method"]), scene=str(data["scene"]), run=str(data["run"]),
                settings=ResultSettings.from_json(data.get("settings", {})),
                frame_rate_hz=float(data["frame_rate_hz"]),
                rows=tuple(FrameRow.from_dict(r) for r in data["rows"]),
                has_truth=bool(data.get("has_truth", True)),
                seconds={k: float(v) for k, v in data.get("seconds", {}).items()},
                jobs=int(data.get("jobs", 1)),
                warnings=tuple(str(w) for w in data.get("warnings", ())))
        except (KeyError, TypeError, ValueError) as exc:
            raise ResultError(f"missing or malformed {exc}") from None

    def write(self, folder: Path) -> None:
        """Write ``series.json`` and ``errors.csv``."""
        write_json(folder / SERIES, self.to_dict())
        with open(folder / ERRORS, "w", newline="", encoding="utf-8") as f:
            out = csv.writer(f)
            out.writerow(FrameRow.columns())
            for r in self.rows:
                out.writerow([_cell(getattr(r, c)) for c in FrameRow.columns()])


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else f"{value:.6g}"
    return str(value)


def read_series(folder: Path) -> SeriesResult:
    """Read ``folder/series.json``.

    Raises
    ------
    ResultError
        One line naming the file: missing, not JSON, or malformed.
    """
    path = folder / SERIES
    try:
        return SeriesResult.from_dict(read_json(path, "time-series result"))
    except ResultError as exc:
        raise ResultError(f"{path}: {exc}") from None
    except ValueError as exc:
        raise ResultError(str(exc)) from None


@dataclass(frozen=True, eq=False)
class HeightSeries:
    """``series.npz``: every frame's heights on one grid, ``[t, i, j]`` at (t, y_mm[i], x_mm[j]).

    Parameters
    ----------
    frame : ndarray of int (T,)
    time_s : ndarray (T,)
    x_mm, y_mm : ndarray (nx,), (ny,)
    elevation_mm : mapping of str to ndarray (T, ny, nx)
        Per estimator (NaN: no height).
    true_mm : ndarray (T, ny, nx) or None
        The exact elevation of each frame (runs with truth).
    """

    frame: NDArray[np.int64]
    time_s: FloatArray
    x_mm: FloatArray
    y_mm: FloatArray
    elevation_mm: Mapping[str, FloatArray]
    true_mm: FloatArray | None = None

    FILE = "series.npz"

    @classmethod
    def stack(cls, frames: Sequence[int], times_s: Sequence[float],
              maps: Sequence[Any]) -> HeightSeries:
        """Stack frames' :class:`~fslab.rundir.HeightMaps` (all on the same grid).

        Raises
        ------
        ValueError
            If the frames' grids differ.
        """
        first = maps[0]
        for k, m in zip(frames, maps, strict=True):
            if m.x_mm.shape != first.x_mm.shape or m.y_mm.shape != first.y_mm.shape or not (
                    np.allclose(m.x_mm, first.x_mm) and np.allclose(m.y_mm, first.y_mm)):
                raise ValueError(f"frame {k}: its height grid differs from frame {frames[0]}'s")
        names = list(first.elevation_mm)
        truth = (None if any(m.true_mm is None for m in maps)
                 else np.stack([m.true_mm for m in maps]))
        return cls(frame=np.asarray(frames, dtype=np.int64),
                   time_s=np.asarray(times_s, dtype=np.float64), x_mm=first.x_mm,
                   y_mm=first.y_mm,
                   elevation_mm={n: np.stack([m.elevation_mm[n] for m in maps]) for n in names},
                   true_mm=truth)

    def write(self, folder: Path) -> Path:
        arrays: dict[str, NDArray[Any]] = {"frame": self.frame, "time_s": self.time_s,
                                           "x_mm": self.x_mm, "y_mm": self.y_mm}
        arrays.update(elevation_arrays(self.elevation_mm))
        if self.true_mm is not None:
            arrays["true_mm"] = self.true_mm
        write_npz(folder / self.FILE, arrays)
        return folder / self.FILE

    @classmethod
    def read(cls, folder: Path) -> HeightSeries:
        try:
            a = read_npz(folder / cls.FILE, required=("frame", "time_s", "x_mm", "y_mm"))
        except TruthError as exc:
            raise ResultError(str(exc)) from None
        return cls(frame=a["frame"], time_s=a["time_s"], x_mm=a["x_mm"], y_mm=a["y_mm"],
                   elevation_mm=pop_elevations(a), true_mm=a.get("true_mm"))
