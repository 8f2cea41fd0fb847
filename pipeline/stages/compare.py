"""Compare: RMSE of normalized EMG − A and EMG − A_mod for one trial (Kosterina et al. 2013,
section 2.5; :mod:`histact.evaluation.compare`).

Writes one CSV (a row per muscle and side): subject, trial, movement, muscle, side,
model_muscle, emg_channel, frames, rmse_A, rmse_Amod, delta (= rmse_A − rmse_Amod).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import SettingError, Settings, setting
from histact.stages.base import load_input, write_files

PathLike = str | os.PathLike[str]

#: The muscles the paper compares per movement (seed 001, section 3 and Figs. 2, 4).
#: Seed 001's pairs; its pilot subject's slow/fast, unloaded/loaded squats compare the squat's.
PAPER_PAIRS = {
    "heel_raise": ("MedGas", "Sol"),
    **{
        squat: ("TibAnt", "RecFem")
        for squat in ("squat", "squat_slow", "squat_fast", "squat_slow_loaded", "squat_fast_loaded")
    },
}
#: Comparison designs (histact.evaluation.designs): ``paper`` bounds every muscle by its own
#: EMG (circular: reported with a warning), ``unbounded`` none, ``leave-one-out`` every muscle
#: but the compared one, ``split`` bounds from one half of the cycles, RMSE on the other.
DESIGNS = ("paper", "unbounded", "leave-one-out", "split")
DEFAULT_DESIGN = "leave-one-out"
SPLIT_SOURCES = ("cycles", "realisation")
#: Range searched for the EMG-to-activation delay (s): electromechanical delays of surface EMG
#: are positive and rarely above 100 ms; a delay found on a bound is reported as such.
DELAY_BOUNDS_S = (0.0, 0.15)


@dataclass(frozen=True)
class CompareSettings(Settings):
    """Which muscles are compared: the paper names of each movement, and the sides."""

    section = "compare"

    pairs: dict[str, tuple[str, ...]] = setting(
        PAPER_PAIRS,
        "paper muscle names compared per movement (the paper's: heel_raise MedGas, Sol; squat "
        "TibAnt, RecFem); a movement without an entry compares every muscle of the map",
        option="",
    )
    sides: tuple[str, ...] = setting(
        ("r", "l"),
        "the sides compared: r, l, right, left or the muscle map's side names",
        metavar="SIDE",
    )
    design: str | None = setting(
        DEFAULT_DESIGN,
        "the comparison design a study (or histact compare --study) is evaluated under: "
        "paper (circular), unbounded, leave-one-out, split",
        choices=DESIGNS,
        none="no evaluation, the per-trial comparison only",
    )
    window: str = setting(
        "movement",
        "where RMSE is taken in the evaluation: the movement (onset to end from the "
        "kinematics) or the whole trial",
        choices=("movement", "trial"),
    )
    split: str = setting(
        "cycles",
        "design split: bounds from one half of the cycles, or from an independent EMG realisation",
        choices=SPLIT_SOURCES,
    )
    delay_bounds_s: tuple[float, float] = setting(
        DELAY_BOUNDS_S,
        "range searched for the EMG-to-activation delay",
        unit="s",
        minimum=0.0,
        maximum=1.0,
        metavar=("LOW", "HIGH"),
    )

    def check(self) -> None:
        if self.delay_bounds_s[0] > self.delay_bounds_s[1]:
            raise SettingError(self.key("delay_bounds_s"), "low must not exceed high")

    def design_settings(self, design: str | None = None):
        """The :class:`histact.evaluation.designs.DesignSettings` of ``design`` (default:
        this one's)."""
        from histact.evaluation.designs import DesignSettings

        return DesignSettings(
            design=design or self.design or DEFAULT_DESIGN,
            window=self.window,
            delay_bounds_s=self.delay_bounds_s,
            split=self.split,
        )


@dataclass(frozen=True)
class CompareInputs:
    """``emg`` (normalized EMG: .sto path or table), ``activation`` (A: histact's SO directory,
    an activation .sto, a table or an SOResult), ``activation_mod`` (A_mod: a history
    directory, an activation_mod .sto, a table or a HistoryResult); ``movement`` (selects the
    muscles), ``muscles`` (paper names, overriding the movement's), ``subject`` and ``trial``
    (labels of the rows; the movement defaults to the trial name without its ``_NN``),
    ``muscle_map`` (.toml path, MuscleMap or None for the default map); ``design``: how A
    was bounded, a label of the rows (a study's own comparison: ``paper``, A bounded by the
    EMG it is compared with); ``band``: where A was bounded by EMG ± band, that band (the
    rows' ``on_bound``: the share of frames A sits on it)."""

    emg: Any
    activation: Any
    activation_mod: Any
    movement: str = ""
    muscles: tuple[str, ...] = ()
    subject: str = ""
    trial: str = ""
    muscle_map: Any = None
    design: str = ""
    band: float | None = None
    #: delays estimated before, by content key (a mutable mapping: a study's cache,
    #: :func:`histact.evaluation.compare.estimate_delay`'s memo), or None
    delays: Any = None


@dataclass(frozen=True)
class CompareResult:
    """The rows (:class:`~histact.evaluation.compare.ComparisonRow`) and the series the report
    plots (:class:`~histact.evaluation.compare.TrialSeries`)."""

    rows: tuple
    series: Any
    settings: CompareSettings
    movement: str

    def csv_text(self) -> str:
        import csv
        import io

        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        columns = list(self.rows[0].as_dict())
        writer.writerow(columns)
        for row in self.rows:
            writer.writerow([row.as_dict()[c] for c in columns])
        return buffer.getvalue()

    def write(self, directory: PathLike, name: str = "compare.csv") -> list[Path]:
        text = self.csv_text()
        return write_files(
            directory, {name: lambda path: path.write_text(text, encoding="utf-8", newline="")}
        )


def _activations(value, file_name: str, source_name: str):
    """(time, muscles, values, source) of an activation input."""
    from histact.io.sto import read_sto

    if isinstance(value, str | os.PathLike):
        path = Path(value)
        if path.is_dir():
            path = path / file_name
        from histact.errors import HistactError

        if not path.is_file():
            raise HistactError(path, "no such file")
        table = read_sto(path)
        return table.time, tuple(table.labels), table.data, path
    if hasattr(value, source_name):  # an SOResult's table or a HistoryResult's solution
        inner = getattr(value, source_name)
        if source_name == "table":
            return inner.time, tuple(inner.muscles), inner.activation, None
        return inner.time, tuple(inner.muscles), inner.activation_mod, None
    return value.time, tuple(value.labels), value.data, None


def run(inputs: CompareInputs, settings: CompareSettings = CompareSettings()) -> CompareResult:
    """RMSE of EMG − A and EMG − A_mod for the trial's compared muscles."""
    from histact.emg_bounds import left_out_channels, load_muscle_map, resolve_sides
    from histact.errors import HistactError
    from histact.evaluation.compare import compare_trial, movement_of, muscle_pairs
    from histact.muscle_table import check_same_times
    from histact.resources import DEFAULT_MUSCLE_MAP
    from histact.stages.emg import read_emg

    muscle_map, _ = load_input(
        inputs.muscle_map if inputs.muscle_map is not None else DEFAULT_MUSCLE_MAP,
        load_muscle_map,
    )
    emg, emg_path = load_input(inputs.emg, read_emg)
    time, muscles, activation, a_path = _activations(inputs.activation, "activation.sto", "table")
    mod_time, mod_muscles, modified, m_path = _activations(
        inputs.activation_mod, "activation_mod.sto", "solution"
    )
    check_same_times(m_path, mod_time, a_path, time)
    muscle_map = muscle_map.for_model(muscles)  # the model's names: its activations' columns
    movement = inputs.movement or movement_of(inputs.trial)
    papers = inputs.muscles or settings.pairs.get(movement)
    if not papers:
        papers = tuple(dict.fromkeys(key.rsplit("_", 1)[0] for key in muscle_map.muscles))
    pairs = muscle_pairs(
        muscle_map.muscles,
        {label: muscle_map.muscle_for_channel(label) for label in emg.labels},
        papers,
        resolve_sides(muscle_map, settings.sides),
        source=emg_path,
        left_out=left_out_channels(emg),
    )
    missing = [p.muscle for p in pairs if p.muscle not in mod_muscles]
    if missing:
        raise HistactError(m_path, f"has no column(s) {', '.join(missing)}")
    common = tuple(m for m in muscles if m in mod_muscles)
    a_columns = [muscles.index(m) for m in common]
    m_columns = [mod_muscles.index(m) for m in common]
    rows, series = compare_trial(
        time,
        common,
        activation[:, a_columns],
        modified[:, m_columns],
        emg.time,
        emg.labels,
        emg.data,
        pairs,
        subject=inputs.subject,
        trial=inputs.trial,
        movement=movement,
        emg_source=emg_path,
        design=inputs.design,
        band=inputs.band,
        delay_memo=inputs.delays,
    )
    return CompareResult(tuple(rows), series, settings, movement)


__all__ = ["PAPER_PAIRS", "CompareInputs", "CompareResult", "CompareSettings", "run"]
