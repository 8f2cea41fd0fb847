"""Synthetic lab trials with a known truth: Vicon-style C3D files for the demo and the tests.

Until the full synthetic-subject generator (with the default model) exists, this module makes
what a session of the reference study (Kosterina et al. 2013, seed 001, section 2.1) records:
standing heel raises, squats and MVIC trials, plus the static (standing calibration) trial a
lab records for scaling, with Plug-in-Gait markers at 100 Hz, two type-2
force plates and EMG of RecFem, TibAnt, MedGas and Sol on both sides at 1000 Hz.

Each trial is computed from a few named parameters, which the JSON written beside the C3D
records in full (:func:`trial_from_truth` rebuilds every array from it). The subject is a
sagittal stick figure built from the body-height fractions of Winter (2009, *Biomechanics and
Motor Control of Human Movement*, table 4.1): ankle 0.039 H, knee 0.285 H, hip joint centre
0.51 H, shoulder 0.818 H, segment masses foot 0.0145, shank 0.0465, thigh 0.100 and head-arms-
trunk 0.678 of body mass. Lab frame: Vicon's, Z up, the subject faces +X, +Y is the subject's
left; the left foot stands on plate 1, the right foot on plate 2.

- Static (``static_01``): 2 s of quiet standing in the neutral pose (feet flat, knees and
  hips straight, trunk upright over the pelvis: all joint angles zero), the body leaning as
  one rigid piece about the ankles so that the centre of mass is ``com_ahead_of_ankle_m``
  ahead of them (the quiet stance the movements start from), with the subject's sway; both
  feet on the plates carrying the body weight; EMG at the quiet-standing baseline.
- Heel raise: both feet rotate about the metatarsal heads (MTP) until the heel markers are
  ``heel_rise_m`` higher, and back; the body leans as one rigid piece about the ankles so that
  the centre of mass moves from ``com_ahead_of_ankle_m`` ahead of the ankles (quiet stance) to
  ``com_behind_mtp_m`` behind the MTP line (heels up).
- Squat: shank and thigh rotate to ``knee_flexion_deg`` of knee flexion (35 % at the ankle,
  65 % at the hip), the pelvis drops; the trunk leans (and the pelvis tilts 40 % of that) by
  the angle that keeps the centre of mass over the same point of the feet.
- MVIC (``mvic_plantarflexion``, ``mvic_dorsiflexion``, ``mvic_knee_extension``): seated in a
  dynamometer beside the plates (hip 90°, knee 60° of flexion, ankle neutral, as in seed 001),
  three maximal contractions of the target muscles; the plates carry no load.

Ground reactions follow from the centre of mass ``c`` (the segment-mass-weighted mean) with
``F = m (c'' + g ẑ)``, shared between the feet in the subject's ``weight_share_left``; the
centre of pressure of both feet lies at the inverted-pendulum point ``x_c - z_c x_c''/(g +
z_c'')`` on the foot's line, and each foot adds a small free moment about the vertical. The
plates' six analog channels (Fx Fy Fz in N, Mx My Mz in N·mm, plate axes, moments about the
sensor origin FORCE_PLATFORM:ORIGIN) are the exact inverse of what ezc3d's (and so OpenSim's)
type-2 plate computation does, so a reader recovers the truth to float32 storage precision.

EMG (V): for each channel, an activation envelope ``a(t) = baseline + gain · profile(t)``
(dimensionless, ≤ 1, the truth) times ``max_volts`` times Gaussian noise band-limited to
20-450 Hz (4th-order Butterworth, zero phase) and scaled to unit RMS, plus 5 µV RMS of
baseline noise. All randomness comes from ``numpy.random.default_rng([seed, subject, trial])``.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__

GRAVITY = 9.80665  # m/s²
POINT_RATE_HZ = 100.0
ANALOG_RATE_HZ = 1000.0
SUBFRAMES = int(ANALOG_RATE_HZ / POINT_RATE_HZ)

MARKERS = (
    "LASI", "RASI", "LPSI", "RPSI", "LTHI", "RTHI", "LKNE", "RKNE", "LTIB", "RTIB",
    "LANK", "RANK", "LHEE", "RHEE", "LTOE", "RTOE", "C7", "T10", "CLAV", "STRN", "LSHO", "RSHO",
)  # fmt: skip
MUSCLES = ("RecFem", "TibAnt", "MedGas", "Sol")
EMG_CHANNELS = tuple(f"{side}_{muscle}" for muscle in MUSCLES for side in ("L", "R"))
PLATE_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
# The trial kinds ``synthesize`` makes (static last: each kind's position is its trial index
# in the random streams, so the other trials stay as they were before static was added).
MOVEMENTS = ("heel_raise", "squat", "mvic_plantarflexion", "mvic_dorsiflexion",
             "mvic_knee_extension", "static")  # fmt: skip
TRIAL_FILES = {
    "heel_raise": "heel_raise_01",
    "squat": "squat_01",
    "mvic_plantarflexion": "mvic_plantarflexion",
    "mvic_dorsiflexion": "mvic_dorsiflexion",
    "mvic_knee_extension": "mvic_knee_extension",
    "static": "static_01",
}

# The cohort of seed 001 (section 2): 7 adults, 56.1 ± 6.9 kg, 1.63 ± 0.04 m.
COHORT_SIZE = 7
COHORT_HEIGHT_M = (1.63, 0.04)
COHORT_MASS_KG = (56.1, 6.9)

# Two 600 × 400 mm plates side by side (lab metres): plate 1 under the left foot (+Y).
PLATE_CORNERS_M = (
    ((-0.3, 0.005, 0.0), (-0.3, 0.405, 0.0), (0.3, 0.405, 0.0), (0.3, 0.005, 0.0)),
    ((-0.3, -0.405, 0.0), (-0.3, -0.005, 0.0), (0.3, -0.005, 0.0), (0.3, -0.405, 0.0)),
)
# FORCE_PLATFORM:ORIGIN (mm, plate axes): sensor origin below the surface centre, as Vicon
# writes it (positive z; ezc3d takes the vector with z < 0).
PLATE_ORIGINS_MM = ((1.2, -0.8, 40.5), (-0.9, 0.6, 40.2))
ANKLE_X_M = -0.05  # where the ankles stand, on the plates
SEAT_X_M = -1.2  # the dynamometer chair, off the plates

EMG_BAND_HZ = (20.0, 450.0)
EMG_BASELINE_NOISE_VOLTS = 5e-6

# Activation envelopes a(t) = baseline + gain · profile(t), per movement and muscle. The heel
# raise's plantarflexor gains are set so that EMG − 0.10 (the lower activation bound of the
# study) asks no more plantarflexion of the default model than inverse dynamics does (with
# gains of 0.4 the ankle reserves had to take about 40 N·m back; with these, under 2 N·m).
ENVELOPES: dict[str, dict[str, tuple[float, float]]] = {
    "heel_raise": {"RecFem": (0.03, 0.03), "TibAnt": (0.04, 0.06), "MedGas": (0.06, 0.20),
                   "Sol": (0.08, 0.18)},
    "squat": {"RecFem": (0.05, 0.35), "TibAnt": (0.05, 0.30), "MedGas": (0.05, 0.10),
              "Sol": (0.08, 0.08)},
    "mvic_plantarflexion": {"RecFem": (0.02, 0.05), "TibAnt": (0.02, 0.08),
                            "MedGas": (0.02, 0.98), "Sol": (0.02, 0.98)},
    "mvic_dorsiflexion": {"RecFem": (0.02, 0.05), "TibAnt": (0.02, 0.98),
                          "MedGas": (0.02, 0.10), "Sol": (0.02, 0.10)},
    "mvic_knee_extension": {"RecFem": (0.02, 0.98), "TibAnt": (0.02, 0.10),
                            "MedGas": (0.02, 0.10), "Sol": (0.02, 0.05)},
    # Quiet standing: the heel raise's baselines (its first second), no gain.
    "static": {"RecFem": (0.03, 0.0), "TibAnt": (0.04, 0.0), "MedGas": (0.06, 0.0),
               "Sol": (0.08, 0.0)},
}  # fmt: skip


@dataclass(frozen=True)
class Timing:
    """When the movement happens: quiet, then ``cycles`` of up-hold-down with rests, quiet."""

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

    def profile(self, time: np.ndarray) -> np.ndarray:
        """0 at rest, 1 at the top of each cycle; raised-cosine ramps (smooth velocity)."""
        level = np.zeros_like(time)
        start = self.quiet_before_s
        for _ in range(self.cycles):
            level += _ramp(time, start, self.up_s) - _ramp(
                time, start + self.up_s + self.hold_s, self.down_s
            )
            start += self.up_s + self.hold_s + self.down_s + self.rest_between_s
        return level


def _ramp(time: np.ndarray, start: float, duration: float) -> np.ndarray:
    phase = np.clip((time - start) / duration, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * phase))


DEFAULT_TIMING = {
    "heel_raise": Timing(1.0, 1.0, 0.0, 1.0, 0.5, 1, 1.0),
    "squat": Timing(1.0, 1.5, 0.0, 1.5, 0.5, 1, 1.0),
    "mvic": Timing(1.0, 0.3, 2.4, 0.3, 2.0, 3, 1.0),
    "static": Timing(2.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0),  # no cycle: 2 s of quiet standing
}


@dataclass(frozen=True)
class MovementParameters:
    """The movement's size (see the module docstring for what each one moves)."""

    heel_rise_m: float = 0.05
    com_ahead_of_ankle_m: float = 0.04
    com_behind_mtp_m: float = 0.012
    knee_flexion_deg: float = 90.0
    shank_share_of_knee_flexion: float = 0.35
    pelvis_share_of_trunk_lean: float = 0.4
    seated_knee_flexion_deg: float = 60.0


@dataclass(frozen=True)
class Subject:
    """One synthetic subject: body size and the per-subject draws of the generator."""

    id: str
    height_m: float
    mass_kg: float
    weight_share_left: float
    sway_amplitude_rad: float
    sway_frequency_hz: float
    sway_phase_rad: float
    free_moment_amplitude_nm: float
    emg_max_volts: dict[str, float] = field(default_factory=dict)
    emg_gain_factor: dict[str, float] = field(default_factory=dict)


def make_subject(index: int, seed: int = 0) -> Subject:
    """Subject ``index`` (1-based) of a cohort like seed 001's, drawn from ``(seed, index)``."""
    rng = np.random.default_rng([seed, index])
    height = float(np.clip(rng.normal(*COHORT_HEIGHT_M), 1.50, 1.80))
    mass = float(np.clip(rng.normal(*COHORT_MASS_KG), 42.0, 80.0))
    return Subject(
        id=f"S{index:02d}",
        height_m=round(height, 4),
        mass_kg=round(mass, 2),
        weight_share_left=round(float(rng.uniform(0.47, 0.53)), 4),
        sway_amplitude_rad=round(float(rng.uniform(0.001, 0.003)), 5),
        sway_frequency_hz=round(float(rng.uniform(0.15, 0.35)), 4),
        sway_phase_rad=round(float(rng.uniform(0, 2 * np.pi)), 4),
        free_moment_amplitude_nm=round(float(rng.uniform(0.1, 0.5)), 4),
        emg_max_volts={
            channel: round(float(rng.uniform(0.3e-3, 1.5e-3)), 7) for channel in EMG_CHANNELS
        },
        emg_gain_factor={
            channel: round(float(rng.uniform(0.85, 1.15)), 4) for channel in EMG_CHANNELS
        },
    )


# --- body geometry ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Body:
    """Joint heights, segment lengths and marker offsets (lab axes, upright pose), in metres."""

    height: float

    @property
    def k(self) -> float:  # breadth/depth scale, 1 at 1.70 m
        return self.height / 1.70

    @property
    def ankle_height(self) -> float:
        return 0.039 * self.height

    @property
    def shank(self) -> float:
        return (0.285 - 0.039) * self.height

    @property
    def thigh(self) -> float:
        return (0.51 - 0.285) * self.height

    @property
    def hip_height(self) -> float:
        return 0.51 * self.height

    @property
    def hip_half_width(self) -> float:
        return 0.09 * self.k

    def mtp_offset(self) -> np.ndarray:
        """MTP joint (the heel-raise pivot) from the ankle joint centre."""
        return np.array([0.135 * self.k, 0.0, -self.ankle_height + 0.015])

    def foot_offsets(self, lateral: float) -> dict[str, np.ndarray]:
        k, h = self.k, self.ankle_height
        return {
            "ANK": np.array([0.0, lateral * 0.035 * k, 0.0]),
            "HEE": np.array([-0.065 * k, 0.0, -h + 0.03]),
            "TOE": np.array([0.14 * k, 0.0, -h + 0.035]),
        }

    def foot_com_offset(self) -> np.ndarray:
        return np.array([0.05 * self.k, 0.0, -0.5 * self.ankle_height])

    def shank_offsets(self, lateral: float) -> dict[str, np.ndarray]:
        return {"TIB": np.array([0.01 * self.k, lateral * 0.055 * self.k, 0.35 * self.shank])}

    def thigh_offsets(self, lateral: float) -> dict[str, np.ndarray]:
        k = self.k
        return {
            "KNE": np.array([0.0, lateral * 0.05 * k, 0.0]),
            "THI": np.array([0.01 * k, lateral * 0.075 * k, 0.4 * self.thigh]),
        }

    def pelvis_offsets(self) -> dict[str, np.ndarray]:
        k = self.k
        return {
            "LASI": np.array([0.055 * k, 0.12 * k, 0.06 * k]),
            "RASI": np.array([0.055 * k, -0.12 * k, 0.06 * k]),
            "LPSI": np.array([-0.11 * k, 0.045 * k, 0.085 * k]),
            "RPSI": np.array([-0.11 * k, -0.045 * k, 0.085 * k]),
        }

    def trunk_offsets(self) -> dict[str, np.ndarray]:
        k, height, hip = self.k, self.height, self.hip_height
        return {
            "C7": np.array([-0.075 * k, 0.0, 0.832 * height - hip]),
            "T10": np.array([-0.10 * k, 0.0, 0.70 * height - hip]),
            "CLAV": np.array([0.06 * k, 0.0, 0.812 * height - hip]),
            "STRN": np.array([0.10 * k, 0.0, 0.72 * height - hip]),
            "LSHO": np.array([-0.005 * k, 0.175 * k, 0.818 * height - hip]),
            "RSHO": np.array([-0.005 * k, -0.175 * k, 0.818 * height - hip]),
        }

    def trunk_com_offset(self) -> np.ndarray:
        return np.array([0.0, 0.0, 0.5 * (0.818 - 0.51) * self.height])


_MASS_FRACTION = {"foot": 0.0145, "shank": 0.0465, "thigh": 0.100, "trunk": 0.678}
_SHANK_COM_FROM_ANKLE = 0.567  # Winter: 0.433 of the shank from the knee
_THIGH_COM_FROM_KNEE = 0.567  # Winter: 0.433 of the thigh from the hip


def _rotate_y(angle: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Rotate ``vector`` (3,) by ``angle`` (frames,) about lab +Y: frames × 3.

    A positive angle tips a segment's upper end forward (+X) and its front end down.
    """
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = vector
    return np.stack([c * x + s * z, np.full_like(angle, y), -s * x + c * z], axis=-1)


@dataclass(frozen=True)
class _Pose:
    """Segment angles about lab +Y (frames,) and where each foot's pivot is."""

    foot_angle: np.ndarray
    foot_pivot_offset: np.ndarray  # (3,) pivot from the ankle, in the upright foot
    foot_pivot: dict[str, np.ndarray]  # side -> frames × 3, where the pivot is in the lab
    shank: np.ndarray
    thigh: np.ndarray
    pelvis: np.ndarray
    trunk: np.ndarray
    lateral_shift: float = 0.0  # m along +Y, everything above the ankles


def _place(body: _Body, pose: _Pose) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Marker trajectories (label -> frames × 3), the centre of mass and the ankles (m)."""
    markers: dict[str, np.ndarray] = {}
    com = np.zeros((len(pose.shank), 3))
    hips = {}
    ankles = {}
    shift = np.array([0.0, pose.lateral_shift, 0.0])
    for side, lateral in (("L", 1.0), ("R", -1.0)):
        pivot = pose.foot_pivot[side]

        def on_foot(offset: np.ndarray, pivot=pivot) -> np.ndarray:
            return pivot + _rotate_y(pose.foot_angle, offset - pose.foot_pivot_offset)

        ankle = on_foot(np.zeros(3))
        ankles[side] = ankle
        for name, offset in body.foot_offsets(lateral).items():
            markers[side + name] = on_foot(offset)
        knee = ankle + _rotate_y(pose.shank, np.array([0.0, 0.0, body.shank])) + shift
        for name, offset in body.shank_offsets(lateral).items():
            markers[side + name] = ankle + _rotate_y(pose.shank, offset) + shift
        hip = knee + _rotate_y(pose.thigh, np.array([0.0, 0.0, body.thigh]))
        for name, offset in body.thigh_offsets(lateral).items():
            markers[side + name] = knee + _rotate_y(pose.thigh, offset)
        hips[side] = hip
        shank_com = (
            ankle
            + shift
            + _rotate_y(pose.shank, np.array([0.0, 0.0, _SHANK_COM_FROM_ANKLE * body.shank]))
        )
        thigh_com = knee + _rotate_y(
            pose.thigh, np.array([0.0, 0.0, _THIGH_COM_FROM_KNEE * body.thigh])
        )
        com += _MASS_FRACTION["foot"] * on_foot(body.foot_com_offset())
        com += _MASS_FRACTION["shank"] * shank_com + _MASS_FRACTION["thigh"] * thigh_com
    mid_hip = 0.5 * (hips["L"] + hips["R"])
    for name, offset in body.pelvis_offsets().items():
        markers[name] = mid_hip + _rotate_y(pose.pelvis, offset)
    for name, offset in body.trunk_offsets().items():
        markers[name] = mid_hip + _rotate_y(pose.trunk, offset)
    com += _MASS_FRACTION["trunk"] * (mid_hip + _rotate_y(pose.trunk, body.trunk_com_offset()))
    com /= sum(_MASS_FRACTION[s] for s in ("foot", "shank", "thigh")) * 2 + _MASS_FRACTION["trunk"]
    return markers, com, np.stack([ankles["L"], ankles["R"]])


def _standing_pivots(body: _Body, frames: int, offset: np.ndarray) -> dict[str, np.ndarray]:
    pivots = {}
    for side, lateral in (("L", 1.0), ("R", -1.0)):
        ankle = np.array([ANKLE_X_M, lateral * body.hip_half_width, body.ankle_height])
        pivots[side] = np.broadcast_to(ankle + offset, (frames, 3))
    return pivots


def _solve(function, low: float, high: float) -> float:
    from scipy.optimize import brentq

    return float(brentq(function, low, high, xtol=1e-12))


# --- the movements ---------------------------------------------------------------------------


def _heel_raise_pose(body, time, profile, sway, params, lateral_shift):
    frames = len(time)
    mtp = body.mtp_offset()
    heel = body.foot_offsets(1.0)["HEE"] - mtp

    def heel_rise(angle: float) -> float:
        return float(_rotate_y(np.array([angle]), heel)[0, 2] - heel[2]) - params.heel_rise_m

    foot_peak = _solve(heel_rise, 0.0, 1.0)
    pivots = _standing_pivots(body, 1, mtp)

    def com_x(foot: float, lean: float) -> float:
        one = np.array([lean])
        pose = _Pose(np.array([foot]), mtp, pivots, one, one, one, one, lateral_shift)
        return float(_place(body, pose)[1][0, 0])

    ankle_x = ANKLE_X_M
    mtp_x = ANKLE_X_M + mtp[0]
    lean_rest = _solve(lambda g: com_x(0.0, g) - ankle_x - params.com_ahead_of_ankle_m, -0.5, 0.5)
    lean_up = _solve(lambda g: com_x(foot_peak, g) - mtp_x + params.com_behind_mtp_m, -0.5, 0.5)
    lean = lean_rest + (lean_up - lean_rest) * profile + sway
    pose = _Pose(
        foot_angle=foot_peak * profile,
        foot_pivot_offset=mtp,
        foot_pivot=_standing_pivots(body, frames, mtp),
        shank=lean,
        thigh=lean,
        pelvis=lean,
        trunk=lean,
        lateral_shift=lateral_shift,
    )
    solved = {"foot_rotation_peak_rad": foot_peak, "lean_rest_rad": lean_rest,
              "lean_up_rad": lean_up}  # fmt: skip
    return pose, solved


def _squat_pose(body, time, profile, sway, params, lateral_shift):
    frames = len(time)
    knee = np.deg2rad(params.knee_flexion_deg)
    shank_peak = float(params.shank_share_of_knee_flexion * knee)
    thigh_peak = float(-(1.0 - params.shank_share_of_knee_flexion) * knee)
    pivots = _standing_pivots(body, 1, np.zeros(3))
    zero = np.zeros(1)

    def com_x(lean: float, shank: float, thigh: float, trunk: float) -> float:
        pelvis = params.pelvis_share_of_trunk_lean * trunk
        pose = _Pose(zero, np.zeros(3), pivots, np.array([lean + shank]),
                     np.array([lean + thigh]), np.array([lean + pelvis]),
                     np.array([lean + trunk]), lateral_shift)  # fmt: skip
        return float(_place(body, pose)[1][0, 0])

    lean_rest = _solve(
        lambda g: com_x(g, 0.0, 0.0, 0.0) - ANKLE_X_M - params.com_ahead_of_ankle_m, -0.5, 0.5
    )
    rest_x = ANKLE_X_M + params.com_ahead_of_ankle_m
    trunk_peak = _solve(
        lambda t: com_x(lean_rest, shank_peak, thigh_peak, t) - rest_x, 0.0, np.pi / 2
    )
    base = lean_rest + sway
    pose = _Pose(
        foot_angle=np.zeros(frames),
        foot_pivot_offset=np.zeros(3),
        foot_pivot=_standing_pivots(body, frames, np.zeros(3)),
        shank=base + shank_peak * profile,
        thigh=base + thigh_peak * profile,
        pelvis=base + params.pelvis_share_of_trunk_lean * trunk_peak * profile,
        trunk=base + trunk_peak * profile,
        lateral_shift=lateral_shift,
    )
    solved = {"lean_rest_rad": lean_rest, "shank_peak_rad": shank_peak,
              "thigh_peak_rad": thigh_peak, "trunk_peak_rad": trunk_peak}  # fmt: skip
    return pose, solved


def _static_pose(body, time, sway, params, lateral_shift):
    """The neutral standing pose: every segment at one lean about the ankles (all joint angles
    zero), the lean that puts the centre of mass ``com_ahead_of_ankle_m`` ahead of the ankles,
    plus the sway."""
    frames = len(time)
    pivots = _standing_pivots(body, 1, np.zeros(3))

    def com_x(lean: float) -> float:
        one = np.array([lean])
        pose = _Pose(np.zeros(1), np.zeros(3), pivots, one, one, one, one, lateral_shift)
        return float(_place(body, pose)[1][0, 0])

    lean_rest = _solve(lambda g: com_x(g) - ANKLE_X_M - params.com_ahead_of_ankle_m, -0.5, 0.5)
    lean = lean_rest + sway
    pose = _Pose(
        foot_angle=np.zeros(frames),
        foot_pivot_offset=np.zeros(3),
        foot_pivot=_standing_pivots(body, frames, np.zeros(3)),
        shank=lean,
        thigh=lean,
        pelvis=lean,
        trunk=lean,
        lateral_shift=lateral_shift,
    )
    return pose, {"lean_rest_rad": lean_rest}


def _seated_pose(body, time, params):
    """Hip 90°, knee ``seated_knee_flexion_deg``, ankle neutral, upright trunk; chair at
    SEAT_X_M with the hips at knee height (thighs horizontal)."""
    frames = len(time)
    thigh = -np.pi / 2  # thigh forward, horizontal
    shank = float(-(np.pi / 2 - np.deg2rad(params.seated_knee_flexion_deg)))
    pivots = {}
    for side, lateral in (("L", 1.0), ("R", -1.0)):
        hip = np.array([SEAT_X_M, lateral * body.hip_half_width, 0.285 * body.height + 0.1])
        knee = hip - _rotate_y(np.array([thigh]), np.array([0.0, 0.0, body.thigh]))[0]
        ankle = knee - _rotate_y(np.array([shank]), np.array([0.0, 0.0, body.shank]))[0]
        pivots[side] = np.broadcast_to(ankle, (frames, 3))
    constant = np.ones(frames)
    pose = _Pose(
        foot_angle=shank * constant,
        foot_pivot_offset=np.zeros(3),
        foot_pivot=pivots,
        shank=shank * constant,
        thigh=thigh * constant,
        pelvis=np.zeros(frames),
        trunk=np.zeros(frames),
    )
    return pose, {"thigh_rad": thigh, "shank_rad": shank}


# --- a whole trial ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticTrial:
    """One trial's arrays (lab frame, SI) and the truth record that rebuilds them.

    ``markers`` frames × 22 × 3 (m) at 100 Hz; plate arrays samples × 3 at 1000 Hz, index 0 =
    plate 1 (left foot): ``force`` (N, on the subject), ``centre_of_pressure`` (m, zero while
    unloaded), ``free_moment`` (N·m, vertical); ``activation`` and ``emg`` samples × channels.
    """

    name: str
    movement: str
    point_time: np.ndarray
    analog_time: np.ndarray
    markers: np.ndarray
    force: np.ndarray
    centre_of_pressure: np.ndarray
    free_moment: np.ndarray
    plate_analog: np.ndarray  # samples × 12: Fx..Mz of plate 1 then plate 2 (N, N·mm)
    activation: np.ndarray
    emg: np.ndarray
    truth: dict[str, Any]


def synthesize(
    subject: Subject,
    movement: str,
    *,
    seed: int = 0,
    timing: Timing | None = None,
    params: MovementParameters | None = None,
    trial_number: int | None = None,
) -> SyntheticTrial:
    """Compute one trial of ``subject`` (see the module docstring)."""
    if movement not in MOVEMENTS:
        raise ValueError(f"movement must be one of {MOVEMENTS}, not {movement!r}")
    params = params or MovementParameters()
    kind = "mvic" if movement.startswith("mvic") else movement
    timing = timing or DEFAULT_TIMING[kind]
    trial_index = MOVEMENTS.index(movement) + 1 if trial_number is None else trial_number
    body = _Body(subject.height_m)

    n_frames = round(timing.duration_s * POINT_RATE_HZ)
    n_samples = n_frames * SUBFRAMES
    analog_time = np.arange(n_samples) / ANALOG_RATE_HZ
    point_time = analog_time[::SUBFRAMES]
    profile = timing.profile(analog_time)
    sway = subject.sway_amplitude_rad * np.sin(
        2 * np.pi * subject.sway_frequency_hz * analog_time + subject.sway_phase_rad
    )
    share_left = subject.weight_share_left
    feet_y = 2 * body.hip_half_width
    # Shift the body over the feet so that the centre of mass sits over the shared CoP.
    lateral_shift = (share_left - 0.5) * feet_y

    if kind == "heel_raise":
        pose, solved = _heel_raise_pose(body, analog_time, profile, sway, params, lateral_shift)
    elif kind == "squat":
        pose, solved = _squat_pose(body, analog_time, profile, sway, params, lateral_shift)
    elif kind == "static":
        pose, solved = _static_pose(body, analog_time, sway, params, lateral_shift)
    else:
        pose, solved = _seated_pose(body, analog_time, params)
    marker_paths, com, ankles = _place(body, pose)
    markers = np.stack([marker_paths[label] for label in MARKERS], axis=1)[::SUBFRAMES]

    force = np.zeros((2, n_samples, 3))
    cop = np.zeros((2, n_samples, 3))
    free = np.zeros((2, n_samples, 3))
    if kind != "mvic":
        dt = 1.0 / ANALOG_RATE_HZ
        velocity = np.gradient(com, dt, axis=0, edge_order=2)
        acceleration = np.gradient(velocity, dt, axis=0, edge_order=2)
        total = subject.mass_kg * (acceleration + np.array([0.0, 0.0, GRAVITY]))
        cop_x = com[:, 0] - com[:, 2] * acceleration[:, 0] / (GRAVITY + acceleration[:, 2])
        torque = subject.free_moment_amplitude_nm * np.sin(2 * np.pi * 0.5 * analog_time)
        for plate, (share, side) in enumerate(((share_left, 0), (1 - share_left, 1))):
            force[plate] = share * total
            cop[plate, :, 0] = cop_x
            cop[plate, :, 1] = ankles[side, 0, 1]
            free[plate, :, 2] = (1 if plate == 0 else -1) * share * torque
    plate_analog = np.hstack(
        [_plate_channels(plate, force[plate], cop[plate], free[plate]) for plate in range(2)]
    )

    rng = np.random.default_rng([seed, int(subject.id[1:]), trial_index])
    envelopes = ENVELOPES[movement]
    activation = np.empty((n_samples, len(EMG_CHANNELS)))
    emg = np.empty_like(activation)
    noise = _band_limited_noise(rng, n_samples, len(EMG_CHANNELS))
    baseline = rng.standard_normal((n_samples, len(EMG_CHANNELS))) * EMG_BASELINE_NOISE_VOLTS
    for column, channel in enumerate(EMG_CHANNELS):
        level, gain = envelopes[channel.split("_", 1)[1]]
        if kind != "mvic":
            gain *= subject.emg_gain_factor[channel]
        activation[:, column] = np.clip(level + gain * profile, 0.0, 1.0)
        emg[:, column] = subject.emg_max_volts[channel] * activation[:, column] * noise[:, column]
    emg += baseline

    name = TRIAL_FILES[movement]
    truth = {
        "generator": {"module": "histact.subjects.synthetic", "histact_version": __version__},
        "seed": seed,
        "trial_index": trial_index,
        "name": name,
        "movement": movement,
        "subject": asdict(subject),
        "timing": asdict(timing),
        "parameters": asdict(params),
        "solved": solved,
        "rates_hz": {"point": POINT_RATE_HZ, "analog": ANALOG_RATE_HZ},
        "frames": n_frames,
        "lab_frame": "Vicon: Z up, subject faces +X, +Y is the subject's left; C3D in mm",
        "markers": list(MARKERS),
        "plates": [
            {
                "number": plate + 1,
                "foot": ("left", "right")[plate],
                "type": 2,
                "corners_m": [list(corner) for corner in PLATE_CORNERS_M[plate]],
                "origin_mm": list(PLATE_ORIGINS_MM[plate]),
                "channels": [f"{channel}{plate + 1}" for channel in PLATE_CHANNELS],
            }
            for plate in range(2)
        ],
        "emg": {
            "channels": list(EMG_CHANNELS),
            "units": "V",
            "envelope": "a(t) = baseline + gain * profile(t), gain scaled by the subject's "
            "emg_gain_factor except in MVIC trials, clipped to [0, 1]",
            "baseline_and_gain": {
                channel: list(envelopes[channel.split("_", 1)[1]]) for channel in EMG_CHANNELS
            },
            "band_hz": list(EMG_BAND_HZ),
            "baseline_noise_volts": EMG_BASELINE_NOISE_VOLTS,
        },
        "summary": {
            "duration_s": timing.duration_s,
            "heel_marker_rise_m": float(np.ptp(markers[:, MARKERS.index("LHEE"), 2])),
            "pelvis_drop_m": float(np.ptp(markers[:, MARKERS.index("LASI"), 2])),
            "peak_vertical_force_n": float(force[:, :, 2].sum(axis=0).max()),
            "body_weight_n": subject.mass_kg * GRAVITY,
            "cop_x_range_m": [float(cop[0, :, 0].min()), float(cop[0, :, 0].max())],
        },
    }
    return SyntheticTrial(
        name=name,
        movement=movement,
        point_time=point_time,
        analog_time=analog_time,
        markers=markers,
        force=force,
        centre_of_pressure=cop,
        free_moment=free,
        plate_analog=plate_analog,
        activation=activation,
        emg=emg,
        truth=truth,
    )


def trial_from_truth(truth: dict[str, Any]) -> SyntheticTrial:
    """Rebuild a trial's arrays from the JSON record written beside its C3D."""
    return synthesize(
        Subject(**truth["subject"]),
        truth["movement"],
        seed=truth["seed"],
        timing=Timing(**truth["timing"]),
        params=MovementParameters(**truth["parameters"]),
        trial_number=truth["trial_index"],
    )


def _band_limited_noise(rng: np.random.Generator, samples: int, channels: int) -> np.ndarray:
    """Gaussian noise, 20-450 Hz (4th-order Butterworth, zero phase), unit RMS per channel."""
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, EMG_BAND_HZ, btype="bandpass", fs=ANALOG_RATE_HZ, output="sos")
    noise = sosfiltfilt(sos, rng.standard_normal((samples, channels)), axis=0)
    return noise / np.sqrt(np.mean(noise**2, axis=0))


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    """The plate's axes in the lab (columns x, y, z), built from its corners as ezc3d does."""
    x = corners[0] - corners[1]
    y = corners[0] - corners[3]
    z = np.cross(x, y)
    y = np.cross(z, x)
    return np.column_stack([x / np.linalg.norm(x), y / np.linalg.norm(y), z / np.linalg.norm(z)])


def _plate_channels(plate: int, force: np.ndarray, cop: np.ndarray, free: np.ndarray):
    """Analog channels (samples × 6: N, N·mm) that a type-2 plate shows for this wrench.

    The inverse of ezc3d's type-2 computation: with plate axes ``R``, ``F_raw = Rᵀ F``,
    ``c = Rᵀ (CoP - centre)``, the moment about the surface centre ``M' = Rᵀ T - F_raw × c``
    and the channels' moment about the sensor origin ``M_raw = M' - F_raw × o`` (``o`` as
    ezc3d takes ORIGIN: with z < 0), all in mm and N·mm.
    """
    corners = np.array(PLATE_CORNERS_M[plate]) * 1000.0
    centre = corners.mean(axis=0)
    axes = _plate_axes(corners)
    origin = np.array(PLATE_ORIGINS_MM[plate])
    origin = -origin if origin[2] > 0 else origin
    force_raw = force @ axes
    loaded = np.abs(force[:, 2]) > 0
    arm = np.where(loaded[:, None], cop * 1000.0 - centre, 0.0) @ axes
    moment_centre = free * 1000.0 @ axes - np.cross(force_raw, arm)
    moment_raw = moment_centre - np.cross(force_raw, origin)
    return np.hstack([force_raw, moment_raw])


# --- files -----------------------------------------------------------------------------------


def write_trial_c3d(path: str | os.PathLike[str], trial: SyntheticTrial) -> None:
    """Write ``trial`` as a Vicon-style C3D (mm, float storage) with ezc3d, atomically."""
    import ezc3d

    c3d = ezc3d.c3d()
    parameters = c3d["parameters"]
    parameters["POINT"]["RATE"]["value"] = np.array([POINT_RATE_HZ])
    parameters["POINT"]["LABELS"]["value"] = list(MARKERS)
    parameters["POINT"]["DESCRIPTIONS"]["value"] = ["Plug-in-Gait"] * len(MARKERS)
    parameters["POINT"]["UNITS"]["value"] = ["mm"]
    labels = [f"{channel}{plate}" for plate in (1, 2) for channel in PLATE_CHANNELS]
    labels += list(EMG_CHANNELS)
    units = (["N"] * 3 + ["Nmm"] * 3) * 2 + ["V"] * len(EMG_CHANNELS)
    descriptions = [f"Force Plate [{plate}]" for plate in (1, 2) for _ in PLATE_CHANNELS]
    descriptions += ["EMG"] * len(EMG_CHANNELS)
    parameters["ANALOG"]["RATE"]["value"] = np.array([ANALOG_RATE_HZ])
    parameters["ANALOG"]["LABELS"]["value"] = labels
    parameters["ANALOG"]["DESCRIPTIONS"]["value"] = descriptions
    parameters["ANALOG"]["UNITS"]["value"] = units
    parameters["ANALOG"]["SCALE"]["value"] = np.ones(len(labels))
    parameters["ANALOG"]["OFFSET"]["value"] = np.zeros(len(labels), dtype=int)
    # Setting values keeps each parameter's C3D type (TYPE, CHANNEL, USED are INT).
    plates = parameters["FORCE_PLATFORM"]
    plates["USED"]["value"] = np.array([2])
    plates["TYPE"]["value"] = np.array([2, 2])
    plates["ZERO"]["value"] = np.array([1, 0])
    plates["CORNERS"]["value"] = np.transpose(np.array(PLATE_CORNERS_M) * 1000.0, (2, 1, 0))
    plates["ORIGIN"]["value"] = np.array(PLATE_ORIGINS_MM).T
    plates["CHANNEL"]["value"] = np.arange(1, 13).reshape(2, 6).T
    c3d.add_parameter("SUBJECTS", "NAMES", [trial.truth["subject"]["id"]])
    c3d.add_parameter("SUBJECTS", "MARKER_SETS", ["PlugInGait"])
    c3d.add_parameter("MANUFACTURER", "COMPANY", ["histact"])
    c3d.add_parameter("MANUFACTURER", "SOFTWARE", ["histact histact.subjects.synthetic"])
    c3d.add_parameter("MANUFACTURER", "VERSION_LABEL", [__version__])

    points = np.ones((4, len(MARKERS), len(trial.point_time)))
    points[:3] = np.transpose(trial.markers * 1000.0, (2, 1, 0))
    c3d["data"]["points"] = points
    analogs = np.hstack([trial.plate_analog, trial.emg]).T[None, :, :]
    c3d["data"]["analogs"] = np.ascontiguousarray(analogs)

    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".c3d", dir=target.parent)
    os.close(fd)
    try:
        c3d.write(temporary)
        from histact.io.atomic import readable_mode

        os.chmod(temporary, readable_mode())  # mkstemp made it private (0600)
        os.replace(temporary, target)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _write_json(path: Path, record: dict[str, Any]) -> None:
    from histact.io.atomic import atomic_write

    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(json.dumps(record, indent=2, allow_nan=False) + "\n")


def generate_subjects(
    out: str | os.PathLike[str], *, n_subjects: int = COHORT_SIZE, seed: int = 0
) -> list[Path]:
    """Write ``out/S01/<trial>.c3d`` and ``<trial>.truth.json`` for every subject and movement,
    and ``out/subjects.json`` (the manifest). Everything is computed before the first write."""
    if n_subjects < 1:
        raise ValueError("n_subjects must be at least 1")
    out = Path(out)
    trials = [
        synthesize(make_subject(index, seed), movement, seed=seed)
        for index in range(1, n_subjects + 1)
        for movement in MOVEMENTS
    ]
    written: list[Path] = []
    manifest: dict[str, Any] = {
        "generator": {"module": "histact.subjects.synthetic", "histact_version": __version__},
        "seed": seed,
        "subjects": {},
    }
    for trial in trials:
        subject = trial.truth["subject"]["id"]
        folder = out / subject
        c3d_path = folder / f"{trial.name}.c3d"
        truth_path = folder / f"{trial.name}.truth.json"
        write_trial_c3d(c3d_path, trial)
        _write_json(truth_path, trial.truth)
        written += [c3d_path, truth_path]
        entry = manifest["subjects"].setdefault(
            subject,
            {key: trial.truth["subject"][key] for key in ("height_m", "mass_kg")} | {"trials": []},
        )
        entry["trials"].append(f"{subject}/{trial.name}.c3d")
    manifest_path = out / "subjects.json"
    _write_json(manifest_path, manifest)
    written.append(manifest_path)
    return written
