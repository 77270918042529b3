"""The OpenPIV text and MATLAB exports, read by their tools against OpenPIV's own pipeline.

One 256 px render of the oblique Plexiglas wave (crests at 45 deg: both u and v vary),
reconstructed by FS-SS with a mask over the left 40 columns; OpenPIV's standard pipeline
(``openpiv.windef`` with its default settings and the same mask) saves its own file for
the same image pair, and the exports must read like it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fslab.cli import main
from fslab.exports import openpiv_text
from fslab.reconstruct.runinputs import vectors_in_mask
from fslab.rundir import VectorField

SIZE_PX = 256
MASKED_COLUMNS = 40


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import imageio.v3 as iio

    root = tmp_path_factory.mktemp("piv_exports")
    path = root / "run"
    assert main(["render", "plexiglas_wave_oblique", "-o", str(path), "--resolution",
                 str(SIZE_PX), "--cameras", "vertical", "--images", "flat_reference",
                 "measurement", "--no-previews", "-q"]) == 0
    mask = np.full((SIZE_PX, SIZE_PX), 255, dtype=np.uint8)
    mask[:, :MASKED_COLUMNS] = 0
    iio.imwrite(root / "mask.png", mask)
    assert main(["reconstruct", str(path), "--method", "fsss", "-q", "--no-figures",
                 "--mask", str(root / "mask.png"), "--mask-sense", "keep"]) == 0
    return path


@pytest.fixture(scope="module")
def exported(run: Path) -> Path:
    out = run.parent / "exported"
    assert main(["export", str(run), "--method", "fsss", "--format", "txt", "mat",
                 "-o", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def openpivs_own(run: Path) -> np.ndarray:
    """OpenPIV's standard pipeline on the same pair and mask, its saved file read back."""
    import imageio.v3 as iio
    from openpiv import windef
    from openpiv.settings import PIVSettings

    s = PIVSettings()  # OpenPIV's defaults: windows 64, 32, 16 px, half overlap
    s.filepath_images = run / "images" / "vertical"
    s.frame_pattern_a, s.frame_pattern_b = "flat_reference.tif", "measurement.tif"
    s.save_path = run.parent / "openpiv"
    s.show_plot = s.save_plot = False
    s.static_mask = iio.imread(run.parent / "mask.png") == 0  # OpenPIV: True = masked out
    windef.piv(s)
    files = sorted(s.save_path.rglob("field_A0000.txt"))
    assert len(files) == 1
    return np.loadtxt(files[0])


def _table(exported: Path) -> np.ndarray:
    return np.loadtxt(exported / "fsss_vectors_vertical.txt")


def test_text_reads_like_openpivs_own_file(exported: Path, openpivs_own: np.ndarray) -> None:
    from scipy.interpolate import griddata

    ours, theirs = _table(exported), openpivs_own
    # the same frame: OpenPIV's y = y_min + y_max - y_down over a grid centred on the
    # image puts both grids' middle at the image's middle (within a pixel: the margins
    # of a centred grid differ by at most one)
    for col in (0, 1):
        assert abs((ours[:, col].min() + ours[:, col].max())
                   - (theirs[:, col].min() + theirs[:, col].max())) <= 1.0
        assert abs(ours[:, col].min() + ours[:, col].max() - SIZE_PX) <= 1.0
    assert ours[0, 1] == ours[:, 1].max()  # the first grid row (the image's top) is highest
    use_t = (theirs[:, 4] == 0) & (theirs[:, 5] == 0)
    use_o = (ours[:, 4] == 0) & (ours[:, 5] == 0)
    for k in (2, 3):  # u, v
        at_ours = griddata(theirs[use_t, :2], theirs[use_t, k], ours[:, :2], method="linear")
        both = use_o & np.isfinite(at_ours)
        assert both.sum() > 0.5 * use_o.sum()
        # two PIV codes (OpenPIV's 16 px windows, fslab's 8 px) on one smooth wave agree
        # to their noise (measured 0.986 for u and v); a y-down v would read about -1
        corr = np.corrcoef(at_ours[both], ours[both, k])[0, 1]
        assert corr > 0.95, f"column {k}: corr {corr:.3f}"


def test_text_states_its_convention(exported: Path) -> None:
    lines = (exported / "fsss_vectors_vertical.txt").read_text().splitlines()
    assert lines[0] == "# " + "\t".join(openpiv_text.COLUMNS)
    assert lines[1] == "# " + openpiv_text.CONVENTION and "y up" in lines[1]
    assert lines[2].startswith("# heights of this reconstruction: x_mm, y_mm on the "
                               "interface plane")


def test_mask_column_marks_the_masked_vectors(run: Path, exported: Path,
                                              openpivs_own: np.ndarray) -> None:
    from scipy.spatial import cKDTree

    vf = VectorField.read(run / "recon" / "fsss", "vertical")
    assert vf.masked is not None
    ours = _table(exported)
    np.testing.assert_array_equal(ours[:, 5], vf.masked.ravel().astype(float))
    # through the middle row: every vector on the masked 40 columns, and none from the
    # mask's edge to the image's middle (the truth's region of interest also masks the
    # image's rim, on the right)
    x, mid = vf.x_px, vf.y_px.size // 2
    assert vf.masked[mid][x <= MASKED_COLUMNS - 0.5].all()
    assert not vf.masked[mid][(x > MASKED_COLUMNS) & (x < SIZE_PX / 2)].any()
    assert (ours[vf.masked.ravel(), 2:4] == 0).all()  # OpenPIV writes masked vectors as 0
    # OpenPIV's own masked vectors lie where fslab's are masked too
    d, i = cKDTree(ours[:, :2]).query(openpivs_own[:, :2])
    near = d < 1.0
    assert near.sum() > 0
    assert (ours[i[near & (openpivs_own[:, 5] == 1)], 5] == 1).all()


def _field() -> VectorField:
    """Four vectors: valid, replaced, invalid without value, valid but masked."""
    u = np.array([[1.0, 2.0], [np.nan, 4.0]])
    v = np.array([[0.5, -1.5], [np.nan, 3.0]])
    valid = np.array([[True, False], [False, True]])
    return VectorField(camera="c", x_px=np.array([10.5, 26.5]), y_px=np.array([10.5, 26.5]),
                       u_px=u, v_px=v, valid=valid,
                       fields={"replaced": np.array([[False, True], [False, False]])},
                       masked=np.array([[False, False], [False, True]]))


def test_flags_keep_replaced_values(tmp_path: Path) -> None:
    from openpiv.tools import save, transform_coordinates

    vf = _field()
    table = np.loadtxt(openpiv_text.write(vf, tmp_path / "v.txt"))
    np.testing.assert_array_equal(table[:, 4], [0, 2, 1, 0])  # valid, replaced, none, valid
    np.testing.assert_array_equal(table[:, 5], [0, 0, 0, 1])
    np.testing.assert_array_equal(table[:, 2], [1.0, 2.0, 0.0, 0.0])  # replaced value kept
    np.testing.assert_array_equal(table[:, 3], [-0.5, 1.5, 0.0, 0.0])  # v up
    # byte for byte what OpenPIV saves after its own transform of the image-frame arrays
    xx, yy = np.meshgrid(vf.x_px + 0.5, vf.y_px + 0.5)
    u = np.array([[1.0, 2.0], [0.0, 0.0]])
    v = np.array([[0.5, -1.5], [0.0, 0.0]])
    theirs = tmp_path / "openpiv.txt"
    save(theirs, *transform_coordinates(xx, yy, u, v), np.array([[0, 2], [1, 0]]),
         np.array([[0, 0], [0, 1]]))
    ours = (tmp_path / "v.txt").read_text().splitlines()
    assert ours[:1] + ours[2:] == theirs.read_text().replace("-0.0000e+00", "0.0000e+00"
                                                             ).splitlines()


def test_old_vector_files_still_export(tmp_path: Path) -> None:
    vf = _field()
    old = VectorField(camera="c", x_px=vf.x_px, y_px=vf.y_px, u_px=vf.u_px, v_px=vf.v_px,
                      valid=vf.valid)  # written before masked and replaced were recorded
    vf.write(tmp_path)
    old_dir = tmp_path / "old"
    old_dir.mkdir()
    old.write(old_dir)
    assert VectorField.read(old_dir, "c").masked is None
    np.testing.assert_array_equal(VectorField.read(tmp_path, "c").masked, vf.masked)
    table = np.loadtxt(openpiv_text.write(VectorField.read(old_dir, "c"), tmp_path / "o.txt"))
    np.testing.assert_array_equal(table[:, 4], [0, 1, 1, 0])  # no record of a replacement
    np.testing.assert_array_equal(table[:, 5], 0)
    # and the .mat: typevector without replaced or masked vectors
    from scipy.io import loadmat

    from fslab.exports import Reconstruction, export
    from fslab.rundir import HeightMaps

    rec = Reconstruction(method="fsss", scene="s", vectors=(VectorField.read(old_dir, "c"),),
                         heights=HeightMaps(x_mm=np.arange(2.0), y_mm=np.arange(2.0),
                                            elevation_mm={"fsss": np.zeros((2, 2))}))
    (mat,) = export(rec, tmp_path / "out", ["mat"])
    m = loadmat(mat, squeeze_me=True, struct_as_record=False)
    np.testing.assert_array_equal(m["pivlab_c"].typevector_original, [[1, 0], [0, 1]])
    assert "masked" not in m["fslab_c"]._fieldnames and "grid_plane" not in m


def test_vectors_in_mask_takes_every_pixel_a_position_touches() -> None:
    mask = np.ones((8, 8), dtype=bool)
    mask[:, 3] = False
    got = vectors_in_mask(mask, np.array([2.0, 2.5, 3.5, 4.0, 4.5, 8.5]), np.array([1.0]))
    # 2.5 touches pixels 2 and 3, 3.5 pixels 3 and 4; 8.5 lies off the 8 px image
    np.testing.assert_array_equal(got, [[False, True, True, False, False, True]])
    assert not vectors_in_mask(None, np.array([1.0]), np.array([1.0])).any()


def test_mat_reads_as_pivmat_and_pivlab_structs(run: Path, exported: Path) -> None:
    from scipy.io import loadmat

    import fslab

    m = loadmat(exported / "fsss.mat", squeeze_me=True, struct_as_record=False)
    s = m["vectors_vertical"]  # PIVMat's vector-field structure
    assert s.ysign == "Y axis upward"
    assert (s.unitx, s.unity, s.unitvx, s.unitvy) == ("px", "px", "px", "px")
    assert (s.namex, s.namey, s.namevx, s.namevy) == ("x", "y", "u_x", "u_y")
    assert s.setname == "plexiglas_wave_oblique" and s.name == "fsss_vectors_vertical"
    assert fslab.__version__ in s.source and "recon" in s.source
    assert any("fslab reconstruct --method fsss" in h for h in s.history)
    assert "interface plane" in s.Attributes
    assert np.all(np.diff(s.y) > 0) and s.vx.shape == (s.x.size, s.y.size)
    # vx(i, j) at (x(i), y(j)): the same numbers as the text file at the same point
    table = _table(exported)
    for row in table[:: 97]:
        i, j = np.flatnonzero(s.x == row[0])[0], np.flatnonzero(s.y == row[1])[0]
        assert (s.vx[i, j], s.vy[i, j]) == pytest.approx((row[2], row[3]), abs=1e-4)
    # vy positive up: against the exact displacement (image rows down) it is negated
    vf = VectorField.read(run / "recon" / "fsss", "vertical")
    assert vf.v_true_px is not None
    ok = (s.typevector == 1) & np.isfinite(s.vy_true)
    assert np.corrcoef(s.vy[ok], s.vy_true[ok])[0, 1] > 0.95
    np.testing.assert_array_equal(s.vy_true, -vf.v_true_px[::-1].T + 0.0)

    p = m["pivlab_vertical"]  # PIVlab's variables, its image convention (y down)
    assert p.units == "[px] respectively [px/frame]" and p.calxy == 1
    np.testing.assert_array_equal(p.x[0], vf.x_px + 1)  # MATLAB's 1-based pixel centres
    np.testing.assert_array_equal(p.y[:, 0], vf.y_px + 1)
    assert set(np.unique(p.typevector_original)) <= {0.0, 1.0, 2.0}
    assert vf.masked is not None
    assert (p.typevector_original[vf.masked] == 0).all()
    assert np.isnan(p.u_original[p.typevector_original == 0]).all()
    good = p.typevector_original == 1
    np.testing.assert_array_equal(p.v_original[good], vf.v_px[good])  # v down, as PIVlab

    assert m["grid_plane"] == "interface" and m["fslab_version"] == fslab.__version__
    assert m["units"].x_mm == "mm" and m["units"].elevation_fsss_mm == "mm"
    assert m["units"].mask == "1"
    np.testing.assert_array_equal(m["fslab_vertical"].u_px, vf.u_px)
