"""The study report: one self-contained ``report.html``, its figures and CSV tables.

:func:`write_report` writes, in its directory, all or none:

- ``report.html``: the report people share. One file with nothing to fetch: figures as inline
  SVG, CSS inline (with a print style), no scripts, no external links needed to read it. It
  holds the summary, the figures, the evaluation's statistics and K fit when the study was
  evaluated (``stats.csv``, ``k_fit.csv``, ``k_curves.csv`` beside it), each trial's
  diagnostics, the per-trial RMSEs, the failed trials with their reasons, the notes, the
  synthetic subjects' truth when the study record carries it, and every parameter;
- ``results.csv``: one row per trial and compared muscle (subject, trial, movement, muscle,
  side, model_muscle, emg_channel, frames, rmse_A, rmse_Amod, delta = rmse_A − rmse_Amod);
- ``summary.csv``: per movement, muscle and side (and ``both`` sides pooled): n, mean and
  sample std (n − 1; ``nan`` for n = 1) of rmse_A, rmse_Amod and delta, and n_improved;
- ``subjects.csv``: per movement, muscle and subject, the subject's mean RMSEs over its trials
  and sides and their paired difference (what the RMSE figures plot);
- ``diagnostics.csv``: per trial, IK, ID, SO and history diagnostics from the study record;
- ``failed.csv``: the trials that failed (subject, trial, stage, error);
- ``figures/<name>.svg`` of every figure (and ``figures/<name>.png``, 300 dpi, with
  ``[report] png``):

  * ``activation_<movement>``: one example trial, per compared muscle and side, normalized
    EMG, A and A_mod over time with A_mod − A in its own panel (Kosterina et al. 2013,
    Figs. 2a and 4a);
  * ``rmse_<movement>``: RMSE(EMG − A) and RMSE(EMG − A_mod) per muscle, mean ± sd over the
    subjects, beside the paired per-subject differences (Figs. 2b and 4b);
  * ``force_<movement>``: the static-optimization force F, the history-corrected
    F⁺ = F + dF_mod and the normalized fiber length l/l_opt (Fig. 3);
  * ``conditions``: the pilot's slow/fast, unloaded/loaded squats (Fig. 5), when a subject has
    at least two of those trials;
  * ``k_curves``: RMSE(EMG − A_mod(K)) − RMSE at K = 0 over c·K, when a K fit is present;
- ``report.md``: the same content as Markdown (figures linked as PNG where there is one, else
  SVG), for quick reading;
- ``figures/figures.json``: each figure's content key (:func:`figure_key`) and its files'
  hashes; a rebuilt report links in the figures whose key and files are unchanged instead of
  drawing them again.

The figure functions take plain data (:class:`~histact.evaluation.compare.TrialSeries`,
comparison rows, :class:`TrialForces`, :class:`KCurve`); the loaders build those from a study's
files (:func:`trial_series`, :func:`trial_forces`, :func:`read_k_curves`), from the trial
records of ``study.json`` whatever the protocol (one or several cycles per trial, pilot squats).
:func:`refresh_report` rebuilds the report of a finished study from ``study.json`` and the
files, keeping the evaluation's files (``histact report DIR``; the study, ``fit-k`` and
``compare --study`` call it after their evaluation).

Everything is written into a hidden staging directory beside the target and renamed into
place at the end, so a failure leaves no half-written report. Figures use matplotlib's canvas
directly (``matplotlib.figure.Figure``), without pyplot's global state.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import functools
import hashlib
import html
import io
import json
import logging
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from histact import __version__
from histact.evaluation.compare import (
    ComparisonRow,
    SummaryRow,
    TrialSeries,
    movement_of,
    summarize,
)
from histact.io.atomic import staged_directory, write_together

PathLike = str | os.PathLike[str]
log = logging.getLogger(__name__)

HTML_FILE = "report.html"
RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.csv"
SUBJECTS_FILE = "subjects.csv"
DIAGNOSTICS_FILE = "diagnostics.csv"
FAILED_FILE = "failed.csv"
REPORT_FILE = "report.md"
FIGURES_DIR = "figures"
FAILED_COLUMNS = ("subject", "trial", "stage", "error")
SUBJECT_COLUMNS = ("movement", "muscle", "subject", "n", "rmse_A", "rmse_Amod", "delta")
#: Files of the evaluation (histact.evaluation.study_evaluation) a rebuilt report keeps.
EVALUATION_FILES = ("stats.csv", "evaluation.csv", "k_fit.csv", "k_curves.csv",
                    "k_sensitivity.csv", "evaluation.md")  # fmt: skip
K_CURVE_COLUMNS = ("movement", "muscle", "K_per_m", "rmse", "band_low", "band_high")
PNG_DPI = 300
#: zlib level of the PNGs (save_figure): 1 encodes a 300 dpi figure in 0.2-0.5 s where the
#: default 6 takes 0.5-0.9 s, the same pixels in a file ~20 % larger (599 against 494 kB).
PNG_COMPRESSION = 1
#: The pilot's squat conditions (trial movement names) and their labels, in Fig. 5's order.
CONDITIONS = {
    "squat_slow": "slow",
    "squat_fast": "fast",
    "squat_slow_loaded": "slow, loaded",
    "squat_fast_loaded": "fast, loaded",
}
CITATION = "Kosterina et al. 2013"
COLORS = {"emg": "0.55", "A": "#1f5fa8", "A_mod": "#c8481e", "diff": "#6a3d9a"}


# =============================================================================================
# Tables
# =============================================================================================


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else repr(value)
    return "" if value is None else str(value)


def _write_csv(path: Path, columns: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> None:
    with open(path, "w", encoding="utf-8", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row.get(column, "")) for column in columns])


def _read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))


def _results_columns() -> tuple[str, ...]:
    return tuple(ComparisonRow("", "", "", "", "", "", "", 0, math.nan, math.nan).as_dict().keys())


def _summary_columns() -> tuple[str, ...]:
    nan = math.nan
    return tuple(SummaryRow("", "", "", 0, nan, nan, nan, nan, nan, nan, 0).as_dict().keys())


def _float(text: Any) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return math.nan


#: The columns of ``results.csv`` read back into a :class:`ComparisonRow` beyond its first
#: ten: its design, window and diagnostics (the per-cycle RMSEs are in ``cycles.csv``).
_RESULT_TEXTS = ("design", "window")
_RESULT_NUMBERS = ("window_start_s", "window_end_s", "rmse_A_trial", "rmse_Amod_trial",
                   "sign_agreement", "on_bound", "delay_s", "rmse_A_aligned",
                   "rmse_Amod_aligned")  # fmt: skip


def read_results(path: PathLike) -> list[ComparisonRow]:
    """The comparison rows of a ``results.csv``: every column it has (one written before a
    column existed takes the row's default there)."""
    rows = []
    for r in _read_csv(Path(path)):
        extra = {k: r[k] for k in _RESULT_TEXTS if k in r}
        extra.update({k: _float(r[k]) for k in _RESULT_NUMBERS if k in r})
        rows.append(
            ComparisonRow(
                r["subject"],
                r["trial"],
                r["movement"],
                r["muscle"],
                r["side"],
                r["model_muscle"],
                r["emg_channel"],
                int(r["frames"]),
                _float(r["rmse_A"]),
                _float(r["rmse_Amod"]),
                **extra,
            )
        )
    return rows


@dataclass(frozen=True)
class SubjectMean:
    """One subject's mean RMSEs over its trials and sides of a movement and muscle."""

    movement: str
    muscle: str
    subject: str
    n: int
    rmse_A: float
    rmse_Amod: float

    @property
    def delta(self) -> float:
        return self.rmse_A - self.rmse_Amod

    def as_dict(self) -> dict[str, Any]:
        return {c: getattr(self, c) for c in SUBJECT_COLUMNS}


def subject_means(rows: Iterable[ComparisonRow]) -> list[SubjectMean]:
    """Per movement, paper muscle and subject (first-seen order), the mean of its rows."""
    groups: dict[tuple[str, str, str], list[ComparisonRow]] = {}
    for row in rows:
        groups.setdefault((row.movement, row.paper, row.subject), []).append(row)
    return [
        SubjectMean(
            movement,
            muscle,
            subject,
            len(members),
            float(np.mean([r.rmse_A for r in members])),
            float(np.mean([r.rmse_Amod for r in members])),
        )
        for (movement, muscle, subject), members in groups.items()
    ]


DIAGNOSTIC_COLUMNS = (
    "subject",
    "trial",
    "movement",
    "status",
    "frames",
    "ik_marker_error_rms_max_mm",
    "id_residual_force_peak_N",
    "id_residual_moment_peak_Nm",
    "id_residual_force_peak_pct_BW",
    "id_residual_moment_peak_pct_BWh",
    "so_flagged_frames",
    "so_largest_reserve",
    "history_clip_fraction_max",
    "seconds",
)


def _percent(fraction: Any) -> Any:
    return "" if fraction is None else round(100 * float(fraction), 2)


def diagnostics(trials: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per trial record (``study.json``'s ``trials``) of what its stages reported."""
    rows = []
    for t in trials:
        residuals = t.get("id_residuals") or {}

        def peak(value):  # {"peak": .., "rms": ..} or a number
            return abs(_float(value.get("peak") if isinstance(value, Mapping) else value))

        forces = [peak(v) for k, v in residuals.items() if "force" in k]
        checks = t.get("checks") or {}
        moments = [peak(v) for k, v in residuals.items() if "moment" in k]
        reserves = t.get("so_largest_reserves_on_muscle_coordinates") or {}
        largest = next(iter(reserves.items()), None)
        clip = [_float(v) for v in (t.get("history_clip_fraction") or {}).values()]
        ik = t.get("ik_marker_error_rms_max_m")
        rows.append(
            {
                "subject": t.get("subject", ""),
                "trial": t.get("trial", ""),
                "movement": t.get("movement") or movement_of(str(t.get("trial", ""))),
                "status": t.get("status", ""),
                "frames": t.get("frames", ""),
                "ik_marker_error_rms_max_mm": "" if ik is None else round(1000 * float(ik), 3),
                "id_residual_force_peak_N": round(max(forces), 3) if forces else "",
                "id_residual_moment_peak_Nm": round(max(moments), 3) if moments else "",
                # against body weight (× height): histact.session's checks, where recorded
                "id_residual_force_peak_pct_BW": _percent(checks.get("residual_force_peak_bw")),
                "id_residual_moment_peak_pct_BWh": _percent(checks.get("residual_moment_peak_bwh")),
                "so_flagged_frames": t.get("so_flagged_frames", ""),
                "so_largest_reserve": f"{largest[0]} {float(largest[1]):.2f}" if largest else "",
                "history_clip_fraction_max": round(max(clip), 4) if clip else "",
                "seconds": round(sum((t.get("timings_s") or {}).values()), 2),
            }
        )
    return rows


# =============================================================================================
# Data for the figures, from a study's files
# =============================================================================================


@dataclass(frozen=True)
class TrialForces:
    """Per muscle of one trial: F (static optimization), dF_mod (history) and l/l_opt."""

    subject: str
    trial: str
    time: np.ndarray
    labels: tuple[str, ...]  # paper label with side (MedGas_r), or the model muscle
    muscles: tuple[str, ...]
    force: np.ndarray  # frames × muscles, N
    dforce: np.ndarray  # frames × muscles, N
    fiber_length_norm: np.ndarray  # frames × muscles, l / l_opt


@dataclass(frozen=True)
class KCurve:
    """RMSE(EMG − A_mod(K)) of one group over the c·K grid (1/m), with its bootstrap band of
    RMSE(K) − RMSE(0) (NaN where none)."""

    movement: str
    muscle: str
    k: np.ndarray
    rmse: np.ndarray
    band_low: np.ndarray
    band_high: np.ndarray


def _config_path(config: Mapping[str, Any], value: str) -> str | None:
    """A path of the study config as the study resolved it (relative to the config file)."""
    if not value or value == "default":
        return None
    base = Path(config.get("config_file") or ".").parent
    return str(value if Path(value).is_absolute() else base / value)


def trial_series(record: Mapping[str, Any], config: Mapping[str, Any]) -> TrialSeries:
    """EMG, A and A_mod of a trial's compared muscles, from its files (``emg.sto``, ``so/``,
    ``history/``), compared as the study did (the config's ``compare`` and muscle map)."""
    from histact.stages import compare

    outputs = Path(record["outputs"])
    settings = compare.CompareSettings.from_mapping(config.get("compare") or {})
    if record.get("compared_sides"):  # a session's trial: its own sides (histact.session)
        settings = dataclasses.replace(settings, sides=tuple(record["compared_sides"]))
    return compare.run(
        compare.CompareInputs(
            emg=outputs / "emg.sto",
            activation=outputs / "so",
            activation_mod=outputs / "history",
            movement=str(record.get("movement") or ""),
            muscles=tuple(record.get("compared_muscles") or ()),
            subject=str(record.get("subject", "")),
            trial=str(record.get("trial", "")),
            muscle_map=_config_path(config, (config.get("model") or {}).get("muscle_map", "")),
        ),
        settings,
    ).series


#: The tables of :func:`trial_forces` (:func:`force_tables`).
FORCE_TABLES = ("force", "dF_mod", "muscle_states")


def _optimal_fiber_lengths(path: PathLike) -> dict[str, float]:
    """{muscle: optimal fiber length (m)} of the model file ``path``, read once per file
    version (its size and modification time): a report's force figures share a subject's
    model."""
    stat = os.stat(path)
    return _read_optimal_fiber_lengths(os.fspath(path), stat.st_size, stat.st_mtime_ns)


@functools.lru_cache(maxsize=16)
def _read_optimal_fiber_lengths(path: str, size: int, mtime_ns: int) -> dict[str, float]:
    from histact.model.osim import load_model

    return {m.name: m.optimal_fiber_length for m in load_model(path).muscles}


def force_tables(table, solution, muscles: Sequence[str]) -> dict[str, Any]:
    """What :func:`trial_forces` reads of a trial's files, from its static optimization's
    :class:`~histact.muscle_table.MuscleTable` and the history plug-in's result in memory (the
    same numbers: the files hold every double exactly), for ``muscles`` only."""
    from histact.tables import TimeSeriesTable

    muscles = tuple(muscles)
    own = [table.muscles.index(m) for m in muscles]
    corrected = [solution.muscles.index(m) for m in muscles]
    return {
        "force": TimeSeriesTable(table.time, muscles, table.force[:, own]),
        "dF_mod": TimeSeriesTable(solution.time, muscles, solution.dF_mod[:, corrected]),
        "muscle_states": TimeSeriesTable(
            table.time, tuple(f"{m}:fiber_length" for m in muscles), table.fiber_length[:, own]
        ),
    }


def trial_forces(
    record: Mapping[str, Any],
    muscles: Sequence[str],
    labels: Sequence[str] | None = None,
    tables: Mapping[str, Any] | None = None,
) -> TrialForces:
    """F (``so/force.sto``), dF_mod (``history/dF_mod.sto``) and the fiber length
    (``so/muscle_states.sto``) normalized by the optimal fiber length of the model the static
    optimization ran on (its path in ``so/so_report.json``). ``tables``: those three tables
    already in memory (:func:`force_tables`), not read again."""
    from histact.io.sto import read_sto

    outputs = Path(record["outputs"])
    if tables is not None and all(tables.get(n) is not None for n in FORCE_TABLES):
        force, dforce, states = (tables[n] for n in FORCE_TABLES)
    else:
        force, dforce = (
            read_sto(outputs / "so" / "force.sto"),
            read_sto(outputs / "history" / "dF_mod.sto"),
        )
        states = read_sto(outputs / "so" / "muscle_states.sto")
    so_record = json.loads((outputs / "so" / "so_report.json").read_text(encoding="utf-8"))
    optimal = _optimal_fiber_lengths(so_record["inputs"]["model"]["path"])

    def columns(table, names):
        return table.data[:, [table.labels.index(n) for n in names]]

    lengths = columns(states, [f"{m}:fiber_length" for m in muscles])
    return TrialForces(
        subject=str(record.get("subject", "")),
        trial=str(record.get("trial", "")),
        time=force.time,
        labels=tuple(labels or muscles),
        muscles=tuple(muscles),
        force=columns(force, muscles),
        dforce=np.column_stack(
            [np.interp(force.time, dforce.time, c) for c in columns(dforce, muscles).T]
        ),
        fiber_length_norm=lengths / np.array([optimal[m] for m in muscles]),
    )


def write_k_curves_csv(path: PathLike, fits: Iterable[Any]) -> None:
    """``k_curves.csv`` from K fits (objects with movement, muscle, grid, rmse and rmse_band,
    as :class:`histact.evaluation.k_fit.KFit`): one row per group and grid point."""
    rows = []
    for fit in fits:
        band = np.asarray(getattr(fit, "rmse_band", np.full((2, len(fit.grid)), np.nan)))
        for j, k in enumerate(np.asarray(fit.grid, dtype=float)):
            rows.append(
                {
                    "movement": fit.movement,
                    "muscle": fit.muscle,
                    "K_per_m": float(k),
                    "rmse": float(fit.rmse[j]),
                    "band_low": float(band[0, j]),
                    "band_high": float(band[1, j]),
                }
            )
    from histact.io.atomic import write_together

    write_together({Path(path): lambda p: _write_csv(p, K_CURVE_COLUMNS, rows)})


def read_k_curves(path: PathLike) -> list[KCurve]:
    """The curves of a ``k_curves.csv`` (:func:`write_k_curves_csv`)."""
    groups: dict[tuple[str, str], list[dict[str, str]]] = {}
    for row in _read_csv(Path(path)):
        groups.setdefault((row["movement"], row["muscle"]), []).append(row)
    curves = []
    for (movement, muscle), rows in groups.items():
        values = {c: np.array([_float(r[c]) for r in rows]) for c in K_CURVE_COLUMNS[2:]}
        curves.append(
            KCurve(
                movement,
                muscle,
                values["K_per_m"],
                values["rmse"],
                values["band_low"],
                values["band_high"],
            )
        )
    return curves


# =============================================================================================
# Figures
# =============================================================================================


@contextlib.contextmanager
def _style():
    import matplotlib

    with matplotlib.rc_context(
        {
            "svg.fonttype": "none",  # text stays text: searchable, and small
            "font.size": 8,
            "axes.titlesize": 8,
            "axes.labelsize": 8,
            "legend.fontsize": 7,
            "xtick.labelsize": 7,
            "ytick.labelsize": 7,
            "axes.spines.top": False,
            "axes.spines.right": False,
            # the figures choose their layout (_figure); a matplotlibrc's default must not
            # put one back when save_figure removes it for the PNG
            "figure.autolayout": False,
            "figure.constrained_layout.use": False,
        }
    ):
        yield


def _figure(width: float, height: float):
    """A figure of ``width`` × ``height`` inches, for axes placed on a :class:`_Grid`."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout=None)


#: The report's figure margins (inches) around a :class:`_Grid`: y tick labels (7 pt, up to six
#: characters) and the y label on the left, the x tick labels and x label below, the suptitle
#: and the first row's titles above.
MARGINS = {"left": 0.62, "right": 0.15, "top": 0.46, "bottom": 0.44}
#: Gaps (inches) between a grid's rows: under a panel whose x tick labels are hidden, for the
#: next panel's title (``TITLE_GAP``) or for no title, only an axis offset text such as
#: ``1e-3`` (``PANEL_GAP``); under x tick labels, for the next title (``LABELLED_GAP``). And
#: between columns: for the next column's y tick labels and label (``COLUMN_GAP``), or for
#: none (``SHARED_COLUMN_GAP``: y shared, inner tick labels hidden).
TITLE_GAP, PANEL_GAP, LABELLED_GAP = 0.34, 0.2, 0.5
COLUMN_GAP, SHARED_COLUMN_GAP = 0.8, 0.2
#: Space (inches) kept between two texts, or a text and other axes, where a grid is widened.
_LAYOUT_PAD = 0.08


class _Grid:
    """Axes on a grid of fixed distances (inches), the report's layout: drawing measures no
    text to place them (matplotlib's constrained layout, which does, took about half of a
    figure's drawing time). :func:`save_figure` checks the drawing: where a text leaves the
    figure or runs into other axes or another axes' text (a long label, wide tick labels),
    the margin or gap it needs is widened by as much and the figure drawn again.

    ``ratios``: the rows' height ratios; ``row_gaps``: the gaps between rows; ``columns``:
    the number of columns, ``column_gap`` between them; ``margins``: :data:`MARGINS` and
    any changed."""

    def __init__(self, figure, ratios, row_gaps, columns: int, column_gap: float, **margins):
        self.figure = figure
        self.ratios = [float(r) for r in ratios]
        self.row_gaps = [float(g) for g in row_gaps]
        if len(self.row_gaps) != len(self.ratios) - 1:
            raise ValueError("a grid needs one gap between each two rows")
        self.columns, self.column_gap = int(columns), float(column_gap)
        self.margins = {**MARGINS, **{k: float(v) for k, v in margins.items()}}
        self.cells: dict[Any, tuple[int, int]] = {}  # axes: (row, column)
        figure._histact_grid = self  # save_figure's check

    def rect(self, row: int, column: int) -> list[float]:
        """[left, bottom, width, height] of a cell, in figure fractions."""
        width, height = self.figure.get_size_inches()
        m = self.margins
        free_width = width - m["left"] - m["right"] - self.column_gap * (self.columns - 1)
        free_height = height - m["top"] - m["bottom"] - sum(self.row_gaps)
        cell_width = max(free_width, 0.1) / self.columns
        heights = [max(free_height, 0.1) * r / sum(self.ratios) for r in self.ratios]
        top = height - m["top"] - sum(heights[:row]) - sum(self.row_gaps[:row])
        left = m["left"] + column * (cell_width + self.column_gap)
        return [left / width, (top - heights[row]) / height, cell_width / width,
                heights[row] / height]  # fmt: skip

    def add(self, row: int, column: int, **options):
        """Axes in a cell (``options``: :meth:`matplotlib.figure.Figure.add_axes`'s, e.g.
        sharex)."""
        axes = self.figure.add_axes(self.rect(row, column), **options)
        self.cells[axes] = (row, column)
        return axes

    def place(self) -> None:
        for axes, (row, column) in self.cells.items():
            axes.set_position(self.rect(row, column))

    def widen(self, renderer) -> bool:
        """After a draw with ``renderer``: widen what a text needs more of (see the class
        docstring); whether anything changed."""
        texts = _grid_texts(self.figure)
        if not texts:
            return False
        scale = self.figure.dpi  # display units per inch in this draw
        pad = _LAYOUT_PAD * scale
        boxes = np.array([t.get_window_extent(renderer).extents for t, _ in texts])
        owners = [owner for _, owner in texts]
        gaps, column = [0.0] * len(self.row_gaps), 0.0
        width, height = self.figure.bbox.width, self.figure.bbox.height
        beyond = {  # how far the texts reach past each edge of the figure
            "left": float(np.max(-boxes[:, 0])),
            "bottom": float(np.max(-boxes[:, 1])),
            "right": float(np.max(boxes[:, 2] - width)),
            "top": float(np.max(boxes[:, 3] - height)),
        }
        need = {side: amount + pad / 2 if amount > 0 else 0.0 for side, amount in beyond.items()}
        # Overlaps of each text with the other axes' areas and the other axes' texts (the
        # axes as boxes after the texts, each its own owner): boxes × boxes, at once.
        cells = list(self.cells)
        every = np.vstack([boxes, [axes.bbox.extents for axes in cells]]) if cells else boxes
        owner_of = [id(o) for o in owners] + [id(a) for a in cells]
        same = np.equal.outer(owner_of, owner_of)
        across = np.minimum.outer(every[:, 2], every[:, 2]) - np.maximum.outer(
            every[:, 0], every[:, 0]
        )
        up = np.minimum.outer(every[:, 3], every[:, 3]) - np.maximum.outer(every[:, 1], every[:, 1])
        hits = np.triu((across > 0) & (up > 0) & ~same, k=1)  # each pair once
        hits[len(texts) :, :] = False  # axes against axes: not a text's
        everyone = [*owners, *cells]
        for i, j in zip(*np.nonzero(hits), strict=True):
            mine, theirs = self.cells.get(everyone[i]), self.cells.get(everyone[j])
            if mine is None or theirs is None:  # the suptitle: room above the grid
                need["top"] = max(need["top"], up[i, j] + pad)
            elif mine[0] != theirs[0]:  # rows apart: the gap above the lower one
                lower = max(mine[0], theirs[0])
                gaps[lower - 1] = max(gaps[lower - 1], up[i, j] + pad)
            else:  # a wider gap moves the next column by 1/columns of it (its cells narrow)
                column = max(column, (across[i, j] + pad) * self.columns)
        changed = False
        for side, amount in need.items():
            if amount > 0:
                self.margins[side] += amount / scale
                changed = True
        for k, amount in enumerate(gaps):
            if amount > 0:
                self.row_gaps[k] += amount / scale
                changed = True
        if column > 0:
            self.column_gap += column / scale
            changed = True
        if changed:
            self.place()
        return changed


def _grid_texts(figure) -> list[tuple[Any, Any]]:
    """The texts a figure drew that can need room, each with its axes (None: the figure's
    own): each axis's tick labels as drawn (:func:`_ticks_computed_once`), its label and
    offset text, each axes' titles, and the figure's texts (its suptitle). Not legends: they
    lie inside their axes."""
    found = []

    def keep(text, owner) -> None:
        if text.get_visible() and text.get_text():
            found.append((text, owner))

    for axes in figure.axes:
        if not axes.get_visible():
            continue
        for axis in (axes.xaxis, axes.yaxis):
            if not axis.get_visible():
                continue
            for tick in axis._update_ticks():
                if tick.get_visible():
                    keep(tick.label1, axes)
                    keep(tick.label2, axes)
            keep(axis.label, axes)
            keep(axis.offsetText, axes)
        for title in (axes.title, axes._left_title, axes._right_title):
            keep(title, axes)
    for text in (*figure.texts, getattr(figure, "_suptitle", None)):
        if text is not None and all(text is not t for t, _ in found):
            keep(text, None)
    return found


@dataclass(frozen=True)
class Figure:
    """A figure of the report: its name (file stem), caption and inline SVG."""

    name: str
    caption: str
    svg: str
    png: bool = False  # a PNG file beside the SVG (``[report] png``)

    @property
    def suffixes(self) -> tuple[str, ...]:
        return _suffixes(self.png)


def _suffixes(png: bool) -> tuple[str, ...]:
    """The files of a figure: its SVG, and its PNG when ``png``."""
    return ("svg", "png") if png else ("svg",)


def save_figure(figure, directory: Path, name: str, caption: str, png: bool = True) -> Figure:
    """``directory/name.svg`` and, with ``png``, ``name.png`` (300 dpi); the SVG text for
    inlining (its ids made unique to the figure, so several can live in one page).

    A figure on a :class:`_Grid` (the report's) is checked after the SVG's draw, with that
    draw's text metrics, and widened and drawn again where a text needs room (at most
    :data:`_WIDEN_PASSES` times). The PNG is then drawn with no layout engine at all: with
    matplotlib's placeholder engine (``set_layout_engine("none")``) ``savefig`` first draws
    the whole figure once more without rendering, for nothing (about 0.4 s of a figure's 3 s); the
    pixels are the same (tests/test_report.py). The PNG is compressed at zlib level
    :data:`PNG_COMPRESSION` (lossless: the same pixels as level 6, the default, in a file
    about a fifth larger, encoded in half the time). Each axis's ticks are computed once per
    state (:func:`_ticks_computed_once`)."""
    import matplotlib

    with _ticks_computed_once(figure):  # for both files: the PNG's ticks are the SVG's
        with matplotlib.rc_context({"svg.hashsalt": name, "svg.fonttype": "none"}):
            for attempt in range(_WIDEN_PASSES + 1):
                buffer, outcome = io.StringIO(), {"changed": False}
                check = attempt < _WIDEN_PASSES
                with _laid_out_in_draw(figure), _widened_in_draw(figure, outcome, check):
                    figure.savefig(buffer, format="svg", metadata={"Date": None})
                if not outcome["changed"]:
                    break
        svg = buffer.getvalue()
        (directory / f"{name}.svg").write_text(svg, encoding="utf-8")
        if png:
            figure.set_layout_engine(None)  # the layout drawn for the SVG, not computed again
            _save_png(figure, directory / f"{name}.png")
    return inline_figure(svg, name, caption, png)


def _save_png(figure, path: Path) -> None:
    """``figure`` as a :data:`PNG_DPI` PNG: matplotlib's Agg pixels, stored as RGB where every
    pixel is opaque (the report's figures: an opaque background), else as RGBA. The same
    pixels as ``savefig(format="png")`` (tests/test_report.py), whose RGBA file carries an
    alpha channel of 255 everywhere: a quarter less to pack (about 0.13 s of a figure)."""
    from PIL import Image, PngImagePlugin

    raw = io.BytesIO()
    figure.savefig(raw, format="rgba", dpi=PNG_DPI)  # the drawing of format="png"
    width, height = (int(v * PNG_DPI) for v in figure.get_size_inches())
    data = raw.getbuffer()
    if len(data) != 4 * width * height:  # not the size expected: matplotlib's own PNG
        figure.savefig(path, format="png", dpi=PNG_DPI, metadata={"Software": None},
                       pil_kwargs={"compress_level": PNG_COMPRESSION})  # fmt: skip
        return
    image = Image.frombuffer("RGBA", (width, height), data, "raw", "RGBA", 0, 1)
    if image.getextrema()[3][0] == 255:
        image = image.convert("RGB")
    image.save(path, format="png", dpi=(PNG_DPI, PNG_DPI), compress_level=PNG_COMPRESSION,
               pnginfo=PngImagePlugin.PngInfo())  # fmt: skip


@contextlib.contextmanager
def _ticks_computed_once(figure):
    """While saving ``figure``, each axis's ticks computed once per state of the axis (its
    view interval and its axes' place in inches), not again on every call, nor again for the
    PNG after the SVG (the same figure at another dpi: the locators count ticks by the axis's
    length in points, and which ticks lie in the view does not depend on the scale).

    Matplotlib recomputes an axis's ticks (locator, formatter, tick artists) each time its
    extent is asked for: by the constrained layout's passes, by every spine's extent and by
    the axis label's placement, besides the draw; in the report's figures that was 10 calls
    for every one that draws. With the same view interval and place the locator and formatter
    give the same ticks, so the first call's ticks are returned again (the same bytes in the
    SVG and the same pixels in the PNG: tests/test_report.py). The memo lives on the figure's
    own axis objects for the one save (nothing shared between figures or threads)."""
    patched = []
    for axes in figure.axes:
        for axis in axes._axis_map.values():
            update = type(axis)._update_ticks.__get__(axis)
            memo: dict = {}

            def update_once(axis=axis, update=update, memo=memo):
                dpi = axis.get_figure(root=True).dpi
                key = (
                    tuple(axis.get_view_interval()),
                    tuple(round(b / dpi, 9) for b in axis.axes.bbox.bounds),  # inches
                )
                if key not in memo:
                    memo.clear()  # only the latest state is asked for again
                    memo[key] = update()
                return memo[key]

            axis._update_ticks = update_once
            patched.append(axis)
    try:
        yield
    finally:
        for axis in patched:
            axis.__dict__.pop("_update_ticks", None)


#: How many times a :class:`_Grid` figure is widened and drawn again at most (then drawn as
#: it is).
_WIDEN_PASSES = 4


@contextlib.contextmanager
def _widened_in_draw(figure, outcome: dict[str, bool], check: bool = True):
    """After ``figure``'s next draw, its :class:`_Grid` (if it has one and ``check``) widened
    where a text needs room (:meth:`_Grid.widen`, with the draw's renderer: its text
    metrics); ``outcome["changed"]``: whether it was, and the figure must be drawn again."""
    grid = getattr(figure, "_histact_grid", None)
    if grid is None or not check:
        yield
        return
    draw = figure.draw

    def draw_checked(renderer):
        draw(renderer)
        outcome["changed"] = grid.widen(renderer)

    figure.draw = draw_checked
    try:
        yield
    finally:
        figure.__dict__.pop("draw", None)


@contextlib.contextmanager
def _laid_out_in_draw(figure):
    """``figure``'s layout computed at the start of its next draw, as ``Figure.draw`` does,
    with no layout engine set meanwhile: ``savefig`` then draws the figure once, not first a
    whole draw without rendering for the layout and then the real one (the layout engine
    measures text with a renderer of the file's own kind either way: the same bytes,
    tests/test_report.py; about a sixth of a figure's drawing time)."""
    engine = figure.get_layout_engine()
    if engine is None:
        yield
        return
    figure.set_layout_engine(None)
    draw = figure.draw

    def draw_laid_out(renderer):
        del figure.draw  # once: the class's draw again
        if figure.axes:
            with contextlib.suppress(ValueError):  # as Figure.draw (a window resized)
                engine.execute(figure)
        draw(renderer)

    figure.draw = draw_laid_out
    try:
        yield
    finally:
        figure.__dict__.pop("draw", None)


def inline_figure(svg: str, name: str, caption: str, png: bool = False) -> Figure:
    """The report's :class:`Figure` of an SVG file's text ``svg`` (its ids made unique to the
    figure ``name``, its size a maximum width, ``caption`` its accessible label; ``png``:
    whether a PNG file of it is beside the SVG)."""
    inline = svg[svg.index("<svg") :]
    inline = re.sub(r'\bid="([^"]+)"', lambda m: f'id="{name}-{m.group(1)}"', inline)
    inline = re.sub(r"url\(#([^)]+)\)", lambda m: f"url(#{name}-{m.group(1)})", inline)
    inline = re.sub(
        r'xlink:href="#([^"]+)"', lambda m: f'xlink:href="#{name}-{m.group(1)}"', inline
    )
    size = re.search(r'<svg[^>]*?\swidth="([^"]*)"\s+height="[^"]*"', inline)
    inline = re.sub(r'(<svg[^>]*?)\swidth="[^"]*"\s+height="[^"]*"', r"\1", inline, count=1)
    if size:  # as wide as drawn, narrower on a narrow page
        inline = inline.replace("<svg ", f'<svg style="max-width: {size.group(1)}" ', 1)
    inline = inline.replace("<svg ", f'<svg role="img" aria-label="{html.escape(caption)}" ', 1)
    return Figure(name, caption, inline, png)


def activation_figure(series: TrialSeries, movement: str):
    """Kosterina et al. 2013, Figs. 2a/4a: per compared muscle (rows) and side (columns),
    normalized EMG, A and A_mod over time, and below each, A_mod − A (its own scale, so that a
    change of 1e-3 is visible)."""
    papers = list(dict.fromkeys(pair.paper for pair in series.pairs))
    sides = list(dict.fromkeys(pair.side for pair in series.pairs))
    figure = _figure(3.6 * len(sides) + 0.4, 2.5 * len(papers) + 0.5)
    grid = _Grid(figure, [2.2, 1] * len(papers), _panel_gaps(len(papers)), len(sides), COLUMN_GAP)
    first = None
    for j, pair in enumerate(series.pairs):
        row, column = papers.index(pair.paper), sides.index(pair.side)
        top = grid.add(2 * row, column, sharex=first)
        first = first or top
        bottom = grid.add(2 * row + 1, column, sharex=first)
        a, a_mod = series.activation[:, j], series.activation_mod[:, j]
        top.fill_between(
            series.time,
            series.emg[:, j],
            color=COLORS["emg"],
            alpha=0.35,
            linewidth=0,
            label="EMG (normalized)",
        )
        top.plot(series.time, a, color=COLORS["A"], linewidth=1.6, label="A (static optimization)")
        top.plot(
            series.time,
            a_mod,
            color=COLORS["A_mod"],
            linewidth=1.0,
            linestyle=(0, (4, 2)),
            label="A_mod (history-corrected)",
        )
        top.set_ylim(-0.02, 1.02)
        top.set_ylabel("activation, EMG (0–1)")
        top.set_title(f"{pair.paper} {pair.side} ({pair.muscle}; EMG {pair.channel})", loc="left")
        top.tick_params(labelbottom=False)
        bottom.axhline(0.0, color="0.7", linewidth=0.6)
        bottom.plot(series.time, a_mod - a, color=COLORS["diff"], linewidth=1.0)
        bottom.set_ylabel("A_mod − A (1)")
        bottom.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        if row == len(papers) - 1:
            bottom.set_xlabel("time (s)")
        else:
            bottom.tick_params(labelbottom=False)
        if j == 0:
            top.legend(loc="upper left", frameon=False)
    figure.suptitle(f"{movement}: {series.subject} {series.trial}")
    return figure


def _panel_gaps(pairs: int) -> list[float]:
    """The row gaps of ``pairs`` pairs of panels (each a titled panel over an untitled one)."""
    gaps = []
    for pair in range(pairs):
        gaps += [TITLE_GAP, PANEL_GAP] if pair else [PANEL_GAP]
    return gaps


def rmse_figure(means: Sequence[SubjectMean], movement: str):
    """Kosterina et al. 2013, Figs. 2b/4b: per muscle, RMSE(EMG − A) and RMSE(EMG − A_mod),
    mean ± sd over the subjects (left), and each subject's paired difference RMSE(EMG − A) −
    RMSE(EMG − A_mod) with its mean (right: positive where A_mod is closer to the EMG)."""
    rows = [m for m in means if m.movement == movement]
    muscles = list(dict.fromkeys(m.muscle for m in rows))
    figure = _figure(max(7.0, 2.0 + 1.8 * len(muscles)), 3.2)
    # no x label; above, the right panel's title over its axis's offset text (1e-2)
    grid = _Grid(figure, [1.0], [], 2, COLUMN_GAP, bottom=0.3, top=0.58)
    left, right = grid.add(0, 0), grid.add(0, 1)
    x = np.arange(len(muscles), dtype=float)
    highest = 0.0
    for i, muscle in enumerate(muscles):
        group = [m for m in rows if m.muscle == muscle]
        a = np.array([m.rmse_A for m in group])
        b = np.array([m.rmse_Amod for m in group])

        def sd(v):
            return float(np.std(v, ddof=1)) if v.size > 1 else 0.0

        highest = float(np.nanmax([highest, a.mean() + sd(a), b.mean() + sd(b)]))
        left.errorbar(
            x[i] - 0.12,
            a.mean(),
            yerr=sd(a),
            fmt="^",
            color=COLORS["A"],
            capsize=3,
            markerfacecolor="white",
            label="EMG − A" if i == 0 else None,
        )
        left.errorbar(
            x[i] + 0.12,
            b.mean(),
            yerr=sd(b),
            fmt="o",
            color=COLORS["A_mod"],
            capsize=3,
            label="EMG − A_mod" if i == 0 else None,
        )
        d = a - b
        jitter = np.linspace(-0.15, 0.15, d.size) if d.size > 1 else np.zeros(1)
        right.scatter(
            x[i] + jitter, d, s=14, color="k", zorder=3, label="one subject" if i == 0 else None
        )
        right.hlines(
            d.mean(),
            x[i] - 0.25,
            x[i] + 0.25,
            color=COLORS["diff"],
            linewidth=2,
            label="mean" if i == 0 else None,
        )
    n = max((sum(1 for m in rows if m.muscle == u) for u in muscles), default=0)
    left.set_xticks(x, muscles)
    left.set_xlim(-0.6, len(muscles) - 0.4)
    left.set_ylim(0.0, 1.15 * highest if highest > 0 else None)  # every marker whole
    left.set_ylabel("RMSE (activation units, 0–1)")
    left.set_title(f"mean ± sd over {n} subject(s)", loc="left")
    left.legend(frameon=False, loc="lower right")
    right.axhline(0.0, color="0.6", linewidth=0.8)
    right.set_xticks(x, muscles)
    right.set_xlim(-0.6, len(muscles) - 0.4)
    right.set_ylabel("RMSE(EMG − A) − RMSE(EMG − A_mod) (1)")
    right.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    right.set_title("paired difference per subject", loc="left")
    right.legend(frameon=True, framealpha=0.8, loc="best")
    figure.suptitle(f"{movement}: RMSE per muscle (difference > 0: A_mod closer to the EMG)")
    return figure


def force_figure(forces: TrialForces, movement: str):
    """Kosterina et al. 2013, Fig. 3: per muscle, the static-optimization force F and the
    history-corrected F⁺ = F + dF_mod (N), and the normalized fiber length l/l_opt below."""
    n = len(forces.muscles)
    columns = min(2, n)
    rows = -(-n // columns)
    figure = _figure(3.6 * columns + 0.4, 3.0 * rows + 0.5)
    grid = _Grid(figure, [2, 1] * rows, _panel_gaps(rows), columns, COLUMN_GAP)
    first = None
    for j in range(n):
        top = grid.add(2 * (j // columns), j % columns, sharex=first)
        first = first or top
        bottom = grid.add(2 * (j // columns) + 1, j % columns, sharex=first)
        top.tick_params(labelbottom=False)  # x shared: tick labels under the last row only
        if j // columns != rows - 1:
            bottom.tick_params(labelbottom=False)
        f = forces.force[:, j]
        top.plot(forces.time, f, color=COLORS["A"], linewidth=1.6, label="F (static optimization)")
        top.plot(
            forces.time,
            f + forces.dforce[:, j],
            color=COLORS["A_mod"],
            linewidth=1.0,
            linestyle=(0, (4, 2)),
            label="F⁺ = F + dF_mod",
        )
        top.set_ylabel("muscle force (N)")
        top.set_title(f"{forces.labels[j]} ({forces.muscles[j]})", loc="left")
        bottom.plot(forces.time, forces.fiber_length_norm[:, j], color="k", linewidth=1.0)
        bottom.set_ylabel("l / l_opt (1)")
        if j // columns == rows - 1:
            bottom.set_xlabel("time (s)")
        if j == 0:
            top.legend(loc="best", frameon=True, framealpha=0.85)  # the forces fill the axes
    figure.suptitle(f"{movement}: {forces.subject} {forces.trial}, forces and fiber length")
    return figure


def conditions_figure(series: Mapping[str, TrialSeries]):
    """Kosterina et al. 2013, Fig. 5: the pilot's squat conditions (columns: slow, fast,
    unloaded, loaded), per compared muscle of the first side (rows): EMG, A and A_mod."""
    conditions = [c for c in CONDITIONS if c in series]
    first = series[conditions[0]]
    side = first.pairs[0].side
    papers = [p.paper for p in first.pairs if p.side == side]
    figure = _figure(2.6 * len(conditions) + 0.4, 2.0 * len(papers) + 0.6)
    grid = _Grid(figure, [1.0] * len(papers), [LABELLED_GAP] * (len(papers) - 1),
                 len(conditions), SHARED_COLUMN_GAP)  # fmt: skip
    axes = np.empty((len(papers), len(conditions)), dtype=object)
    for r in range(len(papers)):
        for c in range(len(conditions)):
            axes[r, c] = grid.add(r, c, sharey=axes[0, 0] if r or c else None)
            if c:  # y shared: tick labels left of the first column only
                axes[r, c].tick_params(labelleft=False)
    for c, condition in enumerate(conditions):
        s = series[condition]
        for r, paper in enumerate(papers):
            axis = axes[r, c]
            j = next(
                (k for k, p in enumerate(s.pairs) if p.paper == paper and p.side == side), None
            )
            if j is None:
                axis.set_axis_off()
                continue
            axis.fill_between(
                s.time, s.emg[:, j], color=COLORS["emg"], alpha=0.35, linewidth=0, label="EMG"
            )
            axis.plot(s.time, s.activation[:, j], color=COLORS["A"], linewidth=1.4, label="A")
            axis.plot(
                s.time,
                s.activation_mod[:, j],
                color=COLORS["A_mod"],
                linewidth=0.9,
                linestyle=(0, (4, 2)),
                label="A_mod",
            )
            axis.set_ylim(-0.02, 1.02)
            axis.set_title(f"{CONDITIONS[condition]}: {paper} {side}", loc="left")
            if c == 0:
                axis.set_ylabel("activation, EMG (0–1)")
            if r == len(papers) - 1:
                axis.set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper left", frameon=False)
    figure.suptitle(f"pilot squats: {first.subject}")
    return figure


def k_curves_figure(curves: Sequence[KCurve], truth: float | None = None):
    """RMSE(EMG − A_mod(K)) − RMSE at K = 0 over c·K per group (bootstrap band where known);
    the minimum marks K̂."""
    from matplotlib.ticker import NullLocator

    movements = list(dict.fromkeys(c.movement for c in curves))
    # drawn after the evaluation, last in a rerun that changed the history's parameters:
    # the grid (no text measured to place the axes) and plain tick labels keep it cheap
    figure = _figure(3.8 * len(movements) + 0.4, 3.0)
    # above: the suptitle, each panel's title, its axis's offset text (1e-2)
    grid = _Grid(figure, [1.0], [], len(movements), COLUMN_GAP, top=0.58)
    axes = [grid.add(0, c) for c in range(len(movements))]
    for axis, movement in zip(axes, movements, strict=True):
        for curve in (c for c in curves if c.movement == movement):
            change = curve.rmse - curve.rmse[0]
            (line,) = axis.plot(curve.k, change, linewidth=1.2, label=curve.muscle)
            if np.isfinite(curve.band_low).any():
                axis.fill_between(
                    curve.k,
                    curve.band_low,
                    curve.band_high,
                    color=line.get_color(),
                    alpha=0.15,
                    linewidth=0,
                )
            best = int(np.argmin(curve.rmse))
            axis.plot(curve.k[best], change[best], "o", color=line.get_color(), markersize=4)
        if truth is not None:
            axis.axvline(truth, color="k", linewidth=0.8, linestyle="--", label=f"truth {truth:g}")
        axis.axhline(0.0, color="0.7", linewidth=0.6)
        axis.set_xscale("symlog", linthresh=0.1)
        k_max = max(float(np.max(c.k)) for c in curves if c.movement == movement)
        axis.set_xlim(0.0, k_max)
        # ticks at 0 and the decades, as plain text (symlog's own are mathtext, with minor
        # ticks between: most of this figure's drawing time)
        top = int(np.floor(np.log10(k_max))) if k_max >= 0.1 else -2  # symlog's linthresh
        decades = [0.0, *(10.0**p for p in range(-1, top + 1))]
        axis.set_xticks(decades, [f"{d:g}" for d in decades])
        axis.xaxis.set_minor_locator(NullLocator())
        axis.set_xlabel("c·K_hist (1/m)")
        axis.set_ylabel("RMSE(K) − RMSE(0) (1)")
        axis.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
        axis.set_title(movement, loc="left")
        axis.legend(frameon=False)
    figure.suptitle("RMSE of EMG − A_mod(K) over K (only c·K is identifiable)")
    return figure


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _truth_k(truth: Mapping[str, Any] | None) -> float | None:
    """The truth's K_hist (1/m) when one value holds for every muscle."""
    for key in ("K_hist", "k_hist", "K_hist_per_m", "k_hist_per_muscle_1_per_m"):
        value = (truth or {}).get(key)
        if isinstance(value, Mapping) and value:
            values = {float(v) for v in value.values()}
            value = values.pop() if len(values) == 1 else None
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
    return None


#: The project's names for its source papers, as a reader knows them.
PAPER_NAMES = {"seed 001": CITATION, "seed 000": "McGowan et al. 2010"}


def public_text(text: str) -> str:
    """``text`` with the project's internal names of papers and their section numbers replaced
    by citations (notes and truth come from other modules' words)."""
    text = re.sub(r"seed (00[01])'s", lambda m: f"{PAPER_NAMES[f'seed {m.group(1)}']}'s", text)
    for internal, name in PAPER_NAMES.items():
        text = text.replace(f"({internal}, section", f"({name}, section")
        text = text.replace(internal, name)
    return re.sub(r",? sections? \d+(\.\d+)*", "", text)


def _public(value: Any) -> Any:
    if isinstance(value, str):
        return public_text(value)
    if isinstance(value, Mapping):
        return {k: _public(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_public(v) for v in value]
    return value


def make_figures(
    directory: Path,
    *,
    means: Sequence[SubjectMean],
    examples: Mapping[str, TrialSeries],
    forces: Mapping[str, TrialForces],
    conditions: Mapping[str, TrialSeries],
    curves: Sequence[KCurve],
    truth: Mapping[str, Any] | None = None,
    workers: int = 1,
    previous: Path | None = None,
    png: bool = False,
) -> list[Figure]:
    """Every figure the data allows, written into ``directory`` (SVG, and with ``png`` a
    300 dpi PNG), drawn by up to ``workers`` processes (each figure is drawn alone, the same
    bytes either way). ``previous``: an earlier figures folder (with its
    :data:`FIGURE_KEYS_FILE`); a figure of the same content key there, its files unchanged,
    is linked in instead of drawn."""
    jobs = figure_jobs(means, examples, forces, conditions, curves, truth)
    keys = [figure_key(function, args, name, caption) for function, args, name, caption in jobs]
    known = _figure_keys(previous) if previous is not None else {}
    drawn: dict[str, Figure] = {}
    for (_, _, name, caption), key in zip(jobs, keys, strict=True):
        if previous is not None and previous != directory:
            kept = _reuse_figure(previous, directory, name, caption, key, known.get(name), png)
            if kept is not None:
                drawn[name] = kept
    tasks = [(function, args, directory, name, caption, png)
             for function, args, name, caption in jobs if name not in drawn]  # fmt: skip
    if workers > 1 and len(tasks) > 2:
        with _figure_pool(min(workers, len(tasks))) as pool:
            drawn.update((figure.name, figure) for figure in pool.map(_draw, _costly_first(tasks)))
    else:
        drawn.update((task[3], _draw(task)) for task in tasks)
    if jobs:
        _write_figure_keys(
            directory, {job[2]: key for job, key in zip(jobs, keys, strict=True)}, png
        )
    return [drawn[name] for _, _, name, _ in jobs]


def _costly_first(tasks: Sequence[tuple]) -> list[tuple]:
    """Figure tasks (their drawing function first) with the costly figures first and the RMSE
    bar charts last (about 0.7-1.0 CPU s each on this machine against 1.6-2.1 s for the
    activation, force and conditions figures): a pool's processes then end about together,
    not one of them drawing a long figure alone at the end. Each figure is drawn alone: the
    order changes no file."""
    return sorted(tasks, key=lambda task: task[0] is rmse_figure)


def _figure_pool(workers: int):
    """A process pool drawing figures (:func:`histact.processes.warm_pool`: one the study
    started while its last trials ran, :data:`histact.processes.FIGURE_MODULES` imported, or a
    new one)."""
    from histact.processes import warm_pool

    return warm_pool(workers)


def figure_jobs(
    means: Sequence[SubjectMean],
    examples: Mapping[str, TrialSeries],
    forces: Mapping[str, TrialForces],
    conditions: Mapping[str, TrialSeries],
    curves: Sequence[KCurve],
    truth: Mapping[str, Any] | None = None,
) -> list[tuple[Callable[..., Any], tuple, str, str]]:
    """The figures :func:`make_figures` draws: (function, its arguments, name, caption)."""
    jobs: list[tuple[Callable[..., Any], tuple, str, str]] = []
    movements = list(dict.fromkeys([*(m.movement for m in means), *examples, *forces]))
    for movement in movements:
        if movement in examples and not (movement in CONDITIONS and len(conditions) >= 2):
            s = examples[movement]
            jobs.append((
                activation_figure, (s, movement), f"activation_{_safe(movement)}",
                f"{movement}, {s.subject} {s.trial}: normalized EMG, A and A_mod per "
                f"muscle and side, A_mod − A below each (as {CITATION}, Figs. 2a and 4a)",
            ))  # fmt: skip
        if any(m.movement == movement for m in means):
            jobs.append((
                rmse_figure, (means, movement), f"rmse_{_safe(movement)}",
                f"{movement}: RMSE(EMG − A) and RMSE(EMG − A_mod) per muscle over the "
                f"subjects (sides and trials averaged per subject), and the paired "
                f"per-subject differences (as {CITATION}, Figs. 2b and 4b)",
            ))  # fmt: skip
        if movement in forces:
            f = forces[movement]
            jobs.append((
                force_figure, (f, movement), f"force_{_safe(movement)}",
                f"{movement}, {f.subject} {f.trial}: static-optimization force F, "
                f"F⁺ = F + dF_mod and normalized fiber length l/l_opt (as {CITATION}, Fig. 3)",
            ))  # fmt: skip
    if len(conditions) >= 2:
        jobs.append((
            conditions_figure, (conditions,), "conditions",
            "the pilot squats, slow and fast, unloaded and loaded: normalized EMG, A and "
            f"A_mod (as {CITATION}, Fig. 5)",
        ))  # fmt: skip
    if curves:
        jobs.append((
            k_curves_figure, (curves, _truth_k(truth)), "k_curves",
            "RMSE(EMG − A_mod(K)) − RMSE(EMG − A) over c·K_hist per muscle (dot: the "
            "grid minimum; band: bootstrap 95 %)",
        ))  # fmt: skip
    return jobs


#: ``figures/figures.json``: per figure, the content key of what it was drawn from
#: (:func:`figure_key`) and the SHA-256 of its SVG and PNG (None without one), as a stage's
#: manifest records its outputs: a figure whose key and files are unchanged is not drawn again.
FIGURE_KEYS_FILE = "figures.json"


@functools.lru_cache(maxsize=1)
def _drawing_code() -> bytes:
    """This module's source: the figures' code (a change of it draws every figure again)."""
    return Path(__file__).read_bytes()


def _feed(digest, value: Any) -> None:
    """``value`` (the figure functions' plain data: dataclasses, mappings, sequences, NumPy
    arrays, numbers, strings) into ``digest``, every number exactly."""
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        digest.update(f"array:{array.dtype.str}:{array.shape}:".encode())
        digest.update(array.tobytes() if array.dtype != object else repr(array.tolist()).encode())
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        digest.update(f"{type(value).__qualname__}(".encode())
        for item in dataclasses.fields(value):
            digest.update(f"{item.name}=".encode())
            _feed(digest, getattr(value, item.name))
        digest.update(b")")
    elif isinstance(value, Mapping):
        digest.update(f"map:{len(value)}:".encode())
        for key, item in value.items():
            _feed(digest, key)
            _feed(digest, item)
    elif isinstance(value, list | tuple):
        digest.update(f"seq:{len(value)}:".encode())
        for item in value:
            _feed(digest, item)
    else:  # numbers (repr is exact), strings, None, booleans
        digest.update(f"{type(value).__qualname__}:{value!r};".encode())


@functools.lru_cache(maxsize=1)
def _matplotlib_version() -> str:
    """matplotlib's version, from its installed metadata: the study's process keys the
    figures that other processes draw, and importing matplotlib for its version cost it about
    half a second before the first figure could start."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("matplotlib")
    except PackageNotFoundError:  # not installed as a distribution
        import matplotlib

        return matplotlib.__version__


def figure_key(function: Callable[..., Any], args: tuple, name: str, caption: str) -> str:
    """A content key of one figure: the figure function and this module's code, its data
    (``args``, every number), its name and caption, the PNG resolution, and the histact and
    matplotlib versions."""
    digest = hashlib.sha256()
    head = [__version__, _matplotlib_version(), PNG_DPI, function.__qualname__, name, caption]
    digest.update(json.dumps(head).encode())
    digest.update(hashlib.sha256(_drawing_code()).digest())
    _feed(digest, args)
    return digest.hexdigest()


def _file_hash(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _figure_keys(directory: Path) -> dict[str, dict[str, str]]:
    """``directory/figures.json`` (empty when missing or unreadable)."""
    try:
        data = json.loads((directory / FIGURE_KEYS_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _reuse_figure(
    previous: Path, directory: Path, name: str, caption: str, key: str, entry: Any, png: bool
) -> Figure | None:
    """Figure ``name`` of the ``previous`` figures folder linked (or copied) into
    ``directory`` when it was drawn from the same content (``key``) and its files are those
    recorded; else None (drawn again)."""
    if not _unchanged(previous, name, key, entry, png):
        return None
    files = {suffix: previous / f"{name}.{suffix}" for suffix in _suffixes(png)}
    for path in files.values():
        target = directory / path.name
        try:
            os.link(path, target)
        except OSError:
            shutil.copy2(path, target)
    return inline_figure(files["svg"].read_text(encoding="utf-8"), name, caption, png)


def _unchanged(folder: Path, name: str, key: str, entry: Any, png: bool) -> bool:
    """Whether figure ``name`` of ``folder`` was drawn from content ``key`` and its files
    (its SVG, and with ``png`` its PNG) are those its :data:`FIGURE_KEYS_FILE` ``entry``
    records (a figure drawn without a PNG is drawn again for one)."""
    if not isinstance(entry, Mapping) or entry.get("key") != key:
        return False
    return all(
        entry.get(suffix) is not None
        and _file_hash(folder / f"{name}.{suffix}") == entry.get(suffix)
        for suffix in _suffixes(png)
    )


def _figure_entry(directory: Path, name: str, key: str, png: bool) -> dict[str, Any]:
    """A figure's :data:`FIGURE_KEYS_FILE` entry: its key and its files' hashes."""
    hashes = {suffix: _file_hash(directory / f"{name}.{suffix}") for suffix in _suffixes(png)}
    return {"key": key, "svg": hashes["svg"], "png": hashes.get("png")}


def _write_figure_keys(directory: Path, keys: Mapping[str, str], png: bool) -> None:
    entries = {name: _figure_entry(directory, name, key, png) for name, key in keys.items()}
    text = json.dumps(entries, indent=1, sort_keys=True) + "\n"
    (directory / FIGURE_KEYS_FILE).write_text(text, encoding="utf-8")


def _draw(task) -> Figure:
    """One figure of :func:`make_figures` (function, its arguments, folder, name, caption,
    whether a PNG too): made in the report's style and saved."""
    function, args, directory, name, caption, png = task
    with _style():
        return save_figure(function(*args), directory, name, caption, png)


# =============================================================================================
# Markdown and HTML
# =============================================================================================


def _number(value: Any, digits: int = 4) -> str:
    value = _float(value) if not isinstance(value, float) else value
    return "–" if math.isnan(value) else f"{value:.{digits}f}"


def _small(value: Any) -> str:
    """A number that may be tiny (a difference of 1e-4): 3 significant digits, in one notation
    for a whole column."""
    value = _float(value) if not isinstance(value, float) else value
    return "–" if math.isnan(value) else f"{value:.2e}"


def _share(value: float) -> str:
    """A share of frames (0..1) with two decimals; "–" where there is none."""
    return "–" if math.isnan(value) else f"{value:.2f}"


def _summary_table(summary: Sequence[SummaryRow]) -> tuple[tuple[str, ...], list[tuple]]:
    columns = (
        "movement",
        "muscle",
        "side",
        "n",
        "RMSE(EMG − A)",
        "RMSE(EMG − A_mod)",
        "difference (A − A_mod)",
        "A_mod closer",
        "sign agreement",
        "A on a bound",
    )
    rows = [
        (
            s.movement,
            s.paper,
            s.side,
            str(s.n),
            f"{_number(s.rmse_A_mean)} ± {_number(s.rmse_A_std)}",
            f"{_number(s.rmse_Amod_mean)} ± {_number(s.rmse_Amod_std)}",
            f"{_small(s.delta_mean)} ± {_small(s.delta_std)}",
            f"{s.n_improved}/{s.n}",
            _share(s.sign_agreement_mean),
            _share(s.on_bound_mean),
        )
        for s in summary
    ]
    return columns, rows


def _trials_table(rows: Sequence[ComparisonRow]) -> tuple[tuple[str, ...], list[tuple]]:
    columns = (
        "subject",
        "trial",
        "muscle",
        "side",
        "model muscle",
        "EMG",
        "frames",
        "RMSE A",
        "RMSE A_mod",
        "difference",
    )
    return columns, [
        (
            r.subject,
            r.trial,
            r.paper,
            r.side,
            r.muscle,
            r.channel,
            str(r.frames),
            _number(r.rmse_A),
            _number(r.rmse_Amod),
            _small(r.delta),
        )
        for r in rows
    ]


def _csv_table(path: Path) -> tuple[tuple[str, ...], list[tuple]] | None:
    """A CSV of the evaluation as a table: integers and words as written, NaN as "–", the
    other numbers to 4 significant digits, in scientific notation for a whole column where
    one of them is below 0.01 (differences of 1e-4 beside ones of 1e-2)."""
    if not path.is_file():
        return None
    rows = _read_csv(path)
    if not rows:
        return None
    columns = tuple(rows[0])
    rows = [{c: r.get(c) or "" for c in columns} for r in rows]

    def decimal(value: str) -> bool:
        return value not in ("True", "False") and ("." in value or "e" in value.lower())

    small = {
        c for c in columns if any(decimal(r[c]) and 0.0 < abs(_float(r[c])) < 0.01 for r in rows)
    }

    def shown(column: str, value: str) -> str:
        number = _float(value)
        if value.lower() == "nan":
            return "–"
        if math.isnan(number) or not decimal(value):
            return value
        return f"{number:.3e}" if column in small else f"{number:.4g}"

    return columns, [tuple(shown(c, r[c]) for c in columns) for r in rows]


def _flatten(value: Any, prefix: str = "") -> list[tuple[str, str]]:
    """A nested record as (dotted key, value) rows."""
    if isinstance(value, Mapping) and value:
        out = []
        for key, inner in value.items():
            out += _flatten(inner, f"{prefix}.{key}" if prefix else str(key))
        return out
    if isinstance(value, list | tuple) and value and any(isinstance(v, Mapping) for v in value):
        return [(prefix, json.dumps(value, default=str))]
    if isinstance(value, list | tuple):
        return [(prefix, ", ".join(str(v) for v in value) if value else "[]")]
    return [(prefix, "none" if value is None else str(value))]


def _md_table(columns: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return lines


def _timings_table(timings: Mapping[str, Any]) -> tuple[tuple[str, ...], list[tuple]]:
    """The Timings table's columns and rows: a step's seconds, or a row of columns per step
    ({step: {column: value}}); a value may be a callable, evaluated as the table is written
    (a step that includes the report)."""

    def cell(value: Any) -> str:
        value = value() if callable(value) else value
        return f"{value:.2f}" if isinstance(value, float) else str(value)

    first = next(iter(timings.values()))
    if not isinstance(first, Mapping):
        return ("step", "seconds"), [(k, cell(v)) for k, v in timings.items()]
    columns = list(first)
    rows = [(name, *(cell(row.get(c, "")) for c in columns)) for name, row in timings.items()]
    return ("step", *columns), rows


def _html_table(columns: Sequence[str], rows: Sequence[Sequence[Any]], numeric: bool = True) -> str:
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)

    def cell(value: Any) -> str:
        text = str(value)
        kind = ' class="n"' if numeric and re.fullmatch(r"[-+–0-9.e± /nan]+", text) else ""
        return f"<td{kind}>{html.escape(text)}</td>"

    body = "\n".join("<tr>" + "".join(cell(v) for v in row) + "</tr>" for row in rows)
    return (
        f'<div class="table"><table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n'
        "</tbody>\n</table></div>"
    )


CSS = """
:root { color-scheme: light; }
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif;
       color: #1b1b1b; max-width: 1100px; margin: 1.5em auto; padding: 0 1em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; padding-bottom: 0.15em; margin-top: 1.8em; }
h3 { font-size: 1.05em; }
.meta { color: #555; }
div.table { overflow-x: auto; max-width: 100%; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 12.5px; }
th, td { border: 1px solid #d4d4d4; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }
th { background: #f1f3f5; }
td.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tbody tr:nth-child(even) { background: #fafafa; }
figure { margin: 1em 0 1.8em; }
figure svg { width: 100%; height: auto; max-width: 100%; display: block; }
figcaption { font-size: 12.5px; color: #333; margin-top: 0.3em; }
.warn { background: #fff4e5; border-left: 4px solid #e8a33d; padding: 0.4em 0.8em; }
nav ol { columns: 2; font-size: 13px; }
details > summary { cursor: pointer; color: #1f5fa8; }
code { font-size: 12px; }
@media print {
  body { max-width: none; margin: 0; font-size: 10.5pt; }
  nav, details > summary { display: none; }
  details { display: block; }
  details > * { display: block; }
  h2 { break-after: avoid; }
  figure, table { break-inside: avoid; }
  div.table { overflow: visible; }
  a { color: inherit; text-decoration: none; }
}
"""


@dataclass
class _Content:
    """What the report shows (shared by the HTML and the Markdown)."""

    title: str
    rows: Sequence[ComparisonRow]
    summary: Sequence[SummaryRow]
    failures: Sequence[Mapping[str, Any]]
    parameters: Mapping[str, Any]
    notes: Sequence[str]
    timings: Mapping[str, Any]
    truth: Mapping[str, Any] | None
    diagnostics: Sequence[Mapping[str, Any]]
    figures: Sequence[Figure]
    evaluation: Mapping[str, tuple[tuple[str, ...], list[tuple]]]

    @property
    def trials(self) -> int:
        return len({(r.subject, r.trial) for r in self.rows})

    def lead(self) -> str:
        return (
            f"histact {__version__}. {len(self.rows)} comparisons from {self.trials} trial(s); "
            f"{len(self.failures)} trial(s) failed."
        )

    def design_note(self) -> str:
        """:data:`PAPER_SUMMARY_NOTE` where a summary row is of design ``paper`` (with what
        tests it instead), else ""."""
        if not any(row.design == "paper" for row in self.summary):
            return ""
        return PAPER_SUMMARY_NOTE + (
            PAPER_TEST_NOTE if self.tested_without_paper() else PAPER_NO_TEST_NOTE
        )

    def tested_without_paper(self) -> bool:
        """Whether the evaluation's statistics hold a design that bounds no compared muscle
        by its own EMG (any but ``paper``)."""
        table = self.evaluation.get("stats.csv")
        if not table or "design" not in table[0]:
            return False
        column = list(table[0]).index("design")
        designs = {str(row[column]).split("+", 1)[0] for row in table[1]}
        return bool(designs - {"paper"})


METHOD = (
    "RMSE of normalized EMG − activation A (static optimization) and of EMG − A_mod "
    "(history-corrected), on the static-optimization time grid (EMG interpolated linearly) "
    "over the whole trial (the evaluation's statistics: over the movement, "
    f"[compare] window); mean ± sample sd (n − 1) over trials, as {CITATION}. The difference "
    "is RMSE(EMG − A) − RMSE(EMG − A_mod): positive where A_mod is closer to the EMG."
)
#: Under the Summary where its trials' A was bounded by the EMG it is compared with (the
#: study's own comparison: static optimization bounded every mapped muscle, as the reference
#: study did).
PAPER_SUMMARY_NOTE = (
    "Design 'paper', the reference study's: static optimization bounded each compared A by the "
    "EMG it is compared with (EMG ± 0.10 by default), so this comparison is circular: A is "
    "held near that EMG, and the sign of the correction can decide which of A and A_mod is "
    "closer. 'sign agreement' is the share of frames on which A_mod − A points from A towards "
    "the EMG (near 1: the outcome was fixed in advance), 'A on a bound' the share on which A "
    "sits on its EMG bound."
)
PAPER_TEST_NOTE = (
    " The statistics below are the test: their design (leave-one-out by default) bounds no "
    "compared muscle by its own EMG."
)
PAPER_NO_TEST_NOTE = (
    " No evaluation under another design ran here: `histact fit-k DIR --design "
    "leave-one-out` tests the correction with no compared muscle bounded by its own EMG."
)
EVALUATION_TITLES = {
    "stats.csv": (
        "Statistics over subjects (paired tests of RMSE(EMG − A) − RMSE(EMG − A_mod); "
        "'+within-cycle' rows: the within-cycle test of c·K, mean_diff in 1/m, p_ttest the "
        "jackknife t test its CI inverts, p_holm from it)"
    ),
    "k_fit.csv": (
        "K_hist identified from the EMG (only c·K_hist is identifiable; K is that of static "
        "optimization's force, activation and fibres, not necessarily the muscle's: "
        "evaluation.md says which fibres)"
    ),
    "k_sensitivity.csv": (
        "c·K fitted again under other static-optimization costs ([history] fit_costs): a K "
        "that moves with the sharing criterion is the criterion's as much as the muscle's "
        "(k_within_ratio: over the study's cost)"
    ),
    "evaluation.csv": "Every evaluated row, with its diagnostics",
}


def _html(content: _Content) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{e(content.title)}</title>",
        f"<style>{CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{e(content.title)}</h1>",
        f'<p class="meta">{e(content.lead())}</p>',
        f"<p>{e(METHOD)}</p>",
    ]
    sections = ["summary", "figures"]
    if content.evaluation:
        sections.append("evaluation")
    if content.truth:
        sections.append("truth")
    sections += ["diagnostics", "trials", "failed", "notes", "parameters"]
    names = {
        "summary": "Summary",
        "figures": "Figures",
        "evaluation": "Evaluation",
        "truth": "Synthetic subjects' truth",
        "diagnostics": "Diagnostics per trial",
        "trials": "RMSE per trial",
        "failed": "Failed trials",
        "notes": "Notes",
        "parameters": "Parameters",
    }
    parts.append(
        "<nav><ol>"
        + "".join(f'<li><a href="#{s}">{names[s]}</a></li>' for s in sections)
        + "</ol></nav>"
    )
    parts.append(f'<h2 id="summary">{names["summary"]}</h2>')
    if content.design_note():
        parts.append(f'<p class="warn">{e(content.design_note())}</p>')
    parts.append(
        _html_table(*_summary_table(content.summary))
        if content.summary
        else "<p>No comparison: every trial failed.</p>"
    )
    parts.append(f'<h2 id="figures">{names["figures"]}</h2>')
    if not content.figures:
        parts.append("<p>No figure (no trial succeeded).</p>")
    for number, figure in enumerate(content.figures, 1):
        parts.append(
            f'<figure id="figure-{e(figure.name)}" data-figure="{e(figure.name)}">\n{figure.svg}\n'
            f"<figcaption><b>Figure {number}.</b> {e(figure.caption)}. Files: "
            f'<a href="{FIGURES_DIR}/{e(figure.name)}.svg">SVG</a>'
            + (
                f', <a href="{FIGURES_DIR}/{e(figure.name)}.png">PNG, {PNG_DPI} dpi</a>'
                if figure.png
                else ""
            )
            + ".</figcaption></figure>"
        )
    if content.evaluation:
        parts.append(f'<h2 id="evaluation">{names["evaluation"]}</h2>')
        for name, table in content.evaluation.items():
            title = EVALUATION_TITLES.get(name, name)
            if name == "evaluation.csv":
                parts.append(
                    f"<details><summary>{e(title)} ({len(table[1])} rows, "
                    f"{name})</summary>{_html_table(*table)}</details>"
                )
            else:
                parts.append(f"<h3>{e(title)}</h3><p>From <code>{name}</code>.</p>")
                parts.append(_html_table(*table))
    if content.truth:
        parts.append(f'<h2 id="truth">{names["truth"]}</h2>')
        parts.append(
            "<p>The subjects are synthetic: the law and parameters they were made "
            "with, against which the results above can be checked.</p>"
        )
        rows = _flatten(content.truth)
        table = _html_table(("quantity", "value"), rows, numeric=False)
        parts.append(
            table
            if len(rows) <= 12
            else f"<details open><summary>{len(rows)} entries</summary>{table}</details>"
        )
    parts.append(f'<h2 id="diagnostics">{names["diagnostics"]}</h2>')
    if content.diagnostics:
        parts.append(
            _html_table(
                DIAGNOSTIC_COLUMNS,
                [tuple(d[c] for c in DIAGNOSTIC_COLUMNS) for d in content.diagnostics],
            )
        )
    else:
        parts.append("<p>No trial record.</p>")
    parts.append(f'<h2 id="trials">{names["trials"]}</h2>')
    parts.append(
        f"<details open><summary>{len(content.rows)} rows (results.csv)</summary>"
        f"{_html_table(*_trials_table(content.rows))}</details>"
    )
    parts.append(f'<h2 id="failed">{names["failed"]}</h2>')
    if content.failures:
        parts.append('<p class="warn">These trials failed; the results above leave them out.</p>')
        parts.append(
            _html_table(
                FAILED_COLUMNS,
                [tuple(str(f.get(c, "")) for c in FAILED_COLUMNS) for f in content.failures],
                numeric=False,
            )
        )
    else:
        parts.append("<p>None.</p>")
    parts.append(f'<h2 id="notes">{names["notes"]}</h2>')
    parts.append(
        "<ul>" + "".join(f"<li>{e(n)}</li>" for n in content.notes) + "</ul>"
        if content.notes
        else "<p>None.</p>"
    )
    if content.timings:
        parts.append("<h3>Timings</h3>")
        parts.append(_html_table(*_timings_table(content.timings)))
    parts.append(f'<h2 id="parameters">{names["parameters"]}</h2>')
    parts.append("<p>Every parameter of the study (also in study.json):</p>")
    parts.append(_html_table(("parameter", "value"), _flatten(content.parameters), numeric=False))
    parts.append(
        f'<p class="meta">Tables beside this file: {RESULTS_FILE}, {SUMMARY_FILE}, '
        f"{SUBJECTS_FILE}, {DIAGNOSTICS_FILE}, {FAILED_FILE}.</p>"
    )
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def _markdown(content: _Content) -> str:
    lines = [f"# {content.title}", "", content.lead(), "", METHOD, "", "## Summary", ""]
    if content.design_note():
        lines += [f"**{content.design_note()}**", ""]
    lines += _md_table(*_summary_table(content.summary))
    if content.figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{f.caption}]({FIGURES_DIR}/{f.name}.{f.suffixes[-1]})"
                  for f in content.figures]  # fmt: skip
    for name, table in content.evaluation.items():
        if name != "evaluation.csv":
            lines += ["", f"## {EVALUATION_TITLES.get(name, name)}", "", *_md_table(*table)]
    if content.truth:
        lines += ["", "## Synthetic subjects' truth", ""]
        lines += _md_table(("quantity", "value"), _flatten(content.truth))
    lines += ["", "## Trials", "", *_md_table(*_trials_table(content.rows))]
    lines += ["", "## Failed trials", ""]
    if content.failures:
        lines += _md_table(
            FAILED_COLUMNS,
            [tuple(str(f.get(c, "")) for c in FAILED_COLUMNS) for f in content.failures],
        )
    else:
        lines.append("None.")
    if content.notes:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in content.notes]
    if content.timings:
        lines += ["", "## Timings", ""]
        lines += _md_table(*_timings_table(content.timings))
    lines += [
        "",
        "## Parameters",
        "",
        "Every parameter of the study (also in study.json):",
        "",
        "```json",
        json.dumps(content.parameters, indent=2, default=str),
        "```",
        "",
    ]
    return "\n".join(lines)


# =============================================================================================
# Writing
# =============================================================================================


def _note_key(note: str) -> tuple[int, str]:
    """Notes ordered by the subject they start with (``S01: ...``), general ones first."""
    match = re.match(r"([A-Za-z]*\d+)[: ]", note)
    return (1, match.group(1)) if match else (0, "")


def _figure_data(trials, config, examples, forces, memory=None):
    """Example series, forces and pilot conditions from the trials' files (the first trial
    that succeeded of each movement; the pilot subject's squat conditions), beside those given
    in memory. ``memory``: {(subject, trial): {"series": TrialSeries, "forces": the tables of
    :func:`force_tables`}} of trials whose comparison ran in this process's study (the same
    numbers as their files): those are not read again."""
    examples, forces = dict(examples), dict(forces)
    memory = memory or {}

    def series_of(record):
        kept = memory.get((record.get("subject"), record.get("trial"))) or {}
        if kept.get("series") is not None:
            return kept["series"]
        return trial_series(record, config)

    def forces_of(record):
        return (memory.get((record.get("subject"), record.get("trial"))) or {}).get("forces")

    conditions = {m: s for m, s in examples.items() if m in CONDITIONS}
    succeeded = [  # a trial without EMG (histact.session) has no comparison to draw
        t for t in trials if t.get("status") == "ok" and t.get("outputs") and t.get("rmse")
    ]
    read: dict[str, tuple[Mapping, TrialSeries]] = {}  # movement: the record read, its series
    for record in succeeded:
        movement = record.get("movement") or movement_of(str(record.get("trial", "")))
        try:
            if movement not in examples:
                examples[movement] = series_of(record)
                read[movement] = (record, examples[movement])
            if movement not in forces and movement in examples:
                pairs = examples[movement].pairs
                forces[movement] = trial_forces(
                    record, [p.muscle for p in pairs], [p.label for p in pairs],
                    forces_of(record),
                )  # fmt: skip
        except Exception as error:  # a figure is left out, the report goes on
            log.warning(
                "report: no figure of %s %s: %s", record.get("subject"), record.get("trial"), error
            )
    by_subject: dict[str, dict[str, Mapping]] = {}
    for record in succeeded:
        movement = record.get("movement") or movement_of(str(record.get("trial", "")))
        if movement in CONDITIONS:
            by_subject.setdefault(str(record.get("subject")), {}).setdefault(movement, record)
    if by_subject and not conditions:
        subject, chosen = max(by_subject.items(), key=lambda item: len(item[1]))
        for movement, record in chosen.items():
            try:
                same = read.get(movement)  # the example of this movement: not read again
                if same is not None and same[0] is record:
                    conditions[movement] = same[1]
                    continue
                conditions[movement] = series_of(record)
            except Exception as error:
                log.warning(
                    "report: no condition figure of %s %s: %s", subject, record.get("trial"), error
                )
    return examples, forces, conditions


def write_report(
    directory: PathLike,
    *,
    rows: Sequence[ComparisonRow],
    summary: Sequence[SummaryRow] | None = None,
    examples: Mapping[str, TrialSeries] | None = None,
    failures: Sequence[Mapping[str, Any]] = (),
    parameters: Mapping[str, Any] | None = None,
    notes: Sequence[str] = (),
    timings: Mapping[str, Any] | None = None,
    title: str = "histact study report",
    trials: Sequence[Mapping[str, Any]] = (),
    truth: Mapping[str, Any] | None = None,
    keep: PathLike | None = None,
    figures: bool = True,
    forces: Mapping[str, TrialForces] | None = None,
    workers: int = 1,
    memory: Mapping[tuple[str, str], Mapping[str, Any]] | None = None,
    png: bool = False,
) -> tuple[str, ...]:
    """Write the report directory (module docstring), all or none; returns its file names
    (relative to ``directory``).

    ``trials``: the trial records (``study.json``'s ``trials``: subject, trial, movement,
    status, outputs, diagnostics) the figures and diagnostics are read from; ``examples`` and
    ``forces``: data already in memory ({movement: TrialSeries}, {movement: TrialForces}; a
    pilot squat's movement among the examples is also one of the conditions); ``truth``: the
    synthetic subjects' truth; ``keep``: a report directory whose evaluation files
    (:data:`EVALUATION_FILES`) are carried into the new report and shown; ``figures``: False
    draws none; ``workers``: processes drawing the figures; ``memory``: trials' series and
    force tables in memory (:func:`_figure_data`); ``png``: a 300 dpi PNG of each figure
    beside its SVG (``[report] png``)."""
    rows = list(rows)
    summary = list(summary) if summary is not None else summarize(rows)
    config = dict(parameters or {})
    means = subject_means(rows)
    diagnostic_rows = diagnostics(trials)
    ordered_notes = [public_text(n) for n in sorted(notes, key=_note_key)]
    truth = _public(dict(truth)) if truth else None
    examples, forces, conditions = (
        _figure_data(trials, config, examples or {}, forces or {}, memory)
        if figures
        else ({}, {}, {})
    )
    with staged_directory(directory, replace_all=True) as staging:
        evaluation: dict[str, Any] = {}
        curves: list[KCurve] = []
        if keep is not None:
            for name in EVALUATION_FILES:
                if (Path(keep) / name).is_file():
                    shutil.copy2(Path(keep) / name, staging / name)
            for name in ("stats.csv", "k_fit.csv", "k_sensitivity.csv", "evaluation.csv"):
                table = _csv_table(staging / name)
                if table:
                    evaluation[name] = table
            if (staging / "k_curves.csv").is_file():
                curves = read_k_curves(staging / "k_curves.csv")
        _write_csv(staging / RESULTS_FILE, _results_columns(), [r.as_dict() for r in rows])
        _write_csv(staging / SUMMARY_FILE, _summary_columns(), [s.as_dict() for s in summary])
        _write_csv(staging / SUBJECTS_FILE, SUBJECT_COLUMNS, [m.as_dict() for m in means])
        _write_csv(staging / DIAGNOSTICS_FILE, DIAGNOSTIC_COLUMNS, diagnostic_rows)
        _write_csv(staging / FAILED_FILE, FAILED_COLUMNS, list(failures))
        (staging / FIGURES_DIR).mkdir()
        if keep is not None and (Path(keep) / FIGURES_DIR / "k_fit.png").is_file():
            shutil.copy2(Path(keep) / FIGURES_DIR / "k_fit.png", staging / FIGURES_DIR)
        previous = Path(directory) / FIGURES_DIR  # replaced at the end: read before
        drawn = make_figures(
            staging / FIGURES_DIR,
            previous=previous if previous.is_dir() else None,
            means=means if figures else [],
            examples=examples,
            forces=forces,
            conditions=conditions,
            curves=curves if figures else [],
            truth=truth,
            workers=workers,
            png=png,
        )
        content = _Content(
            title,
            rows,
            summary,
            list(failures),
            config,
            ordered_notes,
            dict(timings or {}),
            dict(truth) if truth else None,
            diagnostic_rows,
            drawn,
            evaluation,
        )
        (staging / HTML_FILE).write_text(_html(content), encoding="utf-8")
        (staging / REPORT_FILE).write_text(_markdown(content), encoding="utf-8")
        names = tuple(
            sorted(str(p.relative_to(staging)) for p in staging.rglob("*") if p.is_file())
        )
    return names


def study_title(config: Mapping[str, Any]) -> str:
    """The title a study's report had: its ``[report] title``, or one naming the study."""
    from histact.stages.report import ReportSettings

    title = (config.get("report") or {}).get("title")
    if title and title != ReportSettings().title:
        return str(title)
    return f"histact study {config.get('name', 'study')}: EMG vs A and A_mod"


def recorded_timings(timings: Mapping[str, Any]) -> dict[str, Any]:
    """study.json's ``timings_s`` as the report's Timings table: per stage (``stages``: ran,
    reused, seconds now and when computed) where the study recorded them so, else as found
    (seconds per step)."""
    stages = timings.get("stages")
    if not isinstance(stages, Mapping):
        return {k: v for k, v in timings.items() if isinstance(v, int | float)}
    return {
        row: {"ran": v.get("ran", 0), "reused": v.get("reused", 0),
              "seconds (this run)": v.get("seconds", 0.0),
              "seconds (when computed)": v.get("computed_s", 0.0)}
        for row, v in stages.items()
    }  # fmt: skip


def refresh_report(
    study_dir: PathLike,
    title: str | None = None,
    figures: bool = True,
    workers: int = 1,
    memory: Mapping[tuple[str, str], Mapping[str, Any]] | None = None,
    png: bool | None = None,
) -> tuple[str, ...]:
    """Rebuild ``DIR/report`` of a finished study from ``DIR/study.json`` and the trials'
    files, keeping (and showing) the evaluation's files there; its file names. ``figures``:
    False for the tables only; ``workers``: processes drawing the figures; ``memory``: what
    the study has in memory of its trials' files (:func:`_figure_data`); ``png``: PNGs of the
    figures too (None: as the study's ``[report] png``)."""
    inputs = _study_inputs(study_dir)
    report_dir = Path(study_dir) / "report"
    return write_report(
        report_dir,
        **inputs,
        title=title or study_title(inputs["parameters"]),
        keep=report_dir,
        figures=figures,
        workers=workers,
        memory=memory,
        png=recorded_png(inputs["parameters"]) if png is None else png,
    )


def recorded_png(parameters: Mapping[str, Any]) -> bool:
    """A study's ``[report] png`` as its ``study.json`` records it (the setting's default
    where it records none: a study run before the setting)."""
    from histact.stages.report import ReportSettings

    value = (parameters.get("report") or {}).get("png")
    return ReportSettings().png if value is None else bool(value)


def _study_inputs(study_dir: PathLike) -> dict[str, Any]:
    """The arguments of :func:`write_report` a finished study's ``study.json`` and report
    tables give (rows, failures, parameters, notes, timings, trials, truth)."""
    from histact.errors import HistactError

    study_dir = Path(study_dir)
    path = study_dir / "study.json"
    if not path.is_file():
        raise HistactError(path, "no such file (the record histact study writes)")
    record = json.loads(path.read_text(encoding="utf-8"))
    report_dir = study_dir / "report"
    results = report_dir / RESULTS_FILE
    failed = report_dir / FAILED_FILE
    notes = record.get("notes")
    if notes is None:  # a study.json without the report's notes: its subjects' notes
        notes = [
            f"{subject}: {note}"
            for subject, entry in (record.get("subjects") or {}).items()
            for note in entry.get("notes", [])
        ]
    return {
        "rows": read_results(results) if results.is_file() else [],
        "failures": _read_csv(failed) if failed.is_file() else [],
        "parameters": record.get("config") or {},
        "notes": notes,
        "timings": recorded_timings(record.get("timings_s") or {}),
        "trials": record.get("trials", []),
        "truth": (record.get("subjects_source") or {}).get("truth"),
    }


class FiguresAhead:
    """Figures of a study's report being drawn by a process pool (:func:`draw_figures_ahead`)
    into a staging folder inside ``report/figures``; :meth:`finish` waits for them and puts
    them in place with their keys, so that the report rebuilt next links them in."""

    def __init__(
        self, folder: Path, staging: Path, todo, pool, futures, png: bool, truth=None
    ) -> None:
        self.folder, self.staging, self.todo = folder, staging, todo
        self.pool, self.futures, self.png, self.truth = pool, futures, png, truth

    def add_k_curves(self, curves_file: Path) -> bool:
        """After the evaluation: its RMSE-vs-K curves (``k_curves.csv``) drawn by the same
        pool, whose processes have matplotlib imported, not by this process when the report is
        rebuilt; the same job, key and bytes as :func:`figure_jobs` gives the rebuild. False
        when there are no curves or their figure is unchanged."""
        if not Path(curves_file).is_file():
            return False
        curves = read_k_curves(curves_file)
        jobs = figure_jobs([], {}, {}, {}, curves, self.truth)
        if not jobs:
            return False
        ((function, args, name, caption),) = jobs
        key = figure_key(function, args, name, caption)
        if _unchanged(self.folder, name, key, _figure_keys(self.folder).get(name), self.png):
            return False
        self.todo.append((function, args, name, caption, key))
        self.futures.append(
            self.pool.submit(_draw, (function, args, self.staging, name, caption, self.png))
        )
        return True

    def finish(self) -> int:
        """Wait for the figures; the number put in place (a figure that failed is left to the
        report rebuilt next, which draws it again)."""
        placed = 0
        try:
            entries = _figure_keys(self.folder)
            for (_, _, name, _, key), future in zip(self.todo, self.futures, strict=True):
                try:
                    future.result()
                except Exception as error:  # drawn again by the rebuild
                    log.warning("report: figure %s not drawn ahead: %s", name, error)
                    continue
                for suffix in _suffixes(self.png):
                    os.replace(self.staging / f"{name}.{suffix}", self.folder / f"{name}.{suffix}")
                entries[name] = _figure_entry(self.folder, name, key, self.png)
                placed += 1
            text = json.dumps(entries, indent=1, sort_keys=True) + "\n"
            write_together({self.folder / FIGURE_KEYS_FILE:
                            lambda p: p.write_text(text, encoding="utf-8")})  # fmt: skip
        finally:
            self.pool.shutdown(wait=True, cancel_futures=True)
            shutil.rmtree(self.staging, ignore_errors=True)
        return placed


def draw_figures_ahead(
    study_dir: PathLike,
    workers: int,
    memory: Mapping[tuple[str, str], Mapping[str, Any]] | None = None,
    png: bool = False,
) -> FiguresAhead | None:
    """Start drawing, on ``workers`` processes, the figures of ``DIR/report`` (with ``png``,
    their PNGs too) whose content
    key changed and that do not depend on the study's evaluation (every figure but the
    RMSE-vs-K curves, which :meth:`FiguresAhead.add_k_curves` gives the same pool once the
    evaluation wrote them), from ``study.json`` and the report's tables as they are now: the
    study's evaluation runs meanwhile, and :func:`refresh_report` after it finds them drawn
    (the same figures, keys and bytes it would draw itself). None when there is nothing to
    draw or no pool (``workers`` < 2)."""
    if workers < 2:
        return None
    inputs = _study_inputs(study_dir)
    examples, forces, conditions = _figure_data(
        inputs["trials"], dict(inputs["parameters"]), {}, {}, memory
    )
    truth = _public(dict(inputs["truth"])) if inputs["truth"] else None
    jobs = figure_jobs(subject_means(inputs["rows"]), examples, forces, conditions, [], truth)
    folder = Path(study_dir) / "report" / FIGURES_DIR
    known = _figure_keys(folder)
    todo = []
    for function, args, name, caption in jobs:
        key = figure_key(function, args, name, caption)
        if _unchanged(folder, name, key, known.get(name), png):
            continue
        todo.append((function, args, name, caption, key))
    if not todo:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".ahead-", dir=folder))
    pool = _figure_pool(min(workers, len(todo)))
    todo = _costly_first(todo)
    futures = [pool.submit(_draw, (function, args, staging, name, caption, png))
               for function, args, name, caption, _ in todo]  # fmt: skip
    return FiguresAhead(folder, staging, todo, pool, futures, png, truth)


__all__ = [
    "KCurve",
    "SubjectMean",
    "TrialForces",
    "activation_figure",
    "conditions_figure",
    "diagnostics",
    "draw_figures_ahead",
    "figure_jobs",
    "force_figure",
    "force_tables",
    "k_curves_figure",
    "make_figures",
    "read_k_curves",
    "read_results",
    "recorded_timings",
    "refresh_report",
    "rmse_figure",
    "save_figure",
    "study_title",
    "subject_means",
    "trial_forces",
    "trial_series",
    "write_k_curves_csv",
    "write_report",
]
