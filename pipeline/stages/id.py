"""Inverse dynamics: generalized forces from coordinates and external loads, as OpenSim's
InverseDynamicsTool (:mod:`histact.algorithms.inverse_dynamics`).

Writes ``id.sto`` (OpenSim's layout and column names, ``<coordinate>_moment`` /
``<coordinate>_force``), ``id.sto.json`` (the provenance record: inputs, settings, pelvis
residuals, the plate-to-foot assignment), ``id_setup.xml`` (the InverseDynamicsTool setup with
which OpenSim 4 reproduces the run: :meth:`IDResult.opensim_setup`) and, with
``loads = "auto"``, the loads it built as ``id_loads.xml`` + ``id_loads.mot``, which the setup
names. :func:`from_opensim_setup` reads an OpenSim InverseDynamicsTool setup as the inputs and
settings of a run.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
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
    it); ``model_path`` names the file a loaded model came from; ``setup`` the OpenSim setup
    the inputs came from (:func:`from_opensim_setup`), for the record."""

    model: Any
    coordinates: Any
    grf: Any = None
    loads: Any = None
    in_degrees: bool | None = None
    model_path: PathLike | None = None
    setup: PathLike | None = None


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


def read_coordinates(inputs) -> tuple[Any, Path | None, bool]:
    """The coordinates table of ``inputs`` with its ``in_degrees`` override applied, its path,
    and whether the override changed what the file says."""
    from histact.errors import HistactError
    from histact.io.sto import read_sto

    if inputs.coordinates is None:
        raise HistactError(inputs.setup or "--coordinates", "no coordinates file given")
    coordinates, path = load_input(inputs.coordinates, read_sto)
    overridden = inputs.in_degrees is not None and bool(inputs.in_degrees) != bool(
        coordinates.in_degrees
    )
    if inputs.in_degrees is not None:
        coordinates = dataclasses.replace(coordinates, in_degrees=bool(inputs.in_degrees))
    return coordinates, path, overridden


def unsaved_inputs(
    model, model_path, coordinates, coordinates_path, overridden, loads, loads_path, grf, grf_path
) -> dict[str, Any]:
    """The inputs an OpenSim setup of the run cannot name as they are: given in memory, the
    coordinates read with an ``in_degrees`` override (OpenSim follows the file's header), and
    ExternalLoads given in memory or whose data came from elsewhere than their datafile."""
    unsaved: dict[str, Any] = {}
    if model_path is None:
        unsaved["model"] = model
    if coordinates_path is None or overridden:
        unsaved["coordinates"] = coordinates
    if grf is not None and grf_path is None:
        unsaved["grf"] = grf
    if loads is not None and not (isinstance(loads, str) and loads == AUTO):
        named = None if loads_path is None else loads.datafile_path(loads_path)
        same = (
            named is not None
            and grf_path is not None
            and Path(named).resolve() == Path(grf_path).resolve()
        )
        if not same:
            unsaved["loads"] = loads
    return unsaved


def setup_loads(names: SetupInputs, records: dict, assignment, unsaved: dict) -> str | None:
    """The ``external_loads_file`` of a setup written into ``names.directory`` (adding the
    files it needs to ``names.files``): the loads ``"auto"`` built, written as
    ``<stem>_loads.xml`` + ``<stem>_loads.mot``; the ExternalLoads file histact read, when its
    datafile is the data histact used; else a copy ``<stem>_loads.xml`` naming that data (and
    the data as ``<stem>_loads.mot`` when it was given in memory). None without loads."""
    from histact.io.external_loads import write_external_loads
    from histact.io.opensim_setup import relative_name

    xml = f"{names.stem}_loads.xml"
    if assignment is not None:
        data = f"{names.stem}_loads.mot"
        names.files[data] = table_writer(assignment.table)
        loads = dataclasses.replace(assignment.loads, datafile=data)
    elif records.get("loads") is None:
        return None
    elif "loads" not in unsaved:
        return relative_name(records["loads"]["path"], names.directory)
    else:
        data = names.table(records["grf"], unsaved.get("grf"), "loads.mot")
        loads = dataclasses.replace(unsaved["loads"], datafile=data)
    names.files[xml] = lambda path: write_external_loads(path, loads)
    return xml


def setup_name(name: str) -> str:
    """Where the OpenSim setup of ``name`` (id.sto) goes: ``<stem>_setup.xml``."""
    return f"{Path(name).stem}_setup.xml"


def from_opensim_setup(path: PathLike) -> tuple[IDInputs, IDSettings]:
    """The inputs and settings of an OpenSim ``InverseDynamicsTool`` setup
    (:func:`histact.io.opensim_setup.read_id_setup`, Version 20302 and later): its model_file,
    coordinates_file and external_loads_file (relative to the setup's folder; the loads' data
    from their datafile, relative to the loads file, as OpenSim reads it), its time_range and
    lowpass_cutoff_frequency_for_coordinates. Inputs it does not name are None."""
    from histact.io.opensim_setup import read_id_setup

    setup = read_id_setup(path)
    loads = setup.external_loads_file
    inputs = IDInputs(
        model=setup.model_file,
        coordinates=setup.coordinates_file,
        loads=loads,
        setup=setup.source,
    )
    return inputs, IDSettings(lowpass_hz=setup.lowpass_hz, time_range=setup.time_range)


@dataclass(frozen=True)
class IDResult:
    """The generalized forces (:class:`~histact.algorithms.inverse_dynamics.
    InverseDynamicsResult` as ``solution``), the settings and the input records."""

    solution: Any
    settings: IDSettings
    inputs: dict[str, Any]
    rotations_in_degrees: bool = True
    unsaved: dict[str, Any] = dataclasses.field(default_factory=dict)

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
        """The files of the loads ``"auto"`` built (None for other loads)."""
        if self.solution.assignment is None:
            return None
        stem = Path(name).stem
        return f"{stem}_loads.xml", f"{stem}_loads.mot"

    def opensim_setup(self, directory: PathLike, name: str = "id.sto") -> tuple[str, dict]:
        """The InverseDynamicsTool setup (text) that makes OpenSim reproduce this run when
        written as ``directory/<stem>_setup.xml``, and the files it needs beside it
        (:func:`setup_loads`; inputs given in memory). Results go to ``<stem>_opensim.sto``.
        The time range is histact's first to last frame; muscles are excluded."""
        from histact import __version__
        from histact.io.opensim_setup import id_setup_xml

        stem = Path(name).stem
        names = SetupInputs(directory, stem)
        time = self.solution.time
        text = id_setup_xml(
            name=f"{stem}_opensim",
            model_file=names.model(self.inputs["model"], self.unsaved.get("model")),
            coordinates_file=names.table(
                self.inputs["coordinates"], self.unsaved.get("coordinates"), "coordinates.sto"
            ),
            external_loads_file=setup_loads(
                names, self.inputs, self.solution.assignment, self.unsaved
            ),
            time_range=(float(time[0]), float(time[-1])),
            lowpass_hz=self.settings.lowpass_hz,
            output_gen_force_file=f"{stem}_opensim.sto",
            comments=(
                f"Written by histact {__version__}: OpenSim's InverseDynamicsTool on the "
                f"inputs of {name}.",
                "File names are relative to this file's folder: run it from there "
                "(opensim-cmd run-tool) or open it in the OpenSim GUI.",
            ),
        )
        return text, names.files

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
                "opensim_setup": setup_name(name),
                "opensim_setup_files": sorted(self.opensim_setup(".", name)[1]),
            },
        )

    def write(self, directory: PathLike, name: str = "id.sto") -> list[Path]:
        """``directory/<name>``, ``<name>.json``, ``<stem>_setup.xml`` (:meth:`opensim_setup`)
        and the files the setup names that histact makes (for automatic loads
        ``<stem>_loads.xml`` and ``<stem>_loads.mot``): all or none."""
        setup, extra = self.opensim_setup(directory, name)
        files = {
            name: table_writer(self.table()),
            setup_name(name): text_writer(setup),
            **extra,
            f"{name}.json": json_writer(self.record(name)),
        }
        return write_files(directory, files)


def run(inputs: IDInputs, settings: IDSettings = IDSettings()) -> IDResult:
    """Inverse dynamics of a whole trial (:func:`histact.algorithms.inverse_dynamics.
    generalized_forces_for_trial`)."""
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
    from histact.errors import HistactError
    from histact.model.osim import load_model
    from histact.provenance import input_record
    from histact.stages.base import setup_record

    if inputs.model is None:
        raise HistactError(inputs.setup or "--model", "no model file given")
    model, model_path = load_input(inputs.model, load_model)
    model_path = inputs.model_path or model_path
    coordinates, coordinates_path, overridden = read_coordinates(inputs)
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
    records["setup"] = setup_record(inputs.setup, "id")
    unsaved = unsaved_inputs(
        model, model_path, coordinates, coordinates_path, overridden, loads, loads_path, grf,
        grf_path,
    )  # fmt: skip
    return IDResult(solution, settings, records, bool(coordinates.in_degrees), unsaved)


def loads_records(model, model_path, coordinates, coordinates_path, grf, grf_path) -> dict:
    """The input records every stage fed by coordinates and loads shares."""
    from histact.provenance import input_record

    return {
        "model": input_record(model, model_path),
        "coordinates": input_record(coordinates, coordinates_path),
        "grf": input_record(grf, grf_path),
    }


__all__ = [
    "AUTO",
    "IDInputs",
    "IDResult",
    "IDSettings",
    "from_opensim_setup",
    "read_coordinates",
    "read_loads",
    "run",
    "setup_loads",
    "setup_name",
    "unsaved_inputs",
]
