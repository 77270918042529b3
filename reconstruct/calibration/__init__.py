r"""Camera calibration from dot-target or checkerboard images: mapping functions object → image.

Pure numpy/scipy/OpenCV (never Mitsuba or :mod:`fslab.render`): it calibrates real
cameras the same way as rendered ones. The thesis (sec. 3.1.2) calibrates each
Stereo-PIV camera from images of a dot target at z = 0 and at z = Δz (a
1.87 mm shift plate); here the grid is indexed automatically from the
target's marker dots (:mod:`~fslab.reconstruct.calibration.indexing`), no clicking.

Modules
-------
* :mod:`~fslab.reconstruct.calibration.detection`: dots and their sub-pixel
  centres in a target image;
* :mod:`~fslab.reconstruct.calibration.indexing`: the target geometry and the
  marker-based automatic indexing of the dots on its lattice;
* :mod:`~fslab.reconstruct.calibration.checkerboard`: checkerboard targets,
  their inner corners found (OpenCV), refined to sub-pixel and indexed on the
  board's lattice (origin corner and +x given, +y from right-handedness);
* :mod:`~fslab.reconstruct.calibration.soloff`: the Soloff polynomial mapping;
* :mod:`~fslab.reconstruct.calibration.pinhole`: the pinhole mapping (DLT and
  OpenCV, optional lens distortion) and the exact camera of a run;
* :mod:`~fslab.reconstruct.calibration.mapping`: the mapping protocol, reading
  a mapping back, and inverting one on a plane;
* :mod:`~fslab.reconstruct.calibration.calibrate`: calibrating a camera or a
  run, and the results.

Conventions
-----------
* Object ``(x, y, z)`` in mm, z up, the target's origin dot at (0, 0, 0), +x
  toward its +x marker dot (a checkerboard: its origin corner, +x along the
  lattice direction nearest the given image direction), second plane at
  ``z = shift_mm``.
* Image ``(u, v)`` in px = (column, row), the centre of the top-left pixel at
  (0, 0) (as :class:`fslab.camera.PinholeCamera` and OpenCV).
* Every mapping has ``project(xyz_mm) -> uv_px`` ((N, 3) → (N, 2)) and
  ``jacobian(xyz_mm)`` ((N, 3) → (N, 2, 3), ``J[n, a, b] = ∂uv_a / ∂xyz_b``
  in px/mm): the gradient ∇F of the thesis's stereo system (fig. 3.3).

Using a mapping on the object grid (stereo solve)
-------------------------------------------------
>>> xyz = np.column_stack([xg.ravel(), yg.ravel(), np.zeros(xg.size)])  # doctest: +SKIP
>>> uv = mapping.project(xyz)       # (N, 2): where to sample the PIV field   # doctest: +SKIP
>>> grad = mapping.jacobian(xyz)    # (N, 2, 3) px/mm: d(u, v)/d(x, y, z)    # doctest: +SKIP
"""

from fslab.reconstruct.calibration._common import CalibrationError
from fslab.reconstruct.calibration.calibrate import (
    CalibrationModel,
    CalibrationOptions,
    CalibrationResult,
    MappingModel,
    PlaneFit,
    calibrate_camera,
    calibrate_planes,
    calibrate_run,
    calibrate_target_images,
    local_scale_mm_per_px,
)
from fslab.reconstruct.calibration.checkerboard import (
    CheckerboardOrigin,
    CheckerboardSpec,
    find_checkerboard,
)
from fslab.reconstruct.calibration.detection import DotDetection, Dots, ThresholdMethod, detect_dots
from fslab.reconstruct.calibration.indexing import GridMatch, TargetSpec, index_grid
from fslab.reconstruct.calibration.mapping import Mapping, image_to_object, mapping_from_dict
from fslab.reconstruct.calibration.pinhole import ExactMapping, PinholeMapping, dlt_camera
from fslab.reconstruct.calibration.soloff import SoloffMapping, soloff_terms

#: :class:`Mapping` under the name :mod:`fslab.reconstruct` exports it by.
CameraMapping = Mapping

__all__ = [
    "CalibrationError",
    "CalibrationModel",
    "CalibrationOptions",
    "CalibrationResult",
    "CameraMapping",
    "CheckerboardOrigin",
    "CheckerboardSpec",
    "DotDetection",
    "Dots",
    "ExactMapping",
    "GridMatch",
    "Mapping",
    "MappingModel",
    "PinholeMapping",
    "PlaneFit",
    "SoloffMapping",
    "TargetSpec",
    "ThresholdMethod",
    "calibrate_camera",
    "calibrate_planes",
    "calibrate_run",
    "calibrate_target_images",
    "detect_dots",
    "dlt_camera",
    "find_checkerboard",
    "image_to_object",
    "index_grid",
    "local_scale_mm_per_px",
    "mapping_from_dict",
    "soloff_terms",
]
