"""Every option of the synthetic-subject generator, with its default, unit and check, in one
frozen dataclass: :class:`SubjectsSettings`.

The command line ``histact subjects`` reads its options from the fields (name ``k_hist`` is
option ``--k-hist``; ``metadata["help"]``, ``["unit"]``, ``["metavar"]``, ``["choices"]``);
:meth:`SubjectsSettings.__post_init__` refuses values no part of the generator could use, with
a :class:`~histact.errors.HistactError` naming the option.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.errors import HistactError
from histact.settings import Settings, setting

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: The truths the generator knows: no history effect, seed 001's, seed 000's.
TRUTHS = ("history", "plain", "mcgowan")
#: The trials only the pilot subject does (seed 001's pilot study: slow and fast squats,
#: unloaded and with 2 × 20 kg); their specs are in histact.subjects.synthetic.PROTOCOL.
PILOT_TRIALS = ("squat_slow_01", "squat_fast_01", "squat_slow_loaded_01", "squat_fast_loaded_01")


@dataclass(frozen=True)
class SubjectsSettings(Settings):
    """What ``histact subjects`` makes (see :mod:`histact.subjects.synthetic`): the synthetic
    subjects' stage settings (:mod:`histact.stages.subjects`). The study makes its synthetic
    subjects with ``subjects`` and ``seed`` from its ``[subjects]`` table and these defaults."""

    section = "synthetic"

    subjects: int = setting(
        7, "number of subjects (the cohort size of Kosterina et al. 2013)", metavar="N", minimum=1
    )
    seed: int = setting(0, "random seed: the same seed gives the same bytes", metavar="S")
    truth: str = setting(
        "history",
        "the muscles' truth: 'history' (Kosterina et al. 2013, Eqs. 4-7: dF = K_hist*W*A, "
        "compensated by the activation with balance c), 'plain' (no history effect), 'mcgowan' "
        "(the shortening-induced depression of McGowan et al. 2010, a truth the Kosterina "
        "plug-in does not model)",
        choices=TRUTHS,
    )
    k_hist: float = setting(
        10.0,
        "history coefficient of every muscle for --truth history (Kosterina et al. 2013: 10 1/m)",
        unit="1/m",
        metavar="K",
        minimum=0.0,
    )
    k_hist_file: str = setting(
        "",
        "a TOML file of per-muscle K_hist: 'default = K' and a [muscles] table "
        "(model names, e.g. soleus_r = 12.0, or without the side suffix for both sides)",
        metavar="F.toml",
    )
    c: float = setting(
        1.0,
        "share of the history effect the activation compensates (Kosterina et al. 2013, Eq. 7; "
        "1 = all, as the paper assumed)",
        metavar="C",
        minimum=0.0,
        maximum=1.0,
    )
    emg_noise: float = setting(
        0.01,
        "RMS of each EMG channel's noise floor, as a fraction of its EMG RMS at full "
        "activation; the mains hum's amplitude is the same fraction",
        metavar="LEVEL",
        minimum=0.0,
    )
    emd_ms: float = setting(
        40.0,
        "electromechanical delay: the EMG leads the excitation that drives the muscle by it",
        unit="ms",
        metavar="MS",
        minimum=0.0,
        maximum=200.0,
    )
    crosstalk: float = setting(
        0.10,
        "amplitude share of a neighbour muscle's EMG in each channel (Sol in MedGas, MedGas in "
        "Sol, Sol in TibAnt, vastus in RecFem)",
        metavar="F",
        minimum=0.0,
        maximum=1.0,
    )
    marker_noise_mm: float = setting(
        1.0,
        "soft-tissue noise of the markers: RMS of each marker's smooth (below 2 Hz) 3-D "
        "displacement from its place on the model",
        unit="mm",
        metavar="MM",
        minimum=0.0,
    )
    marker_gap_s: float = setting(
        0.0,
        "length of one gap (marker not seen) in one marker of each movement trial; 0: none",
        unit="s",
        metavar="S",
        minimum=0.0,
        maximum=2.0,
    )
    pilot: int = setting(
        1,
        "the subject (1-based) who also does the pilot's slow and fast squats, unloaded and "
        "with 2 x 20 kg at the shoulders (0: nobody)",
        metavar="N",
        minimum=0,
    )
    workers: int = setting(
        0,
        "processes that generate subjects in parallel (0: one per CPU, at most one per "
        "subject; 1: in this process)",
        metavar="N",
        minimum=0,
    )

    def check(self) -> None:
        if self.k_hist_file and not Path(self.k_hist_file).is_file():
            raise HistactError(self.k_hist_file, "no such file (--k-hist-file)")

    def record(self) -> dict[str, Any]:
        """Every field that changes what is made, as ``truth.json`` and ``subjects.json``
        record them (not ``workers``: how many processes make it changes no byte)."""
        record = self.to_dict()
        del record["workers"]
        return record

    def k_hist_per_muscle(self, muscles: Sequence[str]) -> dict[str, float]:
        """K_hist (1/m) of each model muscle: ``k_hist``, or the file's values."""
        if not self.k_hist_file:
            return {muscle: self.k_hist for muscle in muscles}
        return read_k_hist_file(self.k_hist_file, muscles, self.k_hist)


def read_k_hist_file(path, muscles: Sequence[str], default: float) -> dict[str, float]:
    """Per-muscle K_hist from ``path``: ``default = K`` (else ``default``) and ``[muscles]``
    with model names (``soleus_r``) or names without the side suffix (``soleus``: both)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise HistactError(path, f"cannot be read as TOML ({error})") from None
    unknown = sorted(set(data) - {"default", "muscles"})
    if unknown:
        raise HistactError(path, f"unknown key(s) {', '.join(unknown)} (default, [muscles])")
    base = _k_value(path, "default", data.get("default", default))
    table = data.get("muscles", {})
    if not isinstance(table, Mapping):
        raise HistactError(path, "[muscles] must be a table of muscle = K_hist")
    values = {muscle: base for muscle in muscles}
    for name, value in table.items():
        targets = [name] if name in values else [m for m in muscles if m.rsplit("_", 1)[0] == name]
        if not targets:
            raise HistactError(path, f"{name!r} is no muscle of the model (nor one without side)")
        for muscle in targets:
            values[muscle] = _k_value(path, f"muscles.{name}", value)
    return values


def _k_value(path, key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise HistactError(path, f"{key} must be a number (1/m), not {value!r}")
    if value < 0:
        raise HistactError(path, f"{key} must be >= 0, not {value!r}")
    return float(value)


__all__ = ["PILOT_TRIALS", "TRUTHS", "SubjectsSettings", "read_k_hist_file"]
