"""Hill-type muscle-tendon units of the seeds: named parts, forward simulation, inverse activation.

- :mod:`histact.muscle.parts`: force-length, force-velocity, passive, series, activation
  dynamics, force-frequency and history parts, each with its published parameters;
- :mod:`histact.muscle.model`: :class:`MuscleTendonUnit`, the composition;
- :mod:`histact.muscle.variants`: Thelen 2003 (OpenSim; also from an .osim model's muscle),
  McGowan 2010 cat soleus, van Ingen Schenau 1988 rat EDL, Sandercock & Heckman 1997 cat
  soleus, Aplysia I1/I3;
- :mod:`histact.muscle.simulation`: RK4 and ``solve_ivp`` forward simulation, inverse activation;
- :mod:`histact.muscle.validation`: the checks of ``histact validate seeds``.
"""

from histact.muscle.model import MuscleTendonUnit, Snapshot
from histact.muscle.simulation import (
    InverseActivationResult,
    SimulationResult,
    inverse_activation,
    simulate,
)
from histact.muscle.variants import (
    aplysia_i1i3,
    mcgowan2010_cat_soleus,
    sandercock_heckman_1997,
    thelen2003,
    thelen2003_from_osim,
    van_ingen_schenau_1988,
)

__all__ = [
    "InverseActivationResult",
    "MuscleTendonUnit",
    "SimulationResult",
    "Snapshot",
    "aplysia_i1i3",
    "inverse_activation",
    "mcgowan2010_cat_soleus",
    "sandercock_heckman_1997",
    "simulate",
    "thelen2003",
    "thelen2003_from_osim",
    "van_ingen_schenau_1988",
]
