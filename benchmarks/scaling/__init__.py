"""How the cost of every stage grows with the sensor resolution: wall time and peak memory.

Run as ``fslab bench scaling --out DIR [--resolutions 512 1024 2048 4096]
[--scene plexiglas_wave_orx]``. For each sensor size N (``fslab render --resolution N``:
N x N px, the same field of view) the scene is rendered with the three cameras in
geometric mode and reconstructed with FS-SS and with Stereo-PIV-SS (their default
estimators), and each stage is timed and its peak resident memory read:

``render``
    ``fslab render`` (every image of every camera, the exact truth, the mesh check, the
    previews); the manifest's ``timings`` give the time per image and the image count.
``truth``
    The exact truth: its time is the manifest's (``timings.truth_<camera>_s``, traced
    inside the render); its memory is that of the same float64 trace of every camera
    (:func:`fslab.render.trace.trace_camera`) run on its own.
``piv``
    :func:`fslab.reconstruct.piv.piv` on the vertical camera's ``flat_reference`` ->
    ``measurement`` pair and the left camera's ``reference`` -> ``measurement`` pair, with
    the windows, passes, validation and region of interest each method used (read from
    its ``result.json``). FS-SS's ``result.json`` times its PIV and height together, so
    the PIV is timed again here; stereo's own PIV time (both cameras) is recorded beside.
``fsss``, ``stereo``
    ``fslab reconstruct RUN --method fsss|stereo``; the time is ``result.json``'s
    ``seconds.total``.

Every stage runs in a process of its own (:func:`run_child`, :func:`child_main`; the
``fslab`` commands as ``python -m fslab ...`` in that process), so its peak memory is its
own. The child reads its own ``VmHWM`` from ``/proc/self/status`` as it exits: the
kernel's high-water mark of that process's address space, exact (no sampling) and not
inherited. ``os.wait4``'s ``ru_maxrss`` is recorded beside it but not used: a child
started by ``subprocess`` (vfork, or fork) takes its parent's peak into ``ru_maxrss``
when it execs, so it reads at least the orchestrating process's peak. A stage's start-up
(interpreter and imports, no work) is measured once (``startup``) so that the memory
growth can also be read above it; :func:`memory_model` splits each peak into a fixed part
and a part per pixel, which extrapolates to larger sensors.

The stage times are the stages' own timers (no interpreter start-up); each process's
wall time from start to exit and its CPU time are recorded too. It writes
``DIR/scaling.json``, ``DIR/scaling.md`` (:func:`scaling_markdown`) and
``DIR/scaling.png`` (:func:`plot_scaling`); the runs go to ``DIR/runs/<N>/`` and are
deleted after their resolution unless ``--keep-runs``; each process's output is kept
in ``DIR/logs/``.

Modules: :mod:`~fslab.benchmarks.scaling.stages` (the stages, the cameras, the defaults),
:mod:`~fslab.benchmarks.scaling.children` (what runs in a stage's process, and how that
process is started and measured), :mod:`~fslab.benchmarks.scaling.summary` (pure functions
of the result: exponents, memory model, tables, report, figure) and
:mod:`~fslab.benchmarks.scaling.runner` (the run; its command line is ``fslab bench
scaling``, :mod:`fslab.cli.bench_tools`).
"""

from fslab.benchmarks.scaling.children import ChildOutcome, child_main, run_child
from fslab.benchmarks.scaling.runner import check_options, run_command, run_scaling
from fslab.benchmarks.scaling.stages import (
    DEFAULT_RESOLUTIONS_PX,
    DEFAULT_SCENE,
    MIN_RESOLUTION_PX,
    STAGES,
    TITLES,
)
from fslab.benchmarks.scaling.summary import (
    EXPONENT_TABLE_TEXT,
    STAGE_TABLE_TEXT,
    exponent_table,
    extrapolate_peak_mib,
    growth_exponent,
    memory_model,
    plot_scaling,
    render_summary,
    scaling_markdown,
    stage_exponents,
    stage_table,
    write_scaling,
)

__all__ = [
    "DEFAULT_RESOLUTIONS_PX",
    "DEFAULT_SCENE",
    "EXPONENT_TABLE_TEXT",
    "MIN_RESOLUTION_PX",
    "STAGES",
    "STAGE_TABLE_TEXT",
    "TITLES",
    "ChildOutcome",
    "check_options",
    "child_main",
    "exponent_table",
    "extrapolate_peak_mib",
    "growth_exponent",
    "memory_model",
    "plot_scaling",
    "render_summary",
    "run_child",
    "run_command",
    "run_scaling",
    "scaling_markdown",
    "stage_exponents",
    "stage_table",
    "write_scaling",
]
