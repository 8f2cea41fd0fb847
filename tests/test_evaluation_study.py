"""A finished study's folder evaluated under the designs (histact.evaluation.study_evaluation,
histact fit-k, histact compare --study)."""

import csv
import json
import math

import numpy as np
import pytest

from histact.cli import main
from histact.evaluation.designs import DesignSettings
from histact.evaluation.report import read_k_curves
from histact.evaluation.study_evaluation import (
    K_FIT_OUTPUTS,
    evaluate_study,
    write_study_evaluation,
)
from histact.io.sto import write_sto
from histact.model.osim import load_model
from histact.resources import DEFAULT_MODEL
from histact.subjects.model_trials import squat_files
from histact.tables import TimeSeriesTable

CHANNELS = ("R_TA", "L_TA", "R_Soleus", "L_Soleus", "RF_R", "RF_L", "R_MG", "L_MG")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Two 'subjects' doing the default model's own squat (21 frames), EMG made up."""
    return make_study(tmp_path_factory.mktemp("study"))


def make_study(root, so=None, cycles=1):
    """:func:`study`'s folder in ``root``, its config's ``[so]`` updated by ``so``, with
    ``cycles`` squats of 2 s (20 frames each) a trial."""
    model = load_model(DEFAULT_MODEL)
    trials, subjects = [], {}
    for k, subject in enumerate(("S01", "S02")):
        folder = root / subject / "squat_01"
        folder.mkdir(parents=True)
        ik, grf, _ = squat_files(
            model, folder, np.linspace(0.0, 2.0 * cycles, 20 * cycles + 1), period=2.0
        )
        (folder / "ik.mot").write_bytes(ik.read_bytes())
        (folder / "grf.mot").write_bytes(grf.read_bytes())
        time = np.arange(-0.1, 2.0 * cycles + 0.1, 0.001)
        rng = np.random.default_rng(k)
        values = (
            0.3 + 0.2 * np.sin(np.pi * time[:, None]) ** 2 + rng.normal(0, 0.01, (time.size, 8))
        )
        write_sto(folder / "emg.sto", TimeSeriesTable(time, CHANNELS, np.clip(values, 0, 1), "emg"))
        trials.append(
            {
                "subject": subject,
                "trial": "squat_01",
                "movement": "squat",
                "status": "ok",
                "outputs": str(folder),
            }
        )
        subjects[subject] = {"model": str(DEFAULT_MODEL)}
    record = {
        "config": {
            "emg": {"band": 0.1},
            "id": {"lowpass_hz": 6.0},
            "so": {"cost": "volume", **(so or {})},
            "history": {"plugin": "kosterina2013", "params": {"K_hist": 10.0}},
            "compare": {"pairs": {"squat": ["TibAnt", "RecFem"]}, "sides": ["r", "l"]},
            "model": {"muscle_map": "default"},
        },
        "subjects": subjects,
        "trials": trials,
    }
    (root / "study.json").write_text(json.dumps(record))
    return root


def test_every_trial_is_evaluated_once_and_pooled(study):
    results = evaluate_study(study, DesignSettings())
    assert [r["status"] for r in results] == ["ok", "ok"]
    again = evaluate_study(study, DesignSettings())
    assert [r["status"] for r in again] == ["kept", "kept"]  # resumable
    folder = study / "S01" / "squat_01" / "evaluation" / "leave-one-out"
    with open(folder / "rows.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["muscle"], r["side"]) for r in rows] == [
        ("TibAnt", "r"),
        ("TibAnt", "l"),
        ("RecFem", "r"),
        ("RecFem", "l"),
    ]
    assert all(r["design"] == "leave-one-out" and r["window"] == "movement" for r in rows)
    record = json.loads((folder / "evaluation.json").read_text())
    assert record["solves"] == 4 and record["windows"]["cycles_s"]
    summary = write_study_evaluation(study, ["leave-one-out"], bootstrap=50)
    assert {s["n_subjects"] for s in summary["stats"]} == {2}
    # One squat cycle per trial here: the within-cycle estimate refuses, and says why.
    assert all(f["within_note"].startswith("fewer than 2 cycles") for f in summary["k_fit"])
    assert not any(s["design"].endswith("+within-cycle") for s in summary["stats"])
    assert (study / "report" / "stats.csv").is_file()
    assert (study / "report" / "k_fit.csv").is_file()
    curves = read_k_curves(study / "report" / "k_curves.csv")  # the report's RMSE-vs-K figure
    assert [(c.movement, c.muscle) for c in curves] == [
        (f["movement"], f["muscle"]) for f in summary["k_fit"]
    ]
    text = (study / "report" / "evaluation.md").read_text()
    assert "Only c*K_hist is identifiable" in text
    assert "rigid-tendon fibres" in text  # what K's work is (k_fit.work_model_note)
    assert "K is read on the normalized EMG's scale" in text  # k_fit.NORMALIZATION_NOTE
    cost = json.loads((study / "study.json").read_text())["config"]["so"]["cost"]
    assert f"under its '{cost}' cost ([so] cost)" in text  # the sharing K is conditional on
    # the within-cycle note once, under the table, each row pointing at it
    k_table = text[text.index("| movement | muscle | c·K̂") :].split("\n\n")[0].splitlines()
    assert len(k_table) == 2 + 3 and all(" [1] |" in line for line in k_table[2:])
    assert text.count("fewer than 2 cycles") == 1
    assert "\n[1] fewer than 2 cycles in every trial and side: no within-cycle estimate.\n" in text
    # One cycle only: the split design cannot be built, and says why.
    split = evaluate_study(study, DesignSettings(design="split"))
    assert {r["status"] for r in split} == {"failed"}
    assert "two or more cycles" in split[0]["error"]


def test_fit_k_and_compare_study_commands(study, tmp_path, capsys):
    assert main(["fit-k", str(study), "--also", "paper", "--bootstrap", "50"]) == 0
    out = capsys.readouterr().out
    assert "only c*K_hist is identifiable" in out
    assert "rigid-tendon fibre work" in out
    assert "within-cycle: fewer than 2 cycles" in out  # why there is no within-cycle estimate
    text = (study / "report" / "evaluation.md").read_text()
    assert "design 'paper' is circular" in text
    assert (study / "report" / "k_fit.csv").is_file() and "not fitted" not in text
    # No report.html here, so none is rebuilt: the K curves are drawn beside evaluation.md.
    assert (study / "report" / "figures" / "k_fit.png").read_bytes()[:4] == b"\x89PNG"
    assert "![RMSE vs K](figures/k_fit.png)" in text
    assert (
        main(
            [
                "compare",
                "--study",
                str(study),
                "--design",
                "unbounded",
                "--out",
                str(tmp_path / "rows.csv"),
            ]
        )
        == 0
    )
    with open(tmp_path / "rows.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 8 and {r["design"] for r in rows} == {"unbounded"}
    # The report is this run's: fit-k's K files would belong to other stats.
    report = study / "report"
    assert not any((report / name).exists() for name in K_FIT_OUTPUTS)
    assert "K_hist was not fitted in this run" in (report / "evaluation.md").read_text()
    assert {r["design"] for r in csv.DictReader((report / "stats.csv").open())} == {"unbounded"}
    assert main(["compare", "--design", "paper", "--out", str(tmp_path / "x.csv")]) == 2


def test_fit_k_prints_the_within_cycle_estimate_and_what_it_could_detect():
    from histact.cli.fit_k import within_line

    row = {"k_within": 12.0, "k_within_ci_low": 2.5, "k_within_ci_high": 21.5,
           "p_within": 0.021, "k_within_detectable": 14.2, "within_note": ""}  # fmt: skip
    assert within_line(row) == (
        "; within-cycle 12 [2.5, 21.5], p = 0.021, 80% power from c*K = 14.2"
    )
    none = row | {"k_within": math.nan, "within_note": "fewer than 2 cycles in every trial"}
    assert within_line(none) == "; within-cycle: fewer than 2 cycles in every trial"
    one = row | {"k_within_ci_low": math.nan, "k_within_ci_high": math.nan,
                 "within_note": "one subject: no test over subjects"}  # fmt: skip
    assert within_line(one) == "; within-cycle 12 (one subject: no test over subjects)"
    left_out = row | {"within_note": "1 cycle(s) left out"}
    assert within_line(left_out).endswith("c*K = 14.2 (1 cycle(s) left out)")


def test_the_inverse_dynamics_is_read_back_under_its_key(study):
    """evaluation/inverse_dynamics.npz: the arrays of the inverse dynamics as computed (the
    same doubles), read back for the same model, motion, loads and low-pass, computed again for
    another low-pass or an unreadable file; an evaluation from it writes the same rows."""
    import shutil

    from histact.evaluation.evaluate import DYNAMICS_FILE, trial_dynamics

    folder = study / "S02" / "squat_01"
    model = load_model(DEFAULT_MODEL)
    computed = trial_dynamics(model, folder, DEFAULT_MODEL, 6.0)
    cache = folder / "evaluation" / DYNAMICS_FILE
    cache.unlink(missing_ok=True)
    written = trial_dynamics(model, folder, DEFAULT_MODEL, 6.0, cache=cache)
    assert cache.is_file()
    read = trial_dynamics(model, folder, DEFAULT_MODEL, 6.0, cache=cache)
    for a, b, c in zip(computed, written, read, strict=True):
        assert np.array_equal(a, b) and np.array_equal(a, c)
    other = trial_dynamics(model, folder, DEFAULT_MODEL, 3.0, cache=cache)
    assert not np.array_equal(other[1], computed[1])  # another low-pass: computed again
    cache.write_bytes(b"PK\x03\x04 cut short")
    again = trial_dynamics(model, folder, DEFAULT_MODEL, 6.0, cache=cache)
    assert all(np.array_equal(a, b) for a, b in zip(computed, again, strict=True))

    design = folder / "evaluation" / "unbounded"
    shutil.rmtree(design, ignore_errors=True)
    evaluate_study(study, DesignSettings(design="unbounded"))  # the dynamics read back
    rows = (design / "rows.csv").read_bytes()
    shutil.rmtree(folder / "evaluation")  # nothing kept: computed
    evaluate_study(study, DesignSettings(design="unbounded"))
    assert (design / "rows.csv").read_bytes() == rows


def test_an_elastic_tendon_study_says_what_its_k_is(study, tmp_path, capsys):
    """``[so] fiber_kinematics = "elastic_tendon"``: the same activations, another x (the
    fibres behind the stretched tendons), and evaluation.md and fit-k say so."""
    elastic = make_study(tmp_path / "elastic", so={"fiber_kinematics": "elastic_tendon"})
    evaluate_study(study, DesignSettings())
    evaluate_study(elastic, DesignSettings())
    folder = ("S01", "squat_01", "evaluation", "leave-one-out")
    rows = [
        list(csv.DictReader(s.joinpath(*folder, "rows.csv").read_text().splitlines()))
        for s in (study, elastic)
    ]
    assert [r["rmse_A"] for r in rows[0]] == [r["rmse_A"] for r in rows[1]]  # same activations
    assert [r["rmse_Amod"] for r in rows[0]] != [r["rmse_Amod"] for r in rows[1]]
    summary = write_study_evaluation(elastic, ["leave-one-out"], bootstrap=50)
    assert summary["fiber_kinematics"] == "elastic_tendon"
    text = (elastic / "report" / "evaluation.md").read_text()
    assert "fibres behind tendons stretched" in text and "rigid-tendon fibres" not in text
    assert main(["fit-k", str(elastic), "--bootstrap", "50"]) == 0
    assert "elastic-tendon fibre work" in capsys.readouterr().out


def test_k_is_fitted_again_under_other_sharing_criteria(tmp_path, capsys):
    """``fit-k --costs`` / ``[history] fit_costs``: the design solved again under each cost in
    its own folder (resumable, recording the cost), ``k_sensitivity.csv`` with every group
    under each cost, the study's first, and the ratio of within-cycle c·K to the study's."""
    from histact.evaluation.k_fit import K_SENSITIVITY_COLUMNS

    root = make_study(tmp_path / "costs", cycles=2)
    evaluate_study(root, DesignSettings())
    for cost in ("uniform", "stress"):
        results = evaluate_study(root, DesignSettings(), so_cost=cost)
        assert [r["status"] for r in results] == ["ok", "ok"]
        assert [r["status"] for r in evaluate_study(root, DesignSettings(), so_cost=cost)] == [
            "kept",
            "kept",
        ]
    # The study's own cost is its own folder, not a variant.
    assert [r["status"] for r in evaluate_study(root, DesignSettings(), so_cost="volume")] == [
        "kept",
        "kept",
    ]
    base = root / "S01" / "squat_01" / "evaluation"
    assert sorted(p.name for p in base.iterdir() if p.is_dir()) == [
        "leave-one-out",
        "leave-one-out+so-stress",
        "leave-one-out+so-uniform",
    ]
    records = {
        name: json.loads((base / name / "evaluation.json").read_text())
        for name in ("leave-one-out", "leave-one-out+so-uniform")
    }
    assert records["leave-one-out"]["so_options"]["cost"] == "volume"
    assert records["leave-one-out+so-uniform"]["so_options"]["cost"] == "uniform"
    rows = {
        name: list(csv.DictReader((base / name / "rows.csv").read_text().splitlines()))
        for name in records
    }
    assert [r["rmse_A"] for r in rows["leave-one-out"]] != [
        r["rmse_A"] for r in rows["leave-one-out+so-uniform"]
    ]  # another sharing, other activations
    summary = write_study_evaluation(
        root, ["leave-one-out"], bootstrap=50, sensitivity_costs=("uniform", "stress", "volume")
    )
    table = list(csv.DictReader((root / "report" / "k_sensitivity.csv").read_text().splitlines()))
    assert tuple(table[0]) == K_SENSITIVITY_COLUMNS
    groups = [(f["movement"], f["muscle"]) for f in summary["k_fit"]]
    assert [(r["movement"], r["muscle"]) for r in table] == [g for g in groups for _ in range(3)]
    assert [r["so_cost"] for r in table[:3]] == ["volume", "uniform", "stress"]
    for row in table:
        if row["so_cost"] == "volume":
            assert float(row["k_within_ratio"]) == pytest.approx(1.0)
        else:
            reference = next(
                float(r["k_within"])
                for r in table
                if r["so_cost"] == "volume" and r["muscle"] == row["muscle"]
            )
            assert float(row["k_within_ratio"]) == pytest.approx(float(row["k_within"]) / reference)
    assert {r["so_cost"]: r["k_hat"] for r in table if r["muscle"] == "RecFem"}["uniform"] != {
        r["so_cost"]: r["k_hat"] for r in table if r["muscle"] == "RecFem"
    }["volume"]
    text = (root / "report" / "evaluation.md").read_text()
    assert "sharing criterion" in text and "| squat | RecFem | stress |" in text
    # Without costs the table of an earlier run goes.
    write_study_evaluation(root, ["leave-one-out"], bootstrap=50)
    assert not (root / "report" / "k_sensitivity.csv").exists()
    assert main(["fit-k", str(root), "--bootstrap", "50", "--costs", "uniform"]) == 0
    out = capsys.readouterr().out
    assert "under cost uniform: within-cycle c*K" in out
    assert (root / "report" / "k_sensitivity.csv").is_file()
    with pytest.raises(SystemExit) as refused:  # argparse: one line naming the choices
        main(["fit-k", str(root), "--costs", "none"])
    assert refused.value.code == 2
    assert "invalid choice: 'none'" in capsys.readouterr().err


def test_the_k_figure_is_one_of_its_places(study):
    with pytest.raises(ValueError, match="k_figure must be one of png, report, none"):
        write_study_evaluation(study, ["leave-one-out"], k_figure="svg")


def test_fit_costs_must_be_costs():
    from histact.settings import SettingError
    from histact.stages.history import HistorySettings

    with pytest.raises(SettingError, match=r"history.fit_costs: 'bogus' is not a cost"):
        HistorySettings(fit_costs=("stress", "bogus"))


def test_an_evaluation_under_another_so_cost_is_not_kept(tmp_path):
    """A study whose [so] cost changed evaluates its trials again (the record's so_options)."""
    root = make_study(tmp_path / "changed")
    evaluate_study(root, DesignSettings())
    record = json.loads((root / "study.json").read_text())
    record["config"]["so"]["cost"] = "uniform"
    (root / "study.json").write_text(json.dumps(record))
    assert [r["status"] for r in evaluate_study(root, DesignSettings())] == ["ok", "ok"]
    # A cost asked for but never evaluated: said in evaluation.md, no sensitivity table.
    summary = write_study_evaluation(
        root, ["leave-one-out"], bootstrap=20, sensitivity_costs=("stress",)
    )
    assert "k_sensitivity" not in summary
    assert not (root / "report" / "k_sensitivity.csv").exists()
    text = (root / "report" / "evaluation.md").read_text()
    assert "No trial was evaluated under static-optimization cost stress." in text


def test_the_plug_in_warnings_are_one_line_per_muscle_with_its_trials():
    """A muscle's |dF_mod|/F warnings from several trials (and from several solves of one
    trial, as leave-one-out makes) become one line: its highest peak, and each trial once with
    its own highest peak, the highest first; other warnings stay as they are, with trials."""
    from histact.evaluation.study_evaluation import warning_lines
    from histact.muscle_table import MuscleTable
    from histact.plugins.base import modification_warnings, parse_modification_warning

    ones = np.ones((4, 2))
    table = MuscleTable(
        time=np.arange(4) * 0.01, muscles=("vas_int_l", "soleus_r"), activation=0.5 * ones,
        force=100.0 * ones, fiber_length=0.1 * ones, fiber_velocity=0 * ones,
        mt_length=0.4 * ones, mt_velocity=0 * ones, f_lv=200.0 * ones, cos_alpha=ones,
        passive_force=0 * ones,
    )  # fmt: skip
    low = modification_warnings(table, np.array([[20.0, 0], [35, 0], [0, 0], [0, 0]]))
    high = modification_warnings(table, np.array([[45.0, 0], [50, 0], [60, 0], [0, 10]]))
    assert parse_modification_warning(low[0]) == {
        "muscle": "vas_int_l", "peak": 0.35, "share": 0.25, "limit": 0.30
    }  # fmt: skip
    assert parse_modification_warning("solver: 3 frames failed") is None
    warnings = {
        low[0]: {"S01 squat_01", "S02 squat_01"},  # S01 squat_01 also below, higher
        high[0]: {"S01 squat_01"},
        "solver: 3 frames failed": {"S03 squat_01"},
    }
    lines = warning_lines(warnings)
    assert lines[0].startswith("`|dF_mod|/F` passed 30% of maximum isometric force")
    assert lines[2:] == [
        "- vas_int_l: up to 0.60 in 2 trial(s): S01 squat_01 0.60 (75%); S02 squat_01 0.35 (25%)",
        "- solver: 3 frames failed (S03 squat_01)",
    ]
