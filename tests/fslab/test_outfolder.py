"""``fslab export -o``, ``fslab bench --out``, ``fslab sweep --out`` and ``fslab budget -o``
write only into their own folders."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from fslab.cli import main as fslab_main
from fslab.rundir.outfolder import (
    EXPORT_MARKER_V1,
    OUTPUT_MARKER,
    StagedOutput,
    check_output_folder,
    prepare_output_folder,
)

_SPEC = ('[sweep]\nname = "x"\nscene = "plexiglas_wave_orx"\n'
         '[[axis]]\nfield = "interface.amplitude_mm"\nvalues = [0.1]\n')


def _spec(tmp_path: Path) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(_SPEC)
    return path


def _users_folder(tmp_path: Path) -> Path:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.csv").write_text("my,own\n1,2\n")
    (out / "report.md").write_text("# my notes\n")
    return out


def _stop_at_runner(monkeypatch: pytest.MonkeyPatch, module: Any, name: str) -> list[set[str]]:
    """Replace a runner by one that records the folder's names when it is called."""
    seen: list[set[str]] = []

    def fake(*args: Any, **kwargs: Any) -> Any:
        out = Path(args[1])
        seen.append({p.name for p in out.iterdir()})
        raise ValueError("stopped by the test")

    monkeypatch.setattr(module, name, fake)
    return seen


@pytest.mark.parametrize("command", ["bench", "sweep", "budget"])
def test_a_folder_of_the_users_is_refused_and_untouched(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    out = _users_folder(tmp_path)
    argv = {"bench": ["bench", "--only", "flat20_a05", "--no-peer", "-q"],
            "sweep": ["sweep", str(_spec(tmp_path)), "--dry-run"],
            "budget": ["budget", "plexiglas_wave_orx", "--method", "fsss", "-q"]}[command]
    for extra in ([], ["--overwrite"]):
        assert fslab_main([*argv, "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and str(out) in err and "not touched" in err
        assert f"fslab {command}: error:" in err
        assert sorted(p.name for p in out.iterdir()) == ["report.md", "results.csv"]
        assert (out / "results.csv").read_text() == "my,own\n1,2\n"


def test_a_folder_of_another_fslab_command_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / OUTPUT_MARKER).write_text(json.dumps({"made_by": "sweep"}))
    with pytest.raises(ValueError, match="made by fslab sweep"):
        check_output_folder(out, "bench")
    assert check_output_folder(out, "sweep") is True
    assert check_output_folder(tmp_path / "new", "sweep") is False
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        check_output_folder(tmp_path / "file", "sweep")


def test_bench_takes_its_own_folder_and_overwrite_removes_only_its_files(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fslab.benchmarks import suite

    seen = _stop_at_runner(monkeypatch, suite, "run_suite")
    out = tmp_path / "bench"
    argv = ["bench", "--only", "flat20_a05", "--no-peer", "-q", "--out", str(out)]
    assert fslab_main(argv) == 2  # stopped in the runner, after the folder was taken
    assert seen[-1] == {OUTPUT_MARKER}
    # an earlier bench's files (a folder of before the marker: its results.json says so)
    (out / OUTPUT_MARKER).unlink()
    (out / "results.json").write_text(json.dumps({"schema": "fslab-bench/1"}))
    (out / "report.md").write_text("# fslab report\n")
    (out / "runs").mkdir()
    (out / "notes.txt").write_text("the user's")
    assert fslab_main(argv) == 2
    assert {"results.json", "report.md", "runs", "notes.txt"} <= seen[-1]
    assert fslab_main([*argv, "--overwrite"]) == 2
    assert seen[-1] == {OUTPUT_MARKER, "notes.txt"}
    assert (out / "notes.txt").read_text() == "the user's"


def test_sweep_resumes_its_own_folder_and_overwrite_starts_it_over(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.benchmarks import sweep

    seen = _stop_at_runner(monkeypatch, sweep, "run_sweep")
    out = tmp_path / "sw"
    spec = str(_spec(tmp_path))
    assert fslab_main(["sweep", spec, "--out", str(out), "-q"]) == 2
    assert seen[-1] == {OUTPUT_MARKER}
    assert not out.exists()  # it failed before its first case: the folder it made is gone
    prepare_output_folder(out, "sweep")  # the folder an earlier sweep left
    (out / "cases").mkdir()
    (out / "results.csv").write_text("case\n")
    (out / "notes.txt").write_text("the user's")
    capsys.readouterr()
    assert fslab_main(["sweep", spec, "--out", str(out), "--dry-run"]) == 0
    assert fslab_main(["sweep", spec, "--out", str(out), "-q"]) == 2
    assert seen[-1] == {OUTPUT_MARKER, "cases", "results.csv", "notes.txt"}
    assert fslab_main(["sweep", spec, "--out", str(out), "-q", "--overwrite"]) == 2
    assert seen[-1] == {OUTPUT_MARKER, "notes.txt"}


def test_a_budget_checks_its_arguments_before_it_makes_its_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "budget"
    assert fslab_main(["budget", "plexiglas_wave_orx", "--method", "fsss", "-q",
                       "--imperfections", "no_such_thing", "-o", str(out)]) == 2
    assert "no_such_thing" in capsys.readouterr().err
    assert not out.exists()


def test_a_budget_takes_its_own_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import fslab.benchmarks.budget as budget

    seen: list[set[str]] = []

    def fake(spec: Any, folder: Path, **kwargs: Any) -> None:
        seen.append({p.name for p in Path(folder).parent.iterdir()})
        raise ValueError("stopped by the test")

    monkeypatch.setattr(budget, "run_sweep", fake)
    out = tmp_path / "budget"
    for _ in range(2):  # made, then taken again as the budget's own (a resumed budget)
        assert fslab_main(["budget", "plexiglas_wave_orx", "--method", "fsss", "-q",
                           "--imperfections", "fsss_index", "-o", str(out)]) == 2
    assert seen == [{OUTPUT_MARKER}, {OUTPUT_MARKER}]
    assert json.loads((out / OUTPUT_MARKER).read_text())["made_by"] == "budget"


def _staged_export(out: Path, files: dict[str, str], *, overwrite: bool = False) -> list[Path]:
    """Write ``files`` (name: text) at ``out`` as an export does."""
    with StagedOutput(out, overwrite=overwrite) as folder:
        for name, text in files.items():
            (folder.tmp / name).write_text(text)
        return folder.commit([folder.tmp / n for n in files])


def test_an_export_folder_of_the_earlier_marker_is_still_an_exports(tmp_path: Path) -> None:
    out = tmp_path / "ex"
    out.mkdir()
    (out / "fsss.mat").write_text("old")
    (out / EXPORT_MARKER_V1).write_text(json.dumps({"written_by": "fslab 0.1 export",
                                                    "files": ["fsss.mat"]}))
    assert check_output_folder(out, "export") is True
    with pytest.raises(ValueError, match="made by fslab export"):
        check_output_folder(out, "sweep")
    with pytest.raises(ValueError, match=r"fsss\.mat exists .*--overwrite"):
        _staged_export(out, {"fsss.mat": "new"})
    _staged_export(out, {"fsss.mat": "new", "fsss.nc": "nc"}, overwrite=True)
    # the one marker now lists what the earlier one did and what was added
    assert sorted(p.name for p in out.iterdir()) == [OUTPUT_MARKER, "fsss.mat", "fsss.nc"]
    record = json.loads((out / OUTPUT_MARKER).read_text())
    assert record["made_by"] == "export" and record["files"] == ["fsss.mat", "fsss.nc"]
    assert (out / "fsss.mat").read_text() == "new"


def test_one_rule_for_every_command(tmp_path: Path) -> None:
    """An export's folder is refused by the in-place commands and theirs by an export; a
    symbolic link is refused by every command, a marker that is not fslab's too."""
    ex = tmp_path / "ex"
    _staged_export(ex, {"a.txt": "a"})
    for kind in ("bench", "sweep", "budget"):
        with pytest.raises(ValueError, match="made by fslab export: not touched"):
            prepare_output_folder(ex, kind)
    sweep = tmp_path / "sw"
    prepare_output_folder(sweep, "sweep")
    with pytest.raises(ValueError, match="made by fslab sweep: not touched"):
        _staged_export(sweep, {"a.txt": "a"})
    link = tmp_path / "link"
    link.symlink_to(sweep)
    for kind in ("bench", "sweep", "budget", "export"):
        with pytest.raises(ValueError, match="is a symbolic link"):
            check_output_folder(link, kind)  # type: ignore[arg-type]
    (sweep / OUTPUT_MARKER).write_text("[]")
    not_ours = f"{re.escape(OUTPUT_MARKER)} is not an fslab sweep record"
    with pytest.raises(ValueError, match=not_ours):
        check_output_folder(sweep, "sweep")
    with pytest.raises(ValueError, match="an export writes through StagedOutput"):
        prepare_output_folder(tmp_path / "new", "export")
    assert sorted(p.name for p in sweep.iterdir()) == [OUTPUT_MARKER]
    assert sorted(p.name for p in ex.iterdir()) == [OUTPUT_MARKER, "a.txt"]
