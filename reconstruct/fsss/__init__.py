r"""Free-Surface Synthetic Schlieren (FS-SS; Moisy, Rabaud & Salsac 2009).

Heights of a refracting interface from the apparent displacement of a dot
pattern seen through it by one (vertical) camera, relative to a reference
image taken through the flat interface at rest.

Geometry and conventions
------------------------
* z is up; the pattern plane is z = 0; the camera pinhole is at
  (0, 0, L) on the optical axis, which passes through the origin of x, y
  (the centre of the field of view).  Millimetres everywhere.
* Stack, from the pattern upward: optional flat layers
  (``FSSSGeometry.layers_below``: glass, air gap, ...), then the liquid (or
  solid) of index n₂ whose top is the measured interface, then the medium of
  index n₁ (air) up to the camera.  The *height* h(x, y) is the thickness of
  the liquid (its mean is h_p, ``mean_height_mm``); the interface elevation
  above the pattern is h + T with T the total thickness of the layers below.
* Arrays are indexed ``a[i, j]`` at ``(x_mm[j], y_mm[i])``: rows follow y,
  columns follow x.  Gradients are (∂h/∂x, ∂h/∂y), dimensionless.
* Apparent displacement δr = (dx_mm, dy_mm): the pattern point M that the
  reference image shows at image position q is shown by the measurement image
  at p; δr = P₀(p) − P₀(q), where P₀ maps an image position to the point
  where its ray would land on z = 0 *without* any interface (the z = 0
  calibration scale: pixel displacement × mm/px).  x to the right, y up.

Sign check (2-D Snell, vertical ray): a surface rising toward +x
(∂h/∂x = θ > 0) has its normal tilted toward −x; a vertical ray refracts
toward the normal's downward continuation, i.e. toward +x, by (1 − n₁/n₂)θ,
so the pixel above x_s sees the pattern point x_s + α h θ.  That point was
seen at x_s + α h θ in the reference image (L → ∞), so the apparent displacement is
δr = −α h θ: *the pattern appears shifted toward −x, downhill*, and
∇h = −δr / h* with h* > 0.  ``tests/reconstruct/test_fsss.py`` checks it
with the exact ray trace
:func:`~fslab.reconstruct.fsss.correction._forward_displacement`.

Modules
-------
:mod:`~fslab.reconstruct.fsss.geometry`
    :class:`Layer`, :class:`FSSSGeometry`, :func:`equivalent_height_mm`
    (the layered stack, its paraxial equivalent height and h* with a finite
    camera distance).
:mod:`~fslab.reconstruct.fsss.gradient`
    :func:`gradient_from_displacement` (the linear relation).
:mod:`~fslab.reconstruct.fsss.correction`
    Exact ray geometry, the exact forward displacement and the
    finite-amplitude (nonlinear) correction.
:mod:`~fslab.reconstruct.fsss.level`
    :class:`LevelSettings`, :func:`level_height` (the constant of the integration:
    periodic levelling of a wave, the visible mean, or a region of known height).
:mod:`~fslab.reconstruct.fsss.height`
    :func:`fsss_height` and :class:`FSSSResult` (the driver).
"""

from fslab.reconstruct.fsss.geometry import (
    FSSSGeometry,
    Layer,
    SamplePosition,
    equivalent_height_mm,
)
from fslab.reconstruct.fsss.gradient import gradient_from_displacement
from fslab.reconstruct.fsss.height import FSSSResult, fsss_height
from fslab.reconstruct.fsss.level import Level, LevelSettings, level_height

__all__ = [
    "FSSSGeometry",
    "FSSSResult",
    "Layer",
    "Level",
    "LevelSettings",
    "SamplePosition",
    "equivalent_height_mm",
    "fsss_height",
    "gradient_from_displacement",
    "level_height",
]
