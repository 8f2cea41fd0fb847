"""Forward simulation and inverse activation of one muscle-tendon unit.

Forward: the unit's length is imposed (an ergometer or a joint angle) and its drive is given
(activation, excitation, or stimulation frequency, depending on the unit); the state (fibre
length, activation state, damped extension) is integrated either with fixed-step classical
Runge-Kutta (RK4) on the input's time grid (1 kHz in every seed) or with SciPy's adaptive
``solve_ivp``. Several trials with the same time grid run at once (inputs frames × trials).

A history modifier (McGowan 2010) is step-wise: its depression is updated at each frame from
that frame's fibre force and velocity and held over the next step; with ``solve_ivp`` the
integration then restarts at every frame.

Inverse: from the imposed length and a measured force, the fibre length follows from the
series element, the fibre velocity from its time derivative (a cubic spline), and the
activation from the force-velocity and force-length parts; with activation dynamics, the
excitation (and stimulation frequency) follows from the activation's time derivative
(Sandercock & Heckman 1997, seed 003, Methods "Activation").
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from histact.errors import HistactError
from histact.muscle.model import MuscleTendonUnit, Snapshot
from histact.muscle.parts import KosterinaWorkHistory, McGowanForceDepression

INTERPOLATIONS = ("linear", "cubic", "hold")
METHODS = ("rk4", "solve_ivp")
# RK4 sub-steps keep |λ h| at most this (stable up to 2.78; accurate to ~1e-7 well below 1).
_STIFF_STEP = 0.25


# ----------------------------------------------------------------------------------------------
# Inputs
# ----------------------------------------------------------------------------------------------


class Signal:
    """An input sampled on the simulation grid, frames × trials, with its interpolation.

    ``linear``: piecewise linear (ramps; exact inside each RK4 step); ``cubic``: a not-a-knot
    cubic spline (smooth signals); ``hold``: the value of the last sample (stimulation trains).
    """

    def __init__(self, time: np.ndarray, values: np.ndarray, kind: str = "linear"):
        if kind not in INTERPOLATIONS:
            raise HistactError(None, f"interpolation {kind!r} is not one of {INTERPOLATIONS}")
        self.time = time
        self.values = values
        self.kind = kind
        self._spline = CubicSpline(time, values, axis=0) if kind == "cubic" else None
        self._rate = self._spline.derivative() if self._spline is not None else None

    def at_step(self, step: int, fraction: float) -> tuple[np.ndarray, np.ndarray]:
        """Value and rate at ``time[step] + fraction·dt``, inside segment ``step``."""
        if self.kind == "hold":
            return self.values[step], np.zeros_like(self.values[step])
        if self.kind == "linear":
            dt = self.time[step + 1] - self.time[step]
            delta = self.values[step + 1] - self.values[step]
            return self.values[step] + fraction * delta, delta / dt
        t = self.time[step] + fraction * (self.time[step + 1] - self.time[step])
        return self._spline(t), self._rate(t)

    def at_time(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Value and rate at any time (right-continuous at the samples)."""
        if self.kind == "cubic":
            return self._spline(t), self._rate(t)
        last = self.time.size - 2
        step = int(min(max(np.searchsorted(self.time, t, side="right") - 1, 0), last))
        fraction = (t - self.time[step]) / (self.time[step + 1] - self.time[step])
        if self.kind == "hold" and fraction >= 1.0:
            return self.values[step + 1], np.zeros_like(self.values[step + 1])
        return self.at_step(step, fraction)

    def breakpoints(self) -> np.ndarray:
        """Sample times where the signal's rate jumps (its kinks or steps)."""
        if self.kind == "cubic":
            return np.array([])
        if self.kind == "hold":
            jump = np.any(np.abs(np.diff(self.values, axis=0)) > 0.0, axis=1)
            return self.time[1:][jump]
        rate = np.diff(self.values, axis=0) / np.diff(self.time)[:, None]
        scale = max(float(np.max(np.abs(rate))), 1e-300)
        kink = np.any(np.abs(np.diff(rate, axis=0)) > 1e-9 * scale, axis=1)
        return self.time[1:-1][kink]


def _as_signal(name: str, value: Any, time: np.ndarray, kind: str) -> Signal:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full((time.size, 1), float(array))
    elif array.ndim == 1:
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] != time.size:
        raise HistactError(
            None, f"{name} has shape {np.shape(value)}; expected ({time.size},) or ({time.size}, n)"
        )
    if not np.all(np.isfinite(array)):
        raise HistactError(None, f"{name} has non-finite values")
    return Signal(time, array, kind)


def _check_time(time: Any) -> np.ndarray:
    time = np.asarray(time, dtype=float)
    if time.ndim != 1 or time.size < 2 or not np.all(np.diff(time) > 0):
        raise HistactError(None, "time must be a strictly increasing 1-D array of >= 2 samples")
    return time


# ----------------------------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationResult:
    """Frames × trials arrays (1-D when every input was 1-D) of a forward simulation."""

    time: np.ndarray
    method: str
    mtu_length: np.ndarray
    mtu_velocity: np.ndarray  # m/s at each frame (over the step ending there, for ramps)
    drive: np.ndarray
    activation: np.ndarray
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    series_force: np.ndarray
    mtu_force: np.ndarray
    active_fiber_force: np.ndarray
    force_without_depression: np.ndarray
    passive_force: np.ndarray
    fiber_force: np.ndarray
    active_force_length: np.ndarray
    force_velocity: np.ndarray
    activation_state: np.ndarray | None = None
    damped_extension: np.ndarray | None = None
    net_work: np.ndarray | None = None  # history modifier: W_net, J
    static_depression: np.ndarray | None = None  # N, in effect from this frame to the next
    transient_depression: np.ndarray | None = None
    parameters: dict[str, Any] = field(default_factory=dict)


def _package(time, method, columns: dict[str, Any], squeeze: bool, parameters) -> SimulationResult:
    def shape(x):
        if x is None:
            return None
        x = np.asarray(x)
        return x[:, 0] if squeeze and x.ndim == 2 else x

    return SimulationResult(
        time=time, method=method, parameters=parameters, **{k: shape(v) for k, v in columns.items()}
    )


# ----------------------------------------------------------------------------------------------
# Forward simulation
# ----------------------------------------------------------------------------------------------


def simulate(
    model: MuscleTendonUnit,
    time,
    mtu_length,
    drive=1.0,
    *,
    method: str = "rk4",
    length_interpolation: str = "linear",
    drive_interpolation: str = "linear",
    initial_fiber_length=None,
    initial_activation_state=None,
    rtol: float = 1e-8,
    atol: float = 1e-12,
    ivp_method: str = "LSODA",
    max_substeps: int = 1,
) -> SimulationResult:
    """Forward-simulate ``model`` under an imposed unit length and a drive.

    ``time``: uniform for RK4 (its step is the integration step), any increasing grid for
    ``solve_ivp`` (the output grid). ``mtu_length`` (m) and ``drive`` (activation 0-1,
    excitation 0-1 or stimulation frequency in Hz, per :attr:`MuscleTendonUnit.drive_name`):
    scalars, (frames,) or (frames, trials). Initial state: isometric equilibrium at the first
    frame with the activation the first drive sample gives in steady state, unless given.

    ``max_substeps`` > 1 lets RK4 split a step where the unit is stiff: the fibre-length
    eigenvalue λ = ∂v/∂l_ce is estimated by a finite difference at the start of each step and
    the step is cut into ``ceil(|λ| dt / 0.25)`` equal RK4 sub-steps (at most
    ``max_substeps``), keeping |λ h| well inside RK4's stability interval (2.78) so that the
    fast mode is also integrated accurately. Outputs stay on ``time``. A Hill CE whose
    activation tends to 0 has |λ| ∝ 1/activation (seed 003's model at twitch onset), which
    fixed 1 kHz RK4 cannot integrate; the default 1 is plain fixed-step RK4.
    """
    if method not in METHODS:
        raise HistactError(None, f"method {method!r} is not one of {METHODS}")
    if model.history is not None and not isinstance(model.history, McGowanForceDepression):
        raise HistactError(
            None,
            f"{model.name}: forward simulation with a {type(model.history).__name__} history "
            "part is not implemented (inverse_activation takes it)",
        )
    time = _check_time(time)
    squeeze = np.ndim(mtu_length) <= 1 and np.ndim(drive) <= 1
    length = _as_signal("mtu_length", mtu_length, time, length_interpolation)
    drive_signal = _as_signal("drive", drive, time, drive_interpolation)
    n_trials = max(length.values.shape[1], drive_signal.values.shape[1])
    for signal, name in ((length, "mtu_length"), (drive_signal, "drive")):
        if signal.values.shape[1] not in (1, n_trials):
            raise HistactError(None, f"{name} has {signal.values.shape[1]} trials, not {n_trials}")
    if method == "rk4":
        steps = np.diff(time)
        if np.ptp(steps) > 1e-9 * steps[0]:
            raise HistactError(None, "RK4 needs a uniform time grid")

    y0 = _initial_state(
        model, length, drive_signal, n_trials, initial_fiber_length, initial_activation_state
    )
    runner = _run_rk4 if method == "rk4" else _run_solve_ivp
    states, records, history = runner(
        model,
        time,
        length,
        drive_signal,
        y0,
        n_trials,
        rtol=rtol,
        atol=atol,
        ivp_method=ivp_method,
        max_substeps=max_substeps,
    )
    columns = _columns(model, length, drive_signal, states, records, history, n_trials)
    return _package(time, method, columns, squeeze, model.describe())


def _initial_state(model, length, drive_signal, n_trials, fiber_length, activation_state):
    lmt0 = np.broadcast_to(length.values[0], (n_trials,))
    drive0 = np.broadcast_to(drive_signal.values[0], (n_trials,))
    if model.activation_dynamics is None:
        state_act = None
        activation = model.activation_from_state(drive0)
    else:
        if activation_state is None:
            excitation = model.excitation_from_drive(drive0)
            activation_state = model.activation_dynamics.steady_state(excitation)
        state_act = np.broadcast_to(np.asarray(activation_state, dtype=float), (n_trials,))
        activation = model.activation_from_state(state_act)
    lce, extension, _ = model.static_equilibrium(lmt0, activation)
    if fiber_length is not None:
        lce = np.broadcast_to(np.asarray(fiber_length, dtype=float), (n_trials,))
    rows = [np.array(lce, dtype=float)]
    if state_act is not None:
        rows.append(np.array(state_act, dtype=float))
    if extension is not None:
        rows.append(np.array(extension, dtype=float))
    return np.vstack(rows)


def _split_state(model, y):
    """(fiber_length, activation_state or None, damped_extension or None) from rows of y."""
    row = 1
    act = None
    ext = None
    if model.activation_dynamics is not None:
        act = y[row]
        row += 1
    if model.damped_series is not None:
        ext = y[row]
    return y[0], act, ext


def _rates(model, y, lmt, drive, depression):
    lce, act_state, ext = _split_state(model, y)
    activation = model.activation_from_state(drive if act_state is None else act_state)
    snap = model.evaluate(lce, activation, ext, lmt, depression)
    rates = np.empty(y.shape)
    rates[0] = snap.fiber_velocity
    row = 1
    if act_state is not None:
        excitation = model.excitation_from_drive(drive)
        rates[row] = model.activation_dynamics.derivative(act_state, excitation)
        row += 1
    if ext is not None:
        rates[row] = snap.damped_extension_rate
    return rates, snap


def _history_step(model, history_state, t, snap, mtu_velocity):
    history = model.history
    if history.work_on == "mtu":
        work_force, velocity = snap.mtu_force, mtu_velocity
    else:
        work_force, velocity = snap.fiber_force, snap.fiber_velocity
    return history.step(
        history_state,
        t,
        snap.activation,
        velocity,
        snap.force_without_depression,
        work_force,
        force_scale=model.max_isometric_force,
    )


def _frame_rates(signal: Signal) -> np.ndarray:
    """The signal's rate at each sample: backward difference for ``linear`` (the velocity over
    the step that ends there, as W_i = F_i v_i dt needs), the spline's for ``cubic``."""
    if signal.kind == "cubic":
        return signal._rate(signal.time)
    if signal.kind == "hold":
        return np.zeros_like(signal.values)
    rates = np.empty_like(signal.values)
    rates[1:] = np.diff(signal.values, axis=0) / np.diff(signal.time)[:, None]
    rates[0] = rates[1]
    return rates


_RECORDED = (
    "activation",
    "fiber_velocity",
    "series_force",
    "mtu_force",
    "active_fiber_force",
    "force_without_depression",
    "passive_force",
    "fiber_force",
    "active_force_length",
    "force_velocity",
)


def _store(records: dict[str, np.ndarray], n: int, snap: Snapshot) -> None:
    for name in _RECORDED:
        records[name][n] = getattr(snap, name)


def _rk4_step(model, y, length, drive_signal, n, dt, depression, k1, first, last):
    """One classical RK4 step over the fraction [first, last] of grid step ``n``."""
    h = (last - first) * dt
    mid = 0.5 * (first + last)
    lmt_h, _ = length.at_step(n, mid)
    drv_h, _ = drive_signal.at_step(n, mid)
    lmt1, _ = length.at_step(n, last)
    drv1, _ = drive_signal.at_step(n, last)
    if k1 is None:
        lmt0, _ = length.at_step(n, first)
        drv0, _ = drive_signal.at_step(n, first)
        k1, _ = _rates(model, y, lmt0, drv0, depression)
    k2, _ = _rates(model, y + 0.5 * h * k1, lmt_h, drv_h, depression)
    k3, _ = _rates(model, y + 0.5 * h * k2, lmt_h, drv_h, depression)
    k4, _ = _rates(model, y + h * k3, lmt1, drv1, depression)
    return y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _substeps(model, y, lmt, drv, depression, k1, dt, max_substeps):
    """How many RK4 sub-steps keep |λ h| <= _STIFF_STEP for the fibre-length eigenvalue λ."""
    if max_substeps <= 1:
        return 1
    delta = 1e-7 * np.asarray(model.optimal_fiber_length, dtype=float)  # per muscle of a stack
    nudged = y.copy()
    nudged[0] = nudged[0] + delta
    rates, _ = _rates(model, nudged, lmt, drv, depression)
    stiffness = float(np.max(np.abs(rates[0] - k1[0]) / delta))
    if not np.isfinite(stiffness):
        return max_substeps
    return int(min(max_substeps, max(1, np.ceil(stiffness * dt / _STIFF_STEP))))


def _run_rk4(model, time, length, drive_signal, y0, n_trials, *, max_substeps=1, **_):
    n_frames = time.size
    states = np.empty((n_frames, *y0.shape))
    records = {k: np.empty((n_frames, n_trials)) for k in _RECORDED}
    history = _HistoryRecorder(model, n_frames, n_trials, _frame_rates(length))
    y = y0.copy()
    depression = np.zeros(n_trials)
    for n in range(n_frames):
        states[n] = y
        if n == n_frames - 1:
            lmt, _ = length.at_time(time[n])
            drv, _ = drive_signal.at_time(time[n])
            _, snap = _rates(model, y, lmt, drv, depression)
            history.store(n, time[n], snap)
            _store(records, n, snap)
            break
        dt = time[n + 1] - time[n]
        lmt0, _ = length.at_step(n, 0.0)
        drv0, _ = drive_signal.at_step(n, 0.0)
        k1, snap = _rates(model, y, lmt0, drv0, depression)
        _store(records, n, snap)
        if model.history is not None:
            depression = history.store(n, time[n], snap)
            k1, _ = _rates(model, y, lmt0, drv0, depression)
        parts = _substeps(model, y, lmt0, drv0, depression, k1, dt, max_substeps)
        for j in range(parts):
            y = _rk4_step(
                model,
                y,
                length,
                drive_signal,
                n,
                dt,
                depression,
                k1 if j == 0 else None,
                j / parts,
                (j + 1) / parts,
            )
        if not np.all(np.isfinite(y)):
            raise HistactError(None, f"{model.name}: RK4 diverged at t = {time[n + 1]:.6g} s")
    return states, records, history


def _run_solve_ivp(model, time, length, drive_signal, y0, n_trials, *, rtol, atol, ivp_method, **_):
    shape = y0.shape

    def make_rhs(depression):
        def rhs(t, flat):
            lmt, _ = length.at_time(t)
            drv, _ = drive_signal.at_time(t)
            rates, _ = _rates(model, flat.reshape(shape), lmt, drv, depression)
            return rates.ravel()

        return rhs

    history = _HistoryRecorder(model, time.size, n_trials, _frame_rates(length))
    if model.history is None:
        # One adaptive run, restarted only at the inputs' kinks and steps.
        cuts = np.union1d(length.breakpoints(), drive_signal.breakpoints())
        edges = np.unique(np.concatenate(([time[0]], cuts, [time[-1]])))
        states = np.empty((time.size, *shape))
        states[0] = y0
        y = y0.ravel()
        rhs = make_rhs(0.0)
        for start, stop in itertools.pairwise(edges):
            inside = (time > start) & (time <= stop)
            sol = solve_ivp(
                rhs, (start, stop), y, method=ivp_method, rtol=rtol, atol=atol, t_eval=time[inside]
            )
            if not sol.success:
                raise HistactError(None, f"{model.name}: solve_ivp failed: {sol.message}")
            states[inside] = sol.y.T.reshape((-1, *shape))
            y = sol.y[:, -1]
        # Whole-trial evaluation of every output at once (frames × trials).
        lmt = np.broadcast_to(length.values, (time.size, n_trials))
        drv = np.broadcast_to(drive_signal.values, (time.size, n_trials))
        stacked = np.moveaxis(states, 0, 1)  # rows × frames × trials
        _, snap = _rates(model, stacked, lmt, drv, 0.0)
        records = {
            k: np.broadcast_to(getattr(snap, k), (time.size, n_trials)).copy() for k in _RECORDED
        }
        return states, records, history

    # With a step-wise history modifier: restart at every frame with the depression held.
    states = np.empty((time.size, *shape))
    records = {k: np.empty((time.size, n_trials)) for k in _RECORDED}
    y = y0.copy()
    depression = np.zeros(n_trials)
    for n in range(time.size):
        states[n] = y
        lmt, _ = length.at_time(time[n])
        drv, _ = drive_signal.at_time(time[n])
        _, snap = _rates(model, y, lmt, drv, depression)
        _store(records, n, snap)
        depression = history.store(n, time[n], snap)
        if n == time.size - 1:
            break
        sol = solve_ivp(
            make_rhs(depression),
            (time[n], time[n + 1]),
            y.ravel(),
            method=ivp_method,
            rtol=rtol,
            atol=atol,
        )
        if not sol.success:
            raise HistactError(None, f"{model.name}: solve_ivp failed: {sol.message}")
        y = sol.y[:, -1].reshape(shape)
    return states, records, history


class _HistoryRecorder:
    """Runs the unit's history modifier frame by frame and keeps its outputs."""

    def __init__(self, model, n_frames, n_trials, mtu_velocity):
        self.model = model
        self.mtu_velocity = mtu_velocity
        self.enabled = model.history is not None
        if self.enabled:
            self.state = model.history.initial_state()
            self.net_work = np.zeros((n_frames, n_trials))
            self.static = np.zeros((n_frames, n_trials))
            self.transient = np.zeros((n_frames, n_trials))

    def store(self, n, t, snap):
        if not self.enabled:
            return 0.0
        depression, self.state = _history_step(
            self.model, self.state, t, snap, self.mtu_velocity[n]
        )
        self.net_work[n] = depression.net_work
        self.static[n] = depression.static
        self.transient[n] = depression.transient
        return np.asarray(depression.total, dtype=float)


def _columns(model, length, drive_signal, states, records, history, n_trials):
    lce, act, ext = _split_state(model, np.moveaxis(states, 0, 1))
    columns = dict(records)
    columns["mtu_length"] = np.broadcast_to(length.values, (length.time.size, n_trials))
    columns["mtu_velocity"] = np.broadcast_to(_frame_rates(length), (length.time.size, n_trials))
    columns["drive"] = np.broadcast_to(drive_signal.values, (length.time.size, n_trials))
    columns["fiber_length"] = lce
    columns["activation_state"] = act
    columns["damped_extension"] = ext
    if history.enabled:
        columns["net_work"] = history.net_work
        columns["static_depression"] = history.static
        columns["transient_depression"] = history.transient
    return columns


# ----------------------------------------------------------------------------------------------
# Inverse activation
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InverseActivationResult:
    """Activation (and, with activation dynamics, its input) that reproduces a force record.

    With a history part (:func:`inverse_activation`): ``activation`` includes it,
    ``activation_no_history`` is the activation the same demanded force needs without it,
    ``history_force`` the history modification along the tendon (N, > 0 enhancement),
    ``work`` the work it is computed from (J; seed 001's W, or seed 000's W_net) and ``force``
    the unit's force (the demanded force plus the uncompensated ``(1 − c)·dF``).
    """

    time: np.ndarray
    activation: np.ndarray
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    activation_state: np.ndarray | None = None  # a' of seed 004 (where 0 < a < 1)
    excitation: np.ndarray | None = None
    stimulation_frequency: np.ndarray | None = None
    parameters: dict[str, Any] = field(default_factory=dict)
    activation_no_history: np.ndarray | None = None
    history_force: np.ndarray | None = None
    work: np.ndarray | None = None
    force: np.ndarray | None = None
    tendon_length: np.ndarray | None = None


@dataclass(frozen=True)
class _FiberState:
    """The fibre and tendon of a unit carrying a given force (whole trial)."""

    series_force: np.ndarray
    tendon_length: np.ndarray
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    cos_pennation: np.ndarray
    active_force: np.ndarray  # along the fibre: the force the contractile element must make
    force_length: np.ndarray


def _fiber_state(model: MuscleTendonUnit, time, lmt, force) -> _FiberState:
    """Seed 003 (Methods): the series element gives its length from the force, the fibre
    length is the unit's length minus it, the fibre velocity its derivative (a cubic spline)."""
    f0 = model.max_isometric_force
    on_fiber = model.passive_element is not None and model.passive_element.placement == "fiber"
    series_force = force
    if model.passive_element is not None and not on_fiber:
        series_force = force - f0 * model.passive_element.value(lmt)
    tendon = model.series_element.length(series_force)
    lce = model.fiber_length_from_along_tendon(lmt - tendon)
    velocity = CubicSpline(time, lce, axis=0)(time, 1)
    cos_phi = model.cos_pennation(lce)
    active_force = series_force / cos_phi - (
        f0 * model.passive_element.value(lce) if on_fiber else 0.0
    )
    fl = np.maximum(model.active_force_length.value(lce), 1e-300)
    return _FiberState(series_force, tendon, lce, velocity, cos_phi, active_force, fl)


def _solve_activation(model: MuscleTendonUnit, state: _FiberState, active_force, history_ratio):
    """The activation with ``a·F0·f_l·(f_v(v, a) + h) = active_force`` (``h`` a history force
    per unit activation over ``F0·f_l``): in closed form for a force-velocity part that offers
    ``activation_for_force`` (Thelen), else by bisection on [0, 2]; values above 1 show a force
    the unit cannot produce (capped at 2, as the bisection's range)."""
    f0 = model.max_isometric_force
    fl = state.force_length
    velocity = state.fiber_velocity
    floor = model.activation_floor
    h = np.broadcast_to(np.asarray(history_ratio, dtype=float), np.shape(active_force))

    def produced(a):
        used = np.maximum(a, floor)  # the forward model's capacity uses the same floor
        return used * fl * f0 * (model.force_velocity.multiplier(velocity, used) + h)

    solver = getattr(model.force_velocity, "activation_for_force", None)
    activation = np.full(np.shape(active_force), np.nan)
    if solver is not None:
        activation = np.minimum(solver(velocity, active_force / (f0 * fl), h), 2.0)
    missing = np.isnan(activation)
    if missing.any():
        low = np.zeros(activation.shape)
        high = np.full(activation.shape, 2.0)
        for _ in range(64):
            middle = 0.5 * (low + high)
            short = produced(middle) < active_force
            low = np.where(short, middle, low)
            high = np.where(short, high, middle)
        activation = np.where(missing, 0.5 * (low + high), activation)
    if floor == 0.0:
        return np.where(active_force > 0.0, activation, 0.0)
    # Below the floor the forward model acts as if at the floor: report that value.
    return np.maximum(activation, floor)


def inverse_activation(
    model: MuscleTendonUnit,
    time,
    mtu_length,
    mtu_force,
    *,
    compensation: float = 1.0,
    iterations: int = 4,
) -> InverseActivationResult:
    """The activation for which ``model`` produces ``mtu_force`` (N) at ``mtu_length`` (m).

    Seed 003 (Methods): the series element gives its length from the force, the fibre length
    is the unit length minus it, the fibre velocity its derivative (here a cubic spline's), and
    the force-velocity and force-length relations are solved for the activation (in closed form
    for Thelen's force-velocity curve, :meth:`ThelenForceVelocity.activation_for_force`; by
    bisection on [0, 2] otherwise, so values above 1 show a force the model cannot produce).
    With activation dynamics the excitation follows by inverting them (Thelen: Eq. 1 branch by
    branch; Aplysia: Eq. 30 for u and Eq. 38 for the stimulation frequency). Arrays:
    (frames,) or (frames, trials), or (frames, muscles) for a unit whose parameters are arrays
    with one entry per muscle (:func:`histact.muscle.variants.thelen2003_stack`).

    With a history part (``model.history``) the force ``mtu_force`` is the one demanded (F*)
    and the activation is the one that meets it with the history term, seed 001 Eqs. (5)
    and (7): ``[(a·F_lv + F_passive)·cos α] + c·dF = F*`` with ``c = compensation`` in [0, 1]
    (1: the nervous system compensates the whole history effect, the paper's assumption; 0:
    not at all) and ``dF`` the history modification along the tendon:

    * :class:`~histact.muscle.parts.KosterinaWorkHistory`: ``dF = K_hist·W·a`` (Eq. 4) with
      ``a`` the unknown activation itself and ``W`` (Eq. 6) the unit's force times its fibre's
      lengthening velocity, summed from the first frame; the equation stays one closed-form
      root per branch of the force-velocity curve.
    * :class:`~histact.muscle.parts.McGowanForceDepression`: ``dF = −(ΔF_static + ΔF_trans)``
      of seed 000 Eqs. (1)-(6) (:func:`histact.muscle.depression.force_depression_series`),
      with the activity threshold applied to the activation without history.

    The unit then carries ``F* + (1 − c)·dF``, which sets its tendon and fibre lengths and so
    the work: for ``c < 1`` the fibre state, the work and the activation are iterated
    ``iterations`` times from the state at F* (a fixed point; ``c = 1`` needs one pass).
    """
    if model.damped_series is not None:
        raise HistactError(
            None, f"{model.name}: inverse activation with a damped series part is not implemented"
        )
    if not 0.0 <= compensation <= 1.0:
        raise HistactError(None, f"compensation must be within [0, 1], not {compensation}")
    time = _check_time(time)
    lmt = np.asarray(mtu_length, dtype=float)
    force = np.asarray(mtu_force, dtype=float)
    lmt, force = np.broadcast_arrays(lmt, force)
    if lmt.shape[0] != time.size:
        raise HistactError(None, f"mtu_force has {lmt.shape[0]} frames, time has {time.size}")
    demanded = _fiber_state(model, time, lmt, force)
    activation = _solve_activation(model, demanded, demanded.active_force, 0.0)
    state = demanded
    no_history = dF = work = total = None
    history = model.history
    if history is not None:
        no_history = activation
        f0 = model.max_isometric_force
        c = float(compensation)
        total = force
        for _ in range(1 if c == 1.0 else max(int(iterations), 1)):
            state = demanded if total is force else _fiber_state(model, time, lmt, total)
            capacity = f0 * state.force_length * state.cos_pennation
            if isinstance(history, KosterinaWorkHistory):
                work = history.work(time, total, state.fiber_velocity)
                ratio = c * np.asarray(history.k_hist, dtype=float) * work / capacity
                activation = _solve_activation(model, state, state.active_force, ratio)
                dF = history.modification(work, activation)
            elif isinstance(history, McGowanForceDepression):
                if history.work_on == "mtu":
                    work_force, velocity = total, CubicSpline(time, lmt, axis=0)(time, 1)
                else:
                    work_force, velocity = (
                        state.series_force / state.cos_pennation,
                        (state.fiber_velocity),
                    )
                series = history.series(time, no_history, velocity, total, work_force)
                dF = -series.total
                work = series.net_work
                target = state.active_force - c * dF / state.cos_pennation
                activation = _solve_activation(model, state, target, 0.0)
            else:
                raise HistactError(
                    None,
                    f"{model.name}: inverse activation with a {type(history).__name__} history "
                    "part is not implemented",
                )
            total = force + (1.0 - c) * dF

    state_out = excitation = frequency = None
    dynamics = model.activation_dynamics
    if dynamics is not None and hasattr(dynamics, "prior_activation"):
        inside = (activation > 0.0) & (activation < 1.0)
        state_out = np.where(inside, dynamics.prior_activation(activation), np.nan)
        rate = CubicSpline(time, dynamics.prior_activation(activation), axis=0)(time, 1)
        excitation = np.where(inside, dynamics.excitation(state_out, rate), np.nan)
    elif dynamics is not None:
        rate = CubicSpline(time, activation, axis=0)(time, 1)
        excitation = dynamics.excitation(activation, rate)
        state_out = activation
    if excitation is not None and model.stimulation is not None:
        frequency = model.stimulation.frequency(excitation)
    parameters = model.describe()
    if history is not None:
        parameters["compensation"] = float(compensation)
    return InverseActivationResult(
        time=time,
        activation=activation,
        fiber_length=state.fiber_length,
        fiber_velocity=state.fiber_velocity,
        activation_state=state_out,
        excitation=excitation,
        stimulation_frequency=frequency,
        parameters=parameters,
        activation_no_history=no_history,
        history_force=dF,
        work=work,
        force=total,
        tendon_length=state.tendon_length,
    )
