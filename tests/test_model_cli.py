"""``histact model info|export`` and ``histact analyze markers``, checked against OpenSim 4.6."""

from __future__ import annotations

import json

import numpy as np
import pytest

from histact.cli import main
from histact.io.sto import read_sto, write_sto
from histact.io.trc import read_trc
from histact.model import load_model
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")


def test_model_info_lists_what_the_model_holds(reference_dir, capsys):
    assert main(["model", "info", str(reference_dir / "models" / "gait10dof18musc.osim")]) == 0
    out = capsys.readouterr().out
    assert "coordinates (10):" in out
    assert "knee_angle_r: rotational, default 0°, range [-120°, 10°]" in out
    assert "pelvis_tx: translational, default 0 m, range [-5 m, 5 m]" in out
    assert "muscles (18):\n  Millard2012EquilibriumMuscle (18): hamstrings_r," in out
    assert "markers (39):" in out and "  Sternum on /bodyset/torso" in out
    assert "bodies (12, plus ground):" in out and "  pelvis: 11.3752 kg" in out
    assert "ignored (cannot change a result):\n  visual geometry ignored" in out


def test_model_info_of_a_bad_file_is_one_error_line(tmp_path, capsys):
    path = tmp_path / "old.osim"
    path.write_text('<OpenSimDocument Version="20302"><Model name="m"/></OpenSimDocument>')
    assert main(["model", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: OpenSimDocument Version 20302 is older than OpenSim 3")
    assert "Traceback" not in err and err.count("\n") == 1


def test_model_export_writes_a_model_opensim_loads(reference_dir, tmp_path, capsys):
    out = tmp_path / "out" / "arm26.osim"
    source = reference_dir / "models" / "arm26.osim"
    assert main(["model", "export", "--model", str(source), "--out", str(out)]) == 0
    assert "6 muscles, 3 markers" in capsys.readouterr().out
    opensim_model = osim.Model(str(out))
    opensim_model.initSystem()
    assert opensim_model.getMuscles().getSize() == 6
    assert opensim_model.getMarkerSet().getSize() == 3
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["arm26.osim"]  # no leftovers


def test_model_export_help_names_the_default(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["model", "export", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--model default|FILE" in text and "configs/models/default.osim" in text
    with pytest.raises(SystemExit) as stop:
        main(["model", "export"])
    assert stop.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_model_export_of_a_missing_file_is_one_error_line(tmp_path, capsys):
    missing = tmp_path / "nope.osim"
    assert (
        main(["model", "export", "--model", str(missing), "--out", str(tmp_path / "x.osim")]) == 2
    )
    assert capsys.readouterr().err == f"error: {missing}: no such file\n"
    assert not (tmp_path / "x.osim").exists()


def _opensim_markers_along(model_path, motion_path):
    """OpenSim's marker locations for every row of a motion file, its degrees converted by
    OpenSim's own convertDegreesToRadians."""
    model = osim.Model(str(model_path))
    state = model.initSystem()
    storage = osim.Storage(str(motion_path))
    if storage.isInDegrees():
        model.getSimbodyEngine().convertDegreesToRadians(storage)
    labels = storage.getColumnLabels()
    coordinates = model.getCoordinateSet()
    markers = model.getMarkerSet()
    rows = []
    for r in range(storage.getSize()):
        values = storage.getStateVector(r).getData()
        for c in range(1, labels.getSize()):
            name = labels.get(c)
            if coordinates.contains(name):
                coordinates.get(name).setValue(state, values.get(c - 1), False)
        model.realizePosition(state)
        rows.append(
            [markers.get(m).getLocationInGround(state).to_numpy() for m in range(markers.getSize())]
        )
    return np.array(rows)


def test_analyze_markers_places_markers_where_opensim_does(reference_dir, tmp_path, capsys):
    model_path = reference_dir / "models" / "gait10dof18musc.osim"
    motion_path = reference_dir / "gait10dof18musc" / "walk_ik.mot"  # inDegrees=yes
    out = tmp_path / "markers.trc"
    args = ["analyze", "markers", "--model", str(model_path), "--coordinates", str(motion_path)]
    assert main([*args, "--out", str(out)]) == 0
    assert "39 markers × 15 frames" in capsys.readouterr().out
    written = read_trc(out)
    expected = _opensim_markers_along(model_path, motion_path)
    assert written.source_units == "m"
    assert written.labels == load_model(model_path).marker_names
    np.testing.assert_allclose(written.positions, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(written.time, read_sto(motion_path).time)
    record = json.loads((tmp_path / "markers.trc.json").read_text())
    assert (
        record["model"]["path"] == str(model_path.resolve())
        and len(record["model"]["sha256"]) == 64
    )
    assert record["parameters"] == {
        "units": "m",
        "in_degrees": "file",
        "rotations_read_in_degrees": True,
    }
    assert record["coordinates_missing_set_to_default"] == []

    # The same motion with OpenSim 4 state-path labels and one coordinate missing.
    table = read_sto(motion_path)
    model = load_model(model_path)
    keep = [i for i, label in enumerate(table.labels) if label != "lumbar_extension"]
    renamed = TimeSeriesTable(
        table.time,
        tuple(f"{model.coordinate(table.labels[i]).path}/value" for i in keep),
        table.data[:, keep],
        "states",
        in_degrees=True,
    )
    states = tmp_path / "states.sto"
    write_sto(states, renamed)
    again = tmp_path / "again.trc"
    assert main([*args[:5], str(states), "--out", str(again)]) == 0
    assert "1 coordinates missing, left at default" in capsys.readouterr().out
    torso = [i for i, m in enumerate(model.markers) if model.bodies[m.body].name == "torso"]
    others = [i for i in range(len(model.markers)) if i not in torso]
    np.testing.assert_allclose(
        read_trc(again).positions[:, others], expected[:, others], atol=1e-12
    )
    assert not np.allclose(read_trc(again).positions[:, torso], expected[:, torso], atol=1e-3)
    record = json.loads((tmp_path / "again.trc.json").read_text())
    assert record["coordinates_missing_set_to_default"] == ["lumbar_extension"]


def test_analyze_markers_without_model_coordinates_writes_nothing(reference_dir, tmp_path, capsys):
    table = TimeSeriesTable(np.array([0.0, 0.1]), ("elbow",), np.zeros((2, 1)), "q")
    motion = tmp_path / "q.mot"
    write_sto(motion, table)
    out = tmp_path / "markers.trc"
    model_path = reference_dir / "models" / "arm26.osim"
    code = main(
        ["analyze", "markers", "--model", str(model_path), "--coordinates", str(motion),
         "--out", str(out)]
    )  # fmt: skip
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {motion}: no column names a coordinate of model 'arm26'")
    assert not out.exists() and not (tmp_path / "markers.trc.json").exists()


def test_in_degrees_yes_reads_an_old_simm_motion_as_opensims_storage_does(
    reference_dir, tmp_path, capsys
):
    """arm26_motion.mot has no inDegrees line; OpenSim's Storage assumes degrees for it."""
    model_path = reference_dir / "models" / "arm26.osim"
    motion_path = reference_dir / "models" / "arm26_motion.mot"
    assert osim.Storage(str(motion_path)).isInDegrees()
    expected = _opensim_markers_along(model_path, motion_path)
    args = ["analyze", "markers", "--model", str(model_path), "--coordinates", str(motion_path)]
    runs = {}
    for choice in ("yes", "no", "file"):
        out = tmp_path / f"{choice}.trc"
        assert main([*args, "--in-degrees", choice, "--out", str(out)]) == 0
        runs[choice] = read_trc(out).positions
    np.testing.assert_allclose(runs["yes"], expected, atol=1e-12)
    assert not np.allclose(runs["no"], expected, atol=1e-3)
    as_read = "yes" if read_sto(motion_path).in_degrees else "no"
    np.testing.assert_array_equal(runs["file"], runs[as_read])
    record = json.loads((tmp_path / "yes.trc.json").read_text())
    assert record["parameters"]["in_degrees"] == "yes"


def test_default_names_the_default_model_in_every_stage(tmp_path):
    from histact.cli import build_parser
    from histact.resources import DEFAULT_MODEL

    parser = build_parser()
    for argv in (
        ["analyze", "markers", "--coordinates", "q.mot", "--out", "m.trc"],
        ["ik", "--markers", "x.trc", "--out", "ik.mot"],
        ["id", "--coordinates", "q.mot", "--out", "id.sto"],
        ["so", "--coordinates", "q.mot", "--out", "so"],
    ):
        args = parser.parse_args([*argv, "--model", "default"])
        assert args.model == DEFAULT_MODEL and DEFAULT_MODEL.is_file()
        assert parser.parse_args([*argv, "--model", "my.osim"]).model.name == "my.osim"
