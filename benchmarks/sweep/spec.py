"""The sweep spec: :class:`SweepSpec` and its axes, read from TOML, expanded into cases.

The format is described in :mod:`fslab.benchmarks.sweep`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fslab import choices
from fslab.benchmarks.cases import METRIC_KEYS, CaseSpec, Method
from fslab.benchmarks.sweep.expressions import as_tuples, clean_float, render_template
from fslab.limits import check_size
from fslab.tomlfile import parse_toml_value, read_toml
from fslab.validate import file_name

__all__ = ["METHOD_SECTIONS", "SCENE_SECTIONS", "STUDIES", "Axis", "Sampling", "SweepSpec",
           "expand_cases", "load_spec", "spec_from_dict"]

Sampling = Literal["grid", "random", "one_at_a_time"]

#: Study figures that :mod:`fslab.benchmarks.report.studies` knows how to draw.
STUDIES = choices.STUDIES
SCENE_SECTIONS = ("interface", "stack", "pattern", "calibration", "cameras", "render", "sensor",
                  "imperfections")
METHOD_SECTIONS = ("fsss", "stereo")
_SWEEP_KEYS = {"name", "description", "scene", "methods", "overrides", "resolution_px",
               "sampling", "n_cases", "seed", "figures", "study", "constants", "fsss", "stereo"}
_AXIS_KEYS = {"name", "field", "values", "linspace", "geomspace", "range", "log", "set",
              "baseline"}
#: Longest sweep name: a case's name, ``<sweep>-<10-digit hash>``, is a plain name of at
#: most 100 characters (:func:`fslab.validate.file_name`).
_MAX_SWEEP_NAME = 89
#: Row columns that axis and constant names must not shadow.
_RESERVED = {"case", "scene", "method", "estimator", "status", "error", "render_s", "recon_s",
             "piv_rms_px", "run_dir", "traceback", "sweep", "index", "case_wall_s", "worker",
             "failure", "amplitude_ratio", "amplitude_ratio_im", "v", "pi", *METRIC_KEYS}


# --------------------------------------------------------------------------- spec


@dataclass(frozen=True)
class Axis:
    """One sweep axis.

    Parameters
    ----------
    name : str
        Column name and the name used in templates (a Python identifier).
    set : tuple of str
        ``SECTION.FIELD=TEMPLATE`` assignments made for each value.
    values : tuple
        Grid values; with random sampling, the choices (uniform).
    low, high : float, optional
        Random sampling only: the value is drawn uniformly from [low, high]
        (``log``: log-uniformly, low > 0).
    log : bool
        Log-uniform random draw.
    column : bool
        Copy the value into the rows as column ``name`` (False for the
        ``field = ...`` shorthand, whose field column carries the value).
    baseline : object, optional
        One-at-a-time sampling: the value this axis keeps while another varies.
    """

    name: str
    set: tuple[str, ...]
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    column: bool = True
    baseline: Any = None

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name in _RESERVED:
            raise ValueError(f"axis.name={self.name!r}: need a Python identifier other than "
                             f"{', '.join(sorted(_RESERVED))}")
        if not self.set:
            raise ValueError(f"axis {self.name}: set=[]: need at least one FIELD=TEMPLATE")
        for item in self.set:
            _check_assignment(f"axis {self.name}", item)
        has_range = self.low is not None or self.high is not None
        if bool(self.values) == has_range:
            raise ValueError(f"axis {self.name}: give exactly one of values/linspace/geomspace "
                             f"or range=[low, high]")
        if has_range:
            lo, hi = self.low, self.high
            if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)
                                                and lo < hi):
                raise ValueError(f"axis {self.name}: range=[{lo}, {hi}]: need finite low < high")
            if self.log and lo <= 0:
                raise ValueError(f"axis {self.name}: range=[{lo}, {hi}] with log=true: need "
                                 "low > 0")

    def draw(self, rng: np.random.Generator) -> Any:
        """One random value (a choice of ``values``, or from the range)."""
        if self.values:
            return self.values[int(rng.integers(len(self.values)))]
        assert self.low is not None and self.high is not None
        if self.log:
            return clean_float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return clean_float(rng.uniform(self.low, self.high))


def _check_assignment(where: str, item: str) -> tuple[str, str, str]:
    key, sep, value = item.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) != 2 or not all(parts) or not value.strip():
        raise ValueError(f"{where}: {item!r}: expected SECTION.FIELD=VALUE, e.g. "
                         "interface.amplitude_mm={v}")
    section, name = parts
    if section not in SCENE_SECTIONS + METHOD_SECTIONS:
        raise ValueError(f"{where}: {item!r}: unknown section {section!r}; allowed: "
                         f"{', '.join(SCENE_SECTIONS + METHOD_SECTIONS)}")
    return section, name, value.strip()


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: base case, axes and sampling (see :mod:`fslab.benchmarks.sweep`).

    Parameters
    ----------
    name : str
        Sweep name (case names are ``<name>-<hash>``).
    scene : str
        Scene file (``scenes/<scene>.toml`` or a path).
    axes : tuple of Axis
    methods : tuple of {"fsss", "stereo"}
    overrides : tuple of str
        Base ``SECTION.FIELD=TEMPLATE`` overrides (scene or method sections).
    resolution_px : int, optional
        Sensor size (same field of view) applied before the overrides.
    fsss, stereo : tuple of (str, value)
        Base method settings (keyword arguments).
    constants : tuple of (str, value)
        Names for the templates, also copied into every row.
    sampling : {"grid", "random", "one_at_a_time"}
        Every combination of the axes' values; ``n_cases`` random draws; or
        the baseline (every axis at its ``baseline``) and then each axis's
        values in turn with the others at their baselines (a sensitivity study).
    n_cases : int, optional
        Random sampling: number of cases.
    seed : int
        Random sampling seed.
    figures : bool
        Per-case reconstruction figures (PNG; slow).
    study : str, optional
        Study figure drawn at the end (:data:`STUDIES`).
    description : str
    source : str
        Where the spec came from (for messages).
    """

    name: str
    scene: str
    axes: tuple[Axis, ...]
    methods: tuple[Method, ...] = ("fsss", "stereo")
    overrides: tuple[str, ...] = ()
    resolution_px: int | None = None
    fsss: tuple[tuple[str, Any], ...] = ()
    stereo: tuple[tuple[str, Any], ...] = ()
    constants: tuple[tuple[str, Any], ...] = ()
    sampling: Sampling = "grid"
    n_cases: int | None = None
    seed: int = 0
    figures: bool = False
    study: str | None = None
    description: str = ""
    source: str = "<spec>"

    def __post_init__(self) -> None:
        file_name("sweep.name", self.name)  # names the sweep's folder and its cases' runs
        if len(self.name) > _MAX_SWEEP_NAME:  # case names add "-" and a 10-digit hash
            raise ValueError(f"sweep.name={self.name!r} is out of range: must be at most "
                             f"{_MAX_SWEEP_NAME} characters (its cases' names add 11)")
        if not self.methods or any(m not in ("fsss", "stereo") for m in self.methods):
            raise ValueError(f"sweep.methods={list(self.methods)!r}: allowed 'fsss', 'stereo'")
        if self.sampling not in ("grid", "random", "one_at_a_time"):
            raise ValueError(f"sweep.sampling={self.sampling!r}: allowed 'grid', 'random', "
                             "'one_at_a_time'")
        if self.sampling == "random":
            if not (isinstance(self.n_cases, int) and self.n_cases >= 1):
                raise ValueError(f"sweep.n_cases={self.n_cases!r}: random sampling needs an "
                                 "integer >= 1")
        elif self.n_cases is not None:
            raise ValueError(f"sweep.n_cases={self.n_cases!r}: only with sampling='random'")
        if self.sampling in ("grid", "one_at_a_time"):
            bad = [a.name for a in self.axes if not a.values]
            if bad:
                raise ValueError(f"axis {bad[0]}: range=[low, high] needs sampling='random' "
                                 "(use values, linspace or geomspace for a grid)")
        if self.sampling == "one_at_a_time":
            bad = [a.name for a in self.axes if a.baseline is None]
            if bad:
                raise ValueError(f"axis {bad[0]}: sampling='one_at_a_time' needs baseline = "
                                 "the value it keeps while the other axes vary")
        if self.resolution_px is not None and not (isinstance(self.resolution_px, int)
                                                   and 8 <= self.resolution_px <= 16384):
            raise ValueError(f"sweep.resolution_px={self.resolution_px!r}: allowed 8..16384")
        if self.study is not None and self.study not in STUDIES:
            raise ValueError(f"sweep.study={self.study!r}: allowed {', '.join(STUDIES)}")
        if not isinstance(self.seed, int):
            raise ValueError(f"sweep.seed={self.seed!r}: need an integer")
        names = [a.name for a in self.axes] + [k for k, _ in self.constants]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"axis/constant name {dup[0]!r} is used twice")
        for key, _ in self.constants:
            if not key.isidentifier() or key in _RESERVED:
                raise ValueError(f"sweep.constants.{key}: need a Python identifier other than "
                                 "the reserved column names")
        for item in self.overrides:
            _check_assignment("sweep.overrides", item)
        # Sized from the axes' lengths before a single case is built.
        check_size(f"sweep {self.name} ({self.sampling} over "
                   f"{', '.join(a.name for a in self.axes) or 'no axis'})",
                   self.n_planned, "FSLAB_MAX_CASES")

    @property
    def n_planned(self) -> int:
        """Number of cases the sampling produces (before de-duplication)."""
        if self.sampling == "random":
            assert self.n_cases is not None
            return self.n_cases
        if self.sampling == "one_at_a_time":
            return 1 + sum(sum(v != a.baseline for v in a.values) for a in self.axes)
        return math.prod(len(a.values) for a in self.axes) if self.axes else 1


def _pairs(where: str, value: Any) -> tuple[tuple[str, Any], ...]:
    if value is None:
        return ()
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}={value!r}: need a table")
    return tuple((str(k), as_tuples(v)) for k, v in value.items())


def _axis_from_dict(i: int, raw: Any) -> Axis:
    where = f"axis[{i}]"
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: need a table [[axis]]")
    unknown = sorted(set(raw) - _AXIS_KEYS)
    if unknown:
        raise ValueError(f"{where}.{unknown[0]}: unknown key; allowed: "
                         f"{', '.join(sorted(_AXIS_KEYS))}")
    fld = raw.get("field")
    name = raw.get("name")
    column = name is not None
    if name is None and fld is not None:
        name = str(fld).replace(".", "_")
    if not isinstance(name, str):
        raise ValueError(f"{where}: need name = '...' (or field = 'SECTION.FIELD')")
    where = f"axis {name}"
    sets = raw.get("set")
    if sets is None:
        if fld is None:
            raise ValueError(f"{where}: need set = ['SECTION.FIELD={{v}}'] or field = "
                             "'SECTION.FIELD'")
        sets = [f"{fld}={{v}}"]
    elif fld is not None:
        sets = [f"{fld}={{v}}", *list(sets)]
    if isinstance(sets, str):
        sets = [sets]
    if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
        raise ValueError(f"{where}: set={sets!r}: need a list of strings")
    given = [k for k in ("values", "linspace", "geomspace", "range") if k in raw]
    if len(given) != 1:
        raise ValueError(f"{where}: give exactly one of values, linspace, geomspace, range "
                         f"(got {', '.join(given) or 'none'})")
    kind = given[0]
    spec = raw[kind]
    values: tuple[Any, ...] = ()
    low = high = None
    if kind == "values":
        if not isinstance(spec, list) or not spec:
            raise ValueError(f"{where}: values={spec!r}: need a non-empty list")
        values = tuple(as_tuples(clean_float(v)) for v in spec)
    elif kind in ("linspace", "geomspace"):
        ok = (isinstance(spec, list) and len(spec) == 3 and isinstance(spec[2], int)
              and spec[2] >= 1 and all(isinstance(v, int | float) for v in spec[:2]))
        if not ok or (kind == "geomspace" and min(spec[:2]) <= 0):
            pos = " > 0" if kind == "geomspace" else ""
            raise ValueError(f"{where}: {kind}={spec!r}: need [start{pos}, stop{pos}, num >= 1]")
        check_size(f"{where}: {kind}={spec!r}", spec[2], "FSLAB_MAX_CASES", what="values")
        fn = np.linspace if kind == "linspace" else np.geomspace
        values = tuple(clean_float(v) for v in fn(spec[0], spec[1], spec[2]))
    else:
        if not (isinstance(spec, list) and len(spec) == 2
                and all(isinstance(v, int | float) for v in spec)):
            raise ValueError(f"{where}: range={spec!r}: need [low, high]")
        low, high = float(spec[0]), float(spec[1])
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise ValueError(f"{where}: log={log!r}: need true or false")
    baseline = raw.get("baseline")
    return Axis(name=name, set=tuple(sets), values=values, low=low, high=high, log=log,
                column=column, baseline=None if baseline is None else as_tuples(
                    clean_float(baseline)))


def spec_from_dict(data: Mapping[str, Any], *, source: str = "<spec>") -> SweepSpec:
    """Build a :class:`SweepSpec` from the parsed TOML mapping (see :func:`load_spec`)."""
    try:
        return _spec_from_dict(data, source)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def _spec_from_dict(data: Mapping[str, Any], source: str) -> SweepSpec:
    unknown = sorted(set(data) - {"sweep", "axis"})
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown top-level key; allowed: [sweep], [[axis]]")
    sw = data.get("sweep")
    if not isinstance(sw, Mapping):
        raise ValueError("missing table [sweep] (name, scene, methods, ...)")
    bad = sorted(set(sw) - _SWEEP_KEYS)
    if bad:
        raise ValueError(f"sweep.{bad[0]}: unknown key; allowed: {', '.join(sorted(_SWEEP_KEYS))}")
    for key in ("name", "scene"):
        if not isinstance(sw.get(key), str):
            raise ValueError(f"sweep.{key}={sw.get(key)!r}: need a string")
    methods = sw.get("methods", ["fsss", "stereo"])
    if isinstance(methods, str):
        methods = [methods]
    overrides = sw.get("overrides", [])
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise ValueError(f"sweep.overrides={overrides!r}: need a list of 'SECTION.FIELD=VALUE'")
    axes_raw = data.get("axis", [])
    if not isinstance(axes_raw, list):
        raise ValueError("axis: need an array of tables [[axis]]")
    figures = sw.get("figures", False)
    if not isinstance(figures, bool):
        raise ValueError(f"sweep.figures={figures!r}: need true or false")
    return SweepSpec(
        name=sw["name"],
        scene=sw["scene"],
        description=str(sw.get("description", "")),
        methods=tuple(methods),
        overrides=tuple(overrides),
        resolution_px=sw.get("resolution_px"),
        fsss=_pairs("sweep.fsss", sw.get("fsss")),
        stereo=_pairs("sweep.stereo", sw.get("stereo")),
        constants=tuple((k, clean_float(v)) for k, v in _pairs("sweep.constants",
                                                                sw.get("constants"))),
        axes=tuple(_axis_from_dict(i, a) for i, a in enumerate(axes_raw)),
        sampling=sw.get("sampling", "grid"),
        n_cases=sw.get("n_cases"),
        seed=sw.get("seed", 0),
        figures=figures,
        study=sw.get("study"),
        source=source,
    )


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a sweep spec file (TOML).

    Raises
    ------
    ValueError
        One line naming the file, the field, the value and what is allowed.
    """
    return spec_from_dict(read_toml(path, "sweep spec"), source=str(Path(path)))

# --------------------------------------------------------------------------- cases


def _points(spec: SweepSpec) -> Iterator[dict[str, Any]]:
    if spec.sampling == "grid":
        for combo in itertools.product(*(a.values for a in spec.axes)):
            yield dict(zip((a.name for a in spec.axes), combo, strict=True))
    elif spec.sampling == "one_at_a_time":
        base = {a.name: a.baseline for a in spec.axes}
        yield dict(base)
        for axis in spec.axes:
            for value in axis.values:
                if value != axis.baseline:
                    yield {**base, axis.name: value}
    else:
        rng = np.random.default_rng(spec.seed)
        assert spec.n_cases is not None
        for _ in range(spec.n_cases):
            yield {a.name: a.draw(rng) for a in spec.axes}


def _case_hash(payload: Mapping[str, Any]) -> str:
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def _method_fields(method: str) -> tuple[str, ...]:
    if method == "fsss":
        from fslab.reconstruct.fsss_run import FSSSRunSettings

        return tuple(f.name for f in dataclasses.fields(FSSSRunSettings))
    from fslab.reconstruct.stereo_run import StereoRunSettings

    return tuple(f.name for f in dataclasses.fields(StereoRunSettings))


def _validate_case(case: CaseSpec, label: str) -> None:
    from fslab.reconstruct.fsss_run import FSSSRunSettings
    from fslab.reconstruct.stereo_run import StereoRunSettings
    from fslab.render.scene import load_scene

    try:
        load_scene(case.scene_path(), overrides=case.overrides, resolution_px=case.resolution_px)
        for method, kwargs in (("fsss", case.fsss), ("stereo", case.stereo)):
            allowed = _method_fields(method)
            bad = [k for k in kwargs if k not in allowed]
            if bad:
                raise ValueError(f"{method}.{bad[0]}: unknown parameter; allowed: "
                                 f"{', '.join(allowed)}")
        FSSSRunSettings(**case.fsss)
        StereoRunSettings(**case.stereo)
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None


def expand_cases(spec: SweepSpec, *, validate: bool = True) -> list[CaseSpec]:
    """The sweep's cases, in order, identical cases merged.

    Parameters
    ----------
    spec : SweepSpec
    validate : bool
        Build every case's scene and method settings (cheap, no rendering) so
        that a bad value fails here, not in a worker.

    Returns
    -------
    list of CaseSpec
        ``params`` holds ``sweep``, ``index``, the constants, the axis values
        and the value of every field an axis sets (column ``SECTION.FIELD``).

    Raises
    ------
    ValueError
        One line naming the spec, the case (index and axis values) and the field.
    """
    consts = dict(spec.constants)
    probe = CaseSpec(name="probe", scene=spec.scene)
    try:
        scene_path = probe.scene_path()
    except ValueError as exc:
        raise ValueError(f"{spec.source}: sweep.scene={spec.scene!r}: {exc}") from None
    scene_text = scene_path.read_text()
    cases: list[CaseSpec] = []
    seen: set[str] = set()
    for index, point in enumerate(_points(spec)):
        label = f"{spec.source}: case {index} ({', '.join(f'{k}={v!r}' for k, v in point.items())})"
        names = {**consts, **point}
        scene_over: list[str] = []
        methods: dict[str, dict[str, Any]] = {"fsss": dict(spec.fsss), "stereo": dict(spec.stereo)}
        columns: dict[str, Any] = {}
        assignments = [(item, names) for item in spec.overrides]
        for axis in spec.axes:
            assignments += [(item, {**names, "v": point[axis.name]}) for item in axis.set]
        for item, env in assignments:
            try:
                text = render_template(item, env)
            except (ValueError, ArithmeticError, TypeError) as exc:
                raise ValueError(f"{label}: {item!r}: {exc}") from None
            section, fname, value = _check_assignment(label, text)
            if section in METHOD_SECTIONS:
                methods[section][fname] = as_tuples(parse_toml_value(value))
            else:
                scene_over.append(f"{section}.{fname}={value}")
            if item not in spec.overrides:
                columns[f"{section}.{fname}"] = clean_float(parse_toml_value(value))
        payload = {"scene": spec.scene, "scene_text": scene_text, "overrides": scene_over,
                   "methods": list(spec.methods), "resolution_px": spec.resolution_px,
                   "fsss": methods["fsss"] if "fsss" in spec.methods else {},
                   "stereo": methods["stereo"] if "stereo" in spec.methods else {}}
        name = f"{spec.name}-{_case_hash(payload)}"
        if name in seen:
            continue
        seen.add(name)
        shown = {a.name: point[a.name] for a in spec.axes if a.column}
        params = {"sweep": spec.name, "index": index, **consts, **shown, **columns}
        case = CaseSpec(name=name, scene=spec.scene, overrides=tuple(scene_over),
                        methods=spec.methods, resolution_px=spec.resolution_px,
                        fsss=methods["fsss"], stereo=methods["stereo"],
                        params={k: _json_safe(v) for k, v in params.items()})
        if validate:
            _validate_case(case, label)
        cases.append(case)
    return cases


def _json_safe(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value
