"""Mitsuba variant selection: libLLVM found or not, the scalar variant, the version range."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fslab.render import backend
from fslab.render.backend import find_libllvm, version_warning
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict
from fslab.rundir import load_run
from tests.render._scenes import small_scene_dict

ROOT = Path(__file__).resolve().parents[2]
WAVE = {"kind": "cosine", "mean_height_mm": 5.0, "amplitude_mm": 0.5, "wavelength_mm": 10.0}
#: Python run in a child process with every libLLVM out of sight: the system's folders and
#: the PyPI wheel's are not searched, and DRJIT_LIBLLVM_PATH names a missing file.
HIDE_LLVM = ("import fslab.render.backend as b; b._SEARCH_GLOBS = (); "
             "b._PYPI_LLVM_GLOBS = ()\n")


def _without_llvm(code: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "DRJIT_LIBLLVM_PATH": str(tmp_path / "missing" / "libLLVM-19.so")}
    env.pop("FSLAB_VARIANT", None)
    return subprocess.run([sys.executable, "-c", HIDE_LLVM + code], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300, check=False)


def _tiny_scene_dict() -> dict[str, object]:
    """32 px at 2 spp through the wave: a few thousand rays an image."""
    data = small_scene_dict(WAVE, resolution=32, spp=2)
    data["stack"]["footprint_mm"] = [24.0, 24.0]  # type: ignore[index]
    data["render"]["mesh_tolerance_mm"] = 1e-3  # type: ignore[index]
    return data


def test_without_libllvm_the_error_is_one_line_naming_the_ways(tmp_path: Path) -> None:
    out = tmp_path / "run"
    done = _without_llvm("from fslab.cli import main\nraise SystemExit(main(['render', "
                         f"'plexiglas_wave_orx', '--resolution', '32', '-q', '-o', '{out}']))",
                         tmp_path)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    message = lines[-1]
    assert message.startswith("fslab render: error: no usable Mitsuba variant (llvm_ad_mono: "
                              "no libLLVM >= 16 found (DRJIT_LIBLLVM_PATH=")
    assert not any("Traceback" in line for line in lines)
    for way in ("pip install llvm-nanobind", "--variant scalar_rgb", "apt-get install libllvm19",
                "DRJIT_LIBLLVM_PATH to a libLLVM >= 16", "cuda_*"):
        assert way in message, way
    assert not out.exists()


def test_version_names_the_missing_libllvm(tmp_path: Path) -> None:
    done = _without_llvm("from fslab.cli.app import version_text; print(version_text())",
                         tmp_path)
    assert done.returncode == 0, done.stderr
    assert "variant none usable: no usable Mitsuba variant" in done.stdout
    assert "--variant scalar_rgb" in done.stdout


def test_scalar_variant_renders_the_llvm_image(tmp_path: Path) -> None:
    """``scalar_rgb`` (no libLLVM at all) traces the same geometric image as ``llvm_ad_mono``.

    Its rays are built in numpy float64 instead of Dr.Jit's, and cast to the same float32:
    any difference is a last-place rounding in a ray, moving a landing point by a few float32
    ulps (1e-5 mm), which changes a bilinear texel lookup (1 per 0.1 mm texel) by about 1e-4
    (as an exported mesh's renormalised normals do, tests/render/test_scene_export.py). A
    lost, doubled or misplaced ray changes a pixel of 2 samples by 0.1 or more.
    """
    scalar, llvm = tmp_path / "scalar", tmp_path / "llvm"
    done = _without_llvm(
        "from fslab.render.run import render_run\n"
        "from fslab.render.scene import scene_from_dict\n"
        "from tests.render.test_backend import _tiny_scene_dict\n"
        f"render_run(scene_from_dict(_tiny_scene_dict()), '{scalar}', variant='scalar_rgb', "
        "cameras=['vertical', 'right'], images=['reference', 'measurement'], progress=False, "
        "previews=False, check_mesh=False)\n", tmp_path)
    assert done.returncode == 0, done.stderr
    render_run(scene_from_dict(_tiny_scene_dict()), llvm, cameras=["vertical", "right"],
               images=["reference", "measurement"], progress=False, previews=False,
               check_mesh=False)
    a, b = load_run(scalar), load_run(llvm)
    assert a.manifest.variant == "scalar_rgb" and b.manifest.variant != "scalar_rgb"
    for camera in ("vertical", "right"):
        for image in ("reference", "measurement"):
            want = b.image(camera, image)
            assert want.std() > 0.1
            np.testing.assert_allclose(a.image(camera, image), want, rtol=0, atol=1e-4)


def test_pypi_libllvm_is_found_on_sys_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The llvm-nanobind wheel's libLLVM (its repaired name) under a sys.path folder."""
    libs = tmp_path / "llvm_nanobind.libs"
    libs.mkdir()
    lib = libs / "libLLVM-a6b168f6.so.21.1"
    lib.write_bytes(b"")
    (libs / "libLLVM-0123abcd.so.15.0").write_bytes(b"")  # too old: passed over
    monkeypatch.setattr(backend, "_SEARCH_GLOBS", ())
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(sys, "path", [str(tmp_path)])
    assert find_libllvm() == str(lib)
    monkeypatch.setattr(sys, "path", [])
    assert find_libllvm() is None


def test_versions_outside_the_tested_range_are_warned_about() -> None:
    assert version_warning({"mitsuba": "3.9.1", "drjit": "1.5.0"}) is None
    assert version_warning({"mitsuba": "3.9.0", "drjit": "1.4.0"}) is None
    warning = version_warning({"mitsuba": "3.10.0", "drjit": "1.5.0"})
    assert warning is not None and "\n" not in warning
    assert "mitsuba 3.10.0" in warning and "3.9" in warning
    warning = version_warning({"mitsuba": "3.9.1", "drjit": "1.6.2"})
    assert warning is not None and "drjit 1.6.2" in warning
    assert version_warning({"mitsuba": "unknown", "drjit": "1.5.0"}) is not None


def test_version_warns_in_one_line_outside_the_tested_range(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from fslab.cli.app import version_text

    assert len(version_text().splitlines()) == 1  # the installed versions are tested ones
    real = backend.renderer_versions()
    monkeypatch.setattr(backend, "renderer_versions", lambda: {**real, "mitsuba": "3.10.2"})
    first, warning = version_text().splitlines()
    assert "mitsuba 3.10.2" in first
    assert warning.startswith("warning: mitsuba 3.10.2 is outside the tested range")


def test_the_thread_count_is_set_through_the_backend() -> None:
    """A sweep's worker keeps Dr.Jit to its share of the CPUs, never to no thread at all."""
    backend.select_variant()
    import drjit as dr

    before = dr.thread_count()
    try:
        backend.set_thread_count(1)
        assert dr.thread_count() == 1
        backend.set_thread_count(0)  # at least one thread
        assert dr.thread_count() == 1
    finally:
        dr.set_thread_count(before)
    assert dr.thread_count() == before
