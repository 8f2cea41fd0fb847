"""The muscle table: what static optimization writes and every history plug-in reads.

Contract with static optimization (issue 5)
-------------------------------------------
A static-optimization output directory ``DIR`` holds three OpenSim .sto files with the same
time column (one row per frame, strictly increasing, seconds):

``activation.sto``
    one column per muscle, labelled with the model's muscle name: activation A, in [0, 1].
``force.sto``
    one column per muscle: the muscle-tendon force F* (N) that static optimization asks of the
    muscle, i.e. Kosterina et al. (2013, seed 001) Eq. (1),
    ``F* = (A·F_lv + F_passive)·cos α``, along the tendon.
``muscle_states.sto``
    columns ``<muscle>:<quantity>`` for every muscle of ``activation.sto`` and every quantity
    below (muscle-major order when written here; any order is read):

    ==================  =====  ================================================================
    quantity            unit   meaning
    ==================  =====  ================================================================
    ``fiber_length``    m      fiber length l
    ``fiber_velocity``  m/s    fiber lengthening velocity l̇ (> 0 lengthening, < 0 shortening)
    ``mt_length``       m      muscle-tendon (path) length
    ``mt_velocity``     m/s    muscle-tendon lengthening velocity (> 0 lengthening)
    ``f_lv``            N      F_lv = F_max·f_L(l)·f_V(l̇), the active force at full activation
                               along the fiber (seed 001 Eq. 1)
    ``cos_alpha``       1      cosine of the pennation angle α
    ``passive_force``   N      F_passive(l), the passive fiber force along the fiber
    ==================  =====  ================================================================

    Columns with other quantities are ignored (room for more without breaking readers); a
    missing ``<muscle>:<quantity>`` for any muscle of ``activation.sto`` is an error.

So ``force ≈ (activation·f_lv + passive_force)·cos_alpha`` holds for histact's own static
optimization with its default rigid-tendon fibre states (``[so] fiber_kinematics =
"elastic_tendon"`` records the fibre behind each tendon stretched by ``force`` instead, and
says so in the header of ``muscle_states.sto``; the activation stays the rigid-tendon one);
the plug-ins use only the product ``cos_alpha·f_lv`` (the force one unit of
activation adds along the tendon) to turn a force change into an activation change.

The readers of whole output directories (histact's, and OpenSim's StaticOptimization plus
MuscleAnalysis) are in :mod:`histact.history`; this module holds the table and the
``muscle_states.sto`` layout.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from histact.errors import HistactError
from histact.io.sto import read_sto, write_sto
from histact.tables import TimeSeriesTable

PathLike = str | os.PathLike[str]

# The per-muscle quantities of muscle_states.sto, in the order they are written.
STATE_QUANTITIES: tuple[str, ...] = (
    "fiber_length",
    "fiber_velocity",
    "mt_length",
    "mt_velocity",
    "f_lv",
    "cos_alpha",
    "passive_force",
)
QUANTITY_UNITS: dict[str, str] = {
    "activation": "1",
    "force": "N",
    "fiber_length": "m",
    "fiber_velocity": "m/s",
    "mt_length": "m",
    "mt_velocity": "m/s",
    "f_lv": "N",
    "cos_alpha": "1",
    "passive_force": "N",
}
SEPARATOR = ":"


@dataclass(frozen=True, eq=False)
class MuscleTable:
    """One trial's muscle quantities, every array frames × muscles (SI units).

    ``time`` (s) is 1-D and strictly increasing; ``muscles`` names the columns. ``activation``
    is A, ``force`` the muscle-tendon force F* (N); the other fields are those of
    ``muscle_states.sto`` (see the module docstring). ``source`` names where the table came
    from, for messages.
    """

    time: np.ndarray
    muscles: tuple[str, ...]
    activation: np.ndarray
    force: np.ndarray
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray
    mt_length: np.ndarray
    mt_velocity: np.ndarray
    f_lv: np.ndarray
    cos_alpha: np.ndarray
    passive_force: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        where = self.source or None
        time = np.asarray(self.time, dtype=float)
        if time.ndim != 1 or time.size == 0:
            raise HistactError(where, f"time must be a non-empty 1-D array, got shape {time.shape}")
        if not np.all(np.isfinite(time)):
            raise HistactError(where, "time holds NaN or infinite values")
        if time.size > 1 and np.any(np.diff(time) <= 0):
            index = int(np.flatnonzero(np.diff(time) <= 0)[0])
            raise HistactError(
                where,
                f"time is not strictly increasing at frame {index + 1} "
                f"(t = {float(time[index + 1])!r})",
            )
        muscles = tuple(self.muscles)
        if len(set(muscles)) != len(muscles):
            raise HistactError(where, "muscle names are not unique")
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "muscles", muscles)
        shape = (time.size, len(muscles))
        for name in ("activation", "force", *STATE_QUANTITIES):
            values = np.asarray(getattr(self, name), dtype=float)
            if values.shape != shape:
                raise HistactError(
                    where, f"{name} has shape {values.shape}, expected {shape} (frames × muscles)"
                )
            object.__setattr__(self, name, values)

    @property
    def n_frames(self) -> int:
        return self.time.size

    def quantity(self, name: str) -> np.ndarray:
        """A field by name (``activation``, ``force`` or one of :data:`STATE_QUANTITIES`)."""
        if name not in QUANTITY_UNITS:
            raise KeyError(name)
        return getattr(self, name)

    def to_dataframe(self):
        """A long :class:`pandas.DataFrame`: one row per frame and muscle, a column per
        quantity (``time``, ``muscle``, ``activation``, ``force``, ...; SI units)."""
        import pandas as pd

        n, m = len(self.time), len(self.muscles)
        columns = {"time": np.repeat(self.time, m), "muscle": np.tile(self.muscles, n)}
        for name in QUANTITY_UNITS:
            columns[name] = self.quantity(name).reshape(-1)
        return pd.DataFrame(columns)

    def select(self, muscles: tuple[str, ...] | list[str]) -> MuscleTable:
        """The same trial restricted to (and ordered as) ``muscles``."""
        missing = [m for m in muscles if m not in self.muscles]
        if missing:
            raise HistactError(self.source or None, f"no muscle(s) {', '.join(missing)}")
        columns = [self.muscles.index(m) for m in muscles]
        fields = {name: self.quantity(name)[:, columns] for name in QUANTITY_UNITS}
        return MuscleTable(time=self.time, muscles=tuple(muscles), source=self.source, **fields)


# --------------------------------------------------------------------------- muscle_states.sto


def muscle_states_table(table: MuscleTable) -> TimeSeriesTable:
    """The ``muscle_states.sto`` layout of ``table``: columns ``<muscle>:<quantity>``."""
    labels = tuple(
        f"{muscle}{SEPARATOR}{quantity}"
        for muscle in table.muscles
        for quantity in STATE_QUANTITIES
    )
    stacked = np.stack([table.quantity(q) for q in STATE_QUANTITIES], axis=2)  # f × m × q
    data = stacked.reshape(table.n_frames, len(labels))
    header = {
        "units": "SI; " + ", ".join(f"{q} {QUANTITY_UNITS[q]}" for q in STATE_QUANTITIES),
        "velocity_sign": "positive when lengthening",
    }
    return TimeSeriesTable(
        time=table.time, labels=labels, data=data, name="muscle_states", header=header
    )


def split_muscle_states(
    states: TimeSeriesTable, muscles: tuple[str, ...], path: PathLike
) -> dict[str, np.ndarray]:
    """Each quantity of a ``muscle_states.sto`` table as a frames × ``muscles`` array.

    Raises :class:`HistactError` naming ``path`` for a label that is not
    ``<muscle>:<quantity>`` or a muscle/quantity pair that is missing.
    """
    index: dict[tuple[str, str], int] = {}
    for column, label in enumerate(states.labels):
        muscle, separator, quantity = label.rpartition(SEPARATOR)
        if not separator or not muscle or not quantity:
            raise HistactError(path, f"column {label!r} is not '<muscle>{SEPARATOR}<quantity>'")
        index[(muscle, quantity)] = column
    missing = [
        f"{m}{SEPARATOR}{q}" for m in muscles for q in STATE_QUANTITIES if (m, q) not in index
    ]
    if missing:
        shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
        raise HistactError(path, f"missing {len(missing)} column(s): {shown}")
    extra_muscles = sorted({m for (m, q) in index if q in STATE_QUANTITIES} - set(muscles))
    if extra_muscles:
        raise HistactError(path, f"muscle(s) {', '.join(extra_muscles)} are not in activation.sto")
    return {
        q: states.data[:, [index[(m, q)] for m in muscles]].reshape(states.time.size, len(muscles))
        for q in STATE_QUANTITIES
    }


def write_muscle_table(directory: PathLike, table: MuscleTable) -> None:
    """Write ``activation.sto``, ``force.sto`` and ``muscle_states.sto`` into ``directory``.

    All three tables are built before the first file is written; each file is written
    atomically.
    """
    directory = Path(directory)
    tables = {
        "activation.sto": TimeSeriesTable(
            time=table.time, labels=table.muscles, data=table.activation, name="activation"
        ),
        "force.sto": TimeSeriesTable(
            time=table.time,
            labels=table.muscles,
            data=table.force,
            name="force",
            header={"units": "N"},
        ),
        "muscle_states.sto": muscle_states_table(table),
    }
    for name, sto in tables.items():
        write_sto(directory / name, sto)


#: Beside the three .sto files of a static-optimization directory: their numbers in NumPy's
#: binary format and the SHA-256 of each text file they were written with (:func:`sidecar_writer`).
#: :func:`read_muscle_table` takes the numbers from it when every text file still has its
#: recorded hash (the text files stay what users open and edit; an edited, replaced or
#: missing file makes the reader parse the text, as without a sidecar).
SIDECAR_FILE = "muscle_table.npz"
MUSCLE_TABLE_FILES = ("activation.sto", "force.sto", "muscle_states.sto")


def _file_digest(path: Path) -> str:
    """The SHA-256 of ``path``, read once per process while the file is unchanged
    (:func:`histact.incremental.file_sha256`: a study's history stage has just hashed these
    files for its key)."""
    from histact.incremental import file_sha256

    return file_sha256(path)


def sidecar_writer(table: MuscleTable, texts: dict[str, str]):
    """A writer (for :func:`histact.stages.base.write_files`) of :data:`SIDECAR_FILE`: the
    arrays of ``table`` and the SHA-256 of ``texts`` ({file name: the text written for it},
    :data:`MUSCLE_TABLE_FILES`). The files hold ``table``'s numbers exactly (shortest
    round-trip decimals), so the sidecar's arrays are those parsing the text gives."""
    import hashlib

    digests = {name: hashlib.sha256(texts[name].encode("utf-8")).hexdigest()
               for name in MUSCLE_TABLE_FILES}  # fmt: skip
    arrays = {
        "time": np.asarray(table.time, dtype=float),
        "muscles": np.array(table.muscles, dtype=str),
        "digests": np.array([digests[name] for name in MUSCLE_TABLE_FILES], dtype=str),
        **{q: np.asarray(getattr(table, q), dtype=float) for q in ("activation", "force",
                                                                    *STATE_QUANTITIES)},
    }  # fmt: skip

    def write(path: Path) -> None:
        with open(path, "wb") as handle:
            np.savez(handle, **arrays)

    return write


def _read_sidecar(directory: Path, paths: dict[str, Path]) -> MuscleTable | None:
    """The table of ``directory``'s :data:`SIDECAR_FILE` when its recorded hashes are those of
    the text files ``paths`` now; None otherwise (missing, unreadable or out of date)."""
    path = directory / SIDECAR_FILE
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            recorded = [str(d) for d in data["digests"]]
            current = [_file_digest(paths[name.removesuffix(".sto")])
                       for name in MUSCLE_TABLE_FILES]  # fmt: skip
            if recorded != current:
                return None
            arrays = {key: data[key] for key in data.files if key != "digests"}
    except (OSError, ValueError, KeyError):
        return None
    muscles = tuple(str(m) for m in arrays.pop("muscles"))
    return MuscleTable(muscles=muscles, source=os.fspath(directory), **arrays)


def read_muscle_table(directory: PathLike) -> MuscleTable:
    """Read a static-optimization output directory (the layout in the module docstring); its
    numbers from :data:`SIDECAR_FILE` when that mirrors the text files as they are.

    Raises :class:`HistactError` naming the file for a missing file, muscles that differ
    between files, times that differ between files, and non-finite values.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise HistactError(directory, "not a directory (expected a static-optimization output)")
    paths = {name: directory / f"{name}.sto" for name in ("activation", "force", "muscle_states")}
    for path in paths.values():
        if not path.is_file():
            raise HistactError(
                path,
                "no such file (a static-optimization output directory holds "
                "activation.sto, force.sto and muscle_states.sto)",
            )
    fast = _read_sidecar(directory, paths)
    if fast is not None:
        return fast
    activation = read_sto(paths["activation"])
    force = read_sto(paths["force"])
    states = read_sto(paths["muscle_states"])
    muscles = activation.labels
    if not muscles:
        raise HistactError(paths["activation"], "no muscle columns")
    if set(force.labels) != set(muscles):
        raise HistactError(
            paths["force"], muscle_difference(force.labels, muscles, "activation.sto")
        )
    for path, sto in ((paths["force"], force), (paths["muscle_states"], states)):
        check_same_times(path, sto.time, paths["activation"], activation.time)
    quantities = split_muscle_states(states, muscles, paths["muscle_states"])
    force_data = force.data[:, [force.labels.index(m) for m in muscles]]
    for path, name, values in (
        (paths["activation"], "activation", activation.data),
        (paths["force"], "force", force_data),
        *((paths["muscle_states"], q, v) for q, v in quantities.items()),
    ):
        check_finite(path, name, values, activation.time, muscles)
    return MuscleTable(
        time=activation.time,
        muscles=muscles,
        activation=activation.data,
        force=force_data,
        source=os.fspath(directory),
        **quantities,
    )


# --------------------------------------------------------------------------- checks for readers


def check_same_times(
    path: PathLike, time: np.ndarray, reference_path: PathLike, reference_time: np.ndarray
) -> None:
    """Raise :class:`HistactError` naming ``path`` unless its times equal the reference's.

    Times agree when the row counts are equal and every time differs by at most a thousandth
    of the median frame interval (plus 1e-9 s): files of the same run agree to their printed
    precision, while another run or a resampled file is off by far more.
    """
    if time.shape != reference_time.shape:
        raise HistactError(
            path, f"{time.size} rows, but {Path(reference_path).name} has {reference_time.size}"
        )
    interval = float(np.median(np.diff(reference_time))) if time.size > 1 else 0.0
    tolerance = 1e-9 + 1e-3 * interval
    difference = np.abs(time - reference_time)
    if np.any(difference > tolerance):
        row = int(np.argmax(difference > tolerance))
        raise HistactError(
            path,
            f"times differ from {Path(reference_path).name} at row {row + 1} "
            f"({float(time[row])!r} s vs {float(reference_time[row])!r} s)",
        )


def check_finite(
    path: PathLike, name: str, values: np.ndarray, time: np.ndarray, muscles: tuple[str, ...]
) -> None:
    """Raise :class:`HistactError` naming ``path`` at the first NaN or infinite value."""
    bad = ~np.isfinite(values)
    if bad.any():
        frame, column = (int(i) for i in np.argwhere(bad)[0])
        value, at = float(values[frame, column]), float(time[frame])
        raise HistactError(
            path,
            f"{name} of {muscles[column]} is {value} at t = {at!r} s "
            f"({int(bad.sum())} non-finite value(s))",
        )


def muscle_difference(labels: tuple[str, ...], muscles: tuple[str, ...], other: str) -> str:
    """Message saying which muscles ``labels`` lacks or adds compared with ``muscles``."""
    missing = [m for m in muscles if m not in labels]
    extra = [m for m in labels if m not in muscles]
    parts = []
    if missing:
        parts.append(f"missing muscle(s) {', '.join(missing)}")
    if extra:
        parts.append(f"extra column(s) {', '.join(extra)}")
    return f"muscles differ from {other}: " + "; ".join(parts)
