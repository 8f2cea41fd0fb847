"""histact's Python API: the pipeline's stages as functions of files or objects in memory.

Each function builds the stage's inputs and :class:`~histact.settings.Settings` from its
arguments (keyword arguments are the Settings' fields, checked as on the command line), calls
the stage's ``run`` and returns its Result, whose ``write(directory)`` writes the same files
``histact <stage>`` writes. Nothing is written unless you call ``write``.

Examples
--------
>>> import histact
>>> model = histact.load_model("default")
>>> trial = histact.import_trial("S01/heel_raise_01.c3d")          # doctest: +SKIP
>>> trial.write("out/heel_raise_01")                                # doctest: +SKIP
>>> ik = histact.inverse_kinematics(model, "out/heel_raise_01/markers.trc")  # doctest: +SKIP
>>> ik.coordinates_table().to_dataframe().head()                     # doctest: +SKIP
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

PathLike = str | os.PathLike[str]


def _settings(cls, settings, overrides: Mapping[str, Any]):
    """``settings`` (default: the defaults) with keyword ``overrides``; unknown names fail."""
    import dataclasses

    from histact.errors import HistactError

    base = settings if settings is not None else cls()
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise HistactError(
            None,
            f"unknown setting(s) of {cls.__name__}: {', '.join(unknown)} "
            f"(known: {', '.join(sorted(known))})",
        )
    return dataclasses.replace(base, **overrides) if overrides else base


def load_model(path: PathLike = "default"):
    """An OpenSim model (.osim, OpenSim 4 format) as an immutable
    :class:`~histact.model.Model`; ``"default"`` is histact's default model (gait2354 with a
    Plug-in-Gait marker set)."""
    from histact.model.osim import load_model as load
    from histact.resources import model_argument

    return load(model_argument(str(path)) if str(path) == "default" else path)


def read_c3d(path: PathLike, **settings):
    """A C3D file's markers, analog channels and force plates
    (:class:`histact.io.c3d.C3DTrial`), read as :func:`import_trial` reads it; ``settings``:
    :class:`~histact.stages.import_trial.ImportSettings` fields."""
    from histact.io.c3d import read_c3d as read
    from histact.stages.import_trial import ImportSettings

    chosen = _settings(ImportSettings, None, settings)
    return read(
        path,
        frame=chosen.frame,
        rotation=chosen.rotation,
        unloaded_below_newtons=chosen.unloaded_below_n,
    )


def import_trial(c3d: PathLike, settings=None, **overrides):
    """A C3D trial as OpenSim tables (:class:`~histact.stages.import_trial.ImportResult`:
    ``markers``, ``grf``, ``analog``; ``write(dir)`` writes markers.trc, grf.mot, grf.xml,
    analog.sto, trial.json)."""
    from histact.stages import import_trial as stage

    return stage.run(c3d, _settings(stage.ImportSettings, settings, overrides))


def scale(model=None, static=None, settings=None, **overrides):
    """A generic ``model`` (``"default"``, a path or a Model; None: the setup's) scaled to a
    subject from a ``static`` trial (.trc path or MarkerTable; None: the setup's), as OpenSim's
    ScaleTool (:class:`~histact.stages.scale.ScaleResult`, ``.model`` the scaled model).
    Settings: ``setup``, ``mass_kg``, ``height_m``, ``time_range``, ``name``."""
    from histact.stages import scale as stage

    if isinstance(model, str) and model == "default":
        from histact.resources import DEFAULT_MODEL

        model = DEFAULT_MODEL
    return stage.run(
        stage.ScaleInputs(model, static), _settings(stage.ScaleSettings, settings, overrides)
    )


def inverse_kinematics(model, markers, coordinates=None, settings=None, **overrides):
    """Joint coordinates from markers for the whole trial, as OpenSim's InverseKinematicsTool
    (:class:`~histact.stages.ik.IKResult`; ``coordinates_table()`` is ik.mot's table).
    ``model``: path or Model; ``markers``: .trc path or MarkerTable; ``coordinates``: the
    coordinate file of ``from_file`` tasks. Settings: ``weights``, ``time_range``,
    ``max_iterations``, ``step_tolerance``."""
    from histact.stages import ik

    return ik.run(
        ik.IKInputs(_model(model), markers, coordinates),
        _settings(ik.IKSettings, settings, overrides),
    )


def inverse_dynamics(model, coordinates, grf=None, loads=None, settings=None, **overrides):
    """Generalized forces, as OpenSim's InverseDynamicsTool
    (:class:`~histact.stages.id.IDResult`; ``table()`` is id.sto's table). ``grf``: the load
    data (path or table); ``loads``: an ExternalLoads .xml / object, ``"auto"`` (each plate on
    the nearest foot; the default with ``grf``) or None. Settings: ``lowpass_hz``,
    ``time_range``."""
    from histact.stages import id as stage

    return stage.run(
        stage.IDInputs(_model(model), coordinates, grf, loads),
        _settings(stage.IDSettings, settings, overrides),
    )


def process_emg(trials: Mapping[str, Any], muscle_map=None, settings=None, **overrides):
    """One subject's raw EMG ({trial name: analog .sto path or table}) rectified, low-passed
    and normalized 0..1 over the trials together (Kosterina et al. 2013, section 2.2;
    :class:`~histact.stages.emg.EmgResult`, ``.trials`` the normalized tables). Settings:
    ``cutoff_hz``, ``order``, ``remove_offset``, ``channels``."""
    from histact.stages import emg

    return emg.run(
        emg.EmgInputs(dict(trials), muscle_map), _settings(emg.EmgSettings, settings, overrides)
    )


def static_optimization(
    model,
    coordinates,
    grf=None,
    loads=None,
    emg=None,
    muscle_map=None,
    settings=None,
    id_settings=None,
    **overrides,
):
    """Muscle activations and forces of the whole trial (inverse dynamics first, with
    ``id_settings``), as OpenSim's StaticOptimization, with optional EMG bounds
    (:class:`~histact.stages.so.SOResult`; ``.table`` the muscle table). Settings (keyword
    arguments): ``cost``, ``exponent``, ``reserves``, ``passive``, ``specific_tension``,
    ``emg_band``, ``emg_bounds``; ``lowpass_hz`` and ``time_range`` go to inverse
    dynamics."""
    from histact.stages import so
    from histact.stages.id import IDSettings

    id_overrides = {k: overrides.pop(k) for k in ("lowpass_hz", "time_range") if k in overrides}
    return so.run(
        so.SOInputs(_model(model), coordinates, grf, loads, emg=emg, muscle_map=muscle_map),
        _settings(so.SOSettings, settings, overrides),
        _settings(IDSettings, id_settings, id_overrides),
    )


def apply_history(so, plugin: str = "kosterina2013", params=None, settings=None):
    """A history plug-in on static-optimization results (an SOResult, a MuscleTable or
    histact's SO directory): A_mod, dF_mod, W, F + dF_mod
    (:class:`~histact.stages.history.HistoryResult`). ``params``: the plug-in's parameters,
    e.g. ``{"K_hist": 10}`` (``histact plugins list``)."""
    from histact.stages import history

    chosen = settings or history.HistorySettings(plugin=plugin, params=dict(params or {}))
    return history.run(history.HistoryInputs(so=so), chosen)


def apply_history_opensim(prefix: PathLike, muscle_analysis: PathLike, **options):
    """:func:`apply_history` on OpenSim's StaticOptimization (``<prefix>_StaticOptimization_
    *.sto``) and MuscleAnalysis results; ``options``: ``plugin``, ``params``, ``repair``."""
    from histact.stages import history

    settings = history.HistorySettings(
        plugin=options.pop("plugin", "kosterina2013"), params=dict(options.pop("params", {}))
    )
    inputs = history.HistoryInputs(
        opensim_so=prefix, muscle_analysis=muscle_analysis, repair=options.pop("repair", False)
    )
    return history.run(inputs, settings)


def compare(emg, activation, activation_mod, settings=None, **options):
    """RMSE of EMG − A and EMG − A_mod for one trial (:class:`~histact.stages.compare.
    CompareResult`, ``.rows``). ``options``: ``movement``, ``muscles``, ``subject``,
    ``trial``, ``muscle_map`` (inputs) and ``sides`` / ``pairs`` (settings)."""
    from histact.stages import compare as stage

    inputs = {
        k: options.pop(k)
        for k in ("movement", "muscles", "subject", "trial", "muscle_map")
        if k in options
    }
    if "muscles" in inputs:
        inputs["muscles"] = tuple(inputs["muscles"])
    return stage.run(
        stage.CompareInputs(emg, activation, activation_mod, **inputs),
        _settings(stage.CompareSettings, settings, options),
    )


def make_subjects(out: PathLike, settings=None, **options):
    """Synthetic subjects with a known truth written into ``out``, all or none
    (:class:`~histact.stages.subjects.SubjectsResult`: ``.c3d_files``, ``.manifest``).
    ``options``: SubjectsSettings fields, e.g. ``subjects=2, truth="plain"``."""
    from histact.stages import subjects

    scratch = Path(out).absolute().parent
    result = subjects.run(
        subjects.SubjectsInputs(scratch=scratch),
        _settings(subjects.SubjectsSettings, settings, options),
    )
    return result.write(out)


def read_config(path: PathLike | None = None):
    """A study config (.toml; default: histact's, the paper's protocol on synthetic
    subjects)."""
    from histact.study import DEFAULT_CONFIG
    from histact.study import read_config as read

    return read(DEFAULT_CONFIG if path is None else path)


def run_study(config=None, out: PathLike = "study_output", *, force=None, resume=False, **sections):
    """A whole study into ``out`` (:class:`~histact.study.StudyResult`). ``config``: a
    :class:`~histact.study.StudyConfig`, a .toml path or None (the default config);
    ``sections``: changes per section, e.g. ``subjects={"n": 2}, run={"executor": "serial"}``.
    Incremental (stages whose inputs and settings are unchanged are reused); ``force``: True
    or a stage name reruns everything or that stage and what follows; ``resume``: continue the
    study interrupted in ``out`` (with ``config=None``, the config it recorded).
    """
    from histact.study import StudyConfig, resume_config
    from histact.study import run_study as run

    if resume and config is None:
        config = resume_config(out)
    elif not isinstance(config, StudyConfig):
        config = read_config(config)
    for section, changes in sections.items():
        config = config.replace(section, **changes)
    return run(config, out, force=force, resume=resume)


def _model(model):
    from histact.resources import model_argument

    if isinstance(model, str) and model == "default":
        return model_argument(model)
    return model


__all__ = [
    "apply_history",
    "apply_history_opensim",
    "compare",
    "import_trial",
    "inverse_dynamics",
    "inverse_kinematics",
    "load_model",
    "make_subjects",
    "process_emg",
    "read_c3d",
    "read_config",
    "run_study",
    "scale",
    "static_optimization",
]
