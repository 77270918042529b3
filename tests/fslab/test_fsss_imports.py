"""FS-SS's command imports only what it runs: no stereo module, no calibration package for
a camera it does not calibrate, and with FCD no numba."""

from __future__ import annotations

import subprocess
import sys


def _printed(code: str) -> list[str]:
    """The lines a fresh interpreter prints running ``code``."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True).stdout.splitlines()


def test_the_fsss_cameras_import_no_stereo_module() -> None:
    code = ("import sys\n"
            "from fslab.cli.reconstruct import _used_cameras\n"
            "from fslab.reconstruct.fsss_run import FSSSRunSettings\n"
            "print(_used_cameras(FSSSRunSettings()))\n"
            "print(sorted(m for m in sys.modules if m.startswith('fslab.reconstruct.stereo')"
            " or m.startswith('fslab.reconstruct.exact')))\n"
            "from fslab.reconstruct.stereo_run import StereoRunSettings\n"
            "print(_used_cameras(StereoRunSettings(cameras=('left', 'right'))))\n")
    assert _printed(code) == ["('vertical',)", "[]", "('left', 'right')"]


def test_the_fcd_fsss_path_does_not_import_numba() -> None:
    # What `fslab reconstruct RUN --method fsss --engine fcd` loads (the CLI, the run
    # module, the engines, PIV's settings and types) and FCD itself on a small synthetic
    # pair must not load numba: only PIV's compiled kernels need it; nor the calibration
    # package, which only a pinhole or distorted camera needs.
    code = ("import sys\n"
            "import numpy as np\n"
            "import fslab.cli.reconstruct\n"
            "from fslab.reconstruct.fsss_run import FSSSRunSettings\n"
            "from fslab.reconstruct.engines import engine_settings\n"
            "from fslab.reconstruct.piv import PIVSettings, PIVResult\n"
            "from fslab.reconstruct.fcd import FCDSettings, fcd\n"
            "y, x = np.mgrid[0:128, 0:128]\n"
            "ref = 0.5 + 0.5 * np.cos(2 * np.pi * x / 8) * np.cos(2 * np.pi * y / 8)\n"
            "fcd(ref, np.roll(ref, 1, axis=1), FCDSettings())\n"
            "print('numba' in sys.modules)\n"
            "print(any(m.startswith('fslab.reconstruct.calibration') for m in sys.modules))\n"
            "from fslab.reconstruct import _kernels\n"
            "print('numba' in sys.modules)\n")
    assert _printed(code) == ["False", "False", "True"]
