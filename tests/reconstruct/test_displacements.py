"""The per-pixel engines' shared tools: the midpoint resampling onto a grid and the
local statistics of the mismatch test."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fslab.reconstruct.displacements import (
    FFT_BLUR_SIGMA_PX,
    REDUCED_BLUR_SIGMA_PX,
    _blur,
    _fft_blur,
    flat_field,
    grid_lines,
    on_grid,
    to_midpoints,
)


def test_midpoints_on_a_grid_are_the_per_pixel_ones_there() -> None:
    ny, nx = 96, 128
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float32)
    u = (1.5 * np.sin(2 * np.pi * x / 50)).astype(np.float32)
    w = (0.7 * np.cos(2 * np.pi * y / 40)).astype(np.float32)
    good = np.ones((ny, nx), bool)
    good[40:44, 60:70] = False
    every = to_midpoints(u, w, good, at="measurement")
    rows, cols = grid_lines((ny, nx), 5)
    assert rows[0] == (ny - 1) % 5 // 2 and cols[0] == (nx - 1) % 5 // 2  # centred
    stepped = to_midpoints(u, w, good, at="measurement", step_px=5)
    at = np.ix_(rows, cols)
    for a, b in zip(every, stepped, strict=True):
        assert b.shape == (rows.size, cols.size)
        np.testing.assert_allclose(b, a[at], atol=2e-4)  # CONVERGED_PX, to float32
    grid = on_grid(*stepped, (rows, cols))
    assert np.isnan(grid["u_px"][~grid["valid"]]).all() and not grid["valid"].all()
    np.testing.assert_array_equal(grid["x_px"], cols)


@pytest.mark.parametrize("sigma", [FFT_BLUR_SIGMA_PX + 1, 41.0])
def test_a_wide_blur_in_fourier_space_is_opencvs(sigma: float) -> None:
    rng = np.random.default_rng(0)
    a = rng.random((300, 260)).astype(np.float32)
    a[:, :80] += 2.0  # an edge, and the mirrored borders
    ref = cv2.GaussianBlur(a, (0, 0), sigmaX=sigma, sigmaY=sigma,
                           borderType=cv2.BORDER_REFLECT)
    # OpenCV truncates its kernel at 4 sigma (a tail of 6e-5); float32 round-off
    assert np.abs(_blur(a, sigma) - ref).max() < 3e-4 * float(a.std())


@pytest.mark.parametrize("sigma", [2 * REDUCED_BLUR_SIGMA_PX, 118.0])
def test_a_wider_blur_on_a_reduced_image_is_the_transforms(sigma: float) -> None:
    rng = np.random.default_rng(1)
    a = rng.random((601, 523)).astype(np.float32)  # sizes no factor divides
    a[:, :150] += 2.0  # an edge of height 2, and the mirrored borders
    y, x = np.mgrid[0:601, 0:523]
    a += (0.5 * np.cos(2 * np.pi * x / (4 * sigma)) * np.cos(2 * np.pi * y / (6 * sigma))
          ).astype(np.float32)
    ref = _fft_blur(a, sigma)
    got = _blur(a, sigma)
    factor = int(sigma // REDUCED_BLUR_SIGMA_PX)
    # The reduction's two errors, for the edge (height 2, the blurred step's curvature at
    # most 0.242 * 2 / sigma²) and the cosine (amplitude 0.5): the bilinear enlargement,
    # factor² / 8 times the curvature, and the block average's extra variance factor² / 12,
    # which moves the step by its slope (0.4 * 2 / sigma) times the change of sigma
    # (factor² / 24 / sigma px) and the cosine by that of its gain; float32 round-off on top.
    curvature = 0.242 * 2 / sigma**2 + 0.5 * (2 * np.pi / (4 * sigma)) ** 2
    gain_change = 0.5 * 2 * np.pi**2 / 12 / (4 * sigma) ** 2  # d(gain) = 2 pi² f² d(var)
    bound = factor**2 * (curvature / 8 + 0.4 * 2 / sigma * (1 / (24 * sigma)) + gain_change)
    assert np.abs(got - ref).max() < bound + 1e-5 * float(np.abs(a).max())
    assert np.abs(got - ref).max() > 0  # the reduced path, not the transform


def _lit(image: np.ndarray, gain: float, offset: float, ramp: float) -> np.ndarray:
    """``image`` under another illumination: a gain, an offset and a smooth gain field
    of +-``ramp`` across it (a backlight's falloff, a flicker)."""
    ny, nx = image.shape
    y, x = np.mgrid[0:ny, 0:nx]
    field_ = 1 + ramp * np.cos(np.pi * x / (nx - 1)) * np.cos(0.5 * np.pi * y / (ny - 1))
    return gain * field_ * image + offset


def test_the_flat_field_is_blind_to_gain_and_offset() -> None:
    rng = np.random.default_rng(3)
    img = cv2.GaussianBlur(rng.random((200, 240)).astype(np.float32), (0, 0), 1.5)
    img = (0.5 + 0.2 * (img - img.mean()) / img.std()).astype(np.float32)  # a backdrop's
    flat = flat_field(img, 30.0)
    # zero local mean, unit local RMS contrast: the texture's own statistics over the
    # 30 px radius vary by a few %
    assert abs(float(flat.mean())) < 0.05 and abs(float(flat.std()) - 1) < 0.05
    # float32 local means: round-off
    np.testing.assert_allclose(flat_field(0.5 * img + 0.2, 30.0), flat, atol=1e-4)
    # a +-20 % gain field varying over the whole image: its curvature over the 30 px
    # radius, (sigma pi / 240)^2 / 2 * 0.2 = 1.5 % of the level, leaks into the local mean;
    # the level is 2.5 times the contrast: about 4 % of the contrast
    lit = flat_field(_lit(img, 0.5, 0.1, 0.2).astype(np.float32), 30.0)
    assert float(np.sqrt(np.mean((lit - flat) ** 2))) < 0.04
    # a region without pattern is not blown up to full contrast
    dark = img.copy()
    dark[:, :120] = 0.3 + 1e-3 * (img[:, :120] - img.mean())
    out = flat_field(dark, 30.0)
    assert float(np.abs(out[:, 20:60]).max()) < 0.1 * float(np.abs(out[:, 180:]).max())


def _engines() -> list[tuple[str, object]]:
    from fslab.reconstruct.fcd import FCDSettings
    from fslab.reconstruct.flow import FlowSettings
    from fslab.reconstruct.piv import PIVSettings

    return [("fcd", FCDSettings()), ("flow", FlowSettings()),
            ("piv", PIVSettings(window_px=(24, 24), n_passes=2))]


@pytest.mark.parametrize(("name", "engine"), _engines(), ids=lambda e: str(e)[:4])
def test_every_engine_is_blind_to_gain_and_offset(name: str, engine: object) -> None:
    """The same pair with the measurement half as bright, offset and under a +-20 % gain
    field gives the same valid points and the same displacements."""
    from fslab.reconstruct.engines import displacements
    from tests.reconstruct._pairs import X, Y, pair, speckle

    def wave(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return 0.8 * np.sin(2 * np.pi * x / 90), 0.5 * np.cos(2 * np.pi * y / 110)

    if name == "fcd":
        k = 2 * np.pi / 8.0
        ref, meas, _, _ = pair(wave, lambda x, y: 0.5 + 0.25 * (np.cos(k * (x + y))
                                                              + np.cos(k * (x - y))))
    else:
        ref, meas, _, _ = pair(wave, speckle())
    assert X.shape == ref.shape and Y.shape == ref.shape
    same = displacements(engine, ref, meas)  # type: ignore[arg-type]
    for ramp in (0.0, 0.2):
        lit = displacements(engine, ref, _lit(meas, 0.5, 0.05, ramp))  # type: ignore[arg-type]
        both = same.valid & lit.valid
        diff = np.hypot(same.u_px - lit.u_px, same.v_px - lit.v_px)[both]
        assert np.array_equal(same.valid, lit.valid) and same.valid.mean() > 0.8
        # a gain and an offset: the same to round-off (FCD measured 5e-5 px RMS); the
        # flow's DIS takes 8-bit images, which the two pairs round differently: within its
        # floor on a uniform shift (test_flow.py's bound, 0.03 px; measured 0.016 px with
        # the gain field). PIV under the gain field: its windows' correlation is weighted by
        # the gain's slope across them, within its own floor (measured 0.014 px)
        bound = 1e-3 if ramp == 0 and name != "flow" else 0.03
        assert float(np.sqrt(np.mean(diff**2))) < bound, (ramp, diff)


def test_the_engines_warnings_are_recorded_and_nothing_valid_is_one_line() -> None:
    import warnings

    from fslab.reconstruct.engines import displacements, engine_diagnostics
    from fslab.reconstruct.fcd import FCDSettings
    from tests.reconstruct._pairs import X, Y, pair

    k = 2 * np.pi / 8.0

    def board(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return 0.5 + 0.25 * (np.cos(k * (x + y)) + np.cos(k * (x - y)))

    ref, meas, _, _ = pair(lambda x, y: (0.4 + 0 * x, 0 * x), board)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # recorded, not shown
        res = displacements(FCDSettings(), ref, meas, mask=X < 200)
    assert any("within a band-pass kernel of the image's edge or of the mask" in w
               for w in res.warnings)
    info = engine_diagnostics(res, X < 200)
    assert info["engine"] == "fcd" and info["masked"]["mask"] == int((X >= 200).sum())
    # the valid share is of the points the mask keeps: all but a kernel from its edges
    # (8 px of 200 x 256: 88 %), against 200 / 256 of the grid at most
    assert info["valid_pct"] > 85 and engine_diagnostics(res)["valid_pct"] < 100 * 200 / 256
    assert info["filter_radius_auto"] and info["warnings"] == list(res.warnings)
    # the measurement a different backdrop: nothing valid, one line saying what was dropped
    # and what would keep more
    other = board(X * 1.37 + 5 * np.sin(Y / 9), Y * 0.71)
    with pytest.raises(ValueError, match=r"^fcd: no valid displacement \(fcd: ") as info_:
        displacements(FCDSettings(filter_radius=0.5), ref, other)
    assert "\n" not in str(info_.value) and "--fcd-radius 0.7" in str(info_.value)


def test_a_per_pixel_engines_quality_figure(tmp_path: object) -> None:
    from pathlib import Path

    from fslab.reconstruct.fcd import REASONS, fcd
    from fslab.reconstruct.figures import plot_engine_quality
    from tests.reconstruct._pairs import X, pair

    k = 2 * np.pi / 8.0
    ref, meas, _, _ = pair(lambda x, y: (0.4 + 0 * x, 0 * x),
                           lambda x, y: 0.5 + 0.25 * (np.cos(k * (x + y)) + np.cos(k * (x - y))))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the mask's margin
        r = fcd(ref, meas, mask=X < 200)
    assert {REASONS[c] for c in np.unique(r.reason)} >= {"valid", "mask", "edge"}
    out = plot_engine_quality([("vertical", r.x_px, r.y_px, r.quality_fields(), r.valid)],
                              Path(str(tmp_path)) / "quality.png",
                              categories={"reason": REASONS}, title="FCD")
    assert out.is_file() and out.stat().st_size > 10_000
