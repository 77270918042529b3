"""Triangle meshes of interface slabs and flat plates, as plain arrays.

A refracting layer is rendered as a solid whose top is the interface height
field (:mod:`fslab.render.surfaces`), with vertical side walls and, optionally, a
flat bottom.  This module builds those meshes as numpy arrays
(:class:`MeshPart`, one Mitsuba shape each); wrapping them into Mitsuba
shapes happens elsewhere.  Nothing here imports Mitsuba.

Three rendering traps shape the output:

1. A face lying on (or microns above) the pattern plane z = 0 loses rays,
   because Mitsuba offsets spawned rays by ~5 µm.  :func:`build_slab`
   therefore leaves the bottom open by default: a solid resting on the
   pattern is top + walls over the emissive plane.
2. Vertices shared across a sharp edge get averaged shading normals, and
   the dielectric refracts with the shading normal.  Every part has its own
   vertices (split at the creases between top, walls and bottom); walls and
   bottom carry their exact face normals, the top the analytic normals
   ``(−h_x, −h_y, 1)/|·|`` of the surface.
3. A ray that hits a shared triangle edge exactly can miss both triangles
   in Embree's default traversal and cross the interface unrefracted
   (landing 0.1–0.5 mm off).  The scenes are therefore built with Embree's
   robust traversal (:data:`fslab.render.mitsuba_scene.ROBUST_INTERSECTIONS`),
   which finds them.

Grid spacing and its error bound
--------------------------------
Let M bound the Hessian's spectral norm of h over the footprint
(``surface.curvature_bound_per_mm``).  For a point p in a triangle with
vertices vᵢ and barycentric weights λᵢ, Taylor expansion of h about p at each
vertex gives, since Σ λᵢ (vᵢ − p) = 0,

    h(p) − L(p) = −½ Σ λᵢ (vᵢ − p)ᵀ H(ξᵢ) (vᵢ − p),

so |h − L| ≤ (M/2) Σ λᵢ |vᵢ − p|² = (M/2) (R_c² − |p − c|²) ≤ (M/2) R_c², with
c, R_c the circumcentre and circumradius.  The grid triangles are right
triangles with legs Δx, Δy (a quad cut along its diagonal), whose circumcentre
is the midpoint of the diagonal d = √(Δx² + Δy²), R_c = d/2:

    max |h − L| ≤ (1/8) · M · (Δx² + Δy²)          (the 1-D (1/8) f'' Δ² along d)

:func:`grid_shape` picks square cells Δ = 2 √(tol / M) (so the bound equals
``max_height_error_mm``) and rounds the vertex counts up.  For a plane wave
the bound is 2× pessimistic (its curvature lies in one direction only), so the
measured error is about half the tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from fslab.limits import check_size
from fslab.validate import real, real_pair

if TYPE_CHECKING:
    import trimesh

    from fslab.render.surfaces import Surface

__all__ = [
    "MAX_VERTICES_PER_SIDE",
    "MESH_ERROR_FIELDS",
    "MIN_CLEARANCE_MM",
    "MeshPart",
    "build_plate",
    "build_slab",
    "grid_shape",
    "mesh_bytes",
    "mesh_error",
    "to_trimesh",
]

MAX_VERTICES_PER_SIDE = 4097
"""Largest top grid, per side (4097² ≈ 16.8 M vertices, 33.5 M triangles)."""

MIN_CLEARANCE_MM = 0.05
"""Smallest allowed gap (mm) between the interface and the slab bottom."""

#: Bytes :func:`build_slab` holds per top-grid vertex at its peak: the x, y, z grids, the
#: stacked vertices, the normals and the temporaries that compute them (float64, 3 x 24 B
#: held), two triangles of int32 indices (24 B). Measured with ``tracemalloc``: 140 B per
#: vertex at the peak for a cosine interface on a 1024 x 1024 grid.
BYTES_PER_VERTEX = 144


def mesh_bytes(nx: int, ny: int) -> int:
    """Peak bytes of the arrays of an ``nx`` x ``ny`` top grid (:data:`BYTES_PER_VERTEX`)."""
    return nx * ny * BYTES_PER_VERTEX

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class MeshPart:
    """One triangle mesh (one Mitsuba shape).

    Attributes
    ----------
    name : str
        Part name (``"top"``, ``"walls"``, ``"bottom"``).
    vertices_mm : ndarray, shape (V, 3), float64
        Vertex positions (mm).
    faces : ndarray, shape (F, 3), int32
        Vertex indices, counter-clockwise seen from outside (right-handed
        winding gives the outward normal).
    normals : ndarray, shape (V, 3), float64
        Unit per-vertex shading normals, outward.

    The arrays are made read-only.  Equality is identity (arrays do not compare
    as a single bool).
    """

    name: str
    vertices_mm: FloatArray
    faces: NDArray[np.int32]
    normals: FloatArray

    def __post_init__(self) -> None:
        v = np.ascontiguousarray(self.vertices_mm, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int32)
        n = np.ascontiguousarray(self.normals, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(
                f"MeshPart.vertices_mm has shape {v.shape}: must be (V, 3) positions in mm"
            )
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"MeshPart.faces has shape {f.shape}: must be (F, 3) vertex indices")
        if n.shape != v.shape:
            raise ValueError(
                f"MeshPart.normals has shape {n.shape}: must match vertices_mm {v.shape}"
            )
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(
                f"MeshPart.faces holds indices {f.min()}..{f.max()}: must be in 0..{len(v) - 1}"
            )
        for a in (v, f, n):
            a.setflags(write=False)
        object.__setattr__(self, "vertices_mm", v)
        object.__setattr__(self, "faces", f)
        object.__setattr__(self, "normals", n)

    @property
    def face_normals(self) -> FloatArray:
        """Unit geometric normals of the faces from their winding, shape (F, 3)."""
        t = self.vertices_mm[self.faces]
        c = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        return np.asarray(c / np.linalg.norm(c, axis=1, keepdims=True), dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"MeshPart(name={self.name!r}, vertices={len(self.vertices_mm)}, "
            f"faces={len(self.faces)})"
        )


# --------------------------------------------------------------------------------------
# grid planning
# --------------------------------------------------------------------------------------


def grid_shape(
    surface: Surface,
    *,
    footprint_mm: tuple[float, float] = (100.0, 100.0),
    spacing_mm: float | None = None,
    max_height_error_mm: float = 1e-4,
) -> tuple[int, int]:
    """Vertex counts (nx, ny) of the top grid that :func:`build_slab` will use.

    Parameters
    ----------
    surface : Surface
        The interface.
    footprint_mm : (float, float), optional
        Centred footprint, width along x and height along y (mm).
    spacing_mm : float, optional
        Largest allowed grid spacing (mm); overrides ``max_height_error_mm``.
        The spacing used is ``footprint / (n − 1)`` ≤ ``spacing_mm``.
    max_height_error_mm : float, optional
        Bound on the piecewise-linear height error (mm), met through
        (1/8) M (Δx² + Δy²) ≤ tol with M = ``surface.curvature_bound_per_mm``
        (see the module docstring).

    Returns
    -------
    (int, int)
        Vertices along x and along y, each in 2 … ``MAX_VERTICES_PER_SIDE``.

    Raises
    ------
    ValueError
        Bad arguments, an infinite curvature bound (a kink: pass
        ``spacing_mm``) or a grid above ``MAX_VERTICES_PER_SIDE``.
    """
    owner = "build_slab"
    fx, fy = real_pair(f"{owner}.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
    if spacing_mm is not None:
        step = real(f"{owner}.spacing_mm", spacing_mm, unit="mm", gt=0.0)
        why = f"spacing_mm={step:g} mm"
    else:
        tol = real(f"{owner}.max_height_error_mm", max_height_error_mm, unit="mm", gt=0.0)
        curv = float(surface.curvature_bound_per_mm((fx, fy)))
        if math.isinf(curv):
            raise ValueError(
                f"{owner}: {type(surface).__name__} has an unbounded curvature (a kink) over "
                f"the {fx:g} × {fy:g} mm footprint, so max_height_error_mm cannot choose the "
                "grid: pass spacing_mm"
            )
        if curv <= 0.0:
            return 2, 2
        step = 2.0 * math.sqrt(tol / curv)  # square cells: (1/8) M (2 Δ²) = tol
        why = (
            f"max_height_error_mm={tol:g} mm with curvature bound {curv:.4g} /mm "
            f"(spacing {step:.4g} mm)"
        )
    nx = math.ceil(fx / step - 1e-9) + 1
    ny = math.ceil(fy / step - 1e-9) + 1
    if max(nx, ny) > MAX_VERTICES_PER_SIDE:
        raise ValueError(
            f"{owner}: {why} needs a {nx} × {ny} vertex grid over the {fx:g} × {fy:g} mm "
            f"footprint, above the {MAX_VERTICES_PER_SIDE} × {MAX_VERTICES_PER_SIDE} cap: "
            "raise the tolerance or the spacing, or shrink the footprint"
        )
    nx, ny = max(nx, 2), max(ny, 2)
    check_size(f"{owner}: {why}: a {nx} × {ny} vertex grid", mesh_bytes(nx, ny),
               "FSLAB_MAX_MESH_BYTES")
    return nx, ny


# --------------------------------------------------------------------------------------
# parts
# --------------------------------------------------------------------------------------


def _grid_faces(nx: int, ny: int) -> NDArray[np.int32]:
    """Triangles of an (ny, nx) vertex grid, index j*nx + i, CCW seen from +z.

    Every quad is cut along the same diagonal, from (i, j) to (i+1, j+1).
    """
    idx = np.arange(nx * ny, dtype=np.int32).reshape(ny, nx)
    v00, v10 = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    v01, v11 = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    lower = np.stack([v00, v10, v11], axis=1)
    upper = np.stack([v00, v11, v01], axis=1)
    return np.ascontiguousarray(np.concatenate([lower, upper]), dtype=np.int32)


def _boundary_sides(grid: FloatArray) -> list[FloatArray]:
    """The four edges of a (ny, nx, 3) vertex grid, counter-clockwise seen from +z.

    South (y min, toward +x), east (x max, toward +y), north (toward −x), west
    (toward −y); consecutive sides share their corner points.
    """
    return [grid[0, :], grid[:, -1], grid[-1, ::-1], grid[::-1, 0]]


_OUTWARD = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0))


def _walls(sides: list[FloatArray], bottom_z_mm: float) -> MeshPart:
    """Vertical walls from ``bottom_z_mm`` up to each side's top profile.

    Each side has its own vertices (split at the vertical corner edges) with its
    exact outward face normal; its top vertices are copies of the given points,
    so the walls close the top part exactly.
    """
    verts, faces, normals = [], [], []
    offset = 0
    for side, out in zip(sides, _OUTWARD, strict=True):
        n = len(side)
        bottom = side.copy()
        bottom[:, 2] = bottom_z_mm
        verts.append(np.concatenate([bottom, side]))
        normals.append(np.tile(np.array(out), (2 * n, 1)))
        b = offset + np.arange(n - 1)
        t = b + n
        # Quad (B_i, B_i+1, T_i+1, T_i): walking CCW (seen from +z) along the side,
        # (B_i, B_i+1, T_i+1) winds with the outward normal t × z.
        faces.append(np.stack([b, b + 1, t + 1], axis=1))
        faces.append(np.stack([b, t + 1, t], axis=1))
        offset += 2 * n
    return MeshPart("walls", np.concatenate(verts), np.concatenate(faces), np.concatenate(normals))


def _bottom(sides: list[FloatArray], bottom_z_mm: float) -> MeshPart:
    """Flat bottom facing −z: a fan from the centre to every boundary edge segment.

    The fan uses the walls' bottom vertices, so the closed solid is watertight
    (no T-junctions); its triangles are slivers, which is harmless for a plane.
    """
    ring = np.concatenate([s[:-1] for s in sides]).copy()
    ring[:, 2] = bottom_z_mm
    centre = np.array(
        [
            [
                0.5 * (ring[:, 0].min() + ring[:, 0].max()),
                0.5 * (ring[:, 1].min() + ring[:, 1].max()),
                bottom_z_mm,
            ]
        ]
    )
    verts = np.concatenate([centre, ring])
    m = len(ring)
    i = np.arange(m)
    # ring is CCW seen from +z; (c, r_i+1, r_i) is then CCW seen from −z.
    fan = np.stack([np.zeros(m, dtype=np.int64), 1 + (i + 1) % m, 1 + i], axis=1)
    faces: NDArray[np.int32] = fan.astype(np.int32)
    normals = np.tile([0.0, 0.0, -1.0], (len(verts), 1))
    return MeshPart("bottom", verts, faces, normals)


def build_slab(
    surface: Surface,
    *,
    footprint_mm: tuple[float, float] = (100.0, 100.0),
    bottom_z_mm: float = 0.0,
    spacing_mm: float | None = None,
    max_height_error_mm: float = 1e-4,
    closed_bottom: bool = False,
) -> dict[str, MeshPart]:
    """Mesh a solid slab whose top is ``surface``, over a centred footprint.

    Parameters
    ----------
    surface : Surface
        The interface, z = h(x, y) (mm).
    footprint_mm : (float, float), optional
        Width along x and height along y of the slab, centred on the origin (mm).
        Make it larger than the field of view by 2 h tan α for cameras at α, so
        oblique rays cross the top rather than the walls.
    bottom_z_mm : float, optional
        Height of the slab bottom (mm): the lower end of the walls, and of the
        bottom face when ``closed_bottom``.
    spacing_mm : float, optional
        Largest grid spacing (mm); overrides ``max_height_error_mm``.
    max_height_error_mm : float, optional
        Bound on the height error of the piecewise-linear top (mm), see
        :func:`grid_shape` and the module docstring.
    closed_bottom : bool, optional
        Add a ``"bottom"`` face at ``bottom_z_mm`` facing −z.  Off by default:
        a solid resting on the pattern plane must not have a face on z = 0,
        because Mitsuba offsets rays spawned at a surface by ~5 µm (at 50 mm
        from the origin), so rays leaving a bottom face at, or microns above,
        z = 0 start below the pattern and miss it (trap 1 in the module
        docstring).  An open slab over the emitter refracts once at the top and
        reaches the pattern inside the medium, which is the physics of a solid
        on the pattern.
        Close the bottom for a layer that floats above the pattern by well
        more than that offset, or for volume/watertightness checks.

    Returns
    -------
    dict of str to MeshPart
        ``"top"``: the (ny, nx) grid of the height field, index j·nx + i with i
        along x, each quad cut along the diagonal (i, j)–(i+1, j+1) (a
        consistent choice; rays that hit those shared diagonals exactly are
        trap 3 in the module docstring, not handled here); per-vertex normals
        from the analytic gradient, n ∝ (−h_x, −h_y, 1).  ``"walls"``: four vertical
        sides from ``bottom_z_mm`` to the top's edge profile, each with its own
        vertices and its face normal (split at every crease, trap 2).
        ``"bottom"`` (only if ``closed_bottom``).  Merged by position
        (:func:`to_trimesh`), top + walls + bottom is watertight.

    Raises
    ------
    ValueError
        Bad arguments; a grid above ``MAX_VERTICES_PER_SIDE``; a surface not
        defined over the footprint; or an interface that comes within
        ``MIN_CLEARANCE_MM`` of the bottom (pierces it).
    """
    fx, fy = real_pair("build_slab.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
    bottom = real("build_slab.bottom_z_mm", bottom_z_mm, unit="mm")
    nx, ny = grid_shape(
        surface,
        footprint_mm=(fx, fy),
        spacing_mm=spacing_mm,
        max_height_error_mm=max_height_error_mm,
    )
    hmin, hmax = surface.height_range_mm((fx, fy))
    xs = np.linspace(-fx / 2.0, fx / 2.0, nx)
    ys = np.linspace(-fy / 2.0, fy / 2.0, ny)
    gx, gy = np.meshgrid(xs, ys)
    gz = surface.height_mm(gx, gy)
    if not np.all(np.isfinite(gz)):
        raise ValueError(
            f"build_slab: the interface {surface!r} is not defined everywhere on the "
            f"{fx:g} × {fy:g} mm footprint (non-finite heights)"
        )
    hmin = min(hmin, float(gz.min()))
    if hmin <= bottom + MIN_CLEARANCE_MM:
        raise ValueError(
            f"build_slab: the interface {surface!r} pierces the slab bottom: its heights "
            f"span {hmin:.6g} … {max(hmax, float(gz.max())):.6g} mm over the {fx:g} × {fy:g} mm "
            f"footprint, must stay above bottom_z_mm + {MIN_CLEARANCE_MM:g} = "
            f"{bottom + MIN_CLEARANCE_MM:.6g} mm"
        )
    grid = np.stack([gx, gy, gz], axis=-1)  # (ny, nx, 3)
    normals = surface.normal(gx, gy).reshape(-1, 3)
    top = MeshPart("top", grid.reshape(-1, 3), _grid_faces(nx, ny), normals)
    sides = _boundary_sides(grid)
    parts = {"top": top, "walls": _walls(sides, bottom)}
    if closed_bottom:
        parts["bottom"] = _bottom(sides, bottom)
    return parts


def build_plate(
    z_bottom_mm: float,
    z_top_mm: float,
    *,
    footprint_mm: tuple[float, float] = (100.0, 100.0),
) -> dict[str, MeshPart]:
    """Mesh a flat plate (a glass flat, a tank bottom) as three parts.

    Parameters
    ----------
    z_bottom_mm, z_top_mm : float
        Heights of the lower and upper faces (mm), ``z_top_mm > z_bottom_mm``.
    footprint_mm : (float, float), optional
        Width along x and height along y, centred on the origin (mm).

    Returns
    -------
    dict of str to MeshPart
        ``"top"`` (2 triangles, +z), ``"walls"`` (4 sides, 8 triangles) and
        ``"bottom"`` (2 triangles, −z), each with its own vertices and face
        normals, so that the caller can give each face its own BSDF (e.g. the
        top a glass/water interface when a liquid rests on it).  Merged by
        position the plate is watertight.  Keep ``z_bottom_mm`` well above the
        pattern plane (trap 1 in the module docstring) or leave out the bottom
        part.
    """
    owner = "build_plate"
    fx, fy = real_pair(f"{owner}.footprint_mm", footprint_mm, unit="mm",
                       gt=0.0, names="(width, height)")
    zb = real(f"{owner}.z_bottom_mm", z_bottom_mm, unit="mm")
    zt = real(f"{owner}.z_top_mm", z_top_mm, unit="mm")
    if not zt > zb:
        raise ValueError(
            f"{owner}.z_top_mm={zt!r} is out of range: must be > z_bottom_mm={zb!r} mm"
        )
    xs = np.array([-fx / 2.0, fx / 2.0])
    ys = np.array([-fy / 2.0, fy / 2.0])
    gx, gy = np.meshgrid(xs, ys)
    grid = np.stack([gx, gy, np.full_like(gx, zt)], axis=-1)
    up = np.tile([0.0, 0.0, 1.0], (4, 1))
    top = MeshPart("top", grid.reshape(-1, 3), _grid_faces(2, 2), up)
    sides = _boundary_sides(grid)
    ring = np.concatenate([s[:-1] for s in sides]).copy()  # 4 corners, CCW from +z
    ring[:, 2] = zb
    bottom = MeshPart(
        "bottom", ring, np.array([[0, 2, 1], [0, 3, 2]]), np.tile([0.0, 0.0, -1.0], (4, 1))
    )
    return {"top": top, "walls": _walls(sides, zb), "bottom": bottom}


# --------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------

_BARYCENTRIC: dict[int, list[tuple[float, float, float]]] = {
    1: [(1 / 3, 1 / 3, 1 / 3)],
    4: [(1 / 3, 1 / 3, 1 / 3), (0.5, 0.5, 0.0), (0.0, 0.5, 0.5), (0.5, 0.0, 0.5)],
    7: [
        (1 / 3, 1 / 3, 1 / 3),
        (0.5, 0.5, 0.0),
        (0.0, 0.5, 0.5),
        (0.5, 0.0, 0.5),
        (2 / 3, 1 / 6, 1 / 6),
        (1 / 6, 2 / 3, 1 / 6),
        (1 / 6, 1 / 6, 2 / 3),
    ],
}


#: What :func:`mesh_error` returns, in its order.
MESH_ERROR_FIELDS = ("max_height_error_mm", "rms_height_error_mm", "max_normal_error_deg",
                     "rms_normal_error_deg", "samples")


def mesh_error(
    surface: Surface,
    top: MeshPart,
    *,
    samples_per_triangle: Literal[1, 4, 7] = 4,
    chunk_faces: int = 500_000,
) -> dict[str, float]:
    """Compare a meshed top with the analytic surface inside its triangles.

    At barycentric sample points of every triangle the piecewise-linear mesh
    height is compared with h(x, y) at the same (x, y), and the shading normal
    as Mitsuba interpolates it (the barycentric mix of the vertex normals,
    normalised) with the analytic normal.

    Parameters
    ----------
    surface : Surface
        The analytic interface.
    top : MeshPart
        A height-field mesh of it (``build_slab(...)["top"]``).
    samples_per_triangle : {1, 4, 7}, optional
        1: centroid; 4: centroid and edge midpoints (where the linear error of
        a grid triangle peaks: the diagonal's midpoint is the circumcentre);
        7: also the points halfway between the centroid and the vertices.
    chunk_faces : int, optional
        Triangles processed at a time (memory bound).

    Returns
    -------
    dict of str to float
        :data:`MESH_ERROR_FIELDS`: ``max_height_error_mm``, ``rms_height_error_mm`` (mm,
        over all samples; edge midpoints count once per adjacent triangle),
        ``max_normal_error_deg``, ``rms_normal_error_deg`` (deg) and ``samples`` (number
        of points).
    """
    if samples_per_triangle not in _BARYCENTRIC:
        raise ValueError(
            f"mesh_error.samples_per_triangle={samples_per_triangle!r} is invalid: must be "
            "one of 1, 4, 7"
        )
    bary = _BARYCENTRIC[samples_per_triangle]
    pos = [np.ascontiguousarray(top.vertices_mm[:, c]) for c in range(3)]
    nrm = [np.ascontiguousarray(top.normals[:, c]) for c in range(3)]
    faces = top.faces
    max_h = max_n = 0.0
    sum_h2 = sum_n2 = 0.0
    count = 0
    step = max(int(chunk_faces), 1)
    for start in range(0, len(faces), step):
        corners = [faces[start : start + step, k] for k in range(3)]
        p = [[pos[c][i] for c in range(3)] for i in corners]  # p[corner][component]
        q = [[nrm[c][i] for c in range(3)] for i in corners]
        for b in bary:
            x, y, z = (b[0] * p[0][c] + b[1] * p[1][c] + b[2] * p[2][c] for c in range(3))
            nx, ny, nz = (b[0] * q[0][c] + b[1] * q[1][c] + b[2] * q[2][c] for c in range(3))
            dh = z - surface.height_mm(x, y)
            gx, gy = surface.gradient(x, y)
            # Angle between the interpolated normal and (−gx, −gy, 1): atan2(|a × b|, a · b),
            # which needs neither vector normalised.
            cross = np.sqrt((ny + nz * gy) ** 2 + (nz * gx + nx) ** 2 + (ny * gx - nx * gy) ** 2)
            ang = np.degrees(np.arctan2(cross, nz - nx * gx - ny * gy))
            max_h = max(max_h, float(np.max(np.abs(dh))))
            max_n = max(max_n, float(np.max(ang)))
            sum_h2 += float(np.dot(dh, dh))
            sum_n2 += float(np.dot(ang, ang))
            count += dh.size
    count = max(count, 1)
    return dict(zip(MESH_ERROR_FIELDS, (max_h, math.sqrt(sum_h2 / count), max_n,
                                        math.sqrt(sum_n2 / count), float(count)), strict=True))


def to_trimesh(parts: dict[str, MeshPart]) -> trimesh.Trimesh:
    """Merge parts into one ``trimesh.Trimesh``, joining coincident vertices.

    Parts are built so that their shared edges have bit-identical vertices; the
    merged mesh of a closed slab or plate is then watertight.  Shading normals
    are dropped (trimesh recomputes its own).
    """
    import trimesh

    verts, faces = [], []
    offset = 0
    for part in parts.values():
        verts.append(part.vertices_mm)
        faces.append(part.faces.astype(np.int64) + offset)
        offset += len(part.vertices_mm)
    return trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=True)
