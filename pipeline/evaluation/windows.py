"""Movement and cycle windows from the kinematics: where a trial moves, not its quiet standing.

The reference study (Kosterina et al. 2013, seed 001, section 2.5) takes the RMSE over "every
attempt"; a synthetic or lab trial also holds quiet standing before and after the movement,
where EMG and activations both sit near their floor and dilute any difference. Windows are
found from the joint angles alone (never from the EMG or activations being compared):

1. the *deviation* ``d(t) = ‖q(t) − q_rest‖`` (rad) over the rotational coordinates given,
   ``q_rest`` the median pose over the first :attr:`WindowSettings.rest_s` seconds (the trial
   starts at rest, as the study protocol does);
2. with ``p = max d``, a *cycle* is a run of frames with ``d > low·p`` that reaches
   ``d > high·p`` somewhere (hysteresis: the high threshold finds the movement, the low one
   places its onset and end); runs closer than :attr:`WindowSettings.merge_gap_s` are merged
   and runs shorter than :attr:`WindowSettings.min_cycle_s` dropped;
3. a run holding several repetitions without a pause is split at the deepest frame of each
   interior valley where ``d < split·p`` (three squats in a row dip back towards standing);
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


#: The one default of every detection threshold.
DEFAULT_WINDOW_SETTINGS = WindowSettings()
#: Window names a comparison can be taken over.
WINDOWS = ("movement", "trial")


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
            },
            "signal": "norm of the rotational coordinates' deviation from the rest pose (rad)",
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


def detect_windows(
    time, q, settings: WindowSettings = DEFAULT_WINDOW_SETTINGS, source=None
) -> TrialWindows:
    """Movement and cycle windows of a trial from its rotational coordinates ``q`` (frames ×
    coordinates, rad; see the module docstring). Raises :class:`HistactError` naming
    ``source`` when nothing moves."""
    time = np.asarray(time, dtype=float)
    q = np.asarray(q, dtype=float).reshape(time.size, -1)
    rest = q[time <= time[0] + settings.rest_s]
    deviation = np.linalg.norm(q - np.median(rest, axis=0), axis=1)
    peak = float(deviation.max()) if deviation.size else 0.0
    if not peak > 0 or not np.isfinite(peak):
        raise HistactError(source, "the coordinates do not move: no movement window")
    step = float(np.median(np.diff(time))) if time.size > 1 else 1.0
    runs = [r for r in _runs(deviation > settings.low * peak)]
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
            if (b - a) * step >= settings.min_cycle_s - 1e-9:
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
