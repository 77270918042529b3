r"""FS-SS optical geometry: the layered stack, its equivalent height and h*.

Conventions are those of :mod:`fslab.reconstruct.fsss` (z up, pattern at
z = 0, camera pinhole at (0, 0, L), millimetres).

Layered stack (paraxial)
------------------------
A ray in the liquid at a small angle γ₂ from the vertical crosses flat layer
i (thickness t_i, index n_i) at γ_i with n_i sin γ_i = n₂ sin γ₂, so
γ_i ≈ (n₂/n_i) γ₂ and its lateral travel is Σ t_i γ_i = γ₂ Σ t_i n₂/n_i.  For
lateral shifts the stack is therefore equivalent to extra liquid:

    h_pm = h_p + Σ_i (n₂ / n_i) t_i                (thesis eq. 5.3)

(order of the layers is irrelevant, also exactly, since n sin γ is the same
in every flat layer).

h* with a finite camera distance
--------------------------------
Camera ray of direction β = X₀/L (X₀ = P₀ of the pixel).  Flat reference: it
crosses the interface at X₀(1 − (T + h_p)/L) and lands at
X₀(1 − D/L) with the apparent-depth shift D = Σ_all t (1 − n₁/n) (liquid
included).  Wavy interface h = h_p + η of slope θ: the liquid ray is at
kβ + αθ (k = n₁/n₂, α = 1 − k) and lands at
X₀(1 − D/L) − αβη + αθ(h_pm + η).  Equating the landing points of the
measurement pixel p and the reference pixel q, keeping first-order terms and
dropping αβη (relative size β η / (h_pm θ) ~ β / (κ h_pm), 0.5 % at the edge
of the thesis field),

    δr = p − q = −α h_pm θ / (1 − D/L)   ⇒   h* = α h_pm / (1 − D/L).

Without layers D = α h_p and this is Moisy's 1/h* = 1/(α h_p) − 1/L (thesis
eq. 2.1).  With layers the literal substitution h_p → h_pm in eq. 2.1 gives
1/(α h_pm) − 1/L, which differs by (α h_pm − D)/L relative (0.12 % for the
thesis water tank); :attr:`FSSSGeometry.h_star_mm` uses the derived form
(checked against the exact trace in the tests) and
:attr:`FSSSGeometry.h_star_thesis_mm` the literal one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from fslab import validate as v

__all__ = [
    "P_OFFSET",
    "FSSSGeometry",
    "Layer",
    "SamplePosition",
    "equivalent_height_mm",
]

SamplePosition = Literal["reference", "midpoint", "measurement"]
#: Fraction of δr from the sample node r to the measurement position p.
P_OFFSET: dict[str, float] = {"reference": 1.0, "midpoint": 0.5, "measurement": 0.0}


@dataclass(frozen=True)
class Layer:
    """A flat, horizontal layer of the stack.

    Parameters
    ----------
    thickness_mm : float
        Thickness, mm, > 0.
    index : float
        Refractive index, in [1, 4].
    """

    thickness_mm: float
    index: float

    def __post_init__(self) -> None:
        v.store(self, "thickness_mm",
                v.real(v.field(self, "thickness_mm"), self.thickness_mm, unit="mm", gt=0))
        v.store(self, "index", v.refractive_index(v.field(self, "index"), self.index))


def equivalent_height_mm(layers: Sequence[Layer], *, index_reference: float | None = None) -> float:
    """Paraxially equivalent thickness of a layered stack (thesis eq. 5.3).

    A ray at a small angle γ in the reference medium travels laterally
    ``γ · h_eq`` through the whole stack, with

        h_eq = Σ_i t_i · n_ref / n_i.

    For the thesis water tank (pattern, air gap h_a, glass h_g, water h_p,
    reference = water) this is h_pm = h_p + (n₂/n_g) h_g + (n₂/n₁) h_a.

    Parameters
    ----------
    layers : sequence of Layer
        The stack, any order (the result does not depend on it).
    index_reference : float, optional
        Index of the reference medium; default the index of the last layer
        (the top one, i.e. the liquid when listed from the pattern upward).

    Returns
    -------
    float
        Equivalent thickness, mm.

    Examples
    --------
    >>> tank = [Layer(7.6, 1.0), Layer(5.0, 1.52), Layer(5.3, 1.33)]
    >>> round(equivalent_height_mm(tank), 4)
    19.783
    """
    layers = tuple(layers)
    if not layers:
        raise ValueError("layers = (): need at least one Layer")
    for layer in layers:
        if not isinstance(layer, Layer):
            raise ValueError(f"layers: {layer!r} is not a Layer(thickness_mm, index)")
    n_ref = layers[-1].index if index_reference is None else index_reference
    n_ref = v.refractive_index("index_reference", n_ref)
    return float(sum(layer.thickness_mm * n_ref / layer.index for layer in layers))


@dataclass(frozen=True)
class FSSSGeometry:
    """Optical geometry of an FS-SS experiment with a vertical camera.

    Parameters
    ----------
    mean_height_mm : float
        h_p: thickness of the liquid (or solid) above the layers below, at
        rest, mm, > 0.
    index_liquid : float
        n₂, index of the medium whose top is the measured interface.
    index_above : float
        n₁, index above the interface (1.0 = air; default).
    layers_below : tuple of Layer
        Flat layers between the pattern and the liquid (e.g. air gap and tank
        glass), any order; default none (liquid directly on the pattern).
    camera_distance_mm : float
        L: camera pinhole to pattern plane, mm (default 1600); must exceed
        the interface elevation T + h_p.
    """

    mean_height_mm: float
    index_liquid: float
    index_above: float = 1.0
    layers_below: tuple[Layer, ...] = ()
    camera_distance_mm: float = 1600.0

    def __post_init__(self) -> None:
        v.store(self, "mean_height_mm", v.real(v.field(self, "mean_height_mm"),
                                               self.mean_height_mm, unit="mm", gt=0))
        for name in ("index_liquid", "index_above"):
            v.store(self, name, v.refractive_index(v.field(self, name), getattr(self, name)))
        if self.index_liquid == self.index_above:
            raise ValueError(
                f"{v.field(self, 'index_liquid')}={self.index_liquid!r} is out of range: must "
                f"differ from index_above={self.index_above!r} (no refraction, alpha = 0)"
            )
        layers = tuple(self.layers_below)
        for layer in layers:
            if not isinstance(layer, Layer):
                raise ValueError(f"{v.field(self, 'layers_below')}: {layer!r} is not a "
                                 "Layer(thickness_mm, index)")
        v.store(self, "layers_below", layers)
        where = v.field(self, "camera_distance_mm")
        distance = v.real(where, self.camera_distance_mm, unit="mm", gt=0)
        top = self.stack_thickness_mm + self.mean_height_mm
        if distance <= top:
            raise ValueError(
                f"{where}={self.camera_distance_mm!r} is out of range: must be > {top:.6g} mm "
                "(the interface elevation)"
            )
        v.store(self, "camera_distance_mm", distance)

    @property
    def alpha(self) -> float:
        """α = 1 − n₁/n₂."""
        return 1.0 - self.index_above / self.index_liquid

    @property
    def stack_thickness_mm(self) -> float:
        """T: total thickness of the layers below the liquid, mm."""
        return float(sum(layer.thickness_mm for layer in self.layers_below))

    @property
    def equivalent_height_mm(self) -> float:
        """h_pm = h_p + Σ (n₂/n_i) t_i, mm (thesis eq. 5.3)."""
        return equivalent_height_mm(
            (*self.layers_below, Layer(self.mean_height_mm, self.index_liquid))
        )

    @property
    def apparent_depth_shift_mm(self) -> float:
        """D = Σ t (1 − n₁/n) over all layers and the liquid, mm.

        A flat stack makes the pattern look D closer: the reference image is
        magnified by 1 / (1 − D/L) with respect to the z = 0 calibration.
        """
        n1 = self.index_above
        d = self.mean_height_mm * (1.0 - n1 / self.index_liquid)
        return d + sum(lay.thickness_mm * (1.0 - n1 / lay.index) for lay in self.layers_below)

    @property
    def h_star_mm(self) -> float:
        """h* = α h_pm / (1 − D/L), mm (paraxial; see module docstring).

        Equal to Moisy's 1/h* = 1/(α h_p) − 1/L when there are no layers.
        """
        ell = self.camera_distance_mm
        return self.alpha * self.equivalent_height_mm / (1.0 - self.apparent_depth_shift_mm / ell)

    @property
    def h_star_thesis_mm(self) -> float:
        """h* from 1/h* = 1/(α h_pm) − 1/L, mm (thesis eqs. 2.1 and 5.3 literally)."""
        inv = 1.0 / (self.alpha * self.equivalent_height_mm) - 1.0 / self.camera_distance_mm
        return 1.0 / inv
