"""Kinematics of histact.model against OpenSim 4.6 on the same .osim files.

Also holds the helpers the other ``test_model_*`` modules import: the OpenSim oracle
(:func:`opensim_kinematics`) and :func:`build_synthetic_model`, a small model OpenSim itself
writes with every joint type, rotated offset frames, a body-owned frame, a coordinate coupler,
a DeGrooteFregly2016 muscle over a WrapSphere and a CoordinateActuator.
"""

from __future__ import annotations

import numpy as np
import pytest

from histact.io.sto import read_sto
from histact.model import (
    body_transforms,
    complete_coordinates,
    coordinates_from_table,
    load_model,
    marker_positions,
    point_jacobians,
    station_positions,
)
from histact.model.model import COUPLED, ROTATIONAL, TRANSLATIONAL
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")

REFERENCE_MODELS = ("gait2354", "gait10dof18musc", "arm26")
POSES = 200
TOLERANCE_M = 1e-9  # the issue asks for 1e-5 m; the maths is the same, so ask for much more
MOTION_TYPES = {1: ROTATIONAL, 2: TRANSLATIONAL, 3: COUPLED}


def build_synthetic_model(path) -> None:
    """Write, with OpenSim's own API, a model exercising what the reference models do not."""
    vec = osim.Vec3
    model = osim.Model()
    model.setName("synthetic")
    bodies = {}

    def add(name, parent, joint_type, parent_at, parent_orientation, child_at, child_orientation):
        body = osim.Body(
            name,
            1.0 + len(bodies),
            vec(0.01, -0.1, 0.02),
            osim.Inertia(0.1, 0.2, 0.3, 0.01, 0.02, 0.03),
        )
        model.addBody(body)
        joint = joint_type(
            f"j_{name}",
            parent,
            vec(*parent_at),
            vec(*parent_orientation),
            body,
            vec(*child_at),
            vec(*child_orientation),
        )
        model.addJoint(joint)
        bodies[name] = body
        return body, joint

    ground = model.getGround()
    b1, _ = add(
        "b1",
        ground,
        osim.FreeJoint,
        (0.1, 0.9, -0.2),
        (0.3, -0.2, 0.5),
        (0, 0.05, 0.01),
        (0.1, 0.2, -0.3),
    )
    b2, _ = add(
        "b2", b1, osim.BallJoint, (0, -0.3, 0.1), (0, 0.4, 0), (0.02, 0.1, 0), (-0.2, 0, 0.1)
    )
    b3, _ = add("b3", b2, osim.GimbalJoint, (0, -0.4, 0), (0.1, 0.1, 0.1), (0, 0.2, 0), (0, 0, 0))
    b4, _ = add(
        "b4", b3, osim.UniversalJoint, (0.05, -0.3, 0), (0, 0, 0.7), (0, 0.1, 0.03), (0.3, 0, 0)
    )
    b5, _ = add("b5", b1, osim.PlanarJoint, (0.1, 0.2, 0), (0.2, 0, 0), (0, -0.1, 0), (0, -0.5, 0))
    b6, _ = add("b6", b5, osim.SliderJoint, (0, 0.1, 0), (0, 0, 0.4), (0, 0, 0), (0.1, 0, 0))
    b7, pin = add("b7", b6, osim.PinJoint, (0, 0.3, 0.1), (0.5, 0, 0), (0, -0.2, 0), (0, 0.3, 0))

    # A CustomJoint with non-orthogonal axes and every supported function type.
    transform = osim.SpatialTransform()

    def axis(index, coordinate, vector, function):
        transform_axis = transform.updTransformAxis(index)
        names = osim.ArrayStr()
        if coordinate:
            names.append(coordinate)
        transform_axis.setCoordinateNames(names)
        transform_axis.setAxis(vec(*vector))
        transform_axis.set_function(function)  # copies

    spline = osim.SimmSpline()
    for x, y in [(-1.5, 0.01), (-0.7, 0.03), (0.0, 0.02), (0.4, -0.01), (1.6, 0.0)]:
        spline.addPoint(x, y)
    piecewise = osim.PiecewiseLinearFunction()
    for x, y in [(-1.0, -0.2), (0.0, 0.1), (1.0, 0.5)]:
        piecewise.addPoint(x, y)
    multiplier = osim.MultiplierFunction(spline, 1.3)
    spline.thisown = False  # the MultiplierFunction owns it now
    axis(0, "c_flex", (0.1, 0.2, 1.0), osim.LinearFunction(1.0, 0.0))
    axis(1, "c_flex", (1.0, 0.05, 0.0), osim.PolynomialFunction(osim.Vector([0.1, -0.2, 0.3])))
    axis(2, "", (0.0, 1.0, 0.1), osim.Constant(0.25))
    axis(3, "c_flex", (1.0, 0.0, 0.0), multiplier)
    axis(4, "c_slide", (0.0, 1.0, 0.0), osim.LinearFunction(1.0, 0.0))
    axis(5, "c_scaled", (0.0, 0.2, 1.0), piecewise)  # only through a nonlinear function: coupled
    b8 = osim.Body("b8", 0.5, vec(0, 0, 0), osim.Inertia(0.01, 0.01, 0.01))
    model.addBody(b8)
    model.addJoint(
        osim.CustomJoint(
            "j_b8",
            b7,
            vec(0, -0.3, 0),
            vec(0, 0.2, 0.1),
            b8,
            vec(0.01, 0.05, 0),
            vec(0, 0, -0.2),
            transform,
        )
    )
    b9, _ = add("b9", b8, osim.WeldJoint, (0.1, 0.1, 0.1), (0.3, 0.2, 0.1), (0, 0, 0), (0, 0.1, 0))

    site = osim.PhysicalOffsetFrame(
        "b3_site",
        b3,
        osim.Transform(osim.Rotation(0.4, osim.CoordinateAxis(1)), vec(0.03, -0.1, 0.02)),
    )
    b3.addComponent(site)
    for name, parent, location in [
        ("m_b1", b1, (0.1, 0.2, 0.3)),
        ("m_site", site, (0.02, 0.01, -0.05)),
        ("m_b8", b8, (0.0, -0.1, 0.05)),
        ("m_b9", b9, (0.05, 0.0, 0.0)),
        ("m_b4", b4, (0.0, -0.2, 0.0)),
        ("m_b6", b6, (0.01, 0.01, 0.01)),
    ]:
        model.addMarker(osim.Marker(name, parent, vec(*location)))

    # c_slide = 0.9 · spline(pin angle)
    coupler = osim.CoordinateCouplerConstraint()
    coupler.setName("slide_follows_pin")
    names = osim.ArrayStr()
    names.append(pin.get_coordinates(0).getName())
    coupler.setIndependentCoordinateNames(names)
    coupler.setDependentCoordinateName("c_slide")
    coupling = osim.SimmSpline()
    for x, y in [(-3.2, -0.05), (-1.0, 0.0), (0.5, 0.04), (3.2, 0.08)]:
        coupling.addPoint(x, y)
    coupler.setFunction(coupling)
    coupling.thisown = False
    osim.PropertyHelper.setValueDouble(0.9, coupler.updPropertyByName("scale_factor"))
    model.addConstraint(coupler)

    sphere = osim.WrapSphere()
    sphere.setName("ball")
    sphere.set_radius(0.04)
    sphere.set_translation(vec(0.0, -0.2, 0.0))
    b7.addWrapObject(sphere)
    muscle = osim.DeGrooteFregly2016Muscle()
    muscle.setName("dgf")
    muscle.set_max_isometric_force(321.0)
    muscle.set_optimal_fiber_length(0.07)
    muscle.set_tendon_slack_length(0.11)
    muscle.set_active_force_width_scale(1.2)
    muscle.addNewPathPoint("origin", b6, vec(0.02, 0.05, 0.0))
    muscle.addNewPathPoint("insertion", b8, vec(0.01, -0.05, 0.02))
    muscle.updGeometryPath().addPathWrap(sphere)
    model.addForce(muscle)
    actuator = osim.CoordinateActuator(pin.get_coordinates(0).getName())
    actuator.setName("pin_motor")
    actuator.setOptimalForce(25.0)
    model.addForce(actuator)
    model.finalizeConnections()
    model.printToXML(str(path))


def opensim_kinematics(path, coordinate_names, Q):
    """OpenSim's body origins/rotations and marker locations for every row of ``Q``.

    One model and state; for each pose every coordinate is set (unlocked, not clamped, no
    assembly), then ``realizePosition``. Returns body names, positions (frames × bodies × 3),
    rotations (frames × bodies × 3 × 3), marker names, marker positions and, for each frame,
    the largest position-constraint error (a coupler's residual).
    """
    model = osim.Model(str(path))
    state = model.initSystem()
    coordinate_set = model.getCoordinateSet()
    coordinates = [coordinate_set.get(name) for name in coordinate_names]
    for coordinate in coordinates:
        coordinate.setLocked(state, False)
    bodies = [model.getBodySet().get(i) for i in range(model.getBodySet().getSize())]
    markers = [model.getMarkerSet().get(i) for i in range(model.getMarkerSet().getSize())]
    frames = len(Q)
    origins = np.zeros((frames, len(bodies), 3))
    rotations = np.zeros((frames, len(bodies), 3, 3))
    marker_locations = np.zeros((frames, len(markers), 3))
    constraint_error = np.zeros(frames)
    for f, pose in enumerate(Q):
        for coordinate, value in zip(coordinates, pose, strict=True):
            coordinate.setValue(state, float(value), False)
        model.realizePosition(state)
        for b, body in enumerate(bodies):
            origins[f, b] = body.getPositionInGround(state).to_numpy()
            rotation = body.getTransformInGround(state).R()
            rotations[f, b] = [[rotation.get(i, j) for j in range(3)] for i in range(3)]
        for m, marker in enumerate(markers):
            marker_locations[f, m] = marker.getLocationInGround(state).to_numpy()
        qerr = state.getQErr()
        constraint_error[f] = max((abs(qerr.get(i)) for i in range(qerr.size())), default=0.0)
    return {
        "bodies": [body.getName() for body in bodies],
        "origins": origins,
        "rotations": rotations,
        "markers": [marker.getName() for marker in markers],
        "marker_locations": marker_locations,
        "constraint_error": constraint_error,
        "coordinate_order": [
            coordinate_set.get(i).getName() for i in range(coordinate_set.getSize())
        ],
        "motion_types": [
            MOTION_TYPES[int(coordinate_set.get(i).getMotionType())]
            for i in range(coordinate_set.getSize())
        ],
    }


def random_poses(model, frames: int, seed: int = 0) -> np.ndarray:
    """Independent coordinates uniform within their ranges (at most ±3 for the synthetic
    model's ±10 defaults), dependent ones from the couplers."""
    rng = np.random.default_rng(seed)
    low, high = model.ranges[~model.dependent].T
    low, high = np.maximum(low, -3.0), np.minimum(high, 3.0)
    return complete_coordinates(model, rng.uniform(low, high, (frames, low.size)))


@pytest.fixture(scope="session")
def synthetic_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "synthetic.osim"
    build_synthetic_model(path)
    return path


@pytest.fixture(scope="module", params=(*REFERENCE_MODELS, "synthetic"))
def case(request, reference_dir, synthetic_path):
    """(model, Q, OpenSim's answers) for one model over POSES random poses."""
    if request.param == "synthetic":
        path = synthetic_path
    else:
        path = reference_dir / "models" / f"{request.param}.osim"
    model = load_model(path)
    Q = random_poses(model, POSES, seed=len(request.param))
    return request.param, model, Q, opensim_kinematics(path, model.coordinate_names, Q)


def test_body_origins_and_rotations_equal_opensims(case):
    _, model, Q, oracle = case
    R, p = body_transforms(model, Q)
    order = [model.body_index(body) for body in oracle["bodies"]]
    assert model.bodies[0].name == "ground" and len(order) == len(model.bodies) - 1
    np.testing.assert_allclose(p[:, order], oracle["origins"], rtol=0, atol=TOLERANCE_M)
    np.testing.assert_allclose(R[:, order], oracle["rotations"], rtol=0, atol=1e-12)
    assert R.shape == (POSES, len(model.bodies), 3, 3) and p.shape == (POSES, len(model.bodies), 3)
    np.testing.assert_array_equal(p[:, 0], 0.0)


def test_marker_positions_equal_opensims(case):
    name, model, Q, oracle = case
    if name == "gait2354":
        assert model.markers == () and oracle["markers"] == []
        return
    assert list(model.marker_names) == oracle["markers"]
    positions = marker_positions(model, Q)
    assert positions.shape == (POSES, len(model.markers), 3)
    np.testing.assert_allclose(positions, oracle["marker_locations"], rtol=0, atol=TOLERANCE_M)


def test_coordinate_order_and_motion_types_follow_opensim(case):
    _, model, _, oracle = case
    assert list(model.coordinate_names) == oracle["coordinate_order"]
    assert [c.motion_type for c in model.coordinates] == oracle["motion_types"]


def test_coupled_coordinates_satisfy_opensims_constraint(case):
    name, model, Q, oracle = case
    if name != "synthetic":
        assert model.couplers == ()
        return
    assert model.dependent.sum() == 1
    assert oracle["constraint_error"].max() < 1e-12
    # A dependent column given as NaN, or left out, is computed; a given value is kept.
    k = model.coordinate_index("c_slide")
    partial = Q.copy()
    partial[:, k] = np.nan
    np.testing.assert_array_equal(complete_coordinates(model, partial), Q)
    np.testing.assert_array_equal(complete_coordinates(model, Q[:, ~model.dependent]), Q)


def test_point_jacobians_match_central_differences(case):
    _, model, Q, _ = case
    Q = Q[:10]
    rng = np.random.default_rng(3)
    bodies = np.arange(len(model.bodies))
    locations = rng.normal(0.0, 0.1, (bodies.size, 3))
    positions, jacobian = point_jacobians(model, Q, bodies, locations)
    np.testing.assert_allclose(positions, station_positions(model, Q, bodies, locations), atol=0)
    step = 1e-6
    for k in range(Q.shape[1]):
        shift = np.zeros(Q.shape[1])
        shift[k] = step
        numeric = (
            station_positions(model, Q + shift, bodies, locations)
            - station_positions(model, Q - shift, bodies, locations)
        ) / (2 * step)
        np.testing.assert_allclose(jacobian[..., k], numeric, rtol=0, atol=1e-8)
    # With respect to the independent coordinates, couplers followed.
    _, reduced = point_jacobians(model, Q, bodies, locations, independent=True)
    independent = Q[:, ~model.dependent]
    for j in range(independent.shape[1]):
        shift = np.zeros(independent.shape[1])
        shift[j] = step
        numeric = (
            station_positions(model, independent + shift, bodies, locations)
            - station_positions(model, independent - shift, bodies, locations)
        ) / (2 * step)
        np.testing.assert_allclose(reduced[..., j], numeric, rtol=0, atol=1e-8)


def test_coordinates_from_a_mot_file_follow_opensims_degree_conversion(reference_dir):
    """walk_ik.mot (inDegrees=yes): rotational columns in degrees, pelvis_tx/ty in metres."""
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    motion_path = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    model = load_model(model_path)
    table = read_sto(motion_path)
    assert table.in_degrees
    Q = coordinates_from_table(model, table, source=motion_path)

    opensim_model = osim.Model(str(model_path))
    opensim_model.initSystem()
    storage = osim.Storage(str(motion_path))
    opensim_model.getSimbodyEngine().convertDegreesToRadians(storage)
    labels = storage.getColumnLabels()
    expected = np.zeros_like(Q)
    for i, name in enumerate(model.coordinate_names):
        column = osim.ArrayDouble()
        storage.getDataColumn(labels.get(labels.findIndex(name)), column)
        expected[:, i] = [column.get(r) for r in range(column.getSize())]
    np.testing.assert_allclose(Q, expected, rtol=1e-15, atol=1e-15)
    # The same values under OpenSim 4 state-path labels, with one coordinate left out.
    paths = tuple(
        f"{model.coordinate(label).path}/value" if label in model.coordinate_names else label
        for label in table.labels
    )
    keep = [i for i, label in enumerate(paths) if not label.endswith("/lumbar_extension/value")]
    renamed = TimeSeriesTable(
        table.time, tuple(paths[i] for i in keep), table.data[:, keep], in_degrees=True
    )
    again = coordinates_from_table(model, renamed)
    lumbar = model.coordinate_index("lumbar_extension")
    np.testing.assert_array_equal(np.delete(again, lumbar, 1), np.delete(Q, lumbar, 1))
    np.testing.assert_array_equal(
        again[:, lumbar], model.coordinate("lumbar_extension").default_value
    )


def test_only_rotational_coordinates_are_converted_from_degrees(synthetic_path, tmp_path):
    """As OpenSim's convertDegreesToRadians: translational and coupled columns stay as given."""
    from histact.io.sto import write_sto

    model = load_model(synthetic_path)
    assert model.coordinate("c_scaled").motion_type == COUPLED
    Q = random_poses(model, 5, seed=9)
    independent = ~model.dependent
    in_file = np.where(model.rotational, np.rad2deg(Q), Q)[:, independent]
    labels = tuple(np.array(model.coordinate_names)[independent])
    table = TimeSeriesTable(np.arange(5) * 0.01, labels, in_file, "q", in_degrees=True)
    path = tmp_path / "q.mot"
    write_sto(path, table)
    ours = coordinates_from_table(model, read_sto(path))

    opensim_model = osim.Model(str(synthetic_path))
    opensim_model.initSystem()
    storage = osim.Storage(str(path))
    opensim_model.getSimbodyEngine().convertDegreesToRadians(storage)
    for name in labels:
        column = osim.ArrayDouble()
        storage.getDataColumn(name, column)
        k = model.coordinate_index(name)
        np.testing.assert_allclose(
            ours[:, k], [column.get(r) for r in range(5)], rtol=1e-15, atol=1e-15
        )
    np.testing.assert_allclose(ours, Q, rtol=1e-14, atol=1e-15)
