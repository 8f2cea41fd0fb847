"""``histact so``: muscle activations by static optimization, the whole trial at once.

``histact so --model M.osim --coordinates ik.mot --grf grf.mot [--loads grf.xml|auto]
[--emg emg.sto --emg-band 0.10 --muscle-map MAP.toml] [--cost volume|uniform] [--exponent 2]
[--reserves auto|FILE.xml] [--passive exclude|include] [--lowpass HZ] [--time A B] --out DIR``
writes ``DIR/activation.sto``, ``DIR/force.sto``, ``DIR/muscle_states.sto`` (the layout of
:mod:`histact.muscle_table`, read by ``histact history --so DIR``), ``DIR/reserves.sto`` and
``DIR/so_report.json``, all or nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from histact.algorithms.static_optimization import (
    AUTO_RESERVE_FORCE,
    COSTS,
    RESERVE_FLAG,
    SPECIFIC_TENSION,
    read_reserves,
    static_optimization_for_trial,
    write_static_optimization,
)
from histact.cli.inverse_dynamics import read_loads_options
from histact.emg_bounds import DEFAULT_MUSCLE_MAP, emg_activation_bounds, load_muscle_map
from histact.io.atomic import file_record
from histact.io.sto import read_sto
from histact.model.osim import load_model
from histact.resources import model_argument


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
            f"Reserves: 'auto' (default) adds an unbounded CoordinateActuator of optimal force "
            f"{AUTO_RESERVE_FORCE:g} (N·m or N) on every free coordinate; 'none' keeps the "
            "model's own actuators only (OpenSim's StaticOptimization without a reserve file); "
            "FILE.xml is an OpenSim "
            "ForceSet of CoordinateActuators, PointActuators and TorqueActuators (residuals on "
            "the pelvis, as OpenSim's reserve files have; each is an optimization variable "
            "costing control^p, force = control*optimal_force, as in OpenSim; reserves.sto "
            "holds each one's force or torque). Frames the bounds make infeasible are solved with "
            "emergency reserves and flagged; frames where a reserve on a muscle-crossed "
            f"coordinate exceeds {RESERVE_FLAG:g} N·m (N) are flagged too (so_report.json). "
            "Errors (exit 2, nothing written): a muscle in the EMG map that the model lacks, "
            "EMG not covering the trial, a coordinates file for another model."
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
        "--coordinates", type=Path, required=True, metavar="ik.mot", help="coordinates (.mot)"
    )
    parser.add_argument("--grf", type=Path, metavar="grf.mot", help="ground reaction forces")
    parser.add_argument(
        "--loads",
        metavar="grf.xml|auto",
        help="OpenSim ExternalLoads .xml, or 'auto' (default with --grf), as in 'histact id'",
    )
    parser.add_argument(
        "--emg", type=Path, metavar="emg.sto", help="normalized EMG (0..1), a column per channel"
    )
    parser.add_argument(
        "--emg-band",
        type=float,
        default=0.10,
        metavar="B",
        help="half-width of the EMG band (default 0.10: EMG ± 10%%, Kosterina et al. 2013)",
    )
    parser.add_argument(
        "--muscle-map",
        type=Path,
        default=DEFAULT_MUSCLE_MAP,
        metavar="MAP.toml",
        help="which model muscle each EMG channel belongs to (default: configs/muscle_map.toml)",
    )
    parser.add_argument(
        "--cost",
        choices=COSTS,
        default="uniform",
        help="muscle weights w: 'uniform' (w = 1, OpenSim's) or 'volume' (w = F_max·l_opt/σ, "
        "divided by its mean over the muscles so that reserves cost as under uniform)",
    )
    parser.add_argument(
        "--specific-tension",
        type=float,
        default=SPECIFIC_TENSION,
        metavar="PA",
        help="specific tension σ (Pa; default 0.25e6) for the muscle volumes so_report.json "
        "lists; the volume weights are relative, so σ does not change the result",
    )
    parser.add_argument(
        "--exponent", type=float, default=2.0, metavar="P", help="cost exponent p > 1 (default 2)"
    )
    parser.add_argument(
        "--reserves",
        default="auto",
        metavar="auto|none|FILE.xml",
        help="reserve actuators: 'auto', 'none' (the model's own actuators only) or an OpenSim "
        "ForceSet of CoordinateActuators, PointActuators and TorqueActuators",
    )
    parser.add_argument(
        "--passive",
        choices=("exclude", "include"),
        default="exclude",
        help="passive fiber force in the balance: 'exclude' (default, as OpenSim) or 'include'",
    )
    parser.add_argument("--lowpass", type=float, metavar="HZ", help="coordinate low-pass (Hz)")
    parser.add_argument("--time", type=float, nargs=2, metavar=("A", "B"), help="time range (s)")
    parser.add_argument(
        "--in-degrees",
        choices=("file", "yes", "no"),
        default="file",
        help="whether rotations in the coordinates file are in degrees (default: its header)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    model = load_model(args.model)
    coordinates = read_sto(args.coordinates)
    if args.in_degrees != "file":
        coordinates = dataclasses.replace(coordinates, in_degrees=args.in_degrees == "yes")
    loads, grf, grf_path = read_loads_options(args)
    if args.reserves == "auto":
        reserves = "auto"
    elif args.reserves == "none":
        reserves = ()  # the model's own CoordinateActuators only, as OpenSim without a file
    else:
        reserves = read_reserves(args.reserves, model)
    emg_bounds = None
    if args.emg is not None:
        emg_table = read_sto(args.emg)
        muscle_map = load_muscle_map(args.muscle_map)

        def emg_bounds(time):
            return emg_activation_bounds(
                emg_table,
                time,
                muscle_map,
                model.muscle_names,
                band=args.emg_band,
                emg_source=args.emg,
                model_name=model.name,
            )

    result, _ = static_optimization_for_trial(
        model,
        coordinates,
        grf,
        loads,
        lowpass_hz=args.lowpass,
        time_range=None if args.time is None else tuple(args.time),
        emg_bounds=emg_bounds,
        coordinates_source=args.coordinates,
        grf_source=grf_path,
        loads_source=None if loads in (None, "auto") else Path(args.loads),
        reserves=reserves,
        cost=args.cost,
        exponent=args.exponent,
        passive=args.passive,
        specific_tension=args.specific_tension,
    )
    inputs = {
        "command": "so",
        "model": file_record(args.model),
        "coordinates": file_record(args.coordinates),
        "grf": file_record(grf_path),
        "loads": file_record(args.loads) if loads not in (None, "auto") else loads,
        "reserves": (
            args.reserves if args.reserves in ("auto", "none") else file_record(args.reserves)
        ),
        "emg": file_record(args.emg),
        "muscle_map": file_record(args.muscle_map) if args.emg is not None else None,
        "lowpass_hz": args.lowpass,
        "time_range": args.time,
    }
    write_static_optimization(args.out, result, inputs)
    report = result.report
    peak = float(np.max(result.activation))
    print(
        f"wrote {args.out}: {len(result.table.muscles)} muscles × {len(result.time)} frames "
        f"(peak activation {peak:.3f}, {report['timing']['total_s']:.3f} s)"
    )
    flagged = report["flagged_frames"]
    if flagged:
        shown = ", ".join(f"{f['time']:g} s ({'+'.join(f['reasons'])})" for f in flagged[:5])
        more = f" and {len(flagged) - 5} more" if len(flagged) > 5 else ""
        print(f"  flagged {len(flagged)} frame(s): {shown}{more}; see so_report.json")
    return 0
