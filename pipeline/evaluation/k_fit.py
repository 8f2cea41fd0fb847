"""K_hist identified from EMG: RMSE(EMG − A_mod(K)) over a K grid, K̂, bootstrap CI, regression.

Kosterina et al. (2013, seed 001) took K_hist = 10 m⁻¹ from Herzog et al.'s cat soleus ("the
value K_hist = 10 m⁻¹ was assumed to be appropriate for all muscles"). Here it is estimated.
With Eqs. (4), (5) and (7), ``A_mod(K) = clip(A − c·K·x, 0, 1)`` with the regressor
``x = W·A/(F_lv·cos α)`` (:func:`histact.evaluation.evaluate.history_regressor`; W does not
depend on K), so **only the product c·K is identifiable from activations**: every K reported
here is c·K (c = 1 reads it as K_hist).

* Curves (:func:`sse_curves`): for every unit (one compared muscle over one cycle of one
  trial, :class:`histact.evaluation.evaluate.KUnit`) the sum of squared errors
  ``SSE_u(K) = Σ (e − A_mod(K))²`` on :data:`K_GRID` (0 and log-spaced up to 300 m⁻¹). A
  group's RMSE(K) is ``sqrt(Σ_u SSE_u / Σ_u n_u)`` (per muscle, both sides; and pooled over
  the muscles of a movement).
* K̂ (:func:`minimiser`): the grid minimiser refined by a parabola through it and its two
  neighbours in log K (0 when the minimum is at K = 0); ``at_grid_end`` marks a K̂ on the
  largest K of the grid, where the minimum lies beyond the grid and K is not identified.
* CI (:func:`fit_groups`): a two-stage bootstrap, subjects resampled with replacement and,
  within each drawn subject, its units (cycles, trials, sides) resampled with replacement;
  K̂ of every resample; the percentile 95 % interval. A CI whose lower end is 0 contains 0.
* Regression: least squares of the residual ``r = e − A`` on ``x`` with a free intercept per
  unit (each unit's mean removed from r and x): ``c·K = −Σ x̃·r̃ / Σ x̃²`` (unconstrained, so
  it can be negative where the data prefer the opposite sign).
* Within-cycle estimate (:func:`within_cycle_fit`), the one whose null is not broken by an
  estimator error that is a function of the movement's state. Static optimization's own error
  against the true activation, ``ε(posture, velocity, moments)``, repeats in every cycle of a
  repeated movement; with the paper's cumulative work window, W (so x) keeps changing from
  cycle to cycle. So, for every *cycle set* (one subject, trial, side and muscle; its units
  are the cycles), each cycle's ``r = e − A`` and ``x`` are resampled onto a common phase grid
  of :data:`PHASE_POINTS` points (linear in time from the cycle's onset to its end), the
  across-cycle mean at each phase is removed, ``r̃_k(φ) = r_k(φ) − mean_k r_k(φ)`` (the same
  for x̃), and ``c·K̂_s = −Σ r̃·x̃ / Σ x̃²`` over the subject's sets (sides and trials pooled).
  A periodic ε (and any periodic part of the EMG's error) drops out of r̃; what is left is
  ``r̃ ≈ −c·K·x̃ + noise``. Over the subjects: ``c·K̂ = Σ_s N_s / Σ_s D_s`` with
  ``N_s = −Σ r̃·x̃`` and ``D_s = Σ x̃²`` (the subjects' c·K̂_s = N_s/D_s weighted by D_s), a
  jackknife 95 % CI over subjects with Student's t (:func:`ratio_ci`) and the t test it
  inverts (:func:`ratio_p`; one test and its interval, so "CI ∋ 0" and "p ≥ 0.05" never
  disagree), and beside them the one-sample Wilcoxon signed-rank and t-test of the N_s
  against 0 (SciPy; N_s has the sign of c·K̂_s), and the smallest c·K the test finds with
  80 % power at the subjects' spread (:func:`ratio_detectable`, ``k_within_detectable``);
  :func:`within_stats_rows` makes them ``stats.csv`` rows (design ``<design>+within-cycle``,
  Holm over a movement's muscles).

  What it needs: at least :data:`MIN_CYCLES` cycles per set of like length (a cycle more
  than :data:`CYCLE_LENGTH_TOLERANCE` from its set's median length is left out and counted in
  ``note``: a pause or fidget taken for a cycle cannot be phase-matched), and a work window
  under which x varies across cycles (under ``work_window = active`` with a reset in every cycle of
  identical cycles x̃ = 0 and there is no estimate: NaN with the reason in ``note``). What it
  cannot see: a history effect identical in every cycle (it is removed with ε), and an
  estimator error that changes from cycle to cycle the way W does (a drift, fatigue, a
  movement that grows or shrinks over the cycles). Identification rests on the cycle-to-cycle
  change of W only (with three identical cycles of net work ΔW each, x̃ = (k − 2)·ΔW·A/(F_lv·
  cos α)), so it has less data than the pooled fit. The clip of A_mod to [0, 1] is ignored
  (linear in K). With few cycles (a median under :data:`WITHIN_FEW_CYCLES` like cycles a
  set) x̃ is mostly the cycles' activation changes, and any activation error that changes
  with them (the markers' noise through IK and ID, an MVIC gain with changing loads) reads as
  history: the note then gives the false positives found on synthetic cohorts
  (:data:`FEW_CYCLES_NOTE`).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from histact.evaluation.evaluate import KUnit

PathLike = str | os.PathLike[str]

#: The K grid (1/m): 0 and 61 log-spaced values from 0.1 to 300.
K_GRID = np.concatenate(([0.0], np.logspace(-1.0, np.log10(300.0), 61)))
BOOTSTRAP_SAMPLES = 2000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 10
POOLED = "pooled"
#: Phase points of the within-cycle estimate's common grid (cycle onset to end).
PHASE_POINTS = 101
#: Cycles a cycle set needs for the within-cycle estimate.
MIN_CYCLES = 2
#: Below this share of Σ x² left after removing the phase mean, x does not vary across cycles.
VARIATION_FLOOR = 1e-6
#: A cycle whose frame count differs from its set's median by more than this share is not a
#: repetition of the same movement (a pause or a fidget taken for a cycle, a trial cut short):
#: the within-cycle estimate leaves it out, as phase matching needs like cycles.
CYCLE_LENGTH_TOLERANCE = 0.25
#: Below this median of like cycles per set, the within-cycle test's note says what its false
#: positives were on synthetic cohorts (validation/README.md, runs under the volume cost: 3
#: cycles, 3.3-13.3 % of group-seeds rejecting under no effect; 10 cycles, 0-8.3 %).
WITHIN_FEW_CYCLES = 10
FEW_CYCLES_NOTE = (
    "{cycles:g} cycles a set: with 3, this test's false positives on synthetic cohorts were "
    "3-13 % (5 % expected), with 10, 0-8 %"
)
#: The power at which :func:`ratio_detectable` states the smallest detectable c·K.
DETECTION_POWER = 0.80
#: Appended to the design's name in the ``stats.csv`` rows of the within-cycle test.
WITHIN_SUFFIX = "+within-cycle"
WITHIN_COLUMNS = (
    "k_within",
    "k_within_ci_low",
    "k_within_ci_high",
    "p_within",
    "p_within_wilcoxon",
    "p_within_ttest",
    "within_subjects",
    "within_sets",
    "k_within_detectable",
    "within_note",
)
K_FIT_COLUMNS = (
    "movement",
    "muscle",
    "k_hat",
    "ci_low",
    "ci_high",
    "k_regression",
    "n",
    "n_subjects",
    "frames",
    "rmse_at_0",
    "rmse_at_k_hat",
    "at_grid_end",
    *WITHIN_COLUMNS,
)
WITHIN_NOTE = (
    "Within-cycle c*K: each cycle's EMG - A and x on a common phase grid minus their mean over "
    "the cycles of the same subject, trial and side (a static-optimization error that repeats "
    "in every cycle drops out); c*K = sum_s N_s / sum_s D_s with N_s = -sum(r*x), D_s = "
    "sum(x*x) per subject; its 95% CI the subjects' jackknife with Student's t, p_within the "
    "t test that CI inverts (CI contains 0 exactly when p_within >= 0.05); beside it the "
    "Wilcoxon and t tests of the N_s over subjects against 0. k_within_detectable is the "
    "smallest c*K this test finds with 80% power at the subjects' spread ((t_0.975 + t_0.80)"
    "*SE, m - 1 degrees of freedom): an effect below it is not shown absent by p >= 0.05. It "
    "is in the estimate's units: on synthetic subjects the truth's c*K needed for 80% power "
    "was 1.2-3 times it for most muscles (TibAnt, whose estimate reads high: 0.5-1.7). It "
    "needs >= 2 cycles "
    "and an x that changes from cycle to cycle (the cumulative "
    "work window); it cannot see a history effect that is the same in every cycle. In "
    "stats.csv its rows (design '<design>+within-cycle') hold c*K (1/m) in mean_diff."
)
IDENTIFIABILITY = (
    "Only c*K_hist is identifiable from activations (A_mod = A - c*K_hist*W*A/(F_lv*cos "
    "alpha)): every K here is c*K_hist, read as K_hist only under the paper's c = 1."
)
NORMALIZATION_NOTE = (
    "K is read on the normalized EMG's scale: where a muscle's MVIC reached less than full "
    "activation, its normalized EMG reads high, and K reads high with it (the residual EMG - "
    "A carries the excess). On synthetic subjects whose MVICs reached 80-100 "
    "% of full activation, the within-cycle K of MedGas and TibAnt read 1.25-1.27 times what "
    "full MVICs gave (truth 30 1/m, 10 cycles, 10 seeds of 7 subjects; RecFem unchanged). "
    "With 3 cycles it raised "
    "MedGas by 15 and TibAnt by 27 1/m where there was no effect, as the cycles' loads "
    "differed (postural sway) (validation/README.md)."
)
#: The fibres whose work W is, by static optimization's ``fiber_kinematics``.
WORK_FIBRES = {
    "rigid_tendon": "rigid-tendon fibres, as in the reference study",
    "elastic_tendon": (
        "the fibres behind tendons stretched by that force ([so] fiber_kinematics = "
        '"elastic_tendon": each tendon\'s own force-length curve)'
    ),
}


def work_model_note(fiber_kinematics: str, cost: str) -> str:
    """What W, and so K, is under static optimization's ``fiber_kinematics``
    (:data:`WORK_FIBRES`) and sharing ``cost`` ([so] cost), with what the synthetic truths
    showed of it."""
    return (
        "W (so x = W*A/(F_lv*cos alpha), and every K here) is built from static "
        f"optimization's force and activation under its '{cost}' cost ([so] cost) and its "
        f"{WORK_FIBRES[fiber_kinematics]}: K is "
        "the c*K_hist of that estimate, not necessarily the muscle's. On synthetic subjects "
        "the within-cycle K read from about 0 to 3 times the truth's c*K_hist, by muscle, "
        "protocol and size of the effect, because static optimization shares the force "
        "between synergists otherwise than the truth (its cost, the EMG bounds on the other "
        "muscles, the passive force); the cost alone moved the median rectus femoris K of "
        "the same data (truth 30 1/m) from 9.7 (uniform, OpenSim's) to 21.4 (volume) and "
        "29.9 (stress, the truth's). With the truth's force and activation it read "
        "0.95-1.08 times, with the truth's sharing rule 0.97-1.53 times, and the choice of "
        "fibres changed it by at most 16 % (validation/README.md)."
    )


def sse_curve(unit: KUnit, grid=K_GRID) -> np.ndarray:
    """``Σ (e − clip(A − K·x, 0, 1))²`` of one unit for every K of ``grid``."""
    grid = np.asarray(grid, dtype=float)
    a_mod = np.clip(unit.activation[None, :] - grid[:, None] * unit.x[None, :], 0.0, 1.0)
    return np.sum((unit.emg[None, :] - a_mod) ** 2, axis=1)


def sse_curves(units: Sequence[KUnit], grid=K_GRID) -> np.ndarray:
    """Units × grid SSE curves."""
    return np.array([sse_curve(u, grid) for u in units]).reshape(len(units), len(grid))


def minimiser(grid, values) -> np.ndarray:
    """K minimising each row of ``values`` (rows × grid, or 1-D): the grid minimiser, refined
    by the vertex of the parabola through it and its neighbours in log K when it is interior
    and K > 0 (clamped to the neighbours)."""
    grid = np.asarray(grid, dtype=float)
    values = np.atleast_2d(np.asarray(values, dtype=float))
    best = np.argmin(values, axis=1)
    k = grid[best].copy()
    inner = (best > 0) & (best < grid.size - 1) & (grid[np.maximum(best - 1, 0)] > 0)
    rows = np.flatnonzero(inner)
    if rows.size:
        i = best[rows]
        x0, x1, x2 = (np.log(grid[i + s]) for s in (-1, 0, 1))
        y0, y1, y2 = (values[rows, i + s] for s in (-1, 0, 1))
        denominator = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denominator
        b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / denominator
        with np.errstate(divide="ignore", invalid="ignore"):
            vertex = np.where(a > 0, -b / (2 * a), x1)
        k[rows] = np.exp(np.clip(vertex, x0, x2))
    return k


def regression_k(units: Sequence[KUnit]) -> float:
    """c·K by least squares of ``e − A`` on ``−x`` with a free intercept per unit."""
    numerator = denominator = 0.0
    for unit in units:
        r = unit.emg - unit.activation
        x = unit.x - unit.x.mean()
        numerator += float(np.dot(x, r - r.mean()))
        denominator += float(np.dot(x, x))
    return -numerator / denominator if denominator > 0 else math.nan


def phase_resample(values, points: int = PHASE_POINTS) -> np.ndarray:
    """``values`` of one cycle on ``points`` phases from its onset (0) to its end (1), linear
    in time (the cycle's frames are equally spaced)."""
    values = np.asarray(values, dtype=float)
    if values.size == 1:
        return np.full(points, values[0])
    return np.interp(np.linspace(0.0, 1.0, points), np.linspace(0.0, 1.0, values.size), values)


def cycle_sets(units: Sequence[KUnit]) -> dict[tuple[str, str, str, str], list[KUnit]]:
    """The units grouped by subject, trial, side and muscle (a *cycle set*), each set's units
    in cycle order."""
    sets: dict[tuple[str, str, str, str], list[KUnit]] = {}
    for unit in units:
        sets.setdefault((unit.subject, unit.trial, unit.side, unit.muscle), []).append(unit)
    return {key: sorted(members, key=lambda u: u.cycle) for key, members in sets.items()}


def like_cycles(cycles: Sequence[KUnit]) -> list[KUnit]:
    """The cycles of one set whose frame count is within :data:`CYCLE_LENGTH_TOLERANCE` of
    the set's median (the frames are equally spaced, so this is their duration)."""
    if not cycles:
        return []
    lengths = np.array([u.emg.size for u in cycles], dtype=float)
    median = float(np.median(lengths))
    keep = np.abs(lengths / median - 1.0) <= CYCLE_LENGTH_TOLERANCE + 1e-12
    return [u for u, k in zip(cycles, keep, strict=True) if k]


def within_cycle_terms(
    cycles: Sequence[KUnit], points: int = PHASE_POINTS
) -> tuple[float, float, float]:
    """``(Σ r̃·x̃, Σ x̃², Σ x²)`` of one cycle set on the phase grid (module docstring):
    ``r = e − A`` and ``x`` of every cycle resampled, their across-cycle phase means removed."""
    r = np.array([phase_resample(u.emg - u.activation, points) for u in cycles])
    x = np.array([phase_resample(u.x, points) for u in cycles])
    r_tilde = r - r.mean(axis=0)
    x_tilde = x - x.mean(axis=0)
    return float(np.sum(r_tilde * x_tilde)), float(np.sum(x_tilde**2)), float(np.sum(x**2))


@dataclass(frozen=True, eq=False)
class WithinFit:
    """The within-cycle c·K of one group over its subjects (module docstring); NaN with the
    reason in ``note`` where it cannot be estimated."""

    k_within: float  # Σ_s N_s / Σ_s D_s over the subjects (1/m)
    k_within_ci_low: float
    k_within_ci_high: float
    p_within: float  # jackknife t test of c·K = 0, two-sided: the CI's own (ratio_p)
    p_within_wilcoxon: float  # one-sample Wilcoxon signed-rank of the N_s against 0
    p_within_ttest: float  # one-sample t-test of the N_s against 0, two-sided
    within_subjects: int  # subjects with an estimate
    within_sets: int  # cycle sets with at least MIN_CYCLES cycles
    k_within_detectable: float  # smallest c·K found at DETECTION_POWER (ratio_detectable)
    within_note: str
    subject_n: dict[str, float]  # N_s = −Σ r̃·x̃ per subject
    subject_d: dict[str, float]  # D_s = Σ x̃² per subject

    @property
    def subject_k(self) -> dict[str, float]:
        """c·K̂_s = N_s / D_s per subject."""
        return {s: n / self.subject_d[s] for s, n in self.subject_n.items()}

    def as_dict(self) -> dict:
        return {c: getattr(self, c) for c in WITHIN_COLUMNS}


def _ratio_jackknife(numerators, denominators) -> tuple[float, float, int]:
    """``(Σ N / Σ D, its jackknife SE, m)`` over the m subjects: SE² = (m − 1)/m ·
    Σ_i (θ₍ᵢ₎ − θ̄)² over the leave-one-subject-out estimates θ₍ᵢ₎ (Tukey's jackknife, Efron &
    Tibshirani 1993, §11.2)."""
    n, d = np.asarray(numerators, dtype=float), np.asarray(denominators, dtype=float)
    m = n.size
    if m < 2:
        return math.nan, math.nan, m
    left_out = (n.sum() - n) / (d.sum() - d)
    se = math.sqrt((m - 1) / m * float(np.sum((left_out - left_out.mean()) ** 2)))
    return float(n.sum() / d.sum()), se, m


def ratio_ci(numerators, denominators, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Jackknife interval of ``Σ N / Σ D`` over the subjects (pairs of N and D): the estimate
    ± t(m − 1)·SE (:func:`_ratio_jackknife`), t Student's quantile with m − 1 degrees of
    freedom. NaN for fewer than 2 subjects.

    Not a percentile bootstrap: on the synthetic cohorts of 7 subjects (validation run 3, 20
    seeds each of c·K = 0, 10 and 30, 9 groups: 540 intervals; `validation/README.md`) the
    percentile interval of the subjects resampled held the truth in 79 %, this one in 92 %
    (1.4 times as wide): a resample of 7 subjects holds 4.6 different ones on average, so the
    resampled ratios spread less than the estimate varies from cohort to cohort, and the t
    quantile widens the interval for the few subjects."""
    from scipy import stats

    estimate, se, m = _ratio_jackknife(numerators, denominators)
    if m < 2:
        return math.nan, math.nan
    half = float(stats.t.ppf(0.5 + confidence / 2, m - 1)) * se
    return estimate - half, estimate + half


def ratio_p(numerators, denominators) -> float:
    """Two-sided p of ``Σ N / Σ D = 0`` by the jackknife t statistic ``estimate / SE`` with
    m − 1 degrees of freedom: the test :func:`ratio_ci` inverts, so the interval at confidence
    1 − α contains 0 exactly when p ≥ α. NaN for fewer than 2 subjects; 1 or 0 when SE = 0
    (the estimate 0 or not)."""
    from scipy import stats

    estimate, se, m = _ratio_jackknife(numerators, denominators)
    if m < 2:
        return math.nan
    if se == 0.0:
        return 1.0 if estimate == 0.0 else 0.0
    return float(2.0 * stats.t.sf(abs(estimate) / se, m - 1))


def ratio_detectable(
    numerators, denominators, confidence: float = CONFIDENCE, power: float = DETECTION_POWER
) -> float:
    """The smallest c·K that the test of :func:`ratio_p` at level 1 − ``confidence`` finds
    with probability ``power``, at this group's spread: ``(t₁ + t₂)·SE`` with t₁ the
    two-sided critical quantile and t₂ the ``power`` quantile of Student's t (m − 1 degrees of
    freedom) and SE the jackknife's (:func:`_ratio_jackknife`); the usual minimum detectable
    effect of a t test, with the SE of the data at hand standing in for the SE under the
    effect. In the units of the estimate (c·K of static optimization's x, λ·c·K of the
    muscle's): on the synthetic cohorts (validation/README.md, runs 7 and 9, plain seeds) the
    truth's c·K found at 80 % power was 1.2–3.0 times the cohorts' median of this figure for
    MedGas, RecFem and the pooled groups (λ < 1 and a negative plain offset); for TibAnt
    (λ ≈ 1.7) 1.7 times with 10 cycles, 0.5–0.6 times with 3. NaN for fewer than 2
    subjects."""
    from scipy import stats

    _, se, m = _ratio_jackknife(numerators, denominators)
    if m < 2:
        return math.nan
    t1 = float(stats.t.ppf(0.5 + confidence / 2, m - 1))
    return (t1 + float(stats.t.ppf(power, m - 1))) * se


def within_cycle_fit(
    units: Sequence[KUnit], *, points: int = PHASE_POINTS, confidence: float = CONFIDENCE
) -> WithinFit:
    """Phase-matched within-subject cycle differencing of one group of units (module
    docstring). Per subject ``N_s = −Σ r̃·x̃`` and ``D_s = Σ x̃²`` over its cycle sets (so
    ``c·K̂_s = N_s / D_s``); the group's ``c·K̂ = Σ N_s / Σ D_s`` (the subjects' estimates
    weighted by their cross-cycle variation of x, which on the synthetic cohorts gave 1.0–2.6
    times smaller seed-to-seed spread than their plain mean in the heel raise, about the same
    in the squats), its jackknife CI over subjects (:func:`ratio_ci`) and the test that CI
    inverts (:func:`ratio_p`, ``p_within``: the CI contains 0 exactly when p ≥ 1 −
    ``confidence``), and the one-sample Wilcoxon and t-test of the N_s against 0 (under K = 0
    each N_s is centred on 0) beside it."""
    from histact.evaluation.statistics import ttest_p, wilcoxon_p

    sums: dict[str, list[float]] = {}
    used = unlike = 0
    counts = []
    for (subject, *_), cycles in cycle_sets(units).items():
        like = like_cycles(cycles)
        unlike += len(cycles) - len(like)
        cycles = like
        if len(cycles) < MIN_CYCLES:
            continue
        used += 1
        counts.append(len(cycles))
        terms = within_cycle_terms(cycles, points)
        total = sums.setdefault(subject, [0.0, 0.0, 0.0])
        for i, value in enumerate(terms):
            total[i] += value
    kept = {s: t for s, t in sums.items() if t[2] > 0 and t[1] > VARIATION_FLOOR * t[2]}
    note = ""
    if not used:
        note = f"fewer than {MIN_CYCLES} cycles in every trial and side: no within-cycle estimate"
    elif not kept:
        note = (
            "x = W*A/(F_lv*cos alpha) is the same in every cycle (a work window that resets in "
            "every cycle?): no within-cycle estimate"
        )
    elif len(kept) < 2:
        note = "one subject: no test over subjects"
    elif float(np.median(counts)) < WITHIN_FEW_CYCLES:
        note = FEW_CYCLES_NOTE.format(cycles=float(np.median(counts)))
    if unlike:
        left_out = (
            f"{unlike} cycle(s) left out: their length differs from their set's median by more "
            f"than {CYCLE_LENGTH_TOLERANCE:.0%}"
        )
        note = f"{note}; {left_out}" if note else left_out
    n = np.array([-t[0] for t in kept.values()])
    d = np.array([t[1] for t in kept.values()])
    low, high = ratio_ci(n, d, confidence)
    return WithinFit(
        k_within=float(n.sum() / d.sum()) if n.size else math.nan,
        k_within_ci_low=low,
        k_within_ci_high=high,
        p_within=ratio_p(n, d),
        p_within_wilcoxon=wilcoxon_p(n),
        p_within_ttest=ttest_p(n, np.zeros_like(n)),
        within_subjects=int(n.size),
        within_sets=used,
        k_within_detectable=ratio_detectable(n, d, confidence),
        within_note=note,
        subject_n=dict(zip(kept, n.tolist(), strict=True)),
        subject_d=dict(zip(kept, d.tolist(), strict=True)),
    )


@dataclass(frozen=True, eq=False)
class KFit:
    """One group (a movement's muscle, or ``pooled``): the fit and its curves."""

    movement: str
    muscle: str
    k_hat: float
    ci_low: float
    ci_high: float
    k_regression: float
    n: int
    n_subjects: int
    frames: int
    grid: np.ndarray
    rmse: np.ndarray  # RMSE(K) of the group on the grid
    rmse_band: np.ndarray  # 2 × grid: bootstrap percentile band of RMSE(K) − RMSE(0)
    within: WithinFit | None = None  # the within-cycle estimate of the same units

    @property
    def rmse_at_0(self) -> float:
        return float(self.rmse[0])

    @property
    def at_grid_end(self) -> bool:
        """K̂ on the grid's largest K: the minimum lies beyond it (not identified)."""
        return bool(self.k_hat >= self.grid[-1])

    @property
    def rmse_at_k_hat(self) -> float:
        return float(np.interp(self.k_hat, self.grid, self.rmse))

    def as_dict(self) -> dict:
        record = {c: getattr(self, c) for c in K_FIT_COLUMNS if c not in WITHIN_COLUMNS}
        within = self.within.as_dict() if self.within is not None else {}
        return record | {c: within.get(c, math.nan) for c in WITHIN_COLUMNS}


def _bootstrap_weights(subjects: np.ndarray, samples: int, rng) -> np.ndarray:
    """Samples × units multiplicities of the two-stage (subjects, then their units) bootstrap."""
    names, index = np.unique(subjects, return_inverse=True)
    weights = np.zeros((samples, subjects.size))
    drawn = rng.integers(0, names.size, size=(samples, names.size))
    times = np.stack([np.count_nonzero(drawn == s, axis=1) for s in range(names.size)], axis=1)
    for s in range(names.size):
        units = np.flatnonzero(index == s)
        # drawn c times, each time its n units drawn again: together c·n draws of its units,
        # a multinomial of c·n over n equal chances (one call for every resample)
        weights[:, units] = rng.multinomial(
            times[:, s] * units.size, np.full(units.size, 1.0 / units.size)
        )
    return weights


def fit_group(
    units: Sequence[KUnit],
    movement: str,
    muscle: str,
    grid=K_GRID,
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
    curves: np.ndarray | None = None,
) -> KFit:
    """K̂, its bootstrap CI and the regression estimate for one group of units."""
    grid = np.asarray(grid, dtype=float)
    curves = sse_curves(units, grid) if curves is None else curves
    frames = np.array([u.x.size for u in units], dtype=float)
    total = curves.sum(axis=0)
    k_hat = float(minimiser(grid, total)[0])
    subjects = np.array([u.subject for u in units])
    rng = np.random.default_rng(seed)
    weights = _bootstrap_weights(subjects, samples, rng)
    resampled = weights @ curves
    counts = weights @ frames
    k_boot = minimiser(grid, resampled)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(k_boot, [tail, 100 - tail])
    rmse_boot = np.sqrt(resampled / counts[:, None])
    # The band of RMSE(K) − RMSE(0), paired within each resample: the shape of the curve,
    # not the spread of its level across subjects.
    band = np.percentile(rmse_boot - rmse_boot[:, :1], [tail, 100 - tail], axis=0)
    return KFit(
        movement=movement,
        muscle=muscle,
        k_hat=k_hat,
        ci_low=float(low),
        ci_high=float(high),
        k_regression=regression_k(units),
        n=len(units),
        n_subjects=int(np.unique(subjects).size),
        frames=int(frames.sum()),
        grid=grid,
        rmse=np.sqrt(total / frames.sum()),
        rmse_band=band,
        within=within_cycle_fit(units, confidence=confidence),
    )


def units_digest(units: Sequence[KUnit]) -> str:
    """A content key of K units: every label and every number exactly (a rerun whose units
    are the same, as after a change of the plug-in's K_hist only, has the same key)."""
    import hashlib

    digest = hashlib.sha256()
    for unit in units:
        labels = (unit.subject, unit.trial, unit.movement, unit.paper, unit.side, unit.muscle)
        digest.update(repr((labels, unit.cycle, unit.aligned)).encode())
        for values in (unit.emg, unit.activation, unit.x):
            array = np.ascontiguousarray(values, dtype=float)
            digest.update(repr(array.shape).encode())
            digest.update(array.tobytes())
    return digest.hexdigest()


def _fit_record(fit: KFit) -> dict:
    """A :class:`KFit` as JSON-able values (floats written exactly: JSON's repr)."""
    within = None
    if fit.within is not None:
        within = {name: getattr(fit.within, name) for name in WithinFit.__dataclass_fields__}
    return {
        "movement": fit.movement, "muscle": fit.muscle, "k_hat": fit.k_hat,
        "ci_low": fit.ci_low, "ci_high": fit.ci_high, "k_regression": fit.k_regression,
        "n": fit.n, "n_subjects": fit.n_subjects, "frames": fit.frames,
        "grid": fit.grid.tolist(), "rmse": fit.rmse.tolist(),
        "rmse_band": fit.rmse_band.tolist(), "within": within,
    }  # fmt: skip


def _fit_from_record(record: Mapping) -> KFit:
    values = dict(record)
    for name in ("grid", "rmse", "rmse_band"):
        values[name] = np.asarray(values[name], dtype=float)
    within = values.pop("within")
    return KFit(**values, within=None if within is None else WithinFit(**within))


def fit_groups_remembered(
    units: Sequence[KUnit],
    memo: os.PathLike | str,
    *,
    samples: int = BOOTSTRAP_SAMPLES,
) -> list[KFit]:
    """:func:`fit_groups` of ``units``, read from the file ``memo`` where it holds the fit of
    the same units, bootstrap and code (:func:`units_digest`, the grid, ``samples``, this
    module's source and histact's version), else computed and written there (a study's
    rerun after a change of K_hist only, whose units are the same, fits nothing: the same
    numbers, to the bit, as fitting them again)."""
    import hashlib
    import json
    from pathlib import Path

    from histact import __version__
    from histact.io.atomic import atomic_write

    units = list(units)
    source = Path(__file__).read_bytes()
    key = hashlib.sha256(
        repr((units_digest(units), K_GRID.tolist(), samples, CONFIDENCE, BOOTSTRAP_SEED,
              __version__)).encode() + source
    ).hexdigest()  # fmt: skip
    memo = Path(memo)
    try:
        stored = json.loads(memo.read_text(encoding="utf-8"))
        if stored.get("key") == key:
            return [_fit_from_record(record) for record in stored["fits"]]
    except (OSError, ValueError, KeyError, TypeError):
        pass  # none, another fit's, or unreadable: fitted again
    fits = fit_groups(units, samples=samples)
    try:  # NumPy's scalars as Python's (np.int64 is no int to json)
        text = json.dumps(
            {"key": key, "fits": [_fit_record(f) for f in fits]},
            default=lambda value: value.item() if isinstance(value, np.generic) else str(value),
        )
    except (TypeError, ValueError):
        return fits  # not written: fitted again next time
    with contextlib.suppress(OSError):  # a memo only: a folder that cannot hold it is no error
        with atomic_write(memo, "w", encoding="utf-8") as handle:
            handle.write(text)
    return fits


def fit_groups(
    units: Iterable[KUnit],
    grid=K_GRID,
    *,
    samples: int = BOOTSTRAP_SAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> list[KFit]:
    """Per movement: each muscle (both sides) and the muscles pooled (``muscle = pooled``)."""
    units = list(units)
    grid = np.asarray(grid, dtype=float)
    curves = sse_curves(units, grid)
    return [
        fit_group(
            [units[i] for i in members],
            movement,
            muscle,
            grid,
            samples=samples,
            confidence=confidence,
            seed=seed,
            curves=curves[members],
        )
        for (movement, muscle), members in unit_groups(units).items()
    ]


def unit_groups(units: Sequence[KUnit]) -> dict[tuple[str, str], list[int]]:
    """Indices of the units of each group: per movement, each muscle (both sides), then the
    muscles pooled (``pooled``, where a movement has more than one)."""
    by_movement: dict[str, dict[str, list[int]]] = {}
    for i, unit in enumerate(units):
        by_movement.setdefault(unit.movement, {}).setdefault(unit.paper, []).append(i)
    groups: dict[tuple[str, str], list[int]] = {}
    for movement, muscles in by_movement.items():
        for muscle, members in muscles.items():
            groups[(movement, muscle)] = members
        if len(muscles) > 1:
            groups[(movement, POOLED)] = [i for members in muscles.values() for i in members]
    return groups


def within_cycle_groups(
    units: Iterable[KUnit], *, confidence: float = CONFIDENCE
) -> dict[tuple[str, str], WithinFit]:
    """The within-cycle estimate alone (no K grid) of every group of :func:`unit_groups`."""
    units = list(units)
    return {
        key: within_cycle_fit([units[i] for i in members], confidence=confidence)
        for key, members in unit_groups(units).items()
    }


def within_stats_rows(
    within: dict[tuple[str, str], WithinFit], design: str, *, pooled: bool = False
) -> list:
    """``stats.csv`` rows (:class:`histact.evaluation.statistics.StatsRow`) of the within-cycle
    test, one per movement and muscle (``pooled`` left out unless ``pooled``; its ``p_holm``
    is its own p, outside the family), design ``design`` +
    :data:`WITHIN_SUFFIX`: ``mean_diff``, ``ci_low`` and ``ci_high`` are the within-cycle c·K̂
    and its CI (1/m, > 0: the history direction), ``p_ttest`` the jackknife t test of
    c·K = 0 that the CI inverts (``p_within``), ``p_wilcoxon`` the one-sample Wilcoxon of the
    subjects' N_s against 0, ``p_holm`` Holm of ``p_ttest`` over the movement's muscles, no
    sign agreement (NaN). A group without any estimate has no row (``k_fit.csv`` says why;
    it also holds the t-test of the N_s, ``p_within_ttest``)."""
    from histact.evaluation.statistics import StatsRow, holm

    keys = [k for k in within if (k[1] != POOLED or pooled) and within[k].within_subjects]
    adjusted = {key: within[key].p_within for key in keys}
    for movement in dict.fromkeys(m for m, _ in keys):
        family = [key for key in keys if key[0] == movement and key[1] != POOLED]
        adjusted.update(zip(family, holm([within[k].p_within for k in family]), strict=True))
    return [
        StatsRow(
            movement=movement,
            muscle=muscle,
            design=design + WITHIN_SUFFIX,
            n_subjects=within[(movement, muscle)].within_subjects,
            mean_diff=within[(movement, muscle)].k_within,
            ci_low=within[(movement, muscle)].k_within_ci_low,
            ci_high=within[(movement, muscle)].k_within_ci_high,
            p_wilcoxon=within[(movement, muscle)].p_within_wilcoxon,
            p_ttest=within[(movement, muscle)].p_within,
            p_holm=adjusted[(movement, muscle)],
            sign_agreement=math.nan,
        )
        for movement, muscle in keys
    ]


def write_k_fit_csv(path: PathLike, fits: Sequence[KFit]) -> None:
    """``k_fit.csv`` (columns :data:`K_FIT_COLUMNS`; K in 1/m, each one c·K_hist)."""
    from histact.evaluation.report import _write_csv
    from histact.io.atomic import write_together

    records = [f.as_dict() for f in fits]
    write_together({path: lambda p: _write_csv(p, K_FIT_COLUMNS, records)})


#: Columns of ``k_sensitivity.csv`` (:func:`sensitivity_rows`).
K_SENSITIVITY_COLUMNS = (
    "movement",
    "muscle",
    "so_cost",
    "study_cost",
    "k_hat",
    "ci_low",
    "ci_high",
    "k_within",
    "k_within_ci_low",
    "k_within_ci_high",
    "p_within",
    "within_subjects",
    "k_within_ratio",
)
SENSITIVITY_NOTE = (
    "c*K fitted again with static optimization under other sharing criteria ([history] "
    "fit_costs; [so] cost: uniform w = 1, volume w = V/mean V, stress w = (C/F_max)^p), the "
    "design, EMG, windows and plug-in unchanged. Every K here is that of the solve's force and "
    "activation (W = sum F*v*dt, x = W*A/(F_lv*cos alpha)), so a K that changes with the "
    "criterion is the criterion's as much as the muscle's: k_within_ratio is each criterion's "
    "within-cycle c*K over the study's. On synthetic subjects whose truth shares by squared "
    "stress the median within-cycle K read 0.1-2.8 times the truth's across these three "
    "criteria (validation/README.md, runs 7, 10 and 11)."
)


def sensitivity_rows(fits_by_cost: Mapping[str, Sequence[KFit]], study_cost: str) -> list[dict]:
    """One row per group and cost (:data:`K_SENSITIVITY_COLUMNS`), the study's own cost
    first; ``k_within_ratio`` = the group's within-cycle c·K under that cost over the one
    under ``study_cost`` (NaN where either is missing or the latter is 0)."""
    base = {
        (f.movement, f.muscle): f.as_dict()["k_within"] for f in fits_by_cost.get(study_cost, ())
    }
    order = [study_cost, *(c for c in fits_by_cost if c != study_cost)]
    by_group: dict[tuple[str, str], list[tuple[str, KFit]]] = {}
    for cost in order:  # the groups in the fits' order, each group's costs in ``order``
        for fit in fits_by_cost.get(cost, ()):
            by_group.setdefault((fit.movement, fit.muscle), []).append((cost, fit))
    rows = []
    for group, entries in by_group.items():
        reference = base.get(group, math.nan)
        for cost, fit in entries:
            record = fit.as_dict()
            ratio = (
                record["k_within"] / reference
                if math.isfinite(reference) and reference != 0
                else math.nan
            )
            rows.append(
                {"movement": fit.movement, "muscle": fit.muscle, "so_cost": cost,
                 "study_cost": study_cost}
                | {c: record[c] for c in K_SENSITIVITY_COLUMNS[4:-1]}  # the fit's own columns
                | {"k_within_ratio": ratio}
            )  # fmt: skip
    return rows


def write_k_sensitivity_csv(path: PathLike, rows: Sequence[dict]) -> None:
    """``k_sensitivity.csv`` (columns :data:`K_SENSITIVITY_COLUMNS`)."""
    from histact.evaluation.report import _write_csv
    from histact.io.atomic import write_together

    write_together({path: lambda p: _write_csv(p, K_SENSITIVITY_COLUMNS, list(rows))})


def k_fit_figure(path: PathLike, fits: Sequence[KFit], truth: float | None = None) -> None:
    """RMSE(K) − RMSE(0) of each group with its bootstrap band, K̂ marked (PNG, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from histact.io.atomic import write_together

    movements = list(dict.fromkeys(f.movement for f in fits))
    figure, axes = plt.subplots(
        1, len(movements), figsize=(5.2 * len(movements), 4.0), squeeze=False
    )
    for axis, movement in zip(axes[0], movements, strict=True):
        for fit in (f for f in fits if f.movement == movement):
            base = fit.rmse[0]
            (line,) = axis.plot(
                fit.grid, fit.rmse - base, label=f"{fit.muscle} K̂ = {fit.k_hat:.3g}"
            )
            axis.fill_between(
                fit.grid,
                fit.rmse_band[0],
                fit.rmse_band[1],
                color=line.get_color(),
                alpha=0.2,
            )
            axis.axvline(fit.k_hat, color=line.get_color(), lw=0.8, ls=":")
        if truth is not None:
            axis.axvline(truth, color="k", lw=1.0, ls="--", label=f"truth {truth:g}")
        axis.set_xscale("symlog", linthresh=0.1)
        axis.set_xlim(0.0, float(max(f.grid[-1] for f in fits)))
        axis.set(
            xlabel="c·K (1/m)",
            ylabel="RMSE(EMG − A_mod(K)) − RMSE at K = 0",
            title=movement,
        )
        axis.legend(fontsize=7)
    figure.suptitle(
        "K_hist from EMG (only c·K is identifiable); bands: bootstrap 95 % of RMSE(K) − RMSE(0)"
    )
    figure.tight_layout()
    write_together({path: lambda p: figure.savefig(p, format="png", dpi=110)})
    plt.close(figure)
