"""--loads auto on ground-reaction files with OpenSim's own column names: the plates found,
assigned and applied exactly as with the reference file's names (walk_grf.mot)."""

from __future__ import annotations

import numpy as np
import pytest

from histact.algorithms.inverse_dynamics import (
    assign_plates_to_feet,
    coordinates_for_trial,
    find_plates,
)
from histact.io.sto import read_sto
from histact.model.osim import load_model
from histact.tables import TimeSeriesTable

# walk_grf.mot's plates (ground_*, 1_ground_*) renamed as other OpenSim files name them.
LAYOUTS = {
    "moco": lambda label: (
        label.replace("1_ground_force_", "ground_force_l_")
        .replace("1_ground_torque_", "ground_torque_l_")
        .replace("ground_force_v", "ground_force_r_v")
        .replace("ground_force_p", "ground_force_r_p")
        .replace("ground_torque_x", "ground_torque_r_x")
        .replace("ground_torque_y", "ground_torque_r_y")
        .replace("ground_torque_z", "ground_torque_r_z")
    ),
    "sided": lambda label: ("l_" + label[2:]) if label.startswith("1_") else "r_" + label,
    "numbered": lambda label: label if label.startswith("1_") else "2_" + label,
}


@pytest.fixture(scope="module")
def walking(reference_dir):
    folder = reference_dir / "gait10dof18musc"
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    ik = read_sto(folder / "walk_ik.mot")
    grf = read_sto(folder / "walk_grf.mot")
    keep = grf.time <= 0.6  # lean: the first steps only
    grf = TimeSeriesTable(time=grf.time[keep], labels=grf.labels, data=grf.data[keep])
    within = ik.time <= 0.6
    q = coordinates_for_trial(model, ik)[within]
    return model, q, ik.time[within], grf


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_opensim_column_names_give_the_same_assignment(walking, layout):
    model, q, time, grf = walking
    rename = LAYOUTS[layout]
    renamed = TimeSeriesTable(
        time=grf.time, labels=tuple(rename(label) for label in grf.labels), data=grf.data
    )
    assert len(set(renamed.labels)) == len(renamed.labels)
    plates = find_plates(renamed)
    assert len(plates) == 2 and all(p.point_identifier and p.torque_identifier for p in plates)
    reference = assign_plates_to_feet(model, q, time, grf)
    ours = assign_plates_to_feet(model, q, time, renamed)
    assert [s.body for s in ours.stances] == [s.body for s in reference.stances]
    assert {s.body for s in reference.stances} == {"calcn_r", "calcn_l"}
    np.testing.assert_array_equal(ours.table.data, reference.table.data)


def test_moco_names_are_read_as_their_plates(walking):
    *_, grf = walking
    renamed = [LAYOUTS["moco"](label) for label in grf.labels]
    assert "ground_force_r_vx" in renamed and "ground_torque_l_z" in renamed
    table = TimeSeriesTable(time=grf.time, labels=tuple(renamed), data=grf.data)
    right, left = find_plates(table)
    found = (right.name, right.force_identifier, right.point_identifier, right.torque_identifier)
    assert found == ("ground_r", "ground_force_r_v", "ground_force_r_p", "ground_torque_r_")
    assert left.name == "ground_l" and left.torque_identifier == "ground_torque_l_"
