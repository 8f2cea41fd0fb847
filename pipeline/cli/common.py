"""Options that several commands share, with one meaning each.

``--model`` is always the OpenSim model (``default`` names the default model), ``--out`` what
the command writes, ``--coordinates`` a motion (.mot/.sto of coordinates), ``--grf`` ground
reaction data, ``--loads`` OpenSim ExternalLoads (or ``auto``), ``--emg`` normalized EMG,
``--muscle-map`` the EMG-to-muscle map, ``--setup`` the command's OpenSim tool setup (its files
and parameters the defaults, the options given overriding them).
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


def out_file(
    parser: argparse.ArgumentParser, example: str, what: str, setup_default: str | None = None
) -> None:
    """``--out``; with ``setup_default`` (what the setup names) it may be left out with
    ``--setup``."""
    if setup_default is None:
        parser.add_argument("--out", type=Path, required=True, metavar=example, help=what)
    else:
        parser.add_argument(
            "--out", type=Path, metavar=example, help=f"{what} (default: {setup_default})"
        )


def out_directory(
    parser: argparse.ArgumentParser,
    what: str = "output directory",
    setup_default: str | None = None,
) -> None:
    out_file(parser, "DIR", what, setup_default)


def setup_option(parser: argparse.ArgumentParser, tool: str, reads: str) -> None:
    """``--setup``: an OpenSim setup of ``tool`` as the command's inputs and settings."""
    parser.add_argument(
        "--setup",
        type=Path,
        metavar="SETUP.xml",
        help=f"an OpenSim {tool} setup (4.x or 3.x): its {reads} are the defaults of the "
        "options here, which override them; relative file names are taken from the setup's "
        "folder (default: none)",
    )


def from_setup(args: argparse.Namespace, stage, options: dict[str, str], classes: tuple):
    """The inputs and settings of ``args.setup`` (``stage.from_opensim_setup``) with the
    command line's options applied: ``options`` maps an inputs field to the option that
    overrides it, ``classes`` are the settings classes ``from_opensim_setup`` returns bases
    for (their options override the setup's values). Logs the setup's notes. Returns
    (inputs, [settings, ...])."""
    import dataclasses
    import logging

    from histact.settings import from_arguments

    inputs, *bases = stage.from_opensim_setup(args.setup)
    given = {field: getattr(args, option) for field, option in options.items()}
    inputs = dataclasses.replace(inputs, **{k: v for k, v in given.items() if v is not None})
    settings = [from_arguments(args, cls, base=b) for cls, b in zip(classes, bases, strict=True)]
    from histact.stages.base import setup_record

    tool = stage.__name__.rsplit(".", 1)[-1]
    for note in setup_record(inputs.setup, tool)["notes"]:
        logging.getLogger("histact.cli").info(f"setup: {note}")
    return inputs, settings


def required(args: argparse.Namespace, *names: str) -> None:
    """Options that are required when ``--setup`` does not give them."""
    from histact.errors import HistactError

    for name in names:
        if getattr(args, name.replace("-", "_")) is None:
            raise HistactError(f"--{name}", "required (or give --setup, naming it)")


def muscle_map_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--muscle-map",
        type=Path,
        default=None,
        metavar="MAP.toml",
        help="which model muscle each EMG channel belongs to (default: histact's map for the "
        "default model, configs/muscle_map.toml)",
    )


def coordinates_option(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    parser.add_argument(
        "--coordinates",
        type=Path,
        required=required,
        metavar="ik.mot",
        help="the motion: coordinates (.mot/.sto, e.g. histact ik or OpenSim IK output), a "
        "column per coordinate of the model, named by coordinate or "
        "/jointset/<joint>/<coordinate>/value" + ("" if required else "; required unless --setup"),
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
