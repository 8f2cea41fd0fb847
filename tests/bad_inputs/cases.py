"""The corpus: malformed or hostile inputs for every entry point, made from the good files.

Each case is a function ``(good, folder) -> Run``: it writes its bad input into ``folder``
(from :class:`good_files.Good` where it can) and says how ``histact`` must answer. A refused
input (``code`` 2) gets exactly one line ``error: <file or key>: <what is wrong>`` on standard
error naming ``names`` and saying ``says``, no traceback, and nothing written: ``absent``
paths do not exist afterwards and ``kept`` files keep their bytes. An input histact accepts
(``code`` 0: OpenSim reads it too, or the missing-data policy handles it) must give
``same_as`` (the output of the good file, compared as text) and, when ``warns`` is given, a
``warning:`` line saying it.
"""

from __future__ import annotations

import errno
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from c3d_builder import SUBFRAMES, PlateSpec, write_c3d
from good_files import EMG_CHANNELS, EMG_RATE, Good, emg_signals

from histact.io.sto import write_sto
from histact.tables import TimeSeriesTable


@dataclass
class Run:
    """One call of ``histact`` and what it must do."""

    argv: list[str]
    code: int = 2
    names: str = ""  # in the error line: the file (its name) or the key
    says: str = ""  # in the error line: what is wrong
    absent: list[Path] = field(default_factory=list)
    kept: list[Path] = field(default_factory=list)
    same_as: tuple[Path, Path] | None = None  # (output of this run, output of the good file)
    warns: str = ""
    patch: Callable | None = None  # patch(monkeypatch) before the run (simulated OS failures)


CASES: dict[str, Callable[[Good, Path], Run]] = {}


def case(function: Callable[[Good, Path], Run]) -> Callable[[Good, Path], Run]:
    CASES[function.__name__] = function
    return function


def _write(path: Path, content: str | bytes) -> Path:
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8", newline="")
    return path


# --- C3D: histact import ---------------------------------------------------------------------


def _import(path: Path, folder: Path, **kw) -> Run:
    out = folder / "imported"
    return Run(["import", str(path), "--out", str(out)], names=path.name, absent=[out], **kw)


def _emg_channels(frames: int) -> dict:
    samples = frames * SUBFRAMES
    return {
        "extra_labels": list(EMG_CHANNELS),
        "extra_units": ["V"] * len(EMG_CHANNELS),
        "extra_values": emg_signals(samples, len(EMG_CHANNELS)) if samples else np.zeros((0, 6)),
    }


@case
def c3d_truncated(good: Good, folder: Path) -> Run:
    data = good.data("c3d")
    path = _write(folder / "truncated.c3d", data[: int(len(data) * 0.6)])
    return _import(path, folder, says="is truncated")


@case
def c3d_truncated_in_parameters(good: Good, folder: Path) -> Run:
    path = _write(folder / "short.c3d", good.data("c3d")[:700])
    return _import(path, folder, says="truncated")


@case
def c3d_bit_flipped_signature(good: Good, folder: Path) -> Run:
    data = bytearray(good.data("c3d"))
    data[1] ^= 0x04
    return _import(_write(folder / "flipped.c3d", bytes(data)), folder, says="not a C3D file")


@case
def c3d_bit_flipped_parameter_pointer(good: Good, folder: Path) -> Run:
    data = bytearray(good.data("c3d"))
    data[0] ^= 0x40  # the parameter section now starts far beyond the end of the file
    return _import(_write(folder / "pointer.c3d", bytes(data)), folder, says="C3D")


@case
def c3d_bit_flipped_frame_count(good: Good, folder: Path) -> Run:
    data = bytearray(good.data("c3d"))
    data[9] ^= 0x10  # the header's last frame (word 5, little-endian): 4096 more frames
    return _import(_write(folder / "frames.c3d", bytes(data)), folder, says="truncated")


@case
def c3d_parameter_chain_pointing_back(good: Good, folder: Path) -> Run:
    """The first entry of the parameter section points back to itself (ezc3d loops for ever
    on such a file: found by benchmarks/bench_fuzz.py)."""
    data = bytearray(good.data("c3d"))
    first = (data[0] - 1) * 512 + 4
    pointer = first + 2 + abs(struct.unpack("b", data[first : first + 1])[0])
    data[pointer : pointer + 2] = struct.pack("<h", -(pointer - first))
    return _import(_write(folder / "loop.c3d", bytes(data)), folder, says="points back")


@case
def c3d_without_analog_scale(good: Good, folder: Path) -> Run:
    """ANALOG:SCALE renamed: ezc3d dies of a segmentation fault on such a file (found by
    benchmarks/bench_fuzz.py)."""
    data = bytearray(good.data("c3d"))
    at = _parameter(bytes(data), "ANALOG", "SCALE")[0]
    data[at : at + 5] = b"SCAL$"
    return _import(_write(folder / "scale.c3d", bytes(data)), folder, says="no ANALOG:SCALE")


@case
def c3d_text_with_c3d_name(good: Good, folder: Path) -> Run:
    path = _write(folder / "notes.c3d", "Trial 3, subject S01: re-record, battery low\n" * 40)
    return _import(path, folder, says="not a C3D file")


@case
def c3d_empty_file(good: Good, folder: Path) -> Run:
    return _import(_write(folder / "empty.c3d", b""), folder, says="empty")


@case
def c3d_folder_with_c3d_name(good: Good, folder: Path) -> Run:
    path = folder / "folder.c3d"
    path.mkdir()
    return _import(path, folder, says="not a file")


@case
def c3d_missing(good: Good, folder: Path) -> Run:
    return _import(folder / "absent.c3d", folder, says="no such file")


@case
def c3d_zero_frames(good: Good, folder: Path) -> Run:
    """A recording stopped at once: the header's last frame before its first, no data."""
    one = write_c3d(folder / "one.c3d", [], frames=1, **_emg_channels(1))
    data = bytearray(one.read_bytes())
    first, data_start = struct.unpack("<H", data[6:8])[0], struct.unpack("<H", data[16:18])[0]
    data[8:10] = struct.pack("<H", first - 1)
    path = _write(folder / "zero_frames.c3d", bytes(data[: (data_start - 1) * 512]))
    return _import(path, folder, says="no frames")


@case
def c3d_unknown_plate_type(good: Good, folder: Path) -> Run:
    plate = PlateSpec(5, np.zeros((20 * SUBFRAMES, 6)), ["N"] * 6)
    path = write_c3d(folder / "type5.c3d", [plate], frames=20)
    return _import(path, folder, says="type 5")


@case
def c3d_plate_in_volts_without_calibration(good: Good, folder: Path) -> Run:
    plate = PlateSpec(2, np.zeros((20 * SUBFRAMES, 6)), ["V"] * 6)
    path = write_c3d(folder / "volts.c3d", [plate], frames=20)
    return _import(path, folder, says="calibration matrix")


@case
def c3d_no_force_plates(good: Good, folder: Path) -> Run:
    """Accepted: a trial without plates imports (markers, analog) and says so."""
    path = write_c3d(folder / "no_plates.c3d", [], frames=20, **_emg_channels(20))
    out = folder / "imported"
    return Run(["import", str(path), "--out", str(out)], code=0, warns="no force plate")


def _parameter(data: bytes, group: str, name: str) -> tuple[int, int]:
    """Where the name and the first value of parameter GROUP:NAME are in a little-endian C3D."""
    position = (data[0] - 1) * 512 + 4
    groups: dict[int, str] = {}
    while True:
        length, number = struct.unpack("bb", data[position : position + 2])
        length = abs(length)  # negative: a locked parameter
        label = data[position + 2 : position + 2 + length].decode("ascii")
        offset_at = position + 2 + length
        (step,) = struct.unpack("<h", data[offset_at : offset_at + 2])
        if number < 0:
            groups[-number] = label
        elif groups.get(number) == group and label == name:
            dimensions = data[offset_at + 3]
            return position + 2, offset_at + 4 + dimensions
        assert length and step, f"{group}:{name} not found"
        position = offset_at + step


@case
def c3d_rates_that_do_not_divide(good: Good, folder: Path) -> Run:
    """ANALOG:RATE 1050 Hz over POINT:RATE 100 Hz: 10.5 samples per frame."""
    data = bytearray(good.data("c3d"))
    at = _parameter(bytes(data), "ANALOG", "RATE")[1]
    assert struct.unpack("<f", data[at : at + 4])[0] == 1000.0
    data[at : at + 4] = struct.pack("<f", 1050.0)
    path = _write(folder / "rates.c3d", bytes(data))
    return _import(path, folder, says="not a whole multiple")


@case
def c3d_plate_loaded_in_the_offset_window(good: Good, folder: Path) -> Run:
    """--zero-plates over the whole trial: the subject stands on the plate in it."""
    out = folder / "imported"
    argv = ["import", str(good.c3d), "--out", str(out), "--zero-plates", "0", "0.5"]
    return Run(argv, names=good.c3d.name, says="loaded in the offset window", absent=[out])


# --- TRC: histact inspect and histact ik ------------------------------------------------------


def _trc_lines(good: Good) -> list[str]:
    return good.text("trc").split("\n")


def _with_cells(good: Good, row: int, first: int, cells: list[str]) -> list[str]:
    """The good TRC with data row ``row`` (0-based) cells from ``first`` (0 = Frame#) replaced."""
    lines = _trc_lines(good)
    index = 6 + row  # five header lines and a blank line
    values = lines[index].split("\t")
    values[first : first + len(cells)] = cells
    lines[index] = "\t".join(values)
    return lines


def _ik(path: Path, folder: Path, **kw) -> Run:
    out = folder / "ik.mot"
    argv = ["ik", "--model", "default", "--markers", str(path), "--out", str(out)]
    return Run(argv, names=path.name, absent=[out], **kw)


def _inspected(path: Path, good_path: Path, folder: Path, **kw) -> Run:
    """``histact inspect --csv``: the table as the reader returns it, beside the good file's."""
    out = folder / f"{path.stem}.csv"
    reference = folder / "good.csv"
    from histact.cli import main

    assert main(["-q", "inspect", str(good_path), "--csv", str(reference)]) == 0
    return Run(["inspect", str(path), "--csv", str(out)], code=0, same_as=(out, reference), **kw)


@case
def trc_wrong_marker_count(good: Good, folder: Path) -> Run:
    lines = _trc_lines(good)
    values = lines[2].split("\t")
    values[3] = str(int(values[3]) + 1)
    lines[2] = "\t".join(values)
    return _ik(_write(folder / "count.trc", "\n".join(lines)), folder, says="NumMarkers")


@case
def trc_duplicated_marker_names(good: Good, folder: Path) -> Run:
    lines = _trc_lines(good)
    labels = lines[3].split("\t")
    labels[5] = labels[2]  # the second marker takes the first one's name
    lines[3] = "\t".join(labels)
    return _ik(_write(folder / "twice.trc", "\n".join(lines)), folder, says="appear twice")


@case
def trc_non_monotonic_times(good: Good, folder: Path) -> Run:
    lines = _trc_lines(good)
    lines[8], lines[9] = lines[9], lines[8]
    return _ik(_write(folder / "backwards.trc", "\n".join(lines)), folder, says="Time")


@case
def trc_repeated_time(good: Good, folder: Path) -> Run:
    previous = _trc_lines(good)[8].split("\t")[1]
    lines = _with_cells(good, 3, 1, [previous])
    return _ik(_write(folder / "repeated.trc", "\n".join(lines)), folder, says="Time")


@case
def trc_truncated_in_transfer(good: Good, folder: Path) -> Run:
    text = good.text("trc")
    path = _write(folder / "cut.trc", text[: int(len(text) * 0.7)])
    return _ik(path, folder, says="NumFrames")


@case
def trc_non_numeric_cell(good: Good, folder: Path) -> Run:
    lines = _with_cells(good, 4, 3, ["12,5"])
    return _ik(_write(folder / "comma.trc", "\n".join(lines)), folder, says="not a number")


@case
def trc_binary_bytes(good: Good, folder: Path) -> Run:
    data = bytes(range(256)) * 8
    return _ik(_write(folder / "binary.trc", data), folder, says="binary")


@case
def trc_unknown_units(good: Good, folder: Path) -> Run:
    lines = _trc_lines(good)
    lines[2] = lines[2].replace("\tmm\t", "\tinches\t")
    return _ik(_write(folder / "inches.trc", "\n".join(lines)), folder, says="Units")


@case
def trc_metres_labelled_mm(good: Good, folder: Path) -> Run:
    """The numbers are metres but the header says mm: IK sees markers 1000 times too close."""
    lines = _trc_lines(good)
    for index in range(6, len(lines)):
        if lines[index].strip():
            cells = lines[index].split("\t")
            lines[index] = "\t".join(cells[:2] + [repr(float(c) / 1000) for c in cells[2:]])
    return _ik(_write(folder / "scale.trc", "\n".join(lines)), folder, says="Units")


@case
def trc_too_few_markers_in_every_frame(good: Good, folder: Path) -> Run:
    """Only two markers recorded at all: no frame can fix the pose."""
    lines = _trc_lines(good)
    for index in range(6, len(lines)):
        if lines[index].strip():
            cells = lines[index].split("\t")
            lines[index] = "\t".join(cells[:8] + ["NaN"] * (len(cells) - 8))
    path = _write(folder / "two.trc", "\n".join(lines))
    return _ik(path, folder, says="no frame has 3 or more of the tracked markers")


@case
def trc_padded_nan(good: Good, folder: Path) -> Run:
    """Accepted, as OpenSim's TRCFileAdapter reads it: NaN right-aligned in a fixed width."""
    lines = _with_cells(good, 2, 2, ["       NaN"] * 3)
    reference = _write(folder / "plain_nan.trc", "\n".join(_with_cells(good, 2, 2, ["NaN"] * 3)))
    path = _write(folder / "padded.trc", "\n".join(lines))
    return _inspected(path, reference, folder)


@case
def trc_padded_numbers(good: Good, folder: Path) -> Run:
    """Accepted: every number padded with spaces on both sides."""
    lines = _trc_lines(good)
    for index in range(6, len(lines)):
        if lines[index].strip():
            lines[index] = "\t".join(f"  {cell} " for cell in lines[index].split("\t"))
    return _inspected(_write(folder / "padded.trc", "\n".join(lines)), good.trc, folder)


@case
def trc_mixed_case_nan(good: Good, folder: Path) -> Run:
    """Accepted: nan, NaN, NAN, nAn are all missing."""
    lines = _with_cells(good, 2, 2, ["nan", "NAN", "nAn"])
    reference = _write(folder / "plain_nan.trc", "\n".join(_with_cells(good, 2, 2, ["NaN"] * 3)))
    return _inspected(_write(folder / "mixed.trc", "\n".join(lines)), reference, folder)


@case
def trc_blank_fields(good: Good, folder: Path) -> Run:
    """Accepted: a blank cell is a missing value, and the marker is missing as a whole."""
    lines = _with_cells(good, 2, 2, ["1.5", "", ""])
    reference = _write(folder / "plain_nan.trc", "\n".join(_with_cells(good, 2, 2, ["NaN"] * 3)))
    return _inspected(_write(folder / "blank.trc", "\n".join(lines)), reference, folder)


@case
def trc_windows_line_endings(good: Good, folder: Path) -> Run:
    """Accepted: CRLF line ends read as LF."""
    path = _write(folder / "crlf.trc", good.text("trc").replace("\n", "\r\n"))
    return _inspected(path, good.trc, folder)


# --- STO/MOT: histact id ----------------------------------------------------------------------


def _mot_lines(good: Good) -> list[str]:
    return good.text("mot").split("\n")


def _first_data_line(lines: list[str]) -> int:
    return next(i for i, line in enumerate(lines) if line.startswith("endheader")) + 2


def _id(path: Path, folder: Path, **kw) -> Run:
    out = folder / "id.sto"
    argv = ["id", "--model", "default", "--coordinates", str(path), "--out", str(out)]
    return Run(argv, names=path.name, absent=[out], **kw)


@case
def mot_short_row(good: Good, folder: Path) -> Run:
    lines = _mot_lines(good)
    row = _first_data_line(lines) + 3
    lines[row] = "\t".join(lines[row].split("\t")[:-2])
    return _id(_write(folder / "short.mot", "\n".join(lines)), folder, says="short row")


@case
def mot_missing_endheader(good: Good, folder: Path) -> Run:
    lines = [line for line in _mot_lines(good) if line != "endheader"]
    return _id(_write(folder / "no_end.mot", "\n".join(lines)), folder, says="endheader")


def _mot_with_cell(good: Good, row: int, column: int, value: str | None = None) -> str:
    """The good .mot with data row ``row`` (0-based) cell ``column`` set to ``value`` (None:
    the cell of the row before)."""
    lines = _mot_lines(good)
    index = _first_data_line(lines) + row
    cells = lines[index].split("\t")
    cells[column] = lines[index - 1].split("\t")[column] if value is None else value
    lines[index] = "\t".join(cells)
    return "\n".join(lines)


@case
def mot_non_numeric_cell(good: Good, folder: Path) -> Run:
    path = _write(folder / "dash.mot", _mot_with_cell(good, 2, 4, "-"))
    return _id(path, folder, says="not a number")


@case
def mot_unknown_in_degrees(good: Good, folder: Path) -> Run:
    text = good.text("mot").replace("inDegrees=yes", "inDegrees=maybe")
    return _id(_write(folder / "degrees.mot", text), folder, says="inDegrees")


@case
def mot_missing_coordinate(good: Good, folder: Path) -> Run:
    lines = _mot_lines(good)
    start = _first_data_line(lines) - 1
    for index in range(start, len(lines)):
        if lines[index]:
            lines[index] = "\t".join(lines[index].split("\t")[:-1])  # drop the last column
    text = "\n".join(lines).replace(f"nColumns={len(_mot_lines(good)[start].split())}", "")
    return _id(_write(folder / "fewer.mot", text), folder, says="lumbar_rotation")


@case
def mot_nan_time(good: Good, folder: Path) -> Run:
    path = _write(folder / "nan_time.mot", _mot_with_cell(good, 1, 0, "NaN"))
    return _id(path, folder, says="time")


@case
def mot_repeated_time(good: Good, folder: Path) -> Run:
    path = _write(folder / "repeat.mot", _mot_with_cell(good, 2, 0))
    return _id(path, folder, says="time")


# --- .osim: histact model info and histact ik --------------------------------------------------


def _model(text: str, folder: Path, name: str, **kw) -> Run:
    path = _write(folder / name, text)
    return Run(["model", "info", str(path)], names=path.name, **kw)


def _replace_once(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


@case
def osim_truncated(good: Good, folder: Path) -> Run:
    text = good.osim_text[: len(good.osim_text) // 2]
    return _model(text, folder, "truncated.osim", says="XML")


@case
def osim_binary(good: Good, folder: Path) -> Run:
    return _model(good.osim_text.replace("<", "\x00", 5), folder, "nul.osim", says="XML")


@case
def osim_unsupported_joint(good: Good, folder: Path) -> Run:
    text = good.osim_text
    start = text.index('<CustomJoint name="mtp_r">')
    end = text.index("</CustomJoint>", start) + len("</CustomJoint>")
    block = text[start:end].replace("CustomJoint", "EllipsoidJoint")
    return _model(text[:start] + block + text[end:], folder, "joint.osim", says="EllipsoidJoint")


@case
def osim_path_point_on_unknown_body(good: Good, folder: Path) -> Run:
    text = _replace_once(
        good.osim_text,
        "<socket_parent_frame>/bodyset/pelvis</socket_parent_frame>",
        "<socket_parent_frame>/bodyset/pelvis_2</socket_parent_frame>",
    )
    return _model(text, folder, "path_point.osim", says="pelvis_2")


@case
def osim_circular_body_tree(good: Good, folder: Path) -> Run:
    """The pelvis hangs from the right femur, which hangs from the pelvis."""
    text = good.osim_text
    start = text.index('<CustomJoint name="ground_pelvis">')
    end = text.index("</CustomJoint>", start)
    block = text[start:end]
    parent = block.index('<PhysicalOffsetFrame name="ground_offset">')
    socket = block.index("<socket_parent>", parent)
    close = block.index("</socket_parent>", socket)
    block = block[:socket] + "<socket_parent>/bodyset/femur_r" + block[close:]
    return _model(text[:start] + block + text[end:], folder, "loop.osim", says="ground")


@case
def osim_zero_optimal_fiber_length(good: Good, folder: Path) -> Run:
    text = good.osim_text
    start = text.index("<optimal_fiber_length>")
    end = text.index("</optimal_fiber_length>", start)
    text = text[:start] + "<optimal_fiber_length>0" + text[end:]
    return _model(text, folder, "fiber.osim", says="optimal_fiber_length")


@case
def osim_negative_mass(good: Good, folder: Path) -> Run:
    text = good.osim_text
    start = text.index("<mass>")
    end = text.index("</mass>", start)
    return _model(text[:start] + "<mass>-11.777" + text[end:], folder, "mass.osim", says="mass")


@case
def osim_not_a_model(good: Good, folder: Path) -> Run:
    path = _write(folder / "setup.osim", '<?xml version="1.0"?>\n<ScaleTool name="x"/>\n')
    out = folder / "ik.mot"
    argv = ["ik", "--model", str(path), "--markers", str(good.trc), "--out", str(out)]
    return Run(argv, names=path.name, says="not an OpenSim model", absent=[out])


# --- EMG: histact emg -------------------------------------------------------------------------


def _analog(folder: Path, name: str, data: np.ndarray, time=None) -> Path:
    time = np.arange(data.shape[0]) / EMG_RATE if time is None else time
    table = TimeSeriesTable(time, EMG_CHANNELS, data, "analog")
    write_sto(folder / name, table, version=3)
    return folder / name


def _emg(paths: list[Path], folder: Path, *options: str, **kw) -> Run:
    out = folder / "emg"
    argv = ["emg", *map(str, paths), "--out", str(out), *options]
    kw.setdefault("absent", [out] if kw.get("code", 2) == 2 else [])
    return Run(argv, **kw)


def _raw_emg(good: Good) -> np.ndarray:
    from histact.io.sto import read_sto

    return read_sto(good.analog).data.copy()


@case
def emg_channel_missing_from_the_recording(good: Good, folder: Path) -> Run:
    return _emg([good.analog], folder, "--channels", "R_TibAnt", "R_RecFem",
                names=good.analog.name, says="R_RecFem")  # fmt: skip


@case
def emg_map_to_a_muscle_the_model_lacks(good: Good, folder: Path) -> Run:
    from histact.resources import DEFAULT_MUSCLE_MAP

    text = DEFAULT_MUSCLE_MAP.read_text(encoding="utf-8").replace('"soleus_r"', '"soleus_x"')
    map_path = _write(folder / "map.toml", text)
    out = folder / "so"
    argv = ["so", "--model", "default", "--coordinates", str(good.mot), "--emg",
            str(folder / "emg.sto"), "--muscle-map", str(map_path), "--out", str(out)]  # fmt: skip
    raw = _raw_emg(good)
    table = TimeSeriesTable(np.arange(raw.shape[0]) / EMG_RATE, EMG_CHANNELS, np.abs(raw) * 500)
    write_sto(folder / "emg.sto", table)
    return Run(argv, names=map_path.name, says="soleus_x", absent=[out])


@case
def emg_map_not_toml(good: Good, folder: Path) -> Run:
    map_path = _write(folder / "map.toml", "[paper]\nSol_r = soleus_r\n")
    return _emg([good.analog], folder, "--muscle-map", str(map_path), names=map_path.name,
                says="TOML")  # fmt: skip


@case
def emg_flat_channel(good: Good, folder: Path) -> Run:
    """Accepted: the flat channel is reported and left out; the others are normalized."""
    raw = _raw_emg(good)
    raw[:, EMG_CHANNELS.index("L_Sol")] = 0.0021
    return _emg([_analog(folder, "flat.sto", raw)], folder, code=0, warns="L_Sol")


@case
def emg_saturated_channel(good: Good, folder: Path) -> Run:
    """Accepted: the clipped (saturated) channel is reported and left out."""
    raw = _raw_emg(good)
    column = EMG_CHANNELS.index("R_MedGas")
    rail = 0.4 * np.abs(raw[:, column]).max()
    raw[:, column] = np.clip(raw[:, column], -rail, rail)
    return _emg([_analog(folder, "clipped.sto", raw)], folder, code=0, warns="R_MedGas")


@case
def emg_every_channel_flat(good: Good, folder: Path) -> Run:
    raw = np.full_like(_raw_emg(good), 0.001)
    path = _analog(folder, "dead.sto", raw)
    return _emg([path], folder, names="", says="flat")


@case
def emg_uneven_sampling(good: Good, folder: Path) -> Run:
    raw = _raw_emg(good)
    time = np.arange(raw.shape[0]) / EMG_RATE
    time[500:] += 0.0004  # a dropped-and-resumed recording: one step of 1.4 ms
    path = _analog(folder, "uneven.sto", raw, time)
    return _emg([path], folder, names=path.name, says="constant rate")


@case
def emg_rate_too_low_for_the_cutoff(good: Good, folder: Path) -> Run:
    raw = _raw_emg(good)[::200]  # 5 Hz
    path = _analog(folder, "slow.sto", raw, np.arange(raw.shape[0]) / 5.0)
    return _emg([path], folder, names=path.name, says="Nyquist")


# --- study config: histact study --------------------------------------------------------------


def _study(config: Path, folder: Path, **kw) -> Run:
    out = folder / "study"
    return Run(["study", str(config), "--out", str(out)], absent=[out], **kw)


@case
def config_unknown_key(good: Good, folder: Path) -> Run:
    text = good.text("config").replace("n = 1", "n = 1\nseeed = 4")
    path = _write(folder / "typo.toml", text)
    return _study(path, folder, names=path.name, says="seeed")


@case
def config_unknown_section(good: Good, folder: Path) -> Run:
    path = _write(folder / "section.toml", good.text("config") + "[inverse_kinematics]\nx = 1\n")
    return _study(path, folder, names=path.name, says="inverse_kinematics")


@case
def config_wrong_type(good: Good, folder: Path) -> Run:
    path = _write(folder / "type.toml", good.text("config").replace("n = 1", 'n = "seven"'))
    return _study(path, folder, names="subjects.n", says="seven")


@case
def config_not_toml(good: Good, folder: Path) -> Run:
    path = _write(folder / "broken.toml", good.text("config").replace("n = 1", "n = "))
    return _study(path, folder, names=path.name, says="TOML")


@case
def config_missing_subject_folder(good: Good, folder: Path) -> Run:
    text = good.text("config").replace(
        'source = "synthetic"', f'source = "folder"\nfolder = "{folder / "session"}"'
    )
    path = _write(folder / "folder.toml", text)
    return _study(path, folder, names="session", says="no such folder")


@case
def config_bad_value_in_a_stage(good: Good, folder: Path) -> Run:
    path = _write(folder / "cutoff.toml", good.text("config") + "[emg]\ncutoff_hz = -3.0\n")
    return _study(path, folder, names="emg.cutoff_hz", says="-3")


# --- outputs: not writable, under a file, disk full -------------------------------------------


def _locked(folder: Path):
    """The folder made unwritable: by its mode where that binds (not root), else by refusing,
    as the kernel would, every file or folder made inside it."""
    folder.mkdir()
    folder.chmod(0o500)
    if os.geteuid() != 0:
        return None
    real_open, real_mkdir = os.open, os.mkdir

    def inside(path) -> bool:
        return Path(os.fspath(path)).resolve().is_relative_to(folder.resolve())

    def refuse_open(path, flags, *args, **kwargs):
        if flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and inside(path):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(path))
        return real_open(path, flags, *args, **kwargs)

    def refuse_mkdir(path, *args, **kwargs):
        if inside(path):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fspath(path))
        return real_mkdir(path, *args, **kwargs)

    def patch(monkeypatch) -> None:
        monkeypatch.setattr(os, "open", refuse_open)
        monkeypatch.setattr(os, "mkdir", refuse_mkdir)

    return patch


@case
def out_folder_not_writable(good: Good, folder: Path) -> Run:
    locked = folder / "locked"
    patch = _locked(locked)
    out = locked / "trial"
    return Run(["import", str(good.c3d), "--out", str(out)], names="locked",
               says="ermission denied", absent=[out], patch=patch)  # fmt: skip


@case
def out_file_in_a_folder_not_writable(good: Good, folder: Path) -> Run:
    locked = folder / "locked"
    patch = _locked(locked)
    out = locked / "id.sto"
    argv = ["id", "--model", "default", "--coordinates", str(good.mot), "--out", str(out)]
    return Run(argv, names="locked", says="ermission denied", absent=[out], patch=patch)


@case
def out_folder_under_a_file(good: Good, folder: Path) -> Run:
    blocker = _write(folder / "notes.txt", "not a folder\n")
    out = blocker / "trial"
    return Run(["import", str(good.c3d), "--out", str(out)], names="notes.txt",
               says="not a directory", kept=[blocker])  # fmt: skip


@case
def out_file_under_a_file(good: Good, folder: Path) -> Run:
    blocker = _write(folder / "notes.txt", "not a folder\n")
    out = blocker / "sub" / "id.sto"
    argv = ["id", "--model", "default", "--coordinates", str(good.mot), "--out", str(out)]
    return Run(argv, names="notes.txt", says="not a directory", kept=[blocker])


@case
def out_folder_is_a_file(good: Good, folder: Path) -> Run:
    blocker = _write(folder / "trial", "a file where the trial folder goes\n")
    return Run(["import", str(good.c3d), "--out", str(blocker)], names="trial",
               says="not a directory", kept=[blocker])  # fmt: skip


def _disk_full(folder: Path, after_bytes: int = 4096):
    """Writes under ``folder`` fail with ENOSPC once ``after_bytes`` are written (the disk is
    full): every file histact writes goes through ``open``/``io.open``."""
    import builtins
    import io

    real_open = io.open
    written = {"bytes": 0}

    class Full:
        def __init__(self, handle):
            self._handle = handle

        def write(self, data):
            written["bytes"] += len(data)
            if written["bytes"] > after_bytes:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return self._handle.write(data)

        def __getattr__(self, name):
            return getattr(self._handle, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._handle.close()
            return False

    def full_open(file, mode="r", *args, **kwargs):
        handle = real_open(file, mode, *args, **kwargs)
        writing = any(c in mode for c in "wax+")
        if writing and isinstance(file, str | os.PathLike):
            if Path(os.fspath(file)).resolve().is_relative_to(folder.resolve()):
                return Full(handle)
        return handle

    def patch(monkeypatch) -> None:
        monkeypatch.setattr(io, "open", full_open)
        monkeypatch.setattr(builtins, "open", full_open)

    return patch


@case
def disk_full_during_import(good: Good, folder: Path) -> Run:
    disk = folder / "disk"
    disk.mkdir()
    out = disk / "trial"
    return Run(["import", str(good.c3d), "--out", str(out)], names="trial",
               says="No space left on device", absent=[out], patch=_disk_full(disk))  # fmt: skip


@case
def disk_full_during_inverse_dynamics(good: Good, folder: Path) -> Run:
    disk = folder / "disk"
    disk.mkdir()
    out = disk / "id.sto"
    argv = ["id", "--model", "default", "--coordinates", str(good.mot), "--out", str(out)]
    return Run(argv, names="id.sto", says="No space left on device", absent=[out],
               patch=_disk_full(disk))  # fmt: skip


@case
def disk_full_keeps_the_previous_results(good: Good, folder: Path) -> Run:
    """A second import into a finished trial folder fails half-way: the first one's files stay."""
    from histact.cli import main

    disk = folder / "disk"
    out = disk / "trial"
    assert main(["-q", "import", str(good.c3d), "--out", str(out)]) == 0
    kept = sorted(out.iterdir())
    return Run(["import", str(good.c3d), "--out", str(out)], names="trial",
               says="No space left on device", kept=kept, patch=_disk_full(disk))  # fmt: skip
