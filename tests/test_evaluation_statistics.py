"""Subject-level statistics against SciPy's own functions."""

import csv

import numpy as np
import pytest
from scipy import stats

from histact.evaluation.compare import ComparisonRow
from histact.evaluation.statistics import (
    STATS_COLUMNS,
    bootstrap_mean_ci,
    holm,
    subject_means,
    subject_statistics,
    write_stats_csv,
)


def rows_for(rng, subjects=7, effect=0.004, muscles=("MedGas", "Sol"), design="leave-one-out"):
    rows = []
    for s in range(subjects):
        for muscle in muscles:
            for side in ("r", "l"):
                a = 0.08 + rng.normal(0, 0.01)
                m = a - effect * (muscle == "MedGas") - rng.normal(0, 0.003)
                rows.append(
                    ComparisonRow(
                        f"S{s + 1:02d}",
                        "heel_raise_01",
                        "heel_raise",
                        muscle,
                        side,
                        f"{muscle}_{side}",
                        f"{side}_{muscle}",
                        100,
                        a,
                        m,
                        design=design,
                        sign_agreement=0.6,
                    )
                )
    return rows


def test_sides_are_averaged_per_subject_before_the_tests():
    rows = rows_for(np.random.default_rng(5))
    means = subject_means(rows)
    assert len(means) == 14 and all(m.n_rows == 2 for m in means)
    first = means[0]
    pair = [r for r in rows if r.subject == first.subject and r.paper == first.muscle]
    assert first.rmse_A == pytest.approx(np.mean([r.rmse_A for r in pair]))
    table = subject_statistics(rows, samples=2000)
    assert [(t.muscle, t.n_subjects) for t in table] == [("MedGas", 7), ("Sol", 7)]
    for t in table:
        mine = [m for m in means if m.muscle == t.muscle]
        a = np.array([m.rmse_A for m in mine])
        b = np.array([m.rmse_Amod for m in mine])
        assert t.mean_diff == pytest.approx(np.mean(a - b))
        assert t.p_wilcoxon == pytest.approx(stats.wilcoxon(a - b).pvalue, rel=1e-12)
        assert t.p_ttest == pytest.approx(stats.ttest_rel(a, b).pvalue, rel=1e-12)
        assert t.sign_agreement == pytest.approx(0.6)
    # Holm over the two muscles of the movement.
    p = sorted([t.p_wilcoxon for t in table])
    expected = sorted([min(1, 2 * p[0]), min(1, max(2 * p[0], p[1]))])
    assert sorted(t.p_holm for t in table) == pytest.approx(expected)
    # A consistent 4e-3 improvement in every subject: the exact two-sided Wilcoxon p for
    # n = 7 with all differences positive is 2/2^7.
    medgas = table[0]
    assert medgas.mean_diff > 0 and medgas.p_wilcoxon == pytest.approx(2 / 128)


def test_holm_against_a_worked_example():
    # p = (0.01, 0.04, 0.03, 0.005): sorted 0.005·4, 0.01·3, 0.03·2, 0.04·1 -> 0.02, 0.03,
    # 0.06, max(0.06, 0.04) = 0.06.
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    adjusted = holm([0.2, float("nan"), 0.9])
    assert adjusted[0] == pytest.approx(0.4) and np.isnan(adjusted[1]) and adjusted[2] == 0.9


def test_bootstrap_interval_agrees_with_scipys_percentile_bootstrap():
    d = np.random.default_rng(2).normal(0.002, 0.003, 7)
    low, high = bootstrap_mean_ci(d, samples=20000)
    theirs = stats.bootstrap(
        (d,), np.mean, method="percentile", n_resamples=20000, random_state=np.random.default_rng(9)
    ).confidence_interval
    width = high - low
    assert abs(low - theirs.low) < 0.05 * width and abs(high - theirs.high) < 0.05 * width
    assert bootstrap_mean_ci(d, samples=500) == bootstrap_mean_ci(d, samples=500)  # seeded


def test_stats_csv_has_the_issue_columns(tmp_path):
    table = subject_statistics(rows_for(np.random.default_rng(1), subjects=3), samples=200)
    write_stats_csv(tmp_path / "stats.csv", table)
    with open(tmp_path / "stats.csv", newline="") as handle:
        records = list(csv.DictReader(handle))
    assert tuple(records[0]) == STATS_COLUMNS
    assert [r["muscle"] for r in records] == ["MedGas", "Sol"]
    assert float(records[0]["mean_diff"]) == pytest.approx(table[0].mean_diff)
