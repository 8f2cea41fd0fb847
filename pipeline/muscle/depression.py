"""McGowan, Neptune & Herzog (2010) shortening-induced force depression as a law of the muscle
(seed 000): static depression ``c_fd·W_net`` and an exponentially recovering transient, for
forward simulation (:func:`force_depression`, one step) and whole trials
(:func:`force_depression_series`). The equations, their quotes and our choices are set out in
:mod:`histact.plugins.mcgowan2010`, the plug-in that applies this law to static-optimization
activations; the forward Hill units of :mod:`histact.muscle.parts` use it directly (the core
never imports a plug-in).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

DEFAULT_C_FD = 9.43
DEFAULT_ACTIVATION_THRESHOLD = 0.05
DEFAULT_TAU_TRANSIENT = 0.2


def work_increments(time: np.ndarray, power: np.ndarray, rule: str) -> np.ndarray:
    """Work of each interval (t_{k-1}, t_k], assigned to frame k; frame 0 gets 0.

    ``rectangle``: P_k·(t_k − t_{k−1}), the right-endpoint sum of seed 001 Eq. (6), which uses
    only the current and past samples; ``trapezoid``: ½(P_k + P_{k−1})·(t_k − t_{k−1}).
    ``np.cumsum`` of the result along frames is the running work W(t_k).
    """
    steps = np.diff(time)[:, None]
    increments = np.zeros_like(power)
    if rule == "rectangle":
        increments[1:] = power[1:] * steps
    elif rule == "trapezoid":
        increments[1:] = 0.5 * (power[1:] + power[:-1]) * steps
    else:
        raise ValueError(f"unknown integration rule {rule!r}")
    return increments


@dataclass(frozen=True, eq=False)
class DepressionState:
    """Running state of :func:`force_depression` (scalars, or arrays with one entry per
    muscle). Start a simulation with ``DepressionState()``."""

    time: float | np.ndarray = np.nan
    active: bool | np.ndarray = False
    net_work: float | np.ndarray = 0.0  # W_net (J), > 0 net shortening
    velocity: float | np.ndarray = np.nan  # lengthening velocity at the previous step (m/s)
    power: float | np.ndarray = 0.0  # shortening power F·(−l̇) at the previous step (W)
    triggered: bool | np.ndarray = False  # the previous step triggered the transient
    has_transient: bool | np.ndarray = False
    reference_force: float | np.ndarray = np.nan  # F_ref, force when the transient began (N)
    last_trigger_time: float | np.ndarray = np.nan
    depressed_force: float | np.ndarray = np.nan  # F' at the previous step (N)


@dataclass(frozen=True, eq=False)
class Depression:
    """Force depression at one step (N, ≥ 0): subtract ``total`` from the Hill force."""

    static: float | np.ndarray
    transient: float | np.ndarray
    net_work: float | np.ndarray

    @property
    def total(self) -> float | np.ndarray:
        return self.static + self.transient


def force_depression(
    state: DepressionState,
    time: float,
    activation: float | np.ndarray,
    fiber_velocity: float | np.ndarray,
    force: float | np.ndarray,
    *,
    work_force: float | np.ndarray | None = None,
    c_fd: float | np.ndarray = DEFAULT_C_FD,
    activation_threshold: float = DEFAULT_ACTIVATION_THRESHOLD,
    tau_transient: float = DEFAULT_TAU_TRANSIENT,
    transient: bool = True,
    integration: str = "rectangle",
) -> tuple[Depression, DepressionState]:
    """Advance McGowan et al. (2010) force depression by one step (see the module docstring).

    Arguments at the new time ``time`` (s): ``activation`` A, ``fiber_velocity`` l̇ (m/s,
    > 0 lengthening), ``force`` the muscle force without depression F (N; also the force in
    the work W_i unless ``work_force`` is given). Scalars for one muscle, or equal-length
    arrays for several. Returns the depression (``.static``, ``.transient``, ``.total``, and
    ``.net_work``) and the new state; the depressed force is ``force - depression.total``.
    The first call (``DepressionState()``) starts the work integral at zero. Calling it frame
    by frame gives exactly what :func:`force_depression_series` gives for the whole trial.
    """
    activation = np.asarray(activation, dtype=float)
    velocity = np.asarray(fiber_velocity, dtype=float)
    force = np.asarray(force, dtype=float)
    work_force = force if work_force is None else np.asarray(work_force, dtype=float)
    first = np.isnan(state.time)
    step = 0.0 if np.all(first) else float(time - np.nanmax(state.time))
    if step < 0:
        raise ValueError(f"time went backwards ({time} after {state.time})")
    power = work_force * -velocity
    if integration == "rectangle":
        increment = power * step
    elif integration == "trapezoid":
        increment = 0.5 * (power + state.power) * step
    else:
        raise ValueError(f"unknown integration rule {integration!r}")
    active = activation > activation_threshold
    was_active = np.asarray(state.active, dtype=bool)
    net_work = np.where(active, np.where(was_active, state.net_work, 0.0) + increment, 0.0)
    static = np.where(active, np.asarray(c_fd) * np.maximum(net_work, 0.0), 0.0)
    target = force - static  # "the current force (including ΔFstatic)"

    with np.errstate(invalid="ignore"):
        trigger = active & was_active & (state.velocity < 0) & (velocity > state.velocity)
    new_run = trigger & ~np.asarray(state.triggered, dtype=bool)
    reference = np.where(new_run, state.depressed_force, state.reference_force)
    last_trigger = np.where(trigger, time, state.last_trigger_time)
    has_transient = trigger | (np.asarray(state.has_transient, dtype=bool) & active)
    if transient:
        with np.errstate(invalid="ignore"):
            amplitude = np.maximum(target - reference, 0.0)
            decay = np.exp(-(time - last_trigger) / tau_transient)
        transient_value = np.where(has_transient, amplitude * decay, 0.0)
    else:
        transient_value = np.zeros_like(static)
    transient_value = np.where(net_work < 0, 0.0, transient_value)  # depression only
    depressed = force - static - transient_value

    new_state = replace(
        state,
        time=np.full_like(force, time) if force.ndim else float(time),
        active=active,
        net_work=net_work,
        velocity=velocity,
        power=power,
        triggered=trigger,
        has_transient=has_transient,
        reference_force=reference,
        last_trigger_time=last_trigger,
        depressed_force=depressed,
    )
    return Depression(static=static, transient=transient_value, net_work=net_work), new_state


@dataclass(frozen=True, eq=False)
class DepressionSeries:
    """:func:`force_depression_series` output, frames × muscles: W_net (J), the static and
    transient depression (N, ≥ 0) and the active mask."""

    net_work: np.ndarray
    static: np.ndarray
    transient: np.ndarray
    active: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.static + self.transient


def force_depression_series(
    time: np.ndarray,
    activation: np.ndarray,
    fiber_velocity: np.ndarray,
    force: np.ndarray,
    *,
    work_force: np.ndarray | None = None,
    c_fd: float | np.ndarray = DEFAULT_C_FD,
    activation_threshold: float = DEFAULT_ACTIVATION_THRESHOLD,
    tau_transient: float = DEFAULT_TAU_TRANSIENT,
    transient: bool = True,
    integration: str = "rectangle",
) -> DepressionSeries:
    """McGowan et al. (2010) force depression over a whole trial (arrays frames × muscles, or
    1-D for one muscle; arguments as :func:`force_depression`, ``c_fd`` scalar or per muscle).

    W_net is a segment-wise cumulative sum (reset at every inactive frame) done with one
    ``np.cumsum``; the transient needs the force at the start of each run of trigger frames,
    which depends on the previous run, so a short Python loop runs over those runs (events,
    not frames); everything else is whole-array arithmetic.
    """
    time = np.asarray(time, dtype=float)
    one_muscle = np.ndim(activation) == 1
    activation, velocity, force = (
        np.atleast_2d(np.asarray(x, dtype=float).T).T for x in (activation, fiber_velocity, force)
    )
    work_force = force if work_force is None else np.atleast_2d(np.asarray(work_force).T).T
    n_frames, n_muscles = activation.shape
    active = activation > activation_threshold

    # Eqs. (2)-(3): W_i, summed while active, restarted at zero after every inactive frame.
    increments = work_increments(time, work_force * -velocity, integration)
    increments = np.where(active, increments, 0.0)
    cumulative = np.cumsum(increments, axis=0)
    frames = np.arange(n_frames)[:, None]
    last_inactive = np.maximum.accumulate(np.where(active, -1, frames), axis=0)
    base = np.where(
        last_inactive >= 0,
        np.take_along_axis(cumulative, np.maximum(last_inactive, 0), axis=0),
        0.0,
    )
    net_work = np.where(active, cumulative - base, 0.0)

    # Eq. (1) and the depression-only clamp.
    c_fd = np.broadcast_to(np.asarray(c_fd, dtype=float), (n_muscles,))
    static = np.where(active, c_fd[None, :] * np.maximum(net_work, 0.0), 0.0)

    transient_value = np.zeros_like(static)
    if transient and n_frames > 1:
        segment = np.cumsum(~active, axis=0)  # same id for the frames of one active stretch
        trigger = np.zeros_like(active)
        trigger[1:] = (
            active[1:] & active[:-1] & (velocity[:-1] < 0) & (velocity[1:] > velocity[:-1])
        )
        for muscle in range(n_muscles):
            transient_value[:, muscle] = _transient_one_muscle(
                time,
                trigger[:, muscle],
                segment[:, muscle],
                force[:, muscle] - static[:, muscle],
                net_work[:, muscle],
                tau_transient,
            )
    transient_value = np.where(active & (net_work >= 0), transient_value, 0.0)

    if one_muscle:
        net_work, static, transient_value, active = (
            x[:, 0] for x in (net_work, static, transient_value, active)
        )
    return DepressionSeries(net_work, static, transient_value, active)


def _transient_one_muscle(
    time: np.ndarray,
    trigger: np.ndarray,
    segment: np.ndarray,
    target: np.ndarray,
    net_work: np.ndarray,
    tau: float,
) -> np.ndarray:
    """Eqs. (4)-(5) for one muscle: ``target`` is F − ΔF_static (frames,)."""
    n = time.size
    previous = np.concatenate(([False], trigger[:-1]))
    following = np.concatenate((trigger[1:], [False]))
    starts = np.flatnonzero(trigger & ~previous)
    ends = np.flatnonzero(trigger & ~following)
    if starts.size == 0:
        return np.zeros(n)
    # F_ref of each run: the depressed force of the frame before the run, which carries the
    # decaying transient of the previous run when both are in the same active stretch.
    reference = np.empty(starts.size)
    for run, start in enumerate(starts):
        before = start - 1
        carried = 0.0
        if run > 0 and segment[starts[run - 1]] == segment[before] and net_work[before] >= 0:
            amplitude = max(target[before] - reference[run - 1], 0.0)
            carried = amplitude * np.exp(-(time[before] - time[ends[run - 1]]) / tau)
        reference[run] = target[before] - carried
    run_of_frame = np.searchsorted(starts, np.arange(n), side="right") - 1
    has_run = run_of_frame >= 0
    run_index = np.maximum(run_of_frame, 0)
    has_run &= segment[starts[run_index]] == segment
    last_trigger = time[np.minimum(np.arange(n), ends[run_index])]
    amplitude = np.maximum(target - reference[run_index], 0.0)
    return np.where(has_run, amplitude * np.exp(-(time - last_trigger) / tau), 0.0)


__all__ = [
    "DEFAULT_ACTIVATION_THRESHOLD",
    "DEFAULT_C_FD",
    "DEFAULT_TAU_TRANSIENT",
    "Depression",
    "DepressionSeries",
    "DepressionState",
    "force_depression",
    "force_depression_series",
    "work_increments",
]
