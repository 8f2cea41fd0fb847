"""Read and write OpenSim ExternalLoads ``.xml`` files (OpenSim's ``ExternalLoads`` and
``ExternalForce`` classes, document Version 40000).

An ExternalLoads file names a data file (a .mot/.sto with force, point and torque columns) and
lists ExternalForce entries. Each entry says which body the force acts on and in which frames the
force and its point are expressed, and gives the column *prefixes* ("identifiers") of the data
file: ``force_identifier`` ``1_ground_force_v`` picks the columns ``1_ground_force_vx``,
``1_ground_force_vy`` and ``1_ground_force_vz``. The layout written (Version="40000")::

    <OpenSimDocument Version="40000">
      <ExternalLoads name="...">
        <objects>
          <ExternalForce name="...">
            <appliesForce>true</appliesForce>
            <applied_to_body>calcn_r</applied_to_body>
            <force_expressed_in_body>ground</force_expressed_in_body>
            <point_expressed_in_body>ground</point_expressed_in_body>
            <force_identifier>1_ground_force_v</force_identifier>
            <point_identifier>1_ground_force_p</point_identifier>
            <torque_identifier>1_ground_torque_</torque_identifier>
            <data_source_name>Unassigned</data_source_name>
          </ExternalForce>
        </objects>
        <groups />
        <datafile>grf.mot</datafile>
      </ExternalLoads>
    </OpenSimDocument>

Reading also accepts a bare ``<ExternalLoads>`` root and pre-4.0 files, whose ``isDisabled``
flag is the opposite of ``appliesForce``; elements OpenSim 4 no longer has
(``external_loads_model_kinematics_file``, ``lowpass_cutoff_frequency_for_load_kinematics``)
are ignored. Missing optional elements take OpenSim's defaults; ``applied_to_body`` and
``force_identifier`` are required.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from histact.errors import HistactError
from histact.io import opensim_xml
from histact.io.atomic import atomic_write

DOCUMENT_VERSION = "40000"

# OpenSim's defaults for the optional ExternalForce properties.
_DEFAULTS = {
    "force_expressed_in_body": "ground",
    "point_expressed_in_body": "ground",
    "point_identifier": "",
    "torque_identifier": "",
    "data_source_name": "Unassigned",
}
_REQUIRED = ("applied_to_body", "force_identifier")


#: ``applied_to_body`` that ``histact import`` writes for a plate until a body is assigned
#: (OpenSim fails loudly on it; histact's inverse dynamics assigns such plates to the feet).
PLACEHOLDER_BODY = "PLACEHOLDER_BODY_assign_before_use"


@dataclass(frozen=True)
class ExternalForce:
    """One OpenSim ``ExternalForce``: a force (and point, torque) from data-file columns."""

    name: str
    applied_to_body: str
    force_identifier: str
    point_identifier: str = ""
    torque_identifier: str = ""
    force_expressed_in_body: str = "ground"
    point_expressed_in_body: str = "ground"
    data_source_name: str = "Unassigned"
    applies_force: bool = True


@dataclass(frozen=True)
class ExternalLoads:
    """An OpenSim ``ExternalLoads`` set: its forces and the data file they read.

    ``datafile`` is kept as written (OpenSim resolves a relative name against the directory of
    the XML file; :meth:`datafile_path` does the same).
    """

    forces: tuple[ExternalForce, ...]
    datafile: str = ""
    name: str = "externalloads"

    def datafile_path(self, xml_path: str | os.PathLike[str]) -> Path | None:
        """The data file, relative names taken from the XML file's directory."""
        if not self.datafile:
            return None
        path = Path(self.datafile)
        return path if path.is_absolute() else Path(xml_path).parent / path


def read_external_loads(path: str | os.PathLike[str]) -> ExternalLoads:
    """Read an ExternalLoads .xml file; :class:`HistactError` naming the file if it is wrong."""
    source = Path(path)
    if not source.is_file():
        raise HistactError(source, "no such file")
    document = opensim_xml.parse_file(source)
    root = document.root
    if root.tag == "ExternalLoads":
        loads_element = root
    elif root.tag == "OpenSimDocument":
        loads_element = root.find("ExternalLoads")
        if loads_element is None:
            raise HistactError(source, "has no <ExternalLoads> element under <OpenSimDocument>")
    else:
        raise HistactError(
            source, f"is not an OpenSim ExternalLoads file (root element <{root.tag}>)"
        )

    objects = loads_element.find("objects")
    force_elements = [] if objects is None else objects.findall("ExternalForce")
    if objects is not None:
        others = sorted({child.tag for child in objects if child.tag != "ExternalForce"})
        if others:
            old = " (an OpenSim 2.x force set, which OpenSim 4 refuses too)" * (
                "PrescribedForce" in others
            )
            raise HistactError(
                source,
                f"<objects> holds {', '.join(others)}{old}; only ExternalForce is read: name "
                "an ExternalLoads file of ExternalForces instead",
            )
    forces = tuple(
        _read_force(document, element, number)
        for number, element in enumerate(force_elements, start=1)
    )
    names = [force.name for force in forces]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise HistactError(source, f"ExternalForce names repeat: {', '.join(duplicates)}")
    return ExternalLoads(
        forces=forces,
        datafile=document.text(loads_element, "datafile", ""),
        name=loads_element.get("name", "externalloads"),
    )


def _read_force(document: opensim_xml.Document, element: ET.Element, number: int):
    name = element.get("name")
    label = f"ExternalForce {name!r}" if name else f"ExternalForce number {number}"
    if not name:
        raise HistactError(document.source, f"{label} has no name attribute")
    values: dict[str, str] = {}
    for tag in _REQUIRED:
        value = document.text(element, tag, None)
        if not value:
            raise HistactError(document.source, f"{label} has no <{tag}>")
        values[tag] = value
    for tag, default in _DEFAULTS.items():
        value = document.text(element, tag, default)
        # An empty frame or source name means OpenSim's default; an empty identifier means
        # "no such columns" (no point: the body origin; no torque: zero).
        values[tag] = value if value or tag.endswith("_identifier") else default
    # Property<bool> appliesForce; before 4.0 the opposite flag isDisabled.
    if element.find("appliesForce") is not None:
        applies_force = document.boolean(element, "appliesForce", True)
    else:
        applies_force = not document.boolean(element, "isDisabled", False)
    return ExternalForce(name=name, applies_force=applies_force, **values)


def external_loads_xml(loads: ExternalLoads) -> str:
    """The file text of ``loads`` (OpenSim 4 layout, Version 40000, tab-indented)."""
    document = ET.Element("OpenSimDocument", Version=DOCUMENT_VERSION)
    loads_element = ET.SubElement(document, "ExternalLoads", name=loads.name)
    objects = ET.SubElement(loads_element, "objects")
    for force in loads.forces:
        element = ET.SubElement(objects, "ExternalForce", name=force.name)
        for tag, value in (
            ("appliesForce", "true" if force.applies_force else "false"),
            ("applied_to_body", force.applied_to_body),
            ("force_expressed_in_body", force.force_expressed_in_body),
            ("point_expressed_in_body", force.point_expressed_in_body),
            ("force_identifier", force.force_identifier),
            ("point_identifier", force.point_identifier),
            ("torque_identifier", force.torque_identifier),
            ("data_source_name", force.data_source_name),
        ):
            ET.SubElement(element, tag).text = value
    ET.SubElement(loads_element, "groups")
    ET.SubElement(loads_element, "datafile").text = loads.datafile
    ET.indent(document, space="\t")
    body = ET.tostring(document, encoding="unicode", short_empty_elements=True)
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + body + "\n"


def write_external_loads(path: str | os.PathLike[str], loads: ExternalLoads) -> None:
    """Write ``loads`` as an OpenSim ExternalLoads .xml file, atomically."""
    names = [force.name for force in loads.forces]
    if len(set(names)) != len(names):
        raise HistactError(path, "ExternalForce names must be unique")
    for force in loads.forces:
        if not force.name or not force.applied_to_body or not force.force_identifier:
            raise HistactError(
                path,
                f"ExternalForce {force.name!r} needs a name, applied_to_body and force_identifier",
            )
    text = external_loads_xml(loads)
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
