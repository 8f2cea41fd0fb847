"""The Thelen 2003 variant against the real OpenSim 4.6 ``Thelen2003Muscle`` (the oracle).

A one-muscle model: the muscle runs from the ground to a block on a slider, so the slider
coordinate is the muscle-tendon length. Then the default model itself (configs/models/
default.osim, loaded by OpenSim): the knee-extension row's isometric quadriceps torque.
"""

from __future__ import annotations

import numpy as np
import pytest

from histact.muscle import simulate, thelen2003

osim = pytest.importorskip("opensim", reason="OpenSim 4.6 is the oracle for Thelen2003Muscle")
osim.Logger.setLevelString("error")


def one_muscle_model(
    max_force, optimal_fiber_length, tendon_slack_length, pennation, *, tendon_strain=None
):
    model = osim.Model()
    model.setName("one_muscle")
    block = osim.Body("block", 1.0, osim.Vec3(0), osim.Inertia(1e-3))
    model.addBody(block)
    slider = osim.SliderJoint(
        "slider", model.getGround(), osim.Vec3(0), osim.Vec3(0), block, osim.Vec3(0), osim.Vec3(0)
    )
    model.addJoint(slider)
    muscle = osim.Thelen2003Muscle(
        "muscle", max_force, optimal_fiber_length, tendon_slack_length, pennation
    )
    if tendon_strain is not None:
        muscle.set_FmaxTendonStrain(tendon_strain)
    muscle.addNewPathPoint("origin", model.getGround(), osim.Vec3(0))
    muscle.addNewPathPoint("insertion", block, osim.Vec3(0))
    model.addForce(muscle)
    return model, slider.updCoordinate(), muscle


@pytest.mark.parametrize(("pennation", "tendon_strain"), [(0.0, None), (0.3, None), (0.2, 0.033)])
def test_curves_and_fiber_velocity_match_opensim_state_by_state(pennation, tendon_strain):
    f0, lopt, lts = 1000.0, 0.10, 0.20
    model, coordinate, muscle = one_muscle_model(
        f0, lopt, lts, pennation, tendon_strain=tendon_strain
    )
    state = model.initSystem()
    ours = thelen2003("muscle", f0, lopt, lts, pennation, fmax_tendon_strain=tendon_strain or 0.04)
    rng = np.random.default_rng(7)
    compared = 0
    for _ in range(120):
        lmt, vmt = rng.uniform(0.27, 0.33), rng.uniform(-0.5, 0.5)
        activation, fiber_length = rng.uniform(0.02, 1.0), rng.uniform(0.6, 1.5) * lopt
        coordinate.setValue(state, lmt, False)
        coordinate.setSpeedValue(state, vmt)
        muscle.setActivation(state, activation)
        muscle.setFiberLength(state, fiber_length)
        model.realizeDynamics(state)
        if muscle.getTendonLength(state) < lts:  # slack tendon: OpenSim clamps, not compared
            continue
        snap = ours.evaluate(fiber_length, activation, None, lmt)
        assert snap.active_force_length == pytest.approx(
            muscle.getActiveForceLengthMultiplier(state), abs=1e-12
        )
        assert snap.passive_force / f0 == pytest.approx(
            muscle.getPassiveForceMultiplier(state), abs=1e-12
        )
        assert snap.series_force == pytest.approx(muscle.getTendonForce(state), abs=1e-8)
        assert snap.force_velocity == pytest.approx(
            muscle.getForceVelocityMultiplier(state), abs=1e-10
        )
        assert snap.fiber_velocity == pytest.approx(muscle.getFiberVelocity(state), abs=1e-10)
        assert snap.cos_pennation == pytest.approx(muscle.getCosPennationAngle(state), abs=1e-12)
        compared += 1
    assert compared > 40


def test_static_equilibrium_matches_opensim_equilibrate_muscles():
    f0, lopt, lts, pennation = 800.0, 0.09, 0.25, 0.25
    model, coordinate, muscle = one_muscle_model(f0, lopt, lts, pennation)
    state = model.initSystem()
    ours = thelen2003("muscle", f0, lopt, lts, pennation)
    for lmt in (0.31, 0.33, 0.35):
        for activation in (0.05, 0.5, 1.0):
            coordinate.setValue(state, lmt, False)
            coordinate.setSpeedValue(state, 0.0)
            muscle.setActivation(state, activation)
            model.equilibrateMuscles(state)
            model.realizeDynamics(state)
            fiber_length, _, force = ours.static_equilibrium(lmt, activation)
            assert fiber_length == pytest.approx(muscle.getFiberLength(state), abs=1e-9)
            assert force == pytest.approx(muscle.getTendonForce(state), rel=1e-7)


def test_forward_simulation_matches_opensim_manager():
    """Prescribed length and excitation; OpenSim's Manager (accuracy 1e-10) against ours."""
    f0, lopt, lts, pennation = 1000.0, 0.10, 0.20, 0.3
    model, coordinate, muscle = one_muscle_model(f0, lopt, lts, pennation)
    coordinate.setPrescribedFunction(osim.Sine(0.01, 2 * np.pi, np.pi / 2, 0.29))
    coordinate.setDefaultIsPrescribed(True)
    controller = osim.PrescribedController()
    controller.addActuator(muscle)
    controller.prescribeControlForActuator("muscle", osim.Sine(0.4, 4 * np.pi, 0.0, 0.5))
    model.addController(controller)
    state = model.initSystem()
    muscle.setActivation(state, 0.5)
    model.equilibrateMuscles(state)
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(1e-10)
    manager.initialize(state)
    time = np.arange(501) * 1e-3
    reference = {"fiber_length": [], "activation": [], "force": []}
    for t in time:
        if t > 0:
            state = manager.integrate(t)
        model.realizeDynamics(state)
        reference["fiber_length"].append(muscle.getFiberLength(state))
        reference["activation"].append(muscle.getActivation(state))
        reference["force"].append(muscle.getTendonForce(state))
    reference = {k: np.array(v) for k, v in reference.items()}

    ours = thelen2003("muscle", f0, lopt, lts, pennation)
    length = 0.29 + 0.01 * np.cos(2 * np.pi * time)
    excitation = 0.5 + 0.4 * np.sin(4 * np.pi * time)
    common = {
        "length_interpolation": "cubic",
        "drive_interpolation": "cubic",
        "initial_activation_state": 0.5,
    }
    rk4 = simulate(ours, time, length, excitation, **common)
    adaptive = simulate(ours, time, length, excitation, method="solve_ivp", rtol=1e-10, **common)
    assert rk4.fiber_length[0] == pytest.approx(reference["fiber_length"][0], abs=1e-10)
    assert np.max(np.abs(adaptive.fiber_length - reference["fiber_length"])) < 1e-9
    assert np.max(np.abs(adaptive.activation - reference["activation"])) < 1e-8
    # Measured: 2e-11 m, 3e-10 and 5e-6 N (solve_ivp); 7e-9 m, 3e-6 and 6e-4 N (RK4 1 kHz).
    assert np.max(np.abs(adaptive.series_force - reference["force"])) < 5e-5
    assert np.max(np.abs(rk4.fiber_length - reference["fiber_length"])) < 5e-8
    assert np.max(np.abs(rk4.activation - reference["activation"])) < 1e-5
    assert np.max(np.abs(rk4.series_force - reference["force"])) < 5e-3
    assert reference["force"].max() > 500.0  # the comparison covers a real force excursion


def test_default_model_thelen_properties_match_opensim_state_by_state():
    """The default model's quadriceps (KshapeActive 0.5, KshapePassive 4, Af 0.3, Flen 1.8,
    FmaxTendonStrain 0.033: not OpenSim's defaults) read from the .osim file into our unit,
    against OpenSim's Thelen2003Muscle given the same properties."""
    from histact.model.osim import load_model
    from histact.muscle.variants import thelen2003_from_osim
    from histact.resources import MODELS_DIR

    source = {m.name: m for m in load_model(MODELS_DIR / "default.osim").muscles}["vas_int_r"]
    p = source.parameters
    f0, lopt = source.max_isometric_force, source.optimal_fiber_length
    lts = source.tendon_slack_length
    model, coordinate, muscle = one_muscle_model(
        f0, lopt, lts, source.pennation_angle_at_optimal, tendon_strain=p.FmaxTendonStrain
    )
    muscle.set_FmaxMuscleStrain(p.FmaxMuscleStrain)
    muscle.set_KshapeActive(p.KshapeActive)
    muscle.set_KshapePassive(p.KshapePassive)
    muscle.set_Af(p.Af)
    muscle.set_Flen(p.Flen)
    muscle.setMaxContractionVelocity(source.max_contraction_velocity)
    state = model.initSystem()
    ours = thelen2003_from_osim(source)
    assert (ours.force_velocity.af, ours.force_velocity.flen) == (0.3, 1.8)
    rng = np.random.default_rng(11)
    compared = 0
    for _ in range(80):
        lmt, vmt = rng.uniform(0.23, 0.26), rng.uniform(-1.0, 1.0)
        activation, fiber_length = rng.uniform(0.02, 1.0), rng.uniform(0.6, 1.4) * lopt
        coordinate.setValue(state, lmt, False)
        coordinate.setSpeedValue(state, vmt)
        muscle.setActivation(state, activation)
        muscle.setFiberLength(state, fiber_length)
        model.realizeDynamics(state)
        if muscle.getTendonLength(state) < lts:
            continue
        snap = ours.evaluate(fiber_length, activation, None, lmt)
        assert snap.active_force_length == pytest.approx(
            muscle.getActiveForceLengthMultiplier(state), abs=1e-12
        )
        assert snap.passive_force == pytest.approx(muscle.getPassiveFiberForce(state), abs=1e-8)
        assert snap.series_force == pytest.approx(muscle.getTendonForce(state), abs=1e-7)
        assert snap.fiber_velocity == pytest.approx(muscle.getFiberVelocity(state), abs=1e-10)
        compared += 1
    assert compared > 30


def test_knee_extension_reference_torque_matches_opensim_on_the_default_model():
    """McGowan 2010's knee-extension row: its isometric reference (quadriceps fully active at
    60° flexion, hip 90°) is OpenSim's equilibrium tendon force times its knee moment arm."""
    from histact.muscle.validation import KNEE_PROTOCOL, KNEE_QUADRICEPS, mcgowan_knee_extension
    from histact.resources import MODELS_DIR

    knee = mcgowan_knee_extension(speeds=(240.0,))
    model = osim.Model(str(MODELS_DIR / "default.osim"))
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    coordinates.get("hip_flexion_r").setValue(
        state, np.deg2rad(KNEE_PROTOCOL["hip_flexion_deg"]), False
    )
    coordinates.get("ankle_angle_r").setValue(state, 0.0, False)
    knee_angle = coordinates.get("knee_angle_r")
    knee_angle.setValue(state, -np.deg2rad(KNEE_PROTOCOL["end_flexion_deg"]), True)
    torque = 0.0
    muscles = model.getMuscles()
    for name in KNEE_QUADRICEPS:
        muscles.get(name).setActivation(state, 1.0)
    model.equilibrateMuscles(state)
    model.realizeDynamics(state)
    for name in KNEE_QUADRICEPS:
        muscle = muscles.get(name)
        torque += muscle.getTendonForce(state) * muscle.computeMomentArm(state, knee_angle)
    assert knee.steady_torque["scaled"][-1] == pytest.approx(torque, rel=1e-8)  # measured 7e-11
    assert torque > 100.0


def test_excitation_outside_0_1_is_used_unclamped_as_opensim_does():
    """OpenSim 4.6's Thelen2003Muscle integrates da/dt with the excitation as given (1.3 and
    -0.3 here) and clamps only the activation it reports; so does ours."""
    f0, lopt, lts, pennation = 1000.0, 0.10, 0.20, 0.3
    model, coordinate, muscle = one_muscle_model(f0, lopt, lts, pennation)
    coordinate.setPrescribedFunction(osim.Constant(0.29))
    coordinate.setDefaultIsPrescribed(True)
    controller = osim.PrescribedController()
    controller.addActuator(muscle)
    controller.prescribeControlForActuator("muscle", osim.Sine(0.8, 4 * np.pi, 0.0, 0.5))
    model.addController(controller)
    state = model.initSystem()
    muscle.setActivation(state, 0.5)
    model.equilibrateMuscles(state)
    manager = osim.Manager(model)
    manager.setIntegratorAccuracy(1e-10)
    manager.initialize(state)
    time = np.arange(501) * 1e-3
    reference = []
    for t in time:
        if t > 0:
            state = manager.integrate(t)
        model.realizeDynamics(state)
        reference.append(muscle.getActivation(state))
    excitation = 0.5 + 0.8 * np.sin(4 * np.pi * time)
    ours = simulate(
        thelen2003("muscle", f0, lopt, lts, pennation),
        time,
        0.29,
        excitation,
        drive_interpolation="cubic",
        method="solve_ivp",
        rtol=1e-10,
        initial_activation_state=0.5,
    )
    assert np.max(np.abs(ours.activation - np.array(reference))) < 1e-8
    assert max(reference) == 1.0 and min(reference) == pytest.approx(0.01)
