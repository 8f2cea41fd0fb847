"""OpenSim's scalar functions of one variable, evaluated on whole arrays at once.

Each class mirrors the OpenSim class of the same name (opensim-core ``OpenSim/Common``) and
returns exactly what OpenSim's ``calcValue`` / ``calcDerivative`` return, including the
behaviour outside the data range (splines and piecewise-linear functions extrapolate
linearly with the end slope, as OpenSim does). Every function is an immutable dataclass with

* ``f(x)`` (``__call__``): the function at every element of ``x`` (the result has x's shape);
* ``derivative(x, order=1)``: the first or second derivative with respect to ``x``.

``NaturalCubicSpline`` is not a separate class in OpenSim 4: OpenSim 4 reads a
``<NaturalCubicSpline>`` element as a ``SimmSpline`` (its type registry renames it), so it is
the same maths here; see :func:`function_from_kind`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

# SimmMacros.h: knot spacings are floored at TINY_NUMBER; an abscissa within ROUNDOFF_ERROR of
# an end knot takes the end value.
TINY_NUMBER = 1e-7
ROUNDOFF_ERROR = 2e-13


def _as_array(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def _check_order(order: int) -> None:
    if order not in (1, 2):
        raise ValueError(f"derivative order must be 1 or 2, not {order}")


@dataclass(frozen=True)
class Constant:
    """OpenSim ``Constant``: ``f(x) = value``."""

    value: float
    kind: ClassVar[str] = "Constant"

    def __call__(self, x) -> np.ndarray:
        return np.full(np.shape(x), float(self.value))

    def derivative(self, x, order: int = 1) -> np.ndarray:
        _check_order(order)
        return np.zeros(np.shape(x))


@dataclass(frozen=True)
class LinearFunction:
    """OpenSim ``LinearFunction``: ``f(x) = slope·x + intercept`` (XML ``coefficients``
    are ``slope intercept``)."""

    slope: float = 1.0
    intercept: float = 0.0
    kind: ClassVar[str] = "LinearFunction"

    def __call__(self, x) -> np.ndarray:
        return self.slope * _as_array(x) + self.intercept

    def derivative(self, x, order: int = 1) -> np.ndarray:
        _check_order(order)
        return np.full(np.shape(x), float(self.slope) if order == 1 else 0.0)


@dataclass(frozen=True)
class PolynomialFunction:
    """OpenSim ``PolynomialFunction`` (SimTK ``Function::Polynomial``): coefficients from the
    highest power down, ``f(x) = c[0]·x^(n-1) + ... + c[n-1]``."""

    coefficients: tuple[float, ...]
    kind: ClassVar[str] = "PolynomialFunction"

    def __call__(self, x) -> np.ndarray:
        if not self.coefficients:
            return np.zeros(np.shape(x))
        return np.polyval(np.asarray(self.coefficients, dtype=float), _as_array(x))

    def derivative(self, x, order: int = 1) -> np.ndarray:
        _check_order(order)
        coefficients = np.asarray(self.coefficients, dtype=float)
        if coefficients.size <= order:
            return np.zeros(np.shape(x))
        return np.polyval(np.polyder(coefficients, order), _as_array(x))


@dataclass(frozen=True)
class MultiplierFunction:
    """OpenSim ``MultiplierFunction``: ``f(x) = scale·g(x)`` for an inner function ``g``."""

    function: Function
    scale: float = 1.0
    kind: ClassVar[str] = "MultiplierFunction"

    def __call__(self, x) -> np.ndarray:
        return self.scale * self.function(x)

    def derivative(self, x, order: int = 1) -> np.ndarray:
        return self.scale * self.function.derivative(x, order)

    def value_and_slope(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(f(x), f'(x))`` together (see :func:`value_and_slope`)."""
        value, slope = value_and_slope(self.function, x)
        return self.scale * value, self.scale * slope


def _ends_then_outside(x, first, last, inside, at_first, at_last, below, above) -> np.ndarray:
    """OpenSim's order of cases: outside the range first, then "equal within roundoff" to an
    end knot, then the piece that holds x (all of it, when every x is strictly inside)."""
    if x.size and x.min() > first + ROUNDOFF_ERROR and x.max() < last - ROUNDOFF_ERROR:
        return inside
    result = np.where(np.abs(x - first) <= ROUNDOFF_ERROR, at_first, inside)
    result = np.where(np.abs(x - last) <= ROUNDOFF_ERROR, at_last, result)
    return np.where(x < first, below, np.where(x > last, above, result))


def _segment_index(knots: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index k of the knot interval [knots[k], knots[k+1]] that holds each x (clipped to the
    first/last interval). OpenSim's binary search picks the same interval except exactly on an
    interior knot, where both neighbouring pieces give the same value (to rounding)."""
    # = clip(searchsorted(knots, x, "right") − 1, 0, n − 2), without the clip's cost.
    return np.searchsorted(knots[1:-1], x, side="right")


@dataclass(frozen=True, eq=False)
class SimmSpline:
    """OpenSim ``SimmSpline``: an interpolating cubic spline through (x, y).

    The coefficients follow ``SimmSpline::calcCoefficients`` exactly: a tridiagonal system for
    the knot curvatures whose end conditions match the third derivative of the cubic through
    the first (last) four points (for four or more points), or a parabola-like end for three
    points; two points give a straight line. On a knot interval k,
    ``f(x) = y[k] + dx·(b[k] + dx·(c[k] + dx·d[k]))`` with ``dx = x - x[k]``. Outside
    [x[0], x[-1]] the spline continues as a straight line with the end slope ``b``, and its
    second derivative there is 0, as in OpenSim.
    """

    x: tuple[float, ...]
    y: tuple[float, ...]
    kind: ClassVar[str] = "SimmSpline"
    _knots: np.ndarray = field(init=False, repr=False)
    _y: np.ndarray = field(init=False, repr=False)
    _b: np.ndarray = field(init=False, repr=False)
    _c: np.ndarray = field(init=False, repr=False)
    _d: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        knots = np.asarray(self.x, dtype=float)
        values = np.asarray(self.y, dtype=float)
        if knots.ndim != 1 or knots.size < 2 or knots.shape != values.shape:
            raise ValueError("a SimmSpline needs at least two (x, y) points of equal count")
        b, c, d = _simm_spline_coefficients(knots, values)
        for name, array in (("_knots", knots), ("_y", values), ("_b", b), ("_c", c), ("_d", d)):
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SimmSpline) and (self.x, self.y) == (other.x, other.y)

    def __hash__(self) -> int:
        return hash((self.kind, self.x, self.y))

    def _pieces(self, x: np.ndarray):
        k = _segment_index(self._knots, x)
        return k, x - self._knots[k]

    def __call__(self, x) -> np.ndarray:
        x = _as_array(x)
        k, dx = self._pieces(x)
        inside = self._y[k] + dx * (self._b[k] + dx * (self._c[k] + dx * self._d[k]))
        first, last = self._knots[0], self._knots[-1]
        below = self._y[0] + (x - first) * self._b[0]
        above = self._y[-1] + (x - last) * self._b[-1]
        return _ends_then_outside(x, first, last, inside, self._y[0], self._y[-1], below, above)

    def derivative(self, x, order: int = 1) -> np.ndarray:
        _check_order(order)
        x = _as_array(x)
        k, dx = self._pieces(x)
        first, last = self._knots[0], self._knots[-1]
        if order == 1:
            inside = self._b[k] + dx * (2.0 * self._c[k] + 3.0 * dx * self._d[k])
            outside_low, outside_high = self._b[0], self._b[-1]
            at_first, at_last = self._b[0], self._b[-1]
        else:
            inside = 2.0 * self._c[k] + 6.0 * dx * self._d[k]
            outside_low = outside_high = 0.0
            at_first, at_last = 2.0 * self._c[0], 2.0 * self._c[-1]
        return _ends_then_outside(
            x, first, last, inside, at_first, at_last, outside_low, outside_high
        )

    def value_and_slope(self, x) -> tuple[np.ndarray, np.ndarray]:
        """``(f(x), f'(x))``, equal to ``__call__`` and ``derivative``, the knot interval
        found once (and the end cases skipped when every x is strictly inside)."""
        x = _as_array(x)
        k, dx = self._pieces(x)
        b, c, d = self._b[k], self._c[k], self._d[k]
        value = self._y[k] + dx * (b + dx * (c + dx * d))
        slope = b + dx * (2.0 * c + 3.0 * dx * d)
        first, last = self._knots[0], self._knots[-1]
        below = self._y[0] + (x - first) * self._b[0]
        above = self._y[-1] + (x - last) * self._b[-1]
        b0, b1 = self._b[0], self._b[-1]
        return (
            _ends_then_outside(x, first, last, value, self._y[0], self._y[-1], below, above),
            _ends_then_outside(x, first, last, slope, b0, b1, b0, b1),
        )


def _simm_spline_coefficients(x: np.ndarray, y: np.ndarray):
    """``SimmSpline::calcCoefficients`` (opensim-core), step by step."""
    n = x.size
    b = np.zeros(n)
    c = np.zeros(n)
    d = np.zeros(n)
    if n == 2:
        t = max(TINY_NUMBER, x[1] - x[0])
        b[:] = (y[1] - y[0]) / t
        return b, c, d
    nm1, nm2 = n - 1, n - 2
    # Tridiagonal system: b = diagonal, d = off-diagonal, c = right-hand side.
    d[0] = max(TINY_NUMBER, x[1] - x[0])
    c[1] = (y[1] - y[0]) / d[0]
    for i in range(1, nm1):
        d[i] = max(TINY_NUMBER, x[i + 1] - x[i])
        b[i] = 2.0 * (d[i - 1] + d[i])
        c[i + 1] = (y[i + 1] - y[i]) / d[i]
        c[i] = c[i + 1] - c[i]
    # End conditions: third derivatives at both ends from divided differences.
    b[0] = -d[0]
    b[nm1] = -d[nm2]
    c[0] = 0.0
    c[nm1] = 0.0
    if n > 3:
        d31 = max(TINY_NUMBER, x[3] - x[1])
        d20 = max(TINY_NUMBER, x[2] - x[0])
        d1 = max(TINY_NUMBER, x[nm1] - x[n - 3])
        d2 = max(TINY_NUMBER, x[nm2] - x[n - 4])
        d30 = max(TINY_NUMBER, x[3] - x[0])
        d3 = max(TINY_NUMBER, x[nm1] - x[n - 4])
        c[0] = c[2] / d31 - c[1] / d20
        c[nm1] = c[nm2] / d1 - c[n - 3] / d2
        c[0] = c[0] * d[0] * d[0] / d30
        c[nm1] = -c[nm1] * d[nm2] * d[nm2] / d3
    # Forward elimination, then back substitution.
    for i in range(1, n):
        t = d[i - 1] / b[i - 1]
        b[i] -= t * d[i - 1]
        c[i] -= t * c[i - 1]
    c[nm1] /= b[nm1]
    for i in range(nm2, -1, -1):
        c[i] = (c[i] - d[i] * c[i + 1]) / b[i]
    # Polynomial coefficients of each piece.
    b[nm1] = (y[nm1] - y[nm2]) / d[nm2] + d[nm2] * (c[nm2] + 2.0 * c[nm1])
    for i in range(nm1):
        b[i] = (y[i + 1] - y[i]) / d[i] - d[i] * (c[i + 1] + 2.0 * c[i])
        d[i] = (c[i + 1] - c[i]) / d[i]
        c[i] *= 3.0
    c[nm1] *= 3.0
    d[nm1] = d[nm2]
    return b, c, d


@dataclass(frozen=True, eq=False)
class PiecewiseLinearFunction:
    """OpenSim ``PiecewiseLinearFunction``: straight lines between the (x, y) points, continued
    past the ends with the first/last slope; its second derivative is 0."""

    x: tuple[float, ...]
    y: tuple[float, ...]
    kind: ClassVar[str] = "PiecewiseLinearFunction"
    _knots: np.ndarray = field(init=False, repr=False)
    _y: np.ndarray = field(init=False, repr=False)
    _slopes: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        knots = np.asarray(self.x, dtype=float)
        values = np.asarray(self.y, dtype=float)
        if knots.ndim != 1 or knots.size < 2 or knots.shape != values.shape:
            raise ValueError("a PiecewiseLinearFunction needs at least two (x, y) points")
        slopes = np.empty(knots.size)
        slopes[:-1] = np.diff(values) / np.maximum(TINY_NUMBER, np.diff(knots))
        slopes[-1] = slopes[-2]
        for name, array in (("_knots", knots), ("_y", values), ("_slopes", slopes)):
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PiecewiseLinearFunction) and (self.x, self.y) == (
            other.x,
            other.y,
        )

    def __hash__(self) -> int:
        return hash((self.kind, self.x, self.y))

    def __call__(self, x) -> np.ndarray:
        x = _as_array(x)
        first, last = self._knots[0], self._knots[-1]
        k = _segment_index(self._knots, x)
        inside = self._y[k] + (x - self._knots[k]) * self._slopes[k]
        below = self._y[0] + (x - first) * self._slopes[0]
        above = self._y[-1] + (x - last) * self._slopes[-1]
        return _ends_then_outside(x, first, last, inside, self._y[0], self._y[-1], below, above)

    def derivative(self, x, order: int = 1) -> np.ndarray:
        _check_order(order)
        x = _as_array(x)
        if order == 2:
            return np.zeros(x.shape)
        k = _segment_index(self._knots, x)
        result = np.where(x < self._knots[0], self._slopes[0], self._slopes[k])
        return np.where(x > self._knots[-1], self._slopes[-1], result)


Function = (
    Constant
    | LinearFunction
    | PolynomialFunction
    | MultiplierFunction
    | SimmSpline
    | PiecewiseLinearFunction
)

# XML element names OpenSim 4.6 reads as each class ("NaturalCubicSpline" is an alias).
FUNCTION_KINDS: dict[str, str] = {
    "Constant": "Constant",
    "LinearFunction": "LinearFunction",
    "PolynomialFunction": "PolynomialFunction",
    "MultiplierFunction": "MultiplierFunction",
    "SimmSpline": "SimmSpline",
    "NaturalCubicSpline": "SimmSpline",
    "PiecewiseLinearFunction": "PiecewiseLinearFunction",
}


def value_and_slope(function: Function, x) -> tuple[np.ndarray, np.ndarray]:
    """``(function(x), function.derivative(x))``, in one pass where the function offers it
    (SimmSpline, MultiplierFunction)."""
    method = getattr(function, "value_and_slope", None)
    if method is not None:
        return method(x)
    return function(x), function.derivative(x)


def is_identity(function: Function) -> bool:
    """True for ``LinearFunction(1, 0)``: the axis displacement is the coordinate itself."""
    return (
        isinstance(function, LinearFunction) and function.slope == 1.0 and function.intercept == 0.0
    )


def is_constant(function: Function) -> bool:
    """True when the function does not depend on its argument."""
    if isinstance(function, Constant):
        return True
    if isinstance(function, MultiplierFunction):
        return function.scale == 0.0 or is_constant(function.function)
    if isinstance(function, LinearFunction):
        return function.slope == 0.0
    if isinstance(function, PolynomialFunction):
        return len(function.coefficients) <= 1
    return False


def constant_value(function: Function) -> float:
    """The value of a function for which :func:`is_constant` is true."""
    return float(function(0.0))
