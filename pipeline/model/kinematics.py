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
    # Rodrigues' R(θ) = a·aᵀ + (I − a·aᵀ)·cos θ + [a]×·sin θ, each part 3 × 3 × 1
    outer: np.ndarray | None = None
    rest: np.ndarray | None = None
    skew: np.ndarray | None = None

    def matrix(self, angle: np.ndarray) -> np.ndarray:
        """R(angle) for an array of angles: 3 × 3 × frames."""
        return self.outer + self.rest * np.cos(angle) + self.skew * np.sin(angle)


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
    coordinates: np.ndarray  # the coordinates that move the joint (indices into Q)


def _skew(axis: np.ndarray) -> np.ndarray:
    """[axis]×, the cross-product matrix: [axis]×·v = axis × v."""
    return np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])


def _axis_rotation(axis: np.ndarray, angle) -> np.ndarray:
    """Rotation by ``angle`` about the unit ``axis``: 3 × 3, or 3 × 3 × frames for an array of
    angles (frames last, see :func:`_mm`; :func:`histact.model.rotations.axis_angle`)."""
    return axis_angle(axis, angle, frames_last=True)


# Inside body_transforms the frame axis is last (3 × 3 × frames): products of many small
# matrices are then a few whole-array operations, several times faster than np.matmul on
# frames × 3 × 3 stacks. Each helper takes a 3 × 3 (constant) or 3 × 3 × frames operand.


_PRODUCTS = {  # (a.ndim, b.ndim) → einsum subscripts, frames last
    (2, 3): "ij,jkf->ikf",
    (3, 2): "ijf,jk->ikf",
    (3, 3): "ijf,jkf->ikf",
}
_MATRIX_VECTOR = {(3, 1): "ijf,j->if", (3, 2): "ijf,jf->if"}


# Up to this many frames one einsum call is fastest (its set-up, not the arithmetic, is the
# cost); beyond, three broadcast products summed are (einsum's generic loop is then slower).
_EINSUM_FRAMES = 64


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrix product a·b; either operand 3 × 3 or 3 × 3 × frames."""
    if a.ndim == 2 and b.ndim == 2:
        return a @ b
    if max(a.shape[-1] if a.ndim == 3 else 0, b.shape[-1] if b.ndim == 3 else 0) <= _EINSUM_FRAMES:
        return np.einsum(_PRODUCTS[a.ndim, b.ndim], a, b)
    if a.ndim == 2:
        a = a[:, :, None]
    if b.ndim == 2:
        b = b[:, :, None]
    return a[:, 0, None] * b[None, 0] + a[:, 1, None] * b[None, 1] + a[:, 2, None] * b[None, 2]


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Matrix-vector product: a 3 × 3 or 3 × 3 × frames, v 3 or 3 × frames."""
    if a.ndim == 2:
        return a @ v  # (3 × 3)·(3) or (3 × 3)·(3 × frames)
    if a.shape[-1] <= _EINSUM_FRAMES:
        return np.einsum(_MATRIX_VECTOR[a.ndim, v.ndim], a, v)
    if v.ndim == 1:
        v = v[:, None]
    return a[:, 0] * v[0] + a[:, 1] * v[1] + a[:, 2] * v[2]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of 3-vectors along the first axis (3 × ... each, broadcasting)."""
    a0, a1, a2 = a[0], a[1], a[2]
    b0, b1, b2 = b[0], b[1], b[2]
    out = np.empty((3, *np.broadcast_shapes(a0.shape, b0.shape)))
    np.subtract(a1 * b2, a2 * b1, out=out[0])
    np.subtract(a2 * b0, a0 * b2, out=out[1])
    np.subtract(a0 * b1, a1 * b0, out=out[2])
    return out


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
                unit = np.asarray(axis.axis, dtype=float)
                outer = np.outer(unit, unit)
                rotations.append(
                    _Rotation(
                        unit,
                        coordinate,
                        axis.function,
                        None,
                        outer=outer[:, :, None],
                        rest=(np.eye(3) - outer)[:, :, None],
                        skew=_skew(unit)[:, :, None],
                    )
                )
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
                coordinates=np.unique(
                    [s.coordinate for s in (*rotations, *translations) if s.coordinate >= 0]
                ).astype(int),
            )
        )
    return tuple(compiled)


@lru_cache(maxsize=32)
def _coordinate_masks(model: Model) -> np.ndarray:
    """bodies × coordinates: 1.0 where the coordinate moves a joint between ground and the body
    (so that it moves the body), else 0.0."""
    compiled = _compile(model)
    owner: dict[int, int] = {}
    for index, joint in enumerate(compiled):
        for coordinate in joint.coordinates:
            if owner.setdefault(int(coordinate), index) != index:  # pragma: no cover
                raise ValueError(f"coordinate {coordinate} moves two joints")
    mask = np.zeros((len(model.bodies), len(model.coordinates)))
    for joint in compiled:  # parents come before children (the loader orders the joints)
        mask[joint.child] = mask[joint.parent]
        mask[joint.child, joint.coordinates] = 1.0
    return mask


@lru_cache(maxsize=256)
def _joints_to(model: Model, bodies: tuple[int, ...]) -> tuple[int, ...]:
    """The joints (indices into the compiled joints) between ground and ``bodies``, in order."""
    compiled = _compile(model)
    by_child = {joint.child: index for index, joint in enumerate(compiled)}
    needed: set[int] = set()
    for body in bodies:
        while body in by_child and by_child[body] not in needed:
            needed.add(by_child[body])
            body = compiled[by_child[body]].parent
    return tuple(sorted(needed))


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


def _linear_parts(function: fn.Function) -> tuple[float, float] | None:
    """(slope, intercept) of a LinearFunction, or of MultiplierFunctions of one; else None."""
    scale = 1.0
    while isinstance(function, fn.MultiplierFunction):
        scale *= function.scale
        function = function.function
    if isinstance(function, fn.LinearFunction):
        return scale * function.slope, scale * function.intercept
    return None


@dataclass(frozen=True, eq=False)
class _Steps:
    """The coordinate-driven steps (rotation or translation axes) of some joints, in joint
    order, as arrays: their functions are evaluated together, the linear ones (most) in one
    operation."""

    coordinate: np.ndarray  # (S,) index into Q
    slope: np.ndarray  # (S,) of the linear ones (0 elsewhere)
    intercept: np.ndarray
    other: tuple[tuple[int, fn.Function], ...]  # (step, function) of the others
    joint: np.ndarray  # (S,) position of the step's joint among the plan's joints
    first: tuple[np.ndarray, tuple[int, ...]]  # the first step of each coordinate, the others

    @staticmethod
    def of(steps, joint_positions) -> _Steps:
        coordinate = np.array([step.coordinate for step in steps], dtype=int)
        slope, intercept, other = np.zeros(len(steps)), np.zeros(len(steps)), []
        for i, step in enumerate(steps):
            parts = _linear_parts(step.function)
            if parts is None:
                other.append((i, step.function))
            else:
                slope[i], intercept[i] = parts
        _, first = np.unique(coordinate, return_index=True)
        repeated = tuple(i for i in range(len(steps)) if i not in set(first.tolist()))
        return _Steps(
            coordinate,
            slope,
            intercept,
            tuple(other),
            np.asarray(joint_positions, dtype=int),
            (np.sort(first), repeated),
        )

    def add_to(self, target: np.ndarray, columns: np.ndarray) -> None:
        """target[:, coordinate of step s] += columns[:, s] for every step (3 × S × frames)."""
        first, repeated = self.first
        target[:, self.coordinate[first]] += columns[:, first]
        for step in repeated:
            target[:, self.coordinate[step]] += columns[:, step]

    def values(self, Qt: np.ndarray, rates: bool = False):
        """Each step's function of its coordinate, S × frames (Qt: coordinates × frames), and
        with ``rates`` also its derivative f′(q) (S × frames; None without)."""
        q = Qt[self.coordinate]
        values = self.slope[:, None] * q + self.intercept[:, None]
        slopes = np.repeat(self.slope[:, None], q.shape[1], axis=1) if rates else None
        for i, function in self.other:
            if rates:
                values[i], slopes[i] = fn.value_and_slope(function, q[i])
            else:
                values[i] = function(q[i])
        return values, slopes


@dataclass(frozen=True, eq=False)
class _Plan:
    """What :func:`_transforms_frames_last` evaluates for a set of joints (parents first):
    every coordinate-driven rotation axis of those joints (Rodrigues parts S × 3 × 3 × 1),
    each joint's sequence of rotations (a step index, or a fixed 3 × 3 matrix), and the
    coordinate-driven translation axes."""

    joints: tuple[int, ...]
    rotations: _Steps
    rodrigues: np.ndarray  # S × 3 × 3 × 3: a·aᵀ, I − a·aᵀ, [a]× (times 1, cos θ, sin θ)
    axes: np.ndarray  # S × 3: each rotation step's axis, in its own (rotated) frame
    sequences: tuple[tuple[int | np.ndarray, ...], ...]
    translations: _Steps
    translation_axes: np.ndarray  # T × 3
    translation_slices: tuple[slice, ...]  # each joint's translation steps
    coordinate_body: np.ndarray  # (coordinates,) child body of the coordinate's joint, or 0


@lru_cache(maxsize=64)
def _plan(model: Model, joints: tuple[int, ...]) -> _Plan:
    compiled = _compile(model)
    n_coordinates = len(model.coordinates)
    rotation_steps, rotation_joint, sequences = [], [], []
    translation_steps, translation_joint, slices = [], [], []
    coordinate_body = np.zeros(n_coordinates, dtype=int)
    for position, index in enumerate(joints):
        joint = compiled[index]
        sequence: list[int | np.ndarray] = []
        for step in joint.rotations:
            if step.fixed is not None:
                sequence.append(step.fixed)
            else:
                sequence.append(len(rotation_steps))
                rotation_steps.append(step)
                rotation_joint.append(position)
        sequences.append(tuple(sequence))
        first = len(translation_steps)
        translation_steps += joint.translations
        translation_joint += [position] * len(joint.translations)
        slices.append(slice(first, len(translation_steps)))
        coordinate_body[joint.coordinates] = joint.child

    rodrigues = np.array(
        [np.stack((step.outer, step.rest, step.skew), axis=-1)[:, :, 0] for step in rotation_steps]
    ).reshape(-1, 3, 3, 3)

    return _Plan(
        joints=joints,
        rotations=_Steps.of(rotation_steps, rotation_joint),
        rodrigues=rodrigues,
        axes=np.array([step.axis for step in rotation_steps]).reshape(-1, 3),
        sequences=tuple(sequences),
        translations=_Steps.of(translation_steps, translation_joint),
        translation_axes=np.array([step.axis for step in translation_steps]).reshape(-1, 3),
        translation_slices=tuple(slices),
        coordinate_body=coordinate_body,
    )


def _transforms_frames_last(model: Model, Q: np.ndarray, jacobians: bool, joints=None):
    """Body placements with frames as the last axis: R bodies × 3 × 3 × frames, p bodies × 3 ×
    frames, and with ``jacobians`` the coordinates' twists W, V (3 × coordinates × frames).

    Only the ``joints`` given (indices into the compiled joints, parents first; default all)
    are computed: the other bodies' entries are left unset.

    The twists: a coordinate q_k moves every body beyond its joint rigidly, with angular
    velocity W[:, k] and with the point of the body at the ground origin moving at V[:, k]
    (per unit rate of q_k), so a point x (in ground) of such a body moves at
    ``V[:, k] + W[:, k] × x``, and that body's angular velocity is W[:, k]. They are the same
    for every body beyond the joint (a twist taken about a fixed point does not change along
    a rigid chain), so they are computed once, at the coordinate's own joint: Simbody's
    FunctionBased mobilizer rates, ω = R_GF·(R1..R(i-1)·a_i)·dθi/dq for each rotation axis,
    the child origin's velocity from the rotations about the M origin and the translations,
    carried to the ground origin (V = v_child − ω × p_child). Every axis function of every
    joint is evaluated at once, and the twists of all the axes together after the joints.
    """
    frames = Q.shape[0]
    n_bodies = len(model.bodies)
    compiled = _compile(model)
    plan = _plan(model, tuple(range(len(compiled))) if joints is None else tuple(joints))
    Qt = Q.T
    R = np.empty((n_bodies, 3, 3, frames))
    p = np.empty((n_bodies, 3, frames))
    R[0] = np.eye(3)[:, :, None]
    p[0] = 0.0
    angles, rates = plan.rotations.values(Qt, jacobians)
    trigonometry = np.stack((np.ones_like(angles), np.cos(angles), np.sin(angles)), axis=1)
    matrices = np.einsum("sijt,stf->sijf", plan.rodrigues, trigonometry)  # S × 3 × 3 × frames
    shifts, slides = plan.translations.values(Qt, jacobians)
    n_joints = len(plan.joints)
    if jacobians:
        axes_in_f = np.empty((3, plan.axes.shape[0], frames))  # R1..R(i-1)·a_i of each step
        frame_rotations = np.empty((n_joints, 3, 3, frames))  # R_GF of each joint
        offsets = np.empty((n_joints, 3, frames))  # R_FM·(child origin in M) of each joint
    for position, index in enumerate(plan.joints):
        joint = compiled[index]
        parent, child = joint.parent, joint.child
        R_FM = None
        for item in plan.sequences[position]:
            if isinstance(item, np.ndarray):
                matrix = item
            else:
                matrix = matrices[item]
                if jacobians:
                    axis = plan.axes[item] if R_FM is None else _mv(R_FM, plan.axes[item])
                    axes_in_f[:, item] = axis.reshape(3, -1)
            R_FM = matrix if R_FM is None else _mm(R_FM, matrix)
        if R_FM is None:
            R_FM = np.eye(3)
        p_FM = joint.fixed_translation[:, None]
        own = plan.translation_slices[position]
        if own.stop > own.start:
            p_FM = p_FM + plan.translation_axes[own].T @ shifts[own]
        R_GF = _mm(R[parent], joint.parent_rotation)
        R[child] = _mm(_mm(R_GF, R_FM), joint.child_rotation_inverse)
        m_offset = _mv(R_FM, joint.child_origin_in_m).reshape(3, -1)
        p[child] = p[parent] + _mv(R_GF, p_FM + m_offset) + _mv(R[parent], joint.parent_translation)
        if jacobians:
            frame_rotations[position] = R_GF
            offsets[position] = m_offset
    if not jacobians:
        return R, p, None, None
    rotations, translations = plan.rotations, plan.translations
    joint_rotation = frame_rotations[rotations.joint]  # S × 3 × 3 × frames
    W = np.zeros((3, Q.shape[1], frames))
    V = np.zeros((3, Q.shape[1], frames))
    rotations.add_to(W, _rotate(joint_rotation, axes_in_f) * rates)
    lever = _cross(axes_in_f, offsets[rotations.joint].transpose(1, 0, 2))
    rotations.add_to(V, _rotate(joint_rotation, lever) * rates)
    if translations.coordinate.size:
        slide = _rotate(frame_rotations[translations.joint], plan.translation_axes.T[:, :, None])
        translations.add_to(V, slide * slides)
    # From each joint's child origin to the ground origin: V = v_child − ω × p_child.
    V -= _cross(W, p[plan.coordinate_body].transpose(1, 0, 2))
    return R, p, W, V


def _rotate(matrices: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """matrices (S × 3 × 3 × frames) times vectors (3 × S × frames, or × 1): 3 × S × frames."""
    m = matrices.transpose(1, 2, 0, 3)  # 3 × 3 × S × frames
    return m[:, 0] * vectors[0] + m[:, 1] * vectors[1] + m[:, 2] * vectors[2]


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
    R, p, W, V = _transforms_frames_last(model, Q, jacobians)
    R_f = np.ascontiguousarray(R.transpose(3, 0, 1, 2))
    p_f = np.ascontiguousarray(p.transpose(2, 0, 1))
    if not jacobians:
        return R_f, p_f
    # Body b moves with the twists of the coordinates between ground and b (module of
    # _transforms_frames_last): Jw = W, Jv = V + W × p_b.
    mask = _coordinate_masks(model)[:, None, :, None]  # bodies × 1 × coordinates × 1
    Jw = W[None] * mask
    lever = _cross(W[:, None], p.transpose(1, 0, 2)[:, :, None, :])  # 3 × bodies × coords × f
    Jv = (V[None] + lever.transpose(1, 0, 2, 3)) * mask
    return R_f, p_f, Jw.transpose(3, 0, 1, 2), Jv.transpose(3, 0, 1, 2)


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
    return np.ascontiguousarray(_stations(R, p, bodies, locations).transpose(2, 0, 1))


def _stations(R: np.ndarray, p: np.ndarray, bodies: np.ndarray, locations: np.ndarray):
    """Points fixed in bodies, frames last (points × 3 × frames), from frames-last R and p."""
    frames = R.shape[-1]
    positions = np.empty((bodies.size, 3, frames))
    for body in np.unique(bodies):
        # All points of one body at once: (points × 3) · (3 × 3·frames), one BLAS product.
        on_body = np.flatnonzero(bodies == body)
        rotation = R[body].transpose(1, 0, 2).reshape(3, 3 * frames)
        positions[on_body] = (locations[on_body] @ rotation).reshape(-1, 3, frames) + p[body]
    return positions


def marker_positions(model: Model, Q, transforms=None) -> np.ndarray:
    """The model's markers in ground for every frame: frames × markers × 3 (m)."""
    if not model.markers:
        frames = np.atleast_2d(np.asarray(Q, dtype=float)).shape[0]
        return np.zeros((frames, 0, 3))
    bodies = [marker.body for marker in model.markers]
    locations = np.array([marker.location_in_body for marker in model.markers])
    return station_positions(model, Q, bodies, locations, transforms)


def point_jacobians(model: Model, Q, bodies, locations, independent: bool = False, columns=None):
    """Positions and their derivatives for points fixed in bodies.

    Returns ``(positions, jacobian)``: frames × points × 3 and frames × points × 3 ×
    coordinates, ``jacobian[f, i, :, k] = d position_i / d q_k`` (analytic). With
    ``independent=True`` the derivative is with respect to the independent coordinates only
    (``model.independent_coordinate_names``), the couplers' dependent coordinates following
    them. ``columns`` (indices into those coordinates) keeps only their derivatives.

    Only the joints between ground and ``bodies`` are computed, and each column is the
    coordinate's twist at the point, ``V_k + W_k × x`` where the coordinate moves the point's
    body, else 0 (:func:`_transforms_frames_last`).
    """
    Q = complete_coordinates(model, Q)
    bodies = np.asarray(bodies, dtype=int).reshape(-1)
    locations = np.asarray(locations, dtype=float).reshape(-1, 3)
    joints = _joints_to(model, tuple(np.unique(bodies).tolist()))
    R, p, W, V = _transforms_frames_last(model, Q, True, joints)
    x = _stations(R, p, bodies, locations)  # points × 3 × frames
    mask = _coordinate_masks(model)[bodies]  # points × coordinates
    fold = independent and bool(model.couplers)
    if columns is not None and not fold:
        W, V, mask = W[:, columns], V[:, columns], mask[:, columns]
    frames, n_points, n_columns = Q.shape[0], bodies.size, W.shape[1]
    # Frames first, as the result is laid out: w, v frames × 1 × columns, x frames × points × 1.
    w = W.transpose(0, 2, 1)[:, :, None, :]
    v = V.transpose(0, 2, 1)[:, :, None, :]
    xs = x.transpose(1, 2, 0)[:, :, :, None]
    jacobian = np.empty((frames, n_points, 3, n_columns))
    jacobian[:, :, 0] = v[0] + w[1] * xs[2] - w[2] * xs[1]
    jacobian[:, :, 1] = v[1] + w[2] * xs[0] - w[0] * xs[2]
    jacobian[:, :, 2] = v[2] + w[0] * xs[1] - w[1] * xs[0]
    jacobian *= mask[None, :, None, :]
    positions = np.ascontiguousarray(x.transpose(2, 0, 1))
    if fold:
        chain = coupler_chain_jacobian(model, Q)
        if columns is not None:
            chain = chain[..., columns]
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
