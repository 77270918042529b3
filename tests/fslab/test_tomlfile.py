"""The shared TOML reader: one-line errors naming the file kind; literal parsing."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from fslab.tomlfile import MAX_DEPTH, _depth, parse_toml_value, read_toml


def test_read_toml(tmp_path: Path) -> None:
    good = tmp_path / "a.toml"
    good.write_text('x = 1\n[s]\ny = "b"\n')
    assert read_toml(good, "scene file") == {"x": 1, "s": {"y": "b"}}
    with pytest.raises(ValueError, match=r"^scene file '.*nope\.toml' not found$"):
        read_toml(tmp_path / "nope.toml", "scene file")
    bad = tmp_path / "bad.toml"
    bad.write_text("[s\n")
    with pytest.raises(ValueError, match=r"^sweep spec '.*bad\.toml': invalid TOML: ") as err:
        read_toml(bad, "sweep spec")
    assert "\n" not in str(err.value)


def test_parse_toml_value() -> None:
    assert parse_toml_value("3") == 3
    assert parse_toml_value("[1.5, 2]") == [1.5, 2]
    assert parse_toml_value('"physical"') == "physical"
    assert parse_toml_value("physical") == "physical"  # a bare word stays a string


DEEP = "[" * 500 + "]" * 500  # a RecursionError in tomllib itself


@pytest.mark.parametrize("depth", [500, 40])  # 40: parsed, then refused before it is walked
def test_toml_nested_too_deep_is_one_line(tmp_path: Path, depth: int) -> None:
    deep = tmp_path / "deep.toml"
    deep.write_text(f"x = {'[' * depth}{']' * depth}\n")
    with pytest.raises(ValueError) as info:
        read_toml(deep, "scene file")
    assert str(info.value) == (f"scene file {str(deep)!r}: tables or arrays nested more than "
                               f"{MAX_DEPTH} deep")
    with pytest.raises(ValueError, match=rf"^value '\[{{40}}\.\.\.': tables or arrays nested "
                                         rf"more than {MAX_DEPTH} deep$"):
        parse_toml_value("[" * depth + "]" * depth)
    nested_ok = "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1)  # the file's table is one level
    assert _depth(read_toml_text(tmp_path, f"x = {nested_ok}\n")) == MAX_DEPTH


def read_toml_text(tmp_path: Path, text: str) -> dict[str, object]:
    path = tmp_path / "ok.toml"
    path.write_text(text)
    return read_toml(path, "scene file")


def _thresholds(path: Path) -> object:
    from fslab.benchmarks.report.thresholds import load_thresholds

    return load_thresholds(path, "quick")


def _setup(path: Path) -> object:
    from fslab.labsetup import read_setup

    return read_setup(path)


def _sweep(path: Path) -> object:
    from fslab.benchmarks.sweep import load_spec

    return load_spec(path)


def _scene(path: Path) -> object:
    from fslab.render.scene import load_scene

    return load_scene(path)


@pytest.mark.parametrize("load, what", [(_scene, "scene file"), (_sweep, "sweep spec"),
                                        (_setup, "setup file"),
                                        (_thresholds, "thresholds file")])
def test_every_toml_file_kind_refuses_deep_nesting_in_one_line(tmp_path: Path, load: Any,
                                                              what: str) -> None:
    path = tmp_path / "deep.toml"
    path.write_text(f"x = {DEEP}\n")
    with pytest.raises(ValueError) as info:
        load(path)
    assert str(info.value).startswith(f"{what} {str(path)!r}: tables or arrays nested")
    assert "\n" not in str(info.value)


def test_deep_set_and_thresholds_on_the_command_line_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from fslab.cli import main

    out = tmp_path / "run"
    assert main(["render", "plexiglas_wave_orx", "-o", str(out), "--resolution", "64",
                 "--set", f"interface.amplitude_mm={DEEP}"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("fslab render: error:") and "nested more than" in err
    assert len(err.splitlines()) == 1 and not out.exists()
    deep = tmp_path / "deep.toml"
    deep.write_text(f"version = 1\nx = {DEEP}\n")
    assert main(["bench", "--suite", "quick", "--thresholds", str(deep), "--check",
                 "--out", str(tmp_path / "bench")]) == 2
    err = capsys.readouterr().err.strip()
    assert "nested more than" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "bench").exists()
