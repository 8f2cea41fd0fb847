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


def test_an_older_seeds_detectable_ck_is_derived_from_its_ci(scripts):
    """history_identification.detectable_ck: the k_fit column where a seed has it, else the
    same (t₀.₉₇₅ + t₀.₈₀)·SE from the jackknife CI's half-width (the library's formula)."""
    import math

    import numpy as np

    from histact.evaluation.k_fit import ratio_ci, ratio_detectable

    history_identification, _ = scripts
    n = np.array([3.0, -1.0, 4.0, 1.5, 9.0, 2.0, 0.5])
    d = np.array([1.0, 0.5, 2.0, 0.7, 3.0, 1.1, 0.4])
    low, high = ratio_ci(n, d)
    older = {"within_subjects": 7, "k_within_ci_low": low, "k_within_ci_high": high}
    assert history_identification.detectable_ck(older) == pytest.approx(
        ratio_detectable(n, d), rel=1e-12
    )
    assert history_identification.detectable_ck(older | {"k_within_detectable": 5.0}) == 5.0
    assert math.isnan(history_identification.detectable_ck(older | {"within_subjects": 1}))
