"""Synthetic subjects: the C3D files carry the truth the generator put in, and import gets it
back (markers to float32 storage, 2e-7 m; forces 1e-4 N; centre of pressure 1e-6 m; free
moment 1e-5 N·m). The static trial: quiet standing with both plates carrying the body weight
(ezc3d's own force-plate computation, as OpenSim's C3DFileAdapter uses, within 1 %)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from histact.cli import main
from histact.io.c3d import read_c3d
from histact.io.sto import read_sto
from histact.io.trc import read_trc
from histact.subjects.synthetic import (
    ANALOG_RATE_HZ,
    EMG_CHANNELS,
    GRAVITY,
    MARKERS,
    PLATE_CORNERS_M,
    generate_subjects,
    make_subject,
    synthesize,
    trial_from_truth,
)

TRIALS = (
    "heel_raise_01",
    "squat_01",
    "mvic_plantarflexion",
    "mvic_dorsiflexion",
    "mvic_knee_extension",
    "static_01",
)


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synthetic") / "raw"
    assert main(["subjects", "--out", str(out), "--subjects", "2", "--seed", "7"]) == 0
    return out


def truth_of(generated: Path, name: str, subject: str = "S01") -> dict:
    return json.loads((generated / subject / f"{name}.truth.json").read_text())


def test_files_and_manifest(generated):
    for subject in ("S01", "S02"):
        names = sorted(path.name for path in (generated / subject).iterdir())
        assert names == sorted([f"{t}.c3d" for t in TRIALS] + [f"{t}.truth.json" for t in TRIALS])
        for trial in TRIALS:
            assert (generated / subject / f"{trial}.truth.json").stat().st_size < 20_000
    manifest = json.loads((generated / "subjects.json").read_text())
    assert manifest["seed"] == 7 and sorted(manifest["subjects"]) == ["S01", "S02"]
    assert manifest["subjects"]["S01"]["trials"][0] == "S01/heel_raise_01.c3d"


def test_c3d_is_vicon_style(generated):
    import ezc3d

    c3d = ezc3d.c3d(str(generated / "S01" / "heel_raise_01.c3d"))
    parameters = c3d["parameters"]
    assert parameters["POINT"]["LABELS"]["value"] == list(MARKERS)
    assert parameters["POINT"]["UNITS"]["value"] == ["mm"]
    assert parameters["POINT"]["RATE"]["value"][0] == 100.0
    assert parameters["ANALOG"]["RATE"]["value"][0] == ANALOG_RATE_HZ
    plates = parameters["FORCE_PLATFORM"]
    assert plates["USED"]["value"][0] == 2
    assert plates["TYPE"]["value"].tolist() == [2, 2]
    assert plates["CHANNEL"]["value"].T.tolist() == [[1, 2, 3, 4, 5, 6], [7, 8, 9, 10, 11, 12]]
    assert plates["CORNERS"]["value"].shape == (3, 4, 2)
    assert plates["ORIGIN"]["value"].shape == (3, 2)
    labels = parameters["ANALOG"]["LABELS"]["value"]
    assert labels[:6] == ["Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1"]
    assert labels[12:] == list(EMG_CHANNELS)
    assert parameters["ANALOG"]["UNITS"]["value"][12:] == ["V"] * len(EMG_CHANNELS)


@pytest.mark.parametrize("name", ["heel_raise_01", "squat_01", "static_01"])
def test_import_recovers_markers_forces_and_centre_of_pressure(generated, tmp_path, name):
    truth = trial_from_truth(truth_of(generated, name))
    out = tmp_path / name
    assert main(["import", str(generated / "S01" / f"{name}.c3d"), "--out", str(out),
                 "--frame", "lab"]) == 0  # fmt: skip
    markers = read_trc(out / "markers.trc")
    assert markers.labels == MARKERS and markers.rate == 100.0
    np.testing.assert_allclose(markers.time, truth.point_time, atol=1e-12)
    np.testing.assert_allclose(markers.positions, truth.markers, rtol=0, atol=2e-7)
    grf = read_sto(out / "grf.mot")
    np.testing.assert_allclose(grf.time, truth.analog_time, atol=1e-12)
    for plate in (1, 2):
        columns = {
            "force": [f"{plate}_ground_force_v{a}" for a in "xyz"],
            "centre_of_pressure": [f"{plate}_ground_force_p{a}" for a in "xyz"],
            "free_moment": [f"{plate}_ground_torque_{a}" for a in "xyz"],
        }
        tolerance = {"force": 1e-4, "centre_of_pressure": 1e-6, "free_moment": 1e-5}
        for what, labels in columns.items():
            ours = np.column_stack([grf.column(label) for label in labels])
            expected = getattr(truth, what)[plate - 1]
            np.testing.assert_allclose(ours, expected, rtol=1e-6, atol=tolerance[what])


def test_model_frame_import_puts_the_body_weight_on_y(generated, tmp_path):
    out = tmp_path / "model"
    assert main(["import", str(generated / "S01" / "heel_raise_01.c3d"), "--out", str(out)]) == 0
    record = truth_of(generated, "heel_raise_01")
    grf = read_sto(out / "grf.mot")
    vertical = grf.column("1_ground_force_vy") + grf.column("2_ground_force_vy")
    body_weight = record["subject"]["mass_kg"] * GRAVITY
    assert np.mean(vertical) == pytest.approx(body_weight, rel=1e-3)
    markers = read_trc(out / "markers.trc")
    heel = markers.marker("LHEE")
    assert np.ptp(heel[:, 1]) == pytest.approx(0.05, abs=1e-6)  # the rise is on model Y


def test_heel_raise_and_squat_move_plausibly(generated):
    heel_raise = trial_from_truth(truth_of(generated, "heel_raise_01"))
    z = {label: heel_raise.markers[:, MARKERS.index(label), 2] for label in MARKERS}
    assert z["LHEE"].max() - z["LHEE"][0] == pytest.approx(0.05, abs=1e-9)
    assert z["LHEE"][-1] == pytest.approx(z["LHEE"][0], abs=1e-4)
    assert 0.025 < z["LANK"].max() - z["LANK"][0] < 0.05
    assert abs(z["LTOE"].max() - z["LTOE"][0]) < 0.01  # the foot turns about the toes
    top = np.argmax(z["LHEE"])
    assert heel_raise.point_time[top] == pytest.approx(2.0, abs=0.02)

    squat = trial_from_truth(truth_of(generated, "squat_01"))
    pelvis = squat.markers[:, [MARKERS.index("LASI"), MARKERS.index("RASI")], 2].mean(axis=1)
    assert 0.15 < pelvis[0] - pelvis.min() < 0.35
    knee = squat.markers[:, MARKERS.index("LKNE"), 0]
    assert knee.max() - knee[0] > 0.1  # knees travel forward over the toes
    feet = squat.markers[:, [MARKERS.index(m) for m in ("LHEE", "LTOE", "RANK")], :]
    assert np.ptp(feet, axis=0).max() < 1e-12  # feet stay put
    assert truth_of(generated, "squat_01")["solved"]["shank_peak_rad"] - truth_of(
        generated, "squat_01"
    )["solved"]["thigh_peak_rad"] == pytest.approx(np.pi / 2)


@pytest.mark.parametrize("name", ["heel_raise_01", "squat_01", "static_01"])
def test_ground_reactions_are_plausible(generated, name):
    record = truth_of(generated, name)
    trial = trial_from_truth(record)
    weight = record["subject"]["mass_kg"] * GRAVITY
    vertical = trial.force[:, :, 2]
    assert np.mean(vertical.sum(axis=0)) == pytest.approx(weight, rel=1e-3)
    assert 0.9 * weight < vertical.sum(axis=0).min() < vertical.sum(axis=0).max() < 1.15 * weight
    share = vertical[0] / vertical.sum(axis=0)
    np.testing.assert_allclose(share, record["subject"]["weight_share_left"])
    heel = trial.markers[:, MARKERS.index("LHEE"), 0].min()
    toe = trial.markers[:, MARKERS.index("LTOE"), 0].max()
    for plate in (0, 1):
        cop = trial.centre_of_pressure[plate]
        assert heel < cop[:, 0].min() and cop[:, 0].max() < toe + 0.05  # under the foot
        corners = np.array(PLATE_CORNERS_M[plate])
        assert np.all(cop[:, 1] > corners[:, 1].min()) and np.all(cop[:, 1] < corners[:, 1].max())
        assert np.all(cop[:, 2] == 0.0)


def test_static_trial_stands_quietly_on_both_plates(generated, tmp_path):
    """static_01: 2 s of quiet standing, both plates loaded with the body weight (ezc3d's
    type-2 plate computation, within 1 % at every sample; and through histact import on model
    Y), the centre of pressure under the centre of mass ahead of the ankles, markers still,
    EMG at the quiet-standing baseline; the pose the heel raise starts from."""
    import ezc3d

    record = truth_of(generated, "static_01")
    assert record["movement"] == "static" and record["frames"] == 200
    assert record["timing"]["cycles"] == 0 and record["summary"]["duration_s"] == 2.0
    path = generated / "S01" / "static_01.c3d"
    weight = record["subject"]["mass_kg"] * GRAVITY
    plates = ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]
    assert len(plates) == 2 and all(plate["unit_force"] == "N" for plate in plates)
    vertical = np.array([plate["force"][2] for plate in plates])
    assert vertical.shape == (2, 2000)
    np.testing.assert_allclose(vertical.sum(axis=0), weight, rtol=0.01)
    assert np.all(vertical > 0.4 * weight)  # both feet carry about half of it
    share = record["subject"]["weight_share_left"]
    np.testing.assert_allclose(vertical[0] / vertical.sum(axis=0), share, rtol=1e-4)

    read = read_c3d(path, frame="lab")
    markers = read.markers.positions
    assert markers.shape == (200, len(MARKERS), 3) and np.all(np.isfinite(markers))
    assert np.ptp(markers, axis=0).max() < 0.01  # sway only (a few mm at the head)
    ankle_x = markers[:, MARKERS.index("LANK"), 0]
    ahead = record["parameters"]["com_ahead_of_ankle_m"]
    for plate in plates:  # mm, lab; a still body: the CoP is under the centre of mass
        cop_x = plate["center_of_pressure"][0][::10] / 1000.0
        np.testing.assert_allclose(cop_x - ankle_x, ahead, atol=0.002)

    out = tmp_path / "static"
    assert main(["import", str(path), "--out", str(out)]) == 0  # model frame: Y up
    grf = read_sto(out / "grf.mot")
    vertical_y = grf.column("1_ground_force_vy") + grf.column("2_ground_force_vy")
    np.testing.assert_allclose(vertical_y, weight, rtol=0.01)

    trial = trial_from_truth(record)
    baseline = record["emg"]["baseline_and_gain"]
    for column, channel in enumerate(EMG_CHANNELS):
        level, gain = baseline[channel]
        assert gain == 0.0 and np.all(trial.activation[:, column] == level)
        scale = record["subject"]["emg_max_volts"][channel]
        rms = np.sqrt(np.mean(read.analog.data[:, 12 + column] ** 2)) / scale
        assert rms == pytest.approx(level, rel=0.1)  # a 5 µV floor on ~30-120 µV
    # The quiet standing the heel raise starts from (its first second): the same pose.
    heel_raise = trial_from_truth(truth_of(generated, "heel_raise_01"))
    np.testing.assert_allclose(trial.markers[:90], heel_raise.markers[:90], rtol=0, atol=1e-12)


def test_static_trial_is_deterministic_and_leaves_the_other_trials_alone():
    """The static trial has its own random stream (seed, subject, trial index 6): the same
    seed gives the same EMG, another seed other EMG; the heel raise keeps trial index 1."""
    subject = make_subject(1, seed=3)
    first = synthesize(subject, "static", seed=3)
    again = synthesize(subject, "static", seed=3)
    np.testing.assert_array_equal(first.emg, again.emg)
    assert first.truth["trial_index"] == 6 and first.name == "static_01"
    other = synthesize(subject, "static", seed=4)
    assert not np.allclose(first.emg, other.emg)
    heel_raise = synthesize(subject, "heel_raise", seed=3)
    assert heel_raise.truth["trial_index"] == 1


def test_mvic_plates_are_unloaded_and_read_as_zero(generated):
    trial = read_c3d(generated / "S01" / "mvic_plantarflexion.c3d", frame="lab")
    for plate in trial.plates:
        assert not plate.loaded.any()
        assert np.all(plate.force == 0) and np.all(plate.centre_of_pressure == 0)
        assert np.all(np.isfinite(plate.free_moment)) and np.all(plate.free_moment == 0)


def test_emg_carries_the_activation_envelope(generated):
    record = truth_of(generated, "heel_raise_01")
    trial = trial_from_truth(record)
    read = read_c3d(generated / "S01" / "heel_raise_01.c3d", frame="lab")
    emg = read.analog.data[:, 12:]
    np.testing.assert_allclose(emg, trial.emg, rtol=1e-6, atol=1e-9)  # float32 storage
    window = int(0.2 * ANALOG_RATE_HZ)
    kernel = np.ones(window) / window
    for column, channel in enumerate(EMG_CHANNELS):
        scale = record["subject"]["emg_max_volts"][channel]
        rms = np.sqrt(np.convolve(emg[:, column] ** 2, kernel, mode="same")) / scale
        inner = slice(window, -window)
        expected = trial.activation[inner, column]
        assert np.corrcoef(rms[inner], expected)[0, 1] > 0.9 or np.ptp(expected) < 0.1
        assert np.mean(rms[inner]) == pytest.approx(np.mean(expected), rel=0.1)
    # Calf muscles work in the heel raise, and reach their MVIC level only in the MVIC trial.
    sol = EMG_CHANNELS.index("L_Sol")
    mvic = trial_from_truth(truth_of(generated, "mvic_plantarflexion"))
    assert trial.activation[:, sol].max() < 0.6 < 0.95 < mvic.activation[:, sol].max() <= 1.0


def test_same_seed_same_files_other_seed_other_files(generated, tmp_path):
    again = tmp_path / "again"
    generate_subjects(again, n_subjects=1, seed=7)
    for trial in TRIALS:
        for suffix in (".c3d", ".truth.json"):
            name = f"{trial}{suffix}"
            assert (again / "S01" / name).read_bytes() == (generated / "S01" / name).read_bytes()
    other = tmp_path / "other"
    generate_subjects(other, n_subjects=1, seed=8)
    assert (other / "S01" / "squat_01.c3d").read_bytes() != (
        generated / "S01" / "squat_01.c3d"
    ).read_bytes()
    assert truth_of(other, "squat_01")["subject"] != truth_of(generated, "squat_01")["subject"]


def test_bad_subject_count_is_a_clean_error(tmp_path, capsys):
    assert main(["subjects", "--out", str(tmp_path / "x"), "--subjects", "0"]) == 2
    assert capsys.readouterr().err.strip() == "error: --subjects: must be at least 1, not 0"
    assert not (tmp_path / "x").exists()
