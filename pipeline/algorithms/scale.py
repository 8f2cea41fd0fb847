"""Scaling a generic model to a subject, as OpenSim 4.6's ScaleTool does.

The three steps of OpenSim's ``ScaleTool::run`` (opensim-core ``OpenSim/Tools``):

1. **Generic model** (``GenericModelMaker``): the unscaled model, optionally with a marker set
   file merged into it (``Model::updateMarkerSet``).
2. **Model scaler** (``ModelScaler::processModel``): a scale factor per body and axis, built in
   the ``scaling_order`` the setup gives (``measurements``, ``manualScale``, either or both in any
   order). Every body starts at 1 on every axis. A *measurement* averages, over its marker pairs,
   the experimental distance (averaged over the static trial's time range) divided by the
   model distance at the model's default pose (``computeMeasurementScaleFactor``), and writes
   that factor into the listed axes of the listed bodies (``Measurement::applyScaleFactor``); a
   *manual scale* overwrites all three factors of its body. Then ``Model::scale``:

   * every body-fixed quantity is multiplied, axis by axis, by the factors of the body it is
     fixed to (``getScaleFactors`` uses the frame's base body): mass centres (``Body``), the
     translations of all ``PhysicalOffsetFrame``\\ s (joint frames included), marker locations,
     path-point locations, the functions of ``MovingPathPoint``\\ s and the translation functions
     of ``CustomJoint`` SpatialTransforms (wrapped in a ``MultiplierFunction`` by
     ``|axis|·factors``, except an identity ``LinearFunction``, which is a degree of freedom),
     wrap object translations and dimensions (``WrapSphere`` radius by the mean factor,
     ``WrapCylinder`` radius by the mean of its x and y axes' stretch and length by its z
     axis', ``WrapEllipsoid`` each semi-axis by its axis' stretch), and mesh scale factors;
   * inertias as ``Body::scaleInertialProperties`` (uniform factors: by the factor squared; else
     the body is treated as a cylinder along its smallest principal moment), masses by the
     volume ratio unless ``preserve_mass_distribution``; then every mass and inertia by
     subject mass / model mass (``Body::scaleMass``);
   * muscle ``optimal_fiber_length`` and ``tendon_slack_length`` by the ratio of the
     muscle-tendon length at the default pose after scaling to the length before
     (``GeometryPath`` pre-/post-scale lengths, ``Muscle::extendPostScale``).
3. **Marker placer** (``MarkerPlacer::processModel``): the static trial averaged over its time
   range, model markers that the trial does not hold removed (``Model::deleteUnusedMarkers``),
   those it holds without a position in the range neither fitted nor moved (both with a note),
   one weighted inverse-kinematics frame solved (marker weights from the IK task set, 1 for a
   marker without an applied task; coordinate tasks held at their default, a manual value or a
   coordinate file's value), and every marker with ``fixed = false`` moved onto its measured
   position in that pose (``moveModelMarkersToPose``).

Differences from OpenSim, all on input OpenSim accepts with a warning: a marker pair naming a
marker that the model or the static trial lacks is an error here (OpenSim skips the whole
measurement), and a marker missing in some frames of the static trial is averaged over the
frames that have it (OpenSim's ModelScaler then drops the measurement).

The static pose is the minimum of the marker placer's objective. OpenSim's placer
(``InverseKinematicsSolver::assemble`` from the default pose) can stop short of it, where the
objective still descends, whatever its accuracy; the placed markers then differ from
OpenSim's by what that pose difference moves them (at most 1.3 mm on the noiseless trial of
tests/test_scale.py; 2.5 mm on a similar trial with 5 mm of Gaussian marker noise).
"""

from __future__ import annotations

import dataclasses
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from histact.algorithms import inverse_kinematics as ik
from histact.errors import HistactError
from histact.io import opensim_xml
from histact.io.sto import read_sto
from histact.model import functions as fn
from histact.model.kinematics import (
    body_transforms,
    complete_coordinates,
    marker_positions,
)
from histact.model.model import (
    ConditionalPathPoint,
    Model,
    MovingPathPoint,
    PathPoint,
    _frozen_array,
)
from histact.model.osim import model_from_string, recompile, to_xml_string
from histact.model.paths import path_lengths
from histact.model.upgrade import upgrade_markers
from histact.resources import DEFAULT_MODEL, DEFAULT_SCALE_SETUP
from histact.tables import MarkerTable

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

AXES = "XYZ"
SCALING_STEPS = ("measurements", "manualScale")
COORDINATE_VALUE_TYPES = ("default_value", "manual_value", "from_file")
# SimTK::isNumericallyEqual's default tolerance for doubles (NTraits<double>::getSignificant()).
_SIGNIFICANT = float(np.finfo(float).eps) ** 0.875
_EPS = float(np.finfo(float).eps)


# =============================================================================================
# The setup
# =============================================================================================

#: The marker placer's IK solve of the static pose has converged when no coordinate moves more
#: than this in a step (rad or m): OpenSim's IK default accuracy, the placer's own parameter
#: (the IK stage's default, histact.stages.ik.IKSettings.step_tolerance, is tighter).
PLACER_STEP_TOLERANCE = 1e-5


@dataclass(frozen=True)
class BodyScale:
    """One body a measurement scales, and along which of its axes (0 = X, 1 = Y, 2 = Z)."""

    body: str
    axes: tuple[int, ...]


@dataclass(frozen=True)
class Measurement:
    """An OpenSim ``Measurement``: marker pairs whose distance ratios give one scale factor."""

    name: str
    marker_pairs: tuple[tuple[str, str], ...]
    body_scales: tuple[BodyScale, ...]
    apply: bool = True


@dataclass(frozen=True)
class ManualScale:
    """An OpenSim ``Scale`` of the ModelScaler's ScaleSet: three factors for one segment."""

    segment: str
    factors: tuple[float, float, float]
    apply: bool = True


@dataclass(frozen=True)
class MarkerTask:
    """An ``IKMarkerTask`` of the marker placer."""

    name: str
    weight: float = 1.0
    apply: bool = True


@dataclass(frozen=True)
class CoordinateTask:
    """An ``IKCoordinateTask``: hold a coordinate at its default value, at ``value`` (the
    coordinate's SI unit, radians or metres, as OpenSim stores it) or at the value the
    coordinate file has at the start of the time range."""

    name: str
    weight: float = 0.0
    value_type: str = "default_value"
    value: float = 0.0
    apply: bool = True


@dataclass(frozen=True)
class ScaleSetup:
    """Everything a scale run needs besides the static trial's data, with OpenSim's meaning.

    ``mass`` is the subject mass in kg (``None``: keep the model's total mass); ``height`` (m)
    is recorded only, as in OpenSim. ``time_range`` (s) is the static trial's range for the
    model scaler and ``placer_time_range`` for the marker placer; ``None`` means the whole
    trial. ``max_marker_movement`` (m; negative: no limit) is checked while averaging the
    static frames. ``output_model_file`` is where OpenSim writes the scaled model (the marker
    placer's, or the model scaler's when the placer names none). File paths are absolute
    (resolved against the setup file's folder).
    """

    source: str | None = None
    name: str | None = None
    model: str = "default"
    marker_set_file: str | None = None
    mass: float | None = None
    height: float | None = None
    apply_scaler: bool = True
    scaling_order: tuple[str, ...] = ("measurements",)
    measurements: tuple[Measurement, ...] = ()
    manual_scales: tuple[ManualScale, ...] = ()
    preserve_mass_distribution: bool = True
    marker_file: str | None = None
    time_range: tuple[float, float] | None = None
    apply_placer: bool = True
    placer_marker_file: str | None = None
    placer_time_range: tuple[float, float] | None = None
    marker_tasks: tuple[MarkerTask, ...] = ()
    coordinate_tasks: tuple[CoordinateTask, ...] = ()
    coordinate_file: str | None = None
    max_marker_movement: float = -1.0
    output_model_file: str | None = None

    def as_record(self) -> dict:
        """The setup as plain data (for the JSON record written beside the scaled model)."""
        return dataclasses.asdict(self)


def default_setup() -> ScaleSetup:
    """The setup the default model ships with (configs/scale_plugin_gait.toml)."""
    return read_scale_setup(DEFAULT_SCALE_SETUP)


def read_scale_setup(path: str | os.PathLike[str]) -> ScaleSetup:
    """Read an OpenSim ScaleTool setup (``.xml``) or the project's own setup (``.toml``).

    Raises :class:`HistactError` naming the file for anything malformed or unsupported.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return _read_toml_setup(path)
    if suffix == ".xml":
        return _read_xml_setup(path)
    raise HistactError(path, "a scale setup is an OpenSim ScaleTool .xml or a histact .toml file")


# ----------------------------------------------------------------------------- TOML setups


def _resolve(base: Path, value: str | None) -> str | None:
    if value is None or value in ("", "Unassigned"):
        return None
    if value == "default":
        return "default"
    return str((base / value).resolve()) if not Path(value).is_absolute() else value


def _toml_range(source: Path, value, key: str) -> tuple[float, float] | None:
    if value is None or value == "all":
        return None
    if (
        isinstance(value, list)
        and len(value) == 2
        and all(isinstance(v, int | float) for v in value)
    ):
        start, end = float(value[0]), float(value[1])
        if start > end:
            raise HistactError(source, f"{key}: start {start} is after end {end}")
        return start, end
    raise HistactError(source, f'{key} must be "all" or [start, end] in seconds, not {value!r}')


def _axes_from_letters(source: Path, letters, where: str) -> tuple[int, ...]:
    axes = []
    for letter in letters:
        upper = str(letter).strip().upper()
        if upper not in AXES:
            raise HistactError(source, f"{where}: axis {letter!r} is not X, Y or Z")
        axes.append(AXES.index(upper))
    return tuple(axes)


# The keys each table of a TOML setup may hold (configs/scale_plugin_gait.toml documents them).
_TOML_KEYS = {
    "": {
        "schema",
        "name",
        "model",
        "marker_set_file",
        "subject",
        "static_trial",
        "measurement",
        "manual_scale",
        "scaling_order",
        "marker_placer",
    },
    "subject": {"mass", "height", "preserve_mass_distribution"},
    "static_trial": {"file", "time_range", "max_marker_movement"},
    "marker_placer": {"apply", "marker_weights", "coordinate_tasks", "coordinate_file"},
    "measurement": {"name", "pairs", "bodies", "axes", "apply"},
    "manual_scale": {"body", "factors", "apply"},
}


def _check_keys(source: Path, table, known: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise HistactError(source, f"{where} must be a table")
    unknown = ", ".join(sorted(set(table) - known))
    if unknown:
        expected = ", ".join(sorted(known))
        raise HistactError(source, f"{where}: unknown keys {unknown} (known: {expected})")


def _read_toml_setup(path: Path) -> ScaleSetup:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"not a readable TOML file ({error})") from None
    if document.get("schema", 1) != 1:
        raise HistactError(path, f"schema {document.get('schema')!r} is not supported (1)")
    base = path.parent
    _check_keys(path, document, _TOML_KEYS[""], "the top level")
    subject = document.get("subject", {})
    static = document.get("static_trial", {})
    placer = document.get("marker_placer", {})
    for section in ("subject", "static_trial", "marker_placer"):
        _check_keys(path, document.get(section, {}), _TOML_KEYS[section], f"[{section}]")
    for section in ("measurement", "manual_scale"):
        for entry in document.get(section, []):
            _check_keys(path, entry, _TOML_KEYS[section], f"[[{section}]]")
    for name, task in placer.get("coordinate_tasks", {}).items():
        _check_keys(path, task, {"weight", "value"}, f"coordinate task {name}")

    measurements = []
    for i, entry in enumerate(document.get("measurement", [])):
        where = f"measurement {entry.get('name', i + 1)}"
        try:
            pairs = tuple((str(a), str(b)) for a, b in entry["pairs"])
            axes = _axes_from_letters(path, entry.get("axes", ["X", "Y", "Z"]), where)
            body_scales = tuple(BodyScale(str(body), axes) for body in entry["bodies"])
        except (KeyError, TypeError, ValueError) as error:
            raise HistactError(
                path, f"{where}: needs name, pairs ([[a, b], ...]), bodies and axes ({error})"
            ) from None
        measurements.append(
            Measurement(
                str(entry.get("name", f"measurement{i + 1}")),
                pairs,
                body_scales,
                bool(entry.get("apply", True)),
            )
        )
    manual = []
    for entry in document.get("manual_scale", []):
        try:
            factors = tuple(float(v) for v in entry["factors"])
            if len(factors) != 3:
                raise ValueError("three factors")
            manual.append(ManualScale(str(entry["body"]), factors, bool(entry.get("apply", True))))
        except (KeyError, TypeError, ValueError) as error:
            raise HistactError(
                path, f"manual_scale needs body and factors = [x, y, z] ({error})"
            ) from None
    if "scaling_order" in document:
        order = tuple(str(step) for step in document["scaling_order"])
    else:
        order = tuple(
            step
            for step, present in (("measurements", measurements), ("manualScale", manual))
            if present
        )
    time_range = _toml_range(path, static.get("time_range", "all"), "static_trial.time_range")
    marker_tasks = tuple(
        MarkerTask(str(name), float(weight))
        for name, weight in placer.get("marker_weights", {}).items()
    )
    coordinate_tasks = []
    for name, task in placer.get("coordinate_tasks", {}).items():
        value = task.get("value", "default")
        if value == "default":
            coordinate_tasks.append(CoordinateTask(str(name), float(task.get("weight", 0.0))))
        elif value == "file":
            coordinate_tasks.append(
                CoordinateTask(str(name), float(task.get("weight", 0.0)), "from_file")
            )
        elif isinstance(value, int | float):
            coordinate_tasks.append(
                CoordinateTask(
                    str(name), float(task.get("weight", 0.0)), "manual_value", float(value)
                )
            )
        else:
            raise HistactError(
                path, f'coordinate task {name}: value must be "default", "file" or a number'
            )
    mass = subject.get("mass")
    height = subject.get("height")
    setup = ScaleSetup(
        source=str(path),
        name=document.get("name"),
        model=_resolve(base, document.get("model", "default")) or "default",
        marker_set_file=_resolve(base, document.get("marker_set_file")),
        mass=None if mass is None else float(mass),
        height=None if height is None else float(height),
        scaling_order=order,
        measurements=tuple(measurements),
        manual_scales=tuple(manual),
        preserve_mass_distribution=bool(subject.get("preserve_mass_distribution", True)),
        marker_file=_resolve(base, static.get("file")),
        time_range=time_range,
        apply_placer=bool(placer.get("apply", True)),
        placer_marker_file=_resolve(base, static.get("file")),
        placer_time_range=time_range,
        marker_tasks=marker_tasks,
        coordinate_tasks=tuple(coordinate_tasks),
        coordinate_file=_resolve(base, placer.get("coordinate_file")),
        max_marker_movement=float(static.get("max_marker_movement", -1.0)),
    )
    _check_setup(path, setup)
    return setup


# ------------------------------------------------------------------------------ XML setups


def _xml_range(document: opensim_xml.Document, element, what: str) -> tuple[float, float]:
    if element is None or not document.text(element, "time_range", ""):
        return (-1.0, -1.0)  # OpenSim's default time_range
    values = document.doubles(element, "time_range")
    if len(values) != 2:
        raise HistactError(document.source, f"{what}: needs two numbers (start end)")
    return float(values[0]), float(values[1])


def _optional(document: opensim_xml.Document, element, tag: str) -> float | None:
    if element is None:
        return None
    return document.double(element, tag, None)


def _read_xml_setup(path: Path) -> ScaleSetup:
    document = opensim_xml.parse_file(path)
    root = document.root
    tool = root if root.tag == "ScaleTool" else root.find("ScaleTool")
    if tool is None:
        raise HistactError(path, "holds no <ScaleTool> (not an OpenSim ScaleTool setup)")
    base = path.parent
    child = document.child
    maker = child(tool, "GenericModelMaker")
    scaler = child(tool, "ModelScaler")
    placer = child(tool, "MarkerPlacer")

    def text(element, tag):
        return None if element is None else document.text(element, tag, None)

    measurements = []
    measurement_set, measured = document.referenced(child(scaler, "MeasurementSet"))
    for element in measured.objects(measurement_set):
        name = element.get("name", "")
        what = f"Measurement {name}"
        pairs = []
        for pair in measured.objects(element.find("MarkerPairSet")):
            names = measured.strings(pair, "markers")
            if len(names) != 2:
                raise HistactError(measured.source, f"{what}: a MarkerPair needs two markers")
            pairs.append((names[0], names[1]))
        body_scales = []
        for scale in measured.objects(element.find("BodyScaleSet")):
            letters = measured.strings(scale, "axes")
            body_scales.append(
                BodyScale(scale.get("name", ""), _axes_from_letters(measured.source, letters, what))
            )
        apply = measured.legacy_boolean(element, "apply", True)
        measurements.append(Measurement(name, tuple(pairs), tuple(body_scales), apply))

    manual = []
    scale_set, scaled = document.referenced(child(scaler, "ScaleSet"))
    for element in scaled.objects(scale_set):
        segment = scaled.text(element, "segment", "") or element.get("name", "")
        factors = scaled.doubles(element, "scales", None, None)
        if factors is None or len(factors) != 3:
            raise HistactError(scaled.source, f"Scale {segment}: scales needs three numbers")
        apply = scaled.legacy_boolean(element, "apply", True)
        manual.append(ManualScale(segment, tuple(factors), apply))

    marker_tasks, coordinate_tasks = [], []
    task_set, tasks = document.referenced(child(placer, "IKTaskSet"))
    for element in tasks.objects(task_set):
        name = element.get("name", "")
        apply = tasks.legacy_boolean(element, "apply", True)
        default_weight = 1.0 if element.tag == "IKMarkerTask" else 0.0
        weight_value = tasks.double(element, "weight", default_weight)
        if element.tag == "IKMarkerTask":
            marker_tasks.append(MarkerTask(name, weight_value, apply))
        elif element.tag == "IKCoordinateTask":
            value_type = (tasks.text(element, "value_type", "") or "default_value").lower()
            if value_type not in COORDINATE_VALUE_TYPES:
                raise HistactError(
                    tasks.source,
                    f"IKCoordinateTask {name}: value_type {value_type!r} is not one of "
                    + ", ".join(COORDINATE_VALUE_TYPES),
                )
            value = tasks.double(element, "value", 0.0)
            coordinate_tasks.append(CoordinateTask(name, weight_value, value_type, value, apply))
        else:
            raise HistactError(tasks.source, f"unsupported IK task <{element.tag}> ({name})")

    mass = _optional(document, tool, "mass")
    height = _optional(document, tool, "height")
    order = tuple(document.strings(scaler, "scaling_order")) if scaler is not None else ()
    movement = _optional(document, placer, "max_marker_movement")
    setup = ScaleSetup(
        source=str(path),
        name=tool.get("name"),
        model=_resolve(base, text(maker, "model_file")) or "default",
        marker_set_file=_resolve(base, text(maker, "marker_set_file")),
        mass=mass if mass is not None and mass > 0 else None,
        height=height / 1000.0 if height is not None and height > 0 else None,  # the file: mm
        apply_scaler=scaler is not None and document.legacy_boolean(scaler, "apply", True),
        scaling_order=order,
        measurements=tuple(measurements),
        manual_scales=tuple(manual),
        preserve_mass_distribution=scaler is not None
        and document.legacy_boolean(scaler, "preserve_mass_distribution", False),
        marker_file=_resolve(base, text(scaler, "marker_file")),
        time_range=_xml_range(document, scaler, "ModelScaler time_range"),
        apply_placer=placer is not None and document.legacy_boolean(placer, "apply", True),
        placer_marker_file=_resolve(base, text(placer, "marker_file")),
        placer_time_range=_xml_range(document, placer, "MarkerPlacer time_range"),
        marker_tasks=tuple(marker_tasks),
        coordinate_tasks=tuple(coordinate_tasks),
        coordinate_file=_resolve(base, text(placer, "coordinate_file")),
        max_marker_movement=movement if movement is not None else -1.0,
        output_model_file=_resolve(base, text(placer, "output_model_file"))
        or _resolve(base, text(scaler, "output_model_file")),
    )
    _check_setup(path, setup)
    return setup


def _check_setup(source, setup: ScaleSetup) -> None:
    for step in setup.scaling_order:
        if step not in SCALING_STEPS:
            raise HistactError(
                source,
                f"scaling_order: unrecognized step {step!r} (expecting 'measurements' or "
                "'manualScale')",
            )
    for measurement in setup.measurements:
        for body_scale in measurement.body_scales:
            if not body_scale.axes:
                raise HistactError(
                    source, f"measurement {measurement.name}: body {body_scale.body} has no axes"
                )
    for scale in setup.manual_scales:
        if not all(math.isfinite(v) and v != 0 for v in scale.factors):
            raise HistactError(source, f"manual scale {scale.segment}: factors {scale.factors}")
    if setup.mass is not None and not (math.isfinite(setup.mass) and setup.mass > 0):
        raise HistactError(source, f"subject mass must be positive, not {setup.mass}")


# =============================================================================================
# The static trial
# =============================================================================================


def find_frame_range(time: np.ndarray, time_range: tuple[float, float] | None) -> tuple[int, int]:
    """First and last frame index (inclusive) of a time range, as OpenSim's
    ``MarkerData::findFrameRange``: from the last frame at or before the start to the first
    frame at or after the end; ``None`` is the whole trial."""
    if time_range is None:
        return 0, len(time) - 1
    start_time, end_time = time_range
    if start_time > end_time:
        raise ValueError("the time range starts after it ends")
    at_or_before = np.flatnonzero(time <= start_time)
    start = int(at_or_before[-1]) if at_or_before.size else 0
    at_or_after = np.flatnonzero(time[start:] >= end_time)
    end = start + int(at_or_after[0]) if at_or_after.size else len(time) - 1
    return start, end


def _average_window(static: MarkerTable, time_range) -> np.ndarray:
    """Each marker averaged over the frames with start <= time <= end (markers × 3; NaN where
    a marker is missing in all of them), as ``TimeSeriesTable::averageRow``."""
    if time_range is None:
        frames = static.positions
    else:
        inside = (static.time >= time_range[0]) & (static.time <= time_range[1])
        frames = static.positions[inside]
    return _mean_over_frames(frames)


def _mean_over_frames(frames: np.ndarray) -> np.ndarray:
    """Frames × markers × 3 to markers × 3: each marker's mean over the frames that hold it
    (NaN for a marker no frame holds)."""
    present = ~np.isnan(frames[..., 0])
    counts = present.sum(axis=0)[:, None]
    total = np.where(present[..., None], frames, 0.0).sum(axis=0)
    return np.divide(total, counts, out=np.full(total.shape, np.nan), where=counts > 0)


def _clamped_range(time: np.ndarray, time_range) -> tuple[float, float] | None:
    """The marker placer's range, narrowed to the data as ``MarkerPlacer::processModel`` does."""
    if time_range is None:
        return None
    return max(time_range[0], float(time[0])), min(time_range[1], float(time[-1]))


def average_static_pose(
    static: MarkerTable,
    time_range: tuple[float, float] | None,
    source=None,
    max_marker_movement: float = -1.0,
) -> tuple[np.ndarray, list[str]]:
    """Each marker's position averaged over the frames of the time range (markers × 3, NaN
    for a marker missing in every frame), as ``MarkerData::averageFrames``; and notes (a
    marker that moves more than ``max_marker_movement`` metres, when it is positive)."""
    try:
        start, end = find_frame_range(static.time, time_range)
    except ValueError:
        raise HistactError(source, f"time range {time_range} starts after it ends") from None
    frames = static.positions[start : end + 1]
    notes = []
    if max_marker_movement > 0:
        present = ~np.isnan(frames[..., 0])
        for i, label in enumerate(static.labels):
            track = frames[present[:, i], i]
            if track.size == 0:
                continue
            movement = float((track.max(axis=0) - track.min(axis=0)).max())
            if movement > max_marker_movement:
                notes.append(
                    f"marker {label} moves {movement:.4g} m in the static trial "
                    f"(max_marker_movement {max_marker_movement:g} m)"
                )
    return _mean_over_frames(frames), notes


# =============================================================================================
# Model scaler: scale factors
# =============================================================================================


@dataclass(frozen=True)
class MeasurementResult:
    """One measurement's numbers: per marker pair the model distance (default pose) and the
    experimental distance (averaged over the time range), and the resulting factor."""

    name: str
    model_distances: tuple[float, ...]
    experimental_distances: tuple[float, ...]
    factor: float


def _marker_index(model: Model) -> dict[str, int]:
    return {name: i for i, name in enumerate(model.marker_names)}


def default_pose(model: Model) -> np.ndarray:
    """Coordinates at the model's default pose (1 × coordinates): every coordinate at its
    default value and the coupled ones from their couplers (``applyDefaultConfiguration``)."""
    values = np.array(model.default_values, dtype=float)
    values[model.dependent] = np.nan
    return complete_coordinates(model, values[None, :])


def measure(
    model: Model,
    static: MarkerTable,
    measurement: Measurement,
    time_range: tuple[float, float] | None,
    setup_source=None,
    static_source=None,
) -> MeasurementResult:
    """``ModelScaler::computeMeasurementScaleFactor``: mean over the pairs of experimental /
    model distance. Raises :class:`HistactError` for a marker the model or trial lacks."""
    if not measurement.marker_pairs:
        raise HistactError(setup_source, f"measurement {measurement.name} has no marker pairs")
    index = _marker_index(model)
    labels = {label: i for i, label in enumerate(static.labels)}
    try:
        start, end = find_frame_range(static.time, time_range)
    except ValueError:
        raise HistactError(setup_source, f"time range {time_range} starts after it ends") from None
    frames = static.positions[start : end + 1]
    at_default = marker_positions(model, default_pose(model))[0]
    model_distances, experimental_distances = [], []
    for first, second in measurement.marker_pairs:
        for marker in (first, second):
            if marker not in index:
                raise HistactError(
                    setup_source,
                    f"measurement {measurement.name}: marker {marker} is not a marker of model "
                    f"{model.name!r}",
                )
            if marker not in labels:
                raise HistactError(
                    static_source,
                    f"marker {marker} (measurement {measurement.name}) is not in the static trial",
                )
        distances = np.linalg.norm(frames[:, labels[first]] - frames[:, labels[second]], axis=1)
        distances = distances[np.isfinite(distances)]
        if distances.size == 0:
            missing = first if np.isnan(frames[:, labels[first], 0]).all() else second
            raise HistactError(
                static_source,
                f"marker {missing} (measurement {measurement.name}) has no position in the "
                f"static trial's time range" + ("" if time_range is None else f" {time_range}"),
            )
        model_distance = float(np.linalg.norm(at_default[index[first]] - at_default[index[second]]))
        if model_distance <= 0.0:
            raise HistactError(
                setup_source,
                f"measurement {measurement.name}: markers {first} and {second} coincide on the "
                "model",
            )
        model_distances.append(model_distance)
        experimental_distances.append(float(distances.mean()))
    ratios = np.array(experimental_distances) / np.array(model_distances)
    return MeasurementResult(
        measurement.name,
        tuple(model_distances),
        tuple(experimental_distances),
        float(ratios.mean()),
    )


def _unknown_bodies_notes(model: Model, setup: ScaleSetup) -> list[str]:
    """Notes on the bodies a measurement or manual scale names that the model lacks: OpenSim's
    ``Measurement::applyScaleFactor`` and the manual scales of ``ModelScaler::processModel``
    match names against the model's frames and skip the others silently (gait2392's setup
    scales ``patella_r`` by its thigh measurement, a body gait2392 does not have)."""
    bodies = {body.name for body in model.bodies}
    notes = []
    for step in setup.scaling_order:
        if step == "measurements":
            for measurement in setup.measurements:
                unknown = [b.body for b in measurement.body_scales if b.body not in bodies]
                if measurement.apply and unknown:
                    notes.append(
                        f"measurement {measurement.name}: bodies not in the model ignored (as "
                        f"OpenSim does): {', '.join(unknown)}"
                    )
        elif step == "manualScale":
            unknown = [
                s.segment for s in setup.manual_scales if s.apply and s.segment not in bodies
            ]
            if unknown:
                notes.append(
                    "manual scales of bodies not in the model ignored (as OpenSim does): "
                    + ", ".join(unknown)
                )
    return notes


def scale_factors(
    model: Model, static: MarkerTable | None, setup: ScaleSetup, static_source=None
) -> tuple[dict[str, np.ndarray], tuple[MeasurementResult, ...]]:
    """The ScaleSet the model scaler builds: body name -> (x, y, z) factors (every body and
    ground, starting at 1), following ``setup.scaling_order``; and each measurement's numbers.
    """
    factors = {body.name: np.ones(3) for body in model.bodies}
    results: list[MeasurementResult] = []
    for step in setup.scaling_order:
        if step == "measurements":
            applied = [m for m in setup.measurements if m.apply]
            if applied and static is None:
                raise HistactError(
                    setup.source, "measurements are used but no static trial is given"
                )
            for measurement in applied:
                result = measure(
                    model, static, measurement, setup.time_range, setup.source, static_source
                )
                results.append(result)
                for body_scale in measurement.body_scales:
                    if body_scale.body in factors:  # others ignored, as OpenSim does
                        factors[body_scale.body][list(body_scale.axes)] = result.factor
        elif step == "manualScale":
            for scale in setup.manual_scales:
                if not scale.apply:
                    continue
                if scale.segment not in factors:
                    continue  # ignored, as OpenSim does
                factors[scale.segment] = np.array(scale.factors, dtype=float)
    return factors, tuple(results)


# =============================================================================================
# Model::scale
# =============================================================================================


def _numerically_equal(a: float, b: float) -> bool:
    return abs(a - b) <= max(abs(a), abs(b), 1.0) * _SIGNIFICANT


def scaled_inertia(
    inertia: np.ndarray, unscaled_mass: float, mass: float, factors: np.ndarray, scale_mass: bool
) -> np.ndarray:
    """``Body::scaleInertialProperties``: the inertia (about the mass centre, body axes) after
    scaling by ``factors``; ``mass`` is the body's mass after this step (scaled by the volume
    ratio when ``scale_mass``)."""
    inertia = np.array(inertia, dtype=float)
    s = np.asarray(factors, dtype=float)
    mass_factor = abs(s[0] * s[1] * s[2])
    if mass <= _EPS:
        return np.zeros((3, 3))
    if _numerically_equal(s[0], s[1]) and _numerically_equal(s[1], s[2]):
        if scale_mass:
            inertia = inertia * mass_factor
        return inertia * (s[0] * s[0])
    # Unequal factors: a cylinder along the axis of the smallest moment, about one end.
    d = np.diag(inertia)
    if d[0] <= d[1]:
        axis = 0 if d[0] <= d[2] else 2
    else:
        axis = 1 if d[1] <= d[2] else 2
    term = 2.0 * d[axis] / unscaled_mass
    radius = math.sqrt(term) if term >= 0.0 else 0.0
    other = 1 if axis == 0 else 0
    term = 12.0 * (d[other] - 0.25 * unscaled_mass * radius * radius) / unscaled_mass
    length = math.sqrt(term) if term >= 0.0 else 0.0
    length *= s[axis]
    across = [i for i in range(3) if i != axis]
    radius_squared = radius * s[across[0]] * radius * s[across[1]]
    result = inertia.copy()
    for i in range(3):
        if i == axis:
            result[i, i] = 0.5 * mass * radius_squared
        else:
            result[i, i] = mass * (length * length / 12.0 + 0.25 * radius_squared)
    for i in range(3):
        for j in range(3):
            if i != j:
                result[i, j] *= s[i] * s[j] * (mass_factor if scale_mass else 1.0)
    return result


def _multiplied(function: fn.Function, factor: float) -> fn.MultiplierFunction:
    """OpenSim's way of scaling a function: a MultiplierFunction around it (or its scale
    multiplied if it already is one)."""
    if isinstance(function, fn.MultiplierFunction):
        return fn.MultiplierFunction(function.function, function.scale * factor)
    return fn.MultiplierFunction(function, factor)


def _scale_wrap(wrap, s: np.ndarray):
    """``WrapObject`` scaling: translation by the body's factors, dimensions by how much each
    of the surface's own axes is stretched (columns of its rotation in the body)."""
    stretch = np.linalg.norm(np.asarray(wrap.rotation) * s[:, None], axis=0)
    changes = {"translation": _frozen_array(np.asarray(wrap.translation) * s)}
    if wrap.kind == "WrapSphere":
        changes["radius"] = wrap.radius * float(s.sum() / 3.0)
    elif wrap.kind == "WrapCylinder":
        changes["radius"] = wrap.radius * float((stretch[0] + stretch[1]) * 0.5)
        changes["length"] = wrap.length * float(stretch[2])
    elif wrap.kind == "WrapEllipsoid":
        changes["dimensions"] = _frozen_array(np.asarray(wrap.dimensions) * stretch)
    return dataclasses.replace(wrap, **changes)


def _scale_point(point, s: np.ndarray):
    if isinstance(point, MovingPathPoint):
        return dataclasses.replace(
            point,
            x_location=_multiplied(point.x_location, float(s[0])),
            y_location=_multiplied(point.y_location, float(s[1])),
            z_location=_multiplied(point.z_location, float(s[2])),
        )
    if isinstance(point, PathPoint | ConditionalPathPoint):
        return dataclasses.replace(point, location=_frozen_array(np.asarray(point.location) * s))
    raise TypeError(f"unknown path point {point!r}")  # pragma: no cover


def muscle_tendon_lengths(model: Model, Q: np.ndarray) -> np.ndarray:
    """Every muscle's path length at the poses ``Q`` (frames × muscles), by
    :func:`histact.model.paths.path_lengths`."""
    return np.asarray(path_lengths(model, Q), dtype=float)


def scale_model(
    model: Model,
    factors: dict[str, np.ndarray],
    subject_mass: float | None = None,
    preserve_mass_distribution: bool = True,
) -> Model:
    """``Model::scale``: the model with every body-fixed quantity scaled by its body's factors,
    inertias and masses scaled, and muscle fiber and tendon lengths kept in proportion to the
    muscle-tendon length at the default pose (see the module docstring).

    ``factors`` maps body names (``ground`` included, or not) to (x, y, z); a body left out
    keeps factors 1. ``subject_mass`` (kg) is the model's total mass afterwards; ``None`` keeps
    the total that scaling gives.
    """
    if subject_mass is not None and not (math.isfinite(subject_mass) and subject_mass > 0):
        raise HistactError(None, f"subject mass must be positive, not {subject_mass}")
    s = [np.asarray(factors.get(body.name, np.ones(3)), dtype=float) for body in model.bodies]
    for body, value in zip(model.bodies, s, strict=True):
        if value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value == 0):
            raise HistactError(None, f"scale factors of body {body.name} are {value}")

    lengths_before = None
    if model.muscles:
        lengths_before = muscle_tendon_lengths(model, default_pose(model))[0]

    # Bodies: mass centres, meshes, wrap objects, inertias, masses (volume ratio).
    scale_mass = not preserve_mass_distribution
    bodies = []
    for i, body in enumerate(model.bodies):
        factor = s[i]
        wraps = tuple(_scale_wrap(wrap, factor) for wrap in body.wrap_objects)
        meshes = tuple(
            dataclasses.replace(
                mesh, scale_factors=_frozen_array(np.asarray(mesh.scale_factors) * factor)
            )
            for mesh in body.meshes
        )
        if i == 0:
            bodies.append(dataclasses.replace(body, wrap_objects=wraps, meshes=meshes))
            continue
        mass = body.mass * abs(float(np.prod(factor))) if scale_mass else body.mass
        inertia = scaled_inertia(body.inertia, body.mass, mass, factor, scale_mass)
        bodies.append(
            dataclasses.replace(
                body,
                mass=mass,
                mass_center=_frozen_array(np.asarray(body.mass_center) * factor),
                inertia=_frozen_array(inertia),
                wrap_objects=wraps,
                meshes=meshes,
            )
        )
    # Total mass (Model::scale then Body::scaleMass on every body).
    if subject_mass is not None:
        total = sum(body.mass for body in bodies[1:])
        if total > 0.0:
            ratio = subject_mass / total
            bodies = [bodies[0]] + [
                dataclasses.replace(
                    body,
                    mass=body.mass * ratio,
                    inertia=_frozen_array(np.asarray(body.inertia) * ratio),
                )
                for body in bodies[1:]
            ]

    frames = tuple(
        dataclasses.replace(
            frame, translation=_frozen_array(np.asarray(frame.translation) * s[frame.body])
        )
        for frame in model.frames
    )
    joints = []
    for joint in model.joints:
        if joint.kind != "CustomJoint":
            joints.append(joint)
            continue
        parent_factors = s[joint.parent_body]
        axes = list(joint.axes)
        for k in range(3, 6):
            axis = axes[k]
            if fn.is_identity(axis.function):
                continue  # a translational degree of freedom
            factor = float(np.abs(np.asarray(axis.axis_as_written)) @ parent_factors)
            axes[k] = dataclasses.replace(axis, function=_multiplied(axis.function, factor))
        joints.append(dataclasses.replace(joint, axes=tuple(axes)))
    markers = tuple(
        dataclasses.replace(
            marker, location=_frozen_array(np.asarray(marker.location) * s[marker.body])
        )
        for marker in model.markers
    )
    muscles = []
    for muscle in model.muscles:
        points = tuple(_scale_point(point, s[point.body]) for point in muscle.path.points)
        muscles.append(
            dataclasses.replace(muscle, path=dataclasses.replace(muscle.path, points=points))
        )

    scaled = recompile(
        dataclasses.replace(
            model,
            bodies=tuple(bodies),
            frames=frames,
            joints=tuple(joints),
            markers=markers,
            muscles=tuple(muscles),
        )
    )
    if not model.muscles:
        return scaled
    # Muscle::extendPostScale: fiber and tendon lengths in proportion to the path length.
    lengths_after = muscle_tendon_lengths(scaled, default_pose(scaled))[0]
    muscles = []
    for muscle, before, after in zip(scaled.muscles, lengths_before, lengths_after, strict=True):
        if before > 0.0:
            ratio = float(after / before)
            muscle = dataclasses.replace(
                muscle,
                optimal_fiber_length=muscle.optimal_fiber_length * ratio,
                tendon_slack_length=muscle.tendon_slack_length * ratio,
            )
        muscles.append(muscle)
    return dataclasses.replace(scaled, muscles=tuple(muscles))


# =============================================================================================
# Marker placer
# =============================================================================================


@dataclass(frozen=True)
class MarkerPlacement:
    """What the marker placer did: the static pose it solved (coordinates, model order, SI),
    the markers it fitted and their weights, each fitted marker's distance from its measured
    position in that pose before the markers were moved (m), the markers it moved, the
    model markers it removed because the static trial does not hold them, and those the trial
    holds without any position in the time range (neither fitted nor moved: OpenSim's
    MarkerPlacer keeps them where the scaler put them)."""

    coordinates: np.ndarray
    fitted_markers: tuple[str, ...]
    weights: tuple[float, ...]
    marker_errors: np.ndarray
    moved_markers: tuple[str, ...]
    removed_markers: tuple[str, ...]
    time_range: tuple[float, float] | None
    solver: dict
    markers_without_data: tuple[str, ...] = ()


def move_markers_to_pose(
    model: Model, pose: np.ndarray, measured: dict[str, np.ndarray]
) -> tuple[Model, tuple[str, ...]]:
    """``MarkerPlacer::moveModelMarkersToPose``: with the model at ``pose`` (coordinates, model
    order), every marker that is not fixed and has a measured position (ground, m; NaN: not
    measured) gets the location, in its own frame, of that position. Returns the model and the
    names of the markers moved."""
    R, p = body_transforms(model, np.asarray(pose, dtype=float)[None, :])
    moved, markers = [], []
    for marker in model.markers:
        position = measured.get(marker.name)
        if marker.fixed or position is None or np.isnan(position).any():
            markers.append(marker)
            continue
        in_body = R[0, marker.body].T @ (np.asarray(position) - p[0, marker.body])
        location = np.asarray(marker.frame_rotation).T @ (in_body - marker.frame_translation)
        markers.append(dataclasses.replace(marker, location=_frozen_array(location)))
        moved.append(marker.name)
    return recompile(dataclasses.replace(model, markers=tuple(markers))), tuple(moved)


def place_markers(
    model: Model,
    static: MarkerTable,
    setup: ScaleSetup,
    static_source=None,
) -> tuple[Model, MarkerPlacement]:
    """``MarkerPlacer::processModel`` on an (already scaled) model: see the module docstring.

    Returns the model with its markers moved (and those the trial lacks removed) and what was
    done. Raises :class:`HistactError` when no marker of the model is in the trial, or a
    coordinate task names a coordinate the model lacks.
    """
    time_range = _clamped_range(static.time, setup.placer_time_range)
    # OpenSim averages the trial twice: the IK targets over the frames whose time lies in the
    # range (TimeSeriesTable::averageRow), the positions the markers move to over the frames
    # MarkerData::findFrameRange picks (from the last frame at or before the start).
    average, _ = average_static_pose(static, time_range, static_source)
    targets_all = _average_window(static, time_range)
    in_trial = {label: i for i, label in enumerate(static.labels)}
    removed = tuple(name for name in model.marker_names if name not in in_trial)
    if removed:
        model = recompile(
            dataclasses.replace(
                model, markers=tuple(m for m in model.markers if m.name in in_trial)
            )
        )
    task_weights = {task.name: task.weight for task in setup.marker_tasks if task.apply}
    without_data = tuple(
        m.name for m in model.markers if np.isnan(targets_all[in_trial[m.name]]).any()
    )
    fitted, weights = [], []
    for marker in model.markers:
        weight = task_weights.get(marker.name, 1.0)  # MarkersReference's default weight
        if weight > 0 and not np.isnan(targets_all[in_trial[marker.name]]).any():
            fitted.append(marker.name)
            weights.append(weight)
    if not fitted:
        raise HistactError(
            static_source,
            f"no marker of model {model.name!r} has a position in the static trial (the model's "
            f"markers: {', '.join(model.marker_names[:6])}...)",
        )
    start_time = float(static.time[0]) if time_range is None else time_range[0]
    coordinate_tasks = []
    for task in setup.coordinate_tasks:
        if not task.apply or task.weight <= 0:
            continue
        if task.name not in model.coordinate_names:
            raise HistactError(
                setup.source,
                f"coordinate task {task.name}: model {model.name!r} has no such coordinate",
            )
        coordinate_tasks.append(
            ik.CoordinateTask(task.name, task.weight, task.value_type, task.value)
        )
    coordinate_values = None
    if any(task.value_type == "from_file" for task in coordinate_tasks):
        if not setup.coordinate_file:
            raise HistactError(
                setup.source, "a coordinate task is from_file but no coordinate_file is set"
            )
        # OpenSim fits GCV splines to the file; the IK interpolates it to the frame's time.
        coordinate_values = read_sto(setup.coordinate_file)
    weights_by_name = dict(zip(fitted, weights, strict=True))
    frame = MarkerTable(
        time=np.array([start_time]),
        frame_numbers=np.array([1]),
        labels=tuple(fitted),
        positions=np.array([[targets_all[in_trial[name]] for name in fitted]]),
        rate=1.0,
    )
    solution = ik.inverse_kinematics(
        model,
        frame,
        weights=weights_by_name,
        coordinate_tasks=coordinate_tasks,
        coordinate_values=coordinate_values,
        step_tolerance=PLACER_STEP_TOLERANCE,
        source=static_source,
        weights_source=setup.source,
    )
    pose = solution.Q[0]
    solver = {
        "solver": "histact.algorithms.inverse_kinematics.inverse_kinematics",
        "objective": float(solution.objective[0]),
        "status": str(solution.status[0]),
        "iterations": int(solution.iterations[0]),
        **solution.parameters,
    }
    index = _marker_index(model)
    targets = np.array([targets_all[in_trial[name]] for name in fitted])
    fitted_index = np.array([index[name] for name in fitted])
    positions = marker_positions(model, pose[None, :])[0]
    errors = np.linalg.norm(positions[fitted_index] - targets, axis=1)
    measured = {name: average[i] for name, i in in_trial.items() if name in index}
    placed, moved = move_markers_to_pose(model, pose, measured)
    return placed, MarkerPlacement(
        coordinates=_frozen_array(pose),
        fitted_markers=tuple(fitted),
        weights=tuple(weights),
        marker_errors=_frozen_array(errors),
        moved_markers=moved,
        removed_markers=removed,
        time_range=time_range,
        solver=solver,
        markers_without_data=without_data,
    )


# =============================================================================================
# The whole ScaleTool
# =============================================================================================


@dataclass(frozen=True)
class ScaleResult:
    """A scale run: the subject's model, the scale factors applied (body -> x, y, z), each
    measurement's numbers, what the marker placer did (``None`` if it did not run), the setup
    and notes (warnings OpenSim would print)."""

    model: Model
    factors: dict[str, np.ndarray]
    measurements: tuple[MeasurementResult, ...]
    placement: MarkerPlacement | None
    setup: ScaleSetup
    notes: tuple[str, ...] = ()
    inputs: dict[str, str] = field(default_factory=dict)

    def record(self) -> dict:
        """Everything about the run as JSON-ready data: parameters, inputs, results."""
        placement = None
        if self.placement is not None:
            pose = self.placement.coordinates
            placement = {
                "time_range": self.placement.time_range,
                "solver": self.placement.solver,
                "static_pose": {
                    c.name: float(v) for c, v in zip(self.model.coordinates, pose, strict=True)
                },
                "static_pose_units": "rad for rotational coordinates, m for translational",
                "marker_errors_m": {
                    name: float(e)
                    for name, e in zip(
                        self.placement.fitted_markers, self.placement.marker_errors, strict=True
                    )
                },
                "marker_weights": dict(
                    zip(self.placement.fitted_markers, self.placement.weights, strict=True)
                ),
                "rms_marker_error_m": float(np.sqrt(np.mean(self.placement.marker_errors**2))),
                "max_marker_error_m": float(self.placement.marker_errors.max()),
                "moved_markers": list(self.placement.moved_markers),
                "removed_markers": list(self.placement.removed_markers),
                "markers_without_data": list(self.placement.markers_without_data),
            }
        return {
            "tool": "histact scale (OpenSim 4.6 ScaleTool behaviour)",
            "inputs": dict(self.inputs),
            "setup": self.setup.as_record(),
            "scale_factors": {name: [float(v) for v in f] for name, f in self.factors.items()},
            "measurements": [
                {
                    "name": m.name,
                    "model_distances_m": list(m.model_distances),
                    "experimental_distances_m": list(m.experimental_distances),
                    "factor": m.factor,
                }
                for m in self.measurements
            ],
            "total_mass_kg": float(sum(b.mass for b in self.model.bodies[1:])),
            "marker_placer": placement,
            "notes": list(self.notes),
        }


def resolve_model_path(value: str | os.PathLike[str] | None) -> Path:
    """``default`` (or nothing) is the project's default model; anything else a file path."""
    if value is None or str(value) == "default":
        return DEFAULT_MODEL
    return Path(value)


def merge_marker_set(model: Model, marker_set_file: str | os.PathLike[str]) -> Model:
    """``Model::updateMarkerSet``: markers of an OpenSim MarkerSet file replace the model's
    markers of the same name and the others are appended (GenericModelMaker's
    ``marker_set_file``). A marker set in the 2.x/3.x form (``<body>`` instead of
    ``socket_parent_frame``, as OpenSim's own example setups have) is upgraded as OpenSim 4.6
    upgrades it (:func:`histact.model.upgrade.upgrade_markers`)."""
    path = Path(marker_set_file)
    marker_set = opensim_xml.parse_file(path).find_object("MarkerSet")
    if marker_set is None:
        raise HistactError(path, "holds no <MarkerSet>")
    upgrade_markers(marker_set)
    new = [e for e in opensim_xml.Document.objects(marker_set) if e.tag == "Marker"]
    document = ET.fromstring(to_xml_string(model))
    objects = document.find("Model/MarkerSet/objects")
    names = {element.get("name") for element in new}
    for element in list(objects):
        if element.get("name") in names:
            objects.remove(element)
    for element in new:
        objects.append(element)
    try:
        return model_from_string(ET.tostring(document, encoding="unicode"), str(path))
    except HistactError as error:
        raise HistactError(path, error.message) from None


def scale_subject(
    model: Model,
    static: MarkerTable,
    setup: ScaleSetup,
    static_source=None,
) -> ScaleResult:
    """OpenSim's ``ScaleTool::run``: model scaler (when ``setup.apply_scaler``), then marker
    placer (when ``setup.apply_placer``), both on ``static``. Nothing is written."""
    if model.length_units not in ("meters", "m"):
        raise HistactError(
            model.source, f"model length units are {model.length_units!r}, not meters"
        )
    notes: list[str] = []
    if setup.max_marker_movement > 0:
        _, movement_notes = average_static_pose(
            static,
            _clamped_range(static.time, setup.placer_time_range),
            static_source,
            setup.max_marker_movement,
        )
        notes += movement_notes
    missing = np.isnan(static.positions[..., 0])
    for label in np.array(static.labels)[missing.any(axis=0) & ~missing.all(axis=0)]:
        notes.append(f"marker {label} is missing in some static frames: averaged over the others")
    factors = {body.name: np.ones(3) for body in model.bodies}
    measurements: tuple[MeasurementResult, ...] = ()
    scaled = model
    if setup.apply_scaler:
        notes += _unknown_bodies_notes(model, setup)
        factors, measurements = scale_factors(model, static, setup, static_source)
        scaled = scale_model(model, factors, setup.mass, setup.preserve_mass_distribution)
    else:
        notes.append("model scaler not applied: the model is not scaled")
    placement = None
    if setup.apply_placer:
        scaled, placement = place_markers(scaled, static, setup, static_source)
        if placement.removed_markers:
            notes.append(
                "markers not in the static trial removed from the model (as OpenSim's "
                "MarkerPlacer does): " + ", ".join(placement.removed_markers)
            )
        if placement.markers_without_data:
            notes.append(
                "markers without any position in the static trial's time range, neither "
                "fitted nor moved (kept where the scaler put them, as OpenSim's MarkerPlacer "
                "does): " + ", ".join(placement.markers_without_data)
            )
    if setup.name:
        scaled = dataclasses.replace(scaled, name=setup.name)
    return ScaleResult(scaled, factors, measurements, placement, setup, tuple(notes))
