"""The full chain's within-cycle c·K̂ against its truth-input twin, seed by seed.

For two finished ``history_identification.py`` runs over the same seeds, subjects and cycles,
one ``--inputs pipeline`` (the chain) and one ``--inputs truth`` (its twin), and optionally
more runs to set beside them (``--also NAME=DIR``), prints per group (movement, muscle) the
plain rejections (p_within < 0.05), the plain median c·K̂, the share found at the history
condition (p < 0.05 and c·K̂ > 0), its median c·K̂ with the SD over seeds, the share within
25 % of the truth's c·K and the per-seed ratio chain K̂ / twin K̂ (median, 10–90 %), as a
Markdown table (runs 15 and 16 of validation/README.md), and draws the per-seed scatter of
chain against twin c·K̂ (``--figure``)::

    .venv/bin/python validation/chain_vs_truth.py \\
        --chain /work/validation_output/pipeline_cycles10_volume \\
        --truth /work/validation_output/pipeline_cycles10_truth \\
        --also uniform=/work/validation_output/pipeline_cycles10 --figure chain_vs_truth.png
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from history_identification import ALPHA, K_TOLERANCE, condition_name

PLAIN = condition_name(0.0)


def read_run(folder: Path) -> tuple[dict[str, dict[str, dict[tuple[str, str], dict]]], float]:
    """{condition: {seed: {(movement, muscle): k_fit record}}} of a run's finished seeds, and
    the truth's compensation share c its history seeds record."""
    run: dict[str, dict[str, dict[tuple[str, str], dict]]] = {}
    shares = set()
    for done in sorted(folder.glob("*/seed_*/done.json")):
        record = json.loads(done.read_text(encoding="utf-8"))
        fits = {(k["movement"], k["muscle"]): k for k in record.get("k_fit", [])}
        run.setdefault(done.parent.parent.name, {})[done.parent.name] = fits
        if done.parent.parent.name != PLAIN:
            shares.add(float(record.get("c", 1.0)))
    if len(shares) > 1:
        raise SystemExit(f"{folder}: its seeds have different c ({sorted(shares)})")
    return run, shares.pop() if shares else 1.0


def history_condition(run: dict, c: float = 1.0) -> tuple[str, float]:
    """The run's one history condition (``history_K<k>``) and its truth's c·K (K of the
    folder name times the seeds' recorded c, 1 in the runs reported)."""
    names = sorted(name for name in run if name.startswith("history_K"))
    if len(names) != 1:
        raise SystemExit(
            f"the chain run has history conditions {names or 'none'}: this compares one"
        )
    k = float(names[0].removeprefix("history_K"))
    return names[0], k * c


def group_summary(run: dict, condition: str, truth_ck: float, group) -> dict | None:
    """The columns of one run for one group; None where the run has no such group."""
    plain = [s[group] for s in run.get(PLAIN, {}).values() if group in s]
    history = {seed: s[group] for seed, s in run.get(condition, {}).items() if group in s}
    if not plain or not history:
        return None
    k = np.array([f["k_within"] for f in history.values()], dtype=float)
    return {
        "rejections": f"{sum(f['p_within'] < ALPHA for f in plain)}/{len(plain)}",
        "plain_median": float(np.median([f["k_within"] for f in plain])),
        "found": float(
            np.mean([f["p_within"] < ALPHA and f["k_within"] > 0 for f in history.values()])
        ),
        "median": float(np.median(k)),
        "sd": float(np.std(k, ddof=1)) if k.size > 1 else float("nan"),
        "within": float(np.mean(np.abs(k - truth_ck) <= K_TOLERANCE * truth_ck)),
        "per_seed": {seed: f["k_within"] for seed, f in history.items()},
    }


def table(runs: dict[str, dict], truth_name: str, c: float = 1.0) -> tuple[list[str], list[tuple]]:
    """The Markdown lines and, per group, the paired (chain, twin) c·K̂ of the seeds (the
    first run is the chain; ``c`` the truth's compensation share)."""
    chain_name = next(iter(runs))
    condition, truth_ck = history_condition(runs[chain_name], c)
    names = list(runs)
    groups = sorted({g for run in runs.values() for s in run.get(PLAIN, {}).values() for g in s})
    head = (
        f"| group | plain rejections: {' / '.join(names)} | plain median K̂ | "
        f"c·K = {truth_ck:g} found | median K̂ (SD) | K̂ within 25 % | per seed "
        f"{chain_name} / {truth_name}: median (10–90 %) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|"]
    pairs = []
    for group in groups:
        rows = {n: group_summary(run, condition, truth_ck, group) for n, run in runs.items()}
        if rows[chain_name] is None or rows[truth_name] is None:
            continue

        def cells(key, form, rows=rows):
            return " / ".join("–" if r is None else format(r[key], form) for r in rows.values())

        chain, twin = rows[chain_name]["per_seed"], rows[truth_name]["per_seed"]
        common = sorted(set(chain) & set(twin))
        ratio = np.array([chain[s] / twin[s] for s in common if twin[s] != 0])
        pairs.append((group, [(chain[s], twin[s]) for s in common]))
        spread = "–"
        if ratio.size:
            low, high = np.percentile(ratio, [10, 90])
            spread = f"{np.median(ratio):.2f} ({low:.2f}–{high:.2f})"
        medians = " / ".join(
            "–" if r is None else f"{r['median']:.1f} ({r['sd']:.1f})" for r in rows.values()
        )
        rejections = " / ".join("–" if r is None else r["rejections"] for r in rows.values())
        lines.append(
            f"| {group[0]} {group[1]} | {rejections} | {cells('plain_median', '.1f')} | "
            f"{cells('found', '.2f')} | {medians} | {cells('within', '.2f')} | {spread} |"
        )
    return lines, pairs


def figure(path: Path, pairs, truth_ck: float, labels: tuple[str, str]) -> None:
    """Per group, each seed's chain c·K̂ against its twin's, with the identity line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 5.0))
    values = [v for _, seeds in pairs for pair in seeds for v in pair]
    low, high = min([0.0, *values]), max([truth_ck, *values])
    ax.plot([low, high], [low, high], color="0.6", lw=1, label="chain = truth inputs")
    ax.axhline(truth_ck, color="green", lw=0.8, ls=":", label=f"truth c·K = {truth_ck:g}")
    for group, seeds in pairs:
        if seeds:
            twin, chain = zip(*[(t, c) for c, t in seeds], strict=True)
            ax.scatter(twin, chain, s=18, label=f"{group[0]} {group[1]}")
    ax.set_xlabel(f"c·K̂, {labels[1]} (1/m)")
    ax.set_ylabel(f"c·K̂, {labels[0]} (1/m)")
    ax.set_title("within-cycle c·K̂ per seed: the full chain against its truth inputs", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--chain", type=Path, required=True, help="an --inputs pipeline run")
    parser.add_argument("--truth", type=Path, required=True, help="its --inputs truth twin")
    parser.add_argument("--also", action="append", default=[], metavar="NAME=DIR")
    parser.add_argument("--figure", type=Path, help="the per-seed scatter (.png)")
    args = parser.parse_args(argv)
    folders = {"chain": args.chain}
    for item in args.also:
        name, sep, folder = item.partition("=")
        if not sep or not name:
            parser.error(f"--also {item}: give NAME=DIR")
        folders[name] = Path(folder)
    folders["truth"] = args.truth
    runs, shares = {}, {}
    for name, folder in folders.items():
        if not folder.is_dir():
            parser.error(f"{folder}: no such run folder")
        runs[name], shares[name] = read_run(folder)
        if PLAIN not in runs[name]:
            parser.error(f"{folder}: no finished plain seeds (*/seed_*/done.json)")
    lines, pairs = table(runs, "truth", shares["chain"])
    print("\n".join(lines))
    if args.figure is not None:
        truth_ck = history_condition(runs["chain"], shares["chain"])[1]
        figure(args.figure, pairs, truth_ck, ("chain", "truth inputs"))
        print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
