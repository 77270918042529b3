"""The shared TOML reader: one-line errors naming the file kind; literal parsing."""

from __future__ import annotations

from pathlib import Path

import pytest

from fslab.tomlfile import parse_toml_value, read_toml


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
