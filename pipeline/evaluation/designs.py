"""Comparison designs: which EMG bounds static optimization gets before A is compared with EMG.

The reference study (Kosterina et al. 2013, seed 001, section 2.3) bounds every activation to
"filtered normalized EMG signal ±10% of its maximum value" and then compares the same
activations with the same EMG (section 2.5). A compared muscle then sits on a bound of its own
EMG for most frames (issue 13: ``EMG ≥ A`` on 99–100 % of frames), so any correction of A
towards its EMG must lower the RMSE and any correction away must raise it: the outcome is fixed
by the sign of the correction before it is computed. The designs here differ only in the bounds
(:func:`design_bounds`); every one solves the same static optimization
(:func:`histact.algorithms.static_optimization.static_optimization`, EMG bounds
``[max(0, e − band), min(1, e + band)]`` as :mod:`histact.emg_bounds`):

``paper``
    every mapped muscle bounded by its own EMG, as the reference study. One solve. Circular
    (:data:`PAPER_WARNING` goes with every result of it).
``unbounded``
    no EMG bounds: each muscle within the model's ``[min_control, max_control]``. One solve.
``leave-one-out`` (default)
    for each compared muscle m, one solve in which every mapped muscle is bounded by its EMG
    except m, which has the model's bounds; m's activation comes from that solve. The other
    muscles' EMG still shapes the sharing (as in the reference study) but m's own EMG never
    enters the A it is compared with. The k solves are stacked as k × frames rows of one call
    (the solver treats frames independently): trial times are offset per copy so that the
    stacked time stays increasing, and every copy is cut back out afterwards.
``split``
    the bounds come from other data than the EMG compared: ``split="cycles"`` bounds each cycle
    of the trial (:mod:`histact.evaluation.windows`) by the phase-averaged EMG of the cycles of
    the other half (even cycles ↔ odd cycles, so every cycle is compared with its own EMG and
    bounded by the others'); frames outside any cycle get the model's bounds.
    ``split="realisation"`` bounds by an independent EMG realisation (another recording or
    noise draw of the same trial) given as ``other``. This removes the circularity of the
    EMG's *noise*; the systematic shape of the EMG still enters the bounds, so this design is
    not free of circularity where that shape differs from what static optimization would pick.

Only the bounds differ; the solve, the history plug-in and the comparison are the same in
every design, so differences between designs are the designs'.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from histact.emg_bounds import EmgBounds
from histact.errors import HistactError
from histact.evaluation.windows import DEFAULT_WINDOW_SETTINGS, TrialWindows, WindowSettings
from histact.muscle_table import MuscleTable
from histact.stages.compare import DEFAULT_DESIGN, DESIGNS, SPLIT_SOURCES, CompareSettings

PathLike = str | os.PathLike[str]

PAPER_WARNING = (
    "design 'paper' is circular: each compared activation was bounded by the EMG it is compared "
    "with, so whether A_mod beats A is decided by the sign of the correction (see "
    "sign_agreement), not found"
)
SPLIT_NOTE = (
    "design 'split' removes the fitting of the EMG's noise, not of its systematic shape, which "
    "still enters the bounds"
)


@dataclass(frozen=True)
class DesignSettings:
    """How a trial is compared: the evaluation's view of the compare stage's Settings
    (:class:`histact.stages.compare.CompareSettings`, whose defaults these are).

    ``design`` (:data:`DESIGNS`); ``window``: ``movement`` (onset to end from the kinematics)
    or ``trial``; ``delay_bounds_s``: the EMG-to-activation delay search range;
    ``split``: ``cycles`` or ``realisation`` (design ``split`` only); ``windows``: the
    detection thresholds."""

    design: str = DEFAULT_DESIGN
    window: str = CompareSettings.window
    delay_bounds_s: tuple[float, float] = CompareSettings.delay_bounds_s
    split: str = CompareSettings.split
    windows: WindowSettings = DEFAULT_WINDOW_SETTINGS

    def check(self, source=None) -> None:
        if self.design not in DESIGNS:
            raise HistactError(
                source, f"design must be one of {', '.join(DESIGNS)}, not {self.design!r}"
            )
        if self.window not in ("movement", "trial"):
            raise HistactError(source, f"window must be movement or trial, not {self.window!r}")
        if self.split not in SPLIT_SOURCES:
            raise HistactError(
                source, f"split must be one of {', '.join(SPLIT_SOURCES)}, not {self.split!r}"
            )
        low, high = self.delay_bounds_s
        if not 0.0 <= low <= high <= 1.0:
            raise HistactError(
                source, f"delay bounds must be 0 <= low <= high <= 1 s, not {low}, {high}"
            )

    def record(self) -> dict[str, Any]:
        return _plain(dataclasses.asdict(self))


DEFAULT_DESIGN_SETTINGS = DesignSettings()


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


@dataclass(frozen=True, eq=False)
class DesignBounds:
    """The solves of one design: ``solves[s]`` is an :class:`EmgBounds` over the same
    ``muscles`` for every solve (a released muscle has the model's bounds in its columns);
    ``solve_of[j]`` is the solve whose A is compared for ``compared[j]``."""

    design: str
    compared: tuple[str, ...]
    solves: tuple[EmgBounds, ...]
    solve_of: tuple[int, ...]
    notes: tuple[str, ...] = ()

    def compared_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Frames × compared: the bounds each compared muscle had in the solve it comes from
        (NaN for a compared muscle no EMG maps, which has the model's, unknown here)."""
        frames = self.solves[0].lower.shape[0]
        lower = np.full((frames, len(self.compared)), np.nan)
        upper = np.full_like(lower, np.nan)
        for j, (muscle, s) in enumerate(zip(self.compared, self.solve_of, strict=True)):
            solve = self.solves[s]
            if muscle in solve.muscles:
                i = solve.muscles.index(muscle)
                lower[:, j], upper[:, j] = solve.lower[:, i], solve.upper[:, i]
        return lower, upper


def _released(bounds: EmgBounds, model_lower, model_upper, release) -> EmgBounds:
    """``bounds`` with the columns in ``release`` (bool per muscle, or frames × muscles) set to
    the model's bounds."""
    release = np.broadcast_to(np.asarray(release, dtype=bool), bounds.lower.shape)
    lo = np.broadcast_to(np.asarray(model_lower, dtype=float), bounds.lower.shape)
    hi = np.broadcast_to(np.asarray(model_upper, dtype=float), bounds.upper.shape)
    return dataclasses.replace(
        bounds,
        lower=np.where(release, lo, bounds.lower),
        upper=np.where(release, hi, bounds.upper),
    )


def phase_averaged_split(emg, windows: TrialWindows) -> tuple[np.ndarray, np.ndarray]:
    """EMG for the ``split="cycles"`` design (frames × muscles) and the frames it covers.

    Each cycle of one half (even- or odd-numbered cycles) gets the mean, over the cycles of the
    other half, of their EMG resampled to its own duration by normalised phase (0 at onset,
    1 at end, linear interpolation). Frames outside every cycle are not covered."""
    emg = np.asarray(emg, dtype=float)
    cycles = windows.cycles
    if len(cycles) < 2:
        raise HistactError(
            None,
            f"design 'split' by cycles needs two or more cycles; the kinematics show "
            f"{len(cycles)} (give an independent EMG realisation instead: split = realisation)",
        )
    out = np.zeros_like(emg)
    covered = np.zeros(emg.shape[0], dtype=bool)
    for k, (first, last) in enumerate(cycles):
        others = [c for i, c in enumerate(cycles) if i % 2 != k % 2]
        phase = np.linspace(0.0, 1.0, last - first + 1)
        total = np.zeros((phase.size, emg.shape[1]))
        for a, b in others:
            source_phase = np.linspace(0.0, 1.0, b - a + 1)
            for m in range(emg.shape[1]):
                total[:, m] += np.interp(phase, source_phase, emg[a : b + 1, m])
        out[first : last + 1] = total / len(others)
        covered[first : last + 1] = True
    return out, covered


def design_bounds(
    design: str,
    bounds: EmgBounds,
    compared: Sequence[str],
    model_lower,
    model_upper,
    *,
    windows: TrialWindows | None = None,
    split: str = "cycles",
    other: EmgBounds | None = None,
) -> DesignBounds:
    """The solves of ``design`` (module docstring) from the trial's EMG ``bounds``.

    ``compared``: model muscles compared; ``model_lower``/``model_upper``: each of
    ``bounds.muscles``' model bounds (``min_control``/``max_control``), what a muscle released
    from its EMG gets; ``windows``: the trial's cycles (``split="cycles"``); ``other``: an
    independent EMG realisation's bounds over the same muscles and frames
    (``split="realisation"``)."""
    compared = tuple(compared)
    muscles = bounds.muscles
    n = len(muscles)
    if design == "paper":
        return DesignBounds(design, compared, (bounds,), (0,) * len(compared), (PAPER_WARNING,))
    if design == "unbounded":
        solve = _released(bounds, model_lower, model_upper, np.ones(n, dtype=bool))
        return DesignBounds(design, compared, (solve,), (0,) * len(compared))
    if design == "leave-one-out":
        released = [m for m in compared if m in muscles]
        solves = [
            _released(bounds, model_lower, model_upper, np.array(muscles) == m) for m in released
        ]
        notes = tuple(
            f"{m} has no EMG bounds: its A comes from a solve with every EMG bound"
            for m in compared
            if m not in muscles
        )
        if notes:
            solves.append(bounds)
        solve_of = tuple(released.index(m) if m in released else len(solves) - 1 for m in compared)
        return DesignBounds(design, compared, tuple(solves), solve_of, notes)
    if design == "split":
        if split == "realisation":
            if other is None:
                raise HistactError(
                    None, "design 'split' by realisation needs an independent EMG realisation"
                )
            if other.muscles != muscles or other.lower.shape != bounds.lower.shape:
                raise HistactError(
                    None, "the independent EMG realisation maps other muscles or frames"
                )
            solve = other
        elif split == "cycles":
            if windows is None:
                raise HistactError(None, "design 'split' by cycles needs the trial's windows")
            emg, covered = phase_averaged_split(bounds.emg, windows)
            band = bounds.band
            split_bounds = dataclasses.replace(
                bounds,
                emg=emg,
                lower=np.clip(emg - band, 0.0, 1.0),
                upper=np.clip(emg + band, 0.0, 1.0),
            )
            solve = _released(split_bounds, model_lower, model_upper, ~covered[:, None])
        else:
            raise HistactError(None, f"split must be one of {', '.join(SPLIT_SOURCES)}")
        return DesignBounds(
            design, compared, (solve,), (0,) * len(compared), (SPLIT_NOTE, f"split: {split}")
        )
    raise HistactError(None, f"design must be one of {', '.join(DESIGNS)}, not {design!r}")


@dataclass(frozen=True, eq=False)
class DesignSolution:
    """Static optimization under a design: one :class:`MuscleTable` per solve (the trial's own
    time grid), ``status`` per solve (frame counts by status), and the bounds."""

    bounds: DesignBounds
    tables: tuple[MuscleTable, ...]
    status: tuple[dict[str, int], ...]

    @property
    def design(self) -> str:
        return self.bounds.design

    def compared_activation(self) -> np.ndarray:
        """Frames × compared: each compared muscle's A from its own solve."""
        return np.column_stack(
            [
                self.tables[s].activation[:, self.tables[s].muscles.index(m)]
                for m, s in zip(self.bounds.compared, self.bounds.solve_of, strict=True)
            ]
        )


def _cut(table: MuscleTable, rows: slice, time: np.ndarray) -> MuscleTable:
    changes = {
        f.name: getattr(table, f.name)[rows]
        for f in dataclasses.fields(table)
        if f.name not in ("time", "muscles", "source")
    }
    return dataclasses.replace(table, time=time, **changes)


def solve_design(
    model,
    time,
    q,
    qdot,
    generalized_forces,
    design_bounds_: DesignBounds,
    *,
    source=None,
    **so_options,
) -> DesignSolution:
    """Static optimization for every solve of a design in one call (k × frames rows).

    ``so_options`` go to :func:`histact.algorithms.static_optimization.static_optimization`
    (reserves, cost, exponent, passive, specific_tension)."""
    from histact.algorithms.static_optimization import static_optimization

    time = np.asarray(time, dtype=float)
    frames = time.size
    solves = design_bounds_.solves
    k = len(solves)
    step = float(np.median(np.diff(time))) if frames > 1 else 1.0
    period = float(time[-1] - time[0]) + step
    stacked_time = np.concatenate([time + s * period for s in range(k)])
    stacked = dataclasses.replace(
        solves[0],
        emg=np.vstack([b.emg for b in solves]),
        lower=np.vstack([b.lower for b in solves]),
        upper=np.vstack([b.upper for b in solves]),
    )
    result = static_optimization(
        model,
        stacked_time,
        np.tile(np.asarray(q, dtype=float), (k, 1)),
        np.tile(np.asarray(qdot, dtype=float), (k, 1)),
        np.tile(np.asarray(generalized_forces, dtype=float), (k, 1)),
        emg=stacked,
        source=source,
        **so_options,
    )
    tables, status = [], []
    for s in range(k):
        rows = slice(s * frames, (s + 1) * frames)
        tables.append(_cut(result.table, rows, time))
        counts: dict[str, int] = {}
        for value in result.status[rows]:
            counts[value] = counts.get(value, 0) + 1
        status.append(counts)
    return DesignSolution(design_bounds_, tuple(tables), tuple(status))


#: The evaluation's static optimization solves, kept beside its results under a key of
#: everything they depend on (:func:`cached_solve_design`).
SOLVES_FILE = "solves.npz"
_TABLE_ARRAYS = tuple(
    f.name for f in dataclasses.fields(MuscleTable) if f.name not in ("time", "muscles", "source")
)


def solve_key(model_key: str, time, q, qdot, generalized_forces, design_bounds_: DesignBounds,
              so_options: Mapping[str, Any]) -> str:  # fmt: skip
    """A content key of :func:`solve_design`'s problem: the model (``model_key``, e.g. its
    file's hash), the motion and forces, every solve's bounds, the SO options and the histact
    version. Nothing of the history plug-in enters: a rerun with another K_hist finds it."""
    from histact import __version__

    digest = hashlib.sha256()
    head = {
        "model": model_key,
        "so": dict(so_options),
        "design": design_bounds_.design,
        "compared": list(design_bounds_.compared),
        "solve_of": list(design_bounds_.solve_of),
        "muscles": [list(b.muscles) for b in design_bounds_.solves],
        "histact": __version__,
    }
    digest.update(json.dumps(head, sort_keys=True, default=str).encode())
    arrays = [time, q, qdot, generalized_forces]
    arrays += [a for b in design_bounds_.solves for a in (b.emg, b.lower, b.upper)]
    for array in arrays:
        array = np.ascontiguousarray(array, dtype=float)
        digest.update(str(array.shape).encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def cached_solve_design(
    path: PathLike, model_key: str, model, time, q, qdot, generalized_forces,
    design_bounds_: DesignBounds, *, source=None, **so_options,
) -> tuple[DesignSolution, bool]:  # fmt: skip
    """:func:`solve_design`, read from ``path`` (a :data:`SOLVES_FILE`) when it holds the
    solves of the same problem (:func:`solve_key`), else solved and written there. Returns the
    solution and whether it was read. The static optimization is the evaluation's costly part
    and does not depend on the history plug-in's parameters."""
    from histact.io.atomic import atomic_write

    path = os.fspath(path)
    time = np.asarray(time, dtype=float)
    key = solve_key(model_key, time, q, qdot, generalized_forces, design_bounds_, so_options)
    if os.path.isfile(path):
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) == key:
                    tables, status = [], []
                    for s in range(len(design_bounds_.solves)):
                        fields = {n: np.asarray(data[f"{s}/{n}"]) for n in _TABLE_ARRAYS}
                        muscles = tuple(str(m) for m in data[f"{s}/muscles"])
                        tables.append(MuscleTable(time=time, muscles=muscles, source=source or "",
                                                  **fields))  # fmt: skip
                        status.append(json.loads(str(data[f"{s}/status"])))
                    return DesignSolution(design_bounds_, tuple(tables), tuple(status)), True
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
            pass  # unreadable, cut short or of another layout: solved again below
    solution = solve_design(model, time, q, qdot, generalized_forces, design_bounds_,
                            source=source, **so_options)  # fmt: skip
    arrays: dict[str, np.ndarray] = {"key": np.array(key)}
    for s, (table, counts) in enumerate(zip(solution.tables, solution.status, strict=True)):
        arrays[f"{s}/muscles"] = np.array(table.muscles, dtype=str)
        arrays[f"{s}/status"] = np.array(json.dumps(counts))
        arrays.update({f"{s}/{n}": getattr(table, n) for n in _TABLE_ARRAYS})
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with atomic_write(path, "wb") as handle:
        np.savez(handle, **arrays)
    return solution, False


def history_of_solves(
    solution: DesignSolution, plugin: str, params: Mapping[str, Any] | None = None
) -> list:
    """The history plug-in run on every solve's table (one :class:`HistoryResult` each)."""
    from histact.history import run_history

    return [run_history(plugin, table, dict(params or {})) for table in solution.tables]


def compared_columns(solution: DesignSolution, values: Sequence[np.ndarray]) -> np.ndarray:
    """Frames × compared: column m of ``values[solve_of[m]]`` (frames × model muscles) for
    each compared muscle."""
    return np.column_stack(
        [
            values[s][:, solution.tables[s].muscles.index(m)]
            for m, s in zip(solution.bounds.compared, solution.bounds.solve_of, strict=True)
        ]
    )
