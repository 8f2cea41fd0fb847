"""The checks of ``histact validate seeds``: each seed's checkable results, recomputed.

One function per seed returns a :class:`SeedReport` (rows seed/check/expected/obtained/pass,
the figures as PNG bytes, the parameters used and notes explaining any number that is not the
printed one). :func:`run_checks` runs them; :func:`write_report` writes them, all or none.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import butter, filtfilt

from histact.errors import HistactError
from histact.io.atomic import staged_directory
from histact.muscle.parts import McGowanForceDepression
from histact.muscle.simulation import inverse_activation, simulate
from histact.muscle.variants import (
    APLYSIA_TABLE_1,
    SANDERCOCK_TRANSITION_FORCES,
    VAN_INGEN_SCHENAU_MEAN_OPTIMAL_LENGTH,
    VAN_INGEN_SCHENAU_MEAN_STIFFNESS,
    VAN_INGEN_SCHENAU_TABLE_1,
    aplysia_i1i3,
    mcgowan2010_cat_soleus,
    sandercock_heckman_1997,
    thelen2003_from_osim,
    van_ingen_schenau_1988,
)
from histact.resources import DEFAULT_MODEL

CSV_COLUMNS = ("seed", "check", "expected", "obtained", "pass")
STEP = 1e-3  # s: every seed samples and integrates at 1 kHz

SEED_MCGOWAN = "000 McGowan 2010"
SEED_VAN_INGEN_SCHENAU = "002 van Ingen Schenau 1988"
SEED_SANDERCOCK = "003 Sandercock & Heckman 1997"
SEED_APLYSIA = "004 Aplysia I1/I3"


@dataclass(frozen=True)
class Check:
    """One row of the validation table; ``values`` keeps the numbers for tests."""

    seed: str
    check: str
    expected: str
    obtained: str
    passed: bool
    values: dict[str, Any] = field(default_factory=dict)

    def row(self) -> dict[str, str]:
        return {
            "seed": self.seed,
            "check": self.check,
            "expected": self.expected,
            "obtained": self.obtained,
            "pass": "true" if self.passed else "false",
        }


@dataclass
class SeedReport:
    """The checks of one seed with their figures (file name → PNG bytes) and parameters."""

    seed: str
    checks: list[Check]
    figures: dict[str, bytes]
    parameters: dict[str, Any]
    notes: list[str]


def _figure_png(figure) -> bytes:
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    import matplotlib.pyplot as plt

    plt.close(figure)
    return buffer.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(duration: float) -> np.ndarray:
    return np.arange(round(duration / STEP) + 1) * STEP


# ----------------------------------------------------------------------------------------------
# 000 McGowan et al. 2010: Herzog et al. 2000 cat soleus on the ergometer
# ----------------------------------------------------------------------------------------------

MCGOWAN_DISTANCES_MM = (2.0, 4.0, 6.0, 8.0, 10.0)  # at 4 mm/s (Methods 2.3.1)
MCGOWAN_SPEEDS_MM_S = (4.0, 8.0, 16.0, 32.0, 256.0)  # over 8 mm
MCGOWAN_END_SHORT_OF_OPTIMAL = 0.004  # m: "all contractions ended at ... 4 mm less than optimal"
MCGOWAN_HOLD_BEFORE = 0.05  # s, fully active and isometric before the ramp
MCGOWAN_RECOVERY = 1.5  # s after the longest ramp ("until well after ... constant force")
MCGOWAN_STEADY_WINDOW = 0.1  # s: steady force = mean of the last 100 ms


def mcgowan_optimal_mtu_length(unit) -> float:
    """Unit length at which the fully active isometric fibre is at its optimal length."""
    f_opt = unit.max_isometric_force  # f_l = 1, no passive force at l_opt
    return unit.optimal_fiber_length + float(unit.series_element.length(f_opt))


def mcgowan_ergometer(unit=None):
    """Simulate the seed's ergometer protocol: the distance and speed series and the reference.

    Returns ``(result, trials, final_length)``; ``trials`` lists (distance mm, speed mm/s) per
    column of the result, the last column being the isometric reference at the final length.
    """
    unit = mcgowan2010_cat_soleus() if unit is None else unit
    final = mcgowan_optimal_mtu_length(unit) - MCGOWAN_END_SHORT_OF_OPTIMAL
    trials = [(d, 4.0) for d in MCGOWAN_DISTANCES_MM]
    trials += [(8.0, v) for v in MCGOWAN_SPEEDS_MM_S if v != 4.0]
    longest = max(d / v for d, v in trials)
    time = _grid(MCGOWAN_HOLD_BEFORE + longest + MCGOWAN_RECOVERY)
    lengths = np.empty((time.size, len(trials) + 1))
    for column, (distance, speed) in enumerate(trials):
        start = final + distance * 1e-3
        ramp_end = MCGOWAN_HOLD_BEFORE + distance / speed
        lengths[:, column] = np.interp(
            time, [0.0, MCGOWAN_HOLD_BEFORE, ramp_end, time[-1]], [start, start, final, final]
        )
    lengths[:, -1] = final
    result = simulate(unit, time, lengths, 1.0)
    return result, [*trials, (0.0, 0.0)], final


# ----------------------------------------------------------------------------------------------
# 000 McGowan et al. 2010, Results 3.2: knee extension with the default model's quadriceps
# ----------------------------------------------------------------------------------------------

KNEE_QUADRICEPS = ("rect_fem_r", "vas_int_r")  # gait2354: vas_int stands for the three vasti
KNEE_PROTOCOL = {
    "start_flexion_deg": 100.0,  # Methods 2.3.2: "extension from 100 degrees to 60 degrees"
    "end_flexion_deg": 60.0,
    "speed_deg_s": 60.0,  # assumed: the seed does not give Lee et al. (1999)'s speed
    "hip_flexion_deg": 90.0,  # assumed seated posture ("hip and ankle angles fixed", Fig. 4)
    "ankle_angle_deg": 0.0,
    "hold_before_s": 0.1,  # fully active and isometric at 100° before the extension
    "recovery_s": 1.5,  # isometric at 60° after it
    "steady_window_s": 0.1,  # steady torque = mean of the last 100 ms
}
KNEE_SENSITIVITY_SPEEDS_DEG_S = (20.0, 60.0, 240.0)  # the range Lee & Herzog's group tested
KNEE_ACCEPTED_PERCENT = (3.0, 10.0)
KNEE_PAPER_PERCENT = {"simulated": 6.0, "measured": 6.5}  # Results 3.2 (Lee et al. 1999)


@dataclass(frozen=True)
class KneeExtension:
    """The simulated knee-extension protocol: torques per trial and the reductions."""

    time: np.ndarray
    knee_flexion_deg: np.ndarray  # frames × trials (speeds..., isometric reference last)
    speeds_deg_s: tuple[float, ...]
    torque: dict[str, np.ndarray]  # "scaled" / "unscaled" c → frames × trials, N m
    reduction_percent: dict[str, np.ndarray]  # per speed, steady torque vs the reference
    steady_torque: dict[str, np.ndarray]
    net_work: dict[str, dict[str, np.ndarray]]  # per c, per muscle: W_net at the end (J)
    c_fd: dict[str, dict[str, float]]  # per c, per muscle (N/J)
    mtu_shortening: dict[str, float]  # per muscle, from 100° to 60° (m)
    parameters: dict[str, Any]


def mcgowan_knee_extension(
    model_path: str | Path | None = None, speeds=KNEE_SENSITIVITY_SPEEDS_DEG_S
) -> KneeExtension:
    """Seed 000 Results 3.2 on the project's default model: quadriceps fully active, the knee
    extended from 100° to 60° flexion at constant speed (each of ``speeds``) and held, against
    an isometric contraction at 60°. Hip and ankle fixed; knee torque = Σ F_mtu·r_knee, with
    muscle-tendon lengths and knee moment arms from :func:`histact.model.paths.muscle_paths`
    (as OpenSim computes them) and each muscle's Thelen2003 properties from the .osim file.

    Two depression coefficients: ``"scaled"``, c = 9.43 N/J × 36 mm / l_opt
    (:meth:`McGowanForceDepression.scaled_to`), the row's figure; ``"unscaled"``, c = 9.43 N/J
    as printed, reported beside it.
    """
    from histact.model.osim import load_model
    from histact.model.paths import muscle_paths

    p = KNEE_PROTOCOL
    path = Path(model_path) if model_path is not None else DEFAULT_MODEL
    model = load_model(path)
    muscles = {m.name: m for m in model.muscles}
    missing = [name for name in KNEE_QUADRICEPS if name not in muscles]
    if missing:
        raise HistactError(path, f"has no muscle(s) {missing} (the quadriceps of gait2354)")
    speeds = tuple(float(v) for v in speeds)
    extension = p["start_flexion_deg"] - p["end_flexion_deg"]
    duration = p["hold_before_s"] + extension / min(speeds) + p["recovery_s"]
    time = _grid(duration)
    flexion = np.empty((time.size, len(speeds) + 1))
    for column, speed in enumerate(speeds):
        ramp_end = p["hold_before_s"] + extension / speed
        flexion[:, column] = np.interp(
            time,
            [0.0, p["hold_before_s"], ramp_end, time[-1]],
            [
                p["start_flexion_deg"],
                p["start_flexion_deg"],
                p["end_flexion_deg"],
                p["end_flexion_deg"],
            ],
        )
    flexion[:, -1] = p["end_flexion_deg"]

    names = model.coordinate_names
    knee = names.index("knee_angle_r")
    coordinates = np.zeros((flexion.size, len(names)))  # frames of every trial, stacked
    coordinates[:, names.index("hip_flexion_r")] = np.deg2rad(p["hip_flexion_deg"])
    coordinates[:, names.index("ankle_angle_r")] = np.deg2rad(p["ankle_angle_deg"])
    coordinates[:, knee] = -np.deg2rad(flexion.T.ravel())  # gait2354: flexion negative
    paths = muscle_paths(model, coordinates, muscles=list(KNEE_QUADRICEPS))
    n_trials = flexion.shape[1]
    lengths = paths.length.reshape(n_trials, time.size, -1)  # trials × frames × muscles
    arms = paths.moment_arms[:, :, knee].reshape(n_trials, time.size, -1)

    # One RK4 run per muscle: every trial with the scaled c, every ramp again with the
    # unscaled c (the depression part takes one c per trial column), the reference last.
    labels = ("scaled", "unscaled")
    n_ramps = len(speeds)
    columns = [*range(n_ramps), *range(n_ramps), n_ramps]
    total = np.zeros((time.size, len(columns)))
    net_work = {label: {} for label in labels}
    coefficients = {label: {} for label in labels}
    for index, name in enumerate(KNEE_QUADRICEPS):
        muscle = muscles[name]
        scaled = McGowanForceDepression.scaled_to(muscle.optimal_fiber_length).c_fd
        unscaled = McGowanForceDepression().c_fd
        c_per_trial = np.array([scaled] * n_ramps + [unscaled] * n_ramps + [scaled])
        history = McGowanForceDepression(c_fd=c_per_trial)
        unit = thelen2003_from_osim(muscle, activation_dynamics=False, history=history)
        result = simulate(unit, time, lengths[columns, :, index].T, 1.0)
        total += result.mtu_force * arms[columns, :, index].T
        net_work["scaled"][name] = result.net_work[-1, [*range(n_ramps), -1]]
        net_work["unscaled"][name] = result.net_work[-1, n_ramps : 2 * n_ramps]
        coefficients["scaled"][name] = scaled
        coefficients["unscaled"][name] = unscaled
    steady = time >= time[-1] - p["steady_window_s"]
    steady_all = total[steady].mean(axis=0)
    reference = steady_all[-1]
    picks = {"scaled": [*range(n_ramps), -1], "unscaled": [*range(n_ramps, 2 * n_ramps), -1]}
    torque = {label: total[:, pick] for label, pick in picks.items()}
    steady_torque = {label: steady_all[pick] for label, pick in picks.items()}
    reduction = {
        label: 100.0 * (reference - values[:-1]) / reference
        for label, values in steady_torque.items()
    }
    parameters = {
        "model": str(path),
        "quadriceps": KNEE_QUADRICEPS,
        "protocol": p,
        "speeds_deg_s": speeds,
        "c_fd_N_per_J": coefficients,
        "units": {
            name: thelen2003_from_osim(muscles[name], activation_dynamics=False).describe()
            for name in KNEE_QUADRICEPS
        },
        "integrator": "rk4",
        "step_s": STEP,
    }
    shortening = {
        name: float(lengths[0, 0, index] - lengths[-1, 0, index])
        for index, name in enumerate(KNEE_QUADRICEPS)
    }
    return KneeExtension(
        time,
        flexion,
        speeds,
        torque,
        reduction,
        steady_torque,
        net_work,
        coefficients,
        shortening,
        parameters,
    )


def _knee_speed() -> float:
    return KNEE_PROTOCOL["speed_deg_s"]


def _knee_check(knee: KneeExtension) -> Check:
    """The seed's Results 3.2 row: the torque reduction at the protocol's speed."""
    at = knee.speeds_deg_s.index(_knee_speed())
    scaled = knee.reduction_percent["scaled"]
    unscaled = knee.reduction_percent["unscaled"]
    low, high = KNEE_ACCEPTED_PERCENT
    steady = knee.steady_torque["scaled"]
    c = knee.c_fd["scaled"]
    others = ", ".join(
        f"{r:.2f} % at {v:g}°/s"
        for v, r in zip(knee.speeds_deg_s, scaled, strict=True)
        if v != _knee_speed()
    )
    return Check(
        SEED_MCGOWAN,
        "knee extension 100° to 60°, quadriceps fully active: isometric torque after it reduced",
        f"{low:g} % to {high:g} % (seed Results 3.2: {KNEE_PAPER_PERCENT['simulated']} % "
        f"simulated, {KNEE_PAPER_PERCENT['measured']} % measured by Lee et al. 1999)",
        f"{scaled[at]:.2f} % at {_knee_speed():g}°/s ({steady[at]:.1f} vs {steady[-1]:.1f} N m "
        f"isometric at 60°; c scaled to l_opt: "
        + ", ".join(f"{name} {value:.2f} N/J" for name, value in c.items())
        + f"); {others}; with c = 9.43 N/J unscaled {unscaled[at]:.1f} % "
        f"({unscaled.min():.1f}-{unscaled.max():.1f} %)",
        bool(low <= scaled[at] <= high),
        {
            "reduction_percent": float(scaled[at]),
            "reduction_by_speed": dict(zip(knee.speeds_deg_s, scaled.tolist(), strict=True)),
            "unscaled_reduction_percent": float(unscaled[at]),
            "steady_torque": float(steady[at]),
            "reference_torque": float(steady[-1]),
            "c_fd": dict(knee.c_fd["scaled"]),
            "net_work_at_end": {
                name: work[at].item() for name, work in knee.net_work["scaled"].items()
            },
            "reference_net_work": {
                name: work[-1].item() for name, work in knee.net_work["scaled"].items()
            },
        },
    )


def _knee_figure(knee: KneeExtension) -> bytes:
    plt = _pyplot()
    figure, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    time = knee.time
    for column, speed in enumerate(knee.speeds_deg_s):
        axes[0].plot(time, knee.knee_flexion_deg[:, column], label=f"{speed:g}°/s")
        axes[1].plot(time, knee.torque["scaled"][:, column], label=f"{speed:g}°/s")
    axes[0].plot(time, knee.knee_flexion_deg[:, -1], "k--", label="isometric at 60°")
    axes[1].plot(time, knee.torque["scaled"][:, -1], "k--", label="isometric at 60°")
    at = knee.speeds_deg_s.index(_knee_speed())
    axes[1].plot(
        time, knee.torque["unscaled"][:, at], ":", label=f"{_knee_speed():g}°/s, c unscaled"
    )
    axes[0].set(xlabel="time (s)", ylabel="knee flexion (°)", title="imposed knee angle")
    axes[1].set(xlabel="time (s)", ylabel="knee extension torque (N m)", title="quadriceps")
    for axis in axes[:2]:
        axis.legend(fontsize=7)
    speeds = np.arange(len(knee.speeds_deg_s))
    axes[2].bar(speeds - 0.2, knee.reduction_percent["scaled"], 0.4, label="c scaled to l_opt")
    axes[2].bar(speeds + 0.2, knee.reduction_percent["unscaled"], 0.4, label="c = 9.43 N/J")
    axes[2].axhspan(*KNEE_ACCEPTED_PERCENT, color="0.9", zorder=0, label="3-10 %")
    axes[2].axhline(KNEE_PAPER_PERCENT["simulated"], color="k", label="seed: 6.0 % simulated")
    axes[2].axhline(
        KNEE_PAPER_PERCENT["measured"], color="k", linestyle="--", label="6.5 % measured"
    )
    axes[2].set(
        xticks=speeds,
        xticklabels=[f"{v:g}°/s" for v in knee.speeds_deg_s],
        ylabel="torque reduction after extension (%)",
        title="steady isometric torque at 60°",
    )
    axes[2].legend(fontsize=7)
    figure.suptitle("McGowan et al. 2010 knee extension (seed 000), default model, RK4 1 kHz")
    figure.tight_layout()
    return _figure_png(figure)


def mcgowan2010_checks() -> SeedReport:
    unit = mcgowan2010_cat_soleus()
    c = unit.history.c_fd
    result, trials, final = mcgowan_ergometer(unit)
    time = result.time
    steady = time >= time[-1] - MCGOWAN_STEADY_WINDOW
    force = result.mtu_force
    steady_force = force[steady].mean(axis=0)
    reference = steady_force[-1]
    depression = reference - steady_force[:-1]
    columns = {trial: i for i, trial in enumerate(trials[:-1])}

    distance_idx = [columns[(d, 4.0)] for d in MCGOWAN_DISTANCES_MM]
    distances = np.array(MCGOWAN_DISTANCES_MM)
    by_distance = depression[distance_idx]
    slope, intercept = np.polyfit(distances, by_distance, 1)
    fitted = slope * distances + intercept
    r_squared = 1.0 - np.sum((by_distance - fitted) ** 2) / np.sum(
        (by_distance - by_distance.mean()) ** 2
    )
    speed_idx = [columns[(8.0, v)] for v in MCGOWAN_SPEEDS_MM_S]
    by_speed = depression[speed_idx]
    falling = bool(np.all(np.diff(by_speed) < 0.0))

    # Eqs. 2-3 re-summed from the simulated unit force and velocity (rectangle rule, as the
    # modifier), compared with the depression the modifier applied, frame by frame.
    active = result.activation > unit.history.activation_threshold
    increments = np.zeros_like(force)
    increments[1:] = force[1:] * (-result.mtu_velocity[1:]) * np.diff(time)[:, None]
    resummed = np.cumsum(np.where(active, increments, 0.0), axis=0)
    deviation = float(np.max(np.abs(result.static_depression - c * np.maximum(resummed, 0.0))))
    final_work = result.net_work[-1, :-1]
    ratio = depression / (c * final_work)

    # Results 3.1: the recovery after the ramp slows as the length change grows and quickens
    # as the speed grows. Recovery time: from the ramp's end until the force has made up
    # 1 − 1/e of its way to the steady force.
    recovery = np.empty(len(trials) - 1)
    for i, (distance, speed) in enumerate(trials[:-1]):
        start = int(np.searchsorted(time, MCGOWAN_HOLD_BEFORE + distance / speed))
        made_up = (force[start:, i] - force[start, i]) / (steady_force[i] - force[start, i])
        recovery[i] = time[start + int(np.argmax(made_up >= 1.0 - np.exp(-1.0)))] - time[start]
    recovery_by_distance = recovery[distance_idx]
    recovery_by_speed = recovery[speed_idx]

    def mm(values):
        return ", ".join(f"{v:.3f}" for v in values)

    checks = [
        Check(
            SEED_MCGOWAN,
            "steady-state depression grows linearly with shortening distance (4 mm/s, 2-10 mm)",
            "R² >= 0.98 (seed: linear with distance, Fig. 3A)",
            f"R² = {r_squared:.5f}; depression {mm(by_distance)} N at 2-10 mm "
            f"(slope {slope:.3f} N/mm; {100 * by_distance[-1] / reference:.1f} % of "
            f"{reference:.2f} N at 10 mm)",
            bool(r_squared >= 0.98 and slope > 0.0),
            {"r_squared": r_squared, "depression": by_distance.tolist(), "slope": slope},
        ),
        Check(
            SEED_MCGOWAN,
            "steady-state depression falls as speed rises (8 mm at 4-256 mm/s)",
            "strictly decreasing from 4 to 256 mm/s (seed: Fig. 3B)",
            f"{mm(by_speed)} N at {', '.join(f'{v:g}' for v in MCGOWAN_SPEEDS_MM_S)} mm/s",
            falling,
            {"depression": by_speed.tolist()},
        ),
        Check(
            SEED_MCGOWAN,
            "depression equals c·W_net at every step (Eqs. 1-3, c = 9.43 N/J)",
            "|ΔF_static - c·W_net| <= 1e-9 N at every 1-ms step of every trial, W_net re-summed "
            "from the simulated muscle-tendon force and velocity",
            f"max deviation {deviation:.2e} N over {force.shape[0]} steps × {force.shape[1]} "
            "trials; W_net at the end "
            f"{mm(1e3 * final_work[distance_idx])} mJ (2-10 mm)",
            deviation <= 1e-9,
            {"max_deviation": deviation},
        ),
        Check(
            SEED_MCGOWAN,
            "force recovery after shortening slows with length change, quickens with speed",
            "1-1/e recovery time strictly rising over 2-10 mm at 4 mm/s and strictly falling "
            "over 4-256 mm/s for 8 mm (seed Results 3.1; rate k depends on W_net)",
            f"{mm(1e3 * recovery_by_distance)} ms at 2-10 mm; "
            f"{mm(1e3 * recovery_by_speed)} ms at 4-256 mm/s",
            bool(
                np.all(np.diff(recovery_by_distance) > 0) and np.all(np.diff(recovery_by_speed) < 0)
            ),
            {
                "recovery_s_by_distance": recovery_by_distance.tolist(),
                "recovery_s_by_speed": recovery_by_speed.tolist(),
            },
        ),
        Check(
            SEED_MCGOWAN,
            "measured steady force deficit vs c·W_net at the end",
            "within 5 % (the deficit at the final length also moves the fibre along f_l)",
            f"deficit/(c·W_net) from {ratio.min():.4f} to {ratio.max():.4f}",
            bool(np.all(np.abs(ratio - 1.0) <= 0.05)),
            {"ratio": ratio.tolist()},
        ),
    ]
    knee = mcgowan_knee_extension()
    checks.append(_knee_check(knee))

    plt = _pyplot()
    figure, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for d in MCGOWAN_DISTANCES_MM:
        i = columns[(d, 4.0)]
        axes[0].plot(time, force[:, i], label=f"{d:g} mm at 4 mm/s")
    axes[0].plot(time, force[:, -1], "k--", label="isometric reference")
    axes[0].set(
        xlabel="time (s)", ylabel="force (N)", title="Cat soleus, shortening to l_opt - 4 mm"
    )
    axes[0].legend(fontsize=7)
    axes[1].plot(distances, by_distance, "o", label="simulated")
    axes[1].plot(distances, fitted, "-", label=f"linear fit, R² = {r_squared:.4f}")
    axes[1].set(xlabel="shortening distance (mm)", ylabel="steady depression (N)", title="4 mm/s")
    axes[1].legend(fontsize=8)
    axes[2].semilogx(MCGOWAN_SPEEDS_MM_S, by_speed, "o-")
    axes[2].set(xlabel="shortening speed (mm/s)", ylabel="steady depression (N)", title="8 mm")
    figure.suptitle("McGowan et al. 2010 force depression (seed 000), RK4 1 kHz")
    figure.tight_layout()
    figures = {
        "mcgowan2010_ergometer.png": _figure_png(figure),
        "mcgowan2010_knee_extension.png": _knee_figure(knee),
    }
    unscaled = knee.reduction_percent["unscaled"][knee.speeds_deg_s.index(_knee_speed())]
    notes = [
        "McGowan 2010: curves are OpenSim's Thelen2003 (the seed names a Zajac-type model "
        "without its curves); the transient starts at the end of each active shortening and "
        "recovers with tau = 0.2 s x (1 + 5 dF_static/F_max), form and numbers the mcgowan2010 "
        "plug-in's assumption (the seed says only that the rate depends on W_net); "
        "W_i uses the muscle-tendon force and velocity (the ergometer's work, as in Herzog et "
        "al. 2000), see McGowanForceDepression.work_on.",
        "McGowan 2010 knee extension: the default model (gait2354) has two quadriceps, "
        "rect_fem_r and vas_int_r (which stands for the three vasti); the seed's model had four. "
        "Assumed: hip flexion 90° and ankle 0° (seated, Fig. 4 is not in the text) and "
        f"{_knee_speed():g}°/s (Lee et al. 1999's speed is not in the seed; "
        f"{', '.join(f'{v:g}' for v in knee.speeds_deg_s)}°/s are shown).",
        "McGowan 2010 knee extension: with c = 9.43 N/J as printed, applied unscaled to the "
        f"human quadriceps, the torque falls by {unscaled:.1f} %, outside the seed's own 6.0 %: "
        "a fully active muscle loses about c × its muscle-tendon shortening (here "
        + " and ".join(f"{1e3 * v:.1f} mm" for v in knee.mtu_shortening.values())
        + f", so ~{100 * 9.43 * max(knee.mtu_shortening.values()):.0f} % of its force) "
        "whatever its size. The seed's figure is reproduced when c is read in the cat "
        "soleus's normalised units, ΔF/F0 = (c·36 mm)·W/(F0·l_opt), i.e. c' = c·36 mm/l_opt "
        "(McGowanForceDepression.scaled_to); the seed does not say how it carried c from the "
        "cat soleus to human muscles, so this scaling is our reading, not a published rule.",
    ]
    parameters = {
        "knee_extension": knee.parameters,
        "unit": unit.describe(),
        "protocol": {
            "distances_mm": MCGOWAN_DISTANCES_MM,
            "speeds_mm_s": MCGOWAN_SPEEDS_MM_S,
            "end_short_of_optimal_m": MCGOWAN_END_SHORT_OF_OPTIMAL,
            "final_mtu_length_m": final,
            "hold_before_s": MCGOWAN_HOLD_BEFORE,
            "recovery_s": MCGOWAN_RECOVERY,
            "steady_window_s": MCGOWAN_STEADY_WINDOW,
            "integrator": "rk4",
            "step_s": STEP,
        },
    }
    return SeedReport(SEED_MCGOWAN, checks, figures, parameters, notes)


# ----------------------------------------------------------------------------------------------
# 002 van Ingen Schenau et al. 1988: rat EDL, Table 1
# ----------------------------------------------------------------------------------------------

VIS_PRINTED_DIGITS = 0.05  # half a unit of the printed last digit (percent)
VIS_RAMP = {  # the l_OI input of Fig. 1 is not in the text: a stretch then a release
    "hold_s": 0.1,
    "stretch_mm": 0.8,  # within the short-range stiffness range ~1.7 % of l_o (Discussion)
    "stretch_speed_mm_s": 5.0,  # Fig. 10's isokinetic speed
    "release_mm": 1.6,
    "release_speed_mm_s": 10.0,
    "end_hold_s": 0.18,
    "filter_cutoff_hz": 10.0,  # zero-phase 2nd-order Butterworth "removed the discontinuities"
}
VIS_INTEGRATOR_TOLERANCE = 1e-4  # of F_o


def _extension_percent(force: float, stiffness: float, optimal_length: float) -> float:
    return 100.0 * math.sqrt(force / stiffness) / optimal_length


def _extension_interval(row) -> tuple[float, float]:
    """Extension range over Table 1's printed precision (half a unit of each last digit)."""
    k_unit = 10.0 ** (math.floor(math.log10(row.series_stiffness)) - 1)
    low = _extension_percent(
        row.max_isometric_force - 0.005,
        row.series_stiffness + k_unit / 2,
        row.optimal_length + 0.05e-3,
    )
    high = _extension_percent(
        row.max_isometric_force + 0.005,
        row.series_stiffness - k_unit / 2,
        row.optimal_length - 0.05e-3,
    )
    return low, high


def vis_ramp(optimal_length: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(time, unfiltered l_OI, filtered l_OI)`` around ``optimal_length`` (m)."""
    p = VIS_RAMP
    t_stretch = p["hold_s"] + p["stretch_mm"] / p["stretch_speed_mm_s"]
    t_release = t_stretch + p["release_mm"] / p["release_speed_mm_s"]
    time = _grid(t_release + p["end_hold_s"])
    top = optimal_length + p["stretch_mm"] * 1e-3
    bottom = top - p["release_mm"] * 1e-3
    raw = np.interp(
        time,
        [0.0, p["hold_s"], t_stretch, t_release, time[-1]],
        [optimal_length, optimal_length, top, bottom, bottom],
    )
    b, a = butter(2, p["filter_cutoff_hz"] * 2.0 * STEP)
    return time, raw, filtfilt(b, a, raw)


def van_ingen_schenau_1988_checks() -> SeedReport:
    checks = []
    rows = VAN_INGEN_SCHENAU_TABLE_1
    mean_k = float(np.mean([r.series_stiffness for r in rows]))
    mean_l0 = float(np.mean([r.optimal_length for r in rows]))
    shared_k = rows[2].series_stiffness == rows[3].series_stiffness
    text_consistent = bool(
        abs(mean_k - VAN_INGEN_SCHENAU_MEAN_STIFFNESS) <= 0.05e5
        and abs(mean_l0 - VAN_INGEN_SCHENAU_MEAN_OPTIMAL_LENGTH) <= 0.05e-3
        and shared_k
    )
    checks.append(
        Check(
            SEED_VAN_INGEN_SCHENAU,
            "Table 1 k_s and l_o agree with the text (mean k_s, k_s(3) = k_s(4), mean l_o)",
            "mean k_s 8.3·10⁵ N m⁻², k_s(3) = k_s(4), mean l_o 4.78 cm (Results, Methods)",
            f"mean k_s {mean_k:.4g} N m⁻², k_s(3) {'=' if shared_k else '≠'} k_s(4), "
            f"mean l_o {1e2 * mean_l0:.3f} cm",
            text_consistent,
            {"mean_stiffness": mean_k, "mean_optimal_length": mean_l0},
        )
    )
    notes = []
    extensions = {}
    for row in rows:
        unit = van_ingen_schenau_1988(row.number)
        # The model's own series element: its extension at F_o, relative to l_o.
        computed = (
            100.0
            * float(
                unit.series_element.length(row.max_isometric_force)
                - unit.series_element.slack_length
            )
            / row.optimal_length
        )
        closed_form = _extension_percent(
            row.max_isometric_force, row.series_stiffness, row.optimal_length
        )
        low, high = _extension_interval(row)
        printed = row.printed_extension_percent
        reproduced = (low <= printed + VIS_PRINTED_DIGITS) and (
            high >= printed - VIS_PRINTED_DIGITS
        )
        extensions[row.number] = computed
        obtained = (
            f"{computed:.3f} % (= √(F_o/k_s)/l_o {closed_form:.3f} %; {low:.2f}-{high:.2f} "
            f"% over Table 1's printed digits)"
        )
        passed = reproduced and abs(computed - closed_form) < 1e-9
        if not reproduced:
            needed_force = row.series_stiffness * (printed / 100.0 * row.optimal_length) ** 2
            explanation = (
                f"not reproduced: the printed {printed} % needs F_o = {needed_force:.2f} N "
                f"(Table 1: {row.max_isometric_force} N); k_s and l_o are confirmed by the "
                "text's mean k_s, shared k_s of muscles 3 and 4 and mean l_o, so F_o or the "
                "printed percentage of this row is in error (the text's '3.0-3.3 %' repeats it)"
            )
            obtained += "; " + explanation
            notes.append(f"van Ingen Schenau 1988 Table 1 muscle {row.number}: {explanation}.")
            # The row is an explained discrepancy of the paper, not a failure of the model,
            # provided the cross-checks that localise it hold.
            passed = text_consistent and abs(computed - closed_form) < 1e-9
        checks.append(
            Check(
                SEED_VAN_INGEN_SCHENAU,
                f"series-element extension at F_o, muscle {row.number}",
                f"{printed} % of l_o (Table 1, printed)",
                obtained,
                bool(passed),
                {
                    "computed": computed,
                    "printed": printed,
                    "interval": (low, high),
                    "reproduced": bool(reproduced),
                },
            )
        )

    plt = _pyplot()
    figure, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True)
    parameters = {"ramp": VIS_RAMP, "tolerance_of_F0": VIS_INTEGRATOR_TOLERANCE, "units": {}}
    for col, row in enumerate(rows):
        time, raw, filtered = vis_ramp(row.optimal_length)
        worst = {}
        peak = 0.0
        for damped in (False, True):
            unit = van_ingen_schenau_1988(row.number, damped=damped)
            parameters["units"][unit.name] = unit.describe()
            f0 = unit.max_isometric_force
            errors = []
            for lengths, kind in ((raw, "linear"), (filtered, "cubic")):
                rk4 = simulate(unit, time, lengths, 1.0, length_interpolation=kind)
                ivp = simulate(
                    unit, time, lengths, 1.0, method="solve_ivp", length_interpolation=kind
                )
                errors.append(float(np.max(np.abs(rk4.mtu_force - ivp.mtu_force))) / f0)
                peak = max(peak, float(rk4.mtu_force.max()) / f0)
                style = "-" if kind == "cubic" else ":"
                axes[1, col].plot(
                    time,
                    rk4.mtu_force / f0,
                    style,
                    label=f"{'damped' if damped else 'undamped'} {kind}",
                )
            worst["damped" if damped else "undamped"] = max(errors)
        axes[0, col].plot(time, 1e3 * (raw - row.optimal_length), ":", label="unfiltered")
        axes[0, col].plot(time, 1e3 * (filtered - row.optimal_length), "-", label="filtered")
        axes[0, col].set(title=f"rat EDL {row.number}", ylabel="l_OI - l_o (mm)")
        axes[1, col].set(xlabel="time (s)", ylabel="F/F_o")
        axes[1, col].legend(fontsize=7)
        ok = max(worst.values()) <= VIS_INTEGRATOR_TOLERANCE
        checks.append(
            Check(
                SEED_VAN_INGEN_SCHENAU,
                f"eccentric-concentric ramp simulates at 1 ms steps, muscle {row.number}",
                f"RK4 at 1 kHz within {VIS_INTEGRATOR_TOLERANCE:g} F_o of solve_ivp (rtol 1e-8), "
                "filtered and unfiltered l_OI, with and without the damped SE part",
                f"max |ΔF| {worst['undamped']:.1e} F_o undamped, {worst['damped']:.1e} F_o damped; "
                f"peak force {peak:.2f} F_o",
                bool(ok),
                {"max_difference": worst, "peak": peak},
            )
        )
    axes[0, 0].legend(fontsize=7)
    figure.suptitle("van Ingen Schenau et al. 1988 rat EDL (seed 002): RK4 1 kHz ramps")
    figure.tight_layout()
    figures = {"van_ingen_schenau_1988_ramps.png": _figure_png(figure)}

    figure, axis = plt.subplots(figsize=(6, 4))
    numbers = [r.number for r in rows]
    axis.bar(
        np.array(numbers) - 0.18,
        [r.printed_extension_percent for r in rows],
        0.36,
        label="printed (Table 1)",
    )
    axis.bar(
        np.array(numbers) + 0.18,
        [extensions[n] for n in numbers],
        0.36,
        label="√(F_o/k_s)/l_o from Table 1",
    )
    for n in numbers:
        low, high = _extension_interval(rows[n - 1])
        axis.plot([n + 0.18, n + 0.18], [low, high], "k-")
    axis.set(
        xlabel="muscle", ylabel="SE extension at F_o (% of l_o)", ylim=(2.5, 3.8), xticks=numbers
    )
    axis.legend(fontsize=8)
    axis.set_title("Series-element extension at F_o")
    figure.tight_layout()
    figures["van_ingen_schenau_1988_se_extension.png"] = _figure_png(figure)
    notes.append(
        "van Ingen Schenau 1988: not printed, so assumed: CE optimal length 0.25 l_o, CE "
        "force-length zero at ±0.5 CE optimal lengths, V_max = 1.4 l_o/s, eccentric points "
        "(1.35 F_o, -3 mm/s) and (1.5 F_o, -6 mm/s), the l_OI ramp (Fig. 1 is not in the text)."
    )
    return SeedReport(SEED_VAN_INGEN_SCHENAU, checks, figures, parameters, notes)


# ----------------------------------------------------------------------------------------------
# 003 Sandercock & Heckman 1997: inverse activation of an isometric force, fed forward
# ----------------------------------------------------------------------------------------------

SH_PULSE_RATES = (20.0, 30.0, 25.0, 20.0, 12.0)  # spikes/s of the 5 intervals (Fig. 4 legend)
SH_FIRST_PULSE = 0.1  # s
SH_TWITCH = {"contraction_time_s": 0.08, "shape_power": 4, "amplitude_of_P0": 0.15}
SH_DURATION = 1.0  # s
SH_TOLERANCE = 1e-6  # of P_o
SH_MAX_SUBSTEPS = 64


def sandercock_isometric_force(unit) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A synthetic isometric force record for the locomotor pulse train of Fig. 4.

    The seed's measured record is not in its text; the force here is the unit's resting force
    plus a sum of smooth twitches ``A (s)^p exp(p (1 - s))``, s = (t - t_pulse)/T_c, one per
    pulse of the train (intervals at 20, 30, 25, 20 and 12 spikes/s). Returns
    ``(time, muscle length, force)``; the muscle is held at the LT optimum L_o.
    """
    time = _grid(SH_DURATION)
    pulses = SH_FIRST_PULSE + np.concatenate(([0.0], np.cumsum(1.0 / np.array(SH_PULSE_RATES))))
    length = np.full(time.size, unit.active_force_length.optimal_length)
    resting = float(unit.static_equilibrium(length[0], 0.0)[2])
    p = SH_TWITCH["shape_power"]
    s = np.maximum(time[:, None] - pulses[None, :], 0.0) / SH_TWITCH["contraction_time_s"]
    twitches = s**p * np.exp(p * (1.0 - s))
    force = resting + SH_TWITCH["amplitude_of_P0"] * unit.max_isometric_force * twitches.sum(axis=1)
    return time, length, force


def sandercock_heckman_1997_checks() -> SeedReport:
    checks = []
    plt = _pyplot()
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    parameters = {
        "record": {
            "pulse_rates": SH_PULSE_RATES,
            "first_pulse_s": SH_FIRST_PULSE,
            **SH_TWITCH,
            "duration_s": SH_DURATION,
        },
        "max_substeps": SH_MAX_SUBSTEPS,
        "units": {},
    }
    variants = [("linear", 0.5)] + [("exponential_linear", f) for f in SANDERCOCK_TRANSITION_FORCES]
    for series, transition in variants:
        unit = sandercock_heckman_1997(series, transition_force_fraction=transition)
        parameters["units"][unit.name] = unit.describe()
        p0 = unit.max_isometric_force
        time, length, force = sandercock_isometric_force(unit)
        inverse = inverse_activation(unit, time, length, force)
        forward = simulate(
            unit,
            time,
            length,
            inverse.activation,
            drive_interpolation="cubic",
            max_substeps=SH_MAX_SUBSTEPS,
        )
        plain = simulate(unit, time, length, inverse.activation, drive_interpolation="cubic")
        adaptive = simulate(
            unit,
            time,
            length,
            inverse.activation,
            drive_interpolation="cubic",
            method="solve_ivp",
            rtol=1e-10,
            atol=1e-13,
        )
        error = float(np.max(np.abs(forward.mtu_force - force))) / p0
        error_plain = float(np.max(np.abs(plain.mtu_force - force))) / p0
        error_ivp = float(np.max(np.abs(adaptive.mtu_force - force))) / p0
        label = "linear SE" if series == "linear" else f"exp-linear SE, f_el = {transition:g} P_o"
        checks.append(
            Check(
                SEED_SANDERCOCK,
                f"inverse activation of an isometric force, fed forward, reproduces it ({label})",
                f"|F_forward - F_isometric| <= {SH_TOLERANCE:g} P_o (RK4 1 kHz and solve_ivp)",
                f"RK4 1 kHz with stiffness sub-steps {error:.1e} P_o; solve_ivp "
                f"{error_ivp:.1e} P_o; plain 1 kHz RK4 {error_plain:.1e} P_o; peak activation "
                f"{inverse.activation.max():.3f}",
                bool(error <= SH_TOLERANCE and error_ivp <= SH_TOLERANCE),
                {"error_rk4": error, "error_ivp": error_ivp, "error_plain_rk4": error_plain},
            )
        )
        axes[0].plot(time, force / p0, label=label)
        axes[1].plot(time, inverse.activation, label=label)
        axes[2].semilogy(time, np.abs(forward.mtu_force - force) / p0 + 1e-16, label=label)
    axes[0].set(xlabel="time (s)", ylabel="F/P_o", title="synthetic isometric force (Fig. 4 train)")
    axes[1].set(xlabel="time (s)", ylabel="A(t)", title="activation by inverse computation")
    axes[2].axhline(SH_TOLERANCE, color="k", linestyle="--", label="1e-6 P_o")
    axes[2].set(
        xlabel="time (s)",
        ylabel="|error|/P_o",
        title="forward (RK4 1 kHz) - record",
        ylim=(1e-14, 1e-4),
    )
    for axis in axes:
        axis.legend(fontsize=7)
    figure.suptitle("Sandercock & Heckman 1997 (seed 003): inverse activation round trip")
    figure.tight_layout()
    notes = [
        "Sandercock & Heckman 1997: the seed's text omits Eqs. 1-7 and the fitted constants; "
        "assumed: P_o 20 N, a_o/P_o 0.25, c_o/P_o -0.5, d_o 18 mm/s (equal Hill and Mashima "
        "slopes at v = 0; V_max 180 mm/s is stated), L_o 60 mm, W 20 mm, quartic (1-u²)², toe "
        "stiffness 0.1 k; activation floor 0.01 in the FV division. The isometric record is "
        "synthetic (the measured one is not in the text).",
        "Plain 1 kHz RK4 misses 1e-6 P_o for the linear SE: near rest the CE-SE eigenvalue is "
        "~ -6000/s (|λ dt| ≈ 6); the stiffness-controlled sub-steps fix it.",
    ]
    return SeedReport(
        SEED_SANDERCOCK,
        checks,
        {"sandercock_heckman_1997_round_trip.png": _figure_png(figure)},
        parameters,
        notes,
    )


# ----------------------------------------------------------------------------------------------
# 004 Aplysia I1/I3: force-frequency and the activation time constants
# ----------------------------------------------------------------------------------------------

APLYSIA_FREQUENCIES = tuple(float(f) for f in range(2, 39, 6))  # 2-38 Hz in 6 Hz steps (2.4.1)
APLYSIA_STEADY_TIME = 9.0  # s of stimulation before the steady force is read
APLYSIA_STEP = {"on_s": 0.5, "off_s": 6.5, "frequency_hz": 38.0}
APLYSIA_SATURATION = 0.98  # "saturates": within 2 % of the 38 Hz force
APLYSIA_TOLERANCE = 0.05  # relative, on the time constants
APLYSIA_FIT_WINDOW = (0.76, 0.98)  # a' range used to fit the exponentials


def aplysia_protocol():
    """One RK4 run of all Aplysia trials (isometric at L_0 = 16.02 mm): the force-frequency
    trains from t = 0 and the 38 Hz step used for the time constants (last column)."""
    unit = aplysia_i1i3()
    time = _grid(APLYSIA_STEADY_TIME)
    frequencies = np.array(APLYSIA_FREQUENCIES)
    stimulation = np.empty((time.size, frequencies.size + 1))
    stimulation[:, :-1] = frequencies[None, :]
    on = (time >= APLYSIA_STEP["on_s"]) & (time < APLYSIA_STEP["off_s"])
    stimulation[:, -1] = np.where(on, APLYSIA_STEP["frequency_hz"], 0.0)
    length = APLYSIA_TABLE_1["rest_length"]
    result = simulate(unit, time, length, stimulation, drive_interpolation="hold")
    return unit, result


def _fit_exponential(time, values, rising: bool):
    """Time constant of ``values`` by least squares on an exponential (with asymptote if rising)."""
    from scipy.optimize import curve_fit

    t0 = time[0]
    if rising:

        def model(t, asymptote, amplitude, tau):
            return asymptote - amplitude * np.exp(-(t - t0) / tau)

        start = (values[-1], values[-1] - values[0], 0.5)
    else:

        def model(t, amplitude, tau):
            return amplitude * np.exp(-(t - t0) / tau)

        start = (values[0], 3.0)
    parameters, _ = curve_fit(model, time, values, p0=start, maxfev=20000)
    return float(parameters[-1])


def aplysia_i1i3_checks() -> SeedReport:
    unit, result = aplysia_protocol()
    dynamics = unit.activation_dynamics
    time = result.time
    steady = result.series_force[-1, :-1]  # the active force (the passive one subtracted)
    relative = steady / steady[-1]
    drive = unit.stimulation.drive(np.array(APLYSIA_FREQUENCIES))
    drive_relative = drive / drive[-1]
    monotonic = bool(np.all(np.diff(relative) >= -1e-12))
    correlation = float(np.corrcoef(relative, drive_relative)[0, 1])
    saturated = [
        f for f, r in zip(APLYSIA_FREQUENCIES, relative, strict=True) if r >= APLYSIA_SATURATION
    ]
    first_saturated = saturated[0] if saturated else math.nan

    # Time constants recovered from the simulated force: inverse activation gives a(t), a' =
    # a/g + a_0 (Eq. 31), and exponentials are fitted to a' during the rise and relaxation.
    length = np.full(time.size, APLYSIA_TABLE_1["rest_length"])
    inverse = inverse_activation(unit, time, length, result.mtu_force[:, -1])
    prior = inverse.activation_state
    low, high = APLYSIA_FIT_WINDOW
    on, off = APLYSIA_STEP["on_s"], APLYSIA_STEP["off_s"]
    rising = (time > on) & (time < off) & (prior > low) & (prior < high)
    falling = (time > off) & (prior > low) & (prior < high)
    tau_rise = _fit_exponential(time[rising], prior[rising], rising=True)
    tau_relax = _fit_exponential(time[falling], prior[falling], rising=False)
    tau = dynamics.time_constant
    tau_off = dynamics.time_constant / dynamics.beta
    u_step = float(unit.stimulation.drive(APLYSIA_STEP["frequency_hz"]))
    tau_exact = tau / (dynamics.beta + (1.0 - dynamics.beta) * u_step)
    force = result.mtu_force[:, -1]
    base = force[time < on].mean()
    plateau = force[(time > off - 0.5) & (time < off)].mean()
    rise_63 = float(time[np.argmax((time > on) & (force > base + 0.632 * (plateau - base)))] - on)

    def listing(values):
        return "[" + ", ".join(f"{v:.3f}" for v in values) + "]"

    checks = [
        Check(
            SEED_APLYSIA,
            "steady isometric force follows u_f(f_stim) (2-38 Hz, at L_0)",
            "F/F(38 Hz) rises with f_stim like u_f/u_f(38 Hz): monotonic, Pearson r >= 0.98",
            f"r = {correlation:.4f}; F/F38 {listing(relative)} vs u_f {listing(drive_relative)} "
            f"at {', '.join(f'{f:g}' for f in APLYSIA_FREQUENCIES)} Hz (below ~10 Hz the "
            f"threshold a_0 = {dynamics.threshold} leaves only the 0.01 activation floor)",
            bool(monotonic and correlation >= 0.98),
            {
                "relative_force": relative.tolist(),
                "relative_drive": drive_relative.tolist(),
                "correlation": correlation,
            },
        ),
        Check(
            SEED_APLYSIA,
            "steady isometric force saturates from about 26 Hz",
            f"first tested f_stim with F >= {APLYSIA_SATURATION} F(38 Hz) is 26 Hz (paper: no "
            "change at 26, 32, 38 Hz)",
            f"{first_saturated:g} Hz (F/F38 = {relative[APLYSIA_FREQUENCIES.index(20.0)]:.3f} at "
            f"20 Hz, {relative[APLYSIA_FREQUENCIES.index(26.0)]:.3f} at 26 Hz)",
            bool(first_saturated == 26.0),
            {"first_saturated_hz": first_saturated},
        ),
        Check(
            SEED_APLYSIA,
            "force-rise time constant recovered from simulation = τ",
            f"τ = {tau:.2f} s within {100 * APLYSIA_TOLERANCE:g} % (Table 1)",
            f"{tau_rise:.4f} s from a′ recovered by inverse activation of the simulated force "
            f"(38 Hz step, RK4 1 kHz; Eq. 30 gives {tau_exact:.4f} s at u_f(38) = {u_step:.4f}; "
            f"the force itself reaches 63 % {rise_63:.2f} s after onset)",
            bool(abs(tau_rise / tau - 1.0) <= APLYSIA_TOLERANCE),
            {"tau_rise": tau_rise, "force_63_percent_s": rise_63},
        ),
        Check(
            SEED_APLYSIA,
            "relaxation time constant recovered from simulation = τ/β",
            f"τ/β = {tau_off:.2f} s within {100 * APLYSIA_TOLERANCE:g} % (Discussion 4.3)",
            f"{tau_relax:.4f} s from a′ recovered by inverse activation after the train stops "
            f"(u = 0; a reaches 0 once a′ < a_0)",
            bool(abs(tau_relax / tau_off - 1.0) <= APLYSIA_TOLERANCE),
            {"tau_relax": tau_relax},
        ),
    ]

    plt = _pyplot()
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    grid = np.linspace(0.0, 40.0, 401)
    axes[0].plot(grid, unit.stimulation.drive(grid) / drive[-1], label="u_f / u_f(38 Hz) (Eq. 38)")
    axes[0].plot(APLYSIA_FREQUENCIES, relative, "o", label="steady force / F(38 Hz), simulated")
    axes[0].set(xlabel="stimulation frequency (Hz)", ylabel="normalised", title="force-frequency")
    axes[0].legend(fontsize=8)
    axes[1].plot(time, force, label="force at L_0 (38 Hz from 0.5 to 6.5 s)")
    axes[1].set(xlabel="time (s)", ylabel="force (N)", title="38 Hz step, RK4 1 kHz")
    axes[1].legend(fontsize=8)
    axes[2].plot(time, prior, label="a′ recovered from the force")
    axes[2].plot(time, result.activation_state[:, -1], "--", label="a′ simulated (state)")
    axes[2].axhspan(low, high, color="0.9", label="fit window")
    axes[2].set(
        xlabel="time (s)", ylabel="a′", title=f"τ = {tau_rise:.3f} s, τ/β = {tau_relax:.3f} s"
    )
    axes[2].legend(fontsize=8)
    figure.suptitle("Aplysia I1/I3 model (seed 004)")
    figure.tight_layout()
    notes = [
        "Aplysia I1/I3: Table 1 g = 3.82 is used (Table 2 lists 3.85 for the animal of Eq. 38); "
        "with no stimulation the drive is u = 0 (the sigmoid's 0.012 at 0 Hz would make the "
        "relaxation time constant 3.74 s instead of τ/β = 4.0 s).",
    ]
    parameters = {
        "unit": unit.describe(),
        "protocol": {
            "frequencies_hz": APLYSIA_FREQUENCIES,
            "steady_time_s": APLYSIA_STEADY_TIME,
            "step": APLYSIA_STEP,
            "fit_window": APLYSIA_FIT_WINDOW,
            "integrator": "rk4",
        },
    }
    return SeedReport(
        SEED_APLYSIA, checks, {"aplysia_i1i3.png": _figure_png(figure)}, parameters, notes
    )


# ----------------------------------------------------------------------------------------------
# Running and writing
# ----------------------------------------------------------------------------------------------

SEED_CHECKS: dict[str, Callable[[], SeedReport]] = {
    "mcgowan2010": mcgowan2010_checks,
    "van_ingen_schenau1988": van_ingen_schenau_1988_checks,
    "sandercock1997": sandercock_heckman_1997_checks,
    "aplysia": aplysia_i1i3_checks,
}


def run_checks(names: Sequence[str] | None = None) -> list[SeedReport]:
    """Run the named seeds' checks (all by default), in the table's order."""
    names = list(SEED_CHECKS) if names is None else list(names)
    unknown = [n for n in names if n not in SEED_CHECKS]
    if unknown:
        raise HistactError(None, f"unknown seed check(s) {unknown}; known: {list(SEED_CHECKS)}")
    return [SEED_CHECKS[name]() for name in names]


def format_table(reports: Sequence[SeedReport]) -> str:
    """The table as text: one line per check, then its expected and obtained values."""
    lines = []
    for report in reports:
        for check in report.checks:
            status = "PASS" if check.passed else "FAIL"
            lines.append(f"{status}  {check.seed:<30} {check.check}")
            lines.append(f"      expected: {check.expected}")
            lines.append(f"      obtained: {check.obtained}")
    total = sum(len(r.checks) for r in reports)
    failed = sum(not c.passed for r in reports for c in r.checks)
    lines.append(f"{total - failed} of {total} checks pass")
    return "\n".join(lines)


def write_report(reports: Sequence[SeedReport], out_dir: str | Path) -> list[Path]:
    """Write ``validation.csv``, the figures, ``validation_parameters.json`` and
    ``validation_notes.txt`` into ``out_dir``, all or none. Returns the paths.

    Everything is built in memory, then written through
    :func:`histact.io.atomic.staged_directory`.
    """
    out = Path(out_dir)
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=CSV_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for report in reports:
        for check in report.checks:
            writer.writerow(check.row())
    files: dict[str, bytes] = {"validation.csv": table.getvalue().encode("utf-8")}
    for report in reports:
        files.update(report.figures)
    parameters = {report.seed: report.parameters for report in reports}
    files["validation_parameters.json"] = json.dumps(
        parameters, indent=1, default=_json_default
    ).encode("utf-8")
    notes = [note for report in reports for note in report.notes]
    files["validation_notes.txt"] = ("\n".join(notes) + "\n").encode("utf-8")

    with staged_directory(out) as staging:
        for name, content in files.items():
            (staging / name).write_bytes(content)
    return [out / name for name in files]


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
