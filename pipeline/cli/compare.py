"""``histact compare``: RMSE of EMG − A and EMG − A_mod for one trial
(:mod:`histact.evaluation.compare`).

::

    histact compare --emg emg.sto --so SO_DIR --history HISTORY_DIR
                    [--movement heel_raise | --muscles MedGas Sol] [--sides r l] --out FILE.csv

``--so`` is a static-optimization output directory (its ``activation.sto``), ``--history`` the
output of ``histact history`` (its ``activation_mod.sto``); the EMG (``histact emg``) is
interpolated onto the activations' times. Writes one CSV row per muscle and side.
"""

from __future__ import annotations

import argparse
import csv
import io
from pathlib import Path

from histact.emg_bounds import DEFAULT_MUSCLE_MAP, load_muscle_map
from histact.errors import HistactError
from histact.evaluation.compare import PAPER_PAIRS, SIDES, compare_trial, muscle_pairs
from histact.evaluation.designs import DEFAULT_DESIGN, DESIGNS, CompareSettings
from histact.io.atomic import atomic_write, write_together
from histact.io.sto import read_sto
from histact.muscle_table import check_same_times


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "compare",
        help="RMSE of normalized EMG - A and EMG - A_mod for one trial",
        description=(
            "Compare a trial's normalized EMG with its static-optimization activations A and "
            "history-corrected activations A_mod (Kosterina et al. 2013, section 2.5): the "
            "EMG is interpolated linearly onto the activations' time grid and the root mean "
            "square of the difference is taken over the trial, per muscle and side."
        ),
        epilog=(
            "Muscles: --muscles (paper names of the muscle map: MedGas, Sol, TibAnt, RecFem) "
            "or --movement (heel_raise: MedGas Sol; squat: TibAnt RecFem, as the paper). "
            "Columns: subject, trial, movement, muscle, side, model_muscle, emg_channel, "
            "frames, rmse_A, rmse_Amod, delta (= rmse_A - rmse_Amod). EMG that does not cover "
            "the trial, or activation files whose times differ, is an error (exit code 2)."
        ),
    )
    parser.add_argument("--emg", type=Path, metavar="emg.sto")
    parser.add_argument("--so", type=Path, metavar="DIR", help="holds activation.sto")
    parser.add_argument("--history", type=Path, metavar="DIR", help="holds activation_mod.sto")
    parser.add_argument(
        "--study",
        type=Path,
        metavar="DIR",
        help="instead of --emg/--so/--history: every trial of a finished study (study.json) "
        "under --design, rows of all trials to --out, stats.csv and evaluation.md to DIR/report",
    )
    parser.add_argument(
        "--design",
        choices=DESIGNS,
        default=None,
        help=f"comparison design with --study (default {DEFAULT_DESIGN}; paper is circular)",
    )
    parser.add_argument("--workers", type=int, default=1, metavar="N", help="with --study")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--movement", choices=sorted(PAPER_PAIRS), help="the paper's muscles")
    group.add_argument("--muscles", nargs="+", metavar="NAME", help="paper muscle names")
    parser.add_argument("--sides", nargs="+", default=list(SIDES), metavar="SIDE")
    parser.add_argument("--muscle-map", type=Path, default=DEFAULT_MUSCLE_MAP, metavar="MAP.toml")
    parser.add_argument("--subject", default="", help="subject id for the rows")
    parser.add_argument("--trial", default="", help="trial name for the rows")
    parser.add_argument("--out", type=Path, required=True, metavar="FILE.csv")
    parser.set_defaults(handler=run)


def run_study_design(args: argparse.Namespace) -> int:
    """``--study DIR --design D``: the study's trials under a comparison design."""
    from histact.evaluation.report import _write_csv
    from histact.evaluation.study_evaluation import (
        collect,
        evaluate_study,
        write_study_evaluation,
    )

    settings = CompareSettings(design=args.design or DEFAULT_DESIGN)
    for result in evaluate_study(args.study, settings, workers=args.workers):
        status = result["status"] + (f" ({result['error']})" if "error" in result else "")
        print(f"{result['subject']} {result['trial']}: {status}")
    write_study_evaluation(args.study, [settings.design], fit=False)
    rows, _, _ = collect(args.study, settings.design)
    records = [r.as_dict() for r in rows]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_together({args.out: lambda p: _write_csv(p, list(records[0]), records)})
    return 0


def run(args: argparse.Namespace) -> int:
    if args.study is not None:
        return run_study_design(args)
    if args.design is not None:
        raise HistactError(
            None, "--design needs --study DIR (a design re-runs static optimization)"
        )
    for name in ("emg", "so", "history"):
        if getattr(args, name) is None:
            raise HistactError(None, f"--{name} is required (or --study DIR)")
    if not (args.movement or args.muscles):
        raise HistactError(None, "one of --movement or --muscles is required")
    muscle_map = load_muscle_map(args.muscle_map)
    emg = read_sto(args.emg)
    activation_path = args.so / "activation.sto"
    modified_path = args.history / "activation_mod.sto"
    for path in (activation_path, modified_path):
        if not path.is_file():
            raise HistactError(path, "no such file")
    activation = read_sto(activation_path)
    modified = read_sto(modified_path)
    check_same_times(modified_path, modified.time, activation_path, activation.time)
    papers = args.muscles or PAPER_PAIRS[args.movement]
    pairs = muscle_pairs(
        muscle_map.muscles,
        {label: muscle_map.muscle_for_channel(label) for label in emg.labels},
        papers,
        args.sides,
        source=args.emg,
    )
    missing = [p.muscle for p in pairs if p.muscle not in modified.labels]
    if missing:
        raise HistactError(modified_path, f"has no column(s) {', '.join(missing)}")
    modified_columns = [modified.labels.index(m) for m in activation.labels if m in modified.labels]
    muscles = tuple(m for m in activation.labels if m in modified.labels)
    activation_columns = [activation.labels.index(m) for m in muscles]
    rows, _ = compare_trial(
        activation.time,
        muscles,
        activation.data[:, activation_columns],
        modified.data[:, modified_columns],
        emg.time,
        emg.labels,
        emg.data,
        pairs,
        subject=args.subject,
        trial=args.trial,
        movement=args.movement or "",
        emg_source=args.emg,
    )
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    columns = list(rows[0].as_dict())
    writer.writerow(columns)
    for row in rows:
        writer.writerow([row.as_dict()[c] for c in columns])
    with atomic_write(args.out, "w", encoding="utf-8", newline="") as handle:
        handle.write(buffer.getvalue())
    for row in rows:
        print(
            f"{row.paper}_{row.side} ({row.muscle}, EMG {row.channel}): RMSE A "
            f"{row.rmse_A:.4f}, A_mod {row.rmse_Amod:.4f}"
        )
    print(f"wrote {args.out} ({len(rows)} rows)")
    return 0
