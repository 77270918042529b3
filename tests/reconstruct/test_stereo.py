"""Stereo-PIV-SS: pseudo-vector solve, interface model vs the exact 2-D trace, end to end."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fslab.camera import PinholeCamera, look_at_rotation
from fslab.reconstruct.calibration import ExactMapping, image_to_object
from fslab.reconstruct.models2d import (
    Camera2D,
    Surface2D,
    amplitude_ratio_exact,
    apparent_displacement,
)
from fslab.reconstruct.piv import PIVResult, PIVSettings
from fslab.reconstruct.stereo import (
    StereoStack,
    apparent_flat_shift,
    depth_from_dz,
    pseudo_vectors,
    slope_matrix,
)


def _camera(angle_deg: float, n: int = 256) -> PinholeCamera:
    a = math.radians(angle_deg)
    c = 1600.0 * np.array([math.sin(a), 0.0, math.cos(a)])
    return PinholeCamera(name=f"c{angle_deg}", width_px=n, height_px=n, fx_px=16000.0,
                         fy_px=16000.0, cx_px=(n - 1) / 2, cy_px=(n - 1) / 2,
                         rotation=look_at_rotation(c, np.zeros(3), (0.0, 1.0, 0.0)),
                         centre_mm=c)


def _field_for(mapping: ExactMapping, disp_mm: np.ndarray) -> PIVResult:
    """The midpoint-convention image field of a virtual particle moved by disp_mm from z = 0."""
    g = np.arange(8.0, 248.0, 8.0)
    mu, mv = np.meshgrid(g, g)
    m = np.column_stack([mu.ravel(), mv.ravel()])
    q = m.copy()
    for _ in range(50):  # m = (q + p) / 2 with p = M(P(q) + D): q = m - (p(q) - q) / 2
        x0 = image_to_object(mapping, q, z_mm=0.0)
        p = mapping.project(np.column_stack([x0, np.zeros(len(q))]) + disp_mm)
        q = m - (p - q) / 2
    d = (p - q).reshape(*mu.shape, 2)
    s = PIVSettings(window_px=(16, 16))
    ones = np.ones(mu.shape, dtype=bool)
    return PIVResult(x_px=g, y_px=g, u_px=d[..., 0], v_px=d[..., 1], valid=ones,
                     replaced=~ones, peak_ratio=np.full(mu.shape, 3.0), settings=s)


def test_pseudo_vectors_recover_a_known_3d_displacement() -> None:
    disp = np.array([0.12, -0.05, 3.0])
    maps = [ExactMapping(_camera(-10.0)), ExactMapping(_camera(12.0))]
    fields = [_field_for(mp, disp) for mp in maps]
    x = np.linspace(-0.8, 0.8, 9)
    pv = pseudo_vectors(maps, fields, x, x)
    assert pv.valid.all()
    # exact mapping, Gauss-Newton: interpolation of the smooth 8-px field only
    np.testing.assert_allclose(pv.dx_mm, disp[0], atol=2e-5)
    np.testing.assert_allclose(pv.dy_mm, disp[1], atol=2e-5)
    np.testing.assert_allclose(pv.dz_mm, disp[2], atol=2e-5)
    assert np.nanmax(pv.residual_px) < 1e-3


@pytest.mark.parametrize("angle", [5.0, 10.0, 23.5])
def test_slope_factor_matches_exact_2d_trace(angle: float) -> None:
    """dδ/dθ of the exact 2-D trace (crossing point and height held) equals S's parallel term."""
    h, n = 20.0, 1.49
    cam = Camera2D(angle_deg=angle, distance_mm=math.inf)
    x_s = h * math.tan(math.radians(angle))  # the ray landing (straight) at 0 crosses here
    eps = 0.05

    def delta(slope_deg: float) -> float:
        surf = Surface2D.plane(h, slope_deg, x0_mm=x_s, half_width_mm=100.0)
        return float(apparent_displacement(cam, 0.0, surf, n, sample_position="measurement"))

    numeric = (delta(eps) - delta(-eps)) / (2 * math.radians(eps))
    t = np.array([math.tan(math.radians(angle)), 0.0])
    model = slope_matrix(t, StereoStack(n), h)[0, 0]
    assert model == pytest.approx(numeric, rel=1e-3)
    # and the flat part: delta(0) = h (tan psi - tan a), toward the camera's side
    assert apparent_flat_shift(t, StereoStack(n), h)[0] == pytest.approx(delta(0.0), rel=1e-9)


def test_height_from_dz_inverts_the_flat_model() -> None:
    """Symmetric and asymmetric pairs, one layer and the water tank's three."""
    for stack, depth in ((StereoStack(1.49), 20.0),
                         (StereoStack(1.33, layers_below=((5.0, 1.52), (7.6, 1.0))), 5.3)):
        for a1, a2 in ((10.0, -10.0), (15.0, -5.0)):
            t = np.array([[[math.tan(math.radians(a1)), 0.0]],
                          [[math.tan(math.radians(a2)), 0.0]]])
            d1 = apparent_flat_shift(t[0], stack, depth)[..., 0]
            d2 = apparent_flat_shift(t[1], stack, depth)[..., 0]
            dz = -(d1 - d2) / (t[0][..., 0] - t[1][..., 0])
            np.testing.assert_allclose(depth_from_dz(dz, t, stack), depth, rtol=1e-12)
    # thesis eq. 4.6: h = dz tan a / (tan a - tan r) for one layer, symmetric
    a = math.radians(10.0)
    r = math.asin(math.sin(a) / 1.49)
    t = np.array([[[math.tan(a), 0.0]], [[-math.tan(a), 0.0]]])
    h = depth_from_dz(np.array([[6.0]]), t, StereoStack(1.49))
    assert h[0, 0] == pytest.approx(6.0 * math.tan(a) / (math.tan(a) - math.tan(r)), rel=1e-12)


# ---------------------------------------------------------------- end to end (rendered)

def _render(tmp_path_factory, iface):
    from fslab.render.run import render_run
    from fslab.render.scene import scene_from_dict
    from tests.render._scenes import small_scene_dict

    d = small_scene_dict(iface, resolution=256, index=1.49, spp=4)
    d["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0  # 0.1 mm/px at 256 px
    d["calibration"] = {"size_mm": [40.0, 40.0], "rows": 9, "cols": 9, "pitch_mm": 2.5,
                        "dot_diameter_mm": 0.7}
    out = tmp_path_factory.mktemp("stereo") / "run"
    render_run(scene_from_dict(d), out, cameras=["left", "right"], progress=False,
               check_mesh=False)
    return out


@pytest.fixture(scope="module")
def flat_run(tmp_path_factory):
    return _render(tmp_path_factory, {"kind": "flat", "height_mm": 10.0})


@pytest.fixture(scope="module")
def orx_run(tmp_path_factory):
    return _render(tmp_path_factory, {"kind": "cosine", "mean_height_mm": 10.0,
                                      "amplitude_mm": 0.3, "wavelength_mm": 10.0})


@pytest.mark.parametrize("calibration", ["exact", "pinhole", "soloff"])
def test_flat_slab_mean_height(flat_run, calibration: str) -> None:
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    # the calibration's own level: a flat reference would be this very flat
    rep = reconstruct_stereo(flat_run, StereoRunSettings(window_px=(24, 24),
                                                         calibration=calibration,
                                                         level="calibration"),
                             progress=False, figures=calibration == "pinhole")
    for est in ("dz", "slope"):
        m = rep.estimators[est].metrics
        # 256 px, 4 spp: PIV bias ~0.003 px of a ~9 px shift -> ~0.04 %; Soloff's linear-z
        # map adds ~Delta z / D = 0.1 %; 0.15 % bounds all three models
        assert abs(m.mean_height_error_rel_pct) < 0.15, (est, m)
    if calibration != "exact":
        assert max(c.residual_rms_px for c in rep.calibration.values()) < 0.02
    if calibration == "pinhole":
        files = {p.name for p in (flat_run / "recon" / "stereo").iterdir()}
        assert {"height.npz", "result.json", "vectors_left.npz", "vectors_right.npz",
                "pseudo_vectors.png", "profiles_dz.png", "profiles_slope.png"} <= files
        # every estimator's heights are at horizontal positions on the interface
        with np.load(flat_run / "recon" / "stereo" / "height.npz") as f:
            assert str(f["grid_plane"]) == "interface"
        assert rep.diagnostics.grid_plane == "interface"


def test_orx_wave_amplitude_reversal_matches_2d_model(orx_run) -> None:
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    rep = reconstruct_stereo(orx_run, StereoRunSettings(window_px=(24, 24), calibration="exact"),
                             progress=False, figures=False)
    dz, slope = rep.estimators["dz"].metrics, rep.estimators["slope"].metrics
    measured = dz.amplitude_rec_mm / dz.amplitude_true_mm
    model = amplitude_ratio_exact(10.0, 0.3, 10.0, 10.0, 1.49, estimator="dz",
                                  orientation="OrX", alpha2_deg=-10.0, distance_mm=1600.0,
                                  sample_position="reference").real
    assert dz.correlation_sign == -1 and model < -10
    assert measured == pytest.approx(model, rel=0.10)  # the bar: within 10 %
    # the registered slope estimator is not fooled: same sign, amplitude within 10 % here
    assert slope.correlation_sign == 1
    assert abs(slope.amplitude_error_rel_pct) < 10.0


def test_the_flat_reference_sets_the_level_and_leaves_the_shape(orx_run, tmp_path) -> None:
    import shutil

    from fslab.cli.reconstruct import summary
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    out = {}
    for level in ("calibration", "flat_reference"):
        out[level] = reconstruct_stereo(orx_run, StereoRunSettings(
            window_px=(24, 24), estimator="exact", level=level), progress=False,
            figures=False, out_dir=tmp_path / level)
    cal, flat = (out[k].estimators["exact"] for k in ("calibration", "flat_reference"))
    assert out["calibration"].diagnostics.level_constraint == "calibration"
    info = out["flat_reference"].diagnostics
    assert info.level_constraint == "flat_reference"
    assert info.level_flat_mm == pytest.approx(10.0, abs=1e-3)
    # the flat's error is subtracted as one offset: the level moves by it, the shape not
    assert cal.value("level_error_mm") - flat.value("level_error_mm") == pytest.approx(
        info.level_offset_mm["exact"], abs=1e-9)
    assert flat.value("shape_rms_mm") == pytest.approx(cal.value("shape_rms_mm"), rel=1e-6)
    # what is left is the difference of two PIVs of 4-spp 256 px images: a bias of 0.005 px
    # (0.5 um at 0.1 mm/px) between the pairs moves the level by 0.5 / 0.118 = 4 um (the
    # cameras' apparent shifts differ by 0.118 mm per mm of Plexiglas at +-10 deg); measured
    # -1.1 um (the calibration alone: -5.2 um)
    assert abs(flat.value("level_error_mm")) < 0.004
    assert "level" in summary(out["flat_reference"])[0]
    assert "from flat_reference" in summary(out["flat_reference"])[0]
    # without a flat_reference image of every camera the constraint is refused at once
    run = tmp_path / "run"
    shutil.copytree(orx_run, run, ignore=shutil.ignore_patterns("recon"))
    for p in (run / "images" / "right").glob("flat_reference.*"):
        p.unlink()
    with pytest.raises(ValueError, match="camera 'right' has none"):
        reconstruct_stereo(run, StereoRunSettings(level="flat_reference"), progress=False)
    with pytest.raises(ValueError, match=r"stereo\.level"):
        StereoRunSettings(level="plane")
