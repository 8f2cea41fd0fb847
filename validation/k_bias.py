"""Where a K̂ > 0 under the ``plain`` truth comes from (issue 13's must-show, a side study).

The K fit regresses the residual e − A (normalised EMG minus static optimization's activation)
on the history regressor x (:mod:`histact.evaluation.k_fit`). Under the ``plain`` truth there is
no history effect, so any slope is bias. With the truth at hand the residual splits into
(e − A_true), the EMG's own error, and (A_true − A_SO), static optimization's error in
reproducing the truth's activation; this script prints the regression estimate of c·K of each
part per subject, muscle, side and cycle, design ``leave-one-out``, on the truth's model,
coordinates and generalized forces (``--inputs truth`` of history_identification.py)::

    .venv/bin/python validation/k_bias.py [--seed 1] [--subjects 2] [--trial squat_01] \\
        [--stride 4] [--k 0] [--within]

``--within``: the same split of the within-cycle estimate
(:func:`histact.evaluation.k_fit.within_cycle_fit`: each cycle on the phase grid minus the
across-cycle phase mean), one line per subject, muscle and side, with the share of Σ x² that
varies across cycles and each cycle's mean x.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import history_identification as hi


def slope(x: np.ndarray, r: np.ndarray) -> float:
    """c·K by least squares of ``r`` on ``−x`` with a free intercept (k_fit.regression_k)."""
    xc = x - x.mean()
    return -float(np.dot(xc, r - r.mean()) / np.dot(xc, xc))


def within_split(data, trial, evaluation, time, cycles, stride: int) -> None:
    """Print the within-cycle estimate of each cycle set split into the EMG's part and static
    optimization's part (module docstring)."""
    from histact.evaluation.k_fit import cycle_sets, phase_resample

    for (subject, _, side, muscle), units in cycle_sets(evaluation.units).items():
        j = data.model.muscle_names.index(muscle)
        parts = {"e-A_SO": [], "e-A_true": [], "A_true-A_SO": [], "x": []}
        for u in units:
            t0, t1 = cycles[u.cycle - 1]
            frames = (time >= t0 - 1e-9) & (time <= t1 + 1e-9)
            a_true = trial.muscles.activation[::stride, j][frames]
            for name, values in (
                ("e-A_SO", u.emg - u.activation),
                ("e-A_true", u.emg - a_true),
                ("A_true-A_SO", a_true - u.activation),
                ("x", u.x),
            ):
                parts[name].append(phase_resample(values))
        arrays = {name: np.array(v) for name, v in parts.items()}
        tilde = {name: a - a.mean(axis=0) for name, a in arrays.items()}
        xx = float(np.sum(tilde["x"] ** 2))
        k = {name: -float(np.sum(tilde[name] * tilde["x"])) / xx for name in parts if name != "x"}
        means = " ".join(f"{m:.3g}" for m in arrays["x"].mean(axis=1))
        print(
            f"{subject} {units[0].paper} {side} | {k['e-A_SO']:8.1f} = {k['e-A_true']:8.1f} + "
            f"{k['A_true-A_SO']:8.1f} | {xx / float(np.sum(arrays['x'] ** 2)):.4f} | {means}"
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--subjects", type=int, default=2)
    parser.add_argument("--trial", default="squat_01")
    parser.add_argument("--stride", type=int, default=4)
    parser.add_argument("--k", type=float, default=0.0, help="truth K_hist (0: plain)")
    parser.add_argument("--within", action="store_true", help="split the within-cycle estimate")
    args = parser.parse_args(argv)
    job = {
        "k": args.k,
        "c": 1.0,
        "seed": args.seed,
        "subjects": args.subjects,
        "trials": [args.trial],
        "stride": args.stride,
        "designs": [hi.FIT_DESIGN],
    }
    print(
        "subject muscle side " + ("" if args.within else "cycle ") + "| K(e-A_SO) = K(e-A_true) "
        "+ K(A_true-A_SO) | "
        + (
            "share of sum x^2 across cycles | cycle means of x"
            if args.within
            else "RMS(A_SO-A_true) RMS(e-A_true) | delay_s"
        )
    )
    for index in range(1, args.subjects + 1):
        collected: list = []
        hi.evaluate_subject_from_truth(index, job, collect=collected)
        for data, trial, _, evaluation in collected:
            time = trial.point_time[:: args.stride]
            cycles = evaluation.record["windows"]["cycles_s"]
            delays = {r.muscle: r.delay_s for r in evaluation.rows}
            if args.within:
                within_split(data, trial, evaluation, time, cycles, args.stride)
                continue
            for u in evaluation.units:
                j = data.model.muscle_names.index(u.muscle)
                t0, t1 = cycles[u.cycle - 1]
                frames = (time >= t0 - 1e-9) & (time <= t1 + 1e-9)
                a_true = trial.muscles.activation[:: args.stride, j][frames]
                if a_true.size != u.activation.size:
                    raise SystemExit(f"frames of {u.muscle} cycle {u.cycle} do not match")
                print(
                    f"{u.subject} {u.paper} {u.side} {u.cycle} | "
                    f"{slope(u.x, u.emg - u.activation):8.1f} = "
                    f"{slope(u.x, u.emg - a_true):8.1f} + {slope(u.x, a_true - u.activation):8.1f}"
                    f" | {np.sqrt(np.mean((u.activation - a_true) ** 2)):.3f} "
                    f"{np.sqrt(np.mean((u.emg - a_true) ** 2)):.3f} | "
                    f"{delays[u.muscle]:.3f}"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
