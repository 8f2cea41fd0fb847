"""What the fuzz tests (tests/test_fuzz_readers.py) and the long fuzz run
(benchmarks/bench_fuzz.py) share: the readers, their seed files and the mutations.

A reader may refuse a spoiled file only with :class:`histact.errors.HistactError` (one line
naming the file); any other exception is a crash. A mutation is a short list of edits of a
good file's bytes (:func:`mutate`): a bit flipped, bytes overwritten, inserted, deleted or
repeated, the file cut short; for text files also a token (a number, a word) replaced by
another from :data:`TOKENS`, which reaches the parsers past the first line.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
for _folder in (HERE, HERE / "bad_inputs"):  # c3d_builder, good_files
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

#: Replacement tokens for text formats: numbers of every shape, words, separators.
TOKENS = (
    b"0", b"-0", b"1e308", b"-1e309", b"1e-320", b"nan", b"NaN", b"  NaN", b"inf", b"-Infinity",
    b"", b" ", b"\t", b"\r\n", b"\n", b"\x00", b"abc", b"1,5", b"1.2.3", b"--1", b"0x10",
    b"99999999999999999999", b"-1", b"2", b"yes", b"no", b"maybe", b"endheader", b"\xff\xfe",
    b"<", b">", b"</", b"/>", b'"', b"'", b"=", b"[", b"]", b"{", b"#",
)  # fmt: skip
_TOKEN = re.compile(rb"[-+0-9.eE]+|[A-Za-z_]+|\s+|.", re.DOTALL)

# An edit: (kind, where as a fraction of the file, an integer argument).
Edit = tuple[str, float, int]
KINDS = ("flip", "set", "insert", "delete", "repeat", "cut", "token")


def mutate(data: bytes, edits: Sequence[Edit], *, text: bool) -> bytes:
    """``data`` with ``edits`` applied in turn (``token`` edits only on text files)."""
    out = bytearray(data)
    for kind, where, value in edits:
        at = min(int(where * len(out)), max(len(out) - 1, 0))
        if kind == "flip" and out:
            out[at] ^= 1 << (value % 8)
        elif kind == "set" and out:
            out[at] = value % 256
        elif kind == "insert":
            out[at:at] = bytes([value % 256]) * (1 + value % 7)
        elif kind == "delete":
            del out[at : at + 1 + value % 64]
        elif kind == "repeat":
            out[at:at] = out[at : at + 1 + value % 512]
        elif kind == "cut":
            del out[at:]
        elif kind == "token" and text:
            tokens = [m.span() for m in _TOKEN.finditer(out)]
            if tokens:
                start, end = tokens[min(int(where * len(tokens)), len(tokens) - 1)]
                out[start:end] = TOKENS[value % len(TOKENS)]
    return bytes(out)


@dataclass(frozen=True)
class Target:
    """One reader: its seed file (a good file), whether it is text, and the call."""

    name: str
    seed: Path
    text: bool
    read: Callable[[Path], object]


def _c3d(path):
    from histact.io.c3d import read_c3d

    return read_c3d(path)


def _trc(path):
    from histact.io.trc import read_trc

    return read_trc(path)


def _sto(path):
    from histact.io.sto import read_sto

    return read_sto(path)


def _osim(path):
    from histact.model.osim import load_model

    return load_model(path)


def _external_loads(path):
    from histact.io.external_loads import read_external_loads

    return read_external_loads(path)


def _study_config(path):
    from histact.study import read_config

    return read_config(path)


def _muscle_map(path):
    from histact.emg_bounds import load_muscle_map

    return load_muscle_map(path)


def _ik_tasks(path):
    from histact.algorithms.inverse_kinematics import read_ik_tasks

    return read_ik_tasks(path)


def make_targets(folder: Path) -> dict[str, Target]:
    """The readers and their seed files, written into ``folder`` (a few seconds)."""
    from good_files import make_good

    from histact.cli import main
    from histact.resources import DEFAULT_MODEL, DEFAULT_MUSCLE_MAP, DEFAULT_STUDY_CONFIG

    good = make_good(folder)
    imported = folder / "imported"
    assert main(["-q", "import", str(good.c3d), "--out", str(imported)]) == 0
    # An ExternalLoads file for grf.mot (the import writes one only for measured loads).
    from histact.io.external_loads import ExternalForce, ExternalLoads, write_external_loads

    loads = folder / "grf_loads.xml"
    plates = [
        ExternalForce(f"plate{n}", f"calcn_{side}", f"{n}_ground_force_v", f"{n}_ground_force_p",
                      f"{n}_ground_torque_", data_source_name="grf.mot")
        for n, side in ((1, "l"), (2, "r"))
    ]  # fmt: skip
    write_external_loads(loads, ExternalLoads(tuple(plates), datafile="imported/grf.mot"))
    ik_tasks = folder / "ik_tasks.toml"
    ik_tasks.write_text(
        "[markers]\nRASI = 10.0\nLASI = 1.0\n[coordinates.pelvis_tilt]\nweight = 0.1\n"
        'value_type = "manual_value"\nvalue = 0.0\n',
        encoding="utf-8",
    )
    targets = (
        Target("c3d", good.c3d, False, _c3d),
        Target("trc", good.trc, True, _trc),
        Target("mot", good.mot, True, _sto),
        Target("sto_grf", imported / "grf.mot", True, _sto),
        Target("osim", DEFAULT_MODEL, True, _osim),
        Target("external_loads_xml", loads, True, _external_loads),
        Target("study_toml", DEFAULT_STUDY_CONFIG, True, _study_config),
        Target("muscle_map_toml", DEFAULT_MUSCLE_MAP, True, _muscle_map),
        Target("ik_tasks_toml", ik_tasks, True, _ik_tasks),
    )
    return {target.name: target for target in targets}


def read_spoiled(target: Target, data: bytes, folder: Path) -> str:
    """Write ``data`` beside the seed's name in ``folder`` and read it: ``"read"`` or
    ``"refused"`` (a HistactError); any other exception propagates (a crash)."""
    from histact.errors import HistactError

    path = folder / target.seed.name
    path.write_bytes(data)
    try:
        target.read(path)
    except HistactError as error:
        assert "\n" not in str(error.message), error.message
        return "refused"
    return "read"
