"""fslab.reconstruct: the displacement engines (PIV, fast checkerboard demodulation, optical
flow), FS-SS, Stereo-PIV-SS and scoring against the exact surface.

Never imports Mitsuba: everything works from images and a run manifest, so it
serves real camera images as well as rendered ones.
"""

from fslab.reconstruct.calibration import (
    CalibrationError,
    CalibrationOptions,
    CalibrationResult,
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
from fslab.reconstruct.calibration import Mapping as CameraMapping
from fslab.reconstruct.correspondence import correspondence, displacement_at
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.fcd import FCDResult, FCDSettings, fcd, find_carriers
from fslab.reconstruct.flow import FlowResult, FlowSettings, flow
from fslab.reconstruct.fsss import (
    FSSSGeometry,
    FSSSResult,
    Layer,
    equivalent_height_mm,
    fsss_height,
    gradient_from_displacement,
)
from fslab.reconstruct.fsss_run import FSSSRunSettings, fsss_from_images, reconstruct_fsss
from fslab.reconstruct.integration import integrate_gradient
from fslab.reconstruct.metrics import Metrics, fit_circular_wave, fit_sinusoid, score, sections
from fslab.reconstruct.piv import PIVQualityError, PIVResult, PIVSettings, piv, piv_grid
from fslab.reconstruct.stereo import PseudoVectors, StereoStack, pseudo_vectors, stereo_heights
from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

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
