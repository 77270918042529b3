"""Small test scenes (192 px, 0.1 mm/px) whose dots are resolved like the thesis's (4 px)."""

from __future__ import annotations

from typing import Any

from fslab.render.scene import Scene, scene_from_dict

#: Pixel pitch that gives 0.1 mm/px on the pattern at 1600 mm with f = 200 mm
#: (the pinhole image distance is f D / (D - f) = 228.57 mm, magnification 1/7).
PITCH_UM = 0.1 / 7.0 * 1000.0


def small_scene_dict(interface: dict[str, Any], *, resolution: int = 192,
                     index: float = 1.5, angles: tuple[float, float] = (-10.0, 10.0),
                     spp: int = 4) -> dict[str, Any]:
    """A scene of ``resolution`` px over ``resolution / 10`` mm with 0.4 mm dots; its target on
    two planes 1.87 mm apart (in a field this small a plane high in the layer leaves a tilted
    camera's view)."""
    return {
        "name": "small",
        "interface": interface,
        "stack": {"kind": "solid", "index": index, "footprint_mm": [40.0, 40.0]},
        "pattern": {"kind": "random_dots", "size_mm": [40.0, 40.0], "dot_diameter_mm": 0.4,
                    "seed": 3},
        "calibration": {"size_mm": [40.0, 40.0], "rows": 7, "cols": 7, "pitch_mm": 4.0,
                        "dot_diameter_mm": 0.8, "shift_mm": 1.87},
        "cameras": {"resolution_px": resolution, "pixel_pitch_um": PITCH_UM * 192 / resolution,
                    "stereo_angles_deg": list(angles)},
        "render": {"spp": spp, "texel_oversample": 4.0},
    }


def small_scene(interface: dict[str, Any], **kwargs: Any) -> Scene:
    """:func:`small_scene_dict` built into a validated :class:`Scene`."""
    return scene_from_dict(small_scene_dict(interface, **kwargs))
