"""OpenSim setups in and out, against OpenSim 4.6 on its own example pipeline.

In: OpenSim's gait2392 example (``reference/gait2392_pipeline``: ScaleTool, IK, ID and
AnalyzeTool + StaticOptimization setups with their files), each step run from its setup alone,
``histact <step> --setup SETUP.xml`` and nothing else, in a copy of the folder, and OpenSim's
tool on the same setup in another copy (run from the setup's folder, as the GUI runs it).
Time ranges are shortened in both copies alike, to keep the tests short. The IK and ID setups
name ``subject01_simbody.osim``, the Scale step's output: OpenSim's ScaleTool makes it once for
the module. The SO setup, as published, names an old force set as its external loads
(``foot_floor_loads.xml``, which OpenSim 4 refuses too); the usual repair points it at
``subject01_walk1_grf.xml``. Its coordinates file (RRA output) holds degrees under an
``inDegrees=no`` header, with which OpenSim 4.6 fails ("Unable to compute equilibrium" for
semimem_r, the angles read as radians): the repair also corrects that header.

Out: OpenSim 4.6 runs the setups histact wrote beside its IK, ID and SO results and gets
histact's numbers.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from histact.cli import main
from histact.io.sto import read_sto, write_sto

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

IK_TIME = (0.5, 0.8)  # s; the setup's 0.5-2.5, shortened
SO_TIME = (0.5, 0.6)  # s; the setup's 0.5-2.0, shortened (OpenSim records every 10th frame)
SO_OUT_TIME = (0.5, 0.51)  # s; histact's --time for the setup OpenSim runs frame by frame


def histact(*argv) -> int:
    return main([str(a) for a in argv])


def copy_pipeline(reference_dir: Path, folder: Path, scaled: Path | None = None) -> Path:
    """A writable copy of the example folder (with OpenSim's scaled model, when given)."""
    shutil.copytree(reference_dir / "gait2392_pipeline", folder)
    for path in folder.iterdir():
        os.chmod(path, 0o644)
    if scaled is not None:
        shutil.copy(scaled, folder / scaled.name)
    return folder


def rewrite(path: Path, **values: str) -> None:
    """Set the text of every ``<tag>`` named in ``values`` (a text substitution, so that OpenSim
    reads the published file but for these values)."""
    text = path.read_text(encoding="utf-8")
    for tag, value in values.items():
        text, count = re.subn(rf"<{tag}>[^<]*</{tag}>", f"<{tag}> {value} </{tag}>", text)
        assert count >= 1, tag
    path.write_text(text, encoding="utf-8")


def run_opensim(tool, setup: Path) -> None:
    """OpenSim's ``tool`` (a class) on ``setup``, run from the setup's folder."""
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(setup.parent)
        assert tool(setup.name).run()


def by_label(ours, theirs, tolerance=2e-6):
    """OpenSim's columns in our order, at OpenSim's frames nearest ours in time."""
    nearest = np.abs(theirs.time[None, :] - ours.time[:, None]).argmin(axis=1)
    assert np.abs(theirs.time[nearest] - ours.time).max() < tolerance
    return theirs.data[nearest][:, [theirs.labels.index(label) for label in ours.labels]]


def at_their_frames(ours, theirs):
    """Our rows at OpenSim's frames (which must be among ours) and OpenSim's, our order."""
    rows = np.abs(ours.time[None, :] - theirs.time[:, None]).argmin(axis=1)
    assert np.abs(ours.time[rows] - theirs.time).max() < 2e-6  # OpenSim resamples to filter
    columns = [theirs.labels.index(label) for label in ours.labels]
    return ours.data[rows], theirs.data[:, columns]


def degrees_apart(ours, theirs) -> float:
    """Largest difference between two motions (degrees; only rotations differ so much)."""
    return float(np.abs(ours.data - by_label(ours, theirs)).max())


def relative_to_peak(ours, theirs) -> float:
    """Largest difference per column relative to OpenSim's peak of that column."""
    expected = by_label(ours, theirs)
    return float((np.abs(ours.data - expected).max(axis=0) / np.abs(expected).max(axis=0)).max())


@pytest.fixture(scope="module")
def opensim_scale(reference_dir, tmp_path_factory):
    """OpenSim's ScaleTool on the published setup: its folder (subject01_simbody.osim, the
    scaled model the IK and ID setups name; subject01_scaledOnly.osim, before the markers are
    placed)."""
    folder = copy_pipeline(reference_dir, tmp_path_factory.mktemp("setups") / "opensim_scale")
    run_opensim(osim.ScaleTool, folder / "subject01_Setup_Scale.xml")
    return folder


# ============================================================================ setups in: Scale


def _markers(model) -> dict[str, tuple[str, np.ndarray]]:
    markers = model.getMarkerSet()
    return {
        markers.get(i).getName(): (
            markers.get(i).getParentFrameName(),
            markers.get(i).get_location().to_numpy(),
        )
        for i in range(markers.getSize())
    }


def _opensim_placement_converged(folder: Path, weights: dict[str, float]):
    """OpenSim's marker placer (MarkerPlacer::processModel) on OpenSim's scaled model, its IK
    solved to convergence (accuracy 1e-10 instead of the placer's fixed 1e-4): the static
    trial averaged over the placer's 1-2 s, ``weights`` (the markers the placer fits), the
    setup's coordinate tasks; then every marker moved onto its averaged measured position
    (moveModelMarkersToPose). Returns {marker: (frame, location)}."""
    model = osim.Model(str(folder / "subject01_scaledOnly.osim"))
    state = model.initSystem()
    table = osim.TimeSeriesTableVec3(str(folder / "subject01_static.trc"))
    average = table.averageRow(1.0, 2.0)
    labels = list(table.getColumnLabels())
    row = osim.RowVectorVec3(len(labels))
    for i in range(len(labels)):
        row[i] = osim.Vec3(*(average[i].to_numpy() / 1000.0))  # the file is in mm
    metres = osim.TimeSeriesTableVec3()
    metres.setColumnLabels(labels)
    metres.appendRow(1.0, row)
    metres.addTableMetaDataString("Units", "m")
    marker_weights = osim.SetMarkerWeights()
    for name, weight in weights.items():
        marker_weights.cloneAndAppend(osim.MarkerWeight(name, weight))
    references = osim.SimTKArrayCoordinateReference()
    setup = ET.parse(folder / "subject01_Setup_Scale.xml").getroot()
    for task in setup.iterfind(".//MarkerPlacer/IKTaskSet/objects/IKCoordinateTask"):
        name = task.get("name")
        assert task.findtext("apply").strip() == "true"
        if task.findtext("value_type").strip() == "manual_value":
            value = float(task.findtext("value"))
        else:  # default_value: the coordinate's default
            value = model.getCoordinateSet().get(name).getDefaultValue()
        reference = osim.CoordinateReference(name, osim.Constant(value))
        reference.setWeight(float(task.findtext("weight")))
        references.push_back(reference)
    solver = osim.InverseKinematicsSolver(
        model, osim.MarkersReference(metres, marker_weights), references, float("inf")
    )
    solver.setAccuracy(1e-10)
    state.setTime(1.0)
    solver.assemble(state)
    model.realizePosition(state)
    data = osim.MarkerData(str(folder / "subject01_static.trc"))
    data.convertToUnits(model.getLengthUnits())
    data.averageFrames(-1.0, 1.0, 2.0)
    frame = data.getFrame(0)
    placed = {}
    markers = model.getMarkerSet()
    for i in range(markers.getSize()):
        marker = markers.get(i)
        measured = frame.getMarker(data.getMarkerIndex(marker.getName()))
        location = model.getGround().findStationLocationInAnotherFrame(
            state, measured, marker.getParentFrame()
        )
        placed[marker.getName()] = (marker.getParentFrameName(), location.to_numpy())
    return placed


def test_scale_setup_alone_gives_opensims_scaled_model(opensim_scale, reference_dir, tmp_path):
    """``histact scale --setup subject01_Setup_Scale.xml``, nothing else: the generic model,
    its 2.x marker set (markers on <body>), mass, static trial, time ranges and output name all
    from the setup (its thigh measurement also scales patella_r/_l, which gait2392 lacks:
    ignored, as OpenSim ignores them). Masses equal OpenSim's to 1e-12 (the bound: 0.5 %).
    Markers: within 2 mm of OpenSim's on every body but the torso (measured 0.5 mm); the four
    torso markers differ by 4-9 mm because OpenSim's placer stops its IK short in lumbar
    bending and rotation (weight-1 torso markers against weight-1000 pelvis and foot ones) at
    the fixed accuracy 1e-4 its MarkerPlacer uses; with the placer's problem solved to
    convergence by OpenSim's own solver, every marker is within 2 mm (measured 0.01 mm)."""
    folder = copy_pipeline(reference_dir, tmp_path / "histact")
    assert histact("scale", "--setup", folder / "subject01_Setup_Scale.xml") == 0
    ours = osim.Model(str(folder / "subject01_simbody.osim"))
    theirs = osim.Model(str(opensim_scale / "subject01_simbody.osim"))
    ours.initSystem(), theirs.initSystem()
    bodies = theirs.getBodySet()
    for i in range(bodies.getSize()):
        expected = bodies.get(i).getMass()
        assert ours.getBodySet().get(bodies.get(i).getName()).getMass() == pytest.approx(
            expected, rel=1e-12
        )
    record = json.loads((folder / "subject01_simbody_scale.json").read_text(encoding="utf-8"))
    assert record["results"]["total_mass_kg"] == pytest.approx(72.6, rel=1e-12)
    assert any("patella_r, patella_l" in note for note in record["results"]["notes"])

    mine, tool = _markers(ours), _markers(theirs)
    assert set(mine) == set(tool) and len(mine) == 39
    apart = {}
    for name, (frame, location) in mine.items():
        assert frame == tool[name][0]
        apart[name] = float(np.linalg.norm(location - tool[name][1]))
    torso = {name for name, (frame, _) in mine.items() if frame.endswith("torso")}
    assert torso == {"Sternum", "R.Acromium", "L.Acromium", "Top.Head"}
    assert max(d for name, d in apart.items() if name not in torso) <= 2e-3, apart
    assert max(apart[name] for name in torso) > 2e-3  # OpenSim's placer stopped short there

    weights = record["results"]["marker_placer"]["marker_weights"]
    converged = _opensim_placement_converged(opensim_scale, weights)
    apart = {n: float(np.linalg.norm(mine[n][1] - converged[n][1])) for n in mine}
    assert max(apart.values()) <= 2e-3, apart


# ============================================================================== setups in: IK


@pytest.fixture(scope="module")
def ik_runs(opensim_scale, reference_dir, tmp_path_factory):
    """OpenSim's InverseKinematicsTool and ``histact ik --setup`` on the published IK setup
    (time range shortened to 0.5-0.8 s in both copies)."""
    root = tmp_path_factory.mktemp("ik")
    scaled = opensim_scale / "subject01_simbody.osim"
    folders = {}
    for who in ("opensim", "histact"):
        folders[who] = copy_pipeline(reference_dir, root / who, scaled)
        rewrite(folders[who] / "subject01_Setup_IK.xml", time_range=f"{IK_TIME[0]} {IK_TIME[1]}")
    run_opensim(osim.InverseKinematicsTool, folders["opensim"] / "subject01_Setup_IK.xml")
    assert histact("ik", "--setup", folders["histact"] / "subject01_Setup_IK.xml") == 0
    return folders


def test_ik_setup_alone_gives_opensims_motion(ik_runs):
    """Model, markers, IKTaskSet (weights, coordinate tasks) and time range from the setup;
    the motion written where the setup's output_motion_file says. Within 0.1 degree of
    OpenSim's (measured 0.09 degree here; over the setup's whole 0.5-2.5 s, 0.116 degree at one
    frame of 121, lumbar rotation: OpenSim's accuracy 1e-5 stops short there; at accuracy 1e-9
    OpenSim and histact agree to 5e-4 degree)."""
    ours = read_sto(ik_runs["histact"] / "subject01_walk1_ik.mot")
    theirs = read_sto(ik_runs["opensim"] / "subject01_walk1_ik.mot")
    assert ours.in_degrees and theirs.in_degrees
    assert ours.time.size == theirs.time.size == 19
    assert degrees_apart(ours, theirs) <= 0.1
    record = json.loads(
        (ik_runs["histact"] / "subject01_walk1_ik.mot.json").read_text(encoding="utf-8")
    )
    assert record["inputs"]["setup"]["path"].endswith("subject01_Setup_IK.xml")
    assert any(
        note.startswith("constraint_weight 20") for note in record["inputs"]["setup"]["notes"]
    )
    weights = record["results"]["markers_tracked"]
    assert weights["R.ASIS"] == 10.0 and weights["R.Thigh.Upper"] == 1.0
    assert {t["name"] for t in record["results"]["coordinate_tasks"]} >= {"subtalar_angle_r"}


def test_opensim_runs_histacts_ik_setup_to_histacts_motion(ik_runs):
    """The setup histact wrote beside its motion (subject01_walk1_ik_setup.xml), run by
    OpenSim: the same motion within 0.1 degree (measured 5e-5 degree)."""
    folder = ik_runs["histact"]
    run_opensim(osim.InverseKinematicsTool, folder / "subject01_walk1_ik_setup.xml")
    ours = read_sto(folder / "subject01_walk1_ik.mot")
    theirs = read_sto(folder / "subject01_walk1_ik_opensim.mot")
    assert theirs.time.size == ours.time.size
    assert degrees_apart(ours, theirs) <= 0.1
    assert (folder / "subject01_walk1_ik_opensim_ik_marker_errors.sto").is_file()


# ============================================================================== setups in: ID


@pytest.fixture(scope="module")
def id_runs(opensim_scale, reference_dir, tmp_path_factory):
    """OpenSim's InverseDynamicsTool and ``histact id --setup`` on the published ID setup
    (0.4-1.6 s, 6 Hz low-pass, subject01_walk1_grf.xml)."""
    root = tmp_path_factory.mktemp("id")
    scaled = opensim_scale / "subject01_simbody.osim"
    folders = {who: copy_pipeline(reference_dir, root / who, scaled) for who in ("opensim", "h")}
    run_opensim(
        osim.InverseDynamicsTool, folders["opensim"] / "subject01_Setup_InverseDynamics.xml"
    )
    assert histact("id", "--setup", folders["h"] / "subject01_Setup_InverseDynamics.xml") == 0
    return {"opensim": folders["opensim"], "histact": folders["h"]}


def test_id_setup_alone_gives_opensims_generalized_forces(id_runs):
    """Model, coordinates, ExternalLoads (and their datafile), time range and filter from the
    setup, written where results_directory/output_gen_force_file says. Every column within 2%
    of its OpenSim peak (measured 6e-5). The motion starts at 0.5 s: OpenSim also reports
    frames from 0.4 s on its padded, filtered data; histact reports the motion's frames."""
    results = "ResultsInverseDynamics/InverseDynamicsOutput.sto"
    ours = read_sto(id_runs["histact"] / results)
    theirs = read_sto(id_runs["opensim"] / results)
    assert ours.time[0] == pytest.approx(0.5) and ours.time[-1] == pytest.approx(1.6)
    assert relative_to_peak(ours, theirs) <= 0.02
    record = json.loads((id_runs["histact"] / f"{results}.json").read_text(encoding="utf-8"))
    assert record["settings"]["lowpass_hz"] == 6.0
    assert record["inputs"]["loads"]["path"].endswith("subject01_walk1_grf.xml")
    assert record["inputs"]["grf"]["path"].endswith("subject01_walk1_grf.mot")


def test_opensim_runs_histacts_id_setup_to_histacts_generalized_forces(id_runs):
    """The setup histact wrote beside its results, run by OpenSim: within 2% of the peak of
    every column (measured 6e-5), on the same frames."""
    folder = id_runs["histact"] / "ResultsInverseDynamics"
    run_opensim(osim.InverseDynamicsTool, folder / "InverseDynamicsOutput_setup.xml")
    ours = read_sto(folder / "InverseDynamicsOutput.sto")
    theirs = read_sto(folder / "InverseDynamicsOutput_opensim.sto")
    assert theirs.time.size == ours.time.size
    assert relative_to_peak(ours, theirs) <= 0.02


# ============================================================================== setups in: SO


def _repair(folder: Path, time_range) -> Path:
    """The usual repair of the published SO setup (see the module docstring), and a shorter
    time range."""
    setup = folder / "setup_static_optimization.xml"
    rewrite(
        setup,
        external_loads_file="subject01_walk1_grf.xml",
        initial_time=str(time_range[0]),
        final_time=str(time_range[1]),
        start_time=str(time_range[0]),
        end_time=str(time_range[1]),
    )
    coordinates = folder / "subject01_walk1_RRA_Kinematics_q.sto"
    text = coordinates.read_text(encoding="utf-8")
    coordinates.write_text(text.replace("inDegrees=no", "inDegrees=yes", 1), encoding="utf-8")
    return setup


def test_the_published_so_setup_is_refused_naming_its_old_loads(reference_dir, tmp_path, capsys):
    folder = copy_pipeline(reference_dir, tmp_path / "published")
    assert histact("so", "--setup", folder / "setup_static_optimization.xml") == 2
    message = capsys.readouterr().err
    assert "foot_floor_loads.xml: <objects> holds PrescribedForce (an OpenSim 2.x" in message
    assert not (folder / "ResultsStaticOptimization").exists()


@pytest.fixture(scope="module")
def so_runs(reference_dir, tmp_path_factory):
    """OpenSim's AnalyzeTool and ``histact so --setup`` on the repaired SO setup (0.5-0.6 s:
    OpenSim records every 10th frame, 11 frames); and ``histact so --setup ... --time 0.5
    0.51`` (an option overriding the setup), whose written setup OpenSim runs."""
    root = tmp_path_factory.mktemp("so")
    folders = {who: copy_pipeline(reference_dir, root / who) for who in ("opensim", "histact")}
    for folder in folders.values():
        _repair(folder, SO_TIME)
    run_opensim(osim.AnalyzeTool, folders["opensim"] / "setup_static_optimization.xml")
    setup = folders["histact"] / "setup_static_optimization.xml"
    assert histact("so", "--setup", setup) == 0
    short = folders["histact"] / "short"
    assert histact("so", "--setup", setup, "--time", *SO_OUT_TIME, "--out", short) == 0
    return {**folders, "short": short}


def test_so_setup_alone_with_the_usual_repair_gives_opensims_activations(so_runs):
    """Model, coordinates, ExternalLoads, the weak residual set (six pelvis actuators; no
    reserves on the joints), activation exponent and time range from the setup; results in
    its results_directory. At OpenSim's frames, RMSE 0.01 at most over the 92 muscles
    (measured 0.0009, largest difference 0.006)."""
    results = "ResultsStaticOptimization"
    ours = read_sto(so_runs["histact"] / results / "activation.sto")
    theirs = read_sto(so_runs["opensim"] / results / "subject01_StaticOptimization_activation.sto")
    assert theirs.time.size == 11 and ours.time.size == 101
    mine, expected = at_their_frames(ours, theirs)
    assert len(ours.labels) == 92
    assert float(np.sqrt(np.mean((mine - expected) ** 2))) <= 0.01
    record = json.loads((so_runs["histact"] / results / "so_report.json").read_text("utf-8"))
    reserves = {r["name"] for r in record["results"]["reserves"]}
    assert reserves == {"FX", "FY", "FZ", "MX", "MY", "MZ"}
    assert record["settings"]["id"]["time_range"] == list(SO_TIME)
    assert any("step_interval 10" in note for note in record["inputs"]["setup"]["notes"])


def test_opensim_runs_histacts_so_setup_to_histacts_activations(so_runs):
    """The setup histact wrote (an AnalyzeTool with one StaticOptimization, the setup's
    reserve file named as it is), run by OpenSim frame by frame, 0.5-0.51 s: RMSE 0.01 at most
    (measured 0.0006, largest difference 0.003)."""
    folder = so_runs["short"]
    setup = ET.parse(folder / "so_setup.xml").getroot().find("AnalyzeTool")
    names = {tag: setup.findtext(tag) for tag in ("force_set_files", "external_loads_file")}
    assert names == {
        "force_set_files": "../gait2392_SO_weak_Residual_Actuators.xml",
        "external_loads_file": "../subject01_walk1_grf.xml",
    }
    run_opensim(osim.AnalyzeTool, folder / "so_setup.xml")
    ours = read_sto(folder / "activation.sto")
    theirs = read_sto(folder / "so_opensim_StaticOptimization_activation.sto")
    assert theirs.time.size == ours.time.size == 11
    mine, expected = at_their_frames(ours, theirs)
    assert float(np.sqrt(np.mean((mine - expected) ** 2))) <= 0.01


# ================================================ setups out: automatic reserves and loads


WALK = "gait10dof18musc"


def _walk(reference_dir: Path, *options, out: Path) -> int:
    trial = reference_dir / WALK
    model = reference_dir / "models" / f"{WALK}.osim"
    argv = ["so", "--model", model, "--coordinates", trial / "walk_ik.mot"]
    return histact(*argv, "--grf", trial / "walk_grf.mot", *options, "--out", out)


def test_opensim_runs_histacts_so_setup_with_automatic_reserves_and_loads(reference_dir, tmp_path):
    """OpenSim's walking trial of gait10dof18musc with ``--loads auto`` and ``--reserves
    auto``: the setup names the reserves histact added (so_reserves.xml: a CoordinateActuator
    of optimal force 1 on every free coordinate) and the loads it built (so_loads.xml +
    so_loads.mot, plates on calcn_r/calcn_l); OpenSim runs it to histact's activations (RMSE
    0.01 at most; measured 0.0002, largest difference 0.0013)."""
    out = tmp_path / "so"
    assert _walk(reference_dir, "--loads", "auto", "--lowpass", 6, out=out) == 0
    names = {p.name for p in out.iterdir()}
    assert {"so_setup.xml", "so_reserves.xml", "so_loads.xml", "so_loads.mot"} <= names
    record = json.loads((out / "so_report.json").read_text(encoding="utf-8"))
    assert record["outputs"]["opensim_setup_files"] == [
        "so_loads.mot",
        "so_loads.xml",
        "so_reserves.xml",
    ]
    assert record["results"]["opensim_setup_differs"] == []
    reserves = ET.parse(out / "so_reserves.xml").getroot().find("ForceSet/objects")
    assert {e.findtext("coordinate") for e in reserves} == {
        r["coordinate"] for r in record["results"]["reserves"]
    }
    run_opensim(osim.AnalyzeTool, out / "so_setup.xml")
    ours = read_sto(out / "activation.sto")
    theirs = read_sto(out / "so_opensim_StaticOptimization_activation.sto")
    assert theirs.time.size == ours.time.size
    mine, expected = at_their_frames(ours, theirs)
    assert float(np.sqrt(np.mean((mine - expected) ** 2))) <= 0.01


def test_a_setup_of_what_opensim_lacks_says_so(reference_dir, tmp_path):
    """With the volume-weighted cost and passive forces in the balance (neither in OpenSim's
    StaticOptimization), the setup written is OpenSim's plain problem, and both the setup (a
    comment) and the record say what it leaves out."""
    out = tmp_path / "so"
    options = ("--cost", "volume", "--passive", "include", "--time", 0.1, 0.15)
    assert _walk(reference_dir, *options, out=out) == 0
    differs = json.loads((out / "so_report.json").read_text("utf-8"))["results"][
        "opensim_setup_differs"
    ]
    assert len(differs) == 2 and "volume-weighted cost" in differs[0]
    assert "passive fiber forces" in differs[1]
    text = (out / "so_setup.xml").read_text(encoding="utf-8")
    assert "This run of histact used what OpenSim cannot do: the volume-weighted cost" in text
    analysis = ET.fromstring(text).find("AnalyzeTool/AnalysisSet/objects/StaticOptimization")
    assert analysis.findtext("activation_exponent") == "2.0"


# ======================================================= reading: spellings and refusals


def test_histacts_own_ik_setup_read_back_reproduces_the_run(ik_runs):
    """A 4.x setup (the one histact wrote, Version 40000) read as input: the same motion."""
    folder = ik_runs["histact"]
    again = folder / "again.mot"
    assert histact("ik", "--setup", folder / "subject01_walk1_ik_setup.xml", "--out", again) == 0
    first = read_sto(folder / "subject01_walk1_ik.mot")
    assert degrees_apart(read_sto(again), first) <= 1e-6


def _write(path: Path, text: str) -> Path:
    path.write_text(
        f'<?xml version="1.0"?>\n<OpenSimDocument Version="30000">{text}</OpenSimDocument>'
    )
    return path


def test_a_2x_ik_tool_reads_its_first_trial(tmp_path):
    """OpenSim 2.x's IKTool keeps the trial's files in an IKTrialSet; OpenSim upgrades it by
    moving the (first) trial's properties to the tool."""
    from histact.stages import ik

    setup = _write(
        tmp_path / "ik2.xml",
        "<IKTool name='old'><model_file>m.osim</model_file><IKTaskSet><objects>"
        "<IKMarkerTask name='A'><weight>2</weight></IKMarkerTask></objects></IKTaskSet>"
        "<IKTrialSet><objects><IKTrial name='walk'><marker_file>walk.trc</marker_file>"
        "<time_range>0.1 0.9</time_range><output_motion_file>walk_ik.mot</output_motion_file>"
        "</IKTrial></objects></IKTrialSet></IKTool>",
    )
    inputs, settings = ik.from_opensim_setup(setup)
    assert inputs.model == tmp_path / "m.osim" and inputs.markers == tmp_path / "walk.trc"
    assert settings.time_range == (0.1, 0.9) and settings.weights == str(setup)


ANALYZE = (
    "<AnalyzeTool name='a'><model_file>m.osim</model_file>{tool}<AnalysisSet><objects>"
    "<StaticOptimization name='so'><on>true</on>{so}</StaticOptimization></objects>"
    "</AnalysisSet><coordinates_file>q.mot</coordinates_file></AnalyzeTool>"
)


@pytest.mark.parametrize(
    ("tool", "so", "refused"),
    [
        ("<replace_force_set>true</replace_force_set>", "", "replace_force_set is true"),
        ("", "<use_model_force_set>false</use_model_force_set>", "use_model_force_set false"),
        ("", "<use_muscle_physiology>false</use_muscle_physiology>", "use_muscle_physiology"),
        ("<states_file>s.sto</states_file>", "", "names a states_file"),
        ("<force_set_files>a.xml b.xml</force_set_files>", "", "names 2 force_set_files"),
        ("", "<activation_exponent>1</activation_exponent>", "activation_exponent: must be"),
        ("<initial_time>2</initial_time><final_time>1</final_time>", "", "after its end"),
        ("", "<on>false</on>", "no StaticOptimization analysis that is on"),
    ],
)
def test_analyze_setups_histact_cannot_run_as_asked_are_refused(tmp_path, tool, so, refused):
    from histact.errors import HistactError
    from histact.stages import so as stage

    text = ANALYZE.format(tool=tool, so=so).replace("<on>true</on><on>false</on>", "<on>false</on>")
    setup = _write(tmp_path / "analyze.xml", text)
    with pytest.raises(HistactError, match=refused) as caught:
        stage.from_opensim_setup(setup)
    assert caught.value.source == str(setup)


def test_an_analyze_setup_gives_the_so_and_id_settings(tmp_path):
    """3.x spellings (Version 30000, padded values), the tool's time range within the
    analysis', a negative cut-off meaning no filter."""
    from histact.stages import so

    tool = (
        "<force_set_files> r.xml </force_set_files><initial_time> 0.2 </initial_time>"
        "<final_time> 1.5 </final_time><external_loads_file> grf.xml </external_loads_file>"
        "<lowpass_cutoff_frequency_for_coordinates> -1 </lowpass_cutoff_frequency_for_coordinates>"
    )
    analysis = "<start_time>0.3</start_time><end_time>2</end_time><activation_exponent>3"
    setup = _write(
        tmp_path / "a.xml", ANALYZE.format(tool=tool, so=analysis + "</activation_exponent>")
    )
    inputs, settings, id_settings = so.from_opensim_setup(setup)
    assert (inputs.model, inputs.coordinates, inputs.loads) == (
        tmp_path / "m.osim",
        tmp_path / "q.mot",
        tmp_path / "grf.xml",
    )
    assert settings.reserves == str(tmp_path / "r.xml") and settings.exponent == 3.0
    assert id_settings.time_range == (0.3, 1.5) and id_settings.lowpass_hz is None


def test_a_setup_of_an_emg_bounded_run_says_so(tmp_path):
    """With EMG bounds (a squat of the default model, tibialis anterior bounded by its EMG),
    the setup written is OpenSim's unbounded problem on the same files, and says so; OpenSim
    runs it to histact's run without the EMG (RMSE 0.01 at most; measured 0.001, largest
    difference 0.005)."""
    from histact.model import load_model
    from histact.resources import MODELS_DIR
    from histact.subjects.model_trials import squat_files
    from histact.tables import TimeSeriesTable

    model_file = MODELS_DIR / "default.osim"
    ik, grf, loads = squat_files(load_model(model_file), tmp_path, np.linspace(0.0, 1.0, 11))
    emg = TimeSeriesTable(np.linspace(-1, 3, 50), ("R_TA",), np.full((50, 1), 0.2), "emg")
    write_sto(tmp_path / "emg.sto", emg)
    out = tmp_path / "so"
    argv = ["so", "--model", model_file, "--coordinates", ik, "--grf", grf, "--loads", loads]
    assert histact(*argv, "--emg", tmp_path / "emg.sto", "--out", out) == 0
    record = json.loads((out / "so_report.json").read_text("utf-8"))
    assert [d.split(" (")[0] for d in record["results"]["opensim_setup_differs"]] == [
        "EMG bounds on the mapped muscles' activations"
    ]
    text = (out / "so_setup.xml").read_text(encoding="utf-8")
    assert "This run of histact used what OpenSim cannot do: EMG bounds" in text
    tool = ET.fromstring(text).find("AnalyzeTool")
    assert tool.findtext("coordinates_file") == f"../{ik.name}"
    assert tool.findtext("external_loads_file") == f"../{loads.name}"
    # OpenSim runs it to histact's run without the EMG.
    plain = tmp_path / "plain"
    assert histact(*argv, "--out", plain) == 0
    run_opensim(osim.AnalyzeTool, out / "so_setup.xml")
    mine, expected = at_their_frames(
        read_sto(plain / "activation.sto"),
        read_sto(out / "so_opensim_StaticOptimization_activation.sto"),
    )
    assert float(np.sqrt(np.mean((mine - expected) ** 2))) <= 0.01
    bounded, free = read_sto(out / "activation.sto"), read_sto(plain / "activation.sto")
    column = bounded.labels.index("tib_ant_r")
    assert np.abs(bounded.data[:, column] - free.data[:, column]).max() > 0.05  # the EMG bound
