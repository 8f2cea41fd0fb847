"""``histact ik``: joint coordinates from marker trajectories, as OpenSim's
InverseKinematicsTool computes them (:mod:`histact.algorithms.inverse_kinematics`).

``histact ik --model M.osim --markers X.trc --out ik.mot [--weights FILE] [--time A B]``
writes three files, all or none:

* ``ik.mot``: every coordinate of the model, rotational ones in degrees (``inDegrees=yes``),
  as OpenSim's IK writes its motion;
* ``ik_marker_errors.sto`` (``<out stem>_marker_errors.sto``, beside it): per frame the total
  squared marker error, its RMS and the largest marker error (m), as OpenSim's
  ``_ik_marker_errors.sto``;
* ``ik.mot.json``: the inputs (paths and SHA-256), every parameter, the markers tracked,
  ignored and unused, and the frames that did not converge.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from histact import __version__
from histact.algorithms.inverse_kinematics import (
    CONVERGED,
    IKTasks,
    inverse_kinematics,
    read_ik_tasks,
)
from histact.errors import HistactError
from histact.io.atomic import file_record, write_together
from histact.io.sto import read_sto, write_sto
from histact.io.trc import read_trc
from histact.model.osim import load_model
from histact.resources import model_argument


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
    parser.add_argument(
        "--model",
        type=model_argument,
        required=True,
        metavar="M.osim",
        help="the OpenSim 4.x model, or 'default' (configs/models/default.osim)",
    )
    parser.add_argument(
        "--markers",
        type=Path,
        required=True,
        metavar="X.trc",
        help="measured marker trajectories (.trc, in the model's frame; missing = blank/NaN)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="ik.mot", help="the motion file to write"
    )
    parser.add_argument(
        "--weights",
        type=Path,
        metavar="FILE",
        help="marker weights and coordinate tasks: an OpenSim IK task set or IK setup (.xml), "
        "or a TOML file with [markers] and [coordinates.<name>] tables",
    )
    parser.add_argument(
        "--coordinates",
        type=Path,
        metavar="q.mot",
        help="coordinate file (.mot/.sto) for coordinate tasks whose value_type is from_file, "
        "as the IK tool's coordinate_file: a quintic spline through its rows (OpenSim's "
        "GCVSplineSet(5)) at the marker times, which it must cover",
    )
    parser.add_argument(
        "--time",
        type=float,
        nargs=2,
        metavar=("A", "B"),
        help="solve only the frames from A to B seconds (inclusive)",
    )
    parser.add_argument(
        "--max-iterations",
        type=int,
        default=100,
        help="Levenberg-Marquardt iterations per frame and pass (default 100)",
    )
    parser.add_argument(
        "--step-tolerance",
        type=float,
        default=1e-5,
        help="a frame has converged when no coordinate moves more than this in a step "
        "(rad or m; default 1e-5)",
    )
    parser.set_defaults(handler=run)


def marker_errors_path(out: Path) -> Path:
    """Where the marker errors of motion ``out`` go: ``<stem>_marker_errors.sto`` beside it."""
    return out.with_name(f"{out.stem}_marker_errors.sto")


def run(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    if not model.markers:
        raise HistactError(args.model, "the model has no markers")
    markers = read_trc(args.markers)
    tasks = read_ik_tasks(args.weights) if args.weights else IKTasks({})
    coordinate_values = read_sto(args.coordinates) if args.coordinates else None
    if args.max_iterations < 1 or not args.step_tolerance > 0:
        raise HistactError(None, "--max-iterations and --step-tolerance must be > 0")
    result = inverse_kinematics(
        model,
        markers,
        weights=tasks.marker_weights,
        coordinate_tasks=tasks.coordinate_tasks,
        time_range=tuple(args.time) if args.time else None,
        coordinate_values=coordinate_values,
        max_iterations=args.max_iterations,
        step_tolerance=args.step_tolerance,
        source=args.markers,
        weights_source=args.weights,
        coordinates_source=args.coordinates,
    )
    out = Path(args.out)
    errors_path = marker_errors_path(out)
    not_converged = np.flatnonzero(result.status != CONVERGED)
    record = {
        "command": "ik",
        "histact_version": __version__,
        "model": file_record(args.model),
        "markers": file_record(args.markers),
        "weights": file_record(args.weights),
        "coordinates": file_record(args.coordinates),
        "parameters": result.parameters,
        "frames": len(result.time),
        "time": [float(result.time[0]), float(result.time[-1])],
        "markers_tracked": dict(
            zip(result.marker_names, map(float, result.marker_weights), strict=True)
        ),
        "markers_ignored_not_in_model": list(result.markers_ignored),
        "model_markers_unused": list(result.model_markers_unused),
        "model_markers_absent": list(result.markers_absent),
        "warnings": list(result.warnings),
        "tasks_not_applied": list(tasks.not_applied),
        "coordinate_tasks": [
            {"name": t.name, "weight": t.weight, "value_type": t.value_type, "value": t.value}
            for t in result.coordinate_tasks
        ],
        "marker_error_rms_m": {
            "mean": float(np.mean(result.marker_error_rms)),
            "max": float(np.max(result.marker_error_rms)),
        },
        "marker_error_max_m": float(np.max(result.marker_error_max)),
        "frames_not_converged": {
            f"{result.time[i]:.6g}": str(result.status[i]) for i in not_converged
        },
        "outputs": {"motion": str(out), "marker_errors": str(errors_path)},
    }
    text = json.dumps(record, indent=2, allow_nan=False) + "\n"
    motion, errors = result.coordinates_table(), result.marker_errors_table()
    write_together(
        {
            out: lambda path: write_sto(path, motion),
            errors_path: lambda path: write_sto(path, errors),
            Path(f"{out}.json"): lambda path: path.write_text(text, encoding="utf-8"),
        }
    )
    print(
        f"wrote {out}: {len(result.coordinate_names)} coordinates × {len(result.time)} frames; "
        f"marker error RMS mean {1000 * np.mean(result.marker_error_rms):.2f} mm, "
        f"max {1000 * np.max(result.marker_error_max):.2f} mm ({errors_path.name})"
    )
    if result.markers_ignored:
        print(f"  markers not in the model, ignored: {', '.join(result.markers_ignored)}")
    for warning in result.warnings:
        print(f"warning: {args.markers}: {warning}", file=sys.stderr)
    if not_converged.size:
        print(f"  {not_converged.size} frame(s) did not converge (see {out}.json)")
    return 0
