"""histact.io.trc: .trc marker files in metres, checked against OpenSim 4.6's TRCFileAdapter."""

from __future__ import annotations

import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from histact.errors import HistactError
from histact.io.trc import read_trc, write_trc
from histact.tables import MarkerTable

SMALL = (
    "PathFileType\t4\t(X/Y/Z)\tsmall.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\t"
    "OrigNumFrames\n"
    "100\t100\t3\t2\tmm\t100\t1\t3\n"
    "Frame#\tTime\tA\t\t\tB\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
    "\n"
    "1\t0.00\t1\t2\t3\t4\t5\t6\n"
    "2\t0.01\t10\t20\t30\t40\t50\t60\n"
    "3\t0.02\t100\t200\t300\t400\t500\t600\n"
)


def write_text(path, text: str):
    path.write_bytes(text.encode())
    return path


# --------------------------------------------------------------------------- reference files


def test_example_format_blank_cells_and_nan_spellings(reference_dir):
    markers = read_trc(reference_dir / "formats" / "exampleFormat.trc")
    assert markers.labels == ("marker1", "marker2", "marker3")
    assert markers.rate == 100.0
    assert markers.source_units == "m"
    assert markers.header == {
        "DataRate": "100",
        "CameraRate": "100",
        "NumFrames": "5",
        "NumMarkers": "3",
        "Units": "m",
        "OrigDataRate": "100",
        "OrigDataStartFrame": "1",
        "OrigNumFrames": "5",
    }
    np.testing.assert_array_equal(markers.frame_numbers, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(markers.time, [0.01, 0.02, 0.03, 0.04, 0.05])
    missing = np.isnan(markers.positions).any(axis=2)
    # Frame 1: marker1 blank; frame 3: marker2 written "Nan nan NAN".
    np.testing.assert_array_equal(missing, [[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(markers.marker("marker1")[1], [-0.273, 0.0745, -1.57])
    np.testing.assert_array_equal(markers.marker("marker3")[4], [-0.0517, 0.305, -1.7])


def test_e_format_numbers(reference_dir):
    markers = read_trc(reference_dir / "formats" / "dataWithEformat.trc")
    assert markers.positions.shape == (5, 14, 3)
    assert markers.labels[0] == "RFAsuperior" and markers.labels[-1] == "RFAulna"
    assert markers.rate == 119.88012
    assert markers.time[1] == 0.016683
    np.testing.assert_array_equal(markers.marker("RFAsuperior")[0], [-0.273, 0.0746, -1.57])
    np.testing.assert_array_equal(markers.marker("RFAulna")[4], [-0.164, 0.072, -1.42])
    np.testing.assert_array_equal(markers.marker("LCLAV")[0], [0.135, 0.255, -1.64])
    assert not np.isnan(markers.positions).any()


def test_opensim_c3d_export_in_mm_with_shifted_labels(reference_dir):
    # Its label line puts a blank cell before each label and only two cells per marker.
    markers = read_trc(reference_dir / "c3d" / "std_walking5_markers.trc")
    assert markers.positions.shape == (112, 40, 3)
    assert markers.labels[:3] == ("LTH3", "T10", "LTB2")
    assert markers.labels[-1] == "RKJC"
    assert markers.source_units == "mm"
    assert markers.rate == 250.0
    assert markers.time[53] == 2.12
    np.testing.assert_allclose(markers.marker("LTH3")[53], [1.167, 0.39266, 0.65014], rtol=1e-15)
    np.testing.assert_allclose(markers.marker("T10")[53], [1.3181, 0.52479, 1.2937], rtol=1e-15)
    np.testing.assert_allclose(markers.marker("LTH3")[-1], [-2.3368, 0.25318, 0.6152], rtol=1e-15)
    assert np.isnan(markers.marker("T10")[-1]).all()
    assert np.isnan(markers.positions[0]).all()


def test_gait_markers_with_trailing_tabs_in_mm(reference_dir):
    markers = read_trc(reference_dir / "gait10dof18musc" / "walk_markers.trc")
    assert markers.positions.shape == (10, 41, 3)
    assert markers.labels[:2] == ("R.ASIS", "L.ASIS")
    assert markers.rate == 60.0
    assert markers.header["NumFrames"] == "10"
    np.testing.assert_allclose(markers.marker("R.ASIS")[0], [0.61724762, 1.05527502, 0.17078198])
    np.testing.assert_allclose(markers.marker("R.ASIS")[-1], [0.63773926, 1.05785437, 0.14471632])
    assert markers.time[-1] == 0.15


REFERENCE_TRC = [
    "formats/exampleFormat.trc",
    "formats/dataWithEformat.trc",
    "c3d/std_walking5_markers.trc",
    "gait10dof18musc/walk_markers.trc",
]


@pytest.mark.parametrize("name", REFERENCE_TRC)
def test_reference_files_survive_write_then_read(reference_dir, tmp_path, name):
    original = read_trc(reference_dir / name)
    write_trc(tmp_path / "copy.trc", original)
    again = read_trc(tmp_path / "copy.trc")
    assert_same_markers(again, original, units=original.source_units)
    assert again.header == original.header  # the eight fields, spelled as the file had them


# --------------------------------------------------------------------------- small files


def test_units_are_converted_to_metres(tmp_path):
    for units, scale in (("mm", 1e-3), ("cm", 1e-2), ("m", 1.0)):
        markers = read_trc(
            write_text(tmp_path / f"{units}.trc", SMALL.replace("\tmm\t", f"\t{units}\t"))
        )
        assert markers.source_units == units
        np.testing.assert_allclose(
            markers.marker("B")[2], np.array([400, 500, 600]) * scale, rtol=1e-15
        )


def test_space_separated_file(tmp_path):
    spaced = "\n".join(" ".join(line.split()) for line in SMALL.splitlines()) + "\n"
    markers = read_trc(write_text(tmp_path / "spaces.trc", spaced))
    assert markers.labels == ("A", "B")
    np.testing.assert_allclose(markers.marker("A")[1], [0.01, 0.02, 0.03], rtol=1e-15)


def test_rows_may_omit_missing_trailing_markers(tmp_path):
    text = SMALL.replace("2\t0.01\t10\t20\t30\t40\t50\t60\n", "2\t0.01\t10\t20\t30\n")
    text = text.replace(
        "3\t0.02\t100\t200\t300\t400\t500\t600\n", "3\t0.02\t\t\t\t400\t500\t600\t\n"
    )
    markers = read_trc(write_text(tmp_path / "short.trc", text))
    np.testing.assert_allclose(markers.marker("A")[1], [0.01, 0.02, 0.03], rtol=1e-15)
    assert np.isnan(markers.marker("B")[1]).all()
    assert np.isnan(markers.marker("A")[2]).all()
    np.testing.assert_allclose(markers.marker("B")[2], [0.4, 0.5, 0.6], rtol=1e-15)


def test_one_missing_coordinate_makes_the_marker_missing(tmp_path):
    markers = read_trc(write_text(tmp_path / "one.trc", SMALL.replace("\t4\t5\t6", "\t4\tNaN\t6")))
    assert np.isnan(markers.marker("B")[0]).all()


def test_crlf_line_ends(tmp_path):
    crlf = read_trc(write_text(tmp_path / "crlf.trc", SMALL.replace("\n", "\r\n")))
    assert_same_markers(crlf, read_trc(write_text(tmp_path / "lf.trc", SMALL)), units="mm")


# --------------------------------------------------------------------------- malformed files


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (SMALL.replace("\t3\t2\tmm", "\t4\t2\tmm"), "NumFrames is 4 but the file has 3 data rows"),
        (SMALL.replace("\t3\t2\tmm", "\t3\t3\tmm"), "NumMarkers is 3 but line 4 names 2 markers"),
        (SMALL.replace("\tmm\t", "\tinch\t"), "line 3: unknown Units 'inch'"),
        (SMALL.replace("\t5\t6\n", "\t5\t6\t7\n"), "line 7: row has 9 columns"),
        (SMALL.replace("\t4\t5\t6\n", "\t4\n"), "line 7: row has 6 columns"),
        (SMALL.replace("\t50\t", "\tx\t"), "line 8, column 7 (B Y): 'x' is not a number"),
        (SMALL.replace("2\t0.01", "2.5\t0.01"), "line 8: Frame# is not a whole number"),
        (SMALL.replace("2\t0.01", "2\t"), "line 8: Time is missing"),
        (SMALL.replace("\tX2\tY2\tZ2", ""), "line 5 has 3 X/Y/Z labels for 2 markers"),
        (SMALL.replace("\tB\t", "\tA\t"), "marker labels appear twice: A"),
        (SMALL.replace("Frame#", "Frame"), "line 4: the column labels do not start with Frame#"),
        (SMALL.replace("100\t100\t3", "fast\t100\t3"), "line 3: DataRate is 'fast'"),
        (SMALL.replace("\t3\t2\tmm", "\tthree\t2\tmm"), "line 3: NumFrames is 'three'"),
        (SMALL.replace("\tUnits", ""), "line 2 names 7 header fields but line 3 has 8 values"),
        (SMALL.replace("PathFileType", "Path"), "not a TRC file"),
        ("", "empty file"),
        ("PathFileType\t4\n", "the header is incomplete"),
    ],
)
def test_malformed_file_names_the_file_and_what_disagrees(tmp_path, text, expected):
    path = write_text(tmp_path / "bad.trc", text)
    with pytest.raises(HistactError) as caught:
        read_trc(path)
    assert caught.value.source == str(path)
    assert expected in caught.value.message


# --------------------------------------------------------------------------- writing


def test_written_layout_is_opensims(tmp_path):
    markers = read_trc(write_text(tmp_path / "in.trc", SMALL))
    write_trc(tmp_path / "out.trc", markers, units="m")
    lines = (tmp_path / "out.trc").read_text().splitlines()
    assert lines[:7] == [
        "PathFileType\t4\t(X/Y/Z)\tout.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\t"
        "OrigNumFrames",
        "100\t100\t3\t2\tm\t100\t1\t3",
        "Frame#\tTime\tA\t\t\tB\t\t",
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2",
        "",
        "1\t0.0\t0.001\t0.002\t0.003\t0.004\t0.005\t0.006",
    ]


def test_bad_units_or_labels_raise_and_write_nothing(tmp_path):
    markers = read_trc(write_text(tmp_path / "in.trc", SMALL))
    with pytest.raises(HistactError, match="unknown units 'furlong'"):
        write_trc(tmp_path / "out.trc", markers, units="furlong")
    tabbed = MarkerTable(
        time=markers.time,
        frame_numbers=markers.frame_numbers,
        labels=("A\tB", "C"),
        positions=markers.positions,
        rate=markers.rate,
    )
    with pytest.raises(HistactError, match="cannot be written"):
        write_trc(tmp_path / "out.trc", tabbed)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.trc"]


# --------------------------------------------------------------------------- property-based

SAFE_LABEL = st.text(string.ascii_letters + string.digits + "_.:-", min_size=1, max_size=10)
POSITIONS = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_subnormal=False)


@st.composite
def marker_tables(draw):
    n_frames = draw(st.integers(1, 30))
    labels = draw(st.lists(SAFE_LABEL, min_size=1, max_size=6, unique=True))
    positions = draw(arrays(np.float64, (n_frames, len(labels), 3), elements=POSITIONS))
    missing = draw(arrays(np.bool_, (n_frames, len(labels))))
    positions[missing] = np.nan
    rate = draw(st.floats(0.5, 10_000.0))
    first_frame = draw(st.integers(0, 1000))
    return MarkerTable(
        time=draw(st.floats(-10.0, 10.0)) + np.arange(n_frames) / rate,
        frame_numbers=np.arange(first_frame, first_frame + n_frames),
        labels=tuple(labels),
        positions=positions,
        rate=rate,
        source_units=draw(st.sampled_from(["mm", "m"])),
    )


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(markers=marker_tables(), units=st.sampled_from([None, "mm", "m", "cm"]))
def test_write_then_read_gives_the_same_markers(tmp_path, markers, units):
    path = tmp_path / "prop.trc"
    write_trc(path, markers, units=units)
    again = read_trc(path)
    assert_same_markers(again, markers, units=units or markers.source_units)


def assert_same_markers(actual: MarkerTable, expected: MarkerTable, *, units: str) -> None:
    """Same labels, frames, times and NaN pattern; positions exact in metres, and within the
    one rounding of the unit scaling each way (relative 3e-16) in mm or cm."""
    assert actual.labels == expected.labels
    assert actual.source_units == units
    assert actual.rate == expected.rate
    np.testing.assert_array_equal(actual.frame_numbers, expected.frame_numbers)
    assert actual.time.tobytes() == np.asarray(expected.time, dtype=float).tobytes()
    np.testing.assert_array_equal(np.isnan(actual.positions), np.isnan(expected.positions))
    if units == "m":
        np.testing.assert_array_equal(actual.positions, expected.positions)
    else:
        np.testing.assert_allclose(actual.positions, expected.positions, rtol=3e-16, atol=0)


# --------------------------------------------------------------------------- OpenSim 4.6


@pytest.fixture(scope="module")
def opensim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log in the working directory
    return osim


def vec3_table_positions(table) -> np.ndarray:
    n_rows, n_cols = table.getNumRows(), table.getNumColumns()
    return np.array(
        [
            [[table.getRowAtIndex(i)[j][k] for k in range(3)] for j in range(n_cols)]
            for i in range(n_rows)
        ]
    )


@pytest.mark.parametrize(("units", "per_metre"), [("mm", 1000.0), ("m", 1.0)])
def test_opensim_reads_what_we_write(opensim, tmp_path, units, per_metre):
    rng = np.random.default_rng(11)
    positions = rng.normal(scale=0.8, size=(6, 3, 3))
    positions[2, 1] = np.nan
    markers = MarkerTable(
        time=np.arange(6) / 120.0,
        frame_numbers=np.arange(1, 7),
        labels=("LASI", "R.Knee", "C7"),
        positions=positions,
        rate=120.0,
        source_units="mm",
    )
    path = tmp_path / "ours.trc"
    write_trc(path, markers, units=units)
    table = opensim.TimeSeriesTableVec3(str(path))
    assert list(table.getColumnLabels()) == ["LASI", "R.Knee", "C7"]
    assert table.getTableMetaDataString("Units") == units
    assert float(table.getTableMetaDataString("DataRate")) == 120.0
    np.testing.assert_array_equal(np.array(table.getIndependentColumn()), markers.time)
    in_file_units = vec3_table_positions(table)
    # OpenSim parses the same decimals we wrote: identical to ours scaled to the file's unit.
    np.testing.assert_array_equal(in_file_units, positions * per_metre)
    np.testing.assert_allclose(in_file_units / per_metre, positions, rtol=3e-16, atol=0)


def test_we_read_what_opensim_writes(opensim, tmp_path, reference_dir):
    source = reference_dir / "formats" / "exampleFormat.trc"
    written = tmp_path / "by_opensim.trc"
    opensim.TRCFileAdapter.write(opensim.TimeSeriesTableVec3(str(source)), str(written))
    assert_same_markers(read_trc(written), read_trc(source), units="m")


# --------------------------------------------------------------------------- speed


def test_twenty_thousand_frames_of_forty_markers_round_trip_exactly(tmp_path):
    # How fast: benchmarks/bench_io.py, beside OpenSim's reader; never timed here.
    rng = np.random.default_rng(5)
    n_frames, n_markers = 20_000, 40
    positions = rng.normal(size=(n_frames, n_markers, 3))
    positions[rng.random((n_frames, n_markers)) < 0.1] = np.nan
    markers = MarkerTable(
        time=np.arange(n_frames) / 250.0,
        frame_numbers=np.arange(1, n_frames + 1),
        labels=tuple(f"M{i}" for i in range(n_markers)),
        positions=positions,
        rate=250.0,
        source_units="m",
    )
    path = tmp_path / "big.trc"
    write_trc(path, markers)
    again = read_trc(path)
    np.testing.assert_array_equal(again.positions, positions)
    np.testing.assert_array_equal(again.time, markers.time)
