"""Build ``configs/models/default.osim`` (model ``histact_default``) from OpenSim's gait2354.

The default model is OpenSim's generic 23-degree-of-freedom, 54-muscle gait model
(``gait2354.osim``, OpenSim 4 format, from opensim-core's test resources, Apache-2.0) with:

* the model renamed ``histact_default``;
* the bones' visual ``Mesh`` references kept, by the file names OpenSim ships with gait2354
  (``pelvis.vtp``, ``femur.vtp``, ... :data:`BONE_MESHES`), so the OpenSim GUI, which looks for
  them in its own Geometry folder (and in ``Geometry/`` beside the model), draws the bones; the
  project ships no ``.vtp`` file, and geometry cannot change any computed result. The ground's
  treadmill mesh is removed (not a bone, and not part of a lab's floor);
* a Plug-in-Gait marker set of 22 markers added (``fixed=false``, as OpenSim marker sets have),
  each placed on the landmark Vicon's Plug-in-Gait guide defines, in its body's frame.

Nothing else is touched: bodies, joints, coordinates, constraints, muscles and wrap objects are
copied element for element, so the model computes exactly what gait2354 computes.

The build uses only the standard library (``xml.etree``) so it runs anywhere; OpenSim 4.6 is the
oracle in ``tests/test_default_model.py``. The output is deterministic: running the script again
on the same source reproduces ``default.osim`` byte for byte (a test checks it).

Where each marker location comes from is written next to it below and tabulated in
``configs/models/README.md``. Locations are metres in the body frame; left markers are the right
ones mirrored through the sagittal plane (z -> -z), as gait2354's left bodies mirror its right.

Usage::

    .venv/bin/python configs/models/build_default_model.py \\
        --source /work/shared/reference/models/gait2354.osim --out configs/models/default.osim
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parents[2]
if str(PROJECT_ROOT) not in sys.path:  # running the file directly, not as a module
    sys.path.insert(0, str(PROJECT_ROOT))

from histact.errors import HistactError  # noqa: E402
from histact.io.atomic import atomic_write  # noqa: E402

MODEL_NAME = "histact_default"
#: The bone meshes of gait2354 (OpenSim's Geometry folder), referenced by name.
BONE_MESHES = (
    "sacrum.vtp", "pelvis.vtp", "l_pelvis.vtp", "femur.vtp", "tibia.vtp", "fibula.vtp",
    "talus.vtp", "foot.vtp", "bofoot.vtp", "l_femur.vtp", "l_tibia.vtp", "l_fibula.vtp",
    "l_talus.vtp", "l_foot.vtp", "l_bofoot.vtp", "hat_spine.vtp", "hat_jaw.vtp",
    "hat_skull.vtp", "hat_ribs.vtp",
)  # fmt: skip
# The date the model definition below was fixed. It is a constant, not today's date, so that
# re-running the script reproduces the committed file; change it when the definition changes.
BUILD_DATE = "2026-12-13"
SCRIPT_PATH = "configs/models/build_default_model.py"

# What the source must contain for this script to be meaningful (gait2354's figures).
EXPECTED_BODIES = (
    "pelvis",
    "femur_r",
    "tibia_r",
    "talus_r",
    "calcn_r",
    "toes_r",
    "femur_l",
    "tibia_l",
    "talus_l",
    "calcn_l",
    "toes_l",
    "torso",
)
EXPECTED_COORDINATES = 23
EXPECTED_MUSCLES = 54
MINIMUM_DOCUMENT_VERSION = 40000


@dataclass(frozen=True)
class MarkerSpec:
    """One model marker: OpenSim ``Marker`` (a Station on a PhysicalFrame, ``fixed=false``)."""

    name: str
    body: str
    location: tuple[float, float, float]
    landmark: str
    source: str
    side: str = "right"

    def mirrored(self) -> MarkerSpec:
        """The left-side counterpart of a right-side marker: R->L, ``_r``->``_l``, z -> -z."""
        if not self.name.startswith("R") or self.body.endswith("_l"):
            raise ValueError(f"{self.name} on {self.body} is not a right-side marker")
        x, y, z = self.location
        body = self.body[:-2] + "_l" if self.body.endswith("_r") else self.body
        source = f"mirror of {self.name} (z negated); {self.source}"
        return MarkerSpec("L" + self.name[1:], body, (x, y, -z), self.landmark, source, "left")


# Right-side markers. Sources (short names, full references in configs/models/README.md):
#   OSM-2354   opensim-models Gait2354_Simbody_Patellae/gait2354_Scale_MarkerSet.xml (gait2354's
#              own published scale marker set, same body frames as the source model);
#   OSM-S01    opensim-models Models/Gait2354_Simbody/subject01_simbody.osim (that set after
#              OpenSim's marker placer fitted it to a real static trial), used as a check;
#   RAJ-2015   opensim-models Models/RajagopalModel/Rajagopal2015.osim, whose torso carries the
#              same hat_spine/hat_jaw/hat_skull meshes and whose calcaneus has the same subtalar
#              joint location and mass properties as gait2354 (same frames);
#   G2354      the source model itself (joint centres, joint axes, muscle attachments).
RIGHT_MARKERS: tuple[MarkerSpec, ...] = (
    MarkerSpec(
        "RASI",
        "pelvis",
        (0.02, 0.03, 0.128),
        "anterior superior iliac spine (ASIS)",
        "OSM-2354 R.ASIS (0.02 0.03 0.128); OSM-S01 fitted it to (0.022 0.035 0.127) after "
        "removing the pelvis scale; 3.5 cm anterior of G2354 sar_r origin (on the ASIS)",
    ),
    MarkerSpec(
        "RPSI",
        "pelvis",
        (-0.16, 0.04, 0.045),
        "posterior superior iliac spine (PSIS)",
        "x, y of OSM-2354 V.Sacral (-0.16 0.04 0), the sacral marker midway between the PSIS "
        "(Plug-in-Gait SACR = PSIS midpoint); z from RAJ-2015 RPSI (z 0.045) and G2354 ercspn_r "
        "origin (z 0.0436, iliac crest beside the PSIS)",
    ),
    MarkerSpec(
        "RTHI",
        "femur_r",
        (0.01, -0.30, 0.06),
        "lateral thigh, lower third",
        "OSM-2354 R.Thigh.Rear (0.01 -0.30 0.06), a lateral thigh marker at 76% of the "
        "hip-knee distance (the lower third starts at 67%)",
    ),
    MarkerSpec(
        "RKNE",
        "femur_r",
        (-0.0098, -0.4086, 0.05),
        "lateral femoral epicondyle, on the knee flexion axis",
        "x, y: G2354 knee flexion axis, the femur-fixed centre about which the tibia turns over "
        "knee_angle 0 to -90 deg (least squares over the knee_r translation splines, computed "
        "with OpenSim, residual 0.3 mm); z: OSM-2354 R.Knee.Lat/R.Knee.Med at +/-0.05 (knee "
        "width 0.10). OSM-2354 R.Knee.Lat (0 -0.404 0.05) is 1.1 cm away",
    ),
    MarkerSpec(
        "RTIB",
        "tibia_r",
        (0.0, -0.3225, 0.05),
        "lateral shank, lower third",
        "derived: 3/4 of G2354's knee-ankle distance (ankle at tibia (0 -0.43 0)), as RAJ-2015 "
        "RTB3 sits at 74% of its shank; lateral offset 0.05 of OSM-2354 R.Shank.Upper (z 0.05) "
        "and R.Ankle.Lat (z 0.053); x 0 on the knee-ankle line",
    ),
    MarkerSpec(
        "RANK",
        "tibia_r",
        (-0.0051, -0.4385, 0.0479),
        "lateral malleolus, on the transmalleolar axis",
        "OSM-2354 R.Ankle.Lat (-0.005 -0.41 0.053) projected onto G2354's talocrural axis "
        "(through (0 -0.43 0), direction (-0.105 -0.174 0.979)); the published malleolus pair "
        "is parallel to that axis within 3 deg but 2.9 cm above it, while OSM-S01 fitted "
        "R.Ankle.Lat to (-0.005 -0.436 0.056), 0.8 cm from the projection",
    ),
    MarkerSpec(
        "RHEE",
        "calcn_r",
        (-0.02, 0.0297, 0.0),
        "posterior calcaneus, at the height of the toe marker",
        "x, z: OSM-2354 R.Heel (-0.02 0.02 0); y raised to RTOE's height, as Plug-in-Gait "
        "places the heel marker at the same height above the sole as the toe marker",
    ),
    MarkerSpec(
        "RTOE",
        "calcn_r",
        (0.1796, 0.0297, 0.0),
        "dorsum of the second metatarsal head, mid-foot side of the MTP joint",
        "x: G2354 mtp_r axis (through calcn (0.1788 -0.002 0.00108), direction (-0.581 0 "
        "0.814)) where it crosses z = 0; y: RAJ-2015 RTOE height 0.0297; z = 0, the second "
        "ray of the foot along calcn x through the heel (OSM-2354 R.Heel and R.Toe.Tip at z 0)",
    ),
    MarkerSpec(
        "RSHO",
        "torso",
        (-0.03, 0.44, 0.15),
        "acromio-clavicular joint",
        "OSM-2354 R.Acromium (-0.03 0.44 0.15); RAJ-2015 RACR is (-0.003 0.425 0.13)",
    ),
)

MIDLINE_MARKERS: tuple[MarkerSpec, ...] = (
    MarkerSpec(
        "C7",
        "torso",
        (-0.085, 0.435, 0.0),
        "spinous process of the 7th cervical vertebra",
        "RAJ-2015 C7 (-0.085 0.435 0.00165), z set to 0 (midline)",
        side="midline",
    ),
    MarkerSpec(
        "T10",
        "torso",
        (-0.1136, 0.203, 0.0),
        "spinous process of the 10th thoracic vertebra",
        "estimate, no published location: at STRN's height (the xiphoid lies at the T9-T10 "
        "level) and 0.22 m behind STRN (thorax depth at the xiphoid between marker centres)",
        side="midline",
    ),
    MarkerSpec(
        "CLAV",
        "torso",
        (0.04, 0.38, 0.0),
        "jugular notch, where the clavicles meet the sternum",
        "RAJ-2015 CLAV (0.04 0.38 0.017), z set to 0 (midline)",
        side="midline",
    ),
    MarkerSpec(
        "STRN",
        "torso",
        (0.1064, 0.203, 0.0),
        "xiphoid process of the sternum",
        "derived: y = C7 y - 0.232 (De Leva 1996 cervicale-xiphion length 242.1 mm for a "
        "1.741 m male, scaled to the model's 1.67 m); x on the sternum line through CLAV and "
        "OSM-2354 Sternum (0.07 0.30 0)",
        side="midline",
    ),
)

# The Plug-in-Gait order of the brief; the MarkerSet lists markers in this order.
MARKER_ORDER = (
    "LASI",
    "RASI",
    "LPSI",
    "RPSI",
    "LTHI",
    "RTHI",
    "LKNE",
    "RKNE",
    "LTIB",
    "RTIB",
    "LANK",
    "RANK",
    "LHEE",
    "RHEE",
    "LTOE",
    "RTOE",
    "C7",
    "T10",
    "CLAV",
    "STRN",
    "LSHO",
    "RSHO",
)


def plug_in_gait_markers() -> tuple[MarkerSpec, ...]:
    """All 22 markers in :data:`MARKER_ORDER`: right, their mirrors, and the midline markers."""
    by_name = {marker.name: marker for marker in MIDLINE_MARKERS}
    for marker in RIGHT_MARKERS:
        by_name[marker.name] = marker
        left = marker.mirrored()
        by_name[left.name] = left
    if sorted(by_name) != sorted(MARKER_ORDER):
        raise AssertionError(f"marker definitions {sorted(by_name)} != {sorted(MARKER_ORDER)}")
    return tuple(by_name[name] for name in MARKER_ORDER)


def format_number(value: float) -> str:
    """Shortest text that reads back as the same double; ``-0.0`` is written ``0``."""
    if value == 0:
        return "0"
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def provenance_comment(source: Path, document_version: str) -> str:
    """The XML comment written above the document: what this file is and how it was made."""
    # XML comments may not contain "--"; every line here is plain text.
    return (
        "<!--\n"
        f"\t{MODEL_NAME}: the histact project's default model (configs/models/default.osim).\n"
        f"\tGenerated on {BUILD_DATE} by {SCRIPT_PATH} from {source.name}\n"
        f"\t(OpenSim 4 format, document version {document_version}): OpenSim's generic 3D gait\n"
        "\tmodel gait2354 (23 degrees of freedom, 54 muscles), from opensim-core's test\n"
        "\tresources, distributed under the Apache License 2.0. Credits and publications of\n"
        "\tthe original are kept below.\n"
        "\tChanges from the source: the model is renamed; visual Mesh references (.vtp files\n"
        "\tthe project does not ship) are removed; 22 Plug-in-Gait markers are added to the\n"
        "\tMarkerSet (locations and their sources: configs/models/README.md). Bodies, joints,\n"
        "\tcoordinates, constraints, muscles and wrap objects are unchanged.\n"
        "\tDo not edit by hand: change the script and run it again.\n"
        "-->\n"
    )


def _indent(level: int) -> str:
    return "\n" + "\t" * level


def _marker_element(marker: MarkerSpec, level: int) -> list[ET.Element]:
    """A comment naming the landmark and its source, then the OpenSim 4 ``Marker`` element."""
    text = f"{marker.name} ({marker.side}): {marker.landmark}. Source: {marker.source}."
    if "--" in text:
        raise ValueError(f"{marker.name}: an XML comment may not contain '--'")
    note = ET.Comment(text)
    note.tail = _indent(level)
    element = ET.Element("Marker", {"name": marker.name})
    element.text = _indent(level + 1)
    element.tail = _indent(level)
    children = (
        (
            "Path to a Component that satisfies the Socket 'parent_frame' of type PhysicalFrame "
            "(description: The frame to which this station is fixed.).",
            "socket_parent_frame",
            f"/bodyset/{marker.body}",
        ),
        (
            "The fixed location of the station expressed in its parent frame.",
            "location",
            " ".join(format_number(v) for v in marker.location),
        ),
        (
            "Flag (true or false) specifying whether the marker is fixed in its parent frame "
            "during the marker placement step of scaling.  If false, the marker is free to move "
            "within its parent Frame to match its experimental counterpart.",
            "fixed",
            "false",
        ),
    )
    for position, (comment, tag, text) in enumerate(children):
        description = ET.Comment(comment)
        description.tail = _indent(level + 1)
        element.append(description)
        child = ET.SubElement(element, tag)
        child.text = text
        last = position == len(children) - 1
        child.tail = _indent(level) if last else _indent(level + 1)
    return [note, element]


def _check_source(source: Path, document: ET.Element, model: ET.Element) -> None:
    version = document.get("Version", "")
    if not version.isdigit() or int(version) < MINIMUM_DOCUMENT_VERSION:
        raise HistactError(
            source,
            f"document version {version or '(none)'} is older than OpenSim 4 "
            f"({MINIMUM_DOCUMENT_VERSION}); re-save the model with OpenSim 4",
        )
    bodies = [body.get("name") for body in model.iterfind("./BodySet/objects/Body")]
    missing = [name for name in EXPECTED_BODIES if name not in bodies]
    if missing:
        raise HistactError(source, f"not gait2354: bodies {', '.join(missing)} are missing")
    coordinates = model.findall("./JointSet/objects/*/coordinates/Coordinate")
    if len(coordinates) != EXPECTED_COORDINATES:
        raise HistactError(
            source, f"not gait2354: {len(coordinates)} coordinates, {EXPECTED_COORDINATES} expected"
        )
    muscles = model.findall("./ForceSet/objects/Thelen2003Muscle")
    if len(muscles) != EXPECTED_MUSCLES:
        raise HistactError(
            source, f"not gait2354: {len(muscles)} muscles, {EXPECTED_MUSCLES} expected"
        )
    if model.find("./MarkerSet/objects/Marker") is not None:
        raise HistactError(source, "the source already has markers; expected an empty MarkerSet")


def build_default_model(source: Path) -> str:
    """The text of ``default.osim`` built from the gait2354 file ``source`` (nothing written)."""
    try:
        parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
        document = ET.parse(source, parser=parser).getroot()
    except ET.ParseError as error:
        raise HistactError(source, f"not readable XML: {error}") from error
    model = document.find("Model")
    if document.tag != "OpenSimDocument" or model is None:
        raise HistactError(source, "not an OpenSim model: no <OpenSimDocument><Model>")
    _check_source(source, document, model)

    model.set("name", MODEL_NAME)

    # Visual geometry only: the bones kept by name, anything else (the treadmill) removed;
    # neither can change any computed quantity.
    for attached in model.iter("attached_geometry"):
        for mesh in attached.findall("Mesh"):
            if (mesh.findtext("mesh_file") or "").strip() not in BONE_MESHES:
                attached.remove(mesh)
        if len(attached) == 0:
            attached.text = None

    marker_set = model.find("MarkerSet")
    objects = marker_set.find("objects")
    level = 4  # OpenSimDocument > Model > MarkerSet > objects > Marker
    objects.text = _indent(level)
    elements: list[ET.Element] = []
    for marker in plug_in_gait_markers():
        elements.extend(_marker_element(marker, level))
    elements[-1].tail = _indent(level - 1)
    objects.extend(elements)

    body = ET.tostring(document, encoding="unicode")
    header = '<?xml version="1.0" encoding="UTF-8" ?>\n'
    return header + provenance_comment(source, document.get("Version")) + body + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=(
            "Build the histact default model (gait2354 + Plug-in-Gait markers) from OpenSim's "
            "gait2354.osim. The output is deterministic."
        )
    )
    parser.add_argument(
        "--source",
        type=Path,
        default=PROJECT_ROOT.parent / "shared" / "reference" / "models" / "gait2354.osim",
        help="gait2354.osim in OpenSim 4 format (default: ../shared/reference/models/)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "default.osim",
        help="where to write the model (default: configs/models/default.osim)",
    )
    args = parser.parse_args(argv)
    try:
        if not args.source.is_file():
            raise HistactError(args.source, "no such file")
        text = build_default_model(args.source)
    except HistactError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    with atomic_write(args.out, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    print(f"wrote {args.out} ({len(plug_in_gait_markers())} markers)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
