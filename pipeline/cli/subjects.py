"""``histact subjects --out DIR``: synthetic lab trials (C3D + ground truth) for the demo."""

from __future__ import annotations

import argparse
from pathlib import Path

from histact.errors import HistactError
from histact.subjects.synthetic import COHORT_SIZE, MOVEMENTS, TRIAL_FILES, generate_subjects


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "subjects",
        help="synthetic subjects' C3D trials (static, heel raise, squat, MVIC) and their truth",
        description=(
            "Make synthetic lab sessions like those of Kosterina et al. (2013): for each subject "
            "S01, S02, ... write DIR/Sxx/<trial>.c3d for the trials "
            + ", ".join(TRIAL_FILES[movement] for movement in MOVEMENTS)
            + ". Each C3D is Vicon-style: Plug-in-Gait markers in mm at 100 Hz (Z up, subject "
            "facing +X), two type-2 force plates (Fx Fy Fz Mx My Mz) and EMG of RecFem, "
            "TibAnt, MedGas and Sol on both sides (V) at 1000 Hz. Beside each C3D, "
            "<trial>.truth.json records every parameter the trial was made from (subject size, "
            "timing, the solved poses, EMG envelopes, plate geometry); DIR/subjects.json lists "
            "the subjects. The same --seed always gives the same files."
        ),
        epilog=(
            "Import one with: histact import DIR/S01/heel_raise_01.c3d --out OUT; or run the "
            "whole study on them: histact study --input DIR --out OUT"
        ),
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="directory to write into"
    )
    parser.add_argument(
        "--subjects",
        type=int,
        default=COHORT_SIZE,
        metavar="N",
        help="number of subjects (default %(default)s, the cohort size of the reference study)",
    )
    parser.add_argument(
        "--seed", type=int, default=0, metavar="S", help="random seed (default %(default)s)"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    if args.subjects < 1:
        raise HistactError("--subjects", f"must be at least 1, not {args.subjects}")
    if args.out.exists() and not args.out.is_dir():
        raise HistactError(args.out, "exists and is not a directory")
    written = generate_subjects(args.out, n_subjects=args.subjects, seed=args.seed)
    trials = [path for path in written if path.suffix == ".c3d"]
    print(
        f"wrote {len(trials)} trials of {args.subjects} synthetic subjects (seed {args.seed}) "
        f"to {args.out}"
    )
    for path in trials:
        print(f"  {path}")
    return 0
