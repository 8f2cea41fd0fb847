"""A whole study in one call: subjects through every stage to a report (``histact study``).

:func:`run_study` reads a :class:`StudyConfig` (TOML, ``configs/study_default.toml``) and runs,
per subject (section numbers of Kosterina et al. 2013, seed 001):

1. **subjects**: synthetic ones (:func:`histact.subjects.synthetic.generate_subjects`, into
   ``DIR/raw``) or a folder ``<folder>/<subject>/<trial>.c3d``;
2. **import** every trial (the movements and the MVIC trials): ``DIR/<subject>/<trial>/``
   ``markers.trc``, ``grf.mot``, ``analog.sto``, ``trial.json``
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
import logging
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
from histact.progress import track
from histact.provenance import nan_free, write_json
from histact.resources import DEFAULT_STUDY_CONFIG
from histact.settings import SettingError, Settings, setting
from histact.stages.compare import CompareSettings
from histact.stages.emg import EmgSettings
from histact.stages.history import HistorySettings
from histact.stages.id import IDSettings
from histact.stages.ik import IKSettings
from histact.stages.import_trial import ImportSettings
from histact.stages.report import ReportSettings
from histact.stages.so import SOSettings
from histact.subjects.settings import PILOT_TRIALS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PathLike = str | os.PathLike[str]
DEFAULT_CONFIG = DEFAULT_STUDY_CONFIG
EXECUTORS = ("process", "thread", "serial", "dask")
SUBJECT_SOURCES = ("synthetic", "folder")
STUDY_FILE = "study.json"
LOG_FILE = "study.log"
REPORT_DIR = "report"
RAW_DIR = "raw"
MODEL_DIR = "model"
OK, FAILED = "ok", "failed"
#: Thread-count variables of OpenBLAS, MKL and OpenMP, set to 1 for worker processes.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "OMP_NUM_THREADS")
log = logging.getLogger(__name__)


# =============================================================================================
# Configuration: the study's own sections, and the stages' Settings
# =============================================================================================


@dataclass(frozen=True)
class ModelConfig(Settings):
    """The generic model and what goes with it."""

    section = "model"

    path: str = setting(
        "default", "the generic model: 'default' (histact's default model) or an .osim file"
    )
    scale_setup: str = setting(
        "default",
        "'default' (the default model's Plug-in-Gait setup) or a ScaleTool .xml / histact .toml",
    )
    muscle_map: str = setting(
        "default", "'default' (the default model's map) or a muscle map .toml"
    )


@dataclass(frozen=True)
class SubjectsConfig(Settings):
    """Where the subjects come from: ``synthetic`` (``n`` subjects from ``seed``) or
    ``folder`` (``<folder>/<subject>/<trial>.c3d``)."""

    section = "subjects"

    source: str = setting("synthetic", "synthetic or folder", choices=SUBJECT_SOURCES)
    n: int = setting(
        7, "synthetic subjects to make (the cohort size of Kosterina et al. 2013)", minimum=1
    )
    seed: int = setting(0, "random seed of the synthetic subjects", minimum=0)
    folder: str = setting("", "the session folder, <folder>/<subject>/<trial>.c3d")
    only: tuple[str, ...] = setting((), "subject ids to keep (none given: all)")
    mass_kg: dict[str, float] = setting(
        {}, "mass per subject id, for folders without subjects.json or .truth.json", unit="kg"
    )
    height_m: dict[str, float] = setting({}, "height per subject id (recorded only)", unit="m")

    def check(self) -> None:
        if self.source == "folder" and not self.folder:
            raise SettingError(self.key("folder"), "is needed with subjects.source = 'folder'")


@dataclass(frozen=True)
class TrialsConfig(Settings):
    """Trial names (C3D file stems): the movements analysed, those of them a subject may lack
    (``optional``: missing, they are not failures) and the MVIC trials that only feed the EMG
    normalization."""

    section = "trials"

    movements: tuple[str, ...] = setting(
        ("heel_raise_01", "squat_01", *PILOT_TRIALS),
        "analysed: ik -> id -> so -> history -> compare",
    )
    optional: tuple[str, ...] = setting(
        PILOT_TRIALS, "movements a subject may lack (the pilot subject's squats): not failures"
    )
    mvic: tuple[str, ...] = setting(
        ("mvic_plantarflexion", "mvic_dorsiflexion", "mvic_knee_extension"),
        "MVIC trials: EMG normalization only",
    )

    def check(self) -> None:
        if not self.movements:
            raise SettingError(self.key("movements"), "is empty: nothing to analyse")


@dataclass(frozen=True)
class StudyScaleConfig(Settings):
    """Which trial and window the model is scaled from: the first of ``static_trials`` that
    imported, averaged over ``time_ranges[trial]`` when given (``[]``: the whole trial), else
    ``time_range`` (the quiet standing before a movement trial's first movement). The scale
    setup itself is ``model.scale_setup``."""

    section = "scale"

    static_trials: tuple[str, ...] = setting(
        ("static_01", "heel_raise_01", "squat_01"), "trials to scale from, in order of preference"
    )
    time_range: tuple[float, float] = setting(
        (0.0, 0.8), "window of a trial without an entry in time_ranges", unit="s"
    )
    time_ranges: dict[str, tuple[float, ...]] = setting(
        {"static_01": (0.2, 1.8)}, "window per trial ([] = the whole trial)", unit="s"
    )

    def check(self) -> None:
        if not self.static_trials:
            raise SettingError(self.key("static_trials"), "is empty")
        if self.time_range[0] > self.time_range[1]:
            raise SettingError(self.key("time_range"), "must be [start, end] with start <= end")
        for trial, window in self.time_ranges.items():
            if len(window) not in (0, 2) or (window and window[0] > window[1]):
                raise SettingError(
                    f"{self.key('time_ranges')}.{trial}",
                    "must be [start, end] seconds with start <= end, or [] for the whole "
                    f"trial, not {list(window)!r}",
                )

    def window(self, trial: str) -> tuple[float, float] | None:
        """The time range (s) to scale from in ``trial``; ``None``: the whole trial."""
        window = self.time_ranges.get(trial, self.time_range)
        return (float(window[0]), float(window[1])) if window else None


@dataclass(frozen=True)
class RunConfig(Settings):
    """How the tasks run."""

    section = "run"

    executor: str = setting(
        "process", "process, thread, serial or dask (histact study --dask)", choices=EXECUTORS
    )
    workers: int = setting(0, "parallel workers (0: one per CPU, at most one per task)", minimum=0)
    dask_address: str = setting("", "a Dask scheduler's address ('': a LocalCluster)")
    dask_processes: bool = setting(
        True, "LocalCluster workers as processes (false: threads of this process)"
    )


#: The study config's sections, in the order of the file: the study's own and the stages'.
SECTIONS: dict[str, type[Settings]] = {
    "model": ModelConfig,
    "subjects": SubjectsConfig,
    "trials": TrialsConfig,
    "import": ImportSettings,
    "emg": EmgSettings,
    "scale": StudyScaleConfig,
    "ik": IKSettings,
    "id": IDSettings,
    "so": SOSettings,
    "history": HistorySettings,
    "compare": CompareSettings,
    "report": ReportSettings,
    "run": RunConfig,
}
#: Settings that hold file paths, resolved against the config file's folder.
PATH_FIELDS = {("model", "path"), ("model", "scale_setup"), ("model", "muscle_map"),
               ("subjects", "folder"), ("ik", "weights"), ("so", "reserves")}  # fmt: skip


def _attribute(name: str) -> str:
    return "import_" if name == "import" else name


@dataclass(frozen=True)
class StudyConfig:
    """A study: one Settings per section (:data:`SECTIONS`), every parameter named and
    defaulted in exactly one place; :meth:`record` is what study.json holds. Relative paths
    in the file are relative to its folder (``base``)."""

    name: str = "study"
    base: str = ""
    source: str = ""
    model: ModelConfig = field(default_factory=ModelConfig)
    subjects: SubjectsConfig = field(default_factory=SubjectsConfig)
    trials: TrialsConfig = field(default_factory=TrialsConfig)
    import_: ImportSettings = field(default_factory=ImportSettings)
    emg: EmgSettings = field(default_factory=EmgSettings)
    scale: StudyScaleConfig = field(default_factory=StudyScaleConfig)
    ik: IKSettings = field(default_factory=IKSettings)
    id: IDSettings = field(default_factory=IDSettings)
    so: SOSettings = field(default_factory=SOSettings)
    history: HistorySettings = field(default_factory=HistorySettings)
    compare: CompareSettings = field(default_factory=CompareSettings)
    report: ReportSettings = field(default_factory=ReportSettings)
    run: RunConfig = field(default_factory=RunConfig)

    def section(self, name: str) -> Settings:
        return getattr(self, _attribute(name))

    def replace(self, section: str, **changes) -> StudyConfig:
        """A copy with fields of one section changed (e.g. ``replace("subjects", n=2)``)."""
        updated = dataclasses.replace(self.section(section), **changes)
        return dataclasses.replace(self, **{_attribute(section): updated})

    def resolve(self, value: str) -> str:
        """A path of the config: ``default`` and ``""`` stay; relative paths are taken from
        ``base``."""
        if not value or value in ("default", "auto", "none") or Path(value).is_absolute():
            return value
        return str(Path(self.base or ".") / value)

    def resolved(self, section: str) -> Settings:
        """The section's settings with its file paths resolved (what the stage receives)."""
        settings = self.section(section)
        changes = {
            key: self.resolve(getattr(settings, key))
            for where, key in PATH_FIELDS
            if where == section
        }
        return dataclasses.replace(settings, **changes) if changes else settings

    def record(self) -> dict[str, Any]:
        record: dict[str, Any] = {"name": self.name, "config_file": self.source}
        for name in SECTIONS:
            record[name] = self.section(name).to_dict()
        return record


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
        _attribute(name): cls.from_mapping(data.get(name, {}), where)
        for name, cls in SECTIONS.items()
    }
    name = data.get("name", Path(source_text).stem if source_text else "study")
    base = str(Path(source_text).resolve().parent) if source_text else ""
    return StudyConfig(name=str(name), base=base, source=source_text, **sections)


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
    """Checks across sections, before anything runs (each section checked itself already)."""
    for movement, papers in config.compare.pairs.items():
        if not papers:
            raise HistactError(config.source or None, f"compare.pairs.{movement} is empty")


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


# =============================================================================================
# Subject preparation: import, EMG, scaling
# =============================================================================================


def _muscle_map(config: StudyConfig) -> str | None:
    path = config.resolve(config.model.muscle_map)
    return None if path == "default" else path


def prepare_subject(spec: SubjectSpec, config: StudyConfig, out: str) -> dict[str, Any]:
    """Import every trial of a subject (movements, MVIC and static trials), normalize the EMG of
    the movement and MVIC trials and scale the model (a task): the stages' ``run`` and
    ``write``, as ``histact import``, ``histact emg`` and ``histact scale`` do.

    Returns ``{"subject", "trials": {name: record}, "model", "notes", "timings_s"}``; a trial
    that failed here has ``status = failed``; subject-level failures fail every movement."""
    from histact.stages import emg, import_trial

    subject_dir = Path(out) / spec.id
    trials: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    timings: dict[str, float] = {}
    imported: dict[str, Any] = {}
    analysed = (*config.trials.mvic, *config.trials.movements)
    # Static trials that are only static (not movements): imported for scaling, nothing else.
    static_only = [t for t in config.scale.static_trials if t not in analysed]
    order = [t for t in dict.fromkeys((*analysed, *static_only)) if t in spec.trials]
    for name in (*config.trials.movements, *config.trials.mvic):
        if name not in spec.trials and name not in config.trials.optional:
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
            result = import_trial.run(spec.trials[name], config.import_)
            result.write(subject_dir / name)
            imported[name] = result
            trials[name] = {
                "subject": spec.id,
                "trial": name,
                "status": OK,
                "source": spec.trials[name],
                "warnings": list(result.warnings),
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
    started = clock.perf_counter()
    try:
        missing = [
            n
            for n in analysed
            if n not in imported and (n in spec.trials or n not in config.trials.optional)
        ]
        if missing:
            notes.append(
                f"EMG normalized without {', '.join(missing)} (not imported): min and max come "
                "from the other trials"
            )
        files = {n: subject_dir / n / "analog.sto" for n in imported if n in analysed}
        processed = emg.run(emg.EmgInputs(files, _muscle_map(config)), config.emg)
        processed.write(subject_dir)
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
    """The scale stage on the subject's static trial (or a movement's quiet standing)."""
    from histact.stages import scale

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
    markers = imported[static].markers
    window = config.scale.window(static)
    first, last = window or (float(markers.time[0]), float(markers.time[-1]))
    if static in config.trials.movements:
        kind = "quiet standing before the first movement"
        why = "no static trial imported: the quiet standing before the first movement"
    else:
        kind = "static trial"
        why = "the session's static (standing calibration) trial"
    skipped = config.scale.static_trials[: config.scale.static_trials.index(static)]
    setup = config.resolve(config.model.scale_setup)
    settings = scale.ScaleSettings(
        setup="" if setup == "default" else setup,
        mass_kg=float(spec.mass_kg),
        height_m=spec.height_m,
        time_range=(first, last),
        name=spec.id,
    )
    model_path = config.resolve(config.model.path)
    result = scale.run(
        scale.ScaleInputs(model_path, subject_dir / static / "markers.trc"), settings
    )
    rms = None
    if result.solution.placement is not None:
        rms = float(np.sqrt(np.mean(result.solution.placement.marker_errors**2)))
    static_record = {
        "trial": static,
        "kind": kind,
        "time_range_s": [first, last],
        "whole_trial": window is None,
        "not_imported": list(skipped),
        "why": why,
        "marker_placer_rms_m": rms,
    }
    model_file = subject_dir / MODEL_DIR / f"{spec.id}.osim"
    result = dataclasses.replace(result, extra={"static_trial": static_record})
    result.write(model_file.parent, model_file.name)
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
    return str(model_file), notes + list(result.solution.notes), static_record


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
    """The stages' ``run`` and ``write``, as the commands ``histact ik``, ``id``, ``so``,
    ``history`` and ``compare`` call them, on the files of the trial's folder."""
    from histact.model.osim import load_model
    from histact.stages import compare, history, ik, so
    from histact.stages import id as inverse_dynamics

    trial_dir = out / subject / trial
    muscle_map = _muscle_map(config)
    with stages("ik"):
        model = load_model(model_file)
        kinematics = ik.run(
            ik.IKInputs(model, trial_dir / "markers.trc", model_path=model_file),
            config.resolved("ik"),
        )
        kinematics.write(trial_dir)
    coordinates, grf = trial_dir / "ik.mot", trial_dir / "grf.mot"

    with stages("id"):
        dynamics = inverse_dynamics.run(
            inverse_dynamics.IDInputs(model, coordinates, grf, "auto", model_path=model_file),
            config.id,
        )
        dynamics.write(trial_dir)

    emg_file = trial_dir / "emg.sto"
    with stages("so"):
        bounded = config.so.emg_bounds
        optimization = so.run(
            so.SOInputs(
                model,
                coordinates,
                grf,
                "auto",
                emg=emg_file if bounded else None,
                muscle_map=muscle_map,
                model_path=model_file,
            ),
            config.resolved("so"),
            config.id,
        )
        optimization.write(trial_dir / "so")

    with stages("history"):
        corrected = history.run(history.HistoryInputs(so=trial_dir / "so"), config.history)
        corrected.write(trial_dir / "history")

    with stages("compare"):
        comparison = compare.run(
            compare.CompareInputs(
                emg=emg_file,
                activation=trial_dir / "so",
                activation_mod=trial_dir / "history",
                subject=subject,
                trial=trial,
                muscle_map=muscle_map,
            ),
            config.compare,
        )
    rows, series = list(comparison.rows), comparison.series
    solution, id_solution = optimization.solution, dynamics.solution
    report = solution.report
    flagged = report.get("flagged_frames", [])
    without_muscles = set(report.get("coordinates_without_muscles", []))
    peaks = {  # CoordinateActuators by coordinate; point/torque actuators by name
        getattr(reserve, "coordinate", reserve.name): float(
            np.max(np.abs(solution.reserve_forces[:, j]))
        )
        for j, reserve in enumerate(solution.reserves)
        if getattr(reserve, "coordinate", None) not in without_muscles
        and solution.reserve_forces.size
    }
    largest = dict(sorted(peaks.items(), key=lambda item: -item[1])[:3])
    compared = [p.muscle for p in series.pairs]
    clip = corrected.solution.clip_fraction
    return {
        "subject": subject,
        "trial": trial,
        "movement": comparison.movement,
        "status": OK,
        "frames": int(solution.table.time.size),
        "timings_s": stages.timings,
        "ik_marker_error_rms_max_m": float(np.max(kinematics.solution.marker_error_rms)),
        "id_residuals": {
            k: v for k, v in id_solution.residual_summary().items() if k.startswith("residual_")
        },
        "so_flagged_frames": len(flagged),
        "so_flag_reasons": sorted({r for f in flagged for r in f.get("reasons", [])}),
        "so_largest_reserves_on_muscle_coordinates": largest,
        "history_clip_fraction": {m: clip[m] for m in compared},
        "rmse": {
            p.label: {"A": r.rmse_A, "A_mod": r.rmse_Amod}
            for p, r in zip(series.pairs, rows, strict=True)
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
        from histact.subjects.settings import SubjectsSettings
        from histact.subjects.synthetic import generate_subjects

        raw = out / RAW_DIR
        made = generate_subjects(
            raw, SubjectsSettings(subjects=config.subjects.n, seed=config.subjects.seed)
        )
        progress(f"generated {config.subjects.n} synthetic subject(s) (seed "
                 f"{config.subjects.seed}) in {raw}")  # fmt: skip
        info = {"source": "synthetic", "folder": str(raw), "truth": made.manifest["truth"]}
        # Only the subjects generated now (an earlier, larger run may have left others).
        generated = {f"S{index:02d}" for index in range(1, config.subjects.n + 1)}
        return [s for s in find_subjects(raw, config) if s.id in generated], info
    from histact.subjects.synthetic import truth_line

    folder = Path(config.resolve(config.subjects.folder))
    info = {"source": "folder", "folder": str(folder)}
    if truth_line(folder):
        info["truth"] = {"line": truth_line(folder)}
    return find_subjects(folder, config), info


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
    from histact.emg_bounds import load_muscle_map
    from histact.model.osim import load_model
    from histact.plugins.base import get_plugin
    from histact.resources import DEFAULT_MUSCLE_MAP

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
    if config.subjects.source == "folder":  # a missing session folder: before anything exists
        find_subjects(config.resolve(config.subjects.folder), config)
    if out.exists() and not out.is_dir():
        raise HistactError(out, "exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    log_file = _log_to(out / LOG_FILE)
    try:
        return _run_study(config, out, started, resolved_params, progress)
    finally:
        logging.getLogger("histact").removeHandler(log_file)
        log_file.close()


def _log_to(path: Path) -> logging.Handler:
    """Every message of this run (debug included) into ``path`` (``study.log``)."""
    handler = logging.FileHandler(path, mode="w", encoding="utf-8")
    handler.setLevel(logging.DEBUG)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("histact")
    logger.setLevel(logging.DEBUG)
    logger.addHandler(handler)
    return handler


def _run_study(config, out: Path, started: float, resolved_params, progress) -> StudyResult:
    from histact.stages import report

    def report_progress(message: str) -> None:
        log.info(message)
        if progress is not None:
            progress(message)

    timings: dict[str, float] = {}

    subjects, subjects_info = _subjects(config, out, report_progress)
    timings["subjects"] = round(clock.perf_counter() - started, 3)
    report_progress(f"{len(subjects)} subject(s): {', '.join(s.id for s in subjects)}")

    n_tasks = len(subjects) * len(config.trials.movements)
    workers = config.run.workers or min(os.cpu_count() or 1, max(n_tasks, 1))
    prepared: dict[str, dict[str, Any]] = {}
    records: dict[tuple[str, str], dict[str, Any]] = {}
    runner = _Runner(
        config.run.executor, workers, config.run.dask_address, config.run.dask_processes
    )
    with runner:
        report_progress(f"running on {runner.description}")
        phase = clock.perf_counter()
        calls = [(spec, config, str(out)) for spec in subjects]
        tasks = track(runner.map_unordered(prepare_subject, calls), len(calls), "subjects")
        for (spec, *_), result, error in tasks:
            if error is not None:
                result = {"subject": spec.id, "model": None, "notes": [], "trials": {},
                          "scale": None}  # fmt: skip
                for name in config.trials.movements:
                    result["trials"][name] = _failure(spec.id, name, "prepare", error)
            prepared[spec.id] = result
            ok = [n for n, t in result["trials"].items() if t["status"] == OK]
            scaled = "scaled" if result["model"] else "NOT scaled"
            report_progress(f"{spec.id}: imported/prepared {len(ok)} trial(s); model {scaled}")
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
        report_progress(f"{len(calls)} trial(s) to run")
        tasks = track(runner.map_unordered(process_trial, calls), len(calls), "trials")
        for (subject, name, *_), result, error in tasks:
            if error is not None:
                result = _failure(subject, name, "worker", error)
            before = prepared[subject]["trials"][name].get("timings_s", {})
            result["timings_s"] = {**before, **result.get("timings_s", {})}
            records[(subject, name)] = result
            if result["status"] == OK:
                seconds = sum(result["timings_s"].values())
                report_progress(f"{subject} {name}: ok ({seconds:.1f} s)")
            else:
                report_progress(f"{subject} {name}: FAILED at {result['stage']}: {result['error']}")
        timings["trials"] = round(clock.perf_counter() - phase, 3)

    ordered = [
        records[(spec.id, name)]
        for spec in subjects
        for name in config.trials.movements
        if (spec.id, name) in records
    ]
    rows = [row for record in ordered if record["status"] == OK for row in record["rows"]]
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
    notes = [  # in the subjects' order, not the order they finished in
        f"{spec.id}: {note}" for spec in subjects for note in prepared[spec.id]["notes"]
    ]
    if subjects_info.get("truth"):
        notes.insert(0, f"synthetic subjects' {subjects_info['truth']['line']}")
    if config.so.emg_bounds:
        notes.append(
            f"static optimization bounded every mapped muscle's activation to EMG ± "
            f"{config.so.emg_band:g} (as Kosterina et al. 2013), so RMSE(EMG − A) is "
            f"at most about {config.so.emg_band:g} wherever the band is feasible"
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
    from histact.evaluation.report import refresh_report, study_title

    # With an evaluation to follow, the figures are drawn once, in the report rebuilt after it.
    evaluate = bool(config.compare.design) and any(r["status"] == OK for r in ordered)
    report_settings = dataclasses.replace(
        config.report,
        title=study_title(parameters),
        figures=config.report.figures and not evaluate,
    )
    reporting = report.run(
        report.ReportInputs(
            rows=tuple(rows),
            examples=examples,
            failures=tuple(failures + mvic_failures),
            parameters=parameters,
            notes=tuple(notes),
            timings=timings_total,
            trials=tuple(_public(r) for r in ordered),
            truth=subjects_info.get("truth"),
        ),
        report_settings,
    )
    summary = list(reporting.summary)
    report_files = reporting.write(out / REPORT_DIR)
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
        "summary": [nan_free(s.as_dict()) for s in summary],
        "notes": notes,
        "report": {"directory": str(out / REPORT_DIR), "files": list(report_files)},
        "timings_s": timings,
        "exit_code_rule": "0 if at least one movement trial succeeded (failures are warnings), "
        "1 if none did",
    }
    write_json(out / STUDY_FILE, nan_free(record))
    if evaluate:
        phase = clock.perf_counter()
        record["evaluation"] = _evaluate(out, config, report_progress)
        # report.html rebuilt with the evaluation's tables (and its figures, drawn only now)
        report_files = refresh_report(
            out, title=report_settings.title, figures=config.report.figures
        )
        record["report"]["files"] = list(report_files)
        timings["evaluation_and_report"] = round(clock.perf_counter() - phase, 3)
        write_json(out / STUDY_FILE, nan_free(record))
    result = StudyResult(out, tuple(ordered), tuple(rows), tuple(summary), report_files, record)
    return result


def _evaluate(out: Path, config: StudyConfig, progress) -> dict[str, Any]:
    """The study under ``compare.design`` (issue 13), after its trials: per-trial folders and
    the report's stats.csv, evaluation.md and, with ``history.fit``, k_fit.csv."""
    from histact.evaluation.study_evaluation import evaluate_study, write_study_evaluation

    design = config.compare.design
    workers = config.run.workers or os.cpu_count() or 1
    try:
        trials = evaluate_study(out, config.compare.design_settings(), workers=workers)
        summary = write_study_evaluation(out, [design], fit=config.history.fit)
    except HistactError as error:
        if progress:
            progress(f"evaluation under design {design} failed: {error.message}")
        return {"design": design, "error": f"{error.source or ''}: {error.message}"}
    if progress:
        progress(f"evaluated under design {design}: {REPORT_DIR}/stats.csv, evaluation.md")
    return {"design": design, "trials": trials, **summary}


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
