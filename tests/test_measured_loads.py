"""Measured non-plate loads: from analog channels (a spec) to ExternalForces with data
columns; histact's inverse dynamics with them against OpenSim's InverseDynamicsTool given the
same ExternalLoads; import of a C3D with a load cell; plates left to assign kept apart."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from c3d_builder import SUBFRAMES, PlateSpec, stance_wrench, type2_channels, write_c3d
from test_inverse_dynamics import errors_against, opensim_id_tool, run_cli

from histact.errors import HistactError
from histact.frames import LAB
from histact.io.external_loads import (
    PLACEHOLDER_BODY,
    read_external_loads,
    write_external_loads,
)
from histact.io.sto import read_sto, write_sto
from histact.measured_loads import measured_load_data, read_measured_loads
from histact.tables import TimeSeriesTable

SPEC = """
[[load]]
name = "strap"
channels = ["LoadCell"]
scale = 250.0
offset = 0.02
direction = [0, -2, 0]
frame = "body"
body = "tibia_r"
point = [0.02, -0.30, 0.01]

[[load]]
name = "weight"
channels = ["Wx", "Wy", "Wz"]
frame = "lab"
body = "torso"
point = [0.0, 0.30, 0.10]
"""


def _channels(time):
    """The two loads' analog channels at ``time``: a load cell in V, a 3-axis cell in N."""
    cell = 0.02 + (120.0 + 60.0 * np.sin(2 * np.pi * 1.3 * time)) / 250.0  # V
    weight = np.column_stack(
        [15 * np.sin(2 * np.pi * time), -80.0 + 10 * np.cos(3 * time), 5 * np.cos(time)]
    )
    return ["LoadCell", "Wx", "Wy", "Wz"], np.column_stack([cell, weight])


def test_spec_gives_columns_and_external_forces(tmp_path):
    spec = tmp_path / "loads.toml"
    spec.write_text(SPEC, encoding="utf-8")
    strap, weight = read_measured_loads(spec)
    assert strap.frame == "body" and weight.channels == ("Wx", "Wy", "Wz")
    time = np.linspace(0, 1, 11)
    labels, analog = _channels(time)
    names, data = measured_load_data((strap, weight), labels, analog, LAB)
    assert names == strap.labels + weight.labels
    expected = 250.0 * (analog[:, 0] - 0.02)
    np.testing.assert_allclose(data[:, :3], expected[:, None] * [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(data[:, 3:6], np.tile([0.02, -0.30, 0.01], (11, 1)))
    np.testing.assert_allclose(data[:, 6:9], analog[:, 1:])
    force = strap.external_force()
    assert (force.applied_to_body, force.force_expressed_in_body) == ("tibia_r", "tibia_r")
    assert force.point_expressed_in_body == "tibia_r" and force.torque_identifier == ""
    assert weight.external_force().force_expressed_in_body == "ground"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[load]]\nname = "a"\nbody = "b"\nchannels = ["x"]\n', "nonzero direction"),
        ('[[load]]\nname = "a"\nbody = "b"\nchannels = ["x", "y"]\n', "1 channel"),
        ('[[load]]\nname = "a"\nchannels = ["x"]\n', "missing body"),
        ('[[load]]\nname = "a"\nbody = "b"\nchannels = ["x"]\ncolour = 1\n', "unknown key"),
        ("x = 1\n", "no \\[\\[load\\]\\] entries"),
    ],
)
def test_bad_specs_name_the_file(tmp_path, text, message):
    spec = tmp_path / "bad.toml"
    spec.write_text(text, encoding="utf-8")
    with pytest.raises(HistactError, match=message) as caught:
        read_measured_loads(spec)
    assert caught.value.source == str(spec)


def _walking_with_loads(reference_dir, tmp_path, spec_path=None):
    """OpenSim's walking trial, its GRF file with the two measured loads' columns beside the
    plates', and ExternalLoads: the reference's two plates plus the two loads."""
    folder = reference_dir / "gait10dof18musc"
    grf = read_sto(folder / "walk_grf.mot")
    spec = tmp_path / "loads.toml"
    spec.write_text(SPEC, encoding="utf-8")
    measured = read_measured_loads(spec)
    labels, analog = _channels(grf.time)
    names, data = measured_load_data(measured, labels, analog, LAB)
    combined = TimeSeriesTable(
        time=grf.time, labels=grf.labels + names, data=np.hstack([grf.data, data]), name="grf"
    )
    mot = tmp_path / "grf_measured.mot"
    write_sto(mot, combined, version=1)
    plates = read_external_loads(folder / "walk_grf.xml")
    loads = dataclasses.replace(
        plates,
        datafile=str(mot),
        forces=plates.forces + tuple(load.external_force() for load in measured),
    )
    xml = tmp_path / "grf_measured.xml"
    write_external_loads(xml, loads)
    return reference_dir / "models" / "gait10dof18musc.osim", folder / "walk_ik.mot", mot, xml


def test_id_with_measured_loads_equals_opensims_inverse_dynamics_tool(reference_dir, tmp_path):
    model, coordinates, mot, xml = _walking_with_loads(reference_dir, tmp_path)
    theirs = opensim_id_tool(model, coordinates, xml, tmp_path, None)
    common = ["--model", model, "--coordinates", coordinates, "--grf", mot]
    assert run_cli(*common, "--loads", xml, "--out", tmp_path / "ours.sto") == 0
    ours = read_sto(tmp_path / "ours.sto")
    errors = errors_against(ours, theirs)
    assert max(errors.values()) < 1e-8, errors  # measured: 2e-10 of the peak
    # the loads matter: without them the knee and the pelvis residuals change by far more
    plates_only = reference_dir / "gait10dof18musc" / "walk_grf.xml"
    assert run_cli(*common, "--loads", plates_only, "--out", tmp_path / "plates.sto") == 0
    plates = read_sto(tmp_path / "plates.sto")
    for label in ("knee_angle_r_moment", "pelvis_ty_force"):
        change = np.abs(plates.column(label) - ours.column(label)).max()
        assert change > 0.05 * np.abs(ours.column(label)).max(), label


def test_placeholder_plates_are_assigned_and_measured_loads_kept(reference_dir, tmp_path):
    """The loads as import writes them (plates on the placeholder body, measured loads on
    their own): histact id assigns the plates to the feet and applies the measured loads; the
    loads it writes run in OpenSim's tool and give the same forces."""
    model, coordinates, mot, xml = _walking_with_loads(reference_dir, tmp_path)
    loads = read_external_loads(xml)
    pending = dataclasses.replace(
        loads,
        forces=tuple(
            dataclasses.replace(f, applied_to_body=PLACEHOLDER_BODY) if f.name in
            ("Right_GRF", "Left_GRF") or f.applied_to_body.startswith("calcn") else f
            for f in loads.forces
        ),
    )  # fmt: skip
    assert sum(f.applied_to_body == PLACEHOLDER_BODY for f in pending.forces) == 2
    placeholder_xml = tmp_path / "pending.xml"
    write_external_loads(placeholder_xml, pending)
    common = ["--model", model, "--coordinates", coordinates, "--grf", mot]
    assert run_cli(*common, "--loads", xml, "--out", tmp_path / "given.sto") == 0
    assert run_cli(*common, "--loads", placeholder_xml, "--out", tmp_path / "assigned.sto") == 0
    given, assigned = read_sto(tmp_path / "given.sto"), read_sto(tmp_path / "assigned.sto")
    peak = np.abs(given.data).max(axis=0)
    assert np.all(np.abs(assigned.data - given.data).max(axis=0) <= 1e-9 * peak + 1e-9)
    record = json.loads((tmp_path / "assigned.sto.json").read_text(encoding="utf-8"))
    assert record["parameters"]["loads"] == "file, plates assigned to feet"
    written = read_external_loads(tmp_path / "assigned_loads.xml")
    assert {"strap", "weight"} <= {f.name for f in written.forces}
    theirs = opensim_id_tool(model, coordinates, tmp_path / "assigned_loads.xml", tmp_path, None)
    assert max(errors_against(assigned, theirs).values()) < 1e-8


def test_static_optimization_applies_the_measured_loads(reference_dir, tmp_path):
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
    from histact.algorithms.static_optimization import static_optimization_for_trial
    from histact.model.osim import load_model

    model_path, coordinates, mot, xml = _walking_with_loads(reference_dir, tmp_path)
    model = load_model(model_path)
    ik, grf, loads = read_sto(coordinates), read_sto(mot), read_external_loads(xml)
    window = (0.10, 0.12)
    _, dynamics = static_optimization_for_trial(model, ik, grf, loads, time_range=window)
    alone = generalized_forces_for_trial(model, ik, grf, loads, time_range=window)
    np.testing.assert_allclose(dynamics.forces, alone.forces, rtol=1e-12, atol=1e-9)
    assert {f.name for f in dynamics.loads.forces} >= {"strap", "weight"}


def test_import_writes_a_load_cell_as_columns_and_an_external_force(tmp_path):
    import opensim as osim

    from histact.cli import main

    frames = 12
    samples = frames * SUBFRAMES
    force, cop, free = stance_wrench(samples)
    corners = PlateSpec(2, np.zeros((1, 6)), []).corners_mm
    channels = type2_channels(corners, (0, 0, -40), force, cop, free)
    plate = PlateSpec(2, channels, ["N"] * 3 + ["Nmm"] * 3)
    time = np.arange(samples) / (100.0 * SUBFRAMES)
    labels, analog = _channels(time)
    path = write_c3d(tmp_path / "flywheel.c3d", [plate], frames=frames, extra_labels=labels,
                     extra_units=["V", "N", "N", "N"], extra_values=analog)  # fmt: skip
    spec = tmp_path / "loads.toml"
    spec.write_text(SPEC, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["import", str(path), "--out", str(out), "--measured-loads", str(spec)]) == 0
    grf = read_sto(out / "grf.mot")
    # the strap is body-fixed: as given; the weight is in the lab: turned to the model's Y-up
    np.testing.assert_allclose(
        grf.column("strap_load_vy"), -250.0 * (analog[:, 0] - 0.02), rtol=1e-6
    )
    np.testing.assert_allclose(grf.column("weight_load_vy"), analog[:, 3], rtol=1e-6)
    np.testing.assert_allclose(grf.column("weight_load_vz"), -analog[:, 2], rtol=1e-6)
    np.testing.assert_allclose(grf.column("weight_load_py"), 0.30)
    loads = osim.ExternalLoads(str(out / "grf.xml"), True)
    assert loads.getSize() == 3
    strap = loads.get("strap")
    assert strap.get_applied_to_body() == "tibia_r"
    assert strap.get_force_expressed_in_body() == "tibia_r"
    assert strap.get_point_identifier() == "strap_load_p"
    record = json.loads((out / "trial.json").read_text(encoding="utf-8"))
    assert [load["name"] for load in record["measured_loads"]] == ["strap", "weight"]
    with pytest.raises(HistactError, match="no analog channel Wx"):
        from histact.importer import import_trial
        from histact.io.c3d import read_c3d

        bad = dataclasses.replace(read_measured_loads(spec)[1], channels=("Wx", "Wq", "Wz"))
        import_trial(read_c3d(write_c3d(tmp_path / "plain.c3d", [plate], frames=frames)),
                     measured_loads=(bad,))  # fmt: skip
