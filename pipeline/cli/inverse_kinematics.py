"""``histact ik``: joint coordinates from marker trajectories, as OpenSim's
InverseKinematicsTool computes them (:mod:`histact.stages.ik`).

``histact ik --model M.osim --markers X.trc --out ik.mot [options]`` writes ``ik.mot``,
``ik_marker_errors.sto`` and ``ik_setup.xml`` (the OpenSim setup that reproduces the run)
beside it and ``ik.mot.json`` (the provenance record), all or none. ``histact ik --setup
SETUP.xml`` runs an OpenSim InverseKinematicsTool setup alone (options override it).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import from_setup, model_option, out_file, required, setup_option
from histact.settings import add_arguments, from_arguments
from histact.stages.ik import IKSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "ik",
        help="inverse kinematics: joint coordinates from marker trajectories",
        description=(
            "Inverse kinematics as OpenSim's InverseKinematicsTool: for every frame, the "
            "coordinates minimising the weighted sum of squared distances between the model's "
            "markers and the measured ones (normalised by the frame's total marker weight), "
            "plus any coordinate tasks; markers missing (NaN) in a frame are left out of that "
            "frame; clamped coordinates stay within their range, locked ones at their default. "
            "The whole trial is solved at once (vectorised Levenberg-Marquardt with analytic "
            "Jacobians, each frame warm-started from solved neighbouring frames)."
        ),
        epilog=(
            "Writes OUT (.mot, degrees), <OUT stem>_marker_errors.sto (total_squared_error, "
            "marker_error_RMS, marker_error_max per frame, m), <OUT stem>_setup.xml (an "
            "InverseKinematicsTool setup with which OpenSim 4 reproduces the run, writing "
            "<OUT stem>_opensim.mot) and OUT.json, all or none. With --setup, the setup's "
            "model_file, marker_file, coordinate_file, IKTaskSet (the weights) and time_range "
            "are used unless an option gives them, and OUT defaults to its output_motion_file. "
            "Without --weights every model marker weighs 1. Model markers the marker file "
            "lacks, or holds no position of, are skipped with a warning (as OpenSim's IK skips "
            "them) and listed in OUT.json. Weights naming an unknown coordinate or an empty "
            "--time range is an error (exit code 2, nothing written)."
        ),
    )
    setup_option(parser, "InverseKinematicsTool", "model, marker file, coordinate file, tasks "
                 "and time range")  # fmt: skip
    model_option(parser, required=False)
    parser.add_argument(
        "--markers",
        type=Path,
        metavar="X.trc",
        help="measured marker trajectories (.trc, in the model's frame; missing = blank/NaN; "
        "default: the setup's marker_file)",
    )
    parser.add_argument(
        "--coordinate-file",
        type=Path,
        metavar="q.mot",
        help="coordinate file (.mot/.sto) for coordinate tasks whose value_type is from_file, "
        "as the IK tool's coordinate_file: a quintic spline through its rows (OpenSim's "
        "GCVSplineSet(5)) at the marker times, which it must cover (default: none)",
    )
    out_file(parser, "ik.mot", "the motion file to write", "the setup's output_motion_file")
    add_arguments(parser, IKSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from histact.errors import HistactError
    from histact.stages import ik

    out = args.out
    if args.setup is not None:
        from histact.io.opensim_setup import read_ik_setup

        options = {"model": "model", "markers": "markers", "coordinates": "coordinate_file"}
        inputs, (settings,) = from_setup(args, ik, options, (IKSettings,))
        out = out or read_ik_setup(args.setup).output_motion_file
        if out is None:
            raise HistactError(args.setup, "names no output_motion_file: give --out")
    else:
        required(args, "model", "markers", "out")
        settings = from_arguments(args, IKSettings)
        inputs = ik.IKInputs(args.model, args.markers, coordinates=args.coordinate_file)
    result = ik.run(inputs, settings)
    out = Path(out)
    result.write(out.parent, out.name)
    for warning in result.warnings:
        log.warning(f"{inputs.markers}: {warning}")
    solution = result.solution
    log.info(
        f"wrote {out}: {len(solution.coordinate_names)} coordinates × {len(solution.time)} "
        f"frames; marker error RMS mean {1000 * np.mean(solution.marker_error_rms):.2f} mm, "
        f"max {1000 * np.max(solution.marker_error_max):.2f} mm "
        f"({ik.marker_errors_name(out.name)})"
    )
    if solution.markers_ignored:
        log.info(f"  markers not in the model, ignored: {', '.join(solution.markers_ignored)}")
    not_converged = int(np.sum(solution.status != "converged"))
    if not_converged:
        log.warning(f"{not_converged} frame(s) did not converge (see {out}.json)")
    return 0
