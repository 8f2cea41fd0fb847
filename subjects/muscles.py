"""The muscles' truth: forces from a sharing rule that is not the estimator's, through
compliant-tendon Thelen 2003 units, with the history hypothesis in the activation.

1. **Sharing** (:func:`share_forces`): per frame, minimise ``Σ a_i³ + Σ x_k³`` subject to
   ``Σ_i r_ki·(a_i·C_i + P_i) + x_k = τ_k`` on every coordinate a muscle crosses and
   ``a_min <= a_i <= 1`` — Crowninshield & Brand's (1981) cubic criterion with uniform
   weights, the rigid-tendon capacity ``C`` and passive force ``P`` of
   :func:`histact.algorithms.muscle_force.rigid_tendon_forces`, unit reserves ``x`` (N·m,
   taking only what the muscles cannot), the project's batched dual-Newton solver
   (:func:`histact.algorithms.static_optimization.solve_batched_qp`). The estimator instead
   minimises ``Σ V_i·a_i²`` (volume-weighted squares) within EMG bounds. The truth's muscle
   force is ``F* = a·C + P`` along the tendon.
2. **Units** (:func:`muscle_truth`): every model muscle as OpenSim 4.6's ``Thelen2003Muscle``
   with its compliant tendon (:func:`histact.muscle.variants.thelen2003_stack`): the tendon's
   length from F*, the fibre's length and velocity from what is left of the path
   (:func:`histact.muscle.simulation.inverse_activation`), so the fibres' work differs from
   the rigid-tendon estimate an estimator makes.
3. **History** in the activation the nervous system sends (``truth``): ``plain`` none;
   ``history`` seed 001 Eqs. (4)-(7): ``dF = K_hist·W·A`` (W: the unit's force times its
   fibre's lengthening velocity, summed from the trial's first frame; A: this activation),
   compensated by the share ``c`` (``[(A·F_lv + F_p)·cos α] + c·dF = F*``: with c = 1 the
   force stays F*); ``mcgowan`` seed 000's depression (static ``c_fd·W_net`` with
   ``c_fd = 9.43 N/J × 0.036 m / l_opt`` per muscle, plus its transient; W_net the fibre's
   work while active) compensated in the same way. The activation is kept within
   [a_min, 1]; where 1 does not suffice the frame is counted (``saturated``).
4. **Excitation**: the activation through Thelen's first-order activation dynamics inverted
   (``u = a + τ(a, u)·ȧ``), clipped to [0, 1] for the EMG.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from histact.algorithms.muscle_force import rigid_tendon_forces
from histact.algorithms.static_optimization import solve_batched_qp
from histact.model import Model
from histact.muscle.parts import KosterinaWorkHistory, McGowanForceDepression
from histact.muscle.simulation import inverse_activation
from histact.muscle.variants import thelen2003_stack

SHARING_RULE = (
    "per frame: minimise sum_i (a_i C_i / F0_i)^2 + 100 sum_k x_k^2 subject to sum_i r_ki "
    "(a_i C_i + P_i) + x_k = tau_k on every muscle-crossed coordinate, a_min <= a_i <= 1: the "
    "sum of squared active muscle stresses (force over maximal isometric force; Crowninshield "
    "& Brand 1981's criterion with exponent 2), rigid-tendon capacity C = F0 f_l f_v cos(alpha) "
    "and passive force P, reserves x (N*m) that take only what the muscles cannot; muscle "
    "force F* = a C + P. The estimator minimises sum_i V_i a_i^2 (volume-weighted squared "
    "activations) within EMG bounds instead."
)
SHARING_EXPONENT = 2.0
RESERVE_WEIGHT = 100.0  # per (N·m)²: a reserve of 0.1 N·m costs what a muscle at full stress does
MCGOWAN_REFERENCE_FIBER_M = 0.036  # seed 000: the cat soleus c_fd = 9.43 N/J was fitted on
MCGOWAN_C_FD = 9.43


@dataclass(frozen=True)
class Sharing:
    """What the sharing rule gives (frames × muscles / coordinates)."""

    force: np.ndarray  # F* (N)
    activation_rigid: np.ndarray
    reserves: np.ndarray  # frames × model coordinates (N·m): what the muscles could not do
    coordinates: tuple[str, ...]  # the coordinates the rule covers (muscle-crossed)


def share_forces(model: Model, paths, tau: np.ndarray, skip=(), rigid=None) -> Sharing:
    """Muscle forces that produce ``tau`` (frames × coordinates) on the muscle-crossed
    coordinates (but those of ``skip``, indices) by the truth's sharing rule (module
    docstring); ``paths`` holds ``length``, ``speed`` and ``moment_arms`` (frames × muscles
    (× coordinates)), as :func:`histact.model.muscle_paths` gives them; ``rigid``: their
    :func:`~histact.algorithms.muscle_force.rigid_tendon_forces` if already computed.

    The problem splits into independent blocks (muscles that share no coordinate: each leg,
    the trunk); blocks of the same size (the two legs) are solved as one batch."""
    if rigid is None:
        rigid = rigid_tendon_forces(model.muscles, paths.length, paths.speed)
    arms = np.nan_to_num(paths.moment_arms)  # frames × muscles × coordinates
    crosses = np.any(arms != 0.0, axis=0)  # muscles × coordinates
    crosses[:, list(skip)] = False
    n_frames, n_muscles = rigid.capacity.shape
    f0 = np.array([m.max_isometric_force for m in model.muscles])
    floor = np.array([m.parameters.minimum_activation for m in model.muscles])
    # Stress weights: (a·C/F0)² = a²·(C/F0)², per frame; reserves cost RESERVE_WEIGHT·x².
    stress = np.maximum(rigid.capacity / f0, 1e-3) ** 2
    passive = np.einsum("fmc,fm->fc", arms, rigid.passive_along_tendon)
    activation = np.zeros((n_frames, n_muscles))
    reserve = np.zeros_like(tau)
    by_shape: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    for muscles, coordinates in _blocks(crosses):
        by_shape.setdefault((muscles.size, coordinates.size), []).append((muscles, coordinates))
    for (n_m, n_c), blocks in by_shape.items():
        A = np.concatenate(
            [
                np.concatenate(
                    [
                        (arms[:, m][:, :, c] * rigid.capacity[:, m, None]).transpose(0, 2, 1),
                        np.broadcast_to(np.eye(n_c), (n_frames, n_c, n_c)),
                    ],
                    axis=2,
                )
                for m, c in blocks
            ]
        )
        b = np.concatenate([tau[:, c] - passive[:, c] for _, c in blocks])
        weights = np.concatenate(
            [np.hstack([stress[:, m], np.full((n_frames, n_c), RESERVE_WEIGHT)]) for m, _ in blocks]
        )
        lower = np.concatenate(
            [np.tile(np.r_[floor[m], np.full(n_c, -np.inf)], (n_frames, 1)) for m, _ in blocks]
        )
        upper = np.concatenate(
            [np.tile(np.r_[np.ones(n_m), np.full(n_c, np.inf)], (n_frames, 1)) for m, _ in blocks]
        )
        x = solve_batched_qp(A, b, weights, lower, upper, exponent=SHARING_EXPONENT).x
        for k, (m, c) in enumerate(blocks):
            rows = slice(k * n_frames, (k + 1) * n_frames)
            activation[:, m] = x[rows, :n_m]
            reserve[:, c] = x[rows, n_m:]
    force = activation * rigid.capacity + rigid.passive_along_tendon
    crossed = np.flatnonzero(crosses.any(axis=0))
    names = tuple(model.coordinate_names[k] for k in crossed)
    return Sharing(force, activation, reserve, names)


def _blocks(crosses: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Connected groups of (muscles, coordinates) of the muscles × coordinates incidence."""
    n_muscles, _ = crosses.shape
    unseen = set(range(n_muscles))
    blocks = []
    while unseen:
        muscles = {unseen.pop()}
        coordinates: set[int] = set()
        while True:
            more_coordinates = set(np.flatnonzero(crosses[list(muscles)].any(axis=0)))
            more_muscles = set(np.flatnonzero(crosses[:, list(more_coordinates)].any(axis=1)))
            if more_coordinates == coordinates and more_muscles == muscles:
                break
            coordinates, muscles = more_coordinates, muscles | more_muscles
        unseen -= muscles
        blocks.append((np.array(sorted(muscles)), np.array(sorted(coordinates))))
    return blocks


def history_part(truth: str, model: Model, k_hist: np.ndarray):
    """The history part of each truth (None for ``plain``)."""
    if truth == "history":
        return KosterinaWorkHistory(k_hist=np.asarray(k_hist, dtype=float))
    if truth == "mcgowan":
        l_opt = np.array([m.optimal_fiber_length for m in model.muscles])
        return McGowanForceDepression(
            c_fd=MCGOWAN_C_FD * MCGOWAN_REFERENCE_FIBER_M / l_opt, work_on="fiber"
        )
    return None


@dataclass(frozen=True)
class MuscleTruth:
    """A trial's muscle truth (frames × muscles, model muscle order)."""

    force: np.ndarray  # the units' force along the tendon (N)
    activation: np.ndarray  # with the history effect (what the EMG shows)
    activation_no_history: np.ndarray
    excitation: np.ndarray
    work: np.ndarray  # seed 001 Eq. 6: cumulative F·l̇_fiber·Δt (J), > 0 net lengthening
    history_force: np.ndarray  # dF (N), > 0 enhancement; 0 for plain
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    reserves: np.ndarray
    saturated: np.ndarray  # bool: the activation needed more than 1


def muscle_truth(
    model: Model,
    time: np.ndarray,
    mtu_length: np.ndarray,
    demanded: np.ndarray,
    reserves: np.ndarray,
    *,
    truth: str,
    k_hist: np.ndarray,
    compensation: float,
) -> MuscleTruth:
    """Compliant units, history and excitation for demanded forces (module docstring)."""
    stack = thelen2003_stack(model.muscles, history=history_part(truth, model, k_hist))
    result = inverse_activation(stack, time, mtu_length, demanded, compensation=compensation)
    floor = stack.activation_floor
    if stack.history is None:
        no_history = result.activation
        raw = result.activation
    else:
        no_history = result.activation_no_history
        raw = result.activation
    saturated = raw > 1.0
    activation = np.clip(raw, floor, 1.0)
    no_history = np.clip(no_history, floor, 1.0)
    velocity = result.fiber_velocity
    force = demanded if result.force is None else result.force
    work = KosterinaWorkHistory().work(time, force, velocity)
    if truth == "history":
        history_force = np.asarray(k_hist, dtype=float) * work * activation  # Eq. 4, exactly
    elif truth == "mcgowan":
        history_force = result.history_force
    else:
        history_force = np.zeros_like(activation)
    return MuscleTruth(
        force=force,
        activation=activation,
        activation_no_history=no_history,
        excitation=excitation_of(stack, time, activation),
        work=work,
        history_force=history_force,
        fiber_length=result.fiber_length,
        fiber_velocity=velocity,
        reserves=reserves,
        saturated=saturated,
    )


def excitation_of(stack, time: np.ndarray, activation: np.ndarray) -> np.ndarray:
    """Thelen's activation dynamics inverted: the excitation that makes ``activation``."""
    rate = CubicSpline(time, activation, axis=0)(time, 1)
    return stack.activation_dynamics.excitation(activation, rate)


def mvic_activation(
    model: Model, phase: np.ndarray, targets: dict[str, float], baseline: float
) -> np.ndarray:
    """Seated maximal contractions: ``baseline + (effort − baseline)·p(t)`` for each target
    muscle (its effort: the subject's MVIC share), ``baseline`` for the others."""
    activation = np.full((phase.size, len(model.muscles)), baseline)
    for muscle, effort in targets.items():
        activation[:, model.muscle_names.index(muscle)] = baseline + (effort - baseline) * phase
    return activation


__all__ = [
    "SHARING_RULE",
    "MuscleTruth",
    "Sharing",
    "excitation_of",
    "history_part",
    "muscle_truth",
    "mvic_activation",
    "share_forces",
]
