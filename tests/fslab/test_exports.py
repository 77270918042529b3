"""Exports of a reconstruction, each read back by the library its users read it with."""

from __future__ import annotations

import os
import shutil
import subprocess
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab import __version__
from fslab.cli import main
from fslab.exports import Reconstruction, export, load_reconstruction, netcdf
from fslab.rundir import HeightMaps, HeightSeries, VectorField
from fslab.rundir.outfolder import OUTPUT_MARKER as MARKER
from tests.fslab.test_cli import SMALL


def cf_failures(path: Path) -> dict[str, int]:
    """What the CF checker (``cf:1.8``) reports as failed, at every priority: the check's
    name and its weight (3 high: CF's requirements, 2 medium: its recommendations, 1 low).

    The tests require all three levels (one documented exception, the time series'
    dimension order), not only the requirements: any regression shows.
    """
    from compliance_checker.runner import CheckSuite

    suite = CheckSuite()
    with warnings.catch_warnings():  # its IOOS SOS checkers, not the CF one, are deprecated
        warnings.simplefilter("ignore", DeprecationWarning)
        suite.load_all_available_checkers()
    ds = suite.load_dataset(str(path))
    try:
        groups, errors = suite.run_all(ds, ["cf:1.8"], [])["cf:1.8"]
    finally:
        ds.close()
    assert not errors, errors  # a check that crashed is not a pass
    failed = {}
    for g in groups:
        passed, total = g.value if isinstance(g.value, tuple) else (int(bool(g.value)), 1)
        if passed < total:
            failed[g.name] = g.weight
    return failed


def vtk_grid(path: Path, time_s: float | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    """ParaView's NetCDF CF reader (``vtkNetCDFCFReader``) with its defaults: the grid and
    its point arrays, each as (ny, nx)."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkNetCDFCFReader()
    reader.SetFileName(str(path))
    warn = vtk.vtkObject.GetGlobalWarningDisplay()
    vtk.vtkObject.GlobalWarningDisplayOff()  # it names each variable of the camera grids
    try:
        if time_s is None:
            reader.Update()
        else:
            reader.UpdateTimeStep(time_s)
    finally:
        vtk.vtkObject.SetGlobalWarningDisplay(warn)
    grid = reader.GetOutput()
    nx, ny, _ = grid.GetDimensions()
    pd = grid.GetPointData()
    arrays = {pd.GetArrayName(i): vtk_to_numpy(pd.GetArray(i)).reshape(ny, nx)
              for i in range(pd.GetNumberOfArrays())}
    return grid, arrays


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
        assert ds["x"].attrs["units"] == "mm" and ds["x_vertical"].attrs["units"] == "1"
        assert "image pixels" in ds["x_vertical"].attrs["long_name"]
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


def test_netcdf_passes_the_cf_checker(exported: Path) -> None:
    assert cf_failures(exported / "fsss.nc") == {}


def test_netcdf_attributes_for_cf_readers(exported: Path) -> None:
    import xarray as xr

    with xr.open_dataset(exported / "fsss.nc", engine="scipy", mask_and_scale=False) as ds:
        assert ds.attrs["Conventions"] == "CF-1.8"
        assert ds.attrs["title"] and __version__ in ds.attrs["source"]
        # history: when, fslab's version, and the command (the fixture's -o folder)
        assert f"fslab {__version__}" in ds.attrs["history"]
        assert f"-o {exported}" in ds.attrs["history"]
        assert "x, y are on the interface plane" in ds.attrs["comment"]
        for name, var in ds.variables.items():
            assert var.dtype.kind != "U" and var.dtype.kind != "S", name  # no strings
            if name in ds.coords:
                assert "_FillValue" not in var.attrs, name
            assert var.attrs.get("units") != "px", name  # not a udunits unit
        assert np.isnan(ds["elevation_fsss"].attrs["_FillValue"])
        assert ds["valid_vertical"].attrs["flag_meanings"] == "invalid valid"


def test_paraview_reader_shows_the_heights_on_the_grid(reconstructed: Path,
                                                       exported: Path) -> None:
    hm = HeightMaps.read(reconstructed / "recon" / "fsss")
    grid, arrays = vtk_grid(exported / "fsss.nc")
    assert grid.IsA("vtkImageData")  # the grid is uniform: x_mm, y_mm's steps
    assert grid.GetDimensions() == (hm.x_mm.size, hm.y_mm.size, 1)
    np.testing.assert_allclose(grid.GetSpacing()[:2],
                               (np.diff(hm.x_mm).mean(), np.diff(hm.y_mm).mean()), rtol=1e-9)
    np.testing.assert_allclose(grid.GetOrigin()[:2], (hm.x_mm[0], hm.y_mm[0]), rtol=1e-9)
    np.testing.assert_array_equal(arrays["elevation_fsss"], hm.elevation_mm["fsss"])
    np.testing.assert_array_equal(arrays["elevation_true"], hm.true_mm)


def _rec_with_components() -> Reconstruction:
    """A stereo-like reconstruction, synthetic: a per-vector map with a trailing axis of 2."""
    rng = np.random.default_rng(1)
    ny, nx, my, mx = 4, 5, 3, 6
    hm = HeightMaps(x_mm=np.linspace(-2, 2, nx), y_mm=np.linspace(-1, 2, ny),
                    elevation_mm={"exact": rng.normal(size=(ny, nx))},
                    fields={"mask": np.ones((ny, nx), bool), "grid_plane": np.array("interface")})
    vf = VectorField(camera="left", x_px=np.arange(mx) * 8.0, y_px=np.arange(my) * 8.0,
                     u_px=rng.normal(size=(my, mx)), v_px=rng.normal(size=(my, mx)),
                     valid=rng.random((my, mx)) > 0.2,
                     fields={"exact_residual_mm": rng.normal(size=(my, mx, 2))})
    return Reconstruction(method="stereo", scene="synthetic", heights=hm, vectors=(vf,))


def test_vector_components_are_variables_not_a_string_axis(tmp_path: Path) -> None:
    import xarray as xr

    rec = _rec_with_components()
    path = netcdf.write(rec, tmp_path / "stereo.nc")
    residual = rec.vectors[0].fields["exact_residual_mm"]
    with xr.open_dataset(path, engine="scipy") as ds:
        assert "component" not in ds.dims
        np.testing.assert_array_equal(ds["exact_residual_x_left"].values, residual[..., 0])
        np.testing.assert_array_equal(ds["exact_residual_y_left"].values, residual[..., 1])
        assert ds["exact_residual_x_left"].attrs["units"] == "mm"
        assert ds["mask"].attrs["flag_values"].tolist() == [0, 1]
    assert cf_failures(path) == {}
    _, arrays = vtk_grid(path)  # ParaView sees the height grid, not the vectors'
    np.testing.assert_array_equal(arrays["elevation_exact"], rec.heights.elevation_mm["exact"])


def _series() -> HeightSeries:
    rng = np.random.default_rng(2)
    frames, ny, nx = 3, 4, 6
    return HeightSeries(frame=np.arange(frames), time_s=0.005 + np.arange(frames) / 200.0,
                        x_mm=np.linspace(-3, 3, nx), y_mm=np.linspace(-1, 2, ny),
                        elevation_mm={"fsss": rng.normal(size=(frames, ny, nx))},
                        true_mm=rng.normal(size=(frames, ny, nx)))


def test_series_netcdf_passes_the_cf_checker_and_paraview_steps_its_time(
        tmp_path: Path) -> None:
    import xarray as xr

    cube = _series()
    path = netcdf.write_series(cube, "fsss", "synthetic", tmp_path / "fsss_series.nc",
                               grid_plane="pattern")
    # No requirement fails. One recommendation does: the checker knows x, y as X, Y only
    # by an `axis` attribute (or as longitude, latitude), and with `axis` ParaView's reader
    # draws them as longitude and latitude on a sphere; so they have none, and the checker
    # calls (time, y, x) out of the order T, Z, Y, X.
    assert cf_failures(path) == {"§2.4 Dimensions": 2}
    with xr.open_dataset(path, engine="scipy", decode_times=False) as ds:
        assert ds["elevation_fsss"].dims == ("time", "y", "x")
        assert ds["time"].attrs["units"] == netcdf.TIME_UNITS
        np.testing.assert_array_equal(ds["time"].values, cube.time_s)
        assert ds.attrs["grid_plane"] == "pattern"
    import vtk

    reader = vtk.vtkNetCDFCFReader()
    reader.SetFileName(str(path))
    reader.UpdateInformation()
    steps = reader.GetOutputInformation(0).Get(
        vtk.vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    np.testing.assert_allclose(steps, cube.time_s, rtol=1e-12)
    grid, arrays = vtk_grid(path, time_s=float(cube.time_s[1]))
    assert grid.GetDimensions() == (6, 4, 1)
    np.testing.assert_array_equal(arrays["elevation_fsss"], cube.elevation_mm["fsss"][1])


# the folder an export writes into


def _one_line_error(capsys: pytest.CaptureFixture[str], code: int) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err, err
    return err


def _export(run: Path, out: Path, *more: str) -> int:
    return main(["export", str(run), "--method", "fsss", "-o", str(out), *more])


def _hidden_siblings(out: Path) -> list[str]:
    return [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def test_export_does_not_touch_a_folder_of_the_users(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "fsss.mat").write_bytes(b"the user's own")
    for more in ((), ("--overwrite",)):
        err = _one_line_error(capsys, _export(reconstructed, mine, *more))
        assert "not written by fslab export" in err and str(mine) in err
    assert sorted(p.name for p in mine.iterdir()) == ["fsss.mat"]
    assert (mine / "fsss.mat").read_bytes() == b"the user's own"


def test_export_into_an_empty_folder_and_again_with_overwrite(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "empty"
    out.mkdir()
    assert _export(reconstructed, out, "--format", "nc") == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "fsss.nc"]
    # the folder is an export's now: a new format goes in, an existing file needs --overwrite
    assert _export(reconstructed, out, "--format", "mat") == 0
    capsys.readouterr()
    err = _one_line_error(capsys, _export(reconstructed, out, "--format", "nc"))
    assert "fsss.nc exists" in err and "--overwrite" in err
    (out / "notes.txt").write_text("the user's notes")  # not fslab's: kept
    os.utime(out / "fsss.nc", (0, 0))
    assert _export(reconstructed, out, "--overwrite") == 0
    assert (out / "fsss.nc").stat().st_mtime > 0  # replaced
    assert (out / "notes.txt").read_text() == "the user's notes"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [MARKER, "fsss.nc", "fsss.mat", "fsss_vectors_vertical.txt", "notes.txt"])
    assert _hidden_siblings(out) == []


def test_overwrite_never_replaces_a_file_the_export_did_not_write(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    assert _export(reconstructed, out, "--format", "nc") == 0
    (out / "fsss.mat").write_bytes(b"the user's own")
    capsys.readouterr()
    err = _one_line_error(capsys, _export(reconstructed, out, "--overwrite"))
    assert "fsss.mat is not a file of an fslab export" in err
    assert (out / "fsss.mat").read_bytes() == b"the user's own"
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "fsss.mat", "fsss.nc"]


def test_a_failed_export_leaves_nothing_behind(
        reconstructed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = load_reconstruction(reconstructed / "recon" / "fsss", "fsss", "plexiglas_wave_ory")

    def fail(*args: object, **kwargs: object) -> Path:
        raise RuntimeError("disk full")

    monkeypatch.setattr(netcdf, "write", fail)  # after the text and .mat files
    new = tmp_path / "new"
    with pytest.raises(RuntimeError):
        export(rec, new)
    assert not new.exists() and _hidden_siblings(new) == []
    # an earlier export's folder stays as it was
    monkeypatch.undo()
    old = tmp_path / "old"
    export(rec, old, ["mat", "nc"])
    before = {p.name: p.read_bytes() for p in old.iterdir()}
    monkeypatch.setattr(netcdf, "write", fail)
    with pytest.raises(RuntimeError):
        export(rec, old, overwrite=True)
    assert {p.name: p.read_bytes() for p in old.iterdir()} == before
    assert _hidden_siblings(old) == []


def test_a_folder_that_appears_meanwhile_is_not_replaced(
        reconstructed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = load_reconstruction(reconstructed / "recon" / "fsss", "fsss", "plexiglas_wave_ory")
    new = tmp_path / "new"
    real = netcdf.write

    def write_and_meanwhile(*args: Any, **kwargs: Any) -> Path:
        new.mkdir()
        (new / "theirs.txt").write_text("written meanwhile")
        return real(*args, **kwargs)

    monkeypatch.setattr(netcdf, "write", write_and_meanwhile)
    with pytest.raises(ValueError, match="appeared while the export was written"):
        export(rec, new)
    assert [p.name for p in new.iterdir()] == ["theirs.txt"] and _hidden_siblings(new) == []


def test_a_move_that_fails_puts_the_earlier_files_back(
        reconstructed: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    rec = load_reconstruction(reconstructed / "recon" / "fsss", "fsss", "plexiglas_wave_ory")
    out = tmp_path / "o"
    export(rec, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = os.replace
    moves: list[str] = []

    def replace(src: Any, dst: Any) -> None:
        if Path(dst).parent == out:
            moves.append(Path(dst).name)
            if len(moves) == 3:  # the second file's move into the folder
                raise OSError(28, "No space left on device")
        real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(ValueError, match="cannot move the export in: No space left on "
                                         "device; the folder is as it was"):
        export(rec, out, overwrite=True)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert _hidden_siblings(out) == []


def test_export_onto_a_file_is_one_line(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("mine")
    err = _one_line_error(capsys, _export(reconstructed, afile))
    assert f"-o {str(afile)!r} is a file, not a folder" in err
    assert afile.read_text() == "mine" and _hidden_siblings(afile) == []
    err = _one_line_error(capsys, _export(reconstructed, afile / "sub"))
    assert "is a file, not a folder" in err


def test_export_into_a_folder_that_cannot_be_written_is_one_line(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    # chmod does not stop root; an immutable folder stops everyone
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i is not available here")
    try:
        err = _one_line_error(capsys, _export(reconstructed, locked / "sub"))
        assert f"folder {str(locked)!r} is not writable" in err
        err = _one_line_error(capsys, _export(reconstructed, locked / "sub" / "deeper"))
        assert f"cannot create {str(locked / 'sub')!r}" in err
        err = _one_line_error(capsys, _export(reconstructed, locked))
        assert "the folder is not writable" in err
        assert list(locked.iterdir()) == []
    finally:
        subprocess.run(["chattr", "-i", str(locked)], check=True)


def test_export_of_a_truncated_height_file_is_one_line(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    shutil.copytree(reconstructed, run)
    height = run / "recon" / "fsss" / "height.npz"
    height.write_bytes(height.read_bytes()[: height.stat().st_size // 2])
    err = _one_line_error(capsys, _export(run, tmp_path / "o"))
    assert f"{height}: not a readable .npz file" in err
    assert not (tmp_path / "o").exists()


def test_a_marker_that_is_not_an_export_record_is_one_line(
        reconstructed: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / MARKER).write_text("not json")
    (out / "fsss.mat").write_bytes(b"the user's own")
    err = _one_line_error(capsys, _export(reconstructed, out, "--overwrite"))
    assert f"{MARKER} is not an fslab export record" in err
    assert (out / "fsss.mat").read_bytes() == b"the user's own"
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "fsss.mat"]


@pytest.mark.parametrize("inside", [".", "recon/fsss/exported", "recon/new/deeper"])
def test_export_into_the_run_directory_is_refused(
        reconstructed: Path, inside: str, capsys: pytest.CaptureFixture[str]) -> None:
    before = sorted(str(p.relative_to(reconstructed)) for p in reconstructed.rglob("*"))
    out = (reconstructed / inside)
    err = _one_line_error(capsys, _export(reconstructed, out))
    assert "is inside the run directory" in err and str(out) in err, err
    assert sorted(str(p.relative_to(reconstructed)) for p in reconstructed.rglob("*")) == before


def test_series_export_says_what_it_wrote() -> None:
    from fslab.cli.export import series_summary

    out = Path("ex")
    only_nc = series_summary([out / "stereo_series.nc"], "stereo", out)
    assert only_nc == "wrote 1 file to ex: stereo_series.nc with a time axis"
    frames = [out / f"fsss_{k:04d}.mat" for k in range(3)]
    assert series_summary(frames, "fsss", out) == \
        "wrote 3 files to ex: 3 frame files, each name ending in its frame's number"
    both = series_summary([*frames, out / "fsss_series.nc"], "fsss", out)
    assert both == ("wrote 4 files to ex: 3 frame files, each name ending in its frame's "
                    "number, and fsss_series.nc with a time axis")


def test_format_given_twice_writes_both(reconstructed: Path, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "both"
    assert _export(reconstructed, out, "--format", "nc", "--format", "mat", "mat") == 0
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "fsss.mat", "fsss.nc"]


def test_a_symbolic_link_as_out_is_named_as_one(reconstructed: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "earlier"
    assert _export(reconstructed, folder) == 0
    capsys.readouterr()
    link = tmp_path / "link"
    link.symlink_to(folder)
    err = _one_line_error(capsys, _export(reconstructed, link, "--overwrite"))
    assert f"-o {str(link)!r} is a symbolic link (to {str(folder)!r}): name the folder" in err
    assert link.is_symlink() and (folder / MARKER).is_file()
