"""Inverse dynamics: generalized forces from coordinates and external loads, as OpenSim's
InverseDynamicsTool (:mod:`histact.algorithms.inverse_dynamics`).

Writes ``id.sto`` (OpenSim's layout and column names, ``<coordinate>_moment`` /
``<coordinate>_force``), ``id.sto.json`` (the provenance record: inputs, settings, pelvis
residuals, the plate-to-foot assignment) and, with ``loads = "auto"``, the loads it built as
``id_loads.xml`` + ``id_loads.mot`` so that OpenSim's tool reproduces the run.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting
from histact.stages.base import json_writer, load_input, table_writer, write_files

PathLike = str | os.PathLike[str]
AUTO = "auto"


@dataclass(frozen=True)
class IDSettings(Settings):
    """Inverse dynamics parameters (OpenSim's InverseDynamicsTool)."""

    section = "id"

    lowpass_hz: float | None = setting(
        None,
        "low-pass cut-off for the coordinates (OpenSim's lowpass_cutoff_frequency_for_"
        "coordinates: 3rd-order Butterworth, forward and backward, after padding; 6 Hz is "
        "common for gait)",
        unit="Hz",
        above=0.0,
        option="--lowpass",
        metavar="HZ",
        none="no filter",
    )
    time_range: tuple[float, float] | None = setting(
        None,
        "keep only the frames from A to B seconds (the filter and splines use the whole file)",
        unit="s",
        option="--time",
        metavar=("A", "B"),
        none="the whole trial",
    )


@dataclass(frozen=True)
class IDInputs:
    """``model`` (.osim path or Model), ``coordinates`` (.mot/.sto path or table), ``grf``
    (the data the loads name: path or table; None for no external loads) and ``loads``
    (an ExternalLoads .xml path or object, ``"auto"``, or None: ``"auto"`` when ``grf`` is
    given). ``in_degrees`` overrides the coordinate file's inDegrees header (None: follow
    it); ``model_path`` names the file a loaded model came from."""

    model: Any
    coordinates: Any
    grf: Any = None
    loads: Any = None
    in_degrees: bool | None = None
    model_path: PathLike | None = None


def read_loads(inputs: IDInputs):
    """(loads, grf table, grf path, loads path) of ``inputs``: ``"auto"`` with a GRF table,
    an ExternalLoads with the table it names, or no loads."""
    from histact.errors import HistactError
    from histact.io.external_loads import read_external_loads
    from histact.io.sto import read_sto

    loads = inputs.loads if inputs.loads is not None else (AUTO if inputs.grf is not None else None)
    grf, grf_path = load_input(inputs.grf, read_sto)
    if loads is None:
        return None, None, None, None
    if isinstance(loads, str) and loads == AUTO:
        if grf is None:
            raise HistactError("--loads", "auto needs --grf (the plates' data)")
        return AUTO, grf, grf_path, None
    loads, loads_path = load_input(loads, read_external_loads)
    if grf is None:
        if loads_path is None:
            raise HistactError(None, "ExternalLoads given without their data table")
        grf_path = loads.datafile_path(loads_path)
        if grf_path is None:
            raise HistactError(loads_path, "names no <datafile>; give the data with --grf")
        if not grf_path.is_file():
            raise HistactError(loads_path, f"its datafile {grf_path} does not exist; use --grf")
        grf = read_sto(grf_path)
    return loads, grf, grf_path, loads_path


def read_coordinates(inputs) -> tuple[Any, Path | None]:
    """The coordinates table of ``inputs`` with its ``in_degrees`` override applied."""
    from histact.io.sto import read_sto

    coordinates, path = load_input(inputs.coordinates, read_sto)
    if inputs.in_degrees is not None:
        coordinates = dataclasses.replace(coordinates, in_degrees=bool(inputs.in_degrees))
    return coordinates, path


@dataclass(frozen=True)
class IDResult:
    """The generalized forces (:class:`~histact.algorithms.inverse_dynamics.
    InverseDynamicsResult` as ``solution``), the settings and the input records."""

    solution: Any
    settings: IDSettings
    inputs: dict[str, Any]
    rotations_in_degrees: bool = True

    def table(self):
        """id.sto's table, with the settings in its header."""
        from histact import __version__

        table = self.solution.table()
        lowpass = self.settings.lowpass_hz
        return dataclasses.replace(
            table,
            header={
                "histact_version": __version__,
                "histact_lowpass_hz": "none" if lowpass is None else f"{lowpass:g}",
                "histact_loads": self.solution.parameters["loads"],
            },
        )

    def loads_names(self, name: str) -> tuple[str, str] | None:
        if self.solution.assignment is None:
            return None
        stem = Path(name).stem
        return f"{stem}_loads.xml", f"{stem}_loads.mot"

    def record(self, name: str = "id.sto") -> dict[str, Any]:
        from histact.provenance import stage_record

        result = self.solution
        loads = self.loads_names(name)
        return stage_record(
            "id",
            inputs=self.inputs,
            settings=self.settings,
            parameters={
                **result.parameters,
                "rotations_read_in_degrees": bool(self.rotations_in_degrees),
            },
            results={
                "frames": len(result.time),
                "time": [float(result.time[0]), float(result.time[-1])],
                "columns": list(result.labels),
                "residuals": result.residual_summary(),
                "plate_assignment": None
                if result.assignment is None
                else result.assignment.record(),
            },
            outputs={
                "generalized_forces": name,
                "loads": None if loads is None else {"xml": loads[0], "data": loads[1]},
            },
        )

    def write(self, directory: PathLike, name: str = "id.sto") -> list[Path]:
        """``directory/<name>``, ``<name>.json`` and, for automatic loads, ``<stem>_loads.xml``
        and ``<stem>_loads.mot``: all or none."""
        from histact.io.external_loads import write_external_loads

        files = {name: table_writer(self.table()), f"{name}.json": json_writer(self.record(name))}
        loads = self.loads_names(name)
        if loads is not None:
            assignment = self.solution.assignment
            xml, data = loads
            files[data] = table_writer(assignment.table)
            files[xml] = lambda path: write_external_loads(
                path, dataclasses.replace(assignment.loads, datafile=data)
            )
        return write_files(directory, files)


def run(inputs: IDInputs, settings: IDSettings = IDSettings()) -> IDResult:
    """Inverse dynamics of a whole trial (:func:`histact.algorithms.inverse_dynamics.
    generalized_forces_for_trial`)."""
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
    from histact.model.osim import load_model
    from histact.provenance import input_record

    model, model_path = load_input(inputs.model, load_model)
    model_path = inputs.model_path or model_path
    coordinates, coordinates_path = read_coordinates(inputs)
    loads, grf, grf_path, loads_path = read_loads(inputs)
    solution = generalized_forces_for_trial(
        model,
        coordinates,
        grf,
        loads,
        lowpass_hz=settings.lowpass_hz,
        time_range=settings.time_range,
        coordinates_source=coordinates_path,
        grf_source=grf_path,
        loads_source=loads_path,
    )
    records = loads_records(model, model_path, coordinates, coordinates_path, grf, grf_path)
    records["loads"] = AUTO if loads == AUTO else input_record(loads, loads_path)
    return IDResult(solution, settings, records, bool(coordinates.in_degrees))


def loads_records(model, model_path, coordinates, coordinates_path, grf, grf_path) -> dict:
    """The input records every stage fed by coordinates and loads shares."""
    from histact.provenance import input_record

    return {
        "model": input_record(model, model_path),
        "coordinates": input_record(coordinates, coordinates_path),
        "grf": input_record(grf, grf_path),
    }


__all__ = ["AUTO", "IDInputs", "IDResult", "IDSettings", "read_coordinates", "read_loads", "run"]
