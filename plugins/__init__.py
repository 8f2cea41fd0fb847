"""History plug-ins (force depression and enhancement) and their API.

``histact.plugins.base`` holds the interface (:class:`~histact.plugins.base.HistoryPlugin`,
:class:`~histact.plugins.base.Parameter`, :class:`~histact.plugins.base.HistoryResult`) and
the registry (:func:`~histact.plugins.base.available_plugins`,
:func:`~histact.plugins.base.get_plugin`; third parties use the entry-point group
``histact.plugins``). Built-ins: :mod:`histact.plugins.kosterina2013` and
:mod:`histact.plugins.mcgowan2010` (the force-depression law it applies lives in the core,
:mod:`histact.muscle.depression`, where forward simulations use it too).
"""

from histact.plugins.base import (
    ENTRY_POINT_GROUP,
    HistoryPlugin,
    HistoryResult,
    Parameter,
    ParameterValues,
    available_plugins,
    get_plugin,
    register,
)

__all__ = [
    "ENTRY_POINT_GROUP",
    "HistoryPlugin",
    "HistoryResult",
    "Parameter",
    "ParameterValues",
    "available_plugins",
    "get_plugin",
    "register",
]
