"""ExternalLoads .xml: read OpenSim's reference file, write one OpenSim 4.6 loads the same."""

from __future__ import annotations

from pathlib import Path

import pytest

from histact.errors import HistactError
from histact.io.external_loads import (
    ExternalForce,
    ExternalLoads,
    read_external_loads,
    write_external_loads,
)


@pytest.fixture(scope="module")
def opensim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log in the working directory
    return osim


def _opensim_fields(osim, path: Path) -> tuple[str, list[dict[str, object]]]:
    loads = osim.ExternalLoads(str(path), True)
    forces = []
    for index in range(loads.getSize()):
        force = loads.get(index)
        forces.append(
            {
                "name": force.getName(),
                "applies_force": force.get_appliesForce(),
                "applied_to_body": force.get_applied_to_body(),
                "force_expressed_in_body": force.get_force_expressed_in_body(),
                "point_expressed_in_body": force.get_point_expressed_in_body(),
                "force_identifier": force.getForceIdentifier(),
                "point_identifier": force.getPointIdentifier(),
                "torque_identifier": force.getTorqueIdentifier(),
                "data_source_name": force.getDataSourceName(),
            }
        )
    return loads.getDataFileName(), forces


def _our_fields(loads: ExternalLoads) -> tuple[str, list[dict[str, object]]]:
    return loads.datafile, [
        {
            "name": force.name,
            "applies_force": force.applies_force,
            "applied_to_body": force.applied_to_body,
            "force_expressed_in_body": force.force_expressed_in_body,
            "point_expressed_in_body": force.point_expressed_in_body,
            "force_identifier": force.force_identifier,
            "point_identifier": force.point_identifier,
            "torque_identifier": force.torque_identifier,
            "data_source_name": force.data_source_name,
        }
        for force in loads.forces
    ]


def test_reads_the_reference_walking_loads(reference_dir):
    path = reference_dir / "gait10dof18musc" / "walk_grf.xml"
    loads = read_external_loads(path)
    assert loads.name == "WalkingGRF"
    assert loads.datafile == "gait10dof18musc_subject01_walk_grf.mot"
    assert loads.datafile_path(path) == path.parent / loads.datafile
    right, left = loads.forces
    assert right == ExternalForce(
        name="right",
        applied_to_body="calcn_r",
        force_identifier="ground_force_v",
        point_identifier="ground_force_p",
        torque_identifier="ground_torque_",
        force_expressed_in_body="ground",
        point_expressed_in_body="ground",
        data_source_name="Unassigned",
        applies_force=True,
    )
    assert (left.name, left.applied_to_body, left.force_identifier) == (
        "left",
        "calcn_l",
        "1_ground_force_v",
    )


def test_reading_agrees_with_opensim(reference_dir, opensim):
    path = reference_dir / "gait10dof18musc" / "walk_grf.xml"
    assert _our_fields(read_external_loads(path)) == _opensim_fields(opensim, path)


def test_written_file_loads_in_opensim_with_the_same_fields(tmp_path, opensim):
    loads = ExternalLoads(
        name="trial_grf",
        datafile="grf.mot",
        forces=(
            ExternalForce(
                name="plate1",
                applied_to_body="calcn_r",
                force_identifier="1_ground_force_v",
                point_identifier="1_ground_force_p",
                torque_identifier="1_ground_torque_",
            ),
            ExternalForce(
                name="plate2",
                applied_to_body="toes_l",
                force_identifier="2_ground_force_v",
                point_identifier="2_ground_force_p",
                torque_identifier="",
                force_expressed_in_body="pelvis",
                point_expressed_in_body="toes_l",
                data_source_name="grf",
                applies_force=False,
            ),
        ),
    )
    path = tmp_path / "grf.xml"
    write_external_loads(path, loads)
    assert 'Version="40000"' in path.read_text()
    assert _opensim_fields(opensim, path) == _our_fields(loads)
    assert read_external_loads(path) == loads


def test_reference_round_trip_is_lossless(reference_dir, tmp_path):
    loads = read_external_loads(reference_dir / "gait10dof18musc" / "walk_grf.xml")
    path = tmp_path / "copy.xml"
    write_external_loads(path, loads)
    assert read_external_loads(path) == loads


def test_pre_4_file_with_is_disabled_and_defaults(tmp_path):
    path = tmp_path / "old.xml"
    path.write_text(
        '<?xml version="1.0"?>\n<OpenSimDocument Version="30000"><ExternalLoads name="old">'
        '<objects><ExternalForce name="r"><isDisabled>true</isDisabled>'
        "<applied_to_body>calcn_r</applied_to_body><force_identifier>ground_force_v"
        "</force_identifier></ExternalForce></objects>"
        "<external_loads_model_kinematics_file>ik.mot</external_loads_model_kinematics_file>"
        "<datafile>grf.mot</datafile></ExternalLoads></OpenSimDocument>"
    )
    (force,) = read_external_loads(path).forces
    assert force.applies_force is False
    assert (force.force_expressed_in_body, force.point_expressed_in_body) == ("ground", "ground")
    assert (force.point_identifier, force.torque_identifier) == ("", "")
    assert force.data_source_name == "Unassigned"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("<OpenSimDocument><ExternalLoads><objects>", "not a readable XML file"),
        ("<Model name='m'/>", "root element <Model>"),
        ("<OpenSimDocument Version='40000'/>", "no <ExternalLoads>"),
        (
            "<ExternalLoads><objects><ExternalForce name='r'>"
            "<force_identifier>f</force_identifier></ExternalForce></objects></ExternalLoads>",
            "ExternalForce 'r' has no <applied_to_body>",
        ),
        (
            "<ExternalLoads><objects><ExternalForce name='r'><applied_to_body>b"
            "</applied_to_body></ExternalForce></objects></ExternalLoads>",
            "has no <force_identifier>",
        ),
        (
            "<ExternalLoads><objects><ExternalForce><applied_to_body>b</applied_to_body>"
            "<force_identifier>f</force_identifier></ExternalForce></objects></ExternalLoads>",
            "has no name attribute",
        ),
        (
            "<ExternalLoads><objects><ExternalForce name='r'><appliesForce>maybe</appliesForce>"
            "<applied_to_body>b</applied_to_body><force_identifier>f</force_identifier>"
            "</ExternalForce></objects></ExternalLoads>",
            "not true or false",
        ),
    ],
)
def test_malformed_files_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad.xml"
    path.write_text(text)
    with pytest.raises(HistactError, match=message) as caught:
        read_external_loads(path)
    assert caught.value.source == str(path)


def test_missing_file_and_bad_loads_to_write(tmp_path):
    with pytest.raises(HistactError, match="no such file"):
        read_external_loads(tmp_path / "absent.xml")
    twice = ExternalForce(name="same", applied_to_body="b", force_identifier="f")
    target = tmp_path / "out.xml"
    with pytest.raises(HistactError, match="unique"):
        write_external_loads(target, ExternalLoads(forces=(twice, twice)))
    assert not target.exists()
