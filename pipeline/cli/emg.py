"""``histact emg TRIAL [TRIAL ...] --out DIR``: one subject's raw EMG to normalized envelopes.

Each TRIAL is a trial directory written by ``histact import`` (its ``analog.sto``) or an analog
.sto file. The trials are normalized together (seed 001, section 2.2: min and max per muscle
over the MVIC and movement trials), so give all of one subject's trials in one call. Writes
``DIR/<trial>/emg.sto`` (a column per EMG channel, 0..1, at the analog rate) and
``DIR/emg.json`` (settings, channels, min and max per channel and the trial each came from).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from histact import __version__
from histact.emg import DEFAULT_CUTOFF_HZ, DEFAULT_ORDER, EmgSettings, process_trials
from histact.emg_bounds import DEFAULT_MUSCLE_MAP, load_muscle_map
from histact.errors import HistactError
from histact.io.atomic import write_together
from histact.io.sto import read_sto, write_sto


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
            "Writes DIR/<trial>/emg.sto per trial and DIR/emg.json. Everything is computed "
            "before anything is written, and the files are written all or none; on bad input "
            "nothing is written (exit code 2)."
        ),
    )
    parser.add_argument(
        "trials", nargs="+", type=Path, metavar="TRIAL", help="trial directory or analog .sto"
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--cutoff",
        type=float,
        default=DEFAULT_CUTOFF_HZ,
        metavar="HZ",
        help=f"low-pass cutoff (default {DEFAULT_CUTOFF_HZ:g} Hz, the paper's)",
    )
    parser.add_argument(
        "--order",
        type=int,
        default=DEFAULT_ORDER,
        help=f"Butterworth order of each pass (default {DEFAULT_ORDER})",
    )
    parser.add_argument(
        "--keep-offset",
        action="store_true",
        help="do not subtract each channel's mean before rectifying",
    )
    parser.add_argument(
        "--channels",
        nargs="+",
        default=(),
        metavar="LABEL",
        help="EMG channel labels (default: the channels the muscle map recognises)",
    )
    parser.add_argument(
        "--muscle-map",
        type=Path,
        default=DEFAULT_MUSCLE_MAP,
        metavar="FILE",
        help="muscle map .toml (default: configs/muscle_map.toml)",
    )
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
    settings = EmgSettings(
        cutoff_hz=args.cutoff,
        order=args.order,
        remove_offset=not args.keep_offset,
        channels=tuple(args.channels),
    )
    muscle_map = load_muscle_map(args.muscle_map)
    files = {}
    for trial in args.trials:
        name = trial_name(trial)
        if name in files:
            raise HistactError(trial, f"two trials are named {name!r}; give each trial once")
        files[name] = analog_file(trial)
    analog = {name: read_sto(path) for name, path in files.items()}
    processed = process_trials(analog, muscle_map, settings, sources=files)

    record = {
        "histact_version": __version__,
        "settings": {
            "cutoff_hz": settings.cutoff_hz,
            "order": settings.order,
            "zero_phase": True,
            "remove_offset": settings.remove_offset,
            "muscle_map": str(args.muscle_map),
        },
        "channels": {
            channel: muscle_map.muscle_for_channel(channel)
            for channel in processed.normalization.channels
        },
        "normalization": processed.normalization.record(),
        "trials": {name: str(path) for name, path in files.items()},
    }
    text = json.dumps(record, indent=2) + "\n"
    writers = {
        args.out / name / "emg.sto": (lambda path, table=table: write_sto(path, table))
        for name, table in processed.trials.items()
    }
    writers[args.out / "emg.json"] = lambda path: path.write_text(text, encoding="utf-8")
    write_together(writers)
    channels = ", ".join(processed.normalization.channels)
    print(f"wrote {len(processed.trials)} trial(s) of EMG ({channels}) under {args.out}")
    return 0
