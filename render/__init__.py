"""fslab.render: Mitsuba 3 scenes of refractive interfaces over a backlit dot pattern.

Mitsuba is imported lazily (on the first render), through :mod:`fslab.render.backend`,
which picks the variant and the libLLVM for Dr.Jit's CPU backend.
"""

from fslab.render.backend import BackendError, find_libllvm, select_variant
from fslab.render.mesh import MeshPart, build_plate, build_slab, mesh_error
from fslab.render.patterns import CalibrationTarget, Checkerboard, RandomDots, pattern_from_config
from fslab.render.run import render_run
from fslab.render.scene import Scene, apply_overrides, load_scene, scene_from_dict
from fslab.render.surfaces import SURFACE_KINDS, Surface, surface_from_config
from fslab.render.trace import trace_camera, trace_rays

__all__ = [
    "SURFACE_KINDS",
    "BackendError",
    "CalibrationTarget",
    "Checkerboard",
    "MeshPart",
    "RandomDots",
    "Scene",
    "Surface",
    "apply_overrides",
    "build_plate",
    "build_slab",
    "find_libllvm",
    "load_scene",
    "mesh_error",
    "pattern_from_config",
    "render_run",
    "scene_from_dict",
    "select_variant",
    "surface_from_config",
    "trace_camera",
    "trace_rays",
]
