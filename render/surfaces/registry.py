"""The surface kinds of scene files: :data:`SURFACE_KINDS` and :func:`surface_from_config`."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from fslab.render.surfaces.base import Surface
from fslab.render.surfaces.evolving import ExpandingRipple, TravellingCosine
from fslab.render.surfaces.gridded import HeightMap, MeshSurface
from fslab.render.surfaces.lenses import CylindricalConcave, SphericalCap
from fslab.render.surfaces.waves import CircularRipple, Cosine, Flat, TwoSource

__all__ = ["SURFACE_KINDS", "surface_from_config"]

SURFACE_KINDS: dict[str, type[Surface]] = {
    cls.kind: cls
    for cls in (
        Flat,
        Cosine,
        SphericalCap,
        CylindricalConcave,
        CircularRipple,
        TwoSource,
        TravellingCosine,
        ExpandingRipple,
        HeightMap,
        MeshSurface,
    )
}


def surface_from_config(kind: str, **fields: Any) -> Surface:
    """Build a surface from its scene-file form.

    Parameters
    ----------
    kind : str
        One of ``SURFACE_KINDS``.
    **fields
        The class's fields (lists are accepted for tuples, e.g. ``extent_mm``).
        ``flat`` also accepts ``height_mm`` for ``mean_height_mm``.

    Returns
    -------
    Surface

    Raises
    ------
    ValueError
        Unknown kind (listing the allowed ones), unknown or missing fields
        (listing the allowed ones), or a bad value.

    Examples
    --------
    >>> surface_from_config("flat", height_mm=20.0)
    Flat(mean_height_mm=20.0)
    """
    if kind not in SURFACE_KINDS:
        raise ValueError(
            f"surface kind={kind!r} is unknown: allowed kinds are " + ", ".join(SURFACE_KINDS)
        )
    cls = SURFACE_KINDS[kind]
    aliases: dict[str, str] = getattr(cls, "_aliases", {})
    for alias, target in aliases.items():
        if alias in fields:
            if target in fields:
                raise ValueError(
                    f"{cls.__name__}: give {target!r} or its alias {alias!r}, not both"
                )
            fields[target] = fields.pop(alias)
    init_fields = [f for f in dataclasses.fields(cls) if f.init]
    allowed = [f.name for f in init_fields]
    unknown = sorted(set(fields) - set(allowed))
    if unknown:
        raise ValueError(
            f"{cls.__name__} got unknown field(s) {', '.join(map(repr, unknown))}: allowed "
            f"fields are {', '.join(allowed + list(aliases))}"
        )
    missing = [
        f.name
        for f in init_fields
        if f.name not in fields
        and f.default is dataclasses.MISSING
        and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ValueError(
            f"{cls.__name__} is missing field(s) {', '.join(map(repr, missing))}: required "
            f"fields are {', '.join(missing)}"
        )
    build: Callable[..., Surface] = cls
    return build(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
