"""Writing run folders: the umask's modes, and folders that cannot be written.

As root, permissions do not stop writes, so a folder that cannot be written is made
with ``chattr +i`` (immutable: refused even to root) where the file system allows it,
and the refusals are also simulated by replacing ``tempfile.mkstemp``, ``os.mkdir``
and ``os.replace`` with ones that raise ``PermissionError``.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from fslab.rundir import RunWriter, atomic_dir, atomic_file, is_run
from fslab.rundir.atomic import make_parent, replace_dir
from tests.fslab.test_rundir import _manifest, _write_run


@pytest.fixture
def umask() -> Iterator[None]:
    """Restore the process's umask after the test sets its own."""
    old = os.umask(0o022)
    os.umask(old)
    yield
    os.umask(old)


@pytest.mark.parametrize("mask, folder, file", [(0o027, 0o750, 0o640), (0o002, 0o775, 0o664),
                                                (0o022, 0o755, 0o644)])
def test_run_folders_and_files_honour_the_umask(tmp_path: Path, umask: None, mask: int,
                                                folder: int, file: int) -> None:
    os.umask(mask)
    run = _write_run(tmp_path / "run")
    assert run.stat().st_mode & 0o777 == folder  # not mkdtemp's 0700
    assert (run / "manifest.json").stat().st_mode & 0o777 == file
    with atomic_dir(tmp_path / "recon") as tmp:
        (tmp / "a.txt").write_text("x")
    assert (tmp_path / "recon").stat().st_mode & 0o777 == folder
    with atomic_file(tmp_path / "table.csv") as tmp:
        tmp.write_text("a\n")
    assert (tmp_path / "table.csv").stat().st_mode & 0o777 == file  # not mkstemp's 0600


@pytest.fixture
def immutable() -> Iterator[list[Path]]:
    """Folders appended to the list are made immutable (``chattr +i``), and freed afterwards."""
    paths: list[Path] = []
    yield paths
    for p in paths:
        subprocess.run(["chattr", "-i", str(p)], check=False, capture_output=True)


def _freeze(paths: list[Path], folder: Path) -> None:
    try:
        done = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
    except OSError:
        pytest.skip("chattr is not available")
    if done.returncode != 0:
        pytest.skip(f"chattr +i fails here: {done.stderr.decode().strip()}")
    paths.append(folder)


def test_an_immutable_output_folder_is_one_line_before_the_render(
        tmp_path: Path, immutable: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main

    empty = tmp_path / "empty"
    empty.mkdir()
    run = _write_run(tmp_path / "run")
    before = sorted(p.name for p in run.rglob("*"))
    _freeze(immutable, empty)
    _freeze(immutable, run)
    for target in (empty, run):
        with pytest.raises(ValueError) as info:
            RunWriter(target, overwrite=True)
        assert str(info.value).startswith(f"-o {str(target)!r}: folder {str(target)!r} cannot "
                                          "be written: ")
        assert "\n" not in str(info.value)
    assert sorted(p.name for p in run.rglob("*")) == before and is_run(run)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "run"]  # nothing left
    assert main(["render", "plexiglas_wave_orx", "-o", str(empty), "--resolution", "64",
                 "--overwrite", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("fslab render: error: -o ") and "cannot be written" in err[-1]


def test_an_immutable_run_is_one_line_before_the_reconstruction(
        tmp_path: Path, immutable: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main
    from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss

    run = _write_run(tmp_path / "run")
    _freeze(immutable, run)
    # refused before any image is read (this run holds only a reference image)
    with pytest.raises(ValueError, match=r"^output '.*recon/fsss': folder '.*run' cannot be "
                                         r"written: "):
        reconstruct_fsss(run, FSSSRunSettings(), progress=False)
    assert main(["reconstruct", str(run), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"fslab reconstruct: error: output {str(run / 'recon' / 'fsss')!r}: "
                       f"folder {str(run)!r} cannot be written: Operation not permitted")
    assert not (run / "recon").exists()


def test_the_check_before_a_reconstruction_creates_nothing(tmp_path: Path) -> None:
    from fslab.rundir import check_target

    run = _write_run(tmp_path / "run")
    check_target(run / "recon" / "fsss")
    assert not (run / "recon").exists()
    (run / "recon").write_text("a file")
    with pytest.raises(ValueError, match=r"^output '.*recon/fsss': '.*recon' is a file, not a "
                                         r"folder$"):
        check_target(run / "recon" / "fsss")


def test_an_immutable_result_folder_is_one_line(tmp_path: Path, immutable: list[Path]) -> None:
    out = tmp_path / "recon"
    out.mkdir()
    (out / "old.txt").write_text("kept")
    _freeze(immutable, out)
    with pytest.raises(ValueError, match=r"^output '.*recon': folder '.*recon' cannot be "
                                         r"written: "):
        with atomic_dir(out):
            raise AssertionError("not reached: refused before the work")
    assert (out / "old.txt").read_text() == "kept"


def test_write_refusals_are_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    with monkeypatch.context() as m:
        m.setattr(tempfile, "mkstemp", refuse)
        with pytest.raises(ValueError, match=r"^-o '.*run': folder '.*' cannot be written: "
                                             r"Operation not permitted$"):
            RunWriter(tmp_path / "run")
    with monkeypatch.context() as m:
        m.setattr(os, "mkdir", refuse)
        with pytest.raises(ValueError, match=r"^output '.*a/b/c': cannot create '.*a/b': "
                                             r"Operation not permitted$"):
            make_parent(tmp_path / "a" / "b" / "c", flag="output")
    # the move into place refused: the old folder stays, whole, where it was
    old = _write_run(tmp_path / "old")
    with RunWriter(tmp_path / "new") as w:
        w.image("vertical", "measurement", np.zeros((4, 4), np.float32))
        new = w.commit(_manifest())
    with monkeypatch.context() as m:
        real_replace = os.replace
        calls = []

        def second_refused(src: str | Path, dst: str | Path) -> None:
            calls.append(src)
            if len(calls) == 2:
                refuse()
            real_replace(src, dst)

        m.setattr(os, "replace", second_refused)
        with pytest.raises(ValueError, match=r"^cannot replace the folder '.*old': "
                                             r"Operation not permitted$"):
            replace_dir(new, old)
    assert is_run(old) and (old / "images/vertical/reference.exr").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new", "old"]


def test_an_immutable_sweep_folder_is_one_line_before_any_case(
        tmp_path: Path, immutable: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main

    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\nname = "s"\nscene = "plexiglas_wave_orx"\nmethods = ["fsss"]\n'
                    '[[axis]]\nfield = "interface.amplitude_mm"\nvalues = [0.1]\n')
    out = tmp_path / "out"
    out.mkdir()
    _freeze(immutable, out)
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"fslab sweep: error: --out {str(out)!r}: folder {str(out)!r} cannot be "
                   "written: Operation not permitted")
    assert not any(out.iterdir())


def test_an_immutable_bench_folder_is_one_line_before_any_render(
        tmp_path: Path, immutable: list[Path], capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main

    out = tmp_path / "bench"
    out.mkdir()
    _freeze(immutable, out)
    assert main(["bench", "--suite", "quick", "--only", "flat20_a10", "--out", str(out),
                 "--resolution", "64", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"fslab bench: error: --out {str(out)!r}: folder {str(out)!r} cannot be "
                   "written: Operation not permitted"]
    assert not any(out.iterdir())
