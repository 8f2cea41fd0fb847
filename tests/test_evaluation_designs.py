"""Comparison designs: bound construction and the batched static optimization per design."""

import dataclasses

import numpy as np
import pytest

from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
from histact.algorithms.static_optimization import static_optimization
from histact.emg_bounds import DEFAULT_MUSCLE_MAP, EmgBounds, emg_activation_bounds, load_muscle_map
from histact.errors import HistactError
from histact.evaluation.designs import (
    PAPER_WARNING,
    SOLVES_FILE,
    DesignSettings,
    cached_solve_design,
    design_bounds,
    phase_averaged_split,
    solve_design,
)
from histact.evaluation.windows import TrialWindows
from histact.io.sto import read_sto
from histact.model.osim import load_model
from histact.resources import DEFAULT_MODEL
from histact.subjects.model_trials import squat_files
from histact.tables import TimeSeriesTable

MUSCLES = ("a", "b", "c")
MODEL_LOWER = (0.01, 0.02, 0.03)
MODEL_UPPER = (1.0, 0.9, 0.8)


def toy_bounds(frames=12, band=0.1):
    emg = np.linspace(0.2, 0.6, frames)[:, None] + np.array([0.0, 0.1, 0.2])
    return EmgBounds(
        muscles=MUSCLES,
        channels=("A", "B", "C"),
        emg=emg,
        lower=np.clip(emg - band, 0, 1),
        upper=np.clip(emg + band, 0, 1),
        unmapped=(),
        band=band,
    )


def test_paper_and_unbounded_bounds():
    bounds = toy_bounds()
    paper = design_bounds("paper", bounds, ("a", "c"), MODEL_LOWER, MODEL_UPPER)
    assert paper.solves == (bounds,) and paper.solve_of == (0, 0)
    assert PAPER_WARNING in paper.notes
    lower, _ = paper.compared_bounds()
    assert np.array_equal(lower, bounds.lower[:, [0, 2]])
    free = design_bounds("unbounded", bounds, ("a", "c"), MODEL_LOWER, MODEL_UPPER)
    (solve,) = free.solves
    assert np.array_equal(solve.lower, np.tile(MODEL_LOWER, (12, 1)))
    assert np.array_equal(solve.upper, np.tile(MODEL_UPPER, (12, 1)))


def test_leave_one_out_releases_only_the_compared_muscle_in_its_solve():
    bounds = toy_bounds()
    loo = design_bounds("leave-one-out", bounds, ("c", "a"), MODEL_LOWER, MODEL_UPPER)
    assert len(loo.solves) == 2 and loo.solve_of == (0, 1)
    for solve, muscle in zip(loo.solves, ("c", "a"), strict=True):
        for i, name in enumerate(MUSCLES):
            if name == muscle:
                assert np.all(solve.lower[:, i] == MODEL_LOWER[i])
                assert np.all(solve.upper[:, i] == MODEL_UPPER[i])
            else:
                assert np.array_equal(solve.lower[:, i], bounds.lower[:, i])
                assert np.array_equal(solve.upper[:, i], bounds.upper[:, i])
    lower, _ = loo.compared_bounds()
    assert np.all(lower[:, 0] == MODEL_LOWER[2]) and np.all(lower[:, 1] == MODEL_LOWER[0])
    # A compared muscle without EMG gets its A from a solve with every EMG bound.
    mixed = design_bounds("leave-one-out", bounds, ("a", "z"), MODEL_LOWER, MODEL_UPPER)
    assert len(mixed.solves) == 2 and mixed.solve_of == (0, 1)
    assert mixed.solves[1] is bounds and "z has no EMG bounds" in mixed.notes[0]


def test_split_by_cycles_bounds_each_cycle_by_the_other_half():
    frames = 40
    time = np.arange(frames) * 0.01
    emg = np.zeros((frames, 3))
    # Cycle 0 (frames 2-11) ramps 0→0.5; cycle 1 (frames 15-34, twice as long) is 0.8 flat.
    emg[2:12] = np.linspace(0, 0.5, 10)[:, None]
    emg[15:35] = 0.8
    bounds = toy_bounds(frames)
    bounds = dataclasses.replace(
        bounds, emg=emg, lower=np.clip(emg - 0.1, 0, 1), upper=np.clip(emg + 0.1, 0, 1)
    )
    windows = TrialWindows(time, (2, 34), ((2, 11), (15, 34)), np.zeros(frames))
    split_emg, covered = phase_averaged_split(emg, windows)
    assert np.allclose(split_emg[2:12], 0.8)
    assert np.allclose(
        split_emg[15:35, 0],
        np.interp(np.linspace(0, 1, 20), np.linspace(0, 1, 10), np.linspace(0, 0.5, 10)),
    )
    assert covered.sum() == 30
    split = design_bounds(
        "split", bounds, ("a",), MODEL_LOWER, MODEL_UPPER, windows=windows, split="cycles"
    )
    (solve,) = split.solves
    assert np.allclose(solve.lower[2:12], 0.7) and np.allclose(solve.upper[2:12], 0.9)
    assert np.all(solve.lower[~covered] == MODEL_LOWER) and np.all(
        solve.upper[~covered] == MODEL_UPPER
    )
    one_cycle = TrialWindows(time, (2, 11), ((2, 11),), np.zeros(frames))
    with pytest.raises(HistactError, match="two or more cycles"):
        design_bounds("split", bounds, ("a",), MODEL_LOWER, MODEL_UPPER, windows=one_cycle)


def test_split_by_realisation_takes_the_other_recording():
    bounds = toy_bounds()
    other = toy_bounds(band=0.05)
    split = design_bounds(
        "split", bounds, ("a",), MODEL_LOWER, MODEL_UPPER, split="realisation", other=other
    )
    assert split.solves == (other,)
    with pytest.raises(HistactError, match="independent EMG realisation"):
        design_bounds("split", bounds, ("a",), MODEL_LOWER, MODEL_UPPER, split="realisation")
    with pytest.raises(HistactError, match="design must be one of"):
        design_bounds("circular", bounds, ("a",), MODEL_LOWER, MODEL_UPPER)
    with pytest.raises(HistactError, match="design must be one of"):
        DesignSettings(design="x").check()


@pytest.fixture(scope="module")
def squat(tmp_path_factory):
    directory = tmp_path_factory.mktemp("designs")
    model = load_model(DEFAULT_MODEL)
    ik, grf, _ = squat_files(model, directory, np.linspace(0.0, 2.0, 21), period=2.0)
    dynamics = generalized_forces_for_trial(model, read_sto(ik), read_sto(grf), "auto")
    motion = dynamics.motion
    emg_time = np.linspace(-0.1, 2.1, 300)
    channels = ("R_TA", "L_TA", "R_Soleus", "L_Soleus", "RF_R", "RF_L", "R_MG", "L_MG")
    values = 0.3 + 0.2 * np.sin(2 * np.pi * emg_time[:, None] / 2.0 + np.arange(8))
    emg = TimeSeriesTable(emg_time, channels, values, "emg")
    bounds = emg_activation_bounds(
        emg, motion.time, load_muscle_map(DEFAULT_MUSCLE_MAP), model.muscle_names, band=0.1
    )
    return model, motion, dynamics.forces, bounds


def test_stacked_leave_one_out_equals_one_solve_per_muscle(squat):
    model, motion, forces, bounds = squat
    compared = ("soleus_r", "tib_ant_l")
    lower = [model.muscles[model.muscle_names.index(m)].min_control for m in bounds.muscles]
    upper = [model.muscles[model.muscle_names.index(m)].max_control for m in bounds.muscles]
    loo = design_bounds("leave-one-out", bounds, compared, lower, upper)
    solution = solve_design(model, motion.time, motion.q, motion.qdot, forces, loo, cost="volume")
    assert len(solution.tables) == 2
    for s in range(len(compared)):
        alone = static_optimization(
            model, motion.time, motion.q, motion.qdot, forces, emg=loo.solves[s], cost="volume"
        )
        assert np.array_equal(solution.tables[s].time, motion.time)
        assert np.max(np.abs(solution.tables[s].activation - alone.activation)) < 1e-10
        assert np.max(np.abs(solution.tables[s].force - alone.table.force)) < 1e-7
    a = solution.compared_activation()
    i = model.muscle_names.index("soleus_r")
    j = list(bounds.muscles).index("soleus_r")
    # Released from its EMG, soleus_r leaves its band somewhere; the other mapped muscles keep it.
    assert np.any((a[:, 0] < bounds.lower[:, j] - 1e-6) | (a[:, 0] > bounds.upper[:, j] + 1e-6))
    others = [k for k, m in enumerate(bounds.muscles) if m != "soleus_r"]
    kept = solution.tables[0].activation[
        :, [model.muscle_names.index(bounds.muscles[k]) for k in others]
    ]
    assert np.all(kept >= bounds.lower[:, others] - 1e-9) and np.all(
        kept <= bounds.upper[:, others] + 1e-9
    )
    assert solution.tables[0].activation[:, i].shape == (motion.time.size,)


def test_cached_solves_are_read_back_only_for_the_same_problem(squat, tmp_path):
    model, motion, forces, bounds = squat
    lower = [model.muscles[model.muscle_names.index(m)].min_control for m in bounds.muscles]
    upper = [model.muscles[model.muscle_names.index(m)].max_control for m in bounds.muscles]
    loo = design_bounds("leave-one-out", bounds, ("soleus_r",), lower, upper)
    args = (model, motion.time, motion.q, motion.qdot, forces)
    path = tmp_path / SOLVES_FILE
    first, read = cached_solve_design(path, "m1", *args, loo, cost="volume")
    assert not read and path.is_file()
    again, read = cached_solve_design(path, "m1", *args, loo, cost="volume")
    assert read and again.status == first.status
    for name in ("activation", "force", "f_lv", "cos_alpha", "fiber_velocity", "passive_force"):
        assert np.array_equal(getattr(again.tables[0], name), getattr(first.tables[0], name))
    assert again.tables[0].muscles == first.tables[0].muscles
    # Another band (other bounds), another model or other SO options: solved again.
    wider = dataclasses.replace(bounds, lower=np.clip(bounds.emg - 0.2, 0, 1))
    changed = design_bounds("leave-one-out", wider, ("soleus_r",), lower, upper)
    assert not cached_solve_design(path, "m1", *args, changed, cost="volume")[1]
    assert not cached_solve_design(path, "m2", *args, changed, cost="volume")[1]
    assert not cached_solve_design(path, "m2", *args, changed, cost="volume", exponent=3.0)[1]
    assert cached_solve_design(path, "m2", *args, changed, cost="volume", exponent=3.0)[1]
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])  # cut short (a zip without its directory)
    assert not cached_solve_design(path, "m2", *args, changed, cost="volume", exponent=3.0)[1]
    path.write_bytes(b"not a cache")  # unreadable: solved again, not an error
    assert not cached_solve_design(path, "m2", *args, changed, cost="volume", exponent=3.0)[1]
