"""OpenSim 3.x model documents read as OpenSim 4.6 upgrades them on load.

OpenSim 4 reads a document of ``Version`` 30000 to 39999 by rewriting the XML of each object
before reading its properties (``updateFromXMLNode`` of ``Model``, ``Body``, ``Joint``,
``Coordinate``, ``Marker``, ``PathPoint``, ``Force``, ``Constraint``, ``Component``;
``XMLDocument::updateConnectors30508``). :func:`upgrade_model` makes the same rewrites on the
element tree, so that the 4.x reader of :mod:`histact.model.osim` then reads the model OpenSim
4.6 builds:

* the body named ``ground`` leaves the BodySet and becomes ``<Ground>`` (its wrap objects
  kept); ``inertia_xx`` … ``inertia_yz`` become one ``<inertia>`` (xx yy zz xy xz yz);
* each body's ``<Joint><SomeJoint>`` moves to a ``<JointSet>`` (in BodySet order, which is then
  OpenSim's coordinate order). Its ``parent_body``, ``location_in_parent`` and
  ``orientation_in_parent`` become a ``PhysicalOffsetFrame`` ``<parent>_offset`` on the parent
  body, its ``location`` and ``orientation`` a ``<child>_offset`` on the child, both owned by
  the joint and named by ``socket_parent_frame`` / ``socket_child_frame``; its
  ``<CoordinateSet>`` becomes ``<coordinates>`` (``motion_type`` dropped: OpenSim 4 derives it
  from the joint);
* markers' and path points' ``<body>`` become ``socket_parent_frame`` (``/bodyset/<body>``,
  ``/ground``);
* forces' ``isDisabled`` becomes ``appliesForce`` (negated), constraints' ``isDisabled``
  ``isEnforced`` (negated); an unnamed constraint is named after its class in lower case
  (``Component::updateFromXMLNode``);
* ``PointConstraint``'s ``body_1``/``body_2`` become ``socket_body_1``/``socket_body_2``;
  ``WeldConstraint``'s ``body_N`` with ``location_body_N``/``orientation_body_N`` become
  ``socket_frameN``: the body itself where both are zero, else an offset frame
  ``<body>_offset`` owned by the constraint (as OpenSim 4.6 writes the upgraded model);
* the values it moves into new elements (inertia, joint and weld offset frames) are written
  with 6 significant digits, as OpenSim's conversion writes them (a C++ stream's default
  precision: an ``orientation_in_parent`` of 3.14159265 becomes 3.14159);
* a ``Thelen2003Muscle``'s ``min_control`` of 0 is dropped (OpenSim 4.6 reads it as its
  default, 0.01: 4.x refuses a minimum control below the minimum activation);
* visual-only 3.x elements (``VisibleObject``, ``DisplayGeometry``, ``GeometrySet``) are
  dropped.

:func:`upgrade_markers` does the marker part for a stand-alone ``<MarkerSet>`` (the marker set
files of OpenSim's example setups are 2.x/3.x documents with ``<body>``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

from histact.io.opensim_xml import Document

#: The first document version of OpenSim 3; older documents are refused.
OPENSIM3_VERSION = 30000
#: Documents below this version are upgraded here (OpenSim 4.0 writes 40000).
OPENSIM4_VERSION = 40000

VISUAL_3X = ("VisibleObject", "DisplayGeometry", "GeometrySet")
PATH_POINTS = ("PathPoint", "ConditionalPathPoint", "MovingPathPoint")
INERTIA_TAGS = ("inertia_xx", "inertia_yy", "inertia_zz", "inertia_xy", "inertia_xz", "inertia_yz")


def _frame_path(body: str) -> str:
    body = body.strip()
    return "/ground" if body == "ground" else f"/bodyset/{body}"


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attributes) -> ET.Element:
    child = ET.SubElement(parent, tag, attributes)
    if text is not None:
        child.text = text
    return child


def _rename(element: ET.Element, old: str, new: str, text=None) -> None:
    child = element.find(old)
    if child is None:
        return
    child.tag = new
    if text is not None:
        child.text = text(child.text or "")


def _drop_visuals(element: ET.Element) -> int:
    dropped = 0
    for parent in element.iter():
        for child in list(parent):
            if child.tag in VISUAL_3X:
                parent.remove(child)
                dropped += 1
    return dropped


def _socket_from_body(element: ET.Element, tag: str = "body", socket: str = "socket_parent_frame"):
    child = element.find(tag)
    if child is None or element.find(socket) is not None:
        return
    child.tag = socket
    child.text = _frame_path(child.text or "")


def upgrade_markers(marker_set: ET.Element) -> None:
    """3.x markers (``<body>``) to 4.x (``socket_parent_frame``), visual elements dropped."""
    _drop_visuals(marker_set)
    for marker in marker_set.iter("Marker"):
        _socket_from_body(marker)


def _negate(text: str) -> str:
    return "false" if text.strip().lower() == "true" else "true"


def _offset_frame(parent: ET.Element, name: str, body: str, translation: str, orientation: str):
    frame = _sub(parent, "PhysicalOffsetFrame", name=name)
    _sub(frame, "socket_parent", _frame_path(body))
    _sub(frame, "translation", translation)
    _sub(frame, "orientation", orientation)
    return frame


def _six_digits(text: str) -> str:
    """Numbers as OpenSim's upgrade writes the values it converts (a ``Vec3``/``Vec6`` put
    into a new element through a C++ stream: 6 significant digits, so that a 3.x orientation
    of 3.14159265 becomes 3.14159)."""
    out = []
    for token in text.replace(",", " ").split():
        try:
            out.append(format(float(token), ".6g"))
        except ValueError:
            out.append(token)  # left for the reader to name
    return " ".join(out)


def _vector_text(element: ET.Element, tag: str) -> str:
    child = element.find(tag)
    text = "" if child is None else _six_digits(child.text or "")
    return text or "0 0 0"


def _is_zero(text: str) -> bool:
    try:
        return all(float(v) == 0.0 for v in text.split())
    except ValueError:
        return False


def _upgrade_joint(body_name: str, holder: ET.Element) -> ET.Element | None:
    """The 4.x joint for the ``<Joint>`` element of a 3.x body (None for an empty one)."""
    inner = [child for child in holder if isinstance(child.tag, str)]
    if not inner:
        return None
    old = inner[0]
    parent_element = old.find("parent_body")
    parent = (parent_element.text or "").strip() if parent_element is not None else ""
    joint = ET.Element(old.tag, {"name": old.get("name", "")})
    _sub(joint, "socket_parent_frame", f"{parent}_offset")
    _sub(joint, "socket_child_frame", f"{body_name}_offset")
    coordinates = _sub(joint, "coordinates")
    for coordinate in Document.objects(old.find("CoordinateSet")):
        for unused in coordinate.findall("motion_type"):
            coordinate.remove(unused)
        coordinates.append(coordinate)
    frames = _sub(joint, "frames")
    _offset_frame(
        frames,
        f"{parent}_offset",
        parent,
        _vector_text(old, "location_in_parent"),
        _vector_text(old, "orientation_in_parent"),
    )
    _offset_frame(
        frames,
        f"{body_name}_offset",
        body_name,
        _vector_text(old, "location"),
        _vector_text(old, "orientation"),
    )
    moved = {
        "parent_body",
        "location_in_parent",
        "orientation_in_parent",
        "location",
        "orientation",
        "CoordinateSet",
    }
    for child in old:
        if child.tag not in moved:
            joint.append(child)  # SpatialTransform, reverse, ...
    return joint


def _upgrade_constraint(constraint: ET.Element) -> None:
    if not constraint.get("name"):
        constraint.set("name", constraint.tag.lower())
    _rename(constraint, "isDisabled", "isEnforced", _negate)
    if constraint.tag == "PointConstraint":
        for n in ("1", "2"):
            _socket_from_body(constraint, f"body_{n}", f"socket_body_{n}")
    elif constraint.tag == "WeldConstraint":
        frames = None
        for n in ("1", "2"):
            body = constraint.find(f"body_{n}")
            if body is None:
                continue
            name = (body.text or "").strip()
            constraint.remove(body)
            location = _vector_text(constraint, f"location_body_{n}")
            orientation = _vector_text(constraint, f"orientation_body_{n}")
            for tag in (f"location_body_{n}", f"orientation_body_{n}"):
                for old in constraint.findall(tag):
                    constraint.remove(old)
            if _is_zero(location) and _is_zero(orientation):
                _sub(constraint, f"socket_frame{n}", _frame_path(name))
                continue
            if frames is None:
                frames = constraint.find("frames")
                if frames is None:
                    frames = _sub(constraint, "frames")
            _offset_frame(frames, f"{name}_offset", name, location, orientation)
            _sub(constraint, f"socket_frame{n}", f"{name}_offset")


def upgrade_model(model: ET.Element, version: int) -> list[str]:
    """Rewrite a 3.x ``<Model>`` element in place into the 4.x layout (see the module
    docstring). Returns notes for ``Model.ignored``."""
    notes = [
        f"OpenSim 3.x document (Version {version}) upgraded on load as OpenSim 4.6 does "
        "(joints out of bodies, sockets for <body>, isDisabled negated)"
    ]
    if _drop_visuals(model):
        notes.append("3.x visual elements (VisibleObject, DisplayGeometry) ignored")
    body_set = model.find("BodySet")
    bodies = Document.objects(body_set)
    joints = []
    for body in bodies:
        name = body.get("name", "")
        values = [body.find(tag) for tag in INERTIA_TAGS]
        if any(v is not None for v in values) and body.find("inertia") is None:
            text = _six_digits(
                " ".join(((v.text or "0").strip() if v is not None else "0") for v in values)
            )
            for v in values:
                if v is not None:
                    body.remove(v)
            _sub(body, "inertia", text)
        for holder in body.findall("Joint"):
            body.remove(holder)
            joint = _upgrade_joint(name, holder)
            if joint is not None:
                joints.append(joint)
        if name == "ground":
            body_set.find("objects").remove(body)
            ground = model.find("Ground")
            if ground is None:
                ground = ET.Element("Ground", {"name": "ground"})
                model.insert(0, ground)
            wraps = body.find("WrapObjectSet")
            if wraps is not None:
                ground.append(wraps)
    if joints:
        joint_set = model.find("JointSet")
        if joint_set is None:
            joint_set = ET.Element("JointSet", {"name": "jointset"})
            model.insert(list(model).index(body_set) + 1, joint_set)
            _sub(joint_set, "groups")
        objects = joint_set.find("objects")
        if objects is None:
            objects = ET.Element("objects")
            joint_set.insert(0, objects)
        for joint in joints:
            objects.append(joint)
    for marker_set in model.findall("MarkerSet"):
        upgrade_markers(marker_set)
    for force in Document.objects(model.find("ForceSet")):
        _rename(force, "isDisabled", "appliesForce", _negate)
        if force.tag == "Thelen2003Muscle":
            # OpenSim 3's min_control of 0 is below OpenSim 4's minimum_activation (0.01),
            # which 4.x refuses: OpenSim 4.6 reads a 3.x 0 as its default, 0.01 (other values
            # are kept, as it keeps them; measured with OpenSim 4.6)
            for control in force.findall("min_control"):
                if _is_zero(control.text or "x"):
                    force.remove(control)
    for tag in PATH_POINTS:
        for point in model.iter(tag):
            _socket_from_body(point)
    for constraint in Document.objects(model.find("ConstraintSet")):
        _upgrade_constraint(constraint)
    return notes
