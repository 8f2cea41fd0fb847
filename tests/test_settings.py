"""histact.settings: one declaration per parameter gives the checks, the CLI options (with their
defaults shown), the TOML table and the record; and every stage's Settings follows it."""

from __future__ import annotations

import argparse
import dataclasses
import subprocess
import sys
from dataclasses import dataclass

import pytest

from histact.errors import HistactError
from histact.settings import (
    SettingError,
    Settings,
    add_arguments,
    from_arguments,
    option_name,
    setting,
)


@dataclass(frozen=True)
class Example(Settings):
    section = "example"

    rate_hz: float = setting(6.0, "a rate", unit="Hz", above=0.0)
    cutoff_hz: float | None = setting(None, "a cut-off", unit="Hz", above=0.0, none="no filter")
    count: int = setting(3, "a count", minimum=1, maximum=10)
    mode: str = setting("fast", "a mode", choices=("fast", "slow"))
    flag: bool = setting(True, "a flag")
    window: tuple[float, float] | None = setting(None, "a window", unit="s", option="--time")
    names: tuple[str, ...] = setting((), "some names")
    table: dict[str, float] = setting({"a": 1.0}, "config only")
    hidden: str = setting("x", "not on the command line", option="")


def _parser():
    parser = argparse.ArgumentParser(prog="example")
    add_arguments(parser, Example)
    return parser


def test_values_are_coerced_and_checked_on_construction():
    made = Example(rate_hz=5, count=4.0, names=["a", "b"], window=[0, 1])
    assert made.rate_hz == 5.0 and isinstance(made.rate_hz, float)
    assert made.count == 4 and isinstance(made.count, int)
    assert made.names == ("a", "b") and made.window == (0.0, 1.0)
    for changes, message in (
        ({"rate_hz": 0.0}, "example.rate_hz must be greater than 0"),
        ({"rate_hz": "6"}, "example.rate_hz must be a number"),
        ({"count": 11}, "example.count must be at most 10"),
        ({"count": 2.5}, "example.count must be an integer"),
        ({"mode": "medium"}, "example.mode must be one of fast, slow"),
        ({"flag": 1}, "example.flag must be true or false"),
        ({"window": (1.0,)}, "example.window must hold 2 values"),
        ({"rate_hz": None}, "example.rate_hz must be given"),
        ({"table": {"a": "x"}}, "example.table.a must be a number"),
    ):
        with pytest.raises(SettingError) as error:
            Example(**changes)
        assert f"{error.value.source} {error.value.message}".startswith(message)
    # Mutable defaults are per instance.
    one, two = Example(), Example()
    assert one.table == two.table and one.table is not two.table


def test_toml_tables_refuse_unknown_keys_and_name_the_file():
    made = Example.from_mapping({"cutoff_hz": "none", "mode": "slow"}, "study.toml")
    assert made.cutoff_hz is None and made.mode == "slow" and made.rate_hz == 6.0
    with pytest.raises(HistactError) as error:
        Example.from_mapping({"rates": 1}, "study.toml")
    assert error.value.source == "study.toml"
    assert "unknown key(s) in [example]: rates" in error.value.message
    with pytest.raises(HistactError, match=r"example\.count must be at least 1") as error:
        Example.from_mapping({"count": 0}, "study.toml")
    assert error.value.source == "study.toml"
    assert Example().to_dict()["window"] is None and Example(names=("a",)).to_dict()["names"] == [
        "a"
    ]


def test_command_line_options_show_every_default_and_keep_unset_ones():
    text = " ".join(_parser().format_help().split())
    assert "(default: 6 Hz)" in text and "(default: none (no filter))" in text
    assert "(default: fast)" in text and "(default: yes)" in text and "--no-flag" in text
    assert "--time" in text and "--hidden" not in text and "--table" not in text
    args = _parser().parse_args(["--count", "5", "--no-flag", "--cutoff-hz", "none"])
    made = from_arguments(args, Example, base=Example(rate_hz=2.0))
    assert (made.count, made.flag, made.cutoff_hz, made.rate_hz) == (5, False, None, 2.0)
    args = _parser().parse_args(["--cutoff-hz", "10", "--time", "0.5", "1.5"])
    made = from_arguments(args, Example)
    assert made.cutoff_hz == 10.0 and made.window == (0.5, 1.5)
    with pytest.raises(HistactError) as error:
        from_arguments(_parser().parse_args(["--count", "0"]), Example)
    assert (error.value.source, error.value.message) == ("--count", "must be at least 1, not 0")
    with pytest.raises(SystemExit):
        _parser().parse_args(["--mode", "medium"])


def _stage_settings():
    from histact.stages import compare, emg, history, id, ik, import_trial, report, scale, so

    return (
        import_trial.ImportSettings,
        scale.ScaleSettings,
        ik.IKSettings,
        id.IDSettings,
        emg.EmgSettings,
        so.SOSettings,
        history.HistorySettings,
        compare.CompareSettings,
        report.ReportSettings,
    )


def _documented_settings():
    from histact.stages.subjects import SubjectsSettings

    return (*_stage_settings(), SubjectsSettings)


def test_every_stage_setting_is_documented_in_the_api_page():
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text(encoding="utf-8")
    for cls in _documented_settings():
        heading = f"### `[{cls.section}]` {cls.__name__}"
        assert heading in page, heading
        part = page.split(heading, 1)[1].split("###", 1)[0]
        rows = {line.split("|")[1].strip() for line in part.splitlines() if line.startswith("| ")}
        assert rows - {"setting", "---"} == {f.name for f in dataclasses.fields(cls)}, cls.__name__
        for field in dataclasses.fields(cls):
            option = option_name(field)
            if option is not None:
                assert f"`{option}" in part, (cls.__name__, option)


def test_one_default_per_parameter_across_command_and_study():
    """The study config's sections are the stages' Settings themselves."""
    from histact.study import SECTIONS, StudyConfig

    config = StudyConfig()
    for cls in _stage_settings():
        if cls.section == "scale":  # the study's [scale] picks the trial; ScaleSettings runs it
            continue
        assert SECTIONS[cls.section] is cls
        assert config.section(cls.section) == cls()


def test_help_and_version_do_not_import_the_heavy_libraries():
    code = (
        "import sys; from histact.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "print(sorted(m for m in ('scipy', 'matplotlib', 'pandas', 'numpy') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_public_functions_have_numpydoc_sections_naming_every_parameter():
    """docs/api.md's functions: numpydoc ``Parameters`` (each argument of the signature, in
    order) and ``Returns`` sections."""
    import inspect
    import re

    import histact
    from histact import api

    assert set(api.__all__) <= set(histact.__all__)
    for name in api.__all__:
        function = getattr(histact, name)
        doc = inspect.getdoc(function)
        assert doc and "\nParameters\n----------\n" in doc, name
        assert "\nReturns\n-------\n" in doc, name
        section = doc.split("\nParameters\n----------\n", 1)[1].split("\nReturns\n", 1)[0]
        documented = re.findall(r"^(\*{0,2}\w+)(?: : |$)", section, re.M)
        expected = [
            ("**" if p.kind is p.VAR_KEYWORD else "") + p.name
            for p in inspect.signature(function).parameters.values()
        ]
        assert documented == expected, name
