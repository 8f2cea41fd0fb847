"""``histact id``: generalized forces (joint moments) from coordinates and ground reaction
forces, as OpenSim's InverseDynamicsTool computes them.

``histact id --model M.osim --coordinates ik.mot [--grf grf.mot] [--loads grf.xml|auto]
[--lowpass HZ] [--time A B] --out id.sto`` writes ``id.sto`` (OpenSim's layout and column
names, ``<coordinate>_moment`` / ``<coordinate>_force``) and ``id.sto.json`` recording the
inputs (paths and SHA-256), every parameter, the pelvis residuals and, with ``--loads auto``,
which foot each plate's loaded stretches went to. With ``--loads auto`` the loads it built are also
written, as ``<out stem>_loads.xml`` and ``<out stem>_loads.mot``, so OpenSim can reproduce
the run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from histact import __version__
from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
from histact.errors import HistactError
from histact.io.atomic import atomic_write, file_record, write_together
from histact.io.external_loads import read_external_loads, write_external_loads
from histact.io.sto import read_sto, write_sto
from histact.model.osim import load_model
from histact.resources import model_argument


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "id",
        help="inverse dynamics: joint moments from coordinates and ground reaction forces",
        description=(
            "Inverse dynamics as OpenSim's InverseDynamicsTool: the coordinates are optionally "
            "low-pass filtered (3rd-order Butterworth, forward and backward, after padding by "
            "reflection), then differentiated through natural quintic interpolating splines; "
            "recursive Newton-Euler with gravity and the external loads gives the "
            "generalized force of every coordinate (N·m or N). Model forces such as muscles "
            "are not applied. The pelvis (floating-base) residuals are reported on the "
            "terminal and in OUT.json."
        ),
        epilog=(
            "Loads: --loads FILE.xml reads an OpenSim ExternalLoads file whose identifiers "
            "name columns of --grf (or, without --grf, of the file's own <datafile>). "
            "--loads auto (the default when --grf is given) applies each plate, frame by "
            "frame while it is loaded (vertical force above 20 N), to the calcn* foot body "
            "nearest its centre of pressure; the ramps into and out of contact go with the "
            "nearest loaded frame. A GRF file that does not cover "
            "the motion's times, an ExternalForce naming a body the model lacks, or a "
            "coordinates file for another model is an error (exit code 2, nothing written)."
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
        "--coordinates",
        type=Path,
        required=True,
        metavar="ik.mot",
        help="coordinates (.mot/.sto, e.g. histact ik or OpenSim IK output): a column per "
        "coordinate of the model, named by coordinate or /jointset/<joint>/<coordinate>/value",
    )
    parser.add_argument(
        "--grf",
        type=Path,
        metavar="grf.mot",
        help="ground reaction forces (.mot/.sto: force, centre of pressure and free moment "
        "columns, as written by histact import or OpenSim); omit for no external loads",
    )
    parser.add_argument(
        "--loads",
        metavar="grf.xml|auto",
        help="OpenSim ExternalLoads .xml naming the body each force acts on, or 'auto' "
        "(default with --grf): apply each loaded plate to the foot nearest its centre of "
        "pressure, frame by frame",
    )
    parser.add_argument(
        "--lowpass",
        type=float,
        metavar="HZ",
        help="low-pass cut-off for the coordinates in Hz (OpenSim's "
        "lowpass_cutoff_frequency_for_coordinates; 6 is common for gait); default: no filter",
    )
    parser.add_argument(
        "--time",
        type=float,
        nargs=2,
        metavar=("A", "B"),
        help="write only the frames from A to B s (the filter and splines use the whole file)",
    )
    parser.add_argument(
        "--in-degrees",
        choices=("file", "yes", "no"),
        default="file",
        help="whether rotational coordinates in the file are in degrees: 'file' (default) "
        "follows its inDegrees header; 'yes'/'no' override it",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="id.sto", help="the .sto file to write"
    )
    parser.set_defaults(handler=run)


def read_loads_options(args: argparse.Namespace):
    """(loads, grf table, grf path) from --loads and --grf."""
    loads_option = args.loads if args.loads is not None else ("auto" if args.grf else None)
    grf_path = args.grf
    if loads_option is None:
        return None, None, None
    if loads_option == "auto":
        if grf_path is None:
            raise HistactError(None, "--loads auto needs --grf (the plates' data)")
        return "auto", read_sto(grf_path), grf_path
    loads = read_external_loads(loads_option)
    if grf_path is None:
        grf_path = loads.datafile_path(loads_option)
        if grf_path is None:
            raise HistactError(loads_option, "names no <datafile>; give the data with --grf")
        if not grf_path.is_file():
            raise HistactError(loads_option, f"its datafile {grf_path} does not exist; use --grf")
    return loads, read_sto(grf_path), grf_path


def run(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    coordinates = read_sto(args.coordinates)
    if args.in_degrees != "file":
        coordinates = dataclasses.replace(coordinates, in_degrees=args.in_degrees == "yes")
    loads, grf, grf_path = read_loads_options(args)
    result = generalized_forces_for_trial(
        model,
        coordinates,
        grf,
        loads,
        lowpass_hz=args.lowpass,
        time_range=None if args.time is None else tuple(args.time),
        coordinates_source=args.coordinates,
        grf_source=grf_path,
        loads_source=None if loads in (None, "auto") else Path(args.loads),
    )
    table = result.table()
    table = dataclasses.replace(
        table,
        header={
            "histact_version": __version__,
            "histact_lowpass_hz": "none" if args.lowpass is None else f"{args.lowpass:g}",
            "histact_loads": "none" if loads is None else str(args.loads or "auto"),
        },
    )
    out = Path(args.out)
    loads_xml = loads_mot = None
    if result.assignment is not None:
        loads_mot = out.with_name(f"{out.stem}_loads.mot")
        loads_xml = out.with_name(f"{out.stem}_loads.xml")
    summary = result.residual_summary()
    record = {
        "command": "id",
        "histact_version": __version__,
        "model": file_record(args.model),
        "coordinates": file_record(args.coordinates),
        "grf": file_record(grf_path),
        "loads": (
            file_record(Path(args.loads))
            if loads not in (None, "auto")
            else ("auto" if loads == "auto" else None)
        ),
        "parameters": {
            **result.parameters,
            "in_degrees": args.in_degrees,
            "rotations_read_in_degrees": bool(coordinates.in_degrees),
        },
        "frames": len(result.time),
        "time": [float(result.time[0]), float(result.time[-1])],
        "columns": list(result.labels),
        "residuals": summary,
        "plate_assignment": None if result.assignment is None else result.assignment.record(),
        "written_loads": None
        if loads_xml is None
        else {"xml": str(loads_xml), "data": str(loads_mot)},
    }
    text = json.dumps(record, indent=2, allow_nan=False) + "\n"

    def write_record(path):
        with atomic_write(path, "w", encoding="utf-8") as handle:
            handle.write(text)

    writers = {out: lambda path: write_sto(path, table), Path(f"{out}.json"): write_record}
    if result.assignment is not None:
        assignment = result.assignment
        writers[loads_mot] = lambda path: write_sto(path, assignment.table)
        writers[loads_xml] = lambda path: write_external_loads(
            path, dataclasses.replace(assignment.loads, datafile=loads_mot.name)
        )
    write_together(writers)
    print(f"wrote {out}: {len(result.labels)} generalized forces × {len(result.time)} frames")
    for label in result.residual_labels:
        column = result.forces[:, result.labels.index(label)]
        unit = "N·m" if label.endswith("_moment") else "N"
        print(
            f"  residual {label}: peak {np.max(np.abs(column)):.1f} {unit}, "
            f"RMS {np.sqrt(np.mean(column**2)):.1f} {unit}"
        )
    if result.assignment is not None:
        stances = result.assignment.stances
        print(
            f"  --loads auto: {len(stances)} plate-to-foot stretches; wrote {loads_xml}, "
            f"{loads_mot}"
        )
    return 0
