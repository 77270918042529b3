"""The level of an FS-SS height map: the constant the integration of the slopes leaves open.

FS-SS measures the slope of the interface; its integral is the height up to a constant.
A lab knows the mean liquid thickness h_p, the mean over the *whole* interface, but the
camera sees part of it: the mean over the visible window of a wave that spans a
non-whole number of wavelengths is not h_p (a cosine of amplitude A seen over a window
of width W differs from its mean by up to A λ / (π W): 15 µm for A = 0.3 mm, λ = 20 mm
over 120 mm). Three levels:

``"visible_mean"``
    The mean of h over the valid nodes is h_p (no other information: the right level
    for a field that is not periodic, and the bias above for a wave).
``"periodic"``
    A plane wave on a plane, h = c₀ + t·r + A cos(k·r + φ) (r from the camera axis; the
    plane: an interface tilted on the pattern), is fitted to the map (least squares,
    started from :func:`fslab.reconstruct.fits.fit_plane_wave` of the map less its
    plane) and extended over the whole
    interface: h_p is its mean over the slab's footprint (volume conservation: the
    liquid at rest, the flat reference, stands at that mean), so
    c₀ = h_p − A cos φ · sinc(k_x X/2) · sinc(k_y Y/2) for a footprint X × Y centred on
    the camera axis (c₀ = h_p without a footprint: an interface of whole periods). An
    error δλ in the fitted wavelength moves the phase at the footprint's edge X/2 by
    π X δλ/λ², 4 mrad for δλ/λ = 10⁻⁴, λ = 23 mm over 100 mm: a 0.1 µm change of the
    level for A = 0.5 mm. A plane centred on the axis has no mean over the footprint.
    Used where the field *is* a plane wave: the fit explains at least
    :data:`PERIODIC_SHARE` of the map's variance and the valid nodes span at least
    :data:`MIN_PERIODS` wavelengths along the wave (with less, c₀ and the amplitude trade
    off against each other).
``"known_region"``
    The mean of h over a region the lab marks (a flat margin, a wall, a point of known
    height) is the thickness ``level_mm`` measured there.

``"auto"`` (the default) is ``"periodic"`` where the map passes the periodic test, else
``"visible_mean"``.

Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from fslab import validate as v
from fslab.choices import FSSS_LEVELS
from fslab.reconstruct.fits import fit_plane_wave

__all__ = [
    "LEVELS",
    "MIN_PERIODS",
    "PERIODIC_SHARE",
    "Level",
    "LevelKind",
    "LevelSettings",
    "footprint_wave_mean",
    "level_height",
    "periodic_fit",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
LevelKind = Literal["auto", "visible_mean", "periodic", "known_region"]
LEVELS = FSSS_LEVELS

#: Share of the map's variance a plane-wave fit must explain for the map to count as
#: periodic. Rendered plane cosine waves reconstructed by FS-SS (wavelengths 7-23 mm,
#: orientations 0, 30, 90 deg and the shipped oblique wave, 256-1024 px) give 0.996 or
#: more (the rest is the shape error: PIV noise, window attenuation, edge rows); the
#: circular wave, the droplet ripple and the spherical lens give 0.08, 0.03 and 0.50
#: (docs/physics.md §2.4 lists the cases).
PERIODIC_SHARE = 0.9
#: Fewest wavelengths the valid nodes must span along the wave for the periodic level.
MIN_PERIODS = 1.0


@dataclass(frozen=True)
class LevelSettings:
    """How the level of an FS-SS height map is fixed.

    Parameters
    ----------
    kind : {"auto", "visible_mean", "periodic", "known_region"}
        See the module's text.
    level_mm : float or None
        With ``"known_region"``: the liquid thickness h in the region, mm.
    region : ndarray of bool, shape (ny, nx), or None
        With ``"known_region"``: the nodes of the region (on the height map's grid).
    footprint_mm : (float, float) or None
        The slab's (the tank's) footprint (X, Y), mm, centred on the camera axis, over
        which the periodic level extends the fitted wave; None: c₀ = h_p.
    """

    kind: LevelKind = "auto"
    level_mm: float | None = None
    region: BoolArray | None = field(default=None, compare=False)
    footprint_mm: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        v.choice("level", self.kind, LEVELS)
        if self.footprint_mm is not None:
            v.store(self, "footprint_mm", v.real_pair("footprint_mm", self.footprint_mm,
                                                      unit="mm", gt=0, names="(X, Y)"))
        if self.kind == "known_region":
            if self.level_mm is None or self.region is None:
                raise ValueError("level = 'known_region' needs level_mm and a region "
                                 "(level_polygon_px)")
            v.store(self, "level_mm", v.real("level_mm", self.level_mm, unit="mm", gt=0))
            object.__setattr__(self, "region", np.asarray(self.region, dtype=bool))
        elif self.level_mm is not None or self.region is not None:
            raise ValueError(f"level = {self.kind!r}: level_mm and the region are read "
                             "only with level = 'known_region'")


@dataclass(frozen=True)
class Level:
    """The level used: ``kind`` (never ``"auto"``), the offset added to the visible-mean
    map (mm) and its parameters (JSON-ready)."""

    kind: str
    offset_mm: float
    parameters: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """``{"level": kind, "offset_mm": ..., **parameters}``."""
        return {"level": self.kind, "offset_mm": self.offset_mm, **self.parameters}


def periodic_fit(h_mm: FloatArray, x_mm: FloatArray, y_mm: FloatArray,
                 mask: BoolArray) -> tuple[float, dict[str, Any]] | None:
    """The mean c₀ of a plane wave fitted to the map and the test's numbers, or None where
    the map has too few nodes for a fit.

    Returns
    -------
    (float, dict) or None
        c₀ (mm) and ``{"periodic": bool, "explained_share": ..., "wavelength_mm": ...,
        "orientation_deg": ..., "amplitude_mm": ..., "periods_spanned": ...}``.
    """
    h = np.where(mask, h_mm, np.nan)
    ok = np.isfinite(h)
    if int(ok.sum()) < 16 or min(len(x_mm), len(y_mm)) < 4:
        return None
    xx, yy = np.meshgrid(x_mm, y_mm)
    xs, ys, hv = xx[ok], yy[ok], h[ok]
    plane = np.column_stack([np.ones(hv.size), xs, ys])
    tilt = np.linalg.lstsq(plane, hv, rcond=None)[0]
    var = float(np.var(hv))
    if not var > 0:
        return None
    rest = np.full(h.shape, np.nan)
    rest[ok] = hv - plane @ tilt
    try:  # the starting wave vector, from the map less its plane
        seed = fit_plane_wave(x_mm, y_mm, rest)
    except (ValueError, np.linalg.LinAlgError):
        return None
    th0 = math.radians(seed.orientation_deg)
    k0 = 2.0 * math.pi / seed.wavelength_mm * np.array([math.cos(th0), math.sin(th0)])

    def model(p: FloatArray) -> FloatArray:
        ph = p[5] * xs + p[6] * ys
        return np.asarray(p[0] + p[1] * xs + p[2] * ys + p[3] * np.cos(ph)
                          + p[4] * np.sin(ph), dtype=np.float64)

    ph0 = k0[0] * xs + k0[1] * ys
    lin0 = np.linalg.lstsq(np.column_stack([plane, np.cos(ph0), np.sin(ph0)]), hv,
                           rcond=None)[0]
    # c0 + a plane + the wave, all seven together (c0: the mean at the camera axis)
    sol = least_squares(lambda p: model(p) - hv, np.array([*lin0, *k0]), method="lm",
                        xtol=1e-14, ftol=1e-14, gtol=1e-14)
    coef = sol.x
    kappa = float(math.hypot(coef[5], coef[6]))
    if not kappa > 0:
        return None
    share = 1.0 - float(np.mean((model(coef) - hv) ** 2)) / var
    theta = math.atan2(coef[6], coef[5])
    a, b = float(coef[3]), float(coef[4])
    if not 0.0 <= theta < math.pi:  # the same wave with k -> -k
        theta, b = theta + (math.pi if theta < 0 else -math.pi), -b
    wavelength = 2.0 * math.pi / kappa
    s = xs * math.cos(theta) + ys * math.sin(theta)
    periods = float(np.ptp(s)) / wavelength
    info = {"periodic": bool(share >= PERIODIC_SHARE and periods >= MIN_PERIODS),
            "explained_share": share, "wavelength_mm": wavelength,
            "orientation_deg": math.degrees(theta), "amplitude_mm": float(math.hypot(a, b)),
            "phase_rad": float(math.atan2(-b, a)), "tilt_x": float(coef[1]),
            "tilt_y": float(coef[2]), "periods_spanned": periods}
    return float(coef[0]), info


def footprint_wave_mean(wave: dict[str, Any], footprint_mm: tuple[float, float]) -> float:
    """Mean of A cos(k·r + φ) over a footprint X × Y centred on the origin (mm):
    A cos φ · sinc(k_x X/2) · sinc(k_y Y/2), sinc u = sin u / u.

    ``wave`` holds ``amplitude_mm``, ``wavelength_mm``, ``orientation_deg`` and
    ``phase_rad`` (the phase at the origin), as :func:`periodic_fit` gives them.
    """
    kappa = 2.0 * math.pi / float(wave["wavelength_mm"])
    th = math.radians(float(wave["orientation_deg"]))
    fx, fy = footprint_mm
    return float(wave["amplitude_mm"] * math.cos(float(wave["phase_rad"]))
                 * np.sinc(kappa * math.cos(th) * fx / (2 * math.pi))
                 * np.sinc(kappa * math.sin(th) * fy / (2 * math.pi)))


def level_height(h_mm: FloatArray, x_mm: FloatArray, y_mm: FloatArray, mask: BoolArray,
                 mean_height_mm: float, settings: LevelSettings) -> tuple[FloatArray, Level]:
    """Shift a height map to the level ``settings`` says.

    Parameters
    ----------
    h_mm : ndarray, shape (ny, nx)
        The integrated thickness, mm (any constant).
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
        Uniform node axes, mm.
    mask : ndarray of bool, shape (ny, nx)
        Valid nodes.
    mean_height_mm : float
        h_p, mm.
    settings : LevelSettings

    Returns
    -------
    (ndarray, Level)
        The shifted map and the level used.

    Raises
    ------
    ValueError
        ``"periodic"`` on a map that fails the periodic test, or ``"known_region"`` whose
        region has no valid node.
    """
    ok = mask & np.isfinite(h_mm)
    if not ok.any():
        raise ValueError("level: no valid node")
    visible = mean_height_mm - float(h_mm[ok].mean())
    if settings.kind == "visible_mean":
        return h_mm + visible, Level("visible_mean", 0.0)
    if settings.kind == "known_region":
        region = settings.region
        assert region is not None and settings.level_mm is not None  # checked by the settings
        if region.shape != h_mm.shape:
            raise ValueError(f"level region shape {region.shape}: must equal the height map's "
                             f"{h_mm.shape}")
        sel = ok & region
        if not sel.any():
            raise ValueError("level = 'known_region': the level region covers no valid node "
                             "of the height map (draw it over the measured field)")
        shift = settings.level_mm - float(h_mm[sel].mean())
        return h_mm + shift, Level("known_region", shift - visible, {
            "level_mm": settings.level_mm, "n_nodes": int(sel.sum())})
    fitted = periodic_fit(h_mm, x_mm, y_mm, ok)
    info: dict[str, Any] = {} if fitted is None else fitted[1]
    if fitted is not None and info["periodic"]:
        wave_mean = (0.0 if settings.footprint_mm is None else
                     footprint_wave_mean(info, settings.footprint_mm))
        shift = mean_height_mm - wave_mean - fitted[0]
        info = {**info, "footprint_mm": settings.footprint_mm,
                "footprint_wave_mean_mm": wave_mean}
        return h_mm + shift, Level("periodic", shift - visible, info)
    if settings.kind == "periodic":
        raise ValueError(
            "level = 'periodic': the height map is not a plane wave over at least "
            f"{MIN_PERIODS:g} wavelength (explained share "
            f"{info.get('explained_share', math.nan):.3f}, needs {PERIODIC_SHARE}; periods "
            f"{info.get('periods_spanned', math.nan):.2f}); use level 'auto' or 'visible_mean'")
    return h_mm + visible, Level("visible_mean", 0.0, info)
