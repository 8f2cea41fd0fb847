"""``histact inspect FILE [--csv OUT]``: what a data file holds, and optionally all of it as CSV.

Dispatch is on the file suffix through :data:`INSPECTORS`: each entry maps a suffix to a
function ``(path) -> Inspection``. A reader for another format joins with one entry, e.g.
``INSPECTORS[".c3d"] = inspect_c3d``, building its :class:`Inspection` with
:func:`summarize_markers` / :func:`summarize_time_series` (a file may hold several tables,
e.g. markers and analog channels at different rates).
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.atomic import atomic_write
from histact.io.c3d import plate_wrench_table, read_c3d
from histact.io.external_loads import read_external_loads
from histact.io.sto import format_rows, read_sto
from histact.io.trc import read_trc
from histact.tables import MarkerTable, TimeSeriesTable

# Time steps that differ by less than this fraction of their median count as one rate.
UNIFORM_STEP_TOLERANCE = 1e-4


@dataclass(frozen=True)
class SeriesSummary:
    """One column or marker: its name and in how many of the table's rows it is missing."""

    name: str
    missing: int


@dataclass(frozen=True)
class TableSummary:
    """One table of a file: series sampled on one time column."""

    title: str  # what the series are: "markers", "columns", "analog channels", ...
    time: np.ndarray
    units: str
    series: tuple[SeriesSummary, ...]
    rate: float | None = None  # Hz, as the file states it; None: estimated from the time column


@dataclass(frozen=True)
class Inspection:
    """What ``histact inspect`` prints, and the table ``--csv`` writes (SI, one column each)."""

    kind: str
    tables: tuple[TableSummary, ...]
    csv_table: TimeSeriesTable | None = None
    notes: dict[str, str] = field(default_factory=dict)


def summarize_markers(markers: MarkerTable, *, title: str = "markers") -> TableSummary:
    """Summary of marker trajectories; a marker is missing in a frame where it is NaN."""
    missing = np.isnan(markers.positions).any(axis=2).sum(axis=0)
    return TableSummary(
        title=title,
        time=markers.time,
        units=f"m (file: {markers.source_units})",
        series=tuple(
            SeriesSummary(label, int(count))
            for label, count in zip(markers.labels, missing, strict=True)
        ),
        rate=markers.rate,
    )


def markers_as_columns(markers: MarkerTable) -> TimeSeriesTable:
    """Marker trajectories as one column per coordinate, ``<name>_x/_y/_z``, in metres."""
    labels = tuple(f"{label}_{axis}" for label in markers.labels for axis in "xyz")
    data = markers.positions.reshape(len(markers.time), 3 * len(markers.labels))
    return TimeSeriesTable(time=markers.time, labels=labels, data=data, name="markers")


def summarize_time_series(
    table: TimeSeriesTable, *, title: str = "columns", units: str, rate: float | None = None
) -> TableSummary:
    """Summary of a time-series table; a value is missing where it is NaN."""
    missing = np.isnan(table.data).sum(axis=0)
    return TableSummary(
        title=title,
        time=table.time,
        units=units,
        series=tuple(
            SeriesSummary(label, int(count))
            for label, count in zip(table.labels, missing, strict=True)
        ),
        rate=rate,
    )


def inspect_trc(path: Path) -> Inspection:
    markers = read_trc(path)
    return Inspection(
        kind="TRC marker trajectories",
        tables=(summarize_markers(markers),),
        csv_table=markers_as_columns(markers),
    )


def inspect_sto(path: Path) -> Inspection:
    table = read_sto(path)
    stated_rate = table.header.get("DataRate")
    try:
        rate = float(stated_rate) if stated_rate is not None else None
    except ValueError:
        rate = None
    units = (
        "as in the file (inDegrees=yes: rotational columns in degrees)"
        if table.in_degrees
        else "as in the file (inDegrees=no)"
    )
    kind = "OpenSim motion (.mot)" if path.suffix.lower() == ".mot" else "OpenSim storage (.sto)"
    notes = {"name": table.name} if table.name else {}
    return Inspection(
        kind=kind,
        tables=(summarize_time_series(table, units=units, rate=rate),),
        csv_table=table,
        notes=notes,
    )


def inspect_c3d(path: Path) -> Inspection:
    """A C3D file in its lab frame (no rotation), SI: markers, analog channels, plate wrenches.

    ``--csv`` writes the markers (the analog and plate tables run at the analog rate; ``histact
    import`` writes them as analog.sto and grf.mot).
    """
    trial = read_c3d(path, frame="lab")
    tables = [summarize_markers(trial.markers)]
    if trial.analog.labels:
        units = ", ".join(
            f"{label} {unit or '?'}"
            for label, unit in zip(trial.analog.labels, trial.analog_units, strict=True)
        )
        tables.append(
            summarize_time_series(
                trial.analog,
                title="analog channels",
                units=f"raw, as in the file ({units})",
                rate=trial.analog_rate,
            )
        )
    if trial.plates:
        tables.append(
            summarize_time_series(
                plate_wrench_table(trial),
                title="force plate columns",
                units="N, m (centre of pressure), N*m (free moment); lab frame",
                rate=trial.analog_rate,
            )
        )
    plates = ", ".join(f"{plate.number} (type {plate.type})" for plate in trial.plates)
    notes = {"frame": "lab (as stored in the file)", "force plates": plates or "none"}
    plate_channels = {c for plate in trial.plates for c in plate.channels}
    notes.update(emg_notes([c for c in trial.analog.labels if c not in plate_channels]))
    notes.update({f"warning {n}": text for n, text in enumerate(trial.warnings, start=1)})
    return Inspection(
        kind="C3D motion capture",
        tables=tuple(tables),
        csv_table=markers_as_columns(trial.markers),
        notes=notes,
    )


def emg_notes(labels) -> dict[str, str]:
    """Which of the analog channels ``labels`` (force plates' left out) the default muscle
    map reads as EMG, of which paper muscle and the default model's muscle, and which it
    does not (a study leaves those out: ``[emg] rename`` or ``channels`` names them)."""
    from histact.emg_bounds import load_muscle_map

    if not labels:
        return {}
    muscle_map = load_muscle_map()
    paper_of = {muscle: paper for paper, muscle in muscle_map.muscles.items()}
    mapped, other = [], []
    for label in labels:
        try:
            muscle = muscle_map.muscle_for_channel(label)
        except HistactError as error:  # a label that reads as two muscles
            other.append(f"{label} ({error.message})")
            continue
        if muscle is None:
            other.append(label)
        else:
            mapped.append(f"{label} = {paper_of.get(muscle, muscle)} ({muscle})")
    notes = {"EMG channels (default muscle map)": ", ".join(mapped) or "none"}
    if other:
        notes["other analog channels"] = ", ".join(other)
    return notes


def inspect_external_loads(path: Path) -> Inspection:
    """An OpenSim ExternalLoads .xml: its data file and its ExternalForce entries."""
    loads = read_external_loads(path)
    notes = {"name": loads.name, "datafile": loads.datafile or "(none)"}
    for force in loads.forces:
        notes[f"force {force.name}"] = (
            f"on {force.applied_to_body}; force {force.force_identifier!r} in "
            f"{force.force_expressed_in_body}, point {force.point_identifier!r} in "
            f"{force.point_expressed_in_body}, torque {force.torque_identifier!r}"
            + ("" if force.applies_force else " (not applied)")
        )
    return Inspection(kind="OpenSim ExternalLoads", tables=(), notes=notes)


# Suffix (lower case) -> inspector. Other formats add one entry each.
INSPECTORS: dict[str, Callable[[Path], Inspection]] = {
    ".trc": inspect_trc,
    ".sto": inspect_sto,
    ".mot": inspect_sto,
    ".c3d": inspect_c3d,
    ".xml": inspect_external_loads,
}


def inspect_file(path: str | Path) -> Inspection:
    """Read ``path`` with the inspector registered for its suffix."""
    path = Path(path)
    inspector = INSPECTORS.get(path.suffix.lower())
    if inspector is None:
        supported = ", ".join(sorted(INSPECTORS))
        raise HistactError(path, f"unsupported file type {path.suffix or '(none)'!r} ({supported})")
    return inspector(path)


def describe_rate(time: np.ndarray, stated: float | None) -> str:
    """The sampling rate: as stated by the file, else estimated from the time steps."""
    if stated is not None:
        return f"{stated:.6g} Hz (stated in the file)"
    if len(time) < 2:
        return "unknown (fewer than 2 rows)"
    steps = np.diff(time)
    median = float(np.median(steps))
    if median <= 0:
        return "unknown (time does not increase)"
    if np.ptp(steps) <= UNIFORM_STEP_TOLERANCE * median:
        return f"{1 / median:.6g} Hz (from the time column)"
    return f"variable (median step {median:.6g} s, {1 / median:.6g} Hz)"


def render(path: Path, inspection: Inspection) -> str:
    """The summary as printed: a few ``key: value`` lines, then one line per series."""
    lines = [f"file:  {path}", f"kind:  {inspection.kind}"]
    lines += [f"{key}:  {value}" for key, value in inspection.notes.items()]
    for table in inspection.tables:
        rows = len(table.time)
        span = (
            f"{table.time[0]:.6g} to {table.time[-1]:.6g} s "
            f"({table.time[-1] - table.time[0]:.6g} s)"
            if rows
            else "empty"
        )
        lines += [
            "",
            f"{table.title}:  {len(table.series)}",
            f"rows:  {rows}",
            f"rate:  {describe_rate(table.time, table.rate)}",
            f"time:  {span}",
            f"units:  {table.units}",
            f"missing (rows without a value, of {rows}):",
        ]
        width = max((len(series.name) for series in table.series), default=0)
        lines += [f"  {series.name:<{width}}  {series.missing}" for series in table.series]
    return "\n".join(lines) + "\n"


def csv_text(table: TimeSeriesTable) -> str:
    """The whole table as CSV: a ``time`` column, then one column per series; NaN as ``NaN``."""
    header = io.StringIO()
    csv.writer(header, lineterminator="\n").writerow(["time", *table.labels])
    columns = np.column_stack([table.time, table.data]).reshape(len(table.time), -1)
    rows = format_rows(columns, delimiter=",")
    return header.getvalue() + "".join(row + "\n" for row in rows)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "inspect",
        help="summarise a data file ("
        + ", ".join(sorted(INSPECTORS))
        + ") and optionally export it as CSV",
        description=(
            "Print what a data file holds: its kind, the columns or markers, the number of "
            "rows, the sampling rate, the time span, the units and, for every column or "
            "marker, how many rows it is missing in. Supported: "
            + ", ".join(sorted(INSPECTORS))
            + "."
        ),
        epilog=(
            "With --csv the whole table is written as CSV: a 'time' column, then one column "
            "per series; markers as <name>_x, <name>_y, <name>_z in metres. Time series are "
            "written as stored (a .mot with inDegrees=yes keeps its degrees). Missing values "
            "are written NaN. A malformed file writes nothing and exits with code 2."
        ),
    )
    parser.add_argument("file", type=Path, metavar="FILE", help="the file to inspect")
    parser.add_argument(
        "--csv",
        type=Path,
        metavar="OUT",
        default=None,
        help="also write the whole table to OUT as CSV (written atomically; default: none, "
        "only the summary is printed)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    inspection = inspect_file(args.file)
    summary = render(args.file, inspection)
    if args.csv is not None:
        if inspection.csv_table is None:
            raise HistactError(args.file, "this file holds no table to write as CSV")
        text = csv_text(inspection.csv_table)
        with atomic_write(args.csv, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
    sys.stdout.write(summary)
    return 0
