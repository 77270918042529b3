"""The case catalogue: every case of the thesis, in the ``thesis`` and ``quick`` suites.

:func:`get_suite` builds a suite's :class:`BenchCase` list (scene, overrides,
methods, PIV windows scaled to the sensor size, what the thesis measured).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any

from fslab.benchmarks.cases import METRIC_KEYS, CaseSpec
from fslab.choices import ENGINES
from fslab.choices import SUITES as SUITES  # re-exported: the suites and their names
from fslab.choices import SuiteName as SuiteName
from fslab.pivsettings import THESIS_WINDOW_PX
from fslab.rundir import BenchRow

__all__ = ["BASE_RESOLUTION", "PHYSICAL_SPP", "QUICK_OVERRIDES", "BenchCase", "ThesisRef",
           "case_on_engine", "get_suite", "method_key"]

#: Sensor size (px) the windows of each suite are chosen for.
BASE_RESOLUTION: dict[str, int] = {"thesis": 2048, "quick": 256}

#: The quick suite's shrink of a thesis scene: 256 px at 0.2 mm/px (a 28.57 um pixel pitch
#: with the thesis camera's distance and lens, so that 256 px span 51.2 mm), dots 4 px as
#: in the thesis.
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


def method_key(row: BenchRow) -> str:
    """``fsss``, ``stereo/dz``, ``stereo/slope`` (or ``stereo`` for a failed stereo run)."""
    return row.method_key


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
    along, across = THESIS_WINDOW_PX["fsss"]  # (height, width) of a wave along y (OrY)
    stereo_win = THESIS_WINDOW_PX["stereo"]
    for orient, scene, fs_win in (("orx", "plexiglas_wave_orx", ((across, along), (24, 16))),
                                  ("ory", "plexiglas_wave_ory", ((along, across), (16, 24)))):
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
                fsss=fs_win, stereo=(stereo_win, (24, 24)), thesis=refs))
    cases.append(dict(
        name="wave_oblique_a10", scene="plexiglas_wave_oblique", kind="wave",
        title="Plexiglas cosine wave at 45 deg (crests at 45 deg to the camera plane), mean "
              "20 mm, A 0.5 mm, lambda 20 mm, +-10 deg",
        angle=10.0, methods=("stereo",), stereo=(stereo_win, (24, 24)),
        thesis=(ThesisRef("stereo", "not studied (between OrX and OrY)", source="ch. 5.4"),)))
    cases.append(dict(
        name="lens_convex", own_footprint=True, scene="lens_spherical_convex", kind="lens",
        title="spherical convex lens f = 300 mm (R = 150 mm), +-15 deg", angle=15.0,
        methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)), stereo=(stereo_win, (24, 24)),
        thesis=(ThesisRef("stereo", "max profile error 0.113 mm (X0), 0.1378 mm (Y0), edges "
                          "excluded, 15 deg", "max_abs_error_mm", 0.1378,
                          "ch. 5.2.2, fig. 5.11"),)))
    cases.append(dict(
        name="lens_concave", own_footprint=True, scene="lens_cylindrical_concave", kind="lens",
        title="cylindrical concave lens f = 300 mm (R = 150 mm), +-23.5 deg", angle=23.5,
        methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)), stereo=(stereo_win, (24, 24)),
        thesis=(ThesisRef("stereo", "max profile error 0.1788 mm (Y0), 0.0888 mm (X0), edges "
                          "excluded, 23.5 deg (0.08-0.29 mm over 5-23.5 deg)",
                          "max_abs_error_mm", 0.1788, "ch. 5.2.2, figs. 5.9-5.10"),)))
    cases.append(dict(
        name="circular_appB", scene="circular_wave_appB", kind="circular",
        title="synthetic circular wave (app. B), mean 10 mm, A 0.5 mm, lambda 20 mm, +-10 deg",
        angle=10.0, methods=("fsss", "stereo"), fsss=((36, 36), (16, 16)),
        stereo=(stereo_win, (24, 24)),
        thesis=(ThesisRef("fsss", "sub-millimetre amplitude, wavelength and height "
                          "(synthetic images)", source="app. B.2.1, fig. B.2"),
                ThesisRef("stereo", "amplitude varies parabolically along the circumference "
                          "(synthetic images)", source="app. B.2.2, fig. B.5"))))
    cases.append(dict(
        name="tank_droplet", scene="tank_droplet_ripple", kind="tank",
        title="water tank, droplet ripple on 5.3 mm water (air 7.6, glass 5 mm), +-10 deg",
        angle=10.0, methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)),
        stereo=(stereo_win, (24, 24)),
        thesis=_TANK_DROPLET))
    cases.append(dict(
        name="tank_two_source", scene="tank_two_source", kind="tank",
        title="water tank, two-source interference on 5.3 mm water, +-10 deg", angle=10.0,
        methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)), stereo=(stereo_win, (24, 24)),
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
        stereo=(stereo_win, (24, 24)), thesis=(_FSSS_WAVE, _FSSS_AMP, _FSSS_WL, *_ORY)))
    cases.append(dict(
        name="tank_droplet_phys", scene="tank_droplet_ripple", kind="tank", physical=True,
        title="water tank, droplet ripple, +-10 deg, physical mode (path tracer, sensor noise)",
        angle=10.0, methods=("fsss", "stereo"), fsss=((28, 28), (16, 16)),
        stereo=(stereo_win, (24, 24)),
        thesis=_TANK_DROPLET))
    return cases


def get_suite(name: str, *, resolution_px: int | None = None,
              engine: str = "piv") -> tuple[BenchCase, ...]:
    """The cases of a suite.

    Parameters
    ----------
    name : {"thesis", "quick"}
    resolution_px : int, optional
        Sensor size N x N px (same field of view); the PIV windows are scaled
        by ``N / base`` (base 2048 for ``thesis``, 256 for ``quick``), kept
        even and at least 12 px. Default: the suite's own size.
    engine : {"piv", "fcd", "flow"}
        The displacement engine of every method. ``fcd`` runs each case's
        checkerboard twin (:mod:`fslab.benchmarks.suite.twins`: the same setup
        over a checkerboard whose period the case's largest displacement stays
        within); ``piv`` and ``flow`` run on the random dots.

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
        stereo = {"window_px": _scaled(c["stereo"][pick], factor), "estimator": "all"}
        scene = str(c["scene"])
        params = {"suite": name, "kind": c["kind"], "mode": mode, "angle_deg": a,
                  "engine": "piv"}
        spec = CaseSpec(name=str(c["name"]), scene=scene, overrides=tuple(overrides),
                        methods=tuple(c["methods"]), resolution_px=resolution_px, fsss=fsss,
                        stereo=stereo, params=params)
        case = BenchCase(spec=spec, kind=str(c["kind"]), title=str(c["title"]),
                         thesis=tuple(c["thesis"]))
        out.append(case if engine == "piv" else case_on_engine(case, engine))
    return tuple(out)


def case_on_engine(case: BenchCase, engine: str) -> BenchCase:
    """A case run on another displacement engine; for FCD, on its checkerboard twin.

    Parameters
    ----------
    case : BenchCase
        A case on the random dots (its methods decide the twin's period).
    engine : {"piv", "fcd", "flow"}

    Returns
    -------
    BenchCase
        Every method on ``engine``; for ``fcd`` the dots replaced by the
        checkerboard of :func:`fslab.benchmarks.suite.twins.checkerboard_period_mm`
        (its period and the largest shift in the params and the title).
    """
    if engine not in ENGINES:
        raise ValueError(f"--engine {engine!r}: allowed {', '.join(ENGINES)}")
    spec = case.spec
    fsss = {**spec.fsss, "engine": engine} if "fsss" in spec.methods else spec.fsss
    stereo = {**spec.stereo, "engine": engine} if "stereo" in spec.methods else spec.stereo
    params = {**spec.params, "engine": engine}
    if engine != "fcd":
        title = case.title if engine == "piv" else f"{case.title}, {engine}"
        return dataclasses.replace(case, title=title, spec=dataclasses.replace(
            spec, fsss=fsss, stereo=stereo, params=params))
    from fslab.benchmarks.suite.twins import checkerboard_period_mm
    from fslab.render.scene import load_scene

    dots = [o for o in spec.overrides if not o.startswith("pattern.dot_diameter_mm=")]
    scene = load_scene(spec.scene_path(), overrides=dots, resolution_px=spec.resolution_px)
    twin = checkerboard_period_mm(scene, spec.methods)
    params = {**params, "pattern_period_mm": twin.period_mm,
              "largest_shift_mm": round(twin.largest_shift_mm, 4)}
    spec = dataclasses.replace(spec, overrides=(*dots, *twin.overrides), fsss=fsss,
                               stereo=stereo, params=params)
    return dataclasses.replace(case, spec=spec, title=(
        f"{case.title}, FCD over a {twin.period_mm:g} mm checkerboard (largest shift "
        f"{twin.largest_shift_mm:.2f} mm)"))


def _jsonable(v: Any) -> Any:
    return json.loads(json.dumps(v, default=lambda o: list(o) if isinstance(o, tuple) else str(o)))
