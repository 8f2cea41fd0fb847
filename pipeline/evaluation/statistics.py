"""Subject-level statistics of RMSE(EMG − A) − RMSE(EMG − A_mod) (issue 13).

The unit of inference is the subject: the two sides (and the repetitions of a movement) of one
subject are not independent samples, so each subject's rows are averaged first
(:func:`subject_means`): per movement, muscle (the paper's name, both sides) and design,
``RMSE_A`` and ``RMSE_Amod`` averaged over the subject's rows, and their difference
``d = RMSE_A − RMSE_Amod`` (> 0: A_mod is closer to the EMG). Over the n subjects
(:func:`subject_statistics`):

* the mean difference and its bootstrap 95 % confidence interval (percentile method,
  :data:`BOOTSTRAP_SAMPLES` resamples of the subjects with replacement, seeded);
* the paired Wilcoxon signed-rank test (``scipy.stats.wilcoxon`` of d, two-sided; zero
  differences dropped, SciPy's default; exact for small n without ties) and the paired t-test
  (``scipy.stats.ttest_rel``, two-sided);
* Holm's step-down correction of the Wilcoxon p-values over the muscles of one movement and
  design (:func:`holm`), so "a muscle improved" is controlled at the family level;
* ``sign_agreement``, the mean over the rows of the diagnostic of
  :mod:`histact.evaluation.compare` (near 1: the outcome was fixed in advance).

Written by :func:`write_stats_csv` as ``stats.csv`` with the columns :data:`STATS_COLUMNS`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from histact.evaluation.compare import ComparisonRow

PathLike = str | os.PathLike[str]

STATS_COLUMNS = (
    "movement",
    "muscle",
    "design",
    "n_subjects",
    "mean_diff",
    "ci_low",
    "ci_high",
    "p_wilcoxon",
    "p_ttest",
    "p_holm",
    "sign_agreement",
)
#: Bootstrap resamples of the subjects for the confidence interval of the mean difference.
BOOTSTRAP_SAMPLES = 10_000
CONFIDENCE = 0.95
BOOTSTRAP_SEED = 20130759  # fixed: the same rows always give the same interval
#: Which RMSE pair is tested: the plain one, or the one against the delay-aligned EMG.
METRICS = ("rmse", "aligned")


@dataclass(frozen=True)
class SubjectMean:
    """One subject's averages over its rows of a movement, muscle and design."""

    movement: str
    muscle: str
    design: str
    subject: str
    rmse_A: float
    rmse_Amod: float
    sign_agreement: float
    n_rows: int

    @property
    def diff(self) -> float:
        return self.rmse_A - self.rmse_Amod


def subject_means(rows: Iterable[ComparisonRow], metric: str = "rmse") -> list[SubjectMean]:
    """Average each subject's rows (sides and repetitions) per movement, muscle and design, in
    first-seen order. ``metric``: ``rmse`` or ``aligned`` (:data:`METRICS`)."""
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, not {metric!r}")
    groups: dict[tuple[str, str, str, str], list[ComparisonRow]] = {}
    for row in rows:
        groups.setdefault((row.movement, row.paper, row.design, row.subject), []).append(row)
    means = []
    for (movement, muscle, design, subject), members in groups.items():
        if metric == "rmse":
            a = [r.rmse_A for r in members]
            m = [r.rmse_Amod for r in members]
        else:
            a = [r.rmse_A_aligned for r in members]
            m = [r.rmse_Amod_aligned for r in members]
        signs = [r.sign_agreement for r in members if not math.isnan(r.sign_agreement)]
        means.append(
            SubjectMean(
                movement,
                muscle,
                design,
                subject,
                float(np.mean(a)),
                float(np.mean(m)),
                float(np.mean(signs)) if signs else math.nan,
                len(members),
            )
        )
    return means


def bootstrap_mean_ci(
    values,
    samples: int = BOOTSTRAP_SAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (resampled with replacement)."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, values.size, size=(samples, values.size))
    means = values[draws].mean(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(low), float(high)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm (1979) step-down adjusted p-values: with p sorted ascending, ``p_(i)·(m − i + 1)``
    made non-decreasing and capped at 1 (i = 1..m); NaN entries stay NaN and do not count."""
    p = np.asarray(pvalues, dtype=float)
    out = np.full(p.shape, np.nan)
    valid = np.flatnonzero(~np.isnan(p))
    m = valid.size
    if m == 0:
        return out.tolist()
    order = valid[np.argsort(p[valid], kind="stable")]
    adjusted = np.minimum(1.0, np.maximum.accumulate(p[order] * (m - np.arange(m))))
    out[order] = adjusted
    return out.tolist()


def wilcoxon_p(differences) -> float:
    """Two-sided paired Wilcoxon signed-rank p of ``differences`` (SciPy); 1 when every
    difference is zero, NaN for fewer than two subjects."""
    from scipy import stats

    d = np.asarray(differences, dtype=float)
    if d.size < 2:
        return math.nan
    if np.all(d == 0):
        return 1.0
    return float(stats.wilcoxon(d).pvalue)


def ttest_p(a, b) -> float:
    """Two-sided paired t-test p of ``a`` against ``b`` (SciPy ``ttest_rel``); NaN for fewer
    than two subjects or differences without spread."""
    from scipy import stats

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.size < 2:
        return math.nan
    d = a - b
    if np.all(d == d[0]):
        return 1.0 if d[0] == 0 else math.nan
    return float(stats.ttest_rel(a, b).pvalue)


@dataclass(frozen=True)
class StatsRow:
    """One movement, muscle and design over its subjects (columns :data:`STATS_COLUMNS`)."""

    movement: str
    muscle: str
    design: str
    n_subjects: int
    mean_diff: float
    ci_low: float
    ci_high: float
    p_wilcoxon: float
    p_ttest: float
    p_holm: float
    sign_agreement: float

    def as_dict(self) -> dict:
        return {c: getattr(self, c) for c in STATS_COLUMNS}


def subject_statistics(
    rows: Iterable[ComparisonRow],
    *,
    metric: str = "rmse",
    samples: int = BOOTSTRAP_SAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = BOOTSTRAP_SEED,
) -> list[StatsRow]:
    """The statistics of the module docstring per movement, muscle and design (first-seen
    order), Holm over the muscles of each movement and design."""
    means = subject_means(rows, metric)
    groups: dict[tuple[str, str, str], list[SubjectMean]] = {}
    for mean in means:
        groups.setdefault((mean.movement, mean.muscle, mean.design), []).append(mean)
    partial = []
    for (movement, muscle, design), members in groups.items():
        a = np.array([m.rmse_A for m in members])
        b = np.array([m.rmse_Amod for m in members])
        d = a - b
        low, high = bootstrap_mean_ci(d, samples, confidence, seed)
        signs = [m.sign_agreement for m in members if not math.isnan(m.sign_agreement)]
        partial.append(
            {
                "movement": movement,
                "muscle": muscle,
                "design": design,
                "n_subjects": len(members),
                "mean_diff": float(d.mean()),
                "ci_low": low,
                "ci_high": high,
                "p_wilcoxon": wilcoxon_p(d),
                "p_ttest": ttest_p(a, b),
                "sign_agreement": float(np.mean(signs)) if signs else math.nan,
            }
        )
    families: dict[tuple[str, str], list[int]] = {}
    for i, record in enumerate(partial):
        families.setdefault((record["movement"], record["design"]), []).append(i)
    adjusted = [math.nan] * len(partial)
    for members in families.values():
        for i, p in zip(members, holm([partial[i]["p_wilcoxon"] for i in members]), strict=True):
            adjusted[i] = p
    return [StatsRow(**record, p_holm=p) for record, p in zip(partial, adjusted, strict=True)]


def write_stats_csv(path: PathLike, stats: Sequence[StatsRow]) -> None:
    """``stats.csv`` (columns :data:`STATS_COLUMNS`), written atomically."""
    from histact.evaluation.report import _write_csv
    from histact.io.atomic import write_together

    records = [s.as_dict() for s in stats]
    write_together({path: lambda p: _write_csv(p, STATS_COLUMNS, records)})
