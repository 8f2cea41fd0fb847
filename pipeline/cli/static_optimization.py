"""``histact so``: muscle activations by static optimization, the whole trial at once
(:mod:`histact.stages.so`).

``histact so --model M.osim --coordinates ik.mot --grf grf.mot [--loads grf.xml|auto]
[--emg emg.sto [--muscle-map MAP.toml]] [options] --out DIR`` writes ``DIR/activation.sto``,
``DIR/force.sto``, ``DIR/muscle_states.sto`` (read by ``histact history --so DIR``),
``DIR/reserves.sto``, ``DIR/so_setup.xml`` (the OpenSim setup that reproduces the run, with the
files it needs) and ``DIR/so_report.json``, all or nothing. ``histact so --setup SETUP.xml``
runs an OpenSim AnalyzeTool setup with a StaticOptimization analysis alone (options override
it).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import (
    coordinates_option,
    from_setup,
    grf_options,
    in_degrees,
    model_option,
    muscle_map_option,
    out_directory,
    required,
    setup_option,
)
from histact.settings import add_arguments, from_arguments
from histact.stages.id import IDSettings
from histact.stages.so import SOSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "so",
        help="static optimization: muscle activations from coordinates and ground reactions",
        description=(
            "Static optimization as OpenSim's StaticOptimization analysis (rigid tendon, "
            "active fiber force, cost sum of w*a^p plus reserve effort, muscle and reserve "
            "moments equal to the inverse-dynamics generalized forces on every free "
            "coordinate), solved for all frames at once. The coordinates are filtered and "
            "differentiated as 'histact id' does. Optional EMG bounds keep each mapped "
            "muscle's activation within its normalized EMG +- a band."
        ),
        epilog=(
            "Reserves (auto, none, or an OpenSim ForceSet .xml; residuals on the pelvis as "
            "OpenSim's reserve files have): each is an optimization variable costing "
            "control^p, force = control*optimal_force, as in OpenSim; reserves.sto holds each "
            "one's force or torque. Frames the bounds make infeasible are solved with "
            "emergency reserves and flagged; frames where a reserve on a muscle-crossed "
            "coordinate exceeds 1 N·m (N) are flagged too (so_report.json). Errors (exit 2, "
            "nothing written): a muscle in the EMG map that the model lacks, EMG not covering "
            "the trial, a coordinates file for another model. With --setup, the setup's "
            "model_file, coordinates_file, external_loads_file, force_set_files (the "
            "reserves: none without one), activation_exponent, time range and "
            "lowpass_cutoff_frequency_for_coordinates are used unless an option gives them, "
            "and DIR defaults to its results_directory; refused: replace_force_set, "
            "use_model_force_set or use_muscle_physiology false, a states_file. DIR also "
            "gets so_setup.xml, an AnalyzeTool setup with which OpenSim 4 reproduces the run "
            "(what OpenSim cannot do, the volume cost or EMG bounds, left out and said so)."
        ),
    )
    setup_option(
        parser,
        "AnalyzeTool (with a StaticOptimization analysis)",
        "model, coordinates, external loads, reserve file (force_set_files), activation "
        "exponent, time range and filter",
    )
    model_option(parser, required=False)
    coordinates_option(parser, required=False)
    grf_options(parser)
    parser.add_argument(
        "--emg",
        type=Path,
        metavar="emg.sto",
        help="normalized EMG (0..1, a column per channel, e.g. histact emg) bounding the mapped "
        "muscles' activations (default: none, no EMG bounds)",
    )
    muscle_map_option(parser)
    out_directory(parser, setup_default="the setup's results_directory")
    add_arguments(parser.add_argument_group("inverse dynamics"), IDSettings)
    add_arguments(parser.add_argument_group("static optimization"), SOSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from histact.stages import so

    out = args.out
    if args.setup is not None:
        from histact.io.opensim_setup import read_so_setup

        options = {"model": "model", "coordinates": "coordinates", "grf": "grf", "loads": "loads"}
        options |= {"emg": "emg", "muscle_map": "muscle_map"}
        inputs, (settings, id_settings) = from_setup(args, so, options, (SOSettings, IDSettings))
        inputs = dataclasses.replace(inputs, in_degrees=in_degrees(args))
        out = out or read_so_setup(args.setup).results_directory
    else:
        required(args, "model", "coordinates", "out")
        inputs = so.SOInputs(
            args.model,
            args.coordinates,
            args.grf,
            args.loads,
            emg=args.emg,
            muscle_map=args.muscle_map,
            in_degrees=in_degrees(args),
        )
        settings, id_settings = from_arguments(args, SOSettings), from_arguments(args, IDSettings)
    result = so.run(inputs, settings, id_settings)
    result.write(out)
    report = result.solution.report
    log.info(
        f"wrote {out}: {len(result.table.muscles)} muscles × {len(result.table.time)} "
        f"frames (peak activation {float(np.max(result.table.activation)):.3f}, "
        f"{report['timing']['total_s']:.3f} s)"
    )
    flagged = report["flagged_frames"]
    if flagged:
        shown = ", ".join(f"{f['time']:g} s ({'+'.join(f['reasons'])})" for f in flagged[:5])
        more = f" and {len(flagged) - 5} more" if len(flagged) > 5 else ""
        log.warning(f"flagged {len(flagged)} frame(s): {shown}{more}; see so_report.json")
    return 0
