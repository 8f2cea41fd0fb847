"""The ``histact`` command line: one subcommand per pipeline stage.

Each subcommand lives in :mod:`histact.cli` as a module with ``register(subparsers)``;
it parses arguments, reads files, calls the library function and writes files atomically.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence
from importlib import import_module

from histact import __version__
from histact.errors import HistactError

# Modules under histact.cli, in the order `histact --help` lists them.
COMMANDS: tuple[str, ...] = (
    "subjects",
    "import_c3d",
    "inspect",
    "model",
    "analyze",
    "scale",
    "inverse_kinematics",
    "inverse_dynamics",
    "emg",
    "static_optimization",
    "plugins",
    "history",
    "compare",
    "fit_k",
    "study",
    "validate",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="histact",
        description=(
            "Muscle activations from motion capture, corrected for muscle history "
            "(force depression and enhancement) and tested against EMG."
        ),
    )
    parser.add_argument("--version", action="version", version=f"histact {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when something fails"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        import_module(f"histact.cli.{name}").register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "handler", None):
        parser.print_help()
        return 2
    try:
        result = args.handler(args)
    except HistactError as error:
        if args.debug:
            traceback.print_exc()
        where = f"{error.source}: " if error.source else ""
        print(f"error: {where}{error.message}", file=sys.stderr)
        return 2
    except FileNotFoundError as error:
        if args.debug:
            traceback.print_exc()
        print(f"error: {error.filename}: no such file", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
