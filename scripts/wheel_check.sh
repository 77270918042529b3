#!/usr/bin/env bash
# What a pip user gets: build fslab's wheel, install it into a fresh virtual environment
# outside the repository, and run `fslab --version`, `fslab demo` and `fslab export`;
# then open every exported file with the tool that reads it (OpenPIV, SciPy, xarray and
# the CF checker).
#
#   scripts/wheel_check.sh [PYTHON] [RESOLUTION]     (defaults: python3.11, 256)
#
# Needs PyPI (or a mirror) for the wheel's dependencies and libLLVM >= 16 (or
# `--variant scalar_rgb`, see README). Prints one line per step; exit 0 when all pass.
set -euo pipefail
PY=${1:-python3.11}
RES=${2:-256}
REPO=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d /tmp/fslab-wheel.XXXXXX)
echo "wheel check in $WORK"
"$PY" -m pip wheel -q --no-deps -w "$WORK/dist" "$REPO" >/dev/null
WHEEL=$(ls "$WORK"/dist/fslab-*.whl)
echo "built $(basename "$WHEEL")"
"$PY" -m venv "$WORK/venv"
"$WORK/venv/bin/python" -m pip install -q "$WHEEL[peers]" xarray compliance-checker
cd "$WORK"   # nothing of the repository is on the path from here on
"$WORK/venv/bin/fslab" --version
"$WORK/venv/bin/fslab" demo --resolution "$RES" -q -o "$WORK/demo"
"$WORK/venv/bin/fslab" export "$WORK/demo/render" --method fsss -o "$WORK/exports"
"$WORK/venv/bin/python" - "$WORK/exports" <<'PY'
import sys
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import numpy as np
import openpiv.tools
import scipy.io
import xarray as xr
from compliance_checker.runner import CheckSuite, ComplianceChecker

out = Path(sys.argv[1])
for txt in sorted(out.glob("*.txt")):
    openpiv.tools.display_vector_field(txt)        # OpenPIV's own reader and plot
    table = np.loadtxt(txt)
    print(f"OpenPIV read {txt.name}: {len(table)} vectors, flags {sorted(set(table[:, 4]))}")
for mat in sorted(out.glob("*.mat")):
    keys = [k for k in scipy.io.loadmat(mat) if not k.startswith("__")]
    print(f"SciPy read {mat.name}: {', '.join(keys)}")
for nc in sorted(out.glob("*.nc")):
    with xr.open_dataset(nc) as ds:
        print(f"xarray read {nc.name}: {dict(ds.sizes)}, {len(ds.data_vars)} variables")
    CheckSuite.load_all_available_checkers()
    report = out / f"{nc.stem}.cf.txt"
    passed, errors = ComplianceChecker.run_checker(
        str(nc), ["cf:1.8"], 0, "normal", output_filename=str(report), output_format="text")
    if errors or not passed:
        sys.exit(f"CF checker: {nc.name} fails, see {report}")
    print(f"CF checker passed {nc.name} (cf:1.8)")
PY
echo "wheel check passed"
