"""The synthetic cohort: subjects drawn around the reference study's, and the default model
scaled to each of them.

Kosterina et al. 2013 (seed 001, section 2): "Seven healthy adults (six females and one male,
age 29 ± 3 years, weight 56.1 ± 6.9 kg, height 1.63 ± 0.04 m)". Subject ``i`` of seed ``s``
is drawn from ``numpy.random.default_rng([s, i, 0])`` alone, so a subject is the same whatever
the cohort size and whichever process makes it:

- height ~ N(1.63, 0.04) m and mass ~ N(56.1, 6.9) kg with correlation 0.5 (taller subjects
  tend to be heavier), clipped to 1.50-1.80 m and 42-80 kg; age ~ N(29, 3); subject 1 of each
  draw of seven is male (one in seven, as the cohort), the others female;
- the default model (configs/models/default.osim, gait2354 with Plug-in-Gait markers) scaled
  body by body (:func:`histact.algorithms.scale.scale_model`, as OpenSim's ScaleTool: muscle
  fibre and tendon lengths in proportion) by ``height / MODEL_STATURE_M`` times a segment
  factor ~ N(1, 0.02) (pelvis, thighs, shanks with tali, feet with toes, torso; both sides
  alike), to the subject's mass with the model's mass distribution;
- the weight share on the left foot ~ U(0.47, 0.53), postural sway (amplitude of the centre of
  mass ~ U(2, 5) mm at ~ U(0.15, 0.35) Hz), the free moment under each foot (~ U(0.1, 0.5)
  N·m at 0.5 Hz, opposite under the two feet);
- per EMG channel: the electrode gain (EMG RMS at full activation ~ U(0.3, 1.5) mV), the
  amplifier's offset ~ U(-50, 50) µV and the share of its full activation the subject reaches
  in its MVIC trial ~ U(0.80, 1.00) (the MVIC gain error: the normalized EMG then overstates
  the activation by 1/that share).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from histact.model.model import Model, _frozen_array

#: Seed 001 section 2: seven adults, 56.1 ± 6.9 kg, 1.63 ± 0.04 m, age 29 ± 3.
COHORT_SIZE = 7
COHORT_HEIGHT_M = (1.63, 0.04)
COHORT_MASS_KG = (56.1, 6.9)
COHORT_AGE_YEARS = (29.0, 3.0)
HEIGHT_MASS_CORRELATION = 0.5
#: Stature of the default model (gait2354): its C7 marker stands 1.45 m above the floor, 0.853
#: of stature for the cervicale height (so about 1.70 m).
MODEL_STATURE_M = 1.70
SEGMENT_FACTOR_SD = 0.02
#: Bodies scaled together (one factor each group; both sides alike).
SEGMENTS: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis",),
    "thigh": ("femur_r", "femur_l"),
    "shank": ("tibia_r", "talus_r", "tibia_l", "talus_l"),
    "foot": ("calcn_r", "toes_r", "calcn_l", "toes_l"),
    "torso": ("torso",),
}
#: The EMG channels of seed 001 (RecFem, TibAnt, MedGas, Sol on both sides) as the C3D labels
#: them, each with its model muscle (without the side suffix) and the neighbour whose signal
#: it picks up (crosstalk).
EMG_MUSCLES = {
    "RecFem": ("rect_fem", "vas_int"),
    "TibAnt": ("tib_ant", "soleus"),
    "MedGas": ("med_gas", "soleus"),
    "Sol": ("soleus", "med_gas"),
}
EMG_CHANNELS = tuple(f"{side}_{muscle}" for muscle in EMG_MUSCLES for side in ("L", "R"))
#: Load of the pilot's loaded squats: two 20 kg weights held at the shoulders.
SHOULDER_LOAD_KG = (20.0, 20.0)


def channel_muscles(channel: str) -> tuple[str, str]:
    """The model muscle a channel records and its crosstalk neighbour, e.g. ``soleus_l``."""
    side, paper = channel.split("_", 1)
    own, neighbour = EMG_MUSCLES[paper]
    suffix = "_l" if side == "L" else "_r"
    return own + suffix, neighbour + suffix


@dataclass(frozen=True)
class Subject:
    """One synthetic subject: the draws of :mod:`histact.subjects.cohort` (SI units)."""

    index: int
    id: str
    sex: str
    age_years: float
    height_m: float
    mass_kg: float
    segment_factors: dict[str, float]
    weight_share_left: float
    sway_amplitude_m: float
    sway_frequency_hz: float
    sway_phase_rad: float
    free_moment_nm: float
    emg_gain_volts: dict[str, float] = field(default_factory=dict)
    emg_offset_volts: dict[str, float] = field(default_factory=dict)
    mvic_share: dict[str, float] = field(default_factory=dict)

    def record(self) -> dict:
        return dataclasses.asdict(self)


def make_subject(index: int, seed: int = 0) -> Subject:
    """Subject ``index`` (1-based) of the cohort drawn from ``seed``."""
    rng = np.random.default_rng([seed, index, 0])
    z_height, z_other = rng.standard_normal(2)
    rho = HEIGHT_MASS_CORRELATION
    z_mass = rho * z_height + np.sqrt(1.0 - rho * rho) * z_other
    height = float(np.clip(COHORT_HEIGHT_M[0] + COHORT_HEIGHT_M[1] * z_height, 1.50, 1.80))
    mass = float(np.clip(COHORT_MASS_KG[0] + COHORT_MASS_KG[1] * z_mass, 42.0, 80.0))
    age = float(COHORT_AGE_YEARS[0] + COHORT_AGE_YEARS[1] * rng.standard_normal())
    segments = {name: round(float(1.0 + SEGMENT_FACTOR_SD * rng.standard_normal()), 4)
                for name in SEGMENTS}  # fmt: skip
    share = round(float(rng.uniform(0.47, 0.53)), 4)
    sway = (rng.uniform(0.002, 0.005), rng.uniform(0.15, 0.35), rng.uniform(0, 2 * np.pi))
    free = round(float(rng.uniform(0.1, 0.5)), 4)
    gains = {c: round(float(rng.uniform(0.3e-3, 1.5e-3)), 7) for c in EMG_CHANNELS}
    offsets = {c: round(float(rng.uniform(-50e-6, 50e-6)), 8) for c in EMG_CHANNELS}
    shares = {c: round(float(rng.uniform(0.80, 1.00)), 4) for c in EMG_CHANNELS}
    return Subject(
        index=index,
        id=f"S{index:02d}",
        sex="male" if index % COHORT_SIZE == 1 else "female",
        age_years=round(age, 1),
        height_m=round(height, 4),
        mass_kg=round(mass, 2),
        segment_factors=segments,
        weight_share_left=share,
        sway_amplitude_m=round(float(sway[0]), 5),
        sway_frequency_hz=round(float(sway[1]), 4),
        sway_phase_rad=round(float(sway[2]), 4),
        free_moment_nm=free,
        emg_gain_volts=gains,
        emg_offset_volts=offsets,
        mvic_share=shares,
    )


def scale_factors(subject: Subject, model: Model) -> dict[str, np.ndarray]:
    """Body name -> (x, y, z) factors (isotropic per body)."""
    overall = subject.height_m / MODEL_STATURE_M
    factors = {body.name: np.ones(3) for body in model.bodies}
    for segment, bodies in SEGMENTS.items():
        for body in bodies:
            factors[body] = np.full(3, overall * subject.segment_factors[segment])
    return factors


def subject_model(subject: Subject, generic: Model) -> Model:
    """The generic model scaled to ``subject`` (see the module docstring), named after it."""
    from histact.algorithms.scale import scale_model

    scaled = scale_model(generic, scale_factors(subject, generic), subject_mass=subject.mass_kg)
    return dataclasses.replace(scaled, name=f"{subject.id}_truth")


def loaded_model(model: Model, loads_kg=SHOULDER_LOAD_KG) -> Model:
    """``model`` holding point masses at its shoulder markers (``LSHO``, ``RSHO``): the torso's
    mass, mass centre and inertia (about the new mass centre, parallel-axis theorem) carry
    them; every other body is unchanged."""
    torso_index = model.body_index("torso")
    torso = model.bodies[torso_index]
    markers = {m.name: m for m in model.markers}
    points = [np.asarray(markers[name].location_in_body, dtype=float) for name in ("LSHO", "RSHO")]
    masses = [torso.mass, *loads_kg]
    centres = [np.asarray(torso.mass_center, dtype=float), *points]
    total = float(sum(masses))
    centre = sum(m * c for m, c in zip(masses, centres, strict=True)) / total
    inertia = np.asarray(torso.inertia, dtype=float).copy()
    for m, c in zip(masses, centres, strict=True):
        d = c - centre
        inertia += m * (d @ d * np.eye(3) - np.outer(d, d))
    body = dataclasses.replace(
        torso, mass=total, mass_center=_frozen_array(centre), inertia=_frozen_array(inertia)
    )
    bodies = list(model.bodies)
    bodies[torso_index] = body
    return dataclasses.replace(model, bodies=tuple(bodies), name=f"{model.name}_loaded")


__all__ = [
    "COHORT_SIZE",
    "EMG_CHANNELS",
    "EMG_MUSCLES",
    "Subject",
    "channel_muscles",
    "loaded_model",
    "make_subject",
    "scale_factors",
    "subject_model",
]
