"""``histact study [CONFIG.toml] --out DIR``: subjects through the whole pipeline to a report.

The CLI side of :mod:`histact.study`: reads the config, applies the command-line overrides,
runs the study and prints one line per subject and trial as they finish.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from histact.errors import HistactError
from histact.incremental import STAGES
from histact.resources import DEFAULT_STUDY_CONFIG as DEFAULT_CONFIG

log = logging.getLogger(__name__)
EXECUTORS = ("process", "thread", "serial", "dask")  # histact.study.EXECUTORS


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "study",
        help="run subjects through import, EMG, scale, IK, ID, SO, history and compare to a report",
        description=(
            "Run a whole study as Kosterina et al. (2013): per subject, import every C3D "
            "trial, normalize the EMG over the MVIC and movement trials, scale the model from "
            "the static trial (or, without one, the quiet standing at the start of a movement "
            "trial); per movement trial, inverse "
            "kinematics, inverse dynamics (plates assigned to the feet), static optimization "
            "with EMG-bounded activations, the history plug-in, and the RMSE of EMG - A and "
            "EMG - A_mod; then a report: report.html, one self-contained page to open offline, "
            "print or send (figures inline), with its CSV tables and SVG figures beside it "
            "(PNGs too with [report] png). "
            "Trials run in parallel (process pool, or Dask with --dask); on a terminal a "
            "progress bar shows the subjects and trials done and the time left (not with -q)."
        ),
        epilog=(
            "Outputs: DIR/<subject>/<trial>/ (markers.trc, grf.mot, emg.sto, ik.mot, id.sto, "
            "id_loads.xml, so/, history/: OpenSim files), DIR/<subject>/model/<subject>.osim, "
            "DIR/report/ (report.html, results.csv, summary.csv, subjects.csv, diagnostics.csv, "
            "failed.csv, figures/, report.md), DIR/study.json (every parameter, each trial's "
            "status, stage, error and timings) and DIR/study.log (every message). "
            "Reruns are incremental: a stage whose inputs (by content), settings and histact "
            "version are those recorded in DIR (stages.json in each folder) is not run again, "
            "so changing [history] reruns only history, compare and the report; --force "
            "reruns everything or one stage and what depends on it; a trial's folder is "
            "replaced only when the trial ends, so an interrupted run loses only the trials "
            "under way (--resume continues it). "
            "A failing trial is recorded and the others go on. Exit code: 0 when every trial "
            "succeeded; 0 with a warning on stderr when some failed but at least one "
            "succeeded; 1 when none succeeded; 2 for a bad config, model, muscle map or "
            "plug-in (nothing run)."
        ),
    )
    parser.add_argument(
        "config",
        nargs="?",
        type=Path,
        default=None,
        metavar="CONFIG.toml",
        help="study config (default: configs/study_default.toml; with --resume: the config the "
        "interrupted run recorded)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--subjects",
        type=int,
        metavar="N",
        help="number of synthetic subjects (overrides subjects.n; synthetic source only; "
        "default: the config's subjects.n)",
    )
    parser.add_argument(
        "--input",
        type=Path,
        metavar="FOLDER",
        help="analyse a folder of C3D files, FOLDER/<subject>/<trial>.c3d, instead of the "
        "config's subjects (default: the config's [subjects]); with FOLDER/session.toml, its "
        "subjects, static, MVIC and movement trials and their kinds (docs/sessions.md)",
    )
    parser.add_argument(
        "--dask",
        nargs="?",
        const="",
        default=None,
        metavar="ADDRESS",
        help="run on Dask distributed: the scheduler at ADDRESS, or a LocalCluster when no "
        "address is given (default: the config's run.executor)",
    )
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        help="how trials run (overrides run.executor; default: the config's, 'process')",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="parallel workers (overrides run.workers; default: the config's, 0 = one per CPU)",
    )
    parser.add_argument(
        "--force",
        nargs="?",
        action="append",
        const="all",
        choices=("all", *STAGES),
        metavar="STAGE",
        help="run stages again even where their recorded outputs are up to date: every stage "
        f"(no STAGE), or STAGE and every stage downstream of it ({', '.join(STAGES)}); "
        "may be repeated (default: none, every stage whose outputs are up to date is reused)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the study interrupted in DIR with the config it recorded (study.json): "
        "finished trials are kept, the trials that were under way are redone",
    )
    parser.set_defaults(handler=run)


def _fork_server_early(args: argparse.Namespace) -> None:
    """A rerun into ``--out`` (its study.json there) on the default process pool: the fork
    server started before the study's modules are imported (histact.study's
    ``_fork_server_early``, half a second sooner), unless it resumes or forces a stage before
    history (its tasks need IK, ID and SO: the pool starts the server with those)."""
    from histact.incremental import RERUN_STAGES, forced_stages

    if args.resume or args.dask is not None or args.executor not in (None, "process"):
        return
    if not (args.out / "study.json").is_file():
        return
    forced = forced_stages(args.force)
    if forced and not forced <= RERUN_STAGES:
        return
    from histact.processes import start_rerun_fork_server

    start_rerun_fork_server()


def run(args: argparse.Namespace) -> int:
    _fork_server_early(args)
    try:
        return _run(args)
    finally:
        from histact.processes import stop_unused_fork_server

        stop_unused_fork_server()  # a study that failed before its tasks, or ran none


def _run(args: argparse.Namespace) -> int:
    from histact.session import base_config, read_session, session_file
    from histact.study import read_config, resume_config, run_study

    if args.resume:
        for given, option in ((args.config, "CONFIG.toml"), (args.subjects, "--subjects"),
                              (args.input, "--input")):  # fmt: skip
            if given is not None:
                raise HistactError(
                    option, "does not go with --resume (the interrupted run's config is used)"
                )
        config = resume_config(args.out)
    else:
        config = read_config(args.config if args.config is not None else DEFAULT_CONFIG)
    if args.subjects is not None:
        if args.subjects < 1:
            raise HistactError("--subjects", f"must be at least 1, not {args.subjects}")
        if args.input is not None or config.subjects.source != "synthetic":
            raise HistactError("--subjects", "only applies to synthetic subjects")
        config = config.replace("subjects", n=args.subjects)
    if args.input is not None:
        config = config.replace("subjects", source="folder", folder=str(args.input.resolve()))
        session = session_file(args.input)
        if session is not None:  # FOLDER/session.toml: its name, config, model, pairs
            config = base_config(read_session(session), config)
    if args.executor is not None:
        config = config.replace("run", executor=args.executor)
    if args.dask is not None:
        config = config.replace("run", executor="dask", dask_address=args.dask)
    if args.workers is not None:
        if args.workers < 0:
            raise HistactError("--workers", f"must be >= 0, not {args.workers}")
        config = config.replace("run", workers=args.workers)

    result = run_study(config, args.out, force=args.force, resume=args.resume)
    ok, failed = result.succeeded, result.failed
    log.info(
        f"study {config.name}: {len(ok)} of {len(result.trials)} trial(s) succeeded; report in "
        f"{args.out / 'report'} ({len(result.report_files)} files), record {args.out}/study.json"
    )
    pooled = [row for row in result.summary if row.side == "both"]
    if any(row.design == "paper" for row in pooled):
        log.info(
            "  design paper, the reference study's (circular: each A bounded by the EMG it is "
            "compared with; sign agreement near 1 = fixed in advance; the test is in "
            "report/stats.csv and evaluation.md):"
        )
    for row in pooled:
        signs = (
            "" if math.isnan(row.sign_agreement_mean)
            else f", sign agreement {row.sign_agreement_mean:.2f}"
        )  # fmt: skip
        log.info(
            f"  {row.movement} {row.paper}: RMSE A {row.rmse_A_mean:.4f}, A_mod "
            f"{row.rmse_Amod_mean:.4f} (n = {row.n}, A_mod closer in {row.n_improved}{signs})"
        )
    if failed and ok:
        log.warning(
            f"{len(failed)} trial(s) failed (see {args.out}/report/failed.csv): "
            + "; ".join(f"{t['subject']} {t['trial']} at {t['stage']}" for t in failed)
        )
    elif not ok:
        log.error("no trial succeeded (see study.json)")
    return result.exit_code
