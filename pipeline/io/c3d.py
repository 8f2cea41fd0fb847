"""Read C3D files (markers, analog channels, force plates) with ezc3d, as OpenSim 4 does.

:func:`read_c3d` follows OpenSim 4's ``C3DFileAdapter`` (opensim-core
``OpenSim/Common/C3DFileAdapter.cpp``), which is itself built on ezc3d:

- markers: every POINT that is not listed in POINT:ANGLES/FORCES/MOMENTS/POWERS/SCALARS; a point
  whose residual is negative (the C3D mark of an invalid sample) is NaN; time is
  ``frame / POINT:RATE`` from 0 and TRC frame numbers start at 1;
- analog: every channel, scaled by ezc3d (``(raw - OFFSET) · SCALE · GEN_SCALE``) but otherwise
  raw (no filtering, no unit change), at the analog rate, time ``sample / analog rate`` from 0;
  the ANALOG:UNITS of each channel are kept beside the table;
- force plates: ``ezc3d.Modules::ForcePlatforms`` (types 1, 2, 3 and 4) at the analog rate,
  as C3DFileAdapter's ``forces`` table. A type-4 plate's channels may be in any unit (Vicon
  records volts): FORCE_PLATFORM:CAL_MATRIX turns them into N and N·(POINT:UNITS); the
  channels of types 1–3 must be forces, moments and lengths, in any unit ANALOG:UNITS names
  (N, kN, lbf; N·mm, N·m; mm, m), converted to SI (see :func:`_plate`); a type 1–3 plate in
  volts is an error that says it needs a calibration matrix. ezc3d returns, in the lab frame,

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

import dataclasses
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
SUPPORTED_PLATE_TYPES = (1, 2, 3, 4)

_C3D_BLOCK_BYTES = 512
_C3D_PARAMETER_KEY = 0x50  # byte 2 of every C3D file

# Length units C3D files use for POINT:UNITS, in metres.
_LENGTH_TO_METRES = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0}
_FORCE_TO_NEWTONS = {"n": 1.0, "kn": 1e3, "lbf": 4.4482216152605}
# Channel units that are voltages: only a calibration matrix (type 4) turns them into forces.
_VOLTAGE_UNITS = ("v", "mv", "uv", "µv", "μv", "volt", "volts")
# Points that are model outputs, not markers (OpenSim's C3DFileAdapter leaves these out).
_NON_MARKER_POINT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS")
# Vicon's group of subject measurements (Bodymass in kg, Height in mm).
_PROCESSING_GROUP = "PROCESSING"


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
    channel_units: tuple[str, ...] = ()
    offset: dict[str, Any] | None = None  # what zeroing subtracted (read_c3d offset_window)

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
            "channel_units": list(self.channel_units),
            "calibrated_by": "FORCE_PLATFORM:CAL_MATRIX"
            if self.type == 4
            else "ANALOG:SCALE (channels in force, moment and length units)",
            "loaded_fraction": float(np.mean(self.loaded)) if self.loaded.size else 0.0,
        } | ({} if self.offset is None else {"offset_zeroed": self.offset})


@dataclass(frozen=True)
class SubjectData:
    """The subject's body mass (kg) and height (m) as the C3D states them, None where absent.

    Vicon Nexus writes them as PROCESSING:Bodymass (kg) and PROCESSING:Height (mm), the
    Plug-in Gait subject measurements; a zero or negative value (Nexus's "not entered") is
    taken as absent."""

    mass_kg: float | None = None
    height_m: float | None = None

    def record(self) -> dict[str, Any]:
        """For trial.json."""
        return {
            "mass_kg": self.mass_kg,
            "height_m": self.height_m,
            "source": "C3D PROCESSING:Bodymass (kg) and PROCESSING:Height (mm)",
        }


def subject_data(parameters) -> SubjectData:
    """:class:`SubjectData` from ezc3d's parameters (group and names matched ignoring case)."""
    group = next((g for g in parameters if str(g).upper() == _PROCESSING_GROUP), None)
    if group is None:
        return SubjectData()

    def value(name: str, factor: float) -> float | None:
        key = next((k for k in parameters[group] if str(k).upper() == name), None)
        if key is None:
            return None
        try:
            numbers = np.asarray(parameters[group][key]["value"], dtype=float).ravel()
        except (TypeError, ValueError):
            return None
        if numbers.size == 0 or not np.isfinite(numbers[0]) or numbers[0] <= 0:
            return None
        return float(numbers[0]) * factor

    return SubjectData(mass_kg=value("BODYMASS", 1.0), height_m=value("HEIGHT", 1e-3))


def read_subject_data(path: str | os.PathLike[str]) -> SubjectData:
    """The body mass and height a C3D file states (:class:`SubjectData`), without reading its
    force plates; a HistactError naming the file for anything that is not a readable C3D."""
    source = Path(path)
    _check_c3d_signature(source)
    return subject_data(_open_ezc3d(source, extract_forceplat_data=False)["parameters"])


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
    subject: SubjectData = SubjectData()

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
    offset_window: tuple[float, float] | None = None,
) -> C3DTrial:
    """Read a C3D file's markers, analog channels and force plates (see the module docstring).

    ``offset_window`` (A, B) s: zero each plate's offsets: its mean force and moment over the
    window, where it must be unloaded (vertical force at most ``unloaded_below_newtons``
    throughout), are subtracted from the whole trial and the centre of pressure and free moment
    are found again from the corrected wrench (an amplifier's drift or a plate not zeroed before
    the trial). None (the default, as OpenSim): kept as measured.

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
    labels, prefix = without_subject_prefix(markers.labels)
    if prefix:
        markers = dataclasses.replace(markers, labels=labels)
        notes.append(
            f"marker labels' subject prefix {prefix!r} removed (Vicon Nexus writes "
            f"'<subject>:<marker>'; the model's markers have no prefix): {markers.labels[0]}, ..."
        )
    analog, analog_units = _analog(c3d, analog_rate)

    plate_numbers = _supported_plates(source, parameters)
    if not plate_numbers:
        notes.append(
            "no force plate (FORCE_PLATFORM:USED is 0 or absent): grf.mot holds no ground "
            "reactions, so inverse dynamics and static optimization would run without them"
        )
    plates: tuple[ForcePlate, ...] = ()
    if plate_numbers:
        platforms = _platforms(source, c3d, plate_numbers)
        plates = tuple(
            _plate(
                source,
                parameters,
                platforms[index],
                index,
                analog_units,
                used_rotation,
                unloaded_below_newtons,
                notes,
                _offset_samples(source, offset_window, analog_rate, analog),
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
        subject=subject_data(parameters),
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
    blocks = -(-size // _C3D_BLOCK_BYTES)
    if not 2 <= head[0] <= blocks:
        raise HistactError(
            source,
            f"is damaged: its header puts the parameter section at block {head[0]}, but the "
            f"file has blocks 1 to {blocks}",
        )
    raw = _raw_header(source)
    if raw["data_start"] <= head[0]:
        raise HistactError(
            source,
            f"is damaged: its header puts the data at block {raw['data_start']}, not after the "
            f"parameter section (block {head[0]})",
        )
    if raw["last_frame"] < raw["first_frame"]:
        raise HistactError(
            source,
            f"holds no frames (its header's first frame is {raw['first_frame']}, its last "
            f"{raw['last_frame']})",
        )
    _check_parameter_section(source, head[0], size, raw["analog_values_per_frame"])


#: C3D parameter data types: -1 char, 1 byte, 2 16-bit integer, 4 float (their byte sizes).
_PARAMETER_TYPES = (-1, 1, 2, 4)


def _check_parameter_section(
    source: Path, first_block: int, size: int, analog_per_frame: int
) -> None:
    """Walk the parameter section's chain of groups and parameters (C3D User Guide, ch. 3)
    before ezc3d reads it: ezc3d trusts every length and pointer in it and may loop for ever
    or read past the section on a damaged one. Every entry must lie inside the section (the
    number of blocks its header gives), point forward to the next, and, for a parameter, have
    a known data type and its data inside the entry; a file with analog samples
    (``analog_per_frame``, header word 3) must have ANALOG:SCALE and ANALOG:OFFSET (ezc3d
    dies of a segmentation fault without them)."""
    start = (first_block - 1) * _C3D_BLOCK_BYTES
    with open(source, "rb") as handle:
        handle.seek(start)
        section = handle.read(2 * _C3D_BLOCK_BYTES)  # the header words, then grown below
        blocks = section[2] if len(section) > 2 else 0
        if blocks:
            handle.seek(start)
            section = handle.read(blocks * _C3D_BLOCK_BYTES)
    order = ">" if len(section) > 3 and section[3] == 0x56 else "<"
    if blocks == 0 or len(section) < blocks * _C3D_BLOCK_BYTES:
        raise HistactError(
            source,
            f"is {'damaged' if blocks == 0 else 'truncated'}: its parameter section claims "
            f"{blocks} block(s) from byte {start} but the file has {size} bytes",
        )

    def damaged(at: int, what: str) -> HistactError:
        return HistactError(source, f"is damaged: its parameter section, byte {start + at}: {what}")

    end = len(section)
    position = 4
    groups: dict[int, str] = {}
    names: list[tuple[int, str]] = []
    while position + 2 <= end:
        length, group = struct.unpack("bb", section[position : position + 2])
        length = abs(length)  # negative: locked
        if length == 0:
            break  # the end of the chain
        pointer_at = position + 2 + length
        if pointer_at + 2 > end:
            raise damaged(position, "an entry's name runs past the section")
        label = section[position + 2 : pointer_at].decode("latin-1").upper()
        if group < 0:
            groups[-group] = label
        else:
            names.append((group, label))
        (step,) = struct.unpack(f"{order}h", section[pointer_at : pointer_at + 2])
        next_at = pointer_at + step
        if step == 0 or next_at >= end:
            break  # the last entry
        if step < 0:
            raise damaged(pointer_at, f"an entry points back {-step} bytes to the next one")
        if group > 0:  # a parameter: type, dimensions, data
            if pointer_at + 4 > next_at:
                raise damaged(pointer_at, "a parameter shorter than its type and dimensions")
            kind, n_dims = struct.unpack("bB", section[pointer_at + 2 : pointer_at + 4])
            if kind not in _PARAMETER_TYPES:
                raise damaged(pointer_at + 2, f"a parameter of unknown data type {kind}")
            dims = section[pointer_at + 4 : pointer_at + 4 + n_dims]
            values = abs(kind) * int(np.prod(np.frombuffer(dims, np.uint8), dtype=np.int64))
            if pointer_at + 4 + n_dims + values > next_at:
                raise damaged(pointer_at, "a parameter's data run past the next entry")
        position = next_at
    present = {f"{groups.get(g, '')}:{name}" for g, name in names}
    if analog_per_frame:  # ezc3d crashes (a segmentation fault) without these
        absent = [p for p in ("ANALOG:SCALE", "ANALOG:OFFSET") if p not in present]
        if absent:
            raise HistactError(
                source,
                f"is damaged: it holds analog samples but no {' or '.join(absent)} parameter",
            )


def _open_ezc3d(source: Path, *, extract_forceplat_data: bool):
    import ezc3d  # local: the C++ extension is only loaded when a C3D is read

    try:
        return ezc3d.c3d(str(source), extract_forceplat_data=extract_forceplat_data)
    except Exception as error:  # ezc3d turns its C++ exceptions into OSError/RuntimeError/...
        message = str(error).replace(": iostream error", "").strip() or type(error).__name__
        what = "force plates cannot be read" if extract_forceplat_data else "cannot be read"
        raise HistactError(source, f"{what} as C3D (ezc3d: {message})") from error


def _platforms(source: Path, c3d, plate_numbers) -> dict[int, dict]:
    """ezc3d's force-platform data of the plates ``plate_numbers`` (0-based), as
    ``ezc3d.c3d(..., extract_forceplat_data=True)["data"]["platform"][i]`` holds them, from
    the file already open (read once, not twice).

    ezc3d computes the plates in C++ (``Modules::ForcePlatforms``), but its Python wrapper
    then copies the force, moment, centre of pressure and Tz sample by sample (four calls per
    sample: some 1.7 s of a 19-second, two-plate trial at 1 kHz). For type 2 the same
    arithmetic is done here on the whole trial (:func:`_type2_samples`), and taken only where
    it equals ezc3d's own values bit for bit on :data:`_CHECKED_SAMPLES` samples spread over
    the trial; any other type, or any difference, takes ezc3d's values sample by sample."""
    from ezc3d import ezc3d as swig  # local: the C++ extension is only loaded when read

    analogs = np.asarray(c3d["data"]["analogs"], dtype=float)
    channel_numbers = _number_values(c3d["parameters"], "FORCE_PLATFORM", "CHANNEL")
    channel_numbers = channel_numbers.astype(int).reshape(channel_numbers.shape[0], -1)
    key = _plate_key(c3d, analogs, plate_numbers)
    checked = _CHECKED_PLATES.get(key)
    if checked is not None:  # this geometry's arithmetic already equalled ezc3d's
        platforms = {}
        for index, record in checked.items():
            corners, origin = record["corners"].copy(), record["origin"].copy()
            samples = _type2_samples(analogs[0], channel_numbers[:6, index] - 1, corners, origin)
            platforms[index] = {**record, "corners": corners, "origin": origin,
                                "cal_matrix": record["cal_matrix"].copy(), **samples}  # fmt: skip
        return platforms
    try:
        all_platforms = swig.ForcePlatforms(c3d.c3d_swig).forcePlatforms()
    except Exception as error:  # ezc3d turns its C++ exceptions into RuntimeError/...
        message = str(error).strip() or type(error).__name__
        what = f"force plates cannot be read as C3D (ezc3d: {message})"
        raise HistactError(source, what) from error
    platforms = {}
    records, same = {}, True
    for index in plate_numbers:
        platform = all_platforms[index]
        record = {
            "unit_force": platform.forceUnit(),
            "unit_moment": platform.momentUnit(),
            "unit_position": platform.positionUnit(),
            "cal_matrix": platform.calMatrix().to_array(),
            "corners": np.column_stack([c.to_array()[:, 0] for c in platform.corners()]),
            "origin": platform.origin().to_array()[:, 0],
        }
        samples = None
        if platform.type() == 2 and analogs.ndim == 3:
            samples = _type2_samples(
                analogs[0], channel_numbers[:6, index] - 1, record["corners"], record["origin"]
            )
        if samples is None or not _same_as_ezc3d(platform, samples):
            samples, same = _ezc3d_samples(platform), False
        platforms[index], records[index] = {**record, **samples}, record
    if same and len(_CHECKED_PLATES) < _CHECKED_PLATES_KEPT:
        _CHECKED_PLATES[key] = records
    return platforms


def _plate_key(c3d, analogs: np.ndarray, plate_numbers) -> bytes:
    """What ezc3d's force-platform arithmetic depends on besides the analog samples: every
    FORCE_PLATFORM parameter, the point and analog units, the analog channels' labels and
    count, and the plates read (a key of :data:`_CHECKED_PLATES`)."""
    parameters = c3d["parameters"]
    parts = [repr(tuple(plate_numbers)), repr(analogs.shape[:2])]
    for group, names in (("FORCE_PLATFORM", None), ("POINT", ("UNITS",)),
                         ("ANALOG", ("UNITS", "USED", "LABELS"))):  # fmt: skip
        entries = parameters.get(group, {})
        for name in sorted(entries) if names is None else names:
            if name == "__METADATA__":
                continue
            value = entries.get(name, {}).get("value")
            array = np.asarray(value) if value is not None else None
            parts.append(f"{group}:{name}")
            if array is None or array.dtype == object:
                parts.append(repr(value))
            else:
                parts.append(f"{array.dtype.str}{array.shape}{array.tobytes().hex()}")
    return "\n".join(parts).encode()


#: How many samples, spread over the trial, :func:`_platforms` checks against ezc3d's.
_CHECKED_SAMPLES = 64
#: The plate geometries (:func:`_plate_key`) whose whole-trial type-2 arithmetic equalled
#: ezc3d's in this process, with their units, corners and origin as ezc3d gave them: a trial of
#: the same lab set-up takes the same arithmetic without ezc3d's plates (its C++ computation
#: and the per-sample copies of four arrays to Python cost some 0.7 s of a 19 s, two-plate
#: trial). The operations, in ezc3d's order, do not depend on the samples' values, so equality
#: on one trial's checked samples is equality on any other's.
_CHECKED_PLATES: dict[bytes, dict[int, dict]] = {}
_CHECKED_PLATES_KEPT = 64
#: ezc3d's names of a plate's per-sample arrays (3 × samples, lab frame, the file's units).
_SAMPLE_KEYS = ("force", "moment", "center_of_pressure", "Tz")


def _ezc3d_samples(platform) -> dict[str, np.ndarray]:
    """A plate's per-sample arrays from ezc3d's C++ results, one sample at a time (as ezc3d's
    Python wrapper copies them)."""
    getters = (platform.forces, platform.moments, platform.CoP, platform.Tz)
    return {
        key: np.array([vector.to_array()[:, 0] for vector in getter()]).reshape(-1, 3).T
        for key, getter in zip(_SAMPLE_KEYS, getters, strict=True)
    }


def _same_as_ezc3d(platform, samples: dict[str, np.ndarray]) -> bool:
    """Whether ``samples`` equal ezc3d's own values, bit for bit, at checked samples."""
    n_samples = int(platform.nbFrames())
    if any(samples[key].shape != (3, n_samples) for key in _SAMPLE_KEYS):
        return False
    if n_samples == 0:
        return True
    checked = np.unique(np.linspace(0, n_samples - 1, _CHECKED_SAMPLES).astype(int))
    getters = (platform.forces, platform.moments, platform.CoP, platform.Tz)
    for key, getter in zip(_SAMPLE_KEYS, getters, strict=True):
        vectors = getter()
        theirs = np.array([vectors[int(i)].to_array()[:, 0] for i in checked])
        if theirs.tobytes() != np.ascontiguousarray(samples[key][:, checked].T).tobytes():
            return False
    return True


def _type2_samples(analogs, channels, corners, origin) -> dict[str, np.ndarray] | None:
    """A type-2 plate's force, moment, centre of pressure and Tz (3 × samples, lab frame, the
    file's units), with the operations of ezc3d's ``ForcePlatform::extractData`` in its order
    (so the same doubles): the plate axes ``R`` from the corners (``x = c0 − c1``,
    ``z = x × (c0 − c3)``, ``y = z × x``, each divided by its norm), the raw force ``f`` and
    moment ``m + f × o`` from the channels (``o`` the origin), ``F = R·f``, ``M = R·m``, the
    centre of pressure ``R·(−m_y/f_z, m_x/f_z, 0) + mean corner`` and
    ``Tz = R·(m − f × (−cop))``. None when a channel is not in the file."""
    if channels.shape != (6,) or channels.min() < 0 or channels.max() >= analogs.shape[0]:
        return None
    # A spoiled or unloaded plate gives inf/NaN (0/0, inf*0) as ezc3d's own arithmetic does:
    # computed silently, then compared with ezc3d's values like any other sample.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return _type2_arithmetic(analogs, channels, corners, origin)


def _type2_arithmetic(analogs, channels, corners, origin) -> dict[str, np.ndarray]:
    """:func:`_type2_samples`' operations, in ezc3d's order."""
    c0, c1, c3 = (corners[:, i] for i in (0, 1, 3))
    mean_corner = ((((0.0 + corners[:, 0]) + corners[:, 1]) + corners[:, 2]) + corners[:, 3]) / 4
    axis_x = c0 - c1
    axis_z = _cross3(axis_x, c0 - c3)
    axis_y = _cross3(axis_z, axis_x)
    rotation = np.column_stack(
        [axis / np.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
         for axis in (axis_x, axis_y, axis_z)]
    )  # fmt: skip
    force = analogs[channels[:3]]
    moment = analogs[channels[3:]] + _cross3(force, origin[:, None])
    cop = np.stack([-moment[1] / force[2], moment[0] / force[2], np.zeros(force.shape[1])])
    free = moment - _cross3(force, -1.0 * cop)
    return {
        "force": _rotate3(rotation, force),
        "moment": _rotate3(rotation, moment),
        "center_of_pressure": _rotate3(rotation, cop) + mean_corner[:, None],
        "Tz": _rotate3(rotation, free),
    }


def _cross3(a, b):
    """``a × b`` along the first axis, each component as ezc3d's ``Vector3d::cross``."""
    return np.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _rotate3(rotation, vectors):
    """``rotation · vectors`` (3 × samples), each row summed left to right as ezc3d's
    ``Matrix33 * Vector3d``."""
    return np.stack(
        [rotation[i, 0] * vectors[0] + rotation[i, 1] * vectors[1] + rotation[i, 2] * vectors[2]
         for i in range(3)]
    )  # fmt: skip


def _rates(source: Path, c3d) -> tuple[float, float, int]:
    header = c3d["header"]
    point_rate = float(header["points"]["frame_rate"])
    analog_rate = float(header["analogs"]["frame_rate"])
    n_channels = int(header["analogs"]["size"])
    if not (np.isfinite(point_rate) and point_rate > 0):
        raise HistactError(source, f"has no valid point rate ({point_rate})")
    subframes = 0
    # The header holds a whole number of analog samples per frame; the parameters may not.
    stated_point = _number_values(c3d["parameters"], "POINT", "RATE").ravel()
    stated_analog = _number_values(c3d["parameters"], "ANALOG", "RATE").ravel()
    if n_channels > 0 and stated_point.size and stated_analog.size:
        with np.errstate(all="ignore"):
            ratio = float(np.float64(stated_analog[0]) / np.float64(stated_point[0]))
        if np.isfinite(ratio) and ratio > 0 and abs(ratio - round(ratio)) > 1e-6 * ratio:
            raise HistactError(
                source,
                f"ANALOG:RATE {stated_analog[0]:g} Hz is not a whole multiple of POINT:RATE "
                f"{stated_point[0]:g} Hz: a point frame must hold a whole number of analog "
                f"samples (the header says {analog_rate / point_rate:g})",
            )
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


def without_subject_prefix(labels) -> tuple[tuple[str, ...], str]:
    """``labels`` without the subject prefix Vicon Nexus puts before each marker's name
    (``Subject01:LASI``; SUBJECTS:USES_PREFIXES), and the prefix removed (``"Subject01:"``),
    where the labels that have a prefix all have the same one and no two labels are then the
    same (labels without one, an unlabelled ``*12``, stay as they are); else the labels as
    they are and ``""`` (no prefix, several subjects' prefixes, or names that would
    collide)."""
    labels = tuple(labels)
    prefixes = {label.split(":", 1)[0] for label in labels if ":" in label}
    if len(prefixes) != 1:
        return labels, ""
    prefix = prefixes.pop() + ":"
    names = tuple(label.removeprefix(prefix) for label in labels)
    if any(not name for name in names) or len(set(names)) != len(names):
        return labels, ""
    return names, prefix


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

# What each of a plate's channels measures, by FORCE_PLATFORM:TYPE (C3D User Guide, "Force
# platforms"): type 1 Fx Fy Fz, the centre of pressure (x, y) and Tz; types 2 and 4 Fx Fy Fz Mx
# My Mz; type 3 (Kistler) eight forces fx12 fx34 fy14 fy23 fz1 fz2 fz3 fz4.
_CHANNEL_ROLES = {
    1: ("force", "force", "force", "length", "length", "moment"),
    2: ("force",) * 3 + ("moment",) * 3,
    3: ("force",) * 8,
    4: ("force",) * 3 + ("moment",) * 3,
}


def _supported_plates(source: Path, parameters) -> list[int]:
    """Indices of the plates to read; a clear error for any plate histact cannot read."""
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
    channels = _number_values(parameters, "FORCE_PLATFORM", "CHANNEL")
    channels = channels.reshape(channels.shape[0], -1) if channels.size else channels
    for index in range(n_plates):
        number, plate_type = index + 1, int(types[index])
        if plate_type not in SUPPORTED_PLATE_TYPES:
            raise HistactError(
                source,
                f"force plate {number} is of type {plate_type}; histact reads types 1, 2, 3 "
                "and 4 (type 4 with FORCE_PLATFORM:CAL_MATRIX)",
            )
        needed = len(_CHANNEL_ROLES[plate_type])
        if channels.ndim != 2 or channels.shape[0] < needed or channels.shape[1] <= index:
            raise HistactError(
                source,
                f"force plate {number} is of type {plate_type} ({needed} channels) but "
                "FORCE_PLATFORM:CHANNEL does not list its channels",
            )
        if plate_type == 4 and not (
            calibration.ndim == 3
            and calibration.shape[:2] == (6, 6)
            and calibration.shape[2] > index
            and np.any(calibration[:, :, index] != 0)
        ):
            raise HistactError(
                source,
                f"force plate {number} is of type 4 but FORCE_PLATFORM:CAL_MATRIX has no "
                "6 × 6 matrix for it (a type-4 plate's channels are turned into forces and "
                "moments by its calibration matrix)",
            )
    return list(range(n_plates))


def _unit_key(unit: str) -> str:
    return "".join(ch for ch in unit.lower() if ch not in " .·*-")


def _moment_factor(unit: str) -> float | None:
    """N·m per unit of a moment unit spelled force-then-length (``Nmm``, ``N.m``, ``kN·m``)."""
    key = _unit_key(unit)
    for force, newtons in _FORCE_TO_NEWTONS.items():
        length = key[len(force) :]
        if key.startswith(force) and length in _LENGTH_TO_METRES:
            return newtons * _LENGTH_TO_METRES[length]
    return None


def _channel_factor(role: str, unit: str) -> float | None:
    """SI units per unit of a channel of ``role`` declared in ``unit``; None if not one."""
    key = _unit_key(unit)
    if role == "force":
        return _FORCE_TO_NEWTONS.get(key)
    if role == "length":
        return _LENGTH_TO_METRES.get(key)
    return _moment_factor(unit)


def _channel_factors(
    source: Path,
    number: int,
    plate_type: int,
    channels: tuple[str, ...],
    units: tuple[str, ...],
    assumed: dict[str, float],
    notes: list[str],
) -> dict[str, float]:
    """SI factor of each role (force, length, moment) of a type 1–3 plate's channels, from
    their ANALOG:UNITS; a blank unit is what ezc3d assumes (``assumed``)."""
    roles = _CHANNEL_ROLES[plate_type]
    factors: dict[str, float] = {}
    blank = []
    for channel, unit, role in zip(channels, units, roles, strict=True):
        if not unit.strip():
            blank.append(channel)
            factor = assumed[role]
        else:
            factor = _channel_factor(role, unit)
        if factor is None:
            if _unit_key(unit) in _VOLTAGE_UNITS:
                raise HistactError(
                    source,
                    f"force plate {number} is of type {plate_type}, whose channels must be "
                    f"calibrated forces and moments, but channel {channel!r} is in {unit!r}: "
                    "a plate recorded in volts needs its calibration matrix (type 4 with "
                    "FORCE_PLATFORM:CAL_MATRIX)",
                )
            raise HistactError(
                source,
                f"force plate {number}: channel {channel!r} is in {unit!r}, not a {role} unit "
                "histact knows",
            )
        if role in factors and not np.isclose(factors[role], factor, rtol=1e-12, atol=0):
            raise HistactError(
                source,
                f"force plate {number}: its {role} channels are in different units "
                f"({', '.join(sorted(set(units)))})",
            )
        factors.setdefault(role, factor)
    if blank:
        notes.append(
            f"force plate {number}: channel(s) {', '.join(blank)} declare no unit; read as "
            "ezc3d assumes (force in FORCE_PLATFORM:UNITS, moments in it times POINT:UNITS)"
        )
    return factors


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    """The plate's axes in the lab (columns x, y, z), as ezc3d builds them from the corners:
    ``x = c0 − c1``, ``z = x × (c0 − c3)``, ``y = z × x``."""
    x = corners[0] - corners[1]
    z = np.cross(x, corners[0] - corners[3])
    y = np.cross(z, x)
    return np.column_stack([axis / np.linalg.norm(axis) for axis in (x, y, z)])


def _plate(
    source: Path,
    parameters,
    platform,
    index: int,
    analog_units: tuple[str, ...],
    rotation: LabToModel,
    unloaded_below_newtons: float,
    notes: list[str],
    offset_samples: np.ndarray | None = None,
) -> ForcePlate:
    """One plate from ezc3d's platform data, in SI.

    ezc3d (``Modules::ForcePlatform``) gives, in the lab and in the file's units, for types 2
    and 4 ``F = R·f`` and ``M = R·(m + f × o)`` (``f``, ``m`` the channels, times CAL_MATRIX
    for type 4; ``o`` FORCE_PLATFORM:ORIGIN; ``R`` the plate axes), its CoP and free moment;
    for type 3 the same from the eight Kistler forces; for type 1 F, the CoP and Tz from the
    channels. It takes the channels to be in FORCE_PLATFORM:UNITS (N) and that times
    POINT:UNITS. Here every channel's own ANALOG:UNITS is honoured (types 1–3): with force
    and moment channels in the units ezc3d takes, its data are used as they are; otherwise,
    by linearity, ``F_SI = s_f·F``, ``M_SI = s_m·M + (s_f·ℓ − s_m)·F × R·o`` (``s_f``, ``s_m``,
    ``ℓ`` the SI factors of the force and moment channels and of POINT:UNITS) and the CoP and
    free moment follow from the wrench (``r = n × M / (n·F)``, ``T = (M − r × F)·n n``, n the
    plate normal). A type-4 plate's channels may be in any unit (volts): its CAL_MATRIX turns
    them into N and N·(POINT:UNITS). For type 1 the moment about the centre is
    ``(CoP − centre) × F + Tz``: ezc3d 1.7 returns its negative for that type only.
    """
    number = index + 1
    plate_type = int(_number_values(parameters, "FORCE_PLATFORM", "TYPE").ravel()[index])
    position_unit = str(platform["unit_position"])
    force_unit = str(platform["unit_force"])
    metres = _length_factor(source, position_unit, f"force plate {number} position unit")
    try:
        newtons = _FORCE_TO_NEWTONS[_unit_key(force_unit)]
    except KeyError:
        raise HistactError(
            source, f"force plate {number}: FORCE_PLATFORM:UNITS is {force_unit!r}, not N"
        ) from None

    roles = _CHANNEL_ROLES[plate_type]
    channel_numbers = _number_values(parameters, "FORCE_PLATFORM", "CHANNEL").astype(int)
    channel_numbers = channel_numbers.reshape(channel_numbers.shape[0], -1)[: len(roles), index]
    analog_labels = _labels(parameters, "ANALOG", len(analog_units))
    channels = tuple(
        analog_labels[n - 1] if 0 < n <= len(analog_labels) else f"channel {n}"
        for n in channel_numbers
    )
    units = tuple(
        analog_units[n - 1] if 0 < n <= len(analog_units) else "" for n in channel_numbers
    )
    assumed = {"force": newtons, "length": metres, "moment": newtons * metres}
    if plate_type == 4:
        factors = assumed  # CAL_MATRIX maps the channels, whatever their unit, to N and N·mm
    else:
        factors = _channel_factors(source, number, plate_type, channels, units, assumed, notes)
        factors = {**assumed, **factors}
    s_force, s_moment = factors["force"], factors["moment"]

    # ezc3d arrays are 3 × samples in the lab frame, in the file's units.
    force_e = platform["force"].T
    moment_e = platform["moment"].T
    cop_e = platform["center_of_pressure"].T
    free_e = platform["Tz"].T
    corners_e = platform["corners"].T  # 4 × 3
    centre_e = corners_e.mean(axis=0)
    corners = corners_e * metres
    centre = centre_e * metres
    axes = _plate_axes(corners_e)
    force = force_e * s_force
    if plate_type == 1:
        centre_of_pressure = centre + (cop_e - centre_e) * factors["length"]
        free_moment = free_e * s_moment
        moment = np.cross(centre_of_pressure - centre, force) + free_moment
    else:
        mismatch = s_force * metres - s_moment
        moment = moment_e * s_moment
        if mismatch != 0.0:
            lever = axes @ np.asarray(platform["origin"], dtype=float)
            moment = moment + mismatch * np.cross(force_e, lever)
            centre_of_pressure, free_moment = _point_and_free_moment(centre, axes, force, moment)
        else:
            centre_of_pressure = cop_e * metres
            free_moment = free_e * s_moment

    # Upward plate normal: C3D plate axes have z into the plate.
    up = -axes[:, 2]
    offset = None
    if offset_samples is not None:
        window_vertical = np.abs(force[offset_samples] @ up)
        if not np.all(window_vertical <= unloaded_below_newtons):
            raise HistactError(
                source,
                f"force plate {number} is loaded in the offset window (vertical force up to "
                f"{np.nanmax(window_vertical):.1f} N, more than {unloaded_below_newtons:g} N): "
                "choose a window where nobody is on it",
            )
        force_offset = force[offset_samples].mean(axis=0)
        moment_offset = moment[offset_samples].mean(axis=0)
        force, moment = force - force_offset, moment - moment_offset
        centre_of_pressure, free_moment = _point_and_free_moment(centre, axes, force, moment)
        offset = {"force_n": force_offset.tolist(), "moment_nm": moment_offset.tolist()}
        notes.append(
            f"force plate {number}: offsets zeroed (force {np.round(force_offset, 2).tolist()} N, "
            f"moment {np.round(moment_offset, 3).tolist()} N·m subtracted)"
        )
    vertical = force @ up
    loaded = vertical > unloaded_below_newtons
    unknown = np.isnan(vertical)
    fill = np.where(unknown, np.nan, 0.0)[:, None]
    centre_of_pressure = np.where(loaded[:, None], centre_of_pressure, fill)
    free_moment = np.where(loaded[:, None], free_moment, fill)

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
        channel_units=units,
        offset=offset,
    )


def _point_and_free_moment(centre, axes, force, moment):
    """The centre of pressure ``centre + n × M / (n·F)`` on the plate surface and the free
    moment ``((M − r × F)·n) n`` of a wrench (force, moment about ``centre``), n the plate
    normal (``axes[:, 2]``)."""
    normal = axes[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):  # unloaded: replaced by the caller
        arm = np.cross(normal, moment) / (force @ normal)[:, None]
        free_moment = ((moment - np.cross(arm, force)) @ normal)[:, None] * normal
    return centre + arm, free_moment


def _offset_samples(source: Path, window, analog_rate: float, analog) -> np.ndarray | None:
    """The analog samples of ``window`` (A, B) s (None: no window)."""
    if window is None:
        return None
    start, end = (float(v) for v in window)
    time = np.arange(len(analog.time)) / analog_rate
    inside = np.flatnonzero((time >= start - 1e-9) & (time <= end + 1e-9))
    if not (start <= end) or inside.size == 0:
        raise HistactError(
            source,
            f"the plate offset window {start:g}-{end:g} s holds no sample (the analog data "
            f"run 0-{time[-1] if time.size else 0:g} s)",
        )
    return inside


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
