"""The FCD FS-SS path loads PIV's settings and types without numba's compiled kernels."""

from __future__ import annotations

import subprocess
import sys


def test_the_fcd_fsss_path_does_not_import_numba() -> None:
    # Importing the run module, the engines and the CLI (what `fslab reconstruct RUN
    # --method fsss --engine fcd` loads before it reads the images) and running FCD on a
    # small synthetic pair must not load numba: only the PIV's kernels need it.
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
            "from fslab.reconstruct import _kernels\n"
            "print('numba' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out == ["False", "True"]
