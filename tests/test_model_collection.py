"""Every model in ../shared/reference/models, OpenSim 3.x documents included, against OpenSim 4.6:
muscle-tendon lengths and moment arms about every coordinate at random poses.

The issue asks for 1e-5 m (lengths) and 1e-4 m (moment arms); the tests ask for 1e-9 m and
1e-8 m. Measured: Rajagopal2016 4e-15 m, PushUpToesOnGroundWithMuscles 3e-10 m (OpenSim's
``projectU`` tolerance is 1e-10), CoupledCoordinatesMPPsMomentArmTest 1.3e-9 m on moment arms
up to 11 m (a coupling vector divided by a small component).

* Rajagopal2016 keeps its locked coordinates locked in OpenSim (their values stay at the
  defaults: OpenSim refuses to set a locked coordinate) and its patella couplers; its
  gastrocnemius has moment arms of up to 0.3 mm about hip and pelvis coordinates it does not
  span, which OpenSim reports too: the path wraps over two cylinders (on the tibia, then on the
  femur) and the second pass moves a tangent point of the first, so the unit tension's segment
  directions (cached ground positions) no longer join its points of application (current
  locations) and the force system has a net moment (see
  :func:`histact.model.paths._open_force_systems`). The couplers play no part in it.
* PushUpToesOnGroundWithMuscles (4 PointConstraints, 100 Schutte1993Muscle_Deprecated) is
  compared at poses OpenSim assembles (away from them OpenSim's ``projectU`` fails);
  CoupledCoordinatesMPPsMomentArmTest (a WeldConstraint and two couplers that leave one degree
  of freedom, which OpenSim cannot assemble) at unassembled poses.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from histact.io.opensim_xml import parse_file
from histact.model import complete_coordinates, load_model
from histact.model.paths import muscle_paths

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("off")

MODELS = (
    "Rajagopal2016",
    "arm26",
    "gait10dof18musc",
    "gait2354",
    "v3/CoupledCoordinatesMPPsMomentArmTest",
    "v3/PushUpToesOnGroundWithMuscles",
)
ASSEMBLED = {"v3/PushUpToesOnGroundWithMuscles"}
POSES = {"Rajagopal2016": 5}  # seed 0, 5 poses: the double-wrap net moment occurs
LENGTH_TOLERANCE = 1e-9  # m
ARM_TOLERANCE = 1e-8  # m (and m/m), plus 1e-8 relative


def test_every_reference_model_is_covered(reference_dir):
    found = {
        str(path.relative_to(reference_dir / "models").with_suffix(""))
        for path in (reference_dir / "models").rglob("*.osim")
    }
    assert found == set(MODELS)


def restore_opensim_defaults(path) -> None:
    """Undo what loading ``path`` did to OpenSim's process-wide default objects: OpenSim
    registers every object of a ``<defaults>`` block as the default of its class for the rest
    of the process (``Object::registerType``), so that a later file's PointActuator without
    ``force_is_global`` would read Rajagopal2016's ``true``. Fresh instances are registered
    again."""
    block = parse_file(path).root.find("Model/defaults")
    for element in [] if block is None else list(block):
        if hasattr(osim, element.tag):
            osim.OpenSimObject.registerType(getattr(osim, element.tag)())


def _poses(model, opensim_model, state, coordinates, name):
    rng = np.random.default_rng(0)
    low, high = model.ranges[~model.dependent].T
    low, high = np.maximum(low, -3.0), np.minimum(high, 3.0)
    Q = complete_coordinates(model, rng.uniform(low, high, (POSES.get(name, 3), low.size)))
    locked = np.array([c.locked for c in model.coordinates])
    Q[:, locked] = model.default_values[locked]
    if name in ASSEMBLED:
        for f in range(len(Q)):
            for coordinate, value in zip(coordinates, Q[f], strict=True):
                coordinate.setValue(state, float(value), False)
            opensim_model.assemble(state)
            Q[f] = [coordinate.getValue(state) for coordinate in coordinates]
        errors = state.getQErr()
        assert max(abs(errors.get(i)) for i in range(errors.size())) < 1e-10
    return Q


@pytest.fixture(scope="module", params=MODELS)
def compared(request, reference_dir):
    """(name, model, Q, ours, OpenSim's lengths, OpenSim's moment arms about every coordinate)."""
    name = request.param
    path = reference_dir / "models" / f"{name}.osim"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the loop-constraint note
        model = load_model(path)
    opensim_model = osim.Model(str(path))
    restore_opensim_defaults(path)
    state = opensim_model.initSystem()
    coordinate_set = opensim_model.getCoordinateSet()
    assert [coordinate_set.get(i).getName() for i in range(coordinate_set.getSize())] == list(
        model.coordinate_names
    )
    coordinates = [coordinate_set.get(n) for n in model.coordinate_names]
    if name != "Rajagopal2016":  # Rajagopal2016 stays as published: subtalar, mtp locked
        for coordinate in coordinates:
            coordinate.setLocked(state, False)
    Q = _poses(model, opensim_model, state, coordinates, name)
    ours = muscle_paths(model, Q)
    muscles = [opensim_model.getMuscles().get(n) for n in model.muscle_names]
    length = np.zeros(ours.length.shape)
    arms = np.zeros(ours.moment_arms.shape)
    for f, pose in enumerate(Q):
        for coordinate, value in zip(coordinates, pose, strict=True):
            if not coordinate.getLocked(state):
                coordinate.setValue(state, float(value), False)
        opensim_model.realizePosition(state)
        for m, muscle in enumerate(muscles):
            length[f, m] = muscle.getLength(state)
            for k, coordinate in enumerate(coordinates):
                arms[f, m, k] = muscle.computeMomentArm(state, coordinate)
    return name, model, Q, ours, length, arms


def test_lengths_equal_opensims(compared):
    _, model, _, ours, length, _ = compared
    assert ours.muscles == model.muscle_names and length.shape[1] > 0
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=LENGTH_TOLERANCE)


def test_moment_arms_about_every_coordinate_equal_opensims(compared):
    name, model, _, ours, _, arms = compared
    assert np.abs(arms).max() > 0.02
    np.testing.assert_allclose(ours.moment_arms, arms, rtol=1e-8, atol=ARM_TOLERANCE)
    if name == "Rajagopal2016":
        # OpenSim's moment arms about coordinates a muscle does not span: reproduced
        uncrossed = np.broadcast_to(~ours.crossed, arms.shape)
        assert 1e-4 < np.abs(arms[uncrossed]).max() < 1e-3
        hip = model.coordinate_index("hip_flexion_l")
        gastrocnemius = model.muscle_names.index("gasmed_l")
        assert not ours.crossed[gastrocnemius, hip]
        assert np.abs(arms[:, gastrocnemius, hip]).max() > 1e-4
    if name == "v3/CoupledCoordinatesMPPsMomentArmTest":
        # the vastus spans the two knees only; through the weld it has moment arms about the
        # foot's translations too (and the couplers give it one about foot_angle)
        for coordinate in ("foot_angle", "foot_x", "foot_y"):
            assert np.abs(arms[:, 0, model.coordinate_index(coordinate)]).max() > 0.01
