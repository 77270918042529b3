"""Fast checkerboard demodulation (FCD): per-pixel displacements from the phases of the two
carrier peaks of a periodic backdrop.

A checkerboard's image has, besides its mean, two independent carrier waves
``cos(k_i . r)``; seen through an interface that displaces it by ``u(r)``, the
measurement image is ``I(r) = I0(r - u(r))``. Each carrier's neighbourhood in Fourier
space, cut out with a band-pass of radius ``filter_radius |k_i|`` and transformed back,
is a complex signal whose phase is the carrier's: ``g_i(r) = g0_i(r - u(r))``. The phase
difference ``phi_i = arg g0_i(r) - arg g_i(r) = Phi0_i(r) - Phi0_i(r - u)`` is, to third
order in ``u``, the reference's local wavevector at the pair's midpoint dotted with the
displacement, ``k_i(r - u/2) . u``: two equations per pixel, solved for ``u``. A few FFTs
for a whole image (Wildeman, Exp. Fluids 59, 97, 2018).

Conventions (those of :mod:`fslab.reconstruct.piv` and the run's truth): pixel centres at
integer coordinates, ``u`` along columns (x) and ``v`` along rows (y), the displacement
``d = p - q`` from the reference point ``q`` to the measurement point ``p`` at which the
same backdrop point is seen, placed at the pair's midpoint ``(p + q) / 2``; the field is
returned on the pixel grid of those midpoints.

Where this differs from the published method and its MATLAB implementation (``fcd``,
which returns ``u`` at the measurement point, ``Idef = Iref(x - u, y - v)``, and solves with
one wavevector per carrier, found from the reference's spectrum):

- the wavevector is the reference's *local* one, the gradient of its demodulated phase,
  so that a tilted camera's perspective (a carrier whose period changes across the
  image) is no error;
- it is taken at the pair's midpoint, found by iteration (``iterations``): the
  correction for displacements that are not small against the period, exact to third
  order in ``u``;
- the field is resampled from the measurement points onto the midpoints' grid, the
  convention of this project's PIV and truth, so the engines compare pixel by pixel.

Both images are first normalised by their local mean and RMS contrast
(:func:`~fslab.reconstruct.displacements.flat_field`, over ``FLAT_FIELD_KERNELS``
band-pass kernels), so that the demodulation and every check below are blind to a gain
and an offset between them, global or smooth (a measurement half as bright, a
flickering backlight).

The band-pass radius is by default chosen from the carriers found
(:func:`auto_radius`): as wide as the two carriers' bands allow without overlapping.

Validity: a pixel is masked, not returned wrong, where

- a carrier's phase moved by more than ``max_period_fraction`` of a period
  (``|k_i . u| > 2 pi max_period_fraction``; a phase is known modulo a period, so a
  displacement near half a period is ambiguous) unless ``unwrap`` follows the phase
  across the image from where it is small;
- a carrier's modulation fell below ``min_modulation`` of the reference's, each
  relative to its image's own contrast (blur, a caustic, rays that cross);
- the measurement's local wavevector left the band-pass (``max_chirp`` of its radius):
  the backdrop is compressed or stretched too much, ``|grad u|`` approaching
  ``filter_radius``, the onset of crossing rays;
- its region of trusted pixels is cut off from the largest one (whose phases' whole
  turns nothing then fixes), or no region is large enough (``MIN_REGION``);
- the reference moved by the field does not match the measurement there
  (``max_residual``: rays that cross, a field finer than the band-pass resolves);
- it lies within a band-pass kernel of the image's edge or of a pixel the caller's
  ``mask`` excludes (the band-pass mixes a kernel's neighbourhood into each pixel, as a
  PIV window does: next to an excluded region, a slab's rim, it carries that region's
  displacement), or the mask excludes it.

Every region dropped is one warning line with its count and reason; the counts are
the result's ``masked``.

Pure numpy/scipy/OpenCV and scikit-image's phase unwrapping; no I/O.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt
from scipy import fft as sfft
from scipy import ndimage

from fslab import validate as v
from fslab.reconstruct.displacements import (
    CONVERGED_PX,
    DisplacementField,
    as_image,
    flat_field,
    grid_lines,
    image_pair,
    mismatch,
    on_grid,
    pixel_grid,
    remap,
    to_midpoints,
)

FloatArray = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
BoolArray = npt.NDArray[np.bool_]
Filter = Literal["tophat", "hann"]

__all__ = ["REASONS", "FCDResult", "FCDSettings", "auto_radius", "fcd", "find_carriers"]

#: Lowest carrier frequency searched, in cycles across the image's smaller side.
MIN_CYCLES = 4
#: Smallest share of the reference's contrast (power) a carrier peak must hold.
MIN_CARRIER_SHARE = 0.02
#: Both images fall to zero over this many band-pass kernels (2 pi / radius) at their
#: edges before the transform, so that a field that is not periodic across the image
#: does not ring into it (measured on a 256 px pair: 0.013 px RMS error without, 8e-4
#: with); the first kernel from each edge, where the taper leaves too little signal, is
#: masked.
TAPER_KERNELS = 3
#: Smallest share of the image a connected region of trusted pixels must cover for its
#: phases' whole turns to be fixed (its median displacement taken under half a period).
MIN_REGION = 0.25
#: Shortest checkerboard period (two squares, px) measured without a warning. A binary
#: checkerboard's third harmonic (3, 1) aliases to ``(3 f - 1, f)`` cycles/px, within
#: the other carrier's band-pass (radius ``0.5 sqrt(2) f``) for periods of 3.3-4.7 px; a
#: backdrop compressed by the interface reaches that from longer ones.
MIN_PERIOD_PX = 6.0
#: The widest band-pass radius, as a fraction of ``|k|``: a checkerboard's two carriers
#: lie ``sqrt(2) |k|`` apart, so bands of ``0.707 |k|`` touch.
MAX_RADIUS = 0.7
#: :func:`auto_radius` keeps this share of half the distance from a carrier to the
#: nearest other peak (the other carrier and both mirrors; the mean at ``|k|``), capped
#: at ``MAX_RADIUS``: for a checkerboard seen square-on, 0.7. Chosen on a family of
#: rendered checkerboard films (periods 6-12 px, ripples of 30 and 60 px, largest
#: displacements 0.1 and 0.25 of a period, measurement x0.5 and 8-bit; docs/engines.md):
#: 0.5 keeps too little of a ripple's sidebands and reads it low.
AUTO_RADIUS_SHARE = 0.99
#: The flat-field normalisation's RMS radius, in band-pass kernels: many periods, so
#: that the contrast the field itself changes within a kernel is not normalised away.
FLAT_FIELD_KERNELS = 4.0
#: Below this share of the pixels it could return (inside the edge margin and the mask)
#: FCD's warning names what keeps more: a wider band-pass, unwrapping, a mask.
LOW_VALID_SHARE = 0.5
#: The codes of the result's ``reason`` map, the first reason that applies to a pixel.
REASONS: tuple[str, ...] = ("valid", "mask", "edge", "modulation", "chirp", "cut_off",
                            "beyond_period", "unexplained", "resampling")


@dataclass(frozen=True)
class FCDSettings:
    """How FCD demodulates a pair (frozen, validated).

    Parameters
    ----------
    filter_radius : float or None
        Radius of each carrier's band-pass as a fraction of its ``|k|`` (0 < r <= 0.7;
        0.5 the published choice): the spatial resolution, about ``period / radius``.
        None (the default) chooses it from the carriers found (:func:`auto_radius`:
        0.7 for a checkerboard seen square-on).
    filter : {"tophat", "hann"}
        The band-pass's shape: a flat disc (the published one: no loss inside, rings
        outside) or a Hann taper to its edge (less ringing, a gentler cut).
    unwrap : bool
        Unwrap each phase across the image (scikit-image) instead of masking a phase
        beyond ``max_period_fraction``: for displacements larger than half a period
        that grow from where they are small.
    max_period_fraction : float
        Without ``unwrap``: the largest displacement along a carrier, as a fraction of
        its period, that is returned (0 < f < 0.5; beyond it a pixel is masked).
    min_modulation : float
        Smallest carrier amplitude of the measurement relative to the reference's
        (0 <= m < 1) that is trusted.
    max_chirp : float
        Largest offset of the measurement's local wavevector from the carrier, as a
        fraction of the band-pass radius (0 < c <= 1), that is trusted.
    max_residual : float
        Largest local RMS difference between the measurement and the reference moved
        by the field, over the pattern's local RMS contrast (0 < r <= 2), that is
        trusted: a field that does not explain the image (rays that cross, a field
        finer than the band-pass resolves) is masked.
    iterations : int
        Midpoint iterations (1..50): the wavevector at the pair's midpoint and the
        resampling onto the midpoints' grid.
    period_px : float or None
        The backdrop's expected period in pixels (along its squares' sides): the search
        for carriers keeps to 0.7..1.4 of it. None searches every frequency above
        ``MIN_CYCLES`` across the image.
    step_px : int or None
        Return every ``step_px``-th pixel's displacement along each axis (1..64); None:
        half the band-pass kernel ``2 pi / radius``, which the field does not vary
        within (every pixel is computed either way; the step keeps what the methods
        integrate to the resolution).
    """

    filter_radius: float | None = None
    filter: Filter = "tophat"
    unwrap: bool = False
    max_period_fraction: float = 0.4
    min_modulation: float = 0.5
    max_chirp: float = 0.8
    max_residual: float = 0.5
    iterations: int = 8
    period_px: float | None = None
    step_px: int | None = None

    def __post_init__(self) -> None:
        c = "fcd"
        if self.filter_radius is not None:
            v.store(self, "filter_radius", v.real(f"{c}.filter_radius", self.filter_radius,
                                                  gt=0, le=MAX_RADIUS))
        v.choice(f"{c}.filter", self.filter, ("tophat", "hann"))
        v.store(self, "unwrap", v.boolean(f"{c}.unwrap", self.unwrap))
        v.store(self, "max_period_fraction", v.real(
            f"{c}.max_period_fraction", self.max_period_fraction, gt=0, lt=0.5))
        v.store(self, "min_modulation", v.real(f"{c}.min_modulation", self.min_modulation,
                                               ge=0, lt=1))
        v.store(self, "max_chirp", v.real(f"{c}.max_chirp", self.max_chirp, gt=0, le=1))
        v.store(self, "max_residual", v.real(f"{c}.max_residual", self.max_residual, gt=0,
                                             le=2))
        v.store(self, "iterations", v.integer(f"{c}.iterations", self.iterations, ge=1,
                                              le=50))
        if self.step_px is not None:
            v.store(self, "step_px", v.integer(f"{c}.step_px", self.step_px, ge=1, le=64))
        if self.period_px is not None:
            v.store(self, "period_px", v.real(f"{c}.period_px", self.period_px, unit="px",
                                              ge=2.5, le=1e4))


@dataclass(frozen=True, kw_only=True)
class FCDResult(DisplacementField):
    """A per-pixel displacement field (arrays read-only).

    Attributes
    ----------
    x_px, y_px : (nx,), (ny,) float64
        Column and row coordinates of the grid (every ``step_px``-th pixel's centre).
    u_px, v_px : (ny, nx) float64
        Displacement along columns and rows (px), the midpoint convention ``d = p - q``;
        NaN where not valid.
    valid : (ny, nx) bool
    modulation : (ny, nx) float64
        The weaker carrier's amplitude in the measurement over the reference's (each
        image normalised by its local contrast).
    reason : (ny, nx) uint8
        Why a point is not valid: the index in ``REASONS`` of the first reason that
        applies (0: valid; "resampling": the midpoint's samples lean on a masked pixel).
    carriers : ((float, float), (float, float))
        The two carriers' wavevectors ``(kx, ky)`` (rad/px) found in the reference.
    kernel_px : float
        The band-pass kernel ``2 pi / radius`` of the shorter carrier (px): about the
        spatial resolution.
    filter_radius : float
        The band-pass radius used (a fraction of ``|k|``): the settings', or the one
        :func:`auto_radius` chose.
    period_px : float
        The backdrop's period along its squares' sides, from the shorter carrier (px).
    settings : FCDSettings
    masked : dict of str to int
        Pixels masked for each reason (``"beyond_period"``, ``"edge"``, ``"cut_off"``,
        ``"unexplained"``, ``"modulation"``, ``"chirp"``, ``"mask"``); a pixel may count
        under several. ``"edge"`` counts those within a band-pass kernel of the image's
        edge or of the caller's mask.
    """

    modulation: FloatArray
    reason: npt.NDArray[np.uint8]
    carriers: tuple[tuple[float, float], tuple[float, float]]
    kernel_px: float
    filter_radius: float
    period_px: float
    settings: FCDSettings

    @property
    def support_px(self) -> tuple[int, int]:
        """The band-pass kernel ``2 pi / radius`` of the shorter carrier, each way."""
        k = math.ceil(self.kernel_px)
        return (k, k)

    def quality_fields(self) -> dict[str, npt.NDArray[np.generic]]:
        """The carriers' modulation and why a point is masked (``REASONS``)."""
        return {"modulation": self.modulation, "reason": self.reason}


def _wavenumbers(shape: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
    """The FFT's angular wavenumbers (rad/px) along x (columns) and y (rows), unshifted."""
    ny, nx = shape
    return (np.asarray(2 * np.pi * np.fft.fftfreq(nx), dtype=np.float64),
            np.asarray(2 * np.pi * np.fft.fftfreq(ny), dtype=np.float64))


def find_carriers(reference: npt.ArrayLike, *, period_px: float | None = None
                  ) -> tuple[tuple[float, float], tuple[float, float]]:
    """The two strongest independent carrier peaks of a periodic backdrop's image.

    Parameters
    ----------
    reference : (ny, nx) array
        The reference image.
    period_px : float, optional
        Expected period along the squares' sides: keep to wavevectors of 0.7..1.4 times
        a checkerboard's ``2 pi sqrt(2) / period``.

    Returns
    -------
    ((kx1, ky1), (kx2, ky2))
        Wavevectors (rad/px, to the FFT's bin; demodulation refines them locally), the
        first the most nearly along +x, the second turned counter-clockwise from it
        (positive cross product).

    Raises
    ------
    ValueError
        If no two independent peaks stand out of the spectrum (one line).
    """
    img = as_image("fcd", "reference", reference, min_px=2 * MIN_CYCLES)
    ny, nx = img.shape
    w = np.outer(np.hanning(ny), np.hanning(nx)).astype(np.float32)
    spec = np.abs(sfft.fft2((img - img.mean(dtype=np.float64)).astype(np.float32) * w,
                            workers=-1)).astype(np.float64) ** 2  # power
    total = float(spec.sum())
    kx, ky = _wavenumbers((ny, nx))
    kk = np.hypot(kx[None, :], ky[:, None])
    lo = 2 * np.pi * MIN_CYCLES / min(nx, ny)
    hi = np.inf
    if period_px is not None:
        k0 = 2 * np.pi * math.sqrt(2) / period_px
        lo, hi = max(lo, 0.7 * k0), 1.4 * k0
    spec[(kk < lo) | (kk > hi)] = 0.0
    peaks: list[tuple[float, float]] = []
    for _ in range(2):
        j = int(np.argmax(spec))
        iy, ix = divmod(j, nx)
        # a carrier holds a good share of the image's contrast (a checkerboard's four
        # fundamental peaks two thirds of it); a random texture's strongest bin, a
        # vanishing one
        near = spec[np.ix_([(iy + d) % ny for d in (-1, 0, 1)],
                           [(ix + d) % nx for d in (-1, 0, 1)])]
        if total <= 0 or float(near.sum()) < MIN_CARRIER_SHARE * total:
            raise ValueError("fcd: the reference shows no periodic backdrop (no two carrier "
                             "peaks hold a share of its contrast); FCD needs a checkerboard")
        k = (float(kx[ix]), float(ky[iy]))
        peaks.append(k)
        # leave out this peak, its mirror and everything nearly parallel to it
        norm = math.hypot(*k)
        cross = np.abs(k[0] * ky[:, None] - k[1] * kx[None, :]) / np.maximum(kk * norm, 1e-30)
        spec[cross < math.sin(math.radians(30))] = 0.0
    a, b = peaks
    # the first most nearly along +x (each peak has its mirror: take the one with kx >= 0)
    a, b = ((-p[0], -p[1]) if p[0] < 0 or (p[0] == 0 and p[1] < 0) else p for p in (a, b))
    if abs(math.atan2(b[1], b[0])) < abs(math.atan2(a[1], a[0])):
        a, b = b, a
    if a[0] * b[1] - a[1] * b[0] < 0:
        b = (-b[0], -b[1])
    return (a[0], a[1]), (b[0], b[1])


def auto_radius(carriers: tuple[tuple[float, float], tuple[float, float]]) -> float:
    """The band-pass radius, as a fraction of ``|k|``, that the carriers allow.

    Each carrier's band must not reach the other carrier, either's mirror or the mean:
    half the distance from the shorter carrier to the nearest of them, times
    ``AUTO_RADIUS_SHARE``, over its ``|k|``, at most ``MAX_RADIUS`` (a checkerboard seen
    square-on: 0.7; a camera's perspective that skews the carriers: less).

    Parameters
    ----------
    carriers : ((kx1, ky1), (kx2, ky2))
        From :func:`find_carriers` (rad/px).

    Returns
    -------
    float
        The radius share, in (0, ``MAX_RADIUS``].
    """
    a, b = (np.asarray(k, np.float64) for k in carriers)
    k_min = float(min(np.hypot(*a), np.hypot(*b)))
    # nearest other peak: the other carrier, the mirrors (-a, -b), the mean (0)
    gap = min(float(np.hypot(*(a - b))), float(np.hypot(*(a + b))), 2 * k_min)
    return min(MAX_RADIUS, AUTO_RADIUS_SHARE * 0.5 * gap / k_min)


def _edge_taper(shape: tuple[int, int], width_px: int) -> npt.NDArray[np.float32]:
    """1 inside, falling to 0 over ``width_px`` at each edge as a raised cosine."""
    def axis(n: int) -> FloatArray:
        w = min(width_px, n // 4)
        t = np.ones(n)
        if w:
            ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(w) + 0.5) / w)
            t[:w], t[n - w:] = ramp, ramp[::-1]
        return t

    return np.outer(axis(shape[0]), axis(shape[1])).astype(np.float32)


def _band_pass(shape: tuple[int, int], k: tuple[float, float], radius: float,
               kind: Filter) -> npt.NDArray[np.float32]:
    kx, ky = _wavenumbers(shape)
    d = np.hypot(kx[None, :] - k[0], ky[:, None] - k[1])
    if kind == "tophat":
        return (d < radius).astype(np.float32)
    return np.where(d < radius, np.cos(0.5 * np.pi * d / radius) ** 2, 0.0).astype(np.float32)


def _local_wavevector(g: npt.NDArray[np.complexfloating]) -> tuple[F32, F32]:
    """The gradient (rad/px) of the phase of ``g``: central differences of its angle,
    one-sided at the edges."""
    fx = np.angle(g[:, 1:] * np.conj(g[:, :-1])).astype(np.float32, copy=False)
    dx = np.empty(g.shape, np.float32)
    dx[:, 1:-1] = 0.5 * (fx[:, :-1] + fx[:, 1:])
    dx[:, 0], dx[:, -1] = fx[:, 0], fx[:, -1]
    fy = np.angle(g[1:] * np.conj(g[:-1])).astype(np.float32, copy=False)
    dy = np.empty(g.shape, np.float32)
    dy[1:-1] = 0.5 * (fy[:-1] + fy[1:])
    dy[0], dy[-1] = fy[0], fy[-1]
    return dx, dy


def _solve(k1: tuple[F32, F32], k2: tuple[F32, F32], phi1: F32, phi2: F32
           ) -> tuple[F32, F32]:
    det = k1[0] * k2[1] - k1[1] * k2[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (k2[1] * phi1 - k1[1] * phi2) / det
        w = (k1[0] * phi2 - k2[0] * phi1) / det
    return u.astype(np.float32, copy=False), w.astype(np.float32, copy=False)


def _at(field_: F32, x: F32, y: F32) -> F32:
    """``field_`` (bilinear) at the points ``(x, y)``, 1-D arrays of any length (OpenCV's
    remap takes maps of under 32767 px a side: they go in rows of the image's width)."""
    n, width = x.size, field_.shape[1]
    rows = -(-n // width)
    pad = rows * width - n
    mx = np.pad(x, (0, pad)).reshape(rows, width)
    my = np.pad(y, (0, pad)).reshape(rows, width)
    return remap(field_, mx, my).ravel()[:n]


def _midpoint_iterations(u: F32, w: F32, kref: list[tuple[F32, F32]], phis: list[F32],
                         trusted: BoolArray, iterations: int) -> tuple[F32, F32]:
    """``u, w`` solved again with the reference's wavevectors at each trusted pixel's
    midpoint ``r - u / 2``, each pixel until it moves by less than ``CONVERGED_PX`` (at
    most ``iterations`` times): a pixel that has converged is left out of the next
    iteration, so that the few slow ones (a steep field) do not cost the whole image's
    work again. The other pixels keep their first solution."""
    nx = u.shape[1]
    active = np.flatnonzero(trusted)
    ys_a, xs_a = np.divmod(active, nx)
    x0, y0 = xs_a.astype(np.float32), ys_a.astype(np.float32)
    uf, wf = u.ravel().copy(), w.ravel().copy()
    p1, p2 = phis[0].reshape(-1)[active], phis[1].reshape(-1)[active]
    for _ in range(iterations):
        if not active.size:
            break
        mx, my = x0 - 0.5 * uf[active], y0 - 0.5 * wf[active]
        k1 = (_at(kref[0][0], mx, my), _at(kref[0][1], mx, my))
        k2 = (_at(kref[1][0], mx, my), _at(kref[1][1], mx, my))
        un, wn = _solve(k1, k2, p1, p2)
        change = np.abs(un - uf[active]) + np.abs(wn - wf[active])
        uf[active], wf[active] = un, wn
        moving = ~(change < CONVERGED_PX)  # NaN: a singular solve, left as it is
        moving &= np.isfinite(change)
        active, x0, y0, p1, p2 = (a[moving] for a in (active, x0, y0, p1, p2))
    return uf.reshape(u.shape), wf.reshape(w.shape)


def _jumps(phis: list[F32], ok: BoolArray) -> BoolArray:
    """The trusted pixels where a phase jumps by more than half a turn to a trusted
    neighbour along a row or a column (both pixels of each such pair)."""
    out = np.zeros(ok.shape, bool)
    for phi in phis:
        jx = (np.abs(np.diff(phi, axis=1)) > np.pi) & ok[:, 1:] & ok[:, :-1]
        jy = (np.abs(np.diff(phi, axis=0)) > np.pi) & ok[1:, :] & ok[:-1, :]
        out[:, 1:] |= jx
        out[:, :-1] |= jx
        out[1:, :] |= jy
        out[:-1, :] |= jy
    return out


def _wrapped(phis: list[F32], ok: BoolArray) -> BoolArray:
    """The trusted pixels a phase reaches only across a jump of half a turn or more.

    The phases are wrapped into one turn: where a field's phase passes half a turn, the
    wrapped phase jumps by a turn between neighbours, and beyond the jump it reads wrong
    by a turn, small again past ``1 - max_period_fraction`` of a period. Cut along the
    jumps (4-connected: no pixel on one side of a jump is then a neighbour of one on the
    other), the largest region is the one whose turns are known (as for the regions cut
    off); every other trusted pixel lies beyond half a period, or past a jump that nothing
    places, and is masked as beyond the period. Unwrapping (``unwrap``) would give the
    same mask: beyond the jump the unwrapped phase is over half a turn, past the limit.
    """
    cut = _jumps(phis, ok)
    if not cut.any():
        return cut
    labels, _ = ndimage.label(ok & ~cut)
    sizes = np.bincount(labels.ravel(), minlength=2)
    sizes[0] = 0
    return ok & (labels != int(np.argmax(sizes)))


def _unwrap(phi: F32, ok: BoolArray) -> F32:
    from skimage.restoration import unwrap_phase

    out = np.asarray(unwrap_phase(np.ma.masked_array(phi, mask=~ok)).filled(np.nan),
                     dtype=np.float32)
    # unwrapping fixes the phase up to a whole turn: the one that keeps its median within
    # half a turn of zero, the displacement of the field's typical pixel under half a period
    med = np.nanmedian(out) if np.any(np.isfinite(out)) else 0.0
    return out - 2 * np.pi * np.round(med / (2 * np.pi))


def fcd(reference: npt.ArrayLike, measurement: npt.ArrayLike,
        settings: FCDSettings | None = None, *, mask: npt.ArrayLike | None = None
        ) -> FCDResult:
    """Per-pixel displacements of a periodic backdrop between two images.

    Parameters
    ----------
    reference, measurement : (ny, nx) arrays
        The backdrop without and with the interface (or the deformation).
    settings : FCDSettings, optional
    mask : (ny, nx) bool array, optional
        Pixels to return (True); the demodulation uses the whole image.

    Returns
    -------
    FCDResult

    Warns
    -----
    RuntimeWarning
        One line per reason pixels are masked for (lost modulation, chirp, cut off,
        beyond the period, not explained, and the margin of the caller's mask), with
        their count and share, each pixel under the first reason that applies; one when
        no region of trusted pixels is large enough to fix the phases' turns, and one
        when under ``LOW_VALID_SHARE`` of the usable pixels are kept (both saying what
        keeps more); one for a period under ``MIN_PERIOD_PX``.
    """
    s = settings or FCDSettings()
    ref, meas, keep = image_pair("fcd", reference, measurement, mask, min_px=2 * MIN_CYCLES)
    carriers = find_carriers(ref, period_px=s.period_px)
    period_px = 2 * np.pi * math.sqrt(2) / max(math.hypot(*k) for k in carriers)
    notes: list[str] = []
    if period_px < MIN_PERIOD_PX:
        notes.append(f"fcd: the backdrop's period is {period_px:.1f} px, under "
                     f"{MIN_PERIOD_PX:g} px: its squares' harmonics alias into the carriers' "
                     "bands (a longer period in mm, or a finer camera)")
    ny, nx = ref.shape
    share = auto_radius(carriers) if s.filter_radius is None else s.filter_radius
    kernel_px = 2 * np.pi / (share * min(math.hypot(*k) for k in carriers))
    # each image over its own local mean and contrast: a gain, an offset, a smooth
    # illumination field between them changes neither the phases nor the checks
    sigma = FLAT_FIELD_KERNELS * kernel_px
    ref, meas = flat_field(ref, sigma), flat_field(meas, sigma)
    taper = _edge_taper(ref.shape, math.ceil(TAPER_KERNELS * kernel_px))
    f_ref = sfft.fft2((ref - ref.mean()) * taper, workers=-1)
    f_meas = sfft.fft2((meas - meas.mean()) * taper, workers=-1)
    edge = math.ceil(kernel_px)
    inside = np.zeros(ref.shape, bool)
    inside[edge:ny - edge, edge:nx - edge] = True
    if not keep.all():
        # OpenCV's exact Euclidean distance (Felzenszwalb's), the same as SciPy's
        # distance_transform_edt to float32 rounding, in a tenth of its time
        inside &= cv2.distanceTransform(keep.astype(np.uint8), cv2.DIST_L2,
                                        cv2.DIST_MASK_PRECISE) > edge
    phis: list[F32] = []
    kref: list[tuple[F32, F32]] = []
    mods: list[F32] = []
    chirp_ok = np.ones(ref.shape, bool)
    for k in carriers:
        radius = share * math.hypot(*k)
        band = _band_pass(ref.shape, k, radius, s.filter)
        g0 = sfft.ifft2(f_ref * band, workers=-1)
        g = sfft.ifft2(f_meas * band, workers=-1)
        a0 = np.abs(g0)
        with np.errstate(divide="ignore", invalid="ignore"):
            mods.append(np.where(a0 > 0, np.abs(g) / a0, 0.0).astype(np.float32))
        phis.append(-np.angle(g * np.conj(g0)).astype(np.float32))
        kref.append(_local_wavevector(g0))
        gx, gy = _local_wavevector(g)
        chirp_ok &= np.hypot(gx - k[0], gy - k[1]) <= s.max_chirp * radius
    modulation = np.minimum(mods[0], mods[1])
    lost = modulation < s.min_modulation
    trusted = keep & inside & ~lost & chirp_ok
    n_keep = max(1, int(np.count_nonzero(keep)))
    n_usable = int(np.count_nonzero(keep & inside))
    # a phase is known up to whole turns: continuity fixes them from neighbour to
    # neighbour within a connected region of trusted pixels, and the largest region's
    # count by taking its median displacement under half a period, which a region of
    # less than MIN_REGION of the image cannot be trusted to have; a region cut off from
    # it (by rays that cross, a caustic) has no known count
    labels, _ = ndimage.label(trusted)
    sizes = np.bincount(labels.ravel(), minlength=2)
    sizes[0] = 0
    largest = int(np.argmax(sizes))
    if sizes[largest] < MIN_REGION * n_usable:
        largest = -1
        notes.append(
            f"fcd: no connected region of trusted pixels covers {100 * MIN_REGION:g} % of "
            f"the usable image (the largest: {100 * sizes.max() / max(1, n_usable):.1f} %), "
            "so no displacement is returned (rays that cross, a caustic, a blurred or lost "
            "backdrop, a band-pass too narrow for the field)" + _advice(share, s))
    cut_off = trusted & (labels != largest)
    trusted &= ~cut_off
    if s.unwrap:
        phis = [_unwrap(p, trusted) for p in phis]
        beyond = np.zeros(ref.shape, bool)
    else:
        limit = 2 * np.pi * s.max_period_fraction
        # a phase that jumps by a turn between neighbours wrapped: beyond the jump the
        # wrapped value would look small and be wrong by a period
        beyond = trusted & ((np.abs(phis[0]) > limit) | (np.abs(phis[1]) > limit)
                            | _wrapped(phis, trusted))
    # solve at each measurement point r with the wavevectors at the midpoint r - u/2
    xs, ys = pixel_grid((ny, nx))
    u, w = _solve(kref[0], kref[1], phis[0], phis[1])
    u, w = _midpoint_iterations(u, w, kref, phis, trusted, s.iterations)
    good = trusted & ~beyond & np.isfinite(u) & np.isfinite(w)
    # the field must explain the image: the reference moved by it against the measurement,
    # their local RMS difference over the pattern's local contrast, each averaged over
    # the good pixels within a band-pass kernel
    predicted = cv2.remap(ref, xs - np.where(good, u, 0.0).astype(np.float32),
                          ys - np.where(good, w, 0.0).astype(np.float32),
                          interpolation=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    residual = mismatch(meas, np.asarray(predicted, np.float32), good, 0.5 * kernel_px)
    unexplained = good & ~(residual <= s.max_residual)
    good &= ~unexplained
    step = s.step_px or max(1, math.floor(kernel_px / 2))
    u_mid, w_mid, valid = to_midpoints(u, w, good, at="measurement", iterations=s.iterations,
                                       step_px=step)
    masked = {"beyond_period": int(np.count_nonzero(beyond & keep)),
              "edge": int(np.count_nonzero(keep & ~inside)),
              "cut_off": int(np.count_nonzero(cut_off)),
              "unexplained": int(np.count_nonzero(unexplained)),
              "modulation": int(np.count_nonzero(keep & lost)),
              "chirp": int(np.count_nonzero(keep & ~chirp_ok)),
              "mask": int(np.count_nonzero(~keep))}
    cut_why = ("lie in regions of trusted pixels cut off from the largest one (whose "
               "phases' whole turns nothing fixes) and are masked" if largest >= 0 else
               "lie in regions of trusted pixels too small to fix their phases' whole "
               "turns and are masked")
    whys = {"modulation": f"lost the carriers' modulation (under {s.min_modulation:g} of the "
                          "reference's: blur, a caustic, rays that cross) and are masked",
            "chirp": "see the backdrop compressed or stretched beyond the band-pass (the "
                     "onset of crossing rays) and are masked",
            "cut_off": cut_why,
            "beyond_period": f"moved by more than {s.max_period_fraction:g} of a carrier "
                             "period and are masked (unwrap=True follows larger "
                             "displacements that grow from small ones; a longer period "
                             "keeps them within the limit)",
            "unexplained": "are not explained by the field found there and are masked "
                           "(rays that cross, a field finer than the band-pass resolves)"}
    if not keep.all():
        whys = {"edge": "lie within a band-pass kernel of the image's edge or of the mask "
                        "(its rim would carry the excluded region in) and are masked",
                **whys}
    # each pixel under the first reason that applies: the warnings' counts add up
    reason = np.zeros(ref.shape, np.uint8)
    for code, bad in reversed(list(enumerate(
            (~keep, keep & ~inside, lost, ~chirp_ok, cut_off, beyond, unexplained), start=1))):
        reason[bad] = code
    first = np.bincount(reason.ravel(), minlength=len(REASONS))
    for key, why in whys.items():
        n = int(first[REASONS.index(key)])
        if n:
            notes.append(f"fcd: {n} px ({100 * n / n_keep:.1f} %) {why}")
    lines = grid_lines(ref.shape, step)
    on = np.ix_(*lines)
    grid = on_grid(u_mid, w_mid, valid & keep[on], lines)
    kept = int(np.count_nonzero(good & keep))
    if largest >= 0 and kept < LOW_VALID_SHARE * n_usable:
        notes.append(f"fcd: only {100 * kept / max(1, n_usable):.0f} % of the usable pixels "
                     "are valid" + _advice(share, s))
    reason_on = reason[on]
    reason_on[(reason_on == 0) & ~grid["valid"]] = REASONS.index("resampling")
    for note in notes:
        warnings.warn(note, RuntimeWarning, stacklevel=2)
    return FCDResult(**grid, modulation=modulation[on].astype(np.float64), reason=reason_on,
                     carriers=carriers, kernel_px=kernel_px, filter_radius=share,
                     period_px=period_px, settings=s, masked=masked)


def _advice(share: float, s: FCDSettings) -> str:
    """What keeps more of a field: a wider band-pass, unwrapping, a mask (one clause)."""
    tips = []
    if share < MAX_RADIUS:
        tips.append(f"a wider band-pass (filter_radius {MAX_RADIUS:g}, --fcd-radius "
                    f"{MAX_RADIUS:g}; now {share:.2f})")
    if not s.unwrap:
        tips.append("unwrapping the phases (unwrap=True, --fcd-unwrap)")
    tips.append("a mask of the region that holds the backdrop")
    return ": try " + ", ".join(tips[:-1]) + (" or " if len(tips) > 1 else "") + tips[-1]
