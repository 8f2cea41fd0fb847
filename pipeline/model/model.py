"""The compiled, immutable musculoskeletal model (the "model" of a Pinocchio-style split).

:func:`histact.model.osim.load_model` builds a :class:`Model` from an OpenSim 4.x ``.osim``
file; :mod:`histact.model.kinematics` computes with it on whole trials. Everything here is
plain data: frozen dataclasses whose arrays are read-only, in SI units (m, kg, rad, N).

Conventions the algorithms rely on:

* ``model.bodies[0]`` is **ground**; the other bodies follow in topological order (a parent
  always comes before its children). ``model.parents[i]`` is the parent body index of body
  ``i`` (-1 for ground).
* ``model.joints[k]`` moves body ``k + 1``: ``joints[k].child_body == k + 1``.
* ``model.coordinates`` is in OpenSim's model order (joints in file order, each joint's
  coordinates in the order its SpatialTransform uses them). Arrays of coordinate values are
  frames × ``len(model.coordinates)`` in that order, radians for rotational coordinates and
  metres for translational ones.
* Every point-like record (markers, path points) carries the name of the frame it is given in
  (``frame``, an OpenSim component path such as ``/bodyset/femur_r``), the body that frame is
  fixed to (``body``, an index into ``model.bodies``) and the frame's fixed placement in that
  body (``frame_rotation``, ``frame_translation``): a location ``r`` given in the frame is the
  point ``frame_rotation @ r + frame_translation`` in body coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from histact.model.functions import Function

ROTATIONAL = "rotational"
TRANSLATIONAL = "translational"
COUPLED = "coupled"


def _frozen_array(values, shape: tuple[int, ...] | None = None, dtype=float) -> np.ndarray:
    array = np.array(values, dtype=dtype)
    if shape is not None:
        array = array.reshape(shape)
    array.flags.writeable = False
    return array


IDENTITY3 = _frozen_array(np.eye(3))
ZERO3 = _frozen_array(np.zeros(3))


@dataclass(frozen=True, eq=False)
class Mesh:
    """Visual geometry kept only so that a written model still shows its bones in OpenSim.

    It never changes a computed number. ``frame`` is the component path of the frame it is
    attached to (a body or ground).
    """

    name: str
    frame: str
    mesh_file: str
    scale_factors: np.ndarray
    color: np.ndarray
    opacity: float = 1.0


@dataclass(frozen=True, eq=False)
class OffsetFrame:
    """An OpenSim ``PhysicalOffsetFrame``: a frame fixed to its parent frame.

    ``translation`` and ``orientation`` are the XML properties (the orientation is a body-fixed
    X-Y-Z rotation sequence, ``R = Rx(o0)·Ry(o1)·Rz(o2)``); ``parent`` is the absolute path of
    the parent frame and ``owner`` the path of the component that holds the frame in the file
    (a joint, a body, or ``/`` for the model). ``body``, ``rotation_in_body`` and
    ``translation_in_body`` are the frame resolved to the body it is fixed to.
    """

    name: str
    path: str
    owner: str
    parent: str
    translation: np.ndarray
    orientation: np.ndarray
    body: int
    rotation_in_body: np.ndarray
    translation_in_body: np.ndarray


@dataclass(frozen=True, eq=False)
class WrapObject:
    """A wrap surface fixed to a body (OpenSim ``WrapCylinder``, ``WrapSphere``,
    ``WrapEllipsoid``), as plain data; :mod:`histact.model.wrapping` does the geometry.

    ``translation`` and ``xyz_body_rotation`` place the surface in its body (the rotation is a
    body-fixed X-Y-Z sequence; ``rotation`` is that matrix, surface axes in body
    coordinates). ``quadrant`` is OpenSim's string (``all``, ``x``, ``-x``, ``y``, ...;
    ``Unassigned`` means all). ``radius`` is set for cylinders and spheres, ``length`` for
    cylinders, ``dimensions`` (three semi-axes) for ellipsoids; the others are ``None``.
    """

    kind: str
    name: str
    body: int
    translation: np.ndarray
    xyz_body_rotation: np.ndarray
    rotation: np.ndarray
    quadrant: str = "all"
    active: bool = True
    radius: float | None = None
    length: float | None = None
    dimensions: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Body:
    """A rigid body: ``mass`` (kg), ``mass_center`` (m, body frame) and ``inertia`` (3×3 about
    the mass centre, body axes; kg·m²). Ground is ``Body("ground", 0, ...)`` at index 0."""

    name: str
    mass: float
    mass_center: np.ndarray
    inertia: np.ndarray
    wrap_objects: tuple[WrapObject, ...] = ()
    meshes: tuple[Mesh, ...] = ()

    @property
    def path(self) -> str:
        return "/ground" if self.name == "ground" else f"/bodyset/{self.name}"


@dataclass(frozen=True, eq=False)
class TransformAxis:
    """One of a CustomJoint SpatialTransform's six axes.

    ``axis`` is the unit axis (in the joint's parent frame F for translations; for rotations,
    in the frame produced by the rotations before it), ``coordinates`` the names of the
    coordinates its function takes (zero or one here), ``function`` the displacement along or
    about the axis as a function of that coordinate (rad or m). ``axis_as_written`` is the
    file's vector before normalisation (written back unchanged).
    """

    name: str
    coordinates: tuple[str, ...]
    axis: np.ndarray
    function: Function
    axis_as_written: np.ndarray


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint: the child body moves relative to the parent as OpenSim/Simbody define it.

    ``parent_offset`` (R_pF, t_pF) places the joint's parent frame F in the parent body,
    ``child_offset`` (R_cM, t_cM) places the child frame M in the child body. The joint's
    motion X_FM(q) is given by ``axes``, six :class:`TransformAxis` in SpatialTransform order
    (``rotation1..3``, ``translation1..3``): ``R_FM = R(θ1, a1)·R(θ2, a2)·R(θ3, a3)`` (each
    rotation about its axis, body-fixed, successively), ``p_FM = s1·a4 + s2·a5 + s3·a6`` in F
    (Simbody ``MobilizedBody::FunctionBased``). For the other joint types ``axes`` is the
    equivalent transform: PinJoint ``Rz(q)``; SliderJoint ``x·q``; UniversalJoint
    ``Rx(q0)·Ry(q1)``; GimbalJoint and BallJoint ``Rx(q0)·Ry(q1)·Rz(q2)``; PlanarJoint
    ``Rz(q0)``, ``(q1, q2, 0)``; FreeJoint ``Rx·Ry·Rz`` then ``(q3, q4, q5)``; WeldJoint none.
    ``kind`` keeps the OpenSim class for writing the file back.
    """

    name: str
    kind: str
    parent_frame: str
    child_frame: str
    parent_body: int
    child_body: int
    parent_rotation: np.ndarray
    parent_translation: np.ndarray
    child_rotation: np.ndarray
    child_translation: np.ndarray
    coordinates: tuple[str, ...]
    axes: tuple[TransformAxis, ...]

    @property
    def path(self) -> str:
        return f"/jointset/{self.name}"


@dataclass(frozen=True)
class Coordinate:
    """A generalised coordinate (OpenSim ``Coordinate``).

    ``motion_type`` is ``rotational`` (rad), ``translational`` (m) or ``coupled`` (OpenSim's
    rule in ``CustomJoint::constructCoordinates``; a coupled coordinate is left as written when
    a .mot file says ``inDegrees=yes``, as OpenSim does). ``range`` is (min, max) in the same
    units; ``clamped`` and ``locked`` are kept as data (kinematics uses the values it is given).
    """

    name: str
    joint: str
    motion_type: str
    default_value: float = 0.0
    default_speed_value: float = 0.0
    range: tuple[float, float] = (-10.0, 10.0)
    clamped: bool = False
    locked: bool = False
    prescribed: bool = False
    is_free_to_satisfy_constraints: bool = False

    @property
    def path(self) -> str:
        return f"/jointset/{self.joint}/{self.name}"


@dataclass(frozen=True)
class CoordinateCoupler:
    """An OpenSim ``CoordinateCouplerConstraint``:
    ``q[dependent] = scale_factor · function(q[independent])``."""

    name: str
    dependent: str
    independent: str
    function: Function
    scale_factor: float = 1.0


@dataclass(frozen=True, eq=False)
class LoopConstraint:
    """A constraint that closes a kinematic loop: OpenSim ``PointConstraint`` (``kind``; a
    point of ``frame1`` held on a point of ``frame2``, Simbody ``Constraint::Ball``) or
    ``WeldConstraint`` (``frame1`` held on ``frame2``, Simbody ``Constraint::Weld``).

    ``location1``/``location2`` are the points in their frames as written (the frame origins
    for a weld); ``body1``/``body2`` the bodies the frames are fixed to, ``point1``/``point2``
    those points in body coordinates. The loaded pose is not assembled: kinematics uses the
    coordinate values it is given, and :mod:`histact.model.paths` uses the constraint, as
    OpenSim's ``MomentArmSolver`` does, to couple the coordinate speeds of a moment arm.
    """

    name: str
    kind: str
    frame1: str
    frame2: str
    location1: np.ndarray
    location2: np.ndarray
    body1: int
    body2: int
    point1: np.ndarray
    point2: np.ndarray


@dataclass(frozen=True, eq=False)
class Marker:
    """A model marker: ``location`` in ``frame``; see the module docstring for the frame
    fields. ``location_in_body`` is the same point in body coordinates."""

    name: str
    frame: str
    location: np.ndarray
    body: int
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    location_in_body: np.ndarray
    fixed: bool = False


@dataclass(frozen=True, eq=False)
class PathPoint:
    """A fixed via point (OpenSim ``PathPoint``): ``location`` (m) in ``frame``."""

    name: str
    frame: str
    location: np.ndarray
    body: int
    frame_rotation: np.ndarray
    frame_translation: np.ndarray


@dataclass(frozen=True, eq=False)
class ConditionalPathPoint:
    """OpenSim ``ConditionalPathPoint``: a :class:`PathPoint` that belongs to the path only
    while ``coordinate`` lies within ``range`` (min, max), as OpenSim's
    ``ConditionalPathPoint::isActive`` decides."""

    name: str
    frame: str
    location: np.ndarray
    body: int
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    coordinate: str
    range: tuple[float, float]


@dataclass(frozen=True, eq=False)
class MovingPathPoint:
    """OpenSim ``MovingPathPoint``: its location in ``frame`` is
    ``(x_location(q_x), y_location(q_y), z_location(q_z))``, each a function of the named
    coordinate (usually the same one)."""

    name: str
    frame: str
    body: int
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    x_coordinate: str
    y_coordinate: str
    z_coordinate: str
    x_location: Function
    y_location: Function
    z_location: Function


AnyPathPoint = PathPoint | ConditionalPathPoint | MovingPathPoint


@dataclass(frozen=True)
class PathWrap:
    """A GeometryPath's use of a wrap object, by name (OpenSim ``PathWrap``).

    ``method`` is ``hybrid``, ``midpoint`` or ``axial`` (ellipsoids); ``range`` is the pair of
    1-based path-point indices the wrap applies between, ``(-1, -1)`` for the whole path.
    """

    name: str
    wrap_object: str
    method: str = "hybrid"
    range: tuple[int, int] = (-1, -1)


@dataclass(frozen=True)
class GeometryPath:
    """A muscle's path: its points from origin to insertion and the wraps it may touch."""

    points: tuple[AnyPathPoint, ...]
    wraps: tuple[PathWrap, ...] = ()


@dataclass(frozen=True)
class Thelen2003Parameters:
    """The properties of an OpenSim ``Thelen2003Muscle`` beyond the common ones; defaults are
    OpenSim 4.6's (``maximum_pennation_angle`` = acos(0.1))."""

    FmaxTendonStrain: float = 0.04
    FmaxMuscleStrain: float = 0.6
    KshapeActive: float = 0.45
    KshapePassive: float = 5.0
    Af: float = 0.25
    Flen: float = 1.4
    fv_linear_extrap_threshold: float = 0.95
    maximum_pennation_angle: float = 1.4706289056333368
    activation_time_constant: float = 0.015
    deactivation_time_constant: float = 0.05
    minimum_activation: float = 0.01
    default_activation: float = 0.05
    default_fiber_length: float = 0.1


@dataclass(frozen=True)
class ActiveForceLengthCurve:
    """Millard2012 ``ActiveForceLengthCurve`` properties (OpenSim 4.6 defaults)."""

    min_norm_active_fiber_length: float = 0.4441
    transition_norm_fiber_length: float = 0.73
    max_norm_active_fiber_length: float = 1.8123
    shallow_ascending_slope: float = 0.8616
    minimum_value: float = 0.1


@dataclass(frozen=True)
class ForceVelocityCurve:
    """Millard2012 ``ForceVelocityCurve`` properties (OpenSim 4.6 defaults)."""

    concentric_slope_at_vmax: float = 0.0
    concentric_slope_near_vmax: float = 0.25
    isometric_slope: float = 5.0
    eccentric_slope_at_vmax: float = 0.0
    eccentric_slope_near_vmax: float = 0.15
    max_eccentric_velocity_force_multiplier: float = 1.4
    concentric_curviness: float = 0.6
    eccentric_curviness: float = 0.9


@dataclass(frozen=True)
class FiberForceLengthCurve:
    """Millard2012 ``FiberForceLengthCurve``. ``None`` means the file leaves the optional
    property out and OpenSim derives it from the strains (``FiberForceLengthCurve``)."""

    strain_at_zero_force: float = 0.0
    strain_at_one_norm_force: float = 0.7
    stiffness_at_low_force: float | None = None
    stiffness_at_one_norm_force: float | None = None
    curviness: float | None = None


@dataclass(frozen=True)
class TendonForceLengthCurve:
    """Millard2012 ``TendonForceLengthCurve``. ``None`` as in :class:`FiberForceLengthCurve`."""

    strain_at_one_norm_force: float = 0.049
    stiffness_at_one_norm_force: float | None = None
    norm_force_at_toe_end: float | None = None
    curviness: float | None = None


@dataclass(frozen=True)
class Millard2012Parameters:
    """The properties of an OpenSim ``Millard2012EquilibriumMuscle`` beyond the common ones."""

    fiber_damping: float = 0.1
    default_activation: float = 0.05
    default_fiber_length: float = 0.1
    activation_time_constant: float = 0.01
    deactivation_time_constant: float = 0.04
    minimum_activation: float = 0.01
    maximum_pennation_angle: float = 1.4706289056333368
    active_force_length_curve: ActiveForceLengthCurve = field(
        default_factory=ActiveForceLengthCurve
    )
    force_velocity_curve: ForceVelocityCurve = field(default_factory=ForceVelocityCurve)
    fiber_force_length_curve: FiberForceLengthCurve = field(default_factory=FiberForceLengthCurve)
    tendon_force_length_curve: TendonForceLengthCurve = field(
        default_factory=TendonForceLengthCurve
    )


@dataclass(frozen=True)
class DeGrooteFregly2016Parameters:
    """The properties of an OpenSim ``DeGrooteFregly2016Muscle`` beyond the common ones."""

    activation_time_constant: float = 0.015
    deactivation_time_constant: float = 0.06
    default_activation: float = 0.5
    default_normalized_tendon_force: float = 0.5
    active_force_width_scale: float = 1.0
    fiber_damping: float = 0.0
    passive_fiber_strain_at_one_norm_force: float = 0.6
    tendon_strain_at_one_norm_force: float = 0.049
    ignore_passive_fiber_force: bool = False
    tendon_compliance_dynamics_mode: str = "explicit"
    activation_dynamics_smoothing: float = 0.1


@dataclass(frozen=True)
class Schutte1993Parameters:
    """The properties of an OpenSim ``Schutte1993Muscle_Deprecated`` (an
    ``ActivationFiberLengthMuscle_Deprecated``) beyond the common ones: its activation and
    damping constants and its four curves as written (``None``: left out of the file, OpenSim's
    built-in default curve). Kept so that the model reads and writes back; histact computes the
    paths of such muscles but not their forces (see :mod:`histact.algorithms.muscle_force`)."""

    time_scale: float = 0.1
    activation1: float = 7.6671
    activation2: float = 1.459854
    damping: float = 0.1
    tendon_force_length_curve: Function | None = None
    active_force_length_curve: Function | None = None
    passive_force_length_curve: Function | None = None
    force_velocity_curve: Function | None = None


MuscleParameters = (
    Thelen2003Parameters
    | Millard2012Parameters
    | DeGrooteFregly2016Parameters
    | Schutte1993Parameters
)

MUSCLE_PARAMETER_TYPES: dict[str, type] = {
    "Thelen2003Muscle": Thelen2003Parameters,
    "Millard2012EquilibriumMuscle": Millard2012Parameters,
    "DeGrooteFregly2016Muscle": DeGrooteFregly2016Parameters,
    "Schutte1993Muscle_Deprecated": Schutte1993Parameters,
}


@dataclass(frozen=True)
class Muscle:
    """A muscle-tendon unit: the properties every OpenSim muscle has, its path, and the
    model-specific ``parameters`` (a dataclass chosen by ``kind``, the OpenSim class name).

    Defaults are OpenSim 4.6's for a property the file leaves out (``min_control`` is 0 for
    DeGrooteFregly2016Muscle, 0.01 for the other two).
    """

    name: str
    kind: str
    path: GeometryPath
    max_isometric_force: float = 1000.0
    optimal_fiber_length: float = 0.1
    tendon_slack_length: float = 0.2
    pennation_angle_at_optimal: float = 0.0
    max_contraction_velocity: float = 10.0
    parameters: MuscleParameters = field(default_factory=Thelen2003Parameters)
    applies_force: bool = True
    optimal_force: float = 1.0
    min_control: float = 0.01
    max_control: float = 1.0
    ignore_tendon_compliance: bool = False
    ignore_activation_dynamics: bool = False


@dataclass(frozen=True)
class CoordinateActuator:
    """An OpenSim ``CoordinateActuator``: generalised force ``optimal_force · control`` on
    ``coordinate``."""

    name: str
    coordinate: str
    optimal_force: float = 1.0
    min_control: float = -np.inf
    max_control: float = np.inf
    applies_force: bool = True


@dataclass(frozen=True)
class FrameInBody:
    """A frame resolved to its body: ``rotation`` and ``translation`` of the frame in body
    coordinates."""

    body: int
    rotation: np.ndarray
    translation: np.ndarray


@dataclass(frozen=True, eq=False)
class Model:
    """An immutable OpenSim model, compiled once. See the module docstring for the order and
    unit conventions. ``ignored`` lists, one line each, what the loader left out because it
    cannot change a result (visual geometry, empty or harmless sets), so that ``histact model
    info`` can say so.
    """

    name: str
    bodies: tuple[Body, ...]
    parents: np.ndarray
    joints: tuple[Joint, ...]
    coordinates: tuple[Coordinate, ...]
    couplers: tuple[CoordinateCoupler, ...] = ()
    constraints: tuple[LoopConstraint, ...] = ()
    markers: tuple[Marker, ...] = ()
    muscles: tuple[Muscle, ...] = ()
    actuators: tuple[CoordinateActuator, ...] = ()
    frames: tuple[OffsetFrame, ...] = ()
    gravity: np.ndarray = field(default_factory=lambda: _frozen_array([0.0, -9.80665, 0.0]))
    credits: str = ""
    publications: str = ""
    length_units: str = "meters"
    force_units: str = "N"
    source: str = ""
    source_version: int = 0
    ignored: tuple[str, ...] = ()

    # -- names and indices ------------------------------------------------------------------
    @cached_property
    def body_names(self) -> tuple[str, ...]:
        return tuple(body.name for body in self.bodies)

    @cached_property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(coordinate.name for coordinate in self.coordinates)

    @cached_property
    def marker_names(self) -> tuple[str, ...]:
        return tuple(marker.name for marker in self.markers)

    @cached_property
    def muscle_names(self) -> tuple[str, ...]:
        return tuple(muscle.name for muscle in self.muscles)

    @cached_property
    def _body_index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.body_names)}

    @cached_property
    def _coordinate_index(self) -> dict[str, int]:
        return {name: i for i, name in enumerate(self.coordinate_names)}

    def body_index(self, name: str) -> int:
        """Index of a body by name (``ground`` is 0)."""
        return self._body_index[name]

    def coordinate_index(self, name: str) -> int:
        """Index of a coordinate by name, in model order."""
        return self._coordinate_index[name]

    def coordinate(self, name: str) -> Coordinate:
        return self.coordinates[self._coordinate_index[name]]

    @cached_property
    def rotational(self) -> np.ndarray:
        """Boolean mask over coordinates: True where the motion type is rotational."""
        return _frozen_array([c.motion_type == ROTATIONAL for c in self.coordinates], dtype=bool)

    @cached_property
    def dependent(self) -> np.ndarray:
        """Boolean mask over coordinates: True where a coupler constraint sets the value."""
        names = {coupler.dependent for coupler in self.couplers}
        return _frozen_array([c.name in names for c in self.coordinates], dtype=bool)

    @cached_property
    def independent_coordinate_names(self) -> tuple[str, ...]:
        return tuple(
            c.name for c, dep in zip(self.coordinates, self.dependent, strict=True) if not dep
        )

    @cached_property
    def default_values(self) -> np.ndarray:
        """Every coordinate's ``default_value``, in model order."""
        return _frozen_array([c.default_value for c in self.coordinates])

    @cached_property
    def ranges(self) -> np.ndarray:
        """coordinates × 2 array of (min, max)."""
        return _frozen_array([c.range for c in self.coordinates]).reshape(-1, 2)

    @cached_property
    def _frames(self) -> dict[str, FrameInBody]:
        placed = {body.path: FrameInBody(i, IDENTITY3, ZERO3) for i, body in enumerate(self.bodies)}
        for frame in self.frames:
            placed[frame.path] = FrameInBody(
                frame.body, frame.rotation_in_body, frame.translation_in_body
            )
        return placed

    def frame(self, path: str) -> FrameInBody:
        """A frame (``/ground``, ``/bodyset/<body>`` or an offset frame's path) in its body."""
        return self._frames[path]
