"""Exports of a reconstruction, each read back by the library its users read it with."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.exports import load_reconstruction
from fslab.rundir import HeightMaps, VectorField
from tests.fslab.test_cli import SMALL


@pytest.fixture(scope="module")
def reconstructed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("exports") / "run"
    assert main(["render", "plexiglas_wave_ory", "-o", str(run), *SMALL, "--cameras",
                 "vertical", "--images", "flat_reference", "measurement"]) == 0
    assert main(["reconstruct", str(run), "--method", "fsss", "--window", "12x12", "-q",
                 "--no-figures"]) == 0
    return run


@pytest.fixture(scope="module")
def exported(reconstructed: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exported")
    assert main(["export", str(reconstructed), "--method", "fsss", "-o", str(out)]) == 0
    return out


def _vectors(run: Path) -> VectorField:
    return VectorField.read(run / "recon" / "fsss", "vertical")


def test_text_columns_are_openpivs_own(reconstructed: Path, exported: Path,
                                       tmp_path: Path) -> None:
    from openpiv.tools import save, transform_coordinates

    vf = _vectors(reconstructed)
    assert vf.masked is not None
    xx, yy = np.meshgrid(vf.x_px + 0.5, vf.y_px + 0.5)  # OpenPIV's window centres
    ok = vf.valid & np.isfinite(vf.u_px)
    replaced = np.asarray(vf.fields["replaced"], dtype=bool) & ~ok & np.isfinite(vf.u_px)
    keep = (ok | replaced) & ~vf.masked
    theirs = tmp_path / "openpiv.txt"
    save(theirs, *transform_coordinates(xx, yy, np.where(keep, vf.u_px, 0.0),
                                        np.where(keep, vf.v_px, 0.0)),
         np.where(ok, 0, np.where(replaced, 2, 1)), vf.masked.astype(int))
    ours = exported / "fsss_vectors_vertical.txt"
    # OpenPIV's file, and two comment lines: the frame, and which plane the heights'
    # grid is on
    lines = ours.read_text().splitlines(keepends=True)
    assert lines[2] == ("# heights of this reconstruction: x_mm, y_mm on the interface "
                        "plane; these vectors: image pixels\n")
    assert lines[:1] + lines[3:] == theirs.read_text().replace(
        "-0.0000e+00", "0.0000e+00").splitlines(keepends=True)
    table = np.loadtxt(ours)  # how OpenPIV's own display_vector_field reads it
    assert table.shape == (ok.size, 6)
    # %.4e keeps 5 significant digits: 1e-4 relative of the largest value
    np.testing.assert_allclose(table[keep.ravel(), 2], vf.u_px[keep],
                               atol=1e-4 * np.abs(vf.u_px[ok]).max())


def test_mat_file_reads_back_in_scipy(reconstructed: Path, exported: Path) -> None:
    from scipy.io import loadmat

    m = loadmat(exported / "fsss.mat", squeeze_me=True, struct_as_record=False)
    hm = HeightMaps.read(reconstructed / "recon" / "fsss")
    np.testing.assert_array_equal(m["x_mm"], hm.x_mm)
    np.testing.assert_array_equal(m["elevation_fsss_mm"], hm.elevation_mm["fsss"])
    np.testing.assert_array_equal(m["true_mm"], hm.true_mm)
    vf = _vectors(reconstructed)
    np.testing.assert_array_equal(m["fslab_vertical"].u_px, vf.u_px)
    assert m["method"] == "fsss" and m["scene"] == "plexiglas_wave_ory"
    assert m["grid_plane"] == "interface"  # FS-SS with its finite-amplitude correction


def test_netcdf_reads_back_in_xarray_with_units(reconstructed: Path, exported: Path) -> None:
    import xarray as xr

    rec = load_reconstruction(reconstructed / "recon" / "fsss", "fsss", "plexiglas_wave_ory")
    with xr.open_dataset(exported / "fsss.nc", engine="scipy") as ds:
        np.testing.assert_array_equal(ds["elevation_fsss"].values,
                                      rec.heights.elevation_mm["fsss"])
        assert ds["elevation_fsss"].attrs["units"] == "mm"
        assert ds["x"].attrs["units"] == "mm" and ds["x_vertical"].attrs["units"] == "px"
        np.testing.assert_array_equal(ds["u_vertical"].values, rec.vectors[0].u_px)
        np.testing.assert_array_equal(ds["valid_vertical"].values.astype(bool),
                                      rec.vectors[0].valid)
        assert ds.attrs["method"] == "fsss" and ds.attrs["grid_plane"] == "interface"
        assert "grid_plane" not in ds.data_vars


def test_export_without_a_reconstruction_is_one_line(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["export", str(reconstructed), "--method", "stereo", "-o", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "run `fslab reconstruct` first" in err
    assert not (tmp_path / "o").exists()
