"""Static optimization for a whole trial: histact against OpenSim 4.6 in the same process.

The problem (both sides): the default model (``configs/models/default.osim``, gait2354: 23
coordinates, 54 Thelen2003 muscles) doing repeated squats (2 s per squat, knees to 70°,
``--rate`` Hz), its ground reactions Σ m·(a − g) split between the feet, a reserve
CoordinateActuator on every free coordinate (optimal force 1 where muscles cross, 1000 where
none does), uniform cost, exponent 2. OpenSim: ``AnalyzeTool`` with a ``StaticOptimization``
analysis (IPOPT, convergence 1e-4, as shipped), timed around ``AnalyzeTool.run()`` (the model
is loaded before the clock starts). histact: :func:`histact.algorithms.static_optimization.
static_optimization_for_trial` on the in-memory tables (inverse dynamics, paths, rigid-tendon
forces and the batched solve: everything from coordinates to activations).

``--sparse-qp`` also solves the 16x case's QP (the muscle-crossed block, captured from the
histact run) as one block-diagonal sparse problem with OSQP and Clarabel, where they are
installed (they are not histact dependencies: ``pip install osqp clarabel`` in a scratch
environment), to compare with histact's batched dual Newton solver on the same numbers.

Cases: ``--frames`` N (1x), 4N and 16N frames for histact, to show that its time grows
linearly with the frames; OpenSim on 1x and 4x (16x with ``--opensim-16x``; it takes minutes).
Before timing, the activations of the two are compared (RMSE must be <= 0.01). The ratio of a
row whose OpenSim time was not measured uses OpenSim's frames per second at 4x.

    .venv/bin/python benchmarks/bench_so.py [--frames 100] [--repeats 5] [--opensim-repeats 1]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import opensim as osim

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.algorithms.static_optimization import (  # noqa: E402
    free_coordinates,
    read_reserves,
    static_optimization_for_trial,
)
from histact.io.external_loads import (  # noqa: E402
    read_external_loads,
)
from histact.io.sto import read_sto  # noqa: E402
from histact.model import load_model  # noqa: E402
from histact.model.paths import muscle_paths  # noqa: E402
from histact.resources import MODELS_DIR  # noqa: E402
from histact.subjects.model_trials import squat_files  # noqa: E402

MODEL = MODELS_DIR / "default.osim"
AGREEMENT_RMSE = 0.01


def squats(model, directory: Path, frames: int, rate: float):
    """Coordinates, GRF and loads files of ``frames`` frames of repeated 2 s squats."""
    time_ = np.arange(frames) / rate
    ik, grf, loads = squat_files(model, directory, time_, period=2.0, prefix=f"squat_{frames}")
    return ik, grf, loads, float(time_[-1])


def write_reserves(path: Path, model) -> Path:
    arms = muscle_paths(model, model.default_values[None, :], moment_arms=False).crossed
    crossed = {c for c, hit in zip(model.coordinate_names, arms.any(axis=0), strict=True) if hit}
    items = "".join(
        f'<CoordinateActuator name="{c}_reserve"><coordinate>{c}</coordinate>'
        f"<optimal_force>{1.0 if c in crossed else 1000.0}</optimal_force>"
        "<min_control>-Inf</min_control><max_control>Inf</max_control></CoordinateActuator>"
        for c in free_coordinates(model)
    )
    path.write_text(
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
        f'<ForceSet name="reserves"><objects>{items}</objects><groups/></ForceSet>'
        "</OpenSimDocument>\n"
    )
    return path


def opensim_tool(directory: Path, ik: Path, loads: Path, reserves: Path, end: float, tag: str):
    """An AnalyzeTool with StaticOptimization, its model loaded (not yet run)."""
    tool = osim.AnalyzeTool()
    tool.setName(f"so_{tag}")
    tool.setModelFilename(str(MODEL))
    tool.setCoordinatesFileName(str(ik))
    tool.setLowpassCutoffFrequency(-1.0)
    tool.setExternalLoadsFileName(str(loads))
    files = osim.ArrayStr()
    files.append(str(reserves))
    tool.setForceSetFiles(files)
    tool.setReplaceForceSet(False)
    tool.setInitialTime(0.0)
    tool.setFinalTime(end)
    tool.setResultsDir(str(directory / f"opensim_{tag}"))
    analysis = osim.StaticOptimization()
    analysis.setStartTime(0.0)
    analysis.setEndTime(end)
    analysis.setUseModelForceSet(True)
    analysis.setActivationExponent(2.0)
    analysis.setUseMusclePhysiology(True)
    analysis.setConvergenceCriterion(1e-4)
    analysis.setMaxIterations(100)
    tool.getAnalysisSet().cloneAndAppend(analysis)
    setup = directory / f"setup_{tag}.xml"
    tool.printToXML(str(setup))
    return osim.AnalyzeTool(str(setup)), directory / f"opensim_{tag}"


def time_opensim(directory, ik, loads, reserves, end, tag, repeats):
    """Median wall time of AnalyzeTool.run() (a fresh tool each run, model loaded first)."""
    times = []
    for k in range(repeats):
        tool, out = opensim_tool(directory, ik, loads, reserves, end, f"{tag}_{k}")
        start = time.perf_counter()
        tool.run()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), out


def sparse_qp_rows(model, coordinates, grf_table, loads, reserves, repeats) -> list[dict]:
    """Time the batched solver and, where installed, OSQP and Clarabel on one QP."""
    import histact.algorithms.static_optimization as so

    captured = {}
    original = so.solve_batched_qp

    def capture(A, b, weights, lower, upper, **options):
        if not captured:
            captured.update(A=np.asarray(A), b=np.asarray(b), lower=lower, upper=upper)
            captured["weights"] = np.broadcast_to(weights, np.shape(lower)).copy()
        return original(A, b, weights, lower, upper, **options)

    so.solve_batched_qp = capture
    try:
        static_optimization_for_trial(model, coordinates, grf_table, loads, reserves=reserves)
    finally:
        so.solve_batched_qp = original
    A, b, weights = captured["A"], captured["b"], captured["weights"]
    lower, upper = np.asarray(captured["lower"]), np.asarray(captured["upper"])
    frames, constraints, variables = A.shape
    reference = original(A, b, weights, lower, upper).x

    def row(name, seconds, x, note=""):
        return {
            "solver": name,
            "frames": frames,
            "shape": [frames, constraints, variables],
            "median_s": seconds,
            "max_constraint_error": float(np.abs(np.einsum("fcx,fx->fc", A, x) - b).max()),
            "max_difference_from_histact": float(np.abs(x - reference).max()),
            "note": note,
        }

    rows = [
        row(
            "histact batched dual Newton",
            median_time(lambda: original(A, b, weights, lower, upper), repeats),
            reference,
        )
    ]
    try:
        import scipy.sparse as sparse

        blocks = sparse.block_diag([sparse.csc_matrix(a) for a in A], format="csc")
        P = sparse.diags(2.0 * weights.ravel(), format="csc")
        q = np.zeros(frames * variables)
    except ImportError:  # pragma: no cover
        return rows
    try:
        import osqp

        C = sparse.vstack([blocks, sparse.eye(frames * variables)], format="csc")
        low = np.concatenate([b.ravel(), np.maximum(lower.ravel(), -1e30)])
        high = np.concatenate([b.ravel(), np.minimum(upper.ravel(), 1e30)])
        for eps in (1e-4, 1e-8):
            result = {}

            def solve(eps=eps, result=result):
                solver = osqp.OSQP()
                solver.setup(
                    P, q, C, low, high, eps_abs=eps, eps_rel=eps, verbose=False, max_iter=200000
                )
                result["x"] = solver.solve().x.reshape(frames, variables)

            seconds = median_time(solve, min(repeats, 3))
            rows.append(row(f"OSQP {osqp.__version__}", seconds, result["x"], f"eps {eps:g}"))
    except ImportError:
        rows.append({"solver": "OSQP", "note": "not installed"})
    try:
        import clarabel

        finite_low, finite_high = np.isfinite(lower.ravel()), np.isfinite(upper.ravel())
        identity = sparse.eye(frames * variables, format="csc")
        G = sparse.vstack([blocks, -identity[finite_low], identity[finite_high]], format="csc")
        h = np.concatenate([b.ravel(), -lower.ravel()[finite_low], upper.ravel()[finite_high]])
        cones = [
            clarabel.ZeroConeT(frames * constraints),
            clarabel.NonnegativeConeT(int(finite_low.sum() + finite_high.sum())),
        ]
        result = {}

        def solve_clarabel():
            settings = clarabel.DefaultSettings()
            settings.verbose = False
            solution = clarabel.DefaultSolver(P, q, G, h, cones, settings).solve()
            result["x"] = np.array(solution.x).reshape(frames, variables)

        seconds = median_time(solve_clarabel, min(repeats, 3))
        rows.append(row("Clarabel", seconds, result["x"], "interior point, default settings"))
    except ImportError:
        rows.append({"solver": "Clarabel", "note": "not installed"})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100, help="frames of the 1x case")
    parser.add_argument("--rate", type=float, default=50.0, help="frame rate (Hz)")
    parser.add_argument("--repeats", type=int, default=5, help="histact repeats")
    parser.add_argument("--opensim-repeats", type=int, default=1, help="OpenSim repeats")
    parser.add_argument("--opensim-16x", action="store_true", help="also time OpenSim at 16x")
    parser.add_argument(
        "--sparse-qp", action="store_true", help="time OSQP/Clarabel on the 16x QP if installed"
    )
    args = parser.parse_args()
    osim.Logger.setLevelString("error")
    osim.Logger.removeFileSink()
    model = load_model(MODEL)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        directory = Path(scratch)
        reserves_path = write_reserves(directory / "reserves.xml", model)
        reserves = read_reserves(reserves_path, model)
        opensim_fps = None
        qp_rows: list[dict] = []
        for factor in (1, 4, 16):
            frames = args.frames * factor
            ik, grf, loads_path, end = squats(model, directory, frames, args.rate)
            coordinates, grf_table = read_sto(ik), read_sto(grf)
            loads = read_external_loads(loads_path)

            def run_histact(coordinates=coordinates, grf_table=grf_table, loads=loads):
                return static_optimization_for_trial(
                    model, coordinates, grf_table, loads, reserves=reserves
                )[0]

            result = run_histact()
            histact_s = median_time(run_histact, args.repeats)
            extra = {"model": "default (gait2354, 54 Thelen2003 muscles)", "factor": factor}
            if factor < 16 or args.opensim_16x:
                opensim_s, out = time_opensim(
                    directory,
                    ik,
                    loads_path,
                    reserves_path,
                    end,
                    str(frames),
                    args.opensim_repeats,
                )
                theirs = read_sto(next(out.glob("*_StaticOptimization_activation.sto")))
                rows_ = [int(np.argmin(np.abs(theirs.time - t))) for t in result.time]
                cols = [theirs.labels.index(m) for m in model.muscle_names]
                difference = result.activation - theirs.data[rows_][:, cols]
                rmse = float(np.sqrt(np.mean(difference**2)))
                if rmse > AGREEMENT_RMSE:
                    raise SystemExit(f"histact and OpenSim disagree: activation RMSE {rmse:.4f}")
                extra.update(activation_rmse=rmse, activation_max=float(np.abs(difference).max()))
                opensim_fps = frames / opensim_s
            else:
                opensim_s = frames / opensim_fps
                extra["opensim_estimated_from"] = "frames per second at 4x"
            rows.append(comparison_row(f"squat {factor}x", frames, histact_s, opensim_s, **extra))
            print_rows(rows[-1:])
            if factor == 16 and args.sparse_qp:
                qp_rows = sparse_qp_rows(
                    model, coordinates, grf_table, loads, reserves, args.repeats
                )
    print()
    print_rows(rows)
    for row in rows:
        print(
            f"{row['case']}: histact {row['histact_median_s'] * 1e3 / row['frames']:.3f} ms/frame"
        )
    for row in qp_rows:
        print("QP:", ", ".join(f"{k}={v}" for k, v in row.items()))
    path = write_results(
        "so",
        rows,
        repeats=args.repeats,
        opensim_repeats=args.opensim_repeats,
        sparse_qp=qp_rows,
    )
    print(f"wrote {path} (cpu_count {os.cpu_count()})")


if __name__ == "__main__":
    main()
