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
    [["--cycles", "1"], ["--inputs", "truth", "--cycles", "1"]],
    ids=["one-cycle-pipeline", "one-cycle-truth"],
)
def test_history_identification_refuses_cycles_it_cannot_run(scripts, tmp_path, capsys, options):
    history_identification, _ = scripts
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        history_identification.main(["--out", str(out), *options])
    assert stop.value.code == 2
    assert "--cycles needs at least 2 cycles" in capsys.readouterr().err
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


def test_prune_keeps_what_the_report_and_the_split_read(scripts, tmp_path):
    """history_identification.prune_seed: a finished seed keeps its records, its trials'
    evaluation and SO activation and the truth's activation; C3D files, the other OpenSim
    files and the cached solves go, with the folders they leave empty; an unfinished seed
    (no done.json) is left whole, to be resumed."""
    history_identification, _ = scripts
    kept = [
        "done.json",
        "raw/subjects.json",
        "raw/S01/truth/squat_01/activation.sto",
        "study/study.json",
        "study/report/stats.csv",
        "study/S01/squat_01/so/activation.sto",
        "study/S01/squat_01/evaluation/leave-one-out/k_units.npz",
        "study/S01/squat_01/evaluation/leave-one-out/evaluation.json",
        "study/S01/squat_01/evaluation/leave-one-out/rows.csv",
    ]
    gone = [
        "raw/S01/squat_01.c3d",
        "raw/S01/truth/squat_01/force.sto",
        "study/S01/squat_01/ik.mot",
        "study/S01/squat_01/so/force.sto",
        "study/S01/squat_01/evaluation/leave-one-out/solves.npz",
        "study/S01/squat_01/history/activation_mod.sto",
    ]
    for seed, names in (("done", kept + gone), ("running", gone)):
        for name in names:
            path = tmp_path / seed / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(b"x" * 10)
    removed = history_identification.prune_seed(tmp_path / "done")
    assert removed == 10 * len(gone)
    assert all((tmp_path / "done" / name).is_file() for name in kept)
    assert not any((tmp_path / "done" / name).exists() for name in gone)
    assert not (tmp_path / "done" / "study" / "S01" / "squat_01" / "history").exists()
    assert history_identification.prune_seed(tmp_path / "running") == 0
    assert all((tmp_path / "running" / name).is_file() for name in gone)


def test_so_options_are_set_in_the_generated_configs_so_table(scripts, tmp_path):
    """history_identification.set_so_options: the generated study.toml's [so] cost is
    replaced (not a second [so] table, which TOML refuses), a key [so] lacks is added, and
    the other tables are untouched; the result resolves to the asked options."""
    from histact.study import read_config
    from histact.subjects.settings import SubjectsSettings
    from histact.subjects.synthetic import study_config_text

    history_identification, _ = scripts
    config = tmp_path / "study.toml"
    config.write_text(study_config_text(SubjectsSettings(), ["squat_01"]), encoding="utf-8")
    history_identification.set_so_options(
        config, {"cost": "stress", "fiber_kinematics": "elastic_tendon"}
    )
    resolved = read_config(config)
    assert resolved.so.cost == "stress" and resolved.so.fiber_kinematics == "elastic_tendon"
    assert resolved.id.lowpass_hz == 6.0 and resolved.history.params["K_hist"] == 10.0
    assert config.read_text(encoding="utf-8").count("[so]") == 1
    history_identification.set_so_options(config, {})  # nothing asked: nothing changed
    assert read_config(config).so.cost == "stress"
