"""Muscle force under the rigid-tendon assumption, as OpenSim 4.6's StaticOptimization uses it.

OpenSim's ``StaticOptimizationTarget::prepareToOptimize`` gives each muscle the capacity
``calcInextensibleTendonActiveFiberForce(s, 1.0)``: the active force a unit activation produces
when the tendon is rigid (its length is the tendon slack length) and the fiber moves with the
path. The optimizer then applies ``a·capacity`` along the path (``overrideActuation``), so
*passive fiber force is not part of OpenSim's static optimization*: the override replaces the
muscle's whole tension, and ``Muscle.h`` documents the method as "neglecting passive fiber
force". This module reproduces that capacity for the three muscle classes of OpenSim 4.6,
vectorised over frames × muscles, and also returns the passive fiber force (for histact's
optional passive term and for the muscle table of the history plug-ins).

Kinematics (``MuscleFixedWidthPennationModel``): with a rigid tendon the fiber length along the
tendon is ``l_MT − l_s``; the fiber keeps the parallelogram height ``h = l_opt·sin α_opt``, so
``l = sqrt(h² + (l_MT − l_s)²)`` and ``sin α = h / l``; the fiber lengthening velocity is
``l̇ = l̇_MT·cos α`` (positive when lengthening). Below the pennation model's minimum length
``h / sin α_max`` the fiber length is clamped there.

Per muscle class (the OpenSim sources named are those of opensim-core 4.6):

* ``Thelen2003Muscle`` (``Thelen2003Muscle.cpp``): Gaussian active force-length
  ``exp(−(l̃−1)²/γ)``, exponential passive curve, and the force-velocity multiplier found by
  inverting Thelen's (2003) Eqs. 6-7 for the given velocity with OpenSim's own Newton
  iteration (``calcfvInv``, tolerance 1e-6, reproduced step for step) at activation 1.
  Capacity ``F_max·f_L·f_V·cos α``; zero when the fiber is at or below its minimum length.
* ``Millard2012EquilibriumMuscle`` (``Millard2012EquilibriumMuscle.cpp``): the quintic-Bezier
  ``ActiveForceLengthCurve``, ``ForceVelocityCurve`` and ``FiberForceLengthCurve``
  (``SmoothSegmentedFunctionFactory``), with the adjustments ``extendFinalizeFromProperties``
  makes (damped or rigid-tendon model: the active curve's minimum value and the force-velocity
  slopes at v_max go to 0; the classic elastic-tendon model: at least 0.1 and half the
  "near" slopes). Capacity ``F_max·f_L·f_V·cos α`` where OpenSim 4.6's
  ``calcActiveFiberForceAlongTendon`` evaluates the pennation angle at the *normalized* fiber
  length (``calcPennationAngle(lceN)``), i.e. ``cos α = sqrt(1 − (h/l̃)²)`` with h in metres:
  reproduced with ``pennation="opensim"`` (the default), replaced by the geometric angle with
  ``pennation="geometric"``. Zero at or below the minimum fiber length.
* ``DeGrooteFregly2016Muscle`` (``DeGrooteFregly2016Muscle.cpp``/``.h``): the sum of three
  Gaussian-like curves (with ``active_force_width_scale``), the asinh force-velocity curve and
  the exponential passive curve of De Groote et al. (2016); OpenSim's
  ``calcInextensibleTendonActiveFiberForce`` returns ``activeFiberForce`` = ``F_max·f_L·f_V``
  along the *fiber* (no cos α): reproduced with ``pennation="opensim"``.

``cos_alpha`` in the result is the factor the capacity uses, so ``capacity = f_lv·cos_alpha``
always holds; ``pennation_angle`` is the geometric angle whichever convention is chosen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from histact.errors import HistactError
from histact.model.model import (
    ActiveForceLengthCurve,
    DeGrooteFregly2016Parameters,
    FiberForceLengthCurve,
    ForceVelocityCurve,
    Millard2012Parameters,
    Muscle,
    Thelen2003Parameters,
)

# SimTK's constants (SimTKcommon/Scalar.h).
EPS = float(np.finfo(float).eps)
SIGNIFICANT_REAL = EPS ** (7.0 / 8.0)
# Millard2012EquilibriumMuscle.cpp: below this the damping coefficient is taken as zero.
MIN_NONZERO_DAMPING_COEFFICIENT = 0.001
# Thelen2003Muscle::calcActiveFiberForceAlongTendon: calcfvInv(..., 1e-6, 100).
THELEN_FV_TOLERANCE = 1e-6
THELEN_FV_MAX_ITERATIONS = 100

PENNATION_CONVENTIONS = ("opensim", "geometric")
#: Muscle classes whose paths histact computes but whose forces it refuses, and why.
REFUSED_MUSCLES = {
    "Schutte1993Muscle_Deprecated": (
        "its forces are not computed here: a deprecated OpenSim 3 muscle (its own spline "
        "force-length and force-velocity curves, damping and activation constants) that "
        "OpenSim 4 keeps only for old models; replace it by a Thelen2003Muscle or "
        "Millard2012EquilibriumMuscle (its lengths and moment arms are computed as OpenSim does)"
    ),
}
SUPPORTED_MUSCLES = (
    "Thelen2003Muscle",
    "Millard2012EquilibriumMuscle",
    "DeGrooteFregly2016Muscle",
)


# =============================================================================================
# Quintic Bezier curves (OpenSim SegmentedQuinticBezierToolkit, SmoothSegmentedFunction)
# =============================================================================================


def scale_curviness(curviness: float) -> float:
    """``SmoothSegmentedFunctionFactory::scaleCurviness``: 0.1 + 0.8·curviness."""
    return 0.1 + 0.8 * curviness


def corner_control_points(
    x0: float, y0: float, dydx0: float, x1: float, y1: float, dydx1: float, curviness: float
) -> tuple[np.ndarray, np.ndarray]:
    """``SegmentedQuinticBezierToolkit::calcQuinticBezierCornerControlPoints``.

    The six control points of a C-shaped quintic Bezier corner from (x0, y0) with slope
    ``dydx0`` to (x1, y1) with slope ``dydx1``; ``curviness`` is already scaled (0..1).
    """
    root_eps = math.sqrt(EPS)
    if abs(dydx0 - dydx1) > root_eps:
        xc = (y1 - y0 - x1 * dydx1 + x0 * dydx0) / (dydx0 - dydx1)
    else:
        xc = (x1 + x0) / 2
    yc = (xc - x1) * dydx1 + y1
    x0_mid = x0 + curviness * (xc - x0)
    y0_mid = y0 + curviness * (yc - y0)
    x1_mid = x1 + curviness * (xc - x1)
    y1_mid = y1 + curviness * (yc - y1)
    return (
        np.array([x0, x0_mid, x0_mid, x1_mid, x1_mid, x1]),
        np.array([y0, y0_mid, y0_mid, y1_mid, y1_mid, y1]),
    )


_BINOMIAL5 = np.array([1.0, 5.0, 10.0, 10.0, 5.0, 1.0])


def _bezier(u: np.ndarray, points: np.ndarray) -> np.ndarray:
    """A quintic Bezier at parameters ``u`` (n) with per-element control points (n × 6)."""
    v = 1.0 - u
    powers_u = np.stack([np.ones_like(u), u, u**2, u**3, u**4, u**5], axis=-1)
    powers_v = np.stack([v**5, v**4, v**3, v**2, v, np.ones_like(u)], axis=-1)
    return np.sum(_BINOMIAL5 * powers_u * powers_v * points, axis=-1)


def _bezier_du(u: np.ndarray, points: np.ndarray) -> np.ndarray:
    """d/du of :func:`_bezier`: 5·Σ (p[k+1] − p[k])·B_{4,k}(u)."""
    v = 1.0 - u
    differences = np.diff(points, axis=-1)
    binomial4 = np.array([1.0, 4.0, 6.0, 4.0, 1.0])
    powers_u = np.stack([np.ones_like(u), u, u**2, u**3, u**4], axis=-1)
    powers_v = np.stack([v**4, v**3, v**2, v, np.ones_like(u)], axis=-1)
    return 5.0 * np.sum(binomial4 * powers_u * powers_v * differences, axis=-1)


@dataclass(frozen=True, eq=False)
class SmoothSegmentedCurve:
    """OpenSim ``SmoothSegmentedFunction``: quintic Bezier segments between ``x_min`` and
    ``x_max``, straight lines with the end slopes outside (``calcValue``).

    ``x_points`` and ``y_points`` are segments × 6 control points.
    """

    x_points: np.ndarray
    y_points: np.ndarray
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    slope_min: float
    slope_max: float

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        flat = x.ravel()
        result = np.empty_like(flat)
        below = flat < self.x_min
        above = flat > self.x_max
        inside = ~(below | above)
        result[below] = self.y_min + self.slope_min * (flat[below] - self.x_min)
        result[above] = self.y_max + self.slope_max * (flat[above] - self.x_max)
        if inside.any():
            result[inside] = self._inside(flat[inside])
        return result.reshape(x.shape)

    def _inside(self, x: np.ndarray) -> np.ndarray:
        starts = self.x_points[:, 0]
        segment = np.clip(np.searchsorted(starts, x, side="right") - 1, 0, len(starts) - 1)
        xs = self.x_points[segment]
        ys = self.y_points[segment]
        u = _solve_bezier_parameter(x, xs)
        return _bezier(u, ys)


def _solve_bezier_parameter(x: np.ndarray, x_points: np.ndarray) -> np.ndarray:
    """u in [0, 1] with B(u; x_points) = x, for monotone x control points.

    OpenSim (``SegmentedQuinticBezierToolkit::calcU``) takes Newton steps until
    ``|B(u) − x| <= 100·eps``; here a bracketed Newton iteration goes to the same precision, so
    the curve values agree to rounding.
    """
    low = np.zeros_like(x)
    high = np.ones_like(x)
    span = x_points[:, 5] - x_points[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(span > 0, (x - x_points[:, 0]) / span, 0.5)
    u = np.clip(u, 0.0, 1.0)
    scale = np.maximum(np.abs(x_points).max(axis=1), 1.0)
    for _ in range(100):
        error = _bezier(u, x_points) - x
        done = np.abs(error) <= 4.0 * EPS * scale
        if done.all():
            break
        low = np.where(error < 0, u, low)
        high = np.where(error > 0, u, high)
        slope = _bezier_du(u, x_points)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = u - error / slope
        bisect = 0.5 * (low + high)
        step_ok = np.isfinite(newton) & (newton > low) & (newton < high)
        u = np.where(done, u, np.where(step_ok, newton, bisect))
    return u


def _segmented_curve(pieces, x_min, x_max, y_min, y_max, slope_min, slope_max):
    xs = np.array([p[0] for p in pieces])
    ys = np.array([p[1] for p in pieces])
    xs.flags.writeable = False
    ys.flags.writeable = False
    return SmoothSegmentedCurve(xs, ys, x_min, x_max, y_min, y_max, slope_min, slope_max)


def active_force_length_curve(curve: ActiveForceLengthCurve) -> SmoothSegmentedCurve:
    """``ActiveForceLengthCurve`` (curviness 1) via
    ``SmoothSegmentedFunctionFactory::createFiberActiveForceLengthCurve``."""
    x0 = curve.min_norm_active_fiber_length
    x1 = curve.transition_norm_fiber_length
    x2 = 1.0
    x3 = curve.max_norm_active_fiber_length
    ylow = curve.minimum_value
    dydx = curve.shallow_ascending_slope
    c = scale_curviness(1.0)
    x_delta = 0.05 * x2
    xs = x2 - x_delta
    y0, dydx0 = 0.0, 0.0
    y1 = 1 - dydx * (xs - x1)
    dydx01 = 1.25 * (y1 - y0) / (x1 - x0)
    x01 = x0 + 0.5 * (x1 - x0)
    y01 = y0 + 0.5 * (y1 - y0)
    x1s = x1 + 0.5 * (xs - x1)
    y1s = y1 + 0.5 * (1 - y1)
    dydx1s = dydx
    y2, dydx2 = 1.0, 0.0
    y3, dydx3 = 0.0, 0.0
    x23 = (x2 + x_delta) + 0.5 * (x3 - (x2 + x_delta))
    y23 = y2 + 0.5 * (y3 - y2)
    dydx23 = (y3 - y2) / ((x3 - x_delta) - (x2 + x_delta))
    pieces = [
        corner_control_points(x0, ylow, dydx0, x01, y01, dydx01, c),
        corner_control_points(x01, y01, dydx01, x1s, y1s, dydx1s, c),
        corner_control_points(x1s, y1s, dydx1s, x2, y2, dydx2, c),
        corner_control_points(x2, y2, dydx2, x23, y23, dydx23, c),
        corner_control_points(x23, y23, dydx23, x3, ylow, dydx3, c),
    ]
    return _segmented_curve(pieces, x0, x3, ylow, ylow, 0.0, 0.0)


def force_velocity_curve(curve: ForceVelocityCurve) -> SmoothSegmentedCurve:
    """``ForceVelocityCurve`` via ``SmoothSegmentedFunctionFactory::
    createFiberForceVelocityCurve`` (normalized velocity −1..1 at ±v_max)."""
    fmax_e = curve.max_eccentric_velocity_force_multiplier
    dydx_c = curve.concentric_slope_at_vmax
    dydx_near_c = curve.concentric_slope_near_vmax
    dydx_iso = curve.isometric_slope
    dydx_e = curve.eccentric_slope_at_vmax
    dydx_near_e = curve.eccentric_slope_near_vmax
    c_c = scale_curviness(curve.concentric_curviness)
    c_e = scale_curviness(curve.eccentric_curviness)
    x_c, y_c = -1.0, 0.0
    x_near_c = -0.9
    y_near_c = y_c + 0.5 * dydx_near_c * (x_near_c - x_c) + 0.5 * dydx_c * (x_near_c - x_c)
    x_iso, y_iso = 0.0, 1.0
    x_e, y_e = 1.0, fmax_e
    x_near_e = 0.9
    y_near_e = y_e + 0.5 * dydx_near_e * (x_near_e - x_e) + 0.5 * dydx_e * (x_near_e - x_e)
    pieces = [
        corner_control_points(x_c, y_c, dydx_c, x_near_c, y_near_c, dydx_near_c, c_c),
        corner_control_points(x_near_c, y_near_c, dydx_near_c, x_iso, y_iso, dydx_iso, c_c),
        corner_control_points(x_iso, y_iso, dydx_iso, x_near_e, y_near_e, dydx_near_e, c_e),
        corner_control_points(x_near_e, y_near_e, dydx_near_e, x_e, y_e, dydx_e, c_e),
    ]
    return _segmented_curve(pieces, x_c, x_e, y_c, y_e, dydx_c, dydx_e)


def fiber_force_length_parameters(curve: FiberForceLengthCurve) -> tuple[float, float, float]:
    """(stiffness at low force, stiffness at one normalized force, curviness) in use.

    ``FiberForceLengthCurve::ensureCurveUpToDate``: the three optional properties are all
    given or all derived (0.2, 2/(e1 − e0), 0.75).
    """
    optional = (
        curve.stiffness_at_low_force,
        curve.stiffness_at_one_norm_force,
        curve.curviness,
    )
    if all(v is not None for v in optional):
        return float(optional[0]), float(optional[1]), float(optional[2])
    if all(v is None for v in optional):
        strain = curve.strain_at_one_norm_force - curve.strain_at_zero_force
        return 0.2, 2.0 / strain, 0.75
    raise ValueError(
        "FiberForceLengthCurve: stiffness_at_low_force, stiffness_at_one_norm_force and "
        "curviness must all be set or all be empty (as OpenSim requires)"
    )


def fiber_force_length_curve(curve: FiberForceLengthCurve) -> SmoothSegmentedCurve:
    """``FiberForceLengthCurve`` via ``SmoothSegmentedFunctionFactory::
    createFiberForceLengthCurve`` (normalized passive fiber force vs normalized length)."""
    k_low, k_iso, curviness = fiber_force_length_parameters(curve)
    c = scale_curviness(curviness)
    x_zero = 1 + curve.strain_at_zero_force
    y_zero = 0.0
    x_iso = 1 + curve.strain_at_one_norm_force
    y_iso = 1.0
    delta_x = min(0.1 * (1.0 / k_iso), 0.1 * (x_iso - x_zero))
    x_low = x_zero + delta_x
    x_foot = x_zero + 0.5 * (x_low - x_zero)
    y_foot = 0.0
    y_low = y_foot + k_low * (x_low - x_foot)
    pieces = [
        corner_control_points(x_zero, y_zero, 0.0, x_low, y_low, k_low, c),
        corner_control_points(x_low, y_low, k_low, x_iso, y_iso, k_iso, c),
    ]
    return _segmented_curve(pieces, x_zero, x_iso, y_zero, y_iso, 0.0, k_iso)


def millard_curves_in_use(muscle: Muscle) -> Millard2012Parameters:
    """The curve parameters a Millard2012EquilibriumMuscle uses after OpenSim's
    ``extendFinalizeFromProperties`` adjusts them.

    Elastic tendon without damping (the "classic" Hill model): the active force-length
    minimum is at least 0.1 and each force-velocity slope at v_max at least half the slope
    near v_max. Damped or rigid-tendon model: the active minimum and both slopes at v_max
    are set to 0 when positive.
    """
    parameters = muscle.parameters
    assert isinstance(parameters, Millard2012Parameters)
    use_damping = parameters.fiber_damping >= MIN_NONZERO_DAMPING_COEFFICIENT
    active = parameters.active_force_length_curve
    velocity = parameters.force_velocity_curve
    if not muscle.ignore_tendon_compliance and not use_damping:
        if active.minimum_value < 0.1:
            active = replace(active, minimum_value=0.1)
        concentric = velocity.concentric_slope_at_vmax
        eccentric = velocity.eccentric_slope_at_vmax
        if concentric < 0.5 * velocity.concentric_slope_near_vmax:
            concentric = 0.5 * velocity.concentric_slope_near_vmax
        if eccentric < 0.5 * velocity.eccentric_slope_near_vmax:
            eccentric = 0.5 * velocity.eccentric_slope_near_vmax
        velocity = replace(
            velocity, concentric_slope_at_vmax=concentric, eccentric_slope_at_vmax=eccentric
        )
    else:
        if active.minimum_value > 0.0:
            active = replace(active, minimum_value=0.0)
        velocity = replace(
            velocity,
            concentric_slope_at_vmax=min(velocity.concentric_slope_at_vmax, 0.0),
            eccentric_slope_at_vmax=min(velocity.eccentric_slope_at_vmax, 0.0),
        )
    return replace(parameters, active_force_length_curve=active, force_velocity_curve=velocity)


# =============================================================================================
# Thelen 2003 (Thelen2003Muscle.cpp)
# =============================================================================================


def thelen_fal(norm_length, kshape_active: float):
    """``Thelen2003Muscle::calcfal`` (Thelen 2003 Eq. 3): exp(−(l̃ − 1)²/KshapeActive). The one
    copy: static optimization and the seeds' Thelen units (histact.muscle.parts) call it."""
    return np.exp(-((norm_length - 1.0) ** 2) / kshape_active)


def thelen_fpe(norm_length, kshape_passive: float, fmax_muscle_strain: float):
    """``Thelen2003Muscle::calcfpe`` (Thelen 2003 Eq. 2): (exp(kPE(l̃ − 1)/ε0) − 1)/(exp(kPE) − 1)
    for l̃ > 1, else 0. The one copy (see :func:`thelen_fal`)."""
    with np.errstate(over="ignore"):
        value = (np.exp(kshape_passive * (norm_length - 1.0) / fmax_muscle_strain) - 1.0) / (
            math.exp(kshape_passive) - 1.0
        )
    return np.where(norm_length > 1.0, value, 0.0)


def thelen_active_force_length(norm_length, parameters: Thelen2003Parameters):
    """``Thelen2003Muscle::calcfal`` with a muscle's parameters (:func:`thelen_fal`)."""
    return thelen_fal(norm_length, parameters.KshapeActive)


def thelen_passive_force_length(norm_length, parameters: Thelen2003Parameters):
    """``Thelen2003Muscle::calcfpe`` with a muscle's parameters (:func:`thelen_fpe`)."""
    return thelen_fpe(norm_length, parameters.KshapePassive, parameters.FmaxMuscleStrain)


def _thelen_velocity_terms(a, fal, force, parameters: Thelen2003Parameters):
    """Thelen 2003 Eqs. 6-7 as ``Thelen2003Muscle::calcdlceN`` and ``calcDdlceDaFalFv``
    evaluate them (with their linear extrapolation): (dlceN, d dlceN / d(a·fal·fv))."""
    af = parameters.Af
    flen = parameters.Flen
    threshold = parameters.fv_linear_extrap_threshold
    afl = a * fal
    asymptote_e = afl * flen
    scale = 0.25 + 0.75 * a
    inside = (force > 0.0) & (force < asymptote_e * threshold)
    # Inside the valid region: Eq. 6 at the force itself; outside: at the region's edge.
    edge = np.where(force <= 0.0, 0.0, threshold * asymptote_e)
    at = np.where(inside, force, edge)
    concentric = at <= afl
    b = np.where(concentric, afl + at / af, ((2 + 2 / af) * (afl * flen - at)) / (flen - 1))
    db = np.where(concentric, 1 / af, ((2 + 2 / af) * (-1)) / (flen - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        velocity_at = scale * (at - afl) / b
        slope = scale * 1 / b - (scale * (at - afl) / (b * b)) * db
    velocity = np.where(inside, velocity_at, velocity_at + slope * (force - at))
    return velocity, slope


def thelen_force_velocity_inverse(a, fal, norm_velocity, parameters: Thelen2003Parameters):
    """``Thelen2003Muscle::calcfvInv``: the force-velocity multiplier at normalized fiber
    velocity ``norm_velocity`` (> 0 lengthening), activation ``a`` and ``fal``, by OpenSim's
    Newton iteration on a·fal·fv (start fv = 1, tolerance 1e-6 on the velocity, at most 100
    steps, the step after the tolerance is met included), element by element.

    Where OpenSim's iteration would not converge (it throws), bisection on the monotone
    relation finishes the job.
    """
    a, fal, norm_velocity = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (a, fal, norm_velocity))
    )
    force = a * fal  # fv = 1
    active = np.ones(force.shape, dtype=bool)
    error = np.ones(force.shape)
    for _ in range(THELEN_FV_MAX_ITERATIONS):
        if not active.any():
            break
        velocity, slope = _thelen_velocity_terms(a, fal, force, parameters)
        error = np.where(active, velocity - norm_velocity, error)
        can_step = active & (np.abs(slope) > SIGNIFICANT_REAL)
        with np.errstate(divide="ignore", invalid="ignore"):
            force = np.where(can_step, force - error / slope, force)
        active = active & (np.abs(error) >= THELEN_FV_TOLERANCE)
    failed = np.abs(error) >= THELEN_FV_TOLERANCE
    if failed.any():
        force = np.where(failed, _thelen_bisect(a, fal, norm_velocity, parameters), force)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.maximum(0.0, force / (a * fal))


def _thelen_bisect(a, fal, norm_velocity, parameters):
    """a·fal·fv by bisection: Thelen's velocity is increasing in the force."""
    low = np.full(a.shape, -10.0) * a * fal
    high = np.full(a.shape, 10.0) * a * fal * parameters.Flen
    for _ in range(200):
        middle = 0.5 * (low + high)
        velocity, _ = _thelen_velocity_terms(a, fal, middle, parameters)
        low = np.where(velocity < norm_velocity, middle, low)
        high = np.where(velocity < norm_velocity, high, middle)
    return 0.5 * (low + high)


# =============================================================================================
# DeGroote-Fregly 2016 (DeGrooteFregly2016Muscle.h)
# =============================================================================================

DEGROOTE_ACTIVE = (
    (0.8150671134243542, 1.055033428970575, 0.162384573599574, 0.063303448465465),
    (0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188),
    (0.1, 1.0, 0.353553390593274, 0.0),
)
DEGROOTE_KPE = 4.0
DEGROOTE_MIN_NORM_FIBER_LENGTH = 0.2
DEGROOTE_D = (-0.3211346127989808, -8.149, -0.374, 0.8825327733249912)


def degroote_active_force_length(norm_length, parameters: DeGrooteFregly2016Parameters):
    """``calcActiveForceLengthMultiplier``: three Gaussian-like curves
    b1·exp(−½(x − b2)²/(b3 + b4·x)²), x stretched about 1 by ``active_force_width_scale``."""
    x = (np.asarray(norm_length, dtype=float) - 1.0) / parameters.active_force_width_scale + 1.0
    total = np.zeros_like(x)
    for b1, b2, b3, b4 in DEGROOTE_ACTIVE:
        total = total + b1 * np.exp(-0.5 * (x - b2) ** 2 / (b3 + b4 * x) ** 2)
    return total


def degroote_force_velocity(norm_velocity):
    """``calcForceVelocityMultiplier``: d1·ln(d2·v + d3 + sqrt((d2·v + d3)² + 1)) + d4."""
    d1, d2, d3, d4 = DEGROOTE_D
    temp = d2 * np.asarray(norm_velocity, dtype=float) + d3
    return d1 * np.log(temp + np.sqrt(temp**2 + 1.0)) + d4


def degroote_passive_force_length(norm_length, parameters: DeGrooteFregly2016Parameters):
    """``calcPassiveForceMultiplier``: exponential through 0 at l̃ = 0.2 and 1 at 1 + ε0."""
    norm_length = np.asarray(norm_length, dtype=float)
    if parameters.ignore_passive_fiber_force:
        return np.zeros_like(norm_length)
    e0 = parameters.passive_fiber_strain_at_one_norm_force
    offset = math.exp(DEGROOTE_KPE * (DEGROOTE_MIN_NORM_FIBER_LENGTH - 1.0) / e0)
    with np.errstate(over="ignore"):
        return (np.exp(DEGROOTE_KPE * (norm_length - 1.0) / e0) - offset) / (
            math.exp(DEGROOTE_KPE) - offset
        )


# =============================================================================================
# Pennation (MuscleFixedWidthPennationModel.cpp)
# =============================================================================================


@dataclass(frozen=True)
class _Pennation:
    """MuscleFixedWidthPennationModel for one muscle."""

    optimal_fiber_length: float
    pennation_angle_at_optimal: float
    maximum_pennation_angle: float

    @property
    def height(self) -> float:
        return self.optimal_fiber_length * math.sin(self.pennation_angle_at_optimal)

    @property
    def minimum_fiber_length(self) -> float:
        if self.maximum_pennation_angle > SIGNIFICANT_REAL:
            return self.height / math.sin(self.maximum_pennation_angle)
        return self.optimal_fiber_length * 0.01

    @property
    def minimum_fiber_length_along_tendon(self) -> float:
        return self.minimum_fiber_length * math.cos(self.maximum_pennation_angle)

    def fiber_length(self, muscle_length, tendon_length):
        """``calcFiberLength``: sqrt(h² + (l_MT − l_T)²), the minimum below its range."""
        along = muscle_length - tendon_length
        return np.where(
            along >= self.minimum_fiber_length_along_tendon,
            np.sqrt(self.height**2 + along**2),
            self.minimum_fiber_length,
        )

    def pennation_angle(self, fiber_length):
        """``calcPennationAngle``: asin(h/l), α_max at or below the minimum length."""
        fiber_length = np.asarray(fiber_length, dtype=float)
        if not self.pennation_angle_at_optimal > EPS:
            return np.zeros_like(fiber_length)
        with np.errstate(divide="ignore", invalid="ignore"):
            sin_phi = self.height / fiber_length
        angle = np.where(
            sin_phi < math.sin(self.maximum_pennation_angle),
            np.arcsin(np.clip(sin_phi, -1.0, 1.0)),
            self.maximum_pennation_angle,
        )
        return np.where(
            fiber_length > self.minimum_fiber_length, angle, self.maximum_pennation_angle
        )


# =============================================================================================
# The rigid-tendon states of a set of muscles
# =============================================================================================


@dataclass(frozen=True, eq=False)
class RigidTendonForces:
    """Per frame and muscle (frames × muscles, SI):

    ``fiber_length`` (m, clamped at the minimum length as the muscle itself reports it),
    ``fiber_velocity`` (m/s, > 0 lengthening: l̇_MT·cos α), ``pennation_angle`` (rad,
    geometric), ``active_force_length`` f_L and ``force_velocity`` f_V (the multipliers),
    ``f_lv`` = F_max·f_L·f_V (N, zero where OpenSim's capacity is zero: the fiber at or below
    its minimum length), ``cos_alpha`` the factor OpenSim's capacity applies (see
    ``pennation``), ``capacity`` = ``f_lv·cos_alpha`` (N along the tendon per unit
    activation: the coefficient of static optimization), ``passive_force`` (N, the elastic
    passive fiber force along the fiber) and ``passive_along_tendon`` (N, the same times the
    geometric cos α).
    """

    muscles: tuple[str, ...]
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    pennation_angle: np.ndarray
    active_force_length: np.ndarray
    force_velocity: np.ndarray
    f_lv: np.ndarray
    cos_alpha: np.ndarray
    capacity: np.ndarray
    passive_force: np.ndarray
    passive_along_tendon: np.ndarray
    pennation: str = "opensim"


def rigid_tendon_forces(
    muscles: Sequence[Muscle],
    length,
    speed,
    *,
    pennation: str = "opensim",
    source: str | None = None,
) -> RigidTendonForces:
    """Fiber states and forces of ``muscles`` for path ``length`` and lengthening ``speed``
    (frames × muscles, m and m/s), with a rigid tendon, as OpenSim 4.6's
    ``calcInextensibleTendonActiveFiberForce(s, 1.0)`` computes them (see the module
    docstring). ``pennation`` is ``"opensim"`` (OpenSim's capacity exactly) or
    ``"geometric"`` (capacity F_max·f_L·f_V·cos α with the geometric α for every class).
    """
    if pennation not in PENNATION_CONVENTIONS:
        raise HistactError(
            source,
            f"pennation must be one of {', '.join(PENNATION_CONVENTIONS)}, not {pennation!r}",
        )
    muscles = tuple(muscles)
    length = np.asarray(length, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if length.ndim != 2 or length.shape[1] != len(muscles) or speed.shape != length.shape:
        raise HistactError(
            source,
            f"muscle lengths {length.shape} and speeds {speed.shape} must both be "
            f"frames × {len(muscles)} muscles",
        )
    names = tuple(m.name for m in muscles)
    out = {
        key: np.zeros(length.shape)
        for key in (
            "fiber_length",
            "fiber_velocity",
            "pennation_angle",
            "active_force_length",
            "force_velocity",
            "f_lv",
            "cos_alpha",
            "passive_force",
            "passive_along_tendon",
        )
    }
    kinds = {m.kind for m in muscles}
    unsupported = sorted(kinds - set(SUPPORTED_MUSCLES))
    refused = [kind for kind in unsupported if kind in REFUSED_MUSCLES]
    if refused:
        names = ", ".join(m.name for m in muscles if m.kind == refused[0])
        raise HistactError(source, f"{refused[0]} ({names}): {REFUSED_MUSCLES[refused[0]]}")
    if unsupported:
        raise HistactError(
            source,
            f"unsupported muscle type(s) {', '.join(unsupported)}; supported: "
            + ", ".join(SUPPORTED_MUSCLES),
        )
    for kind, compute in (
        ("Thelen2003Muscle", _thelen_group),
        ("Millard2012EquilibriumMuscle", _millard_group),
        ("DeGrooteFregly2016Muscle", _degroote_group),
    ):
        columns = [i for i, m in enumerate(muscles) if m.kind == kind]
        if not columns:
            continue
        if kind == "Millard2012EquilibriumMuscle":
            # Muscles sharing curve parameters share one curve evaluation.
            groups: dict[tuple, list[int]] = {}
            for column in columns:
                p = millard_curves_in_use(muscles[column])
                key = (
                    p.active_force_length_curve,
                    p.force_velocity_curve,
                    p.fiber_force_length_curve,
                )
                groups.setdefault(key, []).append(column)
            batches = list(groups.values())
        else:
            batches = [columns]
        for batch in batches:
            results = compute(
                [muscles[c] for c in batch], length[:, batch], speed[:, batch], pennation, source
            )
            for key, values in results.items():
                out[key][:, batch] = values
    capacity = out["f_lv"] * out["cos_alpha"]
    return RigidTendonForces(muscles=names, capacity=capacity, pennation=pennation, **out)


def _pennation_models(muscles: Sequence[Muscle]) -> list[_Pennation]:
    return [
        _Pennation(
            m.optimal_fiber_length,
            m.pennation_angle_at_optimal,
            m.parameters.maximum_pennation_angle,
        )
        for m in muscles
    ]


def _columns(values_per_muscle) -> np.ndarray:
    return np.stack(values_per_muscle, axis=1)


def _common(muscles, length, speed):
    """Rigid-tendon fiber length (unclamped, as OpenSim's capacity uses it), the geometric
    pennation angle, and the fiber velocity l̇_MT·cos α, per the fixed-width pennation model."""
    models = _pennation_models(muscles)
    fiber = _columns(
        [
            p.fiber_length(length[:, i], m.tendon_slack_length)
            for i, (p, m) in enumerate(zip(models, muscles, strict=True))
        ]
    )
    angle = _columns([p.pennation_angle(fiber[:, i]) for i, p in enumerate(models)])
    velocity = speed * np.cos(angle)
    return models, fiber, angle, velocity


def _array(muscles, attribute) -> np.ndarray:
    return np.array([getattr(m, attribute) for m in muscles], dtype=float)


def _thelen_group(muscles, length, speed, pennation, source):
    models, fiber, angle, velocity = _common(muscles, length, speed)
    minimum = np.array([p.minimum_fiber_length for p in models])
    clamped = np.maximum(fiber, minimum)
    optimal = _array(muscles, "optimal_fiber_length")
    vmax = _array(muscles, "max_contraction_velocity")
    fmax = _array(muscles, "max_isometric_force")
    norm_length = clamped / optimal
    norm_velocity = velocity / (optimal * vmax)
    fal = np.empty_like(fiber)
    fv = np.empty_like(fiber)
    fpe = np.empty_like(fiber)
    # Thelen's parameters can differ per muscle: evaluate column by column (vectorised in time).
    for i, muscle in enumerate(muscles):
        parameters = muscle.parameters
        fal[:, i] = thelen_active_force_length(norm_length[:, i], parameters)
        fv[:, i] = thelen_force_velocity_inverse(1.0, fal[:, i], norm_velocity[:, i], parameters)
        fpe[:, i] = thelen_passive_force_length(norm_length[:, i], parameters)
    producing = fiber > minimum
    f_lv = np.where(producing, fmax * fal * fv, 0.0)
    clamped_angle = _columns([p.pennation_angle(clamped[:, i]) for i, p in enumerate(models)])
    # Thelen2003Muscle::isFiberStateClamped: at the minimum length and shortening.
    at_minimum = (fiber <= minimum) & (velocity <= 0.0)
    return {
        "fiber_length": clamped,
        "fiber_velocity": np.where(at_minimum, 0.0, velocity),
        "pennation_angle": clamped_angle,
        "active_force_length": fal,
        "force_velocity": np.where(at_minimum, 1.0, fv),
        "f_lv": f_lv,
        "cos_alpha": np.cos(angle),
        "passive_force": fmax * fpe,
        "passive_along_tendon": fmax * fpe * np.cos(clamped_angle),
    }


def _millard_group(muscles, length, speed, pennation, source):
    curves_in_use = [millard_curves_in_use(m) for m in muscles]
    first = curves_in_use[0]
    try:
        fal_curve = active_force_length_curve(first.active_force_length_curve)
        fv_curve = force_velocity_curve(first.force_velocity_curve)
        fpe_curve = fiber_force_length_curve(first.fiber_force_length_curve)
    except ValueError as error:
        raise HistactError(source, f"{muscles[0].name}: {error}") from None
    models, fiber, angle, velocity = _common(muscles, length, speed)
    optimal = _array(muscles, "optimal_fiber_length")
    vmax = _array(muscles, "max_contraction_velocity")
    fmax = _array(muscles, "max_isometric_force")
    # Millard's minimum fiber length: the larger of the active curve's and the pennation
    # model's (extendFinalizeFromProperties).
    minimum = np.array(
        [
            max(
                SIGNIFICANT_REAL,
                max(
                    c.active_force_length_curve.min_norm_active_fiber_length
                    * m.optimal_fiber_length,
                    p.minimum_fiber_length,
                ),
            )
            for c, m, p in zip(curves_in_use, muscles, models, strict=True)
        ]
    )
    norm_length = fiber / optimal
    norm_velocity = velocity / (optimal * vmax)
    fal = fal_curve(norm_length)
    fv = fv_curve(norm_velocity)
    producing = fiber > minimum
    f_lv = np.where(producing, fmax * fal * fv, 0.0)
    if pennation == "opensim":
        # calcActiveFiberForceAlongTendon: penMdl.calcPennationAngle(lceN).
        capacity_angle = _columns(
            [p.pennation_angle(norm_length[:, i]) for i, p in enumerate(models)]
        )
    else:
        capacity_angle = angle
    clamped = np.maximum(fiber, minimum)
    clamped_angle = _columns([p.pennation_angle(clamped[:, i]) for i, p in enumerate(models)])
    fpe = fpe_curve(clamped / optimal)
    # Millard2012EquilibriumMuscle::isFiberStateClamped: below the minimum length, or at it
    # and shortening; the clamped fiber does not move.
    at_minimum = (fiber < minimum) | ((fiber <= minimum) & (velocity <= 0.0))
    return {
        "fiber_length": clamped,
        "fiber_velocity": np.where(at_minimum, 0.0, velocity),
        "pennation_angle": clamped_angle,
        "active_force_length": fal,
        "force_velocity": np.where(at_minimum, 1.0, fv),
        "f_lv": f_lv,
        "cos_alpha": np.cos(capacity_angle),
        "passive_force": fmax * fpe,
        "passive_along_tendon": fmax * fpe * np.cos(clamped_angle),
    }


def _degroote_group(muscles, length, speed, pennation, source):
    optimal = _array(muscles, "optimal_fiber_length")
    vmax = _array(muscles, "max_contraction_velocity")
    fmax = _array(muscles, "max_isometric_force")
    slack = _array(muscles, "tendon_slack_length")
    width = optimal * np.sin(_array(muscles, "pennation_angle_at_optimal"))
    along = length - slack
    fiber = np.sqrt(along**2 + width**2)
    cos_alpha = along / fiber
    angle = np.arcsin(width / fiber)
    velocity = speed * cos_alpha
    norm_length = fiber / optimal
    norm_velocity = velocity / (vmax * optimal)
    fal = np.empty_like(fiber)
    fpe = np.empty_like(fiber)
    for i, muscle in enumerate(muscles):
        fal[:, i] = degroote_active_force_length(norm_length[:, i], muscle.parameters)
        fpe[:, i] = degroote_passive_force_length(norm_length[:, i], muscle.parameters)
    fv = degroote_force_velocity(norm_velocity)
    return {
        "fiber_length": fiber,
        "fiber_velocity": velocity,
        "pennation_angle": angle,
        "active_force_length": fal,
        "force_velocity": fv,
        "f_lv": fmax * fal * fv,
        # calcInextensibleTendonActiveFiberForce returns the fiber-direction active force.
        "cos_alpha": np.ones_like(fiber) if pennation == "opensim" else cos_alpha,
        "passive_force": fmax * fpe,
        "passive_along_tendon": fmax * fpe * cos_alpha,
    }
