"""The kept validation scripts (validation/, out of the suite's long runs) refuse bad options
with one line and exit 2 before they write anything."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

VALIDATION = Path(__file__).resolve().parents[1] / "validation"


@pytest.fixture(scope="module")
def scripts():
    sys.path.insert(0, str(VALIDATION))
    try:
        import history_identification
        import k_bias

        yield history_identification, k_bias
    finally:
        sys.path.remove(str(VALIDATION))


@pytest.mark.parametrize(
    "options",
    [["--cycles", "10"], ["--inputs", "truth", "--cycles", "1"]],
    ids=["cycles-without-truth-inputs", "one-cycle"],
)
def test_history_identification_refuses_cycles_it_cannot_run(scripts, tmp_path, capsys, options):
    history_identification, _ = scripts
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        history_identification.main(["--out", str(out), *options])
    assert stop.value.code == 2
    assert "--cycles needs --inputs truth and at least 2 cycles" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--scale", "--k", "0"], "--scale needs a history truth"),
        (["--ingredients", "--k", "30"], "--ingredients needs --scale"),
    ],
    ids=["scale-without-history", "ingredients-without-scale"],
)
def test_k_bias_refuses_options_it_cannot_run(scripts, capsys, options, message):
    _, k_bias = scripts
    with pytest.raises(SystemExit) as stop:
        k_bias.main(options)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err


def test_chain_split_refuses_a_missing_run_and_reads_an_empty_one(tmp_path, capsys):
    sys.path.insert(0, str(VALIDATION))
    try:
        import chain_split
    finally:
        sys.path.remove(str(VALIDATION))
    with pytest.raises(SystemExit) as stop:
        chain_split.main([str(tmp_path / "nothing")])
    assert stop.value.code == 2
    assert "no such run folder" in capsys.readouterr().err
    assert chain_split.main([str(tmp_path)]) == 0  # no seeds: nothing printed
    assert capsys.readouterr().out == ""
