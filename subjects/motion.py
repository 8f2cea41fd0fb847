"""The movements of the protocol, on a subject's own (scaled) model: coordinates, speeds and
accelerations of whole trials, and the markers they put where.

Lab and model frames: everything here is in the model's ground frame (OpenSim's: X forward,
Y up, Z to the subject's right); the C3D files are in a Vicon lab frame (Z up, +Y the
subject's left), ``lab = (x, -z, y)`` of the model (:data:`histact.frames` "vicon" inverted).
The floor (the plates' surface) is ``y = 0``; the ankles stand at ``x = ANKLE_X_M``.

Poses. A movement is a pose path ``q(p)`` over a phase ``p`` in [0, 1] (0: quiet standing),
solved on the subject's model by Gauss-Newton with the analytic point Jacobians of
:func:`histact.model.point_jacobians`, all phase samples at once, legs symmetric (left
coordinates equal to the right ones; pelvis list and rotation, lumbar bending and rotation 0):

- the **feet** stay where they stand: three points of each calcaneus at their standing place
  (the heel raise turns them about the line through the metatarsophalangeal joint centres,
  so the heel markers rise ``heel_rise_m``; the toes then lie flat, ``mtp_angle`` solved);
  the hip adduction and rotation and the subtalar angle keep the feet flat and straight
  against gait2354's oblique ankle and subtalar axes;
- **balance**: the whole body's centre of mass at a horizontal place that moves with the
  phase (quiet stance: ``com_ahead_of_ankle_m`` ahead of the ankles; heels up:
  ``com_ahead_of_mtp_m`` ahead of the metatarsophalangeal joints; bottom of the squat:
  ``com_at_depth_from_ankle_m`` from the ankles, behind them so that the dorsiflexors work);
- static and heel raise: knees slightly flexed (``standing_knee_flexion_deg``, so that the knee
  needs little moment and the soleus carries the ankle, as in quiet stance), hips and lumbar
  spine straight, the body leaning as one piece (pelvis tilt solved); squat: the knee flexion
  grows to ``knee_flexion_deg`` at ``p = 1``, the shanks pitch forward by ``shank_share`` of the
  added flexion, the hips flex as balance needs (hip flexion solved).

Time. ``p(t)`` is a sum of minimum-jerk ramps (Flash & Hogan 1985: ``10φ³ − 15φ⁴ + 6φ⁵``, zero
speed and acceleration at both ends) per cycle of :class:`Timing`. Postural sway moves the
centre-of-mass target by ``A·sin(2πft + φ)``; its effect is the first-order change of the pose
with the target (the Gauss-Newton sensitivity), so ``q(t) = Q(p(t)) + S(p(t))·sway(t)`` with
``Q`` and ``S`` cubic splines over the phase samples, and ``q̇``, ``q̈`` follow analytically
(chain rule). Seated MVIC trials: hip 90°, knee 60°, ankle neutral (seed 001 section 2.1), on a
chair at ``SEAT_X_M``, away from the plates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from histact.model import Model, body_transforms, marker_positions, point_jacobians

POINT_RATE_HZ = 100.0
ANKLE_X_M = -0.05  # model x of the ankle joint centres in quiet stance (on the plates)
SEAT_X_M = -1.2  # model x of the pelvis on the dynamometer chair, off the plates
SEAT_HEIGHT_M = 0.55  # pelvis origin above the floor when seated (scaled with stature)
PHASE_SAMPLES = 21
_FOOT_POINTS = np.array([[0.0, 0.0, 0.0], [0.15, 0.0, 0.0], [0.05, 0.0, 0.05]])


@dataclass(frozen=True)
class Timing:
    """Quiet, then ``cycles`` of (up, hold, down) separated by rests, then quiet (s)."""

    quiet_before_s: float
    up_s: float
    hold_s: float
    down_s: float
    rest_between_s: float
    cycles: int
    quiet_after_s: float

    @property
    def duration_s(self) -> float:
        cycle = self.up_s + self.hold_s + self.down_s
        return (
            self.quiet_before_s
            + self.cycles * cycle
            + max(self.cycles - 1, 0) * self.rest_between_s
            + self.quiet_after_s
        )

    def phase(self, time: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``p``, ``ṗ``, ``p̈`` at ``time``: 0 at rest, 1 at the top of each cycle."""
        time = np.asarray(time, dtype=float)
        p, dp, ddp = np.zeros_like(time), np.zeros_like(time), np.zeros_like(time)
        start = self.quiet_before_s
        for _ in range(self.cycles):
            for begin, length, sign in (
                (start, self.up_s, 1.0),
                (start + self.up_s + self.hold_s, self.down_s, -1.0),
            ):
                value, rate, acceleration = minimum_jerk(time, begin, length)
                p += sign * value
                dp += sign * rate
                ddp += sign * acceleration
            start += self.up_s + self.hold_s + self.down_s + self.rest_between_s
        return p, dp, ddp

    def cycle_windows(self) -> list[tuple[float, float]]:
        """(start, end) of each cycle's movement (s)."""
        windows, start = [], self.quiet_before_s
        for _ in range(self.cycles):
            end = start + self.up_s + self.hold_s + self.down_s
            windows.append((start, end))
            start = end + self.rest_between_s
        return windows


def minimum_jerk(time, start: float, duration: float):
    """The minimum-jerk ramp 0 → 1 over ``[start, start + duration]`` and its two derivatives."""
    if duration <= 0:
        step = (np.asarray(time) >= start).astype(float)
        return step, np.zeros_like(step), np.zeros_like(step)
    phi = np.clip((np.asarray(time, dtype=float) - start) / duration, 0.0, 1.0)
    inside = (phi > 0.0) & (phi < 1.0)
    value = phi**3 * (10.0 - 15.0 * phi + 6.0 * phi * phi)
    rate = np.where(inside, 30.0 * phi**2 * (1.0 - phi) ** 2 / duration, 0.0)
    acceleration = np.where(inside, 60.0 * phi * (1.0 - phi) * (1.0 - 2.0 * phi) / duration**2, 0.0)
    return value, rate, acceleration


@dataclass(frozen=True)
class Design:
    """The size of a movement (see the module docstring)."""

    kind: str  # static | heel_raise | squat | seated
    heel_rise_m: float = 0.06
    knee_flexion_deg: float = 90.0
    standing_knee_flexion_deg: float = 10.0
    shank_share: float = 0.35
    com_ahead_of_ankle_m: float = 0.04
    com_ahead_of_mtp_m: float = 0.015
    com_at_depth_from_ankle_m: float = -0.02
    seated_hip_flexion_deg: float = 90.0
    seated_knee_flexion_deg: float = 60.0


@dataclass(frozen=True)
class PosePath:
    """``Q(p)`` and the sway sensitivity ``S(p) = ∂q/∂x_com`` as splines over the phase."""

    phase: np.ndarray
    q: np.ndarray  # phase samples × coordinates
    sway_sensitivity: np.ndarray  # phase samples × coordinates (per metre of CoM target)
    residual_m: float  # largest foot-point or balance residual after the solve

    def splines(self):
        return CubicSpline(self.phase, self.q, axis=0), CubicSpline(
            self.phase, self.sway_sensitivity, axis=0
        )


class _Problem:
    """Gauss-Newton pose problem of one movement on one model (see the module docstring)."""

    def __init__(self, model: Model, design: Design, standing_q: np.ndarray | None = None):
        self.model = model
        self.design = design
        index = model.coordinate_index
        free = [("pelvis_tx",), ("pelvis_ty",), ("pelvis_tilt",)]
        legs = ("ankle_angle", "subtalar_angle", "hip_adduction", "hip_rotation")
        free += [(f"{name}_r", f"{name}_l") for name in legs]
        if design.kind == "squat":
            free.append(("hip_flexion_r", "hip_flexion_l"))
        if design.kind == "heel_raise":
            free.append(("mtp_angle_r", "mtp_angle_l"))
        self.free = [[index(name) for name in names] for names in free]
        self.masses = np.array([body.mass for body in model.bodies])
        self.centres = np.array([body.mass_center for body in model.bodies])
        self.calcn = [model.body_index("calcn_r"), model.body_index("calcn_l")]
        self.toes = [model.body_index("toes_r"), model.body_index("toes_l")]
        self.tibia = model.body_index("tibia_r")
        self.talus = model.body_index("talus_r")
        self.reference = self._standing_reference()
        R, p = body_transforms(model, self.reference[None])
        self.toes_drop = float((R[0, self.toes[0]] @ [0.05, 0.0, 0.0])[1])
        if standing_q is not None:  # the squat starts from quiet stance: its shank pitch
            R, p = body_transforms(model, standing_q[None])
        knee_to_ankle = p[0, self.tibia] - p[0, self.talus]
        self.shank_pitch = float(np.arcsin(knee_to_ankle[0] / np.linalg.norm(knee_to_ankle)))

    # -- the standing reference: where the feet are
    def _standing_reference(self) -> np.ndarray:
        q = self.model.default_values.copy()
        _, p = body_transforms(self.model, q[None])
        ankle = p[0, self.talus]
        heel = p[0, self.calcn[0]]
        q[self.model.coordinate_index("pelvis_tx")] += ANKLE_X_M - ankle[0]
        q[self.model.coordinate_index("pelvis_ty")] -= heel[1]
        return q

    def foot_targets(self, phase: np.ndarray) -> np.ndarray:
        """frames × 2 feet × 3 points × 3: where the calcaneus points must be."""
        q = self.reference[None]
        R, p = body_transforms(self.model, q)
        points = []
        for side, body in enumerate(self.calcn):
            local = _FOOT_POINTS * np.array([1.0, 1.0, 1.0 if side == 0 else -1.0])
            points.append(p[0, body] + local @ R[0, body].T)
        points = np.array(points)  # 2 × 3 × 3
        targets = np.broadcast_to(points, (phase.size, 2, 3, 3)).copy()
        if self.design.kind != "heel_raise":
            return targets
        pivot = p[0, self.toes]  # 2 × 3: the metatarsophalangeal joint centres
        angle = -self.heel_angle() * phase  # about +Z: heels up
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        for side in range(2):
            rel = points[side] - pivot[side]  # 3 points × xyz
            targets[:, side, :, 0] = pivot[side][0] + c * rel[:, 0] - s * rel[:, 1]
            targets[:, side, :, 1] = pivot[side][1] + s * rel[:, 0] + c * rel[:, 1]
        return targets

    def heel_angle(self) -> float:
        """The foot's rotation about the MTP line that raises the heel markers heel_rise_m."""
        names = self.model.marker_names
        marker = self.model.markers[names.index("RHEE")]
        R, p = body_transforms(self.model, self.reference[None])
        heel = p[0, marker.body] + R[0, marker.body] @ marker.location_in_body
        rel = heel - p[0, self.toes[0]]
        low, high = 0.0, 1.2
        for _ in range(60):
            middle = 0.5 * (low + high)
            rise = -np.sin(-middle) * -rel[0] + (np.cos(middle) - 1.0) * rel[1]
            low, high = (middle, high) if rise < self.design.heel_rise_m else (low, middle)
        return 0.5 * (low + high)

    def com_targets(self, phase: np.ndarray) -> np.ndarray:
        """The horizontal (model x) place of the centre of mass at each phase."""
        design = self.design
        _, p = body_transforms(self.model, self.reference[None])
        ankle = p[0, self.talus][0]
        standing = ankle + design.com_ahead_of_ankle_m
        if design.kind == "heel_raise":
            top = p[0, self.toes[0]][0] + design.com_ahead_of_mtp_m
        elif design.kind == "squat":
            top = ankle + design.com_at_depth_from_ankle_m
        else:
            top = standing
        return standing + (top - standing) * phase

    def prescribed(self, phase: np.ndarray) -> np.ndarray:
        """The prescribed coordinates, and a first guess of the solved ones (squat: the
        sagittal chain with the shank share at the ankle and the trunk leaning 40 % of the
        knee flexion)."""
        q = np.tile(self.reference, (phase.size, 1))
        index = self.model.coordinate_index
        design = self.design
        standing = np.deg2rad(design.standing_knee_flexion_deg)
        knee = standing + np.deg2rad(design.knee_flexion_deg - design.standing_knee_flexion_deg) * (
            phase if design.kind == "squat" else 0.0
        )
        for side in "rl":
            q[:, index(f"knee_angle_{side}")] = -knee
        if design.kind == "squat":
            ankle = design.shank_share * knee
            lean = 0.4 * knee
            for side in "rl":
                q[:, index(f"ankle_angle_{side}")] += ankle
                q[:, index(f"hip_flexion_{side}")] = knee - ankle + lean
            q[:, index("pelvis_tilt")] += -lean
        return q

    def residuals(self, q: np.ndarray, phase: np.ndarray, com_target: np.ndarray):
        """Residuals (frames × n) and their Jacobian in the free variables (frames × n × v)."""
        n_bodies = len(self.masses)
        right = _FOOT_POINTS
        left = _FOOT_POINTS * np.array([1.0, 1.0, -1.0])
        # Points: 3 on each calcaneus, the right toes' origin and a point 5 cm ahead of it,
        # the knee and ankle centres (right tibia, talus), every body's mass centre.
        bodies = [*[self.calcn[0]] * 3, *[self.calcn[1]] * 3, self.toes[0], self.toes[0]]
        bodies += [self.tibia, self.talus, *range(1, n_bodies)]
        toes = [[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]
        locations = np.vstack([right, left, toes, np.zeros((2, 3)), self.centres[1:]])
        positions, jacobian = point_jacobians(self.model, q, bodies, locations)
        targets = self.foot_targets(phase)
        rows = [positions[:, :3] - targets[:, 0], positions[:, 3:6] - targets[:, 1]]
        jac = [jacobian[:, :3], jacobian[:, 3:6]]
        res = [r.reshape(q.shape[0], -1) for r in rows]
        jacs = [j.reshape(q.shape[0], -1, q.shape[1]) for j in jac]
        masses = self.masses[1:]
        com = np.einsum("b,fbi->fi", masses, positions[:, 10:]) / masses.sum()
        com_jac = np.einsum("b,fbik->fik", masses, jacobian[:, 10:]) / masses.sum()
        res.append((com[:, 0] - com_target)[:, None])
        jacs.append(com_jac[:, None, 0])
        if self.design.kind == "heel_raise":  # the toes keep their standing pitch
            res.append((positions[:, 7, 1] - positions[:, 6, 1] - self.toes_drop)[:, None])
            jacs.append((jacobian[:, 7, 1] - jacobian[:, 6, 1])[:, None])
        if self.design.kind == "squat":
            knee, ankle = positions[:, 8], positions[:, 9]
            length = np.linalg.norm(knee - ankle, axis=1)
            flexion = self.design.knee_flexion_deg - self.design.standing_knee_flexion_deg
            pitch = self.shank_pitch + np.deg2rad(flexion * self.design.shank_share) * phase
            res.append((knee[:, 0] - ankle[:, 0] - length * np.sin(pitch))[:, None])
            jacs.append((jacobian[:, 8, 0] - jacobian[:, 9, 0])[:, None])
        residual = np.concatenate(res, axis=1)
        full = np.concatenate(jacs, axis=1)
        tied = np.stack([full[:, :, cols].sum(axis=2) for cols in self.free], axis=2)
        return residual, tied

    def _moved(self, q: np.ndarray, step: np.ndarray) -> np.ndarray:
        moved = q.copy()
        for k, cols in enumerate(self.free):
            moved[:, cols] += step[:, k : k + 1]
        return moved

    def solve(self, phase: np.ndarray, iterations: int = 40) -> PosePath:
        q = self.prescribed(phase)
        target = self.com_targets(phase)
        residual, jac = self.residuals(q, phase, target)
        for _ in range(iterations):
            step = _gauss_newton_step(jac, residual)
            cost = np.sum(residual**2, axis=1)
            scale = np.ones(phase.size)
            for _ in range(20):  # halve the step where it does not reduce the residual
                trial = self._moved(q, step * scale[:, None])
                new_residual, new_jac = self.residuals(trial, phase, target)
                worse = np.sum(new_residual**2, axis=1) > cost * (1.0 + 1e-12) + 1e-30
                if not worse.any():
                    break
                scale = np.where(worse, 0.5 * scale, scale)
            q, residual, jac = trial, new_residual, new_jac
            if np.abs(step * scale[:, None]).max() < 1e-12:
                break
        # Sensitivity to the CoM target: the step that moves the balance residual by -1 m.
        delta = np.zeros_like(residual)
        balance = 18  # rows 0-17: the foot points; 18: balance
        delta[:, balance] = -1.0
        step = _gauss_newton_step(jac, delta)
        sensitivity = np.zeros_like(q)
        for k, cols in enumerate(self.free):
            sensitivity[:, cols] = step[:, k : k + 1]
        return PosePath(phase, q, sensitivity, float(np.abs(residual).max()))


def _gauss_newton_step(jac: np.ndarray, residual: np.ndarray) -> np.ndarray:
    """``-(JᵀJ + μI)⁻¹ Jᵀ r`` for every frame (a tiny ridge for rank safety)."""
    jtj = np.einsum("fri,frj->fij", jac, jac)
    jtr = np.einsum("fri,fr->fi", jac, residual)
    ridge = 1e-12 * np.trace(jtj, axis1=1, axis2=2)[:, None, None] * np.eye(jtj.shape[1])
    return -np.linalg.solve(jtj + ridge, jtr[..., None])[..., 0]


def pose_path(model: Model, design: Design, samples: int = PHASE_SAMPLES) -> PosePath:
    """``Q(p)`` of ``design`` on ``model`` (see the module docstring)."""
    standing = None
    if design.kind == "squat":
        standing = _Problem(model, Design("static")).solve(np.zeros(1)).q[0]
    problem = _Problem(model, design, standing)
    phase = (
        np.linspace(0.0, 1.0, samples)
        if design.kind in ("heel_raise", "squat")
        else (np.array([0.0, 1.0]))
    )
    return problem.solve(phase)


@dataclass(frozen=True)
class Motion:
    """A trial's coordinates, speeds and accelerations (frames × coordinates, SI) at ``time``."""

    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    phase: np.ndarray


def standing_motion(
    path: PosePath, timing: Timing, time: np.ndarray, sway: tuple[float, float, float]
) -> Motion:
    """``q(t) = Q(p(t)) + S(p(t))·A·sin(2πft + φ)`` and its derivatives (chain rule)."""
    Q, S = path.splines()
    p, dp, ddp = timing.phase(time)
    amplitude, frequency, phase0 = sway
    w = 2.0 * np.pi * frequency
    x = amplitude * np.sin(w * time + phase0)
    dx = amplitude * w * np.cos(w * time + phase0)
    ddx = -amplitude * w * w * np.sin(w * time + phase0)
    q0, q1, q2 = Q(p), Q(p, 1), Q(p, 2)
    s0, s1, s2 = S(p), S(p, 1), S(p, 2)
    dp, ddp, x, dx, ddx = (v[:, None] for v in (dp, ddp, x, dx, ddx))
    q = q0 + s0 * x
    qdot = q1 * dp + s1 * dp * x + s0 * dx
    qddot = q2 * dp * dp + q1 * ddp + (s2 * dp * dp + s1 * ddp) * x + 2.0 * s1 * dp * dx + s0 * ddx
    return Motion(time, q, qdot, qddot, p)


def seated_motion(model: Model, design: Design, time: np.ndarray, stature_ratio: float) -> Motion:
    """The dynamometer posture (module docstring), still."""
    q = model.default_values.copy()
    index = model.coordinate_index
    q[index("pelvis_tx")] = SEAT_X_M
    q[index("pelvis_ty")] = SEAT_HEIGHT_M * stature_ratio
    for side in "rl":
        q[index(f"hip_flexion_{side}")] = np.deg2rad(design.seated_hip_flexion_deg)
        q[index(f"knee_angle_{side}")] = -np.deg2rad(design.seated_knee_flexion_deg)
    q = np.tile(q, (time.size, 1))
    zeros = np.zeros_like(q)
    return Motion(time, q, zeros, zeros.copy(), np.zeros(time.size))


def model_markers(model: Model, q: np.ndarray) -> np.ndarray:
    """The model's markers at every frame (frames × markers × 3, model frame)."""
    return marker_positions(model, q)


def soft_tissue_noise(
    rng: np.random.Generator, frames: int, markers: int, rms_m: float
) -> np.ndarray:
    """Smooth marker displacements: Gaussian noise low-passed at 2 Hz (4th-order Butterworth,
    zero phase), each marker's 3-D displacement scaled to ``rms_m`` RMS over the trial
    (``rms_m/√3`` per axis); frames × markers × 3."""
    from scipy.signal import butter, sosfiltfilt

    white = rng.standard_normal((frames, markers, 3))
    if rms_m == 0.0:
        return np.zeros_like(white)
    sos = butter(4, 2.0, fs=POINT_RATE_HZ, output="sos")
    pad = min(3 * 10, frames - 1) if frames > 1 else 0
    smooth = sosfiltfilt(sos, white, axis=0, padlen=pad) if frames > 13 else white
    smooth /= np.sqrt(3.0 * np.mean(smooth**2, axis=0, keepdims=True))
    return rms_m * smooth


__all__ = [
    "ANKLE_X_M",
    "POINT_RATE_HZ",
    "Design",
    "Motion",
    "PosePath",
    "Timing",
    "minimum_jerk",
    "model_markers",
    "pose_path",
    "seated_motion",
    "soft_tissue_noise",
    "standing_motion",
]
