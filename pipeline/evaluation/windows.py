"""Movement and cycle windows from the kinematics: where a trial moves, not its quiet standing.

The reference study (Kosterina et al. 2013, seed 001, section 2.5) takes the RMSE over "every
attempt"; a synthetic or lab trial also holds quiet standing before and after the movement,
where EMG and activations both sit near their floor and dilute any difference. Windows are
found from the joint angles alone (never from the EMG or activations being compared):

1. the *deviation* ``d(t)`` (rad) of the rotational coordinates given from ``q_rest``, the
   median pose over the first :attr:`WindowSettings.rest_s` seconds (the trial starts at
   rest, as the study protocol does): with ``signal = "principal"`` (default) the size of
   ``q(t) − q_rest`` along the trial's main direction of movement, ``|v·(q(t) − q_rest)|``
   with ``v`` the first right singular vector of the frames × coordinates deviations; with
   ``signal = "norm"`` its norm ``‖q(t) − q_rest‖``. The norm adds up every coordinate's
   noise: on IK of soft-tissue-marked trials the quiet standing of a heel raise sat at
   10–25 % of the peak (about 1° of noise on each of 20 angles), above the low threshold,
   and the cycles ran from pause to pause with a spurious one at the end. Along ``v`` the
   noise of the coordinates that do not carry the movement drops out; where every
   coordinate moves in proportion (one pattern of movement) the two are the same;
2. with ``p = max d``, a *cycle* is a run of frames with ``d > low·p`` that reaches
   ``d > high·p`` somewhere (hysteresis: the high threshold finds the movement, the low one
   places its onset and end); runs closer than :attr:`WindowSettings.merge_gap_s` are merged
   and runs shorter than :attr:`WindowSettings.min_cycle_s` dropped. The low threshold is
   raised to four times the median of ``d`` over the frames below ``split·p`` (the pauses:
   the noise of the kinematics at rest) where that is higher, the noise taking it at most
   to ``high·p/2``, so that noise in a pause is not taken for movement (on the noise-free
   synthetic truth it stays ``low·p``);
3. a run holding several repetitions without a pause is split at the deepest frame of each
   interior valley where ``d < split·p`` (three squats in a row dip back towards standing);
   a piece that does not itself reach ``high·p`` is not a repetition and is dropped;
4. the *movement window* runs from the first cycle's onset to the last cycle's end.

A heel raise held on the toes stays far from the rest pose during the hold, so the hold is
inside its cycle, as it should be (the force-depression condition of the protocol).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from histact.errors import HistactError


@dataclass(frozen=True)
class WindowSettings:
    """Thresholds of the window detection (fractions of the peak deviation, seconds)."""

    low: float = 0.05
    high: float = 0.20
    split: float = 0.25
    rest_s: float = 0.2
    min_cycle_s: float = 0.2
    merge_gap_s: float = 0.05
    signal: str = "principal"  # or "norm" (module docstring, step 1)


#: The one default of every detection threshold.
DEFAULT_WINDOW_SETTINGS = WindowSettings()
#: Window names a comparison can be taken over.
WINDOWS = ("movement", "trial")
#: The deviation signals of step 1 (module docstring).
SIGNALS = ("principal", "norm")


@dataclass(frozen=True, eq=False)
class TrialWindows:
    """Frame windows of one trial: ``movement`` and each of ``cycles`` as (first, last) frame
    indices, inclusive; ``deviation`` the signal they were found on (rad)."""

    time: np.ndarray
    movement: tuple[int, int]
    cycles: tuple[tuple[int, int], ...]
    deviation: np.ndarray
    settings: WindowSettings = DEFAULT_WINDOW_SETTINGS

    def mask(self, window: str | int = "movement") -> np.ndarray:
        """Boolean frame mask of ``"movement"``, ``"trial"`` or cycle number ``k`` (0-based)."""
        mask = np.zeros(self.time.size, dtype=bool)
        if window == "trial":
            mask[:] = True
        elif window == "movement":
            mask[self.movement[0] : self.movement[1] + 1] = True
        elif isinstance(window, int | np.integer) and 0 <= window < len(self.cycles):
            first, last = self.cycles[window]
            mask[first : last + 1] = True
        else:
            last = len(self.cycles) - 1
            raise ValueError(f"no window {window!r} (movement, trial, or cycle 0..{last})")
        return mask

    def record(self) -> dict:
        """JSON-ready: the windows in seconds and the thresholds used."""

        def span(first: int, last: int) -> list[float]:
            return [float(self.time[first]), float(self.time[last])]

        return {
            "movement_s": span(*self.movement),
            "cycles_s": [span(*c) for c in self.cycles],
            "settings": {
                "low": self.settings.low,
                "high": self.settings.high,
                "split": self.settings.split,
                "rest_s": self.settings.rest_s,
                "min_cycle_s": self.settings.min_cycle_s,
                "merge_gap_s": self.settings.merge_gap_s,
                "signal": self.settings.signal,
            },
            "signal": (
                "the rotational coordinates' deviation from the rest pose along the trial's "
                "first principal direction (rad)"
                if self.settings.signal == "principal"
                else "norm of the rotational coordinates' deviation from the rest pose (rad)"
            ),
        }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) frame of every run of True."""
    padded = np.concatenate(([False], mask, [False])).astype(np.int8)
    edges = np.diff(padded)
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _split_run(deviation: np.ndarray, first: int, last: int, level: float) -> list[tuple[int, int]]:
    """Split a run at the deepest frame of every interior valley below ``level``."""
    inner = deviation[first : last + 1] < level
    cuts = []
    for a, b in _runs(inner):
        if a == 0 or b == inner.size - 1:
            continue  # a valley at the run's edge is its onset or end, not a pause
        cuts.append(first + a + int(np.argmin(deviation[first + a : first + b + 1])))
    pieces, start = [], first
    for cut in cuts:
        pieces.append((start, cut))
        start = cut + 1
    pieces.append((start, last))
    return pieces


def deviation_signal(deviations: np.ndarray, signal: str = "principal") -> np.ndarray:
    """Step 1 of the module docstring on frames × coordinates ``deviations`` from the rest
    pose: their size along the first right singular vector (``principal``), or their norm."""
    deviations = np.asarray(deviations, dtype=float)
    one_way = signal == "norm" or deviations.shape[1] == 1 or not np.any(deviations)
    if one_way or not np.all(np.isfinite(deviations)):  # NaN: the norm's NaN is refused
        return np.linalg.norm(deviations, axis=1)
    _, _, vt = np.linalg.svd(deviations, full_matrices=False)
    return np.abs(deviations @ vt[0])


def detect_windows(
    time, q, settings: WindowSettings = DEFAULT_WINDOW_SETTINGS, source=None
) -> TrialWindows:
    """Movement and cycle windows of a trial from its rotational coordinates ``q`` (frames ×
    coordinates, rad; see the module docstring). Raises :class:`HistactError` naming
    ``source`` when nothing moves."""
    if settings.signal not in SIGNALS:
        raise HistactError(
            source, f"window signal must be one of {', '.join(SIGNALS)}, not {settings.signal!r}"
        )
    time = np.asarray(time, dtype=float)
    q = np.asarray(q, dtype=float).reshape(time.size, -1)
    rest = q[time <= time[0] + settings.rest_s]
    deviation = deviation_signal(q - np.median(rest, axis=0), settings.signal)
    peak = float(deviation.max()) if deviation.size else 0.0
    if not peak > 0 or not np.isfinite(peak):
        raise HistactError(source, "the coordinates do not move: no movement window")
    step = float(np.median(np.diff(time))) if time.size > 1 else 1.0
    paused = deviation[deviation < settings.split * peak]
    noise = float(np.median(paused)) if paused.size else 0.0
    low = max(settings.low * peak, min(4.0 * noise, 0.5 * settings.high * peak))
    runs = [r for r in _runs(deviation > low)]
    merged: list[tuple[int, int]] = []
    for first, last in runs:
        if merged and time[first] - time[merged[-1][1]] <= settings.merge_gap_s + 1e-9:
            merged[-1] = (merged[-1][0], last)
        else:
            merged.append((first, last))
    cycles = []
    for first, last in merged:
        if deviation[first : last + 1].max() <= settings.high * peak:
            continue
        for a, b in _split_run(deviation, first, last, settings.split * peak):
            long_enough = (b - a) * step >= settings.min_cycle_s - 1e-9
            if long_enough and deviation[a : b + 1].max() > settings.high * peak:
                cycles.append((int(a), int(b)))
    if not cycles:
        raise HistactError(source, "no movement window found in the coordinates")
    return TrialWindows(
        time=time,
        movement=(cycles[0][0], cycles[-1][1]),
        cycles=tuple(cycles),
        deviation=deviation,
        settings=settings,
    )


def rotational_columns(model, names) -> list[int]:
    """Indices, in ``names``, of the model's rotational coordinates (windows use only angles:
    radians and metres do not add up)."""
    rotational = {c.name for c in model.coordinates if c.motion_type == "rotational"}
    return [i for i, name in enumerate(names) if name in rotational]
