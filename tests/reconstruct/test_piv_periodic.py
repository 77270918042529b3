"""PIV over a periodic backdrop: found from the reference, vectors that may have jumped a
whole period flagged, and one line that says so and names the fcd engine.

The pairs are a sinusoidal checkerboard (:mod:`tests.reconstruct._pairs`, 256 px, exact
shifts) of 13.7 px period along its sides (a period the windows are no multiple of, as
on a camera's image: a window of whole periods makes every alias of the correlation equally
high). Its carriers are its diagonals, ``|k| = 2 pi sqrt(2) / 13.7`` rad/px, and it repeats
every 13.7 / sqrt(2) = 9.69 px along them; the FFT finds them to its bin, 2 pi / 256 rad/px,
1/26 of ``|k|`` (hence the 3 % on the period below).
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from fslab.benchmarks import synthetic as syn
from fslab.cli import main
from fslab.reconstruct.periodic import PERIOD_FRACTION, find_periodic_backdrop
from fslab.reconstruct.piv import PeriodicBackdropWarning, PIVQualityError, PIVSettings, piv
from fslab.rundir import load_run
from tests.reconstruct._pairs import pair

PERIOD_PX = 13.7
K = 2 * math.pi / PERIOD_PX


def board(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return 0.5 + 0.25 * (np.cos(K * (x + y)) + np.cos(K * (x - y)))


def shifted(periods: float) -> tuple[np.ndarray, np.ndarray]:
    """The board moved along x by ``periods`` of its period (along its sides)."""
    d = periods * PERIOD_PX
    a, b, _, _ = pair(lambda x, y: (np.full_like(x, d), np.zeros_like(y)), board)
    return a, b


SETTINGS = PIVSettings(window_px=(32, 32))


def test_the_backdrop_and_its_period_are_found() -> None:
    a, _ = shifted(0.0)
    found = find_periodic_backdrop(a)
    assert found is not None
    assert found.period_px == pytest.approx(PERIOD_PX / math.sqrt(2), rel=0.03)
    assert found.checkerboard_period_px == pytest.approx(PERIOD_PX, rel=0.03)
    # the lattice maps each carrier's phase by whole turns: a_i . k_j = 2 pi delta_ij
    dots = np.array(found.carriers_rad_px) @ np.array(found.lattice_px).T
    np.testing.assert_allclose(dots, 2 * math.pi * np.eye(2), atol=1e-9)
    # random dots and a blank image show none
    dots_img, _ = syn.make_pair((256, 256), lambda x, y: (0 * x, 0 * y),
                                rng=np.random.default_rng(3), density=0.06, sigma_px=0.9,
                                max_displacement_px=1.0)
    assert find_periodic_backdrop(dots_img) is None
    assert find_periodic_backdrop(np.zeros((64, 64))) is None


def test_a_tenth_of_a_period_works_without_a_word() -> None:
    a, b = shifted(0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = piv(a, b, settings=SETTINGS)
    # an exact shift of a smooth pattern: deformation PIV's random error, 0.02 px
    # (tests/reconstruct/test_piv.py)
    assert np.nanmax(np.abs(res.u_px - 0.1 * PERIOD_PX)) < 0.02
    assert np.nanmax(np.abs(res.v_px)) < 0.02
    assert res.periodic is not None and res.period_jump is not None
    assert not res.period_jump.any() and res.warnings == ()
    assert "period_jump" in res.quality_fields()


def test_six_tenths_of_a_period_is_flagged_and_warned() -> None:
    """The field comes back a period off, at -0.4 of one, and every usual check passes:
    only the flag says it (0.4 > the quarter period)."""
    a, b = shifted(0.6)
    with pytest.warns(PeriodicBackdropWarning) as caught:
        res = piv(a, b, settings=SETTINGS)
    assert np.nanmedian(res.u_px) == pytest.approx(-0.4 * PERIOD_PX, abs=0.05)  # the alias
    assert res.valid.all()  # the median test sees a smooth field
    assert res.period_jump is not None and res.period_jump.all()
    msg = str(caught[0].message)
    assert msg == res.warnings[0] and "\n" not in msg
    assert "periodic backdrop (repeating every 9." in msg and "--engine fcd" in msg
    assert f"{res.period_jump.sum()} of {res.u_px.size} vectors (100 %)" in msg
    with pytest.raises(PIVQualityError, match=r"periodic backdrop .*--engine fcd"):
        piv(a, b, settings=PIVSettings(window_px=(32, 32), periodic_check="raise"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        off = piv(a, b, settings=PIVSettings(window_px=(32, 32), periodic_check="off"))
    assert off.periodic is None and off.period_jump is None
    np.testing.assert_array_equal(off.u_px, res.u_px)  # the check changes no vector


def test_the_flag_is_the_quarter_period_along_a_carrier() -> None:
    a, _ = shifted(0.0)
    found = find_periodic_backdrop(a)
    assert found is not None
    (kx, ky), _ = found.carriers_rad_px
    along = np.array([kx, ky]) / math.hypot(kx, ky)
    step = 2 * math.pi / math.hypot(kx, ky)  # one period along this carrier (px)
    d = np.array([0.9, 1.1]) * PERIOD_FRACTION * step
    flags = found.may_have_jumped(d * along[0], d * along[1])
    assert flags.tolist() == [False, True]
    assert not found.may_have_jumped(np.nan, np.nan)


def test_a_pair_that_does_not_correlate_names_the_periodic_backdrop() -> None:
    """A measurement of another board (half the period): the usual refusal, with the
    reference's periodic backdrop and the fcd engine named."""
    a, _ = shifted(0.0)
    yy, xx = np.mgrid[0:256, 0:256]
    b = 0.5 + 0.25 * np.cos(2 * K * xx + 0.3) * np.cos(2 * K * yy)
    with pytest.raises(PIVQualityError) as err:
        piv(a, b, settings=SETTINGS)
    msg = str(err.value)
    assert msg.startswith("image pair does not correlate")
    assert "the reference shows a periodic backdrop" in msg and "--engine fcd" in msg


@pytest.fixture(scope="module")
def checkerboard_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped OrX checkerboard scene at 256 px (0.41 mm/px) with 4 mm squares' period
    (9.7 px): FS-SS's largest displacement, 1.03 mm, is 0.26 of it along a carrier."""
    out = tmp_path_factory.mktemp("periodic") / "run"
    assert main(["render", "plexiglas_wave_orx_checkerboard", "-o", str(out), "--resolution",
                 "256", "--cameras", "vertical", "--images", "flat_reference", "measurement",
                 "--spp", "4", "--set", "pattern.period_mm=4.0", "-q"]) == 0
    return out


def test_a_rendered_run_records_and_prints_the_warning_once(
        checkerboard_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    capsys.readouterr()
    assert main(["reconstruct", str(checkerboard_run), "--engine", "piv", "-q",
                 "--no-figures"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    said = [line for line in err if "periodic backdrop" in line]
    assert len(said) == 1 and said[0].startswith(
        "fslab reconstruct: warning: PIV: the reference shows a periodic backdrop")
    assert not any("PeriodicBackdropWarning" in line for line in err)  # not printed by Python
    result = load_run(checkerboard_run).result("fsss")
    assert said[0].split("warning: ", 1)[1] in result.warnings
    vec = np.load(checkerboard_run / "recon" / "fsss" / "vectors_vertical.npz")
    assert vec["period_jump"].any()
