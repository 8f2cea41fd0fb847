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
    .venv/bin/python validation/k_bias.py --scale --k 10 --subjects 7 --scale-seeds 1 2 3 \\
        --trials heel_raise_01 squat_01 squat_fast_loaded_01 [--cycles 10] [--ingredients] \\
        [--emg-forward] [--fiber-kinematics elastic_tendon] [--so-cost stress] \\
        [--passive include] [--design unbounded]

``--within``: the same split of the within-cycle estimate
(:func:`histact.evaluation.k_fit.within_cycle_fit`: each cycle on the phase grid minus the
across-cycle phase mean), one line per subject, muscle and side, with the share of Σ x² that
varies across cycles and each cycle's mean x.

``--scale`` (a history truth, ``--k`` > 0; ``--cycles N`` as history_identification.py): what
the within-cycle c·K̂ estimates. The truth's own regressor is
``x_true = (A_no_history − A)/(c·K)`` (Eq. 7 with the truth's compliant-tendon fibres, F_lv
and cos α); the estimator's x comes from SO's rigid-tendon fibres. With ``r̃ = −c·K·x̃_true +
error``, the estimate reads ``λ·c·K`` with ``λ = Σ x̃_true·x̃ / Σ x̃²`` (the tilde: the
across-cycle phase mean removed). Printed per trial and muscle, the subjects pooled: λ, the
correlation of x̃_true with x̃, and c·K̂ split into the EMG's error (e − A_true), the history
effect (λ·c·K) and SO's error against the truth without history (A_no_history − A_SO); then,
over the seeds (``--scale-seeds``), the share of seeds whose test finds the effect and whose
c·K̂ lies within 25 % of c·K, for the library's estimate and for an oracle that has the
truth's x_true in place of x (what the method gives where its work model is right).

``--ingredients`` (with ``--scale``): which of the estimator's ingredients makes λ ≠ 1. x is
``W·A/(F_lv·cos α)`` with ``W = Σ F·l̇·Δt``, every part from the compared muscle's own
static-optimization solve (design ``leave-one-out`` unless ``--design``); λ is printed for x
rebuilt with one or more parts replaced by the truth's (its force F, activation A, work W)
or with the fibres behind the stretched tendons (``elastic``,
:mod:`histact.algorithms.elastic_tendon`). The column ``library`` is the evaluation's own
x; ``truth W, A`` differs from x_true only in F_lv·cos α.

``--emg-forward`` (with ``--ingredients``, about 2 min per subject and trial): x from an
EMG-driven forward model, the model's own ``Thelen2003Muscle`` with its compliant tendon
(:func:`forward_unit`) driven along SO's muscle-tendon length by an excitation: the truth's
(noise-free EMG), the normalised EMG moved back by the truth's electromechanical delay (the
best timing an EMG can have), or moved back by the delay the evaluation estimated. Beside λ,
the work W at each trial's end of the truth, SO, the forward runs, and the truth's
lengthening part of W (W is what is left of it and the shortening part).

``--within-seeds S ...`` (with ``--within``): the same split pooled over seeds, a line per trial
and group (muscle, ``pooled``): the mean over seeds of c·K̂ (its standard error over the
seeds) as the EMG's part plus SO's part, and how many seeds reject at p < 0.05 (the jackknife
t test, :func:`histact.evaluation.k_fit.ratio_p`). With ``--truth-set NAME=VALUE`` (a field of
:class:`histact.subjects.settings.SubjectsSettings`: ``crosstalk``, ``emg_noise``,
``emd_ms``, ...) and ``--subject-set NAME=VALUE`` (a field of a drawn
:class:`histact.subjects.cohort.Subject`: ``sway_amplitude_m``, ``mvic_share`` for every
channel) the truth is made with one of its error sources removed, the rest of each subject
(its motions, its EMG's noise draws) unchanged, so that a difference from the default is
that source's part (paired by seed)::

    .venv/bin/python validation/k_bias.py --within --within-seeds 1 2 3 4 5 6 7 8 9 10 \
        --subjects 7 --trial heel_raise_01 [--subject-set mvic_share=1] \
        [--subject-set sway_amplitude_m=0] [--truth-set crosstalk=0]

``--so-cost``, ``--passive``, ``--design``: the estimator's static optimization set up
otherwise than the study's default (volume cost, passive force excluded, ``leave-one-out``),
to see which of its differences from the truth's sharing (squared stress, passive force in
the balance, no EMG bounds) moves λ. With all three as the truth's (``--so-cost stress
--passive include --design unbounded``) what is left is the tendon and the activation floor.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import history_identification as hi


def slope(x: np.ndarray, r: np.ndarray) -> float:
    """c·K by least squares of ``r`` on ``−x`` with a free intercept (k_fit.regression_k)."""
    xc = x - x.mean()
    return -float(np.dot(xc, r - r.mean()) / np.dot(xc, xc))


def cycle_truth(trial, unit, j: int, time, cycles, stride: int, series: str = "activation"):
    """The truth's ``trial.muscles.<series>`` of muscle ``j`` at ``unit``'s cycle frames."""
    t0, t1 = cycles[unit.cycle - 1]
    frames = (time >= t0 - 1e-9) & (time <= t1 + 1e-9)
    return getattr(trial.muscles, series)[::stride, j][frames]


def within_series(trial, units, j: int, time, cycles, stride: int) -> dict[str, np.ndarray]:
    """One cycle set's cycles × phases: the residual ``r`` = e − A_SO, its EMG part ``emg`` =
    e − A_true and its SO part ``so`` = A_true − A_SO, and ``x`` (each cycle on the phase
    grid of :func:`histact.evaluation.k_fit.phase_resample`)."""
    from histact.evaluation.k_fit import phase_resample

    series: dict[str, list] = {n: [] for n in ("r", "emg", "so", "x")}
    for u in units:
        a_true = cycle_truth(trial, u, j, time, cycles, stride)
        for name, values in (
            ("r", u.emg - u.activation),
            ("emg", u.emg - a_true),
            ("so", a_true - u.activation),
            ("x", u.x),
        ):
            series[name].append(phase_resample(values))
    return {name: np.array(values) for name, values in series.items()}


def within_split(data, trial, evaluation, time, cycles, stride: int) -> None:
    """Print the within-cycle estimate of each cycle set split into the EMG's part and static
    optimization's part (module docstring)."""
    from histact.evaluation.k_fit import cycle_sets

    for (subject, _, side, muscle), units in cycle_sets(evaluation.units).items():
        j = data.model.muscle_names.index(muscle)
        arrays = within_series(trial, units, j, time, cycles, stride)
        tilde = {name: a - a.mean(axis=0) for name, a in arrays.items()}
        xx = float(np.sum(tilde["x"] ** 2))
        k = {name: -float(np.sum(tilde[name] * tilde["x"])) / xx for name in ("r", "emg", "so")}
        means = " ".join(f"{m:.3g}" for m in arrays["x"].mean(axis=1))
        print(
            f"{subject} {units[0].paper} {side} | {k['r']:8.1f} = {k['emg']:8.1f} + "
            f"{k['so']:8.1f} | {xx / float(np.sum(arrays['x'] ** 2)):.4f} | {means}"
        )


def scale_terms(data, trial, evaluation, time, cycles, stride: int, k: float) -> list[dict]:
    """Per cycle set of one trial: ``Σ x̃²``, ``Σ x̃_true·x̃``, ``Σ x̃_true²`` and the numerators
    ``−Σ r̃·x̃`` of the residual, its EMG part and its SO part (``--scale``, module docstring)."""
    from histact.evaluation.k_fit import MIN_CYCLES, cycle_sets, phase_resample

    out = []
    for (subject, _, side, muscle), units in cycle_sets(evaluation.units).items():
        if len(units) < MIN_CYCLES:
            continue
        j = data.model.muscle_names.index(muscle)
        series: dict[str, list] = {n: [] for n in ("r", "emg", "so", "x", "x_true")}
        # r = (e − A_true) + (A_true − A_no_history) + (A_no_history − A_SO), the middle term
        # −c·K·x_true (Eq. 7): the EMG's error, the history effect, SO's error
        for u in units:
            a_true = cycle_truth(trial, u, j, time, cycles, stride)
            a_plain = cycle_truth(trial, u, j, time, cycles, stride, "activation_no_history")
            for name, values in (
                ("r", u.emg - u.activation),
                ("emg", u.emg - a_true),
                ("so", a_plain - u.activation),
                ("x", u.x),
                ("x_true", (a_plain - a_true) / k),  # Eq. 7 solved for W·A/(F_lv·cos α)
            ):
                series[name].append(phase_resample(values))
        t = {n: np.array(v) - np.array(v).mean(axis=0) for n, v in series.items()}
        record = {"trial": trial.name, "muscle": units[0].paper, "subject": subject, "side": side}
        record |= {f"N_{n}": -float(np.sum(t[n] * t["x"])) for n in ("r", "emg", "so")}
        record["N_oracle"] = -float(np.sum(t["r"] * t["x_true"]))  # the estimate on x_true
        record |= {
            "xx": float(np.sum(t["x"] ** 2)),
            "tx": float(np.sum(t["x_true"] * t["x"])),
            "tt": float(np.sum(t["x_true"] ** 2)),
        }
        out.append(record)
    return out


INGREDIENTS = (
    "library",
    "truth F in W",
    "truth A",
    "truth W",
    "truth W, A",
    "elastic fibres",
    "elastic, truth F, A",
)


#: ``--emg-forward``: x from the model's own compliant unit driven forward (module docstring).
FORWARD_INGREDIENTS = (
    "forward, truth's u",
    "forward, EMG at the truth's EMD",
    "forward, EMG at its delay",
)
#: The forward integration's step (s) and its RK4 sub-steps at most (stiff tendons).
FORWARD_STEP_S, FORWARD_SUBSTEPS = 0.002, 50


def forward_unit(muscle, t, mt_length, excitation):
    """``muscle`` (a ``Thelen2003Muscle`` of the model) forward-simulated along ``mt_length``
    with ``excitation`` (both at ``t``): its work ``W = Σ F·l̇_fibre·Δt``, activation and
    capacity ``F0·f_l·f_v·cos α`` at ``t`` (:func:`histact.muscle.simulation.simulate`, RK4
    on a :data:`FORWARD_STEP_S` grid, the length a cubic spline, the excitation linear)."""
    from scipy.interpolate import CubicSpline

    from histact.muscle.parts import KosterinaWorkHistory
    from histact.muscle.simulation import simulate
    from histact.muscle.variants import thelen2003_stack

    fine = np.arange(t[0], t[-1] + 1e-12, FORWARD_STEP_S)
    length = CubicSpline(t, mt_length)(fine)[:, None]
    drive = np.clip(np.interp(fine, t, excitation), 0.01, 1.0)[:, None]
    run = simulate(thelen2003_stack([muscle]), fine, length, drive, max_substeps=FORWARD_SUBSTEPS)
    force, fiber = run.mtu_force[:, 0], run.fiber_force[:, 0]
    cos = np.where(fiber > 0, force / np.where(fiber > 0, fiber, 1.0), 1.0)
    capacity = (
        muscle.max_isometric_force * run.active_force_length[:, 0] * run.force_velocity[:, 0] * cos
    )
    w = KosterinaWorkHistory().work(fine, force, run.fiber_velocity[:, 0])
    return tuple(np.interp(t, fine, y) for y in (w, run.activation[:, 0], capacity))


def capture_solutions() -> list:
    """Make the evaluation keep every design solution it solves (appended to the list)."""
    import histact.evaluation.evaluate as evaluate

    kept: list = []
    solve = evaluate.solve_design

    def keeping(*args, **kwargs):
        kept.append(solve(*args, **kwargs))
        return kept[-1]

    evaluate.solve_design = keeping
    return kept


def ingredient_terms(
    data, trial, evaluation, solution, time, cycles, stride: int, k: float,
    forward_emd_s: float | None = None,
):  # fmt: skip
    """Per cycle set: ``Σ x̃_true·x̃_v`` and ``Σ x̃_v²`` of every x variant of
    :data:`INGREDIENTS` (and with ``forward_emd_s``, the truth's electromechanical delay, of
    :data:`FORWARD_INGREDIENTS`, with each one's and the truth's and SO's work at the trial's
    end; ``--ingredients``, module docstring)."""
    from histact.algorithms.elastic_tendon import elastic_tendon_forces
    from histact.evaluation.k_fit import MIN_CYCLES, cycle_sets, phase_resample
    from histact.muscle.parts import KosterinaWorkHistory

    work = KosterinaWorkHistory().work  # Eq. 6, the plug-in's default rectangle rule
    truth = trial.muscles
    out = []
    for (subject, _, _side, muscle), units in cycle_sets(evaluation.units).items():
        if len(units) < MIN_CYCLES:
            continue
        j = data.model.muscle_names.index(muscle)
        table = solution.tables[solution.bounds.solve_of[solution.bounds.compared.index(muscle)]]
        i = table.muscles.index(muscle)
        t = table.time
        if not np.array_equal(t, time[: t.size]):  # the truth's frames below are time's
            raise SystemExit(f"{trial.name}: the solve's frames are not the trial's")
        force, a, v = table.force[:, i], table.activation[:, i], table.fiber_velocity[:, i]
        cap = table.f_lv[:, i] * table.cos_alpha[:, i]
        f_true = truth.force[::stride, j][: t.size]
        a_true = truth.activation[::stride, j][: t.size]
        w_true = truth.work[::stride, j][: t.size]
        muscle_model = [data.model.muscles[j]]
        el = elastic_tendon_forces(
            muscle_model, t, table.mt_length[:, [i]], table.mt_velocity[:, [i]], force[:, None]
        )
        el_true = elastic_tendon_forces(
            muscle_model, t, table.mt_length[:, [i]], table.mt_velocity[:, [i]], f_true[:, None]
        )
        cap_el, cap_el_true = (s.f_lv[:, 0] * s.cos_alpha[:, 0] for s in (el, el_true))

        def x(w, act, capacity):
            return np.where(capacity > 0, w * act / np.where(capacity > 0, capacity, 1.0), 0.0)

        variants = {
            "truth F in W": x(work(t, f_true, v), a, cap),
            "truth A": x(work(t, force, v), a_true, cap),
            "truth W": x(w_true, a, cap),
            "truth W, A": x(w_true, a_true, cap),
            "elastic fibres": x(work(t, force, el.fiber_velocity[:, 0]), a, cap_el),
            "elastic, truth F, A": x(
                work(t, f_true, el_true.fiber_velocity[:, 0]), a_true, cap_el_true
            ),
        }
        names = INGREDIENTS + (FORWARD_INGREDIENTS if forward_emd_s is not None else ())
        ends = {}
        if forward_emd_s is not None:
            pair = next(n for n, p in enumerate(evaluation.series.pairs) if p.muscle == muscle)
            emg = evaluation.series.emg[:, pair]
            delay = next(r.delay_s for r in evaluation.rows if r.muscle == muscle)
            drives = {
                "forward, truth's u": truth.excitation[::stride, j][: t.size],
                # the EMG leads the excitation that drives the force (subjects.emg): moved back
                "forward, EMG at the truth's EMD": np.interp(
                    t - forward_emd_s, evaluation.series.time, emg
                ),
                "forward, EMG at its delay": np.interp(t - delay, evaluation.series.time, emg),
            }
            for name, drive in drives.items():
                w_f, a_f, cap_f = forward_unit(muscle_model[0], t, table.mt_length[:, i], drive)
                variants[name] = x(w_f, a_f, cap_f)
                ends[f"W {name}"] = float(w_f[-1])
            ends["W truth"] = float(w_true[-1])
            ends["W SO"] = float(work(t, force, v)[-1])
            lengthening = np.maximum(truth.fiber_velocity[::stride, j][: t.size], 0.0)
            ends["W truth, lengthening part"] = float(work(t, f_true, lengthening)[-1])
        series: dict[str, list] = {n: [] for n in ("x_true", *names)}
        rebuilt = x(work(t, force, v), a, cap)  # the library's x, as a check of the parts
        for u in units:
            t0, t1 = cycles[u.cycle - 1]
            frames = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
            if not np.allclose(rebuilt[frames], u.x, rtol=1e-9, atol=1e-12):
                raise SystemExit(f"{subject} {muscle} cycle {u.cycle}: x rebuilt is not x")
            a_cycle = cycle_truth(trial, u, j, time, cycles, stride)
            a_plain = cycle_truth(trial, u, j, time, cycles, stride, "activation_no_history")
            series["x_true"].append(phase_resample((a_plain - a_cycle) / k))
            series["library"].append(phase_resample(u.x))
            for name, values in variants.items():
                series[name].append(phase_resample(values[frames]))
        tilde = {n: np.array(v) - np.array(v).mean(axis=0) for n, v in series.items()}
        record = {"trial": trial.name, "muscle": units[0].paper, "subject": subject, **ends}
        for name in names:
            record[f"tx {name}"] = float(np.sum(tilde["x_true"] * tilde[name]))
            record[f"xx {name}"] = float(np.sum(tilde[name] ** 2))
        out.append(record)
    return out


def print_ingredients(records: list[dict]) -> None:
    """λ of every x variant per trial and muscle, the subjects and seeds pooled, ± its
    jackknife standard error over the subjects (each seed's subjects are others)."""
    from histact.evaluation.k_fit import _ratio_jackknife

    names = [n for n in (*INGREDIENTS, *FORWARD_INGREDIENTS) if f"tx {n}" in records[0]]
    groups: dict[tuple[str, str], dict[tuple, dict[str, float]]] = {}
    ends: dict[tuple[str, str], dict[str, list[float]]] = {}
    for r in records:
        per = groups.setdefault((r["trial"], r["muscle"]), {})
        g = per.setdefault((r.get("seed"), r["subject"]), {})
        for key, value in r.items():
            if key[:3] in ("tx ", "xx "):
                g[key] = g.get(key, 0.0) + value
            elif key[:2] == "W ":
                ends.setdefault((r["trial"], r["muscle"]), {}).setdefault(key, []).append(value)
    print("trial muscle | lambda (± jackknife SE over subjects) of x with: " + " | ".join(names))
    for (trial, muscle), per in sorted(groups.items()):
        cells = []
        for n in names:
            tx = np.array([g[f"tx {n}"] for g in per.values()])
            xx = np.array([g[f"xx {n}"] for g in per.values()])
            lam, se, _ = _ratio_jackknife(tx, xx)
            cells.append(f"{lam:.2f} ± {se:.2f}")
        print(f"{trial} {muscle} | " + " | ".join(cells))
    if ends:
        keys = list(next(iter(ends.values())))
        print("\ntrial muscle | the work W at the trial's end (J), mean (min, max) over subjects "
              "and sides: " + " | ".join(k[2:] for k in keys))  # fmt: skip
        for (trial, muscle), values in sorted(ends.items()):
            cells = [f"{np.mean(v):.2f} ({min(v):.2f}, {max(v):.2f})" for v in values.values()]
            print(f"{trial} {muscle} | " + " | ".join(cells))


def subject_sums(records: list[dict], keys: Sequence[str]) -> dict[tuple, dict[str, list]]:
    """``keys`` of the records summed per (trial, group, seed) and subject, the groups being
    each muscle and ``pooled`` (the sides, and in ``pooled`` the muscles, added)."""
    sums: dict[tuple, dict[str, list[float]]] = {}
    for r in records:
        for group in (r["muscle"], "pooled"):
            per = sums.setdefault((r["trial"], group, r["seed"]), {})
            total = per.setdefault(r["subject"], [0.0] * len(keys))
            for i, key in enumerate(keys):
                total[i] += r[key]
    return sums


def print_seed_rates(records: list[dict], k: float) -> None:
    """Per trial and group (muscle, ``pooled``), over the seeds: the share with p < 0.05 and
    c·K̂ > 0 (the jackknife t test, :func:`histact.evaluation.k_fit.ratio_p`) and the share
    within 25 % of c·K, of the library's estimate (x from SO) and of the oracle one (the same
    residual on the truth's own x_true, ``−Σ r̃·x̃_true / Σ x̃_true²``)."""
    from histact.evaluation.k_fit import ratio_p

    sums = subject_sums(records, ("N_r", "xx", "N_oracle", "tt"))
    rates: dict[tuple[str, str], list[tuple[float, ...]]] = {}
    for (trial, group, _), per in sums.items():
        n, d, n_oracle, d_oracle = np.array(list(per.values())).T
        row = []
        for num, den in ((n, d), (n_oracle, d_oracle)):
            estimate = num.sum() / den.sum()
            row += [
                estimate,
                float(ratio_p(num, den) < 0.05 and estimate > 0),
                float(abs(estimate - k) <= 0.25 * k),
            ]
        rates.setdefault((trial, group), []).append(tuple(row))
    print(
        "trial group seeds | estimate: mean c*K^, p<0.05 & K^>0, within 25 % | "
        "oracle (x_true): the same"
    )
    for (trial, group), rows in sorted(rates.items()):
        a = np.array(rows)
        print(
            f"{trial} {group} {len(a)} | {a[:, 0].mean():+.1f}, {a[:, 1].mean():.2f}, "
            f"{a[:, 2].mean():.2f} | {a[:, 3].mean():+.1f}, {a[:, 4].mean():.2f}, "
            f"{a[:, 5].mean():.2f}"
        )


def print_scale(records: list[dict]) -> None:
    """λ, corr(x̃_true, x̃) and c·K̂ = EMG error + λ·c·K + SO error per trial and muscle (the
    subjects pooled)."""
    groups: dict[tuple[str, str], dict[str, float]] = {}
    for r in records:
        g = groups.setdefault((r["trial"], r["muscle"]), dict.fromkeys(("xx", "tx", "tt"), 0.0))
        for key in ("xx", "tx", "tt", "N_r", "N_emg", "N_so"):
            g[key] = g.get(key, 0.0) + r[key]
    print(
        "trial muscle | lambda = sum(xt*x)/sum(x*x) | corr(xt, x) | c*K^ = EMG error + "
        "lambda*c*K + SO error (A_no_history - A_SO)"
    )
    for (trial, muscle), g in sorted(groups.items()):
        lam, corr = g["tx"] / g["xx"], g["tx"] / np.sqrt(g["xx"] * g["tt"])
        k, k_emg, k_so = (g[n] / g["xx"] for n in ("N_r", "N_emg", "N_so"))
        print(
            f"{trial} {muscle} | {lam:.2f} | {corr:.2f} | {k:+.1f} = {k_emg:+.1f} + "
            f"{k - k_emg - k_so:+.1f} + {k_so:+.1f}"
        )


def within_terms(data, trial, evaluation, time, cycles, stride: int) -> list[dict]:
    """Per cycle set of one trial: the within-cycle numerators ``−Σ r̃·x̃`` of the residual,
    of its EMG part (e − A_true) and of its SO part (A_true − A_SO), and ``Σ x̃²``, over the
    set's like cycles as :func:`histact.evaluation.k_fit.within_cycle_fit` takes them (so the
    residual's terms pooled are the library's estimate). Under a history truth A_true holds
    the effect, so SO's part does too."""
    from histact.evaluation.k_fit import MIN_CYCLES, cycle_sets, like_cycles

    out = []
    for (subject, _, side, muscle), members in cycle_sets(evaluation.units).items():
        units = like_cycles(members)
        if len(units) < MIN_CYCLES:
            continue
        j = data.model.muscle_names.index(muscle)
        arrays = within_series(trial, units, j, time, cycles, stride)
        t = {n: a - a.mean(axis=0) for n, a in arrays.items()}
        record = {"trial": trial.name, "muscle": units[0].paper, "subject": subject, "side": side}
        record |= {f"N_{n}": -float(np.sum(t[n] * t["x"])) for n in ("r", "emg", "so")}
        record["xx"] = float(np.sum(t["x"] ** 2))
        out.append(record)
    return out


def print_within_seeds(records: list[dict]) -> None:
    """Per trial and group, over the seeds: the mean c·K̂ (SE over seeds) = the EMG's part +
    SO's part (each seed's subjects pooled as the within-cycle estimate pools them), the
    seeds rejecting at p < 0.05, and every seed's c·K̂ (``--within-seeds``)."""
    from histact.evaluation.k_fit import ratio_p

    sums = subject_sums(records, ("N_r", "N_emg", "N_so", "xx"))
    table: dict[tuple[str, str], list[tuple[float, ...]]] = {}
    for (trial, group, _), per in sorted(sums.items()):
        n, n_emg, n_so, d = np.array(list(per.values())).T
        row = (n.sum() / d.sum(), n_emg.sum() / d.sum(), n_so.sum() / d.sum(), ratio_p(n, d))
        table.setdefault((trial, group), []).append(row)
    print(
        "trial group seeds | mean c*K^ (SE over seeds) = EMG part + SO part | seeds with "
        "p < 0.05 | c*K^ per seed"
    )
    for (trial, group), rows in sorted(table.items()):
        a = np.array(rows)
        se = a[:, 0].std(ddof=1) / np.sqrt(len(a)) if len(a) > 1 else float("nan")
        print(
            f"{trial} {group} {len(a)} | {a[:, 0].mean():+.1f} ({se:.1f}) = "
            f"{a[:, 1].mean():+.1f} + {a[:, 2].mean():+.1f} | {int((a[:, 3] < 0.05).sum())} | "
            + " ".join(f"{k:.0f}" for k in a[:, 0])
        )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--subjects", type=int, default=2)
    parser.add_argument("--trial", default="squat_01")
    parser.add_argument("--stride", type=int, default=4)
    parser.add_argument("--k", type=float, default=0.0, help="truth K_hist (0: plain)")
    parser.add_argument("--within", action="store_true", help="split the within-cycle estimate")
    parser.add_argument(
        "--scale", action="store_true", help="what the within-cycle c·K̂ estimates (--k > 0)"
    )
    parser.add_argument("--cycles", type=int, default=None, help="cycles per movement trial")
    parser.add_argument("--trials", nargs="+", default=None, help="instead of --trial")
    parser.add_argument(
        "--scale-seeds", type=int, nargs="+", default=None, help="--scale: seeds pooled"
    )
    parser.add_argument(
        "--fiber-kinematics",
        choices=("rigid_tendon", "elastic_tendon"),
        default="rigid_tendon",
        help="the estimator's work model ([so] fiber_kinematics)",
    )
    parser.add_argument(
        "--so-cost",
        choices=("uniform", "volume", "stress"),
        default=hi.SO_OPTIONS["cost"],
        help="the estimator's sharing criterion ([so] cost; the truth's is squared stress)",
    )
    parser.add_argument(
        "--passive",
        choices=("exclude", "include"),
        default=hi.SO_OPTIONS["passive"],
        help="passive fibre force in static optimization's balance ([so] passive; the truth "
        "includes it)",
    )
    parser.add_argument(
        "--design",
        choices=("leave-one-out", "unbounded"),
        default=hi.FIT_DESIGN,
        help="the comparison design the K units come from (the truth has no EMG bounds)",
    )
    parser.add_argument(
        "--ingredients",
        action="store_true",
        help="--scale: lambda of x rebuilt with the truth's force, activation or work",
    )
    parser.add_argument(
        "--emg-forward",
        action="store_true",
        help="--ingredients: x from the model's compliant unit driven by the EMG (slow)",
    )
    parser.add_argument(
        "--within-seeds",
        type=int,
        nargs="+",
        default=None,
        help="--within: the split pooled over these seeds (module docstring)",
    )
    parser.add_argument(
        "--truth-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a synthetic-subject setting of the truth (e.g. crosstalk=0)",
    )
    parser.add_argument(
        "--subject-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a field of every drawn subject (sway_amplitude_m=0, mvic_share=1)",
    )
    args = parser.parse_args(argv)
    if args.within_seeds and not args.within:
        parser.error("--within-seeds needs --within")
    try:
        truth_set, subject_set = hi.truth_overrides(args.truth_set, args.subject_set)
    except ValueError as error:
        parser.error(str(error))
    if args.ingredients and not args.scale:
        parser.error("--ingredients needs --scale")
    if args.emg_forward and not args.ingredients:
        parser.error("--emg-forward needs --ingredients")
    if args.scale and args.k <= 0:
        parser.error("--scale needs a history truth (--k > 0)")
    if args.cycles is not None and args.cycles < 2:
        parser.error("--cycles needs at least 2 cycles")
    job = {
        "k": args.k,
        "c": 1.0,
        "seed": args.seed,
        "subjects": args.subjects,
        "trials": args.trials or [args.trial],
        "cycles": args.cycles,
        "stride": args.stride,
        "designs": [args.design],
        "fiber_kinematics": args.fiber_kinematics,
        "so_cost": args.so_cost,
        "passive": args.passive,
        "truth_settings": truth_set,
        "subject_settings": subject_set,
    }
    if args.within_seeds:
        records = []
        for seed in args.within_seeds:
            for index in range(1, args.subjects + 1):
                collected = []
                hi.evaluate_subject_from_truth(index, job | {"seed": seed}, collect=collected)
                for data, trial, _, evaluation in collected:
                    time = trial.point_time[:: args.stride]
                    cycles = evaluation.record["windows"]["cycles_s"]
                    terms = within_terms(data, trial, evaluation, time, cycles, args.stride)
                    records += [t | {"seed": seed} for t in terms]
        print_within_seeds(records)
        return 0
    if args.scale:
        forward_emd = hi._settings(job).emd_ms / 1000.0 if args.emg_forward else None
        records, ingredients = [], []
        solutions = capture_solutions() if args.ingredients else []
        for seed in args.scale_seeds or [args.seed]:
            for index in range(1, args.subjects + 1):
                collected = []
                solutions.clear()
                hi.evaluate_subject_from_truth(index, job | {"seed": seed}, collect=collected)
                for n, (data, trial, _, evaluation) in enumerate(collected):
                    time = trial.point_time[:: args.stride]
                    cycles = evaluation.record["windows"]["cycles_s"]
                    terms = scale_terms(data, trial, evaluation, time, cycles, args.stride, args.k)
                    records += [t | {"seed": seed} for t in terms]
                    if args.ingredients:
                        ingredients += [
                            t | {"seed": seed}
                            for t in ingredient_terms(
                                data, trial, evaluation, solutions[n], time, cycles,
                                args.stride, args.k, forward_emd,
                            )
                        ]  # fmt: skip
        print_scale(records)
        print_seed_rates(records, args.k)
        if args.ingredients:
            print_ingredients(ingredients)
        return 0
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
                a_true = cycle_truth(trial, u, j, time, cycles, args.stride)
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
