"""histact's own data files (the ``histact.configs`` package data), found through
:mod:`importlib.resources`, never through the source tree's location: the default model, the
muscle map, the scale setups and the default study config work the same from a checkout, an
editable install and a wheel.
"""

from __future__ import annotations

import atexit
import contextlib
from importlib.resources import as_file, files
from pathlib import Path

_EXTRACTED = contextlib.ExitStack()  # files of a zipped install, extracted once per process
atexit.register(_EXTRACTED.close)


def data_path(*parts: str) -> Path:
    """A file or folder of ``histact.configs`` as a real path (extracted from a zipped
    install if need be), e.g. ``data_path("models", "default.osim")``."""
    resource = files("histact.configs")
    for part in parts:
        resource = resource.joinpath(part)
    return _EXTRACTED.enter_context(as_file(resource))


CONFIGS_DIR = data_path()
MODELS_DIR = CONFIGS_DIR / "models"
DEFAULT_MODEL = MODELS_DIR / "default.osim"
DEFAULT_MUSCLE_MAP = CONFIGS_DIR / "muscle_map.toml"
DEFAULT_SCALE_SETUP = CONFIGS_DIR / "scale_plugin_gait.toml"
DEFAULT_STUDY_CONFIG = CONFIGS_DIR / "study_default.toml"


def model_argument(value: str) -> Path:
    """``--model``'s value as a path: ``default`` names :data:`DEFAULT_MODEL`."""
    return DEFAULT_MODEL if value == "default" else Path(value)
