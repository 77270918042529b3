"""The peer comparison: fslab's PIV against OpenPIV on image pairs rendered by the suite."""

from __future__ import annotations

import contextlib
import io
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fslab.benchmarks.suite.catalogue import BenchCase

__all__ = ["openpiv_best_windows", "peer_performance"]


def _peer_piv(run_dir: Path, camera: str, ref: str, window: int, repeat: int
              ) -> dict[str, Any]:
    """fslab's PIV and OpenPIV's windef on one rendered pair, same windows (a central crop)."""
    import numpy as np

    from fslab.benchmarks.peer_piv import (
        REFERENCE_LANDING,
        missing_peer,
        one_core,
        run_fslab,
        run_openpiv,
    )
    from fslab.reconstruct.correspondence import DisplacementField, correspondence
    from fslab.reconstruct.piv import PIVSettings
    from fslab.rundir import load_run

    run = load_run(run_dir)
    a = run.image(camera, ref).astype(np.float64)
    b = run.image(camera, "measurement").astype(np.float64)
    truth = run.truth(camera)
    field = DisplacementField(correspondence(truth.landing(REFERENCE_LANDING[ref]),
                                             truth.landing_mm))
    n = a.shape[0]
    crop = min(1024, n - 2 * int(0.08 * n))
    c0 = (n - crop) // 2
    a, b = a[c0:c0 + crop, c0:c0 + crop], b[c0:c0 + crop, c0:c0 + crop]

    def exact(x: Any, y: Any) -> tuple[Any, Any]:
        d = field.at(np.asarray(x) + c0, np.asarray(y) + c0, convention="midpoint")
        return d[..., 0], d[..., 1]

    windows = [4 * window, 2 * window, window]
    gu, gv = np.meshgrid(*(np.arange(window // 2, crop - window // 2, window // 2,
                                     dtype=float),) * 2)  # the final windows' centres
    d = field.at(gu + c0, gv + c0, convention="midpoint")
    gy, gx = np.gradient(d, window // 2, axis=(0, 1))
    same = PIVSettings(window_px=(window, window), overlap=0.5, n_passes=3,
                       initial_window_px=(windows[0], windows[0]), max_refine=0)
    out: dict[str, Any] = {"run": run_dir.name, "camera": camera, "pair": f"{ref} -> measurement",
                           "crop_px": crop, "windows_px": windows, "overlap": 0.5,
                           "exact_max_px": float(np.nanmax(np.hypot(d[..., 0], d[..., 1]))),
                           "exact_max_gradient": float(np.nanmax(np.abs([gx, gy])))}
    out["fslab"] = run_fslab(a, b, same, exact, repeat=repeat)
    with one_core():  # OpenPIV runs on one core
        out["fslab_one_core"] = run_fslab(a, b, same, exact, repeat=repeat)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            out["openpiv"] = run_openpiv(a, b, windows, 0.5, exact, repeat=repeat)
            best = openpiv_best_windows(window)
            try:  # its coarsest window may leave too few vectors on a small crop
                out["openpiv_best"] = {**run_openpiv(a, b, best, 0.5, exact, repeat=1),
                                       "windows_px": best}
            except Exception as exc:
                out["openpiv_best"] = {"windows_px": best, "error": f"{type(exc).__name__}: "
                                       f"{exc}".splitlines()[0]}
    except ImportError as exc:
        out["openpiv"] = {"error": missing_peer(exc)}
        return out
    f, o = out["fslab"], out["openpiv"]
    out["speed_ratio"] = f["vectors_per_s"] / o["vectors_per_s"]
    out["error_ratio"] = f["rms_px"] / o["rms_px"] if o["rms_px"] > 0 else None
    return out


def openpiv_best_windows(window: int) -> list[int]:
    """OpenPIV's best of the window sequences tried on the thesis-wave pairs (2048 px, final
    window 32 px): one coarser first pass and the final window twice, 256/128/64/32/32 (RMS
    6.1 px against 7.4 px with the shared 128/64/32 on the OrX pair at +-10 deg; 128/64/32/32/32
    gave 7.0 px, 256/128/64/32 6.2 px, no peak-ratio validation 7.4 px)."""
    return [8 * window, 4 * window, 2 * window, window, window]


def peer_performance(cases: Sequence[BenchCase], rows: Sequence[dict[str, Any]],
                     base: int, resolution_px: int | None, repeat: int = 2
                     ) -> dict[str, Any]:
    """PIV vectors per second, fslab vs OpenPIV, on a FS-SS pair and a stereo pair of the run."""
    ok = {(r["case"], r["method"]) for r in rows if r.get("status") == "ok"}
    run_dirs = {r["case"]: Path(r["run_dir"]) for r in rows if r.get("run_dir")}
    res = resolution_px or base
    window = 32 if res >= 1024 else 16
    picks: list[tuple[str, str, str]] = []  # case, camera, reference image
    pairs_of = (("fsss", "vertical", "flat_reference"), ("stereo", "left", "reference"))
    for method, camera, ref in pairs_of:
        for c in cases:
            if c.kind == "wave" and c.spec.params.get("mode") == "geometric" and (
                    c.name, method) in ok:
                picks.append((c.name, camera, ref))
                break
    pairs: list[dict[str, Any]] = []
    for case, camera, ref in picks:
        try:
            pairs.append({"case": case, **_peer_piv(run_dirs[case], camera, ref, window, repeat)})
        except Exception as exc:
            pairs.append({"case": case, "camera": camera,
                          "error": f"{type(exc).__name__}: {exc}".splitlines()[0]})
    return {"piv_vs_openpiv": pairs, "repeat": repeat}
