"""Is the within-cycle c·K̂'s bias under the plain truth an error proportional to activation?

An offline check on a finished ``history_identification.py`` run (its seeds' ``k_units.npz``;
no static optimization is solved again). For every cycle set (subject, trial, side, muscle),
``r = EMG − A`` and ``x = W·A/(F_lv·cos α)`` go onto the common phase grid and lose their
across-cycle phase mean, as in :func:`histact.evaluation.k_fit.within_cycle_terms`. In the
variants ``A`` and ``A+dA``, the cycles' deviations of A (and of dA/dt) are then regressed out
of both r̃ and x̃ (Frisch–Waugh). That removes an EMG gain or delay error that scales with the
cycle's amplitude, before ``c·K̂ = Σ_s N_s / Σ_s D_s`` per side-muscle group and per movement
(``pooled``). The variant ``plain`` is the library's estimate.

The table gives, per condition, movement and group over the seeds:
- the median c·K̂ (1/m);
- the share of seeds with p < 0.05 (one-sample Wilcoxon of the N_s) and c·K̂ > 0, and with
  p < 0.05 either way;
- the share whose bootstrap 95 % CI over subjects contains 0;
- the share within 25 % of the truth;
- the SD over seeds.

    .venv/bin/python validation/within_nuisance.py [--run /work/validation_output/within] \\
        [--variants plain A A+dA]

Run 2 (2026-12-17, 30 seeds). Under the plain truth the heel-raise pooled median was 18.4 1/m
(``plain``), 25.2 (``A``) and 26.2 (``A+dA``). In the squats the adjustment widened the spread
(pooled SD 25.7 → 30; fast loaded 14.0 → 22.5). So the adjustment does not remove the bias,
and the library keeps the plain estimate.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from histact.evaluation.k_fit import MIN_CYCLES, PHASE_POINTS, cycle_sets, phase_resample

sys.path.insert(0, str(Path(__file__).resolve().parent))
from history_identification import load_units

CONDITIONS = {"plain": 0.0, "history_K10": 10.0, "history_K30": 30.0}
BOOTSTRAP = 1000


def _tilde(cycles, values) -> np.ndarray:
    """Each cycle's ``values(unit)`` on the phase grid minus the across-cycle phase mean."""
    grid = np.array([phase_resample(values(u), PHASE_POINTS) for u in cycles])
    return grid - grid.mean(axis=0)


def set_terms(cycles, variant: str) -> tuple[float, float]:
    """``(N, D) = (−Σ r̃·x̃, Σ x̃²)`` of one cycle set after the variant's nuisance regression."""
    r = _tilde(cycles, lambda u: u.emg - u.activation).ravel()
    x = _tilde(cycles, lambda u: u.x).ravel()
    if variant != "plain":
        nuisance = [_tilde(cycles, lambda u: u.activation).ravel()]
        if variant == "A+dA":
            nuisance.append(_tilde(cycles, lambda u: np.gradient(u.activation)).ravel())
        z = np.array(nuisance).T
        r = r - z @ np.linalg.lstsq(z, r, rcond=None)[0]
        x = x - z @ np.linalg.lstsq(z, x, rcond=None)[0]
    return float(-np.dot(r, x)), float(np.dot(x, x))


def seed_fits(units, variant: str) -> dict[tuple[str, str], tuple[float, float, float, float]]:
    """(movement, group) -> (c·K̂, Wilcoxon p, CI low, CI high) of one seed."""
    groups: dict[tuple[str, str], dict[str, list[float]]] = {}
    for (subject, _trial, _side, muscle), cycles in cycle_sets(units).items():
        if len(cycles) < MIN_CYCLES:
            continue
        n, d = set_terms(cycles, variant)
        for key in ((cycles[0].movement, muscle), (cycles[0].movement, "pooled")):
            total = groups.setdefault(key, {}).setdefault(subject, [0.0, 0.0])
            total[0] += n
            total[1] += d
    fits = {}
    rng = np.random.default_rng(10)
    for key, subjects in groups.items():
        n, d = (np.array([t[i] for t in subjects.values()]) for i in (0, 1))
        p = stats.wilcoxon(n).pvalue if n.size > 1 else np.nan
        draws = rng.integers(0, n.size, (BOOTSTRAP, n.size))
        low, high = np.percentile(n[draws].sum(1) / d[draws].sum(1), [2.5, 97.5])
        fits[key] = (n.sum() / d.sum(), p, low, high)
    return fits


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", type=Path, default=Path("/work/validation_output/within"))
    parser.add_argument("--variants", nargs="+", default=["plain", "A", "A+dA"])
    args = parser.parse_args(argv)
    for variant in args.variants:
        rows: dict[tuple[str, str, str], list] = {}
        for condition in CONDITIONS:
            for seed in sorted((args.run / condition).glob("seed_*")):
                for key, fit in seed_fits(load_units(seed / "k_units.npz"), variant).items():
                    rows.setdefault((condition, *key), []).append(fit)
        print(f"== variant {variant}")
        print("condition movement group | median c*K | p<.05 & K>0 | p<.05 | CI has 0 | "
              "within 25 % | SD")  # fmt: skip
        for (condition, movement, group), fits in sorted(rows.items()):
            v, truth = np.array(fits), CONDITIONS[condition]
            within = np.mean(np.abs(v[:, 0] - truth) <= 0.25 * truth) if truth else np.nan
            print(
                f"{condition:12s} {movement:18s} {group:10s} | {np.median(v[:, 0]):7.1f} | "
                f"{np.mean((v[:, 1] < 0.05) & (v[:, 0] > 0)):.1f} | {np.mean(v[:, 1] < 0.05):.1f}"
                f" | {np.mean((v[:, 2] <= 0) & (v[:, 3] >= 0)):.1f} | {within:.1f} | "
                f"{np.std(v[:, 0]):.1f}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
