"""Inverse kinematics throughput: histact against OpenSim 4.6 in the same process.

The trial (``--frames`` frames at 100 Hz, default 1000): a smooth motion of the default model
(``configs/models/default.osim``, 22 Plug-in-Gait markers; every coordinate a sine of
0.6-1.4 Hz up to 20° or 3 cm about a point inside its range, the pelvis walking forward at up
to 1 m/s inside its ±5 m range; the toes, which no marker sees, at their default), its
markers placed by OpenSim, plus 1 mm Gaussian noise. Every marker weighs 1, no coordinate task.

Cases (OpenSim's accuracy is the tool's default, 1e-5, unless the case says otherwise):

* ``default model (clamped, as shipped)``: every coordinate is clamped, so OpenSim's
  Assembler uses its bounded optimizer, which stops about 1 mm of marker error short of the
  minimum (its angles are then degrees off histact's, which reach the constrained minimum).
* ``default model, unclamped``: the same model with every coordinate unclamped (OpenSim then
  solves unbounded; at accuracy 1e-5 it still stops a few tenths of a degree short).
* ``default model, unclamped, OpenSim accuracy 1e-6``: tight enough for OpenSim to reach the
  minimum: here the joint angles must agree to 0.1° RMS (each coordinate over the trial).
* ``default model (clamped), 1 cm soft-tissue offsets``: as the first case, with each
  marker also moved by a slow sine (0.3-1.5 Hz, 1 cm amplitude per axis) that no pose can
  follow, so the fit leaves about 1 cm RMS of marker error, as real trials do (harder for
  both: large residuals slow Gauss-Newton, and the subtalar angles then have competing
  minima).

The check before timing, in every case: histact's objective (OpenSim's IK objective, the
mean squared marker error) is not above OpenSim's in any frame (histact has found at least as
good a fit); in the last case the angles must also agree. The figures are recorded.

histact: :func:`histact.algorithms.inverse_kinematics.inverse_kinematics` on the marker table (one
call: setup, the whole-trial solve, marker errors). OpenSim: what ``InverseKinematicsTool``
does per trial: build an ``InverseKinematicsSolver`` on a ``MarkersReference`` (the same
markers and weights, already in memory) with the case's accuracy, ``assemble`` the first
frame from the default state, ``track`` every following one, reading the coordinates after
each frame. Loading the models and building the marker tables are left out of both sides.

Each side runs once to warm up, then ``--repeats`` times (:func:`common.median_time`); the
medians and the ratio OpenSim / histact are printed and written, with the agreement figures,
the machine and the versions, to ``benchmarks/results/ik.json``.

    .venv/bin/python benchmarks/bench_ik.py [--frames 1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np
import opensim as osim

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.algorithms.inverse_kinematics import inverse_kinematics  # noqa: E402
from histact.model.kinematics import marker_positions  # noqa: E402
from histact.model.osim import load_model  # noqa: E402
from histact.tables import MarkerTable  # noqa: E402

DEFAULT_MODEL = ROOT / "configs" / "models" / "default.osim"
RATE = 100.0
NOISE_M = 0.001
SOFT_TISSUE_M = 0.01
#: The unclamped case must agree to this (deg, RMS over the trial, worst coordinate).
AGREEMENT_DEG = 0.1


def smooth_motion(model, frames: int, seed: int = 1):
    """The benchmark motion (module docstring): time (frames,), Q (frames × coordinates)."""
    rng = np.random.default_rng(seed)
    time = np.arange(frames) / RATE
    Q = np.tile(model.default_values, (frames, 1))
    for k, coordinate in enumerate(model.coordinates):
        if coordinate.name.startswith("mtp_angle"):
            continue
        low, high = coordinate.range
        if coordinate.motion_type == "rotational":
            amplitude = min(np.deg2rad(20.0), 0.25 * (high - low))
            centre = np.clip(coordinate.default_value, low + amplitude, high - amplitude)
        else:
            amplitude, centre = 0.03, coordinate.default_value
        frequency, phase = rng.uniform(0.6, 1.4), rng.uniform(0, 2 * np.pi)
        Q[:, k] = centre + amplitude * np.sin(2 * np.pi * frequency * time + phase)
    # Walking forward at up to 1 m/s, inside pelvis_tx's clamped range of ±5 m.
    speed = min(1.0, 8.0 / max(time[-1], 1e-9))
    Q[:, model.coordinate_index("pelvis_tx")] += speed * (time - time[-1] / 2)
    return time, Q


def opensim_markers(model: osim.Model, Q: np.ndarray):
    """OpenSim's markers along Q: names and frames × markers × 3."""
    state = model.initSystem()
    coordinates, markers = model.getCoordinateSet(), model.getMarkerSet()
    names = [markers.get(i).getName() for i in range(markers.getSize())]
    positions = np.empty((len(Q), len(names), 3))
    for f, q in enumerate(Q):
        for k in range(coordinates.getSize()):
            coordinates.get(k).setValue(state, float(q[k]), False)
        model.realizePosition(state)
        for i in range(len(names)):
            positions[f, i] = markers.get(i).getLocationInGround(state).to_numpy()
    return names, positions


class OpenSimIK:
    """OpenSim's per-trial IK on markers already in memory (module docstring)."""

    def __init__(self, path: Path, time, names, positions, accuracy: float):
        self.model = osim.Model(str(path))
        self.default_state = self.model.initSystem()
        self.time = [float(t) for t in time]
        self.table = osim.TimeSeriesTableVec3()
        self.table.setColumnLabels(list(names))
        for t, frame in zip(self.time, positions, strict=True):
            row = osim.RowVectorVec3(len(names))
            for i, p in enumerate(frame):
                row[i] = osim.Vec3(*map(float, p))
            self.table.appendRow(t, row)
        self.table.addTableMetaDataString("Units", "m")
        self.weights = osim.SetMarkerWeights()
        for name in names:
            self.weights.cloneAndAppend(osim.MarkerWeight(name, 1.0))
        self.accuracy = accuracy
        self.coordinates = self.model.getCoordinateSet()

    def solve(self) -> np.ndarray:
        state = osim.State(self.default_state)
        reference = osim.MarkersReference(self.table, self.weights)
        solver = osim.InverseKinematicsSolver(
            self.model, reference, osim.SimTKArrayCoordinateReference(), math.inf
        )
        solver.setAccuracy(self.accuracy)
        n = self.coordinates.getSize()
        Q = np.empty((len(self.time), n))
        for f, t in enumerate(self.time):
            state.setTime(t)
            solver.assemble(state) if f == 0 else solver.track(state)
            Q[f] = [self.coordinates.get(k).getValue(state) for k in range(n)]
        return Q


def objective(model, Q, positions):
    """OpenSim's IK objective per frame (every marker weight 1, none missing)."""
    return ((marker_positions(model, Q) - positions) ** 2).sum(axis=2).mean(axis=1)


def case(name, path, time, names, positions, accuracy, args, check_angles=False) -> dict:
    model = load_model(path)
    markers = MarkerTable(
        time=time,
        frame_numbers=np.arange(1, len(time) + 1),
        labels=tuple(names),
        positions=positions,
        rate=RATE,
    )
    opensim = OpenSimIK(path, time, names, positions, accuracy)
    ours = inverse_kinematics(model, markers)
    theirs = opensim.solve()
    rotational = model.rotational
    difference = np.rad2deg(ours.Q[:, rotational] - theirs[:, rotational])
    rms_deg = float(np.sqrt((difference**2).mean(axis=0)).max())
    ratio = objective(model, ours.Q, positions) / objective(model, theirs, positions)
    if not (ratio <= 1 + 1e-6).all():
        raise SystemExit(f"{name}: histact's objective is above OpenSim's; not timing")
    if check_angles and not rms_deg <= AGREEMENT_DEG:
        raise SystemExit(f"{name}: joint angles differ by {rms_deg:.3g}° RMS; not timing")
    histact_s = median_time(lambda: inverse_kinematics(model, markers), args.repeats)
    opensim_s = median_time(opensim.solve, args.repeats)
    return comparison_row(
        name,
        len(time),
        histact_s,
        opensim_s,
        opensim_accuracy=accuracy,
        worst_coordinate_rms_difference_deg=rms_deg,
        max_abs_difference_deg=float(np.abs(difference).max()),
        objective_ratio_histact_over_opensim={
            "min": float(ratio.min()),
            "median": float(np.median(ratio)),
            "max": float(ratio.max()),
        },
        histact_marker_error_rms_mean_mm=1000 * float(ours.marker_error_rms.mean()),
        histact_iterations_mean=float(ours.iterations.mean()),
        histact_frames_converged=int((ours.status == "converged").sum()),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    osim.Logger.setLevelString("error")

    model = load_model(DEFAULT_MODEL)
    time, Q = smooth_motion(model, args.frames)
    names, positions = opensim_markers(osim.Model(str(DEFAULT_MODEL)), Q)
    rng = np.random.default_rng(7)
    positions = positions + rng.normal(0.0, NOISE_M, positions.shape)
    trial = (time, names, positions)
    shape = (1, *positions.shape[1:])
    frequency, phase = rng.uniform(0.3, 1.5, shape), rng.uniform(0, 2 * np.pi, shape)
    offsets = SOFT_TISSUE_M * np.sin(2 * np.pi * frequency * time[:, None, None] + phase)
    soft_tissue_trial = (time, names, positions + offsets)

    with tempfile.TemporaryDirectory() as directory:
        unclamped = osim.Model(str(DEFAULT_MODEL))
        for k in range(unclamped.getCoordinateSet().getSize()):
            unclamped.getCoordinateSet().get(k).set_clamped(False)
        unclamped_path = Path(directory) / "default_unclamped.osim"
        unclamped.printToXML(str(unclamped_path))
        rows = [
            case("default model (clamped, as shipped)", DEFAULT_MODEL, *trial, 1e-5, args),
            case("default model, unclamped", unclamped_path, *trial, 1e-5, args),
            case(
                "default model, unclamped, OpenSim accuracy 1e-6",
                unclamped_path,
                *trial,
                1e-6,
                args,
                check_angles=True,
            ),
            case(
                "default model (clamped), 1 cm soft-tissue offsets",
                DEFAULT_MODEL,
                *soft_tissue_trial,
                1e-5,
                args,
            ),
        ]
    print_rows(rows)
    for row in rows:
        print(
            f"{row['case']}: histact vs OpenSim worst-coordinate RMS "
            f"{row['worst_coordinate_rms_difference_deg']:.3g}°, max "
            f"{row['max_abs_difference_deg']:.3g}°; objective ratio histact/OpenSim "
            f"median {row['objective_ratio_histact_over_opensim']['median']:.4g}"
        )
    path = write_results(
        "ik",
        rows,
        repeats=args.repeats,
        noise_m=NOISE_M,
        soft_tissue_m=SOFT_TISSUE_M,
        rate_hz=RATE,
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
