"""Surface EMG made from the truth: raw analog channels (V, 1 kHz) whose processing (seed 001
section 2.2, :mod:`histact.emg`) recovers the activation, with the errors a lab has.

For each channel (``L_Sol`` records ``soleus_l``, ...; :data:`histact.subjects.cohort.EMG_MUSCLES`):

``x(t) = g·[u(t + d)·c(t) + f·u_n(t + d)·c_n(t)] + g·ε·(w(t) + h(t)) + o``

- ``u`` the muscle's excitation (the truth's activation through Thelen's activation dynamics
  inverted, clipped to [0, 1]), linearly interpolated to the analog rate and **advanced by the
  electromechanical delay** ``d`` (``emd_ms``): the EMG leads the excitation that drives the
  muscle, so the EMG at ``t − d`` goes with the activation at ``t``;
- ``c`` the muscle's carrier: Gaussian noise shaped like surface EMG, power spectrum
  ``P(f) ∝ f_h⁴ f² / ((f² + f_l²)(f² + f_h²)²)`` (Shwedyk, Balasubramanian & Scott 1977;
  f_l = 60 Hz, f_h = 120 Hz, peak near 80 Hz), band-limited to 20-450 Hz (the amplifier:
  4th-order Butterworth magnitude) and scaled to unit RMS over the trial (FFT shaping);
- **crosstalk** ``f`` (``crosstalk``): the neighbour muscle's own source (its excitation and
  carrier) seen by this electrode (Sol in MedGas, MedGas in Sol, Sol in TibAnt, vastus
  intermedius in RecFem);
- ``g`` the electrode gain (V at full excitation), the subject's per channel; the MVIC trials'
  target muscles reach only the subject's ``mvic_share`` of full activation (the **MVIC gain
  error**: normalized EMG overstates the activation by its inverse);
- the **noise floor** ``w``: white Gaussian noise in the same 20-450 Hz band, unit RMS, and
  **mains hum** ``h``: 50 Hz with its third harmonic at a third of the amplitude, unit peak,
  both scaled by ``ε = emg_noise``; ``o`` the amplifier's DC offset.

Every random number comes from ``numpy.random.default_rng([seed, subject, trial, 1])``.
"""

from __future__ import annotations

import numpy as np

from histact.subjects.cohort import EMG_CHANNELS, Subject, channel_muscles

ANALOG_RATE_HZ = 1000.0
EMG_BAND_HZ = (20.0, 450.0)
SPECTRUM_LOW_HZ = 60.0
SPECTRUM_HIGH_HZ = 120.0
MAINS_HZ = 50.0


def _band_gain(frequency: np.ndarray) -> np.ndarray:
    """|H(f)| of a 4th-order Butterworth band-pass (20-450 Hz), as an analog prototype."""
    low, high = EMG_BAND_HZ
    with np.errstate(divide="ignore"):
        highpass = 1.0 / np.sqrt(1.0 + (low / np.maximum(frequency, 1e-12)) ** 8)
    lowpass = 1.0 / np.sqrt(1.0 + (frequency / high) ** 8)
    return highpass * lowpass


def shaped_noise(rng: np.random.Generator, samples: int, count: int, spectrum: bool = True):
    """``count`` columns of unit-RMS Gaussian noise: sEMG-shaped (``spectrum``) or white,
    band-limited to 20-450 Hz."""
    white = rng.standard_normal((samples, count))
    frequency = np.fft.rfftfreq(samples, 1.0 / ANALOG_RATE_HZ)
    gain = _band_gain(frequency)
    if spectrum:
        fl, fh = SPECTRUM_LOW_HZ, SPECTRUM_HIGH_HZ
        power = fh**4 * frequency**2 / ((frequency**2 + fl**2) * (frequency**2 + fh**2) ** 2)
        gain = gain * np.sqrt(power)
    shaped = np.fft.irfft(np.fft.rfft(white, axis=0) * gain[:, None], n=samples, axis=0)
    return shaped / np.sqrt(np.mean(shaped**2, axis=0))


def synthesize_emg(
    rng: np.random.Generator,
    subject: Subject,
    muscle_names: tuple[str, ...],
    frame_time: np.ndarray,
    excitation: np.ndarray,
    analog_time: np.ndarray,
    *,
    emd_ms: float,
    crosstalk: float,
    noise: float,
) -> np.ndarray:
    """Raw EMG (samples × channels, V) in :data:`EMG_CHANNELS` order (module docstring)."""
    samples = analog_time.size
    sources = sorted({m for c in EMG_CHANNELS for m in channel_muscles(c)})
    carriers = dict(zip(sources, shaped_noise(rng, samples, len(sources)).T, strict=True))
    floor = shaped_noise(rng, samples, len(EMG_CHANNELS), spectrum=False)
    phases = rng.uniform(0.0, 2.0 * np.pi, (len(EMG_CHANNELS), 2))
    shifted = analog_time + emd_ms / 1000.0
    u = np.clip(excitation, 0.0, 1.0)

    def source(muscle: str) -> np.ndarray:
        column = u[:, muscle_names.index(muscle)]
        return np.interp(shifted, frame_time, column) * carriers[muscle]

    emg = np.empty((samples, len(EMG_CHANNELS)))
    for k, channel in enumerate(EMG_CHANNELS):
        own, neighbour = channel_muscles(channel)
        hum = (
            np.sin(2 * np.pi * MAINS_HZ * analog_time + phases[k, 0])
            + np.sin(2 * np.pi * 3 * MAINS_HZ * analog_time + phases[k, 1]) / 3.0
        )
        gain = subject.emg_gain_volts[channel]
        signal = source(own) + crosstalk * source(neighbour)
        emg[:, k] = gain * (signal + noise * (floor[:, k] + hum))
        emg[:, k] += subject.emg_offset_volts[channel]
    return emg


__all__ = ["ANALOG_RATE_HZ", "EMG_BAND_HZ", "shaped_noise", "synthesize_emg"]
