"""Synthetic subjects with a known answer (histact.subjects): the files, and round trips through
the project's own stages that do not trust the generator's code.

One subject, a few trials (one heel raise and one squat cycle at the protocol's pace, short
MVICs, the static trial, a short loaded fast squat), generated once for the module:

- IK (truth model, the C3D's markers with 1 mm of soft-tissue noise) recovers the truth's
  coordinates to 0.5° RMS, marker residuals under 2 mm RMS;
- ID (truth coordinates, the C3D's plates assigned to the feet) recovers the truth's
  generalized forces to 2 % of their peak, pelvis residuals near zero;
- the static trial's plates (ezc3d's own type-2 computation) carry the body weight to 1 %;
  the loaded squat's carry the 40 kg too;
- the processed EMG (seed 001 section 2.2, histact.emg) correlates with the truth's activation,
  the delay removed, at r >= 0.95 with the default noise;
- dF.sto = K_hist·W·A exactly with the files' own W and A; zero under --truth plain;
- the same seed gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from histact.cli import build_parser, main
from histact.errors import HistactError
from histact.io.sto import read_sto
from histact.settings import from_arguments, option_name
from histact.subjects.cohort import EMG_CHANNELS, channel_muscles
from histact.subjects.settings import SubjectsSettings, read_k_hist_file
from histact.subjects.synthetic import TRUTH_FILES, Timing, generate_subjects

GRAVITY = 9.80665
QUICK_MVIC = Timing(0.3, 0.3, 0.6, 0.3, 0.3, 1, 0.3)
TIMINGS = {
    "heel_raise_01": Timing(1.0, 1.0, 3.0, 1.0, 0.0, 1, 1.0),  # one cycle at the protocol's pace
    "squat_01": Timing(1.0, 1.5, 0.0, 1.5, 0.0, 1, 1.0),
    "squat_fast_loaded_01": Timing(0.5, 1.0, 0.0, 1.0, 0.0, 1, 0.5),
    "mvic_plantarflexion": QUICK_MVIC,
    "mvic_dorsiflexion": QUICK_MVIC,
    "mvic_knee_extension": QUICK_MVIC,
}
TRIALS = ("static_01", *TIMINGS)
SETTINGS = SubjectsSettings(subjects=1, seed=3, workers=1)


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synthetic") / "raw"
    generate_subjects(out, SETTINGS, trials=TRIALS, timings=TIMINGS)
    return out


@pytest.fixture(scope="module")
def truth_model(generated):
    from histact.model.osim import load_model

    return load_model(generated / "S01" / "truth" / "model.osim")


@pytest.fixture(scope="module")
def imported(generated, tmp_path_factory):
    """Every trial through histact's C3D reader and importer (model frame)."""
    from histact.importer import import_trial
    from histact.io.c3d import read_c3d

    return {name: import_trial(read_c3d(generated / "S01" / f"{name}.c3d")) for name in TRIALS}


def _truth(generated: Path, trial: str, name: str):
    return read_sto(generated / "S01" / "truth" / trial / name)


def test_cli_options_are_the_settings_fields_and_bad_values_name_the_option(tmp_path, capsys):
    args = build_parser().parse_args(["subjects", "--out", str(tmp_path)])
    assert from_arguments(args, SubjectsSettings) == SubjectsSettings()
    args = build_parser().parse_args(["subjects", "--out", str(tmp_path), "--k-hist", "5"])
    assert from_arguments(args, SubjectsSettings) == SubjectsSettings(k_hist=5.0)
    options = {f.name: option_name(f) for f in dataclasses.fields(SubjectsSettings)}
    assert options["k_hist"] == "--k-hist" and None not in options.values()
    assert main(["subjects", "--out", str(tmp_path / "x"), "--c", "1.5"]) == 2
    assert capsys.readouterr().err.strip() == "error: --c: must be at most 1, not 1.5"
    assert main(["subjects", "--out", str(tmp_path / "x"), "--subjects", "0"]) == 2
    assert "error: --subjects: must be at least 1, not 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # one or the other
        main(["subjects", "--out", str(tmp_path), "--k-hist", "5", "--k-hist-file", "k.toml"])
    assert not (tmp_path / "x").exists()
    with pytest.raises(HistactError, match="truth"):
        SubjectsSettings(truth="bogus")


def test_k_hist_file_per_muscle(tmp_path):
    path = tmp_path / "k.toml"
    path.write_text("default = 5.0\n[muscles]\nsoleus = 12.0\ntib_ant_r = 3\n", encoding="utf-8")
    values = read_k_hist_file(path, ("soleus_r", "soleus_l", "tib_ant_r", "tib_ant_l"), 10.0)
    assert values == {"soleus_r": 12.0, "soleus_l": 12.0, "tib_ant_r": 3.0, "tib_ant_l": 5.0}
    path.write_text("[muscles]\nsoleus_x = 1.0\n", encoding="utf-8")
    with pytest.raises(HistactError, match="soleus_x"):
        read_k_hist_file(path, ("soleus_r",), 10.0)


def test_files_manifest_and_study_config(generated):
    from histact.study import read_config

    folder = generated / "S01"
    assert sorted(p.name for p in folder.glob("*.c3d")) == sorted(f"{t}.c3d" for t in TRIALS)
    for trial in TRIALS:
        written = {p.name for p in (folder / "truth" / trial).iterdir()}
        if trial.startswith("mvic"):
            expected = {"coordinates.mot", "activation.sto", "activation_no_history.sto"}
            assert written == expected | {"excitation.sto"}
        else:
            assert set(TRUTH_FILES) <= written
    assert (folder / "truth" / "squat_fast_loaded_01" / "model.osim").is_file()
    record = json.loads((folder / "truth" / "truth.json").read_text())
    assert record["truth"]["kind"] == "history" and record["truth"]["c"] == 1.0
    assert set(record["truth"]["k_hist_per_muscle_1_per_m"].values()) == {10.0}
    assert record["emg"]["electromechanical_delay_ms"] == 40.0
    assert record["emg"]["channels"]["L_Sol"] == {
        "muscle": "soleus_l",
        "crosstalk_from": "med_gas_l",
    }
    assert "stresses" in record["truth"]["sharing_rule"]
    manifest = json.loads((generated / "subjects.json").read_text())
    assert manifest["seed"] == 3 and list(manifest["subjects"]) == ["S01"]
    assert "K_hist 10 1/m" in manifest["truth"]["line"]
    config = read_config(generated / "study.toml")
    assert config.subjects.source == "folder" and Path(config.resolve(".")) == generated
    assert "heel_raise_01" in config.trials.movements
    assert config.compare.pairs["squat_fast_loaded"] == ("TibAnt", "RecFem")


def test_the_generated_study_runs_the_reference_method_as_the_default_config(generated):
    """The study.toml written beside the subjects resolves every method section (model,
    import, EMG, scale, IK, ID, SO, history, report, run, and the comparison but for its
    pairs) as configs/study_default.toml: a study of the generated folder is the demo's
    method (not the stages' OpenSim defaults: the uniform cost and an unfiltered ID, which it
    ran before); only its subjects, trials and pairs differ."""
    from histact.resources import DEFAULT_STUDY_CONFIG
    from histact.study import read_config

    ours = read_config(generated / "study.toml")
    default = read_config(DEFAULT_STUDY_CONFIG)
    assert ours.so.cost == "volume" and ours.id.lowpass_hz == 6.0
    sections = ("model", "import_", "emg", "scale", "ik", "id", "so", "history", "report", "run")
    for section in sections:
        assert getattr(ours, section) == getattr(default, section), section
    assert dataclasses.replace(ours.compare, pairs={}) == dataclasses.replace(
        default.compare, pairs={}
    )


def test_static_plates_carry_the_body_weight_and_the_loaded_squat_the_load(generated):
    """ezc3d's own type-2 plate computation (as OpenSim's C3DFileAdapter uses): the static
    trial's two plates sum to the body weight within 1 % at every sample, each foot about
    half; the loaded squat's quiet start carries the subject and 2 × 20 kg."""
    import ezc3d

    mass = json.loads((generated / "subjects.json").read_text())["subjects"]["S01"]["mass_kg"]

    def vertical(name):
        c3d = ezc3d.c3d(str(generated / "S01" / f"{name}.c3d"), extract_forceplat_data=True)
        return np.array([plate["force"][2] for plate in c3d["data"]["platform"]])

    static = vertical("static_01")
    np.testing.assert_allclose(static.sum(axis=0), mass * GRAVITY, rtol=0.01)
    assert np.all(static > 0.4 * mass * GRAVITY)
    loaded = vertical("squat_fast_loaded_01")[:, :400].sum(axis=0)  # 0.4 s of quiet standing
    np.testing.assert_allclose(loaded, (mass + 40.0) * GRAVITY, rtol=0.01)


def test_ik_recovers_the_true_coordinates(generated, truth_model, imported):
    """IK on the C3D's markers (1 mm RMS soft-tissue noise) with the truth's model: the
    rotational coordinates within 0.5° RMS of the truth (mtp excepted: no marker sits on the
    toes, so no marker set of this kind sees them), marker residuals under 2 mm RMS."""
    from histact.algorithms.inverse_kinematics import inverse_kinematics

    result = inverse_kinematics(truth_model, imported["squat_01"].markers, time_range=(1.0, 4.0))
    truth = _truth(generated, "squat_01", "coordinates.mot")
    inside = (truth.time >= 1.0 - 1e-9) & (truth.time <= 4.0 + 1e-9)
    seen = [
        i
        for i, name in enumerate(truth_model.coordinate_names)
        if truth_model.rotational[i] and not name.startswith("mtp")
    ]
    error = np.rad2deg(result.Q[:, seen]) - truth.data[inside][:, seen]
    assert np.sqrt(np.mean(error**2)) < 0.5
    assert np.sqrt(np.nanmean(result.marker_errors**2)) < 0.002


@pytest.mark.parametrize("trial", ["heel_raise_01", "squat_01"])
def test_id_recovers_the_true_generalized_forces(generated, truth_model, imported, trial):
    """ID of the truth's coordinates with the C3D's plates (imported, each assigned to the
    foot nearest its centre of pressure) gives the truth's generalized forces within 2 % of
    each one's peak; the pelvis residuals stay under 1 N and 1 N·m."""
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial

    coordinates = _truth(generated, trial, "coordinates.mot")
    result = generalized_forces_for_trial(
        truth_model, coordinates, imported[trial].grf, "auto", lowpass_hz=None
    )
    truth = _truth(generated, trial, "generalized_forces.sto")
    assert result.labels == truth.labels
    peak = np.abs(truth.data).max(axis=0)
    error = np.abs(result.forces - truth.data).max(axis=0)
    moved = peak > 1.0
    assert np.all(error[moved] <= 0.02 * peak[moved])
    residual = result.residual_summary()
    assert residual["residual_force_magnitude_n"]["peak"] < 1.0
    assert residual["residual_moment_magnitude_nm"]["peak"] < 1.0


def test_processed_emg_follows_the_true_activation(generated, imported):
    """Seed 001's processing (histact.emg: rectify, 3 Hz zero-phase, normalize over the MVIC
    and movement trials) of the raw EMG, moved back by the electromechanical delay, correlates
    with the truth's activation at r >= 0.95 for the muscles each movement is compared on."""
    from histact.emg import process_trials
    from histact.emg_bounds import load_muscle_map

    names = ("heel_raise_01", "squat_01", "mvic_plantarflexion", "mvic_dorsiflexion",
             "mvic_knee_extension")  # fmt: skip
    processed = process_trials({n: imported[n].analog for n in names}, load_muscle_map())
    record = json.loads((generated / "S01" / "truth" / "truth.json").read_text())
    delay = record["emg"]["electromechanical_delay_ms"] / 1000.0
    for trial, papers in (("heel_raise_01", ("MedGas", "Sol")), ("squat_01", ("TibAnt", "RecFem"))):
        emg = processed.trials[trial]
        activation = _truth(generated, trial, "activation.sto")
        inside = (activation.time > delay) & (activation.time < activation.time[-1] - delay)
        for channel in (c for c in EMG_CHANNELS if c.split("_", 1)[1] in papers):
            truth = activation.column(channel_muscles(channel)[0])
            aligned = np.interp(activation.time, emg.time + delay, emg.column(channel))
            r = np.corrcoef(aligned[inside], truth[inside])[0, 1]
            assert r >= 0.95, (trial, channel, r)


def test_history_term_is_k_w_a_exactly_and_moves_the_activation(generated):
    for trial in ("heel_raise_01", "squat_01", "squat_fast_loaded_01"):
        work = _truth(generated, trial, "work.sto").data
        activation = _truth(generated, trial, "activation.sto").data
        dF = _truth(generated, trial, "dF.sto").data
        np.testing.assert_array_equal(dF, 10.0 * work * activation)
        no_history = _truth(generated, trial, "activation_no_history.sto").data
        force = _truth(generated, trial, "force.sto").data
        assert np.abs(dF).max() > 0.01 * force.max()
        assert np.abs(activation - no_history).max() > 1e-3
    # The work is Eq. 6 of the units' own force: starts at 0, sign as the fibre moves.
    np.testing.assert_array_equal(work[0], 0.0)


def test_plain_truth_mcgowan_truth_and_the_same_bytes(generated, tmp_path):
    """--truth plain: dF = 0 and the activation without history is the activation; mcgowan:
    only depression (dF <= 0), not zero; the same settings give the same bytes, another seed
    other bytes."""
    quick = {"squat_01": Timing(0.2, 0.4, 0.0, 0.4, 0.0, 1, 0.2)}
    k_file = tmp_path / "k.toml"
    k_file.write_text("default = 5.0\n[muscles]\ntib_ant = 20.0\n", encoding="utf-8")
    runs = {}
    for key, settings in {
        "per_muscle": SubjectsSettings(subjects=1, seed=3, k_hist_file=str(k_file), workers=1),
        "plain": SubjectsSettings(subjects=1, seed=3, truth="plain", workers=1),
        "again": SubjectsSettings(subjects=1, seed=3, truth="plain", workers=1),
        "other": SubjectsSettings(subjects=1, seed=4, truth="plain", marker_gap_s=0.2, workers=1),
        "mcgowan": SubjectsSettings(subjects=1, seed=3, truth="mcgowan", workers=1),
    }.items():
        runs[key] = tmp_path / key
        generate_subjects(runs[key], settings, trials=["squat_01"], timings=quick)
    plain = runs["plain"] / "S01" / "truth" / "squat_01"
    assert not read_sto(plain / "dF.sto").data.any()
    np.testing.assert_array_equal(
        read_sto(plain / "activation.sto").data, read_sto(plain / "activation_no_history.sto").data
    )
    mcgowan = read_sto(runs["mcgowan"] / "S01" / "truth" / "squat_01" / "dF.sto").data
    assert mcgowan.max() <= 0.0 < -mcgowan.min()
    folder = runs["per_muscle"] / "S01" / "truth"
    k_hist = json.loads((folder / "truth.json").read_text())["truth"]["k_hist_per_muscle_1_per_m"]
    dF = read_sto(folder / "squat_01" / "dF.sto")
    k = np.array([k_hist[m] for m in dF.labels])
    assert k_hist["tib_ant_l"] == 20.0 and k_hist["soleus_r"] == 5.0
    work, activation = (
        read_sto(folder / "squat_01" / n).data for n in ("work.sto", "activation.sto")
    )
    np.testing.assert_array_equal(dF.data, k * work * activation)
    assert (
        "per muscle, 5-20 1/m"
        in json.loads((runs["per_muscle"] / "subjects.json").read_text())["truth"]["line"]
    )

    def files(folder):
        return sorted(p.relative_to(folder) for p in folder.rglob("*") if p.is_file())

    assert files(runs["plain"]) == files(runs["again"])
    for name in files(runs["plain"]):
        assert (runs["plain"] / name).read_bytes() == (runs["again"] / name).read_bytes(), name
    c3d = Path("S01") / "squat_01.c3d"
    assert (runs["other"] / c3d).read_bytes() != (runs["plain"] / c3d).read_bytes()
    # --marker-gap-s 0.2: one marker unseen for 20 frames of the movement, as truth.json says.
    from histact.io.c3d import read_c3d

    markers = read_c3d(runs["other"] / c3d, frame="lab").markers
    gap = json.loads((runs["other"] / "S01" / "truth" / "truth.json").read_text())
    gap = gap["trials"]["squat_01"]["marker_gap"]
    missing = np.isnan(markers.positions[..., 0])
    assert missing.sum() == 20 and missing[:, markers.labels.index(gap["marker"])].sum() == 20
    assert np.flatnonzero(missing.any(axis=1)).tolist() == list(range(*gap["frames"]))
