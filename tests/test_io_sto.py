"""histact.io.sto: OpenSim .sto/.mot reading and writing, checked against OpenSim 4.6."""

from __future__ import annotations

import string

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from histact.errors import HistactError
from histact.io.sto import format_block, format_rows, read_sto, write_sto
from histact.tables import TimeSeriesTable


def write_text(path, text: str, newline: str = "\n"):
    path.write_bytes(text.replace("\n", newline).encode())
    return path


V1_FILE = """\
demo trial
version=1
nRows=3
nColumns=3
inDegrees=yes
endheader
time\tknee\thip
0\t1.5\t-2
0.01\tNaN\t3e-3
0.02\t2.5\t4.25E+01
"""


# --------------------------------------------------------------------------- reference files


def test_walk_grf_mot_version_1_header_and_values(reference_dir):
    table = read_sto(reference_dir / "gait10dof18musc" / "walk_grf.mot")
    assert table.name == "subject01_walk1_grf.mot"
    assert table.in_degrees is True
    assert table.header == {}
    assert table.data.shape == (1501, 18)
    assert table.labels[:3] == ("ground_force_vx", "ground_force_vy", "ground_force_vz")
    assert table.labels[6] == "1_ground_force_vx"
    assert table.time[1] == 0.0017
    assert table.time[-1] == 2.5
    assert table.column("ground_force_vx")[0] == 101.5119767
    assert table.column("ground_force_vy")[0] == 745.4661142
    assert table.column("ground_force_vz")[-1] == -28.6511314


def test_walk_ik_mot_keeps_free_text_header_lines_in_order(reference_dir):
    table = read_sto(reference_dir / "gait10dof18musc" / "walk_ik.mot")
    assert table.name == "Coordinates"
    assert table.in_degrees is True
    assert list(table.header) == [
        "Units are S.I. units (second, meters, Newtons, ...)",
        "Angles are in degrees.",
    ]
    assert table.data.shape == (15, 10)
    assert table.column("pelvis_tilt")[0] == 10.32995988
    assert table.column("pelvis_tx")[-1] == 0.62336835
    assert table.time[-1] == 0.23333333


def test_rra_kinematics_and_cmc_states(reference_dir):
    rra = read_sto(reference_dir / "gait10dof18musc" / "walk_rra_kinematics_q.sto")
    assert rra.data.shape == (2537, 10)
    assert rra.column("pelvis_tilt")[1] == 10.3133889149
    assert rra.time[-1] == 2.499
    cmc = read_sto(reference_dir / "gait10dof18musc" / "std_cmc_states.sto")
    assert cmc.name == "walk_subject_states"
    assert cmc.in_degrees is False
    assert cmc.data.shape == (404, 56)
    assert cmc.labels[0] == "/jointset/ground_pelvis/pelvis_tilt/value"
    assert cmc.data[0, 0] == 0.13394779
    assert cmc.time[0] == 0.63
    assert cmc.time[-1] == 0.895
    assert cmc.data[-1, 0] == 0.10516095


def test_old_simm_storage_header(reference_dir):
    grfs = read_sto(reference_dir / "c3d" / "std_walking5_grfs.sto")
    assert grfs.name == "ds_std_walking5_grfs.sto"
    assert grfs.header == {}
    assert grfs.data.shape == (90, 18)
    assert grfs.column("f1_1")[0] == 2.23049998
    assert grfs.column("p1_1")[0] == 918.59997559
    assert grfs.column("m1_1")[1] == 767.74223481
    assert grfs.column("m1_3")[1] == -388.61318970
    assert grfs.time[-1] == 4.4115
    assert grfs.column("f1_2")[-1] == -0.80074799
    cop = read_sto(reference_dir / "c3d" / "std_cop_walking5_grfs.sto")
    assert cop.column("p1_1")[0] == 835.94843018


def test_version_3_header_from_opensim(reference_dir):
    analog = read_sto(reference_dir / "c3d" / "std_walking5_analog.sto")
    assert analog.name == ""
    assert analog.header == {
        "DataRate": "2000.000000",
        "DataType": "double",
        "OpenSimVersion": "4.5-2023-05-26-1e9c8779a",
    }
    assert analog.data.shape == (10, 12)
    assert analog.labels == tuple(
        f"{q}{n}" for n in (1, 2) for q in ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
    )
    assert analog.column("Fx1")[0] == 1.24560809135437
    assert analog.column("Fy1")[0] == -2.230499982833862
    assert analog.time[1] == 0.5


def test_mixed_header_styles_of_arm26_motion(reference_dir):
    motion = read_sto(reference_dir / "models" / "arm26_motion.mot")
    assert motion.name == "inverse kinematics"
    assert motion.in_degrees is True  # no inDegrees line: OpenSim assumes degrees
    assert list(motion.header) == ["# SIMM Motion File Header:", "otherdata 1"]
    assert motion.data.shape == (121, 11)
    assert motion.column("r_elbow_flex")[1] == 0.92606446
    assert motion.column("r_shoulder_elev")[-1] == -0.0235666
    assert motion.time[-1] == 1.0


REFERENCE_TABLES = [
    "gait10dof18musc/walk_grf.mot",
    "gait10dof18musc/walk_ik.mot",
    "gait10dof18musc/walk_rra_kinematics_q.sto",
    "gait10dof18musc/std_cmc_states.sto",
    "c3d/std_walking5_grfs.sto",
    "c3d/std_cop_walking5_grfs.sto",
    "c3d/std_walking5_analog.sto",
    "models/arm26_motion.mot",
]


@pytest.mark.parametrize("name", REFERENCE_TABLES)
@pytest.mark.parametrize("version", [1, 3])
def test_reference_files_survive_write_then_read_bit_for_bit(
    reference_dir, tmp_path, name, version
):
    original = read_sto(reference_dir / name)
    out = tmp_path / f"copy{(reference_dir / name).suffix}"
    write_sto(out, original, version=version)
    again = read_sto(out)
    assert_same_table(again, original)


def test_crlf_line_ends_read_the_same(reference_dir, tmp_path):
    source = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    crlf = tmp_path / "walk_ik.mot"
    crlf.write_bytes(source.read_bytes().replace(b"\r\n", b"\n").replace(b"\n", b"\r\n"))
    assert b"\r\n" in crlf.read_bytes()
    assert_same_table(read_sto(crlf), read_sto(source))


# --------------------------------------------------------------------------- small files


def test_small_version_1_file_nan_in_any_case_and_e_format(tmp_path):
    path = write_text(tmp_path / "a.mot", V1_FILE.replace("NaN", "nAn"))
    table = read_sto(path)
    assert table.name == "demo trial"
    assert table.in_degrees is True
    np.testing.assert_array_equal(table.time, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(table.data, [[1.5, -2.0], [np.nan, 3e-3], [2.5, 42.5]])


def test_whitespace_separated_and_crlf(tmp_path):
    text = "version=1\nnRows=2\nnColumns=3\nendheader\ntime a  b\n  0   1 2  \n 1 NAN -3\n"
    table = read_sto(write_text(tmp_path / "ws.sto", text, newline="\r\n"))
    assert table.labels == ("a", "b")
    assert table.in_degrees is False  # version=1 without inDegrees: OpenSim reads radians
    np.testing.assert_array_equal(table.data, [[1.0, 2.0], [np.nan, -3.0]])


def test_no_data_rows_gives_an_empty_table(tmp_path):
    table = read_sto(write_text(tmp_path / "e.sto", "nRows=0\nendheader\ntime\ta\n"))
    assert table.data.shape == (0, 1)
    assert table.time.shape == (0,)


# --------------------------------------------------------------------------- malformed files


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (V1_FILE.replace("0.01\tNaN\t3e-3", "0.01\tNaN"), "line 9: short row with 2 values"),
        (V1_FILE.replace("0.01\tNaN\t3e-3", "0.01\tNaN\t3\t4"), "line 9: long row with 4 values"),
        (V1_FILE.replace("3e-3", "abc"), "line 9, column 3 (hip): 'abc' is not a number"),
        (V1_FILE.replace("\tNaN\t", "\t\t"), "line 9, column 2 (knee): empty cell"),
        (V1_FILE.replace("time\tknee", "t\tknee"), "line 7: no time column"),
        (V1_FILE.replace("endheader\n", ""), "no 'endheader' line"),
        (V1_FILE.replace("nRows=3", "nRows=4"), "line 3: header says nRows 4, but the file has 3"),
        (V1_FILE.replace("nColumns=3", "nColumns=2"), "header says nColumns 2, but the file has 3"),
        (V1_FILE.replace("nRows=3", "nRows=three"), "line 3: nRows is 'three'"),
        (V1_FILE.replace("inDegrees=yes", "inDegrees=maybe"), "line 5: inDegrees is 'maybe'"),
        (V1_FILE.replace("\thip\n", "\tknee\n"), "line 7: column label 'knee' appears twice"),
        (V1_FILE.replace("0.01\tNaN", "nan\tNaN"), "line 9: time is NaN"),
        ("", "empty file"),
        ("\n  \n", "empty file"),
        ("name x\nendheader\n", "no column labels after 'endheader'"),
    ],
)
def test_malformed_file_names_the_file_and_the_problem(tmp_path, text, expected):
    path = write_text(tmp_path / "bad.sto", text)
    with pytest.raises(HistactError) as caught:
        read_sto(path)
    assert caught.value.source == str(path)
    assert expected in caught.value.message
    assert str(path) in str(caught.value)


def test_simm_header_counts_are_checked(tmp_path):
    simm = "name s\ndatacolumns 3\ndatarows 2\nrange 0 1\nendheader\ntime\ta\tb\n0\t1\t2\n1\t3\t4\n"
    table = read_sto(write_text(tmp_path / "ok.sto", simm))
    assert table.name == "s" and table.header == {}
    with pytest.raises(HistactError, match="line 3: header says datarows 3, but the file has 2"):
        read_sto(write_text(tmp_path / "rows.sto", simm.replace("datarows 2", "datarows 3")))
    with pytest.raises(HistactError, match=r"datacolumns 2, but the file has 3 columns \(with"):
        read_sto(write_text(tmp_path / "cols.sto", simm.replace("datacolumns 3", "datacolumns 2")))


def test_a_directory_or_binary_file_is_a_histact_error(tmp_path):
    with pytest.raises(HistactError, match="cannot read the file"):
        read_sto(tmp_path)
    binary = tmp_path / "b.sto"
    binary.write_bytes(b"\x00\x01\x02endheader")
    with pytest.raises(HistactError, match="binary file"):
        read_sto(binary)


def test_missing_file_raises_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_sto(tmp_path / "absent.sto")


# --------------------------------------------------------------------------- writing


def test_written_layout_is_opensim_version_1(tmp_path):
    table = TimeSeriesTable(
        time=np.array([0.0, 0.1]),
        labels=("a", "b"),
        data=np.array([[1.0, np.nan], [0.1 + 0.2, -1e-300]]),
        name="trial",
        in_degrees=True,
        header={"DataRate": "10", "Units are S.I. units": ""},
    )
    path = tmp_path / "t.mot"
    write_sto(path, table)
    assert path.read_text().splitlines() == [
        "trial",
        "version=1",
        "nRows=2",
        "nColumns=3",
        "inDegrees=yes",
        "DataRate=10",
        "Units are S.I. units",
        "endheader",
        "time\ta\tb",
        "0.0\t1.0\tNaN",
        "0.1\t0.30000000000000004\t-1e-300",
    ]
    assert_same_table(read_sto(path), table)
    write_sto(path, table, version=3)
    assert path.read_text().splitlines()[1] == "version=3"


def test_unwritable_table_raises_and_leaves_the_old_file(tmp_path):
    path = tmp_path / "keep.sto"
    path.write_text("old content\n")
    spaced = TimeSeriesTable(time=np.zeros(1), labels=("EMG 1",), data=np.zeros((1, 1)))
    with pytest.raises(HistactError, match="contains whitespace"):
        write_sto(path, spaced)
    assert path.read_text() == "old content\n"
    write_sto(tmp_path / "v3.sto", spaced, version=3)  # version 3 allows spaces
    assert read_sto(tmp_path / "v3.sto").labels == ("EMG 1",)
    with pytest.raises(HistactError, match="not unique"):
        write_sto(path, TimeSeriesTable(time=np.zeros(1), labels=("a", "a"), data=np.zeros((1, 2))))
    with pytest.raises(HistactError, match="written from the table itself"):
        write_sto(
            path,
            TimeSeriesTable(
                time=np.zeros(1), labels=("a",), data=np.zeros((1, 1)), header={"nRows": "1"}
            ),
        )
    for keyword in ("datarows\t7", "range 0 1"):  # a bare item the reader takes for its own
        with pytest.raises(HistactError, match="written from the table itself"):
            table = TimeSeriesTable(np.zeros(1), ("a",), np.zeros((1, 1)), header={keyword: ""})
            write_sto(path, table)
    assert path.read_text() == "old content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.sto", "v3.sto"]


# --------------------------------------------------------------------------- property-based

SAFE_LABEL = st.text(string.ascii_letters + string.digits + "_./-", min_size=1, max_size=12).filter(
    lambda label: label.lower() != "time"
)
SAFE_TEXT = st.text(string.ascii_letters + string.digits + "_.-", min_size=1, max_size=12)
VALUES = st.floats(allow_nan=True, allow_infinity=False, width=64)


@st.composite
def time_series_tables(draw):
    n_rows = draw(st.integers(0, 25))
    labels = draw(st.lists(SAFE_LABEL, min_size=0, max_size=6, unique=True))
    steps = draw(arrays(np.float64, n_rows, elements=st.floats(1e-6, 10.0)))
    start = draw(st.floats(-100.0, 100.0))
    data = draw(arrays(np.float64, (n_rows, len(labels)), elements=VALUES))
    header = draw(st.dictionaries(SAFE_TEXT, SAFE_TEXT, max_size=3)).copy()
    for key in (
        "version",
        "nRows",
        "nColumns",
        "inDegrees",
        "name",
        "range",
        "datarows",
        "datacolumns",
    ):
        header.pop(key, None)
    header = {k: v for k, v in header.items() if not k.lower().startswith("endheader")}
    return TimeSeriesTable(
        time=start + np.cumsum(steps),
        labels=tuple(labels),
        data=data,
        name=draw(st.sampled_from(["", "trial 1", "Coordinates"])),
        in_degrees=draw(st.booleans()),
        header=header,
    )


@settings(
    max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    table=time_series_tables(),
    version=st.sampled_from([1, 3]),
    suffix=st.sampled_from([".sto", ".mot"]),
)
def test_write_then_read_gives_the_same_table(tmp_path, table, version, suffix):
    path = tmp_path / f"prop{suffix}"
    write_sto(path, table, version=version)
    assert_same_table(read_sto(path), table)


def assert_same_table(actual: TimeSeriesTable, expected: TimeSeriesTable) -> None:
    """Equal to the last bit (NaN where NaN, -0.0 where -0.0), labels and metadata too."""
    assert actual.labels == expected.labels
    assert actual.name == expected.name
    assert actual.in_degrees == expected.in_degrees
    assert actual.header == expected.header
    assert actual.time.tobytes() == np.asarray(expected.time, dtype=float).tobytes()
    assert actual.data.shape == expected.data.shape
    same = (actual.data == expected.data) | (np.isnan(actual.data) & np.isnan(expected.data))
    assert same.all()
    assert (np.signbit(actual.data) == np.signbit(expected.data))[~np.isnan(expected.data)].all()


# --------------------------------------------------------------------------- OpenSim 4.6


@pytest.fixture(scope="module")
def opensim():
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()  # no opensim.log in the working directory
    return osim


def opensim_table_arrays(table):
    return np.array(table.getIndependentColumn()), table.getMatrix().to_numpy()


def storage_arrays(storage, n_columns):
    times = np.array([storage.getStateVector(i).getTime() for i in range(storage.getSize())])
    values = np.array(
        [
            [storage.getStateVector(i).getData().get(j) for j in range(n_columns)]
            for i in range(storage.getSize())
        ]
    )
    return times, values


@pytest.fixture
def awkward_table():
    rng = np.random.default_rng(7)
    data = rng.normal(size=(9, 4)) * 10.0 ** rng.integers(-12, 12, size=(9, 4))
    data[0, 0] = 0.1 + 0.2
    data[1, 1] = -0.0
    # Spelled by format_block otherwise than by repr ("1e-8", "0.00003", "1e+22"): read the same.
    data[2, 2], data[3, 3], data[4, 0], data[5, 1] = 1e-8, 3.0e-5, 1e22, -2.5e-7
    return TimeSeriesTable(
        time=np.linspace(0.0, 0.08, 9),
        labels=("hip_flexion_r", "/jointset/knee_r/knee_angle_r/value", "ground_force_vx", "c"),
        data=data,
        name="histact trial",
        in_degrees=True,
        header={"DataRate": "100", "Units are S.I. units": ""},
    )


@pytest.mark.parametrize("suffix", [".sto", ".mot"])
@pytest.mark.parametrize("version", [1, 3])
def test_opensim_reads_what_we_write(opensim, tmp_path, awkward_table, suffix, version):
    path = tmp_path / f"out{suffix}"
    write_sto(path, awkward_table, version=version)

    table = opensim.TimeSeriesTable(str(path))
    times, values = opensim_table_arrays(table)
    assert list(table.getColumnLabels()) == list(awkward_table.labels)
    np.testing.assert_array_equal(times, awkward_table.time)
    np.testing.assert_array_equal(values, awkward_table.data)  # exact: shortest round-trip

    storage = opensim.Storage(str(path))
    assert storage.getName() == "histact trial"
    assert storage.isInDegrees()
    labels = storage.getColumnLabels()
    assert [labels.get(i) for i in range(labels.getSize())] == ["time", *awkward_table.labels]
    times, values = storage_arrays(storage, 4)
    np.testing.assert_array_equal(times, awkward_table.time)
    np.testing.assert_array_equal(values, awkward_table.data)


def test_opensim_reads_our_nan(opensim, tmp_path, awkward_table):
    data = awkward_table.data.copy()
    data[2, :] = np.nan
    data[5, 3] = np.nan
    with_gaps = TimeSeriesTable(
        time=awkward_table.time, labels=awkward_table.labels, data=data, name="gaps"
    )
    for version in (1, 3):
        path = tmp_path / f"gaps{version}.sto"
        write_sto(path, with_gaps, version=version)
        _, values = opensim_table_arrays(opensim.TimeSeriesTable(str(path)))
        np.testing.assert_array_equal(values, data)  # assert_array_equal matches NaN to NaN
    # OpenSim's Storage reads NaN only from version-3 files (see write_sto's docstring).
    storage = opensim.Storage(str(tmp_path / "gaps3.sto"))
    _, values = storage_arrays(storage, 4)
    np.testing.assert_array_equal(values, data)


def test_we_read_what_opensim_writes(opensim, tmp_path):
    table = opensim.TimeSeriesTable()
    table.setColumnLabels(["a", "b"])
    table.appendRow(0.0, opensim.RowVector([1.25, float("nan")]))
    table.appendRow(0.5, opensim.RowVector([-3.0e-7, 2.0]))
    table.addTableMetaDataString("inDegrees", "yes")
    path = tmp_path / "from_opensim.sto"
    opensim.STOFileAdapter.write(table, str(path))
    ours = read_sto(path)
    assert ours.labels == ("a", "b")
    assert ours.in_degrees is True
    assert ours.header["DataType"] == "double"
    np.testing.assert_array_equal(ours.time, [0.0, 0.5])
    np.testing.assert_array_equal(ours.data, [[1.25, np.nan], [-3.0e-7, 2.0]])


# --------------------------------------------------------------------------- number text


def _significant(text: str) -> tuple[str, int]:
    """The digit string and decimal exponent of a number's text ("1.5e-05" -> ("15", -5))."""
    mantissa, _, exponent = text.lstrip("-").partition("e")
    whole, _, fraction = mantissa.partition(".")
    digits = (whole + fraction).lstrip("0")
    leading = len(whole + fraction) - len((whole + fraction).lstrip("0"))
    return digits.rstrip("0") or "0", int(exponent or 0) + len(whole) - leading - 1


def test_format_block_is_exact_shortest_and_spells_nan_and_inf_as_before():
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 2**64, size=3000, dtype=np.uint64).view(np.float64)
    special = [np.nan, np.inf, -np.inf, -0.0, 0.0, 5e-324, 2.2250738585072014e-308, 1e-5,
               3e-5, 1e-8, 1e16, 1e22, 1.7976931348623157e308, 0.1 + 0.2, 100.0, -1.0]  # fmt: skip
    values = np.concatenate([bits[np.isfinite(bits)][:2984], special]).reshape(-1, 50)
    strided = values[:, ::3]  # not contiguous
    for array in (values, strided):
        lines = format_rows(array)
        cells = [line.split("\t") for line in lines]
        assert len(cells) == array.shape[0] and {len(row) for row in cells} == {array.shape[1]}
        for cell, value in zip((c for row in cells for c in row), array.ravel(), strict=True):
            if np.isnan(value):
                assert cell == "NaN"
            elif np.isinf(value):
                assert cell == ("inf" if value > 0 else "-inf")
            else:
                back = float(cell)
                assert back == value and np.signbit(back) == np.signbit(value)
                assert _significant(cell) == _significant(repr(float(value)))  # repr's digits
    last_row = format_block(values, ",").decode().split("\n")[-1].split(",")
    assert last_row[-len(special) :][:4] == ["NaN", "inf", "-inf", "-0.0"]
    assert format_rows(np.arange(4).reshape(2, 2)) == ["0.0\t1.0", "2.0\t3.0"]  # integers
    assert format_rows(np.empty((0, 3))) == [] and format_block(np.empty((0, 3))) == b""
    assert format_rows(np.empty((2, 0))) == ["", ""]
    assert format_rows(np.array([[np.nan, 1.23456]]), significant_digits=3) == ["NaN\t1.23"]


# --------------------------------------------------------------------------- size
# (how fast: benchmarks/bench_io.py, beside OpenSim's readers; never timed here)


def test_thirty_thousand_rows_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(3)
    n_rows = 30_000
    table = TimeSeriesTable(
        time=np.arange(n_rows) / 1000.0,
        labels=tuple(f"c{i}" for i in range(18)),
        data=rng.normal(scale=100.0, size=(n_rows, 18)),
    )
    path = tmp_path / "big.sto"
    write_sto(path, table)
    again = read_sto(path)
    np.testing.assert_array_equal(again.time, table.time)
    np.testing.assert_array_equal(again.data, table.data)


@pytest.mark.parametrize(
    ("header", "suffix"),
    [("version=1\n", ".mot"), ("version=1\n", ".sto"), ("", ".mot"), ("", ".sto")],
)
def test_an_absent_inDegrees_is_read_as_OpenSim_reads_it(tmp_path, header, suffix):
    import opensim

    path = tmp_path / f"motion{suffix}"
    path.write_text(f"motion\n{header}nRows=1\nnColumns=2\nendheader\ntime\tq\n0\t1\n")
    assert read_sto(path).in_degrees is opensim.Storage(str(path)).isInDegrees()


def test_parsed_once_parses_an_unchanged_file_once_and_hands_out_copies(tmp_path, monkeypatch):
    """Inside ``parsed_once`` a file is parsed once while it is unchanged (the study's trial
    task); each caller gets its own arrays; a file written anew is parsed again; outside the
    block every read parses."""
    from histact.io import sto

    path = tmp_path / "a.sto"
    table = TimeSeriesTable(np.arange(4) * 0.01, ("x", "y"), np.arange(8.0).reshape(4, 2))
    write_sto(path, table)
    parsed = []
    real = sto._read_sto
    monkeypatch.setattr(sto, "_read_sto", lambda p: parsed.append(p) or real(p))
    with sto.parsed_once():
        first, second = read_sto(path), read_sto(path)
        assert len(parsed) == 1 and first is not second and first.data is not second.data
        first.data[0, 0] = 99.0  # a caller changing its copy changes no other
        assert read_sto(path).data[0, 0] == 0.0 and len(parsed) == 1
        np.testing.assert_array_equal(second.data, table.data)
        assert second.labels == ("x", "y") and second.header == first.header
        write_sto(path, TimeSeriesTable(table.time, ("x", "y"), table.data + 1.0))
        assert read_sto(path).data[0, 0] == 1.0 and len(parsed) == 1  # written here: known
        edited = path.read_text(encoding="utf-8").replace("\n0.0\t1.0\t", "\n0.0\t7.0\t")
        other = tmp_path / "edited.sto"
        other.write_text(edited, encoding="utf-8")
        other.replace(path)  # edited outside histact's writers: a new file, parsed
        assert read_sto(path).data[0, 0] == 7.0 and len(parsed) == 2
        with sto.parsed_once():  # nested: the same tables
            read_sto(path)
        assert len(parsed) == 2
    read_sto(path)
    read_sto(path)
    assert len(parsed) == 4 and sto._PARSED.tables is None
    with sto.parsed_once(), pytest.raises(FileNotFoundError):  # as outside the block
        read_sto(tmp_path / "missing.sto")


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    table=time_series_tables(),
    version=st.sampled_from([1, 3]),
    padded=st.sampled_from(["", "name", "header", "label"]),
)
def test_a_table_written_inside_parsed_once_reads_back_as_its_parse(
    tmp_path, table, version, padded
):
    """A table written inside ``parsed_once`` (by ``write_sto`` or a stage's ``table_writer``
    through ``write_files``) is read back without parsing where its text reads back as the
    table itself, and whatever is read equals what parsing the file gives, to the last bit;
    a name, label or header item with blanks around it (which the reader strips) is parsed."""
    import dataclasses

    from histact.io import sto
    from histact.stages.base import table_writer, write_files

    if padded == "name":
        table = dataclasses.replace(table, name=" trial 1")
    elif padded == "header":
        table = dataclasses.replace(table, header={**table.header, "Units": " N "})
    elif padded == "label" and version == 3 and table.labels:
        table = dataclasses.replace(table, labels=(table.labels[0] + " ", *table.labels[1:]))
    regular = padded in ("", "label" if version == 1 or not table.labels else "-")
    with sto.parsed_once():
        write_sto(tmp_path / "a.sto", table, version=version)
        write_files(tmp_path, {"b.sto": table_writer(table, version=version)})
        parses = len(sto._PARSED.tables)
        read = [read_sto(tmp_path / n) for n in ("a.sto", "b.sto")]
        new_parses = len(sto._PARSED.tables) - parses
    for name, table_read in zip(("a.sto", "b.sto"), read, strict=True):
        assert_same_table(table_read, sto._read_sto(tmp_path / name))
    if regular and len(table.time):
        assert new_parses == 0  # both remembered when written
    elif padded in ("name", "header"):
        assert new_parses == 2


def test_parsed_once_is_per_thread(tmp_path):
    """The study's thread executor runs trial tasks on threads: each thread's block is its
    own, and none is left active when they end in any order."""
    import threading

    from histact.io import sto

    path = tmp_path / "a.sto"
    write_sto(path, TimeSeriesTable(np.arange(3.0), ("x",), np.ones((3, 1))))
    entered, leave_first = threading.Barrier(2), threading.Event()
    seen = {}

    def task(name: str) -> None:
        with sto.parsed_once():
            read_sto(path)
            seen[name] = id(sto._PARSED.tables)
            entered.wait()
            if name == "b":
                leave_first.set()  # b leaves its block while a is still in its own
            else:
                leave_first.wait()
        seen[f"{name} after"] = sto._PARSED.tables

    threads = [threading.Thread(target=task, args=(n,)) for n in "ab"]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert seen["a"] != seen["b"] and seen["a after"] is None and seen["b after"] is None
    assert sto._PARSED.tables is None
