"""reconstruct/ never imports Mitsuba or the renderer (it must serve real camera images)."""

from __future__ import annotations

import subprocess
import sys


def test_reconstruct_imports_without_mitsuba() -> None:
    code = ("import sys, fslab.reconstruct, fslab.reconstruct.fsss_run, fslab.rundir; "
            "bad = [m for m in ('mitsuba', 'drjit', 'fslab.render') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=False)
    assert res.returncode == 0, res.stdout + res.stderr
