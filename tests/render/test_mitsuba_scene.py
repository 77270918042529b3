"""The Mitsuba scenes fslab builds: the pattern texture against Mitsuba's ``bitmap`` (which the
exported scenes use), and rays through the edges of the interface mesh."""

from __future__ import annotations

import numpy as np

from fslab.render.backend import mitsuba
from fslab.render.mitsuba_scene import _bitmap, radiance_texture


def test_the_panel_texture_evaluates_as_the_bitmap_texture() -> None:
    """The same texels looked up at the same points give the same values bit for bit, the
    clamped border and a non-square raster included; positions are sampled uniformly."""
    mi = mitsuba()
    import drjit as dr

    texels = np.random.default_rng(3).random((37, 53), dtype=np.float32)
    panel = radiance_texture(texels)
    bitmap = mi.load_dict(_bitmap(texels))
    uv = np.random.default_rng(4).uniform(-0.1, 1.1, (2, 5000))
    uv[:, :4] = [[0.0, 1.0, 0.5 / 53, 1.0 - 0.5 / 53], [0.0, 1.0, 0.5 / 37, 1.0]]
    si = dr.zeros(mi.SurfaceInteraction3f, uv.shape[1])
    si.uv = mi.Point2f(uv[0], uv[1])
    for method in ("eval", "eval_1"):
        got = np.asarray(getattr(panel, method)(si)).ravel()
        want = np.asarray(getattr(bitmap, method)(si)).ravel()
        assert np.array_equal(got, want), method
    assert panel.is_spatially_varying()
    assert abs(panel.mean() - float(texels.mean(dtype=np.float64))) < 1e-12
    sample = mi.Point2f(uv[0].clip(0, 1), uv[1].clip(0, 1))
    position, pdf = panel.sample_position(sample)
    assert np.array_equal(np.asarray(position), np.asarray(sample))
    assert np.all(np.asarray(pdf) == 1.0)
    assert np.all(np.asarray(panel.pdf_position(position)) == 1.0)


def test_rays_through_a_shared_triangle_edge_hit_the_mesh() -> None:
    """Rays aimed at the middle of the edge two triangles share, from every side above
    them, all hit the mesh in fslab's scenes (Embree's robust traversal); with the default
    traversal some of the same rays pass between the triangles, which through an interface
    is a ray that crosses it unrefracted."""
    mi = mitsuba()
    from fslab.render.mesh import MeshPart
    from fslab.render.mitsuba_scene import (
        ROBUST_INTERSECTIONS,
        load_scene_dict,
        scene_dict,
    )

    # a unit square of two triangles sharing its diagonal, turned off the axes
    axis = np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0)
    turn = np.asarray(mi.ScalarTransform4f().rotate(axis.tolist(), 90.0).matrix)[:3, :3]
    square = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.0]])
    part = MeshPart("top", square @ turn.T + [0.0, 0.0, 50.0],
                    np.array([[0, 1, 2], [1, 3, 2]], dtype=np.int64),
                    np.tile(turn @ [0.0, 0.0, 1.0], (4, 1)))
    bsdf = {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}
    desc = scene_dict(np.ones((4, 4), dtype=np.float32), (1.0, 1.0), parts=[(part, bsdf)])
    assert desc[ROBUST_INTERSECTIONS] is True
    # directions on the hemisphere over the square, aimed at the middle of the diagonal
    u, v = np.meshgrid(np.linspace(0.02, 0.98, 100), np.linspace(0.02, 0.98, 100))
    local = mi.warp.square_to_cosine_hemisphere(mi.Point2f(u.ravel(), v.ravel()))
    d = np.asarray(local).T @ turn.T  # (N, 3)
    target = (square[1] + square[2]) / 2 @ turn.T + [0.0, 0.0, 50.0]
    origins = target + d
    ray = mi.Ray3f(mi.Point3f(*origins.T.astype(np.float32)),
                   mi.Vector3f(*(-d).T.astype(np.float32)))
    hits = {}
    for robust in (True, False):
        scene = load_scene_dict({**desc, ROBUST_INTERSECTIONS: robust})
        hits[robust] = np.asarray(scene.ray_intersect(ray).t) < 2.0
    assert hits[True].all()
    assert not hits[False].all()  # the traversal that would leak is really the default's
