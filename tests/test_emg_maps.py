"""EMG muscle maps: identity for channels named after model muscles, side-less channels on a
side the map states or the caller passes, sides named r/l or right/left, and --sides taking
the side."""

from __future__ import annotations

import numpy as np
import pytest

from histact.emg import EmgSettings, emg_channels, process_trials
from histact.emg_bounds import emg_activation_bounds, load_muscle_map, resolve_sides
from histact.errors import HistactError
from histact.resources import DEFAULT_MUSCLE_MAP
from histact.tables import TimeSeriesTable

MODEL_MUSCLES = ("tib_ant_r", "tib_ant_l", "soleus_r", "soleus_l", "med_gas_r", "med_gas_l",
                 "rect_fem_r", "rect_fem_l", "vas_int_r", "vas_int_l")  # fmt: skip

SHORT_MAP = """
schema = 1
{side}
[paper]
TibAnt_r = "tib_ant_r"
TibAnt_l = "tib_ant_l"
Sol_r = "soleus_r"
Sol_l = "soleus_l"
[channel_aliases]
TibAnt = ["TA"]
Sol = ["Soleus"]
[sides.{right}]
[sides.{left}]
"""


def _map(tmp_path, right="right", left="left", side=""):
    path = tmp_path / "map.toml"
    path.write_text(SHORT_MAP.format(right=right, left=left, side=side), encoding="utf-8")
    return load_muscle_map(path)


def test_channels_named_after_model_muscles_map_to_them():
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    for label, muscle in [("tib_ant_r", "tib_ant_r"), ("Soleus_L", "soleus_l"),
                          ("med gas r", "med_gas_r"), ("RF_r", "rect_fem_r")]:  # fmt: skip
        assert muscle_map.muscle_for_channel(label) == muscle
    # a model muscle the map does not name: only with the model's muscles given
    assert muscle_map.muscle_for_channel("vas_int_r") is None
    assert muscle_map.muscle_for_channel("vas_int_r", model_muscles=MODEL_MUSCLES) == "vas_int_r"


def test_sideless_channels_take_the_side_passed_in_or_stated_in_the_map(tmp_path):
    default = load_muscle_map(DEFAULT_MUSCLE_MAP)
    assert default.muscle_for_channel("TA") is None  # no side anywhere: not guessed
    assert default.muscle_for_channel("TA", side="right") == "tib_ant_r"
    assert default.muscle_for_channel("Soleus", side="L") == "soleus_l"
    assert default.muscle_for_channel("R_TA", side="left") == "tib_ant_r"  # its own word wins
    stated = _map(tmp_path, side='side = "l"')
    assert stated.side == "left"
    assert stated.muscle_for_channel("TA") == "tib_ant_l"
    assert stated.muscle_for_channel("TA", side="r") == "tib_ant_r"  # passed in overrides
    with pytest.raises(HistactError, match="side 'up' is not a side"):
        default.muscle_for_channel("TA", side="up")


@pytest.mark.parametrize(("right", "left"), [("right", "left"), ("r", "l"), ("R", "L")])
def test_sides_named_r_l_or_right_left_need_no_words(tmp_path, right, left):
    muscle_map = _map(tmp_path, right, left)
    assert muscle_map.sides[right] == (("r", "right"), "_r")
    assert muscle_map.sides[left] == (("l", "left"), "_l")
    assert muscle_map.muscle_for_channel("Right TA") == "tib_ant_r"
    assert muscle_map.muscle_for_channel("L.Soleus") == "soleus_l"
    assert resolve_sides(muscle_map, ["right", "l", "R", "_l", right]) == ("r", "l", "r", "l", "r")


def test_other_side_names_still_need_words_and_suffix(tmp_path):
    with pytest.raises(HistactError, match=r"\[sides.dominant\] needs words and model_suffix"):
        _map(tmp_path, right="dominant")


def test_compare_sides_take_the_side_not_the_suffix():
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    assert resolve_sides(muscle_map, ["right", "left"]) == ("r", "l")
    assert resolve_sides(muscle_map, ["r", "L"]) == ("r", "l")
    with pytest.raises(HistactError, match="not a side"):
        resolve_sides(muscle_map, ["both"])


def _emg(labels, samples=400, rate=1000.0):
    rng = np.random.default_rng(1)
    time = np.arange(samples) / rate
    return TimeSeriesTable(time=time, labels=tuple(labels), data=rng.random((samples, len(labels))))


def test_bounds_and_processing_use_identity_and_the_side(tmp_path):
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    emg = _emg(["TA", "Soleus", "vas_int_r", "Trigger"])
    bounds = emg_activation_bounds(emg, emg.time[10:-10], muscle_map, MODEL_MUSCLES, side="right")
    assert dict(zip(bounds.muscles, bounds.channels, strict=True)) == {
        "tib_ant_r": "TA", "soleus_r": "Soleus", "vas_int_r": "vas_int_r",
    }  # fmt: skip
    assert bounds.unmapped == ("Trigger",)
    np.testing.assert_allclose(bounds.emg[:, 0], emg.column("TA")[10:-10])
    assert emg_channels(emg, muscle_map, model_muscles=MODEL_MUSCLES, side="r") == (
        "TA", "Soleus", "vas_int_r",
    )  # fmt: skip
    with pytest.raises(HistactError, match="no analog channel is an EMG channel"):
        emg_channels(_emg(["TA", "Soleus"]), muscle_map)
    processed = process_trials({"squat": emg}, muscle_map, EmgSettings(side="left"))
    assert processed.normalization.channels == ("TA", "Soleus")


# ------------------------------------------- one map for the model families: names per model

#: The compared muscles' names in Rajagopal 2016 (and Lai-Arnold 2017) and in the planar
#: gait10dof18musc, besides others of theirs.
RAJAGOPAL_MUSCLES = ("gasmed_r", "gasmed_l", "gaslat_r", "soleus_r", "soleus_l", "tibant_r",
                     "tibant_l", "recfem_r", "recfem_l", "vasint_r")  # fmt: skip
PLANAR_MUSCLES = ("gastroc_r", "gastroc_l", "soleus_r", "soleus_l", "tib_ant_r", "tib_ant_l",
                  "rect_fem_r", "rect_fem_l", "vasti_r")  # fmt: skip

LISTED_MAP = """
schema = 1
[paper]
TibAnt_r = ["tib_ant_r", "tibant_r"]
Sol_r = "soleus_r"
[channel_aliases]
TibAnt = ["TA"]
Sol = ["Soleus"]
[sides.right]
[sides.left]
"""


def test_a_paper_muscle_may_list_its_names_in_several_models(tmp_path):
    path = tmp_path / "map.toml"
    path.write_text(LISTED_MAP, encoding="utf-8")
    muscle_map = load_muscle_map(path)
    assert muscle_map.muscles == {"TibAnt_r": "tib_ant_r", "Sol_r": "soleus_r"}  # the first
    assert muscle_map.candidates["TibAnt_r"] == ("tib_ant_r", "tibant_r")
    rajagopal = muscle_map.for_model(RAJAGOPAL_MUSCLES)
    assert rajagopal.muscles == {"TibAnt_r": "tibant_r", "Sol_r": "soleus_r"}
    assert rajagopal.muscle_for_channel("R_TA") == "tibant_r"
    assert rajagopal.muscle_for_channel("tibant_r") == "tibant_r"  # identity, the model's name
    assert muscle_map.for_model(MODEL_MUSCLES) is muscle_map  # nothing to change
    # a model with none of the names: the first stays, for the bounds to report
    assert muscle_map.for_model(("soleus_r",)).muscles["TibAnt_r"] == "tib_ant_r"
    # a model that writes them otherwise (case, separators): its own spelling
    shouting = muscle_map.for_model(("TIB_ANT_R", "Soleus-R"))
    assert shouting.muscles == {"TibAnt_r": "TIB_ANT_R", "Sol_r": "Soleus-R"}
    assert shouting.absent_from(("TIB_ANT_R", "Soleus-R")) == []
    assert muscle_map.for_model(("TIB_ANT_R", "tib-ant-r")).muscles["TibAnt_r"] == "tib_ant_r"


@pytest.mark.parametrize("value", ["[]", "3", '["tib_ant_r", 4]'])
def test_a_paper_entry_must_be_a_name_or_a_list_of_names(tmp_path, value):
    path = tmp_path / "map.toml"
    path.write_text(LISTED_MAP.replace('Sol_r = "soleus_r"', f"Sol_r = {value}"), "utf-8")
    with pytest.raises(HistactError, match=r"map.toml: \[paper\] Sol_r must be a model"):
        load_muscle_map(path)


#: The channels of the next test, and the muscle each bounds in each model family.
FAMILY_CHANNELS = ("R_MG", "R_Sol", "R_TA", "R_RF", "L_MG")
FAMILY_NAMES = {
    "rajagopal": ("gasmed_r", "soleus_r", "tibant_r", "recfem_r", "gasmed_l"),
    "planar": ("gastroc_r", "soleus_r", "tib_ant_r", "rect_fem_r", "gastroc_l"),
    "delp": ("med_gas_r", "soleus_r", "tib_ant_r", "rect_fem_r", "med_gas_l"),
}


@pytest.mark.parametrize(
    ("model_muscles", "family"),
    [(RAJAGOPAL_MUSCLES, "rajagopal"), (PLANAR_MUSCLES, "planar"), (MODEL_MUSCLES, "delp")],
)
def test_the_default_map_bounds_each_model_familys_own_muscles(model_muscles, family):
    """The default map on Rajagopal's names, the planar model's and the default model's: the
    same channels bound each model's own muscles (before, the first two refused the map)."""
    expected = dict(zip(FAMILY_NAMES[family], FAMILY_CHANNELS, strict=True))
    emg = _emg([*FAMILY_CHANNELS, "Trigger"])
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    bounds = emg_activation_bounds(emg, emg.time[5:-5], muscle_map, model_muscles)
    assert dict(zip(bounds.muscles, bounds.channels, strict=True)) == {
        m: expected[m] for m in model_muscles if m in expected
    }
    assert bounds.unmapped == ("Trigger",)


def test_a_model_without_the_maps_muscles_is_named_with_its_closest_names():
    emg = _emg(["R_TA", "R_Sol"])
    other = ("tibialis_anterior_r", "soleus_r", "gastrocnemius_med_r", "rectus_fem_r")
    with pytest.raises(HistactError) as error:
        emg_activation_bounds(emg, emg.time, load_muscle_map(DEFAULT_MUSCLE_MAP), other,
                              model_name="lab")  # fmt: skip
    text = str(error.value)
    assert "muscle_map.toml" in text and "not muscles of the model 'lab'" in text
    assert "tib_ant_r/tibant_r (TibAnt_r; the model has tibialis_anterior_r)" in text
    assert "med_gas_r/gasmed_r/gastroc_r (MedGas_r; the model has gastrocnemius_med_r)" in text
    assert "rect_fem_r/recfem_r (RecFem_r; the model has rectus_fem_r)" in text
    assert "(RecFem_l)" in text  # no left-side look-alike: none named
    assert "(Sol_r" not in text  # the model has soleus_r


def test_the_reference_models_take_the_default_map(reference_dir):
    """Rajagopal2016, gait10dof18musc and gait2354 as published: every muscle of the default
    map resolves to a muscle of each."""
    from histact.model import load_model

    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    chosen = {}
    for name in ("Rajagopal2016", "gait10dof18musc", "gait2354"):
        model = load_model(reference_dir / "models" / f"{name}.osim")
        assert muscle_map.absent_from(model.muscle_names) == [], name
        resolved = muscle_map.for_model(model.muscle_names)
        assert set(resolved.muscles.values()) <= set(model.muscle_names)
        chosen[name] = resolved.muscles["MedGas_r"], resolved.muscles["RecFem_l"]
    assert chosen == {
        "Rajagopal2016": ("gasmed_r", "recfem_l"),
        "gait10dof18musc": ("gastroc_r", "rect_fem_l"),
        "gait2354": ("med_gas_r", "rect_fem_l"),
    }


def test_compare_and_the_emg_record_use_the_models_names(tmp_path):
    """The compare stage on activations of Rajagopal's muscles and the EMG stage given them:
    the default map's channels are compared with, and recorded as, the model's names."""
    from histact.stages import compare
    from histact.stages import emg as emg_stage

    rng = np.random.default_rng(3)
    time = np.linspace(0.0, 1.0, 101)
    emg = TimeSeriesTable(time=time, labels=("R_TA", "R_Sol"), data=rng.random((101, 2)))
    activation = TimeSeriesTable(time=time, labels=RAJAGOPAL_MUSCLES, data=rng.random((101, 10)))
    modified = TimeSeriesTable(time=time, labels=RAJAGOPAL_MUSCLES, data=rng.random((101, 10)))
    result = compare.run(
        compare.CompareInputs(emg=emg, activation=activation, activation_mod=modified,
                              movement="squat", muscles=("TibAnt", "Sol"), trial="squat_01"),
        compare.CompareSettings(sides=("right",)),
    )  # fmt: skip
    assert sorted(row.muscle for row in result.rows) == ["soleus_r", "tibant_r"]

    samples = 3000
    t = np.arange(samples) / 1000.0
    analog = TimeSeriesTable(time=t, labels=("R_TA", "R_Sol"), data=rng.normal(size=(samples, 2)))
    processed = emg_stage.run(emg_stage.EmgInputs({"squat_01": analog},
                                                  model_muscles=RAJAGOPAL_MUSCLES))  # fmt: skip
    assert processed.record()["results"]["channels"] == {"R_TA": "tibant_r", "R_Sol": "soleus_r"}
    default = emg_stage.run(emg_stage.EmgInputs({"squat_01": analog}))
    assert default.record()["results"]["channels"] == {"R_TA": "tib_ant_r", "R_Sol": "soleus_r"}


@pytest.mark.parametrize(
    ("label", "muscle"),
    [
        ("Voltage.R_TA", "tib_ant_r"),  # Vicon Nexus: <device output>.<channel>
        ("EMG.L.Soleus", "soleus_l"),
        ("Noraxon Ultium.RT TIB.ANT.", "tib_ant_r"),  # Noraxon's names, behind a device
        ("RT MED. GASTRO", "med_gas_r"),
        ("LT RECTUS FEM.", "rect_fem_l"),
        ("LT SOLEUS", "soleus_l"),
        ("R TIBIALIS ANTERIOR: EMG 1", "tib_ant_r"),  # Delsys: <muscle>: <channel number>
        ("Trigno.L MedGas: EMG 4", "med_gas_l"),
        ("EMG_R_TA", "tib_ant_r"),  # an EMG word before or after the muscle
        ("L Soleus EMG", "soleus_l"),
        ("Voltage.EMG-RT RECTUS FEM.", "rect_fem_r"),
        ("Force.Fx1", None),
        ("Voltage.EMG1", None),
        ("Delsys: EMG 3", None),
    ],
)
def test_acquisition_systems_labels_are_read_as_their_channel_names(label, muscle):
    muscle_map = load_muscle_map(DEFAULT_MUSCLE_MAP)
    assert muscle_map.muscle_for_channel(label) == muscle
    # and a model's own name behind a device, on a model of another family
    assert muscle_map.for_model(RAJAGOPAL_MUSCLES).muscle_for_channel("Voltage.gasmed_l") == (
        "gasmed_l"
    )


def test_channel_name_parts():
    from histact.emg_bounds import channel_name_parts

    assert channel_name_parts("R_TA") == ("R_TA",)
    assert channel_name_parts("Voltage.R_TA") == ("Voltage.R_TA", "R_TA")
    assert channel_name_parts("Trigno.L MedGas: EMG 4") == (
        "Trigno.L MedGas: EMG 4", "Trigno.L MedGas", "L MedGas: EMG 4", "L MedGas",
    )  # fmt: skip
    assert channel_name_parts(".R_TA") == (".R_TA",)  # nothing before the dot: no device
    assert channel_name_parts("EMG_R_TA") == ("EMG_R_TA", "R_TA")
    assert channel_name_parts("EMG") == ("EMG",)  # nothing left: not tried
    assert channel_name_parts("Voltage.EMG1") == ("Voltage.EMG1", "EMG1")  # a number: kept


def test_the_emg_command_records_the_given_models_names(reference_dir, tmp_path):
    import json

    from histact.cli import main
    from histact.io.sto import write_sto

    rng = np.random.default_rng(4)
    t = np.arange(3000) / 1000.0
    analog = TimeSeriesTable(time=t, labels=("R_TA", "L_MG"), data=rng.normal(size=(3000, 2)))
    write_sto(tmp_path / "squat_01.sto", analog)
    model = reference_dir / "models" / "Rajagopal2016.osim"
    args = ["emg", str(tmp_path / "squat_01.sto"), "--out"]
    assert main([*args, str(tmp_path / "raj"), "--model", str(model)]) == 0
    assert main([*args, str(tmp_path / "plain")]) == 0
    record = json.loads((tmp_path / "raj" / "emg.json").read_text(encoding="utf-8"))
    assert record["results"]["channels"] == {"R_TA": "tibant_r", "L_MG": "gasmed_l"}
    plain = json.loads((tmp_path / "plain" / "emg.json").read_text(encoding="utf-8"))
    assert plain["results"]["channels"] == {"R_TA": "tib_ant_r", "L_MG": "med_gas_l"}
