"""Benchmark: reading .sto and .trc files, histact's readers beside OpenSim 4.6's file adapters.

    .venv/bin/python benchmarks/bench_io.py [--repeats 5] [--rows 30000] [--frames 20000]

Cases: a 30,000-row × 18-column .sto (histact ``read_sto`` vs ``opensim.TimeSeriesTable(path)``)
and a 20,000-frame × 40-marker .trc with 10% of the markers missing (histact ``read_trc`` vs
``opensim.TimeSeriesTableVec3(path)``, OpenSim's TRCFileAdapter). Both sides read the same
file, written once by histact; the values are checked equal before timing. Rows go to
``benchmarks/results/io.json``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.io.sto import read_sto, write_sto  # noqa: E402
from histact.io.trc import read_trc, write_trc  # noqa: E402
from histact.tables import MarkerTable, TimeSeriesTable  # noqa: E402


def opensim_matrix(table) -> np.ndarray:
    """An OpenSim TimeSeriesTable's values as rows × columns (the check, not timed)."""
    return np.array(
        [[table.getDependentColumnAtIndex(j)[i] for j in range(table.getNumColumns())]
         for i in range(table.getNumRows())]
    )  # fmt: skip


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rows", type=int, default=30_000, help="rows of the .sto case")
    parser.add_argument("--frames", type=int, default=20_000, help="frames of the .trc case")
    args = parser.parse_args()

    import opensim

    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("error")
    rng = np.random.default_rng(0)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)

        sto = scratch / "big.sto"
        table = TimeSeriesTable(
            time=np.arange(args.rows) / 1000.0,
            labels=tuple(f"c{i}" for i in range(18)),
            data=rng.normal(scale=100.0, size=(args.rows, 18)),
        )
        write_sto(sto, table)
        theirs = opensim.TimeSeriesTable(str(sto))
        check = slice(0, 200)  # the element-by-element copy out of OpenSim is slow
        np.testing.assert_array_equal(
            opensim_matrix(theirs)[check], read_sto(sto).data[check], "sto values differ"
        )
        rows.append(
            comparison_row(
                "read .sto (18 columns)",
                args.rows,
                median_time(lambda: read_sto(sto), args.repeats),
                median_time(lambda: opensim.TimeSeriesTable(str(sto)), args.repeats),
            )
        )

        trc = scratch / "big.trc"
        n_markers = 40
        positions = rng.normal(size=(args.frames, n_markers, 3))
        positions[rng.random((args.frames, n_markers)) < 0.1] = np.nan
        markers = MarkerTable(
            time=np.arange(args.frames) / 250.0,
            frame_numbers=np.arange(1, args.frames + 1),
            labels=tuple(f"M{i}" for i in range(n_markers)),
            positions=positions,
            rate=250.0,
            source_units="m",
        )
        write_trc(trc, markers, units="mm")
        ours = read_trc(trc)
        theirs = opensim.TimeSeriesTableVec3(str(trc))
        first = np.array([[theirs.getRowAtIndex(i)[j][k] for j in range(3) for k in range(3)]
                          for i in range(50)])  # fmt: skip
        np.testing.assert_allclose(
            first / 1000.0, ours.positions[:50, :3].reshape(50, 9), rtol=1e-12, atol=0
        )
        rows.append(
            comparison_row(
                f"read .trc ({n_markers} markers, 10% missing)",
                args.frames,
                median_time(lambda: read_trc(trc), args.repeats),
                median_time(lambda: opensim.TimeSeriesTableVec3(str(trc)), args.repeats),
            )
        )

    print_rows(rows)
    write_results("io", rows, repeats=args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
