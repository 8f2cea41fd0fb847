"""Coordinates as OpenSim's AnalyzeTool hands them to StaticOptimization.

``AnalyzeTool::run`` (OpenSim 4.6, ``OpenSim/Tools/AnalyzeTool.cpp``) forms the states from the
coordinates file (``formCompleteStorages``: values from the (filtered) coordinate splines,
speeds from their derivatives, a coordinate the file lacks at its default value with speed
zero), sets them frame by frame and then calls ``Model::assemble``, which satisfies the
model's constraints by moving *positions only*:

* a locked coordinate goes to its locked value, the value it had when ``initSystem`` locked
  it: its ``default_value``;
* a coordinate that a ``CoordinateCouplerConstraint`` makes dependent goes to
  ``scale_factor·f(q_independent)`` (``Model::createAssemblySolver`` gives dependent
  coordinates no goal, so the independent ones stay where the file put them);
* speeds are not projected: a dependent coordinate keeps the derivative of its own column
  (zero when the file has none), a locked one the derivative of its column.

Measured with OpenSim 4.6 on Rajagopal2016 (``tests/test_static_optimization_rajagopal.py``):
after ``assemble`` a patella coordinate written as 17.9 (the knee angle in degrees in a
column OpenSim does not convert, being of the Coupled type) is at the knee angle in radians,
and a locked subtalar angle written as 0.3 rad is at 0, while both keep the speeds given.
Histact's kinematics take every column literally, so without this step a muscle crossing
such a coordinate (the patella's quadriceps, the subtalar's gastrocnemius and tibialis
anterior) has another length than in OpenSim, and static optimization another answer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from histact.algorithms.inverse_dynamics import (
    complete_motion,
    coordinates_for_trial,
    inverse_dynamics,
)
from histact.algorithms.motion import (
    CoordinateMotion,
    fitted_samples,
    natural_spline,
    smooth_coordinates,
)
from histact.model.kinematics import complete_coordinates, match_coordinate_columns
from histact.model.model import Model
from histact.tables import TimeSeriesTable

#: A position change below this (rad or m) is not reported as a change made by assembly.
REPORT_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Assembly:
    """Positions after OpenSim's assembly and what it changed.

    ``q`` frames × coordinates; ``locked`` the locked independent coordinates (held at their
    default values); ``dependent`` the coupled ones (computed from their couplers); ``moved``
    {coordinate: largest |change|} for those whose given values assembly changed;
    ``speeds_zeroed``: dependent coordinates whose speeds are zero because the file has no
    column for them (see the module docstring).
    """

    q: np.ndarray
    locked: tuple[str, ...]
    dependent: tuple[str, ...]
    moved: dict[str, float] = field(default_factory=dict)
    speeds_zeroed: tuple[str, ...] = ()

    def record(self) -> dict:
        """The JSON-ready description written into so_report.json."""
        return {
            "method": "OpenSim AnalyzeTool: Model::assemble on positions, speeds as given",
            "locked_coordinates_at_default": list(self.locked),
            "dependent_coordinates_from_couplers": list(self.dependent),
            "changed_by_assembly_max_abs": dict(self.moved),
            "dependent_speeds_zero_no_column": list(self.speeds_zeroed),
        }


def locked_independent(model: Model) -> np.ndarray:
    """Mask over coordinates: locked and not dependent on a coupler."""
    return np.array(
        [c.locked and not dep for c, dep in zip(model.coordinates, model.dependent, strict=True)],
        dtype=bool,
    )


def assemble_positions(model: Model, q, speeds_zeroed: tuple[str, ...] = ()) -> Assembly:
    """``q`` (frames × coordinates, SI) as ``Model::assemble`` leaves it: locked coordinates
    at their default values, dependent ones from their couplers (module docstring)."""
    given = np.atleast_2d(np.asarray(q, dtype=float))
    values = given.copy()
    locked = locked_independent(model)
    defaults = np.array([c.default_value for c in model.coordinates], dtype=float)
    values[:, locked] = defaults[locked]
    dependent = np.asarray(model.dependent, dtype=bool)
    if dependent.any():
        values[:, dependent] = np.nan
        values = complete_coordinates(model, values)
    change = np.abs(values - given)
    change = np.where(np.isnan(given), 0.0, change)
    worst = change.max(axis=0, initial=0.0)
    names = model.coordinate_names
    return Assembly(
        q=values,
        locked=tuple(n for n, flag in zip(names, locked, strict=True) if flag),
        dependent=tuple(n for n, flag in zip(names, dependent, strict=True) if flag),
        moved={
            n: float(w)
            for n, w, moved in zip(names, worst, worst > REPORT_TOLERANCE, strict=True)
            if moved
        },
        speeds_zeroed=tuple(speeds_zeroed),
    )


@dataclass(frozen=True, eq=False)
class TrialCoordinates:
    """A coordinates file read as AnalyzeTool reads it: ``table`` the assembled independent
    coordinates (SI, for the inverse dynamics), ``raw`` frames × coordinates as the file gives
    them (SI, dependent columns the file lacks from their couplers), ``assembly`` what
    assembly did, ``needs_own_speeds`` the coordinates whose speeds must come from ``raw``
    rather than from the assembled motion."""

    table: TimeSeriesTable
    raw: np.ndarray
    assembly: Assembly
    needs_own_speeds: np.ndarray


def trial_coordinates(model: Model, table: TimeSeriesTable, source=None) -> TrialCoordinates:
    """Read ``table`` (a .mot/.sto for ``model``) and assemble its positions
    (:func:`assemble_positions`); errors as :func:`coordinates_for_trial`, except that a
    locked coordinate may be left out (AnalyzeTool holds it at its default anyway)."""
    present = np.zeros(len(model.coordinates), dtype=bool)
    present[list(match_coordinate_columns(model, table.labels))] = True
    absent_locked = np.flatnonzero(locked_independent(model) & ~present)
    if absent_locked.size:
        defaults = np.array([model.coordinates[k].default_value for k in absent_locked])
        rotational = np.asarray(model.rotational)[absent_locked]
        if table.in_degrees:
            defaults = np.where(rotational, np.rad2deg(defaults), defaults)
        table = TimeSeriesTable(
            time=table.time,
            labels=table.labels + tuple(model.coordinate_names[k] for k in absent_locked),
            data=np.hstack([table.data, np.tile(defaults, (len(table.time), 1))]),
            name=table.name,
            in_degrees=table.in_degrees,
            header=table.header,
        )
    raw = coordinates_for_trial(model, table, source)
    dependent = np.asarray(model.dependent, dtype=bool)
    missing = dependent & ~present
    names = model.coordinate_names
    assembly = assemble_positions(
        model, raw, speeds_zeroed=tuple(n for n, m in zip(names, missing, strict=True) if m)
    )
    independent = ~dependent
    assembled = TimeSeriesTable(
        time=np.asarray(table.time, dtype=float),
        labels=tuple(n for n, keep in zip(names, independent, strict=True) if keep),
        data=assembly.q[:, independent],
        name=table.name,
        in_degrees=False,
    )
    moved = np.array([n in assembly.moved for n in names])
    return TrialCoordinates(assembled, raw, assembly, missing | (moved & present))


def analyze_tool_speeds(
    model: Model, trial: TrialCoordinates, motion: CoordinateMotion, lowpass_hz=None
) -> np.ndarray:
    """The speeds AnalyzeTool leaves after assembly: ``motion.qdot`` (the assembled motion),
    except dependent coordinates without a column (zero) and coordinates whose columns
    assembly moved (the derivative of their own column, filtered and splined as the others:
    ``lowpass_hz`` as given to the inverse dynamics)."""
    speeds = np.array(motion.qdot, dtype=float)
    own = np.flatnonzero(trial.needs_own_speeds)
    if own.size == 0:
        return speeds
    zero = np.array([model.coordinate_names[k] in trial.assembly.speeds_zeroed for k in own])
    from_file = own[~zero]
    if from_file.size:
        cutoff = None if lowpass_hz is None or lowpass_hz < 0 else lowpass_hz
        smoothed = smooth_coordinates(
            trial.table.time, trial.raw[:, from_file], lowpass_hz=cutoff, output_times=motion.time
        )
        speeds[:, from_file] = smoothed.qdot
    speeds[:, own[zero]] = 0.0
    return speeds


def analyze_tool_accelerations(
    model: Model, trial: TrialCoordinates, motion: CoordinateMotion, lowpass_hz=None
) -> np.ndarray:
    """StaticOptimization's target accelerations (frames × coordinates at ``motion.time``).

    ``StaticOptimizationTarget::computeConstraintVector`` takes the first derivative of
    ``GCVSplineSet(5, states)``'s speed columns, and those speeds are the coordinate splines'
    derivatives sampled at the storage's times (``formCompleteStorages``, after the filter's
    padding and resampling): a natural quintic spline through sampled speeds, not the second
    derivative of the coordinate spline that the inverse dynamics uses (they part near the
    ends of an unfiltered trial). Locked coordinates accelerate at zero, dependent ones as
    their couplers make them (``u̇_d = s·(f″·u_i² + f′·u̇_i)``)."""
    cutoff = None if lowpass_hz is None or lowpass_hz < 0 else lowpass_hz
    fit_time, fit_values, *_ = fitted_samples(trial.table.time, trial.table.data, cutoff)
    speeds = natural_spline(fit_time, fit_values)(fit_time, 1)
    independent = ~np.asarray(model.dependent, dtype=bool)
    accelerations = np.full(motion.q.shape, np.nan)
    accelerations[:, independent] = natural_spline(fit_time, speeds)(motion.time, 1)
    accelerations[:, locked_independent(model)] = 0.0
    speeds_now = np.where(np.asarray(model.dependent)[None, :], np.nan, motion.qdot)
    return complete_motion(model, motion.q, speeds_now, accelerations)[2]


def analyze_tool_correction(
    model: Model, motion: CoordinateMotion, speeds, accelerations
) -> np.ndarray:
    """What AnalyzeTool's ``speeds`` (:func:`analyze_tool_speeds`) and target
    ``accelerations`` (:func:`analyze_tool_accelerations`) add to the inverse-dynamics
    generalized forces of the assembled ``motion`` (frames × coordinates):
    ``ID(q, u, u̇) − ID(q, q̇, q̈)``, gravity and loads cancelling (Simbody's coupler
    constraint at the acceleration level involves only the independent speed)."""
    zero = np.zeros(3)
    speeds = np.asarray(speeds, dtype=float)
    difference = np.asarray(accelerations, dtype=float) - motion.qddot
    if np.array_equal(speeds, motion.qdot):
        # Linear in the accelerations: M(q)·Δq̈, one pass with the velocity terms off.
        return inverse_dynamics(model, motion.q, np.zeros_like(speeds), difference, gravity=zero)
    theirs = inverse_dynamics(model, motion.q, speeds, accelerations, gravity=zero)
    ours = inverse_dynamics(model, motion.q, motion.qdot, motion.qddot, gravity=zero)
    return theirs - ours


__all__ = [
    "REPORT_TOLERANCE",
    "Assembly",
    "TrialCoordinates",
    "analyze_tool_accelerations",
    "analyze_tool_correction",
    "analyze_tool_speeds",
    "assemble_positions",
    "locked_independent",
    "trial_coordinates",
]
