"""Import: a C3D trial (markers, force plates, analog channels) as the OpenSim files the
pipeline reads, as OpenSim 4's C3DFileAdapter reads it (:mod:`histact.io.c3d`,
:mod:`histact.importer`).

Writes ``markers.trc`` (metres), ``grf.mot`` (per plate n: ``n_ground_force_v*`` N,
``n_ground_force_p*`` the centre of pressure in m, ``n_ground_torque_*`` the free moment in N·m,
at the analog rate), ``grf.xml`` (OpenSim ExternalLoads, only for measured loads: see
:mod:`histact.importer`), ``analog.sto`` (every
analog channel, raw, in the C3D's units) and ``trial.json`` (the record: rates, units, labels,
plates, rotation, the source file).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from histact.settings import Settings, setting

PathLike = str | os.PathLike[str]
ROTATIONS = ("vicon", "lab")  # histact.frames.ROTATIONS


@dataclass(frozen=True)
class ImportSettings(Settings):
    """How a C3D trial is read."""

    section = "import"

    frame: str = setting(
        "model",
        "model: rotate the lab frame into OpenSim's Y-up model frame with --rotation; lab: keep "
        "the C3D's lab frame",
        choices=("model", "lab"),
    )
    rotation: str = setting(
        "vicon",
        "lab-to-model rotation for --frame model: vicon = Vicon/Qualisys Z-up to OpenSim Y-up, "
        "lab (x, y, z) -> model (x, z, -y); lab = none",
        choices=ROTATIONS,
    )
    unloaded_below_n: float = setting(
        20.0,
        "vertical force at or below which a plate counts as unloaded (its centre of pressure "
        "and free moment are then written as 0)",
        unit="N",
        minimum=0.0,
        option="--unloaded-below",
        metavar="NEWTONS",
    )
    plate_offset_window: tuple[float, float] | None = setting(
        None,
        "zero the plates' offsets: subtract each plate's mean force and moment over this "
        "window, where it must be unloaded, from the whole trial",
        unit="s",
        option="--zero-plates",
        metavar=("A", "B"),
        none="kept as measured (OpenSim)",
    )


@dataclass(frozen=True)
class ImportResult:
    """The imported trial (:class:`histact.importer.ImportedTrial` as ``imported``)."""

    imported: Any
    settings: ImportSettings

    @property
    def markers(self):
        return self.imported.markers

    @property
    def analog(self):
        return self.imported.analog

    @property
    def grf(self):
        return self.imported.grf

    @property
    def warnings(self) -> tuple[str, ...]:
        return tuple(self.imported.trial.warnings)

    def write(self, directory: PathLike) -> list[Path]:
        """The five files into ``directory``, all or none."""
        from histact.importer import write_imported_trial

        return write_imported_trial(directory, self.imported)


def run(
    c3d: PathLike, settings: ImportSettings = ImportSettings(), measured_loads: Any = None
) -> ImportResult:
    """Read ``c3d`` and build the OpenSim tables and the record (nothing written).
    ``measured_loads``: non-plate loads from analog channels, a spec .toml path or
    :class:`~histact.measured_loads.MeasuredLoad` s (:mod:`histact.measured_loads`)."""
    from histact.importer import import_trial
    from histact.io.c3d import read_c3d
    from histact.measured_loads import read_measured_loads

    trial = read_c3d(
        c3d,
        frame=settings.frame,
        rotation=settings.rotation,
        unloaded_below_newtons=settings.unloaded_below_n,
        offset_window=settings.plate_offset_window,
    )
    if isinstance(measured_loads, str | os.PathLike):
        measured_loads = read_measured_loads(measured_loads)
    imported = import_trial(trial, measured_loads=tuple(measured_loads or ()))
    imported.record["settings"] = settings.to_dict()
    return ImportResult(imported, settings)


__all__ = ["ImportResult", "ImportSettings", "run"]
