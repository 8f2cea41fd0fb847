"""The demo study, first run and reruns (issue 11): ``histact study configs/study_default.toml``
(7 synthetic subjects, 2 workers) into a clean output directory, then

1. the same command again, nothing changed (every stage reused: target under 3 s);
2. with only ``K_hist`` changed (history, compare, the report and the evaluation rerun, the
   evaluation's static optimization read back: target under 10 % of the first run), checking
   that the IK, ID and SO files are byte for byte those of the first run;
3. optionally (``--old DIR``, a checkout of the code before issue 11, e.g. a worktree at commit
   1dc34ab) the first-run ratio on **the same cohort and protocol**: the 7 subjects of the demo
   are made once (``histact subjects``), and both codes run a study of that folder
   (``[subjects] source = "folder"``) with the protocol both know (``heel_raise_01`` and
   ``squat_01``, the MVICs, the static trial), this code without the evaluation
   (``[compare] design = "none"``: the old code had none), the old code with its own
   ``.venv/bin/histact`` when it has one, else this interpreter with ``PYTHONPATH=DIR``
   running its ``pipeline.cli``.

Each run is a separate ``histact study`` process, run as a user runs it: with byte-compiled
modules (``PYTHONDONTWRITEBYTECODE`` is removed from its environment; this machine sets it,
and every command would otherwise compile the package again, some 0.6 s). Its wall time and
its CPU time (user + system of the process and the children it reaped: not the process pool's
workers, forked by a fork server that outlives it, so CPU is not comparable with the old code's
spawned workers) are reported, with the machine's load average, since on a shared machine the
wall time depends on what else runs. Results go to ``benchmarks/results/study.json``.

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
    environment = dict(options.pop("env", None) or os.environ)
    environment.pop("PYTHONDONTWRITEBYTECODE", None)  # as users run it (module docstring)
    options["env"] = environment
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


#: The movement trials of the same-cohort comparison: the ones the old code analyses.
SAME_PROTOCOL = ("heel_raise_01", "squat_01")


def folder_config(config: Path, cohort: Path, target: Path, extra: str = "") -> Path:
    """``config`` with its subjects read from ``cohort`` and the movements of
    :data:`SAME_PROTOCOL` (text edits of the lines both codes' defaults have), plus ``extra``
    (TOML lines appended to their sections by :func:`_set`)."""
    text = config.read_text(encoding="utf-8")
    source = 'source = "synthetic"'
    line = next(x for x in text.splitlines() if x.startswith(source))
    text = text.replace(line, f'source = "folder"\nfolder = "{cohort.as_posix()}"', 1)
    start = text.index("\nmovements = [") + 1
    end = text.index("]", start) + 1
    text = text[:start] + f"movements = {list(SAME_PROTOCOL)!r}".replace("'", '"') + text[end:]
    for key, value in (x.split(" = ", 1) for x in extra.splitlines() if x):
        section, name = key.split(".")
        text = _set(text, section, name, value)
    target.write_text(text, encoding="utf-8")
    return target


def _set(text: str, section: str, name: str, value: str) -> str:
    """``name = value`` in TOML section ``[section]`` of ``text`` (the line replaced)."""
    head = text.index(f"\n[{section}]") + 1
    end = text.find("\n[", head + 1)
    end = len(text) if end < 0 else end
    body = text[head:end].splitlines(keepends=True)
    for i, line in enumerate(body):
        if line.startswith(f"{name} ") or line.startswith(f"{name}="):
            body[i] = f"{name} = {value}\n"
            break
    else:
        body.insert(1, f"{name} = {value}\n")
    return text[:head] + "".join(body) + text[end:]


def same_cohort(old: Path, work: Path, workers: int) -> dict[str, dict]:
    """The first-run comparison on one cohort and protocol (module docstring, 3.)."""
    cohort = work / "cohort"
    shutil.rmtree(cohort, ignore_errors=True)
    histact = str(Path(sys.executable).with_name("histact"))
    subprocess.run([histact, "subjects", "--out", str(cohort), "--subjects", "7", "--seed", "0",
                    "-q"], check=True)  # fmt: skip
    runs = {}
    new_config = folder_config(CONFIG, cohort, work / "same_new.toml", 'compare.design = "none"')
    new_out = work / "same_new_out"
    shutil.rmtree(new_out, ignore_errors=True)
    runs["new_same_cohort"] = timed([histact, "study", str(new_config), "--out", str(new_out),
                                     "--workers", str(workers), "-q"])  # fmt: skip
    runs["new_same_cohort"]["timings_s"] = stage_table(new_out)
    old_out = work / "same_old_out"
    shutil.rmtree(old_out, ignore_errors=True)
    command, environment = old_command(old)
    old_config = folder_config(old / "configs" / "study_default.toml", cohort,
                               work / "same_old.toml")  # fmt: skip
    runs["old_same_cohort"] = timed(
        [*command, "study", str(old_config), "--out", str(old_out), "--workers", str(workers)],
        **environment,
    )
    runs["old_same_cohort"]["timings_s"] = stage_table(old_out)
    runs["old_same_cohort"]["checkout"] = subprocess.run(
        ["git", "-C", str(old), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    for name, out in (("new_same_cohort", new_out), ("old_same_cohort", old_out)):
        record = json.loads((out / "study.json").read_text(encoding="utf-8"))
        runs[name]["trials_ok"] = sum(t.get("status") == "ok" for t in record.get("trials", []))
    return runs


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
        runs.update(same_cohort(args.old, work, args.workers))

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
    if "old_same_cohort" in runs:
        old_s, new_s = runs["old_same_cohort"]["wall_s"], runs["new_same_cohort"]["wall_s"]
        summary["same_cohort_protocol"] = list(SAME_PROTOCOL)
        summary["same_cohort_old_wall_s"] = old_s
        summary["same_cohort_new_wall_s"] = new_s
        summary["same_cohort_new_over_old_wall"] = round(new_s / old_s, 4)
        summary["same_cohort_old_checkout"] = runs["old_same_cohort"]["checkout"]
    for name, run in runs.items():
        print(f"{name:12s} wall {run['wall_s']:8.2f} s  cpu {run['cpu_s']:8.2f} s  "
              f"(load {run['load_average_1min']:.1f})")  # fmt: skip
    print(json.dumps(summary, indent=2))
    rows = [{"case": name, **run} for name, run in runs.items()]
    path = write_results("study", rows, summary=summary)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
