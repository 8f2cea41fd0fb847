"""Inverse kinematics: joint coordinates from marker trajectories, as OpenSim's
InverseKinematicsTool (:mod:`histact.algorithms.inverse_kinematics`).

Writes ``ik.mot`` (every coordinate, rotations in degrees), ``ik_marker_errors.sto`` (per frame
the total squared marker error, its RMS and the largest marker error, m, as OpenSim's
``_ik_marker_errors.sto``) and ``ik.mot.json`` (the provenance record).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting
from histact.stages.base import json_writer, load_input, table_writer, write_files

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class IKSettings(Settings):
    """Inverse kinematics parameters."""

    section = "ik"

    weights: str = setting(
        "",
        "marker weights and coordinate tasks: an OpenSim IK task set or IK setup (.xml), or a "
        "TOML file with [markers] and [coordinates.<name>] tables; '' = every model marker "
        "weighs 1",
        metavar="FILE",
    )
    time_range: tuple[float, float] | None = setting(
        None,
        "solve only the frames from A to B seconds (inclusive)",
        unit="s",
        option="--time",
        metavar=("A", "B"),
        none="the whole trial",
    )
    max_iterations: int = setting(
        100, "Levenberg-Marquardt iterations per frame and pass", minimum=1
    )
    step_tolerance: float = setting(
        1e-6,
        "a frame has converged when no coordinate moves more than this in a step",
        unit="rad or m",
        above=0.0,
    )


@dataclass(frozen=True)
class IKInputs:
    """``model`` (an .osim path or a loaded :class:`~histact.model.Model`), ``markers`` (a .trc
    path or a :class:`~histact.tables.MarkerTable`, in the model's frame) and, for coordinate
    tasks whose ``value_type`` is ``from_file``, ``coordinates`` (a .mot/.sto path or table).
    ``model_path`` names the file a loaded model came from, for the record."""

    model: Any
    markers: Any
    coordinates: Any = None
    model_path: PathLike | None = None


@dataclass(frozen=True)
class IKResult:
    """The solved trial (:class:`histact.algorithms.inverse_kinematics.IKResult` as
    ``solution``), its settings and the records of its inputs."""

    solution: Any
    settings: IKSettings
    inputs: dict[str, Any]
    tasks: Any = None
    warnings: tuple[str, ...] = ()

    @property
    def time(self):
        return self.solution.time

    def coordinates_table(self):
        return self.solution.coordinates_table()

    def record(self, name: str = "ik.mot") -> dict[str, Any]:
        import numpy as np

        from histact.algorithms.inverse_kinematics import CONVERGED
        from histact.provenance import stage_record

        result = self.solution
        not_converged = np.flatnonzero(result.status != CONVERGED)
        return stage_record(
            "ik",
            inputs=self.inputs,
            settings=self.settings,
            parameters=result.parameters,
            results={
                "frames": len(result.time),
                "time": [float(result.time[0]), float(result.time[-1])],
                "markers_tracked": dict(
                    zip(result.marker_names, map(float, result.marker_weights), strict=True)
                ),
                "markers_ignored_not_in_model": list(result.markers_ignored),
                "model_markers_unused": list(result.model_markers_unused),
                "model_markers_absent": list(getattr(result, "markers_absent", ())),
                "tasks_not_applied": list(self.tasks.not_applied) if self.tasks else [],
                "coordinate_tasks": [
                    {
                        "name": t.name,
                        "weight": t.weight,
                        "value_type": t.value_type,
                        "value": t.value,
                    }
                    for t in result.coordinate_tasks
                ],
                "marker_error_rms_m": {
                    "mean": float(np.mean(result.marker_error_rms)),
                    "max": float(np.max(result.marker_error_rms)),
                },
                "marker_error_max_m": float(np.max(result.marker_error_max)),
                "frames_not_converged": {
                    f"{result.time[i]:.6g}": str(result.status[i]) for i in not_converged
                },
                "warnings": list(self.warnings),
            },
            outputs={"motion": name, "marker_errors": marker_errors_name(name)},
        )

    def write(self, directory: PathLike, name: str = "ik.mot") -> list[Path]:
        """``directory/<name>``, ``<name stem>_marker_errors.sto`` and ``<name>.json``."""
        return write_files(
            directory,
            {
                name: table_writer(self.solution.coordinates_table()),
                marker_errors_name(name): table_writer(self.solution.marker_errors_table()),
                f"{name}.json": json_writer(self.record(name)),
            },
        )


def marker_errors_name(name: str) -> str:
    """Where the marker errors of motion ``name`` go: ``<stem>_marker_errors.sto``."""
    return f"{Path(name).stem}_marker_errors.sto"


def run(inputs: IKInputs, settings: IKSettings = IKSettings()) -> IKResult:
    """Inverse kinematics of a whole trial (see :mod:`histact.algorithms.inverse_kinematics`)."""
    from histact.algorithms.inverse_kinematics import IKTasks, inverse_kinematics, read_ik_tasks
    from histact.errors import HistactError
    from histact.io.sto import read_sto
    from histact.io.trc import read_trc
    from histact.model.osim import load_model
    from histact.provenance import input_record

    model, model_path = load_input(inputs.model, load_model)
    model_path = inputs.model_path or model_path
    if not model.markers:
        raise HistactError(model_path, "the model has no markers")
    markers, markers_path = load_input(inputs.markers, read_trc)
    coordinates, coordinates_path = load_input(inputs.coordinates, read_sto)
    weights = settings.weights or None
    tasks = read_ik_tasks(weights) if weights else IKTasks({})
    solution = inverse_kinematics(
        model,
        markers,
        weights=tasks.marker_weights,
        coordinate_tasks=tasks.coordinate_tasks,
        time_range=settings.time_range,
        coordinate_values=coordinates,
        max_iterations=settings.max_iterations,
        step_tolerance=settings.step_tolerance,
        source=markers_path,
        weights_source=weights,
        coordinates_source=coordinates_path,
    )
    records = {
        "model": input_record(model, model_path),
        "markers": input_record(markers, markers_path),
        "weights": input_record(weights),
        "coordinates": input_record(coordinates, coordinates_path),
    }
    warnings = tuple(getattr(solution, "warnings", ()))
    return IKResult(solution, settings, records, tasks, warnings)


__all__ = ["IKInputs", "IKResult", "IKSettings", "marker_errors_name", "run"]
