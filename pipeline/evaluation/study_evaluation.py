"""A finished ``histact study`` under the comparison designs: per trial, then per study.

:func:`evaluate_study` runs :func:`histact.evaluation.evaluate.evaluate_trial` on every trial
that succeeded in ``DIR/study.json`` (the study's own settings: EMG band, ID low-pass, SO cost,
history plug-in and parameters, compared muscles), writing ``<trial>/evaluation/<design>/``;
a trial whose ``evaluation.json`` already records the same settings is skipped (resumable),
trials run on a process pool. :func:`write_study_evaluation` pools the trials into
``DIR/report/``: ``stats.csv`` (:mod:`histact.evaluation.statistics`, and the rows of the
within-cycle test of c·K, design ``<fit design>+within-cycle``,
:func:`histact.evaluation.k_fit.within_stats_rows`), ``evaluation.csv``
(every row), ``k_fit.csv`` and ``k_curves.csv`` (:mod:`histact.evaluation.k_fit`; the
report draws the curves as ``figures/k_curves.svg``, or, for a folder no report is rebuilt in,
``figures/k_fit.png`` here) and ``evaluation.md``, which states the design, the paper design's
circularity where it was run, that only c·K is identifiable, and the plug-in's warnings.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from histact.errors import HistactError
from histact.evaluation.designs import (
    DEFAULT_DESIGN_SETTINGS,
    PAPER_WARNING,
    SOLVES_FILE,
    SPLIT_NOTE,
    DesignSettings,
)
from histact.evaluation.evaluate import (
    EVALUATION_DIR,
    RECORD_FILE,
    DelayMemo,
    evaluate_trial,
    load_trial,
    read_rows,
    read_units,
    write_trial_evaluation,
)
from histact.stages.so import SOSettings

PathLike = str | os.PathLike[str]
STUDY_FILE = "study.json"
REPORT_DIR = "report"
#: The study folder's memo of its K fit (:func:`histact.evaluation.k_fit.fit_groups_remembered`):
#: a rerun whose K units are the same (a change of K_hist only) reads the fit from it.
K_FIT_MEMO = "k_fit_memo.json"
DEFAULT_PAIRS = {"heel_raise": ("MedGas", "Sol"), "squat": ("TibAnt", "RecFem")}
SO_DEFAULTS = SOSettings()


def read_study(study_dir: PathLike) -> dict[str, Any]:
    path = Path(study_dir) / STUDY_FILE
    if not path.is_file():
        raise HistactError(path, "no such file (the record histact study writes)")
    return json.loads(path.read_text(encoding="utf-8"))


def _papers(config: dict, movement: str) -> tuple[str, ...]:
    pairs = config.get("compare", {}).get("pairs", {}) or {}
    return tuple(pairs.get(movement) or DEFAULT_PAIRS.get(movement) or ())


def trial_task(
    config: Mapping[str, Any],
    trial: Mapping[str, Any],
    model: PathLike,
    settings: DesignSettings,
    so_cost: str | None = None,
) -> dict[str, Any]:
    """What :func:`evaluate_study_trial` needs of one trial (paths and the study's settings,
    all plain data): ``config`` the study's recorded config (``study.json``'s ``config``),
    ``trial`` its record (subject, trial, movement, outputs, and compared_muscles and
    compared_sides where recorded), ``model`` the subject's scaled model; ``so_cost``:
    static optimization's cost instead of the study's (the K fit's sensitivity to the sharing
    criterion, written to its own folder, :func:`evaluation_dir`)."""
    lowpass = config.get("id", {}).get("lowpass_hz", 6.0)
    so = config.get("so", {})
    muscle_map = config.get("model", {}).get("muscle_map", "default")
    return {
        "subject": trial["subject"],
        "trial": trial["trial"],
        "movement": trial["movement"],
        "trial_dir": trial["outputs"],
        "model": os.fspath(model),
        # A session's trial records its own (one-side EMG, a kind without pairs).
        "papers": tuple(trial.get("compared_muscles") or _papers(config, trial["movement"])),
        "sides": tuple(
            trial.get("compared_sides") or config.get("compare", {}).get("sides", ("r", "l"))
        ),
        "band": so.get("emg_band", 0.10),  # [so] emg_band (there is no [emg] band)
        "lowpass_hz": lowpass if lowpass and lowpass > 0 else None,
        "muscle_map": None if muscle_map == "default" else muscle_map,
        "variant": cost_variant(so_cost, config),
        "so_options": {  # the study's [so], SOSettings' defaults where a record lacks one
            "cost": so_cost or so.get("cost", SO_DEFAULTS.cost),
            "exponent": so.get("exponent", SO_DEFAULTS.exponent),
            "passive": so.get("passive", SO_DEFAULTS.passive),
            "specific_tension": so.get("specific_tension", SO_DEFAULTS.specific_tension),
            "fiber_kinematics": so.get("fiber_kinematics", SO_DEFAULTS.fiber_kinematics),
        },
        "plugin": config.get("history", {}).get("plugin", "kosterina2013"),
        "params": dict(config.get("history", {}).get("params", {})),
        "settings": settings,
    }


def cost_variant(so_cost: str | None, config: Mapping[str, Any]) -> str | None:
    """The folder suffix of an evaluation under another static-optimization cost than the
    study's (None for the study's own)."""
    if so_cost is None or so_cost == config.get("so", {}).get("cost", SO_DEFAULTS.cost):
        return None
    return f"so-{so_cost}"


def trial_tasks(
    study_dir: PathLike, settings: DesignSettings, so_cost: str | None = None
) -> list[dict[str, Any]]:
    """One task (:func:`trial_task`) per trial that succeeded."""
    study = read_study(study_dir)
    tasks = [
        trial_task(
            study["config"],
            trial,
            study["subjects"][trial["subject"]]["model"],
            settings,
            so_cost,
        )
        for trial in study.get("trials", [])
        if trial.get("status") == "ok"
    ]
    if not tasks:
        raise HistactError(Path(study_dir) / STUDY_FILE, "records no trial that succeeded")
    return tasks


def evaluation_dir(trial_dir: PathLike, design: str, variant: str | None = None) -> Path:
    """``<trial>/evaluation/<design>``, or ``<design>+<variant>`` (e.g. ``leave-one-out+so-
    uniform``: the design solved under another static-optimization cost)."""
    return Path(trial_dir) / EVALUATION_DIR / (design if not variant else f"{design}+{variant}")


def _kept(task: dict[str, Any]) -> dict[str, Any] | None:
    """The status record of a trial task whose folder already holds its evaluation under the
    same design settings and history parameters (else None)."""
    settings: DesignSettings = task["settings"]
    folder = evaluation_dir(task["trial_dir"], settings.design, task.get("variant"))
    record_path = folder / RECORD_FILE
    if record_path.is_file():
        try:
            done = json.loads(record_path.read_text(encoding="utf-8"))
        except ValueError:  # cut short: evaluated again
            return None
        if (
            done.get("settings") == settings.record()
            and done.get("params") == task["params"]
            and done.get("so_options") == task["so_options"]
        ):
            return {"trial": task["trial"], "subject": task["subject"], "status": "kept"}
    return None


def evaluate_study_trial(task: dict[str, Any], model=None, delays=None) -> dict[str, Any]:
    """Evaluate one trial task and write its folder; returns a small status record.
    ``model``: the subject's model already read from ``task["model"]`` (else read here);
    ``delays``: the trial's :class:`~histact.evaluation.evaluate.DelayMemo` (else its
    ``evaluation/delays.json`` read, and written back, here)."""
    from histact.incremental import Hashes

    settings: DesignSettings = task["settings"]
    out = evaluation_dir(task["trial_dir"], settings.design, task.get("variant"))
    kept = _kept(task)
    if kept is not None:
        return kept
    memo = delays if delays is not None else DelayMemo.of_trial(task["trial_dir"])
    try:
        if settings.design == "split" and settings.split == "realisation":
            raise HistactError(None, "split by realisation needs the second EMG (not in a study)")
        inputs = load_trial(
            task["trial_dir"],
            task["model"],
            papers=task["papers"],
            sides=task["sides"],
            band=task["band"],
            lowpass_hz=task["lowpass_hz"],
            muscle_map=task["muscle_map"],
            model=model,
        )
        evaluation = evaluate_trial(
            inputs.model,
            inputs.time,
            inputs.q,
            inputs.qdot,
            inputs.forces,
            inputs.bounds,
            inputs.emg,
            inputs.pairs,
            settings=settings,
            plugin=task["plugin"],
            params=task["params"],
            so_options=task["so_options"],
            subject=task["subject"],
            trial=task["trial"],
            movement=task["movement"],
            emg_source=inputs.emg_source,
            solves_cache=out / SOLVES_FILE,
            model_key=Hashes()(task["model"]) or "",
            delay_memo=memo,
        )
        write_trial_evaluation(out, evaluation)
        if delays is None:
            memo.save()
    except HistactError as error:
        return {
            "trial": task["trial"],
            "subject": task["subject"],
            "status": "failed",
            "error": f"{error.source or ''}: {error.message}",
        }
    return {"trial": task["trial"], "subject": task["subject"], "status": "ok"}


def evaluate_study(
    study_dir: PathLike,
    settings: DesignSettings = DEFAULT_DESIGN_SETTINGS,
    *,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
    so_cost: str | None = None,
) -> list[dict[str, Any]]:
    """Every trial of a study under ``settings`` (see the module docstring); ``so_cost``:
    static optimization's cost instead of the study's ([history] fit_costs)."""
    settings.check()
    every = trial_tasks(study_dir, settings, so_cost)
    # Trials evaluated already (a study's trial tasks evaluate their trials) need no process.
    results: list[dict[str, Any] | None] = [_kept(task) for task in every]
    todo = [i for i, kept in enumerate(results) if kept is None]

    def done(i: int, result: dict[str, Any]) -> None:
        results[i] = result
        if progress:
            progress(f"{result['subject']} {result['trial']}: {result['status']}")

    for i, kept in enumerate(results):
        if kept is not None:
            done(i, kept)
    if workers > 1 and len(todo) > 1:
        from histact.processes import fork_server_pool

        # No fork of this process (a study's may hold threads: the report's figure pool
        # drawing meanwhile): a fork server's workers, as the study's own pool.
        with fork_server_pool(min(workers, len(todo))) as pool:
            computed = pool.map(evaluate_study_trial, [every[i] for i in todo])
            for i, result in zip(todo, computed, strict=True):
                done(i, result)
    else:
        for i in todo:
            done(i, evaluate_study_trial(every[i]))
    return results


def collect(study_dir: PathLike, design: str, units: bool = True, so_cost: str | None = None):
    """Rows, K units (none read unless ``units``) and records of every evaluated trial of
    ``design`` (under static optimization's ``so_cost`` instead of the study's)."""
    rows, read, records = [], [], []
    for task in trial_tasks(study_dir, DesignSettings(design=design), so_cost):
        folder = evaluation_dir(task["trial_dir"], design, task.get("variant"))
        if not (folder / RECORD_FILE).is_file():
            continue
        rows.extend(read_rows(folder))
        if units:
            read.extend(read_units(folder))
        records.append(json.loads((folder / RECORD_FILE).read_text(encoding="utf-8")))
    return rows, read, records


#: Where the RMSE-vs-K curves of a fit are drawn (:func:`write_study_evaluation`).
K_FIGURES = ("png", "report", "none")
#: What a fit writes into the report (removed by a run that does not fit).
K_FIT_OUTPUTS = ("k_fit.csv", "k_curves.csv", "k_sensitivity.csv", "figures/k_fit.png")
NOT_FITTED = (
    "K_hist was not fitted in this run (`histact fit-k STUDY_DIR` or `[history] fit = true` "
    "fits it); the K files of an earlier fit were removed, as they belong to other stats."
)


#: Trials named per muscle in a warning line before the rest are counted.
WARNING_TRIALS_SHOWN = 6


def warning_lines(warnings: Mapping[str, set[str]]) -> list[str]:
    """The history plug-in's warnings (each with the trials, "S01 squat_01", that gave it) as
    markdown: the ``|dF_mod|/F`` ones (:func:`histact.plugins.base.modification_warnings`) a
    line per muscle, its trials by peak, the highest first; any other warning as it is, with
    its trials."""
    from histact.plugins.base import parse_modification_warning

    # a trial's solves (one per compared muscle under leave-one-out) each warn of a muscle:
    # the highest peak of each muscle and trial is shown
    peaks: dict[str, dict[str, tuple[float, float]]] = {}
    limits, other = set(), []
    for text, trials in warnings.items():
        parsed = parse_modification_warning(text)
        if parsed is None:
            other.append(f"- {text} ({', '.join(sorted(trials))})")
            continue
        limits.add(parsed["limit"])
        per_trial = peaks.setdefault(parsed["muscle"], {})
        for trial in trials:
            per_trial[trial] = max(
                per_trial.get(trial, (0.0, 0.0)), (parsed["peak"], parsed["share"])
            )
    by_muscle = {
        muscle: [(peak, share, trial) for trial, (peak, share) in per_trial.items()]
        for muscle, per_trial in peaks.items()
    }
    lines = []
    if by_muscle:
        limit = ", ".join(f"{x:.0%}" for x in sorted(limits))
        lines += [
            f"`|dF_mod|/F` passed {limit} of maximum isometric force, the reference study's "
            "physiological range of force enhancement/depression, in these muscles (each "
            "trial with its peak `|dF_mod|/F` and the share of its frames above the limit):",
            "",
        ]
        for muscle, found in sorted(by_muscle.items(), key=lambda m: -max(m[1])[0]):
            found.sort(key=lambda f: (-f[0], f[2]))
            shown = [f"{t} {peak:.2f} ({share:.0%})" for peak, share, t in found]
            more = len(shown) - WARNING_TRIALS_SHOWN
            if more > 0:
                shown = [*shown[:WARNING_TRIALS_SHOWN], f"{more} more"]
            lines.append(
                f"- {muscle}: up to {found[0][0]:.2f} in {len(found)} trial(s): {'; '.join(shown)}"
            )
    return lines + sorted(other)


def write_study_evaluation(
    study_dir: PathLike,
    designs: Sequence[str],
    *,
    fit_design: str | None = None,
    out: PathLike | None = None,
    bootstrap: int | None = None,
    truth_k: float | None = None,
    fit: bool = True,
    sensitivity_costs: Sequence[str] = (),
    k_figure: str = "png",
) -> dict[str, Any]:
    """Pool the evaluated trials of ``designs`` into ``out`` (default ``DIR/report``); with
    ``fit``, identify c·K on ``fit_design`` (default: the first design) and, for each of
    ``sensitivity_costs`` evaluated (:func:`evaluate_study` with ``so_cost``), again under
    that static-optimization cost (``k_sensitivity.csv``). ``k_figure`` (:data:`K_FIGURES`):
    ``png`` draws the RMSE-vs-K curves as ``figures/k_fit.png`` here (matplotlib in this
    process) and ``evaluation.md`` shows it; ``report`` shows the report's
    ``figures/k_curves.svg`` instead, which the report rebuilt after this draws from
    ``k_curves.csv`` in its figure processes (the study's way); ``none`` draws and shows none
    (a study without figures)."""
    if k_figure not in K_FIGURES:
        raise ValueError(f"k_figure must be one of {', '.join(K_FIGURES)}, not {k_figure!r}")
    from histact.evaluation.k_fit import (
        BOOTSTRAP_SAMPLES,
        IDENTIFIABILITY,
        NORMALIZATION_NOTE,
        SENSITIVITY_NOTE,
        WITHIN_NOTE,
        fit_groups,
        fit_groups_remembered,
        k_fit_figure,
        sensitivity_rows,
        within_stats_rows,
        work_model_note,
        write_k_fit_csv,
        write_k_sensitivity_csv,
    )
    from histact.evaluation.report import _write_csv, write_k_curves_csv
    from histact.evaluation.statistics import subject_statistics, write_stats_csv
    from histact.io.atomic import write_together

    out = Path(out) if out is not None else Path(study_dir) / REPORT_DIR
    all_rows, warnings, notes = [], {}, []
    by_design = {}
    for design in designs:
        rows, units, records = collect(study_dir, design, units=fit)
        if not rows:
            continue
        all_rows.extend(rows)
        by_design[design] = (rows, units)
        for record in records:
            for warning in record.get("history_warnings", []):
                where = f"{record.get('subject', '')} {record.get('trial', '')}".strip()
                warnings.setdefault(warning, set()).add(where)
    if not all_rows:
        raise HistactError(study_dir, f"no evaluated trial for design(s) {', '.join(designs)}")
    fit_design = fit_design or (designs[0] if designs else None)
    fits = []
    if fit and fit_design in by_design and by_design[fit_design][1]:
        fits = fit_groups_remembered(
            by_design[fit_design][1],
            Path(study_dir) / K_FIT_MEMO,
            samples=bootstrap or BOOTSTRAP_SAMPLES,
        )
    within = {(f.movement, f.muscle): f.within for f in fits if f.within is not None}
    compared = subject_statistics(all_rows)
    stats = compared + within_stats_rows(within, fit_design or "")
    write_stats_csv(out / "stats.csv", stats)
    records = [r.as_dict() for r in all_rows]
    write_together({out / "evaluation.csv": lambda p: _write_csv(p, list(records[0]), records)})
    summary: dict[str, Any] = {"stats": [s.as_dict() for s in stats], "designs": list(by_design)}
    so_config = read_study(study_dir)["config"].get("so", {})
    fiber_kinematics = so_config.get("fiber_kinematics", SO_DEFAULTS.fiber_kinematics)
    study_cost = so_config.get("cost", SO_DEFAULTS.cost)
    summary["fiber_kinematics"] = fiber_kinematics
    lines = ["# Comparison designs and K_hist", ""]
    if "paper" in by_design:
        lines += [f"**Warning**: {PAPER_WARNING}.", ""]
    if "split" in by_design:
        lines += [f"Note: {SPLIT_NOTE}.", ""]
    lines += [
        "| movement | muscle | design | n subjects | mean RMSE(A) − RMSE(A_mod) | 95% CI | "
        "p Wilcoxon | p t-test | p Holm | sign agreement |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in compared:  # the within-cycle rows are in the K table below
        lines.append(
            f"| {s.movement} | {s.muscle} | {s.design} | {s.n_subjects} | {s.mean_diff:.2e} | "
            f"[{s.ci_low:.2e}, {s.ci_high:.2e}] | {s.p_wilcoxon:.3g} | {s.p_ttest:.3g} | "
            f"{s.p_holm:.3g} | {s.sign_agreement:.2f} |"
        )
    if fits:
        write_k_fit_csv(out / "k_fit.csv", fits)
        write_k_curves_csv(out / "k_curves.csv", fits)  # the report's RMSE-vs-K figure
        (out / "figures").mkdir(parents=True, exist_ok=True)
        if k_figure == "png":
            k_fit_figure(out / "figures" / "k_fit.png", fits, truth=truth_k)
        else:  # an earlier run's would show other curves
            (out / "figures" / "k_fit.png").unlink(missing_ok=True)
        summary["k_fit"] = [f.as_dict() for f in fits]
        lines += [
            "",
            f"## K_hist from EMG (design {fit_design})",
            "",
            IDENTIFIABILITY,
            "",
            work_model_note(fiber_kinematics, study_cost),
            "",
            NORMALIZATION_NOTE,
            "",
            WITHIN_NOTE,
            "",
            "| movement | muscle | c·K̂ (1/m) | 95% CI | regression c·K | units | "
            "within-cycle c·K | 95% CI | p (its t test) | p Wilcoxon | detectable c·K "
            "(80% power) |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        footnotes: list[str] = []  # each within-cycle note once, under the table
        for f in fits:
            edge = " (grid end: not identified)" if f.at_grid_end else ""
            w = f.as_dict()
            note = ""
            if w["within_note"]:
                if w["within_note"] not in footnotes:
                    footnotes.append(w["within_note"])
                note = f" [{footnotes.index(w['within_note']) + 1}]"
            lines.append(
                f"| {f.movement} | {f.muscle} | {f.k_hat:.3g}{edge} | [{f.ci_low:.3g}, "
                f"{f.ci_high:.3g}] | {f.k_regression:.3g} | {f.n} | {w['k_within']:.3g}{note} | "
                f"[{w['k_within_ci_low']:.3g}, {w['k_within_ci_high']:.3g}] | "
                f"{w['p_within']:.3g} | {w['p_within_wilcoxon']:.3g} | "
                f"{w['k_within_detectable']:.3g} |"
            )
        if footnotes:
            lines += [""] + [f"[{i}] {text}." for i, text in enumerate(footnotes, start=1)]
        shown = {"png": "figures/k_fit.png", "report": "figures/k_curves.svg"}.get(k_figure)
        if shown:
            lines += ["", f"![RMSE vs K]({shown})"]
        by_cost = {study_cost: fits}
        for cost in dict.fromkeys(sensitivity_costs):
            if cost == study_cost:
                continue
            _, cost_units, _ = collect(study_dir, fit_design, units=True, so_cost=cost)
            if not cost_units:
                notes.append(f"\nNo trial was evaluated under static-optimization cost {cost}.")
                continue
            by_cost[cost] = fit_groups(cost_units, samples=bootstrap or BOOTSTRAP_SAMPLES)
        if len(by_cost) == 1:
            (out / "k_sensitivity.csv").unlink(missing_ok=True)  # of an earlier run's costs
        else:
            sensitivity = sensitivity_rows(by_cost, study_cost)
            write_k_sensitivity_csv(out / "k_sensitivity.csv", sensitivity)
            summary["k_sensitivity"] = sensitivity
            lines += [
                "",
                "## c·K and static optimization's sharing criterion",
                "",
                SENSITIVITY_NOTE,
                "",
                "| movement | muscle | cost | c·K̂ (1/m) | within-cycle c·K | 95% CI | p | "
                f"ratio to {study_cost} |",
                "|---|---|---|---|---|---|---|---|",
            ]
            for r in sensitivity:
                lines.append(
                    f"| {r['movement']} | {r['muscle']} | {r['so_cost']} | {r['k_hat']:.3g} | "
                    f"{r['k_within']:.3g} | [{r['k_within_ci_low']:.3g}, "
                    f"{r['k_within_ci_high']:.3g}] | {r['p_within']:.3g} | "
                    f"{r['k_within_ratio']:.3g} |"
                )
    else:  # a report is one run's: no K files of an earlier fit beside these stats
        for stale in K_FIT_OUTPUTS:
            (out / stale).unlink(missing_ok=True)
        lines += ["", NOT_FITTED]
    if warnings:
        lines += ["", "## History plug-in warnings", "", *warning_lines(warnings)]
    lines += notes
    text = "\n".join(lines) + "\n"
    write_together({out / "evaluation.md": lambda p: p.write_text(text, encoding="utf-8")})
    summary["warnings"] = sorted(warnings)
    return summary
