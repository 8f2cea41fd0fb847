"""Rigid-tendon muscle force against OpenSim 4.6's own muscle objects.

Every number here is compared with what OpenSim computes on a one-muscle model whose path is a
straight line from ground to a body on a slider joint, so that the slider coordinate sets the
muscle-tendon length and its speed the lengthening speed.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import opensim as osim
import pytest

from histact.algorithms.muscle_force import (
    active_force_length_curve,
    fiber_force_length_curve,
    force_velocity_curve,
    rigid_tendon_forces,
)
from histact.errors import HistactError
from histact.model import load_model

RELATIVE = 1e-9


def one_muscle_model(kind: str, properties: dict, curves: dict | None = None):
    """An OpenSim model with one muscle of ``kind`` from ground to a slider body."""
    muscle = getattr(osim, kind)()
    muscle.setName("m")
    for name, value in properties.items():
        getattr(muscle, f"set_{name}")(value)
    for name, curve in (curves or {}).items():
        getattr(muscle, f"set_{name}")(curve)
    model = osim.Model()
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
    model.addBody(body)
    joint = osim.SliderJoint(
        "j", model.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0), osim.Vec3(0)
    )
    model.addJoint(joint)
    muscle.addNewPathPoint("origin", model.getGround(), osim.Vec3(0, 0, 0))
    muscle.addNewPathPoint("insertion", body, osim.Vec3(0, 0, 0))
    model.addForce(muscle)
    model.finalizeConnections()
    state = model.initSystem()
    return model, state, joint.getCoordinate()


def random_properties(rng, pennated: bool) -> dict:
    return {
        "max_isometric_force": rng.uniform(200, 5000),
        "optimal_fiber_length": rng.uniform(0.03, 0.3),
        "tendon_slack_length": rng.uniform(0.02, 0.4),
        "pennation_angle_at_optimal": rng.uniform(0.05, 0.5) if pennated else 0.0,
        "max_contraction_velocity": rng.uniform(5, 12),
    }


def random_states(rng, properties: dict, n: int = 30):
    """Muscle-tendon lengths and lengthening speeds spanning short to long, fast shortening
    to fast lengthening (beyond ±v_max)."""
    l_opt = properties["optimal_fiber_length"]
    v_max = properties["max_contraction_velocity"]
    length = properties["tendon_slack_length"] + l_opt * rng.uniform(0.2, 1.9, n)
    speed = l_opt * v_max * rng.uniform(-1.3, 1.3, n)
    return length, speed


def opensim_capacity(model, state, coordinate, length, speed) -> np.ndarray:
    muscle = model.getMuscles().get(0)
    values = np.empty(len(length))
    for i, (q, u) in enumerate(zip(length, speed, strict=True)):
        coordinate.setValue(state, q)
        coordinate.setSpeedValue(state, u)
        model.realizeVelocity(state)
        values[i] = muscle.calcInextensibleTendonActiveFiberForce(state, 1.0)
    return values


def ours(model, tmp_path, length, speed, **options):
    path = tmp_path / "one.osim"
    model.printToXML(str(path))
    histact_model = load_model(path)
    return rigid_tendon_forces(histact_model.muscles, length[:, None], speed[:, None], **options)


def assert_close(actual, expected, scale, what):
    error = np.abs(np.asarray(actual) - expected) / np.maximum(np.abs(expected), scale)
    assert error.max() <= RELATIVE, f"{what}: worst relative difference {error.max():.3g}"


CASES = [
    ("Thelen2003Muscle", {}),
    ("Thelen2003Muscle", {"KshapeActive": 0.3, "Af": 0.3, "Flen": 1.6, "FmaxMuscleStrain": 0.5}),
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.1}),
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.0}),
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.0, "ignore_tendon_compliance": True}),
    ("DeGrooteFregly2016Muscle", {}),
    ("DeGrooteFregly2016Muscle", {"active_force_width_scale": 1.5}),
]


@pytest.mark.parametrize(("kind", "extra"), CASES, ids=lambda v: str(v))
def test_capacity_equals_opensim_calcInextensibleTendonActiveFiberForce(kind, extra, tmp_path):
    """The static-optimization coefficient, pennated and unpennated muscles, 1e-9 relative."""
    rng = np.random.default_rng(zlib.crc32(repr((kind, extra)).encode()))  # per case, every run
    for pennated in (False, True):
        properties = {**random_properties(rng, pennated), **extra}
        model, state, coordinate = one_muscle_model(kind, properties)
        length, speed = random_states(rng, properties)
        expected = opensim_capacity(model, state, coordinate, length, speed)
        result = ours(model, tmp_path, length, speed)
        assert_close(
            result.capacity[:, 0], expected, 1e-6 * properties["max_isometric_force"], kind
        )
        assert np.allclose(result.capacity, result.f_lv * result.cos_alpha, rtol=0, atol=0)


def test_millard_with_the_file_s_own_curves(tmp_path):
    """Non-default ActiveForceLength, ForceVelocity and FiberForceLength curves (with and
    without the optional fiber-curve properties), damped and classic models."""
    rng = np.random.default_rng(7)
    active = osim.ActiveForceLengthCurve(0.5, 0.8, 1.7, 0.7, 0.05)
    velocity = osim.ForceVelocityCurve(0.05, 0.2, 4.0, 0.1, 0.2, 1.6, 0.4, 0.7)
    passive_fitted = osim.FiberForceLengthCurve()
    passive_fitted.set_strain_at_zero_force(0.05)
    passive_fitted.set_strain_at_one_norm_force(0.55)
    passive_explicit = osim.FiberForceLengthCurve(0.02, 0.6, 0.3, 3.0, 0.6)
    for damping, passive in ((0.1, passive_fitted), (0.0, passive_explicit)):
        properties = {**random_properties(rng, True), "fiber_damping": damping}
        curves = {
            "ActiveForceLengthCurve": active,
            "ForceVelocityCurve": velocity,
            "FiberForceLengthCurve": passive,
        }
        model, state, coordinate = one_muscle_model(
            "Millard2012EquilibriumMuscle", properties, curves
        )
        length, speed = random_states(rng, properties)
        expected = opensim_capacity(model, state, coordinate, length, speed)
        result = ours(model, tmp_path, length, speed)
        assert_close(result.capacity[:, 0], expected, 1e-6 * properties["max_isometric_force"], "")


def test_curves_equal_opensim_curve_objects():
    """The three quintic-Bezier curves, inside and outside their domains, to 1e-12."""
    for active in (
        osim.ActiveForceLengthCurve(),
        osim.ActiveForceLengthCurve(0.5, 0.8, 1.7, 0.7, 0.05),
    ):
        ours_curve = active_force_length_curve(_dataclass_active(active))
        x = np.linspace(0.0, 2.2, 401)
        expected = np.array([active.calcValue(v) for v in x])
        assert np.max(np.abs(ours_curve(x) - expected)) <= 1e-12
    for velocity in (
        osim.ForceVelocityCurve(),
        osim.ForceVelocityCurve(0.05, 0.2, 4.0, 0.1, 0.2, 1.6, 0.4, 0.7),
    ):
        ours_curve = force_velocity_curve(_dataclass_velocity(velocity))
        x = np.linspace(-1.5, 1.5, 401)
        expected = np.array([velocity.calcValue(v) for v in x])
        assert np.max(np.abs(ours_curve(x) - expected)) <= 1e-12
    from histact.model.model import FiberForceLengthCurve

    for passive, parameters in (
        (osim.FiberForceLengthCurve(), FiberForceLengthCurve()),
        (
            osim.FiberForceLengthCurve(0.02, 0.6, 0.3, 3.0, 0.6),
            FiberForceLengthCurve(0.02, 0.6, 0.3, 3.0, 0.6),
        ),
    ):
        ours_curve = fiber_force_length_curve(parameters)
        x = np.linspace(0.8, 2.0, 401)
        expected = np.array([passive.calcValue(v) for v in x])
        assert np.max(np.abs(ours_curve(x) - expected)) <= 1e-12


def _dataclass_active(curve):
    from histact.model.model import ActiveForceLengthCurve

    return ActiveForceLengthCurve(
        curve.get_min_norm_active_fiber_length(),
        curve.get_transition_norm_fiber_length(),
        curve.get_max_norm_active_fiber_length(),
        curve.get_shallow_ascending_slope(),
        curve.get_minimum_value(),
    )


def _dataclass_velocity(curve):
    from histact.model.model import ForceVelocityCurve

    return ForceVelocityCurve(
        curve.get_concentric_slope_at_vmax(),
        curve.get_concentric_slope_near_vmax(),
        curve.get_isometric_slope(),
        curve.get_eccentric_slope_at_vmax(),
        curve.get_eccentric_slope_near_vmax(),
        curve.get_max_eccentric_velocity_force_multiplier(),
        curve.get_concentric_curviness(),
        curve.get_eccentric_curviness(),
    )


@pytest.mark.parametrize(
    ("kind", "extra"),
    [
        ("Millard2012EquilibriumMuscle", {"ignore_tendon_compliance": True, "fiber_damping": 0.1}),
        ("DeGrooteFregly2016Muscle", {"ignore_tendon_compliance": True}),
        ("Thelen2003Muscle", {}),
    ],
    ids=["Millard", "DeGroote", "Thelen"],
)
def test_fiber_states_and_passive_force_equal_opensim(kind, extra, tmp_path):
    """Fiber length, velocity, geometric cos α, f_L and the elastic passive fiber force, as
    the OpenSim muscle reports them with a rigid tendon (Thelen: fiber length state set to
    the rigid-tendon length, velocity from the path speed)."""
    rng = np.random.default_rng(11)
    properties = {**random_properties(rng, True), **extra}
    model, state, coordinate = one_muscle_model(kind, properties)
    muscle = getattr(osim, kind).safeDownCast(model.getMuscles().get(0))
    length, speed = random_states(rng, properties, n=25)
    result = ours(model, tmp_path, length, speed)
    fmax = properties["max_isometric_force"]
    l_opt = properties["optimal_fiber_length"]
    for i, (q, u) in enumerate(zip(length, speed, strict=True)):
        coordinate.setValue(state, q)
        coordinate.setSpeedValue(state, u)
        if kind == "Thelen2003Muscle":
            muscle.setFiberLength(state, float(result.fiber_length[i, 0]))
        model.realizeDynamics(state)
        passive = (
            muscle.getPassiveFiberForce(state)
            if kind == "Thelen2003Muscle"
            else muscle.getPassiveFiberElasticForce(state)
        )
        pairs = [
            (result.fiber_length[i, 0], muscle.getFiberLength(state), l_opt),
            (result.pennation_angle[i, 0], muscle.getPennationAngle(state), 1.0),
            (result.active_force_length[i, 0], muscle.getActiveForceLengthMultiplier(state), 1.0),
            (result.passive_force[i, 0], passive, 1e-6 * fmax),
        ]
        if kind != "Thelen2003Muscle":
            pairs.append((result.fiber_velocity[i, 0], muscle.getFiberVelocity(state), l_opt))
            pairs.append(
                (result.force_velocity[i, 0], muscle.getForceVelocityMultiplier(state), 1.0)
            )
        for value, expected, scale in pairs:
            assert abs(value - expected) <= RELATIVE * max(abs(expected), scale), (
                i,
                value,
                expected,
            )


def test_geometric_pennation_differs_where_opensim_has_a_quirk(tmp_path):
    """Millard (pennation at the normalized length) and DeGroote (fiber-direction force):
    ``geometric`` applies cos α of the fiber geometry instead; unpennated muscles agree."""
    rng = np.random.default_rng(3)
    for kind in ("Millard2012EquilibriumMuscle", "DeGrooteFregly2016Muscle"):
        properties = random_properties(rng, True)
        properties["pennation_angle_at_optimal"] = 0.4
        model, _, _ = one_muscle_model(kind, properties)
        length = np.array([properties["tendon_slack_length"] + properties["optimal_fiber_length"]])
        speed = np.zeros(1)
        opensim_like = ours(model, tmp_path, length, speed)
        geometric = ours(model, tmp_path, length, speed, pennation="geometric")
        assert geometric.cos_alpha[0, 0] == pytest.approx(
            math.cos(geometric.pennation_angle[0, 0]), rel=1e-14
        )
        assert geometric.capacity[0, 0] < 0.97 * opensim_like.capacity[0, 0]
        assert opensim_like.f_lv[0, 0] == geometric.f_lv[0, 0]


def test_a_fiber_at_its_minimum_length_gives_no_force(tmp_path):
    properties = {
        "max_isometric_force": 1000.0,
        "optimal_fiber_length": 0.1,
        "tendon_slack_length": 0.2,
        "pennation_angle_at_optimal": 0.2,
        "max_contraction_velocity": 10.0,
    }
    for kind in ("Thelen2003Muscle", "Millard2012EquilibriumMuscle"):
        model, state, coordinate = one_muscle_model(kind, properties)
        length = np.array([0.2 + 0.001, 0.2 + 0.1])
        speed = np.array([-0.1, -0.1])
        result = ours(model, tmp_path, length, speed)
        expected = opensim_capacity(model, state, coordinate, length, speed)
        assert expected[0] == 0.0 and result.capacity[0, 0] == 0.0
        assert result.capacity[1, 0] > 0.0


def test_shapes_and_unknown_convention_are_errors(tmp_path):
    model, _, _ = one_muscle_model("Thelen2003Muscle", {})
    with pytest.raises(HistactError, match="frames × 1 muscles"):
        ours(model, tmp_path, np.ones(3), np.ones(2))
    with pytest.raises(HistactError, match="pennation must be one of"):
        ours(model, tmp_path, np.ones(3), np.ones(3), pennation="other")
