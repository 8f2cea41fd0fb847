"""Synthetic subjects with a known answer: lab sessions of Kosterina et al. (2013, seed 001)
made from the default model, with the history hypothesis (or none, or another) in the truth.

``generate_subjects(out, SubjectsSettings(...))`` writes, for each subject ``S01``, ``S02``, ...:

- ``out/Sxx/<trial>.c3d``: Vicon-style C3D (markers in mm at 100 Hz, lab Z up, the subject
  facing +X; two type-2 force plates, left foot on plate 1; raw EMG of RecFem, TibAnt, MedGas and
  Sol on both sides in V at 1000 Hz);
- ``out/Sxx/truth/``: ``model.osim`` (the scaled model the trials were made with),
  ``truth.json`` (every parameter) and per trial ``<trial>/coordinates.mot``,
  ``generalized_forces.sto``, ``force.sto``, ``activation.sto`` (with the history effect),
  ``activation_no_history.sto``, ``excitation.sto``, ``work.sto``, ``dF.sto`` (MVIC trials:
  coordinates, activations and excitation only; loaded trials also their ``model.osim``);

and ``out/subjects.json`` (the cohort) and ``out/study.toml`` (a ``histact study`` config for
the folder). The same settings always give the same bytes, whatever the number of processes.

The protocol (seed 001 section 2.1): ``static_01`` (2 s of quiet standing); three seated MVIC
trials (``mvic_plantarflexion``, ``mvic_dorsiflexion``, ``mvic_knee_extension``: hip 90°, knee
60°, ankle neutral, three 2.4 s maximal contractions); ``heel_raise_01`` (3 cycles: 1 s up, 3 s
on the toes, 1 s down, 1 s between); ``squat_01`` (3 cycles: 1.5 s down to 90° of knee flexion,
1.5 s up, 0.5 s between); and for the pilot subject (``--pilot``, default S01) the pilot study's
squats: ``squat_slow_01`` (2.5 s down and up), ``squat_fast_01`` (1.0 s), and both again with
2 × 20 kg at the shoulders (``squat_slow_loaded_01``, ``squat_fast_loaded_01``: the model's torso
carries the masses, so the plates feel them). Every movement trial starts and ends with 1 s of
quiet standing.

How each part is made: :mod:`histact.subjects.cohort` (subjects, scaled models),
:mod:`histact.subjects.motion` (poses, markers), :mod:`histact.subjects.dynamics` (ground
reactions, generalized forces), :mod:`histact.subjects.muscles` (sharing, compliant units,
history, excitation), :mod:`histact.subjects.emg` (EMG).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import time as clock
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from histact import __version__
from histact.algorithms.muscle_force import rigid_tendon_forces
from histact.muscle.variants import thelen2003_stack
from histact.stages.subjects import SubjectsResult
from histact.subjects.cohort import (
    COHORT_SIZE,
    EMG_CHANNELS,
    EMG_MUSCLES,
    MODEL_STATURE_M,
    Subject,
    channel_muscles,
    loaded_model,
    make_subject,
    scale_factors,
    subject_model,
)
from histact.subjects.dynamics import (
    PLATE_CHANNELS,
    PLATE_CORNERS_M,
    PLATE_ORIGINS_MM,
    GroundReactions,
    StandingDynamics,
    analog_plates,
    model_to_lab,
)
from histact.subjects.emg import ANALOG_RATE_HZ, synthesize_emg
from histact.subjects.manifest import truth_line
from histact.subjects.motion import (
    POINT_RATE_HZ,
    Design,
    Motion,
    PosePath,
    Timing,
    pose_path,
    seated_motion,
    soft_tissue_noise,
    standing_motion,
)
from histact.subjects.muscles import (
    SHARING_RULE,
    MuscleTruth,
    excitation_of,
    muscle_truth,
    mvic_activation,
    share_forces,
)
from histact.subjects.settings import PILOT_TRIALS, SubjectsSettings

SUBFRAMES = int(ANALOG_RATE_HZ / POINT_RATE_HZ)
MVIC_BASELINE = 0.02  # activation of the muscles an MVIC trial does not target
#: Compared muscles of seed 001 section 3, per movement (paper names).
COMPARED = {"heel_raise": ("MedGas", "Sol"), "squat": ("TibAnt", "RecFem")}


@dataclass(frozen=True)
class TrialSpec:
    """One trial of the protocol: its C3D name, movement design, timing and load."""

    name: str
    number: int  # its index in the random streams (fixed per name)
    design: Design
    timing: Timing
    load_kg: float = 0.0
    pilot: bool = False

    @property
    def movement(self) -> str:
        """The movement the study groups it under (``squat_fast_loaded_01`` → squat...)."""
        return self.design.kind

    @property
    def moves(self) -> bool:
        return self.design.kind in ("heel_raise", "squat")


QUIET = 1.0
_MVIC_TIMING = Timing(QUIET, 0.3, 2.4, 0.3, 2.0, 3, QUIET)
MVIC_TARGETS = {
    "mvic_plantarflexion": ("soleus", "med_gas", "tib_post"),
    "mvic_dorsiflexion": ("tib_ant",),
    "mvic_knee_extension": ("rect_fem", "vas_int"),
}
PROTOCOL: tuple[TrialSpec, ...] = (
    TrialSpec("static_01", 1, Design("static"), Timing(2.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0)),
    TrialSpec("mvic_plantarflexion", 2, Design("seated"), _MVIC_TIMING),
    TrialSpec("mvic_dorsiflexion", 3, Design("seated"), _MVIC_TIMING),
    TrialSpec("mvic_knee_extension", 4, Design("seated"), _MVIC_TIMING),
    TrialSpec("heel_raise_01", 5, Design("heel_raise"),
              Timing(QUIET, 1.0, 3.0, 1.0, 1.0, 3, QUIET)),
    TrialSpec("squat_01", 6, Design("squat"), Timing(QUIET, 1.5, 0.0, 1.5, 0.5, 3, QUIET)),
    TrialSpec("squat_slow_01", 7, Design("squat"), Timing(QUIET, 2.5, 0.0, 2.5, 0.5, 3, QUIET),
              pilot=True),
    TrialSpec("squat_fast_01", 8, Design("squat"), Timing(QUIET, 1.0, 0.0, 1.0, 0.5, 3, QUIET),
              pilot=True),
    TrialSpec("squat_slow_loaded_01", 9, Design("squat"),
              Timing(QUIET, 2.5, 0.0, 2.5, 0.5, 3, QUIET), load_kg=40.0, pilot=True),
    TrialSpec("squat_fast_loaded_01", 10, Design("squat"),
              Timing(QUIET, 1.0, 0.0, 1.0, 0.5, 3, QUIET), load_kg=40.0, pilot=True),
)  # fmt: skip
TRIALS = {spec.name: spec for spec in PROTOCOL}
MVIC_TRIALS = tuple(name for name in TRIALS if name.startswith("mvic"))
MOVEMENT_TRIALS = tuple(spec.name for spec in PROTOCOL if spec.moves and not spec.pilot)
if tuple(spec.name for spec in PROTOCOL if spec.pilot) != PILOT_TRIALS:
    raise RuntimeError("PROTOCOL's pilot trials are not histact.subjects.settings.PILOT_TRIALS")
TRUTH_FILES = (
    "coordinates.mot",
    "generalized_forces.sto",
    "force.sto",
    "activation.sto",
    "activation_no_history.sto",
    "excitation.sto",
    "work.sto",
    "dF.sto",
)


def protocol(subject_index: int, settings: SubjectsSettings) -> tuple[TrialSpec, ...]:
    """The trials a subject does: every subject the protocol, the pilot also the pilot's."""
    return tuple(s for s in PROTOCOL if not s.pilot or subject_index == settings.pilot)


# ---------------------------------------------------------------------------------------------
# One trial in memory
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SyntheticTrial:
    """One trial's arrays and its truth.

    Lab frame (C3D): ``markers`` frames × markers × 3 (m, NaN in a gap), ``plate_analog``
    samples × 12 (N, N·mm), ``emg`` samples × channels (V). Model frame (truth):
    ``motion`` (coordinates, speeds, accelerations), ``reactions`` at the point rate,
    ``generalized_forces`` frames × coordinates, ``muscles`` (frames × muscles).
    """

    spec: TrialSpec
    subject: Subject
    point_time: np.ndarray
    analog_time: np.ndarray
    markers: np.ndarray
    plate_analog: np.ndarray
    emg: np.ndarray
    motion: Motion
    reactions: GroundReactions | None
    generalized_forces: np.ndarray | None
    muscles: MuscleTruth | None
    activation: np.ndarray
    excitation: np.ndarray
    model_name: str
    record: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.spec.name


@dataclass(frozen=True, eq=False)
class SubjectData:
    """A subject: its draws, its scaled model (and the loaded one) and its trials."""

    subject: Subject
    model: Any
    loaded: Any
    k_hist: dict[str, float]
    trials: tuple[SyntheticTrial, ...]
    record: dict[str, Any]


class _Maker:
    """Makes one subject's trials (the models and pose paths are computed once)."""

    def __init__(self, subject: Subject, settings: SubjectsSettings, generic):
        self.subject = subject
        self.settings = settings
        self.model = subject_model(subject, generic)
        self._loaded = None
        self._paths: dict[tuple[str, bool], PosePath] = {}
        self.k_hist = settings.k_hist_per_muscle(self.model.muscle_names)
        self.k_array = np.array([self.k_hist[m] for m in self.model.muscle_names])

    @property
    def loaded(self):
        if self._loaded is None:
            self._loaded = loaded_model(self.model)
        return self._loaded

    def path(self, design: Design, loaded: bool) -> PosePath:
        key = (design.kind, loaded)
        if key not in self._paths:
            self._paths[key] = pose_path(self.loaded if loaded else self.model, design)
        return self._paths[key]

    def rng(self, spec: TrialSpec, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.settings.seed, self.subject.index, spec.number, stream])

    def trial(self, spec: TrialSpec) -> SyntheticTrial:
        subject, settings, model = self.subject, self.settings, self.model
        frames = round(spec.timing.duration_s * POINT_RATE_HZ)
        point_time = np.arange(frames) / POINT_RATE_HZ
        analog_time = np.arange(frames * SUBFRAMES) / ANALOG_RATE_HZ
        loaded = spec.load_kg > 0.0
        dynamics_model = self.loaded if loaded else model
        reactions = tau = muscles = None
        record: dict[str, Any] = {}
        if spec.design.kind == "seated":
            motion = seated_motion(
                model, spec.design, point_time, subject.height_m / MODEL_STATURE_M
            )
            phase, _, _ = spec.timing.phase(point_time)
            targets = {
                f"{muscle}_{side}": subject.mvic_share.get(_channel_of(f"{muscle}_{side}"), 1.0)
                for muscle in MVIC_TARGETS[spec.name]
                for side in "lr"
            }
            activation = mvic_activation(model, phase, targets, MVIC_BASELINE)
            excitation = excitation_of(thelen2003_stack(model.muscles), point_time, activation)
            record["mvic_activation"] = targets
        else:
            path = self.path(spec.design, loaded)
            sway = (subject.sway_amplitude_m, subject.sway_frequency_hz, subject.sway_phase_rad)
            motion = standing_motion(path, spec.timing, point_time, sway)
            reactions, tau, sharing, geometry = _dynamics_and_sharing(
                model, dynamics_model, path, motion, subject
            )
            muscles = muscle_truth(
                model,
                point_time,
                geometry[0],
                sharing.force,
                sharing.reserves,
                truth=settings.truth,
                k_hist=self.k_array,
                compensation=settings.c,
            )
            activation, excitation = muscles.activation, muscles.excitation
            record.update(_trial_summary(model, muscles, reactions, tau, subject, spec))
            record["pose_residual_m"] = path.residual_m
        markers = model_to_lab(motion_markers(model, motion.q))
        noise = soft_tissue_noise(
            self.rng(spec, 2), frames, markers.shape[1], settings.marker_noise_mm / 1000.0
        )
        markers = markers + noise
        gap = None
        if settings.marker_gap_s > 0 and spec.moves:
            gap = _marker_gap(self.rng(spec, 3), spec, settings.marker_gap_s, model.marker_names)
            markers[gap[1] : gap[2], gap[0]] = np.nan
        analog_reactions = (
            None if reactions is None else reactions.resampled(point_time, analog_time)
        )
        emg = synthesize_emg(
            self.rng(spec, 1),
            subject,
            model.muscle_names,
            point_time,
            excitation,
            analog_time,
            emd_ms=settings.emd_ms,
            crosstalk=settings.crosstalk,
            noise=settings.emg_noise,
        )
        record.update(
            {
                "name": spec.name,
                "number": spec.number,
                "movement": spec.movement,
                "pilot": spec.pilot,
                "load_kg": spec.load_kg,
                "timing": dataclasses.asdict(spec.timing),
                "design": dataclasses.asdict(spec.design),
                "frames": frames,
                "duration_s": frames / POINT_RATE_HZ,
                "model": dynamics_model.name,
                "marker_gap": None
                if gap is None
                else {"marker": model.marker_names[gap[0]], "frames": [gap[1], gap[2]]},
                "excitation_clipped_fraction": float(np.mean((excitation < 0) | (excitation > 1))),
            }
        )
        return SyntheticTrial(
            spec=spec,
            subject=subject,
            point_time=point_time,
            analog_time=analog_time,
            markers=markers,
            plate_analog=analog_plates(analog_reactions, analog_time.size),
            emg=emg,
            motion=motion,
            reactions=reactions,
            generalized_forces=tau,
            muscles=muscles,
            activation=activation,
            excitation=excitation,
            model_name=dynamics_model.name,
            record=record,
        )


def _channel_of(muscle: str) -> str:
    """The EMG channel recording a model muscle (``soleus_l`` → ``L_Sol``), or ""."""
    for channel in EMG_CHANNELS:
        if channel_muscles(channel)[0] == muscle:
            return channel
    return ""


def motion_markers(model, q: np.ndarray) -> np.ndarray:
    from histact.model import marker_positions

    return marker_positions(model, q)


def _marker_gap(rng, spec: TrialSpec, length_s: float, names) -> tuple[int, int, int]:
    """(marker, first frame, end frame) of one gap inside the movement."""
    marker = int(rng.integers(len(names)))
    first_s = spec.timing.quiet_before_s
    last_s = spec.timing.duration_s - spec.timing.quiet_after_s - length_s
    start = rng.uniform(first_s, max(first_s, last_s))
    first = round(start * POINT_RATE_HZ)
    return marker, first, first + round(length_s * POINT_RATE_HZ)


# Phase samples for the muscle paths (lengths and moment arms are splines over the phase).
PATH_SAMPLES = 41


def _geometry(model, path: PosePath, motion: Motion):
    """Muscle-tendon lengths, lengthening speeds and moment arms along the motion.

    Computed by :func:`histact.model.muscle_paths` on ``PATH_SAMPLES`` poses of the phase and
    carried to every frame by cubic splines over the phase; the sway's pose change moves the
    lengths by ``−r·Δq`` (first order: the moment arm is ``−∂l/∂q``); the speed is exactly
    ``−Σ r·q̇``. Differences from evaluating every frame: below 1e-6 m."""
    from histact.model import muscle_paths

    Q = path.splines()[0]
    moving = path.phase.size > 2
    phases = np.linspace(0.0, 1.0, PATH_SAMPLES) if moving else np.array([0.0, 1.0])
    samples = muscle_paths(model, Q(phases))
    length = CubicSpline(phases, samples.length, axis=0)(motion.phase)
    arms = CubicSpline(phases, np.nan_to_num(samples.moment_arms), axis=0)(motion.phase)
    delta = motion.q - Q(motion.phase)
    length = length - np.einsum("fmc,fc->fm", arms, delta)
    speed = -np.einsum("fmc,fc->fm", arms, motion.qdot)
    return length, speed, arms


@dataclass(frozen=True)
class _Paths:
    length: np.ndarray
    speed: np.ndarray
    moment_arms: np.ndarray

    def every(self, stride: int) -> _Paths:
        return _Paths(self.length[::stride], self.speed[::stride], self.moment_arms[::stride])


SUBTALAR = ("subtalar_angle_l", "subtalar_angle_r")  # in FEET order (plate 1, plate 2)


def _dynamics_and_sharing(model, dynamics_model, path: PosePath, motion: Motion, subject):
    """Ground reactions, generalized forces and the muscles' sharing for a standing trial.

    gait2354 has no evertor muscle, so the lateral place of each foot's centre of pressure is
    chosen so that its subtalar moment is one the model's muscles produce: a first sharing
    (every 4th frame) without the subtalar coordinates gives the subtalar moment the muscles
    make anyway; each centre of pressure moves sideways until inverse dynamics asks for that
    (:func:`histact.subjects.dynamics.ground_reactions`), and the final sharing covers every
    muscle-crossed coordinate."""
    t = motion.time
    length, speed, arms = _geometry(model, path, motion)
    paths = _Paths(length, speed, arms)
    dynamics = StandingDynamics(dynamics_model, motion.q, motion.qdot, motion.qddot, t)
    share = (subject.weight_share_left, subject.free_moment_nm)
    reactions = dynamics.reactions(*share)
    tau = dynamics.generalized_forces(reactions)
    stride = 4
    skip = [model.coordinate_index(name) for name in SUBTALAR]
    rigid = rigid_tendon_forces(model.muscles, length, speed)
    coarse = dataclasses.replace(
        rigid, **{f.name: getattr(rigid, f.name)[::stride] for f in dataclasses.fields(rigid)
                  if isinstance(getattr(rigid, f.name), np.ndarray)}
    )  # fmt: skip
    first = share_forces(model, paths.every(stride), tau[::stride], skip=skip, rigid=coarse)
    produced = np.einsum("fmc,fm->fc", arms[::stride][:, :, skip], first.force)
    produced = CubicSpline(t[::stride], produced, axis=0)(t)
    reactions = dynamics.reactions(*share, subtalar_mismatch=tau[:, skip] - produced)
    tau = dynamics.generalized_forces(reactions)
    sharing = share_forces(model, paths, tau, rigid=rigid)
    return reactions, tau, sharing, (length, speed, arms)


def _trial_summary(model, muscles: MuscleTruth, reactions, tau, subject, spec) -> dict:
    """Numbers truth.json keeps per trial: dynamics checks and the history effect."""
    from histact.algorithms.inverse_dynamics import floating_base_coordinates

    pelvis = [model.coordinate_index(c) for c in floating_base_coordinates(model)]
    weight = (subject.mass_kg + spec.load_kg) * 9.80665
    vertical = reactions.force[:, :, 1].sum(axis=0)
    summary: dict[str, Any] = {
        "body_weight_n": weight,
        "vertical_force_n": {"min": float(vertical.min()), "max": float(vertical.max())},
        "reserves_max_abs_nm": float(np.abs(muscles.reserves).max()),
        "reserves_max_abs_nm_by_coordinate": {
            name: float(np.abs(muscles.reserves[:, k]).max())
            for k, name in enumerate(model.coordinate_names)
            if np.abs(muscles.reserves[:, k]).max() > 0.1
        },
        "activation_saturated_fraction": float(muscles.saturated.mean()),
        "generalized_forces_pelvis_max_abs": float(np.abs(tau[:, pelvis]).max()),
    }
    summary["history"] = history_summary(model.muscle_names, muscles)
    return summary


def history_summary(muscles_names: Sequence[str], truth: MuscleTruth) -> dict[str, dict]:
    """Per EMG muscle and side: peak |W| (J), peak |dF|/F over the frames where the force is
    at least 10 % of its peak, peak |A − A_no_history| and the peaks of F and A."""
    summary = {}
    for paper, (muscle, _) in EMG_MUSCLES.items():
        for side in "rl":
            k = list(muscles_names).index(f"{muscle}_{side}")
            force = truth.force[:, k]
            loaded = force >= 0.1 * force.max()
            ratio = np.abs(truth.history_force[loaded, k]) / force[loaded]
            summary[f"{paper}_{side}"] = {
                "peak_abs_work_j": float(np.abs(truth.work[:, k]).max()),
                "peak_abs_dF_over_F": float(ratio.max()) if ratio.size else 0.0,
                "peak_abs_dF_n": float(np.abs(truth.history_force[:, k]).max()),
                "peak_abs_activation_change": float(
                    np.abs(truth.activation[:, k] - truth.activation_no_history[:, k]).max()
                ),
                "peak_force_n": float(force.max()),
                "peak_activation": float(truth.activation[:, k].max()),
            }
    return summary


# ---------------------------------------------------------------------------------------------
# A subject
# ---------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _generic_model():
    """The default model, read once per process."""
    from histact.model.osim import load_model
    from histact.resources import DEFAULT_MODEL

    return load_model(DEFAULT_MODEL)


def synthesize_subject(
    index: int,
    settings: SubjectsSettings | None = None,
    *,
    trials: Sequence[str] | None = None,
    timings: dict[str, Timing] | None = None,
) -> SubjectData:
    """Subject ``index`` (1-based) and its trials in memory (all of its protocol, or the
    ``trials`` named; ``timings`` replaces a trial's timing, e.g. short trials for tests)."""
    settings = settings or SubjectsSettings()
    subject = make_subject(index, settings.seed)
    maker = _Maker(subject, settings, _generic_model())
    specs = protocol(index, settings)
    if trials is not None:
        unknown = [name for name in trials if name not in TRIALS]
        if unknown:
            raise ValueError(f"unknown trial(s) {unknown}; known: {', '.join(TRIALS)}")
        specs = tuple(TRIALS[name] for name in trials)
    if timings:
        specs = tuple(
            dataclasses.replace(s, timing=timings[s.name]) if s.name in timings else s
            for s in specs
        )
    made = tuple(maker.trial(spec) for spec in specs)
    return SubjectData(
        subject=subject,
        model=maker.model,
        loaded=maker._loaded,
        k_hist=maker.k_hist,
        trials=made,
        record=_subject_record(maker, made),
    )


def _subject_record(maker: _Maker, trials: Sequence[SyntheticTrial]) -> dict[str, Any]:
    settings, subject, model = maker.settings, maker.subject, maker.model
    factors = scale_factors(subject, _generic_model())
    return {
        "generator": {"module": "histact.subjects.synthetic", "histact_version": __version__},
        "settings": settings.record(),
        "subject": subject.record(),
        "model": {
            "file": "model.osim",
            "name": model.name,
            "generic": "configs/models/default.osim (gait2354 + Plug-in-Gait markers)",
            "scale_factors": {b: float(v[0]) for b, v in factors.items() if b != "ground"},
            "mass_kg": float(sum(b.mass for b in model.bodies)),
            "loaded_trials": "the torso carries 2 x 20 kg at the LSHO/RSHO marker places "
            "(truth/<trial>/model.osim)",
        },
        "truth": describe_truth(settings, maker.k_hist),
        "emg": {
            "channels": {
                c: dict(zip(("muscle", "crosstalk_from"), channel_muscles(c), strict=True))
                for c in EMG_CHANNELS
            },
            "units": "V",
            "rate_hz": ANALOG_RATE_HZ,
            "gain_volts_at_full_excitation": subject.emg_gain_volts,
            "offset_volts": subject.emg_offset_volts,
            "mvic_share_of_full_activation": subject.mvic_share,
            "model": "x = g [u(t + d) c(t) + f u_n(t + d) c_n(t)] + g e (w(t) + h(t)) + o; "
            "see histact.subjects.emg",
            "electromechanical_delay_ms": settings.emd_ms,
            "crosstalk": settings.crosstalk,
            "noise_level": settings.emg_noise,
            "mains_hz": 50.0,
        },
        "markers": {
            "labels": list(model.marker_names),
            "soft_tissue_noise_rms_mm_3d": settings.marker_noise_mm,
            "noise": "Gaussian, low-passed at 2 Hz (4th-order Butterworth, zero phase)",
            "gap_s": settings.marker_gap_s,
        },
        "lab": {
            "frame": "Vicon: Z up, subject faces +X, +Y is the subject's left; C3D in mm",
            "model_to_lab": "lab = (x, -z, y) of the model frame",
            "plates": [
                {
                    "number": plate + 1,
                    "foot": ("left", "right")[plate],
                    "type": 2,
                    "corners_m": [list(c) for c in PLATE_CORNERS_M[plate]],
                    "origin_mm": list(PLATE_ORIGINS_MM[plate]),
                }
                for plate in range(2)
            ],
        },
        "trials": {trial.name: trial.record for trial in trials},
    }


def describe_truth(settings: SubjectsSettings, k_hist: dict[str, float]) -> dict[str, Any]:
    """The truth's law and parameters, as truth.json, subjects.json and the report state it."""
    values = sorted(set(k_hist.values()))
    if settings.truth == "history":
        law = (
            "seed 001 Eqs. 4-7: dF = K_hist*W*A along the tendon (W: the unit's force times its "
            "fibre's lengthening velocity summed from the trial's first frame), compensated by "
            f"the activation with c = {settings.c:g}"
        )
    elif settings.truth == "mcgowan":
        law = (
            "seed 000 Eqs. 1-6 (McGowan et al. 2010): depression c_fd*W_net (c_fd = 9.43 N/J * "
            "0.036 m / l_opt) plus its transient, W_net the fibre's work while active, "
            f"compensated by the activation with c = {settings.c:g}"
        )
    else:
        law = "no history effect: dF = 0"
    if settings.truth != "plain" and settings.c < 1.0:
        law += (
            f"; the muscles carry F* + {1.0 - settings.c:g}*dF, so their moments differ from "
            "the generalized forces by the moment of that share"
        )
    k_text = (
        f"{values[0]:g} 1/m for every muscle"
        if len(values) == 1
        else f"per muscle, {values[0]:g}-{values[-1]:g} 1/m (Sxx/truth/truth.json)"
    )
    line = f"truth {settings.truth}: {law}"
    if settings.truth == "history":
        line += f"; K_hist {k_text}"
    return {
        "kind": settings.truth,
        "law": law,
        "line": line,
        "k_hist_per_muscle_1_per_m": k_hist if settings.truth == "history" else None,
        "c": settings.c,
        "sharing_rule": SHARING_RULE,
        "muscle_model": "Thelen2003Muscle of the scaled model with compliant tendons "
        "(histact.muscle.variants.thelen2003_stack), inverse activation through the history "
        "part (histact.muscle.simulation.inverse_activation)",
        "excitation": "Thelen first-order activation dynamics inverted, clipped to [0, 1] for EMG",
    }


# ---------------------------------------------------------------------------------------------
# Files
# ---------------------------------------------------------------------------------------------


def write_trial_c3d(path, trial: SyntheticTrial, marker_names: Sequence[str]) -> None:
    """Write ``trial`` as a Vicon-style C3D (mm, float storage) with ezc3d."""
    import ezc3d

    c3d = ezc3d.c3d()
    parameters = c3d["parameters"]
    parameters["POINT"]["RATE"]["value"] = np.array([POINT_RATE_HZ])
    parameters["POINT"]["LABELS"]["value"] = list(marker_names)
    parameters["POINT"]["DESCRIPTIONS"]["value"] = ["Plug-in-Gait"] * len(marker_names)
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
    plates = parameters["FORCE_PLATFORM"]
    plates["USED"]["value"] = np.array([2])
    plates["TYPE"]["value"] = np.array([2, 2])
    plates["ZERO"]["value"] = np.array([1, 0])
    plates["CORNERS"]["value"] = np.transpose(np.array(PLATE_CORNERS_M) * 1000.0, (2, 1, 0))
    plates["ORIGIN"]["value"] = np.array(PLATE_ORIGINS_MM).T
    plates["CHANNEL"]["value"] = np.arange(1, 13).reshape(2, 6).T
    c3d.add_parameter("SUBJECTS", "NAMES", [trial.subject.id])
    c3d.add_parameter("SUBJECTS", "MARKER_SETS", ["PlugInGait"])
    c3d.add_parameter("MANUFACTURER", "COMPANY", ["histact"])
    c3d.add_parameter("MANUFACTURER", "SOFTWARE", ["histact histact.subjects.synthetic"])
    c3d.add_parameter("MANUFACTURER", "VERSION_LABEL", [__version__])
    points = np.ones((4, len(marker_names), trial.point_time.size))
    points[:3] = np.transpose(trial.markers * 1000.0, (2, 1, 0))
    c3d["data"]["points"] = points
    analogs = np.hstack([trial.plate_analog, trial.emg]).T[None, :, :]
    c3d["data"]["analogs"] = np.ascontiguousarray(analogs)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    c3d.write(str(path))


def _table(time, labels, data, name, in_degrees=False):
    from histact.tables import TimeSeriesTable

    return TimeSeriesTable(time, tuple(labels), np.ascontiguousarray(data), name, in_degrees)


TRUTH_DIGITS = 10  # significant digits of the truth tables (dF.sto: exact, see write_truth)


def write_truth(folder: Path, trial: SyntheticTrial, model, k_hist=None) -> list[Path]:
    """``folder/<trial>/``: the truth files of one trial (see the module docstring).

    Tables are written with ``TRUTH_DIGITS`` significant digits, except ``dF.sto``: under
    ``--truth history`` it is ``K_hist·W·A`` of the W and A that ``work.sto`` and
    ``activation.sto`` hold (as read back), written exactly, so that the identity holds to
    the last bit of the files."""
    from histact.algorithms.inverse_dynamics import force_labels
    from histact.io.sto import read_sto, write_sto

    directory = folder / trial.name
    t = trial.point_time
    q = np.where(model.rotational, np.rad2deg(trial.motion.q), trial.motion.q)
    tables = {"coordinates.mot": _table(t, model.coordinate_names, q, "coordinates", True)}
    muscles = model.muscle_names
    if trial.muscles is not None:
        m = trial.muscles
        tables["generalized_forces.sto"] = _table(
            t, force_labels(model), trial.generalized_forces, "generalized forces (truth)"
        )
        tables["force.sto"] = _table(t, muscles, m.force, "muscle-tendon force (N)")
        tables["activation.sto"] = _table(t, muscles, m.activation, "activation (with history)")
        tables["activation_no_history.sto"] = _table(
            t, muscles, m.activation_no_history, "activation without the history effect"
        )
        tables["excitation.sto"] = _table(t, muscles, m.excitation, "excitation")
        tables["work.sto"] = _table(t, muscles, m.work, "work W of seed 001 Eq. 6 (J)")
    else:
        tables["activation.sto"] = _table(t, muscles, trial.activation, "activation (MVIC)")
        tables["activation_no_history.sto"] = _table(
            t, muscles, trial.activation, "activation (MVIC)"
        )
        tables["excitation.sto"] = _table(t, muscles, trial.excitation, "excitation")
    written = []
    for name, table in tables.items():
        write_sto(directory / name, table, significant_digits=TRUTH_DIGITS)
        written.append(directory / name)
    if trial.muscles is not None:
        dF = trial.muscles.history_force
        if k_hist is not None:  # Eq. 4 of the values as written
            work = read_sto(directory / "work.sto").data
            activation = read_sto(directory / "activation.sto").data
            dF = np.asarray(k_hist, dtype=float) * work * activation
        write_sto(directory / "dF.sto", _table(t, muscles, dF, "history force dF (N)"))
        written.append(directory / "dF.sto")
    return written


def write_subject(out: Path, data: SubjectData) -> list[Path]:
    """Write one subject's C3D files and truth folder into ``out/<id>/``."""
    from histact.model.osim import write_osim

    folder = Path(out) / data.subject.id
    truth = folder / "truth"
    written = []
    for trial in data.trials:
        c3d = folder / f"{trial.name}.c3d"
        write_trial_c3d(c3d, trial, data.model.marker_names)
        written.append(c3d)
        k_hist = None
        if data.record["settings"]["truth"] == "history":
            k_hist = [data.k_hist[m] for m in data.model.muscle_names]
        written += write_truth(truth, trial, data.model, k_hist)
        if trial.spec.load_kg > 0:
            write_osim(data.loaded, truth / trial.name / "model.osim")
    write_osim(data.model, truth / "model.osim")
    _write_json(truth / "truth.json", data.record)
    return [*written, truth / "model.osim", truth / "truth.json"]


def _write_json(path: Path, record: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(record, indent=2, allow_nan=False, default=_plain) + "\n"
    path.write_text(text, encoding="utf-8", newline="\n")


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def _k_hist(settings: SubjectsSettings) -> dict[str, float]:
    """K_hist of every muscle of the (generic) model, as every subject has them."""
    return settings.k_hist_per_muscle(_generic_model().muscle_names)


#: The reference study's method where it is not a stage's default (as configs/
#: study_default.toml gives it; a test checks that the two resolve alike): without these a
#: study of the generated folder ran OpenSim's defaults, the uniform cost and unfiltered ID.
METHOD_LINES = [
    "",
    "# The reference study's method, as configs/study_default.toml (the stages' own defaults",
    "# are OpenSim's: coordinates not low-passed in ID, static optimization's uniform cost).",
    "[id]",
    "lowpass_hz = 6.0",
    "",
    "[so]",
    'cost = "volume"   # section 2.3: minimise sum_i V_i * A_i^2',
    "",
    "[history.params]",
    "K_hist = 10.0     # the estimator's (Kosterina et al. 2013's); the truth's is in the header",
]


def study_config_text(settings: SubjectsSettings, trials: Sequence[str]) -> str:
    """``study.toml``: ``histact study`` on this folder with the reference study's method
    (:data:`METHOD_LINES`; every other key at its default)."""
    movements = [t for t in (*MOVEMENT_TRIALS, *PILOT_TRIALS) if t in trials]
    optional = [t for t in PILOT_TRIALS if t in trials]
    pairs = {TRIALS[t].name.rsplit("_", 1)[0]: COMPARED[TRIALS[t].movement] for t in movements}
    lines = [
        "# A histact study of these synthetic subjects (written by histact subjects):",
        "#   histact study study.toml --out DIR",
        f"# Truth: {describe_truth(settings, _k_hist(settings))['line']}",
        "schema = 1",
        f'name = "synthetic_{settings.truth}_seed{settings.seed}"',
        "",
        "[subjects]",
        'source = "folder"',
        'folder = "."',
        "",
        "[trials]",
        f"movements = {json.dumps(movements)}",
        f"optional = {json.dumps(optional)}   # only the pilot subject has these",
        f"mvic = {json.dumps(list(MVIC_TRIALS))}",
        "",
        "[compare.pairs]",
    ]
    lines += [f"{movement} = {json.dumps(list(papers))}" for movement, papers in pairs.items()]
    return "\n".join(lines + METHOD_LINES) + "\n"


# ---------------------------------------------------------------------------------------------
# The cohort
# ---------------------------------------------------------------------------------------------


def _make_and_write(
    index: int, settings: SubjectsSettings, staging: str, trials=None, timings=None
) -> dict[str, Any]:
    """One subject made and written into ``staging`` (a task of the process pool)."""
    started = clock.perf_counter()
    data = synthesize_subject(index, settings, trials=trials, timings=timings)
    files = write_subject(Path(staging), data)
    return {
        "id": data.subject.id,
        "mass_kg": data.subject.mass_kg,
        "height_m": data.subject.height_m,
        "trials": [f"{data.subject.id}/{t.name}.c3d" for t in data.trials],
        "files": [os.fspath(Path(f).relative_to(staging)) for f in files],
        "seconds": round(clock.perf_counter() - started, 3),
    }


def make_cohort(
    folder: Path,
    settings: SubjectsSettings,
    *,
    trials: Sequence[str] | None = None,
    timings: dict[str, Timing] | None = None,
) -> tuple[dict[str, Any], list[str], dict[str, float]]:
    """Make and write the cohort (module docstring) into the empty ``folder``: the manifest
    (``subjects.json``), the files written (relative to ``folder``) and the seconds taken.

    Subjects are made in parallel by ``settings.workers`` processes (0: one per CPU, at most one
    per subject); each subject's numbers depend on the seed and its index only. ``trials`` and
    ``timings`` (for tests and quick looks): only these trials of the protocol, and other
    timings for some (:func:`synthesize_subject`)."""
    started = clock.perf_counter()
    folder = Path(folder)
    indices = list(range(1, settings.subjects + 1))
    workers = settings.workers or min(os.cpu_count() or 1, len(indices))
    if workers <= 1 or len(indices) == 1:
        records = [
            _make_and_write(i, settings, os.fspath(folder), trials, timings) for i in indices
        ]
    else:
        records = _parallel(indices, settings, os.fspath(folder), workers, trials, timings)
    made = sorted({Path(t).stem for r in records for t in r["trials"]})
    manifest = {
        "generator": {"module": "histact.subjects.synthetic", "histact_version": __version__},
        "seed": settings.seed,
        "settings": settings.record(),
        "truth": describe_truth(settings, _k_hist(settings)),
        "subjects": {
            r["id"]: {k: r[k] for k in ("mass_kg", "height_m", "trials")} for r in records
        },
    }
    _write_json(folder / "subjects.json", manifest)
    (folder / "study.toml").write_text(
        study_config_text(settings, made), encoding="utf-8", newline="\n"
    )
    files = [f for r in records for f in r["files"]] + ["subjects.json", "study.toml"]
    seconds = {r["id"]: r["seconds"] for r in records}
    seconds["total"] = round(clock.perf_counter() - started, 3)
    return manifest, files, seconds


def generate_subjects(
    out,
    settings: SubjectsSettings | None = None,
    *,
    trials: Sequence[str] | None = None,
    timings: dict[str, Timing] | None = None,
) -> SubjectsResult:
    """The stage's ``run`` and ``write`` (:mod:`histact.stages.subjects`): the cohort made and
    written into ``out``, all or none; the result there."""
    from histact.stages.subjects import SubjectsInputs, run

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    inputs = SubjectsInputs(
        tuple(trials) if trials is not None else None, timings, scratch=out.parent
    )
    return run(inputs, settings or SubjectsSettings()).write(out)


def _parallel(indices, settings, staging: str, workers: int, trials, timings) -> list[dict]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from histact.processes import THREAD_VARIABLES, environment_defaults

    context = multiprocessing.get_context("spawn")
    with environment_defaults(dict.fromkeys(THREAD_VARIABLES, "1")):  # one BLAS thread each
        with ProcessPoolExecutor(workers, mp_context=context) as pool:
            futures = [
                pool.submit(_make_and_write, i, settings, staging, trials, timings) for i in indices
            ]
            return [future.result() for future in futures]


__all__ = [
    "COHORT_SIZE",
    "EMG_CHANNELS",
    "MOVEMENT_TRIALS",
    "MVIC_TRIALS",
    "PILOT_TRIALS",
    "PROTOCOL",
    "TRIALS",
    "TRUTH_FILES",
    "SubjectData",
    "SubjectsResult",
    "SyntheticTrial",
    "TrialSpec",
    "describe_truth",
    "generate_subjects",
    "history_summary",
    "synthesize_subject",
    "truth_line",
    "write_subject",
    "write_trial_c3d",
]
