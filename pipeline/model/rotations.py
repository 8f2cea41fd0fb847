"""Rotations, in one place: SimTK's body-fixed X-Y-Z sequence (OpenSim's frame
``orientation`` and wrap objects' ``xyz_body_rotation``) and rotations about an axis
(Rodrigues, for pin and custom joints' axes and for muscle path geometry)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def body_fixed_xyz(angles: Sequence[float]) -> np.ndarray:
    """``Rx(a0)·Ry(a1)·Rz(a2)`` (SimTK ``Rotation::setRotationToBodyFixedXYZ``,
    ``BodyRotationSequence``): a vector in the rotated frame maps to the parent as ``R @ v``."""
    a, b, c = (float(v) for v in angles)
    ca, sa, cb, sb, cc, sc = (math.cos(a), math.sin(a), math.cos(b), math.sin(b), math.cos(c),
                              math.sin(c))  # fmt: skip
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    ry = np.array([[cb, 0.0, sb], [0.0, 1.0, 0.0], [-sb, 0.0, cb]])
    rz = np.array([[cc, -sc, 0.0], [sc, cc, 0.0], [0.0, 0.0, 1.0]])
    return rx @ ry @ rz


def axis_angle(axis: np.ndarray, angle, *, frames_last: bool = False) -> np.ndarray:
    """Rotation by ``angle`` (rad) about the unit ``axis`` (Rodrigues:
    ``cos·I + sin·[axis]× + (1 − cos)·axis axisᵀ``): 3 × 3 for a scalar angle; for an array of
    angles frames × 3 × 3, or 3 × 3 × frames with ``frames_last``."""
    cos, sin = np.cos(angle), np.sin(angle)
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    outer = np.outer(axis, axis)
    if np.ndim(angle) == 0:
        return cos * np.eye(3) + sin * cross + (1.0 - cos) * outer
    if frames_last:
        return (
            np.eye(3)[:, :, None] * cos + cross[:, :, None] * sin + outer[:, :, None] * (1.0 - cos)
        )
    cos, sin = cos[:, None, None], sin[:, None, None]
    return np.eye(3) * cos + cross * sin + outer * (1.0 - cos)


__all__ = ["axis_angle", "body_fixed_xyz"]
