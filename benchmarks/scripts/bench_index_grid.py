"""Grid indexing of calibration targets against the plain local fits: CPU seconds, same match.

Run as ``.venv/bin/python benchmarks/scripts/bench_index_grid.py RUN [RUN ...]`` on run
directories that hold target images, e.g. made by::

    .venv/bin/fslab render plexiglas_wave_orx -o /tmp/orx_256 --resolution 256 \\
        --images calib_z0 calib_z1 --no-previews
    .venv/bin/fslab render plexiglas_wave_orx -o /tmp/orx_2048 --images calib_z0 calib_z1 \\
        --no-previews

For each camera and target plane of each run,
:func:`~fslab.reconstruct.calibration.index_grid` indexes the detected dots ``--pairs``
times with its lattice growth
(:func:`~fslab.reconstruct.calibration.grid_growth.grow_lattice`) and as many times with
:func:`plain_grow` in its place (the growth as written with NumPy's general solvers: the
indexed points stacked anew each round and per point taken, ``matrix_rank`` + ``lstsq`` for
the affine map, :func:`~fslab.reconstruct.calibration._common.fit_homography`'s SVD for the
homography, a k-d tree query per site), in turn, the plain one first in even pairs and last
in odd ones, so a busy host slows both alike. The two matches must be the same (indices,
dots, outliers, points; residuals to 1e-9 px). Reported: the median CPU seconds of each and
their ratio, and the same for the whole :func:`~fslab.reconstruct.calibration.calibrate_run`
of the first run (``--calibrate-pairs``), with the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from fslab.reconstruct.calibration import (
    GridMatch,
    TargetSpec,
    calibrate_run,
    detect_dots,
    index_grid,
    indexing,
)
from fslab.reconstruct.calibration._common import apply_homography, fit_homography
from fslab.rundir import load_run

__all__ = ["main", "plain_grow", "plain_predict"]

Site = tuple[int, int]
#: ``observe(q, found, uv, e_x, e_y, step, pred, loc_step)`` at each prediction of
#: :func:`plain_grow`: the site, the sites indexed (to dots, in the order indexed), their
#: image points, the lattice axes and step at the origin, the prediction and local step
Observer = Callable[[Site, dict[Site, int], np.ndarray, np.ndarray, np.ndarray, float,
                     np.ndarray, float], None]


def plain_predict(q: Site, ij: np.ndarray, uv: np.ndarray, dq: np.ndarray, e_x: np.ndarray,
                  e_y: np.ndarray, step: float) -> tuple[np.ndarray, float]:
    """The local prediction of lattice site ``q`` with NumPy's general solvers.

    ``ij`` (lattice), ``uv`` (px): the indexed points in the order indexed; ``dq`` their
    Chebyshev distances from ``q``. Returns the predicted position and the local step (px).
    """
    qa = np.array([[q[0], q[1]]], dtype=np.float64)
    for radius in (2, 3, 5):
        near = dq <= radius
        if np.count_nonzero(near) < 3:
            continue
        src, dst = ij[near], uv[near]
        a = np.column_stack([src, np.ones(len(src))])
        if np.linalg.matrix_rank(a) < 3:
            continue
        aff = np.linalg.lstsq(a, dst, rcond=None)[0]
        loc_step = float(min(np.linalg.norm(aff[0]), np.linalg.norm(aff[1])))
        if len(src) >= 6:
            return apply_homography(fit_homography(src, dst), qa)[0], loc_step
        return np.array([q[0], q[1], 1.0]) @ aff, loc_step
    nb = int(np.argmin(dq))
    return uv[nb] + (q[0] - ij[nb, 0]) * e_x + (q[1] - ij[nb, 1]) * e_y, step


def plain_grow(observe: Observer | None = None) -> Callable[..., None]:
    """A stand-in for ``grow_lattice`` (same arguments) that grows with :func:`plain_predict`."""

    def grow(found: dict[Site, int], pts: np.ndarray, tree: cKDTree, e_x: np.ndarray,
             e_y: np.ndarray, step: float, half: tuple[int, int],
             search_fraction: float) -> None:
        hc, hr = half
        used = set(found.values())
        tried: dict[Site, int] = {}
        while True:
            cand = {(i + di, j + dj) for i, j in found
                    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))}
            cand = {q for q in cand if q not in found and abs(q[0]) <= hc and abs(q[1]) <= hr}
            ij = np.array(list(found), dtype=np.float64)
            uv = pts[np.array(list(found.values()))]
            added = 0
            for q in sorted(cand, key=lambda t: (abs(t[0]) + abs(t[1]), t)):
                dq = np.abs(ij - np.array(q, dtype=np.float64)).max(axis=1)
                n_near = int(np.count_nonzero(dq <= 5))
                if tried.get(q) == n_near:
                    continue
                tried[q] = n_near
                pred, loc_step = plain_predict(q, ij, uv, dq, e_x, e_y, step)
                if observe is not None:
                    observe(q, found, uv, e_x, e_y, step, pred, loc_step)
                dist, k = tree.query(pred, k=1)
                if dist < search_fraction * loc_step and int(k) not in used:
                    found[q] = int(k)
                    used.add(int(k))
                    ij = np.vstack([ij, np.array(q, dtype=np.float64)])
                    uv = np.vstack([uv, pts[int(k)]])
                    added += 1
            if added == 0:
                return

    return grow


@contextmanager
def plain_growth(observe: Observer | None = None) -> Iterator[None]:
    """:func:`index_grid` grows with :func:`plain_grow` inside the block."""
    fast = indexing.grow_lattice
    indexing.grow_lattice = plain_grow(observe)
    try:
        yield
    finally:
        indexing.grow_lattice = fast


def same_match(a: GridMatch, b: GridMatch) -> bool:
    """Same indices, dots, outliers and points; residuals within 1e-9 px."""
    return (np.array_equal(a.indices, b.indices) and np.array_equal(a.dot_ids, b.dot_ids)
            and a.n_outliers == b.n_outliers and np.array_equal(a.image_px, b.image_px)
            and np.array_equal(a.object_mm, b.object_mm)
            and bool(np.all(np.abs(a.residual_px - b.residual_px) <= 1e-9)))


def _paired(run_fast: Callable[[], Any], pairs: int) -> tuple[list[float], list[float]]:
    """CPU seconds of ``run_fast`` and of the same with the plain growth, in turn."""
    fast_s: list[float] = []
    plain_s: list[float] = []
    for i in range(pairs):
        for plain in ((True, False) if i % 2 == 0 else (False, True)):
            t0 = time.process_time()
            if plain:
                with plain_growth():
                    run_fast()
            else:
                run_fast()
            (plain_s if plain else fast_s).append(time.process_time() - t0)
    return fast_s, plain_s


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("runs", nargs="+", type=Path, help="run directories with target images")
    ap.add_argument("--pairs", type=int, default=7)
    ap.add_argument("--calibrate-pairs", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    out: dict[str, Any] = {"loadavg_before": os.getloadavg(), "images": []}
    for path in args.runs:
        run = load_run(path)
        spec = TargetSpec.from_setup(run.scene.calibration)
        n_planes = len(run.scene.calibration.plane_heights_mm)
        for cam in run.cameras:
            for k in range(n_planes):
                dots = detect_dots(run.image(cam, f"calib_z{k}"))
                fast = index_grid(dots, spec)
                with plain_growth():
                    plain = index_grid(dots, spec)
                fast_s, plain_s = _paired(partial(index_grid, dots, spec), args.pairs)
                row: dict[str, Any] = {
                    "run": str(path), "camera": cam, "plane": k, "px": dots.image_shape[1],
                    "dots": len(fast), "same": same_match(fast, plain),
                    "plain_s": statistics.median(plain_s), "fast_s": statistics.median(fast_s)}
                row["ratio"] = row["plain_s"] / row["fast_s"]
                out["images"].append(row)
                print(f"{path.name} {cam:9s} calib_z{k} {row['px']:5d} px {row['dots']:4d} dots "
                      f"same={row['same']}  plain {1e3 * row['plain_s']:7.1f} ms  "
                      f"fast {1e3 * row['fast_s']:6.1f} ms  {row['ratio']:.2f}x", flush=True)
    run = load_run(args.runs[0])
    fast_s, plain_s = _paired(lambda: calibrate_run(run), args.calibrate_pairs)
    out["calibrate_run"] = {"run": str(args.runs[0]), "plain_s": statistics.median(plain_s),
                            "fast_s": statistics.median(fast_s)}
    out["loadavg_after"] = os.getloadavg()
    cr = out["calibrate_run"]
    print(f"calibrate_run({args.runs[0].name}): plain {cr['plain_s']:.3f} s  fast "
          f"{cr['fast_s']:.3f} s  {cr['plain_s'] / cr['fast_s']:.2f}x")
    ratios = [r["ratio"] for r in out["images"]]
    print(f"index_grid: median {statistics.median(ratios):.2f}x (min {min(ratios):.2f}x), "
          f"all same: {all(r['same'] for r in out['images'])}; load average "
          f"{out['loadavg_before'][0]:.2f} -> {out['loadavg_after'][0]:.2f}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
