"""Synthetic dot-image pairs with an exactly known displacement, for PIV tests and benchmarks.

Dots are rendered analytically: every dot is an isotropic Gaussian whose
intensity is integrated exactly over each pixel's square footprint (a product
of two differences of the normal CDF), so a dot at a sub-pixel position is an
exact image, not a resampled one.  Image A and image B contain the *same* dots
(same identity, same brightness) at corresponding positions, so the
displacement of every dot is known to machine precision.

Two conventions for the displacement callable ``f(x, y) -> (u, v)`` (px):

``"midpoint"`` (default)
    A dot whose midpoint is ``m`` sits at ``m - f(m)/2`` in A and at
    ``m + f(m)/2`` in B.  ``f`` is then exactly the truth a PIV with symmetric
    window deformation reports at its grid point ``m``.
``"reference"``
    A dot at ``q`` in A moves to ``p = q + f(q)`` in B: ``f`` is sampled at the
    reference-image position.  Use :func:`midpoint_truth` to get the midpoint
    truth on a grid.

Pixel coordinates: (0, 0) is the centre of the top-left pixel, x along columns,
y along rows (down).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.special import ndtr

__all__ = [
    "DisplacementField",
    "make_pair",
    "midpoint_truth",
    "random_dot_centres",
    "render_dots",
    "sinusoid_u",
    "uniform",
]

FloatArray = npt.NDArray[np.float64]
DisplacementField = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]


def uniform(u_px: float, v_px: float) -> DisplacementField:
    """Uniform displacement ``(u, v)`` in px."""

    def field(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.full_like(x, u_px, dtype=float), np.full_like(y, v_px, dtype=float)

    return field


def sinusoid_u(
    amplitude_px: float, wavelength_px: float, *, phase: float = 0.0
) -> DisplacementField:
    """``u = A sin(2 pi x / lambda + phase)``, ``v = 0`` (px)."""
    k = 2.0 * np.pi / wavelength_px

    def field(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        return amplitude_px * np.sin(k * x + phase), np.zeros_like(y, dtype=float)

    return field


def random_dot_centres(
    shape: tuple[int, int],
    *,
    density: float,
    rng: np.random.Generator,
    margin_px: float = 0.0,
) -> FloatArray:
    """Uniform random dot centres covering the image plus a margin.

    Parameters
    ----------
    shape : (rows, cols)
    density : dots per px²
    margin_px : the dots fill ``[-margin, cols-1+margin] x [-margin, rows-1+margin]``
        so the pattern is uniform up to the image edges after displacement.

    Returns
    -------
    (N, 2) array of (x, y) in px.
    """
    h, w = shape
    x0, x1 = -0.5 - margin_px, w - 0.5 + margin_px
    y0, y1 = -0.5 - margin_px, h - 0.5 + margin_px
    n = rng.poisson(density * (x1 - x0) * (y1 - y0))
    return np.column_stack([rng.uniform(x0, x1, n), rng.uniform(y0, y1, n)])


def render_dots(
    shape: tuple[int, int],
    centres_xy: FloatArray,
    *,
    sigma_px: float,
    brightness: FloatArray | float = 1.0,
    truncate: float = 4.5,
) -> FloatArray:
    """Exact pixel-integrated Gaussian dots.

    A dot centred on a pixel has value ``brightness`` in that pixel (the
    integral is normalised by the central-pixel integral).  The e⁻² diameter of
    a dot is ``4 sigma_px``.

    Returns
    -------
    (rows, cols) float64 image.
    """
    h, w = shape
    xy = np.asarray(centres_xy, dtype=float).reshape(-1, 2)
    rad = int(np.ceil(truncate * sigma_px)) + 1
    k = 2 * rad + 1
    offs = np.arange(-rad, rad + 1)
    ix0 = np.rint(xy[:, 0]).astype(np.int64)
    iy0 = np.rint(xy[:, 1]).astype(np.int64)
    cols = ix0[:, None] + offs[None, :]  # (N, k)
    rows = iy0[:, None] + offs[None, :]
    norm = ndtr(0.5 / sigma_px) - ndtr(-0.5 / sigma_px)
    gx = (ndtr((cols + 0.5 - xy[:, :1]) / sigma_px) - ndtr((cols - 0.5 - xy[:, :1]) / sigma_px))
    gy = (ndtr((rows + 0.5 - xy[:, 1:]) / sigma_px) - ndtr((rows - 0.5 - xy[:, 1:]) / sigma_px))
    bright = np.broadcast_to(np.asarray(brightness, dtype=float), (xy.shape[0],))
    patch = (bright[:, None, None] / norm**2) * gy[:, :, None] * gx[:, None, :]  # (N, k, k)
    rr = np.broadcast_to(rows[:, :, None], (xy.shape[0], k, k))
    cc = np.broadcast_to(cols[:, None, :], (xy.shape[0], k, k))
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    flat = rr[inside] * w + cc[inside]
    img = np.bincount(flat, weights=patch[inside], minlength=h * w)
    return np.asarray(img, dtype=np.float64).reshape(h, w)


def make_pair(
    shape: tuple[int, int],
    displacement: DisplacementField,
    *,
    rng: np.random.Generator,
    density: float = 0.06,
    sigma_px: float = 0.9,
    convention: Literal["midpoint", "reference"] = "midpoint",
    noise_std: float = 0.0,
    max_displacement_px: float = 25.0,
) -> tuple[FloatArray, FloatArray]:
    """Render an image pair of the same random dots with an exact displacement.

    Parameters
    ----------
    shape : (rows, cols) of both images.
    displacement : callable ``(x, y) -> (u, v)`` in px (x along columns, y along rows).
    density : dots per px² (0.06 puts ~60 dots in a 32 x 32 window).
    sigma_px : Gaussian dot radius; e⁻² diameter is ``4 sigma_px`` (0.9 → 3.6 px).
    convention : see the module docstring.
    noise_std : standard deviation of additive Gaussian noise (dot peak = 1).
    max_displacement_px : margin of dots generated outside the image.

    Returns
    -------
    image_a, image_b : (rows, cols) float64.
    """
    centres = random_dot_centres(
        shape, density=density, rng=rng, margin_px=max_displacement_px + 5 * sigma_px
    )
    bright = rng.uniform(0.6, 1.0, centres.shape[0])
    u, v = displacement(centres[:, 0], centres[:, 1])
    d = np.column_stack([np.broadcast_to(u, centres[:, 0].shape),
                         np.broadcast_to(v, centres[:, 1].shape)])
    if convention == "midpoint":
        pa, pb = centres - 0.5 * d, centres + 0.5 * d
    elif convention == "reference":
        pa, pb = centres, centres + d
    else:
        raise ValueError(f"convention = {convention!r}: allowed 'midpoint' or 'reference'")
    img_a = render_dots(shape, pa, sigma_px=sigma_px, brightness=bright)
    img_b = render_dots(shape, pb, sigma_px=sigma_px, brightness=bright)
    if noise_std > 0:
        img_a = img_a + rng.normal(0.0, noise_std, shape)
        img_b = img_b + rng.normal(0.0, noise_std, shape)
    return img_a, img_b


def midpoint_truth(
    displacement: DisplacementField,
    x_px: FloatArray,
    y_px: FloatArray,
    *,
    iterations: int = 50,
) -> tuple[FloatArray, FloatArray]:
    """Midpoint truth for a ``"reference"``-convention field.

    Solves ``q + f(q)/2 = m`` for ``q`` by fixed-point iteration and returns
    ``f(q)``, the displacement whose midpoint is ``m = (x_px, y_px)``.
    """
    qx, qy = np.array(x_px, dtype=float), np.array(y_px, dtype=float)
    for _ in range(iterations):
        u, v = displacement(qx, qy)
        qx, qy = x_px - 0.5 * u, y_px - 0.5 * v
    return displacement(qx, qy)
