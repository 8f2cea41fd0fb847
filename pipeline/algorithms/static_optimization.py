"""Static optimization: muscle activations that produce the inverse-dynamics generalized
forces, whole trials at once (OpenSim 4.6's ``StaticOptimization`` analysis, plus EMG bounds
and volume- and stress-weighted costs).

Per frame the problem is OpenSim's (``StaticOptimizationTarget``)::

    minimise    Σ_i w_i·|a_i|^p  +  Σ_j |x_j|^p
    subject to  Σ_i r_ki·C_i·a_i + Σ_j o_j·g_kj·x_j = τ_k   for every free coordinate k
                lo_i <= a_i <= hi_i,   lo_j <= x_j <= hi_j

with ``a`` the muscle activations, ``x`` the reserve controls, ``r`` the moment arms
(:func:`histact.model.paths.muscle_paths`), ``C`` the rigid-tendon capacity
``calcInextensibleTendonActiveFiberForce(s, 1)`` (:mod:`histact.algorithms.muscle_force`), ``o`` the
reserves' optimal forces (force = control·optimal_force, and the cost is the control's, as
OpenSim's), ``g_kj`` reserve j's generalized force on coordinate k per unit force: 1 on its
own coordinate for a CoordinateActuator, ``Jᵀ·w`` for the unit wrench ``w`` of a
PointActuator or TorqueActuator (residual actuators on the pelvis, usually), which changes
with the pose (:func:`actuator_generalized_forces`), and ``τ`` the inverse-dynamics
generalized forces
(:func:`histact.algorithms.inverse_dynamics.generalized_forces_for_trial`, projected onto the
independent
coordinates where couplers exist). Free coordinates are the independent, unlocked, unprescribed
ones (:func:`free_coordinates`). OpenSim constrains the accelerations instead
(``targetAcceleration − actualAcceleration``), which is the same feasible set because the mass
matrix is invertible.

The motion, in :func:`static_optimization_for_trial`, is the one OpenSim's AnalyzeTool gives
StaticOptimization (:mod:`histact.algorithms.assembly`): positions assembled (locked
coordinates at their defaults, coupled ones from their couplers), speeds as the file gives
them, and target accelerations the derivative of a spline through the sampled speeds
(``GCVSplineSet`` of its states), not the second derivative of the coordinates' spline that
``histact id`` uses; ``τ`` is the inverse dynamics of the assembled motion plus what those
speeds and accelerations change in it. :func:`static_optimization` itself assembles the
positions it is given. Against OpenSim 4.6 the activations agree to RMSE 0.0002–0.0015
(``tests/test_static_optimization*.py``: gait10dof18musc walking, a gait2354 squat,
Rajagopal2016 walking, a small model with every kind of Millard2012 muscle).

Passive fiber force: OpenSim's SO overrides each muscle's whole tension with ``a·C``, so the
passive fiber force takes no part in it. ``passive="exclude"`` (default) does the same, and the
muscle table then records ``passive_force = 0`` so that the contract of
:mod:`histact.muscle_table`, ``force = (A·f_lv + passive_force)·cos_alpha``, holds exactly
(the same convention :func:`histact.history.read_opensim_so` uses for OpenSim's results).
``passive="include"`` subtracts the rigid-tendon passive force's generalized forces from τ
first and records it in ``passive_force`` (expressed so that the same identity holds).

Fibre kinematics of the muscle table (``fiber_kinematics``): the capacity, so the activations,
are always the rigid tendon's (OpenSim's). What the table records as the fibre's length,
velocity, ``f_lv`` and ``cos_alpha``, which the history plug-ins' work integrates, is either
the same rigid-tendon fibre (``rigid_tendon``, default, what OpenSim's MuscleAnalysis of a
rigid-tendon SO reports) or the fibre behind each tendon stretched by its solved force
(``elastic_tendon``, :mod:`histact.algorithms.elastic_tendon`: the compliant tendon takes up
part of the path's motion, so the fibre's work is not the path's).

Solver. All frames are solved together by a dual (semismooth) Newton method vectorised over
frames: for multipliers λ (one per free coordinate) each actuator's minimiser of the
Lagrangian is closed-form, ``u = clip(sign(y)·(|y|/(p·w))^(1/(p−1)), lo, hi)`` with
``y = Aᵀλ``; Newton steps on the concave dual ``g(λ)`` solve, for every unconverged frame at
once, ``(A·D·Aᵀ + δI)·Δλ = τ − A·u`` (``D = ∂u/∂y``, zero at an active bound) with a
backtracking line search on ``g``. For ``p = 2`` ``u(λ)`` is piecewise linear and this is an
active-set method that ends in a few steps with the constraints met to rounding. It was chosen
over a sparse QP solver on the block-diagonal whole-trial problem by measurement
(``benchmarks/bench_so.py --sparse-qp``, 1600 squat frames of the default model, the
muscle-crossed block 1600 × 15 constraints × 69 variables): this solver 0.07 s with
``|A x − b| < 1e-8``; OSQP 1.1.3 0.43 s at ``eps = 1e-4`` (activations 2e-3 off) and 3.0 s at
1e-8; Clarabel 0.11.1 (interior point) 1.2 s; each frame is small, so batched dense solves
beat one large sparse factorisation, and no dependency is added. Coordinates that no muscle
crosses (the floating base, a torso without muscles) form their own tiny problem, solved the
same way, unless a reserve acting on them also acts on a muscle-crossed coordinate (a point
force on the thigh moves the pelvis coordinates too): those join the muscles' problem.

Frames the bounds make infeasible (the dual is unbounded) are solved again with an emergency
reserve (optimal force :data:`FALLBACK_RESERVE_FORCE`, unbounded) on every free coordinate,
flagged ``fallback`` and listed in the report. Frames where a reserve on a muscle-crossed
coordinate carries more than ``reserve_flag`` (N·m or N) are flagged ``reserve``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time as clock
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from histact import __version__
from histact.algorithms.assembly import (
    analyze_tool_accelerations,
    analyze_tool_correction,
    analyze_tool_speeds,
    assemble_positions,
    trial_coordinates,
)
from histact.algorithms.inverse_dynamics import (
    InverseDynamicsResult,
    generalized_forces_for_trial,
    project_to_independent,
)
from histact.algorithms.muscle_force import MIN_NONZERO_DAMPING_COEFFICIENT, rigid_tendon_forces
from histact.emg_bounds import EmgBounds
from histact.errors import HistactError
from histact.io import opensim_xml
from histact.io.external_loads import ExternalLoads
from histact.model.kinematics import body_transforms, complete_coordinates, coupler_chain_jacobian
from histact.model.model import CoordinateActuator, Model
from histact.model.paths import muscle_paths
from histact.muscle_table import MuscleTable, muscle_states_table
from histact.tables import TimeSeriesTable

PathLike = str | os.PathLike[str]

#: Optimal force of the reserves ``reserves="auto"`` adds (N·m or N): OpenSim's customary
#: reserve (gait10dof18musc's ``reserve_actuators.xml`` uses 1).
AUTO_RESERVE_FORCE = 1.0
#: Optimal force of the emergency reserves of infeasible frames (N·m or N).
FALLBACK_RESERVE_FORCE = 1.0
#: Specific tension for muscle volumes (Pa): 0.25 MPa, within the 0.2–0.3 MPa usually quoted
#: for human muscle. It only scales the volumes reported; the weights are relative volumes.
SPECIFIC_TENSION = 0.25e6
#: A frame is flagged when a reserve on a muscle-crossed coordinate exceeds this (N·m or N).
RESERVE_FLAG = 1.0
#: Constraint tolerance of the solver, relative to max(|τ| of the frame, 1).
TOLERANCE = 1e-10
MAX_ITERATIONS = 100
COSTS = ("uniform", "volume", "stress")
#: ``cost="stress"``: the smallest ``C/F0`` a muscle's weight uses, so that a muscle with no
#: active capacity (beyond its force-length curve) is not free to activate.
STRESS_FLOOR = 1e-3


# =============================================================================================
# Reserves
# =============================================================================================


@dataclass(frozen=True)
class PointActuator:
    """An OpenSim ``PointActuator`` (OpenSim 4.6 ``PointActuator::computeForce``): a force
    ``control·optimal_force`` along the unit ``direction`` (ground frame if
    ``force_is_global``, else ``body``'s, turning with it), applied to ``body`` at ``point``
    (a station of ``body``, or a point fixed in ground if ``point_is_global``, re-expressed
    in ``body`` at each state). Defaults are OpenSim's."""

    name: str
    body: str
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    point_is_global: bool = False
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    force_is_global: bool = False
    optimal_force: float = 1.0
    min_control: float = -np.inf
    max_control: float = np.inf
    applies_force: bool = True


@dataclass(frozen=True)
class TorqueActuator:
    """An OpenSim ``TorqueActuator`` (OpenSim 4.6 ``TorqueActuator::computeForce``): a
    torque ``control·optimal_force`` about the unit ``axis`` (ground frame if
    ``torque_is_global``, else ``body_a``'s) on ``body_a`` and its opposite on ``body_b``
    (ground, whose reaction acts on no coordinate, unless another body is named)."""

    name: str
    body_a: str
    body_b: str = "ground"
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    torque_is_global: bool = True
    optimal_force: float = 1.0
    min_control: float = -np.inf
    max_control: float = np.inf
    applies_force: bool = True


#: The actuators SO accepts as reserves and residuals.
Reserve = CoordinateActuator | PointActuator | TorqueActuator
RESERVE_TYPES = ("CoordinateActuator", "PointActuator", "TorqueActuator")


class _ActuatorElement:
    """Typed access to the properties of one actuator element of a ForceSet file (through
    :mod:`histact.io.opensim_xml`, which reads each property as OpenSim does)."""

    def __init__(self, document: opensim_xml.Document, element: ET.Element):
        self.document, self.path, self.element = document, Path(document.source), element
        self.label = f"{element.tag} {element.get('name', '')!r}"

    def error(self, message: str) -> HistactError:
        return HistactError(self.path, f"{self.label}: {message}")

    def text(self, tag: str) -> str | None:
        return self.document.text(self.element, tag, "") or None

    def number(self, tag: str, default: float) -> float:
        return self.document.double(self.element, tag, default)

    def flag(self, tag: str, default: bool) -> bool:
        return self.document.boolean(self.element, tag, default)

    def vector(self, tag: str, default: tuple[float, float, float], unit: bool = False):
        value = self.text(tag)
        if value is None:
            return default
        numbers = tuple(self.document.doubles(self.element, tag))
        if len(numbers) != 3 or not all(math.isfinite(x) for x in numbers):
            raise self.error(f"<{tag}> {value!r} is not three numbers")
        if unit and not any(numbers):
            raise self.error(f"<{tag}> is the zero vector (it must give a direction)")
        return numbers

    def body(self, tag: str, model: Model, default: str | None, ground: bool) -> str:
        """A body name, given as ``name``, ``/bodyset/name`` (or ``ground``, ``/ground``)."""
        value = self.text(tag) or default
        if value is None:
            raise self.error(f"names no <{tag}>")
        name = value.removeprefix("/bodyset/").removeprefix("/")
        allowed = model.body_names if ground else model.body_names[1:]
        if name not in allowed:
            raise self.error(
                f"<{tag}> {value!r} is not a body of model {model.name!r}"
                + ("" if ground else " (a PointActuator needs a body, not ground)")
            )
        return name


def _read_actuator(document, element: ET.Element, model: Model) -> Reserve | None:
    """One actuator of a ForceSet file; None when it is disabled or applies no force."""
    item = _ActuatorElement(document, element)
    optimal = item.number("optimal_force", 1.0)
    low = item.number("min_control", -np.inf)
    high = item.number("max_control", np.inf)
    if not optimal > 0 or low > high:
        raise item.error("needs optimal_force > 0 and min <= max")
    enabled = not item.flag("isDisabled", False) and item.flag("appliesForce", True)
    actuator = _actuator_from(item, model, optimal, low, high)
    return actuator if enabled else None


def _actuator_from(item: _ActuatorElement, model: Model, optimal, low, high) -> Reserve:
    element, name = item.element, item.element.get("name", "")
    if element.tag == "CoordinateActuator":
        coordinate = item.text("coordinate") or ""
        if coordinate not in model.coordinate_names:
            raise item.error(
                f"acts on {coordinate!r}, which is not a coordinate of model {model.name!r}"
            )
        return CoordinateActuator(name, coordinate, optimal, low, high)
    if element.tag == "PointActuator":
        return PointActuator(
            name,
            body=item.body("body", model, None, ground=False),
            point=item.vector("point", (0.0, 0.0, 0.0)),
            point_is_global=item.flag("point_is_global", False),
            direction=item.vector("direction", (1.0, 0.0, 0.0), unit=True),
            force_is_global=item.flag("force_is_global", False),
            optimal_force=optimal,
            min_control=low,
            max_control=high,
        )
    # TorqueActuator. OpenSim 4.6 requires bodyB; a file without it means ground here.
    return TorqueActuator(
        name,
        body_a=item.body("bodyA", model, None, ground=True),
        body_b=item.body("bodyB", model, "ground", ground=True),
        axis=item.vector("axis", (0.0, 0.0, 1.0), unit=True),
        torque_is_global=item.flag("torque_is_global", True),
        optimal_force=optimal,
        min_control=low,
        max_control=high,
    )


def read_reserves(path: PathLike, model: Model) -> tuple[Reserve, ...]:
    """The actuators of an OpenSim ForceSet file of reserve and residual actuators:
    CoordinateActuators, PointActuators and TorqueActuators (disabled ones left out).

    Raises :class:`HistactError` naming the file for malformed XML, another actuator type,
    a coordinate or body the model lacks, a malformed property, a zero direction or axis, or
    a non-positive optimal force.
    """
    path = Path(path)
    if not path.is_file():
        raise HistactError(path, "no such file (an OpenSim ForceSet of reserve actuators)")
    document = opensim_xml.parse_file(path)
    root = document.root
    force_set = root if root.tag == "ForceSet" else root.find("ForceSet")
    if force_set is None:
        raise HistactError(path, "holds no <ForceSet>")
    objects = force_set.find("objects")
    elements = [e for e in (objects if objects is not None else []) if isinstance(e.tag, str)]
    for element in elements:
        if element.tag not in RESERVE_TYPES:
            raise HistactError(
                path,
                f"{element.tag} {element.get('name', '')!r} is not supported: reserves must be "
                f"{', '.join(RESERVE_TYPES[:-1])} or {RESERVE_TYPES[-1]}",
            )
    version = root.get("Version", "")
    if version.isdigit() and int(version) < 10905:
        if any(e.tag != "CoordinateActuator" for e in elements):
            # OpenSim renames and negates these actuators' properties for such old files
            # (PointActuator/TorqueActuator::updateFromXMLNode); resaving converts them.
            raise HistactError(
                path,
                f"document version {version} predates OpenSim's PointActuator/TorqueActuator "
                "properties (10905): resave the file with OpenSim 4",
            )
    actuators = [a for e in elements if (a := _read_actuator(document, e, model)) is not None]
    if not actuators:
        raise HistactError(path, "holds no enabled actuator")
    return tuple(actuators)


def free_coordinates(model: Model) -> tuple[str, ...]:
    """The coordinates SO balances: those OpenSim's StaticOptimization constrains, i.e. not
    ``Coordinate::isConstrained`` (not coupled as a dependent coordinate, locked or
    prescribed)."""
    return tuple(
        c.name
        for c, dependent in zip(model.coordinates, model.dependent, strict=True)
        if not dependent and not c.locked and not c.prescribed
    )


def auto_reserves(model: Model, optimal_force: float = AUTO_RESERVE_FORCE):
    """One unbounded CoordinateActuator ``<coordinate>_reserve`` per free coordinate."""
    return tuple(
        CoordinateActuator(f"{name}_reserve", name, optimal_force)
        for name in free_coordinates(model)
    )


def muscle_volumes(model: Model, specific_tension: float = SPECIFIC_TENSION) -> np.ndarray:
    """Muscle volumes (m³): ``F_max·l_opt / σ`` (physiological cross-section times length)."""
    return np.array(
        [m.max_isometric_force * m.optimal_fiber_length / specific_tension for m in model.muscles]
    )


def actuator_generalized_forces(model: Model, q, actuators: Sequence[Reserve]) -> np.ndarray:
    """Generalized forces of each actuator per unit actuation (1 N, 1 N·m, or 1 unit of
    generalized force): frames × coordinates (model order, every coordinate treated as free,
    as ``histact id`` reports them) × actuators; ``optimal_force`` is not included.

    The column of an actuator is ``Jᵀ·w`` for its unit wrench ``w`` (OpenSim 4.6
    ``computeForce``; the generalized forces Simbody's ``applyForceToPoint``/``applyTorque``
    produce), with the Jacobians of :func:`histact.model.kinematics.body_transforms`:

    * CoordinateActuator on coordinate k: the unit vector e_k.
    * PointActuator: ``(Jv_b + Jw_b × (x − p_b))ᵀ·d``, the velocity Jacobian of the station
      of body b at the application point x (``point`` in b, or fixed in ground when
      ``point_is_global``), and ``d`` the unit direction in ground (``R_b·d`` unless
      ``force_is_global``).
    * TorqueActuator: ``(Jw_A − Jw_B)ᵀ·n``, ``n`` the unit axis in ground (``R_A·n`` unless
      ``torque_is_global``); ground's Jw is zero.
    """
    q = complete_coordinates(model, q)
    columns = np.zeros((q.shape[0], len(model.coordinates), len(actuators)))
    if any(not isinstance(a, CoordinateActuator) for a in actuators):
        R, p, Jw, Jv = body_transforms(model, q, jacobians=True)  # Jw, Jv: f × b × 3 × coord.
    for j, actuator in enumerate(actuators):
        if isinstance(actuator, CoordinateActuator):
            columns[:, model.coordinate_index(actuator.coordinate), j] = 1.0
        elif isinstance(actuator, PointActuator):
            b = model.body_index(actuator.body)
            direction = _unit(actuator.direction)
            direction = direction if actuator.force_is_global else R[:, b] @ direction
            point = np.asarray(actuator.point, dtype=float)
            lever = point - p[:, b] if actuator.point_is_global else R[:, b] @ point
            station = Jv[:, b] + np.cross(Jw[:, b], lever[:, :, None], axis=1)
            columns[:, :, j] = np.einsum("fik,fi->fk", station, _per_frame(direction, q))
        elif isinstance(actuator, TorqueActuator):
            a, b = model.body_index(actuator.body_a), model.body_index(actuator.body_b)
            axis = _unit(actuator.axis)
            axis = axis if actuator.torque_is_global else R[:, a] @ axis
            columns[:, :, j] = np.einsum("fik,fi->fk", Jw[:, a] - Jw[:, b], _per_frame(axis, q))
        else:
            raise TypeError(f"not a reserve actuator: {actuator!r}")
    return columns


def _reserve_columns(model: Model, q, reserves: Sequence[Reserve], coordinates) -> np.ndarray:
    """The reserves' columns of the SO constraint matrix: generalized forces per unit control
    (``optimal_force·Jᵀw``, force = control·optimal_force as in OpenSim), frames × free
    ``coordinates`` × reserves, projected onto the independent coordinates as the ID target
    is (``Cᵀ·τ``, :func:`histact.algorithms.inverse_dynamics.project_to_independent`)."""
    columns = actuator_generalized_forces(model, q, reserves)
    names = model.coordinate_names
    if model.couplers:
        chain = coupler_chain_jacobian(model, q)  # frames × coordinates × independent
        columns = np.einsum("fka,fki->fia", columns, chain)  # a: actuators
        names = model.independent_coordinate_names
    rows = [names.index(c) for c in coordinates]
    optimal = np.array([r.optimal_force for r in reserves], dtype=float)
    return columns[:, rows, :] * optimal


def _inert_actuators(actuators: Sequence[Reserve], columns: np.ndarray) -> list[dict[str, Any]]:
    """The actuators whose generalized forces on every free coordinate are zero at every frame
    (``columns`` frames × free coordinates × actuators), for so_report.json."""
    inert = ~np.any(columns != 0.0, axis=(0, 1))
    return [
        {
            "name": actuator.name,
            "type": type(actuator).__name__,
            **(
                {"coordinate": actuator.coordinate}
                if isinstance(actuator, CoordinateActuator)
                else {}
            ),
            "reason": "acts on no free coordinate (locked, prescribed or not in the model's "
            "free set); OpenSim gives it its cheapest control, here too",
        }
        for actuator, flag in zip(actuators, inert, strict=True)
        if flag
    ]


def _per_frame(vector: np.ndarray, q: np.ndarray) -> np.ndarray:
    """A 3-vector (constant) or frames × 3 as frames × 3."""
    return np.broadcast_to(vector, (q.shape[0], 3))


def _unit(vector) -> np.ndarray:
    """``SimTK::UnitVec3``: the vector divided by its length."""
    vector = np.asarray(vector, dtype=float)
    return vector / np.linalg.norm(vector)


# =============================================================================================
# The batched solver
# =============================================================================================


@dataclass(frozen=True, eq=False)
class QPSolution:
    """``x`` frames × variables; ``converged`` frames; ``iterations`` frames; ``residual``
    frames: max |A·x − b|; ``multipliers`` frames × constraints (λ)."""

    x: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    multipliers: np.ndarray


def _primal(y, weights, lower, upper, exponent):
    """Minimiser of w·|u|^p − y·u over [lo, hi] and its derivative ∂u/∂y (0 at a bound)."""
    if exponent == 2.0:
        free = y / (2.0 * weights)
        slope = np.broadcast_to(1.0 / (2.0 * weights), y.shape)
    else:
        scaled = np.abs(y) / (exponent * weights)
        free = np.sign(y) * scaled ** (1.0 / (exponent - 1.0))
        with np.errstate(divide="ignore"):
            slope = scaled ** ((2.0 - exponent) / (exponent - 1.0)) / (
                (exponent - 1.0) * exponent * weights
            )
        slope = np.minimum(slope, 1e12)
    u = np.clip(free, lower, upper)
    inside = (free > lower) & (free < upper)
    return u, np.where(inside, slope, 0.0)


def _dual_value(y, u, lam, b, weights, exponent):
    """g(λ) = Σ (w|u|^p − y·u) + λ·b at u = u(λ), y = Aᵀλ."""
    if exponent == 2.0:
        cost = weights * u * u
    else:
        cost = weights * np.abs(u) ** exponent
    return np.sum(cost - y * u, axis=1) + np.sum(lam * b, axis=1)


def _times_transpose(lam, A):
    """Aᵀλ per frame: frames × variables."""
    return np.matmul(lam[:, None, :], A)[:, 0, :]


def solve_batched_qp(
    A,
    b,
    weights,
    lower,
    upper,
    *,
    exponent: float = 2.0,
    tolerance: float = TOLERANCE,
    max_iterations: int = MAX_ITERATIONS,
) -> QPSolution:
    """Minimise ``Σ w·|x|^p`` subject to ``A x = b`` and ``lower <= x <= upper``, for every
    frame at once (``A`` frames × constraints × variables, ``b`` frames × constraints,
    ``weights`` variables or frames × variables, bounds frames × variables; p > 1).

    Dual Newton with backtracking (module docstring). A frame converges when
    ``max|A x − b| <= tolerance·max(max|b|, 1)``; frames that do not (infeasible bounds) are
    returned with ``converged`` False and the last iterate.
    """
    A = np.ascontiguousarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    n_frames, n_constraints, n_variables = A.shape
    weights = np.broadcast_to(np.asarray(weights, dtype=float), (n_frames, n_variables))
    lower = np.broadcast_to(np.asarray(lower, dtype=float), (n_frames, n_variables))
    upper = np.broadcast_to(np.asarray(upper, dtype=float), (n_frames, n_variables))
    exponent = float(exponent)
    if not exponent > 1.0:
        raise ValueError(f"the exponent must be greater than 1, not {exponent}")
    scale = np.maximum(np.abs(b).max(axis=1, initial=0.0), 1.0)
    eye = np.eye(n_constraints)

    # Start: the multipliers of the problem without bounds, p = 2 (one linear solve).
    gram = np.matmul(A / (2.0 * weights[:, None, :]), A.transpose(0, 2, 1))
    ridge = 1e-12 * np.maximum(np.trace(gram, axis1=1, axis2=2), 1.0)[:, None, None]
    lam_all = np.linalg.solve(gram + ridge * eye, b[..., None])[..., 0]

    x = np.zeros((n_frames, n_variables))
    residual = np.full(n_frames, np.inf)
    iterations = np.zeros(n_frames, dtype=int)
    # The working set: unconverged frames, compacted as frames converge.
    active = np.arange(n_frames)
    Aa, ba, wa, la, ua, lam = A, b, weights, lower, upper, lam_all.copy()
    y = _times_transpose(lam, Aa)
    u, slope = _primal(y, wa, la, ua, exponent)
    value = _dual_value(y, u, lam, ba, wa, exponent)
    for iteration in range(max_iterations + 1):
        gradient = ba - np.matmul(Aa, u[..., None])[..., 0]
        error = np.abs(gradient).max(axis=1, initial=0.0)
        x[active], residual[active], iterations[active] = u, error, iteration
        lam_all[active] = lam
        done = error <= tolerance * scale[active]
        if iteration == max_iterations or done.all():
            break
        if done.any():
            keep = ~done
            active = active[keep]
            Aa, ba, wa, la, ua = Aa[keep], ba[keep], wa[keep], la[keep], ua[keep]
            lam, y, u, slope = lam[keep], y[keep], u[keep], slope[keep]
            value, gradient = value[keep], gradient[keep]
        hessian = np.matmul(Aa * slope[:, None, :], Aa.transpose(0, 2, 1))
        damping = 1e-10 * np.maximum(np.trace(hessian, axis1=1, axis2=2), 1e-6)
        step = np.linalg.solve(hessian + damping[:, None, None] * eye, gradient[..., None])[..., 0]
        # Backtracking (Armijo) on the concave dual: g(λ + tΔ) >= g(λ) + 1e-4·t·∇g·Δ.
        ascent = np.sum(gradient * step, axis=1)
        t = np.ones(active.size)
        new_lam, new_y = lam + step, _times_transpose(step, Aa) + y
        new_u, new_slope = _primal(new_y, wa, la, ua, exponent)
        new_value = _dual_value(new_y, new_u, new_lam, ba, wa, exponent)
        slack = 1e-13 * np.abs(value)
        pending = np.flatnonzero(new_value < value + 1e-4 * t * ascent - slack)
        for _ in range(40):
            if pending.size == 0:
                break
            t[pending] *= 0.5
            k = pending
            new_lam[k] = lam[k] + t[k, None] * step[k]
            new_y[k] = _times_transpose(new_lam[k], Aa[k])
            new_u[k], new_slope[k] = _primal(new_y[k], wa[k], la[k], ua[k], exponent)
            new_value[k] = _dual_value(new_y[k], new_u[k], new_lam[k], ba[k], wa[k], exponent)
            pending = k[new_value[k] < value[k] + 1e-4 * t[k] * ascent[k] - slack[k]]
        lam, y, u, slope, value = new_lam, new_y, new_u, new_slope, new_value
    converged = residual <= tolerance * scale
    return QPSolution(
        x=x, converged=converged, iterations=iterations, residual=residual, multipliers=lam_all
    )


# =============================================================================================
# Static optimization of a trial
# =============================================================================================


@dataclass(frozen=True, eq=False)
class StaticOptimizationResult:
    """Static optimization along a trial.

    ``table``: the :class:`histact.muscle_table.MuscleTable` (activations, forces, states);
    ``reserves``: the reserve actuators; ``reserve_forces`` frames × reserves (N·m or N:
    control·optimal_force, the columns of OpenSim's StaticOptimization_force.sto);
    ``coordinates``: the free coordinates balanced; ``target`` frames × coordinates: the
    generalized forces asked of the actuators (ID minus passive muscle forces when included);
    ``muscle_moments``/``reserve_moments`` frames × coordinates: what each group produced;
    ``passive_fiber_force`` frames × muscles: the rigid-tendon passive fiber force (N) whether
    or not it was included; ``status`` per frame (``optimal``, ``fallback``); ``flags`` per
    frame (lists of reasons); ``report`` the JSON-ready record.
    """

    table: MuscleTable
    reserves: tuple[Reserve, ...]
    reserve_forces: np.ndarray
    coordinates: tuple[str, ...]
    target: np.ndarray
    muscle_moments: np.ndarray
    reserve_moments: np.ndarray
    passive_fiber_force: np.ndarray
    fallback_forces: np.ndarray
    status: tuple[str, ...]
    report: dict[str, Any] = field(default_factory=dict)

    @property
    def time(self) -> np.ndarray:
        return self.table.time

    @property
    def activation(self) -> np.ndarray:
        return self.table.activation

    def reserve_table(self) -> TimeSeriesTable:
        labels = tuple(r.name for r in self.reserves)
        data = self.reserve_forces
        if np.any(self.fallback_forces):
            labels += tuple(f"{c}_fallback_reserve" for c in self.coordinates)
            data = np.hstack([data, self.fallback_forces])
        return TimeSeriesTable(
            time=self.time,
            labels=labels,
            data=data,
            name="reserves",
            header={
                "units": "N·m for rotational coordinates and TorqueActuators, "
                "N for translational coordinates and PointActuators"
            },
        )


def _finite_or_none(value: float) -> float | None:
    """JSON has no infinity: an unbounded control limit is written as null."""
    return float(value) if math.isfinite(value) else None


def _describe_reserve(actuator: Reserve) -> dict[str, Any]:
    """A reserve for so_report.json: its OpenSim type and properties."""
    record: dict[str, Any] = {"name": actuator.name, "type": type(actuator).__name__}
    if isinstance(actuator, CoordinateActuator):
        record["coordinate"] = actuator.coordinate
    elif isinstance(actuator, PointActuator):
        record |= {
            "body": actuator.body,
            "point": list(actuator.point),
            "point_is_global": actuator.point_is_global,
            "direction": list(actuator.direction),
            "force_is_global": actuator.force_is_global,
        }
    else:
        record |= {
            "bodyA": actuator.body_a,
            "bodyB": actuator.body_b,
            "axis": list(actuator.axis),
            "torque_is_global": actuator.torque_is_global,
        }
    return record | {
        "optimal_force": actuator.optimal_force,
        "min_control": _finite_or_none(actuator.min_control),
        "max_control": _finite_or_none(actuator.max_control),
    }


def _opensim_refusal(muscle) -> str | None:
    """What OpenSim 4.6 refuses in a muscle's activation limits (or a Thelen2003Muscle's
    rigid tendon), or None.

    ``Thelen2003Muscle::extendFinalizeFromProperties``: minimum_activation >= 0.01,
    min_control >= minimum_activation, ignore_tendon_compliance false.
    ``Millard2012EquilibriumMuscle``: minimum_activation >= 0.01 for the classic model
    (elastic tendon, damping below 0.001), >= 0 otherwise, below 1
    (``MuscleFirstOrderActivationDynamicModel``), and min_control >= minimum_activation.
    (Measured: OpenSim's ``initSystem`` throws for each; DeGrooteFregly2016Muscle checks none.)
    """
    parameters = muscle.parameters
    if muscle.kind == "Thelen2003Muscle":
        if muscle.ignore_tendon_compliance:
            return "ignore_tendon_compliance is true, which OpenSim does not implement for it"
        least = 0.01
    elif muscle.kind == "Millard2012EquilibriumMuscle":
        classic = not muscle.ignore_tendon_compliance and not (
            parameters.fiber_damping >= MIN_NONZERO_DAMPING_COEFFICIENT
        )
        least = 0.01 if classic else 0.0
        if parameters.minimum_activation >= 1.0:
            return f"minimum_activation {parameters.minimum_activation:g} is not below 1"
    else:
        return None
    minimum = parameters.minimum_activation
    if minimum < least:
        return f"minimum_activation {minimum:g} is below {least:g}"
    if muscle.min_control < minimum:
        return f"min_control {muscle.min_control:g} is below minimum_activation {minimum:g}"
    return None


def muscle_control_limits(model: Model, source=None) -> tuple[np.ndarray, np.ndarray]:
    """Each muscle's activation bounds in SO: OpenSim's ``getMinControl()`` and
    ``getMaxControl()`` (``StaticOptimization::record`` bounds the parameters by them; the
    muscle's ``minimum_activation`` enters only through the rules of
    :func:`_opensim_refusal`, which OpenSim enforces when it loads the model). Raises
    HistactError for a muscle OpenSim would refuse, or whose min_control exceeds its
    max_control (which leaves SO nothing to choose)."""
    for muscle in model.muscles:
        problem = _opensim_refusal(muscle)
        if problem is not None:
            problem += " (OpenSim 4.6 refuses such a muscle)"
        elif muscle.min_control > muscle.max_control:
            problem = (
                f"min_control {muscle.min_control:g} exceeds max_control "
                f"{muscle.max_control:g}: no activation is within its bounds"
            )
        if problem is not None:
            raise HistactError(model.source or source, f"{muscle.kind} {muscle.name}: {problem}")
    lower = np.array([m.min_control for m in model.muscles], dtype=float)
    upper = np.array([m.max_control for m in model.muscles], dtype=float)
    return lower, upper


def _bounds(model: Model, n_frames: int, emg: EmgBounds | None):
    muscles = model.muscle_names
    low, high = muscle_control_limits(model)
    lower = np.tile(low, (n_frames, 1))
    upper = np.tile(high, (n_frames, 1))
    # A muscle that applies no force (appliesForce false) is held at zero, as if absent.
    off = np.array([not m.applies_force for m in model.muscles])
    lower[:, off] = 0.0
    upper[:, off] = 0.0
    if emg is not None:
        if emg.lower.shape[0] != n_frames:
            raise HistactError(None, f"EMG bounds have {emg.lower.shape[0]} frames, not {n_frames}")
        for j, name in enumerate(emg.muscles):
            if name not in muscles:
                raise HistactError(None, f"EMG-bounded muscle {name} is not a muscle of the model")
            i = muscles.index(name)
            lower[:, i] = emg.lower[:, j]
            upper[:, i] = emg.upper[:, j]
    return lower, upper


def _static_optimization_frames(
    model: Model,
    time,
    q,
    qdot,
    generalized_forces,
    *,
    reserves: Sequence[Reserve] | Literal["auto"] = "auto",
    cost: str = "uniform",
    exponent: float = 2.0,
    emg: EmgBounds | None = None,
    passive: str = "exclude",
    specific_tension: float = SPECIFIC_TENSION,
    reserve_flag: float = RESERVE_FLAG,
    source: str | None = None,
) -> StaticOptimizationResult:
    """Activations of ``model``'s muscles along a motion (see the module docstring).

    ``time`` (frames,), ``q``/``qdot`` frames × coordinates (model order, SI),
    ``generalized_forces`` frames × coordinates (model order: what ``histact id`` computes).
    ``reserves``: ``"auto"`` (:func:`auto_reserves`) or CoordinateActuators,
    PointActuators and TorqueActuators (:func:`read_reserves`; the model's own
    CoordinateActuators are always included, as in OpenSim). ``cost``: ``uniform`` (w = 1)
    or ``volume`` (w = muscle volume / mean muscle volume: the volume weighting, scaled so
    that reserves are priced as under ``uniform``) or ``stress`` (w = (C/F0)^p per frame, so
    that each muscle's term is its active stress ``(a·C/F0)^p``, Crowninshield & Brand 1981;
    C/F0 floored at :data:`STRESS_FLOOR`; not an OpenSim option). ``emg``: bounds replacing
    [min_control, max_control] for the muscles it maps.
    """
    started = clock.perf_counter()
    if cost not in COSTS:
        raise HistactError(source, f"cost must be one of {', '.join(COSTS)}, not {cost!r}")
    if passive not in ("exclude", "include"):
        raise HistactError(source, f"passive must be 'exclude' or 'include', not {passive!r}")
    if not model.muscles:
        raise HistactError(model.source or source, "the model has no muscles")
    exponent = float(exponent)
    if not exponent > 1.0 or not math.isfinite(exponent):
        raise HistactError(source, f"the exponent must be a number > 1, not {exponent}")
    time = np.asarray(time, dtype=float)
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    tau = np.asarray(generalized_forces, dtype=float)
    n_frames = time.size

    # Positions as OpenSim's AnalyzeTool assembles them (locked and coupled coordinates).
    assembly = assemble_positions(model, q)
    q = assembly.q

    # Muscle paths and rigid-tendon forces.
    paths = muscle_paths(model, q, qdot)
    forces = rigid_tendon_forces(model.muscles, paths.length, paths.speed, source=source)
    timing = {"paths_and_forces_s": clock.perf_counter() - started}

    coordinates = free_coordinates(model)
    index = [model.coordinate_index(c) for c in coordinates]
    independent = list(model.independent_coordinate_names)
    if model.couplers:
        projected = project_to_independent(model, q, tau)
        target = projected[:, [independent.index(c) for c in coordinates]]
    else:
        target = tau[:, index]
    arms = paths.moment_arms[:, :, index]  # frames × muscles × free coordinates
    arms = np.nan_to_num(arms)
    crossed = np.any(arms != 0.0, axis=(0, 1))

    passive_fiber = forces.passive_force
    if passive == "include":
        target = target - np.einsum("fmc,fm->fc", arms, forces.passive_along_tendon)

    # Actuators: muscles, then the model's own and the given reserves.
    if isinstance(reserves, str):
        if reserves != "auto":
            raise HistactError(source, f"reserves must be 'auto' or actuators, not {reserves!r}")
        reserves = auto_reserves(model)
    all_reserves = tuple(a for a in model.actuators if a.applies_force) + tuple(reserves)
    # Each reserve's generalized forces per unit control: frames × coordinates × reserves.
    reserve_columns = _reserve_columns(model, q, all_reserves, coordinates)
    # An actuator that moves no free coordinate (a CoordinateActuator on a locked one, such as
    # Rajagopal2016's wrist actuators) is a parameter of OpenSim's problem that no constraint
    # involves: its optimum is its cheapest control. It is kept out of the solve and listed.
    ignored = _inert_actuators(all_reserves, reserve_columns)
    acts_on = np.any(reserve_columns != 0.0, axis=0)  # coordinates × reserves
    unactuated = [c for k, c in enumerate(coordinates) if not crossed[k] and not acts_on[k].any()]
    if unactuated:
        raise HistactError(
            source,
            f"coordinate(s) {', '.join(unactuated)} are crossed by no muscle and have no reserve: "
            "their generalized forces cannot be produced (use --reserves auto or add "
            "reserve actuators for them)",
        )

    muscle_weights = np.ones(len(model.muscles))
    volumes = muscle_volumes(model, specific_tension)
    if cost == "volume":
        muscle_weights = volumes / volumes.mean()
    # Per-frame weights (frames × muscles): w_i = 1 or V_i/mean V, or for "stress"
    # (C_i/F0_i)^p, so that w_i·a_i^p = (a_i·C_i/F0_i)^p, the active stress (Crowninshield &
    # Brand 1981's criterion on the active fibre force along the tendon over F0 = σ0·PCSA).
    frame_weights = np.broadcast_to(muscle_weights, forces.capacity.shape)
    if cost == "stress":
        f0 = np.array([m.max_isometric_force for m in model.muscles], dtype=float)
        frame_weights = np.maximum(forces.capacity / f0, STRESS_FLOOR) ** exponent
    lower_m, upper_m = _bounds(model, n_frames, emg)
    reserve_lower = np.array([a.min_control for a in all_reserves], dtype=float)
    reserve_upper = np.array([a.max_control for a in all_reserves], dtype=float)
    optimal_forces = np.array([a.optimal_force for a in all_reserves], dtype=float)

    n_muscles = len(model.muscles)
    n_coordinates = len(coordinates)
    # Reserve controls; a reserve that acts on no free coordinate keeps its cheapest control.
    reserve_control = np.tile(np.clip(0.0, reserve_lower, reserve_upper), (n_frames, 1))
    fallback = np.zeros((n_frames, n_coordinates))
    activation = np.zeros((n_frames, n_muscles))
    iterations = np.zeros(n_frames, dtype=int)
    status = np.array(["optimal"] * n_frames, dtype=object)

    # The problem splits in two: the coordinates muscles cross, with every reserve acting on
    # one of them (and any further coordinate such a reserve reaches, e.g. a residual force
    # on a body that muscles also move), and the rest, where only reserves act.
    in_block1 = crossed.copy()
    while True:
        reserves1 = acts_on[in_block1].any(axis=0)
        grown = in_block1 | acts_on[:, reserves1].any(axis=1)
        if np.array_equal(grown, in_block1):
            break
        in_block1 = grown
    rows = list(np.flatnonzero(in_block1))
    chosen = np.flatnonzero(reserves1)
    rows2 = list(np.flatnonzero(~in_block1))
    chosen2 = np.flatnonzero(~reserves1 & acts_on.any(axis=0))

    solve_started = clock.perf_counter()
    # Block 1: coordinates crossed by muscles.
    capacity = forces.capacity
    A_muscles = (arms[:, :, rows] * capacity[:, :, None]).transpose(0, 2, 1)
    A = np.concatenate([A_muscles, reserve_columns[:, rows][:, :, chosen]], axis=2)
    weights = np.hstack([frame_weights, np.ones((n_frames, chosen.size))])
    lower = np.hstack([lower_m, np.tile(reserve_lower[chosen], (n_frames, 1))])
    upper = np.hstack([upper_m, np.tile(reserve_upper[chosen], (n_frames, 1))])
    solution = solve_batched_qp(A, target[:, rows], weights, lower, upper, exponent=exponent)
    failed = ~solution.converged
    if failed.any():
        # Fallback: the infeasible frames again, with an emergency reserve on every row.
        extra = np.eye(len(rows)) * FALLBACK_RESERVE_FORCE
        A_fb = np.concatenate(
            [A[failed], np.broadcast_to(extra, (int(failed.sum()), *extra.shape))], 2
        )
        retry = solve_batched_qp(
            A_fb,
            target[failed][:, rows],
            np.hstack([weights[failed], np.ones((int(failed.sum()), len(rows)))]),
            np.hstack([lower[failed], np.full((int(failed.sum()), len(rows)), -np.inf)]),
            np.hstack([upper[failed], np.full((int(failed.sum()), len(rows)), np.inf)]),
            exponent=exponent,
        )
        x_all = np.zeros((n_frames, A_fb.shape[2]))
        x_all[~failed, : A.shape[2]] = solution.x[~failed]
        x_all[failed] = retry.x
        fallback[np.ix_(failed, rows)] = retry.x[:, A.shape[2] :] * FALLBACK_RESERVE_FORCE
        status[failed] = np.where(retry.converged, "fallback", "failed")
        iterations[failed] = retry.iterations
        x = x_all[:, : A.shape[2]]
    else:
        x = solution.x
    iterations = np.maximum(iterations, solution.iterations)
    activation = x[:, :n_muscles]
    reserve_control[:, chosen] = x[:, n_muscles:]
    residual = solution.residual.copy()
    if failed.any():
        residual[failed] = retry.residual  # the fallback solve's

    # Block 2: coordinates no muscle crosses (only reserves act there).
    if rows2:
        A2 = reserve_columns[:, rows2][:, :, chosen2]
        solution2 = solve_batched_qp(
            A2,
            target[:, rows2],
            np.ones(chosen2.size),
            np.tile(reserve_lower[chosen2], (n_frames, 1)),
            np.tile(reserve_upper[chosen2], (n_frames, 1)),
            exponent=exponent,
        )
        reserve_control[:, chosen2] = solution2.x
        failed2 = ~solution2.converged
        if failed2.any():
            # Bounded residual actuators: the shortfall goes to emergency reserves.
            produced = np.einsum("fcx,fx->fc", A2, solution2.x)
            fallback[np.ix_(failed2, rows2)] = (target[:, rows2] - produced)[failed2]
            status[failed2 & (status == "optimal")] = "fallback"
        iterations = np.maximum(iterations, solution2.iterations)
    timing["solve_s"] = clock.perf_counter() - solve_started

    reserve_force = reserve_control * optimal_forces  # OpenSim's actuation: N, N·m
    muscle_moments = np.einsum("fmc,fm->fc", arms, activation * capacity)
    reserve_moments = np.einsum("fcj,fj->fc", reserve_columns, reserve_control)
    total = muscle_moments + reserve_moments + fallback
    violation = np.abs(total - target).max(axis=1)
    relative_violation = violation / np.maximum(np.abs(target).max(axis=1), 1.0)

    # The muscle table (contract of histact.muscle_table).
    if passive == "include":
        with np.errstate(divide="ignore", invalid="ignore"):
            passive_recorded = np.where(
                forces.cos_alpha > 0, forces.passive_along_tendon / forces.cos_alpha, 0.0
            )
    else:
        passive_recorded = np.zeros_like(activation)
    muscle_force = (activation * forces.f_lv + passive_recorded) * forces.cos_alpha
    table = MuscleTable(
        time=time,
        muscles=model.muscle_names,
        activation=activation,
        force=muscle_force,
        fiber_length=forces.fiber_length,
        fiber_velocity=forces.fiber_velocity,
        mt_length=paths.length,
        mt_velocity=paths.speed,
        f_lv=forces.f_lv,
        cos_alpha=forces.cos_alpha,
        passive_force=passive_recorded,
        source=source or "",
    )

    crossed_rows = np.flatnonzero(crossed)
    reserve_on_crossed = (
        np.abs(reserve_moments[:, crossed_rows] + fallback[:, crossed_rows]).max(axis=1)
        if crossed_rows.size
        else np.zeros(n_frames)
    )
    at_upper = activation >= upper_m - 1e-9
    at_lower = activation <= lower_m + 1e-9
    flags: list[list[str]] = []
    for f in range(n_frames):
        reasons = []
        if status[f] != "optimal":
            reasons.append(str(status[f]))
        if reserve_on_crossed[f] > reserve_flag:
            reasons.append("reserve")
        flags.append(reasons)
    timing["total_s"] = clock.perf_counter() - started
    report = {
        "histact_version": __version__,
        "model": model.source or model.name,
        "parameters": {
            "cost": cost,
            "exponent": exponent,
            "passive": passive,
            "specific_tension_pa": specific_tension if cost == "volume" else None,
            "reserve_flag": reserve_flag,
            "tolerance": TOLERANCE,
            "solver": "batched dual Newton (active-set for p = 2), NumPy",
            "muscle_force": "rigid tendon, OpenSim calcInextensibleTendonActiveFiberForce",
            "emg_band": None if emg is None else emg.band,
        },
        "coordinates": list(coordinates),
        "coordinates_without_muscles": [c for k, c in enumerate(coordinates) if not crossed[k]],
        "muscles": list(model.muscle_names),
        "muscle_weights": (
            "per frame: (C/F0)^p, the active stress criterion"
            if cost == "stress"
            else dict(zip(model.muscle_names, muscle_weights.tolist(), strict=True))
        ),
        "muscle_volumes_m3": dict(zip(model.muscle_names, volumes.tolist(), strict=True)),
        "emg_bounded_muscles": [] if emg is None else list(emg.muscles),
        "emg_channels": {} if emg is None else dict(zip(emg.muscles, emg.channels, strict=True)),
        "reserves": [_describe_reserve(a) for a in all_reserves],
        "ignored_actuators": ignored,
        "assembly": assembly.record(),
        "frames": n_frames,
        "time_range": [float(time[0]), float(time[-1])],
        "flagged_frames": [
            {"frame": f, "time": float(time[f]), "reasons": flags[f]}
            for f in range(n_frames)
            if flags[f]
        ],
        "per_frame": {
            "time": time.tolist(),
            "status": [str(s) for s in status],
            "iterations": iterations.tolist(),
            "residual_max_abs": violation.tolist(),
            "residual_relative": relative_violation.tolist(),
            "solver_residual": [float(r) if np.isfinite(r) else None for r in residual],
            "reserve_max_abs_on_crossed": reserve_on_crossed.tolist(),
            "muscles_at_upper_bound": at_upper.sum(axis=1).tolist(),
            "muscles_at_lower_bound": at_lower.sum(axis=1).tolist(),
            "upper_bound_hits": [
                [model.muscle_names[i] for i in np.flatnonzero(row)] for row in at_upper
            ],
        },
        "timing": timing,
    }
    return StaticOptimizationResult(
        table=table,
        reserves=all_reserves,
        reserve_forces=reserve_force,
        coordinates=coordinates,
        target=target,
        muscle_moments=muscle_moments,
        reserve_moments=reserve_moments,
        passive_fiber_force=passive_fiber,
        fallback_forces=fallback,
        status=tuple(str(s) for s in status),
        report=report,
    )


# The most frames static optimization holds at once: its memory (muscle paths, moment arms,
# the batched QP's matrices: about 70 kB a frame on the default model) grows with the frames,
# so a longer trial is solved this many frames at a time. Frames are independent problems, so
# the result is the same (to rounding) as one solve of every frame.
CHUNK_FRAMES = 2500

# StaticOptimizationResult's per-frame fields (frames first); the others are the trial's.
_FRAME_FIELDS = (
    "reserve_forces",
    "target",
    "muscle_moments",
    "reserve_moments",
    "passive_fiber_force",
    "fallback_forces",
)


def static_optimization(
    model: Model,
    time,
    q,
    qdot,
    generalized_forces,
    *,
    emg: EmgBounds | None = None,
    chunk_frames: int = CHUNK_FRAMES,
    fiber_kinematics: str = "rigid_tendon",
    **options,
) -> StaticOptimizationResult:
    """Activations of ``model``'s muscles along a motion (see the module docstring).

    ``time`` (frames,), ``q``/``qdot`` frames × coordinates (model order, SI),
    ``generalized_forces`` frames × coordinates (model order: what ``histact id`` computes),
    ``emg`` (bounds for the muscles it maps) and the options of
    :func:`_static_optimization_frames` (``reserves``, ``cost``, ``exponent``, ``passive``,
    ...). The frames are solved ``chunk_frames`` at a time (:data:`CHUNK_FRAMES`), and the
    chunks joined; were they to split the problem differently (a coordinate crossed by a
    muscle in one chunk's frames and not in another's), the trial is solved at once.

    ``fiber_kinematics`` (:data:`FIBER_KINEMATICS`): which fibre states the muscle table
    records (the history plug-ins' work integrates them): ``rigid_tendon`` those the capacity
    uses, as OpenSim; ``elastic_tendon`` those of each tendon stretched by the solved force
    (:func:`with_fiber_kinematics`). The activations and forces are the same either way.
    """
    if fiber_kinematics not in FIBER_KINEMATICS:
        raise HistactError(
            options.get("source"),
            f"fiber_kinematics must be one of {', '.join(FIBER_KINEMATICS)}, "
            f"not {fiber_kinematics!r}",
        )
    result = _solved_in_chunks(model, time, q, qdot, generalized_forces, emg, chunk_frames, options)
    return with_fiber_kinematics(result, model, fiber_kinematics)


FIBER_KINEMATICS = ("rigid_tendon", "elastic_tendon")


def with_fiber_kinematics(
    result: StaticOptimizationResult, model: Model, fiber_kinematics: str
) -> StaticOptimizationResult:
    """``result`` with the fibre states of ``fiber_kinematics`` in its muscle table.

    ``elastic_tendon``: every tendon carries the table's force F* (its own force-length curve,
    :func:`histact.algorithms.elastic_tendon.elastic_tendon_forces`), the fibre is the rest
    of the path; ``fiber_length``, ``fiber_velocity``, ``f_lv`` and ``cos_alpha`` (and
    ``passive_force`` under ``passive="include"``) are those of that fibre, so
    ``force = (A·f_lv + passive_force)·cos_alpha`` no longer holds: A is still the activation
    of the rigid-tendon capacity. Recorded in the report (``parameters.fiber_kinematics``)."""
    result.report["parameters"]["fiber_kinematics"] = fiber_kinematics
    if fiber_kinematics == "rigid_tendon":
        return result
    from histact.algorithms.elastic_tendon import elastic_tendon_forces

    table = result.table
    states = elastic_tendon_forces(
        model.muscles, table.time, table.mt_length, table.mt_velocity, table.force,
        source=model.source or table.source or None,  # a tendon curve is the model's
    )  # fmt: skip
    included = result.report["parameters"]["passive"] == "include"
    new_table = dataclasses.replace(
        table,
        fiber_length=states.fiber_length,
        fiber_velocity=states.fiber_velocity,
        f_lv=states.f_lv,
        cos_alpha=states.cos_alpha,
        passive_force=states.passive_force if included else table.passive_force,
    )
    return dataclasses.replace(result, table=new_table)


def _solved_in_chunks(model, time, q, qdot, generalized_forces, emg, chunk_frames, options):
    """:func:`static_optimization`'s solve (its docstring), before the fibre kinematics."""
    time = np.asarray(time, dtype=float)
    if chunk_frames < 1:
        raise ValueError(f"chunk_frames must be at least 1, not {chunk_frames}")
    if time.size <= chunk_frames:
        return _static_optimization_frames(
            model, time, q, qdot, generalized_forces, emg=emg, **options
        )
    q, qdot = np.asarray(q, dtype=float), np.asarray(qdot, dtype=float)
    tau = np.asarray(generalized_forces, dtype=float)
    chunks = [slice(i, i + chunk_frames) for i in range(0, time.size, chunk_frames)]
    parts = [
        _static_optimization_frames(
            model, time[c], q[c], qdot[c], tau[c], emg=_emg_frames(emg, c), **options
        )
        for c in chunks
    ]
    structure = {tuple(p.report["coordinates_without_muscles"]) for p in parts}
    if len(structure) > 1:
        return _static_optimization_frames(model, time, q, qdot, tau, emg=emg, **options)
    return _joined(parts, chunk_frames)


def _emg_frames(emg: EmgBounds | None, frames: slice) -> EmgBounds | None:
    """The EMG bounds of some frames."""
    if emg is None:
        return None
    return dataclasses.replace(
        emg, emg=emg.emg[frames], lower=emg.lower[frames], upper=emg.upper[frames]
    )


def _joined(parts: Sequence[StaticOptimizationResult], chunk_frames: int):
    """The results of consecutive chunks of frames as one result of all the frames."""
    first = parts[0]
    table = dataclasses.replace(
        first.table,
        **{
            f.name: np.concatenate([getattr(p.table, f.name) for p in parts])
            for f in dataclasses.fields(MuscleTable)
            if f.name not in ("muscles", "source")
        },
    )
    report = dict(first.report)
    offsets = np.cumsum([0] + [len(p.status) for p in parts])
    report["frames"] = int(offsets[-1])
    report["time_range"] = [first.report["time_range"][0], parts[-1].report["time_range"][1]]
    report["flagged_frames"] = [
        {**flag, "frame": flag["frame"] + int(offset)}
        for p, offset in zip(parts, offsets, strict=False)
        for flag in p.report["flagged_frames"]
    ]
    report["per_frame"] = {
        key: [v for p in parts for v in p.report["per_frame"][key]]
        for key in first.report["per_frame"]
    }
    report["timing"] = {
        key: float(sum(p.report["timing"][key] for p in parts)) for key in first.report["timing"]
    }
    report["chunks"] = {"frames": chunk_frames, "count": len(parts)}
    return dataclasses.replace(
        first,
        table=table,
        status=tuple(s for p in parts for s in p.status),
        report=report,
        **{name: np.concatenate([getattr(p, name) for p in parts]) for name in _FRAME_FIELDS},
    )


def static_optimization_for_trial(
    model: Model,
    coordinates: TimeSeriesTable,
    grf: TimeSeriesTable | None,
    loads: ExternalLoads | Literal["auto"] | None,
    *,
    lowpass_hz: float | None = None,
    time_range: tuple[float, float] | None = None,
    emg_bounds=None,
    coordinates_source=None,
    grf_source=None,
    loads_source=None,
    **options,
) -> tuple[StaticOptimizationResult, InverseDynamicsResult]:
    """``histact id`` then :func:`static_optimization` on its smoothed motion.

    ``emg_bounds``: None, or a function ``time -> EmgBounds`` (called with the frames' times
    once they are known). Other keyword arguments go to :func:`static_optimization`.
    """
    started = clock.perf_counter()
    trial = trial_coordinates(model, coordinates, coordinates_source)
    dynamics = generalized_forces_for_trial(
        model,
        trial.table,
        grf,
        loads,
        lowpass_hz=lowpass_hz,
        time_range=time_range,
        coordinates_source=coordinates_source,
        grf_source=grf_source,
        loads_source=loads_source,
    )
    id_seconds = clock.perf_counter() - started
    motion = dynamics.motion
    emg = emg_bounds(motion.time) if callable(emg_bounds) else emg_bounds
    speeds = analyze_tool_speeds(model, trial, motion, lowpass_hz)
    accelerations = analyze_tool_accelerations(model, trial, motion, lowpass_hz)
    result = static_optimization(
        model,
        motion.time,
        motion.q,
        speeds,
        dynamics.forces + analyze_tool_correction(model, motion, speeds, accelerations),
        emg=emg,
        source=None if coordinates_source is None else os.fspath(coordinates_source),
        **options,
    )
    result.report["timing"]["inverse_dynamics_s"] = id_seconds
    result.report["timing"]["total_s"] += id_seconds
    result.report["parameters"]["inverse_dynamics"] = dynamics.parameters
    result.report["assembly"] = trial.assembly.record()
    result.report["parameters"]["target_accelerations"] = (
        "derivative of the natural quintic spline through the sampled speeds "
        "(OpenSim StaticOptimizationTarget, GCVSplineSet of AnalyzeTool's states)"
    )
    return result, dynamics


# =============================================================================================
# Output
# =============================================================================================

OUTPUT_FILES = (
    "activation.sto",
    "force.sto",
    "muscle_states.sto",
    "reserves.sto",
    "so_report.json",
)


def output_tables(result: StaticOptimizationResult) -> dict[str, TimeSeriesTable]:
    """The .sto tables of an output directory (see :mod:`histact.muscle_table`).

    ``muscle_states.sto`` also holds ``<muscle>:passive_fiber_force``, the rigid-tendon
    passive fiber force whether or not it was part of the balance (readers ignore it).
    """
    table = result.table
    fiber_kinematics = result.report["parameters"].get("fiber_kinematics", "rigid_tendon")
    states = muscle_states_table(table)
    extra_labels = tuple(f"{m}:passive_fiber_force" for m in table.muscles)
    states = TimeSeriesTable(
        time=states.time,
        labels=states.labels + extra_labels,
        data=np.hstack([states.data, result.passive_fiber_force]),
        name=states.name,
        header={
            **states.header,
            "passive": result.report["parameters"]["passive"],
            "fiber_kinematics": fiber_kinematics,
        },
    )
    force_header = {
        "units": "N",
        "force": "(activation*f_lv + passive_force)*cos_alpha along the tendon"
        + (
            " of the rigid-tendon fibres (muscle_states.sto: those behind the stretched tendons)"
            if fiber_kinematics == "elastic_tendon"
            else ""
        ),
        "passive": result.report["parameters"]["passive"],
    }
    return {
        "activation.sto": TimeSeriesTable(
            time=table.time, labels=table.muscles, data=table.activation, name="activation"
        ),
        "force.sto": TimeSeriesTable(
            time=table.time,
            labels=table.muscles,
            data=table.force,
            name="force",
            header=force_header,
        ),
        "muscle_states.sto": states,
        "reserves.sto": result.reserve_table(),
    }


__all__ = [
    "FIBER_KINEMATICS",
    "RESERVE_TYPES",
    "PointActuator",
    "QPSolution",
    "Reserve",
    "StaticOptimizationResult",
    "TorqueActuator",
    "actuator_generalized_forces",
    "auto_reserves",
    "free_coordinates",
    "muscle_control_limits",
    "muscle_volumes",
    "output_tables",
    "read_reserves",
    "solve_batched_qp",
    "static_optimization",
    "static_optimization_for_trial",
    "with_fiber_kinematics",
]
