"""Static optimization on Rajagopal2016 (80 Millard2012 muscles: non-default curves, fiber
damping 0.1, 46 compliant and 34 rigid tendons; patella couplers; locked subtalar, mtp and
wrist coordinates with CoordinateActuators on the wrists) against OpenSim 4.6's
StaticOptimization run here on the same files.

The motion: the 15 frames (0.23 s) of ``gait10dof18musc/walk_ik.mot`` on Rajagopal2016's
coordinates (its knee angle has the opposite sign), with hip adduction and rotation, pelvis
list, elbows and forearms moving as well, and the trial's ground reactions applied to
calcn_r/calcn_l; reserves of optimal force 1 on the muscle-crossed coordinates and 1000 on the
others (``test_static_optimization.write_reserves``). Both programs solve the first 10 frames
(OpenSim takes about 3 s a frame on this model).

The model file: OpenSim reads ``Rajagopal2016.osim``'s ``<defaults>`` block as default property
values; the test writes a copy with those values written into every object that lacks them and
the block removed (what histact reads at this commit; OpenSim's activations on the copy and on
the published file were measured identical, max difference 0).
"""

from __future__ import annotations

import copy
import dataclasses
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from histact.algorithms.static_optimization import read_reserves, static_optimization_for_trial
from histact.io.external_loads import read_external_loads, write_external_loads
from histact.io.sto import read_sto, write_sto
from histact.model import load_model
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
from test_static_optimization import (  # noqa: E402  (needs opensim)
    MAX_LIMIT,
    RMSE_LIMIT,
    check_moment_balance,
    compare,
    opensim_activations,
    opensim_forces,
    run_opensim_so,
    write_reserves,
)

#: The frames solved (s): the first 10 of the 15 (the filter and splines use all 15).
SOLVED = (0.0, 0.151)
WRISTS = ("wrist_flex_r", "wrist_dev_r", "wrist_flex_l", "wrist_dev_l")
FOOT_COORDINATES = ("subtalar_angle_r", "mtp_angle_r", "subtalar_angle_l", "mtp_angle_l")


def defaults_written_out(source: Path, target: Path, unlock=()) -> Path:
    """``source`` with its ``<defaults>`` properties copied into every object of the same type
    that lacks them, the block removed, and the coordinates ``unlock`` unlocked."""
    tree = ET.parse(source)
    model = tree.getroot().find("Model")
    defaults = model.find("defaults")
    if defaults is not None:
        model.remove(defaults)
        for default in defaults:
            for element in model.iter(default.tag):
                present = {child.tag for child in element}
                element.extend(copy.deepcopy(p) for p in default if p.tag not in present)
    for coordinate in model.iter("Coordinate"):
        if coordinate.get("name") in unlock:
            coordinate.find("locked").text = "false"
    tree.write(target)
    return target


def walking_motion(model, walk, *, patella_in_degrees=False, foot_motion=False, leave_out=()):
    """Rajagopal2016 coordinates for ``walk``'s times (degrees for rotational coordinates).

    ``patella_in_degrees``: the knee_angle_*_beta columns (OpenSim Coupled coordinates, never
    converted from degrees) hold the knee angle in degrees, as a hand-made file might.
    ``foot_motion``: subtalar and mtp angles move (±5°, ±10°). ``leave_out``: coordinates
    the file does not hold."""
    t = walk.time
    wave = np.sin(2 * np.pi * t / 0.5)
    degrees = np.where(model.rotational, np.rad2deg(model.default_values), model.default_values)
    q = np.tile(degrees, (t.size, 1))

    def put(name, values):
        q[:, model.coordinate_index(name)] = values

    for label in walk.labels:
        values = walk.data[:, walk.labels.index(label)]
        put(label, -values if label.startswith("knee_angle") else values)
    put("pelvis_list", 3 * wave)
    put("hip_adduction_r", -3 + 3 * wave)
    put("hip_rotation_l", 4 * wave)
    for side, sign in (("r", 1), ("l", -1)):
        put(f"elbow_flex_{side}", 20 + 10 * sign * wave)
        put(f"pro_sup_{side}", 30.0)
        knee = q[:, model.coordinate_index(f"knee_angle_{side}")]
        put(f"knee_angle_{side}_beta", knee if patella_in_degrees else np.deg2rad(knee))
    if foot_motion:
        put("subtalar_angle_r", 5 * wave)
        put("mtp_angle_l", 10 * wave)
    keep = [k for k, name in enumerate(model.coordinate_names) if name not in leave_out]
    labels = tuple(model.coordinate_names[k] for k in keep)
    return TimeSeriesTable(t, labels, q[:, keep], "walk", in_degrees=True)


def run_both(tmp_path: Path, reference_dir: Path, model_path: Path, motion_of):
    """OpenSim's StaticOptimization and ``static_optimization_for_trial`` on the same files;
    returns (histact result, OpenSim activations in histact's order, model)."""
    trial = reference_dir / "gait10dof18musc"
    model = load_model(model_path)
    walk = read_sto(trial / "walk_ik.mot")
    motion = tmp_path / "walk.mot"
    write_sto(motion, motion_of(model, walk))
    loads = dataclasses.replace(
        read_external_loads(trial / "walk_grf.xml"), datafile=str(trial / "walk_grf.mot")
    )
    write_external_loads(tmp_path / "loads.xml", loads)
    reserves = write_reserves(tmp_path / "reserves.xml", model)
    start, end = SOLVED
    theirs = run_opensim_so(
        tmp_path / "opensim", model_path, motion, tmp_path / "loads.xml", reserves, start, end, 6.0
    )
    result, _ = static_optimization_for_trial(
        model,
        read_sto(motion),
        read_sto(trial / "walk_grf.mot"),
        loads,
        lowpass_hz=6.0,
        time_range=SOLVED,
        reserves=read_reserves(reserves, model),
    )
    assert set(result.status) == {"optimal"} and result.time.size == 10
    check_moment_balance(result)
    return result, opensim_activations(theirs, result.time, model.muscle_names), model


def capacity_difference(tmp_path, result, theirs, model) -> float:
    """Largest relative difference between histact's rigid-tendon capacities and OpenSim's
    (its force over its activation, per frame and muscle), relative to max(|C|, 1 N)."""
    forces = opensim_forces(tmp_path / "opensim", result.time, model.muscle_names)
    ours = result.table.f_lv * result.table.cos_alpha
    return float((np.abs(ours - forces / theirs) / np.maximum(np.abs(ours), 1.0)).max())


def test_rajagopal_as_published_with_a_hand_made_motion_file(reference_dir, tmp_path):
    """Locked subtalar/mtp/wrists, the wrist CoordinateActuators of the model kept (OpenSim
    gives them zero: no free coordinate is theirs) and a file OpenSim must assemble: patella
    columns in degrees, locked subtalar and mtp columns moving. OpenSim's AnalyzeTool puts
    the patella at its coupler's value and the locked coordinates at their defaults but
    keeps the file's speeds (:mod:`histact.algorithms.assembly`); histact does the same.
    Measured: activations RMSE 0.0015, max 0.014, capacities within 9e-5 (histact taking the
    columns literally, as it did before: RMSE 0.25, max 0.99, 54 of 80 muscles' RMSE above
    0.01; it also refused the wrist actuators)."""
    model_path = defaults_written_out(
        reference_dir / "models" / "Rajagopal2016.osim", tmp_path / "rajagopal.osim"
    )

    def motion(model, walk):
        return walking_motion(model, walk, patella_in_degrees=True, foot_motion=True)

    result, theirs, model = run_both(tmp_path, reference_dir, model_path, motion)
    rmse, worst = compare(result.activation, theirs)
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)
    assert capacity_difference(tmp_path, result, theirs, model) <= 1e-3

    report = result.report
    ignored = {a["name"]: a["coordinate"] for a in report["ignored_actuators"]}
    assert ignored == {
        f"wrist_{motion}_{side}": f"wrist_{motion}_{side}"
        for motion in ("flex", "dev")
        for side in "rl"
    }
    wrists = [result.reserves.index(a) for a in result.reserves if a.name in ignored]
    assert np.all(result.reserve_forces[:, wrists] == 0.0)
    moved = report["assembly"]["changed_by_assembly_max_abs"]
    assert set(moved) == {
        "knee_angle_r_beta",
        "knee_angle_l_beta",
        "subtalar_angle_r",
        "mtp_angle_l",
    }
    assert moved["subtalar_angle_r"] == pytest.approx(np.deg2rad(5), rel=0.05)
    assert set(report["assembly"]["locked_coordinates_at_default"]) >= set(FOOT_COORDINATES)
    assert not set(report["coordinates"]) & set(FOOT_COORDINATES)


def test_rajagopal_with_subtalar_and_mtp_unlocked(reference_dir, tmp_path):
    """The four foot coordinates free (and moving): SO balances them too, with the muscles
    that cross them and their reserves. The file leaves out the locked wrist coordinates
    (OpenSim holds them at their defaults; histact accepts that too). Measured: RMSE 0.0012,
    max 0.010, capacities within 2e-6."""
    model_path = defaults_written_out(
        reference_dir / "models" / "Rajagopal2016.osim",
        tmp_path / "rajagopal_unlocked.osim",
        unlock=FOOT_COORDINATES,
    )

    def motion(model, walk):
        return walking_motion(model, walk, foot_motion=True, leave_out=WRISTS)

    result, theirs, model = run_both(tmp_path, reference_dir, model_path, motion)
    assert set(FOOT_COORDINATES) <= set(result.coordinates)
    rmse, worst = compare(result.activation, theirs)
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)
    assert capacity_difference(tmp_path, result, theirs, model) <= 1e-4
    assert not result.report["assembly"]["changed_by_assembly_max_abs"]


def test_defaults_block_is_written_out_as_opensim_reads_it(reference_dir, tmp_path):
    """The copy the tests use has the properties OpenSim gives the published model: each
    muscle's min_control (from the Millard2012EquilibriumMuscle default: 0.01) and the
    CoordinateActuators' optimal forces."""
    source = reference_dir / "models" / "Rajagopal2016.osim"
    copy_path = defaults_written_out(source, tmp_path / "copy.osim")
    assert "<defaults>" not in copy_path.read_text()
    assert re.search(r"<defaults>", source.read_text())
    ours = load_model(copy_path)
    opensim_model = osim.Model(str(source))
    opensim_model.initSystem()
    muscles = opensim_model.getMuscles()
    for muscle in ours.muscles:
        theirs = muscles.get(muscle.name)
        assert muscle.min_control == theirs.getMinControl()
        assert muscle.max_control == theirs.getMaxControl()
    forces = opensim_model.getForceSet()
    for actuator in ours.actuators:
        theirs = osim.CoordinateActuator.safeDownCast(forces.get(actuator.name))
        assert actuator.optimal_force == theirs.getOptimalForce()


def test_rajagopal_takes_the_default_muscle_maps_emg_bounds(reference_dir, tmp_path):
    """A lab's EMG (channels R_MG, R_Sol, R_TA, R_RF) on Rajagopal2016 through the default
    muscle map, whose [paper] entries list Rajagopal's names (gasmed_r, tibant_r, recfem_r)
    after Delp's: the SO stage bounds those four muscles by their EMG ± 0.10 (before, it
    refused the map: med_gas_r is not a muscle of the model). histact only: no OpenSim run."""
    from histact.stages import so
    from histact.stages.id import IDSettings

    trial = reference_dir / "gait10dof18musc"
    model_path = defaults_written_out(
        reference_dir / "models" / "Rajagopal2016.osim", tmp_path / "rajagopal.osim"
    )
    model = load_model(model_path)
    motion = tmp_path / "walk.mot"
    write_sto(motion, walking_motion(model, read_sto(trial / "walk_ik.mot")))
    loads = dataclasses.replace(
        read_external_loads(trial / "walk_grf.xml"), datafile=str(trial / "walk_grf.mot")
    )
    write_external_loads(tmp_path / "loads.xml", loads)
    time = np.arange(0.0, 0.25, 0.001)
    levels = {"R_MG": 0.30, "R_Sol": 0.45, "R_TA": 0.20, "R_RF": 0.15}
    emg = TimeSeriesTable(time, tuple(levels), np.tile(list(levels.values()), (time.size, 1)))
    result = so.run(
        so.SOInputs(model=model_path, coordinates=motion, grf=trial / "walk_grf.mot",
                    loads=tmp_path / "loads.xml", emg=emg),
        so.SOSettings(reserves=str(write_reserves(tmp_path / "reserves.xml", model))),
        IDSettings(lowpass_hz=6.0, time_range=SOLVED),
    )  # fmt: skip
    solution = result.solution
    for channel, muscle in {"R_MG": "gasmed_r", "R_Sol": "soleus_r", "R_TA": "tibant_r",
                            "R_RF": "recfem_r"}.items():  # fmt: skip
        a = solution.activation[:, model.muscle_names.index(muscle)]
        assert np.all(a >= levels[channel] - 0.10 - 1e-6), muscle
        assert np.all(a <= levels[channel] + 0.10 + 1e-6), muscle
    assert result.inputs["muscle_map"]["path"].endswith("muscle_map.toml")
