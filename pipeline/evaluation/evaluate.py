"""One trial under a comparison design: windows, static optimization per design, the history
plug-in, the comparison with its diagnostics, and the data K_hist is identified from.

:func:`evaluate_trial` works on arrays (what the study has in memory after ID);
:func:`load_trial` rebuilds those arrays from a study's trial folder (``ik.mot``, ``grf.mot``,
``emg.sto``: inverse dynamics is re-run with the same low-pass, which is deterministic) and
:func:`write_trial_evaluation` writes ``<trial>/evaluation/<design>/`` (``rows.csv``,
``cycles.csv``, ``k_units.npz``, ``evaluation.json``) for :mod:`histact.evaluation.k_fit` and
:mod:`histact.evaluation.statistics` to pool.

The K_hist data (:class:`KUnit`, one per compared muscle and cycle): the EMG, A and the
regressor ``x = W·A/(F_lv·cos α)`` of Kosterina et al. 2013 (seed 001) Eqs. (4)–(5) and (7):
``A_mod(K) = clip(A − c·K·x, 0, 1)``, W the plug-in's work (which does not depend on K). Only
the product c·K enters, so only c·K is identifiable from activations.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from histact.emg_bounds import EmgBounds
from histact.errors import HistactError
from histact.evaluation.compare import (
    ComparisonRow,
    MusclePair,
    TrialSeries,
    compare_trial,
    cycle_records,
    shifted_emg,
)
from histact.evaluation.designs import (
    DEFAULT_DESIGN_SETTINGS,
    DesignSettings,
    cached_solve_design,
    compared_columns,
    design_bounds,
    history_of_solves,
    solve_design,
)
from histact.evaluation.windows import TrialWindows, detect_windows, rotational_columns

PathLike = str | os.PathLike[str]
EVALUATION_DIR = "evaluation"
ROWS_FILE = "rows.csv"
CYCLES_FILE = "cycles.csv"
UNITS_FILE = "k_units.npz"
RECORD_FILE = "evaluation.json"


@dataclass(frozen=True, eq=False)
class KUnit:
    """One compared muscle over one cycle (or the movement window when no cycles were found):
    ``emg`` (delay-aligned when ``aligned``), ``activation`` A and ``x = W·A/(F_lv·cos α)``
    at the window's frames."""

    subject: str
    trial: str
    movement: str
    paper: str
    side: str
    muscle: str
    cycle: int
    emg: np.ndarray
    activation: np.ndarray
    x: np.ndarray
    aligned: bool = True


@dataclass(frozen=True, eq=False)
class TrialEvaluation:
    """A trial under one design: the comparison rows, the series, the K units, a record."""

    rows: list[ComparisonRow]
    series: TrialSeries
    units: list[KUnit]
    record: dict[str, Any] = field(default_factory=dict)


def _muscle(model, name: str):
    return model.muscles[model.muscle_names.index(name)]


def history_regressor(table, work, muscle: str) -> np.ndarray:
    """``x = W·A/(F_lv·cos α)`` of one muscle (0 where ``F_lv·cos α`` is not positive)."""
    i = table.muscles.index(muscle)
    capacity = table.f_lv[:, i] * table.cos_alpha[:, i]
    numerator = work[:, i] * table.activation[:, i]
    out = np.zeros_like(numerator)
    np.divide(numerator, capacity, out=out, where=np.isfinite(capacity) & (capacity > 0))
    return out


def evaluate_trial(
    model,
    time,
    q,
    qdot,
    generalized_forces,
    bounds: EmgBounds,
    emg,
    pairs: Sequence[MusclePair],
    *,
    settings: DesignSettings = DEFAULT_DESIGN_SETTINGS,
    plugin: str = "kosterina2013",
    params: Mapping[str, Any] | None = None,
    so_options: Mapping[str, Any] | None = None,
    other: EmgBounds | None = None,
    subject: str = "",
    trial: str = "",
    movement: str | None = None,
    coordinate_names: Sequence[str] | None = None,
    emg_source=None,
    align_units: bool = True,
    solves_cache: PathLike | None = None,
    model_key: str = "",
    delay_memo=None,
) -> TrialEvaluation:
    """A trial under ``settings.design``; ``emg`` is the normalized EMG table
    (:class:`histact.tables.TimeSeriesTable`), ``bounds`` its activation bounds at ``time``,
    ``q``/``qdot``/``generalized_forces`` the inverse dynamics' motion and forces (model
    coordinate order unless ``coordinate_names`` is given). With ``solves_cache`` (a file
    path) and ``model_key`` (what identifies the model, e.g. its file's hash), the design's
    static optimization is read from that file when it holds the same problem and written
    there otherwise (:func:`histact.evaluation.designs.cached_solve_design`): a rerun with
    other history parameters solves nothing; with ``delay_memo`` (a :class:`DelayMemo`),
    it searches no delay it has searched before."""
    settings.check()
    time = np.asarray(time, dtype=float)
    q = np.asarray(q, dtype=float)
    names = tuple(coordinate_names or model.coordinate_names)
    notes: list[str] = []
    windows: TrialWindows | None
    try:
        windows = detect_windows(
            time, q[:, rotational_columns(model, names)], settings.windows, source=trial or None
        )
    except HistactError as error:
        windows = None
        notes.append(f"no movement window ({error.message}): RMSE over the whole trial")
    compared = tuple(pair.muscle for pair in pairs)
    model_lower = [_muscle(model, m).min_control for m in bounds.muscles]
    model_upper = [_muscle(model, m).max_control for m in bounds.muscles]
    chosen = design_bounds(
        settings.design,
        bounds,
        compared,
        model_lower,
        model_upper,
        windows=windows,
        split=settings.split,
        other=other,
    )
    notes.extend(chosen.notes)
    if solves_cache is not None:
        solution, reused = cached_solve_design(
            solves_cache, model_key, model, time, q, qdot, generalized_forces, chosen,
            source=trial or None, **dict(so_options or {}),
        )  # fmt: skip
    else:
        solution, reused = solve_design(
            model, time, q, qdot, generalized_forces, chosen,
            source=trial or None, **dict(so_options or {}),
        ), False  # fmt: skip
    histories = history_of_solves(solution, plugin, params)
    activation = solution.compared_activation()
    activation_mod = compared_columns(solution, [h.activation_mod for h in histories])
    lower, upper = chosen.compared_bounds()
    rows, series = compare_trial(
        time,
        compared,
        activation,
        activation_mod,
        emg.time,
        emg.labels,
        emg.data,
        pairs,
        subject=subject,
        trial=trial,
        movement=movement,
        emg_source=emg_source,
        windows=windows,
        window=settings.window,
        lower=lower,
        upper=upper,
        design=settings.design,
        delay_bounds=settings.delay_bounds_s,
        delay_memo=delay_memo,
    )
    units = []
    spans = windows.cycles if windows is not None else ((0, time.size - 1),)
    labels = list(emg.labels)
    for j, (pair, row) in enumerate(zip(pairs, rows, strict=True)):
        s = chosen.solve_of[j]
        x = history_regressor(solution.tables[s], histories[s].work, pair.muscle)
        channel = np.asarray(emg.data, dtype=float)[:, labels.index(pair.channel)]
        aligned = align_units and np.isfinite(row.delay_s)
        delay = row.delay_s if aligned else 0.0
        reference = shifted_emg(time, emg.time, channel, delay)[0]
        for k, (first, last) in enumerate(spans):
            frames = slice(first, last + 1)
            units.append(
                KUnit(
                    subject=subject,
                    trial=trial,
                    movement=row.movement,
                    paper=pair.paper,
                    side=pair.side,
                    muscle=pair.muscle,
                    cycle=k + 1,
                    emg=reference[frames],
                    activation=activation[frames, j],
                    x=x[frames],
                    aligned=bool(aligned),
                )
            )
    peak_ratio = {}
    for j, pair in enumerate(pairs):
        s = chosen.solve_of[j]
        i = solution.tables[s].muscles.index(pair.muscle)
        force = np.abs(solution.tables[s].force[:, i])
        dF = np.abs(histories[s].dF_mod[:, i])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(
                force > 1e-6 * _muscle(model, pair.muscle).max_isometric_force, dF / force, 0.0
            )
        peak_ratio[pair.label] = {
            "peak_dF_over_F": float(np.max(ratio)) if ratio.size else 0.0,
            "peak_dF_over_F0": float(np.max(dF) / _muscle(model, pair.muscle).max_isometric_force),
        }
    record = {
        "subject": subject,
        "trial": trial,
        "design": settings.design,
        "settings": settings.record(),
        "plugin": plugin,
        "params": dict(params or {}),
        "so_options": dict(so_options or {}),
        "windows": None if windows is None else windows.record(),
        "solves": len(chosen.solves),
        "solves_reused": bool(reused),
        "status": list(solution.status),
        "notes": notes,
        "history_peaks": peak_ratio,
        "history_warnings": sorted({w for h in histories for w in h.warnings}),
        "k_units_aligned": bool(align_units),
        "only_cK_identifiable": (
            "A_mod = A - c*K_hist*W*A/(F_lv*cos(alpha)): activations identify only c*K_hist"
        ),
    }
    return TrialEvaluation(rows, series, units, record)


@dataclass(frozen=True, eq=False)
class TrialInputs:
    """What :func:`evaluate_trial` needs, read from a study's trial folder."""

    model: Any
    time: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    forces: np.ndarray
    emg: Any
    bounds: EmgBounds
    pairs: list[MusclePair]
    emg_source: str


def load_trial(
    trial_dir: PathLike,
    model_file: PathLike,
    *,
    papers: Sequence[str],
    sides: Sequence[str] = ("r", "l"),
    band: float = 0.10,
    lowpass_hz: float | None = 6.0,
    muscle_map: PathLike | None = None,
    model=None,
) -> TrialInputs:
    """Rebuild a study trial's ID motion, forces, EMG and bounds from its folder (``ik.mot``,
    ``grf.mot``, ``emg.sto``; the model the study scaled, ``model_file``, or ``model`` when
    already read from it)."""
    from histact.emg_bounds import (
        DEFAULT_MUSCLE_MAP,
        emg_activation_bounds,
        left_out_channels,
        load_muscle_map,
    )
    from histact.evaluation.compare import muscle_pairs
    from histact.model.osim import load_model
    from histact.stages.emg import read_emg

    trial_dir = Path(trial_dir)
    model = load_model(model_file) if model is None else model
    the_map = load_muscle_map(DEFAULT_MUSCLE_MAP if muscle_map is None else muscle_map)
    the_map = the_map.for_model(model.muscle_names)  # the model's names of the map's muscles
    emg_path = trial_dir / "emg.sto"
    emg = read_emg(emg_path)
    time, q, qdot, forces = trial_dynamics(
        model, trial_dir, model_file, lowpass_hz, cache=trial_dir / EVALUATION_DIR / DYNAMICS_FILE
    )
    bounds = emg_activation_bounds(
        emg,
        time,
        the_map,
        model.muscle_names,
        band=band,
        emg_source=emg_path,
        model_name=model.name,
    )
    pairs = muscle_pairs(
        the_map.muscles,
        {label: the_map.muscle_for_channel(label) for label in emg.labels},
        papers,
        sides,
        source=emg_path,
        left_out=left_out_channels(emg),
    )
    return TrialInputs(
        model,
        time,
        q,
        qdot,
        forces,
        emg,
        bounds,
        pairs,
        os.fspath(emg_path),
    )


#: ``<trial>/evaluation/delays.json``: the EMG-to-activation delays estimated in a trial, by
#: content key (:class:`DelayMemo`).
DELAYS_FILE = "delays.json"


class DelayMemo(dict):
    """The delays a trial's comparisons estimated (:func:`histact.evaluation.compare.
    estimate_delay`'s memo, by :func:`~histact.evaluation.compare.delay_key`), read from
    ``path`` and written back by :meth:`save`: a rerun with the same A and EMG (after a change
    of K_hist) searches no delay again. Only the delays asked for or entered since it was
    read are written back (the file does not grow with delays no longer asked for)."""

    def __init__(self, path: PathLike) -> None:
        super().__init__()
        self.path, self.used = Path(path), set()
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            data = {}
        if isinstance(data, dict):
            self.update({str(k): float(v) for k, v in data.items() if isinstance(v, int | float)})
        self._read = dict(self)

    @classmethod
    def of_trial(cls, trial_dir: PathLike) -> DelayMemo:
        """The memo of a study's trial folder: ``<trial>/evaluation/delays.json``."""
        return cls(Path(trial_dir) / EVALUATION_DIR / DELAYS_FILE)

    def get(self, key, default=None):
        if key in self:
            self.used.add(key)
        return super().get(key, default)

    def __setitem__(self, key, value) -> None:
        self.used.add(key)
        super().__setitem__(key, value)

    def save(self) -> None:
        """Write the delays asked for or entered (nothing when they are those read)."""
        from histact.io.atomic import atomic_write

        kept = {key: self[key] for key in sorted(self.used)}
        if kept.keys() == self._read.keys() and all(
            kept[k] == self._read[k] or (math.isnan(kept[k]) and math.isnan(self._read[k]))
            for k in kept
        ):
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(self.path, "w", encoding="utf-8") as handle:
            handle.write(json.dumps(kept, indent=0, sort_keys=True) + "\n")
        self._read = dict(kept)


#: ``<trial>/evaluation/inverse_dynamics.npz``: :func:`trial_dynamics`' arrays under their key.
DYNAMICS_FILE = "inverse_dynamics.npz"
_DYNAMICS_ARRAYS = ("time", "q", "qdot", "forces")


def dynamics_key(trial_dir: PathLike, model_file: PathLike, lowpass_hz: float | None) -> str:
    """A content key of :func:`trial_dynamics`' result: the content hashes of the model file,
    ``ik.mot`` and ``grf.mot``, the low-pass and the histact version (what the inverse
    dynamics reads; nothing of the history plug-in or the design)."""
    from histact import __version__
    from histact.incremental import Hashes

    hashes, trial_dir = Hashes(), Path(trial_dir)
    head = {
        "model": hashes(model_file),
        "coordinates": hashes(trial_dir / "ik.mot"),
        "grf": hashes(trial_dir / "grf.mot"),
        "lowpass_hz": lowpass_hz,
        "external_loads": "auto",
        "histact": __version__,
    }
    return hashlib.sha256(json.dumps(head, sort_keys=True).encode()).hexdigest()


def trial_dynamics(
    model, trial_dir: PathLike, model_file: PathLike, lowpass_hz: float | None, *, cache=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Time, q, qdot (the low-passed motion) and the generalized forces of a study trial's
    inverse dynamics (:func:`histact.algorithms.inverse_dynamics.generalized_forces_for_trial`
    on ``ik.mot`` and ``grf.mot``, the study's low-pass), as the ID stage computed them.
    With ``cache`` (a :data:`DYNAMICS_FILE` path) the arrays are read from there when its key
    (:func:`dynamics_key`) is the same, else computed and written there (binary: the same
    doubles), so a rerun after a change of the history plug-in does not redo the inverse
    dynamics."""
    from histact.io.atomic import atomic_write

    trial_dir = Path(trial_dir)
    key = dynamics_key(trial_dir, model_file, lowpass_hz) if cache is not None else ""
    if cache is not None and os.path.isfile(cache):
        try:
            with np.load(cache, allow_pickle=False) as data:
                if str(data["key"]) == key:
                    return tuple(np.asarray(data[name]) for name in _DYNAMICS_ARRAYS)
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
            pass  # unreadable, cut short or of another layout: computed again below
    from histact.algorithms.inverse_dynamics import generalized_forces_for_trial
    from histact.io.sto import read_sto

    dynamics = generalized_forces_for_trial(
        model,
        read_sto(trial_dir / "ik.mot"),
        read_sto(trial_dir / "grf.mot"),
        "auto",
        lowpass_hz=lowpass_hz,
        coordinates_source=trial_dir / "ik.mot",
        grf_source=trial_dir / "grf.mot",
    )
    motion = dynamics.motion
    arrays = (motion.time, motion.q, motion.qdot, dynamics.forces)
    if cache is not None:
        os.makedirs(os.path.dirname(cache) or ".", exist_ok=True)
        with atomic_write(cache, "wb") as handle:
            np.savez(handle, key=np.array(key), **dict(zip(_DYNAMICS_ARRAYS, arrays, strict=True)))
    return arrays


def units_arrays(units: Sequence[KUnit]) -> dict[str, np.ndarray]:
    """The units as flat arrays (one row per frame) for ``k_units.npz``."""
    keys = ("subject", "trial", "movement", "paper", "side", "muscle")
    framed = [u for u in units if u.x.size]  # a unit without frames has no row
    sizes = [u.x.size for u in framed]

    def per_frame(values, dtype) -> np.ndarray:
        return np.repeat(np.array(values, dtype=dtype), sizes)

    out: dict[str, np.ndarray] = {
        key: per_frame([getattr(u, key) for u in framed], str) for key in keys
    }
    out["cycle"] = per_frame([u.cycle for u in framed], int)
    for key in ("emg", "activation", "x"):
        out[key] = np.concatenate([getattr(u, key) for u in units]) if units else np.zeros(0)
    out["aligned"] = per_frame([u.aligned for u in framed], bool)
    return out


def units_from_arrays(arrays: Mapping[str, np.ndarray]) -> list[KUnit]:
    """Inverse of :func:`units_arrays`."""
    keys = ("subject", "trial", "movement", "paper", "side", "muscle", "cycle")
    frames = len(arrays["x"])
    if not frames:
        return []
    # A unit's frames are one run of rows with the same identity (units_arrays writes them
    # so); runs of one identity that are not adjacent are joined, in the order first seen.
    starts_run = np.zeros(frames, dtype=bool)
    starts_run[0] = True
    for key in keys:
        column = np.asarray(arrays[key])
        starts_run[1:] |= column[1:] != column[:-1]
    starts = np.flatnonzero(starts_run)
    runs: dict[tuple, list[slice]] = {}
    for start, end in zip(starts, np.r_[starts[1:], frames], strict=True):
        identity = tuple(arrays[k][start].item() for k in keys)
        runs.setdefault(identity, []).append(slice(int(start), int(end)))

    def joined(key: str, slices: list[slice]) -> np.ndarray:
        return np.concatenate([np.asarray(arrays[key][s], dtype=float) for s in slices])

    return [
        KUnit(
            *(str(v) for v in identity[:-1]),
            cycle=int(identity[-1]),
            emg=joined("emg", slices),
            activation=joined("activation", slices),
            x=joined("x", slices),
            aligned=bool(arrays["aligned"][slices[0].start]),
        )
        for identity, slices in runs.items()
    ]


def write_trial_evaluation(directory: PathLike, evaluation: TrialEvaluation) -> Path:
    """Write ``rows.csv``, ``cycles.csv``, ``k_units.npz`` and ``evaluation.json`` into
    ``directory`` (all or none)."""
    from histact.evaluation.report import _write_csv
    from histact.io.atomic import write_together

    directory = Path(directory)
    rows = [r.as_dict() for r in evaluation.rows]
    cycles = cycle_records(evaluation.rows)
    arrays = units_arrays(evaluation.units)

    def npz(path: Path) -> None:
        with open(path, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    def record(path: Path) -> None:
        path.write_text(json.dumps(evaluation.record, indent=2, default=float) + "\n")

    write_together(
        {
            directory / ROWS_FILE: lambda p: _write_csv(p, list(rows[0]) if rows else [], rows),
            directory / CYCLES_FILE: lambda p: _write_csv(
                p, list(cycles[0]) if cycles else ["cycle"], cycles
            ),
            directory / UNITS_FILE: npz,
            directory / RECORD_FILE: record,
        }
    )
    return directory


def read_units(directory: PathLike) -> list[KUnit]:
    """The K units a :func:`write_trial_evaluation` directory holds."""
    path = Path(directory) / UNITS_FILE
    if not path.is_file():
        raise HistactError(path, "no such file (histact evaluation K units)")
    with np.load(path) as data:
        return units_from_arrays({k: data[k] for k in data.files})


def read_rows(directory: PathLike) -> list[ComparisonRow]:
    """The comparison rows of a :func:`write_trial_evaluation` directory (cycle RMSEs from
    ``cycles.csv``)."""
    import csv

    directory = Path(directory)
    path = directory / ROWS_FILE
    if not path.is_file():
        raise HistactError(path, "no such file (histact evaluation rows)")
    cycles: dict[tuple[str, ...], list[dict]] = {}
    cycle_path = directory / CYCLES_FILE
    if cycle_path.is_file():
        with open(cycle_path, encoding="utf-8", newline="") as handle:
            for record in csv.DictReader(handle):
                key = (record["subject"], record["trial"], record["muscle"], record["side"])
                cycles.setdefault(key, []).append(record)
    rows = []
    with open(path, encoding="utf-8", newline="") as handle:
        for r in csv.DictReader(handle):
            mine = cycles.get((r["subject"], r["trial"], r["muscle"], r["side"]), [])

            def number(key: str, record=r) -> float:
                value = record.get(key, "")
                return float(value) if value not in ("", None) else float("nan")

            rows.append(
                ComparisonRow(
                    subject=r["subject"],
                    trial=r["trial"],
                    movement=r["movement"],
                    paper=r["muscle"],
                    side=r["side"],
                    muscle=r["model_muscle"],
                    channel=r["emg_channel"],
                    frames=int(r["frames"]),
                    rmse_A=number("rmse_A"),
                    rmse_Amod=number("rmse_Amod"),
                    design=r["design"],
                    window=r["window"],
                    window_start_s=number("window_start_s"),
                    window_end_s=number("window_end_s"),
                    rmse_A_trial=number("rmse_A_trial"),
                    rmse_Amod_trial=number("rmse_Amod_trial"),
                    sign_agreement=number("sign_agreement"),
                    on_bound=number("on_bound"),
                    delay_s=number("delay_s"),
                    rmse_A_aligned=number("rmse_A_aligned"),
                    rmse_Amod_aligned=number("rmse_Amod_aligned"),
                    cycle_rmse_A=tuple(float(c["rmse_A"]) for c in mine),
                    cycle_rmse_Amod=tuple(float(c["rmse_Amod"]) for c in mine),
                    cycle_spans_s=tuple((float(c["start_s"]), float(c["end_s"])) for c in mine),
                )
            )
    return rows
