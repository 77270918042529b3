"""The stages the cost-growth benchmark measures, the cameras it renders, its defaults."""

from __future__ import annotations

from fslab.choices import SCALING_MIN_RESOLUTION_PX, SCALING_RESOLUTIONS_PX, SCALING_SCENE

__all__ = ["CAMERAS", "CLI_STAGES", "DEFAULT_RESOLUTIONS_PX", "DEFAULT_SCENE", "GEOMETRIC",
           "MEMORY_METHOD", "MIN_RESOLUTION_PX", "PIV_PAIRS", "RUN_ORDER", "STAGES",
           "STARTUP_MODULES", "TITLES"]

#: The stages, in the table's order.
STAGES: tuple[str, ...] = ("render", "truth", "piv", "fsss", "stereo")
#: The order they run in (the PIV reads the windows each method chose).
RUN_ORDER: tuple[str, ...] = ("render", "truth", "fsss", "stereo", "piv")
TITLES = {"render": "render", "truth": "truth", "piv": "PIV", "fsss": "FS-SS",
          "stereo": "stereo"}
DEFAULT_RESOLUTIONS_PX: tuple[int, ...] = SCALING_RESOLUTIONS_PX
DEFAULT_SCENE = SCALING_SCENE
#: The smallest sensor the methods still run on (8 px PIV windows, a 7 x 7 target).
MIN_RESOLUTION_PX = SCALING_MIN_RESOLUTION_PX
CAMERAS: tuple[str, ...] = ("vertical", "left", "right")
#: The pairs the PIV stage correlates: (method, reference image).
PIV_PAIRS: tuple[tuple[str, str], ...] = (("fsss", "flat_reference"), ("stereo", "reference"))
GEOMETRIC = ('render.mode="geometric"',)
#: What each stage imports before its work (its start-up, measured once).
STARTUP_MODULES: dict[str, tuple[str, ...]] = {
    "render": ("fslab.render.run", "fslab.render.scene"),
    "truth": ("fslab.render.scene", "fslab.render.trace", "fslab.scenes"),
    "piv": ("fslab.reconstruct.piv", "fslab.rundir"),
    "fsss": ("fslab.reconstruct.fsss_run", "fslab.reconstruct.figures"),
    "stereo": ("fslab.reconstruct.stereo_run", "fslab.reconstruct.figures"),
}
#: The stages whose work is an fslab command (``python -m fslab ...``): their start-up
#: also starts the command line, as ``python -m fslab --help`` does.
CLI_STAGES: tuple[str, ...] = ("render", "fsss", "stereo")
MEMORY_METHOD = (
    "each stage in its own process; peak RSS = that process's VmHWM (/proc/self/status), "
    "read by the process itself as it exits. os.wait4 ru_maxrss (wait4_maxrss_mib) is kept "
    "for comparison only: a child started by subprocess inherits its parent's peak into it "
    "at exec")
