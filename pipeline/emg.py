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


def normalization(envelopes: Mapping[str, np.ndarray], channels: Sequence[str]) -> Normalization:
    """Min and max per channel over every trial's envelope (step 4); ``envelopes`` {trial name:
    samples × channels}. A channel whose range is zero cannot be normalized: an error."""
    names = list(envelopes)
    lows = np.array([envelopes[name].min(axis=0) for name in names])
    highs = np.array([envelopes[name].max(axis=0) for name in names])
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

    The EMG channels are ``settings.channels`` or, when that is empty, those of the first trial
    that map to a muscle (names of ``model_muscles`` included; side-less ones on
    ``settings.side``); every trial must have all of them."""
    if not analog:
        raise HistactError(None, "no analog trials given")
    sources = dict(sources or {})
    names = list(analog)
    channels = settings.channels or emg_channels(
        analog[names[0]],
        muscle_map,
        sources.get(names[0]),
        model_muscles=model_muscles,
        side=settings.side,
    )
    envelopes = {
        name: envelope(analog[name], channels, settings, sources.get(name)) for name in names
    }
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


def unusable_channels(
    analog: Mapping[str, TimeSeriesTable],
    envelopes: Mapping[str, np.ndarray],
    channels: Sequence[str],
    saturated_fraction: float,
) -> dict[str, str]:
    """{channel: why} of the channels that are flat or saturated over the trials (see the
    module docstring)."""
    raw = np.concatenate(
        [np.column_stack([analog[n].column(c) for c in channels]) for n in envelopes]
    )
    low, high = raw.min(axis=0), raw.max(axis=0)
    tolerance = 1e-6 * (high - low)
    at_rail_count = ((raw <= low + tolerance) | (raw >= high - tolerance)).sum(axis=0)
    at_rail = at_rail_count / raw.shape[0]
    lows = np.min([e.min(axis=0) for e in envelopes.values()], axis=0)
    highs = np.max([e.max(axis=0) for e in envelopes.values()], axis=0)
    why = {}
    for j, channel in enumerate(channels):
        if not highs[j] - lows[j] > MIN_RANGE:
            why[channel] = f"flat (raw values {low[j]:g} to {high[j]:g} over every trial)"
        elif at_rail[j] > saturated_fraction and at_rail_count[j] >= MIN_RAIL_SAMPLES:
            why[channel] = (
                f"saturated ({100 * at_rail[j]:.1f}% of its samples at its extremes "
                f"{low[j]:g} or {high[j]:g}; more than {100 * saturated_fraction:g}%)"
            )
    return why
