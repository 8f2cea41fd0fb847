"""Coordinate trajectories made differentiable as OpenSim's InverseDynamicsTool makes them.

:func:`smooth_coordinates` takes sampled coordinates (frames × coordinates) and returns their
values, speeds and accelerations (a :class:`CoordinateMotion`) at the sample times, by the
steps of OpenSim 4.6's ``InverseDynamicsTool::run`` (opensim-core
``OpenSim/Tools/InverseDynamicsTool.cpp``):

1. optional low-pass filter (``lowpass_cutoff_frequency_for_coordinates``):
   ``Storage::pad(size/2)`` reflects and negates each column about its end values
   (``Signal::Pad``: the value and slope at the ends are kept), the time column too; then
   ``Storage::lowpassIIR``: if the padded times are not uniform (mean step − smallest step >
   machine epsilon), the data are first resampled at the smallest step with degree-5 splines
   (``Storage::resample``: a natural quintic interpolating spline, sampled at ``t0, t0+dt,
   ...`` accumulated in floating point, as ``GCVSplineSet::constructStorage`` does); then
   ``Signal::LowpassIIR``: a 3rd-order Butterworth low-pass (bilinear transform with
   pre-warping) run forward and backward (zero phase), each pass starting from the first
   three samples copied unchanged;
2. ``GCVSplineSet(5, coordinates)`` with error variance 0: for every coordinate the natural
   quintic spline that interpolates the (filtered, padded) samples (Woltring's GCVSPL with
   ``VAR = 0``: knots at the samples, 3rd and 4th derivatives zero at the ends). Speeds and
   accelerations are its first and second derivatives. Here it is
   :func:`scipy.interpolate.make_interp_spline` with ``k=5`` and those end conditions, which
   is the same spline (checked against OpenSim's ``GCVSplineSet`` to ~1e-11 relative in
   ``tests/test_motion.py``).

OpenSim evaluates the result at the sample times of its (possibly resampled) storage; here
it is evaluated at the original sample times (or at ``output_times``), so on uniformly sampled
data the two agree sample for sample, and on resampled data they are the same curves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline
from scipy.signal import lfilter, lfiltic

#: OpenSim's ``GCVSplineSet`` degree for coordinates in the InverseDynamicsTool.
SPLINE_DEGREE = 5
#: ``SimTK::Eps``: the tolerance of ``Storage::lowpassIIR``'s "is the sampling uniform" test.
UNIFORM_TOLERANCE = np.finfo(float).eps
#: ``Storage::MAX_RESAMPLE_SIZE``.
MAX_RESAMPLE_SIZE = 100_000
#: At least this many samples are needed (six coefficients of a quintic).
MIN_FRAMES = 6


@dataclass(frozen=True, eq=False)
class CoordinateMotion:
    """Coordinates with their speeds and accelerations, all frames × coordinates (SI: rad,
    rad/s, rad/s² for rotational coordinates; m, m/s, m/s² for translational ones).

    ``lowpass_hz`` is the cut-off asked for (None: no filter), ``applied_lowpass_hz`` the one
    used (OpenSim lowers a cut-off at or above half the sampling rate to 0.49 × the rate);
    ``resampled`` says whether the padded data were resampled to a uniform step before the
    filter, ``sample_interval`` is the step the filter used. ``rotational`` (optional mask over
    the coordinate columns) is kept so that the motion can be written in degrees.
    """

    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    lowpass_hz: float | None = None
    applied_lowpass_hz: float | None = None
    resampled: bool = False
    sample_interval: float | None = None
    rotational: np.ndarray | None = None
    padding: int = 0
    method: str = "natural quintic interpolating spline (OpenSim GCVSplineSet(5), variance 0)"
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        shape = self.q.shape
        if self.qdot.shape != shape or self.qddot.shape != shape:
            raise ValueError("q, qdot and qddot must have the same shape")
        if shape[0] != self.time.shape[0]:
            raise ValueError(f"{self.time.shape[0]} times for {shape[0]} frames")
        for array in (self.time, self.q, self.qdot, self.qddot):
            array.flags.writeable = False

    def parameters(self) -> dict[str, Any]:
        """What was done to the coordinates, for the record written beside the results."""
        return {
            "lowpass_hz": self.lowpass_hz,
            "applied_lowpass_hz": self.applied_lowpass_hz,
            "lowpass_filter": None
            if self.lowpass_hz is None
            else "3rd-order Butterworth IIR, forward and backward (OpenSim Signal::LowpassIIR)",
            "padding_samples_each_end": self.padding,
            "resampled_before_filter": self.resampled,
            "sample_interval_s": self.sample_interval,
            "derivatives": self.method,
        }


def natural_spline(time, values, degree: int = SPLINE_DEGREE) -> BSpline:
    """The natural interpolating spline of odd ``degree`` through ``(time, values)`` (values
    frames × columns or frames): OpenSim's ``GCVSpline`` with error variance 0.

    A natural spline of degree 2m−1 has its derivatives m … 2m−2 zero at both ends (for the
    quintic: the 3rd and 4th).
    """
    time = np.asarray(time, dtype=float)
    values = np.asarray(values, dtype=float)
    if degree % 2 == 0 or degree < 1:
        raise ValueError(f"degree must be odd and positive, not {degree}")
    half = (degree + 1) // 2
    if degree == 1:
        return make_interp_spline(time, values, k=1, axis=0)
    zero = np.zeros(values.shape[1:])
    ends = [(order, zero) for order in range(half, degree)]
    return make_interp_spline(time, values, k=degree, bc_type=(ends, ends), axis=0)


def opensim_pad(values: np.ndarray, pad: int) -> np.ndarray:
    """``Signal::Pad``: prepend and append ``pad`` samples reflected and negated about the end
    values (``2·x[0] − x[pad−i]`` before, ``2·x[n−1] − x[n−2−i]`` after), along axis 0."""
    if pad == 0:
        return values
    n = values.shape[0]
    if pad > n - 1:
        raise ValueError(f"pad {pad} needs at least {pad + 1} samples, not {n}")
    before = 2.0 * values[0] - values[pad:0:-1]
    after = 2.0 * values[-1] - values[-2 : -2 - pad : -1]
    return np.concatenate([before, values, after], axis=0)


def opensim_lowpass_iir(values: np.ndarray, sample_interval: float, cutoff_hz: float):
    """``Signal::LowpassIIR`` on every column of ``values`` (frames × columns).

    3rd-order Butterworth low-pass by the bilinear transform with pre-warping
    (``wa = tan(π·fc·T)``), applied forward, then on the reversed output, reversed back.
    Each pass copies its first three input samples to the output and runs the recursion from
    the fourth, exactly as OpenSim does. Returns ``(filtered, cutoff_used)``; a cut-off at or
    above half the sampling rate is lowered to 0.49 × the rate, as OpenSim does.
    """
    rate = 1.0 / sample_interval
    if cutoff_hz >= 0.5 * rate:
        cutoff_hz = 0.49 * rate
    wa = np.tan(2.0 * np.pi * cutoff_hz * sample_interval / 2.0)
    wa2, wa3 = wa * wa, wa * wa * wa
    denominator = (wa + 1.0) * (wa2 + wa + 1.0)
    numerator = np.array([1.0, 3.0, 3.0, 1.0]) * wa3 / denominator
    feedback = np.array(
        [
            1.0,
            (3 * wa3 + 2 * wa2 - 2 * wa - 3) / denominator,
            (3 * wa3 - 2 * wa2 - 2 * wa + 3) / denominator,
            (wa - 1) * (wa2 - wa + 1) / denominator,
        ]
    )

    def one_pass(signal: np.ndarray) -> np.ndarray:
        out = np.empty_like(signal)
        out[:3] = signal[:3]
        # The state after samples 0..2 with outputs equal to inputs, then the recursion.
        state = np.stack(
            [
                lfiltic(numerator, feedback, signal[2::-1, j], signal[2::-1, j])
                for j in range(signal.shape[1])
            ],
            axis=1,
        )
        out[3:], _ = lfilter(numerator, feedback, signal[3:], axis=0, zi=state)
        return out

    columns = values.reshape(values.shape[0], -1)
    forward = one_pass(columns)
    backward = one_pass(forward[::-1])[::-1]
    return backward.reshape(values.shape), cutoff_hz


def _uniform_resample(time: np.ndarray, values: np.ndarray):
    """``Storage::lowpassIIR``'s resampling: if the steps are not uniform, the natural quintic
    spline of the data sampled at the smallest step from the first time, the times accumulated
    as ``x += dt`` (``GCVSplineSet::constructStorage``). Returns (time, values, dt, resampled).
    """
    steps = np.diff(time)
    dt_min = float(steps.min())
    mean_step = (time[-1] - time[0]) / (time.size - 1)
    if mean_step - dt_min <= UNIFORM_TOLERANCE:
        return time, values, dt_min, False
    if (time[-1] - time[0]) / dt_min > MAX_RESAMPLE_SIZE:
        dt_min = (time[-1] - time[0]) / MAX_RESAMPLE_SIZE
    count = int(np.floor((time[-1] - time[0]) / dt_min)) + 2
    grid = np.cumsum(np.concatenate([[time[0]], np.full(count, dt_min)]))
    grid = grid[grid <= time[-1]]
    spline = natural_spline(time, values, SPLINE_DEGREE)
    return grid, spline(grid), dt_min, True


def fitted_samples(time: np.ndarray, values: np.ndarray, lowpass_hz: float | None):
    """The samples the coordinate spline interpolates (steps 1 of the module docstring):
    ``(time, values, applied_cutoff, resampled, sample_interval, pad)``, the input itself
    when ``lowpass_hz`` is None or negative."""
    if lowpass_hz is None or lowpass_hz < 0:
        return time, values, None, False, None, 0
    pad = time.size // 2  # InverseDynamicsTool: pad(getSize()/2)
    fit_time = opensim_pad(time, pad)
    fit_values = opensim_pad(values, pad)
    fit_time, fit_values, interval, resampled = _uniform_resample(fit_time, fit_values)
    fit_values, applied = opensim_lowpass_iir(fit_values, interval, float(lowpass_hz))
    return fit_time, fit_values, applied, resampled, interval, pad


def smooth_coordinates(
    time,
    Q,
    *,
    lowpass_hz: float | None = None,
    rotational=None,
    output_times=None,
) -> CoordinateMotion:
    """Values, speeds and accelerations of sampled coordinates, as OpenSim's
    InverseDynamicsTool computes them (see the module docstring for every step).

    ``time`` (frames,) strictly increasing, s; ``Q`` frames × coordinates (SI). ``lowpass_hz``:
    the tool's ``lowpass_cutoff_frequency_for_coordinates`` (None or negative: no filter; zero
    or not finite is an error, where OpenSim would return a meaningless filtered signal).
    ``rotational``: optional boolean mask over the columns, kept in the result. The result is
    evaluated at ``output_times`` (default: ``time``), which must lie within the data.
    Raises ValueError for malformed input (too few frames, non-increasing times, NaN).
    """
    time = np.asarray(time, dtype=float).reshape(-1)
    values = np.asarray(Q, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != time.size:
        raise ValueError(f"Q shape {values.shape} does not match {time.size} times")
    if time.size < MIN_FRAMES:
        raise ValueError(f"at least {MIN_FRAMES} frames are needed, not {time.size}")
    if not np.all(np.isfinite(time)) or np.any(np.diff(time) <= 0.0):
        raise ValueError("times must be finite and strictly increasing")
    if not np.all(np.isfinite(values)):
        bad = np.flatnonzero(~np.isfinite(values).all(axis=0))
        raise ValueError(f"coordinate columns {bad.tolist()} hold NaN or infinite values")
    evaluate_at = time if output_times is None else np.asarray(output_times, dtype=float)
    if evaluate_at.size and (
        evaluate_at.min() < time[0] - 1e-12 or evaluate_at.max() > time[-1] + 1e-12
    ):
        raise ValueError("output times must lie within the data's time range")
    if lowpass_hz is not None and (lowpass_hz == 0 or not np.isfinite(lowpass_hz)):
        raise ValueError(f"low-pass cut-off {lowpass_hz} Hz: give a positive frequency or None")
    mask = None if rotational is None else np.asarray(rotational, dtype=bool).reshape(-1)
    if mask is not None and mask.size != values.shape[1]:
        raise ValueError(f"rotational has {mask.size} entries for {values.shape[1]} columns")

    fit_time, fit_values, applied, resampled, interval, pad = fitted_samples(
        time, values, lowpass_hz
    )
    spline = natural_spline(fit_time, fit_values, SPLINE_DEGREE)
    return CoordinateMotion(
        time=evaluate_at.copy(),
        q=spline(evaluate_at),
        qdot=spline(evaluate_at, 1),
        qddot=spline(evaluate_at, 2),
        lowpass_hz=None if lowpass_hz is None or lowpass_hz < 0 else float(lowpass_hz),
        applied_lowpass_hz=applied,
        resampled=resampled,
        sample_interval=interval,
        rotational=None if mask is None else mask.copy(),
        padding=pad,
    )
