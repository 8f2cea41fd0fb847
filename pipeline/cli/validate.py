"""``histact validate seeds [--out DIR]``: recompute each seed paper's checkable results.

Runs the checks of :mod:`histact.muscle.validation` (McGowan 2010, van Ingen Schenau 1988,
Sandercock & Heckman 1997, the Aplysia I1/I3 model), prints the table and writes
``DIR/validation.csv`` (columns seed, check, expected, obtained, pass), the figures (PNG),
``validation_parameters.json`` and ``validation_notes.txt``, all or none and only after every
check has run (:func:`histact.muscle.validation.write_report`). Exit code 0 if every check
passes, 1 if any fails, 2 on a usage or file error.
"""

from __future__ import annotations

import argparse

from histact.muscle.validation import SEED_CHECKS, format_table, run_checks, write_report

DEFAULT_OUT = "seed_validation"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="check the muscle models against what the seed papers report",
        description=(
            "Validation of the project's muscle models against the source papers' checkable "
            "results."
        ),
    )
    targets = parser.add_subparsers(dest="validate_target", metavar="TARGET")
    seeds = targets.add_parser(
        "seeds",
        help="run every source paper's checks, print the table, write CSV and figures",
        description=(
            "Simulate each source paper's protocol with its Hill-type model and compare with the "
            "paper: McGowan et al. 2010 force depression on the cat-soleus ergometer "
            "(linear in distance, falling with speed, c·W_net at every step) and the knee "
            "extension from 100° to 60° with the default model's quadriceps; van Ingen "
            "Schenau et al. 1988 series-element extension at F_o for the Table 1 muscles and "
            "their eccentric-concentric ramp at 1 ms steps; Sandercock & Heckman 1997 "
            "inverse activation of an isometric force fed forward; the Aplysia I1/I3 model's "
            "force-frequency saturation and activation time constants. Writes "
            "DIR/validation.csv (seed, check, expected, obtained, pass), the figures (PNG), "
            "validation_parameters.json (every parameter used) and validation_notes.txt "
            "(what the papers leave open and how it was chosen). Exit code 1 if any check "
            "fails. Needs neither ../shared nor OpenSim; about 20 s."
        ),
    )
    seeds.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"output directory (default: {DEFAULT_OUT})",
    )
    seeds.add_argument(
        "--only",
        nargs="+",
        choices=list(SEED_CHECKS),
        metavar="PAPER",
        help=f"run only these papers' checks ({', '.join(SEED_CHECKS)}; default: all)",
    )
    seeds.set_defaults(handler=run)
    parser.set_defaults(handler=_usage(parser))


def _usage(parser: argparse.ArgumentParser):
    def show(args: argparse.Namespace) -> int:
        parser.print_help()
        return 2

    return show


def run(args: argparse.Namespace) -> int:
    reports = run_checks(args.only)
    print(format_table(reports))
    written = write_report(reports, args.out)
    print(f"wrote {len(written)} files to {args.out}")
    failed = [check for report in reports for check in report.checks if not check.passed]
    return 1 if failed else 0
