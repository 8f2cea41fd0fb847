"""Named rotations from a motion-capture lab frame to the OpenSim model frame.

OpenSim models are Y up (X forward, Z to the subject's right); most labs (Vicon, Qualisys, the
C3D files they export) are Z up. A :class:`LabToModel` holds the 3 × 3 matrix ``R`` such that a
vector measured in the lab is ``v_model = R @ v_lab``; it applies to positions (markers, plate
corners, centres of pressure) and to free vectors (forces, moments) alike, because it is a proper
rotation (orthonormal, determinant +1) and the frames share their origin.

``"vicon"`` (the default) is a rotation of −90° about the lab X axis::

    R = [[1, 0,  0],
         [0, 0,  1],
         [0, -1, 0]]      lab (x, y, z)  ->  model (x, z, -y)

This is the rotation OpenSim's own C3D utilities apply: ``osimC3D.rotateData('x', -90)`` in
opensim-core ``Bindings/Java/Matlab/Utilities/osimC3D.m`` multiplies every marker and force
vector by ``SimTK::Rotation(-pi/2, XAxis)``, which is this matrix; the C3D-to-TRC example
``C3D2Opensim.m`` (J. Dunne, opensim-matlab) calls exactly that. Lab Z (up) becomes model Y (up),
lab Y becomes model −Z, lab X stays model X: a subject who walks along lab +X walks along model
+X. Labs whose walkway runs along lab Y need an extra rotation about the vertical, given with
:func:`rotation_from_matrix`.

``"lab"`` is the identity: data stay in the lab frame (what OpenSim's C3DFileAdapter returns
before any rotation, and what its reference files for ``walking5.c3d`` hold).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from histact.errors import HistactError


@dataclass(frozen=True)
class LabToModel:
    """A named lab-to-model rotation: ``v_model = matrix @ v_lab``."""

    name: str
    matrix: np.ndarray = field(repr=False)
    description: str = ""

    def __post_init__(self) -> None:
        matrix = np.asarray(self.matrix, dtype=float)
        _check_rotation(matrix, self.name)
        matrix.setflags(write=False)
        object.__setattr__(self, "matrix", matrix)

    def apply(self, vectors: np.ndarray) -> np.ndarray:
        """Rotate an array of lab vectors shaped ``... × 3`` into the model frame."""
        # "+ 0.0" turns the -0.0 a sign flip makes of a zero into 0.0 (tidier files).
        return np.asarray(vectors, dtype=float) @ self.matrix.T + 0.0

    def to_dict(self) -> dict[str, object]:
        """What trial.json records: the name, the matrix row by row and the description."""
        return {
            "name": self.name,
            "matrix": self.matrix.tolist(),
            "convention": "v_model = matrix @ v_lab",
            "description": self.description,
        }


def _check_rotation(matrix: np.ndarray, name: str) -> None:
    if matrix.shape != (3, 3) or not np.all(np.isfinite(matrix)):
        raise HistactError(f"rotation {name!r}", f"needs a finite 3 × 3 matrix, got {matrix!r}")
    if not np.allclose(matrix @ matrix.T, np.eye(3), atol=1e-9) or np.linalg.det(matrix) < 0:
        raise HistactError(
            f"rotation {name!r}", "is not a proper rotation (orthonormal with determinant +1)"
        )


VICON = LabToModel(
    name="vicon",
    matrix=np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    description=(
        "Vicon Z-up lab to OpenSim Y-up model: -90 deg about lab X, lab (x, y, z) -> model "
        "(x, z, -y); as osimC3D.rotateData('x', -90) in opensim-core"
    ),
)
LAB = LabToModel(name="lab", matrix=np.eye(3), description="identity: data stay in the lab frame")

ROTATIONS: dict[str, LabToModel] = {rotation.name: rotation for rotation in (VICON, LAB)}
DEFAULT_ROTATION = "vicon"


def get_rotation(rotation: str | LabToModel) -> LabToModel:
    """A rotation by name (``"vicon"``, ``"lab"``); a :class:`LabToModel` passes through."""
    if isinstance(rotation, LabToModel):
        return rotation
    try:
        return ROTATIONS[rotation]
    except KeyError:
        known = ", ".join(sorted(ROTATIONS))
        raise HistactError(f"rotation {rotation!r}", f"is not known (known: {known})") from None


def rotation_from_matrix(
    matrix: np.ndarray, name: str = "custom", description: str = ""
) -> LabToModel:
    """A user-given rotation (checked to be orthonormal with determinant +1)."""
    return LabToModel(name=name, matrix=np.asarray(matrix, dtype=float), description=description)
