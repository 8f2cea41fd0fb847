"""OpenSim 4.6 wrap-object geometry, vectorised over frames.

What is here, and which OpenSim code each part reproduces:

* :func:`wrap_cylinder`, :func:`wrap_sphere`, :func:`wrap_ellipsoid` — one straight path segment
  ``p -> s`` (both given in the wrap object's own frame, arrays frames x 3) against one wrap object:
  ``WrapCylinder::wrapLine`` (with ``_make_spiral_path`` / ``_adjust_tangent_point``),
  ``WrapSphere::wrapLine`` and ``WrapEllipsoid::wrapLine`` (with ``calcTangentPoint``,
  ``CalcDistanceOnEllipsoid``, ``findClosestPoint`` and ``closestPointToEllipse``), and the helpers
  of ``WrapMath`` they call. All three return a :class:`WrapResult`.
* :func:`wrap_line` — the same behind one interface, for a :class:`WrapSurface` description.
* :func:`compute_wrapped_path` — ``GeometryPath::applyWrapObjects`` and ``calcPathLength``: a
  path with several points (in ground) and several ``PathWrap`` entries, with OpenSim's choice of
  the path segment a wrap applies to (``range``, active points), the order of several wraps, the
  up-to-8 passes until the length changes by less than 0.5 mm, and the order swap when the first
  wrap misses and the second has a point inside.
* :func:`parse_quadrant`, :func:`parse_wrap_method`, :func:`body_fixed_xyz_rotation` — the
  property parsing of ``WrapObject::extendFinalizeFromProperties`` and
  ``PathWrap::extendConnectToModel``, and the ``xyz_body_rotation`` convention of the wrap
  object's pose in its body.

Conventions: metres; the wrap frame is the wrap object's frame (the body frame moved by the wrap
object's ``translation`` and ``xyz_body_rotation``); the cylinder's axis is the frame's z axis and
the cylinder is centred on z = 0; the sphere and the ellipsoid are centred on the origin.

The status codes are OpenSim's ``WrapObject::WrapAction`` values (:data:`NO_WRAP`,
:data:`INSIDE_RADIUS`, :data:`WRAPPED`, :data:`MANDATORY_WRAP`). OpenSim's boolean ``aFlag`` is
folded into them (a frame is wrapped when its status is ``WRAPPED`` or ``MANDATORY_WRAP``).

Using it from a muscle path: per GeometryPath, give :func:`compute_wrapped_path` the ground
positions of all path points (frames x P x 3, PathPointSet order), whether each is active
(conditional points), one :class:`PathWrapSpec` per PathWrap (surface, method, range) and each
wrap object's frame in ground (rotation frames x 3 x 3 and origin frames x 3: the body's pose
times the wrap object's ``translation``/``xyz_body_rotation``). It returns the length and the
wrapped path (nodes in order, their ground positions, tangent points, arc lengths).

OpenSim behaviours reproduced on purpose although they look like accidents: a far-side wrap of a
constrained ellipsoid can give a NaN length (a ray of the plane section misses the surface); the
sphere's far-side arc length is negative; the cylinder's tangent-point adjustment with several
PathWraps can run away (lengths of metres on a centimetre cylinder); and with several PathWraps a
tangent point keeps, for the length, the ground position it had when first read in the path
computation (``Point::getLocationInGround`` caches it). See the functions.

Speed, without changing a bit of the results: every frame follows its own sequence of OpenSim's
floating-point operations, so frames can be grouped freely. The iterative solvers run all frames
together with a convergence mask (a converged frame is frozen, as OpenSim's ``return``); the
cylinder goes on only with the frames that may still wrap; a PathWrap's candidate segments are
computed in one call; with several PathWraps a segment between two path points is computed once
and reused in the later passes; and the ellipsoid "fan" (298 closest-point Newton solves per
frame, most of the time) runs in cache-sized blocks of frames with fewer array temporaries.

The only place where OpenSim 4.6 depends on the *history* of earlier evaluations is the sphere
whose path line passes within 1e-5 (sine of the angle) of its centre: OpenSim then reuses the
tangent points of the previous evaluation of the same ``PathWrap`` (or NaN on the first). That
cannot be reproduced frame by frame; the tangent plane is then chosen through the line and an axis
perpendicular to it (a deterministic stand-in, documented at that branch). The cylinder and the
ellipsoid overwrite every value they take from the previous wrap, so they are history-free, as
here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from histact.errors import HistactError
from histact.model.rotations import body_fixed_xyz

__all__ = [
    "INSIDE_RADIUS",
    "MANDATORY_WRAP",
    "NO_WRAP",
    "WRAPPED",
    "PathWrapSpec",
    "WrapResult",
    "WrapSurface",
    "WrappedPath",
    "body_fixed_xyz_rotation",
    "compute_wrapped_path",
    "parse_quadrant",
    "parse_wrap_method",
    "wrap_cylinder",
    "wrap_ellipsoid",
    "wrap_line",
    "wrap_sphere",
]

# OpenSim::WrapObject::WrapAction
NO_WRAP = 0  #: the segment does not touch the wrap object
INSIDE_RADIUS = 1  #: one or both segment ends are inside the wrap object (no wrap)
WRAPPED = 2  #: wrapped; with several candidate segments the shortest detour wins
MANDATORY_WRAP = 3  #: wrapped and the straight segment crosses the object: this segment must wrap

# OpenSim/Common/SimmMacros.h and WrapMath.cpp
_ROUNDOFF_ERROR = 0.0000000000002
_LINE_EPSILON = 0.00001
_SIMTK_EPS = np.finfo(float).eps
# WrapCylinder.cpp
_CYL_MAX_ITERATIONS = 100
_CYL_TANGENCY_THRESHOLD = 0.1 * np.pi / 180.0
_CYL_SEGMENT_LENGTH = 0.002
# WrapEllipsoid.cpp
_ELLIPSOID_TINY = 0.00000001
_MU_BLEND_MIN = 0.7073
_MU_BLEND_MAX = 0.9
_NUM_FAN_SAMPLES = 300
_SV_BOUNDARY_BLEND = 0.3
_ELLIPSOID_SEGMENT_LENGTH = 0.001
_ELLIPSOID_MAX_SEGMENTS = 499
# GeometryPath::applyWrapObjects
_PATH_MAX_PASSES = 8
_PATH_LENGTH_TOLERANCE = 0.0005

_QUADRANTS = {
    "-x": (0, -1),
    "-X": (0, -1),
    "x": (0, 1),
    "+x": (0, 1),
    "X": (0, 1),
    "+X": (0, 1),
    "-y": (1, -1),
    "-Y": (1, -1),
    "y": (1, 1),
    "+y": (1, 1),
    "Y": (1, 1),
    "+Y": (1, 1),
    "-z": (2, -1),
    "-Z": (2, -1),
    "z": (2, 1),
    "+z": (2, 1),
    "Z": (2, 1),
    "+Z": (2, 1),
    "all": (0, 0),
    "ALL": (0, 0),
    "All": (0, 0),
    "Unassigned": (0, 0),
}
_METHODS = {
    "hybrid": "hybrid",
    "Hybrid": "hybrid",
    "HYBRID": "hybrid",
    "midpoint": "midpoint",
    "Midpoint": "midpoint",
    "MIDPOINT": "midpoint",
    "axial": "axial",
    "Axial": "axial",
    "AXIAL": "axial",
    "Unassigned": "hybrid",
}


def parse_quadrant(quadrant: str) -> tuple[int, int]:
    """``(wrap_axis, wrap_sign)`` for an OpenSim quadrant name (``WrapObject``'s parsing).

    ``wrap_sign`` is 0 for ``all`` (unconstrained), +1 or -1 for the half space on which the
    path may wrap; ``wrap_axis`` is 0, 1, 2 for x, y, z. Accepted exactly as OpenSim 4.6 does:
    ``x +x X +X -x -X`` (and likewise y, z), ``all ALL All`` and ``Unassigned`` (= all).
    """
    try:
        return _QUADRANTS[quadrant]
    except KeyError:
        raise HistactError(
            None,
            f"wrap quadrant {quadrant!r} is not one of OpenSim's: all, x, +x, -x, y, +y, -y, "
            "z, +z, -z (upper-case accepted)",
        ) from None


def parse_wrap_method(method: str) -> str:
    """``hybrid``, ``midpoint`` or ``axial`` for a ``PathWrap`` method (OpenSim's spellings)."""
    try:
        return _METHODS[method]
    except KeyError:
        raise HistactError(
            None, f"wrap method {method!r} is not one of OpenSim's: hybrid, midpoint, axial"
        ) from None


def body_fixed_xyz_rotation(angles: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a wrap object in its body from ``xyz_body_rotation`` (radians):
    :func:`histact.model.rotations.body_fixed_xyz`."""
    return body_fixed_xyz(angles)


# --------------------------------------------------------------------------------------------
# Result type
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WrapResult:
    """One segment against one wrap object, per frame, in the wrap frame.

    ``status``: OpenSim ``WrapAction`` per frame. ``r1``/``r2``: the tangent points (where the path
    leaves the straight line from ``p`` and rejoins the line to ``s``; NaN where not wrapped).
    ``arc_length``: OpenSim's ``wrap_path_length`` over the surface from r1 to r2 (0 where not
    wrapped; note OpenSim's sphere gives a *negative* value for a far-side wrap, kept as is).
    ``arc_points``: the surface path sampled at ``n_arc_points`` points from r1 to r2 (frames x
    n x 3, NaN where not wrapped), only when asked for (visualisation).
    """

    status: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    arc_length: np.ndarray
    arc_points: np.ndarray | None = None

    @property
    def wrapped(self) -> np.ndarray:
        """True per frame where the path goes over the wrap object."""
        return self.status >= WRAPPED

    def path_length(self, p: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``|p - r1| + arc + |r2 - s|`` where wrapped, ``|p - s|`` elsewhere (frames)."""
        p = _as_points(p, "p")
        s = _as_points(s, "s")
        straight = _norm(p - s)
        with np.errstate(invalid="ignore"):
            wrapped_length = _norm(p - self.r1) + self.arc_length + _norm(self.r2 - s)
        return np.where(self.wrapped, wrapped_length, straight)


def _empty_result(n: int, n_arc_points: int) -> dict:
    return {
        "status": np.zeros(n, dtype=np.int8),
        "r1": np.full((n, 3), np.nan),
        "r2": np.full((n, 3), np.nan),
        "arc_length": np.zeros(n),
        "arc_points": np.full((n, n_arc_points, 3), np.nan) if n_arc_points > 0 else None,
    }


# --------------------------------------------------------------------------------------------
# Vector helpers (WrapMath), written component by component so sums run in OpenSim's order
# --------------------------------------------------------------------------------------------


def _as_points(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise HistactError(None, f"{name} must be an array of frames x 3, got shape {arr.shape}")
    return arr


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(a, a))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _normalize_or_zero(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``WrapMath::NormalizeOrZero``: unit vector (zero below machine epsilon) and magnitude."""
    mag = _norm(v)
    ok = mag >= _SIMTK_EPS  # False for NaN, as in C++
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = v * (1.0 / mag)[..., None]
    if not ok.all():
        unit = np.where(ok[..., None], unit, 0.0)
    return unit, mag


def _unit(v: np.ndarray) -> np.ndarray:
    """``SimTK::UnitVec3(v)``: ``v / |v|`` (NaN for a zero vector)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return v / _norm(v)[..., None]


def _dsign(x: np.ndarray) -> np.ndarray:
    """SimmMacros ``DSIGN``: 1 for x >= 0, else -1 (also -1 for NaN)."""
    return np.where(x >= 0.0, 1, -1)


def _closest_point_on_line(pt, line_pt, line) -> tuple[np.ndarray, np.ndarray]:
    """``WrapMath::GetClosestPointOnLineToPoint``: closest point and parameter along ``line``."""
    v1, mag = _normalize_or_zero(pt - line_pt)
    if line is _CYL_DN:  # the cylinder axis: already a unit vector (NormalizeOrZero keeps it)
        v2, mag2 = _CYL_DN, 1.0
    else:
        v2, mag2 = _normalize_or_zero(np.asarray(line, dtype=float))
    t = _dot(v1, v2) * mag
    closest = line_pt + t[..., None] * v2
    with np.errstate(invalid="ignore", divide="ignore"):
        t = t / mag2
    return closest, t


def _det_rows(r0: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    return (
        r0[..., 0] * (r1[..., 1] * r2[..., 2] - r1[..., 2] * r2[..., 1])
        - r0[..., 1] * (r1[..., 0] * r2[..., 2] - r1[..., 2] * r2[..., 0])
        + r0[..., 2] * (r1[..., 0] * r2[..., 1] - r1[..., 1] * r2[..., 0])
    )


def _intersect_lines(p1, p2, p3, p4):
    """``WrapMath::IntersectLines``: closest points of lines p1-p2 and p3-p4 and their parameters.

    Parallel lines (OpenSim returns false, leaving the points unset): NaN points and parameters.
    """
    p1, p2 = np.broadcast_arrays(p1, p2)
    vec1, mag1 = _normalize_or_zero(p2 - p1)
    vec2, mag2 = _normalize_or_zero(p4 - p3)  # once when p3, p4 are fixed (the cylinder axis)
    cross = _cross(vec1, vec2)
    denom = _dot(cross, cross)
    parallel = np.abs(denom) <= _ROUNDOFF_ERROR
    row0 = p3 - p1
    with np.errstate(invalid="ignore", divide="ignore"):
        t = _det_rows(row0, vec1, cross) / denom
        p_int2 = p3 + t[..., None] * vec2
        s = _det_rows(row0, vec2, cross) / denom
        p_int1 = p1 + s[..., None] * vec1
        s = s / mag1
        t = t / mag2
    s = np.where(parallel, np.nan, s)
    t = np.where(parallel, np.nan, t)
    p_int1 = np.where(parallel[..., None], np.nan, p_int1)
    p_int2 = np.where(parallel[..., None], np.nan, p_int2)
    return p_int1, s, p_int2, t


def _intersect_segment_plane(pt1, pt2, plane, d):
    """``WrapMath::IntersectLineSegPlane``: (hit, point) of segment pt1-pt2, plane n.x + d = 0."""
    vec = pt2 - pt1
    dotprod = _dot(vec, plane)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (
            -d
            - plane[..., 0] * pt1[..., 0]
            - plane[..., 1] * pt1[..., 1]
            - plane[..., 2] * pt1[..., 2]
        ) / dotprod
        inter = pt1 + t[..., None] * vec
    # NaN comparisons are False, as in C++: a NaN plane "intersects" with a NaN point
    hit = ~(np.abs(dotprod) < _LINE_EPSILON) & ~((t < -_LINE_EPSILON) | (t > 1.0 + _LINE_EPSILON))
    return hit, inter


def _rotate_about_axis(v: np.ndarray, axis_unit: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` about unit ``axis`` by ``angle`` (right hand; SimTK::Rotation * v)."""
    c = np.cos(angle)[..., None]
    s = np.sin(angle)[..., None]
    k = axis_unit
    return v * c + _cross(k, v) * s + k * (_dot(k, v)[..., None] * (1.0 - c))


# --------------------------------------------------------------------------------------------
# WrapCylinder
# --------------------------------------------------------------------------------------------

_CYL_P0 = np.array([0.0, 0.0, -1.0])
_CYL_DN = np.array([0.0, 0.0, 1.0])


def _distance_squared_point_to_axis(point: np.ndarray) -> np.ndarray:
    """``WrapMath::CalcDistanceSquaredPointToLine(point, p0, dn)`` for the cylinder axis."""
    to_line = _CYL_P0 - point
    along = _dot(to_line, _CYL_DN)[..., None] * _CYL_DN
    diff = to_line - along
    return _dot(diff, diff)


def wrap_cylinder(
    p,
    s,
    radius: float,
    length: float,
    quadrant: str = "all",
    *,
    single_wrap: bool = True,
    n_arc_points: int = 0,
) -> WrapResult:
    """Wrap segment ``p -> s`` (wrap frame, frames x 3) over a ``WrapCylinder``.

    ``WrapCylinder::wrapLine`` of OpenSim 4.6, branch by branch:

    1. a point closer than ``radius`` to the (infinite) axis: ``INSIDE_RADIUS``;
    2. the closest points of the segment line and the axis segment |z| <= length/2
       (``IntersectLines``) decide whether the straight segment crosses the cylinder;
       unconstrained (``all``): ``MANDATORY_WRAP`` if it crosses within the segment, else no wrap;
    3. constrained quadrant, either end on the active side: crossing gives ``MANDATORY_WRAP``;
       otherwise ends on opposite sides with the closest point on the inactive side give
       ``WRAPPED``; otherwise no wrap. Both ends on the inactive side: ``WRAPPED``;
    4. the two tangent-point candidates of each end in the plane normal to the axis; with a
       quadrant the pair is chosen by which candidates lie on the active side and the far-side
       (``alpha > beta``) rule, and ``long_wrap`` is set when the tangent points point back at the
       ends; without a quadrant the pair with the largest dot product (shortest arc) is taken;
    5. the tangent points slide along the cylinder to the plane through p, s and the "apex" point
       (``IntersectLineSegPlane``, only if the slide stays between the ends' axis points);
    6. both tangent points beyond the finite length (|z| > length/2): no wrap;
    7. ``_make_spiral_path``: the helix length sqrt((radius*theta)^2 + axial^2), theta the angle
       between the tangent points (2*pi - theta for a long wrap). When the path has more than one
       ``PathWrap`` (``single_wrap=False``) OpenSim slides the tangent points until the straight
       parts are tangent to the helix within 0.1 degree (``_adjust_tangent_point``, at most 100
       times, using the helix sampled every 2 mm); with a single PathWrap it does not.
    """
    p = _as_points(p, "p")
    s = _as_points(s, "s")
    if p.shape != s.shape:
        raise HistactError(None, f"p and s differ in shape: {p.shape} and {s.shape}")
    wrap_axis, wrap_sign = parse_quadrant(quadrant)
    n = p.shape[0]
    out = _empty_result(n, n_arc_points)
    r_sq = radius * radius

    inside = (_distance_squared_point_to_axis(p) < r_sq) | (
        _distance_squared_point_to_axis(s) < r_sq
    )
    out["status"][inside] = INSIDE_RADIUS
    idx = np.flatnonzero(~inside)
    if idx.size == 0:
        return WrapResult(**out)
    with np.errstate(invalid="ignore", divide="ignore"):
        _cylinder_core(p[idx], s[idx], idx, radius, length, wrap_axis, wrap_sign, single_wrap, out)
    return WrapResult(**out)


def _cylinder_core(p1, p2, idx, radius, length, wrap_axis, wrap_sign, single_wrap, out):
    k = p1.shape[0]
    r_sq = radius * radius
    dn = _CYL_DN
    constrained = wrap_sign != 0
    cyl_start = np.array([0.0, 0.0, -0.5 * length])
    cyl_end = np.array([0.0, 0.0, 0.5 * length])
    near12, t12, near00, _ = _intersect_lines(p1, p2, cyl_start, cyl_end)
    crosses = (_dot(near00 - near12, near00 - near12) < r_sq) & (t12 > 0.0) & (t12 < 1.0)

    code = np.full(k, WRAPPED, dtype=np.int8)
    if not constrained:
        code[:] = np.where(crosses, MANDATORY_WRAP, NO_WRAP)
    else:
        sign1 = _dsign(p1[:, wrap_axis])
        sign2 = _dsign(p2[:, wrap_axis])
        either_active = (sign1 == wrap_sign) | (sign2 == wrap_sign)
        opposite_free = (sign1 != sign2) & (_dsign(near12[:, wrap_axis]) != wrap_sign)
        code[:] = np.where(
            either_active,
            np.where(crosses, MANDATORY_WRAP, np.where(opposite_free, WRAPPED, NO_WRAP)),
            WRAPPED,
        )
    # only the frames that may still wrap go on (each frame's arithmetic is its own)
    may_wrap = np.flatnonzero(code != NO_WRAP)
    if may_wrap.size == 0:
        return
    if may_wrap.size < k:
        p1, p2, idx, code = p1[may_wrap], p2[may_wrap], idx[may_wrap], code[may_wrap]
        k = may_wrap.size

    # tangent-point candidates in the plane normal to the axis through each end
    p11, _ = _closest_point_on_line(p1, _CYL_P0, dn)
    p22, _ = _closest_point_on_line(p2, _CYL_P0, dn)
    r1a, r1b, p11_dist = _cylinder_tangent_candidates(p1, p11, radius)
    r2a, r2b, p22_dist = _cylinder_tangent_candidates(p2, p22, radius)

    far_side_wrap = np.zeros(k, dtype=bool)
    long_wrap = np.zeros(k, dtype=bool)
    if constrained:
        r1am, r1bm, r2am, r2bm = r1a - p11, r1b - p11, r2a - p22, r2b - p22
        alpha = np.arccos(_dot(r1am, r2bm) / (_norm(r1am) * _norm(r2bm)))
        beta = np.arccos(_dot(r1bm, r2am) / (_norm(r1bm) * _norm(r2am)))
        a_gt_b = alpha > beta
        on_1a = _dsign(r1a[:, wrap_axis]) == wrap_sign
        on_1b = _dsign(r1b[:, wrap_axis]) == wrap_sign
        on_2a = _dsign(r2a[:, wrap_axis]) == wrap_sign
        on_2b = _dsign(r2b[:, wrap_axis]) == wrap_sign
        none_on = ~on_1a & ~on_1b & ~on_2a & ~on_2b
        # "B" = (r1b, r2a), "A" = (r1a, r2b), as the branches of WrapCylinder::wrapLine choose
        choose_b = (
            (on_1a & on_1b & on_2a)
            | (~on_1a & on_1b)
            | (~on_1a & ~on_1b & on_2a)
            | (none_on & ~a_gt_b)
        )
        r1 = np.where(choose_b[:, None], r1b, r1a)
        r2 = np.where(choose_b[:, None], r2a, r2b)
        far_side_wrap = np.where(choose_b, ~a_gt_b, a_gt_b) | none_on
        sum_musc = (r1 - p1) + (r2 - p2)
        sum_r = (r1 - p11) + (r2 - p22)
        long_wrap = _dot(sum_r, sum_musc) < 0.0
    else:
        r1am, _ = _normalize_or_zero(r1a - p11)
        r1bm, _ = _normalize_or_zero(r1b - p11)
        r2am, _ = _normalize_or_zero(r2a - p22)
        r2bm, _ = _normalize_or_zero(r2b - p22)
        d1, d2, d3, d4 = _dot(r1am, r2am), _dot(r1am, r2bm), _dot(r1bm, r2am), _dot(r1bm, r2bm)
        pick1 = (d1 > d2) & (d1 > d3) & (d1 > d4)
        pick2 = ~pick1 & (d2 > d3) & (d2 > d4)
        pick3 = ~pick1 & ~pick2 & (d3 > d4)
        first_a = pick1 | pick2
        second_a = pick1 | pick3
        r1 = np.where(first_a[:, None], r1a, r1b)
        r2 = np.where(second_a[:, None], r2a, r2b)

    # the apex: where the plane through p1, p2 and the axis meets the cylinder, on the wrap side
    t_mid = p11_dist / (p11_dist + p22_dist)
    mpt = p1 + t_mid[:, None] * (p2 - p1)
    axispt, _ = _closest_point_on_line(mpt, _CYL_P0, dn)
    l1, _ = _normalize_or_zero(p1 - axispt)
    l2, _ = _normalize_or_zero(p2 - axispt)
    plane_normal, _ = _normalize_or_zero(_unit(_cross(l1, l2)))
    vert1, _ = _normalize_or_zero(_cross(dn, plane_normal))
    vert2, _ = _normalize_or_zero(_cross(plane_normal, dn))
    apex1 = axispt + radius * vert1
    apex2 = axispt + radius * vert2
    dist1 = _dot(mpt - apex1, mpt - apex1)
    dist2 = _dot(mpt - apex2, mpt - apex2)
    apex_is_1 = np.where(far_side_wrap, ~(dist1 < dist2), dist1 < dist2)
    apex = np.where(apex_is_1[:, None], apex1, apex2)

    # slide r1 and r2 along the cylinder to the plane through p1, p2 and the apex
    uu, _ = _normalize_or_zero(p1 - apex)
    vv, _ = _normalize_or_zero(p2 - apex)
    plane_normal = _unit(_cross(uu, vv))
    d = (
        -p1[:, 0] * plane_normal[:, 0]
        - p1[:, 1] * plane_normal[:, 1]
        - p1[:, 2] * plane_normal[:, 2]
    )
    r1_hit, r1p = _intersect_segment_plane(r1 - 10.0 * dn, r1 + 10.0 * dn, plane_normal, d)
    r2_hit, r2p = _intersect_segment_plane(r2 - 10.0 * dn, r2 + 10.0 * dn, plane_normal, d)
    # OpenSim passes p22 (a point) as the line direction here; reproduced
    r1_on_axis, _ = _closest_point_on_line(r1p, p11, p22)
    keep1 = r1_hit & (_dot(r1_on_axis - p22, r1_on_axis - p22) < _dot(p11 - p22, p11 - p22))
    r2_on_axis, _ = _closest_point_on_line(r2p, p11, p22)
    keep2 = r2_hit & (_dot(r2_on_axis - p11, r2_on_axis - p11) < _dot(p22 - p11, p22 - p11))
    r1 = np.where(keep1[:, None], r1p, r1)
    r2 = np.where(keep2[:, None], r2p, r2)

    half_length = length / 2.0
    beyond = ((r1[:, 2] < -half_length) | (r1[:, 2] > half_length)) & (
        (r2[:, 2] < -half_length) | (r2[:, 2] > half_length)
    )
    go = (code != NO_WRAP) & ~beyond
    code = np.where(go, code, NO_WRAP).astype(np.int8)

    sel = np.flatnonzero(go)
    if sel.size:
        r1s, r2s, wrap_len, theta, axial = _cylinder_spiral_path(
            p1[sel], p2[sel], r1[sel], r2[sel], long_wrap[sel], radius, single_wrap
        )
        rows = idx[sel]
        out["r1"][rows] = r1s
        out["r2"][rows] = r2s
        out["arc_length"][rows] = wrap_len
        if out["arc_points"] is not None:
            n_pts = out["arc_points"].shape[1]
            t = np.linspace(0.0, 1.0, n_pts)
            sense = np.where(long_wrap[sel], -1.0, 1.0)
            out["arc_points"][rows] = _cylinder_spiral_point(
                r1s[:, None, :], (sense * theta)[:, None] * t[None, :], (axial[:, None] * t)
            )
    out["status"][idx] = code


def _cylinder_tangent_candidates(point, axis_point, radius):
    """The two tangent points of the circle (radius, in the plane normal to the axis) from point."""
    vv, dist_to_axis = _normalize_or_zero(point - axis_point)
    sin_theta = radius / dist_to_axis
    dist = radius * sin_theta
    pp = axis_point + dist[:, None] * vv
    dist = np.sqrt(radius * radius - dist * dist)
    uu = _cross(_CYL_DN, vv)
    return pp + dist[:, None] * uu, pp - dist[:, None] * uu, dist_to_axis


def _cylinder_spiral_point(r1, angle, axial):
    """``CalcSpiralWrapPoint`` of OpenSim 4.6: r1 turned about the axis by angle, moved axially."""
    turned = _rotate_about_axis(np.broadcast_to(r1, (*np.shape(angle), 3)), _CYL_DN, angle)
    return turned + _CYL_DN * np.asarray(axial)[..., None]


def _cylinder_spiral_geometry(r1, r2, long_wrap, radius):
    """Angle, signed axial distance and helix length between tangent points (_make_spiral_path)."""
    r1a, _ = _closest_point_on_line(r1, _CYL_P0, _CYL_DN)
    r2a, _ = _closest_point_on_line(r2, _CYL_P0, _CYL_DN)
    axial = _dot(r2a - r1a, _CYL_DN)
    uu = r1 - r1a
    vv = r2 - r2a
    theta = np.arctan2(_dot(_cross(uu, vv), _CYL_DN), _dot(uu, vv))
    theta = np.where(long_wrap, 2.0 * np.pi - theta, theta)
    x = radius * theta
    return theta, axial, np.sqrt(x * x + axial * axial)


def _cylinder_spiral_path(p1, p2, r1, r2, long_wrap, radius, single_wrap):
    """``WrapCylinder::_make_spiral_path`` with its tangent-point adjustment loop, vectorised.

    Returns r1, r2 (adjusted), helix length, angle theta and axial distance per frame.
    """
    r1 = r1.copy()
    r2 = r2.copy()
    k = r1.shape[0]
    sense = np.where(long_wrap, -1.0, 1.0)
    theta = np.empty(k)
    axial = np.empty(k)
    wrap_len = np.empty(k)
    active = np.ones(k, dtype=bool)
    for iteration in range(_CYL_MAX_ITERATIONS + 1):
        a = np.flatnonzero(active)
        th, ax, ln = _cylinder_spiral_geometry(r1[a], r2[a], long_wrap[a], radius)
        theta[a], axial[a], wrap_len[a] = th, ax, ln
        if single_wrap or iteration == _CYL_MAX_ITERATIONS:
            break
        # OpenSim samples the helix every 2 mm and adjusts at the second sample (i == 1)
        n_segments = np.maximum((ln / _CYL_SEGMENT_LENGTH).astype(np.int64), 1)
        can = n_segments >= 2
        a = a[can]
        if a.size == 0:
            break
        t = 1.0 / n_segments[can]
        th, ax = th[can], ax[can]
        wrap_pt = _cylinder_spiral_point(r1[a], sense[a] * t * th, t * ax)
        new_r1, did1 = _cylinder_adjust_tangent_point(p1[a], r1[a], wrap_pt)
        # OpenSim's CalcSpiralWrapPoint reads the (just adjusted) r1 for the second sample
        temp_pt = _cylinder_spiral_point(new_r1, sense[a] * (1.0 - t) * th, (1.0 - t) * ax)
        new_r2, did2 = _cylinder_adjust_tangent_point(p2[a], r2[a], temp_pt)
        r1[a] = new_r1
        r2[a] = new_r2
        active[:] = False
        active[a[did1 | did2]] = True
        if not active.any():
            break
    return r1, r2, wrap_len, theta, axial


def _cylinder_adjust_tangent_point(pt1, r1, w1):
    """``WrapCylinder::_adjust_tangent_point``: slide r1 axially towards tangency with the helix."""
    dn = _CYL_DN
    pr_vec, _ = _normalize_or_zero(r1 - pt1)
    rw_vec, _ = _normalize_or_zero(w1 - r1)
    alpha = np.arccos(_dot(pr_vec, dn))
    omega = np.arccos(_dot(rw_vec, dn))
    adjust = np.abs(alpha - omega) > _CYL_TANGENCY_THRESHOLD
    p1a, _ = _closest_point_on_line(pt1, r1, dn)
    w1a, _ = _closest_point_on_line(w1, r1, dn)
    _, _, p1aw1a_int, _ = _intersect_lines(pt1, w1, p1a, w1a)
    moved = r1 + 1.5 * (p1aw1a_int - r1)
    return np.where(adjust[:, None], moved, r1), adjust


# --------------------------------------------------------------------------------------------
# WrapSphere
# --------------------------------------------------------------------------------------------


def wrap_sphere(
    p,
    s,
    radius: float,
    quadrant: str = "all",
    *,
    n_arc_points: int = 0,
) -> WrapResult:
    """Wrap segment ``p -> s`` (wrap frame, frames x 3) over a ``WrapSphere``.

    ``WrapSphere::wrapLine`` of OpenSim 4.6, branch by branch:

    1. an end inside the sphere: ``INSIDE_RADIUS``;
    2. the straight segment must cross the sphere (both roots of the line-sphere quadratic in
       (0, 1)), with or without quadrant; otherwise no wrap;
    3. the line within 1e-5 (sine) of the centre: OpenSim reuses the tangent points of the
       previous evaluation of the same PathWrap (history-dependent; NaN on the first). Not
       reproducible frame by frame: here the plane through the line and the coordinate axis most
       perpendicular to it is used instead, and the wrap is ``WRAPPED`` as in OpenSim;
    4. the two tangent-point candidates of each end in the plane through the line and the centre;
       the pair with the largest dot product (shortest arc) is taken;
    5. with a quadrant: an end on the active side gives ``MANDATORY_WRAP`` when the line's closest
       point to the centre lies within 0 < t < 1 *metres* along the line from p (OpenSim measures
       t along a unit vector here; reproduced), else ``WRAPPED`` when the ends are on opposite
       sides and that closest point on the inactive side, else no wrap. Unless both ends are on
       the active side the candidates are re-chosen towards the centre, flipped to the active side
       and a far-side wrap detected;
    6. arc length ``radius * angle``; OpenSim makes it ``-radius*(2*pi - angle)`` for a far-side
       wrap (negative: it then *shortens* the path). Reproduced as is.

    Unconstrained wraps are ``WRAPPED`` (not mandatory), as in OpenSim.
    """
    p = _as_points(p, "p")
    s = _as_points(s, "s")
    if p.shape != s.shape:
        raise HistactError(None, f"p and s differ in shape: {p.shape} and {s.shape}")
    wrap_axis, wrap_sign = parse_quadrant(quadrant)
    n = p.shape[0]
    out = _empty_result(n, n_arc_points)
    with np.errstate(invalid="ignore", divide="ignore"):
        _sphere_core(p, s, radius, wrap_axis, wrap_sign, out)
    return WrapResult(**out)


def _sphere_tangent_candidates(point, n_unit, radius):
    y, _ = _normalize_or_zero(-point)
    z = _cross(n_unit, y)
    dist = _norm(point)
    a1 = np.arcsin(radius / dist)
    reach = (dist * np.cos(a1))[:, None]
    # columns (n, y, z) times the transposed rotation about x by +-a1, second column
    ca, sa = np.cos(a1)[:, None], np.sin(a1)[:, None]
    ra = point + (ca * y - sa * z) * reach
    rb = point + (ca * y + sa * z) * reach
    return ra, rb


def _sphere_core(p1, p2, radius, wrap_axis, wrap_sign, out):
    status = out["status"]
    inside = (_norm(p1) < radius) | (_norm(p2) < radius)
    status[inside] = INSIDE_RADIUS
    ri = p1 - p2
    mp = -p2
    a = _dot(ri, ri)
    b = -2.0 * _dot(mp, ri)
    c = _dot(mp, mp) - radius * radius
    disc = b * b - 4.0 * a * c
    l1 = (-b + np.sqrt(disc)) / (2.0 * a)
    l2 = (-b - np.sqrt(disc)) / (2.0 * a)
    crosses = (disc >= 0.0) & (0.0 < l1) & (l1 < 1.0) & (0.0 < l2) & (l2 < 1.0) & ~(l1 < l2)
    cand = ~inside & crosses
    idx = np.flatnonzero(cand)
    if idx.size == 0:
        return
    q1, q2 = p1[idx], p2[idx]
    k = idx.size
    p1p2, _ = _normalize_or_zero(q1 - q2)
    np2, _ = _normalize_or_zero(q2)
    hp2 = _cross(p1p2, np2)
    degenerate = _norm(hp2) < 0.00001
    if degenerate.any():
        # stand-in plane normal: the line direction crossed with its most perpendicular axis
        axis_choice = np.argmin(np.abs(p1p2[degenerate]), axis=1)
        helper = np.eye(3)[axis_choice]
        hp2[degenerate] = _cross(p1p2[degenerate], helper)
    n_unit, _ = _normalize_or_zero(hp2)
    r1a, r1b = _sphere_tangent_candidates(q1, n_unit, radius)
    r2a, r2b = _sphere_tangent_candidates(q2, n_unit, radius)
    r1am, _ = _normalize_or_zero(r1a)
    r1bm, _ = _normalize_or_zero(r1b)
    r2am, _ = _normalize_or_zero(r2a)
    r2bm, _ = _normalize_or_zero(r2b)
    j1, j2, j3, j4 = _dot(r1am, r2am), _dot(r1am, r2bm), _dot(r1bm, r2am), _dot(r1bm, r2bm)
    pick1 = (j1 > j2) & (j1 > j3) & (j1 > j4)
    pick2 = ~pick1 & (j2 > j3) & (j2 > j4)
    pick3 = ~pick1 & ~pick2 & (j3 > j4)
    first_a = pick1 | pick2
    second_a = pick1 | pick3
    r1 = np.where(first_a[:, None], r1a, r1b)
    r2 = np.where(second_a[:, None], r2a, r2b)

    code = np.full(k, WRAPPED, dtype=np.int8)
    far_side_wrap = np.zeros(k, dtype=bool)
    if wrap_sign != 0:
        sign1 = _dsign(q1[:, wrap_axis])
        sign2 = _dsign(q2[:, wrap_axis])
        either_active = (sign1 == wrap_sign) | (sign2 == wrap_sign)
        mm, tt = _closest_point_on_line(np.zeros(3), q1, p1p2)
        tt = -tt
        mandatory = (_dot(mm, mm) < radius * radius) & (tt > 0.0) & (tt < 1.0)
        opposite_free = (sign1 != sign2) & (_dsign(mm[:, wrap_axis]) != wrap_sign)
        code = np.where(
            either_active,
            np.where(mandatory, MANDATORY_WRAP, np.where(opposite_free, WRAPPED, NO_WRAP)),
            WRAPPED,
        ).astype(np.int8)
        rechoose = ~((sign1 == wrap_sign) & (sign2 == wrap_sign))
        wrap_axis_vec = np.zeros(3)
        wrap_axis_vec[wrap_axis] = float(wrap_sign)
        sum_musc, _ = _normalize_or_zero(-q1 - q2)
        take_1a = _dot(r1am, sum_musc) > _dot(r1bm, sum_musc)
        take_2a = _dot(r2am, sum_musc) > _dot(r2bm, sum_musc)
        c1 = np.where(take_1a[:, None], r1a, r1b)
        c11 = np.where(take_1a[:, None], r1b, r1a)
        c2 = np.where(take_2a[:, None], r2a, r2b)
        c22 = np.where(take_2a[:, None], r2b, r2a)
        sum_musc, _ = _normalize_or_zero((c1 - q1) + (c2 - q2))
        flip = _dot(sum_musc, wrap_axis_vec) < 0.0
        c1, c2 = np.where(flip[:, None], c11, c1), np.where(flip[:, None], c22, c2)
        far = _dot(c1 + c2, (c1 - q1) + (c2 - q2)) < 0.0
        rechoose &= ~degenerate  # OpenSim jumps straight to the arc from the degenerate branch
        r1 = np.where(rechoose[:, None], c1, r1)
        r2 = np.where(rechoose[:, None], c2, r2)
        far_side_wrap = rechoose & far
        code = np.where(degenerate, WRAPPED, code).astype(np.int8)

    r1n, _ = _normalize_or_zero(r1)
    r2n, _ = _normalize_or_zero(r2)
    angle = np.arccos(_dot(r1n, r2n))
    angle = np.where(far_side_wrap, -(2.0 * np.pi - angle), angle)
    go = code != NO_WRAP
    rows = idx[go]
    status[rows] = code[go]
    out["r1"][rows] = r1[go]
    out["r2"][rows] = r2[go]
    out["arc_length"][rows] = radius * angle[go]
    if out["arc_points"] is not None:
        n_pts = out["arc_points"].shape[1]
        axis3, _ = _normalize_or_zero(_cross(r1n, r2n))
        t = np.linspace(0.0, 1.0, n_pts)
        ang = angle[go][:, None] * t[None, :]
        out["arc_points"][rows] = _rotate_about_axis(
            np.broadcast_to(r1[go][:, None, :], (rows.size, n_pts, 3)),
            np.broadcast_to(axis3[go][:, None, :], (rows.size, n_pts, 3)),
            ang,
        )


# --------------------------------------------------------------------------------------------
# WrapEllipsoid
# --------------------------------------------------------------------------------------------


def _closest_point_to_ellipse(a: float, b: float, u: np.ndarray, v: np.ndarray):
    """``WrapEllipsoid::closestPointToEllipse`` (Eberly, Graphics Gems IV), vectorised."""
    a2, b2 = a * a, b * b
    a2u2, b2v2 = a2 * u * u, b2 * v * v
    near_x = np.abs(u) <= _ROUNDOFF_ERROR
    near_y = np.abs(v) <= _ROUNDOFF_ERROR
    x = np.empty_like(u)
    y = np.empty_like(v)

    both = near_x & near_y
    if a < b:
        x[both] = np.where(u[both] < 0.0, -a, a)
        y[both] = v[both]
    else:
        x[both] = u[both]
        y[both] = np.where(v[both] < 0.0, -b, b)

    only_x = near_x & ~near_y
    vx = v[only_x]
    to_pole = (a >= b) | (np.abs(vx) >= b - a2 / b)
    yy = np.where(to_pole, np.where(vx >= 0, b, -b), b2 * vx / (b2 - a2) if b2 != a2 else 0.0)
    ydb = yy / b
    x[only_x] = np.where(to_pole, u[only_x], a * np.sqrt(np.abs(1 - ydb * ydb)))
    y[only_x] = yy

    only_y = near_y & ~near_x
    uy = u[only_y]
    to_pole = (b >= a) | (np.abs(uy) >= a - b2 / a)
    xx = np.where(to_pole, np.where(uy >= 0, a, -a), a2 * uy / (a2 - b2) if a2 != b2 else 0.0)
    xda = xx / a
    x[only_y] = xx
    y[only_y] = np.where(to_pole, v[only_y], b * np.sqrt(np.abs(1 - xda * xda)))

    general = ~near_x & ~near_y
    if general.any():
        ug, vg = u[general], v[general]
        a2u2g, b2v2g = a2u2[general], b2v2[general]
        t = np.where(
            (ug / a) * (ug / a) + (vg / b) * (vg / b) < 1.0,
            0.0,
            max(a, b) * np.sqrt(ug * ug + vg * vg),
        )
        P = np.empty_like(t)
        Q = np.empty_like(t)
        live = np.arange(t.size)
        for _ in range(64):
            tl = t[live]
            Pl = tl + a2
            Ql = tl + b2
            P[live], Q[live] = Pl, Ql
            f = Pl * Pl * (Ql * Ql) - a2u2g[live] * (Ql * Ql) - b2v2g[live] * (Pl * Pl)
            converged = np.abs(f) < 1e-09
            go = ~converged
            live = live[go]
            if live.size == 0:
                break
            Pl, Ql, f = Pl[go], Ql[go], f[go]
            fp = 2.0 * (Pl * Ql * (Pl + Ql) - a2u2g[live] * Ql - b2v2g[live] * Pl)
            t[live] = t[live] - f / fp
        x[general] = a2 * ug / P
        y[general] = b2 * vg / Q
    return x, y


def _closest_point_on_ellipsoid(radii, points, special_axis=None, fallback=None, radii_raw=None):
    """``WrapEllipsoid::findClosestPoint`` (Eberly, Graphics Gems IV), vectorised over points.

    ``special_axis`` 0/1/2 forces the 2-D ellipse in the plane of the other two axes (the point's
    coordinate on that axis is kept); None picks, as OpenSim, the plane of a coordinate within
    2e-13 of zero with the narrowest cross-section (sum of the other two radii of ``radii_raw``).
    Where the 3-D Newton iteration does not converge in 64 steps OpenSim leaves its output
    untouched: ``fallback`` (same shape as ``points``) is returned there, NaN if not given.
    """
    a, b, c = (float(x) for x in radii)
    pts = np.asarray(points, dtype=float)
    shape = pts.shape
    pts = pts.reshape(-1, 3)
    u, v, w = pts[:, 0], pts[:, 1], pts[:, 2]
    out = np.empty_like(pts)
    if special_axis is None:
        raw = radii if radii_raw is None else radii_raw
        sums = [
            float(raw[1]) + float(raw[2]),
            float(raw[0]) + float(raw[2]),
            float(raw[0]) + float(raw[1]),
        ]
        priority = sorted(range(3), key=lambda i: (sums[i], i))
        near = np.abs(pts) <= _ROUNDOFF_ERROR
        if not near.any():  # the usual case: no coordinate near zero, the 3-D iteration only
            fb = None if fallback is None else np.asarray(fallback, dtype=float).reshape(-1, 3)
            return _closest_point_on_ellipsoid_general(a, b, c, pts, fb).reshape(shape)
        axis_of = np.full(pts.shape[0], -1)
        for i in reversed(priority):
            axis_of = np.where(near[:, i], i, axis_of)
    else:
        axis_of = np.full(pts.shape[0], int(special_axis))
    m0, m1, m2 = axis_of == 0, axis_of == 1, axis_of == 2
    if m0.any():
        yy, zz = _closest_point_to_ellipse(b, c, v[m0], w[m0])
        out[m0] = np.stack([u[m0], yy, zz], axis=1)
    if m1.any():
        zz, xx = _closest_point_to_ellipse(c, a, w[m1], u[m1])
        out[m1] = np.stack([xx, v[m1], zz], axis=1)
    if m2.any():
        xx, yy = _closest_point_to_ellipse(a, b, u[m2], v[m2])
        out[m2] = np.stack([xx, yy, w[m2]], axis=1)
    general = axis_of < 0
    if general.any():
        fb = None if fallback is None else np.asarray(fallback, dtype=float).reshape(-1, 3)
        out[general] = _closest_point_on_ellipsoid_general(
            a, b, c, pts[general], None if fb is None else fb[general]
        )
    return out.reshape(shape)


#: Points per block of the 3-D Newton iteration: small enough for its ~20 work arrays to stay in
#: the CPU cache, large enough that NumPy's per-call overhead is small.
_NEWTON_BLOCK = 8192


def _closest_point_on_ellipsoid_samples(radii, sv, radii_raw):
    """:func:`_closest_point_on_ellipsoid` (automatic plane, NaN where not converged) for points
    given as three equal-shape coordinate arrays; returns a list of three such arrays."""
    a, b, c = (float(x) for x in radii)
    if any((np.abs(coordinate) <= _ROUNDOFF_ERROR).any() for coordinate in sv):
        # a coordinate near zero: the 2-D cases of findClosestPoint, on stacked points
        pts = np.stack(sv, axis=-1)
        closest = _closest_point_on_ellipsoid(
            radii, pts, None, np.full(pts.shape, np.nan), radii_raw
        )
        return [closest[..., i] for i in range(3)]
    shape = sv[0].shape
    x, y, z, converged = _ellipsoid_newton(a, b, c, *(coordinate.ravel() for coordinate in sv))
    out = []
    for coordinate in (x, y, z):
        coordinate[~converged] = np.nan
        out.append(coordinate.reshape(shape))
    return out


def _closest_point_on_ellipsoid_general(a, b, c, pts, fallback):
    """The 3-D branch of ``findClosestPoint`` for points (n x 3); see :func:`_ellipsoid_newton`.

    Where the iteration does not converge in 64 steps OpenSim leaves its output untouched:
    ``fallback`` there (NaN if None).
    """
    out = np.full(pts.shape, np.nan) if fallback is None else np.array(fallback, dtype=float)
    columns = [np.ascontiguousarray(pts[:, i]) for i in range(3)]
    x, y, z, converged = _ellipsoid_newton(a, b, c, *columns)
    out[converged, 0] = x[converged]
    out[converged, 1] = y[converged]
    out[converged, 2] = z[converged]
    return out


def _ellipsoid_newton(a, b, c, u, v, w):
    """``findClosestPoint``'s 3-D Newton iteration on its sextic in t, for 1-D arrays u, v, w.

    Returns x, y, z (the closest points; garbage where not converged) and ``converged``. Every
    point runs OpenSim's exact sequence of operations (the same products in the same order, so
    the same bits). The points go in blocks of :data:`_NEWTON_BLOCK`; in a block all iterate
    together, a point whose residual has fallen below 1e-9 keeps its t (so its residual stays
    below 1e-9: it is done, as OpenSim's ``return``), and the block stops when all are done.
    """
    a2, b2, c2 = a * a, b * b, c * c
    # an ellipsoid of revolution about x (b == c, as both of arm26's): then R == Q bit for bit,
    # and so R², P·R, Q·R and P + R are Q², P·Q, Q² and P + Q (fewer operations, same bits)
    same_bc = b2 == c2
    t_outside = max(a, b, c)
    n = u.shape[0]
    x, y, z = np.empty(n), np.empty(n), np.empty(n)
    converged = np.zeros(n, dtype=bool)
    for lo in range(0, n, _NEWTON_BLOCK):
        block = slice(lo, lo + _NEWTON_BLOCK)
        ub, vb, wb = u[block], v[block], w[block]
        a2u2, b2v2, c2w2 = a2 * (ub * ub), b2 * (vb * vb), c2 * (wb * wb)
        inside = (ub / a) * (ub / a) + (vb / b) * (vb / b) + (wb / c) * (wb / c) < 1.0
        t = np.where(inside, 0.0, t_outside * np.sqrt(ub * ub + vb * vb + wb * wb))
        first = 0
        if inside.all():  # t = 0 everywhere: the first step with P, Q, R the constants a2, b2, c2
            t, done = _ellipsoid_newton_step_at_zero(a2, b2, c2, a2u2, b2v2, c2w2)
            first = 64 if done.all() else 1
        for _ in range(first, 64):
            P, Q = t + a2, t + b2
            R = Q if same_bc else t + c2
            P2, Q2 = P * P, Q * Q
            R2 = Q2 if same_bc else R * R
            # f = P2*Q2*R2 - a2u2*Q2*R2 - b2v2*P2*R2 - c2w2*P2*Q2, left to right
            f = P2 * Q2
            f *= R2
            a2u2_q2 = a2u2 * Q2  # also fp's a2u2*QR when R == Q
            term = a2u2_q2 * R2
            f -= term
            np.multiply(b2v2, P2, out=term)
            term *= R2
            f -= term
            np.multiply(c2w2, P2, out=term)
            term *= Q2
            f -= term
            done = np.abs(f) < 1e-09
            if done.all():
                break
            # fp = 2*(PQR*(QR+PR+PQ) - a2u2*QR*(Q+R) - b2v2*PR*(P+R) - c2w2*PQ*(P+Q))
            PQ = P * Q
            PR = PQ if same_bc else P * R
            QR = Q2 if same_bc else Q * R
            fp = PQ * R
            pair = QR + PR
            pair += PQ
            fp *= pair
            if same_bc:
                term = a2u2_q2
            else:
                np.multiply(a2u2, QR, out=term)
            np.add(Q, R, out=pair)
            term *= pair
            fp -= term
            np.multiply(b2v2, PR, out=term)
            np.add(P, R, out=pair)
            term *= pair
            fp -= term
            np.multiply(c2w2, PQ, out=term)
            if not same_bc:  # with R == Q, P + R is P + Q
                np.add(P, Q, out=pair)
            term *= pair
            fp -= term
            fp *= 2.0
            np.divide(f, fp, out=f)
            if done.any():
                t = np.where(done, t, np.subtract(t, f, out=f))
            else:
                t = np.subtract(t, f, out=f)
        x[block] = a2 * ub / (t + a2)
        y[block] = b2 * vb / (t + b2)
        z[block] = c2 * wb / (t + c2)
        converged[block] = done
    return x, y, z, converged


def _ellipsoid_newton_step_at_zero(a2, b2, c2, a2u2, b2v2, c2w2):
    """:func:`_ellipsoid_newton`'s first step from t = 0: the same operations, with P = a2,
    Q = b2, R = c2 (0 + a2 is a2 exactly) as numbers. Returns the next t and ``done``."""
    P, Q, R = a2, b2, c2
    P2, Q2, R2 = P * P, Q * Q, R * R
    f = P2 * Q2 * R2 - a2u2 * Q2 * R2
    f -= b2v2 * P2 * R2
    f -= c2w2 * P2 * Q2
    done = np.abs(f) < 1e-09
    PQ, PR, QR = P * Q, P * R, Q * R
    fp = PQ * R * (QR + PR + PQ) - a2u2 * QR * (Q + R)
    fp -= b2v2 * PR * (P + R)
    fp -= c2w2 * PQ * (P + Q)
    fp *= 2.0
    t = np.subtract(0.0, f / fp)
    if done.any():
        t[done] = 0.0
    return t, done


def wrap_ellipsoid(
    p,
    s,
    dimensions: Sequence[float],
    quadrant: str = "all",
    *,
    method: str = "hybrid",
    n_arc_points: int = 0,
) -> WrapResult:
    """Wrap segment ``p -> s`` (wrap frame, frames x 3) over a ``WrapEllipsoid`` (radii x, y, z).

    ``WrapEllipsoid::wrapLine`` of OpenSim 4.6, branch by branch (all inside OpenSim's scaling
    of coordinates by 3 / sum(dimensions)):

    1. an end inside (normalised quadric < -1e-4): ``INSIDE_RADIUS``;
    2. the directions from the centre to p and s within 1e-4 of parallel: no wrap;
    3. the straight segment must cross the ellipsoid (both roots in (0, 1)): otherwise no wrap —
       with or without quadrant;
    4. the point c1 on the surface that sets the wrapping plane: ``hybrid`` (default) blends
       "Frans" (the crossing of the line with the coordinate plane most normal to it) and "fan"
       (the average direction to the surface from 298 points along the chord) by how parallel the
       line is to that axis; ``midpoint`` and ``axial`` as OpenSim;
    5. with a quadrant, c1 on the inactive side is mirrored to the active side (and pulled to the
       bisection by the fan weight);
    6. tangent points r1, r2 in the plane through p, s and c1, by OpenSim's damped Gauss-Newton
       iteration (``calcTangentPoint``, residual below 1e-8, same steps);
    7. arc length: the plane section sampled every 1 mm of chord (at most 499 segments), summed
       as a polyline, exactly as ``CalcDistanceOnEllipsoid``; with a quadrant a wrong-way first
       or last segment forces the far-side wrap.

    Every wrapped frame is ``MANDATORY_WRAP``, as in OpenSim.
    """
    p = _as_points(p, "p")
    s = _as_points(s, "s")
    if p.shape != s.shape:
        raise HistactError(None, f"p and s differ in shape: {p.shape} and {s.shape}")
    dims = np.asarray(dimensions, dtype=float).reshape(3)
    if np.any(~(dims > 0.0)):
        raise HistactError(None, f"ellipsoid dimensions must be positive, got {dims.tolist()}")
    wrap_axis, wrap_sign = parse_quadrant(quadrant)
    method = parse_wrap_method(method)
    out = _empty_result(p.shape[0], n_arc_points)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        _ellipsoid_core(p, s, dims, wrap_axis, wrap_sign, method, out)
    return WrapResult(**out)


def _ellipsoid_core(p_in, s_in, dims, wrap_axis, wrap_sign, method, out):
    factor = 3.0 / (dims[0] + dims[1] + dims[2])
    p1 = p_in * factor
    p2 = s_in * factor
    m = np.zeros(3)
    a = dims * factor
    p1e = np.full(p1.shape[0], -1.0)
    p2e = np.full(p1.shape[0], -1.0)
    for i in range(3):
        p1e = p1e + ((p1[:, i] - m[i]) / a[i]) ** 2
        p2e = p2e + ((p2[:, i] - m[i]) / a[i]) ** 2
    status = out["status"]
    inside = (p1e < -0.0001) | (p2e < -0.0001)
    status[inside] = INSIDE_RADIUS

    p1p2 = p1 - p2
    p1m, _ = _normalize_or_zero(p1 - m)
    p2m, _ = _normalize_or_zero(p2 - m)
    ppm = _dot(p1m, p2m) - 1.0
    collinear = np.abs(ppm) < 0.0001
    f1 = p1p2 / a
    f2 = (p2 - m) / a
    aa = _dot(f1, f1)
    bb = 2.0 * _dot(f1, f2)
    cc = _dot(f2, f2) - 1.0
    disc = bb * bb - 4.0 * aa * cc
    l1 = (-bb + np.sqrt(disc)) / (2.0 * aa)
    l2 = (-bb - np.sqrt(disc)) / (2.0 * aa)
    crosses = (disc >= 0.0) & (0.0 < l1) & (l1 < 1.0) & (0.0 < l2) & (l2 < 1.0)
    idx = np.flatnonzero(~inside & ~collinear & crosses)
    if idx.size == 0:
        return
    P1, P2, P1P2 = p1[idx], p2[idx], p1p2[idx]
    P1E, P2E = p1e[idx], p2e[idx]
    k = idx.size
    r1 = P2 + l1[idx][:, None] * P1P2
    r2 = P2 + l2[idx][:, None] * P1P2

    c1, t_best, fan_weight = _ellipsoid_wrapping_point(r1, r2, P1P2, a, dims, m, method)
    if method == "axial":
        use_c1 = (t_best > 0.0) & (t_best < 1.0)
    else:
        use_c1 = np.ones(k, dtype=bool)
    r1 = np.where(use_c1[:, None], c1, r1)
    r2 = np.where(use_c1[:, None], c1, r2)

    if wrap_sign != 0:
        dist = c1[:, wrap_axis] - m[wrap_axis]
        flip = _dsign(dist) != wrap_sign
        orig = c1.copy()
        c1f = c1.copy()
        c1f[:, wrap_axis] = -c1f[:, wrap_axis]
        r1 = np.where(flip[:, None], c1f, r1)
        r2 = np.where(flip[:, None], c1f, r2)
        # OpenSim's EQUAL_WITHIN_ERROR(fanWeight, -Infinity) is never true: fanWeight stays -inf
        fw = np.minimum(fan_weight, 1.0)
        pull = flip & (fw > 0.0)
        if pull.any():
            bisection = (orig[:, wrap_axis] + c1f[:, wrap_axis]) / 2.0
            tc1 = c1f.copy()
            tc1[:, wrap_axis] = tc1[:, wrap_axis] + fw * (bisection - tc1[:, wrap_axis])
            projected = _closest_point_on_ellipsoid(a, tc1[pull], None, tc1[pull], dims)
            c1f[pull] = projected
        c1 = np.where(flip[:, None], c1f, c1)

    p1c1 = P1 - c1
    vs, _ = _normalize_or_zero(_cross(P1P2, p1c1))
    vs4 = -_dot(vs, c1)
    # r1 from p1 and r2 from p2: independent solves, done together (rows k.. are r2's)
    both = _ellipsoid_tangent_point(
        np.concatenate([P1E, P2E]),
        np.concatenate([r1, r2]),
        np.concatenate([P1, P2]),
        m,
        a,
        np.concatenate([vs, vs]),
        np.concatenate([vs4, vs4]),
    )
    r1, r2 = both[:k], both[k:]

    far = np.zeros(k, dtype=bool)
    length, w1, w2, more_than_two, geom = _ellipsoid_surface_distance(
        r1, r2, m, a, vs, vs4, far, factor
    )
    if wrap_sign != 0:
        r1p1, _ = _normalize_or_zero(P1 - r1)
        r1w1, _ = _normalize_or_zero(w1 - r1)
        r2p2, _ = _normalize_or_zero(P2 - r2)
        r2w2, _ = _normalize_or_zero(w2 - r2)
        wrong = more_than_two & ((_dot(r1p1, r1w1) > 0.0) | (_dot(r2p2, r2w2) > 0.0))
        if wrong.any():
            far = wrong
            sel = np.flatnonzero(wrong)
            len2, _, _, _, geom2 = _ellipsoid_surface_distance(
                r1[sel], r2[sel], m, a, vs[sel], vs4[sel], far[sel], factor
            )
            length[sel] = len2
            for key in geom:
                geom[key][sel] = geom2[key]

    rows = idx
    status[rows] = MANDATORY_WRAP
    out["r1"][rows] = r1 / factor
    out["r2"][rows] = r2 / factor
    out["arc_length"][rows] = length / factor
    if out["arc_points"] is not None:
        n_pts = out["arc_points"].shape[1]
        out["arc_points"][rows] = _ellipsoid_section_points(geom, m, a, n_pts) / factor
        out["arc_points"][rows, 0] = r1 / factor
        out["arc_points"][rows, -1] = r2 / factor


def _ellipsoid_wrapping_point(r1, r2, p1p2, a, dims, m, method):
    """The 'COMPUTE WRAPPING PLANE' block of WrapEllipsoid::wrapLine: c1 (and helpers)."""
    k = r1.shape[0]
    r1r2 = r2 - r1
    mu, _ = _normalize_or_zero(p1p2)
    mu = np.abs(mu)
    t = (m - r1) / r1r2  # per axis: where the chord crosses that coordinate plane
    t_sv = r1[:, None, :] + t[:, :, None] * r1r2[:, None, :]  # (k, axis, 3)
    t_c1 = np.empty_like(t_sv)
    for i in range(3):
        t_c1[:, i] = _closest_point_on_ellipsoid(a, t_sv[:, i], special_axis=i)
    best = np.zeros(k, dtype=np.int64)
    for i in (1, 2):
        best = np.where(mu[:, i] > mu[np.arange(k), best], i, best)
    rows = np.arange(k)
    mu_best = mu[rows, best]
    t_best = t[rows, best]
    fan_weight = np.full(k, -np.inf)
    c1 = np.full((k, 3), np.nan)
    if method in ("hybrid", "axial"):
        if method == "hybrid":
            blend = mu_best > _MU_BLEND_MIN
            fade = np.ones(k)
            fade = np.where(
                (t_best < 0.0) | (t_best > 1.0),
                0.0,
                np.where(
                    t_best < _SV_BOUNDARY_BLEND,
                    t_best / _SV_BOUNDARY_BLEND,
                    np.where(
                        t_best > 1.0 - _SV_BOUNDARY_BLEND, (1.0 - t_best) / _SV_BOUNDARY_BLEND, 1.0
                    ),
                ),
            )
            faded = blend & (fade < 1.0)
            mu_best = np.where(faded, _MU_BLEND_MIN + fade * (mu_best - _MU_BLEND_MIN), mu_best)
        frans = (mu_best > _MU_BLEND_MIN) if method == "hybrid" else np.ones(k, dtype=bool)
        c1 = np.where(frans[:, None], t_c1[rows, best], c1)
        if method == "hybrid":
            fan = np.flatnonzero(mu_best < _MU_BLEND_MAX)
            if fan.size:
                c1_fan, fw = _ellipsoid_fan(
                    r1[fan], r1r2[fan], a, dims, mu_best[fan], c1[fan], t_c1[fan, 0], t_c1[fan, 1]
                )
                c1[fan] = c1_fan
                fan_weight[fan] = fw
    else:  # midpoint
        sv = r1 + 0.5 * (r2 - r1)
        c1 = _closest_point_on_ellipsoid(a, sv, None, None, dims)
    return c1, t_best, fan_weight


def _ellipsoid_fan(r1, r1r2, a, dims, mu_best, c1_frans, first_fallback, second_frans):
    """The 'fan' technique: 298 surface-normal samples along the chord, blended with Frans."""
    v_sum = _fan_normal_sum(r1, r1r2, a, dims, first_fallback)
    v_sum, _ = _normalize_or_zero(v_sum)
    sv_mid = r1 + 0.5 * r1r2
    c1_fan0 = sv_mid + v_sum
    full_fan = mu_best <= _MU_BLEND_MIN
    c1 = np.empty_like(c1_fan0)
    fan_weight = np.empty(mu_best.shape)
    if full_fan.any():
        c1[full_fan] = _closest_point_on_ellipsoid(
            a, c1_fan0[full_fan], None, c1_frans[full_fan], dims
        )
        fan_weight[full_fan] = 1.0
    blend = ~full_fan
    if blend.any():
        tb = (mu_best[blend] - _MU_BLEND_MIN) / (_MU_BLEND_MAX - _MU_BLEND_MIN)
        one_minus = 1.0 - tb
        c1_fan1 = _closest_point_on_ellipsoid(a, c1_fan0[blend], None, second_frans[blend], dims)
        c1_mix = tb[:, None] * c1_frans[blend] + one_minus[:, None] * c1_fan1
        c1[blend] = _closest_point_on_ellipsoid(a, c1_mix, None, c1_frans[blend], dims)
        fan_weight[blend] = one_minus
    return c1, fan_weight


def _fan_normal_sum(r1, r1r2, a, dims, first_fallback):
    """Sum over the fan's 298 samples sv = r1 + (j / 300) r1r2 of the unit vectors from sv to
    its closest surface point, in OpenSim's order (frames x 3).

    The samples go a few at a time (:data:`_NEWTON_BLOCK` samples: sample j for all frames, then
    j + 1, ...): the work arrays stay in the CPU cache, and neighbouring samples need about as
    many Newton steps, so a block's iteration stops early. Each frame's arithmetic is the same.
    """
    tt = np.arange(1, _NUM_FAN_SAMPLES - 1) / _NUM_FAN_SAMPLES
    k = r1.shape[0]
    start = [np.ascontiguousarray(r1[:, i]) for i in range(3)]
    chord = [np.ascontiguousarray(r1r2[:, i]) for i in range(3)]
    v_sum = [np.zeros(k) for _ in range(3)]
    # a sample whose Newton iteration fails keeps the previous sample's point (OpenSim's
    # t_c1[0]), the first one the fallback
    previous = [np.array(first_fallback[:, i], dtype=float) for i in range(3)]
    samples_per_block = max(1, _NEWTON_BLOCK // max(k, 1))
    for j0 in range(0, tt.size, samples_per_block):
        tj = tt[j0 : j0 + samples_per_block, None]
        sv = [start[i][None, :] + tj * chord[i][None, :] for i in range(3)]  # samples x frames
        closest = _closest_point_on_ellipsoid_samples(a, sv, dims)
        bad = np.isnan(closest[0])
        if bad.any():
            ok = ~np.concatenate([np.zeros((1, k), bool), bad], axis=0)
            last_ok = np.maximum.accumulate(
                np.where(ok, np.arange(ok.shape[0])[:, None], 0), axis=0
            )
            for i in range(3):
                filled = np.concatenate([previous[i][None, :], closest[i]], axis=0)
                closest[i] = np.take_along_axis(filled, last_ok, axis=0)[1:]
        previous = [closest[i][-1] for i in range(3)]
        # WrapMath::NormalizeOrZero of each closest - sv, added to the sum sample by sample
        vx, vy, vz = (closest[i] - sv[i] for i in range(3))
        mag = np.sqrt(vx * vx + vy * vy + vz * vz)
        scale = 1.0 / mag
        zero = ~(mag >= _SIMTK_EPS)  # NormalizeOrZero's zero vector (also for NaN)
        any_zero = zero.any()
        for i, vi in enumerate((vx, vy, vz)):
            unit = vi * scale
            if any_zero:
                unit[zero] = 0.0
            for row in unit:
                v_sum[i] += row
    return np.stack(v_sum, axis=1)


def _ellipsoid_residuals(r1, d1, p1, m, a, vs, vs4, need_ee=True):
    """``calcTangentPoint``'s four residuals (rows x 4, or None unless ``need_ee``) and their
    sum of squares: in the plane, on the ellipsoid, and p1 and r1 on r1's tangent plane."""
    r1m = r1 - m
    nr1 = 2.0 * r1m / (a * a)
    q = r1m / a
    e0 = _dot(vs, r1) + vs4
    e1 = -1.0 + q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2]
    e2 = _dot(nr1, r1) + d1
    e3 = _dot(nr1, p1) + d1
    ssq = e0**2 + e1**2 + e2**2 + e3**2
    return (np.stack([e0, e1, e2, e3], axis=1) if need_ee else None), ssq


def _rows_of(mask: np.ndarray):
    """Index for the True rows of ``mask``: a plain slice when all are (no copies), None if none."""
    if mask.all():
        return slice(None)
    rows = np.flatnonzero(mask)
    return rows if rows.size else None


def _ellipsoid_tangent_point(p1e, r1_start, p1, m, a, vs, vs4):
    """``WrapEllipsoid::calcTangentPoint``: OpenSim's damped Gauss-Newton steps, frame-masked.

    Solves for r1 on the ellipsoid, in the plane (vs, vs4), with p1 on r1's tangent plane; each
    frame follows exactly OpenSim's sequence of trial steps (damping x4 until the residual falls,
    then step doubling while it keeps falling, then one step back).
    """
    r1 = np.array(r1_start, dtype=float)
    on_surface = np.abs(p1e) < 0.0001
    r1[on_surface] = p1[on_surface]
    idx = np.flatnonzero(~on_surface)
    if idx.size == 0:
        return r1
    R, P, VS, VS4 = r1[idx].copy(), p1[idx], vs[idx], vs4[idx]
    k = idx.size
    a2 = a * a
    nr1 = 2.0 * (R - m) / a2
    d1 = -_dot(nr1, R)
    ee, ssq = _ellipsoid_residuals(R, d1, P, m, a, VS, VS4)
    ssqo = ssq.copy()
    alpha = np.full(k, 0.01)
    p1m, _ = _normalize_or_zero(P - m)
    for _nit in range(50):
        act = np.flatnonzero(ssq > _ELLIPSOID_TINY)
        if act.size == 0:
            break
        Ra, Pa, VSa, VS4a = R[act], P[act], VS[act], VS4[act]
        dedth = np.zeros((act.size, 4, 4))
        dedth[:, :3, 0] = VSa
        dedth[:, :3, 1] = 2.0 * (Ra - m) / a2
        dedth[:, :3, 2] = 2.0 * (2.0 * Ra - m) / a2
        dedth[:, :3, 3] = 2.0 * Pa / a2
        dedth[:, 3, 2] = 1.0
        dedth[:, 3, 3] = 1.0
        p1r1, _ = _normalize_or_zero(Pa - Ra)
        pcos = _dot(p1r1, p1m[act])
        dd = np.where(pcos > 0.1, 1.0 - pcos**100, 1.0)
        ee_a = ee[act]
        v = -(dedth[:, :, 0] * ee_a[:, None, 0])
        for j in range(1, 4):
            v = v - dedth[:, :, j] * ee_a[:, None, j]
        dedth2 = np.einsum("nik,njk->nij", dedth, dedth)
        diag = dedth2[:, np.arange(4), np.arange(4)].copy()
        d1a, ssq_a, ssqo_a, alpha_a = d1[act], ssq[act], ssqo[act], alpha[act]
        ee_cur = ee_a
        vt = np.zeros((act.size, 4))
        # damping loop: while the residual does not fall, damp more (steps accumulate)
        loop = ssq_a >= ssqo_a
        for _nit2 in range(1000):
            sel = _rows_of(loop)
            if sel is None:
                break
            mat = dedth2[sel].copy()
            mat[:, np.arange(4), np.arange(4)] = diag[sel] * (1.0 + alpha_a[sel])[:, None]
            inv = np.linalg.inv(mat)
            step = np.einsum("nij,nj->ni", dd[sel, None, None] * inv, v[sel]) / 16.0
            vt[sel] = step
            Ra[sel] = Ra[sel] + step[:, :3]
            d1a[sel] = d1a[sel] + step[:, 3]
            e_new, s_new = _ellipsoid_residuals(
                Ra[sel], d1a[sel], Pa[sel], m, a, VSa[sel], VS4a[sel]
            )
            ee_cur[sel] = e_new
            ssqo_a[sel] = ssq_a[sel]
            ssq_a[sel] = s_new
            alpha_a[sel] *= 4.0
            loop[sel] = s_new >= ssqo_a[sel]
        alpha_a /= 8.0
        # step-doubling loop: while the residual keeps falling, double the last step
        fakt = np.full(act.size, 0.5)
        loop = ssq_a <= ssqo_a
        for _nit2 in range(1000):
            sel = _rows_of(loop)
            if sel is None:
                break
            fakt[sel] *= 2.0
            Ra[sel] = Ra[sel] + vt[sel, :3] * fakt[sel, None]
            d1a[sel] = d1a[sel] + vt[sel, 3] * fakt[sel]
            _, s_new = _ellipsoid_residuals(
                Ra[sel], d1a[sel], Pa[sel], m, a, VSa[sel], VS4a[sel], need_ee=False
            )
            ssqo_a[sel] = ssq_a[sel]
            ssq_a[sel] = s_new
            loop[sel] = s_new <= ssqo_a[sel]
        Ra = Ra - vt[:, :3] * fakt[:, None]
        d1a = d1a - vt[:, 3] * fakt
        e_new, s_new = _ellipsoid_residuals(Ra, d1a, Pa, m, a, VSa, VS4a)
        R[act], d1[act], ee[act] = Ra, d1a, e_new
        ssq[act] = s_new
        ssqo[act] = s_new
        alpha[act] = alpha_a
    r1[idx] = R
    return r1


def _ellipsoid_surface_distance(r1, r2, m, a, vs, vs4, far, factor):
    """``WrapEllipsoid::CalcDistanceOnEllipsoid``: polyline length over the plane section.

    Returns the (normalised) length, the second and second-to-last wrap points, whether there are
    more than two wrap points, and the section geometry (for visualisation).
    """
    k = r1.shape[0]
    dr = r1 - r2
    chord = _norm(dr) / factor
    short = chord < _ELLIPSOID_SEGMENT_LENGTH
    n_seg = np.where(short, 1, (chord / _ELLIPSOID_SEGMENT_LENGTH).astype(np.int64))
    n_seg = np.minimum(n_seg, _ELLIPSOID_MAX_SEGMENTS)
    imax = np.zeros(k, dtype=np.int64)
    absvs = np.abs(vs)
    for i in (1, 2):
        imax = np.where(absvs[:, i] > absvs[np.arange(k), imax], i, imax)
    u = np.eye(3)[imax]
    mu = (-_dot(vs, np.broadcast_to(m, vs.shape)) - vs4) / _dot(vs, u)
    a0 = m + mu[:, None] * u
    ar1, _ = _normalize_or_zero(r1 - a0)
    ar2, _ = _normalize_or_zero(r2 - a0)
    phi0 = np.arccos(_dot(ar1, ar2))
    dphi = np.where(far, -(2.0 * np.pi - phi0) / n_seg, phi0 / n_seg)
    vsz, _ = _normalize_or_zero(_cross(ar1, ar2))
    vsy = _cross(vsz, ar1)
    geom = {"a0": a0, "ar1": ar1, "vsy": vsy, "total_angle": dphi * n_seg}

    n_max = int(n_seg.max()) if k else 1
    pts = np.repeat(r2[:, None, :], n_max + 1, axis=1)
    pts[:, 0] = r1
    if n_max >= 2:
        j = np.arange(1, n_max)  # interior point j is OpenSim's s[j - 1]
        interior = j[None, :] < n_seg[:, None]
        pts_int = _ellipsoid_section_point(a0, ar1, vsy, dphi[:, None] * j[None, :], m, a)
        pts[:, 1:n_max] = np.where(interior[..., None], pts_int, r2[:, None, :])
    seg = np.diff(pts, axis=1)
    seg_len = np.sqrt(seg[..., 0] ** 2 + seg[..., 1] ** 2 + seg[..., 2] ** 2)
    length = np.zeros(k)
    for j in range(n_max):  # running sum in OpenSim's order
        length += seg_len[:, j]
    length = np.where(short, chord * factor, length)
    rows = np.arange(k)
    w1 = pts[:, 1]
    w2 = pts[rows, n_seg - 1]
    more_than_two = ~short & (n_seg >= 2)
    return length, w1, w2, more_than_two, geom


def _ellipsoid_section_point(a0, ar1, vsy, phi, m, a):
    """Point of the plane section seen from a0 at angle phi from ar1 (CalcDistanceOnEllipsoid)."""
    r = ar1[:, None, :] * np.cos(phi)[..., None] + vsy[:, None, :] * np.sin(phi)[..., None]
    f1 = r / a
    f2 = ((a0 - m) / a)[:, None, :]
    aa = _dot(f1, f1)
    bb = 2.0 * _dot(f1, f2)
    cc = _dot(f2, f2) - 1.0
    mu3 = (-bb + np.sqrt(bb * bb - 4.0 * aa * cc)) / (2.0 * aa)
    return a0[:, None, :] + mu3[..., None] * r


def _ellipsoid_section_points(geom, m, a, n_pts):
    t = np.linspace(0.0, 1.0, n_pts)
    phi = geom["total_angle"][:, None] * t[None, :]
    return _ellipsoid_section_point(geom["a0"], geom["ar1"], geom["vsy"], phi, m, a)


# --------------------------------------------------------------------------------------------
# One interface
# --------------------------------------------------------------------------------------------


_KINDS = {
    "cylinder": "cylinder",
    "WrapCylinder": "cylinder",
    "sphere": "sphere",
    "WrapSphere": "sphere",
    "ellipsoid": "ellipsoid",
    "WrapEllipsoid": "ellipsoid",
}


def _surface_kind(kind: str) -> str:
    try:
        return _KINDS[kind]
    except KeyError:
        raise HistactError(
            None,
            f"wrap object kind {kind!r} is not supported (WrapCylinder, WrapSphere, WrapEllipsoid)",
        ) from None


@dataclass(frozen=True)
class WrapSurface:
    """A wrap object's shape as OpenSim describes it (no pose: that comes per frame).

    ``kind``: ``cylinder`` (``radius``, ``length``), ``sphere`` (``radius``) or ``ellipsoid``
    (``dimensions``: the three radii); OpenSim's class names (``WrapCylinder``, ...) are accepted
    too. ``quadrant`` as OpenSim, ``active`` as the wrap object's ``active`` property (an
    inactive wrap object never wraps). Any object with these attributes can stand in for it
    (e.g. :class:`histact.model.model.WrapObject`).
    """

    kind: str
    radius: float | None = None
    length: float | None = None
    dimensions: tuple[float, float, float] | None = None
    quadrant: str = "all"
    active: bool = True
    name: str = ""

    def __post_init__(self):
        _surface_kind(self.kind)
        parse_quadrant(self.quadrant)


def wrap_line(
    surface,
    p,
    s,
    *,
    method: str = "hybrid",
    single_wrap: bool = True,
    n_arc_points: int = 0,
) -> WrapResult:
    """``WrapObject::wrapLine`` for any supported surface; ``p``/``s`` in the wrap frame.

    ``surface``: a :class:`WrapSurface` or any object with its attributes. ``method`` matters
    for the ellipsoid only, ``single_wrap`` for the cylinder only (see :func:`wrap_cylinder`).
    An inactive surface gives no wrap in every frame.
    """
    kind = _surface_kind(surface.kind)
    quadrant = getattr(surface, "quadrant", "all") or "all"
    if not getattr(surface, "active", True):
        n = _as_points(p, "p").shape[0]
        return WrapResult(**_empty_result(n, n_arc_points))
    if kind == "cylinder":
        return wrap_cylinder(
            p,
            s,
            float(surface.radius),
            float(surface.length),
            quadrant,
            single_wrap=single_wrap,
            n_arc_points=n_arc_points,
        )
    if kind == "sphere":
        return wrap_sphere(p, s, float(surface.radius), quadrant, n_arc_points=n_arc_points)
    return wrap_ellipsoid(
        p, s, surface.dimensions, quadrant, method=method, n_arc_points=n_arc_points
    )


# --------------------------------------------------------------------------------------------
# GeometryPath::applyWrapObjects
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PathWrapSpec:
    """One entry of a GeometryPath's ``PathWrapSet``: which surface, ``method`` and ``range``.

    ``range`` is OpenSim's 1-based (first, last) path-point indices the wrap may act on; values
    below 1 mean the first / last point.
    """

    surface: WrapSurface
    method: str = "hybrid"
    range: tuple[int, int] = (-1, -1)

    def __post_init__(self):
        parse_wrap_method(self.method)
        _surface_kind(self.surface.kind)


@dataclass(frozen=True)
class WrappedPath:
    """The path after wrapping, per frame (OpenSim's ``currentPath`` and its length).

    ``length``: path length (frames), as ``GeometryPath::getLength``.
    ``nodes``: node ids in path order (frames x K, -1 after the end): ids 0..P-1 are the path
    points, P + 2w and P + 2w + 1 the tangent points r1, r2 of PathWrap w.
    ``node_positions``: ground positions per node id (frames x (P + 2W) x 3, NaN for tangent points
    not in the path) as OpenSim's ``getLocationInGround`` returns them — which for a tangent point
    is its position when first read during the path computation (see :func:`compute_wrapped_path`);
    these are the positions the length is made of.
    ``tangent_points``: frames x W x 2 x 3, the tangent points r1, r2 in ground as the last wrap
    computation left them (OpenSim's ``PathWrapPoint::getLocation`` mapped to ground; NaN when not
    wrapped). ``wrapped``: frames x W. ``arc_length``: frames x W, the wrap length over the surface
    (0 when not wrapped); the segment from node P + 2w to P + 2w + 1 counts ``arc_length[:, w]``,
    every other segment the straight distance between ``node_positions``.
    """

    length: np.ndarray
    nodes: np.ndarray
    node_positions: np.ndarray
    tangent_points: np.ndarray
    wrapped: np.ndarray
    arc_length: np.ndarray
    n_points: int

    def node_count(self) -> np.ndarray:
        """Number of nodes in each frame's path."""
        return (self.nodes >= 0).sum(axis=1)


def _to_wrap_frame(points_g, rot, origin):
    # x_W = R^T (x_G - o)
    return np.einsum("nji,nj->ni", rot, points_g - origin)


def _to_ground(points_w, rot, origin):
    return np.einsum("nij,nj->ni", rot, points_w) + origin


class _PathState:
    """Per-frame bookkeeping of GeometryPath::applyWrapObjects (internal).

    ``keys`` orders the path: a node is in the path where its key is finite; path points sit at
    their index, a wrap's tangent points get keys between the two nodes of the segment they wrap.
    ``local`` holds each node's current location (the tangent points' ``getLocation``, mapped to
    ground); ``cached``/``cached_ok`` emulate ``Point::getLocationInGround``'s cache, which keeps
    the value of the first read in a state.
    """

    def __init__(self, points, active, n_wraps):
        n, n_pts, _ = points.shape
        self.n_pts = n_pts
        self.n_wraps = n_wraps
        n_nodes = n_pts + 2 * n_wraps
        self.local = np.full((n, n_nodes, 3), np.nan)
        self.local[:, :n_pts] = points
        self.cached = self.local.copy()
        self.cached_ok = np.zeros((n, n_nodes), dtype=bool)
        self.cached_ok[:, :n_pts] = True
        keys = np.where(active, np.arange(n_pts, dtype=float)[None, :], np.nan)
        self.keys = np.concatenate([keys, np.full((n, 2 * n_wraps), np.nan)], axis=1)
        self.arc = np.zeros((n, n_wraps))
        self.wrapped = np.zeros((n, n_wraps), dtype=bool)

    def order(self, rows):
        k = self.keys[rows]
        order = np.argsort(np.where(np.isnan(k), np.inf, k), axis=1, kind="stable")
        return order, (~np.isnan(k)).sum(axis=1)

    def ground(self, rows, node_ids):
        """``getLocationInGround`` of nodes (rows x m ids): freeze the cache at the first read."""
        rr = np.broadcast_to(rows.reshape(-1, *([1] * (node_ids.ndim - 1))), node_ids.shape)
        fresh = ~self.cached_ok[rr, node_ids]
        if fresh.any():
            fr, fn = rr[fresh], node_ids[fresh]
            self.cached[fr, fn] = self.local[fr, fn]
            self.cached_ok[fr, fn] = True
        return self.cached[rr, node_ids]

    def is_wrap_segment(self, a_id, b_id):
        n_pts = self.n_pts
        return (a_id >= n_pts) & (b_id == a_id + 1) & ((a_id - n_pts) % 2 == 0)

    def length(self, rows):
        """``GeometryPath::calcPathLength`` for the frames ``rows``."""
        order, count = self.order(rows)
        in_path = np.arange(order.shape[1])[None, :] < count[:, None]
        safe = np.where(in_path, order, 0)
        pos = self.ground(rows, safe)
        seg = np.linalg.norm(np.diff(pos, axis=1), axis=2)
        a_id, b_id = order[:, :-1], order[:, 1:]
        if self.n_wraps:
            w_of = np.clip((a_id - self.n_pts) // 2, 0, self.n_wraps - 1)
            seg = np.where(self.is_wrap_segment(a_id, b_id), self.arc[rows[:, None], w_of], seg)
        valid = np.arange(order.shape[1] - 1)[None, :] < (count - 1)[:, None]
        return np.where(valid, seg, 0.0).sum(axis=1)

    def nodes_out(self):
        order, count = self.order(np.arange(self.keys.shape[0]))
        return np.where(np.arange(order.shape[1])[None, :] < count[:, None], order, -1)


def compute_wrapped_path(
    points: np.ndarray,
    wraps: Sequence[PathWrapSpec],
    wrap_rotations: Sequence[np.ndarray],
    wrap_origins: Sequence[np.ndarray],
    point_active: np.ndarray | None = None,
) -> WrappedPath:
    """A GeometryPath's wrapped path and length, as ``GeometryPath::computePath`` in OpenSim 4.6.

    Parameters
    ----------
    points : frames x P x 3
        Ground positions of the path points, in the order of the ``PathPointSet``.
    wraps : PathWrapSpec per ``PathWrap``, in the order of the ``PathWrapSet``.
    wrap_rotations, wrap_origins : per PathWrap, frames x 3 x 3 and frames x 3
        Pose of the wrap object's frame in ground (``x_ground = R @ x_wrap + origin``): the body's
        ground pose composed with the wrap object's ``translation`` / ``xyz_body_rotation``.
    point_active : frames x P bool, optional
        Whether each path point is active (conditional via points); all active if omitted.

    What ``applyWrapObjects`` does and this reproduces, per frame: each PathWrap (in order, or
    in swapped order, see below) first removes its tangent points from the path, then looks at
    the path segments between the first and last *active* points of its ``range`` (segments
    between two tangent points of one wrap excluded); the first segment whose wrap is
    ``MANDATORY_WRAP`` is taken, otherwise the ``WRAPPED`` one that lengthens the path least
    (``calcPathLengthChange``); its tangent points are inserted into that segment. With one
    PathWrap this runs once; with several it repeats up to 8 times until the path length changes
    by less than 0.5 mm; after the first pass, if the first wrap missed and the second had a point
    inside, the first two swap places. A range without active points stops the whole wrapping
    for that frame (OpenSim returns). Lengths follow ``calcPathLength``.

    One OpenSim 4.6 behaviour that matters with several wraps: ``Point::getLocationInGround``
    caches a point's ground position at its first read in a state, and ``calcPathLength`` and
    ``calcPathLengthChange`` read tangent points that way, while the wrap computations read the
    current (``getLocation``) value. So a tangent point that moves in a later pass keeps, for the
    length, the ground position it had when first read. Reproduced (``node_positions``).
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise HistactError(None, f"points must be frames x P x 3, got shape {pts.shape}")
    n, n_pts, _ = pts.shape
    n_wraps = len(wraps)
    if len(wrap_rotations) != n_wraps or len(wrap_origins) != n_wraps:
        raise HistactError(None, "one wrap rotation and origin per PathWrap are needed")
    rots = [np.broadcast_to(np.asarray(r, dtype=float), (n, 3, 3)) for r in wrap_rotations]
    origins = [np.broadcast_to(np.asarray(o, dtype=float), (n, 3)) for o in wrap_origins]
    active = (
        np.ones((n, n_pts), dtype=bool)
        if point_active is None
        else np.asarray(point_active, dtype=bool)
    )
    if active.shape != (n, n_pts):
        raise HistactError(None, f"point_active must be {(n, n_pts)}, got {active.shape}")

    state = _PathState(pts, active, n_wraps)
    wrap_order = np.tile(np.arange(n_wraps), (n, 1))
    single = n_wraps == 1
    max_passes = 0 if n_wraps == 0 else (1 if single else _PATH_MAX_PASSES)
    last_length = np.full(n, np.inf)
    running = np.ones(n, dtype=bool)  # frames still iterating
    stopped = np.zeros(n, dtype=bool)  # OpenSim's 'return': a range without active points
    # with several passes, a segment between two path points (which never move) wraps the same
    # in every pass: its result is kept per PathWrap and reused (the same inputs, the same bits)
    memos = [None if single else _SegmentMemo(n, n_pts) for _ in range(n_wraps)]

    for kk in range(max_passes):
        result = np.zeros((n, n_wraps), dtype=np.int8)
        for i in range(n_wraps):
            rows_all = np.flatnonzero(running & ~stopped)
            w_here = wrap_order[rows_all, i]
            for w in np.unique(w_here):
                rows = rows_all[w_here == w]
                _apply_one_wrap(
                    state,
                    rows,
                    w,
                    i,
                    wraps[w],
                    single,
                    rots[w],
                    origins[w],
                    active,
                    result,
                    stopped,
                    memos[w],
                )
        running &= ~stopped
        rows = np.flatnonzero(running)
        if rows.size == 0 or kk == max_passes - 1:
            break  # after the last pass the final length below is the same computation
        length = state.length(rows)
        converged = np.abs(length - last_length[rows]) < _PATH_LENGTH_TOLERANCE
        last_length[rows] = length
        running[rows[converged]] = False
        if kk == 0 and n_wraps > 1:
            # first wrap missed, second had a point inside: swap them and drop wrap 0's points
            rows = rows[~converged]
            swap = rows[(result[rows, 0] == NO_WRAP) & (result[rows, 1] == INSIDE_RADIUS)]
            wrap_order[swap, 0] = 1
            wrap_order[swap, 1] = 0
            state.keys[swap, n_pts] = np.nan
            state.keys[swap, n_pts + 1] = np.nan
        if not running.any():
            break

    length = state.length(np.arange(n))
    in_path = ~np.isnan(state.keys)
    node_positions = np.where(in_path[..., None], state.cached, np.nan)
    wrapped = state.wrapped & in_path[:, n_pts::2]
    tangent = state.local[:, n_pts:].reshape(n, n_wraps, 2, 3)
    tangent = np.where(wrapped[..., None, None], tangent, np.nan)
    arc = np.where(wrapped, state.arc, 0.0)
    return WrappedPath(length, state.nodes_out(), node_positions, tangent, wrapped, arc, n_pts)


class _SegmentMemo:
    """One PathWrap's results (status, arc length, tangent points in ground) for segments
    between two path points, per frame once computed: one set of arrays per (first, second)
    point pair that occurs (a path has few), so memory grows with frames x pairs only."""

    def __init__(self, n_frames, n_pts):
        self.n_frames = n_frames
        self.n_pts = n_pts
        self.pairs = {}

    def pair_codes(self, a_ids, b_ids):
        """``a * P + b`` for segments between two path points, -1 for the others."""
        fixed = (a_ids < self.n_pts) & (b_ids < self.n_pts)
        return np.where(fixed, a_ids * self.n_pts + b_ids, -1)

    def slot(self, code):
        if code not in self.pairs:
            n = self.n_frames
            self.pairs[code] = {
                "known": np.zeros(n, dtype=bool),
                "status": np.zeros(n, dtype=np.int8),
                "arc": np.zeros(n),
                "r1": np.zeros((n, 3)),
                "r2": np.zeros((n, 3)),
            }
        return self.pairs[code]


def _wrap_segments(state, surface, spec, single, rot, origin, frames, a_ids, b_ids, memo):
    """``wrap_line`` of the segments a -> b (node ids) of ``frames``, all in one computation:
    status, arc length and the tangent points in ground. Reuses and fills ``memo``."""
    k = frames.size
    status = np.zeros(k, dtype=np.int8)
    arc = np.zeros(k)
    r1_g = np.empty((k, 3))
    r2_g = np.empty((k, 3))
    todo = np.arange(k)
    if memo is not None:
        codes = memo.pair_codes(a_ids, b_ids)
        hit = np.zeros(k, dtype=bool)
        for code in np.unique(codes[codes >= 0]):
            if code not in memo.pairs:
                continue
            slot = memo.pairs[code]
            sel = np.flatnonzero(codes == code)
            sel = sel[slot["known"][frames[sel]]]
            f = frames[sel]
            status[sel], arc[sel] = slot["status"][f], slot["arc"][f]
            r1_g[sel], r2_g[sel] = slot["r1"][f], slot["r2"][f]
            hit[sel] = True
        todo = np.flatnonzero(~hit)
    if todo.size:
        fr = frames[todo]
        rot_t, origin_t = rot[fr], origin[fr]
        res = wrap_line(
            surface,
            # WrapObject::wrapPathSegment reads getLocation()
            _to_wrap_frame(state.local[fr, a_ids[todo]], rot_t, origin_t),
            _to_wrap_frame(state.local[fr, b_ids[todo]], rot_t, origin_t),
            method=spec.method,
            single_wrap=single,
        )
        status[todo], arc[todo] = res.status, res.arc_length
        r1_g[todo] = _to_ground(res.r1, rot_t, origin_t)
        r2_g[todo] = _to_ground(res.r2, rot_t, origin_t)
        if memo is not None:
            for code in np.unique(codes[todo][codes[todo] >= 0]):
                slot = memo.slot(code)
                sel = todo[codes[todo] == code]
                f = frames[sel]
                slot["known"][f] = True
                slot["status"][f], slot["arc"][f] = status[sel], arc[sel]
                slot["r1"][f], slot["r2"][f] = r1_g[sel], r2_g[sel]
    return status, arc, r1_g, r2_g


def _apply_one_wrap(state, rows, w, i, spec, single, rot, origin, active, result, stopped, memo):
    """One PathWrap (index w, at place i of the wrap order) of one pass, for the frames ``rows``."""
    n_pts = state.n_pts
    id1, id2 = n_pts + 2 * w, n_pts + 2 * w + 1
    # first remove this wrap's tangent points from the path
    state.keys[rows, id1] = np.nan
    state.keys[rows, id2] = np.nan
    state.wrapped[rows, w] = False
    result[rows, i] = NO_WRAP
    surface = spec.surface
    if not surface.active:
        return
    first, last = spec.range
    wrap_start = 0 if first < 1 else first - 1
    wrap_end = n_pts - 1 if last < 1 else last - 1
    in_range = np.zeros(n_pts, dtype=bool)
    in_range[wrap_start : wrap_end + 1] = True
    act = active[rows] & in_range[None, :]
    none = ~act.any(axis=1)
    stopped[rows[none]] = True
    rows = rows[~none]
    if rows.size == 0:
        return
    act = act[~none]
    jfwd = np.argmax(act, axis=1)
    jrev = n_pts - 1 - np.argmax(act[:, ::-1], axis=1)
    order, _ = state.order(rows)
    start = np.argmax(order == jfwd[:, None], axis=1)
    end = np.argmax(order == jrev[:, None], axis=1)

    m = rows.size
    best_change = np.full(m, np.inf)
    have_best = np.zeros(m, dtype=bool)
    done = np.zeros(m, dtype=bool)
    best_r1 = np.full((m, 3), np.nan)
    best_r2 = np.full((m, 3), np.nan)
    best_arc = np.zeros(m)
    best_a = np.zeros(m, dtype=np.int64)
    best_b = np.zeros(m, dtype=np.int64)
    # Every segment the wrap may act on, for all frames, in one wrap computation (each frame's
    # arithmetic is its own); the segments are then gone through in path order as OpenSim does,
    # a frame's later segments being skipped after a mandatory wrap (their results unused).
    a_ids, b_ids = order[:, :-1], order[:, 1:]
    seg_no = np.arange(a_ids.shape[1])[None, :]
    candidate = (seg_no >= start[:, None]) & (seg_no < end[:, None])
    candidate &= ~state.is_wrap_segment(a_ids, b_ids)
    cand_seg, cand_m = np.nonzero(candidate.T)  # grouped by segment, frames ascending
    if cand_m.size == 0:
        return
    a_all, b_all = a_ids[cand_m, cand_seg], b_ids[cand_m, cand_seg]
    status_all, arc_all, r1_all, r2_all = _wrap_segments(
        state, surface, spec, single, rot, origin, rows[cand_m], a_all, b_all, memo
    )
    bounds = np.searchsorted(cand_seg, np.arange(a_ids.shape[1] + 1))
    for seg in range(a_ids.shape[1]):
        lo, hi = bounds[seg], bounds[seg + 1]
        if lo == hi:
            continue
        look = ~done[cand_m[lo:hi]]
        pos = lo + np.flatnonzero(look)
        if pos.size == 0:
            continue
        sel = cand_m[pos]
        fr = rows[sel]
        a_id, b_id = a_all[pos], b_all[pos]
        status, arc = status_all[pos], arc_all[pos]
        r1_g, r2_g = r1_all[pos], r2_all[pos]
        result[fr, i] = status
        mandatory = status == MANDATORY_WRAP
        is_wrapped = status == WRAPPED
        change = np.full(sel.size, np.inf)
        if is_wrapped.any():
            # GeometryPath::calcPathLengthChange, with getLocationInGround's cached positions
            q = np.flatnonzero(is_wrapped)
            ga = state.ground(fr[q], a_id[q])
            gb = state.ground(fr[q], b_id[q])
            straight = np.linalg.norm(ga - gb, axis=1)
            detour = (
                np.linalg.norm(ga - r1_g[q], axis=1) + arc[q] + np.linalg.norm(gb - r2_g[q], axis=1)
            )
            change[q] = detour - straight
        better = is_wrapped & (change < best_change[sel])
        take = mandatory | better
        tk = sel[take]
        best_r1[tk], best_r2[tk], best_arc[tk] = r1_g[take], r2_g[take], arc[take]
        best_a[tk], best_b[tk] = a_id[take], b_id[take]
        have_best[tk] = True
        best_change[sel[better]] = change[better]
        done[sel[mandatory]] = True  # the first mandatory wrap ends the search
    hb = np.flatnonzero(have_best)
    if hb.size == 0:
        return
    fr = rows[hb]
    # insert r1, r2 between the segment's two nodes; PathWrapPoint::setLocation
    ka = state.keys[fr, best_a[hb]]
    kb = state.keys[fr, best_b[hb]]
    state.keys[fr, id1] = ka + (kb - ka) / 3.0
    state.keys[fr, id2] = ka + 2.0 * (kb - ka) / 3.0
    state.local[fr, id1] = best_r1[hb]
    state.local[fr, id2] = best_r2[hb]
    state.arc[fr, w] = best_arc[hb]
    state.wrapped[fr, w] = True
