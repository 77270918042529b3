"""Least-squares wave fits of height profiles and maps.

Used by the scores of :mod:`fslab.reconstruct.metrics`.  Conventions:

* Sinusoid: h(s) = mean + A cos(2π s / λ + φ), A ≥ 0, φ in (−π, π].
* Circular wave: h = mean + A cos(2π r / λ + φ), r the distance to the
  centre (x_c, y_c).
* Plane wave: h = mean + A cos(2π (x cos θ + y sin θ) / λ + φ), θ the
  direction of the wave vector (0: crests parallel to y), in [0°, 180°).

>>> import numpy as np
>>> s = np.linspace(0.0, 60.0, 121)
>>> fit = fit_sinusoid(s, 20.0 + 0.5 * np.cos(2 * np.pi * s / 25.0 + 0.3))
>>> round(fit.amplitude_mm, 6), round(fit.wavelength_mm, 6), round(fit.phase_rad, 6)
(0.5, 25.0, 0.3)
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from fslab import validate as v
from fslab.rundir.scores import CircularWaveFit, PlaneWaveFit, SinusoidFit

__all__ = [
    "CircularWaveFit",
    "PlaneWaveFit",
    "SinusoidFit",
    "fit_circular_wave",
    "fit_plane_wave",
    "fit_sinusoid",
    "height_grid",
]

FloatArray = NDArray[np.float64]


def _linear_sinusoid(s: FloatArray, h: FloatArray, kappa: float) -> tuple[FloatArray, float]:
    """Best (mean, a, b) of mean + a cos κs + b sin κs and its residual sum of squares."""
    design = np.column_stack([np.ones_like(s), np.cos(kappa * s), np.sin(kappa * s)])
    coef, *_ = np.linalg.lstsq(design, h, rcond=None)
    res = h - design @ coef
    return coef, float(res @ res)


def _seed_wavenumber(s: FloatArray, h: FloatArray) -> float:
    """FFT peak of the (uniformly resampled, zero-padded) profile, refined by a scan."""
    order = np.argsort(s)
    s, h = s[order], h[order]
    n = s.size
    span = s[-1] - s[0]
    su = np.linspace(s[0], s[-1], n)
    hu = np.interp(su, s, h) - h.mean()
    hu = hu * np.hanning(n)
    pad = 16 * max(n, 64)
    spec = np.abs(np.fft.rfft(hu, pad))
    freqs = np.fft.rfftfreq(pad, d=span / (n - 1))
    # Ignore wavelengths longer than twice the record (no usable period).
    spec[freqs < 0.5 / span] = 0.0
    f0 = freqs[int(np.argmax(spec))]
    kappas = 2 * np.pi * np.linspace(0.7 * f0, 1.3 * f0, 121) if f0 > 0 else np.array([])
    if kappas.size == 0:
        return float(2 * np.pi / span)
    rss = [_linear_sinusoid(s, h, k)[1] for k in kappas]
    return float(kappas[int(np.argmin(rss))])


def _wrap(phase: float) -> float:
    w = math.remainder(phase, 2 * math.pi)
    return math.pi if w == -math.pi else w


def fit_sinusoid(
    s_mm: ArrayLike,
    h_mm: ArrayLike,
    *,
    wavelength_guess_mm: float | None = None,
) -> SinusoidFit:
    """Fit h(s) = mean + A cos(2π s/λ + φ) by nonlinear least squares.

    Seeded from the FFT peak of the profile (or ``wavelength_guess_mm``),
    the linear coefficients at that wavelength, then refined with
    :func:`scipy.optimize.least_squares` over (mean, a, b, κ) with
    a cos κs + b sin κs = A cos(κs + φ).

    Parameters
    ----------
    s_mm : array_like, shape (n,)
        Positions along the profile, mm (any order; need not be uniform).
    h_mm : array_like, shape (n,)
        Heights, mm; NaNs are ignored.
    wavelength_guess_mm : float, optional
        Starting wavelength, mm; default from the FFT peak.

    Returns
    -------
    SinusoidFit

    Raises
    ------
    ValueError
        Fewer than 5 finite samples, or mismatched shapes.
    """
    s = np.asarray(s_mm, dtype=np.float64).ravel()
    h = np.asarray(h_mm, dtype=np.float64).ravel()
    if s.shape != h.shape:
        raise ValueError(f"s_mm shape {s.shape} and h_mm shape {h.shape}: must match")
    ok = np.isfinite(s) & np.isfinite(h)
    s, h = s[ok], h[ok]
    if s.size < 5:
        raise ValueError(f"fit_sinusoid: {s.size} finite samples, need at least 5")
    if wavelength_guess_mm is not None:
        wavelength_guess_mm = v.real("wavelength_guess_mm", wavelength_guess_mm, unit="mm", gt=0)
        kappa0 = 2 * np.pi / wavelength_guess_mm
    else:
        kappa0 = _seed_wavenumber(s, h)
    coef0, _ = _linear_sinusoid(s, h, kappa0)
    s_ref = 0.5 * (s.min() + s.max())  # centre the phase for conditioning
    sc = s - s_ref
    # re-express (a, b) about s_ref
    a0 = coef0[1] * np.cos(kappa0 * s_ref) + coef0[2] * np.sin(kappa0 * s_ref)
    b0 = -coef0[1] * np.sin(kappa0 * s_ref) + coef0[2] * np.cos(kappa0 * s_ref)

    def resid(p: FloatArray) -> FloatArray:
        out = p[0] + p[1] * np.cos(p[3] * sc) + p[2] * np.sin(p[3] * sc) - h
        return np.asarray(out, dtype=np.float64)

    sol = least_squares(
        resid, np.array([coef0[0], a0, b0, kappa0]), method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14
    )
    mean, a, b, kappa = (float(v) for v in sol.x)
    if kappa < 0:
        kappa, b = -kappa, -b
    amplitude = math.hypot(a, b)
    # a cos κs' + b sin κs' = A cos(κ s' − atan2(b, a)),  s' = s − s_ref
    phase = _wrap(-math.atan2(b, a) - kappa * s_ref)
    rms = float(np.sqrt(np.mean(resid(sol.x) ** 2)))
    return SinusoidFit(mean, amplitude, 2 * np.pi / kappa, phase, rms, int(s.size))


def _radial_centre(x: FloatArray, y: FloatArray, h: FloatArray) -> tuple[float, float]:
    """Point nearest (least squares) to all lines through the nodes along ∇h."""
    if h.shape[0] < 3 or h.shape[1] < 3:
        return float(np.nanmean(x)), float(np.nanmean(y))
    hx = np.gradient(h, axis=1) / np.gradient(x, axis=1)
    hy = np.gradient(h, axis=0) / np.gradient(y, axis=0)
    w = hx**2 + hy**2
    ok = np.isfinite(w) & (w > 0)
    if ok.sum() < 2:
        return float(np.nanmean(x)), float(np.nanmean(y))
    gx, gy, wv = hx[ok], hy[ok], w[ok]
    ux, uy = gx / np.sqrt(wv), gy / np.sqrt(wv)
    # (I − u uᵀ) projector per node; Σ w P c = Σ w P p
    pxx, pxy, pyy = 1 - ux * ux, -ux * uy, 1 - uy * uy
    a = np.array([[np.sum(wv * pxx), np.sum(wv * pxy)], [np.sum(wv * pxy), np.sum(wv * pyy)]])
    px, py = x[ok], y[ok]
    b = np.array([np.sum(wv * (pxx * px + pxy * py)), np.sum(wv * (pxy * px + pyy * py))])
    try:
        c = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return float(np.nanmean(x)), float(np.nanmean(y))
    return float(c[0]), float(c[1])


def fit_circular_wave(
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    h_mm: ArrayLike,
    *,
    center_guess_mm: tuple[float, float] | None = None,
    wavelength_guess_mm: float | None = None,
) -> CircularWaveFit:
    """Fit a circular wave h = mean + A cos(2π r/λ + φ), r = |(x, y) − centre|.

    Parameters
    ----------
    x_mm : array_like, shape (nx,) or (ny, nx)
    y_mm : array_like, shape (ny,) or (ny, nx)
        Node coordinates (1-D axes are meshed), mm.
    h_mm : array_like, shape (ny, nx)
        Heights, mm; NaNs are ignored.
    center_guess_mm : (x, y), optional
        Starting centre, mm; default the least-squares intersection of the
        lines through every node along its height gradient (radial for a
        circular wave), weighted by the squared gradient.
    wavelength_guess_mm : float, optional
        Starting wavelength; default from a sinusoid fit of the radial profile.

    Returns
    -------
    CircularWaveFit
    """
    h = np.asarray(h_mm, dtype=np.float64)
    xa, ya = np.asarray(x_mm, dtype=np.float64), np.asarray(y_mm, dtype=np.float64)
    if xa.ndim == 1 and ya.ndim == 1:
        xa, ya = np.meshgrid(xa, ya)
    if xa.shape != h.shape or ya.shape != h.shape:
        raise ValueError(
            f"x_mm {xa.shape}, y_mm {ya.shape}, h_mm {h.shape}: need 1-D axes (nx,), (ny,) "
            "or arrays of the height's shape"
        )
    ok = np.isfinite(h) & np.isfinite(xa) & np.isfinite(ya)
    x, y, hv = xa[ok], ya[ok], h[ok]
    if hv.size < 8:
        raise ValueError(f"fit_circular_wave: {hv.size} finite samples, need at least 8")
    if center_guess_mm is None:
        xc0, yc0 = _radial_centre(xa, ya, h)
    else:
        xc0, yc0 = (float(v) for v in center_guess_mm)
    r0 = np.hypot(x - xc0, y - yc0)
    if wavelength_guess_mm is None:
        radial = fit_sinusoid(r0, hv)
        kappa0 = 2 * np.pi / radial.wavelength_mm
    else:
        kappa0 = 2 * np.pi / wavelength_guess_mm
    coef0, _ = _linear_sinusoid(r0, hv, kappa0)

    def resid(p: FloatArray) -> FloatArray:
        r = np.hypot(x - p[4], y - p[5])
        out = p[0] + p[1] * np.cos(p[3] * r) + p[2] * np.sin(p[3] * r) - hv
        return np.asarray(out, dtype=np.float64)

    p0 = np.array([coef0[0], coef0[1], coef0[2], kappa0, xc0, yc0])
    sol = least_squares(resid, p0, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    mean, a, b, kappa, xc, yc = (float(v) for v in sol.x)
    if kappa < 0:
        kappa, b = -kappa, -b
    rms = float(np.sqrt(np.mean(resid(sol.x) ** 2)))
    return CircularWaveFit(
        mean,
        math.hypot(a, b),
        2 * np.pi / kappa,
        _wrap(-math.atan2(b, a)),
        xc,
        yc,
        rms,
        int(hv.size),
    )


def height_grid(h_mm: ArrayLike, x_mm: ArrayLike, y_mm: ArrayLike
                ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A height map and its grid as float arrays, checked: ``h[i, j]`` at ``(x[j], y[i])``.

    Raises
    ------
    ValueError
        Unless ``h`` is (ny, nx), ``x`` (nx,) and ``y`` (ny,).
    """
    h = np.asarray(h_mm, dtype=np.float64)
    x = np.asarray(x_mm, dtype=np.float64)
    y = np.asarray(y_mm, dtype=np.float64)
    if h.ndim != 2 or x.shape != (h.shape[1],) or y.shape != (h.shape[0],):
        raise ValueError(
            f"h_mm {h.shape}, x_mm {x.shape}, y_mm {y.shape}: need h (ny, nx), x (nx,), y (ny,)"
        )
    return h, x, y


def _seed_wavevector(x: FloatArray, y: FloatArray, h: FloatArray) -> tuple[float, float]:
    """Wave vector (k_x, k_y) of the 2-D FFT peak of the NaN-filled, windowed map."""
    hz = np.where(np.isfinite(h), h - np.nanmean(h), 0.0)
    hz = hz * np.outer(np.hanning(h.shape[0]), np.hanning(h.shape[1]))
    dx = float(np.mean(np.diff(x)))
    dy = float(np.mean(np.diff(y)))
    pad = (8 * max(h.shape[0], 32), 8 * max(h.shape[1], 32))
    spec = np.abs(np.fft.rfft2(hz, pad))
    fy = np.fft.fftfreq(pad[0], d=dy)
    fx = np.fft.rfftfreq(pad[1], d=dx)
    # Ignore wavelengths longer than twice the record (no usable period).
    span = min(abs(x[-1] - x[0]), abs(y[-1] - y[0]))
    spec[np.hypot(*np.meshgrid(fx, fy)) < 0.5 / span] = 0.0
    i, j = np.unravel_index(int(np.argmax(spec)), spec.shape)
    return float(2 * np.pi * fx[j]), float(2 * np.pi * fy[i])


def fit_plane_wave(
    x_mm: ArrayLike,
    y_mm: ArrayLike,
    h_mm: ArrayLike,
    *,
    wavelength_guess_mm: float | None = None,
    orientation_guess_deg: float | None = None,
) -> PlaneWaveFit:
    """Fit a plane wave h = mean + A cos(2π (x cos θ + y sin θ)/λ + φ) to a height map.

    The score of a cosine wave at an oblique orientation: a section or a mean
    profile along x or y sees the projected wavelength, and a mean over
    sections at different phases averages the wave away.

    Parameters
    ----------
    x_mm : array_like, shape (nx,)
    y_mm : array_like, shape (ny,)
        Uniform node axes, mm.
    h_mm : array_like, shape (ny, nx)
        Heights, mm; NaNs are ignored.
    wavelength_guess_mm, orientation_guess_deg : float, optional
        Starting wave; both or neither (default: the 2-D FFT peak of the map).

    Returns
    -------
    PlaneWaveFit

    Raises
    ------
    ValueError
        Fewer than 8 finite nodes, mismatched shapes, or only one of the guesses.

    Examples
    --------
    >>> x = np.linspace(-30.0, 30.0, 61); y = np.linspace(-20.0, 20.0, 41)
    >>> xx, yy = np.meshgrid(x, y)
    >>> h = 5.0 + 0.2 * np.cos(2 * np.pi * (xx + yy) / np.sqrt(2) / 12.0 + 1.0)
    >>> f = fit_plane_wave(x, y, h)
    >>> round(f.amplitude_mm, 9), round(f.wavelength_mm, 9), round(f.orientation_deg, 6)
    (0.2, 12.0, 45.0)
    """
    h, x, y = height_grid(h_mm, x_mm, y_mm)
    if (wavelength_guess_mm is None) != (orientation_guess_deg is None):
        raise ValueError("fit_plane_wave: give both wavelength_guess_mm and "
                         "orientation_guess_deg, or neither")
    xx, yy = np.meshgrid(x, y)
    ok = np.isfinite(h)
    if int(ok.sum()) < 8:
        raise ValueError(f"fit_plane_wave: {int(ok.sum())} finite samples, need at least 8")
    if wavelength_guess_mm is None or orientation_guess_deg is None:
        kx0, ky0 = _seed_wavevector(x, y, h)
    else:
        lam = v.real("wavelength_guess_mm", wavelength_guess_mm, unit="mm", gt=0)
        th = math.radians(v.real("orientation_guess_deg", orientation_guess_deg, unit="deg"))
        kx0, ky0 = 2 * np.pi / lam * math.cos(th), 2 * np.pi / lam * math.sin(th)
    # centre the coordinates for conditioning; the phase is moved back to the origin below
    x_ref, y_ref = float(xx[ok].mean()), float(yy[ok].mean())
    xc, yc, hv = xx[ok] - x_ref, yy[ok] - y_ref, h[ok]

    def design(kx: float, ky: float) -> FloatArray:
        ph = kx * xc + ky * yc
        return np.column_stack([np.ones_like(ph), np.cos(ph), np.sin(ph)])

    coef0 = np.linalg.lstsq(design(kx0, ky0), hv, rcond=None)[0]

    def resid(p: FloatArray) -> FloatArray:
        ph = p[3] * xc + p[4] * yc
        return np.asarray(p[0] + p[1] * np.cos(ph) + p[2] * np.sin(ph) - hv, dtype=np.float64)

    sol = least_squares(resid, np.array([*coef0, kx0, ky0]), method="lm", xtol=1e-14,
                        ftol=1e-14, gtol=1e-14)
    mean, a, b, kx, ky = (float(q) for q in sol.x)
    theta = math.atan2(ky, kx)
    if not 0.0 <= theta < math.pi:  # the same wave with k -> -k, phi -> -phi
        kx, ky, b = -kx, -ky, -b
        theta = math.atan2(ky, kx) % math.pi
    kappa = math.hypot(kx, ky)
    phase = _wrap(-math.atan2(b, a) - (kx * x_ref + ky * y_ref))
    rms = float(np.sqrt(np.mean(resid(sol.x) ** 2)))
    return PlaneWaveFit(mean, math.hypot(a, b), 2 * np.pi / kappa, math.degrees(theta), phase,
                        rms, int(hv.size))
