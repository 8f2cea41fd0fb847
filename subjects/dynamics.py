"""Ground reactions that add up: the plates carry what the model's own inverse dynamics needs.

For a motion of the subject's model (:mod:`histact.subjects.motion`) the external wrench that
ground must apply is the floating base's residual without any load (force ``F`` and moment
``M`` about the ground origin; :class:`StandingDynamics`). It is shared between the feet (model
frame: X forward, Y up, Z right; floor ``y = 0``):

- forces in the subject's weight share: ``F_left = s·F`` (plate 1), ``F_right = (1 − s)·F``
  (plate 2);
- one centre of pressure per foot on the floor, ``p_i = (x, 0, z_i)``: the common
  ``x = M_z/F_y`` of the whole-body centre of pressure, and for each foot the ``z_i`` at which
  its load has no moment about its subtalar axis (gait2354 has no evertor muscle: the peronei
  are missing), ``INVERSION_BIAS_M`` towards the little toe (so the invertors, tibialis
  posterior and anterior, hold the foot), and one foot moved laterally by what puts the
  share-weighted mean of the two at the whole-body ``z = −M_x/F_y``;
- free moments about the vertical: the share of the whole-body one
  ``T = M_y − (p_z F_x − p_x F_z)``, plus an opposite pair ``±τ(t)`` (the subject's
  ``free_moment_nm``·sin(2π·0.5 t)), which adds nothing to the total.

So ``Σ p_i × F_i + T_i ŷ = M`` and ``Σ F_i = F`` exactly: inverse dynamics with these loads on
the calcanei (as ``histact id --loads auto`` applies plates) leaves pelvis residuals at round-off,
and its generalized forces are the truth's. The plates' analog channels are the exact inverse
of ezc3d's type-2 plate computation, as before (:func:`plate_channels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from histact.algorithms.inverse_dynamics import floating_base_coordinates, inverse_dynamics
from histact.model import Model, body_transforms

# Two 600 × 400 mm plates side by side (lab metres): plate 1 under the left foot (+Y).
PLATE_CORNERS_M = (
    ((-0.3, 0.005, 0.0), (-0.3, 0.405, 0.0), (0.3, 0.405, 0.0), (0.3, 0.005, 0.0)),
    ((-0.3, -0.405, 0.0), (-0.3, -0.005, 0.0), (0.3, -0.005, 0.0), (0.3, -0.405, 0.0)),
)
# FORCE_PLATFORM:ORIGIN (mm, plate axes): the sensor origin below the surface centre, as Vicon
# writes it (positive z; ezc3d takes the vector with z < 0).
PLATE_ORIGINS_MM = ((1.2, -0.8, 40.5), (-0.9, 0.6, 40.2))
PLATE_CHANNELS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
FREE_MOMENT_HZ = 0.5
FEET = ("calcn_l", "calcn_r")  # plate 1, plate 2
INVERSION_BIAS_M = 0.005


def model_to_lab(vectors: np.ndarray) -> np.ndarray:
    """Model (X forward, Y up, Z right) to Vicon lab (X forward, Y left, Z up) coordinates."""
    v = np.asarray(vectors, dtype=float)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1) + 0.0


@dataclass(frozen=True)
class GroundReactions:
    """Per plate (index 0: plate 1, left foot), frames × 3, model frame: ``force`` (N, on the
    subject), ``centre_of_pressure`` (m, on the floor) and ``free_moment`` (N·m, vertical)."""

    force: np.ndarray
    centre_of_pressure: np.ndarray
    free_moment: np.ndarray

    def body_wrenches(self, model: Model, q: np.ndarray) -> np.ndarray:
        """frames × bodies × 6 ``(M, F)`` in ground, M about each calcaneus origin."""
        _, p = body_transforms(model, q)
        wrenches = np.zeros((q.shape[0], len(model.bodies), 6))
        for plate, foot in enumerate(FEET):
            body = model.body_index(foot)
            arm = self.centre_of_pressure[plate] - p[:, body]
            wrenches[:, body, :3] = np.cross(arm, self.force[plate]) + self.free_moment[plate]
            wrenches[:, body, 3:] = self.force[plate]
        return wrenches

    def resampled(self, time: np.ndarray, new_time: np.ndarray) -> GroundReactions:
        """Cubic-spline interpolation of every component onto ``new_time`` (the analog rate);
        the values at ``time`` are kept exactly."""

        def spline(values):
            return CubicSpline(time, values, axis=1)(new_time)

        cop = spline(self.centre_of_pressure)
        cop[..., 1] = 0.0
        return GroundReactions(spline(self.force), cop, spline(self.free_moment))


class StandingDynamics:
    """Inverse dynamics of a standing motion, once, and its ground reactions (module docstring).

    One Newton-Euler pass gives the generalized forces without loads ``τ₀`` (frames ×
    coordinates); the pelvis's six of them are the external wrench ground must apply,
    ``τ_pelvis = Gᵀ W`` with ``G`` the pelvis's body Jacobian, so ``W = G⁻ᵀ τ_pelvis``. With
    the feet loaded, ``τ = τ₀ − Σ_feet (J_ωᵀ M + J_vᵀ F)`` (M about the calcaneus origin): the
    generalized forces are linear in the loads, so choosing where the centres of pressure
    go costs no further inverse dynamics.
    """

    def __init__(self, model: Model, q, qdot, qddot, time):
        self.model = model
        self.time = np.asarray(time, dtype=float)
        self.free = inverse_dynamics(model, q, qdot, qddot)
        _, p, Jw, Jv = body_transforms(model, q, jacobians=True)
        pelvis = model.body_index("pelvis")
        root = [model.coordinate_index(c) for c in floating_base_coordinates(model)]
        G = np.concatenate([Jw[:, pelvis][:, :, root], Jv[:, pelvis][:, :, root]], axis=1)
        W = np.linalg.solve(G.transpose(0, 2, 1), self.free[:, root][..., None])[..., 0]
        force = W[:, 3:]
        self.force = force
        self.moment = W[:, :3] + np.cross(p[:, pelvis], force)  # about the ground origin
        self.feet = [model.body_index(foot) for foot in FEET]
        self.origin = p[:, self.feet]  # frames × 2 × 3
        self.Jw = Jw[:, self.feet]  # frames × 2 × 3 × coordinates
        self.Jv = Jv[:, self.feet]
        self.subtalar = [model.coordinate_index(f"subtalar_angle_{f[-1]}") for f in FEET]

    def reactions(
        self, share_left: float, free_moment_nm: float, subtalar_mismatch: np.ndarray | None = None
    ) -> GroundReactions:
        """The plates' loads (module docstring). ``subtalar_mismatch`` (frames × 2, plate
        order): how much more subtalar generalized force (N·m) the loads without it ask than
        wanted; each centre of pressure then moves sideways by ``mismatch / (∂τ_load/∂z)``,
        so that they ask that much less."""
        force, moment = self.force, self.moment
        px = moment[:, 2] / force[:, 1]
        pz = -moment[:, 0] / force[:, 1]
        total_free = moment[:, 1] - (pz * force[:, 0] - px * force[:, 2])
        shares = (share_left, 1.0 - share_left)
        pair = free_moment_nm * np.sin(2.0 * np.pi * FREE_MOMENT_HZ * self.time)
        forces, cops, frees = [], [], []
        for plate, share in enumerate(shares):
            foot_force = share * force
            free = np.zeros_like(force)
            free[:, 1] = share * total_free + (pair if plate == 0 else -pair)
            axis = self.Jw[:, plate, :, self.subtalar[plate]]
            slide = self.Jv[:, plate, :, self.subtalar[plate]]
            cop = np.zeros_like(force)
            cop[:, 0] = px
            # The load's generalized force on the subtalar coordinate, Jwᵀ M + Jvᵀ F, is
            # linear in the centre of pressure's z; z* zeroes it.
            moment0 = np.cross(cop - self.origin[:, plate], foot_force) + free
            at_zero = np.einsum("fi,fi->f", axis, moment0) + np.einsum(
                "fi,fi->f", slide, foot_force
            )
            per_z = np.einsum("fi,fi->f", axis, np.cross([0.0, 0.0, 1.0], foot_force))
            lateral = 1.0 if FEET[plate].endswith("_r") else -1.0
            cop[:, 2] = -at_zero / per_z + lateral * INVERSION_BIAS_M
            if subtalar_mismatch is not None:
                cop[:, 2] += subtalar_mismatch[:, plate] / per_z
            forces.append(foot_force)
            frees.append(free)
            cops.append(cop)
        # The share-weighted mean must be the whole-body z: the foot on whose lateral side the
        # difference lies moves by it (left foot: lateral is -z), so neither foot ever moves
        # medially, where it would ask for eversion.
        delta = pz - (shares[0] * cops[0][:, 2] + shares[1] * cops[1][:, 2])
        cops[1][:, 2] += np.where(delta > 0.0, delta / shares[1], 0.0)
        cops[0][:, 2] += np.where(delta < 0.0, delta / shares[0], 0.0)
        return GroundReactions(np.array(forces), np.array(cops), np.array(frees))

    def generalized_forces(self, reactions: GroundReactions) -> np.ndarray:
        """``τ₀ − Σ_feet (J_ωᵀ M + J_vᵀ F)`` with these loads on the calcanei."""
        tau = self.free.copy()
        for plate in range(2):
            force = reactions.force[plate]
            moment = (
                np.cross(reactions.centre_of_pressure[plate] - self.origin[:, plate], force)
                + reactions.free_moment[plate]
            )
            tau -= np.einsum("fik,fi->fk", self.Jw[:, plate], moment)
            tau -= np.einsum("fik,fi->fk", self.Jv[:, plate], force)
        return tau


def _plate_axes(corners: np.ndarray) -> np.ndarray:
    """The plate's axes in the lab (columns x, y, z), built from its corners as ezc3d does."""
    x = corners[0] - corners[1]
    y = corners[0] - corners[3]
    z = np.cross(x, y)
    y = np.cross(z, x)
    return np.column_stack([x / np.linalg.norm(x), y / np.linalg.norm(y), z / np.linalg.norm(z)])


def plate_channels(plate: int, force: np.ndarray, cop: np.ndarray, free: np.ndarray):
    """Analog channels (samples × 6: N, N·mm) that type-2 plate ``plate`` shows for a wrench
    given in the **lab** frame (force N, centre of pressure m, free moment N·m).

    The inverse of ezc3d's type-2 computation: with plate axes ``R``, ``F_raw = Rᵀ F``,
    ``c = Rᵀ (CoP - centre)``, the moment about the surface centre ``M' = Rᵀ T - F_raw × c``
    and the channels' moment about the sensor origin ``M_raw = M' - F_raw × o`` (``o`` as
    ezc3d takes ORIGIN: with z < 0), all in mm and N·mm.
    """
    corners = np.array(PLATE_CORNERS_M[plate]) * 1000.0
    centre = corners.mean(axis=0)
    axes = _plate_axes(corners)
    origin = np.array(PLATE_ORIGINS_MM[plate])
    origin = -origin if origin[2] > 0 else origin
    force_raw = force @ axes
    loaded = np.abs(force[:, 2]) > 0
    arm = np.where(loaded[:, None], cop * 1000.0 - centre, 0.0) @ axes
    moment_centre = free * 1000.0 @ axes - np.cross(force_raw, arm)
    moment_raw = moment_centre - np.cross(force_raw, origin)
    return np.hstack([force_raw, moment_raw])


def analog_plates(reactions: GroundReactions | None, samples: int) -> np.ndarray:
    """samples × 12: Fx..Mz of plate 1 then plate 2 (N, N·mm); zeros without loads."""
    if reactions is None:
        return np.zeros((samples, 12))
    return np.hstack(
        [
            plate_channels(
                plate,
                model_to_lab(reactions.force[plate]),
                model_to_lab(reactions.centre_of_pressure[plate]),
                model_to_lab(reactions.free_moment[plate]),
            )
            for plate in range(2)
        ]
    )


__all__ = [
    "FEET",
    "PLATE_CHANNELS",
    "PLATE_CORNERS_M",
    "PLATE_ORIGINS_MM",
    "GroundReactions",
    "StandingDynamics",
    "analog_plates",
    "model_to_lab",
    "plate_channels",
]
