"""The long fuzz run of the readers (issue 16): spoiled C3D, TRC, STO/MOT, .osim, ExternalLoads
XML and TOML files (tests/fuzzing.py: the seeds and the mutations of the suite's fuzz tests)
for ``--minutes`` (default 10), in a worker process that may use at most ``--memory-mb`` of
address space; each input gets ``--timeout`` seconds (default 20).

Counted: inputs tried, read, refused (a HistactError), crashes (any other exception, a
MemoryError or the worker dying), hangs (the timeout: the worker is killed and restarted), and
the worker's peak resident memory. Each crash or hang input is kept under
``benchmarks/results/fuzz_failures/`` with its traceback. Not a speed benchmark (OpenSim is not
in it): the counts go to ``benchmarks/results/fuzz.json``.

    .venv/bin/python benchmarks/bench_fuzz.py [--minutes 10] [--seed 1]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np
from common import RESULTS_DIR, print_rows, write_results

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from fuzzing import KINDS, make_targets, mutate, read_spoiled


def _worker(connection, seeds_folder: str, memory_mb: int) -> None:
    limit = memory_mb * 2**20
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    warnings.simplefilter("ignore")  # NumPy's on spoiled numbers: not what is counted
    targets = make_targets(Path(seeds_folder))
    scratch = Path(tempfile.mkdtemp(prefix="fuzz_"))
    connection.send("ready")
    while True:
        message = connection.recv()
        if message is None:
            break
        name, data = message
        try:
            outcome = read_spoiled(targets[name], data, scratch)
            connection.send((outcome, ""))
        except BaseException:  # a crash: anything but a HistactError
            connection.send(("crash", traceback.format_exc()))
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    connection.send(peak_kb)


class Worker:
    def __init__(self, seeds: Path, memory_mb: int, start_timeout: float = 300.0):
        context = mp.get_context("spawn")
        self.connection, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child, str(seeds), memory_mb))
        self.process.start()
        if not self.connection.poll(start_timeout) or self.connection.recv() != "ready":
            raise RuntimeError("the fuzz worker did not start")

    def read(self, name: str, data: bytes, timeout: float):
        """(outcome, detail); outcome "hang" after ``timeout`` s, "crash" if the worker died."""
        self.connection.send((name, data))
        if not self.connection.poll(timeout):
            return "hang", f"no answer in {timeout} s"
        try:
            return self.connection.recv()
        except EOFError:
            return "crash", f"the worker died (exit code {self.process.exitcode})"

    def stop(self) -> int:
        """The worker's peak resident memory (kB), 0 if it could not say."""
        peak = 0
        try:
            self.connection.send(None)
            if self.connection.poll(30):
                peak = int(self.connection.recv())
        except (OSError, EOFError, BrokenPipeError):
            pass
        self.kill()
        return peak

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--timeout", type=float, default=20.0, help="seconds per input")
    parser.add_argument("--memory-mb", type=int, default=3072, help="the worker's address space")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    seeds = Path(tempfile.mkdtemp(prefix="fuzz_seeds_"))
    targets = make_targets(seeds)  # the same seeds the worker makes, for the bytes
    seed_bytes = {name: t.seed.read_bytes() for name, t in targets.items()}
    names = sorted(targets)
    failures = RESULTS_DIR / "fuzz_failures"
    counts = {
        name: dict.fromkeys(("tried", "read", "refused", "crash", "hang"), 0) for name in names
    }
    peaks: list[int] = []
    worker = Worker(seeds, args.memory_mb)
    started = time.monotonic()
    end = started + 60.0 * args.minutes
    tried = 0
    while time.monotonic() < end:
        name = names[tried % len(names)]
        edits = [
            (str(rng.choice(KINDS)), float(rng.random()), int(rng.integers(0, 2**16)))
            for _ in range(int(rng.integers(1, 9)))
        ]
        data = mutate(seed_bytes[name], edits, text=targets[name].text)
        outcome, detail = worker.read(name, data, args.timeout)
        counts[name]["tried"] += 1
        counts[name][outcome] += 1
        tried += 1
        if outcome in ("crash", "hang"):
            failures.mkdir(parents=True, exist_ok=True)
            stem = failures / f"{name}_{tried}"
            stem.with_suffix(targets[name].seed.suffix).write_bytes(data)
            stem.with_suffix(".txt").write_text(f"{outcome}\n{edits}\n{detail}\n")
            print(f"{outcome}: {name} (kept as {stem})\n{detail}", flush=True)
            if not worker.process.is_alive() or outcome == "hang":
                worker.kill()
                worker = Worker(seeds, args.memory_mb)
    peaks.append(worker.stop())
    elapsed = time.monotonic() - started

    total = {key: sum(c[key] for c in counts.values()) for key in next(iter(counts.values()))}
    rows = [{"case": name, **counts[name]} for name in names]
    rows.append({"case": "all", **total})
    print_rows(rows, ("case", "tried", "read", "refused", "crash", "hang"))
    peak_mb = max(peaks) / 1024
    print(f"{elapsed:.0f} s, {tried} inputs, peak worker memory {peak_mb:.0f} MB "
          f"(limit {args.memory_mb} MB), load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    write_results(
        "fuzz",
        rows,
        seconds=elapsed,
        timeout_s=args.timeout,
        memory_limit_mb=args.memory_mb,
        peak_worker_memory_mb=peak_mb,
        rng_seed=args.seed,
        load_average=os.getloadavg(),
    )


if __name__ == "__main__":
    main()
