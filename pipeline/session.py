"""Lab sessions: ``FOLDER/session.toml`` beside ``FOLDER/<subject>/<trial>.c3d`` (``histact
study --input FOLDER``).

A session names, per subject, which trial is the static (standing calibration) trial, which are
movements of which kind and which are MVIC trials; the subject's mass and height (else read from
the C3D's PROCESSING:Bodymass / Height); and, for the session or one subject, the EMG channels,
marker and channel renames, the sides to compare and extra external loads measured by analog
channels (the ``[[load]]`` spec of ``histact import --measured-loads``,
:mod:`histact.measured_loads`). The layout, every key and its default: ``docs/sessions.md``.
The minimal form::

    schema = 1
    [subjects.P07]
    mass_kg = 71.5                  # optional where the C3D holds the body mass
    static = "Cal01"                # trial file stem
    movements = { Squat02 = "squat", HR01 = "heel_raise" }   # trial stem -> movement kind

:func:`read_session` reads and validates it (one frozen dataclass per level; a
:class:`~histact.errors.HistactError` naming the file and the key); :func:`session_subjects`
turns it into the study's :class:`~histact.study.SubjectSpec` s, each with its own study config
(:func:`subject_config`: the subject's trials, kinds, static trial and window, MVICs, EMG and
sides). The study calls the helpers below at its stage boundaries: :func:`adjust_import`
(renames), :func:`has_emg`, :func:`compared_muscles` (one-side EMG), :func:`trial_checks` and
:func:`muscle_rows` (per trial) and :func:`write_session_report` (the residual, reserve and
muscle tables of the report).

Residual and reserve thresholds (:data:`RESIDUAL_FORCE_LIMIT`, ...): Hicks et al. (2015, "Is my
model good enough? Best practices for verification and validation of musculoskeletal models
and simulations of movement", J Biomech Eng 137:020905) advise peak residual forces below 5 % of
the peak external force and residual moments below 1 % of the centre-of-mass height times that
force; OpenSim's "Simulation with OpenSim - Best Practices" checklist asks for peak reserve
torques below 10 % of the peak joint torques. Here forces are taken against body weight (BW, the
peak external force of quiet standing; in walking the peak is 1.1-1.3 BW, so 5 % BW is the
stricter test) and moments against BW × height (the centre of mass stands at about 0.55 of the
height, so 1 % of BW × height is about twice Hicks's moment limit in standing: a warning there
is large by any reading). Inverse dynamics without residual reduction usually exceeds both in
walking: the warnings say the residuals are large, not that the run failed.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from histact.errors import HistactError
from histact.io.toml_file import read_toml

if TYPE_CHECKING:
    from histact.study import StudyConfig, SubjectSpec

PathLike = str | os.PathLike[str]
SESSION_FILE = "session.toml"
SCHEMA = 1
GRAVITY = 9.80665
#: Peak pelvis residual force above this share of body weight: a warning (Hicks et al. 2015).
RESIDUAL_FORCE_LIMIT = 0.05
#: Peak pelvis residual moment above this share of body weight × height: a warning.
RESIDUAL_MOMENT_LIMIT = 0.01
#: Peak reserve above this share of the coordinate's peak inverse-dynamics moment: a warning.
RESERVE_LIMIT = 0.10
#: Largest reserves kept per trial.
LARGEST_RESERVES = 3
RESIDUALS_FILE = "residuals.csv"
MUSCLES_FILE = "muscles.csv"
REPORT_SECTION = "## Inverse-dynamics residuals and reserves"
NO_EMG = "no EMG"


# =============================================================================================
# The schema
# =============================================================================================


@dataclass(frozen=True)
class Movement:
    """One movement trial: its file stem, its kind (``[compare] pairs`` key) and the time range
    analysed (s; ``None``: the whole trial)."""

    trial: str
    kind: str
    time_range: tuple[float, float] | None = None


@dataclass(frozen=True)
class EmgSpec:
    """EMG of a session or subject: ``present`` (``"auto"``: EMG when some analog channel maps
    to a muscle, ``"yes"``: required, ``"no"``: ignore the analog channels), ``channels`` (the
    labels to use, after ``rename``; none: those the muscle map recognises), ``side`` (the
    side of channels whose labels name none), ``rename`` {C3D label: label the muscle map knows,
    e.g. a model muscle name}."""

    present: str = "auto"
    channels: tuple[str, ...] = ()
    side: str | None = None
    rename: Mapping[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class SubjectSession:
    """One subject of a session (``[subjects.<id>]``)."""

    id: str
    static: str
    movements: tuple[Movement, ...]
    mvic: tuple[str, ...] = ()
    mass_kg: float | None = None
    height_m: float | None = None
    static_time_range: tuple[float, float] | None = None
    sides: tuple[str, ...] = ()
    emg: EmgSpec = EmgSpec()
    markers: Mapping[str, str] = field(default_factory=dict)
    loads: tuple = ()


@dataclass(frozen=True)
class Session:
    """A ``session.toml``: the subjects, and what the study config's sections change for all
    of them (``config``: a study config .toml whose sections are the defaults)."""

    path: Path
    subjects: tuple[SubjectSession, ...]
    name: str = ""
    config: str = ""
    sides: tuple[str, ...] = ()
    pairs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    muscle_map: str = ""
    model: str = ""
    scale_setup: str = ""


_TOP_KEYS = {"schema", "name", "config", "model", "scale_setup", "muscle_map", "sides", "pairs",
             "emg", "markers", "loads", "subjects"}  # fmt: skip
_SUBJECT_KEYS = {"mass_kg", "height_m", "static", "static_time_range", "movements", "mvic",
                 "sides", "emg", "markers", "loads"}  # fmt: skip
_EMG_KEYS = {"present", "channels", "side", "rename"}
_MOVEMENT_KEYS = {"kind", "time_range"}
_SIDES = ("r", "l", "right", "left")


class _Reader:
    """Typed access to the parsed TOML with errors naming the file and the dotted key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, key: str, message: str) -> HistactError:
        return HistactError(self.path, f"{key}: {message}")

    def table(self, value, key: str, known: set[str] | None = None) -> dict:
        if not isinstance(value, dict):
            raise self.fail(key, f"must be a table, not {value!r}")
        if known is not None:
            unknown = sorted(set(value) - known)
            if unknown:
                raise self.fail(
                    f"{key}.{unknown[0]}" if key else unknown[0],
                    f"unknown key (known: {', '.join(sorted(known))})",
                )
        return value

    def text(self, value, key: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(key, f"must be a non-empty string, not {value!r}")
        return value

    def texts(self, value, key: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list):
            raise self.fail(key, f"must be a list of strings, not {value!r}")
        return tuple(self.text(v, f"{key}[{i}]") for i, v in enumerate(value))

    def positive(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"must be a number, not {value!r}")
        if not (math.isfinite(value) and value > 0):
            raise self.fail(key, f"must be a positive number, not {value!r}")
        return float(value)

    def window(self, value, key: str) -> tuple[float, float]:
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or not value[0] < value[1]
        ):
            raise self.fail(key, f"must be [start, end] seconds with start < end, not {value!r}")
        return float(value[0]), float(value[1])

    def sides(self, value, key: str) -> tuple[str, ...]:
        sides = self.texts(value, key)
        if not sides:
            raise self.fail(key, "names no side")
        for side in sides:
            if side.lower() not in _SIDES:
                raise self.fail(key, f"side {side!r} is not one of {', '.join(_SIDES)}")
        return tuple(dict.fromkeys("r" if s.lower().startswith("r") else "l" for s in sides))

    def renames(self, value, key: str) -> dict[str, str]:
        table = self.table(value, key)
        return {str(k): self.text(v, f"{key}.{k}") for k, v in table.items()}

    def emg(self, value, key: str, default: EmgSpec) -> EmgSpec:
        if isinstance(value, bool):
            return dataclasses.replace(default, present="yes" if value else "no")
        table = self.table(value, key, _EMG_KEYS)
        present = table.get("present", default.present)
        if isinstance(present, bool):
            present = "yes" if present else "no"
        if present not in ("auto", "yes", "no"):
            raise self.fail(f"{key}.present", f"must be auto, yes or no, not {present!r}")
        side = table.get("side", default.side)
        if side is not None:
            side = self.sides(side, f"{key}.side")
            if len(side) != 1:
                raise self.fail(f"{key}.side", "must name one side")
            side = side[0]
        channels = default.channels
        if "channels" in table:
            channels = self.texts(table["channels"], f"{key}.channels")
        rename = dict(default.rename)
        if "rename" in table:
            rename.update(self.renames(table["rename"], f"{key}.rename"))
        return EmgSpec(present, channels, side, rename)

    def loads(self, value, key: str) -> tuple:
        from histact.measured_loads import LOAD_KEYS, REQUIRED_LOAD_KEYS, measured_load

        if not isinstance(value, list):
            raise self.fail(key, "must be an array of tables ([[loads]])")
        loads = []
        for number, entry in enumerate(value):
            where = f"{key}[{number}]"
            entry = self.table(entry, where, set(LOAD_KEYS))
            for needed in REQUIRED_LOAD_KEYS:
                if needed not in entry:
                    raise self.fail(f"{where}.{needed}", "is missing")
            try:
                loads.append(measured_load(entry))
            except HistactError as error:
                raise self.fail(where, error.message) from None
            except (TypeError, ValueError) as error:
                raise self.fail(where, str(error)) from None
        names = [load.name for load in loads]
        if len(set(names)) != len(names):
            raise self.fail(key, "two loads have the same name")
        return tuple(loads)

    def movements(self, value, key: str) -> tuple[Movement, ...]:
        table = self.table(value, key)
        if not table:
            raise self.fail(key, "names no movement trial")
        movements = []
        for trial, spec in table.items():
            where = f"{key}.{trial}"
            if isinstance(spec, str):
                movements.append(Movement(trial, self.text(spec, where)))
                continue
            spec = self.table(spec, where, _MOVEMENT_KEYS)
            if "kind" not in spec:
                raise self.fail(f"{where}.kind", "is missing")
            window = spec.get("time_range")
            movements.append(
                Movement(
                    trial,
                    self.text(spec["kind"], f"{where}.kind"),
                    None if window is None else self.window(window, f"{where}.time_range"),
                )
            )
        return tuple(movements)


def read_session(path: PathLike) -> Session:
    """Read and check a ``session.toml`` (the module docstring; ``docs/sessions.md``)."""
    path = Path(path)
    data = read_toml(path, "a session.toml")
    reader = _Reader(path)
    reader.table(data, "", _TOP_KEYS)
    if "schema" not in data:
        raise reader.fail("schema", f"is missing (this version reads schema = {SCHEMA})")
    if data["schema"] != SCHEMA:
        raise reader.fail("schema", f"{data['schema']!r} is not supported (only {SCHEMA})")
    sides = reader.sides(data["sides"], "sides") if "sides" in data else ()
    emg = reader.emg(data.get("emg", {}), "emg", EmgSpec())
    markers = reader.renames(data.get("markers", {}), "markers")
    loads = reader.loads(data["loads"], "loads") if "loads" in data else ()
    pairs = {
        kind: reader.texts(papers, f"pairs.{kind}")
        for kind, papers in reader.table(data.get("pairs", {}), "pairs").items()
    }
    for kind, papers in pairs.items():
        if not papers:
            raise reader.fail(f"pairs.{kind}", "is empty")
    subjects_table = reader.table(data.get("subjects", {}), "subjects")
    if not subjects_table:
        raise reader.fail("subjects", "names no subject ([subjects.<id>] tables)")
    subjects = []
    for subject, entry in subjects_table.items():
        key = f"subjects.{subject}"
        entry = reader.table(entry, key, _SUBJECT_KEYS)
        if "static" not in entry:
            raise reader.fail(f"{key}.static", "is missing (the static trial's file stem)")
        if "movements" not in entry:
            raise reader.fail(f"{key}.movements", "is missing ({trial stem = movement kind})")
        movements = reader.movements(entry["movements"], f"{key}.movements")
        mvic = reader.texts(entry.get("mvic", []), f"{key}.mvic")
        static = reader.text(entry["static"], f"{key}.static")
        trials = [m.trial for m in movements]
        for name in mvic:
            if name in trials:
                raise reader.fail(f"{key}.mvic", f"{name} is also a movement")
        subject_markers = dict(markers)
        subject_markers.update(reader.renames(entry.get("markers", {}), f"{key}.markers"))
        subjects.append(
            SubjectSession(
                id=subject,
                static=static,
                movements=movements,
                mvic=mvic,
                mass_kg=None
                if "mass_kg" not in entry
                else reader.positive(entry["mass_kg"], f"{key}.mass_kg"),
                height_m=None
                if "height_m" not in entry
                else reader.positive(entry["height_m"], f"{key}.height_m"),
                static_time_range=None
                if "static_time_range" not in entry
                else reader.window(entry["static_time_range"], f"{key}.static_time_range"),
                sides=reader.sides(entry["sides"], f"{key}.sides") if "sides" in entry else sides,
                emg=reader.emg(entry["emg"], f"{key}.emg", emg) if "emg" in entry else emg,
                markers=subject_markers,
                loads=reader.loads(entry["loads"], f"{key}.loads") if "loads" in entry else loads,
            )
        )
    config = reader.text(data["config"], "config") if "config" in data else ""
    files = {
        key: reader.text(data[key], key) if key in data else ""
        for key in ("muscle_map", "model", "scale_setup")
    }
    name = reader.text(data["name"], "name") if "name" in data else path.parent.name
    return Session(path, tuple(subjects), name, config, sides, pairs, **files)


# =============================================================================================
# Session -> the study's subjects
# =============================================================================================


def session_file(folder: PathLike) -> Path | None:
    """``folder/session.toml`` when it exists."""
    path = Path(folder) / SESSION_FILE
    return path if path.is_file() else None


def _resolve(session: Session, value: str) -> str:
    if not value or value == "default" or Path(value).is_absolute():
        return value
    return str(session.path.parent.resolve() / value)


def base_config(session: Session, config: StudyConfig) -> StudyConfig:
    """The study config a session runs under: its ``config`` file (or ``config``), its
    subjects from the session folder, its pairs and muscle map."""
    from histact.study import read_config

    if session.config:
        config = read_config(_resolve(session, session.config))
    config = config.replace("subjects", source="folder", folder=str(session.path.parent.resolve()))
    if session.pairs:
        config = config.replace("compare", pairs={**config.compare.pairs, **session.pairs})
    for key in ("model", "scale_setup", "muscle_map"):
        if getattr(session, key):
            path = _resolve(session, getattr(session, key))
            config = config.replace("model", **{"path" if key == "model" else key: path})
    return dataclasses.replace(config, name=session.name or config.name)


def subject_config(subject: SubjectSession, config: StudyConfig) -> StudyConfig:
    """The study config of one subject: its trials and their kinds and windows, its static
    trial and window, MVICs, EMG settings and compared sides."""
    trials = tuple(m.trial for m in subject.movements)
    config = config.replace(
        "trials",
        movements=trials,
        optional=(),
        mvic=subject.mvic,
        kinds={m.trial: m.kind for m in subject.movements},
        time_ranges={m.trial: m.time_range for m in subject.movements if m.time_range},
    )
    window = subject.static_time_range
    config = config.replace(
        "scale", static_trials=(subject.static,), time_ranges={subject.static: window or ()}
    )
    config = config.replace("emg", channels=subject.emg.channels, side=subject.emg.side)
    if subject.sides:
        config = config.replace("compare", sides=subject.sides)
    return config


def session_subjects(session: Session, config: StudyConfig) -> list[SubjectSpec]:
    """The session's subjects as :class:`~histact.study.SubjectSpec` s (``subjects.only``
    applies); every named trial must have its C3D file, and the mass must be known (the session
    or the C3D's PROCESSING:Bodymass), else a HistactError naming the key."""
    from histact.io.c3d import read_subject_data
    from histact.study import SubjectSpec

    folder = session.path.parent
    reader = _Reader(session.path)
    specs = []
    for subject in session.subjects:
        if config.subjects.only and subject.id not in config.subjects.only:
            continue
        key = f"subjects.{subject.id}"
        named = {
            f"{key}.static": subject.static,
            **{f"{key}.movements.{m.trial}": m.trial for m in subject.movements},
            **{f"{key}.mvic": name for name in subject.mvic},
        }
        trials = {}
        for where, stem in named.items():
            path = folder / subject.id / f"{stem}.c3d"
            if not path.is_file():
                raise reader.fail(where, f"no file {subject.id}/{stem}.c3d in {folder}")
            trials[stem] = str(path)
        mass, height, source = subject.mass_kg, subject.height_m, "session.toml"
        if mass is None or height is None:
            for stem in dict.fromkeys((subject.static, *(m.trial for m in subject.movements))):
                stated = read_subject_data(trials[stem])
                if mass is None and stated.mass_kg is not None:
                    mass, source = stated.mass_kg, f"{stem}.c3d PROCESSING:Bodymass"
                if height is None and stated.height_m is not None:
                    height = stated.height_m
        if mass is None:
            raise reader.fail(
                f"{key}.mass_kg",
                "is not given and no C3D of the subject states the body mass (PROCESSING:Bodymass)",
            )
        specs.append(
            SubjectSpec(
                subject.id,
                trials,
                mass,
                height,
                source,
                config=subject_config(subject, config),
                emg=subject.emg.present,
                markers=dict(subject.markers),
                channels=dict(subject.emg.rename),
                loads=subject.loads,
            )
        )
    if not specs:
        only = ", ".join(config.subjects.only)
        raise HistactError(session.path, f"no subject left (subjects.only = {only})")
    return specs


def folder_subjects(config: StudyConfig) -> list[SubjectSpec] | None:
    """The subjects of the session.toml in ``subjects.folder``; None when there is none."""
    path = session_file(config.resolve(config.subjects.folder))
    if path is None:
        return None
    session = read_session(path)
    return session_subjects(session, base_config(session, config))


# =============================================================================================
# Helpers the study calls at its stage boundaries
# =============================================================================================


def _renamed(labels: Sequence[str], names: Mapping[str, str]) -> tuple[str, ...]:
    return tuple(names.get(label, label) for label in labels)


def _unprefixed(renames: Mapping[str, str]) -> dict[str, str]:
    """Marker renames, each also under its C3D label without Vicon's subject prefix
    (``"Subject01:LKNE" = "RKNE"`` renames the ``LKNE`` the import reads:
    :func:`histact.io.c3d.without_subject_prefix`)."""
    out = dict(renames)
    for label, name in renames.items():
        if ":" in label:
            out.setdefault(label.split(":", 1)[1], name)
    return out


def adjust_import(result, spec: SubjectSpec):
    """An import result with the spec's marker and analog-channel renames applied (the files
    the later stages read then carry the names the model and the muscle map know)."""
    if not (spec.markers or spec.channels):
        return result
    imported = result.imported
    markers = dataclasses.replace(
        imported.markers, labels=_renamed(imported.markers.labels, _unprefixed(spec.markers))
    )
    analog = dataclasses.replace(
        imported.analog, labels=_renamed(imported.analog.labels, spec.channels)
    )
    for table, what in ((markers, "marker"), (analog, "analog channel")):
        if len(set(table.labels)) != len(table.labels):
            source = result.imported.trial.source
            raise HistactError(source, f"two {what}s share a name after renaming")
    imported = dataclasses.replace(imported, markers=markers, analog=analog)
    return dataclasses.replace(result, imported=imported)


def sto_labels(path: PathLike) -> tuple[str, ...]:
    """The column labels of an OpenSim .sto/.mot file (the line after ``endheader``), time
    excluded, without reading its data."""
    with open(path, encoding="utf-8") as handle:
        for line in handle:
            if line.strip().lower() == "endheader":
                return tuple(handle.readline().rstrip("\r\n").split("\t")[1:])
    raise HistactError(path, "has no endheader line")


def import_values(spec: SubjectSpec) -> dict[str, Any] | None:
    """What a subject's import stage depends on beyond the C3D and the import settings: its
    renames and measured loads (None when it has none: the key of a plain import)."""
    if not (spec.markers or spec.channels or spec.loads):
        return None
    return {"markers": dict(spec.markers), "channels": dict(spec.channels),
            "loads": [load.record() for load in spec.loads]}  # fmt: skip


def has_emg(spec: SubjectSpec, config: StudyConfig, analog_labels: Sequence[str]) -> bool:
    """Whether the subject's EMG is processed: ``emg = "yes"`` always (the EMG stage fails
    when no channel maps), ``"no"`` never, ``"auto"`` when a channel of ``analog_labels``
    (or of ``emg.channels``) maps to a muscle of the muscle map."""
    if spec.emg != "auto":
        return spec.emg == "yes"
    from histact.emg_bounds import load_muscle_map
    from histact.resources import DEFAULT_MUSCLE_MAP

    path = config.resolve(config.model.muscle_map)
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP if path == "default" else path)
    labels = [label for label in analog_labels if label in config.emg.channels] or (
        [] if config.emg.channels else list(analog_labels)
    )
    side = config.emg.side
    return any(muscle_map.muscle_for_channel(label, side=side) for label in labels)


def compared_muscles(emg_labels, muscle_map, settings, kind: str):
    """(paper muscles, sides) compared in a trial of ``kind``: ``settings.pairs[kind]`` or,
    for a kind without pairs, every paper muscle of the map with an EMG channel; the sides of
    ``settings.sides`` on which every one of them has a channel (EMG of one side: that side).
    HistactError when no side has them all."""
    from histact.emg_bounds import resolve_sides

    recorded = {muscle_map.muscle_for_channel(label) for label in emg_labels} - {None}
    sides = resolve_sides(muscle_map, settings.sides)
    papers = settings.pairs.get(kind)
    if not papers:
        mapped = [key for key, muscle in muscle_map.muscles.items() if muscle in recorded]
        papers = tuple(dict.fromkeys(key.rsplit("_", 1)[0] for key in mapped))
    kept = tuple(
        side
        for side in sides
        if all(muscle_map.muscles.get(f"{paper}_{side}") in recorded for paper in papers)
    )
    if not papers or not kept:
        raise HistactError(
            None,
            f"no side of {', '.join(sides)} has EMG of every compared muscle "
            f"({', '.join(papers) or 'none mapped'}) for movement {kind}",
        )
    return tuple(papers), kept


def residual_summary(dynamics, model) -> dict[str, Any]:
    """What the checks need of a trial's inverse dynamics (plain data, a stage summary): the
    pelvis (first root) residual force and moment, peak and RMS of their magnitudes (N, N·m,
    in ground, the moment about the root body's origin), the model's mass, each coordinate's
    peak |generalized force| and the floating base's coordinates."""
    record: dict[str, Any] = {"model_mass_kg": float(sum(b.mass for b in model.bodies))}
    wrench = np.asarray(dynamics.residual_wrench)
    if wrench.size:
        moment = np.linalg.norm(wrench[:, 0, :3], axis=-1)
        force = np.linalg.norm(wrench[:, 0, 3:], axis=-1)
        record.update(
            residual_force_peak_n=float(force.max()),
            residual_force_rms_n=float(np.sqrt(np.mean(force**2))),
            residual_moment_peak_nm=float(moment.max()),
            residual_moment_rms_nm=float(np.sqrt(np.mean(moment**2))),
        )
    forces = np.abs(np.asarray(dynamics.forces))
    record["id_peaks"] = {  # <coordinate>_moment / _force -> <coordinate>
        label.rsplit("_", 1)[0]: float(forces[:, j].max()) if forces.size else 0.0
        for j, label in enumerate(dynamics.labels)
    }
    record["floating_base"] = sorted(
        {label.rsplit("_", 1)[0] for label in dynamics.residual_labels}
    )
    return record


def reserve_summary(solution) -> list[dict[str, Any]]:
    """Each reserve of a static optimization with its coordinate (its name for a point or
    torque actuator) and its peak |force| (N·m or N): plain data, a stage summary."""
    forces = np.abs(np.asarray(solution.reserve_forces))
    return [
        {
            "reserve": reserve.name,
            "coordinate": getattr(reserve, "coordinate", None) or reserve.name,
            "peak": float(forces[:, j].max()) if forces.size else 0.0,
        }
        for j, reserve in enumerate(solution.reserves)
    ]


def trial_checks(residuals: Mapping[str, Any], reserves: Sequence[Mapping[str, Any]]):
    """A trial's checks from :func:`residual_summary` and :func:`reserve_summary`: the residuals
    and the largest :data:`LARGEST_RESERVES` reserves, each against its coordinate's peak
    inverse-dynamics moment (the reserves on the floating base's coordinates are its residuals,
    reported as such)."""
    record = {k: v for k, v in residuals.items() if k not in ("id_peaks", "floating_base")}
    base = set(residuals.get("floating_base", ()))
    peaks = residuals.get("id_peaks", {})
    largest = []
    for reserve in sorted(reserves, key=lambda r: -r["peak"]):
        if reserve["coordinate"] in base:
            continue
        joint = peaks.get(reserve["coordinate"])
        largest.append(
            {
                **reserve,
                "id_peak": joint,
                "fraction_of_id_peak": reserve["peak"] / joint if joint else None,
            }
        )
    record["largest_reserves"] = largest[:LARGEST_RESERVES]
    return record


def normalized_checks(checks: Mapping[str, Any], mass_kg, height_m) -> dict[str, Any]:
    """:func:`trial_checks` against body weight (the subject's mass, else the model's) and
    BW × height, with the warnings of the module docstring's thresholds."""
    mass = float(mass_kg or checks.get("model_mass_kg") or math.nan)
    weight = mass * GRAVITY
    out = dict(checks)
    out["body_weight_n"] = weight
    out["height_m"] = height_m
    warnings = []
    scales = {"force": (weight, "bw", "body weight", RESIDUAL_FORCE_LIMIT, "n")}
    if height_m:
        scales["moment"] = (weight * float(height_m), "bwh", "body weight × height",
                            RESIDUAL_MOMENT_LIMIT, "nm")  # fmt: skip
    for what, (scale, suffix, against, limit, unit) in scales.items():
        if f"residual_{what}_peak_{unit}" not in checks:
            continue
        for statistic in ("peak", "rms"):
            value = checks[f"residual_{what}_{statistic}_{unit}"] / scale
            out[f"residual_{what}_{statistic}_{suffix}"] = value
        peak = out[f"residual_{what}_peak_{suffix}"]
        if peak > limit:
            warnings.append(
                f"pelvis residual {what} peaks at {100 * peak:.2f} % of {against} "
                f"(above {100 * limit:g} %)"
            )
    for reserve in checks.get("largest_reserves", []):
        fraction = reserve.get("fraction_of_id_peak")
        if fraction is not None and fraction > RESERVE_LIMIT:
            warnings.append(
                f"reserve {reserve['reserve']} peaks at {reserve['peak']:.1f} "
                f"({100 * fraction:.0f} % of the peak inverse-dynamics moment of "
                f"{reserve['coordinate']}, above {100 * RESERVE_LIMIT:g} %)"
            )
    out["warnings"] = warnings
    return out


#: The per-muscle quantities of :func:`muscle_rows`: (column, what).
MUSCLE_QUANTITIES = (("A", "activation"), ("A_mod", "modified activation"),
                     ("F", "muscle-tendon force, N"), ("F_dF", "F + dF, N"),
                     ("dF", "history force modification, N"))  # fmt: skip


def muscle_summary(so_table, history) -> list[dict[str, Any]]:
    """Per muscle (plain data, a stage summary): the peak and mean of A, A_mod, F (SO's
    force), F + dF (the plug-in's ``force_total``) and dF (``dF_mod``) over the trial (a
    peak is the largest magnitude, signed)."""
    if tuple(history.muscles) != tuple(so_table.muscles):
        raise HistactError(None, "the history plug-in's muscles are not static optimization's")
    values = {
        "A": so_table.activation,
        "A_mod": history.activation_mod,
        "F": so_table.force,
        "F_dF": history.force_total,
        "dF": history.dF_mod,
    }
    rows = []
    for j, muscle in enumerate(so_table.muscles):
        row: dict[str, Any] = {"muscle": muscle}
        for name, table in values.items():
            column = np.asarray(table)[:, j]
            row[f"{name}_peak"] = float(column[np.argmax(np.abs(column))])
            row[f"{name}_mean"] = float(np.mean(column))
        rows.append(row)
    return rows


def muscle_rows(subject, trial, kind, summary: Sequence[Mapping[str, Any]]):
    """:func:`muscle_summary` rows labelled with the subject, trial and movement kind."""
    return [{"subject": subject, "trial": trial, "movement": kind, **row} for row in summary]


def _csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    import csv
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if row.get(c) is None else row.get(c) for c in columns])
    return buffer.getvalue()


RESIDUAL_COLUMNS = ("subject", "trial", "body_weight_n", "height_m", "residual_force_peak_n",
                    "residual_force_rms_n", "residual_force_peak_bw", "residual_force_rms_bw",
                    "residual_moment_peak_nm", "residual_moment_rms_nm",
                    "residual_moment_peak_bwh", "residual_moment_rms_bwh", "largest_reserve",
                    "largest_reserve_peak", "largest_reserve_fraction_of_id_peak",
                    "warnings")  # fmt: skip


def _residual_row(record: Mapping[str, Any]) -> dict[str, Any]:
    checks = record["checks"]
    row = {"subject": record["subject"], "trial": record["trial"]}
    row.update({k: checks.get(k) for k in RESIDUAL_COLUMNS if k in checks})
    if checks.get("largest_reserves"):
        largest = checks["largest_reserves"][0]
        row["largest_reserve"] = largest["reserve"]
        row["largest_reserve_peak"] = largest["peak"]
        row["largest_reserve_fraction_of_id_peak"] = largest["fraction_of_id_peak"]
    row["warnings"] = "; ".join(checks.get("warnings", []))
    return row


def _fmt(value, digits: int = 3) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}g}"


def report_section(records: Sequence[Mapping[str, Any]], compared: bool) -> str:
    """The markdown the study appends to report.md: residuals and reserves per trial, and for
    trials without EMG their muscles' A, A_mod, F, F + dF and dF."""
    lines = [
        REPORT_SECTION,
        "",
        "Pelvis residuals of inverse dynamics (peak / RMS of the force and moment magnitudes) "
        "against body weight (BW) and BW × height, and the largest static-optimization "
        f"reserve against its coordinate's peak joint moment. Warnings: residual force above "
        f"{100 * RESIDUAL_FORCE_LIMIT:g} % BW, moment above {100 * RESIDUAL_MOMENT_LIMIT:g} % "
        f"BW × height (after Hicks et al. 2015), reserve above {100 * RESERVE_LIMIT:g} % of the "
        "joint moment (OpenSim's best-practice checklist).",
        "",
        "| subject | trial | force peak (% BW) | force RMS (% BW) | moment peak (% BW·h) "
        "| largest reserve | its peak (% of ID peak) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    warnings = []
    for record in records:
        checks = record["checks"]
        largest = (checks.get("largest_reserves") or [{}])[0]
        fraction = largest.get("fraction_of_id_peak")
        lines.append(
            f"| {record['subject']} | {record['trial']} | "
            f"{_fmt(100 * checks.get('residual_force_peak_bw', math.nan))} | "
            f"{_fmt(100 * checks.get('residual_force_rms_bw', math.nan))} | "
            f"{_fmt(100 * checks.get('residual_moment_peak_bwh', math.nan))} | "
            f"{largest.get('reserve', '–')} | {_fmt(largest.get('peak'))} "
            f"({_fmt(None if fraction is None else 100 * fraction)}) |"
        )
        label = f"{record['subject']} {record['trial']}"
        warnings += [f"- **{label}**: {warning}" for warning in checks["warnings"]]
    lines += ["", *(["Warnings:", "", *warnings] if warnings else ["No warnings."]), ""]
    without = [r for r in records if r.get("muscles")]
    if without:
        lines += [
            "## Muscles without EMG",
            "",
            ("Some trials had no EMG: " if compared else "No trial had EMG: ")
            + "static optimization ran unbounded, the history plug-in ran on it, and no RMSE "
            f"is computed for them. Every muscle's peak and mean are in {MUSCLES_FILE}; here "
            "the muscles the movement compares (its pairs, else those of the muscle map).",
            "",
            "| subject | trial | muscle | A peak | A_mod peak | F peak (N) | F + dF peak (N) "
            "| dF peak (N) | dF mean (N) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        for record in without:
            for row in record["muscles"]:
                if row["muscle"] not in record.get("shown_muscles", ()):
                    continue
                lines.append(
                    f"| {row['subject']} | {row['trial']} | {row['muscle']} | "
                    f"{_fmt(row['A_peak'])} | {_fmt(row['A_mod_peak'])} | {_fmt(row['F_peak'], 4)}"
                    f" | {_fmt(row['F_dF_peak'], 4)} | {_fmt(row['dF_peak'])} | "
                    f"{_fmt(row['dF_mean'])} |"
                )
        lines.append("")
    return "\n".join(lines)


def shown_muscles(config: StudyConfig, kind: str, muscles: Sequence[str]) -> tuple[str, ...]:
    """The model muscles a no-EMG trial of ``kind`` shows in report.md: its pairs' (on the
    compared sides), else every muscle of the muscle map."""
    from histact.emg_bounds import load_muscle_map, resolve_sides
    from histact.resources import DEFAULT_MUSCLE_MAP

    path = config.resolve(config.model.muscle_map)
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP if path == "default" else path)
    muscle_map = muscle_map.for_model(muscles)
    papers = config.compare.pairs.get(kind)
    sides = resolve_sides(muscle_map, config.compare.sides)
    if papers:
        wanted = [muscle_map.muscles.get(f"{p}_{s}") for p in papers for s in sides]
    else:
        wanted = list(muscle_map.muscles.values())
    return tuple(m for m in dict.fromkeys(wanted) if m in muscles)


def write_session_report(directory: PathLike, records: Sequence[Mapping[str, Any]]) -> list[str]:
    """``residuals.csv`` (a row per trial), ``muscles.csv`` (a row per trial and muscle of the
    trials without EMG) and the section of :func:`report_section` appended to ``report.md``;
    the names of the files written."""
    from histact.io.atomic import atomic_write

    directory = Path(directory)
    done = [r for r in records if r.get("checks")]
    if not done:
        return []
    written = []
    with atomic_write(directory / RESIDUALS_FILE, newline="", encoding="utf-8") as handle:
        handle.write(_csv([_residual_row(r) for r in done], RESIDUAL_COLUMNS))
    written.append(RESIDUALS_FILE)
    muscles = [row for r in done for row in r.get("muscles") or ()]
    if muscles:
        columns = ["subject", "trial", "movement", "muscle"] + [
            f"{name}_{what}" for name, _ in MUSCLE_QUANTITIES for what in ("peak", "mean")
        ]
        with atomic_write(directory / MUSCLES_FILE, newline="", encoding="utf-8") as handle:
            handle.write(_csv(muscles, columns))
        written.append(MUSCLES_FILE)
    report = directory / "report.md"
    if report.is_file():
        text = report.read_text(encoding="utf-8").rstrip("\n")
        section = report_section(done, compared=any(r.get("rows") for r in records))
        with atomic_write(report, encoding="utf-8") as handle:
            handle.write(f"{text}\n\n{section}\n")
    return written


__all__ = [
    "SESSION_FILE",
    "EmgSpec",
    "Movement",
    "Session",
    "SubjectSession",
    "adjust_import",
    "base_config",
    "compared_muscles",
    "folder_subjects",
    "has_emg",
    "import_values",
    "muscle_rows",
    "muscle_summary",
    "normalized_checks",
    "read_session",
    "reserve_summary",
    "residual_summary",
    "session_file",
    "session_subjects",
    "sto_labels",
    "subject_config",
    "trial_checks",
    "write_session_report",
]
