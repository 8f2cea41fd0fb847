"""``histact import``: walking5.c3d through the CLI against OpenSim's reference output, the
files OpenSim 4.6 reads back, and clean failures that leave nothing behind."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from histact import importer
from histact.cli import main
from histact.io.sto import read_sto
from histact.io.trc import read_trc

MM = 1e-3


def read_reference_table(path: Path) -> tuple[list[str], np.ndarray]:
    """OpenSim's reference .sto (old Storage header) as labels and time-first numbers."""
    table = read_sto(path)
    return ["time", *table.labels], np.column_stack([table.time, table.data])


def read_reference_trc(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """OpenSim's reference .trc in its own unit (mm): labels, times, positions."""
    markers = read_trc(path)
    assert markers.source_units == "mm"
    return list(markers.labels), markers.time, markers.positions / MM


@pytest.fixture(scope="module")
def c3d_path(reference_dir) -> Path:
    return reference_dir / "c3d" / "walking5.c3d"


@pytest.fixture(scope="module")
def imported_lab(c3d_path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("walking5") / "lab"
    assert main(["import", str(c3d_path), "--out", str(out), "--frame", "lab"]) == 0
    return out


@pytest.fixture(scope="module")
def opensim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log in the working directory
    return osim


def test_writes_four_files_and_no_placeholder_loads(imported_lab):
    """Without measured loads, no grf.xml: its plates would name a body no model has, left
    beside the ExternalLoads id and so write; --loads auto assigns them."""
    names = sorted(path.name for path in imported_lab.iterdir())
    assert names == sorted(set(importer.OUTPUT_FILES) - {importer.LOADS_FILE})
    record = json.loads((imported_lab / "trial.json").read_text(encoding="utf-8"))
    assert record["ground_reactions"]["external_loads"] is None


def test_another_trial_is_not_imported_over_this_one(c3d_path, imported_lab, tmp_path):
    """A directory holding one trial's import refuses another's (nothing written); the same
    trial imports again; without --out the folder is named after the trial."""
    before = {p.name: p.read_bytes() for p in imported_lab.iterdir()}
    other = tmp_path / "walking_02.c3d"
    other.write_bytes(c3d_path.read_bytes())
    assert main(["import", str(other), "--out", str(imported_lab), "--frame", "lab"]) == 2
    assert {p.name: p.read_bytes() for p in imported_lab.iterdir()} == before
    assert main(["import", str(c3d_path), "--out", str(imported_lab), "--frame", "lab"]) == 0
    import os

    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["import", str(other)]) == 0
    finally:
        os.chdir(cwd)
    assert (tmp_path / "walking_02" / "markers.trc").is_file()


def test_markers_equal_opensim_reference_and_the_c3d_samples(imported_lab, c3d_path):
    import ezc3d

    markers = read_trc(imported_lab / "markers.trc")
    assert markers.source_units == "m" and markers.rate == 250.0
    labels, times, reference_mm = read_reference_trc(c3d_path.parent / "std_walking5_markers.trc")
    assert list(markers.labels) == labels
    frames = np.rint(times * 250).astype(int)
    np.testing.assert_allclose(markers.time[frames], times, atol=1e-12)
    ours = markers.positions[frames]
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(reference_mm))
    # The reference is printed with 5 significant digits: half a unit in the 5th digit.
    present = ~np.isnan(reference_mm)
    relative = np.abs(ours[present] / MM - reference_mm[present]) / np.abs(reference_mm[present])
    assert relative.max() <= 5e-5
    # Full precision: every frame equals the C3D's own samples (what C3DFileAdapter returns,
    # pt.x() etc. from ezc3d) to 1e-7 m, with the same NaN pattern.
    raw = ezc3d.c3d(str(c3d_path))["data"]["points"][:3].transpose(2, 1, 0) * MM
    np.testing.assert_array_equal(np.isnan(markers.positions), np.isnan(raw))
    np.testing.assert_allclose(markers.positions, raw, rtol=0, atol=1e-7, equal_nan=True)


def test_forces_and_centre_of_pressure_equal_opensim_reference(imported_lab, c3d_path):
    grf = read_sto(imported_lab / "grf.mot")
    assert grf.in_degrees is False
    _, at_origin = read_reference_table(c3d_path.parent / "std_walking5_grfs.sto")
    _, at_cop = read_reference_table(c3d_path.parent / "std_cop_walking5_grfs.sto")
    samples = np.rint(at_origin[:, 0] * 2000).astype(int)
    np.testing.assert_allclose(grf.time[samples], at_origin[:, 0], atol=1e-12)
    for plate in (1, 2):
        base = 1 + 9 * (plate - 1)
        force = np.column_stack([grf.column(f"{plate}_ground_force_v{a}") for a in "xyz"])
        point = np.column_stack([grf.column(f"{plate}_ground_force_p{a}") for a in "xyz"])
        torque = np.column_stack([grf.column(f"{plate}_ground_torque_{a}") for a in "xyz"])
        np.testing.assert_allclose(
            force[samples], at_origin[:, base : base + 3], rtol=1e-6, atol=5e-9
        )
        loaded = at_cop[:, base + 2] > 20.0
        assert loaded.sum() >= 10
        np.testing.assert_allclose(
            point[samples][loaded], at_cop[loaded, base + 3 : base + 6] * MM, atol=1e-4
        )
        np.testing.assert_allclose(
            torque[samples][loaded], at_cop[loaded, base + 6 : base + 9] * MM, atol=1e-6
        )
        # Unloaded: point and torque zero, never NaN or infinite.
        unloaded = force[:, 2] <= 20.0
        assert unloaded.any()
        assert np.all(point[unloaded] == 0) and np.all(torque[unloaded] == 0)
        assert np.all(np.isfinite(grf.data))


def test_analog_equals_opensim_reference(imported_lab, c3d_path):
    analog = read_sto(imported_lab / "analog.sto")
    labels, reference = read_reference_table(c3d_path.parent / "std_walking5_analog.sto")
    assert list(analog.labels) == labels[1:]
    assert analog.data.shape == (8824, 12)
    # The reference is subsampled: every 1000th sample and the last.
    samples = np.rint(reference[:, 0] * 2000).astype(int)
    np.testing.assert_array_equal(samples, [*range(0, 8001, 1000), 8823])
    np.testing.assert_allclose(analog.time[samples], reference[:, 0], atol=1e-12)
    np.testing.assert_allclose(analog.data[samples], reference[:, 1:], rtol=1e-12)
    assert analog.header["DataRate"] == "2000.0"
    assert analog.header["ChannelUnits"].split(",")[:4] == ["N", "N", "N", "Nmm"]


def test_trial_record(imported_lab, c3d_path):
    record = json.loads((imported_lab / "trial.json").read_text())
    from histact import __version__

    assert record["histact_version"] == __version__
    assert record["source"]["path"] == str(c3d_path.resolve())
    assert record["source"]["bytes"] == c3d_path.stat().st_size
    assert len(record["source"]["sha256"]) == 64
    assert record["frame"] == "lab"
    assert record["rotation"]["name"] == "lab"
    assert record["rotation"]["matrix"] == np.eye(3).tolist()
    assert record["parameters"]["unloaded_below_newtons"] == 20.0
    assert record["markers"]["rate_hz"] == 250.0 and record["markers"]["units_in_source"] == "mm"
    assert record["analog"]["rate_hz"] == 2000.0 and len(record["analog"]["units"]) == 12
    assert [plate["type"] for plate in record["plates"]] == [2, 2]
    assert record["plates"][0]["channels"] == ["Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1"]
    assert record["ground_reactions"]["columns"][:3] == [
        "1_ground_force_vx",
        "1_ground_force_vy",
        "1_ground_force_vz",
    ]


def test_opensim_reads_the_files_and_applies_the_loads(imported_lab, opensim, reference_dir):
    from histact.io.external_loads import write_external_loads
    from histact.stages import import_trial

    # The plates' ExternalLoads (written only with measured loads) as OpenSim reads them.
    source = json.loads((imported_lab / "trial.json").read_text())["source"]["path"]
    plates = import_trial.run(source, import_trial.ImportSettings(frame="lab")).imported.loads
    write_external_loads(imported_lab.parent / "grf.xml", plates)
    loads = opensim.ExternalLoads(str(imported_lab.parent / "grf.xml"), True)
    assert loads.getDataFileName() == "grf.mot"
    assert [loads.get(i).getName() for i in range(loads.getSize())] == ["plate1", "plate2"]
    assert loads.get(0).get_applied_to_body() == importer.PLACEHOLDER_BODY
    markers = opensim.TimeSeriesTableVec3(str(imported_lab / "markers.trc"))
    assert (markers.getNumRows(), markers.getNumColumns()) == (1103, 40)
    analog = opensim.TimeSeriesTable(str(imported_lab / "analog.sto"))
    assert (analog.getNumRows(), analog.getNumColumns()) == (8824, 12)

    # An ExternalForce built from grf.xml's identifiers finds grf.mot's columns in OpenSim.
    storage = opensim.Storage(str(imported_lab / "grf.mot"))
    model = opensim.Model(str(reference_dir / "models" / "gait10dof18musc.osim"))
    force = loads.get(1)
    applied = opensim.ExternalForce(
        storage,
        force.getForceIdentifier(),
        force.getPointIdentifier(),
        force.getTorqueIdentifier(),
        "calcn_l",
        "ground",
        "ground",
    )
    model.addForce(applied)
    model.initSystem()
    grf = read_sto(imported_lab / "grf.mot")
    stance = int(np.argmax(grf.column("2_ground_force_vz")))
    time = float(grf.time[stance])
    opensim_force = applied.getForceAtTime(time)
    opensim_point = applied.getPointAtTime(time)
    for axis, index in zip("xyz", range(3), strict=True):
        assert opensim_force.get(index) == pytest.approx(
            grf.column(f"2_ground_force_v{axis}")[stance], rel=1e-6, abs=1e-6
        )
        assert opensim_point.get(index) == pytest.approx(
            grf.column(f"2_ground_force_p{axis}")[stance], abs=1e-6
        )


def test_model_frame_is_y_up(c3d_path, imported_lab, tmp_path):
    out = tmp_path / "model"
    assert main(["import", str(c3d_path), "--out", str(out)]) == 0
    lab = read_trc(imported_lab / "markers.trc").positions
    model = read_trc(out / "markers.trc").positions
    np.testing.assert_array_equal(model[..., 1], lab[..., 2])
    np.testing.assert_array_equal(model[..., 2], -lab[..., 1])
    grf_lab = read_sto(imported_lab / "grf.mot")
    grf_model = read_sto(out / "grf.mot")
    np.testing.assert_allclose(
        grf_model.column("1_ground_force_vy"), grf_lab.column("1_ground_force_vz")
    )
    np.testing.assert_allclose(
        grf_model.column("1_ground_force_pz"), -grf_lab.column("1_ground_force_py")
    )
    record = json.loads((out / "trial.json").read_text())
    assert record["rotation"]["name"] == "vicon"
    assert record["rotation"]["matrix"] == [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]


def _bad_inputs(c3d_path: Path, folder: Path) -> dict[str, Path]:
    folder.mkdir()
    truncated = folder / "walking5_cut.c3d"
    truncated.write_bytes(c3d_path.read_bytes()[:600_000])
    text = folder / "notes.c3d"
    text.write_text("this is not a C3D file\n")
    return {"truncated": truncated, "not C3D": text, "missing": folder / "absent.c3d"}


@pytest.mark.parametrize("case", ["truncated", "not C3D", "missing"])
def test_bad_input_exits_2_with_one_line_and_no_output(c3d_path, tmp_path, capsys, case):
    path = _bad_inputs(c3d_path, tmp_path / "inputs")[case]
    out = tmp_path / "out"
    assert main(["import", str(path), "--out", str(out)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith(f"error: {path}: ")
    assert "Traceback" not in captured.err + captured.out
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]  # no staging left


def test_console_script_reports_a_truncated_file(c3d_path, tmp_path):
    path = _bad_inputs(c3d_path, tmp_path / "inputs")["truncated"]
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, "-m", "histact", "import", str(path), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"error: {path}: is truncated: its header promises 1103 frames, the data section holds 579"
    )
    assert not out.exists()


def test_failure_while_writing_leaves_no_output_file(c3d_path, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("user file")

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(importer, "write_trc", broken)  # the first file written
    assert main(["import", str(c3d_path), "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"error: {out}: cannot write (No space left on device)"
    )
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]


def test_help_names_the_outputs_and_the_placeholder(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["import", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("markers.trc", "grf.mot", "grf.xml", "analog.sto", "trial.json", "--frame"):
        assert words in text
    assert "--loads auto" in text and "(default: 20 N)" in text


def test_inspect_knows_c3d_and_external_loads(c3d_path, imported_lab, tmp_path, capsys):
    csv_path = tmp_path / "markers.csv"
    assert main(["inspect", str(c3d_path), "--csv", str(csv_path)]) == 0
    text = capsys.readouterr().out
    for line in ("kind:  C3D motion capture", "markers:  40", "analog channels:  12",
                 "force plate columns:  18", "force plates:  1 (type 2), 2 (type 2)"):  # fmt: skip
        assert line in text
    rows = csv_path.read_text().splitlines()
    assert rows[0].split(",")[:3] == ["time", "LTH3_x", "LTH3_y"]
    assert len(rows) == 1 + 1103 and len(rows[0].split(",")) == 1 + 3 * 40
    from histact.io.external_loads import write_external_loads
    from histact.stages import import_trial

    plates = import_trial.run(c3d_path, import_trial.ImportSettings(frame="lab")).imported.loads
    write_external_loads(tmp_path / "grf.xml", plates)
    assert main(["inspect", str(tmp_path / "grf.xml")]) == 0
    text = capsys.readouterr().out
    assert "kind:  OpenSim ExternalLoads" in text
    assert "force plate2:  on PLACEHOLDER_BODY_assign_before_use; force '2_ground_force_v'" in text
