import os
import stat
from pathlib import Path

import pytest

from histact.errors import HistactError
from histact.io.atomic import atomic_write, file_record, staged_directory, write_together


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "out.sto"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_write(target) as handle:
        handle.write("half of the new")
        raise RuntimeError("stop")
    assert target.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.sto"]


def test_a_failed_first_write_creates_nothing(tmp_path):
    target = tmp_path / "sub" / "new.trc"
    with pytest.raises(ValueError), atomic_write(target) as handle:
        handle.write("x")
        raise ValueError("bad table")
    assert not target.exists()
    assert list(target.parent.iterdir()) == []


def test_a_written_file_has_the_permissions_open_would_give(tmp_path):
    mask = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "a.txt") as handle:
            handle.write("done")
    finally:
        os.umask(mask)
    mode = stat.S_IMODE((tmp_path / "a.txt").stat().st_mode)
    assert mode == 0o644
    assert (tmp_path / "a.txt").read_text() == "done"


# ------------------------------------------------------------- several files, all or none


def test_staged_directory_makes_a_new_directory_in_one_step(tmp_path):
    out = tmp_path / "a" / "out"
    with staged_directory(out) as staging:
        (staging / "x.txt").write_text("x")
        (staging / "sub").mkdir()
        (staging / "sub" / "y.txt").write_text("y")
    assert (out / "x.txt").read_text() == "x" and (out / "sub" / "y.txt").read_text() == "y"
    assert sorted(p.name for p in out.parent.iterdir()) == ["out"]  # no staging left


def test_staged_directory_failure_changes_nothing(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "x.txt").write_text("old")
    with pytest.raises(RuntimeError, match="half way"):
        with staged_directory(out) as staging:
            (staging / "x.txt").write_text("new")
            raise RuntimeError("half way")
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert [p.name for p in out.iterdir()] == ["x.txt"] and (out / "x.txt").read_text() == "old"


def test_staged_directory_merges_or_replaces_an_existing_directory(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("the user's")
    (out / "x.txt").write_text("old")
    with staged_directory(out) as staging:
        (staging / "x.txt").write_text("new")
    assert (out / "x.txt").read_text() == "new" and (out / "keep.txt").exists()
    with staged_directory(out, replace_all=True) as staging:
        (staging / "y.txt").write_text("only")
    assert [p.name for p in out.iterdir()] == ["y.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_staged_directory_puts_back_what_a_failed_move_replaced(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    for name in ("a", "b", "c"):
        (out / name).write_text(f"old {name}")
    real, moved = os.replace, []

    def failing(source, target):
        if Path(target).parent == out:
            moved.append(Path(target).name)
            if len(moved) == 3:
                raise OSError("disk full")
        real(source, target)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(HistactError, match=r"out: cannot write \(disk full\)"):
        with staged_directory(out) as staging:
            for name in ("a", "b", "c", "d"):
                (staging / name).write_text(f"new {name}")
    monkeypatch.setattr(os, "replace", real)
    assert {p.name: p.read_text() for p in out.iterdir()} == {
        "a": "old a",
        "b": "old b",
        "c": "old c",
    }
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_staged_directory_names_the_users_file_in_errors(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(HistactError) as caught:
        with staged_directory(out) as staging:
            raise HistactError(staging / "grf.mot", "labels must be unique")
    assert caught.value.source == str(out / "grf.mot")
    assert not out.exists()
    with pytest.raises(HistactError, match="not a directory"):
        (tmp_path / "file").write_text("")
        with staged_directory(tmp_path / "file"):
            pass


def test_write_together_writes_every_file_or_none(tmp_path):
    first, second = tmp_path / "one" / "a.txt", tmp_path / "two" / "b.txt"
    second.parent.mkdir()
    second.write_text("old")

    def broken(path):
        path.write_text("partial")
        raise HistactError(path, "cannot be written")

    with pytest.raises(HistactError) as caught:
        write_together({first: lambda p: p.write_text("a"), second: broken})
    assert caught.value.source == str(second)  # the target, not the temporary file
    assert not first.exists() and second.read_text() == "old"
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["b.txt", "one", "two"]
    write_together({first: lambda p: p.write_text("a"), second: lambda p: p.write_text("b")})
    assert first.read_text() == "a" and second.read_text() == "b"
    assert oct(first.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def test_file_record_has_size_and_digest(tmp_path):
    path = tmp_path / "x.bin"
    path.write_bytes(b"abc")
    assert file_record(path) == {
        "path": str(path),
        "bytes": 3,
        "sha256": "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
    }
    assert file_record(None) is None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
