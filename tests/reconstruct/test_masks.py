"""Mask files in either sense: the pixels to correlate (keep) or those left out (exclude,
OpenPIV's and PIVlab's), said explicitly, and a warning when a mask may be inverted."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from fslab.labsetup import CameraEntry
from fslab.reconstruct.runinputs import (
    NEGLIGIBLE_EXCLUDED_PCT,
    SUSPECT_MASK_PCT,
    check_mask_cameras,
    mask_file,
    suspect_mask,
)

SHAPE = (64, 80)


def _write(path: Path, marked: np.ndarray) -> Path:
    cv2.imwrite(str(path), np.where(marked, 255, 0).astype(np.uint8))
    return path


def test_a_mask_file_is_read_in_the_sense_given(tmp_path: Path) -> None:
    marked = np.zeros(SHAPE, dtype=bool)
    marked[:, :20] = True  # a quarter of the columns
    path = _write(tmp_path / "m.png", marked)
    keep = mask_file(path, SHAPE, "--mask vertical", sense="keep")
    exclude = mask_file(path, SHAPE, "--mask vertical", sense="exclude")
    assert np.array_equal(keep, marked) and np.array_equal(exclude, ~marked)
    with pytest.raises(ValueError, match="mask sense='both' is invalid"):
        mask_file(path, SHAPE, "--mask vertical", sense="both")


def test_an_exclude_mask_that_leaves_out_every_pixel_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "all.png", np.ones(SHAPE, dtype=bool))
    with pytest.raises(ValueError, match=r"--mask vertical=all.png \(exclude\) masks every"):
        mask_file(path, SHAPE, "--mask vertical=all.png", sense="exclude")


@pytest.mark.parametrize("kept_pct, warned", [
    (1.0, True),     # a small feature read in the wrong sense: it alone is kept
    (SUSPECT_MASK_PCT + 1, False),
    (50.0, False),
    (100 - NEGLIGIBLE_EXCLUDED_PCT - 1, False),  # a reflection of a few per cent left out
    (99.9, True),    # leaves out a speck: likely a tiny region of interest, inverted
    (100.0, True),
])
def test_a_mask_that_keeps_almost_nothing_or_almost_everything_is_warned(
        kept_pct: float, warned: bool) -> None:
    mask = np.zeros(10_000, dtype=bool)
    mask[:round(kept_pct * 100)] = True
    notes = suspect_mask(mask.reshape(100, 100), "--mask vertical=m.png", "exclude")
    assert bool(notes) == warned
    if warned:
        assert len(notes) == 1 and "\n" not in notes[0]
        assert "--mask vertical=m.png: read as exclude" in notes[0]
        assert f"({kept_pct:.1f} %)" in notes[0] and "mask sense keep" in notes[0]


def test_a_mask_of_a_camera_the_run_lacks_or_the_method_ignores_is_refused() -> None:
    existing = ("vertical", "left", "right")
    with pytest.raises(ValueError, match=re.escape("--mask vertcal=m.png: the run has no "
                                                   "camera 'vertcal'; its cameras: vertical, "
                                                   "left, right")):
        check_mask_cameras({"vertcal": "m.png"}, ("vertical",), existing, "--mask")
    with pytest.raises(ValueError, match=re.escape("--mask left=m.png: the method does not "
                                                   "use camera 'left' (it uses vertical)")):
        check_mask_cameras({"left": "m.png"}, ("vertical",), existing, "--mask")
    check_mask_cameras({"vertical": "m.png"}, ("vertical",), existing, "--mask")


def test_a_setup_mask_says_its_sense() -> None:
    base = {"name": "vertical", "measurement": "m.tif", "flat_reference": "f.tif"}
    with pytest.raises(ValueError, match=re.escape('cameras.vertical.mask: give '
                                                   'cameras.vertical.mask_sense = "keep"')):
        CameraEntry(**base, mask="mask.png")
    with pytest.raises(ValueError, match=re.escape("cameras.vertical.mask_sense='in' is "
                                                   "invalid")):
        CameraEntry(**base, mask="mask.png", mask_sense="in")
    with pytest.raises(ValueError, match=re.escape("cameras.vertical.mask_sense='keep': it "
                                                   "says how to read cameras.vertical.mask, "
                                                   "which is not given")):
        CameraEntry(**base, mask_sense="keep")
    assert CameraEntry(**base, mask="mask.png", mask_sense="exclude").mask_sense == "exclude"
