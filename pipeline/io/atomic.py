"""Write files so that a failure never leaves a half-written output behind."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import IO

from histact.errors import HistactError


def _current_umask() -> int:
    """The process's umask, read without changing it: ``os.umask`` can only be read by setting
    it, which for a moment changes it for every thread of the process. Linux states it in
    /proc/self/status; elsewhere a probe file created with mode 0o777 shows it."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    probe = tempfile.mkdtemp(prefix=".histact-umask.")
    try:
        path = os.path.join(probe, "probe")
        os.close(os.open(path, os.O_CREAT | os.O_WRONLY, 0o777))
        return 0o777 & ~os.stat(path).st_mode
    finally:
        shutil.rmtree(probe, ignore_errors=True)


def readable_mode() -> int:
    """The mode ``open()`` gives a new file under the current umask (0o644 under 022)."""
    return 0o666 & ~_current_umask()


def write_error(target: str | os.PathLike[str], error: OSError) -> HistactError:
    """An OSError met while writing ``target``, as one line naming it: a file where a folder
    must be (``cannot write: <file> is a file, not a directory``), or the system's reason
    (``cannot write (Permission denied)``, ``(No space left on device)``)."""
    target = Path(target)
    for parent in target.parents:
        if parent.is_symlink() or parent.exists():
            if not parent.is_dir():
                return HistactError(target, f"cannot write: {parent} is a file, not a directory")
            break
    reason = error.strerror or str(error) or type(error).__name__
    return HistactError(target, f"cannot write ({reason})")


def _temporary_beside(target: Path) -> str:
    """A new empty temporary file in ``target``'s folder (made if needed)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    os.close(fd)
    return name


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike[str], mode: str = "w", **open_kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it onto ``path`` only if the block succeeds.

    On any exception the temporary file is removed and ``path`` is left as it was; an OSError
    (no space left, permission denied, a file where a folder must be) becomes a
    :class:`HistactError` naming ``path`` (:func:`write_error`).
    """
    target = Path(path)
    try:
        tmp_name = _temporary_beside(target)
    except OSError as error:
        raise write_error(target, error) from error
    try:
        with open(tmp_name, mode, **open_kwargs) as handle:
            yield handle
        # mkstemp makes the file private (0600); give it the permissions open() would have.
        os.chmod(tmp_name, readable_mode())
        os.replace(tmp_name, target)
    except BaseException as error:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        if isinstance(error, OSError):
            raise write_error(target, error) from error
        raise


def file_record(path: str | os.PathLike[str] | None) -> dict | None:
    """:func:`histact.provenance.file_record` (kept here for callers of this module)."""
    from histact.provenance import file_record as record

    return record(path)


def _name_the_target(error: HistactError, staging: Path, target_dir: Path) -> HistactError:
    """An error about a file in the staging directory, re-aimed at the file the user asked for."""
    if error.source is not None:
        with contextlib.suppress(ValueError):
            relative = Path(error.source).relative_to(staging)
            return HistactError(target_dir / relative, error.message)
    return error


@contextlib.contextmanager
def staged_directory(
    directory: str | os.PathLike[str], *, replace_all: bool = False
) -> Iterator[Path]:
    """Write a directory of outputs all or none.

    Yields a hidden staging directory beside ``directory``; write every output into it. When
    the block succeeds the outputs go into place: a new ``directory`` is the staging directory
    renamed (one atomic step). Into an existing one, with ``replace_all`` the whole directory
    is swapped for the new one (the old one removed only once the new one is in place);
    otherwise each entry is moved in, any entry it replaces set aside until all are in, so a
    failure puts back what was there and leaves nothing new. On any exception nothing in
    ``directory`` changes and the staging directory is removed. A HistactError about a staged
    file is re-raised naming the file in ``directory``.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise HistactError(directory, "exists and is not a directory")
    try:
        directory.parent.mkdir(parents=True, exist_ok=True)
        scratch = Path(
            tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent)
        )
    except OSError as error:
        raise write_error(directory, error) from error
    fresh, previous = scratch / "new", scratch / "previous"
    try:
        fresh.mkdir(mode=0o777 & ~_current_umask())
        try:
            yield fresh
        except HistactError as error:
            raise _name_the_target(error, fresh, directory) from error
        except OSError as error:
            raise write_error(_target_of(error.filename, fresh, directory), error) from error
        try:
            _move_in(fresh, previous, directory, replace_all)
        except OSError as error:
            raise write_error(directory, error) from error
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _target_of(filename, staging: Path, directory: Path) -> Path:
    """The file the user asked for that a staged ``filename`` stands for (else ``directory``)."""
    if filename is not None:
        with contextlib.suppress(ValueError, TypeError):
            return directory / Path(os.fsdecode(filename)).relative_to(staging)
    return directory


def _move_in(fresh: Path, previous: Path, directory: Path, replace_all: bool) -> None:
    """The staged outputs into place (see :func:`staged_directory`)."""
    if not directory.exists():
        os.replace(fresh, directory)
    elif replace_all:
        os.replace(directory, previous)
        try:
            os.replace(fresh, directory)
        except BaseException:
            os.replace(previous, directory)
            raise
    else:
        previous.mkdir()
        placed: list[str] = []
        try:
            for entry in sorted(p.name for p in fresh.iterdir()):
                placed.append(entry)
                if (directory / entry).exists():
                    os.replace(directory / entry, previous / entry)
                os.replace(fresh / entry, directory / entry)
        except BaseException:
            for entry in reversed(placed):
                with contextlib.suppress(OSError):
                    _remove(directory / entry)
                if (previous / entry).exists():
                    with contextlib.suppress(OSError):
                        os.replace(previous / entry, directory / entry)
            raise


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def write_together(writers: Mapping[Path, Callable[[Path], None]]) -> None:
    """Write several files, possibly in different directories, all or none.

    ``writers`` maps each target to a function that writes a file at the path it is given.
    Every file is written under a temporary name beside its target, then all are renamed into
    place; a failure while writing any of them leaves every target as it was. A HistactError
    about a temporary file is re-raised naming its target.
    """
    staged: list[tuple[Path, Path]] = []
    mode = readable_mode()
    target = None
    try:
        for target, write in writers.items():
            target = Path(target)
            name = _temporary_beside(target)
            staged.append((Path(name), target))
            try:
                write(Path(name))
            except HistactError as error:
                if error.source is not None and Path(error.source) == Path(name):
                    raise HistactError(target, error.message) from error
                raise
            os.chmod(name, mode)  # mkstemp makes the file private (0600)
        for temporary, target in staged:
            os.replace(temporary, target)
    except OSError as error:
        raise write_error(target, error) from error
    finally:
        for temporary, _ in staged:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(temporary)
