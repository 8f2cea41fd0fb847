"""Static optimization with the muscle properties OpenSim's StaticOptimization uses, on a small
model built here with OpenSim 4.6 and run through both programs.

The model: a leg hanging from a welded pelvis (hip and knee pins, an ankle pin that is locked
and carries a CoordinateActuator), a patella on its own pin coupled to the knee
(``CoordinateCouplerConstraint``, slope 0.8), and six Millard2012EquilibriumMuscles, each with
its own non-default ActiveForceLength, ForceVelocity, FiberForceLength and TendonForceLength
curves: rigid and compliant tendons, fiber damping 0.1, 0.05 and 0 (the classic model, whose
curves OpenSim adjusts), pennation, a minimum_activation of 0.02 and a min_control of 0.05 and
a max_control of 0.8; one muscle crosses only the locked ankle. The motion file leaves out the
patella coordinate (OpenSim then gives it zero speed) and moves the locked ankle's column
(OpenSim holds it at its default). Reserves of optimal force 1 on hip and knee.
"""

from __future__ import annotations

import numpy as np
import pytest

from histact.algorithms.static_optimization import (
    muscle_control_limits,
    read_reserves,
    static_optimization_for_trial,
)
from histact.errors import HistactError
from histact.io.sto import read_sto, write_sto
from histact.model import load_model
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
import test_static_optimization as oracle  # noqa: E402  (needs opensim)

#: name: (origin body, origin, insertion body, insertion, F_max, l_opt, pennation,
#:        ignore_tendon_compliance, fiber_damping)
MUSCLES = {
    "iliacus": ("pelvis", (0.06, -0.02, 0), "thigh", (0.03, -0.10, 0), 900, 0.10, 0.0, True, 0.1),
    "glutmax": ("pelvis", (-0.08, 0.0, 0), "thigh", (-0.03, -0.12, 0), 1100, 0.14, 0.1, False, 0.1),
    "rectfem": ("pelvis", (0.05, -0.05, 0), "patella", (0.0, 0.04, 0), 1200, 0.08, 0.2, False, 0.0),
    "hamstr": (
        "pelvis",
        (-0.06, -0.06, 0),
        "shank",
        (-0.03, -0.06, 0),
        1000,
        0.09,
        0.2,
        False,
        0.05,
    ),
    "gastroc": ("thigh", (-0.02, -0.36, 0), "foot", (-0.05, 0.02, 0), 1500, 0.06, 0.3, True, 0.0),
    "tibant": ("shank", (0.03, -0.1, 0), "foot", (0.08, 0.01, 0), 800, 0.07, 0.1, False, 0.1),
}


def curves(k: int):
    """Non-default curves, a different set for each muscle ``k``."""
    active = osim.ActiveForceLengthCurve(0.45 + 0.02 * k, 0.75, 1.7 + 0.03 * k, 0.8, 0.02 * k)
    velocity = osim.ForceVelocityCurve(
        0.0, 0.2 + 0.02 * k, 4.0 + 0.3 * k, 0.0, 0.12 + 0.01 * k, 1.5, 0.5, 0.8
    )
    passive = osim.FiberForceLengthCurve()
    passive.set_strain_at_zero_force(0.02 * k)
    passive.set_strain_at_one_norm_force(0.6 + 0.02 * k)
    tendon = osim.TendonForceLengthCurve()
    tendon.set_strain_at_one_norm_force(0.04 + 0.005 * k)
    return active, velocity, passive, tendon


def make_muscle(kind: str, k: int, name: str, spec):
    """Muscle ``k`` of :data:`MUSCLES` as an OpenSim ``kind``, with non-default properties:
    Millard2012 curves (:func:`curves`), Thelen2003's KshapeActive, Af, Flen and
    FmaxTendonStrain, DeGrooteFregly2016's active_force_width_scale, passive strain and fiber
    damping."""
    fmax, l_opt, pennation, rigid, damping = spec[4:]
    muscle = getattr(osim, kind)()
    muscle.setName(name)
    muscle.setMaxIsometricForce(fmax)
    muscle.setOptimalFiberLength(l_opt)
    muscle.setTendonSlackLength(0.2)
    muscle.setPennationAngleAtOptimalFiberLength(pennation)
    if kind == "Millard2012EquilibriumMuscle":
        active, velocity, passive, tendon = curves(k)
        muscle.setActiveForceLengthCurve(active)
        muscle.setForceVelocityCurve(velocity)
        muscle.setFiberForceLengthCurve(passive)
        muscle.setTendonForceLengthCurve(tendon)
        muscle.setFiberDamping(damping)
    elif kind == "Thelen2003Muscle":
        muscle.set_KshapeActive(0.4 + 0.03 * k)
        muscle.set_Af(0.3)
        muscle.set_Flen(1.5 + 0.05 * k)
        muscle.set_FmaxTendonStrain(0.05)
    else:
        muscle.set_active_force_width_scale(1.2 + 0.1 * k)
        muscle.set_passive_fiber_strain_at_one_norm_force(0.5)
        muscle.set_fiber_damping(damping)
    if kind != "Thelen2003Muscle":  # OpenSim: "not currently implemented" for Thelen
        muscle.set_ignore_tendon_compliance(rigid)
    if name == "hamstr":
        if kind != "DeGrooteFregly2016Muscle":
            muscle.set_minimum_activation(0.02)
        muscle.setMinControl(0.05)
    if name == "iliacus":
        muscle.setMaxControl(0.8)
    return muscle


def build_leg(path, kinds=None):
    """The model of the module docstring, printed to ``path``; ``kinds`` {muscle: OpenSim
    class} replaces Millard2012EquilibriumMuscle for some muscles."""
    kinds = kinds or {}
    model = osim.Model()
    model.setName("leg")
    bodies = {"pelvis": 10.0, "thigh": 8.0, "shank": 3.5, "foot": 1.0, "patella": 0.1}
    for name, mass in bodies.items():
        com = osim.Vec3(0, -0.18, 0) if name in ("thigh", "shank") else osim.Vec3(0)
        model.addBody(osim.Body(name, mass, com, osim.Inertia(0.1 * mass, 0.02 * mass, 0.1 * mass)))
    body = model.getBodySet().get
    model.addJoint(
        osim.WeldJoint(
            "ground_pelvis", model.getGround(), osim.Vec3(0, 1, 0), osim.Vec3(0),
            body("pelvis"), osim.Vec3(0), osim.Vec3(0),
        )
    )  # fmt: skip
    pins = (
        ("hip", "pelvis", (0, 0, 0), "thigh", "hip_flexion"),
        ("knee", "thigh", (0, -0.4, 0), "shank", "knee_angle"),
        ("ankle", "shank", (0, -0.4, 0), "foot", "ankle_angle"),
        ("patellar", "thigh", (0.05, -0.38, 0), "patella", "patella_angle"),
    )
    for name, parent, offset, child, coordinate in pins:
        joint = osim.PinJoint(
            name, body(parent), osim.Vec3(*offset), osim.Vec3(0), body(child), osim.Vec3(0),
            osim.Vec3(0),
        )  # fmt: skip
        joint.updCoordinate().setName(coordinate)
        model.addJoint(joint)
    coordinates = model.getCoordinateSet()
    coordinates.get("hip_flexion").setRangeMin(-2.0)
    coordinates.get("knee_angle").setRangeMin(-2.5)
    coordinates.get("ankle_angle").setDefaultLocked(True)
    coupler = osim.CoordinateCouplerConstraint()
    coupler.setName("patella_follows_knee")
    coupler.setIndependentCoordinateNames(osim.ArrayStr("knee_angle", 1))
    coupler.setDependentCoordinateName("patella_angle")
    coupler.setFunction(osim.LinearFunction(0.8, 0.0))
    model.addConstraint(coupler)
    ankle_actuator = osim.CoordinateActuator("ankle_angle")
    ankle_actuator.setName("ankle_motor")
    ankle_actuator.setOptimalForce(50.0)
    model.addForce(ankle_actuator)
    for k, (name, spec) in enumerate(MUSCLES.items()):
        origin_body, origin, insertion_body, insertion = spec[:4]
        muscle = make_muscle(kinds.get(name, "Millard2012EquilibriumMuscle"), k, name, spec)
        muscle.addNewPathPoint(f"{name}_o", body(origin_body), osim.Vec3(*origin))
        muscle.addNewPathPoint(f"{name}_i", body(insertion_body), osim.Vec3(*insertion))
        model.addForce(muscle)
    model.finalizeConnections()
    state = model.initSystem()
    # Tendon slack lengths: the fiber at 0.95 l_opt (along the tendon) in the middle pose.
    coordinates.get("hip_flexion").setValue(state, 0.35, False)
    coordinates.get("knee_angle").setValue(state, -0.6, False)
    model.assemble(state)
    model.realizePosition(state)
    muscles = model.getMuscles()
    for name, spec in MUSCLES.items():
        l_opt, pennation = spec[5], spec[6]
        along = 0.95 * l_opt * np.cos(pennation)
        muscles.get(name).setTendonSlackLength(muscles.get(name).getLength(state) - along)
    model.finalizeFromProperties()
    model.printToXML(str(path))
    return path


def leg_motion(model, time):
    """Hip and knee swinging (degrees), the locked ankle's column moving, no patella column."""
    wave = np.sin(2 * np.pi * time / 0.8)
    labels = ("hip_flexion", "knee_angle", "ankle_angle")
    data = np.stack([20 + 25 * wave, -35 - 30 * np.cos(2 * np.pi * time / 0.8), 10 * wave], 1)
    return TimeSeriesTable(time, labels, data, "swing", in_degrees=True)


def solve_leg(tmp_path, kinds=None):
    """The leg through OpenSim's StaticOptimization and histact's; checks the activations
    (RMSE <= 0.002, max <= 0.005; 0.01 for the ankle-only muscle) and each muscle's
    capacity (OpenSim's force over its activation, within 1e-6 relative where the
    activation exceeds 0.001); returns (histact's result, OpenSim's activations)."""
    model_path = build_leg(tmp_path / "leg.osim", kinds)
    model = load_model(model_path)
    time = np.linspace(0.0, 0.6, 16)
    motion = tmp_path / "swing.mot"
    write_sto(motion, leg_motion(model, time))
    reserves = oracle.write_reserves(tmp_path / "reserves.xml", model)
    out = tmp_path / "opensim"
    theirs = oracle.run_opensim_so(out, model_path, motion, None, reserves, 0.0, 0.6)
    result, _ = static_optimization_for_trial(
        model, read_sto(motion), None, None, reserves=read_reserves(reserves, model)
    )
    assert set(result.status) == {"optimal"}
    oracle.check_moment_balance(result)
    expected = oracle.opensim_activations(theirs, result.time, model.muscle_names)
    # tibant moves no free coordinate: its optimum is its lower bound, which OpenSim's
    # interior point approaches only to its tolerance (measured 0.003-0.007 above it).
    acting = [k for k, name in enumerate(model.muscle_names) if name != "tibant"]
    rmse, worst = oracle.compare(result.activation[:, acting], expected[:, acting])
    assert rmse <= 0.002 and worst <= 0.005, (rmse, worst)
    assert np.abs(result.activation - expected).max() <= 0.01
    forces = oracle.opensim_forces(out, result.time, model.muscle_names)
    capacity = result.table.f_lv * result.table.cos_alpha
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.abs(capacity - forces / expected) / np.maximum(np.abs(capacity), 1.0)
    # OpenSim's files carry 8 decimals: the ratio means something where activations do not
    # round to a few digits.
    assert relative[expected > 1e-3].max() <= 1e-6, relative.max(axis=0)
    return result, expected


def test_millard_muscles_of_every_kind_match_opensim(tmp_path):
    """Six Millard2012 muscles (module docstring). Measured: RMSE 0.0008, max 0.0031 over all
    six (OpenSim's interior point leaves muscles at their lower bound 0.01 up to 0.013; with
    the inverse dynamics' accelerations instead of StaticOptimization's own targets, the
    first and last frames were off by up to 0.33, RMSE 0.051); capacities within 5e-7. The
    hamstring stays at or above its min_control 0.05, iliacus within its max_control 0.8,
    the ankle-only muscle at its lower bound (it moves no free coordinate), the ankle
    actuator is ignored, and the patella's missing column gives it zero speed, as in
    OpenSim."""
    result, _ = solve_leg(tmp_path)
    names = list(result.table.muscles)
    hamstring = result.activation[:, names.index("hamstr")]
    assert hamstring.min() >= 0.05 - 1e-12
    assert result.activation[:, names.index("iliacus")].max() <= 0.8 + 1e-12
    np.testing.assert_allclose(result.activation[:, names.index("tibant")], 0.01)
    assert result.coordinates == ("hip_flexion", "knee_angle")
    report = result.report
    assert [a["name"] for a in report["ignored_actuators"]] == ["ankle_motor"]
    assert report["assembly"]["dependent_speeds_zero_no_column"] == ["patella_angle"]
    assert set(report["assembly"]["changed_by_assembly_max_abs"]) == {"ankle_angle"}


def test_thelen_and_degroote_muscles_in_the_same_leg_match_opensim(tmp_path):
    """The same leg with Thelen2003 (non-default KshapeActive, Af, Flen, FmaxTendonStrain)
    and DeGrooteFregly2016 muscles (active_force_width_scale, passive strain, fiber damping;
    OpenSim's capacity along the fiber, not the tendon) beside two Millard2012 ones.
    Measured (muscles that move a free coordinate): RMSE 0.0003, max 0.0017; the DeGroote
    ankle-only muscle at its min_control 0 (OpenSim: 0.004-0.007)."""
    thelen, degroote = "Thelen2003Muscle", "DeGrooteFregly2016Muscle"
    kinds = {"glutmax": thelen, "gastroc": thelen, "rectfem": degroote, "tibant": degroote}
    result, _ = solve_leg(tmp_path, kinds)
    names = list(result.table.muscles)
    np.testing.assert_allclose(result.activation[:, names.index("tibant")], 0.0, atol=1e-12)
    assert result.activation[:, names.index("hamstr")].min() >= 0.05 - 1e-12


def one_millard_file(tmp_path, **properties) -> str:
    """A one-muscle model written by OpenSim, then given ``properties`` in the file itself
    (OpenSim's setters refuse the invalid ones)."""
    model = osim.Model()
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(1))
    model.addBody(body)
    model.addJoint(
        osim.SliderJoint(
            "j", model.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0), osim.Vec3(0)
        )
    )
    kind = properties.pop("kind", "Millard2012EquilibriumMuscle")
    muscle = getattr(osim, kind)()
    muscle.setName("m")
    muscle.addNewPathPoint("o", model.getGround(), osim.Vec3(0))
    muscle.addNewPathPoint("i", body, osim.Vec3(0))
    model.addForce(muscle)
    model.finalizeConnections()
    path = tmp_path / "one.osim"
    model.printToXML(str(path))
    text = path.read_text()
    for name, value in properties.items():
        element = f"<{name}>{value}</{name}>"
        if f"<{name}>" in text:
            start = text.index(f"<{name}>")
            text = text[:start] + element + text[text.index(f"</{name}>", start) + len(name) + 3 :]
        else:
            text = text.replace(f'<{kind} name="m">', f'<{kind} name="m">{element}', 1)
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(
    ("properties", "message"),
    [
        ({"minimum_activation": 0.05}, "min_control 0.01 is below minimum_activation 0.05"),
        (
            {"minimum_activation": 0.05, "ignore_tendon_compliance": "true"},
            "min_control 0.01 is below minimum_activation 0.05",
        ),
        (
            {"minimum_activation": 0.0, "min_control": 0.0, "fiber_damping": 0.0},
            "minimum_activation 0 is below 0.01",
        ),
        ({"minimum_activation": -0.1, "min_control": 0.0}, "minimum_activation -0.1 is below 0"),
        ({"minimum_activation": 1.5, "min_control": 1.5}, "minimum_activation 1.5 is not below 1"),
        (
            {"kind": "Thelen2003Muscle", "minimum_activation": 0.0, "min_control": 0.0},
            "minimum_activation 0 is below 0.01",
        ),
        (
            {"kind": "Thelen2003Muscle", "ignore_tendon_compliance": "true"},
            "ignore_tendon_compliance is true",
        ),
    ],
)
def test_activation_limits_opensim_refuses_are_refused(tmp_path, properties, message):
    """OpenSim 4.6 will not initialise these muscles (``extendFinalizeFromProperties``); SO
    refuses them too, naming the muscle and the rule."""
    path = one_millard_file(tmp_path, **properties)
    with pytest.raises(RuntimeError, match=r"invalid property value|not currently implemented"):
        osim.Model(path).initSystem()
    with pytest.raises(HistactError, match=message):
        muscle_control_limits(load_model(path))


def test_activation_limits_opensim_accepts_are_its_min_and_max_control(tmp_path):
    """A damped Millard muscle with minimum_activation 0 and min_control 0, max_control 0.7:
    OpenSim's getMinControl/getMaxControl, which StaticOptimization uses as bounds."""
    path = one_millard_file(tmp_path, minimum_activation=0.0, min_control=0.0, max_control=0.7)
    opensim_model = osim.Model(path)
    muscle = opensim_model.getMuscles().get(0)
    lower, upper = muscle_control_limits(load_model(path))
    assert (lower[0], upper[0]) == (muscle.getMinControl(), muscle.getMaxControl()) == (0.0, 0.7)
