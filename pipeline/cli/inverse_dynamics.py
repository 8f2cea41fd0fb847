"""``histact id``: generalized forces (joint moments) from coordinates and ground reaction
forces, as OpenSim's InverseDynamicsTool computes them (:mod:`histact.stages.id`).

``histact id --model M.osim --coordinates ik.mot [--grf grf.mot] [--loads grf.xml|auto]
[options] --out id.sto`` writes ``id.sto``, ``id.sto.json`` (the provenance record),
``id_setup.xml`` (the OpenSim setup that reproduces the run) and, with ``--loads auto``, the
loads it built as ``<out stem>_loads.xml`` and ``<out stem>_loads.mot``. ``histact id --setup
SETUP.xml`` runs an OpenSim InverseDynamicsTool setup alone (options override it).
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
    out_file,
    required,
    setup_option,
)
from histact.settings import add_arguments, from_arguments
from histact.stages.id import IDSettings

log = logging.getLogger(__name__)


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
            "are not applied. The pelvis (floating-base) residuals are reported and recorded "
            "in OUT.json."
        ),
        epilog=(
            "Loads: --loads FILE.xml reads an OpenSim ExternalLoads file whose identifiers "
            "name columns of --grf (or, without --grf, of the file's own <datafile>). "
            "--loads auto (the default when --grf is given) applies each plate, frame by "
            "frame while it is loaded (vertical force above 20 N), to the calcn* foot body "
            "nearest its centre of pressure; the ramps into and out of contact go with the "
            "nearest loaded frame. A GRF file that does not cover the motion's times, an "
            "ExternalForce naming a body the model lacks, or a coordinates file for another "
            "model is an error (exit code 2, nothing written). Beside OUT: <OUT stem>_setup.xml, "
            "an InverseDynamicsTool setup with which OpenSim 4 reproduces the run (writing "
            "<OUT stem>_opensim.sto). With --setup, the setup's model_file, coordinates_file, "
            "external_loads_file, time_range and lowpass_cutoff_frequency_for_coordinates are "
            "used unless an option gives them, and OUT defaults to its results_directory/"
            "output_gen_force_file."
        ),
    )
    setup_option(
        parser, "InverseDynamicsTool", "model, coordinates, external loads, time range and filter"
    )
    model_option(parser, required=False)
    coordinates_option(parser, required=False)
    grf_options(parser)
    out_file(
        parser, "id.sto", "the .sto file to write", "the setup's output_gen_force_file in its "
        "results_directory"
    )  # fmt: skip
    add_arguments(parser, IDSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from histact.stages import id as inverse_dynamics

    out = args.out
    if args.setup is not None:
        from histact.io.opensim_setup import read_id_setup

        options = {"model": "model", "coordinates": "coordinates", "grf": "grf", "loads": "loads"}
        inputs, (settings,) = from_setup(args, inverse_dynamics, options, (IDSettings,))
        inputs = dataclasses.replace(inputs, in_degrees=in_degrees(args))
        if out is None:
            setup = read_id_setup(args.setup)
            out = setup.results_directory / (setup.output_gen_force_file or "inverse_dynamics.sto")
    else:
        required(args, "model", "coordinates", "out")
        settings = from_arguments(args, IDSettings)
        inputs = inverse_dynamics.IDInputs(
            args.model, args.coordinates, args.grf, args.loads, in_degrees(args)
        )
    result = inverse_dynamics.run(inputs, settings)
    out = Path(out)
    result.write(out.parent, out.name)
    solution = result.solution
    log.info(
        f"wrote {out}: {len(solution.labels)} generalized forces × {len(solution.time)} frames"
    )
    for label in solution.residual_labels:
        column = solution.forces[:, solution.labels.index(label)]
        unit = "N·m" if label.endswith("_moment") else "N"
        log.info(
            f"  residual {label}: peak {np.max(np.abs(column)):.1f} {unit}, "
            f"RMS {np.sqrt(np.mean(column**2)):.1f} {unit}"
        )
    names = result.loads_names(out.name)
    if names is not None:
        stances = solution.assignment.stances
        log.info(
            f"  --loads auto: {len(stances)} plate-to-foot stretches; wrote "
            f"{out.with_name(names[0])}, {out.with_name(names[1])}"
        )
    return 0
