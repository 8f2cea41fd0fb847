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
        (["--within-seeds", "1"], "--within-seeds needs --within"),
        (["--within", "--subject-set", "height_m=1.7"], "is not NAME=VALUE with NAME one of"),
        (["--within", "--truth-set", "crosstalk=none"], "'crosstalk=none' needs a number"),
        (["--within", "--truth-set", "k_hist_file=a.toml"], "is not NAME=VALUE"),
        (["--within", "--truth-set", "k_hist=30"], "is not NAME=VALUE"),
        (["--scale", "--k", "30", "--emg-forward"], "--emg-forward needs --ingredients"),
    ],
    ids=[
        "scale-without-history",
        "ingredients-without-scale",
        "within-seeds-without-within",
        "subject-field-not-offered",
        "truth-value-not-a-number",
        "truth-setting-not-a-number-field",
        "truth-k-set-by-its-own-option",
        "emg-forward-without-ingredients",
    ],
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


def _seed(folder: Path, condition: str, seed: int, k: float, p: float, c: float = 1.0) -> None:
    import json

    done = folder / condition / f"seed_{seed:03d}" / "done.json"
    done.parent.mkdir(parents=True)
    fit = {"movement": "squat", "muscle": "RecFem", "k_within": k, "p_within": p}
    done.write_text(json.dumps({"c": c, "k_fit": [fit]}), encoding="utf-8")


def test_chain_vs_truth_pairs_the_seeds_and_refuses_what_it_cannot_read(tmp_path, capsys):
    """validation/chain_vs_truth.py: plain rejections (p < 0.05), found (p < 0.05 and K̂ > 0),
    within 25 % of c·K and the per-seed chain/twin ratio from two runs' done.json; a missing
    folder or one without plain seeds is one line and exit 2."""
    sys.path.insert(0, str(VALIDATION))
    try:
        import chain_vs_truth
    finally:
        sys.path.remove(str(VALIDATION))
    chain, twin = tmp_path / "chain", tmp_path / "twin"
    for seed, (k_chain, k_twin) in enumerate([(20.0, 25.0), (30.0, 30.0)], start=1):
        _seed(chain, "plain", seed, 1.0, 0.01 if seed == 1 else 0.5)
        _seed(twin, "plain", seed, -1.0, 0.5)
        _seed(chain, "history_K30", seed, k_chain, 0.01)
        _seed(twin, "history_K30", seed, k_twin, 0.2)
    assert chain_vs_truth.main(["--chain", str(chain), "--truth", str(twin)]) == 0
    row = capsys.readouterr().out.splitlines()[-1].split(" | ")
    assert row[0] == "| squat RecFem"
    assert row[1] == "1/2 / 0/2"  # plain rejections: chain / truth
    assert row[3] == "1.00 / 0.00"  # found at c·K = 30: p < 0.05 and K̂ > 0
    assert row[5] == "0.50 / 1.00"  # within 25 % of 30: 20 is not, 25 and 30 are
    assert row[6] == "0.90 (0.82–0.98) |"  # ratios 0.8 and 1.0
    half = tmp_path / "half"  # c = 0.5: the truth's c·K is 15, so 20 and 30 are not within 25 %
    for seed, k in ((1, 16.0), (2, 30.0)):
        _seed(half, "plain", seed, 0.0, 0.5)
        _seed(half, "history_K30", seed, k, 0.01, c=0.5)
    assert chain_vs_truth.main(["--chain", str(half), "--truth", str(half)]) == 0
    assert capsys.readouterr().out.splitlines()[-1].split(" | ")[5] == "0.50 / 0.50"
    for options, message in (
        (["--chain", str(tmp_path / "nowhere"), "--truth", str(twin)], "no such run folder"),
        (["--chain", str(tmp_path), "--truth", str(twin)], "no finished plain seeds"),
    ):
        with pytest.raises(SystemExit) as stop:
            chain_vs_truth.main(options)
        assert stop.value.code == 2 and message in capsys.readouterr().err


def test_prune_is_refused_for_truth_inputs_whose_units_it_would_remove(scripts, tmp_path, capsys):
    history_identification, _ = scripts
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        history_identification.main(["--out", str(out), "--inputs", "truth", "--prune"])
    assert stop.value.code == 2
    assert "--prune needs --inputs pipeline" in capsys.readouterr().err
    assert not out.exists()


def test_a_seed_records_the_method_its_study_ran(scripts, tmp_path):
    """history_identification.study_method: the SO cost and ID low-pass from the study's own
    study.json (what one_seed checks against what it asked for, and records), so a study
    that ran the stages' OpenSim defaults is not recorded as the volume cost."""
    import json

    history_identification, _ = scripts
    (tmp_path / "study.json").write_text(
        json.dumps({"config": {"so": {"cost": "uniform"}, "id": {"lowpass_hz": None}}}),
        encoding="utf-8",
    )
    assert history_identification.study_method(tmp_path) == {
        "cost": "uniform",
        "lowpass_hz": None,
    }


def test_truth_overrides_reach_the_settings_and_every_drawn_subject(scripts, monkeypatch):
    """``--truth-set`` goes into the generator's settings, ``--subject-set`` into every subject
    it draws (``mvic_share`` for every channel), the rest of the subject as drawn."""
    history_identification, _ = scripts
    import histact.subjects.synthetic as synthetic
    from histact.subjects.cohort import EMG_CHANNELS, make_subject

    truth_set, subject_set = history_identification.truth_overrides(
        ["crosstalk=0", "emg_noise=0.02"], ["mvic_share=1", "sway_amplitude_m=0"]
    )
    job = {"k": 0.0, "seed": 3, "subjects": 2, "c": 1.0, "truth_settings": truth_set}
    settings = history_identification._settings(job)
    assert (settings.crosstalk, settings.emg_noise, settings.seed) == (0.0, 0.02, 3)
    monkeypatch.setattr(synthetic, "make_subject", synthetic.make_subject)  # restored after
    history_identification.use_subject_overrides(subject_set)
    history_identification.use_subject_overrides(subject_set)  # replaces, does not stack
    drawn, original = synthetic.make_subject(2, 3), make_subject(2, 3)
    assert drawn.mvic_share == dict.fromkeys(EMG_CHANNELS, 1.0)
    assert min(original.mvic_share.values()) < 1.0
    assert drawn.sway_amplitude_m == 0.0 < original.sway_amplitude_m
    assert (drawn.height_m, drawn.emg_gain_volts) == (original.height_m, original.emg_gain_volts)
    history_identification.use_subject_overrides({})  # the generator's own draws again
    assert synthetic.make_subject(2, 3) == original


def test_history_identification_refuses_a_truth_setting_it_cannot_use(scripts, tmp_path, capsys):
    history_identification, _ = scripts
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as stop:
        history_identification.main(["--out", str(out), "--subject-set", "mvic_share=full"])
    assert stop.value.code == 2
    assert "--subject-set: 'mvic_share=full' needs a number" in capsys.readouterr().err
    assert not out.exists()


def test_the_truths_changes_are_named_in_the_run_header(scripts):
    history_identification, _ = scripts
    plain = {"seed": 1}
    changed = {"seed": 2, "truth_settings": {"marker_noise_mm": 0.0}}
    assert history_identification.truth_changes_text([plain, plain]) == ""
    text = history_identification.truth_changes_text([changed])
    assert text == ' Truth changed from the generator\'s: {"marker_noise_mm": 0.0}.'
    assert "{}" in history_identification.truth_changes_text([plain, changed])  # a mixed folder


def test_the_within_split_adds_up_to_the_librarys_within_cycle_estimate(scripts):
    """k_bias.py --within-seeds: per group, the residual's terms pooled over the subjects are
    the library's within-cycle c·K̂ (histact.evaluation.k_fit.within_cycle_fit), and the
    EMG's part plus SO's part is the residual's (2 plain subjects, the heel raise)."""
    history_identification, k_bias = scripts
    from histact.evaluation.k_fit import within_cycle_fit

    job = {"k": 0.0, "c": 1.0, "seed": 1, "subjects": 2, "trials": ["heel_raise_01"],
           "cycles": None, "stride": 8, "designs": [history_identification.FIT_DESIGN]}  # fmt: skip
    records, units = [], []
    for index in (1, 2):
        collected = []
        history_identification.evaluate_subject_from_truth(index, job, collect=collected)
        for data, trial, _, evaluation in collected:
            time, cycles = trial.point_time[::8], evaluation.record["windows"]["cycles_s"]
            terms = k_bias.within_terms(data, trial, evaluation, time, cycles, 8)
            records += [t | {"seed": 1} for t in terms]
            units += evaluation.units
    assert {r["muscle"] for r in records} == {"MedGas", "Sol"}
    for r in records:
        assert r["N_emg"] + r["N_so"] == pytest.approx(r["N_r"], rel=1e-9, abs=1e-12)
    sums = k_bias.subject_sums(records, ("N_r", "xx"))
    for (_, group, _), per in sums.items():
        if group == "pooled":
            continue
        n, d = (sum(v[i] for v in per.values()) for i in (0, 1))
        library = within_cycle_fit([u for u in units if u.paper == group])
        assert n / d == pytest.approx(library.k_within, rel=1e-9)


def test_the_forward_unit_gives_back_the_work_of_the_inverse_it_is_driven_from(scripts):
    """k_bias.forward_unit (--emg-forward): the model's Thelen unit driven forward by the
    excitation that histact.muscle.simulation.inverse_activation finds for a demanded force
    gives that force's activation and work back (2 s of a length and force cycle), once the
    first 0.1 s are past: the forward run starts from isometric equilibrium, the inverse's fibre
    is already moving there (about 0.47 J of this cycle's 29 J of positive and negative work)."""
    import numpy as np

    from histact.model.osim import load_model
    from histact.muscle.simulation import inverse_activation
    from histact.muscle.variants import thelen2003_stack
    from histact.resources import DEFAULT_MODEL

    _, k_bias = scripts
    muscle = next(m for m in load_model(DEFAULT_MODEL).muscles if m.name == "med_gas_r")
    time = np.arange(401) / 200.0
    length = muscle.tendon_slack_length + muscle.optimal_fiber_length + 0.01 * np.sin(np.pi * time)
    force = muscle.max_isometric_force * (0.3 + 0.1 * np.sin(2 * np.pi * time))
    inverse = inverse_activation(thelen2003_stack([muscle]), time, length[:, None], force[:, None])
    power = force[1:] * inverse.fiber_velocity[1:, 0]
    work = np.concatenate([[0.0], np.cumsum(power / 200.0)])
    w, a, capacity = k_bias.forward_unit(muscle, time, length, inverse.excitation[:, 0])
    gross = np.sum(np.abs(power)) / 200.0
    assert 25.0 < gross < 35.0  # J
    settled = slice(20, None)  # after 0.1 s
    drift = (w[settled] - w[20]) - (work[settled] - work[20])
    assert np.max(np.abs(drift)) < 0.005 * gross
    np.testing.assert_allclose(a[settled], inverse.activation[settled, 0], atol=1e-3)
    assert np.all(capacity > 0)
