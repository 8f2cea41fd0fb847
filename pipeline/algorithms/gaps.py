"""Missing marker data before inverse kinematics (the missing-data policy, docs/architecture.md).

- :func:`fill_gaps`: a marker missing for a run of frames between two frames where it is
  present (a *gap*) is filled by a cubic spline through every frame where that marker is
  present (``scipy.interpolate.CubicSpline``, not-a-knot ends, each axis), as motion-capture
  software's "spline fill" does, when the gap lasts at most ``max_gap_s``: ``n`` missing
  frames last ``n / rate`` s. Longer gaps, and missing runs at the start or end of the trial
  (which a fill would extrapolate), stay missing: inverse kinematics skips the marker in those
  frames (OpenSim's ``InverseKinematicsSolver`` does the same for a NaN marker).
- :func:`frames_with_too_few_markers`: the frames in which fewer than ``min_markers`` of the
  tracked markers are present (after the fill): they cannot fix the pose and are left out of
  the solve, and listed.

A marker is present in a frame when all three of its coordinates are finite.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from histact.tables import MarkerTable


@dataclass(frozen=True)
class GapReport:
    """What :func:`fill_gaps` did: per marker the number of gaps filled and of frames filled,
    and the gaps left (``(marker, first time, last time)`` of each missing run left, s)."""

    filled: dict[str, tuple[int, int]]
    left: tuple[tuple[str, float, float], ...]

    @property
    def frames_filled(self) -> int:
        return sum(frames for _, frames in self.filled.values())

    def as_dict(self) -> dict:
        return {
            "filled": {name: {"gaps": g, "frames": f} for name, (g, f) in self.filled.items()},
            "left_missing": [
                {"marker": name, "from_s": start, "to_s": end} for name, start, end in self.left
            ],
        }


def missing_runs(missing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The runs of True in a 1-D boolean array: (first indices, one past the last indices)."""
    edges = np.diff(np.r_[0, missing.astype(np.int8), 0])
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def fill_gaps(
    markers: MarkerTable, max_gap_s: float, only: tuple[str, ...] | None = None
) -> tuple[MarkerTable, GapReport]:
    """``markers`` with every interior gap of at most ``max_gap_s`` filled by a cubic spline
    (see the module docstring), and the report. ``only``: the markers to fill (default all);
    ``max_gap_s`` 0 fills nothing."""
    from scipy.interpolate import CubicSpline

    positions = markers.positions
    present = np.isfinite(positions).all(axis=2)
    n_frames = len(markers.time)
    longest = max_gap_s * markers.rate * (1 + 1e-9)  # frames
    filled: dict[str, tuple[int, int]] = {}
    left: list[tuple[str, float, float]] = []
    out = positions
    for j, name in enumerate(markers.labels):
        if present[:, j].all() or (only is not None and name not in only):
            continue
        starts, ends = missing_runs(~present[:, j])
        interior = (starts > 0) & (ends < n_frames)
        fill = interior & (ends - starts <= longest) & (present[:, j].sum() >= 2)
        for start, end in zip(starts[~fill], ends[~fill], strict=True):
            left.append((name, float(markers.time[start]), float(markers.time[end - 1])))
        if not fill.any():
            continue
        known = np.flatnonzero(present[:, j])
        spline = CubicSpline(markers.time[known], positions[known, j, :], axis=0)
        frames = np.concatenate(
            [np.arange(s, e) for s, e in zip(starts[fill], ends[fill], strict=True)]
        )
        if out is positions:
            out = positions.copy()
        out[frames, j, :] = spline(markers.time[frames])
        filled[name] = (int(fill.sum()), int(frames.size))
    table = markers if out is positions else replace(markers, positions=out)
    return table, GapReport(filled, tuple(left))


def frames_with_too_few_markers(
    markers: MarkerTable, tracked: tuple[str, ...], min_markers: int
) -> np.ndarray:
    """Indices of the frames in which fewer than ``min_markers`` of ``tracked`` are present."""
    columns = [markers.labels.index(name) for name in tracked if name in markers.labels]
    if not columns:
        return np.zeros(0, dtype=int)
    present = np.isfinite(markers.positions[:, columns, :]).all(axis=2).sum(axis=1)
    return np.flatnonzero(present < min_markers)


def select_frames(markers: MarkerTable, keep: np.ndarray) -> MarkerTable:
    """The frames ``keep`` (indices or a mask) of ``markers``."""
    return replace(
        markers,
        time=markers.time[keep],
        frame_numbers=markers.frame_numbers[keep],
        positions=markers.positions[keep],
    )


def time_spans(time: np.ndarray, frames: np.ndarray) -> list[tuple[float, float]]:
    """Runs of consecutive frame indices as (first, last) times, s."""
    if frames.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(frames) > 1)
    firsts = np.r_[frames[0], frames[breaks + 1]]
    lasts = np.r_[frames[breaks], frames[-1]]
    return [(float(time[a]), float(time[b])) for a, b in zip(firsts, lasts, strict=True)]
