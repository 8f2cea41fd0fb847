"""EMG processing: raw analog EMG to the normalized envelopes that bound static optimization.

Kosterina et al. (2013, seed 001) section 2.2: EMG sampled at 1000 Hz, "filtered using a
bidirectional second order Butterworth filter with a cutoff frequency of 3 Hz", then "normalized
from zero to one based on the minimum and maximum values for that muscle during the MVIC and the
performed movements". The steps here, per channel:

1. remove the channel's mean over the trial (the amplifier offset; optional, recorded);
   optionally (not the paper's) high-pass the raw EMG (``highpass_hz``: movement artefacts,
   baseline drift) and notch out mains hum (``notch_hz``: 50 or 60 Hz and harmonics), each
   forward and backward (zero phase);
2. full-wave rectify, ``|x|``;
3. low-pass with a second-order Butterworth filter run forward and backward
   (``scipy.signal.sosfiltfilt``: zero phase; the forward-backward pass squares the magnitude
   response, so the envelope is 6 dB, not 3 dB, down at the cutoff; the paper's wording is kept
   and the cutoff is a parameter);
4. normalize: ``(e − min) / (max − min)`` with min and max of the envelope over every trial given
   together (the MVIC trials and the movements of one subject).

A channel that cannot be normalized is reported (a warning and the record's ``left_out``) and
left out: its column of every trial's ``emg.sto`` is NaN, so it bounds no muscle
(:func:`histact.emg_bounds.emg_activation_bounds`) and is compared with none. Such a channel is
*flat* (its envelope's range over the trials is at most :data:`MIN_RANGE`: a disconnected
electrode, a dead amplifier) or *saturated* (more than ``EmgSettings.saturated_fraction`` of
its raw samples, and :data:`MIN_RAIL_SAMPLES` or more, at its largest or smallest value:
clipped at the amplifier's rail). If every channel is left out, the stage stops.

Which analog channels are EMG comes from the muscle map (:mod:`histact.emg_bounds`): the
channels whose labels map to a model muscle, or an explicit list.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt, iirnotch, sosfiltfilt

from histact.emg_bounds import MuscleMap
from histact.errors import HistactError
from histact.stages.emg import EmgSettings
from histact.tables import TimeSeriesTable

PathLike = str | os.PathLike[str]

#: The quality factor of the mains notch (``EmgSettings.notch_hz``): its -3 dB width is the
#: frequency over 30 (1.7 Hz at 50 Hz).
NOTCH_QUALITY = 30.0

#: Below this range (max − min) a channel cannot be normalized: it carries no signal.
MIN_RANGE = 1e-12

#: A saturated channel has at least this many samples at its extremes (a short clean trial has
#: two, its largest and its smallest).
MIN_RAIL_SAMPLES = 10

log = logging.getLogger(__name__)


def sampling_rate(table: TimeSeriesTable, source: PathLike | None = None) -> float:
    """The constant sampling rate of ``table`` (Hz); an error when times are not uniform."""
    time = np.asarray(table.time, dtype=float)
    if time.size < 2:
        raise HistactError(source, "needs two or more rows of EMG")
    step = np.diff(time)
    if np.any(step <= 0):
        raise HistactError(source, "times must be strictly increasing")
    mean_step = (time[-1] - time[0]) / (time.size - 1)
    if np.max(np.abs(step - mean_step)) > 1e-6 * max(mean_step, 1e-12) + 1e-9:
        raise HistactError(source, "EMG must be sampled at a constant rate (times are uneven)")
    return 1.0 / mean_step


def emg_channels(
    table: TimeSeriesTable,
    muscle_map: MuscleMap,
    source: PathLike | None = None,
    *,
    model_muscles=(),
    side: str | None = None,
) -> tuple[str, ...]:
    """The columns of ``table`` whose labels map to a model muscle through ``muscle_map``
    (:meth:`~histact.emg_bounds.MuscleMap.muscle_for_channel`: also labels that are names of
    ``model_muscles``, and side-less labels on ``side``)."""
    channels = tuple(
        label
        for label in table.labels
        if muscle_map.muscle_for_channel(label, model_muscles=model_muscles, side=side)
    )
    if not channels:
        raise HistactError(
            source,
            f"no analog channel is an EMG channel of the muscle map {muscle_map.source or ''}"
            f" (columns: {', '.join(table.labels) or 'none'})",
        )
    return channels


def envelope(
    table: TimeSeriesTable,
    channels: Sequence[str],
    settings: EmgSettings = EmgSettings(),
    source: PathLike | None = None,
) -> np.ndarray:
    """Steps 1–3 for ``channels`` of ``table``: samples × channels, in the channels' units."""
    rate = sampling_rate(table, source)
    nyquist = rate / 2.0
    named = [("cutoff", settings.cutoff_hz)]
    if settings.highpass_hz is not None:
        named.append(("high-pass cut-off", settings.highpass_hz))
    named += [("notch", f) for f in settings.notch_hz]
    for what, frequency in named:
        if frequency >= nyquist:
            raise HistactError(
                source,
                f"the {what} {frequency:g} Hz is not below the Nyquist frequency {nyquist:g} Hz",
            )
    missing = [c for c in channels if c not in table.labels]
    if missing:
        raise HistactError(source, f"has no channel(s) {', '.join(missing)}")
    raw = np.column_stack([np.asarray(table.column(c), dtype=float) for c in channels])
    bad = [c for c, ok in zip(channels, np.all(np.isfinite(raw), axis=0), strict=True) if not ok]
    if bad:
        raise HistactError(source, f"EMG channel(s) {', '.join(bad)} have missing samples")
    # sosfiltfilt pads by 3 × the filter length by default; a trial must be longer than that.
    sos = butter(int(settings.order), settings.cutoff_hz, btype="lowpass", fs=rate, output="sos")
    pad = 3 * (2 * len(sos) + 1)
    if raw.shape[0] <= pad:
        raise HistactError(source, f"has {raw.shape[0]} samples; the filter needs more than {pad}")
    if settings.remove_offset:
        raw = raw - raw.mean(axis=0)
    if settings.highpass_hz is not None:
        high = butter(int(settings.order), settings.highpass_hz, "highpass", fs=rate, output="sos")
        raw = sosfiltfilt(high, raw, axis=0)
    for frequency in settings.notch_hz:  # iirnotch: the standard 2nd-order notch, Q = f0 / width
        b, a = iirnotch(frequency, NOTCH_QUALITY, fs=rate)
        raw = filtfilt(b, a, raw, axis=0)
    rectified = np.abs(raw)
    return sosfiltfilt(sos, rectified, axis=0)


@dataclass(frozen=True)
class Normalization:
    """Per channel, the envelope's minimum and maximum over the trials, and where each was."""

    channels: tuple[str, ...]
    minimum: np.ndarray
    maximum: np.ndarray
    minimum_trial: tuple[str, ...]
    maximum_trial: tuple[str, ...]

    def apply(self, values: np.ndarray) -> np.ndarray:
        """``(e − min) / (max − min)``: 0..1 over the trials the normalization came from."""
        return (values - self.minimum) / (self.maximum - self.minimum)

    def record(self) -> dict:
        return {
            channel: {
                "min": float(self.minimum[j]),
                "max": float(self.maximum[j]),
                "min_trial": self.minimum_trial[j],
                "max_trial": self.maximum_trial[j],
            }
            for j, channel in enumerate(self.channels)
        }


def _column_extreme(envelope: np.ndarray, pick, empty: float) -> np.ndarray:
    """``pick`` (np.min, np.max) of each column, ``empty`` for a column that is NaN (the
    trial has no such channel; a present channel's envelope is finite throughout)."""
    present = ~np.isnan(envelope).all(axis=0)
    out = np.full(envelope.shape[1], empty)
    if present.any():
        out[present] = pick(envelope[:, present], axis=0)
    return out


def normalization(envelopes: Mapping[str, np.ndarray], channels: Sequence[str]) -> Normalization:
    """Min and max per channel over every trial's envelope (step 4); ``envelopes`` {trial name:
    samples × channels}. A channel whose range is zero cannot be normalized: an error."""
    names = list(envelopes)
    # a trial without a channel (its column NaN) is no candidate for its minimum or maximum
    lows = np.array([_column_extreme(envelopes[name], np.min, np.inf) for name in names])
    highs = np.array([_column_extreme(envelopes[name], np.max, -np.inf) for name in names])
    low_at, high_at = lows.argmin(axis=0), highs.argmax(axis=0)
    columns = np.arange(len(channels))
    minimum, maximum = lows[low_at, columns], highs[high_at, columns]
    flat = [c for c, r in zip(channels, maximum - minimum, strict=True) if not r > MIN_RANGE]
    if flat:
        raise HistactError(
            None, f"EMG channel(s) {', '.join(flat)} are flat over every trial given"
        )
    return Normalization(
        channels=tuple(channels),
        minimum=minimum,
        maximum=maximum,
        minimum_trial=tuple(names[i] for i in low_at),
        maximum_trial=tuple(names[i] for i in high_at),
    )


@dataclass(frozen=True)
class ProcessedEmg:
    """Normalized EMG per trial ({trial name: table}), the normalization, the settings and the
    channels left out (flat or saturated, see the module docstring)."""

    trials: dict[str, TimeSeriesTable]
    normalization: Normalization
    settings: EmgSettings
    left_out: dict[str, str] = field(default_factory=dict)  # {channel: why}: NaN columns


def process_trials(
    analog: Mapping[str, TimeSeriesTable],
    muscle_map: MuscleMap,
    settings: EmgSettings = EmgSettings(),
    sources: Mapping[str, PathLike] | None = None,
    *,
    model_muscles=(),
) -> ProcessedEmg:
    """Steps 1–4 for one subject's trials ({trial name: analog table}), normalized together.

    The EMG channels are ``settings.channels`` or, when that is empty, those of the trials
    that map to a muscle (names of ``model_muscles`` included; side-less ones on
    ``settings.side``), in the order the trials first hold them. A trial without one of them
    (a sensor off for that trial) has it as NaN, left out there (no bounds, no comparison),
    with a warning; it is normalized over the trials that have it."""
    if not analog:
        raise HistactError(None, "no analog trials given")
    sources = dict(sources or {})
    names = list(analog)
    channels = tuple(settings.channels) or _mapped_channels(
        analog, muscle_map, sources, model_muscles, settings.side
    )
    absent = [c for c in channels if not any(c in analog[n].labels for n in names)]
    if absent:
        raise HistactError(
            sources.get(names[0]),
            f"no trial has the EMG channel(s) {', '.join(absent)} "
            f"(columns: {', '.join(analog[names[0]].labels) or 'none'})",
        )
    envelopes = {}
    for name in names:
        present = [c for c in channels if c in analog[name].labels]
        missing = [c for c in channels if c not in present]
        if missing:
            log.warning(
                f"EMG channel(s) {', '.join(missing)} not in trial {name}: left out there "
                "(no bounds, no comparison), normalized over the trials that have them"
            )
        full = np.full((len(analog[name].time), len(channels)), np.nan)
        if present:
            columns = [channels.index(c) for c in present]
            full[:, columns] = envelope(analog[name], present, settings, sources.get(name))
        else:  # the rate and span checks all the same
            sampling_rate(analog[name], sources.get(name))
        envelopes[name] = full
    left_out = unusable_channels(analog, envelopes, channels, settings.saturated_fraction)
    if len(left_out) == len(channels):
        raise HistactError(
            None,
            "every EMG channel is flat or saturated, none can be normalized: "
            + "; ".join(f"{c} {why}" for c, why in left_out.items()),
        )
    for channel, why in left_out.items():
        log.warning(f"EMG channel {channel} left out (no bounds, no comparison): {why}")
    kept = [j for j, c in enumerate(channels) if c not in left_out]
    norm = normalization({n: e[:, kept] for n, e in envelopes.items()}, [channels[j] for j in kept])
    trials = {}
    for name in names:
        data = np.full(envelopes[name].shape, np.nan)
        data[:, kept] = norm.apply(envelopes[name][:, kept])
        time = np.asarray(analog[name].time, dtype=float)
        trials[name] = TimeSeriesTable(time=time, data=data, labels=tuple(channels), name="emg")
    return ProcessedEmg(trials=trials, normalization=norm, settings=settings, left_out=left_out)


def _mapped_channels(analog, muscle_map, sources, model_muscles, side) -> tuple[str, ...]:
    """The channels of every trial that map to a muscle (:func:`emg_channels`), in the order
    the trials first hold them; :func:`emg_channels`'s error for the first trial where none
    does."""
    found = dict.fromkeys(
        label
        for table in analog.values()
        for label in table.labels
        if muscle_map.muscle_for_channel(label, model_muscles=model_muscles, side=side)
    )
    if not found:
        first = next(iter(analog))
        emg_channels(
            analog[first], muscle_map, sources.get(first), model_muscles=model_muscles, side=side
        )  # raises its error
    return tuple(found)


def unusable_channels(
    analog: Mapping[str, TimeSeriesTable],
    envelopes: Mapping[str, np.ndarray],
    channels: Sequence[str],
    saturated_fraction: float,
) -> dict[str, str]:
    """{channel: why} of the channels that are flat or saturated over the trials that have
    them (see the module docstring)."""
    why = {}
    for j, channel in enumerate(channels):
        having = [n for n in envelopes if channel in analog[n].labels]
        raw = np.concatenate([np.asarray(analog[n].column(channel), dtype=float) for n in having])
        low, high = raw.min(), raw.max()
        tolerance = 1e-6 * (high - low)
        at_rail_count = int(((raw <= low + tolerance) | (raw >= high - tolerance)).sum())
        at_rail = at_rail_count / raw.size
        lows = min(float(envelopes[n][:, j].min()) for n in having)
        highs = max(float(envelopes[n][:, j].max()) for n in having)
        if not highs - lows > MIN_RANGE:
            why[channel] = f"flat (raw values {low:g} to {high:g} over every trial)"
        elif at_rail > saturated_fraction and at_rail_count >= MIN_RAIL_SAMPLES:
            why[channel] = (
                f"saturated ({100 * at_rail:.1f}% of its samples at its extremes "
                f"{low:g} or {high:g}; more than {100 * saturated_fraction:g}%)"
            )
    return why
