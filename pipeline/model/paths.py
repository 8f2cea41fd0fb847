"""Muscle-tendon paths on whole trials: lengths, lengthening speeds and moment arms, as OpenSim
4.6 computes them.

What each part reproduces:

* the path: a ``GeometryPath``'s active points in ``PathPointSet`` order
  (``GeometryPath::computePath``): a ``PathPoint`` always, a ``ConditionalPathPoint`` while
  its coordinate lies in ``[min − 1e-5, max + 1e-5]`` (``ConditionalPathPoint::isActive``), a
  ``MovingPathPoint`` at ``(x(q_x), y(q_y), z(q_z))`` in its frame, each coordinate clamped to
  its range first (``MovingPathPoint::getLocation``); then the wrap objects
  (``GeometryPath::applyWrapObjects``, :func:`histact.model.wrapping.compute_wrapped_path`).
* the length: the sum of the straight segments plus the wrap arcs
  (``GeometryPath::calcLengthAfterPathComputation``).
* the lengthening speed: ``GeometryPath::computeLengtheningSpeed``, the sum over consecutive
  path points of ``Point::calcSpeedBetween`` — the relative velocity of the two points
  projected on the unit vector between them (their cached ground positions); tangent points
  move rigidly with their wrap object's body, a MovingPathPoint adds its velocity in its frame
  (``MovingPathPoint::calcVelocityInGround``, the location functions' slopes at the unclamped
  coordinate values times the coordinate speeds).
* the moment arm: ``MomentArmSolver::solve``. A unit tension along the path
  (``GeometryPath::addInEquivalentForces``) puts, on every segment whose two points lie on
  different bodies, a force ``+d`` on the first point and ``−d`` on the second (``d`` the unit
  vector between their cached ground positions) at the points' current locations, and for a
  MovingPathPoint the generalised force ``(R_body · ∂p/∂q)·F`` on its x coordinate (OpenSim
  rotates the frame-relative slope with the *body's* rotation). These body forces become
  generalised forces ``f = Jᵀ F`` (``multiplyBySystemJacobianTranspose``), and the moment arm
  about coordinate ``k`` is ``r_k = cᵀ f`` with the coupling vector ``c`` of
  ``MomentArmSolver::computeCouplingVector``: the speeds that satisfy the coupler constraints
  when ``u_k = 1``. Without couplers ``c = e_k`` and ``r_k = f_k = −∂L/∂q_k``; with a
  ``CoordinateCouplerConstraint`` ``q_d = s·g(q_i)``, ``c`` is the constraint's tangent
  ``t`` (``t_i = 1``, ``t_d = s·g'(q_i)``, chains multiplied) divided by ``t_k``, so the
  moment arm about an independent coordinate is the total derivative ``−dL/dq_i`` along the
  constraint and about a dependent one that divided by ``t_d``. With loop constraints
  (``PointConstraint``, ``WeldConstraint``) ``c`` is ``System::projectU``'s least-squares
  projection of ``e_k`` onto the constraints' velocity manifold, ``(I − V⁺V)·e_k``, scaled to
  ``c_k = 1`` (:func:`_project_on_constraints`; equal to OpenSim's to 3e-10 m on the PushUp
  model at assembled poses, 1e-10 being projectU's tolerance).
* about a coordinate the muscle does not span the moment arm is 0, except where a later wrap
  pass moved a tangent point of an earlier one: the segment directions (cached positions) then
  no longer join the points the forces act at (current locations), the unit tension has a net
  moment, and OpenSim reports it (up to 0.3 mm for Rajagopal2016's gastrocnemius about the hip
  and pelvis coordinates); it is reproduced (:func:`_open_force_systems`).

Why this is ``−∂L/∂q`` despite the wraps: the tangent points are where the path length is
stationary on the surface, so to first order they may be held fixed on the wrap object's body
(the envelope theorem); the arc between them then moves rigidly and contributes nothing, and
the derivative of the total length is the sum over straight segments of the unit direction
dotted with the motion of its end points, tangent points carried by their body. That is
exactly the unit-tension computation above (and OpenSim's), checked against central
differences of the length in tests/test_model_paths.py.

Everything works on all frames at once: the Python loops run over muscles with wraps (one
:func:`~histact.model.wrapping.compute_wrapped_path` call each), over bodies and over the few
MovingPathPoints, never over frames.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from histact.errors import HistactError
from histact.model import functions as fn
from histact.model.kinematics import (
    body_transforms,
    complete_coordinates,
    coupler_chain_jacobian,
)
from histact.model.model import ConditionalPathPoint, Model, MovingPathPoint
from histact.model.rotations import axis_angle
from histact.model.wrapping import PathWrapSpec, compute_wrapped_path

__all__ = [
    "MusclePaths",
    "complete_speeds",
    "coordinate_rates",
    "crossed_coordinates",
    "muscle_paths",
    "path_lengths",
]

#: ``ConditionalPathPoint::isActive`` widens the range by this much on both sides.
CONDITIONAL_RANGE_TOLERANCE = 1e-5
#: ``SimTK::SignificantReal`` (eps^(7/8)): a shorter segment has no direction (NaN), as in
#: ``GeometryPath::addInEquivalentForces``.
_SIGNIFICANT_REAL = np.finfo(float).eps ** 0.875
#: ``SimTK::Eps``: ``Point::calcSpeedBetween`` returns the relative speed's norm below it.
_EPS = np.finfo(float).eps


@dataclass(frozen=True)
class MusclePaths:
    """Path quantities of muscles along a trial (OpenSim ``GeometryPath`` / ``Muscle``).

    ``muscles``: the muscle names, in the order of the other arrays; ``coordinates``: all the
    model's coordinates, in model order. ``length``: frames × muscles, the muscle-tendon path
    length (m, ``getLength``). ``speed``: frames × muscles, the lengthening speed dL/dt (m/s,
    ``getLengtheningSpeed``; > 0 lengthening), or None when no speeds were given.
    ``moment_arms``: frames × muscles × coordinates (m for rotational coordinates, m/m for
    translational ones; ``computeMomentArm``: positive when a tension would drive the
    coordinate positive), exactly 0 where ``crossed`` is False; None when not asked for.
    ``crossed``: muscles × coordinates, True where the moment arm can be non-zero (see
    :func:`crossed_coordinates`).
    """

    muscles: tuple[str, ...]
    coordinates: tuple[str, ...]
    length: np.ndarray
    speed: np.ndarray | None
    moment_arms: np.ndarray | None
    crossed: np.ndarray


# ---------------------------------------------------------------------------------------------
# Compilation (once per model)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Moving:
    point: int  # index into the muscle's path points
    coordinates: tuple[int, int, int]  # x, y, z coordinate indices (-1: none)
    functions: tuple[fn.Function, fn.Function, fn.Function]
    frame_rotation: np.ndarray
    frame_translation: np.ndarray


@dataclass(frozen=True, eq=False)
class _Wrap:
    spec: PathWrapSpec
    body: int
    rotation: np.ndarray  # wrap frame in its body
    translation: np.ndarray


@dataclass(frozen=True, eq=False)
class _Muscle:
    name: str
    point_body: np.ndarray  # (P,)
    point_location: np.ndarray  # (P, 3) in the body; NaN rows for moving points
    conditional: tuple[tuple[int, int, float, float], ...]  # (point, coordinate, low, high)
    moving: tuple[_Moving, ...]
    wraps: tuple[_Wrap, ...]

    @property
    def n_points(self) -> int:
        return len(self.point_body)

    @property
    def n_nodes(self) -> int:
        return self.n_points + 2 * len(self.wraps)

    @property
    def node_body(self) -> np.ndarray:
        """Body of every node: the path points, then each wrap's two tangent points."""
        tangent = [w.body for w in self.wraps for _ in range(2)]
        return np.concatenate([self.point_body, np.asarray(tangent, dtype=int)])


@dataclass(frozen=True, eq=False)
class _Compiled:
    muscles: tuple[_Muscle, ...]
    index: dict[str, int]
    crossed: np.ndarray  # muscles × coordinates
    moved_by: tuple[np.ndarray, ...]  # per body: the coordinates of the joints above it


def _subtree_masks(model: Model) -> np.ndarray:
    """bodies × bodies: ``[b, d]`` True when body d is b or one of its descendants."""
    n = len(model.bodies)
    inside = np.eye(n, dtype=bool)
    for body in range(n - 1, 0, -1):  # children after parents: fold each into its parent
        parent = int(model.parents[body])
        if parent >= 0:
            inside[parent] |= inside[body]
    return inside


def _loop_coordinates(model: Model, loop) -> list[str]:
    """The coordinates of the joints between a loop constraint's two bodies and their common
    ancestor (the coordinates the constraint couples)."""

    def chain(body: int) -> list[int]:
        bodies = [body]
        while bodies[-1] > 0:
            bodies.append(int(model.parents[bodies[-1]]))
        return bodies

    one, two = chain(loop.body1), chain(loop.body2)
    shared = set(one) & set(two)
    names: list[str] = []
    for body in one + two:
        if body not in shared:
            names += model.joints[body - 1].coordinates
    return names


def _coupler_components(model: Model) -> list[set[int]]:
    """Coordinates linked by coupler or loop constraints, as sets of indices (two or more
    each)."""
    group = list(range(len(model.coordinates)))

    def root(i: int) -> int:
        while group[i] != i:
            i = group[i]
        return i

    def join(a: int, b: int) -> None:
        a, b = root(a), root(b)
        if a != b:
            group[a] = b

    for coupler in model.couplers:
        join(model.coordinate_index(coupler.dependent), model.coordinate_index(coupler.independent))
    for loop in model.constraints:  # every coordinate of the loop's two branches
        members = [model.coordinate_index(c) for c in _loop_coordinates(model, loop)]
        for a, b in itertools.pairwise(members):
            join(a, b)
    components: dict[int, set[int]] = {}
    for i in range(len(group)):
        components.setdefault(root(i), set()).add(i)
    return [c for c in components.values() if len(c) > 1]


@lru_cache(maxsize=32)
def _compile(model: Model) -> _Compiled:
    wrap_objects = {w.name: w for body in model.bodies for w in body.wrap_objects}
    coordinate_of = {name: i for i, name in enumerate(model.coordinate_names)}
    subtree = _subtree_masks(model)
    joint_child = {joint.name: joint.child_body for joint in model.joints}
    coordinate_child = np.array([joint_child[c.joint] for c in model.coordinates], dtype=int)
    components = _coupler_components(model)

    muscles = []
    crossed = np.zeros((len(model.muscles), len(model.coordinates)), dtype=bool)
    for m, muscle in enumerate(model.muscles):
        bodies, locations, conditional, moving = [], [], [], []
        for k, point in enumerate(muscle.path.points):
            bodies.append(point.body)
            if isinstance(point, MovingPathPoint):
                locations.append(np.full(3, np.nan))
                names = (point.x_coordinate, point.y_coordinate, point.z_coordinate)
                moving.append(
                    _Moving(
                        point=k,
                        coordinates=tuple(coordinate_of.get(n, -1) for n in names),
                        functions=(point.x_location, point.y_location, point.z_location),
                        frame_rotation=np.asarray(point.frame_rotation),
                        frame_translation=np.asarray(point.frame_translation),
                    )
                )
            else:
                locations.append(point.frame_rotation @ point.location + point.frame_translation)
                if isinstance(point, ConditionalPathPoint):
                    low, high = point.range
                    conditional.append((k, coordinate_of[point.coordinate], low, high))
        wraps = []
        for path_wrap in muscle.path.wraps:
            surface = wrap_objects[path_wrap.wrap_object]
            wraps.append(
                _Wrap(
                    spec=PathWrapSpec(surface, path_wrap.method, tuple(path_wrap.range)),
                    body=surface.body,
                    rotation=np.asarray(surface.rotation),
                    translation=np.asarray(surface.translation),
                )
            )
        compiled = _Muscle(
            name=muscle.name,
            point_body=np.asarray(bodies, dtype=int),
            point_location=np.asarray(locations, dtype=float).reshape(-1, 3),
            conditional=tuple(conditional),
            moving=tuple(moving),
            wraps=tuple(wraps),
        )
        muscles.append(compiled)
        # A joint's coordinate can move the path only if the path has bodies on both sides of
        # the joint (otherwise the unit tension's forces cancel on the side that moves).
        on_path = np.zeros(len(model.bodies), dtype=bool)
        on_path[compiled.node_body] = True
        inside = subtree[coordinate_child][:, on_path]  # coordinates × path bodies
        crossed[m] = inside.any(axis=1) & ~inside.all(axis=1)
        for point in moving:
            crossed[m, [c for c in point.coordinates if c >= 0]] = True
        for component in components:  # coupled coordinates share their moment arms
            members = sorted(component)
            if crossed[m, members].any():
                crossed[m, members] = True
    crossed.flags.writeable = False
    # body b moves with the coordinates of every joint whose child subtree holds b
    moved_by = tuple(np.flatnonzero(subtree[coordinate_child, b]) for b in range(len(model.bodies)))
    return _Compiled(
        tuple(muscles), {mu.name: i for i, mu in enumerate(muscles)}, crossed, moved_by
    )


def crossed_coordinates(model: Model) -> np.ndarray:
    """muscles × coordinates (model order): True where the muscle's moment arm can be non-zero.

    A coordinate is crossed when its joint has path bodies (path points' or wrap objects'
    bodies) on both sides, when it moves a MovingPathPoint of the path, or when it is coupled
    (CoordinateCouplerConstraint) or in the same loop (PointConstraint, WeldConstraint) as a
    crossed coordinate. Elsewhere OpenSim's moment arm is 0, except in the frames where a later
    wrap pass moves a tangent point of an earlier one (see the module docstring), where
    :func:`muscle_paths` keeps the small moment arms OpenSim reports.
    """
    return _compile(model).crossed


def _selection(compiled: _Compiled, muscles) -> list[int]:
    if muscles is None:
        return list(range(len(compiled.muscles)))
    if isinstance(muscles, str):
        muscles = [muscles]
    chosen = []
    for name in muscles:
        if name not in compiled.index:
            raise HistactError(None, f"the model has no muscle named {name!r}")
        chosen.append(compiled.index[name])
    return chosen


# ---------------------------------------------------------------------------------------------
# The path along the trial
# ---------------------------------------------------------------------------------------------


@dataclass
class _Paths:
    """The current paths of the selected muscles, frames first.

    Nodes are numbered over all selected muscles: muscle j owns ids ``offset[j] ..
    offset[j] + n_nodes − 1`` (its path points, then its wraps' tangent points r1, r2).
    ``order`` (frames × muscles × K) lists each frame's path as node ids, −1 after the end.
    ``cached`` holds the ground positions the lengths and directions are made of
    (``getLocationInGround``), ``current`` the current ones (where forces act and velocities
    are taken); both NaN for nodes not in the path.
    """

    length: np.ndarray
    order: np.ndarray
    cached: np.ndarray
    current: np.ndarray
    node_body: np.ndarray
    node_muscle: np.ndarray
    moving: list[tuple[int, int, _Moving]]  # (node id, selected muscle, point)


def _moving_location(point: _Moving, Q: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """``MovingPathPoint::getLocation``: frames × 3 in the point's frame (coordinates clamped)."""
    columns = []
    for coordinate, function in zip(point.coordinates, point.functions, strict=True):
        if coordinate < 0:
            columns.append(np.broadcast_to(function(np.zeros(1)), (Q.shape[0],)))
        else:
            low, high = ranges[coordinate]
            columns.append(function(np.clip(Q[:, coordinate], low, high)))
    return np.stack(columns, axis=1).astype(float)


def _moving_slope(point: _Moving, Q: np.ndarray) -> np.ndarray:
    """``MovingPathPoint::getdPointdQ``: each location function's slope at its (unclamped)
    coordinate, frames × 3 in the point's frame."""
    columns = []
    for coordinate, function in zip(point.coordinates, point.functions, strict=True):
        if coordinate < 0:
            columns.append(np.zeros(Q.shape[0]))
        else:
            columns.append(np.asarray(function.derivative(Q[:, coordinate]), dtype=float))
    return np.stack(columns, axis=1)


def _trace_paths(model: Model, compiled: _Compiled, chosen: list[int], Q, R, p) -> _Paths:
    frames = Q.shape[0]
    muscles = [compiled.muscles[m] for m in chosen]
    sizes = np.array([mu.n_nodes for mu in muscles], dtype=int)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    n_nodes = int(sizes.sum())
    cached = np.full((frames, n_nodes, 3), np.nan)
    current = np.full((frames, n_nodes, 3), np.nan)
    node_body = np.concatenate([mu.node_body for mu in muscles]) if muscles else np.zeros(0, int)
    node_muscle = np.repeat(np.arange(len(muscles)), sizes)
    longest = int(sizes.max()) if muscles else 0
    order = np.full((frames, len(muscles), longest), -1, dtype=int)
    length = np.zeros((frames, len(muscles)))
    moving_nodes = []
    ranges = model.ranges

    for j, muscle in enumerate(muscles):
        start, n_points = offsets[j], muscle.n_points
        body = muscle.point_body
        # Path points in ground: fixed ones from their body locations, moving ones per frame.
        points = p[:, body] + np.einsum(
            "fpij,pj->fpi", R[:, body], np.nan_to_num(muscle.point_location)
        )
        for point in muscle.moving:
            in_frame = _moving_location(point, Q, ranges)
            in_body = in_frame @ point.frame_rotation.T + point.frame_translation
            b = body[point.point]
            points[:, point.point] = p[:, b] + np.einsum("fij,fj->fi", R[:, b], in_body)
            moving_nodes.append((start + point.point, j, point))
        active = np.ones((frames, n_points), dtype=bool)
        for k, coordinate, low, high in muscle.conditional:
            value = Q[:, coordinate]
            active[:, k] = (value >= low - CONDITIONAL_RANGE_TOLERANCE) & (
                value <= high + CONDITIONAL_RANGE_TOLERANCE
            )
        cached[:, start : start + n_points] = np.where(active[..., None], points, np.nan)
        current[:, start : start + n_points] = cached[:, start : start + n_points]
        if muscle.wraps:
            rotations = [R[:, w.body] @ w.rotation for w in muscle.wraps]
            origins = [
                p[:, w.body] + np.einsum("fij,j->fi", R[:, w.body], w.translation)
                for w in muscle.wraps
            ]
            wrapped = compute_wrapped_path(
                points, [w.spec for w in muscle.wraps], rotations, origins, active
            )
            stop = start + muscle.n_nodes
            cached[:, start + n_points : stop] = wrapped.node_positions[:, n_points:]
            current[:, start + n_points : stop] = wrapped.tangent_points.reshape(frames, -1, 3)
            local = wrapped.nodes
            length[:, j] = wrapped.length
        else:
            # the active points, in PathPointSet order
            keys = np.where(active, np.arange(n_points)[None, :], n_points)
            local = np.sort(keys, axis=1)
            local = np.where(local < n_points, local, -1)
            ends = _take_nodes(points, np.maximum(local, 0))
            segment = np.linalg.norm(np.diff(ends, axis=1), axis=2)
            length[:, j] = np.where(local[:, 1:] >= 0, segment, 0.0).sum(axis=1)
        order[:, j, : local.shape[1]] = np.where(local >= 0, local + start, -1)
    return _Paths(length, order, cached, current, node_body, node_muscle, moving_nodes)


def _gather(nodes_xyz: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Per-node values (frames × nodes × 3) at the path positions (frames × muscles × K × 3)."""
    frames, muscles, longest = order.shape
    flat = np.maximum(order, 0).reshape(frames, -1)
    return _take_nodes(nodes_xyz, flat).reshape(frames, muscles, longest, 3)


def _by_rank(groups: np.ndarray) -> list[np.ndarray]:
    """The positions of ``groups`` (a group number each) by rank within their group: the first
    of each group, then the second, ...; adding them rank by rank adds each group's values in
    the order ``np.add.at`` adds them, without its per-element loop."""
    order = np.argsort(groups, kind="stable")
    starts = np.flatnonzero(np.r_[True, groups[order][1:] != groups[order][:-1]])
    rank = np.empty(groups.size, dtype=int)
    rank[order] = np.arange(groups.size) - np.repeat(starts, np.diff(np.r_[starts, groups.size]))
    return [np.flatnonzero(rank == r) for r in range(int(rank.max(initial=-1)) + 1)]


def _take_nodes(nodes_xyz: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``nodes_xyz[f, index[f, j]]`` (frames × j × 3) for ``index`` ≥ 0: what
    ``np.take_along_axis(nodes_xyz, index[..., None], axis=1)`` gives, as one ``np.take`` of
    rows (some five times faster)."""
    frames, n_nodes = nodes_xyz.shape[:2]
    rows = index + (np.arange(frames) * n_nodes)[:, None]
    return np.take(nodes_xyz.reshape(frames * n_nodes, 3), rows, axis=0)


# ---------------------------------------------------------------------------------------------
# Public functions
# ---------------------------------------------------------------------------------------------


def path_lengths(model: Model, Q, muscles: Sequence[str] | None = None) -> np.ndarray:
    """Muscle-tendon lengths (frames × muscles, m) as OpenSim's ``GeometryPath::getLength``.

    ``Q``: frames × coordinates (model order, rad / m; or only the independent ones, see
    :func:`~histact.model.kinematics.complete_coordinates`). ``muscles``: names, default all
    in model order. No Jacobians are formed: the fast path for lengths only.
    """
    Q = complete_coordinates(model, Q)
    compiled = _compile(model)
    chosen = _selection(compiled, muscles)
    R, p = body_transforms(model, Q)
    return _trace_paths(model, compiled, chosen, Q, R, p).length


def complete_speeds(model: Model, Q, Qdot) -> np.ndarray:
    """Full frames × coordinates speeds: dependent coordinates' speeds from the couplers
    (``q̇_d = s·g'(q_i)·q̇_i``) where ``Qdot`` leaves them NaN or holds only the independent
    coordinates (as :func:`~histact.model.kinematics.complete_coordinates` does for values)."""
    Q = complete_coordinates(model, Q)
    speeds = np.atleast_2d(np.asarray(Qdot, dtype=float))
    n_all, independent = len(model.coordinates), ~model.dependent
    if speeds.shape[0] != Q.shape[0]:
        raise ValueError(f"Qdot has {speeds.shape[0]} frames, Q has {Q.shape[0]}")
    if speeds.shape[1] == n_all:
        given = speeds
    elif speeds.shape[1] == int(independent.sum()):
        given = np.full((Q.shape[0], n_all), np.nan)
        given[:, independent] = speeds
    else:
        raise ValueError(
            f"Qdot has {speeds.shape[1]} columns; the model has {n_all} coordinates "
            f"({int(independent.sum())} independent)"
        )
    if not model.couplers:
        return given.copy()
    chain = coupler_chain_jacobian(model, Q)
    followed = np.einsum("fcj,fj->fc", chain, given[:, independent])
    return np.where(np.isnan(given), followed, given)


def muscle_paths(
    model: Model,
    Q,
    Qdot=None,
    *,
    moment_arms: bool = True,
    muscles: Sequence[str] | None = None,
) -> MusclePaths:
    """Lengths, lengthening speeds and moment arms of the muscles for every frame of a trial.

    ``Q`` (and ``Qdot``): frames × coordinates in model order, rad / m (rad/s, m/s); dependent
    coordinates may be NaN or left out (only the independent columns given) and then follow
    their couplers. ``muscles``: names (default: all, in model order). See the module
    docstring for what OpenSim computes and :class:`MusclePaths` for the result.
    """
    Q = complete_coordinates(model, Q)
    compiled = _compile(model)
    chosen = _selection(compiled, muscles)
    need_jacobians = moment_arms or Qdot is not None
    if need_jacobians:
        R, p, Jw, Jv = body_transforms(model, Q, jacobians=True)
    else:
        R, p = body_transforms(model, Q)
    paths = _trace_paths(model, compiled, chosen, Q, R, p)
    crossed = compiled.crossed[chosen]

    speed = None
    if Qdot is not None:
        rates = coordinate_rates(model, Q, complete_speeds(model, Q, Qdot))
        speed = _lengthening_speed(model, Q, rates, R, p, Jw, Jv, paths)
    arms = None
    if moment_arms:
        arms = _moment_arms(model, Q, R, p, Jw, Jv, paths, compiled.moved_by)
        # Where the unit tension is a closed force system, OpenSim's moment arm about an
        # uncrossed coordinate is 0 (here: rounding), so it is set to exactly 0; where a later
        # wrap pass moved a tangent point (see _open_force_systems) it is not, and is kept.
        closed = ~_open_force_systems(paths, len(chosen))
        arms[(closed[:, :, None] & ~crossed[None])] = 0.0
    return MusclePaths(
        muscles=tuple(compiled.muscles[m].name for m in chosen),
        coordinates=model.coordinate_names,
        length=paths.length,
        speed=speed,
        moment_arms=arms,
        crossed=crossed,
    )


# ---------------------------------------------------------------------------------------------
# Speeds and moment arms
# ---------------------------------------------------------------------------------------------


def _lengthening_speed(model, Q, U, R, p, Jw, Jv, paths: _Paths) -> np.ndarray:
    """``GeometryPath::computeLengtheningSpeed``: Σ ``Point::calcSpeedBetween`` over the
    consecutive points of the current path."""
    body_velocity = np.einsum("fbic,fc->fbi", Jv, U)  # body origins
    body_omega = np.einsum("fbic,fc->fbi", Jw, U)
    nb = paths.node_body
    lever = np.nan_to_num(paths.current) - p[:, nb]
    velocity = body_velocity[:, nb] + np.cross(body_omega[:, nb], lever)
    for node, _, point in paths.moving:
        # the point's own motion in its frame, rotated to ground with the frame's rotation
        slope = _moving_slope(point, Q)
        rate = np.stack(
            [U[:, c] if c >= 0 else np.zeros(len(U)) for c in point.coordinates], axis=1
        )
        frame_rotation = R[:, nb[node]] @ point.frame_rotation
        velocity[:, node] += np.einsum("fij,fj->fi", frame_rotation, slope * rate)
    position = _gather(paths.cached, paths.order)
    moving = _gather(velocity, paths.order)
    valid = paths.order[..., 1:] >= 0
    offset = position[..., 1:, :] - position[..., :-1, :]
    relative = moving[..., 1:, :] - moving[..., :-1, :]
    distance = np.linalg.norm(offset, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        projected = np.einsum("...i,...i->...", relative, offset) / distance
    speed = np.where(distance < _EPS, np.linalg.norm(relative, axis=-1), projected)
    return np.where(valid, speed, 0.0).sum(axis=-1)


def _moment_arms(model, Q, R, p, Jw, Jv, paths: _Paths, moved_by) -> np.ndarray:
    """``MomentArmSolver::solve`` for every coordinate: frames × muscles × coordinates."""
    frames, n_muscles, longest = paths.order.shape
    n_coordinates = len(model.coordinates)
    nb = paths.node_body
    # Unit tension: on each segment between different bodies, +d at its start, −d at its end.
    position = _gather(paths.cached, paths.order)
    body = np.where(paths.order >= 0, nb[np.maximum(paths.order, 0)], -1)
    offset = position[..., 1:, :] - position[..., :-1, :]
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        direction = np.where(distance < _SIGNIFICANT_REAL, np.nan, offset / distance)
    pulls = (paths.order[..., 1:] >= 0) & (body[..., 1:] != body[..., :-1])
    direction = np.where(pulls[..., None], direction, 0.0)
    force = np.zeros((frames, n_muscles, longest, 3))
    force[..., :-1, :] += direction
    force[..., 1:, :] -= direction
    # The force on every node (a node appears at most once in a frame's path).
    node_force = np.zeros((frames, len(nb) + 1, 3))  # last row collects the padding
    rows = np.broadcast_to(np.arange(frames)[:, None, None], paths.order.shape)
    target = np.where(paths.order >= 0, paths.order, len(nb))
    node_force[rows, target] = force
    node_force = node_force[:, :-1]
    lever = np.nan_to_num(paths.current) - p[:, nb]
    node_moment = np.cross(lever, node_force)  # about the body origin

    # Generalised forces f = Jᵀ F, body by body: every (muscle, body) pair's resultant.
    generalized = np.zeros((frames, n_muscles, n_coordinates))
    for b in np.unique(nb):
        columns = moved_by[b]  # only these columns of body b's Jacobian can be non-zero
        if columns.size == 0:
            continue  # ground, or a body welded to it
        on_body = nb == b
        owners, which = np.unique(paths.node_muscle[on_body], return_inverse=True)
        resultant = np.zeros((frames, owners.size, 3))
        moment = np.zeros((frames, owners.size, 3))
        forces, moments = node_force[:, on_body], node_moment[:, on_body]
        for nodes in _by_rank(which):  # as np.add.at: each muscle's nodes added in order
            resultant[:, which[nodes]] += forces[:, nodes]
            moment[:, which[nodes]] += moments[:, nodes]
        work = resultant @ Jv[:, b][..., columns] + moment @ Jw[:, b][..., columns]
        generalized[:, owners[:, None], columns[None, :]] += work
    # MovingPathPoint: the work of the point's motion relative to its body, put on its x
    # coordinate (GeometryPath::addInEquivalentForces; the slope is rotated by the body).
    for node, j, point in paths.moving:
        x_coordinate = point.coordinates[0]
        if x_coordinate < 0:
            continue
        slope_in_ground = np.einsum("fij,fj->fi", R[:, nb[node]], _moving_slope(point, Q))
        generalized[:, j, x_coordinate] += np.einsum(
            "fi,fi->f", slope_in_ground, node_force[:, node]
        )
    if model.constraints:
        return _project_on_constraints(model, Q, R, p, Jw, Jv, generalized)
    if model.couplers:
        generalized = _couple(model, Q, generalized)
    for columns, rates in _angular_velocity_joints(model, Q):
        # f_u = Aᵀ⁻¹ f_q for the three Euler-angle coordinates, with ω_F = A · q̇
        generalized[:, :, columns] = np.linalg.solve(
            rates.transpose(0, 2, 1)[:, None], generalized[:, :, columns, None]
        )[..., 0]
    return generalized


#: Joints whose rotational coordinate speeds are not dq/dt but the angular velocity ω_FM of
#: the child frame in the parent frame, expressed in the parent frame (Simbody's Ball and
#: Free mobilizers with Euler angles, as OpenSim builds them).
ANGULAR_VELOCITY_JOINTS = ("BallJoint", "FreeJoint")


def _angular_velocity_joints(model: Model, Q):
    """For each Ball/Free joint: its three rotational coordinate indices and ``A`` (frames × 3 ×
    3) with ``ω_F = A · q̇``: the columns are the body-fixed X-Y-Z rotation axes, each rotated
    by the rotations before it (``a1``, ``R1·a2``, ``R1·R2·a3``)."""
    for joint in model.joints:
        if joint.kind not in ANGULAR_VELOCITY_JOINTS:
            continue
        columns = [model.coordinate_index(name) for name in joint.coordinates[:3]]
        rotation = np.broadcast_to(np.eye(3), (Q.shape[0], 3, 3))
        axes = []
        for axis, column in zip(joint.axes[:3], columns, strict=True):
            axes.append(rotation @ axis.axis)
            angle = axis.function(Q[:, column])
            rotation = rotation @ axis_angle(axis.axis, angle)
        yield columns, np.stack(axes, axis=2)


def coordinate_rates(model: Model, Q, U) -> np.ndarray:
    """dq/dt from OpenSim's coordinate speeds ``U`` (both frames × coordinates): the same
    except for Ball/Free joints' rotations, whose speeds are ω_FM in the parent frame."""
    rates = np.array(U, dtype=float)
    for columns, matrix in _angular_velocity_joints(model, Q):
        rates[:, columns] = np.linalg.solve(matrix, rates[:, columns, None])[..., 0]
    return rates


def _open_force_systems(paths: _Paths, n_muscles: int) -> np.ndarray:
    """frames × muscles: True where some path node's current location (where the unit tension
    acts) differs from its cached ground position (which gives the directions): a tangent point
    that a later wrap pass moved. The forces of a segment then do not act along the line
    between their points, the unit tension has a net moment, and OpenSim's moment arm about a
    coordinate the muscle does not span (a hip or pelvis coordinate for a gastrocnemius over
    two wrap cylinders, in Rajagopal2016) is not zero."""
    moved = np.any(np.nan_to_num(paths.current - paths.cached) != 0.0, axis=2)
    open_ = np.zeros((moved.shape[0], n_muscles), dtype=bool)
    for j in range(n_muscles):
        open_[:, j] = moved[:, paths.node_muscle == j].any(axis=1)
    return open_


def _constraint_jacobian(model: Model, Q, R, p, Jw, Jv) -> np.ndarray:
    """frames × rows × coordinates: the velocity constraint Jacobian of the model's enforced
    constraints (Simbody's ``V`` in ``V·u = 0``): one row per CoordinateCouplerConstraint
    (``u_d − s·g'(q_i)·u_i``), three per PointConstraint (``Constraint::Ball``: the velocity
    of its point on body 2 relative to body 1), six per WeldConstraint (``Constraint::Weld``:
    the angular velocities' difference, then the same as a Ball for the frame origins)."""
    rows = []
    n = len(model.coordinates)
    for coupler in model.couplers:
        i = model.coordinate_index(coupler.independent)
        d = model.coordinate_index(coupler.dependent)
        row = np.zeros((Q.shape[0], 1, n))
        row[:, 0, d] = 1.0
        row[:, 0, i] = -coupler.scale_factor * np.asarray(
            coupler.function.derivative(Q[:, i]), dtype=float
        )
        rows.append(row)
    for loop in model.constraints:
        # Simbody's Ball and Weld: the velocity of the point on body 2 relative to the
        # material point of body 1 that coincides with it (so that, away from an assembled
        # pose, the rotation of body 1 enters: v₂ − v₁ − ω₁ × (p₂ − p₁)).
        point2 = p[:, loop.body2] + np.einsum("fij,j->fi", R[:, loop.body2], loop.point2)
        velocity = []
        for body in (loop.body1, loop.body2):
            lever = point2 - p[:, body]  # v = v_origin + ω × r  ⇒  J = Jv − [r]× Jw
            velocity.append(Jv[:, body] - np.cross(lever[:, :, None], Jw[:, body], axis=1))
        if loop.kind == "WeldConstraint":
            rows.append(Jw[:, loop.body2] - Jw[:, loop.body1])
        rows.append(velocity[1] - velocity[0])
    return np.concatenate(rows, axis=1)


def _project_on_constraints(model: Model, Q, R, p, Jw, Jv, generalized) -> np.ndarray:
    """``MomentArmSolver::computeCouplingVector`` with loop constraints: the speeds ``e_k``
    projected onto the constraint manifold (``System::projectU``: the least-squares change
    that makes ``V·u = 0``, ``u = (I − V⁺V)·e_k``), scaled so that ``u_k = 1``; the moment
    arm about ``k`` is that coupling vector times the generalised forces."""
    if any(joint.kind in ANGULAR_VELOCITY_JOINTS for joint in model.joints):
        raise HistactError(
            model.source,
            "moment arms of a model with loop constraints and Ball or Free joints are not "
            "supported",
        )
    V = _constraint_jacobian(model, Q, R, p, Jw, Jv)
    n = len(model.coordinates)
    scale = np.maximum(np.abs(V).max(axis=2, keepdims=True), 1e-300)
    V = V / scale  # row scaling changes neither the null space nor the projection
    projector = np.eye(n) - np.linalg.pinv(V, rcond=1e-10) @ V
    with np.errstate(invalid="ignore", divide="ignore"):
        coupling = projector / np.diagonal(projector, axis1=1, axis2=2)[:, None, :]
    return np.einsum("fmc,fck->fmk", generalized, coupling)


def _couple(model: Model, Q, generalized: np.ndarray) -> np.ndarray:
    """``r_k = cᵀ f`` with ``MomentArmSolver::computeCouplingVector``'s ``c``: the constraint
    tangent through coordinate k, scaled so that ``c_k = 1``."""
    chain = coupler_chain_jacobian(model, Q)  # frames × coordinates × independent
    along = np.einsum("fmc,fcj->fmj", generalized, chain)  # total derivative per independent
    independent = np.flatnonzero(~model.dependent)
    root = {int(i): j for j, i in enumerate(independent)}
    pending = list(model.couplers)
    while pending:  # the independent coordinate at the root of each dependent one
        for coupler in list(pending):
            source = model.coordinate_index(coupler.independent)
            if source in root:
                root[model.coordinate_index(coupler.dependent)] = root[source]
                pending.remove(coupler)
    arms = np.empty_like(generalized)
    with np.errstate(invalid="ignore", divide="ignore"):
        for k in range(len(model.coordinates)):
            j = root[k]
            arms[:, :, k] = along[:, :, j] / chain[:, k, j][:, None]
    return arms


# ---------------------------------------------------------------------------------------------
# Coordinate speeds of a recorded motion
# ---------------------------------------------------------------------------------------------

#: Spline degrees :func:`spline_speeds` accepts.
SPLINE_DEGREES = (1, 3, 5)


def spline_speeds(time, values, degree: int = 5) -> np.ndarray:
    """Time derivatives of sampled coordinates (frames × columns) from an interpolating spline.

    ``degree`` 5 (default) is the natural quintic interpolating spline (third and fourth
    derivatives zero at both ends; :func:`scipy.interpolate.make_interp_spline`), which is what
    OpenSim's ``GCVSplineSet(5, coordinates)`` with its default zero error variance
    computes — the spline OpenSim's AnalyzeTool differentiates for a MuscleAnalysis of a
    coordinates file (the two agree to about 1e-12 of the largest speed on walk_ik.mot).
    ``degree`` 3 is the natural cubic spline, 1 piecewise-linear interpolation. The spline
    interpolates: no smoothing (filter the coordinates first if they are noisy). ``time`` must
    increase strictly and hold at least ``degree + 1`` samples.
    """
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    if degree not in SPLINE_DEGREES:
        raise ValueError(f"spline degree must be one of {SPLINE_DEGREES}, not {degree!r}")
    if time.ndim != 1 or values.shape[0] != time.size:
        raise ValueError(f"{time.size} times for values of shape {values.shape}")
    if time.size < degree + 1:
        raise ValueError(f"a degree-{degree} spline needs at least {degree + 1} frames")
    if np.any(np.diff(time) <= 0):
        raise ValueError("time must increase strictly")
    from scipy.interpolate import make_interp_spline

    zero = np.zeros(values.shape[1:])
    ends = {1: None, 3: [(2, zero)], 5: [(3, zero), (4, zero)]}[degree]
    boundary = None if ends is None else (ends, ends)
    spline = make_interp_spline(time, values, k=degree, bc_type=boundary, axis=0)
    return spline.derivative(1)(time)
