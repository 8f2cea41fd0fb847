"""Forward kinematics of a :class:`~histact.model.model.Model` on whole trials.

Every function takes coordinate values ``Q`` shaped frames × coordinates (model order,
radians / metres) and works on all frames at once: the only Python loops run over joints and
their axes, never over frames.

The joint maths is Simbody's ``MobilizedBody::FunctionBased``, which OpenSim's CustomJoint
uses (and the equivalent fixed mobilizers for the other joint types; see
:class:`~histact.model.model.Joint`). For body ``b`` with parent ``p``::

    R_Gb = R_Gp · R_pF · R_FM(q) · R_cMᵀ
    p_Gb = p_Gp + R_Gp · (t_pF + R_pF · (p_FM(q) − R_FM(q) · R_cMᵀ · t_cM))

with ``R_FM = R(θ1, a1)·R(θ2, a2)·R(θ3, a3)`` and ``p_FM = s1·a4 + s2·a5 + s3·a6``, where
each θ or s is its TransformAxis function of its coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from histact.errors import HistactError
from histact.model import functions as fn
from histact.model.model import ROTATIONAL, Model
from histact.model.rotations import axis_angle
from histact.tables import MarkerTable, TimeSeriesTable


@dataclass(frozen=True, eq=False)
class _Rotation:
    axis: np.ndarray  # unit vector
    coordinate: int  # index into Q, or -1 for a constant angle
    function: fn.Function
    fixed: np.ndarray | None  # the 3×3 matrix when the angle is constant


@dataclass(frozen=True, eq=False)
class _Translation:
    axis: np.ndarray
    coordinate: int
    function: fn.Function


@dataclass(frozen=True, eq=False)
class _CompiledJoint:
    parent: int
    child: int
    parent_rotation: np.ndarray  # R_pF
    parent_translation: np.ndarray  # t_pF
    child_rotation_inverse: np.ndarray  # R_cMᵀ
    child_origin_in_m: np.ndarray  # −R_cMᵀ t_cM: the child body origin in M
    rotations: tuple[_Rotation, ...]
    translations: tuple[_Translation, ...]
    fixed_translation: np.ndarray


def _axis_rotation(axis: np.ndarray, angle) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis``: 3 × 3, or 3 × 3 × frames for an array of
    angles (frames last, see :func:`_mm`; :func:`histact.model.rotations.axis_angle`)."""
    return axis_angle(axis, angle, frames_last=True)


# Inside body_transforms the frame axis is last (3 × 3 × frames): products of many small
# matrices are then a few whole-array operations, several times faster than np.matmul on
# frames × 3 × 3 stacks. Each helper takes a 3 × 3 (constant) or 3 × 3 × frames operand.


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrix product a·b; either operand 3 × 3 or 3 × 3 × frames."""
    if a.ndim == 2 and b.ndim == 2:
        return a @ b
    if a.ndim == 2:
        a = a[:, :, None]
    if b.ndim == 2:
        b = b[:, :, None]
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product: a 3 × 3 or 3 × 3 × frames, v 3 or 3 × frames."""
    if a.ndim == 2:
        return a @ v  # (3 × 3)·(3) or (3 × 3)·(3 × frames)
    if v.ndim == 1:
        v = v[:, None]
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors along the first axis (3 × ... each, broadcasting)."""
    return np.stack(
        (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
    )


@lru_cache(maxsize=32)
def _compile(model: Model) -> tuple[_CompiledJoint, ...]:
    index = {name: i for i, name in enumerate(model.coordinate_names)}
    compiled = []
    for joint in model.joints:
        rotations = []
        for axis in joint.axes[:3]:
            coordinate = index[axis.coordinates[0]] if axis.coordinates else -1
            if coordinate < 0 or fn.is_constant(axis.function):
                angle = (
                    fn.constant_value(axis.function)
                    if coordinate >= 0
                    else float(axis.function(0.0))
                )
                if angle == 0.0:
                    continue
                rotations.append(
                    _Rotation(axis.axis, -1, axis.function, _axis_rotation(axis.axis, angle))
                )
            else:
                rotations.append(_Rotation(axis.axis, coordinate, axis.function, None))
        translations = []
        fixed_translation = np.zeros(3)
        for axis in joint.axes[3:]:
            coordinate = index[axis.coordinates[0]] if axis.coordinates else -1
            if coordinate < 0 or fn.is_constant(axis.function):
                fixed_translation += float(axis.function(0.0)) * axis.axis
            else:
                translations.append(_Translation(axis.axis, coordinate, axis.function))
        child_inverse = joint.child_rotation.T
        compiled.append(
            _CompiledJoint(
                parent=joint.parent_body,
                child=joint.child_body,
                parent_rotation=np.asarray(joint.parent_rotation),
                parent_translation=np.asarray(joint.parent_translation),
                child_rotation_inverse=child_inverse,
                child_origin_in_m=-child_inverse @ joint.child_translation,
                rotations=tuple(rotations),
                translations=tuple(translations),
                fixed_translation=fixed_translation,
            )
        )
    return tuple(compiled)


# ---------------------------------------------------------------------------------------------
# Coordinates
# ---------------------------------------------------------------------------------------------


def complete_coordinates(model: Model, Q) -> np.ndarray:
    """Full frames × coordinates values, with dependent coordinates from the couplers.

    ``Q`` is frames × ``len(model.coordinates)`` (a dependent coordinate's column may be NaN,
    which is then computed) or frames × ``len(model.independent_coordinate_names)`` (only the
    independent ones, in model order). A 1-D ``Q`` is one frame. A coupler sets
    ``q_dep = scale_factor · f(q_indep)`` (OpenSim ``CoordinateCouplerConstraint``); chains of
    couplers are followed in order.
    """
    values = np.atleast_2d(np.asarray(Q, dtype=float))
    n_all = len(model.coordinates)
    n_independent = len(model.independent_coordinate_names)
    if values.ndim != 2:
        raise ValueError(f"Q must be frames × coordinates, not shape {np.shape(Q)}")
    if values.shape[1] == n_all:
        full = values.copy()
    elif values.shape[1] == n_independent:
        full = np.full((values.shape[0], n_all), np.nan)
        full[:, ~model.dependent] = values
    else:
        raise ValueError(
            f"Q has {values.shape[1]} columns; the model has {n_all} coordinates "
            f"({n_independent} independent)"
        )
    if not model.couplers:
        return full
    pending = list(model.couplers)
    done = {c.name for c, dep in zip(model.coordinates, model.dependent, strict=True) if not dep}
    while pending:
        progressed = False
        for coupler in list(pending):
            if coupler.independent not in done:
                continue
            k = model.coordinate_index(coupler.dependent)
            source = full[:, model.coordinate_index(coupler.independent)]
            computed = coupler.scale_factor * coupler.function(source)
            full[:, k] = np.where(np.isnan(full[:, k]), computed, full[:, k])
            done.add(coupler.dependent)
            pending.remove(coupler)
            progressed = True
        if not progressed:  # pragma: no cover - the loader rejects coupler loops
            raise ValueError("coordinate couplers form a loop")
    return full


def coupler_chain_jacobian(model: Model, Q) -> np.ndarray:
    """d q_all / d q_independent: frames × coordinates × independent coordinates.

    Identity on the independent coordinates; a dependent coordinate's row is
    ``scale · f'(q_indep)`` times the row of its independent coordinate (chains multiply).
    """
    full = complete_coordinates(model, Q)
    frames, n_all = full.shape
    independent = np.flatnonzero(~model.dependent)
    chain = np.zeros((frames, n_all, independent.size))
    chain[:, independent, np.arange(independent.size)] = 1.0
    pending = list(model.couplers)
    done = {model.coordinate_names[i] for i in independent}
    while pending:
        for coupler in list(pending):
            if coupler.independent in done:
                i = model.coordinate_index(coupler.independent)
                k = model.coordinate_index(coupler.dependent)
                slope = coupler.scale_factor * coupler.function.derivative(full[:, i])
                chain[:, k, :] = slope[:, None] * chain[:, i, :]
                done.add(coupler.dependent)
                pending.remove(coupler)
    return chain


def match_coordinate_columns(model: Model, labels) -> dict[int, int]:
    """Which column holds which coordinate: {coordinate index: column index}.

    A column matches a coordinate by its name (``knee_angle_r``) or by its OpenSim 4 state
    path (``/jointset/knee_r/knee_angle_r/value``). Other columns (speeds, activations, ...)
    are left out. Two columns for the same coordinate are an error (ValueError).
    """
    by_key: dict[str, int] = {}
    for i, coordinate in enumerate(model.coordinates):
        by_key[coordinate.name] = i
        by_key[f"{coordinate.path}/value"] = i
    found: dict[int, int] = {}
    for column, label in enumerate(labels):
        i = by_key.get(str(label).strip())
        if i is None:
            continue
        if i in found:
            raise ValueError(
                f"coordinate {model.coordinate_names[i]} appears in two columns "
                f"({labels[found[i]]!r} and {label!r})"
            )
        found[i] = column
    return found


def coordinates_from_table(model: Model, table: TimeSeriesTable, source=None) -> np.ndarray:
    """Coordinate values (frames × coordinates, SI) from a .mot/.sto table.

    Rotational coordinates are converted from degrees when ``table.in_degrees`` (translational
    and coupled ones are not, as in OpenSim's ``convertDegreesToRadians``). A coordinate the
    table does not hold keeps its ``default_value`` (dependent ones are computed from their
    couplers). Raises :class:`~histact.errors.HistactError` (naming ``source``) when the table
    holds no coordinate of the model at all.
    """
    try:
        found = match_coordinate_columns(model, table.labels)
    except ValueError as exc:
        raise HistactError(source, str(exc)) from None
    if not found:
        raise HistactError(
            source,
            f"no column names a coordinate of model {model.name!r} (expected names such as "
            f"{', '.join(model.coordinate_names[:3])} or /jointset/<joint>/<coordinate>/value)",
        )
    frames = len(table.time)
    values = np.tile(model.default_values, (frames, 1))
    dependent_missing = []
    for i in range(len(model.coordinates)):
        if i in found:
            column = np.asarray(table.data[:, found[i]], dtype=float)
            if table.in_degrees and model.coordinates[i].motion_type == ROTATIONAL:
                column = np.deg2rad(column)
            values[:, i] = column
        elif model.dependent[i]:
            dependent_missing.append(i)
    values[:, dependent_missing] = np.nan
    return complete_coordinates(model, values)


# ---------------------------------------------------------------------------------------------
# Body and point kinematics
# ---------------------------------------------------------------------------------------------


def _joint_motion(joint: _CompiledJoint, Q: np.ndarray):
    """R_FM (3 × 3 [× frames]), p_FM (3 × frames), and for each rotation step the rotation
    accumulated before it (None for the first), for the Jacobians."""
    frames = Q.shape[0]
    rotation = None
    before = []
    for step in joint.rotations:
        before.append(rotation)
        if step.fixed is not None:
            matrix = step.fixed
        else:
            matrix = _axis_rotation(step.axis, step.function(Q[:, step.coordinate]))
        rotation = matrix if rotation is None else _mm(rotation, matrix)
    if rotation is None:
        rotation = np.eye(3)
    translation = np.repeat(joint.fixed_translation[:, None], frames, axis=1)
    for step in joint.translations:
        translation += step.axis[:, None] * step.function(Q[:, step.coordinate])
    return rotation, translation, before


def _transforms_frames_last(model: Model, Q: np.ndarray, jacobians: bool):
    """body_transforms with frames as the last axis: R bodies × 3 × 3 × frames, p bodies × 3 ×
    frames (and Jw, Jv bodies × 3 × coordinates × frames)."""
    frames, n_coordinates = Q.shape
    n_bodies = len(model.bodies)
    R = np.empty((n_bodies, 3, 3, frames))
    p = np.empty((n_bodies, 3, frames))
    R[0] = np.eye(3)[:, :, None]
    p[0] = 0.0
    Jw = Jv = None
    if jacobians:
        Jw = np.zeros((n_bodies, 3, n_coordinates, frames))
        Jv = np.zeros((n_bodies, 3, n_coordinates, frames))
    for joint in _compile(model):
        parent, child = joint.parent, joint.child
        R_FM, p_FM, before = _joint_motion(joint, Q)
        R_GF = _mm(R[parent], joint.parent_rotation)
        R[child] = _mm(_mm(R_GF, R_FM), joint.child_rotation_inverse)
        origin_in_f = p_FM + _mv(R_FM, joint.child_origin_in_m).reshape(3, -1)
        p[child] = p[parent] + _mv(R_GF, origin_in_f) + _mv(R[parent], joint.parent_translation)
        if not jacobians:
            continue
        # Forward-mode chain rule: the parent's motion carries the child, then this joint's
        # own axes add their rates (Simbody FunctionBased: ω_FM = Σ R1..R(i-1)·a_i · dθi/dq).
        lever = p[child] - p[parent]
        Jw[child] = Jw[parent]
        Jv[child] = Jv[parent] + _cross(Jw[parent], lever[:, None, :])
        m_offset = _mv(R_FM, joint.child_origin_in_m).reshape(3, -1)
        for step, rotation_before in zip(joint.rotations, before, strict=True):
            if step.coordinate < 0:
                continue
            axis_in_f = step.axis if rotation_before is None else _mv(rotation_before, step.axis)
            axis_in_f = np.broadcast_to(axis_in_f.reshape(3, -1), (3, frames))
            rate = step.function.derivative(Q[:, step.coordinate])
            Jw[child, :, step.coordinate] += _mv(R_GF, axis_in_f) * rate
            Jv[child, :, step.coordinate] += _mv(R_GF, _cross(axis_in_f, m_offset)) * rate
        for step in joint.translations:
            rate = step.function.derivative(Q[:, step.coordinate])
            Jv[child, :, step.coordinate] += _mv(R_GF, step.axis).reshape(3, -1) * rate
    return R, p, Jw, Jv


def body_transforms(model: Model, Q, jacobians: bool = False):
    """World placement of every body for every frame.

    Returns ``(R, p)``: ``R`` frames × bodies × 3 × 3 (body axes in ground) and ``p`` frames ×
    bodies × 3 (body origins in ground, m); index 0 is ground. With ``jacobians=True`` also
    ``(Jw, Jv)``, each frames × bodies × 3 × coordinates: the body's angular velocity and
    origin velocity in ground per unit rate of each coordinate, so that
    ``dR/dq_k = [Jw[..., k]]× R`` and ``dp/dq_k = Jv[..., k]`` (analytic, every coordinate
    treated as free; see :func:`coupler_chain_jacobian` to fold in couplers).
    """
    Q = complete_coordinates(model, Q)
    R, p, Jw, Jv = _transforms_frames_last(model, Q, jacobians)
    R = np.ascontiguousarray(R.transpose(3, 0, 1, 2))
    p = np.ascontiguousarray(p.transpose(2, 0, 1))
    if jacobians:
        return R, p, Jw.transpose(3, 0, 1, 2), Jv.transpose(3, 0, 1, 2)
    return R, p


def station_positions(model: Model, Q, bodies, locations, transforms=None) -> np.ndarray:
    """Points fixed in bodies, in ground: frames × points × 3.

    ``bodies`` (points,) are body indices, ``locations`` (points × 3) the points in body
    coordinates. Pass ``transforms=(R, p)`` from :func:`body_transforms` to reuse them.
    """
    bodies = np.asarray(bodies, dtype=int)
    locations = np.asarray(locations, dtype=float).reshape(-1, 3)
    if transforms is not None:
        R, p = transforms
        return p[:, bodies] + np.einsum("fpij,pj->fpi", R[:, bodies], locations)
    R, p, _, _ = _transforms_frames_last(model, complete_coordinates(model, Q), False)
    frames = R.shape[-1]
    positions = np.empty((bodies.size, 3, frames))
    for body in np.unique(bodies):
        # All points of one body at once: (points × 3) · (3 × 3·frames), one BLAS product.
        on_body = np.flatnonzero(bodies == body)
        rotation = R[body].transpose(1, 0, 2).reshape(3, 3 * frames)
        positions[on_body] = (locations[on_body] @ rotation).reshape(-1, 3, frames) + p[body]
    return np.ascontiguousarray(positions.transpose(2, 0, 1))


def marker_positions(model: Model, Q, transforms=None) -> np.ndarray:
    """The model's markers in ground for every frame: frames × markers × 3 (m)."""
    if not model.markers:
        frames = np.atleast_2d(np.asarray(Q, dtype=float)).shape[0]
        return np.zeros((frames, 0, 3))
    bodies = [marker.body for marker in model.markers]
    locations = np.array([marker.location_in_body for marker in model.markers])
    return station_positions(model, Q, bodies, locations, transforms)


def point_jacobians(model: Model, Q, bodies, locations, independent: bool = False):
    """Positions and their derivatives for points fixed in bodies.

    Returns ``(positions, jacobian)``: frames × points × 3 and frames × points × 3 ×
    coordinates, ``jacobian[f, i, :, k] = d position_i / d q_k`` (analytic). With
    ``independent=True`` the derivative is with respect to the independent coordinates only
    (``model.independent_coordinate_names``), the couplers' dependent coordinates following
    them.
    """
    R, p, Jw, Jv = body_transforms(model, Q, jacobians=True)
    bodies = np.asarray(bodies, dtype=int)
    locations = np.asarray(locations, dtype=float).reshape(-1, 3)
    positions = station_positions(model, Q, bodies, locations, (R, p))
    lever = positions - p[:, bodies]
    jacobian = Jv[:, bodies] + np.cross(Jw[:, bodies], lever[..., None], axisa=2, axisb=2, axisc=2)
    if independent:
        chain = coupler_chain_jacobian(model, Q)
        jacobian = np.einsum("fpik,fkj->fpij", jacobian, chain)
    return positions, jacobian


def marker_table(model: Model, Q, time) -> MarkerTable:
    """The model's markers along a motion as a :class:`~histact.tables.MarkerTable` (m).

    ``time`` (frames,) in s; the rate is (frames − 1) / duration (1 Hz for a single frame).
    """
    time = np.asarray(time, dtype=float)
    positions = marker_positions(model, Q)
    if positions.shape[0] != time.size:
        raise ValueError(f"{time.size} times for {positions.shape[0]} frames of coordinates")
    duration = time[-1] - time[0] if time.size > 1 else 0.0
    rate = (time.size - 1) / duration if duration > 0 else 1.0
    return MarkerTable(
        time=time,
        frame_numbers=np.arange(1, time.size + 1),
        labels=model.marker_names,
        positions=positions,
        rate=float(rate),
        source_units="m",
    )
