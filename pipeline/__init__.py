"""histact: muscle activations from motion capture, corrected for muscle history.

The public API (:mod:`histact.api`, see docs/api.md) is available here; its functions import
what they need when called, so ``import histact`` stays fast::

    import histact
    model = histact.load_model("default")
    ik = histact.inverse_kinematics(model, "markers.trc", step_tolerance=1e-6)
    ik.write("out")

Packages: :mod:`histact.io` (OpenSim and C3D files), :mod:`histact.model` (the model engine),
:mod:`histact.algorithms`, :mod:`histact.stages` (each stage's Settings, run and Result),
:mod:`histact.muscle` (the seeds' Hill units), :mod:`histact.plugins` (history plug-ins),
:mod:`histact.evaluation`, :mod:`histact.subjects` (synthetic subjects), :mod:`histact.cli`.
"""

__version__ = "0.1.0"

from histact import api as _api
from histact.api import *  # noqa: F403
from histact.errors import HistactError

__all__ = ["HistactError", "__version__", *_api.__all__]
