"""``histact model info FILE`` and ``histact model export [--model default|FILE] --out FILE.osim``.

``info`` prints what a model holds (bodies, joints, coordinates with ranges, muscles by type,
markers, actuators, constraints, wrap objects) and what the loader ignored; ``export`` loads a
model (``--model default``, the default, is the project's own ``configs/models/default.osim``)
and writes it back as an OpenSim 4.6 ``.osim`` file.
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from pathlib import Path

from histact.model.model import ROTATIONAL, Model
from histact.model.osim import load_model, write_osim
from histact.resources import DEFAULT_MODEL  # what ``--model default`` names


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "model",
        help="describe or export an OpenSim model (.osim)",
        description=(
            "Work with OpenSim 4.x models (.osim files, OpenSimDocument Version 40000 or "
            "later). 'info' lists what a model holds; 'export' writes it back as an OpenSim "
            "4.6 file."
        ),
    )
    actions = parser.add_subparsers(dest="model_action", metavar="ACTION")
    parser.set_defaults(handler=lambda args: _missing_action(parser))

    info = actions.add_parser(
        "info",
        help="list a model's bodies, coordinates, muscles, markers and what is ignored",
        description=(
            "Print the model's bodies (mass), joints, coordinates (motion type, default and "
            "range; degrees for rotational ones), muscles by type, markers (and their bodies), "
            "actuators, coupler constraints, wrap objects, and the elements the loader "
            "ignored because they cannot change a result (visual geometry, controllers, ...)."
        ),
        epilog="A file the loader cannot use (older than OpenSim 4, malformed, or holding an "
        "unsupported element) is reported as 'error: FILE: ...' with exit code 2.",
    )
    info.add_argument("file", type=Path, metavar="FILE", help="the .osim model file")
    info.set_defaults(handler=run_info)

    export = actions.add_parser(
        "export",
        help="write a model as an OpenSim 4.6 .osim file",
        description=(
            "Load a model and write it as an OpenSim 4.6 .osim file (OpenSimDocument Version "
            "40600) that OpenSim loads with the same bodies, markers and muscles. Visual "
            "meshes are kept; other visual geometry and ignored elements (see 'model info') "
            "are left out."
        ),
        epilog=(
            "'--model default' (the default) is the project's own model, "
            "configs/models/default.osim: the 23-DoF, 54-muscle gait2354 lower-limb model "
            "with a Plug-in-Gait marker set."
        ),
    )
    export.add_argument(
        "--model",
        default="default",
        metavar="default|FILE",
        help="the .osim model to export, or 'default' (the default) for "
        "configs/models/default.osim",
    )
    export.add_argument(
        "--out", type=Path, required=True, metavar="FILE.osim", help="the .osim file to write"
    )
    export.set_defaults(handler=run_export)


def _missing_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _angle(value: float, rotational: bool) -> str:
    if rotational:
        return f"{math.degrees(value):.6g}°"
    return f"{value:.6g} m"


def describe(model: Model) -> str:
    """The text ``histact model info`` prints."""
    lines = [
        f"model: {model.name}",
        f"file: {model.source} (OpenSimDocument Version {model.source_version})",
        f"gravity: {' '.join(f'{g:g}' for g in model.gravity)} m/s²",
        "",
        f"bodies ({len(model.bodies) - 1}, plus ground):",
    ]
    for body in model.bodies[1:]:
        lines.append(f"  {body.name}: {body.mass:.6g} kg")
    lines += ["", f"joints ({len(model.joints)}):"]
    for joint in model.joints:
        parent = model.bodies[joint.parent_body].name
        child = model.bodies[joint.child_body].name
        coordinates = ", ".join(joint.coordinates) or "no coordinates"
        lines.append(f"  {joint.name} ({joint.kind}): {parent} -> {child}; {coordinates}")
    lines += ["", f"coordinates ({len(model.coordinates)}):"]
    dependent = {c.dependent: c for c in model.couplers}
    for coordinate in model.coordinates:
        rotational = coordinate.motion_type == ROTATIONAL
        low, high = coordinate.range
        flags = [
            flag
            for flag, on in (
                ("clamped", coordinate.clamped),
                ("locked", coordinate.locked),
                (
                    f"dependent on {dependent[coordinate.name].independent}"
                    if coordinate.name in dependent
                    else "",
                    coordinate.name in dependent,
                ),
            )
            if on
        ]
        lines.append(
            f"  {coordinate.name}: {coordinate.motion_type}, default "
            f"{_angle(coordinate.default_value, rotational)}, range "
            f"[{_angle(low, rotational)}, {_angle(high, rotational)}]"
            + (f" ({', '.join(flags)})" if flags else "")
        )
    lines += ["", f"muscles ({len(model.muscles)}):"]
    for kind, count in Counter(m.kind for m in model.muscles).items():
        names = ", ".join(m.name for m in model.muscles if m.kind == kind)
        lines.append(f"  {kind} ({count}): {names}")
    lines += ["", f"markers ({len(model.markers)}):"]
    for marker in model.markers:
        lines.append(f"  {marker.name} on {marker.frame}")
    if model.actuators:
        lines += ["", f"coordinate actuators ({len(model.actuators)}):"]
        for actuator in model.actuators:
            lines.append(
                f"  {actuator.name}: {actuator.coordinate}, optimal force "
                f"{actuator.optimal_force:g}"
            )
    if model.couplers:
        lines += ["", f"coordinate coupler constraints ({len(model.couplers)}):"]
        for coupler in model.couplers:
            lines.append(
                f"  {coupler.name}: {coupler.dependent} = {coupler.scale_factor:g} · "
                f"{coupler.function.kind}({coupler.independent})"
            )
    wraps = [w for body in model.bodies for w in body.wrap_objects]
    if wraps:
        lines += ["", f"wrap objects ({len(wraps)}):"]
        for wrap in wraps:
            lines.append(
                f"  {wrap.name} ({wrap.kind}) on {model.bodies[wrap.body].name}, quadrant "
                f"{wrap.quadrant}" + ("" if wrap.active else ", inactive")
            )
    lines += ["", "ignored (cannot change a result):"]
    lines += [f"  {note}" for note in model.ignored] or ["  nothing"]
    return "\n".join(lines) + "\n"


def run_info(args: argparse.Namespace) -> int:
    print(describe(load_model(args.file)), end="")
    return 0


def model_file(name: str | Path) -> Path:
    """The file ``--model`` names: ``default`` is :data:`DEFAULT_MODEL`, anything else a path."""
    return DEFAULT_MODEL if str(name) == "default" else Path(name)


def run_export(args: argparse.Namespace) -> int:
    model = load_model(model_file(args.model))
    write_osim(model, args.out)
    print(
        f"wrote {args.out}: {len(model.bodies) - 1} bodies, {len(model.coordinates)} "
        f"coordinates, {len(model.muscles)} muscles, {len(model.markers)} markers"
    )
    return 0
