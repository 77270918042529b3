"""Camera or backdrop motion between reference and measurement: the still region, the mean,
the warning; on synthetic fields and on a rendered 256 px FS-SS wave whose measurement
image was shifted by (0.8, 1.5) px."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from fslab.cli import main
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.reconstruct.motion import (
    compensated_displacements,
    motion_from_mean,
    motion_from_still,
    remove_motion,
    uniform_part,
)
from fslab.reconstruct.piv import PIVSettings, piv
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import HeightMaps, load_run
from fslab.rundir.imageio import read_exr, write_exr, write_mask
from fslab.rundir.layout import image_path
from tests.render._scenes import small_scene_dict

MOTION_PX = (0.8, 1.5)  # (u, v): along columns, along rows
WINDOW = (24, 16)  # (height, width) px: short along the OrX wave


@dataclass(frozen=True, kw_only=True)
class _Field(DisplacementField):
    """A synthetic field with a square support."""

    support: int = 9

    @property
    def support_px(self) -> tuple[int, int]:
        return (self.support, self.support)


def _grid_field(u: np.ndarray, v: np.ndarray, step: int = 4) -> _Field:
    ny, nx = u.shape
    return _Field(x_px=np.arange(nx) * float(step), y_px=np.arange(ny) * float(step),
                  u_px=u, v_px=v, valid=np.isfinite(u) & np.isfinite(v))


# ----------------------------------------------------------------------------- synthetic


def test_still_region_gives_the_shift(rng) -> None:
    ny, nx = 40, 60
    u = MOTION_PX[0] + 0.02 * rng.standard_normal((ny, nx))
    v = MOTION_PX[1] + 0.02 * rng.standard_normal((ny, nx))
    u[3, 4] = v[5, 6] = 9.0  # PIV outliers in the still region
    field = _grid_field(u, v)
    still = np.zeros((ny * 4, nx * 4), bool)
    still[:, :80] = True  # 20 columns of vectors on it
    m = motion_from_still(field, still, "vertical")
    # the support (9 px) wholly inside: not the first and last column and row (beyond
    # the region or the image)
    assert m.source == "still" and m.n_vectors == 18 * (ny - 2)
    # 0.02 px noise over ~700 vectors: the mean's standard error is 0.001 px; 5 of them
    assert math.hypot(m.u_px - MOTION_PX[0], m.v_px - MOTION_PX[1]) < 0.005
    moved = remove_motion(field, m)
    assert type(moved) is _Field and (moved.valid == field.valid).all()
    assert np.allclose(moved.u_px, field.u_px - m.u_px)
    # too small a region: fewer vectors than needed, one line naming it and the camera
    tiny = np.zeros_like(still)
    tiny[:12, :12] = True
    with pytest.raises(ValueError, match=r"^--still-mask x.png: camera 'left': \d+ displacement"):
        motion_from_still(field, tiny, "left", where="--still-mask x.png")


def test_mean_and_the_uniform_part(rng) -> None:
    """A level wave over 2.5 wavelengths has a mean displacement no larger than its
    relief allows: no warning; the same wave seen by a camera that moved is flagged, and
    so is a shift across a wave that has no relief that way."""
    ny, nx, step = 30, 100, 4
    x = np.arange(nx) * float(step)
    wavelength = nx * step / 2.5
    k = 2 * np.pi / wavelength
    u = np.tile(2.0 * np.sin(k * x), (ny, 1))  # the gradient of -2/k cos(kx): level
    v = np.zeros((ny, nx))
    level = uniform_part(_grid_field(u, v, step))
    assert abs(level.u_px) > 0.1  # a part of a wavelength: a real mean
    assert not level.reads_as_slope
    # the bound is the relief of the potential less its mean plane, over the width
    plane_less = -2.0 / k * np.cos(k * x) - level.u_px * x
    assert level.bound_u_px == pytest.approx(np.ptp(plane_less) / np.ptp(x), rel=0.02)
    assert level.bound_u_px > abs(level.u_px)
    moved = uniform_part(_grid_field(u + MOTION_PX[0], v + MOTION_PX[1], step))
    assert moved.reads_as_slope
    assert (moved.u_px, moved.v_px) == pytest.approx((level.u_px + 0.8, 1.5), abs=1e-9)
    across = uniform_part(_grid_field(u, v + 0.05, step))  # no relief along y
    assert across.reads_as_slope and across.bound_v_px < 1e-6
    # a flat field of noise: its mean is noise, no warning
    noise = uniform_part(_grid_field(0.02 * rng.standard_normal((ny, nx)),
                                     0.02 * rng.standard_normal((ny, nx)), step))
    assert not noise.reads_as_slope
    mean = motion_from_mean(_grid_field(u + 0.8, v + 1.5, step), "vertical")
    assert mean.source == "mean" and (mean.u_px, mean.v_px) == pytest.approx(
        (float(u.mean()) + 0.8, 1.5))


def test_compensation_refuses_both(rng) -> None:
    field = _grid_field(np.zeros((8, 8)), np.zeros((8, 8)))
    with pytest.raises(ValueError, match="not both"):
        compensated_displacements(PIVSettings(), np.zeros((32, 32)), np.zeros((32, 32)),
                                  camera="vertical", still=np.ones((32, 32), bool),
                                  remove_mean=True)
    assert field.valid.all()


# ----------------------------------------------------------------------------- rendered

BAND_PX, GAP_PX = 48, 16  # the still band at the left edge, and the gap to the region used


@pytest.fixture(scope="module")
def moved_run(tmp_path_factory) -> dict[str, Path]:
    """The 256 px OrX wave (A 0.3 mm, wavelength 10 mm over 10 mm of n = 1.49, 0.1 mm/px:
    2.56 wavelengths across) rendered, and a copy whose measurement shows a camera moved
    by (0.8, 1.5) px, with a band at the left edge not under the interface (the flat
    reference there: a dry margin)."""
    iface = {"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.3,
             "wavelength_mm": 10.0, "orientation_deg": 0.0}
    data = small_scene_dict(iface, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    root = tmp_path_factory.mktemp("motion")
    still_run = root / "still"
    render_run(scene_from_dict(data), still_run, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    ref = read_exr(image_path(still_run, "vertical", "flat_reference", "exr"))
    meas = read_exr(image_path(still_run, "vertical", "measurement", "exr"))
    still = np.zeros(ref.shape, bool)
    still[:, :BAND_PX] = True
    roi = np.zeros(ref.shape, bool)
    roi[:, BAND_PX + GAP_PX:] = True
    moved = root / "moved"
    shutil.copytree(still_run, moved)
    shifted = ndimage.shift(np.where(still, ref, meas).astype(np.float64),
                            (MOTION_PX[1], MOTION_PX[0]), order=3, mode="nearest")
    write_exr(image_path(moved, "vertical", "measurement", "exr"), shifted.astype(np.float32))
    write_mask(root / "still.png", still)
    write_mask(root / "roi.png", roi)
    return {"still": still_run, "moved": moved, "still_mask": root / "still.png",
            "roi": root / "roi.png"}


def _tilt_error_deg(run: Path) -> float:
    """The angle between the planes fitted to the reconstructed and the exact heights."""
    hm = HeightMaps.read(run / "recon" / "fsss")
    m = hm.fields["mask"].astype(bool)
    xx, yy = np.meshgrid(hm.x_mm, hm.y_mm)
    a = np.column_stack([np.ones(m.sum()), xx[m], yy[m]])
    rec = np.linalg.lstsq(a, hm.elevation_mm["fsss"][m], rcond=None)[0]
    true = np.linalg.lstsq(a, hm.true_mm[m], rcond=None)[0]
    return math.degrees(math.atan(math.hypot(rec[1] - true[1], rec[2] - true[2])))


def _fsss(run: Path, roi: Path, **kw) -> tuple[float, object]:
    res = reconstruct_fsss(run, FSSSRunSettings(window_px=WINDOW,
                                                mask_files={"vertical": str(roi)}, **kw),
                           progress=False, figures=False)
    return _tilt_error_deg(run), res


@pytest.fixture(scope="module")
def pure_shift_bias(moved_run) -> float:
    """PIV's error (px) on the reference shifted as a whole by the motion, as the moved
    run's measurement was: its sub-pixel bias at this fraction of a pixel."""
    ref = load_run(moved_run["still"]).image("vertical", "flat_reference").astype(np.float64)
    pure = piv(ref, ndimage.shift(ref, (MOTION_PX[1], MOTION_PX[0]), order=3, mode="nearest"),
               settings=PIVSettings(window_px=WINDOW))
    return math.hypot(float(np.mean(pure.u_px[pure.valid])) - MOTION_PX[0],
                      float(np.mean(pure.v_px[pure.valid])) - MOTION_PX[1])


def test_still_region_removes_the_tilt(moved_run, pure_shift_bias) -> None:
    roi = moved_run["roi"]
    base, r0 = _fsss(moved_run["still"], roi)
    plain, r1 = _fsss(moved_run["moved"], roi)
    mean, r2 = _fsss(moved_run["moved"], roi, remove_mean_displacement=True)
    fixed, r3 = _fsss(moved_run["moved"], roi,
                      still_mask_files={"vertical": str(moved_run["still_mask"])})
    print(f"\ntilt against the exact plane: unmoved {base:.4f} deg, moved {plain:.4f}, "
          f"mean removed {mean:.4f}, still region {fixed:.4f}; "
          f"motion {r3.diagnostics.camera_motion['vertical']}")
    h_star = r0.diagnostics.h_star_mm
    mm_px = 0.1
    # the motion read as a slope: atan(|d| mm/px / h*) = 2.9 deg
    assert plain == pytest.approx(math.degrees(math.atan(math.hypot(*MOTION_PX) * mm_px
                                                         / h_star)), rel=0.1)
    assert any("uniform part" in w and "--still-mask" in w for w in r1.warnings)
    assert not any("uniform part" in w for w in (*r0.warnings, *r2.warnings, *r3.warnings))
    # the mean removes the wave's own mean slope too (2.56 wavelengths across: measured
    # 0.79 deg), the still region does not
    assert mean > 0.3
    # what is left is PIV's sub-pixel bias on the still band's pure shift (one fraction of
    # a pixel, where the wave's field spreads over all): it bounds the tilt the estimate
    # leaves
    bias = pure_shift_bias
    assert fixed < base + math.degrees(math.atan(bias * mm_px / h_star))
    motion = r3.diagnostics.camera_motion["vertical"]
    assert motion["source"] == "still" and motion["n_vectors"] >= 50
    assert math.hypot(motion["u_px"] - MOTION_PX[0], motion["v_px"] - MOTION_PX[1]) \
        < bias + 3 * motion["spread_px"]
    assert r2.diagnostics.camera_motion["vertical"]["source"] == "mean"
    assert r0.diagnostics.camera_motion == {}


def test_cli_motion_options(moved_run, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    shutil.copytree(moved_run["moved"], run, ignore=shutil.ignore_patterns("recon"))
    roi, still = str(moved_run["roi"]), str(moved_run["still_mask"])
    base = ["reconstruct", str(run), "--window", "16x24", "-q", "--no-figures",
            "--mask", roi, "--mask-sense", "keep"]
    # bad input: one line on stderr, exit 2, nothing written
    for extra, match in ((["--still-mask", str(tmp_path / "none.png")], "file not found"),
                         (["--still-mask", still, "--remove-mean-displacement"], "not both"),
                         (["--still-mask", "vertical="], "expected [CAMERA=]FILE"),
                         (["--method", "stereo", "--remove-mean-displacement"], "fsss only")):
        assert main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1
        assert not (run / "recon").exists()
    assert main([*base, "--still-mask", f"vertical={still}"]) == 0
    assert "uniform part" not in capsys.readouterr().err
    result = json.loads((run / "recon" / "fsss" / "result.json").read_text())
    motion = result["diagnostics"]["camera_motion"]["vertical"]
    assert motion["source"] == "still" and abs(motion["v_px"] - 1.5) < 0.05
    assert result["settings"]["still_mask_files"] == {"vertical": still}
    assert result["diagnostics"]["grid_plane"] == "interface"
    assert main(base) == 0
    assert "uniform part" in capsys.readouterr().err


def test_setup_still_region(moved_run, pure_shift_bias, tmp_path) -> None:
    """A lab's setup marks the still region as a polygon: the import stores it with the run
    and FS-SS takes the motion from it without any option."""
    from fslab.labsetup import setup_from_dict
    from fslab.reconstruct.labimport import import_run
    from fslab.rundir.imageio import write_tiff

    run = load_run(moved_run["moved"])
    lab = tmp_path / "lab"
    lab.mkdir()
    images = {n: run.image("vertical", n) for n in ("flat_reference", "measurement")}
    top = max(float(im.max()) for im in images.values())  # the rendered range goes past 1
    for name, image in images.items():
        write_tiff(lab / f"{name}.tif", image / top)
    cams = run.scene.cameras
    band = f"[[0, 0], [{BAND_PX - 1}, 0], [{BAND_PX - 1}, 255], [0, 255]]"
    lines = ["[interface]", f"mean_height_mm = {run.scene.depth_mm}",
             "[stack]", 'kind = "solid"', "index = 1.49", "footprint_mm = [40, 40]",
             "[cameras.vertical]", f"distance_mm = {cams.distance_mm}",
             f"focal_length_mm = {cams.focal_length_mm}",
             f"pixel_pitch_um = {cams.pixel_pitch_um}",
             'flat_reference = "flat_reference.tif"', 'measurement = "measurement.tif"',
             f"mask_polygon_px = [[{BAND_PX + GAP_PX}, 0], [255, 0], [255, 255], "
             f"[{BAND_PX + GAP_PX}, 255]]",
             f"still_polygon_px = {band}"]
    setup = tmp_path / "setup.toml"
    setup.write_text("\n".join(lines) + "\n")
    out = import_run(setup, lab, tmp_path / "imported", progress=False)
    still = load_run(out).still_mask("vertical")
    assert still is not None and still[:, :BAND_PX].all() and not still[:, BAND_PX + 1:].any()
    res = reconstruct_fsss(out, FSSSRunSettings(window_px=WINDOW), progress=False,
                           figures=False)
    motion = res.diagnostics.camera_motion["vertical"]
    assert motion["source"] == "still" and motion["n_vectors"] >= 50
    # through 16-bit TIFFs, within the PIV's bias on a pure shift and the vectors' spread
    assert math.hypot(motion["u_px"] - MOTION_PX[0], motion["v_px"] - MOTION_PX[1]) \
        < pure_shift_bias + 3 * motion["spread_px"]
    assert not any("uniform part" in w for w in res.warnings)
    # one line for a bad still region in the setup
    base = {"interface": {"mean_height_mm": 10.0}, "stack": {"kind": "solid", "index": 1.49}}
    cam = {"flat_reference": "f.tif", "measurement": "m.tif"}
    for extra, match in (({"still_polygon_px": [[0, 0], [1, 1]]},
                          r"cameras.vertical.still_polygon_px has 2 points"),
                         ({"still_polygon_px": [[0, 0], [9, 0], [9, 9]], "still_mask": "s.png"},
                          "give still_mask or still_polygon_px, not both"),
                         ({"still_polygon_px": "band"}, "still_polygon_px='band' is invalid")):
        with pytest.raises(ValueError, match=match):
            setup_from_dict({**base, "cameras": {"vertical": {**cam, **extra}}})


def test_stereo_still_region_per_camera(tmp_path) -> None:
    """Stereo: the left camera moved by (0.8, 1.5) px between its reference and its
    measurement; each camera's region outside the slab (the pattern seen directly in both
    images) gives its own motion, the left's removed, the right's nothing."""
    from fslab.reconstruct.truth import roi_mask
    from tests.reconstruct.test_engines_stereo import SMALL

    # a 16 mm slab in the 32 mm view: 8 mm margins where nothing refracts
    args = [a if a != "stack.footprint_mm=[30, 30]" else "stack.footprint_mm=[16, 16]"
            for a in SMALL]
    flat = tmp_path / "flat"
    assert main(["render", "flat_plexiglas_20mm", "-o", str(flat), *args]) == 0
    run = load_run(flat)
    moved = tmp_path / "moved"
    shutil.copytree(flat, moved)
    meas = run.image("left", "measurement").astype(np.float64)
    write_exr(image_path(moved, "left", "measurement", "exr"),
              ndimage.shift(meas, (MOTION_PX[1], MOTION_PX[0]), order=3,
                            mode="nearest").astype(np.float32))
    options = []
    for cam in ("left", "right"):
        still = ~ndimage.binary_dilation(roi_mask(run.truth(cam)), iterations=12)
        still[:, 48:-48] = False  # the margins left and right of the slab
        write_mask(tmp_path / f"still_{cam}.png", still)
        options += ["--still-mask", f"{cam}={tmp_path / f'still_{cam}.png'}"]
    base = ["reconstruct", "--method", "stereo", "--estimator", "dz", "-q", "--no-figures"]
    errors = {}
    for name, folder, extra in (("flat", flat, []), ("moved", moved, []),
                                ("still", moved, options)):
        assert main([*base[:1], str(folder), *base[1:], *extra]) == 0
        res = load_run(folder).result("stereo")
        errors[name] = res.estimators["dz"].value("mean_height_error_rel_pct")
    motion = res.diagnostics.camera_motion
    assert set(motion) == {"left", "right"}
    # PIV's bias on a pure shift of the left camera's reference, at this fraction of a px
    window = tuple(res.settings.window_px)
    ref = run.image("left", "reference").astype(np.float64)
    pure = piv(ref, ndimage.shift(ref, (MOTION_PX[1], MOTION_PX[0]), order=3, mode="nearest"),
               settings=PIVSettings(window_px=window))
    bias = math.hypot(float(np.mean(pure.u_px[pure.valid])) - MOTION_PX[0],
                      float(np.mean(pure.v_px[pure.valid])) - MOTION_PX[1])
    for cam, truth in (("left", MOTION_PX), ("right", (0.0, 0.0))):
        m = motion[cam]
        assert m["source"] == "still" and m["n_vectors"] >= 20
        assert math.hypot(m["u_px"] - truth[0], m["v_px"] - truth[1]) \
            < bias + 3 * m["spread_px"] / math.sqrt(m["n_vectors"]), (cam, m)
    # dz reads the motion along the stereo baseline (x): the level's change per px of u
    per_px = (errors["moved"] - errors["flat"]) / MOTION_PX[0]
    print(f"\nstereo dz level error: flat {errors['flat']:+.3f} %, moved {errors['moved']:+.3f} %, "
          f"still region {errors['still']:+.3f} %; {per_px:.2f} %/px; PIV bias {bias:.4f} px")
    assert abs(per_px) > 1.0
    # as close to the exact level as the unmoved pair's, give or take what PIV's bias on
    # the shift explains (in the still region's estimate and in the field's own
    # measurement of it). Measured: flat +0.090 %, moved +3.24 %, still region -0.008 %
    # (a whole-pixel motion (1, 2) px, estimated to 0.002 px, gives -0.007 %: the flat's
    # own 0.09 % changes with where the windows fall on the pattern)
    assert abs(errors["still"]) < abs(errors["flat"]) + 2 * bias * abs(per_px)


def test_a_slide_is_seen_larger_through_the_stack(rng) -> None:
    """With ``still_scale`` the still region's shift times it is the motion removed (a
    camera or backdrop that slid: seen through the stack the pattern moves by L / (L - D)
    times its pixels beside it); the record says by how much."""
    ref = ndimage.gaussian_filter(rng.random((160, 192)), 1.2).astype(np.float32)
    meas = ndimage.shift(ref, (MOTION_PX[1], MOTION_PX[0]), order=3, mode="mirror")
    still = np.zeros(ref.shape, bool)
    still[:, :64] = True
    settings = PIVSettings(window_px=(16, 16))
    kwargs = {"camera": "vertical", "mask": ~still, "still": still}
    turn, m_turn, _ = compensated_displacements(settings, ref, meas, **kwargs)
    slide, m_slide, _ = compensated_displacements(settings, ref, meas, still_scale=1.02,
                                                  **kwargs)
    assert m_turn is not None and m_slide is not None
    assert m_turn.scale == 1.0 and m_slide.scale == 1.02
    assert m_slide.u_px == pytest.approx(1.02 * m_turn.u_px, rel=1e-12)
    assert m_slide.v_px == pytest.approx(1.02 * m_turn.v_px, rel=1e-12)
    # this pair moved by the same pixels everywhere: the slide's removal leaves 2 % of it
    ok = turn.valid & slide.valid
    assert float(np.mean(turn.v_px[ok])) == pytest.approx(0.0, abs=0.01)
    assert float(np.mean(slide.v_px[ok])) == pytest.approx(-0.02 * MOTION_PX[1], abs=0.01)


def test_still_motion_options_are_refused_where_they_mean_nothing(moved_run, tmp_path,
                                                                  capsys) -> None:
    run = tmp_path / "run"
    shutil.copytree(moved_run["moved"], run, ignore=shutil.ignore_patterns("recon"))
    for extra, match in ((["--still-motion", "slide"], "with a still region"),
                         (["--method", "stereo", "--still-motion", "slide"], "only --method fsss")):
        assert main(["reconstruct", str(run), "-q", "--no-figures", *extra]) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1
        assert not (run / "recon").exists()
    with pytest.raises(ValueError, match=r"^fsss\.still_motion='tilt' is invalid"):
        FSSSRunSettings(still_motion="tilt")  # type: ignore[arg-type]
