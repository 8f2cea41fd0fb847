"""``histact subjects --out DIR``: synthetic subjects with a known truth (C3D + truth files).

Every option is a field of :class:`histact.subjects.settings.SubjectsSettings` (``--k-hist``
is ``k_hist``); the command is the stage :mod:`histact.stages.subjects` (run, then write).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from pathlib import Path

from histact.errors import HistactError
from histact.settings import add_arguments, from_arguments
from histact.subjects.settings import SubjectsSettings

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "subjects",
        help="synthetic subjects with a known truth: C3D trials and the truth beside them",
        description=(
            "Make synthetic lab sessions like those of Kosterina et al. (2013), from the default "
            "model scaled to each subject: DIR/Sxx/<trial>.c3d (static_01, three MVIC trials, "
            "heel_raise_01 with 3 cycles and a 3 s hold on the toes, squat_01 with 3 cycles; "
            "the pilot subject also squat_slow_01, squat_fast_01 and both with 2 x 20 kg at the "
            "shoulders), Vicon-style (Plug-in-Gait markers from the model with soft-tissue "
            "noise, two type-2 plates whose loads are the model's own inverse dynamics, raw EMG "
            "of RecFem, TibAnt, MedGas and Sol made from the truth's excitation). The truth "
            "beside: DIR/Sxx/truth/ (model.osim, truth.json, per trial coordinates, "
            "generalized forces, muscle forces, activations with and without the history "
            "effect, excitation, work and dF); DIR/subjects.json and DIR/study.toml (run "
            "'histact study DIR/study.toml --out OUT'). The same options give the same bytes."
        ),
        epilog=(
            "Truths: 'history' puts dF = K_hist*W*A (Kosterina et al. 2013) into the muscles "
            "(the activation compensates c of it), 'plain' none, 'mcgowan' the force depression "
            "of McGowan et al. 2010. Example: histact subjects --out raw --truth history "
            "--k-hist 10; then import one with: histact import DIR/S01/heel_raise_01.c3d"
        ),
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="DIR", help="directory to write into"
    )
    one_of = ("k_hist", "k_hist_file")
    others = tuple(f.name for f in dataclasses.fields(SubjectsSettings) if f.name not in one_of)
    add_arguments(parser, SubjectsSettings, skip=one_of)
    add_arguments(parser.add_mutually_exclusive_group(), SubjectsSettings, skip=others)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from histact.stages import subjects

    if args.out.exists() and not args.out.is_dir():
        raise HistactError(args.out, "exists and is not a directory")
    settings = from_arguments(args, SubjectsSettings)
    inputs = subjects.SubjectsInputs(scratch=args.out.absolute().parent)
    result = subjects.run(inputs, settings).write(args.out)
    log.info(
        f"wrote {len(result.c3d_files)} trials of {settings.subjects} synthetic subjects (seed "
        f"{settings.seed}; {result.manifest['truth']['line']}) to {args.out} in "
        f"{result.seconds['total']:.1f} s"
    )
    log.info(f"  truth: {args.out}/Sxx/truth/; study config: {args.out / 'study.toml'}")
    return 0
