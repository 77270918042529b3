"""Camera sensor model for physical mode: photon shot noise, read noise, ADC.

Pure numpy. The rendered radiance L (pattern transmission, 1 = open dot) is
turned into a digital number::

    electrons = Poisson(L * exposure * full_well) + Normal(0, read_noise)
    DN = clip(round(electrons / full_well * (2**bit_depth - 1)), 0, 2**bit_depth - 1)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fslab.sections import SensorSettings

__all__ = ["apply_sensor"]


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
    levels = 2**settings.bit_depth - 1
    dn = np.rint(electrons / settings.full_well_e * levels)
    return np.clip(dn, 0, levels).astype(np.uint16)
