"""Activation bounds from EMG: each mapped muscle's activation kept within its EMG ± a band.

Kosterina et al. (2013, seed 001) section 2.3: "The range of the activations was outlined as
filtered normalized EMG signal ±10% of its maximum value" — with EMG normalized to [0, 1]
(section 2.2) that is ``[e − 0.10, e + 0.10]``, here intersected with ``[0, 1]``.

Which muscle an EMG channel belongs to comes from a muscle map (``configs/muscle_map.toml``):
``[paper]`` maps the paper's names with a side suffix (``TibAnt_r``) to model muscles,
``[channel_aliases]`` lists the channel names of each paper muscle, and ``[sides]`` the side
words and the model's side suffixes. A channel label is folded to lower case with spaces,
``_``, ``-`` and ``.`` deleted, and matches an alias with a side word before or after it
(``R_TA``, ``TA_R``, ``Right TA``, ``L.Soleus``, ``TibAnt_r``), as the map file describes.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.resources import DEFAULT_MUSCLE_MAP
from histact.tables import TIME_TOLERANCE, TimeSeriesTable

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

PathLike = str | os.PathLike[str]


def fold(label: str) -> str:
    """Lower case, with spaces, ``_``, ``-`` and ``.`` deleted (the map's matching rule)."""
    return "".join(c for c in label.lower() if c not in " _-.")


@dataclass(frozen=True)
class MuscleMap:
    """A muscle map: ``muscles`` {paper name with side: model muscle}; ``aliases`` {paper name:
    channel aliases}; ``sides`` {side: (side words, model suffix)}; ``source`` the file."""

    muscles: dict[str, str]
    aliases: dict[str, tuple[str, ...]]
    sides: dict[str, tuple[tuple[str, ...], str]]
    source: str = ""

    def muscle_for_channel(self, label: str) -> str | None:
        """The model muscle a channel label belongs to, or None when it matches no alias.

        Raises :class:`HistactError` when the label matches aliases of two muscles."""
        folded = fold(label)
        found: set[tuple[str, str]] = set()
        for paper, aliases in self.aliases.items():
            for alias in aliases:
                name = fold(alias)
                for words, suffix in self.sides.values():
                    for word in words:
                        side = fold(word)
                        if folded in (name + side, side + name):
                            key = paper + suffix
                            if key in self.muscles:
                                found.add((key, self.muscles[key]))
        muscles = {muscle for _, muscle in found}
        if len(muscles) > 1:
            raise HistactError(
                self.source or None,
                f"EMG channel {label!r} matches several muscles: {', '.join(sorted(muscles))}",
            )
        return muscles.pop() if muscles else None


def load_muscle_map(path: PathLike = DEFAULT_MUSCLE_MAP) -> MuscleMap:
    """Read a muscle map .toml (layout: ``configs/muscle_map.toml``)."""
    path = Path(path)
    if not path.is_file():
        raise HistactError(path, "no such file (a muscle map .toml)")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise HistactError(path, f"is not valid TOML ({error})") from None
    for table in ("paper", "channel_aliases", "sides"):
        if not isinstance(data.get(table), dict) or not data[table]:
            raise HistactError(path, f"has no [{table}] table")
    muscles = {str(k): str(v) for k, v in data["paper"].items()}
    aliases = {}
    for paper, names in data["channel_aliases"].items():
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise HistactError(path, f"[channel_aliases] {paper} must be a list of names")
        aliases[str(paper)] = (str(paper), *names)
    sides = {}
    for side, entry in data["sides"].items():
        if not isinstance(entry, dict) or "words" not in entry or "model_suffix" not in entry:
            raise HistactError(path, f"[sides.{side}] needs words and model_suffix")
        sides[str(side)] = (tuple(str(w) for w in entry["words"]), str(entry["model_suffix"]))
    return MuscleMap(muscles=muscles, aliases=aliases, sides=sides, source=os.fspath(path))


@dataclass(frozen=True, eq=False)
class EmgBounds:
    """Activation bounds of the muscles an EMG file maps to: ``muscles`` (model names),
    ``channels`` (the EMG label of each), ``emg`` (the EMG at the trial's times, frames ×
    muscles), ``lower`` and ``upper`` = clip(emg ∓ band, 0, 1); ``unmapped`` the EMG columns
    that map to no muscle; ``band`` the half-width."""

    muscles: tuple[str, ...]
    channels: tuple[str, ...]
    emg: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    unmapped: tuple[str, ...]
    band: float


def emg_activation_bounds(
    emg: TimeSeriesTable,
    time,
    muscle_map: MuscleMap,
    model_muscles,
    *,
    band: float = 0.10,
    emg_source: PathLike | None = None,
    model_name: str = "",
) -> EmgBounds:
    """Bounds ``[max(0, e − band), min(1, e + band)]`` at ``time`` for every muscle that an
    EMG channel maps to, the EMG (normalized to [0, 1]) interpolated linearly in time.

    Errors (:class:`HistactError`): a muscle of the map that the model does not have (the map
    is for another model), no channel that maps to a muscle, two channels for one muscle, EMG
    that does not cover the trial's time span, non-finite EMG inside it, a negative band.
    """
    source = None if emg_source is None else os.fspath(emg_source)
    if not np.isfinite(band) or band < 0:
        raise HistactError(None, f"the EMG band must be a non-negative number, not {band!r}")
    model_muscles = tuple(model_muscles)
    absent = [
        f"{muscle} ({paper})"
        for paper, muscle in muscle_map.muscles.items()
        if muscle not in model_muscles
    ]
    if absent:
        where = f" {model_name!r}" if model_name else ""
        raise HistactError(
            muscle_map.source or None,
            f"muscle(s) {', '.join(absent)} named in the map are not muscles of the model{where}",
        )
    channels: dict[str, str] = {}
    unmapped = []
    for label in emg.labels:
        muscle = muscle_map.muscle_for_channel(label)
        if muscle is None:
            unmapped.append(label)
        elif muscle in channels:
            raise HistactError(
                source,
                f"channels {channels[muscle]!r} and {label!r} both map to muscle {muscle}",
            )
        else:
            channels[muscle] = label
    if not channels:
        raise HistactError(
            source,
            f"no EMG channel maps to a muscle through {Path(muscle_map.source).name or 'the map'}"
            f" (columns: {', '.join(emg.labels) or 'none'})",
        )
    time = np.asarray(time, dtype=float)
    emg_time = np.asarray(emg.time, dtype=float)
    if emg_time.size < 2 or np.any(np.diff(emg_time) <= 0):
        raise HistactError(source, "EMG times must be strictly increasing (two or more rows)")
    if emg_time[0] > time[0] + TIME_TOLERANCE or emg_time[-1] < time[-1] - TIME_TOLERANCE:
        raise HistactError(
            source,
            f"EMG covers {emg_time[0]:g}–{emg_time[-1]:g} s but the trial runs "
            f"{time[0]:g}–{time[-1]:g} s",
        )
    muscles = tuple(m for m in model_muscles if m in channels)
    values = np.empty((time.size, len(muscles)))
    for j, muscle in enumerate(muscles):
        column = emg.column(channels[muscle])
        inside = (emg_time >= time[0] - 1e-9) & (emg_time <= time[-1] + 1e-9)
        neighbours = np.flatnonzero(inside)
        span = (
            slice(max(neighbours.min() - 1, 0), neighbours.max() + 2)
            if neighbours.size
            else slice(None)
        )
        if not np.all(np.isfinite(column[span])):
            raise HistactError(
                source, f"EMG channel {channels[muscle]!r} has missing values within the trial"
            )
        values[:, j] = np.interp(time, emg_time, column)
    lower = np.clip(values - band, 0.0, 1.0)
    upper = np.clip(values + band, 0.0, 1.0)
    return EmgBounds(
        muscles=muscles,
        channels=tuple(channels[m] for m in muscles),
        emg=values,
        lower=lower,
        upper=upper,
        unmapped=tuple(unmapped),
        band=float(band),
    )
