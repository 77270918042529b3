"""The run directory: the contract between rendering, reconstruction and benchmarks.

Layout (``docs/run-directory.md`` describes every file, array, unit and
convention, so a run can also be written by hand from a lab's own images)::

    RUN/
      manifest.json              what the run is (Manifest): scene as resolved,
                                 cameras, scaling, versions, mesh check, timings
      images/<camera>/<name>.exr float32 image; <name>.tif 16-bit
                                 names: calib_z0 calib_z1 (calib_z<k>: target plane k)
                                 reference flat_reference measurement
                                 (a time series: measurement_0000, measurement_0001, ...)
      masks/<camera>.png         the user's mask (a lab's run; non-zero: pixels to use)
      truth/height.npz           exact elevation on the object grid (HeightTruth)
      truth/<camera>.npz         per pixel: where the central ray lands (CameraTruth)
                                 (a time series: truth/<camera>_0007.npz and
                                 truth/height_0007.npz per frame)
      previews/*.png             8-bit previews
      recon/<method>/            result.json (ReconResult), height.npz (HeightMaps),
                                 vectors_<camera>.npz (VectorField), figures
                                 (a time series: frames/<k>/ each as above, series.json
                                 (SeriesResult), errors.csv, series.npz (HeightSeries))

This package owns every file of it: each record has one reader and one
writer here, and nothing else opens these files by path. Runs and
reconstructions are written atomically (:mod:`fslab.rundir.atomic`). It never
imports Mitsuba, so it serves real camera images as well.
"""

from __future__ import annotations

from fslab.rundir.atomic import (
    atomic_dir,
    atomic_file,
    check_target,
    clean_stale,
    make_parent,
    replace_dir,
)
from fslab.rundir.benchrows import BenchRow, CaseCost, CaseStats, RenderStats, RowScores
from fslab.rundir.imageio import (
    StoredImage,
    image_pages,
    read_exr,
    read_image,
    read_mask,
    read_stored_image,
    read_stored_pages,
    read_tiff,
    write_exr,
    write_tiff,
)
from fslab.rundir.lab import LabRecord
from fslab.rundir.layout import (
    FORMAT_VERSION,
    IMAGE_NAMES,
    MANIFEST,
    MEASUREMENT,
    calib_image,
    frame_image,
)
from fslab.rundir.manifest import (
    InterfaceRecord,
    Manifest,
    ManifestError,
    MeshCheck,
    PatternRecord,
    ScaledSetting,
    SceneRecord,
)
from fslab.rundir.records import Diagnostics, PivPass, PivPasses, ResultSettings
from fslab.rundir.results import (
    CalibrationQuality,
    EstimatorResult,
    HeightMaps,
    PivStats,
    ReconResult,
    ResultError,
    VectorField,
    read_result,
    write_result,
)
from fslab.rundir.run import Run, RunWriter, is_run, load_run
from fslab.rundir.scores import CircularWaveFit, Metrics, PlaneWaveFit, ProfileMetrics, SinusoidFit
from fslab.rundir.series import (
    FrameRow,
    HeightSeries,
    SeriesResult,
    frame_dir,
    frame_rows,
    read_series,
)
from fslab.rundir.timings import ImageTiming, RunTimings, StepTiming
from fslab.rundir.truth import CameraTruth, HeightTruth, TruthError

__all__ = [
    "FORMAT_VERSION",
    "IMAGE_NAMES",
    "MANIFEST",
    "MEASUREMENT",
    "BenchRow",
    "CalibrationQuality",
    "CameraTruth",
    "CaseCost",
    "CaseStats",
    "CircularWaveFit",
    "Diagnostics",
    "EstimatorResult",
    "FrameRow",
    "HeightMaps",
    "HeightSeries",
    "HeightTruth",
    "ImageTiming",
    "InterfaceRecord",
    "LabRecord",
    "Manifest",
    "ManifestError",
    "MeshCheck",
    "Metrics",
    "PatternRecord",
    "PivPass",
    "PivPasses",
    "PivStats",
    "PlaneWaveFit",
    "ProfileMetrics",
    "ReconResult",
    "RenderStats",
    "ResultError",
    "ResultSettings",
    "RowScores",
    "Run",
    "RunTimings",
    "RunWriter",
    "ScaledSetting",
    "SceneRecord",
    "SeriesResult",
    "SinusoidFit",
    "StepTiming",
    "StoredImage",
    "TruthError",
    "VectorField",
    "atomic_dir",
    "atomic_file",
    "calib_image",
    "check_target",
    "clean_stale",
    "frame_dir",
    "frame_image",
    "frame_rows",
    "image_pages",
    "is_run",
    "load_run",
    "make_parent",
    "read_exr",
    "read_image",
    "read_mask",
    "read_result",
    "read_series",
    "read_stored_image",
    "read_stored_pages",
    "read_tiff",
    "replace_dir",
    "write_exr",
    "write_result",
    "write_tiff",
]
