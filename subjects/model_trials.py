"""Trials computed from a model itself: coordinates, ground reactions and ExternalLoads files
that are consistent with the model's own mass distribution (used by tests and benchmarks that
compare histact's static optimization with OpenSim's on the same inputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from histact.io.external_loads import ExternalForce, ExternalLoads, write_external_loads
from histact.io.sto import write_sto
from histact.model import Model, station_positions
from histact.tables import TimeSeriesTable


def squat_files(model: Model, directory: Path, time, *, period: float = 2.0, prefix="squat"):
    """A symmetric squat of a gait2354-class model (down and up every ``period`` s: hips to
    60°, knees to 70°, ankles to 20°, pelvis tilted 25°), heels fixed on the ground. The ground
    reaction is the whole body's Σ m·(a − g), half under each foot, at mid-foot just below the
    heel. Writes ``<prefix>_ik.mot`` (degrees), ``<prefix>_grf.mot`` and ``<prefix>_loads.xml``
    into ``directory`` and returns their paths."""
    time = np.asarray(time, dtype=float)
    depth = 0.5 * (1 - np.cos(2 * np.pi * time / period))
    q = np.tile(model.default_values, (time.size, 1))
    deg = np.pi / 180
    for side in "rl":
        q[:, model.coordinate_index(f"hip_flexion_{side}")] = 60 * deg * depth
        q[:, model.coordinate_index(f"knee_angle_{side}")] = -70 * deg * depth
        q[:, model.coordinate_index(f"ankle_angle_{side}")] = 20 * deg * depth
    q[:, model.coordinate_index("pelvis_tilt")] = -25 * deg * depth
    names = model.body_names
    heels = [names.index("calcn_r"), names.index("calcn_l")]
    toes = [names.index("toes_r"), names.index("toes_l")]
    heel = station_positions(model, q, heels, np.zeros((2, 3)))
    for axis, coordinate in enumerate(("pelvis_tx", "pelvis_ty", "pelvis_tz")):
        q[:, model.coordinate_index(coordinate)] -= (
            heel[:, :, axis].mean(axis=1) - heel[0, :, axis].mean()
        )
    masses = np.array([b.mass for b in model.bodies])
    centres = np.array([b.mass_center for b in model.bodies])
    com = station_positions(model, q, np.arange(len(names)), centres)
    acceleration = np.gradient(np.gradient(com, time, axis=0), time, axis=0)
    total = np.einsum("b,fbi->fi", masses, acceleration - model.gravity)
    heel = station_positions(model, q, heels, np.zeros((2, 3)))
    point = 0.5 * (heel + station_positions(model, q, toes, np.zeros((2, 3))))
    point[..., 1] = heel[..., 1].min() - 0.03
    labels, columns = [], []
    for k, side in enumerate("rl"):
        for kind, values in (
            ("ground_force_v", 0.5 * total),
            ("ground_force_p", point[:, k]),
            ("ground_torque_", np.zeros_like(total)),
        ):
            for i, axis in enumerate("xyz"):
                labels.append(f"{side}_{kind}{axis}")
                columns.append(values[:, i])
    directory = Path(directory)
    grf = directory / f"{prefix}_grf.mot"
    write_sto(grf, TimeSeriesTable(time, tuple(labels), np.stack(columns, axis=1), "grf"))
    forces = tuple(
        ExternalForce(
            side,
            f"calcn_{side}",
            f"{side}_ground_force_v",
            f"{side}_ground_force_p",
            f"{side}_ground_torque_",
        )
        for side in "rl"
    )
    loads = directory / f"{prefix}_loads.xml"
    write_external_loads(loads, ExternalLoads(forces, datafile=str(grf)))
    ik = directory / f"{prefix}_ik.mot"
    data = np.where(model.rotational, np.rad2deg(q), q)
    write_sto(ik, TimeSeriesTable(time, model.coordinate_names, data, prefix, in_degrees=True))
    return ik, grf, loads
