"""K_hist identification on hand-made units with a known minimum."""

import csv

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
