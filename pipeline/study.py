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
``DIR/study.json`` (the config with every default filled in, the environment, each trial's
status, stage, error message, which stages ran and why, and timings: per stage and for the
workers' start-up, in ``timings_s``, and in the report's Timings table).

Incremental (issue 11): every stage above is keyed by its input files' content, its Settings
and the histact version (:mod:`histact.incremental`), recorded in ``stages.json`` beside its
outputs (``DIR``, ``DIR/<subject>``, ``DIR/<subject>/<trial>``); a rerun reuses every stage
whose key is unchanged and whose outputs are as written, so changing ``[history]`` reruns
history, compare and the report only. ``force`` reruns every stage or one and what is
downstream of it; ``resume`` continues an interrupted run (``study.json`` says ``"state":
"running"`` until a run finishes). Each trial's folder is rebuilt in a staging folder and
swapped in when the trial ends (issue 16): a killed trial leaves its folder as it was; a failed
one keeps its finished stages, a ``FAILED`` file and ``status: failed``.

Failures: any error in a trial is caught, recorded (stage and message) and the batch goes on;
a subject-level failure (EMG, scaling) fails that subject's movement trials. The MVIC trials
only feed the EMG normalization; one that fails to import is left out of it (noted).

Execution: each subject's preparation (import, EMG, scaling) is a task, and each of its trials
a task submitted as soon as the subject is prepared, on a ``concurrent.futures`` process pool
(``run.executor = "process"``, the default: workers forked from a fork server that imported
the pipeline once; ``thread`` and ``serial`` too), or on a Dask distributed cluster (``executor
= "dask"``: a ``dask.distributed.Client`` on ``run.dask_address``, or a ``LocalCluster`` when
it is empty). A task whose stages can all be reused is read back in this process, and the
executor starts only for the first task that has something to run. Tasks exchange only paths
and small records; every worker reads its inputs from ``DIR`` (shared by all workers of a
LocalCluster; a remote cluster needs ``DIR`` on a shared disk, at the same path).
"""

from __future__ import annotations

import contextlib
import dataclasses
import heapq
import itertools
import json
import logging
import math
import os
import platform
import re
import shutil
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
from histact.incremental import (
    FAILED_STATUS,
    FINISHED,
    MANIFEST,
    RERUN_STAGES,
    STAGES,
    Hashes,
    Manifest,
    StageKey,
    forced_stages,
    stage_key,
)
from histact.processes import (  # the pools' names, also histact.study's
    FIGURE_MODULES,
    LATE_STAGE_MODULES,
    LATER_POOL_MODULES,
    THREAD_VARIABLES,
)
from histact.progress import bar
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
#: Written into a trial's folder when a stage failed: the stage and the error.
FAILED_MARKER = "FAILED"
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
    kinds: dict[str, str] = setting(
        {}, "movement kind per trial (compare.pairs key; none given: the name without _NN)"
    )
    time_ranges: dict[str, tuple[float, float]] = setting(
        {}, "time range analysed per trial (IK and ID; none given: ik/id.time_range)", unit="s"
    )

    def check(self) -> None:
        if not self.movements:
            raise SettingError(self.key("movements"), "is empty: nothing to analyse")
        for trial, window in self.time_ranges.items():
            if len(window) != 2 or window[0] >= window[1]:
                raise SettingError(
                    f"{self.key('time_ranges')}.{trial}", "must be [start, end] with start < end"
                )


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
    """One subject's raw data: ``trials`` {trial name: C3D path}; mass and height if known.

    A session's subject (:mod:`histact.session`) also carries its own study ``config`` (its
    movements and their kinds, static trial, MVICs, EMG, sides), whether it has EMG (``emg``:
    ``yes``, ``no`` or ``auto``), renames of its C3D ``markers`` and analog ``channels`` and
    its measured ``loads`` (:class:`histact.measured_loads.MeasuredLoad`)."""

    id: str
    trials: dict[str, str]
    mass_kg: float | None = None
    height_m: float | None = None
    mass_source: str = ""
    config: StudyConfig | None = None
    emg: str = "yes"
    markers: dict[str, str] = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)
    loads: tuple = ()


def subject_config(spec: SubjectSpec, config: StudyConfig, prepared=None) -> StudyConfig:
    """The config the subject's tasks run under: its own (a session's) or the study's; given
    its preparation's record, a subject without EMG runs SO unbounded and compares no side."""
    config = spec.config or config
    if prepared is not None and prepared.get("emg") is False:
        config = config.replace("so", emg_bounds=False).replace("compare", sides=())
    return config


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
# Task results, and each folder's stages run or reused (histact.incremental)
# =============================================================================================


def _error_text(error: BaseException) -> str:
    if isinstance(error, HistactError):
        return f"{error.source}: {error.message}" if error.source else error.message
    return f"{type(error).__name__}: {error}"


class _Stages:
    """A folder's stages, in order: each timed, and reused instead of run while its key is
    unchanged (:mod:`histact.incremental`); on failure, which stage failed. Per stage::

        if stages.needed("ik", {"markers": path, ...}, settings):   # False: reused
            with stages("ik"):
                result = ik.run(...)
                stages.wrote(result.write(folder), {"what the study keeps": ...})
        kept = stages.summary("ik")

    ``old``: the folder's manifest as found (hits are looked up there); ``new``: the one being
    written, in the trial's staging folder, into which a hit's outputs are linked from the old
    folder (the same manifest when the folder is not staged). ``persist``: write ``new`` after
    each stage that ran (a subject's folder, whose finished stages then survive a kill).
    ``dry``: only see whether every stage can be reused (:class:`_MustRun` at the first that
    cannot), writing nothing."""

    def __init__(
        self,
        old=None,
        new=None,
        force: frozenset[str] = frozenset(),
        persist: bool = False,
        dry: bool = False,
    ):
        self.timings: dict[str, float] = {}  # seconds of the stages run now
        self.status: dict[str, dict[str, Any]] = {}  # every stage: ran or reused, and why
        self.current = ""
        self.force = frozenset(force)
        self.persist = persist and not dry
        self.dry = dry
        self.hashes = _HASHES
        self.bind(old, new)
        self._key: tuple[str, Any] | None = None
        self._wrote: tuple[list, dict] | None = None

    def bind(self, old, new=None) -> None:
        self.old = old
        self.new = new if new is not None else old

    def needed(self, name: str, inputs, settings, values=None) -> bool:
        """Whether stage ``name`` (``stage`` or ``stage:unit``) has to run: no entry, another
        key, forced, or an output missing or changed. When it need not, its entry goes into
        the new manifest and its outputs into the new folder."""
        stage = name.split(":")[0]
        self.current = name
        recorded = self.old.stages.get(name)
        if recorded:  # files unchanged since (size and time as recorded): not read again
            self.hashes.seed_inputs(inputs, recorded)
        key = stage_key(stage, inputs, settings, self.hashes, values)
        entry, why = self.old.lookup(name, key, self.hashes, forced=stage in self.force)
        if entry is None:
            if self.dry:
                _MustRun.last_stage = stage
                raise _MustRun(name)
            self._key = (name, key)
            self.status[name] = {"stage": stage, "ran": True, "why": why, "key": key.key}
            return True
        if self.new.folder != self.old.folder:
            _link(self.old.folder, self.new.folder, entry["outputs"])
        self.new.stages[name] = entry
        self.status[name] = {"stage": stage, "ran": False, "computed_s": entry.get("seconds"),
                             "key": key.key}  # fmt: skip
        return False

    def wrote(self, paths: Iterable[PathLike], summary: Mapping[str, Any] | None = None) -> None:
        """The files the running stage wrote, and what of its results the study keeps."""
        self._wrote = (list(paths), dict(summary or {}))

    def summary(self, name: str) -> dict[str, Any]:
        return self.new.stages[name].get("summary", {})

    def outputs(self, name: str) -> dict[str, Path]:
        """{relative path: path} of what stage ``name`` wrote (or reused)."""
        return {rel: self.new.folder / rel for rel in self.new.stages[name]["outputs"]}

    def __call__(self, name: str):
        self.current = name
        return self

    def __enter__(self):
        self._wrote = None
        self._started = clock.perf_counter()
        return self

    def __exit__(self, kind, error, tb):
        elapsed = clock.perf_counter() - self._started
        name = self.current
        self.timings[name] = round(self.timings.get(name, 0.0) + elapsed, 4)
        if name in self.status:
            self.status[name]["seconds"] = self.timings[name]
        if kind is None and self._key and self._key[0] == name and self._wrote is not None:
            paths, summary = self._wrote
            previous = self.old.stages.get(name)
            if previous:  # outputs left as they were are not read again to enter them
                self.hashes.seed_outputs(self.old.folder, previous)
            self.new.record(name, self._key[1], paths, self.hashes, elapsed, summary)
            if self.persist:
                self.new.write()
        self._key = self._wrote = None
        return False


#: The files hashed in this process, by (path, size, modification time): shared by every
#: folder's stages (a subject's model is an input of each of its trials).
_HASHES = Hashes()


class _MustRun(BaseException):
    """A dry pass (:class:`_Stages`) met a stage that has to run. Not an ``Exception``: the
    tasks' handlers of stage failures let it through. ``last_stage``: the stage the latest
    dry pass of this process stopped at (what the first task to run needs first: the worker
    pool's preload, :func:`worker_modules`)."""

    last_stage = ""


def _link(source: Path, target: Path, relatives: Iterable[str]) -> None:
    """``source/<relative>`` hard-linked (copied where links fail) to ``target/<relative>``.
    Safe: histact replaces files (atomic renames), it never rewrites one in place."""
    for relative in relatives:
        origin, copy = source / relative, target / relative
        copy.parent.mkdir(parents=True, exist_ok=True)
        if copy.exists():
            copy.unlink()
        try:
            os.link(origin, copy)
        except OSError:
            shutil.copy2(origin, copy)


@contextlib.contextmanager
def _kept(folder: Path, relatives: Iterable[str]):
    """The files ``folder/<relative>`` as they are, put back after the block (which replaces
    the folder they are in): the evaluation's files in the report's folder."""
    import tempfile

    present = [rel for rel in relatives if (folder / rel).is_file()]
    if not present:
        yield
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{folder.name}.", suffix=".tmp", dir=folder))
    try:
        _link(folder, aside, present)
        yield
        _link(aside, folder, [rel for rel in present if not (folder / rel).exists()])
    finally:
        shutil.rmtree(aside, ignore_errors=True)


def _carry_over(old: Manifest, work: Path) -> None:
    """Every file of a trial's folder that no analysis stage wrote (the import's and the
    EMG's outputs, anything a user put there) into its staging folder; the analysis stages'
    files come over only when reused (:meth:`_Stages.needed`)."""
    from histact.evaluation.designs import SOLVES_FILE
    from histact.evaluation.evaluate import DELAYS_FILE, DYNAMICS_FILE, EVALUATION_DIR

    recorded = {rel for entry in old.stages.values() for rel in entry.get("outputs", {})}
    if not old.folder.is_dir():
        return
    keep = []
    for path in old.folder.rglob("*"):
        relative = path.relative_to(old.folder).as_posix()
        leftover = path.name.startswith(".") and path.name.endswith(".tmp")
        if path.is_file() and not leftover and relative not in recorded:
            # The evaluation's folders are the study's evaluate stage's: redone with the trial,
            # except its static optimization solves, inverse dynamics and delays, which carry
            # their own content keys (read again only for the same problem: a rerun with
            # another K_hist solves nothing and searches no delay).
            evaluation = relative.startswith(f"{EVALUATION_DIR}/")
            if relative not in (MANIFEST, FAILED_MARKER) and (
                not evaluation or path.name in (SOLVES_FILE, DYNAMICS_FILE, DELAYS_FILE)
            ):
                keep.append(relative)
    _link(old.folder, work, keep)


def _relocate_records(staging: Path, final: Path) -> None:
    """The records written in a staging folder name their inputs there; name them where the
    folder is moved to (``final``), so they are what the stages write when run there."""
    from histact.io.atomic import atomic_write
    from histact.provenance import json_text

    old, new = str(staging.resolve()), str(final.resolve())
    needle = json.dumps(old)[1:-1]

    def moved(value):
        if isinstance(value, str) and (value == old or value.startswith(old + os.sep)):
            return new + value[len(old) :]
        if isinstance(value, dict):
            return {k: moved(v) for k, v in value.items()}
        if isinstance(value, list):
            return [moved(v) for v in value]
        return value

    for path in sorted(staging.rglob("*.json")):
        text = path.read_text(encoding="utf-8")
        if needle in text:
            # A new file (atomic rename): a hard-linked record of a reused stage stays as is.
            with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
                handle.write(json_text(moved(json.loads(text))))
    _relocate_setups(staging, final)


#: An OpenSim setup's elements that name files (relative to the setup's folder).
_SETUP_FILE_ELEMENT = re.compile(r"<(\w*_files?|datafile)>([^<]*)</\1>")


def _relocate_setups(staging: Path, final: Path) -> None:
    """The OpenSim setups a trial's stages wrote in its staging folder name the files outside
    it (the subject's scaled model) relative to the staging folder, one level deeper than the
    trial's: name them relative to where the setup is moved to, so that OpenSim opens the
    trial's setups in place. Names of files inside the folder move with it and stay; a setup
    carried over from the trial's last run (its names already the final ones, which name no
    file from the staging folder) stays as is."""
    from histact.io.atomic import atomic_write

    for path in sorted(staging.rglob("*.xml")):
        folders = (path.parent, final / path.parent.relative_to(staging), staging.resolve())
        text = path.read_text(encoding="utf-8")
        fixed = _SETUP_FILE_ELEMENT.sub(
            lambda match, folders=folders: "<{0}>{1}</{0}>".format(
                match.group(1), " ".join(_moved_name(n, *folders) for n in match.group(2).split())
            ),
            text,
        )
        if fixed != text:  # a new file (atomic rename), as the records above
            with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
                handle.write(fixed)


def _moved_name(name: str, folder: Path, moved_folder: Path, inside: Path) -> str:
    """A setup's file ``name`` (relative to ``folder``) as named from ``moved_folder``, where
    it names an existing file outside ``inside`` (else as it is)."""
    from histact.io.opensim_setup import relative_name

    if not name or Path(name).is_absolute():
        return name
    target = (folder / name).resolve()
    if target.is_relative_to(inside) or not target.exists():
        return name
    return relative_name(target, moved_folder)


def _failure(subject: str, trial: str, stage: str, error: BaseException, timings=None) -> dict:
    return {
        "subject": subject,
        "trial": trial,
        "status": FAILED,
        "stage": stage.split(":")[0],
        "error": _error_text(error),
        "traceback": "".join(traceback.format_exception(error)).strip().splitlines()[-12:],
        "timings_s": dict(timings or {}),
    }


_MODELS: dict[tuple[str, int, int], Any] = {}


def _load_model(path: PathLike):
    """The model at ``path``, read once per process while the file is unchanged (a worker
    given several trials of a subject reads its scaled model once; models are immutable)."""
    from histact.model.osim import load_model

    status = os.stat(path)
    key = (os.path.abspath(path), status.st_size, status.st_mtime_ns)
    if key not in _MODELS:
        while len(_MODELS) >= 4:
            _MODELS.pop(next(iter(_MODELS)))
        _MODELS[key] = load_model(path)
    return _MODELS[key]


# =============================================================================================
# Subject preparation: import, EMG, scaling
# =============================================================================================


def _muscle_map(config: StudyConfig) -> str | None:
    path = config.resolve(config.model.muscle_map)
    return None if path == "default" else path


def _muscle_map_file(config: StudyConfig) -> str:
    from histact.resources import DEFAULT_MUSCLE_MAP

    return _muscle_map(config) or str(DEFAULT_MUSCLE_MAP)


def prepare_subject(
    spec: SubjectSpec,
    config: StudyConfig,
    out: str,
    force: frozenset[str] = frozenset(),
    *,
    dry: bool = False,
) -> dict[str, Any] | None:
    """Import every trial of a subject (movements, MVIC and static trials), normalize the EMG of
    the movement and MVIC trials and scale the model (a task): the stages' ``run`` and
    ``write``, as ``histact import``, ``histact emg`` and ``histact scale`` do, each skipped
    while its key in ``<out>/<subject>/stages.json`` is unchanged (and not in ``force``).

    Returns ``{"subject", "trials": {name: record}, "model", "notes", "timings_s", "stages"}``;
    a trial that failed here has ``status = failed``; subject-level failures fail every
    movement. ``dry``: the record when every stage can be reused, else None (nothing run or
    written). Either way, what an interrupted run left half-written in the subject's folders
    (staging folders, temporary files) is removed first."""
    subject_dir = Path(out) / spec.id
    for folder in (subject_dir, subject_dir / MODEL_DIR, *(subject_dir / t for t in spec.trials)):
        _remove_leftovers(folder)
    stages = _Stages(Manifest.read(subject_dir), force=force, persist=True, dry=dry)
    if not dry:
        from histact.io.sto import parsed_once

        with parsed_once():  # the EMG stage reads the analog.sto files the import just wrote
            return _prepare_subject(spec, config, subject_dir, stages)
    try:
        return _prepare_subject(spec, config, subject_dir, stages)
    except _MustRun:
        return None


def _prepare_subject(spec: SubjectSpec, config: StudyConfig, subject_dir: Path, stages: _Stages):
    from histact.session import adjust_import, has_emg, import_values, sto_labels
    from histact.stages import emg, import_trial

    config = subject_config(spec, config)

    trials: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    imported: dict[str, dict[str, Any]] = {}  # the import's summary of each imported trial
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
        unit = f"import:{name}"
        try:
            if stages.needed(unit, {"c3d": spec.trials[name]}, config.import_,
                             import_values(spec)):  # fmt: skip
                with stages(unit):
                    result = import_trial.run(spec.trials[name], config.import_, spec.loads)
                    result = adjust_import(result, spec)
                    time = result.markers.time
                    summary = {"warnings": list(result.warnings),
                               "time": [float(time[0]), float(time[-1])]}  # fmt: skip
                    stages.wrote(result.write(subject_dir / name), summary)
            imported[name] = stages.summary(unit)
            trials[name] = {
                "subject": spec.id,
                "trial": name,
                "status": OK,
                "source": spec.trials[name],
                "warnings": list(imported[name]["warnings"]),
                "timings_s": {"import": stages.timings.get(unit, 0.0)},
                "stages": {"import": stages.status[unit]},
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
    labels = [label for n in imported for label in sto_labels(subject_dir / n / "analog.sto")]
    record["emg"] = has_emg(spec, config, labels)

    def finished() -> dict[str, Any]:
        record["timings_s"] = {k: v for k, v in stages.timings.items() if ":" not in k}
        record["stages"] = stages.status
        return record

    if not any(trials[n]["status"] == OK for n in config.trials.movements if n in trials):
        return finished()

    # EMG (section 2.2), normalized over every movement and MVIC trial that imported; a static
    # trial (quiet standing, EMG at baseline) is left out, so the normalization is the one of
    # the movement and MVIC trials alone, with or without a static trial in the session.
    try:
        if not record["emg"]:
            raise _NoEmg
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
        inputs = {f"analog:{n}": path for n, path in files.items()}
        inputs["muscle_map"] = _muscle_map_file(config)
        from histact.resources import model_argument

        model_path = model_argument(config.resolve(config.model.path))
        inputs["model"] = model_path  # whose names of the map's muscles the record gives
        if stages.needed("emg", inputs, config.emg, {"trials": list(files)}):
            with stages("emg"):
                muscles = tuple(_load_model(model_path).muscle_names)
                processed = emg.run(
                    emg.EmgInputs(files, _muscle_map(config), model_muscles=muscles), config.emg
                )
                stages.wrote(processed.write(subject_dir))
    except _NoEmg:
        notes.append(
            "no EMG: static optimization unbounded, the history plug-in on it, no RMSE "
            "(A, A_mod, F, F + dF and dF per muscle in the report)"
        )
    except Exception as error:
        fail_movements("emg", error)
        return finished()

    # Scaling from the static trial, or the quiet standing at the start of a movement trial.
    for name in static_only:
        trial = trials.get(name)
        if trial and trial["status"] != OK:
            notes.append(f"static trial {name} failed at {trial['stage']}: {trial['error']}")
    try:
        plan = _scale_plan(spec, config, imported, subject_dir)
        if stages.needed("scale", plan.inputs, plan.settings, plan.static_record):
            with stages("scale"):
                stages.wrote(*_scale(plan))
        kept = stages.summary("scale")
        record["model"], record["scale"] = str(plan.model_file), kept["scale"]
        notes += kept["notes"]
    except Exception as error:
        fail_movements("scale", error)
    return finished()


class _NoEmg(Exception):
    """The subject has no EMG (:func:`histact.session.has_emg`): the EMG stage is skipped."""


@dataclass(frozen=True)
class _ScalePlan:
    """What the scale stage of a subject runs on: the static trial, its window, the settings."""

    settings: Any
    inputs: dict[str, Any]
    static_record: dict[str, Any]
    note: str
    model: str  # as the config gives it ("default" or a path)
    model_file: Path


def _scale_plan(spec: SubjectSpec, config: StudyConfig, imported, subject_dir: Path):
    """The scale stage's inputs and settings: the subject's static trial (or a movement's quiet
    standing) and its window."""
    from histact.resources import DEFAULT_SCALE_SETUP, model_argument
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
    window = config.scale.window(static)
    first, last = window or imported[static]["time"]
    if static in config.trials.movements and static in config.scale.time_ranges:
        kind = "a stated window of a movement trial"  # a session without a static trial
        why = "the window stated for it (scale.time_ranges, a session's static_time_range)"
    elif static in config.trials.movements:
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
    static_record = {
        "trial": static,
        "kind": kind,
        "time_range_s": [first, last],
        "whole_trial": window is None,
        "not_imported": list(skipped),
        "why": why,
    }
    note = (
        f"scaled from {static} {first:g}–{last:g} s ({kind}"
        + (f"; {', '.join(skipped)} not imported" if skipped else "")
        + f"), mass {spec.mass_kg:g} kg ({spec.mass_source or 'config'})"
    )
    inputs = {
        "model": model_argument(config.resolve(config.model.path)),
        "setup": settings.setup or DEFAULT_SCALE_SETUP,
        "static": subject_dir / static / "markers.trc",
    }
    model_file = subject_dir / MODEL_DIR / f"{spec.id}.osim"
    return _ScalePlan(settings, inputs, static_record, note, config.resolve(config.model.path),
                      model_file)  # fmt: skip


def _scale(plan: _ScalePlan) -> tuple[list[Path], dict[str, Any]]:
    """The scale stage run and written: (its files, what the study keeps: notes, record)."""
    from histact.stages import scale

    result = scale.run(scale.ScaleInputs(plan.model, plan.inputs["static"]), plan.settings)
    rms = None
    if result.solution.placement is not None:
        rms = float(np.sqrt(np.mean(result.solution.placement.marker_errors**2)))
    static_record = {**plan.static_record, "marker_placer_rms_m": rms}
    result = dataclasses.replace(result, extra={"static_trial": static_record})
    files = result.write(plan.model_file.parent, plan.model_file.name)
    notes = [plan.note]
    if rms is not None:
        notes[0] += (
            f"; marker placer: generic markers {1000 * rms:.1f} mm RMS from the measured ones "
            "in the fitted pose, then moved onto them"
        )
    return files, {"notes": notes + list(result.solution.notes), "scale": static_record}


# =============================================================================================
# One movement trial: ik -> id -> so -> history -> compare
# =============================================================================================


def process_trial(
    subject: str,
    trial: str,
    model_file: str,
    config: StudyConfig,
    out: str,
    force: frozenset[str] = frozenset(),
    *,
    dry: bool = False,
):
    """IK, ID, SO (EMG-bounded), history and compare for one imported trial (a task), all or
    none: the trial's folder is rebuilt in a staging folder beside it (the files of the stages
    reused linked in, the others written) and swapped into place when the trial ends, so a
    trial killed mid-stage leaves its folder as it was. A trial that fails keeps the stages
    that finished, a ``FAILED`` file (stage and error) and ``status: failed`` in its
    ``stages.json``.

    Returns the trial record: status, timings, which stages ran and why, outputs and, when it
    succeeded, ``rows`` (the :class:`histact.evaluation.compare.ComparisonRow` s) and, when
    compare ran, ``series`` (for the figures). A trial whose every stage can be reused is
    read back without a staging folder; ``dry``: only that (None when something must run)."""
    from histact.io.atomic import staged_directory
    from histact.io.sto import parsed_once

    trial_dir = Path(out) / subject / trial
    old = Manifest.read(trial_dir)
    if old.status == FINISHED:
        stages = _Stages(old, force=force, dry=True)
        try:
            record = _process_trial(subject, trial, model_file, config, trial_dir, stages)
            record.update(stages=stages.status, outputs=str(trial_dir))
            return record
        except (_MustRun, Exception):
            pass  # run it (the run says what fails)
    if dry:
        return None
    stages = _Stages(force=force)
    try:
        with staged_directory(trial_dir, replace_all=True) as work:
            _carry_over(old, work)
            stages.bind(old, Manifest(work))
            try:
                with parsed_once():  # ik.mot by ID and SO (as IK wrote it), grf.mot, emg.sto
                    record = _process_trial(subject, trial, model_file, config, work, stages)
                stages.new.status = FINISHED
            except Exception as error:
                record = _failure(subject, trial, stages.current, error, stages.timings)
                stages.new.status = FAILED_STATUS
                stages.new.extra = {"failed": {k: record[k] for k in ("stage", "error")}}
                text = f"{record['stage']}: {record['error']}\n"
                (work / FAILED_MARKER).write_text(text, encoding="utf-8")
            _relocate_records(work, trial_dir)
            ran = [name for name, status in stages.status.items() if status["ran"]]
            stages.new.rehash(ran, stages.hashes)  # the records as relocated
            stages.new.write()
    except Exception as error:
        record = _failure(subject, trial, stages.current or "stage", error, stages.timings)
    record["stages"] = stages.status
    record["outputs"] = str(trial_dir)
    return record


def _process_trial(subject, trial, model_file, config: StudyConfig, work: Path, stages: _Stages):
    """The stages' ``run`` and ``write``, as the commands ``histact ik``, ``id``, ``so``,
    ``history`` and ``compare`` call them, on the files of the trial's (staging) folder; each
    skipped while its key is unchanged."""
    from histact.evaluation.compare import movement_of
    from histact.plugins.base import get_plugin
    from histact.session import (
        NO_EMG,
        muscle_rows,
        muscle_summary,
        reserve_summary,
        residual_summary,
        shown_muscles,
        trial_checks,
    )
    from histact.stages import history, ik, so
    from histact.stages import id as inverse_dynamics

    muscle_map = _muscle_map(config)
    model = _Lazy(lambda: _load_model(model_file))
    markers = work / "markers.trc"
    kind = config.trials.kinds.get(trial) or movement_of(trial)
    window = config.trials.time_ranges.get(trial)
    ik_settings, id_settings = config.resolved("ik"), config.id
    if window:  # a session's time range of the trial
        ik_settings = dataclasses.replace(ik_settings, time_range=tuple(window))
        id_settings = dataclasses.replace(id_settings, time_range=tuple(window))
    inputs = {"model": model_file, "markers": markers, "weights": ik_settings.weights or None}
    if stages.needed("ik", inputs, ik_settings):
        with stages("ik"):
            kinematics = ik.run(ik.IKInputs(model(), markers, model_path=model_file), ik_settings)
            rms = float(np.max(kinematics.solution.marker_error_rms))
            stages.wrote(kinematics.write(work), {"marker_error_rms_max_m": rms})
    coordinates, grf = work / "ik.mot", work / "grf.mot"

    inputs = {"model": model_file, "coordinates": coordinates, "grf": grf}
    if stages.needed("id", inputs, id_settings):
        with stages("id"):
            dynamics = inverse_dynamics.run(
                inverse_dynamics.IDInputs(model(), coordinates, grf, "auto",
                                          model_path=model_file),
                id_settings,
            )  # fmt: skip
            residuals = dynamics.solution.residual_summary().items()
            summary = {"residuals": {k: v for k, v in residuals if k.startswith("residual_")},
                       "checks": residual_summary(dynamics.solution, model())}  # fmt: skip
            stages.wrote(dynamics.write(work), summary)

    emg_file = work / "emg.sto"
    so_settings = config.resolved("so")
    bounded = so_settings.emg_bounds
    reserves = so_settings.reserves
    inputs = {
        "model": model_file,
        "coordinates": coordinates,
        "grf": grf,
        "emg": emg_file if bounded else None,
        "muscle_map": _muscle_map_file(config) if bounded else None,
        "reserves": None if reserves in ("auto", "none") else reserves,
    }
    if stages.needed("so", inputs, {"so": so_settings, "id": id_settings}):
        with stages("so"):
            optimization = so.run(
                so.SOInputs(
                    model(),
                    coordinates,
                    grf,
                    "auto",
                    emg=emg_file if bounded else None,
                    muscle_map=muscle_map,
                    model_path=model_file,
                ),
                so_settings,
                id_settings,
            )
            summary = {**_so_summary(optimization.solution),
                       "reserves": reserve_summary(optimization.solution)}  # fmt: skip
            stages.wrote(optimization.write(work / "so"), summary)

    plugin = get_plugin(config.history.plugin)
    values = {"plugin": plugin.name, "plugin_version": plugin.version}
    inputs = {name: work / "so" / f"{name}.sto" for name in ("activation", "force",
                                                            "muscle_states")}  # fmt: skip
    corrected = None
    if stages.needed("history", inputs, _keyed(config.history, EVALUATION_ONLY), values):
        with stages("history"):
            corrected = history.run(history.HistoryInputs(so=work / "so"), config.history)
            clip = {m: float(v) for m, v in corrected.solution.clip_fraction.items()}
            muscles = muscle_summary(corrected.trial.table, corrected.solution)
            summary = {"clip_fraction": clip, "muscles": muscles}
            stages.wrote(corrected.write(work / "history"), summary)

    solution = stages.summary("so")
    residuals, reserves = stages.summary("id").get("checks"), solution.get("reserves")
    record = {
        "subject": subject,
        "trial": trial,
        "movement": kind,
        "status": OK,
        "frames": solution["frames"],
        "timings_s": stages.timings,
        "ik_marker_error_rms_max_m": stages.summary("ik")["marker_error_rms_max_m"],
        "id_residuals": stages.summary("id")["residuals"],
        "so_flagged_frames": solution["flagged_frames"],
        "so_flag_reasons": solution["flag_reasons"],
        "so_largest_reserves_on_muscle_coordinates": solution["largest_reserves"],
        "checks": trial_checks(residuals, reserves) if residuals and reserves else None,
    }
    if not config.compare.sides:  # a subject without EMG (subject_config): no comparison
        muscles = stages.summary("history")["muscles"]
        return {
            **record,
            "comparison": NO_EMG,
            "muscles": muscle_rows(subject, trial, kind, muscles),
            "shown_muscles": shown_muscles(config, kind, [m["muscle"] for m in muscles]),
            "rows": [],
            "series": None,
        }

    inputs = {
        "emg": emg_file,
        "activation": work / "so" / "activation.sto",
        "activation_mod": work / "history" / "activation_mod.sto",
        "muscle_map": _muscle_map_file(config),
    }
    series = forces = None
    keyed = _keyed(config.compare, EVALUATION_ONLY)
    delays = _Lazy(lambda: _delay_memo(work))  # the delays of compare and the evaluation
    if stages.needed("compare", inputs, keyed, {"subject": subject, "trial": trial,
                                                 "kind": kind}):  # fmt: skip
        with stages("compare"):
            comparison = _compare(subject, trial, config, work, corrected, delays())
            series = comparison.series
            if corrected is not None:  # the report's force figure of the trial, in memory
                from histact.evaluation.report import force_tables

                forces = force_tables(corrected.trial.table, corrected.solution,
                                      [pair.muscle for pair in series.pairs])  # fmt: skip
            rows = [dataclasses.asdict(row) for row in comparison.rows]
            labels = [pair.label for pair in series.pairs]
            summary = {"movement": comparison.movement, "rows": rows, "labels": labels}
            stages.wrote(comparison.write(work), summary)

    kept = stages.summary("compare")
    rows = [_comparison_row(row) for row in kept["rows"]]
    clip = stages.summary("history")["clip_fraction"]
    compared = {
        "compared_muscles": list(dict.fromkeys(row.paper for row in rows)),
        "compared_sides": list(dict.fromkeys(row.side for row in rows)),
    }
    if not stages.dry and config.compare.design:
        record["timings_s"]["evaluate"] = _evaluate_in_task(
            subject, trial, kept["movement"], compared, model_file, config, work, model, delays()
        )
    if delays.made:
        delays().save()
    return {
        **record,
        "movement": kept["movement"],
        **compared,
        "history_clip_fraction": {row.muscle: clip[row.muscle] for row in rows},
        "rmse": {
            label: {"A": row.rmse_A, "A_mod": row.rmse_Amod}
            for label, row in zip(kept["labels"], rows, strict=True)
        },
        "rows": rows,
        "series": series,
        "forces": forces,
    }


def _delay_memo(folder: Path):
    """The trial's :class:`~histact.evaluation.evaluate.DelayMemo` (imported only when a
    comparison needs it)."""
    from histact.evaluation.evaluate import DelayMemo

    return DelayMemo.of_trial(folder)


def _evaluate_in_task(subject, trial, movement, compared, model_file, config, work, model, delays):
    """The trial under the study's comparison design (``<trial>/evaluation/<design>/``,
    :func:`histact.evaluation.study_evaluation.evaluate_study_trial`), in its task: its files
    and model are at hand here (``emg.sto`` parsed once for both), and the study's evaluation
    then finds it evaluated. Its seconds; a failure is left to the study's evaluation, which
    evaluates the trial again and records why it fails."""
    from histact.evaluation.study_evaluation import evaluate_study_trial, trial_task

    started = clock.perf_counter()
    described = {"subject": subject, "trial": trial, "movement": movement,
                 "outputs": str(work), **compared}  # fmt: skip
    task = trial_task(config.record(), described, model_file, config.compare.design_settings())
    try:
        status = evaluate_study_trial(task, model=model(), delays=delays)
    except Exception as error:  # the study's evaluation evaluates it again and says why
        status = {"status": "failed", "error": str(error)}
    if status["status"] == "failed":
        log.info("%s %s: evaluated after the trials (%s)", subject, trial, status.get("error"))
    return round(clock.perf_counter() - started, 4)


#: Settings of the history and compare sections that only the study's evaluation reads (its
#: stage's key has them): not in the keys of the trials' history and compare stages.
EVALUATION_ONLY = frozenset({"fit", "fit_costs", "design", "window", "split", "delay_bounds_s"})


def _keyed(settings: Settings, leave_out: frozenset[str]) -> dict[str, Any]:
    """``settings.to_dict()`` without the fields ``leave_out`` (for a stage's key)."""
    return {k: v for k, v in settings.to_dict().items() if k not in leave_out}


class _Lazy:
    """A value made on first use (the model: read only when a stage that needs it runs)."""

    def __init__(self, make: Callable[[], Any]) -> None:
        self._make, self._value = make, None

    @property
    def made(self) -> bool:
        return self._value is not None

    def __call__(self):
        if self._value is None:
            self._value = self._make()
        return self._value


def _compare(
    subject: str, trial: str, config: StudyConfig, folder: Path, corrected=None, delays=None
):
    """The compare stage on a trial folder's EMG, SO and history files (nothing written): the
    trial kind's muscles on the sides that have EMG of them all
    (:func:`histact.session.compared_muscles`). ``corrected``: the history stage's result
    when it ran in this task, whose A (as read from ``so/``) and A_mod are used instead of
    reading ``so/activation.sto`` and ``history/activation_mod.sto`` again (the same doubles:
    the files hold them exactly)."""
    from histact.emg_bounds import load_muscle_map
    from histact.evaluation.compare import movement_of
    from histact.session import compared_muscles, sto_labels
    from histact.stages import compare

    kind = config.trials.kinds.get(trial) or movement_of(trial)
    labels = sto_labels(folder / "emg.sto")
    muscles = (  # the model's muscles (SO's columns), whose names the map takes
        corrected.solution.muscles
        if corrected is not None
        else sto_labels(folder / "so" / "activation.sto")
    )
    muscle_map = load_muscle_map(_muscle_map_file(config)).for_model(muscles)
    papers, sides = compared_muscles(labels, muscle_map, config.compare, kind)
    return compare.run(
        compare.CompareInputs(
            emg=folder / "emg.sto",
            activation=folder / "so" if corrected is None else corrected.trial,
            activation_mod=folder / "history" if corrected is None else corrected,
            movement=kind,
            muscles=papers,
            subject=subject,
            trial=trial,
            muscle_map=_muscle_map(config),
            delays=delays,
            # SO bounded every mapped muscle by its EMG (the reference study's way): this
            # comparison is design "paper", circular; the evaluation's designs are the test
            design="paper" if config.so.emg_bounds else "unbounded",
            band=config.so.emg_band if config.so.emg_bounds else None,
        ),
        dataclasses.replace(config.compare, sides=sides),
    )


def _comparison_row(values: Mapping[str, Any]):
    """A :class:`~histact.evaluation.compare.ComparisonRow` from its fields as recorded."""
    from histact.evaluation.compare import ComparisonRow

    return ComparisonRow(**{k: math.nan if v is None else v for k, v in values.items()})


def _so_summary(solution) -> dict[str, Any]:
    """What the study keeps of a static optimization: frames, flagged frames and why, the
    largest reserves on coordinates that muscles cross."""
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
    return {
        "frames": int(solution.table.time.size),
        "flagged_frames": len(flagged),
        "flag_reasons": sorted({r for f in flagged for r in f.get("reasons", [])}),
        "largest_reserves": dict(sorted(peaks.items(), key=lambda item: -item[1])[:3]),
    }


# =============================================================================================
# Running tasks: concurrent.futures or Dask
# =============================================================================================

#: What a worker process needs for its tasks, imported once by the fork server the workers
#: are forked from (instead of by every spawned worker: SciPy's import dominates a start).
WORKER_MODULES = (
    "histact.study",
    "histact.importer",
    "histact.emg",
    "histact.model.osim",
    "histact.algorithms.scale",
    "histact.algorithms.inverse_kinematics",
    "histact.algorithms.inverse_dynamics",
    "histact.algorithms.static_optimization",
    "histact.history",
    "histact.plugins.kosterina2013",
    "histact.evaluation.compare",
    "histact.stages.import_trial",
    "histact.stages.emg",
    "histact.stages.scale",
    "histact.stages.ik",
    "histact.stages.id",
    "histact.stages.so",
    "histact.stages.history",
    "histact.stages.compare",
)


def worker_modules(first_stage: str = "", evaluation: bool = True) -> tuple[str, ...]:
    """The modules the fork server imports once for the workers it forks: those of the
    tasks (all of :data:`WORKER_MODULES`, or only :data:`LATE_STAGE_MODULES` when the first
    task to run starts at ``first_stage`` history or compare), then
    :data:`LATER_POOL_MODULES` where an ``evaluation`` follows the tasks or they start late.
    Without an evaluation, a first run's figure workers import matplotlib while its last
    trials run (:meth:`_StudyRun._figures_ahead`) instead of the server before the first task
    (about 1 s more before any worker starts)."""
    late = first_stage in ("history", "compare")
    tasks = LATE_STAGE_MODULES if late else WORKER_MODULES
    return (*tasks, *LATER_POOL_MODULES) if evaluation or late else tasks


_READY_UNIX: float | None = None  # when this process ran its first task


def _task(function: Callable, *args):
    """``function(*args)`` in a worker, with the worker's pid and when it became ready."""
    global _READY_UNIX
    began = clock.time()
    if _READY_UNIX is None:
        _READY_UNIX = began
    result = function(*args)
    return result, {
        "pid": os.getpid(),
        "ready_unix": _READY_UNIX,
        "began_unix": began,
        "ended_unix": clock.time(),
    }


def _ready() -> None:
    """A task that does nothing: submitted first, so workers start while the study prepares."""


class _Runner:
    """Submit tasks, also while earlier ones run, and collect them as they finish, on the
    configured executor. Process pools fork their workers from a fork server that imported
    :data:`WORKER_MODULES` once (spawned fresh where there is no fork server)."""

    def __init__(self, executor: str, workers: int, dask_address: str, dask_processes: bool):
        self.kind = executor
        self.workers = workers or os.cpu_count() or 1
        self.dask_address = dask_address
        self.dask_processes = dask_processes
        self._pool = None
        self._client = None
        self._cluster = None
        self._saved_environment: dict[str, str | None] = {}
        self._queue: list[tuple[Callable, tuple]] = []
        self._pending: dict[Any, tuple[Callable, tuple]] = {}
        self._held: list[tuple[float, int, Callable, tuple]] = []  # process pool: a heap
        self._submitted = itertools.count()
        self._completed = None
        self.started = False
        self.started_unix = clock.time()
        self.start_seconds = 0.0
        self.preload = worker_modules()  # the fork server's (what the first task needs)
        if executor in ("process", "thread"):
            self.description = f"{executor} pool, {self.workers} worker(s)"
        elif executor == "dask" and dask_address:
            self.description = f"Dask cluster at {dask_address}"
        elif executor == "dask":
            kind = "processes" if dask_processes else "threads, in process"
            self.description = f"Dask LocalCluster, {self.workers} worker(s) ({kind})"
        else:
            self.description = executor

    def __enter__(self) -> _Runner:
        started = clock.perf_counter()
        self.started_unix = clock.time()
        # One BLAS/OpenMP thread per worker process: the workers already fill the CPUs.
        # Worker processes inherit the environment when they start (during this runner's
        # lifetime); this process's own numpy is loaded already and keeps its threads.
        self._saved_environment = {name: os.environ.get(name) for name in THREAD_VARIABLES}
        if self.kind == "process" or (self.kind == "dask" and self.dask_processes):
            for name in THREAD_VARIABLES:
                os.environ.setdefault(name, "1")
        if self.kind == "process":
            from concurrent.futures import ProcessPoolExecutor

            from histact.processes import fork_server_context

            # No fork of this process (it may hold threads: BLAS, Dask, OpenSim): workers come
            # from a single-threaded fork server that has imported what they need.
            context = fork_server_context()
            if context.get_start_method() == "forkserver":
                context.set_forkserver_preload(list(self.preload))
            self._pool = ProcessPoolExecutor(self.workers, mp_context=context)
        elif self.kind == "thread":
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(self.workers)
        elif self.kind == "dask":
            try:
                from dask.distributed import Client, LocalCluster, as_completed
            except ImportError as error:  # pragma: no cover - the dask extra is not installed
                raise HistactError(
                    "--dask", "needs dask[distributed] (pip install 'histact[dask]')"
                ) from error
            if self.dask_address:
                self._client = Client(self.dask_address)
            else:
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=self.dask_processes,
                    dashboard_address=None,
                )
                self._client = Client(self._cluster)
            self._completed = as_completed()
        self.started = True
        self.start_seconds = round(clock.perf_counter() - started, 3)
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

    @property
    def busy(self) -> bool:
        """Whether tasks are queued or running."""
        return bool(self._queue or self._pending or self._held)

    @property
    def idle_workers(self) -> int:
        """Workers of a process pool with no task to run now, nor one waiting (0 elsewhere:
        Dask's and threads' own queues are not seen from here)."""
        if self.kind != "process" or self._held:
            return 0
        return max(self.workers - len(self._pending), 0)

    @property
    def starts_processes(self) -> bool:
        """Whether tasks run in worker processes that take time to start."""
        return self.kind == "process" or (self.kind == "dask" and self.dask_processes)

    def warm_up(self) -> None:
        """Start the workers now (each takes a task that does nothing), so that their start
        overlaps what this process does before the first real task."""
        if self.starts_processes:
            for _ in range(self.workers):
                self.submit(_ready)

    def submit(self, function: Callable, *args, priority: float = math.inf) -> None:
        """Queue ``function(*args)``; :meth:`completed` yields it when it has finished. On a
        process pool, tasks wait here and each worker that frees up takes the waiting task of
        the highest ``priority`` (then the first submitted): the longest trials first, so that
        the study does not end on one worker with a long trial while the others idle
        (longest-processing-time-first scheduling). Elsewhere tasks run in submission order."""
        if self.kind == "serial":
            self._queue.append((function, args))
        elif self.kind == "dask":
            rank = {} if math.isinf(priority) else {"priority": int(priority)}
            future = self._client.submit(_task, function, *args, pure=False, **rank)
            self._pending[future] = (function, args)
            self._completed.add(future)
        else:
            heapq.heappush(self._held, (-priority, next(self._submitted), function, args))
            self._feed()

    def _feed(self) -> None:
        """Hand the pool's workers the held tasks of highest priority, one task per worker."""
        while self._held and len(self._pending) < self.workers:
            _, _, function, args = heapq.heappop(self._held)
            self._pending[self._pool.submit(_task, function, *args)] = (function, args)

    def completed(self) -> Iterator[tuple[Callable, tuple, Any, BaseException | None, dict]]:
        """``(function, args, result, error, worker)`` of every task submitted, also of those
        submitted meanwhile, as each finishes (``error``: the task itself could not run or
        return; ``worker``: its pid and when it became ready)."""
        if not self.started:
            return
        if self.kind == "serial":
            while self._queue:
                function, args = self._queue.pop(0)
                try:
                    result, worker = _task(function, *args)
                    yield function, args, result, None, worker
                except Exception as error:
                    yield function, args, None, error, {}
            return
        if self.kind == "dask":
            for future in self._completed:
                yield (*self._pending.pop(future), *_outcome(future))
            return
        from concurrent.futures import FIRST_COMPLETED, wait

        while self._pending:
            done, _ = wait(list(self._pending), return_when=FIRST_COMPLETED)
            for future in done:
                finished = self._pending.pop(future)
                self._feed()  # the freed worker starts its next task before this one is read
                yield (*finished, *_outcome(future))


def _trial_size(spec: SubjectSpec, name: str) -> float:
    """A trial's priority in the task queue: its C3D file's size, which grows with its frames
    and so with the time its IK, ID and SO take (0 when the file cannot be seen)."""
    try:
        return float(os.path.getsize(spec.trials[name]))
    except (KeyError, OSError, TypeError):
        return 0.0


def _timeline_entry(function: Callable, args: tuple, worker: Mapping[str, Any], origin: float):
    """Where and when a task ran (seconds from the runner's start), for study.json."""
    subject = args[0].id if function is prepare_subject else args[0]
    entry = {"task": "prepare" if function is prepare_subject else "trial", "subject": subject}
    if function is process_trial:
        entry["trial"] = args[1]
    return {**entry, "worker": worker["pid"], "start_s": round(worker["began_unix"] - origin, 3),
            "end_s": round(worker["ended_unix"] - origin, 3)}  # fmt: skip


def _outcome(future) -> tuple[Any, BaseException | None, dict]:
    try:
        result, worker = future.result()
        return result, None, worker
    except Exception as error:
        return None, error, {}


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


def _subjects(
    config: StudyConfig, out: Path, progress, stages: _Stages, before_making=None
) -> tuple[list[SubjectSpec], dict]:
    """The study's subjects: made (synthetic ones, unless those of the last run are still
    there; ``before_making`` called first) or found in the config's folder."""
    if config.subjects.source == "synthetic":
        from histact.subjects.settings import SubjectsSettings

        raw = out / RAW_DIR
        n, seed = config.subjects.n, config.subjects.seed
        settings = SubjectsSettings(subjects=n, seed=seed)
        _remove_leftovers(raw)
        if stages.needed("subjects", {}, settings.record()):
            if before_making is not None:
                before_making()
            with stages("subjects"):
                # Imported only to make them (it loads scipy.signal: 1-2 s of a rerun).
                from histact.subjects.synthetic import generate_subjects

                made = generate_subjects(raw, settings)
                stages.wrote(made.paths, {"truth": made.manifest["truth"]})
            progress(f"generated {n} synthetic subject(s) (seed {seed}) in {raw}")
        else:
            progress(f"the {n} synthetic subject(s) (seed {seed}) in {raw} are unchanged")
        truth = stages.summary("subjects").get("truth")
        info = {"source": "synthetic", "folder": str(raw), "truth": truth}
        # Only the subjects generated now (an earlier, larger run may have left others).
        generated = {f"S{index:02d}" for index in range(1, config.subjects.n + 1)}
        return [s for s in find_subjects(raw, config) if s.id in generated], info
    from histact.session import SESSION_FILE, folder_subjects
    from histact.subjects.manifest import truth_line

    folder = Path(config.resolve(config.subjects.folder))
    info = {"source": "folder", "folder": str(folder)}
    session = folder_subjects(config)  # FOLDER/session.toml: its subjects, trials and kinds
    if session is not None:
        info.update(source="session", session=str(folder / SESSION_FILE))
        return session, info
    if truth_line(folder):
        info["truth"] = {"line": truth_line(folder)}
    return find_subjects(folder, config), info


def _environment() -> dict[str, str]:
    from importlib.metadata import version

    return {
        "histact": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": version("scipy"),
        "platform": platform.platform(),
    }


def _public(record: Mapping[str, Any]) -> dict[str, Any]:
    """A trial record without its in-memory arrays (for study.json)."""
    return {k: v for k, v in record.items() if k not in ("rows", "series", "forces")}


#: ``.<name>.<8 random characters>.tmp``: the temporary files and staging folders of
#: :mod:`histact.io.atomic` (tempfile's names).
_LEFTOVER = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


def _remove_leftovers(folder: Path) -> int:
    """Remove what an interrupted run left in ``folder`` (not below it): half-written files and
    staging folders of :mod:`histact.io.atomic`. None is in use: a study holds its output
    directory's lock. Returns how many were removed."""
    removed = 0
    if folder.is_dir():
        for path in folder.iterdir():
            if _LEFTOVER.match(path.name):
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
                removed += 1
    if removed:
        log.info(f"{folder}: removed {removed} leftover(s) of an interrupted run")
    return removed


def _lock(out: Path) -> int | None:
    """An exclusive lock on the output directory while this study runs into it (released
    when the process ends, killed or not); None where ``fcntl`` is not available."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return None
    handle = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(handle)
        raise HistactError(out, "another histact study is running into this directory") from None
    return handle


def config_from_record(record: Mapping[str, Any], base: str = "") -> StudyConfig:
    """The :class:`StudyConfig` a study recorded (``study.json``'s ``config``): the sections'
    values as written, relative paths taken from ``base`` (the config file's folder)."""
    sections = {name: dict(record[name]) for name in SECTIONS if name in record}
    sections.get("history", {}).pop("resolved_params", None)
    sections.get("run", {}).pop("description", None)
    config = config_from_dict({"name": record.get("name", "study"), **sections})
    return dataclasses.replace(config, base=base, source=str(record.get("config_file", "")))


def resume_config(out: PathLike) -> StudyConfig:
    """The config of the study last run into ``out`` (its ``study.json``), for ``--resume``."""
    path = Path(out) / STUDY_FILE
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        config = record["config"]
    except FileNotFoundError:
        raise HistactError(out, "no study to resume (no study.json)") from None
    except (OSError, ValueError, KeyError, TypeError):
        raise HistactError(path, "cannot be read as a study record: no study to resume") from None
    return config_from_record(config, str(record.get("config_base", "")))


def run_study(
    config: StudyConfig,
    out: PathLike,
    *,
    progress: Callable[[str], None] | None = None,
    force: bool | str | Iterable[str] | None = None,
    resume: bool = False,
) -> StudyResult:
    """Run the study (module docstring) into ``out``; returns a :class:`StudyResult`.

    Incremental: a stage whose key (its inputs' content, its settings, histact's version) is
    the one recorded in ``out`` is not run again (:mod:`histact.incremental`). ``force``:
    ``True``/``"all"`` runs every stage, a stage name (or several) that stage and everything
    downstream of it. ``resume``: continue an interrupted run (``out/study.json`` must exist;
    :func:`resume_config` gives its config): the finished trials are kept, the half-written
    ones redone, as on any rerun.

    Raises :class:`HistactError` only for what stops the whole study before it starts (a bad
    config, model, muscle map or plug-in, no subjects, another study running into ``out``);
    everything per subject or trial is caught and recorded."""
    from histact.emg_bounds import load_muscle_map
    from histact.model.osim import load_model
    from histact.plugins.base import get_plugin
    from histact.resources import DEFAULT_MUSCLE_MAP, model_argument

    started = clock.perf_counter()
    out = Path(out)
    forced = forced_stages(force)
    check_config(config)
    # Fail early, before anything is written, on what every trial needs (unless this model
    # and map, to the byte, were read by the last run into ``out``).
    model_path = model_argument(config.resolve(config.model.path))
    map_path = config.resolve(config.model.muscle_map)
    map_path = DEFAULT_MUSCLE_MAP if map_path == "default" else map_path
    checks = _checks_key(out, model_path, map_path)
    if forced or checks is None or _recorded_key(out, "checks") != checks.key:
        model = load_model(model_path)
        absent = load_muscle_map(map_path).absent_from(model.muscle_names)
        if absent:  # a study without EMG of them needs none: said, not refused
            log.warning(
                f"{map_path}: {'; '.join(absent)} not muscles of the model {model.name!r}: "
                "trials with EMG of them fail at static optimization (give [model] muscle_map "
                "the model's names)"
            )
    plugin = get_plugin(config.history.plugin)
    resolved_params = plugin.resolve(dict(config.history.params))
    if config.subjects.source == "folder":  # a session.toml or a missing session folder:
        from histact.session import folder_subjects  # before anything exists

        if folder_subjects(config) is None:
            find_subjects(config.resolve(config.subjects.folder), config)
    if out.exists() and not out.is_dir():
        raise HistactError(out, "exists and is not a directory")
    if resume and not (out / STUDY_FILE).is_file():
        raise HistactError(out, "no study to resume (no study.json)")
    out.mkdir(parents=True, exist_ok=True)
    lock = _lock(out)
    log_file = _log_to(out / LOG_FILE, append=resume)
    try:
        if not resume:  # a resumed run's tasks start at whatever stage was cut short
            _fork_server_early(config, out, forced)
        run = _StudyRun(config, out, started, progress, forced, resume)
        if checks is not None:
            run.stages.new.record("checks", checks, [], run.stages.hashes, 0.0)
        return run.execute(resolved_params)
    finally:
        from histact.processes import close_warm_pools, stop_unused_fork_server

        close_warm_pools()  # a figure pool started ahead that the report did not take
        stop_unused_fork_server()  # one started early for a rerun that had nothing to run
        logging.getLogger("histact").removeHandler(log_file)
        log_file.close()
        if lock is not None:
            os.close(lock)


def _fork_server_early(config: StudyConfig, out: Path, forced: frozenset[str]) -> None:
    """On a rerun into ``out`` on a process pool, the fork server started now, importing what
    tasks from the history stage on need (:func:`worker_modules`), while this process checks
    what it can reuse: a rerun after a change of ``[history]`` then starts its tasks about a
    second sooner. Not where a stage before history is forced (its tasks need IK, ID and SO:
    the pool starts the server with those when its first task runs). A rerun whose tasks do
    start earlier imports the rest in its workers."""
    if config.run.executor != "process" or not (out / STUDY_FILE).is_file():
        return
    if forced and not forced <= RERUN_STAGES:
        return
    from histact.processes import start_rerun_fork_server

    start_rerun_fork_server()


def _checks_key(out: Path, model: Path, muscle_map) -> StageKey | None:
    """The key of the checks before a study starts: the model's and the map's content."""
    try:
        return stage_key("checks", {"model": model, "muscle_map": muscle_map}, {}, Hashes())
    except (HistactError, OSError):
        return None  # the checks themselves say what is wrong


def _recorded_key(folder: Path, name: str) -> str | None:
    if not folder.is_dir():
        return None
    return Manifest.read(folder).stages.get(name, {}).get("key")


def _log_to(path: Path, append: bool = False) -> logging.Handler:
    """Every message of this run (debug included) into ``path`` (``study.log``; a resumed run
    adds to the interrupted one's)."""
    handler = logging.FileHandler(path, mode="a" if append else "w", encoding="utf-8")
    handler.setLevel(logging.DEBUG)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    logger = logging.getLogger("histact")
    logger.setLevel(logging.DEBUG)
    logger.addHandler(handler)
    return handler


#: What the evaluation writes into the report's folder (beside the trials' evaluation folders).
EVALUATION_FILES = ("stats.csv", "evaluation.csv", "evaluation.md", "k_fit.csv",
                    "k_sensitivity.csv", "figures/k_fit.png")  # fmt: skip

#: The rows of the time table (study.json and the report), in the order of the pipeline.
TIME_ROWS = ("process start-up", *STAGES)


class _StudyRun:
    """One run of a study: the tasks, then the report and ``study.json``."""

    def __init__(self, config: StudyConfig, out: Path, started: float, progress, forced, resume):
        self.config, self.out, self.started = config, out, started
        self.progress, self.forced, self.resume = progress, forced, resume
        self.wall: dict[str, float] = {}
        self.startup: dict[int, float] = {}  # worker pid -> seconds until its first task
        self.timeline: list[dict[str, Any]] = []  # the tasks, where and when each ran
        self._figure_pool_started = False
        # The study's own stages (synthetic subjects, report) in out/stages.json.
        self.stages = _Stages(Manifest.read(out), force=forced, persist=True)

    def say(self, message: str) -> None:
        log.info(message)
        if self.progress is not None:
            self.progress(message)

    def _phase(self, name: str, since: float) -> None:
        self.wall[name] = round(self.wall.get(name, 0.0) + clock.perf_counter() - since, 3)

    def execute(self, resolved_params) -> StudyResult:
        config, out = self.config, self.out
        _remove_leftovers(out)
        parameters = config.record()
        parameters["history"]["resolved_params"] = resolved_params.as_dict()
        write_json(
            out / STUDY_FILE,
            nan_free({"state": "running", "histact_version": __version__,
                      "started_unix_s": round(clock.time(), 3), "config": parameters,
                      "config_base": config.base, "force": sorted(self.forced),
                      "resume": self.resume}),
        )  # fmt: skip
        if self.resume:
            self.say(f"resuming the study in {out}: finished stages are kept")
        subjects = info = None
        if config.subjects.source == "folder":
            phase = clock.perf_counter()
            subjects, info = _subjects(config, out, self.say, self.stages)
            self._phase("subjects", phase)
            expected = sum(len(subject_config(s, config).trials.movements) for s in subjects)
        else:
            expected = config.subjects.n * len(config.trials.movements)
        workers = config.run.workers or min(os.cpu_count() or 1, max(expected, 1))
        runner = _Runner(
            config.run.executor, workers, config.run.dask_address, config.run.dask_processes
        )
        importing: list = []
        _MustRun.last_stage = ""  # this run's dry passes say what the first task needs
        with contextlib.ExitStack() as stack:

            def start() -> None:
                """The executor, started when the first task has to run (never on a rerun
                that reuses everything); its workers start while the subjects are made."""
                if not runner.started:
                    evaluation = bool(config.compare.design)  # None: design "none"
                    runner.preload = worker_modules(_MustRun.last_stage, evaluation)
                    if evaluation:
                        # the evaluation's statistics, joined before this run returns
                        importing.append(_import_meanwhile("scipy.stats"))
                    stack.enter_context(runner)
                    self.wall["runner_start"] = runner.start_seconds
                    self.say(f"running on {runner.description}")
                    runner.warm_up()

            if subjects is None:
                phase = clock.perf_counter()
                subjects, info = _subjects(config, out, self.say, self.stages, start)
                self._phase("subjects", phase)
            self.say(f"{len(subjects)} subject(s): {', '.join(s.id for s in subjects)}")
            phase = clock.perf_counter()
            prepared, records = self._tasks(runner, subjects, start)
            self._phase("tasks", phase)
        parameters["run"]["description"] = runner.description
        try:
            return self._finish(subjects, info, prepared, records, parameters)
        finally:
            for thread in importing:
                thread.join()

    def _tasks(self, runner: _Runner, subjects: list[SubjectSpec], start: Callable[[], None]):
        """Each subject's preparation, and each of its trials as soon as it is prepared. Where
        tasks run in worker processes, this process first sees whether a task has anything
        to run (a dry pass: hashes, no writes); one that has not is read back here."""
        config, out = self.config, str(self.out)
        prepared: dict[str, dict[str, Any]] = {}
        records: dict[tuple[str, str], dict[str, Any]] = {}
        done: list[tuple] = []  # tasks read back here: (function, args, result, None, {})

        def submit(function: Callable, *args, priority: float = math.inf) -> None:
            if runner.starts_processes:
                result = function(*args, dry=True)
                if result is not None:
                    done.append((function, args, result, None, {}))
                    return
            start()
            runner.submit(function, *args, priority=priority)

        def finished() -> Iterator[tuple]:
            while done or runner.busy:
                while done:
                    yield done.pop(0)
                yield from runner.completed()

        for spec in subjects:
            submit(prepare_subject, spec, config, out, self.forced)
        # One bar (bars do not nest) over the study's trials, a trial counted when it is
        # recorded; the subjects prepared and the last trial's status beside it.
        with bar(len(subjects) * len(config.trials.movements), "trials", "trial") as shown:
            self._collect(finished(), prepared, records, runner, submit, shown, len(subjects))
        return prepared, records

    def _collect(self, finished, prepared, records, runner, submit, shown, n_subjects) -> None:
        """The tasks' results, as they finish, into ``prepared`` and ``records`` (submitting
        each prepared subject's trials); ``shown``: the progress bar."""
        config, out = self.config, str(self.out)
        for function, args, result, error, worker in finished:
            if worker.get("pid", os.getpid()) != os.getpid():
                self.startup.setdefault(worker["pid"], worker["ready_unix"] - runner.started_unix)
                if function is prepare_subject or function is process_trial:
                    self.timeline.append(
                        _timeline_entry(function, args, worker, runner.started_unix)
                    )
            if function is prepare_subject:
                spec = args[0]
                if error is not None:
                    result = {"subject": spec.id, "model": None, "notes": [], "trials": {},
                              "scale": None, "stages": {}}  # fmt: skip
                    for name in subject_config(spec, config).trials.movements:
                        result["trials"][name] = _failure(spec.id, name, "prepare", error)
                prepared[spec.id] = result
                ok = [n for n, t in result["trials"].items() if t["status"] == OK]
                scaled = "scaled" if result["model"] else "NOT scaled"
                self.say(f"{spec.id}: imported/prepared {len(ok)} trial(s); model {scaled}"
                         f"{_reused(result['stages'])}")  # fmt: skip
                own = subject_config(spec, config, result)
                for name in own.trials.movements:
                    trial = result["trials"].get(name)
                    if trial and trial["status"] == OK and result["model"]:
                        submit(process_trial, spec.id, name, result["model"], own, out,
                               self.forced, priority=_trial_size(spec, name))  # fmt: skip
                    elif trial:
                        records[(spec.id, name)] = trial
                        shown.update()
                shown.set_postfix_str(f"{len(prepared)}/{n_subjects} subjects prepared")
            elif function is process_trial:
                subject, name = args[0], args[1]
                if error is not None:
                    result = _failure(subject, name, "worker", error)
                before = prepared[subject]["trials"][name]
                ran_here = dict(result.get("stages", {}))
                result["timings_s"] = {**before.get("timings_s", {}),
                                       **result.get("timings_s", {})}  # fmt: skip
                result["stages"] = {**before.get("stages", {}), **ran_here}
                records[(subject, name)] = result
                if result["status"] == OK:
                    seconds = sum(result["timings_s"].values())
                    self.say(f"{subject} {name}: ok ({seconds:.1f} s){_reused(ran_here)}")
                else:
                    self.say(f"{subject} {name}: FAILED at {result['stage']}: {result['error']}")
                shown.update()
                self._figures_ahead(runner, len(prepared) == n_subjects)
                status = "ok" if result["status"] == OK else f"FAILED at {result['stage']}"
                shown.set_postfix_str(f"{len(prepared)}/{n_subjects} subjects prepared; "
                                      f"{subject} {name}: {status}")  # fmt: skip

    def _figures_ahead(self, runner: _Runner, all_prepared: bool) -> None:
        """Once the last trials run and a worker idles, start the processes that will draw the
        report's figures, so that they import matplotlib meanwhile
        (:func:`histact.processes.start_warm_pool`; shut down at the end if the report does
        not take them)."""
        workers = _figure_workers(self.config)
        if (
            self._figure_pool_started
            or not runner.started  # nothing ran in worker processes: no pool to start
            or not all_prepared
            or workers < 2
            or not self.config.report.figures
            or runner.idle_workers == 0
        ):
            return
        from histact.processes import start_warm_pool

        self._figure_pool_started = True
        start_warm_pool(workers, FIGURE_MODULES)

    def time_table(self, prepared, ordered) -> dict[str, dict[str, Any]]:
        """Per stage: how many units ran and were reused, the seconds they took now (summed
        over tasks) and the seconds the results cost when computed (reused ones included)."""
        table = {row: {"ran": 0, "reused": 0, "seconds": 0.0, "computed_s": 0.0}
                 for row in TIME_ROWS}  # fmt: skip
        statuses = list(self.stages.status.values())
        for subject in prepared.values():
            statuses += subject.get("stages", {}).values()
        for record in ordered:
            statuses += [s for s in record.get("stages", {}).values()
                         if s["stage"] not in ("import",)]  # fmt: skip
        for status in statuses:
            row = table[status["stage"]]
            if status["ran"]:
                row["ran"] += 1
                row["seconds"] += status.get("seconds", 0.0)
                row["computed_s"] += status.get("seconds", 0.0)
            else:
                row["reused"] += 1
                row["computed_s"] += status.get("computed_s") or 0.0
        for record in ordered:  # evaluated in the trial's task (_evaluate_in_task)
            seconds = (record.get("timings_s") or {}).get("evaluate", 0.0)
            table["evaluate"]["seconds"] += seconds
            table["evaluate"]["computed_s"] += seconds
        startup = table["process start-up"]
        startup["ran"] = len(self.startup)
        startup["seconds"] = startup["computed_s"] = sum(self.startup.values())
        for row in table.values():
            row["seconds"] = round(row["seconds"], 3)
            row["computed_s"] = round(row["computed_s"], 3)
        return table

    def _finish(self, subjects, subjects_info, prepared, records, parameters) -> StudyResult:
        from histact.session import write_session_report
        from histact.stages import report

        config, out = self.config, self.out
        ordered = [
            records[(spec.id, name)]
            for spec in subjects
            for name in subject_config(spec, config).trials.movements
            if (spec.id, name) in records
        ]
        _normalize_checks(ordered, prepared)
        rows = [row for record in ordered if record["status"] == OK for row in record["rows"]]
        failures = [
            {k: record.get(k, "") for k in ("subject", "trial", "stage", "error")}
            for record in ordered
            if record["status"] != OK
        ]
        mvic_failures = [
            {k: t.get(k, "") for k in ("subject", "trial", "stage", "error")}
            for spec in subjects
            for name, t in prepared[spec.id]["trials"].items()
            if name in subject_config(spec, config).trials.mvic and t["status"] != OK
        ]
        notes = _notes(config, subjects, prepared, ordered, mvic_failures)
        if subjects_info.get("truth"):
            notes.insert(0, f"synthetic subjects' {subjects_info['truth']['line']}")

        phase = clock.perf_counter()
        table = self.time_table(prepared, ordered)
        from histact.evaluation.report import recorded_timings

        # the report's table (the report's own time: until the table is written); the
        # evaluation runs after it (in the report rebuilt after the evaluation, and study.json)
        shown = recorded_timings({"stages": table})
        del shown["evaluate"]
        elapsed = lambda: clock.perf_counter() - phase  # noqa: E731
        shown["report"].update({"ran": 1, "seconds (this run)": elapsed,
                                "seconds (when computed)": elapsed})  # fmt: skip
        example_trials = {}
        for record in ordered:
            if (
                record["status"] == OK
                and record["rows"]
                and record["movement"] not in example_trials
            ):
                example_trials[record["movement"]] = record
        from histact.evaluation.report import study_title

        # With an evaluation to follow, the figures are drawn once, in the report rebuilt after
        # it (_final_report); this report has the tables, there while the evaluation runs.
        evaluate = bool(config.compare.design) and bool(rows)  # trials with EMG compared
        settings = dataclasses.replace(
            config.report,
            title=study_title(parameters),
            figures=config.report.figures and not evaluate,
        )
        truth = subjects_info.get("truth")
        inputs = report.ReportInputs(
            rows=tuple(rows),
            failures=tuple(failures + mvic_failures),
            parameters=parameters,
            notes=tuple(notes),
            timings=shown,
            trials=tuple(_public(r) for r in ordered),
            truth=truth,
            workers=_figure_workers(config),
            memory=_memory(ordered),
        )
        values = {
            "rows": [dataclasses.asdict(row) for row in rows],
            "checks": [
                [r["subject"], r["trial"], r.get("checks"), r.get("muscles")]
                for r in ordered
                if r["status"] == OK
            ],
            "failures": list(inputs.failures),
            "notes": notes,
            "parameters": parameters,
            "truth": nan_free(truth) if truth else None,
            "examples": {
                movement: [r["subject"], r["trial"], r["stages"]["compare"].get("key")]
                for movement, r in example_trials.items()
            },
            # what the figures and diagnostics are read from: each trial's stages, by key
            "trials": {f"{r['subject']}/{r['trial']}": {s: v.get("key")
                                                        for s, v in r["stages"].items()}
                       for r in ordered if r["status"] == OK},
        }  # fmt: skip
        reporting = report.run(inputs, settings)
        if self.stages.needed("report", {}, settings, values):
            with self.stages("report"):
                specs = {spec.id: spec for spec in subjects}
                examples = {  # the figures' (none drawn here when an evaluation follows)
                    movement: _example(record, subject_config(specs[record["subject"]], config,
                                                              prepared[record["subject"]]), out)
                    for movement, record in example_trials.items()
                    if settings.figures
                }  # fmt: skip
                reporting = report.run(dataclasses.replace(inputs, examples=examples), settings)
                evaluated = self.stages.old.stages.get("evaluate", {}).get("outputs", {})
                kept = [rel for rel in evaluated if rel.startswith(f"{REPORT_DIR}/")]
                if evaluate and config.report.figures:  # drawn after the evaluation, where
                    kept += _figure_files(out / REPORT_DIR)  # unchanged ones are reused
                with _kept(out, kept):
                    names = reporting.write(out / REPORT_DIR)  # replaces the folder
                    names = (*names, *write_session_report(out / REPORT_DIR, ordered))
                self.stages.wrote([out / REPORT_DIR / name for name in names])
        report_files = tuple(
            str(Path(rel).relative_to(REPORT_DIR)) for rel in self.stages.outputs("report")
        )
        self._phase("report", phase)
        table = self.time_table(prepared, ordered)  # with the report's own time
        self.wall["total"] = round(clock.perf_counter() - self.started, 3)
        summary = list(reporting.summary)
        record = {
            "state": "finished",
            "histact_version": __version__,
            "created_unix_s": round(clock.time(), 3),
            "environment": _environment(),
            "config": parameters,
            "config_base": config.base,
            "force": sorted(self.forced),
            "resume": self.resume,
            "subjects_source": subjects_info,
            "subjects": {
                spec.id: _subject_record(spec, prepared[spec.id], subject_config(spec, config))
                for spec in subjects
            },
            "trials": [_public(r) for r in ordered],
            "stages": self.stages.status,
            "counts": {
                "trials": len(ordered),
                "succeeded": sum(1 for r in ordered if r["status"] == OK),
                "failed": sum(1 for r in ordered if r["status"] != OK),
            },
            "summary": [nan_free(s.as_dict()) for s in summary],
            "notes": notes,  # the report's (histact report DIR reads them)
            "report": {"directory": str(out / REPORT_DIR), "files": list(report_files)},
            "timings_s": {
                "stages": table,
                "process_startup": {str(pid): round(s, 3) for pid, s in self.startup.items()},
                "timeline": self.timeline,
                "wall": self.wall,
            },
            "exit_code_rule": "0 if at least one movement trial succeeded (failures are "
            "warnings), 1 if none did",
        }
        write_json(out / STUDY_FILE, nan_free(record))
        if evaluate:
            # After the report (which replaces report/), from study.json's trials; the
            # figures that do not depend on it are drawn meanwhile, by other processes
            # (report.draw_figures_ahead), and found drawn by _final_report.
            ahead = None
            if config.report.figures and self.stages.status["report"]["ran"]:
                from histact.evaluation.report import draw_figures_ahead

                phase = clock.perf_counter()
                ahead = draw_figures_ahead(out, _figure_workers(config), _memory(ordered),
                                           png=config.report.png)  # fmt: skip
                self._phase("report", phase)
            phase = clock.perf_counter()
            try:
                record["evaluation"] = self._evaluate(ordered)
                if ahead is not None:  # its curves on the pool, not in this process
                    try:
                        ahead.add_k_curves(out / REPORT_DIR / "k_curves.csv")
                    except Exception as error:  # the report rebuilt next draws them instead
                        log.warning("report: K curves not drawn ahead: %s", error)
            finally:
                self._phase("evaluate", phase)
                if ahead is not None:
                    phase = clock.perf_counter()
                    drawn = ahead.finish()
                    self._phase("report", phase)
                    self.say(f"report: {drawn} figure(s) drawn while the evaluation ran")
            record["timings_s"]["stages"] = self.time_table(prepared, ordered)
            record["stages"] = self.stages.status
            self.wall["total"] = round(clock.perf_counter() - self.started, 3)
            write_json(out / STUDY_FILE, nan_free(record))
            rebuilt = self._final_report(settings.title, config.report.figures, ordered)
            report_folder = out / REPORT_DIR
            report_files = rebuilt or tuple(sorted(
                str(p.relative_to(report_folder)) for p in report_folder.rglob("*") if p.is_file()
            ))  # fmt: skip
            record["report"]["files"] = list(report_files)
            if rebuilt is not None:
                record["timings_s"]["stages"] = self.time_table(prepared, ordered)
                self.wall["total"] = round(clock.perf_counter() - self.started, 3)
                write_json(out / STUDY_FILE, nan_free(record))
        return StudyResult(out, tuple(ordered), tuple(rows), tuple(summary), report_files, record)

    def _final_report(self, title: str, figures: bool, ordered) -> tuple[str, ...] | None:
        """report/ rebuilt from study.json after the evaluation, with its tables and the
        figures (drawn only now, once), when the report or the evaluation ran in this run (not
        when both were reused: the report there is this one). The report stage's recorded
        outputs become the rebuilt files, so the next run reuses them. The report's file names
        (the evaluation's there included), or None when not rebuilt."""
        from histact.evaluation.report import refresh_report

        status = self.stages.status
        if not any(status.get(name, {}).get("ran") for name in ("report", "evaluate")):
            return None
        phase = clock.perf_counter()
        from histact.session import write_session_report

        names = refresh_report(self.out, title=title, figures=figures,
                               workers=_figure_workers(self.config), memory=_memory(ordered),
                               png=self.config.report.png)  # fmt: skip
        report = self.out / REPORT_DIR
        names = (*names, *write_session_report(report, ordered))  # residuals, muscles
        evaluated = set(self.stages.new.stages.get("evaluate", {}).get("outputs", {}))
        own = [report / n for n in names if f"{REPORT_DIR}/{n}" not in evaluated]
        # the report's cost when computed includes this pass when the report ran now
        seconds = clock.perf_counter() - phase if status["report"]["ran"] else 0.0
        self.stages.new.replace_outputs("report", own, self.stages.hashes, seconds)
        self.stages.new.rehash(["evaluate"], self.stages.hashes)
        self.stages.new.write()
        if status["report"]["ran"]:
            status["report"]["seconds"] = round(status["report"].get("seconds", 0.0) + seconds, 4)
        self._phase("report", phase)
        return names

    def _evaluate(self, ordered) -> dict[str, Any]:
        """The study under ``compare.design`` (issue 13), after its trials: per-trial folders
        and the report's stats.csv, evaluation.md and, with ``history.fit``, k_fit.csv. A stage
        of the study's own: its key holds the keys of every trial's stages, so it is reused
        while no trial changed."""
        from histact.evaluation.evaluate import EVALUATION_DIR
        from histact.evaluation.study_evaluation import evaluate_study, write_study_evaluation

        config, out = self.config, self.out
        design = config.compare.design
        trials = {
            f"{r['subject']}/{r['trial']}": {s: v.get("key") for s, v in r["stages"].items()}
            for r in ordered
            if r["status"] == OK
        }
        settings = {name: config.section(name) for name in ("emg", "id", "so", "history")}
        settings["compare"] = config.compare
        settings["design"] = config.compare.design_settings().record()
        if self.stages.needed("evaluate", {}, settings, {"trials": trials}):
            with self.stages("evaluate"):
                evaluated = [r for r in ordered if r["status"] == OK]
                folders = [Path(r["outputs"]) / EVALUATION_DIR / design for r in evaluated]
                # The K fit's sensitivity to the sharing criterion: the design under each of
                # these static-optimization costs too, in <design>+so-<cost>/.
                costs = config.history.fit_costs if config.history.fit else ()
                costs = tuple(c for c in dict.fromkeys(costs) if c != config.so.cost)
                variants = [
                    Path(r["outputs"]) / EVALUATION_DIR / f"{design}+so-{cost}"
                    for cost in costs
                    for r in evaluated
                ]
                if "evaluate" in self.forced:  # but not what the trials' tasks evaluated now
                    for record, folder in zip(evaluated, folders, strict=True):
                        if "evaluate" not in (record.get("timings_s") or {}):
                            shutil.rmtree(folder, ignore_errors=True)
                    for folder in variants:
                        shutil.rmtree(folder, ignore_errors=True)
                folders += variants
                workers = config.run.workers or os.cpu_count() or 1
                try:
                    done = evaluate_study(out, config.compare.design_settings(), workers=workers)
                    for cost in costs:
                        evaluate_study(
                            out, config.compare.design_settings(), workers=workers, so_cost=cost
                        )
                    summary = write_study_evaluation(  # the report draws the K curves
                        out, [design], fit=config.history.fit, sensitivity_costs=costs,
                        k_figure="report" if config.report.figures else "none",
                    )  # fmt: skip
                except HistactError as error:
                    self.say(f"evaluation under design {design} failed: {error.message}")
                    return {"design": design, "error": f"{error.source or ''}: {error.message}"}
                self.say(f"evaluated under design {design}: {REPORT_DIR}/stats.csv, evaluation.md")
                written = [
                    p for folder in folders for p in sorted(folder.rglob("*")) if p.is_file()
                ]
                report = out / REPORT_DIR
                written += [report / name for name in EVALUATION_FILES if (report / name).is_file()]
                self.stages.wrote(written, nan_free({"design": design, "trials": done, **summary}))
        return self.stages.summary("evaluate")


def _import_meanwhile(name: str):
    """Import module ``name`` on a thread of this process while it waits for its workers
    (scipy.stats, which the evaluation's statistics need here: some 2.5 CPU s on this
    machine, otherwise spent after the trials, in the evaluation's critical path); returns
    the thread. A failed import is left to the code that needs it, which imports it again."""
    import importlib
    import threading

    def load() -> None:
        with contextlib.suppress(Exception):
            importlib.import_module(name)

    thread = threading.Thread(target=load, name=f"import {name}", daemon=True)
    thread.start()
    return thread


def _memory(ordered) -> dict[tuple[str, str], dict[str, Any]]:
    """The trials' series and force tables this run's tasks returned (the report's figure
    data, not read again from their files)."""
    return {(r["subject"], r["trial"]): {"series": r.get("series"), "forces": r.get("forces")}
            for r in ordered if r.get("series") is not None}  # fmt: skip


def _figure_files(report: Path) -> list[str]:
    """The figures of a report folder (relative to its parent), with their content keys
    (:data:`histact.evaluation.report.FIGURE_KEYS_FILE`): kept while the report stage replaces
    the folder, so that the report rebuilt after the evaluation reuses those unchanged."""
    from histact.evaluation.report import FIGURES_DIR

    folder = report / FIGURES_DIR
    if not folder.is_dir():
        return []
    files = sorted(p for p in folder.iterdir() if p.is_file())
    return [p.relative_to(report.parent).as_posix() for p in files]


def _figure_workers(config: StudyConfig) -> int:
    """Processes drawing the report's figures: the run's workers when its trials ran on a
    process pool (whose start method the main module then allows), else one."""
    if config.run.executor != "process":
        return 1
    return config.run.workers or os.cpu_count() or 1


def _normalize_checks(records, prepared) -> None:
    """Each trial's residual and reserve checks against its subject's body weight and height
    (:func:`histact.session.normalized_checks`), in place."""
    from histact.session import normalized_checks

    for record in records:
        if record.get("checks"):
            subject = prepared.get(record["subject"], {})
            record["checks"] = normalized_checks(
                record["checks"], subject.get("mass_kg"), subject.get("height_m")
            )


def _reused(stages: Mapping[str, Mapping[str, Any]]) -> str:
    """``"; 3 of 5 stages reused"`` for a progress line ("" when none was)."""
    reused = sum(1 for status in stages.values() if not status["ran"])
    return f"; {reused} of {len(stages)} stage(s) reused" if reused else ""


def _example(record: Mapping[str, Any], config: StudyConfig, out: Path):
    """A trial's compared series for the report's figure: as its task returned them, or read
    back from its files when its compare stage was reused."""
    if record.get("series") is not None:
        return record["series"]
    return _compare(record["subject"], record["trial"], config, out / record["subject"]
                    / record["trial"]).series  # fmt: skip


def _notes(config: StudyConfig, subjects, prepared, ordered, mvic_failures) -> list[str]:
    """The report's notes: the subjects' (in the subjects' order, not the order they finished
    in), the EMG band, flagged SO frames, failed MVICs."""
    notes = [f"{spec.id}: {note}" for spec in subjects for note in prepared[spec.id]["notes"]]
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
    return notes


def _subject_record(spec: SubjectSpec, prepared: Mapping[str, Any], config: StudyConfig):
    """study.json's record of a subject."""
    trials = prepared["trials"]
    return {
        "mass_kg": spec.mass_kg,
        "height_m": spec.height_m,
        "mass_source": spec.mass_source,
        "trials_found": spec.trials,
        "model": prepared.get("model"),
        "scale": prepared.get("scale"),
        "static": {
            name: _public(t)
            for name, t in trials.items()
            if name in config.scale.static_trials
            and name not in (*config.trials.movements, *config.trials.mvic)
        },
        "notes": prepared.get("notes", []),
        "timings_s": prepared.get("timings_s", {}),
        "stages": prepared.get("stages", {}),
        "mvic": {name: _public(t) for name, t in trials.items() if name in config.trials.mvic},
        "emg": prepared.get("emg"),
    }


__all__ = [
    "DEFAULT_CONFIG",
    "StudyConfig",
    "StudyResult",
    "config_from_dict",
    "config_from_record",
    "find_subjects",
    "prepare_subject",
    "process_trial",
    "read_config",
    "resume_config",
    "run_study",
]
