r"""Parameter sweeps on Dask: a base scene, axes over any scene field or method parameter.

A sweep spec (TOML, see ``benchmarks/sweeps/``) names a base scene with
overrides, the methods to run and their settings, and *axes*; the cases are
the grid of the axes (``sampling = "grid"``), a seeded random sample of
``n_cases`` points (``sampling = "random"``), or a one-at-a-time sensitivity study
(``sampling = "one_at_a_time"``: the baseline, every axis at its ``baseline = ...``,
then each axis's values in turn with the others at their baselines)::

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
:class:`ValueError` naming the case, field and value.  Before that, the
sweep is sized from its axes' lengths (a grid: their product; random:
``n_cases``; one at a time: 1 + the values off the baselines) and refused in
one line above ``FSLAB_MAX_CASES`` (:mod:`fslab.limits`, 100000), so a grid of
10^20 cases is one line at once, ``--dry-run`` too; one ``linspace`` or
``geomspace`` axis holds at most as many values.  The sweep's ``name`` names
its cases' folders: a plain name (letters, digits, ``_``, ``-``, ``.``).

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

Modules: :mod:`~fslab.benchmarks.sweep.expressions` (the template evaluator),
:mod:`~fslab.benchmarks.sweep.spec` (spec, axes, cases),
:mod:`~fslab.benchmarks.sweep.table` (the results table) and
:mod:`~fslab.benchmarks.sweep.runner` (the Dask runner, the wave gain).
"""

from fslab.benchmarks.sweep.runner import CaseFn, SweepSummary, run_sweep
from fslab.benchmarks.sweep.spec import (
    STUDIES,
    Axis,
    SweepSpec,
    expand_cases,
    load_spec,
    spec_from_dict,
)
from fslab.benchmarks.sweep.table import read_table, write_table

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
    "write_table",
]
