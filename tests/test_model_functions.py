"""histact.model.functions against OpenSim 4.6's own function objects."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from histact.model import functions as fn
from histact.model.osim import _Reader, parse_function

osim = pytest.importorskip("opensim")

KNEE_X = (
    -2.0944,
    -1.74533,
    -1.39626,
    -1.0472,
    -0.698132,
    -0.349066,
    -0.174533,
    0.197344,
    0.337395,
    0.490178,
    1.52146,
    2.0944,
)
KNEE_Y = (
    -0.0032,
    0.00179,
    0.00411,
    0.0041,
    0.00212,
    -0.001,
    -0.0031,
    -0.005227,
    -0.005435,
    -0.005574,
    -0.005435,
    -0.00525,
)


def opensim_values(function, points):
    """OpenSim's value, first and second derivative at each point.

    The derivative orders go in as plain lists: building ``osim.StdVectorInt`` would register
    OpenSim's class for ``std::vector<int>`` in the SWIG type table it shares with ezc3d, after
    which ezc3d can no longer write a C3D file in the same process.
    """
    first, second = [0], [0, 0]
    rows = []
    for x in points:
        at = osim.Vector(1, float(x))
        rows.append(
            (
                function.calcValue(at),
                function.calcDerivative(first, at),
                function.calcDerivative(second, at),
            )
        )
    return np.array(rows).T


def pairs(n_points: int):
    """(ours, OpenSim's) for each supported function kind."""
    x, y = KNEE_X[:n_points], KNEE_Y[:n_points]
    spline = osim.SimmSpline()
    piecewise = osim.PiecewiseLinearFunction()
    for a, b in zip(x, y, strict=True):
        spline.addPoint(a, b)
        piecewise.addPoint(a, b)
    inner = osim.SimmSpline()
    for a, b in zip(x, y, strict=True):
        inner.addPoint(a, b)
    multiplier = osim.MultiplierFunction(inner, 1.14724)
    inner.thisown = False
    return [
        (fn.SimmSpline(x, y), spline),
        (fn.PiecewiseLinearFunction(x, y), piecewise),
        (fn.MultiplierFunction(fn.SimmSpline(x, y), 1.14724), multiplier),
    ]


@pytest.mark.parametrize("n_points", [2, 3, 4, 5, 12])
def test_splines_and_multiplier_equal_opensims_inside_and_outside_the_knots(n_points):
    rng = np.random.default_rng(n_points)
    x = KNEE_X[:n_points]
    points = np.concatenate([rng.uniform(x[0] - 0.6, x[-1] + 0.6, 300), [x[0], x[-1]]])
    for ours, theirs in pairs(n_points):
        value, first, second = opensim_values(theirs, points)
        np.testing.assert_allclose(ours(points), value, rtol=1e-14, atol=1e-16)
        np.testing.assert_allclose(ours.derivative(points), first, rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(ours.derivative(points, 2), second, rtol=1e-12, atol=1e-14)


def test_polynomial_linear_and_constant_equal_opensims():
    rng = np.random.default_rng(7)
    points = rng.uniform(-4, 4, 300)
    cases = [
        (
            fn.PolynomialFunction((0.3, -1.2, 0.5, 2.0)),
            osim.PolynomialFunction(osim.Vector([0.3, -1.2, 0.5, 2.0])),
        ),
        (fn.PolynomialFunction((4.0,)), osim.PolynomialFunction(osim.Vector([4.0]))),
        (fn.LinearFunction(-0.7, 0.2), osim.LinearFunction(-0.7, 0.2)),
        (fn.Constant(0.37), osim.Constant(0.37)),
    ]
    for ours, theirs in cases:
        value, first, second = opensim_values(theirs, points)
        np.testing.assert_allclose(ours(points), value, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(ours.derivative(points), first, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(ours.derivative(points, 2), second, rtol=1e-14, atol=1e-15)


def test_functions_keep_the_shape_of_their_argument():
    grid = np.linspace(-1, 1, 12).reshape(3, 4)
    for function in (
        fn.SimmSpline(KNEE_X, KNEE_Y),
        fn.Constant(2.0),
        fn.LinearFunction(),
        fn.PolynomialFunction((1.0, 0.0)),
        fn.PiecewiseLinearFunction((0.0, 1.0), (0.0, 2.0)),
    ):
        assert function(grid).shape == (3, 4)
        assert function.derivative(grid).shape == (3, 4)
    np.testing.assert_array_equal(fn.SimmSpline(KNEE_X, KNEE_Y)(np.array(KNEE_X)), KNEE_Y)
    with pytest.raises(ValueError, match="order"):
        fn.Constant(1.0).derivative(grid, 3)


def test_natural_cubic_spline_is_read_as_a_simm_spline_like_opensim_4():
    """OpenSim 4.6 registers NaturalCubicSpline as another name for SimmSpline."""
    assert (
        osim.OpenSimObject.getDefaultInstanceOfType("NaturalCubicSpline").getConcreteClassName()
        == "SimmSpline"
    )
    element = ET.fromstring("<NaturalCubicSpline><x>0 1 2 3</x><y>0 1 0 2</y></NaturalCubicSpline>")
    parsed = parse_function(_Reader("test"), element)
    assert parsed == fn.SimmSpline((0.0, 1.0, 2.0, 3.0), (0.0, 1.0, 0.0, 2.0))


def test_functions_are_immutable_and_compare_by_value():
    spline = fn.SimmSpline((0.0, 1.0, 2.0), (1.0, 0.0, 1.0))
    with pytest.raises(AttributeError):
        spline.x = (0.0,)
    with pytest.raises(ValueError):
        spline._b[0] = 1.0
    assert spline == fn.SimmSpline((0.0, 1.0, 2.0), (1.0, 0.0, 1.0))
    assert hash(spline) == hash(fn.SimmSpline((0.0, 1.0, 2.0), (1.0, 0.0, 1.0)))
    with pytest.raises(ValueError, match="two"):
        fn.SimmSpline((0.0,), (1.0,))
