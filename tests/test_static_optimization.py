"""histact.algorithms.static_optimization against OpenSim 4.6's StaticOptimization (the oracle).

OpenSim runs in the test: an AnalyzeTool with a StaticOptimization analysis (uniform cost,
exponent 2, use_muscle_physiology, convergence 1e-4) on the same .osim, the same coordinates
file, the same ExternalLoads and the same reserve ForceSet, written into tmp_path. Two trials:
the gait10dof18musc walking trial of ../shared/reference (Millard2012 muscles, 6 Hz low-pass)
and a squat of the default model (gait2354, Thelen2003 muscles) whose coordinates and ground
reactions the test makes. Reserves: CoordinateActuators of optimal force 1 on every coordinate
muscles cross, 1000 on those no muscle crosses (residuals), as OpenSim setups usually do.

Residual PointActuators and TorqueActuators: their generalized forces per unit force against
OpenSim's (an actuator alone, its actuation overridden, through InverseDynamicsSolver) on a
small chain; the walking trial with its own reserve_actuators.xml in both programs; and a
motion quadratic in time (where both programs' accelerations agree) with redundant residuals,
so that the residual forces can be compared closely.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from histact.algorithms.static_optimization import (
    PointActuator,
    TorqueActuator,
    actuator_generalized_forces,
    free_coordinates,
    read_reserves,
    static_optimization,
    static_optimization_for_trial,
)
from histact.emg_bounds import (
    DEFAULT_MUSCLE_MAP,
    EmgBounds,
    emg_activation_bounds,
    load_muscle_map,
)
from histact.errors import HistactError
from histact.history import read_histact_so
from histact.io.external_loads import (
    read_external_loads,
    write_external_loads,
)
from histact.io.sto import read_sto, write_sto
from histact.model import load_model
from histact.model.model import CoordinateActuator
from histact.model.paths import muscle_paths
from histact.resources import MODELS_DIR
from histact.subjects.model_trials import squat_files
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

RMSE_LIMIT = 0.01
MAX_LIMIT = 0.05
MOMENT_TOLERANCE = 1e-6  # relative, per frame, to the largest generalized force
DEFAULT_MODEL = MODELS_DIR / "default.osim"


# --------------------------------------------------------------------------- helpers


def write_reserves(path: Path, model, crossed_force=1.0, residual_force=1000.0, only=None):
    """A ForceSet of CoordinateActuators on the free coordinates (``only``: a subset)."""
    crossed = crossed_coordinates(model)
    items = []
    for name in only or free_coordinates(model):
        force = crossed_force if name in crossed else residual_force
        items.append(
            f'<CoordinateActuator name="{name}_reserve"><coordinate>{name}</coordinate>'
            f"<optimal_force>{force}</optimal_force><min_control>-Inf</min_control>"
            "<max_control>Inf</max_control></CoordinateActuator>"
        )
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
        f'<ForceSet name="reserves"><objects>{"".join(items)}</objects><groups/></ForceSet>'
        "</OpenSimDocument>\n"
    )
    return path


def crossed_coordinates(model) -> set[str]:
    paths = muscle_paths(model, model.default_values[None, :], moment_arms=False)
    return {
        c for c, hit in zip(model.coordinate_names, paths.crossed.any(axis=0), strict=True) if hit
    }


def run_opensim_so(out: Path, model, coordinates, loads_xml, reserves_xml, t0, t1, lowpass=-1.0):
    """OpenSim 4.6 AnalyzeTool + StaticOptimization (``loads_xml`` None: no external loads);
    the activation table (the force table is ``out/so_StaticOptimization_force.sto``)."""
    out.mkdir(parents=True, exist_ok=True)
    tool = osim.AnalyzeTool()
    tool.setName("so")
    tool.setModelFilename(str(model))
    tool.setCoordinatesFileName(str(coordinates))
    tool.setLowpassCutoffFrequency(lowpass)
    if loads_xml is not None:
        tool.setExternalLoadsFileName(str(loads_xml))
    files = osim.ArrayStr()
    files.append(str(reserves_xml))
    tool.setForceSetFiles(files)
    tool.setReplaceForceSet(False)
    tool.setInitialTime(t0)
    tool.setFinalTime(t1)
    tool.setResultsDir(str(out))
    analysis = osim.StaticOptimization()
    analysis.setStartTime(t0)
    analysis.setEndTime(t1)
    analysis.setUseModelForceSet(True)
    analysis.setActivationExponent(2.0)
    analysis.setUseMusclePhysiology(True)
    analysis.setConvergenceCriterion(1e-4)
    analysis.setMaxIterations(100)
    tool.getAnalysisSet().cloneAndAppend(analysis)
    setup = out / "so_setup.xml"
    tool.printToXML(str(setup))
    osim.AnalyzeTool(str(setup)).run()
    return read_sto(out / "so_StaticOptimization_activation.sto")


def opensim_activations(table, times, muscles) -> np.ndarray:
    """OpenSim's rows nearest ``times`` (its times are the filter's resampled ones, ~1e-7 s
    off), muscle columns in ``muscles`` order."""
    rows = [int(np.argmin(np.abs(table.time - t))) for t in times]
    assert np.max(np.abs(table.time[rows] - times)) < 1e-4
    return table.data[rows][:, [table.labels.index(m) for m in muscles]]


def squat_trial(model, directory: Path, frames=41, duration=2.0):
    """One squat of ``duration`` s in ``frames`` frames (``histact.subjects.model_trials``)."""
    return squat_files(model, directory, np.linspace(0.0, duration, frames), period=duration)


def check_moment_balance(result, tolerance=MOMENT_TOLERANCE):
    """Muscle + reserve generalized forces equal the ID target on every free coordinate."""
    produced = result.muscle_moments + result.reserve_moments + result.fallback_forces
    scale = np.maximum(np.abs(result.target).max(axis=1), 1.0)
    relative = np.abs(produced - result.target).max(axis=1) / scale
    assert relative.max() <= tolerance, relative.max()


def compare(ours, theirs):
    difference = ours - theirs
    rmse = float(np.sqrt(np.mean(difference**2)))
    worst = float(np.abs(difference).max())
    return rmse, worst


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def squat(tmp_path_factory):
    directory = tmp_path_factory.mktemp("squat")
    model = load_model(DEFAULT_MODEL)
    ik, grf, loads = squat_trial(model, directory)
    reserves = write_reserves(directory / "reserves.xml", model)
    return {
        "dir": directory,
        "model": model,
        "ik": ik,
        "grf": grf,
        "loads": loads,
        "reserves": reserves,
    }


def run_squat(squat, **options):
    options.setdefault("reserves", read_reserves(squat["reserves"], squat["model"]))
    return static_optimization_for_trial(
        squat["model"],
        read_sto(squat["ik"]),
        read_sto(squat["grf"]),
        read_external_loads(squat["loads"]),
        **options,
    )


# --------------------------------------------------------------------------- against OpenSim


def test_walking_trial_matches_opensim(reference_dir, tmp_path):
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    trial = reference_dir / "gait10dof18musc"
    model = load_model(model_path)
    loads = read_external_loads(trial / "walk_grf.xml")
    loads = dataclasses.replace(loads, datafile=str(trial / "walk_grf.mot"))
    write_external_loads(tmp_path / "loads.xml", loads)
    reserves = write_reserves(tmp_path / "reserves.xml", model)
    coordinates = read_sto(trial / "walk_ik.mot")
    t0, t1 = float(coordinates.time[0]), float(coordinates.time[-1])

    theirs = run_opensim_so(
        tmp_path / "opensim",
        model_path,
        trial / "walk_ik.mot",
        tmp_path / "loads.xml",
        reserves,
        t0,
        t1,
        lowpass=6.0,
    )
    result, _ = static_optimization_for_trial(
        model,
        coordinates,
        read_sto(trial / "walk_grf.mot"),
        loads,
        lowpass_hz=6.0,
        reserves=read_reserves(reserves, model),
    )
    assert set(result.status) == {"optimal"}
    rmse, worst = compare(
        result.activation, opensim_activations(theirs, result.time, model.muscle_names)
    )
    # Measured: RMSE 0.0004, max 0.0032 (15 frames × 18 Millard2012 muscles).
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)
    check_moment_balance(result)


def test_squat_of_the_default_model_matches_opensim(squat):
    theirs = run_opensim_so(
        squat["dir"] / "opensim",
        DEFAULT_MODEL,
        squat["ik"],
        squat["loads"],
        squat["reserves"],
        0.0,
        2.0,
    )
    result, _ = run_squat(squat)
    assert set(result.status) == {"optimal"}
    model = squat["model"]
    rmse, worst = compare(
        result.activation, opensim_activations(theirs, result.time, model.muscle_names)
    )
    # Measured: RMSE 0.0012, max 0.0062 (41 frames × 54 Thelen2003 muscles).
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)
    check_moment_balance(result)


def test_muscles_alone_meet_the_joint_moments_where_no_reserve_is_needed(squat):
    """Reserves only where no muscle crosses (pelvis, mtp): the muscles must then produce
    every joint's ID moment themselves, and do to 1e-6 relative on every frame."""
    model = squat["model"]
    crossed = crossed_coordinates(model)
    residual_only = [c for c in free_coordinates(model) if c not in crossed]
    path = write_reserves(squat["dir"] / "residuals.xml", model, only=residual_only)
    result, _ = run_squat(squat, reserves=read_reserves(path, model))
    assert set(result.status) == {"optimal"} and not result.report["flagged_frames"]
    rows = [k for k, c in enumerate(result.coordinates) if c in crossed]
    target = result.target[:, rows]
    relative = np.abs(result.muscle_moments[:, rows] - target).max(axis=1) / np.abs(target).max(
        axis=1
    )
    assert relative.max() <= MOMENT_TOLERANCE, relative.max()
    assert np.all(result.activation <= 1.0 + 1e-12) and np.all(result.activation >= 0.01 - 1e-12)


# --------------------------------------------------------------------------- EMG, cost, output


def test_emg_bounds_hold_every_mapped_activation_inside_its_band(squat, tmp_path):
    time = read_sto(squat["ik"]).time
    emg_time = np.linspace(time[0] - 0.1, time[-1] + 0.1, 300)
    channels = ("R_TA", "L_TA", "R_Soleus", "L_Soleus", "RF_R", "RF_L", "R_MG", "L_MG")
    rng = np.random.default_rng(3)
    values = np.clip(
        0.3 + 0.2 * np.sin(2 * np.pi * emg_time[:, None] / 2.0 + rng.uniform(0, 6, 8)), 0, 1
    )
    emg = TimeSeriesTable(emg_time, channels, values, "emg")
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    model = squat["model"]

    def bounds(t):
        return emg_activation_bounds(emg, t, muscle_map, model.muscle_names, band=0.1)

    free, _ = run_squat(squat)
    result, _ = run_squat(squat, emg_bounds=bounds)
    band = bounds(result.time)
    assert set(band.muscles) == {
        "tib_ant_r",
        "tib_ant_l",
        "soleus_r",
        "soleus_l",
        "rect_fem_r",
        "rect_fem_l",
        "med_gas_r",
        "med_gas_l",
    }
    columns = [model.muscle_names.index(m) for m in band.muscles]
    bounded = result.activation[:, columns]
    assert np.all(bounded >= band.lower - 1e-9) and np.all(bounded <= band.upper + 1e-9)
    # The bands do bite: without them these activations leave the band on most frames.
    outside = (free.activation[:, columns] < band.lower - 1e-3) | (
        free.activation[:, columns] > band.upper + 1e-3
    )
    assert outside.mean() > 0.5
    check_moment_balance(result)


TWO_MUSCLES = (3000.0, 1000.0)  # F_max (N); same fiber and tendon lengths


def two_muscle_model(tmp_path, optimal_fiber_lengths=(0.1, 0.1)):
    """A slider pulled back by two Thelen muscles along its axis: moment arm −1 m/m for both,
    tendon slack 0.2 m; with the default optimal fibre lengths the fibers are at optimal
    length at q = 0.3 m (q = l_opt + l_s), so each capacity is exactly F_max."""
    model = osim.Model()
    body = osim.Body("block", 1.0, osim.Vec3(0), osim.Inertia(1))
    model.addBody(body)
    joint = osim.SliderJoint(
        "slide", model.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0), osim.Vec3(0)
    )
    model.addJoint(joint)
    for name, force, l_opt in zip(
        ("big", "small"), TWO_MUSCLES, optimal_fiber_lengths, strict=True
    ):
        muscle = osim.Thelen2003Muscle(name, force, l_opt, 0.2, 0.0)
        muscle.addNewPathPoint("origin", model.getGround(), osim.Vec3(0))
        muscle.addNewPathPoint("insertion", body, osim.Vec3(0))
        model.addForce(muscle)
    model.finalizeConnections()
    model.printToXML(str(tmp_path / "two.osim"))
    return load_model(tmp_path / "two.osim")


def test_volume_cost_gives_larger_muscles_relatively_less_activation(tmp_path):
    """Closed form (p = 2, one coordinate, moment arm r = −1, capacities C_i = F_i):
    a_i = τ·(r·C_i/w_i) / Σ_j (r·C_j)²/w_j. Uniform (w = 1): a = (0.15, 0.05) for τ = −500 N,
    the 3000 N muscle 3.0 times as active as the 1000 N one. Volume (w ∝ F_max·l_opt, equal
    l_opt): a = (0.125, 0.125), ratio 1.0: the larger muscle's activation falls by 1/6 and the
    smaller's rises 2.5-fold."""
    model = two_muscle_model(tmp_path)
    q = np.full((3, 1), 0.3)
    tau = np.full((3, 1), -500.0)
    expected = {"uniform": (0.15, 0.05), "volume": (0.125, 0.125)}
    found = {}
    for cost in ("uniform", "volume"):
        result = static_optimization(
            model, np.arange(3.0), q, np.zeros_like(q), tau, reserves=(), cost=cost
        )
        found[cost] = result.activation
        np.testing.assert_allclose(result.activation, np.tile(expected[cost], (3, 1)), rtol=1e-5)
    ratio_uniform = found["uniform"][0, 0] / found["uniform"][0, 1]
    ratio_volume = found["volume"][0, 0] / found["volume"][0, 1]
    assert ratio_uniform == pytest.approx(3.0, rel=1e-5)
    assert ratio_volume == pytest.approx(1.0, rel=1e-5)


def test_stress_cost_minimises_the_active_stresses(tmp_path):
    """cost = "stress" (w_i = (C_i/F_i)², so w_i·a_i² = (a_i·C_i/F_i)²): with the small
    muscle's fibre at 1.25 l_opt its capacity is below F_max, and the closed form of the
    uniform case with these weights, a_i = τ·(r·C_i/w_i) / Σ_j (r·C_j)²/w_j, holds to 1e-9.
    Its stresses s_i = a_i·C_i/F_i come out in the ratio of the maximal forces (minimising
    Σ s² subject to Σ r·F_i·s_i = τ gives s_i ∝ F_i, whatever the capacities), where the
    uniform cost's do not (a_i ∝ C_i, so s_i ∝ C_i²/F_i)."""
    model = two_muscle_model(tmp_path, optimal_fiber_lengths=(0.1, 0.08))
    q = np.full((3, 1), 0.3)
    tau = np.full((3, 1), -500.0)
    found = {}
    for cost in ("uniform", "stress"):
        found[cost] = static_optimization(
            model, np.arange(3.0), q, np.zeros_like(q), tau, reserves=(), cost=cost
        )
    table = found["stress"].table
    capacity = table.f_lv * table.cos_alpha  # C_i (N): force = a·f_lv·cos α, passive excluded
    f_max = np.array(TWO_MUSCLES)
    assert capacity[0, 1] / f_max[1] < 0.95  # the small muscle is off its optimal length
    weights = (capacity / f_max) ** 2
    r = -1.0
    expected = (
        tau * (r * capacity / weights) / np.sum((r * capacity) ** 2 / weights, axis=1)[:, None]
    )
    np.testing.assert_allclose(table.activation, expected, rtol=1e-9)
    stress = {cost: found[cost].activation * capacity / f_max for cost in found}
    ratio = TWO_MUSCLES[0] / TWO_MUSCLES[1]
    np.testing.assert_allclose(stress["stress"][:, 0] / stress["stress"][:, 1], ratio, rtol=1e-9)
    assert abs(stress["uniform"][0, 0] / stress["uniform"][0, 1] / ratio - 1.0) > 0.1
    assert found["stress"].report["parameters"]["cost"] == "stress"
    check_moment_balance(found["stress"])


def test_the_so_stage_offers_every_cost_the_solver_has():
    from histact.algorithms import static_optimization as solver
    from histact.stages import so as stage

    assert stage.COSTS == solver.COSTS
    assert stage.SOSettings(cost="stress").cost == "stress"


def test_stress_cost_on_the_squat_is_the_least_stress_of_the_three_costs(squat):
    """On the default model's squat (54 muscles, reserves): the moments are met and the sum of
    squared active stresses of the stress solution is below that of the uniform and the
    volume solutions on every frame (each meets the same constraints, so each is feasible
    for the stress problem)."""
    found = {cost: run_squat(squat, cost=cost)[0] for cost in ("uniform", "volume", "stress")}
    assert set(found["stress"].status) == {"optimal"}
    check_moment_balance(found["stress"])
    f_max = np.array([m.max_isometric_force for m in squat["model"].muscles])
    table = found["stress"].table
    capacity = table.f_lv * table.cos_alpha

    def cost_of(result):
        stress = np.sum((result.activation * capacity / f_max) ** 2, axis=1)
        optimal = np.array([r.optimal_force for r in result.reserves])
        return stress + np.sum((result.reserve_forces / optimal) ** 2, axis=1)

    least = cost_of(found["stress"])
    for other in ("uniform", "volume"):
        assert np.all(least <= cost_of(found[other]) * (1 + 1e-9)), other
        assert np.mean(least < cost_of(found[other]) * (1 - 1e-6)) > 0.9, other


def test_exponent_three_meets_the_moments_and_spreads_activation(tmp_path):
    """p = 3 (Newton on the same dual): the constraint holds and the closed form
    a_i ∝ (C_i/w_i)^(1/2) gives a ratio sqrt(3) between the two muscles."""
    model = two_muscle_model(tmp_path)
    q = np.full((2, 1), 0.3)
    result = static_optimization(
        model,
        np.arange(2.0),
        q,
        np.zeros_like(q),
        np.full((2, 1), -500.0),
        reserves=(),
        exponent=3.0,
    )
    a = result.activation[0]
    assert a[0] / a[1] == pytest.approx(np.sqrt(3.0), rel=1e-5)
    check_moment_balance(result)


def so_command(argv):
    from histact.cli import static_optimization as command

    parser = argparse.ArgumentParser()
    command.register(parser.add_subparsers())
    args = parser.parse_args(["so", *map(str, argv)])
    return args.handler(args)


def test_command_writes_what_the_history_plugins_read(squat, tmp_path):
    out = tmp_path / "so"
    argv = [
        "--model",
        DEFAULT_MODEL,
        "--coordinates",
        squat["ik"],
        "--grf",
        squat["grf"],
        "--loads",
        squat["loads"],
        "--out",
        out,
    ]
    assert so_command(argv) == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "activation.sto",
        "force.sto",
        "muscle_states.sto",
        "muscle_table.npz",  # the three tables' numbers in binary, for the history stage
        "reserves.sto",
        "so_report.json",
        "so_reserves.xml",  # the automatic reserves, for so_setup.xml
        "so_setup.xml",  # the OpenSim setup that reproduces the run
    ]
    table = read_histact_so(out).table
    # force = (A·f_lv + passive_force)·cos α, passive excluded as in OpenSim (so 0 here).
    np.testing.assert_allclose(
        table.force,
        (table.activation * table.f_lv + table.passive_force) * table.cos_alpha,
        rtol=1e-12,
        atol=1e-9,
    )
    assert np.all(table.passive_force == 0)
    report = json.loads((out / "so_report.json").read_text())["results"]
    assert (
        report["frames"] == table.n_frames and len(report["per_frame"]["status"]) == table.n_frames
    )
    assert max(report["per_frame"]["residual_relative"]) <= MOMENT_TOLERANCE
    reserves = read_sto(out / "reserves.sto")
    assert "lumbar_extension_reserve" in reserves.labels
    from histact.cli import COMMANDS

    assert "so" in {name for name, _, _ in COMMANDS}
    _check_sidecar(out)


def _check_sidecar(out):
    """The binary sidecar gives the numbers parsing the text gives, bit for bit, and is not
    used once a text file changed."""
    import shutil

    from histact.muscle_table import SIDECAR_FILE, read_muscle_table

    fields = ("time", "activation", "force", "fiber_length", "fiber_velocity", "mt_length",
              "mt_velocity", "f_lv", "cos_alpha", "passive_force")  # fmt: skip
    fast = read_muscle_table(out)
    text_only = out.parent / "text_only"
    shutil.copytree(out, text_only)
    (text_only / SIDECAR_FILE).unlink()
    slow = read_muscle_table(text_only)
    assert fast.muscles == slow.muscles
    for name in fields:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
    # one number of force.sto edited: the sidecar no longer mirrors it, the text is read
    force = out / "force.sto"
    lines = force.read_text(encoding="utf-8").splitlines(keepends=True)
    row = next(i for i, line in enumerate(lines) if line.strip() == "endheader") + 2
    cells = lines[row].split("\t")
    cells[1] = "123.5"
    lines[row] = "\t".join(cells)
    force.write_text("".join(lines), encoding="utf-8")
    edited = read_muscle_table(out)
    assert edited.force[0, 0] == 123.5
    np.testing.assert_array_equal(edited.force[1:], slow.force[1:])
    (out / SIDECAR_FILE).write_bytes(b"not an npz")  # unreadable: the text
    assert read_muscle_table(out).force[0, 0] == 123.5


def test_opensim_names_feed_history_opensim_so(squat, tmp_path):
    """``so --opensim-names`` writes OpenSim's StaticOptimization and MuscleAnalysis file
    names, and ``history --opensim-so`` on them gives what ``history --so`` gives on histact's
    own files."""
    from histact.cli import main

    out = tmp_path / "so"
    argv = ["so", "--model", DEFAULT_MODEL, "--coordinates", squat["ik"], "--grf", squat["grf"],
            "--loads", squat["loads"], "--opensim-names", "--out", out]  # fmt: skip
    assert main([str(a) for a in argv]) == 0
    name = squat["model"].name
    expected = {f"{name}_StaticOptimization_{k}.sto" for k in ("activation", "force")} | {
        f"{name}_MuscleAnalysis_{k}.sto"
        for k in ("FiberLength", "FiberVelocity", "PennationAngle", "Length")
    }
    assert expected <= {p.name for p in out.iterdir()}
    record = json.loads((out / "so_report.json").read_text())
    assert expected <= set(record["outputs"])
    angle = read_sto(out / f"{name}_MuscleAnalysis_PennationAngle.sto")
    assert angle.in_degrees
    ours = read_histact_so(out).table
    columns = [angle.labels.index(m) for m in ours.muscles]
    np.testing.assert_allclose(
        np.cos(np.deg2rad(angle.data[:, columns])), ours.cos_alpha, rtol=1e-6, atol=1e-9
    )
    assert main(["history", "--opensim-so", str(out / name), "--muscle-analysis", str(out),
                 "--out", str(tmp_path / "from_opensim")]) == 0  # fmt: skip
    assert main(["history", "--so", str(out), "--out", str(tmp_path / "from_histact")]) == 0
    a = read_sto(tmp_path / "from_opensim" / "activation_mod.sto")
    b = read_sto(tmp_path / "from_histact" / "activation_mod.sto")
    assert set(b.labels) <= set(a.labels)
    np.testing.assert_allclose(a.time, b.time)
    cols = [a.labels.index(m) for m in b.labels]
    moved = np.max(np.abs(b.data - read_histact_so(out).table.activation))
    assert moved > 1e-4  # the history correction did something
    np.testing.assert_allclose(a.data[:, cols], b.data, atol=1e-5)


# --------------------------------------------------------------------------- bad input


def test_muscle_in_the_emg_map_absent_from_the_model(squat, tmp_path):
    text = DEFAULT_MUSCLE_MAP.read_text().replace('Sol_r = "soleus_r"', 'Sol_r = "vas_lat_r"')
    (tmp_path / "map.toml").write_text(text)
    emg = TimeSeriesTable(np.linspace(-1, 3, 50), ("R_TA",), np.full((50, 1), 0.2), "emg")
    write_sto(tmp_path / "emg.sto", emg)
    out = tmp_path / "so"
    argv = [
        "--model",
        DEFAULT_MODEL,
        "--coordinates",
        squat["ik"],
        "--grf",
        squat["grf"],
        "--loads",
        squat["loads"],
        "--emg",
        tmp_path / "emg.sto",
        "--muscle-map",
        tmp_path / "map.toml",
        "--out",
        out,
    ]
    with pytest.raises(HistactError, match=r"vas_lat_r .*not muscles of the model"):
        so_command(argv)
    assert not out.exists()


def test_emg_must_cover_the_trial(squat, tmp_path):
    emg = TimeSeriesTable(np.linspace(0.5, 1.0, 50), ("R_TA",), np.full((50, 1), 0.2), "emg")
    write_sto(tmp_path / "emg.sto", emg)
    out = tmp_path / "so"
    argv = [
        "--model",
        DEFAULT_MODEL,
        "--coordinates",
        squat["ik"],
        "--grf",
        squat["grf"],
        "--loads",
        squat["loads"],
        "--emg",
        tmp_path / "emg.sto",
        "--out",
        out,
    ]
    with pytest.raises(HistactError, match=r"EMG covers 0.5–1 s but the trial runs 0–2 s"):
        so_command(argv)
    assert not out.exists()


def test_coordinates_for_another_model(reference_dir, tmp_path):
    out = tmp_path / "so"
    walk = reference_dir / "gait10dof18musc"
    argv = [
        "--model",
        DEFAULT_MODEL,
        "--coordinates",
        walk / "walk_ik.mot",
        "--grf",
        walk / "walk_grf.mot",
        "--loads",
        "auto",
        "--out",
        out,
    ]
    with pytest.raises(HistactError, match="another model") as error:
        so_command(argv)
    assert error.value.source == str(walk / "walk_ik.mot")
    assert not out.exists()


def test_the_trials_reserve_file_is_read_as_opensim_defines_it(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    reserves = read_reserves(reference_dir / "gait10dof18musc" / "reserve_actuators.xml", model)
    assert [type(r).__name__ for r in reserves[:4]] == [
        "PointActuator",
        "PointActuator",
        "TorqueActuator",
        "CoordinateActuator",
    ]
    assert reserves[1] == PointActuator(
        "FY", "pelvis", (-0.034, 0.0, 0.0), False, (0.0, 1.0, 0.0), True, optimal_force=2.0
    )
    assert reserves[2] == TorqueActuator("MZ", "pelvis", "ground", (0.0, 0.0, 1.0), True)


def test_defaults_paths_and_disabled_actuators_in_a_reserve_file(reference_dir, tmp_path):
    """OpenSim's defaults for what a file leaves out (PointActuator: point 0, direction x,
    both in the body; TorqueActuator: axis z in ground), ``/bodyset/`` paths, and ground as
    bodyB when it is missing (OpenSim 4.6 refuses such a TorqueActuator at initSystem;
    TorqueActuator::computeForce's comment says ground). Disabled actuators are left out."""
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    path = _force_set(
        tmp_path / "reserves.xml",
        '<PointActuator name="F"><body>/bodyset/pelvis</body></PointActuator>'
        '<TorqueActuator name="M"><bodyA>torso</bodyA></TorqueActuator>'
        '<TorqueActuator name="off"><appliesForce>false</appliesForce><bodyA>torso</bodyA>'
        "</TorqueActuator>",
    )
    assert read_reserves(path, model) == (
        PointActuator("F", "pelvis", (0.0, 0.0, 0.0), False, (1.0, 0.0, 0.0), False),
        TorqueActuator("M", "torso", "ground", (0.0, 0.0, 1.0), True),
    )


def _force_set(path: Path, body: str) -> Path:
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000"><ForceSet>'
        f"<objects>{body}</objects></ForceSet></OpenSimDocument>\n"
    )
    return path


@pytest.mark.parametrize(
    ("actuator", "message"),
    [
        (
            '<PointToPointActuator name="p2p"><bodyA>pelvis</bodyA></PointToPointActuator>',
            "PointToPointActuator 'p2p' is not supported: reserves must be CoordinateActuator, "
            "PointActuator or TorqueActuator",
        ),
        ('<PointActuator name="F"><body>thigh</body></PointActuator>', "'thigh' is not a body"),
        ('<PointActuator name="F"><body>ground</body></PointActuator>', "needs a body, not gro"),
        ('<PointActuator name="F"><point>0 0 0</point></PointActuator>', "names no <body>"),
        (
            '<PointActuator name="F"><body>pelvis</body><direction>0 0 0</direction>'
            "</PointActuator>",
            "PointActuator 'F': <direction> is the zero vector",
        ),
        (
            '<PointActuator name="F"><body>pelvis</body><point>1 2</point></PointActuator>',
            "<point> '1 2' is not three numbers",
        ),
        (
            '<TorqueActuator name="M"><bodyA>pelvis</bodyA><torque_is_global>yes'
            "</torque_is_global></TorqueActuator>",
            "<torque_is_global> 'yes' is not true or false",
        ),
        (
            '<TorqueActuator name="M"><bodyA>pelvis</bodyA><optimal_force>0</optimal_force>'
            "</TorqueActuator>",
            "TorqueActuator 'M': needs optimal_force > 0",
        ),
    ],
)
def test_malformed_reserve_files_are_refused_naming_the_file(
    reference_dir, tmp_path, actuator, message
):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    path = _force_set(tmp_path / "reserves.xml", actuator)
    with pytest.raises(HistactError, match=re.escape(message)) as error:
        read_reserves(path, model)
    assert error.value.source == str(path)


def chain_with_residual_actuators(directory: Path):
    """A five-body chain (planar, pin, slider, universal and gimbal joints with offset and
    rotated joint frames; no gravity) and OpenSim PointActuators and TorqueActuators on it in
    every combination of local/global point, direction and axis, non-unit directions, and
    torques between two moving bodies. Returns the OpenSim model (actuators added) and the
    paths of the .osim (written before the actuators) and of the ForceSet OpenSim prints."""
    vec = osim.Vec3
    model = osim.Model()
    model.setName("chain")
    model.setGravity(vec(0))
    parent = model.getGround()
    joints = [
        ("b1", osim.PlanarJoint, (0.1, 0.9, -0.2), (0.3, -0.2, 0.5)),
        ("b2", osim.PinJoint, (0, -0.3, 0.1), (0, 0.4, 0)),
        ("b3", osim.SliderJoint, (0, -0.4, 0), (0.1, 0.1, 0.1)),
        ("b4", osim.UniversalJoint, (0.05, -0.3, 0), (0, 0, 0.7)),
        ("b5", osim.GimbalJoint, (0.1, 0.2, 0), (0.2, 0, 0)),
    ]
    for number, (name, kind, at, orientation) in enumerate(joints, start=1):
        inertia = osim.Inertia(0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
        body = osim.Body(name, 1.0 + number, vec(0.01 * number, -0.1, 0.02), inertia)
        model.addBody(body)
        model.addJoint(
            kind(
                f"j_{name}",
                parent,
                vec(*at),
                vec(*orientation),
                body,
                vec(0, 0.05, 0.01),
                vec(0.1, 0, 0),
            )
        )
        parent = body
    model.finalizeConnections()
    model_path = directory / "chain.osim"
    model.printToXML(str(model_path))  # histact's loader takes no Point/TorqueActuators
    points = [  # body, point, point_is_global, direction, force_is_global
        ("b3", (0.1, -0.2, 0.05), False, (0.3, -1.0, 0.5), False),
        ("b5", (0.4, 0.3, -0.2), True, (0.0, 1.0, 1.0), True),
        ("b2", (0.0, 0.1, 0.3), False, (1.0, 0.0, 0.2), True),
        ("b5", (-0.2, 0.5, 0.1), True, (0.5, 0.5, -1.0), False),
    ]
    for k, (body, point, point_is_global, direction, force_is_global) in enumerate(points):
        actuator = osim.PointActuator()
        actuator.setName(f"point_{k}")
        actuator.set_body(body)
        actuator.set_point(vec(*point))
        actuator.set_point_is_global(point_is_global)
        actuator.set_direction(vec(*direction))
        actuator.set_force_is_global(force_is_global)
        actuator.set_optimal_force(2.0)
        model.addForce(actuator)
    torques = [  # bodyA, bodyB, axis, torque_is_global
        ("b5", "ground", (1.0, 2.0, 3.0), True),
        ("b4", "b1", (0.5, 0.0, -1.0), False),
        ("b1", "b5", (0.0, -0.3, 1.0), True),
    ]
    for k, (body_a, body_b, axis, torque_is_global) in enumerate(torques):
        actuator = osim.TorqueActuator()
        actuator.setName(f"torque_{k}")
        actuator.set_bodyA(body_a)
        actuator.set_bodyB(body_b)
        actuator.set_axis(vec(*axis))
        actuator.set_torque_is_global(torque_is_global)
        actuator.set_optimal_force(3.0)
        model.addForce(actuator)
    model.finalizeConnections()
    force_set_path = directory / "actuators.xml"
    model.getForceSet().printToXML(str(force_set_path))
    return model, model_path, force_set_path


def opensim_unit_columns(opensim_model, names, q) -> np.ndarray:
    """Each actuator's generalized forces per unit force or torque, by OpenSim: the actuator
    alone with its actuation overridden to 1 (ScalarActuator.overrideActuation), the model at
    rest (gravity must be off), InverseDynamicsSolver.solve(state, udot = 0), which returns
    τ = M·0 + 0 − Jᵀ·F: the generalized forces the actuator's body forces produce, negated.
    frames × coordinates (``names`` order) × actuators of the force set."""
    state = opensim_model.initSystem()
    coordinates = [opensim_model.getCoordinateSet().get(name) for name in names]
    nu = state.getNU()
    state.setU(osim.Vector(nu, 0.0))
    for i, coordinate in enumerate(coordinates):  # which mobility is which coordinate
        coordinate.setSpeedValue(state, i + 1.0)
    u = np.array([state.getU().get(j) for j in range(nu)])
    index = [int(np.flatnonzero(u == i + 1.0)[0]) for i in range(len(names))]
    state.setU(osim.Vector(nu, 0.0))
    force_set = opensim_model.getForceSet()
    actuators = [
        osim.ScalarActuator.safeDownCast(force_set.get(j)) for j in range(force_set.getSize())
    ]
    for actuator in actuators:
        actuator.overrideActuation(state, True)
        actuator.setOverrideActuation(state, 0.0)
    solver = osim.InverseDynamicsSolver(opensim_model)
    columns = np.zeros((*q.shape, len(actuators)))
    for f in range(q.shape[0]):
        values = np.zeros(nu)
        values[index] = q[f]
        state.setQ(osim.Vector(values.tolist()))
        for j, actuator in enumerate(actuators):
            actuator.setOverrideActuation(state, 1.0)
            tau = solver.solve(state, osim.Vector(nu, 0.0))
            columns[f, :, j] = -np.array([tau.get(k) for k in range(nu)])[index]
            actuator.setOverrideActuation(state, 0.0)
    return columns


def test_point_and_torque_actuator_generalized_forces_equal_opensims(tmp_path):
    """Each actuator's column on the chain (six random poses) against OpenSim's
    (:func:`opensim_unit_columns`), the actuators read from the ForceSet file OpenSim printed.
    Measured: 1.3e-15 (the largest entry 1.7)."""
    opensim_model, model_path, force_set_path = chain_with_residual_actuators(tmp_path)
    model = load_model(model_path)
    reserves = read_reserves(force_set_path, model)
    assert len(reserves) == 7 and reserves[5] == TorqueActuator(
        "torque_1", "b4", "b1", (0.5, 0.0, -1.0), False, optimal_force=3.0
    )
    q = np.random.default_rng(7).uniform(-1.0, 1.0, (6, len(model.coordinates)))
    theirs = opensim_unit_columns(opensim_model, model.coordinate_names, q)
    ours = actuator_generalized_forces(model, q, reserves)
    assert np.abs(theirs).max() > 1.0
    assert np.abs(ours - theirs).max() <= 1e-12, np.abs(ours - theirs).max()


def test_residuals_on_the_default_models_3d_pelvis_equal_opensims(tmp_path):
    """The usual 3D residual set on the default model (gait2354: a 6-DoF CustomJoint pelvis,
    knee translation splines): forces along ground x, y, z at a pelvis station and torques
    about ground x, y, z, plus a torso-on-pelvis torque about a torso axis and a thigh force
    along a thigh direction. Four poses around the default one. Measured: 3.3e-16."""
    opensim_model = osim.Model(str(DEFAULT_MODEL))
    opensim_model.updForceSet().clearAndDestroy()
    opensim_model.setGravity(osim.Vec3(0))
    vec = osim.Vec3
    for k, axis in enumerate("XYZ"):
        direction = vec(*np.eye(3)[k])
        force = osim.PointActuator()
        force.setName(f"F{axis}")
        force.set_body("pelvis")
        force.set_point(vec(-0.07, 0.0, 0.0))
        force.set_direction(direction)
        force.set_force_is_global(True)
        opensim_model.addForce(force)
        torque = osim.TorqueActuator()
        torque.setName(f"M{axis}")
        torque.set_bodyA("pelvis")
        torque.set_bodyB("ground")
        torque.set_axis(direction)
        opensim_model.addForce(torque)
    lumbar = osim.TorqueActuator()
    lumbar.setName("lumbar")
    lumbar.set_bodyA("torso")
    lumbar.set_bodyB("pelvis")
    lumbar.set_axis(vec(0.3, 0.2, 1.0))
    lumbar.set_torque_is_global(False)
    opensim_model.addForce(lumbar)
    thigh = osim.PointActuator()
    thigh.setName("thigh")
    thigh.set_body("femur_l")
    thigh.set_point(vec(0.02, -0.2, 0.01))
    thigh.set_direction(vec(1.0, 0.5, -0.5))
    opensim_model.addForce(thigh)
    opensim_model.finalizeConnections()
    opensim_model.getForceSet().printToXML(str(tmp_path / "residuals.xml"))

    model = load_model(DEFAULT_MODEL)
    reserves = read_reserves(tmp_path / "residuals.xml", model)
    assert [r.name for r in reserves] == ["FX", "MX", "FY", "MY", "FZ", "MZ", "lumbar", "thigh"]
    rng = np.random.default_rng(11)
    q = model.default_values + rng.uniform(-0.4, 0.4, (4, len(model.coordinates)))
    theirs = opensim_unit_columns(opensim_model, model.coordinate_names, q)
    ours = actuator_generalized_forces(model, q, reserves)
    assert np.abs(theirs).max() > 0.9
    assert np.abs(ours - theirs).max() <= 1e-12, np.abs(ours - theirs).max()


def test_frames_the_bounds_cannot_meet_are_solved_with_reserves_and_flagged(tmp_path):
    """Two muscles of 3000 N + 1000 N cannot pull 5000 N: at those frames both saturate and
    an emergency reserve carries exactly the 1000 N shortfall; the frames are listed."""
    model = two_muscle_model(tmp_path)
    q = np.full((4, 1), 0.3)
    tau = np.array([[-500.0], [-5000.0], [-500.0], [-4500.0]])
    result = static_optimization(model, np.arange(4.0), q, np.zeros_like(q), tau, reserves=())
    assert result.status == ("optimal", "fallback", "optimal", "fallback")
    np.testing.assert_allclose(result.activation[[1, 3]], 1.0, atol=1e-9)
    np.testing.assert_allclose(result.fallback_forces[[1, 3], 0], [-1000.0, -500.0], rtol=1e-6)
    assert np.all(result.fallback_forces[[0, 2]] == 0)
    flagged = result.report["flagged_frames"]
    assert [f["frame"] for f in flagged] == [1, 3]
    assert all("fallback" in f["reasons"] for f in flagged)
    assert result.report["per_frame"]["upper_bound_hits"][1] == ["big", "small"]
    check_moment_balance(result)
    assert result.reserve_table().labels[-1] == f"{result.coordinates[0]}_fallback_reserve"


def test_passive_force_included_in_the_balance(tmp_path):
    """Fibers stretched to 1.3 l_opt: with ``passive="include"`` the passive forces carry
    part of τ (Σ r·(a·C + F_p·cos α) = τ), and force.sto's identity still holds."""
    model = two_muscle_model(tmp_path)
    q = np.full((2, 1), 0.2 + 0.13)
    tau = np.full((2, 1), -2500.0)
    common = {"reserves": ()}
    excluded = static_optimization(model, np.arange(2.0), q, np.zeros_like(q), tau, **common)
    included = static_optimization(
        model, np.arange(2.0), q, np.zeros_like(q), tau, passive="include", **common
    )
    table = included.table
    # Thelen's passive curve at l̃ = 1.3: (exp(5·0.3/0.6) − 1)/(exp(5) − 1) = 0.0758 F_max.
    passive = (np.exp(5 * 0.3 / 0.6) - 1) / (np.exp(5) - 1) * np.array(TWO_MUSCLES)
    np.testing.assert_allclose(table.passive_force, np.tile(passive, (2, 1)), rtol=1e-9)
    np.testing.assert_allclose(
        -(table.force.sum(axis=1)), tau[:, 0], rtol=1e-9
    )  # moment arm −1: the tendon forces add up to −τ
    np.testing.assert_allclose(
        table.force, (table.activation * table.f_lv + table.passive_force) * table.cos_alpha
    )
    assert np.all(included.activation < excluded.activation)
    assert np.all(excluded.table.passive_force == 0)


def opensim_forces(out: Path, times, names) -> np.ndarray:
    """OpenSim's StaticOptimization_force.sto columns ``names`` at ``times``."""
    return opensim_activations(read_sto(out / "so_StaticOptimization_force.sto"), times, names)


def test_walking_with_opensims_own_reserve_file(reference_dir, tmp_path):
    """OpenSim and ``histact so --reserves`` both given the trial's own
    ``reserve_actuators.xml``: PointActuators FX (optimal force 1) and FY (2) at a pelvis
    station along ground x and y, a TorqueActuator MZ about ground z between pelvis and
    ground, CoordinateActuators of optimal force 1 on the joints. Activations: measured RMSE
    0.0002, max 0.0013. The residuals are fixed by the pelvis rows of the target (3 actuators,
    3 coordinates), so they show the target accelerations directly: with StaticOptimization's
    own (the derivative of a spline through the sampled speeds,
    :func:`histact.algorithms.assembly.analyze_tool_accelerations`) they are within 5e-6 of
    each column's peak (FX, FY, MZ, lumbar); with the inverse dynamics' (the second
    derivative of the coordinates' spline) they were up to 2.3% off at the trial's ends."""
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    trial = reference_dir / "gait10dof18musc"
    reserve_file = trial / "reserve_actuators.xml"
    loads = dataclasses.replace(
        read_external_loads(trial / "walk_grf.xml"), datafile=str(trial / "walk_grf.mot")
    )
    write_external_loads(tmp_path / "loads.xml", loads)
    coordinates = read_sto(trial / "walk_ik.mot")
    theirs = run_opensim_so(
        tmp_path / "opensim",
        model_path,
        trial / "walk_ik.mot",
        tmp_path / "loads.xml",
        reserve_file,
        float(coordinates.time[0]),
        float(coordinates.time[-1]),
        lowpass=6.0,
    )
    out = tmp_path / "so"
    argv = ["--model", model_path, "--coordinates", trial / "walk_ik.mot"]
    argv += ["--grf", trial / "walk_grf.mot", "--loads", tmp_path / "loads.xml"]
    assert so_command([*argv, "--reserves", reserve_file, "--lowpass", 6, "--out", out]) == 0

    activation = read_sto(out / "activation.sto")
    rmse, worst = compare(
        activation.data, opensim_activations(theirs, activation.time, activation.labels)
    )
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)

    reserves = read_sto(out / "reserves.sto")
    names = ["FX", "FY", "MZ", "lumbar_extension_reserve"]
    joints = ("hip_flexion", "knee_angle", "ankle_angle")
    joint_reserves = [f"{joint}_{side}_reserve" for joint in joints for side in "rl"]
    assert sorted(reserves.labels) == sorted([*names, *joint_reserves])  # a column each
    ours = reserves.data[:, [reserves.labels.index(n) for n in names]]
    expected = opensim_forces(tmp_path / "opensim", reserves.time, names)
    peak = np.abs(expected).max(axis=0)
    assert np.all(peak > [50.0, 100.0, 10.0, 10.0])  # body weight on FY: not a trivial check
    error = np.abs(ours - expected) / peak
    assert error.max() <= 1e-4, error.max(axis=0)

    report = json.loads((out / "so_report.json").read_text())["results"]
    assert max(report["per_frame"]["residual_relative"]) <= MOMENT_TOLERANCE
    assert set(report["per_frame"]["status"]) == {"optimal"}
    described = {r["name"]: r for r in report["reserves"]}
    assert described["FY"]["type"] == "PointActuator" and described["FY"]["optimal_force"] == 2
    keys = ("type", "bodyA", "bodyB", "axis", "torque_is_global", "min_control")
    assert [described["MZ"][key] for key in keys] == [
        "TorqueActuator",
        "pelvis",
        "ground",
        [0.0, 0.0, 1.0],
        True,
        None,  # -Inf: JSON null
    ]
    assert report["coordinates_without_muscles"] == [
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
        "lumbar_extension",
    ]


REDUNDANT_RESIDUALS = """
<PointActuator name="F_pelvis_local"><body>pelvis</body><point>0.05 0.1 0</point>
  <point_is_global>true</point_is_global><direction>2 1 0</direction>
  <force_is_global>false</force_is_global><optimal_force>3</optimal_force></PointActuator>
<TorqueActuator name="M_lumbar"><bodyA>torso</bodyA><bodyB>pelvis</bodyB>
  <axis>0.2 0.1 1</axis><torque_is_global>false</torque_is_global>
  <optimal_force>2</optimal_force></TorqueActuator>
<PointActuator name="F_thigh"><body>femur_r</body><point>0 -0.2 0</point>
  <direction>1 1 0</direction><optimal_force>10</optimal_force>
  <min_control>-1</min_control><max_control>1</max_control></PointActuator>
"""


def test_redundant_residuals_match_opensim_when_the_accelerations_agree(reference_dir, tmp_path):
    """A motion quadratic in time through three walking poses, no external loads: OpenSim's
    quintic GCV splines (no filter) and histact's then give the same accelerations, so the
    residual actuators can be compared closely. The trial's reserve file plus three more
    actuators that make the residuals redundant, so that their split is decided by the cost
    Σ control² with force = control·optimal_force: a pelvis force at a ground point along a
    pelvis direction (optimal force 3), a torso-on-pelvis torque about a local, non-unit
    axis (2; it shares lumbar_extension with its CoordinateActuator), and a bounded thigh
    force (10, |control| <= 1: it reaches its bound) that acts on the pelvis and hip
    coordinates both, joining them in one problem. Measured: every Point/TorqueActuator and
    the lumbar reserve within 2.6e-7 of its peak (4e-6 N or N·m), activations RMSE 0.0003,
    max 0.0019; the joint reserves (peaks ~0.02 N·m) within 6e-5 N·m (OpenSim's optimizer
    tolerance)."""
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    trial = reference_dir / "gait10dof18musc"
    model = load_model(model_path)
    walk = read_sto(trial / "walk_ik.mot")
    poses = walk.data[[0, 7, 14]][:, [walk.labels.index(c) for c in model.coordinate_names]]
    duration = 0.3
    time = np.linspace(0.0, duration, 16)
    s = (time / duration)[:, None]  # Lagrange basis through s = 0, 1/2, 1
    q = poses[0] * (1 - s) * (1 - 2 * s) + poses[1] * 4 * s * (1 - s) + poses[2] * s * (2 * s - 1)
    motion = tmp_path / "quadratic.mot"
    labels = model.coordinate_names
    write_sto(motion, TimeSeriesTable(time, labels, q, "quadratic", in_degrees=walk.in_degrees))
    text = (trial / "reserve_actuators.xml").read_text()
    reserve_file = tmp_path / "reserves.xml"
    reserve_file.write_text(text.replace("<objects>", "<objects>" + REDUNDANT_RESIDUALS, 1))

    # OpenSim in a fresh process: after tests/test_opensim_setups.py has run OpenSim's tools in
    # this process, this AnalyzeTool run gives other residuals (F_thigh at the opposite bound,
    # seen only in that order; not yet traced to the OpenSim state that carries over).
    script = (
        "import sys; from pathlib import Path; sys.path.insert(0, sys.argv[1]); "
        "from test_static_optimization import run_opensim_so as run; "
        "run(*map(Path, sys.argv[2:5]), None, Path(sys.argv[5]), 0.0, float(sys.argv[6]))"
    )
    folders = [Path(__file__).parent, tmp_path / "opensim", model_path, motion]
    subprocess.run(
        [sys.executable, "-c", script, *map(str, folders), str(reserve_file), str(duration)],
        check=True,
    )
    reserves = read_reserves(reserve_file, model)
    result, _ = static_optimization_for_trial(
        model, read_sto(motion), None, None, reserves=reserves
    )
    assert set(result.status) == {"optimal"}
    check_moment_balance(result)
    names = [r.name for r in reserves]
    theirs = opensim_forces(tmp_path / "opensim", result.time, names)
    activations = read_sto(tmp_path / "opensim" / "so_StaticOptimization_activation.sto")
    rmse, worst = compare(
        result.activation, opensim_activations(activations, result.time, model.muscle_names)
    )
    assert rmse <= RMSE_LIMIT and worst <= MAX_LIMIT, (rmse, worst)

    residuals = [j for j, r in enumerate(reserves) if not isinstance(r, CoordinateActuator)]
    residuals.append(names.index("lumbar_extension_reserve"))
    error = np.abs(result.reserve_forces - theirs)
    peak = np.abs(theirs).max(axis=0)
    assert np.all(error[:, residuals] <= 1e-5 * peak[residuals]), error.max(0) / peak
    joints = [j for j in range(len(names)) if j not in residuals]
    assert error[:, joints].max() <= 5e-4, error[:, joints].max(axis=0)
    # The thigh force sits at its bound, and its rows join the muscles' problem.
    thigh = result.reserve_forces[:, names.index("F_thigh")]
    assert np.abs(thigh).max() == pytest.approx(10.0, rel=1e-9)
    assert result.report["coordinates_without_muscles"][:3] == [
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
    ]


def test_a_trial_solved_in_chunks_of_frames_equals_it_solved_at_once(squat):
    """Long trials are solved CHUNK_FRAMES frames at a time: the squat in chunks of 9 frames
    (the last shorter), EMG bounds on two muscles, gives what one solve of its 41 frames
    gives, to 1e-12, and the same per-frame record."""
    time = read_sto(squat["ik"]).time
    phase = np.stack([np.sin(np.pi * time / time[-1]), np.cos(np.pi * time / time[-1])], axis=1)
    emg = 0.3 + 0.2 * phase

    def bounds(t):
        assert t.size == time.size
        return EmgBounds(
            muscles=("soleus_r", "tib_ant_l"),
            channels=("R_Soleus", "L_TA"),
            emg=emg,
            lower=np.clip(emg - 0.1, 0, 1),
            upper=np.clip(emg + 0.1, 0, 1),
            unmapped=(),
            band=0.1,
        )

    whole, _ = run_squat(squat, emg_bounds=bounds)
    chunked, _ = run_squat(squat, emg_bounds=bounds, chunk_frames=9)
    assert chunked.report["chunks"] == {"frames": 9, "count": 5}
    for name in ("activation", "force", "fiber_length", "f_lv", "mt_length", "passive_force"):
        np.testing.assert_allclose(
            getattr(chunked.table, name), getattr(whole.table, name), rtol=0, atol=1e-12
        )
    for name in ("reserve_forces", "target", "muscle_moments", "reserve_moments"):
        np.testing.assert_allclose(getattr(chunked, name), getattr(whole, name), rtol=1e-12)
    np.testing.assert_array_equal(chunked.time, whole.time)
    assert chunked.status == whole.status
    assert chunked.report["per_frame"]["iterations"] == whole.report["per_frame"]["iterations"]
    assert chunked.report["flagged_frames"] == whole.report["flagged_frames"]
    assert chunked.report["frames"] == whole.report["frames"] == len(time)
    assert chunked.report["time_range"] == whole.report["time_range"]


def test_elastic_tendon_fiber_kinematics_change_only_the_fibre_states(squat, tmp_path):
    """``[so] fiber_kinematics = "elastic_tendon"``: the same activations and forces as the
    rigid tendon; the fibre states those of each tendon stretched by its force (the default
    model's Thelen tendons, :mod:`histact.algorithms.elastic_tendon`), solved whole or in
    chunks alike (the tendon's rate is a spline over the whole trial), recorded in the report
    and in muscle_states.sto, read back by the history stage; a wrong value is refused."""
    from histact.algorithms.elastic_tendon import elastic_tendon_forces

    rigid, _ = run_squat(squat)
    elastic, _ = run_squat(squat, fiber_kinematics="elastic_tendon")
    chunked, _ = run_squat(squat, fiber_kinematics="elastic_tendon", chunk_frames=9)
    for name in ("activation", "force", "mt_length", "mt_velocity"):
        np.testing.assert_array_equal(getattr(elastic.table, name), getattr(rigid.table, name))
    expected = elastic_tendon_forces(
        squat["model"].muscles, rigid.time, rigid.table.mt_length, rigid.table.mt_velocity,
        rigid.table.force,
    )  # fmt: skip
    for name in ("fiber_length", "fiber_velocity", "f_lv", "cos_alpha"):
        np.testing.assert_allclose(getattr(elastic.table, name), getattr(expected, name))
        np.testing.assert_allclose(
            getattr(chunked.table, name), getattr(elastic.table, name), rtol=0, atol=1e-12
        )
    loaded = rigid.table.force > 0.2 * np.array(
        [m.max_isometric_force for m in squat["model"].muscles]
    )
    assert loaded.any()
    assert np.all(elastic.table.fiber_length[loaded] < rigid.table.fiber_length[loaded])
    assert elastic.report["parameters"]["fiber_kinematics"] == "elastic_tendon"
    assert rigid.report["parameters"]["fiber_kinematics"] == "rigid_tendon"

    out = tmp_path / "so"
    argv = ["--model", DEFAULT_MODEL, "--coordinates", squat["ik"], "--grf", squat["grf"],
            "--loads", squat["loads"], "--out", out,
            "--fiber-kinematics", "elastic_tendon"]  # fmt: skip
    assert so_command(argv) == 0
    assert read_sto(out / "muscle_states.sto").header["fiber_kinematics"] == "elastic_tendon"
    table = read_histact_so(out).table
    np.testing.assert_allclose(table.fiber_velocity, elastic.table.fiber_velocity, atol=1e-9)
    with pytest.raises(HistactError, match="fiber_kinematics must be one of"):
        run_squat(squat, fiber_kinematics="compliant")
