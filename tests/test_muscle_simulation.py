"""Forward simulation (RK4 and solve_ivp), the history modifier in it, and inverse activation."""

from __future__ import annotations

import numpy as np
import pytest

from histact.errors import HistactError
from histact.muscle import (
    aplysia_i1i3,
    inverse_activation,
    mcgowan2010_cat_soleus,
    sandercock_heckman_1997,
    simulate,
    thelen2003,
    van_ingen_schenau_1988,
)
from histact.muscle.parts import KosterinaWorkHistory, McGowanForceDepression
from histact.muscle.variants import APLYSIA_TABLE_1


def smooth_inputs(duration=0.4, step=1e-3):
    time = np.arange(round(duration / step) + 1) * step
    length = 0.29 + 0.01 * np.cos(2 * np.pi * time / duration)
    excitation = 0.5 + 0.4 * np.sin(4 * np.pi * time / duration)
    return time, length, excitation


def test_rk4_is_fourth_order_and_agrees_with_solve_ivp():
    unit = thelen2003("m", 1000.0, 0.10, 0.20, 0.3, activation_dynamics=False)
    errors = []
    for step in (2e-3, 1e-3, 5e-4):
        time, length, activation = smooth_inputs(step=step)
        common = {"length_interpolation": "cubic", "drive_interpolation": "cubic"}
        rk4 = simulate(unit, time, length, activation, **common)
        adaptive = simulate(
            unit, time, length, activation, method="solve_ivp", rtol=1e-12, atol=1e-15, **common
        )
        errors.append(np.max(np.abs(rk4.fiber_length - adaptive.fiber_length)))
    # Halving the step divides RK4's error by 2⁴ = 16 once the step resolves the CE-tendon
    # time constant (here from about 1 ms down; coarser steps converge faster than that).
    assert errors[0] / errors[1] > 16.0
    assert errors[1] / errors[2] == pytest.approx(16.0, rel=0.3)
    assert errors[1] < 2e-7
    assert adaptive.series_force.max() > 300.0


def test_activation_dynamics_rk4_and_solve_ivp_agree():
    unit = thelen2003("m", 1000.0, 0.10, 0.20, 0.3)
    time, length, excitation = smooth_inputs()
    common = {
        "length_interpolation": "cubic",
        "drive_interpolation": "cubic",
        "initial_activation_state": 0.5,
    }
    rk4 = simulate(unit, time, length, excitation, **common)
    adaptive = simulate(unit, time, length, excitation, method="solve_ivp", rtol=1e-11, **common)
    assert np.max(np.abs(rk4.activation - adaptive.activation)) < 1e-5
    assert np.max(np.abs(rk4.series_force - adaptive.series_force)) < 5e-2  # of ~480 N
    assert rk4.activation_state is not None and np.ptp(rk4.activation) > 0.5


def test_trials_in_one_batch_equal_separate_runs():
    unit = van_ingen_schenau_1988(2)
    time = np.arange(301) * 1e-3
    l0 = 43.7e-3
    lengths = np.column_stack(
        [
            np.interp(time, [0, 0.1, 0.2, 0.3], [l0, l0 + 5e-4, l0 - 5e-4, l0 - 5e-4]),
            np.interp(time, [0, 0.1, 0.3], [l0, l0, l0 - 1e-3]),
        ]
    )
    batch = simulate(unit, time, lengths, 1.0)
    assert batch.mtu_force.shape == (301, 2)
    for column in range(2):
        alone = simulate(unit, time, lengths[:, column], 1.0)
        assert alone.mtu_force.shape == (301,)
        assert alone.mtu_force == pytest.approx(batch.mtu_force[:, column], abs=1e-12)


def test_isometric_start_stays_at_equilibrium():
    unit = mcgowan2010_cat_soleus(history=None).with_history(None)
    time = np.arange(201) * 1e-3
    result = simulate(unit, time, 0.11, 1.0)
    assert np.ptp(result.mtu_force) < 1e-9
    assert np.max(np.abs(result.fiber_velocity)) < 1e-9


def test_history_modifier_rk4_and_solve_ivp_agree_and_deplete_force():
    unit = mcgowan2010_cat_soleus()
    time = np.arange(401) * 1e-3
    final = 0.109
    length = np.interp(time, [0, 0.05, 0.25, 0.4], [final + 0.008, final + 0.008, final, final])
    rk4 = simulate(unit, time, length, 1.0)
    adaptive = simulate(unit, time, length, 1.0, method="solve_ivp")
    without = simulate(unit.with_history(None), time, length, 1.0)
    assert np.max(np.abs(rk4.mtu_force - adaptive.mtu_force)) < 1e-3
    assert np.max(np.abs(rk4.static_depression - adaptive.static_depression)) < 1e-4
    assert without.static_depression is None
    # Eq. 1: the static depression is c·W_net, and the force is lower than without history.
    assert rk4.static_depression == pytest.approx(9.43 * np.maximum(rk4.net_work, 0.0))
    assert rk4.net_work[-1] > 0.05
    assert without.mtu_force[-1] - rk4.mtu_force[-1] > 0.5


def test_net_work_resets_when_the_muscle_is_inactive():
    unit = mcgowan2010_cat_soleus(McGowanForceDepression(activation_threshold=0.05))
    time = np.arange(501) * 1e-3
    length = np.interp(time, [0, 0.2, 0.5], [0.117, 0.109, 0.109])
    activation = np.where(time < 0.3, 1.0, 0.02)
    result = simulate(unit, time, length, activation, drive_interpolation="hold")
    assert result.net_work[299] > 0.0
    assert np.all(result.net_work[301:] == 0.0)
    assert np.all(result.static_depression[301:] == 0.0)


def test_inverse_activation_round_trip_thelen_with_excitation():
    unit = thelen2003("m", 1000.0, 0.10, 0.20, 0.2)
    time, length, excitation = smooth_inputs(step=1e-3)
    forward = simulate(
        unit,
        time,
        length,
        excitation,
        length_interpolation="cubic",
        drive_interpolation="cubic",
        method="solve_ivp",
        rtol=1e-11,
        initial_activation_state=0.5,
    )
    inverse = inverse_activation(unit, time, length, forward.series_force)
    interior = slice(5, -5)  # the spline derivative is least accurate at the ends
    assert inverse.fiber_length == pytest.approx(forward.fiber_length, abs=1e-12)
    activation_error = np.abs(inverse.activation - forward.activation)[interior]
    excitation_error = np.abs(inverse.excitation - excitation)[interior]
    # Exact but for the spline derivative, which loses accuracy only around the instants where
    # the excitation crosses the activation (the time constant switches there, Thelen Eq. 1).
    assert np.median(activation_error) < 1e-7 and activation_error.max() < 1e-3
    assert np.median(excitation_error) < 1e-5 and excitation_error.max() < 0.05


def test_inverse_activation_recovers_the_aplysia_stimulation_frequency():
    unit = aplysia_i1i3()
    time = np.arange(6001) * 1e-3
    stimulation = np.where(time < 1.0, 14.0, 20.0)
    length = APLYSIA_TABLE_1["rest_length"]
    forward = simulate(
        unit,
        time,
        length,
        stimulation,
        method="solve_ivp",
        drive_interpolation="hold",
        initial_activation_state=unit.activation_dynamics.steady_state(
            unit.stimulation.drive(14.0)
        ),
    )
    inverse = inverse_activation(unit, time, np.full(time.size, length), forward.mtu_force)
    late = time > 2.0
    assert inverse.activation[late] == pytest.approx(forward.activation[late], abs=1e-6)
    assert inverse.stimulation_frequency[late] == pytest.approx(20.0, abs=0.05)


def test_sandercock_plain_rk4_is_limited_by_stiffness_and_substeps_fix_it():
    unit = sandercock_heckman_1997("linear")
    time = np.arange(301) * 1e-3
    length = np.full(time.size, unit.active_force_length.optimal_length)
    activation = np.where(
        time < 0.1, 0.01, 0.01 + 0.3 * (1 - np.cos(np.pi * np.clip((time - 0.1) / 0.2, 0, 1))) / 2
    )
    reference = simulate(
        unit,
        time,
        length,
        activation,
        drive_interpolation="cubic",
        method="solve_ivp",
        rtol=1e-11,
        atol=1e-14,
    )
    plain = simulate(unit, time, length, activation, drive_interpolation="cubic")
    fine = simulate(unit, time, length, activation, drive_interpolation="cubic", max_substeps=64)
    p0 = unit.max_isometric_force
    error_plain = np.max(np.abs(plain.mtu_force - reference.mtu_force)) / p0
    error_fine = np.max(np.abs(fine.mtu_force - reference.mtu_force)) / p0
    assert error_fine < 1e-7
    assert error_fine < error_plain


def test_damped_series_part_has_its_own_state():
    unit = van_ingen_schenau_1988(1, damped=True)
    assert unit.state_names == ("fiber_length", "damped_extension")
    time = np.arange(201) * 1e-3
    l0 = 59.5e-3
    length = np.interp(time, [0, 0.05, 0.15, 0.2], [l0, l0, l0 + 6e-4, l0 + 6e-4])
    result = simulate(unit, time, length, 1.0)
    # The dashpot: the damped part lags the static extension √(F/k_v) while stretched.
    static = np.sqrt(result.series_force / 5.0e6)
    assert result.damped_extension[100] < static[100]
    assert result.damped_extension[0] == pytest.approx(static[0])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "euler"}, "method"),
        ({"length_interpolation": "quadratic"}, "interpolation"),
    ],
)
def test_bad_options_raise_histact_errors(kwargs, message):
    unit = van_ingen_schenau_1988(1)
    time = np.arange(11) * 1e-3
    with pytest.raises(HistactError, match=message):
        simulate(unit, time, 59.5e-3, 1.0, **kwargs)


def test_bad_inputs_raise_histact_errors():
    unit = van_ingen_schenau_1988(1)
    time = np.arange(11) * 1e-3
    with pytest.raises(HistactError, match="shape"):
        simulate(unit, time, np.full(5, 59.5e-3), 1.0)
    with pytest.raises(HistactError, match="non-finite"):
        simulate(unit, time, np.full(11, np.nan), 1.0)
    with pytest.raises(HistactError, match="uniform"):
        simulate(unit, np.r_[0.0, 0.001, 0.003], 59.5e-3, 1.0)
    with pytest.raises(HistactError, match="increasing"):
        simulate(unit, np.zeros(3), 59.5e-3, 1.0)
    with pytest.raises(HistactError, match="trials"):
        simulate(unit, time, np.full((11, 2), 59.5e-3), np.ones((11, 3)))
    with pytest.raises(HistactError, match="damped"):
        inverse_activation(
            van_ingen_schenau_1988(1, damped=True), time, np.full(11, 0.06), np.ones(11)
        )
    with pytest.raises(HistactError, match="compensation"):
        inverse_activation(
            mcgowan2010_cat_soleus(), time, np.full(11, 0.11), np.ones(11), compensation=1.5
        )
    with pytest.raises(HistactError, match="KosterinaWorkHistory"):
        simulate(mcgowan2010_cat_soleus().with_history(KosterinaWorkHistory()), time, 0.11, 1.0)
    with pytest.raises(HistactError, match="muscles 1-4"):
        van_ingen_schenau_1988(5)


def _gait2354_stack(history=None):
    from histact.model.osim import load_model
    from histact.muscle.variants import thelen2003_stack
    from histact.resources import DEFAULT_MODEL

    model = load_model(DEFAULT_MODEL)  # gait2354's muscles
    chosen = [m for m in model.muscles if m.name in ("soleus_r", "med_gas_r", "tib_ant_r")]
    return thelen2003_stack(chosen, history=history), chosen


def _cyclic_unit_inputs(muscles):
    """2 s of a muscle-tendon length cycle (±1 cm) under a force cycle (20-40 % of F0)."""
    time = np.arange(201) / 100.0
    f0 = np.array([m.max_isometric_force for m in muscles])
    slack = np.array([m.tendon_slack_length + m.optimal_fiber_length for m in muscles])
    length = slack + 0.01 * np.sin(np.pi * time)[:, None]
    force = f0 * (0.3 + 0.1 * np.sin(2 * np.pi * time))[:, None]
    return time, length, force


def test_stacked_units_equal_one_unit_per_muscle():
    """A unit with one parameter entry per muscle gives, column by column, what each muscle's
    own unit gives (closed-form activation and its excitation), and the closed form equals the
    bisection it replaces."""
    from histact.muscle.variants import thelen2003_from_osim

    stack, muscles = _gait2354_stack()
    time, length, force = _cyclic_unit_inputs(muscles)
    result = inverse_activation(stack, time, length, force)
    for k, muscle in enumerate(muscles):
        alone = inverse_activation(thelen2003_from_osim(muscle), time, length[:, k], force[:, k])
        np.testing.assert_array_equal(alone.activation, result.activation[:, k])
        np.testing.assert_array_equal(alone.excitation, result.excitation[:, k])
    fv = stack.force_velocity
    a = np.linspace(0.05, 1.4, 50)[:, None]
    v = np.array([[-0.15, 0.0, 0.15]])  # m/s, one per muscle: shortening, isometric, lengthening
    produced = a * fv.multiplier(v, a)
    np.testing.assert_allclose(fv.activation_for_force(v, produced), a + 0 * v, atol=1e-13)


def test_inverse_activation_with_kosterina_history_meets_the_demanded_force():
    """Seed 001 Eqs. 4-7 in the inverse: with c = 1 the activation plus dF = K·W·A gives the
    demanded force exactly (Eq. 7), W is the force times the fibre's lengthening velocity
    summed from the first frame (Eq. 6); with c = 0.4 the unit carries F* + 0.6·dF."""
    stack, muscles = _gait2354_stack(KosterinaWorkHistory(k_hist=10.0))
    time, length, force = _cyclic_unit_inputs(muscles)
    result = inverse_activation(stack, time, length, force)
    np.testing.assert_array_equal(result.history_force, 10.0 * result.work * result.activation)
    work = np.concatenate(
        [np.zeros((1, 3)), np.cumsum(force[1:] * result.fiber_velocity[1:] * 0.01, axis=0)]
    )
    np.testing.assert_allclose(result.work, work, rtol=1e-12, atol=1e-12)
    f0 = stack.max_isometric_force
    lce, a = result.fiber_length, result.activation
    cos = stack.cos_pennation(lce)
    fl = stack.active_force_length.value(lce)
    fv = stack.force_velocity.multiplier(result.fiber_velocity, a)
    made = (a * f0 * fl * fv + f0 * stack.passive_element.value(lce)) * cos + result.history_force
    np.testing.assert_allclose(made, force, rtol=1e-10)
    assert np.abs(result.history_force).max() > 0.01 * force.max()  # a real effect
    assert not np.allclose(result.activation, result.activation_no_history)
    partial = inverse_activation(stack, time, length, force, compensation=0.4)
    np.testing.assert_allclose(partial.force, force + 0.6 * partial.history_force, rtol=1e-12)
    plain = inverse_activation(stack.with_history(None), time, length, force)
    np.testing.assert_array_equal(plain.activation, result.activation_no_history)


def test_stiff_step_substeps_on_a_stack_of_muscles():
    """RK4's sub-steps for a stiff unit on a stack of muscles (one parameter entry each): the
    fibre-length stiffness is taken per muscle and the largest sets the sub-steps, so each
    column agrees with its own muscle's unit simulated alone (whose sub-steps its own
    stiffness sets) to the integration's accuracy."""
    from histact.muscle.variants import thelen2003_from_osim

    stack, muscles = _gait2354_stack()
    time, length, _ = _cyclic_unit_inputs(muscles)
    excitation = 0.3 + 0.2 * np.sin(2 * np.pi * time)[:, None] * np.ones((1, len(muscles)))
    coarse = time[::4]  # 40 ms steps: plain RK4 is not stable on these tendons
    together = simulate(stack, coarse, length[::4], excitation[::4], max_substeps=64)
    for k, muscle in enumerate(muscles):
        alone = simulate(
            thelen2003_from_osim(muscle), coarse, length[::4, k], excitation[::4, k],
            max_substeps=64,
        )  # fmt: skip
        assert np.all(np.isfinite(together.mtu_force[:, k]))
        np.testing.assert_allclose(together.mtu_force[:, k], alone.mtu_force, rtol=1e-4)
