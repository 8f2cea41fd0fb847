"""kosterina2013 (seed 001, Eqs. 2-7) on analytic trials whose answers are known exactly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from histact.muscle_table import MuscleTable
from histact.plugins import get_plugin
from histact.plugins.kosterina2013 import running_work

PLUGIN = get_plugin("kosterina2013")


def ramp_velocity(time: np.ndarray, speed: float, turn: int, first: str) -> np.ndarray:
    """Piecewise-constant lengthening velocity: ±speed up to sample ``turn``, ∓speed after.

    Sample k holds the velocity of the interval (t_{k-1}, t_k], so the length that goes with
    it is exactly l_k = l_0 + sum_{j<=k} v_j (t_j - t_{j-1}).
    """
    sign = 1.0 if first == "stretch" else -1.0
    velocity = np.where(np.arange(time.size) <= turn, sign * speed, -sign * speed)
    return velocity


def length_from_velocity(time: np.ndarray, velocity: np.ndarray, start: float) -> np.ndarray:
    steps = np.concatenate(([0.0], np.diff(time)))
    return start + np.cumsum(velocity * steps)


def make_table(
    time,
    muscles,
    *,
    activation,
    force,
    fiber_velocity,
    f_lv=None,
    cos_alpha=None,
    passive=None,
    mt_velocity=None,
) -> MuscleTable:
    shape = (time.size, len(muscles))
    full = {
        k: np.broadcast_to(np.asarray(v, dtype=float), shape).copy()
        for k, v in {
            "activation": activation,
            "force": force,
            "fiber_velocity": fiber_velocity,
        }.items()
    }
    cos_alpha = np.ones(shape) if cos_alpha is None else np.broadcast_to(cos_alpha, shape)
    passive = np.zeros(shape) if passive is None else np.broadcast_to(passive, shape)
    if f_lv is None:  # consistent with seed 001 Eq. (1): F* = (A*F_lv + F_passive)*cos(alpha)
        with np.errstate(divide="ignore", invalid="ignore"):
            f_lv = np.where(
                full["activation"] > 0,
                (full["force"] / cos_alpha - passive) / full["activation"],
                1000.0,
            )
    fiber_length = np.column_stack(
        [length_from_velocity(time, full["fiber_velocity"][:, i], 0.1) for i in range(shape[1])]
    )
    mt_velocity = (
        full["fiber_velocity"] if mt_velocity is None else np.broadcast_to(mt_velocity, shape)
    )
    mt_length = np.column_stack(
        [length_from_velocity(time, mt_velocity[:, i], 0.3) for i in range(shape[1])]
    )
    return MuscleTable(
        time=time,
        muscles=tuple(muscles),
        activation=full["activation"],
        force=full["force"],
        fiber_length=fiber_length,
        fiber_velocity=full["fiber_velocity"],
        mt_length=mt_length,
        mt_velocity=mt_velocity,
        f_lv=np.broadcast_to(f_lv, shape),
        cos_alpha=cos_alpha,
        passive_force=passive,
    )


@pytest.fixture
def cycles():
    """A fully active trial: rect_fem_r stretched then shortened (squat, seed 001 Fig. 3b);
    med_gas_r, soleus_r, tib_ant_r shortened then stretched (heel-raise/squat), at constant
    speed 0.05 m/s and constant force, on an irregular time grid."""
    rng = np.random.default_rng(6)
    time = np.cumsum(rng.uniform(0.004, 0.012, 240))
    time -= time[0]
    turn = 119
    muscles = ("rect_fem_r", "med_gas_r", "soleus_r", "tib_ant_r")
    velocity = np.column_stack(
        [
            ramp_velocity(time, 0.05, turn, "stretch"),
            *(ramp_velocity(time, 0.05, turn, "shorten") for _ in range(3)),
        ]
    )
    force = np.array([800.0, 600.0, 1500.0, 400.0])
    return make_table(time, muscles, activation=1.0, force=force, fiber_velocity=velocity), turn


def test_work_is_force_times_length_change_at_every_step(cycles):
    table, _ = cycles
    result = PLUGIN.run(table, {"integration": "rectangle"})
    length_change = table.fiber_length - table.fiber_length[0]
    expected = table.force * length_change
    np.testing.assert_allclose(result.work, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    assert np.all(result.work[0] == 0.0)


def test_signs_follow_the_paper_stretch_shortening_and_shortening_stretch(cycles):
    table, turn = cycles
    result = PLUGIN.run(table)
    rect_fem, others = result.dF_mod[:, 0], result.dF_mod[:, 1:]
    tolerance = 1e-9
    # "dFmod >= 0 during stretch-shortening" (RecFem) ...
    assert np.all(rect_fem >= -tolerance) and rect_fem[turn] > 1.0
    # ... "and dFmod <= 0 during shortening-stretch contraction" (MedGas, Sol, TibAnt).
    assert np.all(others <= tolerance) and np.all(others[turn] < -1.0)
    # The extreme is at the turn, the value there is K_hist * F * |delta l| * A (Eq. 4).
    peak_change = table.fiber_length[turn] - table.fiber_length[0]
    np.testing.assert_allclose(
        result.dF_mod[turn], 10.0 * table.force[turn] * peak_change, rtol=1e-12
    )
    assert np.argmax(rect_fem) == turn


def test_activation_falls_after_stretch_and_rises_after_shortening(cycles):
    table, turn = cycles
    half = replace(table, activation=table.activation * 0.5, f_lv=table.f_lv * 2.0)
    result = PLUGIN.run(half)
    assert result.activation_mod[turn, 0] < half.activation[turn, 0]
    assert np.all(result.activation_mod[turn, 1:] > half.activation[turn, 1:])


def test_c_zero_keeps_activation_and_adds_the_modification_to_the_force(cycles):
    table, _ = cycles
    result = PLUGIN.run(table, {"c": 0.0})
    np.testing.assert_array_equal(result.activation_mod, table.activation)
    np.testing.assert_array_equal(result.force_total, table.force + result.dF_mod)  # Eq. (2)
    assert all(fraction == 0.0 for fraction in result.clip_fraction.values())


def test_c_one_keeps_the_total_force_equal_to_the_needed_force():
    time = np.linspace(0.0, 1.0, 101)
    velocity = ramp_velocity(time, 0.04, 50, "stretch")[:, None] * np.array([1.0, -1.0])
    cos_alpha = np.array([0.9, 0.95])
    passive = np.array([30.0, 5.0])
    f_lv = np.array([900.0, 1200.0])
    activation = 0.4
    force = (activation * f_lv + passive) * cos_alpha  # seed 001 Eq. (1)
    table = make_table(
        time,
        ("a", "b"),
        activation=activation,
        force=force,
        fiber_velocity=velocity,
        f_lv=f_lv,
        cos_alpha=cos_alpha,
        passive=passive,
    )
    result = PLUGIN.run(table, {"c": 1.0})
    assert all(fraction == 0.0 for fraction in result.clip_fraction.values())
    np.testing.assert_array_equal(result.force_total, table.force)
    # Eq. (7) with c = 1: the modified activation through Eq. (1), plus dF_mod, gives F*.
    rebuilt = (result.activation_mod * f_lv + passive) * cos_alpha + result.dF_mod
    np.testing.assert_allclose(rebuilt, table.force, rtol=1e-12)
    # Eq. (5): A_mod = A - dF_mod / (cos(alpha) * F_lv).
    np.testing.assert_allclose(
        result.activation_mod, activation - result.dF_mod / (cos_alpha * f_lv), rtol=1e-12
    )


def test_intermediate_c_balances_force_and_activation():
    time = np.linspace(0.0, 1.0, 51)
    table = make_table(
        time, ("m",), activation=0.5, force=500.0, fiber_velocity=np.full((51, 1), -0.03)
    )
    result = PLUGIN.run(table, {"c": 0.25})
    np.testing.assert_allclose(result.force_total, table.force + 0.75 * result.dF_mod, rtol=1e-12)
    capacity = table.cos_alpha * table.f_lv
    np.testing.assert_allclose(
        result.activation_mod, table.activation - 0.25 * result.dF_mod / capacity, rtol=1e-12
    )


def test_an_inactive_muscle_is_not_modified(cycles):
    table, _ = cycles
    activation = table.activation.copy()
    activation[:, 2] = 0.0
    idle = replace(table, activation=activation)
    for c in (0.0, 0.5, 1.0):
        result = PLUGIN.run(idle, {"c": c})
        assert np.all(result.dF_mod[:, 2] == 0.0)
        assert np.all(result.activation_mod[:, 2] == 0.0)
        np.testing.assert_array_equal(result.force_total[:, 2], idle.force[:, 2])
        assert result.clip_fraction["soleus_r"] == 0.0


def test_clipping_is_counted_and_the_force_reflects_the_clipped_activation(cycles):
    table, _ = cycles  # A = 1 already: any depression would need A_mod > 1
    result = PLUGIN.run(table)
    dF = result.dF_mod[:, 1]
    n_positive_needed = int(np.count_nonzero(dF < 0))
    assert n_positive_needed > 100
    assert result.clip_fraction["med_gas_r"] == pytest.approx(n_positive_needed / table.n_frames)
    assert np.all(result.activation_mod <= 1.0) and np.all(result.activation_mod >= 0.0)
    clipped = dF < 0
    # Clipped at A_mod = 1 = A: the activation adds nothing, so the force is F* + dF_mod.
    np.testing.assert_allclose(
        result.force_total[clipped, 1], table.force[clipped, 1] + dF[clipped], rtol=1e-12
    )


def test_k_hist_per_muscle_override_and_recorded_parameters(cycles):
    table, _ = cycles
    params = PLUGIN.resolve(["K_hist=10", "K_hist.med_gas_r=5"])
    result = PLUGIN.run(table, params)
    reference = PLUGIN.run(table)
    np.testing.assert_allclose(result.dF_mod[:, 1], 0.5 * reference.dF_mod[:, 1], rtol=1e-12)
    np.testing.assert_array_equal(result.dF_mod[:, [0, 2, 3]], reference.dF_mod[:, [0, 2, 3]])
    assert result.params == {
        "K_hist": 10.0,
        "c": 1.0,
        "work_length": "fiber",
        "work_force": "total",
        "integration": "rectangle",
        "work_window": "cumulative",
        "work_window_s": 1.0,
        "activation_threshold": 0.05,
        "K_hist.med_gas_r": 5.0,
    }


def test_work_windows_cumulative_reset_when_inactive_and_moving():
    """Issue 13: W from the first frame (the paper's), restarted when the muscle falls inactive
    (seed 000's W_net), or over the last work_window_s seconds."""
    time = np.arange(0, 3.0 + 1e-9, 0.01)
    activation = np.where((time > 1.0) & (time < 1.5), 0.0, 0.5)
    table = make_table(
        time, ("m",), activation=activation[:, None], force=100.0, fiber_velocity=0.02
    )
    power_step = 100.0 * 0.02 * 0.01  # F·l̇·Δt of every frame (rectangle)
    cumulative = PLUGIN.run(table).work[:, 0]
    np.testing.assert_allclose(cumulative, power_step * np.arange(time.size), rtol=1e-12)
    active = PLUGIN.run(table, PLUGIN.resolve(["work_window=active"])).work[:, 0]
    off = activation <= 0.05
    assert np.all(active[off] == 0.0)
    restart = int(np.flatnonzero(off)[-1]) + 1
    np.testing.assert_allclose(active[restart:], power_step * np.arange(1, time.size - restart + 1))
    moving = PLUGIN.run(table, PLUGIN.resolve(["work_window=moving", "work_window_s=0.5"]))
    # Frames (t − 0.5, t]: 50 frames of work once half a second has passed.
    np.testing.assert_allclose(moving.work[60:, 0], 50 * power_step, rtol=1e-9)
    np.testing.assert_allclose(moving.work[:50, 0], cumulative[:50], rtol=1e-12)


def test_modifications_beyond_the_physiological_range_are_warned():
    time = np.arange(0, 2.0 + 1e-9, 0.01)
    table = make_table(time, ("m",), activation=0.5, force=100.0, fiber_velocity=0.05)
    # W reaches 100·0.05·2 = 10 J, so dF/F = K·W·A/F = 10·10·0.5/100 = 0.5 > 0.3.
    result = PLUGIN.run(table)
    assert len(result.warnings) == 1 and "beyond the 30%" in result.warnings[0]
    assert not PLUGIN.run(table, PLUGIN.resolve(["K_hist=1"])).warnings


def test_trapezoid_is_exact_for_power_linear_in_time_and_rectangle_is_its_right_sum():
    time = np.linspace(0.0, 2.0, 41)
    force = 100.0 + 50.0 * time  # force rising linearly while lengthening at 0.02 m/s
    table = make_table(
        time, ("m",), activation=1.0, force=force[:, None], fiber_velocity=np.full((41, 1), 0.02)
    )
    exact = 0.02 * (100.0 * time + 25.0 * time**2)  # integral of F*v dt
    trapezoid = PLUGIN.run(table, {"integration": "trapezoid"}).work[:, 0]
    rectangle = PLUGIN.run(table, {"integration": "rectangle"}).work[:, 0]
    np.testing.assert_allclose(trapezoid, exact, rtol=1e-12, atol=1e-14)
    step = time[1] - time[0]
    # Right-end rectangles overshoot by half a step of the power's slope per step.
    np.testing.assert_allclose(rectangle - exact, 0.5 * 0.02 * 50.0 * step * time, atol=1e-12)


def test_work_length_and_work_force_choices():
    time = np.linspace(0.0, 1.0, 21)
    table = make_table(
        time,
        ("m",),
        activation=0.5,
        force=300.0,
        fiber_velocity=np.full((21, 1), 0.01),
        mt_velocity=np.full((21, 1), 0.03),
        passive=40.0,
        cos_alpha=0.8,
        f_lv=500.0,
    )
    params = {"work_length": "muscle_tendon"}
    np.testing.assert_allclose(
        running_work(table, PLUGIN.resolve(params))[:, 0], 300.0 * 0.03 * time, rtol=1e-12
    )
    params = {"work_force": "active"}
    np.testing.assert_allclose(
        running_work(table, PLUGIN.resolve(params))[:, 0],
        0.5 * 500.0 * 0.8 * 0.01 * time,
        rtol=1e-12,
    )
