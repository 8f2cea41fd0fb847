"""mcgowan2010 (seed 000): static depression c_fd*W_net, its reset and clamp, the transient."""

from __future__ import annotations

import numpy as np
import pytest

from histact.errors import HistactError
from histact.muscle_table import MuscleTable
from histact.plugins import get_plugin
from histact.plugins.mcgowan2010 import (
    DepressionState,
    force_depression,
    force_depression_series,
)

PLUGIN = get_plugin("mcgowan2010")
DT = 0.005


def single_muscle_table(time, activation, velocity, force, f_lv=2000.0) -> MuscleTable:
    column = [
        np.broadcast_to(np.asarray(x, dtype=float), time.shape)[:, None]
        for x in (activation, velocity, force)
    ]
    steps = np.concatenate(([0.0], np.diff(time)))[:, None]
    length = 0.1 + np.cumsum(column[1] * steps, axis=0)
    ones = np.ones_like(column[0])
    return MuscleTable(
        time=time,
        muscles=("vas_int_r",),
        activation=column[0],
        force=column[2],
        fiber_length=length,
        fiber_velocity=column[1],
        mt_length=length + 0.2,
        mt_velocity=column[1],
        f_lv=f_lv * ones,
        cos_alpha=ones,
        passive_force=0 * ones,
    )


def shortening_then_isometric(speed=0.004, shortening_frames=400, hold_frames=300):
    """Herzog et al. (2000) style: fully active, shorten at constant speed (default 4 mm/s
    for 8 mm), then hold."""
    n = 1 + shortening_frames + hold_frames
    time = DT * np.arange(n)
    velocity = np.where((np.arange(n) >= 1) & (np.arange(n) <= shortening_frames), -speed, 0.0)
    return time, velocity


def test_static_depression_is_c_times_net_shortening_work():
    time, velocity = shortening_then_isometric()
    force = 20.0
    series = force_depression_series(
        time, np.ones_like(time), velocity, np.full_like(time, force), transient=False
    )
    shortened = -np.cumsum(velocity * np.concatenate(([0.0], np.diff(time))))
    np.testing.assert_allclose(series.net_work, force * shortened, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(series.static, 9.43 * force * shortened, rtol=1e-12, atol=1e-15)
    # 8 mm at 20 N = 0.16 J of work: 1.51 N of static depression with c = 9.43 N/J.
    assert series.static[-1] == pytest.approx(9.43 * 20.0 * 0.008, rel=1e-12)


def test_named_regression_constants():
    time, velocity = shortening_then_isometric()
    table = single_muscle_table(time, 1.0, velocity, 20.0)
    values = {}
    for name, number in (("regression", 9.43), ("lowest", 6.67), ("highest", 13.3)):
        params = PLUGIN.resolve({"c_fd": name, "transient": False})
        assert params["c_fd"] == number
        values[name] = -PLUGIN.run(table, params).dF_mod[-1, 0]
    assert values["lowest"] / values["regression"] == pytest.approx(6.67 / 9.43)
    assert values["highest"] / values["regression"] == pytest.approx(13.3 / 9.43)
    with pytest.raises(HistactError, match="c_fd"):
        PLUGIN.resolve({"c_fd": "median"})


def test_net_work_resets_when_the_muscle_is_not_active():
    n = 300
    time = DT * np.arange(n)
    velocity = np.full(n, -0.01)  # shortening all the time
    activation = np.ones(n)
    activation[100:150] = 0.05  # at the threshold: inactive (active means A > threshold)
    series = force_depression_series(
        time, activation, velocity, np.full(n, 50.0), activation_threshold=0.05
    )
    assert np.all(series.net_work[100:150] == 0.0)
    assert np.all(series.static[100:150] == 0.0) and np.all(series.transient[100:150] == 0.0)
    # After reactivation the sum restarts from zero: the work since frame 150 only.
    after = np.arange(150, n)
    np.testing.assert_allclose(series.net_work[after], 50.0 * 0.01 * DT * (after - 149), rtol=1e-12)
    np.testing.assert_allclose(
        series.net_work[1:100], 50.0 * 0.01 * DT * np.arange(1, 100), rtol=1e-12
    )


def test_depression_only_no_enhancement_after_net_stretch():
    n = 400
    time = DT * np.arange(n)
    # stretch 100 frames, then shorten 300 frames at the same speed: W_net < 0 until
    # frame 200, > 0 after.
    velocity = np.where(np.arange(n) <= 100, 0.01, -0.01)
    velocity[0] = 0.0
    series = force_depression_series(
        time, np.ones(n), velocity, np.full(n, 30.0), tau_transient=0.05
    )
    stretched = series.net_work < 0
    assert stretched[1:200].all() and not stretched[201:].any()
    assert np.all(series.static[stretched] == 0.0) and np.all(series.transient[stretched] == 0.0)
    np.testing.assert_allclose(series.static[201:], 9.43 * series.net_work[201:], rtol=1e-12)
    assert np.all(series.total >= 0.0)
    table = single_muscle_table(time, 1.0, velocity, 30.0)
    assert np.all(PLUGIN.run(table).dF_mod <= 0.0)  # only ever depression


def test_transient_recovers_with_the_stated_time_constant():
    """Shorten (the Hill force is lower while shortening, force-velocity), then stop: the
    force stays continuous and the transient then decays as exp(-t/tau)."""
    time, velocity = shortening_then_isometric(speed=0.008, shortening_frames=100)
    stop = 101  # first frame with zero velocity after shortening: the trigger
    hill = np.where(velocity < 0, 14.0, 22.4)  # cat soleus: F_max 22.4 N
    tau = 0.08
    series = force_depression_series(time, np.ones_like(time), velocity, hill, tau_transient=tau)
    depressed = hill - series.total
    assert np.all(series.transient[:stop] == 0.0)
    assert depressed[stop] == pytest.approx(depressed[stop - 1], rel=1e-12)  # continuous
    amplitude = (hill[stop] - series.static[stop]) - depressed[stop - 1]  # Eq. (5)
    assert series.transient[stop] == pytest.approx(amplitude, rel=1e-12)
    later = np.arange(stop, time.size)
    # The time constant grows with the static depression at the trigger (gain 5).
    slowed = tau * (1 + 5.0 * series.static[stop] / hill[stop])
    expected = amplitude * np.exp(-(time[later] - time[stop]) / slowed)
    np.testing.assert_allclose(series.transient[later], expected, rtol=1e-10)
    slope = np.polyfit(time[later], np.log(series.transient[later]), 1)[0]
    assert slope == pytest.approx(-1.0 / slowed, rel=1e-9)
    constant = force_depression_series(
        time, np.ones_like(time), velocity, hill, tau_transient=tau, tau_work_gain=0.0
    )
    slope = np.polyfit(time[later], np.log(constant.transient[later]), 1)[0]
    assert slope == pytest.approx(-1.0 / tau, rel=1e-9)
    # After the transient, the force settles at the statically depressed level.
    assert depressed[-1] == pytest.approx(22.4 - series.static[-1], abs=1e-6)
    assert series.static[-1] == pytest.approx(9.43 * 14.0 * 0.008 * 100 * DT, rel=1e-12)
    without = force_depression_series(time, np.ones_like(time), velocity, hill, transient=False)
    assert np.all(without.transient == 0.0)


def test_a_smooth_deceleration_starts_one_transient_at_the_end_of_shortening():
    """Issue 13: with the old trigger (any rise of a shortening velocity) every frame of a
    smooth deceleration restarted the transient and held the force at its reference."""
    n = 600
    time = DT * np.arange(n)
    # Shortening at 20 mm/s that slows smoothly to rest over 0.2 s, then isometric.
    velocity = -0.02 * np.clip((300 - np.arange(n)) / 200.0, 0, 1) ** 2
    velocity[:100] = -0.02
    hill = 22.4 + 400 * velocity  # force-velocity: lower force while shortening faster
    series = force_depression_series(time, np.ones(n), velocity, hill, tau_transient=0.05)
    end = int(np.flatnonzero(velocity < -1e-3)[-1]) + 1  # first frame not shortening
    assert np.all(series.transient[:end] == 0.0) and series.transient[end] > 0.0
    depressed = hill - series.total
    # From the end of shortening the force recovers towards the statically depressed level
    # (it was held at the reference by the old rule), and by 1 s it is there.
    assert np.all(np.diff(depressed[end:]) > 0)
    assert depressed[-1] == pytest.approx(22.4 - series.static[-1], abs=1e-3)


def test_longer_shortening_recovers_more_slowly():
    """Seed 000 Results 3.1: "a decrease in the rate of force recovery ... with increasing
    length change" (the rate depends on W_net)."""
    taus = []
    for frames in (50, 100, 200):
        time, velocity = shortening_then_isometric(speed=0.008, shortening_frames=frames)
        hill = np.where(velocity < 0, 14.0, 22.4)
        series = force_depression_series(time, np.ones_like(time), velocity, hill)
        stop = frames + 1
        later = np.arange(stop, stop + 100)
        taus.append(-1.0 / np.polyfit(time[later], np.log(series.transient[later]), 1)[0])
    assert taus[0] < taus[1] < taus[2]


def test_step_function_equals_the_whole_trial_computation():
    """force_depression (one step, for forward simulation) and force_depression_series give
    the same numbers on an irregular multi-muscle trial that switches on and off."""
    rng = np.random.default_rng(7)
    n, muscles = 400, 3
    time = np.cumsum(rng.uniform(0.002, 0.006, n))
    # Mostly net shortening (W_net > 0), so the transient runs; noise ends many episodes.
    velocity = (
        0.02 * np.sin(np.linspace(0, 9, n))[:, None]
        - 0.006
        + 0.004 * rng.standard_normal((n, muscles))
    )
    activation = np.clip(
        0.5 + 0.6 * np.sin(np.linspace(0, 5, n))[:, None] + 0.1 * rng.standard_normal((n, muscles)),
        0,
        1,
    )
    force = 100 + 40 * rng.random((n, muscles))
    c_fd = np.array([9.43, 6.67, 13.3])
    for integration in ("rectangle", "trapezoid"):
        options = dict(
            c_fd=c_fd, activation_threshold=0.3, tau_transient=0.03, integration=integration
        )
        series = force_depression_series(time, activation, velocity, force, **options)
        state = DepressionState()
        static, transient, work = (np.empty((n, muscles)) for _ in range(3))
        for k in range(n):
            depression, state = force_depression(
                state, time[k], activation[k], velocity[k], force[k], **options
            )
            static[k], transient[k], work[k] = (
                depression.static,
                depression.transient,
                depression.net_work,
            )
        np.testing.assert_allclose(work, series.net_work, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(static, series.static, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(transient, series.transient, rtol=1e-12, atol=1e-12)
        assert np.count_nonzero(series.transient) > 20  # the trial does exercise the transient
        assert np.count_nonzero(~series.active) > 20  # ... and the reset


def test_scalar_step_for_one_muscle():
    state = DepressionState()
    total = 0.0
    for k in range(11):
        depression, state = force_depression(
            state, 0.01 * k, 1.0, -0.01 if k else 0.0, 10.0, transient=False
        )
        total = depression.total
    assert total == pytest.approx(9.43 * 10.0 * 0.01 * 0.1, rel=1e-12)
    assert isinstance(float(depression.net_work), float)


def test_plugin_corrects_activation_upwards_for_depression_and_keeps_the_force():
    time, velocity = shortening_then_isometric()
    table = single_muscle_table(time, 0.4, velocity, 20.0, f_lv=50.0)
    result = PLUGIN.run(table)
    depression = -result.dF_mod[:, 0]
    assert depression.max() > 1.0
    np.testing.assert_allclose(result.activation_mod[:, 0], 0.4 + depression / 50.0, rtol=1e-12)
    np.testing.assert_array_equal(result.force_total, table.force)  # c = 1
    np.testing.assert_allclose(
        result.dF_mod, result.extras["dF_static"] + result.extras["dF_transient"], rtol=1e-12
    )
    assert result.params["activation_threshold"] == 0.05
    c_zero = PLUGIN.run(table, {"c": 0})
    np.testing.assert_array_equal(c_zero.activation_mod, table.activation)
    np.testing.assert_array_equal(c_zero.force_total, table.force + c_zero.dF_mod)
