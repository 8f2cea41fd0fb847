"""Static optimization: muscle activations and forces, the whole trial at once
(:mod:`histact.algorithms.static_optimization`), after inverse dynamics of the same motion.

Writes, in its directory, ``activation.sto``, ``force.sto``, ``muscle_states.sto`` (the layout
of :mod:`histact.muscle_table`, read by the history stage), ``reserves.sto``, ``so_setup.xml``
(the AnalyzeTool + StaticOptimization setup with which OpenSim 4 reproduces the run, with
``so_reserves.xml`` for automatic reserves and ``so_loads.xml`` + ``.mot`` for automatic loads:
:meth:`SOResult.opensim_setup`) and ``so_report.json`` (the provenance record with the
solver's report), all or none. :func:`from_opensim_setup` reads an OpenSim AnalyzeTool setup
with a StaticOptimization analysis as the inputs and settings of a run.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import SettingError, Settings, setting
from histact.stages.base import (
    SetupInputs,
    json_writer,
    load_input,
    table_writer,
    text_writer,
    write_files,
)
from histact.stages.id import (
    AUTO,
    IDInputs,
    IDSettings,
    loads_records,
    read_coordinates,
    setup_loads,
    unsaved_inputs,
)
from histact.stages.id import read_loads as _read_loads

PathLike = str | os.PathLike[str]
COSTS = ("uniform", "volume", "stress")  # histact.algorithms.static_optimization.COSTS
RESERVE_WORDS = ("auto", "none")
REPORT_FILE = "so_report.json"
SETUP_FILE = "so_setup.xml"


@dataclass(frozen=True)
class SOSettings(Settings):
    """Static optimization parameters (OpenSim's StaticOptimization, plus EMG bounds and the
    volume-weighted cost of Kosterina et al. 2013)."""

    section = "so"

    cost: str = setting(
        "uniform",
        "muscle weights w of the cost sum w*a^p: 'uniform' (w = 1, OpenSim's), 'volume' "
        "(w = F_max*l_opt/sigma divided by its mean, Kosterina et al. 2013) or 'stress' "
        "(w = (C/F_max)^p per frame, C the active capacity: the sum of active stresses "
        "(a*C/F_max)^p, Crowninshield & Brand 1981; not an OpenSim option)",
        choices=COSTS,
    )
    exponent: float = setting(2.0, "cost exponent p", above=1.0)
    reserves: str = setting(
        "auto",
        "reserve actuators: 'auto' (an unbounded CoordinateActuator of optimal force 1 on "
        "every free coordinate), 'none' (the model's own actuators only, as OpenSim without a "
        "reserve file) or an OpenSim ForceSet .xml of CoordinateActuators, PointActuators and "
        "TorqueActuators",
        metavar="auto|none|FILE.xml",
    )
    passive: str = setting(
        "exclude",
        "passive fiber force in the moment balance: 'exclude' (as OpenSim) or 'include'",
        choices=("exclude", "include"),
    )
    specific_tension: float = setting(
        0.25e6,
        "specific tension sigma for the muscle volumes so_report.json lists (the volume "
        "weights are relative, so it does not change the result)",
        unit="Pa",
        above=0.0,
    )
    fiber_kinematics: str = setting(
        "rigid_tendon",
        "fibre states in muscle_states.sto, whose velocity the history work integrates: "
        "'rigid_tendon' (the fibre moves with the path, as OpenSim's static optimization) or "
        "'elastic_tendon' (each tendon stretched by the solved force along its own "
        "force-length curve, the fibre the rest of the path); the activations are the same",
        choices=("rigid_tendon", "elastic_tendon"),
    )
    emg_band: float = setting(
        0.10,
        "half-width of the EMG band: with EMG, each mapped muscle's activation stays within "
        "its normalized EMG +- this (Kosterina et al. 2013)",
        minimum=0.0,
        maximum=1.0,
    )
    emg_bounds: bool = setting(
        True, "bound the mapped muscles' activations by the EMG, when EMG is given"
    )
    opensim_names: bool = setting(
        False,
        "also write the results under OpenSim's names, <model>_StaticOptimization_activation"
        ".sto and _force.sto, and <model>_MuscleAnalysis_FiberLength.sto, _FiberVelocity.sto, "
        "_PennationAngle.sto and _Length.sto (what 'histact history --opensim-so DIR/<model> "
        "--muscle-analysis DIR' and OpenSim users' scripts read)",
    )

    def check(self) -> None:
        if self.reserves not in RESERVE_WORDS and not self.reserves.lower().endswith(".xml"):
            raise SettingError(
                self.key("reserves"), f"must be auto, none or a .xml file, not {self.reserves!r}"
            )


@dataclass(frozen=True)
class SOInputs:
    """As :class:`~histact.stages.id.IDInputs`, plus ``emg`` (normalized EMG: a .sto path or
    table, or None) and ``muscle_map`` (its map: a .toml path, a MuscleMap, or None for the
    default map)."""

    model: Any
    coordinates: Any
    grf: Any = None
    loads: Any = None
    emg: Any = None
    muscle_map: Any = None
    in_degrees: bool | None = None
    model_path: PathLike | None = None
    setup: PathLike | None = None


@dataclass(frozen=True)
class SOResult:
    """The solved trial (:class:`~histact.algorithms.static_optimization.
    StaticOptimizationResult` as ``solution``), the inverse dynamics it ran on, the settings
    and the input records."""

    solution: Any
    dynamics: Any
    settings: SOSettings
    id_settings: IDSettings
    inputs: dict[str, Any]
    unsaved: dict[str, Any] = dataclasses.field(default_factory=dict)
    added_reserves: tuple[Any, ...] = ()
    model_name: str = ""

    @property
    def table(self):
        """The muscle table (A, F, fiber states) the history stage reads."""
        return self.solution.table

    def record(self) -> dict[str, Any]:
        from histact.algorithms.static_optimization import OUTPUT_FILES
        from histact.provenance import stage_record

        report = dict(self.solution.report)
        parameters = report.pop("parameters", {})
        report["opensim_setup_differs"] = self.beyond_opensim()
        return stage_record(
            "so",
            inputs=self.inputs,
            settings={"so": self.settings.to_dict(), "id": self.id_settings.to_dict()},
            parameters=parameters,
            results=report,
            outputs={
                **{name: name for name in OUTPUT_FILES},
                "opensim_setup": SETUP_FILE,
                "opensim_setup_files": sorted(self.opensim_setup(".")[1]),
            },
        )

    @property
    def opensim_prefix(self) -> str:
        """The run's name in OpenSim's file names: the model's name, as OpenSim's
        AnalyzeTool names its outputs after the tool, which the GUI names after the model."""
        return self.model_name or "model"

    def opensim_tables(self) -> dict[str, Any]:
        """{file name: table} of OpenSim's StaticOptimization and MuscleAnalysis outputs:
        activation and force (muscle columns), fiber length (m), fiber velocity (m/s),
        pennation angle (degrees, inDegrees=yes, as OpenSim writes it) and muscle-tendon
        length (m)."""
        import numpy as np

        from histact.tables import TimeSeriesTable

        table, prefix = self.table, self.opensim_prefix

        def sto(name, data, in_degrees=False, **header):
            return TimeSeriesTable(table.time, tuple(table.muscles), np.ascontiguousarray(data),
                                   name=name, in_degrees=in_degrees, header=header)  # fmt: skip

        angle = np.rad2deg(np.arccos(np.clip(table.cos_alpha, -1.0, 1.0)))
        return {
            f"{prefix}_StaticOptimization_activation.sto": sto(
                "Static Optimization", table.activation
            ),
            f"{prefix}_StaticOptimization_force.sto": sto(
                "Static Optimization", table.force, units="N"
            ),
            f"{prefix}_MuscleAnalysis_FiberLength.sto": sto("FiberLength", table.fiber_length),
            f"{prefix}_MuscleAnalysis_FiberVelocity.sto": sto(
                "FiberVelocity", table.fiber_velocity
            ),
            f"{prefix}_MuscleAnalysis_PennationAngle.sto": sto(
                "PennationAngle", angle, in_degrees=True
            ),
            f"{prefix}_MuscleAnalysis_Length.sto": sto("Length", table.mt_length),
        }

    def beyond_opensim(self) -> list[str]:
        """What this run used that OpenSim's StaticOptimization cannot do (its setup then
        reproduces the run without it)."""
        differs = []
        if self.settings.cost != "uniform":
            differs.append(
                f"the {self.settings.cost}-weighted cost (OpenSim's StaticOptimization weighs "
                "every muscle alike)"
            )
        if self.inputs.get("muscle_map") is not None:
            differs.append(
                "EMG bounds on the mapped muscles' activations (OpenSim's StaticOptimization "
                "bounds activations by min_control and max_control only)"
            )
        if self.settings.passive == "include":
            differs.append(
                "passive fiber forces in the moment balance (OpenSim's StaticOptimization "
                "leaves them out)"
            )
        if self.settings.fiber_kinematics == "elastic_tendon":
            differs.append(
                "fibre states behind tendons stretched by the solved forces in "
                "muscle_states.sto (OpenSim's MuscleAnalysis of a static optimization reports "
                "the rigid-tendon ones; the activations are the same)"
            )
        if any(status != "optimal" for status in self.solution.status):
            differs.append(
                "emergency reserves in the frames the bounds made infeasible (see flagged_frames)"
            )
        return differs

    def opensim_setup(self, directory: PathLike) -> tuple[str, dict]:
        """The AnalyzeTool setup (text) with one StaticOptimization that makes OpenSim
        reproduce this run when written as ``directory/so_setup.xml``, and the files it needs
        beside it: the reserves ``"auto"`` added as ``so_reserves.xml`` (a ForceSet file; a
        reserve file given is named as it is), the loads (:func:`~histact.stages.id.
        setup_loads`), inputs given in memory. OpenSim writes ``so_opensim_StaticOptimization_
        activation.sto`` and ``_force.sto`` beside it. What OpenSim cannot do
        (:meth:`beyond_opensim`) is left out and said in a comment."""
        from histact import __version__
        from histact.io.opensim_setup import force_set_xml, relative_name, so_setup_xml

        names = SetupInputs(directory, "so")
        force_sets = []
        reserves = self.inputs.get("reserves")
        if isinstance(reserves, dict):
            force_sets.append(relative_name(reserves["path"], names.directory))
        elif self.added_reserves:
            names.files["so_reserves.xml"] = text_writer(force_set_xml(self.added_reserves))
            force_sets.append("so_reserves.xml")
        time = self.table.time
        comments = [
            f"Written by histact {__version__}: OpenSim's AnalyzeTool with a "
            "StaticOptimization on the inputs of this folder's activation.sto.",
            "File names are relative to this file's folder: run it from there "
            "(opensim-cmd run-tool) or open it in the OpenSim GUI.",
        ]
        differs = self.beyond_opensim()
        if differs:
            comments.append(
                "This run of histact used what OpenSim cannot do: "
                + "; ".join(differs)
                + ". This setup runs OpenSim's StaticOptimization without it: its results "
                "differ from histact's by that."
            )
        text = so_setup_xml(
            name="so_opensim",
            model_file=names.model(self.inputs["model"], self.unsaved.get("model")),
            coordinates_file=names.table(
                self.inputs["coordinates"], self.unsaved.get("coordinates"), "coordinates.sto"
            ),
            external_loads_file=setup_loads(
                names, self.inputs, self.dynamics.assignment, self.unsaved
            ),
            force_set_files=force_sets,
            time_range=(float(time[0]), float(time[-1])),
            lowpass_hz=self.id_settings.lowpass_hz,
            activation_exponent=self.settings.exponent,
            comments=comments,
        )
        return text, names.files

    def write(self, directory: PathLike) -> list[Path]:
        """The output directory's files (:data:`~histact.algorithms.static_optimization.
        OUTPUT_FILES`, ``so_setup.xml`` and the files it needs; with ``opensim_names``, the
        six OpenSim-named ones too), all or none; beside them the muscle table's numbers in
        binary (:data:`histact.muscle_table.SIDECAR_FILE`, read by the history stage)."""
        from histact.algorithms.static_optimization import output_tables
        from histact.io.sto import sto_text
        from histact.muscle_table import MUSCLE_TABLE_FILES, SIDECAR_FILE, sidecar_writer

        tables = output_tables(self.solution)
        texts = {name: sto_text(Path(directory) / name, tables[name])
                 for name in MUSCLE_TABLE_FILES}  # fmt: skip
        files = {name: text_writer(texts[name]) if name in texts else table_writer(table)
                 for name, table in tables.items()}  # fmt: skip
        files[SIDECAR_FILE] = sidecar_writer(self.solution.table, texts)
        setup, extra = self.opensim_setup(directory)
        files[SETUP_FILE] = text_writer(setup)
        files.update(extra)
        if self.settings.opensim_names:
            files.update({n: table_writer(t) for n, t in self.opensim_tables().items()})
        record = self.record()
        if self.settings.opensim_names:
            record["outputs"].update({name: name for name in self.opensim_tables()})
        record["results"].pop("timing", None)  # no timings in a provenance record
        files[REPORT_FILE] = json_writer(record)
        return write_files(directory, files)


def resolve_reserves(value: str, model, source=None):
    """``auto``, ``()`` for ``none``, or the reserves of a ForceSet file."""
    from histact.algorithms.static_optimization import read_reserves

    if value == "auto":
        return "auto"
    if value == "none":
        return ()
    return read_reserves(value, model)


def from_opensim_setup(path: PathLike) -> tuple[SOInputs, SOSettings, IDSettings]:
    """The inputs and settings (static optimization's and inverse dynamics') of an OpenSim
    ``AnalyzeTool`` setup with a ``StaticOptimization`` analysis
    (:func:`histact.io.opensim_setup.read_so_setup`): its model_file, coordinates_file,
    external_loads_file and force_set_files (the reserves: none without one; relative to the
    setup's folder), the activation_exponent, the initial/final time within the analysis'
    start/end time, the lowpass_cutoff_frequency_for_coordinates. Inputs it does not name are
    None. Several force set files are refused (histact reads one reserve file)."""
    from histact.errors import HistactError
    from histact.io.opensim_setup import read_so_setup

    setup = read_so_setup(path)
    if len(setup.force_set_files) > 1:
        raise HistactError(
            setup.source,
            f"names {len(setup.force_set_files)} force_set_files; histact reads one reserve "
            "file: merge them into one ForceSet",
        )
    loads = setup.external_loads_file
    reserves = str(setup.force_set_files[0]) if setup.force_set_files else "none"
    inputs = SOInputs(
        model=setup.model_file,
        coordinates=setup.coordinates_file,
        loads=loads,
        setup=setup.source,
    )
    try:
        settings = SOSettings(exponent=setup.activation_exponent, reserves=reserves)
    except SettingError as error:
        raise HistactError(setup.source, f"activation_exponent: {error.message}") from None
    return inputs, settings, IDSettings(lowpass_hz=setup.lowpass_hz, time_range=setup.time_range)


def run(
    inputs: SOInputs, settings: SOSettings = SOSettings(), id_settings: IDSettings = IDSettings()
) -> SOResult:
    """Inverse dynamics (``id_settings``) then static optimization (``settings``) of a trial."""
    from histact.algorithms.static_optimization import static_optimization_for_trial
    from histact.emg_bounds import emg_activation_bounds, load_muscle_map
    from histact.errors import HistactError
    from histact.model.osim import load_model
    from histact.provenance import input_record
    from histact.resources import DEFAULT_MUSCLE_MAP
    from histact.stages.base import setup_record
    from histact.stages.emg import read_emg

    if inputs.model is None:
        raise HistactError(inputs.setup or "--model", "no model file given")
    model, model_path = load_input(inputs.model, load_model)
    model_path = inputs.model_path or model_path
    coordinates, coordinates_path, overridden = read_coordinates(inputs)
    loads, grf, grf_path, loads_path = _read_loads(
        IDInputs(model, coordinates, inputs.grf, inputs.loads)
    )
    reserves = resolve_reserves(settings.reserves, model)
    emg, emg_path = load_input(inputs.emg, read_emg)
    muscle_map = map_path = None
    bounds = None
    if emg is not None and settings.emg_bounds:
        muscle_map, map_path = load_input(
            inputs.muscle_map if inputs.muscle_map is not None else DEFAULT_MUSCLE_MAP,
            load_muscle_map,
        )

        def bounds(time):
            return emg_activation_bounds(
                emg,
                time,
                muscle_map,
                model.muscle_names,
                band=settings.emg_band,
                emg_source=emg_path,
                model_name=model.name,
            )

    solution, dynamics = static_optimization_for_trial(
        model,
        coordinates,
        grf,
        loads,
        lowpass_hz=id_settings.lowpass_hz,
        time_range=id_settings.time_range,
        emg_bounds=bounds,
        coordinates_source=coordinates_path,
        grf_source=grf_path,
        loads_source=loads_path,
        reserves=reserves,
        cost=settings.cost,
        exponent=settings.exponent,
        passive=settings.passive,
        specific_tension=settings.specific_tension,
        fiber_kinematics=settings.fiber_kinematics,
    )
    records = loads_records(model, model_path, coordinates, coordinates_path, grf, grf_path)
    records["loads"] = AUTO if loads == AUTO else input_record(loads, loads_path)
    records["reserves"] = (
        settings.reserves if settings.reserves in RESERVE_WORDS else input_record(settings.reserves)
    )
    records["emg"] = input_record(emg, emg_path)
    records["muscle_map"] = None if bounds is None else input_record(muscle_map, map_path)
    records["setup"] = setup_record(inputs.setup, "so")
    unsaved = unsaved_inputs(
        model, model_path, coordinates, coordinates_path, overridden, loads, loads_path, grf,
        grf_path,
    )  # fmt: skip
    own = {id(actuator) for actuator in model.actuators}
    added = tuple(a for a in solution.reserves if id(a) not in own)
    return SOResult(solution, dynamics, settings, id_settings, records, unsaved, added, model.name)


__all__ = [
    "SETUP_FILE",
    "SOInputs",
    "SOResult",
    "SOSettings",
    "from_opensim_setup",
    "resolve_reserves",
    "run",
]
