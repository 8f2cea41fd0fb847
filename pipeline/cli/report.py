"""``histact report STUDY_DIR``: rebuild a finished study's report (:mod:`histact.stages.report`,
:func:`histact.evaluation.report.refresh_report`)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "report",
        help="rebuild a finished study's report (report.html, figures, tables)",
        description=(
            "Rebuild DIR/report of a finished 'histact study' from DIR/study.json and the "
            "trials' files: report.html (one self-contained page: figures as inline SVG, "
            "tables, parameters, the synthetic subjects' truth, failed trials, diagnostics), "
            "figures/*.svg (and *.png, 300 dpi, with --png), results.csv, summary.csv, "
            "subjects.csv, "
            "diagnostics.csv, failed.csv and report.md. The evaluation's files in DIR/report "
            "(stats.csv, evaluation.csv, k_fit.csv, k_curves.csv, evaluation.md) are kept and "
            "shown ('histact study', 'fit-k' and 'compare --study' rebuild it after their "
            "evaluation; run it after changing the study's files)."
        ),
        epilog="The report is replaced all or none; on bad input nothing changes (exit 2).",
    )
    parser.add_argument("study", type=Path, metavar="DIR", help="the study's output directory")
    parser.add_argument(
        "--title",
        default=None,
        help="the report's title (default: 'histact study <name>: EMG vs A and A_mod')",
    )
    parser.add_argument(
        "--png",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="a 300 dpi PNG of each figure beside its SVG, or none (default: as the study's "
        "[report] png)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from histact.evaluation.report import refresh_report

    files = refresh_report(args.study, title=args.title, png=args.png)
    figures = sum(1 for name in files if name.endswith(".svg"))
    log.info(
        f"wrote {args.study / 'report' / 'report.html'} ({figures} figures, {len(files)} files)"
    )
    return 0


def refresh_after_evaluation(study: Path) -> None:
    """After ``fit-k`` or ``compare --study`` wrote their tables into ``STUDY/report``: the
    study's report.html rebuilt to show them (when the study wrote one)."""
    from histact.evaluation.report import refresh_report

    if (study / "report" / "report.html").is_file():
        files = refresh_report(study)
        log.info(f"rebuilt {study / 'report' / 'report.html'} ({len(files)} files)")
