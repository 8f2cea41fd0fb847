"""histact.evaluation.compare: RMSE of EMG − A and EMG − A_mod, and mean ± std over trials, on
numbers
small enough to check by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histact.emg_bounds import load_muscle_map
from histact.errors import HistactError
from histact.evaluation.compare import (
    BOTH_SIDES,
    PAPER_PAIRS,
    ComparisonRow,
    MusclePair,
    compare_trial,
    mean_std,
    movement_of,
    muscle_pairs,
    resample,
    rmse,
    summarize,
)


def test_rmse_by_hand():
    assert rmse([0, 0, 0, 0], [1, -1, 1, -1]) == 1.0
    assert rmse([0, 0], [3, 4]) == pytest.approx(math.sqrt((9 + 16) / 2), rel=1e-15)
    assert rmse([0.2, 0.4], [0.2, 0.4]) == 0.0
    with pytest.raises(ValueError):
        rmse([0, 1], [0, 1, 2])
    with pytest.raises(ValueError):
        rmse([0, np.nan], [0, 1])


def test_resample_is_linear_and_refuses_to_extrapolate():
    time = np.array([0.0, 1.0, 2.0])
    values = np.array([[0.0, 10.0], [1.0, 20.0], [4.0, 0.0]])
    got = resample(time, values, [0.5, 1.5])
    np.testing.assert_allclose(got, [[0.5, 15.0], [2.5, 10.0]], rtol=0, atol=1e-15)
    with pytest.raises(HistactError, match=r"covers 0–2 s"):
        resample(time, values, [0.5, 2.5], source="emg.sto")


def test_movement_names():
    assert movement_of("heel_raise_01") == "heel_raise"
    assert movement_of("squat_12") == "squat"
    assert movement_of("mvic_plantarflexion") == "mvic_plantarflexion"
    assert PAPER_PAIRS == {"heel_raise": ("MedGas", "Sol"), "squat": ("TibAnt", "RecFem")}


def test_muscle_pairs_from_the_default_muscle_map():
    muscle_map = load_muscle_map()
    labels = ("L_MedGas", "R_MedGas", "L_Sol", "R_Sol", "R_TibAnt")
    channels = {label: muscle_map.muscle_for_channel(label) for label in labels}
    pairs = muscle_pairs(muscle_map.muscles, channels, ("MedGas", "Sol"))
    assert [(p.label, p.muscle, p.channel) for p in pairs] == [
        ("MedGas_r", "med_gas_r", "R_MedGas"),
        ("MedGas_l", "med_gas_l", "L_MedGas"),
        ("Sol_r", "soleus_r", "R_Sol"),
        ("Sol_l", "soleus_l", "L_Sol"),
    ]
    with pytest.raises(HistactError, match="no EMG channel records TibAnt_l"):
        muscle_pairs(muscle_map.muscles, channels, ("TibAnt",))


def test_compare_trial_interpolates_emg_onto_the_activation_grid():
    # EMG e(t) = 0.2 t sampled every 0.5 s; activations on the frames t = 0.25, 1.25, 1.75.
    emg_time = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    emg = np.column_stack([0.2 * emg_time, 1.0 - 0.2 * emg_time])  # R_MedGas, R_Sol
    time = np.array([0.25, 1.25, 1.75])  # e = 0.05, 0.25, 0.35 and 0.95, 0.75, 0.65
    muscles = ("soleus_r", "med_gas_r", "tib_ant_r")
    activation = np.array([[0.95, 0.15, 0.0], [0.75, 0.25, 0.0], [0.65, 0.35, 0.0]])
    activation_mod = np.array([[0.95, 0.05, 0.0], [0.55, 0.25, 0.0], [0.65, 0.65, 0.0]])
    pairs = [
        MusclePair("MedGas", "r", "med_gas_r", "R_MedGas"),
        MusclePair("Sol", "r", "soleus_r", "R_Sol"),
    ]
    rows, series = compare_trial(
        time,
        muscles,
        activation,
        activation_mod,
        emg_time,
        ("R_MedGas", "R_Sol"),
        emg,
        pairs,
        subject="S01",
        trial="heel_raise_01",
    )
    medgas, sol = rows
    # MedGas: A − e = (0.10, 0, 0) -> sqrt(0.01/3); A_mod − e = (0, 0, 0.30) -> sqrt(0.09/3).
    assert medgas.rmse_A == pytest.approx(math.sqrt(0.01 / 3), rel=1e-12)
    assert medgas.rmse_Amod == pytest.approx(math.sqrt(0.09 / 3), rel=1e-12)
    assert medgas.delta == pytest.approx(math.sqrt(0.01 / 3) - math.sqrt(0.03), rel=1e-12)
    # Sol: A = e exactly; A_mod − e = (0, −0.20, 0) -> sqrt(0.04/3).
    assert sol.rmse_A == pytest.approx(0.0, abs=1e-15)
    assert sol.rmse_Amod == pytest.approx(math.sqrt(0.04 / 3), rel=1e-12)
    assert (medgas.movement, medgas.frames, medgas.muscle) == ("heel_raise", 3, "med_gas_r")
    np.testing.assert_allclose(series.emg[:, 0], [0.05, 0.25, 0.35], atol=1e-15)
    np.testing.assert_allclose(series.activation[:, 1], activation[:, 0])
    assert series.activation_mod.shape == (3, 2)
    # EMG that stops before the trial ends is an error, not an extrapolation.
    with pytest.raises(HistactError, match="covers"):
        compare_trial(
            time + 0.5,
            muscles,
            activation,
            activation_mod,
            emg_time,
            ("R_MedGas", "R_Sol"),
            emg,
            pairs,
        )


def _row(subject, paper, side, rmse_a, rmse_amod, movement="heel_raise"):
    return ComparisonRow(
        subject, f"{movement}_01", movement, paper, side, "m", "c", 10, rmse_a, rmse_amod
    )


def test_mean_and_sample_std():
    assert mean_std([1.0, 2.0, 3.0]) == (2.0, 1.0)  # sample std: sqrt((1 + 0 + 1) / 2)
    mean, std = mean_std([0.5])
    assert mean == 0.5 and math.isnan(std)


def test_summarize_per_side_and_pooled():
    rows = [
        _row("S01", "MedGas", "r", 1.0, 0.5),
        _row("S01", "MedGas", "l", 4.0, 5.0),
        _row("S02", "MedGas", "r", 2.0, 1.5),
        _row("S03", "MedGas", "r", 3.0, 3.5),
        _row("S01", "TibAnt", "r", 0.2, 0.1, movement="squat"),
    ]
    summary = summarize(rows)
    keys = [(s.movement, s.paper, s.side) for s in summary]
    assert keys == [
        ("heel_raise", "MedGas", "r"),
        ("heel_raise", "MedGas", "l"),
        ("heel_raise", "MedGas", BOTH_SIDES),
        ("squat", "TibAnt", "r"),
        ("squat", "TibAnt", BOTH_SIDES),
    ]
    right = summary[0]
    assert right.n == 3
    assert (right.rmse_A_mean, right.rmse_A_std) == (2.0, 1.0)
    assert right.rmse_Amod_mean == pytest.approx(11.0 / 6.0, rel=1e-15)
    # delta = (0.5, 0.5, -0.5): mean 1/6, sample std sqrt(((1/3)² · 2 + (2/3)²) / 2) = 1/sqrt(3)
    assert right.delta_mean == pytest.approx(1.0 / 6.0, rel=1e-12)
    assert right.delta_std == pytest.approx(1.0 / math.sqrt(3.0), rel=1e-12)
    assert right.n_improved == 2
    left = summary[1]
    assert left.n == 1 and left.rmse_A_mean == 4.0 and math.isnan(left.rmse_A_std)
    pooled = summary[2]
    assert pooled.n == 4 and pooled.rmse_A_mean == 2.5
    assert pooled.rmse_A_std == pytest.approx(math.sqrt(5.0 / 3.0), rel=1e-12)
    assert pooled.n_improved == 2
    assert [s.side for s in summarize(rows, pool_sides=False)] == ["r", "l", "r"]


def test_a_band_gives_the_on_bound_share_and_results_csv_keeps_every_column(tmp_path):
    """compare.run with the band A was bounded by: ``on_bound`` is the share of frames A sits
    on EMG ± band (clipped to [0, 1]), the rows carry the design; written to results.csv and
    read back (as a study's report rebuild does), every column is the same, and the summary
    averages the diagnostics."""
    from histact.evaluation.report import _results_columns, _write_csv, read_results
    from histact.stages import compare
    from histact.tables import TimeSeriesTable

    time = np.linspace(0.0, 1.0, 101)
    e = 0.3 + 0.2 * np.sin(2 * np.pi * time)
    a = np.where(time < 0.4, e - 0.10, e - 0.05)  # on the lower bound for 40 of 101 frames
    a[-1] = min(e[-1] + 0.10, 1.0)  # and on the upper one at the end
    a_mod = a + 0.01
    emg = TimeSeriesTable(time=time, labels=("R_TA",), data=e[:, None])
    result = compare.run(
        compare.CompareInputs(
            emg=emg,
            activation=TimeSeriesTable(time=time, labels=("tib_ant_r",), data=a[:, None]),
            activation_mod=TimeSeriesTable(time=time, labels=("tib_ant_r",), data=a_mod[:, None]),
            muscles=("TibAnt",), trial="squat_01", design="paper", band=0.10,
        ),
        compare.CompareSettings(sides=("r",)),
    )  # fmt: skip
    (row,) = result.rows
    assert row.design == "paper"
    assert row.on_bound == pytest.approx(41 / 101, abs=1e-15)
    assert row.sign_agreement == pytest.approx(100 / 101, abs=1e-15)  # up, towards the EMG
    path = tmp_path / "results.csv"
    _write_csv(path, _results_columns(), [row.as_dict()])
    (back,) = read_results(path)
    written, read = row.as_dict(), back.as_dict()
    assert read.keys() == written.keys()
    for key, value in written.items():  # the CSV holds repr-exact numbers: equal, NaN as NaN
        same = read[key] == value or (value != value and read[key] != read[key])
        assert same, (key, value, read[key])
    (summary, *_) = summarize([row, back])
    assert summary.design == "paper"
    assert summary.on_bound_mean == pytest.approx(41 / 101)
