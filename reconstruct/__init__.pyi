"""The public names of :mod:`fslab.reconstruct`, read by type checkers and, through
``lazy_loader.attach_stub``, by ``__init__.py``, which imports each on first use."""

from .calibration import (
    CalibrationError,
    CalibrationOptions,
    CalibrationResult,
    CameraMapping,
    DotDetection,
    ExactMapping,
    PinholeMapping,
    SoloffMapping,
    TargetSpec,
    calibrate_camera,
    calibrate_planes,
    calibrate_run,
    detect_dots,
    image_to_object,
    index_grid,
    mapping_from_dict,
)
from .correspondence import correspondence, displacement_at
from .displacements import DisplacementField
from .fcd import FCDResult, FCDSettings, fcd, find_carriers
from .flow import FlowResult, FlowSettings, flow
from .fsss import (
    FSSSGeometry,
    FSSSResult,
    Layer,
    equivalent_height_mm,
    fsss_height,
    gradient_from_displacement,
)
from .fsss_run import FSSSRunSettings, fsss_from_images, reconstruct_fsss
from .integration import integrate_gradient
from .metrics import Metrics, fit_circular_wave, fit_sinusoid, score, sections
from .piv import PIVQualityError, PIVResult, PIVSettings, piv, piv_grid
from .stereo import PseudoVectors, StereoStack, pseudo_vectors, stereo_heights
from .stereo_run import StereoRunSettings, reconstruct_stereo

__all__ = [
    "CalibrationError",
    "CalibrationOptions",
    "CalibrationResult",
    "CameraMapping",
    "DisplacementField",
    "DotDetection",
    "ExactMapping",
    "FCDResult",
    "FCDSettings",
    "FSSSGeometry",
    "FSSSResult",
    "FSSSRunSettings",
    "FlowResult",
    "FlowSettings",
    "Layer",
    "Metrics",
    "PIVQualityError",
    "PIVResult",
    "PIVSettings",
    "PinholeMapping",
    "PseudoVectors",
    "SoloffMapping",
    "StereoRunSettings",
    "StereoStack",
    "TargetSpec",
    "calibrate_camera",
    "calibrate_planes",
    "calibrate_run",
    "correspondence",
    "detect_dots",
    "displacement_at",
    "equivalent_height_mm",
    "fcd",
    "find_carriers",
    "fit_circular_wave",
    "fit_sinusoid",
    "flow",
    "fsss_from_images",
    "fsss_height",
    "gradient_from_displacement",
    "image_to_object",
    "index_grid",
    "integrate_gradient",
    "mapping_from_dict",
    "piv",
    "piv_grid",
    "pseudo_vectors",
    "reconstruct_fsss",
    "reconstruct_stereo",
    "score",
    "sections",
    "stereo_heights",
]
