"""Inverse kinematics against OpenSim 4.6's InverseKinematicsSolver (the oracle).

Markers are placed by OpenSim from a known smooth motion; both solvers then get the same
markers (optionally with 1 mm Gaussian noise and some markers missing), weights and
coordinate tasks. OpenSim's solver runs with accuracy 1e-8 on model copies whose coordinates
are not clamped: with clamped coordinates its bounded optimizer stops about 1 mm of marker
error short of the minimum (observed ~1° off the true motion even without noise), so there
the test asks instead that histact's objective is never above OpenSim's.

Two cases run OpenSim's whole InverseKinematicsTool from a setup file against `histact ik`:
a model with CoordinateCouplerConstraints (patellae whose coordinates follow the knee
angles, as in Rajagopal 2016), and IKCoordinateTasks whose value_type is from_file.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from histact.algorithms.inverse_kinematics import CoordinateTask, inverse_kinematics, read_ik_tasks
from histact.cli import main
from histact.errors import HistactError
from histact.io.sto import read_sto, write_sto
from histact.io.trc import read_trc, write_trc
from histact.model.kinematics import marker_positions
from histact.model.osim import load_model
from histact.tables import MarkerTable, TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "configs" / "models" / "default.osim"
FRAMES = 40
RATE = 50.0
NOISE_M = 0.001

# Extra markers for gait2354, so the toes (mtp) and the subtalar joint are seen too.
EXTRA_MARKERS = (
    ("RMT2", "toes_r", (0.05, 0.005, -0.01)),
    ("LMT2", "toes_l", (0.05, 0.005, 0.01)),
    ("RMT5", "calcn_r", (0.13, 0.01, 0.05)),
    ("LMT5", "calcn_l", (0.13, 0.01, -0.05)),
)


# ---------------------------------------------------------------------------------------------
# OpenSim side
# ---------------------------------------------------------------------------------------------


def _opensim_copy(source: Path, out: Path, markers=(), unclamp: bool = True, locked=()) -> Path:
    """A copy of ``source`` written by OpenSim, with ``markers`` added (name, body, location),
    with ``unclamp`` every coordinate unclamped, and the coordinates ``locked`` locked."""
    model = osim.Model(str(source))
    for name, body, location in markers:
        model.addMarker(osim.Marker(name, model.getBodySet().get(body), osim.Vec3(*location)))
    coordinates = model.getCoordinateSet()
    for k in range(coordinates.getSize()):
        if unclamp:
            coordinates.get(k).set_clamped(False)
        if coordinates.get(k).getName() in locked:
            coordinates.get(k).set_locked(True)
    model.finalizeConnections()
    model.printToXML(str(out))
    return out


def _opensim_markers(path: Path, Q: np.ndarray) -> tuple[list[str], np.ndarray]:
    """OpenSim's model markers in ground along ``Q`` (frames × coordinates, model order)."""
    model = osim.Model(str(path))
    state = model.initSystem()
    coordinates, markers = model.getCoordinateSet(), model.getMarkerSet()
    names = [markers.get(i).getName() for i in range(markers.getSize())]
    positions = np.empty((Q.shape[0], len(names), 3))
    for f, q in enumerate(Q):
        for k in range(coordinates.getSize()):
            coordinates.get(k).setValue(state, float(q[k]), False)
        model.realizePosition(state)
        for i in range(len(names)):
            location = markers.get(i).getLocationInGround(state)
            positions[f, i] = [location[0], location[1], location[2]]
    return names, positions


def _opensim_ik(path: Path, time, names, positions, weights, coordinate_tasks=()):
    """OpenSim's InverseKinematicsSolver, frame after frame as InverseKinematicsTool runs it.
    Returns Q (frames × coordinates, rad/m), the objective Σ w e² / Σ w per frame and the
    marker errors as InverseKinematicsTool writes them (frames × [total squared, RMS, max])."""
    model = osim.Model(str(path))
    state = model.initSystem()
    table = osim.TimeSeriesTableVec3()
    table.setColumnLabels(list(names))
    for t, frame in zip(time, positions, strict=True):
        row = osim.RowVectorVec3(len(names))
        for i, p in enumerate(frame):
            row[i] = osim.Vec3(*map(float, p))
        table.appendRow(float(t), row)
    table.addTableMetaDataString("Units", "m")
    marker_weights = osim.SetMarkerWeights()
    for name, weight in weights.items():
        marker_weights.cloneAndAppend(osim.MarkerWeight(name, weight))
    references = osim.SimTKArrayCoordinateReference()
    for name, weight, value in coordinate_tasks:
        reference = osim.CoordinateReference(name, osim.Constant(value))
        reference.setWeight(weight)
        references.push_back(reference)
    solver = osim.InverseKinematicsSolver(
        model, osim.MarkersReference(table, marker_weights), references, math.inf
    )
    solver.setAccuracy(1e-8)
    coordinates = model.getCoordinateSet()
    Q = np.empty((len(time), coordinates.getSize()))
    objective = np.empty(len(time))
    errors = np.empty((len(time), 3))
    squared = osim.SimTKArrayDouble()
    for f, t in enumerate(time):
        state.setTime(float(t))
        solver.assemble(state) if f == 0 else solver.track(state)
        Q[f] = [coordinates.get(k).getValue(state) for k in range(coordinates.getSize())]
        solver.computeCurrentSquaredMarkerErrors(squared)
        used = [solver.getMarkerNameForIndex(i) for i in range(squared.size())]
        e2 = np.array([squared.getElt(i) for i in range(squared.size())])
        w = np.array([weights[name] for name in used])
        # Simbody's Markers goal leaves a missing marker out of both sums.
        present = np.isfinite(positions[f, [list(names).index(n) for n in used]]).all(axis=1)
        objective[f] = (w * e2)[present].sum() / w[present].sum()
        # InverseKinematicsTool::solve: the RMS divides by every marker in use.
        errors[f] = [e2.sum(), np.sqrt(e2.sum() / e2.size), np.sqrt(e2.max())]
    return Q, objective, errors


def _opensim_tasks(path: Path):
    """What OpenSim reads from an IK task file: the applied marker weights and the applied
    coordinate tasks (name, weight, manual value)."""
    task_set = osim.IKTaskSet(str(path))
    weights, coordinate_tasks = {}, []
    for i in range(task_set.getSize()):
        task = task_set.get(i)
        if not task.getApply():
            continue
        if task.getConcreteClassName() == "IKMarkerTask":
            weights[task.getName()] = task.getWeight()
        else:
            value = osim.IKCoordinateTask.safeDownCast(task).getValue()
            coordinate_tasks.append((task.getName(), task.getWeight(), value))
    return weights, coordinate_tasks


# ---------------------------------------------------------------------------------------------
# Motions and markers
# ---------------------------------------------------------------------------------------------


def _smooth_motion(model, frames: int, seed: int, held=()) -> tuple[np.ndarray, np.ndarray]:
    """Sines of 0.6-1.4 Hz, up to 20° (or a quarter of the range) about a centre inside the
    range, pelvis walking forward at 1 m/s; coordinates in ``held`` stay at their default."""
    rng = np.random.default_rng(seed)
    time = np.arange(frames) / RATE
    Q = np.tile(model.default_values, (frames, 1))
    for k, coordinate in enumerate(model.coordinates):
        if coordinate.name in held:
            continue
        low, high = coordinate.range
        if coordinate.motion_type == "rotational":
            amplitude = min(np.deg2rad(20.0), 0.25 * (high - low))
            centre = np.clip(coordinate.default_value, low + amplitude, high - amplitude)
        else:
            amplitude, centre = 0.03, coordinate.default_value
        frequency, phase = rng.uniform(0.6, 1.4), rng.uniform(0, 2 * np.pi)
        Q[:, k] = centre + amplitude * np.sin(2 * np.pi * frequency * time + phase)
    Q[:, model.coordinate_index("pelvis_tx")] += 1.0 * time
    return time, Q


def _marker_table(time, names, positions) -> MarkerTable:
    return MarkerTable(
        time=np.asarray(time, dtype=float),
        frame_numbers=np.arange(1, len(time) + 1),
        labels=tuple(names),
        positions=positions,
        rate=RATE,
    )


def _noisy(positions, seed: int, missing=()):
    """1 mm Gaussian noise per component; ``missing`` (marker index, frame slice) made NaN."""
    noisy = positions + np.random.default_rng(seed).normal(0.0, NOISE_M, positions.shape)
    for marker, frames in missing:
        noisy[frames, marker] = np.nan
    return noisy


def _rotational_deg(model, Q):
    return np.rad2deg(Q[:, model.rotational])


def _by_coordinate(model, values) -> dict:
    names = [c.name for c in model.coordinates if c.motion_type == "rotational"]
    return dict(zip(names, np.round(values, 6).tolist(), strict=True))


def _rms_per_coordinate_deg(model, A, B):
    return np.sqrt(np.mean((_rotational_deg(model, A) - _rotational_deg(model, B)) ** 2, axis=0))


@pytest.fixture(scope="module")
def default_case(tmp_path_factory):
    """The default model (unclamped copy for OpenSim), a smooth motion (the toes, which no
    marker sees, held at their default) and OpenSim's markers along it."""
    directory = tmp_path_factory.mktemp("ik_default")
    unclamped = _opensim_copy(DEFAULT_MODEL, directory / "default_unclamped.osim")
    model = load_model(unclamped)
    time, Q = _smooth_motion(model, FRAMES, seed=1, held=("mtp_angle_r", "mtp_angle_l"))
    names, positions = _opensim_markers(unclamped, Q)
    return {
        "path": unclamped,
        "model": model,
        "time": time,
        "Q": Q,
        "names": names,
        "positions": positions,
    }


@pytest.fixture(scope="module")
def gait2354_case(reference_dir, tmp_path_factory):
    """gait2354 with the default model's Plug-in-Gait markers placed on its bodies plus four
    foot markers, written by OpenSim; a task file with unequal weights, one marker task not
    applied and two coordinate tasks."""
    directory = tmp_path_factory.mktemp("ik_gait2354")
    default = load_model(DEFAULT_MODEL)
    markers = [
        (m.name, default.bodies[m.body].name, tuple(m.location_in_body)) for m in default.markers
    ]
    path = _opensim_copy(
        reference_dir / "models" / "gait2354.osim",
        directory / "gait2354_markers.osim",
        markers=[*markers, *EXTRA_MARKERS],
    )
    model = load_model(path)
    time, Q = _smooth_motion(model, FRAMES, seed=2)
    names, positions = _opensim_markers(path, Q)
    tasks = ET.Element("IKTaskSet", name="gait2354_tasks")
    objects = ET.SubElement(tasks, "objects")
    for i, name in enumerate(names):
        task = ET.SubElement(objects, "IKMarkerTask", name=name)
        ET.SubElement(task, "apply").text = "false" if name == "T10" else "true"
        ET.SubElement(task, "weight").text = str(1.0 + (i % 4) * 3.0)
    for name, weight, value in (("lumbar_rotation", "0.5", "0.05"), ("mtp_angle_r", "2", "0")):
        task = ET.SubElement(objects, "IKCoordinateTask", name=name)
        ET.SubElement(task, "apply").text = "true"
        ET.SubElement(task, "weight").text = weight
        ET.SubElement(task, "value_type").text = "manual_value"
        ET.SubElement(task, "value").text = value
    task_file = directory / "tasks.xml"
    document = ET.Element("OpenSimDocument", Version="40000")
    document.append(tasks)
    ET.ElementTree(document).write(task_file)
    return {
        "path": path,
        "model": model,
        "time": time,
        "Q": Q,
        "names": names,
        "positions": positions,
        "task_file": task_file,
    }


# ---------------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------------


def test_default_model_noise_free_both_recover_the_motion(default_case):
    model, Q = default_case["model"], default_case["Q"]
    markers = _marker_table(default_case["time"], default_case["names"], default_case["positions"])
    ours = inverse_kinematics(model, markers)
    weights = dict.fromkeys(default_case["names"], 1.0)
    theirs, _, _ = _opensim_ik(
        default_case["path"],
        default_case["time"],
        default_case["names"],
        default_case["positions"],
        weights,
    )
    assert np.abs(_rotational_deg(model, ours.Q) - _rotational_deg(model, Q)).max() < 0.01
    assert np.abs(_rotational_deg(model, theirs) - _rotational_deg(model, Q)).max() < 0.01
    translational = ~model.rotational
    assert np.abs(ours.Q[:, translational] - Q[:, translational]).max() < 1e-5
    assert ours.marker_error_max.max() < 1e-6
    assert (ours.status == "converged").all()
    # The shipped (clamped) model: the motion is inside every range, so the same answer.
    clamped = inverse_kinematics(load_model(DEFAULT_MODEL), markers)
    assert np.abs(_rotational_deg(model, clamped.Q) - _rotational_deg(model, Q)).max() < 0.01


def test_default_model_with_noise_agrees_with_opensim(default_case):
    model = default_case["model"]
    names = default_case["names"]
    missing = [(names.index("LTHI"), slice(10, 16)), (names.index("RTOE"), slice(20, 22))]
    positions = _noisy(default_case["positions"], seed=11, missing=missing)
    markers = _marker_table(default_case["time"], names, positions)
    ours = inverse_kinematics(model, markers)
    theirs, objective, errors = _opensim_ik(
        default_case["path"], default_case["time"], names, positions, dict.fromkeys(names, 1.0)
    )
    rms = _rms_per_coordinate_deg(model, ours.Q, theirs)
    assert rms.max() < 0.1, _by_coordinate(model, rms)
    translational = ~model.rotational
    assert np.abs(ours.Q[:, translational] - theirs[:, translational]).max() < 1e-4
    # Same minimum: the objectives agree (OpenSim's from its own marker errors).
    np.testing.assert_allclose(ours.objective, objective, rtol=1e-3)
    # The marker errors file's three columns, as OpenSim's tool computes them.
    ours_errors = ours.marker_errors_table().data
    np.testing.assert_allclose(ours_errors, errors, rtol=1e-4, atol=1e-9)
    # Missing markers are left out of their frames and reported as NaN errors.
    assert np.isnan(ours.marker_errors[10:16, ours.marker_names.index("LTHI")]).all()
    assert np.isfinite(ours.marker_errors[16:, ours.marker_names.index("LTHI")]).all()


def test_gait2354_with_task_file_agrees_with_opensim(gait2354_case):
    case = gait2354_case
    model, names = case["model"], case["names"]
    tasks = read_ik_tasks(case["task_file"])
    assert "T10" not in tasks.marker_weights and tasks.not_applied == ("T10",)
    weights = tasks.marker_weights
    their_weights, their_tasks = _opensim_tasks(case["task_file"])
    assert their_weights == weights
    assert their_tasks == [(t.name, t.weight, t.value) for t in tasks.coordinate_tasks]
    # Noise-free, markers only: both recover the motion (the toes included).
    clean = _marker_table(case["time"], names, case["positions"])
    ours = inverse_kinematics(model, clean, weights=weights)
    theirs, _, _ = _opensim_ik(case["path"], case["time"], names, case["positions"], weights)
    assert np.abs(_rotational_deg(model, ours.Q) - _rotational_deg(model, case["Q"])).max() < 0.01
    assert np.abs(_rotational_deg(model, theirs) - _rotational_deg(model, case["Q"])).max() < 0.01
    assert "T10" in ours.model_markers_unused
    # 1 mm noise, a missing marker, the coordinate tasks: the same answer as OpenSim.
    missing = [(names.index("RMT2"), slice(5, 12))]
    positions = _noisy(case["positions"], seed=12, missing=missing)
    noisy = _marker_table(case["time"], names, positions)
    ours = inverse_kinematics(
        model, noisy, weights=weights, coordinate_tasks=tasks.coordinate_tasks
    )
    theirs, _, _ = _opensim_ik(
        case["path"], case["time"], names, positions, their_weights, their_tasks
    )
    rms = _rms_per_coordinate_deg(model, ours.Q, theirs)
    assert rms.max() < 0.1, _by_coordinate(model, rms)
    # The coordinate tasks pulled the solution: without them it differs.
    free = inverse_kinematics(model, noisy, weights=weights)
    assert _rms_per_coordinate_deg(model, free.Q, theirs).max() > 0.1


def test_a_trial_that_turns_round_is_followed_as_opensim_tracks_it(default_case):
    """The pelvis turns 160° in 0.8 s. Solved only from the first frame's pose and from
    interpolation, some frames land with a foot in a wrong configuration (seen: left ankle
    and subtalar 10-17° off); the re-solves from solved neighbours must find what OpenSim's
    frame-to-frame tracking finds."""
    model = default_case["model"]
    time, Q = _smooth_motion(model, FRAMES, seed=6, held=("mtp_angle_r", "mtp_angle_l"))
    turn = model.coordinate_index("pelvis_rotation")
    Q[:, turn] = np.deg2rad(-80.0 + 160.0 * time / time[-1])
    names, positions = _opensim_markers(default_case["path"], Q)
    positions = _noisy(positions, seed=15)
    ours = inverse_kinematics(model, _marker_table(time, names, positions))
    theirs, _, _ = _opensim_ik(
        default_case["path"], time, names, positions, dict.fromkeys(names, 1.0)
    )
    rms = _rms_per_coordinate_deg(model, ours.Q, theirs)
    assert rms.max() < 0.1, _by_coordinate(model, rms)
    assert ours.marker_error_rms.max() < 0.003


def test_locked_coordinates_stay_at_their_default_as_in_opensim(default_case, tmp_path):
    """Three coordinates locked that the motion moves: the fit leaves about 15 mm of marker
    error, a hard case for Gauss-Newton (large residuals; seen without the secant term:
    hundreds of iterations, and a left foot branch 25-40 % worse than OpenSim's). The
    unclamped subtalar angle may also come out 2π away (the same pose), and must be
    unwrapped to follow OpenSim's tracking."""
    locked = ("lumbar_bending", "lumbar_rotation", "subtalar_angle_r")
    path = _opensim_copy(DEFAULT_MODEL, tmp_path / "locked.osim", locked=locked)
    model = load_model(path)
    names = default_case["names"]
    positions = _noisy(default_case["positions"], seed=16)
    ours = inverse_kinematics(model, _marker_table(default_case["time"], names, positions))
    theirs, _, _ = _opensim_ik(
        path, default_case["time"], names, positions, dict.fromkeys(names, 1.0)
    )
    indices = [model.coordinate_index(name) for name in locked]
    assert (ours.Q[:, indices] == model.default_values[indices]).all()
    assert "lumbar_rotation" in ours.parameters["locked"]
    rms = _rms_per_coordinate_deg(model, ours.Q, theirs)
    assert rms.max() < 0.1, _by_coordinate(model, rms)


def test_clamped_coordinates_stay_in_range_at_least_as_well_as_opensim(tmp_path):
    """The shipped model (clamped coordinates) on a motion whose knees hyperextend 8° past
    their 10° limit: histact stays in range and its objective is never above OpenSim's."""
    model = load_model(DEFAULT_MODEL)
    time, Q = _smooth_motion(model, 30, seed=3, held=("mtp_angle_r", "mtp_angle_l"))
    knees = [model.coordinate_index(n) for n in ("knee_angle_r", "knee_angle_l")]
    Q[:, knees] = np.deg2rad(18.0) * np.sin(np.pi * time / time[-1])[:, None]
    names, positions = _opensim_markers(DEFAULT_MODEL, Q)
    positions = _noisy(positions, seed=13)
    ours = inverse_kinematics(model, _marker_table(time, names, positions))
    _, objective, _ = _opensim_ik(DEFAULT_MODEL, time, names, positions, dict.fromkeys(names, 1.0))
    low, high = model.ranges[:, 0], model.ranges[:, 1]
    assert (ours.Q >= low - 1e-12).all() and (ours.Q <= high + 1e-12).all()
    assert np.isclose(ours.Q[:, knees], high[knees]).any()  # the limit is reached
    assert (ours.objective <= objective * (1 + 1e-6)).all()


def test_marker_errors_file_and_motion_from_the_cli(default_case, tmp_path):
    names = default_case["names"]
    positions = _noisy(default_case["positions"], seed=14)
    trc = tmp_path / "walk.trc"
    write_trc(trc, _marker_table(default_case["time"], names, positions), units="mm")
    toml = tmp_path / "weights.toml"
    toml.write_text("[markers]\n" + "".join(f"{n} = 1.0\n" for n in names), encoding="utf-8")
    out = tmp_path / "results" / "ik.mot"
    start, end = default_case["time"][5], default_case["time"][30]
    code = main(
        [
            "ik",
            "--model",
            str(default_case["path"]),
            "--markers",
            str(trc),
            "--out",
            str(out),
            "--weights",
            str(toml),
            "--time",
            str(start),
            str(end),
        ]
    )
    assert code == 0
    motion, errors = read_sto(out), read_sto(tmp_path / "results" / "ik_marker_errors.sto")
    assert motion.in_degrees and len(motion.time) == 26
    assert (tmp_path / "results" / "ik.mot.json").is_file()
    model = default_case["model"]
    library = inverse_kinematics(model, read_trc(trc), time_range=(start, end))
    rotational = np.array(model.rotational)
    np.testing.assert_allclose(
        motion.data[:, rotational], np.rad2deg(library.Q[:, rotational]), atol=1e-9
    )
    # Marker errors as OpenSim defines them, recomputed from the written motion.
    Q = library.Q
    X = marker_positions(model, Q)
    order = [model.marker_names.index(n) for n in names]
    e = np.linalg.norm(X[:, order] - read_trc(trc).positions[5:31], axis=2)
    np.testing.assert_allclose(errors.column("marker_error_RMS"), np.sqrt((e**2).mean(1)))
    np.testing.assert_allclose(errors.column("marker_error_max"), e.max(1))
    np.testing.assert_allclose(errors.column("total_squared_error"), (e**2).sum(1))


def test_model_markers_absent_from_the_file_are_skipped_as_opensims_tool_skips_them(
    default_case, tmp_path, capsys
):
    """A marker file without RKNE and LHEE, LTOE blank in every frame, and a marker the model
    lacks: OpenSim's InverseKinematicsTool (its task set weighting every model marker) skips
    the three and ignores the fourth; so does histact, warning about the three and listing
    them in ik.mot.json, with the same angles and marker errors."""
    names = default_case["names"]
    keep = [i for i, n in enumerate(names) if n not in ("RKNE", "LHEE")]
    positions = _noisy(default_case["positions"], seed=17)[:, keep]
    labels = [names[i] for i in keep]
    positions[:, labels.index("LTOE")] = np.nan
    extra = positions[:, :1] + 0.05  # a marker of the lab's set the model does not have
    trc = tmp_path / "incomplete.trc"
    table = _marker_table(
        default_case["time"], [*labels, "XTRA"], np.concatenate((positions, extra), axis=1)
    )
    write_trc(trc, table)
    model = default_case["model"]
    ours = inverse_kinematics(model, read_trc(trc), source=trc)
    assert sorted(ours.markers_absent) == ["LHEE", "LTOE", "RKNE"]
    assert ours.markers_ignored == ("XTRA",)
    assert "LTOE" not in ours.marker_names and len(ours.marker_names) == len(names) - 3
    assert all(n in " ".join(ours.warnings) for n in ("RKNE", "LHEE", "LTOE"))
    _, motion, errors = _opensim_ik_tool(
        tmp_path, default_case["path"], trc, dict.fromkeys(names, 1.0)
    )
    theirs = np.column_stack([_in_si(model, motion, name) for name in model.coordinate_names])
    rms = _rms_per_coordinate_deg(model, ours.Q, theirs)
    assert rms.max() < 0.1, _by_coordinate(model, rms)
    # OpenSim's marker errors: the blank LTOE counts in the RMS denominator, the others not.
    np.testing.assert_allclose(ours.marker_error_rms, errors.column("marker_error_RMS"), atol=2e-5)
    np.testing.assert_allclose(ours.marker_error_max, errors.column("marker_error_max"), atol=2e-5)

    out = tmp_path / "histact" / "ik.mot"
    assert (
        main(["ik", "--model", str(default_case["path"]), "--markers", str(trc), "--out", str(out)])
        == 0
    )
    message = capsys.readouterr().err
    assert message.startswith(f"warning: {trc}: ") and all(
        n in message for n in ("RKNE", "LHEE", "LTOE")
    )
    record = json.loads(Path(f"{out}.json").read_text(encoding="utf-8"))["results"]
    assert sorted(record["model_markers_absent"]) == ["LHEE", "LTOE", "RKNE"]
    assert record["markers_ignored_not_in_model"] == ["XTRA"]


def test_a_file_without_any_model_marker_is_a_clear_error(default_case, tmp_path, capsys):
    positions = default_case["positions"][:, :2].copy()
    positions[:, 1] = np.nan  # a model marker, blank in every frame
    trc = tmp_path / "foreign.trc"
    write_trc(
        trc, _marker_table(default_case["time"], ["XTRA", default_case["names"][1]], positions)
    )
    with pytest.raises(HistactError) as error:
        inverse_kinematics(default_case["model"], read_trc(trc), source=trc)
    assert str(trc) in str(error.value) and "no marker of the file" in str(error.value)
    out = tmp_path / "ik.mot"
    assert (
        main(["ik", "--model", str(default_case["path"]), "--markers", str(trc), "--out", str(out)])
        == 2
    )
    assert str(trc) in capsys.readouterr().err
    assert not out.exists() and not (tmp_path / "ik_marker_errors.sto").exists()


def test_toml_and_xml_tasks_read_the_same(tmp_path):
    xml = tmp_path / "tasks.xml"
    xml.write_text(
        "<OpenSimDocument><InverseKinematicsTool><IKTaskSet><objects>"
        "<IKMarkerTask name='RASI'><apply>true</apply><weight>10</weight></IKMarkerTask>"
        "<IKMarkerTask name='LASI'><apply>false</apply><weight>3</weight></IKMarkerTask>"
        "<IKCoordinateTask name='knee_angle_r'><apply>true</apply><weight>5</weight>"
        "<value_type>manual_value</value_type><value>-0.2</value></IKCoordinateTask>"
        "</objects></IKTaskSet></InverseKinematicsTool></OpenSimDocument>",
        encoding="utf-8",
    )
    toml = tmp_path / "tasks.toml"
    toml.write_text(
        "[markers]\nRASI = 10\nLASI = {weight = 3, apply = false}\n"
        "[coordinates.knee_angle_r]\nweight = 5\nvalue_type = 'manual_value'\nvalue = -0.2\n",
        encoding="utf-8",
    )
    a, b = read_ik_tasks(xml), read_ik_tasks(toml)
    assert a.marker_weights == b.marker_weights == {"RASI": 10.0}
    assert a.coordinate_tasks == b.coordinate_tasks
    assert a.not_applied == b.not_applied == ("LASI",)


# ---------------------------------------------------------------------------------------------
# Coupled (dependent) coordinates, and from_file coordinate tasks against the whole tool
# ---------------------------------------------------------------------------------------------

# The coupled model's dependent coordinates and the couplers' independent ones.
DEPENDENT = {"knee_angle_r_beta": "knee_angle_r", "patella_shift_l": "knee_angle_l"}


def _names(*names: str):
    array = osim.ArrayStr()
    for name in names:
        array.append(name)
    return array


def _spline(points):
    function = osim.SimmSpline()
    for x, y in points:
        function.addPoint(x, y)
    return function


def _add_patella(model, side: str, coordinate: str, axis_functions: dict):
    """A patella body on a CustomJoint from the femur, moved by ``coordinate`` through
    ``axis_functions`` (transform axis 0-2 rotations about z, x, y; 3-5 translations along
    x, y, z); the other axes are Constant(0). As Rajagopal 2016's patellofemoral joints."""
    body = osim.Body(f"patella_{side}", 0.0975, osim.Vec3(0), osim.Inertia(2.9e-5, 2.9e-5, 1.1e-5))
    model.addBody(body)
    transform = osim.SpatialTransform()
    for j, direction in enumerate(
        [(0, 0, 1), (1, 0, 0), (0, 1, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    ):
        axis = transform.updTransformAxis(j)
        axis.setAxis(osim.Vec3(*direction))
        function = axis_functions.get(j)
        if function is None:
            function = osim.Constant(0.0)
        else:
            axis.setCoordinateNames(_names(coordinate))
        axis.setFunction(function)
        function.thisown = False  # the axis owns it
    joint = osim.CustomJoint(
        f"patellofemoral_{side}",
        model.getBodySet().get(f"femur_{side}"),
        osim.Vec3(-0.008, -0.40, 0.0),
        osim.Vec3(0),
        body,
        osim.Vec3(0),
        osim.Vec3(0),
        transform,
    )
    model.addJoint(joint)
    return body


def _build_coupled_model(out: Path) -> Path:
    """The default model with two patellae written by OpenSim, every coordinate unclamped:
    right, knee_angle_r_beta (rotational) = SimmSpline(knee_angle_r), turning the patella and
    translating it along SimmSplines of knee_angle_r_beta (a chain: markers → beta → knee);
    left, patella_shift_l (translational) = 1.1 · LinearFunction(knee_angle_l). Two markers on
    each patella."""
    model = osim.Model(str(DEFAULT_MODEL))
    slide_x = _spline(
        [(-2.0944, 0.0155), (-1.0, 0.039), (-0.5, 0.048), (0.0, 0.0524), (0.1745, 0.053)]
    )
    slide_y = _spline(
        [(-2.0944, -0.025), (-1.0, -0.0226), (-0.5, -0.017), (0.0, -0.0108), (0.1745, -0.01)]
    )
    right = _add_patella(
        model, "r", "knee_angle_r_beta", {0: osim.LinearFunction(1.0, 0.0), 3: slide_x, 4: slide_y}
    )
    left = _add_patella(model, "l", "patella_shift_l", {3: osim.LinearFunction(1.0, 0.0)})
    couplers = (
        (
            "knee_angle_r",
            "knee_angle_r_beta",
            _spline([(-2.0944, -1.92), (-1.2, -1.05), (-0.5, -0.42), (0.0, 0.0), (0.1745, 0.16)]),
            1.0,
        ),
        ("knee_angle_l", "patella_shift_l", osim.LinearFunction(-0.02, 0.045), 1.1),
    )
    for independent, dependent, function, scale in couplers:
        coupler = osim.CoordinateCouplerConstraint()
        coupler.setName(f"{dependent}_follows_{independent}")
        coupler.setIndependentCoordinateNames(_names(independent))
        coupler.setDependentCoordinateName(dependent)
        coupler.setFunction(function)
        function.thisown = False
        osim.PropertyHelper.setValueDouble(scale, coupler.updPropertyByName("scale_factor"))
        model.addConstraint(coupler)
    for name, body, location in (
        ("RPAT1", right, (0.03, 0.0, 0.0)),
        ("RPAT2", right, (0.02, -0.03, 0.02)),
        ("LPAT1", left, (0.03, 0.0, 0.0)),
        ("LPAT2", left, (0.02, -0.03, -0.02)),
    ):
        model.addMarker(osim.Marker(name, body, osim.Vec3(*location)))
    model.finalizeFromProperties()
    coordinates = model.getCoordinateSet()
    coordinates.get("knee_angle_r_beta").setRangeMin(-2.5)
    coordinates.get("knee_angle_r_beta").setRangeMax(0.5)
    coordinates.get("patella_shift_l").setRangeMin(-0.2)
    coordinates.get("patella_shift_l").setRangeMax(0.2)
    for k in range(coordinates.getSize()):
        coordinates.get(k).set_clamped(False)
    model.finalizeConnections()
    model.printToXML(str(out))
    return out


def _opensim_coupled(path: Path, values: dict) -> dict:
    """OpenSim's CoordinateCouplerConstraints of the model at ``path`` applied to independent
    coordinate values (name → array, rad or m): {dependent: scale_factor · f(independent)}."""
    model = osim.Model(str(path))
    constraints = model.getConstraintSet()
    dependent = {}
    for i in range(constraints.getSize()):
        coupler = osim.CoordinateCouplerConstraint.safeDownCast(constraints.get(i))
        independent = coupler.getIndependentCoordinateNames().get(0)
        scale = osim.PropertyHelper.getValueDouble(coupler.getPropertyByName("scale_factor"))
        function = coupler.getFunction()
        dependent[coupler.getDependentCoordinateName()] = np.array(
            [scale * function.calcValue(osim.Vector(1, float(x))) for x in values[independent]]
        )
    return dependent


def _opensim_ik_tool(
    directory: Path,
    model_path,
    trc,
    marker_weights,
    coordinate_tasks=(),
    coordinate_file=None,
    name="ik",
):
    """OpenSim's InverseKinematicsTool run from a setup file written into ``directory``
    (accuracy 1e-8, constraints strictly enforced): ``coordinate_tasks`` are (name, weight,
    value_type) and ``coordinate_file`` its coordinate_file. Returns the setup file, the motion
    it writes and its marker errors file."""
    root = ET.Element("OpenSimDocument", Version="40000")
    tool = ET.SubElement(root, "InverseKinematicsTool", name=name)
    ET.SubElement(tool, "results_directory").text = str(directory)
    ET.SubElement(tool, "model_file").text = str(model_path)
    ET.SubElement(tool, "constraint_weight").text = "Inf"
    ET.SubElement(tool, "accuracy").text = "1e-08"
    objects = ET.SubElement(ET.SubElement(tool, "IKTaskSet"), "objects")
    for marker, weight in marker_weights.items():
        task = ET.SubElement(objects, "IKMarkerTask", name=marker)
        ET.SubElement(task, "apply").text = "true"
        ET.SubElement(task, "weight").text = repr(float(weight))
    for coordinate, weight, value_type in coordinate_tasks:
        task = ET.SubElement(objects, "IKCoordinateTask", name=coordinate)
        ET.SubElement(task, "apply").text = "true"
        ET.SubElement(task, "weight").text = repr(float(weight))
        ET.SubElement(task, "value_type").text = value_type
    ET.SubElement(tool, "marker_file").text = str(trc)
    ET.SubElement(tool, "coordinate_file").text = str(coordinate_file or "Unassigned")
    motion = directory / f"{name}_opensim.mot"
    ET.SubElement(tool, "output_motion_file").text = str(motion)
    setup = directory / f"{name}_setup.xml"
    ET.ElementTree(root).write(setup)
    assert osim.InverseKinematicsTool(str(setup)).run()
    return setup, read_sto(motion), read_sto(directory / f"{name}_ik_marker_errors.sto")


def _in_si(model, table, name: str) -> np.ndarray:
    """A coordinate's column of an .mot table in rad or m."""
    column = table.column(name)
    rotational = model.coordinate(name).motion_type == "rotational"
    return np.deg2rad(column) if rotational and table.in_degrees else column


@pytest.fixture(scope="module")
def coupled_case(tmp_path_factory):
    """The coupled model, a smooth motion whose dependent coordinates follow OpenSim's couplers
    (the toes held), and OpenSim's markers along it."""
    directory = tmp_path_factory.mktemp("ik_coupled")
    path = _build_coupled_model(directory / "coupled.osim")
    model = load_model(path)
    time, Q = _smooth_motion(model, FRAMES, seed=4, held=("mtp_angle_r", "mtp_angle_l"))
    independent = {name: Q[:, model.coordinate_index(name)] for name in DEPENDENT.values()}
    for name, values in _opensim_coupled(path, independent).items():
        Q[:, model.coordinate_index(name)] = values
    names, positions = _opensim_markers(path, Q)
    return {
        "directory": directory,
        "path": path,
        "model": model,
        "time": time,
        "Q": Q,
        "names": names,
        "positions": positions,
    }


def test_coupled_coordinates_noise_free_both_recover_the_motion(coupled_case):
    case = coupled_case
    model, Q = case["model"], case["Q"]
    assert {c.dependent: c.independent for c in model.couplers} == DEPENDENT
    assert model.coordinate("knee_angle_r_beta").motion_type == "rotational"
    markers = _marker_table(case["time"], case["names"], case["positions"])
    ours = inverse_kinematics(model, markers)
    theirs, _, _ = _opensim_ik(
        case["path"],
        case["time"],
        case["names"],
        case["positions"],
        dict.fromkeys(case["names"], 1.0),
    )
    # Every coordinate, the dependent ones included, back to the motion (measured: histact
    # 2e-6°, OpenSim 2.6e-3° at accuracy 1e-8; translations 2.5e-9 m and 2.3e-7 m).
    assert np.abs(_rotational_deg(model, ours.Q) - _rotational_deg(model, Q)).max() < 0.01
    assert np.abs(_rotational_deg(model, theirs) - _rotational_deg(model, Q)).max() < 0.01
    translational = ~model.rotational
    assert np.abs(ours.Q[:, translational] - Q[:, translational]).max() < 1e-5
    dependent = [model.coordinate_index(name) for name in DEPENDENT]
    assert np.abs(ours.Q[:, dependent] - Q[:, dependent]).max() < 1e-7
    assert np.abs(theirs[:, dependent] - Q[:, dependent]).max() < 1e-5
    assert ours.marker_error_max.max() < 1e-6
    assert {"RPAT1", "RPAT2", "LPAT1", "LPAT2"} <= set(ours.marker_names)


def test_coupled_coordinates_with_noise_match_opensims_tool_and_follow_the_couplers(
    coupled_case, tmp_path
):
    """1 mm noise, a patella marker missing for some frames: `histact ik` and OpenSim's
    InverseKinematicsTool on the same .trc; both ik.mot hold the dependent coordinates as
    the couplers give them (beta in degrees, the shift in metres)."""
    case = coupled_case
    model, names = case["model"], case["names"]
    positions = _noisy(case["positions"], seed=21, missing=[(names.index("RPAT2"), slice(8, 14))])
    trc = tmp_path / "coupled.trc"
    write_trc(trc, _marker_table(case["time"], names, positions), units="mm")
    _, theirs, their_errors = _opensim_ik_tool(
        tmp_path, case["path"], trc, dict.fromkeys(names, 1.0), name="coupled"
    )
    out = tmp_path / "histact" / "ik.mot"
    assert main(["ik", "--model", str(case["path"]), "--markers", str(trc), "--out", str(out)]) == 0
    ours = read_sto(out)
    assert ours.labels == theirs.labels == model.coordinate_names
    assert ours.in_degrees and theirs.in_degrees
    np.testing.assert_allclose(ours.time, theirs.time, atol=1e-12)
    rotational = np.array(model.rotational)
    # Measured: 6.5e-4° RMS at most (subtalar_angle_l), beta 3.3e-5°; translations 3.2e-7 m.
    rms = np.sqrt(np.mean((ours.data - theirs.data) ** 2, axis=0))[rotational]
    assert rms.max() < 0.1, _by_coordinate(model, rms)
    assert np.abs(ours.data - theirs.data)[:, ~rotational].max() < 1e-4
    # The dependent columns are the couplers' functions of the independent columns, as written
    # (measured: histact's exact, OpenSim's within 5e-9).
    for table, tolerance in ((ours, 1e-12), (theirs, 1e-6)):
        coupled = _opensim_coupled(
            case["path"], {name: _in_si(model, table, name) for name in DEPENDENT.values()}
        )
        for name, values in coupled.items():
            np.testing.assert_allclose(_in_si(model, table, name), values, rtol=0, atol=tolerance)
    # The marker errors files agree too.
    our_errors = read_sto(tmp_path / "histact" / "ik_marker_errors.sto")
    np.testing.assert_allclose(our_errors.data, their_errors.data, rtol=1e-3, atol=1e-9)


def _from_file_targets(time):
    """The coordinate file's values (rad or m) at ``time``: away from the marker motion, so
    the tasks pull."""
    return {
        "hip_rotation_r": np.deg2rad(12.0 * np.sin(2 * np.pi * 0.8 * time + 1.0)),
        "lumbar_rotation": np.deg2rad(8.0 * np.cos(2 * np.pi * 1.3 * time)),
        "pelvis_ty": 0.95 + 0.02 * np.sin(2 * np.pi * 1.7 * time),
        "knee": np.deg2rad(-35.0 + 25.0 * np.sin(2 * np.pi * 1.1 * time)),
    }


@pytest.mark.parametrize(
    ("case_name", "knee"), [("default_case", "knee_angle_r"), ("coupled_case", "knee_angle_r_beta")]
)
def test_from_file_coordinate_tasks_match_opensims_tool(request, tmp_path, case_name, knee):
    """IKCoordinateTasks with value_type from_file and the tool's coordinate_file: a .mot in
    degrees at 20 Hz from -0.1 s to 0.9 s (the markers: 50 Hz, 0-0.78 s), so the values
    between its rows matter; OpenSim splines it (GCVSplineSet(5)), and linear interpolation
    was measured 0.25° RMS off OpenSim. Tasks on two angles, a translation and a knee angle
    (on the coupled model the dependent knee_angle_r_beta), weighted so that they pull the
    fit 30-45 mm RMS away from the markers: the balance of the two terms is tested too."""
    case = request.getfixturevalue(case_name)
    model, names = case["model"], case["names"]
    positions = _noisy(case["positions"], seed=31)
    trc = tmp_path / "walk.trc"
    write_trc(trc, _marker_table(case["time"], names, positions), units="mm")
    file_time = np.round(np.arange(-0.1, 0.9001, 0.05), 10)
    values = _from_file_targets(file_time)
    values[knee] = values.pop("knee")
    labels = tuple(values)
    data = np.column_stack(
        [
            np.rad2deg(values[name])
            if model.coordinate(name).motion_type == "rotational"
            else values[name]
            for name in labels
        ]
    )
    coordinate_file = tmp_path / "coordinates.mot"
    write_sto(
        coordinate_file,
        TimeSeriesTable(
            time=file_time, labels=labels, data=data, name="coordinates", in_degrees=True
        ),
    )
    weights = {"hip_rotation_r": 0.02, "lumbar_rotation": 0.1, "pelvis_ty": 10.0, knee: 0.05}
    setup, theirs, _ = _opensim_ik_tool(
        tmp_path,
        case["path"],
        trc,
        dict.fromkeys(names, 1.0),
        [(name, weight, "from_file") for name, weight in weights.items()],
        coordinate_file,
        name="from_file",
    )
    tasks = read_ik_tasks(setup)
    assert [(t.name, t.weight, t.value_type) for t in tasks.coordinate_tasks] == [
        (name, weight, "from_file") for name, weight in weights.items()
    ]
    out = tmp_path / "histact" / "ik.mot"
    arguments = ["ik", "--model", str(case["path"]), "--markers", str(trc), "--out", str(out)]
    assert (
        main([*arguments, "--weights", str(setup), "--coordinate-file", str(coordinate_file)]) == 0
    )
    ours = read_sto(out)
    assert ours.labels == theirs.labels
    rotational = np.array(model.rotational)
    # Measured: 2.4e-5° RMS at most on the default model, 1.2e-4° on the coupled one (both
    # subtalar_angle_l); translations 4.4e-8 m and 1.4e-7 m.
    rms = np.sqrt(np.mean((ours.data - theirs.data) ** 2, axis=0))[rotational]
    assert rms.max() < 0.01, _by_coordinate(model, rms)
    assert np.abs(ours.data - theirs.data)[:, ~rotational].max() < 1e-5
    # The tasks pulled: without them the answer is far off.
    assert main([*arguments[:-1], str(tmp_path / "free" / "ik.mot")]) == 0
    free = read_sto(tmp_path / "free" / "ik.mot")
    assert np.abs(free.data - theirs.data)[:, rotational].max() > 1.0


def test_from_file_coordinate_file_problems_are_clear_errors(default_case, tmp_path, capsys):
    """A coordinate file lacking a from_file task's column, or not covering the marker
    frames: one line naming the file and the problem, exit 2, nothing written."""
    names = default_case["names"]
    trc = tmp_path / "walk.trc"
    write_trc(trc, _marker_table(default_case["time"], names, default_case["positions"]))
    weights = tmp_path / "tasks.toml"
    weights.write_text(
        "[markers]\n"
        + "".join(f"{n} = 1.0\n" for n in names)
        + "[coordinates.knee_angle_r]\nweight = 0.1\nvalue_type = 'from_file'\n",
        encoding="utf-8",
    )
    out = tmp_path / "results" / "ik.mot"
    arguments = [
        "ik",
        "--model",
        str(default_case["path"]),
        "--markers",
        str(trc),
        "--out",
        str(out),
        "--weights",
        str(weights),
    ]
    # No coordinate file at all.
    assert main(arguments) == 2
    assert "knee_angle_r" in capsys.readouterr().err
    for label, file_time, expected in (
        (
            "hip_flexion_r",
            np.linspace(0.0, 1.0, 11),
            "no column for coordinate task(s) knee_angle_r",
        ),
        ("knee_angle_r", np.linspace(0.2, 1.0, 11), "do not cover the marker frames"),
    ):
        coordinate_file = tmp_path / f"{label}.mot"
        write_sto(
            coordinate_file,
            TimeSeriesTable(
                time=file_time, labels=(label,), data=np.zeros((11, 1)), in_degrees=True
            ),
        )
        assert main([*arguments, "--coordinate-file", str(coordinate_file)]) == 2
        message = capsys.readouterr().err
        assert str(coordinate_file) in message and expected in message, message
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_a_one_row_coordinate_file_is_a_constant_target(default_case):
    """OpenSim's spline needs six rows; histact holds a single row as a constant, which must
    give exactly what the same value as a manual_value task gives (in degrees in the file)."""
    model = default_case["model"]
    names = default_case["names"]
    markers = _marker_table(default_case["time"], names, _noisy(default_case["positions"], 41))
    value = -0.6
    table = TimeSeriesTable(
        time=np.array([0.3]),
        labels=("knee_angle_r",),
        data=np.array([[np.rad2deg(value)]]),
        in_degrees=True,
    )
    from_file = inverse_kinematics(
        model,
        markers,
        coordinate_tasks=[CoordinateTask("knee_angle_r", 0.5, "from_file")],
        coordinate_values=table,
    )
    manual = inverse_kinematics(
        model,
        markers,
        coordinate_tasks=[CoordinateTask("knee_angle_r", 0.5, "manual_value", value)],
    )
    np.testing.assert_allclose(from_file.Q, manual.Q, rtol=0, atol=1e-12)
    assert "from_file_values" in from_file.parameters
    free = inverse_kinematics(model, markers)
    knee = model.coordinate_index("knee_angle_r")
    assert np.abs(from_file.Q[:, knee] - free.Q[:, knee]).max() > np.deg2rad(1.0)


def test_a_trial_solved_in_chunks_of_frames_equals_it_solved_at_once(default_case):
    """Long trials are solved CHUNK_FRAMES frames at a time (memory stays bounded): in chunks
    of 7 frames the noisy 40-frame trial gives the angles of one batched solve to 1e-12."""
    names = default_case["names"]
    markers = _marker_table(default_case["time"], names, _noisy(default_case["positions"], 18))
    whole = inverse_kinematics(default_case["model"], markers)
    chunked = inverse_kinematics(default_case["model"], markers, chunk_frames=7)
    np.testing.assert_allclose(chunked.Q, whole.Q, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(chunked.iterations, whole.iterations)
    np.testing.assert_allclose(chunked.objective, whole.objective, rtol=1e-9, atol=1e-18)
    assert chunked.parameters["chunk_frames"] == 7


def test_a_still_trial_is_solved_from_its_first_frame_as_the_key_frames_solve_it(
    default_case, monkeypatch
):
    """A still trial (every marker within STILL_DISTANCE of its first-frame place) is solved
    from its first frame's solution by predicted Gauss-Newton starts: the angles of the
    coarse-to-fine solve (key frames from the default pose) to step-tolerance level, in fewer
    kinematics calls, and the same to 1e-12 in chunks of 7 frames (a marker missing in a few
    frames, so their starts are predicted with the other markers' weights)."""
    from histact.algorithms import inverse_kinematics as ik

    names, model = default_case["names"], default_case["model"]
    still = np.repeat(default_case["positions"][:1], 40, axis=0)
    still += 0.004 * np.sin(np.linspace(0, 3, 40))[:, None, None]  # a slow 4 mm sway
    markers = _marker_table(
        default_case["time"][:40], names, _noisy(still, 21, [(3, slice(9, 14))])
    )
    calls = []
    evaluate = ik._Problem.evaluate

    def counted(self, Z, frames, jacobians=True):
        calls.append(len(frames))
        return evaluate(self, Z, frames, jacobians)

    monkeypatch.setattr(ik._Problem, "evaluate", counted)
    from_first = inverse_kinematics(model, markers)
    still_calls = len(calls)
    chunked = inverse_kinematics(model, markers, chunk_frames=7)
    monkeypatch.setattr(ik, "STILL_DISTANCE", 0.001)  # not still: key frames, halving
    calls.clear()
    coarse = inverse_kinematics(model, markers)
    assert still_calls < len(calls)
    assert from_first.parameters["solved_as"].startswith("still")
    assert coarse.parameters["solved_as"] == "key frames, halving"
    assert np.abs(from_first.Q - coarse.Q)[:, model.rotational].max() < 1e-6
    np.testing.assert_allclose(from_first.objective, coarse.objective, rtol=1e-9)
    assert (from_first.status == "converged").all()
    np.testing.assert_allclose(chunked.Q, from_first.Q, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(chunked.iterations, from_first.iterations)


def test_a_still_trials_first_frame_is_solved_at_once_and_staged_only_where_it_fits_poorly(
    default_case, monkeypatch
):
    """The first frame of a still trial is solved with every coordinate at once from the
    default pose (as OpenSim's first assemble); only an objective above DIRECT_OBJECTIVE has it
    solved again staged, root first, the better kept: the same angles either way, in fewer
    kinematics calls without the staged solve."""
    from histact.algorithms import inverse_kinematics as ik

    model = default_case["model"]
    pose = np.repeat(default_case["positions"][5:6], 12, axis=0)
    markers = _marker_table(default_case["time"][:12], default_case["names"], _noisy(pose, 4))
    sizes = []
    evaluate = ik._Problem.evaluate
    monkeypatch.setattr(
        ik._Problem, "evaluate", lambda self, *a, **k: sizes.append(1) or evaluate(self, *a, **k)
    )
    direct = inverse_kinematics(model, markers)
    direct_calls = len(sizes)
    monkeypatch.setattr(ik, "DIRECT_OBJECTIVE", 0.0)  # every fit "poor": staged as well
    sizes.clear()
    both = inverse_kinematics(model, markers)
    assert direct.parameters["solved_as"].startswith("still")
    assert direct_calls < len(sizes) - 5  # the staged solve: several calls more
    assert np.abs(direct.Q - both.Q)[:, model.rotational].max() < 1e-6
    np.testing.assert_allclose(direct.objective, both.objective, rtol=1e-9)
    assert (direct.status == "converged").all() and (both.status == "converged").all()
