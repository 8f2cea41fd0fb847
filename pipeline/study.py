"""A whole study in one call: subjects through every stage to a report (``histact study``).

:func:`run_study` reads a :class:`StudyConfig` (TOML, ``configs/study_default.toml``) and runs,
per subject (section numbers of Kosterina et al. 2013, seed 001):

1. **subjects**: synthetic ones (:func:`histact.subjects.synthetic.generate_subjects`, into
   ``DIR/raw``) or a folder ``<folder>/<subject>/<trial>.c3d``;
2. **import** every trial (the movements and the MVIC trials): ``DIR/<subject>/<trial>/``
   ``markers.trc``, ``grf.mot``, ``grf.xml``, ``analog.sto``, ``trial.json``
   (:mod:`histact.importer`);
3. **emg** (section 2.2): one subject's trials normalized together, ``emg.sto`` per trial and
   ``DIR/<subject>/emg.json`` (:func:`histact.emg.process_trials`);
4. **scale** from the first of ``scale.static_trials`` that imported: the session's static
   (standing calibration) trial ``static_01`` when there is one (the synthetic subjects have
   it), averaged over ``scale.time_ranges.static_01`` (default 0.2–1.8 s of its 2 s), else the
   **quiet standing before the first movement** of a movement trial (``heel_raise_01``,
   ``squat_01``) over ``scale.time_range`` (default 0–0.8 s; the synthetic trials stand still
   for 1 s first). A static trial that is not a movement is imported only for this: it is
   not analysed and not part of the EMG normalization. The subject's mass (and height,
   recorded only) comes from the session's ``subjects.json``, a trial's ``.truth.json`` or
   the config. Writes ``DIR/<subject>/model/<subject>.osim`` and ``<subject>_scale.json``
   (:func:`histact.algorithms.scale.scale_subject`); which trial and window were used is in
   ``study.json`` (``subjects.<id>.scale``) and the report's notes;

then per movement trial, each trial an independent task:

5. **ik**: ``ik.mot``, ``ik_marker_errors.sto``, ``ik.mot.json``;
6. **id** (``--loads auto``): ``id.sto``, ``id_loads.xml`` + ``id_loads.mot`` (the plate-to-foot
   assignment, so OpenSim's InverseDynamicsTool reproduces the run);
7. **so** on the ID's smoothed motion (section 2.3: activations bounded to EMG ± ``emg.band``,
   volume-weighted cost): ``so/activation.sto``, ``force.sto``, ``muscle_states.sto``,
   ``reserves.sto``, ``so_report.json``;
8. **history** (section 2.4, a plug-in): ``history/activation_mod.sto``, ... ``plugin.json``;
9. **compare** (section 2.5): RMSE(EMG − A) and RMSE(EMG − A_mod)
(:mod:`histact.evaluation.compare`);


and finally the **report** (:mod:`histact.evaluation.report`) in ``DIR/report/`` and
``DIR/study.json``
(the config with every default filled in, the environment, each trial's status, stage, error
message and timings).

Failures: any error in a trial is caught, recorded (stage and message) and the batch goes on;
a subject-level failure (EMG, scaling) fails that subject's movement trials. The MVIC trials
only feed the EMG normalization; one that fails to import is left out of it (noted).

Execution: the subjects' preparation (import, EMG, scaling) and then the trials run in
``concurrent.futures`` process pools (``run.executor = "process"``, the default; ``thread`` and
``serial`` too), or on a Dask distributed cluster (``executor = "dask"``: a
``dask.distributed.Client`` on ``run.dask_address``, or a ``LocalCluster`` when it is empty).
Tasks exchange only paths and small records; every worker reads its inputs from ``DIR``
(shared by all workers of a LocalCluster; a remote cluster needs ``DIR`` on a shared disk).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time as clock
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__
from histact.errors import HistactError
from histact.io.atomic import atomic_write
from histact.resources import DEFAULT_STUDY_CONFIG

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PathLike = str | os.PathLike[str]
DEFAULT_CONFIG = DEFAULT_STUDY_CONFIG
EXECUTORS = ("process", "thread", "serial", "dask")
SUBJECT_SOURCES = ("synthetic", "folder")
STUDY_FILE = "study.json"
REPORT_DIR = "report"
RAW_DIR = "raw"
MODEL_DIR = "model"
OK, FAILED = "ok", "failed"
#: Thread-count variables of OpenBLAS, MKL and OpenMP, set to 1 for worker processes.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")


# =============================================================================================
# Configuration
# =============================================================================================


@dataclass(frozen=True)
class ModelSettings:
    """``path``: ``default`` (configs/models/default.osim) or an .osim; ``scale_setup``:
    ``default`` (configs/scale_plugin_gait.toml) or a ScaleTool .xml / histact .toml;
    ``muscle_map``: ``default`` (configs/muscle_map.toml) or a map .toml."""

    path: str = "default"
    scale_setup: str = "default"
    muscle_map: str = "default"


@dataclass(frozen=True)
class SubjectSettings:
    """``source``: ``synthetic`` (``n`` subjects from ``seed``) or ``folder``
    (``<folder>/<subject>/<trial>.c3d``). ``only``: subject ids to keep (empty: all).
    ``mass_kg`` / ``height_m``: per subject id, for folders without subjects.json or
    .truth.json."""

    source: str = "synthetic"
    n: int = 7
    seed: int = 0
    folder: str = ""
    only: tuple[str, ...] = ()
    mass_kg: dict[str, float] = field(default_factory=dict)
    height_m: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class TrialSettings:
    """Trial names (C3D file stems): the movements analysed and the MVIC trials that only feed
    the EMG normalization."""

    movements: tuple[str, ...] = ("heel_raise_01", "squat_01")
    mvic: tuple[str, ...] = ("mvic_plantarflexion", "mvic_dorsiflexion", "mvic_knee_extension")


@dataclass(frozen=True)
class ImportSettings:
    """``histact import`` options: ``frame`` model|lab, ``rotation`` (histact.frames),
    ``unloaded_below_n`` (N)."""

    frame: str = "model"
    rotation: str = "vicon"
    unloaded_below_n: float = 20.0


@dataclass(frozen=True)
class EmgSettings:
    """Section 2.2 filter (``cutoff_hz``, ``order``, zero phase, ``remove_offset``) and section
    2.3 bounds: activation within EMG ± ``band`` when ``bounds``."""

    cutoff_hz: float = 3.0
    order: int = 2
    remove_offset: bool = True
    band: float = 0.10
    bounds: bool = True


@dataclass(frozen=True)
class ScaleSettings:
    """Scale from the first of ``static_trials`` that imported, averaged over its window (s):
    ``time_ranges[trial]`` when given (``[]``: the whole trial), else ``time_range`` (the
    quiet standing before a movement trial's first movement)."""

    static_trials: tuple[str, ...] = ("static_01", "heel_raise_01", "squat_01")
    time_range: tuple[float, ...] = (0.0, 0.8)
    time_ranges: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: {"static_01": (0.2, 1.8)}
    )

    def window(self, trial: str) -> tuple[float, float] | None:
        """The time range (s) to scale from in ``trial``; ``None``: the whole trial."""
        window = self.time_ranges.get(trial, self.time_range)
        return (float(window[0]), float(window[1])) if window else None


@dataclass(frozen=True)
class IKSettings:
    """``histact ik`` options; ``weights``: an IK task file ("" = every marker weighs 1)."""

    weights: str = ""
    max_iterations: int = 100
    step_tolerance: float = 1e-6


@dataclass(frozen=True)
class IDSettings:
    """``histact id`` options: ``lowpass_hz`` for the coordinates (negative: no filter);
    loads are always ``auto`` (each plate on the foot nearest its centre of pressure)."""

    lowpass_hz: float = 6.0


@dataclass(frozen=True)
class SOSettings:
    """``histact so`` options: ``cost`` volume|uniform (section 2.3: Σ V_i·A_i²),
    ``exponent``, ``reserves`` (auto or a ForceSet .xml), ``passive`` exclude|include,
    ``specific_tension`` (Pa, for the volumes)."""

    cost: str = "volume"
    exponent: float = 2.0
    reserves: str = "auto"
    passive: str = "exclude"
    specific_tension: float = 0.25e6


@dataclass(frozen=True)
class HistorySettings:
    """The history plug-in and its parameters (``histact plugins list``)."""

    plugin: str = "kosterina2013"
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CompareSettings:
    """Paper muscles compared per movement (section 3) and the sides."""

    pairs: dict[str, tuple[str, ...]] = field(
        default_factory=lambda: {"heel_raise": ("MedGas", "Sol"), "squat": ("TibAnt", "RecFem")}
    )
    sides: tuple[str, ...] = ("r", "l")


@dataclass(frozen=True)
class RunSettings:
    """``executor`` process|thread|serial|dask; ``workers`` (0: the number of CPUs);
    ``dask_address`` ("" : a LocalCluster); ``dask_processes`` (LocalCluster workers as
    processes, or threads of this process)."""

    executor: str = "process"
    workers: int = 0
    dask_address: str = ""
    dask_processes: bool = True


SECTIONS: dict[str, type] = {
    "model": ModelSettings,
    "subjects": SubjectSettings,
    "trials": TrialSettings,
    "import": ImportSettings,
    "emg": EmgSettings,
    "scale": ScaleSettings,
    "ik": IKSettings,
    "id": IDSettings,
    "so": SOSettings,
    "history": HistorySettings,
    "compare": CompareSettings,
    "run": RunSettings,
}


@dataclass(frozen=True)
class StudyConfig:
    """A study: every parameter named and defaulted; :meth:`record` is what study.json holds.
    Relative paths in the file are relative to its folder (``base``)."""

    name: str = "study"
    base: str = ""
    source: str = ""
    model: ModelSettings = field(default_factory=ModelSettings)
    subjects: SubjectSettings = field(default_factory=SubjectSettings)
    trials: TrialSettings = field(default_factory=TrialSettings)
    import_: ImportSettings = field(default_factory=ImportSettings)
    emg: EmgSettings = field(default_factory=EmgSettings)
    scale: ScaleSettings = field(default_factory=ScaleSettings)
    ik: IKSettings = field(default_factory=IKSettings)
    id: IDSettings = field(default_factory=IDSettings)
    so: SOSettings = field(default_factory=SOSettings)
    history: HistorySettings = field(default_factory=HistorySettings)
    compare: CompareSettings = field(default_factory=CompareSettings)
    run: RunSettings = field(default_factory=RunSettings)

    def section(self, name: str):
        return getattr(self, "import_" if name == "import" else name)

    def replace(self, section: str, **changes) -> StudyConfig:
        """A copy with fields of one section changed (e.g. ``replace("subjects", n=2)``)."""
        updated = dataclasses.replace(self.section(section), **changes)
        key = "import_" if section == "import" else section
        return dataclasses.replace(self, **{key: updated})

    def resolve(self, value: str) -> str:
        """A path of the config: ``default`` stays; relative paths are taken from ``base``."""
        if not value or value == "default" or Path(value).is_absolute():
            return value
        return str(Path(self.base or ".") / value)

    def record(self) -> dict[str, Any]:
        record: dict[str, Any] = {"name": self.name, "config_file": self.source}
        for name in SECTIONS:
            record[name] = _plain(dataclasses.asdict(self.section(name)))
        return record


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _check_value(source, where: str, default, value):
    """``value`` converted to the type of ``default`` (tuples from lists, floats from ints)."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise HistactError(source, f"{where} must be true or false, not {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise HistactError(source, f"{where} must be a number, not {value!r}")
        return float(value)
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise HistactError(source, f"{where} must be an integer, not {value!r}")
        return value
    if isinstance(default, str):
        if not isinstance(value, str):
            raise HistactError(source, f"{where} must be a string, not {value!r}")
        return value
    if isinstance(default, tuple):
        if not isinstance(value, list):
            raise HistactError(source, f"{where} must be a list, not {value!r}")
        return tuple(value)
    if isinstance(default, dict):
        if not isinstance(value, dict):
            raise HistactError(source, f"{where} must be a table, not {value!r}")
        return {k: tuple(v) if isinstance(v, list) else v for k, v in value.items()}
    return value


def _section(cls: type, table: Mapping[str, Any], source, name: str):
    if not isinstance(table, Mapping):
        raise HistactError(source, f"[{name}] must be a table")
    defaults = cls()
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise HistactError(
            source,
            f"unknown key(s) in [{name}]: {', '.join(unknown)} (known: {', '.join(sorted(known))})",
        )
    values = {
        key: _check_value(source, f"{name}.{key}", getattr(defaults, key), value)
        for key, value in table.items()
    }
    return cls(**values)


def config_from_dict(data: Mapping[str, Any], source: PathLike | None = None) -> StudyConfig:
    """A :class:`StudyConfig` from parsed TOML; unknown sections or keys are errors."""
    source_text = "" if source is None else os.fspath(source)
    where = source_text or None
    unknown = sorted(set(data) - {*SECTIONS, "name", "schema"})
    if unknown:
        raise HistactError(where, f"unknown section(s) or key(s): {', '.join(unknown)}")
    if data.get("schema", 1) != 1:
        raise HistactError(where, f"schema {data.get('schema')!r} is not supported (1)")
    sections = {
        ("import_" if name == "import" else name): _section(cls, data.get(name, {}), where, name)
        for name, cls in SECTIONS.items()
    }
    name = data.get("name", Path(source_text).stem if source_text else "study")
    base = str(Path(source_text).resolve().parent) if source_text else ""
    config = StudyConfig(name=str(name), base=base, source=source_text, **sections)
    check_config(config)
    return config


def read_config(path: PathLike = DEFAULT_CONFIG) -> StudyConfig:
    """Read a study config .toml (layout: ``configs/study_default.toml``)."""
    path = Path(path)
    if not path.is_file():
        raise HistactError(path, "no such file (a study config .toml)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"is not valid TOML ({error})") from None
    return config_from_dict(data, path)


def check_config(config: StudyConfig) -> None:
    """Refuse values no stage could use, before anything runs."""
    where = config.source or None
    subjects = config.subjects
    if subjects.source not in SUBJECT_SOURCES:
        raise HistactError(where, f"subjects.source must be one of {', '.join(SUBJECT_SOURCES)}")
    if subjects.source == "synthetic" and subjects.n < 1:
        raise HistactError(where, "subjects.n must be at least 1")
    if subjects.source == "folder" and not subjects.folder:
        raise HistactError(where, "subjects.folder is needed with subjects.source = 'folder'")
    if not config.trials.movements:
        raise HistactError(where, "trials.movements is empty: nothing to analyse")
    if len(config.scale.time_range) != 2 or config.scale.time_range[0] > config.scale.time_range[1]:
        raise HistactError(where, "scale.time_range must be [start, end] seconds, start <= end")
    for trial, window in config.scale.time_ranges.items():
        numbers = isinstance(window, tuple) and all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in window
        )
        if not numbers or len(window) not in (0, 2) or (window and window[0] > window[1]):
            raise HistactError(
                where,
                f"scale.time_ranges.{trial} must be [start, end] seconds with start <= end, "
                f"or [] for the whole trial, not {window!r}",
            )
    if not config.scale.static_trials:
        raise HistactError(where, "scale.static_trials is empty")
    if config.run.executor not in EXECUTORS:
        raise HistactError(where, f"run.executor must be one of {', '.join(EXECUTORS)}")
    if config.run.workers < 0:
        raise HistactError(where, "run.workers must be >= 0 (0: the number of CPUs)")
    if not 0 <= config.emg.band <= 1:
        raise HistactError(where, f"emg.band must be within [0, 1], not {config.emg.band}")
    for movement, papers in config.compare.pairs.items():
        if not isinstance(papers, tuple) or not all(isinstance(p, str) for p in papers):
            raise HistactError(where, f"compare.pairs.{movement} must be a list of muscle names")


# =============================================================================================
# Subjects and their trials
# =============================================================================================


@dataclass(frozen=True)
class SubjectSpec:
    """One subject's raw data: ``trials`` {trial name: C3D path}; mass and height if known."""

    id: str
    trials: dict[str, str]
    mass_kg: float | None = None
    height_m: float | None = None
    mass_source: str = ""


def _subject_sizes(folder: Path, subject: str, trials: Mapping[str, str]):
    """(mass, height, where from): subjects.json of the session, else a trial's .truth.json."""
    manifest = folder / "subjects.json"
    if manifest.is_file():
        entry = json.loads(manifest.read_text(encoding="utf-8")).get("subjects", {}).get(subject)
        if entry and "mass_kg" in entry:
            return float(entry["mass_kg"]), entry.get("height_m"), str(manifest)
    for path in trials.values():
        truth = Path(path).with_suffix(".truth.json")
        if truth.is_file():
            info = json.loads(truth.read_text(encoding="utf-8")).get("subject", {})
            if "mass_kg" in info:
                return float(info["mass_kg"]), info.get("height_m"), str(truth)
    return None, None, ""


def find_subjects(folder: PathLike, config: StudyConfig) -> list[SubjectSpec]:
    """The subjects of a folder ``<folder>/<subject>/<trial>.c3d`` (sorted by id)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise HistactError(folder, "no such folder (subjects as <folder>/<subject>/<trial>.c3d)")
    wanted = (
        set(config.trials.movements) | set(config.trials.mvic) | set(config.scale.static_trials)
    )
    subjects = []
    for directory in sorted(p for p in folder.iterdir() if p.is_dir()):
        if config.subjects.only and directory.name not in config.subjects.only:
            continue
        trials = {
            path.stem: str(path)
            for path in sorted(directory.glob("*.c3d"))
            if path.stem in wanted and not path.name.startswith(".")
        }
        if not trials:
            continue
        mass, height, where = _subject_sizes(folder, directory.name, trials)
        if directory.name in config.subjects.mass_kg:
            mass, where = float(config.subjects.mass_kg[directory.name]), "config"
        if directory.name in config.subjects.height_m:
            height = float(config.subjects.height_m[directory.name])
        subjects.append(SubjectSpec(directory.name, trials, mass, height, where))
    if not subjects:
        raise HistactError(folder, f"no subject folder holds any of the trials {sorted(wanted)}")
    return subjects


# =============================================================================================
# Task results
# =============================================================================================


def _error_text(error: BaseException) -> str:
    if isinstance(error, HistactError):
        return f"{error.source}: {error.message}" if error.source else error.message
    return f"{type(error).__name__}: {error}"


class _Stages:
    """Runs named stages, timing each; on failure remembers which stage failed."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self.current = ""

    def __call__(self, name: str):
        self.current = name
        return self

    def __enter__(self):
        self._started = clock.perf_counter()
        return self

    def __exit__(self, kind, error, tb):
        elapsed = clock.perf_counter() - self._started
        self.timings[self.current] = round(self.timings.get(self.current, 0.0) + elapsed, 4)
        return False


def _failure(subject: str, trial: str, stage: str, error: BaseException, timings=None) -> dict:
    return {
        "subject": subject,
        "trial": trial,
        "status": FAILED,
        "stage": stage,
        "error": _error_text(error),
        "traceback": "".join(traceback.format_exception(error)).strip().splitlines()[-12:],
        "timings_s": dict(timings or {}),
    }


def _write_json(path: Path, record: Mapping[str, Any]) -> None:
    text = json.dumps(record, indent=2, allow_nan=False, default=_json_default) + "\n"
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


# =============================================================================================
# Subject preparation: import, EMG, scaling
# =============================================================================================


def prepare_subject(spec: SubjectSpec, config: StudyConfig, out: str) -> dict[str, Any]:
    """Import every trial of a subject (movements, MVIC and static trials), normalize the EMG of
    the movement and MVIC trials and scale the model (a task).

    Returns ``{"subject", "trials": {name: record}, "model", "notes", "timings_s"}``; a trial
    that failed here has ``status = failed``; subject-level failures fail every movement."""
    from histact.emg import EmgSettings as ProcessingSettings
    from histact.emg import process_trials
    from histact.emg_bounds import DEFAULT_MUSCLE_MAP, load_muscle_map
    from histact.importer import import_trial, write_imported_trial
    from histact.io.c3d import read_c3d
    from histact.io.sto import write_sto

    subject_dir = Path(out) / spec.id
    trials: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    timings: dict[str, float] = {}
    imported = {}
    analysed = (*config.trials.mvic, *config.trials.movements)
    # Static trials that are only static (not movements): imported for scaling, nothing else.
    static_only = [t for t in config.scale.static_trials if t not in analysed]
    order = [t for t in dict.fromkeys((*analysed, *static_only)) if t in spec.trials]
    for name in (*config.trials.movements, *config.trials.mvic):
        if name not in spec.trials:
            trials[name] = {
                "subject": spec.id,
                "trial": name,
                "status": FAILED,
                "stage": "subjects",
                "error": f"no {name}.c3d for subject {spec.id}",
            }
    for name in order:
        started = clock.perf_counter()
        try:
            trial = read_c3d(
                spec.trials[name],
                frame=config.import_.frame,
                rotation=config.import_.rotation,
                unloaded_below_newtons=config.import_.unloaded_below_n,
            )
            result = import_trial(trial)
            write_imported_trial(subject_dir / name, result)
            imported[name] = result
            trials[name] = {
                "subject": spec.id,
                "trial": name,
                "status": OK,
                "source": spec.trials[name],
                "warnings": list(trial.warnings),
                "timings_s": {"import": round(clock.perf_counter() - started, 4)},
            }
        except Exception as error:
            trials[name] = _failure(spec.id, name, "import", error)
            trials[name]["source"] = spec.trials[name]

    def fail_movements(stage: str, error: BaseException) -> None:
        for name in config.trials.movements:
            if trials.get(name, {}).get("status") == OK:
                trials[name] = _failure(spec.id, name, stage, error, trials[name]["timings_s"])

    record = {"subject": spec.id, "trials": trials, "model": None, "notes": notes, "scale": None}
    record["mass_kg"], record["height_m"] = spec.mass_kg, spec.height_m
    record["mass_source"] = spec.mass_source
    if not any(trials[n]["status"] == OK for n in config.trials.movements if n in trials):
        record["timings_s"] = timings
        return record

    # EMG (section 2.2), normalized over every movement and MVIC trial that imported; a static
    # trial (quiet standing, EMG at baseline) is left out, so the normalization is the one of
    # the movement and MVIC trials alone, with or without a static trial in the session.
    emg_trials = {name: result for name, result in imported.items() if name in analysed}
    started = clock.perf_counter()
    try:
        missing = [n for n in (*config.trials.mvic, *config.trials.movements) if n not in imported]
        if missing:
            notes.append(
                f"EMG normalized without {', '.join(missing)} (not imported): min and max come "
                "from the other trials"
            )
        map_path = config.resolve(config.model.muscle_map)
        muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP if map_path == "default" else map_path)
        settings = ProcessingSettings(
            cutoff_hz=config.emg.cutoff_hz,
            order=config.emg.order,
            remove_offset=config.emg.remove_offset,
        )
        processed = process_trials(
            {name: result.analog for name, result in emg_trials.items()},
            muscle_map,
            settings,
            sources={name: spec.trials[name] for name in emg_trials},
        )
        for name, table in processed.trials.items():
            write_sto(subject_dir / name / "emg.sto", table)
        _write_json(
            subject_dir / "emg.json",
            {
                "histact_version": __version__,
                "settings": dataclasses.asdict(config.emg),
                "muscle_map": muscle_map.source,
                "channels": {
                    c: muscle_map.muscle_for_channel(c) for c in processed.normalization.channels
                },
                "normalization": processed.normalization.record(),
                "trials": sorted(processed.trials),
            },
        )
    except Exception as error:
        fail_movements("emg", error)
        record["timings_s"] = timings
        return record
    timings["emg"] = round(clock.perf_counter() - started, 4)

    # Scaling from the static trial, or the quiet standing at the start of a movement trial.
    started = clock.perf_counter()
    for name in static_only:
        trial = trials.get(name)
        if trial and trial["status"] != OK:
            notes.append(f"static trial {name} failed at {trial['stage']}: {trial['error']}")
    try:
        record["model"], scale_notes, record["scale"] = _scale(spec, config, imported, subject_dir)
        notes += scale_notes
    except Exception as error:
        fail_movements("scale", error)
    timings["scale"] = round(clock.perf_counter() - started, 4)
    record["timings_s"] = timings
    return record


def _scale(spec: SubjectSpec, config: StudyConfig, imported, subject_dir: Path):
    from histact.algorithms.scale import (
        default_setup,
        merge_marker_set,
        read_scale_setup,
        resolve_model_path,
        scale_subject,
    )
    from histact.model.osim import load_model, to_xml_string

    static = next((n for n in config.scale.static_trials if n in imported), None)
    if static is None:
        raise HistactError(
            None,
            f"none of the scale.static_trials ({', '.join(config.scale.static_trials)}) "
            "imported: no quiet standing to scale from",
        )
    if spec.mass_kg is None:
        raise HistactError(
            None,
            f"the mass of {spec.id} is unknown (no subjects.json or .truth.json; set "
            f"subjects.mass_kg.{spec.id} in the config)",
        )
    setup_path = config.resolve(config.model.scale_setup)
    setup = default_setup() if setup_path == "default" else read_scale_setup(setup_path)
    model_path = resolve_model_path(config.resolve(config.model.path))
    markers = imported[static].markers
    window = config.scale.window(static)
    if window is None:  # the whole trial
        first, last = float(markers.time[0]), float(markers.time[-1])
    else:
        first, last = window
    if static in config.trials.movements:
        kind = "quiet standing before the first movement"
        why = "no static trial imported: the quiet standing before the first movement"
    else:
        kind = "static trial"
        why = "the session's static (standing calibration) trial"
    skipped = config.scale.static_trials[: config.scale.static_trials.index(static)]
    setup = dataclasses.replace(
        setup,
        name=spec.id,
        model=str(model_path),
        mass=float(spec.mass_kg),
        height=spec.height_m,
        marker_file=str(subject_dir / static / "markers.trc"),
        placer_marker_file=str(subject_dir / static / "markers.trc"),
        time_range=window,
        placer_time_range=window,
    )
    model = load_model(model_path)
    if setup.marker_set_file:
        model = merge_marker_set(model, setup.marker_set_file)
    result = scale_subject(model, markers, setup, static_source=subject_dir / static)
    result = dataclasses.replace(
        result,
        inputs={"model": str(model_path), "static": str(subject_dir / static / "markers.trc")},
    )
    model_dir = subject_dir / MODEL_DIR
    model_file = model_dir / f"{spec.id}.osim"
    rms = None
    if result.placement is not None:
        rms = float(np.sqrt(np.mean(result.placement.marker_errors**2)))
    static_record = {
        "trial": static,
        "kind": kind,
        "time_range_s": [first, last],
        "whole_trial": window is None,
        "not_imported": list(skipped),
        "why": why,
        "marker_placer_rms_m": rms,
    }
    record = result.record()
    record["static_trial"] = static_record
    _write_json(model_dir / f"{spec.id}_scale.json", record)
    with atomic_write(model_file, "w", encoding="utf-8") as handle:
        handle.write(to_xml_string(result.model))
    notes = [
        f"scaled from {static} {first:g}–{last:g} s ({kind}"
        + (f"; {', '.join(skipped)} not imported" if skipped else "")
        + f"), mass {spec.mass_kg:g} kg ({spec.mass_source or 'config'})"
    ]
    if rms is not None:
        notes[0] += (
            f"; marker placer: generic markers {1000 * rms:.1f} mm RMS from the measured ones "
            "in the fitted pose, then moved onto them"
        )
    return str(model_file), notes + list(result.notes), static_record


# =============================================================================================
# One movement trial: ik -> id -> so -> history -> compare
# =============================================================================================


def process_trial(subject: str, trial: str, model_file: str, config: StudyConfig, out: str):
    """IK, ID, SO (EMG-bounded), history and compare for one imported trial (a task).

    Returns the trial record: status, timings, outputs and, when it succeeded, ``rows`` (the
    :class:`histact.evaluation.compare.ComparisonRow` s) and ``series`` (for the figures)."""
    stages = _Stages()
    try:
        return _process_trial(subject, trial, model_file, config, Path(out), stages)
    except Exception as error:
        return _failure(subject, trial, stages.current, error, stages.timings)


def _process_trial(subject, trial, model_file, config: StudyConfig, out: Path, stages: _Stages):
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
    from histact.algorithms.inverse_kinematics import IKTasks, inverse_kinematics, read_ik_tasks
    from histact.algorithms.static_optimization import (
        read_reserves,
        static_optimization,
        write_static_optimization,
    )
    from histact.emg_bounds import DEFAULT_MUSCLE_MAP, emg_activation_bounds, load_muscle_map
    from histact.evaluation.compare import compare_trial, muscle_pairs
    from histact.history import read_histact_so, run_history, write_history
    from histact.io.external_loads import write_external_loads
    from histact.io.sto import read_sto, write_sto
    from histact.io.trc import read_trc
    from histact.model.osim import load_model

    trial_dir = out / subject / trial
    with stages("ik"):
        model = load_model(model_file)
        markers = read_trc(trial_dir / "markers.trc")
        weights_path = config.resolve(config.ik.weights)
        tasks = read_ik_tasks(weights_path) if weights_path else IKTasks({})
        kinematics = inverse_kinematics(
            model,
            markers,
            weights=tasks.marker_weights,
            coordinate_tasks=tasks.coordinate_tasks,
            max_iterations=config.ik.max_iterations,
            step_tolerance=config.ik.step_tolerance,
            source=trial_dir / "markers.trc",
        )
        coordinates = kinematics.coordinates_table()
        write_sto(trial_dir / "ik.mot", coordinates)
        write_sto(trial_dir / "ik_marker_errors.sto", kinematics.marker_errors_table())
        _write_json(
            trial_dir / "ik.mot.json",
            {
                "command": "ik (histact study)",
                "histact_version": __version__,
                "model": model_file,
                "markers": str(trial_dir / "markers.trc"),
                "parameters": kinematics.parameters,
                "markers_tracked": list(kinematics.marker_names),
                "model_markers_absent": list(kinematics.markers_absent),
                "warnings": list(kinematics.warnings),
                "marker_error_rms_m": {
                    "mean": float(np.mean(kinematics.marker_error_rms)),
                    "max": float(np.max(kinematics.marker_error_rms)),
                },
                "frames_not_converged": int(np.sum(kinematics.status != "converged")),
            },
        )

    with stages("so"):  # its inputs first: a bad EMG file fails the so stage
        map_path = config.resolve(config.model.muscle_map)
        muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP if map_path == "default" else map_path)
        emg_path = trial_dir / "emg.sto"
        emg = read_sto(emg_path)
    lowpass = config.id.lowpass_hz if config.id.lowpass_hz > 0 else None

    with stages("id"):
        dynamics = generalized_forces_for_trial(
            model,
            coordinates,
            read_sto(trial_dir / "grf.mot"),
            "auto",
            lowpass_hz=lowpass,
            coordinates_source=trial_dir / "ik.mot",
            grf_source=trial_dir / "grf.mot",
        )
        write_sto(trial_dir / "id.sto", dynamics.table())
        if dynamics.assignment is not None:
            write_sto(trial_dir / "id_loads.mot", dynamics.assignment.table)
            write_external_loads(
                trial_dir / "id_loads.xml",
                dataclasses.replace(dynamics.assignment.loads, datafile="id_loads.mot"),
            )
        _write_json(
            trial_dir / "id.sto.json",
            {
                "command": "id (histact study)",
                "histact_version": __version__,
                "model": model_file,
                "coordinates": str(trial_dir / "ik.mot"),
                "grf": str(trial_dir / "grf.mot"),
                "loads": "auto",
                "parameters": dynamics.parameters,
                "residuals": dynamics.residual_summary(),
                "plate_assignment": None
                if dynamics.assignment is None
                else dynamics.assignment.record(),
            },
        )

    with stages("so"):
        motion = dynamics.motion
        bounds = None
        if config.emg.bounds:
            bounds = emg_activation_bounds(
                emg,
                motion.time,
                muscle_map,
                model.muscle_names,
                band=config.emg.band,
                emg_source=emg_path,
                model_name=model.name,
            )
        reserves = config.so.reserves
        if reserves != "auto":
            reserves = read_reserves(config.resolve(reserves), model)
        optimization = static_optimization(
            model,
            motion.time,
            motion.q,
            motion.qdot,
            dynamics.forces,
            reserves=reserves,
            cost=config.so.cost,
            exponent=config.so.exponent,
            emg=bounds,
            passive=config.so.passive,
            specific_tension=config.so.specific_tension,
            source=os.fspath(trial_dir / "ik.mot"),
        )
        optimization.report.setdefault("parameters", {})["inverse_dynamics"] = dynamics.parameters
        inputs = {
            "command": "so (histact study)",
            "model": model_file,
            "coordinates": str(trial_dir / "ik.mot"),
            "grf": str(trial_dir / "grf.mot"),
            "loads": "auto",
            "emg": str(emg_path) if config.emg.bounds else None,
            "emg_band": config.emg.band if config.emg.bounds else None,
            "lowpass_hz": lowpass,
        }
        write_static_optimization(trial_dir / "so", optimization, inputs)
    so_report = optimization.report

    with stages("history"):
        so_input = read_histact_so(trial_dir / "so")
        params = dict(config.history.params)
        history = run_history(config.history.plugin, so_input.table, params)
        write_history(
            trial_dir / "history",
            history,
            so_input,
            requested=[f"{k}={v}" for k, v in params.items()],
        )

    with stages("compare"):
        from histact.evaluation.compare import PAPER_PAIRS, movement_of

        movement = movement_of(trial)
        papers = config.compare.pairs.get(movement) or PAPER_PAIRS.get(movement)
        if not papers:
            papers = tuple(dict.fromkeys(key.rsplit("_", 1)[0] for key in muscle_map.muscles))
        pairs = muscle_pairs(
            muscle_map.muscles,
            {label: muscle_map.muscle_for_channel(label) for label in emg.labels},
            papers,
            config.compare.sides,
            source=emg_path,
        )
        rows, series = compare_trial(
            so_input.table.time,
            so_input.table.muscles,
            so_input.table.activation,
            history.activation_mod,
            emg.time,
            emg.labels,
            emg.data,
            pairs,
            subject=subject,
            trial=trial,
            movement=movement,
            emg_source=emg_path,
        )
        if tuple(history.muscles) != tuple(so_input.table.muscles):
            raise HistactError(trial_dir / "history", "muscles differ from so/activation.sto")
    flagged = so_report.get("flagged_frames", [])
    without_muscles = set(so_report.get("coordinates_without_muscles", []))
    peaks = {  # CoordinateActuators by coordinate; point/torque actuators by name
        getattr(reserve, "coordinate", reserve.name): float(
            np.max(np.abs(optimization.reserve_forces[:, j]))
        )
        for j, reserve in enumerate(optimization.reserves)
        if getattr(reserve, "coordinate", None) not in without_muscles
        and optimization.reserve_forces.size
    }
    largest = dict(sorted(peaks.items(), key=lambda item: -item[1])[:3])
    return {
        "subject": subject,
        "trial": trial,
        "movement": movement,
        "status": OK,
        "frames": int(so_input.table.time.size),
        "timings_s": stages.timings,
        "ik_marker_error_rms_max_m": float(np.max(kinematics.marker_error_rms)),
        "id_residuals": {
            k: v for k, v in dynamics.residual_summary().items() if k.startswith("residual_")
        },
        "so_flagged_frames": len(flagged),
        "so_flag_reasons": sorted({r for f in flagged for r in f.get("reasons", [])}),
        "so_largest_reserves_on_muscle_coordinates": largest,
        "history_clip_fraction": {m: history.clip_fraction[m] for m in [p.muscle for p in pairs]},
        "rmse": {
            p.label: {"A": r.rmse_A, "A_mod": r.rmse_Amod} for p, r in zip(pairs, rows, strict=True)
        },
        "outputs": str(trial_dir),
        "rows": rows,
        "series": series,
    }


# =============================================================================================
# Running tasks: concurrent.futures or Dask
# =============================================================================================


class _Runner:
    """Submit tasks and collect results as they finish, on the configured executor."""

    def __init__(self, executor: str, workers: int, dask_address: str, dask_processes: bool):
        self.kind = executor
        self.workers = workers or os.cpu_count() or 1
        self.dask_address = dask_address
        self.dask_processes = dask_processes
        self._pool = None
        self._client = None
        self._cluster = None
        self._saved_environment: dict[str, str | None] = {}
        self.description = executor

    def __enter__(self) -> _Runner:
        # One BLAS/OpenMP thread per worker process: the workers already fill the CPUs.
        # Worker processes inherit the environment when they start (during this runner's
        # lifetime); this process's own numpy is loaded already and keeps its threads.
        self._saved_environment = {name: os.environ.get(name) for name in THREAD_VARIABLES}
        if self.kind == "process" or (self.kind == "dask" and self.dask_processes):
            for name in THREAD_VARIABLES:
                os.environ.setdefault(name, "1")
        if self.kind == "process":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # spawn: no fork of a process that may hold threads (BLAS, Dask, OpenSim).
            context = multiprocessing.get_context("spawn")
            self._pool = ProcessPoolExecutor(self.workers, mp_context=context)
            self.description = f"process pool, {self.workers} worker(s)"
        elif self.kind == "thread":
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.workers)
            self.description = f"thread pool, {self.workers} worker(s)"
        elif self.kind == "dask":
            try:
                from dask.distributed import Client, LocalCluster
            except ImportError as error:  # pragma: no cover - the dask extra is not installed
                raise HistactError(
                    "--dask", "needs dask[distributed] (pip install 'histact[dask]')"
                ) from error
            if self.dask_address:
                self._client = Client(self.dask_address)
                self.description = f"Dask cluster at {self.dask_address}"
            else:
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=self.dask_processes,
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
                kind = "processes" if self.dask_processes else "threads, in process"
                self.description = f"Dask LocalCluster, {self.workers} worker(s) ({kind})"
        return self

    def __exit__(self, *exc) -> None:
        try:
            if self._pool is not None:
                self._pool.shutdown(wait=True, cancel_futures=True)
            if self._client is not None:
                self._client.close()
            if self._cluster is not None:
                self._cluster.close()
        finally:
            for name, value in self._saved_environment.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value

    def map_unordered(
        self, function: Callable, calls: Iterable[tuple]
    ) -> Iterator[tuple[tuple, Any, BaseException | None]]:
        """``function(*args)`` for each ``args``; yields ``(args, result, error)`` as each
        finishes (``error`` is set when the task itself could not run or return)."""
        calls = list(calls)
        if self.kind == "serial" or not calls:
            for args in calls:
                try:
                    yield args, function(*args), None
                except Exception as error:
                    yield args, None, error
            return
        if self.kind == "dask":
            from dask.distributed import as_completed

            futures = {self._client.submit(function, *args, pure=False): args for args in calls}
            for future in as_completed(list(futures)):
                try:
                    yield futures[future], future.result(), None
                except Exception as error:
                    yield futures[future], None, error
            return
        from concurrent.futures import as_completed

        futures = {self._pool.submit(function, *args): args for args in calls}
        for future in as_completed(futures):
            try:
                yield futures[future], future.result(), None
            except Exception as error:
                yield futures[future], None, error


# =============================================================================================
# The study
# =============================================================================================


@dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` did: the per-trial records, the comparisons and the files."""

    out: Path
    trials: tuple[dict[str, Any], ...]
    rows: tuple
    summary: tuple
    report_files: tuple[str, ...]
    record: dict[str, Any]

    @property
    def succeeded(self) -> list[dict[str, Any]]:
        return [t for t in self.trials if t["status"] == OK]

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [t for t in self.trials if t["status"] != OK]

    @property
    def exit_code(self) -> int:
        """0 when at least one movement trial succeeded (failures are warnings), else 1."""
        return 0 if self.succeeded else 1


def _subjects(config: StudyConfig, out: Path, progress) -> tuple[list[SubjectSpec], dict]:
    if config.subjects.source == "synthetic":
        from histact.subjects.synthetic import generate_subjects

        raw = out / RAW_DIR
        generate_subjects(raw, n_subjects=config.subjects.n, seed=config.subjects.seed)
        progress(f"generated {config.subjects.n} synthetic subject(s) (seed "
                 f"{config.subjects.seed}) in {raw}")  # fmt: skip
        info = {"source": "synthetic", "folder": str(raw)}
        # Only the subjects generated now (an earlier, larger run may have left others).
        generated = {f"S{index:02d}" for index in range(1, config.subjects.n + 1)}
        return [s for s in find_subjects(raw, config) if s.id in generated], info
    folder = Path(config.resolve(config.subjects.folder))
    return find_subjects(folder, config), {"source": "folder", "folder": str(folder)}


def _environment() -> dict[str, str]:
    import scipy

    return {
        "histact": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
    }


def _public(record: Mapping[str, Any]) -> dict[str, Any]:
    """A trial record without its in-memory arrays (for study.json)."""
    return {k: v for k, v in record.items() if k not in ("rows", "series")}


def run_study(
    config: StudyConfig,
    out: PathLike,
    *,
    progress: Callable[[str], None] | None = None,
) -> StudyResult:
    """Run the study (module docstring) into ``out``; returns a :class:`StudyResult`.

    Raises :class:`HistactError` only for what stops the whole study before it starts (a bad
    config, model, muscle map or plug-in, no subjects); everything per subject or trial is
    caught and recorded."""
    from histact.algorithms.scale import resolve_model_path
    from histact.emg_bounds import DEFAULT_MUSCLE_MAP, load_muscle_map
    from histact.evaluation.compare import summarize
    from histact.evaluation.report import write_report
    from histact.model.osim import load_model
    from histact.plugins.base import get_plugin

    progress = progress or (lambda message: None)
    started = clock.perf_counter()
    out = Path(out)
    check_config(config)
    # Fail early, before anything is written, on what every trial needs.
    model_path = resolve_model_path(config.resolve(config.model.path))
    load_model(model_path)
    map_path = config.resolve(config.model.muscle_map)
    load_muscle_map(DEFAULT_MUSCLE_MAP if map_path == "default" else map_path)
    plugin = get_plugin(config.history.plugin)
    resolved_params = plugin.resolve(dict(config.history.params))
    if out.exists() and not out.is_dir():
        raise HistactError(out, "exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    subjects, subjects_info = _subjects(config, out, progress)
    timings["subjects"] = round(clock.perf_counter() - started, 3)
    progress(f"{len(subjects)} subject(s): {', '.join(s.id for s in subjects)}")

    n_tasks = len(subjects) * len(config.trials.movements)
    workers = config.run.workers or min(os.cpu_count() or 1, max(n_tasks, 1))
    prepared: dict[str, dict[str, Any]] = {}
    records: dict[tuple[str, str], dict[str, Any]] = {}
    runner = _Runner(
        config.run.executor, workers, config.run.dask_address, config.run.dask_processes
    )
    with runner:
        progress(f"running on {runner.description}")
        phase = clock.perf_counter()
        calls = [(spec, config, str(out)) for spec in subjects]
        for (spec, *_), result, error in runner.map_unordered(prepare_subject, calls):
            if error is not None:
                result = {"subject": spec.id, "model": None, "notes": [], "trials": {},
                          "scale": None}  # fmt: skip
                for name in config.trials.movements:
                    result["trials"][name] = _failure(spec.id, name, "prepare", error)
            prepared[spec.id] = result
            ok = [n for n, t in result["trials"].items() if t["status"] == OK]
            progress(f"{spec.id}: imported/prepared {len(ok)} trial(s); model "
                     f"{'scaled' if result['model'] else 'NOT scaled'}")  # fmt: skip
        timings["prepare_subjects"] = round(clock.perf_counter() - phase, 3)

        phase = clock.perf_counter()
        calls = []
        for spec in subjects:
            subject = prepared[spec.id]
            for name in config.trials.movements:
                trial = subject["trials"].get(name)
                if trial and trial["status"] == OK and subject["model"]:
                    calls.append((spec.id, name, subject["model"], config, str(out)))
                elif trial:
                    records[(spec.id, name)] = trial
        progress(f"{len(calls)} trial(s) to run")
        for (subject, name, *_), result, error in runner.map_unordered(process_trial, calls):
            if error is not None:
                result = _failure(subject, name, "worker", error)
            before = prepared[subject]["trials"][name].get("timings_s", {})
            result["timings_s"] = {**before, **result.get("timings_s", {})}
            records[(subject, name)] = result
            if result["status"] == OK:
                seconds = sum(result["timings_s"].values())
                progress(f"{subject} {name}: ok ({seconds:.1f} s)")
            else:
                progress(f"{subject} {name}: FAILED at {result['stage']}: {result['error']}")
        timings["trials"] = round(clock.perf_counter() - phase, 3)

    ordered = [
        records[(spec.id, name)]
        for spec in subjects
        for name in config.trials.movements
        if (spec.id, name) in records
    ]
    rows = [row for record in ordered if record["status"] == OK for row in record["rows"]]
    summary = summarize(rows)
    examples = {}
    for record in ordered:
        if record["status"] == OK and record["movement"] not in examples:
            examples[record["movement"]] = record["series"]
    failures = [
        {k: record.get(k, "") for k in ("subject", "trial", "stage", "error")}
        for record in ordered
        if record["status"] != OK
    ]
    mvic_failures = [
        {k: t.get(k, "") for k in ("subject", "trial", "stage", "error")}
        for subject in prepared.values()
        for name, t in subject["trials"].items()
        if name in config.trials.mvic and t["status"] != OK
    ]
    notes = [
        f"{subject['subject']}: {note}"
        for subject in prepared.values()
        for note in subject["notes"]
    ]
    if config.emg.bounds:
        notes.append(
            f"static optimization bounded every mapped muscle's activation to EMG ± "
            f"{config.emg.band:g} (seed 001 section 2.3), so RMSE(EMG − A) is at most about "
            f"{config.emg.band:g} wherever the band is feasible"
        )
    for record in ordered:
        if record["status"] == OK and record["so_flagged_frames"]:
            reserves = record["so_largest_reserves_on_muscle_coordinates"]
            largest = ", ".join(f"{c} {v:.1f}" for c, v in reserves.items())
            notes.append(
                f"{record['subject']} {record['trial']}: static optimization flagged "
                f"{record['so_flagged_frames']} of {record['frames']} frames "
                f"({', '.join(record['so_flag_reasons'])}); largest reserves on muscle-crossed "
                f"coordinates (N·m or N): {largest or 'none'}"
            )
    for failure in mvic_failures:
        notes.append(
            f"MVIC trial {failure['subject']} {failure['trial']} failed at {failure['stage']}: "
            f"{failure['error']}"
        )
    parameters = config.record()
    parameters["history"]["resolved_params"] = resolved_params.as_dict()
    parameters["run"]["description"] = runner.description

    phase = clock.perf_counter()
    timings_total = {**timings, "total_before_report": round(clock.perf_counter() - started, 3)}
    report_files = write_report(
        out / REPORT_DIR,
        rows=rows,
        summary=summary,
        examples=examples,
        failures=failures + mvic_failures,
        parameters=parameters,
        notes=notes,
        timings=timings_total,
        title=f"histact study {config.name}: EMG vs A and A_mod",
    )
    timings["report"] = round(clock.perf_counter() - phase, 3)
    timings["total"] = round(clock.perf_counter() - started, 3)

    record = {
        "histact_version": __version__,
        "created_unix_s": round(clock.time(), 3),
        "environment": _environment(),
        "config": parameters,
        "subjects_source": subjects_info,
        "subjects": {
            spec.id: {
                "mass_kg": spec.mass_kg,
                "height_m": spec.height_m,
                "mass_source": spec.mass_source,
                "trials_found": spec.trials,
                "model": prepared[spec.id].get("model"),
                "scale": prepared[spec.id].get("scale"),
                "static": {
                    name: _public(t)
                    for name, t in prepared[spec.id]["trials"].items()
                    if name in config.scale.static_trials
                    and name not in (*config.trials.movements, *config.trials.mvic)
                },
                "notes": prepared[spec.id].get("notes", []),
                "timings_s": prepared[spec.id].get("timings_s", {}),
                "mvic": {
                    name: _public(t)
                    for name, t in prepared[spec.id]["trials"].items()
                    if name in config.trials.mvic
                },
            }
            for spec in subjects
        },
        "trials": [_public(r) for r in ordered],
        "counts": {
            "trials": len(ordered),
            "succeeded": sum(1 for r in ordered if r["status"] == OK),
            "failed": sum(1 for r in ordered if r["status"] != OK),
        },
        "summary": [_nan_free(s.as_dict()) for s in summary],
        "report": {"directory": str(out / REPORT_DIR), "files": list(report_files)},
        "timings_s": timings,
        "exit_code_rule": "0 if at least one movement trial succeeded (failures are warnings), "
        "1 if none did",
    }
    _write_json(out / STUDY_FILE, _nan_free(record))
    result = StudyResult(out, tuple(ordered), tuple(rows), tuple(summary), report_files, record)
    return result


def _nan_free(value):
    """JSON has no NaN: NaN and infinities become null."""
    if isinstance(value, dict):
        return {k: _nan_free(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_nan_free(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


__all__ = [
    "DEFAULT_CONFIG",
    "StudyConfig",
    "StudyResult",
    "config_from_dict",
    "find_subjects",
    "prepare_subject",
    "process_trial",
    "read_config",
    "run_study",
]
