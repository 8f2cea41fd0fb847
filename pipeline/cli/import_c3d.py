"""``histact import TRIAL.c3d --out DIR``: the CLI side of :mod:`histact.importer`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from histact.frames import DEFAULT_ROTATION, ROTATIONS
from histact.importer import PLACEHOLDER_BODY, import_trial, write_imported_trial
from histact.io.c3d import UNLOADED_BELOW_NEWTONS, read_c3d
from histact.measured_loads import read_measured_loads


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import",
        help="turn a C3D trial into OpenSim files (markers.trc, grf.mot, grf.xml, analog.sto)",
        description=(
            "Read a C3D file (markers, force plates of type 2 or 4, analog channels) with ezc3d, "
            "as OpenSim 4's C3DFileAdapter does, and write DIR/markers.trc (metres), "
            "DIR/grf.mot (per plate n: n_ground_force_v*, the force in N; n_ground_force_p*, "
            "the centre of pressure in m; n_ground_torque_*, the free moment in N·m; at the "
            "analog rate), DIR/grf.xml (OpenSim ExternalLoads for grf.mot), DIR/analog.sto "
            "(every analog channel, raw, in the C3D's units) and DIR/trial.json (rates, units, "
            "labels, plates, rotation, parameters, source file, histact version)."
        ),
        epilog=(
            f"grf.xml names the body each plate acts on as {PLACEHOLDER_BODY!r}: replace it "
            "(e.g. calcn_r / calcn_l) before running OpenSim inverse dynamics; histact id and "
            "so assign such plates to the feet (--loads auto, or --loads DIR/grf.xml, which "
            "also applies the measured loads). "
            "While a plate is unloaded (upward vertical force at or below --unloaded-below), "
            "its centre of pressure and free moment are written as 0. A missing, truncated or "
            "non-C3D file writes nothing and exits with code 2."
        ),
    )
    parser.add_argument("trial", type=Path, metavar="TRIAL.c3d", help="the C3D file to import")
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="directory for the output files"
    )
    parser.add_argument(
        "--frame",
        choices=("model", "lab"),
        default="model",
        help="model: rotate into OpenSim's Y-up frame with --rotation (default); "
        "lab: keep the C3D's lab frame",
    )
    parser.add_argument(
        "--rotation",
        choices=sorted(ROTATIONS),
        default=DEFAULT_ROTATION,
        help="lab-to-model rotation for --frame model (default %(default)s: Vicon Z-up to "
        "OpenSim Y-up, lab (x, y, z) -> model (x, z, -y))",
    )
    parser.add_argument(
        "--unloaded-below",
        type=float,
        default=UNLOADED_BELOW_NEWTONS,
        metavar="NEWTONS",
        help="vertical force (N) at or below which a plate counts as unloaded "
        "(default %(default)s)",
    )
    parser.add_argument(
        "--measured-loads",
        type=Path,
        metavar="SPEC.toml",
        help="non-plate loads from analog channels (a strap's load cell, a hand-held weight): "
        "[[load]] entries with name, channels, scale, offset, direction, frame (body|lab), "
        "body and point; written as <name>_load_v*/_load_p* columns of grf.mot and "
        "ExternalForces of grf.xml (see histact.measured_loads)",
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    trial = read_c3d(
        args.trial,
        frame=args.frame,
        rotation=args.rotation,
        unloaded_below_newtons=args.unloaded_below,
    )
    measured = () if args.measured_loads is None else read_measured_loads(args.measured_loads)
    imported = import_trial(trial, measured_loads=measured)
    written = write_imported_trial(args.out, imported)
    for note in trial.warnings:
        print(f"warning: {args.trial}: {note}", file=sys.stderr)
    print(
        f"imported {args.trial}: {len(trial.markers.labels)} markers × {len(trial.markers.time)}"
        f" frames at {trial.point_rate:g} Hz, {len(trial.plates)} force plates and "
        f"{len(trial.analog.labels)} analog channels at {trial.analog_rate:g} Hz "
        f"({trial.frame} frame, rotation {trial.rotation.name})"
    )
    for path in written:
        print(f"  wrote {path}")
    return 0
