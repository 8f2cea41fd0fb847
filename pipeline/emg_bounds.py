"""Activation bounds from EMG: each mapped muscle's activation kept within its EMG ± a band.

Kosterina et al. (2013, seed 001) section 2.3: "The range of the activations was outlined as
filtered normalized EMG signal ±10% of its maximum value" — with EMG normalized to [0, 1]
(section 2.2) that is ``[e − 0.10, e + 0.10]``, here intersected with ``[0, 1]``.

Which muscle an EMG channel belongs to comes from a muscle map (``configs/muscle_map.toml``):
``[paper]`` maps the paper's names with a side suffix (``TibAnt_r``) to model muscles (a
name, or a list of the names the muscle has in different models, ``["med_gas_r", "gasmed_r"]``:
:meth:`MuscleMap.for_model` takes the first one a model has), ``[channel_aliases]`` lists
the channel names of each paper muscle, and ``[sides]`` the side
words and the model's side suffixes. A channel label is folded to lower case with spaces,
``_``, ``-`` and ``.`` deleted, and (:meth:`MuscleMap.muscle_for_channel`)

1. is a model muscle when it is one's name (identity: ``soleus_r``, ``Soleus R``), among the
   map's muscles and those of the model where the caller gives them;
2. matches an alias with a side word before or after it (``R_TA``, ``TA_R``, ``Right TA``,
   ``L.Soleus``, ``TibAnt_r``), as the map file describes;
3. without a side word (``TA``, ``Soleus``), matches an alias on the side the map states
   (top-level ``side = "right"``) or the caller passes (``side=``); without one it maps to
   nothing;
4. matching none of these, is tried again as the channel's name without a device before
   its first ``.``, a channel number after a ``:`` or an ``EMG`` word before or after it
   (:func:`channel_name_parts`: ``Voltage.R_TA``, ``R TIBIALIS ANTERIOR: EMG 1``,
   ``EMG_R_TA``).

Sides are named ``r``/``l`` or ``right``/``left`` (any case): a ``[sides.<name>]`` table may
omit ``words`` and ``model_suffix`` for those names (``["r", "right"]`` and ``_r``, ``["l",
"left"]`` and ``_l``); :func:`resolve_sides` turns sides given by a user (``r``, ``right``,
``L``) into the labels of the map's paper muscles (``r`` for ``TibAnt_r``).
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.toml_file import read_toml
from histact.resources import DEFAULT_MUSCLE_MAP
from histact.tables import TIME_TOLERANCE, TimeSeriesTable

PathLike = str | os.PathLike[str]


#: Side names known without a [sides] entry: their words and model suffix.
KNOWN_SIDES: dict[str, tuple[tuple[str, ...], str]] = {
    "right": (("r", "right"), "_r"),
    "left": (("l", "left"), "_l"),
}
_SIDE_NAMES = {"r": "right", "right": "right", "l": "left", "left": "left"}


@functools.lru_cache(maxsize=8192)
def fold(label: str) -> str:
    """Lower case, with spaces, ``_``, ``-`` and ``.`` deleted (the map's matching rule);
    remembered (a trial's channels are matched against every muscle of the map and model)."""
    return "".join(c for c in label.lower() if c not in " _-.")


#: A word labs put before or after an EMG channel's muscle (``EMG_R_TA``, ``R TA EMG``).
_EMG_WORD = re.compile(r"^emg[\s_\-.]+|[\s_\-.]+emg$", re.IGNORECASE)


def channel_name_parts(label: str) -> tuple[str, ...]:
    """``label``, then the channel's name without a device before the first ``.`` (Vicon
    Nexus writes ``<device output>.<channel>``: ``Voltage.R_TA``), without a channel number
    after the last ``:`` (Delsys: ``R TIBIALIS ANTERIOR: EMG 1``) and without an ``EMG`` word
    before or after it (``EMG_R_TA``), where they have one: the names a muscle map is tried
    with, in order."""
    parts = [label]
    head, colon, _ = label.rpartition(":")
    if colon and head.strip():
        parts.append(head.strip())
    for name in list(parts):
        device, dot, channel = name.partition(".")
        if dot and device.strip() and channel.strip():
            parts.append(channel.strip())
    for name in list(parts):
        bare = _EMG_WORD.sub("", name).strip()
        if bare and bare != name:
            parts.append(bare)
    return tuple(dict.fromkeys(parts))


@dataclass(frozen=True)
class MuscleMap:
    """A muscle map: ``muscles`` {paper name with side: model muscle}; ``aliases`` {paper name:
    channel aliases}; ``sides`` {side: (side words, model suffix)}; ``source`` the file."""

    muscles: dict[str, str]
    aliases: dict[str, tuple[str, ...]]
    sides: dict[str, tuple[tuple[str, ...], str]]
    source: str = ""
    side: str | None = None  # the side of channels without a side word (a key of ``sides``)
    #: {paper name with side: the model muscle names it may have, in order}; ``muscles`` holds
    #: the one chosen (the first, or the first a model has: :meth:`for_model`).
    candidates: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def for_model(self, model_muscles) -> MuscleMap:
        """This map for a model with muscles ``model_muscles``: each paper muscle the first of
        its candidate names the model has, or else the one model muscle whose name is a
        candidate's but for case, ``_``, ``-``, ``.`` and spaces (:func:`fold`: ``MED_GAS_R``,
        ``med-gas-r``); the first candidate where it has none, for
        :func:`emg_activation_bounds` to report. The map itself where nothing changes."""
        chosen = {
            paper: self._model_name(paper, model_muscles) or muscle
            for paper, muscle in self.muscles.items()
        }
        return self if chosen == self.muscles else replace(self, muscles=chosen)

    def _model_name(self, paper: str, model_muscles) -> str | None:
        """The model's name of ``paper`` (:meth:`for_model`), or None."""
        names = tuple(model_muscles)
        options = self.candidates.get(paper) or (self.muscles[paper],)
        known = set(names)
        for option in options:
            if option in known:
                return option
        for option in options:
            alike = [m for m in names if fold(m) == fold(option)]
            if len(alike) == 1:
                return alike[0]
        return None

    def absent_from(self, model_muscles) -> list[str]:
        """The paper muscles none of whose candidate names is a muscle of ``model_muscles``,
        each as ``"med_gas_r/gasmed_r (MedGas_r)"``, with the model's muscles that look like
        it where it has some (:meth:`look_alikes`)."""
        names = tuple(model_muscles)
        absent = []
        for paper, muscle in self.muscles.items():
            options = self.candidates.get(paper) or (muscle,)
            if self._model_name(paper, names) is not None:
                continue
            alike = self.look_alikes(paper, names)
            hint = f"; the model has {', '.join(alike)}" if alike else ""
            absent.append(f"{'/'.join(options)} ({paper}{hint})")
        return absent

    def look_alikes(self, paper: str, model_muscles) -> tuple[str, ...]:
        """The muscles of ``model_muscles`` on ``paper``'s side (its model suffix) whose folded
        names hold the first three letters of each word of the paper name (``MedGas_r``:
        "med" and "gas", as in ``gastrocnemius_med_r``), at most three."""
        base, suffix = paper, ""
        for _, side_suffix in self.sides.values():
            if side_suffix and paper.endswith(side_suffix):
                base, suffix = paper[: -len(side_suffix)], side_suffix
                break
        words = re.findall(r"[A-Z][a-z]*|[a-z]+", base) or [base]
        stems = [w[:3].lower() for w in words if w]
        return tuple(
            m for m in model_muscles
            if m.endswith(suffix) and all(stem in fold(m) for stem in stems)
        )[:3]  # fmt: skip

    def side_named(self, side: str) -> str:
        """The key of ``sides`` a user's side means: the key itself, one of its words, its
        model suffix, or r/l/right/left (any case). HistactError when none."""
        wanted = fold(side)
        for key, (words, suffix) in self.sides.items():
            names = {fold(key), fold(suffix), *(fold(w) for w in words)}
            if wanted in names or _SIDE_NAMES.get(fold(key)) == _SIDE_NAMES.get(wanted, "?"):
                return key
        known = ", ".join(f"{k} ({'/'.join(w)})" for k, (w, _) in self.sides.items())
        raise HistactError(
            self.source or None, f"side {side!r} is not a side of the muscle map: {known}"
        )

    def muscle_for_channel(
        self, label: str, *, model_muscles=(), side: str | None = None
    ) -> str | None:
        """The model muscle a channel label belongs to, or None when it matches none (see the
        module docstring: identity with the map's muscles and ``model_muscles``, an alias with
        a side word, an alias alone on ``side`` or the map's own side).

        A label that matches nothing is tried again without what acquisition systems put
        around a channel's name (:func:`channel_name_parts`): a device before the first ``.``
        (Vicon Nexus: ``Voltage.R_TA``), a channel number after a ``:`` (Delsys: ``R
        TIBIALIS ANTERIOR: EMG 1``) or an ``EMG`` word before or after it (``EMG_R_TA``).

        Raises :class:`HistactError` when the label matches two muscles, or ``side`` is not a
        side of the map."""
        for part in channel_name_parts(label):
            muscle = self._muscle_for_label(part, model_muscles, side)
            if muscle is not None:
                return muscle
        return None

    def _muscle_for_label(self, label: str, model_muscles, side: str | None) -> str | None:
        """:meth:`muscle_for_channel` of the label as it is."""
        folded = fold(label)
        found: set[tuple[str, str]] = set()
        for muscle in (*self.muscles.values(), *model_muscles):
            if folded == fold(muscle):
                found.add((muscle, muscle))
        side = side if side is not None else self.side
        sideless_suffix = self.sides[self.side_named(side)][1] if side is not None else None
        for paper, aliases in self.aliases.items():
            for alias in aliases:
                name = fold(alias)
                matches = [
                    suffix
                    for words, suffix in self.sides.values()
                    for word in words
                    if folded in (name + fold(word), fold(word) + name)
                ]
                if folded == name and sideless_suffix is not None:
                    matches.append(sideless_suffix)
                for suffix in matches:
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
    data = read_toml(path, "a muscle map .toml")
    for table in ("paper", "channel_aliases", "sides"):
        if not isinstance(data.get(table), dict) or not data[table]:
            raise HistactError(path, f"has no [{table}] table")
    candidates = {}
    for paper, names in data["paper"].items():
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
            raise HistactError(
                path, f"[paper] {paper} must be a model muscle's name or a list of names"
            )
        candidates[str(paper)] = tuple(dict.fromkeys(str(n) for n in names))
    muscles = {paper: names[0] for paper, names in candidates.items()}
    aliases = {}
    for paper, names in data["channel_aliases"].items():
        if isinstance(names, str):
            names = [names]
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise HistactError(path, f"[channel_aliases] {paper} must be a list of names")
        aliases[str(paper)] = (str(paper), *names)
    sides = {}
    for side, entry in data["sides"].items():
        known = KNOWN_SIDES.get(_SIDE_NAMES.get(fold(str(side)), ""))
        if not isinstance(entry, dict) or (
            known is None and ("words" not in entry or "model_suffix" not in entry)
        ):
            raise HistactError(
                path,
                f"[sides.{side}] needs words and model_suffix (they may be left out only for "
                "sides named r, l, right or left)",
            )
        words = entry.get("words", known[0] if known else ())
        suffix = entry.get("model_suffix", known[1] if known else "")
        sides[str(side)] = (tuple(str(w) for w in words), str(suffix))
    muscle_map = MuscleMap(muscles=muscles, aliases=aliases, sides=sides, source=os.fspath(path),
                           candidates=candidates)  # fmt: skip
    side = data.get("side")
    if side is not None:
        if not isinstance(side, str):
            raise HistactError(path, "side must be a side name (r, l, right, left)")
        muscle_map = replace(muscle_map, side=muscle_map.side_named(side))
    return muscle_map


def resolve_sides(muscle_map: MuscleMap, sides) -> tuple[str, ...]:
    """The labels of the map's paper muscles (``r`` in ``TibAnt_r``: the model suffix without
    its leading ``_``) for sides a user names as the map's side keys, their words, their
    suffixes, or r/l/right/left (``("right", "L")`` -> ``("r", "l")``)."""
    return tuple(muscle_map.sides[muscle_map.side_named(s)][1].lstrip("_") for s in sides)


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


def left_out_channels(emg: TimeSeriesTable) -> tuple[str, ...]:
    """The channels of a normalized EMG table that the EMG stage left out (flat or saturated:
    NaN in every sample, :mod:`histact.emg`)."""
    if emg.data.size == 0:
        return ()
    empty = np.isnan(np.asarray(emg.data, dtype=float)).all(axis=0)
    return tuple(label for label, gone in zip(emg.labels, empty, strict=True) if gone)


def check_map_for_model(muscle_map: MuscleMap, model_muscles, model_name: str = "") -> None:
    """HistactError naming the map file when a paper muscle of ``muscle_map`` has none of its
    candidate names among ``model_muscles`` (the map is for another model): which ones, and
    the model's closest muscle names."""
    absent = muscle_map.absent_from(model_muscles)
    if absent:
        where = f" {model_name!r}" if model_name else ""
        raise HistactError(
            muscle_map.source or None,
            f"muscle(s) {'; '.join(absent)} named in the map are not muscles of the "
            f"model{where} (give [paper] the model's names: a name or a list of names)",
        )


def emg_activation_bounds(
    emg: TimeSeriesTable,
    time,
    muscle_map: MuscleMap,
    model_muscles,
    *,
    band: float = 0.10,
    emg_source: PathLike | None = None,
    model_name: str = "",
    side: str | None = None,
) -> EmgBounds:
    """Bounds ``[max(0, e − band), min(1, e + band)]`` at ``time`` for every muscle that an
    EMG channel maps to, the EMG (normalized to [0, 1]) interpolated linearly in time. A channel
    NaN in every sample (left out by the EMG stage: flat or saturated) bounds no muscle.

    Errors (:class:`HistactError`): a muscle of the map that the model does not have (the map
    is for another model), no channel that maps to a muscle, two channels for one muscle, EMG
    that does not cover the trial's time span, non-finite EMG inside it, a negative band.
    Channels named after model muscles map to them; ``side`` (default: the map's) is the side
    of channels without a side word (:meth:`MuscleMap.muscle_for_channel`).
    """
    source = None if emg_source is None else os.fspath(emg_source)
    if not np.isfinite(band) or band < 0:
        raise HistactError(None, f"the EMG band must be a non-negative number, not {band!r}")
    model_muscles = tuple(model_muscles)
    check_map_for_model(muscle_map, model_muscles, model_name)
    muscle_map = muscle_map.for_model(model_muscles)
    channels: dict[str, str] = {}
    unmapped = []
    left_out = left_out_channels(emg)
    for label in emg.labels:
        if label in left_out:
            continue
        muscle = muscle_map.muscle_for_channel(label, model_muscles=model_muscles, side=side)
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
            f" (columns: {', '.join(emg.labels) or 'none'}"
            + (f"; left out, NaN: {', '.join(left_out)}" if left_out else "")
            + ")",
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
