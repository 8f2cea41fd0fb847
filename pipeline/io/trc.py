"""OpenSim .trc marker files: read into, and write from, a :class:`MarkerTable` (metres inside).

The format is the one OpenSim 4's ``TRCFileAdapter`` reads and writes::

    PathFileType<TAB>4<TAB>(X/Y/Z)<TAB>file.trc
    DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames
    <their values>
    Frame#<TAB>Time<TAB>marker1<TAB><TAB><TAB>marker2 ...
    <TAB><TAB>X1<TAB>Y1<TAB>Z1<TAB>X2 ...
    (optional blank line)
    1<TAB>0.0<TAB>x<TAB>y<TAB>z ...

Cells are tab-separated (or, in a file without tabs, whitespace-separated). The marker-label
line may have any number of blank cells between labels. A marker is missing in a frame when
any of its three cells is blank or NaN (any case); a row may stop early, omitting whole
missing markers at its end. Units ``mm``, ``cm`` or ``m`` are converted to metres.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.atomic import atomic_write
from histact.io.sto import (
    count_cells,
    format_number,
    format_rows,
    parse_numeric_rows,
    read_text_lines,
)
from histact.tables import MarkerTable

PathLike = str | os.PathLike[str]

# File units per metre: reading divides by it, writing multiplies (one exact-integer scaling
# each way, so each direction rounds once).
UNITS_PER_METRE = {"mm": 1000.0, "cm": 100.0, "m": 1.0}
# The eight header fields, in the order OpenSim writes (and requires) them.
HEADER_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)
REQUIRED_KEYS = ("DataRate", "NumFrames", "NumMarkers", "Units")
# Index of the first line after the five header lines.
_DATA_START = 5


def read_trc(path: PathLike) -> MarkerTable:
    """Read a .trc file; positions in metres, NaN where a marker is missing.

    ``header`` keeps the header fields (DataRate, CameraRate, NumFrames, NumMarkers, Units,
    OrigDataRate, OrigDataStartFrame, OrigNumFrames) as the file wrote them; ``rate`` is
    DataRate in Hz and ``source_units`` the file's unit (lower case). Raises
    :class:`HistactError` naming the file and what disagrees when the file is not a TRC file,
    the header is incomplete, the unit is unknown, NumMarkers or NumFrames do not match the
    labels or the data, a row is longer than the labels allow or ends inside a marker, or a
    cell is not a number.
    """
    lines = read_text_lines(path)
    if not any(line.strip() for line in lines):
        raise HistactError(path, "empty file")
    first = lines[0].split()
    if not first or first[0] != "PathFileType":
        raise HistactError(path, "line 1 does not start with 'PathFileType': not a TRC file")
    if len(lines) < _DATA_START or not lines[1].strip():
        raise HistactError(path, "the header is incomplete (a TRC file has 5 header lines)")

    keys = lines[1].split()
    values = lines[2].split()
    if len(keys) != len(values):
        raise HistactError(
            path, f"line 2 names {len(keys)} header fields but line 3 has {len(values)} values"
        )
    header = dict(zip(keys, values, strict=True))
    for key in REQUIRED_KEYS:
        if key not in header:
            raise HistactError(path, f"line 2: header field {key} is missing")
    rate = _positive_number(path, header, "DataRate")
    num_frames = _count(path, header, "NumFrames")
    num_markers = _count(path, header, "NumMarkers")
    units = header["Units"].lower()
    if units not in UNITS_PER_METRE:
        raise HistactError(
            path, f"line 3: unknown Units {header['Units']!r} (expected mm, cm or m)"
        )

    label_line = lines[3].strip()
    label_cells = label_line.split("\t") if "\t" in label_line else label_line.split()
    labels = [cell.strip() for cell in label_cells if cell.strip()]
    if labels[:2] != ["Frame#", "Time"]:
        raise HistactError(path, "line 4: the column labels do not start with Frame# and Time")
    labels = labels[2:]
    if len(labels) != num_markers:
        raise HistactError(
            path, f"NumMarkers is {num_markers} but line 4 names {len(labels)} markers"
        )
    duplicates = sorted({label for label in labels if labels.count(label) > 1})
    if duplicates:
        raise HistactError(path, f"line 4: marker labels appear twice: {', '.join(duplicates)}")
    components = lines[4].split()
    if len(components) != 3 * num_markers:
        raise HistactError(
            path,
            f"line 5 has {len(components)} X/Y/Z labels for {num_markers} markers "
            f"(expected {3 * num_markers})",
        )

    data_numbers = [i + 1 for i in range(_DATA_START, len(lines)) if lines[i].strip()]
    if len(data_numbers) != num_frames:
        raise HistactError(
            path, f"NumFrames is {num_frames} but the file has {len(data_numbers)} data rows"
        )
    # Trailing blank cells are missing values: strip them and pad every row back to full width.
    data_lines = [lines[number - 1].rstrip() for number in data_numbers]
    delimiter = "\t" if data_lines and "\t" in data_lines[0] else None
    width = 2 + 3 * num_markers
    counts = count_cells(data_lines, delimiter)
    bad = np.flatnonzero((counts > width) | (counts < 2) | ((counts - 2) % 3 != 0))
    if bad.size:
        row = int(bad[0])
        raise HistactError(
            path,
            f"line {data_numbers[row]}: row has {counts[row]} columns; with {num_markers} "
            f"markers a row has Frame#, Time and 3 per marker ({width} columns)",
        )
    pad = "\t" if delimiter else " NaN"
    data_lines = [
        line + pad * (width - count) if count < width else line
        for line, count in zip(data_lines, counts.tolist(), strict=True)
    ]
    column_names = ["Frame#", "Time"] + [f"{m} {axis}" for m in labels for axis in "XYZ"]
    table = parse_numeric_rows(
        path,
        data_lines,
        data_numbers,
        width,
        delimiter,
        column_names=column_names,
        blank_is_missing=True,
    )

    frames, time = table[:, 0], table[:, 1]
    not_whole = np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)))
    if not_whole.size:
        raise HistactError(
            path, f"line {data_numbers[int(not_whole[0])]}: Frame# is not a whole number"
        )
    missing_time = np.flatnonzero(np.isnan(time))
    if missing_time.size:
        raise HistactError(path, f"line {data_numbers[int(missing_time[0])]}: Time is missing")
    backwards = np.flatnonzero(~(np.diff(time) > 0))
    if backwards.size:  # TRCFileAdapter refuses them too (TimeSeriesTable::validateRow)
        row = int(backwards[0]) + 1
        raise HistactError(
            path,
            f"line {data_numbers[row]}: Time {time[row]:g} s is not after the frame before "
            f"it ({time[row - 1]:g} s): times must increase from frame to frame",
        )

    # C order, as every array histact makes in memory: reductions over frames then sum in the
    # same order whether the markers came from a file or from a C3D import.
    positions = np.ascontiguousarray(table[:, 2:].reshape(len(time), num_markers, 3))
    positions /= UNITS_PER_METRE[units]
    # A marker with any missing coordinate is missing as a whole (as in TRCFileAdapter).
    positions[np.isnan(positions).any(axis=2)] = np.nan
    return MarkerTable(
        time=np.ascontiguousarray(time),
        frame_numbers=frames.astype(np.int64),
        labels=tuple(labels),
        positions=positions,
        rate=rate,
        source_units=units,
        header=header,
    )


def _positive_number(path: PathLike, header: dict[str, str], key: str) -> float:
    try:
        value = float(header[key])
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise HistactError(path, f"line 3: {key} is {header[key]!r}, not a positive number")
    return value


def _count(path: PathLike, header: dict[str, str], key: str) -> int:
    try:
        return int(header[key])
    except ValueError:
        raise HistactError(path, f"line 3: {key} is {header[key]!r}, not a whole number") from None


def _as_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return math.nan


def write_trc(path: PathLike, markers: MarkerTable, *, units: str | None = None) -> None:
    """Write ``markers`` as a .trc file in ``units`` (``mm``, ``cm`` or ``m``; None means
    ``markers.source_units``), atomically, in the layout OpenSim's ``TRCFileAdapter`` writes.

    NumFrames, NumMarkers, Units and DataRate come from the table; CameraRate, OrigDataRate,
    OrigDataStartFrame and OrigNumFrames from ``markers.header`` where present (else the rate,
    the first frame number and the number of frames). Missing markers are written ``NaN``.

    Precision: every number is the shortest decimal that reads back to the same double (at
    most 17 significant digits). In metres :func:`read_trc` gives back the identical positions;
    in mm or cm the scaling from metres and back adds at most about one unit in the last place
    (relative error below 3e-16).
    """
    units = (units or markers.source_units).lower()
    if units not in UNITS_PER_METRE:
        raise HistactError(path, f"unknown units {units!r} (expected mm, cm or m)")
    n_frames, n_markers = len(markers.time), len(markers.labels)
    frame_numbers = np.asarray(markers.frame_numbers)
    if frame_numbers.shape != (n_frames,):
        raise HistactError(path, f"{frame_numbers.shape} frame numbers for {n_frames} frames")
    for label in markers.labels:
        if not label.strip() or label != label.strip() or any(c in label for c in "\t\n\r"):
            raise HistactError(path, f"marker label {label!r} cannot be written to a TRC file")
    if len(set(markers.labels)) != n_markers:
        raise HistactError(path, "marker labels are not unique")

    given = markers.header
    # Keep the file's own spelling of DataRate ("60.00") when it still states the rate.
    rate = given.get("DataRate", "")
    if _as_float(rate) != float(markers.rate):
        rate = format_number(markers.rate)
    first_frame = str(int(frame_numbers[0])) if n_frames else "1"
    header_values = {
        "DataRate": rate,
        "CameraRate": given.get("CameraRate", rate),
        "NumFrames": str(n_frames),
        "NumMarkers": str(n_markers),
        "Units": units,
        "OrigDataRate": given.get("OrigDataRate", rate),
        "OrigDataStartFrame": given.get("OrigDataStartFrame", first_frame),
        "OrigNumFrames": given.get("OrigNumFrames", str(n_frames)),
    }
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "\t".join(HEADER_KEYS),
        "\t".join(header_values[key] for key in HEADER_KEYS),
        "\t".join(["Frame#", "Time", *(f"{label}\t\t" for label in markers.labels)]),
        "\t".join(["", "", *(f"{a}{i}" for i in range(1, n_markers + 1) for a in "XYZ")]),
        "",
    ]
    in_units = np.asarray(markers.positions, dtype=float).reshape(n_frames, 3 * n_markers)
    in_units = in_units * UNITS_PER_METRE[units]
    numbers = np.column_stack([np.asarray(markers.time, dtype=float), in_units])
    rows = format_rows(numbers.reshape(n_frames, 1 + 3 * n_markers))
    lines.extend(
        f"{int(frame)}\t{row}" for frame, row in zip(frame_numbers.tolist(), rows, strict=True)
    )
    text = "\n".join(lines) + "\n"
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
