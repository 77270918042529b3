"""A periodic backdrop under a correlation engine: found from the reference, and the
vectors that may have jumped a whole period.

A periodic backdrop (a checkerboard, a grid of lines or dots) looks the same moved by any
vector of its lattice ``n1 a1 + n2 a2``, so the correlation of a window with its
displaced twin has a peak at the displacement *and* at every lattice vector from it: PIV
measures the displacement only modulo the lattice. Its windows then find the alias the
correlation favours, in practice the one nearest zero (a circular correlation's peaks fall
off from zero lag as the window's wrapped part stops matching): right while the
displacement stays well inside half a period, silently a period off beyond.

The backdrop is found from the two carrier peaks of the reference's spectrum
(:func:`fslab.reconstruct.fcd.find_carriers`, the fcd engine's own search); their
wavevectors ``k1, k2`` give the lattice (``a_i . k_j = 2 pi delta_ij``). A vector whose
displacement moves it by more than :data:`PERIOD_FRACTION` of a period along a carrier,
``|d . k_i| / (2 pi) > 1/4``, may have jumped: the quarter rule of Keane & Adrian (1990)
with the period in the window's role (the correlation of a periodic backdrop repeats with
its period as a circular correlation repeats with its window). A field moved by 0.6 of a
period comes back as the alias at -0.4 of one, and is flagged; no check on the vectors
can flag a displacement beyond three quarters of a period, whose alias lies within a
quarter.

Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fslab.reconstruct.fcd import find_carriers

__all__ = ["PERIODIC_CROP_PX", "PERIOD_FRACTION", "PeriodicBackdrop", "find_periodic_backdrop"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Largest displacement along a carrier, as a fraction of its period, that a vector over a
#: periodic backdrop is trusted with (the quarter rule; see the module's text).
PERIOD_FRACTION = 0.25
#: The search looks at the reference's centred crop of at most this side (px): a carrier
#: of up to a quarter of it (128 px) still shows its MIN_CYCLES = 4 periods, and the FFT
#: costs the same at every image size (0.02 s; a whole 2304 x 1720 px frame, 0.8 s).
PERIODIC_CROP_PX = 512


@dataclass(frozen=True)
class PeriodicBackdrop:
    """A periodic backdrop seen in a reference image.

    Attributes
    ----------
    carriers_rad_px : ((kx1, ky1), (kx2, ky2))
        The two carriers' wavevectors (rad/px, x along columns, y along rows), as
        :func:`fslab.reconstruct.fcd.find_carriers` returns them (to the FFT's bin).
    lattice_px : ((ax1, ay1), (ax2, ay2))
        The shifts that map the backdrop onto itself, ``a_i . k_j = 2 pi delta_ij`` (px).
    """

    carriers_rad_px: tuple[tuple[float, float], tuple[float, float]]
    lattice_px: tuple[tuple[float, float], tuple[float, float]]

    @property
    def period_px(self) -> float:
        """The shortest shift that maps the backdrop onto itself (px): for a checkerboard,
        a square's diagonal."""
        a1, a2 = (np.asarray(a) for a in self.lattice_px)
        return float(min(np.hypot(*a) for a in (a1, a2, a1 + a2, a1 - a2)))

    @property
    def checkerboard_period_px(self) -> float | None:
        """Two squares' side (px) when the carriers are a checkerboard's (perpendicular and
        of one length, within 5 %: its diagonals), else None."""
        k1, k2 = (np.asarray(k) for k in self.carriers_rad_px)
        n1, n2 = float(np.hypot(*k1)), float(np.hypot(*k2))
        if abs(n1 - n2) > 0.05 * max(n1, n2) or abs(float(k1 @ k2)) > 0.05 * n1 * n2:
            return None
        return 2 * math.pi * math.sqrt(2) / (0.5 * (n1 + n2))

    def fractions(self, u_px: npt.ArrayLike, v_px: npt.ArrayLike) -> FloatArray:
        """``d . k_i / (2 pi)`` for each carrier ``i``: the displacement in periods along
        it, shape ``(2, *u.shape)``."""
        u, v = np.asarray(u_px, dtype=np.float64), np.asarray(v_px, dtype=np.float64)
        return np.stack([(u * kx + v * ky) / (2 * math.pi) for kx, ky in self.carriers_rad_px])

    def may_have_jumped(self, u_px: npt.ArrayLike, v_px: npt.ArrayLike) -> BoolArray:
        """Where a displacement exceeds :data:`PERIOD_FRACTION` of a period along a carrier
        (NaN: False)."""
        f = np.abs(self.fractions(u_px, v_px))
        out: BoolArray = np.nan_to_num(f, nan=0.0).max(axis=0) > PERIOD_FRACTION
        return out

    def describe(self) -> str:
        """The backdrop in words: its period, and a checkerboard's along its sides."""
        text = f"repeating every {self.period_px:.1f} px"
        side = self.checkerboard_period_px
        if side is not None:
            text += f", a checkerboard of {side:.1f} px period along its sides"
        return text


def find_periodic_backdrop(reference: npt.ArrayLike, mask: npt.ArrayLike | None = None
                           ) -> PeriodicBackdrop | None:
    """The periodic backdrop a reference image shows, or None (random dots, a texture).

    Parameters
    ----------
    reference : (H, W) array
        The reference image.
    mask : (H, W) bool, optional
        True where the backdrop is seen; the other pixels take the mean of those (they
        add no carrier).

    Returns
    -------
    PeriodicBackdrop or None
        None where the centred crop (:data:`PERIODIC_CROP_PX`) shows no two independent
        carriers that each hold a share of its contrast (``find_carriers``'s test).
    """
    img = np.asarray(reference, dtype=np.float32)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if not m.any():
            return None
        img = np.where(m, img, np.float32(img[m].mean()))
    ny, nx = img.shape
    cy, cx = min(ny, PERIODIC_CROP_PX), min(nx, PERIODIC_CROP_PX)
    crop = img[(ny - cy) // 2:(ny - cy) // 2 + cy, (nx - cx) // 2:(nx - cx) // 2 + cx]
    try:
        k1, k2 = find_carriers(crop)
    except ValueError:  # no periodic backdrop (or a crop too small to hold one)
        return None
    lattice = 2 * math.pi * np.linalg.inv(np.array([k1, k2]))  # columns: a1, a2
    a1 = (float(lattice[0, 0]), float(lattice[1, 0]))
    a2 = (float(lattice[0, 1]), float(lattice[1, 1]))
    return PeriodicBackdrop(carriers_rad_px=(k1, k2), lattice_px=(a1, a2))
