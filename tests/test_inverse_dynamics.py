"""histact.algorithms.inverse_dynamics against OpenSim 4.6's InverseDynamicsSolver, frame by frame.

The same .osim file, the same coordinates, speeds and accelerations (an analytic motion: sums
of sines inside each coordinate's range) and the same external loads (ExternalForce objects
from an ExternalLoads file, data at other times than the motion's so that both interpolate).
OpenSim's model has its force set emptied (muscles off, as the InverseDynamicsTool's
``forces_to_exclude = Muscles``).
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from histact.algorithms.inverse_dynamics import (
    assign_plates_to_feet,
    complete_motion,
    coordinates_for_trial,
    external_body_wrenches,
    floating_base_coordinates,
    floating_base_wrench,
    force_labels,
    foreign_columns,
    generalized_forces_for_trial,
    inverse_dynamics,
    project_to_independent,
)
from histact.errors import HistactError
from histact.io.external_loads import ExternalForce, ExternalLoads, write_external_loads
from histact.io.sto import read_sto, write_sto
from histact.model import load_model, station_positions
from histact.resources import MODELS_DIR
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

TOLERANCE = 1e-6  # relative to the largest generalized force, as the issue asks

# Model, body A (loads in ground), body B (force expressed in C, point in B).
CASES = {
    "gait2354": ("calcn_r", "toes_l", "femur_l"),
    "gait10dof18musc": ("calcn_r", "calcn_l", "tibia_l"),
    "arm26": ("r_ulna_radius_hand", "r_humerus", "r_ulna_radius_hand"),
    "default": ("calcn_r", "calcn_l", "tibia_l"),
}


def analytic_motion(model, time, seed=0):
    """q, q̇, q̈: the range midpoint plus three sines per coordinate, inside the range."""
    rng = np.random.default_rng(seed)
    n = len(model.coordinates)
    low, high = model.ranges[:, 0], model.ranges[:, 1]
    span = np.minimum(high - low, np.where(model.rotational, 2.0, 1.0))
    q = np.tile(0.5 * (low + high), (time.size, 1))
    qdot = np.zeros_like(q)
    qddot = np.zeros_like(q)
    for _ in range(3):
        amplitude = 0.15 * span * rng.uniform(0.3, 1.0, n)
        omega = 2 * np.pi * rng.uniform(0.5, 3.0, n)
        phase = rng.uniform(0, 2 * np.pi, n)
        angle = time[:, None] * omega + phase
        q += amplitude * np.sin(angle)
        qdot += amplitude * omega * np.cos(angle)
        qddot -= amplitude * omega**2 * np.sin(angle)
    return q, qdot, qddot


def load_data(time, seed=1):
    """Two loads' columns: a_/b_ force_v*, force_p*, torque_* (N, m, N·m), smooth in time."""
    rng = np.random.default_rng(seed)
    labels, columns = [], []
    for prefix in ("a_", "b_"):
        for kind, scale, offset in (
            ("force_v", 300.0, (50.0, 700.0, -20.0)),
            ("force_p", 0.1, (0.3, 0.0, 0.1)),
            ("torque_", 5.0, (0.0, 0.0, 0.0)),
        ):
            for axis, centre in zip("xyz", offset, strict=True):
                labels.append(f"{prefix}{kind}{axis}")
                frequency = rng.uniform(0.5, 2.0)
                columns.append(
                    centre + scale * np.sin(2 * np.pi * frequency * time + axis.count("y"))
                )
    return TimeSeriesTable(time=time, labels=tuple(labels), data=np.array(columns).T, name="loads")


def two_loads(bodies, datafile=""):
    a, b, c = bodies
    return ExternalLoads(
        forces=(
            ExternalForce("A", a, "a_force_v", "a_force_p", "a_torque_"),
            ExternalForce(
                "B",
                b,
                "b_force_v",
                "b_force_p",
                "b_torque_",
                force_expressed_in_body=c,
                point_expressed_in_body=b,
            ),
        ),
        datafile=datafile,
    )


def opensim_solver(path, names, time, q, qdot, qddot, loads_xml=None):
    """OpenSim's InverseDynamicsSolver.solve(state, udot) per frame, in our coordinate order."""
    model = osim.Model(str(path))
    model.updForceSet().clearAndDestroy()
    if loads_xml is not None:
        model.addModelComponent(osim.ExternalLoads(str(loads_xml), True))
    state = model.initSystem()
    coordinates = [model.getCoordinateSet().get(name) for name in names]
    nu = state.getNU()
    state.setU(osim.Vector(nu, 0.0))
    for i, coordinate in enumerate(coordinates):
        coordinate.setSpeedValue(state, i + 1.0)
    u = np.array([state.getU().get(j) for j in range(nu)])
    index = [int(np.flatnonzero(u == i + 1.0)[0]) for i in range(len(coordinates))]
    solver = osim.InverseDynamicsSolver(model)
    out = np.zeros_like(q)
    for f in range(time.size):
        values, speeds, accelerations = np.zeros((3, nu))
        values[index], speeds[index], accelerations[index] = q[f], qdot[f], qddot[f]
        state.setTime(float(time[f]))
        state.setQ(osim.Vector(values.tolist()))
        state.setU(osim.Vector(speeds.tolist()))
        tau = solver.solve(state, osim.Vector(accelerations.tolist()))
        out[f] = np.array([tau.get(j) for j in range(nu)])[index]
    return out


def _model_path(reference_dir, name):
    return (
        MODELS_DIR / "default.osim"
        if name == "default"
        else reference_dir / "models" / f"{name}.osim"
    )


@pytest.mark.parametrize("name", list(CASES))
def test_generalized_forces_equal_opensim_solver(name, reference_dir, tmp_path):
    path = _model_path(reference_dir, name)
    model = load_model(path)
    time = np.linspace(0.0, 1.0, 17)
    q, qdot, qddot = analytic_motion(model, time)
    # The load data at another rate and offset: both sides interpolate them (cubic splines).
    data = load_data(np.linspace(-0.05, 1.07, 130))
    write_sto(tmp_path / "loads.mot", data)
    loads = two_loads(CASES[name], datafile=str(tmp_path / "loads.mot"))
    write_external_loads(tmp_path / "loads.xml", loads)

    wrenches = external_body_wrenches(model, q, loads, data, time)
    ours = inverse_dynamics(model, q, qdot, qddot, body_wrenches=wrenches)
    theirs = opensim_solver(
        path, model.coordinate_names, time, q, qdot, qddot, tmp_path / "loads.xml"
    )
    error = np.abs(ours - theirs).max() / np.abs(theirs).max()
    assert error < TOLERANCE
    assert error < 1e-12  # what it reaches: the same maths, rounding only

    # Gravity only (no loads), and the model's gravity is the .osim's.
    ours = inverse_dynamics(model, q, qdot, qddot)
    theirs = opensim_solver(path, model.coordinate_names, time, q, qdot, qddot)
    assert np.abs(ours - theirs).max() < 1e-12 * np.abs(theirs).max()


def build_coupled_model(path):
    """A chain with the joint types the reference models lack and a coupler, by OpenSim."""
    vec = osim.Vec3
    model = osim.Model()
    model.setName("coupled")
    parent = model.getGround()
    joints = {}
    specs = [
        ("b1", osim.PlanarJoint, (0.1, 0.9, -0.2), (0.3, -0.2, 0.5)),
        ("b2", osim.PinJoint, (0, -0.3, 0.1), (0, 0.4, 0)),
        ("b3", osim.SliderJoint, (0, -0.4, 0), (0.1, 0.1, 0.1)),
        ("b4", osim.UniversalJoint, (0.05, -0.3, 0), (0, 0, 0.7)),
        ("b5", osim.GimbalJoint, (0.1, 0.2, 0), (0.2, 0, 0)),
        ("b6", osim.WeldJoint, (0.0, 0.1, 0.05), (0.1, 0.2, 0.3)),
    ]
    for number, (name, kind, at, orientation) in enumerate(specs, start=1):
        body = osim.Body(
            name,
            1.0 + number,
            vec(0.01 * number, -0.1, 0.02),
            osim.Inertia(0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
        )
        model.addBody(body)
        joint = kind(
            f"j_{name}",
            parent,
            vec(*at),
            vec(*orientation),
            body,
            vec(0, 0.05, 0.01),
            vec(0.1, 0, 0),
        )
        model.addJoint(joint)
        joints[name] = joint
        parent = body
    pin = joints["b2"].get_coordinates(0).getName()
    slider = joints["b3"].get_coordinates(0).getName()
    coupler = osim.CoordinateCouplerConstraint()
    coupler.setName("slide_follows_pin")
    names = osim.ArrayStr()
    names.append(pin)
    coupler.setIndependentCoordinateNames(names)
    coupler.setDependentCoordinateName(slider)
    coupling = osim.SimmSpline()
    for x, y in [(-3.2, -0.05), (-1.0, 0.0), (0.5, 0.04), (3.2, 0.08)]:
        coupling.addPoint(x, y)
    coupler.setFunction(coupling)
    coupling.thisown = False
    model.addConstraint(coupler)
    model.finalizeConnections()
    model.printToXML(str(path))


def test_other_joint_types_and_a_coupler(tmp_path):
    path = tmp_path / "coupled.osim"
    build_coupled_model(path)
    model = load_model(path)
    assert model.couplers and model.dependent.sum() == 1
    time = np.linspace(0.0, 1.0, 9)
    q, qdot, qddot = analytic_motion(model, time, seed=4)
    dependent = np.flatnonzero(model.dependent)
    for array in (q, qdot, qddot):
        array[:, dependent] = np.nan  # computed from the coupler
    q, qdot, qddot = complete_motion(model, q, qdot, qddot)
    ours = inverse_dynamics(model, q, qdot, qddot)
    theirs = opensim_solver(path, model.coordinate_names, time, q, qdot, qddot)
    assert np.abs(ours - theirs).max() < 1e-12 * np.abs(theirs).max()

    # The dependent speed and acceleration really are the coupler's time derivatives.
    step = 1e-5
    plus, _, _ = complete_motion(model, q + step * qdot, qdot, qddot)
    minus, _, _ = complete_motion(model, q - step * qdot, qdot, qddot)
    k = dependent[0]
    assert (plus[:, k] - minus[:, k]) / (2 * step) == pytest.approx(qdot[:, k], rel=1e-6, abs=1e-9)


def test_projection_onto_independent_coordinates_is_the_potential_gradient(tmp_path):
    """At rest, the independent coordinates' forces of a coupled model are ∂V/∂q_ind with
    V = −Σ m·g·r_com over the bodies, the dependent coordinate moving with the coupler."""
    path = tmp_path / "coupled.osim"
    build_coupled_model(path)
    model = load_model(path)
    q, _, _ = analytic_motion(model, np.array([0.3]), seed=5)
    independent = q[:, ~model.dependent]
    zero = np.zeros_like(q)
    tau = inverse_dynamics(model, complete_motion(model, independent, zero, zero)[0], zero, zero)
    projected = project_to_independent(
        model, complete_motion(model, independent, zero, zero)[0], tau
    )

    bodies = np.arange(1, len(model.bodies))
    masses = np.array([model.bodies[b].mass for b in bodies])
    centres = np.array([model.bodies[b].mass_center for b in bodies])

    def potential(values):
        com = station_positions(model, values, bodies, centres)
        return -np.einsum("fb,fbi,i->f", np.broadcast_to(masses, com.shape[:2]), com, model.gravity)

    step = 1e-6
    gradient = np.zeros_like(independent)
    for j in range(independent.shape[1]):
        shift = np.zeros_like(independent)
        shift[:, j] = step
        gradient[:, j] = (potential(independent + shift) - potential(independent - shift)) / (
            2 * step
        )
    np.testing.assert_allclose(projected, gradient, rtol=1e-6, atol=1e-6)


# ----------------------------------------------------------------------- Ball and Free joints


def build_ball_model(path):
    """Ground —Free→ b1 —Ball→ b2 —Pin→ b3, and b1 —Ball→ b4 (a branch), offset frames."""
    vec = osim.Vec3
    model = osim.Model()
    model.setName("balls")
    specs = [
        ("b1", "ground", osim.FreeJoint, (0.1, 0.9, -0.2), (0.3, -0.2, 0.5)),
        ("b2", "b1", osim.BallJoint, (0, -0.3, 0.1), (0.2, 0.4, -0.1)),
        ("b3", "b2", osim.PinJoint, (0.05, -0.3, 0), (0, 0, 0.7)),
        ("b4", "b1", osim.BallJoint, (0.1, 0.2, 0.05), (-0.3, 0.1, 0.2)),
    ]
    for number, (name, parent, kind, at, orientation) in enumerate(specs, start=1):
        body = osim.Body(
            name,
            1.0 + number,
            vec(0.01 * number, -0.1, 0.02),
            osim.Inertia(0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
        )
        model.addBody(body)
        frame = model.getGround() if parent == "ground" else model.getBodySet().get(parent)
        joint = kind(
            f"j_{name}",
            frame,
            vec(*at),
            vec(*orientation),
            body,
            vec(0, 0.05, 0.01),
            vec(0.1, 0.2, 0),
        )
        model.addJoint(joint)
    model.finalizeConnections()
    model.printToXML(str(path))


def _rotation(axis, angle):
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    matrix = np.eye(3)
    matrix[i, i] = matrix[j, j] = c
    matrix[i, j], matrix[j, i] = -s, s
    return matrix


def euler_xyz_to_angular_velocity(angles, rates, accelerations):
    """ω_FM in F and its derivative for body-fixed X-Y-Z angles (Simbody's Ball/Free speeds):
    ω = x·q̇0 + Rx·y·q̇1 + Rx·Ry·z·q̇2 and ω̇ = Σ axis·q̈ + q̇0·q̇1·(x × Rx·y)
    + q̇2·(ω01 × Rx·Ry·z) with ω01 = x·q̇0 + Rx·y·q̇1."""
    x, y, z = np.eye(3)
    rx = _rotation(0, angles[0])
    a1, a2, a3 = x, rx @ y, rx @ _rotation(1, angles[1]) @ z
    matrix = np.column_stack([a1, a2, a3])
    w01 = a1 * rates[0] + a2 * rates[1]
    omega = matrix @ rates
    omega_dot = (
        matrix @ accelerations
        + rates[0] * rates[1] * np.cross(a1, a2)
        + rates[2] * np.cross(w01, a3)
    )
    return omega, omega_dot


def opensim_solver_by_coordinates(
    path, model, time, q, qdot, qddot, loads_xml=None, euler_rates_as_speeds=False
):
    """InverseDynamicsSolver.solve(state, u̇) per frame with the state set coordinate by
    coordinate (OpenSim 4.6 keeps Ball/Free rotations as quaternions: nq ≠ nu). For Ball/Free
    joints u = ω_FM in F from the Euler rates (``euler_rates_as_speeds``: u = q̇, u̇ = q̈ as
    the InverseDynamicsTool sets them). Forces in our coordinate order."""
    names = model.coordinate_names
    opensim_model = osim.Model(str(path))
    opensim_model.updForceSet().clearAndDestroy()
    if loads_xml is not None:
        opensim_model.addModelComponent(osim.ExternalLoads(str(loads_xml), True))
    state = opensim_model.initSystem()
    coordinates = [opensim_model.getCoordinateSet().get(name) for name in names]
    nu = state.getNU()
    state.setU(osim.Vector(nu, 0.0))
    for i, coordinate in enumerate(coordinates):
        coordinate.setSpeedValue(state, i + 1.0)
    u = np.array([state.getU().get(j) for j in range(nu)])
    index = [int(np.flatnonzero(u == i + 1.0)[0]) for i in range(len(coordinates))]
    balls = [
        [model.coordinate_index(c) for c in joint.coordinates[:3]]
        for joint in model.joints
        if joint.kind in ("BallJoint", "FreeJoint")
    ]
    solver = osim.InverseDynamicsSolver(opensim_model)
    out = np.zeros_like(q)
    for f in range(time.size):
        speeds, accelerations = qdot[f].copy(), qddot[f].copy()
        if not euler_rates_as_speeds:
            for columns in balls:
                speeds[columns], accelerations[columns] = euler_xyz_to_angular_velocity(
                    q[f, columns], qdot[f, columns], qddot[f, columns]
                )
        state.setTime(float(time[f]))
        for coordinate, value in zip(coordinates, q[f], strict=True):
            coordinate.setValue(state, float(value), False)
        u_state, udot = np.zeros((2, nu))
        u_state[index], udot[index] = speeds, accelerations
        state.setU(osim.Vector(u_state.tolist()))
        tau = solver.solve(state, osim.Vector(udot.tolist()))
        out[f] = np.array([tau.get(j) for j in range(nu)])[index]
    return out


def test_ball_and_free_joints_give_simbodys_mobility_forces(tmp_path):
    """Ball/Free rotational forces are conjugate to Simbody's speeds ω_FM (in F), as
    InverseDynamicsSolver returns them for the same motion; the other joints unchanged."""
    path = tmp_path / "balls.osim"
    build_ball_model(path)
    model = load_model(path)
    assert [joint.kind for joint in model.joints] == [
        "FreeJoint",
        "BallJoint",
        "PinJoint",
        "BallJoint",
    ]
    time = np.linspace(0.0, 1.0, 9)
    q, qdot, qddot = analytic_motion(model, time, seed=6)
    data = load_data(np.linspace(-0.05, 1.07, 130))
    write_sto(tmp_path / "loads.mot", data)
    loads = two_loads(("b2", "b4", "b3"), datafile=str(tmp_path / "loads.mot"))
    write_external_loads(tmp_path / "loads.xml", loads)

    wrenches = external_body_wrenches(model, q, loads, data, time)
    ours = inverse_dynamics(model, q, qdot, qddot, body_wrenches=wrenches)
    theirs = opensim_solver_by_coordinates(
        path, model, time, q, qdot, qddot, tmp_path / "loads.xml"
    )
    error = np.abs(ours - theirs).max() / np.abs(theirs).max()
    assert error < TOLERANCE
    assert error < 1e-12  # what it reaches: the same maths, rounding only

    # Gravity only.
    ours = inverse_dynamics(model, q, qdot, qddot)
    theirs = opensim_solver_by_coordinates(path, model, time, q, qdot, qddot)
    assert np.abs(ours - theirs).max() < 1e-12 * np.abs(theirs).max()

    # OpenSim's InverseDynamicsTool puts the Euler-angle rates into u (u = q̇, u̇ = q̈): another
    # motion for Ball/Free joints, so its output differs (not only in the ball columns).
    tool_like = opensim_solver_by_coordinates(
        path, model, time, q, qdot, qddot, euler_rates_as_speeds=True
    )
    assert np.abs(tool_like - theirs).max() > 1e-3 * np.abs(theirs).max()

    # A coupler on a ball rotation cannot be folded with C = ∂q/∂q_ind: said, not guessed.
    from histact.model import functions
    from histact.model.model import CoordinateCoupler

    ball = model.joints[1].coordinates
    coupled = dataclasses.replace(
        model,
        couplers=(CoordinateCoupler("c", ball[1], ball[0], functions.LinearFunction(0.5, 0.0)),),
    )
    with pytest.raises(HistactError, match=r"coupler 'c' involves j_b2_coord_.*BallJoint"):
        project_to_independent(coupled, q, ours)


def test_id_tool_on_ball_joints_gives_the_motions_forces_not_opensims_tool(tmp_path):
    """``histact id`` (the trial path: spline of a .mot, then the solver) gives the forces of the
    file's motion for Ball/Free joints. OpenSim's InverseDynamicsTool puts the coordinate rates
    into u (its output equals the solver with u = q̇, u̇ = q̈): documented to differ."""
    path = tmp_path / "balls.osim"
    build_ball_model(path)
    model = load_model(path)
    time = np.linspace(0.0, 1.0, 401)
    q, qdot, qddot = analytic_motion(model, time, seed=6)
    coordinates = TimeSeriesTable(time=time, labels=model.coordinate_names, data=q, name="q")
    write_sto(tmp_path / "q.mot", coordinates)
    result = generalized_forces_for_trial(model, read_sto(tmp_path / "q.mot"), None, None)
    assert result.labels == force_labels(model)
    frames = np.arange(50, 351, 50)  # away from the spline's ends
    args = (path, model, time[frames], q[frames], qdot[frames], qddot[frames])
    consistent = opensim_solver_by_coordinates(*args)
    scale = np.abs(consistent).max()
    assert np.abs(result.forces[frames] - consistent).max() < TOLERANCE * scale  # 5e-9 reached

    opensim_model = osim.Model(str(path))  # kept alive while the tool runs
    tool = osim.InverseDynamicsTool()
    tool.setModel(opensim_model)
    tool.setCoordinatesFileName(str(tmp_path / "q.mot"))
    tool.setLowpassCutoffFrequency(-1.0)
    tool.setResultsDir(str(tmp_path))
    tool.setOutputGenForceFileName("opensim_id.sto")
    assert tool.run()
    written = read_sto(tmp_path / "opensim_id.sto")
    tool_forces = written.data[:, [written.labels.index(label) for label in result.labels]]
    rates_as_speeds = opensim_solver_by_coordinates(*args, euler_rates_as_speeds=True)
    assert np.abs(tool_forces[frames] - rates_as_speeds).max() < TOLERANCE * scale
    assert np.abs(tool_forces[frames] - consistent).max() > 0.05 * scale  # 19 % here


def test_floating_base_residual_is_the_whole_body_momentum_rate(reference_dir):
    """The residual wrench on the pelvis equals Σ m·(a_com − g) (finite differences of the
    mass centres) when no external load acts; at rest it carries the body weight."""
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    assert floating_base_coordinates(model) == ("pelvis_tilt", "pelvis_tx", "pelvis_ty")
    time = np.linspace(0.0, 1.0, 2001)
    q, qdot, qddot = analytic_motion(model, time, seed=2)
    wrench = floating_base_wrench(model, q, qdot, qddot)[:, 0]
    bodies = np.arange(1, len(model.bodies))
    masses = np.array([model.bodies[b].mass for b in bodies])
    centres = np.array([model.bodies[b].mass_center for b in bodies])
    com = np.einsum("b,fbi->fi", masses, station_positions(model, q, bodies, centres))
    step = time[1] - time[0]
    com_acceleration = (com[2:] - 2 * com[1:-1] + com[:-2]) / step**2
    expected = com_acceleration - masses.sum() * model.gravity
    scale = np.abs(expected).max()
    assert np.abs(wrench[1:-1, 3:] - expected).max() < 1e-4 * scale

    rest = np.zeros_like(q[:1])
    still = floating_base_wrench(model, q[:1], rest, rest)[0, 0]
    np.testing.assert_allclose(still[3:], -masses.sum() * model.gravity, rtol=1e-12)


def test_labels_follow_opensim(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    labels = force_labels(model)
    assert labels[:3] == ("pelvis_tilt_moment", "pelvis_tx_force", "pelvis_ty_force")
    assert labels[-1] == "lumbar_extension_moment"


# ----------------------------------------------------------------------------- bad input


def test_unknown_body_is_named(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    time = np.linspace(0, 1, 5)
    q, _, _ = analytic_motion(model, time)
    data = load_data(time)
    loads = two_loads(("calcn_r", "foot_left", "ground"))
    with pytest.raises(HistactError, match="'foot_left' is not a body of model") as caught:
        external_body_wrenches(model, q, loads, data, time, loads_source="grf.xml")
    assert caught.value.source == "grf.xml"
    placeholder = two_loads(("PLACEHOLDER_BODY_assign_before_use", "calcn_l", "ground"))
    with pytest.raises(HistactError, match="--loads auto"):
        external_body_wrenches(model, q, placeholder, data, time)


def test_load_data_must_cover_the_motion(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    time = np.linspace(0, 1, 5)
    q, _, _ = analytic_motion(model, time)
    short = load_data(np.linspace(0.2, 0.8, 40))
    with pytest.raises(
        HistactError, match=r"cover 0\.2–0\.8 s .* no loads for 0–0\.2 s and 0\.8–1 s"
    ) as caught:
        external_body_wrenches(
            model, q, two_loads(CASES["gait10dof18musc"]), short, time, grf_source="grf.mot"
        )
    assert caught.value.source == "grf.mot"
    renamed = dataclasses.replace(
        load_data(time),
        labels=tuple(label.replace("a_force_p", "a_cop_") for label in load_data(time).labels),
    )
    with pytest.raises(
        HistactError, match="point identifier 'a_force_p' must name exactly 3 columns"
    ):
        external_body_wrenches(model, q, two_loads(CASES["gait10dof18musc"]), renamed, time)


def test_bad_times_and_cutoff(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    walk = read_sto(reference_dir / "gait10dof18musc" / "walk_ik.mot")
    time = walk.time.copy()
    time[5] = time[4]
    repeated = dataclasses.replace(walk, time=time)
    with pytest.raises(HistactError, match=r"strictly increasing: row 6 .* row 5") as caught:
        generalized_forces_for_trial(model, repeated, None, None, coordinates_source="ik.mot")
    assert caught.value.source == "ik.mot"
    for cutoff in (0.0, float("nan")):
        with pytest.raises(HistactError, match="positive frequency"):
            generalized_forces_for_trial(model, walk, None, None, lowpass_hz=cutoff)
    no_filter = generalized_forces_for_trial(model, walk, None, None, lowpass_hz=-1.0)
    assert no_filter.motion.lowpass_hz is None


def test_coordinates_file_for_another_model(reference_dir):
    gait10 = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    gait2354 = load_model(reference_dir / "models" / "gait2354.osim")
    walk = read_sto(reference_dir / "gait10dof18musc" / "walk_ik.mot")
    assert coordinates_for_trial(gait10, walk).shape == (walk.time.size, 10)
    with pytest.raises(HistactError, match=r"lacks coordinates of model .*pelvis_list") as caught:
        coordinates_for_trial(gait2354, walk, source="walk_ik.mot")
    assert caught.value.source == "walk_ik.mot"
    extra = TimeSeriesTable(
        time=walk.time,
        labels=(*walk.labels, "pelvis_list"),
        data=np.column_stack([walk.data, np.zeros(walk.time.size)]),
        in_degrees=True,
    )
    # A column the model does not have is ignored, as OpenSim's tools ignore it.
    np.testing.assert_array_equal(
        coordinates_for_trial(gait10, extra), coordinates_for_trial(gait10, walk)
    )
    assert foreign_columns(gait10, extra) == ["pelvis_list"]
    arm = load_model(reference_dir / "models" / "arm26.osim")
    with pytest.raises(HistactError, match="another model"):
        coordinates_for_trial(arm, walk)


def test_auto_assignment_switches_feet_between_steps(reference_dir):
    """A plate stepped on by the right foot, then (after an unloaded gap) by the left."""
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    time = np.linspace(0.0, 1.0, 61)
    q = np.tile(model.default_values, (time.size, 1))
    q[:, model.coordinate_index("hip_flexion_r")] = 0.3
    q[:, model.coordinate_index("hip_flexion_l")] = -0.3
    from histact.model import body_transforms

    _, origins = body_transforms(model, q[:1])
    heel_r = origins[0, model.body_index("calcn_r")]
    heel_l = origins[0, model.body_index("calcn_l")]
    plate_time = np.linspace(0.0, 1.0, 601)
    first, second = plate_time < 0.4, plate_time > 0.6
    force = np.zeros((plate_time.size, 3))
    force[first | second, 1] = 600.0
    cop = np.zeros((plate_time.size, 3))
    cop[first] = heel_r + np.array([0.05, -heel_r[1], 0.0])
    cop[second] = heel_l + np.array([0.05, -heel_l[1], 0.0])
    grf = TimeSeriesTable(
        time=plate_time,
        labels=tuple(
            [f"1_ground_force_v{a}" for a in "xyz"]
            + [f"1_ground_force_p{a}" for a in "xyz"]
            + [f"1_ground_torque_{a}" for a in "xyz"]
        ),
        data=np.hstack([force, cop, np.zeros_like(force)]),
    )
    assignment = assign_plates_to_feet(model, q, time, grf)
    assert [(s.plate, s.body) for s in assignment.stances] == [
        ("1_ground", "calcn_r"),
        ("1_ground", "calcn_l"),
    ]
    table = assignment.table
    right = table.column("1_ground_on_calcn_r_force_vy")
    left = table.column("1_ground_on_calcn_l_force_vy")
    np.testing.assert_array_equal(right, np.where(first, 600.0, 0.0))
    np.testing.assert_array_equal(left, np.where(second, 600.0, 0.0))
    # Applied as ExternalLoads, the wrenches are the plate's own, on the right foot each time.
    wrenches = external_body_wrenches(model, q, assignment.loads, table, time)
    at = time < 0.35
    assert np.all(wrenches[at, model.body_index("calcn_r"), 4] == pytest.approx(600.0))
    assert np.abs(wrenches[at, model.body_index("calcn_l")]).max() < 1e-9


def _plate_table(time, force, cop):
    return TimeSeriesTable(
        time=time,
        labels=tuple(
            [f"1_ground_force_v{a}" for a in "xyz"]
            + [f"1_ground_force_p{a}" for a in "xyz"]
            + [f"1_ground_torque_{a}" for a in "xyz"]
        ),
        data=np.hstack([force, cop, np.zeros_like(force)]),
    )


def test_auto_assignment_moves_between_feet_within_one_contact(reference_dir):
    """Frame by frame: one plate loaded throughout, its CoP under the right heel, then under
    the left; the ramp in (below 20 N) takes the foot of the first loaded sample."""
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    time = np.linspace(0.0, 1.0, 11)
    q = np.tile(model.default_values, (time.size, 1))
    from histact.model import body_transforms

    _, origins = body_transforms(model, q[:1])
    heel_r = origins[0, model.body_index("calcn_r")] * [1, 0, 1]
    heel_l = origins[0, model.body_index("calcn_l")] * [1, 0, 1]
    plate_time = np.linspace(0.0, 1.0, 101)
    force = np.zeros((plate_time.size, 3))
    force[:, 1] = np.minimum(700.0, 1500.0 * plate_time)  # 15 N (unloaded) at 0.01 s
    cop = np.where((plate_time < 0.5)[:, None], heel_r, heel_l)
    cop[0] = 0.0  # no force, no CoP
    cop[1] = heel_l  # the wandering CoP of a small force: not trusted
    assignment = assign_plates_to_feet(model, q, time, _plate_table(plate_time, force, cop))
    assert [(s.body, s.start_time, s.end_time) for s in assignment.stances] == [
        ("calcn_r", 0.01, 0.49),
        ("calcn_l", 0.5, 1.0),
    ]
    right = assignment.table.column("1_ground_on_calcn_r_force_vy")
    np.testing.assert_array_equal(right, np.where(plate_time < 0.5, force[:, 1], 0.0))


def test_auto_assignment_on_a_walking_trial_is_the_hand_written_one(reference_dir):
    """Over OpenSim's 2.5 s walking trial (RRA kinematics), frame by frame, every loaded
    sample of 'ground' goes to calcn_r and of '1_ground' to calcn_l, as walk_grf.xml says:
    three contacts each, the forces unchanged."""
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    motion = read_sto(reference_dir / WALK[0] / "walk_rra_kinematics_q.sto")
    keep = np.concatenate([[True], np.diff(motion.time) > 0])  # its last row repeats a time
    q = coordinates_for_trial(model, motion)[keep]
    grf = read_sto(reference_dir / WALK[0] / WALK[2])
    assignment = assign_plates_to_feet(model, q, motion.time[keep], grf)
    pairs = [(s.plate, s.body) for s in assignment.stances]
    assert pairs == [("ground", "calcn_r")] * 3 + [("1_ground", "calcn_l")] * 3
    for plate, foot in (("ground", "calcn_r"), ("1_ground", "calcn_l")):
        for column in ("force_vx", "force_vy", "torque_y"):
            np.testing.assert_array_equal(
                assignment.table.column(f"{plate}_on_{foot}_{column}"),
                grf.column(f"{plate}_{column}"),
            )


# ------------------------------------------------------- the full tool on OpenSim's walking data

WALK = ("gait10dof18musc", "walk_ik.mot", "walk_grf.mot", "walk_grf.xml")


def walking_files(reference_dir, tmp_path):
    """The model, IK motion and GRF of OpenSim's walking trial, and its ExternalLoads .xml
    copied to ``tmp_path`` with ``<datafile>`` pointing at the GRF (the original names a file
    that is not shipped). The copy is a text substitution, so OpenSim reads OpenSim's file."""
    folder = reference_dir / WALK[0]
    model = reference_dir / "models" / f"{WALK[0]}.osim"
    grf = folder / WALK[2]
    text = (folder / WALK[3]).read_text(encoding="utf-8")
    text, count = re.subn(r"<datafile>[^<]*</datafile>", f"<datafile>{grf}</datafile>", text)
    assert count == 1
    loads = tmp_path / "walk_grf.xml"
    loads.write_text(text, encoding="utf-8")
    return model, folder / WALK[1], grf, loads


def opensim_id_tool(model_path, coordinates, loads_xml, out_dir, lowpass_hz):
    """OpenSim's InverseDynamicsTool (muscles excluded) into ``out_dir``; its .sto, read."""
    model = osim.Model(str(model_path))  # kept alive while the tool runs
    tool = osim.InverseDynamicsTool()
    tool.setModel(model)
    tool.setCoordinatesFileName(str(coordinates))
    tool.setExternalLoadsFileName(str(loads_xml))
    tool.setLowpassCutoffFrequency(-1.0 if lowpass_hz is None else lowpass_hz)
    excluded = osim.ArrayStr()
    excluded.append("Muscles")
    tool.setExcludedForces(excluded)
    tool.setResultsDir(str(out_dir))
    tool.setOutputGenForceFileName("opensim_id.sto")
    assert tool.run()
    return read_sto(Path(out_dir) / "opensim_id.sto")


def run_cli(*args):
    from histact.cli import main

    return main(["id", *(str(a) for a in args)])


def errors_against(ours, theirs):
    """Per OpenSim label: max |ours − OpenSim| / peak |OpenSim|, at OpenSim's frames nearest
    ours in time. With a filter OpenSim evaluates at its resampled, padded grid (see
    histact.algorithms.motion), whose samples lie within 1e-6 s of the file's."""
    nearest = np.abs(theirs.time[None, :] - ours.time[:, None]).argmin(axis=1)
    assert np.abs(theirs.time[nearest] - ours.time).max() < 1e-6
    assert sorted(ours.labels) == sorted(theirs.labels)
    return {
        label: float(
            np.abs(ours.column(label) - theirs.column(label)[nearest]).max()
            / np.abs(theirs.column(label)[nearest]).max()
        )
        for label in theirs.labels
    }


@pytest.mark.parametrize(("lowpass_hz", "reached"), [(6.0, 1e-4), (None, 1e-8)])
def test_full_tool_matches_opensims_inverse_dynamics_tool(
    lowpass_hz, reached, reference_dir, tmp_path
):
    """histact id on walk_ik.mot + walk_grf.mot/.xml against OpenSim's InverseDynamicsTool with
    the same lowpass_cutoff_frequency_for_coordinates: every coordinate within 2% of the peak
    of its OpenSim curve (the issue's bound), and in fact within ``reached``."""
    model, coordinates, grf, loads = walking_files(reference_dir, tmp_path)
    theirs = opensim_id_tool(model, coordinates, loads, tmp_path, lowpass_hz)
    out = tmp_path / "id.sto"
    lowpass = [] if lowpass_hz is None else ["--lowpass", lowpass_hz]
    code = run_cli(
        "--model", model, "--coordinates", coordinates, "--grf", grf, "--loads", loads,
        *lowpass, "--out", out,
    )  # fmt: skip
    assert code == 0
    ours = read_sto(out)
    assert ours.time.size == read_sto(coordinates).time.size
    errors = errors_against(ours, theirs)
    assert max(errors.values()) < 0.02, errors
    assert max(errors.values()) < reached, errors


def test_auto_loads_on_walking_data_reproduce_the_xml(reference_dir, tmp_path):
    """--loads auto puts the plate 'ground' on calcn_r and '1_ground' on calcn_l, as the
    hand-written walk_grf.xml does; the loads it writes beside the result, named by the setup
    it writes there, run in OpenSim's InverseDynamicsTool and give the same generalized
    forces."""
    model, coordinates, grf, loads = walking_files(reference_dir, tmp_path)
    common = ["--model", model, "--coordinates", coordinates, "--grf", grf, "--lowpass", 6]
    assert run_cli(*common, "--loads", loads, "--out", tmp_path / "xml.sto") == 0
    assert run_cli(*common, "--loads", "auto", "--out", tmp_path / "auto.sto") == 0
    record = json.loads((tmp_path / "auto.sto.json").read_text(encoding="utf-8"))
    stances = {(s["plate"], s["body"]) for s in record["results"]["plate_assignment"]["stances"]}
    assert stances == {("ground", "calcn_r"), ("1_ground", "calcn_l")}
    by_xml, by_auto = read_sto(tmp_path / "xml.sto"), read_sto(tmp_path / "auto.sto")
    peak = np.abs(by_xml.data).max(axis=0)
    assert np.all(np.abs(by_auto.data - by_xml.data).max(axis=0) <= 1e-9 * peak)

    # The setup written beside (auto_setup.xml, naming auto_loads.xml), run by OpenSim.
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(tmp_path)
        assert osim.InverseDynamicsTool("auto_setup.xml").run()
    theirs = read_sto(tmp_path / "auto_opensim.sto")
    assert max(errors_against(by_auto, theirs).values()) < 1e-4


# ------------------------------------------------------------------- bad input through the CLI


def _assert_failed_cleanly(code, capsys, out_dir, *named):
    """Exit code 2, one 'error: <file>: ...' line naming every string in ``named``, and no
    output file at all."""
    assert code == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith("error: ") and "\n" not in message
    for text in named:
        assert str(text) in message, message
    assert list(out_dir.iterdir()) == []


@pytest.mark.parametrize("loads_option", ["xml", "auto"])
def test_grf_not_covering_the_motion_fails_naming_the_file(
    loads_option, reference_dir, tmp_path, capsys
):
    model, coordinates, grf, loads = walking_files(reference_dir, tmp_path)
    table = read_sto(grf)
    late = table.time >= 0.1  # the motion starts at 0 s
    short = tmp_path / "late_grf.mot"
    write_sto(short, dataclasses.replace(table, time=table.time[late], data=table.data[late]))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = run_cli(
        "--model", model, "--coordinates", coordinates, "--grf", short,
        "--loads", loads if loads_option == "xml" else "auto", "--out", out_dir / "id.sto",
    )  # fmt: skip
    _assert_failed_cleanly(code, capsys, out_dir, short, "no loads for 0–0.1 s")


def test_unknown_body_in_external_loads_fails_naming_the_file(reference_dir, tmp_path, capsys):
    model, coordinates, grf, loads = walking_files(reference_dir, tmp_path)
    text = loads.read_text(encoding="utf-8")
    wrong = tmp_path / "wrong_body.xml"
    wrong.write_text(text.replace(">calcn_l<", ">left_foot<"), encoding="utf-8")
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = run_cli(
        "--model", model, "--coordinates", coordinates, "--grf", grf, "--loads", wrong,
        "--out", out_dir / "id.sto",
    )  # fmt: skip
    _assert_failed_cleanly(code, capsys, out_dir, wrong, "'left_foot' is not a body")


def test_coordinates_for_another_model_fail_through_the_cli(reference_dir, tmp_path, capsys):
    _, coordinates, grf, _ = walking_files(reference_dir, tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    code = run_cli(
        "--model", reference_dir / "models" / "arm26.osim", "--coordinates", coordinates,
        "--grf", grf, "--out", out_dir / "id.sto",
    )  # fmt: skip
    _assert_failed_cleanly(code, capsys, out_dir, coordinates, "another model")
