"""A muscle-tendon unit as a composition of named parts (see :mod:`histact.muscle.parts`).

Topology (Zajac 1989; each seed's Fig. 1 or 2): a contractile element (CE) in series with a
series element (SE), optionally followed by a damped series part (van Ingen Schenau 1988);
a passive element either parallel to the CE (``placement == "fiber"``, Thelen/OpenSim) or
parallel to the whole unit (``placement == "muscle_tendon_unit"``, Aplysia I1/I3 Eq. 1).
Pennation follows OpenSim's fixed-width parallelogram (``MuscleFixedWidthPennationModel``).

The state is the CE (fibre) length, plus the activation state when the unit has activation
dynamics, plus the damped part's extension when it has one. The CE velocity comes from the
force balance: the series force sets the CE's active force, dividing by activation ×
force-length × F0 gives the force-velocity multiplier, and the force-velocity part turns that
into a velocity. Everything is vectorised: arrays of any (common) shape are evaluated at once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from histact.muscle.parts import (
    DampedSeriesPart,
    KosterinaWorkHistory,
    McGowanForceDepression,
    SigmoidForceFrequency,
)

# Smallest force-length value divided by: keeps the force-velocity inversion finite where a
# curve reaches zero (OpenSim raises instead; here the CE then moves at the extrapolated speed).
_MIN_FORCE_LENGTH = 1e-6


@dataclass(frozen=True)
class Snapshot:
    """Every quantity of the unit at one evaluation (arrays of the evaluated shape)."""

    activation: np.ndarray
    fiber_length: np.ndarray
    fiber_velocity: np.ndarray  # m/s, lengthening positive
    cos_pennation: np.ndarray
    series_length: np.ndarray  # undamped series element length, m
    series_force: np.ndarray  # N
    active_force_length: np.ndarray
    force_velocity: np.ndarray  # the multiplier f_v
    active_fiber_force: np.ndarray  # F' = F - depression, N
    force_without_depression: np.ndarray  # F, N
    passive_force: np.ndarray  # N
    fiber_force: np.ndarray  # active + fibre-parallel passive, N
    mtu_force: np.ndarray  # force at the unit's ends, N
    damped_extension_rate: np.ndarray | None


@dataclass(frozen=True)
class MuscleTendonUnit:
    """One Hill-type muscle-tendon unit: parameters and the parts it is made of.

    ``activation_floor`` is the smallest activation divided by in the force-velocity inversion
    (a numerical guard where a paper's activation can reach 0; OpenSim's Thelen2003Muscle uses
    its minimum activation 0.01 the same way). ``source`` cites the seed, equations and tables.
    """

    name: str
    max_isometric_force: float  # F0 (N)
    optimal_fiber_length: float  # m
    active_force_length: Any
    force_velocity: Any
    series_element: Any
    passive_element: Any | None = None
    damped_series: DampedSeriesPart | None = None
    activation_dynamics: Any | None = None
    stimulation: SigmoidForceFrequency | None = None
    history: McGowanForceDepression | KosterinaWorkHistory | None = None
    pennation_angle_at_optimal: float = 0.0  # rad
    maximum_pennation_angle: float = math.acos(0.1)  # rad (OpenSim's default)
    activation_floor: float = 0.0
    source: str = ""

    # ------------------------------------------------------------------ structure

    @property
    def state_names(self) -> tuple[str, ...]:
        names = ["fiber_length"]
        if self.activation_dynamics is not None:
            names.append("activation_state")
        if self.damped_series is not None:
            names.append("damped_extension")
        return tuple(names)

    @property
    def drive_name(self) -> str:
        """What the unit's drive input is: activation, excitation or stimulation frequency."""
        if self.activation_dynamics is None:
            return "activation"
        return "stimulation_frequency" if self.stimulation is not None else "excitation"

    def with_history(
        self, history: McGowanForceDepression | KosterinaWorkHistory | None
    ) -> MuscleTendonUnit:
        return dataclasses.replace(self, history=history)

    def describe(self) -> dict[str, Any]:
        """All parameters, part by part, for recording with results."""

        def part(value: Any) -> Any:
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                fields = {
                    f.name: part(getattr(value, f.name))
                    for f in dataclasses.fields(value)
                    if not f.name.startswith("_")
                }
                return {"part": type(value).__name__, **fields}
            if isinstance(value, tuple):
                return [part(v) for v in value]
            return value

        return part(self)

    # ------------------------------------------------------------------ geometry

    # Parameters may be arrays with one entry per muscle (a stack of units evaluated at once,
    # broadcast along the last axis of the inputs); scalars keep the scalar arithmetic.

    @property
    def parallelogram_height(self) -> float | np.ndarray:
        if np.ndim(self.optimal_fiber_length) or np.ndim(self.pennation_angle_at_optimal):
            return np.asarray(self.optimal_fiber_length) * np.sin(self.pennation_angle_at_optimal)
        return self.optimal_fiber_length * math.sin(self.pennation_angle_at_optimal)

    @property
    def minimum_fiber_length(self) -> float | np.ndarray:
        height = self.parallelogram_height
        if np.ndim(height) or np.ndim(self.maximum_pennation_angle):
            with np.errstate(divide="ignore", invalid="ignore"):
                pennate = height / np.sin(self.maximum_pennation_angle)
            return np.where(height > 0.0, pennate, 1e-3 * np.asarray(self.optimal_fiber_length))
        if height > 0.0:
            return height / math.sin(self.maximum_pennation_angle)
        return 1e-3 * self.optimal_fiber_length

    def cos_pennation(self, fiber_length):
        height = self.parallelogram_height
        if np.ndim(height) == 0 and height == 0.0:
            return 1.0
        sin_phi = np.minimum(height / np.asarray(fiber_length, dtype=float), 1.0)
        return np.sqrt(1.0 - sin_phi**2)

    def fiber_length_from_along_tendon(self, length_along_tendon):
        along = np.asarray(length_along_tendon, dtype=float)
        return np.sqrt(along**2 + self.parallelogram_height**2)

    # ------------------------------------------------------------------ drive and activation

    def excitation_from_drive(self, drive):
        """The activation-dynamics input: the drive itself, or u_f(f_stim) for stimulation."""
        if self.stimulation is not None:
            return self.stimulation.drive(drive)
        return np.asarray(drive, dtype=float)

    def activation_from_state(self, activation_state):
        if self.activation_dynamics is None:
            return np.minimum(np.maximum(activation_state, 0.0), 1.0)
        return self.activation_dynamics.activation(activation_state)

    def passive_multiplier(self, fiber_length, mtu_length):
        if self.passive_element is None:
            return np.zeros_like(np.asarray(fiber_length, dtype=float))
        if self.passive_element.placement == "fiber":
            return self.passive_element.value(fiber_length)
        return self.passive_element.value(mtu_length)

    # ------------------------------------------------------------------ evaluation

    def evaluate(
        self, fiber_length, activation, damped_extension, mtu_length, depression=0.0
    ) -> Snapshot:
        """All forces and the CE velocity for given state, activation and unit length.

        ``activation`` is the activation itself (already through the activation dynamics'
        output map); ``depression`` (N) is subtracted from the contractile force (Eq. 6 of
        seed 000) and is zero without a history modifier.
        """
        f0 = self.max_isometric_force
        lce = np.maximum(fiber_length, self.minimum_fiber_length)
        lmt = mtu_length
        a = activation
        cos_phi = self.cos_pennation(lce)
        series_length = lmt - lce * cos_phi
        if damped_extension is not None:
            series_length = series_length - damped_extension
        series_force = self.series_element.force(series_length)

        fl = self.active_force_length.value(lce)
        passive = f0 * self.passive_multiplier(lce, lmt)
        on_fiber = self.passive_element is not None and self.passive_element.placement == "fiber"
        if on_fiber:
            active_force = series_force / cos_phi - passive
            fiber_force = active_force + passive
            mtu_force = series_force
        else:
            active_force = series_force
            fiber_force = active_force
            mtu_force = series_force + passive
        undepressed = active_force + depression
        a_used = np.maximum(a, self.activation_floor)
        capacity = f0 * a_used * np.maximum(fl, _MIN_FORCE_LENGTH)
        if self.activation_floor > 0.0:
            multiplier = undepressed / capacity
        else:
            # With no activation at all an unloaded CE stays put (f_v = 1) and a loaded one
            # gives way at the extrapolated lengthening speed of f_v = 10.
            has_capacity = capacity > 0.0
            multiplier = np.where(
                has_capacity,
                undepressed / np.where(has_capacity, capacity, 1.0),
                1.0 + 9.0 * np.sign(undepressed),
            )
        velocity = self.force_velocity.velocity(multiplier, a_used)
        damped_rate = None
        if self.damped_series is not None:
            damped_rate = self.damped_series.extension_rate(series_force, damped_extension)
        return Snapshot(
            activation=a,
            fiber_length=lce,
            fiber_velocity=velocity,
            cos_pennation=cos_phi,
            series_length=series_length,
            series_force=series_force,
            active_force_length=fl,
            force_velocity=multiplier,
            active_fiber_force=active_force,
            force_without_depression=undepressed,
            passive_force=passive,
            fiber_force=fiber_force,
            mtu_force=mtu_force,
            damped_extension_rate=damped_rate,
        )

    # ------------------------------------------------------------------ equilibrium

    def static_equilibrium(self, mtu_length, activation, depression=0.0):
        """Isometric equilibrium (f_v = 1): ``(fiber_length, damped_extension, series_force)``.

        Solved for the series force by bisection, vectorised over the inputs' shape; the damped
        part, if any, carries its static extension ``√(F/k_v)``. Activation below
        ``activation_floor`` acts as the floor, as in :meth:`evaluate`.
        """
        f0 = self.max_isometric_force
        lmt = np.asarray(mtu_length, dtype=float)
        a = np.maximum(
            np.broadcast_to(np.asarray(activation, dtype=float), lmt.shape), self.activation_floor
        )
        dep = np.broadcast_to(np.asarray(depression, dtype=float), lmt.shape)
        on_fiber = self.passive_element is not None and self.passive_element.placement == "fiber"

        def geometry(force):
            along = lmt - self.series_element.length(force)
            if self.damped_series is not None:
                along = along - self.damped_series.static_extension(force)
            return along

        def residual(force):
            along = geometry(force)
            lce = np.maximum(self.fiber_length_from_along_tendon(along), self.minimum_fiber_length)
            cos_phi = self.cos_pennation(lce)
            active = f0 * a * self.active_force_length.value(lce) - dep
            if on_fiber:
                capacity = (active + f0 * self.passive_element.value(lce)) * cos_phi
            else:
                capacity = active
            return np.where(along > 0.0, np.maximum(capacity, 0.0) - force, -1.0 - force)

        low = np.zeros(lmt.shape)
        high = np.full(lmt.shape, 2.0 * f0)
        for _ in range(60):
            grow = residual(high) > 0.0
            if not np.any(grow):
                break
            high = np.where(grow, 2.0 * high, high)
        for _ in range(100):
            middle = 0.5 * (low + high)
            above = residual(middle) > 0.0
            low = np.where(above, middle, low)
            high = np.where(above, high, middle)
        force = 0.5 * (low + high)
        along = geometry(force)
        fiber_length = self.fiber_length_from_along_tendon(along)
        extension = None
        if self.damped_series is not None:
            extension = self.damped_series.static_extension(force)
        return fiber_length, extension, force
