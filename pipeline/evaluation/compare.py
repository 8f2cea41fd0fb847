"""EMG against activations: the RMSE of ``EMG − A`` and ``EMG − A_mod`` (Kosterina et al. 2013).

Seed 001, section 2.5: "EMG data was compared to both muscle activation (A) and modified
activation (Amod). The differences between the datasets (EMG – A and EMG – Amod) were
calculated. The root-mean squared errors were extracted (RMSE). The RMSE quantity was
calculated for every attempt, then mean and standard deviations for the groups of individual
attempts were computed for both squat and heel-raise movements." Section 3 chose "two pairs of
muscles with the highest normalized forces": MedGas and Sol in the heel raise, TibAnt and
RecFem in the squat (:data:`PAPER_PAIRS`); here both sides are compared.

Per trial and muscle (:func:`compare_trial`): the normalized EMG (0..1, at the analog rate) is
interpolated linearly onto the static-optimization time grid, and

    RMSE(EMG − A) = sqrt( (1/N) Σ_k (e(t_k) − A(t_k))² )

over the N frames t_k of the trial (the same for A_mod). Over subjects (:func:`summarize`):
mean and sample standard deviation (n − 1 in the denominator; NaN for a single value) per
movement, muscle and side, and pooled over both sides (``side = "both"``).

Windows and diagnostics (issue 13). Given the trial's :class:`~histact.evaluation.windows.
TrialWindows`, ``rmse_A``/``rmse_Amod`` are taken over the movement window (onset to end from
the kinematics) and the whole-trial figures are kept as ``rmse_A_trial``/``rmse_Amod_trial``;
each cycle's RMSEs are kept on the row (:func:`cycle_records`). Every row also carries, over
the same window:

* ``sign_agreement``: the share of frames, among those where A_mod ≠ A and EMG ≠ A, on which
  ``sign(EMG − A) = sign(A_mod − A)``. Near 1 the correction always moves towards the EMG: when
  A was bounded by that same EMG (design ``paper``) this is fixed in advance, not found;
* ``on_bound``: the share of frames on which the compared A sits on its lower or upper bound
  in the solve that produced it (the bounds of the comparison design);
* ``delay_s``: the EMG-to-activation delay d maximising the correlation of ``EMG(t − d)``
  with A over the window, searched on a 1 ms grid within :data:`DELAY_BOUNDS_S` (the EMG at its
  own rate, linearly interpolated; a value on a bound means the bound, not the delay);
* ``rmse_A_aligned``/``rmse_Amod_aligned``: the RMSEs against ``EMG(t − d)``.

Pure functions of arrays; reading and writing files is the study's and the report's business.
"""

from __future__ import annotations

import hashlib
import logging
import math
import re
from collections.abc import Iterable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from histact.errors import HistactError
from histact.stages.compare import DELAY_BOUNDS_S
from histact.tables import TIME_TOLERANCE

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from histact.evaluation.windows import TrialWindows

#: The muscles the paper compares per movement (seed 001, section 3 and Figs. 2, 4).
PAPER_PAIRS: dict[str, tuple[str, ...]] = {
    "heel_raise": ("MedGas", "Sol"),
    "squat": ("TibAnt", "RecFem"),
}
#: Model side suffixes compared (the muscle map's ``_r`` / ``_l``).
SIDES: tuple[str, ...] = ("r", "l")
#: Pooled side label in summaries.
BOTH_SIDES = "both"
#: Range searched for the EMG-to-activation delay (s): electromechanical delays of surface EMG
#: are positive and rarely above 100 ms; a delay found on a bound is reported as such.
#: Grid step of the delay search (s): the analog EMG's own sampling interval at 1 kHz.
DELAY_STEP_S = 0.001
#: |A_mod − A| below this counts as no correction (sign agreement ignores the frame).
NO_CORRECTION = 1e-12
#: An activation within this of a bound is on it.
BOUND_TOLERANCE = 1e-9


def movement_of(trial: str) -> str:
    """The movement of a trial name: a trailing ``_<digits>`` is the repetition number
    (``heel_raise_01`` -> ``heel_raise``); other names are their own movement."""
    return re.sub(r"_\d+$", "", trial)


def rmse(reference: np.ndarray, estimate: np.ndarray) -> float:
    """``sqrt(mean((reference − estimate)²))`` over all samples (both finite, same shape)."""
    reference = np.asarray(reference, dtype=float)
    estimate = np.asarray(estimate, dtype=float)
    if reference.shape != estimate.shape:
        raise ValueError(f"shapes differ: {reference.shape} and {estimate.shape}")
    if reference.size == 0:
        raise ValueError("no samples to compare")
    if not (np.all(np.isfinite(reference)) and np.all(np.isfinite(estimate))):
        raise ValueError("non-finite values")
    return float(np.sqrt(np.mean((reference - estimate) ** 2)))


def resample(time, values, new_time, source=None) -> np.ndarray:
    """``values`` (samples × columns, or 1-D) at ``new_time``, linear interpolation in time.

    Raises :class:`HistactError` naming ``source`` when ``time`` does not cover ``new_time``
    (no extrapolation) or is not strictly increasing."""
    time = np.asarray(time, dtype=float)
    new_time = np.asarray(new_time, dtype=float)
    values = np.asarray(values, dtype=float)
    if time.size < 2 or np.any(np.diff(time) <= 0):
        raise HistactError(source, "times must be strictly increasing (two or more samples)")
    if time[0] > new_time[0] + TIME_TOLERANCE or time[-1] < new_time[-1] - TIME_TOLERANCE:
        raise HistactError(
            source,
            f"covers {time[0]:g}–{time[-1]:g} s but the comparison needs "
            f"{new_time[0]:g}–{new_time[-1]:g} s",
        )
    if values.ndim == 1:
        return np.interp(new_time, time, values)
    return np.column_stack([np.interp(new_time, time, column) for column in values.T])


@dataclass(frozen=True)
class MusclePair:
    """One compared muscle: the paper's name and side, the model muscle, the EMG channel."""

    paper: str
    side: str
    muscle: str
    channel: str

    @property
    def label(self) -> str:
        """The paper's name with the side, as in the muscle map (``MedGas_r``)."""
        return f"{self.paper}_{self.side}"


def muscle_pairs(
    model_for_paper: Mapping[str, str],
    channel_muscles: Mapping[str, str | None],
    papers: Sequence[str],
    sides: Sequence[str] = SIDES,
    source=None,
    left_out: Iterable[str] = (),
) -> list[MusclePair]:
    """Pair each paper muscle and side with its model muscle and EMG channel.

    ``model_for_paper``: the muscle map's ``[paper]`` table (``MedGas_r`` -> ``med_gas_r``);
    ``channel_muscles``: each EMG channel label -> the model muscle it records (or None).
    Raises :class:`HistactError` when the map lacks a paper muscle or no channel records it.
    A pair whose channel is in ``left_out`` (the EMG stage left it out: flat or saturated,
    :func:`histact.emg_bounds.left_out_channels`) is not made, with a warning; none left is an
    error.
    """
    by_muscle = {muscle: label for label, muscle in channel_muscles.items() if muscle}
    left_out = set(left_out)
    pairs = []
    for paper in papers:
        for side in sides:
            key = f"{paper}_{side}"
            if key not in model_for_paper:
                raise HistactError(source, f"the muscle map has no paper muscle {key}")
            muscle = model_for_paper[key]
            if muscle not in by_muscle:
                raise HistactError(
                    source,
                    f"no EMG channel records {key} ({muscle}); channels: "
                    f"{', '.join(channel_muscles) or 'none'}",
                )
            pairs.append(MusclePair(paper, side, muscle, by_muscle[muscle]))
    skipped = [p for p in pairs if p.channel in left_out]
    if skipped:
        pairs = [p for p in pairs if p.channel not in left_out]
        log.warning(
            f"not compared: {', '.join(f'{p.muscle} ({p.channel})' for p in skipped)}, whose "
            "EMG channel was left out (flat, saturated, or not recorded in this trial)"
        )
        if not pairs:
            raise HistactError(source, "every compared EMG channel was left out (NaN)")
    return pairs


@dataclass(frozen=True)
class ComparisonRow:
    """One trial and muscle: RMSE(EMG − A) and RMSE(EMG − A_mod) over ``frames`` frames of
    ``window`` (``trial`` or ``movement``), with the diagnostics of the module docstring."""

    subject: str
    trial: str
    movement: str
    paper: str
    side: str
    muscle: str
    channel: str
    frames: int
    rmse_A: float
    rmse_Amod: float
    design: str = ""
    window: str = "trial"
    window_start_s: float = math.nan
    window_end_s: float = math.nan
    rmse_A_trial: float = math.nan
    rmse_Amod_trial: float = math.nan
    sign_agreement: float = math.nan
    on_bound: float = math.nan
    delay_s: float = math.nan
    rmse_A_aligned: float = math.nan
    rmse_Amod_aligned: float = math.nan
    cycle_rmse_A: tuple[float, ...] = field(default=(), compare=False)
    cycle_rmse_Amod: tuple[float, ...] = field(default=(), compare=False)
    cycle_spans_s: tuple[tuple[float, float], ...] = field(default=(), compare=False)

    @property
    def delta(self) -> float:
        """RMSE(EMG − A) − RMSE(EMG − A_mod): positive when A_mod is closer to the EMG."""
        return self.rmse_A - self.rmse_Amod

    def as_dict(self) -> dict:
        return {
            "subject": self.subject,
            "trial": self.trial,
            "movement": self.movement,
            "muscle": self.paper,
            "side": self.side,
            "model_muscle": self.muscle,
            "emg_channel": self.channel,
            "design": self.design,
            "window": self.window,
            "window_start_s": self.window_start_s,
            "window_end_s": self.window_end_s,
            "frames": self.frames,
            "rmse_A": self.rmse_A,
            "rmse_Amod": self.rmse_Amod,
            "delta": self.delta,
            "rmse_A_trial": self.rmse_A_trial,
            "rmse_Amod_trial": self.rmse_Amod_trial,
            "sign_agreement": self.sign_agreement,
            "on_bound": self.on_bound,
            "delay_s": self.delay_s,
            "rmse_A_aligned": self.rmse_A_aligned,
            "rmse_Amod_aligned": self.rmse_Amod_aligned,
            "n_cycles": len(self.cycle_rmse_A),
        }


def cycle_records(rows: Iterable[ComparisonRow]) -> list[dict]:
    """One record per row and cycle: the per-cycle RMSEs kept on the rows (``cycles.csv``)."""
    return [
        {
            "subject": row.subject,
            "trial": row.trial,
            "movement": row.movement,
            "muscle": row.paper,
            "side": row.side,
            "design": row.design,
            "cycle": k + 1,
            "start_s": span[0],
            "end_s": span[1],
            "rmse_A": a,
            "rmse_Amod": m,
            "delta": a - m,
        }
        for row in rows
        for k, (span, a, m) in enumerate(
            zip(row.cycle_spans_s, row.cycle_rmse_A, row.cycle_rmse_Amod, strict=True)
        )
    ]


def sign_agreement(emg, activation, activation_mod) -> float:
    """Share of frames with ``sign(EMG − A) = sign(A_mod − A)`` among those where both
    differences are non-zero (NaN when there is none): near 1 = the correction always moves
    A towards the EMG."""
    emg, a, a_mod = (np.asarray(x, dtype=float) for x in (emg, activation, activation_mod))
    correction = a_mod - a
    residual = emg - a
    use = (np.abs(correction) > NO_CORRECTION) & (residual != 0)
    if not use.any():
        return math.nan
    return float(np.mean(np.sign(residual[use]) == np.sign(correction[use])))


def on_bound_fraction(activation, lower, upper, tolerance: float = BOUND_TOLERANCE) -> float:
    """Share of frames on which the activation is on its lower or upper bound."""
    a = np.asarray(activation, dtype=float)
    if a.size == 0:
        return math.nan
    low = a <= np.asarray(lower) + tolerance
    high = a >= np.asarray(upper) - tolerance
    return float(np.mean(low | high))


def shifted_emg(time, emg_time, emg, delays) -> np.ndarray:
    """``EMG(t − d)`` for each delay d (delays × frames): the EMG at its own rate, linearly
    interpolated (held at its first and last values outside its span)."""
    time = np.asarray(time, dtype=float)
    delays = np.atleast_1d(np.asarray(delays, dtype=float))
    return np.interp(time[None, :] - delays[:, None], emg_time, emg)


def delay_key(time, activation, emg_time, emg, bounds, step) -> str:
    """A content key of :func:`estimate_delay`'s arguments (every number exactly)."""
    digest = hashlib.sha256(repr((float(bounds[0]), float(bounds[1]), float(step))).encode())
    for values in (time, activation, emg_time, emg):
        array = np.ascontiguousarray(values, dtype=float)
        digest.update(f"{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def estimate_delay(
    time,
    activation,
    emg_time,
    emg,
    bounds: tuple[float, float] = DELAY_BOUNDS_S,
    step: float = DELAY_STEP_S,
    memo: MutableMapping[str, float] | None = None,
) -> float:
    """The delay d in ``bounds`` (s, grid of ``step``) that maximises the correlation of
    ``EMG(t − d)`` with the activation at ``time`` (NaN when the activation is constant).
    ``memo``: delays already estimated, by :func:`delay_key` (the one taken where the key is
    there, this one entered): a rerun after a change of K_hist has the same A and EMG, and
    the search over the grid of delays is most of a comparison's time."""
    low, high = float(bounds[0]), float(bounds[1])
    if not high >= low:
        raise ValueError(f"delay bounds must be (low, high) with low <= high, not {bounds}")
    key = delay_key(time, activation, emg_time, emg, bounds, step) if memo is not None else ""
    known = memo.get(key) if memo is not None else None
    if known is not None:
        return float(known)
    delay = _search_delay(time, activation, emg_time, emg, low, high, step)
    if memo is not None:
        memo[key] = delay
    return delay


def _search_delay(time, activation, emg_time, emg, low, high, step) -> float:
    delays = low + step * np.arange(round((high - low) / step) + 1)
    shifted = shifted_emg(time, emg_time, emg, delays)
    a = np.asarray(activation, dtype=float) - np.mean(activation)
    s = shifted - shifted.mean(axis=1, keepdims=True)
    norms = np.linalg.norm(s, axis=1) * np.linalg.norm(a)
    if not np.linalg.norm(a) > 0:
        return math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = np.where(norms > 0, (s @ a) / norms, -np.inf)
    return float(delays[int(np.argmax(correlation))])


@dataclass(frozen=True, eq=False)
class TrialSeries:
    """What was compared in one trial (for figures): per pair, EMG, A and A_mod at ``time``."""

    subject: str
    trial: str
    time: np.ndarray
    pairs: tuple[MusclePair, ...]
    emg: np.ndarray  # frames × pairs
    activation: np.ndarray
    activation_mod: np.ndarray


def compare_trial(
    time,
    muscles: Sequence[str],
    activation,
    activation_mod,
    emg_time,
    emg_labels: Sequence[str],
    emg,
    pairs: Sequence[MusclePair],
    *,
    subject: str = "",
    trial: str = "",
    movement: str | None = None,
    emg_source=None,
    windows: TrialWindows | None = None,
    window: str = "movement",
    lower=None,
    upper=None,
    design: str = "",
    band: float | None = None,
    delay_bounds: tuple[float, float] = DELAY_BOUNDS_S,
    delay_memo: MutableMapping[str, float] | None = None,
) -> tuple[list[ComparisonRow], TrialSeries]:
    """RMSE of EMG − A and EMG − A_mod for each pair, on the activation time grid ``time``.

    ``activation``, ``activation_mod``: frames × ``muscles`` (same grid), or frames × ``pairs``
    when ``muscles`` lists the pairs' muscles in pair order (one column per compared muscle, as
    a design with one solve per compared muscle gives); ``emg``: samples × ``emg_labels`` at
    ``emg_time`` (normalized 0..1), interpolated linearly onto ``time``. ``windows``: the
    trial's windows (the RMSE over ``window`` of them, ``movement`` or ``trial``; without
    windows, the whole trial). ``lower``/``upper``: frames × pairs, the bounds the compared A
    had (for ``on_bound``; without them it is NaN), or ``band``: A was bounded by its EMG ±
    ``band`` within [0, 1] (Kosterina et al. 2013's bounds: ``lower``/``upper`` from the EMG on
    the grid). ``delay_memo``: delays estimated before (:func:`estimate_delay`). See the
    module docstring.
    """
    time = np.asarray(time, dtype=float)
    activation = np.asarray(activation, dtype=float)
    activation_mod = np.asarray(activation_mod, dtype=float)
    shape = (time.size, len(muscles))
    if activation.shape != shape or activation_mod.shape != shape:
        raise ValueError(
            f"activation {activation.shape} and A_mod {activation_mod.shape} must be {shape}"
        )
    emg = np.asarray(emg, dtype=float)
    columns = []
    for pair in pairs:
        if pair.channel not in emg_labels:
            raise HistactError(emg_source, f"has no EMG channel {pair.channel}")
        if pair.muscle not in muscles:
            raise HistactError(None, f"the activations have no muscle {pair.muscle}")
        columns.append(list(emg_labels).index(pair.channel))
    emg_time = np.asarray(emg_time, dtype=float)
    emg_on_grid = resample(emg_time, emg[:, columns], time, emg_source).reshape(
        time.size, len(pairs)
    )
    if band is not None and lower is None and upper is None:  # EMG ± band, as SO's bounds
        lower = np.clip(emg_on_grid - band, 0.0, 1.0)
        upper = np.clip(emg_on_grid + band, 0.0, 1.0)
    if list(muscles) == [pair.muscle for pair in pairs]:
        index = list(range(len(pairs)))
    else:
        index = [list(muscles).index(pair.muscle) for pair in pairs]
    a, a_mod = activation[:, index], activation_mod[:, index]
    movement = movement_of(trial) if movement is None else movement
    if windows is None:
        window, mask = "trial", np.ones(time.size, dtype=bool)
        cycles: tuple[tuple[int, int], ...] = ()
    else:
        mask = windows.mask(window)
        cycles = windows.cycles
    span = time[mask]
    rows = []
    for j, pair in enumerate(pairs):
        e, aj, mj = emg_on_grid[:, j], a[:, j], a_mod[:, j]
        delay = estimate_delay(
            span, aj[mask], emg_time, emg[:, columns[j]], delay_bounds, memo=delay_memo
        )
        if math.isnan(delay):
            aligned_A = aligned_Amod = math.nan
        else:
            aligned = shifted_emg(span, emg_time, emg[:, columns[j]], delay)[0]
            aligned_A, aligned_Amod = rmse(aligned, aj[mask]), rmse(aligned, mj[mask])
        bound = (
            on_bound_fraction(aj[mask], np.asarray(lower)[mask, j], np.asarray(upper)[mask, j])
            if lower is not None and upper is not None
            else math.nan
        )
        rows.append(
            ComparisonRow(
                subject=subject,
                trial=trial,
                movement=movement,
                paper=pair.paper,
                side=pair.side,
                muscle=pair.muscle,
                channel=pair.channel,
                frames=int(mask.sum()),
                rmse_A=rmse(e[mask], aj[mask]),
                rmse_Amod=rmse(e[mask], mj[mask]),
                design=design,
                window=window,
                window_start_s=float(span[0]),
                window_end_s=float(span[-1]),
                rmse_A_trial=rmse(e, aj),
                rmse_Amod_trial=rmse(e, mj),
                sign_agreement=sign_agreement(e[mask], aj[mask], mj[mask]),
                on_bound=bound,
                delay_s=delay,
                rmse_A_aligned=aligned_A,
                rmse_Amod_aligned=aligned_Amod,
                cycle_rmse_A=tuple(rmse(e[f : g + 1], aj[f : g + 1]) for f, g in cycles),
                cycle_rmse_Amod=tuple(rmse(e[f : g + 1], mj[f : g + 1]) for f, g in cycles),
                cycle_spans_s=tuple((float(time[f]), float(time[g])) for f, g in cycles),
            )
        )
    series = TrialSeries(subject, trial, time, tuple(pairs), emg_on_grid, a, a_mod)
    return rows, series


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (n − 1); the std is NaN for fewer than 2 values."""
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        return math.nan, math.nan
    std = float(np.std(values, ddof=1)) if values.size > 1 else math.nan
    return float(np.mean(values)), std


@dataclass(frozen=True)
class SummaryRow:
    """Mean ± sample std over the trials of one movement, muscle and side (``both``: pooled)."""

    movement: str
    paper: str
    side: str
    n: int
    rmse_A_mean: float
    rmse_A_std: float
    rmse_Amod_mean: float
    rmse_Amod_std: float
    delta_mean: float
    delta_std: float
    n_improved: int  # trials where A_mod is closer to the EMG than A
    # the trials' mean diagnostics (NaN where none has them): see the module docstring
    sign_agreement_mean: float = math.nan
    on_bound_mean: float = math.nan
    design: str = ""  # the trials' design where they share one

    def as_dict(self) -> dict:
        return {
            "movement": self.movement,
            "muscle": self.paper,
            "side": self.side,
            "n": self.n,
            "rmse_A_mean": self.rmse_A_mean,
            "rmse_A_std": self.rmse_A_std,
            "rmse_Amod_mean": self.rmse_Amod_mean,
            "rmse_Amod_std": self.rmse_Amod_std,
            "delta_mean": self.delta_mean,
            "delta_std": self.delta_std,
            "n_improved": self.n_improved,
            "design": self.design,
            "sign_agreement_mean": self.sign_agreement_mean,
            "on_bound_mean": self.on_bound_mean,
        }


def _mean_of(values: Sequence[float]) -> float:
    """The mean of the finite ``values``; NaN when there is none."""
    finite = [v for v in values if not math.isnan(v)]
    return float(np.mean(finite)) if finite else math.nan


def summarize(rows: Iterable[ComparisonRow], pool_sides: bool = True) -> list[SummaryRow]:
    """Mean and sample std of the RMSEs per (movement, muscle, side), in first-seen order,
    each movement's muscles followed by their pooled ``both`` rows when ``pool_sides``."""
    groups: dict[tuple[str, str, str], list[ComparisonRow]] = {}
    for row in rows:
        groups.setdefault((row.movement, row.paper, row.side), []).append(row)
        if pool_sides:
            groups.setdefault((row.movement, row.paper, BOTH_SIDES), []).append(row)
    summary = []
    for (movement, paper, side), members in groups.items():
        a_mean, a_std = mean_std([r.rmse_A for r in members])
        m_mean, m_std = mean_std([r.rmse_Amod for r in members])
        d_mean, d_std = mean_std([r.delta for r in members])
        designs = {r.design for r in members}
        summary.append(
            SummaryRow(
                movement=movement,
                paper=paper,
                side=side,
                n=len(members),
                rmse_A_mean=a_mean,
                rmse_A_std=a_std,
                rmse_Amod_mean=m_mean,
                rmse_Amod_std=m_std,
                delta_mean=d_mean,
                delta_std=d_std,
                n_improved=sum(1 for r in members if r.delta > 0),
                sign_agreement_mean=_mean_of([r.sign_agreement for r in members]),
                on_bound_mean=_mean_of([r.on_bound for r in members]),
                design=designs.pop() if len(designs) == 1 else "",
            )
        )
    # First-seen order of movements, of muscles within them, then sides with "both" last.
    movement_rank: dict[str, int] = {}
    muscle_rank: dict[tuple[str, str], int] = {}
    for movement, paper, _ in groups:
        movement_rank.setdefault(movement, len(movement_rank))
        muscle_rank.setdefault((movement, paper), len(muscle_rank))
    side_rank = {key: i for i, key in enumerate(groups)}
    summary.sort(
        key=lambda s: (
            movement_rank[s.movement],
            muscle_rank[(s.movement, s.paper)],
            s.side == BOTH_SIDES,
            side_rank[(s.movement, s.paper, s.side)],
        )
    )
    return summary
