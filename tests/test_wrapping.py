"""Wrap-object geometry (histact.model.wrapping) against OpenSim 4.6 as the oracle.

Every comparison builds a small model with the opensim API, poses it, and takes the path length
from ``GeometryPath.getLength``; the path points and wrap frames are read from OpenSim's own
frames, so only the wrap geometry is under test. Poses mix four kinds of segments, in the wrap
frame: anywhere in a box (mostly unwrapped), crossing the object, passing near-tangent to its
surface, and starting just outside its surface.
"""

from __future__ import annotations

import numpy as np
import opensim as osim
import pytest

from histact.errors import HistactError
from histact.model import wrapping as wr

WRAP_ROTATION = (0.3, -0.2, 0.5)
WRAP_TRANSLATION = (0.01, 0.02, -0.03)
N_PER_MODE = 60  # x 4 sampling modes = 240 poses per case
CYL_SPHERE_TOL = 1e-6
ELLIPSOID_TOL = 1e-5


# --------------------------------------------------------------------------------------------
# OpenSim helpers
# --------------------------------------------------------------------------------------------


def _vec(v) -> np.ndarray:
    return np.array([v.get(i) for i in range(3)])


def _mat(r) -> np.ndarray:
    return np.array([[r.get(i, j) for j in range(3)] for i in range(3)])


def _make_wrap(kind, name, dims, quadrant, rotation=WRAP_ROTATION, translation=WRAP_TRANSLATION):
    if kind == "cylinder":
        wo = osim.WrapCylinder()
        wo.set_radius(dims[0])
        wo.set_length(dims[1])
    elif kind == "sphere":
        wo = osim.WrapSphere()
        wo.set_radius(dims[0])
    else:
        wo = osim.WrapEllipsoid()
        wo.set_dimensions(osim.Vec3(*dims))
    wo.setName(name)
    wo.set_quadrant(quadrant)
    wo.set_xyz_body_rotation(osim.Vec3(*rotation))
    wo.set_translation(osim.Vec3(*translation))
    return wo


class FreePointModel:
    """Ground plus two bodies on FreeJoints carrying the first and last path points.

    ``middle`` adds fixed via points on ground between them; ``wraps`` are (wrap object, method,
    range) attached to ground; ``conditional`` makes the first middle point a
    ConditionalPathPoint active for jA_coord_0 (a rotation of body A) in [-0.5, 0.5].
    """

    def __init__(self, wraps, middle=(), conditional=False):
        self.model = osim.Model()
        ground = self.model.getGround()
        bodies = []
        for name in ("A", "B"):
            body = osim.Body(name, 1.0, osim.Vec3(0), osim.Inertia(1, 1, 1))
            joint = osim.FreeJoint(
                "j" + name, ground, osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0), osim.Vec3(0)
            )
            self.model.addBody(body)
            self.model.addJoint(joint)
            bodies.append(body)
        self.wrap_objects = []
        for wo, _, _ in wraps:
            ground.addWrapObject(wo)
            self.wrap_objects.append(wo)
        self.actuator = osim.PathActuator()
        self.actuator.setName("act")
        path = self.actuator.updGeometryPath()
        path.appendNewPathPoint("p_first", bodies[0], osim.Vec3(0))
        for k, loc in enumerate(middle):
            if conditional and k == 0:
                point = osim.ConditionalPathPoint()
                point.setName("p_cond")
                point.setParentFrame(ground)
                point.set_location(osim.Vec3(*loc))
                point.setCoordinate(self.model.getCoordinateSet().get("jA_coord_0"))
                point.setRangeMin(-0.5)
                point.setRangeMax(0.5)
                path.updPathPointSet().adoptAndAppend(point)
            else:
                path.appendNewPathPoint(f"p_mid{k}", ground, osim.Vec3(*loc))
        path.appendNewPathPoint("p_last", bodies[1], osim.Vec3(0))
        for wo, method, rng in wraps:
            path.addPathWrap(wo)
            pw = path.updWrapSet().get(path.getWrapSet().getSize() - 1)
            pw.set_method(method)
            pw.set_range(0, rng[0])
            pw.set_range(1, rng[1])
        self.model.addForce(self.actuator)
        self.state = self.model.initSystem()
        self.coords = self.model.getCoordinateSet()

    def evaluate(self, first_g, last_g, rotation_a=None):
        """Pose the bodies; return OpenSim's lengths and the inputs read back from OpenSim."""
        n = len(first_g)
        path = self.actuator.getGeometryPath()
        pps = path.getPathPointSet()
        lengths = np.empty(n)
        points = np.empty((n, pps.getSize(), 3))
        active = np.empty((n, pps.getSize()), dtype=bool)
        wrap_rot = np.empty((n, len(self.wrap_objects), 3, 3))
        wrap_org = np.empty((n, len(self.wrap_objects), 3))
        st = self.state
        for k in range(n):
            for j in range(3):
                self.coords.get(3 + j).setValue(st, float(first_g[k, j]), False)
                self.coords.get(9 + j).setValue(st, float(last_g[k, j]), False)
            if rotation_a is not None:
                self.coords.get(0).setValue(st, float(rotation_a[k]), False)
            self.model.realizePosition(st)
            for j in range(pps.getSize()):
                points[k, j] = _vec(pps.get(j).getLocationInGround(st))
                active[k, j] = pps.get(j).isActive(st)
            for w, wo in enumerate(self.wrap_objects):
                body_in_ground = wo.getFrame().getTransformInGround(st)
                pose = wo.getTransform()
                rb, ob = _mat(body_in_ground.R()), _vec(body_in_ground.p())
                wrap_rot[k, w] = rb @ _mat(pose.R())
                wrap_org[k, w] = rb @ _vec(pose.p()) + ob
            lengths[k] = path.getLength(st)
        return lengths, points, active, wrap_rot, wrap_org


def _to_wrap_frame(points_g, rot, org):
    return np.einsum("nji,nj->ni", rot, points_g - org)


def _sample_segments(kind, dims, rng):
    """p, s in the wrap frame: box / crossing / near-tangent / close-to-surface segments."""
    blocks = []
    for mode in ("box", "cross", "tangent", "close"):
        p = np.empty((N_PER_MODE, 3))
        s = np.empty((N_PER_MODE, 3))
        for k in range(N_PER_MODE):
            if mode == "box":
                a, b = rng.uniform(-4, 4, 3), rng.uniform(-4, 4, 3)
            elif mode == "cross":
                a = rng.normal(size=3)
                a *= rng.uniform(1.05, 4) / np.linalg.norm(a)
                b = -a * rng.uniform(0.5, 2) + rng.normal(size=3) * rng.uniform(0.2, 1.5)
            elif mode == "tangent":
                d = rng.normal(size=3)
                d /= np.linalg.norm(d)
                c = rng.normal(size=3)
                c -= d * np.dot(c, d)
                c *= rng.uniform(0.97, 1.03) / np.linalg.norm(c)
                a, b = c - d * rng.uniform(0.3, 3), c + d * rng.uniform(0.3, 3)
            else:
                a = rng.normal(size=3)
                a *= rng.uniform(1.0005, 1.02) / np.linalg.norm(a)
                b = rng.normal(size=3)
                b *= rng.uniform(1.0005, 3) / np.linalg.norm(b)
            p[k], s[k] = a, b
        if kind == "cylinder":
            radius, length = dims
            p *= radius
            s *= radius
            if mode in ("box", "cross"):
                p[:, 2] = rng.uniform(-1, 1, N_PER_MODE) * length
                s[:, 2] = rng.uniform(-1, 1, N_PER_MODE) * length
            else:
                p[:, 2] *= 0.5 * length / radius
                s[:, 2] *= 0.5 * length / radius
        elif kind == "sphere":
            p *= dims[0]
            s *= dims[0]
        else:
            p *= np.asarray(dims)
            s *= np.asarray(dims)
        blocks.append((p, s))
    return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


def _single_wrap_case(kind, dims, quadrant, method="hybrid", extra_far_wrap=False, seed=0):
    """OpenSim lengths for sampled segments over one wrap object (plus an optional far sphere)."""
    rng = np.random.default_rng(seed)
    wraps = [(_make_wrap(kind, "wo", dims, quadrant), method, (-1, -1))]
    if extra_far_wrap:  # never touched: only makes the PathWrapSet hold two entries
        far = _make_wrap("sphere", "far", (0.01,), "all", (0, 0, 0), (50.0, 50.0, 50.0))
        wraps.append((far, "hybrid", (-1, -1)))
    model = FreePointModel(wraps)
    p_w, s_w = _sample_segments(kind, dims, rng)
    rot = wr.body_fixed_xyz_rotation(WRAP_ROTATION)
    p_g = p_w @ rot.T + np.asarray(WRAP_TRANSLATION)
    s_g = s_w @ rot.T + np.asarray(WRAP_TRANSLATION)
    lengths, points, _, wrap_rot, wrap_org = model.evaluate(p_g, s_g)
    # the segment as OpenSim's frames place it, in the wrap frame
    p_in = _to_wrap_frame(points[:, 0], wrap_rot[:, 0], wrap_org[:, 0])
    s_in = _to_wrap_frame(points[:, -1], wrap_rot[:, 0], wrap_org[:, 0])
    return p_in, s_in, lengths, (points, wrap_rot, wrap_org, [w for w, _, _ in wraps])


def _assert_lengths(ours, theirs, tol, allow_nan=False):
    nan_ours, nan_theirs = np.isnan(ours), np.isnan(theirs)
    np.testing.assert_array_equal(nan_ours, nan_theirs)
    if not allow_nan:
        assert not nan_theirs.any()
    finite = ~nan_theirs
    err = np.abs(ours[finite] - theirs[finite])
    assert err.max() < tol, f"max error {err.max():.3g} m at frame {np.argmax(err)}"
    return err.max()


# --------------------------------------------------------------------------------------------
# One wrap object, one segment
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("quadrant", "dims"),
    [("all", (0.05, 0.3)), ("+x", (0.05, 0.3)), ("-y", (0.05, 0.1))],
)
def test_cylinder_matches_opensim(quadrant, dims):
    p, s, lengths, _ = _single_wrap_case("cylinder", dims, quadrant, seed=1)
    result = wr.wrap_cylinder(p, s, dims[0], dims[1], quadrant)
    _assert_lengths(result.path_length(p, s), lengths, CYL_SPHERE_TOL)
    counts = np.bincount(result.status, minlength=4)
    assert counts[wr.NO_WRAP] > 20 and counts[wr.INSIDE_RADIUS] > 20
    assert counts[wr.WRAPPED] + counts[wr.MANDATORY_WRAP] > 60
    if quadrant != "all":
        assert counts[wr.WRAPPED] > 10  # quadrant-only wraps of lines that miss the cylinder
    # tangent points lie on the cylinder surface
    on = result.wrapped
    np.testing.assert_allclose(np.hypot(result.r1[on, 0], result.r1[on, 1]), dims[0], rtol=1e-9)
    np.testing.assert_allclose(np.hypot(result.r2[on, 0], result.r2[on, 1]), dims[0], rtol=1e-9)


def test_cylinder_finite_length_and_short_cylinder():
    """Segments passing beside the ends of a short cylinder do not wrap (both tangent points
    beyond length / 2); OpenSim agrees frame by frame."""
    dims = (0.05, 0.02)
    p, s, lengths, _ = _single_wrap_case("cylinder", dims, "all", seed=7)
    result = wr.wrap_cylinder(p, s, *dims)
    _assert_lengths(result.path_length(p, s), lengths, CYL_SPHERE_TOL)
    on = result.wrapped
    beyond = (np.abs(result.r1[on, 2]) > 0.01) & (np.abs(result.r2[on, 2]) > 0.01)
    assert not beyond.any()


@pytest.mark.parametrize("quadrant", ["all", "-x"])
def test_cylinder_with_several_pathwraps_adjusts_tangent_points(quadrant):
    """With two PathWraps OpenSim slides the cylinder's tangent points to tangency
    (``single_wrap=False``); both the single-segment function and the path function match."""
    dims = (0.05, 0.3)
    p, s, lengths, (points, rot, org, _) = _single_wrap_case(
        "cylinder", dims, quadrant, extra_far_wrap=True, seed=2
    )
    adjusted = wr.wrap_cylinder(p, s, dims[0], dims[1], quadrant, single_wrap=False)
    _assert_lengths(adjusted.path_length(p, s), lengths, CYL_SPHERE_TOL)
    plain = wr.wrap_cylinder(p, s, dims[0], dims[1], quadrant, single_wrap=True)
    assert np.abs(plain.path_length(p, s) - lengths).max() > 1e-5  # the adjustment matters
    specs = [
        wr.PathWrapSpec(
            wr.WrapSurface("cylinder", radius=dims[0], length=dims[1], quadrant=quadrant)
        ),
        wr.PathWrapSpec(wr.WrapSurface("sphere", radius=0.01)),
    ]
    path = wr.compute_wrapped_path(points, specs, [rot[:, 0], rot[:, 1]], [org[:, 0], org[:, 1]])
    _assert_lengths(path.length, lengths, CYL_SPHERE_TOL)
    assert not path.wrapped[:, 1].any()


@pytest.mark.parametrize("quadrant", ["all", "+x", "-z"])
def test_sphere_matches_opensim(quadrant):
    radius = 0.05
    p, s, lengths, _ = _single_wrap_case("sphere", (radius,), quadrant, seed=3)
    result = wr.wrap_sphere(p, s, radius, quadrant)
    # OpenSim's history-dependent branch (line through the centre) is excluded; see below
    d = (p - s) / np.linalg.norm(p - s, axis=1, keepdims=True)
    n2 = s / np.linalg.norm(s, axis=1, keepdims=True)
    degenerate = np.linalg.norm(np.cross(d, n2), axis=1) < 1e-5
    assert degenerate.sum() <= 2
    keep = ~degenerate
    _assert_lengths(result.path_length(p, s)[keep], lengths[keep], CYL_SPHERE_TOL)
    counts = np.bincount(result.status, minlength=4)
    assert counts[wr.NO_WRAP] > 20 and counts[wr.WRAPPED] + counts[wr.MANDATORY_WRAP] > 100
    if quadrant != "all":
        assert counts[wr.MANDATORY_WRAP] > 50 and counts[wr.WRAPPED] > 5
        # far-side wraps: OpenSim's arc length is negative there, kept as is
        assert (result.arc_length < 0).any()
    on = result.wrapped
    np.testing.assert_allclose(np.linalg.norm(result.r1[on], axis=1), radius, rtol=1e-9)


def test_sphere_line_through_centre_uses_symmetric_plane():
    """OpenSim reuses the previous evaluation's tangent points when the line passes through the
    centre; here any plane through the line gives the same (exact) wrap."""
    radius = 0.05
    p = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
    s = np.array([[-0.15, 1e-9, 0.0], [0.0, -0.08, 1e-12]])
    result = wr.wrap_sphere(p, s, radius)
    dp, ds = np.linalg.norm(p, axis=1), np.linalg.norm(s, axis=1)
    expected = (
        np.sqrt(dp**2 - radius**2)
        + np.sqrt(ds**2 - radius**2)
        + radius * (np.pi - np.arccos(radius / dp) - np.arccos(radius / ds))
    )
    np.testing.assert_allclose(result.path_length(p, s), expected, rtol=1e-9)
    assert (result.status == wr.WRAPPED).all()


@pytest.mark.parametrize(
    ("quadrant", "dims", "method"),
    [
        ("all", (0.05, 0.03, 0.04), "hybrid"),
        ("+y", (0.05, 0.03, 0.04), "hybrid"),
        ("-x", (0.02, 0.03, 0.06), "hybrid"),
        ("z", (0.05, 0.03, 0.04), "midpoint"),
        ("all", (0.05, 0.03, 0.04), "axial"),
    ],
)
def test_ellipsoid_matches_opensim(quadrant, dims, method):
    p, s, lengths, _ = _single_wrap_case("ellipsoid", dims, quadrant, method=method, seed=4)
    result = wr.wrap_ellipsoid(p, s, dims, quadrant, method=method)
    # OpenSim's far-side wraps of a constrained ellipsoid can give NaN (a plane-section ray misses
    # the surface); those frames must be NaN here too
    _assert_lengths(result.path_length(p, s), lengths, ELLIPSOID_TOL, allow_nan=quadrant != "all")
    counts = np.bincount(result.status, minlength=4)
    assert counts[wr.NO_WRAP] > 20 and counts[wr.MANDATORY_WRAP] > 100
    on = result.wrapped & np.isfinite(result.arc_length)
    quadric = ((result.r1[on] / np.asarray(dims)) ** 2).sum(axis=1)
    np.testing.assert_allclose(quadric, 1.0, atol=1e-3)  # OpenSim's tangent-point tolerance


# --------------------------------------------------------------------------------------------
# Paths with several points and wraps
# --------------------------------------------------------------------------------------------


def test_path_with_several_wraps_ranges_and_conditional_point():
    """Four points (one conditional), three wrap objects (cylinder with quadrant, sphere,
    ellipsoid limited to points 2..3): compute_wrapped_path reproduces applyWrapObjects,
    including the frames where the first wrap misses while the last point is inside the sphere
    (OpenSim then swaps the first two wraps)."""
    rng = np.random.default_rng(5)
    wraps = [
        (
            _make_wrap("cylinder", "cyl", (0.03, 0.2), "+x", (0.1, 0.2, 0.0), (0.0, 0.0, 0.0)),
            "hybrid",
            (-1, -1),
        ),
        (
            _make_wrap("sphere", "sph", (0.06,), "all", (0.0, 0.0, 0.0), (0.38, 0.0, 0.0)),
            "hybrid",
            (-1, -1),
        ),
        (
            _make_wrap(
                "ellipsoid", "ell", (0.02, 0.015, 0.025), "-y", (0.3, 0.0, 0.2), (0.16, 0.0, 0.0)
            ),
            "hybrid",
            (2, 3),
        ),
    ]
    model = FreePointModel(wraps, middle=[(0.1, 0.06, 0.01), (0.22, -0.06, 0.0)], conditional=True)
    n = 300
    first = np.column_stack(
        [rng.uniform(-0.15, 0.05, n), rng.uniform(-0.1, 0.1, n), rng.uniform(-0.08, 0.08, n)]
    )
    last = np.column_stack(
        [rng.uniform(0.3, 0.5, n), rng.uniform(-0.1, 0.1, n), rng.uniform(-0.08, 0.08, n)]
    )
    rotation_a = rng.uniform(-1.0, 1.0, n)
    lengths, points, active, rot, org = model.evaluate(first, last, rotation_a)
    assert 50 < active[:, 1].sum() < n - 50  # the conditional point switches
    specs = [
        wr.PathWrapSpec(wr.WrapSurface("cylinder", radius=0.03, length=0.2, quadrant="+x")),
        wr.PathWrapSpec(wr.WrapSurface("sphere", radius=0.06)),
        wr.PathWrapSpec(
            wr.WrapSurface("ellipsoid", dimensions=(0.02, 0.015, 0.025), quadrant="-y"),
            range=(2, 3),
        ),
    ]
    path = wr.compute_wrapped_path(
        points, specs, [rot[:, w] for w in range(3)], [org[:, w] for w in range(3)], active
    )
    _assert_lengths(path.length, lengths, ELLIPSOID_TOL)
    assert path.wrapped.sum(axis=0).min() > 20  # every wrap object takes part
    assert (path.wrapped.sum(axis=1) >= 2).sum() > 20  # and several at once


def test_arm26_muscle_lengths_match_opensim(reference_dir):
    """The real acceptance test: arm26's six muscles (WrapCylinder and WrapEllipsoid, TRIlong
    with three PathWraps, BIClong with a range) at random shoulder and elbow angles."""
    model = osim.Model(str(reference_dir / "models" / "arm26.osim"))
    state = model.initSystem()
    coords = model.getCoordinateSet()
    shoulder, elbow = coords.get("r_shoulder_elev"), coords.get("r_elbow_flex")
    rng = np.random.default_rng(6)
    n = 250
    q = np.column_stack(
        [
            rng.uniform(shoulder.getRangeMin(), shoulder.getRangeMax(), n),
            rng.uniform(elbow.getRangeMin(), elbow.getRangeMax(), n),
        ]
    )
    muscles = model.getMuscles()
    records = {}
    for k in range(n):
        shoulder.setValue(state, float(q[k, 0]), False)
        elbow.setValue(state, float(q[k, 1]), False)
        model.realizePosition(state)
        for i in range(muscles.getSize()):
            path = muscles.get(i).getGeometryPath()
            rec = records.setdefault(
                muscles.get(i).getName(), {"pts": [], "rot": [], "org": [], "len": [], "path": path}
            )
            pps = path.getPathPointSet()
            rec["pts"].append(
                [_vec(pps.get(j).getLocationInGround(state)) for j in range(pps.getSize())]
            )
            rots, orgs = [], []
            for w in range(path.getWrapSet().getSize()):
                wo = path.getWrapSet().get(w).getWrapObject()
                body_in_ground = wo.getFrame().getTransformInGround(state)
                rb, ob = _mat(body_in_ground.R()), _vec(body_in_ground.p())
                rots.append(rb @ _mat(wo.getTransform().R()))
                orgs.append(rb @ _vec(wo.getTransform().p()) + ob)
            rec["rot"].append(rots)
            rec["org"].append(orgs)
            rec["len"].append(path.getLength(state))
    assert set(records) == {"TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"}
    for name, rec in records.items():
        path = rec["path"]
        specs = []
        for w in range(path.getWrapSet().getSize()):
            pw = path.getWrapSet().get(w)
            wo = pw.getWrapObject()
            kind = wo.getConcreteClassName()
            if kind == "WrapCylinder":
                cyl = osim.WrapCylinder.safeDownCast(wo)
                surface = wr.WrapSurface(
                    kind,
                    radius=cyl.get_radius(),
                    length=cyl.get_length(),
                    quadrant=wo.get_quadrant(),
                )
            else:
                ell = osim.WrapEllipsoid.safeDownCast(wo)
                surface = wr.WrapSurface(
                    kind, dimensions=tuple(_vec(ell.get_dimensions())), quadrant=wo.get_quadrant()
                )
            specs.append(
                wr.PathWrapSpec(surface, pw.get_method(), (pw.get_range(0), pw.get_range(1)))
            )
        rot, org = np.array(rec["rot"]), np.array(rec["org"])
        result = wr.compute_wrapped_path(
            np.array(rec["pts"]),
            specs,
            [rot[:, w] for w in range(len(specs))],
            [org[:, w] for w in range(len(specs))],
        )
        _assert_lengths(result.length, np.array(rec["len"]), ELLIPSOID_TOL)
        if specs:
            assert result.wrapped.any(axis=0).all(), name  # every wrap is exercised
            assert (~result.wrapped).any(axis=0).all(), name


# --------------------------------------------------------------------------------------------
# Interface and conventions
# --------------------------------------------------------------------------------------------


def test_body_fixed_xyz_rotation_matches_opensim_pose():
    wo = _make_wrap("sphere", "s", (0.05,), "all", (1.3753, -0.2946, 2.4360), (0.0, 0.0, 0.0))
    model = osim.Model()
    model.getGround().addWrapObject(wo)
    model.initSystem()
    np.testing.assert_allclose(
        wr.body_fixed_xyz_rotation((1.3753, -0.2946, 2.4360)),
        _mat(wo.getTransform().R()),
        atol=1e-14,
    )


def test_quadrant_and_method_names():
    assert wr.parse_quadrant("x") == wr.parse_quadrant("+X") == (0, 1)
    assert wr.parse_quadrant("-z") == (2, -1)
    assert wr.parse_quadrant("Unassigned")[1] == wr.parse_quadrant("All")[1] == 0
    with pytest.raises(HistactError, match="quadrant 'xy'"):
        wr.parse_quadrant("xy")
    assert wr.parse_wrap_method("AXIAL") == "axial"
    with pytest.raises(HistactError, match="wrap method"):
        wr.parse_wrap_method("geodesic")
    with pytest.raises(HistactError, match="not supported"):
        wr.WrapSurface("torus", radius=1.0)
    with pytest.raises(HistactError, match="frames x 3"):
        wr.wrap_sphere(np.zeros((4, 2)), np.zeros((4, 2)), 0.1)


def test_inactive_surface_and_straight_length():
    p = np.array([[0.1, 0.0, 0.0], [0.1, 0.2, 0.3]])
    s = np.array([[-0.1, 0.001, 0.0], [0.1, 0.2, -0.3]])
    off = wr.WrapSurface("WrapSphere", radius=0.05, active=False)
    result = wr.wrap_line(off, p, s)
    assert not result.wrapped.any()
    np.testing.assert_allclose(result.path_length(p, s), np.linalg.norm(p - s, axis=1))
    on = wr.wrap_line(wr.WrapSurface("sphere", radius=0.05), p, s)
    assert on.wrapped.tolist() == [True, False]
    assert on.path_length(p, s)[0] > np.linalg.norm(p[0] - s[0]) + 0.01


@pytest.mark.parametrize("kind", ["cylinder", "sphere", "ellipsoid"])
def test_arc_points_follow_the_surface(kind):
    rng = np.random.default_rng(8)
    dims = {"cylinder": (0.05, 0.4), "sphere": (0.05,), "ellipsoid": (0.05, 0.03, 0.04)}[kind]
    p, s = _sample_segments(kind, dims, rng)
    surface = {
        "cylinder": wr.WrapSurface(kind, radius=0.05, length=0.4, quadrant="+y"),
        "sphere": wr.WrapSurface(kind, radius=0.05, quadrant="-x"),
        "ellipsoid": wr.WrapSurface(kind, dimensions=dims),
    }[kind]
    result = wr.wrap_line(surface, p, s, n_arc_points=400)
    on = result.wrapped & np.isfinite(result.arc_length)
    pts = result.arc_points[on]
    np.testing.assert_allclose(pts[:, 0], result.r1[on], atol=1e-12)
    np.testing.assert_allclose(pts[:, -1], result.r2[on], atol=1e-12)
    if kind == "cylinder":
        np.testing.assert_allclose(np.hypot(pts[..., 0], pts[..., 1]), 0.05, rtol=1e-9)
    elif kind == "sphere":
        np.testing.assert_allclose(np.linalg.norm(pts, axis=2), 0.05, rtol=1e-9)
    else:
        q = ((pts / np.asarray(dims)) ** 2).sum(axis=2)
        np.testing.assert_allclose(q[:, 1:-1], 1.0, atol=1e-9)
    polyline = np.linalg.norm(np.diff(pts, axis=1), axis=2).sum(axis=1)
    # OpenSim's ellipsoid arc is a 1 mm-chord polyline, and the plain chord below 1 mm
    long_enough = np.linalg.norm(result.r1[on] - result.r2[on], axis=1) >= 0.001
    np.testing.assert_allclose(
        polyline[long_enough], np.abs(result.arc_length[on][long_enough]), rtol=2e-3
    )
    assert np.isnan(result.arc_points[~result.wrapped]).all()
