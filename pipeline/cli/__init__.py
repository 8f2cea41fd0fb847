"""The ``histact`` command line: one subcommand per pipeline stage.

Each subcommand is a module of :mod:`histact.cli` with ``register(subparsers)``; it parses
arguments, builds the stage's inputs and Settings (options generated from the Settings, see
:mod:`histact.settings`), calls the stage's ``run`` and ``Result.write``. Only the module of the
command being run is imported: ``histact --help`` and ``histact --version`` load neither SciPy
nor Matplotlib.

Global options, accepted before or after the subcommand: ``--debug`` (the traceback of a
failure), ``-v``/``--verbose`` (debug messages), ``-q``/``--quiet`` (warnings and errors only).
Messages go through the standard :mod:`logging` module (logger ``histact``) to standard error;
a command's own product (``inspect``, ``model info``, ``plugins list``) goes to standard output.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from collections.abc import Sequence
from importlib import import_module

from histact import __version__
from histact.errors import HistactError

#: (command, module under histact.cli, one-line help), in the order ``histact --help`` lists.
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("subjects", "subjects", "make synthetic subjects (C3D trials with their ground truth)"),
    ("import", "import_c3d", "turn a C3D trial into OpenSim files (.trc, .mot, .xml, .sto)"),
    ("inspect", "inspect", "summarize a .c3d, .trc, .sto, .mot or ExternalLoads .xml file"),
    ("model", "model", "what an OpenSim model holds; write it back as OpenSim 4 .osim"),
    ("analyze", "analyze", "analyses of a model along a motion (markers, muscles)"),
    ("scale", "scale", "scale a generic model to a subject from a static trial (ScaleTool)"),
    ("ik", "inverse_kinematics", "inverse kinematics: joint coordinates from markers"),
    ("id", "inverse_dynamics", "inverse dynamics: joint moments from coordinates and GRF"),
    ("emg", "emg", "rectify, low-pass and normalize one subject's EMG"),
    ("so", "static_optimization", "static optimization: muscle activations and forces"),
    ("plugins", "plugins", "the history plug-ins and their parameters"),
    ("history", "history", "correct static-optimization activations for muscle history"),
    ("compare", "compare", "RMSE of normalized EMG - A and EMG - A_mod (a trial or a study)"),
    ("fit-k", "fit_k", "identify c*K_hist of a finished study from RMSE(EMG - A_mod(K))"),
    ("study", "study", "a whole study: subjects through every stage to a report"),
    ("report", "report", "rebuild a finished study's report (report.html, figures, tables)"),
    ("validate", "validate", "check the seed papers' muscle models against what they report"),
)
MODULES = {name: module for name, module, _ in COMMANDS}
LOGGER = "histact"

#: The exit codes (README "Exit codes"): 0 done; 1 the command ran but failed as a whole (a
#: ``validate`` check did not pass, no trial of a ``study`` succeeded) or histact itself failed
#: (an unexpected exception: its traceback is printed, a bug to report); 2 refused: bad input,
#: a bad option or config key, or a file the system would not read or write (one line
#: ``error: <file or key>: <what>``, nothing written); 130 interrupted (Ctrl-C).
EXIT_OK, EXIT_FAILED, EXIT_REFUSED, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_CODES_HELP = (
    "exit codes: 0 done; 1 failed as a whole (a validate check, no study trial succeeded) or "
    "an internal error (traceback printed); 2 refused: bad input, option or config key, or a "
    "file that cannot be read or written (one line 'error: FILE: what', nothing written; "
    "--debug adds the traceback); 130 interrupted"
)


def _common_options(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """--debug, -v, -q; on subcommands they default to SUPPRESS so that a flag given before
    the subcommand is not reset by the subcommand's parser."""
    default = {} if top else {"default": argparse.SUPPRESS}
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when something fails",
        **default,
    )  # fmt: skip
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "-v", "--verbose", action="store_true", help="also print debug messages", **default
    )
    group.add_argument(
        "-q", "--quiet", action="store_true", help="print only warnings and errors", **default
    )


def _common_options_everywhere(parser: argparse.ArgumentParser) -> None:
    """The global options on a command and on each of its actions (``plugins list -v``)."""
    _common_options(parser, top=False)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _common_options_everywhere(child)


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first argument that is not an option)."""
    for token in argv:
        if token == "--":
            return None
        if not token.startswith("-"):
            return token if token in MODULES else None
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the module of the command named in ``argv`` is imported (all of them
    when ``argv`` is None, e.g. for documentation and tests), and only that command is added
    (a known command's run needs no other: the rest are listed when none is named)."""
    parser = argparse.ArgumentParser(
        prog="histact",
        description=(
            "Muscle activations from motion capture, corrected for muscle history "
            "(force depression and enhancement) and tested against EMG."
        ),
        epilog=EXIT_CODES_HELP,
    )
    parser.add_argument("--version", action="version", version=f"histact {__version__}")
    _common_options(parser, top=True)
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = set(MODULES) if argv is None else {_command_of(argv)}
    for name, module, summary in COMMANDS:
        if name in wanted:
            import_module(f"histact.cli.{module}").register(subparsers)
            _common_options_everywhere(subparsers.choices[name])
        elif None in wanted:  # the listing of `histact --help`, or an unknown command's
            subparsers.add_parser(name, help=summary, add_help=False)
    return parser


class _Console(logging.StreamHandler):
    """A handler writing to whatever ``sys.stderr`` is when a message comes (tests and
    notebooks replace it)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass

    def emit(self, record: logging.LogRecord) -> None:
        from histact import progress

        if not progress.active():
            super().emit(record)
            return
        try:  # above the progress bar, which stays at the bottom
            progress.write(self.format(record))
        except Exception:
            self.handleError(record)


class _Format(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if record.levelno >= logging.ERROR:
            return f"error: {text}"
        if record.levelno >= logging.WARNING:
            return f"warning: {text}"
        return text


def configure_logging(verbose: bool = False, quiet: bool = False) -> logging.Handler:
    """The ``histact`` logger's console handler: INFO (DEBUG with ``verbose``, WARNING with
    ``quiet``) to standard error, warnings prefixed ``warning:``."""
    logger = logging.getLogger(LOGGER)
    for handler in list(logger.handlers):
        if getattr(handler, "_histact_console", False):
            logger.removeHandler(handler)
    handler = _Console()
    handler._histact_console = True
    handler.setFormatter(_Format("%(message)s"))
    level = logging.DEBUG if verbose else (logging.WARNING if quiet else logging.INFO)
    handler.setLevel(level)
    logger.addHandler(handler)
    from histact import progress

    progress.set_quiet(quiet)
    logger.setLevel(logging.DEBUG)  # each handler (console, a study's log file) filters
    logger.propagate = False
    return handler


def _refused(debug: bool, source, message: str) -> int:
    """``error: <source>: <message>`` on standard error (after the traceback with ``--debug``):
    exit code 2."""
    if debug:
        traceback.print_exc()
    where = f"{os.fsdecode(source)}: " if source else ""
    print(f"error: {where}{message}", file=sys.stderr)
    return EXIT_REFUSED


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``histact`` with ``argv`` (default: the process's arguments); the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    configure_logging(getattr(args, "verbose", False), getattr(args, "quiet", False))
    if not getattr(args, "handler", None):
        parser.print_help()
        return EXIT_REFUSED
    try:
        result = args.handler(args)
    except HistactError as error:
        return _refused(debug, error.source, error.message)
    except FileNotFoundError as error:
        return _refused(debug, error.filename, "no such file")
    except BrokenPipeError:
        # The reader went away (histact plugins list | head): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except OSError as error:
        # What the system refused (a file that cannot be read or written, a full disk): one
        # line naming the file, as for bad input.
        return _refused(debug, error.filename, error.strerror or str(error))
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
