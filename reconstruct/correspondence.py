"""Exact image-to-image correspondence from per-pixel landing maps (the PIV truth).

Convention (used everywhere in fslab): for a *reference* image and a
*measurement* image of the same pattern, a pattern point P seen at pixel q in
the reference and at pixel p in the measurement has displacement

    d = p - q   (px, u = column, v = row),

and a PIV with symmetric window deformation reports d at the **midpoint**
m = (p + q) / 2. :func:`correspondence` gives q(p) on the measurement pixel
grid from the landing maps (where each pixel's central ray lands on the
pattern plane, stored by the renderer in ``truth/<camera>.npz``), and
:func:`displacement_at` (or, for many samples of one correspondence,
:class:`DisplacementField`) samples d at arbitrary positions under either
convention.

Pure numpy/scipy: works on any pair of landing maps (rendered or modelled).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

__all__ = [
    "Convention",
    "DisplacementField",
    "correspondence",
    "displacement_at",
    "displacement_between",
    "sample_field",
]

FloatArray = NDArray[np.float64]
Convention = Literal["midpoint", "measurement", "reference"]


class _FieldSpline:
    """A (H, W, k) field prepared once for repeated spline sampling.

    NaN cells are filled with their nearest valid value and the spline
    coefficients are computed once (``scipy.ndimage.spline_filter``); samples
    within ``nan_margin`` cells of a NaN cell (of any channel) come back NaN.
    ``nan``, where given, is the field's NaN cells, already found.
    """

    def __init__(self, field: FloatArray, order: int, nan_margin: int | None,
                 nan: NDArray[np.bool_] | None = None) -> None:
        from scipy.ndimage import binary_dilation, distance_transform_edt, spline_filter

        f = np.asarray(field, dtype=np.float64)
        if f.ndim == 2:
            f = f[..., None]
        if nan is None:
            nan = np.asarray(~np.isfinite(f).all(axis=2), dtype=bool)
        self.k = f.shape[2]
        self.order = order
        self.empty = bool(nan.all())
        if self.empty:
            return
        if nan.any():
            idx = distance_transform_edt(nan, return_distances=False, return_indices=True)
            # a valid cell is its own nearest: only the NaN cells take another's value
            f = f.copy()
            f[nan] = f[idx[0][nan], idx[1][nan]]
        self.coeffs = [spline_filter(f[..., c], order=order) if order > 1 else f[..., c]
                       for c in range(self.k)]
        margin = order if nan_margin is None else nan_margin
        if margin > 1 and nan.any():
            nan = binary_dilation(nan, iterations=margin - 1)
        self.nan = nan.astype(np.float64) if nan.any() else None

    def __call__(self, u_px: FloatArray, v_px: FloatArray) -> FloatArray:
        if self.empty:
            return np.full((*np.shape(u_px), self.k), np.nan)
        coords = [np.asarray(v_px, dtype=np.float64), np.asarray(u_px, dtype=np.float64)]
        out = self._sample(coords)
        if self.nan is not None:
            bad = map_coordinates(self.nan, coords, order=1, mode="constant", cval=1.0)
            out[bad > 1e-9] = np.nan
        return out

    def _sample(self, coords: list[FloatArray]) -> FloatArray:
        return np.stack([map_coordinates(c, coords, order=self.order, mode="constant",
                                         cval=np.nan, prefilter=False) for c in self.coeffs],
                        axis=-1)

    def jacobian(self, u_px: FloatArray, v_px: FloatArray, step_px: float = 0.5) -> FloatArray:
        """Central differences of the spline, shape ``u_px.shape + (k, 2)`` (d/du, d/dv).

        Not masked near NaN cells (the filled field has a spline everywhere), NaN only
        within ``step_px`` of the image border: a Newton iteration's steering.
        """
        if self.empty:
            return np.full((*np.shape(u_px), self.k, 2), np.nan)
        u = np.asarray(u_px, dtype=np.float64)
        v = np.asarray(v_px, dtype=np.float64)
        du = self._sample([v, u + step_px]) - self._sample([v, u - step_px])
        dv = self._sample([v + step_px, u]) - self._sample([v - step_px, u])
        return np.stack([du, dv], axis=-1) / (2.0 * step_px)


def sample_field(field: FloatArray, u_px: FloatArray, v_px: FloatArray, *, order: int = 1,
                 nan_margin: int | None = None) -> FloatArray:
    """Interpolate a (H, W, k) field at pixel positions (NaN outside or near NaN).

    Parameters
    ----------
    field : ndarray, shape (H, W, k)
    u_px, v_px : ndarray
        Column and row positions (pixel centres at integers).
    order : int
        Spline order (1 = bilinear).
    nan_margin : int, optional
        Samples within this many cells of a NaN cell are NaN (default
        ``order``, the spline's reach). NaN cells are filled with their nearest
        valid value before the spline prefilter, so a smaller margin only
        extrapolates smoothly near the edge.

    Returns
    -------
    ndarray, shape u_px.shape + (k,)
    """
    return _FieldSpline(field, order, nan_margin)(u_px, v_px)


def correspondence(
    landing_ref_mm: FloatArray,
    landing_meas_mm: FloatArray,
    *,
    max_iter: int = 20,
    tol_px: float = 1e-6,
) -> FloatArray:
    """Reference pixel q(p) seeing the pattern point that measurement pixel p sees.

    Solves ``landing_ref(q) = landing_meas(p)`` for every measurement pixel by
    Newton iterations on the bilinearly interpolated reference landing map
    (its Jacobian from central differences), started from the pixel itself
    shifted by the first-order estimate.

    Parameters
    ----------
    landing_ref_mm, landing_meas_mm : ndarray, shape (H, W, 2)
        Landing points (x, y) in mm of the central ray of each pixel of the
        reference and the measurement camera views (NaN where invalid).
    max_iter : int
    tol_px : float
        Convergence of the Newton step.

    Returns
    -------
    ndarray, shape (H, W, 2)
        q = (u, v) in px (NaN where no solution within the reference image).
    """
    ref = np.asarray(landing_ref_mm, dtype=np.float64)
    target = np.asarray(landing_meas_mm, dtype=np.float64)
    h, w, _ = ref.shape
    # Jacobian of the reference map d(x, y)/d(u, v), per pixel
    jac = np.empty((h, w, 2, 2))
    jac[..., 0] = np.gradient(ref, axis=1)  # d/du
    jac[..., 1] = np.gradient(ref, axis=0)  # d/dv
    v0, u0 = np.mgrid[0:h, 0:w].astype(np.float64)
    q = np.stack([u0, v0], axis=-1)
    ref_at = _FieldSpline(ref, 1, None)  # prepared once for every iteration
    jac_at = _FieldSpline(jac.reshape(h, w, 4), 1, None)
    for _ in range(max_iter):
        lq = ref_at(q[..., 0], q[..., 1])
        jq = jac_at(q[..., 0], q[..., 1]).reshape(h, w, 2, 2)
        r = target - lq
        with np.errstate(invalid="ignore"):
            det = jq[..., 0, 0] * jq[..., 1, 1] - jq[..., 0, 1] * jq[..., 1, 0]
            du = (jq[..., 1, 1] * r[..., 0] - jq[..., 0, 1] * r[..., 1]) / det
            dv = (-jq[..., 1, 0] * r[..., 0] + jq[..., 0, 0] * r[..., 1]) / det
        step = np.stack([du, dv], axis=-1)
        q = q + step
        finite = np.isfinite(step).all(axis=2)
        if not finite.any() or np.nanmax(np.abs(step[finite])) < tol_px:
            break
    return q


class DisplacementField:
    """The exact displacement d = p - q of a correspondence, prepared once for sampling.

    Its cubic spline is built here; :meth:`at` then samples it at any positions, as
    often as needed (e.g. at the vectors of each PIV run scored against it).

    Parameters
    ----------
    q_of_p : ndarray, shape (H, W, 2)
        Output of :func:`correspondence` on the measurement pixel grid.
    order : int
        Interpolation order of the pixel field (3: cubic spline).
    """

    def __init__(self, q_of_p: FloatArray, *, order: int = 3) -> None:
        h, w, _ = q_of_p.shape
        v0, u0 = np.mgrid[0:h, 0:w].astype(np.float64)
        self._d = _FieldSpline(np.stack([u0, v0], axis=-1) - q_of_p, order, None)

    def at(self, u_px: FloatArray, v_px: FloatArray, *, convention: Convention = "midpoint",
           max_iter: int = 30) -> FloatArray:
        """Exact displacement d = p - q at given positions.

        Parameters
        ----------
        u_px, v_px : ndarray
            Where to sample (e.g. the PIV grid).
        convention : {"midpoint", "measurement", "reference"}
            ``"midpoint"``: the d whose midpoint (p + q)/2 is at (u, v) (symmetric
            window deformation); ``"measurement"``: p at (u, v); ``"reference"``:
            q at (u, v).
        max_iter : int
            Fixed-point iterations of the midpoint and reference conventions.

        Returns
        -------
        ndarray, shape u_px.shape + (2,)
            (du, dv) in px; NaN where undefined.
        """
        m = np.stack([np.asarray(u_px, np.float64), np.asarray(v_px, np.float64)], axis=-1)
        if convention == "measurement":
            return self._d(m[..., 0], m[..., 1])
        frac = {"midpoint": 0.5, "reference": 1.0}[convention]
        # p = m + frac * d(p): fixed point, contracting while frac |grad d| < 1
        p = m.copy()
        for _ in range(max_iter):
            d = self._d(p[..., 0], p[..., 1])
            p_new = m + frac * d
            if np.nanmax(np.abs(p_new - p), initial=0.0) < 1e-7:
                p = p_new
                break
            p = p_new
        return self._d(p[..., 0], p[..., 1])


def displacement_at(
    q_of_p: FloatArray,
    u_px: FloatArray,
    v_px: FloatArray,
    *,
    convention: Convention = "midpoint",
    max_iter: int = 30,
    order: int = 3,
) -> FloatArray:
    """Exact displacement d = p - q at given positions (once; :class:`DisplacementField`
    samples one correspondence many times).

    Parameters
    ----------
    q_of_p : ndarray, shape (H, W, 2)
        Output of :func:`correspondence` on the measurement pixel grid.
    u_px, v_px : ndarray
        Where to sample (e.g. the PIV grid).
    convention : {"midpoint", "measurement", "reference"}
        See :meth:`DisplacementField.at`.
    max_iter : int
        Fixed-point iterations of the midpoint and reference conventions.
    order : int
        Interpolation order of the pixel field (3: cubic spline).

    Returns
    -------
    ndarray, shape u_px.shape + (2,)
        (du, dv) in px; NaN where undefined.
    """
    return DisplacementField(q_of_p, order=order).at(u_px, v_px, convention=convention,
                                                      max_iter=max_iter)


def _with_gradient_nan(landing: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
    """``landing`` with NaN also where its central differences would be (the cells next to
    a NaN cell along a row or a column): the domain on which Newton has a Jacobian; and
    its NaN cells."""
    from scipy.ndimage import binary_dilation, generate_binary_structure

    nan = np.asarray(~np.isfinite(landing).all(axis=2), dtype=bool)
    if not nan.any():
        return landing, nan
    out = landing.copy()
    nan = np.asarray(binary_dilation(nan, structure=generate_binary_structure(2, 1)),
                     dtype=bool)
    out[nan] = np.nan
    return out, nan


def displacement_between(
    landing_ref_mm: FloatArray,
    landing_meas_mm: FloatArray,
    u_px: FloatArray,
    v_px: FloatArray,
    *,
    convention: Convention = "midpoint",
    max_iter: int = 30,
    tol_px: float = 1e-7,
) -> FloatArray:
    """Exact displacement d = p - q at given points only (no full-field inversion).

    Newton's method on F(d) = landing_meas(p) - landing_ref(q) = 0 with
    (p, q) = (m + d/2, m - d/2) for ``"midpoint"``, (m, m - d) for
    ``"measurement"`` and (m + d, m) for ``"reference"``; the landing maps are
    interpolated with cubic splines, and the Jacobian is their central difference at the
    points. Costs a few interpolations per point instead of inverting the whole pixel
    map, so it serves 2048^2 images.

    Parameters
    ----------
    landing_ref_mm, landing_meas_mm : ndarray, shape (H, W, 2)
    u_px, v_px : ndarray
        Where the displacement is wanted.
    convention : {"midpoint", "measurement", "reference"}

    Returns
    -------
    ndarray, shape u_px.shape + (2,)
    """
    wp, wq = {"midpoint": (0.5, -0.5), "measurement": (0.0, -1.0),
              "reference": (1.0, 0.0)}[convention]
    ref = np.asarray(landing_ref_mm, np.float64)
    meas = np.asarray(landing_meas_mm, np.float64)
    # One cubic spline per map, prepared once: 4 Mpx fields are not re-filtered.  The
    # Jacobian that steers Newton is the splines' own central difference at the points.
    s_ref, s_meas = (_FieldSpline(f, 3, None, nan) for f, nan in map(_with_gradient_nan,
                                                                     (ref, meas)))
    m = np.stack([np.asarray(u_px, np.float64), np.asarray(v_px, np.float64)], axis=-1)
    shape = m.shape
    m = m.reshape(-1, 2)
    d = np.zeros_like(m)
    for _ in range(max_iter):
        p = m + wp * d
        q = m + wq * d
        f = s_meas(p[:, 0], p[:, 1]) - s_ref(q[:, 0], q[:, 1])
        # dF/dd = wp J_meas(p) - wq J_ref(q); J[:, :, 0] = d/du, J[:, :, 1] = d/dv
        jac = wp * s_meas.jacobian(p[:, 0], p[:, 1]) - wq * s_ref.jacobian(q[:, 0], q[:, 1])
        # Off the maps f is NaN, and the filled maps there can be flat (a singular Jacobian):
        # such points step by NaN, with an identity standing in for the solve.
        usable: NDArray[np.bool_] = np.asarray(
            np.isfinite(f).all(axis=1) & np.isfinite(jac).all(axis=(1, 2)), dtype=bool)
        usable[usable] &= np.linalg.det(jac[usable]) != 0
        jac[~usable] = np.eye(2)
        with np.errstate(invalid="ignore"):
            step = np.linalg.solve(jac, np.where(usable[:, None], -f, np.nan)[:, :, None])[:, :, 0]
        d = d + step
        finite = np.isfinite(step).all(axis=1)
        if not finite.any() or np.max(np.abs(step[finite])) < tol_px:
            break
    return d.reshape(shape)
