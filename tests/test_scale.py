"""``histact scale`` against OpenSim 4.6's ScaleTool, the oracle, on a static trial OpenSim makes.

The subject is the default model scaled by known per-segment factors (not the ones the
Plug-in-Gait measurements can recover: the thigh pair runs from the pelvis to the knee), standing
in a known pose that sways a little over five frames; OpenSim computes its markers and writes the
.trc. OpenSim's ScaleTool runs the committed setup (configs/models/default_scale_setup.xml) with
only its file paths, mass and time range rewritten into tmp_path; ``histact scale`` runs the same
rewritten setup. Both must give the same scale factors (issue 4: within 0.5 %), masses,
muscle fiber and tendon lengths, and placed markers (issue 4: within 2 mm).

Neither tool may write into the working directory: the runs happen with the cwd set to an empty
folder that must stay empty.
"""

from __future__ import annotations

import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from histact.algorithms.scale import read_scale_setup, scale_model, scale_subject
from histact.cli import main
from histact.errors import HistactError
from histact.io.sto import read_sto
from histact.io.trc import read_trc
from histact.model.osim import load_model, to_xml_string

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

PROJECT_ROOT = Path(__file__).resolve().parents[1]
MODELS_DIR = PROJECT_ROOT / "configs" / "models"
DEFAULT_MODEL = MODELS_DIR / "default.osim"
SETUP_XML = MODELS_DIR / "default_scale_setup.xml"

SUBJECT_MASS = 68.0  # kg; the default model weighs 75.1646 kg
# The subject: the default model with these (x, y, z) factors per body.
KNOWN_FACTORS = {
    "pelvis": (1.05, 1.10, 1.08),
    "femur_r": (1.07, 1.07, 1.07),
    "femur_l": (1.03, 1.03, 1.03),
    "tibia_r": (0.95, 0.95, 0.95),
    "talus_r": (0.95, 0.95, 0.95),
    "tibia_l": (0.97, 0.97, 0.97),
    "talus_l": (0.97, 0.97, 0.97),
    "calcn_r": (1.10, 1.10, 1.10),
    "toes_r": (1.10, 1.10, 1.10),
    "calcn_l": (1.05, 1.05, 1.05),
    "toes_l": (1.05, 1.05, 1.05),
    "torso": (1.02, 1.12, 0.96),
}
# Its static pose (rad, m) and how it sways over the five frames (added times -2 ... 2).
STATIC_POSE = {
    "pelvis_tx": 0.30,
    "pelvis_ty": 0.95,
    "pelvis_tilt": 0.05,
    "pelvis_rotation": 0.20,
    "hip_flexion_r": 0.10,
    "knee_angle_r": -0.10,
    "ankle_angle_l": 0.05,
    "lumbar_extension": -0.05,
}
SWAY = {"pelvis_tx": 0.001, "knee_angle_r": 0.005, "hip_flexion_l": 0.004}
RATE = 100.0
# Frames at 0, 0.01, ..., 0.04 s. OpenSim's scaler averages frames 1-4 (MarkerData::
# findFrameRange: from the last frame at or before the start to the first at or after the end),
# the placer's IK frames 2-3 (TimeSeriesTable::averageRow) and its marker moves frames 1-4 again.
TIME_RANGE = (0.015, 0.035)


def _vec(v) -> np.ndarray:
    return np.array([v[0], v[1], v[2]])


def _write_trc(path: Path, names: list[str], frames: np.ndarray) -> None:
    """Frames x markers x 3 (m) at RATE, written by OpenSim's TRCFileAdapter."""
    table = osim.TimeSeriesTableVec3()
    table.setColumnLabels(list(names))  # a plain list: see the ezc3d trap in RULES.md
    for frame, positions in enumerate(frames):
        row = osim.RowVectorVec3(len(names))
        for i, position in enumerate(positions):
            row[i] = osim.Vec3(*position)
        table.appendRow(frame / RATE, row)
    table.addTableMetaDataString("DataRate", str(RATE))
    table.addTableMetaDataString("Units", "m")
    osim.TRCFileAdapter.write(table, str(path))


def _subject_static_trial() -> tuple[list[str], np.ndarray]:
    """The subject's markers (frames x markers x 3, m), computed by OpenSim."""
    model = osim.Model(str(DEFAULT_MODEL))
    state = model.initSystem()
    scale_set = osim.ScaleSet()
    for body, factors in KNOWN_FACTORS.items():
        scale = osim.Scale()
        scale.setSegmentName(body)
        scale.setScaleFactors(osim.Vec3(*factors))
        scale.setApply(True)
        scale_set.cloneAndAppend(scale)
    assert model.scale(state, scale_set, True, -1.0)
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    markers = model.getMarkerSet()
    names = [markers.get(i).getName() for i in range(markers.getSize())]
    frames = []
    for step in (-2, -1, 0, 1, 2):
        for name in {*STATIC_POSE, *SWAY}:
            value = STATIC_POSE.get(name, 0.0) + step * SWAY.get(name, 0.0)
            coordinates.get(name).setValue(state, value, False)
        model.realizePosition(state)
        frames.append([_vec(markers.get(name).getLocationInGround(state)) for name in names])
    return names, np.array(frames)


def _rewritten_setup(folder: Path, trc: Path) -> Path:
    """The committed ScaleTool setup, copied with the default model into ``folder``, its mass
    and time ranges rewritten and every file name relative to ``folder`` (OpenSim resolves them
    against the setup's folder, as histact does); measurements and IK tasks as committed."""
    shutil.copy(DEFAULT_MODEL, folder / DEFAULT_MODEL.name)
    document = ET.parse(SETUP_XML)
    tool = document.getroot().find("ScaleTool")
    time_range = f"{TIME_RANGE[0]} {TIME_RANGE[1]}"
    values = {
        "mass": f"{SUBJECT_MASS}",
        "GenericModelMaker/model_file": DEFAULT_MODEL.name,
        "ModelScaler/marker_file": trc.name,
        "ModelScaler/time_range": time_range,
        "ModelScaler/output_model_file": "opensim_scaled_only.osim",
        "ModelScaler/output_scale_file": "opensim_scale_factors.xml",
        "MarkerPlacer/marker_file": trc.name,
        "MarkerPlacer/time_range": time_range,
        "MarkerPlacer/output_motion_file": "opensim_static_pose.mot",
        "MarkerPlacer/output_model_file": "opensim_scaled.osim",
        "MarkerPlacer/output_marker_file": "opensim_markers.xml",
    }
    for path, value in values.items():
        element = tool.find(path)
        assert element is not None, path
        element.text = value
    setup = folder / "scale_setup.xml"
    document.write(setup, encoding="UTF-8", xml_declaration=True)
    return setup


def _opensim_scale_factors(path: Path) -> dict[str, np.ndarray]:
    scale_set = osim.ScaleSet(str(path))
    return {
        scale_set.get(i).getSegmentName(): _vec(scale_set.get(i).getScaleFactors())
        for i in range(scale_set.getSize())
    }


def _marker_locations(model) -> dict[str, tuple[str, np.ndarray]]:
    """OpenSim model markers: name -> (parent frame path, location in it)."""
    markers = model.getMarkerSet()
    return {
        markers.get(i).getName(): (
            markers.get(i).getParentFrame().getAbsolutePathString(),
            _vec(markers.get(i).get_location()),
        )
        for i in range(markers.getSize())
    }


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One static trial, OpenSim's ScaleTool and ``histact scale`` on it, from an empty cwd."""
    folder = tmp_path_factory.mktemp("scale")
    names, frames = _subject_static_trial()
    trc = folder / "static.trc"
    _write_trc(trc, names, frames)
    setup = _rewritten_setup(folder, trc)
    cwd = folder / "cwd"
    cwd.mkdir()
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(cwd)
        tool = osim.ScaleTool(str(setup))
        assert tool.run()
        out = folder / "histact" / "scaled.osim"
        argv = ["scale", "--static", str(trc), "--mass", str(SUBJECT_MASS)]
        assert main([*argv, "--setup", str(setup), "--out", str(out)]) == 0
    return SimpleNamespace(
        folder=folder,
        cwd=cwd,
        trc=trc,
        setup=setup,
        out=out,
        record=json.loads(out.with_name("scaled_scale.json").read_text(encoding="utf-8")),
        opensim_factors=_opensim_scale_factors(folder / "opensim_scale_factors.xml"),
        opensim=osim.Model(str(folder / "opensim_scaled.osim")),
        opensim_scaled_only=folder / "opensim_scaled_only.osim",
        histact=osim.Model(str(out)),  # OpenSim 4.6 loads what histact writes
    )


def test_neither_tool_writes_into_the_working_directory(run):
    assert list(run.cwd.iterdir()) == []
    assert sorted(p.name for p in run.out.parent.iterdir()) == ["scaled.osim", "scaled_scale.json"]


def test_body_scale_factors_match_opensim_within_half_a_percent(run):
    histact = run.record["results"]["scale_factors"]
    body_set = run.opensim.getBodySet()
    bodies = [body_set.get(i).getName() for i in range(body_set.getSize())]
    assert len(bodies) == 12
    worst = 0.0
    for body in bodies:
        expected = run.opensim_factors[body]
        relative = np.abs(np.array(histact[body]) / expected - 1.0).max()
        assert relative <= 0.005, body
        worst = max(worst, relative)
    # OpenSim writes its ScaleSet with 6 significant digits: that is all the difference.
    assert worst <= 1e-5
    # The measurements do not recover the subject's own factors (the thigh pair spans the hip).
    assert not np.allclose(histact["femur_r"], KNOWN_FACTORS["femur_r"], rtol=0.005)


def _bodies(model) -> dict[str, tuple[float, np.ndarray, np.ndarray]]:
    bodies = model.getBodySet()
    result = {}
    for i in range(bodies.getSize()):
        body = bodies.get(i)
        inertia = body.getInertia()
        moments, products = inertia.getMoments(), inertia.getProducts()
        result[body.getName()] = (
            body.getMass(),
            _vec(body.getMassCenter()),
            np.concatenate([_vec(moments), _vec(products)]),
        )
    return result


def test_masses_sum_to_the_subject_mass_in_the_generic_distribution(run):
    generic = _bodies(osim.Model(str(DEFAULT_MODEL)))
    generic_total = sum(mass for mass, _, _ in generic.values())
    opensim, histact = _bodies(run.opensim), _bodies(run.histact)
    assert sum(mass for mass, _, _ in histact.values()) == pytest.approx(SUBJECT_MASS, rel=1e-12)
    assert run.record["results"]["total_mass_kg"] == pytest.approx(SUBJECT_MASS, rel=1e-12)
    for name, (mass, centre, inertia) in histact.items():
        assert mass / SUBJECT_MASS == pytest.approx(generic[name][0] / generic_total, rel=1e-12)
        assert mass == pytest.approx(opensim[name][0], rel=1e-12), name
        np.testing.assert_allclose(centre, opensim[name][1], rtol=0, atol=1e-12, err_msg=name)
        scale = np.abs(opensim[name][2]).max()
        np.testing.assert_allclose(inertia, opensim[name][2], rtol=0, atol=1e-12 * scale)


def _muscle_lengths(model) -> dict[str, tuple[float, float, float]]:
    """Per muscle: optimal fiber length, tendon slack length, path length at the default pose."""
    state = model.initSystem()
    model.realizePosition(state)
    muscles = model.getMuscles()
    return {
        muscles.get(i).getName(): (
            muscles.get(i).getOptimalFiberLength(),
            muscles.get(i).getTendonSlackLength(),
            muscles.get(i).getLength(state),
        )
        for i in range(muscles.getSize())
    }


def test_fiber_and_tendon_lengths_keep_their_ratio_to_the_path_length(run):
    generic = _muscle_lengths(osim.Model(str(DEFAULT_MODEL)))
    opensim, histact = _muscle_lengths(run.opensim), _muscle_lengths(run.histact)
    assert set(histact) == set(generic) and len(histact) == 54
    changed = 0
    for name, (fiber, tendon, path) in histact.items():
        generic_fiber, generic_tendon, generic_path = generic[name]
        # Lengths measured by OpenSim on the model histact wrote.
        assert fiber / path == pytest.approx(generic_fiber / generic_path, rel=1e-12), name
        assert tendon / path == pytest.approx(generic_tendon / generic_path, rel=1e-12), name
        assert fiber == pytest.approx(opensim[name][0], rel=1e-12), name
        assert tendon == pytest.approx(opensim[name][1], rel=1e-12), name
        changed += abs(fiber / generic_fiber - 1.0) > 0.01
    assert changed >= 40  # the subject is not the generic model


def test_placed_markers_are_within_2_mm_of_opensims(run):
    opensim, histact = _marker_locations(run.opensim), _marker_locations(run.histact)
    assert set(histact) == set(opensim) and len(histact) == 22
    distances = {}
    for name, (frame, location) in histact.items():
        assert frame == opensim[name][0]
        distances[name] = float(np.linalg.norm(location - opensim[name][1]))
    assert max(distances.values()) <= 2e-3, distances
    # The markers did move: the subject's markers are not the scaled generic model's.
    generic = _marker_locations(osim.Model(str(run.opensim_scaled_only)))
    moved = [np.linalg.norm(location - generic[name][1]) for name, (_, location) in histact.items()]
    assert max(moved) > 5e-3


def _opensim_placer_solve(run, start: dict[str, float] | None, accuracy: float):
    """OpenSim's marker placer problem (MarkerPlacer::processModel) on OpenSim's scaled model:
    the static trial averaged over the time range, the setup's marker weights and coordinate
    tasks, InverseKinematicsSolver started from ``start`` (None: the default pose, as the
    placer starts). Returns the pose it assembles and the objective there, the
    weighted mean squared marker error (m²)."""
    model = osim.Model(str(run.opensim_scaled_only))
    state = model.initSystem()
    coordinates = model.getCoordinateSet()
    for name, value in (start or {}).items():
        coordinates.get(name).setValue(state, value, False)
    table = osim.TimeSeriesTableVec3(str(run.trc))
    average = table.averageRow(*TIME_RANGE)
    for row in reversed(range(table.getNumRows())):
        table.removeRowAtIndex(row)
    table.appendRow(TIME_RANGE[0], average)
    marker_weights = run.record["results"]["marker_placer"]["marker_weights"]
    weights = osim.SetMarkerWeights()
    for name, weight in marker_weights.items():
        weights.cloneAndAppend(osim.MarkerWeight(name, weight))
    references = osim.SimTKArrayCoordinateReference()
    for name in ("mtp_angle_r", "mtp_angle_l"):  # the setup's coordinate tasks
        reference = osim.CoordinateReference(name, osim.Constant(0.0))
        reference.setWeight(1000.0)
        references.push_back(reference)
    solver = osim.InverseKinematicsSolver(
        model, osim.MarkersReference(table, weights), references, float("inf")
    )
    solver.setAccuracy(accuracy)
    state.setTime(TIME_RANGE[0])
    solver.assemble(state)
    errors = osim.SimTKArrayDouble()
    solver.computeCurrentSquaredMarkerErrors(errors)
    used = [solver.getMarkerNameForIndex(i) for i in range(solver.getNumMarkersInUse())]
    total = sum(marker_weights[name] * errors.getElt(i) for i, name in enumerate(used))
    pose = {}
    for i in range(coordinates.getSize()):
        pose[coordinates.get(i).getName()] = coordinates.get(i).getValue(state)
    return pose, total / sum(marker_weights[name] for name in used)


def test_histacts_static_pose_is_a_minimum_opensims_placer_stops_short_of(run):
    """Why the placed markers differ by up to 2 mm: from the default pose OpenSim's assembler
    stops where the marker objective still descends (whatever its accuracy); histact's static
    pose has a lower objective and OpenSim's solver, started there, stays there."""
    # The problem above is the placer's: at the accuracy the placer leaves at its default
    # (AssemblySolver's 1e-4) it gives the pose the ScaleTool wrote (8 decimals).
    placer_pose, _ = _opensim_placer_solve(run, None, 1e-4)
    written = read_sto(run.folder / "opensim_static_pose.mot")
    assert not written.in_degrees
    values = [(i, label) for i, label in enumerate(written.labels) if label.endswith("/value")]
    columns = {label.split("/")[-2]: i for i, label in values}
    for name, value in placer_pose.items():
        assert written.data[0, columns[name]] == pytest.approx(value, abs=1e-8), name

    _, opensim_objective = _opensim_placer_solve(run, None, 1e-12)

    histact_pose = run.record["results"]["marker_placer"]["static_pose"]
    restarted, histact_objective = _opensim_placer_solve(run, histact_pose, 1e-12)
    assert histact_objective <= opensim_objective
    assert max(abs(restarted[name] - value) for name, value in histact_pose.items()) < 1e-9


def test_markers_move_as_opensim_moves_them_in_the_same_pose(run):
    """OpenSim's MarkerPlacer::moveModelMarkersToPose, done by OpenSim on its scaled model in
    histact's static pose with OpenSim's own frame averaging (MarkerData::averageFrames)."""
    model = osim.Model(str(run.opensim_scaled_only))
    state = model.initSystem()
    for name, value in run.record["results"]["marker_placer"]["static_pose"].items():
        model.getCoordinateSet().get(name).setValue(state, value, False)
    model.realizePosition(state)
    data = osim.MarkerData(str(run.trc))
    data.averageFrames(-1.0, *TIME_RANGE)
    frame = data.getFrame(0)
    histact = _marker_locations(run.histact)
    markers = model.getMarkerSet()
    for i in range(markers.getSize()):
        marker = markers.get(i)
        measured = frame.getMarker(data.getMarkerIndex(marker.getName()))
        expected = model.getGround().findStationLocationInAnotherFrame(
            state, measured, marker.getParentFrame()
        )
        assert np.linalg.norm(histact[marker.getName()][1] - _vec(expected)) < 1e-12


def test_the_toml_setup_and_the_opensim_setup_give_the_same_model(run, tmp_path):
    """Without --setup the default model's TOML setup is used; the committed .xml is the same
    setup (both over the whole trial here)."""
    static = ["--static", str(run.trc), "--mass", str(SUBJECT_MASS)]
    pose = tmp_path / "pose.mot"
    assert main(["scale", *static, "--out", str(tmp_path / "toml.osim"), "--pose", str(pose)]) == 0
    xml_out = tmp_path / "xml.osim"
    assert main(["scale", *static, "--setup", str(SETUP_XML), "--out", str(xml_out)]) == 0
    toml = json.loads((tmp_path / "toml_scale.json").read_text(encoding="utf-8"))
    xml = json.loads((tmp_path / "xml_scale.json").read_text(encoding="utf-8"))
    assert toml["results"]["scale_factors"] == xml["results"]["scale_factors"]
    assert (
        toml["results"]["marker_placer"]["static_pose"]
        == xml["results"]["marker_placer"]["static_pose"]
    )
    written = read_sto(pose)  # --pose: the static pose as OpenSim's placer writes it, degrees
    assert written.in_degrees and written.data.shape == (1, 23)
    for name, value in toml["results"]["marker_placer"]["static_pose"].items():
        column = written.labels.index(name)
        translational = name in ("pelvis_tx", "pelvis_ty", "pelvis_tz")
        expected = value if translational else np.rad2deg(value)
        assert written.data[0, column] == pytest.approx(expected, rel=1e-12, abs=1e-12), name
    # The same model, apart from its name (the .xml names it after its ScaleTool).
    toml_text = (tmp_path / "toml.osim").read_text(encoding="utf-8")
    xml_text = xml_out.read_text(encoding="utf-8")
    assert xml_text == toml_text.replace(
        '<Model name="histact_default">', '<Model name="histact_default_scaled">'
    )


MARKER_SET = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40600">
  <MarkerSet name="extra">
    <objects>
      <Marker name="RTHI">
        <socket_parent_frame>/bodyset/femur_r</socket_parent_frame>
        <location>0.02 -0.25 0.07</location>
        <fixed>false</fixed>
      </Marker>
      <Marker name="RTRO">
        <socket_parent_frame>/bodyset/femur_r</socket_parent_frame>
        <location>-0.01 -0.02 0.09</location>
        <fixed>true</fixed>
      </Marker>
    </objects>
    <groups />
  </MarkerSet>
</OpenSimDocument>
"""


def test_manual_scales_marker_set_and_volume_masses_as_opensim(run, tmp_path):
    """The other ScaleTool options, on the same trial: a marker set file merged into the generic
    model, measurements then manual scales (a Scale overwrites its body's three factors; an
    unapplied one is ignored), masses by volume (preserve_mass_distribution false), no marker
    placer. OpenSim's and histact's models must be the same model."""
    (tmp_path / "extra_markers.xml").write_text(MARKER_SET, encoding="utf-8")
    shutil.copy(run.trc, tmp_path / run.trc.name)
    setup = _rewritten_setup(tmp_path, tmp_path / run.trc.name)
    document = ET.parse(setup)
    tool = document.getroot().find("ScaleTool")
    tool.find("GenericModelMaker/marker_set_file").text = "extra_markers.xml"
    scaler = tool.find("ModelScaler")
    scaler.find("scaling_order").text = "measurements manualScale"
    scaler.find("preserve_mass_distribution").text = "false"
    scales = scaler.find("ScaleSet/objects")
    for body, factors, apply in (("torso", "1.1 0.9 1.05", "true"), ("pelvis", "2 2 2", "false")):
        scale = ET.SubElement(scales, "Scale", name=body)
        ET.SubElement(scale, "scales").text = factors
        ET.SubElement(scale, "segment").text = body
        ET.SubElement(scale, "apply").text = apply
    tool.find("MarkerPlacer/apply").text = "false"
    document.write(setup, encoding="UTF-8", xml_declaration=True)

    osim.ScaleTool(str(setup)).run()  # False without a marker placer, the scaler's files written
    out = tmp_path / "histact.osim"
    argv = ["scale", "--static", str(run.trc), "--mass", str(SUBJECT_MASS), "--setup", str(setup)]
    assert main([*argv, "--out", str(out)]) == 0
    record = json.loads((tmp_path / "histact_scale.json").read_text(encoding="utf-8"))
    assert record["results"]["marker_placer"] is None

    factors = _opensim_scale_factors(tmp_path / "opensim_scale_factors.xml")
    assert np.allclose(factors["torso"], (1.1, 0.9, 1.05))
    for body, value in record["results"]["scale_factors"].items():
        np.testing.assert_allclose(value, factors[body], rtol=1e-5, err_msg=body)
    opensim_model = osim.Model(str(tmp_path / "opensim_scaled_only.osim"))
    histact_model = osim.Model(str(out))
    opensim, histact = _bodies(opensim_model), _bodies(histact_model)
    assert sum(mass for mass, _, _ in histact.values()) == pytest.approx(SUBJECT_MASS, rel=1e-12)
    for name, (mass, _, inertia) in histact.items():
        assert mass == pytest.approx(opensim[name][0], rel=1e-12), name
        scale = np.abs(opensim[name][2]).max()
        np.testing.assert_allclose(inertia, opensim[name][2], rtol=0, atol=1e-12 * scale)
    opensim_markers = _marker_locations(opensim_model)
    histact_markers = _marker_locations(histact_model)
    assert set(histact_markers) == set(opensim_markers) and "RTRO" in histact_markers
    for name, (frame, location) in histact_markers.items():
        assert frame == opensim_markers[name][0], name
        np.testing.assert_allclose(location, opensim_markers[name][1], rtol=0, atol=1e-12)
    assert histact_model.getMarkerSet().get("RTRO").get_fixed()


def test_a_static_trial_without_a_measured_marker_is_an_error_naming_it(run, tmp_path, capsys):
    names, frames = _subject_static_trial()
    keep = [i for i, name in enumerate(names) if name != "RKNE"]
    trc = tmp_path / "no_knee.trc"
    _write_trc(trc, [names[i] for i in keep], frames[:, keep])

    setup = read_scale_setup(run.setup)
    with pytest.raises(HistactError) as error:
        scale_subject(load_model(DEFAULT_MODEL), read_trc(trc), setup, static_source=trc)
    assert error.value.source == str(trc)
    assert "RKNE" in error.value.message and "thigh_r" in error.value.message

    out = tmp_path / "out" / "scaled.osim"
    argv = ["scale", "--static", str(trc), "--mass", "70", "--setup", str(run.setup)]
    assert main([*argv, "--out", str(out)]) == 2
    message = capsys.readouterr().err
    assert message.startswith(f"error: {trc}: ") and "RKNE" in message
    assert not out.parent.exists() or list(out.parent.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["no_knee.trc"]


def test_placer_markers_absent_from_the_static_trial_as_opensims_placer(tmp_path):
    """The static trial without RTHI and with LTIB blank in every frame (neither in a
    measurement): OpenSim's ScaleTool drops RTHI from the model and keeps LTIB where its
    scaler put it; histact's model has the same markers within 2 mm, and its notes and record
    name both."""
    names, frames = _subject_static_trial()
    keep = [i for i, name in enumerate(names) if name != "RTHI"]
    labels, frames = [names[i] for i in keep], frames[:, keep].copy()
    frames[:, labels.index("LTIB")] = np.nan
    trc = tmp_path / "static.trc"
    _write_trc(trc, labels, frames)
    setup = _rewritten_setup(tmp_path, trc)
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    out = tmp_path / "histact" / "scaled.osim"
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(cwd)
        assert osim.ScaleTool(str(setup)).run()
        argv = ["scale", "--static", str(trc), "--mass", str(SUBJECT_MASS), "--setup", str(setup)]
        assert main([*argv, "--out", str(out)]) == 0
    opensim = _marker_locations(osim.Model(str(tmp_path / "opensim_scaled.osim")))
    histact = _marker_locations(osim.Model(str(out)))
    assert "RTHI" not in opensim and "LTIB" in opensim
    assert set(histact) == set(opensim)
    distances = {n: float(np.linalg.norm(histact[n][1] - opensim[n][1])) for n in opensim}
    assert max(distances.values()) <= 2e-3, distances
    # LTIB is not moved: where the scaler put it, in both.
    scaled_only = _marker_locations(osim.Model(str(tmp_path / "opensim_scaled_only.osim")))
    assert np.linalg.norm(histact["LTIB"][1] - scaled_only["LTIB"][1]) < 1e-9
    record = json.loads(out.with_name("scaled_scale.json").read_text(encoding="utf-8"))
    record = record["results"]
    assert record["marker_placer"]["removed_markers"] == ["RTHI"]
    assert record["marker_placer"]["markers_without_data"] == ["LTIB"]
    assert "LTIB" not in record["marker_placer"]["marker_weights"]
    notes = " ".join(record["notes"])
    assert "RTHI" in notes and "LTIB" in notes


def test_scale_model_matches_opensims_model_scale_on_wrapped_muscles(reference_dir, tmp_path):
    """Model::scale on arm26 (wrap cylinders and ellipsoids; the default model has none) with
    unequal factors and the mass scaled by volume (preserve_mass_distribution false)."""
    source = reference_dir / "models" / "arm26.osim"
    factors = {"r_humerus": (1.1, 0.9, 1.2), "r_ulna_radius_hand": (0.95, 1.05, 1.1)}
    histact_path = tmp_path / "histact.osim"
    scaled = scale_model(
        load_model(source), {k: np.array(v) for k, v in factors.items()}, None, False
    )
    histact_path.write_text(to_xml_string(scaled), encoding="utf-8")

    model = osim.Model(str(source))
    state = model.initSystem()
    scale_set = osim.ScaleSet()
    for body, value in factors.items():
        scale = osim.Scale()
        scale.setSegmentName(body)
        scale.setScaleFactors(osim.Vec3(*value))
        scale.setApply(True)
        scale_set.cloneAndAppend(scale)
    assert model.scale(state, scale_set, False, -1.0)
    opensim_path = tmp_path / "opensim.osim"
    model.printToXML(str(opensim_path))

    opensim, histact = load_model(opensim_path), load_model(histact_path)
    for expected, body in zip(opensim.bodies, histact.bodies, strict=True):
        assert body.mass == pytest.approx(expected.mass, rel=1e-12), body.name
        np.testing.assert_allclose(body.inertia, expected.inertia, rtol=1e-12, atol=1e-15)
        for want, wrap in zip(expected.wrap_objects, body.wrap_objects, strict=True):
            np.testing.assert_allclose(wrap.translation, want.translation, rtol=1e-12)
            for size in ("radius", "length", "dimensions"):
                if getattr(want, size) is not None:
                    np.testing.assert_allclose(getattr(wrap, size), getattr(want, size), rtol=1e-12)
    assert sum(len(body.wrap_objects) for body in histact.bodies) == 4
    for expected, muscle in zip(opensim.muscles, histact.muscles, strict=True):
        fiber, tendon = expected.optimal_fiber_length, expected.tendon_slack_length
        assert muscle.optimal_fiber_length == pytest.approx(fiber, rel=1e-12), muscle.name
        assert muscle.tendon_slack_length == pytest.approx(tendon, rel=1e-12), muscle.name
    # Path lengths over the elbow's range, by OpenSim on both files (wrapping included).
    lengths = []
    for path in (opensim_path, histact_path):
        loaded = osim.Model(str(path))
        state = loaded.initSystem()
        row = []
        for angle in (0.0, 0.8, 1.6, 2.2):
            loaded.getCoordinateSet().get("r_elbow_flex").setValue(state, angle)
            loaded.realizePosition(state)
            muscles = loaded.getMuscles()
            row += [muscles.get(i).getLength(state) for i in range(muscles.getSize())]
        lengths.append(row)
    np.testing.assert_allclose(lengths[1], lengths[0], rtol=1e-12)


def test_a_misspelt_setup_key_is_an_error_naming_it(tmp_path):
    text = (PROJECT_ROOT / "configs" / "scale_plugin_gait.toml").read_text(encoding="utf-8")
    setup = tmp_path / "setup.toml"
    setup.write_text(text.replace("mass = 75.1646", "mas = 75.1646"), encoding="utf-8")
    with pytest.raises(HistactError) as error:
        read_scale_setup(setup)
    assert error.value.source == str(setup)
    assert error.value.message.startswith("[subject]: unknown keys mas (known: height, mass,")
