"""fslab's PIV against OpenPIV's ``windef`` on OpenPIV's own recorded image pairs.

OpenPIV ships two real PIV recordings with its package (``openpiv/data``):

- ``test1``: ``exp1_001_a.bmp``, ``exp1_001_b.bmp``, 511 x 369 px, 8-bit;
- ``test4``: ``Camera1-0101.tif``, ``Camera1-0102.tif``, 1720 x 2304 px, 8-bit: a tank
  with a stirrer whose shaft and cage move by up to ~30 px between the frames.

There is no truth, so the benchmark measures agreement: OpenPIV's ``windef`` multipass
(``simple_multipass``) runs with its *default* settings (``openpiv.windef.PIVSettings()``:
windows 64, 32, 16 px, 50 % overlap, symmetric deformation with a cubic spline,
Gaussian sub-pixel fit, its validation and local-mean replacement) and fslab's PIV with
the same window sequence and overlap (``PIVSettings(windows_px=...)``), without
refinement passes (the same passes as OpenPIV) and with its default refinement (what
``fslab reconstruct --windows 64 32 16`` runs).

One convention for both: OpenPIV's ``windef`` returns ``x, y, u, v`` turned to y up (its
``tools.transform_coordinates``: the rows of ``y`` reversed and ``v`` negated); that
transform is its own inverse, so applying it again gives image coordinates (x along
columns, y along rows down, ``v`` toward larger row), fslab's. Both deform the two
images symmetrically, so both place a vector at the midpoint of the displacement. The
grids differ by half a pixel (OpenPIV labels a window ``k step + size / 2``, fslab
``k step + (size - 1) / 2`` centred in the image); OpenPIV's field is interpolated onto
fslab's points (bicubic spline, ``scipy.interpolate.RectBivariateSpline``), and only
points inside OpenPIV's grid are compared.

Scored: the RMS of the difference in ``u`` and ``v`` over every compared point, and over
those both engines keep (fslab's ``valid``, OpenPIV's flag 0 at each of the four OpenPIV
vectors around the point). ``test4``'s stirrer (its cage and shaft, rectangles drawn by
hand on the image, ``EXCLUDED_PX``) is a solid body, not the flow: vectors within a
first-pass window (64 px) of it are left out of the comparison, since a window that
overlaps it carries its motion into the next pass's predictor.

Run::

    .venv/bin/fslab bench real-pairs               # both pairs (~40 s)
    .venv/bin/fslab bench real-pairs --own         # and fslab's own schedule
    .venv/bin/fslab bench real-pairs --pairs test1 --json out.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.piv import PIVSettings, piv

__all__ = [
    "PAIRS",
    "OpenPIVField",
    "RealPair",
    "agreement",
    "compare_pair",
    "fslab_like",
    "openpiv_data",
    "read_pair",
    "run_command",
    "run_openpiv",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class RealPair:
    """One of OpenPIV's recorded pairs.

    Parameters
    ----------
    folder : str
        Its folder in ``openpiv/data``.
    files : (str, str)
        The first and the second frame.
    excluded_px : tuple of (x0, y0, x1, y1)
        Rectangles (px, x along columns, y along rows) that are not the flow (a solid
        body); vectors within ``margin_px`` of one are not compared.
    margin_px : int
        The margin around ``excluded_px`` (the first pass's window).
    """

    folder: str
    files: tuple[str, str]
    excluded_px: tuple[tuple[int, int, int, int], ...] = ()
    margin_px: int = 64


#: The pairs; test4's stirrer drawn by hand on ``Camera1-0101.tif``: its cage (from x =
#: 1080 px to the right edge, rows 900-1330) and its shaft above it (x 1340-1500).
PAIRS: dict[str, RealPair] = {
    "test1": RealPair("test1", ("exp1_001_a.bmp", "exp1_001_b.bmp")),
    "test4": RealPair("test4", ("Camera1-0101.tif", "Camera1-0102.tif"),
                      excluded_px=((1080, 900, 1720, 1330), (1340, 0, 1500, 900))),
}


def openpiv_data() -> Path:
    """OpenPIV's data folder (in the installed package)."""
    import openpiv

    return Path(openpiv.__file__).parent / "data"


def read_pair(name: str) -> tuple[npt.NDArray[Any], npt.NDArray[Any]]:
    """The two frames of ``PAIRS[name]`` as stored (8-bit grey)."""
    import cv2

    if name not in PAIRS:
        raise ValueError(f"pair {name!r} is not one of {', '.join(PAIRS)}")
    pair = PAIRS[name]
    out = []
    for f in pair.files:
        path = openpiv_data() / pair.folder / f
        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{path}: cannot be read (is openpiv installed with its data?)")
        out.append(img)
    return out[0], out[1]


@dataclass(frozen=True)
class OpenPIVField:
    """OpenPIV's result in image coordinates (y down, ``v`` toward larger row), px.

    ``x_px`` (nx,) and ``y_px`` (ny,) as OpenPIV labels its vectors; ``u_px``, ``v_px``,
    ``flags`` (ny, nx), flags True where its validation replaced a vector.
    """

    x_px: FloatArray
    y_px: FloatArray
    u_px: FloatArray
    v_px: FloatArray
    flags: BoolArray
    windows_px: tuple[int, ...]
    overlap_px: tuple[int, ...]
    seconds: float


def run_openpiv(a: npt.NDArray[Any], b: npt.NDArray[Any]) -> OpenPIVField:
    """OpenPIV's ``windef.simple_multipass`` with its default settings, in image coordinates."""
    from openpiv import windef
    from openpiv.tools import transform_coordinates

    s = windef.PIVSettings()
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        x, y, u, v, flags = windef.simple_multipass(a.astype(np.float64),
                                                    b.astype(np.float64), s)
    dt = time.perf_counter() - t0
    # transform_coordinates reverses y's rows and negates v: applied again it undoes itself
    x, y, u, v = transform_coordinates(np.asarray(x), np.asarray(y), np.array(u, dtype=float),
                                       np.array(v, dtype=float))
    return OpenPIVField(x_px=np.asarray(x[0], dtype=np.float64),
                        y_px=np.asarray(y[:, 0], dtype=np.float64),
                        u_px=np.asarray(u, dtype=np.float64),
                        v_px=np.asarray(v, dtype=np.float64),
                        flags=np.asarray(flags, dtype=bool),
                        windows_px=tuple(int(w) for w in s.windowsizes[:s.num_iterations]),
                        overlap_px=tuple(int(o) for o in s.overlap[:s.num_iterations]),
                        seconds=dt)


def fslab_like(field: OpenPIVField, *, max_refine: int = 0) -> PIVSettings:
    """fslab's PIV with OpenPIV's window sequence and overlap (its overlap must be the same
    fraction of every window, as fslab's is)."""
    fractions = {o / w for w, o in zip(field.windows_px, field.overlap_px, strict=True)}
    if len(fractions) != 1:
        raise ValueError(f"OpenPIV's overlap {field.overlap_px} px is not one fraction of its "
                         f"windows {field.windows_px} px")
    return PIVSettings(windows_px=tuple((w, w) for w in field.windows_px), overlap=fractions.pop(),
                       max_refine=max_refine)


def _excluded(pair: RealPair, x: FloatArray, y: FloatArray) -> BoolArray:
    xx, yy = np.meshgrid(x, y)
    out = np.zeros(xx.shape, dtype=bool)
    m = pair.margin_px
    for x0, y0, x1, y1 in pair.excluded_px:
        out |= (xx > x0 - m) & (xx < x1 + m) & (yy > y0 - m) & (yy < y1 + m)
    return out


def agreement(res: DisplacementField, field: OpenPIVField, excluded: BoolArray | None = None
              ) -> dict[str, Any]:
    """RMS, mean and median of fslab minus OpenPIV at fslab's points inside OpenPIV's grid.

    ``excluded`` (fslab's grid shape): points left out. Returns the numbers over every
    compared point (``rms_u_px`` ...) and over those both keep (``kept_rms_u_px`` ...).
    """
    from scipy.interpolate import RectBivariateSpline

    xo, yo = field.x_px, field.y_px
    cx = (res.x_px >= xo[0]) & (res.x_px <= xo[-1])
    cy = (res.y_px >= yo[0]) & (res.y_px <= yo[-1])
    x, y = res.x_px[cx], res.y_px[cy]
    uo = RectBivariateSpline(yo, xo, field.u_px)(y, x)
    vo = RectBivariateSpline(yo, xo, field.v_px)(y, x)
    # a point next to an OpenPIV vector it replaced: any of the four around it flagged
    flagged = RectBivariateSpline(yo, xo, field.flags.astype(np.float64), kx=1, ky=1)(y, x) > 0
    sel = np.ix_(cy, cx)
    du = res.u_px[sel] - uo
    dv = res.v_px[sel] - vo
    use = np.isfinite(du) & np.isfinite(dv)
    if excluded is not None:
        use &= ~excluded[sel]
    kept = use & res.valid[sel] & ~flagged

    def stats(prefix: str, s: BoolArray) -> dict[str, Any]:
        return {f"{prefix}n": int(s.sum()),
                f"{prefix}rms_u_px": float(np.sqrt(np.mean(du[s] ** 2))),
                f"{prefix}rms_v_px": float(np.sqrt(np.mean(dv[s] ** 2))),
                f"{prefix}mean_u_px": float(np.mean(du[s])),
                f"{prefix}mean_v_px": float(np.mean(dv[s])),
                f"{prefix}median_abs_px": float(np.median(np.hypot(du[s], dv[s])))}

    return {**stats("", use), **stats("kept_", kept), "n_points": int(du.size)}


def compare_pair(name: str, *, refine: tuple[int, ...] = (0, 4), own: bool = False
                 ) -> dict[str, Any]:
    """OpenPIV's default ``windef`` and fslab with the same windows (each ``max_refine`` of
    ``refine``) on ``PAIRS[name]``: the agreement and the times. ``own`` adds fslab's own
    schedule to the same final window (from twice it, spaced geometrically)."""
    a, b = read_pair(name)
    field = run_openpiv(a, b)
    same = fslab_like(field)
    rows: dict[str, Any] = {}
    for k in refine:
        runs = {f"max_refine={k}": dataclasses.replace(same, max_refine=k)}
        if own:
            runs[f"own, max_refine={k}"] = PIVSettings(window_px=same.window_px,
                                                       overlap=same.overlap, max_refine=k)
        for label, settings in runs.items():
            t0 = time.perf_counter()
            res = piv(a, b, settings=settings)
            dt = time.perf_counter() - t0
            excl = _excluded(PAIRS[name], res.x_px, res.y_px)
            rows[label] = {**agreement(res, field, excl), "seconds": dt,
                           "schedule": res.describe(), "replaced": int(res.replaced.sum()),
                           "n_vectors": int(res.u_px.size)}
    return {"pair": name, "shape_px": list(a.shape), "openpiv_windows_px": list(field.windows_px),
            "openpiv_overlap_px": list(field.overlap_px), "openpiv_seconds": field.seconds,
            "openpiv_replaced": int(field.flags.sum()), "openpiv_vectors": int(field.flags.size),
            "excluded_px": [list(r) for r in PAIRS[name].excluded_px],
            "margin_px": PAIRS[name].margin_px, "fslab": rows}


def run_command(args: argparse.Namespace, command: str) -> int:
    """The body of ``fslab bench real-pairs`` (:mod:`fslab.cli.bench_tools`): compare each
    pair, print the table and write ``--json``; returns the exit status."""
    out = []
    head = (f"{'pair':6s} {'fslab':18s} {'compared':>8s} {'RMS u':>7s} {'RMS v':>7s} "
            f"{'kept':>6s} {'RMS u':>7s} {'RMS v':>7s} {'median':>7s} {'s':>6s}")
    for name in args.pairs:
        r = compare_pair(name, refine=tuple(args.refine), own=args.own)
        out.append(r)
        print(f"\n{name}: {r['shape_px'][1]}x{r['shape_px'][0]} px, OpenPIV windef defaults: "
              f"windows {r['openpiv_windows_px']} px, overlap {r['openpiv_overlap_px']} px, "
              f"{r['openpiv_seconds']:.2f} s, {r['openpiv_replaced']} of "
              f"{r['openpiv_vectors']} vectors replaced")
        print(head)
        for label, f in r["fslab"].items():
            print(f"{name:6s} {label:18s} {f['n']:8d} {f['rms_u_px']:7.3f} {f['rms_v_px']:7.3f} "
                  f"{f['kept_n']:6d} {f['kept_rms_u_px']:7.3f} {f['kept_rms_v_px']:7.3f} "
                  f"{f['kept_median_abs_px']:7.3f} {f['seconds']:6.2f}")
        for label, f in r["fslab"].items():
            print(f"  {label}: {f['schedule']}")
    if args.json is not None:
        args.json.write_text(json.dumps({"command": command,
                                         "args": {k: str(val) for k, val in vars(args).items()},
                                         "pairs": out}, indent=2))
        print(f"\nwrote {args.json}")
    return 0


