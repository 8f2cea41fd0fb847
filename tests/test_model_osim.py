"""histact.model.osim: reading and writing .osim files, checked against OpenSim 4.6."""

from __future__ import annotations

import dataclasses
import re
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from test_model_oracle import build_synthetic_model, opensim_kinematics, random_poses

from histact.errors import HistactError
from histact.model import load_model, marker_positions, recompile, write_osim
from histact.model.model import (
    MUSCLE_PARAMETER_TYPES,
    DeGrooteFregly2016Parameters,
    Millard2012Parameters,
    Schutte1993Parameters,
    Thelen2003Parameters,
)
from histact.model.osim import to_xml_string

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")


@pytest.fixture(scope="module")
def synthetic_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "synthetic.osim"
    build_synthetic_model(path)
    return path


@pytest.fixture(scope="module")
def arm26_text(reference_dir) -> str:
    return (reference_dir / "models" / "arm26.osim").read_text()


def edited(arm26_text: str, tmp_path, edit) -> str:
    """arm26.osim with ``edit(model_element)`` applied, written to tmp_path/edited.osim."""
    root = ET.fromstring(arm26_text)
    edit(root.find("Model"))
    path = tmp_path / "edited.osim"
    path.write_text(ET.tostring(root, encoding="unicode"))
    return str(path)


def append(parent: ET.Element, xml: str) -> None:
    parent.append(ET.fromstring(xml))


# ---------------------------------------------------------------------------------------- errors


def test_a_file_older_than_opensim_3_asks_to_be_resaved(tmp_path):
    """OpenSim 3.x documents (30000 and later) are upgraded on load; older ones are not."""
    path = tmp_path / "old.osim"
    path.write_text('<OpenSimDocument Version="20302"><Model name="m"/></OpenSimDocument>')
    with pytest.raises(HistactError) as caught:
        load_model(path)
    assert caught.value.source == str(path)
    assert "20302" in caught.value.message and "OpenSim 3" in caught.value.message
    assert "save it again" in caught.value.message


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ('<OpenSimDocument Version="40600"><Model name="m">', "not a readable XML file"),
        ("<Model/>", "root element is <Model>"),
        ('<OpenSimDocument Version="abc"><Model/></OpenSimDocument>', "is not a number"),
        ('<OpenSimDocument Version="40600"></OpenSimDocument>', "holds no <Model>"),
    ],
)
def test_malformed_files_are_named_errors(tmp_path, text, expected):
    path = tmp_path / "bad.osim"
    path.write_text(text)
    with pytest.raises(HistactError, match=re.escape(expected)) as caught:
        load_model(path)
    assert caught.value.source == str(path)


def test_an_unsupported_joint_is_named(arm26_text, tmp_path):
    def edit(model):
        joint = model.find("JointSet/objects/CustomJoint[@name='r_elbow']")
        joint.tag = "EllipsoidJoint"

    with pytest.raises(HistactError, match="unsupported joint type <EllipsoidJoint> \\(r_elbow\\)"):
        load_model(edited(arm26_text, tmp_path, edit))


def _add_constant_distance_constraint(model):
    append(
        model.find("ConstraintSet/objects"),
        '<ConstantDistanceConstraint name="w"><isEnforced>true</isEnforced>'
        "</ConstantDistanceConstraint>",
    )


def _add_point_actuator(model):
    append(
        model.find("ForceSet/objects"),
        '<PointActuator name="push"><appliesForce>true</appliesForce></PointActuator>',
    )


def _use_gcv_spline(model):
    model.find(".//TransformAxis[@name='rotation1']/LinearFunction").tag = "GCVSpline"


def _lose_a_frame(model):
    model.find(".//Marker[@name='r_acromion']/socket_parent_frame").text = "/bodyset/nowhere"


def _add_density(model):
    append(model.find(".//Body[@name='r_humerus']"), "<density>3</density>")


def _torus_on_a_path(model):
    model.find(".//WrapCylinder[@name='TRI']").tag = "WrapTorus"


def _prescribe(model):
    coordinate = model.find(".//Coordinate[@name='r_elbow_flex']")
    append(coordinate, "<prescribed>true</prescribed>")
    append(coordinate.find("prescribed_function"), "<Constant><value>1</value></Constant>")


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (
            _add_constant_distance_constraint,
            "unsupported constraint <ConstantDistanceConstraint> (w)",
        ),
        (_add_point_actuator, "unsupported force <PointActuator> (push)"),
        (_use_gcv_spline, "unsupported function <GCVSpline>"),
        (_lose_a_frame, "marker r_acromion: frame '/bodyset/nowhere' not found"),
        (_add_density, "unsupported element <density> in body r_humerus"),
        (_torus_on_a_path, "wraps over TRI, a WrapTorus, which is not supported"),
        (_prescribe, "prescribed by a function of time"),
    ],
)
def test_unsupported_elements_that_change_results_are_named(arm26_text, tmp_path, edit, expected):
    with pytest.raises(HistactError, match=re.escape(expected)):
        load_model(edited(arm26_text, tmp_path, edit))


def test_harmless_elements_are_ignored_and_listed(arm26_text, tmp_path):
    def edit(model):
        append(
            model.find("ControllerSet/objects"),
            '<PrescribedController name="ctl"><actuator_list/></PrescribedController>',
        )
        append(model.find("ConstraintSet/objects"), '<WeldConstraint name="off"><isEnforced>'
               "false</isEnforced></WeldConstraint>")  # fmt: skip
        append(
            model.find(".//Body[@name='r_humerus']/WrapObjectSet/objects"),
            '<WrapTorus name="donut"><inner_radius>0.01</inner_radius></WrapTorus>',
        )

    with pytest.warns(UserWarning, match="ControllerSet ignored \\(PrescribedController ctl\\)"):
        model = load_model(edited(arm26_text, tmp_path, edit))
    notes = "\n".join(model.ignored)
    assert "visual geometry ignored" in notes
    assert "constraint WeldConstraint off ignored: isEnforced is false" in notes
    assert "wrap object donut (WrapTorus) ignored: no muscle path uses it" in notes
    # Visual geometry alone gives no warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_model(edited(arm26_text, tmp_path, lambda m: None))


# ------------------------------------------------------------------------ what the loader reads


def _opensim_value(owner, name):
    prop = owner.getPropertyByName(name)
    if prop.size() == 0:
        return None
    type_name = prop.getTypeName()
    if type_name == "bool":
        return osim.PropertyHelper.getValueBool(prop)
    if type_name == "string":
        return osim.PropertyHelper.getValueString(prop)
    return osim.PropertyHelper.getValueDouble(prop)


def _assert_parameters_equal(parameters, opensim_object):
    for item in dataclasses.fields(parameters):
        value = getattr(parameters, item.name)
        if dataclasses.is_dataclass(value):
            curve = opensim_object.getPropertyByName(type(value).__name__).getValueAsObject(0)
            _assert_parameters_equal(value, curve)
        else:
            assert value == _opensim_value(opensim_object, item.name), item.name


@pytest.mark.parametrize("name", ["gait2354", "gait10dof18musc", "arm26", "synthetic"])
def test_muscle_parameters_are_opensims(reference_dir, synthetic_path, name):
    path = synthetic_path if name == "synthetic" else reference_dir / "models" / f"{name}.osim"
    model = load_model(path)
    opensim_model = osim.Model(str(path))
    forces = opensim_model.getForceSet()
    for muscle in model.muscles:
        theirs = forces.get(muscle.name)
        assert theirs.getConcreteClassName() == muscle.kind
        for field in (
            "max_isometric_force",
            "optimal_fiber_length",
            "tendon_slack_length",
            "pennation_angle_at_optimal",
            "max_contraction_velocity",
            "optimal_force",
            "min_control",
            "max_control",
            "ignore_tendon_compliance",
            "ignore_activation_dynamics",
        ):
            assert getattr(muscle, field) == _opensim_value(theirs, field), (muscle.name, field)
        _assert_parameters_equal(muscle.parameters, theirs)
        path_points = osim.Muscle.safeDownCast(theirs).getGeometryPath().getPathPointSet()
        assert [p.name for p in muscle.path.points] == [
            path_points.get(i).getName() for i in range(path_points.getSize())
        ]
    assert len(model.muscles) == opensim_model.getMuscles().getSize()


def test_left_out_properties_take_opensims_defaults(tmp_path):
    """A muscle element with only its path gets OpenSim 4.6's default for every property."""
    muscles = "".join(
        f'<{kind} name="m{i}"><GeometryPath name="path"><PathPointSet><objects>'
        '<PathPoint name="a"><socket_parent_frame>/ground</socket_parent_frame></PathPoint>'
        '<PathPoint name="b"><socket_parent_frame>/bodyset/b</socket_parent_frame>'
        f"</PathPoint></objects></PathPointSet></GeometryPath></{kind}>"
        for i, kind in enumerate(MUSCLE_PARAMETER_TYPES)
    )
    path = tmp_path / "defaults.osim"
    path.write_text(
        '<OpenSimDocument Version="40600"><Model name="m"><BodySet><objects>'
        '<Body name="b"><mass>1</mass></Body></objects></BodySet><JointSet><objects>'
        '<WeldJoint name="w"><socket_parent_frame>/ground</socket_parent_frame>'
        "<socket_child_frame>/bodyset/b</socket_child_frame></WeldJoint></objects></JointSet>"
        f"<ForceSet><objects>{muscles}</objects></ForceSet></Model></OpenSimDocument>"
    )
    model = load_model(path)
    for muscle in model.muscles:
        if not hasattr(osim, muscle.kind):  # Schutte1993Muscle_Deprecated: not in Python
            continue
        default = getattr(osim, muscle.kind)()
        for field in ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length",
                      "pennation_angle_at_optimal", "max_contraction_velocity", "min_control",
                      "max_control", "optimal_force"):  # fmt: skip
            assert getattr(muscle, field) == _opensim_value(default, field), (muscle.kind, field)
        _assert_parameters_equal(muscle.parameters, default)
    kinds = {type(m.parameters) for m in model.muscles}
    assert kinds == {
        Thelen2003Parameters,
        Millard2012Parameters,
        DeGrooteFregly2016Parameters,
        Schutte1993Parameters,
    }


def test_the_model_is_immutable(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.name = "x"
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.markers[0].fixed = True
    for array in (model.markers[0].location, model.parents, model.joints[1].parent_translation,
                  model.bodies[1].inertia, model.rotational, model.ranges):  # fmt: skip
        with pytest.raises(ValueError, match="read-only"):
            array.flat[0] = 1.0
    assert model.bodies[0].name == "ground" and model.parents[0] == -1
    assert all(j.child_body == k + 1 for k, j in enumerate(model.joints))
    assert all(model.parents[j.child_body] == j.parent_body < j.child_body for j in model.joints)


def test_recompile_refreshes_what_depends_on_an_edit(reference_dir):
    """Editing a file-level value with dataclasses.replace, then recompile, moves the marker."""
    model = load_model(reference_dir / "models" / "arm26.osim")
    marker = model.markers[2]
    moved = dataclasses.replace(marker, location=marker.location + np.array([0.0, 0.01, 0.0]))
    edited_model = recompile(dataclasses.replace(model, markers=(*model.markers[:2], moved)))
    Q = random_poses(model, 5)
    difference = marker_positions(edited_model, Q) - marker_positions(model, Q)
    np.testing.assert_allclose(difference[:, :2], 0.0, atol=0)
    np.testing.assert_allclose(np.linalg.norm(difference[:, 2], axis=1), 0.01, rtol=1e-12)


# ---------------------------------------------------------------------------------------- writer


def _opensim_muscles(path, coordinate_names, Q):
    model = osim.Model(str(path))
    state = model.initSystem()
    coordinates = [model.getCoordinateSet().get(name) for name in coordinate_names]
    muscles = model.getMuscles()
    lengths = np.zeros((len(Q), muscles.getSize()))
    for f, pose in enumerate(Q):
        for coordinate, value in zip(coordinates, pose, strict=True):
            coordinate.setValue(state, float(value), False)
        model.realizePosition(state)
        lengths[f] = [muscles.get(k).getLength(state) for k in range(muscles.getSize())]
    properties = {}
    for component in ("getCoordinateSet", "getMuscles", "getMarkerSet", "getBodySet"):
        items = getattr(model, component)()
        for k in range(items.getSize()):
            item = items.get(k)
            properties[item.getName()] = [
                (item.getPropertyByIndex(i).getName(), item.getPropertyByIndex(i).toString())
                for i in range(item.getNumProperties())
                if item.getPropertyByIndex(i).getName() not in ("attached_geometry", "Appearance")
            ]
    return lengths, properties


@pytest.mark.parametrize("name", ["gait2354", "gait10dof18musc", "arm26", "synthetic"])
def test_a_written_model_loads_in_opensim_and_matches(
    reference_dir, synthetic_path, tmp_path, name
):
    source = synthetic_path if name == "synthetic" else reference_dir / "models" / f"{name}.osim"
    model = load_model(source)
    written = tmp_path / f"{name}.osim"
    write_osim(model, written)
    assert written.read_text().startswith('<?xml version="1.0" encoding="UTF-8" ?>\n')
    assert '<OpenSimDocument Version="40600">' in written.read_text()

    Q = random_poses(model, 20, seed=4)
    original = opensim_kinematics(source, model.coordinate_names, Q)
    again = opensim_kinematics(written, model.coordinate_names, Q)
    for key in ("origins", "rotations", "marker_locations"):
        np.testing.assert_array_equal(again[key], original[key])
    assert again["bodies"] == original["bodies"] and again["markers"] == original["markers"]
    assert again["coordinate_order"] == original["coordinate_order"]
    assert again["motion_types"] == original["motion_types"]
    # OpenSim sees the same muscles: same lengths, same value for every property.
    lengths, properties = _opensim_muscles(source, model.coordinate_names, Q)
    lengths_again, properties_again = _opensim_muscles(written, model.coordinate_names, Q)
    np.testing.assert_array_equal(lengths_again, lengths)
    assert properties_again == properties
    # And writing what was read back is a fixed point.
    assert to_xml_string(load_model(written)) == to_xml_string(model)


def test_a_model_read_without_muscles_has_the_same_skeleton_and_markers(arm26_text, tmp_path):
    """load_model(muscles=False), what the IK stage reads: the muscles are left unread (and
    listed as such), everything IK uses is as with them, and a muscle the reader would refuse
    does not stop it."""

    def edit(model):
        model.find(".//PathWrap/wrap_object").text = "no_such_wrap"  # a muscle wraps nothing

    path = edited(arm26_text, tmp_path, edit)
    with pytest.raises(HistactError, match="which no body holds"):
        load_model(path)
    full = load_model(edited(arm26_text, tmp_path, lambda m: None))
    skeleton = load_model(path, muscles=False)
    assert full.muscles and skeleton.muscles == ()
    assert f"{len(full.muscles)} muscles not read" in "\n".join(skeleton.ignored)
    assert skeleton.body_names == full.body_names
    assert skeleton.coordinate_names == full.coordinate_names
    assert skeleton.marker_names == full.marker_names
    assert [a.name for a in skeleton.actuators] == [a.name for a in full.actuators]
    Q = np.random.default_rng(3).uniform(-0.5, 0.5, (5, len(full.coordinates)))
    np.testing.assert_array_equal(marker_positions(skeleton, Q), marker_positions(full, Q))
