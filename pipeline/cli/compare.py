"""``histact compare``: RMSE of EMG − A and EMG − A_mod for one trial
(:mod:`histact.stages.compare`).

::

    histact compare --emg emg.sto --so SO_DIR --history HISTORY_DIR
                    [--movement heel_raise | --muscles MedGas Sol] [--sides r l] --out FILE.csv

``--so`` is a static-optimization output directory (its ``activation.sto``), ``--history`` the
output of ``histact history`` (its ``activation_mod.sto``); the EMG (``histact emg``) is
interpolated onto the activations' times. Writes one CSV row per muscle and side.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import muscle_map_option, out_file
from histact.settings import add_arguments, from_arguments
from histact.stages.compare import PAPER_PAIRS, CompareSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "compare",
        help="RMSE of normalized EMG - A and EMG - A_mod for one trial or a finished study",
        description=(
            "Compare a trial's normalized EMG with its static-optimization activations A and "
            "history-corrected activations A_mod (Kosterina et al. 2013): the EMG is "
            "interpolated linearly onto the activations' time grid and the root mean square of "
            "the difference is taken over the trial, per muscle and side. With --study DIR, "
            "every trial of a finished study is re-evaluated under --design (static "
            "optimization re-run with that design's EMG bounds, RMSE over the movement window "
            "with diagnostics) and the subject-level statistics written to DIR/report."
        ),
        epilog=(
            "Muscles: --muscles (paper names of the muscle map, e.g. MedGas Sol TibAnt RecFem) "
            "or --movement (heel_raise: MedGas Sol; squat: TibAnt RecFem, as the paper; any "
            "other movement compares every muscle of the map). Columns: subject, trial, "
            "movement, muscle, side, model_muscle, emg_channel, frames, rmse_A, rmse_Amod, "
            "delta (= rmse_A - rmse_Amod). EMG that does not cover the trial, or activation "
            "files whose times differ, is an error (exit code 2)."
        ),
    )
    parser.add_argument(
        "--emg",
        type=Path,
        metavar="emg.sto",
        help="normalized EMG (histact emg); required unless --study",
    )
    parser.add_argument(
        "--so",
        type=Path,
        metavar="DIR",
        help="static-optimization output directory holding activation.sto (or the file); "
        "required unless --study",
    )
    parser.add_argument(
        "--history",
        type=Path,
        metavar="DIR",
        help="history output directory holding activation_mod.sto (or the file); required "
        "unless --study",
    )
    parser.add_argument(
        "--study",
        type=Path,
        metavar="DIR",
        help="instead of --emg/--so/--history: every trial of a finished study (study.json) "
        "under --design; the rows of all trials to --out, stats.csv and evaluation.md to "
        "DIR/report (default: none)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        metavar="N",
        help="parallel trials with --study (default: 1)",
    )
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--movement",
        metavar="NAME",
        help=f"the movement, selecting its muscles ({', '.join(sorted(PAPER_PAIRS))} as the "
        "paper); this or --muscles required unless --study",
    )
    group.add_argument(
        "--muscles",
        nargs="+",
        metavar="NAME",
        help="paper muscle names; this or --movement required unless --study",
    )
    muscle_map_option(parser)
    parser.add_argument("--subject", default="", help="subject id for the rows (default: '')")
    parser.add_argument("--trial", default="", help="trial name for the rows (default: '')")
    out_file(parser, "FILE.csv", "the CSV to write")
    add_arguments(parser, CompareSettings)
    parser.set_defaults(handler=run)


def run_study_design(args: argparse.Namespace, settings: CompareSettings) -> int:
    """``--study DIR --design D``: the study's trials under a comparison design."""
    from histact.evaluation.report import _write_csv
    from histact.evaluation.study_evaluation import (
        collect,
        evaluate_study,
        write_study_evaluation,
    )
    from histact.io.atomic import write_together

    design = settings.design_settings()
    for result in evaluate_study(args.study, design, workers=args.workers):
        status = result["status"] + (f" ({result['error']})" if "error" in result else "")
        log.info(f"{result['subject']} {result['trial']}: {status}")
    write_study_evaluation(args.study, [design.design], fit=False)
    rows, _, _ = collect(args.study, design.design, units=False)
    records = [r.as_dict() for r in rows]
    write_together({Path(args.out): lambda p: _write_csv(p, list(records[0]), records)})
    log.info(f"wrote {args.out} ({len(records)} rows) and {args.study}/report/stats.csv")
    from histact.cli.report import refresh_after_evaluation

    refresh_after_evaluation(args.study)
    return 0


def run(args: argparse.Namespace) -> int:
    from histact.errors import HistactError
    from histact.stages import compare

    settings = from_arguments(args, CompareSettings)
    if args.study is not None:
        return run_study_design(args, settings)
    for name in ("emg", "so", "history"):
        if getattr(args, name) is None:
            raise HistactError(f"--{name}", "is required (or --study DIR)")
    if not (args.movement or args.muscles):
        raise HistactError("--movement", "one of --movement or --muscles is required")

    inputs = compare.CompareInputs(
        emg=args.emg,
        activation=args.so,
        activation_mod=args.history,
        movement=args.movement or "",
        muscles=tuple(args.muscles or ()),
        subject=args.subject,
        trial=args.trial,
        muscle_map=args.muscle_map,
    )
    result = compare.run(inputs, settings)
    out = Path(args.out)
    result.write(out.parent, out.name)
    for row in result.rows:
        log.info(
            f"{row.paper}_{row.side} ({row.muscle}, EMG {row.channel}): RMSE A "
            f"{row.rmse_A:.4f}, A_mod {row.rmse_Amod:.4f}"
        )
    log.info(f"wrote {out} ({len(result.rows)} rows)")
    return 0
