"""histact.algorithms.motion against OpenSim 4.6's own Storage filtering and GCVSplineSet
splines."""

from __future__ import annotations

import numpy as np
import pytest

from histact.algorithms.motion import (
    natural_spline,
    opensim_lowpass_iir,
    opensim_pad,
    smooth_coordinates,
)
from histact.io.sto import read_sto, write_sto
from histact.tables import TimeSeriesTable

osim = pytest.importorskip("opensim")
osim.Logger.setLevelString("error")


def _opensim_spline_derivatives(time, values, degree, at):
    """OpenSim's GCVSplineSet(table, labels, degree, 0) and its value, 1st and 2nd derivative."""
    table = osim.TimeSeriesTable()
    table.setColumnLabels(["y"])
    for t, y in zip(time, values, strict=True):
        table.appendRow(float(t), osim.RowVector([float(y)]))
    # Plain lists, not osim.StdVector*: those break ezc3d's C3D writer later in the process.
    splines = osim.GCVSplineSet(table, ["y"], degree, 0.0)  # keep alive: get() is a reference
    spline = splines.get(0)
    out = np.zeros((3, len(at)))
    for j, x in enumerate(at):
        point = osim.Vector([float(x)])
        out[0, j] = spline.calcValue(point)
        for order in (1, 2):
            out[order, j] = spline.calcDerivative([0] * order, point)
    return out


@pytest.mark.parametrize("degree", [5, 3])
def test_natural_spline_is_opensims_gcvspline(degree):
    rng = np.random.default_rng(3)
    time = np.sort(rng.uniform(0.0, 1.0, 40))
    values = np.sin(5 * time) + 0.1 * rng.normal(size=time.size)
    at = np.linspace(time[0], time[-1], 53)  # mostly between the knots
    expected = _opensim_spline_derivatives(time, values, degree, at)
    spline = natural_spline(time, values, degree)
    got = np.stack([spline(at, order) for order in range(3)])
    scale = np.abs(expected).max(axis=1)
    assert np.all(np.abs(got - expected).max(axis=1) <= 1e-9 * scale)


def _opensim_filtered(path, cutoff):
    storage = osim.Storage(str(path))
    storage.pad(storage.getSize() // 2)
    storage.lowpassIIR(cutoff)
    n_columns = storage.getColumnLabels().getSize() - 1
    time = np.array([storage.getStateVector(i).getTime() for i in range(storage.getSize())])
    data = np.array(
        [
            [storage.getStateVector(i).getData().get(j) for j in range(n_columns)]
            for i in range(storage.getSize())
        ]
    )
    return time, data


def test_pad_resample_and_lowpass_equal_opensim_storage(reference_dir, tmp_path):
    """walk_ik.mot's times are rounded to 8 decimals, so OpenSim resamples before filtering."""
    path = reference_dir / "gait10dof18musc" / "walk_ik.mot"
    table = read_sto(path)
    expected_time, expected = _opensim_filtered(path, 6.0)
    motion = smooth_coordinates(table.time, table.data, lowpass_hz=6.0)
    assert motion.resampled and motion.padding == table.time.size // 2
    # Rebuild the filtered, padded series the way smooth_coordinates does.
    from histact.algorithms.motion import _uniform_resample

    time, values, interval, resampled = _uniform_resample(
        opensim_pad(table.time, motion.padding), opensim_pad(table.data, motion.padding)
    )
    filtered, _ = opensim_lowpass_iir(values, interval, 6.0)
    assert resampled
    np.testing.assert_array_equal(time, expected_time)
    assert np.abs(filtered - expected).max() <= 1e-12 * np.abs(expected).max()


def test_uniform_data_are_filtered_without_resampling(tmp_path):
    time = np.arange(200) / 100.0
    rng = np.random.default_rng(7)
    data = np.column_stack([np.sin(2 * np.pi * 1.3 * time), rng.normal(size=time.size)])
    path = tmp_path / "uniform.sto"
    write_sto(path, TimeSeriesTable(time=time, labels=("a", "b"), data=data))
    expected_time, expected = _opensim_filtered(path, 8.0)
    motion = smooth_coordinates(time, data, lowpass_hz=8.0)
    assert not motion.resampled
    # At the original samples OpenSim's filtered series are the values of our spline.
    middle = slice(motion.padding, motion.padding + time.size)
    np.testing.assert_allclose(expected_time[middle], time, atol=1e-15)
    assert np.abs(motion.q - expected[middle]).max() <= 1e-12 * np.abs(expected).max()


def test_filter_gain_is_a_double_third_order_butterworth():
    """Forward-backward 3rd-order Butterworth: gain 1/(1 + (f/fc)^6), 0.5 at the cut-off."""
    rate, cutoff = 600.0, 6.0
    time = np.arange(3000) / rate
    for frequency in (1.0, 6.0, 18.0):
        signal = np.sin(2 * np.pi * frequency * time)[:, None]
        filtered, used = opensim_lowpass_iir(opensim_pad(signal, 1500), 1 / rate, cutoff)
        middle = filtered[1500 + 1000 : 1500 + 2000, 0]
        gain = np.abs(middle).max()
        warped = np.tan(np.pi * frequency / rate) / np.tan(np.pi * cutoff / rate)
        assert gain == pytest.approx(1.0 / (1.0 + warped**6), abs=2e-3)
        assert used == cutoff


def test_cutoff_above_nyquist_is_lowered_as_opensim_does():
    time = np.arange(50) / 100.0
    motion = smooth_coordinates(time, np.sin(time)[:, None], lowpass_hz=80.0)
    assert motion.applied_lowpass_hz == pytest.approx(49.0)
    assert motion.parameters()["lowpass_hz"] == 80.0


def test_derivatives_without_filter():
    """The natural quintic interpolates; it reproduces a quadratic exactly and a smooth
    signal's derivatives closely away from the ends."""
    time = np.linspace(0.0, 2.0, 201)
    quadratic = 0.3 + 0.5 * time - 1.7 * time**2
    smooth = np.sin(3 * time)
    motion = smooth_coordinates(time, np.column_stack([quadratic, smooth]), rotational=[1, 0])
    np.testing.assert_allclose(motion.q[:, 0], quadratic, atol=1e-12)
    np.testing.assert_allclose(motion.qdot[:, 0], 0.5 - 3.4 * time, atol=1e-9)
    np.testing.assert_allclose(motion.qddot[:, 0], -3.4, atol=1e-7)
    inner = slice(20, -20)
    np.testing.assert_allclose(motion.qdot[inner, 1], 3 * np.cos(3 * time[inner]), atol=1e-8)
    np.testing.assert_allclose(motion.qddot[inner, 1], -9 * np.sin(3 * time[inner]), atol=1e-6)
    assert motion.rotational.tolist() == [True, False]
    assert not motion.q.flags.writeable


def test_output_times_and_bad_input():
    time = np.linspace(0.0, 1.0, 11)
    values = np.sin(time)[:, None]
    motion = smooth_coordinates(time, values, output_times=[0.25, 0.5])
    np.testing.assert_allclose(motion.q[:, 0], np.sin([0.25, 0.5]), atol=1e-4)
    with pytest.raises(ValueError, match="at least 6 frames"):
        smooth_coordinates(time[:5], values[:5])
    with pytest.raises(ValueError, match="strictly increasing"):
        smooth_coordinates(time[::-1], values)
    with pytest.raises(ValueError, match=r"columns \[0\] hold NaN"):
        smooth_coordinates(time, np.where(time[:, None] > 0.5, np.nan, values))
    with pytest.raises(ValueError, match="within the data"):
        smooth_coordinates(time, values, output_times=[1.5])
    with pytest.raises(ValueError, match="positive frequency"):
        smooth_coordinates(time, values, lowpass_hz=0.0)
