"""Inverse kinematics: joint coordinates from marker trajectories, as OpenSim's
InverseKinematicsTool (:mod:`histact.algorithms.inverse_kinematics`).

Writes ``ik.mot`` (every coordinate, rotations in degrees), ``ik_marker_errors.sto`` (per frame
the total squared marker error, its RMS and the largest marker error, m, as OpenSim's
``_ik_marker_errors.sto``), ``ik_setup.xml`` (the InverseKinematicsTool setup with which OpenSim
4 reproduces the run: :meth:`IKResult.opensim_setup`) and ``ik.mot.json`` (the provenance
record). :func:`from_opensim_setup` reads an OpenSim InverseKinematicsTool setup as the inputs
and settings of a run.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting
from histact.stages.base import (
    SetupInputs,
    json_writer,
    load_input,
    table_writer,
    text_writer,
    write_files,
)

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
    max_gap_s: float = setting(
        0.1,
        "fill a marker's gaps (missing between two frames where it is present) lasting at most "
        "this with a cubic spline; longer gaps stay missing and IK skips the marker there; 0 = "
        "fill none",
        unit="s",
        minimum=0.0,
        metavar="SECONDS",
    )
    min_markers: int = setting(
        3,
        "leave out of the solve (and list) the frames in which fewer tracked markers than this "
        "are present after the gap fill (at least one if the trial tracks fewer)",
        minimum=1,
        metavar="N",
    )


@dataclass(frozen=True)
class IKInputs:
    """``model`` (an .osim path or a loaded :class:`~histact.model.Model`), ``markers`` (a .trc
    path or a :class:`~histact.tables.MarkerTable`, in the model's frame) and, for coordinate
    tasks whose ``value_type`` is ``from_file``, ``coordinates`` (a .mot/.sto path or table).
    ``model_path`` names the file a loaded model came from, for the record; ``setup`` the
    OpenSim setup the inputs came from (:func:`from_opensim_setup`), for the record."""

    model: Any
    markers: Any
    coordinates: Any = None
    model_path: PathLike | None = None
    setup: PathLike | None = None


@dataclass(frozen=True)
class IKResult:
    """The solved trial (:class:`histact.algorithms.inverse_kinematics.IKResult` as
    ``solution``), its settings and the records of its inputs."""

    solution: Any
    settings: IKSettings
    inputs: dict[str, Any]
    tasks: Any = None
    warnings: tuple[str, ...] = ()
    unsaved: dict[str, Any] = dataclasses.field(default_factory=dict)
    missing_data: dict[str, Any] | None = None

    @property
    def time(self):
        return self.solution.time

    def coordinates_table(self):
        return self.solution.coordinates_table()

    def record(self, name: str = "ik.mot", setup_files=None) -> dict[str, Any]:
        """The provenance record of the run written as ``name``; ``setup_files``: the names
        of the files written beside the OpenSim setup (:meth:`opensim_setup`; worked out when
        not given)."""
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
                "missing_data": self.missing_data,
                "warnings": list(self.warnings),
            },
            outputs={
                "motion": name,
                "marker_errors": marker_errors_name(name),
                "opensim_setup": setup_name(name),
                "opensim_setup_files": sorted(
                    self.opensim_setup(".", name)[1] if setup_files is None else setup_files
                ),
            },
        )

    def opensim_setup(self, directory: PathLike, name: str = "ik.mot") -> tuple[str, dict]:
        """The InverseKinematicsTool setup (text) that makes OpenSim reproduce this run when
        written as ``directory/<stem>_setup.xml``, and the files it needs written beside it
        (inputs given in memory). Its motion goes to ``<stem>_opensim.mot`` and its marker
        errors to ``<stem>_opensim_ik_marker_errors.sto``: running it overwrites nothing of
        histact's. The tasks are the markers histact tracked, with their weights, and its
        coordinate tasks; the time range is histact's first to last frame (OpenSim 4.6 solves
        the marker file's frames from the one nearest the start to the one nearest the end).
        """
        from histact import __version__
        from histact.io.opensim_setup import ik_setup_xml
        from histact.io.trc import write_trc

        solution = self.solution
        stem = Path(name).stem
        names = SetupInputs(directory, stem)
        model = names.model(self.inputs["model"], self.unsaved.get("model"))

        def trc_writer(table):
            return lambda path: write_trc(path, table)

        markers = names.name(
            self.inputs["markers"], self.unsaved.get("markers"), "markers.trc", trc_writer
        )
        coordinates = None
        if any(task.value_type == "from_file" for task in solution.coordinate_tasks):
            coordinates = names.table(
                self.inputs["coordinates"], self.unsaved.get("coordinates"), "coordinates.sto"
            )
        time = solution.time
        weights = dict(zip(solution.marker_names, map(float, solution.marker_weights), strict=True))
        text = ik_setup_xml(
            name=f"{stem}_opensim",
            model_file=model,
            marker_file=markers,
            time_range=(float(time[0]), float(time[-1])),
            marker_weights=weights,
            coordinate_tasks=solution.coordinate_tasks,
            coordinate_file=coordinates,
            output_motion_file=f"{stem}_opensim.mot",
            accuracy=OPENSIM_ACCURACY,
            comments=(
                f"Written by histact {__version__}: OpenSim's InverseKinematicsTool on the "
                f"inputs of {name}, with histact's marker weights and coordinate tasks.",
                "File names are relative to this file's folder: run it from there "
                "(opensim-cmd run-tool) or open it in the OpenSim GUI.",
                f"accuracy {OPENSIM_ACCURACY:g}: OpenSim's default 1e-5 can leave weakly "
                "weighted coordinates 0.1 degree short of the optimum histact converges to.",
            ),
        )
        return text, names.files

    def write(self, directory: PathLike, name: str = "ik.mot") -> list[Path]:
        """``directory/<name>``, ``<name stem>_marker_errors.sto``, ``<stem>_setup.xml``
        (:meth:`opensim_setup`, with any input given in memory beside it) and
        ``<name>.json``."""
        setup, extra = self.opensim_setup(directory, name)
        return write_files(
            directory,
            {
                name: table_writer(self.solution.coordinates_table()),
                marker_errors_name(name): table_writer(self.solution.marker_errors_table()),
                setup_name(name): text_writer(setup),
                **extra,
                f"{name}.json": json_writer(self.record(name, setup_files=extra)),
            },
        )


def marker_errors_name(name: str) -> str:
    """Where the marker errors of motion ``name`` go: ``<stem>_marker_errors.sto``."""
    return f"{Path(name).stem}_marker_errors.sto"


def setup_name(name: str) -> str:
    """Where the OpenSim setup of motion ``name`` goes: ``<stem>_setup.xml``."""
    return f"{Path(name).stem}_setup.xml"


#: The InverseKinematicsTool accuracy of the setups written (OpenSim's default is 1e-5).
OPENSIM_ACCURACY = 1e-8


def from_opensim_setup(path: PathLike) -> tuple[IKInputs, IKSettings]:
    """The inputs and settings of an OpenSim ``InverseKinematicsTool`` setup
    (:func:`histact.io.opensim_setup.read_ik_setup`): its model_file, marker_file and
    coordinate_file (relative to the setup's folder), its IKTaskSet as the weights (the setup
    itself is the task file), its time_range. Where it names no model or marker file the
    inputs hold None (give them, e.g. ``--model``, or the run fails naming what is missing)."""
    from histact.io.opensim_setup import read_ik_setup

    setup = read_ik_setup(path)
    inputs = IKInputs(
        model=setup.model_file,
        markers=setup.marker_file,
        coordinates=setup.coordinate_file,
        setup=setup.source,
    )
    settings = IKSettings(
        weights=str(setup.source) if setup.has_tasks else "", time_range=setup.time_range
    )
    return inputs, settings


def run(inputs: IKInputs, settings: IKSettings = IKSettings()) -> IKResult:
    """Inverse kinematics of a whole trial (see :mod:`histact.algorithms.inverse_kinematics`)."""
    from histact.algorithms.inverse_kinematics import IKTasks, inverse_kinematics, read_ik_tasks
    from histact.errors import HistactError
    from histact.io.sto import read_sto
    from histact.io.trc import read_trc
    from histact.model.osim import load_model
    from histact.provenance import input_record
    from histact.stages.base import setup_record

    if inputs.model is None or inputs.markers is None:
        what = "model" if inputs.model is None else "markers"
        raise HistactError(inputs.setup or f"--{what}", f"no {what} file given")
    # IK needs the skeleton and markers only: the muscles are left unread.
    model, model_path = load_input(inputs.model, partial(load_model, muscles=False))
    model_path = inputs.model_path or model_path
    if not model.markers:
        raise HistactError(model_path, "the model has no markers")
    markers, markers_path = load_input(inputs.markers, read_trc)
    coordinates, coordinates_path = load_input(inputs.coordinates, read_sto)
    weights = settings.weights or None
    tasks = read_ik_tasks(weights) if weights else IKTasks({})
    solved, missing = _missing_data(model, markers, tasks, settings, markers_path)
    solution = inverse_kinematics(
        model,
        solved,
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
        "setup": setup_record(inputs.setup, "ik"),
    }
    warnings = (*missing.pop("warnings"), *getattr(solution, "warnings", ()))
    unsaved = {
        key: value
        for key, value, path in (
            ("model", model, model_path),
            ("markers", markers, markers_path),
            ("coordinates", coordinates, coordinates_path),
        )
        if path is None and value is not None
    }
    if solved is not markers:  # gaps filled or frames left out: OpenSim's setup gets those
        unsaved["markers"] = solved
    return IKResult(
        solution, settings, records, tasks, tuple(warnings), unsaved, missing_data=missing
    )


def _missing_data(model, markers, tasks, settings: IKSettings, source):
    """The missing-data policy (:mod:`histact.algorithms.gaps`): short gaps filled, frames with
    too few markers left out. The markers to solve and the record (with ``warnings``, which
    become :attr:`IKResult.warnings`: histact ik prints them, ik.mot.json keeps them)."""
    import numpy as np

    from histact.algorithms.gaps import (
        fill_gaps,
        frames_with_too_few_markers,
        select_frames,
        time_spans,
    )
    from histact.errors import HistactError

    weights = tasks.marker_weights
    if weights:
        tracked = tuple(n for n in model.marker_names if weights.get(n, 0.0) > 0)
    else:
        tracked = tuple(model.marker_names)
    tracked = tuple(n for n in tracked if n in markers.labels)
    filled, gaps = fill_gaps(markers, settings.max_gap_s, only=tracked)
    threshold = settings.min_markers if len(tracked) >= settings.min_markers else 1
    too_few = frames_with_too_few_markers(filled, tracked, threshold)
    if settings.time_range is not None:
        start, end = settings.time_range
        too_few = too_few[(filled.time[too_few] >= start) & (filled.time[too_few] <= end)]
    warnings = []
    if gaps.filled:
        warnings.append(
            f"filled {sum(g for g, _ in gaps.filled.values())} marker gap(s) of at most "
            f"{settings.max_gap_s:g} s ({gaps.frames_filled} marker-frames; "
            f"{', '.join(gaps.filled)}) with a cubic spline"
        )
    if gaps.left:
        warnings.append(
            f"{len(gaps.left)} marker gap(s) longer than {settings.max_gap_s:g} s or at the ends "
            f"left missing ({', '.join(sorted({name for name, _, _ in gaps.left}))}): IK skips "
            "the marker there"
        )
    spans = time_spans(filled.time, too_few)
    if too_few.size:
        if too_few.size == len(filled.time):
            raise HistactError(
                source, f"no frame has {threshold} or more of the tracked markers present"
            )
        shown = ", ".join(f"{a:g}-{b:g} s" if b > a else f"{a:g} s" for a, b in spans[:5])
        warnings.append(
            f"{too_few.size} frame(s) with fewer than {threshold} tracked markers present "
            f"left out of ik.mot ({shown}{', ...' if len(spans) > 5 else ''})"
        )
        keep = np.ones(len(filled.time), dtype=bool)
        keep[too_few] = False
        filled = select_frames(filled, keep)
    record = {
        "max_gap_s": settings.max_gap_s,
        "min_markers": threshold,
        "gaps": gaps.as_dict(),
        "frames_left_out": [{"from_s": a, "to_s": b} for a, b in spans],
        "warnings": warnings,
    }
    return filled, record


__all__ = [
    "IKInputs",
    "IKResult",
    "IKSettings",
    "from_opensim_setup",
    "marker_errors_name",
    "run",
    "setup_name",
]
