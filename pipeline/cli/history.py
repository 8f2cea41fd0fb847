"""``histact history``: run a history plug-in on static-optimization results.

On histact's own output::

    histact history --so DIR --plugin NAME [--param key=value ...] --out DIR

On OpenSim's StaticOptimization + MuscleAnalysis output, unchanged::

    histact history --opensim-so PREFIX --muscle-analysis DIR --plugin NAME ... --out DIR
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.settings import add_arguments, from_arguments
from histact.stages.history import HistorySettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "history",
        help="correct static-optimization activations for muscle history (a plug-in)",
        description=(
            "Run a history plug-in (see `histact plugins list`) on a trial's static-"
            "optimization results and write the corrected activation and force. Input is "
            "either histact's static-optimization output directory (--so: activation.sto, "
            "force.sto, muscle_states.sto) or OpenSim's StaticOptimization files "
            "(--opensim-so PREFIX: PREFIX_StaticOptimization_activation.sto and "
            "PREFIX_StaticOptimization_force.sto) with the MuscleAnalysis of the same run "
            "(--muscle-analysis: *_MuscleAnalysis_FiberLength.sto, _FiberVelocity.sto, "
            "_PennationAngle.sto, _Length.sto; run with "
            "solve_for_equilibrium_for_auxiliary_states=true)."
        ),
        epilog=(
            "Outputs in --out, a column per muscle: activation_mod.sto (A_mod, clipped to "
            "[0, 1]), dF_mod.sto (N), work.sto (J), force_total.sto (N), any extra tables of "
            "the plug-in, and plugin.json (plug-in, version, citation, every parameter value, "
            "clip fractions and counts per muscle, input files). Parameters: "
            "--param NAME=VALUE for all muscles, --param NAME.<muscle>=VALUE for one muscle "
            "where the plug-in allows it, e.g. --param K_hist=10 --param K_hist.med_gas_r=5. "
            "Everything is computed before anything is written; on bad input nothing is "
            "written and the command exits with code 2."
        ),
    )
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--so", type=Path, metavar="DIR", help="histact static-optimization output directory"
    )
    source.add_argument(
        "--opensim-so",
        metavar="PREFIX",
        help="path prefix of OpenSim's <PREFIX>_StaticOptimization_activation.sto/_force.sto",
    )
    parser.add_argument(
        "--muscle-analysis",
        type=Path,
        metavar="DIR",
        help="directory (or path prefix) of the OpenSim MuscleAnalysis outputs of the same "
        "run; required with --opensim-so (default: none)",
    )
    parser.add_argument(
        "--repair-muscle-analysis",
        action="store_true",
        help="interpolate, instead of refusing, frames where OpenSim's MuscleAnalysis fiber "
        "equilibrium failed (|fiber velocity| > 10 m/s); the repair is noted in plugin.json",
    )
    add_arguments(parser, HistorySettings)
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a plug-in parameter (repeatable); unset parameters take their defaults "
        "(histact plugins list shows them)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from histact.stages import history

    settings = history.settings_with(args.param, from_arguments(args, HistorySettings))
    inputs = history.HistoryInputs(
        so=args.so,
        opensim_so=args.opensim_so,
        muscle_analysis=args.muscle_analysis,
        repair=args.repair_muscle_analysis,
    )
    result = history.run(inputs, settings)
    written = result.write(args.out)
    solution = result.solution
    clipped = {m: f for m, f in solution.clip_fraction.items() if f > 0}
    summary = ", ".join(f"{m} {100 * f:.1f}%" for m, f in clipped.items()) or "none"
    log.info(
        f"{solution.plugin} {solution.version}: {len(solution.time)} frames × "
        f"{len(solution.muscles)} muscles -> {args.out} ({', '.join(p.name for p in written)}); "
        f"clipped A_mod: {summary}"
    )
    return 0
