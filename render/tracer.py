"""Geometric-mode rendering: a deterministic refracted-branch tracer on Mitsuba.

Rays are generated here from the :class:`~fslab.camera.PinholeCamera` model
(so the image and the truth use the same camera by construction), traced by
Mitsuba's ``ray_intersect`` through the dielectric meshes, always along the
refracted branch (a :class:`mitsuba.BSDFContext` whose type mask holds only
``DeltaTransmission`` makes ``dielectric`` return the Snell direction with
pdf 1; total internal reflection returns weight 0 and the ray dies), and
return the pattern radiance where they land: no Fresnel split, no noise.

Anti-aliasing uses one fixed, seeded sample pattern per pixel (the R2
low-discrepancy sequence with a seeded Cranley-Patterson shift), and the
per-pixel average is taken in numpy in a fixed order, so identical inputs give
bit-identical images.

Through an interface (``landing_tolerance_px``) only the rays through the pixel corners need
be traced: the landing map is smooth, so each sample's landing point is the bilinear
interpolation of its pixel's corners', and the pattern's emitter is evaluated there
(:func:`_pattern_radiance`: what a vertical ray onto the level pattern returns, without the
ray), in every pixel where the corners' second differences bound that interpolation's error
(:func:`interpolable_pixels`); the others trace every sample.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera, undistort_normalised
from fslab.render.backend import mitsuba

__all__ = ["LANDING_TOLERANCE_PX", "MIN_INTERPOLATED_SPP", "MIN_SPAWN_COS", "interpolable_pixels",
           "pixel_offsets", "render_geometric", "spawn_along", "trace_batch"]

#: Rays traced per Dr.Jit launch (memory bound: ~100 bytes per ray and bounce).
RAYS_PER_CHUNK = 1 << 22

#: Landing error (px) allowed of a sample whose landing point is interpolated between its
#: pixel's corners (:func:`interpolable_pixels`): about half the landing error that the
#: tessellated interface gives every traced ray (the mesh check's 99th percentile of the
#: central rays against the analytic trace: 3.9-4.1e-3 px for the three cameras of the OrX
#: wave at 2048 px), so the interpolation adds less than the tessellation does. The second
#: differences that bound it are taken of the traced (faceted) corners, whose facet error
#: makes the bound conservative.
LANDING_TOLERANCE_PX = 2e-3

#: Fewest samples per pixel at which :func:`render_geometric` interpolates: the corner rays
#: cost a traced ray per pixel, 1/spp of the traced samples; at 4 spp (the quick suite, 256 px,
#: where most pixels miss the bound) an OrX image took 0.19-0.22 s of CPU interpolated
#: against 0.15 s traced; at 16 spp and 2048 px 2.0-2.3 times less.
MIN_INTERPOLATED_SPP = 8

#: Smallest |cos| to the normal that a ray's start along itself is divided by, off the surface
#: it leaves (a grazing ray's would otherwise grow without bound): 100 times the normal offset
#: at most.
MIN_SPAWN_COS = 1e-2


def spawn_along(si: Any, wo: Any) -> Any:
    """The ray that leaves the surface interaction ``si`` in the world direction ``wo``,
    started along itself: Mitsuba's offset (1 + max|p|) * RayEpsilon, divided by the cosine
    to the normal (at least :data:`MIN_SPAWN_COS`), so that it clears the surface as far as
    ``spawn_ray``'s offset along the normal would, without moving sideways. Dr.Jit arrays or,
    in a ``scalar_*`` variant, scalars."""
    mi = mitsuba()
    import drjit as dr

    eps = (1.0 + dr.max(dr.abs(si.p))) * mi.math.RayEpsilon
    cos_n = dr.maximum(dr.abs(dr.dot(wo, si.n)), MIN_SPAWN_COS)
    return mi.Ray3f(si.p + wo * (eps / cos_n), wo)


def pixel_offsets(spp: int, seed: int) -> NDArray[np.float64]:
    """Sub-pixel sample offsets, zero mean, within about [-0.5, 0.5]^2, shape (spp, 2).

    ``spp == 1`` gives the pixel centre (offset 0): the central ray.
    """
    if spp == 1:
        return np.zeros((1, 2))
    g = 1.32471795724474602596  # plastic number: R2 sequence
    alpha = np.array([1.0 / g, 1.0 / g**2])
    shift = np.random.default_rng(seed).random(2)
    i = np.arange(1, spp + 1)[:, None]
    offsets = np.mod(shift + i * alpha, 1.0) - 0.5
    # Zero mean: otherwise the effective pixel centre moves by the pattern's mean offset
    # (up to ~0.2 px at 4 spp) and every image is shifted against the camera model.
    return offsets - offsets.mean(axis=0)


def _trace(mi_scene: Any, ray: Any, max_depth: int) -> tuple[Any, Any, Any, Any]:
    """Dr.Jit core: follow rays along the refracted branch to the emitter.

    Returns Dr.Jit arrays (radiance, landing x, landing y, reached).
    """
    mi = mitsuba()
    import drjit as dr

    n = dr.width(ray.o.x)
    active = dr.full(mi.Bool, True, n)
    radiance = dr.zeros(mi.Float, n)
    land_x = dr.full(mi.Float, np.nan, n)
    land_y = dr.full(mi.Float, np.nan, n)
    reached = dr.full(mi.Bool, False, n)
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DeltaTransmission
    for _ in range(max_depth):
        si = mi_scene.ray_intersect(ray, active)
        emitter = si.emitter(mi_scene, active)
        hit_em = active & si.is_valid() & (emitter != None)  # noqa: E711 (Dr.Jit pointer)
        value = emitter.eval(si, hit_em)
        radiance = dr.select(hit_em, value[0], radiance)
        land_x = dr.select(hit_em, si.p.x, land_x)
        land_y = dr.select(hit_em, si.p.y, land_y)
        reached |= hit_em
        active &= si.is_valid() & ~hit_em
        bsdf = si.bsdf(ray)
        bs, weight = bsdf.sample(ctx, si, 0.5, mi.Point2f(0.5, 0.5), active)
        active &= (bs.pdf > 0) & (weight[0] > 0)
        # Continue *along* the refracted ray: Mitsuba's spawn_ray offsets the origin along
        # the normal by (1 + max|p|) * RayEpsilon (~5e-4 mm here), which shifts the landing
        # point laterally by that times tan(theta_t); an offset along the ray does not.
        ray = spawn_along(si, si.to_world(bs.wo))
        dr.eval(ray, active, radiance, land_x, land_y, reached)
        if not dr.any(active):
            break
    return radiance, land_x, land_y, reached


def _trace_scalar(mi_scene: Any, origins: NDArray[np.float32], dirs: NDArray[np.float32],
                  max_depth: int) -> tuple[NDArray[np.float32], NDArray[np.float32],
                                           NDArray[np.float32], NDArray[np.bool_]]:
    """:func:`_trace` for a ``scalar_*`` variant (no libLLVM needed): the same steps, one
    ray at a time through Mitsuba's scalar calls (Python-bound: about 10^4 rays a second,
    some 20 minutes for a 1024 px image at 16 spp).

    Returns numpy arrays (radiance, landing x, landing y, reached).
    """
    mi = mitsuba()
    n = len(origins)
    radiance = np.zeros(n, dtype=np.float32)
    land = np.full((n, 2), np.nan, dtype=np.float32)
    reached = np.zeros(n, dtype=bool)
    ctx = mi.BSDFContext()
    ctx.type_mask = mi.BSDFFlags.DeltaTransmission
    eps_unit = float(mi.math.RayEpsilon)
    for i in range(n):
        ray = mi.Ray3f(mi.Point3f(*origins[i]), mi.Vector3f(*dirs[i]))
        for _ in range(max_depth):
            si = mi_scene.ray_intersect(ray)
            if not si.is_valid():
                break
            emitter = si.emitter(mi_scene)
            if emitter is not None:
                radiance[i] = emitter.eval(si)[0]
                land[i] = (si.p.x, si.p.y)
                reached[i] = True
                break
            bs, weight = si.bsdf(ray).sample(ctx, si, 0.5, mi.Point2f(0.5, 0.5))
            if not (bs.pdf > 0 and weight[0] > 0):
                break
            wo = si.to_world(bs.wo)
            p = np.array([si.p.x, si.p.y, si.p.z], dtype=np.float32)
            w = np.array([wo.x, wo.y, wo.z], dtype=np.float32)
            nrm = np.array([si.n.x, si.n.y, si.n.z], dtype=np.float32)
            eps = np.float32((1.0 + np.abs(p).max()) * eps_unit)
            cos_n = max(abs(float(np.dot(w, nrm))), MIN_SPAWN_COS)
            ray = mi.Ray3f(mi.Point3f(*(p + w * np.float32(eps / cos_n))), mi.Vector3f(*w))
    return radiance, land[:, 0], land[:, 1], reached


def _camera_rays_numpy(
    camera: PinholeCamera, r0: int, r1: int, offsets: NDArray[np.float64], start_z_mm: float
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """:func:`_camera_rays` in numpy (float64, then float32): origins and directions (N, 3)."""
    spp = offsets.shape[0]
    w = camera.width_px
    idx = np.arange((r1 - r0) * w * spp)
    sample, pixel = idx % spp, idx // spp
    u = (pixel % w) + offsets[sample, 0]
    v = (pixel // w + r0) + offsets[sample, 1]
    xc = (u - camera.cx_px) / camera.fx_px
    yc = (v - camera.cy_px) / camera.fy_px
    if camera.distorted:
        xc, yc = undistort_normalised(xc, yc, camera.k1, camera.k2)
    d = np.stack([xc, yc, np.ones_like(xc)], axis=1) @ np.asarray(camera.rotation)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = np.asarray(camera.centre_mm, dtype=np.float64)
    t = (start_z_mm - c[2]) / d[:, 2]
    return (c + t[:, None] * d).astype(np.float32), d.astype(np.float32)


def trace_batch(
    mi_scene: Any,
    origins_mm: NDArray[np.float64],
    dirs: NDArray[np.float64],
    *,
    max_depth: int,
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
    """Trace rays along the refracted branch until they reach the emitter.

    Parameters
    ----------
    mi_scene : mitsuba.Scene
    origins_mm, dirs : ndarray, shape (N, 3)
    max_depth : int
        Maximum number of surface interactions.

    Returns
    -------
    radiance : ndarray (N,) float32
        Pattern radiance (0 where the ray never reaches it).
    landing_mm : ndarray (N, 2) float32
        Where it reached the emitter (NaN otherwise).
    reached : ndarray (N,) bool
    """
    mi = mitsuba()
    if str(mi.variant()).startswith("scalar"):
        rad, lx, ly, hit = _trace_scalar(mi_scene, origins_mm.astype(np.float32),
                                         dirs.astype(np.float32), max_depth)
        return rad, np.stack([lx, ly], axis=1), hit
    o = origins_mm.astype(np.float32).T
    d = dirs.astype(np.float32).T
    ray = mi.Ray3f(mi.Point3f(o[0], o[1], o[2]), mi.Vector3f(d[0], d[1], d[2]))
    radiance, land_x, land_y, reached = _trace(mi_scene, ray, max_depth)
    landing = np.stack([np.asarray(land_x), np.asarray(land_y)], axis=1)
    return np.asarray(radiance, dtype=np.float32), landing.astype(np.float32), np.asarray(reached)


def _camera_rays(
    camera: PinholeCamera, r0: int, r1: int, offsets: NDArray[np.float64], start_z_mm: float,
    *, width_px: int | None = None, pixels: NDArray[np.int64] | None = None,
) -> Any:
    """Rays of rows r0..r1 (row, column, sample order), built in float64 on the device.

    Each ray starts on the plane z = ``start_z_mm`` (advanced from the pinhole in
    float64) so that Mitsuba's float32 tracing keeps round-off at the pattern far
    below 1e-4 px.

    The camera's numbers and the first row enter the kernel as opaque values, not
    literals, so that every camera and chunk runs the same compiled kernel; the six
    ray components are evaluated together in one launch.

    ``width_px`` replaces the camera's row length (the pixel-corner grid of
    :func:`_corner_landing` is one wider); ``pixels``, flat pixel indices
    (row * width + column), gives the rays of those pixels only, in that order
    (``r0``, ``r1`` are then ignored).
    """
    mi = mitsuba()
    import drjit as dr

    def value(x: float) -> Any:
        return dr.opaque(mi.Float64, float(x))

    spp = offsets.shape[0]
    w = camera.width_px if width_px is None else width_px
    width = dr.opaque(mi.UInt32, w)
    if pixels is None:
        n = (r1 - r0) * w * spp
        idx = dr.arange(mi.UInt32, n)
        sample = idx % spp
        pixel = idx // spp
        col = mi.Float64(pixel % width)
        row = mi.Float64(pixel // width + dr.opaque(mi.UInt32, r0))
    else:
        idx = dr.arange(mi.UInt32, len(pixels) * spp)
        sample = idx % spp
        pixel = dr.gather(mi.UInt32, mi.UInt32(pixels.astype(np.uint32)), idx // spp)
        col = mi.Float64(pixel % width)
        row = mi.Float64(pixel // width)
    u = col + dr.gather(mi.Float64, mi.Float64(offsets[:, 0]), sample)
    v = row + dr.gather(mi.Float64, mi.Float64(offsets[:, 1]), sample)
    xc = (u - value(camera.cx_px)) / value(camera.fx_px)
    yc = (v - value(camera.cy_px)) / value(camera.fy_px)
    if camera.distorted:  # the lens: the ideal ray of the distorted pixel position
        xc, yc = undistort_normalised(xc, yc, camera.k1, camera.k2)
    r = [[value(x) for x in line] for line in camera.rotation]  # rows: right, down, forward
    dx = xc * r[0][0] + yc * r[1][0] + r[2][0]  # d = R^T d_cam
    dy = xc * r[0][1] + yc * r[1][1] + r[2][1]
    dz = xc * r[0][2] + yc * r[1][2] + r[2][2]
    inv = dr.rsqrt(dx * dx + dy * dy + dz * dz)
    dx, dy, dz = dx * inv, dy * inv, dz * inv
    c = [value(x) for x in camera.centre_mm]
    t = (value(start_z_mm) - c[2]) / dz
    ray = mi.Ray3f(mi.Point3f(mi.Float(c[0] + t * dx), mi.Float(c[1] + t * dy),
                              mi.Float(c[2] + t * dz)),
                   mi.Vector3f(mi.Float(dx), mi.Float(dy), mi.Float(dz)))
    dr.eval(ray)
    return ray


def _corner_landing(mi_scene: Any, camera: PinholeCamera, *, max_depth: int,
                    start_z_mm: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Where the rays through the pixel corners land: x and y (mm), shape (H + 1, W + 1),
    NaN where a ray does not reach the pattern."""
    h, w = camera.height_px, camera.width_px
    corner = np.array([[-0.5, -0.5]])  # corner (r, c) is pixel (r, c)'s upper left one
    lx = np.empty((h + 1, w + 1), dtype=np.float32)
    ly = np.empty_like(lx)
    rows = max(1, RAYS_PER_CHUNK // (w + 1))
    for r0 in range(0, h + 1, rows):
        r1 = min(h + 1, r0 + rows)
        ray = _camera_rays(camera, r0, r1, corner, start_z_mm, width_px=w + 1)
        _, x, y, _ = _trace(mi_scene, ray, max_depth)
        lx[r0:r1] = np.asarray(x).reshape(r1 - r0, w + 1)
        ly[r0:r1] = np.asarray(y).reshape(r1 - r0, w + 1)
    return lx, ly


def _second(a: NDArray[np.float64], axis: int) -> NDArray[np.float64]:
    """Second differences of ``a`` along ``axis`` (0 or 1 of a 2-D array)."""
    if axis == 0:
        return a[:-2] - 2.0 * a[1:-1] + a[2:]
    return a[:, :-2] - 2.0 * a[:, 1:-1] + a[:, 2:]


def _hypot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """sqrt(a^2 + b^2), as ``np.linalg.norm`` of the pairs (a, b) computes it."""
    return np.asarray(np.sqrt(a * a + b * b))


def interpolable_pixels(landing_x_mm: NDArray[np.floating[Any]],
                        landing_y_mm: NDArray[np.floating[Any]],
                        tolerance_px: float) -> NDArray[np.bool_]:
    """The pixels whose sample landing points are bilinear in their corners' to
    ``tolerance_px``.

    Parameters
    ----------
    landing_x_mm, landing_y_mm : ndarray, shape (H + 1, W + 1)
        Landing points of the rays through the pixel corners (NaN: not reached).
    tolerance_px : float
        Largest landing error allowed, in pixels of the pattern as the camera sees it
        there (the pixel's shortest corner-to-corner landing distance).

    Returns
    -------
    ndarray of bool, shape (H, W)
        True where all four corners reached the pattern and the bilinear error bound
        (1/8)(|L_uu| + |L_vv|), the landing map's second differences at the pixel's
        corners (the largest of the four), is within ``tolerance_px``. The bilinear
        term L_uv is interpolated exactly; a sample at fractions (a, b) of the pixel is
        off by a(1 - a) L_uu / 2 + b(1 - b) L_vv / 2 at most, and a(1 - a) <= 1/4.
        Pixels of the outer ring (no second difference at their outer corners), next
        to a corner that did not reach the pattern, or across a jump of the landing map
        (a wall, total internal reflection: a huge second difference) are False.
    """
    # x and y apart, each distance sqrt(dx * dx + dy * dy): what np.linalg.norm of the
    # stacked (x, y) computes, bit for bit, in half the memory traffic
    x = np.asarray(landing_x_mm, dtype=np.float64)
    y = np.asarray(landing_y_mm, dtype=np.float64)
    curv = np.full(x.shape, np.inf)
    curv[1:-1, 1:-1] = (_hypot(_second(x, 1), _second(y, 1))[1:-1]
                        + _hypot(_second(x, 0), _second(y, 0))[:, 1:-1])
    worst = np.maximum(np.maximum(curv[:-1, :-1], curv[:-1, 1:]),
                       np.maximum(curv[1:, :-1], curv[1:, 1:]))
    su = _hypot(np.diff(x, axis=1), np.diff(y, axis=1))  # (H + 1, W)
    sv = _hypot(np.diff(x, axis=0), np.diff(y, axis=0))  # (H, W + 1)
    step = np.minimum(np.minimum(su[:-1], su[1:]), np.minimum(sv[:, :-1], sv[:, 1:]))
    with np.errstate(invalid="ignore", divide="ignore"):
        err_px = worst / (8.0 * step)
    return np.asarray(err_px <= tolerance_px)  # NaN (a corner not reached) compares False


def _interpolated_points(landing_x: Any, landing_y: Any, w: int, pixels: NDArray[np.int64],
                         offsets: NDArray[np.float64]) -> tuple[Any, Any]:
    """The landing point (x, y) of each sample of ``pixels`` (flat indices, row * W +
    column), bilinear in its pixel's corners (Dr.Jit arrays of the (H + 1, W + 1) corner
    grid, flattened)."""
    mi = mitsuba()
    import drjit as dr

    spp = offsets.shape[0]
    idx = dr.arange(mi.UInt32, len(pixels) * spp)
    sample = idx % spp
    pixel = dr.gather(mi.UInt32, mi.UInt32(pixels.astype(np.uint32)), idx // spp)
    width = dr.opaque(mi.UInt32, w)
    c00 = (pixel // width) * (width + 1) + pixel % width
    a = dr.gather(mi.Float, mi.Float(offsets[:, 0] + 0.5), sample)
    b = dr.gather(mi.Float, mi.Float(offsets[:, 1] + 0.5), sample)

    def bilinear(grid: Any) -> Any:
        g00 = dr.gather(mi.Float, grid, c00)
        g10 = dr.gather(mi.Float, grid, c00 + 1)
        g01 = dr.gather(mi.Float, grid, c00 + width + 1)
        g11 = dr.gather(mi.Float, grid, c00 + width + 2)
        return dr.lerp(dr.lerp(g00, g10, a), dr.lerp(g01, g11, a), b)

    return bilinear(landing_x), bilinear(landing_y)


def _pattern_shape(mi_scene: Any, pattern_z_mm: float) -> Any:
    """The scene's one emitter shape, the pattern; a ValueError unless it is level (normal
    +z) at z = ``pattern_z_mm``."""
    mi = mitsuba()
    shapes = [s for s in mi_scene.shapes() if s.is_emitter()]
    if len(shapes) != 1:
        raise ValueError(f"_pattern_shape: the scene has {len(shapes)} emitter shapes, not 1")
    to_world = mi.traverse(shapes[0])["to_world"]
    normal = to_world @ mi.Normal3f(0.0, 0.0, 1.0)
    origin = to_world @ mi.Point3f(0.0, 0.0, 0.0)
    n = [float(np.asarray(c).ravel()[0]) for c in (normal.x, normal.y, normal.z)]
    z_mm = float(np.asarray(origin.z).ravel()[0])
    if not (n[2] > 0 and abs(n[0]) + abs(n[1]) < 1e-6 * n[2]
            and abs(z_mm - pattern_z_mm) < 1e-6):
        raise ValueError(f"_pattern_shape: the pattern is not level at z = {pattern_z_mm} mm "
                         f"(normal {n}, at z = {z_mm} mm)")
    return shapes[0]


def _pattern_radiance(shape: Any, x_mm: Any, y_mm: Any) -> Any:
    """The radiance of the level pattern ``shape`` at (x, y) on its plane (0 off it): its
    emitter evaluated at that point's uv, which is what a vertical ray onto it returns
    without the ray.

    Mitsuba's intersection computes the uv from the ray in float32 by other steps, so the
    two differ in their last bits (a few 1e-7 of the pattern's width; an image of the OrX
    wave at 2048 px by 0.1 8-bit steps at most, 0.01 RMS); this costs no intersection.
    """
    mi = mitsuba()
    import drjit as dr

    to_object = mi.traverse(shape)["to_world"].inverse()
    local = to_object @ mi.Point3f(x_mm, y_mm, dr.zeros(mi.Float, dr.width(x_mm)))
    on = (dr.abs(local.x) <= 1.0) & (dr.abs(local.y) <= 1.0)  # the rectangle's own test
    si = dr.zeros(mi.SurfaceInteraction3f, dr.width(x_mm))
    si.uv = mi.Point2f(dr.fma(local.x, 0.5, 0.5), dr.fma(local.y, 0.5, 0.5))
    si.wi = mi.Vector3f(0.0, 0.0, 1.0)  # from above, in the pattern's frame
    radiance = dr.select(on, shape.emitter().eval(si, on)[0], mi.Float(0.0))
    dr.eval(radiance)
    return radiance


def render_geometric(
    mi_scene: Any,
    camera: PinholeCamera,
    *,
    spp: int,
    seed: int,
    max_depth: int,
    start_z_mm: float,
    progress: Callable[[int], None] | None = None,
    return_landing: bool = False,
    landing_tolerance_px: float = 0.0,
    pattern_z_mm: float = 0.0,
) -> dict[str, NDArray[Any]]:
    """Render one camera image in geometric mode.

    Parameters
    ----------
    mi_scene : mitsuba.Scene
    camera : PinholeCamera
    spp : int
        Samples per pixel (1 = central rays only).
    seed : int
        Seed of the sub-pixel pattern.
    max_depth : int
    start_z_mm : float
        Rays are advanced in float64 from the pinhole to this height (above
        everything in the scene) before they go to Mitsuba's float32 tracer,
        which keeps single-precision round-off at the pattern far below 1e-4 px.
    progress : callable, optional
        Called with the number of rows finished after each chunk.
    return_landing : bool
        Also return the per-sample landing points averaged per pixel
        (meaningful with ``spp == 1``: the central ray).
    landing_tolerance_px : float
        0 (default): every sample's ray is traced through the scene. Above 0 (a level
        pattern at ``pattern_z_mm`` seen through an interface): only the rays through
        the pixel corners are; each sample's landing point is the bilinear
        interpolation of its pixel's four corners', and the pattern's emitter is
        evaluated there (what a vertical ray onto it returns), in every pixel where that
        interpolation is good to this many pixels (:func:`interpolable_pixels`). The
        other pixels (the image's outer ring, jumps of the landing map) trace every
        sample. Not used with ``return_landing``, ``spp`` < :data:`MIN_INTERPOLATED_SPP`
        or a ``scalar_*`` variant.
    pattern_z_mm : float
        Height of the level pattern plane (with ``landing_tolerance_px``; the scene's
        pattern must lie there).

    Returns
    -------
    dict
        ``image`` (H, W) float32; with ``return_landing``: ``landing_mm``
        (H, W, 2) and ``reached`` (H, W) bool; with ``landing_tolerance_px`` in use:
        ``traced`` (H, W) bool, the pixels whose every sample was traced.
    """
    h, w = camera.height_px, camera.width_px
    offsets = pixel_offsets(spp, seed)
    scalar = str(mitsuba().variant()).startswith("scalar")
    if landing_tolerance_px > 0 and spp >= MIN_INTERPOLATED_SPP and not (return_landing
                                                                        or scalar):
        return _render_interpolated(mi_scene, camera, offsets, max_depth=max_depth,
                                    start_z_mm=start_z_mm, progress=progress,
                                    tolerance_px=landing_tolerance_px,
                                    pattern_z_mm=pattern_z_mm)
    rows_per_chunk = max(1, RAYS_PER_CHUNK // (w * spp))
    image = np.zeros((h, w), dtype=np.float32)
    landing = np.full((h, w, 2), np.nan, dtype=np.float32) if return_landing else None
    reached_img = np.zeros((h, w), dtype=bool) if return_landing else None
    for r0 in range(0, h, rows_per_chunk):
        r1 = min(h, r0 + rows_per_chunk)
        if scalar:  # one ray at a time (no libLLVM needed)
            rad_dr, lx, ly, reached_dr = _trace_scalar(
                mi_scene, *_camera_rays_numpy(camera, r0, r1, offsets, start_z_mm), max_depth)
        else:
            ray = _camera_rays(camera, r0, r1, offsets, start_z_mm)
            rad_dr, lx, ly, reached_dr = _trace(mi_scene, ray, max_depth)
        rad = np.asarray(rad_dr, dtype=np.float32)
        # per-pixel mean in a fixed order (samples are contiguous): deterministic
        image[r0:r1] = rad.reshape(r1 - r0, w, spp).mean(axis=2, dtype=np.float64)
        if landing is not None and reached_img is not None:
            land = np.stack([np.asarray(lx), np.asarray(ly)], axis=1)
            landing[r0:r1] = land.reshape(r1 - r0, w, spp, 2).mean(axis=2)
            reached_img[r0:r1] = np.asarray(reached_dr).reshape(r1 - r0, w, spp).all(axis=2)
        if progress is not None:
            progress(r1 - r0)
    out: dict[str, NDArray[Any]] = {"image": image}
    if landing is not None and reached_img is not None:
        out["landing_mm"] = landing
        out["reached"] = reached_img
    return out


def _render_interpolated(
    mi_scene: Any, camera: PinholeCamera, offsets: NDArray[np.float64], *, max_depth: int,
    start_z_mm: float, progress: Callable[[int], None] | None, tolerance_px: float,
    pattern_z_mm: float,
) -> dict[str, NDArray[Any]]:
    """:func:`render_geometric` with ``landing_tolerance_px``: the corners traced, the
    samples interpolated where :func:`interpolable_pixels` allows, traced elsewhere."""
    mi = mitsuba()
    h, w = camera.height_px, camera.width_px
    spp = offsets.shape[0]
    lx, ly = _corner_landing(mi_scene, camera, max_depth=max_depth, start_z_mm=start_z_mm)
    traced = ~interpolable_pixels(lx, ly, tolerance_px)
    pattern = _pattern_shape(mi_scene, pattern_z_mm)
    grid_x, grid_y = mi.Float(lx.ravel()), mi.Float(ly.ravel())
    image = np.zeros((h, w), dtype=np.float32)
    flat = image.reshape(-1)
    step = max(1, RAYS_PER_CHUNK // spp)
    done = rows_done = 0
    # interpolated pixels, then the traced ones, each in chunks of whole pixels
    for is_traced in (False, True):
        pixels = np.flatnonzero(traced.reshape(-1) == is_traced)
        for p0 in range(0, len(pixels), step):
            some = pixels[p0:p0 + step]
            if is_traced:
                ray = _camera_rays(camera, 0, 0, offsets, start_z_mm, pixels=some)
                rad_dr = _trace(mi_scene, ray, max_depth)[0]
            else:
                rad_dr = _pattern_radiance(
                    pattern, *_interpolated_points(grid_x, grid_y, w, some, offsets))
            rad = np.asarray(rad_dr, dtype=np.float32)
            # per-pixel mean in a fixed order (samples are contiguous): deterministic
            flat[some] = rad.reshape(len(some), spp).mean(axis=1, dtype=np.float64)
            done += len(some)
            if progress is not None:  # whole rows' worth of pixels finished
                progress(done // w - rows_done)
                rows_done = done // w
    return {"image": image, "traced": traced}
