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

import importlib

#: Each public name and the submodule it lives in, imported on first use (PEP 562): importing
#: the package (as the history plug-ins do, for :mod:`histact.muscle.depression`) does not load
#: the forward simulation and SciPy's integrators.
_SUBMODULE = {
    "MuscleTendonUnit": "model",
    "Snapshot": "model",
    "InverseActivationResult": "simulation",
    "SimulationResult": "simulation",
    "inverse_activation": "simulation",
    "simulate": "simulation",
    "aplysia_i1i3": "variants",
    "mcgowan2010_cat_soleus": "variants",
    "sandercock_heckman_1997": "variants",
    "thelen2003": "variants",
    "thelen2003_from_osim": "variants",
    "van_ingen_schenau_1988": "variants",
}


def __getattr__(name: str):
    if name not in _SUBMODULE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_SUBMODULE[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_SUBMODULE])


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
