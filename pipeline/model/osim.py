"""Read and write OpenSim ``.osim`` model files.

:func:`load_model` reads an ``OpenSimDocument`` with ``Version >= 40000`` (OpenSim 4.0 and
later; OpenSim 4.6 writes 40600), or an OpenSim 3.x one (``Version >= 30000``), which it first
upgrades as OpenSim 4.6 does on load (:mod:`histact.model.upgrade`), into an immutable
:class:`~histact.model.model.Model`. The XML goes through :mod:`histact.io.opensim_xml` (element
names with ``::`` kept, every property read as OpenSim's property of its type reads it, a
``<defaults>`` block applied as OpenSim applies it). :func:`write_osim` writes a model back in
the OpenSim 4.6 layout, so that OpenSim loads it and places every body and marker where this
package does.

What the reader supports (anything else that could change a result is a
:class:`~histact.errors.HistactError` naming the element):

* ``Ground``, ``Body`` (mass, mass centre, inertia), ``PhysicalOffsetFrame`` (owned by joints,
  constraints, bodies, ground or the model);
* joints ``CustomJoint`` (SpatialTransform with six TransformAxis), ``PinJoint``,
  ``SliderJoint``, ``UniversalJoint``, ``GimbalJoint``, ``BallJoint``, ``PlanarJoint``,
  ``FreeJoint``, ``WeldJoint``; ``Coordinate`` (default, range, clamped, locked);
* functions ``Constant``, ``LinearFunction``, ``PolynomialFunction``, ``SimmSpline``,
  ``NaturalCubicSpline`` (read by OpenSim 4 as a SimmSpline), ``MultiplierFunction``,
  ``PiecewiseLinearFunction``;
* ``CoordinateCouplerConstraint`` with one independent coordinate; ``PointConstraint`` and
  ``WeldConstraint`` (:class:`~histact.model.model.LoopConstraint`: they couple the
  coordinates of moment arms, as OpenSim's MomentArmSolver does; poses are not assembled);
* ``Marker``; muscles ``Thelen2003Muscle``, ``Millard2012EquilibriumMuscle``,
  ``DeGrooteFregly2016Muscle`` and ``Schutte1993Muscle_Deprecated`` (its path and properties;
  its forces are refused by :mod:`histact.algorithms.muscle_force`) with their
  ``GeometryPath`` (``PathPoint``, ``ConditionalPathPoint``, ``MovingPathPoint``,
  ``PathWrap``); ``CoordinateActuator``;
* wrap objects ``WrapCylinder``, ``WrapSphere``, ``WrapEllipsoid`` (others are an error only if
  a path uses them).

Listed in ``Model.ignored`` and left out: visual geometry (``FrameGeometry``, ``Appearance``,
and ``attached_geometry`` other than ``Mesh``, which is kept for writing), object groups, model
credits, disabled forces and constraints, the contents of ``ControllerSet``, ``ProbeSet`` and
``ContactGeometrySet`` (a warning says so when they are not empty), and the forces that are
neither muscles nor actuators (:data:`PASSIVE_FORCES`: contact forces, springs and ligaments,
expression-based forces, prescribed forces), which change no kinematics or path and which the
static optimization here does not include (OpenSim's adds them to the dynamics).
"""

from __future__ import annotations

import itertools
import math
import os
import posixpath
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.atomic import atomic_write
from histact.io.opensim_xml import REQUIRED, Document, apply_defaults, parse_file, parse_string
from histact.model import functions as fn
from histact.model import upgrade
from histact.model.model import (
    COUPLED,
    IDENTITY3,
    MUSCLE_PARAMETER_TYPES,
    ROTATIONAL,
    TRANSLATIONAL,
    ZERO3,
    ActiveForceLengthCurve,
    Body,
    ConditionalPathPoint,
    Coordinate,
    CoordinateActuator,
    CoordinateCoupler,
    FiberForceLengthCurve,
    ForceVelocityCurve,
    GeometryPath,
    Joint,
    LoopConstraint,
    Marker,
    Mesh,
    Model,
    MovingPathPoint,
    Muscle,
    OffsetFrame,
    PathPoint,
    PathWrap,
    TendonForceLengthCurve,
    TransformAxis,
    WrapObject,
    _frozen_array,
)
from histact.model.rotations import body_fixed_xyz

MINIMUM_VERSION = upgrade.OPENSIM3_VERSION
WRITTEN_VERSION = 40600

SUPPORTED_JOINTS = (
    "CustomJoint",
    "PinJoint",
    "SliderJoint",
    "UniversalJoint",
    "GimbalJoint",
    "BallJoint",
    "PlanarJoint",
    "FreeJoint",
    "WeldJoint",
)
SUPPORTED_WRAPS = ("WrapCylinder", "WrapSphere", "WrapEllipsoid")
VISUAL_ELEMENTS = {"FrameGeometry", "Appearance", "attached_geometry", "groups", "ObjectGroup"}
# Joint types other than CustomJoint: the number of coordinates, and their motion types.
FIXED_JOINT_MOTION = {
    "PinJoint": (ROTATIONAL,),
    "SliderJoint": (TRANSLATIONAL,),
    "UniversalJoint": (ROTATIONAL, ROTATIONAL),
    "GimbalJoint": (ROTATIONAL,) * 3,
    "BallJoint": (ROTATIONAL,) * 3,
    "PlanarJoint": (ROTATIONAL, TRANSLATIONAL, TRANSLATIONAL),
    "FreeJoint": (ROTATIONAL,) * 3 + (TRANSLATIONAL,) * 3,
    "WeldJoint": (),
}


# =============================================================================================
# Small parsing helpers
# =============================================================================================


class _Reader:
    """Parsing context: the document (typed reads, error messages naming the file and the
    element path) and what was left out."""

    def __init__(self, document: Document | str):
        if isinstance(document, str):
            document = Document(ET.Element("OpenSimDocument"), document)
        self.document = document
        self.path = document.source
        self.ignored: list[str] = []

    def error(self, message: str, element: ET.Element | None = None) -> HistactError:
        if element is not None:
            return self.document.error(element, message)
        return HistactError(self.path, message)

    def ignore(self, note: str, warn: bool = False) -> None:
        if note not in self.ignored:
            self.ignored.append(note)
            if warn:
                warnings.warn(f"{self.path}: {note}", stacklevel=3)

    def text(self, element: ET.Element, tag: str, default: str | None = None) -> str:
        return self.document.text(element, tag, REQUIRED if default is None else default)

    def floats(self, element: ET.Element, tag: str, count: int | None = None, default=None):
        values = self.document.doubles(
            element, tag, count, REQUIRED if default is None else default
        )
        return np.array(values, dtype=float)

    def number(self, element: ET.Element, tag: str, default: float | None = None) -> float:
        return self.document.double(element, tag, REQUIRED if default is None else default)

    def flag(self, element: ET.Element, tag: str, default: bool) -> bool:
        return self.document.boolean(element, tag, default)


def _describe(element: ET.Element) -> str:
    name = element.get("name")
    return f"<{element.tag} name={name!r}>" if name is not None else f"<{element.tag}>"


_objects = Document.objects


def rotation_body_xyz(angles) -> np.ndarray:
    """Body-fixed X-Y-Z rotation (:func:`histact.model.rotations.body_fixed_xyz`), used by
    OpenSim for frame ``orientation`` and wrap-object ``xyz_body_rotation``."""
    return body_fixed_xyz(angles)


# =============================================================================================
# Functions
# =============================================================================================


# OpenSim function classes this reader does not evaluate: found, they are a named error.
UNSUPPORTED_FUNCTIONS = {"GCVSpline", "StepFunction", "Sine", "PiecewiseConstantFunction"}


def _function_element(container: ET.Element) -> ET.Element | None:
    """The function element inside ``container`` (a TransformAxis, a ``<function>``, ...)."""
    for child in container:
        tag = child.tag
        if tag in fn.FUNCTION_KINDS or tag in UNSUPPORTED_FUNCTIONS or tag.endswith("Function"):
            return child
    return None


def parse_function(reader: _Reader, element: ET.Element) -> fn.Function:
    """One OpenSim function element to a :mod:`histact.model.functions` object."""
    kind = fn.FUNCTION_KINDS.get(element.tag)
    if kind is None:
        raise reader.error(
            f"unsupported function <{element.tag}> (supported: "
            f"{', '.join(sorted(fn.FUNCTION_KINDS))})"
        )
    if kind == "Constant":
        return fn.Constant(reader.number(element, "value", 0.0))
    if kind == "LinearFunction":
        coefficients = reader.floats(element, "coefficients", default=[1.0, 0.0])
        if coefficients.size != 2:
            raise reader.error(f"{_describe(element)} needs two coefficients (slope intercept)")
        return fn.LinearFunction(float(coefficients[0]), float(coefficients[1]))
    if kind == "PolynomialFunction":
        coefficients = reader.floats(element, "coefficients", default=[])
        return fn.PolynomialFunction(tuple(float(v) for v in coefficients))
    if kind in ("SimmSpline", "PiecewiseLinearFunction"):
        x = reader.document.doubles(element, "x")
        y = reader.document.doubles(element, "y")
        if len(x) != len(y) or len(x) < 2:
            raise reader.error(f"{_describe(element)} needs two or more x and y values")
        if any(b - a < 0 for a, b in itertools.pairwise(x)):
            raise reader.error(f"{_describe(element)}: x values must increase")
        cls = fn.SimmSpline if kind == "SimmSpline" else fn.PiecewiseLinearFunction
        return cls(tuple(x), tuple(y))
    # MultiplierFunction
    holder = element.find("function")
    inner = None if holder is None else _function_element(holder)
    if inner is None:
        raise reader.error(f"{_describe(element)} has no inner <function>")
    return fn.MultiplierFunction(
        parse_function(reader, inner), reader.number(element, "scale", 1.0)
    )


def _named_function(reader: _Reader, element: ET.Element, name: str) -> fn.Function | None:
    """A function given either as ``<name><Kind>…</Kind></name>`` or ``<Kind name="name">``."""
    holder = element.find(name)
    if holder is not None:
        inner = _function_element(holder)
        return None if inner is None else parse_function(reader, inner)
    for child in element:
        if child.get("name") == name and child.tag in fn.FUNCTION_KINDS:
            return parse_function(reader, child)
    return None


# =============================================================================================
# Component paths and frames
# =============================================================================================


@dataclass
class _FrameDef:
    name: str
    path: str
    owner: str
    parent: str  # as written (resolved later)
    translation: np.ndarray
    orientation: np.ndarray


def _join(owner: str, relative: str) -> str:
    """Resolve an OpenSim component path written relative to the component ``owner``."""
    if relative.startswith("/"):
        return posixpath.normpath(relative)
    return posixpath.normpath(posixpath.join(owner, relative))


class _Frames:
    """Every frame in the file by absolute path, resolved to (body path, R, p)."""

    def __init__(self, reader: _Reader, body_paths: list[str], defs: list[_FrameDef]):
        self.reader = reader
        self.body_paths = set(body_paths)
        self.defs = {d.path: d for d in defs}
        self.resolved: dict[str, tuple[str, np.ndarray, np.ndarray]] = {
            p: (p, IDENTITY3, ZERO3) for p in body_paths
        }

    def find(self, owner: str, written: str, what: str) -> str:
        """The absolute path of the frame named ``written`` in a socket of ``owner``."""
        if not written:
            raise self.reader.error(f"{what} names no frame")
        candidates = [_join(owner, written)]
        # Paths relative to the owner's parent, then bare names (older 4.0 conversions).
        candidates.append(_join(posixpath.dirname(owner), written))
        for candidate in candidates:
            if candidate in self.resolved or candidate in self.defs:
                return candidate
        if "/" not in written:  # a bare frame name (older 4.0 conversions): if unique
            matches = [p for p in (*self.resolved, *self.defs) if p.split("/")[-1] == written]
            if len(matches) == 1:
                return matches[0]
        raise self.reader.error(f"{what}: frame {written!r} not found in the model")

    def place(self, path: str, _seen: tuple[str, ...] = ()) -> tuple[str, np.ndarray, np.ndarray]:
        """(body path, rotation, translation) of the frame at ``path`` in its body."""
        if path in self.resolved:
            return self.resolved[path]
        if path in _seen:
            raise self.reader.error(f"frame {path} is its own parent (a loop of offset frames)")
        frame = self.defs[path]
        parent = self.find(frame.path, frame.parent, f"PhysicalOffsetFrame {frame.path}")
        body, r_parent, p_parent = self.place(parent, (*_seen, path))
        rotation = r_parent @ rotation_body_xyz(frame.orientation)
        translation = p_parent + r_parent @ frame.translation
        self.resolved[path] = (body, rotation, translation)
        return self.resolved[path]


def _offset_frame_def(reader: _Reader, element: ET.Element, owner: str) -> _FrameDef:
    name = element.get("name", "")
    if not name:
        raise reader.error(f"a PhysicalOffsetFrame in {owner} has no name")
    _check_children(
        reader,
        element,
        {"socket_parent", "translation", "orientation", "WrapObjectSet", "components"},
        f"PhysicalOffsetFrame {name}",
    )
    wraps = element.find("WrapObjectSet")
    if _objects(wraps):
        raise reader.error(f"wrap objects on the offset frame {name} are not supported")
    path = posixpath.join(owner, name)
    return _FrameDef(
        name=name,
        path=path,
        owner=owner,
        parent=reader.text(element, "socket_parent"),
        translation=reader.floats(element, "translation", 3, [0, 0, 0]),
        orientation=reader.floats(element, "orientation", 3, [0, 0, 0]),
    )


def _owned_frames(reader: _Reader, element: ET.Element, owner: str) -> list[_FrameDef]:
    """The PhysicalOffsetFrames in the ``<frames>`` of a joint or constraint."""
    holder = element.find("frames")
    found = []
    for frame in [] if holder is None else list(holder):
        if frame.tag != "PhysicalOffsetFrame":
            raise reader.error(f"unsupported frame <{frame.tag}> in {owner}", frame)
        found.append(_offset_frame_def(reader, frame, owner))
    return found


def _check_children(reader: _Reader, element: ET.Element, known: set[str], what: str) -> None:
    """Raise for any child element that is neither known nor purely visual."""
    for child in element:
        if child.tag in known or child.tag in VISUAL_ELEMENTS:
            continue
        raise reader.error(f"unsupported element <{child.tag}> in {what}")


def _component_frames(reader: _Reader, element: ET.Element, owner: str) -> list[_FrameDef]:
    """PhysicalOffsetFrames in a component's ``<components>`` list (anything else: error)."""
    found = []
    components = element.find("components")
    for child in [] if components is None else list(components):
        if child.tag != "PhysicalOffsetFrame":
            raise reader.error(f"unsupported component <{child.tag}> in {owner}")
        found.append(_offset_frame_def(reader, child, owner))
    return found


# =============================================================================================
# Reading
# =============================================================================================


def load_model(path: str | os.PathLike[str], *, muscles: bool = True) -> Model:
    """Read an OpenSim ``.osim`` file: OpenSim 4.x (``Version >= 40000``), or 3.x
    (``Version >= 30000``), which is upgraded as OpenSim 4.6 upgrades it on load
    (:mod:`histact.model.upgrade`).

    ``muscles=False`` leaves the muscles unread (``Model.muscles`` empty, a line in
    ``ignored`` saying so): for what needs the skeleton and markers only (inverse kinematics),
    which then neither pays for reading them (half the reading of a lower-limb model) nor
    fails on a muscle it could not use.

    Raises :class:`~histact.errors.HistactError` naming the file for malformed XML, a file
    from before OpenSim 3, and any element it does not support that could change a result.
    """
    path = os.fspath(path)
    if Path(path).is_dir():
        raise HistactError(path, "is a directory, not an .osim file")
    # Without the muscles, their elements are not even built (two thirds of a lower-limb
    # model's file): each is read as an empty element, which _read_forces counts.
    hollow = () if muscles else MUSCLE_PARAMETER_TYPES
    return _read_document(parse_file(path, hollow=hollow), muscles=muscles)


def model_from_string(text: str, source: str = "<string>") -> Model:
    """Like :func:`load_model`, from the text of an .osim file (``source`` names it in
    error messages)."""
    return _read_document(parse_string(text, source))


def recompile(model: Model) -> Model:
    """Rebuild a model from its file-level properties (frame translations and orientations,
    marker and path-point locations, functions, ...), refreshing every derived field (frames
    resolved to bodies, joint offsets). Use it after editing a model with
    :func:`dataclasses.replace`."""
    return model_from_string(to_xml_string(model), model.source or "<model>")


def _read_document(document: Document, muscles: bool = True) -> Model:
    reader = _Reader(document)
    root = document.root
    if root.tag != "OpenSimDocument":
        raise reader.error(f"not an OpenSim model: the root element is <{root.tag}>")
    version = document.version or 0
    if version < upgrade.OPENSIM3_VERSION:
        raise reader.error(
            f"OpenSimDocument Version {version} is older than OpenSim 3 "
            f"({upgrade.OPENSIM3_VERSION}); open the model in OpenSim 4 and save it again "
            "(File > Save Model As)"
        )
    model_element = root.find("Model")
    if model_element is None:
        raise reader.error("the OpenSimDocument holds no <Model>")
    classes = apply_defaults(document, model_element)
    if classes:
        reader.ignore(
            "<defaults> applied as OpenSim does (properties an object leaves out take the "
            f"default object's value): {', '.join(classes)}"
        )
    if version < upgrade.OPENSIM4_VERSION:
        for note in upgrade.upgrade_model(model_element, version):
            reader.ignore(note)
    return _read_model(reader, model_element, version, muscles)


MODEL_CHILDREN = {
    "Ground",
    "gravity",
    "credits",
    "publications",
    "length_units",
    "force_units",
    "assembly_accuracy",
    "BodySet",
    "JointSet",
    "ConstraintSet",
    "ForceSet",
    "MarkerSet",
    "ControllerSet",
    "ProbeSet",
    "ContactGeometrySet",
    "ComponentSet",
    "components",
}


def _read_model(reader: _Reader, element: ET.Element, version: int, read_muscles=True) -> Model:
    _check_children(reader, element, MODEL_CHILDREN, "the Model")
    for set_tag in ("ControllerSet", "ProbeSet", "ContactGeometrySet"):
        contents = _objects(element.find(set_tag))
        if contents:
            names = ", ".join(f"{c.tag} {c.get('name', '')}".strip() for c in contents)
            reader.ignore(f"{set_tag} ignored ({names}): it does not change kinematics", True)
    if any(element.iter("attached_geometry")) or any(element.iter("FrameGeometry")):
        reader.ignore("visual geometry ignored (meshes are kept for writing the model back)")

    frame_defs: list[_FrameDef] = []
    frame_defs += _component_frames(reader, element, "/")
    component_set = element.find("ComponentSet")
    for child in _objects(component_set):
        if child.tag != "PhysicalOffsetFrame":
            raise reader.error(f"unsupported component <{child.tag}> in the ComponentSet")
        frame_defs.append(_offset_frame_def(reader, child, "/componentset"))

    # Bodies (ground first), their wrap objects and meshes.
    ground = element.find("Ground")
    body_elements: list[tuple[str, ET.Element | None]] = [("ground", ground)]
    for body in _objects(element.find("BodySet")):
        if body.tag != "Body":
            raise reader.error(f"unsupported body type <{body.tag}> in the BodySet")
        body_elements.append((body.get("name", ""), body))
    names = [name for name, _ in body_elements]
    if len(set(names)) != len(names) or "" in names:
        raise reader.error("body names must be present and unique (and not 'ground')")
    body_paths = ["/ground" if n == "ground" else f"/bodyset/{n}" for n in names]
    for (_, body), body_path in zip(body_elements, body_paths, strict=True):
        if body is not None:
            frame_defs += _component_frames(reader, body, body_path)

    # Joints (their frames first, so that every frame is known before any is resolved).
    joint_elements = list(_objects(element.find("JointSet")))
    for joint in joint_elements:
        if joint.tag not in SUPPORTED_JOINTS:
            raise reader.error(
                f"unsupported joint type <{joint.tag}> ({joint.get('name')}); supported: "
                + ", ".join(SUPPORTED_JOINTS)
            )
        frame_defs += _owned_frames(reader, joint, f"/jointset/{joint.get('name', '')}")
    for constraint in _objects(element.find("ConstraintSet")):
        owner = f"/constraintset/{constraint.get('name', '')}"
        frame_defs += _owned_frames(reader, constraint, owner)
    frames = _Frames(reader, body_paths, frame_defs)

    joints_raw = [_read_joint(reader, joint, frames) for joint in joint_elements]
    order = _topological_order(reader, body_paths, joints_raw)
    new_index = {body_paths[old]: new for new, old in enumerate(order)}
    ordered_paths = [body_paths[i] for i in order]

    bodies = []
    unsupported_wraps: dict[str, str] = {}
    for i in order:
        name, body_element = body_elements[i]
        bodies.append(
            _read_body(reader, name, body_element, new_index[body_paths[i]], unsupported_wraps)
        )

    joints_by_child = {raw["child_body"]: raw for raw in joints_raw}
    joints: list[Joint] = []
    coordinates: list[Coordinate] = []
    for path in ordered_paths[1:]:
        raw = joints_by_child[path]
        joints.append(
            Joint(
                name=raw["name"],
                kind=raw["kind"],
                parent_frame=raw["parent_frame"],
                child_frame=raw["child_frame"],
                parent_body=new_index[raw["parent_body"]],
                child_body=new_index[raw["child_body"]],
                parent_rotation=_frozen_array(raw["parent_rotation"]),
                parent_translation=_frozen_array(raw["parent_translation"]),
                child_rotation=_frozen_array(raw["child_rotation"]),
                child_translation=_frozen_array(raw["child_translation"]),
                coordinates=tuple(c.name for c in raw["coordinates"]),
                axes=raw["axes"],
            )
        )
    # OpenSim's CoordinateSet follows the JointSet order of the file.
    for raw in joints_raw:
        coordinates += raw["coordinates"]
    coordinate_names = [c.name for c in coordinates]
    if len(set(coordinate_names)) != len(coordinate_names):
        raise reader.error("coordinate names must be unique across joints")
    coordinate_paths = {c.path: c.name for c in coordinates}

    def coordinate_name(owner: str, written: str, what: str) -> str:
        if not written:
            raise reader.error(f"{what} names no coordinate")
        for candidate in (_join(owner, written), written):
            if candidate in coordinate_paths:
                return coordinate_paths[candidate]
        if "/" not in written and written in coordinate_names:
            return written
        raise reader.error(f"{what}: coordinate {written!r} not found in the model")

    def frame_fields(owner: str, written: str, what: str) -> dict:
        frame_path = frames.find(owner, written, what)
        body_path, rotation, translation = frames.place(frame_path)
        return {
            "frame": frame_path,
            "body": new_index[body_path],
            "frame_rotation": _frozen_array(rotation),
            "frame_translation": _frozen_array(translation),
        }

    offset_frames = []
    for frame in frame_defs:
        body_path, rotation, translation = frames.place(frame.path)
        offset_frames.append(
            OffsetFrame(
                name=frame.name,
                path=frame.path,
                owner=frame.owner,
                parent=frames.find(frame.path, frame.parent, f"frame {frame.path}"),
                translation=_frozen_array(frame.translation),
                orientation=_frozen_array(frame.orientation),
                body=new_index[body_path],
                rotation_in_body=_frozen_array(rotation),
                translation_in_body=_frozen_array(translation),
            )
        )

    couplers, loops = _read_constraints(
        reader, element.find("ConstraintSet"), coordinate_name, frame_fields
    )
    _check_couplers(reader, couplers, coordinate_names)

    markers = []
    for marker in _objects(element.find("MarkerSet")):
        if marker.tag != "Marker":
            raise reader.error(f"unsupported marker type <{marker.tag}> in the MarkerSet")
        name = marker.get("name", "")
        _check_children(
            reader, marker, {"socket_parent_frame", "location", "fixed", "components"}, name
        )
        placed = frame_fields(
            f"/markerset/{name}", reader.text(marker, "socket_parent_frame"), f"marker {name}"
        )
        location = reader.floats(marker, "location", 3, [0, 0, 0])
        markers.append(
            Marker(
                name=name,
                location=_frozen_array(location),
                location_in_body=_frozen_array(
                    placed["frame_rotation"] @ location + placed["frame_translation"]
                ),
                fixed=reader.flag(marker, "fixed", False),
                **placed,
            )
        )

    muscles, actuators = _read_forces(
        reader, element.find("ForceSet"), frame_fields, coordinate_name, read_muscles
    )
    if not read_muscles:
        unsupported_wraps = {}  # no muscle path read, none to check against them
    wrap_names = {w.name for body in bodies for w in body.wrap_objects}
    for muscle in muscles:
        for wrap in muscle.path.wraps:
            if wrap.wrap_object in unsupported_wraps:
                raise reader.error(
                    f"muscle {muscle.name} wraps over {wrap.wrap_object}, a "
                    f"{unsupported_wraps[wrap.wrap_object]}, which is not supported "
                    f"(supported: {', '.join(SUPPORTED_WRAPS)})"
                )
            if wrap.wrap_object not in wrap_names:
                raise reader.error(
                    f"muscle {muscle.name} wraps over {wrap.wrap_object!r}, which no body holds"
                )
    for name, kind in unsupported_wraps.items():
        reader.ignore(f"wrap object {name} ({kind}) ignored: no muscle path uses it")
    for actuator in actuators:
        if actuator.coordinate not in coordinate_names:
            raise reader.error(f"CoordinateActuator {actuator.name}: unknown coordinate")

    gravity = reader.floats(element, "gravity", 3, [0, -9.80665, 0])
    return Model(
        name=element.get("name", ""),
        bodies=tuple(bodies),
        parents=_frozen_array([-1] + [joint.parent_body for joint in joints], dtype=int),
        joints=tuple(joints),
        coordinates=tuple(coordinates),
        couplers=tuple(couplers),
        constraints=tuple(loops),
        markers=tuple(markers),
        muscles=tuple(muscles),
        actuators=tuple(actuators),
        frames=tuple(offset_frames),
        gravity=_frozen_array(gravity),
        credits=reader.text(element, "credits", ""),
        publications=reader.text(element, "publications", ""),
        length_units=reader.text(element, "length_units", "meters"),
        force_units=reader.text(element, "force_units", "N"),
        source=reader.path,
        source_version=version,
        ignored=tuple(reader.ignored),
    )


def _topological_order(reader: _Reader, body_paths: list[str], joints: list[dict]) -> list[int]:
    """Body indices (into ``body_paths``) with ground first and every parent before its
    children, in BodySet order where the tree allows."""
    children: dict[str, dict] = {}
    for joint in joints:
        if joint["child_body"] in children:
            raise reader.error(
                f"body {joint['child_body']} is the child of two joints "
                f"({children[joint['child_body']]['name']}, {joint['name']}); closed loops "
                "are not supported"
            )
        if joint["child_body"] == "/ground":
            raise reader.error(
                f"joint {joint['name']} moves ground (reversed joints are not supported)"
            )
        children[joint["child_body"]] = joint
    parent_of = {path: joint["parent_body"] for path, joint in children.items()}
    missing = [p for p in body_paths[1:] if p not in parent_of]
    if missing:
        raise reader.error(f"bodies without a joint to ground: {', '.join(missing)}")
    placed = ["/ground"]
    remaining = list(body_paths[1:])
    while remaining:
        # The first body, in BodySet order, whose parent is placed: a BodySet already in tree
        # order keeps its order (and so does a model written back).
        ready = next((p for p in remaining if parent_of[p] in placed), None)
        if ready is None:
            names = ", ".join(children[p]["name"] for p in remaining)
            raise reader.error(f"joints {names} are not connected to ground")
        placed.append(ready)
        remaining.remove(ready)
    return [body_paths.index(p) for p in placed]


def _read_coordinate(reader: _Reader, element: ET.Element, joint: str, motion: str) -> Coordinate:
    name = element.get("name", "")
    _check_children(
        reader,
        element,
        {
            "default_value",
            "default_speed_value",
            "range",
            "clamped",
            "locked",
            "prescribed_function",
            "prescribed",
            "is_free_to_satisfy_constraints",
            "components",
        },
        f"coordinate {name}",
    )
    prescribed = reader.flag(element, "prescribed", False)
    prescribed_function = element.find("prescribed_function")
    if prescribed and prescribed_function is not None and len(prescribed_function):
        raise reader.error(
            f"coordinate {name} is prescribed by a function of time, which is not supported"
        )
    low, high = reader.floats(element, "range", 2, [-10.0, 10.0])
    return Coordinate(
        name=name,
        joint=joint,
        motion_type=motion,
        default_value=reader.number(element, "default_value", 0.0),
        default_speed_value=reader.number(element, "default_speed_value", 0.0),
        range=(float(low), float(high)),
        clamped=reader.flag(element, "clamped", False),
        locked=reader.flag(element, "locked", False),
        prescribed=prescribed,
        is_free_to_satisfy_constraints=reader.flag(
            element, "is_free_to_satisfy_constraints", False
        ),
    )


def _norm(vector: np.ndarray) -> float:
    """The Euclidean norm of a 3-vector as ``numpy.linalg.norm`` computes it (the square root
    of its dot product with itself), without that function's generic set-up."""
    return math.sqrt(vector.dot(vector))


AXIS_NAMES = ("rotation1", "rotation2", "rotation3", "translation1", "translation2", "translation3")
DEFAULT_AXES = np.eye(3).tolist() * 2


def _axis(name: str, coordinates: tuple[str, ...], vector, function: fn.Function) -> TransformAxis:
    vector = np.asarray(vector, dtype=float)
    return TransformAxis(
        name=name,
        coordinates=coordinates,
        axis=_frozen_array(vector / _norm(vector)),
        function=function,
        axis_as_written=_frozen_array(vector),
    )


def _fixed_joint_axes(kind: str, names: tuple[str, ...]) -> tuple[TransformAxis, ...]:
    """The SpatialTransform equivalent to a joint type with a fixed mobilizer (Simbody
    Pin, Slider, Universal, Gimbal, Ball and Free with Euler angles, Planar, Weld)."""
    identity = fn.LinearFunction(1.0, 0.0)
    zero = fn.Constant(0.0)
    x, y, z = np.eye(3)
    rotations = [(x, None), (y, None), (z, None)]
    translations = [(x, None), (y, None), (z, None)]
    if kind == "PinJoint":
        rotations = [(z, names[0]), (x, None), (y, None)]
    elif kind == "SliderJoint":
        translations[0] = (x, names[0])
    elif kind == "UniversalJoint":
        rotations = [(x, names[0]), (y, names[1]), (z, None)]
    elif kind in ("GimbalJoint", "BallJoint", "FreeJoint"):
        rotations = [(x, names[0]), (y, names[1]), (z, names[2])]
        if kind == "FreeJoint":
            translations = [(x, names[3]), (y, names[4]), (z, names[5])]
    elif kind == "PlanarJoint":
        rotations = [(z, names[0]), (x, None), (y, None)]
        translations = [(x, names[1]), (y, names[2]), (z, None)]
    axes = []
    for axis_name, (vector, coordinate) in zip(AXIS_NAMES, rotations + translations, strict=True):
        if coordinate is None:
            axes.append(_axis(axis_name, (), vector, zero))
        else:
            axes.append(_axis(axis_name, (coordinate,), vector, identity))
    return tuple(axes)


def _read_spatial_transform(reader: _Reader, joint: ET.Element) -> list[TransformAxis]:
    name = joint.get("name")
    transform = joint.find("SpatialTransform")
    if transform is None:
        raise reader.error(f"CustomJoint {name} has no <SpatialTransform>")
    by_name = {axis.get("name"): axis for axis in transform.findall("TransformAxis")}
    unknown = set(by_name) - set(AXIS_NAMES)
    if unknown:
        raise reader.error(f"CustomJoint {name}: unknown TransformAxis {sorted(unknown)}")
    axes = []
    for axis_name, default_vector in zip(AXIS_NAMES, DEFAULT_AXES, strict=True):
        element = by_name.get(axis_name)
        if element is None:
            axes.append(_axis(axis_name, (), default_vector, fn.Constant(0.0)))
            continue
        coordinates = tuple(reader.text(element, "coordinates", "").split())
        vector = reader.floats(element, "axis", 3, default_vector)
        if _norm(vector) == 0:
            raise reader.error(f"CustomJoint {name}: {axis_name} has a zero axis")
        function_holder = element.find("function")
        function_element = _function_element(
            function_holder if function_holder is not None else element
        )
        if len(coordinates) > 1:
            raise reader.error(
                f"CustomJoint {name}: {axis_name} depends on several coordinates "
                f"({', '.join(coordinates)}), which is not supported"
            )
        if function_element is None:
            # SpatialTransform::connectToJoint: one coordinate -> LinearFunction, none -> 0.
            function = fn.LinearFunction() if coordinates else fn.Constant(0.0)
        else:
            function = parse_function(reader, function_element)
        axes.append(_axis(axis_name, coordinates, vector, function))
    # CustomJoint::extendFinalizeFromProperties rejects collinear axes (of the rotations, of
    # the translations: the pairs 0-1, 0-2, 1-2 of each, at once).
    written = np.array([axis.axis_as_written for axis in axes])
    a, b = written[_PAIR_FIRST], written[_PAIR_SECOND]
    cross = a[:, _NEXT] * b[:, _AFTER] - a[:, _AFTER] * b[:, _NEXT]  # a × b, row by row
    if (np.sqrt((cross * cross).sum(axis=1)) < 1e-5).any():
        raise reader.error(f"CustomJoint {name} has collinear axes")
    return axes


# The axis pairs checked for collinearity, and the index rotations of a cross product.
_PAIR_FIRST, _PAIR_SECOND = [0, 0, 1, 3, 3, 4], [1, 2, 2, 4, 5, 5]
_NEXT, _AFTER = [1, 2, 0], [2, 0, 1]


def _custom_motion_types(axes: list[TransformAxis], names: list[str]) -> dict[str, str]:
    """OpenSim 4.6 ``CustomJoint::constructCoordinates``: a coordinate that an axis takes
    through a LinearFunction of slope ±1 is rotational (axes 0-2) or translational (3-5),
    the last such axis deciding; otherwise it is coupled."""
    types: dict[str, str] = {}
    for name in names:
        motion = None
        for j, axis in enumerate(axes):
            if name not in axis.coordinates:
                continue
            f = axis.function
            if isinstance(f, fn.LinearFunction) and f.slope in (1.0, -1.0):
                motion = ROTATIONAL if j < 3 else TRANSLATIONAL
            elif motion is None:
                motion = COUPLED
        types[name] = motion or COUPLED
    return types


def _read_joint(reader: _Reader, joint: ET.Element, frames: _Frames) -> dict:
    kind = joint.tag
    name = joint.get("name", "")
    path = f"/jointset/{name}"
    _check_children(
        reader,
        joint,
        {
            "socket_parent_frame",
            "socket_child_frame",
            "coordinates",
            "frames",
            "SpatialTransform",
            "reverse",
            "components",
        },
        f"joint {name}",
    )
    if reader.flag(joint, "reverse", False):
        raise reader.error(f"joint {name} is reversed, which is not supported")
    if joint.find("components") is not None and len(joint.find("components")):
        raise reader.error(f"components inside joint {name} are not supported")
    parent_frame = frames.find(path, reader.text(joint, "socket_parent_frame"), f"joint {name}")
    child_frame = frames.find(path, reader.text(joint, "socket_child_frame"), f"joint {name}")
    parent_body, parent_rotation, parent_translation = frames.place(parent_frame)
    child_body, child_rotation, child_translation = frames.place(child_frame)
    if parent_body == child_body:
        raise reader.error(f"joint {name} connects body {parent_body} to itself")
    coordinates_element = joint.find("coordinates")
    written = [] if coordinates_element is None else list(coordinates_element)
    for element in written:
        if element.tag != "Coordinate":
            raise reader.error(f"unsupported element <{element.tag}> in joint {name}")
    by_name = {element.get("name", ""): element for element in written}

    if kind == "CustomJoint":
        axes = _read_spatial_transform(reader, joint)
        names: list[str] = []
        for axis in axes:
            for coordinate in axis.coordinates:
                if coordinate not in names:
                    names.append(coordinate)
        unused = set(by_name) - set(names)
        if unused:
            raise reader.error(
                f"CustomJoint {name}: coordinates {sorted(unused)} are not used by its "
                "SpatialTransform"
            )
        motion = _custom_motion_types(axes, names)
        coordinates = []
        for coordinate in names:
            if coordinate in by_name:
                coordinates.append(
                    _read_coordinate(reader, by_name[coordinate], name, motion[coordinate])
                )
            else:
                coordinates.append(Coordinate(coordinate, name, motion[coordinate]))
        axes = tuple(axes)
    else:
        motion_types = FIXED_JOINT_MOTION[kind]
        if len(written) != len(motion_types):
            raise reader.error(
                f"{kind} {name} needs {len(motion_types)} coordinates, the file has {len(written)}"
            )
        coordinates = [
            _read_coordinate(reader, element, name, motion)
            for element, motion in zip(written, motion_types, strict=True)
        ]
        axes = _fixed_joint_axes(kind, tuple(c.name for c in coordinates))
    return {
        "name": name,
        "kind": kind,
        "parent_frame": parent_frame,
        "child_frame": child_frame,
        "parent_body": parent_body,
        "child_body": child_body,
        "parent_rotation": parent_rotation,
        "parent_translation": parent_translation,
        "child_rotation": child_rotation,
        "child_translation": child_translation,
        "coordinates": coordinates,
        "axes": axes,
    }


def _read_body(
    reader: _Reader,
    name: str,
    element: ET.Element | None,
    index: int,
    unsupported_wraps: dict[str, str],
) -> Body:
    body_path = "/ground" if name == "ground" else f"/bodyset/{name}"
    if element is None:
        return Body(name, 0.0, ZERO3, _frozen_array(np.zeros((3, 3))))
    known = {"WrapObjectSet", "components"}
    if name != "ground":
        known |= {"mass", "mass_center", "inertia"}
    _check_children(reader, element, known, f"body {name}")
    wraps = []
    for wrap in _objects(element.find("WrapObjectSet")):
        wrap_name = wrap.get("name", "")
        if wrap.tag not in SUPPORTED_WRAPS:
            unsupported_wraps[wrap_name] = wrap.tag
            continue
        angles = reader.floats(wrap, "xyz_body_rotation", 3, [0, 0, 0])
        quadrant = reader.text(wrap, "quadrant", "Unassigned")
        wraps.append(
            WrapObject(
                kind=wrap.tag,
                name=wrap_name,
                body=index,
                translation=_frozen_array(reader.floats(wrap, "translation", 3, [0, 0, 0])),
                xyz_body_rotation=_frozen_array(angles),
                rotation=_frozen_array(rotation_body_xyz(angles)),
                quadrant="all" if quadrant in ("", "Unassigned") else quadrant,
                active=reader.flag(wrap, "active", True),
                radius=(
                    reader.number(wrap, "radius", 1.0 if wrap.tag == "WrapCylinder" else 0.05)
                    if wrap.tag in ("WrapCylinder", "WrapSphere")
                    else None
                ),
                length=reader.number(wrap, "length", 1.0) if wrap.tag == "WrapCylinder" else None,
                dimensions=(
                    _frozen_array(reader.floats(wrap, "dimensions", 3, [0.05, 0.05, 0.05]))
                    if wrap.tag == "WrapEllipsoid"
                    else None
                ),
            )
        )
    meshes = []
    geometry = element.find("attached_geometry")
    for item in [] if geometry is None else list(geometry):
        if item.tag != "Mesh":
            reader.ignore(f"visual geometry <{item.tag}> on {name} dropped")
            continue
        appearance = item.find("Appearance")
        meshes.append(
            Mesh(
                name=item.get("name", ""),
                frame=body_path,
                mesh_file=reader.text(item, "mesh_file", ""),
                scale_factors=_frozen_array(reader.floats(item, "scale_factors", 3, [1, 1, 1])),
                color=_frozen_array(
                    [1, 1, 1]
                    if appearance is None
                    else reader.floats(appearance, "color", 3, [1, 1, 1])
                ),
                opacity=1.0 if appearance is None else reader.number(appearance, "opacity", 1.0),
            )
        )
    if name == "ground":
        return Body(name, 0.0, ZERO3, _frozen_array(np.zeros((3, 3))), tuple(wraps), tuple(meshes))
    mass = reader.number(element, "mass")
    if not math.isfinite(mass) or mass < 0:
        raise reader.error(f"body {name} has mass {mass}")
    ixx, iyy, izz, ixy, ixz, iyz = reader.floats(element, "inertia", 6, [0, 0, 0, 0, 0, 0])
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return Body(
        name=name,
        mass=mass,
        mass_center=_frozen_array(reader.floats(element, "mass_center", 3, [0, 0, 0])),
        inertia=_frozen_array(inertia),
        wrap_objects=tuple(wraps),
        meshes=tuple(meshes),
    )


#: Constraints that close a kinematic loop, read into :class:`LoopConstraint`.
LOOP_CONSTRAINTS = ("PointConstraint", "WeldConstraint")
COUPLER_CHILDREN = {
    "isEnforced",
    "coupled_coordinates_function",
    "independent_coordinate_names",
    "dependent_coordinate_name",
    "scale_factor",
    "components",
}


def _read_constraints(reader: _Reader, element: ET.Element | None, coordinate_name, frame_fields):
    """The enforced constraints: CoordinateCouplerConstraints and loop constraints."""
    couplers, loops = [], []
    for constraint in _objects(element):
        name = constraint.get("name", "")
        enforced = reader.flag(constraint, "isEnforced", True)
        if not enforced:
            reader.ignore(f"constraint {constraint.tag} {name} ignored: isEnforced is false")
            continue
        if constraint.tag in LOOP_CONSTRAINTS:
            loops.append(_read_loop(reader, constraint, frame_fields))
            continue
        if constraint.tag != "CoordinateCouplerConstraint":
            raise reader.error(
                f"unsupported constraint <{constraint.tag}> ({name}); supported: "
                + ", ".join(("CoordinateCouplerConstraint", *LOOP_CONSTRAINTS)),
                constraint,
            )
        _check_children(reader, constraint, COUPLER_CHILDREN, f"constraint {name}")
        independent = reader.text(constraint, "independent_coordinate_names", "").split()
        if len(independent) != 1:
            raise reader.error(
                f"CoordinateCouplerConstraint {name} has {len(independent)} independent "
                "coordinates; exactly one is supported"
            )
        holder = constraint.find("coupled_coordinates_function")
        function_element = None if holder is None else _function_element(holder)
        if function_element is None:
            raise reader.error(f"CoordinateCouplerConstraint {name} has no function")
        what = f"CoordinateCouplerConstraint {name}"
        couplers.append(
            CoordinateCoupler(
                name=name,
                dependent=coordinate_name(
                    "/", reader.text(constraint, "dependent_coordinate_name"), what
                ),
                independent=coordinate_name("/", independent[0], what),
                function=parse_function(reader, function_element),
                scale_factor=reader.number(constraint, "scale_factor", 1.0),
            )
        )
    if loops:
        reader.ignore(
            "loop constraints ("
            + ", ".join(f"{c.kind} {c.name}" for c in loops)
            + ") couple the coordinates of moment arms as OpenSim's MomentArmSolver does; "
            "poses are not assembled, and inverse kinematics, inverse dynamics and static "
            "optimization do not enforce them",
            True,
        )
    return couplers, loops


def _read_loop(reader: _Reader, constraint: ET.Element, frame_fields) -> LoopConstraint:
    kind, name = constraint.tag, constraint.get("name", "")
    owner = f"/constraintset/{name}"
    what = f"{kind} {name}"
    if kind == "PointConstraint":
        sockets = ("body_1", "body_2")
        locations = [
            reader.floats(constraint, f"location_body_{n}", 3, [0, 0, 0]) for n in ("1", "2")
        ]
        known = {"socket_body_1", "socket_body_2", "location_body_1", "location_body_2"}
    else:
        sockets = ("frame1", "frame2")
        locations = [np.zeros(3), np.zeros(3)]
        known = {"socket_frame1", "socket_frame2", "frames"}
    _check_children(reader, constraint, {"isEnforced", "components", *known}, what)
    placed = [
        frame_fields(owner, reader.document.socket(constraint, socket), what) for socket in sockets
    ]
    points = [
        p["frame_rotation"] @ location + p["frame_translation"]
        for p, location in zip(placed, locations, strict=True)
    ]
    if placed[0]["body"] == placed[1]["body"]:
        raise reader.error(f"{what} joins body {placed[0]['body']} to itself", constraint)
    return LoopConstraint(
        name=name,
        kind=kind,
        frame1=placed[0]["frame"],
        frame2=placed[1]["frame"],
        location1=_frozen_array(locations[0]),
        location2=_frozen_array(locations[1]),
        body1=placed[0]["body"],
        body2=placed[1]["body"],
        point1=_frozen_array(points[0]),
        point2=_frozen_array(points[1]),
    )


def _check_couplers(reader: _Reader, couplers, coordinate_names) -> None:
    dependents = [c.dependent for c in couplers]
    if len(set(dependents)) != len(dependents):
        raise reader.error("a coordinate is the dependent of two CoordinateCouplerConstraints")
    # A chain of couplers must not loop back on itself.
    parent = {c.dependent: c.independent for c in couplers}
    for start in parent:
        seen = {start}
        node = start
        while node in parent:
            node = parent[node]
            if node in seen:
                raise reader.error(f"CoordinateCouplerConstraints form a loop through {node}")
            seen.add(node)


SCHUTTE_CURVES = (
    "tendon_force_length_curve",
    "active_force_length_curve",
    "passive_force_length_curve",
    "force_velocity_curve",
)
MUSCLE_COMMON = {
    "max_isometric_force",
    "optimal_fiber_length",
    "tendon_slack_length",
    "pennation_angle_at_optimal",
    "max_contraction_velocity",
    "optimal_force",
    "min_control",
    "max_control",
    "ignore_tendon_compliance",
    "ignore_activation_dynamics",
}
CURVE_TYPES = {
    "ActiveForceLengthCurve": ("active_force_length_curve", ActiveForceLengthCurve),
    "ForceVelocityCurve": ("force_velocity_curve", ForceVelocityCurve),
    "FiberForceLengthCurve": ("fiber_force_length_curve", FiberForceLengthCurve),
    "TendonForceLengthCurve": ("tendon_force_length_curve", TendonForceLengthCurve),
}


def _read_dataclass_fields(reader: _Reader, element: ET.Element, cls, what: str) -> dict:
    """Values for the dataclass ``cls`` from same-named child elements (missing: default)."""
    values = {}
    for item in fields(cls):
        child = element.find(item.name)
        if child is None or item.name in ("kind",):
            continue
        text = (child.text or "").strip()
        if item.type in ("bool",):
            values[item.name] = reader.flag(element, item.name, bool(item.default))
        elif item.type in ("str",):
            values[item.name] = text
        elif text == "" or "Function" in str(item.type):
            continue  # an optional curve property left empty, or a function (read apart)
        else:
            values[item.name] = reader.number(element, item.name)
    return values


#: Forces that are neither muscles nor actuators, listed and ignored (what kind each is).
PASSIVE_FORCES = {
    **dict.fromkeys(
        (
            "HuntCrossleyForce",
            "ElasticFoundationForce",
            "SmoothSphereHalfSpaceForce",
            "MeyerFregly2016Force",
            "EspositoMiller2018Force",
            "ExponentialContactForce",
        ),
        "contact force",
    ),
    **dict.fromkeys(
        (
            "PointToPointSpring",
            "BushingForce",
            "FunctionBasedBushingForce",
            "SpringGeneralizedForce",
            "CoordinateLimitForce",
            "PathSpring",
            "Ligament",
            "Blankevoort1991Ligament",
            "ClutchedPathSpring",
        ),
        "spring",
    ),
    **dict.fromkeys(
        (
            "ExpressionBasedCoordinateForce",
            "ExpressionBasedPointToPointForce",
            "ExpressionBasedBushingForce",
        ),
        "expression-based force",
    ),
    "PrescribedForce": "prescribed force",
}


def _read_forces(
    reader: _Reader, element: ET.Element | None, frame_fields, coordinate_name, read_muscles=True
):
    muscles: list[Muscle] = []
    actuators: list[CoordinateActuator] = []
    unread = 0
    for force in _objects(element):
        name = force.get("name", "")
        applies = reader.flag(force, "appliesForce", True)
        if force.tag in MUSCLE_PARAMETER_TYPES and not read_muscles:
            unread += 1
        elif force.tag in MUSCLE_PARAMETER_TYPES:
            muscles.append(_read_muscle(reader, force, frame_fields, coordinate_name))
        elif force.tag == "CoordinateActuator":
            _check_children(
                reader,
                force,
                {
                    "appliesForce",
                    "coordinate",
                    "optimal_force",
                    "min_control",
                    "max_control",
                    "components",
                },
                f"CoordinateActuator {name}",
            )
            actuators.append(
                CoordinateActuator(
                    name=name,
                    coordinate=coordinate_name(
                        f"/forceset/{name}",
                        reader.text(force, "coordinate"),
                        f"CoordinateActuator {name}",
                    ),
                    optimal_force=reader.number(force, "optimal_force", 1.0),
                    min_control=reader.number(force, "min_control", -math.inf),
                    max_control=reader.number(force, "max_control", math.inf),
                    applies_force=applies,
                )
            )
        elif not applies:
            reader.ignore(f"force {force.tag} {name} ignored: appliesForce is false")
        elif force.tag in PASSIVE_FORCES:
            reader.ignore(
                f"{PASSIVE_FORCES[force.tag]} {force.tag} {name} ignored: it does not change "
                "kinematics or muscle paths, and static optimization here balances the "
                "joint moments with muscles and actuators only (OpenSim's includes it)"
            )
        else:
            raise reader.error(
                f"unsupported force <{force.tag}> ({name}); supported: "
                + ", ".join([*MUSCLE_PARAMETER_TYPES, "CoordinateActuator"])
            )
    if unread:
        reader.ignore(f"{unread} muscles not read (read without muscles)")
    return muscles, actuators


def _read_muscle(reader: _Reader, force: ET.Element, frame_fields, coordinate_name) -> Muscle:
    kind = force.tag
    name = force.get("name", "")
    what = f"{kind} {name}"
    parameter_type = MUSCLE_PARAMETER_TYPES[kind]
    known = {"appliesForce", "GeometryPath", "path", "components", *MUSCLE_COMMON}
    known |= {f.name for f in fields(parameter_type)}
    known |= set(CURVE_TYPES) if kind == "Millard2012EquilibriumMuscle" else set()
    if kind == "Schutte1993Muscle_Deprecated":
        # its curves are written <SimmSpline name="..."> (or <name><SimmSpline>)
        known |= set(fn.FUNCTION_KINDS) | UNSUPPORTED_FUNCTIONS
    _check_children(reader, force, known, what)
    path_element = force.find("GeometryPath")
    if path_element is None:
        path_element = force.find("path")
    if path_element is None:
        raise reader.error(f"{what} has no <GeometryPath>")
    parameters = _read_dataclass_fields(reader, force, parameter_type, what)
    if kind == "Schutte1993Muscle_Deprecated":
        for curve in SCHUTTE_CURVES:
            parameters[curve] = _named_function(reader, force, curve)
    if kind == "Millard2012EquilibriumMuscle":
        for tag, (attribute, curve_type) in CURVE_TYPES.items():
            curve = force.find(tag)
            if curve is not None:
                _check_children(
                    reader, curve, {f.name for f in fields(curve_type)}, f"{tag} of {name}"
                )
                parameters[attribute] = curve_type(
                    **_read_dataclass_fields(reader, curve, curve_type, f"{tag} of {name}")
                )
    common = _read_dataclass_fields(reader, force, Muscle, what)
    common = {k: v for k, v in common.items() if k in MUSCLE_COMMON}
    if "min_control" not in common and kind == "DeGrooteFregly2016Muscle":
        common["min_control"] = 0.0
    optimal = common.get("optimal_fiber_length", Muscle.optimal_fiber_length)
    if not optimal > 0:  # MuscleFixedWidthPennationModel refuses it on initSystem
        raise reader.error(
            f"{what}: optimal_fiber_length is {optimal:g}; it must be greater than zero "
            "(OpenSim refuses the model too)",
            force,
        )
    return Muscle(
        name=name,
        kind=kind,
        path=_read_path(
            reader, path_element, f"/forceset/{name}/path", frame_fields, coordinate_name
        ),
        parameters=parameter_type(**parameters),
        applies_force=reader.flag(force, "appliesForce", True),
        **common,
    )


def _read_path(reader: _Reader, element: ET.Element, owner: str, frame_fields, coordinate_name):
    if element.tag != "GeometryPath":
        raise reader.error(f"unsupported muscle path <{element.tag}> at {owner}")
    _check_children(reader, element, {"PathPointSet", "PathWrapSet", "components"}, owner)
    points = []
    for point in _objects(element.find("PathPointSet")):
        name = point.get("name", "")
        what = f"path point {name} of {owner.split('/')[2]}"
        point_owner = f"{owner}/{name}"
        placed = frame_fields(point_owner, reader.text(point, "socket_parent_frame"), what)
        if point.tag == "PathPoint":
            _check_children(reader, point, {"socket_parent_frame", "location", "components"}, what)
            points.append(
                PathPoint(
                    name=name,
                    location=_frozen_array(reader.floats(point, "location", 3, [0, 0, 0])),
                    **placed,
                )
            )
        elif point.tag == "ConditionalPathPoint":
            _check_children(
                reader,
                point,
                {
                    "socket_parent_frame",
                    "location",
                    "socket_coordinate",
                    "coordinate",
                    "range",
                    "components",
                },
                what,
            )
            written = reader.text(point, "socket_coordinate", "") or reader.text(
                point, "coordinate", ""
            )
            low, high = reader.floats(point, "range", 2, [0.0, 0.0])
            points.append(
                ConditionalPathPoint(
                    name=name,
                    location=_frozen_array(reader.floats(point, "location", 3, [0, 0, 0])),
                    coordinate=coordinate_name(point_owner, written, what),
                    range=(float(low), float(high)),
                    **placed,
                )
            )
        elif point.tag == "MovingPathPoint":
            _check_children(
                reader,
                point,
                {
                    "socket_parent_frame",
                    "location",
                    "components",
                    *(f"socket_{a}_coordinate" for a in "xyz"),
                    *(f"{a}_coordinate" for a in "xyz"),
                    *(f"{a}_location" for a in "xyz"),
                },
                what,
            )
            moving = {}
            for axis in "xyz":
                written = reader.text(point, f"socket_{axis}_coordinate", "") or reader.text(
                    point, f"{axis}_coordinate", ""
                )
                function = _named_function(reader, point, f"{axis}_location")
                if function is None:
                    raise reader.error(f"{what} has no {axis}_location function")
                moving[f"{axis}_coordinate"] = coordinate_name(point_owner, written, what)
                moving[f"{axis}_location"] = function
            points.append(MovingPathPoint(name=name, **placed, **moving))
        else:
            raise reader.error(f"unsupported path point <{point.tag}> ({what})")
    if len(points) < 2:
        raise reader.error(f"{owner} has fewer than two path points")
    wraps = []
    for wrap in _objects(element.find("PathWrapSet")):
        if wrap.tag != "PathWrap":
            raise reader.error(f"unsupported <{wrap.tag}> in the PathWrapSet of {owner}")
        low, high = reader.floats(wrap, "range", 2, [-1, -1])
        wraps.append(
            PathWrap(
                name=wrap.get("name", ""),
                wrap_object=reader.text(wrap, "wrap_object"),
                method=reader.text(wrap, "method", "hybrid"),
                range=(int(low), int(high)),
            )
        )
    return GeometryPath(points=tuple(points), wraps=tuple(wraps))


# =============================================================================================
# Writing
# =============================================================================================


def _fmt(value) -> str:
    """A number as SimTK writes and reads it (shortest text that reads back exactly)."""
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Inf" if value > 0 else "-Inf"
    return repr(value)


def _vec(values) -> str:
    return " ".join(_fmt(v) for v in np.asarray(values, dtype=float).ravel())


def _bool(value: bool) -> str:
    return "true" if value else "false"


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attributes) -> ET.Element:
    child = ET.SubElement(parent, tag, {k: v for k, v in attributes.items() if v is not None})
    if text is not None:
        child.text = text
    return child


def _set(parent: ET.Element, tag: str, name: str) -> ET.Element:
    """An OpenSim Set (``<Tag name=...><objects/><groups/></Tag>``); returns ``objects``."""
    holder = _sub(parent, tag, name=name)
    objects = _sub(holder, "objects")
    _sub(holder, "groups")
    return objects


def function_element(function: fn.Function, name: str | None = None) -> ET.Element:
    """The XML element of a function (``name`` is the property name, e.g. ``function``)."""
    element = ET.Element(function.kind, {} if name is None else {"name": name})
    if isinstance(function, fn.Constant):
        _sub(element, "value", _fmt(function.value))
    elif isinstance(function, fn.LinearFunction):
        _sub(element, "coefficients", _vec([function.slope, function.intercept]))
    elif isinstance(function, fn.PolynomialFunction):
        _sub(element, "coefficients", _vec(function.coefficients))
    elif isinstance(function, (fn.SimmSpline, fn.PiecewiseLinearFunction)):
        _sub(element, "x", _vec(function.x))
        _sub(element, "y", _vec(function.y))
    elif isinstance(function, fn.MultiplierFunction):
        holder = _sub(element, "function")
        holder.append(function_element(function.function))
        _sub(element, "scale", _fmt(function.scale))
    else:  # pragma: no cover - every Function kind is handled above
        raise TypeError(f"cannot write {function!r}")
    return element


def _write_frame(parent: ET.Element, frame: OffsetFrame) -> None:
    element = _sub(parent, "PhysicalOffsetFrame", name=frame.name)
    _sub(element, "socket_parent", frame.parent)
    _sub(element, "translation", _vec(frame.translation))
    _sub(element, "orientation", _vec(frame.orientation))


def _write_meshes(element: ET.Element, meshes) -> None:
    holder = _sub(element, "attached_geometry")
    for mesh in meshes:
        item = _sub(holder, "Mesh", name=mesh.name)
        _sub(item, "socket_frame", "..")
        _sub(item, "scale_factors", _vec(mesh.scale_factors))
        appearance = _sub(item, "Appearance")
        _sub(appearance, "opacity", _fmt(mesh.opacity))
        _sub(appearance, "color", _vec(mesh.color))
        _sub(item, "mesh_file", mesh.mesh_file)


def _write_wraps(element: ET.Element, wraps) -> None:
    objects = _set(element, "WrapObjectSet", "wrapobjectset")
    for wrap in wraps:
        item = _sub(objects, wrap.kind, name=wrap.name)
        _sub(item, "active", _bool(wrap.active))
        _sub(item, "xyz_body_rotation", _vec(wrap.xyz_body_rotation))
        _sub(item, "translation", _vec(wrap.translation))
        _sub(item, "quadrant", wrap.quadrant)
        if wrap.radius is not None:
            _sub(item, "radius", _fmt(wrap.radius))
        if wrap.length is not None:
            _sub(item, "length", _fmt(wrap.length))
        if wrap.dimensions is not None:
            _sub(item, "dimensions", _vec(wrap.dimensions))


def _write_components(element: ET.Element, frames) -> None:
    if frames:
        holder = _sub(element, "components")
        for frame in frames:
            _write_frame(holder, frame)


def _write_coordinate(parent: ET.Element, coordinate: Coordinate) -> None:
    element = _sub(parent, "Coordinate", name=coordinate.name)
    _sub(element, "default_value", _fmt(coordinate.default_value))
    _sub(element, "default_speed_value", _fmt(coordinate.default_speed_value))
    _sub(element, "range", _vec(coordinate.range))
    _sub(element, "clamped", _bool(coordinate.clamped))
    _sub(element, "locked", _bool(coordinate.locked))
    _sub(element, "prescribed", _bool(coordinate.prescribed))
    _sub(
        element, "is_free_to_satisfy_constraints", _bool(coordinate.is_free_to_satisfy_constraints)
    )


def _socket_path(owner: str, path: str) -> str:
    """Frames the joint owns are written by name, as OpenSim does; others by absolute path."""
    return path[len(owner) + 1 :] if path.startswith(owner + "/") else path


def _write_joint(parent: ET.Element, model: Model, joint: Joint) -> None:
    element = _sub(parent, joint.kind, name=joint.name)
    _sub(element, "socket_parent_frame", _socket_path(joint.path, joint.parent_frame))
    _sub(element, "socket_child_frame", _socket_path(joint.path, joint.child_frame))
    coordinates = _sub(element, "coordinates")
    for name in joint.coordinates:
        _write_coordinate(coordinates, model.coordinate(name))
    frames = _sub(element, "frames")
    for frame in model.frames:
        if frame.owner == joint.path:
            _write_frame(frames, frame)
    if joint.kind == "CustomJoint":
        transform = _sub(element, "SpatialTransform")
        for axis in joint.axes:
            item = _sub(transform, "TransformAxis", name=axis.name)
            _sub(item, "coordinates", " ".join(axis.coordinates))
            _sub(item, "axis", _vec(axis.axis_as_written))
            item.append(function_element(axis.function, "function"))


def _write_point(parent: ET.Element, point, coordinate_paths: dict[str, str]) -> None:
    element = _sub(parent, type(point).__name__, name=point.name)
    _sub(element, "socket_parent_frame", point.frame)
    if isinstance(point, MovingPathPoint):
        for axis in "xyz":
            name = getattr(point, f"{axis}_coordinate")
            _sub(element, f"socket_{axis}_coordinate", coordinate_paths[name])
        for axis in "xyz":
            holder = _sub(element, f"{axis}_location")
            holder.append(function_element(getattr(point, f"{axis}_location")))
        return
    _sub(element, "location", _vec(point.location))
    if isinstance(point, ConditionalPathPoint):
        _sub(element, "socket_coordinate", coordinate_paths[point.coordinate])
        _sub(element, "range", _vec(point.range))


def _write_parameters(element: ET.Element, parameters) -> None:
    for item in fields(parameters):
        value = getattr(parameters, item.name)
        if isinstance(value, fn.Function):  # a Schutte1993 curve: <SimmSpline name="...">
            element.append(function_element(value, item.name))
        elif hasattr(value, "__dataclass_fields__"):
            curve = _sub(element, type(value).__name__)
            _write_parameters(curve, value)
        elif value is None:
            continue
        elif isinstance(value, bool):
            _sub(element, item.name, _bool(value))
        elif isinstance(value, str):
            _sub(element, item.name, value)
        else:
            _sub(element, item.name, _fmt(value))


def _write_muscle(parent: ET.Element, model: Model, muscle: Muscle) -> None:
    element = _sub(parent, muscle.kind, name=muscle.name)
    _sub(element, "appliesForce", _bool(muscle.applies_force))
    _sub(element, "min_control", _fmt(muscle.min_control))
    _sub(element, "max_control", _fmt(muscle.max_control))
    path = _sub(element, "GeometryPath", name="path")
    points = _sub(_sub(path, "PathPointSet"), "objects")
    coordinate_paths = {c.name: c.path for c in model.coordinates}
    for point in muscle.path.points:
        _write_point(points, point, coordinate_paths)
    wraps = _sub(_sub(path, "PathWrapSet"), "objects")
    for wrap in muscle.path.wraps:
        item = _sub(wraps, "PathWrap", name=wrap.name)
        _sub(item, "wrap_object", wrap.wrap_object)
        _sub(item, "method", wrap.method)
        _sub(item, "range", " ".join(str(int(v)) for v in wrap.range))
    # DeGrooteFregly2016Muscle refuses a file that sets optimal_force (it uses only
    # max_isometric_force), so it is written for the other muscle types only.
    if muscle.kind != "DeGrooteFregly2016Muscle":
        _sub(element, "optimal_force", _fmt(muscle.optimal_force))
    for tag in (
        "max_isometric_force",
        "optimal_fiber_length",
        "tendon_slack_length",
        "pennation_angle_at_optimal",
        "max_contraction_velocity",
    ):
        _sub(element, tag, _fmt(getattr(muscle, tag)))
    _sub(element, "ignore_tendon_compliance", _bool(muscle.ignore_tendon_compliance))
    _sub(element, "ignore_activation_dynamics", _bool(muscle.ignore_activation_dynamics))
    _write_parameters(element, muscle.parameters)


def to_xml_string(model: Model) -> str:
    """The model as the text of an OpenSim 4.6 .osim file."""
    root = ET.Element("OpenSimDocument", Version=str(WRITTEN_VERSION))
    element = _sub(root, "Model", name=model.name)
    ground = model.bodies[0]
    ground_element = _sub(element, "Ground", name="ground")
    _write_meshes(ground_element, ground.meshes)
    _write_wraps(ground_element, ground.wrap_objects)
    _write_components(ground_element, [f for f in model.frames if f.owner == "/ground"])
    _sub(element, "gravity", _vec(model.gravity))
    _sub(element, "credits", model.credits)
    _sub(element, "publications", model.publications)
    _sub(element, "length_units", model.length_units)
    _sub(element, "force_units", model.force_units)
    _write_components(element, [f for f in model.frames if f.owner == "/"])

    bodies = _set(element, "BodySet", "bodyset")
    for body in model.bodies[1:]:
        item = _sub(bodies, "Body", name=body.name)
        _write_components(item, [f for f in model.frames if f.owner == body.path])
        _write_meshes(item, body.meshes)
        _write_wraps(item, body.wrap_objects)
        _sub(item, "mass", _fmt(body.mass))
        _sub(item, "mass_center", _vec(body.mass_center))
        inertia = body.inertia
        _sub(
            item,
            "inertia",
            _vec(
                [
                    inertia[0, 0],
                    inertia[1, 1],
                    inertia[2, 2],
                    inertia[0, 1],
                    inertia[0, 2],
                    inertia[1, 2],
                ]
            ),
        )

    joints = _set(element, "JointSet", "jointset")
    for joint in _joints_in_file_order(model):
        _write_joint(joints, model, joint)

    constraints = _set(element, "ConstraintSet", "constraintset")
    for coupler in model.couplers:
        item = _sub(constraints, "CoordinateCouplerConstraint", name=coupler.name)
        _sub(item, "isEnforced", "true")
        holder = _sub(item, "coupled_coordinates_function")
        holder.append(function_element(coupler.function))
        _sub(item, "independent_coordinate_names", coupler.independent)
        _sub(item, "dependent_coordinate_name", coupler.dependent)
        _sub(item, "scale_factor", _fmt(coupler.scale_factor))
    for loop in model.constraints:
        item = _sub(constraints, loop.kind, name=loop.name)
        _sub(item, "isEnforced", "true")
        owner = f"/constraintset/{loop.name}"
        if loop.kind == "PointConstraint":
            _sub(item, "socket_body_1", loop.frame1)
            _sub(item, "socket_body_2", loop.frame2)
            _sub(item, "location_body_1", _vec(loop.location1))
            _sub(item, "location_body_2", _vec(loop.location2))
        else:
            _sub(item, "socket_frame1", _socket_path(owner, loop.frame1))
            _sub(item, "socket_frame2", _socket_path(owner, loop.frame2))
            owned = [f for f in model.frames if f.owner == owner]
            if owned:
                holder = _sub(item, "frames")
                for frame in owned:
                    _write_frame(holder, frame)

    forces = _set(element, "ForceSet", "forceset")
    for muscle in model.muscles:
        _write_muscle(forces, model, muscle)
    for actuator in model.actuators:
        item = _sub(forces, "CoordinateActuator", name=actuator.name)
        _sub(item, "appliesForce", _bool(actuator.applies_force))
        _sub(item, "min_control", _fmt(actuator.min_control))
        _sub(item, "max_control", _fmt(actuator.max_control))
        _sub(item, "coordinate", actuator.coordinate)
        _sub(item, "optimal_force", _fmt(actuator.optimal_force))

    markers = _set(element, "MarkerSet", "markerset")
    for marker in model.markers:
        item = _sub(markers, "Marker", name=marker.name)
        _sub(item, "socket_parent_frame", marker.frame)
        _sub(item, "location", _vec(marker.location))
        _sub(item, "fixed", _bool(marker.fixed))

    component_frames = [f for f in model.frames if f.owner == "/componentset"]
    if component_frames:
        objects = _set(element, "ComponentSet", "componentset")
        for frame in component_frames:
            _write_frame(objects, frame)
    ET.indent(root, space="\t")
    return (
        '<?xml version="1.0" encoding="UTF-8" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    )


def _joints_in_file_order(model: Model) -> list[Joint]:
    """Joints in the order their coordinates appear in ``model.coordinates`` (the file's
    JointSet order), then the coordinate-less ones in tree order."""
    by_name = {joint.name: joint for joint in model.joints}
    ordered: list[Joint] = []
    for coordinate in model.coordinates:
        joint = by_name[coordinate.joint]
        if joint not in ordered:
            ordered.append(joint)
    ordered += [joint for joint in model.joints if joint not in ordered]
    return ordered


def write_osim(model: Model, path: str | os.PathLike[str]) -> None:
    """Write ``model`` as an OpenSim 4.6 ``.osim`` file (atomically)."""
    text = to_xml_string(model)
    with atomic_write(path, "w", encoding="utf-8") as handle:
        handle.write(text)
