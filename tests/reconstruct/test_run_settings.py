"""One definition per setting: the command line, the setup file's [piv], the methods' settings
and the PIV engine read the same default, bound and window order."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from fslab import pivsettings as ps
from fslab import runsettings as rs
from fslab.cli.app import build_parser
from fslab.cli.reconstruct import OPTION_SETTINGS, _settings, check_options
from fslab.labsetup import LabSetup
from fslab.pivsettings import PIVValidation, parse_wxh, window_sequence, wxh
from fslab.reconstruct.fsss_run import FSSSRunSettings
from fslab.reconstruct.piv import PIVSettings
from fslab.reconstruct.run_settings import RunSettingsBase, resolve_calibration
from fslab.reconstruct.stereo_run import ESTIMATORS, StereoRunSettings
from fslab.tomlfile import build_section


def _args(*argv: str) -> Any:
    return build_parser().parse_args(["reconstruct", "run", *argv])


def _defaults(cls: type) -> dict[str, Any]:
    return {f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())  # type: ignore[misc]
            for f in dataclasses.fields(cls)}


@pytest.mark.parametrize("method", ["fsss", "stereo"])
def test_the_command_line_without_options_is_the_settings_defaults(method: str) -> None:
    """Nothing given: the settings the command line builds are the dataclass's own defaults
    (the command line repeats none of them)."""
    args = _args("--method", method)
    check_options(args)
    cls = FSSSRunSettings if method == "fsss" else StereoRunSettings
    assert _settings(args, PIVValidation()) == cls(validation=PIVValidation())


def test_every_piv_definition_is_the_default_of_every_record_that_has_the_field() -> None:
    """PIVSettings (the engine), PIVValidation (a setup file's [piv]), the methods' settings
    and the command line take each default from the one definition."""
    records = {"PIVSettings": _defaults(PIVSettings), "PIVValidation": _defaults(PIVValidation),
               "RunSettingsBase": _defaults(RunSettingsBase)}
    setup = LabSetup.__dataclass_fields__["piv"].default_factory()  # type: ignore[misc]
    assert setup == build_section(PIVValidation, "piv", {}) == PIVValidation()
    specs = (ps.OVERLAP, ps.N_PASSES, ps.REFINE, ps.MEDIAN_THRESHOLD, ps.MEDIAN_RADIUS,
             ps.MIN_PEAK_RATIO, ps.REPLACE_OUTLIERS, ps.WINDOW)
    seen = {}
    for spec in specs:
        having = {name for name, d in records.items() if spec.name in d}
        for name in having:
            if (name, spec.name) == ("PIVSettings", "window_px"):
                # the engine alone, without a scene to scale the thesis window from
                assert records[name][spec.name] == ps.ENGINE_WINDOW_PX
                continue
            assert records[name][spec.name] == spec.default, (name, spec.name)
        seen[spec.name] = having
    assert seen["median_threshold"] == {"PIVSettings", "PIVValidation"}
    assert seen["overlap"] == {"PIVSettings", "RunSettingsBase"}
    assert set(OPTION_SETTINGS.values()) == set(specs)


def test_the_methods_own_definitions_are_their_defaults() -> None:
    fsss, stereo = _defaults(FSSSRunSettings), _defaults(StereoRunSettings)
    for spec in (*rs.SHARED, rs.CALIBRATION):
        assert fsss[spec.name] == stereo[spec.name] == spec.default, spec.name
    for spec in (rs.MEAN_HEIGHT_ERROR, rs.STILL_MOTION, rs.FSSS_LEVEL):
        assert fsss[spec.name] == spec.default, spec.name
    for spec in (rs.ESTIMATOR, rs.STEREO_LEVEL):
        assert stereo[spec.name] == spec.default, spec.name
    assert stereo["cameras"] == rs.CAMERAS
    assert rs.ESTIMATOR.choices == tuple(ESTIMATORS)
    parser_choices = {a.dest: a.choices for a in _subparser()._actions}
    assert tuple(parser_choices["calibration"]) == rs.CALIBRATION.choices
    assert tuple(parser_choices["displacement"]) == rs.DISPLACEMENT.choices


def _subparser() -> Any:
    return build_parser()._subparsers._group_actions[0].choices["reconstruct"]  # type: ignore


def test_the_help_states_the_definitions_defaults_and_ranges() -> None:
    helps = {a.dest: a.help for a in _subparser()._actions}
    assert "(default 0.5)" in helps["overlap"] and "0 <= value < 1" in helps["overlap"]
    assert "1..8 (default 3)" in helps["passes"]
    assert "1..3" in helps["median_radius"] and "else 1)" in helps["median_radius"]
    assert f"each side >= {ps.MIN_WINDOW_PX}" in helps["window"]
    assert "36x36" in helps["window"]  # the stereo thesis window, as WIDTHxHEIGHT


def test_the_window_is_height_width_inside_and_width_x_height_on_the_command_line() -> None:
    """``--window 36x50`` is 36 px wide and 50 px high: (50, 36) on every path inside, back
    to ``36x50`` when written for a person; the setup file's WIDTHxHEIGHT strings and
    [height, width] lists read the same."""
    assert parse_wxh("--window", "36x50") == (50, 36)
    assert wxh(parse_wxh("--window", "36x50")) == "36x50"
    assert parse_wxh("--window", "24") == (24, 24)
    with pytest.raises(ValueError, match=r"^--window '3x32' is out of range: each side must be "
                                         r">= 4 px \(WIDTHxHEIGHT\)$"):
        parse_wxh("--window", "3x32")  # named as written, not as the pair it becomes
    args = _args("--window", "36x50")
    fsss = _settings(args, PIVValidation())
    assert fsss.window_px == (50, 36)
    piv = PIVSettings(window_px=fsss.window_px, overlap=fsss.overlap)
    assert piv.step_px(piv.window_px) == (25, 18)  # (rows, cols): height, then width
    assert window_sequence("piv.windows_px", ["36x50", [50, 36]]) == ((50, 36), (50, 36))
    assert PIVValidation(windows_px=("64x72", "36x50")).windows_px == ((72, 64), (50, 36))


@pytest.mark.parametrize("build", [
    lambda w: FSSSRunSettings(window_px=w),
    lambda w: StereoRunSettings(window_px=w),
    lambda w: PIVSettings(window_px=w),
    lambda w: StereoRunSettings(initial_window_px=w),
    lambda w: PIVSettings(window_px=(4, 4), initial_window_px=w),
    lambda w: window_sequence("piv.windows_px", [w]),
    lambda w: parse_wxh("--window", wxh(w)),
])
def test_one_smallest_window_on_every_path(build: Any) -> None:
    """4 px is accepted and 3 px refused everywhere, in one wording."""
    build((ps.MIN_WINDOW_PX, ps.MIN_WINDOW_PX + 2))
    with pytest.raises(ValueError, match=rf">= {ps.MIN_WINDOW_PX} px") as err:
        build((ps.MIN_WINDOW_PX - 1, ps.MIN_WINDOW_PX + 2))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("dest", "value", "field"), [
    ("overlap", 1.0, "overlap"), ("passes", 9, "n_passes"), ("median_threshold", 0.0, None),
    ("min_peak_ratio", 0.5, None), ("median_radius", 4, None), ("refine", 21, None),
])
def test_the_command_line_refuses_what_the_settings_refuse(dest: str, value: object,
                                                           field: str | None) -> None:
    """An option's range is its setting's: refused by the command line under the option's
    name, by the record under the field's, with the same rule."""
    option = "--" + dest.replace("_", "-")
    with pytest.raises(ValueError, match=rf"^{re.escape(option)}={value!r} is out of range: "
                                         r"must be (.*)$") as cli:
        check_options(_args(option, str(value)))
    rule = str(cli.value).split(": must be ", 1)[1]
    spec = OPTION_SETTINGS[dest]
    records: list[tuple[type, str]] = [(PIVSettings, spec.name)]
    if field is not None:
        records.append((FSSSRunSettings, field))
    else:
        records.append((PIVValidation, spec.name))
    for cls, name in records:
        with pytest.raises(ValueError, match=r"is out of range: must be (.*)$") as rec:
            cls(**{name: value})
        assert str(rec.value).split(": must be ", 1)[1] == rule, cls


def test_a_disabled_test_reads_the_same_from_every_path() -> None:
    """inf turns the median test off and is accepted by the setup file's record, the
    engine's and the command line alike."""
    inf = float("inf")
    assert PIVValidation(median_threshold=inf).median_threshold == inf
    assert PIVSettings(median_threshold=inf).median_threshold == inf
    check_options(_args("--median-threshold", "inf"))


def _run(*, truth: bool, targets: bool) -> Any:
    images = {"calib_z0": None, "calib_z1": None} if targets else {}
    scene = SimpleNamespace(calibration=SimpleNamespace(plane_heights_mm=(0.0, 1.87)))
    return SimpleNamespace(has_truth=truth, path=Path("r"), scene=scene,
                           manifest=SimpleNamespace(images=images))


@pytest.mark.parametrize(("truth", "targets", "fsss", "stereo"), [
    (True, True, "exact", "pinhole"),
    (False, True, "pinhole", "pinhole"),
    (False, False, "nominal", "pinhole"),
])
def test_calibration_auto_is_resolved_in_one_place(truth: bool, targets: bool, fsss: str,
                                                   stereo: str) -> None:
    run = _run(truth=truth, targets=targets)
    assert resolve_calibration(run, FSSSRunSettings()) == fsss
    assert resolve_calibration(run, StereoRunSettings()) == stereo
    assert resolve_calibration(run, StereoRunSettings(calibration="soloff")) == "soloff"


@pytest.mark.parametrize("cls", [FSSSRunSettings, StereoRunSettings])
def test_exact_cameras_without_truth_are_refused_naming_the_method(cls: type) -> None:
    settings = cls(calibration="exact")
    with pytest.raises(ValueError, match=rf"{settings.SECTION}\.calibration = 'exact' needs a "
                                         "rendered run"):
        resolve_calibration(_run(truth=False, targets=True), settings)


def test_fsss_refuses_soloff_on_every_path() -> None:
    with pytest.raises(ValueError, match=r"fsss\.calibration='soloff' is invalid"):
        FSSSRunSettings(calibration="soloff")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"--calibration soloff: FS-SS needs a pinhole"):
        _settings(_args("--calibration", "soloff"), PIVValidation())


def test_the_shared_part_is_validated_once_for_both_methods() -> None:
    """A bad shared value is refused by either method in the same words but its section."""
    for cls in (FSSSRunSettings, StereoRunSettings):
        section = cls.SECTION  # type: ignore[attr-defined]
        for kwargs, needle in (
                ({"roi": "all"}, f"{section}.roi='all' is invalid"),
                ({"index_error": 0.6}, f"{section}.index_error=0.6 is out of range"),
                ({"fcd": {"radius": 1}}, f"{section}.fcd.radius: unknown field"),
                ({"validation": 3}, f"{section}.validation=3 is invalid"),
                ({"window_px": (16, 16), "validation": {"windows_px": (32, 16)}},
                 f"{section}.window_px=(16, 16) is invalid with")):
            with pytest.raises(ValueError, match=re.escape(needle)):
                cls(**kwargs)
        made = cls(validation={"median_threshold": 3.0}, mask_files={"vertical": Path("m.png")})
        assert made.validation == PIVValidation(median_threshold=3.0)
        assert made.mask_files == {"vertical": "m.png"}


def test_the_first_window_is_a_pair_a_side_given_for_a_square() -> None:
    assert StereoRunSettings(initial_window_px=64).initial_window_px == (64, 64)  # type: ignore[arg-type]
    assert StereoRunSettings(initial_window_px=(48, 64)).initial_window_px == (48, 64)
    with pytest.raises(ValueError, match=r"stereo\.initial_window_px=\(16, 64\) is out of "
                                         r"range: must be >= the final window"):
        StereoRunSettings(window_px=(24, 24), initial_window_px=(16, 64))
