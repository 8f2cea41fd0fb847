"""histact.io.opensim_xml: values read as OpenSim reads them, <defaults>, '::' element names;
the model reader on elements of the public collection's models (OpenSim builds the models)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from histact.algorithms.muscle_force import rigid_tendon_forces
from histact.algorithms.scale import merge_marker_set
from histact.errors import HistactError
from histact.io.opensim_xml import parse_file, parse_string
from histact.model import load_model, marker_positions

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("off")

from test_model_collection import restore_opensim_defaults  # noqa: E402  (needs opensim)


def _element(body: str):
    document = parse_string(f"<Thing name='t'>{body}</Thing>", "t.xml")
    return document, document.root


@pytest.mark.parametrize(
    ("text", "value"),
    [("true", True), (" TRUE ", True), ("False", False), ("1", True), ("0", False), ("01", True)],
)
def test_property_bool_reads_as_simtk_does(text, value):
    document, element = _element(f"<flag>{text}</flag>")
    assert document.boolean(element, "flag") is value


@pytest.mark.parametrize("text", ["yes", "2", "ture"])
def test_other_words_for_true_are_named_errors(text):
    document, element = _element(f"<flag>{text}</flag>")
    with pytest.raises(HistactError, match=f"<Thing name='t'>/<flag> '{text}' is not true or f"):
        document.boolean(element, "flag")
    assert document.boolean(element, "missing", False) is False


def test_tool_setup_bools_refuse_what_opensim_would_read_as_false():
    document, element = _element("<a>true</a><b>0</b><c>1</c><d>yes</d>")
    assert document.legacy_boolean(element, "a") is True
    assert document.legacy_boolean(element, "b") is False
    for tag in "cd":
        with pytest.raises(HistactError, match="OpenSim reads anything but 'true' as false"):
            document.legacy_boolean(element, tag)


def test_numbers_vectors_and_errors_name_file_line_and_path():
    document, element = _element(
        "<x>-Inf</x><y>1e-3</y><v>1, 2 3</v><n>1_0</n><i>+7</i>\n<bad>0.1 abc</bad>"
    )
    assert document.double(element, "x") == -np.inf and document.double(element, "y") == 1e-3
    assert document.doubles(element, "v", 3) == [1.0, 2.0, 3.0]
    assert document.integer(element, "i") == 7
    with pytest.raises(HistactError, match="'1_0' is not a number"):
        document.double(element, "n")  # Python's float would take it; OpenSim does not
    with pytest.raises(HistactError) as caught:
        document.doubles(element, "bad")
    assert caught.value.source == "t.xml"
    assert caught.value.message == "line 2: <Thing name='t'>/<bad> 'abc' is not a number"
    with pytest.raises(HistactError, match="<v> has 3 numbers, expected 2"):
        document.doubles(element, "v", 2)


def test_hollow_elements_keep_their_attributes_and_nothing_inside(tmp_path):
    """parse_file(hollow=...), how the IK stage's model is read without its muscles: a hollow
    element is kept with its attributes but nothing inside (nested tags of its own kind too),
    the rest is built as before with the lines of its elements, and XML spoiled inside a
    hollow element is still refused."""
    path = tmp_path / "m.xml"
    path.write_text(
        "<Model name='m'>\n<Muscle name='a'><x>1</x>\n<Muscle><y>2</y></Muscle>\n</Muscle>"
        "<Muscle name='b'/>\n<after>0.1 abc</after></Model>",
        encoding="utf-8",
    )
    document = parse_file(path, hollow=("Muscle",))
    muscles = document.root.findall("Muscle")
    assert [m.get("name") for m in muscles] == ["a", "b"]
    assert [len(m) for m in muscles] == [0, 0] and not (muscles[0].text or "").strip()
    with pytest.raises(HistactError, match="line 5: <Model name='m'>/<after> 'abc'"):
        document.doubles(document.root, "after")
    assert len(parse_file(path).root.find("Muscle")) == 2  # not hollow: as written
    path.write_text("<Model><Muscle><x></y></Muscle></Model>", encoding="utf-8")
    with pytest.raises(HistactError, match="not a readable XML file"):
        parse_file(path, hollow=("Muscle",))


def _tree(root, lines):
    return [(e.tag, e.attrib, e.text, e.tail, lines.get(id(e))) for e in root.iter()]


def test_hollow_elements_found_by_the_byte_scan_give_the_tree_and_errors_of_a_full_parse(
    monkeypatch,
):
    """The hollow elements a byte scan finds are fed to expat without handlers
    (opensim_xml._hollow_spans); the tree and lines are those of the parse that handles every
    event: where the scan reads the file right (a comment inside, a start tag inside a
    comment, '>' in an attribute, a self-closing element) and where it does not (an end tag
    inside CDATA or a comment, a nested element of the same tag: parsed again in full), and
    spoiled XML inside a skipped element is the same error."""
    from histact.io import opensim_xml

    builds = []
    build = opensim_xml._build
    monkeypatch.setattr(
        opensim_xml, "_build", lambda *args: builds.append(len(args[3])) or build(*args)
    )
    text = (
        b'<?xml version="1.0" encoding="UTF-8"?>\n<Model name="m">\n'
        b'<Muscle name="a" note="x > y"><p>1</p>\n<q>2</q></Muscle>\n'
        b"<!-- <Muscle name='commented'> --><Muscle name='b'><!-- c --><p>3</p></Muscle>\n"
        b"<Muscle name='d'/>\n<Muscle name='f'>\n<p>5</p></Muscle>\n<after>0.1</after></Model>"
    )
    hollow = frozenset({"Muscle"})
    d = b"<Muscle name='d'/>"
    cases = (
        (text, [3]),  # a, b and f skipped
        (text.replace(d, b"<Muscle name='d'><![CDATA[</Muscle>]]></Muscle>"), [4, 0]),
        (text.replace(d, b"<Muscle name='d'><!-- </Muscle> --></Muscle>"), [4, 0]),
        (text.replace(d, b"<Muscle name='d'><Muscle><p/></Muscle></Muscle>"), [4, 0]),
    )
    for document, parses in cases:
        builds.clear()
        root, lines = opensim_xml._parse(document, "m.xml", hollow)
        assert builds == parses
        assert _tree(root, lines) == _tree(*build(document, "m.xml", hollow, ()))
        assert [m.get("name") for m in root.findall("Muscle")] == list("abdf")
        assert all(len(m) == 0 and m.text is None for m in root.findall("Muscle"))
    spoiled = text.replace(b"<q>2</q>", b"<q>2</r>")
    with pytest.raises(HistactError) as scanned_error:
        opensim_xml._parse(spoiled, "m.xml", hollow)
    assert builds[-2:] == [3, 0]  # the scanned parse failed: the full one names the error
    with pytest.raises(HistactError) as full_error:
        build(spoiled, "m.xml", hollow, ())
    assert scanned_error.value.message == full_error.value.message
    assert "mismatched tag: line 4" in full_error.value.message


def _contact_model(path):
    """A one-body model with a muscle, a CoordinateActuator, a HuntCrossleyForce (written with
    a '::' element), a spring and an expression-based force, as OpenSim writes them."""
    model = osim.Model()
    body = osim.Body("b", 1.0, osim.Vec3(0), osim.Inertia(0.1))
    model.addBody(body)
    joint = osim.PinJoint("j", model.getGround(), osim.Vec3(0), osim.Vec3(0), body,
                          osim.Vec3(0, 0.5, 0), osim.Vec3(0))  # fmt: skip
    model.addJoint(joint)
    muscle = osim.Thelen2003Muscle("m", 100.0, 0.1, 0.2, 0.0)
    muscle.addNewPathPoint("o", model.getGround(), osim.Vec3(0.1, 0.1, 0))
    muscle.addNewPathPoint("i", body, osim.Vec3(0.1, -0.2, 0))
    model.addForce(muscle)
    actuator = osim.CoordinateActuator("j_coord_0")
    actuator.setName("motor")
    model.addForce(actuator)
    floor = osim.ContactHalfSpace(osim.Vec3(0), osim.Vec3(0, 0, -1.5707963), model.getGround())
    floor.setName("floor")
    ball = osim.ContactSphere(0.05, osim.Vec3(0), body)
    ball.setName("ball")
    model.addContactGeometry(floor)
    model.addContactGeometry(ball)
    contact = osim.HuntCrossleyForce()
    contact.setName("contact")
    contact.addGeometry("floor")
    contact.addGeometry("ball")
    model.addForce(contact)
    spring = osim.PointToPointSpring(model.getGround(), osim.Vec3(0), body, osim.Vec3(0), 10, 0.1)
    spring.setName("spring")
    model.addForce(spring)
    expression = osim.ExpressionBasedCoordinateForce("j_coord_0", "-10*q")
    expression.setName("stiffness")
    model.addForce(expression)
    model.finalizeConnections()
    model.printToXML(str(path))


def test_contact_spring_and_expression_forces_are_listed_and_ignored(tmp_path):
    path = tmp_path / "contact.osim"
    _contact_model(path)
    assert "HuntCrossleyForce::ContactParametersSet" in path.read_text()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the ContactGeometrySet note
        model = load_model(path)
    assert model.muscle_names == ("m",) and [a.name for a in model.actuators] == ["motor"]
    notes = "\n".join(model.ignored)
    for kind in ("contact force HuntCrossleyForce contact", "spring PointToPointSpring spring",
                 "expression-based force ExpressionBasedCoordinateForce stiffness"):  # fmt: skip
        assert kind in notes


def test_defaults_block_fills_what_objects_leave_out_as_opensim_does(tmp_path):
    """A <defaults> CoordinateActuator (optimal_force 300, max_control 2) and Thelen2003Muscle
    (max_isometric_force 546): left-out properties take them; written ones keep theirs."""
    path = tmp_path / "contact.osim"
    _contact_model(path)
    text = path.read_text()
    defaults = (
        "<defaults><CoordinateActuator name='default'><optimal_force>300</optimal_force>"
        "<max_control>2</max_control></CoordinateActuator><Thelen2003Muscle name='default'>"
        "<max_isometric_force>546</max_isometric_force><FmaxTendonStrain>0.05"
        "</FmaxTendonStrain></Thelen2003Muscle></defaults>"
    )
    # OpenSim writes only properties that differ from their defaults: the actuator's
    # optimal_force and max_control and the muscle's FmaxTendonStrain are left out
    start = text.index("<CoordinateActuator")
    assert "<optimal_force>" not in text[start : text.index("</CoordinateActuator>")]
    model_tag = text.index(">", text.index("<Model")) + 1
    text = text[:model_tag] + defaults + text[model_tag:]
    path.write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = load_model(path)
    theirs = osim.Model(str(path))
    restore_opensim_defaults(path)
    actuator = osim.CoordinateActuator.safeDownCast(theirs.getForceSet().get("motor"))
    muscle = osim.Thelen2003Muscle.safeDownCast(theirs.getForceSet().get("m"))
    assert ours.actuators[0].optimal_force == actuator.getOptimalForce() == 300.0
    assert ours.actuators[0].max_control == actuator.getMaxControl() == 2.0
    assert ours.muscles[0].max_isometric_force == muscle.getMaxIsometricForce() == 100.0
    strain = muscle.get_FmaxTendonStrain()
    assert ours.muscles[0].parameters.FmaxTendonStrain == strain == 0.05


def test_an_opensim_3_marker_set_is_merged_as_opensim_does(reference_dir, tmp_path):
    """gait2392_Scale_MarkerSet.xml (Version 20302, markers on <body>) merged into gait2354:
    every marker where OpenSim's Model::updateMarkerSet puts it."""
    model_path = reference_dir / "models" / "gait2354.osim"
    marker_path = reference_dir / "gait2392_pipeline" / "gait2392_Scale_MarkerSet.xml"
    merged = merge_marker_set(load_model(model_path), marker_path)
    theirs = osim.Model(str(model_path))
    theirs.updateMarkerSet(osim.MarkerSet(str(marker_path)))
    state = theirs.initSystem()
    markers = theirs.getMarkerSet()
    assert markers.getSize() == len(merged.markers) == 39
    positions = marker_positions(merged, merged.default_values[None, :])[0]
    for i, name in enumerate(merged.marker_names):
        expected = markers.get(name).getLocationInGround(state).to_numpy()
        np.testing.assert_allclose(positions[i], expected, rtol=0, atol=1e-12)


def test_schutte1993_muscles_have_paths_but_their_forces_are_refused(reference_dir):
    path = reference_dir / "models" / "v3" / "PushUpToesOnGroundWithMuscles.osim"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = load_model(path)
    schutte = [m for m in model.muscles if m.kind == "Schutte1993Muscle_Deprecated"]
    assert len(schutte) == 100 and schutte[0].parameters.damping == 0.05
    assert schutte[0].parameters.active_force_length_curve is not None
    zeros = np.full((1, len(schutte)), 0.1)
    with pytest.raises(HistactError, match=r"Schutte1993Muscle_Deprecated .*DELT1.*deprecated"):
        rigid_tendon_forces(schutte, zeros, 0 * zeros)


@pytest.mark.parametrize(
    "name", ["CoupledCoordinatesMPPsMomentArmTest", "PushUpToesOnGroundWithMuscles"]
)
def test_upgraded_3x_models_write_back_as_models_opensim_reads_alike(reference_dir, tmp_path, name):
    """The 3.x model, upgraded and written in the 4.6 layout (loop constraints, Schutte1993
    curves, joint frames): OpenSim loads it and computes the same lengths; the properties the
    upgrade changes are OpenSim's (a Thelen2003Muscle's 3.x min_control of 0 is 0.01)."""
    from histact.model import path_lengths, write_osim

    original = reference_dir / "models" / "v3" / f"{name}.osim"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = load_model(original)
    written = tmp_path / "written.osim"
    write_osim(model, written)
    for path in (original, written):
        theirs = osim.Model(str(path))
        state = theirs.initSystem()
        coordinates = [theirs.getCoordinateSet().get(c) for c in model.coordinate_names]
        q = model.default_values + 0.1
        for coordinate, value in zip(coordinates, q, strict=True):
            coordinate.setLocked(state, False)
            coordinate.setValue(state, float(value), False)
        theirs.realizePosition(state)
        lengths = [theirs.getMuscles().get(m).getLength(state) for m in model.muscle_names]
        np.testing.assert_allclose(lengths, path_lengths(model, q[None])[0], rtol=0, atol=1e-12)
        assert theirs.getConstraintSet().getSize() == len(model.couplers) + len(model.constraints)
        for muscle in model.muscles:
            control = theirs.getForceSet().get(muscle.name).getPropertyByName("min_control")
            assert float(control.toString()) == muscle.min_control
