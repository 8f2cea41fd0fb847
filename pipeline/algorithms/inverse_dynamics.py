"""Inverse dynamics: generalized forces from coordinates, speeds, accelerations and external
loads, on whole trials at once (OpenSim's ``InverseDynamicsSolver`` and
``InverseDynamicsTool``).

* :func:`inverse_dynamics`: recursive Newton–Euler over the body tree, all frames at once
  (the Python loops run over joints and bodies, never frames). It returns what OpenSim 4.6's
  ``InverseDynamicsSolver::solve(state, udot)`` returns, i.e. Simbody's
  ``calcResidualForceIgnoringConstraints``: for every coordinate the generalized force that,
  with gravity and the applied external loads, produces the given accelerations. As in
  OpenSim, constraints are ignored: a coupler's dependent coordinate gets its own
  generalized force; :func:`project_to_independent` folds it onto the independent
  coordinate (virtual work: ``τ_ind = Cᵀ τ`` with ``C = ∂q/∂q_ind``).
* :func:`external_body_wrenches`: the body wrenches an OpenSim ``ExternalLoads`` set applies
  (``ExternalForce::computeForce``), the data interpolated at the coordinate times as
  OpenSim's ``ExternalForce`` does (natural cubic interpolating ``GCVSpline`` for 4+ rows).
* :func:`assign_plates_to_feet`: ``--loads auto``: ExternalLoads built from a ground-reaction
  file itself, each plate applied, frame by frame while loaded, to the foot nearest its
  centre of pressure.
* :func:`generalized_forces_for_trial`: the InverseDynamicsTool: coordinate table → smoothed
  motion (:func:`histact.algorithms.motion.smooth_coordinates`) → external loads → generalized
  forces,
  labelled ``<coordinate>_moment`` / ``<coordinate>_force`` as OpenSim labels them, with the
  floating-base (pelvis) residuals reported.

Conventions. A body wrench is 6 numbers ``(Mx, My, Mz, Fx, Fy, Fz)`` in ground: the force
and the moment about the **body origin** (Simbody's ``SpatialVec`` of applied body forces).
Joint maths follows :mod:`histact.model.kinematics` (Simbody ``MobilizedBody::FunctionBased``,
as OpenSim's CustomJoint): ``R_FM = R(θ1, a1)·R(θ2, a2)·R(θ3, a3)``, ``p_FM = Σ s_j·a_j`` in the
parent frame F, each θ or s a function of one coordinate.

Motion subspace. The velocity of the child body of a joint, given its parent's, is
``ω_c = ω_p + R_GF·ω_FM`` and ``v_c = v_p + ω_p × d + R_GF·(ṗ_FM + ω_FM × y)`` (``d`` the
parent-origin-to-child-origin vector, ``y = R_FM·r_M`` the child origin from the M frame
origin, in F), with ``ω_FM = Σ_i u_i·θ̇_i`` where ``u_i = R(θ1, a1)…R(θ(i−1), a(i−1))·a_i`` is
the i-th rotation axis in F. Since ``θ̇_i = f_i′(q_k)·q̇_k``, the column of coordinate k is
``S_ω,k = R_GF·Σ u_i·f_i′`` and ``S_v,k = R_GF·(Σ (u_i·f_i′) × y + Σ a_j·s_j′)`` (sums over the
joint's axes driven by q_k; one coordinate may drive several, like gait2354's knee).
Accelerations add the velocity-product terms ``ω_FM × u_i·θ̇_i`` (α) and the centripetal and
Coriolis terms (a); see :func:`_forward_pass`.

Joints. CustomJoint, PinJoint, SliderJoint, UniversalJoint, GimbalJoint, PlanarJoint and
WeldJoint have ``u = q̇`` in Simbody, so these forces are OpenSim's. BallJoint and FreeJoint
(OpenSim 4.6: Simbody ``MobilizedBody::Ball``/``Free``, quaternions inside, the coordinates
body-fixed X-Y-Z angles, ``R_FM = Rx(q0)·Ry(q1)·Rz(q2)``) have as rotational speeds the angular
velocity ω_FM of M in F **expressed in F** (``u = A(q)·q̇``, ``A = [x, Rx·y, Rx·Ry·z]``), and
the FreeJoint's translational speeds are ``v_FM`` in F (``= q̇``, as ``p_FM = (q3, q4, q5)`` in
F). ``InverseDynamicsSolver`` returns forces conjugate to u, so for these joints the columns of
the three rotational speeds are F's axes, ``S_ω = R_GF·e_i``, ``S_v = R_GF·(e_i × y)``: their
forces are the x, y, z components in F of the moment the joint transmits about its centre (the
M origin), ``τ_u = A⁻ᵀ·τ_q`` with ``τ_q`` the angle-rate (q̇-conjugate) forces; no inversion,
so no singularity at ``q1 = ±90°``. The motion is still given as coordinate values and their
time derivatives (``q̇``, ``q̈`` of the Euler angles: what a .mot file and its spline give).

What ``histact id`` writes for those joints: these τ_u, labelled ``<coordinate>_moment`` as
OpenSim labels them, i.e. the moment about the F axes, not about the Euler rotation axes.
histact departs on purpose from OpenSim 4.6's InverseDynamicsTool there: the tool fills u and
u̇ with the splines' first and second derivatives of the coordinates
(``InverseDynamicsSolver::solve(s, Qs, coordinatesToSpeedsIndexMap, t)``:
``u[i] = Qs.evaluate(map[i], 1, t)``), so for a Ball or Free joint it takes
ω_FM = (q̇0, q̇1, q̇2) and ω̇_FM = q̈: another motion than the file's (the velocities of the
joint's whole subtree change), so its forces differ in the ball's columns and in those of the
joints around it (in the test model every column, 8–19 % of the largest force). histact
gives the forces of the motion the file describes: the Solver's for the consistent state.

Model forces (muscles, springs, ligaments) are not applied: gravity and external loads only,
as the InverseDynamicsTool with ``forces_to_exclude = Muscles`` on models without other
force elements.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy.interpolate import CubicSpline

from histact.algorithms.motion import CoordinateMotion, smooth_coordinates
from histact.errors import HistactError
from histact.io.c3d import UNLOADED_BELOW_NEWTONS
from histact.io.external_loads import PLACEHOLDER_BODY, ExternalForce, ExternalLoads
from histact.model.kinematics import (
    _axis_rotation,
    _compile,
    _cross,
    _mm,
    _mv,
    body_transforms,
    complete_coordinates,
    coordinates_from_table,
    coupler_chain_jacobian,
    match_coordinate_columns,
    station_positions,
)
from histact.model.model import ROTATIONAL, TRANSLATIONAL, Model
from histact.model.paths import ANGULAR_VELOCITY_JOINTS
from histact.tables import TIME_TOLERANCE, TimeSeriesTable

# ---------------------------------------------------------------------------------------------
# Names
# ---------------------------------------------------------------------------------------------


def force_labels(model: Model) -> tuple[str, ...]:
    """OpenSim's InverseDynamicsTool column labels: ``<coordinate>_moment`` for rotational
    coordinates, ``<coordinate>_force`` for the others (translational and coupled)."""
    return tuple(
        f"{c.name}_moment" if c.motion_type == ROTATIONAL else f"{c.name}_force"
        for c in model.coordinates
    )


def floating_base_coordinates(model: Model) -> tuple[str, ...]:
    """Coordinates of the joints that attach a body to ground with three or more coordinates,
    one of them translational (a floating base such as the pelvis): their generalized forces
    are residuals, not joint moments."""
    names: list[str] = []
    for joint in model.joints:
        if joint.parent_body != 0 or len(joint.coordinates) < 3:
            continue
        kinds = {model.coordinate(name).motion_type for name in joint.coordinates}
        if TRANSLATIONAL in kinds:
            names.extend(joint.coordinates)
    return tuple(names)


# ---------------------------------------------------------------------------------------------
# Coordinates with couplers
# ---------------------------------------------------------------------------------------------


def complete_motion(model: Model, q, qdot, qddot):
    """Fill NaN dependent columns of ``q``, ``qdot`` and ``qddot`` (frames × coordinates) from
    the coupler constraints: ``q_d = s·f(q_i)``, ``q̇_d = s·f′·q̇_i``,
    ``q̈_d = s·(f″·q̇_i² + f′·q̈_i)`` (chains followed in order). Returns three new arrays."""
    q = complete_coordinates(model, q)
    qdot = np.array(np.atleast_2d(qdot), dtype=float)
    qddot = np.array(np.atleast_2d(qddot), dtype=float)
    if not model.couplers:
        return q, qdot, qddot
    pending = list(model.couplers)
    done = {c.name for c, dep in zip(model.coordinates, model.dependent, strict=True) if not dep}
    while pending:
        for coupler in list(pending):
            if coupler.independent not in done:
                continue
            i = model.coordinate_index(coupler.independent)
            k = model.coordinate_index(coupler.dependent)
            slope = coupler.scale_factor * coupler.function.derivative(q[:, i])
            curvature = coupler.scale_factor * coupler.function.derivative(q[:, i], order=2)
            speed = slope * qdot[:, i]
            acceleration = curvature * qdot[:, i] ** 2 + slope * qddot[:, i]
            qdot[:, k] = np.where(np.isnan(qdot[:, k]), speed, qdot[:, k])
            qddot[:, k] = np.where(np.isnan(qddot[:, k]), acceleration, qddot[:, k])
            done.add(coupler.dependent)
            pending.remove(coupler)
    return q, qdot, qddot


def project_to_independent(model: Model, q, forces) -> np.ndarray:
    """Generalized forces on the independent coordinates only (frames × independent, in
    ``model.independent_coordinate_names`` order): ``τ_ind = Cᵀ·τ`` with ``C = ∂q/∂q_ind``
    from the couplers, the force a coupled model needs at its independent coordinates for the
    same motion (the dependent coordinate's force is carried by the coupler).

    ``C`` is a derivative of coordinate values, so it applies to forces conjugate to q̇: a
    coupler on a Ball/Free joint's rotational coordinate (whose forces are conjugate to ω_FM,
    not q̇) raises HistactError."""
    rotational_speeds = {
        name
        for joint in model.joints
        if joint.kind in ANGULAR_VELOCITY_JOINTS
        for name in joint.coordinates[:3]
    }
    for coupler in model.couplers:
        coupled = {coupler.dependent, coupler.independent} & rotational_speeds
        if coupled:
            raise HistactError(
                model.source or None,
                f"coupler {coupler.name!r} involves {', '.join(sorted(coupled))}: rotational "
                "coordinates of a BallJoint/FreeJoint (speeds ω, not coordinate rates): "
                "folding its generalized force onto the independent coordinate is not supported",
            )
    chain = coupler_chain_jacobian(model, q)
    return np.einsum("fk,fkj->fj", np.asarray(forces, dtype=float), chain)


# ---------------------------------------------------------------------------------------------
# Recursive Newton–Euler
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Kinematics:
    """Frames-last kinematics of every body (bodies × 3 [× 3] × frames) and, per coordinate,
    its motion-subspace column in ground and the body it moves."""

    R: np.ndarray
    p: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray
    accel: np.ndarray
    subspace_w: np.ndarray  # coordinates × 3 × frames
    subspace_v: np.ndarray
    moved_body: np.ndarray  # coordinates: the child body of the coordinate's joint (-1: none)


def _forward_pass(model: Model, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray):
    """Positions, angular velocities, angular and origin accelerations of every body, and
    every coordinate's motion subspace (see the module docstring), frames last."""
    frames, n_coordinates = q.shape
    n_bodies = len(model.bodies)
    R = np.empty((n_bodies, 3, 3, frames))
    p = np.zeros((n_bodies, 3, frames))
    omega = np.zeros((n_bodies, 3, frames))
    alpha = np.zeros((n_bodies, 3, frames))
    accel = np.zeros((n_bodies, 3, frames))
    R[0] = np.eye(3)[:, :, None]
    subspace_w = np.zeros((n_coordinates, 3, frames))
    subspace_v = np.zeros((n_coordinates, 3, frames))
    moved_body = np.full(n_coordinates, -1)
    Qt, Qdt, Qddt = q.T, qdot.T, qddot.T  # coordinates × frames

    def rates(function, k):
        """θ, θ̇/q̇ (= f′), θ̇ and θ̈ of an axis function of coordinate k."""
        value = function(Qt[k])
        slope = function.derivative(Qt[k])
        curvature = function.derivative(Qt[k], order=2)
        return value, slope, slope * Qdt[k], curvature * Qdt[k] ** 2 + slope * Qddt[k]

    for joint, spec in zip(_compile(model), model.joints, strict=True):
        parent, child = joint.parent, joint.child
        # Rotations: R_FM, ω_FM and α_FM in F; the rotational part of each column.
        rotation = None
        omega_f = np.zeros((3, frames))
        alpha_f = np.zeros((3, frames))
        rotation_columns: dict[int, np.ndarray] = {}
        for step in joint.rotations:
            if step.fixed is not None:
                matrix = step.fixed
            else:
                k = step.coordinate
                angle, slope, rate, rate_dot = rates(step.function, k)
                axis = step.axis if rotation is None else _mv(rotation, step.axis)
                axis = np.broadcast_to(axis.reshape(3, -1), (3, frames))
                alpha_f += axis * rate_dot + _cross(omega_f, axis * rate)
                omega_f += axis * rate
                rotation_columns[k] = rotation_columns.get(k, 0.0) + axis * slope
                matrix = _axis_rotation(step.axis, angle)
            rotation = matrix if rotation is None else _mm(rotation, matrix)
        if rotation is None:
            rotation = np.eye(3)
        if spec.kind in ANGULAR_VELOCITY_JOINTS:
            # Simbody Ball/Free: the rotational speeds are ω_FM in F (u = A·q̇, not q̇), so the
            # column of speed i is F's axis e_i: its force is the moment about the M origin in F.
            for i, name in enumerate(spec.coordinates[:3]):
                rotation_columns[model.coordinate_index(name)] = np.eye(3)[:, i : i + 1]
        # Translations in F.
        position_f = np.repeat(joint.fixed_translation[:, None], frames, axis=1)
        velocity_f = np.zeros((3, frames))
        acceleration_f = np.zeros((3, frames))
        translation_columns: dict[int, np.ndarray] = {}
        for step in joint.translations:
            k = step.coordinate
            value, slope, rate, rate_dot = rates(step.function, k)
            axis = step.axis[:, None]
            position_f += axis * value
            velocity_f += axis * rate
            acceleration_f += axis * rate_dot
            translation_columns[k] = translation_columns.get(k, 0.0) + axis * slope
        # Child origin relative to the M frame origin, in F, and its motion in F.
        y = _mv(rotation, joint.child_origin_in_m).reshape(3, -1)
        y = np.broadcast_to(y, (3, frames))
        x_dot = velocity_f + _cross(omega_f, y)
        x_ddot = acceleration_f + _cross(alpha_f, y) + _cross(omega_f, _cross(omega_f, y))
        R_GF = _mm(R[parent], joint.parent_rotation)
        R[child] = _mm(_mm(R_GF, rotation), joint.child_rotation_inverse)
        d = _mv(R[parent], joint.parent_translation).reshape(3, -1) + _mv(R_GF, position_f + y)
        p[child] = p[parent] + d
        w_p, a_p = omega[parent], alpha[parent]
        relative = _mv(R_GF, omega_f)
        omega[child] = w_p + relative
        alpha[child] = a_p + _cross(w_p, relative) + _mv(R_GF, alpha_f)
        accel[child] = (
            accel[parent]
            + _cross(a_p, d)
            + _cross(w_p, _cross(w_p, d))
            + 2.0 * _cross(w_p, _mv(R_GF, x_dot))
            + _mv(R_GF, x_ddot)
        )
        for k in set(rotation_columns) | set(translation_columns):
            if moved_body[k] >= 0:  # pragma: no cover - OpenSim gives a coordinate one joint
                raise ValueError(f"coordinate {model.coordinate_names[k]} moves two joints")
            moved_body[k] = child
            column_w = np.broadcast_to(rotation_columns.get(k, np.zeros((3, 1))), (3, frames))
            column_v = _cross(column_w, y) + translation_columns.get(k, 0.0)
            subspace_w[k] = _mv(R_GF, column_w)
            subspace_v[k] = _mv(R_GF, np.broadcast_to(column_v, (3, frames)))
    return _Kinematics(R, p, omega, alpha, accel, subspace_w, subspace_v, moved_body)


def _mass_properties(model: Model):
    masses = np.array([body.mass for body in model.bodies])
    centres = np.array([body.mass_center for body in model.bodies])
    inertias = np.array([body.inertia for body in model.bodies])
    return masses, centres, inertias


def _newton_euler(model: Model, q, qdot, qddot, body_wrenches, gravity):
    """Generalized forces (frames × coordinates) and the wrench every joint transmits to its
    child's subtree (bodies × 6 × frames: moment about the child origin, force; ground)."""
    shapes = [np.shape(np.atleast_2d(a)) for a in (q, qdot, qddot)]
    expected = (shapes[0][0], len(model.coordinates))
    if any(shape != expected for shape in shapes):
        raise ValueError(
            f"q {shapes[0]}, qdot {shapes[1]} and qddot {shapes[2]} must all be "
            f"frames × {len(model.coordinates)}"
        )
    q, qdot, qddot = complete_motion(model, q, qdot, qddot)
    frames = q.shape[0]
    kin = _forward_pass(model, q, qdot, qddot)
    masses, centres, inertias = _mass_properties(model)
    g = np.asarray(model.gravity if gravity is None else gravity, dtype=float).reshape(3, 1)

    def cross(u, v):  # bodies × 3 × frames each
        return _cross(u.swapaxes(0, 1), v.swapaxes(0, 1)).swapaxes(0, 1)

    # Every body at once (bodies × 3 × frames, ground): the inertial wrench about its origin,
    # F = m·(a_com − g) and M = I·α + ω × I·ω + r × F, with r the origin-to-mass-centre vector
    # and a_com = a_origin + α × r + ω × (ω × r).
    r = np.einsum("bijf,bj->bif", kin.R, centres)
    w, a = kin.omega, kin.alpha
    a_com = kin.accel + cross(a, r) + cross(w, cross(w, r))
    force = masses[:, None, None] * (a_com - g[None])
    inertia_ground = np.einsum("bijf,bjk,blkf->bilf", kin.R, inertias, kin.R)  # R·I·Rᵀ
    spin = np.einsum("bijf,bjf->bif", inertia_ground, w)
    moment = np.einsum("bijf,bjf->bif", inertia_ground, a) + cross(w, spin) + cross(r, force)
    if body_wrenches is not None:
        applied = np.asarray(body_wrenches, dtype=float)
        if applied.shape != (frames, len(model.bodies), 6):
            raise ValueError(
                f"body_wrenches must be frames × bodies × 6 = {(frames, len(model.bodies), 6)}, "
                f"not {applied.shape}"
            )
        applied = applied.transpose(1, 2, 0)
        moment = moment - applied[:, :3]
        force = force - applied[:, 3:]
    force[0] = 0.0
    moment[0] = 0.0

    # Leaves to root: each body's subtree wrench, moved to its parent's origin.
    for body in range(len(model.bodies) - 1, 0, -1):
        parent = model.parents[body]
        if parent <= 0:
            continue
        lever = kin.p[body] - kin.p[parent]
        force[parent] += force[body]
        moment[parent] += moment[body] + _cross(lever, force[body])

    tau = np.zeros((frames, len(model.coordinates)))
    for k, body in enumerate(kin.moved_body):
        if body < 0:
            continue
        tau[:, k] = np.einsum("if,if->f", kin.subspace_w[k], moment[body]) + np.einsum(
            "if,if->f", kin.subspace_v[k], force[body]
        )
    return tau, np.concatenate([moment, force], axis=1)


def inverse_dynamics(
    model: Model,
    q,
    qdot,
    qddot,
    *,
    body_wrenches=None,
    gravity=None,
) -> np.ndarray:
    """Generalized forces (frames × coordinates; N·m for rotational, N for translational
    coordinates) that produce accelerations ``qddot`` at ``q``, ``qdot`` under gravity and
    the applied ``body_wrenches`` — OpenSim's ``InverseDynamicsSolver::solve(state, udot)``
    (Simbody ``calcResidualForceIgnoringConstraints``) for every frame at once.

    ``q``, ``qdot``, ``qddot``: frames × ``len(model.coordinates)`` in model order (SI); a
    dependent coordinate's column may be NaN, then computed from its coupler
    (:func:`complete_motion`). ``body_wrenches``: frames × bodies × 6, ``(M, F)`` in ground
    with M about the body origin (index 0, ground, is ignored); see
    :func:`external_body_wrenches`. ``gravity``: 3-vector in ground, m/s²; None uses the
    model's (the .osim ``<gravity>``, OpenSim's default (0, −9.80665, 0) if absent).

    ``qdot`` and ``qddot`` are the coordinates' time derivatives for every joint type; the
    rotational forces of BallJoint/FreeJoint are conjugate to Simbody's speeds ω_FM (the
    moment about the joint centre in the parent frame F; see the module docstring).
    """
    tau, _ = _newton_euler(
        model,
        np.atleast_2d(np.asarray(q, dtype=float)),
        qdot,
        qddot,
        body_wrenches,
        gravity,
    )
    return tau


def floating_base_wrench(
    model: Model, q, qdot, qddot, *, body_wrenches=None, gravity=None
) -> np.ndarray:
    """The wrench ground would have to apply to each floating base (see
    :func:`floating_base_coordinates`) for the motion: frames × roots × 6, ``(M, F)`` in ground,
    M about the root body's origin. Zero for dynamically consistent data; this is the
    "residual" force and moment, independent of how the root joint's axes are laid out."""
    _, transmitted = _newton_euler(
        model, np.atleast_2d(np.asarray(q, dtype=float)), qdot, qddot, body_wrenches, gravity
    )
    roots = _floating_roots(model)
    return transmitted[roots].transpose(2, 0, 1)


def _floating_roots(model: Model) -> list[int]:
    residual = set(floating_base_coordinates(model))
    return [
        joint.child_body
        for joint in model.joints
        if joint.parent_body == 0 and residual.intersection(joint.coordinates)
    ]


# ---------------------------------------------------------------------------------------------
# External loads
# ---------------------------------------------------------------------------------------------


def identifier_columns(labels, identifier: str) -> list[int]:
    """The columns an ExternalForce identifier names: the labels that start with it, in file
    order (OpenSim ``Storage::getColumnIndicesForIdentifier``)."""
    if not identifier:
        return []
    return [i for i, label in enumerate(labels) if label.startswith(identifier)]


def _check_body(model: Model, body: str, force: ExternalForce, role: str, source) -> int:
    if body in model.body_names:
        return model.body_index(body)
    hint = ""
    if body.startswith("PLACEHOLDER"):
        hint = (
            " (the import leaves the body to assign: edit the .xml, or let histact id/so "
            "assign it: --loads auto, or --loads with this .xml)"
        )
    raise HistactError(
        source,
        f"ExternalForce {force.name!r}: {role} {body!r} is not a body of model {model.name!r}"
        f"{hint}; its bodies are {', '.join(model.body_names)}",
    )


def _columns(grf: TimeSeriesTable, force: ExternalForce, identifier: str, what: str, source):
    columns = identifier_columns(grf.labels, identifier)
    if len(columns) != 3:
        found = ", ".join(grf.labels[i] for i in columns) or "none"
        raise HistactError(
            source,
            f"ExternalForce {force.name!r}: {what} identifier {identifier!r} must name exactly "
            f"3 columns (found {found})",
        )
    return columns


def check_covers(grf: TimeSeriesTable, time, source) -> None:
    """HistactError unless the load data's times are increasing and cover ``time``."""
    data_time = np.asarray(grf.time, dtype=float)
    if data_time.size == 0:
        raise HistactError(source, "the load data have no rows")
    if data_time.size > 1 and np.any(np.diff(data_time) <= 0):
        raise HistactError(source, "the load data's times are not strictly increasing")
    time = np.asarray(time, dtype=float)
    start, end = float(time.min()), float(time.max())
    gaps = []
    if start < data_time[0] - TIME_TOLERANCE:
        gaps.append(f"{start:g}–{data_time[0]:g} s")
    if end > data_time[-1] + TIME_TOLERANCE:
        gaps.append(f"{data_time[-1]:g}–{end:g} s")
    if gaps:
        raise HistactError(
            source,
            f"the load data cover {data_time[0]:g}–{data_time[-1]:g} s but the motion runs "
            f"{start:g}–{end:g} s: no loads for {' and '.join(gaps)}",
        )


def interpolate_load_data(grf: TimeSeriesTable, columns, time) -> np.ndarray:
    """The given columns at ``time`` (frames × columns), as OpenSim's ExternalForce
    interpolates its data: natural cubic interpolating spline (``GCVSpline(3, …)``, variance 0)
    for four or more rows, linear for two or three, the value for one."""
    data = np.asarray(grf.data[:, columns], dtype=float)
    data_time = np.asarray(grf.time, dtype=float)
    time = np.clip(np.asarray(time, dtype=float), data_time[0], data_time[-1])
    if data_time.size == 1:
        return np.repeat(data, time.size, axis=0)
    if data_time.size < 4:
        return np.stack([np.interp(time, data_time, column) for column in data.T], axis=1)
    return CubicSpline(data_time, data, axis=0, bc_type="natural")(time)


def external_body_wrenches(
    model: Model,
    q,
    loads: ExternalLoads,
    grf: TimeSeriesTable,
    time,
    *,
    loads_source=None,
    grf_source=None,
) -> np.ndarray:
    """The body wrenches (frames × bodies × 6, ``(M, F)`` in ground, M about the body origin)
    an OpenSim ExternalLoads set applies along a motion (``ExternalForce::computeForce``).

    For each ExternalForce that applies: the force columns (``force_identifier``) are a vector
    in ``force_expressed_in_body``; the point columns (``point_identifier``, optional: the body
    origin otherwise) a station of ``point_expressed_in_body``; the torque columns
    (``torque_identifier``, optional) a vector in ``force_expressed_in_body``. The data are
    interpolated at ``time`` (:func:`interpolate_load_data`), bodies placed by ``q`` (frames ×
    coordinates at those times). Bad input raises HistactError naming ``loads_source`` (an
    unknown body) or ``grf_source`` (missing columns, times not covering the motion).
    """
    q = complete_coordinates(model, q)
    time = np.asarray(time, dtype=float).reshape(-1)
    if time.size != q.shape[0]:
        raise ValueError(f"{time.size} times for {q.shape[0]} frames of coordinates")
    grf_source = grf_source if grf_source is not None else (grf.name or None)
    active = [force for force in loads.forces if force.applies_force]
    wrenches = np.zeros((time.size, len(model.bodies), 6))
    if not active:
        return wrenches
    plan = []
    for force in active:
        applied = _check_body(model, force.applied_to_body, force, "applied_to_body", loads_source)
        expressed = _check_body(
            model, force.force_expressed_in_body, force, "force_expressed_in_body", loads_source
        )
        point_body = None
        if force.point_identifier:
            point_body = _check_body(
                model,
                force.point_expressed_in_body,
                force,
                "point_expressed_in_body",
                loads_source,
            )
        force_columns = _columns(grf, force, force.force_identifier, "force", grf_source)
        point_columns = (
            _columns(grf, force, force.point_identifier, "point", grf_source)
            if force.point_identifier
            else None
        )
        torque_columns = (
            _columns(grf, force, force.torque_identifier, "torque", grf_source)
            if force.torque_identifier
            else None
        )
        plan.append(
            (force, applied, expressed, point_body, force_columns, point_columns, torque_columns)
        )
    check_covers(grf, time, grf_source)
    needed = sorted({c for entry in plan for cols in entry[4:] if cols for c in cols})
    bad = [grf.labels[c] for c in needed if not np.all(np.isfinite(grf.data[:, c]))]
    if bad:
        raise HistactError(
            grf_source, f"load columns hold NaN or infinite values: {', '.join(bad)}"
        )
    values = interpolate_load_data(grf, needed, time)
    column_of = {c: j for j, c in enumerate(needed)}

    R, p = body_transforms(model, q)
    for (
        _force,
        applied,
        expressed,
        point_body,
        force_columns,
        point_columns,
        torque_columns,
    ) in plan:
        vector = values[:, [column_of[c] for c in force_columns]]
        vector = np.einsum("fij,fj->fi", R[:, expressed], vector)
        if point_columns is None:
            point = p[:, applied]
        else:
            local = values[:, [column_of[c] for c in point_columns]]
            point = p[:, point_body] + np.einsum("fij,fj->fi", R[:, point_body], local)
        moment = np.cross(point - p[:, applied], vector)
        if torque_columns is not None:
            torque = values[:, [column_of[c] for c in torque_columns]]
            moment += np.einsum("fij,fj->fi", R[:, expressed], torque)
        wrenches[:, applied, :3] += moment
        wrenches[:, applied, 3:] += vector
    return wrenches


# ---------------------------------------------------------------------------------------------
# --loads auto
# ---------------------------------------------------------------------------------------------

# ``<a>force_<b>vx``: ``<a>`` a prefix ending in ``_`` or empty (``1_ground_``, ``r_ground_``,
# ``ground_``), ``<b>`` an optional plate or side tag (``r_``, ``1_``: ``ground_force_r_vx``).
_FORCE_COLUMN = re.compile(r"^(?P<base>.*)force_(?P<tag>(?:[A-Za-z0-9]+_)?)vx$")


@dataclass(frozen=True)
class Plate:
    """One force plate's columns in a ground-reaction table (OpenSim identifiers)."""

    name: str
    force_identifier: str
    point_identifier: str
    torque_identifier: str


@dataclass(frozen=True)
class StanceAssignment:
    """A stretch of one plate's samples applied to one foot (a stance, or the part of one
    during which that foot was the nearest), with the median CoP-to-foot distance over its
    loaded samples within the motion."""

    plate: str
    body: str
    start_time: float
    end_time: float
    median_distance_m: float


@dataclass(frozen=True, eq=False)
class PlateAssignment:
    """What :func:`assign_plates_to_feet` built: the ExternalLoads, the table its identifiers
    name (``loads.datafile`` names it as ``datafile``), and the stretches each foot got."""

    loads: ExternalLoads
    table: TimeSeriesTable
    stances: tuple[StanceAssignment, ...]
    threshold_n: float
    foot_bodies: tuple[str, ...]
    stances_outside_motion: int = 0

    def record(self) -> dict[str, Any]:
        return {
            "method": "frame by frame, each plate sample whose vertical force exceeds the "
            "threshold applied to the foot body whose heel-to-toe segment or markers lie "
            "nearest (horizontally) its centre of pressure; the samples of the same contact "
            "below the threshold or outside the motion (ramps) go with the nearest such "
            "sample; zero between contacts",
            "threshold_n": self.threshold_n,
            "stances_outside_motion_not_applied": self.stances_outside_motion,
            "foot_bodies": list(self.foot_bodies),
            "stances": [
                {
                    "plate": s.plate,
                    "body": s.body,
                    "start_time": s.start_time,
                    "end_time": s.end_time,
                    "median_distance_m": s.median_distance_m,
                }
                for s in self.stances
            ],
        }


def find_plates(grf: TimeSeriesTable) -> tuple[Plate, ...]:
    """The plates of a ground-reaction table: every ``<base>force_<tag>vx`` column with its
    ``vy``/``vz`` companions; the point ``<base>force_<tag>p*`` and torque
    ``<base>torque_<tag>*`` columns where present. ``<tag>`` is empty in ``histact import``'s
    layout (``1_ground_force_vx``, ``1_ground_torque_x``) and in OpenSim's example GRF files
    (``ground_force_vx``, ``1_ground_force_vx``, ``r_ground_force_vx``, ``ground_torque_x``),
    and a plate or side (``r_``, ``l_``, ``1_``) in OpenSim Moco's and the Rajagopal model's
    (``ground_force_r_vx``, ``ground_force_r_px``, ``ground_torque_r_x``)."""
    labels = set(grf.labels)
    plates = []
    for label in grf.labels:
        match = _FORCE_COLUMN.match(label)
        if not match:
            continue
        force, torque = f"{match['base']}force_{match['tag']}", f"{match['base']}torque_"
        torque += match["tag"]
        if not {f"{force}vy", f"{force}vz"} <= labels:
            continue
        has_point = {f"{force}p{a}" for a in "xyz"} <= labels
        has_torque = {f"{torque}{a}" for a in "xyz"} <= labels
        name = "_".join(part.strip("_") for part in match.groups() if part.strip("_"))
        plates.append(
            Plate(
                name=name or "plate",
                force_identifier=f"{force}v",
                point_identifier=f"{force}p" if has_point else "",
                torque_identifier=torque if has_torque else "",
            )
        )
    return tuple(plates)


def _runs(labels: np.ndarray) -> list[tuple[int, int]]:
    """Runs of equal values in a 1-D array: (start, stop) index pairs, stop exclusive."""
    edges = np.flatnonzero(np.diff(labels)) + 1
    bounds = np.concatenate([[0], edges, [labels.size]])
    return list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))


def _nearest_true(mask: np.ndarray) -> np.ndarray:
    """For every index of ``mask`` (1-D, at least one True), the nearest index where it is
    True (the earlier one on a tie)."""
    true = np.flatnonzero(mask)
    after = np.clip(np.searchsorted(true, np.arange(mask.size)), 0, true.size - 1)
    before = np.clip(after - 1, 0, true.size - 1)
    positions = np.arange(mask.size)
    use_before = np.abs(positions - true[before]) <= np.abs(true[after] - positions)
    return np.where(use_before, true[before], true[after])


def _segments(mask: np.ndarray) -> list[tuple[int, int]]:
    """Runs of True in a boolean array: (start, stop) index pairs, stop exclusive."""
    padded = np.concatenate([[False], mask, [False]])
    edges = np.flatnonzero(np.diff(padded.astype(int)))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _foot_points(model: Model, foot: int):
    """Reference geometry of a foot body: the heel-to-toe segments (its origin to each child
    body's origin) and the markers on it and its children, as (bodies, locations) stations."""
    children = [j.child_body for j in model.joints if j.parent_body == foot]
    bodies, locations = [foot], [np.zeros(3)]
    for child in children:
        bodies.append(child)
        locations.append(np.zeros(3))
    segment_ends = len(bodies)
    for marker in model.markers:
        if marker.body == foot or marker.body in children:
            bodies.append(marker.body)
            locations.append(np.asarray(marker.location_in_body))
    return np.array(bodies), np.array(locations), segment_ends


def assign_plates_to_feet(
    model: Model,
    q,
    time,
    grf: TimeSeriesTable,
    *,
    foot_bodies=None,
    threshold_n: float = UNLOADED_BELOW_NEWTONS,
    datafile: str = "",
    grf_source=None,
    plates: tuple[Plate, ...] | None = None,
    keep: tuple[ExternalForce, ...] = (),
) -> PlateAssignment:
    """ExternalLoads built from a ground-reaction table itself (``--loads auto``).

    A contact of a plate is a stretch of samples with a nonzero force and a valid centre of
    pressure (finite, not the all-zero point ``histact import`` writes while unloaded). Each
    loaded sample of it (vertical force, along −gravity, above ``threshold_n``) within the
    motion's time is applied to the foot body (``foot_bodies``; default every body whose name
    starts with ``calcn``) nearest the plate's centre of pressure at that sample: the
    horizontal distance from the CoP to the foot's heel-to-toe segment (body origin to its
    children's origins) and markers, the feet placed by ``q`` (frames × coordinates at
    ``time``, interpolated linearly to the plate's samples). The contact's other samples (the
    ramps into and out of contact, where the CoP of a small force is unreliable) go with the
    nearest loaded sample. So a plate's force goes to one foot in one step and to the other
    in the next, and moves from foot to foot within a contact when two feet share a plate.
    Contacts with no loaded sample within the motion, and the samples between contacts,
    apply to no body (force and torque columns zero; the point columns keep the plate's CoP).

    The result's table has, per plate and foot, the columns ``<plate>_on_<foot>_force_v*``,
    ``_force_p*``, ``_torque_*``, and its ExternalLoads one ExternalForce per pair, expressed
    in ground: written out, they reproduce the assignment in OpenSim. ``plates``: the plates
    to assign (default: every plate :func:`find_plates` sees in ``grf``); ``keep``:
    ExternalForces on their own bodies (measured loads) applied as they are, their columns
    copied from ``grf`` into the table.
    """
    q = complete_coordinates(model, q)
    time = np.asarray(time, dtype=float).reshape(-1)
    source = grf_source if grf_source is not None else (grf.name or None)
    plates = find_plates(grf) if plates is None else tuple(plates)
    if not plates:
        raise HistactError(
            source,
            "no force plate columns found (<n>_ground_force_vx, ground_force_vx, "
            "ground_force_r_vx, ...)",
        )
    if foot_bodies is None:
        foot_bodies = tuple(name for name in model.body_names if name.startswith("calcn"))
    foot_bodies = tuple(foot_bodies)
    if not foot_bodies:
        raise HistactError(
            model.source or None, f"model {model.name!r} has no foot (calcn*) body for --loads auto"
        )
    unknown = [name for name in foot_bodies if name not in model.body_names]
    if unknown:
        raise HistactError(model.source or None, f"no body named {', '.join(unknown)}")
    gravity = np.asarray(model.gravity, dtype=float)
    up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.eye(3)[1]

    # Foot geometry at the coordinate times, then at the plate samples (linear in time).
    feet = []
    for name in foot_bodies:
        bodies, locations, segment_ends = _foot_points(model, model.body_index(name))
        positions = station_positions(model, q, bodies, locations)  # frames × points × 3
        at_plate = np.stack(
            [
                [np.interp(grf.time, time, positions[:, i, a]) for a in range(3)]
                for i in range(positions.shape[1])
            ]
        ).transpose(2, 0, 1)  # plate frames × points × 3
        feet.append((name, at_plate, segment_ends))

    labels: list[str] = []
    columns: list[np.ndarray] = []
    forces: list[ExternalForce] = []
    stances: list[StanceAssignment] = []
    skipped = 0
    n_rows = len(grf.time)
    for plate in plates:
        force = grf.data[:, identifier_columns(grf.labels, plate.force_identifier)]
        point = (
            grf.data[:, identifier_columns(grf.labels, plate.point_identifier)]
            if plate.point_identifier
            else np.zeros((n_rows, 3))
        )
        torque = (
            grf.data[:, identifier_columns(grf.labels, plate.torque_identifier)]
            if plate.torque_identifier
            else np.zeros((n_rows, 3))
        )
        valid = np.isfinite(point).all(axis=1) & np.isfinite(force).all(axis=1)
        if plate.point_identifier:
            valid &= np.any(point != 0.0, axis=1)  # a zero CoP marks an unloaded sample
        vertical = np.where(valid, np.nan_to_num(force) @ up, 0.0)
        loaded = vertical > threshold_n
        in_motion = (grf.time >= time[0] - TIME_TOLERANCE) & (grf.time <= time[-1] + TIME_TOLERANCE)
        owner = np.full(n_rows, -1)
        for start, stop in _segments(valid & np.any(np.nan_to_num(force) != 0.0, axis=1)):
            decided = loaded[start:stop] & in_motion[start:stop]
            if not decided.any():
                if loaded[start:stop].any() and not in_motion[start:stop].any():
                    skipped += 1
                continue
            distances = np.stack(
                [
                    _horizontal_distance(point[start:stop], at_plate[start:stop], ends, up)
                    for _name, at_plate, ends in feet
                ]
            )  # feet × samples
            nearest = distances.argmin(axis=0)
            chosen = nearest[_nearest_true(decided)]
            owner[start:stop] = chosen
            for first, last in _runs(chosen):
                mine = decided[first:last]
                if not mine.any():  # only on a tie of two loaded samples' distances
                    mine = np.ones_like(mine)
                stances.append(
                    StanceAssignment(
                        plate=plate.name,
                        body=foot_bodies[chosen[first]],
                        start_time=float(grf.time[start + first]),
                        end_time=float(grf.time[start + last - 1]),
                        median_distance_m=float(
                            np.median(distances[chosen[first], first:last][mine])
                        ),
                    )
                )
        for index, foot in enumerate(foot_bodies):
            on = (owner == index)[:, None]
            prefix = f"{plate.name}_on_{foot}_"
            labels += [f"{prefix}force_v{a}" for a in "xyz"]
            labels += [f"{prefix}force_p{a}" for a in "xyz"]
            labels += [f"{prefix}torque_{a}" for a in "xyz"]
            columns += [
                np.where(on, np.nan_to_num(force), 0.0),
                np.nan_to_num(point),  # kept while unassigned: no jumps for the spline
                np.where(on, np.nan_to_num(torque), 0.0),
            ]
            forces.append(
                ExternalForce(
                    name=f"{plate.name}_on_{foot}",
                    applied_to_body=foot,
                    force_identifier=f"{prefix}force_v",
                    point_identifier=f"{prefix}force_p",
                    torque_identifier=f"{prefix}torque_",
                )
            )
    for force in keep:
        for identifier, what in (
            (force.force_identifier, "force"),
            (force.point_identifier, "point"),
            (force.torque_identifier, "torque"),
        ):
            if identifier:
                indices = _columns(grf, force, identifier, what, source)
                labels += [grf.labels[i] for i in indices]
                columns.append(grf.data[:, indices])
        forces.append(force)
    table = TimeSeriesTable(
        time=np.asarray(grf.time, dtype=float).copy(),
        labels=tuple(labels),
        data=np.hstack(columns),
        name=f"{grf.name or 'grf'}_assigned",
    )
    loads = ExternalLoads(forces=tuple(forces), datafile=datafile, name="histact_auto_loads")
    return PlateAssignment(
        loads=loads,
        table=table,
        stances=tuple(stances),
        threshold_n=float(threshold_n),
        foot_bodies=foot_bodies,
        stances_outside_motion=skipped,
    )


def _horizontal_distance(cop, points, segment_ends: int, up) -> np.ndarray:
    """Per frame, the smallest horizontal distance from ``cop`` (frames × 3) to the foot:
    segments from point 0 to points 1..segment_ends−1, and the points beyond (markers)."""

    def flat(v):
        return v - (v @ up)[..., None] * up

    cop = flat(cop)
    points = flat(points)
    heel = points[:, 0]
    best = np.linalg.norm(cop - heel, axis=1)
    for j in range(1, segment_ends):
        axis = points[:, j] - heel
        length2 = np.einsum("fi,fi->f", axis, axis)
        s = np.clip(np.einsum("fi,fi->f", cop - heel, axis) / np.maximum(length2, 1e-12), 0, 1)
        best = np.minimum(best, np.linalg.norm(cop - heel - s[:, None] * axis, axis=1))
    for j in range(segment_ends, points.shape[1]):
        best = np.minimum(best, np.linalg.norm(cop - points[:, j], axis=1))
    return best


def _assign_placeholders(model, q, time, grf, loads: ExternalLoads, grf_source):
    """``loads`` as ``histact import`` writes them: its plates (on :data:`PLACEHOLDER_BODY`)
    assigned to the feet (:func:`assign_plates_to_feet`), its other forces (measured loads on
    their bodies) kept."""
    plates, keep = [], []
    for force in loads.forces:
        if not force.applies_force:
            continue
        if force.applied_to_body != PLACEHOLDER_BODY:
            keep.append(force)
            continue
        if "ground" not in (force.force_expressed_in_body, force.point_expressed_in_body) or (
            force.force_expressed_in_body != force.point_expressed_in_body
        ):
            raise HistactError(
                None,
                f"ExternalForce {force.name!r} on {PLACEHOLDER_BODY}: a plate to assign must "
                "have its force and point expressed in ground",
            )
        plates.append(
            Plate(
                name=force.name,
                force_identifier=force.force_identifier,
                point_identifier=force.point_identifier,
                torque_identifier=force.torque_identifier,
            )
        )
    return assign_plates_to_feet(
        model, q, time, grf, grf_source=grf_source, plates=tuple(plates), keep=tuple(keep)
    )


# ---------------------------------------------------------------------------------------------
# The trial: InverseDynamicsTool
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class InverseDynamicsResult:
    """Generalized forces along a trial, as OpenSim's InverseDynamicsTool writes them.

    ``forces`` frames × coordinates (model order, N·m / N) labelled ``labels``;
    ``motion`` the smoothed coordinates they come from; ``residual_labels`` the floating
    base's columns (pelvis residuals) and ``residual_wrench`` frames × roots × 6 the same
    residuals as a wrench in ground (moment about the root body origin, force).
    ``assignment`` is set when the loads were built by ``loads="auto"``.
    """

    time: np.ndarray
    motion: CoordinateMotion
    forces: np.ndarray
    labels: tuple[str, ...]
    coordinate_names: tuple[str, ...]
    residual_labels: tuple[str, ...]
    residual_wrench: np.ndarray
    loads: ExternalLoads | None = None
    assignment: PlateAssignment | None = None
    parameters: dict[str, Any] = field(default_factory=dict)

    def table(self, name: str = "Inverse Dynamics Generalized Forces") -> TimeSeriesTable:
        """The result as OpenSim's id .sto table (``inDegrees=no``)."""
        return TimeSeriesTable(
            time=self.time.copy(), labels=self.labels, data=self.forces.copy(), name=name
        )

    def residual_summary(self) -> dict[str, Any]:
        """Peak and RMS of each residual column and of the residual force/moment magnitude."""
        summary: dict[str, Any] = {}
        for label in self.residual_labels:
            column = self.forces[:, self.labels.index(label)]
            summary[label] = {
                "peak_abs": float(np.max(np.abs(column))) if column.size else 0.0,
                "rms": float(np.sqrt(np.mean(column**2))) if column.size else 0.0,
            }
        if self.residual_wrench.size:
            moment = np.linalg.norm(self.residual_wrench[..., :3], axis=-1)
            force = np.linalg.norm(self.residual_wrench[..., 3:], axis=-1)
            summary["residual_force_magnitude_n"] = {
                "peak": float(force.max()),
                "rms": float(np.sqrt(np.mean(force**2))),
            }
            summary["residual_moment_magnitude_nm"] = {
                "peak": float(moment.max()),
                "rms": float(np.sqrt(np.mean(moment**2))),
            }
        return summary


def coordinates_for_trial(model: Model, table: TimeSeriesTable, source=None) -> np.ndarray:
    """Coordinates (frames × coordinates, SI) from a .mot/.sto table meant for this model.

    Stricter than :func:`histact.model.kinematics.coordinates_from_table`: every independent
    coordinate of the model must have a column, otherwise the file is for another model and a
    HistactError names what is missing (and which columns are not the model's). Other columns
    are ignored, as OpenSim's tools ignore them (``arm26_motion.mot`` carries marker
    positions beside the coordinates); :func:`foreign_columns` lists them.
    """
    try:
        found = match_coordinate_columns(model, table.labels)
    except ValueError as exc:
        raise HistactError(source, str(exc)) from None
    missing = [
        c.name for i, c in enumerate(model.coordinates) if i not in found and not model.dependent[i]
    ]
    if missing:
        message = f"lacks coordinates of model {model.name!r}: {', '.join(missing)}"
        foreign = foreign_columns(model, table)
        if foreign:
            message += f"; has columns that are not its coordinates: {', '.join(foreign)}"
        raise HistactError(source, message + " (is the coordinates file for another model?)")
    return coordinates_from_table(model, table, source=source)


def foreign_columns(model: Model, table: TimeSeriesTable) -> list[str]:
    """Plain columns (no ``/``, not time) of ``table`` that are not coordinates of ``model``.
    State-path columns that are not coordinate values (``.../speed``, ``/forceset/...``) are
    not counted."""
    used = set(match_coordinate_columns(model, table.labels).values())
    return [
        label
        for j, label in enumerate(table.labels)
        if j not in used and "/" not in label and label.strip().lower() != "time"
    ]


def generalized_forces_for_trial(
    model: Model,
    coordinates: TimeSeriesTable,
    grf: TimeSeriesTable | None,
    loads: ExternalLoads | Literal["auto"] | None,
    *,
    lowpass_hz: float | None = None,
    time_range: tuple[float, float] | None = None,
    coordinates_source=None,
    grf_source=None,
    loads_source=None,
) -> InverseDynamicsResult:
    """OpenSim's InverseDynamicsTool on a trial.

    ``coordinates``: a .mot/.sto table for ``model`` (degrees converted as its header says;
    see :func:`coordinates_for_trial`). ``grf``: the table the ExternalLoads identifiers name
    (None: no external loads). ``loads``: an ExternalLoads, ``"auto"`` (build them from the
    plates, :func:`assign_plates_to_feet`) or None (needs ``grf`` None). ``lowpass_hz``: the
    tool's ``lowpass_cutoff_frequency_for_coordinates`` (None: no filter). ``time_range``:
    (start, end) s; the output holds the coordinate frames within it (the smoothing uses the
    whole trial, as OpenSim does). The ``*_source`` names go into error messages.
    ``lowpass_hz`` negative means no filter (OpenSim's -1); zero or not finite is an error.
    """
    if lowpass_hz is not None and not (lowpass_hz < 0 or 0 < lowpass_hz < np.inf):
        # OpenSim filters whenever the cut-off is >= 0; at 0 Hz its filter returns garbage.
        raise HistactError(
            None, f"low-pass cut-off {lowpass_hz} Hz: give a positive frequency (or none)"
        )
    if lowpass_hz is not None and lowpass_hz < 0:
        lowpass_hz = None  # OpenSim's "no filter" (-1)
    q_samples = coordinates_for_trial(model, coordinates, coordinates_source)
    time = np.asarray(coordinates.time, dtype=float)
    not_increasing = np.flatnonzero(np.diff(time) <= 0)
    if not_increasing.size:
        row = int(not_increasing[0]) + 1
        raise HistactError(
            coordinates_source,
            f"times must be strictly increasing: row {row + 1} of the data is at "
            f"{time[row]:.10g} s, row {row} at {time[row - 1]:.10g} s",
        )
    selected = np.ones(time.size, dtype=bool)
    if time_range is not None:
        start, end = (float(v) for v in time_range)
        if start > end:
            raise HistactError(None, f"time range {start:g}–{end:g} s: start is after end")
        selected = (time >= start - 1e-9) & (time <= end + 1e-9)
        if not selected.any():
            raise HistactError(
                coordinates_source,
                f"no frame within the time range {start:g}–{end:g} s (the file runs "
                f"{time[0]:g}–{time[-1]:g} s)",
            )
    try:
        motion = smooth_coordinates(
            time,
            q_samples,
            lowpass_hz=lowpass_hz,
            rotational=model.rotational,
            output_times=time[selected],
        )
    except ValueError as exc:
        raise HistactError(coordinates_source, str(exc)) from None

    wrenches = None
    assignment = None
    used_loads = None
    if grf is not None and loads is None:
        raise HistactError(
            grf_source, "ground reaction data given without ExternalLoads (pass loads='auto')"
        )
    if loads is not None:
        if grf is None:
            raise HistactError(loads_source, "ExternalLoads given without their data table")
        if isinstance(loads, str):
            if loads != "auto":
                raise ValueError(f"loads must be an ExternalLoads, 'auto' or None, not {loads!r}")
            assignment = assign_plates_to_feet(model, q_samples, time, grf, grf_source=grf_source)
            used_loads, load_table = assignment.loads, assignment.table
        elif any(force.applied_to_body == PLACEHOLDER_BODY for force in loads.forces):
            assignment = _assign_placeholders(model, q_samples, time, grf, loads, grf_source)
            used_loads, load_table = assignment.loads, assignment.table
        else:
            used_loads, load_table = loads, grf
        wrenches = external_body_wrenches(
            model,
            motion.q,
            used_loads,
            load_table,
            motion.time,
            loads_source=loads_source,
            grf_source=grf_source,
        )
    if assignment is not None:
        loads_parameter = "auto" if isinstance(loads, str) else "file, plates assigned to feet"
    else:
        loads_parameter = "file" if used_loads else "none"
    tau, transmitted = _newton_euler(model, motion.q, motion.qdot, motion.qddot, wrenches, None)
    roots = _floating_roots(model)
    labels = force_labels(model)
    residual = set(floating_base_coordinates(model))
    parameters = {
        "lowpass_hz": lowpass_hz,
        "time_range": None if time_range is None else [float(v) for v in time_range],
        "loads": loads_parameter,
        "gravity": [float(v) for v in model.gravity],
        "coordinates_motion": motion.parameters(),
        "load_interpolation": "natural cubic interpolating spline (OpenSim ExternalForce)",
        "model_forces_applied": "none (gravity and external loads only)",
    }
    return InverseDynamicsResult(
        time=motion.time.copy(),
        motion=motion,
        forces=tau,
        labels=labels,
        coordinate_names=model.coordinate_names,
        residual_labels=tuple(
            label for label, c in zip(labels, model.coordinate_names, strict=True) if c in residual
        ),
        residual_wrench=transmitted[roots].transpose(2, 0, 1),
        loads=used_loads,
        assignment=assignment,
        parameters=parameters,
    )


__all__ = [
    "InverseDynamicsResult",
    "PlateAssignment",
    "assign_plates_to_feet",
    "complete_motion",
    "coordinates_for_trial",
    "external_body_wrenches",
    "floating_base_coordinates",
    "floating_base_wrench",
    "force_labels",
    "generalized_forces_for_trial",
    "inverse_dynamics",
    "project_to_independent",
]
