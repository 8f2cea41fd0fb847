"""`histact history --so DIR`: the muscle-table layout, the outputs, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from histact.cli import main
from histact.errors import HistactError
from histact.history import read_histact_so, run_history
from histact.io.sto import read_sto, write_sto
from histact.muscle_table import (
    STATE_QUANTITIES,
    MuscleTable,
    read_muscle_table,
    write_muscle_table,
)
from histact.tables import TimeSeriesTable

MUSCLES = ("rect_fem_r", "vas_int_r", "med_gas_r")


def squat_table(n=201) -> MuscleTable:
    """A smooth synthetic squat: length cycles, activations and a force that obeys seed 001
    Eq. (1) with the table's F_lv, passive force and pennation."""
    time = np.linspace(0.0, 2.0, n)
    phase = 2 * np.pi * time[:, None] / 2.0 + np.array([0.0, 0.3, np.pi])
    fiber_length = 0.09 + 0.015 * np.sin(phase)
    fiber_velocity = 0.015 * np.pi * np.cos(phase)
    mt_length = 0.45 + 0.04 * np.sin(phase)
    mt_velocity = 0.04 * np.pi * np.cos(phase)
    activation = 0.2 + 0.15 * (1 - np.cos(phase))
    f_lv = np.array([1100.0, 4500.0, 1500.0]) * (1.0 - 0.2 * np.sin(phase))
    cos_alpha = np.cos(np.array([0.087, 0.05, 0.30]) + 0.02 * np.sin(phase))
    passive = 20.0 * np.maximum(np.sin(phase), 0.0)
    force = (activation * f_lv + passive) * cos_alpha
    return MuscleTable(
        time=time,
        muscles=MUSCLES,
        activation=activation,
        force=force,
        fiber_length=fiber_length,
        fiber_velocity=fiber_velocity,
        mt_length=mt_length,
        mt_velocity=mt_velocity,
        f_lv=f_lv,
        cos_alpha=cos_alpha,
        passive_force=passive,
    )


@pytest.fixture
def so_dir(tmp_path):
    directory = tmp_path / "so"
    write_muscle_table(directory, squat_table())
    return directory


def test_muscle_table_round_trip_is_exact(so_dir):
    table = squat_table()
    back = read_muscle_table(so_dir)
    assert back.muscles == MUSCLES
    for name in ("activation", "force", *STATE_QUANTITIES):
        np.testing.assert_array_equal(back.quantity(name), table.quantity(name))
    states = read_sto(so_dir / "muscle_states.sto")
    assert states.labels[:7] == tuple(f"rect_fem_r:{q}" for q in STATE_QUANTITIES)


def test_muscle_states_columns_in_any_order_and_extra_quantities_ignored(so_dir):
    states = read_sto(so_dir / "muscle_states.sto")
    order = np.random.default_rng(1).permutation(len(states.labels))
    shuffled = TimeSeriesTable(
        time=states.time,
        labels=(*(states.labels[i] for i in order), "rect_fem_r:tendon_strain"),
        data=np.column_stack([states.data[:, order], np.zeros(states.time.size)]),
    )
    write_sto(so_dir / "muscle_states.sto", shuffled)
    back = read_muscle_table(so_dir)
    np.testing.assert_array_equal(back.f_lv, squat_table().f_lv)


def test_history_cli_writes_every_output(so_dir, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(
        [
            "history",
            "--so",
            str(so_dir),
            "--plugin",
            "kosterina2013",
            "--param",
            "K_hist=20",
            "--param",
            "K_hist.med_gas_r=5",
            "--param",
            "c=0.8",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert "kosterina2013 1.0: 201 frames × 3 muscles" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [
        "activation_mod.sto",
        "dF_mod.sto",
        "force_total.sto",
        "plugin.json",
        "work.sto",
    ]
    expected = run_history(
        "kosterina2013", read_histact_so(so_dir).table, ["K_hist=20", "K_hist.med_gas_r=5", "c=0.8"]
    )
    for name, values in expected.tables().items():
        written = read_sto(out / f"{name}.sto")
        assert written.labels == MUSCLES
        np.testing.assert_array_equal(written.time, squat_table().time)
        np.testing.assert_array_equal(written.data, values)  # bit for bit
    assert expected.dF_mod[:, 0].max() > 1.0  # the trial does exercise the plug-in
    record = json.loads((out / "plugin.json").read_text())
    assert (
        record["parameters"]["plugin"] == "kosterina2013"
        and record["parameters"]["version"] == "1.0"
    )
    assert record["parameters"]["values"] == {
        "K_hist": 20.0,
        "c": 0.8,
        "work_length": "fiber",
        "work_force": "total",
        "integration": "rectangle",
        "work_window": "cumulative",
        "work_window_s": 1.0,
        "activation_threshold": 0.05,
        "K_hist.med_gas_r": 5.0,
    }
    assert record["results"]["warnings"] == []
    assert record["parameters"]["requested"] == ["K_hist=20", "K_hist.med_gas_r=5", "c=0.8"]
    assert (
        set(record["results"]["clip_fraction"])
        == set(MUSCLES)
        == set(record["results"]["clip_count"])
    )
    assert record["inputs"]["files"]["activation"] == str((so_dir / "activation.sto").resolve())
    assert record["results"]["frames"] == 201 and record["results"]["muscles"] == list(MUSCLES)
    assert read_sto(out / "work.sto").header["units"] == "J"


def test_mcgowan_writes_its_extra_tables(so_dir, tmp_path):
    out = tmp_path / "out"
    assert (
        main(
            [
                "history",
                "--so",
                str(so_dir),
                "--plugin",
                "mcgowan2010",
                "--param",
                "c_fd=highest",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = json.loads((out / "plugin.json").read_text())
    assert record["parameters"]["values"]["c_fd"] == 13.3
    static, transient = (read_sto(out / f"dF_{k}.sto").data for k in ("static", "transient"))
    np.testing.assert_allclose(read_sto(out / "dF_mod.sto").data, static + transient, rtol=1e-12)
    assert static.min() < -0.1 and np.all(static <= 0)


def test_clip_counts_are_recorded(so_dir, tmp_path):
    out = tmp_path / "out"
    assert (
        main(
            [
                "history",
                "--so",
                str(so_dir),
                "--plugin",
                "kosterina2013",
                "--param",
                "K_hist=4000",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    record = json.loads((out / "plugin.json").read_text())
    activation_mod = read_sto(out / "activation_mod.sto").data
    counts = ((activation_mod == 0.0) | (activation_mod == 1.0)).sum(axis=0)
    assert record["results"]["clip_count"] == dict(zip(MUSCLES, counts.tolist(), strict=True))
    assert max(record["results"]["clip_count"].values()) > 10
    assert record["results"]["clip_fraction"]["rect_fem_r"] == pytest.approx(counts[0] / 201)


def test_existing_output_directory_is_updated_in_place(so_dir, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "activation_mod.sto").write_text("stale")
    assert (
        main(["history", "--so", str(so_dir), "--plugin", "kosterina2013", "--out", str(out)]) == 0
    )
    assert (out / "notes.txt").read_text() == "mine"
    assert read_sto(out / "activation_mod.sto").labels == MUSCLES
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def rewrite(path, **changes):
    table = read_sto(path)
    fields = {"time": table.time, "labels": table.labels, "data": table.data, **changes}
    write_sto(path, TimeSeriesTable(**fields))


@pytest.mark.parametrize(
    ("break_input", "bad_file", "says"),
    [
        (lambda d: (d / "muscle_states.sto").unlink(), "muscle_states.sto", "no such file"),
        (
            lambda d: rewrite(d / "force.sto", labels=("rect_fem_r", "vas_int_r", "gastroc_r")),
            "force.sto",
            "missing muscle(s) med_gas_r",
        ),
        (
            lambda d: rewrite(d / "force.sto", time=read_sto(d / "force.sto").time + 1e-3),
            "force.sto",
            "times differ from activation.sto at row 1",
        ),
        (
            lambda d: rewrite(
                d / "muscle_states.sto",
                time=read_sto(d / "force.sto").time[:-1],
                data=read_sto(d / "muscle_states.sto").data[:-1],
            ),
            "muscle_states.sto",
            "200 rows, but activation.sto has 201",
        ),
        (
            lambda d: rewrite(
                d / "muscle_states.sto",
                labels=tuple(
                    lab.replace("vas_int_r:f_lv", "vas_int_r:flv")
                    for lab in read_sto(d / "muscle_states.sto").labels
                ),
            ),
            "muscle_states.sto",
            "missing 1 column(s): vas_int_r:f_lv",
        ),
        (
            lambda d: rewrite(
                d / "activation.sto",
                data=np.where(
                    np.arange(201)[:, None] == 7, np.nan, read_sto(d / "activation.sto").data
                ),
            ),
            "activation.sto",
            "activation of rect_fem_r is nan at t = 0.07 s",
        ),
    ],
)
def test_bad_input_is_an_error_naming_the_file_and_writes_nothing(
    so_dir, tmp_path, capsys, break_input, bad_file, says
):
    break_input(so_dir)
    out = tmp_path / "out"
    code = main(["history", "--so", str(so_dir), "--plugin", "kosterina2013", "--out", str(out)])
    assert code == 2
    error = capsys.readouterr().err
    assert error.startswith(f"error: {so_dir / bad_file}: ") and says in error
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["so"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--plugin", "nope"], "error: plug-in nope: unknown plug-in"),
        (
            ["--plugin", "kosterina2013", "--param", "c=2"],
            "error: parameter c of plug-in kosterina2013: 2.0 is outside [0, 1]",
        ),
        (
            ["--plugin", "mcgowan2010", "--param", "c_fd.med_gas=1"],
            "error: parameter c_fd.med_gas of plug-in mcgowan2010: no muscle 'med_gas'",
        ),
        (
            ["--plugin", "kosterina2013", "--muscle-analysis", "x"],
            "error: --muscle-analysis: only goes with --opensim-so",
        ),
    ],
)
def test_bad_command_lines_write_nothing(so_dir, tmp_path, capsys, args, says):
    out = tmp_path / "out"
    assert main(["history", "--so", str(so_dir), *args, "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith(says)
    assert not out.exists()


def test_opensim_mode_needs_the_muscle_analysis(tmp_path, capsys):
    assert (
        main(
            [
                "history",
                "--opensim-so",
                str(tmp_path / "run"),
                "--plugin",
                "kosterina2013",
                "--out",
                str(tmp_path / "out"),
            ]
        )
        == 2
    )
    assert "needs --muscle-analysis" in capsys.readouterr().err


def test_muscle_table_checks_its_shapes():
    table = squat_table(5)
    with pytest.raises(HistactError, match="f_lv has shape"):
        MuscleTable(
            **{
                **{k: getattr(table, k) for k in table.__dataclass_fields__},
                "f_lv": np.ones((5, 2)),
            }
        )
    with pytest.raises(HistactError, match="not strictly increasing"):
        MuscleTable(
            **{
                **{k: getattr(table, k) for k in table.__dataclass_fields__},
                "time": np.array([0.0, 0.1, 0.1, 0.2, 0.3]),
            }
        )
