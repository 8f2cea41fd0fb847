"""History correction: a plug-in (:mod:`histact.plugins`) on a trial's static-optimization
results, histact's own or OpenSim's StaticOptimization + MuscleAnalysis
(:mod:`histact.history`).

Writes, a column per muscle, ``activation_mod.sto`` (A_mod, clipped to [0, 1]), ``dF_mod.sto``
(N), ``work.sto`` (J), ``force_total.sto`` (N), any extra table of the plug-in, and
``plugin.json`` (the provenance record: plug-in, version, citation, every parameter, clip
fractions per muscle, the input files).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import SettingError, Settings, setting
from histact.stages.base import json_writer, table_writer, write_files

PathLike = str | os.PathLike[str]
RECORD_FILE = "plugin.json"


@dataclass(frozen=True)
class HistorySettings(Settings):
    """Which plug-in and its parameters (``histact plugins list`` shows them)."""

    section = "history"

    plugin: str = setting("kosterina2013", "the history plug-in", metavar="NAME")
    params: dict[str, Any] = setting(
        {},
        "plug-in parameters, NAME = value (NAME.<muscle> = value for one muscle where the "
        "plug-in allows it); unset parameters take the plug-in's defaults",
        option="",
    )
    fit: bool = setting(
        True,
        "in a study: identify c*K_hist from the EMG under compare.design, over the K grid "
        "and within-cycle, with the smallest c*K the cohort could detect "
        "(histact.evaluation.k_fit; report/k_fit.csv)",
        option="",
    )
    fit_costs: tuple[str, ...] = setting(
        (),
        "in a study with fit: static-optimization costs (uniform, volume, stress) under which "
        "c*K_hist is fitted again beside [so] cost, each solving the design once more for "
        "every trial: how much K depends on the sharing criterion (report/k_sensitivity.csv)",
        option="",
    )

    def check(self) -> None:
        from histact.stages.so import COSTS

        unknown = [c for c in self.fit_costs if c not in COSTS]
        if unknown:
            raise SettingError(
                self.key("fit_costs"),
                f"{', '.join(map(repr, unknown))} is not a cost (one of {', '.join(COSTS)})",
            )


@dataclass(frozen=True)
class HistoryInputs:
    """One of: ``so`` (histact's static-optimization directory, an
    :class:`~histact.stages.so.SOResult` or a :class:`~histact.muscle_table.MuscleTable`), or
    ``opensim_so`` (the path prefix of OpenSim's ``<prefix>_StaticOptimization_*.sto``) with
    ``muscle_analysis`` (the MuscleAnalysis outputs of the same run; ``repair``: interpolate
    frames where its fiber equilibrium failed instead of refusing them)."""

    so: Any = None
    opensim_so: PathLike | None = None
    muscle_analysis: PathLike | None = None
    repair: bool = False


@dataclass(frozen=True)
class HistoryResult:
    """The plug-in's result (:class:`histact.plugins.base.HistoryResult` as ``solution``), the
    trial it ran on (:class:`histact.history.TrialInput`), the settings and the parameter
    values as given."""

    solution: Any
    trial: Any
    settings: HistorySettings
    requested: tuple[str, ...] = ()

    @property
    def activation_mod(self):
        return self.solution.activation_mod

    def record(self) -> dict[str, Any]:
        from histact.history import history_record
        from histact.provenance import stage_record

        old = history_record(self.solution, self.trial, self.requested)
        return stage_record(
            "history",
            inputs=old.pop("inputs") or {},
            settings=self.settings,
            parameters={
                "plugin": old.pop("plugin"),
                "version": old.pop("version"),
                "citation": old.pop("citation"),
                "values": old.pop("parameters"),
                "requested": old.pop("requested"),
                "work_convention": old.pop("work_convention"),
            },
            results={k: old[k] for k in old if k not in ("outputs", "histact_version")},
            outputs={name: name for name in old["outputs"]},
        )

    def write(self, directory: PathLike) -> list[Path]:
        from histact.history import history_tables

        files = {
            f"{name}.sto": table_writer(table)
            for name, table in history_tables(self.solution).items()
        }
        files[RECORD_FILE] = json_writer(self.record())
        return write_files(directory, files)


def read_trial(inputs: HistoryInputs):
    """The :class:`histact.history.TrialInput` the inputs name."""
    from histact.errors import HistactError
    from histact.history import TrialInput, read_histact_so, read_opensim_so
    from histact.muscle_table import MuscleTable

    if inputs.opensim_so is not None:
        if inputs.so is not None:
            raise HistactError("--opensim-so", "give either --so or --opensim-so, not both")
        if inputs.muscle_analysis is None:
            raise HistactError(
                "--opensim-so",
                "needs --muscle-analysis DIR (the MuscleAnalysis outputs of the same OpenSim run)",
            )
        return read_opensim_so(inputs.opensim_so, inputs.muscle_analysis, repair=inputs.repair)
    if inputs.muscle_analysis is not None or inputs.repair:
        option = "--muscle-analysis" if inputs.muscle_analysis else "--repair-muscle-analysis"
        raise HistactError(option, "only goes with --opensim-so")
    so = inputs.so
    if so is None:
        raise HistactError("--so", "no static-optimization results given")
    if isinstance(so, str | os.PathLike):
        return read_histact_so(so)
    table = so if isinstance(so, MuscleTable) else so.table
    return TrialInput(table=table, kind="histact static optimization (in memory)", files={})


def run(inputs: HistoryInputs, settings: HistorySettings = HistorySettings()) -> HistoryResult:
    """Resolve the plug-in's parameters (bad ones fail before anything is read), read the
    trial and run the plug-in on it."""
    from histact.history import run_history
    from histact.plugins.base import get_plugin

    plugin = get_plugin(settings.plugin)
    params = plugin.resolve(settings.params)
    requested = tuple(f"{key}={value}" for key, value in settings.params.items())
    trial = read_trial(inputs)
    return HistoryResult(run_history(plugin, trial.table, params), trial, settings, requested)


def settings_with(params: list[str], base: HistorySettings) -> HistorySettings:
    """``base`` with command-line ``NAME=VALUE`` assignments added to its parameters."""
    from histact.errors import HistactError

    table = dict(base.params)
    for assignment in params:
        name, equals, value = assignment.partition("=")
        if not equals or not name.strip():
            raise HistactError("--param", f"{assignment!r} is not NAME=VALUE")
        table[name.strip()] = value.strip()
    return base.replace(params=table)


__all__ = [
    "HistoryInputs",
    "HistoryResult",
    "HistorySettings",
    "read_trial",
    "run",
    "settings_with",
]
