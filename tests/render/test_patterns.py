"""Tests of fslab.render.patterns against analytic truth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from fslab.render.patterns import (
    PATTERN_KINDS,
    CalibrationTarget,
    Checkerboard,
    CheckerboardTarget,
    RandomDots,
    backlit,
    pattern_from_config,
    random_dots,
    raster,
    raster_shape,
    texel_centers_mm,
)

# ----------------------------------------------------------------------------- raster grid


def test_raster_shape_and_texel_centres_follow_the_convention() -> None:
    # 10 / 0.3 = 33.3 -> 33 columns, 7 / 0.3 = 23.3 -> 23 rows; effective texels 10/33, 7/23.
    assert raster_shape((10.0, 7.0), 0.3) == (23, 33)
    x, y = texel_centers_mm((10.0, 7.0), 0.3)
    assert x.shape == (33,) and y.shape == (23,)
    np.testing.assert_allclose(x[0], -5 + 0.5 * 10 / 33)
    np.testing.assert_allclose(y[0], -3.5 + 0.5 * 7 / 23)  # row 0 is the lowest y
    np.testing.assert_allclose(np.diff(x), 10 / 33)
    np.testing.assert_allclose(x + x[::-1], 0, atol=1e-12)  # centred on the origin


@pytest.mark.parametrize(
    ("texel", "message"),
    [
        (0.0, r"^rasterize\.texel_mm=0\.0 is out of range: must be > 0 mm$"),
        (-0.1, r"^rasterize\.texel_mm=-0\.1 is out of range: must be > 0 mm$"),
        (float("nan"), r"^rasterize\.texel_mm=nan is out of range: must be finite mm$"),
        ("0.1", r"^rasterize\.texel_mm='0\.1' is invalid: must be a number in mm$"),
    ],
)
def test_bad_texel_is_refused(texel: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Checkerboard(size_mm=(10.0, 10.0)).rasterize(texel)  # type: ignore[arg-type]


def test_too_many_texels_is_refused() -> None:
    with pytest.raises(ValueError, match=r"texel_mm=0.0001 .* allowed at most"):
        Checkerboard().rasterize(0.0001)


# ----------------------------------------------------------------------------- disc coverage


def _disc_texel_areas_by_quadrature(
    cx: float, cy: float, r: float, x_edges: np.ndarray, y_edges: np.ndarray, n: int = 4000
) -> np.ndarray:
    """Disc-texel areas by midpoint quadrature along x of the exact chord length."""
    out = np.empty((len(y_edges) - 1, len(x_edges) - 1))
    for j in range(len(x_edges) - 1):
        xs = x_edges[j] + (np.arange(n) + 0.5) * (x_edges[j + 1] - x_edges[j]) / n
        half = np.sqrt(np.maximum(r * r - (xs - cx) ** 2, 0.0))
        lo = np.maximum(y_edges[:-1, None], cy - half)
        hi = np.minimum(y_edges[1:, None], cy + half)
        out[:, j] = np.clip(hi - lo, 0, None).mean(axis=1) * (x_edges[j + 1] - x_edges[j])
    return out


@pytest.mark.parametrize("r_texels", [0.3, 1.0, 2.7, 7.7])
def test_single_disc_coverage_is_exact(rng: np.random.Generator, r_texels: float) -> None:
    texel = 0.01
    size = (0.4, 0.4)
    shape = raster_shape(size, texel)
    r = r_texels * texel
    centre = rng.uniform(-0.05, 0.05, size=2)  # random sub-texel offset, well inside
    img = raster._disc_coverage(centre[None, :], np.array([r]), size, shape)
    assert img.dtype == np.float32 and img.shape == (40, 40)
    assert img.min() >= 0 and img.max() <= 1
    # The sum of the anti-aliased coverage is the disc area in texels; float32 storage of
    # each value (relative error 6e-8) bounds the error far below 1e-6.
    np.testing.assert_allclose(img.sum(dtype=np.float64), math.pi * r * r / texel**2, rtol=1e-6)
    # Per texel against an independent quadrature of the chord length. The midpoint rule
    # on a function with square-root ends errs by O(h^1.5) with h = 1/4000 texel: < 1e-4.
    edges = -0.2 + np.arange(41) * texel
    ref = _disc_texel_areas_by_quadrature(centre[0], centre[1], r, edges, edges) / texel**2
    np.testing.assert_allclose(img, ref, atol=1e-4)


def test_disc_clipped_at_the_raster_edge() -> None:
    # A disc centred on the left edge keeps exactly half its area.
    r = 0.05
    img = raster._disc_coverage(np.array([[-0.2, 0.013]]), np.array([r]), (0.4, 0.4), (40, 40))
    np.testing.assert_allclose(img.sum(dtype=np.float64) * 0.01**2, math.pi * r * r / 2, rtol=1e-6)


# ----------------------------------------------------------------------------- random dots


@pytest.mark.parametrize("density", [0.40, 0.50])
def test_random_dots_count_box_and_min_spacing(density: float) -> None:
    # 0.50 is close to the jamming limit 0.5156: it exercises the cell refinement.
    dots = RandomDots(size_mm=(10.0, 10.0), density=density)
    c = dots.dot_centers_mm()
    n = round(density * 100 / (math.pi * 0.2**2 / 4))
    assert c.shape == (n, 2) == (dots.n_dots, 2)
    assert np.all(np.abs(c) <= 5.0)
    # Exact constraint over all pairs: nearest-neighbour distance >= d (1 + s).
    dist, _ = cKDTree(c).query(c, k=2)
    assert dist[:, 1].min() >= 0.2 * 1.03 * (1 - 1e-12)
    assert not c.flags.writeable  # the cached array cannot be corrupted by a caller


def test_random_dots_coverage_matches_exact_clipped_area() -> None:
    dots = RandomDots(size_mm=(20.0, 20.0))
    img = dots.rasterize(0.02)
    assert img.shape == (1000, 1000) and img.dtype == np.float32
    c, r, half = dots.dot_centers_mm(), 0.1, 10.0
    # Area lost past the edges: circular segments (no dot is within r of two edges at once
    # unless it sits in a corner; 4 corners x r^2 / 400 mm^2 < 1e-4 bounds that case).
    t = np.clip(half - np.abs(c), -r, r)
    lost = (r * r * np.arccos(t / r) - t * np.sqrt(r * r - t * t)).sum()
    exact = (len(c) * math.pi * r * r - lost) / 400.0
    np.testing.assert_allclose(img.mean(dtype=np.float64), exact, atol=1e-4)


def test_random_dots_coverage_is_the_density() -> None:
    dots = RandomDots(size_mm=(20.0, 20.0), density=0.40)
    cov = float(dots.rasterize(0.025).mean(dtype=np.float64))
    # Dots are disjoint, so the coverage is density minus what is clipped at the edges:
    # for uniform centres density * d P / (3 pi A) = 1.7e-3 here. Random sequential addition
    # packs centres more densely next to a hard edge (fewer neighbours), which measured 1.7x
    # that; 3x bounds it. Float32 and exact coverage add nothing visible at this level.
    naive_loss = 0.40 * 0.2 * 80 / (3 * math.pi * 400)
    assert 0.40 - 3 * naive_loss < cov < 0.40


def test_random_dots_are_reproducible_and_seeded() -> None:
    a = RandomDots(size_mm=(10.0, 10.0), seed=7)
    ca = np.array(a.dot_centers_mm())
    ia = a.rasterize(0.05)
    random_dots._random_dot_centers.cache_clear()  # recompute from scratch, not from the cache
    b = RandomDots(size_mm=(10.0, 10.0), seed=7)
    np.testing.assert_array_equal(b.dot_centers_mm(), ca)
    np.testing.assert_array_equal(b.rasterize(0.05), ia)
    other = RandomDots(size_mm=(10.0, 10.0), seed=8).rasterize(0.05)
    assert np.abs(other - ia).mean() > 0.1  # independent patterns differ in most texels


def test_single_random_dot_has_the_disc_area() -> None:
    d, texel = 0.2, 0.01
    density = math.pi * d * d / 4 / 4.0  # exactly one dot on 2 x 2 mm
    for seed in range(50):
        dots = RandomDots(size_mm=(2.0, 2.0), density=density, seed=seed)
        if np.all(np.abs(dots.dot_centers_mm()) < 1.0 - d / 2):  # not clipped by an edge
            break
    assert dots.n_dots == 1
    img = dots.rasterize(texel)
    np.testing.assert_allclose(img.sum(dtype=np.float64), math.pi * d * d / 4 / texel**2, rtol=1e-6)


def test_a_dot_gain_widens_every_dot_about_its_centre() -> None:
    """Printed dot_scale times wider, a dot covers dot_scale^2 its area, centred alike."""
    d, texel = 0.2, 0.01
    density = math.pi * d * d / 4 / 4.0  # exactly one dot on 2 x 2 mm
    for seed in range(50):
        dots = RandomDots(size_mm=(2.0, 2.0), density=density, seed=seed)
        if np.all(np.abs(dots.dot_centers_mm()) < 1.0 - d):  # not clipped, grown or not
            break
    x, y = texel_centers_mm(dots.size_mm, texel)
    for scale in (0.9, 1.1):
        img = dots.rasterize(texel, dot_scale=scale).astype(np.float64)
        np.testing.assert_allclose(img.sum(), scale**2 * math.pi * d * d / 4 / texel**2,
                                   rtol=1e-6)
        centre = (img.sum(axis=0) @ x / img.sum(), img.sum(axis=1) @ y / img.sum())
        # the raster's centroid of a disc lies within 1e-3 texel of its centre
        # (measured 5e-6 mm, scaled or not)
        np.testing.assert_allclose(centre, dots.dot_centers_mm()[0], atol=1e-5)
    with pytest.raises(ValueError, match=r"dot_scale=0 is out of range"):
        dots.rasterize(texel, dot_scale=0)


def test_a_backlight_falls_off_with_the_square_of_the_radius() -> None:
    ones = np.ones((40, 40), dtype=np.float32)
    lit = backlit(ones, (20.0, 20.0), 30.0, panel_mm=(20.0, 20.0))
    x, y = texel_centers_mm((20.0, 20.0), 0.5)
    r2 = (x[None, :] ** 2 + y[:, None] ** 2) / 200.0
    np.testing.assert_allclose(lit, 1.0 - 0.3 * r2, rtol=1e-6)
    # a target larger than the panel: its corners get the panel's corners' radiance
    big = backlit(ones, (40.0, 40.0), 30.0, panel_mm=(20.0, 20.0))
    assert float(big.min()) == pytest.approx(0.7, rel=1e-6)
    assert backlit(ones, (20.0, 20.0), 0.0, panel_mm=(20.0, 20.0)) is ones
    with pytest.raises(ValueError, match=r"backlight_falloff_pct=95.0 is out of range"):
        backlit(ones, (20.0, 20.0), 95.0, panel_mm=(20.0, 20.0))


def test_resolve_batch_equals_one_by_one_addition(rng: np.random.Generator) -> None:
    pts = rng.random((300, 2))
    keep: list[int] = []
    for j in range(len(pts)):
        if all(np.hypot(*(pts[j] - pts[i])) >= 0.08 for i in keep):
            keep.append(j)
    np.testing.assert_array_equal(np.flatnonzero(random_dots._resolve_batch(pts, 0.08)), keep)


def test_saturation_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    dist = 0.2 * 1.2
    with pytest.raises(random_dots._Jammed) as jam:
        random_dots._random_sequential_addition((2.0, 2.0), 200, dist, 0)
    # A saturated (maximal) packing covers about 0.547 of the box grown by dist/2 with discs
    # of diameter dist: a premature stop would fall well below 0.5.
    theta = jam.value.placed * math.pi * dist**2 / 4 / (2.0 + dist) ** 2
    assert 0.50 < theta < 0.60
    # Through the public class (the construction-time jamming check disabled to get there).
    monkeypatch.setattr(random_dots, "RSA_JAMMING_COVERAGE", 1.0)
    dots = RandomDots(size_mm=(2.0, 2.0), density=0.54, min_spacing_frac=0.2)
    with pytest.raises(ValueError, match=r"RandomDots.density=0.54 cannot be reached: .* jammed"):
        dots.dot_centers_mm()


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (
            {"density": 1.3},
            r"^RandomDots\.density=1\.3 is out of range: must be 0 < value < 0\.55$",
        ),
        ({"density": 0.0}, r"RandomDots.density=0.0 is out of range"),
        ({"density": 0.53}, r"RandomDots.density=0.53 cannot be reached: .* jams near 0.547"),
        ({"dot_diameter_mm": -0.2}, r"RandomDots.dot_diameter_mm=-0.2 is out of range: .*mm"),
        ({"min_spacing_frac": -0.1}, r"RandomDots.min_spacing_frac=-0.1 is out of range"),
        ({"seed": -1}, r"RandomDots.seed=-1 is out of range"),
        ({"size_mm": (10.0, 0.0)}, r"RandomDots.size_mm=\(10.0, 0.0\) is out of range"),
        ({"density": 1e-9, "size_mm": (1.0, 1.0)}, r"gives 0 dots"),
    ],
)
def test_random_dots_validation(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RandomDots(**fields)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- checkerboard


def test_checkerboard_quadrants() -> None:
    img = Checkerboard(size_mm=(4.0, 4.0), period_mm=2.0).rasterize(0.25)
    # Texel [8, 8] is centred at (0.125, 0.125): x > 0, y > 0, light. Row 7 is y < 0.
    assert img[8, 8] == 1 and img[7, 7] == 1
    assert img[8, 7] == 0 and img[7, 8] == 0  # (x < 0, y > 0) and (x > 0, y < 0)
    assert img[8, 10] == 1  # x = 0.625, y = 0.125: still the first light square
    assert img[8, 12] == 0  # x = 1.125: next square along x


def test_checkerboard_box_filter_is_exact() -> None:
    # size 2, texel 2/3: the centre texel holds four quarter squares -> 0.5; the corner
    # texel (1/3..1)^2 has mean square wave (1/6 - 1/2)/(2/3) = -1/2 along each axis,
    # so its light fraction is (1 + 1/4) / 2.
    img = Checkerboard(size_mm=(2.0, 2.0), period_mm=1.0).rasterize(2 / 3)
    np.testing.assert_allclose(img[1, 1], 0.5, atol=1e-6)
    np.testing.assert_allclose(img[2, 2], 0.625, atol=1e-6)
    np.testing.assert_allclose(img[0, 0], 0.625, atol=1e-6)
    np.testing.assert_allclose(img[0, 2], 0.375, atol=1e-6)


def test_checkerboard_matches_supersampling() -> None:
    size, period, texel, n = (3.0, 2.0), 0.7, 0.37, 64
    img = Checkerboard(size_mm=size, period_mm=period).rasterize(texel)
    ny, nx = img.shape
    xs = -size[0] / 2 + (np.arange(nx * n) + 0.5) * size[0] / (nx * n)
    ys = -size[1] / 2 + (np.arange(ny * n) + 0.5) * size[1] / (ny * n)
    q = np.floor(2 * ys / period)[:, None] + np.floor(2 * xs / period)[None, :]
    ref = (q % 2 == 0).reshape(ny, n, nx, n).mean(axis=(1, 3))
    # n x n midpoint sub-samples misjudge at most one sub-sample row and one column per
    # square edge crossing a texel: |error| <= 2/n.
    np.testing.assert_allclose(img, ref, atol=2 / n)


@pytest.mark.parametrize(("rows", "cols"), [(7, 7), (6, 9)])
def test_checkerboard_target_matches_supersampling(rows: int, cols: int) -> None:
    """The board's squares and margin, box filtered exactly; the corner square at low x, y dark."""
    pitch, size, texel, n = 1.3, (16.0, 14.0), 0.37, 24
    img = CheckerboardTarget(size_mm=size, rows=rows, cols=cols, pitch_mm=pitch).rasterize(texel)
    ny, nx = img.shape
    xs = -size[0] / 2 + (np.arange(nx * n) + 0.5) * size[0] / (nx * n)
    ys = -size[1] / 2 + (np.arange(ny * n) + 0.5) * size[1] / (ny * n)
    x0, y0 = -(cols + 1) * pitch / 2, -(rows + 1) * pitch / 2
    a, b = np.floor((xs - x0) / pitch), np.floor((ys - y0) / pitch)
    on = ((a >= 0) & (a <= cols))[None, :] & ((b >= 0) & (b <= rows))[:, None]
    dark = on & ((a[None, :] + b[:, None]) % 2 == 0)
    ref = (~dark).reshape(ny, n, nx, n).mean(axis=(1, 3))
    np.testing.assert_allclose(img, ref, atol=2 / n)  # as for the backdrop
    corners = CheckerboardTarget(size_mm=size, rows=rows, cols=cols, pitch_mm=pitch).corners_mm()
    assert len(corners) == rows * cols
    np.testing.assert_allclose(corners.mean(axis=0), 0.0, atol=1e-12)  # centred on the origin
    with pytest.raises(ValueError, match="is too small: the board of"):
        CheckerboardTarget(size_mm=(8.0, 8.0), rows=rows, cols=cols, pitch_mm=pitch)


def test_checkerboard_validation() -> None:
    with pytest.raises(ValueError, match=r"Checkerboard.period_mm=0 is out of range: .*mm"):
        Checkerboard(period_mm=0)


# ----------------------------------------------------------------------------- calibration


def _blobs(img: np.ndarray, size: tuple[float, float]) -> list[tuple[float, float, float]]:
    """(area mm^2, row centroid, column centroid) of the dark blobs, largest first."""
    dark = 1.0 - img.astype(np.float64)
    labels, n = ndimage.label(dark > 0)
    idx = np.arange(1, n + 1)
    mass = ndimage.sum(dark, labels, idx)
    cents = ndimage.center_of_mass(dark, labels, idx)
    texel_area = size[0] / img.shape[1] * size[1] / img.shape[0]
    out = [(m * texel_area, ci, cj) for m, (ci, cj) in zip(mass, cents, strict=True)]
    return sorted(out, reverse=True)


def test_calibration_target_orientation_and_markers() -> None:
    size, texel = (30.0, 20.0), 0.05  # not square: a transposed array would fail here
    target = CalibrationTarget(size_mm=size, rows=3, cols=5, dot_diameter_mm=1.0, pitch_mm=5.0)
    img = target.rasterize(texel)
    assert img.shape == (400, 600)
    blobs = _blobs(img, size)
    assert len(blobs) == 15
    # Exact coverage: blob areas are the disc areas (to float32 rounding); largest is the
    # origin dot (2 d), then the +x dot (1.5 d).
    areas = np.array([b[0] for b in blobs])
    np.testing.assert_allclose(areas[:2], math.pi / 4 * np.array([2.0, 1.5]) ** 2, rtol=1e-5)
    np.testing.assert_allclose(areas[2:], math.pi / 4, rtol=1e-5)

    def index_of(x: float, y: float) -> tuple[float, float]:  # the documented convention
        return (y + size[1] / 2) / texel - 0.5, (x + size[0] / 2) / texel - 0.5

    # Centroids of exact box-filtered coverage are the disc centres to << 1 texel.
    np.testing.assert_allclose(blobs[0][1:], index_of(0.0, 0.0), atol=0.05)
    np.testing.assert_allclose(blobs[1][1:], index_of(5.0, 0.0), atol=0.05)
    assert blobs[1][2] > blobs[0][2]  # +x dot: larger column index, same row
    # All dots where grid_points_mm says, and the +x marker one step after the origin.
    got = sorted((round(ci, 1), round(cj, 1)) for _, ci, cj in blobs)
    pts = target.grid_points_mm()
    want = sorted((round(i, 1), round(j, 1)) for i, j in (index_of(x, y) for x, y in pts))
    assert got == want
    dia = target.dot_diameters_mm()
    k0 = int(np.argmax(dia))
    np.testing.assert_allclose(pts[k0], (0.0, 0.0))
    np.testing.assert_allclose(pts[k0 + 1], (5.0, 0.0))
    np.testing.assert_allclose(dia[k0 + 1], 1.5)


def test_calibration_grid_order() -> None:
    pts = CalibrationTarget(size_mm=(30.0, 20.0), rows=3, cols=5).grid_points_mm()
    assert pts.shape == (15, 2)
    np.testing.assert_allclose(pts[0], (-10.0, -5.0))  # row 0 at the lowest y
    np.testing.assert_allclose(pts[1], (-5.0, -5.0))  # x increases within a row
    np.testing.assert_allclose(pts[5], (-10.0, 0.0))  # y increases per row
    np.testing.assert_allclose(pts[7], (0.0, 0.0))  # (rows // 2) * cols + cols // 2


def test_calibration_without_marker_has_equal_dots() -> None:
    t = CalibrationTarget(size_mm=(20.0, 20.0), rows=3, cols=3, pitch_mm=1.5, markers="none")
    np.testing.assert_allclose(t.dot_diameters_mm(), 1.0)
    img = t.rasterize(0.05)
    dark_mm2 = (1 - img).sum(dtype=np.float64) * 0.05**2
    np.testing.assert_allclose(dark_mm2, 9 * math.pi / 4, rtol=1e-5)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"rows": 4}, r"^CalibrationTarget\.rows=4 is out of range: must be odd and >= 3"),
        ({"cols": 1}, r"CalibrationTarget.cols=1 is out of range"),
        ({"rows": 3.0}, r"CalibrationTarget\.rows=3\.0 is invalid: must be a whole number"),
        ({"dot_diameter_mm": -1.0}, r"CalibrationTarget.dot_diameter_mm=-1.0 is out of range"),
        (
            {"pitch_mm": 2.0},
            r"CalibrationTarget\.pitch_mm=2\.0 is out of range: must be > 2 x dot_diameter_mm",
        ),
        ({"size_mm": (30.0, 30.0)}, r"CalibrationTarget.size_mm=\(30.0, 30.0\) .* does not fit"),
    ],
)
def test_calibration_validation(fields: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        CalibrationTarget(**fields)  # type: ignore[arg-type]


def test_default_calibration_target_fits() -> None:
    t = CalibrationTarget()  # 23 x 23 at 5 mm: 111 mm inside 120 mm
    assert t.grid_points_mm().shape == (529, 2)


# ----------------------------------------------------------------------------- registry


def test_registry_and_config_round_trip() -> None:
    assert set(PATTERN_KINDS) == {"random_dots", "checkerboard", "calibration_target"}
    for cls in PATTERN_KINDS.values():
        p = (
            cls(size_mm=(30.0, 30.0))
            if cls is not CalibrationTarget
            else cls(size_mm=(30.0, 30.0), rows=5, cols=5)
        )
        cfg = p.to_config()
        assert cfg["kind"] == cls.kind
        assert pattern_from_config(**cfg) == p
    p = pattern_from_config("random_dots", size_mm=[10, 10], density=0.3)  # TOML lists, ints
    assert p == RandomDots(size_mm=(10.0, 10.0), density=0.3)
    assert p.size_mm == (10.0, 10.0)


def test_registry_errors() -> None:
    with pytest.raises(ValueError, match=r"'spots' is unknown: allowed 'random_dots', "):
        pattern_from_config("spots")
    with pytest.raises(ValueError, match=r"pattern.diameter_mm is not a field of kind"):
        pattern_from_config("random_dots", diameter_mm=0.2)


# ----------------------------------------------------------------------------- full size


@pytest.mark.slow
def test_full_size_random_dots() -> None:
    img = RandomDots().rasterize(0.013)
    assert img.shape == (9231, 9231) and img.dtype == np.float32
    # Edge clipping costs 0.40 * d P / (3 pi A) = 2.8e-4 for uniform centres, ~2x that for
    # random sequential addition (see test_random_dots_coverage_is_the_density).
    assert 0.40 - 1.5e-3 < img.mean(dtype=np.float64) < 0.40
