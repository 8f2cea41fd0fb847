"""The command line as a user meets it: every option's default shown in ``--help``; one meaning
per option name across commands; no internal words in help or ``plugins list``; ``--debug``,
``-v`` and ``-q`` anywhere; a closed pipe ends the output quietly; outputs honour the umask
(0644 under 022) without the process's umask being changed."""

from __future__ import annotations

import argparse
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from histact.cli import COMMANDS, build_parser, main

#: Actions that take no value, so have no default to show.
NO_VALUE = (argparse._HelpAction, argparse._VersionAction, argparse._StoreTrueAction,
            argparse._StoreFalseAction, argparse._StoreConstAction, argparse._CountAction,
            argparse._SubParsersAction)  # fmt: skip
#: Words of the project's own notes that mean nothing to a user ("issue 13", not "tissue").
INTERNAL = re.compile(r"seed 0|seed paper|section [23]\b|\bissue \d|Until the full|"
                      r"does not exist yet|arrives with")  # fmt: skip


def _commands() -> list[tuple[list[str], argparse.ArgumentParser]]:
    """Every command and sub-command path with its parser (``model info``, ...)."""
    parser = build_parser(None)
    found = []

    def walk(path, node):
        for action in node._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, child in action.choices.items():
                    found.append(([*path, name], child))
                    walk([*path, name], child)

    walk([], parser)
    return found


def _in_required_group(parser: argparse.ArgumentParser, action: argparse.Action) -> bool:
    return any(g.required and action in g._group_actions for g in parser._mutually_exclusive_groups)


def _help(path: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        main([*path, "--help"])
    assert stop.value.code == 0
    return capsys.readouterr().out


def _words(text: str) -> str:
    """Help text without its line breaks (argparse may break a line after a hyphen)."""
    return " ".join(text.split()).replace("- ", "-")


def test_every_option_shows_its_default(capsys):
    """``histact <every command> --help``: each option that takes a value and may be left out
    says its default in the help the user sees."""
    commands = _commands()
    assert {p[0] for p, _ in commands} == {name for name, _, _ in COMMANDS}
    checked = 0
    for path, parser in commands:
        shown = _words(_help(path, capsys))
        for action in parser._actions:
            if (
                isinstance(action, NO_VALUE)
                or action.required
                or _in_required_group(parser, action)
            ):
                continue
            if not action.option_strings and action.nargs not in ("?", "*"):
                continue  # a required positional
            text = _words(parser._get_formatter()._format_action(action))
            assert text in shown, (path, action.dest)
            # an option needed unless another is given says so instead of a default
            assert "default" in text or "required unless" in text, (
                f"histact {' '.join(path)}: {text}"
            )
            checked += 1
    assert checked > 60


def test_one_meaning_per_option_name():
    """An option name shared by several commands is the same kind of option in each (the same
    destination, number of values and kind of value), and --coordinates is always a motion."""
    uses: dict[str, list[tuple[str, argparse.Action]]] = {}
    for path, parser in _commands():
        for action in parser._actions:
            for option in action.option_strings:
                if option.startswith("--"):
                    uses.setdefault(option, []).append((" ".join(path), action))
    shared = {o: u for o, u in uses.items() if len(u) > 1}
    assert {"--model", "--out", "--coordinates", "--time", "--emg", "--so"} <= set(shared)
    for option, actions in shared.items():
        kinds = {
            (a.dest.removeprefix("setting:"), str(a.nargs), type(a).__name__) for _, a in actions
        }
        assert len(kinds) == 1, (option, kinds)
    for where, action in shared["--coordinates"]:
        assert "task" not in action.help and "coordinate" in action.help, where
    for where, action in shared["--time"]:
        assert action.metavar == ("A", "B"), where


def test_no_internal_words_in_help_or_plugins_list(capsys):
    for path, _ in _commands():
        text = " ".join(_help(path, capsys).split())
        assert not INTERNAL.search(text), (path, INTERNAL.search(text))
    assert main(["plugins", "list"]) == 0
    listed = capsys.readouterr().out
    assert "Kosterina" in listed
    assert not INTERNAL.search(listed), INTERNAL.search(listed)


def test_debug_verbose_quiet_anywhere(tmp_path, capsys):
    missing = str(tmp_path / "nothing.trc")
    for argv in (["--debug", "inspect", missing], ["inspect", "--debug", missing],
                 ["inspect", missing, "--debug"]):  # fmt: skip
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "Traceback" in err and "error:" in err, argv
    assert main(["inspect", missing]) == 2
    assert "Traceback" not in capsys.readouterr().err
    for argv in (["-q", "plugins", "list"], ["plugins", "-q", "list"], ["plugins", "list", "-v"]):
        assert main(argv) == 0, argv
    capsys.readouterr()


def test_closed_pipe_exits_quietly():
    """``histact plugins list | head -1``: one line, no BrokenPipeError traceback, exit 0."""
    done = subprocess.run(
        f"{sys.executable} -m histact plugins list | head -1; echo status=${{PIPESTATUS[0]}}",
        shell=True, executable="/bin/bash", capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    lines = done.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith("kosterina2013"), done.stdout
    assert lines[1] == "status=0"
    assert "Traceback" not in done.stderr and "BrokenPipe" not in done.stderr, done.stderr


def test_umask_read_without_changing_it(monkeypatch):
    from histact.io import atomic

    def refuse(mask):
        raise AssertionError("os.umask called: that changes the umask of every thread")

    mask = os.umask(0o022)
    os.umask(mask)
    monkeypatch.setattr(os, "umask", refuse)
    assert atomic._current_umask() == mask
    assert atomic.readable_mode() == 0o666 & ~mask


UMASK_SCRIPT = """
import os, sys
os.umask(int(sys.argv[1], 8))
from pathlib import Path
from histact.cli import main
from histact.subjects.settings import SubjectsSettings
from histact.subjects.synthetic import generate_subjects
out = Path(sys.argv[2])
generate_subjects(out / "raw", SubjectsSettings(subjects=1, workers=1), trials=["static_01"])
c3d = str(out / "raw" / "S01" / "static_01.c3d")
assert main(["-q", "import", c3d, "--out", str(out / "imported")]) == 0
assert main(["-q", "plugins", "list"]) == 0
"""


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_outputs_honour_the_umask(tmp_path, umask):
    """A synthetic subject (C3D and truth files) and an import, made in a process with
    ``umask``: every file has mode 0o666 & ~umask (0644 under 022), every directory
    0o777 & ~umask."""
    done = subprocess.run([sys.executable, "-c", UMASK_SCRIPT, oct(umask), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"static_01.c3d", "markers.trc", "grf.mot", "trial.json"}
    for path in files:
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path
    for path in [p for p in tmp_path.rglob("*") if p.is_dir()]:
        assert stat.S_IMODE(path.stat().st_mode) == 0o777 & ~umask, path
    assert not [p for p in tmp_path.rglob(".*")]  # no staging left


def test_report_directory_honours_the_umask(tmp_path):
    from histact.evaluation.compare import ComparisonRow
    from histact.evaluation.report import write_report
    from histact.io.atomic import readable_mode

    row = ComparisonRow("S01", "squat_01", "squat", "TibAnt", "r", "tib_ant_r", "R_TibAnt", 10,
                        0.1, 0.09)  # fmt: skip
    write_report(tmp_path / "report", rows=[row], figures=False)
    for path in Path(tmp_path / "report").rglob("*"):
        if path.is_file():
            assert stat.S_IMODE(path.stat().st_mode) == readable_mode(), path
