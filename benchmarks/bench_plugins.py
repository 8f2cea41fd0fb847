"""Benchmark: the history plug-ins against the static optimization of the same trial.

Issue 6 asks that a plug-in cost under 1% of the static optimization of the same trial
(Kosterina et al. 2013 report their plug-in took "approximately 10% of time used by CMC").
Two references, on arm26 with arm26_motion.mot: OpenSim 4.6's StaticOptimization, run
through its AnalyzeTool in this process (the plug-ins run on the muscle table read back from
that run, ``histact.history.read_opensim_so``), and histact's own static optimization of the
same trial (``histact.algorithms.static_optimization.static_optimization_for_trial``, coordinates
file
to activations, no reserves, as OpenSim without a reserve file).

    .venv/bin/python benchmarks/bench_plugins.py [--repeats 5] [--final-time 1.0]

Rows: ``case, frames, histact_median_s, opensim_median_s, histact_fps, opensim_fps, ratio``
(ratio = OpenSim time / histact time, so the plug-in's share of the SO time is 1/ratio), also
written to ``benchmarks/results/plugins.json``. A second set of rows times the plug-ins alone
on a synthetic trial of gait size (no OpenSim counterpart).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.algorithms.static_optimization import static_optimization_for_trial  # noqa: E402
from histact.history import read_opensim_so  # noqa: E402
from histact.io.sto import read_sto  # noqa: E402
from histact.model import load_model  # noqa: E402
from histact.muscle_table import MuscleTable  # noqa: E402
from histact.plugins import get_plugin  # noqa: E402

SHARED = Path(os.environ.get("HISTACT_SHARED", ROOT.parent / "shared"))
PLUGINS = ("kosterina2013", "mcgowan2010")


def run_opensim(opensim, results_dir: Path, final_time: float, with_muscle_analysis: bool):
    models = SHARED / "reference" / "models"
    tool = opensim.AnalyzeTool()
    tool.setName("arm26")
    tool.setModelFilename(str(models / "arm26.osim"))
    tool.setCoordinatesFileName(str(models / "arm26_motion.mot"))
    tool.setLowpassCutoffFrequency(6.0)
    tool.setInitialTime(0.0)
    tool.setFinalTime(final_time)
    tool.setResultsDir(str(results_dir))
    tool.setSolveForEquilibrium(True)
    so = opensim.StaticOptimization()
    so.setStartTime(0.0)
    so.setEndTime(final_time)
    so.setUseModelForceSet(True)
    tool.getAnalysisSet().cloneAndAppend(so)
    if with_muscle_analysis:
        ma = opensim.MuscleAnalysis()
        ma.setStartTime(0.0)
        ma.setEndTime(final_time)
        ma.setComputeMoments(False)
        tool.getAnalysisSet().cloneAndAppend(ma)
    results_dir.mkdir(parents=True, exist_ok=True)
    setup = results_dir / "setup.xml"
    tool.printToXML(str(setup))
    loaded = opensim.AnalyzeTool(str(setup))  # model loading is outside the timed run
    start = time.perf_counter()
    loaded.run()
    return time.perf_counter() - start


def synthetic_table(frames: int, muscles: int) -> MuscleTable:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, frames / 100.0, frames)
    phase = 2 * np.pi * t[:, None] + rng.uniform(0, 2 * np.pi, muscles)
    shape = (frames, muscles)
    activation = np.clip(0.3 + 0.3 * np.sin(phase), 0.0, 1.0)
    f_lv = 1000.0 * np.ones(shape)
    return MuscleTable(
        time=t,
        muscles=tuple(f"m{i}" for i in range(muscles)),
        activation=activation,
        force=activation * f_lv,
        fiber_length=0.1 + 0.01 * np.sin(phase),
        fiber_velocity=0.02 * np.pi * np.cos(phase),
        mt_length=0.4 + 0.02 * np.sin(phase),
        mt_velocity=0.04 * np.pi * np.cos(phase),
        f_lv=f_lv,
        cos_alpha=np.ones(shape),
        passive_force=np.zeros(shape),
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--final-time", type=float, default=1.0, help="end of the arm26 trial")
    args = parser.parse_args()

    import opensim

    opensim.Logger.removeFileSink()
    opensim.Logger.setLevelString("error")
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        run_opensim(opensim, scratch / "table", args.final_time, with_muscle_analysis=True)
        # repair: OpenSim's fiber equilibrium fails at one frame of this trial (see the tests)
        table = read_opensim_so(scratch / "table" / "arm26", scratch / "table", repair=True).table
        so_times = [
            run_opensim(opensim, scratch / f"so{i}", args.final_time, with_muscle_analysis=False)
            for i in range(args.repeats + 1)
        ][1:]
    opensim_median = statistics.median(so_times)

    models = SHARED / "reference" / "models"
    model = load_model(models / "arm26.osim")
    coordinates = read_sto(models / "arm26_motion.mot")

    def histact_so():
        return static_optimization_for_trial(
            model,
            coordinates,
            None,
            None,
            lowpass_hz=6.0,
            time_range=(0.0, args.final_time),
            reserves=(),
        )

    histact_so_median = median_time(histact_so, args.repeats)
    for name in PLUGINS:
        plugin = get_plugin(name)
        params = plugin.resolve()
        result = plugin.run(table, params)
        # Both sides must describe the same trial: with c = 1 the force is OpenSim's F*
        # wherever A_mod needed no clipping.
        inside = (result.activation_mod > 0) & (result.activation_mod < 1)
        assert inside.mean() > 0.9 and np.array_equal(
            result.force_total[inside], table.force[inside]
        ), name
        median = median_time(
            lambda plugin=plugin, params=params: plugin.run(table, params), args.repeats
        )
        rows.append(
            comparison_row(
                f"arm26 {name} vs OpenSim StaticOptimization",
                table.n_frames,
                median,
                opensim_median,
                muscles=len(table.muscles),
                plugin_share_of_so=median / opensim_median,
            )
        )
        rows.append(
            {
                "case": f"arm26 {name} vs histact static optimization",
                "frames": table.n_frames,
                "muscles": len(table.muscles),
                "histact_median_s": median,
                "opensim_median_s": None,
                "histact_so_median_s": histact_so_median,
                "histact_fps": table.n_frames / median,
                "opensim_fps": None,
                "ratio": histact_so_median / median,
                "plugin_share_of_so": median / histact_so_median,
            }
        )
    big = synthetic_table(10_000, 92)
    for name in PLUGINS:
        plugin = get_plugin(name)
        params = plugin.resolve()
        median = median_time(
            lambda plugin=plugin, params=params: plugin.run(big, params), args.repeats
        )
        rows.append(
            {
                "case": f"synthetic {name} alone",
                "frames": big.n_frames,
                "muscles": len(big.muscles),
                "histact_median_s": median,
                "opensim_median_s": None,
                "histact_fps": big.n_frames / median,
                "opensim_fps": None,
                "ratio": None,
                "plugin_share_of_so": None,
            }
        )

    print_rows(rows)
    for row in rows:
        if row["plugin_share_of_so"] is not None:
            print(f"{row['case']}: plug-in = {100 * row['plugin_share_of_so']:.3f}% of SO time")
    write_results("plugins", rows, repeats=args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
