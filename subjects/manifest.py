"""What a folder made by :func:`histact.subjects.synthetic.generate_subjects` says of itself
(its ``subjects.json``), read without importing the generator (which loads SciPy: some 2 s of
a study of such a folder that makes nothing)."""

from __future__ import annotations

import json
from pathlib import Path


def truth_line(folder) -> str | None:
    """The truth of a folder made by :func:`generate_subjects` (its subjects.json), in one
    line, or None for other folders."""
    manifest = Path(folder) / "subjects.json"
    if not manifest.is_file():
        return None
    try:
        record = json.loads(manifest.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    truth = record.get("truth") if isinstance(record, dict) else None
    return truth.get("line") if isinstance(truth, dict) else None
