"""Analytic interface height fields ``z = h(x, y)``.

Every interface of a scene (the free surface of a liquid, the top of a
Plexiglas wave, a lens) is a height field over the pattern plane: z up, the
pattern plane at z = 0, the origin at the centre of the field of view, lengths
in millimetres and angles in degrees.  A :class:`Surface` gives heights, exact
analytic gradients, its nominal mean level (for the flat-interface reference
image), its height range and a curvature bound over a centred footprint (used
by :mod:`fslab.render.mesh` to choose the tessellation).

Kinds (``SURFACE_KINDS``, built from scene files with :func:`surface_from_config`):

============================  ==========================================================
``flat``                      :class:`Flat`, h = mean
``cosine``                    :class:`Cosine`, a plane cosine wave (OrX at 0°, OrY at 90°)
``spherical_cap``             :class:`SphericalCap`, plano-convex spherical lens
``cylindrical_concave``       :class:`CylindricalConcave`, plano-concave cylinder lens
``circular_ripple``           :class:`CircularRipple`, a circular wave (thesis app. B)
``two_source``                :class:`TwoSource`, two interfering circular waves
``travelling_cosine``         :class:`TravellingCosine`, a plane wave moving at its
                              capillary-gravity phase speed (changes in time)
``expanding_ripple``          :class:`ExpandingRipple`, the ripple spreading from a
                              released hump of liquid (changes in time)
``heightmap``                 :class:`HeightMap`, user heights from ``.npy`` / ``.exr``
``mesh``                      :class:`MeshSurface`, a user triangle mesh, seen from above
============================  ==========================================================

:class:`Tilted` (any of them plus a plane) is how a scene's ``[imperfections]
interface_tilt_deg`` inclines its interface; it is not a scene-file kind.

Pure numpy/scipy; nothing here imports Mitsuba.

Examples
--------
>>> s = surface_from_config("cosine", mean_height_mm=20.0, amplitude_mm=0.5,
...                         wavelength_mm=20.0)
>>> float(s.height_mm(0.0, 0.0))
20.5
>>> s.height_range_mm((100.0, 100.0))
(19.5, 20.5)
"""

from __future__ import annotations

from fslab.render.surfaces.base import Surface
from fslab.render.surfaces.evolving import ExpandingRipple, TravellingCosine
from fslab.render.surfaces.gridded import HeightMap, MeshSurface
from fslab.render.surfaces.lenses import CylindricalConcave, SphericalCap
from fslab.render.surfaces.registry import SURFACE_KINDS, surface_from_config
from fslab.render.surfaces.tilted import Tilted
from fslab.render.surfaces.waves import CircularRipple, Cosine, Flat, TwoSource

__all__ = [
    "SURFACE_KINDS",
    "CircularRipple",
    "Cosine",
    "CylindricalConcave",
    "ExpandingRipple",
    "Flat",
    "HeightMap",
    "MeshSurface",
    "SphericalCap",
    "Surface",
    "Tilted",
    "TravellingCosine",
    "TwoSource",
    "surface_from_config",
]
