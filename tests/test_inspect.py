"""``histact inspect``: summaries, CSV export, the suffix registry and the error path."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from histact.cli import inspect as inspect_command
from histact.cli import main
from histact.io.sto import read_sto
from histact.io.trc import read_trc
from histact.tables import TimeSeriesTable

SHORT_ROW_STO = "bad\nversion=1\nnRows=2\nnColumns=3\nendheader\ntime\ta\tb\n0\t1\t2\n0.1\t3\n"


def read_csv(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array([[float(cell) for cell in row] for row in rows[1:]])


def test_trc_summary(reference_dir, capsys):
    path = reference_dir / "formats" / "exampleFormat.trc"
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "kind:  TRC marker trajectories" in out
    assert "markers:  3" in out
    assert "rows:  5" in out
    assert "rate:  100 Hz (stated in the file)" in out
    assert "time:  0.01 to 0.05 s (0.04 s)" in out
    assert "units:  m (file: m)" in out
    # One line per marker: frames in which it is missing.
    assert [line.split() for line in out[-3:]] == [
        ["marker1", "1"],
        ["marker2", "1"],
        ["marker3", "0"],
    ]


def test_trc_csv_is_in_metres(reference_dir, tmp_path, capsys):
    path = reference_dir / "gait10dof18musc" / "walk_markers.trc"
    out_csv = tmp_path / "sub" / "markers.csv"
    assert main(["inspect", str(path), "--csv", str(out_csv)]) == 0
    assert "units:  m (file: mm)" in capsys.readouterr().out
    labels, values = read_csv(out_csv)
    assert labels[:4] == ["time", "R.ASIS_x", "R.ASIS_y", "R.ASIS_z"]
    assert len(labels) == 1 + 41 * 3
    assert values.shape == (10, 1 + 41 * 3)
    np.testing.assert_allclose(values[0, 1:4], [0.61724762, 1.05527502, 0.17078198], rtol=1e-15)
    np.testing.assert_array_equal(values[:, 0], read_trc(path).time)
    np.testing.assert_array_equal(values[:, 1:], read_trc(path).positions.reshape(10, -1))


def test_trc_csv_keeps_missing_markers_as_nan(reference_dir, tmp_path, capsys):
    out_csv = tmp_path / "example.csv"
    assert (
        main(
            ["inspect", str(reference_dir / "formats" / "exampleFormat.trc"), "--csv", str(out_csv)]
        )
        == 0
    )
    labels, values = read_csv(out_csv)
    assert labels[1:4] == ["marker1_x", "marker1_y", "marker1_z"]
    assert np.isnan(values[0, 1:4]).all()
    assert np.isnan(values[2, 4:7]).all()
    assert np.count_nonzero(np.isnan(values)) == 6


def test_sto_summary_and_csv(reference_dir, tmp_path, capsys):
    path = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    out_csv = tmp_path / "ik.csv"
    assert main(["inspect", str(path), "--csv", str(out_csv)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "kind:  OpenSim motion (.mot)" in out
    assert "name:  Coordinates" in out
    assert "columns:  10" in out
    assert "rows:  15" in out
    assert "rate:  60 Hz (from the time column)" in out
    assert "units:  as in the file (inDegrees=yes: rotational columns in degrees)" in out
    assert out[-10].split() == ["pelvis_tilt", "0"]
    labels, values = read_csv(out_csv)
    table = read_sto(path)
    assert labels == ["time", *table.labels]
    np.testing.assert_array_equal(values[:, 0], table.time)
    np.testing.assert_array_equal(values[:, 1:], table.data)


def test_stated_rate_and_variable_rate(reference_dir, capsys):
    assert main(["inspect", str(reference_dir / "c3d" / "std_walking5_analog.sto")]) == 0
    assert "rate:  2000 Hz (stated in the file)" in capsys.readouterr().out
    assert (
        main(["inspect", str(reference_dir / "gait10dof18musc" / "walk_rra_kinematics_q.sto")]) == 0
    )
    assert "rate:  variable (median step 0.001 s, 1000 Hz)" in capsys.readouterr().out


def test_sto_missing_values_are_counted_per_column(tmp_path, capsys):
    path = tmp_path / "gaps.sto"
    path.write_text("endheader\ntime\ta\tb\n0\tNaN\t1\n1\tnan\t2\n2\t3\tNAN\n")
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split() for line in out[-2:]] == [["a", "2"], ["b", "1"]]


def test_unknown_suffix_is_an_error(tmp_path, capsys):
    path = tmp_path / "notes.txt"
    path.write_text("hello\n")
    assert main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: unsupported file type '.txt' (")
    assert all(suffix in err for suffix in (".mot", ".sto", ".trc"))
    assert err.count("\n") == 1


def test_missing_file_is_an_error(tmp_path, capsys):
    assert main(["inspect", str(tmp_path / "absent.trc")]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'absent.trc'}: no such file\n"


def test_malformed_trc_writes_no_csv(tmp_path, capsys):
    path = tmp_path / "bad.trc"
    path.write_text(
        "PathFileType\t4\t(X/Y/Z)\tbad.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\t"
        "OrigNumFrames\n100\t100\t2\t1\tmm\t100\t1\t2\nFrame#\tTime\tA\t\t\n\t\tX1\tY1\tZ1\n"
        "1\t0\t1\t2\t3\n"
    )
    out_csv = tmp_path / "out.csv"
    assert main(["inspect", str(path), "--csv", str(out_csv)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"error: {path}: NumFrames is 2 but the file has 1 data rows\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.trc"]


def test_malformed_sto_through_a_subprocess(tmp_path):
    path = tmp_path / "short.sto"
    path.write_text(SHORT_ROW_STO)
    out_csv = tmp_path / "out.csv"
    done = subprocess.run(
        [sys.executable, "-m", "histact", "inspect", str(path), "--csv", str(out_csv)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.splitlines() == [
        f"error: {path}: line 8: short row with 2 values; the labels (line 6) name 3 columns"
    ]
    assert "Traceback" not in done.stderr
    assert not out_csv.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["short.sto"]


def test_a_new_format_needs_one_registry_entry(tmp_path, capsys, monkeypatch):
    def inspect_pairs(path):
        # A toy format: "t value" per line.
        rows = np.loadtxt(path, ndmin=2)
        table = TimeSeriesTable(time=rows[:, 0], labels=("value",), data=rows[:, 1:])
        return inspect_command.Inspection(
            kind="pairs",
            tables=(inspect_command.summarize_time_series(table, units="V"),),
            csv_table=table,
        )

    monkeypatch.setitem(inspect_command.INSPECTORS, ".pairs", inspect_pairs)
    path = tmp_path / "x.pairs"
    path.write_text("0 1.5\n0.5 nan\n1 2.5\n")
    out_csv = tmp_path / "x.csv"
    assert main(["inspect", str(path), "--csv", str(out_csv)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert "kind:  pairs" in out
    assert "rate:  2 Hz (from the time column)" in out
    assert out[-1].split() == ["value", "1"]
    assert out_csv.read_text() == "time,value\n0.0,1.5\n0.5,NaN\n1.0,2.5\n"


@pytest.mark.parametrize("argv", [["inspect", "--help"], ["--help"]])
def test_help_mentions_inspect(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 0
    assert "inspect" in capsys.readouterr().out


def test_c3d_summary_says_which_analog_channels_are_emg_of_which_muscle(tmp_path, capsys):
    """A lab's analog channels as acquisition systems label them (Vicon Nexus's device prefix,
    Noraxon's names, Delsys's channel numbers) beside a trigger: inspect names the paper and
    model muscle of each EMG channel through the default muscle map, and the rest."""
    from c3d_builder import SUBFRAMES, write_c3d

    labels = ["Voltage.R_TA", "LT MED. GASTRO", "R SOLEUS: EMG 3", "Trigger", "EMG 8"]
    frames = 20
    path = write_c3d(
        tmp_path / "lab.c3d", [], frames=frames, extra_labels=labels, extra_units=["V"] * 5,
        extra_values=np.zeros((frames * SUBFRAMES, 5)),
    )  # fmt: skip
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert (
        "EMG channels (default muscle map):  Voltage.R_TA = TibAnt_r (tib_ant_r), "
        "LT MED. GASTRO = MedGas_l (med_gas_l), R SOLEUS: EMG 3 = Sol_r (soleus_r)\n"
    ) in out
    assert "other analog channels:  Trigger, EMG 8\n" in out
