"""The in-memory tables every reader returns and every writer takes.

Arrays are shaped frames × ...; units are SI (metres, newtons, radians) inside the program.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Times within this of each other are the same instant (s): a data file "covers" a trial when
#: its first and last samples are within this of the trial's ends.
TIME_TOLERANCE = 1e-6


@dataclass(frozen=True)
class TimeSeriesTable:
    """A table of named series over time, as in an OpenSim .sto or .mot file.

    ``data`` is frames × columns. ``in_degrees`` records what the file said about rotational
    columns; readers do not convert (which columns are angles depends on the model), so stages
    that know the model convert with :func:`numpy.deg2rad`. ``header`` keeps every other
    ``key=value`` line of the header, in order, so a round trip loses nothing.
    """

    time: np.ndarray
    labels: tuple[str, ...]
    data: np.ndarray
    name: str = ""
    in_degrees: bool = False
    header: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.shape != (len(self.time), len(self.labels)):
            raise ValueError(
                f"data shape {self.data.shape} does not match "
                f"{len(self.time)} times × {len(self.labels)} labels"
            )

    def column(self, label: str) -> np.ndarray:
        """One series by its label."""
        return self.data[:, self.labels.index(label)]

    def to_dataframe(self):
        """A :class:`pandas.DataFrame`: a column per label, indexed by ``time`` (s)."""
        import pandas as pd

        return pd.DataFrame(
            self.data, index=pd.Index(self.time, name="time"), columns=list(self.labels)
        )


@dataclass(frozen=True)
class MarkerTable:
    """Marker trajectories, as in a .trc file or a C3D's POINT group.

    ``positions`` is frames × markers × 3 in metres; a missing marker is NaN in that frame.
    ``source_units`` is the unit the file used ("mm" or "m"); writers use it by default.
    """

    time: np.ndarray
    frame_numbers: np.ndarray
    labels: tuple[str, ...]
    positions: np.ndarray
    rate: float
    source_units: str = "m"
    header: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        expected = (len(self.time), len(self.labels), 3)
        if self.positions.shape != expected:
            raise ValueError(f"positions shape {self.positions.shape} is not {expected}")

    def marker(self, label: str) -> np.ndarray:
        """One marker's trajectory, frames × 3."""
        return self.positions[:, self.labels.index(label), :]

    def to_dataframe(self):
        """A :class:`pandas.DataFrame` indexed by ``time`` (s), columns (marker, x|y|z) in
        metres."""
        import pandas as pd

        columns = pd.MultiIndex.from_product([list(self.labels), ["x", "y", "z"]])
        return pd.DataFrame(
            self.positions.reshape(len(self.time), -1),
            index=pd.Index(self.time, name="time"),
            columns=columns,
        )
