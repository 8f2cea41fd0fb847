"""``histact import TRIAL.c3d --out DIR``: a C3D trial as OpenSim files
(:mod:`histact.stages.import_trial`)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.settings import add_arguments, from_arguments
from histact.stages.import_trial import ImportSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "import",
        help="turn a C3D trial into OpenSim files (markers.trc, grf.mot, analog.sto)",
        description=(
            "Read a C3D file (markers, force plates of types 1-4 in any unit the file declares, "
            "analog channels) with ezc3d, as OpenSim 4's C3DFileAdapter does, and write "
            "DIR/markers.trc (metres), DIR/grf.mot (per plate n: n_ground_force_v*, the force "
            "in N; n_ground_force_p*, the centre of pressure in m; n_ground_torque_*, the free "
            "moment in N·m; at the analog rate), DIR/analog.sto (every analog channel, raw, "
            "in the C3D's units) and "
            "DIR/trial.json (rates, units, labels, plates, rotation, subject mass and height "
            "when the C3D states them, parameters, source file, histact version); with "
            "--measured-loads also DIR/grf.xml (OpenSim ExternalLoads: the measured loads on "
            "their bodies, the plates to be assigned to the feet). DIR defaults to a folder "
            "named after the trial; a DIR holding another trial's import is refused."
        ),
        epilog=(
            "Which foot each plate pushes on changes during a trial: 'histact id' and 'histact "
            "so' (and 'histact study') assign each plate to the foot nearest its centre of "
            "pressure, frame by frame (--loads auto, the default with --grf; or --loads "
            "DIR/grf.xml, which also applies the measured loads), and write the ExternalLoads "
            "they used, with real bodies, that OpenSim's tools run. While a plate is "
            "unloaded (upward vertical force at or below --unloaded-below), its centre of "
            "pressure and free moment are written as 0. A missing, truncated or non-C3D file "
            "writes nothing and exits with code 2."
        ),
    )
    parser.add_argument("trial", type=Path, metavar="TRIAL.c3d", help="the C3D file to import")
    parser.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="directory for the output files (default: ./<trial>, named after the C3D file)",
    )
    parser.add_argument(
        "--measured-loads",
        type=Path,
        metavar="SPEC.toml",
        help="non-plate loads from analog channels (a strap's load cell, a hand-held weight): "
        "[[load]] entries with name, channels, scale, offset, direction, frame (body|lab), "
        "body and point; written as <name>_load_v*/_load_p* columns of grf.mot and "
        "ExternalForces of grf.xml (see histact.measured_loads; default: none)",
    )
    add_arguments(parser, ImportSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from histact.stages import import_trial

    settings = from_arguments(args, ImportSettings)
    result = import_trial.run(args.trial, settings, measured_loads=args.measured_loads)
    out = args.out if args.out is not None else Path(args.trial.stem)
    written = result.write(out)
    trial = result.imported.trial
    for note in result.warnings:
        log.warning(f"{args.trial}: {note}")
    log.info(
        f"imported {args.trial}: {len(trial.markers.labels)} markers × {len(trial.markers.time)}"
        f" frames at {trial.point_rate:g} Hz, {len(trial.plates)} force plates and "
        f"{len(trial.analog.labels)} analog channels at {trial.analog_rate:g} Hz "
        f"({trial.frame} frame, rotation {trial.rotation.name})"
    )
    for path in written:
        log.info(f"  wrote {path}")
    return 0
