"""``histact ik``: joint coordinates from marker trajectories, as OpenSim's
InverseKinematicsTool computes them (:mod:`histact.stages.ik`).

``histact ik --model M.osim --markers X.trc --out ik.mot [options]`` writes ``ik.mot``,
``ik_marker_errors.sto`` beside it and ``ik.mot.json`` (the provenance record), all or none.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import model_option, out_file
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
            "marker_error_RMS, marker_error_max per frame, m) and OUT.json, all or none. "
            "Without --weights every model marker weighs 1. Model markers the marker file "
            "lacks, or holds no position of, are skipped with a warning (as OpenSim's IK skips "
            "them) and listed in OUT.json. Weights naming an unknown coordinate or an empty "
            "--time range is an error (exit code 2, nothing written)."
        ),
    )
    model_option(parser)
    parser.add_argument(
        "--markers",
        type=Path,
        required=True,
        metavar="X.trc",
        help="measured marker trajectories (.trc, in the model's frame; missing = blank/NaN)",
    )
    parser.add_argument(
        "--coordinate-file",
        type=Path,
        metavar="q.mot",
        help="coordinate file (.mot/.sto) for coordinate tasks whose value_type is from_file, "
        "as the IK tool's coordinate_file: a quintic spline through its rows (OpenSim's "
        "GCVSplineSet(5)) at the marker times, which it must cover (default: none)",
    )
    out_file(parser, "ik.mot", "the motion file to write")
    add_arguments(parser, IKSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from histact.stages import ik

    settings = from_arguments(args, IKSettings)
    inputs = ik.IKInputs(args.model, args.markers, coordinates=args.coordinate_file)
    result = ik.run(inputs, settings)
    out = Path(args.out)
    result.write(out.parent, out.name)
    for warning in result.warnings:
        log.warning(f"{args.markers}: {warning}")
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
