"""Names that become file or folder names are plain names: scenes, sweeps, cases, estimators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fslab.rundir import HeightMaps, ReconResult, ResultError
from fslab.rundir.truth import write_npz

BAD = ["../../evil", "/abs", "a/b", "", ".hidden", "a b", "x" * 101]


@pytest.mark.parametrize("bad", BAD)
def test_a_scene_name_is_a_plain_name(tmp_path: Path, bad: str) -> None:
    from fslab.render.scene import load_scene

    path = tmp_path / "scene.toml"
    path.write_text(f'name = "{bad}"\n[interface]\nkind = "flat"\nmean_height_mm = 10\n')
    with pytest.raises(ValueError) as info:
        load_scene(path)
    assert str(info.value) == (f"name={bad!r} is invalid: must be a plain name: letters, "
                               "digits, '_', '-', '.'")
    path.write_text('name = "flat_10mm"\n[interface]\nkind = "flat"\nmean_height_mm = 10\n')
    assert load_scene(path).name == "flat_10mm"


@pytest.mark.parametrize("bad", BAD)
def test_sweep_and_case_names_are_plain_names(bad: str) -> None:
    from fslab.benchmarks.cases import CaseSpec
    from fslab.benchmarks.sweep import spec_from_dict

    data = {"sweep": {"name": bad, "scene": "plexiglas_wave_orx"},
            "axis": [{"field": "interface.amplitude_mm", "values": [0.1]}]}
    with pytest.raises(ValueError, match=r"^s\.toml: sweep\.name=.* is invalid: must be a plain "
                                         "name"):
        spec_from_dict(data, source="s.toml")
    with pytest.raises(ValueError, match=r"^CaseSpec\.name=.* is invalid: must be a plain name"):
        CaseSpec(name=bad, scene="plexiglas_wave_orx")


def test_a_sweep_name_leaves_room_for_its_cases_names() -> None:
    from fslab.benchmarks.sweep import expand_cases, spec_from_dict

    def spec(name: str) -> dict[str, object]:
        return {"sweep": {"name": name, "scene": "plexiglas_wave_orx"},
                "axis": [{"field": "interface.amplitude_mm", "values": [0.1]}]}

    with pytest.raises(ValueError, match=r"sweep\.name='x{90}' is out of range: must be at "
                                         r"most 89 characters"):
        spec_from_dict(spec("x" * 90))
    case, = expand_cases(spec_from_dict(spec("x" * 89)), validate=False)
    assert len(case.name) == 100


def _result(estimator: str) -> dict[str, object]:
    return {"format_version": 3, "method": "stereo", "scene": "s", "run": "r",
            "estimators": {estimator: {"status": "ok"}}}


@pytest.mark.parametrize("bad", ["../x", "a/b", ""])
def test_estimator_keys_read_back_are_plain_names(tmp_path: Path, bad: str) -> None:
    with pytest.raises(ValueError, match=r"^estimators=.* is invalid: must be a plain name"):
        ReconResult.from_dict(_result(bad))
    write_npz(tmp_path / HeightMaps.FILE, {"x_mm": np.zeros(2), "y_mm": np.zeros(2),
                                           f"elevation_{bad}_mm": np.zeros((2, 2))})
    with pytest.raises(ResultError, match=r"^estimators=.* is invalid: must be a plain name"):
        HeightMaps.read(tmp_path)
