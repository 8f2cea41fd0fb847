"""Inverse dynamics throughput: histact against OpenSim 4.6, side by side in one process.

The trial: ``--frames`` frames at 100 Hz of the default model (``configs/models/default.osim``,
gait2354 with a Plug-in-Gait marker set), an analytic motion (each coordinate its range
midpoint plus three sines, inside its range), written as a .mot in degrees as IK writes it, and
two ground-reaction loads (force, centre of pressure, free torque) on ``calcn_r`` and ``calcn_l``
sampled at 1 kHz, with their ExternalLoads .xml. Model loading is outside every timed run.

Cases (one row each; ratio = OpenSim time / histact time, > 1: histact is faster):

* ``tool``: the whole InverseDynamicsTool, files in and out, coordinates low-pass filtered at
  ``--lowpass`` Hz. histact: read the coordinates, GRF and .xml, then
  :func:`histact.algorithms.inverse_dynamics.generalized_forces_for_trial`, then write the .sto.
  OpenSim: ``InverseDynamicsTool.run()`` (it reads the same files, builds the system with the
  external loads, filters, splines, solves in C++, writes its .sto), its time range set to the
  motion's so that it solves the same frames and not the padding.
* ``solver``: the generalized forces alone, for given q, q̇, q̈ and the same loads. histact:
  :func:`histact.algorithms.inverse_dynamics.external_body_wrenches` and
  :func:`histact.algorithms.inverse_dynamics.inverse_dynamics` for the whole trial. OpenSim:
  ``InverseDynamicsSolver.solve(state, udot)`` frame by frame from Python (``setQ``, ``setU``,
  solve), so its time includes the bindings' per-call overhead.

Both sides are compared before timing (the relative error to the largest generalized force is
in each row). Each side runs once to warm up, then ``--repeats`` times; medians are reported
and written to ``benchmarks/results/id.json``.

    .venv/bin/python benchmarks/bench_id.py [--frames 1000] [--repeats 5] [--lowpass 6]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.algorithms.inverse_dynamics import (  # noqa: E402
    external_body_wrenches,
    generalized_forces_for_trial,
    inverse_dynamics,
)
from histact.io.external_loads import (  # noqa: E402
    ExternalForce,
    ExternalLoads,
    read_external_loads,
    write_external_loads,
)
from histact.io.sto import read_sto, write_sto  # noqa: E402
from histact.model import load_model  # noqa: E402
from histact.resources import MODELS_DIR  # noqa: E402
from histact.tables import TimeSeriesTable  # noqa: E402

MODEL_PATH = MODELS_DIR / "default.osim"
RATE_HZ = 100.0
LOAD_RATE_HZ = 1000.0
FEET = ("calcn_r", "calcn_l")


def analytic_motion(model, time, seed=0):
    """q, q̇, q̈ (frames × coordinates, SI): range midpoint plus three sines per coordinate."""
    rng = np.random.default_rng(seed)
    n = len(model.coordinates)
    low, high = model.ranges[:, 0], model.ranges[:, 1]
    span = np.minimum(high - low, np.where(model.rotational, 2.0, 1.0))
    q = np.tile(0.5 * (low + high), (time.size, 1))
    qdot, qddot = np.zeros_like(q), np.zeros_like(q)
    for _ in range(3):
        amplitude = 0.15 * span * rng.uniform(0.3, 1.0, n)
        omega = 2 * np.pi * rng.uniform(0.5, 3.0, n)
        angle = time[:, None] * omega + rng.uniform(0, 2 * np.pi, n)
        q += amplitude * np.sin(angle)
        qdot += amplitude * omega * np.cos(angle)
        qddot -= amplitude * omega**2 * np.sin(angle)
    return q, qdot, qddot


def ground_reactions(time) -> TimeSeriesTable:
    """Two plates' columns (``r_``/``l_`` force_v*, force_p*, torque_*), smooth in time."""
    labels, columns = [], []
    for prefix, phase in (("r_", 0.0), ("l_", np.pi)):
        for kind, scale, offset in (
            ("force_v", (40.0, 300.0, 15.0), (20.0, 500.0, -5.0)),
            ("force_p", (0.15, 0.0, 0.02), (0.3, 0.0, 0.1 if prefix == "r_" else -0.1)),
            ("torque_", (0.0, 4.0, 0.0), (0.0, 0.0, 0.0)),
        ):
            for axis, amplitude, centre in zip("xyz", scale, offset, strict=True):
                labels.append(f"{prefix}{kind}{axis}")
                columns.append(centre + amplitude * np.sin(2 * np.pi * 1.1 * time + phase))
    return TimeSeriesTable(time=time, labels=tuple(labels), data=np.array(columns).T, name="grf")


def write_trial(folder: Path, model, frames: int):
    """Coordinates .mot (degrees), GRF .mot and ExternalLoads .xml in ``folder``."""
    time = np.arange(frames) / RATE_HZ
    q, qdot, qddot = analytic_motion(model, time)
    in_file = np.where(model.rotational, np.rad2deg(q), q)
    coordinates = folder / "coordinates.mot"
    write_sto(
        coordinates,
        TimeSeriesTable(
            time=time, labels=model.coordinate_names, data=in_file, in_degrees=True, name="ik"
        ),
    )
    grf = folder / "grf.mot"
    load_time = np.arange(round(float(time[-1]) * LOAD_RATE_HZ) + 1) / LOAD_RATE_HZ
    write_sto(grf, ground_reactions(load_time))
    loads = ExternalLoads(
        forces=tuple(
            ExternalForce(foot, foot, f"{side}_force_v", f"{side}_force_p", f"{side}_torque_")
            for side, foot in zip(("r", "l"), FEET, strict=True)
        ),
        datafile=str(grf),
        name="benchmark_loads",
    )
    xml = folder / "grf.xml"
    write_external_loads(xml, loads)
    return time, (q, qdot, qddot), coordinates, grf, xml


# ------------------------------------------------------------------------------- the tool


def histact_tool(model, coordinates, grf, xml, out, lowpass):
    result = generalized_forces_for_trial(
        model, read_sto(coordinates), read_sto(grf), read_external_loads(xml), lowpass_hz=lowpass
    )
    write_sto(out, result.table())
    return result


def opensim_tool(osim, osim_model, coordinates, xml, folder, lowpass, time):
    tool = osim.InverseDynamicsTool()
    tool.setModel(osim_model)
    tool.setCoordinatesFileName(str(coordinates))
    tool.setExternalLoadsFileName(str(xml))
    tool.setLowpassCutoffFrequency(lowpass)
    tool.setStartTime(float(time[0]))
    tool.setEndTime(float(time[-1]))
    excluded = osim.ArrayStr()
    excluded.append("Muscles")
    tool.setExcludedForces(excluded)
    tool.setResultsDir(str(folder))
    tool.setOutputGenForceFileName("opensim_id.sto")
    if not tool.run():
        raise RuntimeError("OpenSim's InverseDynamicsTool failed")
    return folder / "opensim_id.sto"


def tool_case(osim, model, folder, time, coordinates, grf, xml, lowpass, repeats) -> dict:
    osim_model = osim.Model(str(MODEL_PATH))
    ours = histact_tool(model, coordinates, grf, xml, folder / "histact_id.sto", lowpass)
    theirs = read_sto(opensim_tool(osim, osim_model, coordinates, xml, folder, lowpass, time))
    # OpenSim's samples: its resampled grid (see histact.algorithms.motion), within 1e-6 s of ours.
    nearest = np.abs(theirs.time[None, :] - ours.time[:, None]).argmin(axis=1)
    if np.abs(theirs.time[nearest] - ours.time).max() > 1e-6:
        raise RuntimeError("OpenSim's output times are not the motion's")
    theirs_forces = np.column_stack([theirs.column(label)[nearest] for label in ours.labels])
    peak = np.abs(theirs_forces).max(axis=0)
    per_coordinate = (np.abs(ours.forces - theirs_forces).max(axis=0) / peak).max()
    if per_coordinate > 0.02:
        raise RuntimeError(f"histact and OpenSim disagree: {per_coordinate:.3g} of a peak")

    histact_s = median_time(
        lambda: histact_tool(model, coordinates, grf, xml, folder / "histact_id.sto", lowpass),
        repeats,
    )
    opensim_s = median_time(
        lambda: opensim_tool(osim, osim_model, coordinates, xml, folder, lowpass, time), repeats
    )
    return comparison_row(
        f"tool: files in/out, lowpass {lowpass:g} Hz, 2 loads",
        len(time),
        histact_s,
        opensim_s,
        coordinates=len(model.coordinates),
        resampled_before_filter=ours.motion.resampled,
        max_error_of_coordinate_peak=float(per_coordinate),
    )


# ----------------------------------------------------------------------------- the solver


def opensim_solver_setup(osim, xml, names):
    """OpenSim's model with the loads, muscles removed, its state and the map from our
    coordinate order to its generalized speeds."""
    osim_model = osim.Model(str(MODEL_PATH))
    osim_model.updForceSet().clearAndDestroy()
    osim_model.addModelComponent(osim.ExternalLoads(str(xml), True))
    state = osim_model.initSystem()
    nu = state.getNU()
    state.setU(osim.Vector(nu, 0.0))
    coordinate_set = osim_model.getCoordinateSet()
    for i, name in enumerate(names):
        coordinate_set.get(name).setSpeedValue(state, i + 1.0)
    u = np.array([state.getU().get(j) for j in range(nu)])
    index = np.array([int(np.flatnonzero(u == i + 1.0)[0]) for i in range(len(names))])
    return osim_model, state, osim.InverseDynamicsSolver(osim_model), index


def opensim_solve(osim, state, solver, index, time, q, qdot, qddot):
    nu = state.getNU()
    out = np.empty_like(q)
    values, speeds, accelerations = np.zeros((3, nu))
    for f in range(time.size):
        values[index], speeds[index], accelerations[index] = q[f], qdot[f], qddot[f]
        state.setTime(float(time[f]))
        state.setQ(osim.Vector(values.tolist()))
        state.setU(osim.Vector(speeds.tolist()))
        tau = solver.solve(state, osim.Vector(accelerations.tolist()))
        out[f] = tau.to_numpy()[index]
    return out


def histact_solve(model, loads, grf, time, q, qdot, qddot):
    wrenches = external_body_wrenches(model, q, loads, grf, time)
    return inverse_dynamics(model, q, qdot, qddot, body_wrenches=wrenches)


def solver_case(osim, model, time, motion, grf, xml, repeats) -> dict:
    q, qdot, qddot = motion
    loads, data = read_external_loads(xml), read_sto(grf)
    _keep_alive, state, solver, index = opensim_solver_setup(osim, xml, model.coordinate_names)
    ours = histact_solve(model, loads, data, time, q, qdot, qddot)
    theirs = opensim_solve(osim, state, solver, index, time, q, qdot, qddot)
    error = float(np.abs(ours - theirs).max() / np.abs(theirs).max())
    if error > 1e-6:
        raise RuntimeError(f"histact and OpenSim disagree: {error:.3g} of the largest force")
    histact_s = median_time(
        lambda: histact_solve(model, loads, data, time, q, qdot, qddot), repeats
    )
    opensim_s = median_time(
        lambda: opensim_solve(osim, state, solver, index, time, q, qdot, qddot), repeats
    )
    return comparison_row(
        "solver: given q, qdot, qddot, 2 loads",
        len(time),
        histact_s,
        opensim_s,
        coordinates=len(model.coordinates),
        max_error_of_largest_force=error,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--lowpass", type=float, default=6.0, help="cut-off for the tool, Hz")
    args = parser.parse_args()

    import opensim as osim

    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")
    model = load_model(MODEL_PATH)
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch)
        time, motion, coordinates, grf, xml = write_trial(folder, model, args.frames)
        rows = [
            tool_case(osim, model, folder, time, coordinates, grf, xml, args.lowpass, args.repeats),
            solver_case(osim, model, time, motion, grf, xml, args.repeats),
        ]
    print_rows(rows)
    write_results("id", rows, repeats=args.repeats, model=str(MODEL_PATH.name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
