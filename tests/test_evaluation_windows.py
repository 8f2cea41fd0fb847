"""Movement and cycle windows from the kinematics (histact.evaluation.windows)."""

import numpy as np
import pytest

from histact.errors import HistactError
from histact.evaluation.windows import WindowSettings, detect_windows

RATE = 100.0


def bumps(spans, duration=8.0, depth=0.6, hold=()):
    """A knee angle (rad) with a raised-cosine dip of ``depth`` over each (start, end) s."""
    time = np.arange(round(duration * RATE) + 1) / RATE
    angle = np.zeros_like(time)
    for start, end in spans:
        inside = (time >= start) & (time <= end)
        angle[inside] = (
            depth * 0.5 * (1 - np.cos(2 * np.pi * (time[inside] - start) / (end - start)))
        )
    return time, angle


def frames(time, first, last):
    return float(time[first]), float(time[last])


def test_three_separate_cycles_and_the_movement_window():
    time, angle = bumps([(1.0, 2.0), (2.5, 3.5), (4.0, 5.0)])
    noise = np.random.default_rng(1).normal(0, 0.002, time.size)
    q = np.column_stack([angle + noise, 0.5 * angle])
    windows = detect_windows(time, q)
    assert len(windows.cycles) == 3
    # Onset/end where the deviation passes 5 % of the peak: 0.5(1 - cos 2πs) = 0.05 at
    # s = 0.0718 of each 1 s cycle.
    onset = np.arccos(1 - 2 * 0.05) / (2 * np.pi)
    for (first, last), (start, end) in zip(
        windows.cycles, [(1, 2), (2.5, 3.5), (4, 5)], strict=True
    ):
        a, b = frames(time, first, last)
        assert abs(a - (start + onset)) <= 0.02 and abs(b - (end - onset)) <= 0.02
    a, b = frames(time, *windows.movement)
    assert abs(a - (1 + onset)) <= 0.02 and abs(b - (5 - onset)) <= 0.02
    mask = windows.mask("movement")
    assert mask.sum() == windows.movement[1] - windows.movement[0] + 1
    assert windows.mask("trial").all()
    assert windows.mask(1).sum() == windows.cycles[1][1] - windows.cycles[1][0] + 1


def test_back_to_back_repetitions_are_split_at_the_valley():
    # Three squats without a pause: the angle returns to 10 % of its depth between them.
    time = np.arange(601) / RATE
    phase = np.clip((time - 1.0) / 3.0, 0, 1)
    angle = np.where((time > 1.0) & (time < 4.0), 0.1 + 0.9 * np.sin(3 * np.pi * phase) ** 2, 0.0)
    angle[(time > 1.0) & (time < 4.0)] *= np.minimum(1, 20 * np.minimum(phase, 1 - phase))[
        (time > 1.0) & (time < 4.0)
    ]
    windows = detect_windows(time, angle[:, None])
    assert len(windows.cycles) == 3
    cuts = [frames(time, *c)[1] for c in windows.cycles[:2]]
    assert cuts == pytest.approx([2.0, 3.0], abs=0.015)


def test_a_held_pose_stays_inside_its_cycle():
    # Heel raise: up in 0.5 s, held 3 s, down in 0.5 s.
    time = np.arange(701) / RATE
    angle = np.interp(time, [0, 1.0, 1.5, 4.5, 5.0, 7.0], [0, 0, 0.3, 0.3, 0, 0])
    windows = detect_windows(time, angle[:, None])
    assert len(windows.cycles) == 1
    a, b = frames(time, *windows.cycles[0])
    assert a == pytest.approx(1.0 + 0.05 * 0.5, abs=0.011)
    assert b == pytest.approx(5.0 - 0.05 * 0.5, abs=0.011)
    # A low threshold set above high/2 is the user's (the noise rule only raises it).
    higher = detect_windows(time, angle[:, None], WindowSettings(low=0.15))
    assert frames(time, *higher.cycles[0])[0] == pytest.approx(1.0 + 0.15 * 0.5, abs=0.011)


def test_short_blips_are_not_cycles_and_still_trials_are_refused():
    time, angle = bumps([(1.0, 2.0)])
    angle[500:505] = 0.5  # 50 ms spike
    windows = detect_windows(time, angle[:, None], WindowSettings(min_cycle_s=0.2))
    assert len(windows.cycles) == 1
    with pytest.raises(HistactError, match="do not move"):
        detect_windows(time, np.zeros((time.size, 2)), source="x.mot")


def noisy_heel_raises(seed=3):
    """Three held heel raises (up 0.5 s, held 3 s, down 0.5 s, 1.5 s apart) in the two ankle
    angles (0.35 rad), on 20 angles that all carry about 1° of slow noise (white noise through
    a 0.2 s moving average, as IK of skin markers gives at rest)."""
    time = np.arange(round(19.0 * RATE) + 1) / RATE
    onsets = (1.5, 7.5, 13.5)
    knots_t, knots_a = [0.0], [0.0]
    for t0 in onsets:
        knots_t += [t0, t0 + 0.5, t0 + 3.5, t0 + 4.0]
        knots_a += [0.0, 0.35, 0.35, 0.0]
    knots_t.append(time[-1])
    knots_a.append(0.0)
    angle = np.interp(time, knots_t, knots_a)
    rng = np.random.default_rng(seed)
    kernel = np.ones(20) / 20
    noise = np.column_stack(
        [np.convolve(rng.normal(0, 1, time.size), kernel, "same") for _ in range(20)]
    )
    noise *= np.radians(1.0) / noise.std(axis=0)
    q = noise.copy()
    q[:, 0] += angle
    q[:, 1] += 0.8 * angle
    return time, q, onsets


def test_noisy_kinematics_cycles_follow_the_movement_not_the_noise():
    """On 20 noisy angles the norm of the deviation sits at the low threshold in every pause:
    its cycles run from pause to pause (or a spurious one is added). Along the principal
    direction, with the low threshold above the pauses' noise, the three raises are found
    with their onsets and ends within 0.15 s, and so of one length to 5 %."""
    time, q, onsets = noisy_heel_raises()
    windows = detect_windows(time, q)
    assert len(windows.cycles) == 3
    lengths = []
    for (first, last), t0 in zip(windows.cycles, onsets, strict=True):
        a, b = frames(time, first, last)
        assert abs(a - t0) <= 0.15 and abs(b - (t0 + 4.0)) <= 0.15, (a, b, t0)
        lengths.append(b - a)
    assert max(lengths) / min(lengths) < 1.05
    assert windows.record()["settings"]["signal"] == "principal"
    by_norm = detect_windows(time, q, WindowSettings(signal="norm"))
    spans = [frames(time, *c) for c in by_norm.cycles]
    if len(spans) == 3:  # then misplaced
        assert max(abs(a - t0) for (a, _), t0 in zip(spans, onsets, strict=True)) > 0.3
    with pytest.raises(HistactError, match="window signal must be one of"):
        detect_windows(time, q, WindowSettings(signal="pca"))


def test_a_piece_of_a_split_run_that_never_reaches_the_high_threshold_is_no_cycle():
    """A squat, then the angle stays at 12 % of its depth with a dip to 5 % (a shuffle after
    the trial): the split at the dip leaves a tail below the high threshold, not a cycle."""
    time = np.arange(801) / RATE
    angle = np.interp(time, [0, 1.0, 2.0, 3.0, 3.2, 5.0, 5.2, 6.0, 8.0],
                      [0, 0, 0.6, 0.072, 0.072, 0.072, 0.03, 0.072, 0.072])  # fmt: skip
    windows = detect_windows(time, angle[:, None])
    assert len(windows.cycles) == 1
    a, _ = frames(time, *windows.cycles[0])
    # Most frames below split·p sit at 12 %: the low threshold rises to its cap, high·p/2 =
    # 10 % of the peak, reached 0.1 s into the 1 s descent.
    assert a == pytest.approx(1.0 + 0.10 * 1.0, abs=0.011)
