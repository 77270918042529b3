"""The benchmark suites: every case of the thesis, run by every method that applies.

Two suites hold the same cases:

``thesis``
    The thesis's camera (2048 x 2048 px, 100 mm field of view) and PIV
    windows; the real numbers (about an hour and more on 2 cores).
``quick``
    Each case shrunk to 256 x 256 px at 0.2 mm/px (51.2 mm field of view,
    0.8 mm dots, 80 mm pattern and slab, an 11 x 11 target at 5 mm pitch, 4
    samples per pixel) with windows to match; a few minutes on 2 cores. The
    same physics at a coarser sampling: its numbers are loose, its structure
    is the thesis suite's. (A 19.2 mm field of view is too small: the two
    stereo cameras cross a 20 mm slab h tan(alpha) to either side of the
    centre, 8.7 mm at 23.5 deg, and the view they share vanishes.)

Cases (names as in ``--only``): ``flat20_a05 .. flat20_a23p5`` (20 mm
Plexiglas flat at 5, 10, 15 and 23.5 deg), ``flat_glass_1p88``,
``flat_glass_10``, ``wave_orx_a05 .. wave_orx_a23p5`` and ``wave_ory_*``
(Plexiglas wave at each angle; FS-SS once per orientation, on the 10 deg
case: the vertical camera does not depend on the stereo angle),
``lens_convex``, ``lens_concave``, ``circular_appB``, ``tank_droplet``,
``tank_two_source`` and, in physical mode (path tracer, Fresnel, sensor
noise), ``flat20_a10_phys``, ``wave_ory_a10_phys`` and ``tank_droplet_phys``.
FS-SS is not run on the flats (a flat has no slope: FS-SS returns its reference
height by construction).

:func:`run_suite` renders (or reuses) and reconstructs each case with
:func:`fslab.benchmarks.cases.run_case`, which never raises, so a failing case is
reported with its reason while the others run on; it records the end-to-end
time and peak memory of each case, the machine, and compares fslab's PIV with
OpenPIV on image pairs of the same run. :mod:`fslab.benchmarks.report` writes the
report.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import importlib.metadata
import io
import json
import os
import platform
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from fslab.benchmarks.cases import METRIC_KEYS, CaseSpec, run_case

__all__ = [
    "BASE_RESOLUTION",
    "QUICK_OVERRIDES",
    "SUITES",
    "BenchCase",
    "SuiteName",
    "SuiteResult",
    "ThesisRef",
    "get_suite",
    "machine_info",
    "method_key",
    "run_suite",
]

SuiteName = Literal["thesis", "quick"]
SUITES: tuple[SuiteName, ...] = ("thesis", "quick")

#: Sensor size (px) the windows of each suite are chosen for.
BASE_RESOLUTION: dict[str, int] = {"thesis": 2048, "quick": 256}

#: The quick suite's shrink of a thesis scene: 256 px at 0.2 mm/px (the thesis camera's
#: 7.6 um pixel pitch scaled so that 256 px span 51.2 mm), dots 4 px as in the thesis.
QUICK_OVERRIDES: tuple[str, ...] = (
    "cameras.resolution_px=256", "cameras.pixel_pitch_um=28.5714", "pattern.size_mm=[80, 80]",
    "pattern.dot_diameter_mm=0.8", "stack.footprint_mm=[80, 80]",
    "calibration.size_mm=[60, 60]", "calibration.rows=11", "calibration.cols=11",
    "calibration.pitch_mm=5.0", "calibration.dot_diameter_mm=1.4", "render.spp=4",
)

#: Samples per pixel of the physical-mode cases (path tracer; thesis, quick).
PHYSICAL_SPP: dict[str, int] = {"thesis": 16, "quick": 16}

#: The sensor sizes (px) a suite may be run at.
MIN_RESOLUTION, MAX_RESOLUTION = 64, 8192

_ANGLES: tuple[float, ...] = (5.0, 10.0, 15.0, 23.5)


@dataclass(frozen=True)
class ThesisRef:
    """What the thesis measured for a case (real images), printed beside our number.

    Parameters
    ----------
    method : {"fsss", "stereo"}
        The method (for stereo: every estimator's row is shown beside it; the
        thesis's own estimator is ``dz``, eq. 4.6).
    text : str
        The thesis's statement, with units.
    metric : str, optional
        The column of ours to show beside it (one of
        :data:`fslab.benchmarks.cases.METRIC_KEYS`); ``None`` for a qualitative
        statement.
    value : float, optional
        The thesis's number in that column's unit (a magnitude).
    source : str
        Where in the thesis (section, figure).
    """

    method: str
    text: str
    metric: str | None = None
    value: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        if self.method not in ("fsss", "stereo"):
            raise ValueError(f"ThesisRef.method={self.method!r}: allowed 'fsss', 'stereo'")
        if self.metric is not None and self.metric not in METRIC_KEYS:
            raise ValueError(f"ThesisRef.metric={self.metric!r}: not a metric column")


@dataclass(frozen=True)
class BenchCase:
    """One case of a suite: what to run, what it is, what the thesis measured.

    Parameters
    ----------
    spec : CaseSpec
        Scene, overrides, methods and method settings.
    kind : str
        ``flat``, ``wave``, ``lens``, ``circular`` or ``tank``.
    title : str
        One line for the report.
    thesis : tuple of ThesisRef
        The thesis's numbers for this case.
    """

    spec: CaseSpec
    kind: str
    title: str
    thesis: tuple[ThesisRef, ...] = ()

    @property
    def name(self) -> str:
        """The case name (``--only``, run directory, thresholds key)."""
        return self.spec.name

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        s = self.spec
        return {"name": s.name, "kind": self.kind, "title": self.title, "scene": s.scene,
                "overrides": list(s.overrides), "methods": list(s.methods),
                "resolution_px": s.resolution_px, "fsss": _jsonable(s.fsss),
                "stereo": _jsonable(s.stereo), "params": _jsonable(s.params),
                "thesis": [dataclasses.asdict(t) for t in self.thesis]}


def method_key(row: Mapping[str, Any]) -> str:
    """``fsss``, ``stereo/dz``, ``stereo/slope`` (or ``stereo`` for a failed stereo run)."""
    est = row.get("estimator") or "-"
    return str(row["method"]) if est == "-" else f"{row['method']}/{est}"


# --------------------------------------------------------------------------- case table

def _angles(a: float) -> str:
    return f"cameras.stereo_angles_deg=[{-a}, {a}]"


def _tag(a: float) -> str:
    return f"a{a:04.1f}".replace(".0", "").replace(".", "p")


def _scaled(window: tuple[int, int], factor: float) -> tuple[int, int]:
    """A window (px) scaled with the sensor size, even, at least 12 px."""
    return (max(12, 2 * round(window[0] * factor / 2)), max(12, 2 * round(window[1] * factor / 2)))


_FSSS_WAVE = ThesisRef("fsss", "mean-height error 2 %", "mean_height_error_rel_pct", 2.0,
                       "ch. 5.2.1, fig. 5.2")
_FSSS_AMP = ThesisRef("fsss", "amplitude error 3 %", "amplitude_error_rel_pct", 3.0,
                      "ch. 5.2.1, fig. 5.2")
_FSSS_WL = ThesisRef("fsss", "wavelength error 3.38 %", "wavelength_error_rel_pct", 3.38,
                     "ch. 5.2.1, fig. 5.2")
_ORY = (
    ThesisRef("stereo", "amplitude error 0.08 mm (each angle)", "amplitude_error_mm", 0.08,
              "ch. 5.2.2, fig. 5.6"),
    ThesisRef("stereo", "amplitude error 8 %", "amplitude_error_rel_pct", 8.0,
              "ch. 5.2.2, fig. 5.6"),
    ThesisRef("stereo", "wavelength error 0.5 mm (each angle)", "wavelength_error_mm", 0.5,
              "ch. 5.2.2, fig. 5.6"),
    ThesisRef("stereo", "wavelength error 2.5 %", "wavelength_error_rel_pct", 2.5,
              "ch. 5.2.2, fig. 5.6"),
)
#: Thesis ch. 5.2.2 (fig. 5.7): mean-height error of the OrX wave per angle (mm); the text
#: repeats "15 deg" for the last value, which is the 23.5 deg case.
_ORX_MEAN = {5.0: 0.286, 10.0: 0.12, 15.0: 0.101, 23.5: 0.15}
_FLAT20_REL = {5.0: 0.097, 10.0: 0.353, 23.5: 0.073}

#: What the thesis saw on the droplet ripple in the tank (real images).
_TANK_DROPLET: tuple[ThesisRef, ...] = (
    ThesisRef("fsss", "smooth ripple, 28 x 28 px windows", source="fig. 5.13"),
    ThesisRef("stereo", "section X0 matches FS-SS to sub-mm; Y0 amplitude much too large, "
              "mean height sub-mm", source="figs. 5.14-5.15"))


def _orx(a: float) -> tuple[ThesisRef, ...]:
    return (
        ThesisRef("stereo", "amplitude reversed (sign -1) and much too large",
                  "correlation_sign", -1.0, "ch. 5.2.2, fig. 5.7; ch. 5.4"),
        ThesisRef("stereo", f"mean-height error {_ORX_MEAN[a]} mm", "mean_height_error_mm",
                  _ORX_MEAN[a], "ch. 5.2.2, fig. 5.7"),
        ThesisRef("stereo", "wavelength error 2.5 %", "wavelength_error_rel_pct", 2.5,
                  "ch. 5.2.2, fig. 5.7"),
    )


def _flat20(a: float) -> tuple[ThesisRef, ...]:
    refs: list[ThesisRef] = []
    if a in _FLAT20_REL:
        refs.append(ThesisRef("stereo", f"mean-height error {_FLAT20_REL[a]} %",
                              "mean_height_error_rel_pct", _FLAT20_REL[a],
                              "ch. 5.2.2, fig. 5.4"))
    else:
        refs.append(ThesisRef("stereo", "studied (fig. 5.4), no number given",
                              source="ch. 5.2.2"))
    if a == 10.0:
        refs.append(ThesisRef("stereo", "mean-height error 0.0138 mm (angle not stated)",
                              "mean_height_error_mm", 0.0138, "ch. 5.2.2, fig. 5.5"))
    return tuple(refs)


def _case_table() -> list[dict[str, Any]]:
    """Suite-independent description of every case (windows at 2048 px / 256 px)."""
    cases: list[dict[str, Any]] = []
    for a in _ANGLES:
        cases.append(dict(name=f"flat20_{_tag(a)}", scene="flat_plexiglas_20mm", kind="flat",
                          title=f"Plexiglas flat 20 mm, n = 1.49, stereo at +-{a:g} deg",
                          angle=a, methods=("stereo",), stereo=((64, 64), (32, 32)),
                          thesis=_flat20(a)))
    for name, scene, h, ref in (("flat_glass_1p88", "flat_glass_1p88mm", 1.88, 0.2447),
                                ("flat_glass_10", "flat_glass_10mm", 10.0, 0.1623)):
        cases.append(dict(name=name, scene=scene, kind="flat",
                          title=f"glass flat {h:g} mm, n = 1.52, stereo at +-10 deg", angle=10.0,
                          methods=("stereo",), stereo=((64, 64), (32, 32)),
                          thesis=(ThesisRef("stereo", f"mean-height error {ref} mm",
                                            "mean_height_error_mm", ref,
                                            "ch. 5.2.2, fig. 5.5"),)))
    for orient, scene, fs_win in (("orx", "plexiglas_wave_orx", ((50, 36), (24, 16))),
                                  ("ory", "plexiglas_wave_ory", ((36, 50), (16, 24)))):
        for a in _ANGLES:
            both = a == 10.0
            refs: tuple[ThesisRef, ...] = _orx(a) if orient == "orx" else _ORY
            if both:
                refs = (_FSSS_WAVE, _FSSS_AMP, _FSSS_WL, *refs)
            cases.append(dict(
                name=f"wave_{orient}_{_tag(a)}", scene=scene, kind="wave",
                title=(f"Plexiglas cosine wave Or{orient[2].upper()}, mean 20 mm, A 0.5 mm, "
                       f"lambda 20 mm, +-{a:g} deg"),
                angle=a, methods=("fsss", "stereo") if both else ("stereo",),
                fsss=fs_win, stereo=((36, 36), (24, 24)), thesis=refs))
    cases.append(dict(
        name="lens_convex", own_footprint=True, scene="lens_spherical_convex", kind="lens",
        title="spherical convex lens f = 300 mm (R = 150 mm), +-15 deg", angle=15.0,
        methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)), stereo=((36, 36), (24, 24)),
        thesis=(ThesisRef("stereo", "max profile error 0.113 mm (X0), 0.1378 mm (Y0), edges "
                          "excluded, 15 deg", "max_abs_error_mm", 0.1378,
                          "ch. 5.2.2, fig. 5.11"),)))
    cases.append(dict(
        name="lens_concave", own_footprint=True, scene="lens_cylindrical_concave", kind="lens",
        title="cylindrical concave lens f = 300 mm (R = 150 mm), +-23.5 deg", angle=23.5,
        methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)), stereo=((36, 36), (24, 24)),
        thesis=(ThesisRef("stereo", "max profile error 0.1788 mm (Y0), 0.0888 mm (X0), edges "
                          "excluded, 23.5 deg (0.08-0.29 mm over 5-23.5 deg)",
                          "max_abs_error_mm", 0.1788, "ch. 5.2.2, figs. 5.9-5.10"),)))
    cases.append(dict(
        name="circular_appB", scene="circular_wave_appB", kind="circular",
        title="synthetic circular wave (app. B), mean 10 mm, A 0.5 mm, lambda 20 mm, +-10 deg",
        angle=10.0, methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)),
        stereo=((36, 36), (24, 24)),
        thesis=(ThesisRef("fsss", "sub-millimetre amplitude, wavelength and height "
                          "(synthetic images)", source="app. B.2.1, fig. B.2"),
                ThesisRef("stereo", "amplitude varies parabolically along the circumference "
                          "(synthetic images)", source="app. B.2.2, fig. B.5"))))
    cases.append(dict(
        name="tank_droplet", scene="tank_droplet_ripple", kind="tank",
        title="water tank, droplet ripple on 5.3 mm water (air 7.6, glass 5 mm), +-10 deg",
        angle=10.0, methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)),
        stereo=((36, 36), (24, 24)),
        thesis=_TANK_DROPLET))
    cases.append(dict(
        name="tank_two_source", scene="tank_two_source", kind="tank",
        title="water tank, two-source interference on 5.3 mm water, +-10 deg", angle=10.0,
        methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)), stereo=((36, 36), (24, 24)),
        thesis=(ThesisRef("fsss", "reference pattern of crests and troughs", source="fig. 5.16"),
                ThesisRef("stereo", "dy reproduces the pattern (shift <= 2 mm); dx and dz do "
                          "not", source="fig. 5.16"))))
    # physical mode: the path tracer (Fresnel split, sensor noise) on three thesis cases: the
    # flat (level), the OrY wave (both methods) and the tank (four interfaces, where Fresnel
    # losses and the weaker signal of water matter most). Geometry is the same as in
    # geometric mode, so these measure what light transport and noise add.
    cases.append(dict(
        name="flat20_a10_phys", scene="flat_plexiglas_20mm", kind="flat", physical=True,
        title="Plexiglas flat 20 mm, +-10 deg, physical mode (path tracer, sensor noise)",
        angle=10.0, methods=("stereo",), stereo=((64, 64), (32, 32)), thesis=_flat20(10.0)))
    cases.append(dict(
        name="wave_ory_a10_phys", scene="plexiglas_wave_ory", kind="wave", physical=True,
        title="Plexiglas cosine wave OrY, +-10 deg, physical mode (path tracer, sensor noise)",
        angle=10.0, methods=("fsss", "stereo"), fsss=((36, 50), (16, 24)),
        stereo=((36, 36), (24, 24)), thesis=(_FSSS_WAVE, _FSSS_AMP, _FSSS_WL, *_ORY)))
    cases.append(dict(
        name="tank_droplet_phys", scene="tank_droplet_ripple", kind="tank", physical=True,
        title="water tank, droplet ripple, +-10 deg, physical mode (path tracer, sensor noise)",
        angle=10.0, methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)),
        stereo=((36, 36), (24, 24)),
        thesis=_TANK_DROPLET))
    return cases


def get_suite(name: str, *, resolution_px: int | None = None) -> tuple[BenchCase, ...]:
    """The cases of a suite.

    Parameters
    ----------
    name : {"thesis", "quick"}
    resolution_px : int, optional
        Sensor size N x N px (same field of view); the PIV windows are scaled
        by ``N / base`` (base 2048 for ``thesis``, 256 for ``quick``), kept
        even and at least 12 px. Default: the suite's own size.

    Returns
    -------
    tuple of BenchCase

    Examples
    --------
    >>> cases = get_suite("quick")
    >>> cases[0].name, cases[0].spec.methods
    ('flat20_a05', ('stereo',))
    """
    if name not in SUITES:
        raise ValueError(f"suite {name!r}: allowed {', '.join(SUITES)}")
    if resolution_px is not None and not MIN_RESOLUTION <= resolution_px <= MAX_RESOLUTION:
        raise ValueError(f"--resolution {resolution_px}: allowed {MIN_RESOLUTION}.."
                         f"{MAX_RESOLUTION} px")
    quick = name == "quick"
    base = BASE_RESOLUTION[name]
    factor = 1.0 if resolution_px is None else resolution_px / base
    out: list[BenchCase] = []
    for c in _case_table():
        a = float(c["angle"])
        shrink = [o for o in QUICK_OVERRIDES
                  if not (c.get("own_footprint") and o.startswith("stack.footprint_mm="))]
        overrides = [*(shrink if quick else ()), _angles(a)]
        mode = "physical" if c.get("physical") else "geometric"
        if mode == "physical":
            overrides += ['render.mode="physical"', f"render.spp={PHYSICAL_SPP[name]}"]
        pick = 1 if quick else 0
        fsss = {"window_px": _scaled(c["fsss"][pick], factor)} if "fsss" in c else {}
        stereo = {"window_px": _scaled(c["stereo"][pick], factor)}
        scene = str(c["scene"])
        params = {"suite": name, "kind": c["kind"], "mode": mode, "angle_deg": a}
        spec = CaseSpec(name=str(c["name"]), scene=scene, overrides=tuple(overrides),
                        methods=tuple(c["methods"]), resolution_px=resolution_px, fsss=fsss,
                        stereo=stereo, params=params)
        out.append(BenchCase(spec=spec, kind=str(c["kind"]), title=str(c["title"]),
                             thesis=tuple(c["thesis"])))
    return tuple(out)


# --------------------------------------------------------------------------- running

@dataclass(frozen=True)
class SuiteResult:
    """Everything one suite run produced (what :mod:`fslab.benchmarks.report` writes).

    Parameters
    ----------
    suite : str
        ``thesis``, ``quick`` or a custom label.
    resolution_px : int or None
        ``--resolution`` (None: each suite's own size).
    cases : tuple of BenchCase
        The cases, in order.
    rows : tuple of dict
        One row per case, method and estimator (see
        :func:`fslab.benchmarks.cases.run_case`), with ``case_wall_s`` and
        ``peak_rss_mb`` added.
    case_stats : dict
        Per case: ``wall_s`` (end to end), ``peak_rss_mb`` and ``rss_start_mb``
        (sampled resident memory of the process running it), ``reused``, and
        ``render`` (images, seconds per image, camera rays per second, from the
        run's manifest).
    performance : dict
        ``piv_vs_openpiv``: fslab and OpenPIV on the same rendered pairs.
    machine : dict
        Host, CPU, memory, Python and package versions, git commit.
    started : str
        ISO time stamp (UTC).
    wall_s : float
        Whole run, seconds.
    out_dir : str
        Report folder (runs are in ``out_dir/runs``).
    command : str
        The command line that made it.
    """

    suite: str
    resolution_px: int | None
    cases: tuple[BenchCase, ...]
    rows: tuple[dict[str, Any], ...]
    case_stats: dict[str, dict[str, Any]]
    performance: dict[str, Any]
    machine: dict[str, Any]
    started: str
    wall_s: float
    out_dir: str
    command: str = ""

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The failed rows."""
        return [r for r in self.rows if r.get("status") != "ok"]


def _rss_mb() -> float | None:
    try:
        with open("/proc/self/statm") as f:
            pages = int(f.read().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return None


@contextlib.contextmanager
def _peak_rss(interval_s: float = 0.05) -> Iterator[dict[str, float | None]]:
    """Sample this process's resident memory while the block runs (MiB).

    Yields a dict that holds ``start_mb`` and, after the block, ``peak_mb``
    (the largest sample; on systems without ``/proc``, the process's
    lifetime peak from :func:`resource.getrusage`).
    """
    box: dict[str, float | None] = {"start_mb": _rss_mb(), "peak_mb": None}
    peak = [box["start_mb"] or 0.0]
    stop = threading.Event()

    def sample() -> None:
        while not stop.wait(interval_s):
            v = _rss_mb()
            if v is not None and v > peak[0]:
                peak[0] = v

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield box
    finally:
        stop.set()
        thread.join()
        end = _rss_mb()
        if box["start_mb"] is None or end is None:
            try:
                import resource

                box["peak_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            except (ImportError, OSError):
                box["peak_mb"] = None
        else:
            box["peak_mb"] = max(peak[0], end)


def _render_stats(run_dir: Path) -> dict[str, Any]:
    """Seconds per image and camera rays per second from a run's manifest."""
    try:
        m = json.loads((run_dir / "manifest.json").read_text())
    except (OSError, ValueError):
        return {}
    images = m.get("timings", {}).get("images", {})
    secs = [float(v["seconds"]) for v in images.values() if "seconds" in v]
    rays = [float(v.get("camera_rays", 0)) for v in images.values()]
    total = sum(secs)
    return {
        "mode": m.get("mode"), "variant": m.get("variant"), "images": len(secs),
        "seconds_total": total, "s_per_image": total / len(secs) if secs else None,
        "camera_rays": sum(rays), "rays_per_s": sum(rays) / total if total > 0 else None,
        "run_total_s": m.get("timings", {}).get("total_s"),
        "resolution_px": _first_width(m.get("cameras")),
    }


def _first_width(cameras: Any) -> int | None:
    if isinstance(cameras, dict):
        for cam in cameras.values():
            if isinstance(cam, dict) and "width_px" in cam:
                return int(cam["width_px"])
    return None


def _reusable(spec: CaseSpec, runs: Path) -> tuple[bool, str]:
    """Whether ``runs/<name>`` was rendered from exactly this scene, with the images needed."""
    manifest = runs / spec.name / "manifest.json"
    if not manifest.is_file():
        return False, "no finished run"
    try:
        from fslab.render.scene import load_scene

        scene = load_scene(spec.scene_path(), overrides=spec.overrides,
                           resolution_px=spec.resolution_px)
        want = json.loads(json.dumps(scene.to_dict(), default=str))
        m = json.loads(manifest.read_text())
    except (ValueError, OSError) as exc:
        return False, f"cannot compare: {exc}"
    if m.get("scene") != want:
        return False, "scene changed"
    need = {"fsss": {"flat_reference", "measurement"},
            "stereo": {"calib_z0", "calib_z1", "reference", "measurement"}}
    have = set(m.get("images", []))
    if any(not need[meth] <= have for meth in spec.methods):
        return False, "images missing"
    return True, "reused"


def _run_one(spec: CaseSpec, runs: str, reuse: bool) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run one case (in this process or a worker); never raises."""
    t0 = time.perf_counter()
    with _peak_rss() as mem, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            rows = run_case(spec, runs, reuse=reuse, progress=False, figures=True)
        except Exception as exc:
            rows = _failed_rows(spec, f"{type(exc).__name__}: {exc}".splitlines()[0])
    seen = list(dict.fromkeys(f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:"
                              f"{w.lineno})" for w in caught))
    stats = {"wall_s": time.perf_counter() - t0, "peak_rss_mb": mem["peak_mb"],
             "rss_start_mb": mem["start_mb"], "pid": os.getpid(), "warnings": seen[:20]}
    return rows, stats


def _failed_rows(spec: CaseSpec, reason: str) -> list[dict[str, Any]]:
    return [{"case": spec.name, "scene": spec.scene, "method": m, "estimator": "-",
             **spec.params, "status": "failed", "error": reason} for m in spec.methods]


def _package_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return int(line.split()[1]) / 2**20
    except (OSError, ValueError):
        pass
    return None


def _git(out: Path | None = None) -> dict[str, Any]:
    """Commit of the checkout and whether tracked files differ from it.

    The report folder ``out`` is left out of the comparison: a committed report
    being regenerated is the run's output, not a change to what made it.
    """
    root = Path(__file__).resolve().parent.parent  # the source checkout, when there is one
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return {"commit": None, "dirty": None}  # an installed package: its version says it
    spec = ["--", "."]
    if out is not None:
        try:
            spec.append(f":(exclude){out.resolve().relative_to(root)}")
        except ValueError:  # report outside the checkout
            pass
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *spec],
                               cwd=root, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": bool(dirty)}


def machine_info(report_dir: Path | None = None) -> dict[str, Any]:
    """Host, CPU, memory, OS, Python and package versions, git commit, load average.

    ``report_dir`` (the run's output) does not count as an uncommitted change.
    """
    try:
        cores_usable: int | None = len(os.sched_getaffinity(0))
    except AttributeError:
        cores_usable = os.cpu_count()
    try:
        load: list[float] | None = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        load = None
    packages = ("fslab", "mitsuba", "drjit", "numpy", "scipy", "matplotlib",
                "opencv-python-headless", "openpiv", "tqdm", "dask")
    return {
        "host": platform.node(), "os": platform.platform(), "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(), "cpus_usable": cores_usable,
        "memory_gib": _memory_gib(), "load_average_at_start": load,
        "python": sys.version.split()[0],
        "packages": {p: _package_version(p) for p in packages},
        "git": _git(report_dir),
    }


def _peer_piv(run_dir: Path, camera: str, ref: str, truth_key: str, window: int,
              repeat: int) -> dict[str, Any]:
    """fslab's PIV and OpenPIV's windef on one rendered pair, same windows (a central crop)."""
    import numpy as np

    from fslab.benchmarks.peer_piv import run_fslab, run_openpiv
    from fslab.reconstruct.correspondence import correspondence, displacement_at
    from fslab.reconstruct.piv import PIVSettings
    from fslab.rundir import load_run

    run = load_run(run_dir)
    a = run.image(camera, ref).astype(np.float64)
    b = run.image(camera, "measurement").astype(np.float64)
    truth = run.truth(camera)
    q = correspondence(truth[truth_key], truth["landing_mm"])
    n = a.shape[0]
    crop = min(1024, n - 2 * int(0.08 * n))
    c0 = (n - crop) // 2
    a, b = a[c0:c0 + crop, c0:c0 + crop], b[c0:c0 + crop, c0:c0 + crop]

    def exact(x: Any, y: Any) -> tuple[Any, Any]:
        d = displacement_at(q, np.asarray(x) + c0, np.asarray(y) + c0, convention="midpoint")
        return d[..., 0], d[..., 1]

    windows = [4 * window, 2 * window, window]
    same = PIVSettings(window_px=(window, window), overlap=0.5, n_passes=3,
                       initial_window_px=(windows[0], windows[0]), max_refine=0)
    out: dict[str, Any] = {"run": run_dir.name, "camera": camera, "pair": f"{ref} -> measurement",
                           "crop_px": crop, "windows_px": windows, "overlap": 0.5}
    out["fslab"] = run_fslab(a, b, same, exact, repeat=repeat)
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            out["openpiv"] = run_openpiv(a, b, windows, 0.5, exact, repeat=repeat)
    except ImportError as exc:
        out["openpiv"] = {"error": f"OpenPIV not available: {exc}"}
        return out
    f, o = out["fslab"], out["openpiv"]
    out["speed_ratio"] = f["vectors_per_s"] / o["vectors_per_s"]
    out["error_ratio"] = f["rms_px"] / o["rms_px"] if o["rms_px"] > 0 else None
    return out


def _performance(cases: Sequence[BenchCase], rows: Sequence[dict[str, Any]], base: int,
                 resolution_px: int | None, repeat: int = 2) -> dict[str, Any]:
    """PIV vectors per second, fslab vs OpenPIV, on a FS-SS pair and a stereo pair of the run."""
    ok = {(r["case"], r["method"]) for r in rows if r.get("status") == "ok"}
    run_dirs = {r["case"]: Path(r["run_dir"]) for r in rows if r.get("run_dir")}
    res = resolution_px or base
    window = 32 if res >= 1024 else 16
    picks: list[tuple[str, str, str, str]] = []  # case, camera, reference image, truth key
    for method, camera, ref, key in (("fsss", "vertical", "flat_reference", "landing_flatref_mm"),
                                     ("stereo", "left", "reference", "landing_flat_mm")):
        for c in cases:
            if c.kind == "wave" and c.spec.params.get("mode") == "geometric" and (
                    c.name, method) in ok:
                picks.append((c.name, camera, ref, key))
                break
    pairs: list[dict[str, Any]] = []
    for case, camera, ref, key in picks:
        try:
            pairs.append({"case": case, **_peer_piv(run_dirs[case], camera, ref, key, window,
                                                    repeat)})
        except Exception as exc:
            pairs.append({"case": case, "camera": camera,
                          "error": f"{type(exc).__name__}: {exc}".splitlines()[0]})
    return {"piv_vs_openpiv": pairs, "repeat": repeat}


def run_suite(
    cases: Sequence[BenchCase],
    out_dir: str | Path,
    *,
    suite: str = "custom",
    resolution_px: int | None = None,
    reuse: bool = False,
    jobs: int = 1,
    progress: bool = True,
    peer: bool = True,
    command: str = "",
) -> SuiteResult:
    """Render (or reuse) and reconstruct every case; a failing case does not stop the others.

    Parameters
    ----------
    cases : sequence of BenchCase
        From :func:`get_suite` (or hand-made).
    out_dir : str or Path
        Report folder; run directories go to ``out_dir/runs/<case>``.
    suite : str
        Label for the report (and the thresholds section used by ``--check``).
    resolution_px : int, optional
        The ``--resolution`` the cases were built with (for the report).
    reuse : bool
        Reuse a finished run directory when its manifest's scene is exactly
        this case's scene and has the images the methods need; otherwise
        render again.
    jobs : int
        Cases run at once. 1: in this process. More: separate processes
        (``spawn``), one case each, so a crash in one is reported as that
        case's failure.
    progress : bool
        A progress bar over the cases.
    peer : bool
        Also time fslab's PIV against OpenPIV on two rendered pairs.
    command : str
        The command line, for the report.

    Returns
    -------
    SuiteResult
    """
    if jobs < 1:
        raise ValueError(f"--jobs {jobs}: need at least 1")
    names = [c.name for c in cases]
    if len(set(names)) != len(names):
        raise ValueError(f"case names must be unique: {names}")
    from tqdm.auto import tqdm

    out = Path(out_dir)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    machine = machine_info(out)
    t0 = time.perf_counter()
    plan: dict[str, tuple[bool, str]] = {}
    for c in cases:
        plan[c.name] = _reusable(c.spec, runs) if reuse else (False, "not asked")
    results: dict[str, tuple[list[dict[str, Any]], dict[str, Any]]] = {}
    bar = tqdm(total=len(cases), desc=f"fslab bench {suite}", unit="case", disable=not progress)
    try:
        if jobs == 1:
            for c in cases:
                bar.set_postfix_str(c.name)
                results[c.name] = _run_one(c.spec, str(runs), plan[c.name][0])
                bar.update()
        else:
            import multiprocessing

            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futures: dict[Future[Any], BenchCase] = {
                    pool.submit(_run_one, c.spec, str(runs), plan[c.name][0]): c for c in cases}
                for fut in as_completed(futures):
                    c = futures[fut]
                    try:
                        results[c.name] = fut.result()
                    except Exception as exc:
                        reason = f"worker: {type(exc).__name__}: {exc}".splitlines()[0]
                        results[c.name] = (_failed_rows(c.spec, reason), {"wall_s": None})
                    bar.set_postfix_str(c.name)
                    bar.update()
    finally:
        bar.close()
    rows: list[dict[str, Any]] = []
    stats: dict[str, dict[str, Any]] = {}
    for c in cases:
        case_rows, st = results[c.name]
        run_dir = next((Path(r["run_dir"]) for r in case_rows if r.get("run_dir")), None)
        st = {**st, "reused": plan[c.name][0], "reuse_note": plan[c.name][1],
              "render": _render_stats(run_dir) if run_dir else {}}
        stats[c.name] = st
        for r in case_rows:
            rows.append({**r, "case_wall_s": st.get("wall_s"),
                         "peak_rss_mb": st.get("peak_rss_mb")})
    base = BASE_RESOLUTION.get(suite, 2048)
    perf = _performance(cases, rows, base, resolution_px) if peer else {}
    return SuiteResult(suite=suite, resolution_px=resolution_px, cases=tuple(cases),
                       rows=tuple(rows), case_stats=stats, performance=perf, machine=machine,
                       started=started, wall_s=time.perf_counter() - t0, out_dir=str(out),
                       command=command)


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))

