"""Must-show of issue 13: is a history effect found when it is there, and only then?

For every truth condition and seed, a cohort of synthetic-truth subjects (issue 12,
:func:`histact.subjects.synthetic.generate_subjects`) goes through the whole study
(``histact study``, which also evaluates it under design ``leave-one-out``), then under design
``paper``, and c·K is fitted on ``leave-one-out``; the seeds are then pooled:

* truth ``history`` with K_hist = 10 (and 30), c = 1, design ``leave-one-out``: the power of the
  paired Wilcoxon test over subjects (p < 0.05 with A_mod closer to the EMG) per movement and
  muscle, and the share of seeds in which K̂ lies within 25 % of the truth's c·K;
* truth ``plain`` (K = 0): the false-positive rate (p < 0.05, either direction, and with A_mod
  closer) and the share of seeds whose K̂ CI contains 0; the same data under design ``paper``
  (the old, predetermined pattern, with its sign agreement);
* a detection-limit curve: power against the truth's own history effect, the RMS over the
  movement (the quiet standing before and after left out) of A − A_no_history (``truth/``),
  divided by the EMG's own error, the RMS of the study's normalised EMG − the truth's A over
  the same frames; with the effect at 80 % power.

Usage::

    .venv/bin/python validation/history_identification.py --out /work/validation_output/run \\
        [--seeds 10] [--subjects 7] [--k-hist 10 30] [--parallel 1] [--bootstrap 500] \\
        [--trials heel_raise_01 squat_01 squat_fast_01 squat_fast_loaded_01] [--quick] \\
        [--inputs truth [--stride 4]] [--cycles 10] [--fiber-kinematics elastic_tendon]
        [--so-cost uniform|volume|stress]

Resumable per seed: a seed whose ``done.json`` exists is not run again (and the generation and
the study of a seed are kept when they finished); ``--parallel`` seeds run at once, each serial
inside. Jobs run in this order: the first K and plain seed by seed (K = 10 and plain for seed 1,
then seed 2, ...), then the further K values seed by seed, so a run stopped early has the same
seeds for the first K and plain. ``--trials``: the movement
trials every subject does (default: the generator's protocol, where only the pilot subject S01
does the four pilot squats, so those have one subject and no subject-level test). ``--quick``:
1 seed, 3 subjects, K = 10 and plain, the protocol's heel raise and squat, 200 resamples.
``--report-only``: pool the seeds done so far without running any. ``--cycles N``: every
movement trial with N cycles (the generator's; with ``--inputs pipeline`` the C3D files hold
them). ``--prune`` (``--inputs pipeline``): a finished seed keeps only what ``--report-only``
and ``chain_split.py`` read (:data:`PRUNE_KEEP`), some 50 MB of a seed's 1.8 GB (7 subjects,
3 cycles) or 4 GB (10 cycles).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # seeds in parallel, each on one thread
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HISTACT = [sys.executable, "-m", "histact"]
ALPHA = 0.05
K_TOLERANCE = 0.25
POWER_TARGET = 0.8
DESIGNS = ("leave-one-out", "paper")
FIT_DESIGN = "leave-one-out"
UNITS_FILE = "k_units.npz"  # a seed's K units (fit design), kept for --report-only
WITHIN_DESIGN = FIT_DESIGN + "+within-cycle"  # histact.evaluation.k_fit.WITHIN_SUFFIX
#: Which k_fit columns give K̂ and its CI for the rows of a design.
FIT_COLUMNS = {
    FIT_DESIGN: ("k_hat", "ci_low", "ci_high"),
    WITHIN_DESIGN: ("k_within", "k_within_ci_low", "k_within_ci_high"),
}


def condition_name(k: float) -> str:
    return "plain" if k == 0 else f"history_K{k:g}"


def run(command: list[str], log: Path) -> None:
    with open(log, "a", encoding="utf-8") as handle:
        handle.write("$ " + " ".join(command) + "\n")
        handle.flush()
        done = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed (exit {done.returncode}); see {log}")


def _window(time_s: np.ndarray) -> np.ndarray:
    """The movement frames of a synthetic trial: the generator's quiet standing
    (:data:`histact.subjects.synthetic.QUIET` s) at either end left out."""
    from histact.subjects.synthetic import QUIET

    return (time_s >= time_s[0] + QUIET) & (time_s <= time_s[-1] - QUIET)


def truth_effects(raw: Path, study: Path) -> dict[str, dict[str, dict[str, float]]]:
    """Per movement and paper muscle, means over subjects, sides and trials of: the RMS of
    A − A_no_history over the movement (``rms_dA``), the RMS of the study's normalised EMG − A
    over the same frames (``emg_error``: the EMG's own error against the truth) and the peak
    |dF|/F where the force is at least 10 % of its peak (``peak_dF_over_F``)."""
    from histact.emg_bounds import load_muscle_map
    from histact.evaluation.compare import movement_of
    from histact.io.sto import read_sto
    from histact.resources import DEFAULT_MUSCLE_MAP

    the_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    paper_of = {m: key.rsplit("_", 1)[0] for key, m in the_map.muscles.items()}
    values: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    for trial_dir in sorted(raw.glob("S*/truth/*")):
        emg_file = study / trial_dir.parts[-3] / trial_dir.name / "emg.sto"
        if not (trial_dir / "dF.sto").is_file() or not emg_file.is_file():
            continue  # MVIC trials, static, or a trial the study did not keep
        a = read_sto(trial_dir / "activation.sto")
        plain = read_sto(trial_dir / "activation_no_history.sto")
        dF, force = read_sto(trial_dir / "dF.sto"), read_sto(trial_dir / "force.sto")
        emg = read_sto(emg_file)
        window = _window(a.time)
        channel_of = {the_map.muscle_for_channel(c): c for c in emg.labels}
        for label in a.labels:
            if label not in paper_of or label not in channel_of:
                continue
            truth_a = a.column(label)
            diff = (truth_a - plain.column(label))[window]
            e = np.interp(a.time, emg.time, emg.column(channel_of[label]))
            f = np.abs(force.column(label))
            loaded = f >= 0.1 * f.max()
            ratio = float(np.max(np.abs(dF.column(label))[loaded] / f[loaded], initial=0.0))
            values.setdefault((movement_of(trial_dir.name), paper_of[label]), []).append(
                (
                    float(np.sqrt(np.mean(diff**2))),
                    float(np.sqrt(np.mean((e - truth_a)[window] ** 2))),
                    ratio,
                )
            )
    return truth_summary(values)


def truth_summary(values: dict) -> dict[str, dict[str, dict[str, float]]]:
    """{movement: {muscle: means}} of {(movement, muscle): [(RMS dA, EMG error, peak dF/F)]}."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (movement, muscle), v in values.items():
        rms, error, ratio = (float(np.mean(column)) for column in zip(*v, strict=True))
        out.setdefault(movement, {})[muscle] = {
            "rms_dA": rms,
            "emg_error": error,
            "peak_dF_over_F": ratio,
            "n": len(v),
        }
    return out


def generate(raw: Path, job: dict) -> None:
    from histact.subjects.synthetic import TRIALS, generate_subjects

    settings = _settings(job)
    use_subject_overrides(job.get("subject_settings", {}))
    if job.get("cycles"):  # this process's generator, before it writes the C3D files
        with_cycles(job["cycles"])
    trials = None
    if job["trials"]:  # the static and MVIC trials, then the movements asked for
        trials = [name for name, spec in TRIALS.items() if not spec.moves] + list(job["trials"])
    generate_subjects(raw, settings, trials=trials)


def set_so_options(config: Path, options: dict[str, str]) -> None:
    """Set string ``options`` in the ``[so]`` table of the generated ``config`` (which states
    the study's cost, :data:`histact.subjects.synthetic.METHOD_LINES`): a key's line there is
    replaced, else the key is added under the table's header."""
    if not options:
        return
    text = config.read_text(encoding="utf-8")
    head = text.find("\n[so]\n")
    if head < 0:
        raise SystemExit(f"{config}: no [so] table to set {sorted(options)} in")
    body_start = head + len("\n[so]\n")
    following = re.search(r"^\[", text[body_start:], flags=re.MULTILINE)
    body_end = body_start + following.start() if following else len(text)
    body = text[body_start:body_end]
    for key, value in options.items():
        line = f"{key} = {json.dumps(value)}"
        body, found = re.subn(rf"^{re.escape(key)}\s*=.*$", line, body, flags=re.MULTILINE)
        if not found:
            body = f"{line}\n{body}"
    config.write_text(text[:body_start] + body + text[body_end:], encoding="utf-8")


def study_method(study: Path) -> dict:
    """The SO cost and ID low-pass a finished study ran, from its ``study.json`` (the config
    with every default filled in)."""
    config = json.loads((study / "study.json").read_text(encoding="utf-8"))["config"]
    return {"cost": config["so"]["cost"], "lowpass_hz": config["id"]["lowpass_hz"]}


def one_seed(job: dict) -> dict:
    """Generate, study and evaluate one seed of one condition; writes ``done.json``."""
    folder = Path(job["folder"])
    done = folder / "done.json"
    if done.is_file():
        return json.loads(done.read_text(encoding="utf-8"))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "log.txt"
    raw, study = folder / "raw", folder / "study"
    seconds = {}
    started = time.perf_counter()
    if not (raw / "subjects.json").is_file():
        generate(raw, job)
        so_options = {}
        if job.get("fiber_kinematics", "rigid_tendon") != "rigid_tendon":
            so_options["fiber_kinematics"] = job["fiber_kinematics"]
        if job.get("so_cost", SO_OPTIONS["cost"]) != SO_OPTIONS["cost"]:
            so_options["cost"] = job["so_cost"]
        set_so_options(raw / "study.toml", so_options)
    seconds["generate"] = time.perf_counter() - started
    if not (study / "study.json").is_file():
        run(
            [
                *HISTACT,
                "study",
                str(raw / "study.toml"),
                "--out",
                str(study),
                "--executor",
                "serial",
                "--workers",
                "1",
                "-q",
            ],
            log,
        )
    seconds["study"] = time.perf_counter() - started - sum(seconds.values())
    ran = study_method(study)
    asked = {"cost": job.get("so_cost", SO_OPTIONS["cost"]), "lowpass_hz": 6.0}
    if ran != asked:  # runs 12-14 ran OpenSim's defaults while recording the volume cost
        raise RuntimeError(f"{study}: the study ran {ran}, not the {asked} asked for")
    from histact.evaluation.designs import DesignSettings
    from histact.evaluation.study_evaluation import evaluate_study, write_study_evaluation

    designs = job.get("designs", list(DESIGNS))
    for design in designs:  # leave-one-out is kept from the study's own evaluation
        evaluate_study(study, DesignSettings(design=design))
    truth_k = job["k"] * job["c"]
    summary = write_study_evaluation(
        study,
        designs,
        fit_design=FIT_DESIGN,
        bootstrap=job["bootstrap"],
        truth_k=truth_k or None,
    )
    seconds["evaluate"] = time.perf_counter() - started - sum(seconds.values())
    record = {
        "condition": job["condition"],
        "k_true": job["k"],
        "c": job["c"],
        "seed": job["seed"],
        "subjects": job["subjects"],
        "trials": job["trials"] or "protocol",
        "inputs": "pipeline (histact study"
        + (f"; {job['cycles']} cycles a movement trial)" if job.get("cycles") else ")"),
        "fiber_kinematics": job.get("fiber_kinematics", "rigid_tendon"),
        "truth_settings": job.get("truth_settings", {}),
        "subject_settings": job.get("subject_settings", {}),
        "so_cost": ran["cost"],  # as the study recorded it
        "id_lowpass_hz": ran["lowpass_hz"],
        "bootstrap": job["bootstrap"],
        "designs": designs,
        "stats": summary["stats"],
        "k_fit": summary.get("k_fit", []),
        "warnings": summary.get("warnings", []),
        "truth": truth_effects(raw, study),
        "seconds": {k: round(v, 1) for k, v in seconds.items()},
    }
    done.write_text(json.dumps(record, indent=1, default=float) + "\n", encoding="utf-8")
    if job.get("prune"):  # in this worker, before the next seed fills the disk
        prune_seed(folder)
    return record


SO_OPTIONS = {"cost": "volume", "exponent": 2.0, "passive": "exclude", "specific_tension": 0.25e6}
HISTORY = ("kosterina2013", {"K_hist": 10.0})  # the study's plug-in and its default parameters


def parse_overrides(items: Sequence[str], fields: Mapping[str, object], what: str) -> dict:
    """``NAME=VALUE`` pairs for fields of ``fields`` (name → default), each value a float
    (``mvic_share``, a per-channel table, takes one share for every channel)."""
    from histact.subjects.cohort import EMG_CHANNELS

    out: dict = {}
    for item in items:
        name, equals, text = item.partition("=")
        if not equals or name not in fields:
            raise ValueError(f"{what}: {item!r} is not NAME=VALUE with NAME one of "
                             f"{', '.join(sorted(fields))}")  # fmt: skip
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{what}: {item!r} needs a number") from None
        out[name] = dict.fromkeys(EMG_CHANNELS, value) if name == "mvic_share" else value
    return out


#: Fields of a drawn subject that ``--subject-set`` may replace (numbers, or one share for
#: every channel's MVIC).
SUBJECT_FIELDS = ("sway_amplitude_m", "sway_frequency_hz", "free_moment_nm", "mvic_share")


def truth_overrides(truth_set: Sequence[str], subject_set: Sequence[str]) -> tuple[dict, dict]:
    """The ``--truth-set`` and ``--subject-set`` overrides, checked."""
    import dataclasses

    from histact.subjects.settings import SubjectsSettings

    settings_fields = {
        f.name: f.default
        for f in dataclasses.fields(SubjectsSettings)
        if isinstance(f.default, float) and f.name not in ("c", "k_hist")  # --c, --k-hist
    }
    return (
        parse_overrides(truth_set, settings_fields, "--truth-set"),
        parse_overrides(subject_set, dict.fromkeys(SUBJECT_FIELDS), "--subject-set"),
    )


def use_subject_overrides(overrides: Mapping[str, object]) -> None:
    """Every subject the generator draws in this process from now on gets ``overrides``
    (fields of :class:`histact.subjects.cohort.Subject`), the rest of its draws unchanged;
    none: the generator's own draws again."""
    import dataclasses

    import histact.subjects.synthetic as synthetic
    from histact.subjects.cohort import make_subject

    if not overrides:
        synthetic.make_subject = make_subject
        return

    def drawn(index: int, seed: int = 0):
        return dataclasses.replace(make_subject(index, seed), **overrides)

    synthetic.make_subject = drawn


def truth_changes_text(records: list[dict]) -> str:
    """The ``--truth-set``/``--subject-set`` changes the seeds' truths were made with (one
    sentence, empty when none; every distinct set named, should a folder mix them)."""
    changes = sorted(
        {
            json.dumps(r.get("truth_settings", {}) | r.get("subject_settings", {}), sort_keys=True)
            for r in records
        }
    )
    if changes == ["{}"]:
        return ""
    return " Truth changed from the generator's: " + "; ".join(changes) + "."


def _settings(job: dict):
    from histact.subjects.settings import SubjectsSettings

    truth = {"truth": "plain"} if job["k"] == 0 else {"truth": "history", "k_hist": job["k"]}
    return SubjectsSettings(
        subjects=job["subjects"], seed=job["seed"], c=job["c"], workers=1, **truth,
        **job.get("truth_settings", {}),
    )  # fmt: skip


def evaluate_subject_from_truth(
    index: int, job: dict, collect: list | None = None
) -> tuple[list, list, list]:
    """``--inputs truth``: subject ``index`` made in memory by the generator and evaluated on
    the truth's model, coordinates and generalized forces (no C3D, import, scaling, IK or ID),
    its EMG processed as the study does (:func:`histact.emg.process_trials` over the MVIC and
    movement trials, the study's band, SO options and plug-in), every ``job["stride"]``-th
    frame. Returns the comparison rows and K units of every design, and the truth effects;
    ``collect`` (a list) receives ``(subject data, trial, design, evaluation)`` of each."""
    from histact.emg import process_trials
    from histact.emg_bounds import emg_activation_bounds, load_muscle_map
    from histact.evaluation.compare import muscle_pairs
    from histact.evaluation.designs import DesignSettings
    from histact.evaluation.evaluate import evaluate_trial
    from histact.resources import DEFAULT_MUSCLE_MAP
    from histact.subjects.cohort import EMG_CHANNELS
    from histact.subjects.synthetic import COMPARED, TRIALS, synthesize_subject
    from histact.tables import TimeSeriesTable

    settings = _settings(job)
    use_subject_overrides(job.get("subject_settings", {}))
    if job.get("cycles"):
        with_cycles(job["cycles"])
    names = [n for n, spec in TRIALS.items() if not spec.moves and n != "static_01"]
    names += list(job["trials"] or ("heel_raise_01", "squat_01"))
    data = synthesize_subject(index, settings, trials=names)
    the_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    analog = {
        t.name: TimeSeriesTable(time=t.analog_time, data=t.emg, labels=EMG_CHANNELS, name="a")
        for t in data.trials
    }
    emg = process_trials(analog, the_map, model_muscles=data.model.muscle_names)
    rows, units, effects = [], [], []
    stride = job["stride"]
    model = data.model
    for trial in data.trials:
        if not trial.spec.moves:
            continue
        time_s = trial.point_time[::stride]
        table = emg.trials[trial.name]
        bounds = emg_activation_bounds(table, time_s, the_map, model.muscle_names, band=0.10)
        channels = {label: the_map.muscle_for_channel(label) for label in table.labels}
        movement = trial.name.rsplit("_", 1)[0]
        pairs = muscle_pairs(the_map.muscles, channels, COMPARED[trial.spec.movement])
        for design in job["designs"]:
            evaluation = evaluate_trial(
                model,
                time_s,
                trial.motion.q[::stride],
                trial.motion.qdot[::stride],
                trial.generalized_forces[::stride],
                bounds,
                table,
                pairs,
                settings=DesignSettings(design=design),
                plugin=HISTORY[0],
                params=HISTORY[1],
                so_options=SO_OPTIONS
                | {
                    "cost": job.get("so_cost", SO_OPTIONS["cost"]),
                    "passive": job.get("passive", SO_OPTIONS["passive"]),
                    "fiber_kinematics": job.get("fiber_kinematics", "rigid_tendon"),
                },
                subject=data.subject.id,
                trial=trial.name,
                movement=movement,
            )
            rows += evaluation.rows
            if collect is not None:
                collect.append((data, trial, design, evaluation))
            if design == FIT_DESIGN:
                units += evaluation.units
        window = _window(trial.point_time)
        for pair in pairs:
            k = model.muscle_names.index(pair.muscle)
            a = trial.muscles.activation[:, k]
            diff = (a - trial.muscles.activation_no_history[:, k])[window]
            e = np.interp(trial.point_time, table.time, table.column(pair.channel))
            f = trial.muscles.force[:, k]
            loaded = f >= 0.1 * f.max()
            ratio = np.abs(trial.muscles.history_force[loaded, k]) / f[loaded]
            effects.append(
                (
                    movement,
                    pair.paper,
                    float(np.sqrt(np.mean(diff**2))),
                    float(np.sqrt(np.mean((e - a)[window] ** 2))),
                    float(ratio.max()),
                )
            )
    return rows, units, effects


def with_cycles(cycles: int) -> None:
    """``--cycles``: every movement trial of the generator's protocol with ``cycles`` cycles
    instead of its 3 (the same up, hold, down and rest times; in this process, for the
    subjects made in memory)."""
    from dataclasses import replace

    from histact.subjects import synthetic

    for name, spec in synthetic.TRIALS.items():
        if spec.moves and spec.timing.cycles != cycles:
            synthetic.TRIALS[name] = replace(spec, timing=replace(spec.timing, cycles=cycles))


def save_units(path: Path, units: list) -> None:
    """The seed's K units of the fit design, pooled (``k_units.npz``, the evaluation's format:
    :func:`histact.evaluation.evaluate.units_arrays`), so an estimator can be re-run with
    ``--report-only`` without solving SO again."""
    from histact.evaluation.evaluate import units_arrays
    from histact.io.atomic import write_together

    arrays = units_arrays(units)

    def npz(target: Path) -> None:
        with open(target, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    write_together({path: npz})


def load_units(path: Path) -> list:
    """The units :func:`save_units` wrote."""
    from histact.evaluation.evaluate import units_from_arrays

    with np.load(path) as data:
        return units_from_arrays({k: data[k] for k in data.files})


def one_seed_from_truth(job: dict) -> dict:
    """One seed of one condition with ``--inputs truth`` (see
    :func:`evaluate_subject_from_truth`); writes ``done.json``."""
    from histact.evaluation.k_fit import fit_groups, within_stats_rows
    from histact.evaluation.statistics import subject_statistics

    folder = Path(job["folder"])
    done = folder / "done.json"
    if done.is_file():
        return json.loads(done.read_text(encoding="utf-8"))
    folder.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    rows, units, effects = [], [], []
    for index in range(1, job["subjects"] + 1):
        r, u, e = evaluate_subject_from_truth(index, job)
        rows, units, effects = rows + r, units + u, effects + e
    save_units(folder / UNITS_FILE, units)
    fits = fit_groups(units, samples=job["bootstrap"])
    within = {(f.movement, f.muscle): f.within for f in fits}
    stats = subject_statistics(rows) + within_stats_rows(within, FIT_DESIGN, pooled=True)
    bound = on_bound_shares(rows)
    stats = [
        s.as_dict() | {"on_bound": bound.get((s.design, s.movement, s.muscle), math.nan)}
        for s in stats
    ]
    grouped: dict[tuple[str, str], list] = {}
    for movement, paper, *values in effects:
        grouped.setdefault((movement, paper), []).append(values)
    truth = truth_summary(grouped)
    record = {
        "condition": job["condition"],
        "k_true": job["k"],
        "c": job["c"],
        "seed": job["seed"],
        "subjects": job["subjects"],
        "trials": job["trials"] or "heel_raise_01, squat_01",
        "fiber_kinematics": job.get("fiber_kinematics", "rigid_tendon"),
        "so_cost": job.get("so_cost", SO_OPTIONS["cost"]),
        "inputs": f"truth (model, coordinates, generalized forces; every {job['stride']}. frame"
        + (f"; {job['cycles']} cycles a movement trial)" if job.get("cycles") else ")"),
        "bootstrap": job["bootstrap"],
        "designs": job["designs"],
        "stats": stats,
        "k_fit": [f.as_dict() for f in fits],
        "truth": truth,
        "seconds": {"total": round(time.perf_counter() - started, 1)},
    }
    done.write_text(json.dumps(record, indent=1, default=float) + "\n", encoding="utf-8")
    return record


def on_bound_shares(rows) -> dict[tuple[str, str, str], float]:
    """(design, movement, muscle) -> the mean over the comparison rows (subjects, sides) of
    the share of frames on which the compared A sits on a bound (the diagnostic
    ``on_bound`` of :mod:`histact.evaluation.compare`; under design ``paper`` an A held on the
    EMG's lower bound, EMG − 0.10, makes EMG − A positive in advance)."""
    shares: dict[tuple[str, str, str], list[float]] = {}
    for r in rows:
        if not math.isnan(r.on_bound):
            shares.setdefault((r.design, r.movement, r.paper), []).append(r.on_bound)
    return {key: float(np.mean(values)) for key, values in shares.items()}


#: What ``--prune`` keeps of a finished ``--inputs pipeline`` seed (paths relative to its
#: folder, fnmatch patterns): its record, the study's record and report, each trial's
#: evaluation (the K units ``--report-only`` refits) and SO activation, and the truth's
#: activation (what ``chain_split.py`` splits against). The rest (C3D files, the trials' other
#: OpenSim files, the evaluation's cached solves: about 4 GB a seed of 7 subjects with 10
#: cycles) goes.
PRUNE_KEEP = (
    "done.json",
    "log.txt",
    "raw/subjects.json",
    "raw/*/truth/*/activation.sto",
    "study/study.json",
    "study/report/*",
    "study/*/*/so/activation.sto",
    "study/*/*/evaluation/*/rows.csv",
    "study/*/*/evaluation/*/cycles.csv",
    "study/*/*/evaluation/*/evaluation.json",
    "study/*/*/evaluation/*/k_units.npz",
)


def prune_seed(folder: Path) -> int:
    """Remove what :data:`PRUNE_KEEP` does not keep from a seed folder with a ``done.json``
    (a seed not finished is left whole, to be resumed); the bytes removed."""
    import fnmatch

    if not (folder / "done.json").is_file():
        return 0
    removed = 0
    for path in sorted(folder.rglob("*")):
        if path.is_file():
            relative = path.relative_to(folder).as_posix()
            if not any(fnmatch.fnmatchcase(relative, pattern) for pattern in PRUNE_KEEP):
                removed += path.stat().st_size
                path.unlink()
    for directory in sorted((p for p in folder.rglob("*") if p.is_dir()), reverse=True):
        if not any(directory.iterdir()):
            directory.rmdir()
    return removed


def seed_units(folder: Path) -> list:
    """A seed's K units of the fit design: its ``k_units.npz`` (``--inputs truth``) or those of
    its study's trial folders (``--inputs pipeline``); [] when neither was kept."""
    if (folder / UNITS_FILE).is_file():
        return load_units(folder / UNITS_FILE)
    if (folder / "study" / "study.json").is_file():
        from histact.evaluation.study_evaluation import collect

        return collect(folder / "study", FIT_DESIGN)[1]
    return []


def refit_within(record: dict, folder: Path) -> dict:
    """``record`` with its within-cycle estimate recomputed from the seed's kept K units (so a
    changed estimator is re-run offline, without SO): the ``+within-cycle`` stats rows and the
    within columns of ``k_fit`` replaced. Unchanged when the units were not kept."""
    from histact.evaluation.k_fit import WITHIN_SUFFIX, within_cycle_groups, within_stats_rows

    units = seed_units(folder)
    if not units:
        return record
    within = within_cycle_groups(units)
    stats = [s for s in record["stats"] if not s["design"].endswith(WITHIN_SUFFIX)]
    stats += [s.as_dict() for s in within_stats_rows(within, FIT_DESIGN, pooled=True)]
    k_fit = []
    for f in record["k_fit"]:
        w = within.get((f["movement"], f["muscle"]))
        terms = {"subject_n": w.subject_n, "subject_d": w.subject_d} if w else {}
        k_fit.append(f | (w.as_dict() | terms if w else {}))
    return record | {"stats": stats, "k_fit": k_fit}


def _nanmedian(values) -> float:
    finite = [v for v in values if _finite(v)]
    return float(np.median(finite)) if finite else math.nan


def _nanmean(values) -> float:
    finite = [v for v in values if _finite(v)]
    return float(np.mean(finite)) if finite else math.nan


def detectable_ck(fit: dict) -> float:
    """A seed's smallest c·K that its within-cycle test finds with 80 % power
    (``k_within_detectable``, :func:`histact.evaluation.k_fit.ratio_detectable`); for seeds
    run before that column, the same from the CI's half-width and the subjects' number."""
    from scipy import stats

    if "k_within_detectable" in fit:
        return float(fit["k_within_detectable"])
    m = fit.get("within_subjects") or 0
    low, high = fit.get("k_within_ci_low", math.nan), fit.get("k_within_ci_high", math.nan)
    if m < 2 or not (_finite(low) and _finite(high)):
        return math.nan
    t1 = float(stats.t.ppf(1 - ALPHA / 2, m - 1))
    return (t1 + float(stats.t.ppf(POWER_TARGET, m - 1))) * (high - low) / (2 * t1)


def _finite(x) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


def aggregate(records: list[dict]) -> list[dict]:
    """Per condition, design, movement and muscle over seeds: the share of seeds with p < 0.05
    and A_mod closer (power, or the false positives under ``plain``), with p < 0.05 either way,
    K̂ within 25 % of c·K and CI ∋ 0 (fit design), mean sign agreement and effect sizes."""
    table: dict[tuple, dict] = {}
    for record in records:
        fits = {(f["movement"], f["muscle"]): f for f in record["k_fit"]}
        truth_ck = record["k_true"] * record.get("c", 1.0)
        for s in record["stats"]:
            key = (record["condition"], record["k_true"], s["design"], s["movement"], s["muscle"])
            e = table.setdefault(
                key,
                {
                    "seeds": 0,
                    "favour": 0,
                    "any": 0,
                    "tested": 0,
                    "k_hat": [],
                    "k_within": 0,
                    "ci0": 0,
                    "fits": 0,
                    "sign": [],
                    "bound": [],
                    "diff": [],
                    "n": [],
                    "truth": [],
                    "detectable": [],
                },
            )
            e["seeds"] += 1
            e["n"].append(s["n_subjects"])
            # the within-cycle rows' test is the jackknife t its CI inverts (k_fit.ratio_p)
            p = s["p_ttest"] if s["design"] == WITHIN_DESIGN else s["p_wilcoxon"]
            if _finite(p):
                e["tested"] += 1
                e["any"] += int(p < ALPHA)
                e["favour"] += int(p < ALPHA and s["mean_diff"] > 0)
            e["sign"].append(s["sign_agreement"])
            e["bound"].append(s.get("on_bound", math.nan))
            e["diff"].append(s["mean_diff"])
            e["truth"].append(record["truth"].get(s["movement"], {}).get(s["muscle"], {}))
            fit = fits.get((s["movement"], s["muscle"]))
            columns = FIT_COLUMNS.get(s["design"])
            if fit is not None and columns is not None and _finite(fit.get(columns[0])):
                k_hat, low, high = (fit[c] for c in columns)
                e["fits"] += 1
                e["k_hat"].append(k_hat)
                if truth_ck and abs(k_hat - truth_ck) <= K_TOLERANCE * truth_ck:
                    e["k_within"] += 1
                if low <= 0.0 <= high:
                    e["ci0"] += 1
                if s["design"] == WITHIN_DESIGN:
                    e["detectable"].append(detectable_ck(fit))
    rows = []
    for (condition, k, design, movement, muscle), e in table.items():
        truths = [t for t in e["truth"] if t]
        rms = float(np.mean([t["rms_dA"] for t in truths])) if truths else math.nan
        error = float(np.mean([t["emg_error"] for t in truths])) if truths else math.nan
        fits = e["fits"]
        rows.append(
            {
                "condition": condition,
                "k_true": k,
                "design": design,
                "movement": movement,
                "muscle": muscle,
                "seeds": e["seeds"],
                "n_subjects": int(np.median(e["n"])),
                "seeds_tested": e["tested"],
                "rate_p05_Amod_closer": e["favour"] / e["tested"] if e["tested"] else math.nan,
                "rate_p05_either": e["any"] / e["tested"] if e["tested"] else math.nan,
                "mean_diff": float(np.nanmean(e["diff"])),
                "sign_agreement": _nanmean(e["sign"]),
                "on_bound": _nanmean(e["bound"]),
                "k_hat_median": float(np.median(e["k_hat"])) if e["k_hat"] else math.nan,
                "k_hat_sd": float(np.std(e["k_hat"], ddof=1)) if len(e["k_hat"]) > 1 else math.nan,
                "k_within_25pct": e["k_within"] / fits if fits and k else math.nan,
                "ci_contains_0": e["ci0"] / fits if fits else math.nan,
                "k_detectable_median": _nanmedian(e["detectable"]),
                "truth_rms_dA": rms,
                "emg_error": error,
                "effect_over_error": rms / error if error > 0 else math.nan,
            }
        )
    return rows


def false_positive_rates(
    rows: list[dict], design: str = FIT_DESIGN
) -> dict[tuple[str, str], float]:
    """Per movement and muscle: the share of ``plain`` seeds with p < 0.05 and A_mod closer
    (within-cycle: c·K̂ > 0) under ``design`` (the test's false-positive rate)."""
    return {
        (r["movement"], r["muscle"]): r["rate_p05_Amod_closer"]
        for r in rows
        if r["k_true"] == 0 and r["design"] == design
    }


def detection_limit(rows: list[dict], design: str = FIT_DESIGN) -> tuple[list[dict], float, float]:
    """Power against the truth effect (``design``, history truths) and the effect at 80 %
    power over the movements and muscles whose test is valid, i.e. whose false-positive rate
    under ``plain`` is at most ALPHA: the first point of the running maximum of power to reach
    it, interpolated linearly from the point before (NaN if never reached). Returns the points
    (effect, power, valid, movement, muscle, K), the limit and the largest valid effect."""
    fpr = false_positive_rates(rows, design)
    points = []
    for r in rows:
        if r["design"] != design or not r["k_true"] or not _finite(r["effect_over_error"]):
            continue
        rate = fpr.get((r["movement"], r["muscle"]), math.nan)
        points.append(
            {
                "effect": r["effect_over_error"],
                "power": r["rate_p05_Amod_closer"],
                "valid": _finite(rate) and rate <= ALPHA,
                "movement": r["movement"],
                "muscle": r["muscle"],
                "k": r["k_true"],
                "fpr": rate,
            }
        )
    valid = sorted((p["effect"], p["power"]) for p in points if p["valid"])
    if not valid:
        return points, math.nan, math.nan
    x, y = (np.array(v) for v in zip(*valid, strict=True))
    y_mono = np.maximum.accumulate(y)
    reached = np.flatnonzero(y_mono >= POWER_TARGET)
    if reached.size == 0:
        return points, math.nan, float(x[-1])
    i = reached[0]
    if i == 0:
        return points, float(x[0]), float(x[-1])
    limit = float(np.interp(POWER_TARGET, y_mono[i - 1 : i + 1], x[i - 1 : i + 1]))
    return points, limit, float(x[-1])


def _figures(out: Path, rows: list[dict], records: list[dict]) -> float:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conditions = sorted({(r["k_true"], r["condition"]) for r in rows})
    labels = sorted({(r["movement"], r["muscle"]) for r in rows})
    for name, title, design in (
        ("power.png", "Share of seeds with p < 0.05 and A_mod closer (leave-one-out)", FIT_DESIGN),
        ("paper_design.png", "The same under design paper (circular)", "paper"),
        (
            "within_cycle.png",
            "Within-cycle test of c·K (leave-one-out): share of seeds with p < 0.05, c·K̂ > 0",
            WITHIN_DESIGN,
        ),
    ):
        if not any(r["design"] == design for r in rows):
            continue
        figure, axis = plt.subplots(figsize=(9, 4))
        width = 0.8 / max(1, len(conditions))
        for j, (_, condition) in enumerate(conditions):
            by = {
                (r["movement"], r["muscle"]): r
                for r in rows
                if r["condition"] == condition and r["design"] == design
            }
            heights = [by.get(label, {}).get("rate_p05_Amod_closer", math.nan) for label in labels]
            axis.bar(np.arange(len(labels)) + j * width, heights, width, label=condition)
        axis.axhline(POWER_TARGET, color="k", ls=":", lw=1)
        axis.axhline(ALPHA, color="r", ls=":", lw=1)
        axis.set_xticks(
            np.arange(len(labels)) + 0.4 - width / 2, [f"{m}\n{u}" for m, u in labels], fontsize=7
        )
        axis.set(ylim=(0, 1.05), ylabel="share of seeds", title=title)
        axis.legend(fontsize=7)
        figure.tight_layout()
        figure.savefig(out / name, dpi=110)
        plt.close(figure)
    figure, axis = plt.subplots(figsize=(7.5, 5.0))
    limits = {}
    for design, colour in ((FIT_DESIGN, "C0"), (WITHIN_DESIGN, "C2")):
        points, limit, largest = detection_limit(rows, design)
        limits[design] = limit
        for p in points:
            marker = ("o" if p["k"] <= 10 else "s") if p["valid"] else "x"
            axis.plot(p["effect"], p["power"], marker, color=colour if p["valid"] else "C3", ms=6)
            axis.annotate(
                f"{p['movement']} {p['muscle']}",
                (p["effect"], p["power"]),
                fontsize=5,
                xytext=(3, 3),
                textcoords="offset points",
            )
        axis.plot([], [], "o", color=colour, label=f"{design}: valid test (squares: K = 30)")
        if math.isfinite(limit):
            axis.axvline(limit, color=colour, ls="--", label=f"80 % power at {limit:.3g}")
        elif math.isfinite(largest):
            axis.plot([], [], " ", label=f"  80 % power not reached up to {largest:.3g}")
    axis.plot([], [], "x", color="C3", label="not valid: plain false positives > 5 %")
    axis.axhline(POWER_TARGET, color="k", ls=":")
    axis.legend(fontsize=6, loc="center right")
    axis.set(
        xlabel="truth RMS(A − A_no_history) / RMS(EMG − A)  (movement frames)",
        ylabel="power (p < 0.05; A_mod closer / c·K̂ > 0)",
        title="Detection limit: leave-one-out paired test and within-cycle test of c·K",
        ylim=(-0.04, 1.04),
    )
    figure.tight_layout()
    figure.savefig(out / "detection_limit.png", dpi=110)
    plt.close(figure)
    for name, design in (
        ("k_hat_per_seed.png", FIT_DESIGN),
        ("k_within_per_seed.png", WITHIN_DESIGN),
    ):
        _k_per_seed(out / name, records, FIT_COLUMNS[design][0], design)
    return limits[FIT_DESIGN]


COLOUR_NAMES = ("blue", "orange", "green", "red", "purple")  # matplotlib's C0, C1, ...


def _k_per_seed(path: Path, records: list[dict], column: str, design: str) -> None:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(11, 4))
    ks = sorted({r["k_true"] for r in records if r["k_true"]})
    colours = {k: f"C{j}" for j, k in enumerate(ks)}
    for axis, history in zip(axes, (True, False), strict=True):
        chosen = [r for r in records if bool(r["k_true"]) == history]
        names = sorted({(f["movement"], f["muscle"]) for r in chosen for f in r["k_fit"]})
        for i, name in enumerate(names):
            for r in chosen:
                for f in r["k_fit"]:
                    if (f["movement"], f["muscle"]) != name:
                        continue
                    ck = r["k_true"] * r.get("c", 1.0)
                    if not _finite(f.get(column)):
                        continue
                    value = f[column] / ck if history else f[column]
                    colour = colours.get(r["k_true"], "C0")
                    axis.plot(
                        i + (0.15 * ks.index(r["k_true"]) if history else 0),
                        value,
                        "o",
                        color=colour,
                        alpha=0.5,
                        ms=4,
                    )
        if history:
            axis.axhspan(1 - K_TOLERANCE, 1 + K_TOLERANCE, color="g", alpha=0.15)
            key = ", ".join(f"{n} K = {k:g}" for n, k in zip(COLOUR_NAMES, ks, strict=False))
            axis.set(ylabel=f"K̂ / (c·K) ({key})", yscale="symlog")
            axis.set_title(f"{design}\ntruth history: K̂ per seed (band: within 25 %)", fontsize=9)
        else:
            axis.axhline(0, color="g")
            axis.set(ylabel="K̂ (1/m)", yscale="symlog")
            axis.set_title(f"{design}\ntruth plain (K = 0): K̂ per seed", fontsize=9)
        axis.set_xticks(range(len(names)), [f"{m}\n{u}" for m, u in names], fontsize=6)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def paired_k(records: list[dict], column: str = "k_hat") -> list[dict]:
    """K̂ of each history seed minus K̂ of the plain seed with the same number (the same
    subjects, motions and EMG noise: only the truth's history effect differs), per movement and
    muscle: its median over the seeds and the share within 25 % of c·K."""
    plain = {
        (r["seed"], f["movement"], f["muscle"]): f.get(column, math.nan)
        for r in records
        if r["k_true"] == 0
        for f in r["k_fit"]
    }
    groups: dict[tuple, list[float]] = {}
    for r in records:
        if not r["k_true"]:
            continue
        for f in r["k_fit"]:
            base = plain.get((r["seed"], f["movement"], f["muscle"]))
            if _finite(base) and _finite(f.get(column)):
                key = (r["condition"], r["k_true"] * r.get("c", 1.0), f["movement"], f["muscle"])
                groups.setdefault(key, []).append(f[column] - base)
    return [
        {
            "condition": condition,
            "c_k": ck,
            "movement": movement,
            "muscle": muscle,
            "seeds": len(d),
            "median_k_hat_minus_plain": float(np.median(d)),
            "within_25pct": float(np.mean(np.abs(np.array(d) - ck) <= K_TOLERANCE * ck)),
        }
        for (condition, ck, movement, muscle), d in sorted(groups.items())
    ]


def detection_text(rows: list[dict], design: str = FIT_DESIGN) -> str:
    points, limit, largest = detection_limit(rows, design)
    invalid = sorted({f"{p['movement']} {p['muscle']}" for p in points if not p["valid"]})
    text = (
        f"Detection limit (80 % power, {design}, valid tests): effect/error = {limit:.3g}."
        if math.isfinite(limit)
        else f"Detection limit ({design}): 80 % power was not reached by any valid test"
        + (f" up to effect/error {largest:.3g}." if math.isfinite(largest) else ".")
    )
    if invalid:
        text += (
            " Not valid (false positives under plain above 5 %, so a 'detection' there says "
            "nothing): " + ", ".join(invalid) + "."
        )
    return text


#: c·K values (1/m) of the within-cycle test's interpolated power curve.
CURVE_K = (0.0, 5.0, 10.0, 20.0, 30.0, 50.0, 75.0, 100.0, 150.0, 200.0, 300.0)
#: The c·K columns of the power-curve table in ``identification.md``.
TABLE_K = (5.0, 10.0, 20.0, 30.0, 50.0, 100.0)


def paired_subjects(records: list[dict]) -> tuple[float, dict[tuple[str, str], list[tuple]]]:
    """The smallest history K run, ``K_b``, and per (movement, muscle) every seed's subjects as
    arrays ``(N_s,plain, N_s,b, D_s)`` (``D_s`` the mean of the two runs'), from the history
    seeds at ``K_b`` and the plain seeds with the same number (:func:`within_power_curve`)."""
    ks = sorted({r["k_true"] for r in records if r["k_true"]})
    if not ks:
        return math.nan, {}
    base_k = ks[0]
    fits: dict[tuple, dict] = {}
    for r in records:
        for f in r["k_fit"]:
            if f.get("subject_n"):
                fits[(r["k_true"], r["seed"], f["movement"], f["muscle"])] = f
    groups: dict[tuple[str, str], list[tuple[np.ndarray, np.ndarray]]] = {}
    for (k, seed, movement, muscle), f in fits.items():
        plain = fits.get((0.0, seed, movement, muscle)) or fits.get((0, seed, movement, muscle))
        if k != base_k or plain is None:
            continue
        subjects = sorted(set(f["subject_n"]) & set(plain["subject_n"]))
        n0, nb, d0, db = (
            np.array([fit[key][s] for s in subjects])
            for fit, key in (
                (plain, "subject_n"),
                (f, "subject_n"),
                (plain, "subject_d"),
                (f, "subject_d"),
            )
        )
        groups.setdefault((movement, muscle), []).append((n0, nb, (d0 + db) / 2))
    return base_k, groups


def cohort_outcome(n: np.ndarray, d: np.ndarray, ck: float) -> tuple[int, int]:
    """Of one cohort's subjects ``N_s``, ``D_s`` at the truth's c·K: (found: p < 0.05 by the
    jackknife t test, :func:`histact.evaluation.k_fit.ratio_p`, and Σ N_s > 0; Σ N_s / Σ D_s
    within 25 % of c·K, 0 at c·K = 0)."""
    from histact.evaluation.k_fit import ratio_p

    p = ratio_p(n, d)
    found = _finite(p) and p < ALPHA and n.sum() > 0
    near = ck > 0 and abs(n.sum() / d.sum() - ck) <= K_TOLERANCE * ck
    return int(found), int(near)


#: Cohort sizes of :func:`subjects_needed`, the c·K values it asks about (0: its false
#: positives) and its draws.
COHORT_SIZES = (7, 14, 28, 56)
NEEDED_K = (0.0, 10.0, 30.0, 100.0)
COHORTS = 400


def subjects_needed(records: list[dict], sizes=COHORT_SIZES, ks=NEEDED_K) -> list[dict]:
    """Power of the within-cycle test with more subjects than a cohort has: cohorts of each
    size drawn without replacement (:data:`COHORTS` of them) from all the seeds' subjects
    pooled (each seed's subjects are new draws of the generator's population), each
    subject's ``N_s(K)`` made from its plain and history twins as in
    :func:`within_power_curve`. Per movement, muscle, c·K and size: the share of cohorts with
    p < 0.05 (the jackknife t test of Σ N_s / Σ D_s, :func:`histact.evaluation.k_fit.ratio_p`)
    and Σ N_s > 0, and with Σ N_s / Σ D_s within 25 % of c·K."""
    base_k, groups = paired_subjects(records)
    rng = np.random.default_rng(13)
    out = []
    for (movement, muscle), pairs in sorted(groups.items()):
        n0, nb, d = (np.concatenate([p[i] for p in pairs]) for i in range(3))
        for ck in ks:
            n_k = n0 + (ck / base_k) * (nb - n0)
            for size in sizes:
                if size > n_k.size // 2:
                    continue  # cohorts that share most of their subjects say little
                hits = within = 0
                for _ in range(COHORTS):
                    pick = rng.choice(n_k.size, size, replace=False)
                    hit, near = cohort_outcome(n_k[pick], d[pick], ck)
                    hits, within = hits + hit, within + near
                out.append(
                    {
                        "movement": movement,
                        "muscle": muscle,
                        "c_k": ck,
                        "subjects": size,
                        "pool": int(n_k.size),
                        "power": hits / COHORTS,
                        "k_within_25pct": within / COHORTS if ck else math.nan,
                    }
                )
    return out


def within_power_curve(records: list[dict], curve_k=CURVE_K) -> list[dict]:
    """Power of the within-cycle test against c·K, from paired seeds. The estimate is linear in
    the residual ``r = e − A``, and a seed with the history truth differs from the plain seed
    with the same number (same subjects, motions and EMG noise) by the history term of the EMG,
    so each subject's ``N_s(K) = N_s,plain + (K/K_b)·(N_s,b − N_s,plain)`` (``N_s = −Σ r̃·x̃``,
    :func:`histact.evaluation.k_fit.within_cycle_fit`; ``D_s`` the mean of the two) with ``K_b``
    the smallest history K run (the static optimization's A, hence x, is taken as the same in
    both: SO sees the EMG only through the other muscles' bounds). Per movement, muscle and
    c·K: the share of seeds with p < 0.05 (the jackknife t test, :func:`histact.evaluation.
    k_fit.ratio_p`) and Σ N_s > 0, the share with
    Σ N_s / Σ D_s within 25 % of c·K, and the truth effect/error scaled from K_b linearly.
    Checked against the runs at the further K values (``observed`` columns)."""
    base_k, groups = paired_subjects(records)
    if not groups:
        return []
    effects = {
        (r["movement"], r["muscle"]): r["effect_over_error"]
        for r in aggregate([r for r in records if r["k_true"] == base_k])
        if r["design"] == WITHIN_DESIGN
    }
    observed = {
        (r["k_true"], r["movement"], r["muscle"]): r
        for r in aggregate(records)
        if r["design"] == WITHIN_DESIGN
    }
    curve = []
    for (movement, muscle), pairs in sorted(groups.items()):
        for ck in curve_k:
            hits = within = 0
            for n0, nb, d in pairs:
                hit, near = cohort_outcome(n0 + (ck / base_k) * (nb - n0), d, ck)
                hits, within = hits + hit, within + near
            seen = observed.get((ck, movement, muscle), {})
            curve.append(
                {
                    "movement": movement,
                    "muscle": muscle,
                    "c_k": ck,
                    "seeds": len(pairs),
                    "power": hits / len(pairs),
                    "k_within_25pct": within / len(pairs) if ck else math.nan,
                    "effect_over_error": effects.get((movement, muscle), math.nan) * ck / base_k,
                    "observed_power": seen.get("rate_p05_Amod_closer", math.nan),
                    "observed_k_within_25pct": seen.get("k_within_25pct", math.nan),
                }
            )
    return curve


def curve_limit(curve: list[dict], movement: str, muscle: str, key: str = "c_k") -> float:
    """The ``key`` (c·K or effect/error) at which the interpolated power first reaches 80 %."""
    points = [c for c in curve if c["movement"] == movement and c["muscle"] == muscle]
    x = np.array([c[key] for c in points])
    y = np.maximum.accumulate(np.array([c["power"] for c in points]))
    reached = np.flatnonzero(y >= POWER_TARGET)
    if reached.size == 0:
        return math.nan
    i = reached[0]
    return (
        float(x[0])
        if i == 0
        else float(np.interp(POWER_TARGET, y[i - 1 : i + 1], x[i - 1 : i + 1]))
    )


def _curve_figure(path: Path, curve: list[dict]) -> None:
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    names = sorted({(c["movement"], c["muscle"]) for c in curve})
    for j, (movement, muscle) in enumerate(names):
        points = [c for c in curve if (c["movement"], c["muscle"]) == (movement, muscle)]
        colour = f"C{j % 10}"
        style = "--" if muscle == "pooled" else "-"
        for axis, key in zip(axes, ("c_k", "effect_over_error"), strict=True):
            axis.plot(
                [c[key] for c in points],
                [c["power"] for c in points],
                style,
                color=colour,
                marker=".",
                label=f"{movement} {muscle}",
            )
            seen = [c for c in points if _finite(c["observed_power"]) and c["c_k"]]
            axis.plot(
                [c[key] for c in seen],
                [c["observed_power"] for c in seen],
                "s",
                color=colour,
                mfc="none",
            )
    for axis, label in zip(axes, ("c·K (1/m)", "truth effect / EMG error"), strict=True):
        axis.axhline(POWER_TARGET, color="k", ls=":")
        axis.axhline(ALPHA, color="r", ls=":")
        axis.set(xlabel=label, ylabel="power (p < 0.05, c·K̂ > 0)", ylim=(-0.03, 1.03))
        axis.set_xscale("symlog", linthresh=5.0 if label.startswith("c") else 0.05)
        axis.set_xlim(left=0.0)
    axes[0].legend(fontsize=6)
    figure.suptitle(
        "Within-cycle test: power from paired seeds (lines; N_s = plain + K/K_b × (K_b − plain) "
        "per subject), runs at K (open squares)",
        fontsize=9,
    )
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def within_summary(rows: list[dict]) -> list[str]:
    """Markdown: the within-cycle test beside the leave-one-out one, per movement and muscle
    (false positives under plain, power and K̂ per history K)."""
    ks = sorted({r["k_true"] for r in rows if r["k_true"]})
    by = {(r["design"], r["k_true"], r["movement"], r["muscle"]): r for r in rows}
    names = sorted({(r["movement"], r["muscle"]) for r in rows if r["design"] == WITHIN_DESIGN})
    if not names:
        return []
    head = ["movement", "muscle", "test", "plain: p<0.05 & c·K̂>0 / either", "plain: CI ∋ 0"]
    head += ["plain: median (SD) K̂"]
    for k in ks:
        head += [f"K={k:g}: power", f"K={k:g}: median K̂", f"K={k:g}: K̂ ±25 %"]
    lines = ["", "Within-cycle test beside the leave-one-out one (shares of seeds):", ""]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(r: dict | None, key: str, form: str = ".2f") -> str:
        return format(r[key], form) if r and _finite(r.get(key)) else "–"

    for movement, muscle in names:
        for design in (FIT_DESIGN, WITHIN_DESIGN):
            plain = by.get((design, 0, movement, muscle)) or by.get((design, 0.0, movement, muscle))
            if plain is None and not any(by.get((design, k, movement, muscle)) for k in ks):
                continue
            row = [movement, muscle, "within-cycle" if design == WITHIN_DESIGN else design]
            row += [
                f"{cell(plain, 'rate_p05_Amod_closer')} / {cell(plain, 'rate_p05_either')}",
                cell(plain, "ci_contains_0"),
                f"{cell(plain, 'k_hat_median', '.3g')} ({cell(plain, 'k_hat_sd', '.3g')})",
            ]
            for k in ks:
                r = by.get((design, k, movement, muscle))
                row += [
                    cell(r, "rate_p05_Amod_closer"),
                    cell(r, "k_hat_median", ".3g"),
                    cell(r, "k_within_25pct"),
                ]
            lines.append("| " + " | ".join(row) + " |")
    return lines


def write_outputs(out: Path, records: list[dict]) -> None:
    from histact.evaluation.report import _write_csv

    rows = aggregate(records)
    _write_csv(out / "identification.csv", list(rows[0]), rows)
    _figures(out, rows, records)
    by_condition: dict[str, list[int]] = {}
    for r in records:
        by_condition.setdefault(r["condition"], []).append(r["seed"])
    seconds = [sum(r.get("seconds", {}).values()) for r in records if r.get("seconds")]
    lines = [
        "# History identification on synthetic truth (issue 13)",
        "",
        "Seeds per condition: "
        + "; ".join(
            f"{c}: {len(s)} ({', '.join(map(str, sorted(s)))})"
            for c, s in sorted(by_condition.items())
        )
        + f". Subjects per cohort: {records[0]['subjects']}; trials: {records[0]['trials']}; "
        f"bootstrap resamples of the K fit: {records[0]['bootstrap']}; inputs: "
        f"{records[0].get('inputs', 'pipeline (histact study)')}; fibre kinematics of the "
        f"estimator's work: {records[0].get('fiber_kinematics', 'rigid_tendon')}; static "
        f"optimization's cost: {records[0].get('so_cost', SO_OPTIONS['cost'])}."
        + truth_changes_text(records)
        + (f" Mean wall time per seed: {np.mean(seconds):.0f} s." if seconds else ""),
        "",
        "Only c·K_hist is identifiable from activations (c = 1 in the truth here).",
        detection_text(rows),
        detection_text(rows, WITHIN_DESIGN),
        f"Rows of design {WITHIN_DESIGN}: the within-cycle test of c·K (phase-matched cycle "
        "differencing, histact.evaluation.k_fit.within_cycle_fit): 'p<0.05 & A_mod closer' is "
        "p < 0.05 with c·K̂ > 0 (p of the jackknife t test that the CI inverts, so 'CI ∋ 0' "
        "and 'p ≥ 0.05' agree), the mean column is the within-cycle c·K̂ (1/m), K̂ "
        "columns are the within-cycle c·K̂ and its CI, 'detectable' the median over seeds of "
        "each cohort's smallest c·K̂ found with 80 % power (k_fit.csv's k_within_detectable).",
        "",
        "| condition | design | movement | muscle | seeds | n subj | p<0.05 & A_mod closer | "
        "p<0.05 either | mean RMSE(A)−RMSE(A_mod) | sign agr. | A on a bound | median K̂ | "
        "K̂ ±25 % | CI ∋ 0 | detectable c·K̂ (median) | truth RMS dA | RMS(EMG−A) | "
        "effect/error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["k_true"], r["design"], r["movement"], r["muscle"])):
        lines.append(
            f"| {r['condition']} | {r['design']} | {r['movement']} | {r['muscle']} | "
            f"{r['seeds']} | {r['n_subjects']} | {r['rate_p05_Amod_closer']:.2f} | "
            f"{r['rate_p05_either']:.2f} | {r['mean_diff']:.2e} | {r['sign_agreement']:.2f} | "
            f"{r['on_bound']:.2f} | {r['k_hat_median']:.3g} | {r['k_within_25pct']:.2f} | "
            f"{r['ci_contains_0']:.2f} | {r['k_detectable_median']:.3g} | "
            f"{r['truth_rms_dA']:.2e} | {r['emg_error']:.3f} | {r['effect_over_error']:.3g} |"
        )
    for column, name in (("k_hat", "k_paired.csv"), ("k_within", "k_within_paired.csv")):
        paired = paired_k(records, column)
        if not paired:
            continue
        _write_csv(out / name, list(paired[0]), paired)
        lines += [
            "",
            f"{column} of a history seed minus {column} of the plain seed with the same number "
            "(same subjects, motions and EMG noise):",
            "",
            "| condition | c·K | movement | muscle | seeds | median K̂ − K̂_plain | within 25 % |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {p['condition']} | {p['c_k']:g} | {p['movement']} | {p['muscle']} | {p['seeds']} "
            f"| {p['median_k_hat_minus_plain']:.3g} | {p['within_25pct']:.2f} |"
            for p in paired
        ]
    lines += within_summary(rows)
    curve = within_power_curve(records)
    if curve:
        _write_csv(out / "within_power_curve.csv", list(curve[0]), curve)
        _curve_figure(out / "within_power_curve.png", curve)
        names = sorted({(c["movement"], c["muscle"]) for c in curve})
        lines += [
            "",
            "Within-cycle test, power against c·K from the paired seeds (each subject's "
            "N_s(K) = plain + K/K_b·(K_b − plain); `within_power_curve.csv`), with the runs "
            "at K where there are any:",
            "",
            "| movement | muscle | seeds | c·K at 80 % power | effect/error at 80 % power | "
            + " | ".join(f"power K={k:g}" for k in TABLE_K)
            + " |",
            "|---|---|---|---|---|" + "---|" * len(TABLE_K),
        ]
        for movement, muscle in names:
            points = {
                c["c_k"]: c for c in curve if (c["movement"], c["muscle"]) == (movement, muscle)
            }
            cells = []
            for k in TABLE_K:
                c = points[k]
                seen = c["observed_power"]
                cells.append(f"{c['power']:.2f}" + (f" (run {seen:.2f})" if _finite(seen) else ""))
            lines.append(
                f"| {movement} | {muscle} | {points[0.0]['seeds']} | "
                f"{curve_limit(curve, movement, muscle):.3g} | "
                f"{curve_limit(curve, movement, muscle, 'effect_over_error'):.3g} | "
                + " | ".join(cells)
                + " |"
            )
        lines += ["", "![within power curve](within_power_curve.png)"]
    needed = subjects_needed(records)
    if needed:
        _write_csv(out / "within_subjects_needed.csv", list(needed[0]), needed)
        sizes = sorted({c["subjects"] for c in needed})
        lines += [
            "",
            "Within-cycle test with more subjects (`within_subjects_needed.csv`): cohorts of n "
            f"drawn from the {needed[0]['pool']} subjects of all seeds, {COHORTS} each; power "
            "(p < 0.05 and c·K̂ > 0; at c·K = 0 the false positives) / share with c·K̂ "
            "within 25 % of c·K:",
            "",
            "| movement | muscle | c·K | " + " | ".join(f"n = {n}" for n in sizes) + " |",
            "|---|---|---|" + "---|" * len(sizes),
        ]
        for movement, muscle, ck in dict.fromkeys(
            (c["movement"], c["muscle"], c["c_k"]) for c in needed
        ):
            cells = {
                c["subjects"]: f"{c['power']:.2f} / {c['k_within_25pct']:.2f}"
                for c in needed
                if (c["movement"], c["muscle"], c["c_k"]) == (movement, muscle, ck)
            }
            lines.append(
                f"| {movement} | {muscle} | {ck:g} | "
                + " | ".join(cells.get(n, "") for n in sizes)
                + " |"
            )
    for name, title in (
        ("power.png", "power"),
        ("paper_design.png", "paper design"),
        ("detection_limit.png", "detection limit"),
        ("k_hat_per_seed.png", "K per seed"),
        ("within_cycle.png", "within-cycle test"),
        ("k_within_per_seed.png", "within-cycle K per seed"),
    ):
        if any(r["design"] == "paper" for r in rows) or name != "paper_design.png":
            lines += ["", f"![{title}]({name})"]
    (out / "identification.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--subjects", type=int, default=7)
    parser.add_argument("--k-hist", type=float, nargs="+", default=[10.0, 30.0])
    parser.add_argument("--c", type=float, default=1.0, help="the truth's compensation share")
    parser.add_argument(
        "--trials",
        nargs="+",
        default=None,
        metavar="TRIAL",
        help="movement trials every subject does (default: the protocol)",
    )
    parser.add_argument("--parallel", type=int, default=1, help="seeds run at once")
    parser.add_argument("--bootstrap", type=int, default=2000)
    parser.add_argument(
        "--paper-everywhere",
        action="store_true",
        help="also evaluate the history truths under design paper (default: plain only)",
    )
    parser.add_argument(
        "--no-paper",
        action="store_true",
        help="skip design paper on the plain truth too (only the fit design is solved)",
    )
    parser.add_argument(
        "--inputs",
        choices=("pipeline", "truth"),
        default="pipeline",
        help="pipeline: C3D through histact study (import, scale, IK, ID, SO); truth: the "
        "generator's model, coordinates and generalized forces in memory (no IK/ID errors)",
    )
    parser.add_argument("--stride", type=int, default=1, help="--inputs truth: every N-th frame")
    parser.add_argument(
        "--cycles",
        type=int,
        default=None,
        help="cycles per movement trial (the protocol has 3): the generator's, so with "
        "--inputs pipeline the C3D files hold them",
    )
    parser.add_argument(
        "--fiber-kinematics",
        choices=("rigid_tendon", "elastic_tendon"),
        default="rigid_tendon",
        help="the estimator's work model ([so] fiber_kinematics): the rigid-tendon fibres of "
        "static optimization (the reference study's) or the fibres behind the stretched "
        "tendons",
    )
    parser.add_argument(
        "--so-cost",
        choices=("uniform", "volume", "stress"),
        default=SO_OPTIONS["cost"],
        help="the estimator's sharing criterion ([so] cost; the study's default config: "
        f"{SO_OPTIONS['cost']}); the truth shares by squared stress without EMG bounds",
    )
    parser.add_argument(
        "--interleave", action="store_true", help="every condition seed by seed (K10, plain, K30)"
    )
    parser.add_argument(
        "--truth-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a synthetic-subject setting of the truth (e.g. marker_noise_mm=0; k_bias.py)",
    )
    parser.add_argument(
        "--subject-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a field of every drawn subject (sway_amplitude_m=0, mvic_share=1; k_bias.py)",
    )
    parser.add_argument("--quick", action="store_true", help="a smoke run (module docstring)")
    parser.add_argument("--report-only", action="store_true", help="pool the seeds done")
    parser.add_argument(
        "--prune",
        action="store_true",
        help="--inputs pipeline: once a seed is done, keep only what --report-only and "
        "chain_split.py read (PRUNE_KEEP; about 4 GB a seed of 7 subjects with 10 cycles "
        "otherwise); seeds already done in --out are pruned first",
    )
    args = parser.parse_args(argv)
    if args.cycles is not None and args.cycles < 2:
        parser.error("--cycles needs at least 2 cycles")
    if args.prune and args.inputs != "pipeline":  # a truth seed's K units are not in PRUNE_KEEP
        parser.error("--prune needs --inputs pipeline")
    try:
        truth_set, subject_set = truth_overrides(args.truth_set, args.subject_set)
    except ValueError as error:
        parser.error(str(error))
    if args.quick:
        args.seeds, args.subjects, args.k_hist, args.bootstrap = 1, 3, [10.0], 200
        args.trials = args.trials or ["heel_raise_01", "squat_01"]
    jobs = []
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    if args.interleave:  # seed by seed, every condition
        order = [(k, seed) for seed in seeds for k in (args.k_hist[0], 0.0, *args.k_hist[1:])]
    else:  # seed by seed the first K and plain, then the further K values seed by seed
        order = [(k, seed) for seed in seeds for k in (args.k_hist[0], 0.0)]
        order += [(k, seed) for k in args.k_hist[1:] for seed in seeds]
    order = list(dict.fromkeys(order))  # --k-hist 0: the plain seeds once
    for k, seed in order:
        jobs.append(
            {
                "condition": condition_name(k),
                "k": k,
                "c": args.c,
                "seed": seed,
                "subjects": args.subjects,
                "trials": args.trials,
                "bootstrap": args.bootstrap,
                "designs": (
                    list(DESIGNS)
                    if (k == 0 or args.paper_everywhere) and not args.no_paper
                    else [FIT_DESIGN]
                ),
                "stride": args.stride,
                "cycles": args.cycles,
                "fiber_kinematics": args.fiber_kinematics,
                "so_cost": args.so_cost,
                "truth_settings": truth_set,
                "subject_settings": subject_set,
                "prune": args.prune,
                "folder": str(args.out / condition_name(k) / f"seed_{seed:03d}"),
            }
        )
    args.out.mkdir(parents=True, exist_ok=True)
    if args.prune:
        for done in sorted(args.out.glob("*/seed_*/done.json")):
            prune_seed(done.parent)
    records, failures = [], []
    if args.report_only:
        records = [
            refit_within(json.loads(p.read_text(encoding="utf-8")), p.parent)
            for p in sorted(args.out.glob("*/seed_*/done.json"))
        ]
    else:
        with ProcessPoolExecutor(max_workers=max(1, args.parallel)) as pool:
            work = one_seed if args.inputs == "pipeline" else one_seed_from_truth
            futures = {pool.submit(work, job): job for job in jobs}
            for future, job in futures.items():
                try:
                    records.append(refit_within(future.result(), Path(job["folder"])))
                    print(
                        f"{job['condition']} seed {job['seed']}: done {records[-1].get('seconds')}",
                        flush=True,
                    )
                except Exception as error:  # one seed's failure is recorded, the rest go on
                    failures.append(f"{job['condition']} seed {job['seed']}: {error}")
                    print(f"{job['condition']} seed {job['seed']}: FAILED {error}", flush=True)
    if records:
        write_outputs(args.out, records)
        print(f"wrote {args.out / 'identification.md'}")
    for failure in failures:
        print("failed:", failure, file=sys.stderr)
    return 0 if records and not failures else 1


if __name__ == "__main__":
    sys.exit(main())
