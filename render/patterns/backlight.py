"""The backlight's radiance over the pattern plane: uniform, or falling off to the edges.

A light panel under the pattern is dimmer at its edges than at its centre (a lamp's
cos^4 law, an LED panel's edge). :func:`backlit` multiplies a backdrop texture (the
pattern, the calibration target) by the relative radiance
``1 - falloff (r / R)^2``, with ``r`` the distance from the panel's centre (the
origin) and ``R`` its half diagonal; points beyond ``R`` (a target larger than the
panel) get the corners' radiance.

>>> import numpy as np
>>> t = backlit(np.ones((2, 2), np.float32), (2.0, 2.0), 20.0, panel_mm=(2.0, 2.0))
>>> round(float(t[0, 0]), 3)  # texel centres at r = R / 2
0.95
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fslab.validate import real, real_pair

__all__ = ["backlit"]


def backlit(texture: NDArray[np.float32], size_mm: tuple[float, float], falloff_pct: float,
            *, panel_mm: tuple[float, float]) -> NDArray[np.float32]:
    """``texture`` (spanning ``size_mm``, centred) under a backlight ``falloff_pct``
    dimmer at the corners of the ``panel_mm`` panel than at its centre.

    Parameters
    ----------
    texture : ndarray, shape (ny, nx), float32
        A backdrop raster (the array convention of :mod:`fslab.render.patterns`).
    size_mm : (float, float)
        Its extent (mm).
    falloff_pct : float
        The radiance lost at the panel's corners (%, 0..90); 0 returns ``texture``.
    panel_mm : (float, float)
        The panel's extent (mm), centred on the origin.

    Returns
    -------
    ndarray, shape (ny, nx), float32
    """
    f = real("backlight_falloff_pct", falloff_pct, unit="%", ge=0.0, le=90.0) / 100.0
    px, py = real_pair("panel_mm", panel_mm, unit="mm", gt=0.0)
    if f == 0.0:
        return texture
    ny, nx = texture.shape  # texel centres by the convention of fslab.render.patterns
    x = -size_mm[0] / 2 + (np.arange(nx) + 0.5) * size_mm[0] / nx
    y = -size_mm[1] / 2 + (np.arange(ny) + 0.5) * size_mm[1] / ny
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / ((px / 2) ** 2 + (py / 2) ** 2)
    return (texture * (1.0 - f * np.minimum(r2, 1.0))).astype(np.float32)
