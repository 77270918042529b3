"""What runs in a stage's process, and how a stage's process is started and measured.

Each stage runs in a Python process of its own (:func:`run_child`), which runs
:func:`child_main` and reads its own peak resident memory (``VmHWM``) as it exits.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fslab.benchmarks.scaling.stages import (
    CAMERAS,
    CLI_STAGES,
    GEOMETRIC,
    PIV_PAIRS,
    STARTUP_MODULES,
)

__all__ = ["ChildOutcome", "child_main", "run_child"]

_BOOT = ("import sys\nfrom fslab.benchmarks.scaling.children import child_main\n"
         "raise SystemExit(child_main(sys.argv[1:]))")


def _own_peak_rss_mib() -> tuple[float | None, str]:
    """This process's peak resident memory (MiB) and where it was read."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024, "VmHWM"
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "getrusage"
    except (ImportError, OSError):
        return None, "none"


def _cli(args: Sequence[str]) -> dict[str, Any]:
    """Run ``python -m fslab ARGS`` in this process."""
    import runpy

    sys.argv = ["fslab", *args]
    try:
        runpy.run_module("fslab", run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        code = exc.code
        if code not in (0, None):
            raise SystemExit(code if isinstance(code, int) else 1) from None
    return {}


def _truth(scene_path: str, resolution_px: int) -> dict[str, Any]:
    """The exact truth of every camera, traced as the render traces it (no images)."""
    from fslab.render.run import CameraTruths
    from fslab.render.scene import load_scene

    scene = load_scene(Path(scene_path), overrides=GEOMETRIC, resolution_px=resolution_px)
    imp = scene.imperfections
    timings: dict[str, Any] = {}
    truths = CameraTruths(scene, timings)
    cameras = scene.cameras.cameras(list(CAMERAS))
    for name, camera in cameras.items():
        lensed = imp.lensed(camera)
        truth = truths.camera(name, imp.moved(lensed, measurement=True), scene.frames[0],
                              imp.moved(lensed))
        del truth  # the render writes a camera's truth before it traces the next
    seconds = {name: timings[f"truth_{name}_s"] for name in cameras}  # CameraTruths' keys
    return {"trace_s": seconds, "work_s": sum(seconds.values())}


def _piv_inputs(run_dir: str, out_dir: str) -> dict[str, Any]:
    """Each pair's PIV settings and region of interest as its method used them.

    Writes the masks to ``out_dir`` (``.npy``) and returns the pairs; a method whose
    reconstruction is missing, or that did not use PIV, gives no pair.
    """
    import numpy as np

    from fslab.reconstruct.runinputs import camera_mask
    from fslab.reconstruct.truth import roi_mask
    from fslab.rundir import load_run

    run = load_run(run_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pairs: list[dict[str, Any]] = []
    for method, reference in PIV_PAIRS:
        try:
            s = dict(run.result(method).settings)
        except (OSError, ValueError):
            continue
        if s.get("engine", "piv") != "piv" or not s.get("window_px"):
            continue
        camera = str(s["camera"]) if method == "fsss" else str(s["cameras"][0])
        roi = (roi_mask(run.truth(camera)) if s.get("roi") == "truth" and run.has_truth
               else None)
        mask, _ = camera_mask(run, camera, s.get("mask_files") or {}, roi,
                              sense=s.get("mask_sense", "keep"))
        mask_file = None
        if mask is not None:
            mask_file = str(out / f"{method}_{camera}_mask.npy")
            np.save(mask_file, mask)
        first = s.get("initial_window_px")
        pairs.append({"method": method, "camera": camera, "reference": reference,
                      "window_px": list(s["window_px"]), "overlap": s["overlap"],
                      "n_passes": s["n_passes"], "validation": dict(s["validation"]),
                      "initial_window_px": None if first is None else [first, first],
                      "mask": mask_file})
    (out / "pairs.json").write_text(json.dumps(pairs, indent=1) + "\n")
    return {"pairs": len(pairs)}


def _piv(run_dir: str, inputs_dir: str) -> dict[str, Any]:
    """Time :func:`fslab.reconstruct.piv.piv` on each pair :func:`_piv_inputs` wrote."""
    import numpy as np

    from fslab.reconstruct.piv import PIVSettings, piv
    from fslab.rundir import load_run

    run = load_run(run_dir)
    pairs = json.loads((Path(inputs_dir) / "pairs.json").read_text())
    if not pairs:
        raise ValueError("no reconstruction to take the PIV settings from")
    seconds: dict[str, float] = {}
    vectors: dict[str, int] = {}
    for p in pairs:
        settings = PIVSettings(
            window_px=tuple(p["window_px"]), overlap=p["overlap"], n_passes=p["n_passes"],
            initial_window_px=(None if p["initial_window_px"] is None
                               else tuple(p["initial_window_px"])),
            **p["validation"])
        ref = run.image(p["camera"], p["reference"])
        meas = run.image(p["camera"], "measurement")
        mask = None if p["mask"] is None else np.load(p["mask"])
        t0 = time.perf_counter()
        res = piv(ref, meas, settings=settings, mask=mask)
        key = f"{p['method']}/{p['camera']}"
        seconds[key] = time.perf_counter() - t0
        vectors[key] = int(res.u_px.size)
        del ref, meas, mask, res
    return {"pair_s": seconds, "vectors": vectors, "work_s": sum(seconds.values())}


def _startup(stage: str) -> dict[str, Any]:
    """Import what ``stage`` imports before its work, and nothing else."""
    import contextlib
    import importlib
    import io

    for name in STARTUP_MODULES[stage]:
        importlib.import_module(name)
    if stage in CLI_STAGES:
        with contextlib.redirect_stdout(io.StringIO()):
            _cli(["--help"])
    if stage == "render":
        from fslab.render.backend import select_variant

        select_variant(None)
    return {}


def child_main(argv: Sequence[str]) -> int:
    """The entry point of a stage's process: ``REPORT KIND PAYLOAD``.

    Runs the stage ``KIND`` (``cli``, ``truth``, ``piv_inputs``, ``piv``, ``startup``)
    with its JSON ``PAYLOAD`` and writes ``REPORT`` (JSON): ``rc``, ``seconds_s`` (in
    this process), ``peak_rss_mib``, ``rss_source``, ``result`` and, on failure,
    ``error``. Returns the exit status.
    """
    report, kind, payload = argv[0], argv[1], json.loads(argv[2])
    t0 = time.perf_counter()
    out: dict[str, Any] = {"rc": 0, "result": {}}
    try:
        if kind == "cli":
            out["result"] = _cli(payload)
        elif kind == "truth":
            out["result"] = _truth(payload["scene"], payload["resolution_px"])
        elif kind == "piv_inputs":
            out["result"] = _piv_inputs(payload["run"], payload["out"])
        elif kind == "piv":
            out["result"] = _piv(payload["run"], payload["inputs"])
        elif kind == "startup":
            out["result"] = _startup(payload["stage"])
        else:
            raise ValueError(f"unknown stage kind {kind!r}")
    except SystemExit as exc:
        out.update(rc=exc.code if isinstance(exc.code, int) else 1,
                   error=f"exit status {exc.code}")
    except Exception as exc:  # reported to the parent, which goes on
        import traceback

        traceback.print_exc()
        out.update(rc=1, error=f"{type(exc).__name__}: {exc}".splitlines()[0])
    out["seconds_s"] = time.perf_counter() - t0
    out["peak_rss_mib"], out["rss_source"] = _own_peak_rss_mib()
    Path(report).write_text(json.dumps(out, indent=1) + "\n")
    return int(out["rc"])


@dataclass(frozen=True)
class ChildOutcome:
    """What one stage's process did.

    Parameters
    ----------
    rc : int
        Exit status.
    wall_s : float
        From start to exit, as the parent saw it (interpreter start-up included).
    cpu_s : float
        User and system CPU time of the process (``os.wait4``).
    peak_rss_mib : float or None
        The process's own peak resident memory (``VmHWM``), None if it wrote no report.
    wait4_maxrss_mib : float
        ``os.wait4``'s ``ru_maxrss``: at least the parent's peak (see
        :mod:`fslab.benchmarks.scaling`).
    report : dict
        What the process wrote (:func:`child_main`); ``error`` on failure.
    """

    rc: int
    wall_s: float
    cpu_s: float
    peak_rss_mib: float | None
    wait4_maxrss_mib: float
    report: dict[str, Any]

    @property
    def ok(self) -> bool:
        """Whether the stage finished."""
        return self.rc == 0 and self.peak_rss_mib is not None

    def error(self, log: Path) -> str:
        """One line: the report's error, a signal, else the log's last line."""
        if self.rc < 0:
            why = " (out of memory?)" if self.rc == -9 else ""
            return (f"killed by signal {-self.rc}{why}; its peak so far (wait4) "
                    f"{self.wait4_maxrss_mib:.0f} MiB")
        if self.report.get("error") and self.report["error"] != "exit status 2":
            return str(self.report["error"])
        try:
            lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        except OSError:
            lines = []
        return lines[-1].strip() if lines else f"exit status {self.rc}"


def run_child(kind: str, payload: Any, log: Path) -> ChildOutcome:
    """Run one stage in a new Python process (:func:`child_main`) and wait for it.

    Its output goes to ``log``, its report next to it (``.json``).
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    report = log.with_suffix(".json")
    report.unlink(missing_ok=True)
    argv = [sys.executable, "-c", _BOOT, str(report), kind, json.dumps(payload)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("w") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
    proc.returncode = rc = os.waitstatus_to_exitcode(status)
    try:
        doc = json.loads(report.read_text())
    except (OSError, ValueError):
        doc = {}
    return ChildOutcome(rc=rc, wall_s=wall, cpu_s=usage.ru_utime + usage.ru_stime,
                        peak_rss_mib=doc.get("peak_rss_mib"),
                        wait4_maxrss_mib=usage.ru_maxrss / 1024, report=doc)
