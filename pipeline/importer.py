"""Import a C3D trial as the OpenSim files the pipeline reads (``histact import``).

Writes, in DIR:

- ``markers.trc``: the markers, in metres, NaN where the C3D marks a sample invalid;
- ``grf.mot``: per plate n, ``n_ground_force_v{x,y,z}`` (N), ``n_ground_force_p{x,y,z}`` (the
  centre of pressure, m) and ``n_ground_torque_{x,y,z}`` (the free moment, N·m), at the analog
  rate (:func:`histact.io.c3d.plate_wrench_table`);
- ``grf.xml``, only for a trial with measured loads (:mod:`histact.measured_loads`,
  ``--measured-loads SPEC.toml``): OpenSim ExternalLoads reading grf.mot with one ExternalForce
  per measured load on its own body, and one ``plate<n>`` per plate, force and point expressed
  in ground, whose body is the placeholder :data:`PLACEHOLDER_BODY` (which foot a plate pushes
  on changes from step to step; ``histact id/so --loads grf.xml`` assign each such plate,
  frame by frame, to the nearest foot, as ``--loads auto`` does). A trial without measured
  loads gets no such file: ``--loads auto`` (the default with ``--grf``) assigns its plates,
  and ``id``/``so`` write the ExternalLoads they applied (``id_loads.xml``, real bodies only),
  so no ExternalLoads naming a body no model has is left beside the one OpenSim can run;
- ``analog.sto``: every analog channel, raw, in the C3D's units, at the analog rate;
- ``trial.json``: rates, units, labels, plates, the subject's body mass and height where the
  C3D states them (Vicon's PROCESSING:Bodymass and Height; :func:`imported_subject_data` reads
  them back), the rotation, the parameters, the source file (path, size, SHA-256) and the
  histact version.

A directory holding another trial's import (its ``trial.json`` names another C3D file) is
refused: each trial goes into its own directory (``histact import`` defaults to one named after
the trial). Everything is computed before anything is written; the files are written into a
hidden staging directory beside DIR and moved into DIR only once all are complete, so a failure
leaves no output file behind.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__
from histact.errors import HistactError
from histact.io.atomic import staged_directory
from histact.io.c3d import C3DTrial, SubjectData, plate_wrench_table
from histact.io.external_loads import (
    PLACEHOLDER_BODY,
    ExternalForce,
    ExternalLoads,
    write_external_loads,
)
from histact.io.sto import write_sto
from histact.io.trc import write_trc
from histact.measured_loads import MeasuredLoad, measured_load_data
from histact.provenance import file_record, write_json
from histact.tables import MarkerTable, TimeSeriesTable

MARKERS_FILE = "markers.trc"
GRF_FILE = "grf.mot"
LOADS_FILE = "grf.xml"
ANALOG_FILE = "analog.sto"
TRIAL_FILE = "trial.json"
OUTPUT_FILES = (MARKERS_FILE, GRF_FILE, LOADS_FILE, ANALOG_FILE, TRIAL_FILE)


@dataclass(frozen=True)
class ImportedTrial:
    """Everything ``histact import`` writes, computed in memory."""

    trial: C3DTrial
    markers: MarkerTable
    grf: TimeSeriesTable
    loads: ExternalLoads
    analog: TimeSeriesTable
    record: dict[str, Any]


def import_trial(trial: C3DTrial, *, measured_loads: Sequence[MeasuredLoad] = ()) -> ImportedTrial:
    """Turn a read C3D trial into the OpenSim tables and the trial record (no file I/O).

    ``measured_loads`` (:mod:`histact.measured_loads`): non-plate loads from analog channels,
    written as columns of grf.mot and ExternalForces of grf.xml on their own bodies."""
    markers = MarkerTable(
        time=trial.markers.time,
        frame_numbers=trial.markers.frame_numbers,
        labels=_unique(trial.markers.labels),
        positions=trial.markers.positions,
        rate=trial.markers.rate,
        source_units="m",
        header={
            "CameraRate": _number(trial.point_rate),
            "OrigDataRate": _number(trial.point_rate),
            "OrigDataStartFrame": str(trial.first_frame),
            "OrigNumFrames": str(len(trial.markers.time)),
        },
    )
    grf = plate_wrench_table(trial)
    extra_labels, extra_data = measured_load_data(
        measured_loads, trial.analog.labels, trial.analog.data, trial.rotation, trial.source
    )
    grf = TimeSeriesTable(
        time=grf.time,
        labels=grf.labels + extra_labels,
        data=np.hstack([grf.data, extra_data]),
        name="grf",
    )
    loads = ExternalLoads(
        name="grf",
        datafile=GRF_FILE,
        forces=tuple(
            ExternalForce(
                name=f"plate{plate.number}",
                applied_to_body=PLACEHOLDER_BODY,
                force_identifier=f"{plate.number}_ground_force_v",
                point_identifier=f"{plate.number}_ground_force_p",
                torque_identifier=f"{plate.number}_ground_torque_",
            )
            for plate in trial.plates
        )
        + tuple(load.external_force() for load in measured_loads),
    )
    analog_labels = _unique(trial.analog.labels)
    analog = TimeSeriesTable(
        time=trial.analog.time,
        labels=analog_labels,
        data=trial.analog.data,
        name="analog",
        header={
            "DataRate": _number(trial.analog_rate),
            "DataType": "double",
            "ChannelUnits": ",".join(trial.analog_units),
        },
    )
    record = _record(trial, markers, grf, analog)
    record["measured_loads"] = [load.record() for load in measured_loads]
    if not measured_loads:  # no grf.xml: --loads auto assigns the plates
        record["ground_reactions"]["external_loads"] = None
    return ImportedTrial(trial, markers, grf, loads, analog, record)


def _number(value: float) -> str:
    return repr(float(value))


def _unique(labels: tuple[str, ...]) -> tuple[str, ...]:
    """Labels made unique (and non-empty) for OpenSim files: repeats get ``_2``, ``_3``, ..."""
    seen: dict[str, int] = {}
    result = []
    for index, label in enumerate(labels):
        base = label.strip() or f"unnamed_{index + 1}"
        count = seen.get(base, 0) + 1
        seen[base] = count
        result.append(base if count == 1 else f"{base}_{count}")
    return tuple(result)


def _record(
    trial: C3DTrial, markers: MarkerTable, grf: TimeSeriesTable, analog: TimeSeriesTable
) -> dict[str, Any]:
    missing = np.isnan(markers.positions).any(axis=2)
    return {
        "histact_version": __version__,
        "source": file_record(trial.source),
        "frame": trial.frame,
        "rotation": trial.rotation.to_dict(),
        "parameters": trial.parameters(),
        "markers": {
            "file": MARKERS_FILE,
            "rate_hz": trial.point_rate,
            "frames": len(markers.time),
            "first_frame_in_file": trial.first_frame,
            "time": "frame index / rate, from 0 (as OpenSim's C3DFileAdapter)",
            "units_in_source": trial.marker_units_in_file,
            "units_written": "m",
            "labels": list(markers.labels),
            "labels_in_source": list(trial.markers.labels),
            "missing_frames": {
                label: int(count)
                for label, count in zip(markers.labels, missing.sum(axis=0), strict=True)
            },
            "non_marker_points_left_out": list(trial.non_marker_points),
        },
        "analog": {
            "file": ANALOG_FILE,
            "rate_hz": trial.analog_rate,
            "samples": len(analog.time),
            "labels": list(analog.labels),
            "labels_in_source": list(trial.analog.labels),
            "units": list(trial.analog_units),
            "values": "raw (as ezc3d scales them: (value - OFFSET) * SCALE * GEN_SCALE)",
        },
        "ground_reactions": {
            "file": GRF_FILE,
            "external_loads": LOADS_FILE,
            "rate_hz": trial.analog_rate if trial.plates else None,
            "columns": list(grf.labels),
            "units": {"force": "N", "point": "m", "torque": "N*m"},
            "point": "centre of pressure",
            "torque": "free moment (about the centre of pressure)",
            "expressed_in": "ground (the trial's frame)",
            "unloaded": (
                "point and torque are 0 where the plate's upward vertical force is at or "
                f"below {trial.unloaded_below_newtons} N; the force is kept as measured"
            ),
            "applied_to_body": PLACEHOLDER_BODY,
        },
        "plates": [plate.summary() for plate in trial.plates],
        "subject": trial.subject.record(),
        "warnings": list(trial.warnings),
    }


def imported_subject_data(trial_dir: str | os.PathLike[str]) -> SubjectData:
    """The body mass (kg) and height (m) that ``histact import`` read from the C3D and
    recorded in ``trial_dir/trial.json`` (None where the C3D did not state them)."""
    path = Path(trial_dir) / TRIAL_FILE
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise HistactError(path, "no such file (an imported trial's record)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"is not valid JSON ({error})") from None
    subject = record.get("subject") or {}
    return SubjectData(mass_kg=subject.get("mass_kg"), height_m=subject.get("height_m"))


def needs_loads_file(imported: ImportedTrial) -> bool:
    """Whether the trial's ExternalLoads say more than ``--loads auto`` would: a load on a
    named body (a measured load); only then is ``grf.xml`` written."""
    return any(f.applied_to_body != PLACEHOLDER_BODY for f in imported.loads.forces)


def check_not_another_trial(out: Path, source: str | os.PathLike[str] | None) -> None:
    """Refuse ``out`` when its ``trial.json`` records the import of another C3D file."""
    record_path = out / TRIAL_FILE
    if source is None or not record_path.is_file():
        return
    try:
        previous = json.loads(record_path.read_text(encoding="utf-8")).get("source") or {}
    except (ValueError, OSError):
        return
    before = previous.get("path") if isinstance(previous, dict) else None
    if before and Path(before).name != Path(source).name:
        raise HistactError(
            out,
            f"holds the import of another trial ({Path(before).name}); import "
            f"{Path(source).name} into its own directory (e.g. --out "
            f"{out.parent / Path(source).stem}) or remove this one first",
        )


def write_imported_trial(out: str | os.PathLike[str], imported: ImportedTrial) -> list[Path]:
    """Write the files into ``out`` all together, or none of them
    (:func:`histact.io.atomic.staged_directory`): four, and ``grf.xml`` when the trial has
    measured loads (:func:`needs_loads_file`). A directory holding another trial's import is
    refused (:func:`check_not_another_trial`)."""
    out = Path(out)
    check_not_another_trial(out, imported.trial.source)
    writers = {
        MARKERS_FILE: lambda path: write_trc(path, imported.markers, units="m"),
        GRF_FILE: lambda path: write_sto(path, imported.grf, version=1),
        LOADS_FILE: lambda path: write_external_loads(path, imported.loads),
        ANALOG_FILE: lambda path: write_sto(path, imported.analog, version=3),
        TRIAL_FILE: lambda path: write_json(path, imported.record),
    }
    if not needs_loads_file(imported):
        del writers[LOADS_FILE]
    with staged_directory(out) as staging:
        for name, write in writers.items():
            write(staging / name)
    if not needs_loads_file(imported) and (out / LOADS_FILE).is_file():
        # An earlier import's placeholder file would be left beside id_loads.xml.
        (out / LOADS_FILE).unlink()
    return [out / name for name in OUTPUT_FILES if name in writers]
