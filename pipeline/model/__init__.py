"""The musculoskeletal model engine: OpenSim 4.x models, compiled once, evaluated on whole
trials.

* :func:`load_model` / :func:`write_osim` (:mod:`histact.model.osim`): read and write .osim;
* :class:`Model` and its records (:mod:`histact.model.model`): immutable plain data;
* :mod:`histact.model.functions`: OpenSim's spline and other functions, vectorised;
* :func:`body_transforms`, :func:`marker_positions` (:mod:`histact.model.kinematics`):
  frames × ... arrays from frames × coordinates;
* :func:`muscle_paths`, :func:`path_lengths` (:mod:`histact.model.paths`): muscle-tendon
  lengths, lengthening speeds and moment arms, as OpenSim's GeometryPath computes them.
"""

from histact.model.kinematics import (
    body_transforms,
    complete_coordinates,
    coordinates_from_table,
    marker_positions,
    point_jacobians,
    station_positions,
)
from histact.model.model import Model
from histact.model.osim import load_model, model_from_string, recompile, write_osim
from histact.model.paths import MusclePaths, muscle_paths, path_lengths

__all__ = [
    "Model",
    "MusclePaths",
    "body_transforms",
    "complete_coordinates",
    "coordinates_from_table",
    "load_model",
    "marker_positions",
    "model_from_string",
    "muscle_paths",
    "path_lengths",
    "point_jacobians",
    "recompile",
    "station_positions",
    "write_osim",
]
