"""FS-SS's command reads its cameras without importing the stereo modules."""

from __future__ import annotations

import subprocess
import sys


def test_the_fsss_cameras_import_no_stereo_module() -> None:
    code = ("import sys\n"
            "from fslab.cli.reconstruct import _used_cameras\n"
            "from fslab.reconstruct.fsss_run import FSSSRunSettings\n"
            "print(_used_cameras(FSSSRunSettings()))\n"
            "print(sorted(m for m in sys.modules if m.startswith('fslab.reconstruct.stereo')"
            " or m.startswith('fslab.reconstruct.exact')))\n"
            "from fslab.reconstruct.stereo_run import StereoRunSettings\n"
            "print(_used_cameras(StereoRunSettings(cameras=('left', 'right'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out == ["('vertical',)", "[]", "('left', 'right')"]
