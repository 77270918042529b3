"""The public names of :mod:`fslab.render`, read by type checkers and, through
``lazy_loader.attach_stub``, by ``__init__.py``, which imports each on first use."""

from .backend import BackendError, find_libllvm, select_variant
from .mesh import MeshPart, build_plate, build_slab, mesh_error
from .patterns import CalibrationTarget, Checkerboard, RandomDots, pattern_from_config
from .run import render_run
from .scene import Scene, apply_overrides, load_scene, scene_from_dict
from .surfaces import SURFACE_KINDS, Surface, surface_from_config
from .trace import trace_camera, trace_rays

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
