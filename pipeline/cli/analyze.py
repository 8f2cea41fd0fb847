"""``histact analyze ANALYSIS``: what a model does along a motion, as OpenSim's analyses.

* ``markers``: ``histact analyze markers --model M.osim --coordinates q.mot --out
  markers.trc``: the model's markers along the motion (where OpenSim would place them), in m,
  plus ``markers.trc.json`` recording the inputs and parameters.
* ``muscles``: ``histact analyze muscles --model M.osim --coordinates q.mot --out DIR``, as
  OpenSim's MuscleAnalysis: ``DIR/length.sto``, ``DIR/lengthening_speed.sto`` and
  ``DIR/moment_arm_<coordinate>.sto`` for every coordinate some muscle crosses, plus
  ``DIR/muscles.json`` (:mod:`histact.model.paths`).

Coordinates come from a .mot/.sto file whose columns are named by coordinate
(``knee_angle_r``) or by OpenSim 4 state path (``/jointset/knee_r/knee_angle_r/value``);
rotational coordinates are converted from degrees when the header says ``inDegrees=yes``
(``--in-degrees yes|no`` overrides the header).
A coordinate the file lacks stays at its default value (dependent coordinates follow their
coupler constraints), as in OpenSim.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from histact import __version__
from histact.errors import HistactError
from histact.io.atomic import atomic_write, file_record, staged_directory
from histact.io.sto import read_sto, write_sto
from histact.io.trc import write_trc
from histact.model.kinematics import coordinates_from_table, marker_table, match_coordinate_columns
from histact.model.osim import load_model
from histact.model.paths import SPLINE_DEGREES, muscle_paths, spline_speeds
from histact.resources import model_argument
from histact.tables import TimeSeriesTable


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "analyze",
        help="a model along a motion: markers, or muscle lengths, speeds and moment arms",
        description=(
            "Run one analysis of a model along a coordinate trajectory (.mot/.sto), as OpenSim's "
            "analyses do, on the whole trial at once."
        ),
    )
    analyses = parser.add_subparsers(dest="analysis", metavar="ANALYSIS")
    parser.set_defaults(handler=lambda args: _missing_analysis(parser))
    _register_markers(analyses)
    _register_muscles(analyses)


def _missing_analysis(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _add_model_and_coordinates(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--model",
        type=model_argument,
        required=True,
        metavar="M.osim",
        help="the OpenSim 4.x model, or 'default' (configs/models/default.osim)",
    )
    parser.add_argument(
        "--coordinates",
        type=Path,
        required=True,
        metavar="q.mot",
        help="coordinate trajectory: columns named by coordinate or by "
        "/jointset/<joint>/<coordinate>/value",
    )
    parser.add_argument(
        "--in-degrees",
        choices=("file", "yes", "no"),
        default="file",
        help="whether rotational coordinates in the file are in degrees: 'file' (default) "
        "follows the file's inDegrees header line as the .sto reader interprets it; "
        "'yes'/'no' override it (e.g. for an old SIMM-format .mot without inDegrees)",
    )


def _register_markers(analyses: argparse._SubParsersAction) -> None:
    parser = analyses.add_parser(
        "markers",
        help="the model's markers along a motion, as a .trc file (m)",
        description=(
            "Place the model's markers for every frame of the coordinate file and write them "
            "as a .trc file in metres (what OpenSim puts at each marker for those coordinates), "
            "with OUT.json beside it recording the model, the coordinate file, the "
            "coordinates that were missing (left at their default values) and the histact "
            "version."
        ),
        epilog="Coordinates missing from the file stay at their default values; a file that "
        "names no coordinate of the model is an error (exit code 2, nothing written).",
    )
    _add_model_and_coordinates(parser)
    parser.add_argument(
        "--out", type=Path, required=True, metavar="markers.trc", help="the .trc file to write"
    )
    parser.set_defaults(handler=run_markers)


def read_motion(args: argparse.Namespace, model):
    """The coordinates file as frames × coordinates (SI), its table, and the independent
    coordinates it does not give (held at their defaults)."""
    table = read_sto(args.coordinates)
    if args.in_degrees != "file":
        table = dataclasses.replace(table, in_degrees=args.in_degrees == "yes")
    Q = coordinates_from_table(model, table, source=args.coordinates)
    found = match_coordinate_columns(model, table.labels)
    missing = [
        c.name for i, c in enumerate(model.coordinates) if i not in found and not model.dependent[i]
    ]
    return Q, table, missing


def run_markers(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    if not model.markers:
        raise HistactError(args.model, "the model has no markers")
    Q, table, missing = read_motion(args, model)
    markers = marker_table(model, Q, table.time)
    record = {
        "analysis": "markers",
        "histact_version": __version__,
        "model": file_record(args.model),
        "coordinates": file_record(args.coordinates),
        "parameters": {
            "units": "m",
            "in_degrees": args.in_degrees,
            "rotations_read_in_degrees": bool(table.in_degrees),
        },
        "frames": len(markers.time),
        "markers": list(markers.labels),
        "coordinates_missing_set_to_default": missing,
    }
    text = json.dumps(record, indent=2) + "\n"
    write_trc(args.out, markers, units="m")
    with atomic_write(f"{args.out}.json", "w", encoding="utf-8") as handle:
        handle.write(text)
    print(
        f"wrote {args.out}: {len(markers.labels)} markers × {len(markers.time)} frames"
        + (f" ({len(missing)} coordinates missing, left at default)" if missing else "")
    )
    return 0


#: The record ``analyze muscles`` writes beside its tables.
MUSCLES_RECORD = "muscles.json"


def _register_muscles(analyses: argparse._SubParsersAction) -> None:
    parser = analyses.add_parser(
        "muscles",
        help="muscle-tendon lengths, lengthening speeds and moment arms along a motion",
        description=(
            "OpenSim's MuscleAnalysis of a coordinate trajectory, on the whole trial at once: "
            "DIR/length.sto (muscle-tendon length per muscle, m), DIR/lengthening_speed.sto "
            "(dL/dt, m/s, > 0 lengthening) and DIR/moment_arm_<coordinate>.sto for every "
            "coordinate some muscle crosses (m, or m/m for a translational coordinate; "
            "OpenSim's computeMomentArm), each with a column per muscle, plus "
            "DIR/muscles.json recording the inputs, the parameters and the files. The "
            "coordinate speeds come from an interpolating spline of each coordinate over "
            "time, by default the natural quintic spline, which is what OpenSim's AnalyzeTool "
            "differentiates (its GCVSplineSet of degree 5 with zero error variance)."
        ),
        epilog="Every output is computed before any file is written; each file is written "
        "whole or not at all. Coordinates missing from the file stay at their default values "
        "(speed 0); a file naming no coordinate of the model, a model without muscles, "
        "non-finite coordinate values or too few frames for the spline are errors (exit code "
        "2, nothing written).",
    )
    _add_model_and_coordinates(parser)
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="the directory to write into"
    )
    parser.add_argument(
        "--spline-degree",
        type=int,
        choices=SPLINE_DEGREES,
        default=5,
        help="degree of the interpolating spline the coordinate speeds are taken from: 5 "
        "(default; natural quintic, as OpenSim's AnalyzeTool), 3 (natural cubic) or 1 "
        "(piecewise linear)",
    )
    parser.set_defaults(handler=run_muscles)


def run_muscles(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    if not model.muscles:
        raise HistactError(args.model, "the model has no muscles")
    Q, table, missing = read_motion(args, model)
    independent = ~model.dependent
    if not np.isfinite(Q[:, independent]).all():
        raise HistactError(args.coordinates, "the coordinates hold NaN or infinite values")
    try:
        speeds = spline_speeds(table.time, Q[:, independent], args.spline_degree)
    except ValueError as exc:
        raise HistactError(args.coordinates, str(exc)) from None
    paths = muscle_paths(model, Q, speeds)

    time = np.asarray(table.time, dtype=float)
    muscles = paths.muscles
    tables = {
        "length.sto": TimeSeriesTable(time, muscles, paths.length, "Length"),
        "lengthening_speed.sto": TimeSeriesTable(time, muscles, paths.speed, "LengtheningSpeed"),
    }
    crossed = [k for k in range(len(model.coordinates)) if paths.crossed[:, k].any()]
    for k in crossed:
        name = model.coordinate_names[k]
        tables[f"moment_arm_{name}.sto"] = TimeSeriesTable(
            time, muscles, paths.moment_arms[:, :, k], f"MomentArm_{name}"
        )
    record = {
        "analysis": "muscles",
        "histact_version": __version__,
        "model": file_record(args.model),
        "coordinates": file_record(args.coordinates),
        "parameters": {
            "in_degrees": args.in_degrees,
            "rotations_read_in_degrees": bool(table.in_degrees),
            "spline_degree": args.spline_degree,
            "spline": "interpolating, natural end conditions (scipy make_interp_spline)",
            "units": {
                "length": "m",
                "lengthening_speed": "m/s",
                "moment_arm": "m (m/m for translational coordinates)",
            },
        },
        "frames": len(time),
        "muscles": list(muscles),
        "moment_arm_coordinates": [model.coordinate_names[k] for k in crossed],
        "files": sorted(tables),
        "coordinates_missing_set_to_default": missing,
    }
    with staged_directory(args.out) as staging:
        for name, table in tables.items():
            write_sto(staging / name, table)
        (staging / MUSCLES_RECORD).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(
        f"wrote {args.out}: lengths, lengthening speeds and moment arms about {len(crossed)} "
        f"coordinates for {len(muscles)} muscles × {len(time)} frames"
        + (f" ({len(missing)} coordinates missing, left at default)" if missing else "")
    )
    return 0
