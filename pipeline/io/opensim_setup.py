"""OpenSim tool setups in and out: InverseKinematicsTool, InverseDynamicsTool and AnalyzeTool
with a StaticOptimization analysis (the ScaleTool setup is read by
:func:`histact.algorithms.scale.read_scale_setup`).

**In.** :func:`read_ik_setup`, :func:`read_id_setup` and :func:`read_so_setup` read a setup
through :mod:`histact.io.opensim_xml` into a plain record of what the tool would do: every
input file, with relative names taken from the setup file's folder (as OpenSim's GUI and
ScaleTool take them; OpenSim's IK, ID and Analyze tools run from the API take the model
relative to the working directory, which is the same when run from the setup's folder), the
time range, the filter, the task set, the reserve files, the optimization's parameters. The
spellings of OpenSim 2.x-3.x documents (Version 20302, 30000: the same property names; the
2.x ``IKTool`` with its ``IKTrialSet``) and 4.x (40000 and later) are read alike. What a setup
asks for that histact does not do differently but does not do at all is refused, naming the
setup; parameters histact reads but whose effect it reaches otherwise (the assembler's
accuracy, the optimizer's convergence criterion) are kept in ``notes``.

**Out.** :func:`ik_setup_xml`, :func:`id_setup_xml`, :func:`so_setup_xml` and
:func:`force_set_xml` write the setups (document Version 40000) that make OpenSim 4 (GUI or
``opensim-cmd run-tool``) reproduce a histact run; the stages' ``write`` call them with file
names relative to the setup's folder and the results named ``<stem>_opensim...`` so that
running the setup next to histact's files overwrites none of them.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.errors import HistactError
from histact.io import opensim_xml

PathLike = str | os.PathLike[str]
DOCUMENT_VERSION = "40000"
_UNASSIGNED = ("", "Unassigned")

__all__ = [
    "IDToolSetup",
    "IKToolSetup",
    "SOToolSetup",
    "force_set_xml",
    "id_setup_xml",
    "ik_setup_xml",
    "read_id_setup",
    "read_ik_setup",
    "read_so_setup",
    "relative_name",
    "so_setup_xml",
]


# =============================================================================================
# In
# =============================================================================================


@dataclass(frozen=True)
class IKToolSetup:
    """An ``InverseKinematicsTool`` setup. Files are absolute or relative to the working
    directory (resolved from the setup's folder); None where the setup names none.
    ``time_range`` is None for OpenSim's default (the whole marker file); ``has_tasks`` whether
    it holds an ``IKTaskSet`` (inline or ``file=``); ``output_motion_file`` where OpenSim
    writes the motion (relative to the setup's folder), ``results_directory`` where it writes
    the marker errors."""

    source: Path
    name: str
    model_file: Path | None
    marker_file: Path | None
    coordinate_file: Path | None
    time_range: tuple[float, float] | None
    has_tasks: bool
    accuracy: float
    constraint_weight: float
    output_motion_file: Path | None
    results_directory: Path
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class IDToolSetup:
    """An ``InverseDynamicsTool`` setup: model, coordinates and ExternalLoads files, the time
    range (None: the whole file), the coordinates' low-pass cut-off (None: no filter, OpenSim's
    -1), the forces excluded, and where OpenSim writes the generalized forces
    (``output_gen_force_file``, a name in ``results_directory``)."""

    source: Path
    name: str
    model_file: Path | None
    coordinates_file: Path | None
    external_loads_file: Path | None
    time_range: tuple[float, float] | None
    lowpass_hz: float | None
    forces_to_exclude: tuple[str, ...]
    output_gen_force_file: str | None
    results_directory: Path
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class SOToolSetup:
    """An ``AnalyzeTool`` setup with a ``StaticOptimization`` analysis: model, coordinates,
    ExternalLoads and reserve (``force_set_files``) files, the time range (the tool's
    initial/final time within the analysis' start/end time), the low-pass cut-off (None: no
    filter), the activation exponent, and where OpenSim writes ``<name>_StaticOptimization_*``.
    """

    source: Path
    name: str
    model_file: Path | None
    coordinates_file: Path | None
    external_loads_file: Path | None
    force_set_files: tuple[Path, ...]
    time_range: tuple[float, float] | None
    lowpass_hz: float | None
    activation_exponent: float
    step_interval: int
    results_directory: Path
    notes: tuple[str, ...] = ()


class _Reader:
    """A tool element of a setup and typed reads of its properties (OpenSim's deprecated
    PropertyBool for flags, as the tools declare them)."""

    def __init__(self, path: PathLike, tags: Sequence[str], what: str):
        self.path = Path(path)
        if not self.path.is_file():
            raise HistactError(self.path, "no such file (an OpenSim setup)")
        self.document = opensim_xml.parse_file(self.path)
        root = self.document.root
        for tag in tags:
            element = root if root.tag == tag else root.find(tag)
            if element is not None:
                self.tool, self.tag = element, tag
                break
        else:
            found = root.tag if root.tag != "OpenSimDocument" else _first_child_tag(root)
            raise HistactError(self.path, f"is not an OpenSim {what} setup (it holds <{found}>)")
        self.folder = self.path.parent
        self.notes: list[str] = []
        self.holders = [self.tool]

    def element(self, tag: str) -> ET.Element | None:
        for holder in self.holders:
            found = holder.find(tag)
            if found is not None:
                return found
        return None

    def holder(self, tag: str) -> ET.Element:
        return next((h for h in self.holders if h.find(tag) is not None), self.tool)

    def text(self, tag: str) -> str:
        return self.document.text(self.holder(tag), tag, "") or ""

    def file(self, tag: str) -> Path | None:
        """A file property: None when empty or ``Unassigned``, else relative to the setup."""
        value = self.text(tag)
        if value in _UNASSIGNED:
            return None
        path = Path(value)
        return path if path.is_absolute() else self.folder / path

    def files(self, tag: str) -> tuple[Path, ...]:
        names = self.document.strings(self.holder(tag), tag)
        return tuple(
            Path(n) if Path(n).is_absolute() else self.folder / n
            for n in names
            if n not in _UNASSIGNED
        )

    def number(self, tag: str, default: float) -> float:
        return self.document.double(self.holder(tag), tag, default)

    def flag(self, tag: str, default: bool, element: ET.Element | None = None) -> bool:
        return self.document.legacy_boolean(
            element if element is not None else self.holder(tag), tag, default
        )

    def time_range(self, tag: str = "time_range") -> tuple[float, float] | None:
        if not self.text(tag):
            return None
        values = self.document.doubles(self.holder(tag), tag, 2)
        return self.checked_range(values[0], values[1], f"<{tag}>")

    def checked_range(self, start: float, end: float, what: str) -> tuple[float, float] | None:
        if math.isnan(start) or math.isnan(end):
            raise HistactError(self.path, f"{what} is not two numbers")
        if start > end:
            raise HistactError(self.path, f"{what} starts at {start:g} s, after its end {end:g} s")
        if math.isinf(start) and math.isinf(end):
            return None  # OpenSim's default: the whole file
        return (start, end)

    def lowpass(self) -> float | None:
        tag = "lowpass_cutoff_frequency_for_coordinates"
        value = self.number(tag, -1.0)
        if math.isnan(value):
            raise HistactError(self.path, f"<{tag}> is not a number")
        return value if value > 0 else None  # OpenSim: negative (or zero) means no filter

    def results_directory(self) -> Path:
        value = self.text("results_directory") or "."
        path = Path(value)
        return path if path.is_absolute() else self.folder / path

    def ignore_input_directory(self) -> None:
        if self.text("input_directory") not in _UNASSIGNED:
            self.notes.append(
                "input_directory is not used (OpenSim 4's tools do not use it either): relative "
                "file names are taken from the setup's folder"
            )

    def refuse(self, message: str) -> HistactError:
        return HistactError(self.path, f"<{self.tag} name={self.name!r}>: {message}")

    @property
    def name(self) -> str:
        return self.tool.get("name", "") or self.path.stem


def _first_child_tag(root: ET.Element) -> str:
    return next((c.tag for c in root if isinstance(c.tag, str)), "nothing")


def read_ik_setup(path: PathLike) -> IKToolSetup:
    """An OpenSim ``InverseKinematicsTool`` setup (4.x, 3.x; the 2.x ``IKTool``, whose
    ``IKTrialSet`` holds the trial's files, as OpenSim upgrades it: the first trial's)."""
    reader = _Reader(path, ("InverseKinematicsTool", "IKTool"), "InverseKinematicsTool")
    if reader.tag == "IKTool":
        trials = opensim_xml.Document.objects(reader.tool.find("IKTrialSet"))
        reader.holders = [*trials[:1], reader.tool]
        if len(trials) > 1:
            reader.notes.append(f"{len(trials)} IKTrials: only the first is read, as OpenSim")
    reader.ignore_input_directory()
    accuracy = reader.number("accuracy", 1e-5)
    weight = reader.number("constraint_weight", math.inf)
    if math.isfinite(weight):
        reader.notes.append(
            f"constraint_weight {weight:g}: histact enforces the model's constraints exactly "
            "(OpenSim's Infinity)"
        )
    reader.notes.append(
        f"accuracy {accuracy:g}: histact solves each frame until no coordinate moves more "
        "than its step tolerance (ik.step_tolerance)"
    )
    output = reader.file("output_motion_file")
    return IKToolSetup(
        source=reader.path,
        name=reader.name,
        model_file=reader.file("model_file"),
        marker_file=reader.file("marker_file"),
        coordinate_file=reader.file("coordinate_file"),
        time_range=reader.time_range(),
        has_tasks=reader.element("IKTaskSet") is not None,
        accuracy=accuracy,
        constraint_weight=weight,
        output_motion_file=output,
        results_directory=reader.results_directory(),
        notes=tuple(reader.notes),
    )


#: ``forces_to_exclude`` entries that exclude every muscle (OpenSim's group names).
_MUSCLE_GROUPS = ("muscles", "actuators", "all")


def read_id_setup(path: PathLike) -> IDToolSetup:
    """An OpenSim ``InverseDynamicsTool`` setup (Version 20302 and later)."""
    reader = _Reader(path, ("InverseDynamicsTool",), "InverseDynamicsTool")
    reader.ignore_input_directory()
    excluded = tuple(reader.document.strings(reader.tool, "forces_to_exclude"))
    if not any(name.lower() in _MUSCLE_GROUPS for name in excluded):
        reader.notes.append(
            f"forces_to_exclude {' '.join(excluded) or '(none)'}: OpenSim applies the model "
            "forces not excluded (muscles at their default state); histact applies none"
        )
    return IDToolSetup(
        source=reader.path,
        name=reader.name,
        model_file=reader.file("model_file"),
        coordinates_file=reader.file("coordinates_file"),
        external_loads_file=reader.file("external_loads_file"),
        time_range=reader.time_range(),
        lowpass_hz=reader.lowpass(),
        forces_to_exclude=excluded,
        output_gen_force_file=reader.text("output_gen_force_file") or None,
        results_directory=reader.results_directory(),
        notes=tuple(reader.notes),
    )


def read_so_setup(path: PathLike) -> SOToolSetup:
    """An OpenSim ``AnalyzeTool`` setup whose ``AnalysisSet`` holds a ``StaticOptimization``
    that is on. Refused (naming the setup): no such analysis, ``replace_force_set`` true,
    ``use_model_force_set`` or ``use_muscle_physiology`` false (OpenSim then optimizes other
    actuators or forces than the muscles' physiology gives), a ``states_file`` instead of a
    ``coordinates_file``."""
    reader = _Reader(path, ("AnalyzeTool",), "AnalyzeTool")
    document = reader.document
    analyses = document.objects(reader.tool.find("AnalysisSet"))
    found = [a for a in analyses if a.tag == "StaticOptimization"]
    active = [a for a in found if reader.flag("on", True, a)]
    if not active:
        raise reader.refuse(
            "no StaticOptimization analysis that is on in its AnalysisSet"
            + (f" (it holds {', '.join(a.tag for a in analyses)})" if analyses else "")
        )
    so = active[0]
    others = sorted({a.tag for a in analyses if a is not so and reader.flag("on", True, a)})
    if others:
        reader.notes.append(f"other analyses not run by histact so: {', '.join(others)}")
    if reader.flag("replace_force_set", False):
        raise reader.refuse(
            "replace_force_set is true: OpenSim would drop the model's muscles for the force "
            "set files' actuators; histact's static optimization keeps the muscles"
        )
    if not reader.flag("use_model_force_set", True, so):
        raise reader.refuse(
            "its StaticOptimization has use_model_force_set false: OpenSim then optimizes "
            "coordinate actuators instead of the model's muscles, which histact does not do"
        )
    if not reader.flag("use_muscle_physiology", True, so):
        raise reader.refuse(
            "its StaticOptimization has use_muscle_physiology false (forces without the "
            "force-length-velocity curves), which histact does not compute"
        )
    if reader.file("states_file") is not None:
        raise reader.refuse(
            "it names a states_file: histact's static optimization reads a coordinates_file"
        )
    if reader.file("speeds_file") is not None:
        reader.notes.append(
            "speeds_file not read: histact differentiates the coordinates (OpenSim uses the "
            "file's speeds)"
        )
    if reader.flag("solve_for_equilibrium_for_auxiliary_states", False):
        reader.notes.append(
            "solve_for_equilibrium_for_auxiliary_states has no effect on static optimization"
        )
    exponent = document.double(so, "activation_exponent", 2.0)
    step = document.integer(so, "step_interval", 1)
    if step < 1:
        raise reader.refuse(f"StaticOptimization step_interval {step} is not positive")
    if step > 1:
        reader.notes.append(
            f"step_interval {step}: OpenSim records every {step}th frame of the coordinates; "
            "histact solves and writes every frame"
        )
    criterion = document.double(so, "optimizer_convergence_criterion", 1e-4)
    iterations = document.integer(so, "optimizer_max_iterations", 100)
    reader.notes.append(
        f"optimizer_convergence_criterion {criterion:g}, optimizer_max_iterations "
        f"{iterations}: histact's solver meets the moments to 1e-10 of the frame's largest"
    )
    start = reader.number("initial_time", -math.inf)
    end = reader.number("final_time", math.inf)
    start = max(start, document.double(so, "start_time", -math.inf))
    end = min(end, document.double(so, "end_time", math.inf))
    time_range = reader.checked_range(start, end, "initial_time..final_time")
    return SOToolSetup(
        source=reader.path,
        name=reader.name,
        model_file=reader.file("model_file"),
        coordinates_file=reader.file("coordinates_file"),
        external_loads_file=reader.file("external_loads_file"),
        force_set_files=reader.files("force_set_files"),
        time_range=time_range,
        lowpass_hz=reader.lowpass(),
        activation_exponent=exponent,
        step_interval=step,
        results_directory=reader.results_directory(),
        notes=tuple(reader.notes),
    )


# =============================================================================================
# Out
# =============================================================================================


def relative_name(path: PathLike, folder: PathLike) -> str:
    """``path`` as the setup in ``folder`` names it: relative to the folder (``/``-separated,
    as OpenSim reads on every system), absolute where no relative path exists (another
    drive)."""
    path, folder = Path(path).resolve(), Path(folder).resolve()
    try:
        return Path(os.path.relpath(path, folder)).as_posix()
    except ValueError:
        return path.as_posix()


def _number(value: float) -> str:
    if math.isinf(value):
        return "Inf" if value > 0 else "-Inf"
    return repr(float(value))


def _document(tool: str, name: str, comments: Iterable[str]) -> tuple[ET.Element, ET.Element]:
    document = ET.Element("OpenSimDocument", Version=DOCUMENT_VERSION)
    element = ET.SubElement(document, tool, name=name)
    for comment in comments:
        element.append(ET.Comment(f" {comment} "))
    return document, element


def _properties(element: ET.Element, values: Sequence[tuple[str, str]]) -> None:
    for tag, value in values:
        ET.SubElement(element, tag).text = value


def _text(document: ET.Element) -> str:
    ET.indent(document, space="\t")
    body = ET.tostring(document, encoding="unicode", short_empty_elements=True)
    return '<?xml version="1.0" encoding="UTF-8" ?>\n' + body + "\n"


def _file_or_unassigned(name: str | None) -> str:
    return name if name else "Unassigned"


def ik_setup_xml(
    *,
    name: str,
    model_file: str,
    marker_file: str,
    time_range: tuple[float, float],
    marker_weights: Mapping[str, float],
    coordinate_tasks: Sequence[Any] = (),
    coordinate_file: str | None = None,
    output_motion_file: str,
    accuracy: float,
    comments: Sequence[str] = (),
) -> str:
    """An ``InverseKinematicsTool`` setup: every tracked marker an applied ``IKMarkerTask`` of
    its weight, every coordinate task (``name``, ``weight``, ``value_type``, ``value``) an
    ``IKCoordinateTask``; constraints enforced exactly (constraint_weight Infinity); marker
    errors reported into the setup's folder (``<name>_ik_marker_errors.sto``)."""
    document, tool = _document("InverseKinematicsTool", name, comments)
    _properties(tool, [("results_directory", "."), ("model_file", model_file)])
    _properties(tool, [("constraint_weight", "Inf"), ("accuracy", _number(accuracy))])
    tasks = ET.SubElement(tool, "IKTaskSet", name="tasks")
    objects = ET.SubElement(tasks, "objects")
    for marker, weight in marker_weights.items():
        task = ET.SubElement(objects, "IKMarkerTask", name=marker)
        _properties(task, [("apply", "true"), ("weight", _number(weight))])
    for item in coordinate_tasks:
        task = ET.SubElement(objects, "IKCoordinateTask", name=item.name)
        _properties(
            task,
            [
                ("apply", "true"),
                ("weight", _number(item.weight)),
                ("value_type", item.value_type),
                ("value", _number(item.value)),
            ],
        )
    ET.SubElement(tasks, "groups")
    _properties(
        tool,
        [
            ("marker_file", marker_file),
            ("coordinate_file", _file_or_unassigned(coordinate_file)),
            ("time_range", f"{_number(time_range[0])} {_number(time_range[1])}"),
            ("report_errors", "true"),
            ("output_motion_file", output_motion_file),
            ("report_marker_locations", "false"),
        ],
    )
    return _text(document)


def id_setup_xml(
    *,
    name: str,
    model_file: str,
    coordinates_file: str,
    external_loads_file: str | None,
    time_range: tuple[float, float],
    lowpass_hz: float | None,
    output_gen_force_file: str,
    comments: Sequence[str] = (),
) -> str:
    """An ``InverseDynamicsTool`` setup (muscles excluded, as histact applies no model force;
    results into the setup's folder)."""
    document, tool = _document("InverseDynamicsTool", name, comments)
    _properties(
        tool,
        [
            ("results_directory", "."),
            ("model_file", model_file),
            ("time_range", f"{_number(time_range[0])} {_number(time_range[1])}"),
            ("forces_to_exclude", "Muscles"),
            ("external_loads_file", external_loads_file or ""),
            ("coordinates_file", coordinates_file),
            ("lowpass_cutoff_frequency_for_coordinates", _lowpass(lowpass_hz)),
            ("output_gen_force_file", output_gen_force_file),
        ],
    )
    return _text(document)


def _lowpass(value: float | None) -> str:
    return "-1" if value is None else _number(value)


def so_setup_xml(
    *,
    name: str,
    model_file: str,
    coordinates_file: str,
    external_loads_file: str | None,
    force_set_files: Sequence[str],
    time_range: tuple[float, float],
    lowpass_hz: float | None,
    activation_exponent: float,
    comments: Sequence[str] = (),
) -> str:
    """An ``AnalyzeTool`` setup with one ``StaticOptimization`` (the model's own force set plus
    ``force_set_files``, muscle physiology on, every frame recorded, OpenSim's default
    convergence criterion), results ``<name>_StaticOptimization_*`` into the setup's
    folder."""
    document, tool = _document("AnalyzeTool", name, comments)
    start, end = _number(time_range[0]), _number(time_range[1])
    _properties(
        tool,
        [
            ("model_file", model_file),
            ("replace_force_set", "false"),
            ("force_set_files", " ".join(force_set_files)),
            ("results_directory", "."),
            ("output_precision", "12"),
            ("initial_time", start),
            ("final_time", end),
            ("solve_for_equilibrium_for_auxiliary_states", "false"),
        ],
    )
    analyses = ET.SubElement(tool, "AnalysisSet", name="Analyses")
    objects = ET.SubElement(analyses, "objects")
    so = ET.SubElement(objects, "StaticOptimization", name="StaticOptimization")
    _properties(
        so,
        [
            ("on", "true"),
            ("start_time", start),
            ("end_time", end),
            ("step_interval", "1"),
            ("in_degrees", "true"),
            ("use_model_force_set", "true"),
            ("activation_exponent", _number(activation_exponent)),
            ("use_muscle_physiology", "true"),
            ("optimizer_convergence_criterion", "0.0001"),
            ("optimizer_max_iterations", "100"),
        ],
    )
    ET.SubElement(analyses, "groups")
    controllers = ET.SubElement(tool, "ControllerSet", name="Controllers")
    ET.SubElement(controllers, "objects")
    ET.SubElement(controllers, "groups")
    _properties(
        tool,
        [
            ("external_loads_file", external_loads_file or ""),
            ("states_file", ""),
            ("coordinates_file", coordinates_file),
            ("speeds_file", ""),
            ("lowpass_cutoff_frequency_for_coordinates", _lowpass(lowpass_hz)),
        ],
    )
    return _text(document)


def _vector(values: Sequence[float]) -> str:
    return " ".join(_number(v) for v in values)


def force_set_xml(actuators: Sequence[Any], name: str = "reserves") -> str:
    """An OpenSim ``ForceSet`` file of reserve actuators: ``CoordinateActuator``,
    ``PointActuator`` and ``TorqueActuator`` objects of
    :mod:`histact.algorithms.static_optimization` (type read from the class name), every
    property written out so that no ``<defaults>`` OpenSim has registered changes them."""
    document = ET.Element("OpenSimDocument", Version=DOCUMENT_VERSION)
    force_set = ET.SubElement(document, "ForceSet", name=name)
    objects = ET.SubElement(force_set, "objects")
    for actuator in actuators:
        kind = type(actuator).__name__
        element = ET.SubElement(objects, kind, name=actuator.name)
        values = [
            ("appliesForce", "true"),
            ("min_control", _number(actuator.min_control)),
            ("max_control", _number(actuator.max_control)),
        ]
        if kind == "CoordinateActuator":
            values.append(("coordinate", actuator.coordinate))
        elif kind == "PointActuator":
            values += [
                ("body", actuator.body),
                ("point", _vector(actuator.point)),
                ("point_is_global", "true" if actuator.point_is_global else "false"),
                ("direction", _vector(actuator.direction)),
                ("force_is_global", "true" if actuator.force_is_global else "false"),
            ]
        elif kind == "TorqueActuator":
            values += [
                ("bodyA", actuator.body_a),
                ("bodyB", actuator.body_b),
                ("torque_is_global", "true" if actuator.torque_is_global else "false"),
                ("axis", _vector(actuator.axis)),
            ]
        else:
            raise TypeError(f"{kind} is not a reserve actuator")
        values.append(("optimal_force", _number(actuator.optimal_force)))
        _properties(element, values)
    ET.SubElement(force_set, "groups")
    return _text(document)
