"""K_hist identification on hand-made units with a known minimum."""

import csv
import math

import numpy as np
import pytest

from histact.evaluation.evaluate import KUnit
from histact.evaluation.k_fit import (
    K_FIT_COLUMNS,
    K_GRID,
    POOLED,
    fit_groups,
    k_fit_figure,
    minimiser,
    regression_k,
    sse_curve,
    write_k_fit_csv,
)


def units(k_true, noise, rng, subjects=6, muscles=("MedGas", "Sol"), offset=0.0):
    out = []
    t = np.linspace(0, 1, 120)
    for s in range(subjects):
        for muscle in muscles:
            for side in ("r", "l"):
                for cycle in (1, 2, 3):
                    a = 0.3 + 0.2 * np.sin(np.pi * t) ** 2
                    x = 0.004 * np.sin(np.pi * t) * (1 + 0.2 * rng.normal())
                    e = a - k_true * x + offset * rng.normal() + rng.normal(0, noise, t.size)
                    out.append(
                        KUnit(
                            f"S{s}",
                            "heel_raise_01",
                            "heel_raise",
                            muscle,
                            side,
                            f"{muscle}_{side}",
                            cycle,
                            e,
                            a,
                            x,
                        )
                    )
    return out


def test_the_minimum_of_a_quadratic_is_found_between_grid_points():
    grid = K_GRID
    for k in (0.0, 3.7, 10.0, 42.0):
        values = (grid - k) ** 2
        assert minimiser(grid, values)[0] == pytest.approx(k, rel=0.01, abs=1e-12)


def test_noise_free_units_give_the_true_k_and_the_regression_agrees():
    rng = np.random.default_rng(0)
    data = units(10.0, 0.0, rng, subjects=2, muscles=("Sol",))
    assert sse_curve(data[0], [10.0])[0] == pytest.approx(0.0, abs=1e-24)
    assert regression_k(data) == pytest.approx(10.0, rel=1e-10)
    (fit,) = fit_groups(data, samples=50)
    assert fit.k_hat == pytest.approx(10.0, rel=0.01)
    assert fit.ci_low == pytest.approx(10.0, rel=0.01) and fit.ci_high == pytest.approx(
        10.0, rel=0.01
    )


def test_noisy_units_bracket_the_truth_and_k_zero_is_not_excluded_when_true():
    rng = np.random.default_rng(1)
    fits = fit_groups(units(10.0, 0.01, rng, offset=0.02), samples=300)
    assert [f.muscle for f in fits] == ["MedGas", "Sol", POOLED]
    for fit in fits:
        assert fit.ci_low <= 10.0 <= fit.ci_high
        assert fit.k_hat == pytest.approx(10.0, rel=0.25)
        assert fit.k_regression == pytest.approx(10.0, rel=0.25)
        assert fit.rmse_at_k_hat < fit.rmse_at_0
    pooled = fits[-1]
    assert pooled.n == 72 and pooled.n_subjects == 6 and pooled.frames == 72 * 120
    plain = fit_groups(units(0.0, 0.01, np.random.default_rng(2), offset=0.02), samples=300)
    for fit in plain:
        assert fit.ci_low == 0.0
        assert abs(fit.k_regression) < 5.0


def test_k_fit_csv_and_figure(tmp_path):
    fits = fit_groups(units(10.0, 0.01, np.random.default_rng(3), subjects=3), samples=50)
    write_k_fit_csv(tmp_path / "k_fit.csv", fits)
    with open(tmp_path / "k_fit.csv", newline="") as handle:
        records = list(csv.DictReader(handle))
    assert tuple(records[0]) == K_FIT_COLUMNS
    assert float(records[0]["k_hat"]) == pytest.approx(fits[0].k_hat)
    k_fit_figure(tmp_path / "k_fit.png", fits, truth=10.0)
    assert (tmp_path / "k_fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def cycled_units(k_true, rng, *, subjects=7, drift=0.3, cycles=3, bias=0.03, noise=0.005):
    """Units of one muscle whose EMG − A holds a periodic "estimator error" shaped like x
    (``bias``·sin(πφ), the same in every cycle) besides the history term −K·x; W, so x, grows
    by ``drift`` of its first cycle's level from one cycle to the next. Cycles differ in
    length (frames), so they must be phase-matched."""
    out = []
    for s in range(subjects):
        level = 0.004 * (1 + 0.2 * rng.normal())
        for side in ("r", "l"):
            for cycle in range(1, cycles + 1):
                phase = np.linspace(0, 1, 90 + 11 * cycle + s)
                shape = np.sin(np.pi * phase)
                a = 0.3 + 0.2 * shape**2
                x = level * (1 + drift * (cycle - 1)) * shape
                e = a + bias * shape - k_true * x + rng.normal(0, noise, phase.size)
                out.append(
                    KUnit(
                        f"S{s}",
                        "squat_01",
                        "squat",
                        "TibAnt",
                        side,
                        f"tib_ant_{side}",
                        cycle,
                        e,
                        a,
                        x,
                    )
                )
    return out


def test_within_cycle_estimate_is_not_fooled_by_a_periodic_estimator_error():
    from scipy import stats

    from histact.evaluation.k_fit import (
        WITHIN_SUFFIX,
        ratio_detectable,
        within_cycle_groups,
        within_stats_rows,
    )

    data = cycled_units(0.0, np.random.default_rng(4))
    # The pooled regression and the RMSE minimiser read the periodic error as history.
    assert regression_k(data) < -2.0  # bias·sin(πφ) looks like −K·x with K ≈ −5
    (fit,) = fit_groups(data, samples=200)
    within = fit.within
    assert within.within_sets == 14 and within.within_subjects == 7
    assert abs(within.k_within) < 1.0
    assert within.k_within_ci_low <= 0.0 <= within.k_within_ci_high
    assert within.p_within >= 0.05
    n = np.array(list(within.subject_n.values()))
    d = np.array(list(within.subject_d.values()))
    assert within.k_within == pytest.approx(n.sum() / d.sum())
    assert within.p_within_wilcoxon == pytest.approx(stats.wilcoxon(n).pvalue)
    assert within.p_within_ttest == pytest.approx(stats.ttest_1samp(n, 0.0).pvalue)
    assert fit.as_dict()["k_within"] == within.k_within
    assert within.k_within_detectable == pytest.approx(ratio_detectable(n, d), rel=1e-12)
    assert fit.as_dict()["k_within_detectable"] == within.k_within_detectable  # in k_fit.csv
    (row,) = within_stats_rows(within_cycle_groups(data), "leave-one-out")
    assert row.design == "leave-one-out" + WITHIN_SUFFIX
    assert row.mean_diff == pytest.approx(within.k_within) and row.p_holm == row.p_ttest
    assert row.p_ttest == within.p_within and row.p_wilcoxon == within.p_within_wilcoxon


def test_within_cycle_estimate_recovers_a_known_k():
    (fit,) = fit_groups(cycled_units(10.0, np.random.default_rng(5)), samples=200)
    assert abs(fit.k_regression - 10.0) > 2.5  # the pooled estimate is off by the bias
    assert fit.within.k_within == pytest.approx(10.0, rel=0.25)
    assert fit.within.k_within_ci_low <= 10.0 <= fit.within.k_within_ci_high
    assert fit.within.p_within < 0.05 and fit.within.k_within_ci_low > 0.0


def test_within_cycle_estimate_refuses_one_cycle_or_an_x_that_does_not_vary():
    from histact.evaluation.k_fit import within_cycle_fit

    one = within_cycle_fit(cycled_units(10.0, np.random.default_rng(6), cycles=1))
    assert math.isnan(one.k_within) and one.within_sets == 0
    assert "fewer than 2 cycles" in one.within_note
    same = within_cycle_fit(cycled_units(10.0, np.random.default_rng(7), drift=0.0))
    assert math.isnan(same.k_within) and same.within_sets == 14
    assert "the same in every cycle" in same.within_note


def test_a_within_cycle_estimate_from_few_cycles_says_what_its_false_positives_were(
    monkeypatch,
):
    import histact.evaluation.k_fit as k_fit

    data = cycled_units(10.0, np.random.default_rng(5))  # 3 cycles a set
    fit = k_fit.within_cycle_fit(data)
    assert fit.within_note.startswith("3 cycles a set: with 3, this test's false positives")
    assert "3-13 % (5 % expected), with 10, 0-8 %" in fit.within_note
    monkeypatch.setattr(k_fit, "WITHIN_FEW_CYCLES", 3)  # 3 is no longer few: no note
    again = k_fit.within_cycle_fit(data)
    assert again.within_note == "" and again.k_within == fit.k_within


def test_a_cycle_unlike_the_others_is_left_out_of_the_within_cycle_estimate():
    """A spurious 4th "cycle" per set (30 frames of the pause after the last repetition, where
    x stays at its end value and the EMG is noise): phase matching it against real cycles
    wrecks the estimate; left out (its length is 27 % of the median), c·K = 10 is found."""
    from dataclasses import replace

    from histact.evaluation.k_fit import (
        cycle_sets,
        like_cycles,
        within_cycle_fit,
        within_cycle_terms,
    )

    rng = np.random.default_rng(5)
    data = cycled_units(10.0, rng)
    tails = []
    for cycles in cycle_sets(data).values():
        last = cycles[-1]
        flat = np.full(30, last.x.max())
        tails.append(
            replace(last, cycle=last.cycle + 1, emg=0.3 + rng.normal(0, 0.05, 30),
                    activation=np.full(30, 0.3), x=flat)
        )  # fmt: skip
    fit = within_cycle_fit(data + tails)
    assert fit.k_within == pytest.approx(within_cycle_fit(data).k_within, rel=1e-12)
    assert fit.k_within == pytest.approx(10.0, rel=0.25)
    assert "14 cycle(s) left out" in fit.within_note
    sets = cycle_sets(data + tails)
    assert all(len(like_cycles(c)) == 3 for c in sets.values())
    n = d = 0.0
    for cycles in sets.values():  # what the estimate would be with the tails in
        t = within_cycle_terms(cycles)
        n, d = n - t[0], d + t[1]
    assert abs(n / d - 10.0) > 2.5


def test_within_cycle_ci_is_the_jackknife_t_interval_of_the_subjects_ratio():
    from scipy import stats

    from histact.evaluation.k_fit import ratio_ci

    n = np.array([3.0, -1.0, 4.0, 1.5, 9.0, 2.0, 0.5])
    d = np.array([1.0, 0.5, 2.0, 0.7, 3.0, 1.1, 0.4])
    estimate = n.sum() / d.sum()
    left_out = np.array([np.delete(n, i).sum() / np.delete(d, i).sum() for i in range(7)])
    se = np.sqrt(6 / 7 * np.sum((left_out - left_out.mean()) ** 2))
    half = stats.t.ppf(0.975, 6) * se
    assert ratio_ci(n, d) == pytest.approx((estimate - half, estimate + half), rel=1e-12)
    low, high = ratio_ci(n, d, confidence=0.5)
    assert estimate - half < low < estimate < high < estimate + half
    assert all(math.isnan(v) for v in ratio_ci(n[:1], d[:1]))


def test_within_cycle_p_is_the_test_its_ci_inverts():
    """p of the jackknife t statistic by hand, and CI ∋ 0 exactly when p ≥ 1 − confidence
    (the interval and the test never disagree, which the Wilcoxon of the N_s can)."""
    from scipy import stats

    from histact.evaluation.k_fit import ratio_ci, ratio_p

    n = np.array([3.0, -1.0, 4.0, 1.5, 9.0, 2.0, 0.5])
    d = np.array([1.0, 0.5, 2.0, 0.7, 3.0, 1.1, 0.4])
    estimate = n.sum() / d.sum()
    left_out = np.array([np.delete(n, i).sum() / np.delete(d, i).sum() for i in range(7)])
    se = np.sqrt(6 / 7 * np.sum((left_out - left_out.mean()) ** 2))
    assert ratio_p(n, d) == pytest.approx(2 * stats.t.sf(estimate / se, 6), rel=1e-12)
    rng = np.random.default_rng(3)
    disagree_wilcoxon = 0
    for _ in range(300):
        d = rng.lognormal(0.0, 0.6, 7)
        n = rng.normal(0.5, 2.0, 7) * np.sqrt(d)
        p = ratio_p(n, d)
        for confidence in (0.8, 0.95):
            low, high = ratio_ci(n, d, confidence)
            assert (low <= 0.0 <= high) == (p >= 1.0 - confidence)
        disagree_wilcoxon += (low <= 0.0 <= high) != (stats.wilcoxon(n).pvalue >= 0.05)
    assert disagree_wilcoxon > 0  # why p_within is this test, not the Wilcoxon beside it
    assert math.isnan(ratio_p(n[:1], d[:1]))
    assert ratio_p(np.zeros(3), np.ones(3)) == 1.0


def test_detectable_ck_is_the_effect_the_test_finds_four_times_in_five():
    """ratio_detectable = (t_0.975 + t_0.80)·SE by hand; and for cohorts of 12 subjects with
    equal D_s (the jackknife SE is then the mean's), the test of ratio_p finds an effect of
    that size, at the spread's true SE, in 80 % of 4000 cohorts (binomial SD 0.6 %), and one
    of half that size in clearly fewer."""
    from scipy import stats

    from histact.evaluation.k_fit import _ratio_jackknife, ratio_detectable, ratio_p

    n = np.array([3.0, -1.0, 4.0, 1.5, 9.0, 2.0, 0.5])
    d = np.array([1.0, 0.5, 2.0, 0.7, 3.0, 1.1, 0.4])
    _, se, _ = _ratio_jackknife(n, d)
    expected = (stats.t.ppf(0.975, 6) + stats.t.ppf(0.80, 6)) * se
    assert ratio_detectable(n, d) == pytest.approx(expected, rel=1e-12)
    assert ratio_detectable(n, d, power=0.5) < expected
    assert math.isnan(ratio_detectable(n[:1], d[:1]))
    m, sigma = 12, 3.0
    effect = (stats.t.ppf(0.975, m - 1) + stats.t.ppf(0.80, m - 1)) * sigma / np.sqrt(m)
    rng = np.random.default_rng(11)
    found = {1.0: 0, 0.5: 0}
    for _ in range(4000):
        noise = rng.normal(0.0, sigma, m)
        for share in found:
            found[share] += ratio_p(share * effect + noise, np.ones(m)) < 0.05
    assert found[1.0] / 4000 == pytest.approx(0.80, abs=0.025)
    assert found[0.5] / 4000 < 0.40
    # And the cohorts' own estimate of it is centred near that effect (SE estimated).
    estimates = [ratio_detectable(rng.normal(0.0, sigma, m), np.ones(m)) for _ in range(2000)]
    assert np.median(estimates) == pytest.approx(effect, rel=0.08)


def test_within_cycle_ci_covers_the_truth_where_a_percentile_bootstrap_of_7_subjects_does_not():
    """Cohorts of 7 subjects whose N_s = K·D_s + noise (D_s log-normal, noise growing with
    D_s, as the cycle sets' sums): the jackknife-t interval holds K in about 95 % of 400
    cohorts; the percentile interval of the subjects resampled (what the library used before)
    in clearly fewer."""
    from histact.evaluation.k_fit import ratio_ci

    rng = np.random.default_rng(12)
    k, cohorts, covered, percentile_covered = 10.0, 400, 0, 0
    for _ in range(cohorts):
        d = rng.lognormal(0.0, 0.6, 7)
        n = k * d + rng.normal(0.0, 4.0, 7) * np.sqrt(d)
        low, high = ratio_ci(n, d)
        covered += low <= k <= high
        draws = rng.integers(0, 7, (1000, 7))
        ratios = n[draws].sum(axis=1) / d[draws].sum(axis=1)
        p_low, p_high = np.percentile(ratios, [2.5, 97.5])
        percentile_covered += p_low <= k <= p_high
    assert 0.90 <= covered / cohorts <= 0.99
    assert percentile_covered / cohorts < covered / cohorts - 0.04


def test_two_stage_bootstrap_weights_have_the_moments_of_their_definition():
    """Subjects drawn with replacement (m of m), each drawn subject's n units drawn again: a
    unit's weight has mean 1, variance (1 − 1/n) + (1 − 1/m), covariance −1/n + (1 − 1/m)
    with a unit of its own subject and −1/m with another subject's (the multinomial form of
    the draws, checked on 20000 resamples)."""
    from histact.evaluation.k_fit import _bootstrap_weights

    sizes = [6, 6, 4, 6, 8, 2, 6]
    m = len(sizes)
    subjects = np.repeat(np.array([f"S{i}" for i in range(m)]), sizes)
    weights = _bootstrap_weights(subjects, 20000, np.random.default_rng(1))
    assert weights.shape == (20000, subjects.size)
    assert np.all(weights == np.round(weights)) and weights.min() >= 0
    first = np.r_[0, np.cumsum(sizes)[:-1]]
    # each resample holds m subject draws, n unit draws each
    totals = [weights[:, a : a + n].sum(axis=1) for a, n in zip(first, sizes, strict=True)]
    totals = np.stack(totals, axis=1)
    assert np.all(totals % np.array(sizes) == 0)
    assert np.all((totals / np.array(sizes)).sum(axis=1) == m)
    assert np.allclose(weights.mean(axis=0), 1.0, atol=0.04)
    for s, (start, n) in enumerate(zip(first, sizes, strict=True)):
        variance = (1 - 1 / n) + (1 - 1 / m)
        assert weights[:, start].var() == pytest.approx(variance, rel=0.06)
        if n > 1:
            own = np.cov(weights[:, start], weights[:, start + 1])[0, 1]
            assert own == pytest.approx(-1 / n + (1 - 1 / m), abs=0.05)
        other = first[(s + 1) % m]
        assert np.cov(weights[:, start], weights[:, other])[0, 1] == pytest.approx(-1 / m, abs=0.04)


def test_k_units_come_back_from_their_arrays_as_written():
    """evaluate.units_arrays → units_from_arrays: every unit with its identity, frames and
    flag, in order; one whose frames are not adjacent is joined in the order first seen; a
    unit without frames has no row and does not come back."""
    from histact.evaluation.evaluate import KUnit, units_arrays, units_from_arrays

    units = cycled_units(10.0, np.random.default_rng(9))[:12]
    back = units_from_arrays(units_arrays(units))
    assert len(back) == len(units)
    for a, b in zip(units, back, strict=True):
        assert (a.subject, a.trial, a.movement, a.paper, a.side, a.muscle, a.cycle) == (
            b.subject, b.trial, b.movement, b.paper, b.side, b.muscle, b.cycle
        )  # fmt: skip
        assert isinstance(b.cycle, int) and b.aligned is a.aligned
        for key in ("emg", "activation", "x"):
            assert np.array_equal(getattr(a, key), getattr(b, key))
    first, other = units[0], units[1]
    split = [
        KUnit(**{**first.__dict__, "emg": first.emg[:5], "activation": first.activation[:5],
                 "x": first.x[:5]}),
        other,
        KUnit(**{**first.__dict__, "emg": first.emg[5:], "activation": first.activation[5:],
                 "x": first.x[5:]}),
        KUnit(**{**other.__dict__, "cycle": 99, "emg": np.zeros(0), "activation": np.zeros(0),
                 "x": np.zeros(0)}),
    ]  # fmt: skip
    joined = units_from_arrays(units_arrays(split))
    assert [u.cycle for u in joined] == [first.cycle, other.cycle]
    assert np.array_equal(joined[0].x, first.x) and np.array_equal(joined[1].x, other.x)
    assert units_from_arrays(units_arrays([])) == []


def _same_fit(a, b) -> bool:
    """Two KFit lists equal field by field, arrays and NaN included, to the bit."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for name in ("grid", "rmse", "rmse_band"):
            if not np.array_equal(getattr(x, name), getattr(y, name), equal_nan=True):
                return False
        left, right = x.as_dict(), y.as_dict()
        for key, value in left.items():
            other = right[key]
            if not (value == other or (value != value and other != other)):
                return False
        if (x.within is None) != (y.within is None):
            return False
        if x.within is not None and (
            x.within.subject_n != y.within.subject_n or x.within.subject_d != y.within.subject_d
        ):
            return False
    return True


def test_a_remembered_fit_is_the_fit_and_is_made_again_when_its_units_change(tmp_path, monkeypatch):
    """fit_groups_remembered: the first call fits and writes the memo, the second reads it
    (the same numbers to the bit, the within-cycle subjects' N and D included); other units,
    another bootstrap size or a spoiled memo fit again."""
    from histact.evaluation import k_fit

    rng = np.random.default_rng(8)
    first = units(30.0, 0.005, rng) + cycled_units(30.0, rng)
    memo = tmp_path / "k_fit_memo.json"
    direct = fit_groups(first, samples=200)
    computed = k_fit.fit_groups_remembered(first, memo, samples=200)
    assert memo.is_file() and _same_fit(computed, direct)
    calls = []

    def counted(*args, **kwargs):
        calls.append(1)
        return fit_groups(*args, **kwargs)

    monkeypatch.setattr(k_fit, "fit_groups", counted)
    read = k_fit.fit_groups_remembered(first, memo, samples=200)
    assert not calls and _same_fit(read, direct)
    assert any(f.within is not None for f in read)
    changed = [KUnit(**{**first[0].__dict__, "emg": first[0].emg + 1e-12}), *first[1:]]
    assert k_fit.units_digest(changed) != k_fit.units_digest(first)
    k_fit.fit_groups_remembered(changed, memo, samples=200)
    assert len(calls) == 1  # other units: fitted again
    k_fit.fit_groups_remembered(changed, memo, samples=300)
    assert len(calls) == 2  # another bootstrap: fitted again
    memo.write_text("{not json", encoding="utf-8")
    again = k_fit.fit_groups_remembered(first, memo, samples=200)
    assert len(calls) == 3 and _same_fit(again, direct)
