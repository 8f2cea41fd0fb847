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
    """Load an OpenSim model.

    Parameters
    ----------
    path : str or path-like, default "default"
        An .osim file (OpenSim 4 format; 3.x files are upgraded as OpenSim 4.6 upgrades them)
        or ``"default"``: histact's default model (gait2354 with a Plug-in-Gait marker set).

    Returns
    -------
    histact.model.Model
        The compiled, immutable model.
    """
    from histact.model.osim import load_model as load
    from histact.resources import model_argument

    return load(model_argument(str(path)) if str(path) == "default" else path)


def read_c3d(path: PathLike, **settings):
    """Read a C3D file as :func:`import_trial` reads it.

    Parameters
    ----------
    path : str or path-like
        The .c3d file (Vicon or Qualisys; force plates of types 1-4).
    **settings
        Fields of :class:`~histact.stages.import_trial.ImportSettings` (``frame``,
        ``rotation``, ``unloaded_below_n``).

    Returns
    -------
    histact.io.c3d.C3DTrial
        Markers (m), analog channels and force plates in SI units.
    """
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
    """Import a C3D trial as OpenSim tables.

    Parameters
    ----------
    c3d : str or path-like
        The .c3d file.
    settings : ImportSettings, optional
        The stage's settings (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.import_trial.ImportSettings` to change.

    Returns
    -------
    histact.stages.import_trial.ImportResult
        ``markers``, ``grf``, ``analog``; ``write(dir)`` writes markers.trc, grf.mot,
        analog.sto, trial.json and, with measured loads, grf.xml.
    """
    from histact.stages import import_trial as stage

    return stage.run(c3d, _settings(stage.ImportSettings, settings, overrides))


def scale(model=None, static=None, settings=None, **overrides):
    """Scale a generic model to a subject, as OpenSim's ScaleTool.

    Parameters
    ----------
    model : str, path-like or Model, optional
        ``"default"``, an .osim path or a Model; None: the setup's model.
    static : str, path-like or MarkerTable, optional
        The static trial (.trc); None: the setup's.
    settings : ScaleSettings, optional
        The stage's settings (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.scale.ScaleSettings` (``setup``, ``mass_kg``,
        ``height_m``, ``time_range``, ``name``).

    Returns
    -------
    histact.stages.scale.ScaleResult
        ``.model`` is the scaled model; ``write(dir)`` writes it as .osim with its record.
    """
    from histact.stages import scale as stage

    if isinstance(model, str) and model == "default":
        from histact.resources import DEFAULT_MODEL

        model = DEFAULT_MODEL
    return stage.run(
        stage.ScaleInputs(model, static), _settings(stage.ScaleSettings, settings, overrides)
    )


def inverse_kinematics(model, markers, coordinates=None, settings=None, **overrides):
    """Joint coordinates from markers for the whole trial, as OpenSim's InverseKinematicsTool.

    Parameters
    ----------
    model : str, path-like or Model
        The (scaled) model.
    markers : str, path-like or MarkerTable
        The marker trajectories (.trc).
    coordinates : str, path-like or TimeSeriesTable, optional
        The coordinate file of ``from_file`` coordinate tasks.
    settings : IKSettings, optional
        The stage's settings (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.ik.IKSettings` (``weights``, ``time_range``,
        ``max_iterations``, ``step_tolerance``).

    Returns
    -------
    histact.stages.ik.IKResult
        ``coordinates_table()`` is ik.mot's table; ``write(dir)`` writes ik.mot, the marker
        errors and the record.
    """
    from histact.stages import ik

    return ik.run(
        ik.IKInputs(_model(model), markers, coordinates),
        _settings(ik.IKSettings, settings, overrides),
    )


def inverse_dynamics(model, coordinates, grf=None, loads=None, settings=None, **overrides):
    """Generalized forces, as OpenSim's InverseDynamicsTool.

    Parameters
    ----------
    model : str, path-like or Model
        The (scaled) model.
    coordinates : str, path-like or TimeSeriesTable
        The motion (.mot from IK).
    grf : str, path-like or TimeSeriesTable, optional
        The load data (grf.mot).
    loads : str, path-like, ExternalLoads or "auto", optional
        An ExternalLoads .xml or object, ``"auto"`` (each plate on the nearest foot; the
        default when ``grf`` is given) or None (no external loads).
    settings : IDSettings, optional
        The stage's settings (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.id.IDSettings` (``lowpass_hz``, ``time_range``).

    Returns
    -------
    histact.stages.id.IDResult
        ``table()`` is id.sto's table (N, N·m).
    """
    from histact.stages import id as stage

    return stage.run(
        stage.IDInputs(_model(model), coordinates, grf, loads),
        _settings(stage.IDSettings, settings, overrides),
    )


def process_emg(trials: Mapping[str, Any], muscle_map=None, settings=None, **overrides):
    """One subject's raw EMG rectified, low-passed and normalized 0..1 over its trials.

    Kosterina et al. 2013, section 2.2: zero-phase Butterworth low-pass of the rectified
    signal, then each channel divided by its maximum over the MVIC and movement trials.

    Parameters
    ----------
    trials : mapping of str to path-like or TimeSeriesTable
        {trial name: analog .sto path or table}.
    muscle_map : str, path-like or MuscleMap, optional
        The EMG-channel-to-muscle map (default: histact's).
    settings : EmgSettings, optional
        The stage's settings (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.emg.EmgSettings` (``cutoff_hz``, ``order``,
        ``remove_offset``, ``channels``).

    Returns
    -------
    histact.stages.emg.EmgResult
        ``.trials``: the normalized tables per trial.
    """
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
    """Muscle activations and forces of the whole trial, as OpenSim's StaticOptimization.

    Minimises Σ w_i·A_i^p per frame (``cost`` uniform: w = 1, OpenSim's; volume: w = V_i,
    Kosterina et al. 2013 section 2.3) with the muscles' moments equal to the inverse-dynamics
    moments, optionally with each A_i within its EMG ± ``emg_band``.

    Parameters
    ----------
    model : str, path-like or Model
        The (scaled) model.
    coordinates : str, path-like or TimeSeriesTable
        The motion (.mot from IK).
    grf : str, path-like or TimeSeriesTable, optional
        The load data.
    loads : str, path-like, ExternalLoads or "auto", optional
        As in :func:`inverse_dynamics`.
    emg : str, path-like or TimeSeriesTable, optional
        Normalized EMG (emg.sto) for the activation bounds.
    muscle_map : str, path-like or MuscleMap, optional
        The EMG-channel-to-muscle map (default: histact's).
    settings : SOSettings, optional
        The stage's settings (default: the defaults).
    id_settings : IDSettings, optional
        Settings of the inverse dynamics inside (default: the defaults).
    **overrides
        Fields of :class:`~histact.stages.so.SOSettings` (``cost``, ``exponent``,
        ``reserves``, ``passive``, ``specific_tension``, ``fiber_kinematics``, ``emg_band``,
        ``emg_bounds``);
        ``lowpass_hz`` and ``time_range`` go to the inverse dynamics.

    Returns
    -------
    histact.stages.so.SOResult
        ``.table``: the muscle table (A, F, fibre states); ``write(dir)`` writes the so/
        folder.
    """
    from histact.stages import so
    from histact.stages.id import IDSettings

    id_overrides = {k: overrides.pop(k) for k in ("lowpass_hz", "time_range") if k in overrides}
    return so.run(
        so.SOInputs(_model(model), coordinates, grf, loads, emg=emg, muscle_map=muscle_map),
        _settings(so.SOSettings, settings, overrides),
        _settings(IDSettings, id_settings, id_overrides),
    )


def apply_history(so, plugin: str = "kosterina2013", params=None, settings=None):
    """Apply a history plug-in to static-optimization results.

    Kosterina et al. 2013 Eqs. 4-7 by default: W = Σ F·l̇·Δt, dF_mod = K_hist·W·A,
    A_mod = A − c·dF_mod/(cos α·F_lv).

    Parameters
    ----------
    so : SOResult, MuscleTable or path-like
        The results (an SOResult, a MuscleTable or histact's so/ folder).
    plugin : str, default "kosterina2013"
        The plug-in's name (``histact plugins list``).
    params : mapping, optional
        The plug-in's parameters, e.g. ``{"K_hist": 10}``.
    settings : HistorySettings, optional
        Given instead of ``plugin`` and ``params``.

    Returns
    -------
    histact.stages.history.HistoryResult
        A_mod, dF_mod, W and F + dF_mod per muscle.
    """
    from histact.stages import history

    chosen = settings or history.HistorySettings(plugin=plugin, params=dict(params or {}))
    return history.run(history.HistoryInputs(so=so), chosen)


def apply_history_opensim(prefix: PathLike, muscle_analysis: PathLike, **options):
    """:func:`apply_history` on OpenSim's own StaticOptimization and MuscleAnalysis results.

    Parameters
    ----------
    prefix : str or path-like
        The common prefix of ``<prefix>_StaticOptimization_activation.sto`` and ``_force.sto``.
    muscle_analysis : str or path-like
        The MuscleAnalysis results' folder or prefix.
    **options
        ``plugin``, ``params`` (as in :func:`apply_history`) and ``repair`` (bool).

    Returns
    -------
    histact.stages.history.HistoryResult
    """
    from histact.stages import history

    settings = history.HistorySettings(
        plugin=options.pop("plugin", "kosterina2013"), params=dict(options.pop("params", {}))
    )
    inputs = history.HistoryInputs(
        opensim_so=prefix, muscle_analysis=muscle_analysis, repair=options.pop("repair", False)
    )
    return history.run(inputs, settings)


def compare(emg, activation, activation_mod, settings=None, **options):
    """RMSE of EMG − A and of EMG − A_mod for one trial.

    Parameters
    ----------
    emg : str, path-like or TimeSeriesTable
        Normalized EMG (emg.sto).
    activation : str, path-like or table
        A (histact's so/ folder or its activation table).
    activation_mod : str, path-like or table
        A_mod (histact's history/ folder or its table).
    settings : CompareSettings, optional
        The stage's settings (default: the defaults).
    **options
        ``movement``, ``muscles``, ``subject``, ``trial``, ``muscle_map`` (inputs) and
        :class:`~histact.stages.compare.CompareSettings` fields (``sides``, ``pairs``, ...).

    Returns
    -------
    histact.stages.compare.CompareResult
        ``.rows``: one per compared muscle and side.
    """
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
    """Make synthetic subjects with a known truth (all or none).

    Parameters
    ----------
    out : str or path-like
        The folder to write (C3D trials, ``Sxx/truth/``, subjects.json, study.toml).
    settings : SubjectsSettings, optional
        The stage's settings (default: the defaults).
    **options
        Fields of :class:`~histact.subjects.settings.SubjectsSettings`, e.g.
        ``subjects=2, truth="plain"``.

    Returns
    -------
    histact.stages.subjects.SubjectsResult
        ``.c3d_files``, ``.manifest`` (subjects.json).
    """
    from histact.stages import subjects

    scratch = Path(out).absolute().parent
    result = subjects.run(
        subjects.SubjectsInputs(scratch=scratch),
        _settings(subjects.SubjectsSettings, settings, options),
    )
    return result.write(out)


def read_config(path: PathLike | None = None):
    """Read a study config.

    Parameters
    ----------
    path : str or path-like, optional
        A .toml file; None: histact's default config (the paper's protocol on synthetic
        subjects).

    Returns
    -------
    histact.study.StudyConfig
    """
    from histact.study import DEFAULT_CONFIG
    from histact.study import read_config as read

    return read(DEFAULT_CONFIG if path is None else path)


def run_study(config=None, out: PathLike = "study_output", *, force=None, resume=False, **sections):
    """Run a whole study into ``out``.

    Parameters
    ----------
    config : StudyConfig, str or path-like, optional
        A config, a .toml path or None (the default config; with ``resume``, the config the
        interrupted study recorded).
    out : str or path-like, default "study_output"
        The output folder (also the cache of an incremental rerun: stages whose inputs and
        settings are unchanged are reused).
    force : bool, str or sequence of str, optional
        True (or "all") reruns every stage; a stage name (or several) reruns that stage and
        every stage downstream of it.
    resume : bool, default False
        Continue the study interrupted in ``out``: finished trials kept, the others redone.
    **sections
        Changes per config section, e.g. ``subjects={"n": 2}, run={"executor": "serial"}``.

    Returns
    -------
    histact.study.StudyResult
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
