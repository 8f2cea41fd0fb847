"""``histact emg TRIAL [TRIAL ...] --out DIR``: one subject's raw EMG to normalized envelopes
(:mod:`histact.stages.emg`).

Each TRIAL is a trial directory written by ``histact import`` (its ``analog.sto``) or an analog
.sto file. The trials are normalized together (seed 001, section 2.2: min and max per muscle
over the MVIC and movement trials), so give all of one subject's trials in one call. Writes
``DIR/<trial>/emg.sto`` (and ``emg.npz``, its binary copy) and ``DIR/emg.json``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from histact.cli.common import model_option, muscle_map_option, out_directory
from histact.errors import HistactError
from histact.settings import add_arguments, from_arguments
from histact.stages.emg import EmgSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "emg",
        help="rectify, low-pass and normalize one subject's EMG (MVIC and movement trials)",
        description=(
            "Process one subject's raw analog EMG as Kosterina et al. (2013) did: remove each "
            "channel's offset, rectify, low-pass with a zero-phase (forward-backward) "
            "Butterworth filter, and normalize 0..1 per channel by the minimum and maximum over "
            "all the trials given (the MVIC trials and the movements). EMG channels are the "
            "analog channels whose labels map to a model muscle through the muscle map."
        ),
        epilog=(
            "Example: histact emg S01/mvic_* S01/heel_raise_01 S01/squat_01 --out S01_emg. "
            "Writes DIR/<trial>/emg.sto (and emg.npz, its binary copy) per trial and "
            "DIR/emg.json. Everything is computed "
            "before anything is written, and the files are written all or none; on bad input "
            "nothing is written (exit code 2)."
        ),
    )
    parser.add_argument(
        "trials", nargs="+", type=Path, metavar="TRIAL", help="trial directory or analog .sto"
    )
    out_directory(parser)
    muscle_map_option(parser)
    model_option(parser, required=False)
    parser.set_defaults(model=None)
    add_arguments(parser, EmgSettings)
    parser.set_defaults(handler=run)


def analog_file(trial: Path) -> Path:
    """The analog .sto of a trial directory, or the file itself."""
    path = trial / "analog.sto" if trial.is_dir() else trial
    if not path.is_file():
        raise HistactError(path, "no such file (an analog .sto, or a trial directory holding one)")
    return path


def trial_name(trial: Path) -> str:
    return trial.name if trial.is_dir() else trial.stem


def run(args: argparse.Namespace) -> int:
    from histact.stages import emg

    files = {}
    for trial in args.trials:
        name = trial_name(trial)
        if name in files:
            raise HistactError(trial, f"two trials are named {name!r}; give each trial once")
        files[name] = analog_file(trial)
    muscles: tuple[str, ...] = ()
    if args.model is not None:  # the model's names of the map's muscles in emg.json
        from histact.model.osim import load_model

        muscles = tuple(load_model(args.model).muscle_names)
    result = emg.run(
        emg.EmgInputs(files, args.muscle_map, model_muscles=muscles),
        from_arguments(args, EmgSettings),
    )
    result.write(args.out)
    channels = ", ".join(result.processed.normalization.channels)
    log.info(f"wrote {len(result.trials)} trial(s) of EMG ({channels}) under {args.out}")
    return 0
