"""Fibre states behind an elastic tendon that carries a known force, against OpenSim 4.6.

The one-muscle slider models of ``test_muscle_force``: OpenSim's equilibrium
(``Model.equilibrateMuscles``) at a random activation and length gives a tendon force and a
fibre length; :func:`elastic_tendon_forces` given that force must give that fibre length.
"""

from __future__ import annotations

import dataclasses
import zlib

import numpy as np
import opensim as osim
import pytest
from test_muscle_force import one_muscle_model, random_properties

from histact.algorithms.elastic_tendon import (
    degroote_tendon_force,
    degroote_tendon_length,
    elastic_tendon_forces,
    tendon_force_length_curve,
    tendon_length_curve,
    tendon_lengths,
)
from histact.algorithms.muscle_force import rigid_tendon_forces
from histact.errors import HistactError
from histact.model import load_model
from histact.model.model import TendonForceLengthCurve


@pytest.mark.parametrize(
    "properties",
    [(0.049, None, None, None), (0.033, None, None, None), (0.1, 20.0, 0.5, 0.8)],
    ids=["default", "gait-strain", "explicit"],
)
def test_millard_tendon_curve_and_its_inverse_equal_opensim(properties):
    strain, stiffness, toe, curviness = properties
    if stiffness is None:
        reference = osim.TendonForceLengthCurve(strain, 1.375 / strain, 2.0 / 3.0, 0.5)
    else:
        reference = osim.TendonForceLengthCurve(strain, stiffness, toe, curviness)
    ours = TendonForceLengthCurve(strain, stiffness, toe, curviness)
    x = np.linspace(0.98, 1.0 + 2.5 * strain, 401)
    expected = np.array([reference.calcValue(float(v)) for v in x])
    assert np.abs(tendon_force_length_curve(ours)(x) - expected).max() < 1e-12
    stretched = x > 1.0 + 1e-3 * strain  # where the force tells the length
    back = tendon_length_curve(ours)(expected[stretched])
    assert np.abs(back - x[stretched]).max() < 1e-12
    assert np.all(tendon_length_curve(ours)(np.array([-1.0, 0.0])) == 1.0)


@pytest.mark.parametrize("strain", [0.049, 0.033, 0.08])
def test_degroote_tendon_curve_and_its_inverse_equal_opensim(strain):
    muscle = osim.DeGrooteFregly2016Muscle()
    muscle.set_tendon_strain_at_one_norm_force(strain)
    muscle.finalizeFromProperties()
    lengths = np.linspace(1.0, 1.0 + 2 * strain, 40)
    forces = np.linspace(0.0, 1.8, 40)
    expected_f = np.array([muscle.calcTendonForceMultiplier(float(v)) for v in lengths])
    expected_l = np.array([muscle.calcTendonForceLengthInverseCurve(float(v)) for v in forces])
    assert np.abs(degroote_tendon_force(lengths, strain) - expected_f).max() < 1e-12
    assert np.abs(degroote_tendon_length(forces, strain) - expected_l).max() < 1e-12


EQUILIBRIUM_CASES = [
    ("Thelen2003Muscle", {}),
    ("Thelen2003Muscle", {"FmaxTendonStrain": 0.1}),
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.1}),
    ("Millard2012EquilibriumMuscle", {"fiber_damping": 0.0}),
    ("DeGrooteFregly2016Muscle", {}),
    ("DeGrooteFregly2016Muscle", {"tendon_strain_at_one_norm_force": 0.1}),
]


@pytest.mark.parametrize(("kind", "extra"), EQUILIBRIUM_CASES, ids=lambda v: str(v))
def test_fiber_length_at_the_tendon_force_equals_opensim_equilibrium(kind, extra, tmp_path):
    rng = np.random.default_rng(zlib.crc32(repr((kind, extra)).encode()))  # per case, every run
    properties = {**random_properties(rng, pennated=True), **extra}
    properties["tendon_slack_length"] = properties["optimal_fiber_length"] * rng.uniform(1.5, 4)
    model, state, coordinate = one_muscle_model(kind, properties)
    muscle = model.getMuscles().get(0)
    rows = []
    for _ in range(12):
        coordinate.setValue(
            state,
            properties["tendon_slack_length"]
            + properties["optimal_fiber_length"] * rng.uniform(0.7, 1.3),
        )
        coordinate.setSpeedValue(state, 0.0)
        muscle.setActivation(state, rng.uniform(0.05, 1.0))
        model.equilibrateMuscles(state)
        model.realizeDynamics(state)
        rows.append(
            (
                muscle.getLength(state),
                muscle.getTendonForce(state),
                muscle.getFiberLength(state),
                muscle.getPennationAngle(state),
            )
        )
    length, force, fiber, angle = (np.array(c) for c in zip(*rows, strict=True))
    assert force.min() > 0.05 * properties["max_isometric_force"]  # the tendon is stretched
    model.printToXML(str(tmp_path / "one.osim"))
    muscles = load_model(tmp_path / "one.osim").muscles
    states = elastic_tendon_forces(
        muscles, np.arange(12.0), length[:, None], np.zeros((12, 1)), force[:, None]
    )
    l_opt = properties["optimal_fiber_length"]
    assert np.abs(states.fiber_length[:, 0] - fiber).max() / l_opt < 1e-9
    assert np.abs(states.pennation_angle[:, 0] - angle).max() < 1e-9
    rigid = rigid_tendon_forces(muscles, length[:, None], np.zeros((12, 1)))
    assert np.all(states.fiber_length < rigid.fiber_length)  # the tendon took up some path


def test_fibre_velocity_is_the_path_s_minus_the_tendon_s(tmp_path):
    """An isometric path with a rising then falling force: the fibre shortens while the tendon
    stretches, then lengthens back, and its velocity is the derivative of its length along
    the tendon over cos α; a muscle that ignores tendon compliance keeps its rigid states."""
    rng = np.random.default_rng(11)
    properties = {**random_properties(rng, pennated=True), "FmaxTendonStrain": 0.05}
    model, _, _ = one_muscle_model("Thelen2003Muscle", properties)
    model.printToXML(str(tmp_path / "one.osim"))
    muscles = load_model(tmp_path / "one.osim").muscles
    time = np.linspace(0.0, 1.0, 2001)
    f0 = properties["max_isometric_force"]
    force = (0.1 + 0.6 * np.sin(np.pi * time) ** 2)[:, None] * f0
    length = np.full((time.size, 1), properties["tendon_slack_length"] + 1.05 * properties[
        "optimal_fiber_length"])  # fmt: skip
    states = elastic_tendon_forces(muscles, time, length, np.zeros_like(length), force)
    v = states.fiber_velocity[:, 0]
    assert v[(time > 0.05) & (time < 0.45)].max() < 0 < v[(time > 0.55) & (time < 0.95)].min()
    along = states.fiber_length[:, 0] * np.cos(states.pennation_angle[:, 0])
    expected = np.gradient(along, time) * np.cos(states.pennation_angle[:, 0])
    inner = slice(5, -5)
    assert np.abs(v[inner] - expected[inner]).max() < 1e-3 * np.abs(v).max()  # (toe kink)
    # the fibre's work over the cycle is that of the tendon's stretch given back: about zero
    work = np.trapezoid(force[:, 0] * v, time)
    assert abs(work) < 1e-3 * np.trapezoid(force[:, 0] * np.abs(v), time)

    rigid_muscle = [dataclasses.replace(m, ignore_tendon_compliance=True) for m in muscles]
    assert np.all(tendon_lengths(rigid_muscle, force) == properties["tendon_slack_length"])


def test_a_partly_given_millard_tendon_curve_is_refused(tmp_path):
    with pytest.raises(ValueError, match="all be set or all be empty"):
        tendon_force_length_curve(TendonForceLengthCurve(0.05, 30.0, None, None))
    model, _, _ = one_muscle_model("Millard2012EquilibriumMuscle", {"fiber_damping": 0.1})
    model.printToXML(str(tmp_path / "one.osim"))
    (muscle,) = load_model(tmp_path / "one.osim").muscles
    curve = TendonForceLengthCurve(0.05, 30.0, None, None)
    muscle = dataclasses.replace(
        muscle,
        parameters=dataclasses.replace(muscle.parameters, tendon_force_length_curve=curve),
    )
    with pytest.raises(HistactError, match="m: TendonForceLengthCurve") as error:
        tendon_lengths([muscle], np.ones((3, 1)), source="one.osim")
    assert error.value.source == "one.osim"
