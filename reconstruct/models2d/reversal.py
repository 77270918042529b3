r"""Amplitude reversal: the crest/trough criterion and the exact trace of a cosine wave.

The thesis's crest/trough criterion of sec. 5.4 (:func:`crest_trough_dz`), the
smallest mean height at which the dz estimator reverses the amplitude of a
wave (:func:`reversal_mean_height_mm`, from either model), and the exact ray
trace of an OrX (and OrY) cosine wave through both cameras, the pseudo vectors
and the estimators (:func:`amplitude_ratio_exact`), which checks the
first-order transfer of :mod:`fslab.reconstruct.models2d.transfer`.
Conventions, and the numbers for the thesis wave:
:mod:`fslab.reconstruct.models2d`.

Crest/trough criterion (sec. 5.4, eqs. 5.4–5.7)
-----------------------------------------------
Symmetric paraxial cameras view the apex x = 0 of a triangular crest
h = h_p + A − s|x| or trough h = h_p − A + s|x| (s = tan θ = A/L_λ, L_λ = λ/4).
Camera 1 crosses the facet at x_a with medium ray φ_a = θ + asin(k sin(α − θ))
(crest) or φ_b = −θ + asin(k sin(α + θ)) (trough):

    x_a = (h_p + A)/(cot φ_a + s),   x_b = (h_p − A)/(cot φ_b − s),
    dz = z(x) − x cot α   at x_a, x_b           (eqs. 5.4–5.7)

Reversal when dz_trough > dz_crest.  To first order in A the height ratio is
1 − h_p (tan i_r − f̃/g)/L_λ ≈ 1 − h_p /(α L_λ), i.e. reversal for
h_p > ≈ α λ/4 (0.86 mm for λ = 20 mm, 10°): a triangle wave keeps its full
slope up to the apex, so this criterion is far more pessimistic than the
cosine one (3.9 mm with reference sampling).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fslab.reconstruct.models2d._base import (
    _REGISTER_ITER,
    ComplexArray,
    FloatArray,
    HeightFn,
    _angles_rad,
    _distance_mm,
    _index_ratio,
)
from fslab.reconstruct.models2d.planes import _factors_arrays
from fslab.reconstruct.models2d.settings import (
    _SAMPLE_W,
    Estimator,
    Orientation,
    SamplePosition,
)
from fslab.reconstruct.models2d.trace import (
    _flat_coeffs,
    _intersect,
    _pseudo_vector,
    _ray_ux,
    _sampled_apparent,
)
from fslab.reconstruct.models2d.transfer import transfer_dz
from fslab.validate import choice, integer, real, real_array

__all__ = ["CrestTrough", "amplitude_ratio_exact", "crest_trough_dz", "reversal_mean_height_mm"]



@dataclass(frozen=True)
class CrestTrough:
    """dz at the apex of a triangular crest and trough (thesis sec. 5.4, eqs. 5.4–5.7).

    Parameters
    ----------
    dz_crest_mm, dz_trough_mm : ndarray
        dz_a, dz_b, mm.
    height_ratio : ndarray
        (h_dz(crest) − h_dz(trough)) / (2A), heights from eq. 4.6 inverted:
        1 is exact, < 0 an amplitude reversal.
    on_facet : ndarray of bool
        False where the ray crosses beyond the facet (x > λ/4): the model's
        triangle then does not describe the ray.
    """

    dz_crest_mm: FloatArray
    dz_trough_mm: FloatArray
    height_ratio: FloatArray
    on_facet: NDArray[np.bool_]

    def __post_init__(self) -> None:
        shapes = {np.shape(v) for v in (self.dz_crest_mm, self.dz_trough_mm,
                                        self.height_ratio, self.on_facet)}
        if len(shapes) != 1:
            raise ValueError(f"CrestTrough fields shapes {sorted(shapes)}: must all be equal")

    @property
    def reversed(self) -> NDArray[np.bool_]:
        """True where the trough reads higher than the crest (dz_b > dz_a)."""
        return np.asarray(self.dz_trough_mm > self.dz_crest_mm)


def crest_trough_dz(
    mean_height_mm: ArrayLike,
    wavelength_mm: ArrayLike,
    amplitude_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
) -> CrestTrough:
    """The crest/trough amplitude-reversal criterion of thesis sec. 5.4 (paraxial, symmetric).

    Parameters
    ----------
    mean_height_mm : array_like
        h_p, mm.
    wavelength_mm : array_like
        λ, mm; the facet half-width is L_λ = λ/4 (thesis).
    amplitude_mm : array_like
        A, mm, 0 < A < h_p; facet slope tan θ = A/L_λ = 4A/λ (triangle wave of
        the same amplitude and wavelength; the thesis used θ = 2°, 8°).
    alpha_deg : array_like
        Symmetric camera angle α, degrees.
    n2, n1 : float
        Indices.

    Returns
    -------
    CrestTrough
        Eqs. 5.4, 5.6 and corrected 5.5, 5.7 (module notes); first order in A:
        height_ratio ≈ 1 − h_p (tan i_r − f̃/g)/L_λ ≈ 1 − h_p/(α L_λ).
    """
    k = _index_ratio(n1, n2)
    hp = real_array("mean_height_mm", mean_height_mm, unit="mm", gt=0)
    lam = real_array("wavelength_mm", wavelength_mm, unit="mm", gt=0)
    amp = real_array("amplitude_mm", amplitude_mm, unit="mm", gt=0)
    a = _angles_rad("alpha_deg", alpha_deg)
    if np.any(a <= 0):
        raise ValueError(f"alpha_deg={alpha_deg!r} is out of range: must be > 0 deg "
                         "(a symmetric pair ±α)")
    if np.any(amp >= hp):
        raise ValueError(f"amplitude_mm={amplitude_mm!r} is out of range: must be < "
                         f"mean_height_mm={mean_height_mm!r} mm")
    hp, lam, amp, a = np.broadcast_arrays(hp, lam, amp, a)
    ll = lam / 4.0
    s = amp / ll
    th = np.arctan(s)
    phi_a = th + np.arcsin(k * np.sin(a - th))   # i_r,a + θ
    phi_b = -th + np.arcsin(k * np.sin(a + th))  # i_r,b − θ
    xa = (hp + amp) / (1.0 / np.tan(phi_a) + s)  # eq. 5.4
    xb = (hp - amp) / (1.0 / np.tan(phi_b) - s)  # eq. 5.5, corrected
    dza = hp + amp - s * xa - xa / np.tan(a)     # eq. 5.6
    dzb = hp - amp + s * xb - xb / np.tan(a)     # eq. 5.7
    cz = (np.tan(a) - np.tan(np.arcsin(k * np.sin(a)))) / np.tan(a)
    ratio = (dza - dzb) / (2.0 * amp * cz)
    return CrestTrough(dza, dzb, ratio, (xa <= ll) & (xb <= ll))


def reversal_mean_height_mm(
    wavelength_mm: float,
    alpha_deg: float,
    n2: float,
    *,
    n1: float = 1.0,
    model: Literal["cosine", "triangle"] = "cosine",
    sample_position: SamplePosition = "midpoint",
    amplitude_mm: float = 0.5,
    max_height_mm: float | None = None,
) -> float:
    """Smallest mean height h_p at which the dz estimator reverses the amplitude.

    Parameters
    ----------
    wavelength_mm : float
        λ, mm.
    alpha_deg : float
        Symmetric camera angle, degrees, > 0.
    n2, n1 : float
        Indices.
    model : {"cosine", "triangle"}
        ``"cosine"``: first zero of Re G_dz (:func:`transfer_dz`, with
        ``sample_position``); ``"triangle"``: zero of the sec. 5.4 crest/trough
        ratio (:func:`crest_trough_dz`, reference sampling, ``amplitude_mm``).
    max_height_mm : float, optional
        Search up to this h_p (default 5 λ).

    Returns
    -------
    float
        h_p, mm (NaN if none below ``max_height_mm``).
    """
    choice("model", model, ("cosine", "triangle"))
    real("wavelength_mm", wavelength_mm, unit="mm", gt=0)
    top = 5.0 * wavelength_mm if max_height_mm is None else max_height_mm
    real("max_height_mm", top, unit="mm", gt=0)
    kap = 2.0 * math.pi / wavelength_mm

    def ratio(hp: FloatArray) -> FloatArray:
        if model == "cosine":
            return transfer_dz(kap, hp, alpha_deg, n2, n1=n1, sample_position=sample_position).real
        hh = np.maximum(hp, 1.0001 * amplitude_mm)
        return crest_trough_dz(hh, wavelength_mm, amplitude_mm, alpha_deg, n2, n1=n1).height_ratio

    lo_h = 1.0001 * amplitude_mm if model == "triangle" else 1e-6 * wavelength_mm
    grid = np.geomspace(lo_h, top, 2000)
    r = ratio(grid)
    idx = np.flatnonzero((r[:-1] > 0) & (r[1:] <= 0))
    if not idx.size:
        return math.nan
    lo, hi = float(grid[idx[0]]), float(grid[idx[0] + 1])
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if float(ratio(np.asarray(mid))) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- exact OrX / OrY


def _ory_landing(
    angle: FloatArray,
    distance: float,
    xa: FloatArray,
    ya: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
) -> tuple[FloatArray, FloatArray]:
    """3-D trace for a surface h(y) and a camera in the x–z plane (at y = 0)."""
    if math.isinf(distance):
        vx = np.tan(angle) + 0.0 * xa
        vy = 0.0 * ya
    else:
        cz = distance * np.cos(angle)
        vx = (distance * np.sin(angle) - xa) / cz
        vy = -ya / cz
    _, zc = _intersect(ya, vy, height, slope, zmin, zmax)
    xc, yc = xa + vx * zc, ya + vy * zc
    s = slope(yc)
    nd = np.sqrt(1.0 + vx * vx + vy * vy)
    dx, dy, dz = -vx / nd, -vy / nd, -1.0 / nd
    nn = np.sqrt(1.0 + s * s)
    ny, nz = -s / nn, 1.0 / nn
    cos_i = -(dy * ny + dz * nz)
    cos_t = np.sqrt(1.0 - k * k * (1.0 - cos_i * cos_i))
    tx = k * dx
    ty = k * dy + (k * cos_i - cos_t) * ny
    tz = k * dz + (k * cos_i - cos_t) * nz
    f = zc / -tz
    return xc + tx * f, yc + ty * f


def _ory_sampled_delta(
    angle: FloatArray,
    distance: float,
    ys: FloatArray,
    height: HeightFn,
    slope: HeightFn,
    zmin: FloatArray | float,
    zmax: FloatArray | float,
    k: float,
    w: float,
) -> tuple[FloatArray, FloatArray]:
    """(δx, δy) sampled at (0, ys) with sample position weight w: Newton, FD Jacobian."""
    zmid = 0.5 * (np.asarray(zmin) + np.asarray(zmax))
    _t, g, _f, _tr = _flat_coeffs(np.asarray(angle), k)
    shape = np.broadcast(ys, g, zmid).shape
    xa = np.broadcast_to(-(1.0 - w) * zmid * g, shape).copy()
    ya = np.broadcast_to(ys, shape).copy()
    eps = 1e-5
    for _ in range(40):
        lx, ly = _ory_landing(angle, distance, xa, ya, height, slope, zmin, zmax, k)
        rx, ry = w * xa + (1 - w) * lx, w * ya + (1 - w) * ly - ys
        lxx, lyx = _ory_landing(angle, distance, xa + eps, ya, height, slope, zmin, zmax, k)
        lxy, lyy = _ory_landing(angle, distance, xa, ya + eps, height, slope, zmin, zmax, k)
        j11 = w + (1 - w) * (lxx - lx) / eps
        j21 = (1 - w) * (lyx - ly) / eps
        j12 = (1 - w) * (lxy - lx) / eps
        j22 = w + (1 - w) * (lyy - ly) / eps
        det = j11 * j22 - j12 * j21
        sx = (j22 * rx - j12 * ry) / det
        sy = (j11 * ry - j21 * rx) / det
        xa, ya = xa - sx, ya - sy
        if float(np.max(np.abs(sx) + np.abs(sy))) < 1e-12:
            break
    lx, ly = _ory_landing(angle, distance, xa, ya, height, slope, zmin, zmax, k)
    return xa - lx, ya - ly


def _fit_harmonic(
    x: FloatArray, y: FloatArray, kap: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Least squares y ≈ c0 + c1 x + cc cos κx + cs sin κx + (second harmonic) along the last
    axis; returns (c0, cc, cs).  The linear term absorbs the perspective trend of asymmetric
    pairs; the second harmonic (the O(A²) part) must be in the basis so it does not leak
    into the linear term and from there into the fundamental."""
    c, s = np.cos(kap * x), np.sin(kap * x)
    c2, s2 = 2.0 * c * c - 1.0, 2.0 * s * c
    one = np.ones_like(c)
    basis = np.stack(np.broadcast_arrays(one, x, c, s, c2, s2), axis=-1)  # (..., n, 6)
    ata = np.einsum("...ni,...nj->...ij", basis, basis)
    aty = np.einsum("...ni,...n->...i", basis, y)
    coef = np.linalg.solve(ata, aty[..., None])[..., 0]
    return coef[..., 0], coef[..., 2], coef[..., 3]


def amplitude_ratio_exact(
    mean_height_mm: ArrayLike,
    amplitude_mm: ArrayLike,
    wavelength_mm: ArrayLike,
    alpha_deg: ArrayLike,
    n2: float,
    *,
    n1: float = 1.0,
    estimator: Estimator = "dz",
    orientation: Orientation = "OrX",
    alpha2_deg: ArrayLike | None = None,
    distance_mm: float = 1600.0,
    sample_position: SamplePosition = "midpoint",
    register: bool = False,
    mean_height_known: bool = False,
    n_wavelengths: int = 2,
    points_per_wavelength: int = 48,
) -> ComplexArray:
    """Reconstructed/true amplitude of a cosine wave, from the exact ray trace (vectorised).

    Traces h = h_p + A cos κx (OrX; OrY: h = h_p + A cos κy, 3-D trace of the
    in-plane cameras) for both cameras at n_wavelengths × points_per_wavelength
    sample positions, forms the exact pseudo vectors, converts them to a
    height and fits the fundamental harmonic.

    Parameters
    ----------
    mean_height_mm, amplitude_mm, wavelength_mm, alpha_deg : array_like
        h_p (mm), A (mm, 0 < A < h_p), λ (mm), camera 1 angle α (degrees, > 0
        toward +x); broadcast together to the output shape.
    n2 : float
        Index below the interface.
    n1 : float, optional
        Index above (1.0).
    estimator : {"dz", "slope"}
        ``"dz"``: h = dz / c_z (eq. 4.6 inverted); ``"slope"``: the slope
        from (dx, dz) (:func:`slope_from_pseudo_vector`, OrY: from dy), with
        h̄ = mean of the dz estimate, integrated (fundamental harmonic of the
        slope integrated analytically).
    orientation : {"OrX", "OrY"}
        Wave crests parallel to y (OrX, slope in the camera plane) or to x.
    alpha2_deg : array_like, optional
        Camera 2 angle (default −α).
    distance_mm : float
        Pinhole distance H, mm (``inf``: parallel projection).
    sample_position : {"reference", "midpoint", "measurement"}
        Where each camera's displacement is reported (PIV convention).
    register : bool
        Take camera c's displacement where its ray crosses the mean interface
        z = h̄ at x (d_c from the flat model at h̄, finite H included) and invert
        the local first-order response δ'_c = −g_c h' + h̄ f̃_c s (local view
        angles) for the height and slope perturbations.
    mean_height_known : bool
        With ``register``: use the true h_p as h̄ (e.g. from a flat reference or
        the liquid volume) instead of the data's own mean, which carries an
        O(A²) bias that the dz estimator's gain amplifies.
    n_wavelengths, points_per_wavelength : int
        Sampling (the fit uses whole wavelengths centred on x = 0, a crest).

    Returns
    -------
    ndarray of complex, broadcast shape
        Ratio R such that the reconstructed perturbation is Re(R A e^{iκx}):
        Re R is the signed amplitude ratio (< 0: reversal), Im R the quadrature.
        Compare with :func:`transfer_dz` / :func:`transfer_slope`.
    """
    choice("estimator", estimator, ("dz", "slope"))
    choice("orientation", orientation, ("OrX", "OrY"))
    choice("sample_position", sample_position, tuple(_SAMPLE_W))
    k = _index_ratio(n1, n2)
    dist = _distance_mm("distance_mm", distance_mm)
    integer("n_wavelengths", n_wavelengths, ge=1)
    integer("points_per_wavelength", points_per_wavelength, ge=8)
    hp = real_array("mean_height_mm", mean_height_mm, unit="mm", gt=0)
    amp = real_array("amplitude_mm", amplitude_mm, unit="mm", gt=0)
    lam = real_array("wavelength_mm", wavelength_mm, unit="mm", gt=0)
    a1 = _angles_rad("alpha_deg", alpha_deg)
    a2 = -a1 if alpha2_deg is None else _angles_rad("alpha2_deg", alpha2_deg)
    if np.any(amp >= hp):
        raise ValueError(f"amplitude_mm={amplitude_mm!r} is out of range: must be < "
                         f"mean_height_mm={mean_height_mm!r} mm")
    if np.any(a1 == a2):
        raise ValueError(f"alpha2_deg={alpha2_deg!r} is out of range: must differ from "
                         f"alpha_deg={alpha_deg!r} deg (a stereo pair)")
    hp, amp, lam, a1, a2 = np.broadcast_arrays(hp, amp, lam, a1, a2)
    w = _SAMPLE_W[sample_position]
    n = n_wavelengths * points_per_wavelength
    u = (np.arange(n) + 0.5) / points_per_wavelength - 0.5 * n_wavelengths
    hp_, amp_, lam_ = hp[..., None], amp[..., None], lam[..., None]
    a1_, a2_ = a1[..., None], a2[..., None]
    kap = 2.0 * np.pi / lam_
    x = lam_ * u  # (..., n)
    zmin, zmax = hp_ - amp_, hp_ + amp_

    def height(xx: FloatArray) -> FloatArray:
        return hp_ + amp_ * np.cos(kap * xx)

    def slope(xx: FloatArray) -> FloatArray:
        return -amp_ * kap * np.sin(kap * xx)

    cz, cx, fx, fz, fy = (v[..., None] for v in _factors_arrays(a1, a2, k, w, register))
    # the surface point under a pattern-plane point x is at x (1 - h/C_z) (+ offsets): fit the
    # pattern-plane profile with the correspondingly stretched wavenumber
    inv_cz = 0.0 if math.isinf(dist) else 0.5 / (dist * np.cos(a1_)) + 0.5 / (dist * np.cos(a2_))

    if orientation == "OrY":
        d1x, d1y = _ory_sampled_delta(a1_, dist, x, height, slope, zmin, zmax, k, w)
        d2x, d2y = _ory_sampled_delta(a2_, dist, x, height, slope, zmin, zmax, k, w)
        _dx, dz = _pseudo_vector(np.zeros_like(x), d1x, d2x, a1_, a2_, dist, dist, "exact", w)
        h_dz = dz / cz
        hbar = np.mean(h_dz, axis=-1, keepdims=True)
        kfit = kap * (1.0 - hbar * inv_cz)
        if estimator == "dz":
            _c0, cc, cs = _fit_harmonic(x, h_dz, kfit)
        else:
            s_est = 0.5 * (d1y + d2y) / (hbar * fy)
            _c0, bc, bs = _fit_harmonic(x, s_est, kfit)
            cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
        return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]

    def delta(angle: FloatArray, xs: FloatArray, hf: HeightFn, sf: HeightFn,
              lo: FloatArray, hi: FloatArray) -> FloatArray:
        xa, xp = _sampled_apparent(angle, dist, xs, hf, sf, lo, hi, k, w)
        return xa - xp

    d1 = delta(a1_, x, height, slope, zmin, zmax)
    d2 = delta(a2_, x, height, slope, zmin, zmax)
    dx, dz = _pseudo_vector(x, d1, d2, a1_, a2_, dist, dist, "exact", w)
    hbar = np.mean(dz / cz, axis=-1, keepdims=True)
    if register:
        # take camera c's displacement at the sample point whose measurement ray crosses the
        # mean interface z = h̄ at x (flat model at h̄, finite H), subtract the flat-h̄
        # displacement there, and invert the local first-order response
        # δ'_c = −g_c h' + h̄ f̃_c s (local view angles from (x, h̄) to each pinhole).
        def hflat(xx: FloatArray) -> FloatArray:
            return hbar + 0.0 * xx

        def sflat(xx: FloatArray) -> FloatArray:
            return 0.0 * xx

        def registered(hb: FloatArray) -> tuple[FloatArray, FloatArray]:
            per, gl, fl = [], [], []
            for ang in (a1_, a2_):
                _t, _g, _f, tr = _flat_coeffs(ang, k)
                xs = x - hb * ((1.0 - w) * tr + w * np.tan(ang))
                for _ in range(4 if not math.isinf(dist) else 0):
                    xa, _xp = _sampled_apparent(ang, dist, xs, hflat, sflat, hb, hb, k, w)
                    xs = xs + (x - xa - hb * _ray_ux(ang, dist, xa))
                per.append(delta(ang, xs, height, slope, zmin, zmax)
                           - delta(ang, xs, hflat, sflat, hb, hb))
                if math.isinf(dist):
                    loc = ang + 0.0 * x
                else:
                    loc = np.arctan((dist * np.sin(ang) - x) / (dist * np.cos(ang) - hb))
                _t, g_loc, f_loc, _tr = _flat_coeffs(loc, k)
                gl.append(g_loc)
                fl.append(f_loc)
            det = gl[0] * fl[1] - gl[1] * fl[0]
            h_reg = hb + (fl[0] * per[1] - fl[1] * per[0]) / det
            return h_reg, (gl[1] * per[0] - gl[0] * per[1]) / (-hb * det)

        if mean_height_known:
            hbar = hp_ + 0.0 * hbar
        else:  # h̄ consistent with the registered estimate (finite H): a fixed point
            for _ in range(_REGISTER_ITER):
                hp_est, s_reg = registered(hbar)
                hnew = np.mean(hp_est, axis=-1, keepdims=True)
                done = float(np.max(np.abs(hnew - hbar))) < 1e-10
                hbar = hnew
                if done:
                    break
        hp_est, s_reg = registered(hbar)
        if estimator == "slope":
            _c0, bc, bs = _fit_harmonic(x, s_reg, kap)
            cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
        else:
            _c0, cc, cs = _fit_harmonic(x, hp_est, kap)
        return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]
    hp_est = dz / cz
    kfit = kap * (1.0 - hbar * inv_cz)
    if estimator == "dz":
        _c0, cc, cs = _fit_harmonic(x, hp_est, kfit)
    else:
        s_est = (cz * dx - cx * dz) / (hbar * (cz * fx - cx * fz))
        _c0, bc, bs = _fit_harmonic(x, s_est, kfit)
        cc, cs = -bs / kap[..., 0], bc / kap[..., 0]
    return np.asarray((cc - 1j * cs) / amp, np.complex128)[()]
