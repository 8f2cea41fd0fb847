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


def text_writer(text: str) -> Writer:
    """A writer of ``text`` (UTF-8)."""
    return lambda path: path.write_text(text, encoding="utf-8")


def table_writer(table, text: str | None = None, **options) -> Writer:
    """A writer of a :class:`~histact.tables.TimeSeriesTable` as .sto/.mot, for
    :func:`write_files` (which writes a temporary file and renames it: the text goes straight
    into it, not through a second temporary file of :func:`~histact.io.sto.write_sto`);
    ``text``: its :func:`~histact.io.sto.sto_text`, where the caller made it already."""
    from histact.io.sto import remember_written, sto_text

    def write(path: Path) -> None:
        with open(path, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(sto_text(path, table, **options) if text is None else text)
        remember_written(path, table, options.get("significant_digits"))  # (renamed: same file)

    return write


def load_input(value, reader: Callable[[Any], Any]):
    """``value`` read with ``reader`` when it is a path; (object, path or None)."""
    if value is None:
        return None, None
    if isinstance(value, str | os.PathLike):
        return reader(value), Path(value)
    return value, None


def setup_record(path: PathLike | None, tool: str) -> dict | None:
    """The record of the OpenSim setup a stage's inputs came from (``tool``: ik, id or so):
    its file record and what histact read but does not apply the same way (the reader's
    notes). None without a setup."""
    from histact.io import opensim_setup
    from histact.provenance import file_record

    if path is None:
        return None
    reader = {
        "ik": opensim_setup.read_ik_setup,
        "id": opensim_setup.read_id_setup,
        "so": opensim_setup.read_so_setup,
    }[tool]
    return {**file_record(path), "notes": list(reader(path).notes)}


class SetupInputs:
    """How an OpenSim setup written into ``directory`` names a stage's inputs: the file an
    input came from, relative to ``directory``; an input the setup cannot name as it is (given
    in memory, or read differently from what its file says) is written beside the setup as
    ``<stem>_<suffix>`` (:attr:`files`, to write with the stage's other files)."""

    def __init__(self, directory: PathLike, stem: str):
        self.directory = Path(directory).resolve()
        self.stem = stem
        self.files: dict[str, Writer] = {}

    def name(self, record: dict | None, unsaved: Any, suffix: str, writer) -> str | None:
        """The setup's name for an input whose provenance record is ``record`` (None: not
        given): ``<stem>_<suffix>``, written by ``writer(unsaved)``, when ``unsaved`` is not
        None (the input as histact used it), else the file the record names."""
        from histact.io.opensim_setup import relative_name

        if unsaved is not None:
            name = f"{self.stem}_{suffix}"
            self.files[name] = writer(unsaved)
            return name
        if record is None:
            return None
        return relative_name(record["path"], self.directory)

    def model(self, record: dict | None, model) -> str | None:
        """The model's name (an in-memory model written as ``<stem>_model.osim``)."""

        def writer(value):
            def write(path: Path) -> None:
                from histact.model.osim import to_xml_string

                path.write_text(to_xml_string(value), encoding="utf-8")

            return write

        return self.name(record, model, "model.osim", writer)

    def table(self, record: dict | None, table, suffix: str) -> str | None:
        """A .sto/.mot input's name (an in-memory table written as ``<stem>_<suffix>``)."""
        return self.name(record, table, suffix, table_writer)
