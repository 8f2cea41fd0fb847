"""Report: a study's comparisons as a directory a user can open and share
(:mod:`histact.evaluation.report`): ``report.html`` (one self-contained file: inline SVG
figures, tables, parameters, truth, failures, diagnostics), ``results.csv`` (a row per trial,
muscle and side), ``summary.csv`` (mean ± std per movement, muscle and side), ``subjects.csv``,
``diagnostics.csv``, ``failed.csv``, ``figures/*.svg`` (and ``*.png``, 300 dpi, with
``png``) and ``report.md``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class ReportSettings(Settings):
    """What the report shows besides the results."""

    section = "report"

    title: str = setting("histact study report", "the report's title", option="")
    figures: bool = setting(
        True, "draw the figures (SVG inline in report.html and figures/*.svg)", option=""
    )
    png: bool = setting(
        False,
        "also write each figure as a 300 dpi PNG (figures/*.png, for slides; the SVGs are "
        "vector and open in browsers, Inkscape, Word and PowerPoint): about 0.7 CPU s a figure",
        option="",  # histact report DIR --png / --no-png (cli/report.py)
    )


@dataclass(frozen=True)
class ReportInputs:
    """The comparison ``rows`` (:class:`~histact.evaluation.compare.ComparisonRow`), the
    movements' example series ({movement: TrialSeries}), failed trials (records with subject,
    trial, stage, error), the study's parameters, notes and timings (seconds per step, or a
    row of columns per step); ``trials``: the trial records (``study.json``'s ``trials``) the
    figures and diagnostics are read from; ``truth``: the synthetic subjects' truth, when the
    subjects are synthetic; ``keep``: a report directory whose evaluation files (stats.csv,
    k_fit.csv, ...) the new report keeps and shows; ``memory``: the figure data of trials
    whose comparison ran in this process (``write_report``'s ``memory``)."""

    rows: tuple = ()
    examples: dict[str, Any] = field(default_factory=dict)
    failures: tuple = ()
    parameters: dict[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    timings: dict[str, Any] = field(default_factory=dict)
    trials: tuple = ()
    truth: dict[str, Any] | None = None
    keep: str | None = None
    workers: int = 1  # processes drawing the figures (how, not what: the files are the same)
    # {(subject, trial): {"series", "forces"}} of trials whose comparison ran in this process's
    # study: the figures' data, not read again from their files (the same numbers)
    memory: dict[tuple[str, str], Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ReportResult:
    """The summary rows (mean ± std over trials) and what the report is made of."""

    inputs: ReportInputs
    summary: tuple
    settings: ReportSettings

    def write(self, directory: PathLike) -> tuple[str, ...]:
        """The report directory, all or none (the whole directory is replaced); its file
        names."""
        from histact.evaluation.report import write_report

        return write_report(
            Path(directory),
            rows=list(self.inputs.rows),
            summary=list(self.summary),
            examples=self.inputs.examples,
            failures=list(self.inputs.failures),
            parameters=self.inputs.parameters,
            notes=list(self.inputs.notes),
            timings=self.inputs.timings,
            title=self.settings.title,
            trials=list(self.inputs.trials),
            truth=self.inputs.truth,
            keep=self.inputs.keep,
            figures=self.settings.figures,
            png=self.settings.png,
            workers=self.inputs.workers,
            memory=self.inputs.memory,
        )


def run(inputs: ReportInputs, settings: ReportSettings = ReportSettings()) -> ReportResult:
    """Summarize the rows over trials (:func:`histact.evaluation.compare.summarize`)."""
    from histact.evaluation.compare import summarize

    return ReportResult(inputs, tuple(summarize(inputs.rows)), settings)


__all__ = ["ReportInputs", "ReportResult", "ReportSettings", "run"]
