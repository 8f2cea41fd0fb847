"""``histact scale``: a generic model scaled to a subject from a static trial (OpenSim
ScaleTool; :mod:`histact.stages.scale`).

::

    histact scale --static STATIC.trc --mass KG [--height M] [--model default|FILE.osim]
                  [--setup FILE.xml|FILE.toml] --out SCALED.osim [--pose POSE.mot]

Writes SCALED.osim and, beside it, SCALED_scale.json (every parameter, the input files, the
scale factors, each measurement's distances, the static pose and marker errors). With an
OpenSim ScaleTool setup, --static, --mass and --out may be left out: the setup names them.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import model_path
from histact.settings import add_arguments, from_arguments
from histact.stages.scale import ScaleSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "scale",
        help="scale a generic model to a subject from a static trial (OpenSim ScaleTool)",
        description=(
            "Scale a generic OpenSim model to a subject as OpenSim 4.6's ScaleTool does: "
            "segment scale factors from marker-pair distances in the static trial (the setup's "
            "measurement set, and manual scales, in its scaling order), every body-fixed "
            "quantity scaled (mass centres, joint frames, markers, muscle path points, wrap "
            "objects), masses scaled to the subject's mass keeping (or not) the mass "
            "distribution, inertias scaled, muscle optimal fiber and tendon slack lengths kept "
            "in proportion to the muscle-tendon length at the default pose; then the markers "
            "placed: one weighted inverse-kinematics frame on the static trial (averaged over "
            "its time range) and every marker that is not fixed moved onto its measured "
            "position."
        ),
        epilog=(
            "--setup takes an OpenSim ScaleTool setup (.xml: GenericModelMaker, ModelScaler "
            "with MeasurementSet, ScaleSet, scaling_order, time_range, "
            "preserve_mass_distribution; MarkerPlacer with IKTaskSet, time_range, "
            "coordinate_file; paths relative to the setup's folder; '<X file=...>' sets "
            "accepted) or a histact setup (.toml, see configs/scale_plugin_gait.toml). Without "
            "--setup the default model's Plug-in-Gait setup is used (only with the default "
            "model). --static replaces the setup's marker files, --mass its subject mass and "
            "--model its model. As in OpenSim, model markers that the static trial lacks are "
            "removed from the scaled model. Outputs: --out (.osim), <out>_scale.json beside "
            "it, and --pose if given (the static pose, degrees). On bad input (a marker a "
            "measurement needs missing from the model or the trial, a non-positive mass, ...) "
            "nothing is written and the command exits with code 2."
        ),
    )
    parser.add_argument(
        "--static",
        type=Path,
        default=None,
        metavar="STATIC.trc",
        help="the static trial (.trc): marker distances for the measurements and the pose "
        "for the marker placer (default: the setup's marker_file)",
    )
    parser.add_argument(
        "--model",
        type=model_path,
        default=None,
        metavar="default|FILE.osim",
        help="the generic model: 'default' (histact's default model) or an .osim file "
        "(default: the setup's model)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        metavar="SCALED.osim",
        help="the scaled model to write (default: the ScaleTool setup's output_model_file, "
        "the marker placer's or else the model scaler's)",
    )
    parser.add_argument(
        "--pose",
        type=Path,
        default=None,
        metavar="POSE.mot",
        help="also write the static pose the marker placer solved (.mot, degrees; default: "
        "not written)",
    )
    add_arguments(parser, ScaleSettings)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from histact.errors import HistactError
    from histact.stages import scale

    settings = from_arguments(args, ScaleSettings)
    result = scale.run(scale.ScaleInputs(args.model, args.static), settings)
    out = args.out or result.solution.setup.output_model_file
    if out is None:
        raise HistactError("--out", "required (the setup names no output_model_file)")
    out = Path(out)
    pose = None if args.pose is None else str(Path(args.pose).resolve())
    result.write(out.parent, out.name, pose=pose)
    solution = result.solution
    total = sum(body.mass for body in solution.model.bodies[1:])
    log.info(f"scaled {Path(solution.setup.model).name} -> {out} ({total:.4g} kg)")
    for name, factors in solution.factors.items():
        if name != "ground" and not np.allclose(factors, 1.0):
            log.info(f"  {name}: " + " ".join(f"{v:.4f}" for v in factors))
    for note in solution.notes:
        log.info(f"  note: {note}")
    if solution.placement is not None:
        errors = solution.placement.marker_errors
        worst = int(np.argmax(errors))
        log.info(
            f"  markers placed: {len(solution.placement.moved_markers)} moved; static pose "
            f"marker error RMS {1000 * np.sqrt(np.mean(errors**2)):.2f} mm, max "
            f"{1000 * errors[worst]:.2f} mm ({solution.placement.fitted_markers[worst]})"
        )
    log.info(f"  record: {out.with_name(scale.record_name(out.name))}")
    return 0
