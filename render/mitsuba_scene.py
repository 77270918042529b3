"""Assemble Mitsuba scenes: the emissive pattern plane and the dielectric slab meshes.

All Mitsuba-specific construction lives here and in :mod:`fslab.render.tracer`.

- The backlit pattern is a one-sided ``rectangle`` at z = ``pattern_z_mm``
  (normal +z) with an ``area`` emitter whose radiance is a ``bitmap`` texture
  (``raw``, bilinear, clamped). Bitmap row 0 is the lowest y, matching
  :mod:`fslab.render.patterns` (checked in the tests through the calibration marker).
  The renderer's own scenes use :func:`radiance_texture` in its place: the same lookup
  of the same texels without the bitmap's sampling distribution (the same images, bit
  for bit, checked in the tests against the exported scenes, which keep the ``bitmap``).
- The interface is the top of a slab mesh from :func:`fslab.render.mesh.build_slab`
  with analytic vertex normals; walls have split vertices. A solid resting on
  the pattern has no bottom face (trap 1 of :mod:`fslab.render.mesh`): its rays reach the
  emitter from inside the dielectric. In the tank the liquid's bottom is the
  glass plate's top face, a separate shape whose dielectric has the
  liquid/glass index pair.
- Every ``dielectric`` gets an explicit ``ext_ior`` (Mitsuba's default is
  1.000277, not 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.render.backend import mitsuba
from fslab.render.mesh import MeshPart, build_plate, build_slab
from fslab.render.surfaces import Surface
from fslab.sections import StackConfig

__all__ = [
    "ROBUST_INTERSECTIONS",
    "MeshShape",
    "build_scene",
    "load_scene_dict",
    "mesh_parts",
    "perspective_sensor",
    "radiance_texture",
    "scene_dict",
]


def _dielectric(int_ior: float, ext_ior: float) -> dict[str, Any]:
    return {"type": "dielectric", "int_ior": float(int_ior), "ext_ior": float(ext_ior)}


def mesh_parts(
    surface: Surface, stack: StackConfig, *, tolerance_mm: float
) -> list[tuple[MeshPart, dict[str, Any]]]:
    """Meshes of the optical stack with their BSDF descriptions.

    Parameters
    ----------
    surface : Surface
        The interface.
    stack : StackConfig
    tolerance_mm : float
        Allowed height error of the tessellation.

    Returns
    -------
    list of (MeshPart, dict)
        Each part with its ``dielectric`` BSDF dictionary.
    """
    n_above, n = stack.index_above, stack.index
    slab = build_slab(
        surface, footprint_mm=stack.footprint_mm, bottom_z_mm=stack.base_z_mm,
        max_height_error_mm=tolerance_mm, closed_bottom=False,
    )
    parts = [(slab["top"], _dielectric(n, n_above)), (slab["walls"], _dielectric(n, n_above))]
    if stack.kind == "tank":
        plate = build_plate(stack.air_gap_mm, stack.base_z_mm, footprint_mm=stack.footprint_mm)
        parts += [
            (plate["top"], _dielectric(stack.glass_index, n)),
            (plate["walls"], _dielectric(stack.glass_index, n_above)),
            (plate["bottom"], _dielectric(stack.glass_index, n_above)),
        ]
    return parts


@dataclass(frozen=True, eq=False)
class MeshShape:
    """A mesh entry of :func:`scene_dict`: its arrays and its BSDF dictionary.

    Mitsuba's dictionary format has no mesh given by arrays, so
    :func:`build_scene` turns each into a ``mitsuba.Mesh`` with the BSDF
    attached, and :mod:`fslab.render.scene_export` writes it as a PLY file.

    Attributes
    ----------
    part : MeshPart
    bsdf : dict
        The part's ``dielectric`` dictionary (from :func:`mesh_parts`).
    """

    part: MeshPart
    bsdf: dict[str, Any]


#: The scene property that makes Embree's traversal robust (``RTC_SCENE_FLAG_ROBUST``).
ROBUST_INTERSECTIONS = "embree_use_robust_intersections"


def _to_mitsuba_mesh(part: MeshPart, bsdf: dict[str, Any]) -> Any:
    mi = mitsuba()
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(part.name, len(part.vertices_mm), len(part.faces), props,
                   has_vertex_normals=True)
    params = mi.traverse(mesh)
    # flat buffers, vertex by vertex (x0 y0 z0 x1 ...), of the variant's own array types
    # (Dr.Jit arrays, or a scalar variant's dynamic arrays)
    floats, ints = type(params["vertex_positions"]), type(params["faces"])
    params["vertex_positions"] = floats(part.vertices_mm.astype(np.float32).ravel())
    params["faces"] = ints(part.faces.astype(np.uint32).ravel())
    params["vertex_normals"] = floats(part.normals.astype(np.float32).ravel())
    params.update()  # normals set in the same update are kept (not recomputed)
    return mesh


def scene_dict(
    texture: NDArray[np.float32] | None,
    pattern_size_mm: tuple[float, float],
    *,
    pattern_z_mm: float = 0.0,
    parts: list[tuple[MeshPart, dict[str, Any]]] | None = None,
    sensor: dict[str, Any] | None = None,
    integrator: dict[str, Any] | None = None,
    pattern_tilt_deg: float = 0.0,
    radiance: Any = None,
    pattern_offset_mm: tuple[float, float] = (0.0, 0.0),
) -> dict[str, Any]:
    """The Mitsuba scene dictionary that :func:`build_scene` loads.

    Parameters are those of :func:`build_scene`; ``pattern_tilt_deg`` tilts the
    pattern about the x axis through (0, 0, ``pattern_z_mm``) (a target that is
    not level); ``radiance``, a texture from :func:`radiance_texture` of
    ``texture``, is used in its place, so that scenes with the same backdrop
    share one copy of it; ``pattern_offset_mm`` moves the pattern along x and y (a
    backdrop moved between the reference and the measurement).

    Returns
    -------
    dict
        A ``mitsuba.load_dict`` dictionary, except that each mesh is a
        :class:`MeshShape` (keys ``mesh_<i>_<part name>``). The pattern's
        ``to_world`` is a ``mitsuba.ScalarTransform4f``, its radiance bitmap
        a ``mitsuba.Bitmap``.
    """
    mi = mitsuba()
    sx, sy = pattern_size_mm
    dx, dy = (float(d) for d in pattern_offset_mm)
    to_world = mi.ScalarTransform4f().translate([dx, dy, pattern_z_mm])
    if pattern_tilt_deg:
        to_world = to_world.rotate([1.0, 0.0, 0.0], pattern_tilt_deg)
    to_world = to_world.scale([sx / 2, sy / 2, 1.0])
    desc: dict[str, Any] = {
        "type": "scene",
        # Embree's robust traversal: without it a ray through a shared edge of two of the
        # interface's triangles can miss both and cross the surface unrefracted (about one
        # ray in a few hundred thousand through a wave mesh); CUDA variants ignore it
        ROBUST_INTERSECTIONS: True,
        "pattern": {
            "type": "rectangle",
            "to_world": to_world,
            "emitter": {
                "type": "area",
                "radiance": radiance if radiance is not None else _bitmap(_given(texture)),
            },
            "bsdf": {"type": "diffuse", "reflectance": {"type": "uniform", "value": 0.0}},
        },
    }
    for i, (part, bsdf) in enumerate(parts or []):
        desc[f"mesh_{i}_{part.name}"] = MeshShape(part, bsdf)
    if sensor is not None:
        desc["sensor"] = sensor
    if integrator is not None:
        desc["integrator"] = integrator
    return desc


def _given(texture: NDArray[np.float32] | None) -> NDArray[np.float32]:
    if texture is None:
        raise ValueError("scene_dict: give the pattern's texture or its radiance")
    return texture


def _bitmap(texture: NDArray[np.float32]) -> dict[str, Any]:
    """The pattern radiance as a Mitsuba bitmap texture: raw values, bilinear, clamped, and
    interpolated in software on a GPU too (its texture units weigh the texels in 8-bit fixed
    point; ``accel`` changes nothing on the CPU)."""
    mi = mitsuba()
    return {
        "type": "bitmap",
        "bitmap": mi.Bitmap(np.ascontiguousarray(texture, dtype=np.float32)),
        "raw": True,
        "filter_type": "bilinear",
        "wrap_mode": "clamp",
        "accel": False,
    }


#: The panel-texture class of each Mitsuba variant (:func:`_panel_class`).
_PANEL_CLASSES: dict[str, type] = {}


def _panel_class() -> type:
    """A Mitsuba texture of the current variant that evaluates like :func:`_bitmap`'s (the
    same Dr.Jit bilinear, clamped lookup of the same texels, so the same images bit for
    bit) but is sampled uniformly over the panel.

    Mitsuba's ``bitmap`` builds a 2-D sampling distribution of all its texels the first time
    a kernel asks for one, and the path tracer's emitter sampling asks for it even where it
    cannot contribute (the panel is black, every other surface a dielectric): about 10 bytes
    a texel on top of the texels, 0.84 GB for a 9266² pattern, and a copy of the texels
    besides. This texture keeps only the Dr.Jit texture. Its positions are sampled
    uniformly over the panel (pdf 1 in uv), which is unbiased for any integrand; the path
    tracer samples them only at the black panel, whose reflection is zero either way, and
    skips the distribution's searches there (a 2048 px image at 16 spp renders in about
    half the time).
    """
    mi = mitsuba()
    variant = str(mi.variant())
    if variant not in _PANEL_CLASSES:
        import drjit as dr

        class PanelRadiance(mi.Texture):  # type: ignore[name-defined]
            def __init__(self, texels: NDArray[np.float32]) -> None:
                super().__init__(mi.Properties())
                self._texels = texels  # Dr.Jit may map these bytes instead of copying them
                self._texture = mi.Texture2f(
                    mi.TensorXf(texels[..., None]), use_accel=False,
                    filter_mode=dr.FilterMode.Linear, wrap_mode=dr.WrapMode.Clamp)
                self._mean = float(np.mean(texels, dtype=np.float64))

            def eval(self, si: Any, active: Any = True) -> Any:
                return mi.UnpolarizedSpectrum(self._texture.eval(si.uv, active)[0])

            def eval_1(self, si: Any, active: Any = True) -> Any:
                return self._texture.eval(si.uv, active)[0]

            def mean(self) -> float:
                return self._mean

            def is_spatially_varying(self) -> bool:
                return True

            def sample_position(self, sample: Any, active: Any = True) -> Any:
                return mi.Point2f(sample), mi.Float(1.0)

            def pdf_position(self, p: Any, active: Any = True) -> Any:
                return mi.Float(1.0)

            def to_string(self) -> str:
                return f"PanelRadiance[{self._texels.shape[1]} x {self._texels.shape[0]}]"

        _PANEL_CLASSES[variant] = PanelRadiance
    return _PANEL_CLASSES[variant]


def radiance_texture(texture: NDArray[np.float32]) -> Any:
    """The Mitsuba texture of the pattern radiance ``texture`` (for ``scene_dict``'s
    ``radiance``): :func:`_panel_class`'s, which renders as the ``bitmap`` texture that
    ``scene_dict`` writes for itself and the scene export writes, in a fraction of the
    memory."""
    return _panel_class()(np.ascontiguousarray(texture, dtype=np.float32))


def load_scene_dict(desc: dict[str, Any]) -> Any:
    """Load a :func:`scene_dict` dictionary into a ``mitsuba.Scene``."""
    mi = mitsuba()
    return mi.load_dict({
        key: _to_mitsuba_mesh(value.part, value.bsdf) if isinstance(value, MeshShape) else value
        for key, value in desc.items()
    })


def build_scene(
    texture: NDArray[np.float32],
    pattern_size_mm: tuple[float, float],
    *,
    pattern_z_mm: float = 0.0,
    parts: list[tuple[MeshPart, dict[str, Any]]] | None = None,
    sensor: dict[str, Any] | None = None,
    integrator: dict[str, Any] | None = None,
) -> Any:
    """A Mitsuba scene of the backlit pattern and optional slab meshes.

    Parameters
    ----------
    texture : ndarray, shape (ny, nx), float32
        Pattern radiance (row 0 at the lowest y).
    pattern_size_mm : (float, float)
        Extent of the pattern, centred on the origin.
    pattern_z_mm : float
        Height of the pattern plane (0, or the shifted calibration plane).
    parts : list, optional
        Meshes and BSDFs from :func:`mesh_parts`.
    sensor, integrator : dict, optional
        Mitsuba dictionaries for physical-mode rendering.

    Returns
    -------
    mitsuba.Scene
        :func:`scene_dict` loaded by :func:`load_scene_dict`.
    """
    return load_scene_dict(scene_dict(texture, pattern_size_mm, pattern_z_mm=pattern_z_mm,
                                      parts=parts, sensor=sensor, integrator=integrator))


def perspective_sensor(
    camera: PinholeCamera,
    *,
    spp: int,
    seed: int,
    aperture_radius_mm: float | None = None,
    focus_distance_mm: float | None = None,
) -> dict[str, Any]:
    """Mitsuba sensor equivalent to ``camera`` (physical mode).

    Mitsuba's camera frame is x = left, y = up, z = forward; with ``up`` set to
    minus the camera's down axis, its image coincides with the pinhole model's
    (checked in the tests by comparing ``sample_ray`` with
    :meth:`PinholeCamera.ray_directions`). The field of view spans the full
    film width: fov = 2 atan(W / (2 fx)).
    """
    mi = mitsuba()
    import math

    c = camera.centre_mm
    fov = math.degrees(2 * math.atan(camera.width_px / (2 * camera.fx_px)))
    # A far target: Mitsuba builds the frame in float32, and c + forward (|c| ~ 1600 mm,
    # ulp ~1e-4) would tilt the view by ~1e-4 rad.
    to_world = mi.ScalarTransform4f().look_at(
        origin=c.tolist(), target=(c + 1000.0 * camera.forward).tolist(),
        up=(-camera.rotation[1]).tolist(),
    )
    sensor: dict[str, Any] = {
        "type": "perspective" if aperture_radius_mm is None else "thinlens",
        "fov": fov,
        "fov_axis": "x",
        "to_world": to_world,
        "near_clip": 1.0,
        "far_clip": 1e5,
        "film": {
            "type": "hdrfilm",
            "width": camera.width_px,
            "height": camera.height_px,
            "pixel_format": "luminance",
            "rfilter": {"type": "box"},
        },
        "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
    }
    if aperture_radius_mm is not None:
        sensor["aperture_radius"] = aperture_radius_mm
        sensor["focus_distance"] = focus_distance_mm
    return sensor
