"""The plug-in interface: registry, entry points, parameter parsing and validation, listing."""

from __future__ import annotations

import importlib
import json
import sys
import textwrap

import numpy as np
import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.muscle_table import MuscleTable, write_muscle_table
from histact.plugins import ENTRY_POINT_GROUP, available_plugins, get_plugin
from histact.plugins.base import HistoryPlugin, Parameter


def small_table(n=11, muscles=("med_gas_r", "soleus_r")) -> MuscleTable:
    time = np.linspace(0.0, 0.1, n)
    shape = (n, len(muscles))
    velocity = np.full(shape, -0.02)
    return MuscleTable(
        time=time,
        muscles=muscles,
        activation=np.full(shape, 0.3),
        force=np.full(shape, 300.0),
        fiber_length=0.08 + velocity * time[:, None],
        fiber_velocity=velocity,
        mt_length=0.4 + velocity * time[:, None],
        mt_velocity=velocity,
        f_lv=np.full(shape, 1000.0),
        cos_alpha=np.ones(shape),
        passive_force=np.zeros(shape),
    )


def test_builtins_are_registered_by_name():
    plugins = available_plugins()
    assert {"kosterina2013", "mcgowan2010"} <= set(plugins)
    assert get_plugin("kosterina2013") is plugins["kosterina2013"]
    assert all(isinstance(p, HistoryPlugin) for p in plugins.values())


def test_unknown_plugin_is_an_error_naming_it():
    with pytest.raises(HistactError) as raised:
        get_plugin("kosterina2031")
    assert "kosterina2031" in str(raised.value) and "kosterina2013" in raised.value.message


@pytest.mark.parametrize(
    ("assignment", "named", "says"),
    [
        ("K_hist=abc", "K_hist", "must be a number"),
        ("K_hist=true", "K_hist", "must be a number"),
        ("K_hist=-1", "K_hist", "outside [0, inf]"),
        ("K_hist=nan", "K_hist", "must be finite"),
        ("c=1.5", "parameter c ", "outside [0, 1]"),
        ("c=-0.1", "parameter c ", "outside [0, 1]"),
        ("work_length=tendon", "work_length", "not one of fiber, muscle_tendon"),
        ("integration=simpson", "integration", "not one of rectangle, trapezoid"),
        ("K_hits=10", "K_hits", "unknown parameter"),
        ("c.med_gas_r=0.5", "c.med_gas_r", "takes no per-muscle values"),
        ("K_hist.=3", "K_hist.", "no muscle name"),
        ("K_hist", "K_hist", "expected key=value"),
    ],
)
def test_bad_parameters_are_errors_naming_the_parameter(assignment, named, says):
    with pytest.raises(HistactError) as raised:
        get_plugin("kosterina2013").resolve([assignment])
    assert named in str(raised.value.source)
    assert says in raised.value.message


def test_bool_parameter_and_python_values():
    plugin = get_plugin("mcgowan2010")
    assert plugin.resolve(["transient=no"])["transient"] is False
    assert plugin.resolve({"transient": True, "tau_transient": 1})["tau_transient"] == 1.0
    with pytest.raises(HistactError, match="true or false"):
        plugin.resolve(["transient=maybe"])


def test_per_muscle_overrides_resolve_and_unknown_muscles_fail_at_run_time():
    plugin = get_plugin("kosterina2013")
    params = plugin.resolve(["K_hist=8", "K_hist.med_gas_r=5"])
    np.testing.assert_array_equal(params.per_muscle("K_hist", ("soleus_r", "med_gas_r")), [8, 5])
    assert params.as_dict()["K_hist.med_gas_r"] == 5.0
    bad = plugin.resolve(["K_hist.gastroc_r=5"])
    with pytest.raises(HistactError) as raised:
        plugin.run(small_table(), bad)
    assert "K_hist.gastroc_r" in raised.value.source and "gastroc_r" in raised.value.message


def test_parameter_spec_rejects_a_bad_default():
    with pytest.raises(HistactError):
        Parameter("x", float, 2.0, "", "a fraction", minimum=0.0, maximum=1.0)


def test_plugins_list_shows_parameters_with_defaults_and_units(capsys):
    assert main(["plugins", "list"]) == 0
    text = capsys.readouterr().out
    assert "kosterina2013" in text and "mcgowan2010" in text
    assert "K_hist (float, default 10.0 [1/m])" in text
    assert "c_fd (float, default 9.43 [1/m])" in text and "lowest=6.67" in text
    assert main(["plugins", "list", "--json"]) == 0
    listed = {p["name"]: p for p in json.loads(capsys.readouterr().out)}
    k_hist = next(p for p in listed["kosterina2013"]["parameters"] if p["name"] == "K_hist")
    assert k_hist == {
        "name": "K_hist",
        "type": "float",
        "default": 10.0,
        "unit": "1/m",
        "description": k_hist["description"],
        "choices": [],
        "minimum": 0.0,
        "maximum": None,
        "presets": {},
        "per_muscle": True,
    }


# --------------------------------------------------------------------------- entry points


def install_distribution(root, module_name: str, entry_points: str, module_source: str):
    """A real installed distribution: ``<name>.dist-info`` with METADATA and entry_points.txt,
    and its module, in ``root`` (the test puts ``root`` on sys.path)."""
    dist = root / f"{module_name}-0.1.dist-info"
    dist.mkdir(parents=True)
    (dist / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {module_name}\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\n{entry_points}\n")
    (root / f"{module_name}.py").write_text(textwrap.dedent(module_source))
    importlib.invalidate_caches()


THIRD_PARTY = """
    import numpy as np
    from histact.plugins.base import HistoryPlugin, HistoryResult, Parameter, correct_activation

    def run(table, params):
        dF = np.full(table.activation.shape, -params["offset"]) * (table.activation > 0)
        fixed = correct_activation(table, dF, 1.0)
        return HistoryResult(
            plugin="constant_offset", version="0.1", time=table.time, muscles=table.muscles,
            activation_mod=fixed.activation_mod, dF_mod=dF, work=np.zeros_like(dF),
            force_total=fixed.force_total, clip_fraction=fixed.clip_fraction(table.muscles),
            params=params.as_dict())

    PLUGIN = HistoryPlugin(
        name="constant_offset", version="0.1", citation="none (test)",
        summary="a constant force depression", function=run,
        parameters=(Parameter("offset", float, 10.0, "N", "depression", minimum=0.0),))
"""


def test_third_party_plugin_registers_through_a_real_entry_point(tmp_path, monkeypatch, capsys):
    site = tmp_path / "site"
    install_distribution(
        site, "histact_offset_plugin", "constant_offset = histact_offset_plugin:PLUGIN", THIRD_PARTY
    )
    monkeypatch.syspath_prepend(str(site))
    try:
        plugin = get_plugin("constant_offset")
        assert plugin.version == "0.1" and "constant_offset" in available_plugins()
        result = plugin.run(small_table(), ["offset=30"])
        np.testing.assert_allclose(result.activation_mod, 0.3 + 30.0 / 1000.0)
        assert main(["plugins", "list"]) == 0
        assert "constant_offset 0.1: a constant force depression" in capsys.readouterr().out
        so = tmp_path / "so"
        write_muscle_table(so, small_table())
        out = tmp_path / "out"
        code = main(
            [
                "history",
                "--so",
                str(so),
                "--plugin",
                "constant_offset",
                "--param",
                "offset=5",
                "--out",
                str(out),
            ]
        )
        assert code == 0
        record = json.loads((out / "plugin.json").read_text())
        assert record["parameters"]["plugin"] == "constant_offset" and record["parameters"][
            "values"
        ] == {"offset": 5.0}
    finally:
        sys.modules.pop("histact_offset_plugin", None)


@pytest.mark.parametrize(
    ("entry", "source", "says"),
    [
        ("broken = histact_missing_module_xyz:PLUGIN", None, "cannot be loaded"),
        ("other_name = histact_wrong_name:PLUGIN", THIRD_PARTY, "names plug-in 'constant_offset'"),
        (
            "kosterina2013 = histact_wrong_name:PLUGIN",
            THIRD_PARTY.replace('name="constant_offset"', 'name="kosterina2013"'),
            "plug-in name 'kosterina2013' is already taken",
        ),
        ("not_a_plugin = histact_wrong_name:VALUE", "VALUE = 3\n", "is not a HistoryPlugin"),
    ],
)
def test_broken_entry_points_are_errors_naming_them(tmp_path, monkeypatch, entry, source, says):
    site = tmp_path / "site"
    module = entry.split("= ")[1].split(":")[0]
    install_distribution(site, "histact_bad_dist", entry, source or "")
    if source is None:
        (site / "histact_bad_dist.py").unlink()
    else:
        (site / f"{module}.py").write_text(textwrap.dedent(source))
    monkeypatch.syspath_prepend(str(site))
    try:
        with pytest.raises(HistactError) as raised:
            available_plugins()
        assert entry.split(" =")[0] in raised.value.source and says in raised.value.message
        assert main(["plugins", "list"]) == 2
    finally:
        sys.modules.pop(module, None)
