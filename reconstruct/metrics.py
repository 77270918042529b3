"""Scores of a reconstructed height map against the exact height on the same grid.

Shared by every reconstruction method.  Conventions:

* ``h[i, j]`` is the height at ``(x_mm[j], y_mm[i])``: rows follow y,
  columns follow x (shape ``(ny, nx)``), mm.
* Errors are *reconstructed minus true*; relative errors are
  ``100 · (rec − true) / |true|`` in percent.
* Sections (thesis Fig. 5.1): X0 is the plane x = 0 (the column nearest
  x = 0, a profile along y); Y0 the plane y = 0 (the row nearest y = 0, a
  profile along x); meanX0 the mean of all sections parallel to X0 (mean over
  the columns, a profile along y); meanY0 the mean of all sections parallel to
  Y0 (mean over the rows, a profile along x).  An OrX wave (varying along x)
  is carried by Y0 and meanY0, an OrY wave by X0 and meanX0.
* Sinusoid: h(s) = mean + A cos(2π s / λ + φ), A ≥ 0, φ in (−π, π].
  Circular wave: h = mean + A cos(2π r / λ + φ), r the distance to the
  centre (x_c, y_c).  Both fits live in :mod:`fslab.reconstruct.fits`
  (re-exported here).
* An amplitude reversal (reconstruction in antiphase with the truth) gives a
  negative correlation; the reported reconstructed amplitude of a profile is
  then negative (signed by the profile's correlation with the truth), so the
  amplitude error of an exact reversal is −2A (−200 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.fits import (
    CircularWaveFit,
    PlaneWaveFit,
    SinusoidFit,
    fit_circular_wave,
    fit_plane_wave,
    fit_sinusoid,
    height_grid,
)
from fslab.rundir.scores import Metrics, ProfileMetrics

__all__ = [
    "CircularWaveFit",
    "Metrics",
    "PlaneWaveFit",
    "ProfileMetrics",
    "Sections",
    "SinusoidFit",
    "fit_circular_wave",
    "fit_plane_wave",
    "fit_sinusoid",
    "score",
    "sections",
    "shape_and_level",
    "wave_gain",
]

FloatArray = NDArray[np.float64]
WaveKind = Literal["cosine", "circular", "none"]


# --------------------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Sections:
    """Sections and mean profiles of a height map (thesis Fig. 5.1).

    Attributes
    ----------
    x0_mm : ndarray, shape (ny,)
        X0: h along y at the column nearest x = 0 (``x0_at_mm`` is its x).
    y0_mm : ndarray, shape (nx,)
        Y0: h along x at the row nearest y = 0.
    mean_x0_mm : ndarray, shape (ny,)
        meanX0: NaN-ignoring mean over the columns (profile along y).
    mean_y0_mm : ndarray, shape (nx,)
        meanY0: NaN-ignoring mean over the rows (profile along x).
    x_mm, y_mm : ndarray
        The axes (Y0 and meanY0 are along x_mm, X0 and meanX0 along y_mm).
    x0_at_mm, y0_at_mm : float
        Coordinates of the X0 column and the Y0 row.
    """

    x0_mm: FloatArray
    y0_mm: FloatArray
    mean_x0_mm: FloatArray
    mean_y0_mm: FloatArray
    x_mm: FloatArray
    y_mm: FloatArray
    x0_at_mm: float
    y0_at_mm: float


def _nanmean(a: FloatArray, axis: int) -> FloatArray:
    finite = np.isfinite(a)
    count = finite.sum(axis=axis)
    total = np.where(finite, a, 0.0).sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def sections(h_mm: ArrayLike, x_mm: ArrayLike, y_mm: ArrayLike) -> Sections:
    """X0, Y0, meanX0 and meanY0 of a height map.

    Parameters
    ----------
    h_mm : array_like, shape (ny, nx)
        ``h[i, j]`` at ``(x_mm[j], y_mm[i])``, mm; NaNs are ignored in means.
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)

    Returns
    -------
    Sections
        X0 takes the column whose x is nearest 0 (the first of two equally
        near), Y0 likewise the row nearest y = 0.
    """
    h, x, y = height_grid(h_mm, x_mm, y_mm)
    j0 = int(np.argmin(np.abs(x)))
    i0 = int(np.argmin(np.abs(y)))
    return Sections(
        x0_mm=h[:, j0].copy(),
        y0_mm=h[i0, :].copy(),
        mean_x0_mm=_nanmean(h, axis=1),
        mean_y0_mm=_nanmean(h, axis=0),
        x_mm=x,
        y_mm=y,
        x0_at_mm=float(x[j0]),
        y0_at_mm=float(y[i0]),
    )


# --------------------------------------------------------------------------------------
# score
# --------------------------------------------------------------------------------------


def _pct(err: float, ref: float) -> float:
    return 100.0 * err / abs(ref) if ref != 0 and math.isfinite(ref) else math.nan


#: The truth counts as flat when its heights spread by less than this fraction of their
#: magnitude (at least 1 mm): the spline through an exactly flat truth puts round-off of
#: about 1e-15 of it there, and a correlation with that round-off means nothing.
FLAT_TRUTH_REL = 1e-9


def _pearson(a: FloatArray, b: FloatArray) -> float:
    """Pearson correlation of ``a`` with the truth ``b``; NaN when ``b`` is flat."""
    if np.ptp(b) <= FLAT_TRUTH_REL * max(1.0, float(np.abs(b).max())):
        return math.nan
    a = a - a.mean()
    b = b - b.mean()
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else math.nan


# A cosine wave is scored on its mean profile along x or y when that profile keeps at
# least this share of the truth's variance (amplitude attenuated by at most 1/sqrt(2));
# an OrX or OrY wave keeps all of it, one 10 deg off an axis over three wavelengths 37 %.
_ALIGNED_VARIANCE_SHARE = 0.5


def _profile_metrics(
    name: str,
    axis: str,
    s: FloatArray,
    true: FloatArray,
    rec: FloatArray,
    wavelength_guess_mm: float | None,
) -> ProfileMetrics:
    tf = fit_sinusoid(s, true, wavelength_guess_mm=wavelength_guess_mm)
    rf = fit_sinusoid(s, rec, wavelength_guess_mm=tf.wavelength_mm)
    ok = np.isfinite(true) & np.isfinite(rec)
    corr = _pearson(rec[ok], true[ok]) if ok.sum() > 2 else math.nan
    sign = -1.0 if corr < 0 else 1.0
    a_rec = sign * rf.amplitude_mm
    return ProfileMetrics(
        name=name,
        axis=axis,
        true_fit=tf,
        rec_fit=rf,
        correlation=corr,
        amplitude_true_mm=tf.amplitude_mm,
        amplitude_rec_mm=a_rec,
        amplitude_error_mm=a_rec - tf.amplitude_mm,
        amplitude_error_rel_pct=_pct(a_rec - tf.amplitude_mm, tf.amplitude_mm),
        wavelength_true_mm=tf.wavelength_mm,
        wavelength_rec_mm=rf.wavelength_mm,
        wavelength_error_mm=rf.wavelength_mm - tf.wavelength_mm,
        wavelength_error_rel_pct=_pct(rf.wavelength_mm - tf.wavelength_mm, tf.wavelength_mm),
        mean_true_mm=tf.mean_mm,
        mean_rec_mm=rf.mean_mm,
        mean_error_mm=rf.mean_mm - tf.mean_mm,
    )


def shape_and_level(h_rec_mm: ArrayLike, h_true_mm: ArrayLike,
                    mask: ArrayLike | None = None) -> tuple[float, float]:
    """The error of a height map split into its shape and its level.

    With e = h_rec − h_true over the nodes of ``mask`` where both are finite:
    ``level_error_mm`` = mean(e) (the constant an integration of slopes leaves open) and
    ``shape_rms_mm`` = RMS(e − mean(e)) (what the slopes measure);
    RMS(e)² = shape_rms² + level_error².

    Parameters
    ----------
    h_rec_mm, h_true_mm : array_like, shape (ny, nx)
        Heights, mm; NaNs are left out.
    mask : array_like of bool, shape (ny, nx), optional
        Nodes to score (default all).

    Returns
    -------
    (shape_rms_mm, level_error_mm) : (float, float)

    Raises
    ------
    ValueError
        Shapes differ, or no node is finite in both inside the mask.
    """
    rec = np.asarray(h_rec_mm, dtype=np.float64)
    true = np.asarray(h_true_mm, dtype=np.float64)
    sel = np.ones(rec.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if rec.shape != true.shape or sel.shape != rec.shape:
        raise ValueError(f"h_rec_mm {rec.shape}, h_true_mm {true.shape}, mask {sel.shape}: "
                         "need equal shapes")
    sel = sel & np.isfinite(rec) & np.isfinite(true)
    if not sel.any():
        raise ValueError("shape_and_level: no node where both maps are finite inside the mask")
    err = rec[sel] - true[sel]
    level = float(err.mean())
    return float(np.sqrt(np.mean((err - level) ** 2))), level


def score(
    h_rec_mm: ArrayLike,
    h_true_mm: ArrayLike,
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    *,
    mask: ArrayLike | None = None,
    wave: WaveKind = "none",
    wavelength_guess_mm: float | None = None,
) -> Metrics:
    """Score a reconstructed height map against the exact one on the same grid.

    Parameters
    ----------
    h_rec_mm, h_true_mm : array_like, shape (ny, nx)
        Heights, ``h[i, j]`` at ``(x_mm[j], y_mm[i])``, mm.  NaNs in the
        reconstruction are excluded and counted (``n_nan_rec``).
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
    mask : array_like of bool, shape (ny, nx), optional
        Nodes to score (default all).
    wave : {"none", "cosine", "circular"}
        ``"cosine"``: a plane wave; the direction is the axis along which the
        true mean profiles vary most (meanY0 → along x, OrX; meanX0 → along
        y, OrY), and the section and mean profile along it are fitted.  When
        that mean profile keeps less than half the variance of the truth
        (an oblique wave, whose sections are averaged at different phases),
        the main amplitude and wavelength come from 2-D plane-wave fits
        (:func:`~fslab.reconstruct.fits.fit_plane_wave`) instead.
        ``"circular"``: 2-D circular-wave fits of both maps.
    wavelength_guess_mm : float, optional
        Seed for the fits of the truth.

    Returns
    -------
    Metrics
    """
    rec = np.asarray(h_rec_mm, dtype=np.float64)
    true = np.asarray(h_true_mm, dtype=np.float64)
    x = np.asarray(x_mm, dtype=np.float64)
    y = np.asarray(y_mm, dtype=np.float64)
    if rec.shape != true.shape or rec.ndim != 2:
        raise ValueError(f"h_rec_mm {rec.shape}, h_true_mm {true.shape}: need equal (ny, nx)")
    if x.shape != (rec.shape[1],) or y.shape != (rec.shape[0],):
        raise ValueError(
            f"x_mm {x.shape}, y_mm {y.shape}: need ({rec.shape[1]},), ({rec.shape[0]},)"
        )
    if wave not in ("none", "cosine", "circular"):
        raise ValueError(f"wave = {wave!r}: allowed 'none', 'cosine', 'circular'")
    sel = np.ones(rec.shape, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    if sel.shape != rec.shape:
        raise ValueError(f"mask shape {sel.shape}: must equal {rec.shape}")
    sel = sel & np.isfinite(true)
    n_nan = int((sel & ~np.isfinite(rec)).sum())
    sel &= np.isfinite(rec)
    n = int(sel.sum())
    if n == 0:
        raise ValueError("score: no node where both maps are finite inside the mask")
    err = rec[sel] - true[sel]
    mt, mr = float(true[sel].mean()), float(rec[sel].mean())
    corr = _pearson(rec[sel], true[sel])
    shape_rms, level_err = shape_and_level(rec, true, sel)
    base: dict[str, Any] = dict(
        wave=wave,
        n_valid=n,
        n_nan_rec=n_nan,
        rms_error_mm=float(np.sqrt(np.mean(err**2))),
        max_abs_error_mm=float(np.abs(err).max()),
        mean_height_true_mm=mt,
        mean_height_rec_mm=mr,
        mean_height_error_mm=mr - mt,
        mean_height_error_rel_pct=_pct(mr - mt, mt),
        correlation=corr,
        correlation_sign=0 if not math.isfinite(corr) else int(np.sign(corr)),
        shape_rms_mm=shape_rms,
        level_error_mm=level_err,
        level_error_rel_pct=_pct(level_err, mt),
    )
    if wave == "none":
        return Metrics(**base)
    rec_m = np.where(sel, rec, np.nan)
    true_m = np.where(sel, true, np.nan)
    if wave == "circular":
        ct = fit_circular_wave(x, y, true_m, wavelength_guess_mm=wavelength_guess_mm)
        cr = fit_circular_wave(
            x,
            y,
            rec_m,
            center_guess_mm=(ct.center_x_mm, ct.center_y_mm),
            wavelength_guess_mm=ct.wavelength_mm,
        )
        return _two_d(base, corr, ct, cr, circular_true=ct, circular_rec=cr)
    st, sr = sections(true_m, x, y), sections(rec_m, x, y)
    var_y0, var_x0 = float(np.nanvar(st.mean_y0_mm)), float(np.nanvar(st.mean_x0_mm))
    along_x = var_y0 >= var_x0
    if along_x:
        pairs = [("Y0", st.y0_mm, sr.y0_mm), ("meanY0", st.mean_y0_mm, sr.mean_y0_mm)]
        s_axis, axis = x, "x"
    else:
        pairs = [("X0", st.x0_mm, sr.x0_mm), ("meanX0", st.mean_x0_mm, sr.mean_x0_mm)]
        s_axis, axis = y, "y"
    profiles = tuple(
        _profile_metrics(name, axis, s_axis, t, r, wavelength_guess_mm) for name, t, r in pairs
    )
    if max(var_y0, var_x0) >= _ALIGNED_VARIANCE_SHARE * float(np.var(true[sel])):
        main = profiles[1]
        return Metrics(
            **base,
            amplitude_true_mm=main.amplitude_true_mm,
            amplitude_rec_mm=main.amplitude_rec_mm,
            amplitude_error_mm=main.amplitude_error_mm,
            amplitude_error_rel_pct=main.amplitude_error_rel_pct,
            wavelength_true_mm=main.wavelength_true_mm,
            wavelength_rec_mm=main.wavelength_rec_mm,
            wavelength_error_mm=main.wavelength_error_mm,
            wavelength_error_rel_pct=main.wavelength_error_rel_pct,
            main_profile=main.name,
            profiles=profiles,
        )
    # Oblique wave: a mean over sections at different phases averages it away, so the
    # main amplitude and wavelength come from 2-D plane-wave fits of both maps.
    pt = fit_plane_wave(x, y, true_m)
    pr = fit_plane_wave(x, y, rec_m, wavelength_guess_mm=pt.wavelength_mm,
                        orientation_guess_deg=pt.orientation_deg)
    return _two_d(base, corr, pt, pr, profiles=profiles, plane_true=pt, plane_rec=pr)


def _two_d(base: dict[str, Any], corr: float, true_fit: CircularWaveFit | PlaneWaveFit,
           rec_fit: CircularWaveFit | PlaneWaveFit, **extra: Any) -> Metrics:
    """Metrics whose main amplitude and wavelength come from 2-D fits of both maps
    (the reconstruction's amplitude signed by the correlation)."""
    a_true, l_true = true_fit.amplitude_mm, true_fit.wavelength_mm
    a_rec = (-1.0 if corr < 0 else 1.0) * rec_fit.amplitude_mm
    return Metrics(
        **base,
        amplitude_true_mm=a_true,
        amplitude_rec_mm=a_rec,
        amplitude_error_mm=a_rec - a_true,
        amplitude_error_rel_pct=_pct(a_rec - a_true, a_true),
        wavelength_true_mm=l_true,
        wavelength_rec_mm=rec_fit.wavelength_mm,
        wavelength_error_mm=rec_fit.wavelength_mm - l_true,
        wavelength_error_rel_pct=_pct(rec_fit.wavelength_mm - l_true, l_true),
        main_profile="2d",
        **extra,
    )



# --------------------------------------------------------------------------------------
# complex gain of a plane wave
# --------------------------------------------------------------------------------------


def wave_gain(
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    rec_mm: ArrayLike,
    true_mm: ArrayLike,
    wavelength_mm: float,
    orientation_deg: float,
    *,
    min_points: int = 12,
) -> complex | None:
    """Complex gain of a reconstructed plane cosine wave against the truth.

    Both maps are fitted, in the least-squares sense on the nodes where both are
    finite, with c₀ + c_x x + c_y y + a cos φ + b sin φ, φ = κ (x cos θ + y sin θ);
    the gain is (a_rec − i b_rec)/(a_true − i b_true).

    Parameters
    ----------
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
    rec_mm, true_mm : ndarray, shape (ny, nx)
        Reconstructed and exact heights, mm (NaN where unknown).
    wavelength_mm, orientation_deg : float
        The wave (``interface.wavelength_mm``, ``interface.orientation_deg``).
    min_points : int
        Fewest common finite nodes for a fit.

    Returns
    -------
    complex or None
        Re = signed amplitude ratio (negative: reversal), Im = quadrature; None
        when too few nodes.
    """
    xx, yy = np.meshgrid(np.asarray(x_mm, np.float64), np.asarray(y_mm, np.float64))
    rec_mm, true_mm = np.asarray(rec_mm, np.float64), np.asarray(true_mm, np.float64)
    th = math.radians(orientation_deg)
    phase = 2.0 * math.pi / wavelength_mm * (xx * math.cos(th) + yy * math.sin(th))
    ok = np.isfinite(rec_mm) & np.isfinite(true_mm)
    if int(ok.sum()) < min_points:
        return None
    basis = np.stack([np.ones(int(ok.sum())), xx[ok], yy[ok], np.cos(phase[ok]),
                      np.sin(phase[ok])], axis=-1)
    phasors = []
    for z in (rec_mm, true_mm):
        coef = np.linalg.lstsq(basis, np.asarray(z, np.float64)[ok], rcond=None)[0]
        phasors.append(complex(coef[3], -coef[4]))
    if abs(phasors[1]) == 0:
        return None
    return phasors[0] / phasors[1]
