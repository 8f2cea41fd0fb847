"""Scale: a generic model scaled to a subject from a static trial, as OpenSim's ScaleTool
(:mod:`histact.algorithms.scale`).

Writes ``<name>.osim`` and ``<name>_scale.json`` (the provenance record: setup, scale factors,
each measurement's distances, the static pose and marker errors) and, when asked, the static
pose (.mot, degrees).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import SettingError, Settings, setting
from histact.stages.base import json_writer, load_input, table_writer, write_files

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class ScaleSettings(Settings):
    """What a scale run takes besides the model and the static trial. Values left ``none``
    come from the setup file (an OpenSim ScaleTool setup names the subject's mass, height and
    static trial, as OpenSim's tool reads them)."""

    section = "scale"

    setup: str = setting(
        "",
        "scale setup: an OpenSim ScaleTool .xml or a histact .toml; '' = the default model's "
        "Plug-in-Gait setup (configs/scale_plugin_gait.toml)",
        metavar="FILE",
    )
    mass_kg: float | None = setting(
        None,
        "the subject's mass",
        unit="kg",
        above=0.0,
        option="--mass",
        metavar="KG",
        none="the setup's mass",
    )
    height_m: float | None = setting(
        None,
        "the subject's height (recorded only, as in OpenSim)",
        unit="m",
        above=0.0,
        option="--height",
        metavar="M",
        none="the setup's height",
    )
    time_range: tuple[float, float] | None = setting(
        None,
        "the static trial's window for both the model scaler and the marker placer",
        unit="s",
        option="--time",
        metavar=("A", "B"),
        none="the setup's time ranges",
    )
    name: str = setting("", "the scaled model's name ('' = the setup's)", option="")

    def check(self) -> None:
        if self.time_range is not None and self.time_range[0] > self.time_range[1]:
            raise SettingError(self.key("time_range"), "start is after end")


@dataclass(frozen=True)
class ScaleInputs:
    """``model``: the generic model (``"default"``, an .osim path, a Model or None for the
    setup's model); ``static``: the static trial (.trc path or MarkerTable, or None for the
    setup's marker file)."""

    model: Any = None
    static: Any = None
    model_path: PathLike | None = None


@dataclass(frozen=True)
class ScaleResult:
    """The scaled model and everything about the run (:class:`histact.algorithms.scale.
    ScaleResult` as ``solution``)."""

    solution: Any
    settings: ScaleSettings
    inputs: dict[str, Any]
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def model(self):
        return self.solution.model

    def record(self, name: str) -> dict[str, Any]:
        from histact.provenance import stage_record

        details = self.solution.record()
        details.pop("inputs", None)
        details.pop("tool", None)
        setup = details.pop("setup")
        return stage_record(
            "scale",
            inputs=self.inputs,
            settings=self.settings,
            parameters={"setup": setup, "behaviour": "OpenSim 4.6 ScaleTool"},
            results={**details, **self.extra},
            outputs={"model": name},
        )

    def pose_table(self):
        """The static pose the marker placer solved (.mot, degrees), or None."""
        import numpy as np

        from histact.tables import TimeSeriesTable

        placement = self.solution.placement
        if placement is None:
            return None
        model = self.solution.model
        values = np.array(placement.coordinates, dtype=float)
        values[model.rotational] = np.rad2deg(values[model.rotational])
        start = placement.time_range[0] if placement.time_range else 0.0
        return TimeSeriesTable(
            time=np.array([start]),
            labels=model.coordinate_names,
            data=values[None, :],
            name="static pose",
            in_degrees=True,
        )

    def write(self, directory: PathLike, name: str, pose: str | None = None) -> list[Path]:
        """``<name>`` (.osim), ``<name stem>_scale.json`` and, with ``pose`` (relative to
        ``directory``, or absolute), the static pose."""
        from histact.errors import HistactError
        from histact.model.osim import to_xml_string

        text = to_xml_string(self.solution.model)
        files = {
            name: lambda path: path.write_text(text, encoding="utf-8"),
            record_name(name): json_writer(self.record(name)),
        }
        if pose is not None:
            table = self.pose_table()
            if table is None:
                raise HistactError("--pose", "the setup does not run the marker placer: no pose")
            files[pose] = table_writer(table)
        return write_files(directory, files)


def from_opensim_setup(path: PathLike) -> tuple[ScaleInputs, ScaleSettings]:
    """The inputs and settings of an OpenSim ``ScaleTool`` setup: the stage reads the setup
    itself (:func:`histact.algorithms.scale.read_scale_setup`: its generic model and marker
    set, subject mass and height, measurements, manual scales, static trial, time ranges and
    marker placer tasks, relative names from the setup's folder), so the inputs name nothing
    and the settings name the setup."""
    return ScaleInputs(), ScaleSettings(setup=str(path))


def record_name(name: str) -> str:
    """The record of a scaled model ``name``: ``<stem>_scale.json``."""
    return f"{Path(name).stem}_scale.json"


def run(inputs: ScaleInputs, settings: ScaleSettings = ScaleSettings()) -> ScaleResult:
    """Scale and place markers (:func:`histact.algorithms.scale.scale_subject`)."""
    from histact.algorithms.scale import (
        default_setup,
        merge_marker_set,
        read_scale_setup,
        resolve_model_path,
        scale_subject,
    )
    from histact.errors import HistactError
    from histact.io.trc import read_trc
    from histact.model.osim import load_model
    from histact.provenance import input_record
    from histact.resources import DEFAULT_MODEL

    given_model = inputs.model
    if settings.setup:
        setup = read_scale_setup(settings.setup)
    elif given_model is None or (
        isinstance(given_model, str | os.PathLike)
        and resolve_model_path(given_model) == DEFAULT_MODEL
    ):
        setup = default_setup()
    else:
        raise HistactError(
            "--setup",
            f"needed for a model other than the default one ({given_model}): the default setup "
            "measures the default model's Plug-in-Gait markers",
        )
    if isinstance(given_model, str | os.PathLike) or given_model is None:
        model_path = resolve_model_path(given_model if given_model is not None else setup.model)
        model = load_model(model_path)
    else:
        model, model_path = given_model, inputs.model_path
    static = inputs.static if inputs.static is not None else setup.marker_file
    if static is None:
        raise HistactError("--static", "no static trial: give one (the setup names none)")
    static, static_path = load_input(static, read_trc)
    mass = settings.mass_kg if settings.mass_kg is not None else setup.mass
    if mass is None:
        raise HistactError("--mass", "the subject's mass is needed (the setup gives none)")
    changes: dict[str, Any] = {
        "model": str(model_path) if model_path is not None else setup.model,
        "mass": float(mass),
        "height": settings.height_m if settings.height_m is not None else setup.height,
    }
    if static_path is not None:
        changes["marker_file"] = changes["placer_marker_file"] = str(static_path)
    if settings.time_range is not None:
        changes["time_range"] = changes["placer_time_range"] = settings.time_range
    if settings.name:
        changes["name"] = settings.name
    setup = dataclasses.replace(setup, **changes)
    if setup.marker_set_file:
        model = merge_marker_set(model, setup.marker_set_file)
    solution = scale_subject(model, static, setup, static_source=static_path)
    records = {
        "model": input_record(model, model_path),
        "static": input_record(static, static_path),
        "setup": input_record(settings.setup or setup.source),
    }
    return ScaleResult(solution, settings, records)


__all__ = [
    "ScaleInputs",
    "ScaleResult",
    "ScaleSettings",
    "from_opensim_setup",
    "record_name",
    "run",
]
