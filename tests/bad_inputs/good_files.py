"""The good files the corpus of bad inputs is made from (not a test module).

Everything is made here, in a temporary folder, in a few seconds: a C3D trial (a marker, one
type-2 force plate, eight EMG channels) written with ezc3d, the default model's markers along
a small knee bend (.trc), its coordinates (.mot), a subject's raw EMG (analog .sto) and a
study config. The cases in :mod:`cases` copy and spoil them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from c3d_builder import SUBFRAMES, PlateSpec, stance_wrench, type2_channels, write_c3d

from histact.io.sto import write_sto
from histact.io.trc import write_trc
from histact.resources import DEFAULT_MODEL
from histact.tables import MarkerTable, TimeSeriesTable

#: EMG channels of the synthetic subjects (the default muscle map knows them).
EMG_CHANNELS = ("R_TibAnt", "L_TibAnt", "R_MedGas", "L_MedGas", "R_Sol", "L_Sol")
C3D_FRAMES = 60
TRC_FRAMES = 12
RATE = 100.0
EMG_RATE = 1000.0
EMG_SECONDS = 2.0


@dataclass(frozen=True)
class Good:
    """Paths of the good files and the default model's text."""

    folder: Path
    c3d: Path
    trc: Path
    mot: Path
    analog: Path
    config: Path
    osim_text: str

    def text(self, name: str) -> str:
        return getattr(self, name).read_text(encoding="utf-8")

    def data(self, name: str) -> bytes:
        return getattr(self, name).read_bytes()


def emg_signals(samples: int, channels: int, seed: int = 3) -> np.ndarray:
    """Raw EMG-like signals (V): noise under a slow envelope, distinct per channel."""
    rng = np.random.default_rng(seed)
    t = np.arange(samples) / EMG_RATE
    envelope = 0.3 + 0.7 * np.sin(np.pi * t / t[-1])[:, None] ** 2
    return 1e-3 * envelope * rng.standard_normal((samples, channels))


def _c3d(path: Path) -> Path:
    samples = C3D_FRAMES * SUBFRAMES
    force, cop, free = stance_wrench(samples)
    corners = PlateSpec(2, np.zeros((1, 6)), []).corners_mm
    plate = PlateSpec(
        2, type2_channels(corners, (0.0, 0.0, -40.0), force, cop, free), ["N"] * 3 + ["Nmm"] * 3
    )
    return write_c3d(
        path,
        [plate],
        frames=C3D_FRAMES,
        extra_labels=list(EMG_CHANNELS),
        extra_units=["V"] * len(EMG_CHANNELS),
        extra_values=emg_signals(samples, len(EMG_CHANNELS)),
    )


def _motion():
    """The default model bending its knees a little: time, Q (rad) of every coordinate."""
    from histact.model.osim import load_model

    model = load_model(DEFAULT_MODEL)
    time = np.arange(TRC_FRAMES) / RATE
    Q = np.tile(model.default_values, (TRC_FRAMES, 1))
    bend = 0.3 * np.sin(np.pi * time / time[-1])
    for name, sign in (("knee_angle_r", -1), ("knee_angle_l", -1), ("hip_flexion_r", 1)):
        Q[:, model.coordinate_index(name)] += sign * bend
    return model, time, Q


def make_good(folder: Path) -> Good:
    """Write the good files into ``folder``."""
    from histact.model.kinematics import marker_positions

    folder.mkdir(parents=True, exist_ok=True)
    model, time, Q = _motion()
    markers = MarkerTable(
        time=time,
        frame_numbers=np.arange(1, TRC_FRAMES + 1),
        labels=tuple(model.marker_names),
        positions=marker_positions(model, Q),
        rate=RATE,
        source_units="mm",
    )
    write_trc(folder / "markers.trc", markers)
    degrees = np.where(model.rotational, np.rad2deg(Q), Q)
    write_sto(
        folder / "ik.mot",
        TimeSeriesTable(time, tuple(model.coordinate_names), degrees, "ik", in_degrees=True),
    )
    samples = int(EMG_SECONDS * EMG_RATE)
    write_sto(
        folder / "analog.sto",
        TimeSeriesTable(
            np.arange(samples) / EMG_RATE,
            EMG_CHANNELS,
            emg_signals(samples, len(EMG_CHANNELS), seed=5),
            "analog",
        ),
        version=3,
    )
    config = folder / "study.toml"
    config.write_text(
        'schema = 1\nname = "corpus"\n[subjects]\nsource = "synthetic"\nn = 1\n'
        '[run]\nexecutor = "serial"\n',
        encoding="utf-8",
    )
    return Good(
        folder=folder,
        c3d=_c3d(folder / "trial.c3d"),
        trc=folder / "markers.trc",
        mot=folder / "ik.mot",
        analog=folder / "analog.sto",
        config=config,
        osim_text=DEFAULT_MODEL.read_text(encoding="utf-8"),
    )
