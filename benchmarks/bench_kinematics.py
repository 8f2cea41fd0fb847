"""Model geometry for a whole trial: histact against OpenSim 4.6 in the same process.

Cases (``--frames`` frames each, default 1000):

* ``markers``: the 39 markers of ``gait10dof18musc.osim`` along its RRA walking trial
  (``walk_rra_kinematics_q.sto``, 1 kHz, degrees converted for the rotational coordinates).
* ``default model: markers + muscle lengths + moment arms``: the issue's case. The default
  model (``configs/models/default.osim``: 22 markers, 54 muscles, 158 crossed muscle–coordinate
  pairs) along the same walking trial (its 10 coordinates; the other 13 stay at their
  defaults, as OpenSim leaves them).
* ``arm26 (wraps): muscle lengths + moment arms``: the 6 muscles of ``arm26.osim`` over its
  cylinder and ellipsoid wraps, along ``arm26_motion.mot`` resampled linearly to ``--frames``
  frames.

histact: one call per quantity on the frames × coordinates array
(:func:`histact.model.marker_positions`, :func:`histact.model.paths.muscle_paths`, which
returns the moment arms about every coordinate, exactly 0 where a muscle crosses nothing).
OpenSim: for each frame ``Coordinate.setValue`` for every coordinate (no assembly),
``Model.realizePosition``, then ``Marker.getLocationInGround`` for every marker,
``Muscle.getLength`` for every muscle and ``Muscle.computeMomentArm`` for every coordinate the
muscle crosses (the coordinates where its moment arm is not identically 0; OpenSim's
MuscleAnalysis would also call it for the others). This is how the OpenSim Python API computes
them, so the OpenSim time includes the per-call overhead of its bindings.

Both answers are compared before timing (they must agree to 1e-9 m). Each side runs once to
warm up, then ``--repeats`` times (:func:`common.median_time`); the medians and the ratio
OpenSim / histact are printed and written with the machine and versions to
``benchmarks/results/kinematics.json``.

    .venv/bin/python benchmarks/bench_kinematics.py [--frames 1000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import opensim as osim

ROOT = Path(__file__).resolve().parents[1]

from common import comparison_row, median_time, print_rows, write_results  # noqa: E402

from histact.io.sto import read_sto  # noqa: E402
from histact.model import coordinates_from_table, load_model, marker_positions  # noqa: E402
from histact.model.paths import muscle_paths  # noqa: E402
from histact.resources import MODELS_DIR  # noqa: E402

SHARED = Path(os.environ.get("HISTACT_SHARED", ROOT.parent / "shared"))
REFERENCE = SHARED / "reference"
WALK = REFERENCE / "gait10dof18musc" / "walk_rra_kinematics_q.sto"
#: Both sides must agree to this (m) before they are timed.
AGREEMENT = 1e-9


@dataclass
class OpenSimGeometry:
    """One OpenSim model and state, and the components a case asks about."""

    model: osim.Model
    state: osim.State
    coordinates: list
    markers: list
    muscles: list
    crossed: list  # per muscle: the coordinates (objects) it crosses

    @classmethod
    def load(cls, path, coordinate_names, markers=True, crossed=None):
        model = osim.Model(str(path))
        state = model.initSystem()
        coordinate_set = model.getCoordinateSet()
        coordinates = [coordinate_set.get(name) for name in coordinate_names]
        marker_set = model.getMarkerSet()
        marker_list = [marker_set.get(i) for i in range(marker_set.getSize())] if markers else []
        muscles, crossed_objects = [], []
        if crossed is not None:
            muscle_set = model.getMuscles()
            muscles = [muscle_set.get(i) for i in range(muscle_set.getSize())]
            crossed_objects = [
                [coordinates[k] for k in np.flatnonzero(row)] for row in np.asarray(crossed)
            ]
        return cls(model, state, coordinates, marker_list, muscles, crossed_objects)

    def evaluate(self, Q):
        """Markers (frames × markers × 3), lengths (frames × muscles) and the crossed moment
        arms (frames × pairs, muscle by muscle in coordinate order), frame by frame."""
        markers = np.empty((len(Q), len(self.markers), 3))
        lengths = np.empty((len(Q), len(self.muscles)))
        arms = np.empty((len(Q), sum(len(c) for c in self.crossed)))
        for f, pose in enumerate(Q):
            for coordinate, value in zip(self.coordinates, pose, strict=True):
                coordinate.setValue(self.state, float(value), False)
            self.model.realizePosition(self.state)
            for m, marker in enumerate(self.markers):
                markers[f, m] = marker.getLocationInGround(self.state).to_numpy()
            pair = 0
            for m, (muscle, crossed) in enumerate(zip(self.muscles, self.crossed, strict=True)):
                lengths[f, m] = muscle.getLength(self.state)
                for coordinate in crossed:
                    arms[f, pair] = muscle.computeMomentArm(self.state, coordinate)
                    pair += 1
        return markers, lengths, arms


def _check(name: str, what: str, ours: np.ndarray, theirs: np.ndarray) -> float:
    error = float(np.abs(ours - theirs).max()) if ours.size else 0.0
    if not error <= AGREEMENT:
        raise SystemExit(f"{name}: histact and OpenSim {what} differ by {error} m; not timing")
    return error


def _walk(model, frames: int) -> np.ndarray:
    return coordinates_from_table(model, read_sto(WALK), source=WALK)[:frames]


def markers_case(frames: int, repeats: int) -> dict:
    model_path = REFERENCE / "models" / "gait10dof18musc.osim"
    model = load_model(model_path)
    Q = _walk(model, frames)
    opensim = OpenSimGeometry.load(model_path, model.coordinate_names)
    error = _check("markers", "markers", marker_positions(model, Q), opensim.evaluate(Q)[0])
    histact_s = median_time(lambda: marker_positions(model, Q), repeats)
    opensim_s = median_time(lambda: opensim.evaluate(Q), repeats)
    return comparison_row(
        "markers",
        len(Q),
        histact_s,
        opensim_s,
        model="gait10dof18musc",
        markers=len(opensim.markers),
        max_abs_difference_m=error,
    )


def _paths_case(case, model_path, Q, repeats, with_markers):
    model = load_model(model_path)

    def histact():
        markers = marker_positions(model, Q) if with_markers else np.empty((len(Q), 0, 3))
        return markers, muscle_paths(model, Q)

    markers, paths = histact()
    crossed = paths.crossed
    opensim = OpenSimGeometry.load(model_path, model.coordinate_names, with_markers, crossed)
    their_markers, their_lengths, their_arms = opensim.evaluate(Q)
    our_arms = paths.moment_arms[:, crossed]  # muscle by muscle, coordinates in model order
    errors = {
        "markers_m": _check(case, "markers", markers, their_markers),
        "length_m": _check(case, "lengths", paths.length, their_lengths),
        "moment_arm_m": _check(case, "moment arms", our_arms, their_arms),
    }
    histact_s = median_time(histact, repeats)
    opensim_s = median_time(lambda: opensim.evaluate(Q), repeats)
    return comparison_row(
        case,
        len(Q),
        histact_s,
        opensim_s,
        model=model_path.name,
        markers=len(opensim.markers),
        muscles=len(paths.muscles),
        moment_arm_pairs=int(crossed.sum()),
        max_abs_difference=errors,
    )


def default_model_case(frames: int, repeats: int) -> dict:
    model_path = MODELS_DIR / "default.osim"
    Q = _walk(load_model(model_path), frames)
    return _paths_case(
        "default model: markers + muscle lengths + moment arms", model_path, Q, repeats, True
    )


def arm26_case(frames: int, repeats: int) -> dict:
    model_path = REFERENCE / "models" / "arm26.osim"
    motion = REFERENCE / "models" / "arm26_motion.mot"
    sampled = coordinates_from_table(load_model(model_path), read_sto(motion), source=motion)
    recorded = np.linspace(0.0, 1.0, len(sampled))
    wanted = np.linspace(0.0, 1.0, frames)
    Q = np.column_stack([np.interp(wanted, recorded, column) for column in sampled.T])
    return _paths_case("arm26 (wraps): muscle lengths + moment arms", model_path, Q, repeats, False)


CASES = (markers_case, default_model_case, arm26_case)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames per trial (1000)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per side (5)")
    args = parser.parse_args()
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("error")
    rows = [case(args.frames, args.repeats) for case in CASES]
    print_rows(rows)
    write_results("kinematics", rows, repeats=args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
