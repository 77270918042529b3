"""Fast checkerboard demodulation against exact displacements: synthetic pairs of a
sinusoidal checkerboard (:mod:`tests.reconstruct._pairs`), and a rendered pair against the
run's exact truth."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fslab.reconstruct.correspondence import displacement_between
from fslab.reconstruct.fcd import (
    MAX_RADIUS,
    REASONS,
    FCDResult,
    FCDSettings,
    auto_radius,
    fcd,
    find_carriers,
)
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import load_run
from tests.reconstruct._pairs import Field, N, Pattern, X, Y
from tests.reconstruct._pairs import pair as synthetic_pair
from tests.render._scenes import small_scene_dict

PERIOD_PX = 8.0
A = 2 * math.pi / PERIOD_PX


def board(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A sinusoidal checkerboard of period 8 px along its sides."""
    return 0.5 + 0.25 * (np.cos(A * (x + y)) + np.cos(A * (x - y)))


def pair(field_: Field, pattern: Pattern = board
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return synthetic_pair(field_, pattern)


def errors(r: FCDResult, ut: np.ndarray, vt: np.ndarray) -> np.ndarray:
    return np.hypot(r.u_px - ut, r.v_px - vt)[r.valid]


EVERY_PIXEL = FCDSettings(step_px=1)


def quiet(reference: np.ndarray, measurement: np.ndarray,
          settings: FCDSettings = EVERY_PIXEL, **kwargs: object) -> FCDResult:
    """Every pixel's displacement, any warning an error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return fcd(reference, measurement, settings, **kwargs)  # type: ignore[arg-type]


def test_the_carriers_are_the_checkerboards_diagonals() -> None:
    k1, k2 = find_carriers(board(X, Y))
    assert k1 == pytest.approx((A, A)) and k2 == pytest.approx((-A, A))
    k1, _ = find_carriers(board(X, Y), period_px=PERIOD_PX)
    assert k1 == pytest.approx((A, A))
    noise = np.random.default_rng(0).random((N, N))
    with pytest.raises(ValueError, match=r"no periodic backdrop") as info:
        find_carriers(noise)
    assert "\n" not in str(info.value)


def test_a_uniform_shift_is_exact() -> None:
    ref, meas, ut, vt = pair(lambda x, y: (0.7 + 0 * x, -0.4 + 0 * x))
    r = quiet(ref, meas)
    # the carriers' phases move by k . u exactly; what is left is float32 round-off and
    # the edge taper's leakage (measured 1.6e-4 px RMS at the automatic 0.7 |k|, 7e-5
    # at 0.5)
    assert np.sqrt(np.mean(errors(r, ut, vt) ** 2)) < 5e-4
    assert r.valid.mean() > 0.8  # all but the first band-pass kernel from each edge
    assert r.masked["edge"] > 0 and r.masked["beyond_period"] == 0


def test_a_smooth_field_at_the_midpoints() -> None:
    """1 px along x, 0.5 px along y (not periodic across the image), 64-80 px waves."""
    ref, meas, ut, vt = pair(lambda x, y: (np.sin(2 * np.pi * x / 64) + 0.3,
                                           0.5 * np.cos(2 * np.pi * y / 80)))
    r = quiet(ref, meas)
    e = errors(r, ut, vt)
    # what is left is the ringing of the edges the taper damps (0.013 px without it):
    # measured 8.4e-4 px RMS, 0.08 % of the field (8.9e-4 at 0.5 |k|)
    assert np.sqrt(np.mean(e**2)) < 2e-3 and e.max() < 1e-2
    # with the displacement placed at the measurement point instead, as the published
    # method leaves it, the error would be the field's change over half the
    # displacement, up to 0.5 * 1 px * (2 pi / 64) = 0.05 px (measured 0.036)
    u_meas, v_meas = np.sin(2 * np.pi * X / 64) + 0.3, 0.5 * np.cos(2 * np.pi * Y / 80)
    assert np.hypot(r.u_px - u_meas, r.v_px - v_meas)[r.valid].max() > 0.02


def test_no_pixel_within_a_kernel_of_the_callers_mask() -> None:
    """A field that jumps (a slab's rim): the left half kept, the right half masked."""
    ref, meas, ut, vt = pair(lambda x, y: (np.where(x < 128, 0.3, -0.9) + 0 * y,
                                           np.where(x < 128, -0.2, 0.5) + 0 * y))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the jump is unexplained: masked
        masked = fcd(ref, meas, EVERY_PIXEL, mask=X < 128)
        whole = fcd(ref, meas, EVERY_PIXEL)
    near = (X < 128) & (X > 128 - masked.kernel_px)
    # without the mask the band-pass carries the right half's field into the left within
    # a kernel of the jump (measured up to 0.42 px of the 1.3 px jump; 0.49 at 0.5 |k|)
    assert np.hypot(whole.u_px - ut, whole.v_px - vt)[whole.valid & near].max() > 0.3
    assert not (masked.valid & near).any() and masked.masked["edge"] > near.sum()
    # beyond it, the top-hat band-pass's ringing (Gibbs) of the jump: measured 0.039 px
    # one kernel away (0.035 at 0.5 |k|), 3 % of the jump, falling as 1 / distance
    assert errors(masked, ut, vt).max() < 0.05 and masked.valid.mean() > 0.3  # of 0.5 kept


def test_a_period_of_few_pixels_is_warned_about() -> None:
    k = 2 * math.pi / 5.0  # 5 px squares' period: the odd harmonics alias
    fine = 0.5 + 0.25 * (np.cos(k * (X + Y)) + np.cos(k * (X - Y)))
    with pytest.warns(RuntimeWarning, match=r"period is 5.0 px, under 6 px"):
        fcd(fine, fine)
    quiet(board(X, Y), board(X, Y))  # 8 px: no warning


def test_a_chirped_carrier_uses_its_local_wavevector() -> None:
    """A carrier whose period changes across the image by 20 % (a tilted camera's
    perspective): the local wavevector keeps the error at the uniform carrier's."""
    def chirped(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        s = x * (1 + 0.2 * x / N)
        return 0.5 + 0.25 * (np.cos(A * (s + y)) + np.cos(A * (s - y)))

    ref, meas, ut, vt = pair(lambda x, y: (0.6 + 0 * x, 0.3 + 0 * x), chirped)
    r = quiet(ref, meas)
    # a single wavevector would be off by up to 20 % of it across the image, and so
    # the displacement (0.12 px); measured 2.5e-4 px RMS (2.2e-4 at 0.5 |k|)
    assert np.sqrt(np.mean(errors(r, ut, vt) ** 2)) < 2e-3


def test_beyond_half_a_period_is_masked_or_unwrapped() -> None:
    """A bump of 5 px (0.44 of the carriers' 5.66 px period along them) in a still field."""
    ref, meas, ut, vt = pair(lambda x, y: (5.0 * np.exp(-((x - 128) ** 2 + (y - 128) ** 2)
                                                         / (2 * 40.0**2)), 0 * x))
    with pytest.warns(RuntimeWarning, match=r"moved by more than 0.4 of a carrier period"):
        r = fcd(ref, meas, FCDSettings(step_px=1))
    assert r.masked["beyond_period"] > 0
    assert errors(r, ut, vt).max() < 1e-2  # what is returned is right (measured 4.4e-4 px)
    assert not r.valid[128, 128]  # the bump's top is not returned
    followed = quiet(ref, meas, FCDSettings(unwrap=True, step_px=1))
    assert followed.valid[128, 128] and errors(followed, ut, vt).max() < 1e-2


def test_a_phase_wrapped_beyond_a_turn_is_masked_not_returned_wrong() -> None:
    """A bump of 7 px: 0.875 of the 8 px period along x, so the carriers' phases pass
    half a turn and wrap to 0.125 of a turn at the top, which looks small."""
    ref, meas, ut, vt = pair(lambda x, y: (7.0 * np.exp(-((x - 128) ** 2 + (y - 128) ** 2)
                                                         / (2 * 40.0**2)), 0 * x))
    with pytest.warns(RuntimeWarning, match=r"moved by more than 0.4 of a carrier period"):
        r = fcd(ref, meas, FCDSettings(step_px=1))
    # the wrapped top would read -1 px instead of 7: what is returned is the bump's flank
    # below 0.4 of a period (measured 4e-4 px at most, as for the bump of 5 px)
    assert errors(r, ut, vt).max() < 1e-2
    top = np.hypot(X - 128, Y - 128) < 30  # where the bump is over 0.6 of a period
    assert not (r.valid & top).any()
    assert (r.reason[top] == REASONS.index("beyond_period")).all()
    # what is masked is no more than what lies beyond the limit (a kernel's margin)
    beyond = np.abs(ut) > 0.4 * PERIOD_PX
    assert r.valid[~beyond & (np.hypot(X - 128, Y - 128) < 100)].mean() > 0.9
    followed = quiet(ref, meas, FCDSettings(unwrap=True, step_px=1))
    assert followed.valid[128, 128] and errors(followed, ut, vt).max() < 1e-2


@pytest.mark.parametrize(("amplitude", "wavelength"), [(2.5, 14.0), (6.0, 32.0), (1.5, 8.0)])
def test_crossing_rays_are_masked_not_returned_wrong(amplitude: float,
                                                     wavelength: float) -> None:
    """|du/dx| of 1.1-1.2 (the map from the pattern to the image folds) at 2.5 and
    6 px, and a field as fine as the period itself."""
    ref, meas, ut, vt = pair(lambda x, y: (amplitude * np.sin(2 * np.pi * x / wavelength),
                                           0 * x))
    with pytest.warns(RuntimeWarning, match=r"no connected region|not explained"):
        r = fcd(ref, meas, FCDSettings(step_px=1))
    assert errors(r, ut, vt).size == 0 or errors(r, ut, vt).max() < 0.05


def test_a_rendered_checkerboard_against_the_truth(tmp_path: Path) -> None:
    """FS-SS's pair of a 0.05 mm cosine over 10 mm of n = 1.49 (256 px at 0.1 mm/px; up to
    1 px) over a checkerboard of 0.8 mm, 8 px: the engine against the exact midpoint
    truth."""
    data = small_scene_dict({"kind": "cosine", "mean_height_mm": 10.0, "amplitude_mm": 0.05,
                             "wavelength_mm": 10.0}, resolution=256, index=1.49)
    data["cameras"]["pixel_pitch_um"] = 0.1 / 7.0 * 1000.0
    data["pattern"] = {"kind": "checkerboard", "size_mm": [40.0, 40.0], "period_mm": 0.8}
    render_run(scene_from_dict(data), tmp_path / "run", cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    run = load_run(tmp_path / "run")
    truth = run.truth("vertical")
    r = quiet(run.image("vertical", "flat_reference"), run.image("vertical", "measurement"),
              mask=truth.valid)
    d = displacement_between(truth.landing_flatref_mm, truth.landing_mm, X, Y)
    e = np.hypot(r.u_px - d[..., 0], r.v_px - d[..., 1])[r.valid]
    assert r.valid.mean() > 0.7
    # measured 0.017 px RMS at the automatic 0.7 |k| (0.016 px at 0.5 |k|; about the same
    # whatever the displacement, and with 64 samples per pixel as with 16): the floor of a
    # binary checkerboard, whose squares' harmonics the sensor's pixels alias into the
    # carriers' bands, which the wider band-pass lets more of in
    assert np.sqrt(np.mean(e**2)) < 0.02
    gain = np.polyfit(d[..., 0][r.valid], r.u_px[r.valid], 1)[0]
    assert gain == pytest.approx(1.0, abs=0.005)  # measured 0.9993 (0.9999 at 0.5 |k|)


def test_the_grid_steps_by_half_a_kernel() -> None:
    ref, meas, _, _ = pair(lambda x, y: (0.7 + 0 * x, -0.4 + 0 * x))
    r = fcd(ref, meas)
    # the automatic band-pass of a square-on checkerboard, 0.7 |k|: for 8 px squares a
    # kernel of 8 px / (0.7 sqrt 2) = 8.08 px, a step of 4 px
    assert r.filter_radius == pytest.approx(0.7)
    step = math.floor(r.kernel_px / 2)
    assert step == 4 and np.all(np.diff(r.x_px) == step) and r.shape == (len(r.y_px),
                                                                         len(r.x_px))
    full = quiet(ref, meas)
    rows, cols = r.y_px.astype(int), r.x_px.astype(int)
    np.testing.assert_array_equal(r.u_px, full.u_px[np.ix_(rows, cols)])
    assert r.support_px == (9, 9) and set(r.quality_fields()) == {"modulation", "reason"}


def test_bad_settings_and_inputs_one_line() -> None:
    for kwargs, match in (({"filter_radius": 0.9}, r"filter_radius=0.9 is out of range"),
                          ({"filter": "box"}, r"filter"),
                          ({"max_period_fraction": 0.5}, r"max_period_fraction=0.5"),
                          ({"period_px": 1.0}, r"period_px=1.0 is out of range")):
        with pytest.raises(ValueError, match=match) as info:
            FCDSettings(**kwargs)  # type: ignore[arg-type]
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=r"measurement shape \(8, 8\) differs"):
        fcd(board(X, Y), np.zeros((8, 8)))
    with pytest.raises(ValueError, match=r"non-finite"):
        fcd(board(X, Y), np.full((N, N), np.nan))


def test_the_band_pass_is_as_wide_as_the_carriers_allow() -> None:
    # square-on: the carriers sqrt(2) |k| apart, bands of 0.707 |k| would touch
    assert auto_radius(find_carriers(board(X, Y))) == pytest.approx(MAX_RADIUS)
    # a lattice skewed to 60 degrees (a camera's perspective): the carriers |k| apart
    a, b = (1.0, 0.0), (math.cos(math.pi / 3), math.sin(math.pi / 3))
    r = auto_radius((a, b))
    assert r <= 0.5 * math.dist(a, b) and r == pytest.approx(0.5, rel=0.02)
    ref, meas, _, _ = pair(lambda x, y: (0.7 + 0 * x, -0.4 + 0 * x))
    assert quiet(ref, meas, FCDSettings(filter_radius=0.5)).filter_radius == 0.5
    assert quiet(ref, meas).filter_radius == pytest.approx(MAX_RADIUS)


def _eight_bit(image: np.ndarray, gain: float = 1.0) -> np.ndarray:
    return np.clip(np.rint(255 * gain * image), 0, 255) / 255


def test_a_measurement_half_as_bright_in_8_bit() -> None:
    """A camera's film: the measurement half as bright as the reference, both 8-bit; a
    1.2 px ripple of 40 px (0.15 of a period along the carriers)."""
    ref, meas, ut, vt = pair(lambda x, y: (1.2 * np.sin(2 * np.pi * (x + 0.3 * y) / 40),
                                           0.6 * np.cos(2 * np.pi * y / 48)))
    same = quiet(_eight_bit(ref), _eight_bit(meas))
    dim = quiet(_eight_bit(ref), _eight_bit(meas, 0.5))
    assert dim.filter_radius == pytest.approx(MAX_RADIUS)
    # the same pixels (all but a kernel from the edges, measured 85.7 %) ...
    assert dim.valid.mean() > 0.85 and np.array_equal(dim.valid, same.valid)
    # ... and the same field, but for the dim image's coarser rounding: measured 0.0052 px
    # RMS against the truth (0.0042 px at full brightness, 0.0028 px in float)
    assert np.sqrt(np.mean(errors(dim, ut, vt) ** 2)) < 0.01
    # measured 0.9968, as in float: a 40 px ripple five kernels long
    gain = np.polyfit(ut[dim.valid], dim.u_px[dim.valid], 1)[0]
    assert gain == pytest.approx(1.0, abs=0.006)


def test_a_region_cut_off_is_a_warning_with_its_count() -> None:
    """A disc of backdrop inside a ring where the backdrop is lost (a floating object's
    rim): the disc's phases have no known whole turns."""
    ref, meas, _, _ = pair(lambda x, y: (0.5 + 0 * x, 0.2 + 0 * x))
    r2 = (X - 128) ** 2 + (Y - 128) ** 2
    meas = np.where((r2 > 40**2) & (r2 < 56**2), float(meas.mean()), meas)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = fcd(ref, meas, EVERY_PIXEL)
    said = [str(w.message) for w in caught]
    n = r.masked["cut_off"]
    assert n > 0.8 * math.pi * 30**2  # the disc, less a kernel's margin to the ring
    assert any(s.startswith(f"fcd: {n} px (") and "cut off from the largest" in s
               for s in said)
    assert any("lost the carriers' modulation" in s for s in said)
    assert r.reason[128, 128] == REASONS.index("cut_off") and not r.valid[128, 128]
    assert r.reason[5, 5] == REASONS.index("edge") and r.valid[128, 20]


def test_too_little_kept_says_what_keeps_more() -> None:
    """A field of 2.5 px at 14 px: the rays cross, nothing is kept at 0.5 |k|; the
    warning names the wider band-pass and the unwrapping."""
    ref, meas, _, _ = pair(lambda x, y: (2.5 * np.sin(2 * np.pi * x / 14.0), 0 * x))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fcd(ref, meas, FCDSettings(filter_radius=0.5))
    said = " ".join(str(w.message) for w in caught)
    assert "--fcd-radius 0.7" in said and "--fcd-unwrap" in said and "a mask" in said
