"""Read C3D files (markers, analog channels, force plates) with ezc3d, as OpenSim 4 does.

:func:`read_c3d` follows OpenSim 4's ``C3DFileAdapter`` (opensim-core
``OpenSim/Common/C3DFileAdapter.cpp``), which is itself built on ezc3d:

- markers: every POINT that is not listed in POINT:ANGLES/FORCES/MOMENTS/POWERS/SCALARS; a point
  whose residual is negative (the C3D mark of an invalid sample) is NaN; time is
  ``frame / POINT:RATE`` from 0 and TRC frame numbers start at 1;
- analog: every channel, scaled by ezc3d (``(raw - OFFSET) · SCALE · GEN_SCALE``) but otherwise
  raw (no filtering, no unit change), at the analog rate, time ``sample / analog rate`` from 0;
  the ANALOG:UNITS of each channel are kept beside the table;
- force plates: ``ezc3d.Modules::ForcePlatforms`` (types 2 and 4) at the analog rate, as
  C3DFileAdapter's ``forces`` table. ezc3d returns, in the lab frame,

  * ``force``: the ground reaction force (the force the plate exerts on the subject);
  * ``moment``: the moment of that force about the plate's *centre*, the mean of its four
    CORNERS (on the plate surface): the point C3DFileAdapter writes as ``p`` for
    ``ForceLocation::OriginOfForcePlate`` (there its ``m`` is this moment);
  * ``center_of_pressure``: ``(-My/Fz, Mx/Fz, 0)`` in plate axes, about the centre, in the lab;
  * ``Tz``: the free moment, the moment about the centre of pressure, along the plate normal
    (C3DFileAdapter's ``m`` for ``ForceLocation::CenterOfPressure``).

  The wrench identity ``moment = free_moment + (centre_of_pressure - centre) × force`` holds to
  rounding. ezc3d divides by Fz, so an unloaded plate gives a centre of pressure metres away or
  infinite: here, while the plate's vertical (upward-normal) force is at or below
  ``unloaded_below_newtons`` (default :data:`UNLOADED_BELOW_NEWTONS`, 20 N), the centre of
  pressure and the free moment are set to zero. The force and the moment are kept as measured
  (they are what OpenSim writes; a plate's offset noise stays visible).

Everything is converted to SI (m, N, N·m) from POINT:UNITS and FORCE_PLATFORM:UNITS, except the
analog table, which stays in the file's units. ``frame="model"`` rotates every position and
vector by a :class:`histact.frames.LabToModel` (default ``"vicon"``); ``frame="lab"`` keeps the
lab frame (what OpenSim's reference files hold).

ezc3d accepts a file cut short in its data section and silently returns the frames it found;
:func:`read_c3d` checks the file size and frame count against the header and parameters first.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histact.errors import HistactError
from histact.frames import DEFAULT_ROTATION, LAB, LabToModel, get_rotation
from histact.tables import MarkerTable, TimeSeriesTable

#: Default threshold (N): a plate whose vertical force is at or below it is unloaded.
UNLOADED_BELOW_NEWTONS = 20.0

#: Plate types read (C3D FORCE_PLATFORM:TYPE); 4 only with FORCE_PLATFORM:CAL_MATRIX.
SUPPORTED_PLATE_TYPES = (2, 4)

_C3D_BLOCK_BYTES = 512
_C3D_PARAMETER_KEY = 0x50  # byte 2 of every C3D file

# Length units C3D files use for POINT:UNITS, in metres.
_LENGTH_TO_METRES = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0}
_FORCE_TO_NEWTONS = {"n": 1.0, "kn": 1e3}
# Points that are model outputs, not markers (OpenSim's C3DFileAdapter leaves these out).
_NON_MARKER_POINT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS")


@dataclass(frozen=True)
class ForcePlate:
    """One force plate's wrench over the trial, at the analog rate, in the trial's frame.

    Arrays are frames × 3 (SI). ``moment`` is about ``centre`` (the mean of the corners, on the
    surface; OpenSim's "origin of force plate" point); ``free_moment`` is about
    ``centre_of_pressure``. Both are zero-filled where ``loaded`` is False (see the module
    docstring). ``origin`` is FORCE_PLATFORM:ORIGIN in the plate's own axes (metres, z ≤ 0 as
    ezc3d uses it): the sensor origin relative to the surface centre, not rotated.
    """

    number: int
    type: int
    channels: tuple[str, ...]
    corners: np.ndarray = field(repr=False)
    centre: np.ndarray = field(repr=False)
    origin: np.ndarray = field(repr=False)
    calibration_matrix: np.ndarray | None = field(repr=False)
    force: np.ndarray = field(repr=False)
    moment: np.ndarray = field(repr=False)
    centre_of_pressure: np.ndarray = field(repr=False)
    free_moment: np.ndarray = field(repr=False)
    loaded: np.ndarray = field(repr=False)
    source_units: dict[str, str] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The plate's description (no per-frame data), for trial.json."""
        return {
            "number": self.number,
            "type": self.type,
            "channels": list(self.channels),
            "corners_m": self.corners.tolist(),
            "centre_m": self.centre.tolist(),
            "origin_in_plate_axes_m": self.origin.tolist(),
            "calibration_matrix": None
            if self.calibration_matrix is None
            else self.calibration_matrix.tolist(),
            "source_units": dict(self.source_units),
            "loaded_fraction": float(np.mean(self.loaded)) if self.loaded.size else 0.0,
        }


@dataclass(frozen=True)
class C3DTrial:
    """Everything :func:`read_c3d` reads from one C3D file."""

    source: Path
    frame: str
    rotation: LabToModel
    markers: MarkerTable
    analog: TimeSeriesTable
    analog_units: tuple[str, ...]
    plates: tuple[ForcePlate, ...]
    point_rate: float
    analog_rate: float
    first_frame: int
    marker_units_in_file: str
    non_marker_points: tuple[str, ...]
    unloaded_below_newtons: float
    warnings: tuple[str, ...] = ()

    @property
    def plate_time(self) -> np.ndarray:
        """Times of the plate samples (the analog clock)."""
        return self.analog.time

    def parameters(self) -> dict[str, Any]:
        """The reading parameters, for the record."""
        return {
            "frame": self.frame,
            "rotation": self.rotation.name,
            "unloaded_below_newtons": self.unloaded_below_newtons,
        }


def read_c3d(
    path: str | os.PathLike[str],
    *,
    frame: str = "model",
    rotation: str | LabToModel = DEFAULT_ROTATION,
    unloaded_below_newtons: float = UNLOADED_BELOW_NEWTONS,
) -> C3DTrial:
    """Read a C3D file's markers, analog channels and force plates (see the module docstring).

    ``frame`` is ``"model"`` (rotate by ``rotation``, a name from :mod:`histact.frames` or a
    :class:`LabToModel`) or ``"lab"`` (identity). ``unloaded_below_newtons`` (N, ≥ 0) is the
    vertical force at or below which a plate counts as unloaded (centre of pressure and free
    moment zero). Raises :class:`HistactError` naming the file for anything that is not a
    complete, readable C3D file, and naming the plate for a plate type it cannot read.
    """
    source = Path(path)
    if frame not in ("model", "lab"):
        raise HistactError(source, f"frame must be 'model' or 'lab', not {frame!r}")
    if not (np.isfinite(unloaded_below_newtons) and unloaded_below_newtons >= 0):
        raise HistactError(source, "unloaded_below_newtons must be a finite number ≥ 0")
    used_rotation = get_rotation(rotation) if frame == "model" else LAB

    _check_c3d_signature(source)
    c3d = _open_ezc3d(source, extract_forceplat_data=False)
    parameters = c3d["parameters"]
    notes: list[str] = []
    point_rate, analog_rate, subframes = _rates(source, c3d)
    _check_complete(source, c3d, subframes)

    marker_units = _string_values(parameters, "POINT", "UNITS")
    if marker_units and marker_units[0].strip():
        marker_unit = marker_units[0].strip()
    else:
        marker_unit = "m"  # ezc3d's own assumption for plates; say so
        notes.append("POINT:UNITS is missing; positions are taken to be in metres (as ezc3d does)")
    _length_factor(source, marker_unit, "POINT:UNITS")  # known unit, or a clear error

    markers, non_markers = _markers(c3d, point_rate, marker_unit, used_rotation)
    analog, analog_units = _analog(c3d, analog_rate)

    plate_numbers = _supported_plates(source, parameters)
    plates: tuple[ForcePlate, ...] = ()
    if plate_numbers:
        with_plates = _open_ezc3d(source, extract_forceplat_data=True)
        plates = tuple(
            _plate(
                source,
                parameters,
                with_plates["data"]["platform"][index],
                index,
                analog_units,
                used_rotation,
                unloaded_below_newtons,
            )
            for index in plate_numbers
        )
    return C3DTrial(
        source=source,
        frame=frame,
        rotation=used_rotation,
        markers=markers,
        analog=analog,
        analog_units=analog_units,
        plates=plates,
        point_rate=point_rate,
        analog_rate=analog_rate,
        first_frame=int(c3d["header"]["points"]["first_frame"]) + 1,
        marker_units_in_file=marker_unit,
        non_marker_points=non_markers,
        unloaded_below_newtons=float(unloaded_below_newtons),
        warnings=tuple(notes),
    )


# --- file checks ---------------------------------------------------------------------------


def _check_c3d_signature(source: Path) -> None:
    if not source.exists():
        raise HistactError(source, "no such file")
    if not source.is_file():
        raise HistactError(source, "is not a file")
    size = source.stat().st_size
    if size == 0:
        raise HistactError(source, "is empty, not a C3D file")
    with open(source, "rb") as handle:
        head = handle.read(_C3D_BLOCK_BYTES)
    if len(head) < 2 or head[1] != _C3D_PARAMETER_KEY:
        raise HistactError(
            source, "is not a C3D file (its second byte is not the C3D parameter key 0x50)"
        )
    if size < 2 * _C3D_BLOCK_BYTES:
        raise HistactError(
            source, f"is truncated: {size} bytes, shorter than a C3D header and parameter block"
        )


def _open_ezc3d(source: Path, *, extract_forceplat_data: bool):
    import ezc3d  # local: the C++ extension is only loaded when a C3D is read

    try:
        return ezc3d.c3d(str(source), extract_forceplat_data=extract_forceplat_data)
    except Exception as error:  # ezc3d turns its C++ exceptions into OSError/RuntimeError/...
        message = str(error).replace(": iostream error", "").strip() or type(error).__name__
        what = "force plates cannot be read" if extract_forceplat_data else "cannot be read"
        raise HistactError(source, f"{what} as C3D (ezc3d: {message})") from error


def _rates(source: Path, c3d) -> tuple[float, float, int]:
    header = c3d["header"]
    point_rate = float(header["points"]["frame_rate"])
    analog_rate = float(header["analogs"]["frame_rate"])
    n_channels = int(header["analogs"]["size"])
    if not (np.isfinite(point_rate) and point_rate > 0):
        raise HistactError(source, f"has no valid point rate ({point_rate})")
    subframes = 0
    if n_channels > 0:
        ratio = analog_rate / point_rate
        subframes = round(ratio)
        if subframes < 1 or abs(ratio - subframes) > 1e-6 * ratio:
            raise HistactError(
                source,
                f"analog rate {analog_rate} Hz is not a whole multiple of the point rate "
                f"{point_rate} Hz",
            )
    return point_rate, analog_rate, subframes


def _raw_header(source: Path) -> dict[str, int]:
    """The header words ezc3d rewrites when a file is short (it trims them to what it read)."""
    with open(source, "rb") as handle:
        header = handle.read(_C3D_BLOCK_BYTES)
        handle.seek((header[0] - 1) * _C3D_BLOCK_BYTES + 3)
        processor = handle.read(1)
    # Processor type 84 (Intel) and 85 (DEC) store integers little-endian, 86 (MIPS) big-endian.
    order = ">" if processor == b"\x56" else "<"
    words = struct.unpack(f"{order}12H", header[:24])
    return {
        "points": words[1],
        "analog_values_per_frame": words[2],
        "first_frame": words[3],
        "last_frame": words[4],
        "data_start": words[8],
    }


def _check_complete(source: Path, c3d, subframes: int) -> None:
    """Fail if the data section is shorter than the file's own header promises.

    ezc3d reads a short file without complaint, and rewrites its in-memory header and
    POINT:FRAMES to the frames it found, so the promise is read from the raw header words.
    """
    raw = _raw_header(source)
    parameters = c3d["parameters"]
    first, last = raw["first_frame"], raw["last_frame"]
    if last == 0xFFFF:  # more than 65535 frames: TRIAL:ACTUAL_*_FIELD hold (low, high) words
        start = _number_values(parameters, "TRIAL", "ACTUAL_START_FIELD").astype(int)
        end = _number_values(parameters, "TRIAL", "ACTUAL_END_FIELD").astype(int)
        if start.size == 2 and end.size == 2:
            first = int(start[0]) + 65536 * int(start[1])
            last = int(end[0]) + 65536 * int(end[1])
    expected_frames = max(last - first + 1, 0)
    n_points = int(c3d["header"]["points"]["size"])
    n_channels = int(c3d["header"]["analogs"]["size"])
    if n_points > 0:
        frames_read = c3d["data"]["points"].shape[2]
    elif n_channels > 0:
        frames_read = c3d["data"]["analogs"].shape[2] // max(subframes, 1)
    else:
        frames_read = expected_frames
    if frames_read < expected_frames:
        raise HistactError(
            source,
            f"is truncated: its header promises {expected_frames} frames, "
            f"the data section holds {frames_read}",
        )
    scale = _number_values(parameters, "POINT", "SCALE")
    bytes_per_value = 4 if scale.size and scale[0] < 0 else 2
    values_per_frame = 4 * raw["points"] + raw["analog_values_per_frame"]
    expected_bytes = (raw["data_start"] - 1) * _C3D_BLOCK_BYTES + (
        expected_frames * values_per_frame * bytes_per_value
    )
    size = source.stat().st_size
    if size < expected_bytes:
        raise HistactError(
            source,
            f"is truncated: {size} bytes, but its {expected_frames} frames need "
            f"{expected_bytes} bytes",
        )


# --- parameters ----------------------------------------------------------------------------


def _parameter(parameters, group: str, name: str):
    if group not in parameters or name not in parameters[group]:
        return None
    return parameters[group][name]["value"]


def _string_values(parameters, group: str, name: str) -> list[str]:
    value = _parameter(parameters, group, name)
    if value is None:
        return []
    return [str(item).strip() for item in np.ravel(np.asarray(value, dtype=object))]


def _number_values(parameters, group: str, name: str) -> np.ndarray:
    value = _parameter(parameters, group, name)
    if value is None:
        return np.zeros(0)
    return np.asarray(value, dtype=float)


def _labels(parameters, group: str, count: int) -> list[str]:
    """LABELS, then LABELS2, LABELS3, ... (C3D's way past 255 labels), cut to ``count``."""
    labels = _string_values(parameters, group, "LABELS")
    extra = 2
    while len(labels) < count and _parameter(parameters, group, f"LABELS{extra}") is not None:
        labels += _string_values(parameters, group, f"LABELS{extra}")
        extra += 1
    labels = labels[:count]
    # A file with fewer labels than points: name the rest as OpenSim's ezc3d would (by index).
    labels += [f"{group.lower()}_{index + 1}" for index in range(len(labels), count)]
    return labels


def _length_factor(source: Path, unit: str, where: str) -> float:
    try:
        return _LENGTH_TO_METRES[unit.strip().lower()]
    except KeyError:
        known = ", ".join(_LENGTH_TO_METRES)
        raise HistactError(source, f"{where} is {unit!r}; histact reads {known}") from None


# --- markers and analog --------------------------------------------------------------------


def _markers(
    c3d, point_rate: float, unit: str, rotation: LabToModel
) -> tuple[MarkerTable, tuple[str, ...]]:
    metres_per_unit = _LENGTH_TO_METRES[unit.lower()]
    parameters = c3d["parameters"]
    points = c3d["data"]["points"]  # 4 × points × frames (x, y, z, 1)
    residuals = c3d["data"]["meta_points"]["residuals"]  # 1 × points × frames
    n_points = points.shape[1]
    labels = _labels(parameters, "POINT", n_points)
    non_marker_labels = set()
    for group in _NON_MARKER_POINT_GROUPS:
        non_marker_labels.update(_string_values(parameters, "POINT", group))
    keep = [index for index, label in enumerate(labels) if label not in non_marker_labels]
    left_out = tuple(label for label in labels if label in non_marker_labels)

    n_frames = points.shape[2]
    positions = np.transpose(points[:3][:, keep, :], (2, 1, 0)) * metres_per_unit
    if residuals.size:
        invalid = np.transpose(residuals[0][keep, :]) < 0  # frames × markers
        positions[invalid] = np.nan
    positions = rotation.apply(positions)
    table = MarkerTable(
        time=np.arange(n_frames) / point_rate,
        frame_numbers=np.arange(1, n_frames + 1),
        labels=tuple(labels[index] for index in keep),
        positions=positions,
        rate=point_rate,
        source_units=unit,
    )
    return table, left_out


def _analog(c3d, analog_rate: float) -> tuple[TimeSeriesTable, tuple[str, ...]]:
    parameters = c3d["parameters"]
    analogs = c3d["data"]["analogs"]  # 1 × channels × samples
    n_channels = analogs.shape[1] if analogs.ndim == 3 else 0
    labels = tuple(_labels(parameters, "ANALOG", n_channels))
    units = _string_values(parameters, "ANALOG", "UNITS")
    units = tuple((units + [""] * n_channels)[:n_channels])
    data = np.ascontiguousarray(analogs[0].T) if n_channels else np.zeros((0, 0))
    n_samples = data.shape[0]
    rate = analog_rate if n_channels else 0.0
    time = np.arange(n_samples) / rate if n_samples else np.zeros(0)
    table = TimeSeriesTable(time=time, labels=labels, data=data, name="analog")
    return table, units


# --- force plates --------------------------------------------------------------------------


def _supported_plates(source: Path, parameters) -> list[int]:
    """Indices of the plates to read; a clear error for any plate of another type."""
    used = _number_values(parameters, "FORCE_PLATFORM", "USED")
    n_plates = int(used[0]) if used.size else 0
    if n_plates == 0:
        return []
    types = _number_values(parameters, "FORCE_PLATFORM", "TYPE").astype(int).ravel()
    if types.size < n_plates:
        raise HistactError(
            source, f"FORCE_PLATFORM:USED is {n_plates} but FORCE_PLATFORM:TYPE lists {types.size}"
        )
    calibration = _parameter(parameters, "FORCE_PLATFORM", "CAL_MATRIX")
    calibration = np.zeros(0) if calibration is None else np.asarray(calibration, dtype=float)
    for index in range(n_plates):
        plate_type = int(types[index])
        if plate_type not in SUPPORTED_PLATE_TYPES:
            raise HistactError(
                source,
                f"force plate {index + 1} is of type {plate_type}; histact reads types 2 and 4 "
                "(type 4 with FORCE_PLATFORM:CAL_MATRIX)",
            )
        if plate_type == 4 and not (
            calibration.ndim == 3
            and calibration.shape[:2] == (6, 6)
            and calibration.shape[2] > index
        ):
            raise HistactError(
                source,
                f"force plate {index + 1} is of type 4 but FORCE_PLATFORM:CAL_MATRIX has no "
                "6 × 6 matrix for it",
            )
    return list(range(n_plates))


def _unit_key(unit: str) -> str:
    return "".join(ch for ch in unit.lower() if ch not in " .·*")


def _plate(
    source: Path,
    parameters,
    platform,
    index: int,
    analog_units: tuple[str, ...],
    rotation: LabToModel,
    unloaded_below_newtons: float,
) -> ForcePlate:
    number = index + 1
    position_unit = str(platform["unit_position"])
    force_unit = str(platform["unit_force"])
    metres = _length_factor(source, position_unit, f"force plate {number} position unit")
    try:
        newtons = _FORCE_TO_NEWTONS[_unit_key(force_unit)]
    except KeyError:
        raise HistactError(
            source, f"force plate {number}: FORCE_PLATFORM:UNITS is {force_unit!r}, not N"
        ) from None

    channel_numbers = _number_values(parameters, "FORCE_PLATFORM", "CHANNEL").astype(int)
    channel_numbers = channel_numbers.reshape(channel_numbers.shape[0], -1)[:6, index]
    analog_labels = _labels(parameters, "ANALOG", len(analog_units))
    channels = tuple(
        analog_labels[n - 1] if 0 < n <= len(analog_labels) else f"channel {n}"
        for n in channel_numbers
    )
    # ezc3d takes moments to be in (force unit)·(POINT unit); refuse files that say otherwise.
    expected_moment = _unit_key(force_unit + position_unit)
    for offset, n in enumerate(channel_numbers[3:6], start=3):
        unit = analog_units[n - 1] if 0 < n <= len(analog_units) else ""
        if unit and _unit_key(unit) != expected_moment:
            raise HistactError(
                source,
                f"force plate {number}: moment channel {channels[offset]!r} is in {unit!r}, but "
                f"positions are in {position_unit!r}: the units do not match",
            )

    # ezc3d arrays are 3 × samples in the lab frame.
    force = platform["force"].T * newtons
    moment = platform["moment"].T * newtons * metres
    centre_of_pressure = platform["center_of_pressure"].T * metres
    free_moment = platform["Tz"].T * newtons * metres
    corners = platform["corners"].T * metres  # 4 × 3
    centre = corners.mean(axis=0)

    # Upward plate normal: C3D plate axes have z into the plate; ezc3d builds them from the
    # corners as x = c0 - c1, y = c0 - c3, z = x × y.
    down = np.cross(corners[0] - corners[1], corners[0] - corners[3])
    up = -down / np.linalg.norm(down)
    vertical = force @ up
    loaded = vertical > unloaded_below_newtons
    unknown = np.isnan(vertical)
    fill = np.where(unknown, np.nan, 0.0)[:, None]
    centre_of_pressure = np.where(loaded[:, None], centre_of_pressure, fill)
    free_moment = np.where(loaded[:, None], free_moment, fill)

    plate_type = int(_number_values(parameters, "FORCE_PLATFORM", "TYPE").ravel()[index])
    calibration = None
    if plate_type == 4:
        calibration = np.asarray(platform["cal_matrix"], dtype=float)
    return ForcePlate(
        number=number,
        type=plate_type,
        channels=channels,
        corners=rotation.apply(corners),
        centre=rotation.apply(centre),
        origin=np.asarray(platform["origin"], dtype=float) * metres,
        calibration_matrix=calibration,
        force=rotation.apply(force),
        moment=rotation.apply(moment),
        centre_of_pressure=rotation.apply(centre_of_pressure),
        free_moment=rotation.apply(free_moment),
        loaded=loaded,
        source_units={"position": position_unit, "force": force_unit},
    )


# --- OpenSim's ground-reaction layout ------------------------------------------------------


def plate_wrench_table(trial: C3DTrial, *, name: str = "grf") -> TimeSeriesTable:
    """The plates as OpenSim's ground-reaction .mot columns, at the analog rate (SI).

    Per plate ``n`` (1, 2, ...): ``n_ground_force_v{x,y,z}`` the force (N), ``n_ground_force_p
    {x,y,z}`` the centre of pressure (m) and ``n_ground_torque_{x,y,z}`` the free moment (N·m):
    the point-at-CoP form ``C3DFileAdapter`` gives with ``ForceLocation::CenterOfPressure`` and
    that an ExternalForce with ``point_identifier``/``torque_identifier`` applies. While a plate
    is unloaded its point and torque are zero (see :func:`read_c3d`).
    """
    labels: list[str] = []
    blocks: list[np.ndarray] = []
    for plate in trial.plates:
        prefix = f"{plate.number}_ground_"
        labels += [f"{prefix}force_v{axis}" for axis in "xyz"]
        labels += [f"{prefix}force_p{axis}" for axis in "xyz"]
        labels += [f"{prefix}torque_{axis}" for axis in "xyz"]
        blocks += [plate.force, plate.centre_of_pressure, plate.free_moment]
    time = trial.plate_time
    data = np.hstack(blocks) if blocks else np.zeros((len(time), 0))
    return TimeSeriesTable(time=time, labels=tuple(labels), data=data, name=name)
