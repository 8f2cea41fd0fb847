"""The missing-data policy (docs/architecture.md "Missing data"): marker gaps, frames with too
few markers, force-plate offsets, flat or saturated EMG channels."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

sys.path.insert(0, str(Path(__file__).resolve().parent / "bad_inputs"))

from histact.algorithms.gaps import fill_gaps, frames_with_too_few_markers
from histact.tables import MarkerTable

RATE = 100.0


def _table(n_frames: int = 60, n_markers: int = 3) -> MarkerTable:
    time = np.arange(n_frames) / RATE
    phase = np.arange(n_markers)[None, :, None] + np.arange(3)[None, None, :]
    positions = 0.1 * np.sin(2 * np.pi * time[:, None, None] + phase) + phase
    labels = tuple(f"M{i}" for i in range(n_markers))
    return MarkerTable(time, np.arange(1, n_frames + 1), labels, positions, RATE)


def test_short_interior_gaps_are_filled_by_a_cubic_spline_and_long_ones_left():
    truth = _table()
    spoiled = truth.positions.copy()
    spoiled[20:25, 0] = np.nan  # 5 frames = 0.05 s: filled
    spoiled[30:41, 1] = np.nan  # 11 frames = 0.11 s: left
    spoiled[:3, 2] = np.nan  # at the start: left (a fill would extrapolate)
    spoiled[50:60, 0] = np.nan  # at the end: left
    filled, report = fill_gaps(replace(truth, positions=spoiled), max_gap_s=0.1)

    known = np.flatnonzero(np.isfinite(spoiled[:, 0, 0]))
    expected = CubicSpline(truth.time[known], spoiled[known, 0, :], axis=0)(truth.time[20:25])
    np.testing.assert_array_equal(filled.positions[20:25, 0], expected)
    assert np.max(np.abs(filled.positions[20:25, 0] - truth.positions[20:25, 0])) < 2e-4
    assert np.isnan(filled.positions[30:41, 1]).all() and np.isnan(filled.positions[:3, 2]).all()
    assert np.isnan(filled.positions[50:, 0]).all()
    untouched = np.isfinite(spoiled)
    np.testing.assert_array_equal(filled.positions[untouched], spoiled[untouched])
    assert report.filled == {"M0": (1, 5)}
    assert sorted(report.left) == [("M0", 0.5, 0.59), ("M1", 0.3, 0.4), ("M2", 0.0, 0.02)]


def test_a_gap_one_frame_longer_than_the_limit_is_left():
    truth = _table()
    spoiled = truth.positions.copy()
    spoiled[20:31, 0] = np.nan  # 11 frames
    filled, report = fill_gaps(replace(truth, positions=spoiled), max_gap_s=0.1)
    assert np.isnan(filled.positions[20:31, 0]).all() and not report.filled
    filled, report = fill_gaps(replace(truth, positions=spoiled), max_gap_s=0.11)
    assert np.isfinite(filled.positions).all() and report.filled == {"M0": (1, 11)}
    same, report = fill_gaps(replace(truth, positions=spoiled), max_gap_s=0.0)
    assert np.isnan(same.positions[20:31, 0]).all() and not report.filled


def test_frames_with_too_few_markers():
    table = _table(10, 4)
    positions = table.positions.copy()
    positions[2, :2] = np.nan  # 2 of 4 present
    positions[5, :] = np.nan  # none
    positions[7, 0, 1] = np.nan  # one coordinate missing: the marker is missing; 3 present
    table = replace(table, positions=positions)
    names = table.labels
    np.testing.assert_array_equal(frames_with_too_few_markers(table, names, 3), [2, 5])
    np.testing.assert_array_equal(frames_with_too_few_markers(table, names[:2], 2), [2, 5, 7])
    np.testing.assert_array_equal(frames_with_too_few_markers(table, names, 1), [5])


@pytest.fixture(scope="module")
def knee_bend():
    """The default model bending its knees over 0.4 s (41 frames) and its exact markers."""
    from histact.model.kinematics import marker_positions
    from histact.model.osim import load_model
    from histact.resources import DEFAULT_MODEL

    model = load_model(DEFAULT_MODEL)
    time = np.arange(41) / RATE
    Q = np.tile(model.default_values, (time.size, 1))
    for name in ("knee_angle_r", "knee_angle_l"):
        Q[:, model.coordinate_index(name)] -= 0.5 * np.sin(np.pi * time / time[-1])
    Q[:, model.coordinate_index("hip_flexion_r")] += 0.3 * np.sin(np.pi * time / time[-1])
    markers = MarkerTable(
        time, np.arange(1, time.size + 1), tuple(model.marker_names),
        marker_positions(model, Q), RATE,
    )  # fmt: skip
    return model, markers


def test_ik_fills_short_gaps_skips_long_ones_and_leaves_out_frames(knee_bend):
    from histact.stages.ik import IKInputs, IKSettings, run

    model, markers = knee_bend
    settings = IKSettings(step_tolerance=1e-8)
    clean = run(IKInputs(model, markers), settings).solution
    positions = markers.positions.copy()
    labels = markers.labels
    knee, ankle = labels.index("RKNE"), labels.index("LANK")
    positions[10:16, knee] = np.nan  # 0.06 s: filled
    positions[20:32, ankle] = np.nan  # 0.12 s: left missing
    positions[37:, 2:] = np.nan  # two markers left at the end (not filled): left out
    spoiled = replace(markers, positions=positions)
    result = run(IKInputs(model, spoiled), settings)
    solution = result.solution

    np.testing.assert_array_equal(solution.time, markers.time[:37])
    kept = np.arange(37)
    # The poses are the clean ones: the fill is close to the truth and the other markers
    # fix the pose while one is missing.
    assert np.max(np.abs(solution.Q - clean.Q[kept])) < 2e-3
    assert np.isnan(
        solution.marker_errors[20:32, list(solution.marker_names).index(labels[ankle])]
    ).all()
    # The OpenSim setup written beside (histact's IK setup) gets the markers IK solved.
    assert result.unsaved["markers"].time.size == 37
    assert np.isfinite(result.unsaved["markers"].positions[10:16, knee]).all()
    record = result.record()["results"]["missing_data"]
    assert record["gaps"]["filled"] == {labels[knee]: {"gaps": 1, "frames": 6}}
    left = record["gaps"]["left_missing"]
    assert {"marker": "LANK", "from_s": 0.2, "to_s": 0.31} in left
    assert len(left) == 1 + len(labels) - 2  # and every marker but two at the end
    assert record["frames_left_out"] == [{"from_s": 0.37, "to_s": 0.4}]
    warnings = result.warnings  # histact ik prints them
    assert any("filled 1 marker gap" in w for w in warnings), warnings
    assert any("4 frame(s) with fewer than 3 tracked markers" in w for w in warnings), warnings


def test_ik_refuses_a_trial_where_no_frame_has_enough_markers(knee_bend):
    from histact.errors import HistactError
    from histact.stages.ik import IKInputs, IKSettings, run

    model, markers = knee_bend
    positions = markers.positions.copy()
    positions[:, 2:] = np.nan
    with pytest.raises(HistactError, match="no frame has 3 or more of the tracked markers"):
        run(IKInputs(model, replace(markers, positions=positions)), IKSettings())


def _analog(data: np.ndarray, rate: float = 1000.0):
    from histact.tables import TimeSeriesTable

    labels = ("R_TibAnt", "R_MedGas", "R_Sol")
    return TimeSeriesTable(np.arange(data.shape[0]) / rate, labels, data, "analog")


def _raw_emg(samples: int = 3000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(samples) / 1000.0
    return (
        1e-3 * (0.3 + np.sin(np.pi * t / t[-1])[:, None] ** 2) * rng.standard_normal((samples, 3))
    )


def test_flat_and_saturated_emg_channels_are_left_out_the_others_unchanged(caplog):
    from histact.emg import process_trials
    from histact.emg_bounds import load_muscle_map

    muscle_map = load_muscle_map()
    raw = _raw_emg()
    clean = process_trials({"t": _analog(raw)}, muscle_map)
    spoiled = raw.copy()
    spoiled[:, 0] = 0.002  # flat: a disconnected electrode
    rail = 0.5 * np.abs(raw[:, 1]).max()
    spoiled[:, 1] = np.clip(raw[:, 1], -rail, rail)  # clipped at the rail
    processed = process_trials({"t": _analog(spoiled)}, muscle_map)

    assert list(processed.left_out) == ["R_TibAnt", "R_MedGas"]
    assert processed.left_out["R_TibAnt"].startswith("flat")
    assert processed.left_out["R_MedGas"].startswith("saturated")
    data = processed.trials["t"].data
    assert np.isnan(data[:, :2]).all()
    np.testing.assert_array_equal(data[:, 2], clean.trials["t"].data[:, 2])
    assert processed.normalization.channels == ("R_Sol",)
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any("R_MedGas left out" in w for w in warnings), warnings
    # A short clean trial (its two extremes are 2 of 100 samples) is not saturated.
    short = process_trials({"t": _analog(_raw_emg(100))}, muscle_map)
    assert not short.left_out


def test_a_left_out_channel_bounds_no_muscle():
    from histact.emg_bounds import emg_activation_bounds, load_muscle_map
    from histact.tables import TimeSeriesTable

    data = np.full((11, 3), 0.5)
    data[:, 1] = np.nan
    emg = TimeSeriesTable(np.linspace(0, 1, 11), ("R_TibAnt", "R_MedGas", "R_Sol"), data, "emg")
    muscle_map = load_muscle_map()
    bounds = emg_activation_bounds(
        emg, np.linspace(0, 1, 5), muscle_map, muscle_map.muscles.values()
    )
    assert sorted(bounds.channels) == ["R_Sol", "R_TibAnt"]
    np.testing.assert_allclose(bounds.lower, 0.4)


def test_plate_offsets_are_zeroed_from_an_unloaded_window(tmp_path):
    from c3d_builder import SUBFRAMES, PlateSpec, stance_wrench, type2_channels, write_c3d

    from histact.errors import HistactError
    from histact.io.c3d import read_c3d

    frames = 60
    force, cop, free = stance_wrench(frames * SUBFRAMES)  # unloaded for the first 0.06 s
    corners = PlateSpec(2, np.zeros((1, 6)), []).corners_mm
    channels = type2_channels(corners, (0.0, 0.0, -40.0), force, cop, free)
    units = ["N"] * 3 + ["Nmm"] * 3
    clean = write_c3d(tmp_path / "clean.c3d", [PlateSpec(2, channels, units)], frames=frames)
    drift = np.array([4.0, -3.0, 12.0, 900.0, -700.0, 150.0])  # N, N·mm
    drifted = PlateSpec(2, channels + drift, units)
    path = write_c3d(tmp_path / "drift.c3d", [drifted], frames=frames)

    truth = read_c3d(clean, frame="lab").plates[0]
    as_measured = read_c3d(path, frame="lab").plates[0]
    zeroed = read_c3d(path, frame="lab", offset_window=(0.0, 0.05)).plates[0]
    assert np.max(np.abs(as_measured.force - truth.force)) > 10
    np.testing.assert_allclose(zeroed.force, truth.force, atol=1e-6)
    np.testing.assert_allclose(zeroed.moment, truth.moment, atol=1e-6)
    np.testing.assert_array_equal(zeroed.loaded, truth.loaded)
    loaded = truth.loaded
    np.testing.assert_allclose(
        zeroed.centre_of_pressure[loaded], truth.centre_of_pressure[loaded], atol=1e-6
    )
    np.testing.assert_allclose(zeroed.free_moment[loaded], truth.free_moment[loaded], atol=1e-6)
    # The channels' offset, in the lab (the plate's x and y axes are the lab's y and x).
    np.testing.assert_allclose(zeroed.offset["force_n"], [-3.0, 4.0, -12.0], atol=1e-9)
    with pytest.raises(HistactError, match="force plate 1 is loaded in the offset window"):
        read_c3d(path, offset_window=(0.0, 0.2))


def test_a_left_out_channel_is_compared_with_nothing(caplog):
    from histact.errors import HistactError
    from histact.evaluation.compare import muscle_pairs

    paper = {"MedGas_r": "med_gas_r", "Sol_r": "soleus_r"}
    channels = {"R_MedGas": "med_gas_r", "R_Sol": "soleus_r"}
    pairs = muscle_pairs(paper, channels, ["MedGas", "Sol"], ["r"], left_out=["R_MedGas"])
    assert [(p.muscle, p.channel) for p in pairs] == [("soleus_r", "R_Sol")]
    assert any("not compared: med_gas_r (R_MedGas)" in r.getMessage() for r in caplog.records)
    with pytest.raises(HistactError, match="every compared EMG channel was left out"):
        muscle_pairs(paper, channels, ["MedGas"], ["r"], left_out=["R_MedGas"])
