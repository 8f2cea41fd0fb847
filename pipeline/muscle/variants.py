"""The seeds' muscle models, assembled from named parts with their published parameters.

Each constructor returns a :class:`~histact.muscle.model.MuscleTendonUnit`. Published numbers
are module-level constants named after their table or equation; numbers the seed texts do not
print (curve shapes, fitted constants whose figures are missing) are keyword arguments whose
defaults are marked "assumed" in the docstrings and recorded with every result.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from histact.errors import HistactError
from histact.muscle.model import MuscleTendonUnit
from histact.muscle.parts import (
    AplysiaPassiveForceLength,
    CubicForceLength,
    DampedSeriesPart,
    DoubleExponentialInverseForceVelocity,
    ExponentialLinearSeriesElement,
    HillMashimaForceVelocity,
    KosterinaWorkHistory,
    LinearSeriesElement,
    McGowanForceDepression,
    QuadraticForceLength,
    QuadraticSeriesElement,
    QuarticForceLength,
    SigmoidForceFrequency,
    ThelenActivationDynamics,
    ThelenActiveForceLength,
    ThelenForceVelocity,
    ThelenPassiveForceLength,
    ThelenTendonForceLength,
    ThresholdActivationDynamics,
    VanIngenSchenauForceVelocity,
)

# ----------------------------------------------------------------------------------------------
# Thelen 2003 as OpenSim 4.6 defines Thelen2003Muscle
# ----------------------------------------------------------------------------------------------


def thelen2003(
    name: str,
    max_isometric_force: float,
    optimal_fiber_length: float,
    tendon_slack_length: float,
    pennation_angle: float = 0.0,
    *,
    max_contraction_velocity: float = 10.0,
    fmax_tendon_strain: float = 0.04,
    fmax_muscle_strain: float = 0.6,
    kshape_active: float = 0.45,
    kshape_passive: float = 5.0,
    af: float = 0.25,
    flen: float = 1.4,
    fv_linear_extrap_threshold: float = 0.95,
    activation_time_constant: float = 0.015,
    deactivation_time_constant: float = 0.050,
    minimum_activation: float = 0.01,
    activation_dynamics: bool = True,
    history: McGowanForceDepression | None = None,
) -> MuscleTendonUnit:
    """A muscle as OpenSim 4.6's ``Thelen2003Muscle`` (property names and defaults of 4.6).

    Without ``activation_dynamics`` the drive is the activation itself, floored at
    ``minimum_activation`` in the force-velocity inversion as OpenSim clamps it.
    """
    dynamics = None
    if activation_dynamics:
        dynamics = ThelenActivationDynamics(
            activation_time_constant, deactivation_time_constant, minimum_activation
        )
    return MuscleTendonUnit(
        name=name,
        max_isometric_force=max_isometric_force,
        optimal_fiber_length=optimal_fiber_length,
        active_force_length=ThelenActiveForceLength(optimal_fiber_length, kshape_active),
        force_velocity=ThelenForceVelocity(
            optimal_fiber_length, max_contraction_velocity, af, flen, fv_linear_extrap_threshold
        ),
        series_element=ThelenTendonForceLength(
            tendon_slack_length, max_isometric_force, fmax_tendon_strain
        ),
        passive_element=ThelenPassiveForceLength(
            optimal_fiber_length, kshape_passive, fmax_muscle_strain
        ),
        activation_dynamics=dynamics,
        history=history,
        pennation_angle_at_optimal=pennation_angle,
        activation_floor=minimum_activation,
        source="Thelen 2003 as OpenSim 4.6 Thelen2003Muscle (opensim-core Thelen2003Muscle.cpp)",
    )


def thelen2003_from_osim(
    muscle,
    *,
    activation_dynamics: bool = True,
    history: McGowanForceDepression | None = None,
) -> MuscleTendonUnit:
    """:func:`thelen2003` with the properties of a ``Thelen2003Muscle`` of an .osim model.

    ``muscle``: a :class:`histact.model.model.Muscle` from :func:`histact.model.osim.load_model`
    (F0, l_opt, l_ts, pennation, v_max and every ``Thelen2003Muscle`` property as the file
    gives them, OpenSim 4.6 defaults otherwise).
    """
    parameters = muscle.parameters
    if muscle.kind != "Thelen2003Muscle":
        raise HistactError(None, f"{muscle.name} is a {muscle.kind}, not a Thelen2003Muscle")
    if muscle.ignore_tendon_compliance or muscle.ignore_activation_dynamics:
        raise HistactError(
            None, f"{muscle.name}: ignore_tendon_compliance/ignore_activation_dynamics unsupported"
        )
    unit = thelen2003(
        muscle.name,
        muscle.max_isometric_force,
        muscle.optimal_fiber_length,
        muscle.tendon_slack_length,
        muscle.pennation_angle_at_optimal,
        max_contraction_velocity=muscle.max_contraction_velocity,
        fmax_tendon_strain=parameters.FmaxTendonStrain,
        fmax_muscle_strain=parameters.FmaxMuscleStrain,
        kshape_active=parameters.KshapeActive,
        kshape_passive=parameters.KshapePassive,
        af=parameters.Af,
        flen=parameters.Flen,
        fv_linear_extrap_threshold=parameters.fv_linear_extrap_threshold,
        activation_time_constant=parameters.activation_time_constant,
        deactivation_time_constant=parameters.deactivation_time_constant,
        minimum_activation=parameters.minimum_activation,
        activation_dynamics=activation_dynamics,
        history=history,
    )
    return dataclasses.replace(
        unit,
        maximum_pennation_angle=parameters.maximum_pennation_angle,
        source=f"{unit.source}; properties of {muscle.name} in the .osim model",
    )


def _shared(values, what: str):
    """One value when every muscle has the same (a scalar keeps the parts' scalar maths),
    else an array with one entry per muscle."""
    array = np.asarray(values, dtype=float)
    return float(array[0]) if np.all(array == array[0]) else array


def thelen2003_stack(
    muscles,
    *,
    history: McGowanForceDepression | KosterinaWorkHistory | None = None,
) -> MuscleTendonUnit:
    """The ``Thelen2003Muscle`` s of an .osim model as one unit whose parameters are arrays,
    one entry per muscle (in the given order), evaluated on frames × muscles arrays at once.

    Each muscle's properties as :func:`thelen2003_from_osim` takes them; curve-shape
    properties shared by every muscle (gait2354: all of them) stay scalars.
    """
    muscles = tuple(muscles)
    if not muscles:
        raise HistactError(None, "no muscles to stack")
    for muscle in muscles:
        if muscle.kind != "Thelen2003Muscle":
            raise HistactError(None, f"{muscle.name} is a {muscle.kind}, not a Thelen2003Muscle")
        if muscle.ignore_tendon_compliance or muscle.ignore_activation_dynamics:
            raise HistactError(
                None,
                f"{muscle.name}: ignore_tendon_compliance/ignore_activation_dynamics unsupported",
            )

    def column(attribute):
        return np.array([getattr(m, attribute) for m in muscles], dtype=float)

    def parameter(name):
        return _shared([getattr(m.parameters, name) for m in muscles], name)

    f0 = column("max_isometric_force")
    l_opt = column("optimal_fiber_length")
    for name in ("KshapePassive", "FmaxMuscleStrain", "Af", "Flen", "fv_linear_extrap_threshold"):
        if np.ndim(parameter(name)):
            raise HistactError(None, f"thelen2003_stack: {name} differs between the muscles")
    return MuscleTendonUnit(
        name="+".join(m.name for m in muscles) if len(muscles) <= 3 else f"{len(muscles)} muscles",
        max_isometric_force=f0,
        optimal_fiber_length=l_opt,
        active_force_length=ThelenActiveForceLength(l_opt, parameter("KshapeActive")),
        force_velocity=ThelenForceVelocity(
            l_opt,
            column("max_contraction_velocity"),
            parameter("Af"),
            parameter("Flen"),
            parameter("fv_linear_extrap_threshold"),
        ),
        series_element=ThelenTendonForceLength(
            column("tendon_slack_length"), f0, parameter("FmaxTendonStrain")
        ),
        passive_element=ThelenPassiveForceLength(
            l_opt, parameter("KshapePassive"), parameter("FmaxMuscleStrain")
        ),
        activation_dynamics=ThelenActivationDynamics(
            parameter("activation_time_constant"),
            parameter("deactivation_time_constant"),
            parameter("minimum_activation"),
        ),
        history=history,
        pennation_angle_at_optimal=column("pennation_angle_at_optimal"),
        maximum_pennation_angle=parameter("maximum_pennation_angle"),
        activation_floor=parameter("minimum_activation"),
        source="Thelen 2003 as OpenSim 4.6 Thelen2003Muscle (opensim-core Thelen2003Muscle.cpp); "
        f"properties of {len(muscles)} muscles of an .osim model, stacked",
    )


# ----------------------------------------------------------------------------------------------
# McGowan et al. 2010 (seed 000): the Herzog et al. 2000 cat soleus on the ergometer
# ----------------------------------------------------------------------------------------------

MCGOWAN_CAT_SOLEUS = {
    "optimal_fiber_length": 0.036,  # m, Methods 2.3.1
    "tendon_slack_length": 0.074,  # m, "including aponeurosis"
    "max_contraction_velocity": 3.3,  # optimal lengths per second
    "max_isometric_force": 22.4,  # N
}


def mcgowan2010_cat_soleus(history: McGowanForceDepression | None = None) -> MuscleTendonUnit:
    """The cat soleus of McGowan et al. 2010, Methods 2.3.1 (seed 000), fully active.

    The seed gives the four parameters above and "a standard two state Hill-type muscle model
    (Zajac 1989)"; its curves are not printed, so OpenSim's Thelen 2003 curves (4.6 defaults)
    stand in for them. Unpennated. ``history`` defaults to the seed's force depression.
    """
    p = MCGOWAN_CAT_SOLEUS
    unit = thelen2003(
        "cat_soleus_mcgowan2010",
        p["max_isometric_force"],
        p["optimal_fiber_length"],
        p["tendon_slack_length"],
        max_contraction_velocity=p["max_contraction_velocity"],
        activation_dynamics=False,
        history=McGowanForceDepression() if history is None else history,
    )
    return _with_source(
        unit,
        "McGowan, Neptune & Herzog 2010 (seed 000) Methods 2.3.1 cat soleus (l_opt 36 mm, "
        "l_ts 74 mm, v_max 3.3 l_opt/s, F_max 22.4 N) with OpenSim Thelen2003 curves; force "
        "depression Eqs. 1-6 (histact.plugins.mcgowan2010)",
    )


# ----------------------------------------------------------------------------------------------
# van Ingen Schenau et al. 1988 (seed 002): rat EDL, Table 1
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VanIngenSchenauMuscle:
    """One row of Table 1 of van Ingen Schenau et al. 1988 (seed 002)."""

    number: int
    max_isometric_force: float  # F_o, N
    optimal_length: float  # l_o, m (muscle-tendon complex length at the optimum)
    a_relative: float  # a/F_o
    series_stiffness: float  # k_s, N/m²
    printed_extension_percent: float  # "SE-extension at F_o", % of l_o, as printed


VAN_INGEN_SCHENAU_TABLE_1 = (
    VanIngenSchenauMuscle(1, 2.10, 59.5e-3, 0.12, 6.3e5, 3.1),
    VanIngenSchenauMuscle(2, 1.07, 43.7e-3, 0.20, 5.0e5, 3.3),
    VanIngenSchenauMuscle(3, 2.37, 41.3e-3, 0.31, 1.1e6, 3.1),
    VanIngenSchenauMuscle(4, 2.25, 46.7e-3, 0.15, 1.1e6, 3.0),
)
VAN_INGEN_SCHENAU_DAMPED = DampedSeriesPart(spring_constant=5.0e6, damping=200.0)  # Results
# Stated in the text beside Table 1: mean k_s 8.3·10⁵ N m⁻², mean l_o 4.78 cm, a/F_o 0.20 ± 0.08.
VAN_INGEN_SCHENAU_MEAN_STIFFNESS = 8.3e5
VAN_INGEN_SCHENAU_MEAN_OPTIMAL_LENGTH = 47.8e-3


def van_ingen_schenau_1988(
    muscle_number: int,
    *,
    damped: bool = False,
    fiber_fraction: float = 0.25,
    force_length_half_width: float = 0.5,
    max_shortening_velocity_per_l0: float = 1.4,
    eccentric_points: tuple[tuple[float, float], tuple[float, float]] = (
        (1.35, -0.003),
        (1.5, -0.006),
    ),
) -> MuscleTendonUnit:
    """Rat EDL number 1-4 of Table 1, van Ingen Schenau et al. 1988 (seed 002), fully active.

    Published: F_o, l_o, a/F_o, k_s (Table 1); the quadratic SE ``F = k_s Δl²`` (Eq. 1); the
    optional damped part k_d = 200 N s m⁻¹, k_v = 5·10⁶ N m⁻² (Results). Assumed (not printed):
    the CE's optimal length is ``fiber_fraction`` × l_o ("mean fibre length of approximately
    25 % of total muscle length", Methods); the second-order CE force-length falls to zero at
    ``force_length_half_width`` CE optimal lengths from the optimum; V_max is
    ``max_shortening_velocity_per_l0`` l_o/s (the text: 1.31 l_o/s is "slightly lower than the
    maximal velocity of shortening"); the two eccentric force-velocity points are (f, v in m/s,
    shortening positive). The SE slack length is set so that the isometric fully active unit
    is at its optimum when l_OI = l_o (the paper recalculates the CE force-length for the same
    reason when the damped part is added).
    """
    rows = {row.number: row for row in VAN_INGEN_SCHENAU_TABLE_1}
    if muscle_number not in rows:
        raise HistactError(
            None, f"van Ingen Schenau 1988 Table 1 has muscles 1-4, not {muscle_number}"
        )
    row = rows[muscle_number]
    ce_optimal = fiber_fraction * row.optimal_length
    damped_part = VAN_INGEN_SCHENAU_DAMPED if damped else None
    extension_at_f0 = math.sqrt(row.max_isometric_force / row.series_stiffness)
    if damped_part is not None:
        extension_at_f0 += math.sqrt(row.max_isometric_force / damped_part.spring_constant)
    slack = row.optimal_length - ce_optimal - extension_at_f0
    return MuscleTendonUnit(
        name=f"rat_edl_{muscle_number}_vis1988" + ("_damped" if damped else ""),
        max_isometric_force=row.max_isometric_force,
        optimal_fiber_length=ce_optimal,
        active_force_length=QuadraticForceLength(ce_optimal, force_length_half_width * ce_optimal),
        force_velocity=VanIngenSchenauForceVelocity(
            row.a_relative,
            max_shortening_velocity_per_l0 * row.optimal_length,
            eccentric_points,
        ),
        series_element=QuadraticSeriesElement(row.series_stiffness, slack),
        damped_series=damped_part,
        source=(
            f"van Ingen Schenau et al. 1988 (seed 002) Table 1 muscle {muscle_number}: "
            f"F_o {row.max_isometric_force} N, l_o {row.optimal_length * 1e3} mm, "
            f"a/F_o {row.a_relative}, k_s {row.series_stiffness:.2g} N/m²; Eq. 1"
            + ("; damped SE k_d 200 N s/m, k_v 5e6 N/m²" if damped else "")
        ),
    )


# ----------------------------------------------------------------------------------------------
# Sandercock & Heckman 1997 (seed 003): cat soleus, Hill + Mashima, linear or exp-linear SE
# ----------------------------------------------------------------------------------------------

SANDERCOCK_SE_STIFFNESS_PER_MM = 0.6  # k normalised by P_o, per mm (Fig. 6; range 0.4-0.7)
SANDERCOCK_TRANSITION_FORCES = (0.5, 1.0)  # f_el / P_o of the two exponential-linear SEs (Fig. 6)
SANDERCOCK_MAX_SHORTENING_VELOCITY = 0.180  # m/s, "approximately 180 mm/s" (Discussion)


def sandercock_heckman_1997(
    series: str = "linear",
    *,
    transition_force_fraction: float = 0.5,
    max_isometric_force: float = 20.0,
    optimal_length: float = 0.060,
    width: float = 0.020,
    a_relative: float = 0.25,
    c_relative: float = -0.5,
    d: float | None = None,
    toe_stiffness_ratio: float = 0.1,
    activation_floor: float = 0.01,
) -> MuscleTendonUnit:
    """Cat soleus Hill model of Sandercock & Heckman 1997 (seed 003), activation as input.

    Published in the text: the structure (CE in series with SE, Fig. 1; no parallel element,
    passive force subtracted); Hill's Eq. 1 with Mashima's Eq. 2 for F > P_o; activation
    scaling the force axis only (Eqs. 4-6, V_max unchanged); a fourth-order LT polynomial
    scaled by width (Eq. 3); a linear SE with k = 0.6 P_o/mm or an exponential-linear SE with
    f_el = 0.5 or 1.0 P_o (Eq. 7, Fig. 6); V_max ≈ 180 mm/s. Assumed (the fitted constants are
    in Figs. 2-3, not in the text): P_o = 20 N (ventral-root forces of 5-10 N were "25-50 % of
    the tetanic force generated by stimulation of the entire soleus"), a_o/P_o = 0.25,
    c_o/P_o = -0.5 (eccentric asymptote 1.5 P_o), L_o = 60 mm, W = 20 mm, the idealised
    quartic (1 - u²)², and the exponential toe's zero-force stiffness 0.1 k. ``d=None`` makes
    the Mashima branch's slope at v = 0 equal to Hill's, ``d_o = b_o (1 + c_o/P_o)/(1 +
    a_o/P_o)`` (18 mm/s): a smooth curve through P_o, which inverse activation needs, since a
    kink there puts a kink into A(t) wherever the fibre velocity changes sign.
    The LT is evaluated at the CE length; the SE has zero slack ("muscle length was assumed
    to be the sum of the length of the fiber and the SE"). ``activation_floor``: the CE's
    force-velocity inversion divides by max(A, floor) (as OpenSim clamps activation at 0.01):
    without it the unit's stiffness grows as 1/A and no integrator holds the CE at A → 0;
    the regularised unit rests at the isometric force floor·g·P_o.
    """
    stiffness = SANDERCOCK_SE_STIFFNESS_PER_MM * max_isometric_force / 1e-3
    if d is None:
        b = a_relative * SANDERCOCK_MAX_SHORTENING_VELOCITY
        d = b * (1.0 + c_relative) / (1.0 + a_relative)
    if series == "linear":
        element = LinearSeriesElement(stiffness, 0.0)
    elif series == "exponential_linear":
        element = ExponentialLinearSeriesElement(
            transition_force_fraction * max_isometric_force, stiffness, 0.0, toe_stiffness_ratio
        )
    else:
        raise HistactError(None, f"series must be 'linear' or 'exponential_linear', not {series!r}")
    label = series if series == "linear" else f"{series}_fel{transition_force_fraction:g}"
    return MuscleTendonUnit(
        name=f"cat_soleus_sh1997_{label}",
        max_isometric_force=max_isometric_force,
        optimal_fiber_length=optimal_length,
        active_force_length=QuarticForceLength(optimal_length, width),
        force_velocity=HillMashimaForceVelocity(
            a_relative, SANDERCOCK_MAX_SHORTENING_VELOCITY, c_relative, d
        ),
        series_element=element,
        activation_floor=activation_floor,
        source=(
            "Sandercock & Heckman 1997 (seed 003) Eqs. 1-7: Hill + Mashima, force-axis "
            f"activation, quartic LT scaled by width, {label} SE (k = 0.6 P_o/mm)"
        ),
    )


# ----------------------------------------------------------------------------------------------
# Aplysia I1/I3 (seed 004): Table 1 and Eqs. 34-38
# ----------------------------------------------------------------------------------------------

APLYSIA_TABLE_1 = {
    "time_constant": 0.60,  # τ, s
    "beta": 0.15,
    "threshold": 0.74,  # a_0
    "gain": 3.82,  # g
    "series_slack_length": 0.0,  # L_st, mm
    "max_isometric_force": 1.61,  # F_mto, N
    "optimal_length": 18.03e-3,  # L_mto, m
    "rest_length": 16.02e-3,  # L_0, m
    "series_stiffness": 11.95,  # K_t, F_mto per L_mto
}


def aplysia_i1i3() -> MuscleTendonUnit:
    """The Aplysia I1/I3 Hill-type model (seed 004), driven by stimulation frequency (Hz).

    Table 1 (τ, β, a_0, g, L_st, F_mto, L_mto, K_t); passive Eq. 34, active LT of the CE
    Eq. 36, inverse force-velocity Eq. 37, force-frequency Eq. 38, activation Eqs. 30-31, SEE
    Eq. 6 (linear, slack 0). ``activation_floor`` 0.01 keeps the FV division finite when the
    thresholded activation is 0 (the paper's Simulink model does not say what it did there).
    """
    p = APLYSIA_TABLE_1
    f0 = p["max_isometric_force"]
    l_opt = p["optimal_length"]
    return MuscleTendonUnit(
        name="aplysia_i1i3",
        max_isometric_force=f0,
        optimal_fiber_length=l_opt,
        active_force_length=CubicForceLength(l_opt),
        force_velocity=DoubleExponentialInverseForceVelocity(l_opt),
        series_element=LinearSeriesElement(p["series_stiffness"] * f0 / l_opt, 0.0),
        passive_element=AplysiaPassiveForceLength(l_opt),
        activation_dynamics=ThresholdActivationDynamics(
            p["time_constant"], p["beta"], p["threshold"], p["gain"]
        ),
        stimulation=SigmoidForceFrequency(),
        activation_floor=0.01,
        source="Aplysia I1/I3 model (seed 004): Table 1; Eqs. 6, 30-31, 34, 36, 37, 38",
    )


def _with_source(unit: MuscleTendonUnit, source: str) -> MuscleTendonUnit:
    return dataclasses.replace(unit, source=source)
