"""Cost in frames: inverse kinematics and static optimization of long trials, memory and time.

The trial: repeated 2 s squats of the default model (``configs/models/default.osim``,
:func:`histact.subjects.model_trials.squat_files`: coordinates, ground reactions split between
the feet, ExternalLoads) at ``--rate`` Hz (default 100), ``--frames`` frames (default 1,000,
5,000 and 20,000: a 200 s series); its markers are the model's along the coordinates plus 1 mm
Gaussian noise. Static optimization has a reserve actuator on every free coordinate (as
``bench_so.py``).

Each stage runs in a fresh subprocess per trial length, so that its peak resident memory is
its own: ``ik`` (:func:`histact.algorithms.inverse_kinematics.inverse_kinematics` on the marker
table) and ``so`` (:func:`histact.algorithms.static_optimization.static_optimization_for_trial`:
inverse dynamics, muscle paths and the batched solve). The subprocess reads its inputs, records
its peak RSS (``resource.getrusage``: the whole process, Python, NumPy and the inputs
included), times the stage, and reports both; the peak must stay within :data:`LIMIT_MIB`.
The rows give seconds, milliseconds per frame, and the time per frame relative to the
shortest trial's (1.0 = linear in frames), written to ``benchmarks/results/long_trial.json``.
There is no OpenSim side: this measures how histact's cost grows (``bench_ik.py`` and
``bench_so.py`` compare with OpenSim).

    .venv/bin/python benchmarks/bench_long_trial.py [--frames 1000 5000 20000] [--stages ik so]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import print_rows, write_results

from histact.resources import MODELS_DIR

MODEL = MODELS_DIR / "default.osim"
NOISE_M = 0.001
#: A stage's peak resident memory must stay below this (MiB): 2 GiB.
LIMIT_MIB = 2048.0
COLUMNS = ("case", "frames", "seconds", "ms_per_frame", "relative_cost_per_frame", "peak_rss_mib")


def peak_rss_mib() -> float:
    """The process's peak resident set size so far (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def write_inputs(directory: Path, frames: int, rate: float) -> None:
    """The trial's files: squat_ik.mot, squat_grf.mot, squat_loads.xml, markers.trc and
    reserves.xml."""
    from bench_so import write_reserves

    from histact.io.sto import read_sto
    from histact.io.trc import write_trc
    from histact.model import load_model
    from histact.model.kinematics import coordinates_from_table, marker_table
    from histact.subjects.model_trials import squat_files

    model = load_model(MODEL)
    time_ = np.arange(frames) / rate
    ik, _, _ = squat_files(model, directory, time_, period=2.0, prefix="squat")
    q = coordinates_from_table(model, read_sto(ik))
    markers = marker_table(model, q, time_)
    noise = np.random.default_rng(frames).normal(0.0, NOISE_M, markers.positions.shape)
    write_trc(
        directory / "markers.trc", dataclasses.replace(markers, positions=markers.positions + noise)
    )
    write_reserves(directory / "reserves.xml", model)


def run_stage(stage: str, directory: Path) -> dict:
    """In the subprocess: read the inputs, run the stage once, report time and memory."""
    from histact.model import load_model

    model = load_model(MODEL)
    if stage == "ik":
        from histact.algorithms.inverse_kinematics import inverse_kinematics
        from histact.io.trc import read_trc

        markers = read_trc(directory / "markers.trc")

        def work():
            result = inverse_kinematics(model, markers)
            return {"frames_not_converged": int((result.status != "converged").sum())}

    else:
        from histact.algorithms.static_optimization import (
            read_reserves,
            static_optimization_for_trial,
        )
        from histact.io.external_loads import read_external_loads
        from histact.io.sto import read_sto

        coordinates = read_sto(directory / "squat_ik.mot")
        grf = read_sto(directory / "squat_grf.mot")
        loads = read_external_loads(directory / "squat_loads.xml")
        reserves = read_reserves(directory / "reserves.xml", model)

        def work():
            result, _ = static_optimization_for_trial(
                model, coordinates, grf, loads, reserves=reserves
            )
            return {"activation_max": float(np.max(result.activation))}

    before = peak_rss_mib()
    started = time.perf_counter()
    extra = work()
    seconds = time.perf_counter() - started
    return {"seconds": seconds, "peak_rss_mib": peak_rss_mib(), "rss_before_mib": before, **extra}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[1000, 5000, 20000])
    parser.add_argument("--stages", nargs="+", default=["ik", "so"], choices=["ik", "so"])
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--child", nargs=2, metavar=("STAGE", "DIR"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(run_stage(args.child[0], Path(args.child[1]))))
        return
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for frames in sorted(args.frames):
            directory = Path(scratch) / str(frames)
            directory.mkdir()
            write_inputs(directory, frames, args.rate)
            for stage in args.stages:
                command = [sys.executable, __file__, "--child", stage, str(directory)]
                output = subprocess.run(command, check=True, capture_output=True, text=True)
                report = json.loads(output.stdout.strip().splitlines()[-1])
                rows.append(
                    {
                        "case": stage,
                        "frames": frames,
                        "seconds": report.pop("seconds"),
                        "ms_per_frame": None,
                        "relative_cost_per_frame": None,
                        "peak_rss_mib": report.pop("peak_rss_mib"),
                        **report,
                    }
                )
                print_rows(rows[-1:], COLUMNS)
    for row in rows:
        row["ms_per_frame"] = 1000.0 * row["seconds"] / row["frames"]
        first = next(r for r in rows if r["case"] == row["case"])
        row["relative_cost_per_frame"] = row["ms_per_frame"] / first["ms_per_frame"]
        row["within_limit"] = row["peak_rss_mib"] <= LIMIT_MIB
    print_rows(rows, COLUMNS)
    over = [f"{r['case']} {r['frames']}" for r in rows if not r["within_limit"]]
    if over:
        print(f"over {LIMIT_MIB:g} MiB: {', '.join(over)}")
    path = write_results("long_trial", rows, rate_hz=args.rate, limit_mib=LIMIT_MIB)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
