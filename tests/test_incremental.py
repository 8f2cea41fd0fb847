"""Stage keys and manifests (histact.incremental): a recorded input hash is trusted only while
the file keeps the size and modification time it had when hashed; a file rewritten with other
content (which changes its time) is read again and changes the key."""

from __future__ import annotations

import math
import os

import numpy as np

from histact import incremental
from histact.incremental import Hashes, Manifest, stage_key


def _entry(tmp_path, inputs):
    """The manifest entry of a stage run on ``inputs``, written and read back."""
    manifest = Manifest(tmp_path)
    output = tmp_path / "out.txt"
    output.write_text("result", encoding="utf-8")
    key = stage_key("ik", inputs, {"a": 1}, Hashes())
    manifest.record("ik", key, [output], Hashes(), 0.1)
    manifest.write()
    return Manifest.read(tmp_path).stages["ik"], key


class _Counting(Hashes):
    """Hashes that counts the files it reads."""

    def __init__(self):
        super().__init__()
        self.read = []

    def __call__(self, path):
        signature = incremental._signature(os.stat(path))
        if signature not in self._known and signature not in incremental._COMPUTED:
            self.read.append(os.path.basename(path))
        return super().__call__(path)


def test_a_recorded_hash_is_trusted_while_size_and_time_are_the_recorded_ones(
    tmp_path, monkeypatch
):
    markers = tmp_path / "markers.trc"
    markers.write_bytes(b"x" * 1000)
    entry, key = _entry(tmp_path, {"markers": markers, "weights": None})
    monkeypatch.setattr(incremental, "_COMPUTED", {})  # another process: only the record
    assert entry["input_stat"]["markers"] == [1000, os.stat(markers).st_mtime_ns]

    hashes = _Counting()
    hashes.seed_inputs({"markers": markers, "weights": None}, entry)
    again = stage_key("ik", {"markers": markers, "weights": None}, {"a": 1}, hashes)
    assert again.key == key.key and hashes.read == []  # not read again

    # The same bytes, touched (another time): read again, the same key.
    stamp = os.stat(markers)
    os.utime(markers, ns=(stamp.st_atime_ns, stamp.st_mtime_ns + 10**9))
    hashes = _Counting()
    hashes.seed_inputs({"markers": markers}, entry)
    assert stage_key("ik", {"markers": markers, "weights": None}, {"a": 1}, hashes).key == key.key
    assert hashes.read == ["markers.trc"]

    # Other content of the same size (written later: another time): another key.
    markers.write_bytes(b"y" * 1000)
    os.utime(markers, ns=(stamp.st_atime_ns, stamp.st_mtime_ns + 2 * 10**9))
    hashes = _Counting()
    hashes.seed_inputs({"markers": markers}, entry)
    changed = stage_key("ik", {"markers": markers, "weights": None}, {"a": 1}, hashes)
    assert changed.key != key.key and hashes.read == ["markers.trc"]


def test_an_entry_without_recorded_stats_reads_every_input(tmp_path, monkeypatch):
    """A manifest written before the stats were recorded: nothing is trusted."""
    markers = tmp_path / "markers.trc"
    markers.write_bytes(b"x" * 10)
    entry, key = _entry(tmp_path, {"markers": markers})
    monkeypatch.setattr(incremental, "_COMPUTED", {})  # another process: only the record
    del entry["input_stat"]
    hashes = _Counting()
    hashes.seed_inputs({"markers": markers}, entry)
    assert stage_key("ik", {"markers": markers}, {"a": 1}, hashes).key == key.key
    assert hashes.read == ["markers.trc"]


def test_a_file_renamed_keeps_its_hash_without_being_read_again(tmp_path):
    """A staging folder swapped into place: its files' hashes are not computed again."""
    staged = tmp_path / "staging" / "id.sto"
    staged.parent.mkdir()
    staged.write_bytes(b"z" * 5000)
    digest = Hashes()(staged)
    final = tmp_path / "trial"
    (tmp_path / "staging").rename(final)
    hashes = _Counting()
    assert hashes(final / "id.sto") == digest and hashes.read == []
    (final / "id.sto").write_bytes(b"w" * 5000)  # rewritten in place: read again
    os.utime(final / "id.sto", ns=(0, os.stat(final / "id.sto").st_mtime_ns + 10**9))
    assert hashes(final / "id.sto") != digest and hashes.read == ["id.sto"]


def test_a_stage_run_again_reads_only_the_outputs_it_rewrote(tmp_path, monkeypatch):
    """A stage whose key changed runs again and may leave some of its outputs as they were
    (the evaluation's solves on a rerun with another K_hist): entering its new outputs takes
    the recorded hash of a file with its recorded size and time (Hashes.seed_outputs), reads
    the ones rewritten, and records every hash right."""
    import hashlib

    kept, rewritten = tmp_path / "solves.npz", tmp_path / "rows.csv"
    kept.write_bytes(b"s" * 4000)
    rewritten.write_bytes(b"r" * 100)
    manifest = Manifest(tmp_path)
    manifest.record("evaluate", stage_key("evaluate", {}, {"K": 10}, Hashes()), [kept, rewritten],
                    Hashes(), 0.1)  # fmt: skip
    manifest.write()
    entry = Manifest.read(tmp_path).stages["evaluate"]
    monkeypatch.setattr(incremental, "_COMPUTED", {})  # another process: only the record
    rewritten.write_bytes(b"R" * 100)  # the same size, rewritten later
    stamp = os.stat(rewritten)
    os.utime(rewritten, ns=(stamp.st_atime_ns, stamp.st_mtime_ns + 10**9))
    hashes = _Counting()
    hashes.seed_outputs(tmp_path, entry)
    again = Manifest(tmp_path)
    new = again.record("evaluate", stage_key("evaluate", {}, {"K": 20}, hashes),
                       [kept, rewritten], hashes, 0.1)  # fmt: skip
    assert hashes.read == ["rows.csv"]  # the solves not read again
    for path in (kept, rewritten):
        assert new["outputs"][path.name] == hashlib.sha256(path.read_bytes()).hexdigest()
    hashes = _Counting()
    kept.write_bytes(b"t" * 4000)  # a kept file changed after all: read
    os.utime(kept, ns=(0, os.stat(kept).st_mtime_ns + 10**9))
    hashes.seed_outputs(tmp_path, entry)
    assert hashes(kept) == hashlib.sha256(b"t" * 4000).hexdigest() and hashes.read == [kept.name]


def test_record_text_is_the_standard_librarys():
    """json_text writes records without json's indenting encoder (a list of numbers in one
    join): the text must be the standard library's, NaN as null, for every kind of value a
    record holds (empty and nested containers, numbers of every spelling, NumPy values,
    non-string keys, escapes)."""
    import json

    from histact.provenance import json_default, json_text, nan_free

    record = {
        "empty": [[], {}, [[]], {"x": []}],
        "numbers": [1, 2.5, -0.0, 1e-8, 1e22, 10**20, 0.1, -3],
        "mixed": [True, None, 1, 2.0, "s", False],
        "non_finite": [math.nan, math.inf, -math.inf, 1.0],
        "numpy": {"scalar": np.float64(0.1), "int": np.int64(7), "array": np.arange(3.0)},
        "tuple": (1, [2, {"y": (3,)}]),
        "text": 'ünï\u2028"q\\\n\t',
        3: "int key",
        1.5: "float key",
        None: math.nan,
        True: False,
    }
    plain = nan_free(json.loads(json.dumps(record, default=json_default, allow_nan=True)))
    assert json_text(record) == json.dumps(plain, indent=2, allow_nan=False) + "\n"
    assert json.loads(json_text(record))["non_finite"] == [None, None, None, 1.0]
