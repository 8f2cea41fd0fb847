"""Measured non-plate loads: an external force from analog channels (a flywheel strap's load
cell, a hand-held weight), applied as an OpenSim ``ExternalForce``.

A load is described by a small spec (:class:`MeasuredLoad`; in a TOML file, one ``[[load]]``
table each, read by :func:`read_measured_loads`)::

    [[load]]
    name = "strap"              # column prefix and ExternalForce name
    channels = ["LoadCell"]     # 1 channel: the magnitude along `direction`; 3: x, y, z
    scale = 250.0               # N per channel unit (e.g. N/V); default 1
    offset = 0.012              # channel value at zero force, subtracted first; default 0
    direction = [0, 0, 1]       # for one channel: the force's direction (normalized)
    frame = "body"              # "body": direction fixed in `body`; "lab": in the C3D's lab
    body = "tibia_r"            # the body the force acts on
    point = [0.0, -0.3, 0.05]   # m, the point of application in `body`'s frame

The force at each analog sample is ``scale · (channel − offset)`` (times ``direction`` for one
channel). In ``frame = "lab"`` it is a vector in the C3D's lab axes, rotated into the model's
ground as the trial is (:class:`histact.frames.LabToModel`, as the plates). Import writes, at
the analog rate, columns ``<name>_load_v{x,y,z}`` (N) and ``<name>_load_p{x,y,z}`` (the point,
m, constant) beside the plates in grf.mot, and an ExternalForce ``<name>`` in grf.xml:
``applied_to_body = body``, ``point_expressed_in_body = body``, ``force_expressed_in_body =
body`` (frame "body") or ``ground`` (frame "lab"), no torque. OpenSim's ``ExternalForce``
(``computeForce``: the force re-expressed in ground, applied at the point) reproduces it, and
so does :func:`histact.algorithms.inverse_dynamics.external_body_wrenches`. The columns are not
named ``*force_v*``, so ``--loads auto`` never takes them for a plate.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from histact.errors import HistactError
from histact.io.external_loads import ExternalForce
from histact.io.toml_file import read_toml

#: Frames a load's direction may be given in.
FRAMES = ("body", "lab")
#: Column suffixes of a measured load's force and point (after ``<name>_``).
FORCE_SUFFIX = "load_v"
POINT_SUFFIX = "load_p"


@dataclass(frozen=True)
class MeasuredLoad:
    """One measured load (see the module docstring for each field)."""

    name: str
    body: str
    channels: tuple[str, ...]
    scale: float = 1.0
    offset: float = 0.0
    direction: tuple[float, float, float] | None = None
    frame: str = "lab"
    point: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        problems = []
        if not self.name or any(c.isspace() for c in self.name):
            problems.append("name must be a non-empty word")
        if len(self.channels) not in (1, 3):
            problems.append("channels must list 1 channel (with direction) or 3 (x, y, z)")
        if len(self.channels) == 1 and (
            self.direction is None or not np.linalg.norm(self.direction) > 0
        ):
            problems.append("one channel needs a nonzero direction")
        if len(self.channels) == 3 and self.direction is not None:
            problems.append("three channels are a vector: give no direction")
        if self.frame not in FRAMES:
            problems.append(f"frame must be one of {', '.join(FRAMES)}")
        if not (np.isfinite(self.scale) and np.isfinite(self.offset)):
            problems.append("scale and offset must be finite numbers")
        if len(self.point) != 3 or not np.all(np.isfinite(self.point)):
            problems.append("point must be 3 finite numbers (m)")
        if problems:
            raise HistactError(None, f"measured load {self.name!r}: " + "; ".join(problems))

    @property
    def labels(self) -> tuple[str, ...]:
        """Its data columns: force x, y, z, then point x, y, z."""
        return tuple(f"{self.name}_{FORCE_SUFFIX}{a}" for a in "xyz") + tuple(
            f"{self.name}_{POINT_SUFFIX}{a}" for a in "xyz"
        )

    def external_force(self) -> ExternalForce:
        """The OpenSim ExternalForce that applies it from its columns."""
        return ExternalForce(
            name=self.name,
            applied_to_body=self.body,
            force_identifier=f"{self.name}_{FORCE_SUFFIX}",
            point_identifier=f"{self.name}_{POINT_SUFFIX}",
            force_expressed_in_body=self.body if self.frame == "body" else "ground",
            point_expressed_in_body=self.body,
        )

    def record(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "body": self.body,
            "channels": list(self.channels),
            "scale_n_per_unit": self.scale,
            "offset": self.offset,
            "direction": None if self.direction is None else list(self.direction),
            "frame": self.frame,
            "point_in_body_m": list(self.point),
            "columns": list(self.labels),
        }


def read_measured_loads(path: str | os.PathLike[str]) -> tuple[MeasuredLoad, ...]:
    """The ``[[load]]`` entries of a TOML spec (the module docstring's layout)."""
    path = Path(path)
    data = read_toml(path, "a measured-loads .toml")
    entries = data.get("load")
    if not isinstance(entries, list) or not entries:
        raise HistactError(path, "has no [[load]] entries")
    known = {"name", "body", "channels", "scale", "offset", "direction", "frame", "point"}
    loads = []
    for number, entry in enumerate(entries, start=1):
        unknown = sorted(set(entry) - known)
        missing = [key for key in ("name", "body", "channels") if key not in entry]
        if unknown or missing:
            what = [f"unknown key(s) {', '.join(unknown)}"] if unknown else []
            what += [f"missing {', '.join(missing)}"] if missing else []
            raise HistactError(path, f"load {number}: {'; '.join(what)}")
        channels = entry["channels"]
        channels = [channels] if isinstance(channels, str) else channels
        try:
            loads.append(
                MeasuredLoad(
                    name=str(entry["name"]),
                    body=str(entry["body"]),
                    channels=tuple(str(c) for c in channels),
                    scale=float(entry.get("scale", 1.0)),
                    offset=float(entry.get("offset", 0.0)),
                    direction=None
                    if entry.get("direction") is None
                    else tuple(float(v) for v in entry["direction"]),
                    frame=str(entry.get("frame", "lab")),
                    point=tuple(float(v) for v in entry.get("point", (0.0, 0.0, 0.0))),
                )
            )
        except HistactError as error:
            raise HistactError(path, error.message) from None
        except (TypeError, ValueError) as error:
            raise HistactError(path, f"load {number}: {error}") from None
    names = [load.name for load in loads]
    if len(set(names)) != len(names):
        raise HistactError(path, "two loads have the same name")
    return tuple(loads)


def measured_load_data(
    loads: Sequence[MeasuredLoad], analog_labels, analog_data, rotation, source=None
) -> tuple[tuple[str, ...], np.ndarray]:
    """The loads' columns (:attr:`MeasuredLoad.labels`, samples × 6 each, SI) from the analog
    channels (``analog_data`` samples × ``analog_labels``); ``rotation`` the trial's
    :class:`~histact.frames.LabToModel` (applied to lab-frame forces)."""
    analog_labels = list(analog_labels)
    labels: list[str] = []
    blocks: list[np.ndarray] = []
    for load in loads:
        absent = [c for c in load.channels if c not in analog_labels]
        if absent:
            raise HistactError(
                source,
                f"measured load {load.name!r}: no analog channel {', '.join(absent)} "
                f"(channels: {', '.join(analog_labels) or 'none'})",
            )
        values = analog_data[:, [analog_labels.index(c) for c in load.channels]]
        if not np.all(np.isfinite(values)):
            raise HistactError(source, f"measured load {load.name!r}: its channels hold NaN")
        force = load.scale * (values - load.offset)
        if load.direction is not None:
            unit = np.asarray(load.direction, dtype=float)
            force = force * (unit / np.linalg.norm(unit))
        if load.frame == "lab":
            force = rotation.apply(force)
        point = np.broadcast_to(np.asarray(load.point, dtype=float), force.shape)
        labels += load.labels
        blocks += [force, point]
    data = np.hstack(blocks) if blocks else np.zeros((len(analog_data), 0))
    return tuple(labels), data
