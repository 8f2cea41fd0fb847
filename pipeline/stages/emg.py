"""EMG processing: one subject's raw analog EMG to normalized envelopes (Kosterina et al. 2013,
section 2.2; :mod:`histact.emg`).

Writes ``<trial>/emg.sto`` per trial (a column per EMG channel, 0..1, at the analog rate; beside
it ``emg.npz``, its binary copy: :func:`read_emg`) and
``emg.json`` (the provenance record: settings, channels and their muscles, the minimum and
maximum of each channel and the trial each came from).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting
from histact.stages.base import json_writer, load_input, table_writer, write_files

PathLike = str | os.PathLike[str]
RECORD_FILE = "emg.json"
EMG_FILE = "emg.sto"
#: Beside each ``emg.sto``: its table as arrays and the SHA-256 of the text (:func:`read_emg`
#: reads it instead of parsing the text while the two agree; a study's rerun after a
#: ``[history]`` change parses no EMG).
EMG_SIDECAR = "emg.npz"


@dataclass(frozen=True)
class EmgSettings(Settings):
    """The processing of seed 001 section 2.2: offset removed, rectified, zero-phase
    Butterworth low-pass, normalized 0..1 per channel over the trials given together."""

    section = "emg"

    cutoff_hz: float = setting(
        3.0, "low-pass cut-off (the paper's 3 Hz)", unit="Hz", above=0.0, option="--cutoff"
    )
    order: int = setting(2, "Butterworth order of each pass (forward, backward)", minimum=1)
    remove_offset: bool = setting(True, "subtract each channel's mean before rectifying")
    highpass_hz: float | None = setting(
        None,
        "high-pass cut-off of the raw EMG before rectifying (Butterworth of the low-pass's "
        "order, forward and backward): removes movement artefacts and baseline drift; 10-20 Hz "
        "is common; not in the reference paper's processing",
        unit="Hz",
        above=0.0,
        option="--highpass",
        metavar="HZ",
        none="no high-pass (the paper's)",
    )
    notch_hz: tuple[float, ...] = setting(
        (),
        "mains frequencies removed from the raw EMG before rectifying (a notch of quality "
        "factor 30 at each, forward and backward): e.g. 50 100 150 for 50 Hz hum and its "
        "harmonics; none: no notch (the paper's)",
        unit="Hz",
        above=0.0,
        option="--notch",
        metavar="HZ",
    )
    channels: tuple[str, ...] = setting(
        (),
        "EMG channel labels (none given: the channels the muscle map recognises)",
        metavar="LABEL",
    )
    side: str | None = setting(
        None,
        "the side of EMG channels whose labels name no side",
        choices=("r", "l", "right", "left"),
        none="the muscle map's side, if it states one",
    )
    saturated_fraction: float = setting(
        0.01,
        "a channel with more than this fraction of its raw samples at its largest or smallest "
        "value is saturated (clipped at the amplifier's rail): reported and left out, as a flat "
        "one is",
        minimum=0.0,
        maximum=1.0,
        metavar="FRACTION",
    )


@dataclass(frozen=True)
class EmgInputs:
    """``trials``: {trial name: analog .sto path or table} of one subject (MVIC and movement
    trials, normalized together); ``muscle_map``: a .toml path, a MuscleMap or None (the
    default map); ``model_muscles``: the muscles of the model the EMG is for, whose names the
    map's muscles take in the record (:meth:`~histact.emg_bounds.MuscleMap.for_model`; none
    given: each muscle's first name in the map)."""

    trials: dict[str, Any]
    muscle_map: Any = None
    model_muscles: tuple[str, ...] = ()


@dataclass(frozen=True)
class EmgResult:
    """The processed EMG (:class:`histact.emg.ProcessedEmg` as ``processed``), the map, the
    settings and the input records."""

    processed: Any
    muscle_map: Any
    settings: EmgSettings
    inputs: dict[str, Any]

    @property
    def trials(self) -> dict:
        """{trial name: normalized EMG table}."""
        return self.processed.trials

    def record(self) -> dict[str, Any]:
        from histact.provenance import stage_record

        normalization = self.processed.normalization
        return stage_record(
            "emg",
            inputs=self.inputs,
            settings=self.settings,
            parameters={"zero_phase": True, "normalized_over": sorted(self.processed.trials)},
            results={
                "channels": {
                    c: self.muscle_map.muscle_for_channel(c) for c in normalization.channels
                },
                "normalization": normalization.record(),
                "left_out": dict(self.processed.left_out),
            },
            outputs={name: f"{name}/{EMG_FILE}" for name in self.processed.trials},
        )

    def write(self, directory: PathLike, trials: tuple[str, ...] | None = None) -> list[Path]:
        """``<trial>/emg.sto`` (and its ``emg.npz``) for each trial (or those named) and
        ``emg.json``, all or none."""
        names = self.processed.trials if trials is None else trials
        files = {}
        for name in names:
            table = self.processed.trials[name]
            sto, sidecar = emg_writers(Path(directory) / name / EMG_FILE, table)
            files[f"{name}/{EMG_FILE}"] = sto
            if sidecar is not None:
                files[f"{name}/{EMG_SIDECAR}"] = sidecar
        files[RECORD_FILE] = json_writer(self.record())
        return write_files(directory, files)


def emg_writers(path: Path, table):
    """Writers of ``emg.sto`` (version :func:`sto_version`) and of its :data:`EMG_SIDECAR`
    (None where the text would not read back to ``table`` exactly)."""
    import hashlib

    import numpy as np

    from histact.io.sto import read_back, sto_text

    text = sto_text(path, table, version=sto_version(table))
    write_sto = table_writer(table, text=text)
    back = read_back(table)
    if back is None:
        return write_sto, None
    arrays = {
        "digest": np.array(hashlib.sha256(text.encode("utf-8")).hexdigest()),
        "time": back.time,
        "data": back.data,
        "labels": np.array(back.labels, dtype=str),
        "name": np.array(back.name),
        "in_degrees": np.array(back.in_degrees),
        "header_keys": np.array(list(back.header), dtype=str),
        "header_values": np.array(list(back.header.values()), dtype=str),
    }

    def write_sidecar(target: Path) -> None:
        with open(target, "wb") as handle:
            np.savez(handle, **arrays)

    return write_sto, write_sidecar


def read_emg(path):
    """An ``emg.sto`` as :func:`histact.io.sto.read_sto` reads it: from its
    :data:`EMG_SIDECAR` where that holds the SHA-256 of the file as it is now (the same
    table, to the bit), else parsed."""
    import numpy as np

    from histact.incremental import file_sha256
    from histact.io.sto import read_sto
    from histact.tables import TimeSeriesTable

    path = Path(path)
    sidecar = path.with_name(EMG_SIDECAR)
    if path.name == EMG_FILE and sidecar.is_file() and path.is_file():
        try:
            with np.load(sidecar, allow_pickle=False) as data:
                if str(data["digest"]) == file_sha256(path):
                    keys = [str(k) for k in data["header_keys"]]
                    return TimeSeriesTable(
                        time=data["time"],
                        labels=tuple(str(label) for label in data["labels"]),
                        data=data["data"],
                        name=str(data["name"]),
                        in_degrees=bool(data["in_degrees"]),
                        header=dict(zip(keys, (str(v) for v in data["header_values"]),
                                        strict=True)),
                    )  # fmt: skip
        except (OSError, ValueError, KeyError):
            pass  # unreadable or out of date: parsed
    return read_sto(path)


def sto_version(table) -> int:
    """The .sto version ``emg.sto`` is written in: 1 (OpenSim's ``Storage`` layout), or 3
    where a channel's label holds whitespace (a lab's ``RT TIB.ANT.``, which version 1 splits
    at) or a channel left out is NaN (``Storage`` stops reading a version-1 file at its first
    NaN): what OpenSim reads back whole, as ``analog.sto``."""
    import numpy as np

    spaced = any(any(c.isspace() for c in label) for label in table.labels)
    return 3 if spaced or bool(np.isnan(table.data).any()) else 1


def run(inputs: EmgInputs, settings: EmgSettings = EmgSettings()) -> EmgResult:
    """Process and normalize the trials together (:func:`histact.emg.process_trials`)."""
    from histact.emg import process_trials
    from histact.emg_bounds import load_muscle_map
    from histact.io.sto import read_sto
    from histact.provenance import input_record
    from histact.resources import DEFAULT_MUSCLE_MAP

    muscle_map, map_path = load_input(
        inputs.muscle_map if inputs.muscle_map is not None else DEFAULT_MUSCLE_MAP,
        load_muscle_map,
    )
    if inputs.model_muscles:
        muscle_map = muscle_map.for_model(inputs.model_muscles)
    analog, sources = {}, {}
    for name, value in inputs.trials.items():
        analog[name], sources[name] = load_input(value, read_sto)
    processed = process_trials(
        analog, muscle_map, settings, sources={k: v for k, v in sources.items() if v}
    )
    records = {
        "muscle_map": input_record(muscle_map, map_path),
        "trials": {name: input_record(analog[name], sources[name]) for name in analog},
    }
    return EmgResult(processed, muscle_map, settings, records)


__all__ = ["EmgInputs", "EmgResult", "EmgSettings", "run"]
