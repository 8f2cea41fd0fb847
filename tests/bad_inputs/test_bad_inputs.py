"""Every case of the corpus (:mod:`cases`) through the command line, in-process
(``histact.cli.main``): the exit code, one clear line, no traceback, nothing half-written."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from cases import CASES, Run
from good_files import make_good

from histact.cli import main


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return make_good(tmp_path_factory.mktemp("good"))


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _leftovers(folder: Path) -> list[Path]:
    """Temporary files or staging folders of histact's all-or-none writes."""
    return [p for p in folder.rglob(".*") if p.name.endswith(".tmp")]


def _call(run: Run, capsys, monkeypatch, *flags: str) -> tuple[int, str]:
    capsys.readouterr()
    with monkeypatch.context() as patched:
        if run.patch is not None:
            run.patch(patched)
        code = main([*flags, *run.argv])
    return code, capsys.readouterr().err


def test_the_corpus_has_forty_cases_or_more():
    assert len(CASES) >= 40, len(CASES)


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_input(name, good, tmp_path, capsys, monkeypatch):
    folder = tmp_path / "case"
    folder.mkdir()
    run = CASES[name](good, folder)
    kept = {path: _digest(path) for path in run.kept}
    code, err = _call(run, capsys, monkeypatch)

    assert "Traceback" not in err, err
    assert code == run.code, err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    if run.code == 2:
        assert len(errors) == 1, err
        line = errors[0]
        assert run.names in line, line
        assert run.says.lower() in line.lower(), line
        assert "\n" not in line and len(line) < 600, line
    else:
        assert not errors, err
    if run.warns:
        warnings = [line for line in err.splitlines() if line.startswith("warning:")]
        assert any(run.warns in line for line in warnings), err
    if run.same_as is not None:
        ours, reference = run.same_as
        assert ours.read_text(encoding="utf-8") == reference.read_text(encoding="utf-8")
    for path in run.absent:
        assert not path.exists(), f"{path} was written"
    for path, digest in kept.items():
        assert _digest(path) == digest, f"{path} changed"
    assert not _leftovers(tmp_path), _leftovers(tmp_path)


@pytest.mark.parametrize(
    "name", ["c3d_truncated", "out_folder_under_a_file", "disk_full_during_import"]
)
def test_debug_shows_the_traceback(name, good, tmp_path, capsys, monkeypatch):
    folder = tmp_path / "case"
    folder.mkdir()
    run = CASES[name](good, folder)
    code, err = _call(run, capsys, monkeypatch, "--debug")
    assert code == 2
    assert "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1].startswith("error:")


def test_an_interrupt_exits_130(monkeypatch, capsys):
    import histact.cli.inspect

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(histact.cli.inspect, "run", interrupted)
    assert main(["inspect", "anything.trc"]) == 130
    assert capsys.readouterr().err.strip() == "error: interrupted"


def test_the_exit_codes_are_documented():
    from histact import cli

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text(encoding="utf-8")
    table = readme.split("### Exit codes", 1)[1].split("\n\n", 1)[0]
    codes = {int(line.split("|")[1]) for line in table.splitlines() if line[2:3].isdigit()}
    assert codes == {cli.EXIT_OK, cli.EXIT_FAILED, cli.EXIT_REFUSED, cli.EXIT_INTERRUPTED}
    assert all(str(code) in cli.EXIT_CODES_HELP for code in codes)
