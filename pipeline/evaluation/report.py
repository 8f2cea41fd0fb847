"""The study report: tables, figures and a Markdown page, written all or none.

:func:`write_report` writes, in its directory:

- ``results.csv``: one row per trial and compared muscle (subject, trial, movement, muscle,
  side, model_muscle, emg_channel, frames, rmse_A, rmse_Amod, delta = rmse_A − rmse_Amod);
- ``summary.csv``: per movement, muscle and side (and ``both`` sides pooled): n, mean and
  sample std (n − 1; ``nan`` for n = 1) of rmse_A, rmse_Amod and delta, and n_improved (the
  trials where A_mod is closer to the EMG than A);
- ``failed.csv``: the trials that failed (subject, trial, stage, error);
- ``figures/example_<movement>.png``: for one example trial, per compared muscle and side, the
  normalized EMG (thin grey), A (dashed black) and A_mod (solid thick black) over time, as the
  paper's Figs. 2a and 4a;
- ``figures/rmse_<movement>.png``: RMSE(EMG − A) (triangles) and RMSE(EMG − A_mod) (circles),
  mean ± std over the trials, as the paper's Figs. 2b and 4b;
- ``report.md``: the summary table, the per-trial table, the failed trials, the figures, the
  notes and every parameter of the study.

Everything is written into a hidden staging directory beside the target and renamed into
place at the end (a previous report is replaced only then), so a failure leaves no half-written
report. Figures use matplotlib's Agg canvas directly (``matplotlib.figure.Figure``), without
pyplot's global state, so reports can be written from worker threads.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__
from histact.evaluation.compare import BOTH_SIDES, ComparisonRow, SummaryRow, TrialSeries
from histact.io.atomic import staged_directory

PathLike = str | os.PathLike[str]

RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.csv"
FAILED_FILE = "failed.csv"
REPORT_FILE = "report.md"
FIGURES_DIR = "figures"
FAILED_COLUMNS = ("subject", "trial", "stage", "error")


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return str(value)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    with open(path, "w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(column, "")) for column in columns])


def _results_columns() -> tuple[str, ...]:
    return tuple(ComparisonRow("", "", "", "", "", "", "", 0, math.nan, math.nan).as_dict().keys())


def _summary_columns() -> tuple[str, ...]:
    nan = math.nan
    return tuple(SummaryRow("", "", "", 0, nan, nan, nan, nan, nan, nan, 0).as_dict().keys())


# --------------------------------------------------------------------------------- figures


def _figure(width: float, height: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def example_figure(path: Path, series: TrialSeries, movement: str) -> None:
    """Per compared muscle (rows) and side (columns): EMG, A and A_mod over time."""
    papers = list(dict.fromkeys(pair.paper for pair in series.pairs))
    sides = list(dict.fromkeys(pair.side for pair in series.pairs))
    figure = _figure(4.0 * len(sides), 2.6 * len(papers))
    axes = figure.subplots(len(papers), len(sides), squeeze=False, sharex=True)
    for j, pair in enumerate(series.pairs):
        axis = axes[papers.index(pair.paper), sides.index(pair.side)]
        axis.plot(series.time, series.emg[:, j], color="0.6", linewidth=0.8, label="EMG")
        axis.plot(series.time, series.activation[:, j], "k--", linewidth=1.2, label="A")
        axis.plot(series.time, series.activation_mod[:, j], "k-", linewidth=2.0, label="A_mod")
        change = float(np.max(np.abs(series.activation_mod[:, j] - series.activation[:, j])))
        axis.set_title(
            f"{pair.label} ({pair.muscle}, EMG {pair.channel}); max |A_mod − A| {change:.3f}",
            fontsize=8,
        )
        axis.set_ylim(-0.02, 1.02)
        axis.set_ylabel("normalized")
        axis.grid(alpha=0.3)
    for axis in axes[-1]:
        axis.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    figure.suptitle(f"{movement}: {series.subject} {series.trial}", fontsize=10)
    figure.savefig(path)


def rmse_figure(path: Path, summary: Sequence[SummaryRow], movement: str) -> None:
    """RMSE(EMG − A) (triangles) and RMSE(EMG − A_mod) (circles), mean ± std per muscle."""
    rows = [s for s in summary if s.movement == movement]
    labels = [f"{s.paper}_{s.side}" if s.side != BOTH_SIDES else f"{s.paper} (both)" for s in rows]
    x = np.arange(len(rows), dtype=float)
    figure = _figure(max(4.0, 1.0 + 0.9 * len(rows)), 3.4)
    axis = figure.subplots()

    def error(values):  # no bar for a single trial (its std is NaN)
        return [0.0 if math.isnan(v) else v for v in values]

    n = max((s.n for s in rows if s.side != BOTH_SIDES), default=0)
    axis.errorbar(
        x - 0.12,
        [s.rmse_A_mean for s in rows],
        yerr=error([s.rmse_A_std for s in rows]),
        fmt="^",
        color="k",
        markerfacecolor="white",
        capsize=3,
        label="EMG − A",
    )
    axis.errorbar(
        x + 0.12,
        [s.rmse_Amod_mean for s in rows],
        yerr=error([s.rmse_Amod_std for s in rows]),
        fmt="o",
        color="k",
        capsize=3,
        label="EMG − A_mod",
    )
    axis.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    axis.set_ylabel("RMSE (normalized)")
    axis.set_ylim(bottom=0.0)
    axis.grid(axis="y", alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title(f"{movement}: RMSE, mean ± std over trials (n = {n} per side)", fontsize=10)
    figure.savefig(path)


# --------------------------------------------------------------------------------- markdown


def _number(value: float, digits: int = 4) -> str:
    return (
        "–"
        if value is None or (isinstance(value, float) and math.isnan(value))
        else (f"{value:.{digits}f}")
    )


def _markdown_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return lines


def _timings_table(timings: Mapping[str, Any]) -> list[str]:
    """A step's seconds, or a row of columns per step ({step: {column: value}}); a value may
    be a callable, evaluated as the table is written (a step that includes the report)."""

    def cell(value: Any) -> str:
        value = value() if callable(value) else value
        return f"{value:.2f}" if isinstance(value, float) else str(value)

    first = next(iter(timings.values()))
    if not isinstance(first, Mapping):
        return _markdown_table(("step", "seconds"), [(k, cell(v)) for k, v in timings.items()])
    columns = list(first)
    rows = [(name, *(cell(row.get(c, "")) for c in columns)) for name, row in timings.items()]
    return _markdown_table(("step", *columns), rows)


def _markdown(
    title: str,
    rows: Sequence[ComparisonRow],
    summary: Sequence[SummaryRow],
    figures: Sequence[str],
    failures: Sequence[Mapping[str, Any]],
    parameters: Mapping[str, Any],
    notes: Sequence[str],
    timings: Mapping[str, Any],
) -> str:
    lines = [f"# {title}", "", f"histact {__version__}. {len(rows)} comparisons"]
    trials = {(r.subject, r.trial) for r in rows}
    lines[-1] += f" from {len(trials)} trial(s); {len(failures)} trial(s) failed."
    lines += [
        "",
        "RMSE of normalized EMG − activation A (static optimization) and EMG − A_mod (history-"
        "corrected), on the static-optimization time grid (EMG interpolated linearly); mean ± "
        "sample std (n − 1) over trials, as Kosterina et al. (2013) section 2.5. "
        "delta = RMSE(EMG − A) − RMSE(EMG − A_mod): positive where A_mod is closer to the EMG.",
        "",
        "## Summary",
        "",
    ]
    lines += _markdown_table(
        ("movement", "muscle", "side", "n", "RMSE A", "RMSE A_mod", "delta", "A_mod closer"),
        [
            (
                s.movement,
                s.paper,
                s.side,
                str(s.n),
                f"{_number(s.rmse_A_mean)} ± {_number(s.rmse_A_std)}",
                f"{_number(s.rmse_Amod_mean)} ± {_number(s.rmse_Amod_std)}",
                f"{_number(s.delta_mean, 5)} ± {_number(s.delta_std, 5)}",
                f"{s.n_improved}/{s.n}",
            )
            for s in summary
        ],
    )
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{Path(name).stem}]({name})" for name in figures]
    lines += ["", "## Trials", ""]
    lines += _markdown_table(
        ("subject", "trial", "muscle", "side", "model muscle", "EMG", "frames", "RMSE A",
         "RMSE A_mod"),
        [
            (r.subject, r.trial, r.paper, r.side, r.muscle, r.channel, str(r.frames),
             _number(r.rmse_A), _number(r.rmse_Amod))
            for r in rows
        ],
    )  # fmt: skip
    lines += ["", "## Failed trials", ""]
    if failures:
        lines += _markdown_table(
            FAILED_COLUMNS, [tuple(str(f.get(c, "")) for c in FAILED_COLUMNS) for f in failures]
        )
    else:
        lines.append("None.")
    if notes:
        lines += ["", "## Notes", ""]
        lines += [f"- {note}" for note in notes]
    if timings:
        lines += ["", "## Timings", ""]
        lines += _timings_table(timings)
    lines += [
        "",
        "## Parameters",
        "",
        "Every parameter of the study (also in study.json):",
        "",
        "```json",
        json.dumps(parameters, indent=2, default=str),
        "```",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------- writing


def write_report(
    directory: PathLike,
    *,
    rows: Sequence[ComparisonRow],
    summary: Sequence[SummaryRow],
    examples: Mapping[str, TrialSeries] | None = None,
    failures: Sequence[Mapping[str, Any]] = (),
    parameters: Mapping[str, Any] | None = None,
    notes: Sequence[str] = (),
    timings: Mapping[str, Any] | None = None,
    title: str = "histact study report",
) -> tuple[str, ...]:
    """Write the report directory (module docstring), all or none; returns its file names
    (relative to ``directory``)."""
    examples = dict(examples or {})
    # The whole report is replaced, so no figure of an earlier run is left behind.
    with staged_directory(directory, replace_all=True) as staging:
        _write_csv(staging / RESULTS_FILE, _results_columns(), [r.as_dict() for r in rows])
        _write_csv(staging / SUMMARY_FILE, _summary_columns(), [s.as_dict() for s in summary])
        _write_csv(staging / FAILED_FILE, FAILED_COLUMNS, list(failures))
        (staging / FIGURES_DIR).mkdir()
        figures = []
        movements = list(dict.fromkeys([*(s.movement for s in summary), *examples]))
        for movement in movements:
            if movement in examples:
                name = f"{FIGURES_DIR}/example_{movement}.png"
                example_figure(staging / name, examples[movement], movement)
                figures.append(name)
            if any(s.movement == movement for s in summary):
                name = f"{FIGURES_DIR}/rmse_{movement}.png"
                rmse_figure(staging / name, summary, movement)
                figures.append(name)
        text = _markdown(
            title, rows, summary, figures, failures, parameters or {}, notes, timings or {}
        )
        (staging / REPORT_FILE).write_text(text, encoding="utf-8")
        names = tuple(
            sorted(str(p.relative_to(staging)) for p in staging.rglob("*") if p.is_file())
        )
    return names
