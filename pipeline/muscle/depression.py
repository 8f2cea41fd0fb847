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
#: A frame is shortening while its lengthening velocity is below −this (m/s): 1 mm/s, a
#: quarter of the slowest ramp of the seed's ergometer protocol (4 mm/s), so numerical jitter
#: about zero velocity neither starts nor ends a shortening episode.
DEFAULT_SHORTENING_SPEED = 1e-3
#: How the transient's time constant grows with the net work at its start (dimensionless):
#: ``tau = tau_transient·(1 + gain·ΔF_static/F_peak)`` at the trigger, ``ΔF_static =
#: c_fd·W_net`` and F_peak the largest force of the active stretch so far (a scale that does
#: not vanish at the end of a fast shortening, where the force itself is near zero).
#: Seed 000 (after Corr & Herzog 2005) states only that the recovery rate k is "also a function
#: of Wnet" and falls as the shortening distance grows; the form and the gain 5 (a 10 %
#: static depression slows the recovery by 1.5×) are our assumption, not published values.
DEFAULT_TAU_WORK_GAIN = 5.0


def active_cumsum(increments: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Cumulative sum of ``increments`` along frames over each run of ``active`` frames,
    restarted at zero after every inactive frame (0 on inactive frames): seed 000's W_net,
    "the cumulative sum of Wi over the entire time the muscle is active and set to zero when
    the muscle is inactive". One ``np.cumsum``, no loop over frames."""
    increments = np.where(active, increments, 0.0)
    cumulative = np.cumsum(increments, axis=0)
    frames = np.arange(increments.shape[0]).reshape((-1,) + (1,) * (increments.ndim - 1))
    last_inactive = np.maximum.accumulate(np.where(active, -1, frames), axis=0)
    base = np.where(
        last_inactive >= 0,
        np.take_along_axis(cumulative, np.maximum(last_inactive, 0), axis=0),
        0.0,
    )
    return np.where(active, cumulative - base, 0.0)


def transient_tau(tau_transient, gain, static, force):
    """Time constant of a transient started with static depression ``static`` in an active
    stretch whose largest force so far is ``force`` (:data:`DEFAULT_TAU_WORK_GAIN`):
    ``tau·(1 + gain·static/force)``."""
    force = np.asarray(force, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(force > 0, np.asarray(static, dtype=float) / force, 0.0)
    return tau_transient * (1.0 + gain * np.maximum(ratio, 0.0))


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
    has_transient: bool | np.ndarray = False
    reference_force: float | np.ndarray = np.nan  # F_ref, force when the transient began (N)
    last_trigger_time: float | np.ndarray = np.nan  # when the last shortening episode ended
    tau: float | np.ndarray = np.nan  # time constant of the running transient (s)
    peak_force: float | np.ndarray = 0.0  # largest F of the active stretch so far (N)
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
    shortening_speed: float = DEFAULT_SHORTENING_SPEED,
    tau_work_gain: float = DEFAULT_TAU_WORK_GAIN,
    force_scale: float | np.ndarray | None = None,
) -> tuple[Depression, DepressionState]:
    """Advance McGowan et al. (2010) force depression by one step (see the module docstring).

    Arguments at the new time ``time`` (s): ``activation`` A, ``fiber_velocity`` l̇ (m/s,
    > 0 lengthening), ``force`` the muscle force without depression F (N; also the force in
    the work W_i unless ``work_force`` is given). Scalars for one muscle, or equal-length
    arrays for several. Returns the depression (``.static``, ``.transient``, ``.total``, and
    ``.net_work``) and the new state; the depressed force is ``force - depression.total``.
    The first call (``DepressionState()``) starts the work integral at zero. Calling it frame
    by frame gives exactly what :func:`force_depression_series` gives for the whole trial.
    ``force_scale`` (N, e.g. the maximum isometric force): the force the static depression is
    set against in the transient's time constant; None: the largest force of the active
    stretch so far.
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
    peak = np.where(active, np.where(was_active, np.maximum(state.peak_force, force), force), 0.0)

    with np.errstate(invalid="ignore"):
        trigger = (
            active
            & was_active
            & (state.velocity < -shortening_speed)
            & (velocity >= -shortening_speed)
        )
    reference = np.where(trigger, state.depressed_force, state.reference_force)
    last_trigger = np.where(trigger, time, state.last_trigger_time)
    scale = peak if force_scale is None else force_scale
    tau = np.where(trigger, transient_tau(tau_transient, tau_work_gain, static, scale), state.tau)
    has_transient = trigger | (np.asarray(state.has_transient, dtype=bool) & active)
    if transient:
        with np.errstate(invalid="ignore"):
            amplitude = np.maximum(target - reference, 0.0)
            decay = np.exp(-(time - last_trigger) / tau)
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
        has_transient=has_transient,
        reference_force=reference,
        last_trigger_time=last_trigger,
        tau=tau,
        peak_force=peak,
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
    shortening_speed: float = DEFAULT_SHORTENING_SPEED,
    tau_work_gain: float = DEFAULT_TAU_WORK_GAIN,
    force_scale: float | np.ndarray | None = None,
) -> DepressionSeries:
    """McGowan et al. (2010) force depression over a whole trial (arrays frames × muscles, or
    1-D for one muscle; arguments as :func:`force_depression`, ``c_fd`` scalar or per muscle).

    W_net is a segment-wise cumulative sum (reset at every inactive frame,
    :func:`active_cumsum`); the transient starts at the end of each active shortening episode
    and needs the force at that moment, which depends on the previous transient, so a short
    Python loop runs over those episode ends (events, not frames); everything else is
    whole-array arithmetic.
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
    net_work = active_cumsum(increments, active)

    # Eq. (1) and the depression-only clamp.
    c_fd = np.broadcast_to(np.asarray(c_fd, dtype=float), (n_muscles,))
    static = np.where(active, c_fd[None, :] * np.maximum(net_work, 0.0), 0.0)

    transient_value = np.zeros_like(static)
    if transient and n_frames > 1:
        segment = np.cumsum(~active, axis=0)  # same id for the frames of one active stretch
        shortening = velocity < -shortening_speed
        trigger = np.zeros_like(active)
        trigger[1:] = active[1:] & active[:-1] & shortening[:-1] & ~shortening[1:]
        for muscle in range(n_muscles):
            transient_value[:, muscle] = _transient_one_muscle(
                time,
                trigger[:, muscle],
                segment[:, muscle],
                force[:, muscle] - static[:, muscle],
                net_work[:, muscle],
                static[:, muscle],
                force[:, muscle],
                active[:, muscle],
                tau_transient,
                tau_work_gain,
                None if force_scale is None else np.broadcast_to(force_scale, (n_muscles,))[muscle],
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
    static: np.ndarray,
    force: np.ndarray,
    active: np.ndarray,
    tau_transient: float,
    tau_work_gain: float,
    force_scale: float | None = None,
) -> np.ndarray:
    """Eqs. (4)-(5) for one muscle: ``target`` is F − ΔF_static (frames,); ``trigger`` marks
    the first frame after each active shortening episode."""
    n = time.size
    starts = np.flatnonzero(trigger)
    if starts.size == 0:
        return np.zeros(n)
    # Each transient's time constant, from the stretch's largest force up to its trigger.
    frames = np.arange(n)
    stretch_start = np.maximum.accumulate(np.where(active, -1, frames)) + 1
    if force_scale is None:
        peak = np.array([force[stretch_start[k] : k + 1].max() for k in starts])
    else:
        peak = np.full(starts.size, float(force_scale))
    tau = np.zeros(n)
    tau[starts] = transient_tau(tau_transient, tau_work_gain, static[starts], peak)
    # F_ref of each transient: the depressed force of the frame before its trigger, which
    # carries the decaying previous transient when both are in the same active stretch.
    reference = np.empty(starts.size)
    for run, start in enumerate(starts):
        before = start - 1
        carried = 0.0
        if run > 0 and segment[starts[run - 1]] == segment[before] and net_work[before] >= 0:
            previous = starts[run - 1]
            amplitude = max(target[before] - reference[run - 1], 0.0)
            carried = amplitude * np.exp(-(time[before] - time[previous]) / tau[previous])
        reference[run] = target[before] - carried
    run_of_frame = np.searchsorted(starts, np.arange(n), side="right") - 1
    has_run = run_of_frame >= 0
    run_index = np.maximum(run_of_frame, 0)
    has_run &= segment[starts[run_index]] == segment
    began = starts[run_index]
    amplitude = np.maximum(target - reference[run_index], 0.0)
    return np.where(has_run, amplitude * np.exp(-(time - time[began]) / tau[began]), 0.0)


__all__ = [
    "DEFAULT_ACTIVATION_THRESHOLD",
    "DEFAULT_C_FD",
    "DEFAULT_SHORTENING_SPEED",
    "DEFAULT_TAU_TRANSIENT",
    "DEFAULT_TAU_WORK_GAIN",
    "Depression",
    "DepressionSeries",
    "DepressionState",
    "active_cumsum",
    "force_depression",
    "force_depression_series",
    "transient_tau",
    "work_increments",
]
