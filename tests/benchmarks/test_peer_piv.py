"""The PIV peer benchmark: fslab, OpenPIV and fluidimage on one pair, scored alike."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fslab.benchmarks import peer_piv
from fslab.cli import main as fslab_main


def test_the_synthetic_pair_scores_every_engine(tmp_path: Path) -> None:
    pytest.importorskip("openpiv")
    pytest.importorskip("fluidimage")
    out = tmp_path / "peer.json"
    assert fslab_main(["bench", "peer", "--size", "192", "--window", "16", "--passes", "2",
                       "--repeat", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    rows = doc["results"]
    assert set(rows) == {"fslab (same passes)", "fslab, one core", "fslab (+1 pass)",
                         "fslab (+refine)", "openpiv windef", "fluidimage"}
    for name, r in rows.items():
        assert r["n_scored"] > 0.8 * r["n_vectors"], name
        # a 3 px wave of 256 px wavelength, 16 px windows: every engine is sub-pixel
        assert 0.0 < r["rms_px"] < 0.5, name
    # the same settings on one core give the same vectors
    assert rows["fslab, one core"]["rms_px"] == rows["fslab (same passes)"]["rms_px"]
    assert doc["ratios"]["fslab (same passes) speed x"] > 0
    assert doc["command"] == ("fslab bench peer --size 192 --window 16 --passes 2 --repeat 1 "
                              f"--json {out}")


def test_a_rendered_pair_is_scored_inside_the_interface_only(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert fslab_main(["render", "plexiglas_wave_orx", "-o", str(run), "--resolution", "128",
                       "--cameras", "vertical", "-q"]) == 0
    a, b, truth = peer_piv.rendered_pair(run, "vertical", "flat_reference", 16)
    assert a.shape == b.shape == (128, 128)
    x, y = np.meshgrid(np.arange(8.0, 120.0, 8.0), np.arange(8.0, 120.0, 8.0))
    u, v = truth(x, y)
    inside = np.isfinite(u)
    # the slab's edge is in view: the windows across it are not scored, the others are
    assert 0.3 < inside.mean() < 1.0 and np.array_equal(inside, np.isfinite(v))
    with pytest.raises(ValueError, match="reference 'calib_z0' is not one of"):
        peer_piv.rendered_pair(run, "vertical", "calib_z0", 16)


@pytest.mark.parametrize("peer", ["openpiv", "fluidimage"])
def test_a_missing_peer_is_one_line_saying_how_to_get_it(
        peer: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A pip user without the peers is told the extra to install, before any work."""
    import sys
    import tomllib

    monkeypatch.setitem(sys.modules, peer, None)  # its import fails as if not installed
    assert fslab_main(["bench", "peer", "--size", "64", "--repeat", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("fslab bench peer: error: ")
    assert f"{peer} is not installed" in err and "pip install 'fslab[peers]'" in err
    assert f"--no-{peer}" in err
    extras = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())[
        "project"]["optional-dependencies"]
    assert any(req.startswith(peer) for req in extras["peers"])  # the extra the hint names
    try:
        import importlib

        importlib.import_module(peer)
    except ImportError as exc:
        assert peer_piv.missing_peer(exc) == (f"{peer} is not installed (the PIV peers: "
                                              "pip install 'fslab[peers]')")


@pytest.mark.slow
def test_compile_time_is_measured_in_fresh_processes() -> None:
    """Two fresh processes with an empty numba cache: the first compiles, the second loads."""
    jit = peer_piv.compile_seconds()
    assert set(jit) == {"compile_s", "cached_s"}
    assert all(np.isfinite(t) and t > 0 for t in jit.values())


def test_paired_times_alternates_the_engines() -> None:
    calls: list[str] = []

    def engine(name: str) -> object:
        return lambda: calls.append(name)

    got = peer_piv.paired_times({"x": engine("x"), "y, one core": engine("y")}, rounds=3)
    assert calls == ["x", "y"] * 4  # one untimed warm-up each, then three rounds in turn
    assert set(got) == {"x", "y, one core"}
    for row in got.values():
        assert 0 < row["seconds"] < 1 and row["cpu_seconds"] >= 0
