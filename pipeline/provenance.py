"""Provenance: what every stage writes beside its outputs, in one shape.

A stage's record (``<output>.json``) is::

    {
      "stage": "ik",                      # the stage (histact <stage>)
      "histact_version": "0.1.0",
      "inputs": {"model": {"path", "bytes", "sha256"}, ...},   # None for inputs not given
      "settings": {...},                  # every parameter of the stage's Settings
      "parameters": {...},                # what the algorithm reports of its own choices
      "results": {...},                   # the stage's summary (frames, residuals, ...)
      "outputs": {"motion": "ik.mot", ...}  # file names, relative to the record's folder
    }

Input paths are absolute, so the same run gives the same record from the command line, the
Python API and a study. No timestamps or timings go into a stage record (they go into the
study's ``study.json``): the same inputs and settings give the same bytes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from json.encoder import encode_basestring_ascii
from pathlib import Path
from typing import Any

from histact import __version__

PathLike = str | os.PathLike[str]


def file_record(path: PathLike | None) -> dict | None:
    """How a result records an input file: its absolute path, size and SHA-256 (None stays
    None)."""
    if path is None:
        return None
    from histact.incremental import file_sha256  # the hashes this process already read

    path = Path(path)
    status = os.stat(path)
    return {"path": str(path.resolve()), "bytes": status.st_size,
            "sha256": file_sha256(path, status)}  # fmt: skip


def input_record(value: Any, path: PathLike | None = None) -> dict | None:
    """The record of a stage input: the file it came from (``path``, or ``value`` itself when
    it is a path), or ``{"in_memory": <type>}`` for an object given without a file."""
    if path is not None:
        return file_record(path)
    if value is None:
        return None
    if isinstance(value, str | os.PathLike):
        return file_record(value)
    return {"in_memory": type(value).__name__}


def stage_record(
    stage: str,
    *,
    inputs: Mapping[str, Any],
    settings: Any,
    parameters: Mapping[str, Any] | None = None,
    results: Mapping[str, Any] | None = None,
    outputs: Mapping[str, Any] | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """A stage's provenance record in the shape of the module docstring."""
    record = {
        "stage": stage,
        "histact_version": __version__,
        "inputs": dict(inputs),
        "settings": settings.to_dict() if hasattr(settings, "to_dict") else dict(settings),
        "parameters": dict(parameters or {}),
        "results": dict(results or {}),
        "outputs": dict(outputs or {}),
    }
    record.update(extra)
    return record


def json_default(value):
    """``json.dumps`` ``default``: NumPy arrays and scalars, paths."""
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


def nan_free(value):
    """JSON has no NaN: NaN and infinities become null (recursively)."""
    if isinstance(value, dict):
        return {k: nan_free(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [nan_free(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if type(value).__module__ == "numpy" and getattr(value, "ndim", 1) == 0:
        return nan_free(value.item())
    return value


def plain_json(value):
    """``value`` as the plain JSON values ``nan_free(json.loads(json.dumps(value,
    default=json_default)))`` gives, in one pass: tuples as lists, NumPy values and paths
    through :func:`json_default`, subclasses of str/int/float as those, NaN and infinities as
    None, dictionary keys as ``json.dumps`` writes them (``1`` -> ``"1"``, ``None`` ->
    ``"null"``)."""
    kind = type(value)
    if kind is str or kind is int or kind is bool or value is None:
        return value
    if kind is float:
        return value if math.isfinite(value) else None
    if isinstance(value, str):
        return str(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, list | tuple):
        return [plain_json(item) for item in value]
    if isinstance(value, dict):
        return {_json_key(key): plain_json(item) for key, item in value.items()}
    return plain_json(json_default(value))


def _json_key(key) -> str:
    """A dictionary key as ``json.dumps`` writes it."""
    if isinstance(key, str):
        return str(key)
    if key is None or key is True or key is False:
        return {None: "null", True: "true", False: "false"}[key]
    if isinstance(key, int):
        return int.__repr__(key)
    if isinstance(key, float):
        if math.isfinite(key):
            return float.__repr__(key)
        return "NaN" if key != key else ("Infinity" if key > 0 else "-Infinity")
    raise TypeError(f"keys must be str, int, float, bool or None, not {type(key).__name__}")


def json_text(record: Mapping[str, Any]) -> str:
    """The one JSON form of histact's records: indented, NaN as null, a final newline (the
    text of ``json.dumps(plain_json(record), indent=2, allow_nan=False)``)."""
    return _indented(plain_json(record), "\n") + "\n"


_SCALAR_TEXT = {type(None): lambda _: "null", bool: lambda v: "true" if v else "false",
                int: int.__repr__, float: float.__repr__}  # fmt: skip


def _indented(value, newline: str) -> str:
    """``json.dumps(value, indent=2)`` of a :func:`plain_json` value (``newline``: a line end
    and the indentation of ``value``'s own level), without the standard library's per-item
    generators: a list of numbers is one join (what makes a record with per-frame arrays some
    five times faster to write)."""
    kind = type(value)
    if kind is str:
        return encode_basestring_ascii(value)
    if kind is list:
        if not value:
            return "[]"
        inner = newline + "  "
        kinds = {type(item) for item in value}
        if kinds <= {int, float}:
            items = [repr(item) for item in value]  # int and float repr, as json writes them
        else:
            items = [_indented(item, inner) for item in value]
        return "[" + inner + ("," + inner).join(items) + newline + "]"
    if kind is dict:
        if not value:
            return "{}"
        inner = newline + "  "
        items = [encode_basestring_ascii(key) + ": " + _indented(item, inner)
                 for key, item in value.items()]  # fmt: skip
        return "{" + inner + ("," + inner).join(items) + newline + "}"
    if kind is float and not math.isfinite(value):
        raise ValueError("Out of range float values are not JSON compliant")
    return _SCALAR_TEXT[kind](value)


def write_json(path: PathLike, record: Mapping[str, Any]) -> Path:
    """Write ``record`` (:func:`json_text`) atomically."""
    from histact.io.atomic import atomic_write

    with atomic_write(path, "w", encoding="utf-8", newline="\n") as handle:
        handle.write(json_text(record))
    return Path(path)


__all__ = [
    "file_record",
    "input_record",
    "json_default",
    "json_text",
    "nan_free",
    "plain_json",
    "stage_record",
    "write_json",
]
