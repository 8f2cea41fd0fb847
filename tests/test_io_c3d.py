"""read_c3d against OpenSim 4's own parse of walking5.c3d (C3DFileAdapter reference files).

The reference files are OpenSim's output in the C3D's units (mm, N, N·mm), subsampled (every
10th marker frame, every 100th analog sample for forces, every 1000th for analog, plus the last
sample). They are parsed here with a few lines of NumPy so that this test does not depend on
the project's own STO/TRC readers.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from histact.errors import HistactError
from histact.frames import VICON, rotation_from_matrix
from histact.io.c3d import read_c3d

MM = 1e-3


def read_reference_table(path: Path) -> tuple[list[str], np.ndarray]:
    """An OpenSim .sto (any header): the labels and the numbers (time in column 0)."""
    lines = path.read_text().splitlines()
    end = next(i for i, line in enumerate(lines) if line.strip().lower() == "endheader")
    labels = lines[end + 1].split()
    rows = [[float(x) for x in line.split()] for line in lines[end + 2 :] if line.strip()]
    return labels, np.array(rows)


def read_reference_trc(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """The reference .trc: labels, times and positions (frames × markers × 3, NaN kept)."""
    lines = path.read_text().splitlines()
    labels = [label for label in lines[3].split("\t")[2:] if label.strip()]
    rows = [line.split("\t") for line in lines[6:] if line.strip()]
    times = np.array([float(row[1]) for row in rows])
    values = np.array(
        [[float(x) if x.strip() else np.nan for x in row[2 : 2 + 3 * len(labels)]] for row in rows]
    )
    return labels, times, values.reshape(len(rows), len(labels), 3)


@pytest.fixture(scope="module")
def c3d_dir(reference_dir) -> Path:
    return reference_dir / "c3d"


@pytest.fixture(scope="module")
def walking5(c3d_dir):
    return read_c3d(c3d_dir / "walking5.c3d", frame="lab")


def sample_indices(times: np.ndarray, rate: float) -> np.ndarray:
    indices = np.rint(times * rate).astype(int)
    assert np.allclose(indices / rate, times, atol=1e-9), "reference times are not on the clock"
    return indices


def test_walking5_shapes_rates_and_units(walking5):
    assert walking5.point_rate == 250.0
    assert walking5.analog_rate == 2000.0
    assert walking5.markers.positions.shape == (1103, 40, 3)
    assert walking5.analog.data.shape == (8824, 12)
    assert walking5.marker_units_in_file == "mm"
    assert walking5.analog_units[:6] == ("N", "N", "N", "Nmm", "Nmm", "Nmm")
    assert [plate.type for plate in walking5.plates] == [2, 2]
    assert walking5.plates[0].channels == ("Fx1", "Fy1", "Fz1", "Mx1", "My1", "Mz1")
    assert walking5.plates[0].force.shape == (8824, 3)
    assert walking5.rotation.name == "lab"
    np.testing.assert_allclose(walking5.markers.time[[0, 1, -1]], [0.0, 0.004, 1102 / 250])


def test_walking5_markers_match_opensim(walking5, c3d_dir):
    labels, times, reference_mm = read_reference_trc(c3d_dir / "std_walking5_markers.trc")
    assert labels == list(walking5.markers.labels)
    frames = sample_indices(times, walking5.point_rate)
    assert len(frames) == 112 and frames[-1] == 1102
    ours_mm = walking5.markers.positions[frames] / MM
    # Same missing-marker pattern (residual < 0 -> NaN), and a real share of it.
    np.testing.assert_array_equal(np.isnan(ours_mm), np.isnan(reference_mm))
    assert 0.1 < np.isnan(reference_mm).mean() < 0.9
    # The reference prints 5 significant digits: agree to half a unit in the 5th digit.
    present = ~np.isnan(reference_mm)
    relative = np.abs(ours_mm[present] - reference_mm[present]) / np.abs(reference_mm[present])
    assert relative.max() <= 5e-5


def test_walking5_plate_wrench_at_plate_centre_matches_opensim(walking5, c3d_dir):
    labels, reference = read_reference_table(c3d_dir / "std_walking5_grfs.sto")
    assert labels[:4] == ["time", "f1_1", "f1_2", "f1_3"] and len(labels) == 19
    samples = sample_indices(reference[:, 0], walking5.analog_rate)
    assert len(samples) == 90 and samples[-1] == 8823
    for plate in walking5.plates:
        base = 1 + 9 * (plate.number - 1)
        force = reference[:, base : base + 3]  # N
        point = reference[:, base + 3 : base + 6] * MM  # mm -> m
        moment = reference[:, base + 6 : base + 9] * MM  # N·mm -> N·m
        # The reference prints 8 decimals: 5e-9 N and 5e-9 N·mm of rounding on top of 1e-6.
        np.testing.assert_allclose(plate.force[samples], force, rtol=1e-6, atol=5e-9)
        np.testing.assert_allclose(plate.moment[samples], moment, rtol=1e-6, atol=5e-12)
        np.testing.assert_allclose(np.broadcast_to(plate.centre, point.shape), point, atol=5e-12)
        assert np.abs(plate.force[samples, 2]).max() > 700  # a real stance, not only noise


def test_walking5_centre_of_pressure_matches_opensim_where_loaded(walking5, c3d_dir):
    _, reference = read_reference_table(c3d_dir / "std_cop_walking5_grfs.sto")
    samples = sample_indices(reference[:, 0], walking5.analog_rate)
    for plate in walking5.plates:
        base = 1 + 9 * (plate.number - 1)
        loaded = reference[:, base + 2] > 20.0
        assert loaded.sum() >= 10
        cop = reference[loaded, base + 3 : base + 6] * MM
        free_moment = reference[loaded, base + 6 : base + 9] * MM
        np.testing.assert_allclose(plate.centre_of_pressure[samples][loaded], cop, atol=1e-4)
        np.testing.assert_allclose(
            plate.free_moment[samples][loaded], free_moment, rtol=1e-6, atol=5e-12
        )


def test_walking5_analog_matches_opensim(walking5, c3d_dir):
    labels, reference = read_reference_table(c3d_dir / "std_walking5_analog.sto")
    assert labels[1:] == list(walking5.analog.labels)
    samples = sample_indices(reference[:, 0], walking5.analog_rate)
    # The reference keeps every 1000th sample and the last one.
    np.testing.assert_array_equal(samples, [*range(0, 8001, 1000), 8823])
    np.testing.assert_allclose(walking5.analog.time[samples], reference[:, 0], atol=1e-12)
    np.testing.assert_allclose(walking5.analog.data[samples], reference[:, 1:], rtol=1e-12)


def test_wrench_identity_and_unloaded_plate_has_zero_centre_of_pressure(walking5):
    for plate in walking5.plates:
        loaded = plate.loaded
        assert 0.05 < loaded.mean() < 0.5
        # moment about the centre = free moment + (CoP - centre) × force, where loaded
        arm = plate.centre_of_pressure[loaded] - plate.centre
        rebuilt = plate.free_moment[loaded] + np.cross(arm, plate.force[loaded])
        np.testing.assert_allclose(rebuilt, plate.moment[loaded], atol=1e-9)
        # unloaded: zero, finite, even where ezc3d's division by a tiny Fz runs off to metres
        assert np.all(np.isfinite(plate.centre_of_pressure))
        assert np.all(plate.centre_of_pressure[~loaded] == 0.0)
        assert np.all(plate.free_moment[~loaded] == 0.0)
        assert np.all(plate.force[loaded, 2] > 20.0)
        assert np.all(plate.force[~loaded, 2] <= 20.0)


def test_unloaded_threshold_is_a_parameter(c3d_dir):
    strict = read_c3d(c3d_dir / "walking5.c3d", frame="lab", unloaded_below_newtons=200.0)
    assert all(np.all(plate.force[plate.loaded, 2] > 200.0) for plate in strict.plates)
    assert strict.parameters()["unloaded_below_newtons"] == 200.0
    with pytest.raises(HistactError, match="unloaded_below_newtons"):
        read_c3d(c3d_dir / "walking5.c3d", unloaded_below_newtons=-1.0)


def test_model_frame_is_the_vicon_rotation_of_the_lab_frame(walking5, c3d_dir):
    model = read_c3d(c3d_dir / "walking5.c3d")  # default: frame="model", rotation "vicon"
    assert model.rotation.name == "vicon"
    np.testing.assert_array_equal(VICON.matrix, [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    lab = walking5.markers.positions
    ours = model.markers.positions
    np.testing.assert_array_equal(ours[..., 0], lab[..., 0])
    np.testing.assert_array_equal(ours[..., 1], lab[..., 2])  # lab up -> model Y
    np.testing.assert_array_equal(ours[..., 2], -lab[..., 1])
    for lab_plate, model_plate in zip(walking5.plates, model.plates, strict=True):
        np.testing.assert_allclose(model_plate.force[:, 1], lab_plate.force[:, 2])
        np.testing.assert_allclose(
            model_plate.centre_of_pressure, VICON.apply(lab_plate.centre_of_pressure)
        )
        np.testing.assert_array_equal(model_plate.loaded, lab_plate.loaded)
    turned = rotation_from_matrix([[0, -1, 0], [1, 0, 0], [0, 0, 1]], name="z90")
    custom = read_c3d(c3d_dir / "walking5.c3d", rotation=turned)
    np.testing.assert_allclose(custom.markers.positions[..., 1], lab[..., 0])
    with pytest.raises(HistactError, match="proper rotation"):
        rotation_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(HistactError, match="not known"):
        read_c3d(c3d_dir / "walking5.c3d", rotation="qualisys-upside-down")


@pytest.mark.parametrize("size", [100, 3000, 7000, 500_000, 1_136_000])
def test_truncated_copy_fails_naming_the_file(c3d_dir, tmp_path, size):
    whole = (c3d_dir / "walking5.c3d").read_bytes()
    assert size < len(whole)
    cut = tmp_path / "walking5_cut.c3d"
    cut.write_bytes(whole[:size])
    with pytest.raises(HistactError) as caught:
        read_c3d(cut)
    assert caught.value.source == str(cut)
    assert "truncated" in caught.value.message or "cannot be read" in caught.value.message


def test_not_a_c3d_empty_and_missing_files(tmp_path):
    text = tmp_path / "notes.c3d"
    text.write_text("frame,x,y,z\n1,2,3,4\n" * 100)
    empty = tmp_path / "empty.c3d"
    empty.write_bytes(b"")
    for path, message in [
        (text, "not a C3D file"),
        (empty, "empty"),
        (tmp_path / "missing.c3d", "no such file"),
        (tmp_path, "not a file"),
    ]:
        with pytest.raises(HistactError, match=message) as caught:
            read_c3d(path)
        assert caught.value.source == str(path)


def _rewrite_plates(source: Path, target: Path, types, calibration=None) -> Path:
    """A copy of ``source`` with other FORCE_PLATFORM:TYPE (and CAL_MATRIX) values, via ezc3d."""
    import ezc3d

    c3d = ezc3d.c3d(str(source))
    # Setting the value keeps the parameter's C3D type (INT); add_parameter would make it FLOAT.
    c3d["parameters"]["FORCE_PLATFORM"]["TYPE"]["value"] = np.array(types)
    if calibration is not None:
        c3d.add_parameter("FORCE_PLATFORM", "CAL_MATRIX", calibration)
    c3d.write(str(target))
    return target


def test_unsupported_plate_types_name_the_plate(c3d_dir, tmp_path):
    source = c3d_dir / "walking5.c3d"
    kistler = _rewrite_plates(source, tmp_path / "type3.c3d", [2, 3])
    with pytest.raises(HistactError, match=r"force plate 2 is of type 3 \(8 channels\)"):
        read_c3d(kistler)
    uncalibrated = _rewrite_plates(source, tmp_path / "type4.c3d", [4, 2])
    with pytest.raises(HistactError, match=r"force plate 1 is of type 4 but .*CAL_MATRIX"):
        read_c3d(uncalibrated)


def test_type4_plate_with_calibration_matrix(c3d_dir, tmp_path, walking5):
    source = c3d_dir / "walking5.c3d"
    # Identity calibration: type 4 must give exactly the type 2 wrench.
    identity = np.repeat(np.eye(6)[:, :, None], 2, axis=2)
    calibrated = read_c3d(
        _rewrite_plates(source, tmp_path / "type4_id.c3d", [4, 4], identity), frame="lab"
    )
    for plate, reference in zip(calibrated.plates, walking5.plates, strict=True):
        assert plate.type == 4
        np.testing.assert_allclose(plate.calibration_matrix, np.eye(6))
        np.testing.assert_allclose(plate.force, reference.force, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(plate.moment, reference.moment, rtol=1e-12, atol=1e-9)
    # A calibration doubling Fz doubles the vertical force.
    doubled = identity.copy()
    doubled[2, 2, 0] = 2.0
    scaled = read_c3d(
        _rewrite_plates(source, tmp_path / "type4_x2.c3d", [4, 4], doubled), frame="lab"
    )
    np.testing.assert_allclose(
        scaled.plates[0].force[:, 2], 2 * walking5.plates[0].force[:, 2], rtol=1e-12
    )
    np.testing.assert_allclose(scaled.plates[1].force, walking5.plates[1].force, rtol=1e-12)


def test_reading_leaves_the_file_alone(c3d_dir, tmp_path):
    copy = tmp_path / "walking5.c3d"
    shutil.copyfile(c3d_dir / "walking5.c3d", copy)
    before = copy.read_bytes()
    read_c3d(copy)
    assert copy.read_bytes() == before


def _ezc3d_platforms(path: Path) -> list[dict]:
    import ezc3d

    return ezc3d.c3d(str(path), extract_forceplat_data=True)["data"]["platform"]


def _assert_same_platforms(ours: dict, theirs: list[dict]) -> None:
    for index, platform in ours.items():
        for key, value in theirs[index].items():
            if isinstance(value, str):
                assert platform[key] == value
            else:  # bit for bit, in ezc3d's layout (3 × samples)
                expected = np.asarray(value, dtype=float)
                assert np.asarray(platform[key]).shape == expected.shape, key
                assert np.ascontiguousarray(platform[key]).tobytes() == expected.tobytes(), key


def test_plates_computed_whole_trial_are_ezc3d_s_values_bit_for_bit(c3d_dir, tmp_path, monkeypatch):
    import ezc3d

    from histact.io import c3d as c3d_module

    source = c3d_dir / "walking5.c3d"
    opened = ezc3d.c3d(str(source))

    def no_sample_by_sample(platform):
        raise AssertionError("type 2 plates are computed on the whole trial")

    monkeypatch.setattr(c3d_module, "_CHECKED_PLATES", {})
    with monkeypatch.context() as patch:
        patch.setattr(c3d_module, "_ezc3d_samples", no_sample_by_sample)
        ours = c3d_module._platforms(source, opened, [0, 1])
    _assert_same_platforms(ours, _ezc3d_platforms(source))
    # The geometry checked, a second read of it (another trial of the lab) takes the same
    # arithmetic without ezc3d's plates, with the same bits.
    assert len(c3d_module._CHECKED_PLATES) == 1
    from ezc3d import ezc3d as swig

    def no_ezc3d_plates(*args):
        raise AssertionError("a checked geometry is not computed by ezc3d again")

    with monkeypatch.context() as patch:
        patch.setattr(swig, "ForcePlatforms", no_ezc3d_plates)
        again = c3d_module._platforms(source, opened, [0, 1])
    _assert_same_platforms(again, _ezc3d_platforms(source))

    # A whole-trial result one unit in the last place off is caught, and ezc3d's taken.
    monkeypatch.setattr(c3d_module, "_CHECKED_PLATES", {})
    exact = c3d_module._type2_samples

    def off_by_one_ulp(*args):
        samples = exact(*args)
        samples["Tz"] = np.nextafter(samples["Tz"], np.inf)
        return samples

    monkeypatch.setattr(c3d_module, "_type2_samples", off_by_one_ulp)
    _assert_same_platforms(c3d_module._platforms(source, opened, [0, 1]), _ezc3d_platforms(source))
    # Other plate types: ezc3d's values, sample by sample.
    type4 = _rewrite_plates(
        source, tmp_path / "type4.c3d", [4, 1], np.repeat(np.eye(6)[:, :, None], 2, axis=2)
    )
    _assert_same_platforms(
        c3d_module._platforms(type4, ezc3d.c3d(str(type4)), [0, 1]), _ezc3d_platforms(type4)
    )
