"""What every stage result shares: writing its files and its record all or none."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from histact.errors import HistactError

PathLike = str | os.PathLike[str]
Writer = Callable[[Path], None]


def write_files(directory: PathLike, files: dict[str, Writer]) -> list[Path]:
    """Write ``files`` ({name relative to ``directory``: writer}) all or none."""
    from histact.io.atomic import write_together

    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise HistactError(directory, "exists and is not a directory")
    targets = {directory / name: writer for name, writer in files.items()}
    write_together(targets)
    return list(targets)


def json_writer(record: dict[str, Any]) -> Writer:
    """A writer of ``record`` as histact's JSON (:func:`histact.provenance.json_text`)."""
    from histact.provenance import json_text

    text = json_text(record)

    def write(path: Path) -> None:
        path.write_text(text, encoding="utf-8")

    return write


def table_writer(table, **options) -> Writer:
    """A writer of a :class:`~histact.tables.TimeSeriesTable` as .sto/.mot."""
    from histact.io.sto import write_sto

    return lambda path: write_sto(path, table, **options)


def load_input(value, reader: Callable[[Any], Any]):
    """``value`` read with ``reader`` when it is a path; (object, path or None)."""
    if value is None:
        return None, None
    if isinstance(value, str | os.PathLike):
        return reader(value), Path(value)
    return value, None
