"""Fibre states of muscles whose elastic tendon carries a known force.

Static optimization (OpenSim 4.6's and histact's) gives every muscle its rigid-tendon capacity
(:mod:`histact.algorithms.muscle_force`): the fibre moves with the path, ``l̇ = l̇_MT·cos α``.
The work of the history plug-ins (Kosterina et al. 2013, seed 001 Eq. 6) integrates the
fibre's velocity, and a compliant tendon takes up part of the path's motion, so a rigid-tendon
fibre does work that the muscle's fibre does not. Once the force the unit carries is known
(static optimization's ``F*``) the tendon's own force-length curve gives its length, and the
fibre is what is left of the path (seed 003, Methods: "the series element gives its length
from the force"):

    l_T = l_s·(1 + ε_T(F_T/F_max)),   fibre along the tendon l_MT − l_T,
    velocity along the tendon l̇_MT − l̇_T  (l̇_T from a cubic spline of l_T over the trial),

then pennation, f_L, f_V and the passive force follow exactly as the muscle class computes them
for a rigid tendon (:func:`~histact.algorithms.muscle_force.rigid_tendon_forces` at the path
length ``l_MT − (l_T − l_s)`` and speed ``l̇_MT − l̇_T``). At a given tendon force this is the
fibre length of OpenSim's equilibrium (``Model.equilibrateMuscles``: fibre force along the
tendon = tendon force); the tests compare it with OpenSim 4.6 for the three classes.

Tendon force-length curves (``ε_T`` inverted), per class:

* ``Thelen2003Muscle``: exponential toe and linear part, ``Thelen2003Muscle::calcfse``
  (:class:`histact.muscle.parts.ThelenTendonForceLength`, with ``FmaxTendonStrain``);
* ``Millard2012EquilibriumMuscle``: ``TendonForceLengthCurve`` (two quintic Bezier corners and
  a line, ``SmoothSegmentedFunctionFactory::createTendonForceLengthCurve``; with its optional
  properties empty OpenSim uses stiffness 1.375/ε_0, toe force 2/3 and curviness 0.5);
* ``DeGrooteFregly2016Muscle``: ``f_T = c1·exp(k_T·(l̃_T − c2)) − c3`` with OpenSim's
  c1 = 0.2, c2 = 1, c3 = 0.2 (zero force at the slack length; De Groote et al. 2016 had 0.995
  and 0.25) and ``k_T = ln((1 + c3)/c1)/(1 + ε_0 − c2)``.

A muscle with ``ignore_tendon_compliance`` keeps its rigid tendon (its model says so); forces
at or below zero leave the tendon at its slack length.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from histact.algorithms.muscle_force import (
    RigidTendonForces,
    SmoothSegmentedCurve,
    _segmented_curve,
    corner_control_points,
    rigid_tendon_forces,
    scale_curviness,
)
from histact.errors import HistactError
from histact.model.model import Muscle, TendonForceLengthCurve

#: ``DeGrooteFregly2016Muscle``'s tendon constants (DeGrooteFregly2016Muscle.h).
DEGROOTE_TENDON = (0.200, 1.0, 0.200)


def tendon_force_length_parameters(curve: TendonForceLengthCurve) -> tuple[float, float, float]:
    """(stiffness at one normalized force, normalized force at the toe's end, curviness) in
    use: ``TendonForceLengthCurve::ensureCurveUpToDate`` takes the three optional properties
    when all are given, 1.375/ε_0, 2/3 and 0.5 when none is (some but not all: refused, as
    OpenSim refuses them)."""
    optional = (curve.stiffness_at_one_norm_force, curve.norm_force_at_toe_end, curve.curviness)
    if all(v is not None for v in optional):
        return float(optional[0]), float(optional[1]), float(optional[2])
    if all(v is None for v in optional):
        return 1.375 / curve.strain_at_one_norm_force, 2.0 / 3.0, 0.5
    raise ValueError(
        "TendonForceLengthCurve: stiffness_at_one_norm_force, norm_force_at_toe_end and "
        "curviness must all be set or all be empty (as OpenSim requires)"
    )


def _tendon_pieces(curve: TendonForceLengthCurve):
    """The two Bezier corners of ``createTendonForceLengthCurve`` and the toe's end."""
    k_iso, f_toe, curviness = tendon_force_length_parameters(curve)
    c = scale_curviness(curviness)
    x0, y0, dydx0 = 1.0, 0.0, 0.0
    x_iso, y_iso = 1.0 + curve.strain_at_one_norm_force, 1.0
    y_toe = f_toe
    x_toe = (y_toe - 1.0) / k_iso + x_iso
    # The toe's asymptote meets the x axis right of the origin (limits the 2nd derivative).
    x_foot, y_foot = 1.0 + (x_toe - 1.0) / 10.0, 0.0
    y_toe_mid = 0.5 * y_toe
    x_toe_mid = (y_toe_mid - y_iso) / k_iso + x_iso
    dydx_toe_mid = (y_toe_mid - y_foot) / (x_toe_mid - x_foot)
    x_ctrl = x_foot + 0.5 * (x_toe_mid - x_foot)
    y_ctrl = y_foot + dydx_toe_mid * (x_ctrl - x_foot)
    pieces = [
        corner_control_points(x0, y0, dydx0, x_ctrl, y_ctrl, dydx_toe_mid, c),
        corner_control_points(x_ctrl, y_ctrl, dydx_toe_mid, x_toe, y_toe, k_iso, c),
    ]
    return pieces, x_toe, y_toe, k_iso


def tendon_force_length_curve(curve: TendonForceLengthCurve) -> SmoothSegmentedCurve:
    """Millard2012's normalized tendon force against normalized tendon length l_T/l_s."""
    pieces, x_toe, y_toe, k_iso = _tendon_pieces(curve)
    return _segmented_curve(pieces, 1.0, x_toe, 0.0, y_toe, 0.0, k_iso)


def tendon_length_curve(curve: TendonForceLengthCurve) -> SmoothSegmentedCurve:
    """The inverse of :func:`tendon_force_length_curve`, normalized length against normalized
    force (≥ 0): the same Bezier corners with x and y exchanged, the line's slope 1/k."""
    pieces, x_toe, y_toe, k_iso = _tendon_pieces(curve)
    swapped = [(y, x) for x, y in pieces]
    return _segmented_curve(swapped, 0.0, y_toe, 1.0, x_toe, 0.0, 1.0 / k_iso)


def degroote_tendon_force(norm_length, strain_at_one_norm_force: float):
    """``DeGrooteFregly2016Muscle::calcTendonForceMultiplier``."""
    c1, c2, c3 = DEGROOTE_TENDON
    k = math.log((1.0 + c3) / c1) / (1.0 + strain_at_one_norm_force - c2)
    return c1 * np.exp(k * (np.asarray(norm_length, dtype=float) - c2)) - c3


def degroote_tendon_length(norm_force, strain_at_one_norm_force: float):
    """``DeGrooteFregly2016Muscle::calcTendonForceLengthInverseCurve`` (force ≥ 0)."""
    c1, c2, c3 = DEGROOTE_TENDON
    k = math.log((1.0 + c3) / c1) / (1.0 + strain_at_one_norm_force - c2)
    return np.log((np.maximum(np.asarray(norm_force, dtype=float), 0.0) + c3) / c1) / k + c2


def tendon_lengths(muscles: Sequence[Muscle], force, source=None) -> np.ndarray:
    """Each muscle's tendon length (m) carrying ``force`` (frames × muscles, N along the
    tendon), by its class's tendon curve (module docstring); the slack length for a muscle
    that ignores tendon compliance. A curve OpenSim would refuse raises
    :class:`~histact.errors.HistactError` naming ``source`` and the muscle."""
    from histact.muscle.parts import ThelenTendonForceLength

    force = np.asarray(force, dtype=float)
    out = np.empty(force.shape)
    millard_inverses: dict[TendonForceLengthCurve, SmoothSegmentedCurve] = {}
    for i, muscle in enumerate(muscles):
        slack, f0 = muscle.tendon_slack_length, muscle.max_isometric_force
        norm = np.maximum(force[:, i], 0.0) / f0
        if muscle.ignore_tendon_compliance:
            out[:, i] = slack
        elif muscle.kind == "Thelen2003Muscle":
            tendon = ThelenTendonForceLength(slack, f0, muscle.parameters.FmaxTendonStrain)
            out[:, i] = tendon.length(norm * f0)
        elif muscle.kind == "Millard2012EquilibriumMuscle":
            curve = muscle.parameters.tendon_force_length_curve
            if curve not in millard_inverses:
                try:
                    millard_inverses[curve] = tendon_length_curve(curve)
                except ValueError as error:
                    raise HistactError(source, f"{muscle.name}: {error}") from None
            out[:, i] = slack * millard_inverses[curve](norm)
        elif muscle.kind == "DeGrooteFregly2016Muscle":
            strain = muscle.parameters.tendon_strain_at_one_norm_force
            out[:, i] = slack * degroote_tendon_length(norm, strain)
        else:  # rigid_tendon_forces refuses the rest with its own message
            out[:, i] = slack
    return out


def elastic_tendon_forces(
    muscles: Sequence[Muscle],
    time,
    length,
    speed,
    force,
    *,
    pennation: str = "opensim",
    source: str | None = None,
) -> RigidTendonForces:
    """:func:`~histact.algorithms.muscle_force.rigid_tendon_forces`' states (same fields) of
    ``muscles`` whose tendons carry ``force`` (frames × muscles, N) along paths of ``length``
    and lengthening ``speed`` (frames × muscles) at ``time`` (frames,): the fibre is the path
    minus the stretched tendon (module docstring)."""
    muscles = tuple(muscles)
    time = np.asarray(time, dtype=float)
    length = np.asarray(length, dtype=float)
    slack = np.array([m.tendon_slack_length for m in muscles])
    stretch = tendon_lengths(muscles, force, source) - slack
    if time.size >= 2:
        stretch_rate = CubicSpline(time, stretch, axis=0)(time, 1)
    else:
        stretch_rate = np.zeros_like(stretch)
    return rigid_tendon_forces(
        muscles,
        length - stretch,
        np.asarray(speed, dtype=float) - stretch_rate,
        pennation=pennation,
        source=source,
    )


__all__ = [
    "DEGROOTE_TENDON",
    "degroote_tendon_force",
    "degroote_tendon_length",
    "elastic_tendon_forces",
    "tendon_force_length_curve",
    "tendon_force_length_parameters",
    "tendon_length_curve",
    "tendon_lengths",
]
