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
