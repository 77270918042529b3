"""``result.json``'s ``settings`` and ``diagnostics``: the fields read outside the method
as typed records with one reader (``from_json``) and one writer (``to_json``); the rest is
kept as written (:mod:`fslab.rundir.keyed`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from fslab.rundir.jsonio import JsonRecord
from fslab.rundir.keyed import KeyedRecord, as_tuple

__all__ = ["Diagnostics", "PivPass", "PivPasses", "ResultSettings"]


@dataclass(frozen=True)
class PivPass(JsonRecord):
    """One coarse-to-fine PIV pass: its window and step, ``(rows, cols)`` px."""

    window_px: tuple[int, ...]
    step_px: tuple[int, ...]

    _json_where: ClassVar[str] = "piv_passes.passes"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"window_px": as_tuple, "step_px": as_tuple}


@dataclass(frozen=True)
class PivPasses(KeyedRecord):
    """The PIV passes one camera ran (``settings.piv_passes.<camera>``).

    ``refinement_passes`` after the coarse-to-fine ``passes`` (of at most ``max_refine``),
    each's RMS change (px), whether the last one met the convergence, and ``text``: the
    passes in words.
    """

    passes: tuple[PivPass, ...] = ()
    refinement_passes: int = 0
    max_refine: int = 0
    rms_change_px: tuple[float, ...] = ()
    converged: bool = False
    text: str = ""
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    _json_where: ClassVar[str] = "piv_passes"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"passes": lambda ps: tuple(PivPass.from_json(p) for p in ps),
                "rms_change_px": lambda v: tuple(math.nan if x is None else float(x)
                                                 for x in v)}

    def _json_values(self) -> Mapping[str, Any]:
        return {"passes": [p.to_json() for p in self.passes]}


@dataclass(frozen=True)
class ResultSettings(KeyedRecord):
    """``result.json``'s ``settings``: the method's settings as used, defaults resolved.

    Typed are the fields read outside the method; the rest of the method's settings is in
    ``other`` as the method wrote it (its settings class owns their meaning).

    Parameters
    ----------
    engine : str
        The displacement engine (``"piv"``, ``"fcd"``, ``"flow"``; files older than the
        engines: ``"piv"``).
    camera : str or None
        FS-SS's camera.
    cameras : tuple of str
        Stereo's cameras.
    window_px : tuple of int or None
        The final PIV window ``(rows, cols)`` (None: not PIV).
    initial_window_px : int or None
        Stereo's first PIV window.
    overlap : float or None
    n_passes : int or None
    validation : mapping
        The PIV validation as used (its fields, as :class:`PIVValidation` names them).
    roi : str or None
        ``"truth"``: the truth's region of interest.
    mask_files : mapping of str to str
        Per camera.
    mask_sense : str
    calibration : str or None
        The calibration used (FS-SS: the kind it ended up with).
    displacement : str or None
        FS-SS: where the displacements came from (``"truth"``: the exact ones).
    piv_passes : mapping of str to PivPasses or None
        Per camera, the passes PIV ran (None: no PIV).
    """

    engine: str = "piv"
    camera: str | None = None
    cameras: tuple[str, ...] = ()
    window_px: tuple[int, ...] | None = None
    initial_window_px: int | None = None
    overlap: float | None = None
    n_passes: int | None = None
    validation: Mapping[str, Any] = field(default_factory=dict)
    roi: str | None = None
    mask_files: Mapping[str, str] = field(default_factory=dict)
    mask_sense: str = "keep"
    calibration: str | None = None
    displacement: str | None = None
    piv_passes: Mapping[str, PivPasses] | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @property
    def first_camera(self) -> str:
        """FS-SS's camera or stereo's first."""
        if self.camera is not None:
            return self.camera
        if not self.cameras:
            raise ValueError("settings: neither 'camera' nor 'cameras'")
        return self.cameras[0]

    _json_where: ClassVar[str] = "settings"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"cameras": as_tuple, "window_px": as_tuple, "validation": dict,
                "mask_files": dict,
                "piv_passes": lambda t: {str(c): PivPasses.from_json(p) for c, p in t.items()}}

    def _json_values(self) -> Mapping[str, Any]:
        return {"piv_passes": None if self.piv_passes is None
                else {c: p.to_json() for c, p in self.piv_passes.items()}}


@dataclass(frozen=True)
class Diagnostics(KeyedRecord):
    """``result.json``'s ``diagnostics``: the method's own numbers.

    Typed are the ones read outside the method; the rest is in ``other`` as written.

    Parameters
    ----------
    level : mapping or None
        FS-SS: how the level was fixed (``level``: its kind, ``offset_mm``, the test's
        numbers).
    level_constraint : str or None
        Stereo: ``"calibration"`` or ``"flat_reference"``.
    level_flat_mm : float or None
        Stereo with ``"flat_reference"``: the flat interface's level.
    level_offset_mm : mapping of str to float or None
        Per estimator, the offset subtracted (None: no height of the flat interface).
    engine : mapping
        The engine's counts and warnings (FS-SS: of its camera; stereo: per camera).
    camera_motion : mapping of str to mapping
        Per camera, the camera motion found (empty: none asked).
    disparity_rms_px, mean_dz_mm : float or None
        Stereo.
    exact_index, exact_index_sigma : float or None
        Stereo's exact estimator: the liquid's index it solved for, and its 1-sigma.
    exact_converged : bool or None
        Whether the exact estimator's solve converged.
    exact_rays : int or None
        The rays it used.
    h_star_mm : float or None
        FS-SS: the effective height h* of its geometry.
    grid_plane : str or None
        The plane the object grid lies on (``"interface"`` or ``"pattern"``).
    frame : int or None
        A time series' frame.
    time_s : float or None
        That frame's instant.
    """

    level: Mapping[str, Any] | None = None
    level_constraint: str | None = None
    level_flat_mm: float | None = None
    level_offset_mm: Mapping[str, float | None] = field(default_factory=dict)
    engine: Mapping[str, Any] = field(default_factory=dict)
    camera_motion: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    disparity_rms_px: float | None = None
    mean_dz_mm: float | None = None
    exact_index: float | None = None
    exact_index_sigma: float | None = None
    exact_converged: bool | None = None
    exact_rays: int | None = None
    h_star_mm: float | None = None
    grid_plane: str | None = None
    frame: int | None = None
    time_s: float | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    _json_where: ClassVar[str] = "diagnostics"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"level": dict, "engine": dict, "level_offset_mm": dict,
                "camera_motion": lambda t: {str(c): dict(m) for c, m in t.items()}}
