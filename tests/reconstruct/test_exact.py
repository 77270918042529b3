"""The exact refraction-stereo inversion: its spline, its forward model against the float64
trace of the renderer, the solver on exact rays, and end to end on a rendered run where the
first-order dz estimator reverses the wave."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from fslab.reconstruct.exact import ExactSettings, Observations, Optics, SplineGrid, solve_surface
from fslab.reconstruct.exact.forward import crossing, landing
from fslab.reconstruct.exact.solve import start_misfit
from fslab.render.surfaces import surface_from_config
from fslab.render.trace import trace_rays
from fslab.sections import CameraSetup, StackConfig

# --------------------------------------------------------------------------- spline


def test_spline_reproduces_a_cubic_with_its_slopes_and_curvatures() -> None:
    grid = SplineGrid(x0_mm=-6.0, y0_mm=-5.0, dx_mm=0.7, dy_mm=0.9, nx=20, ny=14)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-4.5, 4.5, 400), rng.uniform(-3.5, 3.5, 400)

    def f(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        return (1 + 0.3 * x - 0.2 * y + 0.05 * x * y + 0.02 * x**3 - 0.01 * y**3,
                0.3 + 0.05 * y + 0.06 * x**2, -0.2 + 0.05 * x - 0.03 * y**2,
                0.12 * x, np.full_like(x, 0.05), -0.06 * y)

    xs, ys = np.meshgrid(np.linspace(-5.5, 5.5, 60), np.linspace(-4.5, 4.5, 50))
    coef = grid.fit(xs, ys, f(xs, ys)[0], smoothing=0.0)
    got = grid.evaluate(coef, x, y)
    for g, want in zip(got, f(x, y), strict=True):  # cubic splines hold cubics exactly
        np.testing.assert_allclose(g, want, atol=1e-8)
    assert np.isnan(grid.evaluate(coef, np.array([20.0]), np.array([0.0]))[0]).all()


@pytest.mark.parametrize("cells", [30.0, 29.7])  # a whole number of knot cells, and not
def test_the_covering_grid_does_not_hang_on_the_last_bit_of_round_off(cells: float) -> None:
    # An object grid often spans a whole number of knot cells by construction. Spans that
    # differ in their last bits must give the same grid, holding every point, or round-off
    # that differs between CPUs drops the outer ring of heights on one machine only.
    spacing = 0.4
    x = np.linspace(-3.0, -3.0 + cells * spacing, 61)
    grids = [SplineGrid.covering(x * (1 + e), np.array([0.0, 1.0]), spacing)
             for e in (-1e-12, 0.0, 1e-12)]
    assert len({(g.nx, round(g.x0_mm, 9)) for g in grids}) == 1
    assert grids[0].nx == math.ceil(cells) + 3  # the tightest grid: no knot without data
    for g in grids:
        for xs in (x * (1 - 1e-12), x, x * (1 + 1e-12)):
            assert g.basis(xs, np.full_like(xs, 0.5)).inside.all()
    # A constant surface is held at the edges as inside: its value and zero slope.
    h, hx = grids[0].evaluate(np.full(grids[0].size, 2.0), x[[0, -1]], np.array([0.5, 0.5]))[:2]
    np.testing.assert_allclose(h, 2.0, atol=1e-12)
    np.testing.assert_allclose(hx, 0.0, atol=1e-12)


# --------------------------------------------------------------------------- forward model

def _rays(cams: dict, step_px: float = 4.0, margin_px: float = 8.0):
    out = []
    for k, cam in enumerate(cams.values()):
        u = np.arange(margin_px, cam.width_px - margin_px, step_px)
        uu, vv = np.meshgrid(u, u)
        d = cam.ray_directions(uu.ravel(), vv.ravel())
        out.append((k, np.broadcast_to(cam.centre_mm, d.shape).copy(), d))
    return out


@pytest.mark.parametrize("stack", [
    StackConfig(kind="solid", index=1.49, footprint_mm=(200.0, 200.0)),
    StackConfig(kind="tank", index=1.33, footprint_mm=(200.0, 200.0)),
])
def test_landing_matches_the_renderers_float64_trace(stack: StackConfig) -> None:
    """Given the true crossing distance and slope, the inversion's forward model lands where
    the renderer's independent Snell trace does (to round-off)."""
    mean = 20.0 if stack.kind == "solid" else 18.0
    surf = surface_from_config("cosine", mean_height_mm=mean, amplitude_mm=0.5,
                               wavelength_mm=20.0, orientation_deg=30.0)
    cams = CameraSetup(stereo_angles_deg=(-15.0, 15.0)).with_resolution(64).cameras()
    optics = Optics(stack.index_above, stack.index, stack.base_z_mm, stack.layers_below())
    for _, origin, direction in _rays(cams):
        ref = trace_rays(origin, direction, surf, stack)
        ok = np.isfinite(ref.landing_mm).all(axis=1)
        s = ref.surface_mm[ok]
        t = np.linalg.norm(s - origin[ok], axis=1)
        slope = np.stack(surf.gradient(s[:, 0], s[:, 1]), axis=1)
        land, good = landing(origin[ok], direction[ok], t, slope, optics)
        assert good.all()
        np.testing.assert_allclose(land, ref.landing_mm[ok], atol=1e-9)


def test_crossing_finds_the_surface_along_each_ray() -> None:
    grid = SplineGrid.covering(np.array([-60.0, 60.0]), np.array([-60.0, 60.0]), 2.0)
    xs, ys = np.meshgrid(np.linspace(-60, 60, 121), np.linspace(-60, 60, 121))
    coef = grid.fit(xs, ys, 10 + 0.3 * np.sin(xs / 4) + 0.1 * ys / 60)
    cams = CameraSetup().with_resolution(32).cameras()
    for _, origin, direction in _rays(cams, step_px=3.0, margin_px=2.0):
        t0 = (origin[:, 2] - 10.0) / -direction[:, 2]
        cr = crossing(origin, direction, grid, coef, t0)
        assert cr.ok.all()
        h = grid.evaluate(coef, cr.point[:, 0], cr.point[:, 1])[0]
        np.testing.assert_allclose(cr.point[:, 2], h, atol=1e-9)


# --------------------------------------------------------------------------- solver


#: Pixel pitch giving 0.1 mm/px on the pattern at 1600 mm with f = 200 mm.
_PITCH_UM = 0.1 / 7.0 * 1000.0


def _observations(surf, stack: StackConfig, *, angles=(-10.0, 10.0), field_px: int = 256,
                  step_px: float = 4.0) -> Observations:
    """Exact rays of a 0.1 mm/px stereo pair, one every ``step_px``, from the renderer's trace."""
    cams = CameraSetup(resolution_px=field_px, pixel_pitch_um=_PITCH_UM,
                       stereo_angles_deg=angles).cameras(["left", "right"])
    cam_ids, origins, dirs, targets = [], [], [], []
    for k, origin, direction in _rays(cams, step_px=step_px):
        ref = trace_rays(origin, direction, surf, stack)
        ok = np.isfinite(ref.landing_mm).all(axis=1)
        cam_ids.append(np.full(int(ok.sum()), k))
        origins.append(origin[ok])
        dirs.append(direction[ok])
        targets.append(ref.landing_mm[ok])
    n = sum(len(c) for c in cam_ids)
    return Observations(camera=np.concatenate(cam_ids), origin=np.concatenate(origins),
                        direction=np.concatenate(dirs), target_mm=np.concatenate(targets),
                        names=tuple(cams), cell=np.arange(n))


#: A deep OrX wave (h_p / lambda = 1): the first-order dz estimator reverses it 20-fold.
_ORX = {"mean_height_mm": 10.0, "amplitude_mm": 0.3, "wavelength_mm": 10.0,
        "orientation_deg": 0.0}
_SOLID = StackConfig(kind="solid", index=1.49, footprint_mm=(300.0, 300.0))


@pytest.fixture(scope="module")
def orx_rays() -> Observations:
    return _observations(surface_from_config("cosine", **_ORX), _SOLID)


def _grid() -> SplineGrid:
    """Knots every 1 mm (10 per wavelength) over the 25.6 mm field."""
    return SplineGrid.covering(np.array([-12.0, 12.0]), np.array([-12.0, 12.0]), 1.0)


def _errors(sol, surf) -> tuple[float, float]:
    x = np.linspace(-10, 10, 81)
    xx, yy = np.meshgrid(x, x)
    err = sol.height(xx, yy) - surf.height_mm(xx, yy)
    return float(np.sqrt(np.nanmean(err**2))), float(np.nanmean(err))


def test_exact_rays_give_the_reversed_wave_back_from_any_start(orx_rays: Observations) -> None:
    surf = surface_from_config("cosine", **_ORX)
    grid = _grid()
    optics = Optics(1.0, 1.49)
    flat = solve_surface(orx_rays, grid, np.full(grid.size, 9.0), optics)
    xs, ys = np.meshgrid(np.linspace(-14, 14, 57), np.linspace(-14, 14, 57))
    tilted = grid.fit(xs, ys, 10.5 + 0.02 * xs)  # a wrong, tilted start
    other = solve_surface(orx_rays, grid, tilted, optics)
    for sol in (flat, other):
        rms, mean = _errors(sol, surf)
        # the spline (10 knots per wavelength) represents the wave to ~3e-4 of its amplitude:
        # 0.1 um; 1 um bounds it with the rays' own discretisation
        assert sol.converged and rms < 1e-3 and abs(mean) < 1e-3, (rms, mean)
    x = np.linspace(-10, 10, 81)
    diff = flat.height(*np.meshgrid(x, x)) - other.height(*np.meshgrid(x, x))
    assert np.nanmax(np.abs(diff)) < 1e-4  # the start does not matter


def test_a_poor_start_on_sparse_rays_ends_where_round_off_does_not_decide() -> None:
    """Few rays per coefficient (one ray every 12 px, about one per coefficient and camera)
    and a start off by up to 6 mm, as a slope estimator gives on a steep ripple: the
    iterations must lower the cost of the rays they hold at every step, so that a
    perturbation of the start in its last bits (what another BLAS kernel does to the
    normal equations) leaves the result where it was, and the start does not matter."""
    surf = surface_from_config("cosine", **dict(_ORX, amplitude_mm=0.6))
    obs = _observations(surf, _SOLID, step_px=12.0)
    grid, optics = _grid(), Optics(1.0, 1.49)
    settings = ExactSettings(uncertainty_draws=0)
    xs, ys = np.meshgrid(np.linspace(-14, 14, 57), np.linspace(-14, 14, 57))
    poor = grid.fit(xs, ys, 10 + 6 * np.sin(xs / 1.7) * np.cos(ys / 2.3)
                    + 0.6 * (xs**2 + ys**2) / 14)
    flat = solve_surface(obs, grid, np.full(grid.size, 9.0), optics, settings)
    sols = [solve_surface(obs, grid, poor * (1 + e), optics, settings)
            for e in (0, 1e-12, -1e-12)]
    x = np.linspace(-10, 10, 81)
    xx, yy = np.meshgrid(x, x)
    assert all(s.converged for s in (flat, *sols))
    # a perturbation of 1e-11 mm may grow through the iterations, but to far below the
    # surface's error (about 3 um here); with steps that dropped rays it reached 25 um
    for other in sols[1:]:
        assert np.nanmax(np.abs(sols[0].height(xx, yy) - other.height(xx, yy))) < 1e-6
    # either start gives the wave to 1 % of its amplitude (6 um), what rays every 1.2 mm on
    # knots every 1 mm resolve (the dense rays of the test above: 0.1 um)
    for sol in (flat, sols[0]):
        rms, mean = _errors(sol, surf)
        assert rms < 6e-3 and abs(mean) < 6e-3, (rms, mean)


def test_a_start_the_damping_walls_in_is_not_called_converged() -> None:
    """From a start off by up to 15 mm every long step loses rays, the damping grows and
    the steps become short without the surface being found: that is no convergence."""
    surf = surface_from_config("cosine", **dict(_ORX, amplitude_mm=0.6))
    obs = _observations(surf, _SOLID, step_px=12.0)
    grid = _grid()
    xs, ys = np.meshgrid(np.linspace(-14, 14, 57), np.linspace(-14, 14, 57))
    walled = grid.fit(xs, ys, 10 + 15 * np.sin(xs / 1.7) * np.cos(ys / 2.3))
    sol = solve_surface(obs, grid, walled, Optics(1.0, 1.49),
                        ExactSettings(uncertainty_draws=0))
    assert _errors(sol, surf)[0] > 1.0  # millimetres off: the surface was not found
    assert not sol.converged


def test_the_start_misfit_ranks_the_truth_a_flat_and_a_poor_surface() -> None:
    """The automatic start takes the surface whose rays land nearer their targets: the
    true wave lands them to its spline's error, a flat surface at its mean to about the
    wave's slope displacement, a surface off by millimetres farther or not at all."""
    surf = surface_from_config("cosine", **dict(_ORX, amplitude_mm=0.6))
    obs = _observations(surf, _SOLID, step_px=12.0)
    grid, optics = _grid(), Optics(1.0, 1.49)
    xs, ys = np.meshgrid(np.linspace(-14, 14, 57), np.linspace(-14, 14, 57))
    truth = grid.fit(xs, ys, surf.height_mm(xs, ys))
    flat = np.full(grid.size, 10.0)
    poor = grid.fit(xs, ys, 10 + 6 * np.sin(xs / 1.7) * np.cos(ys / 2.3))
    m_truth, m_flat, m_poor = (start_misfit(obs, grid, c, optics) for c in (truth, flat, poor))
    # a flat surface misses the wave's whole slope (0.38: landings up to h (1 - 1/n) 0.38
    # = 1.3 mm off); 10 knots per wavelength hold the true wave's slopes to ~1e-3 of
    # theirs, so its rays land over a hundred times nearer
    assert m_truth < 0.01 * m_flat < m_flat < m_poor, (m_truth, m_flat, m_poor)
    far = np.full(grid.size, 1e3)  # above every ray's origin: no ray crosses it
    assert start_misfit(obs, grid, far, optics) == math.inf


def test_the_index_comes_out_of_a_wave_with_slopes_in_the_camera_plane(
        orx_rays: Observations) -> None:
    grid = _grid()
    sol = solve_surface(orx_rays, grid, np.full(grid.size, 9.5), Optics(1.0, 1.45),
                        ExactSettings(fit_index=True))
    assert abs(sol.index_liquid - 1.49) < 1e-4
    assert abs(sol.index_level_correlation) < 0.95
    assert _errors(sol, surface_from_config("cosine", **_ORX))[0] < 1e-3


def test_a_flat_surface_cannot_separate_index_and_depth() -> None:
    """To first order a flat slab shifts the pattern by h (1 - 1/n) only: the fit says so."""
    surf = surface_from_config("flat", height_mm=10.0)
    obs = _observations(surf, _SOLID, field_px=128)
    grid = _grid()
    sol = solve_surface(obs, grid, np.full(grid.size, 10.0), Optics(1.0, 1.49),
                        ExactSettings(fit_index=True, max_iter=10))
    assert abs(sol.index_level_correlation) > 0.95


# --------------------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def reversed_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """256 px at 0.1 mm/px, the deep OrX wave, stereo pair and vertical camera."""
    from fslab.render.run import render_run
    from fslab.render.scene import scene_from_dict
    from tests.render._scenes import small_scene_dict

    d = small_scene_dict({"kind": "cosine", **_ORX}, resolution=256, index=1.49, spp=4)
    d["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    d["calibration"] = {"size_mm": [40.0, 40.0], "rows": 9, "cols": 9, "pitch_mm": 2.5,
                        "dot_diameter_mm": 0.7}
    out = tmp_path_factory.mktemp("exact") / "run"
    render_run(scene_from_dict(d), out, images=["calib_z0", "calib_z1", "reference",
                                                "measurement"],
               progress=False, check_mesh=False, previews=False)
    return out


def test_exact_is_right_where_dz_reverses(reversed_run: Path) -> None:
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    res = reconstruct_stereo(reversed_run, StereoRunSettings(window_px=(24, 24),
                                                             estimator="all"),
                             progress=False, figures=True)
    dz, exact = res.estimators["dz"], res.estimators["exact"]
    assert dz.value("correlation_sign") == -1  # dz reverses this wave
    assert exact.value("correlation_sign") == 1
    # 24 px windows average over a quarter wavelength (measured +0.11 %, +0.05 %, -0.06 %)
    assert abs(exact.value("amplitude_error_rel_pct")) < 1.0
    assert abs(exact.value("wavelength_error_rel_pct")) < 0.4
    assert abs(exact.value("mean_height_error_rel_pct")) < 0.1
    maps = (reversed_run / "recon" / "stereo")
    from fslab.rundir import HeightMaps, VectorField

    hm = HeightMaps.read(maps)
    assert {"dz", "slope", "exact"} <= set(hm.elevation_mm)
    assert np.nanmedian(hm.fields["exact_sigma_mm"]) > 0
    assert VectorField.read(maps, "left").fields["exact_residual_mm"].shape[-1] == 2
    assert (maps / "height_error_exact.png").is_file()
    assert (maps / "exact_diagnostics.png").is_file()
    assert res.seconds["exact"] > 0 and res.diagnostics.exact_converged


def test_a_third_camera_adds_its_rays(reversed_run: Path) -> None:
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo

    two = reconstruct_stereo(reversed_run, StereoRunSettings(window_px=(24, 24),
                                                             estimator="exact"),
                             progress=False, figures=False)
    three = reconstruct_stereo(reversed_run, StereoRunSettings(
        window_px=(24, 24), estimator="exact", cameras=("left", "right", "vertical")),
        progress=False, figures=False)
    assert three.diagnostics.exact_rays > 1.4 * two.diagnostics.exact_rays
    assert set(three.piv_interior) == {"left", "right", "vertical"}
    assert abs(three.estimators["exact"].value("amplitude_error_rel_pct")) < 1.0


def test_exact_displacements_replace_the_piv_on_request(reversed_run: Path,
                                                       tmp_path: Path) -> None:
    from fslab.reconstruct.stereo_run import StereoRunSettings, reconstruct_stereo
    from fslab.rundir import VectorField

    run = tmp_path / "run"
    shutil.copytree(reversed_run, run, ignore=shutil.ignore_patterns("recon"))
    st = StereoRunSettings(window_px=(24, 24), estimator="exact", displacement="truth")
    res = reconstruct_stereo(run, st, progress=False, figures=False)
    vf = VectorField.read(run / "recon" / "stereo", "left")
    assert vf.u_true_px is not None and vf.valid.sum() > 100
    np.testing.assert_array_equal(vf.u_px[vf.valid], vf.u_true_px[vf.valid])
    assert res.piv["left"].rms_px > 0.005  # the images' PIV is still scored as it was
    # what is left is the estimator's own error here: the spline through rays 1.4 mm apart
    # (7 knots per wavelength) and the pinhole calibration from the targets (measured
    # +0.14 % amplitude, -0.06 % level, as with the PIV: +0.11 %, -0.06 %)
    assert abs(res.estimators["exact"].value("amplitude_error_rel_pct")) < 0.3
    assert abs(res.estimators["exact"].value("mean_height_error_rel_pct")) < 0.1
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["has_truth"] = False
    (run / "manifest.json").write_text(json.dumps(manifest))
    shutil.rmtree(run / "truth")
    with pytest.raises(ValueError, match="needs a run with truth"):
        reconstruct_stereo(run, st, progress=False, figures=False)


def test_cli_fits_an_unknown_index(reversed_run: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main
    from fslab.rundir import load_run

    run = tmp_path / "run"
    shutil.copytree(reversed_run, run, ignore=shutil.ignore_patterns("recon"))
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["scene"]["stack"]["index"] = 1.46  # the nominal index is wrong by 0.03
    (run / "manifest.json").write_text(json.dumps(manifest))
    assert main(["reconstruct", str(run), "--method", "stereo", "--estimator", "exact",
                 "--fit-index", "--window", "24x24", "-q", "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "stereo/exact" in out and "index 1.4" in out
    res = load_run(run).result("stereo")
    assert abs(res.diagnostics.exact_index - 1.49) < 0.005
    assert not any("trades off" in w for w in res.warnings)
