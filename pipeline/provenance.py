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

import hashlib
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from histact import __version__

PathLike = str | os.PathLike[str]


def file_record(path: PathLike | None) -> dict | None:
    """How a result records an input file: its absolute path, size and SHA-256 (None stays
    None)."""
    if path is None:
        return None
    path = Path(path)
    digest = hashlib.sha256()
    size = 0
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
    return {"path": str(path.resolve()), "bytes": size, "sha256": digest.hexdigest()}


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


def json_text(record: Mapping[str, Any]) -> str:
    """The one JSON form of histact's records: indented, NaN as null, a final newline."""
    plain = json.loads(json.dumps(record, default=json_default, allow_nan=True))
    return json.dumps(nan_free(plain), indent=2, allow_nan=False) + "\n"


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
    "stage_record",
    "write_json",
]
