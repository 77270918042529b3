"""Camera sensor model: photon shot noise, read noise, ADC; and the blur of a lens.

Pure numpy and scipy. The rendered radiance L (pattern transmission, 1 = open
dot) is turned into a digital number (physical mode)::

    electrons = Poisson(L * exposure * full_well) + Normal(0, read_noise)
    DN = clip(round(electrons / full_well * (2**bit_depth - 1)), 0, 2**bit_depth - 1)

:func:`degrade` gives a noise-free geometric-mode image the same sensor's noise (scaled)
and a Gaussian blur, as imperfections (``[imperfections] sensor_noise``, ``blur_px``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fslab.sections import SensorSettings

__all__ = ["apply_sensor", "degrade", "digitise", "gaussian_blur"]


def digitise(fraction: NDArray[np.floating], bits: int) -> NDArray[np.uint16]:
    """Digital numbers of a signal in full-scale units: ``fraction * (2**bits - 1)``
    rounded to the nearest level and clipped to ``0 .. 2**bits - 1`` (an ADC).

    >>> digitise(np.array([-0.1, 0.2, 0.5, 1.3]), 8)
    array([  0,  51, 128, 255], dtype=uint16)
    """
    levels = 2**bits - 1
    dn = np.rint(fraction * levels)
    return np.clip(dn, 0, levels).astype(np.uint16)


def apply_sensor(
    radiance: NDArray[np.floating], settings: SensorSettings, *, stream: int = 0
) -> NDArray[np.uint16]:
    """Digitise a noise-free radiance image.

    Parameters
    ----------
    radiance : ndarray, shape (H, W)
        Rendered radiance (>= 0).
    settings : SensorSettings
    stream : int
        Distinguishes images of one run so their noise is independent but
        reproducible (``seed`` and ``stream`` seed the generator).

    Returns
    -------
    ndarray of uint16, shape (H, W)
        Digital numbers in 0 .. 2**bit_depth - 1.
    """
    rng = np.random.default_rng([settings.seed, stream])
    mean_e = np.clip(np.nan_to_num(radiance.astype(np.float64)), 0, None)
    mean_e *= settings.exposure * settings.full_well_e
    electrons = rng.poisson(mean_e).astype(np.float64)
    electrons += rng.normal(0.0, settings.read_noise_e, size=electrons.shape)
    return digitise(electrons / settings.full_well_e, settings.bit_depth)


def gaussian_blur(image: NDArray[np.float64], sigma_px: float) -> NDArray[np.float64]:
    """``image`` seen through a Gaussian point spread function of ``sigma_px``.

    Applied as its transfer function exp(-2 pi^2 sigma^2 f^2) on the image's spectrum
    (f in cycles per pixel), so that a blur well below a pixel, which a sampled kernel
    cannot represent, still attenuates the fine detail as it should (5 % at the Nyquist
    frequency for 0.1 px); the edges are mirrored first, so nothing wraps around.
    """
    from scipy.ndimage import fourier_gaussian

    pad = int(np.ceil(4 * sigma_px)) + 2
    padded = np.pad(image, pad, mode="symmetric")
    spectrum = fourier_gaussian(np.fft.rfft2(padded), sigma_px, n=padded.shape[1])
    blurred = np.fft.irfft2(spectrum, s=padded.shape)
    return np.asarray(blurred[pad:-pad, pad:-pad], dtype=np.float64)


def degrade(image: NDArray[np.floating], settings: SensorSettings, *, blur_px: float = 0.0,
            noise_scale: float = 0.0, stream: int = 0,
            gain: float | NDArray[np.floating] | None = None) -> NDArray[np.float32]:
    """A noise-free radiance image blurred, brightened by ``gain``, then given the
    sensor's noise.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Rendered radiance.
    settings : SensorSettings
        The sensor whose noise is added (shot and read noise, quantisation).
    blur_px : float
        RMS radius of a Gaussian point spread function (px; 0: none), e.g. a lens's
        diffraction (sigma = 0.42 lambda N on the sensor) or defocus, applied on the
        spectrum (:func:`gaussian_blur`: right below a pixel too).
    noise_scale : float
        The noise's multiple (0: none; 1: the sensor's own): the image plus
        ``noise_scale`` times the difference between the sensor's digitised image, in
        radiance units (DN / (2**bit_depth - 1) / exposure), and the blurred radiance.
    stream : int
        As :func:`apply_sensor`: each image its own noise.
    gain : float or ndarray of shape (H, W), optional
        The exposure's factor on the blurred radiance, before the noise (the shot noise
        follows the light that arrives): :func:`fslab.render.film.gain_field`.

    Returns
    -------
    ndarray of float32, shape (H, W)
        In the radiance's units.
    """
    if blur_px <= 0 and noise_scale <= 0 and gain is None:
        return np.asarray(image, dtype=np.float32)  # nothing to do: no copy of a float32 image
    out = np.asarray(image, dtype=np.float64)
    if blur_px > 0:
        out = gaussian_blur(out, blur_px)
    if gain is not None:
        out = out * gain
    if noise_scale > 0:
        levels = 2**settings.bit_depth - 1
        digitised = apply_sensor(out, settings, stream=stream) / (levels * settings.exposure)
        out = out + noise_scale * (digitised - out)
    return out.astype(np.float32)
