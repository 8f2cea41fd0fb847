"""What every benchmark shares: the timing rule, the results table and its JSON record.

Run benchmarks as scripts (``.venv/bin/python benchmarks/bench_<stage>.py``); this directory is
then first on ``sys.path``, so ``from common import ...`` finds this module.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import histact
from histact.io.atomic import atomic_write

RESULTS_DIR = Path(__file__).resolve().parent / "results"
COLUMNS = (
    "case",
    "frames",
    "histact_median_s",
    "opensim_median_s",
    "histact_fps",
    "opensim_fps",
    "ratio",
)


def median_time(function: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``function`` after one untimed warm-up call."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def paired_median_times(
    first: Callable[[], object], second: Callable[[], object], repeats: int
) -> tuple[float, float]:
    """Median wall times of ``repeats`` calls each of ``first`` and ``second``, called in
    turn (first, second, first, ...) after one untimed warm-up call of each, so that both see
    the same moments of a machine whose speed changes (on this shared one, a process's CPU
    time for the same work moved by up to 1.7x from minute to minute)."""
    first()
    second()
    times: tuple[list[float], list[float]] = ([], [])
    for _ in range(repeats):
        for function, kept in zip((first, second), times, strict=True):
            start = time.perf_counter()
            function()
            kept.append(time.perf_counter() - start)
    return statistics.median(times[0]), statistics.median(times[1])


def comparison_row(case: str, frames: int, histact_s: float, opensim_s: float, **extra) -> dict:
    """One row of the table: medians, frames per second, ratio = OpenSim time / histact time."""
    return {
        "case": case,
        "frames": frames,
        "histact_median_s": histact_s,
        "opensim_median_s": opensim_s,
        "histact_fps": frames / histact_s,
        "opensim_fps": frames / opensim_s,
        "ratio": opensim_s / histact_s,
        **extra,
    }


def print_rows(rows: Sequence[dict], columns: Sequence[str] = COLUMNS) -> None:
    print(", ".join(columns))
    for row in rows:
        cells = (f"{row[c]:.6g}" if isinstance(row[c], float) else str(row[c]) for c in columns)
        print(", ".join(cells))


def write_results(stage: str, rows: Sequence[dict], **extra: Any) -> Path:
    """Write ``results/<stage>.json``: the rows, the command, machine, versions and date."""
    try:
        import opensim

        opensim_version = opensim.GetVersion()
    except ImportError:
        opensim_version = None
    record = {
        "benchmark": stage,
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
        "versions": {
            "histact": histact.__version__,
            "opensim": opensim_version,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        **extra,
        "rows": list(rows),
    }
    path = RESULTS_DIR / f"{stage}.json"
    with atomic_write(path, "w", encoding="utf-8") as handle:
        handle.write(json.dumps(record, indent=2) + "\n")
    return path
