"""Scores of a reconstruction against the exact surface: the records ``result.json`` keeps.

:func:`fslab.reconstruct.metrics.score` computes them; this module holds them, so that the
run directory reads and writes them (each record's one ``from_json``/``to_json`` pair)
without the reconstruction. ``result.json`` keeps :class:`Metrics` per estimator, under
``estimators.<name>.metrics``; a benchmark row keeps its scalar columns
(:class:`fslab.rundir.benchrows.RowScores`). Conventions (errors are reconstructed minus
true, sections, fits): :mod:`fslab.reconstruct.metrics`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.rundir.jsonio import JsonRecord

__all__ = ["CircularWaveFit", "Metrics", "PlaneWaveFit", "ProfileMetrics", "SinusoidFit"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SinusoidFit(JsonRecord):
    """Least-squares sinusoid h(s) = mean + A cos(2π s/λ + φ).

    Attributes
    ----------
    mean_mm, amplitude_mm, wavelength_mm : float
        mm; amplitude ≥ 0, wavelength > 0.
    phase_rad : float
        φ in (−π, π], rad, at s = 0.
    rms_residual_mm : float
        RMS of data − model, mm.
    n_points : int
        Finite samples used.
    """

    mean_mm: float
    amplitude_mm: float
    wavelength_mm: float
    phase_rad: float
    rms_residual_mm: float
    n_points: int

    def __post_init__(self) -> None:
        if not self.amplitude_mm >= 0:
            raise ValueError(f"amplitude_mm = {self.amplitude_mm!r} mm: must be >= 0")
        if not self.wavelength_mm > 0:
            raise ValueError(f"wavelength_mm = {self.wavelength_mm!r} mm: must be > 0")

    def __call__(self, s_mm: ArrayLike) -> FloatArray:
        """Evaluate the fitted sinusoid at ``s_mm``."""
        s = np.asarray(s_mm, dtype=np.float64)
        return self.mean_mm + self.amplitude_mm * np.cos(
            2 * np.pi * s / self.wavelength_mm + self.phase_rad
        )



@dataclass(frozen=True)
class CircularWaveFit(JsonRecord):
    """Least-squares circular wave h = mean + A cos(2π r/λ + φ), r = |(x, y) − centre|.

    Attributes
    ----------
    mean_mm, amplitude_mm, wavelength_mm : float
        mm; amplitude ≥ 0.
    phase_rad : float
        φ at the centre, rad.
    center_x_mm, center_y_mm : float
        Centre, mm.
    rms_residual_mm : float
    n_points : int
    """

    mean_mm: float
    amplitude_mm: float
    wavelength_mm: float
    phase_rad: float
    center_x_mm: float
    center_y_mm: float
    rms_residual_mm: float
    n_points: int



@dataclass(frozen=True)
class PlaneWaveFit(JsonRecord):
    """Least-squares plane wave h = mean + A cos(2π (x cos θ + y sin θ)/λ + φ).

    Attributes
    ----------
    mean_mm, amplitude_mm, wavelength_mm : float
        mm; amplitude ≥ 0, wavelength > 0.
    orientation_deg : float
        θ, the direction of the wave vector, deg in [0, 180).
    phase_rad : float
        φ at the origin, rad.
    rms_residual_mm : float
    n_points : int
    """

    mean_mm: float
    amplitude_mm: float
    wavelength_mm: float
    orientation_deg: float
    phase_rad: float
    rms_residual_mm: float
    n_points: int



@dataclass(frozen=True)
class ProfileMetrics(JsonRecord):
    """Sinusoid fits of one profile, reconstructed vs true.

    Attributes
    ----------
    name : str
        ``"X0"``, ``"Y0"``, ``"meanX0"`` or ``"meanY0"``.
    axis : str
        ``"x"`` or ``"y"``: the coordinate the profile runs along.
    true_fit, rec_fit : SinusoidFit
    correlation : float
        Pearson correlation of the two profiles (NaN if either is constant).
    amplitude_true_mm, amplitude_rec_mm : float
        Fitted amplitudes, mm; the reconstructed one signed by ``correlation``
        (negative = amplitude reversal).
    amplitude_error_mm, amplitude_error_rel_pct : float
        rec − true, mm and % of |true|.
    wavelength_true_mm, wavelength_rec_mm, wavelength_error_mm, wavelength_error_rel_pct : float
    mean_true_mm, mean_rec_mm, mean_error_mm : float
        Fitted means, mm.
    """

    name: str
    axis: str
    true_fit: SinusoidFit
    rec_fit: SinusoidFit
    correlation: float
    amplitude_true_mm: float
    amplitude_rec_mm: float
    amplitude_error_mm: float
    amplitude_error_rel_pct: float
    wavelength_true_mm: float
    wavelength_rec_mm: float
    wavelength_error_mm: float
    wavelength_error_rel_pct: float
    mean_true_mm: float
    mean_rec_mm: float
    mean_error_mm: float

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"true_fit": SinusoidFit.from_json, "rec_fit": SinusoidFit.from_json}


@dataclass(frozen=True)
class Metrics(JsonRecord):
    """Scores of a reconstruction (all errors are rec − true).

    Attributes
    ----------
    wave : {"cosine", "circular", "none"}
    n_valid : int
        Nodes scored (in the mask, both maps finite).
    n_nan_rec : int
        Nodes in the mask where the reconstruction is NaN (excluded).
    rms_error_mm, max_abs_error_mm : float
        Over the scored nodes, mm.
    mean_height_true_mm, mean_height_rec_mm, mean_height_error_mm : float
    mean_height_error_rel_pct : float
        % of |mean true height|.
    correlation : float
        Pearson correlation of h_rec − mean with h_true − mean (NaN if the
        truth is flat, to :data:`FLAT_TRUTH_REL` of its magnitude).
    correlation_sign : int
        Sign of ``correlation`` (−1 = amplitude reversal; 0 if undefined).
    shape_rms_mm, level_error_mm, level_error_rel_pct : float
        The error split into its shape and its level (:func:`shape_and_level`); the level
        also relative to the true mean height, %.
    amplitude_true_mm, amplitude_rec_mm, amplitude_error_mm, amplitude_error_rel_pct : float or None
        From the main fit: the mean profile along the wave for ``"cosine"``
        (meanY0 for an OrX wave, meanX0 for OrY), the 2-D fit for
        ``"circular"`` and for an oblique ``"cosine"`` (see :func:`score`);
        None for ``"none"``.  ``amplitude_rec_mm`` is signed
        by the correlation.
    wavelength_true_mm, wavelength_rec_mm : float or None
    wavelength_error_mm, wavelength_error_rel_pct : float or None
    main_profile : str or None
        Name of the profile giving the main amplitude and wavelength
        ("meanY0", "meanX0", "2d").
    profiles : tuple of ProfileMetrics
        For ``"cosine"``: the section and the mean profile along the wave
        direction (Y0, meanY0 for OrX; X0, meanX0 for OrY).
    circular_true, circular_rec : CircularWaveFit or None
        For ``"circular"``.
    plane_true, plane_rec : PlaneWaveFit or None
        For an oblique ``"cosine"`` wave (main profile ``"2d"``).
    """

    wave: str
    n_valid: int
    n_nan_rec: int
    rms_error_mm: float
    max_abs_error_mm: float
    mean_height_true_mm: float
    mean_height_rec_mm: float
    mean_height_error_mm: float
    mean_height_error_rel_pct: float
    correlation: float
    correlation_sign: int
    shape_rms_mm: float = math.nan
    level_error_mm: float = math.nan
    level_error_rel_pct: float = math.nan
    amplitude_true_mm: float | None = None
    amplitude_rec_mm: float | None = None
    amplitude_error_mm: float | None = None
    amplitude_error_rel_pct: float | None = None
    wavelength_true_mm: float | None = None
    wavelength_rec_mm: float | None = None
    wavelength_error_mm: float | None = None
    wavelength_error_rel_pct: float | None = None
    main_profile: str | None = None
    profiles: tuple[ProfileMetrics, ...] = ()
    circular_true: CircularWaveFit | None = None
    circular_rec: CircularWaveFit | None = None
    plane_true: PlaneWaveFit | None = None
    plane_rec: PlaneWaveFit | None = None

    _json_where: ClassVar[str] = "metrics"

    @classmethod
    def _json_nested(cls) -> Mapping[str, Callable[[Any], Any]]:
        return {"profiles": lambda ps: tuple(ProfileMetrics.from_json(p) for p in ps),
                "circular_true": CircularWaveFit.from_json,
                "circular_rec": CircularWaveFit.from_json,
                "plane_true": PlaneWaveFit.from_json, "plane_rec": PlaneWaveFit.from_json}

    def value(self, name: str) -> float | None:
        """The scalar score ``name`` as a float, ``None`` when absent or not finite.

        Raises
        ------
        ValueError
            ``name`` is not a scalar score of this record.
        """
        if name not in _SCALARS:
            raise ValueError(f"metric {name!r} is not a scalar score: allowed "
                             f"{', '.join(_SCALARS)}")
        v = getattr(self, name)
        return None if v is None or not math.isfinite(v) else float(v)


#: The scalar scores of :class:`Metrics`, in field order (what a threshold or a table may name).
_SCALARS = tuple(f.name for f in fields(Metrics) if str(f.type).startswith(("int", "float")))
