"""Muscle paths (histact.model.paths) and ``histact analyze muscles`` against OpenSim 4.6.

The oracle is OpenSim on the same .osim file: ``Muscle.getLength``, ``getLengtheningSpeed``
after ``realizeVelocity`` and ``computeMomentArm`` (OpenSim's MomentArmSolver), for 200
random poses within the coordinate ranges of gait2354, gait10dof18musc, arm26 (wrap
cylinders and ellipsoids, a muscle over three wraps) and the default model, every moment arm
of every muscle about every coordinate it crosses (all 158 pairs of gait2354: no subset is
needed, OpenSim's computeMomentArm for all of them at 200 poses takes about 2 s), plus the
exported default model. The issue asks for lengths to 1e-5 m and moment arms to 1e-4 m; the
maths is OpenSim's, so the tests ask for 1e-9 m (and m/s for the speeds, with random
coordinate speeds). The measured differences are about 1e-15.

gait2354 holds no CoordinateCouplerConstraint (Seth removed the patella; the quadriceps insert
through MovingPathPoints on the tibia, which the gait2354 and default cases do cover), so
OpenSim's coupling vector is checked on a synthetic model whose slider follows a pin through a
CoordinateCouplerConstraint (c_slide = 0.9·spline(pin)).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.io.sto import read_sto, write_sto
from histact.model import complete_coordinates, load_model, station_positions
from histact.model.paths import (
    complete_speeds,
    crossed_coordinates,
    muscle_paths,
    path_lengths,
    spline_speeds,
)
from histact.resources import MODELS_DIR
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

from test_model_oracle import build_synthetic_model  # noqa: E402  (needs opensim)

POSES = 200
#: Fewer random poses for the two models of many muscles, whose OpenSim oracle (a Python loop
#: over its moment-arm calls) is the suite's slowest: still every muscle in poses over the whole
#: range of every coordinate.
MODEL_POSES = {"gait2354": 60, "default": 60}
TOLERANCE = 1e-9  # m, m/s: far inside the 1e-5 m (length), 1e-4 m (moment arm)
MODELS = ("gait2354", "gait10dof18musc", "arm26", "default")
DEFAULT_MODEL = MODELS_DIR / "default.osim"


def _model_path(reference_dir, name):
    return DEFAULT_MODEL if name == "default" else reference_dir / "models" / f"{name}.osim"


def random_poses(model, frames, seed):
    """Independent coordinates uniform within their ranges (at most ±3), dependent ones from
    the couplers."""
    rng = np.random.default_rng(seed)
    low, high = model.ranges[~model.dependent].T
    low, high = np.maximum(low, -3.0), np.minimum(high, 3.0)
    return complete_coordinates(model, rng.uniform(low, high, (frames, low.size)))


class OpenSimPaths:
    """One OpenSim model and state: every coordinate unlocked, set without assembly."""

    def __init__(self, path, coordinate_names, muscle_names):
        self.model = osim.Model(str(path))
        self.state = self.model.initSystem()
        coordinate_set = self.model.getCoordinateSet()
        self.coordinates = [coordinate_set.get(name) for name in coordinate_names]
        for coordinate in self.coordinates:
            coordinate.setLocked(self.state, False)
        muscle_set = self.model.getMuscles()
        self.muscles = [muscle_set.get(name) for name in muscle_names]

    def pose(self, q, u=None):
        for k, coordinate in enumerate(self.coordinates):
            coordinate.setValue(self.state, float(q[k]), False)
            coordinate.setSpeedValue(self.state, 0.0 if u is None else float(u[k]))
        self.model.realizeVelocity(self.state)

    def evaluate(self, Q, U, crossed):
        """Lengths, lengthening speeds and the crossed moment arms (NaN elsewhere)."""
        frames, n = len(Q), len(self.muscles)
        length, speed = np.empty((frames, n)), np.empty((frames, n))
        arms = np.full((frames, n, len(self.coordinates)), np.nan)
        for f in range(frames):
            self.pose(Q[f], U[f])
            for m, muscle in enumerate(self.muscles):
                length[f, m] = muscle.getLength(self.state)
                speed[f, m] = muscle.getLengtheningSpeed(self.state)
                for k in np.flatnonzero(crossed[m]):
                    arms[f, m, k] = muscle.computeMomentArm(self.state, self.coordinates[k])
        return length, speed, arms

    def uncrossed_moment_arms(self, Q, crossed):
        """OpenSim's moment arms about the coordinates a muscle does not cross (flat)."""
        values = []
        for q in Q:
            self.pose(q)
            for m, muscle in enumerate(self.muscles):
                for k in np.flatnonzero(~crossed[m]):
                    values.append(muscle.computeMomentArm(self.state, self.coordinates[k]))
        return np.array(values)


@pytest.fixture(scope="module", params=MODELS)
def case(request, reference_dir):
    """(name, path, model, Q, U, ours, OpenSim's length, speed, moment arms)."""
    path = _model_path(reference_dir, request.param)
    model = load_model(path)
    Q = random_poses(model, MODEL_POSES.get(request.param, POSES), seed=11 + len(request.param))
    U = np.random.default_rng(5).normal(0.0, 2.0, Q.shape)
    ours = muscle_paths(model, Q, U)
    oracle = OpenSimPaths(path, model.coordinate_names, ours.muscles)
    return request.param, path, model, Q, U, ours, oracle, *oracle.evaluate(Q, U, ours.crossed)


def test_lengths_equal_opensims(case):
    _, _, model, Q, _, ours, _, length, _, _ = case
    assert ours.muscles == model.muscle_names and ours.length.shape == (len(Q), len(model.muscles))
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=TOLERANCE)
    # the lengths-only fast path gives the same numbers, for a chosen subset and order
    np.testing.assert_array_equal(path_lengths(model, Q), ours.length)
    chosen = list(model.muscle_names[::-3])
    subset = path_lengths(model, Q, muscles=chosen)
    np.testing.assert_array_equal(
        subset, ours.length[:, [model.muscle_names.index(m) for m in chosen]]
    )


def test_lengthening_speeds_equal_opensims(case):
    _, _, _, _, _, ours, _, _, speed, _ = case
    assert np.abs(speed).max() > 0.05  # the random speeds do move the muscles
    np.testing.assert_allclose(ours.speed, speed, rtol=0, atol=TOLERANCE)


def test_moment_arms_equal_opensims_compute_moment_arm(case):
    name, _, model, Q, _, ours, _, _, _, arms = case
    crossed = np.broadcast_to(ours.crossed, arms.shape)
    assert ours.moment_arms.shape == (len(Q), len(model.muscles), len(model.coordinates))
    np.testing.assert_allclose(ours.moment_arms[crossed], arms[crossed], rtol=0, atol=TOLERANCE)
    np.testing.assert_array_equal(ours.moment_arms[~crossed], 0.0)
    # every muscle crosses something, and the arms are not trivially small
    assert ours.crossed.any(axis=1).all()
    assert np.abs(arms[crossed]).max() > 0.03
    expected_crossings = {"gait2354": 158, "default": 158, "gait10dof18musc": 24, "arm26": 9}
    assert int(ours.crossed.sum()) == expected_crossings[name]


def test_opensims_moment_arm_is_zero_where_a_muscle_crosses_nothing(case):
    _, _, model, Q, _, ours, oracle, *_ = case
    values = oracle.uncrossed_moment_arms(Q[:3], ours.crossed)
    assert values.size == 3 * int((~ours.crossed).sum())
    assert np.abs(values).max() < 1e-12
    np.testing.assert_array_equal(crossed_coordinates(model), ours.crossed)


@pytest.mark.parametrize("name", ["gait2354", "gait10dof18musc"])
def test_moment_arms_are_minus_the_length_derivative_without_wraps(reference_dir, name):
    """Without wraps, OpenSim's moment arm is −∂L/∂q (analytic here, central differences of
    the lengths as the check), MovingPathPoints included; frames where a conditional point
    switches within the step are left out."""
    model = load_model(_model_path(reference_dir, name))
    Q = random_poses(model, 40, seed=3)
    ours = muscle_paths(model, Q)
    step = 1e-6
    compared = 0
    for k in range(len(model.coordinates)):
        shift = np.zeros(len(model.coordinates))
        shift[k] = step
        numeric = -(path_lengths(model, Q + shift) - path_lengths(model, Q - shift)) / (2 * step)
        near_switch = np.zeros(len(Q), dtype=bool)
        for muscle in model.muscles:
            for point in muscle.path.points:
                if (
                    getattr(point, "range", None) is not None
                    and point.coordinate == (model.coordinate_names[k])
                ):
                    edges = np.asarray(point.range) + np.array([-1e-5, 1e-5])
                    near_switch |= (np.abs(Q[:, k, None] - edges) < 2 * step).any(axis=1)
        np.testing.assert_allclose(
            ours.moment_arms[~near_switch, :, k], numeric[~near_switch], rtol=0, atol=1e-7
        )
        compared += int(ours.crossed[:, k].sum())
    assert compared == int(ours.crossed.sum())


def test_coupled_coordinates_follow_opensims_coupling_vector(tmp_path):
    """A CoordinateCouplerConstraint (c_slide = 0.9·spline(pin)): OpenSim's moment arm about the
    independent coordinate is the total derivative along the constraint, about the dependent
    one that divided by the coupler's slope; dependent speeds follow the couplers."""
    path = tmp_path / "synthetic.osim"
    build_synthetic_model(path)
    model = load_model(path)
    Q = random_poses(model, 40, seed=8)
    U_independent = np.random.default_rng(2).normal(0.0, 1.0, (40, int((~model.dependent).sum())))
    U = complete_speeds(model, Q, U_independent)
    ours = muscle_paths(model, Q, U_independent)  # the dependent speed is filled in
    crossed = ours.crossed
    assert [model.coordinate_names[k] for k in np.flatnonzero(crossed[0])] == [
        "j_b7_coord_0",
        "c_flex",
        "c_slide",
        "c_scaled",
    ]
    oracle = OpenSimPaths(path, model.coordinate_names, ours.muscles)
    length, speed, arms = oracle.evaluate(Q, U, crossed)
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.speed, speed, rtol=0, atol=TOLERANCE)
    pin, slide = model.coordinate_index("j_b7_coord_0"), model.coordinate_index("c_slide")
    np.testing.assert_allclose(ours.moment_arms[:, 0, pin], arms[:, 0, pin], rtol=0, atol=1e-9)
    # about the dependent coordinate: divided by a slope that can be small, so relative
    np.testing.assert_allclose(ours.moment_arms[:, 0, slide], arms[:, 0, slide], rtol=1e-9)
    for k in np.flatnonzero(crossed[0]):
        np.testing.assert_allclose(ours.moment_arms[:, 0, k], arms[:, 0, k], rtol=1e-9, atol=1e-12)
    # −dL/dq_pin along the constraint, by central differences of the independent coordinates
    independent = Q[:, ~model.dependent]
    j = model.independent_coordinate_names.index("j_b7_coord_0")
    shift = np.zeros(independent.shape[1])
    shift[j] = 1e-6
    numeric = -(path_lengths(model, independent + shift) - path_lengths(model, independent - shift))
    np.testing.assert_allclose(ours.moment_arms[:, 0, pin], numeric[:, 0] / 2e-6, atol=1e-7)


def _two_body_model(path, joint_type, wrap=None):
    """Ground → body ``a`` through ``joint_type``; one muscle from ground to ``a``, optionally
    over a wrap object fixed to ``a``."""
    vec = osim.Vec3
    model = osim.Model()
    model.setName("two_body")
    body = osim.Body("a", 1.0, vec(0), osim.Inertia(1, 1, 1))
    model.addBody(body)
    model.addJoint(
        joint_type(
            "j", model.getGround(), vec(0.1, 0.2, 0), vec(0.3, 0.1, -0.2), body,
            vec(0, 0.3, 0.05), vec(0.1, -0.2, 0.4),
        )
    )  # fmt: skip
    muscle = osim.Thelen2003Muscle()
    muscle.setName("m")
    muscle.addNewPathPoint("origin", model.getGround(), vec(0.2, 0.5, 0.1))
    muscle.addNewPathPoint("insertion", body, vec(0.05, -0.2, 0.1))
    if wrap is not None:
        body.addWrapObject(wrap)
        muscle.updGeometryPath().addPathWrap(wrap)
    model.addForce(muscle)
    model.finalizeConnections()
    model.printToXML(str(path))


@pytest.mark.parametrize(
    "joint_type",
    [osim.BallJoint, osim.FreeJoint, osim.GimbalJoint, osim.UniversalJoint, osim.PlanarJoint],
    ids=lambda j: j.__name__,
)
def test_joint_types_including_ball_and_free_speeds(tmp_path, joint_type):
    """Ball and Free joints' rotational speeds are ω_FM (in F), not dq/dt: OpenSim's moment
    arms and speeds refer to those speeds."""
    path = tmp_path / "joint.osim"
    _two_body_model(path, joint_type)
    model = load_model(path)
    Q = random_poses(model, 20, seed=1)
    U = np.random.default_rng(4).normal(0.0, 1.0, Q.shape)
    ours = muscle_paths(model, Q, U)
    length, speed, arms = OpenSimPaths(path, model.coordinate_names, ours.muscles).evaluate(
        Q, U, ours.crossed
    )
    assert ours.crossed.all()
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.speed, speed, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.moment_arms, arms, rtol=0, atol=TOLERANCE)


def test_a_wrap_on_the_moving_body_counts_its_tangent_points_motion(tmp_path):
    """An unconstrained sphere on the moving body (exact tangent points): OpenSim's moment
    arm, the unit tension with the tangent points carried by the sphere's body, is −dL/dq."""
    sphere = osim.WrapSphere()
    sphere.setName("ball")
    sphere.set_radius(0.12)
    sphere.set_translation(osim.Vec3(0.1, 0.05, 0.0))
    path = tmp_path / "sphere.osim"
    _two_body_model(path, osim.GimbalJoint, sphere)
    model = load_model(path)
    Q = random_poses(model, 60, seed=12) * 0.5
    ours = muscle_paths(model, Q)
    oracle = OpenSimPaths(path, model.coordinate_names, ours.muscles)
    length, _, arms = oracle.evaluate(Q, np.zeros_like(Q), ours.crossed)
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.moment_arms, arms, rtol=0, atol=TOLERANCE)
    insertion = station_positions(model, Q, [1], [[0.05, -0.2, 0.1]])[:, 0]
    straight = np.linalg.norm(insertion - [0.2, 0.5, 0.1], axis=1)
    wrapped = ours.length[:, 0] > straight + 1e-6
    assert 10 < wrapped.sum() < len(Q) - 10  # both wrapped and straight poses
    # The step must stay well above the length's rounding noise: where the path just grazes
    # the sphere (frame 7 wraps by 3e-10 m) OpenSim's WrapSphere length, and ours, carry
    # 4e-13 m of noise, which a 1e-6 step turns into 4e-7 m of moment arm; with 1e-5 the noise
    # and the truncation error (h² L‴ / 6) stay below 2e-8 m.
    step = 1e-5
    for k in range(3):
        shift = np.zeros(3)
        shift[k] = step
        numeric = -(path_lengths(model, Q + shift) - path_lengths(model, Q - shift)) / (2 * step)
        np.testing.assert_allclose(ours.moment_arms[:, 0, k], numeric[:, 0], rtol=0, atol=1e-7)


def test_selection_shapes_and_errors(reference_dir):
    model = load_model(reference_dir / "models" / "gait10dof18musc.osim")
    Q = random_poses(model, 7, seed=2)
    chosen = ["soleus_l", "hamstrings_r"]
    part = muscle_paths(model, Q, moment_arms=False, muscles=chosen)
    whole = muscle_paths(model, Q)
    assert part.muscles == tuple(chosen) and part.moment_arms is None and part.speed is None
    index = [model.muscle_names.index(m) for m in chosen]
    np.testing.assert_array_equal(part.length, whole.length[:, index])
    np.testing.assert_array_equal(part.crossed, whole.crossed[index])
    assert whole.coordinates == model.coordinate_names
    # only the independent coordinates may be given (here all are independent), one frame too
    one = muscle_paths(model, Q[0])
    np.testing.assert_array_equal(one.moment_arms[0], whole.moment_arms[0])
    with pytest.raises(HistactError, match="no muscle named 'nope'"):
        muscle_paths(model, Q, muscles=["nope"])
    with pytest.raises(ValueError, match="columns"):
        muscle_paths(model, Q, Q[:, :3])
    with pytest.raises(ValueError, match="frames"):
        muscle_paths(model, Q, Q[:3])


def test_spline_speeds_are_opensims_gcv_spline_derivative(reference_dir):
    """The natural quintic interpolating spline is OpenSim's GCVSplineSet(5, coordinates)."""
    motion = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    table = read_sto(motion)
    ours = spline_speeds(table.time, table.data, 5)
    splines = osim.GCVSplineSet(5, osim.Storage(str(motion)))
    for c, label in enumerate(table.labels):
        spline = splines.get(label)
        theirs = [spline.calcDerivative([0], osim.Vector(1, float(t))) for t in table.time]
        np.testing.assert_allclose(ours[:, c], theirs, rtol=0, atol=1e-9 * np.abs(theirs).max())
    time = np.linspace(0.0, 1.0, 30)
    values = np.column_stack([3.0 * time - 1.0, np.sin(time)])
    np.testing.assert_allclose(spline_speeds(time, values, 1)[:, 0], 3.0)
    np.testing.assert_allclose(spline_speeds(time, values, 3)[:, 0], 3.0)
    with pytest.raises(ValueError, match="at least 6 frames"):
        spline_speeds(time[:5], values[:5], 5)
    with pytest.raises(ValueError, match="increase strictly"):
        spline_speeds(time[::-1], values, 3)


# ---------------------------------------------------------------------------------------------
# histact analyze muscles, against OpenSim's AnalyzeTool with a MuscleAnalysis
# ---------------------------------------------------------------------------------------------

ANALYZE_SETUP = """<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
  <AnalyzeTool name="walk">
    <model_file>{model}</model_file>
    <results_directory>{results}</results_directory>
    <initial_time>0</initial_time>
    <final_time>1000</final_time>
    <solve_for_equilibrium_for_auxiliary_states>false</solve_for_equilibrium_for_auxiliary_states>
    <AnalysisSet name="Analyses">
      <objects>
        <MuscleAnalysis name="MuscleAnalysis">
          <on>true</on>
          <start_time>0</start_time>
          <end_time>1000</end_time>
          <step_interval>1</step_interval>
          <in_degrees>true</in_degrees>
          <muscle_list> all</muscle_list>
          <moment_arm_coordinate_list> all</moment_arm_coordinate_list>
          <compute_moments>true</compute_moments>
        </MuscleAnalysis>
      </objects>
      <groups />
    </AnalysisSet>
    <coordinates_file>{coordinates}</coordinates_file>
    <lowpass_cutoff_frequency_for_coordinates>-1</lowpass_cutoff_frequency_for_coordinates>
  </AnalyzeTool>
</OpenSimDocument>
"""


def _opensim_muscle_analysis(model_path, coordinates_path, results):
    setup = results / "setup.xml"
    results.mkdir(parents=True, exist_ok=True)
    setup.write_text(
        ANALYZE_SETUP.format(model=model_path, results=results, coordinates=coordinates_path)
    )
    osim.AnalyzeTool(str(setup)).run()
    return lambda quantity: read_sto(results / f"walk_MuscleAnalysis_{quantity}.sto")


def test_analyze_muscles_matches_opensims_muscle_analysis(reference_dir, tmp_path, capsys):
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    motion = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    out = tmp_path / "muscles"
    assert main(["analyze", "muscles", "--model", str(model_path), "--coordinates", str(motion),
                 "--out", str(out)]) == 0  # fmt: skip
    assert "moment arms about 6 coordinates for 18 muscles × 15 frames" in capsys.readouterr().out
    opensim = _opensim_muscle_analysis(model_path, motion, tmp_path / "opensim")

    length = read_sto(out / "length.sto")
    theirs = opensim("Length")
    assert length.labels == theirs.labels and not length.in_degrees
    np.testing.assert_allclose(length.time, theirs.time, atol=1e-8)
    np.testing.assert_allclose(length.data, theirs.data, rtol=0, atol=1e-5)
    assert np.abs(length.data - theirs.data).max() < 1e-8  # OpenSim writes 8 decimals

    record = json.loads((out / "muscles.json").read_text())
    crossed = record["moment_arm_coordinates"]
    assert crossed == [
        "hip_flexion_r", "knee_angle_r", "ankle_angle_r", "hip_flexion_l", "knee_angle_l",
        "ankle_angle_l",
    ]  # fmt: skip
    expected_files = {"length.sto", "lengthening_speed.sto", "muscles.json"}
    expected_files |= {f"moment_arm_{c}.sto" for c in crossed}
    assert {p.name for p in out.iterdir()} == expected_files  # nothing else, no staging left
    model = load_model(model_path)
    for name in model.coordinate_names:
        theirs = opensim(f"MomentArm_{name}")
        if name not in crossed:
            np.testing.assert_array_equal(theirs.data, 0.0)  # OpenSim: no muscle crosses it
            continue
        arms = read_sto(out / f"moment_arm_{name}.sto")
        assert arms.labels == theirs.labels
        np.testing.assert_allclose(arms.data, theirs.data, rtol=0, atol=1e-4)
        assert np.abs(arms.data - theirs.data).max() < 1e-8
        assert np.abs(arms.data).max() > 0.01

    # Lengthening speeds: OpenSim's MuscleActuatorPower is −tendon force × lengthening speed,
    # with the coordinate speeds of its GCV splines; compare where the force is not tiny.
    speed = read_sto(out / "lengthening_speed.sto")
    power, force = opensim("MuscleActuatorPower").data, opensim("TendonForce").data
    loaded = force > 100.0
    assert loaded.sum() > 50
    np.testing.assert_allclose(speed.data[loaded], -power[loaded] / force[loaded], atol=1e-6)
    assert record["parameters"]["spline_degree"] == 5 and record["frames"] == 15
    assert record["coordinates"]["path"] == str(motion.resolve())


def test_analyze_muscles_writes_nothing_on_bad_input(reference_dir, tmp_path, capsys):
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    motion = read_sto(reference_dir / "gait10dof18musc" / "walk_ik.mot")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("untouched")
    short = tmp_path / "short.mot"
    write_sto(short, TimeSeriesTable(motion.time[:4], motion.labels, motion.data[:4], "q", True))
    argv = ["analyze", "muscles", "--model", str(model_path), "--out", str(out)]
    assert main([*argv, "--coordinates", str(short)]) == 2
    err = capsys.readouterr().err
    assert err == f"error: {short}: a degree-5 spline needs at least 6 frames\n"
    with_nan = motion.data.copy()
    with_nan[3, 2] = np.nan
    bad = tmp_path / "nan.mot"
    write_sto(bad, TimeSeriesTable(motion.time, motion.labels, with_nan, "q", True), version=3)
    assert main([*argv, "--coordinates", str(bad)]) == 2
    assert "NaN or infinite" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
    # a cubic spline is enough for 4 frames
    assert main([*argv, "--coordinates", str(short), "--spline-degree", "3"]) == 0
    assert (out / "length.sto").exists() and (out / "keep.txt").read_text() == "untouched"


def test_analyze_muscles_replaces_all_files_or_none(reference_dir, tmp_path, monkeypatch, capsys):
    """Into an existing directory: a failure while moving the files into place puts back the
    previous run's files and leaves no new one; a run that succeeds replaces them all."""
    import os

    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    motion = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    out = tmp_path / "new" / "muscles"
    argv = ["analyze", "muscles", "--model", str(model_path), "--coordinates", str(motion)]
    assert main([*argv, "--out", str(out)]) == 0  # a new directory (and its parent)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert len(before) == 9 and not list(out.parent.glob(".*"))  # no staging left
    (out / "length.sto").write_text("an earlier run")
    (out / "notes.txt").write_text("the user's")
    real_replace, moved_in = os.replace, []

    def failing_replace(source, target):  # os.replace, failing on the third file into out
        if Path(target).parent == out:
            moved_in.append(Path(target).name)
            if len(moved_in) == 3:
                raise OSError("disk full")
        real_replace(source, target)

    monkeypatch.setattr(os, "replace", failing_replace)
    assert main([*argv, "--out", str(out), "--spline-degree", "3"]) == 2
    assert capsys.readouterr().err.strip().endswith(f"error: {out}: cannot write (disk full)")
    monkeypatch.setattr(os, "replace", real_replace)
    assert moved_in[:3] == sorted(before)[:3] and moved_in[0] == "length.sto"  # in name order
    assert (out / "length.sto").read_text() == "an earlier run"
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != "length.sto"} == {
        **{k: v for k, v in before.items() if k != "length.sto"},
        "notes.txt": b"the user's",
    }
    assert not list(out.parent.glob(".*"))
    assert main([*argv, "--out", str(out), "--spline-degree", "3"]) == 0
    assert json.loads((out / "muscles.json").read_text())["parameters"]["spline_degree"] == 3
    assert (out / "length.sto").read_bytes() == before["length.sto"]  # speeds aside, the same
    assert (out / "notes.txt").read_text() == "the user's"
    capsys.readouterr()
    a_file = tmp_path / "file"
    a_file.write_text("")
    assert main([*argv, "--out", str(a_file)]) == 2
    assert capsys.readouterr().err == f"error: {a_file}: exists and is not a directory\n"


# ---------------------------------------------------------------------------------------------
# The default model, exported
# ---------------------------------------------------------------------------------------------


def test_exported_default_model_gives_opensim_the_same_lengths_and_moment_arms(tmp_path, capsys):
    out = tmp_path / "default_export.osim"
    assert main(["model", "export", "--out", str(out)]) == 0  # --model defaults to default
    assert "23 coordinates, 54 muscles, 22 markers" in capsys.readouterr().out
    model = load_model(DEFAULT_MODEL)
    Q = random_poses(model, 30, seed=21)  # the same file as the "default" case's, exported
    U = np.random.default_rng(9).normal(0.0, 1.0, Q.shape)
    ours = muscle_paths(model, Q, U)
    length, speed, arms = OpenSimPaths(out, model.coordinate_names, ours.muscles).evaluate(
        Q, U, ours.crossed
    )
    crossed = np.broadcast_to(ours.crossed, arms.shape)
    np.testing.assert_allclose(ours.length, length, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.speed, speed, rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(ours.moment_arms[crossed], arms[crossed], rtol=0, atol=TOLERANCE)
    # and the exported file read back here is the same model
    again = muscle_paths(load_model(out), Q, U)
    np.testing.assert_array_equal(again.crossed, ours.crossed)
    np.testing.assert_allclose(again.moment_arms, ours.moment_arms, rtol=0, atol=1e-15)
