"""Inverse kinematics on whole trials, as OpenSim 4.6's ``InverseKinematicsTool`` solves it.

For every frame the coordinates ``q`` minimise OpenSim's IK objective (Simbody's
``Assembler`` with a ``Markers`` goal and one ``QValue`` goal per coordinate task; both goals
carry a factor ½ that does not move the minimum)::

    f(q) = Σ_i w_i·|x_i(q) − x̂_i|² / Σ_i w_i  +  Σ_j w_j·(q_j − q̂_j)²

where ``x_i(q)`` is model marker ``i`` in ground, ``x̂_i`` its measured position, ``w_i`` its
weight, and the sums over ``i`` run over the markers *present in that frame* (a NaN marker is
left out of both sums, as ``SimTK::Markers::calcGoal`` does). The marker term is normalised by
the frame's total marker weight; without coordinate tasks this only scales ``f`` and leaves
the solution unchanged, with them it sets the balance exactly as OpenSim does.
Clamped coordinates are bounded by their range (``Assembler::restrictQ``), locked ones are
held at their default value, coupled (dependent) coordinates follow their
``CoordinateCouplerConstraint`` (OpenSim's default ``constraint_weight`` = Infinity).

How it is solved: a box-constrained Levenberg-Marquardt on the weighted residuals (Gauss-Newton
steps with the analytic marker Jacobians of :func:`histact.model.kinematics.point_jacobians`),
vectorised over frames: every array is frames × ..., and one kinematics call per iteration
serves all the frames still iterating. Where it predicts the objective better, the
Gauss-Newton model is augmented by a secant estimate of the second-order term (NL2SOL,
:func:`_secant_update`): with the centimetre marker errors of real trials plain Gauss-Newton
converges slowly (seen: 2-3× the iterations at 1-2 cm RMS).

OpenSim tracks frame after frame, each starting from the previous frame's solution; solving
strictly in sequence would cost one kinematics call per frame and iteration, so the warm start
is organised coarse to fine instead:

1. the first frame and key frames every ``keyframe_stride`` frames (and the last), together,
   each from the model's default pose (as OpenSim's first ``assemble``), staged root first:
   the coordinates of the bodies nearest ground against their own markers, then deeper ones,
   then all (:func:`_staged_solve`);
2. the frames halfway between solved frames, together, each from the interpolation of its
   solved neighbours (:func:`_interpolate_starts`); then halving the stride again, down to 1
   (frames a pass leaves unconverged after :data:`PASS_ITERATIONS` go on with the next pass).

A key frame whose objective is more than :data:`OUTLIER_RATIO` times the key frames' median
is solved again from the key frames either side of it;
where that lowers its objective, its neighbours are solved again from it in turn. A poor fit
alone does not show a wrong branch: a trial's objective may rise a thousandfold and more where
the markers move on the skin or the model does not match the subject, so a key frame is
tracked on only where a re-solve improves it (tracking every poor key frame through the frames
between, bisecting, cost one kinematics call per frame on such trials: 370 nested solves and
1,800 Jacobian evaluations for a 400-frame heel raise, 14 s instead of 0.8 s).

A still trial (a static pose: no marker ever further than :data:`STILL_DISTANCE` from its place
in the first frame, :func:`_still`) is solved from its first frame instead, as tracking would
go on from it: the first frame from the default pose with every coordinate at once, as
OpenSim's first ``assemble`` solves it (staged as above, and the better of the two kept, only
where that leaves an objective above :data:`DIRECT_OBJECTIVE`: a wrong branch or a poor fit),
to :data:`FIRST_STEP_TOLERANCE` only, as a start; then the residual's second derivatives there,
∂²r/∂z_i∂z_j, by forward differences of the analytic Jacobians (:func:`_curvature`: the point
and a step in each free coordinate, one kinematics call); then the first and every
:data:`STILL_STRIDE`-th frame, evaluated once, then the frames between (with those the first
pass left unfinished), each batch at once. Each frame starts from the last evaluation of the
nearest solved frame (:func:`_predicted_starts`: at the same coordinates two frames differ only
in their measured markers, so the new frame's residual and Jacobian there need no kinematics):
a Gauss-Newton step, then chord steps towards the minimum of the residual's quadratic model r +
J·d + ½·∇²r[d, d] (the frames of a static trial differ by about 1e-3 rad, marker noise moving
weakly determined coordinates, and the linear model's start is then off by its second-order
term, 1e-5 rad, the quadratic model's by 5e-7). A frame stops where its undamped step is below
:data:`CURVED_STEPS` step tolerances and the quadratic model's next step below one
(:func:`_curved_end`), without evaluating the confirmation: S01's 200-frame static trial takes
8 kinematics calls (4 for the first frame's start, one for the second derivatives, one a pass,
one for the marker errors) and 1.2 evaluations with Jacobians a frame (before: 15 calls, 6 of
them for the first frame, and 2.4 a frame from the linear model's starts, a second evaluation
to confirm each; the coarse-to-fine solve: 36 calls), to angles within 4e-8 rad of a solve to a
1e-11 tolerance (5e-8 before). A Newton start from the first frame alone (the second-order term
Σ r·∇²r only, in the objective's quadratic model) is not better: along the weakly determined
coordinates, where the frames differ by 0.03 rad, it gave starts 6e-3 rad off instead of 5e-4;
the quadratic model of the residual itself, 2e-5 to 4e-5.

Last (on either path), a repair pass for local minima that OpenSim's frame-to-frame tracking
would not reach:
a frame in which a rotational coordinate jumps more than :data:`JUMP_LIMIT` from its
neighbour, or whose objective is more than :data:`OUTLIER_RATIO` times a neighbour's, is
solved again from each neighbour's solution and keeps the best; where that lowers the
objective, the frame's neighbours are re-solved from it in turn, and so on, so a better
branch spreads through the frames as tracking would carry it. An unclamped angle that only
turns a joint axis (so q and q + 2π are the same pose) is unwrapped along the trial.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from histact.algorithms.motion import natural_spline
from histact.errors import HistactError
from histact.io import opensim_xml
from histact.model.functions import LinearFunction
from histact.model.kinematics import (
    complete_coordinates,
    coordinates_from_table,
    coupler_chain_jacobian,
    marker_positions,
    match_coordinate_columns,
    point_jacobians,
    station_positions,
)
from histact.model.model import ROTATIONAL, TRANSLATIONAL, Model
from histact.stages.ik import IKSettings
from histact.tables import MarkerTable, TimeSeriesTable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PathLike = str | os.PathLike[str]

VALUE_TYPES = ("default_value", "manual_value", "from_file")

# Per-frame status codes (IKResult.status) and what they mean.
CONVERGED = "converged"
MAX_ITERATIONS = "max_iterations"
NO_MARKERS = "no_markers"
STATUS_MEANINGS = {
    CONVERGED: "the step fell below step_tolerance (or no step could lower the objective)",
    MAX_ITERATIONS: "max_iterations reached before the step fell below step_tolerance",
    NO_MARKERS: "no tracked marker present and no coordinate task: the warm start is kept",
}

# A marker cloud this many times larger or smaller than the model's is in the wrong unit.
UNIT_RATIO_LIMIT = 3.0
# A key frame whose objective is this many times the key frames' median, or a frame whose
# objective is this many times a neighbour's, is solved again from its neighbours' solutions.
OUTLIER_RATIO = 2.0
# So is a frame in which a rotational coordinate moves more than this (rad, 20°) from the last.
JUMP_LIMIT = 0.35
# A re-solve lowering a frame's objective by more than this fraction is an improvement, which
# is then carried on to the frame's neighbours.
IMPROVEMENT = 1e-6
# The staged solve's first stages stop at this step (rad or m), or after STAGE_ITERATIONS:
# they only make a start.
STAGE_STEP_TOLERANCE = 1e-3
STAGE_ITERATIONS = 10
# The most frames one batched solve holds (its Jacobians: about 50 kB a frame, with the
# default model's 22 markers); longer passes are solved in chunks of this many frames.
CHUNK_FRAMES = 2048
# A solve's last step is the undamped one where it is below this many step tolerances.
UNDAMPED_STEPS = 10
# With the residual's second derivatives (a still trial), a solve's last step may be up to
# this many step tolerances, where the quadratic model says the step after it is below the
# tolerance (:func:`_curved_end`).
CURVED_STEPS = 100
# Iterations of one coarse-to-fine pass; frames still iterating go on with the next pass.
PASS_ITERATIONS = 10
# A pass whose solutions (this quantile of its frames) moved at most this many step
# tolerances from their interpolated starts ends the halving: the frames left are solved in one
# last pass (their starts are then within about one step tolerance).
SMOOTH_STEPS = 16
SMOOTH_QUANTILE = 0.9
# A trial in which no marker moves further than this (m) from its place in the first frame is
# still (a static trial): its first frame is solved as the one key frame, every other frame
# from it (:func:`_still`).
STILL_DISTANCE = 0.03
# Its frames are solved from predicted starts (:func:`_predicted_starts`): first every
# STILL_STRIDE-th frame from the first frame's solution, then the others from the nearest
# solved frame's (starts about 5e-7 rad from the solution; 2e-5 to 4e-5 from the first
# frame's alone); each solve from a predicted start begins with the damping PREDICTED_DAMPING
# (1e-3 elsewhere: the start is already near). Every 8th (not 4th): on S01's static trial the
# same 204 iterations and angles within 3.6e-8 rad of a 1e-11-tolerance solve (3.8e-8), 3 %
# less time (fewer frames in the first pass, whose evaluations are smaller batches).
STILL_STRIDE = 8
PREDICTED_DAMPING = 1e-4
# The predicted starts go on from the Gauss-Newton step towards the minimum of the residual's
# quadratic model (:func:`_predicted_starts`) by this many chord steps; its second derivatives
# come from the first frame's Jacobians at steps of CURVATURE_STEP (rad or m) in each free
# coordinate (:func:`_curvature`).
CHORD_STEPS = 2
CURVATURE_STEP = 1e-6
# A still trial's first frame is solved from the default pose with every coordinate at once
# (6 kinematics calls on S01's static trial, 12 staged); where that leaves an objective (mean
# squared marker error, m²) above this, (5 mm)², it is solved again staged, root first.
DIRECT_OBJECTIVE = 0.005**2
# That first solve stops at this step (rad or m; 4 kinematics calls on S01's static trial,
# to 6e-4 rad from the solution, instead of 6 to the step tolerance): the first frame is then
# solved again with the every-STILL_STRIDE-th frames, from its own evaluation, where the
# residual's quadratic model about it is exact to far below the step tolerance.
FIRST_STEP_TOLERANCE = 1e-3
# Objectives (mean squared marker error, m²) below this never count as standing out: (1 µm)².
OBJECTIVE_FLOOR = 1e-8
# A from_file coordinate task's quintic spline (OpenSim's GCVSplineSet(5)) needs this many rows
# of the coordinate file (Woltring's GCVSPL: N ≥ 2m = degree + 1).
MIN_SPLINE_SAMPLES = 6


# ---------------------------------------------------------------------------------------------
# Tasks (weights)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CoordinateTask:
    """An OpenSim ``IKCoordinateTask``: keep coordinate ``name`` near a value, weight ``weight``.

    ``value_type`` is ``default_value`` (the coordinate's default), ``manual_value`` (``value``,
    in the coordinate's SI unit: rad or m, as OpenSim reads the XML ``<value>``) or
    ``from_file`` (the coordinate's column of a coordinate file, OpenSim's quintic spline through
    it evaluated at the marker frame times).
    """

    name: str
    weight: float
    value_type: str = "default_value"
    value: float = 0.0


@dataclass(frozen=True)
class IKTasks:
    """What an OpenSim ``IKTaskSet`` asks for: applied marker tasks (name → weight) and applied
    coordinate tasks. ``not_applied`` names the tasks whose ``apply`` is false."""

    marker_weights: dict[str, float]
    coordinate_tasks: tuple[CoordinateTask, ...] = ()
    not_applied: tuple[str, ...] = ()
    source: str | None = None


def _check_weight(source, name: str, weight) -> float:
    try:
        value = float(weight)
    except (TypeError, ValueError):
        raise HistactError(source, f"task {name!r}: weight {weight!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise HistactError(source, f"task {name!r}: weight {value!r} must be finite and ≥ 0")
    return value


def _check_value_type(source, name: str, value_type: str) -> str:
    value_type = value_type.strip()
    if value_type not in VALUE_TYPES:
        raise HistactError(
            source,
            f"coordinate task {name!r}: value_type {value_type!r} is not one of "
            f"{', '.join(VALUE_TYPES)}",
        )
    return value_type


def read_ik_tasks(path: PathLike) -> IKTasks:
    """Read IK weights: an OpenSim IK task file (``.xml``) or the project's TOML (``.toml``).

    XML: an ``IKTaskSet`` (alone, or inside an ``InverseKinematicsTool`` setup; an
    ``<IKTaskSet file="...">`` reference is followed, relative to the file) holding
    ``IKMarkerTask`` (``apply``, ``weight``) and ``IKCoordinateTask`` (``apply``, ``weight``,
    ``value_type``, ``value``) elements, as OpenSim 4 writes them.

    TOML::

        [markers]                 # marker = weight, or marker = {weight = 1, apply = true}
        RASI = 10.0
        LASI = {weight = 10.0}
        [coordinates.subtalar_angle_r]
        weight = 1000.0
        value_type = "default_value"   # default_value | manual_value | from_file
        value = 0.0                    # rad or m, for manual_value
        apply = true
    """
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return _read_tasks_toml(path)
    return _read_tasks_xml(path)


def _read_tasks_xml(path: Path) -> IKTasks:
    document = opensim_xml.parse_file(path)
    task_set = document.find_object("IKTaskSet")
    if task_set is None:
        raise HistactError(path, "no <IKTaskSet> element: not an OpenSim IK task or setup file")
    referenced = task_set.get("file")
    if referenced and referenced.strip() not in ("", "Unassigned"):
        return _read_tasks_xml(path.parent / referenced.strip())
    marker_weights: dict[str, float] = {}
    coordinate_tasks: list[CoordinateTask] = []
    not_applied: list[str] = []
    seen: set[tuple[str, str]] = set()
    for element in task_set.iter():
        if element.tag not in ("IKMarkerTask", "IKCoordinateTask"):
            continue
        name = (element.get("name") or "").strip()
        if not name:
            raise HistactError(path, f"an <{element.tag}> has no name attribute")
        if (element.tag, name) in seen:
            raise HistactError(path, f"<{element.tag} name={name!r}> appears twice")
        seen.add((element.tag, name))
        # IKTask's apply is a deprecated PropertyBool (only 'true' is true in OpenSim)
        apply = document.legacy_boolean(element, "apply", True)
        weight = _check_weight(path, name, document.double(element, "weight", 1.0))
        if not apply:
            not_applied.append(name)
            continue
        if element.tag == "IKMarkerTask":
            marker_weights[name] = weight
            continue
        value_type = _check_value_type(
            path, name, document.text(element, "value_type", "") or "default_value"
        )
        value = document.double(element, "value", 0.0)
        coordinate_tasks.append(CoordinateTask(name, weight, value_type, value))
    return IKTasks(marker_weights, tuple(coordinate_tasks), tuple(not_applied), str(path))


def _read_tasks_toml(path: Path) -> IKTasks:
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"not a readable TOML file ({error})") from None
    unknown = sorted(set(document) - {"markers", "coordinates"})
    if unknown:
        raise HistactError(
            path, f"unknown table(s) {', '.join(unknown)} (expected [markers], [coordinates])"
        )
    marker_weights: dict[str, float] = {}
    not_applied: list[str] = []
    for name, entry in document.get("markers", {}).items():
        if isinstance(entry, dict):
            extra = sorted(set(entry) - {"weight", "apply"})
            if extra:
                raise HistactError(path, f"marker {name!r}: unknown key(s) {', '.join(extra)}")
            weight = _check_weight(path, name, entry.get("weight", 1.0))
            apply = entry.get("apply", True)
        else:
            weight, apply = _check_weight(path, name, entry), True
        if not isinstance(apply, bool):
            raise HistactError(path, f"marker {name!r}: apply must be true or false")
        if apply:
            marker_weights[name] = weight
        else:
            not_applied.append(name)
    coordinate_tasks = []
    for name, entry in document.get("coordinates", {}).items():
        if not isinstance(entry, dict):
            raise HistactError(path, f"coordinate {name!r}: expected a table with a weight")
        extra = sorted(set(entry) - {"weight", "value_type", "value", "apply"})
        if extra:
            raise HistactError(path, f"coordinate {name!r}: unknown key(s) {', '.join(extra)}")
        if "weight" not in entry:
            raise HistactError(path, f"coordinate {name!r}: weight is missing")
        weight = _check_weight(path, name, entry["weight"])
        value_type = _check_value_type(path, name, str(entry.get("value_type", "default_value")))
        value = entry.get("value", 0.0)
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise HistactError(path, f"coordinate {name!r}: value must be a number")
        apply = entry.get("apply", True)
        if not isinstance(apply, bool):
            raise HistactError(path, f"coordinate {name!r}: apply must be true or false")
        if apply:
            coordinate_tasks.append(CoordinateTask(name, weight, value_type, float(value)))
        else:
            not_applied.append(name)
    return IKTasks(marker_weights, tuple(coordinate_tasks), tuple(not_applied), str(path))


# ---------------------------------------------------------------------------------------------
# Result
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class IKResult:
    """Inverse kinematics of a trial.

    ``Q`` is frames × every model coordinate (model order; rad and m). ``marker_names`` are the
    markers in use (in the file, in the model and tracked; the order of the file, as OpenSim);
    ``marker_errors`` frames × those markers (m, NaN where the marker is missing). The per-frame
    summary follows OpenSim's ``_ik_marker_errors.sto``: ``total_squared_error`` = Σ e² over
    present markers, ``marker_error_rms`` = sqrt(total / number of markers in use) (OpenSim
    counts missing markers in the denominator, with error 0, also a marker of the file with no
    position at all), ``marker_error_max`` = the largest e. ``objective`` is f(q) of the module
    docstring at the solution. ``iterations`` counts the Levenberg-Marquardt steps of each frame
    (all passes), ``status`` is one of :data:`STATUS_MEANINGS`. ``markers_ignored`` are in the
    file but not in the model; ``model_markers_unused`` in the model but not tracked (absent
    from the file, without any position or not weighted); ``markers_absent`` those of them that
    would have been tracked (every model marker without weights, else those weighted > 0) but
    are not in the file or have no position in any frame solved: skipped, as OpenSim's IK skips
    them, and named in ``warnings`` (what OpenSim would warn about).
    """

    time: np.ndarray
    coordinate_names: tuple[str, ...]
    Q: np.ndarray
    rotational: np.ndarray
    marker_names: tuple[str, ...]
    marker_weights: np.ndarray
    marker_errors: np.ndarray
    total_squared_error: np.ndarray
    marker_error_rms: np.ndarray
    marker_error_max: np.ndarray
    objective: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    markers_ignored: tuple[str, ...] = ()
    model_markers_unused: tuple[str, ...] = ()
    markers_absent: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    coordinate_tasks: tuple[CoordinateTask, ...] = ()
    parameters: dict = field(default_factory=dict)

    def coordinates_table(self) -> TimeSeriesTable:
        """The motion as OpenSim's IK writes it: every coordinate, degrees for rotational ones."""
        values = self.Q.copy()
        values[:, self.rotational] = np.rad2deg(values[:, self.rotational])
        return TimeSeriesTable(
            time=self.time.copy(),
            labels=self.coordinate_names,
            data=values,
            name="Coordinates",
            in_degrees=True,
            header={
                "Units are S.I. units (second, meters, Newtons, ...)": "",
                "If the header above contains a line with 'inDegrees', this indicates whether "
                "rotational values are in degrees (yes) or radians (no).": "",
            },
        )

    def marker_errors_table(self) -> TimeSeriesTable:
        """OpenSim's ``_ik_marker_errors.sto``: total_squared_error, marker_error_RMS and
        marker_error_max per frame (m², m, m)."""
        return TimeSeriesTable(
            time=self.time.copy(),
            labels=("total_squared_error", "marker_error_RMS", "marker_error_max"),
            data=np.column_stack(
                (self.total_squared_error, self.marker_error_rms, self.marker_error_max)
            ),
            name="Model Marker Errors from IK",
            in_degrees=False,
        )


# ---------------------------------------------------------------------------------------------
# The problem on the frames being solved
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Problem:
    """Everything the residual needs, as arrays over all frames of the trial."""

    model: Model
    free: np.ndarray  # indices of the solved coordinates among the independent ones
    base: np.ndarray  # frames × independent coordinates: the values of the ones not solved
    lower: np.ndarray  # bounds of the free coordinates (±inf where not clamped)
    upper: np.ndarray
    bodies: np.ndarray  # tracked markers
    locations: np.ndarray
    observed: np.ndarray  # frames × markers × 3, 0 where missing
    marker_scale: np.ndarray  # frames × markers: sqrt(w_i / Σ present w), 0 where missing
    task_coordinates: np.ndarray  # indices into all coordinates
    task_scale: np.ndarray  # sqrt(w_j)
    task_targets: np.ndarray  # frames × tasks
    task_free_column: np.ndarray  # column in the free set, or -1 (dependent: use the chain)
    independent: bool  # the model has couplers: differentiate through them
    rotational_free: np.ndarray  # 1.0 where a free coordinate is rotational, else 0.0

    def full_independent(self, Z: np.ndarray, frames: np.ndarray) -> np.ndarray:
        values = self.base[frames].copy()
        values[:, self.free] = Z
        return values

    def restricted(self, free_subset: np.ndarray, marker_subset: np.ndarray, Z, frames):
        """The same frames with only ``free_subset`` (mask over ``free``) solved, the others
        held at ``Z`` (k × free, for ``frames``), only ``marker_subset`` (mask over markers)
        tracked (weights renormalised; the others left out, so are the joints beyond them)
        and no coordinate task."""
        base = self.base.copy()
        base[np.ix_(frames, self.free)] = Z
        weight = self.marker_scale[:, marker_subset] ** 2
        total = weight.sum(axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            scale = np.where(total > 0, np.sqrt(weight / total), 0.0)
        return replace(
            self,
            free=self.free[free_subset],
            rotational_free=self.rotational_free[free_subset],
            base=base,
            lower=self.lower[free_subset],
            upper=self.upper[free_subset],
            bodies=self.bodies[marker_subset],
            locations=self.locations[marker_subset],
            observed=self.observed[:, marker_subset],
            marker_scale=scale,
            task_coordinates=self.task_coordinates[:0],
            task_scale=self.task_scale[:0],
            task_targets=self.task_targets[:, :0],
            task_free_column=self.task_free_column[:0],
        )

    def evaluate(self, Z: np.ndarray, frames: np.ndarray, jacobians: bool = True):
        """Residuals (k × R), their Jacobian (k × R × free; None without ``jacobians``) and
        marker positions (k × M × 3) at free-coordinate values ``Z`` (k × free) of trial
        frames ``frames`` (k,)."""
        values = self.full_independent(Z, frames)
        k, n = Z.shape
        if jacobians:
            positions, jacobian = point_jacobians(
                self.model,
                values,
                self.bodies,
                self.locations,
                independent=self.independent,
                columns=self.free,
            )
        else:
            positions = station_positions(self.model, values, self.bodies, self.locations)
        scale = self.marker_scale[frames][:, :, None]
        marker_residual = (scale * (positions - self.observed[frames])).reshape(k, -1)
        marker_jacobian = (scale[..., None] * jacobian).reshape(k, -1, n) if jacobians else None
        if self.task_coordinates.size == 0:
            return marker_residual, marker_jacobian, positions
        full = complete_coordinates(self.model, values)
        task_values = full[:, self.task_coordinates]
        task_residual = self.task_scale * (task_values - self.task_targets[frames])
        residual = np.concatenate((marker_residual, task_residual), axis=1)
        if not jacobians:
            return residual, None, positions
        task_jacobian = np.zeros((k, self.task_coordinates.size, n))
        direct = self.task_free_column >= 0
        rows = np.flatnonzero(direct)
        task_jacobian[:, rows, self.task_free_column[rows]] = 1.0
        if not direct.all():
            chain = coupler_chain_jacobian(self.model, values)[..., self.free]
            dependent_rows = np.flatnonzero(~direct)
            task_jacobian[:, dependent_rows] = chain[:, self.task_coordinates[dependent_rows]]
        task_jacobian *= self.task_scale[None, :, None]
        return residual, np.concatenate((marker_jacobian, task_jacobian), axis=1), positions


def _levenberg_marquardt(
    problem: _Problem,
    Z0: np.ndarray,
    frames: np.ndarray,
    *,
    max_iterations: int,
    step_tolerance: float,
    max_step: float,
    linearisation: bool = False,
    damping: float = 1e-3,
    curvature: _Curvature | None = None,
    evaluate_last: bool = True,
):
    """Box-constrained Levenberg-Marquardt, all ``frames`` at once.

    Each frame has its own damping λ (Marquardt scaling diag(JᵀJ), with a small floor so a
    coordinate no marker sees keeps its value): a step that lowers the frame's objective is
    taken and λ shrinks; one that does not is refused and λ grows. A coordinate at a bound
    whose gradient points outwards is held there for the step (projected Gauss-Newton);
    steps are clipped into the box. A frame stops when its step is below ``step_tolerance``
    (rad or m, largest component); that last step is taken without evaluating the problem
    there, its objective the quadratic model's (exact to second order in a step this small).

    With ``curvature`` (:class:`_Curvature`) a frame may also stop where the residual's
    quadratic model says so (:func:`_curved_end`). Without ``evaluate_last`` the last of the
    ``max_iterations`` evaluates nothing: the frames still iterating end at their last
    evaluation, not converged (to go on from it).

    Returns ``Z`` (k × free), objective (k,), iterations (k,) and converged (k,); with
    ``linearisation``, also each frame's last evaluation (a :class:`_Linearisation`).
    """
    Z = np.clip(np.array(Z0, dtype=float), problem.lower, problem.upper)
    k, n = Z.shape
    residual, jacobian, positions = problem.evaluate(Z, frames)
    evaluated = Z.copy()
    cost = 0.5 * np.einsum("fr,fr->f", residual, residual)
    damping = np.full(k, float(damping))
    iterations = np.zeros(k, dtype=int)
    converged = np.zeros(k, dtype=bool)
    gradient = _transpose_times(jacobian, residual)
    hessian = np.matmul(jacobian.transpose(0, 2, 1), jacobian)
    second_order = np.zeros((k, n, n))  # S ≈ Σ r_i ∇²r_i, by secant updates
    use_second_order = np.zeros(k, dtype=bool)  # the model that last predicted better
    active = np.arange(k)
    curvature_rows = None if curvature is None else curvature.rows(problem, frames)
    for iteration in range(max_iterations):
        if active.size == 0:
            break
        z = Z[active]
        g = gradient[active]
        h = hessian[active]
        lam = damping[active]
        held = ((z <= problem.lower) & (g > 0)) | ((z >= problem.upper) & (g < 0))
        diagonal = np.einsum("fnn->fn", h)
        floor = 1e-9 * diagonal.mean(axis=1, keepdims=True) + 1e-20
        secant = use_second_order[active]
        model_hessian = h
        if secant.any():
            model_hessian = h.copy()
            model_hessian[secant] += second_order[active[secant]]

        parts = (model_hessian, diagonal, floor, g, held, z)
        # Done: a step below the tolerance. The last step is the undamped one (λ = 1e-9: with
        # the damping a fraction λ of the way to the minimum would be left), taken where the
        # quadratic model says it lowers the objective, without evaluating the problem there
        # (one kinematics call fewer per solve; so near the optimum the model is exact to
        # far below the tolerance). Where λ has grown so that the undamped step is not small,
        # the frame stops with the damped one (no step of the model lowers the objective).
        curved = np.zeros(active.size, dtype=bool)
        undamped = None
        if curvature is None:
            trial = _trial_point(problem, *parts, lam, max_step)
        else:
            # With the residual's second derivatives, a frame whose undamped step is short
            # is done where the residual's quadratic model says that the step after it is
            # below the tolerance too: its last step goes to the model's next point
            # (:func:`_curved_end`), a confirmation evaluation fewer. The undamped steps
            # come first, so that the frames ending so need no damped step (each frame's
            # steps are its own: the same as when the damped step was taken first and only
            # the frames it left short were tried, as a frame ends only where its undamped
            # step is below CURVED_STEPS tolerances).
            undamped = _trial_point(problem, *parts, np.full(active.size, 1e-9), max_step)
            near = np.flatnonzero(np.abs(undamped - z).max(axis=1) < CURVED_STEPS * step_tolerance)
            trial = undamped.copy()
            if near.size:
                ends, point = _curved_end(
                    problem,
                    curvature,
                    curvature_rows[active[near]],
                    residual[active[near]],
                    jacobian[active[near]],
                    [a[near] for a in parts],
                    step_tolerance,
                    max_step,
                    undamped=undamped[near],
                )
                near = near[ends]
                curved[near], trial[near] = True, point[ends]
            rest = np.flatnonzero(~curved)
            if rest.size:
                trial[rest] = _trial_point(problem, *(a[rest] for a in parts), lam[rest], max_step)
        length = np.abs(trial - z).max(axis=1)
        small = (length < step_tolerance) | curved
        if small.any():
            rows = np.flatnonzero(small & ~curved)
            if undamped is None:
                part = (a[rows] for a in parts)
                undamped_rows = _trial_point(problem, *part, np.full(rows.size, 1e-9), max_step)
            else:
                undamped_rows = undamped[rows]
            short = np.abs(undamped_rows - z[rows]).max(axis=1) < UNDAMPED_STEPS * step_tolerance
            trial[rows[short]] = undamped_rows[short]
            s_small = trial[small] - z[small]
            predicted = cost[active[small]] + _dot(g[small], s_small)
            predicted += 0.5 * _dot(s_small, _times(model_hessian[small], s_small))
            lower = predicted < cost[active[small]]
            done = active[small][lower]
            Z[done] = trial[small][lower]
            cost[done] = predicted[lower]
            iterations[done] += 1
            converged[active[small]] = True
            keep = ~small
            active, z, g, h, lam, trial = (a[keep] for a in (active, z, g, h, lam, trial))
            if active.size == 0:
                break
        if not evaluate_last and iteration == max_iterations - 1:
            break
        trial_frames = frames[active]
        r_new, j_new, p_new = problem.evaluate(trial, trial_frames)
        cost_new = 0.5 * np.einsum("fr,fr->f", r_new, r_new)
        iterations[active] += 1
        better = cost_new < cost[active]
        accept = active[better]
        r_accepted, j_accepted = r_new[better], j_new[better]
        g_new = _transpose_times(j_accepted, r_accepted)
        # NL2SOL's model switch: next time use whichever quadratic model (Gauss-Newton, or
        # with S) predicted this step's actual change of the objective better.
        s_taken = trial[better] - z[better]
        gauss_newton = _dot(g[better], s_taken) + 0.5 * _dot(s_taken, _times(h[better], s_taken))
        augmented = gauss_newton + 0.5 * _dot(s_taken, _times(second_order[accept], s_taken))
        change = cost_new[better] - cost[accept]
        use_second_order[accept] = np.abs(augmented - change) < np.abs(gauss_newton - change)
        second_order[accept] = _secant_update(
            second_order[accept],
            step=s_taken,
            gradient_change=g_new - g[better],
            target=g_new - _transpose_times(jacobian[accept], r_accepted),
        )
        Z[accept] = evaluated[accept] = trial[better]
        residual[accept], positions[accept] = r_accepted, p_new[better]
        cost[accept] = cost_new[better]
        gradient[accept] = g_new
        jacobian[accept] = j_accepted
        hessian[accept] = np.matmul(j_accepted.transpose(0, 2, 1), j_accepted)
        damping[accept] = np.maximum(lam[better] * 0.1, 1e-12)
        damping[active[~better]] = lam[~better] * 10.0
        # Done, too: no step lowers the objective even with very strong damping.
        done = damping[active] > 1e12
        converged[active[done]] = True
        active = active[~done]
    if linearisation:
        return (
            Z,
            cost,
            iterations,
            converged,
            _Linearisation(evaluated, residual, jacobian, positions, hessian),
        )
    return Z, cost, iterations, converged


def _joined(parts: list[_Linearisation]) -> _Linearisation:
    """The linearisations of several solves, one after another."""
    return _Linearisation(
        *(
            np.concatenate([getattr(p, name) for p in parts])
            for name in _Linearisation.__annotations__
        )
    )


def _rows(known, rows):
    """The linearisations ``rows`` of ``known``."""
    return _Linearisation(*(getattr(known, name)[rows] for name in _Linearisation.__annotations__))


@dataclass(frozen=True)
class _Linearisation:
    """Frames' last evaluations in a solve: the point ``z`` (k × free), the residuals there
    (k × R), their Jacobian (k × R × free), the marker positions (k × M × 3) and JᵀJ
    (k × free × free)."""

    z: np.ndarray
    residual: np.ndarray
    jacobian: np.ndarray
    positions: np.ndarray
    hessian: np.ndarray


def _predicted_starts(
    problem: _Problem, sources, known: _Linearisation, frames, max_step, curvature=None
):
    """Starts for ``frames`` (k,), each from the last evaluation of a solved frame ``sources``
    (k,; ``known``, k rows, row i that of ``sources[i]``), with no kinematics. At the same
    coordinates ``z`` only the measured markers (and coordinate targets) differ between two
    frames, so frame ``f``'s residual and Jacobian there follow from its source ``n``'s
    exactly: r_f(z) = s_f·(x(z) − x̂_f) (s_f the weights of ``f``'s present markers) and
    J_f(z) = (s_f / s_n)·J_n(z), the coordinate tasks' rows unchanged but for their targets (a
    marker present in ``f`` but not in ``n`` is left out).

    The start is one Gauss-Newton step from ``z``, the minimum of the residual's linear model,
    and with ``curvature`` (a :class:`_Curvature`: the residual's second derivatives at a
    nearby point) :data:`CHORD_STEPS` more towards the minimum of its quadratic model
    r_f(z + d) ≈ r + J·d + ½·∇²r[d, d] (:func:`_curved_step`). Two frames of a static trial
    differ by about 1e-3 rad (marker noise moving the weakly determined coordinates), so the
    linear model's start is off by its second-order term: on S01's static trial the first step
    from it was 1e-5 rad (median; 4e-5 at the 90th percentile; measured from the nearest of
    every 4th frame), two evaluations to the 1e-6 tolerance; from the quadratic model's, 5e-7 (2e-6,
    at most 5e-6): one evaluation (:func:`_curved_end`). Each step is :func:`_trial_point`'s
    undamped one (λ = 1e-9: rotations at most ``max_step``, held at and clipped into the
    bounds)."""
    frames, sources = np.asarray(frames, dtype=int), np.asarray(sources, dtype=int)
    k, n_markers = frames.size, problem.bodies.size
    marker_rows = 3 * n_markers
    scale = problem.marker_scale[frames]
    ratio = _scale_ratio(scale, problem.marker_scale[sources])
    residual = np.empty(known.residual.shape)
    residual[:, :marker_rows] = (
        scale[:, :, None] * (known.positions - problem.observed[frames])
    ).reshape(k, -1)
    residual[:, marker_rows:] = known.residual[:, marker_rows:] + problem.task_scale * (
        problem.task_targets[sources] - problem.task_targets[frames]
    )
    if (ratio == 1.0).all():  # the same markers as the sources: J_f = J_n, JᵀJ as solved
        jacobian, hessian = known.jacobian, known.hessian
    else:
        jacobian = _row_scale(ratio, residual.shape[1])[:, :, None] * known.jacobian
        hessian = np.matmul(jacobian.transpose(0, 2, 1), jacobian)
    z = known.z
    gradient = _transpose_times(jacobian, residual)
    parts = _step_parts(problem, hessian, gradient, z)
    # Frames predicted from one source with its markers and held coordinates share its system.
    groups = None
    if jacobian is known.jacobian:
        groups = _groups(np.column_stack((sources, parts[4])))
    point = _trial_point(problem, *parts, np.full(k, 1e-9), max_step, groups)
    if curvature is None:
        return point
    rows = curvature.rows(problem, frames)
    for _ in range(CHORD_STEPS):
        point, _ = _curved_step(
            problem, curvature, rows, residual, jacobian, parts, point, max_step, groups
        )
    return point


def _groups(keys: np.ndarray):
    """The frames (rows of ``keys``) with equal keys: for :func:`_damped_step`, the first
    frame of each group, each frame's group and its rank in it, and the largest group's
    size."""
    _, first, group, counts = np.unique(
        keys, axis=0, return_index=True, return_inverse=True, return_counts=True
    )
    group = group.reshape(-1)
    order = np.argsort(group, kind="stable")
    rank = np.empty(group.size, dtype=int)
    rank[order] = np.arange(group.size) - np.repeat(np.cumsum(counts) - counts, counts)
    return first, group, rank, int(counts.max())


def _model(curvature, rows, residual, jacobian, d):
    """The residual's quadratic model about a point where it is ``residual`` (k × R) with
    Jacobian ``jacobian`` (k × R × n), at displacements ``d`` (k × n): r + J·d + ½·∇²r[d, d],
    and the model's gradient J(d)ᵀ·r(d) with J(d) = J + ∇²r·d (∇²r the ``curvature``'s, each
    frame's rows scaled by ``rows``: :meth:`_Curvature.rows`). Both through products with
    ∇²r laid out as (free², R) and (R, free²), no k × R × n array formed, in row blocks
    (:func:`_blocked_product`)."""
    k, n = d.shape
    first, second = curvature.first, curvature.second
    bend = _blocked_product(d[:, first] * d[:, second], curvature.pairs)  # ∇²r[d, d]
    model_residual = residual + _times(jacobian, d) + 0.5 * rows * bend
    weighted = _blocked_product(rows * model_residual, curvature.stacked)
    total = np.zeros((k, n, n))  # Σ_r r_r ∇²r_r, symmetric
    total[:, first, second] = weighted
    total[:, second, first] = weighted
    gradient = _transpose_times(jacobian, model_residual) + _times(total, d)
    return model_residual, gradient


#: The largest m·n·k of one matrix product in :func:`_blocked_product`: OpenBLAS computes a
#: product up to 65536 × GEMM_MULTITHREAD_THRESHOLD (4 by default) on one thread.
SINGLE_THREAD_PRODUCT = 1 << 18


def _blocked_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` (k × p times p × q) as products of row blocks each small enough for the
    BLAS to compute on one thread (:data:`SINGLE_THREAD_PRODUCT`): a product of all the
    frames at once is split between threads, which on a busy machine waits for a core
    (milliseconds); one product per frame (a stacked product) costs a call each, 4 times
    as long as the blocks for S01's 163 frames × 150 pairs × 66 rows."""
    rows = max(1, SINGLE_THREAD_PRODUCT // max(1, b.shape[0] * b.shape[1]))
    if a.shape[0] <= rows:
        return a @ b
    out = np.empty((a.shape[0], b.shape[1]))
    for start in range(0, a.shape[0], rows):
        np.matmul(a[start : start + rows], b, out=out[start : start + rows])
    return out


def _curved_step(problem, curvature, rows, residual, jacobian, parts, point, max_step, groups=None):
    """One chord step on the residual's quadratic model (:func:`_model`) about the point
    ``parts[-1]`` (:func:`_step_parts`: its JᵀJ, held coordinates, ...) from ``point``: the
    model's gradient there, the undamped system of the point about which the model is
    (:func:`_trial_point`, λ = 1e-9), not the model's own J(d)ᵀJ(d) (so no new system to
    solve per frame: the steps converge linearly, at a rate that grows with d; within 1e-3 rad
    of the model's centre two steps did as well as Gauss-Newton's on the model). Returns the
    new point and the model's objective ½|r|² at ``point``."""
    hessian, diagonal, floor, _, held, z = parts
    model_residual, gradient = _model(curvature, rows, residual, jacobian, point - z)
    lam = np.full(point.shape[0], 1e-9)
    system = (hessian, diagonal, floor, gradient, held, point, lam, max_step, groups)
    return _trial_point(problem, *system), 0.5 * np.einsum(
        "fr,fr->f", model_residual, model_residual
    )


def _curved_end(
    problem, curvature, rows, residual, jacobian, parts, step_tolerance, max_step, undamped=None
):
    """Which frames (at points ``parts[-1]``, evaluated: ``residual``, ``jacobian``) end with
    their undamped step: those whose undamped Gauss-Newton step is below CURVED_STEPS step
    tolerances and after which the residual's quadratic model (:func:`_curved_step`) steps
    less than the tolerance. Returns that mask and the model's point after both steps.
    ``undamped``: the frames' undamped trial points, where already known."""
    z = parts[-1]
    if undamped is None:
        undamped = _trial_point(problem, *parts, np.full(z.shape[0], 1e-9), max_step)
    short = np.abs(undamped - z).max(axis=1) < CURVED_STEPS * step_tolerance
    after, _ = _curved_step(problem, curvature, rows, residual, jacobian, parts, undamped, max_step)
    ends = short & (np.abs(after - undamped).max(axis=1) < step_tolerance)
    return ends, after


def _scale_ratio(scale, reference):
    """s_f / s_n per marker (frames × markers), 0 where the reference lacks the marker."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(reference > 0, scale / np.where(reference > 0, reference, 1), 0)


def _row_scale(ratio, n_rows):
    """Each residual row's factor (frames × rows): the marker's ratio on its three rows, 1 on
    the coordinate tasks' rows."""
    rows = np.ones((ratio.shape[0], n_rows))
    rows[:, : 3 * ratio.shape[1]] = np.repeat(ratio, 3, axis=1)
    return rows


def _step_parts(problem, hessian, gradient, z):
    """What :func:`_trial_point` takes before λ: the model Hessian, its diagonal and floor,
    the gradient, the coordinates held at a bound and the point."""
    held = ((z <= problem.lower) & (gradient > 0)) | ((z >= problem.upper) & (gradient < 0))
    diagonal = np.einsum("fnn->fn", hessian)
    floor = 1e-9 * diagonal.mean(axis=1, keepdims=True) + 1e-20
    return hessian, diagonal, floor, gradient, held, z


@dataclass(frozen=True)
class _Curvature:
    """The residual's second derivatives ∂²r/∂z_i∂z_j at a solved frame, for the pairs
    i ≤ j (``first``, ``second``) on which some row depends (a marker moves with the
    coordinates between ground and its body only: on S01's model 150 of the 529), as
    ``stacked`` (R × pairs) and ``pairs`` (its transpose, contiguous, the pairs i < j doubled:
    ∇²r[d, d] = pairs-products of d_i·d_j), and that frame's marker weights ``marker_scale``
    (markers,), from which another frame's follow (:meth:`rows`)."""

    first: np.ndarray
    second: np.ndarray
    pairs: np.ndarray
    stacked: np.ndarray
    marker_scale: np.ndarray

    def rows(self, problem: _Problem, frames) -> np.ndarray:
        """The factor of each residual row of ``frames`` (frames × R) by which their second
        derivatives are this frame's: a marker's weights over this frame's, 1 on the
        coordinate tasks' rows."""
        ratio = _scale_ratio(problem.marker_scale[frames], self.marker_scale)
        return _row_scale(ratio, 3 * ratio.shape[1] + problem.task_coordinates.size)


def _curvature(problem: _Problem, known: _Linearisation, frame: int) -> _Curvature:
    """The residual's second derivatives at ``frame``'s last evaluation (``known``, one row):
    forward differences of the analytic Jacobians, the point and all free coordinates' steps
    (of :data:`CURVATURE_STEP`) in one kinematics call (so that its rounding is the same in
    each), symmetrised. A coordinate that moves no tracked marker and no task (a zero
    Jacobian column: a joint beyond every marker) has no second derivatives either: its rows
    and columns are set to 0, not left at the differences' rounding (which the model's
    undamped step would turn into a long step of a coordinate nothing holds)."""
    z = known.z[0]
    n = z.size
    points = z + CURVATURE_STEP * np.vstack((np.zeros(n), np.eye(n)))
    _, jacobians, _ = problem.evaluate(points, np.full(n + 1, frame))
    second = (jacobians[1:] - jacobians[:1]) / CURVATURE_STEP  # i × R × j
    second = 0.5 * (second + second.transpose(2, 1, 0))
    unseen = ~(known.jacobian[0] != 0).any(axis=0)
    second[unseen] = 0.0
    second[:, :, unseen] = 0.0
    first, other = np.triu_indices(n)
    values = second[first, :, other]  # pairs × R
    used = (values != 0).any(axis=1)
    first, other, values = first[used], other[used], values[used]
    doubled = np.where(first < other, 2.0, 1.0)[:, None] * values
    return _Curvature(
        first,
        other,
        np.ascontiguousarray(doubled),
        np.ascontiguousarray(values.T),
        problem.marker_scale[frame].copy(),
    )


def _trial_point(
    problem, model_hessian, diagonal, floor, gradient, held, z, lam, max_step, groups=None
):
    """Where each frame's damped (λ) step leads from ``z``: the step of
    :func:`_damped_step`, shortened so that no rotation exceeds ``max_step`` (far from the
    solution the Gauss-Newton model is poor, and one long step can cross into another basin,
    a twisted limb), clipped into the box."""
    step = _damped_step(model_hessian, diagonal, floor, lam, gradient, held, groups)
    longest = np.abs(step * problem.rotational_free).max(axis=1, keepdims=True)
    step *= np.minimum(1.0, max_step / np.maximum(longest, 1e-300))
    return np.clip(z + step, problem.lower, problem.upper)


def _damped_step(model_hessian, diagonal, floor, lam, gradient, held, groups=None) -> np.ndarray:
    """The Levenberg-Marquardt step of each frame: (M + λ·diag(JᵀJ + floor))·δ = −g, with
    the held coordinates' rows and columns replaced by δ = 0. ``groups`` (:func:`_groups`)
    names frames whose systems are the same: each such system is solved once, for all its
    frames' right-hand sides together."""
    if groups is not None:
        first, group, rank, width = groups
        system = _damped_system(*(a[first] for a in (model_hessian, diagonal, floor, lam, held)))
        rhs = np.zeros((first.size, gradient.shape[1], width))
        rhs[group, :, rank] = -np.where(held, 0.0, gradient)
        return np.linalg.solve(system, rhs)[group, :, rank]
    system = _damped_system(model_hessian, diagonal, floor, lam, held)
    return np.linalg.solve(system, np.where(held, 0.0, -gradient)[..., None])[..., 0]


def _damped_system(model_hessian, diagonal, floor, lam, held) -> np.ndarray:
    """The systems of :func:`_damped_step`."""
    n = model_hessian.shape[1]
    eye, index = np.eye(n), np.arange(n)
    system = model_hessian.copy()
    system[:, index, index] += lam[:, None] * (diagonal + floor)
    some = np.flatnonzero(held.any(axis=1))
    if some.size:
        hold = held[some]
        free_mask = (~hold).astype(float)
        part = system[some] * free_mask[:, :, None] * free_mask[:, None, :]
        part[hold] = 0.0
        part += hold.astype(float)[:, :, None] * eye
        system[some] = part
    return system


def _dot(a, b):
    """Row-wise dot products of two frames × n arrays."""
    return np.einsum("fi,fi->f", a, b)


def _times(matrices, vectors):
    """frames × n × n times frames × n."""
    return np.matmul(matrices, vectors[:, :, None])[:, :, 0]


def _transpose_times(matrices, vectors):
    """frames × r × n transposed times frames × r: Jᵀr per frame."""
    return np.matmul(vectors[:, None, :], matrices)[:, 0, :]


def _secant_update(S, step, gradient_change, target):
    """NL2SOL's update of the second-order term S ≈ Σ r_i ∇²r_i of the Hessian (Dennis, Gay
    & Welsch 1981, ACM TOMS 7:348, eq. 4.2 and the sizing of §5): the symmetric rank-two
    change nearest S with S⁺·s = y♯ = (J⁺ − J)ᵀ r⁺, scaled down first by
    τ = min(1, |sᵀy♯| / |sᵀSs|). All arrays are frames × ...; a frame whose yᵀs is not
    positive keeps its S."""
    s, y = step, gradient_change
    Ss = _times(S, s)
    sSs = np.abs(_dot(s, Ss))
    tau = np.minimum(1.0, np.abs(_dot(s, target)) / np.where(sSs > 0, sSs, 1.0))
    tau = np.where(sSs > 0, tau, 1.0)
    v = target - tau[:, None] * Ss
    ys = _dot(y, s)
    inverse = np.where(ys > 1e-300, 1.0 / np.where(ys > 1e-300, ys, 1.0), 0.0)
    a = v * inverse[:, None]  # S⁺ = τS + (a yᵀ + y aᵀ) − (vᵀs / (yᵀs)²) y yᵀ
    b = y * (_dot(v, s) * inverse**2)[:, None]
    return (
        S * tau[:, None, None]
        + a[:, :, None] * y[:, None, :]
        + y[:, :, None] * a[:, None, :]
        - b[:, :, None] * y[:, None, :]
    )


def _staged_solve(problem, Z0, frames, setup, solver, linearisation=False):
    """Solve from a distant start (the default pose): first the coordinates of the bodies
    nearest ground against their own markers, then deeper bodies, then everything. Each
    stage is a small, nearly rigid fit, so a wrong limb configuration cannot be chosen while
    the root is still far off. The root (the shallowest bodies with markers) is a stage of its
    own, deeper bodies come two levels of markers at a time (pelvis; thighs, shanks and trunk;
    feet: one stage per level cost a third more kinematics calls for no better start). The
    stages before the last only bring the start near, so they stop early
    (STAGE_STEP_TOLERANCE, STAGE_ITERATIONS)."""
    Z = np.clip(np.array(Z0, dtype=float), problem.lower, problem.upper)
    iterations = np.zeros(len(frames), dtype=int)
    coarse = {
        "max_iterations": min(solver["max_iterations"], STAGE_ITERATIONS),
        "step_tolerance": max(solver["step_tolerance"], STAGE_STEP_TOLERANCE),
        "max_step": solver["max_step"],
    }
    depths = np.unique(setup.marker_depth)
    for depth in np.unique(np.concatenate((depths[:1], depths[2::2], depths[-1:]))):
        free_subset = setup.free_depth <= depth
        marker_subset = setup.marker_depth <= depth
        if not free_subset.any() or not marker_subset.any() or free_subset.all():
            continue
        sub = problem.restricted(free_subset, marker_subset, Z, frames)
        z, _, its, _ = _levenberg_marquardt(sub, Z[:, free_subset], frames, **coarse)
        Z[:, free_subset] = z
        iterations += its
    z, cost, its, conv, *known = _levenberg_marquardt(
        problem, Z, frames, **solver, linearisation=linearisation
    )
    return (z, cost, its + iterations, conv, *known)


# ---------------------------------------------------------------------------------------------
# The whole trial
# ---------------------------------------------------------------------------------------------


def _select_frames(markers: MarkerTable, time_range, source) -> np.ndarray:
    time = np.asarray(markers.time, dtype=float)
    if time.size == 0:
        raise HistactError(source, "the marker file has no frames")
    if time_range is None:
        return np.arange(time.size)
    start, end = (float(v) for v in time_range)
    if math.isnan(start) or math.isnan(end):
        raise HistactError(source, f"time range {time_range!r} is not two numbers")
    if end < start:
        raise HistactError(
            source, f"empty time range: the end {end:g} s is before the start {start:g} s"
        )
    tolerance = 1e-9 * max(1.0, float(np.abs(time).max()))
    chosen = np.flatnonzero((time >= start - tolerance) & (time <= end + tolerance))
    if chosen.size == 0:
        raise HistactError(
            source,
            f"empty time range: no frame between {start:g} s and {end:g} s (the markers run "
            f"from {time[0]:g} s to {time[-1]:g} s)",
        )
    return chosen


def _check_units(model, bodies, locations, observed, present, names, source) -> None:
    """Refuse markers whose scale disagrees with the model's by more than UNIT_RATIO_LIMIT
    (a file in mm labelled m, or the reverse): distances between markers on one body are
    fixed in the model, so compare them with the same distances in the file."""
    # Every pair of markers on one body at once: the median over the frames holding both.
    a, b = np.triu_indices(bodies.size, 1)
    same = bodies[a] == bodies[b]
    a, b = a[same], b[same]
    model_distance = np.linalg.norm(locations[a] - locations[b], axis=1)
    both = present[:, a] & present[:, b]
    usable = (model_distance >= 1e-3) & both.any(axis=0)
    a, b, both = a[usable], b[usable], both[:, usable]
    measured = np.linalg.norm(observed[:, a] - observed[:, b], axis=2)
    with np.errstate(invalid="ignore"):
        medians = np.nanmedian(np.where(both, measured, np.nan), axis=0) if a.size else []
    ratios = list(np.asarray(medians) / model_distance[usable])
    if not ratios:  # no two markers on one body: compare the spread about the centroid
        default_pose = marker_positions(model, model.default_values[None, :])[0]
        index = [model.marker_names.index(name) for name in names]
        model_cloud = default_pose[index]
        model_spread = np.sqrt(((model_cloud - model_cloud.mean(0)) ** 2).sum(1).mean())
        frames = np.flatnonzero(present.all(axis=1))
        if frames.size == 0 or model_spread < 1e-3 or len(names) < 2:
            return
        cloud = observed[frames]
        spread = np.sqrt(((cloud - cloud.mean(1, keepdims=True)) ** 2).sum(2).mean(1))
        ratios = [float(np.median(spread)) / model_spread]
    ratio = float(np.median(ratios))
    if 1.0 / UNIT_RATIO_LIMIT <= ratio <= UNIT_RATIO_LIMIT:
        return
    factors = {1000.0: "mm", 100.0: "cm", 10.0: "mm or cm", 0.001: "m", 0.01: "m", 0.1: "cm"}
    nearest = min(factors, key=lambda f: abs(math.log(ratio / f)))
    raise HistactError(
        source,
        f"marker distances are {ratio:.4g} times the model's (markers {', '.join(names[:4])}"
        f"{', ...' if len(names) > 4 else ''}): the Units in the file header look wrong (the "
        f"values look like {factors[nearest]}); fix the header, do not rescale the model",
    )


@dataclass(frozen=True, eq=False)
class _Setup:
    """The problem of one trial and what the result reports about it."""

    problem: _Problem
    time: np.ndarray
    tracked: tuple[str, ...]
    marker_weights: np.ndarray
    present: np.ndarray  # frames × tracked markers
    total_weight: np.ndarray  # frames
    markers_ignored: tuple[str, ...]
    model_markers_unused: tuple[str, ...]
    markers_absent: tuple[str, ...]  # needed, but not in the file or without any position
    markers_without_data: int  # of those, in the file (OpenSim's RMS counts them)
    warnings: tuple[str, ...]
    tasks: tuple[CoordinateTask, ...]
    marker_depth: np.ndarray  # joints between ground and each tracked marker's body
    free_depth: np.ndarray  # the same for the body each free coordinate moves
    start: np.ndarray  # the default pose (free coordinates), inside the bounds
    periodic: np.ndarray  # free coordinates that may be shifted by 2π (unwrapped)


def _set_up(
    model: Model,
    markers: MarkerTable,
    weights,
    coordinate_tasks,
    time_range,
    coordinate_values,
    check_units: bool,
    source,
    weights_source,
    coordinates_source=None,
) -> _Setup:
    frames_kept = _select_frames(markers, time_range, source)
    time = np.asarray(markers.time, dtype=float)[frames_kept]
    n_frames = time.size
    prescribed = [c.name for c in model.coordinates if c.prescribed]
    if prescribed:
        raise HistactError(
            model.source or None,
            f"prescribed coordinates are not supported: {', '.join(prescribed)}",
        )

    # -- which markers are tracked, with which weights (OpenSim's MarkersReference rules)
    file_labels = tuple(markers.labels)
    model_names = set(model.marker_names)
    weights = dict(weights or {})
    # The markers the model needs: those weighted > 0, or without weights every model marker.
    if weights:
        needed = [name for name, w in weights.items() if w > 0 and name in model_names]
        candidates = [label for label in file_labels if label in weights]
    else:
        needed = list(model.marker_names)
        candidates = list(file_labels)
    # Model markers the file lacks, or holds no position of in any frame solved, are skipped
    # (OpenSim's IK leaves them out, with a warning); file markers the model lacks are ignored.
    positions = np.asarray(markers.positions, dtype=float)[frames_kept]
    has_data = np.isfinite(positions).all(axis=2).any(axis=0)
    absent = [name for name in needed if name not in file_labels]
    empty = [
        label
        for label in candidates
        if label in model_names and not has_data[file_labels.index(label)]
    ]
    warnings = []
    how = f" weighted in {weights_source}" if weights and weights_source else ""
    if absent:
        warnings.append(
            f"{len(absent)} marker(s) of model {model.name!r}{how} not in the marker file, "
            f"skipped (as OpenSim's IK skips them): {', '.join(absent)}"
        )
    if empty:
        warnings.append(
            f"{len(empty)} marker(s) with no position in any frame solved, skipped: "
            f"{', '.join(empty)}"
        )
    markers_ignored = tuple(label for label in candidates if label not in model_names)
    tracked = tuple(label for label in candidates if label in model_names and label not in empty)
    if not tracked:
        raise HistactError(
            source,
            f"no marker of the file is a marker of model {model.name!r} with a position in the "
            f"frames solved (file: {_some(file_labels)}; model: {_some(model.marker_names)})",
        )
    marker_weights = np.array([weights.get(name, 1.0) for name in tracked])
    if not (marker_weights > 0).any():
        raise HistactError(weights_source, "every tracked marker has weight 0")
    unused = tuple(name for name in model.marker_names if name not in tracked)
    file_index = [file_labels.index(name) for name in tracked]
    model_markers = [model.markers[model.marker_names.index(name)] for name in tracked]
    bodies = np.array([marker.body for marker in model_markers], dtype=int)
    locations = np.array([marker.location_in_body for marker in model_markers]).reshape(-1, 3)
    observed = positions[:, file_index, :]
    present = np.isfinite(observed).all(axis=2)
    if check_units:
        _check_units(model, bodies, locations, observed, present, tracked, source)
    weighted_present = present * marker_weights[None, :]
    total_weight = weighted_present.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        marker_scale = np.where(
            total_weight[:, None] > 0, np.sqrt(weighted_present / total_weight[:, None]), 0.0
        )

    # -- coordinates: free (independent, not locked), bounds where clamped
    independent_index = np.flatnonzero(~model.dependent)
    coordinates = [model.coordinates[i] for i in independent_index]
    locked = np.array([c.locked for c in coordinates], dtype=bool)
    free = np.flatnonzero(~locked)
    base = np.asarray(model.default_values, dtype=float)[independent_index]
    ranges = np.asarray(model.ranges, dtype=float)[independent_index]
    clamped = np.array([c.clamped for c in coordinates], dtype=bool)
    lower = np.where(clamped, ranges[:, 0], -np.inf)[free]
    upper = np.where(clamped, ranges[:, 1], np.inf)[free]

    # -- coordinate tasks (one on a locked coordinate is dropped, as OpenSim's AssemblySolver)
    tasks = []
    for task in coordinate_tasks:
        if task.name not in model.coordinate_names:
            raise HistactError(
                weights_source, f"coordinate task {task.name!r}: no such coordinate in the model"
            )
        if not model.coordinate(task.name).locked:
            tasks.append(task)
    task_coordinates = np.array([model.coordinate_index(t.name) for t in tasks], dtype=int)
    task_targets = _task_targets(
        model, tasks, time, coordinate_values, weights_source, coordinates_source
    )
    free_position = {int(c): i for i, c in enumerate(independent_index[free])}
    task_free_column = np.array([free_position.get(int(k), -1) for k in task_coordinates])

    # -- depth in the body tree, for the staged start
    depth = np.zeros(len(model.bodies), dtype=int)
    for body in range(1, len(model.bodies)):
        depth[body] = depth[model.parents[body]] + 1
    coordinate_body = {}
    for joint in model.joints:
        for name in joint.coordinates:
            coordinate_body[name] = joint.child_body
    free_depth = np.array([depth[coordinate_body[coordinates[i].name]] for i in free])

    problem = _Problem(
        model=model,
        free=free,
        base=np.repeat(base[None, :], n_frames, axis=0),
        lower=lower,
        upper=upper,
        bodies=bodies,
        locations=locations,
        observed=np.where(present[..., None], observed, 0.0),
        marker_scale=marker_scale,
        task_coordinates=task_coordinates,
        task_scale=np.sqrt(np.array([t.weight for t in tasks], dtype=float)),
        task_targets=task_targets,
        task_free_column=task_free_column.astype(int),
        independent=bool(model.couplers),
        rotational_free=np.array(
            [coordinates[i].motion_type != TRANSLATIONAL for i in free], dtype=float
        ),
    )
    return _Setup(
        problem=problem,
        time=time,
        tracked=tracked,
        marker_weights=marker_weights,
        present=present,
        total_weight=total_weight,
        markers_ignored=markers_ignored,
        model_markers_unused=unused,
        markers_absent=tuple(absent + empty),
        markers_without_data=len(empty),
        warnings=tuple(warnings),
        tasks=tuple(tasks),
        marker_depth=depth[bodies],
        free_depth=free_depth,
        start=np.clip(base[free], lower, upper),
        periodic=_periodic_coordinates(model, [coordinates[i].name for i in free]),
    )


def _periodic_coordinates(model: Model, names) -> np.ndarray:
    """Which of the coordinates ``names`` change nothing when moved by 2π: unclamped, used
    only as the angle of joint rotation axes with slope ±1 (a LinearFunction), and by no
    coupler. Their solutions are unwrapped frame to frame, as tracking keeps them."""
    uses: dict[str, list[bool]] = {}
    for joint in model.joints:
        for position, axis in enumerate(joint.axes):
            for name in axis.coordinates:
                function = axis.function
                unit_slope = isinstance(function, LinearFunction) and abs(function.slope) == 1
                uses.setdefault(name, []).append(position < 3 and unit_slope)
    coupled = {c.independent for c in model.couplers} | {c.dependent for c in model.couplers}
    return np.array(
        [
            not model.coordinate(name).clamped
            and name not in coupled
            and bool(uses.get(name))
            and all(uses[name])
            for name in names
        ],
        dtype=bool,
    )


def _some(names, count: int = 6) -> str:
    return ", ".join(names[:count]) + (", ..." if len(names) > count else "")


def _task_targets(
    model, tasks, time, coordinate_values, weights_source, coordinates_source
) -> np.ndarray:
    """q̂_j for every frame: frames × tasks.

    A ``from_file`` task follows its column of the coordinate file as OpenSim 4.6's
    ``InverseKinematicsTool::populateReferences`` makes it: the file's rotational columns in
    radians (``convertDegreesToRadians``; here only where the header says ``inDegrees=yes``:
    OpenSim 4.6 converts even when it says ``no``, measured),
    then ``GCVSplineSet(5, ...)`` with error variance 0, the natural quintic spline through
    the samples (:func:`histact.algorithms.motion.natural_spline`), evaluated at the marker frames'
    times. A file of fewer than :data:`MIN_SPLINE_SAMPLES` rows (which OpenSim's spline
    refuses) is interpolated linearly, a single row held as a constant pose. Frames outside
    the file's time range are refused, where OpenSim would extrapolate the spline."""
    targets = np.zeros((time.size, len(tasks)))
    from_file = [t.name for t in tasks if t.value_type == "from_file"]
    if from_file:
        file_source = coordinates_source or weights_source
        if coordinate_values is None:
            raise HistactError(
                weights_source,
                f"coordinate task(s) {', '.join(from_file)} take their value from a coordinate "
                "file, and none was given",
            )
        try:
            columns = match_coordinate_columns(model, coordinate_values.labels)
        except ValueError as error:
            raise HistactError(file_source, str(error)) from None
        missing = [n for n in from_file if model.coordinate_index(n) not in columns]
        if missing:
            raise HistactError(
                file_source,
                f"no column for coordinate task(s) {', '.join(missing)} (value_type from_file "
                f"in {weights_source})",
            )
        file_time = np.asarray(coordinate_values.time, dtype=float)
        if file_time.size == 0:
            raise HistactError(file_source, "the coordinate file has no rows")
        file_values = coordinates_from_table(model, coordinate_values, file_source)
        wanted = [model.coordinate_index(n) for n in from_file]
        if not np.isfinite(file_values[:, wanted]).all() or not np.isfinite(file_time).all():
            raise HistactError(
                file_source, f"a column of {', '.join(from_file)} (or time) holds NaN or Inf"
            )
        if file_time.size > 1 and not (np.diff(file_time) > 0).all():
            raise HistactError(file_source, "times do not increase from row to row")
        tolerance = 1e-9 * max(1.0, float(np.abs(file_time).max()))
        if file_time.size > 1 and (
            time.min() < file_time[0] - tolerance or time.max() > file_time[-1] + tolerance
        ):
            raise HistactError(
                file_source,
                f"the coordinates run from {file_time[0]:g} s to {file_time[-1]:g} s and do not "
                f"cover the marker frames from {time.min():g} s to {time.max():g} s",
            )
        interpolated = _interpolate_rows(file_time, file_values[:, wanted], time)
        from_file_values = dict(zip(from_file, interpolated.T, strict=True))
    for j, task in enumerate(tasks):
        k = model.coordinate_index(task.name)
        if task.value_type == "default_value":
            targets[:, j] = model.coordinates[k].default_value
        elif task.value_type == "manual_value":
            targets[:, j] = task.value
        else:
            targets[:, j] = from_file_values[task.name]
    return targets


def _interpolate_rows(file_time, values, time) -> np.ndarray:
    """``values`` (rows × columns, at ``file_time``) at ``time``: the natural quintic spline
    through the rows (OpenSim's ``GCVSplineSet(5)``, variance 0) from MIN_SPLINE_SAMPLES rows
    on, linear interpolation below that, one row held constant."""
    if file_time.size >= MIN_SPLINE_SAMPLES:
        inside = np.clip(time, file_time[0], file_time[-1])  # within the checked tolerance
        return natural_spline(file_time, values)(inside).reshape(time.size, values.shape[1])
    if file_time.size > 1:
        return np.column_stack([np.interp(time, file_time, column) for column in values.T])
    return np.repeat(values[:1], time.size, axis=0)


def _interpolate_starts(new: np.ndarray, known: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Starts for frames ``new`` from the solutions ``values`` (known × free) of the frames
    ``known`` (increasing): the cubic through the two solved frames either side (Lagrange,
    error of order h⁴, so smooth motion needs about one Gauss-Newton step fewer per frame than
    from a straight line), the straight line between the nearest two where a side has only
    one."""
    right = np.searchsorted(known, new)  # known[right - 1] < new < known[right]
    right = np.clip(right, 1, known.size - 1)
    cubic = (right >= 2) & (right + 1 < known.size)
    starts = np.empty((new.size, values.shape[1]))
    a, b = known[right - 1], known[right]
    t = ((new - a) / (b - a))[:, None]
    starts[:] = (1 - t) * values[right - 1] + t * values[right]
    if cubic.any():
        i = right[cubic]
        nodes = np.stack([known[i - 2], known[i - 1], known[i], known[i + 1]], axis=1)
        x = new[cubic].astype(float)[:, None]
        weights = np.ones((x.shape[0], 4))
        for j in range(4):
            for m in range(4):
                if m != j:
                    weights[:, j] *= (x[:, 0] - nodes[:, m]) / (nodes[:, j] - nodes[:, m])
        neighbours = np.stack([values[i - 2], values[i - 1], values[i], values[i + 1]], axis=1)
        starts[cubic] = np.einsum("kj,kjn->kn", weights, neighbours)
    return starts


def _suspects(Z: np.ndarray, objective: np.ndarray, rotational: np.ndarray) -> np.ndarray:
    """Frames to check against their neighbours: both frames of a step in which a rotational
    coordinate moves more than JUMP_LIMIT, and every frame whose objective is more than
    OUTLIER_RATIO times a neighbour's."""
    if len(Z) < 2:
        return np.zeros(0, dtype=int)
    jump = (np.abs(np.diff(Z, axis=0)) * rotational).max(axis=1) > JUMP_LIMIT
    worse_than_next = objective[:-1] > OUTLIER_RATIO * objective[1:] + OBJECTIVE_FLOOR
    worse_than_previous = objective[1:] > OUTLIER_RATIO * objective[:-1] + OBJECTIVE_FLOOR
    suspect = np.zeros(len(Z), dtype=bool)
    suspect[:-1] |= jump | worse_than_next
    suspect[1:] |= jump | worse_than_previous
    return np.flatnonzero(suspect)


def _nearest(sorted_frames: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """For each of ``frames``, the index of the nearest of ``sorted_frames`` (increasing)."""
    right = np.clip(np.searchsorted(sorted_frames, frames), 0, sorted_frames.size - 1)
    left = np.clip(right - 1, 0, None)
    nearer_left = np.abs(frames - sorted_frames[left]) <= np.abs(sorted_frames[right] - frames)
    return np.where(nearer_left, left, right)


def _still(setup: _Setup) -> bool:
    """Whether no tracked marker is ever further than STILL_DISTANCE from where it is in the
    first frame (nor present where the first frame lacks it): a static trial."""
    present = setup.present
    if (present & ~present[:1]).any():
        return False
    observed = setup.problem.observed
    distance = np.linalg.norm(observed - observed[:1], axis=2)
    return bool((np.where(present, distance, 0.0) <= STILL_DISTANCE).all())


def _solve_trial(
    setup: _Setup,
    *,
    keyframe_stride: int,
    solver: dict,
    chunk_frames: int,
    still: bool = False,
    progress=None,
):
    """Coarse-to-fine over the trial, or from its first frame where ``still`` (module
    docstring), each batched solve at most ``chunk_frames`` frames at a time. Returns Z
    (frames × free), objective, iterations and converged. ``progress(n)`` is told of every n
    frames solved for the first time."""
    problem = setup.problem
    n_frames, n_free = setup.time.size, problem.free.size
    Z = np.zeros((n_frames, n_free))
    objective = np.full(n_frames, np.inf)
    iterations = np.zeros(n_frames, dtype=int)
    converged = np.zeros(n_frames, dtype=bool)
    solved = np.zeros(n_frames, dtype=bool)

    def solve(
        frames,
        start,
        staged=False,
        max_iterations=None,
        linearisation=False,
        **options,
    ):
        """Solve ``frames`` from ``start``, each keeping its best solution so far; with
        ``linearisation``, return the frames' last evaluations (frames solved once each);
        ``options`` are :func:`_levenberg_marquardt`'s (damping, curvature, ...)."""
        limits = {**solver, "max_iterations": max_iterations or solver["max_iterations"]}
        limits.update(options)
        parts = []
        for first in range(0, frames.size, chunk_frames):  # frames are independent
            chunk = slice(first, first + chunk_frames)
            if staged:
                part = _staged_solve(
                    problem, start[chunk], frames[chunk], setup, limits, linearisation
                )
            else:
                part = _levenberg_marquardt(
                    problem, start[chunk], frames[chunk], **limits, linearisation=linearisation
                )
            parts.append(part)
        known = _joined([part[4] for part in parts]) if linearisation else None
        z, cost, its, conv = (
            np.concatenate(arrays) for arrays in zip(*(p[:4] for p in parts), strict=True)
        )
        np.add.at(iterations, frames, its)
        # A frame solved from several starts at once keeps its lowest objective.
        order = np.lexsort((cost, frames))
        frames, first = np.unique(frames[order], return_index=True)
        pick = order[first]
        z, cost, conv = z[pick], cost[pick], conv[pick]
        better = cost <= objective[frames]  # always true the first time a frame is solved
        frames = frames[better]
        Z[frames] = z[better]
        objective[frames] = cost[better]
        converged[frames] = conv[better]
        fresh = int(np.count_nonzero(~solved[frames]))
        solved[frames] = True
        if progress is not None and fresh:
            progress(fresh)
        return known

    def resolve_from_neighbours(sequence: np.ndarray, suspects: np.ndarray) -> None:
        """Solve the frames ``sequence[suspects]`` again from the solutions of their
        neighbours in ``sequence`` (frames in time order), each keeping the better; where
        that lowers a frame's objective, its neighbours are solved again from it, and so on:
        a better branch spreads through the sequence as frame-to-frame tracking carries it.
        All the frames of one round are one batched solve."""
        for _ in range(sequence.size):
            if suspects.size == 0:
                break
            previous = objective[sequence[suspects]].copy()
            targets = np.concatenate((suspects, suspects))
            sources = np.concatenate((suspects - 1, suspects + 1))
            inside = (sources >= 0) & (sources < sequence.size)
            solve(sequence[targets[inside]], Z[sequence[sources[inside]]])
            improved = suspects[objective[sequence[suspects]] < previous * (1 - IMPROVEMENT)]
            suspects = np.unique(np.concatenate((improved - 1, improved + 1)))
            suspects = suspects[(suspects >= 0) & (suspects < sequence.size)]

    def from_first_frame() -> None:
        """A still trial (:func:`_still`): the first frame from the default pose, every
        coordinate at once (as OpenSim's first assemble; root first where that fits poorly,
        DIRECT_OBJECTIVE), to FIRST_STEP_TOLERANCE, and the residual's second derivatives
        there (:func:`_curvature`); then the first and every STILL_STRIDE-th frame,
        evaluated once, each from the start its markers ask of the first frame's evaluation
        (:func:`_predicted_starts`); then the frames between and those the first pass did not
        end, each from the nearest solved frame's last evaluation (an unfinished frame's
        own)."""
        sources = np.array([0])
        # As OpenSim's first assemble: every coordinate at once from the default pose; only a
        # fit that is not close (a wrong branch, or a poor model) is solved again root first,
        # and the better of the two kept. Both only to FIRST_STEP_TOLERANCE: the first frame
        # is finished with the first pass, from its own evaluation.
        first = {"step_tolerance": max(solver["step_tolerance"], FIRST_STEP_TOLERANCE)}
        known = solve(sources, setup.start[None, :], linearisation=True, **first)
        if 2.0 * objective[0] > DIRECT_OBJECTIVE:
            direct = Z[0].copy()
            staged = solve(sources, setup.start[None, :], staged=True, linearisation=True, **first)
            if (Z[0] != direct).any():
                known = staged
        curvature = _curvature(problem, known, 0)
        objective[0], converged[0] = np.inf, False  # a start only: solved again below
        every = np.arange(0, n_frames, STILL_STRIDE)
        for frames, last in ((every, False), (None, True)):
            # The first pass evaluates its frames once: those its quadratic model does not
            # end go on in the last, each from its own evaluation (its nearest source).
            frames = np.flatnonzero(~solved | ~converged) if last else frames
            parts = []
            for first in range(0, frames.size, chunk_frames):  # the predictions' memory bounded
                chunk = frames[first : first + chunk_frames]
                nearest = _nearest(sources, chunk)
                start = _predicted_starts(
                    problem,
                    sources[nearest],
                    _rows(known, nearest),
                    chunk,
                    solver["max_step"],
                    curvature,
                )
                parts.append(
                    solve(
                        chunk,
                        start,
                        max_iterations=None if last else 1,
                        linearisation=not last,
                        damping=PREDICTED_DAMPING,
                        curvature=curvature,
                        evaluate_last=last,
                    )
                )
            if not last and parts:  # the first frame's new evaluation replaces its first
                sources, known = frames, _joined(parts)

    def coarse_to_fine() -> None:
        """Steps 1 and 2 of the module docstring: key frames, then halving strides."""
        # 1. The first frame and the key frames every `stride` frames (and the last), from the
        #    default pose, root first (as OpenSim's first assemble).
        stride = 1 << max(0, int(keyframe_stride).bit_length() - 1)
        keys = np.unique(np.append(np.arange(0, n_frames, stride), n_frames - 1))
        solve(keys, np.repeat(setup.start[None, :], keys.size, axis=0), staged=True)
        # A key frame fitting far worse than the others may have landed on a wrong branch (a
        # wrong pelvis or limb configuration): solve it again from the key frames either side of
        # it, and carry an improvement on to their neighbours in turn. A key frame whose fit is
        # poor only because its markers are (soft-tissue motion, a model that does not match)
        # costs one re-solve; the objective alone cannot tell the two apart.
        limit = OUTLIER_RATIO * np.median(objective[keys]) + OBJECTIVE_FLOOR
        resolve_from_neighbours(keys, np.flatnonzero(objective[keys] > limit))
        # 2. Halve the stride: new frames start from the interpolation of their solved neighbours.
        #    A pass stops after PASS_ITERATIONS; the frames it leaves unconverged go on with the
        #    next pass (so the few slow frames do not cost a kinematics call each per pass).
        #    Where the solutions of a pass moved less than SMOOTH_STEPS step tolerances from their
        #    interpolated starts (most frames), the motion is smooth at this scale, and every
        #    frame left is solved in one last pass (its starts, from solved frames half as far
        #    apart, are some 16 times nearer still).
        pending = np.zeros(0, dtype=int)
        while stride > 1:
            stride //= 2
            last = stride == 1
            new = np.flatnonzero((np.arange(n_frames) % (1 if last else stride) == 0) & ~solved)
            if new.size:
                known = np.flatnonzero(solved)
                start = _interpolate_starts(new, known, Z[known])
                frames = np.concatenate((new, pending))
                solve(
                    frames,
                    np.vstack((start, Z[pending])),
                    max_iterations=None if last else PASS_ITERATIONS,
                )
                pending = frames[~converged[frames]]
                moved = np.abs(Z[new] - start).max(axis=1)
                if (
                    not last
                    and np.quantile(moved, SMOOTH_QUANTILE)
                    <= SMOOTH_STEPS * solver["step_tolerance"]
                ):
                    stride = 2
        if pending.size:
            solve(pending, Z[pending])

    if still:
        from_first_frame()
    else:
        coarse_to_fine()
    # 3. Repair: a frame that jumps away from a neighbour, or fits far worse than one, may sit
    #    in a local minimum that frame-to-frame tracking would not reach. Solve it again from
    #    each neighbour's solution (keeping the better) and carry any improvement on to the
    #    next frames, as OpenSim's tracking would.
    resolve_from_neighbours(np.arange(n_frames), _suspects(Z, objective, problem.rotational_free))
    # 4. A periodic coordinate may have come out 2π from its neighbours' (the same pose):
    #    unwrap it, so the motion is continuous as OpenSim's tracking leaves it.
    if setup.periodic.any():
        Z[:, setup.periodic] = np.unwrap(Z[:, setup.periodic], axis=0)
    return Z, objective, iterations, converged


def inverse_kinematics(
    model: Model,
    markers: MarkerTable,
    *,
    weights: Mapping[str, float] | None = None,
    coordinate_tasks: Sequence[CoordinateTask] = (),
    time_range: tuple[float, float] | None = None,
    coordinate_values: TimeSeriesTable | None = None,
    max_iterations: int = IKSettings.max_iterations,
    step_tolerance: float = IKSettings.step_tolerance,
    max_step: float = 0.2,
    keyframe_stride: int = 32,
    chunk_frames: int = CHUNK_FRAMES,
    check_units: bool = True,
    source: PathLike | None = None,
    weights_source: PathLike | None = None,
    coordinates_source: PathLike | None = None,
) -> IKResult:
    """Joint coordinates that best fit measured markers, frame by frame (see the module
    docstring for the objective, which is OpenSim 4.6 ``InverseKinematicsTool``'s).

    ``weights`` maps marker names to weights, as the applied ``IKMarkerTask`` of an OpenSim
    task file: when given (and not empty) only those markers are tracked. Without weights every
    model marker weighs 1. A marker missing in some frames (NaN) is left out of those frames;
    a tracked model marker the file lacks, or holds no position of in any frame solved, is
    skipped (``markers_absent``, with a warning in ``warnings``), as OpenSim's IK skips it.
    Markers in the file but not in the model are ignored (``markers_ignored``); a file with no
    model marker with a position raises :class:`HistactError`.
    ``coordinate_tasks`` adds Σ w_j (q_j − q̂_j)²; a ``from_file`` task needs
    ``coordinate_values`` (a .mot/.sto table, degrees converted as its header says), which is
    splined to the marker times as OpenSim's tool does (:func:`_task_targets`) and must cover
    them. ``time_range`` (start, end) in s keeps the frames within it.

    Solver parameters: ``max_iterations`` per frame and solve (a coarse-to-fine pass stops
    at PASS_ITERATIONS and hands its unconverged frames on), ``step_tolerance`` (rad or m: a
    frame has converged when no coordinate moves more in a step; the defaults of both are
    :class:`~histact.stages.ik.IKSettings`'s), ``max_step`` (the longest
    rotation step, rad, a trust limit far from the solution), ``keyframe_stride`` (frames between
    the key frames solved first; rounded down to a power of two), ``chunk_frames`` (the most
    frames one batched solve holds: memory stays bounded on long trials, and as frames are
    solved independently the result does not depend on it). ``check_units`` refuses a
    marker cloud 3× larger or smaller than the model's. ``source`` / ``weights_source`` /
    ``coordinates_source`` name the files in error messages.
    """
    if (
        max_iterations < 1
        or not step_tolerance > 0
        or not max_step > 0
        or keyframe_stride < 1
        or chunk_frames < 1
    ):
        raise ValueError(
            "max_iterations, step_tolerance, max_step, keyframe_stride, chunk_frames must be > 0"
        )
    setup = _set_up(
        model,
        markers,
        weights,
        coordinate_tasks,
        time_range,
        coordinate_values,
        check_units,
        source,
        weights_source,
        coordinates_source,
    )
    solver = {
        "max_iterations": int(max_iterations),
        "step_tolerance": float(step_tolerance),
        "max_step": float(max_step),
    }
    from histact.progress import bar

    still = setup.time.size > 1 and _still(setup)
    with bar(setup.time.size, "ik", unit="frame") as shown:
        Z, _, iterations, converged = _solve_trial(
            setup,
            keyframe_stride=keyframe_stride,
            solver=solver,
            chunk_frames=int(chunk_frames),
            still=still,
            progress=shown.update,
        )
    n_frames = setup.time.size
    # The objective and marker errors at the solution, evaluated (the solver's last steps
    # are taken on its quadratic model).
    residual, _, positions = setup.problem.evaluate(Z, np.arange(n_frames), jacobians=False)
    objective = 0.5 * np.einsum("fr,fr->f", residual, residual)
    Q = complete_coordinates(model, setup.problem.full_independent(Z, np.arange(n_frames)))
    present = setup.present
    errors = np.where(present, np.linalg.norm(positions - setup.problem.observed, axis=2), np.nan)
    squared = np.where(present, errors**2, 0.0)
    total_squared = squared.sum(axis=1)
    status = np.where(converged, CONVERGED, MAX_ITERATIONS).astype(object)
    status[(setup.total_weight <= 0) & (len(setup.tasks) == 0)] = NO_MARKERS
    independent = [model.coordinates[i] for i in np.flatnonzero(~model.dependent)]
    parameters = {
        "max_iterations": int(max_iterations),
        "step_tolerance": float(step_tolerance),
        "max_step": float(max_step),
        "keyframe_stride": int(keyframe_stride),
        "chunk_frames": int(chunk_frames),
        "pass_iterations": PASS_ITERATIONS,
        "still_distance_m": STILL_DISTANCE,
        "solved_as": "still trial, from its first frame" if still else "key frames, halving",
        "outlier_ratio": OUTLIER_RATIO,
        "jump_limit_rad": JUMP_LIMIT,
        "check_units": bool(check_units),
        "time_range": None if time_range is None else [float(v) for v in time_range],
        "objective": "sum_i w_i |x_i - x_hat_i|^2 / sum_i w_i + sum_j w_j (q_j - q_hat_j)^2",
        "locked": [c.name for c in independent if c.locked],
        "clamped": [c.name for c in independent if c.clamped and not c.locked],
    }
    if any(task.value_type == "from_file" for task in setup.tasks):
        parameters["from_file_values"] = (
            "natural quintic spline through the coordinate file's rows (OpenSim "
            "GCVSplineSet(5), variance 0) at the marker frame times"
        )
    return IKResult(
        time=setup.time,
        coordinate_names=model.coordinate_names,
        Q=Q,
        rotational=np.array([c.motion_type == ROTATIONAL for c in model.coordinates]),
        marker_names=setup.tracked,
        marker_weights=setup.marker_weights,
        marker_errors=errors,
        total_squared_error=total_squared,
        marker_error_rms=np.sqrt(total_squared / (len(setup.tracked) + setup.markers_without_data)),
        marker_error_max=np.sqrt(squared.max(axis=1)),
        objective=2.0 * objective,
        iterations=iterations,
        status=status.astype(str),
        markers_ignored=setup.markers_ignored,
        model_markers_unused=setup.model_markers_unused,
        markers_absent=setup.markers_absent,
        warnings=setup.warnings,
        coordinate_tasks=setup.tasks,
        parameters=parameters,
    )


def objective_values(
    model: Model,
    markers: MarkerTable,
    Q,
    *,
    weights: Mapping[str, float] | None = None,
    coordinate_tasks: Sequence[CoordinateTask] = (),
    time_range: tuple[float, float] | None = None,
    coordinate_values: TimeSeriesTable | None = None,
) -> np.ndarray:
    """OpenSim's IK objective f(q) of the module docstring, per frame, at coordinates ``Q``
    (frames × every model coordinate, rad and m; the frames of ``markers`` within
    ``time_range``), with the markers, weights and coordinate tasks of
    :func:`inverse_kinematics`: the measure by which two solutions of the same trial (histact's
    and OpenSim's, say) compare. Locked coordinates count at their default value."""
    setup = _set_up(
        model, markers, weights, coordinate_tasks, time_range, coordinate_values, False, None, None
    )
    Q = np.asarray(Q, dtype=float)
    if Q.shape != (setup.time.size, len(model.coordinates)):
        raise ValueError(
            f"Q is {Q.shape}; expected {setup.time.size} frames × {len(model.coordinates)}"
        )
    problem = setup.problem
    Z = Q[:, ~model.dependent][:, problem.free]
    residual, _, _ = problem.evaluate(Z, np.arange(setup.time.size), jacobians=False)
    return np.einsum("fr,fr->f", residual, residual)
