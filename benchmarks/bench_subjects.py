"""Time ``histact subjects``: a whole synthetic cohort, made and written (issue 12's budget: the
seven-subject cohort in under a minute on 2 cores).

OpenSim has no counterpart (it does not make subjects), so the rows carry histact's times only:
the wall time of :func:`histact.subjects.synthetic.generate_subjects` for the cohort with
``--workers`` processes, and (``--serial``) the same cohort in one process, whose files must be
byte for byte those of the parallel run (the generator's determinism, checked here). The
machine's load average before and after is recorded: the 2 cores are shared, and a loaded
machine stretches every wall time.

    .venv/bin/python benchmarks/bench_subjects.py [--subjects 7] [--workers 2] [--serial]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import tempfile
import time
from pathlib import Path

from common import print_rows, write_results

from histact.subjects.settings import SubjectsSettings
from histact.subjects.synthetic import generate_subjects

COLUMNS = ("case", "frames", "histact_median_s", "subjects", "workers", "megabytes")


def _digest(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _run(case: str, settings: SubjectsSettings, scratch: Path) -> tuple[dict, dict[str, str]]:
    out = scratch / case.replace(" ", "_")
    load = os.getloadavg()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    cpu = time.process_time()
    result = generate_subjects(out, settings)
    seconds = time.perf_counter() - started
    cpu = time.process_time() - cpu
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    children_cpu = (after.ru_utime + after.ru_stime) - (children.ru_utime + children.ru_stime)
    frames = 0
    for path in result.files:
        if path.name == "coordinates.mot":
            with open(path, encoding="utf-8") as handle:
                header = [next(handle) for _ in range(4)]
            frames += int(next(line for line in header if line.startswith("nRows=")).split("=")[1])
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    row = {
        "case": case,
        "frames": frames,
        "histact_median_s": seconds,
        "subjects": settings.subjects,
        "workers": settings.workers,
        "megabytes": round(size / 1e6, 1),
        "cpu_s_this_process": round(cpu, 2),
        "cpu_s_worker_processes": round(children_cpu, 2),
        "per_subject_s": result.seconds,
        "load_average_1min_before_after": [round(load[0], 2), round(os.getloadavg()[0], 2)],
        "trials": len(result.c3d_files),
    }
    return row, _digest(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=SubjectsSettings().subjects)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--serial", action="store_true", help="also one process; same bytes?")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_subjects_") as scratch:
        scratch = Path(scratch)
        settings = SubjectsSettings(subjects=args.subjects, workers=args.workers)
        row, parallel = _run(
            f"cohort of {args.subjects}, {args.workers} processes", settings, scratch
        )
        rows.append(row)
        same = None
        if args.serial:
            serial_settings = SubjectsSettings(subjects=args.subjects, workers=1)
            row, serial = _run(f"cohort of {args.subjects}, 1 process", serial_settings, scratch)
            same = serial == parallel
            row["same_bytes_as_parallel"] = same
            rows.append(row)
    print_rows(rows, COLUMNS)
    if same is not None:
        print(f"serial and parallel runs wrote the same bytes: {same}")
    path = write_results(
        "subjects",
        rows,
        note="no OpenSim counterpart: histact's times only; frames = coordinate frames "
        "(100 Hz) of every trial made",
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
