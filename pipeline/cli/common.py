"""Options that several commands share, with one meaning each.

``--model`` is always the OpenSim model (``default`` names the default model), ``--out`` what
the command writes, ``--coordinates`` a motion (.mot/.sto of coordinates), ``--grf`` ground
reaction data, ``--loads`` OpenSim ExternalLoads (or ``auto``), ``--emg`` normalized EMG,
``--muscle-map`` the EMG-to-muscle map.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def model_path(value: str) -> Path:
    """``--model``'s value as a path: ``default`` names the default model."""
    from histact.resources import model_argument

    return model_argument(value)


def model_option(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    parser.add_argument(
        "--model",
        type=model_path,
        required=required,
        metavar="M.osim",
        help="the OpenSim model (.osim, OpenSim 4 format), or 'default' (histact's default "
        "model: gait2354 with a Plug-in-Gait marker set)",
    )


def out_file(parser: argparse.ArgumentParser, example: str, what: str) -> None:
    parser.add_argument("--out", type=Path, required=True, metavar=example, help=what)


def out_directory(parser: argparse.ArgumentParser, what: str = "output directory") -> None:
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help=what)


def muscle_map_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--muscle-map",
        type=Path,
        default=None,
        metavar="MAP.toml",
        help="which model muscle each EMG channel belongs to (default: histact's map for the "
        "default model, configs/muscle_map.toml)",
    )


def coordinates_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--coordinates",
        type=Path,
        required=True,
        metavar="ik.mot",
        help="the motion: coordinates (.mot/.sto, e.g. histact ik or OpenSim IK output), a "
        "column per coordinate of the model, named by coordinate or "
        "/jointset/<joint>/<coordinate>/value",
    )


def grf_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--grf",
        type=Path,
        metavar="grf.mot",
        help="ground reaction forces (.mot/.sto: force, centre of pressure and free moment "
        "columns, as written by histact import or OpenSim) (default: none, no external "
        "loads)",
    )
    parser.add_argument(
        "--loads",
        metavar="grf.xml|auto",
        help="OpenSim ExternalLoads .xml naming the body each force acts on, or 'auto': apply "
        "each loaded plate to the foot nearest its centre of pressure, frame by frame "
        "(default: auto when --grf is given, else none)",
    )
    parser.add_argument(
        "--in-degrees",
        choices=("file", "yes", "no"),
        default="file",
        help="whether rotational coordinates in the --coordinates file are in degrees: 'file' "
        "follows its inDegrees header; 'yes'/'no' override it (default: file)",
    )


def in_degrees(args: argparse.Namespace) -> bool | None:
    """``--in-degrees``: None (follow the file), True or False."""
    return {"file": None, "yes": True, "no": False}[args.in_degrees]
