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
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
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
)
IDENTIFIABILITY = (
    "Only c*K_hist is identifiable from activations (A_mod = A - c*K_hist*W*A/(F_lv*cos "
    "alpha)): every K here is c*K_hist, read as K_hist only under the paper's c = 1."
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
        return {c: getattr(self, c) for c in K_FIT_COLUMNS}


def _bootstrap_weights(subjects: np.ndarray, samples: int, rng) -> np.ndarray:
    """Samples × units multiplicities of the two-stage (subjects, then their units) bootstrap."""
    names, index = np.unique(subjects, return_inverse=True)
    members = [np.flatnonzero(index == s) for s in range(names.size)]
    weights = np.zeros((samples, subjects.size))
    drawn = rng.integers(0, names.size, size=(samples, names.size))
    for b in range(samples):
        for s in drawn[b]:
            units = members[s]
            np.add.at(weights[b], units[rng.integers(0, units.size, units.size)], 1.0)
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
    )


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
    by_movement: dict[str, dict[str, list[int]]] = {}
    for i, unit in enumerate(units):
        by_movement.setdefault(unit.movement, {}).setdefault(unit.paper, []).append(i)
    fits = []
    for movement, muscles in by_movement.items():
        groups = dict(muscles)
        if len(muscles) > 1:
            groups[POOLED] = [i for members in muscles.values() for i in members]
        for muscle, members in groups.items():
            fits.append(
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
            )
    return fits


def write_k_fit_csv(path: PathLike, fits: Sequence[KFit]) -> None:
    """``k_fit.csv`` (columns :data:`K_FIT_COLUMNS`; K in 1/m, each one c·K_hist)."""
    from histact.evaluation.report import _write_csv
    from histact.io.atomic import write_together

    records = [f.as_dict() for f in fits]
    write_together({path: lambda p: _write_csv(p, K_FIT_COLUMNS, records)})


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
