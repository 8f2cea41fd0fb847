"""``histact scale``: a generic model scaled to a subject from a static trial (OpenSim ScaleTool).

::

    histact scale --static STATIC.trc --mass KG [--height M] [--model default|FILE.osim]
                  [--setup FILE.xml|FILE.toml] --out SCALED.osim [--pose POSE.mot]

Writes SCALED.osim and, beside it, SCALED_scale.json (every parameter, the input files, the
scale factors, each measurement's distances, the static pose and marker errors). Everything
is computed before anything is written.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from histact.algorithms.scale import (
    DEFAULT_MODEL,
    default_setup,
    merge_marker_set,
    read_scale_setup,
    resolve_model_path,
    scale_subject,
)
from histact.errors import HistactError
from histact.io.atomic import write_together
from histact.io.sto import write_sto
from histact.io.trc import read_trc
from histact.model.osim import load_model, to_xml_string
from histact.tables import TimeSeriesTable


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
        required=True,
        metavar="STATIC.trc",
        help="the static trial (.trc): marker distances for the measurements and the pose "
        "for the marker placer",
    )
    parser.add_argument(
        "--mass", type=float, required=True, metavar="KG", help="the subject's mass in kg"
    )
    parser.add_argument(
        "--height",
        type=float,
        default=None,
        metavar="M",
        help="the subject's height in m (recorded only, as in OpenSim)",
    )
    parser.add_argument(
        "--model",
        default=None,
        metavar="default|FILE.osim",
        help="the generic model: 'default' (configs/models/default.osim) or an .osim file; "
        "default: the setup's model",
    )
    parser.add_argument(
        "--setup",
        type=Path,
        default=None,
        metavar="FILE",
        help="scale setup: OpenSim ScaleTool .xml or histact .toml (default: "
        "configs/scale_plugin_gait.toml, for the default model)",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="SCALED.osim", help="the scaled model to write"
    )
    parser.add_argument(
        "--pose",
        type=Path,
        default=None,
        metavar="POSE.mot",
        help="also write the static pose the marker placer solved (.mot, degrees)",
    )
    parser.set_defaults(handler=run)


def record_path(out: Path) -> Path:
    """Where the JSON record of a scale run goes: ``<out stem>_scale.json`` beside ``out``."""
    return out.with_name(out.stem + "_scale.json")


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.mass) and args.mass > 0):
        raise HistactError(
            "--mass", f"the subject mass must be a positive number of kg, not {args.mass:g}"
        )
    if args.height is not None and not (math.isfinite(args.height) and args.height > 0):
        raise HistactError(
            "--height", f"the height must be a positive number of m, not {args.height:g}"
        )
    if args.setup is not None:
        setup = read_scale_setup(args.setup)
    elif args.model is None or resolve_model_path(args.model) == DEFAULT_MODEL:
        setup = default_setup()
    else:
        raise HistactError(
            "--setup",
            f"needed for a model other than the default one ({args.model}): the default setup "
            "measures the default model's Plug-in-Gait markers",
        )
    model_path = resolve_model_path(args.model if args.model is not None else setup.model)
    static_path = args.static
    setup = dataclasses.replace(
        setup,
        model=str(model_path),
        mass=float(args.mass),
        height=args.height if args.height is not None else setup.height,
        marker_file=str(static_path),
        placer_marker_file=str(static_path),
    )
    model = load_model(model_path)
    if setup.marker_set_file:
        model = merge_marker_set(model, setup.marker_set_file)
    static = read_trc(static_path)
    result = scale_subject(model, static, setup, static_source=static_path)
    result = dataclasses.replace(
        result,
        inputs={
            "model": str(model_path),
            "static": str(static_path),
            "setup": str(args.setup) if args.setup is not None else str(setup.source),
            "out": str(args.out),
        },
    )

    # Everything is computed before anything is written.
    model_text = to_xml_string(result.model)
    record_text = json.dumps(result.record(), indent=2, default=_json_default) + "\n"
    pose_table = None
    if args.pose is not None:
        if result.placement is None:
            raise HistactError("--pose", "the setup does not run the marker placer: no pose")
        pose_table = _pose_table(result, float(static.time[0]))
    writers = {
        args.out: lambda path: path.write_text(model_text, encoding="utf-8"),
        record_path(args.out): lambda path: path.write_text(record_text, encoding="utf-8"),
    }
    if pose_table is not None:
        writers[args.pose] = lambda path: write_sto(path, pose_table)
    write_together(writers)  # the model, its record and the pose: all or none

    total = sum(body.mass for body in result.model.bodies[1:])
    print(f"scaled {model_path.name} -> {args.out} ({total:.4g} kg)")
    for name, factors in result.factors.items():
        if name != "ground" and not np.allclose(factors, 1.0):
            print(f"  {name}: " + " ".join(f"{v:.4f}" for v in factors))
    for note in result.notes:
        print(f"  note: {note}")
    if result.placement is not None:
        errors = result.placement.marker_errors
        worst = int(np.argmax(errors))
        print(
            f"  markers placed: {len(result.placement.moved_markers)} moved; static pose marker "
            f"error RMS {1000 * np.sqrt(np.mean(errors**2)):.2f} mm, max "
            f"{1000 * errors[worst]:.2f} mm ({result.placement.fitted_markers[worst]})"
        )
    print(f"  record: {record_path(args.out)}")
    return 0


def _pose_table(result, time: float) -> TimeSeriesTable:
    model = result.model
    values = np.array(result.placement.coordinates, dtype=float)
    values[model.rotational] = np.rad2deg(values[model.rotational])
    return TimeSeriesTable(
        time=np.array([result.placement.time_range[0] if result.placement.time_range else time]),
        labels=model.coordinate_names,
        data=values[None, :],
        name="static pose",
        in_degrees=True,
    )


def _json_default(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")
