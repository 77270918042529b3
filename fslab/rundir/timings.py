"""``manifest.json``'s ``timings``: where a render's time went, as typed records with one
reader (``from_json``) and one writer (``to_json``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

from fslab.rundir.keyed import KeyedRecord, keyed_from_json, keyed_to_json

__all__ = ["ImageTiming", "RunTimings", "StepTiming"]


@dataclass(frozen=True)
class StepTiming(KeyedRecord):
    """A step the image cache may have done before (a backdrop's raster, a flat trace)."""

    seconds: float = math.nan
    cached: bool = False
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    _json_where: ClassVar[str] = "timings step"


@dataclass(frozen=True)
class ImageTiming(KeyedRecord):
    """One rendered image's time (s); ``camera_rays`` and ``rays_per_s`` when rendered,
    ``cache_key`` when it went through the image cache."""

    seconds: float = math.nan
    cached: bool = False
    camera_rays: int | None = None
    rays_per_s: float | None = None
    cache_key: str | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    _json_where: ClassVar[str] = "timings image"


@dataclass(frozen=True)
class RunTimings:
    """``manifest.json``'s ``timings``: where a render's time went (s).

    Parameters
    ----------
    total_s : float or None
        The whole render (None: not recorded).
    images : mapping of str to ImageTiming
        Per ``<camera>/<image>``, in render order.
    rasters, flat_traces : mapping of str to StepTiming
        Per backdrop, per camera.
    truth_s : mapping of str to float
        The exact truth's trace per camera (written ``truth_<camera>_s``).
    mesh_s : mapping of str to float
        Each interface kind's mesh (written ``mesh_<kind>_s``).
    export_scene_s : float or None
        ``--export-scene``.
    other : mapping
        Keys this fslab does not type, as written.
    """

    total_s: float | None = None
    images: Mapping[str, ImageTiming] = field(default_factory=dict)
    rasters: Mapping[str, StepTiming] = field(default_factory=dict)
    flat_traces: Mapping[str, StepTiming] = field(default_factory=dict)
    truth_s: Mapping[str, float] = field(default_factory=dict)
    mesh_s: Mapping[str, float] = field(default_factory=dict)
    export_scene_s: float | None = None
    other: Mapping[str, Any] = field(default_factory=dict)
    keys: tuple[str, ...] = field(default=(), compare=False, repr=False)

    @staticmethod
    def _per(prefix: str, key: str) -> str | None:
        """The camera or kind of a ``<prefix>_<name>_s`` key, else None."""
        if key.startswith(prefix + "_") and key.endswith("_s") and len(key) > len(prefix) + 3:
            return key[len(prefix) + 1:-2]
        return None

    @classmethod
    def from_json(cls, data: object) -> RunTimings:
        """Read ``timings`` as :meth:`to_json` (or the render) wrote it.

        Raises
        ------
        ValueError
            Not a JSON object, or a time that is not a number.
        """
        if not isinstance(data, Mapping):
            raise ValueError(f"timings: expected a JSON object, got {type(data).__name__}")
        per: dict[str, dict[str, float]] = {"truth": {}, "mesh": {}}
        rest: dict[str, Any] = {}
        for k, v in data.items():
            for prefix, table in per.items():
                name = cls._per(prefix, str(k))
                if name is not None:
                    table[name] = math.nan if v is None else float(v)
                    break
            else:
                rest[str(k)] = v
        step = lambda t: {str(n): StepTiming.from_json(s) for n, s in t.items()}  # noqa: E731
        record = keyed_from_json(cls, rest, "timings", {
            "images": lambda t: {str(n): ImageTiming.from_json(s) for n, s in t.items()},
            "rasters": step, "flat_traces": step})
        return dataclasses.replace(record, truth_s=per["truth"], mesh_s=per["mesh"],
                                   keys=tuple(str(k) for k in data))

    def to_json(self) -> dict[str, Any]:
        """The JSON object ``manifest.json`` keeps, keys as read."""
        flat = {f"truth_{n}_s": s for n, s in self.truth_s.items()}
        flat.update({f"mesh_{n}_s": s for n, s in self.mesh_s.items()})
        values: dict[str, Any] = {
            "images": {n: t.to_json() for n, t in self.images.items()},
            "rasters": {n: t.to_json() for n, t in self.rasters.items()},
            "flat_traces": {n: t.to_json() for n, t in self.flat_traces.items()},
            "truth_s": None, "mesh_s": None}
        flat_record = dataclasses.replace(self, truth_s={}, mesh_s={},
                                          other={**self.other, **flat})
        return keyed_to_json(flat_record, values)
