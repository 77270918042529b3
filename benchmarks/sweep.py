r"""Parameter sweeps on Dask: a base scene, axes over any scene field or method parameter.

A sweep spec (TOML, see ``benchmarks/sweeps/``) names a base scene with
overrides, the methods to run and their settings, and *axes*; the cases are
the grid of the axes (``sampling = "grid"``) or a seeded random sample of
``n_cases`` points (``sampling = "random"``)::

    [sweep]
    name = "orx_reversal"
    scene = "plexiglas_wave_orx"          # scenes/<scene>.toml, or a path
    methods = ["stereo"]                  # "fsss" and/or "stereo"
    overrides = ["interface.wavelength_mm={wavelength_mm}", "render.spp=4"]
    sampling = "grid"                     # or "random" with n_cases = N, seed = S
    figures = false                       # per-case PNGs (slow); default false
    study = "reversal_map"                # optional: figure made at the end
    [sweep.constants]                     # names usable in templates, copied as columns
    wavelength_mm = 6.0
    [sweep.stereo]                        # StereoRunSettings keyword arguments
    window_px = [16, 16]
    [[axis]]
    name = "alpha_deg"
    values = [5, 10, 15]
    set = ["cameras.stereo_angles_deg=[-{alpha_deg}, {alpha_deg}]"]
    [[axis]]
    name = "hp_over_lambda"
    linspace = [0.05, 0.75, 20]           # or values, geomspace; random: range = [lo, hi]
    set = ["interface.mean_height_mm={hp_over_lambda * wavelength_mm}"]
    [[axis]]
    field = "stereo.window_px"            # shorthand: name = field, set = ["<field>={v}"]
    values = [[16, 16], [24, 24]]

``set`` entries are ``SECTION.FIELD=VALUE`` templates: each ``{expr}`` is an
arithmetic expression (``+ - * / ** //  %``, ``sqrt sin cos tan radians
degrees abs min max round``, ``pi``) of the constants, the case's axis values
and ``v`` (this axis's value), inserted as a TOML literal (strings quoted).
Sections ``fsss`` and ``stereo`` set method parameters
(:class:`fslab.reconstruct.fsss_run.FSSSRunSettings`,
:class:`fslab.reconstruct.stereo_run.StereoRunSettings`); every other section is a
scene override, validated like ``fslab render --set``.  Every case is
validated when the spec is loaded: a bad value is a one-line
:class:`ValueError` naming the case, field and value.

Execution: one Dask task per case (:func:`fslab.benchmarks.cases.run_case`), on a
:class:`dask.distributed.LocalCluster` (``workers`` processes, one thread
each; Dr.Jit's thread pool is limited to the same count) or an existing
scheduler (``scheduler="tcp://host:8786"``; run directories are written by
the workers, so ``runs_dir`` must be a path they share).  A case that fails
(its rows have ``status="failed"``) or whose worker dies (``KilledWorker``
after ``allowed_failures`` restarts) is recorded with a one-line ``error``
and the sweep goes on.

Output directory ``OUT``::

    OUT/spec.toml           the spec as run (copied at the start)
    OUT/cases/<case>.json   one file per finished case (written atomically by
                            the client: temp file + os.replace): spec, params,
                            rows, wall time, worker, status ok|partial|failed
    OUT/results.csv         tidy table: one row per case and method/estimator,
                            parameters and metrics as columns (+ results.parquet
                            when pyarrow is installed)
    OUT/sweep.json          summary: counts, wall time, time per case
    OUT/runs/<case>/        run directories (default ``runs_dir``)

Resume: running the same spec with the same ``OUT`` again skips every case
whose ``cases/<case>.json`` exists (``retry_failed=True``: except failed ones).
Case names are ``<sweep>-<hash>`` of everything that defines the case (scene
file text, overrides, methods, settings), so an edited case is recomputed and
an unchanged one is not.

Besides the metrics of :data:`fslab.benchmarks.cases.METRIC_KEYS`, rows of a cosine
interface get ``amplitude_ratio`` / ``amplitude_ratio_im``: the complex gain
of the reconstructed fundamental against the truth's, fitted on the method's
grid at the known wave vector (any orientation; Re = signed amplitude ratio,
< 0 = reversal), the quantity :func:`fslab.reconstruct.models2d.transfer_dz` and
:func:`fslab.reconstruct.models2d.amplitude_ratio_exact` predict.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import operator
import os
import re
import shutil
import signal
import socket
import tempfile
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Literal

import numpy as np

from fslab.benchmarks.cases import METRIC_KEYS, CaseSpec, Method, run_case
from fslab.rundir import json_default
from fslab.tomlfile import parse_toml_value, read_toml

__all__ = [
    "STUDIES",
    "Axis",
    "CaseFn",
    "SweepSpec",
    "SweepSummary",
    "expand_cases",
    "load_spec",
    "read_table",
    "run_sweep",
    "spec_from_dict",
    "wave_gain",
    "write_table",
]

Sampling = Literal["grid", "random"]
CaseFn = Callable[..., list[dict[str, Any]]]
"""``fn(spec, runs_dir, *, reuse, progress, figures) -> rows``, like :func:`run_case`."""

#: Study figures that :mod:`fslab.benchmarks.studies` knows how to draw.
STUDIES = ("reversal_map", "orientation", "setup")
SCENE_SECTIONS = ("interface", "stack", "pattern", "calibration", "cameras", "render", "sensor")
METHOD_SECTIONS = ("fsss", "stereo")
_SWEEP_KEYS = {"name", "description", "scene", "methods", "overrides", "resolution_px",
               "sampling", "n_cases", "seed", "figures", "study", "constants", "fsss", "stereo"}
_AXIS_KEYS = {"name", "field", "values", "linspace", "geomspace", "range", "log", "set"}
#: Row columns that axis and constant names must not shadow.
_RESERVED = {"case", "scene", "method", "estimator", "status", "error", "render_s", "recon_s",
             "piv_rms_px", "run_dir", "traceback", "sweep", "index", "case_wall_s", "worker",
             "failure", "amplitude_ratio", "amplitude_ratio_im", "v", "pi", *METRIC_KEYS}
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")
_TEMPLATE_RE = re.compile(r"\{([^{}]*)\}")
_FIRST_COLUMNS = ("case", "index", "sweep", "scene", "method", "estimator", "status", "error")
_LAST_COLUMNS = ("amplitude_ratio", "amplitude_ratio_im", "piv_rms_px", "render_s", "recon_s",
                 "case_wall_s", "worker", "failure", "run_dir")


# --------------------------------------------------------------------------- expressions

_BINOPS: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
    ast.Div: operator.truediv, ast.Pow: operator.pow, ast.FloorDiv: operator.floordiv,
    ast.Mod: operator.mod,
}
_FUNCS: dict[str, Callable[..., Any]] = {
    "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan,
    "radians": math.radians, "degrees": math.degrees, "abs": abs, "min": min, "max": max,
    "round": round,
}


def _eval_node(node: ast.AST, names: Mapping[str, Any]) -> Any:
    if isinstance(node, ast.Expression):
        return _eval_node(node.body, names)
    if isinstance(node, ast.Constant) and isinstance(node.value, int | float | str):
        return node.value
    if isinstance(node, ast.Name):
        if node.id not in names:
            raise ValueError(f"unknown name {node.id!r} (known: {', '.join(sorted(names))})")
        return names[node.id]
    if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
        return _BINOPS[type(node.op)](_eval_node(node.left, names),
                                      _eval_node(node.right, names))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
        value = _eval_node(node.operand, names)
        return -value if isinstance(node.op, ast.USub) else +value
    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in _FUNCS and not node.keywords):
        return _FUNCS[node.func.id](*(_eval_node(a, names) for a in node.args))
    if isinstance(node, ast.List | ast.Tuple):
        return [_eval_node(e, names) for e in node.elts]
    raise ValueError(f"unsupported expression element {ast.dump(node)[:40]}")


def _evaluate(expr: str, names: Mapping[str, Any]) -> Any:
    """Value of an arithmetic template expression (no attribute access, no builtins)."""
    try:
        tree = ast.parse(expr.strip(), mode="eval")
    except SyntaxError:
        raise ValueError(f"invalid expression {{{expr}}}") from None
    return _eval_node(tree, {**names, "pi": math.pi})


def _toml_literal(value: Any) -> str:
    """``value`` as a TOML literal (floats to 12 significant digits)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return format(float(value), ".12g")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_literal(v) for v in value) + "]"
    raise ValueError(f"value {value!r} ({type(value).__name__}): not a number, string or list")


def _render(template: str, names: Mapping[str, Any]) -> str:
    def repl(match: re.Match[str]) -> str:
        return _toml_literal(_evaluate(match.group(1), names))

    return _TEMPLATE_RE.sub(repl, template)


def _tuples(value: Any) -> Any:
    """Lists (TOML arrays) to tuples, recursively (the settings want tuples)."""
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value


def _clean_float(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(format(float(value), ".12g"))
    if isinstance(value, np.integer):
        return int(value)
    return value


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
    """

    name: str
    set: tuple[str, ...]
    values: tuple[Any, ...] = ()
    low: float | None = None
    high: float | None = None
    log: bool = False
    column: bool = True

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
            return _clean_float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return _clean_float(rng.uniform(self.low, self.high))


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
    """A validated sweep: base case, axes and sampling (see the module docstring).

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
    sampling : {"grid", "random"}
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
        if not _NAME_RE.match(self.name):
            raise ValueError(f"sweep.name={self.name!r}: allowed letters, digits, '_', '-', '.'")
        if not self.methods or any(m not in ("fsss", "stereo") for m in self.methods):
            raise ValueError(f"sweep.methods={list(self.methods)!r}: allowed 'fsss', 'stereo'")
        if self.sampling not in ("grid", "random"):
            raise ValueError(f"sweep.sampling={self.sampling!r}: allowed 'grid', 'random'")
        if self.sampling == "random":
            if not (isinstance(self.n_cases, int) and self.n_cases >= 1):
                raise ValueError(f"sweep.n_cases={self.n_cases!r}: random sampling needs an "
                                 "integer >= 1")
        elif self.n_cases is not None:
            raise ValueError(f"sweep.n_cases={self.n_cases!r}: only with sampling='random'")
        if self.sampling == "grid":
            bad = [a.name for a in self.axes if not a.values]
            if bad:
                raise ValueError(f"axis {bad[0]}: range=[low, high] needs sampling='random' "
                                 "(use values, linspace or geomspace for a grid)")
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

    @property
    def n_planned(self) -> int:
        """Number of cases the sampling produces (before de-duplication)."""
        if self.sampling == "random":
            assert self.n_cases is not None
            return self.n_cases
        return math.prod(len(a.values) for a in self.axes) if self.axes else 1


def _pairs(where: str, value: Any) -> tuple[tuple[str, Any], ...]:
    if value is None:
        return ()
    if not isinstance(value, Mapping):
        raise ValueError(f"{where}={value!r}: need a table")
    return tuple((str(k), _tuples(v)) for k, v in value.items())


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
        values = tuple(_tuples(_clean_float(v)) for v in spec)
    elif kind in ("linspace", "geomspace"):
        ok = (isinstance(spec, list) and len(spec) == 3 and isinstance(spec[2], int)
              and spec[2] >= 1 and all(isinstance(v, int | float) for v in spec[:2]))
        if not ok or (kind == "geomspace" and min(spec[:2]) <= 0):
            pos = " > 0" if kind == "geomspace" else ""
            raise ValueError(f"{where}: {kind}={spec!r}: need [start{pos}, stop{pos}, num >= 1]")
        fn = np.linspace if kind == "linspace" else np.geomspace
        values = tuple(_clean_float(v) for v in fn(spec[0], spec[1], spec[2]))
    else:
        if not (isinstance(spec, list) and len(spec) == 2
                and all(isinstance(v, int | float) for v in spec)):
            raise ValueError(f"{where}: range={spec!r}: need [low, high]")
        low, high = float(spec[0]), float(spec[1])
    log = raw.get("log", False)
    if not isinstance(log, bool):
        raise ValueError(f"{where}: log={log!r}: need true or false")
    return Axis(name=name, set=tuple(sets), values=values, low=low, high=high, log=log,
                column=column)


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
        constants=tuple((k, _clean_float(v)) for k, v in _pairs("sweep.constants",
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
                text = _render(item, env)
            except (ValueError, ArithmeticError, TypeError) as exc:
                raise ValueError(f"{label}: {item!r}: {exc}") from None
            section, fname, value = _check_assignment(label, text)
            if section in METHOD_SECTIONS:
                methods[section][fname] = _tuples(parse_toml_value(value))
            else:
                scene_over.append(f"{section}.{fname}={value}")
            if item not in spec.overrides:
                columns[f"{section}.{fname}"] = _clean_float(parse_toml_value(value))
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


# --------------------------------------------------------------------------- wave gain


def wave_gain(
    x_mm: np.ndarray,
    y_mm: np.ndarray,
    rec_mm: np.ndarray,
    true_mm: np.ndarray,
    wavelength_mm: float,
    orientation_deg: float,
    *,
    min_points: int = 12,
) -> complex | None:
    """Complex gain of a reconstructed plane cosine wave against the truth.

    Both maps are fitted, in the least-squares sense on the nodes where both are
    finite, with c₀ + c_x x + c_y y + a cos φ + b sin φ, φ = κ (x cos θ + y sin θ);
    the gain is (a_rec − i b_rec)/(a_true − i b_true).

    Parameters
    ----------
    x_mm : ndarray, shape (nx,)
    y_mm : ndarray, shape (ny,)
    rec_mm, true_mm : ndarray, shape (ny, nx)
        Reconstructed and exact heights, mm (NaN where unknown).
    wavelength_mm, orientation_deg : float
        The wave (``interface.wavelength_mm``, ``interface.orientation_deg``).
    min_points : int
        Fewest common finite nodes for a fit.

    Returns
    -------
    complex or None
        Re = signed amplitude ratio (negative: reversal), Im = quadrature; None
        when too few nodes.
    """
    xx, yy = np.meshgrid(np.asarray(x_mm, np.float64), np.asarray(y_mm, np.float64))
    th = math.radians(orientation_deg)
    phase = 2.0 * math.pi / wavelength_mm * (xx * math.cos(th) + yy * math.sin(th))
    ok = np.isfinite(rec_mm) & np.isfinite(true_mm)
    if int(ok.sum()) < min_points:
        return None
    basis = np.stack([np.ones(int(ok.sum())), xx[ok], yy[ok], np.cos(phase[ok]),
                      np.sin(phase[ok])], axis=-1)
    phasors = []
    for z in (rec_mm, true_mm):
        coef = np.linalg.lstsq(basis, np.asarray(z, np.float64)[ok], rcond=None)[0]
        phasors.append(complex(coef[3], -coef[4]))
    if abs(phasors[1]) == 0:
        return None
    return phasors[0] / phasors[1]


_HEIGHT_KEYS = {("fsss", "-"): "elevation_mm", ("stereo", "dz"): "elevation_dz_mm",
                ("stereo", "slope"): "elevation_slope_mm"}


def _add_gains(rows: list[dict[str, Any]]) -> None:
    cache: dict[str, Any] = {}
    for row in rows:
        key = _HEIGHT_KEYS.get((row.get("method", ""), row.get("estimator", "")))
        if row.get("status") != "ok" or not row.get("run_dir") or key is None:
            continue
        run_dir = Path(row["run_dir"])
        try:
            if "iface" not in cache:
                manifest = json.loads((run_dir / "manifest.json").read_text())
                cache["iface"] = manifest["scene"]["interface"]
            iface = cache["iface"]
            if iface.get("kind") != "cosine":
                return
            with np.load(run_dir / "recon" / row["method"] / "height.npz") as d:
                g = wave_gain(d["x_mm"], d["y_mm"], d[key], d["true_mm"],
                              float(iface["wavelength_mm"]), float(iface["orientation_deg"]))
        except (OSError, KeyError, ValueError, np.linalg.LinAlgError):
            continue
        if g is not None:
            row["amplitude_ratio"] = g.real
            row["amplitude_ratio_im"] = g.imag


# --------------------------------------------------------------------------- worker task


def _limit_threads(threads: int) -> None:
    """Keep Dr.Jit's CPU thread pool to the worker's share of the machine."""
    try:
        from fslab.render.backend import select_variant

        select_variant()
        import drjit as dr

        dr.set_thread_count(max(1, threads))
    except Exception:  # the case itself reports a broken backend
        pass


def _run_task(case: CaseSpec, runs_dir: str, figures: bool, threads: int,
              case_fn: CaseFn | None) -> dict[str, Any]:
    """One case on a worker: run it, add the wave gains; never raises for a case failure."""
    t0 = time.perf_counter()
    if threads > 0:
        _limit_threads(threads)
    fn = run_case if case_fn is None else case_fn
    rows = fn(case, runs_dir, reuse=True, progress=False, figures=figures)
    _add_gains(rows)
    return {"rows": rows, "wall_s": time.perf_counter() - t0,
            "worker": f"{socket.gethostname()}:{os.getpid()}"}


# --------------------------------------------------------------------------- results


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            os.fchmod(f.fileno(), 0o644)  # mkstemp makes 0600; these are ordinary results
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _case_status(rows: Sequence[Mapping[str, Any]]) -> str:
    states = {r.get("status") for r in rows}
    if states == {"ok"}:
        return "ok"
    return "partial" if "ok" in states else "failed"


def _case_record(case: CaseSpec, rows: list[dict[str, Any]], wall_s: float, worker: str,
                 failure: str) -> dict[str, Any]:
    return {"case": case.name, "params": case.params, "spec": dataclasses.asdict(case),
            "status": _case_status(rows), "failure": failure, "wall_s": wall_s,
            "worker": worker, "finished": time.strftime("%Y-%m-%dT%H:%M:%S"), "rows": rows}


def _failed_rows(case: CaseSpec, error: str) -> list[dict[str, Any]]:
    return [{"case": case.name, "scene": case.scene, "method": m, "estimator": "-",
             **case.params, "status": "failed", "error": error} for m in case.methods]


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, list | tuple | dict):
        return json.dumps(value)
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    return value


def write_table(rows: Sequence[Mapping[str, Any]], out: str | Path) -> list[Path]:
    """Write the tidy table ``out/results.csv`` (and ``results.parquet`` with pyarrow).

    Columns: identification first (case, index, sweep, scene, method,
    estimator, status, error), then parameters, metrics, timings; list values
    as JSON text; missing values empty. Written atomically.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out)
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys and k != "traceback"]
    metric = [k for k in METRIC_KEYS if k in keys]
    first = [k for k in _FIRST_COLUMNS if k in keys]
    last = [k for k in _LAST_COLUMNS if k in keys]
    params = [k for k in keys if k not in first + metric + last]
    columns = first + params + metric + last
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _cell(r.get(k)) for k in columns})
    written = [out / "results.csv"]
    _atomic_write(written[0], buf.getvalue())
    try:
        import pyarrow as pa  # type: ignore[import-not-found, unused-ignore]
        import pyarrow.parquet as pq  # type: ignore[import-not-found, unused-ignore]
    except ImportError:
        return written
    table = pa.Table.from_pylist([{k: (json.dumps(v) if isinstance(v, list | tuple | dict)
                                       else v) for k, v in r.items() if k in columns}
                                  for r in rows])
    fd, tmp = tempfile.mkstemp(prefix=".results.parquet.", dir=out)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, out / "results.parquet")
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    written.append(out / "results.parquet")
    return written


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Read ``results.csv`` (a file or a sweep output directory) back as typed rows.

    Numbers become int/float, empty cells None, JSON arrays lists; the rest stays text.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "results.csv"
    if not p.is_file():
        raise ValueError(f"results table {str(p)!r} not found")
    rows = []
    with p.open(newline="") as f:
        for raw in csv.DictReader(f):
            rows.append({k: _typed(v) for k, v in raw.items()})
    return rows


def _typed(text: str | None) -> Any:
    if text is None or text == "":
        return None
    if text[0] in "[{":
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


# --------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SweepSummary:
    """What a sweep call did.

    Attributes
    ----------
    out : Path
        Output directory.
    n_cases : int
        Cases in the spec (after merging identical ones).
    n_skipped : int
        Cases found finished (resume) and not run again.
    n_run : int
        Cases run by this call.
    n_ok, n_failed : int
        Over all cases with a result file: fully ok / with a failed row.
    wall_s : float
        Wall time of this call's execution (cluster start to last result), s.
    seconds_per_case : float
        ``wall_s / n_run`` (NaN if nothing ran): throughput on this cluster.
    compute_s_per_case : float
        Mean wall time of a case on its worker (render + reconstruction), s.
    workers : int
        Workers the scheduler had at the start.
    tables : tuple of Path
        Table files written.
    interrupted : bool
        The call was interrupted (SIGINT/SIGTERM); re-run to resume.
    """

    out: Path
    n_cases: int
    n_skipped: int
    n_run: int
    n_ok: int
    n_failed: int
    wall_s: float
    seconds_per_case: float
    compute_s_per_case: float
    workers: int
    tables: tuple[Path, ...] = field(default_factory=tuple)
    interrupted: bool = False

    @property
    def remaining(self) -> int:
        """Cases without a result file."""
        return self.n_cases - self.n_ok - self.n_failed


def _load_record(path: Path, name: str) -> dict[str, Any] | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("case") == name else None


@contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (``timeout``, ``kill``) raises KeyboardInterrupt so the cluster shuts down."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int = 2,
    threads_per_worker: int = 1,
    processes: bool = True,
    runs_dir: str | Path | None = None,
    retry_failed: bool = False,
    allowed_failures: int = 1,
    progress: bool = True,
    case_fn: CaseFn | None = None,
) -> SweepSummary:
    """Run (or resume) a sweep on Dask and write its results.

    Parameters
    ----------
    spec : SweepSpec
    out : str or Path
        Output directory (see the module docstring).
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler; default: a
        :class:`~dask.distributed.LocalCluster` started here and closed at the end.
    workers : int
        LocalCluster: number of workers (default 2).
    threads_per_worker : int
        LocalCluster threads per worker, and Dr.Jit's thread pool size in each
        case (0: leave Dr.Jit alone).
    processes : bool
        LocalCluster: worker processes (default) or threads of this process.
    runs_dir : str or Path, optional
        Where the run directories go (default ``out/runs``); must be shared
        with the workers of a remote scheduler.
    retry_failed : bool
        Also re-run cases whose result file records a failure.
    allowed_failures : int
        LocalCluster: worker deaths a task may cause before it is declared
        failed (``KilledWorker``); a remote scheduler uses its own setting.
    progress : bool
        tqdm bar with cases done, failed and remaining.
    case_fn : callable, optional
        Replaces :func:`fslab.benchmarks.cases.run_case` (tests; must be importable
        by the workers).

    Returns
    -------
    SweepSummary

    Raises
    ------
    KeyboardInterrupt
        On SIGINT/SIGTERM, after the finished cases' files and the table are
        written and the local cluster is closed.
    """
    if workers < 1 or threads_per_worker < 0 or allowed_failures < 0:
        raise ValueError(f"workers={workers}, threads_per_worker={threads_per_worker}, "
                         f"allowed_failures={allowed_failures}: need >= 1, >= 0, >= 0")
    out = Path(out)
    cases = expand_cases(spec)
    cases_dir = out / "cases"
    cases_dir.mkdir(parents=True, exist_ok=True)
    runs = Path(runs_dir) if runs_dir is not None else out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    src = Path(spec.source)
    if src.is_file() and not (out / "spec.toml").resolve() == src.resolve():
        shutil.copyfile(src, out / "spec.toml")
    records: dict[str, dict[str, Any]] = {}
    todo: list[CaseSpec] = []
    for case in cases:
        rec = _load_record(cases_dir / f"{case.name}.json", case.name)
        if rec is not None and (rec.get("status") == "ok" or not retry_failed):
            records[case.name] = rec
        else:
            todo.append(case)
    n_skipped = len(records)
    wall = 0.0
    n_workers = 0
    cluster_info: dict[str, int] = {}
    interrupted = False
    run_times: list[float] = []
    if todo:
        t0 = time.perf_counter()
        try:
            with _sigterm_as_interrupt():
                _execute(todo, records, cases_dir, runs, spec.figures, scheduler, workers,
                         threads_per_worker, processes, allowed_failures, progress, case_fn,
                         len(cases), run_times, cluster_info)
        except KeyboardInterrupt:
            interrupted = True
        n_workers = cluster_info.get("workers", 0)
        wall = time.perf_counter() - t0
    rows = [r for c in cases if c.name in records for r in records[c.name]["rows"]]
    tables = tuple(write_table(rows, out)) if rows else ()
    n_ok = sum(1 for rec in records.values() if rec.get("status") == "ok")
    n_run = len(run_times)
    finite = [t for t in run_times if math.isfinite(t)]
    summary = SweepSummary(
        out=out, n_cases=len(cases), n_skipped=n_skipped, n_run=n_run, n_ok=n_ok,
        n_failed=len(records) - n_ok, wall_s=wall,
        seconds_per_case=wall / n_run if n_run else math.nan,
        compute_s_per_case=float(np.mean(finite)) if finite else math.nan,
        workers=n_workers, tables=tables, interrupted=interrupted,
    )
    _atomic_write(out / "sweep.json", json.dumps(
        {**{k: (str(v) if isinstance(v, Path) else v) for k, v in
            dataclasses.asdict(summary).items() if k != "tables"},
         "tables": [str(t) for t in tables], "remaining": summary.remaining,
         "spec": spec.source, "scheduler": scheduler or "LocalCluster",
         "finished": time.strftime("%Y-%m-%dT%H:%M:%S")}, indent=2, default=str))
    if interrupted:
        raise KeyboardInterrupt
    return summary


def _execute(todo: list[CaseSpec], records: dict[str, dict[str, Any]], cases_dir: Path,
             runs: Path, figures: bool, scheduler: str | None, workers: int, threads: int,
             processes: bool, allowed_failures: int, progress: bool, case_fn: CaseFn | None,
             n_total: int, run_times: list[float], info: dict[str, int]) -> None:
    import logging
    import uuid

    import dask
    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    cluster: LocalCluster | None = None
    # saturation 1.0: a worker holds only the case it runs, so a dying worker takes no
    # queued innocent case with it (each would count one failure toward KilledWorker)
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures,
                          "distributed.scheduler.worker-saturation": 1.0}):
        if scheduler is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=max(1, threads),
                                   processes=processes, dashboard_address=None,
                                   silence_logs=logging.ERROR)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise ValueError(f"--scheduler {scheduler!r}: cannot connect: {exc}") from None
    info["workers"] = len(client.nthreads())
    by_key: dict[str, CaseSpec] = {}
    futures = []
    tag = uuid.uuid4().hex[:6]
    n_ok = sum(1 for r in records.values() if r.get("status") == "ok")
    n_bad = len(records) - n_ok
    bar = tqdm(total=n_total, initial=len(records), unit="case", disable=not progress,
               desc="sweep", dynamic_ncols=True)

    def post() -> None:
        bar.set_postfix(done=n_ok, failed=n_bad, remaining=n_total - n_ok - n_bad,
                        refresh=False)

    post()
    bar.refresh()
    try:
        for case in todo:
            key = f"case-{case.name}-{tag}"
            fut = client.submit(_run_task, case, str(runs.resolve()), figures, threads, case_fn,
                                key=key, pure=False, retries=0)
            by_key[str(fut.key)] = case
            futures.append(fut)
        for fut in as_completed(futures):
            case = by_key[str(fut.key)]
            try:
                res = fut.result()
                rows, wall, worker, failure = res["rows"], res["wall_s"], res["worker"], ""
                run_times.append(float(wall))
            except Exception as exc:  # KilledWorker and friends: recorded, the sweep goes on
                reason = f"worker: {type(exc).__name__}: {exc}".splitlines()[0][:300]
                rows, wall, worker, failure = _failed_rows(case, reason), math.nan, "", "worker"
                run_times.append(math.nan)
            failure = failure or ("" if _case_status(rows) == "ok" else "case")
            for row in rows:
                row.update(case_wall_s=wall, worker=worker, failure=failure)
            rec = _case_record(case, rows, wall, worker, failure)
            _atomic_write(cases_dir / f"{case.name}.json",
                          json.dumps(rec, indent=1, default=json_default))
            records[case.name] = rec
            if rec["status"] == "ok":
                n_ok += 1
            else:
                n_bad += 1
                bar.write(f"  case {case.name} {rec['status']}: "
                          f"{next((r['error'] for r in rows if r.get('error')), '')}")
            post()
            bar.update(1)
            fut.release()
    finally:
        bar.close()
        for fut in futures:
            if not fut.done():
                fut.cancel()
        client.close()
        if cluster is not None:
            cluster.close()


