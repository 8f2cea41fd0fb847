"""EMG processing (seed 001, section 2.2): rectify, zero-phase 2nd-order Butterworth, normalize."""

from __future__ import annotations

import json

import numpy as np
import pytest

from histact.cli import main
from histact.emg import EmgSettings, envelope, process_trials
from histact.emg_bounds import load_muscle_map
from histact.errors import HistactError
from histact.io.sto import read_sto, write_sto
from histact.subjects.cohort import EMG_CHANNELS, channel_muscles
from histact.subjects.emg import ANALOG_RATE_HZ
from histact.subjects.synthetic import Timing, synthesize_subject
from histact.tables import TimeSeriesTable

RATE = 1000.0


QUICK_MVIC = Timing(0.3, 0.3, 0.6, 0.3, 0.3, 1, 0.3)
TRIALS = {  # trial name -> the key the tests use
    "heel_raise_01": "heel_raise",
    "squat_01": "squat",
    "mvic_plantarflexion": "mvic_plantarflexion",
    "mvic_dorsiflexion": "mvic_dorsiflexion",
    "mvic_knee_extension": "mvic_knee_extension",
}


@pytest.fixture(scope="module")
def subject_trials():
    """One synthetic subject's movement and MVIC trials (one cycle each, at the protocol's
    pace): raw EMG tables and, per channel, the truth's activation of its muscle (frames) and
    the electromechanical delay."""
    data = synthesize_subject(
        1,
        trials=tuple(TRIALS),
        timings={
            "heel_raise_01": Timing(1.0, 1.0, 3.0, 1.0, 0.0, 1, 1.0),
            "squat_01": Timing(1.0, 1.5, 0.0, 1.5, 0.0, 1, 1.0),
            **{name: QUICK_MVIC for name in TRIALS if name.startswith("mvic")},
        },
    )
    analog, truth = {}, {}
    muscles = data.model.muscle_names
    for trial in data.trials:
        key = TRIALS[trial.name]
        analog[key] = TimeSeriesTable(
            time=trial.analog_time, labels=EMG_CHANNELS, data=trial.emg, name="analog"
        )
        columns = [muscles.index(channel_muscles(c)[0]) for c in EMG_CHANNELS]
        truth[key] = (trial.point_time, trial.activation[:, columns])
    delay = data.record["emg"]["electromechanical_delay_ms"] / 1000.0
    return analog, truth, delay


def table(values, rate=RATE, labels=("R_TA",)):
    values = np.asarray(values, dtype=float).reshape(len(values), -1)
    return TimeSeriesTable(time=np.arange(len(values)) / rate, labels=labels, data=values)


def test_normalized_emg_tracks_the_true_activation(subject_trials):
    """The synthetic EMG is the truth's excitation advanced by the electromechanical delay,
    with crosstalk, noise and an MVIC gain error: processed, moved back by the delay, every
    channel whose muscle works (activation range > 0.05) follows the activation (r > 0.9) and
    stays below its MVIC level (normalized < 1 in the movements)."""
    analog, truth, delay = subject_trials
    processed = process_trials(analog, load_muscle_map())
    assert processed.normalization.channels == EMG_CHANNELS
    for movement in ("heel_raise", "squat"):
        time, activation = truth[movement]
        emg = processed.trials[movement]
        inside = (time > delay) & (time < time[-1] - delay)
        assert emg.data.max() < 1.0
        for k, channel in enumerate(EMG_CHANNELS):
            if np.ptp(activation[:, k]) < 0.05:
                continue
            aligned = np.interp(time, emg.time + delay, emg.data[:, k])
            assert np.corrcoef(aligned[inside], activation[inside, k])[0, 1] > 0.9, channel


def test_every_channel_spans_zero_to_one_over_the_trials_and_the_maximum_is_an_mvic(
    subject_trials,
):
    analog, _, _ = subject_trials
    processed = process_trials(analog, load_muscle_map())
    stacked = np.vstack([t.data for t in processed.trials.values()])
    np.testing.assert_allclose(stacked.min(axis=0), 0.0, atol=1e-15)
    np.testing.assert_allclose(stacked.max(axis=0), 1.0, rtol=1e-14)
    target = {"Sol": "plantarflexion", "MedGas": "plantarflexion", "TibAnt": "dorsiflexion"}
    for channel, trial in zip(EMG_CHANNELS, processed.normalization.maximum_trial, strict=True):
        muscle = channel.split("_", 1)[1]
        if muscle in target:
            assert trial == f"mvic_{target[muscle]}", channel


def test_forward_backward_second_order_filter_halves_the_power_at_the_cutoff():
    # A positive signal (rectifying changes nothing) with a 3 Hz ripple: zero-phase filtering
    # squares |H|, so the ripple leaves at |H(3 Hz)|² = 1/2 of its amplitude, in phase.
    time = np.arange(20_000) / RATE
    ripple = 0.5 * np.sin(2 * np.pi * 3.0 * time)
    out = envelope(table(1.0 + ripple), ["R_TA"], EmgSettings(remove_offset=False))[:, 0]
    middle = slice(5_000, 15_000)
    amplitude = np.linalg.lstsq(
        np.column_stack([np.sin(2 * np.pi * 3 * time), np.cos(2 * np.pi * 3 * time)])[middle],
        out[middle] - 1.0,
        rcond=None,
    )[0]
    assert amplitude[0] == pytest.approx(0.25, rel=2e-3)  # in phase: zero phase lag
    assert abs(amplitude[1]) < 1e-3 * 0.25
    # A 30 Hz ripple is almost gone: (1 + (30/3)^4)^-1 ≈ 1e-4 of it remains.
    fast = envelope(
        table(1.0 + 0.5 * np.sin(2 * np.pi * 30 * time)), ["R_TA"], EmgSettings(remove_offset=False)
    )[middle, 0]
    assert np.ptp(fast) < 2 * 0.5 * 2e-4


def test_offset_is_removed_before_rectifying():
    time = np.arange(4_000) / RATE
    burst = np.sin(2 * np.pi * 80 * time) * (time > 2.0)
    with_offset = envelope(table(burst + 0.3), ["R_TA"])
    without = envelope(table(burst), ["R_TA"])
    # Removing the mean takes the 0.3 V offset away; only the mean of the burst shifts it.
    assert np.abs(with_offset - without).max() < 1e-12
    kept = envelope(table(burst + 0.3), ["R_TA"], EmgSettings(remove_offset=False))
    assert kept[:1500].mean() == pytest.approx(0.3, rel=1e-3)


def test_bad_emg_is_refused_with_the_reason():
    with pytest.raises(HistactError, match="constant rate"):
        envelope(
            TimeSeriesTable(
                time=np.r_[0.0, 0.001, 0.003, 0.004], labels=("R_TA",), data=np.ones((4, 1))
            ),
            ["R_TA"],
        )
    with pytest.raises(HistactError, match="has no channel"):
        envelope(table(np.ones(1000)), ["L_Sol"])
    with pytest.raises(HistactError, match="missing samples"):
        envelope(table(np.r_[np.ones(999), np.nan]), ["R_TA"])
    with pytest.raises(HistactError, match="Nyquist"):
        envelope(table(np.ones(1000), rate=5.0), ["R_TA"])
    with pytest.raises(HistactError, match="flat"):
        process_trials({"a": table(np.ones(1000))}, load_muscle_map())
    with pytest.raises(HistactError, match="no analog channel is an EMG channel"):
        process_trials({"a": table(np.ones(1000), labels=("Fx1",))}, load_muscle_map())


def test_cli_writes_each_trial_and_the_normalization_record(subject_trials, tmp_path):
    analog, _, _ = subject_trials
    inputs = []
    for name in ("heel_raise", "mvic_plantarflexion"):
        folder = tmp_path / "in" / name
        write_sto(folder / "analog.sto", analog[name])
        inputs.append(str(folder))
    out = tmp_path / "emg"
    assert main(["emg", *inputs, "--out", str(out)]) == 0
    record = json.loads((out / "emg.json").read_text())
    assert record["settings"]["cutoff_hz"] == 3.0 and record["settings"]["order"] == 2
    assert record["stage"] == "emg" and record["results"]["channels"]["R_Sol"] == "soleus_r"
    assert record["inputs"]["trials"]["heel_raise"]["path"].endswith("heel_raise/analog.sto")
    heel = read_sto(out / "heel_raise" / "emg.sto")
    assert heel.labels == EMG_CHANNELS
    assert heel.data.shape == (analog["heel_raise"].time.size, len(EMG_CHANNELS))
    assert heel.time[1] - heel.time[0] == pytest.approx(1 / ANALOG_RATE_HZ)
    assert record["results"]["normalization"]["R_Sol"]["max_trial"] == "mvic_plantarflexion"


def test_cli_bad_trial_exits_2_and_writes_nothing(tmp_path, capsys):
    good = tmp_path / "good"
    write_sto(good / "analog.sto", table(np.sin(np.arange(2000) / 7.0)))
    out = tmp_path / "emg"
    code = main(["emg", str(good), str(tmp_path / "absent"), "--out", str(out)])
    assert code == 2
    assert "absent" in capsys.readouterr().err
    assert not out.exists()


def _surface_emg(time, rng):
    """Band-limited noise (20-450 Hz) under a slow activation profile: what an electrode
    records, in volts."""
    from scipy.signal import butter as design
    from scipy.signal import sosfiltfilt as zero_phase

    band = design(4, [20.0, 450.0], "bandpass", fs=RATE, output="sos")
    carrier = zero_phase(band, rng.normal(size=time.size))
    profile = 0.2 + 0.8 * np.sin(np.pi * time / time[-1]) ** 2
    return 1e-3 * profile * carrier / carrier.std()


def test_a_notch_removes_mains_hum_before_rectifying():
    """Hum of 50 Hz and its third harmonic, as strong as the EMG: rectified, it raises the
    envelope everywhere (by 27 % of its mean, measured); notched out at 50 and 150 Hz first,
    the envelope is the clean one's within 3 % on average and 7 % at worst (the notches also
    take the EMG's own power at those frequencies)."""
    time = np.arange(6_000) / RATE
    clean = _surface_emg(time, np.random.default_rng(5))
    hum = clean.std() * (np.sin(2 * np.pi * 50 * time) + 0.3 * np.sin(2 * np.pi * 150 * time))
    reference = envelope(table(clean), ["R_TA"])[:, 0]
    middle = slice(500, -500)

    def errors(settings):
        out = envelope(table(clean + hum), ["R_TA"], settings)[:, 0]
        difference = np.abs(out - reference)[middle]
        return difference.mean() / reference[middle].mean(), difference.max() / reference.max()

    mean, worst = errors(EmgSettings())  # the paper's processing keeps the hum's level
    assert mean > 0.2 and worst > 0.25
    mean, worst = errors(EmgSettings(notch_hz=(50.0, 150.0)))
    assert mean < 0.03 and worst < 0.07


def test_a_high_pass_removes_movement_artefacts_before_rectifying():
    """A 2 Hz movement artefact as large as the EMG itself: without a high-pass the envelope
    follows the artefact's rectified swing; with 20 Hz it is the clean envelope within 5 % of
    its peak (the high-pass also takes the EMG's own power just above 20 Hz)."""
    time = np.arange(6_000) / RATE
    clean = _surface_emg(time, np.random.default_rng(6))
    artefact = 2.0 * clean.std() * np.sin(2 * np.pi * 2.0 * time)
    reference = envelope(table(clean), ["R_TA"], EmgSettings(highpass_hz=20.0))[:, 0]
    middle = slice(500, -500)

    def error(settings):
        out = envelope(table(clean + artefact), ["R_TA"], settings)[:, 0]
        return np.abs(out - reference)[middle].max() / reference.max()

    assert error(EmgSettings()) > 0.5
    assert error(EmgSettings(highpass_hz=20.0)) < 0.05
    # the steps are SciPy's own, in order: offset, high-pass, notch, rectify, low-pass
    from scipy.signal import butter as design
    from scipy.signal import filtfilt, iirnotch, sosfiltfilt

    settings = EmgSettings(highpass_hz=20.0, notch_hz=(50.0,))
    x = clean + artefact
    x = sosfiltfilt(design(2, 20.0, "highpass", fs=RATE, output="sos"), x - x.mean())
    x = filtfilt(*iirnotch(50.0, 30.0, fs=RATE), x)
    expected = sosfiltfilt(design(2, 3.0, "lowpass", fs=RATE, output="sos"), np.abs(x))
    out = envelope(table(clean + artefact), ["R_TA"], settings)[:, 0]
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (EmgSettings(highpass_hz=600.0), "high-pass cut-off 600 Hz is not below the Nyquist"),
        (EmgSettings(notch_hz=(50.0, 500.0)), "notch 500 Hz is not below the Nyquist"),
    ],
)
def test_filter_frequencies_above_nyquist_are_refused(settings, message):
    with pytest.raises(HistactError, match=message):
        envelope(table(np.ones(4_000)), ["R_TA"], settings)


def _same_table(a, b) -> None:
    assert a.labels == b.labels and a.name == b.name and a.in_degrees == b.in_degrees
    assert a.header == b.header
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.data, b.data)  # NaN where NaN


@pytest.mark.parametrize(
    "labels", [("R_TA", "L_Sol"), ("RT TIB.ANT.", "LT SOLEUS")], ids=["v1", "spaced-v3"]
)
def test_emg_sto_is_read_from_its_binary_copy_while_the_two_agree(tmp_path, labels):
    """The EMG stage writes emg.npz beside each emg.sto: read_emg gives read_sto's table to
    the bit from it (a left-out NaN channel included), and parses the text once the file is
    not the one the copy was made of."""
    from histact.io.sto import read_sto
    from histact.stages import emg as emg_stage

    rng = np.random.default_rng(9)
    t = np.arange(4000) / RATE
    raw = TimeSeriesTable(time=t, labels=labels, data=rng.normal(size=(4000, 2)))
    one_flat = np.column_stack([raw.data[:, 0], np.zeros(4000)])
    flat = TimeSeriesTable(time=t, labels=labels, data=one_flat)
    for name, analog in (("moving", raw), ("flat_channel", flat)):
        result = emg_stage.run(emg_stage.EmgInputs({"squat_01": analog}))
        result.write(tmp_path / name)
        sto = tmp_path / name / "squat_01" / "emg.sto"
        assert (sto.parent / "emg.npz").is_file()
        parsed = read_sto(sto)
        _same_table(emg_stage.read_emg(sto), parsed)
        if name == "flat_channel":
            assert np.isnan(parsed.data[:, 1]).all()  # left out: NaN, written as version 3
    sto = tmp_path / "moving" / "squat_01" / "emg.sto"
    before = read_sto(sto)
    text = sto.read_text(encoding="utf-8")
    sto.write_text(text.replace("\t0.", "\t1.", 1), encoding="utf-8")  # edited by hand
    edited = emg_stage.read_emg(sto)
    _same_table(edited, read_sto(sto))  # the text, not the copy
    assert not np.array_equal(edited.data, before.data)


def test_a_trial_without_a_channel_has_it_as_nan_and_the_others_are_normalized_without_it(
    caplog,
):
    """A sensor off for one trial: that trial's column is NaN (left out there, with a
    warning), the channel is normalized over the trials that have it, exactly as if the
    trial had not been given for it, and the other channels are as with every trial whole.
    A channel only the second trial holds is an EMG channel too."""
    import logging

    rng = np.random.default_rng(12)
    t = np.arange(3000) / RATE

    def trial(labels, scale=1.0):
        return TimeSeriesTable(
            time=t, labels=labels, data=scale * rng.normal(size=(3000, len(labels)))
        )

    mvic = trial(("R_TA", "R_Sol"), 3.0)
    squat = trial(("R_TA", "R_Sol", "L_TA"))
    squat_without_sol = TimeSeriesTable(time=t, labels=("R_TA", "L_TA"),
                                        data=squat.data[:, [0, 2]])  # fmt: skip
    muscle_map = load_muscle_map()
    with caplog.at_level(logging.WARNING, logger="histact.emg"):
        processed = process_trials({"mvic": mvic, "squat": squat_without_sol}, muscle_map)
    assert processed.normalization.channels == ("R_TA", "R_Sol", "L_TA")
    assert any("R_Sol not in trial squat" in r.message for r in caplog.records)
    assert any("L_TA not in trial mvic" in r.message for r in caplog.records)
    sol = processed.trials["squat"].labels.index("R_Sol")
    assert np.isnan(processed.trials["squat"].data[:, sol]).all()
    sol_only = TimeSeriesTable(time=t, labels=("R_Sol",), data=mvic.data[:, [1]])
    alone = process_trials({"mvic": sol_only}, muscle_map)
    np.testing.assert_allclose(  # the filter on fewer columns: the last bits may differ
        processed.trials["mvic"].column("R_Sol"), alone.trials["mvic"].column("R_Sol"),
        rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    whole = process_trials({"mvic": mvic, "squat": squat}, muscle_map)
    for name in ("mvic", "squat"):
        np.testing.assert_array_equal(
            processed.trials[name].column("R_TA"), whole.trials[name].column("R_TA")
        )
    assert np.isnan(processed.trials["mvic"].column("L_TA")).all()
    np.testing.assert_allclose(np.nanmax(processed.trials["squat"].column("L_TA")), 1.0)


def test_a_channel_named_in_the_settings_that_no_trial_has_is_refused():
    t = np.arange(3000) / RATE
    trial = TimeSeriesTable(time=t, labels=("R_TA",), data=np.random.default_rng(1).normal(
        size=(3000, 1)))  # fmt: skip
    with pytest.raises(
        HistactError, match=r"no trial has the EMG channel\(s\) R_Sol \(columns: R_TA\)"
    ):
        process_trials({"squat": trial}, load_muscle_map(), EmgSettings(channels=("R_TA", "R_Sol")))
    with pytest.raises(HistactError, match="no analog channel is an EMG channel"):
        process_trials({"squat": TimeSeriesTable(time=t, labels=("Trigger",), data=trial.data)},
                       load_muscle_map())  # fmt: skip
