"""The renderer's pattern texture against Mitsuba's ``bitmap``, which the exported scenes use."""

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
