"""The demo study, first run and reruns (issue 11): ``histact study configs/study_default.toml``
(7 synthetic subjects, 2 workers) into a clean output directory, then

1. the same command again, nothing changed (every stage reused: target under 3 s);
2. with only ``K_hist`` changed (history, compare and the report rerun: target under 10 % of the
   first run), checking that the IK, ID and SO files are byte for byte those of the first run;
3. optionally (``--old DIR``) the same study with the code of an older checkout (e.g. a
   worktree at commit 1dc34ab), on the same machine, for the first-run ratio: its own
   ``.venv/bin/histact`` when it has one, else this interpreter with ``PYTHONPATH=DIR`` running
   its ``pipeline.cli`` (the package's name before the ``histact`` namespace; same
   dependencies).

The demo's first run also evaluates the study under ``[compare] design`` (leave-one-out: one
more static optimization per compared muscle and trial), which the old code did not do; the
summary gives the first run's wall time with and without that evaluation.

Each run is a separate ``histact study`` process: its wall time and its CPU time (user + system
of the process and the children it reaped: not the process pool's workers, forked by a fork
server that outlives it, so CPU is not comparable with the old code's spawned workers) are
reported, with the machine's load average, since on a shared machine the wall time depends on
what else runs. Results go to
``benchmarks/results/study.json``.

    .venv/bin/python benchmarks/bench_study.py [--old /tmp/histact-1dc34ab] [--workers 2]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import write_results

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "study_default.toml"
#: The IK, ID and SO files of every trial (compared by content between runs).
RESULT_GLOBS = ("*/*/ik.mot", "*/*/id.sto", "*/*/id_loads.mot", "*/*/so/*.sto")


def timed(command: list[str], **options) -> dict:
    """Run ``command``; its wall time, CPU time (user + system, with its children) and the load
    average before it."""
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    completed = subprocess.run(command, capture_output=True, text=True, **options)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if completed.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({completed.returncode}):\n{completed.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": round(wall, 2), "cpu_s": round(cpu, 2), "load_average_1min": load}


def result_hashes(out: Path) -> dict[str, str]:
    return {
        path.relative_to(out).as_posix(): hashlib.sha256(path.read_bytes()).hexdigest()
        for pattern in RESULT_GLOBS
        for path in sorted(out.glob(pattern))
    }


def stage_table(out: Path) -> dict:
    record = json.loads((out / "study.json").read_text(encoding="utf-8"))
    return record.get("timings_s", {})


def old_command(old: Path) -> tuple[list[str], dict]:
    """How to run ``histact`` of the older checkout ``old`` (module docstring)."""
    script = old / ".venv" / "bin" / "histact"
    if script.is_file():
        return [str(script)], {}
    environment = {**os.environ, "PYTHONPATH": str(old)}
    run = "import sys; from pipeline.cli import main; sys.exit(main())"
    return [sys.executable, "-c", run], {"env": environment, "cwd": str(old)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--work", type=Path, help="working folder (default: a temporary one)")
    parser.add_argument(
        "--old", type=Path, help="an older checkout with its own .venv: its first run, timed"
    )
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_study_"))
    out = work / "out"
    shutil.rmtree(out, ignore_errors=True)
    histact = [str(Path(sys.executable).with_name("histact")), "study"]
    options = ["--out", str(out), "--workers", str(args.workers), "-q"]

    runs = {}
    runs["first"] = timed([*histact, str(CONFIG), *options])
    first = result_hashes(out)
    runs["first"]["timings_s"] = stage_table(out)
    runs["unchanged"] = timed([*histact, str(CONFIG), *options])
    runs["unchanged"]["timings_s"] = stage_table(out)
    changed = work / "k_hist_20.toml"
    text = CONFIG.read_text(encoding="utf-8")
    if "K_hist = 10.0" not in text:
        sys.exit(f"{CONFIG} does not set K_hist = 10.0")
    changed.write_text(text.replace("K_hist = 10.0", "K_hist = 20.0"), encoding="utf-8")
    runs["k_hist_only"] = timed([*histact, str(changed), *options])
    runs["k_hist_only"]["timings_s"] = stage_table(out)
    same = result_hashes(out) == first
    runs["k_hist_only"]["ik_id_so_files_identical"] = same
    if args.old is not None:
        old_out = work / "old_out"
        shutil.rmtree(old_out, ignore_errors=True)
        old, environment = old_command(args.old)
        old_config = args.old / "configs" / "study_default.toml"
        command = [*old, "study", str(old_config), "--out", str(old_out),
                   "--workers", str(args.workers)]  # fmt: skip
        runs["old_first"] = timed(command, **environment)
        runs["old_first"]["timings_s"] = stage_table(old_out)
        runs["old_first"]["checkout"] = subprocess.run(
            ["git", "-C", str(args.old), "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True,
        ).stdout.strip()  # fmt: skip

    first_wall, first_cpu = runs["first"]["wall_s"], runs["first"]["cpu_s"]
    evaluation = runs["first"]["timings_s"].get("wall", {}).get("evaluate", 0.0)
    summary = {
        "subjects": 7,
        "workers": args.workers,
        "first_wall_s": first_wall,
        "first_cpu_s": first_cpu,
        "first_evaluation_wall_s": evaluation,
        "first_without_evaluation_wall_s": round(first_wall - evaluation, 2),
        "unchanged_wall_s": runs["unchanged"]["wall_s"],
        "unchanged_cpu_s": runs["unchanged"]["cpu_s"],
        "k_hist_only_wall_s": runs["k_hist_only"]["wall_s"],
        "k_hist_only_cpu_s": runs["k_hist_only"]["cpu_s"],
        "k_hist_only_over_first_wall": round(runs["k_hist_only"]["wall_s"] / first_wall, 4),
        "k_hist_only_over_first_cpu": round(runs["k_hist_only"]["cpu_s"] / first_cpu, 4),
        "ik_id_so_files_identical": same,
    }
    if "old_first" in runs:
        summary["old_first_wall_s"] = runs["old_first"]["wall_s"]
        summary["old_first_cpu_s"] = runs["old_first"]["cpu_s"]
        summary["first_over_old_wall"] = round(first_wall / runs["old_first"]["wall_s"], 4)
        summary["first_without_evaluation_over_old_wall"] = round(
            (first_wall - evaluation) / runs["old_first"]["wall_s"], 4
        )
        summary["first_over_old_cpu"] = round(first_cpu / runs["old_first"]["cpu_s"], 4)
    for name, run in runs.items():
        print(f"{name:12s} wall {run['wall_s']:8.2f} s  cpu {run['cpu_s']:8.2f} s  "
              f"(load {run['load_average_1min']:.1f})")  # fmt: skip
    print(json.dumps(summary, indent=2))
    rows = [{"case": name, **run} for name, run in runs.items()]
    path = write_results("study", rows, summary=summary)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
