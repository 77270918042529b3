"""The film's and the print's effects (:mod:`fslab.render.film`) on arrays, against hand
calculations."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.special import erf

from fslab.camera import PinholeCamera
from fslab.render import film
from fslab.render.sensor import apply_sensor, digitise
from fslab.sections import CameraSetup, Imperfections, SensorSettings


def _vertical(resolution: int = 128) -> PinholeCamera:
    """A 128 px vertical camera at 1600 mm (f = 200 mm) seeing 0.1 mm per pixel on z = 0."""
    setup = CameraSetup(resolution_px=resolution, pixel_pitch_um=0.1 / 7.0 * 1000.0)
    return setup.cameras(["vertical"])["vertical"]


def test_the_gain_field_has_its_mean_its_peak_to_peak_and_its_direction() -> None:
    g = film.gain_field((60, 80), -50.0, 10.0, 30.0)
    assert g is not None
    # linear in u and v on a symmetric grid: the mean is the mean factor (1 - 0.5)
    assert float(g.mean()) == pytest.approx(0.5, rel=1e-12)
    # from the first to the last pixel centre along 30 deg: 10 % of the mean
    assert float(g.max() - g.min()) == pytest.approx(0.05, rel=1e-12)
    gv, gu = np.gradient(g)
    assert math.degrees(math.atan2(float(gv.mean()), float(gu.mean()))) == pytest.approx(30.0)
    uniform = film.gain_field((4, 5), 25.0)
    assert uniform is not None and np.all(uniform == 1.25)
    assert film.gain_field((4, 5), 0.0, 0.0, 45.0) is None


def test_the_response_is_gamma_offset_and_clip() -> None:
    x = np.linspace(-0.1, 1.2, 27)
    out = film.respond(x, gamma=1 / 2.2, offset=0.03, saturation=0.9)
    want = np.minimum(0.03 + np.clip(x, 0, None) ** (1 / 2.2), 0.9)
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-15)
    assert out[0] == pytest.approx(0.03) and out[-1] == 0.9


@pytest.mark.parametrize("bits", [8, 10, 12])
def test_rounding_to_bits_is_the_adc_of_physical_mode(bits: int) -> None:
    """``sensor_bits`` rounds to half a level, and with the same :func:`digitise` as the
    sensor's ADC (the electrons of :func:`apply_sensor` drawn again from its seed)."""
    ramp = np.linspace(0.0, 1.0, 4001)[None, :]
    rounded = film.develop(ramp, Imperfections(sensor_bits=bits)).astype(np.float64)
    levels = 2**bits - 1
    assert np.max(np.abs(rounded - ramp)) <= 0.5 / levels + 1e-7  # half a level (float32)
    assert np.allclose(rounded * levels, np.rint(rounded * levels), atol=levels * 1e-7)
    s = SensorSettings(bit_depth=bits)
    rng = np.random.default_rng([s.seed, 3])
    electrons = rng.poisson(ramp * s.exposure * s.full_well_e).astype(np.float64)
    electrons += rng.normal(0.0, s.read_noise_e, size=electrons.shape)
    np.testing.assert_array_equal(apply_sensor(ramp, s, stream=3),
                                  digitise(electrons / s.full_well_e, bits))


def test_jpeg_is_opencvs_8_bit_round_trip() -> None:
    import cv2

    rng = np.random.default_rng(0)
    image = np.clip(0.5 + 0.3 * rng.standard_normal((64, 64)), 0, 1)
    from scipy.ndimage import gaussian_filter

    image = gaussian_filter(image, 1.0)  # a pattern's dots, resolved over a few pixels
    out = film.jpeg(image, 90)
    eight = digitise(image, 8).astype(np.uint8)
    _, data = cv2.imencode(".jpg", eight, [cv2.IMWRITE_JPEG_QUALITY, 90])
    np.testing.assert_array_equal(out * 255, cv2.imdecode(data, cv2.IMREAD_GRAYSCALE))
    err = {q: float(np.sqrt(np.mean((film.jpeg(image, q) - image) ** 2))) for q in (20, 90, 100)}
    # quality 100 is nearly the 8-bit rounding alone (RMS 1 / (255 sqrt 12) = 0.0011)
    assert err[100] < 2 / 255 and err[100] < err[90] < err[20]


def test_develop_leaves_an_image_alone_when_nothing_acts() -> None:
    image = np.random.default_rng(1).random((8, 8)).astype(np.float32)
    assert film.develop(image, Imperfections()) is image
    out = film.develop(image, Imperfections(sensor_gamma=0.5, sensor_bits=8))
    np.testing.assert_array_equal(out, (digitise(np.sqrt(image.astype(np.float64)), 8)
                                        / 255).astype(np.float32))


def test_contrast_lightens_the_dots_and_keeps_the_clear_print() -> None:
    texture = np.array([[0.0, 1.0, 0.25]], dtype=np.float32)
    out = film.printed(texture, 0.01, contrast=0.6)
    np.testing.assert_allclose(out, [[0.4, 1.0, 1.0 - 0.6 * 0.75]], rtol=1e-6)
    assert film.printed(texture, 0.01) is texture


@pytest.mark.parametrize("blur_mm", [0.012, 0.05])  # 1.2 texels (spectral), 5 (sampled)
def test_a_print_blur_turns_an_edge_into_an_error_function(blur_mm: float) -> None:
    texel = 0.01
    x_mm = (np.arange(400) - 199.5) * texel
    step = np.tile((x_mm > 0).astype(np.float32), (6, 1))
    out = film.printed(step, texel, blur_mm=blur_mm)[3, 100:300].astype(np.float64)
    want = 0.5 * (1 + erf(x_mm[100:300] / (math.sqrt(2) * blur_mm)))
    # the step is sampled at texel centres, so its blur is the midpoint rule of the error
    # function's integral, whose end at the edge is off by at most h^2 / 24 max|g'| with
    # g' the Gaussian's slope, 1 / (sigma^2 sqrt(2 pi e)) (h = 1 texel); 10 % on top for
    # the rule's higher terms, the kernel's truncation at 4 sigma and the float32 texture
    # (measured 0.98 of the bound at 1.2 texels, where the transfer function acts, 1.03 at 5)
    sigma = blur_mm / texel
    bound = 1.0 / (24 * sigma**2 * math.sqrt(2 * math.pi * math.e))
    assert np.max(np.abs(out - want)) < 1.1 * bound


def test_a_disc_covers_its_projected_area_at_its_projected_centre() -> None:
    cam = _vertical()
    z = 10.0
    disc = (1.3, -0.7, 1.5)
    cover = film.occluder_coverage(cam, disc_mm=disc, z_disc_mm=z)
    # a vertical pinhole at distance D above z = 0 sees a plane at z with f_px / (D - z)
    scale = cam.fx_px / (cam.centre_mm[2] - z)
    area = math.pi * (disc[2] * scale) ** 2
    partial = np.count_nonzero((cover > 0) & (cover < 1))
    # 4 x 4 samples a pixel: an edge pixel's coverage is off by at most 1/8 of it, and the
    # errors of the edge pixels partly cancel
    assert abs(float(cover.sum()) - area) < partial / 8
    assert abs(float(cover.sum()) - area) < 0.01 * area
    v, u = np.indices(cover.shape)
    centre = cam.project(np.array([[disc[0], disc[1], z]]))[0]
    assert float((cover * u).sum() / cover.sum()) == pytest.approx(centre[0], abs=0.02)
    assert float((cover * v).sum() / cover.sum()) == pytest.approx(centre[1], abs=0.02)
    assert np.all(cover[np.hypot(u - centre[0], v - centre[1]) < disc[2] * scale - 1] == 1)
    assert np.all(cover[np.hypot(u - centre[0], v - centre[1]) > disc[2] * scale + 1] == 0)


def test_a_needle_through_a_distorted_lens_covers_where_the_lens_projects_it() -> None:
    cam = dataclasses.replace(_vertical(), k1=800.0)  # 0.6 % at the sensor's corner
    needle = (-0.25, 0.25, -3.0, 6.0)
    z = 8.0
    cover = film.occluder_coverage(cam, needle_mm=needle, z_needle_mm=z)
    corners = cam.project(np.array([[needle[0], needle[2], z], [needle[1], needle[3], z]]))
    ideal = dataclasses.replace(cam, k1=0.0).project(
        np.array([[needle[0], needle[2], z], [needle[1], needle[3], z]]))
    assert np.max(np.abs(corners - ideal)) > 0.3  # the lens moves it visibly
    # the rows of the needle's middle: covered over the projected width
    row = round(float(corners[0, 1] + corners[1, 1]) / 2)
    width = float(cover[row].sum())
    u0, u1 = (cam.project(np.array([[x, (needle[2] + needle[3]) / 2, z]]))[0, 0]
              for x in needle[:2])
    assert width == pytest.approx(u1 - u0, abs=2 / 8)  # two edge pixels, 1/8 each
    ones = np.nonzero(cover[:, round(float(u0 + u1) / 2)] == 1)[0]
    # its ends, whole pixels from the projected ends inwards (v falls as y rises)
    top, bottom = sorted(corners[:, 1])
    assert ones.min() == pytest.approx(top, abs=1.0)
    assert ones.max() == pytest.approx(bottom, abs=1.0)


def test_occlude_paints_the_covered_fraction() -> None:
    image = np.full((2, 2), 0.8)
    cover = np.array([[0.0, 0.25], [1.0, 0.5]])
    np.testing.assert_allclose(film.occlude(image, cover, 0.2),
                               [[0.8, 0.65], [0.2, 0.5]], rtol=1e-6)


@pytest.mark.parametrize(("field", "value", "allowed"), [
    ("sensor_bits", 9, "0 (off), 8, 10, 12, 14 or 16"),
    ("jpeg_quality", 101, "0..100"),
    ("occluder_disc_mm", [1.0, 2.0], "three numbers"),
    ("occluder_needle_mm", [2.0, 1.0, 0.0, 1.0], "x0 < x1"),
    ("print_contrast", 0.0, "0 < value <= 1"),
    ("sensor_gamma", 0.0, "0.1 <= value <= 10"),
    ("measurement_gain_pct", -100.0, "-95 <= value <= 400"),
    ("backdrop_shift_mm", 0.5, "two numbers"),
])
def test_a_bad_film_value_is_one_line_naming_it(field: str, value: object, allowed: str) -> None:
    with pytest.raises(ValueError, match=rf"imperfections\.{field}") as info:
        Imperfections(**{field: value})
    assert allowed in str(info.value) and "\n" not in str(info.value)


def test_each_film_field_is_an_active_imperfection() -> None:
    on = {"measurement_gain_pct": -50.0, "measurement_gain_field_pct": 3.0,
          "backdrop_shift_mm": (0.05, 0.0), "sensor_gamma": 0.45, "sensor_offset": 0.02,
          "sensor_saturation": 0.9, "sensor_bits": 8, "jpeg_quality": 90,
          "occluder_disc_mm": (0.0, 0.0, 2.0), "occluder_needle_mm": (0.0, 1.0, 0.0, 5.0),
          "print_blur_mm": 0.05, "print_contrast": 0.7}
    assert not Imperfections().active
    for name, value in on.items():
        assert Imperfections(**{name: value}).active, name
