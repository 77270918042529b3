"""Every request is sized before it is done: sweeps, images, target planes, meshes.

Nothing here allocates a large array: huge sweeps are given by their axes' lengths,
huge images by tiny files whose headers declare them (a tiled TIFF of a few
zstd-compressed tiles, a PNG whose IHDR says 40000 x 40000), and the decoders are
replaced by ones that fail the test if they are ever reached.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from fslab.benchmarks.sweep import spec_from_dict
from fslab.limits import LIMITS, check_size, limit, show_bytes
from fslab.rundir import read_image, read_stored_image, read_stored_pages
from fslab.rundir.imageio import read_exr, write_exr
from fslab.sections import CalibrationSetup


def test_limits_default_and_raise_through_the_environment(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    monkeypatch.delenv("FSLAB_MAX_CASES", raising=False)
    assert limit("FSLAB_MAX_CASES") == LIMITS["FSLAB_MAX_CASES"].default
    monkeypatch.setenv("FSLAB_MAX_CASES", "2_000_000")
    assert limit("FSLAB_MAX_CASES") == 2_000_000
    for bad in ("0", "-3", "many", "1.5"):
        monkeypatch.setenv("FSLAB_MAX_CASES", bad)
        with pytest.raises(ValueError, match=rf"^FSLAB_MAX_CASES='{bad}' is invalid: must be "
                                             "a whole number > 0$"):
            limit("FSLAB_MAX_CASES")


def test_a_size_above_its_limit_is_one_line_with_the_size(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", "1024")
    assert check_size("x", 1024, "FSLAB_MAX_IMAGE_BYTES") == 1024
    with pytest.raises(ValueError) as info:
        check_size("a.tif", 80_000_000_000, "FSLAB_MAX_IMAGE_BYTES")
    assert str(info.value) == ("a.tif: 74.5 GiB, above the limit of 1 KiB (raise it with "
                               "FSLAB_MAX_IMAGE_BYTES)")
    assert show_bytes(512) == "512 B"


# --------------------------------------------------------------------------- sweeps


def _grid(n_axes: int, n_values: int) -> dict[str, object]:
    return {"sweep": {"name": "big", "scene": "plexiglas_wave_orx"},
            "axis": [{"name": f"a{k}", "values": list(range(n_values)),
                      "set": [f"interface.amplitude_mm={{0.1 + 0 * a{k}}}"]}
                     for k in range(n_axes)]}


@pytest.mark.parametrize("n_axes, n_values, shown", [(6, 10, "1000000 cases"),
                                                     (20, 10, "1e+20 cases")])
def test_a_huge_grid_is_refused_from_its_axes_lengths(n_axes: int, n_values: int,
                                                      shown: str) -> None:
    with pytest.raises(ValueError) as info:
        spec_from_dict(_grid(n_axes, n_values), source="big.toml")
    msg = str(info.value)
    assert msg.startswith("big.toml: sweep big (grid over a0, ") and "\n" not in msg
    assert f"{shown}, above the limit of 100000 (raise it with FSLAB_MAX_CASES)" in msg


def test_the_case_limit_can_be_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FSLAB_MAX_CASES", "1000000")
    assert spec_from_dict(_grid(6, 10)).n_planned == 10**6  # sized, never expanded


def test_a_huge_linspace_is_refused_before_it_is_built() -> None:
    data = {"sweep": {"name": "big", "scene": "plexiglas_wave_orx"},
            "axis": [{"field": "interface.amplitude_mm", "linspace": [0.1, 0.2, 10**9]}]}
    with pytest.raises(ValueError, match=r"linspace=\[0\.1, 0\.2, 1000000000\]: 1e\+09 "
                                         r"values, above the limit of 100000"):
        spec_from_dict(data)


def test_huge_random_and_one_at_a_time_sweeps_are_refused() -> None:
    random = {"sweep": {"name": "r", "scene": "plexiglas_wave_orx", "sampling": "random",
                        "n_cases": 10**7},
              "axis": [{"field": "interface.amplitude_mm", "range": [0.1, 0.2]}]}
    with pytest.raises(ValueError, match="10000000 cases, above the limit"):
        spec_from_dict(random)
    oat = {"sweep": {"name": "o", "scene": "plexiglas_wave_orx", "sampling": "one_at_a_time"},
           "axis": [{"field": "interface.amplitude_mm", "linspace": [0.1, 0.2, 60000],
                     "baseline": 0.1},
                    {"field": "interface.wavelength_mm", "linspace": [10, 20, 60000],
                     "baseline": 10}]}
    with pytest.raises(ValueError, match="119999 cases, above the limit"):
        spec_from_dict(oat)


def test_cli_dry_run_of_a_huge_grid_exits_2_at_once(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main

    axes = "".join(f'[[axis]]\nname = "a{k}"\nvalues = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n'
                   f'set = ["interface.amplitude_mm={{0.01 * a{k}}}"]\n' for k in range(20))
    spec = tmp_path / "big.toml"
    spec.write_text('[sweep]\nname = "big"\nscene = "plexiglas_wave_orx"\n' + axes)
    assert main(["sweep", str(spec), "--dry-run", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab sweep: error:") and "1e+20 cases" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "o").exists()


# --------------------------------------------------------------------------- images


@pytest.fixture
def no_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if a decoder is reached: the size must be refused from the header."""
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the image was decoded")

    monkeypatch.setattr(tifffile.TiffPage, "asarray", refuse)
    monkeypatch.setattr(tifffile.TiffPageSeries, "asarray", refuse)
    monkeypatch.setattr(cv2, "imread", refuse)


def _huge_tiff(path: Path, shape: tuple[int, int], pages: int = 1) -> Path:
    """A tiled zstd TIFF declaring ``shape``: its tiles of zeros compressed once (a few kB)."""
    import imagecodecs

    tile = (4096, 4096)
    chunk = imagecodecs.zstd_encode(np.zeros(tile, np.uint16).tobytes(), level=19)
    n = -(-shape[0] // tile[0]) * -(-shape[1] // tile[1])
    with tifffile.TiffWriter(path) as tif:
        for _ in range(pages):
            tif.write((chunk for _ in range(n)), shape=shape, dtype=np.uint16, tile=tile,
                      compression="zstd")
    assert path.stat().st_size < 2_000_000
    return path


def test_a_small_tiff_declaring_a_huge_image_is_refused_undecoded(
        tmp_path: Path, no_decoding: None) -> None:
    path = _huge_tiff(tmp_path / "huge.tif", (40000, 40000))
    for read in (read_image, read_stored_image, read_stored_pages):
        with pytest.raises(ValueError) as info:
            read(path)
        assert str(info.value) == (f"{path}: a 40000 x 40000 uint16 image: 2.98 GiB, above "
                                   "the limit of 2 GiB (raise it with FSLAB_MAX_IMAGE_BYTES)")


def test_the_pages_of_a_film_are_sized_together(tmp_path: Path, no_decoding: None,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    path = _huge_tiff(tmp_path / "film.tif", (8192, 8192), pages=20)  # 128 MiB a page
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", str(1 << 30))
    with pytest.raises(ValueError, match=r"film\.tif: 20 pages: 2\.5 GiB, above the limit "
                                         r"of 1 GiB"):
        read_stored_pages(path)


def _png_declaring(path: Path, width: int, height: int) -> Path:
    """A valid 4 x 4 PNG whose IHDR is rewritten to declare ``width`` x ``height``."""
    cv2.imwrite(str(path), np.zeros((4, 4), np.uint16))
    data = bytearray(path.read_bytes())
    ihdr = data.index(b"IHDR")
    data[ihdr + 4:ihdr + 12] = struct.pack(">II", width, height)
    data[ihdr + 17:ihdr + 21] = struct.pack(">I", zlib.crc32(bytes(data[ihdr:ihdr + 17])))
    path.write_bytes(bytes(data))
    return path


def test_a_png_declaring_a_huge_image_is_refused_undecoded(tmp_path: Path,
                                                           no_decoding: None) -> None:
    path = _png_declaring(tmp_path / "huge.png", 40000, 40000)
    with pytest.raises(ValueError, match=r"huge\.png: a 40000 x 40000 uint16 image: 2\.98 GiB, "
                                         r"above the limit of 2 GiB"):
        read_stored_image(path)


@pytest.mark.parametrize("suffix", [".bmp", ".jpg", ".png", ".tif"])
def test_each_format_is_sized_from_its_header(tmp_path: Path, suffix: str,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / f"a{suffix}"
    img = np.zeros((40, 50, 3), np.uint8)
    if suffix == ".tif":
        tifffile.imwrite(path, img)
    else:
        cv2.imwrite(str(path), img)
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", str(img.nbytes))
    assert read_stored_image(path).pixels.shape == img.shape  # exactly at the limit: read
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", str(img.nbytes - 1))
    with pytest.raises(ValueError, match=rf"a{suffix}: a 40 x 50 x 3 uint8 image: 5.86 KiB, "
                                         "above the limit"):
        read_stored_image(path)


def test_an_exr_is_sized_from_its_header(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                         ) -> None:
    path = tmp_path / "a.exr"
    write_exr(path, np.zeros((40, 50), np.float32))
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", str(40 * 50 * 4))
    assert read_exr(path).shape == (40, 50)
    monkeypatch.setenv("FSLAB_MAX_IMAGE_BYTES", str(40 * 50 * 4 - 1))
    with pytest.raises(ValueError, match=r"a\.exr: a 40 x 50 x 1 float32 image"):
        read_exr(path)


# --------------------------------------------------------------------------- scenes


def test_a_million_target_planes_are_refused_before_any_is_checked() -> None:
    with pytest.raises(ValueError) as info:
        CalibrationSetup(planes_mm=tuple(range(10**6)))
    assert str(info.value) == ("calibration.planes_mm: 1000000 target planes, above the limit "
                               "of 100 (raise it with FSLAB_MAX_TARGETS)")
    assert CalibrationSetup(planes_mm=tuple(range(100))).plane_heights_mm[-1] == 99.0


def test_mesh_samples_are_sized_before_the_mesh_is_read(tmp_path: Path) -> None:
    from fslab.render.surfaces import surface_from_config

    with pytest.raises(ValueError) as info:
        surface_from_config("mesh", path=str(tmp_path / "absent.stl"),
                            extent_mm=[-10, 10, -10, 10], samples=[100000, 100000])
    assert str(info.value) == ("MeshSurface.samples=[100000, 100000]: 224 GiB, above the limit "
                               "of 4 GiB (raise it with FSLAB_MAX_MESH_BYTES)")


def test_the_slab_grid_is_sized_before_it_is_built(monkeypatch: pytest.MonkeyPatch) -> None:
    from fslab.render.mesh import BYTES_PER_VERTEX, MAX_VERTICES_PER_SIDE, grid_shape, mesh_bytes
    from fslab.render.surfaces import surface_from_config

    cosine = surface_from_config("cosine", amplitude_mm=0.5, wavelength_mm=20,
                                 mean_height_mm=10)
    # the renderer's largest grid fits the default limit
    biggest = mesh_bytes(MAX_VERTICES_PER_SIDE, MAX_VERTICES_PER_SIDE)
    assert biggest <= limit("FSLAB_MAX_MESH_BYTES")
    assert grid_shape(cosine, spacing_mm=1.0) == (101, 101)
    monkeypatch.setenv("FSLAB_MAX_MESH_BYTES", str(101 * 101 * BYTES_PER_VERTEX - 1))
    with pytest.raises(ValueError, match=r"build_slab: spacing_mm=1 mm: a 101 × 101 vertex "
                                         r"grid: 1\.4 MiB, above the limit"):
        grid_shape(cosine, spacing_mm=1.0)


def test_a_height_map_is_sized_from_its_header(tmp_path: Path) -> None:
    from numpy.lib.format import open_memmap

    from fslab.render.surfaces import surface_from_config

    path = tmp_path / "huge.npy"
    del_me = open_memmap(path, mode="w+", dtype=np.float32, shape=(40000, 40000))  # sparse
    del del_me
    with pytest.raises(ValueError) as info:
        surface_from_config("heightmap", path=str(path), extent_mm=[-10, 10, -10, 10])
    assert str(info.value) == (f"HeightMap.path={str(path)!r}: a 40000 x 40000 height array: "
                               "11.9 GiB, above the limit of 2 GiB (raise it with "
                               "FSLAB_MAX_IMAGE_BYTES)")
