"""Diagnostics of every comparison: sign agreement, frames on a bound, delay, windows."""

import json
import math

import numpy as np
import pytest

from histact.evaluation.compare import (
    MusclePair,
    compare_trial,
    cycle_records,
    estimate_delay,
    on_bound_fraction,
    rmse,
    sign_agreement,
)
from histact.evaluation.windows import TrialWindows


def test_sign_agreement_counts_only_frames_with_a_correction():
    emg = np.array([0.5, 0.5, 0.5, 0.5, 0.5])
    a = np.array([0.4, 0.4, 0.6, 0.6, 0.5])
    a_mod = np.array([0.45, 0.3, 0.55, 0.6, 0.7])
    # Frame 0 towards, 1 away, 2 towards; frame 3 has no correction, frame 4 no residual.
    assert sign_agreement(emg, a, a_mod) == pytest.approx(2 / 3)
    assert math.isnan(sign_agreement(emg, a, a))


def test_on_bound_fraction():
    a = np.array([0.0, 0.2, 0.5, 1.0])
    assert on_bound_fraction(a, np.zeros(4), np.ones(4)) == 0.5
    inside = np.array([0.2, 0.3, 0.5, 0.4])
    assert on_bound_fraction(inside, np.full(4, 0.2), np.full(4, 0.5)) == 0.5


def test_delay_recovers_a_known_shift_within_its_bounds():
    emg_time = np.arange(0, 4.0, 0.001)
    emg = np.exp(-(((emg_time - 2.0) / 0.3) ** 2))
    time = np.arange(0.5, 3.5, 0.01)
    activation = np.exp(-(((time - 2.0 - 0.047) / 0.3) ** 2))  # A lags EMG by 47 ms
    assert estimate_delay(time, activation, emg_time, emg) == pytest.approx(0.047, abs=1e-9)
    # A lag outside the search range lands on the bound.
    assert estimate_delay(time, activation, emg_time, emg, bounds=(0.0, 0.02)) == pytest.approx(
        0.02
    )


def test_a_delay_memo_gives_the_delay_searched_and_keeps_only_those_asked_for(
    tmp_path, monkeypatch
):
    """estimate_delay with a memo (a study's trial: delays.json): the same delay as searched,
    entered by content key; asked again (the same A and EMG, as after a K_hist change), taken
    from the memo without a search; another A searches again. The file written back holds
    the delays asked for or entered since it was read, NaN (a flat A) included."""
    from histact.evaluation import compare as module
    from histact.evaluation.evaluate import DelayMemo

    emg_time = np.arange(0, 4.0, 0.001)
    emg = np.exp(-(((emg_time - 2.0) / 0.3) ** 2))
    time = np.arange(0.5, 3.5, 0.01)
    activation = np.exp(-(((time - 2.0 - 0.047) / 0.3) ** 2))
    path = tmp_path / "evaluation" / "delays.json"
    memo = DelayMemo(path)
    memo["stale"] = 0.1  # a delay no longer asked for
    memo.used.clear()
    searched = estimate_delay(time, activation, emg_time, emg)
    assert estimate_delay(time, activation, emg_time, emg, memo=memo) == searched
    assert math.isnan(estimate_delay(time, np.ones(time.size), emg_time, emg, memo=memo))
    memo.save()
    again = DelayMemo(path)
    assert "stale" not in again and len(again) == 2

    def no_search(*args):
        raise AssertionError("searched again")

    monkeypatch.setattr(module, "_search_delay", no_search)
    assert estimate_delay(time, activation, emg_time, emg, memo=again) == searched
    assert math.isnan(estimate_delay(time, np.ones(time.size), emg_time, emg, memo=again))
    with pytest.raises(AssertionError, match="searched again"):
        estimate_delay(time, activation * 1.01, emg_time, emg, memo=again)
    mtime = path.stat().st_mtime_ns
    DelayMemo(path).save()  # read and nothing asked for: none kept
    assert path.stat().st_mtime_ns != mtime and DelayMemo(path) == {}


def test_rows_over_the_movement_window_keep_the_whole_trial_and_the_cycles():
    time = np.arange(0, 3.0, 0.01)
    emg_time = np.arange(-0.1, 3.1, 0.001)
    shape = lambda t: np.where((t > 1) & (t < 2), np.sin(np.pi * (t - 1)) ** 2, 0.0)  # noqa: E731
    emg = 0.1 + 0.5 * shape(emg_time)
    a = 0.1 + 0.5 * shape(time - 0.03)
    a_mod = a + 0.02
    pairs = [MusclePair("Sol", "r", "soleus_r", "R_Sol")]
    windows = TrialWindows(time, (100, 199), ((100, 149), (150, 199)), np.zeros(time.size))
    lower, upper = np.full((time.size, 1), 0.1), np.ones((time.size, 1))
    rows, _ = compare_trial(
        time,
        ["soleus_r"],
        a[:, None],
        a_mod[:, None],
        emg_time,
        ["R_Sol"],
        emg[:, None],
        pairs,
        windows=windows,
        lower=lower,
        upper=upper,
        design="unbounded",
        trial="x_01",
    )
    (row,) = rows
    grid = 0.1 + 0.5 * shape(time)
    assert row.window == "movement" and row.frames == 100 and row.design == "unbounded"
    assert row.rmse_A == pytest.approx(rmse(grid[100:200], a[100:200]))
    assert row.rmse_A_trial == pytest.approx(rmse(grid, a))
    assert row.rmse_A_trial < row.rmse_A  # quiet standing dilutes the trial figure
    assert row.delay_s == pytest.approx(0.03, abs=1e-9)
    assert row.rmse_A_aligned == pytest.approx(0.0, abs=1e-3)
    assert row.rmse_Amod_aligned == pytest.approx(0.02, abs=1e-3)
    assert row.on_bound == pytest.approx(np.mean(a[100:200] <= 0.1 + 1e-9))
    cycles = cycle_records(rows)
    assert [c["cycle"] for c in cycles] == [1, 2]
    assert cycles[0]["rmse_A"] == pytest.approx(rmse(grid[100:150], a[100:150]))
    assert row.as_dict()["n_cycles"] == 2


def test_a_cut_short_delays_file_or_evaluation_record_is_redone(tmp_path):
    """A delays.json cut short (a killed write of an older version, an edited file) is read
    as empty: the delay is searched and the file written whole again; an evaluation.json cut
    short is not taken as the trial's evaluation (study_evaluation._kept: evaluated again)."""
    from histact.evaluation.designs import DesignSettings
    from histact.evaluation.evaluate import DelayMemo
    from histact.evaluation.study_evaluation import _kept, evaluation_dir

    path = tmp_path / "evaluation" / "delays.json"
    path.parent.mkdir()
    path.write_text('{"abc": 0.0', encoding="utf-8")
    memo = DelayMemo(path)
    assert memo == {}
    emg_time = np.arange(0, 4.0, 0.001)
    emg = np.exp(-(((emg_time - 2.0) / 0.3) ** 2))
    time = np.arange(0.5, 3.5, 0.01)
    activation = np.exp(-(((time - 2.0 - 0.047) / 0.3) ** 2))
    assert estimate_delay(time, activation, emg_time, emg, memo=memo) == pytest.approx(0.047)
    memo.save()
    assert list(DelayMemo(path).values()) == [pytest.approx(0.047)]

    settings = DesignSettings(design="leave-one-out")
    so = {"cost": "volume", "exponent": 2.0}
    task = {"trial_dir": str(tmp_path), "settings": settings, "params": {"K_hist": 10.0},
            "trial": "t", "subject": "S", "so_options": so}  # fmt: skip
    record = evaluation_dir(tmp_path, "leave-one-out") / "evaluation.json"
    record.parent.mkdir(parents=True)
    whole = json.dumps({"settings": settings.record(), "params": {"K_hist": 10.0},
                        "so_options": so})  # fmt: skip
    record.write_text(whole, encoding="utf-8")
    assert _kept(task) == {"trial": "t", "subject": "S", "status": "kept"}
    assert _kept(task | {"so_options": so | {"cost": "uniform"}}) is None  # another SO
    record.write_text(whole[:-5], encoding="utf-8")
    assert _kept(task) is None
