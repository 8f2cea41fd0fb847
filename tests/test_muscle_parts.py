"""The named parts: published values, inverses and continuity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from histact.muscle.parts import (
    AplysiaPassiveForceLength,
    CubicForceLength,
    DampedSeriesPart,
    DoubleExponentialInverseForceVelocity,
    ExponentialLinearSeriesElement,
    HillMashimaForceVelocity,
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
from histact.muscle.variants import (
    APLYSIA_TABLE_1,
    VAN_INGEN_SCHENAU_TABLE_1,
    aplysia_i1i3,
    mcgowan2010_cat_soleus,
    sandercock_heckman_1997,
    thelen2003_from_osim,
    van_ingen_schenau_1988,
)

FORCE_VELOCITY_PARTS = [
    ThelenForceVelocity(0.1),
    HillMashimaForceVelocity(0.25, 0.18, -0.5, 0.018),
    VanIngenSchenauForceVelocity(0.2, 0.06, ((1.35, -0.003), (1.5, -0.006))),
    VanIngenSchenauForceVelocity(0.2, 0.06, ((1.1, -0.003), (1.15, -0.006))),  # convex fit
    DoubleExponentialInverseForceVelocity(0.018),
]


@pytest.mark.parametrize("part", FORCE_VELOCITY_PARTS, ids=lambda p: type(p).__name__)
@pytest.mark.parametrize("activation", [0.05, 0.5, 1.0])
def test_force_velocity_multiplier_inverts_velocity(part, activation):
    multiplier = np.linspace(-0.3, 1.9, 441)
    if isinstance(part, DoubleExponentialInverseForceVelocity):
        multiplier = np.linspace(0.0, 1.9, 381)
    velocity = part.velocity(multiplier, activation)
    assert np.all(np.diff(velocity) > 0.0)  # more force, more lengthening: monotonic
    assert part.multiplier(velocity, activation) == pytest.approx(multiplier, abs=1e-9)


@pytest.mark.parametrize("part", FORCE_VELOCITY_PARTS[:4], ids=lambda p: type(p).__name__)
def test_isometric_point_and_continuity(part):
    assert part.velocity(1.0, 1.0) == pytest.approx(0.0, abs=1e-15)
    fine = np.linspace(-0.2, 1.8, 200001)
    jumps = np.abs(np.diff(part.velocity(fine, 0.7)))
    assert jumps.max() < 1e-3 * np.ptp(part.velocity(fine, 0.7))


def test_thelen_force_velocity_published_points():
    part = ThelenForceVelocity(0.1, max_contraction_velocity=10.0)
    # Concentric asymptote: f_v = 0 at -(0.25 + 0.75 a) v_max l_opt.
    assert part.velocity(0.0, 1.0) == pytest.approx(-1.0)
    assert part.velocity(0.0, 0.2) == pytest.approx(-0.4)
    # Eccentric: f_v -> F_len = 1.4 as velocity grows (up to the extrapolation threshold).
    assert part.multiplier(0.05, 1.0) < 1.4 * 0.95


def test_hill_mashima_published_shape():
    part = HillMashimaForceVelocity(0.25, 0.18, -0.5, 0.018)
    assert part.b == pytest.approx(0.045)
    assert -part.velocity(0.0) == pytest.approx(0.18)  # V_max at zero force (Hill, Eq. 1)
    # Hill's equation itself: (F + a)(V + b) = (P_o + a) b, normalised.
    f = np.linspace(0.0, 1.0, 11)
    v = -part.velocity(f)
    assert (f + 0.25) * (v + part.b) == pytest.approx((1.0 + 0.25) * part.b)
    # Mashima branch: (2 - f + c)(d - V) = (1 + c) d, asymptote 2 + c = 1.5.
    f = np.linspace(1.0, 1.45, 10)
    v = -part.velocity(f)
    assert (2.0 - f - 0.5) * (part.d - v) == pytest.approx(0.5 * part.d)


def test_van_ingen_schenau_eccentric_fit_passes_through_its_points():
    points = ((1.35, -0.003), (1.5, -0.006))
    part = VanIngenSchenauForceVelocity(0.12, 0.08, points)
    for f, v in points:
        assert -part.velocity(f) == pytest.approx(v, abs=1e-15)
    a0, a1, a2 = part.eccentric_coefficients
    assert a0 + a1 + a2 == pytest.approx(0.0, abs=1e-15)  # through (F_o, 0)
    assert -part.velocity(0.0) == pytest.approx(0.08)


def test_double_exponential_inverse_force_velocity_eq37():
    part = DoubleExponentialInverseForceVelocity(1.0)
    # ṽ = -0.84 exp(6.37 (FV - 1.69)) + 1.36 exp(-5.07 FV)
    assert part.normalized_shortening(0.0) == pytest.approx(-0.84 * math.exp(-6.37 * 1.69) + 1.36)
    assert part.normalized_shortening(1.0) == pytest.approx(
        -0.84 * math.exp(6.37 * -0.69) + 1.36 * math.exp(-5.07)
    )
    assert abs(part.normalized_shortening(1.0)) < 0.002  # the fit passes close to (1, 0)


@pytest.mark.parametrize(
    "element",
    [
        ThelenTendonForceLength(0.2, 1000.0, 0.04),
        ThelenTendonForceLength(0.2, 1000.0, 0.033),
        QuadraticSeriesElement(6.3e5, 0.04),
        LinearSeriesElement(12000.0, 0.01),
        ExponentialLinearSeriesElement(10.0, 12000.0, 0.0, 0.1),
        ExponentialLinearSeriesElement(20.0, 12000.0, 0.0, 0.1),
    ],
    ids=lambda e: type(e).__name__,
)
def test_series_element_length_inverts_force(element):
    force = np.linspace(0.0, 1500.0 if isinstance(element, ThelenTendonForceLength) else 30.0, 301)
    assert element.force(element.length(force)) == pytest.approx(force, abs=1e-9)


def test_thelen_tendon_and_passive_reference_points():
    tendon = ThelenTendonForceLength(0.2, 1000.0, 0.04)
    assert tendon.force(0.2 * 1.04) == pytest.approx(1000.0)  # F_0 at FmaxTendonStrain
    assert tendon.force(0.2 * (1.0 + tendon.toe_strain)) == pytest.approx(330.0)  # F_toe
    assert tendon.toe_strain == pytest.approx(0.609 * 0.04, rel=1e-3)  # Thelen's rounded 0.609
    passive = ThelenPassiveForceLength(0.1)
    assert passive.value(0.1 * 1.6) == pytest.approx(1.0)  # 1 at 1 + FmaxMuscleStrain
    assert passive.value(0.1) == 0.0
    active = ThelenActiveForceLength(0.1)
    assert active.value(0.1) == 1.0
    assert active.value(0.1 * 1.5) == pytest.approx(math.exp(-0.25 / 0.45))


def test_exponential_linear_series_element_is_smooth_at_the_transition():
    element = ExponentialLinearSeriesElement(10.0, 12000.0, 0.0, 0.1)
    x = element.transition_extension
    h = 1e-9
    assert element.force(x) == pytest.approx(10.0)
    below = (element.force(x) - element.force(x - h)) / h
    above = (element.force(x + h) - element.force(x)) / h
    assert below == pytest.approx(12000.0, rel=1e-4)
    assert above == pytest.approx(12000.0, rel=1e-6)
    assert (element.force(h) - element.force(0.0)) / h == pytest.approx(1200.0, rel=1e-3)


def test_damped_series_part_statics():
    part = DampedSeriesPart()
    assert (part.spring_constant, part.damping) == (5.0e6, 200.0)
    extension = part.static_extension(2.0)
    assert part.extension_rate(2.0, extension) == pytest.approx(0.0, abs=1e-12)
    assert part.extension_rate(2.0, 0.0) == pytest.approx(2.0 / 200.0)


def test_force_length_parts_published_values():
    assert QuadraticForceLength(0.012, 0.006).value([0.012, 0.015, 0.018]) == pytest.approx(
        [1.0, 0.75, 0.0]
    )
    quartic = QuarticForceLength(0.06, 0.02)
    assert quartic.value([0.06, 0.07, 0.08, 0.09]) == pytest.approx([1.0, 0.5625, 0.0, 0.0])
    cubic = CubicForceLength(1.0)
    assert cubic.value(1.0) == pytest.approx(5.44 - 21.15 + 25.16 - 8.49)  # Eq. 36 at l̃_m = 1
    passive = AplysiaPassiveForceLength(1.0)
    assert passive.value(0.86) == 0.0
    assert passive.value(1.0) == pytest.approx(-1.89 + 1.70 * math.exp(0.75 - 0.55))


def test_thelen_activation_dynamics_and_its_inverse():
    dynamics = ThelenActivationDynamics()
    a = np.array([0.01, 0.2, 0.6, 0.9])
    u = np.array([1.0, 0.0, 0.7, 0.1])
    rate = dynamics.derivative(a, u)
    assert rate[0] == pytest.approx((1.0 - 0.01) / (0.015 * (0.5 + 1.5 * 0.01)))
    assert rate[1] == pytest.approx((0.0 - 0.2) * (0.5 + 1.5 * 0.2) / 0.05)
    assert dynamics.excitation(a, rate) == pytest.approx(u)


def test_threshold_activation_dynamics_time_constants_and_inverse():
    dynamics = ThresholdActivationDynamics()
    # Linearised about a' the time constant is τ/(β + (1 - β) u): τ at u = 1, τ/β at u = 0.
    assert -1.0 / (
        (dynamics.derivative(0.5 + 1e-6, 1.0) - dynamics.derivative(0.5, 1.0)) / 1e-6
    ) == (pytest.approx(0.60))
    assert -1.0 / (
        (dynamics.derivative(0.5 + 1e-6, 0.0) - dynamics.derivative(0.5, 0.0)) / 1e-6
    ) == (pytest.approx(4.0))
    assert dynamics.activation([0.74, 0.8, 1.0]) == pytest.approx([0.0, 3.82 * 0.06, 3.82 * 0.26])
    prior = np.array([0.8, 0.9, 0.95])
    drive = np.array([0.3, 0.9, 0.5])
    rate = dynamics.derivative(prior, drive)
    assert dynamics.excitation(prior, rate) == pytest.approx(drive)


def test_sigmoid_force_frequency_eq38_and_inverse():
    curve = SigmoidForceFrequency()
    f = np.array([2.0, 8.33, 20.0, 26.0, 38.0])
    expected = 1.55 / (1.55 + 7.90 * np.exp(-0.33 * (f - 8.33)))
    assert curve.drive(f) == pytest.approx(expected)
    assert curve.drive(0.0) == 0.0  # no stimulation, no drive
    assert curve.frequency(curve.drive(f)) == pytest.approx(f)


def test_mcgowan_part_defaults_and_validation():
    part = McGowanForceDepression()
    assert (part.c_fd, part.work_on) == (9.43, "mtu")
    # Scaled to another muscle's size: c·36 mm/l_opt; the cat soleus itself keeps c = 9.43.
    assert McGowanForceDepression.scaled_to(0.036).c_fd == pytest.approx(9.43)
    assert McGowanForceDepression.scaled_to(0.108).c_fd == pytest.approx(9.43 / 3.0)
    assert McGowanForceDepression.scaled_to(0.1, tau_transient=0.1).tau_transient == 0.1
    with pytest.raises(ValueError, match="work_on"):
        McGowanForceDepression(work_on="tendon")


def test_thelen_unit_from_the_default_model_carries_the_file_properties():
    from histact.model.osim import load_model
    from histact.resources import MODELS_DIR

    muscle = {m.name: m for m in load_model(MODELS_DIR / "default.osim").muscles}["rect_fem_r"]
    unit = thelen2003_from_osim(muscle)
    # configs/models/default.osim, rect_fem_r (gait2354's values, not OpenSim's defaults)
    assert (unit.max_isometric_force, unit.optimal_fiber_length) == (1169.0, 0.114)
    assert unit.series_element.slack_length == 0.31
    assert unit.series_element.fmax_tendon_strain == 0.033
    assert unit.pennation_angle_at_optimal == pytest.approx(0.08726646)
    assert unit.active_force_length.kshape_active == 0.5
    assert unit.passive_element.kshape_passive == 4.0
    assert (unit.force_velocity.af, unit.force_velocity.flen) == (0.3, 1.8)
    dynamics = unit.activation_dynamics
    assert (dynamics.activation_time_constant, dynamics.deactivation_time_constant) == (0.01, 0.04)
    assert thelen2003_from_osim(muscle, activation_dynamics=False).activation_dynamics is None


def test_variants_carry_the_published_tables():
    aplysia = aplysia_i1i3()
    assert aplysia.max_isometric_force == APLYSIA_TABLE_1["max_isometric_force"] == 1.61
    assert aplysia.optimal_fiber_length == pytest.approx(18.03e-3)
    k = aplysia.series_element.stiffness
    assert k * aplysia.optimal_fiber_length / aplysia.max_isometric_force == pytest.approx(11.95)
    dynamics = aplysia.activation_dynamics
    assert (dynamics.time_constant, dynamics.beta, dynamics.threshold, dynamics.gain) == (
        0.60,
        0.15,
        0.74,
        3.82,
    )
    for row in VAN_INGEN_SCHENAU_TABLE_1:
        unit = van_ingen_schenau_1988(row.number)
        assert unit.max_isometric_force == row.max_isometric_force
        assert unit.series_element.stiffness == row.series_stiffness
        assert unit.force_velocity.a_relative == row.a_relative
        # The fully active isometric optimum sits at l_OI = l_o, with or without damping.
        for damped in (False, True):
            unit = van_ingen_schenau_1988(row.number, damped=damped)
            fiber, _, force = unit.static_equilibrium(row.optimal_length, 1.0)
            assert force == pytest.approx(row.max_isometric_force, rel=1e-9)
            assert fiber == pytest.approx(unit.optimal_fiber_length, rel=1e-6)
    soleus = mcgowan2010_cat_soleus()
    assert soleus.optimal_fiber_length == 0.036 and soleus.max_isometric_force == 22.4
    assert soleus.series_element.slack_length == 0.074
    assert soleus.force_velocity.max_contraction_velocity == 3.3
    sandercock = sandercock_heckman_1997()
    assert sandercock.series_element.stiffness == pytest.approx(0.6 * 20.0 / 1e-3)
    assert sandercock.force_velocity.d == pytest.approx(0.018)  # equal slopes at v = 0
    record = aplysia.describe()
    assert record["activation_dynamics"]["gain"] == 3.82
    assert record["force_velocity"]["part"] == "DoubleExponentialInverseForceVelocity"
