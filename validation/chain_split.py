"""The full chain's within-cycle c·K̂ split into the EMG's part and static optimization's part.

For a finished ``history_identification.py --inputs pipeline`` run, every seed's study is read
back (the evaluation's K units, its cycle windows and SO time grid) beside the generator's
truth (``raw/<subject>/truth/<trial>/activation.sto``). The residual of each cycle is split as
``e − A_SO = (e − A_true) + (A_true − A_SO)``, and each part's within-cycle estimate
``−Σ r̃·x̃ / Σ x̃²`` (x the library's, subjects, sides and cycles of like length pooled per
seed) printed per seed with the median over seeds (the parts add up to the library's)::

    .venv/bin/python validation/chain_split.py /work/validation_output/pipeline_protocol \\
        [--muscle Sol] [--trial heel_raise_01]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

PARTS = ("e-A_SO", "e-A_true", "A_true-A_SO")


def seed_split(seed_dir: Path, paper: str, trial: str) -> dict[str, float]:
    """The three parts' c·K̂ of one seed (``PARTS``)."""
    from histact.evaluation.evaluate import read_units
    from histact.evaluation.k_fit import MIN_CYCLES, cycle_sets, like_cycles, phase_resample
    from histact.io.sto import read_sto

    sums = dict.fromkeys((*PARTS, "xx"), 0.0)
    for subject in sorted((seed_dir / "study").glob("S*")):
        folder = subject / trial / "evaluation" / "leave-one-out"
        if not (folder / "evaluation.json").is_file():
            continue
        cycles_s = json.loads((folder / "evaluation.json").read_text())["windows"]["cycles_s"]
        truth = read_sto(seed_dir / "raw" / subject.name / "truth" / trial / "activation.sto")
        so_time = read_sto(subject / trial / "so" / "activation.sto").time
        units = [u for u in read_units(folder) if u.paper == paper]
        for cycles in cycle_sets(units).values():
            cycles = like_cycles(cycles)
            if len(cycles) < MIN_CYCLES:
                continue
            series: dict[str, list] = {n: [] for n in (*PARTS, "x")}
            for u in cycles:
                t0, t1 = cycles_s[u.cycle - 1]
                t = so_time[(so_time >= t0 - 1e-9) & (so_time <= t1 + 1e-9)]
                if t.size != u.emg.size:
                    raise SystemExit(
                        f"{folder}: cycle {u.cycle} has {u.emg.size} frames, not {t.size}"
                    )
                a_true = np.interp(t, truth.time, truth.column(u.muscle))
                for name, values in zip(
                    (*PARTS, "x"),
                    (u.emg - u.activation, u.emg - a_true, a_true - u.activation, u.x),
                    strict=True,
                ):
                    series[name].append(phase_resample(values))
            tilde = {n: np.array(v) - np.array(v).mean(axis=0) for n, v in series.items()}
            for name in PARTS:
                sums[name] -= float(np.sum(tilde[name] * tilde["x"]))
            sums["xx"] += float(np.sum(tilde["x"] ** 2))
    return {name: sums[name] / sums["xx"] for name in PARTS}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a history_identification.py --inputs pipeline run")
    parser.add_argument("--muscle", default="Sol", help="paper muscle name (default: Sol)")
    parser.add_argument("--trial", default="heel_raise_01")
    args = parser.parse_args(argv)
    if not args.run.is_dir():
        parser.error(f"{args.run}: no such run folder")
    for condition in sorted(p for p in args.run.iterdir() if (p / "seed_001").is_dir()):
        rows = []
        for seed_dir in sorted(condition.glob("seed_*")):
            if not (seed_dir / "study" / "study.json").is_file():
                continue
            k = seed_split(seed_dir, args.muscle, args.trial)
            rows.append(k)
            print(
                f"{condition.name} {seed_dir.name}: c*K^ {k['e-A_SO']:8.1f} = EMG "
                f"{k['e-A_true']:8.1f} + SO {k['A_true-A_SO']:8.1f}"
            )
        if rows:
            medians = {n: float(np.median([r[n] for r in rows])) for n in PARTS}
            print(
                f"{condition.name} median over {len(rows)} seeds: c*K^ {medians['e-A_SO']:.1f}, "
                f"EMG {medians['e-A_true']:.1f}, SO {medians['A_true-A_SO']:.1f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
