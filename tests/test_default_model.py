"""The default model (configs/models/default.osim) and its setups, with OpenSim 4.6 as the oracle.

default.osim is gait2354 plus a Plug-in-Gait marker set, built by
configs/models/build_default_model.py. These tests check that OpenSim loads it cleanly, that it
computes exactly what gait2354 computes, that its markers sit where configs/models/README.md says
and are anatomically plausible, that the muscle map names real muscles, and that OpenSim's
ScaleTool, run with default_scale_setup.xml, recovers known scale factors.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import opensim as osim
import pytest

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

PROJECT_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = PROJECT_ROOT / "configs" / "models"
DEFAULT_MODEL = MODELS_DIR / "default.osim"
BUILD_SCRIPT = MODELS_DIR / "build_default_model.py"
SCALE_SETUP_XML = MODELS_DIR / "default_scale_setup.xml"
SCALE_SETUP_TOML = PROJECT_ROOT / "configs" / "scale_plugin_gait.toml"
MUSCLE_MAP = PROJECT_ROOT / "configs" / "muscle_map.toml"
README = MODELS_DIR / "README.md"

PAPER_MUSCLES = ("MedGas", "Sol", "TibAnt", "RecFem")  # Kosterina et al. 2013, section 2.1


def _load_build_script():
    spec = importlib.util.spec_from_file_location("build_default_model", BUILD_SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up here
    spec.loader.exec_module(module)
    return module


build = _load_build_script()
MARKERS = {marker.name: marker for marker in build.plug_in_gait_markers()}


def _vec(v) -> np.ndarray:
    return np.array([v[0], v[1], v[2]])


def _rotation(transform) -> np.ndarray:
    rotation = transform.R()
    return np.array([[rotation.get(i, j) for j in range(3)] for i in range(3)])


def _marker_positions(model, state) -> dict[str, np.ndarray]:
    markers = model.getMarkerSet()
    return {
        markers.get(i).getName(): _vec(markers.get(i).getLocationInGround(state))
        for i in range(markers.getSize())
    }


@pytest.fixture(scope="module")
def default_model():
    model = osim.Model(str(DEFAULT_MODEL))
    state = model.initSystem()
    return model, state


# ----------------------------------------------------------------------------- the file itself


def _load_in_opensim(path: Path) -> str:
    script = (
        "import opensim\n"
        f"model = opensim.Model({str(path)!r})\n"
        "model.initSystem()\n"
        "print('loaded', model.getName())\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=path.parent
    )
    output = done.stdout + done.stderr
    assert done.returncode == 0, output
    assert "loaded histact_default" in output
    return output


# A valid VTK PolyData file of one triangle: what OpenSim reads for each referenced mesh.
TRIANGLE_VTP = """<?xml version="1.0"?>
<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian"><PolyData>
<Piece NumberOfPoints="3" NumberOfVerts="0" NumberOfLines="0" NumberOfStrips="0" NumberOfPolys="1">
<Points><DataArray type="Float32" NumberOfComponents="3" format="ascii">0 0 0 0.01 0 0 0 0.01 0
</DataArray></Points><Polys>
<DataArray type="Int32" Name="connectivity" format="ascii">0 1 2</DataArray>
<DataArray type="Int32" Name="offsets" format="ascii">3</DataArray>
</Polys></Piece></PolyData></VTKFile>
"""


def test_opensim_loads_the_model_warning_only_of_the_bone_meshes_it_lacks():
    """Without OpenSim's Geometry folder, the only warnings are one per bone mesh not found."""
    output = _load_in_opensim(DEFAULT_MODEL)
    warnings = re.findall(r"\[(?:warning|error|critical)\] (.*)", output, re.IGNORECASE)
    missing = {re.fullmatch(r"Couldn't find file '(.+)'\.", w).group(1) for w in warnings}
    assert missing == set(build.BONE_MESHES), warnings


def test_the_bones_are_gait2354s_meshes_found_by_name(reference_dir, tmp_path):
    """Every body keeps gait2354's bone meshes, referenced by the file names OpenSim ships; with
    files of those names in Geometry/ beside the model (where the GUI looks, as in its own
    Geometry folder) OpenSim reads every one and loads the model without a warning."""
    ours = ET.parse(DEFAULT_MODEL).getroot().find("Model")
    theirs = ET.parse(reference_dir / "models" / "gait2354.osim").getroot().find("Model")

    def meshes(model):
        return {
            (body.get("name"), mesh.get("name"), mesh.findtext("mesh_file"))
            for body in model.iter("Body")
            for mesh in body.iter("Mesh")
        }

    assert meshes(ours) == meshes(theirs)  # every bone, same frame, same file
    assert {m for _, _, m in meshes(ours)} == set(build.BONE_MESHES)
    assert [m.findtext("mesh_file") for m in ours.find("Ground").iter("Mesh")] == []
    (tmp_path / "Geometry").mkdir()
    for name in build.BONE_MESHES:
        (tmp_path / "Geometry" / name).write_text(TRIANGLE_VTP, encoding="utf-8")
    (tmp_path / "default.osim").write_bytes(DEFAULT_MODEL.read_bytes())
    output = _load_in_opensim(tmp_path / "default.osim")
    assert not re.search(r"\[(warning|error|critical)\]", output, re.IGNORECASE), output
    assert "failed" not in output, output


def test_the_file_says_where_it_came_from():
    head = DEFAULT_MODEL.read_text(encoding="utf-8")[:2000]
    assert head.startswith('<?xml version="1.0" encoding="UTF-8" ?>\n<!--')
    for phrase in ("gait2354.osim", "Apache License 2.0", build.BUILD_DATE, build.SCRIPT_PATH):
        assert phrase in head
    readme = README.read_text(encoding="utf-8")
    for phrase in ("gait2354.osim", "Apache License 2.0", build.BUILD_DATE, build.SCRIPT_PATH):
        assert phrase in readme


def test_model_has_23_free_coordinates_54_muscles_and_the_22_markers(default_model):
    model, state = default_model
    assert model.getName() == "histact_default"
    assert model.getNumBodies() == 12
    assert model.getNumJoints() == 12
    assert model.getConstraintSet().getSize() == 0
    coordinates = model.getCoordinateSet()
    free = [
        coordinates.get(i).getName()
        for i in range(coordinates.getSize())
        if not coordinates.get(i).getDefaultLocked()
        and not coordinates.get(i).isConstrained(state)
        and not coordinates.get(i).isPrescribed(state)
    ]
    assert coordinates.getSize() == 23
    assert len(free) == 23  # the degrees of freedom as the issue counts them
    assert state.getNU() == 23

    muscles = model.getMuscles()
    assert muscles.getSize() == 54
    assert {muscles.get(i).getConcreteClassName() for i in range(54)} == {"Thelen2003Muscle"}

    markers = model.getMarkerSet()
    assert [markers.get(i).getName() for i in range(markers.getSize())] == list(build.MARKER_ORDER)
    for i in range(markers.getSize()):
        marker = markers.get(i)
        spec = MARKERS[marker.getName()]
        assert marker.getParentFrameName() == f"/bodyset/{spec.body}"
        assert tuple(_vec(marker.get_location())) == spec.location
        assert marker.get_fixed() is False


def test_readme_table_is_the_model_marker_set(default_model):
    model, _ = default_model
    rows = re.findall(
        r"^\| (\w+) \| (\w+) \| (-?[\d.]+ -?[\d.]+ -?[\d.]+) \|",
        README.read_text(encoding="utf-8"),
        re.MULTILINE,
    )
    table = {name: (body, tuple(float(v) for v in xyz.split())) for name, body, xyz in rows}
    markers = model.getMarkerSet()
    in_model = {
        markers.get(i).getName(): (
            markers.get(i).getParentFrameName().removeprefix("/bodyset/"),
            tuple(_vec(markers.get(i).get_location())),
        )
        for i in range(markers.getSize())
    }
    assert table == in_model


def test_marker_bodies_are_on_the_marker_side():
    for name, spec in MARKERS.items():
        if spec.body.endswith(("_r", "_l")):
            assert name[0] == spec.body[-1].upper()
        if spec.side == "midline":
            assert spec.location[2] == 0


# ------------------------------------------------------------------- nothing else has changed


def _strip_for_comparison(document: ET.Element) -> ET.Element:
    """The model with the three documented changes undone: name, meshes, markers, comments."""
    model = document.find("Model")
    model.set("name", "<model>")
    for attached in model.iter("attached_geometry"):
        for mesh in attached.findall("Mesh"):
            attached.remove(mesh)
    for objects in model.iterfind("MarkerSet/objects"):
        for child in list(objects):
            objects.remove(child)
    return document


def _canonical(path: Path) -> str:
    document = _strip_for_comparison(ET.parse(path).getroot())  # comments are dropped
    for element in document.iter():
        element.text = (element.text or "").strip() or None
        element.tail = None
    return ET.tostring(document, encoding="unicode")


def test_model_is_gait2354_element_for_element_apart_from_name_meshes_and_markers(
    reference_dir,
):
    assert _canonical(DEFAULT_MODEL) == _canonical(reference_dir / "models" / "gait2354.osim")


def test_same_body_poses_and_muscle_lengths_as_gait2354_at_random_poses(reference_dir):
    ours = osim.Model(str(DEFAULT_MODEL))
    our_state = ours.initSystem()
    theirs = osim.Model(str(reference_dir / "models" / "gait2354.osim"))
    their_state = theirs.initSystem()
    coordinates = [ours.getCoordinateSet().get(i) for i in range(23)]
    ranges = np.array([[c.getRangeMin(), c.getRangeMax()] for c in coordinates])
    rng = np.random.default_rng(20261213)
    worst_position = worst_rotation = worst_length = 0.0
    for pose in rng.uniform(ranges[:, 0], ranges[:, 1], size=(20, 23)):
        for model, state in ((ours, our_state), (theirs, their_state)):
            for coordinate, value in zip(coordinates, pose, strict=True):
                model.getCoordinateSet().get(coordinate.getName()).setValue(state, value, False)
            model.realizePosition(state)
        for i in range(ours.getNumBodies()):
            a = ours.getBodySet().get(i)
            b = theirs.getBodySet().get(a.getName())
            ta, tb = a.getTransformInGround(our_state), b.getTransformInGround(their_state)
            worst_position = max(worst_position, np.abs(_vec(ta.p()) - _vec(tb.p())).max())
            worst_rotation = max(worst_rotation, np.abs(_rotation(ta) - _rotation(tb)).max())
        for i in range(54):
            a = ours.getMuscles().get(i)
            b = theirs.getMuscles().get(a.getName())
            difference = abs(a.getLength(our_state) - b.getLength(their_state))
            worst_length = max(worst_length, difference)
    assert worst_position <= 1e-12
    assert worst_rotation <= 1e-12
    assert worst_length <= 1e-12


def test_build_script_reproduces_the_committed_file_byte_for_byte(reference_dir, tmp_path):
    out = tmp_path / "default.osim"
    done = subprocess.run(
        [
            sys.executable,
            str(BUILD_SCRIPT),
            "--source",
            str(reference_dir / "models" / "gait2354.osim"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert out.read_bytes() == DEFAULT_MODEL.read_bytes()


def test_build_script_rejects_a_source_that_is_not_gait2354(tmp_path, capsys):
    other = tmp_path / "old.osim"
    other.write_text('<OpenSimDocument Version="30000"><Model name="x"/></OpenSimDocument>')
    assert build.main(["--source", str(other), "--out", str(tmp_path / "out.osim")]) == 2
    error = capsys.readouterr().err
    assert "old.osim" in error and "re-save the model with OpenSim 4" in error
    assert not (tmp_path / "out.osim").exists()


# --------------------------------------------------------------- where the markers are


@pytest.fixture(scope="module")
def default_pose():
    """Marker and body-origin (joint-centre) positions in ground at the default pose."""
    model = osim.Model(str(DEFAULT_MODEL))
    state = model.initSystem()
    model.realizePosition(state)
    bodies = {
        model.getBodySet().get(i).getName(): _vec(
            model.getBodySet().get(i).getPositionInGround(state)
        )
        for i in range(model.getNumBodies())
    }
    return _marker_positions(model, state), bodies


def test_left_and_right_markers_mirror_each_other(default_pose):
    markers, _ = default_pose
    mirror = np.array([1.0, 1.0, -1.0])
    for name, position in markers.items():
        if name.startswith("R") and "L" + name[1:] in markers:
            assert np.abs(markers["L" + name[1:]] - position * mirror).max() <= 1e-9, name
        if MARKERS[name].side == "midline":
            assert abs(position[2]) <= 1e-9, name


def test_pelvis_markers_are_plausible(default_pose):
    m, bodies = default_pose
    inter_asis = np.linalg.norm(m["RASI"] - m["LASI"])
    assert 0.20 <= inter_asis <= 0.28
    for side in "RL":
        assert m[f"{side}ASI"][0] - m[f"{side}PSI"][0] > 0.12  # ASIS in front of PSIS
        assert abs(m[f"{side}ASI"][1] - m[f"{side}PSI"][1]) < 0.05  # about level standing
    inter_psis = np.linalg.norm(m["RPSI"] - m["LPSI"])
    assert 0.06 <= inter_psis <= 0.12
    hip = bodies["femur_r"]
    assert m["RASI"][1] > hip[1] and m["RASI"][0] > hip[0]  # ASIS above and in front of the hip


def test_knee_and_ankle_markers_are_lateral_to_the_joint_centres(default_pose):
    m, bodies = default_pose
    for side, sign in (("R", 1.0), ("L", -1.0)):
        s = side.lower()
        knee, ankle = bodies[f"tibia_{s}"], bodies[f"talus_{s}"]
        lateral_knee = sign * (m[f"{side}KNE"][2] - knee[2])
        lateral_ankle = sign * (m[f"{side}ANK"][2] - ankle[2])
        assert 0.035 <= lateral_knee <= 0.065  # half of a 0.07-0.13 m knee width
        assert 0.035 <= lateral_ankle <= 0.065  # half of a 0.07-0.13 m ankle width
        assert np.abs((m[f"{side}KNE"] - knee)[:2]).max() < 0.02
        assert np.abs((m[f"{side}ANK"] - ankle)[:2]).max() < 0.02


def test_thigh_and_shank_markers_are_lateral_in_the_lower_third(default_pose):
    m, bodies = default_pose
    for side in "RL":
        s = side.lower()
        hip, knee, ankle = bodies[f"femur_{s}"], bodies[f"tibia_{s}"], bodies[f"talus_{s}"]
        thigh_fraction = (hip[1] - m[f"{side}THI"][1]) / (hip[1] - knee[1])
        shank_fraction = (knee[1] - m[f"{side}TIB"][1]) / (knee[1] - ankle[1])
        assert 2 / 3 <= thigh_fraction <= 0.95
        assert 2 / 3 <= shank_fraction <= 0.95
        sign = 1.0 if side == "R" else -1.0
        assert sign * (m[f"{side}THI"][2] - hip[2]) > 0.04
        assert sign * (m[f"{side}TIB"][2] - knee[2]) > 0.04


def test_heel_and_toe_markers_are_at_one_height_on_the_foot(default_pose):
    m, bodies = default_pose
    for side in "RL":
        s = side.lower()
        heel, toe = m[f"{side}HEE"], m[f"{side}TOE"]
        sole = min(bodies[f"calcn_{s}"][1], bodies[f"toes_{s}"][1])
        assert abs(heel[1] - toe[1]) <= 0.002
        assert 0.015 <= heel[1] - sole <= 0.05
        assert heel[0] < bodies[f"talus_{s}"][0] < toe[0]
        assert abs(toe[0] - bodies[f"toes_{s}"][0]) < 0.01  # over the metatarsal heads
        assert 0.17 <= np.linalg.norm(toe - heel) <= 0.23


def test_trunk_markers_are_plausible(default_pose):
    m, _ = default_pose
    assert m["C7"][1] > m["CLAV"][1] > m["STRN"][1]
    assert m["C7"][1] > m["T10"][1]
    assert m["CLAV"][0] > m["C7"][0] and m["STRN"][0] > m["T10"][0]
    assert 0.10 <= m["CLAV"][0] - m["C7"][0] <= 0.18
    assert 0.15 <= m["C7"][1] - m["STRN"][1] <= 0.30
    shoulder_width = np.linalg.norm(m["RSHO"] - m["LSHO"])
    assert 0.25 <= shoulder_width <= 0.42
    assert abs(m["RSHO"][1] - m["C7"][1]) < 0.05


def test_knee_marker_is_on_the_functional_knee_flexion_axis():
    """RKNE's x, y are the femur-fixed centre of the tibia's motion over 0 to 90 deg flexion."""
    model = osim.Model(str(DEFAULT_MODEL))
    state = model.initSystem()
    femur, tibia = model.getBodySet().get("femur_r"), model.getBodySet().get("tibia_r")
    knee = model.getCoordinateSet().get("knee_angle_r")
    rows, rhs = [], []
    for angle in np.linspace(-np.pi / 2, 0.0, 46):
        knee.setValue(state, angle)
        transform = tibia.findTransformBetween(state, femur)
        rotation, origin = _rotation(transform), _vec(transform.p())
        # centre_in_femur - R @ centre_in_tibia = tibia origin in femur (x, y rows only)
        rows.append(np.hstack([np.eye(3), -rotation])[:2][:, [0, 1, 3, 4]])
        rhs.append(origin[:2])
    solution, *_ = np.linalg.lstsq(np.vstack(rows), np.hstack(rhs), rcond=None)
    location = np.array(MARKERS["RKNE"].location)
    assert np.abs(location[:2] - solution[:2]).max() <= 1e-4  # written to 0.1 mm
    assert location[2] == 0.05


def test_ankle_marker_is_on_the_talocrural_axis(default_model):
    model, _ = default_model
    joint = osim.CustomJoint.safeDownCast(model.getJointSet().get("ankle_r"))
    axis = _vec(joint.getSpatialTransform().getTransformAxis(0).getAxis())
    parent = osim.PhysicalOffsetFrame.safeDownCast(joint.getParentFrame())
    assert parent.getParentFrame().getName() == "tibia_r"
    centre = _vec(parent.get_translation())
    offset = np.array(MARKERS["RANK"].location) - centre
    off_axis = offset - (offset @ axis) * axis
    assert np.linalg.norm(off_axis) <= 1e-4
    assert 0.04 <= offset @ axis <= 0.06


# ---------------------------------------------------------------------------- the muscle map


def _fold(label: str) -> str:
    return "".join(c for c in label.lower() if c not in " _-.")


def _names(value) -> list[str]:
    """A [paper] entry's model muscle names (a name or a list of them, the default model's
    first)."""
    return [value] if isinstance(value, str) else list(value)


def _channel_labels(muscle_map: dict) -> dict[str, str]:
    """Every folded channel label the documented rule accepts -> model muscle (the default
    model's name)."""
    labels: dict[str, set[str]] = {}
    for paper, aliases in muscle_map["channel_aliases"].items():
        for alias in aliases:
            for side in muscle_map["sides"].values():
                muscle = _names(muscle_map["paper"][paper + side["model_suffix"]])[0]
                for word in side["words"]:
                    for label in (word + _fold(alias), _fold(alias) + word):
                        labels.setdefault(label, set()).add(muscle)
    ambiguous = {label: muscles for label, muscles in labels.items() if len(muscles) > 1}
    assert not ambiguous
    return {label: muscles.pop() for label, muscles in labels.items()}


def test_muscle_map_names_muscles_of_the_default_model(default_model):
    model, _ = default_model
    muscles = model.getMuscles()
    names = {muscles.get(i).getName() for i in range(muscles.getSize())}
    muscle_map = tomllib.loads(MUSCLE_MAP.read_text(encoding="utf-8"))
    expected = {f"{paper}_{side}" for paper in PAPER_MUSCLES for side in "rl"}
    assert set(muscle_map["paper"]) == expected
    for paper, value in muscle_map["paper"].items():
        first, *others = _names(value)
        assert first in names, paper  # the default model's name comes first
        assert all(m not in names for m in others), paper  # the others: other models'
        assert all(m.endswith(paper[-2:]) for m in (first, *others))  # same side
    assert _names(muscle_map["paper"]["MedGas_r"])[0] == "med_gas_r"
    channels = _channel_labels(muscle_map)
    assert set(channels.values()) <= names
    bare_aliases = {_fold(a) for aliases in muscle_map["channel_aliases"].values() for a in aliases}
    assert not bare_aliases & set(channels)  # a side-less label never reads as a sided one
    for label, muscle in {
        "R_TA": "tib_ant_r",
        "LTA": "tib_ant_l",
        "TA_R": "tib_ant_r",
        "Right Soleus": "soleus_r",
        "L.Soleus": "soleus_l",
        "RMG": "med_gas_r",
        "MedGas_l": "med_gas_l",
        "Rectus Femoris Left": "rect_fem_l",
        "RF_R": "rect_fem_r",
    }.items():
        assert channels[_fold(label)] == muscle, label


# --------------------------------------------------------------------------- the scale setup


def test_toml_and_xml_scale_setups_agree_and_cover_every_body(default_model):
    model, _ = default_model
    toml = tomllib.loads(SCALE_SETUP_TOML.read_text(encoding="utf-8"))
    tool = osim.ScaleTool(str(SCALE_SETUP_XML))
    scaler, placer = tool.getModelScaler(), tool.getMarkerPlacer()
    assert tool.getSubjectMass() == toml["subject"]["mass"]
    assert scaler.getPreserveMassDist() is toml["subject"]["preserve_mass_distribution"]
    assert tool.getGenericModelMaker().getModelFileName() == "default.osim"
    assert toml["static_trial"]["time_range"] == "all"
    for time_range in (scaler.getTimeRange(), placer.getTimeRange()):
        assert (time_range.get(0), time_range.get(1)) == (0.0, 1e6)  # clamped to the trial
    assert placer.getMaxMarkerMovement() == toml["static_trial"]["max_marker_movement"]

    measurements = scaler.getMeasurementSet()
    in_xml = []
    for i in range(measurements.getSize()):
        measurement = measurements.get(i)
        pairs = [
            [measurement.getMarkerPair(j).getMarkerName(k) for k in range(2)]
            for j in range(measurement.getNumMarkerPairs())
        ]
        body_scales = measurement.getBodyScaleSet()
        bodies = [body_scales.get(j).getName() for j in range(body_scales.getSize())]
        axes = set()
        for j in range(body_scales.getSize()):
            names = body_scales.get(j).getAxisNames()
            axes.add(tuple(names.get(k) for k in range(names.getSize())))
        assert len(axes) == 1 and measurement.getApply()
        in_xml.append((measurement.getName(), pairs, bodies, list(axes.pop())))
    in_toml = [(m["name"], m["pairs"], m["bodies"], m["axes"]) for m in toml["measurement"]]
    assert in_xml == in_toml

    # Every axis of every body is set by exactly one measurement, from the model's own markers.
    body_names = {model.getBodySet().get(i).getName() for i in range(model.getNumBodies())}
    set_by: dict[tuple[str, str], str] = {}
    for name, pairs, bodies, axes in in_toml:
        assert {marker for pair in pairs for marker in pair} <= set(MARKERS)
        for body in bodies:
            assert body in body_names
            for axis in axes:
                assert (body, axis) not in set_by
                set_by[(body, axis)] = name
    assert set(set_by) == {(body, axis) for body in body_names for axis in "XYZ"}

    tasks = placer.getIKTaskSet()
    weights = {}
    coordinate_tasks = {}
    for i in range(tasks.getSize()):
        task = tasks.get(i)
        assert task.getApply()
        if task.getConcreteClassName() == "IKMarkerTask":
            weights[task.getName()] = task.getWeight()
        else:
            coordinate = osim.IKCoordinateTask.safeDownCast(task)
            assert coordinate.getValueType() == osim.IKCoordinateTask.DefaultValue
            coordinate_tasks[task.getName()] = {"weight": task.getWeight(), "value": "default"}
    assert weights == toml["marker_placer"]["marker_weights"]
    assert set(weights) == set(MARKERS)
    assert coordinate_tasks == toml["marker_placer"]["coordinate_tasks"]


def _write_static_trc(path: Path, names: list[str], frames: np.ndarray) -> None:
    """A 100 Hz trial of marker positions (frames x markers x 3, metres), written by OpenSim."""
    table = osim.TimeSeriesTableVec3()
    # A plain list, not osim.StdVectorString: once ezc3d is imported, SWIG resolves that
    # std::vector<std::string> wrapper to ezc3d's type and OpenSim rejects it.
    table.setColumnLabels(list(names))
    for frame, positions in enumerate(frames):
        row = osim.RowVectorVec3(len(names))
        for i, position in enumerate(positions):
            row[i] = osim.Vec3(*position)
        table.appendRow(frame / 100.0, row)
    table.addTableMetaDataString("DataRate", "100")
    table.addTableMetaDataString("Units", "m")
    osim.TRCFileAdapter.write(table, str(path))


@pytest.fixture(scope="module")
def own_markers_standing():
    """The unscaled model's markers at its default pose with the pelvis 1 m up, from OpenSim."""
    model = osim.Model(str(DEFAULT_MODEL))
    state = model.initSystem()
    model.getCoordinateSet().get("pelvis_ty").setValue(state, 1.0)
    model.realizePosition(state)
    positions = _marker_positions(model, state)
    pelvis_origin = _vec(model.getBodySet().get("pelvis").getPositionInGround(state))
    return list(positions), np.array(list(positions.values())), pelvis_origin


def _run_scale_tool(tmp_path: Path, names, positions, tag: str):
    """OpenSim's ScaleTool with default_scale_setup.xml; only file locations are changed.

    ``positions`` is markers x 3 (a 5-frame still trial) or frames x markers x 3.
    """
    trc = tmp_path / f"{tag}.trc"
    frames = np.repeat(positions[None], 5, axis=0) if positions.ndim == 2 else positions
    _write_static_trc(trc, names, frames)
    tool = osim.ScaleTool(str(SCALE_SETUP_XML))
    tool.setPathToSubject("")
    tool.getGenericModelMaker().setModelFileName(str(DEFAULT_MODEL))
    tool.getModelScaler().setMarkerFileName(str(trc))
    tool.getModelScaler().setOutputScaleFileName(str(tmp_path / f"{tag}_scales.xml"))
    tool.getMarkerPlacer().setMarkerFileName(str(trc))
    tool.getMarkerPlacer().setOutputModelFileName(str(tmp_path / f"{tag}.osim"))
    tool.getMarkerPlacer().setOutputMotionFileName(str(tmp_path / f"{tag}.mot"))
    assert tool.run()
    scale_set = osim.ScaleSet(str(tmp_path / f"{tag}_scales.xml"))
    factors = {
        scale_set.get(i).getSegmentName(): _vec(scale_set.get(i).getScaleFactors())
        for i in range(scale_set.getSize())
    }
    return factors, osim.Model(str(tmp_path / f"{tag}.osim"))


def _body_factors(factors: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    bodies = set(build.EXPECTED_BODIES)
    assert bodies <= set(factors)
    return {name: value for name, value in factors.items() if name in bodies}


def test_scale_tool_gives_unit_factors_on_the_models_own_markers(tmp_path, own_markers_standing):
    names, positions, _ = own_markers_standing
    factors, scaled = _run_scale_tool(tmp_path, names, positions, "own")
    for body, value in _body_factors(factors).items():
        assert np.abs(value - 1.0).max() <= 1e-6, body
    # The marker placer fits the same pose, so the markers stay where they were (IK tolerance).
    generic = osim.Model(str(DEFAULT_MODEL))
    for name in names:
        moved = _vec(scaled.getMarkerSet().get(name).get_location())
        original = _vec(generic.getMarkerSet().get(name).get_location())
        assert np.linalg.norm(moved - original) <= 1e-3, name


def test_scale_tool_factors_follow_marker_distances(tmp_path, own_markers_standing):
    names, positions, pelvis_origin = own_markers_standing
    index = {name: i for i, name in enumerate(names)}

    # Every distance 10% longer on average over the trial: the last of four frames is 40% larger,
    # so only an average over the whole trial gives 1.1. Every body 1.1 on every axis.
    grown = np.array(
        [pelvis_origin + growth * (positions - pelvis_origin) for growth in (1.0, 1.0, 1.0, 1.4)]
    )
    factors, _ = _run_scale_tool(tmp_path, names, grown, "grown")
    for body, value in _body_factors(factors).items():
        assert np.abs(value - 1.1).max() <= 1e-6, body

    # Right heel and toe 10% apart, shoulders 10% apart: right foot 1.1, torso width 1.1.
    moved = positions.copy()
    for first, second in (("RHEE", "RTOE"), ("RSHO", "LSHO")):
        a, b = positions[index[first]], positions[index[second]]
        middle, half = (a + b) / 2, (b - a) / 2
        moved[index[first]], moved[index[second]] = middle - 1.1 * half, middle + 1.1 * half
    factors, _ = _run_scale_tool(tmp_path, names, moved, "moved")
    expected = {body: np.ones(3) for body in build.EXPECTED_BODIES}
    expected["calcn_r"] = expected["toes_r"] = np.full(3, 1.1)
    expected["torso"] = np.array([1.0, 1.0, 1.1])
    for body, value in _body_factors(factors).items():
        assert np.abs(value - expected[body]).max() <= 1e-6, body
