"""fslab's PIV against OpenPIV's ``windef`` (default settings) on OpenPIV's recorded pairs.

There is no truth on a recording: the two engines are compared with each other at the same
points in one convention (:mod:`fslab.benchmarks.real_pairs`), fslab with OpenPIV's window
sequence 64, 32, 16 px and its passes (no refinement pass).

Where the tolerances come from
------------------------------
The difference of two deformation PIVs on the same recording is their random errors
(their mean differences are below 0.01 px: measured -0.006 / -0.001 px on test1,
+0.001 / -0.002 px on test4), and a 16 px window's random error grows as the
correlation peak drops toward the noise: test1 (511 x 369 px, median peak ratio 2.3 at
16 px) differs by 0.120 / 0.110 px RMS in u / v, test4 (well-seeded, 2304 x 1720 px,
away from its stirrer) by 0.045 / 0.047 px. The bars are 0.15 px and 0.06 px: the
measured difference plus a quarter, so that a bias or a coarser estimate in either
engine of a few hundredths of a pixel fails them. A wrong convention fails them by far:
test1's v is 5.2 px (its sign left as OpenPIV returns it: a 10 px difference). Where
OpenPIV's vectors are placed matters little: half a pixel from its labels (the centre of
the pixels its window holds) changes the difference by 0.002 px.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("openpiv")

from fslab.benchmarks.real_pairs import (
    agreement,
    compare_pair,
    fslab_like,
    read_pair,
    run_openpiv,
)
from fslab.cli import main as fslab_main
from fslab.reconstruct.displacements import DisplacementField
from fslab.reconstruct.piv import piv


@pytest.fixture(scope="module")
def test1() -> dict[str, object]:
    return compare_pair("test1", refine=(0,), own=True)


def test_openpivs_defaults_are_the_sequence_fslab_runs(test1: dict[str, object]) -> None:
    assert test1["openpiv_windows_px"] == [64, 32, 16]
    assert test1["openpiv_overlap_px"] == [32, 16, 8]
    row = test1["fslab"]["max_refine=0"]  # type: ignore[index]
    assert row["schedule"] == ("PIV passes 64x64 px (step 32), 32x32 (step 16), 16x16 "
                               "(step 8), no refinement pass")
    own = test1["fslab"]["own, max_refine=0"]  # type: ignore[index]
    assert own["schedule"].startswith("PIV passes 32x32 px (step 16), 23x23 (step 12)")


def test_test1_agrees_with_openpiv(test1: dict[str, object]) -> None:
    row = test1["fslab"]["max_refine=0"]  # type: ignore[index]
    # every fslab point inside OpenPIV's grid is compared (its grid is 45 x 62, fslab's
    # the same size, half a pixel apart: the outermost row and column fall outside)
    assert row["n_points"] >= 0.95 * row["n_vectors"]
    assert row["kept_n"] >= 0.95 * row["n_points"]
    assert row["kept_rms_u_px"] < 0.15 and row["kept_rms_v_px"] < 0.15
    assert row["rms_u_px"] < 0.15 and row["rms_v_px"] < 0.15
    assert abs(row["kept_mean_u_px"]) < 0.02 and abs(row["kept_mean_v_px"]) < 0.02
    # fslab's own coarse windows (32, 23 px) agree as well: measured 0.116 / 0.110 px
    own = test1["fslab"]["own, max_refine=0"]  # type: ignore[index]
    assert own["kept_rms_u_px"] < 0.15 and own["kept_rms_v_px"] < 0.15


def test_the_comparison_is_in_one_convention() -> None:
    """OpenPIV's y-up output is turned back to image coordinates: with the sign of v left
    as OpenPIV returns it the engines would differ by twice the flow (5.2 px down)."""
    a, b = read_pair("test1")
    field = run_openpiv(a, b)
    res = piv(a, b, settings=fslab_like(field))
    assert float(np.median(res.v_px)) > 4.0  # the flow of test1 runs down the image
    assert float(np.median(field.v_px)) > 4.0
    flipped = dataclasses.replace(field, v_px=-field.v_px)
    assert agreement(res, flipped)["rms_v_px"] > 5.0


@pytest.mark.slow
def test_test4_agrees_with_openpiv() -> None:
    r = compare_pair("test4", refine=(0,))
    row = r["fslab"]["max_refine=0"]
    assert row["n"] >= 0.8 * row["n_points"]  # the stirrer and its margin left out
    assert row["kept_rms_u_px"] < 0.06 and row["kept_rms_v_px"] < 0.06
    assert abs(row["kept_mean_u_px"]) < 0.01 and abs(row["kept_mean_v_px"]) < 0.01


def test_the_benchmark_prints_and_writes_its_table(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "real.json"
    assert fslab_main(["bench", "real-pairs", "--pairs", "test1", "--refine", "0", "--json",
                       str(out)]) == 0
    printed = capsys.readouterr().out
    assert "OpenPIV windef defaults: windows [64, 32, 16] px" in printed
    row = json.loads(out.read_text())["pairs"][0]
    assert row["pair"] == "test1" and list(row["fslab"]) == ["max_refine=0"]
    assert f"{row['fslab']['max_refine=0']['kept_rms_u_px']:7.3f}" in printed
    with pytest.raises(ValueError, match="pair 'test9' is not one of test1, test4"):
        read_pair("test9")


def _imported_vectors(name: str, tmp_path: Path) -> DisplacementField:
    """``PAIRS[name]`` as a lab has it: its files (BMP or TIFF) imported with ``fslab import``
    and a setup file whose ``[piv] windows_px`` is OpenPIV's sequence, then ``fslab
    reconstruct``; the vectors it wrote."""
    from fslab.benchmarks.real_pairs import PAIRS, openpiv_data

    pair = PAIRS[name]
    first, second = (openpiv_data() / pair.folder / f for f in pair.files)
    (tmp_path / "setup.toml").write_text(f"""
[interface]
mean_height_mm = 10.0

[stack]  # required; the vectors compared do not depend on it
kind = "solid"
index = 1.33

[cameras.vertical]
flat_reference = "{first.name}"
measurement = "{second.name}"
distance_mm = 1000.0
focal_length_mm = 50.0
pixel_pitch_um = 10.0

[piv]
windows_px = [64, 32, 16]
""")
    run = tmp_path / "run"
    assert fslab_main(["import", str(tmp_path / "setup.toml"), "--images", str(first.parent),
                       "-o", str(run), "-q"]) == 0
    assert fslab_main(["reconstruct", str(run), "--method", "fsss", "-q", "--no-figures"]) == 0
    with np.load(run / "recon" / "fsss" / "vectors_vertical.npz") as f:
        return DisplacementField(x_px=f["x_px"], y_px=f["y_px"], u_px=f["u_px"],
                                 v_px=f["v_px"], valid=f["valid"])


def test_test1_imported_from_its_bmp_files_agrees_with_openpiv(tmp_path: Path) -> None:
    """The whole path of a lab's pair: OpenPIV's BMP files through ``fslab import`` and a
    setup's ``[piv] windows_px = [64, 32, 16]`` give the vectors the engine gives on the
    arrays, within the same bar against OpenPIV (the module's docstring)."""
    a, b = read_pair("test1")
    field = run_openpiv(a, b)
    imported = _imported_vectors("test1", tmp_path)
    direct = piv(a, b, settings=fslab_like(field))
    # the same up to float32 round-off: the import reads the 8-bit levels as fractions of
    # 255 (measured: 2.5e-6 px at most)
    np.testing.assert_allclose(imported.u_px, direct.u_px, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(imported.v_px, direct.v_px, atol=1e-4, equal_nan=True)
    row = agreement(imported, field)
    assert row["kept_n"] >= 0.95 * row["n_points"]
    assert row["kept_rms_u_px"] < 0.15 and row["kept_rms_v_px"] < 0.15


@pytest.mark.slow
def test_test4_imported_from_its_tiff_files_agrees_with_openpiv(tmp_path: Path) -> None:
    from fslab.benchmarks.real_pairs import PAIRS, _excluded

    a, b = read_pair("test4")
    field = run_openpiv(a, b)
    imported = _imported_vectors("test4", tmp_path)
    row = agreement(imported, field, _excluded(PAIRS["test4"], imported.x_px, imported.y_px))
    assert row["kept_rms_u_px"] < 0.06 and row["kept_rms_v_px"] < 0.06
