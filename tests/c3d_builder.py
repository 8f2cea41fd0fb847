"""Small C3D files for tests, written with ezc3d: force plates of any type, analog channels in
any unit, Vicon's PROCESSING subject parameters. Not a test module (no ``test_`` prefix)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

POINT_RATE = 100.0
SUBFRAMES = 10  # analog samples per point frame: 1000 Hz
#: A 464 × 508 mm plate as Vicon describes it (z of the plate axes into the floor).
CORNERS_MM = np.array([[232.0, 254.0, 0.0], [232.0, -254.0, 0.0], [-232.0, -254.0, 0.0],
                       [-232.0, 254.0, 0.0]])  # fmt: skip


@dataclass
class PlateSpec:
    """One plate: its type, channel values (samples × channels), their labels and units."""

    type: int
    values: np.ndarray
    units: list[str]
    labels: list[str] | None = None
    corners_mm: np.ndarray = field(default_factory=lambda: CORNERS_MM.copy())
    origin_mm: tuple[float, float, float] = (0.0, 0.0, -40.0)
    calibration: np.ndarray | None = None  # 6 × 6 (type 4)


def plate_axes(corners: np.ndarray) -> np.ndarray:
    """Plate axes in the lab (columns x, y, z) from its corners, as ezc3d builds them."""
    x = corners[0] - corners[1]
    z = np.cross(x, corners[0] - corners[3])
    y = np.cross(z, x)
    return np.column_stack([v / np.linalg.norm(v) for v in (x, y, z)])


def type2_channels(corners_mm, origin_mm, force_n, cop_mm, free_nmm) -> np.ndarray:
    """Channels (samples × 6, N and N·mm, plate axes) of a type-2 plate showing the lab wrench:
    the force, its centre of pressure (mm, lab) and the free moment (N·mm about the plate
    normal, lab vector): the inverse of the plate equations (C3D User Guide)."""
    axes = plate_axes(corners_mm)
    centre = corners_mm.mean(axis=0)
    origin = np.asarray(origin_mm, dtype=float)
    origin = -origin if origin[2] > 0 else origin
    force_raw = force_n @ axes
    arm = (cop_mm - centre) @ axes
    moment_centre = free_nmm @ axes + np.cross(arm, force_raw)
    moment_raw = moment_centre - np.cross(force_raw, origin)
    return np.hstack([force_raw, moment_raw])


def stance_wrench(samples: int, seed: int = 0):
    """A plausible stance on the plate above (lab: z up): force (N), CoP (mm), free moment
    (N·mm, along z), samples × 3 each; unloaded (zero) for the first and last tenth."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, samples)
    on = (t > 0.1) & (t < 0.9)
    shape = np.where(on, np.sin(np.pi * (t - 0.1) / 0.8), 0.0)
    force = np.column_stack([60 * shape * np.cos(3 * t), -40 * shape, 750 * shape])
    force += on[:, None] * rng.normal(scale=2.0, size=(samples, 3))
    cop = np.column_stack([-80 + 160 * t, 30 * np.sin(5 * t), np.zeros(samples)])
    free = np.column_stack([np.zeros(samples), np.zeros(samples), 4000 * shape * np.sin(7 * t)])
    return force, cop, free


def write_c3d(
    path: Path,
    plates: list[PlateSpec],
    *,
    frames: int,
    extra_labels: list[str] = (),
    extra_units: list[str] = (),
    extra_values: np.ndarray | None = None,
    processing: dict[str, float] | None = None,
    point_units: str = "mm",
) -> Path:
    """Write a C3D of ``frames`` point frames (one marker at rest), the plates' channels then
    the extra analog channels (samples × channels, samples = frames × SUBFRAMES)."""
    import ezc3d

    c3d = ezc3d.c3d()
    parameters = c3d["parameters"]
    parameters["POINT"]["RATE"]["value"] = np.array([POINT_RATE])
    parameters["POINT"]["LABELS"]["value"] = ["HEEL"]
    parameters["POINT"]["DESCRIPTIONS"]["value"] = [""]
    parameters["POINT"]["UNITS"]["value"] = [point_units]
    labels: list[str] = []
    units: list[str] = []
    blocks = []
    channel_numbers = []
    for plate in plates:
        count = plate.values.shape[1]
        first = len(labels) + 1
        channel_numbers.append(list(range(first, first + count)))
        labels += plate.labels or [f"Channel_{first + i:02d}" for i in range(count)]
        units += plate.units
        blocks.append(plate.values)
    labels += list(extra_labels)
    units += list(extra_units)
    if extra_values is not None:
        blocks.append(extra_values)
    data = np.hstack(blocks)
    assert data.shape == (frames * SUBFRAMES, len(labels))
    parameters["ANALOG"]["RATE"]["value"] = np.array([POINT_RATE * SUBFRAMES])
    parameters["ANALOG"]["LABELS"]["value"] = labels
    parameters["ANALOG"]["DESCRIPTIONS"]["value"] = [""] * len(labels)
    parameters["ANALOG"]["UNITS"]["value"] = units
    parameters["ANALOG"]["SCALE"]["value"] = np.ones(len(labels))
    parameters["ANALOG"]["OFFSET"]["value"] = np.zeros(len(labels), dtype=int)
    if plates:
        width = max(len(numbers) for numbers in channel_numbers)
        channel = np.zeros((width, len(plates)), dtype=int)
        for j, numbers in enumerate(channel_numbers):
            channel[: len(numbers), j] = numbers
        fp = parameters["FORCE_PLATFORM"]
        fp["USED"]["value"] = np.array([len(plates)])
        fp["TYPE"]["value"] = np.array([plate.type for plate in plates])
        fp["ZERO"]["value"] = np.array([1, 0])
        fp["CORNERS"]["value"] = np.stack([p.corners_mm.T for p in plates], axis=2)
        fp["ORIGIN"]["value"] = np.array([p.origin_mm for p in plates], dtype=float).T
        fp["CHANNEL"]["value"] = channel
        if any(plate.calibration is not None for plate in plates):
            fp["CAL_MATRIX"]["value"] = np.stack(
                [np.eye(6) if p.calibration is None else p.calibration for p in plates], axis=2
            )
    if processing:
        for name, value in processing.items():
            c3d.add_parameter("PROCESSING", name, [float(value)])
    c3d["data"]["points"] = np.ones((4, 1, frames))
    c3d["data"]["analogs"] = np.ascontiguousarray(data.T[None, :, :])
    c3d.write(str(path))
    return path
