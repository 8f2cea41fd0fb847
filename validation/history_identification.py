"""Must-show of issue 13: is a history effect found when it is there, and only then?

Runs, for every seed and truth condition, the synthetic-truth subjects of issue 12 through the
whole study and the comparison designs, then pools over seeds:

* truth ``history`` with K_hist = 10 and 30 (c = 1), design ``leave-one-out``: the power of the
  paired Wilcoxon test (p < 0.05 with A_mod closer) per movement and muscle, and the share of
  seeds in which K̂ lies within 25 % of the truth;
* truth ``plain`` (K = 0): the false-positive rate (p < 0.05) and the share of seeds whose K̂
  CI contains 0; the same data under design ``paper`` (the old, predetermined pattern, with its
  sign agreement);
* a detection-limit curve: power against the truth's own history effect (RMS of
  A − A_no_history over the trial, from ``truth/``), relative to the EMG noise level, with the
  effect at 80 % power.

Usage (the lead runs it after merging the ``synth`` and ``eval`` branches)::

    .venv/bin/python validation/history_identification.py --out validation_output \\
        [--seeds 10] [--subjects 7] [--k-hist 10 30] [--parallel 2] [--quick]

Resumable per seed: a seed whose ``done.json`` exists is not run again; ``--parallel`` seeds run
at once (each study serial inside). ``--quick``: 2 seeds, 2 subjects, K = 10 and plain, 300
bootstrap resamples (a smoke run). Cost: the study's IK dominates (about a minute per trial on
this machine), so the full run is hours; run it in the background.

It needs ``histact subjects --truth history|plain --k-hist K --seed S`` and the ``truth/``
files of issue 12; without them it stops at once, naming what is missing.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

HISTACT = [sys.executable, "-m", "histact"]
NEEDED_OPTIONS = ("--truth", "--k-hist")
ALPHA = 0.05
K_TOLERANCE = 0.25
POWER_TARGET = 0.8


def check_generator() -> None:
    """Stop with a clear message when the generator lacks the issue-12 options."""
    text = subprocess.run(
        [*HISTACT, "subjects", "--help"], capture_output=True, text=True, check=True
    ).stdout
    missing = [option for option in NEEDED_OPTIONS if option not in text]
    if missing:
        raise SystemExit(
            "error: histact subjects has no "
            + ", ".join(missing)
            + " option: the synthetic-truth generator of issue 12 (branch synth) is needed; "
            "merge it first"
        )


def run(command: list[str], log: Path) -> None:
    with open(log, "a", encoding="utf-8") as handle:
        handle.write("$ " + " ".join(command) + "\n")
        handle.flush()
        done = subprocess.run(command, stdout=handle, stderr=subprocess.STDOUT)
    if done.returncode not in (0,):
        raise RuntimeError(f"{' '.join(command)} failed (exit {done.returncode}); see {log}")


def truth_effects(raw: Path) -> dict[str, dict[str, float]]:
    """Per movement and paper muscle: mean over subjects, sides and trials of the RMS of
    A − A_no_history and the peak |dF|/F of the truth (``truth/<trial>/*.sto``)."""
    from histact.emg_bounds import load_muscle_map
    from histact.evaluation.compare import movement_of
    from histact.io.sto import read_sto
    from histact.resources import DEFAULT_MUSCLE_MAP

    by_model = {
        m: key.rsplit("_", 1)[0] for key, m in load_muscle_map(DEFAULT_MUSCLE_MAP).muscles.items()
    }
    sums: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for trial_dir in sorted(raw.glob("*/truth/*")):
        if not (trial_dir / "activation.sto").is_file():
            continue
        a = read_sto(trial_dir / "activation.sto")
        plain = read_sto(trial_dir / "activation_no_history.sto")
        dF = read_sto(trial_dir / "dF.sto") if (trial_dir / "dF.sto").is_file() else None
        force = read_sto(trial_dir / "force.sto") if (trial_dir / "force.sto").is_file() else None
        for label in a.labels:
            if label not in by_model or label not in plain.labels:
                continue
            diff = a.column(label) - plain.column(label)
            ratio = math.nan
            if dF is not None and force is not None and label in dF.labels:
                f = np.abs(force.column(label))
                ratio = float(np.max(np.abs(dF.column(label))[f > 0] / f[f > 0], initial=0.0))
            key = (movement_of(trial_dir.name), by_model[label])
            sums.setdefault(key, []).append((float(np.sqrt(np.mean(diff**2))), ratio))
    out: dict[str, dict[str, float]] = {}
    for (movement, muscle), values in sums.items():
        out.setdefault(movement, {})[muscle] = {
            "rms_dA": float(np.mean([v[0] for v in values])),
            "peak_dF_over_F": float(np.nanmean([v[1] for v in values])),
        }
    return out


def noise_level(raw: Path) -> float:
    """The EMG noise level the truth records (``truth.json`` ``emg_noise``), NaN if absent."""
    for path in sorted(raw.glob("*/truth/*/truth.json")) + sorted(raw.glob("*/truth/truth.json")):
        record = json.loads(path.read_text(encoding="utf-8"))
        for key in ("emg_noise", "emg_noise_level", "noise"):
            if isinstance(record.get(key), int | float):
                return float(record[key])
    return math.nan


def one_seed(job: dict) -> dict:
    """Generate, study and evaluate one seed of one condition; writes ``done.json``."""
    folder = Path(job["folder"])
    done = folder / "done.json"
    if done.is_file():
        return json.loads(done.read_text(encoding="utf-8"))
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "log.txt"
    raw, study = folder / "raw", folder / "study"
    truth = (
        ["--truth", "plain"] if job["k"] == 0 else ["--truth", "history", "--k-hist", str(job["k"])]
    )
    if not (raw / "subjects.json").is_file():
        run(
            [
                *HISTACT,
                "subjects",
                "--out",
                str(raw),
                "--subjects",
                str(job["subjects"]),
                "--seed",
                str(job["seed"]),
                *truth,
            ],
            log,
        )
    if not (study / "study.json").is_file():
        config = raw / "study.toml"
        command = [*HISTACT, "study"] + ([str(config)] if config.is_file() else [])
        command += [
            "--out",
            str(study),
            "--input",
            str(raw),
            "--executor",
            "serial",
            "--workers",
            "1",
        ]
        run(command, log)
    designs = ["leave-one-out", "paper"]
    command = [
        *HISTACT,
        "fit-k",
        str(study),
        "--design",
        "leave-one-out",
        "--also",
        "paper",
        "--bootstrap",
        str(job["bootstrap"]),
    ]
    if job["k"]:
        command += ["--truth-k", str(job["k"])]
    run(command, log)
    from histact.evaluation.study_evaluation import write_study_evaluation

    summary = write_study_evaluation(
        study,
        designs,
        fit_design="leave-one-out",
        bootstrap=job["bootstrap"],
        truth_k=job["k"] or None,
    )
    record = {
        "condition": job["condition"],
        "k_true": job["k"],
        "seed": job["seed"],
        "stats": summary["stats"],
        "k_fit": summary.get("k_fit", []),
        "warnings": summary.get("warnings", []),
        "truth": truth_effects(raw),
        "emg_noise": noise_level(raw),
    }
    done.write_text(json.dumps(record, indent=1, default=float) + "\n", encoding="utf-8")
    return record


def aggregate(records: list[dict]) -> dict:
    """Power, K̂ accuracy, false positives and sign agreement over seeds (module docstring)."""
    table: dict[tuple, dict] = {}
    for record in records:
        k = record["k_true"]
        fits = {(f["movement"], f["muscle"]): f for f in record["k_fit"]}
        for s in record["stats"]:
            key = (record["condition"], k, s["design"], s["movement"], s["muscle"])
            entry = table.setdefault(
                key,
                {
                    "seeds": 0,
                    "detected": 0,
                    "k_within": 0,
                    "ci_has_zero": 0,
                    "sign": [],
                    "effect": [],
                },
            )
            entry["seeds"] += 1
            p = s["p_wilcoxon"]
            entry["detected"] += int(p == p and p < ALPHA and s["mean_diff"] > 0)
            entry["sign"].append(s["sign_agreement"])
            truth = record["truth"].get(s["movement"], {}).get(s["muscle"], {})
            noise = record["emg_noise"]
            scale = noise if noise == noise and noise > 0 else 1.0  # absolute when unknown
            entry["effect"].append(truth.get("rms_dA", math.nan) / scale)
            fit = fits.get((s["movement"], s["muscle"]))
            if fit is not None and s["design"] == "leave-one-out":
                if k and abs(fit["k_hat"] - k) <= K_TOLERANCE * k:
                    entry["k_within"] += 1
                if fit["ci_low"] <= 0.0:
                    entry["ci_has_zero"] += 1
    rows = []
    for (condition, k, design, movement, muscle), e in table.items():
        rows.append(
            {
                "condition": condition,
                "k_true": k,
                "design": design,
                "movement": movement,
                "muscle": muscle,
                "seeds": e["seeds"],
                "power_or_fpr": e["detected"] / e["seeds"],
                "k_within_25pct": e["k_within"] / e["seeds"] if k else math.nan,
                "ci_contains_0": e["ci_has_zero"] / e["seeds"],
                "sign_agreement": float(np.nanmean(e["sign"])),
                "effect_over_noise": float(np.nanmean(e["effect"])) if e["effect"] else math.nan,
            }
        )
    return {"rows": rows}


def detection_limit(rows: list[dict]) -> tuple[np.ndarray, np.ndarray, float]:
    """Power against the truth effect (leave-one-out, history conditions) and the effect at
    80 % power by linear interpolation of the sorted points (NaN if never reached)."""
    points = sorted(
        (r["effect_over_noise"], r["power_or_fpr"])
        for r in rows
        if r["design"] == "leave-one-out"
        and r["k_true"]
        and r["effect_over_noise"] == r["effect_over_noise"]
    )
    if not points:
        return np.zeros(0), np.zeros(0), math.nan
    x, y = (np.array(v) for v in zip(*points, strict=True))
    y_mono = np.maximum.accumulate(y)
    reached = np.flatnonzero(y_mono >= POWER_TARGET)
    if reached.size == 0:
        return x, y, math.nan
    i = reached[0]
    limit = (
        x[0] if i == 0 else float(np.interp(POWER_TARGET, y_mono[i - 1 : i + 1], x[i - 1 : i + 1]))
    )
    return x, y, limit


def write_outputs(out: Path, records: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from histact.evaluation.report import _write_csv

    summary = aggregate(records)
    known = all(r["emg_noise"] == r["emg_noise"] and r["emg_noise"] > 0 for r in records)
    unit = (
        "× EMG noise level" if known else "(activation units: truth.json gave no EMG noise level)"
    )
    rows = summary["rows"]
    _write_csv(out / "identification.csv", list(rows[0]) if rows else ["condition"], rows)
    x, y, limit = detection_limit(rows)
    figure, axis = plt.subplots(figsize=(5.5, 4))
    axis.plot(x, y, "o-")
    axis.axhline(POWER_TARGET, color="k", ls=":")
    if limit == limit:
        axis.axvline(limit, color="r", ls="--", label=f"80 % power at {limit:.3g}")
        axis.legend()
    axis.set(
        xlabel="truth RMS(A - A_no_history) / EMG noise level",
        ylabel="power (p < 0.05)",
        title="Detection limit, design leave-one-out",
    )
    figure.tight_layout()
    figure.savefig(out / "detection_limit.png", dpi=110)
    plt.close(figure)
    k_rows = [(r, f) for r in records for f in r["k_fit"] if r["k_true"]]
    if k_rows:
        figure, axis = plt.subplots(figsize=(7, 4))
        labels = sorted({(f["movement"], f["muscle"]) for _, f in k_rows})
        for i, label in enumerate(labels):
            for r, f in k_rows:
                if (f["movement"], f["muscle"]) == label:
                    axis.plot(i, f["k_hat"] / r["k_true"], "o", alpha=0.5)
        axis.axhspan(1 - K_TOLERANCE, 1 + K_TOLERANCE, color="g", alpha=0.15)
        axis.set_xticks(range(len(labels)), [f"{m}\n{u}" for m, u in labels], fontsize=7)
        axis.set(ylabel="K̂ / K_true (c·K)", title="K̂ per seed (band: within 25 %)")
        figure.tight_layout()
        figure.savefig(out / "k_hat_per_seed.png", dpi=110)
        plt.close(figure)
    seeds = sorted({r["seed"] for r in records})
    lines = [
        "# History identification on synthetic truth (issue 13)",
        "",
        f"{len(seeds)} seed(s): {', '.join(map(str, seeds))}. Only c·K_hist is identifiable.",
        f"Detection limit (80 % power): {limit:.3g} {unit}, the truth's RMS of A − A_no_history.",
        "",
        "| condition | K | design | movement | muscle | seeds | power / FPR | K̂ within 25 % | "
        "CI ∋ 0 | sign agreement | effect/noise |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['condition']} | {r['k_true']:g} | {r['design']} | {r['movement']} | "
            f"{r['muscle']} | {r['seeds']} | {r['power_or_fpr']:.2f} | {r['k_within_25pct']:.2f} | "
            f"{r['ci_contains_0']:.2f} | {r['sign_agreement']:.2f} | {r['effect_over_noise']:.3g} |"
        )
    lines += [
        "",
        "![detection limit](detection_limit.png)",
        "",
        "![K per seed](k_hat_per_seed.png)",
    ]
    (out / "identification.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--subjects", type=int, default=7)
    parser.add_argument("--k-hist", type=float, nargs="+", default=[10.0, 30.0])
    parser.add_argument("--parallel", type=int, default=2, help="seeds run at once")
    parser.add_argument("--bootstrap", type=int, default=2000)
    parser.add_argument("--quick", action="store_true", help="2 seeds, 2 subjects, K 10 + plain")
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.subjects, args.k_hist, args.bootstrap = 2, 2, [10.0], 300
    check_generator()
    jobs = []
    for k in [*args.k_hist, 0.0]:
        condition = "plain" if k == 0 else f"history_K{k:g}"
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            jobs.append(
                {
                    "condition": condition,
                    "k": k,
                    "seed": seed,
                    "subjects": args.subjects,
                    "bootstrap": args.bootstrap,
                    "folder": str(args.out / condition / f"seed_{seed:03d}"),
                }
            )
    args.out.mkdir(parents=True, exist_ok=True)
    records, failures = [], []
    with ProcessPoolExecutor(max_workers=max(1, args.parallel)) as pool:
        futures = {pool.submit(one_seed, job): job for job in jobs}
        for future, job in futures.items():
            try:
                records.append(future.result())
                print(f"{job['condition']} seed {job['seed']}: done", flush=True)
            except Exception as error:  # one seed's failure is recorded, the rest go on
                failures.append(f"{job['condition']} seed {job['seed']}: {error}")
                print(f"{job['condition']} seed {job['seed']}: FAILED {error}", flush=True)
    if records:
        write_outputs(args.out, records)
        print(f"wrote {args.out / 'identification.md'}")
    for failure in failures:
        print("failed:", failure, file=sys.stderr)
    return 0 if records and not failures else 1


if __name__ == "__main__":
    sys.exit(main())
