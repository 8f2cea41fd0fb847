"""``histact fit-k``: a finished study under the comparison designs, subject-level statistics
and K_hist identified from the EMG (:mod:`histact.evaluation.study_evaluation`).

::

    histact fit-k STUDY_DIR [--design leave-one-out] [--also paper unbounded]
                  [--costs uniform stress] [--workers N] [--bootstrap N] [--truth-k K]
                  [--out DIR]

Evaluates every trial of ``STUDY_DIR/study.json`` that succeeded (resumable: a trial already
evaluated with the same settings is kept), then writes ``stats.csv``, ``evaluation.csv``,
``k_fit.csv``, ``k_curves.csv`` and ``evaluation.md`` to ``STUDY_DIR/report`` and rebuilds
the study's report, which draws the RMSE-vs-K curves (``figures/k_curves.svg``); with
``--out DIR``, or for a study without a report.html, no report is rebuilt and the curves are
drawn as ``figures/k_fit.png`` beside ``evaluation.md``. Only c·K_hist is identifiable from
activations; the report says so.
``--costs``: c·K fitted again with static optimization under these costs (the design solved
once more per cost, in ``<trial>/evaluation/<design>+so-<cost>/``): ``k_sensitivity.csv``
and a table in ``evaluation.md``, how much K depends on the sharing criterion.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from histact.evaluation.designs import DEFAULT_DESIGN, DESIGNS, SPLIT_SOURCES, DesignSettings
from histact.evaluation.k_fit import BOOTSTRAP_SAMPLES
from histact.stages.so import COSTS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "fit-k",
        help="comparison designs, subject-level statistics and K_hist from a finished study",
        description=(
            "Re-run static optimization of every trial of a finished study under a comparison "
            "design (paper: bounds from the compared muscle's own EMG, circular; unbounded; "
            "leave-one-out: every muscle bounded by its EMG except the compared one; split: "
            "bounds from the other half of the cycles), compare EMG with A and A_mod over the "
            "movement window with diagnostics, test RMSE(EMG - A) - RMSE(EMG - A_mod) at the "
            "subject level and identify c*K_hist from RMSE(EMG - A_mod(K)) over a K grid."
        ),
        epilog=(
            "Outputs in STUDY_DIR/report (or --out): stats.csv (movement, muscle, design, "
            "n_subjects, mean_diff, ci_low, ci_high, p_wilcoxon, p_ttest, p_holm, "
            "sign_agreement; design '<design>+within-cycle' rows: the within-cycle test of "
            "c*K, mean_diff in 1/m), evaluation.csv, k_fit.csv (movement, muscle, k_hat, "
            "ci_low, ci_high, k_regression, n, ..., k_within, k_within_ci_low, "
            "k_within_ci_high, p_within, k_within_detectable, ...), k_curves.csv (drawn as the "
            "report's figures/k_curves.svg; with --out or no report.html as figures/k_fit.png), "
            "evaluation.md, "
            "with --costs "
            "k_sensitivity.csv (movement, muscle, so_cost, k_hat, ..., k_within, ..., "
            "k_within_ratio); per trial <trial>/evaluation/<design>/ (and <design>+so-<cost>/). "
            "Only c*K_hist is identifiable from activations."
        ),
    )
    parser.add_argument("study", type=Path, metavar="STUDY_DIR", help="holds study.json")
    parser.add_argument(
        "--design",
        choices=DESIGNS,
        default=DEFAULT_DESIGN,
        help=f"the design K_hist is fitted on (default: {DEFAULT_DESIGN})",
    )
    parser.add_argument(
        "--also",
        nargs="+",
        choices=DESIGNS,
        default=[],
        metavar="DESIGN",
        help="further designs to evaluate and tabulate (K is fitted on --design; default: none)",
    )
    parser.add_argument(
        "--split",
        choices=SPLIT_SOURCES,
        default=DesignSettings.split,
        help="design split: bounds from one half of the cycles, or from an independent EMG "
        f"realisation (default: {DesignSettings.split})",
    )
    parser.add_argument(
        "--costs",
        nargs="+",
        choices=COSTS,
        default=[],
        metavar="COST",
        help="fit c*K again with static optimization under these costs (uniform, volume, "
        "stress) beside the study's [so] cost: k_sensitivity.csv (default: none)",
    )
    parser.add_argument(
        "--workers", type=int, default=1, metavar="N", help="parallel trials (default: 1)"
    )
    parser.add_argument(
        "--bootstrap",
        type=int,
        default=None,
        metavar="N",
        help=f"bootstrap resamples of the K fit (default: {BOOTSTRAP_SAMPLES})",
    )
    parser.add_argument(
        "--truth-k",
        type=float,
        default=None,
        metavar="K",
        help="mark a known c*K on the figure (synthetic truth; default: none)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the tables and figures go (default: STUDY_DIR/report)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from histact.evaluation.study_evaluation import evaluate_study, write_study_evaluation

    designs = list(dict.fromkeys([args.design, *args.also]))
    failed = 0
    for design in designs:
        settings = DesignSettings(design=design, split=args.split)
        results = evaluate_study(args.study, settings, workers=args.workers, progress=print)
        failed += sum(r["status"] == "failed" for r in results)
        for r in results:
            if r["status"] == "failed":
                print(f"warning: {r['subject']} {r['trial']} ({design}): {r['error']}")
    for cost in args.costs:
        settings = DesignSettings(design=args.design, split=args.split)
        results = evaluate_study(
            args.study, settings, workers=args.workers, progress=print, so_cost=cost
        )
        failed += sum(r["status"] == "failed" for r in results)
        for r in results:
            if r["status"] == "failed":
                print(f"warning: {r['subject']} {r['trial']} ({args.design}, cost {cost}): "
                      f"{r['error']}")  # fmt: skip
    rebuilt = args.out is None and (Path(args.study) / "report" / "report.html").is_file()
    summary = write_study_evaluation(
        args.study,
        designs,
        fit_design=args.design,
        out=args.out,
        bootstrap=args.bootstrap,
        truth_k=args.truth_k,
        sensitivity_costs=args.costs,
        k_figure="report" if rebuilt else "png",  # the report rebuilt below draws them
    )
    for fit in summary.get("k_fit", []):
        print(
            f"  {fit['movement']} {fit['muscle']}: c*K = {fit['k_hat']:.3g} 1/m "
            f"[{fit['ci_low']:.3g}, {fit['ci_high']:.3g}], regression {fit['k_regression']:.3g}"
            + within_line(fit)
        )
    for row in summary.get("k_sensitivity", []):
        if row["so_cost"] != row["study_cost"]:
            print(
                f"  {row['movement']} {row['muscle']} under cost {row['so_cost']}: within-cycle "
                f"c*K = {row['k_within']:.3g} 1/m, {row['k_within_ratio']:.3g} x that under "
                f"{row['study_cost']}"
            )
    print("only c*K_hist is identifiable from activations")
    tendon = "elastic" if summary.get("fiber_kinematics") == "elastic_tendon" else "rigid"
    print(f"K is that of the {tendon}-tendon fibre work of static optimization (evaluation.md)")
    if args.out is None:
        from histact.cli.report import refresh_after_evaluation

        refresh_after_evaluation(args.study)
    return 0


def within_line(fit: dict) -> str:
    """The within-cycle estimate of one ``k_fit`` row, for the console: its value, CI, p and
    the smallest c·K it would find with 80 % power; or why there is none."""
    note = fit["within_note"]
    if not math.isfinite(fit["k_within"]):
        return f"; within-cycle: {note or 'none'}"
    if not math.isfinite(fit["k_within_ci_low"]):  # one subject: an estimate, no test
        return f"; within-cycle {fit['k_within']:.3g} ({note or 'no test'})"
    return (
        f"; within-cycle {fit['k_within']:.3g} [{fit['k_within_ci_low']:.3g}, "
        f"{fit['k_within_ci_high']:.3g}], p = {fit['p_within']:.3g}, 80% power from "
        f"c*K = {fit['k_within_detectable']:.3g}" + (f" ({note})" if note else "")
    )
