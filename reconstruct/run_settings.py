"""What FS-SS and Stereo-PIV-SS settings share: one definition, validated once.

:class:`RunSettingsBase` holds the fields both methods read (the PIV window,
overlap and passes, the region of interest, the displacement, the calibration,
the validation, the masks, the index error and the engine), each taking its
default and bounds from its :class:`fslab.spec.Setting` (the PIV ones from
:mod:`fslab.pivsettings`, the others from :mod:`fslab.runsettings`), which the command
line reads too.
:func:`resolve_calibration` turns ``calibration = "auto"`` into the model a method
uses on a run, in one place for both.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

from fslab import pivsettings as ps
from fslab import validate as v
from fslab.pivsettings import PIVValidation
from fslab.reconstruct.advice import default_window
from fslab.reconstruct.displacements import Engine
from fslab.reconstruct.fcd import FCDSettings
from fslab.reconstruct.flow import FlowSettings
from fslab.reconstruct.runinputs import piv_validation, window_choice
from fslab.rundir import Run, calib_image
from fslab.runsettings import CALIBRATION, INDEX_ERROR, SHARED
from fslab.spec import Setting

__all__ = [
    "CalibrationKind",
    "RunSettingsBase",
    "resolve_calibration",
]

#: The model a method's camera mapping comes from, once ``"auto"`` is resolved:
#: ``nominal`` is the setup's camera of a lab's run without target images (FS-SS only).
CalibrationKind = Literal["exact", "pinhole", "soloff", "nominal"]


@dataclass(frozen=True)
class RunSettingsBase:
    """The settings FS-SS and Stereo-PIV-SS share (frozen, validated when built).

    Parameters
    ----------
    window_px : (int, int) or None
        Final PIV window (height, width) in px, each side >= 4
        (:data:`fslab.pivsettings.WINDOW`). ``None``: the method's thesis window
        (:data:`fslab.pivsettings.THESIS_WINDOW_PX`) at the thesis camera, kept at the same
        footprint on the pattern at the run's pixel size and short against a wave's
        wavelength (:func:`fslab.reconstruct.advice.default_window`).
    overlap : float
        Window overlap, 0 <= overlap < 1 (0.5 = 50 %).
    n_passes : int
        Coarse-to-fine PIV passes, 1..8.
    calibration : str
        The cameras' mapping (:data:`CALIBRATION`); ``"auto"`` is resolved on the run by
        :func:`resolve_calibration`. Each method allows its own (:attr:`CALIBRATIONS`).
    roi : {"truth", "none"}
        Region of interest: ``"truth"`` masks pixels whose ray does not cross the
        interface's top face (outside the slab, walls, caustics), as an experimenter
        masks the region outside the liquid; ``"none"`` correlates the whole image.
    displacement : {"piv", "truth"}
        What the heights are computed from: the engine's field, or (a run with truth
        only) the exact displacement at the same vectors, where the engine's are valid,
        which separates the method's own error from the engine's.
    validation : PIVValidation or None
        PIV windows and validation (median test, peak ratio, replacement); None: the
        run's setup's, else the defaults. A mapping (a sweep spec, a case table) is read
        as one. Its ``windows_px`` and ``window_px`` exclude each other.
    mask_files : mapping of str to str
        A mask image per camera, replacing the run's, in the sense ``mask_sense`` says.
    mask_sense : {"keep", "exclude"}
        What the non-zero pixels of the ``mask_files`` are: the pixels to use (``keep``,
        the run's ``masks/<camera>.png``'s sense) or those left out (``exclude``,
        OpenPIV's and PIVlab's).
    index_error : float
        The liquid's refractive index the method assumes is the run's plus this (an
        imperfection of the reconstruction; 0: the true one).
    engine : {"piv", "fcd", "flow"}
        The displacement engine (docs/engines.md).
    fcd : FCDSettings
        FCD's settings, with ``engine = "fcd"`` (a mapping is read as them).
    flow : FlowSettings
        The optical flow's settings, with ``engine = "flow"`` (a mapping is read as them).
    still_mask_files : mapping of str to str
        A still-region image per camera (non-zero: pixels not under the interface),
        replacing the run's own (``masks/still/<camera>.png``): the uniform shift the
        engine finds there is the camera's or backdrop's motion, subtracted from its field
        (:mod:`fslab.reconstruct.motion`).
    """

    #: The section that names the fields in messages (``fsss.overlap``).
    SECTION: ClassVar[str] = "run"
    #: The calibrations the method allows.
    CALIBRATIONS: ClassVar[tuple[str, ...]] = CALIBRATION.choices
    #: Whether ``"auto"`` takes a rendered run's exact camera (FS-SS: its geometry needs
    #: the camera's distance, which a rendered run knows exactly).
    AUTO_EXACT: ClassVar[bool] = False
    #: Whether ``"auto"`` falls back to the setup's nominal camera without target images.
    AUTO_NOMINAL: ClassVar[bool] = False

    window_px: tuple[int, int] | None = ps.WINDOW.default
    overlap: float = ps.OVERLAP.default
    n_passes: int = ps.N_PASSES.default
    calibration: str = CALIBRATION.default
    roi: Literal["truth", "none"] = "truth"
    displacement: Literal["piv", "truth"] = "piv"
    validation: PIVValidation | None = None
    mask_files: Mapping[str, str] = field(default_factory=dict)
    mask_sense: Literal["keep", "exclude"] = "keep"
    index_error: float = INDEX_ERROR.default
    engine: Engine = "piv"
    fcd: FCDSettings = field(default_factory=FCDSettings)
    flow: FlowSettings = field(default_factory=FlowSettings)
    still_mask_files: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = self.SECTION
        own: tuple[Setting[Any], ...] = (ps.WINDOW, ps.OVERLAP, ps.N_PASSES, *SHARED)
        v.normalise(self, ((s.name, s.check) for s in own), c)
        v.choice(f"{c}.calibration", self.calibration, self.CALIBRATIONS)
        v.normalise(self, (
            ("fcd", _settings_of(FCDSettings, "FCD")), ("flow", _settings_of(FlowSettings,
                                                                                "flow")),
            ("validation", _validation), ("mask_files", _files),
            ("still_mask_files", _files)), c)
        val = self.validation
        if self.window_px is not None and val is not None and val.windows_px is not None:
            raise ValueError(f"{c}.window_px={self.window_px!r} is invalid with "
                             f"{c}.validation.windows_px {list(val.windows_px)}: give one "
                             "of them (the sequence's last window is the final one)")

    def piv_windows(self, run: Run, mm_per_px: float) -> tuple[PIVValidation, tuple[int, int]]:
        """The PIV validation the method uses on ``run`` and its final window.

        The validation is ``validation``, else the run's setup's, else the defaults; its
        window sequence gives way to a ``window_px`` given here. The final window is that
        sequence's last, else ``window_px``, else the method's thesis window at the run's
        pixel size ``mm_per_px`` (:func:`fslab.reconstruct.advice.default_window`).
        """
        validation = window_choice(piv_validation(run, self.validation), self.window_px)
        if validation.windows_px is not None:
            return validation, validation.windows_px[-1]
        return validation, self.window_px or default_window(
            run.scene, mm_per_px, reference_px=ps.THESIS_WINDOW_PX[self.SECTION])


def _settings_of(kind: type, label: str) -> Callable[[str, object], object]:
    """A check reading a mapping (a sweep spec, a case table) as ``kind``'s settings, one
    line naming an unknown field or a value that is neither."""
    def check(where: str, value: object) -> object:
        if isinstance(value, Mapping):
            known = {f.name for f in dataclasses.fields(kind)}
            unknown = sorted(set(value) - known)
            if unknown:
                raise ValueError(f"{where}.{unknown[0]}: unknown field; allowed: "
                                 + ", ".join(sorted(known)))
            value = kind(**value)
        if not isinstance(value, kind):
            raise ValueError(f"{where}={value!r} is invalid: must be {label} settings")
        return value
    return check


def _validation(where: str, value: object) -> PIVValidation | None:
    """``validation``: None, a :class:`PIVValidation`, or a mapping read as one."""
    if isinstance(value, Mapping):
        value = PIVValidation(**value)
    if value is not None and not isinstance(value, PIVValidation):
        raise ValueError(f"{where}={value!r} is invalid: must be PIV validation settings")
    return value


def _files(where: str, value: object) -> dict[str, str]:
    """A mapping of camera names to file names, as plain strings."""
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}={value!r} is invalid: must be a table CAMERA = FILE")
    return {str(k): str(p) for k, p in value.items()}


def resolve_calibration(run: Run, settings: RunSettingsBase) -> CalibrationKind:
    """The calibration a method uses on ``run``: ``settings.calibration``, or for
    ``"auto"`` the method's rule.

    ``"auto"`` is the exact camera of a rendered run where the method takes it
    (:attr:`RunSettingsBase.AUTO_EXACT`, FS-SS), else the pinhole fitted to the target
    images; without them, the setup's nominal camera where the method has one
    (:attr:`RunSettingsBase.AUTO_NOMINAL`, FS-SS), else the pinhole (whose calibration
    then says what is missing).

    Raises
    ------
    ValueError
        ``"exact"`` on a run without truth.
    """
    model = settings.calibration
    if model == "exact" and not run.has_truth:
        raise ValueError(f"run {run.path}: {settings.SECTION}.calibration = 'exact' needs a "
                         "rendered run; use 'pinhole' (from the target images) or 'auto'")
    if model != "auto":
        return model  # type: ignore[return-value]
    if settings.AUTO_EXACT and run.has_truth:
        return "exact"
    planes = range(len(run.scene.calibration.plane_heights_mm))
    has_targets = all(calib_image(k) in run.manifest.images for k in planes)
    if settings.AUTO_NOMINAL and not has_targets:
        return "nominal"
    return "pinhole"
