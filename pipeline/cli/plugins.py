"""``histact plugins list [--json]``: the history plug-ins and their parameters.

Lists the built-in plug-ins and those registered by installed packages through the
entry-point group ``histact.plugins`` (see :mod:`histact.plugins.base`).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from histact.plugins.base import ENTRY_POINT_GROUP, HistoryPlugin, Parameter, available_plugins


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "plugins",
        help="list the history plug-ins (force enhancement/depression) and their parameters",
        description=(
            "History plug-ins turn a trial's muscle table (activation, force, fiber and "
            "muscle-tendon kinematics) into history-corrected activations and forces; "
            "`histact history` runs them."
        ),
    )
    actions = parser.add_subparsers(dest="plugins_action", metavar="ACTION")
    listing = actions.add_parser(
        "list",
        help="show every plug-in with its citation and parameters",
        description=(
            "Show every available history plug-in: the built-ins and those that installed "
            f"packages register through the entry-point group '{ENTRY_POINT_GROUP}'. For each "
            "parameter: its type, default, unit, allowed values and whether it takes "
            "per-muscle values (`--param NAME.<muscle>=VALUE` in `histact history`)."
        ),
    )
    listing.add_argument("--json", action="store_true", help="print the same information as JSON")
    listing.set_defaults(handler=run)
    parser.set_defaults(handler=_usage(parser))


def _usage(parser: argparse.ArgumentParser):
    def show(args: argparse.Namespace) -> int:
        parser.print_help()
        return 2

    return show


def parameter_record(spec: Parameter) -> dict[str, Any]:
    return {
        "name": spec.name,
        "type": spec.kind.__name__,
        "default": spec.default,
        "unit": spec.unit,
        "description": spec.description,
        "choices": list(spec.choices),
        "minimum": spec.minimum,
        "maximum": spec.maximum,
        "presets": dict(spec.presets),
        "per_muscle": spec.per_muscle,
    }


def plugin_record(plugin: HistoryPlugin) -> dict[str, Any]:
    return {
        "name": plugin.name,
        "version": plugin.version,
        "summary": plugin.summary,
        "citation": plugin.citation,
        "parameters": [parameter_record(p) for p in plugin.parameters],
    }


def run(args: argparse.Namespace) -> int:
    plugins = available_plugins()
    if args.json:
        json.dump([plugin_record(p) for p in plugins.values()], sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n\n".join(p.describe() for p in plugins.values()))
    return 0
