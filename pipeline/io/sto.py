"""OpenSim .sto and .mot files: read into, and write from, a :class:`TimeSeriesTable`.

The reader accepts what OpenSim's ``STOFileAdapter`` and the legacy ``Storage`` class read:

* an optional first free-text line, the table's name;
* OpenSim 4 header lines ``key=value`` (``version``, ``nRows``, ``nColumns``, ``inDegrees``,
  ``DataType``, ``DataRate``, ``OpenSimVersion`` ...);
* the old SIMM/Storage header lines ``name X``, ``datacolumns N``, ``datarows N``,
  ``range a b`` (some files, such as OpenSim's ``arm26_motion.mot``, mix both styles);
* ``endheader``, then one line of column labels, the first being ``time``, then the data:
  tab- or whitespace-separated numbers, ``NaN`` in any case, CRLF or LF line ends.

``nRows``/``datarows`` and ``nColumns``/``datacolumns`` (which count the time column) are
checked against the data. Every other header line is kept, in order, in ``table.header``:
``key=value`` lines as ``key: value``, free-text lines as ``line: ""``.

This module also holds the small text helpers the .trc reader shares (:func:`read_text_lines`,
:func:`parse_numeric_rows`, :func:`format_rows`): the numeric block is parsed by pandas'
C tokenizer in one call (exact to the last bit for the shortest round-trip decimals this
module writes), never value by value in Python.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import itertools
import os
import re
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.atomic import atomic_write
from histact.tables import TimeSeriesTable

PathLike = str | os.PathLike[str]

# Header keys the reader interprets and the writer derives from the table itself.
STRUCTURAL_KEYS = ("version", "nRows", "nColumns", "inDegrees")
# Keywords of the old SIMM/Storage header: `keyword value` lines.
SIMM_KEYWORDS = ("name", "datacolumns", "datarows", "range")

# Every case spelling of NaN, signed or not, for pandas' na_values.
NAN_SPELLINGS = tuple(
    sign + "".join(letters)
    for sign in ("", "-", "+")
    for letters in itertools.product(("n", "N"), ("a", "A"), ("n", "N"))
)
_PADDED_DELIMITER = re.compile(r" *\t *")
_NUMBER = re.compile(
    r"[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?)", re.IGNORECASE
)


# --------------------------------------------------------------------------- shared text helpers


def read_text_lines(path: PathLike) -> list[str]:
    """The file's lines, without line ends (LF, CRLF or CR), decoded as UTF-8 or Latin-1.

    A missing file raises :class:`FileNotFoundError` (the CLI reports it); a directory, an
    unreadable or a binary file raises :class:`HistactError`.
    """
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise
    except OSError as error:
        raise HistactError(path, f"cannot read the file ({error.strerror or error})") from None
    if b"\x00" in raw[:65536]:
        raise HistactError(path, "binary file, not a text table")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.replace("\r\n", "\n").replace("\r", "\n").split("\n")


def split_cells(line: str, delimiter: str | None) -> list[str]:
    """Cells of one line: split at tabs (cells stripped) or, with ``None``, at any whitespace."""
    if delimiter is None:
        return line.split()
    return [cell.strip() for cell in line.split(delimiter)]


def count_cells(lines: Sequence[str], delimiter: str | None) -> np.ndarray:
    """Number of cells on each (stripped) line, as :func:`split_cells` would split it."""
    if delimiter is None:
        return np.fromiter((len(line.split()) for line in lines), dtype=np.int64, count=len(lines))
    return np.fromiter(
        (line.count(delimiter) + 1 for line in lines), dtype=np.int64, count=len(lines)
    )


def parse_numeric_rows(
    path: PathLike,
    lines: Sequence[str],
    line_numbers: Sequence[int],
    width: int,
    delimiter: str | None,
    *,
    column_names: Sequence[str],
    blank_is_missing: bool,
) -> np.ndarray:
    """Parse rows that each have ``width`` cells into a float array, rows × width.

    ``lines`` are stripped data lines (their cell counts already checked), ``line_numbers``
    their 1-based numbers in the file, for messages. Cells may be decimal or E-format numbers,
    ``NaN`` in any case, ``inf``; an empty cell is NaN only if ``blank_is_missing``. A cell
    that is not a number raises :class:`HistactError` naming its line and column.
    """
    if not lines:
        return np.empty((0, width))
    import pandas as pd  # here, not at import: a study rerun that reads no table never loads it

    na_values = [*NAN_SPELLINGS, ""] if blank_is_missing else list(NAN_SPELLINGS)
    text = "\n".join(lines)
    if delimiter is not None and " " in text:
        # Cells padded with spaces ("       NaN", " 1.5 "): OpenSim's readers take them.
        text = _PADDED_DELIMITER.sub(delimiter, text)
    if delimiter == "\t" and blank_is_missing:
        # One cell a line: the same tokenizer and number converter, one column (pandas' cost
        # grows with the columns: a TRC file's 68 took 0.7x as long read this way). An empty
        # cell is an empty line, NaN (skip_blank_lines=False), as an empty cell of a row.
        try:
            column = _read_csv(text.replace("\t", "\n") + "\n", "\t", [0], na_values)[0]
        except (ValueError, pd.errors.ParserError):
            pass  # the full parse below names the cell
        else:
            if column.size == len(lines) * width:
                return column.to_numpy(dtype=np.float64, copy=True).reshape(len(lines), width)
    try:
        frame = _read_csv(text, r"\s+" if delimiter is None else delimiter, range(width), na_values)
    except (ValueError, pd.errors.ParserError) as error:
        _raise_first_bad_cell(path, lines, line_numbers, delimiter, column_names, blank_is_missing)
        raise HistactError(path, f"cannot read the numbers: {error}") from None
    values = frame.to_numpy(dtype=np.float64)
    if values.shape != (len(lines), width):  # defensive: the tokenizer disagreed with our count
        raise HistactError(path, f"data block parsed as {values.shape}, expected {len(lines)} rows")
    return values


def _read_csv(text: str, separator: str, names, na_values: list[str]):
    """pandas' C parser on ``text``: cells split at ``separator``, columns ``names``, every
    cell a float64, only ``na_values`` missing, no quoting, blank lines kept (as NaN)."""
    import pandas as pd

    return pd.read_csv(
        io.BytesIO(text.encode("utf-8")),  # bytes: some 30 % faster to tokenize than str
        sep=separator,
        header=None,
        names=names,
        dtype=np.float64,
        na_values=na_values,
        keep_default_na=False,
        quoting=csv.QUOTE_NONE,
        skip_blank_lines=False,
        engine="c",
    )


def _raise_first_bad_cell(path, lines, line_numbers, delimiter, column_names, blank_is_missing):
    """Slow path, only after a parse failure: find and report the first cell that is no number."""
    for line, number in zip(lines, line_numbers, strict=True):
        for column, cell in enumerate(split_cells(line, delimiter)):
            if cell == "" and blank_is_missing:
                continue
            if not _NUMBER.fullmatch(cell):
                name = column_names[column] if column < len(column_names) else f"#{column + 1}"
                what = "empty cell" if cell == "" else f"{cell!r} is not a number"
                raise HistactError(path, f"line {number}, column {column + 1} ({name}): {what}")


def format_number(value: float) -> str:
    """Shortest decimal that reads back to the same double (Python's repr); NaN as ``NaN``."""
    return "NaN" if value != value else repr(float(value))


def format_rows(
    values: np.ndarray, delimiter: str = "\t", significant_digits: int | None = None
) -> list[str]:
    """One text line per row of a 2-D float array: :func:`format_block`'s lines, as str."""
    values = np.asarray(values, dtype=float)
    if values.shape[0] == 0:
        return []
    return format_block(values, delimiter, significant_digits).decode("ascii").split("\n")


def format_block(
    values: np.ndarray, delimiter: str = "\t", significant_digits: int | None = None
) -> bytes:
    """The rows of a 2-D float array as ASCII text, one line per row (joined by ``\n``, no
    final line end; empty for no rows), the numbers separated by ``delimiter``.

    Each number is the shortest decimal that reads back to the same double (at most 17
    significant digits, the digits of Python's ``repr``), so reading the text back gives the
    identical doubles; NaN is written ``NaN``, infinities ``inf``/``-inf``. The digits come
    from orjson's shortest round-trip formatter (Ryu-style, in Rust: some ten times faster
    than ``repr``), which spells a few numbers differently from ``repr`` with the same digits
    (``1e-8`` for ``1e-08``, ``0.00001`` for ``1e-05``): OpenSim's ``STOFileAdapter``,
    ``Storage`` and ``TRCFileAdapter`` read both. Rows holding an infinity (orjson writes it
    ``null``, as NaN) are written with ``repr``. With ``significant_digits`` each number is
    ``%.<n>g`` instead (no longer exact).
    """
    values = np.asarray(values, dtype=float)
    if values.ndim != 2:
        raise ValueError(f"format_block takes a 2-D array, not shape {values.shape}")
    if values.shape[0] == 0:
        return b""
    if significant_digits is not None:
        return _printf_block(values, delimiter, f"%.{int(significant_digits)}g")
    try:
        import orjson
    except ImportError:  # a declared dependency; without it, the same text (repr spelling)
        return _printf_block(values, delimiter, "%r")
    text = orjson.dumps(np.ascontiguousarray(values), option=orjson.OPT_SERIALIZE_NUMPY)
    # "[[a,b],[c,d]]" -> "a<delimiter>b\nc<delimiter>d"; "null" is orjson's NaN or ±inf.
    text = text[2:-2].replace(b"],[", b"\n")
    if delimiter != ",":
        text = text.replace(b",", delimiter.encode("ascii"))
    finite = np.isfinite(values)
    if finite.all():
        return text  # no "null" to spell "NaN", no infinity to write with repr
    text = text.replace(b"null", b"NaN")
    infinite_rows = np.flatnonzero((~finite & ~np.isnan(values)).any(axis=1))
    if infinite_rows.size:
        lines = text.split(b"\n")
        patched = _printf_block(values[infinite_rows], delimiter, "%r").split(b"\n")
        for row, line in zip(infinite_rows.tolist(), patched, strict=True):
            lines[row] = line
        text = b"\n".join(lines)
    return text


def _printf_block(values: np.ndarray, delimiter: str, number_format: str) -> bytes:
    """Rows of ``values`` with one printf ``number_format`` per number (``%r``: repr, exact);
    NaN as ``NaN``. One format per row is some 20 % faster than joining reprs."""
    row_format = delimiter.join([number_format] * values.shape[1])
    text = "\n".join([row_format % tuple(row) for row in values.tolist()])
    # repr and %g write NaN as "nan", and no other number's text contains those letters.
    return text.replace("nan", "NaN").encode("ascii")


# --------------------------------------------------------------------------- reading


class _Parsed(threading.local):
    """Per thread (a study's tasks may run on threads), while :func:`parsed_once` is active:
    the tables :func:`read_sto` read or :func:`remember_written` was given, by the identity of
    their file (device, inode, size, modification time in ns)."""

    tables: dict[tuple[int, int, int, int], TimeSeriesTable] | None = None


_PARSED = _Parsed()


@contextlib.contextmanager
def parsed_once() -> Iterator[None]:
    """Within this block :func:`read_sto` parses a file once while it is unchanged (the same
    device, inode, size and modification time): a study's trial task, whose ID and SO read the
    ik.mot and grf.mot that IK and the import wrote, and whose SO and compare read the same
    emg.sto. Each call returns its own copy of the table (a caller that changes its arrays
    changes no other's). Outside the block every call parses the file."""
    outer = _PARSED.tables
    _PARSED.tables = {} if outer is None else outer
    try:
        yield
    finally:
        _PARSED.tables = outer


def remember_written(
    path: PathLike, table: TimeSeriesTable, significant_digits: int | None = None
) -> None:
    """Inside :func:`parsed_once`: the table :func:`read_sto` reads back from ``path``, which
    :func:`sto_text` of ``table`` has just been written to, taken from ``table`` itself (every
    number written reads back to the same double), so that the file is not parsed when a
    later stage of the task reads it. Only a table whose text reads back without change is
    remembered (numbers written exactly; a name, labels and header items without surrounding
    blanks, which the reader strips; finite times); any other is parsed when read."""
    tables = _PARSED.tables
    if tables is None or significant_digits is not None:
        return
    back = read_back(table)
    if back is not None:
        stat = os.stat(path)
        tables[(stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns)] = back


#: Words that open a header line the reader takes for something other than a name or an item.
_READER_KEYWORDS = ("datacolumns", "datarows", "range", "name")


def read_back(table: TimeSeriesTable) -> TimeSeriesTable | None:
    """What :func:`read_sto` reads from ``sto_text(table)``, where that is ``table``'s own
    content (see :func:`remember_written`), else None: for a binary copy of a written file
    (``stages.emg.emg_writers``) or the table a task remembers."""

    def plain(text: str) -> bool:
        first = text.replace("\t", " ").split(" ", 1)[0]  # as the reader splits the line
        return text == text.strip() and first not in _READER_KEYWORDS

    time = np.asarray(table.time, dtype=float)
    data = np.asarray(table.data, dtype=float)
    items = table.header.items()
    if (
        not (table.name == "" or plain(table.name))
        or not all(plain(key) and "=" not in key and value == value.strip() for key, value in items)
        or not all(label == label.strip() for label in table.labels)
        or time.size == 0
        or not np.isfinite(time).all()
    ):
        return None
    return TimeSeriesTable(
        time.copy(), tuple(table.labels), data.copy(), table.name, bool(table.in_degrees),
        dict(table.header),
    )  # fmt: skip


def _copy(table: TimeSeriesTable) -> TimeSeriesTable:
    return dataclasses.replace(
        table, time=table.time.copy(), data=table.data.copy(), header=dict(table.header)
    )


def read_sto(path: PathLike) -> TimeSeriesTable:
    """Read an OpenSim .sto or .mot file (header version 1 or 3, or the SIMM/Storage header);
    parsed once per unchanged file inside :func:`parsed_once`.

    Returns the table with ``time``, the column ``labels`` after ``time``, ``data`` (rows ×
    columns, as in the file: no degree/radian conversion), ``name`` (the first free-text
    line, else the SIMM ``name`` line), ``in_degrees`` (``inDegrees=yes``; where the file does
    not say, as OpenSim's ``Storage`` decides: see :func:`_default_in_degrees`) and ``header``
    (every other header line, in order). Raises :class:`HistactError` naming the file, and the line
    where there is one, for: an empty file, no ``endheader``, no ``time`` column, a row with
    too few or too many cells, a cell that is not a number, a missing time, and ``nRows`` /
    ``datarows`` / ``nColumns`` / ``datacolumns`` that disagree with the data.
    """
    tables = _PARSED.tables
    if tables is None:
        return _read_sto(path)
    try:
        stat = os.stat(path)
    except OSError:
        return _read_sto(path)  # it says what is wrong with the path
    identity = (stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns)
    if identity not in tables:
        tables[identity] = _read_sto(path)
    return _copy(tables[identity])


def _read_sto(path: PathLike) -> TimeSeriesTable:
    """:func:`read_sto`'s parse of the file."""
    lines = read_text_lines(path)
    if not any(line.strip() for line in lines):
        raise HistactError(path, "empty file")

    name = ""
    in_degrees: bool | None = None  # None: the file does not say (see _default_in_degrees)
    has_version = False
    header: dict[str, str] = {}
    declared: list[tuple[str, int, int]] = []  # (keyword, value, line number) to check
    end_index = None
    for index, raw_line in enumerate(lines):
        line = raw_line.strip()
        number = index + 1
        if not line:
            continue
        if line.lower().startswith("endheader"):
            end_index = index
            break
        if "=" in line:
            key, value = (part.strip() for part in line.split("=", 1))
            if key in ("nRows", "nColumns"):
                declared.append((key, _whole_number(path, key, value, number), number))
            elif key == "inDegrees":
                in_degrees = _yes_no(path, value, number)
            elif key == "version":
                has_version = True
            else:
                header[key] = value
            continue
        keyword, _, rest = line.replace("\t", " ").partition(" ")
        rest = rest.strip()
        if keyword in ("datacolumns", "datarows") and rest:
            declared.append((keyword, _whole_number(path, keyword, rest, number), number))
        elif keyword == "range" and rest:
            pass  # derived from the time column; the writer does not repeat it
        elif keyword == "name" and rest:
            name = name or rest  # a first free-text line, if any, stays the name
        elif index == 0:
            name = line
        else:
            header[line] = ""
    if end_index is None:
        raise HistactError(path, f"no 'endheader' line (read {len(lines)} lines)")
    if in_degrees is None:
        in_degrees = _default_in_degrees(path, has_version)

    # Column labels: the first non-blank line after endheader.
    label_index = next((i for i in range(end_index + 1, len(lines)) if lines[i].strip()), None)
    if label_index is None:
        raise HistactError(path, f"no column labels after 'endheader' (line {end_index + 1})")
    label_line = lines[label_index].strip()
    labels = split_cells(label_line, "\t" if "\t" in label_line else None)
    while labels and not labels[-1]:
        labels.pop()
    _check_labels(path, labels, label_index + 1)

    # Data rows: every non-blank line after the labels.
    data_numbers = [i + 1 for i in range(label_index + 1, len(lines)) if lines[i].strip()]
    data_lines = [lines[number - 1].strip() for number in data_numbers]
    width = len(labels)
    delimiter = "\t" if data_lines and "\t" in data_lines[0] else None
    counts = count_cells(data_lines, delimiter)
    if delimiter and np.any(counts != width):
        # Runs of tabs or spaces as one separator, as OpenSim's Storage reads them.
        whitespace_counts = count_cells(data_lines, None)
        if np.all(whitespace_counts == width):
            delimiter, counts = None, whitespace_counts
    wrong = np.flatnonzero(counts != width)
    if wrong.size:
        first = int(wrong[0])
        kind = "short" if counts[first] < width else "long"
        raise HistactError(
            path,
            f"line {data_numbers[first]}: {kind} row with {counts[first]} values; "
            f"the labels (line {label_index + 1}) name {width} columns",
        )
    values = parse_numeric_rows(
        path,
        data_lines,
        data_numbers,
        width,
        delimiter,
        column_names=labels,
        blank_is_missing=False,
    )
    missing_time = np.flatnonzero(np.isnan(values[:, 0]))
    if missing_time.size:
        raise HistactError(path, f"line {data_numbers[int(missing_time[0])]}: time is NaN")

    for keyword, value, number in declared:
        actual = len(data_lines) if keyword in ("nRows", "datarows") else width
        what = "data rows" if keyword in ("nRows", "datarows") else "columns (with time)"
        if value != actual:
            raise HistactError(
                path,
                f"line {number}: header says {keyword} {value}, but the file has {actual} {what}",
            )

    return TimeSeriesTable(
        time=np.ascontiguousarray(values[:, 0]),
        labels=tuple(labels[1:]),
        data=np.ascontiguousarray(values[:, 1:]),
        name=name,
        in_degrees=in_degrees,
        header=header,
    )


def _default_in_degrees(path: PathLike, has_version: bool) -> bool:
    """What OpenSim 4.6's ``Storage`` assumes when a file has no ``inDegrees`` line.

    A file with a ``version=`` line is in radians. An old-format file (no ``version=``, as
    ``arm26_motion.mot``) is in degrees if it is a .mot ("assuming rotations in Degrees") and
    in radians otherwise. Checked against ``opensim.Storage(path).isInDegrees()``.
    """
    return not has_version and Path(path).suffix.lower() == ".mot"


def _whole_number(path: PathLike, key: str, value: str, line_number: int) -> int:
    try:
        return int(value)
    except ValueError:
        raise HistactError(
            path, f"line {line_number}: {key} is {value!r}, not a whole number"
        ) from None


def _yes_no(path: PathLike, value: str, line_number: int) -> bool:
    if value.lower() in ("yes", "no"):
        return value.lower() == "yes"
    raise HistactError(path, f"line {line_number}: inDegrees is {value!r}, not yes or no")


def _check_labels(path: PathLike, labels: list[str], line_number: int) -> None:
    if not labels or labels[0].lower() != "time":
        first = labels[0] if labels else ""
        raise HistactError(
            path, f"line {line_number}: no time column (the first column label is {first!r})"
        )
    for position, label in enumerate(labels, start=1):
        if not label:
            raise HistactError(path, f"line {line_number}: column {position} has no label")
    seen: set[str] = set()
    for label in labels:
        if label in seen:
            raise HistactError(path, f"line {line_number}: column label {label!r} appears twice")
        seen.add(label)


# --------------------------------------------------------------------------- writing


def write_sto(
    path: PathLike,
    table: TimeSeriesTable,
    *,
    version: int = 1,
    significant_digits: int | None = None,
) -> None:
    """Write ``table`` as an OpenSim 4 .sto/.mot file, atomically.

    Layout: the name line, ``version=<version>``, ``nRows=``, ``nColumns=`` (with time),
    ``inDegrees=yes|no``, the other ``table.header`` items in order (``key=value``, or the bare
    key where the value is empty), ``endheader``, a tab-separated label line starting with
    ``time``, then the data rows, tab-separated.

    Precision: every number is written as the shortest decimal that reads back to the same
    double (at most 17 significant digits), so :func:`read_sto` of the written file
    reproduces ``time`` and ``data`` bit for bit; NaN is written ``NaN``. With
    ``significant_digits`` (large tables where speed matters more) every number is written
    ``%.<n>g``.

    ``version`` is 1 (OpenSim's ``Storage`` layout) or 3 (``STOFileAdapter``'s). Both are read
    by OpenSim 4.6's ``TimeSeriesTable`` and ``Storage``, with one OpenSim limitation: its
    ``Storage`` class stops reading a version-1 file at the first row holding a NaN, so write
    tables with missing values as version 3 when they are meant for ``Storage``-based tools.
    Labels must be unique, non-empty, without tabs or line breaks (and, for version 1, without
    spaces, which ``Storage`` splits on); a violation raises :class:`HistactError`.
    """
    text = sto_text(path, table, version=version, significant_digits=significant_digits)
    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(text)
    remember_written(path, table, significant_digits)


def sto_text(
    path: PathLike,
    table: TimeSeriesTable,
    *,
    version: int = 1,
    significant_digits: int | None = None,
) -> str:
    """The text :func:`write_sto` writes (``path`` names the file in error messages): for a
    writer that is already all or none (:func:`histact.io.atomic.write_together`)."""
    if version not in (1, 3):
        raise ValueError(f"version must be 1 or 3, not {version!r}")
    lines = _header_lines(path, table, version)
    columns = np.column_stack([np.asarray(table.time, dtype=float), table.data]).reshape(
        len(table.time), len(table.labels) + 1
    )
    head = "\n".join(lines) + "\n"
    rows = format_block(columns, significant_digits=significant_digits).decode("ascii")
    return head + rows + "\n" if rows else head


def _header_lines(path: PathLike, table: TimeSeriesTable, version: int) -> list[str]:
    name = table.name
    if "\n" in name or "\r" in name or "=" in name or _looks_structural(name):
        raise HistactError(path, f"table name {name!r} cannot be written as a name line")
    labels = ("time", *table.labels)
    for label in table.labels:
        if not label or any(c in label for c in "\t\n\r") or label.lower() == "time":
            raise HistactError(path, f"column label {label!r} cannot be written")
        if version == 1 and any(c.isspace() for c in label):
            raise HistactError(
                path,
                f"column label {label!r} contains whitespace, which OpenSim's version-1 "
                "reader splits on: rename it or write version=3",
            )
    if len(set(labels)) != len(labels):
        raise HistactError(path, "column labels are not unique")
    lines = [
        name,
        f"version={version}",
        f"nRows={len(table.time)}",
        f"nColumns={len(labels)}",
        f"inDegrees={'yes' if table.in_degrees else 'no'}",
    ]
    for key, value in table.header.items():
        if key in STRUCTURAL_KEYS or key.replace("\t", " ").split(" ", 1)[0] in SIMM_KEYWORDS:
            raise HistactError(path, f"header item {key!r} is written from the table itself")
        if not key or any(c in key + value for c in "\n\r") or key.lower().startswith("endheader"):
            raise HistactError(path, f"header item {key!r} cannot be written")
        lines.append(f"{key}={value}" if value else key)
    lines.append("endheader")
    lines.append("\t".join(labels))
    return lines


def _looks_structural(line: str) -> bool:
    """Would this name line be read back as something other than the name?"""
    first = line.strip().split(None, 1)[0] if line.strip() else ""
    return first.lower().startswith("endheader") or first in SIMM_KEYWORDS
