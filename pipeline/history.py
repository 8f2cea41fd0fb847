"""Run a history plug-in on a trial's muscle table, from histact's or OpenSim's results.

* :func:`read_histact_so` reads histact's static-optimization output directory (layout in
  :mod:`histact.muscle_table`).
* :func:`read_opensim_so` reads OpenSim's ``StaticOptimization`` activation/force files plus
  ``MuscleAnalysis`` outputs, so existing OpenSim results work unchanged.
* :func:`run_history` runs a plug-in (:mod:`histact.plugins`); :func:`history_tables` and
  :func:`history_record` are what the history stage (:mod:`histact.stages.history`) writes:
  ``activation_mod.sto``, ``dF_mod.sto``, ``work.sto``, ``force_total.sto``, a plug-in's extra
  tables, and ``plugin.json``, all or nothing.

Reconstructing the muscle table from OpenSim 4.x output
-------------------------------------------------------
OpenSim's ``StaticOptimization`` (with ``use_muscle_physiology``, its default) gives each
muscle the actuation ``A·C``, where ``C = calcInextensibleTendonActiveFiberForce(s, 1.0)``
is the active fiber force along the tendon at full activation computed with a *rigid tendon*
(fiber length and velocity from the muscle-tendon length and speed), and no passive fiber
force (``StaticOptimizationTarget::prepareToOptimize`` and ``computeAcceleration``, which
overrides the muscle's actuation with ``A·C``). So its force file holds
``F* = A·F_max·f_L·f_V·cos α`` exactly, the rigid-tendon case of seed 001 Eq. (1) with
``F_passive = 0``. The table is therefore built as:

==================  ===================================================================
``activation``      ``<PREFIX>_StaticOptimization_activation.sto`` (muscle columns only;
                    reserve/coordinate actuators are ignored)
``force``           ``<PREFIX>_StaticOptimization_force.sto``
``cos_alpha``       cos of ``*_MuscleAnalysis_PennationAngle.sto`` (radians, or degrees when
                    its header says ``inDegrees=yes``)
``f_lv``            ``F*/(A·cos α)``: the force per unit activation along the tendon that SO
                    used, divided by cos α, i.e. F_max·f_L·f_V in the fiber direction.
                    Frames where ``A ≤ 1e-9`` (no ratio) take ``F*/A`` linearly interpolated
                    in time from the other frames.
``passive_force``   0, because OpenSim's SO force has no passive part (MuscleAnalysis's
                    ``PassiveFiberForce`` describes its own analysis state, not F*)
``fiber_length``    ``*_MuscleAnalysis_FiberLength.sto``
``fiber_velocity``  ``*_MuscleAnalysis_FiberVelocity.sto`` (> 0 lengthening)
``mt_length``       ``*_MuscleAnalysis_Length.sto``
``mt_velocity``     time derivative of ``Length`` (``numpy.gradient``: second-order central
                    differences, one-sided at the ends; MuscleAnalysis writes no speed file)
==================  ===================================================================

Why f_lv comes from the SO force and not from MuscleAnalysis's ``ActiveFiberForce``: that
file is ``a·F_max·f_L·f_V`` at the activation ``a`` of the analysed states (in an AnalyzeTool
run on coordinates, the model's default activation), which no output file records, and at
*its* fiber state (compliant-tendon equilibrium), not SO's rigid-tendon one. Where the two
states coincide — a rigid (or very stiff) tendon and a known analysed activation a —
``ActiveFiberForce = a·f_lv``; the test suite checks this on OpenSim 4.6 runs of ``arm26``
(relative difference 3e-6 with a tendon strain of 1e-6 at F_max, shrinking with it).

MuscleAnalysis must have been run with ``solve_for_equilibrium_for_auxiliary_states=true``:
otherwise fiber lengths stay at the model's defaults, which :func:`read_opensim_so` detects
and reports; single frames where that equilibrium failed are detected by an impossible fiber
speed and refused or, on request, interpolated. OpenSim 4.6's MuscleAnalysis writes the
pennation angle in radians with ``inDegrees=no`` (checked on arm26); a file that says
``inDegrees=yes`` is converted, and angles above pi/2 in a file that does not are refused.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__
from histact.errors import HistactError
from histact.io.sto import read_sto
from histact.muscle_table import (
    MuscleTable,
    check_finite,
    check_same_times,
    muscle_difference,
    read_muscle_table,
)
from histact.plugins.base import HistoryPlugin, HistoryResult, ParameterValues, get_plugin
from histact.tables import TimeSeriesTable

PathLike = str | os.PathLike[str]

OPENSIM_SO_SUFFIXES = {
    "activation": "_StaticOptimization_activation.sto",
    "force": "_StaticOptimization_force.sto",
}
MUSCLE_ANALYSIS_OUTPUTS = {
    "fiber_length": "FiberLength",
    "fiber_velocity": "FiberVelocity",
    "pennation_angle": "PennationAngle",
    "mt_length": "Length",
}
ACTIVATION_FLOOR = 1e-9
# Fastest plausible fiber speed (m/s): human fibers reach about 10 optimal lengths/s, i.e.
# 1-2 m/s; anything above this is a frame where MuscleAnalysis's fiber equilibrium failed.
MAX_FIBER_SPEED = 10.0
OUTPUT_UNITS = {"activation_mod": "1", "dF_mod": "N", "work": "J", "force_total": "N"}


@dataclass(frozen=True, eq=False)
class TrialInput:
    """A muscle table and where it came from (recorded in ``plugin.json``)."""

    table: MuscleTable
    kind: str
    files: Mapping[str, str]
    notes: tuple[str, ...] = ()

    def describe(self) -> dict[str, Any]:
        return {"kind": self.kind, "files": dict(self.files), "notes": list(self.notes)}


# --------------------------------------------------------------------------- readers


def read_histact_so(directory: PathLike) -> TrialInput:
    """histact's static-optimization output directory (see :mod:`histact.muscle_table`)."""
    table = read_muscle_table(directory)
    directory = Path(directory).resolve()
    files = {
        name: os.fspath(directory / f"{name}.sto")
        for name in ("activation", "force", "muscle_states")
    }
    return TrialInput(table=table, kind="histact static optimization", files=files)


def muscle_analysis_prefix(location: PathLike) -> Path:
    """The ``<prefix>`` of ``<prefix>_MuscleAnalysis_*.sto``: ``location`` itself when it is
    not a directory, else found from the single ``*_MuscleAnalysis_FiberLength.sto`` in it."""
    location = Path(location)
    if not location.is_dir():
        return location
    found = sorted(location.glob("*_MuscleAnalysis_FiberLength.sto"))
    if not found:
        raise HistactError(location, "no *_MuscleAnalysis_FiberLength.sto in this directory")
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise HistactError(
            location,
            f"several MuscleAnalysis runs ({names}): give the prefix, e.g. "
            f"{found[0].name.removesuffix('_MuscleAnalysis_FiberLength.sto')}",
        )
    return location / found[0].name.removesuffix("_MuscleAnalysis_FiberLength.sto")


def read_opensim_so(
    so_prefix: PathLike,
    muscle_analysis: PathLike,
    *,
    repair: bool = False,
    max_fiber_speed: float = MAX_FIBER_SPEED,
) -> TrialInput:
    """OpenSim StaticOptimization + MuscleAnalysis outputs as a muscle table (module docstring).

    ``so_prefix`` is the path before ``_StaticOptimization_activation.sto``;
    ``muscle_analysis`` a directory holding one run's ``*_MuscleAnalysis_*.sto`` files, or
    that run's path prefix. Raises :class:`HistactError` naming the file for a missing file,
    muscles that differ between files, times that differ, non-finite values, pennation angles
    that cannot be radians, and fiber lengths that do not follow the motion.

    Frames where MuscleAnalysis's fiber equilibrium failed (OpenSim 4.6 then leaves the
    fiber at a default length with an absurd velocity; it happens on arm26 at t = 0.69 s)
    are recognised by ``|fiber velocity| > max_fiber_speed`` (m/s). They are an error unless
    ``repair``: then that muscle's fiber length, fiber velocity and pennation angle at those
    frames are linearly interpolated in time from its other frames, and the repair is listed
    in the notes (``plugin.json``).
    """
    so_paths = {
        key: Path(f"{os.fspath(so_prefix)}{suffix}") for key, suffix in OPENSIM_SO_SUFFIXES.items()
    }
    ma_prefix = muscle_analysis_prefix(muscle_analysis)
    ma_paths = {
        key: Path(f"{os.fspath(ma_prefix)}_MuscleAnalysis_{name}.sto")
        for key, name in MUSCLE_ANALYSIS_OUTPUTS.items()
    }
    for path in (*so_paths.values(), *ma_paths.values()):
        if not path.is_file():
            raise HistactError(path, "no such file")
    so = {key: read_sto(path) for key, path in so_paths.items()}
    ma = {key: read_sto(path) for key, path in ma_paths.items()}

    reference_path = ma_paths["fiber_length"]
    muscles = ma["fiber_length"].labels
    if not muscles:
        raise HistactError(reference_path, "no muscle columns")
    for key, sto in ma.items():
        if set(sto.labels) != set(muscles):
            raise HistactError(
                ma_paths[key], muscle_difference(sto.labels, muscles, reference_path.name)
            )
    for key, sto in so.items():
        missing = [m for m in muscles if m not in sto.labels]
        if missing:
            raise HistactError(
                so_paths[key],
                f"no column for muscle(s) {', '.join(missing)} of {reference_path.name}",
            )
    time = so["activation"].time
    for key, sto in (*so.items(), *ma.items()):
        path = so_paths.get(key) if key in so else ma_paths[key]
        if path != so_paths["activation"]:
            check_same_times(path, sto.time, so_paths["activation"], time)

    def columns(sto: TimeSeriesTable) -> np.ndarray:
        return sto.data[:, [sto.labels.index(m) for m in muscles]]

    values = {key: columns(sto) for key, sto in (*so.items(), *ma.items())}
    for key, array in values.items():
        path = so_paths[key] if key in so else ma_paths[key]
        check_finite(path, key, array, time, muscles)

    pennation = values["pennation_angle"]
    if ma["pennation_angle"].in_degrees:
        pennation = np.deg2rad(pennation)
    elif np.any(np.abs(pennation) > np.pi / 2 + 1e-9):
        raise HistactError(
            ma_paths["pennation_angle"],
            f"pennation angles up to {np.abs(pennation).max():g} exceed pi/2 although the "
            "header does not say inDegrees=yes: are they degrees?",
        )
    _check_fibers_follow_motion(
        ma_paths["fiber_length"], values["fiber_length"], values["mt_length"], muscles
    )
    failed = np.abs(values["fiber_velocity"]) > max_fiber_speed
    repairs: list[str] = []
    if failed.any():
        frame, column = (int(i) for i in np.argwhere(failed)[0])
        where = (
            f"{int(failed.sum())} value(s) with |fiber velocity| > {max_fiber_speed:g} m/s, "
            f"e.g. {muscles[column]} at t = {float(time[frame])!r} s: "
            f"{float(values['fiber_velocity'][frame, column]):g} m/s"
        )
        if not repair:
            raise HistactError(
                ma_paths["fiber_velocity"],
                f"{where}: MuscleAnalysis's fiber equilibrium failed there; rerun it, or "
                "repair those frames by interpolation (--repair-muscle-analysis)",
            )
        for key in ("fiber_length", "fiber_velocity"):
            values[key] = _interpolate_frames(time, values[key], failed)
        pennation = _interpolate_frames(time, pennation, failed)
        repairs.append(f"repaired by interpolation in time: {where}")
    cos_alpha = np.cos(pennation)

    activation, force = values["activation"], values["force"]
    capacity = _capacity_per_activation(activation, force)
    with np.errstate(divide="ignore", invalid="ignore"):
        f_lv = np.where(cos_alpha > 0, capacity / cos_alpha, 0.0)
    mt_velocity = (
        np.gradient(values["mt_length"], time, axis=0)
        if time.size > 1
        else np.zeros_like(values["mt_length"])
    )
    table = MuscleTable(
        time=time,
        muscles=muscles,
        activation=activation,
        force=force,
        fiber_length=values["fiber_length"],
        fiber_velocity=values["fiber_velocity"],
        mt_length=values["mt_length"],
        mt_velocity=mt_velocity,
        f_lv=f_lv,
        cos_alpha=cos_alpha,
        passive_force=np.zeros_like(force),
        source=os.fspath(so_prefix),
    )
    files = {key: os.fspath(path.resolve()) for key, path in (*so_paths.items(), *ma_paths.items())}
    notes = (
        "f_lv = F*/(A*cos(alpha)) (OpenSim SO: F* = A*C, C the rigid-tendon active fiber force "
        "along the tendon at full activation); passive_force = 0 (not part of OpenSim's SO "
        "force); mt_velocity = numpy.gradient of MuscleAnalysis Length",
        *repairs,
    )
    return TrialInput(
        table=table, kind="OpenSim StaticOptimization + MuscleAnalysis", files=files, notes=notes
    )


def _capacity_per_activation(activation: np.ndarray, force: np.ndarray) -> np.ndarray:
    """F*/A per frame and muscle; frames with A ≤ ACTIVATION_FLOOR interpolated in time."""
    valid = activation > ACTIVATION_FLOOR
    capacity = np.zeros_like(force)
    np.divide(force, activation, out=capacity, where=valid)
    frames = np.arange(force.shape[0])
    for muscle in np.flatnonzero(~valid.all(axis=0)):  # only muscles with gaps
        good = valid[:, muscle]
        if good.any():
            capacity[:, muscle] = np.interp(frames, frames[good], capacity[good, muscle])
    return capacity


def _interpolate_frames(time: np.ndarray, values: np.ndarray, bad: np.ndarray) -> np.ndarray:
    """``values`` with the ``bad`` frames of each column replaced by linear interpolation."""
    repaired = values.copy()
    for column in np.flatnonzero(bad.any(axis=0)):
        good = ~bad[:, column]
        if not good.any():
            raise HistactError(None, "no usable frame to interpolate from")
        repaired[~good, column] = np.interp(time[~good], time[good], values[good, column])
    return repaired


def _check_fibers_follow_motion(
    path: Path, fiber_length: np.ndarray, mt_length: np.ndarray, muscles: tuple[str, ...]
) -> None:
    if fiber_length.shape[0] < 2:
        return
    frozen = (np.ptp(fiber_length, axis=0) == 0) & (np.ptp(mt_length, axis=0) > 1e-6)
    if frozen.any():
        names = ", ".join(m for m, f in zip(muscles, frozen, strict=True) if f)
        raise HistactError(
            path,
            f"fiber length of {names} is constant while the muscle-tendon length changes: the "
            "MuscleAnalysis ran without solve_for_equilibrium_for_auxiliary_states=true, so its "
            "fiber lengths are the model's defaults; rerun it with that option",
        )


# --------------------------------------------------------------------------- running and writing


def run_history(
    plugin: HistoryPlugin | str,
    table: MuscleTable,
    params: ParameterValues | Mapping[str, Any] | Iterable[str] | None = None,
) -> HistoryResult:
    """Run ``plugin`` (a :class:`histact.plugins.base.HistoryPlugin` or its name) on ``table`` with
    ``params`` (a mapping, ``key=value`` strings, or resolved values; defaults if None)."""
    if not isinstance(plugin, HistoryPlugin):
        plugin = get_plugin(str(plugin))
    if params is not None and not isinstance(params, ParameterValues | Mapping):
        params = plugin.resolve(list(params))
    result = plugin.run(table, params)
    for name, values in result.tables().items():
        if not np.all(np.isfinite(values)):
            raise HistactError(
                f"plug-in {plugin.name}", f"produced non-finite values in {name} (a bug)"
            )
    return result


def history_tables(result: HistoryResult) -> dict[str, TimeSeriesTable]:
    """The output .sto tables of a :class:`histact.plugins.base.HistoryResult`, a column per
    muscle."""
    tables = {}
    for name, values in result.tables().items():
        header = {
            "plugin": f"{result.plugin} {result.version}",
            "quantity": name,
            "units": OUTPUT_UNITS.get(name, "N"),
        }
        if name == "work" and result.work_convention:
            header["convention"] = result.work_convention
        tables[name] = TimeSeriesTable(
            time=result.time, labels=result.muscles, data=values, name=name, header=header
        )
    return tables


def history_record(
    result: HistoryResult, trial: TrialInput | None, requested: Iterable[str] = ()
) -> dict[str, Any]:
    """The content of ``plugin.json``."""
    plugin = get_plugin(result.plugin)
    frames = len(result.time)
    return {
        "plugin": result.plugin,
        "version": result.version,
        "citation": plugin.citation,
        "histact_version": __version__,
        "parameters": dict(result.params),
        "requested": list(requested),
        "clip_fraction": dict(result.clip_fraction),
        "clip_count": {m: round(f * frames) for m, f in result.clip_fraction.items()},
        "work_convention": result.work_convention,
        "frames": frames,
        "time_range": [float(result.time[0]), float(result.time[-1])],
        "muscles": list(result.muscles),
        "inputs": trial.describe() if trial is not None else None,
        "outputs": [f"{name}.sto" for name in result.tables()] + ["plugin.json"],
        "units": {name: OUTPUT_UNITS.get(name, "N") for name in result.tables()},
        "warnings": list(result.warnings),
    }
