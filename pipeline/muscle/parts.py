"""The named parts a Hill-type muscle-tendon unit is composed of.

Every part is a small frozen dataclass holding its published parameters, with vectorised
methods (NumPy arrays in, arrays out). SI units throughout: metres, newtons, seconds.

Conventions shared by all parts:

- Contractile-element (CE) velocity is *lengthening positive* (OpenSim's convention); the
  seeds' papers write shortening positive, and each part converts at its boundary.
- A force-velocity part maps a force-velocity multiplier ``f_v`` (CE active force divided by
  ``activation × force-length × F0``, or by the force-axis scaling the paper uses) to a CE
  velocity (:meth:`velocity`) and back (:meth:`multiplier`).
- A series element maps its length (m) to force (N) and back.

Seeds: 000 McGowan et al. 2010, 002 van Ingen Schenau et al. 1988, 003 Sandercock and Heckman
1997, 004 the Aplysia I1/I3 model. Thelen 2003 parts follow OpenSim 4.6's ``Thelen2003Muscle``
(opensim-core ``OpenSim/Actuators/Thelen2003Muscle.cpp``), not the 2003 paper's rounded numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from histact.muscle.depression import (
    DEFAULT_SHORTENING_SPEED,
    DEFAULT_TAU_WORK_GAIN,
    DepressionState,
    force_depression,
    force_depression_series,
    work_increments,
)


def _hill_shortening(f, a_relative, b):
    """Hill's hyperbola ``V = b (1 - f)/(f + a')`` (shortening positive), continued linearly
    below f = 0 (a negative CE force has no physiological meaning; this keeps V finite)."""
    f = np.asarray(f, dtype=float)
    slope_at_zero = -b * (1.0 + a_relative) / a_relative**2
    hyperbola = b * (1.0 - f) / (np.maximum(f, 0.0) + a_relative)
    return np.where(f >= 0.0, hyperbola, b / a_relative + slope_at_zero * f)


def _hill_multiplier(shortening, a_relative, b):
    """Inverse of :func:`_hill_shortening` (for V >= 0)."""
    v = np.asarray(shortening, dtype=float)
    v_max = b / a_relative
    slope_at_zero = -b * (1.0 + a_relative) / a_relative**2
    with np.errstate(divide="ignore", invalid="ignore"):
        hyperbola = (b - a_relative * v) / (b + v)
    return np.where(v <= v_max, hyperbola, (v - v_max) / slope_at_zero)


# ----------------------------------------------------------------------------------------------
# Active force-length
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ThelenActiveForceLength:
    """Gaussian active force-length curve of OpenSim's ``Thelen2003Muscle::calcfal``.

    ``f_l = exp(-(l/l_opt - 1)² / KshapeActive)`` (Thelen 2003, Eq. 3; OpenSim default 0.45).
    """

    optimal_length: float
    kshape_active: float = 0.45

    def value(self, length):
        from histact.algorithms.muscle_force import thelen_fal

        return thelen_fal(np.asarray(length, dtype=float) / self.optimal_length, self.kshape_active)


@dataclass(frozen=True)
class QuadraticForceLength:
    """Second-order CE force-length fit of van Ingen Schenau et al. 1988 (seed 002, Methods).

    The paper fits ``F = a_o + a_1 (x - x_o) + a_2 (x - x_o)²`` to five or six points around the
    optimum and prints no constants. Normalised by ``F_o``: ``a_o = 1`` (F_o lies on the curve)
    and ``a_1 = 0`` (x_o is the optimum); the curvature is given by ``half_width``, the distance
    from ``x_o`` at which the parabola reaches zero: ``a_2 = -1 / half_width²``. Clipped at 0.
    """

    optimal_length: float
    half_width: float

    def value(self, length):
        offset = np.asarray(length, dtype=float) - self.optimal_length
        return np.clip(1.0 - (offset / self.half_width) ** 2, 0.0, None)


@dataclass(frozen=True)
class QuarticForceLength:
    """Fourth-order length-tension polynomial scaled by width, Sandercock & Heckman 1997 Eq. 3.

    ``g(x) = p((x - L_o) / W)`` with ``p`` the "idealized LT function" fitted by a fourth-order
    polynomial (seed 003, Methods). The seed prints neither the idealised polynomial nor L_o and
    W; the default ``p(u) = (1 - u²)² = 1 - 2u² + u⁴`` is the symmetric quartic with a smooth
    maximum of 1 at L_o and zeros at L_o ± W. ``coefficients`` are those of u⁰..u⁴. Clipped at 0
    and set to 0 outside |u| > 1.
    """

    optimal_length: float
    width: float
    coefficients: tuple[float, float, float, float, float] = (1.0, 0.0, -2.0, 0.0, 1.0)

    def value(self, length):
        u = (np.asarray(length, dtype=float) - self.optimal_length) / self.width
        polynomial = np.polynomial.polynomial.polyval(u, self.coefficients)
        return np.where(np.abs(u) <= 1.0, np.clip(polynomial, 0.0, None), 0.0)


@dataclass(frozen=True)
class CubicForceLength:
    """Cubic active length-tension of the Aplysia I1/I3 model (seed 004, Eq. 15 and Eq. 36).

    ``LT(l̃_m) = Y1 l̃³ + Y2 l̃² + Y3 l̃ + Y4`` with ``l̃_m = L_m / L_mto``; published
    Y = (5.44, -21.15, 25.16, -8.49) (Eq. 36; Table 2, animal 3). Clipped at 0.
    """

    optimal_length: float
    coefficients: tuple[float, float, float, float] = (5.44, -21.15, 25.16, -8.49)

    def value(self, length):
        normalized = np.asarray(length, dtype=float) / self.optimal_length
        y1, y2, y3, y4 = self.coefficients
        return np.clip(((y1 * normalized + y2) * normalized + y3) * normalized + y4, 0.0, None)


# ----------------------------------------------------------------------------------------------
# Force-velocity (concentric and eccentric branches)
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ThelenForceVelocity:
    """Force-velocity of OpenSim's ``Thelen2003Muscle`` (``calcdlceN``; Thelen 2003 Eqs. 6-7).

    Normalised lengthening velocity ``v/(v_max l_opt)`` as a function of the multiplier ``f_v``:
    concentric ``(0.25 + 0.75a)(f_v - 1)/(1 + f_v/A_f)``; eccentric
    ``(0.25 + 0.75a)(f_v - 1)(F_len - 1)/((2 + 2/A_f)(F_len - f_v))``; linear extrapolation
    below ``f_v = 0`` and above ``threshold × F_len`` (OpenSim's ``fv_linear_extrap_threshold``).
    OpenSim 4.6 defaults: A_f = 0.25, F_len = 1.4, threshold 0.95, v_max = 10 l_opt/s.
    (OpenSim writes these in terms of ``a·f_l·f_v``; ``a·f_l`` cancels.)
    """

    optimal_length: float
    max_contraction_velocity: float = 10.0  # optimal fibre lengths per second
    af: float = 0.25
    flen: float = 1.4
    extrapolation_threshold: float = 0.95
    _constants: tuple[float, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        gain = (2.0 + 2.0 / self.af) / (self.flen - 1.0)  # eccentric b = gain·(F_len - f_v)
        upper = self.extrapolation_threshold * self.flen
        # Per unit of (0.25 + 0.75a): velocity and slope at the upper extrapolation point.
        v_upper = (upper - 1.0) / (gain * (self.flen - upper))
        slope_upper = 1.0 / (gain * (self.flen - upper)) + (upper - 1.0) / (
            gain * (self.flen - upper) ** 2
        )
        scale = self.max_contraction_velocity * self.optimal_length
        object.__setattr__(self, "_constants", (gain, upper, v_upper, slope_upper, scale))

    def normalized_velocity(self, multiplier, activation):
        fv = np.asarray(multiplier, dtype=float)
        gain, upper, v_upper, slope_upper, _ = self._constants
        scale = 0.25 + 0.75 * np.asarray(activation, dtype=float)
        concentric = (fv - 1.0) / (1.0 + np.maximum(fv, 0.0) / self.af)
        below = (1.0 + 1.0 / self.af) * fv - 1.0
        eccentric = (fv - 1.0) / (gain * (self.flen - np.minimum(fv, upper)))
        above = v_upper + slope_upper * (fv - upper)
        shape = np.where(
            fv <= 1.0,
            np.where(fv <= 0.0, below, concentric),
            np.where(fv < upper, eccentric, above),
        )
        return scale * shape

    def velocity(self, multiplier, activation):
        return self.normalized_velocity(multiplier, activation) * self._constants[4]

    def multiplier(self, velocity, activation):
        """Invert :meth:`velocity` in closed form, branch by branch."""
        gain, upper, v_upper, slope_upper, scale_v = self._constants
        scale = 0.25 + 0.75 * np.asarray(activation, dtype=float)
        d = np.asarray(velocity, dtype=float) / scale_v / scale  # per unit of (0.25 + 0.75a)
        with np.errstate(divide="ignore", invalid="ignore"):
            concentric = (1.0 + d) / (1.0 - d / self.af)
            eccentric = (d * gain * self.flen + 1.0) / (1.0 + d * gain)
            below = (d + 1.0) / (1.0 + 1.0 / self.af)
            above = upper + (d - v_upper) / slope_upper
        return np.where(
            d <= 0.0,
            np.where(d <= -1.0, below, concentric),
            np.where(d < v_upper, eccentric, above),
        )

    def activation_for_force(self, velocity, force_ratio, history_ratio=0.0):
        """The activation ``a`` with ``a·(f_v(v, a) + h) = T`` at the fibre velocity ``v``.

        ``force_ratio`` T is the active fibre force over ``F0·f_l``; ``history_ratio`` h a
        force per unit activation over ``F0·f_l`` added to the active force (seed 001 Eq. 4's
        ``dF_mod = K_hist·W·A`` with Eq. 7's balance c: ``h = c·K_hist·W/(F0·f_l·cos α)``; 0:
        none). The activation enters :meth:`multiplier` only through the velocity scale
        ``s = 0.25 + 0.75a`` (``d = V/s``, ``V = v/(v_max·l_opt)``), and on each of its four
        branches ``a·(f_v + h) = T`` is a quadratic in ``a`` once multiplied by the branch's
        denominator: the positive root of the branch that contains ``d(a)`` is the answer
        (the whole-trial inverse without a bisection). NaN where no branch holds a root (a
        force the unit cannot produce at any activation, e.g. ``f_v + h <= 0``); 0 where
        ``T <= 0``.
        """
        gain, upper, v_upper, slope_upper, scale_v = self._constants
        V = np.asarray(velocity, dtype=float) / scale_v
        T = np.asarray(force_ratio, dtype=float)
        h = np.asarray(history_ratio, dtype=float)
        V, T, h = np.broadcast_arrays(V, T, h)
        k_below = 1.0 / (1.0 + 1.0 / self.af)
        beta = upper * slope_upper - v_upper
        p = V / self.af
        branches = (  # (A2, A1, A0, lowest d, highest d) of A2·a² + A1·a + A0 = 0
            (0.75 * (k_below + h), k_below * (V + 0.25) + 0.25 * h - 0.75 * T, -0.25 * T,
             -np.inf, -1.0),
            (0.75 * (1.0 + h), 0.25 + V + h * (0.25 - p) - 0.75 * T, -T * (0.25 - p), -1.0, 0.0),
            (0.75 * (1.0 + h), V * gain * self.flen + 0.25 + h * (0.25 + V * gain) - 0.75 * T,
             -T * (0.25 + V * gain), 0.0, v_upper),
            (0.75 * (beta + h * slope_upper), 0.25 * beta + V + 0.25 * h * slope_upper
             - 0.75 * T * slope_upper, -0.25 * T * slope_upper, v_upper, np.inf),
        )  # fmt: skip
        activation = np.full(V.shape, np.nan)
        with np.errstate(divide="ignore", invalid="ignore"):
            for a2, a1, a0, low, high in branches:
                root = np.sqrt(a1 * a1 - 4.0 * a2 * a0)
                q = -0.5 * (a1 + np.copysign(root, a1))
                # The positive root, computed without cancellation (a0 <= 0 < a2).
                candidate = np.where(a1 >= 0.0, a0 / q, q / a2)
                candidate = np.where(a2 == 0.0, -a0 / a1, candidate)
                d = V / (0.25 + 0.75 * candidate)
                inside = (candidate >= 0.0) & (d > low) & (d <= high)
                activation = np.where(np.isnan(activation) & inside, candidate, activation)
        return np.where(T <= 0.0, 0.0, activation)


@dataclass(frozen=True)
class HillMashimaForceVelocity:
    """Hill's hyperbola for shortening and Mashima et al.'s branch for lengthening.

    Sandercock & Heckman 1997 (seed 003) Eqs. 1-2 and, with activation scaling the force axis
    only, Eqs. 5-6: with ``f = F / (A g P_o)`` and shortening speed ``V``,
    ``V = b_o (1 - f)/(f + a_o/P_o)`` for ``f <= 1`` (Hill) and
    ``V = d_o (1 - f)/(2 - f + c_o/P_o)`` for ``f > 1`` (Mashima; force asymptote
    ``(2 + c_o/P_o) P_o``). The seed's text omits the equation images; this is the standard
    Hill/Mashima pair its Methods describe. ``b_o = (a_o/P_o) V_max``. Beyond 95 % of the way
    from 1 to the asymptote the lengthening branch continues linearly (as OpenSim does for
    Thelen's curve), so that a force above the asymptote still has a finite velocity.
    """

    a_relative: float  # a_o / P_o
    max_shortening_velocity: float  # m/s, V_max = b_o P_o / a_o
    c_relative: float  # c_o / P_o
    d: float  # m/s
    extrapolation_fraction: float = 0.95

    @property
    def b(self) -> float:
        return self.a_relative * self.max_shortening_velocity

    @property
    def _f_threshold(self) -> float:
        return 1.0 + self.extrapolation_fraction * (1.0 + self.c_relative)

    def _eccentric(self, f):
        asymptote = 2.0 + self.c_relative
        return self.d * (1.0 - f) / (asymptote - f)

    def _eccentric_slope(self, f):
        asymptote = 2.0 + self.c_relative
        return self.d * (1.0 - asymptote) / (asymptote - f) ** 2

    def velocity(self, multiplier, activation=None):
        f = np.asarray(multiplier, dtype=float)
        f_t = self._f_threshold
        capped = np.minimum(f, f_t)
        eccentric = self._eccentric(capped) + self._eccentric_slope(capped) * (f - capped)
        concentric = _hill_shortening(f, self.a_relative, self.b)
        return -np.where(f <= 1.0, concentric, eccentric)

    def multiplier(self, velocity, activation=None):
        shortening = -np.asarray(velocity, dtype=float)
        f_t = self._f_threshold
        v_t = float(self._eccentric(f_t))
        concentric = _hill_multiplier(shortening, self.a_relative, self.b)
        with np.errstate(divide="ignore", invalid="ignore"):
            eccentric = (self.d - shortening * (2.0 + self.c_relative)) / (self.d - shortening)
        beyond = f_t + (shortening - v_t) / float(self._eccentric_slope(f_t))
        eccentric = np.where(shortening < v_t, beyond, eccentric)
        return np.where(shortening >= 0.0, concentric, eccentric)


@dataclass(frozen=True)
class VanIngenSchenauForceVelocity:
    """Hill's hyperbola for shortening and a second-order fit for lengthening (seed 002).

    Shortening (``f <= 1``): ``v = b (1 - f)/(f + a/F_o)`` with ``a/F_o`` from Table 1 and
    ``b = (a/F_o) V_max``. Lengthening: ``v = A_0 + A_1 f + A_2 f²`` fitted through ``(1, 0)``
    and two eccentric data points between 0 and -6 mm/s (Methods, "Force-velocity relation");
    the paper prints neither V_max nor the eccentric points (Fig. 5 is not in the text), so both
    are parameters here. If the parabola turns back (dv/df reaches 0 beyond f = 1), the
    lengthening branch continues linearly from 95 % of the way to that vertex, keeping velocity
    monotonic in force. Velocities are shortening-positive in the paper; :meth:`velocity`
    returns lengthening-positive.
    """

    a_relative: float
    max_shortening_velocity: float  # m/s
    eccentric_points: tuple[tuple[float, float], tuple[float, float]]  # (f, v shortening-positive)
    _coefficients: tuple[float, float, float] = field(init=False, repr=False)
    _f_threshold: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        (f1, v1), (f2, v2) = self.eccentric_points
        matrix = np.array([[1.0, 1.0, 1.0], [1.0, f1, f1**2], [1.0, f2, f2**2]])
        a0, a1, a2 = (float(c) for c in np.linalg.solve(matrix, np.array([0.0, v1, v2])))
        if a1 + 2.0 * a2 >= 0.0:
            raise ValueError("eccentric points must give a velocity that falls as force rises")
        threshold = math.inf
        if a2 > 0.0:  # convex: dv/df = 0 at the vertex -a1/(2 a2) > 1
            threshold = 1.0 + 0.95 * (-a1 / (2.0 * a2) - 1.0)
        object.__setattr__(self, "_coefficients", (a0, a1, a2))
        object.__setattr__(self, "_f_threshold", threshold)

    @property
    def eccentric_coefficients(self) -> tuple[float, float, float]:
        """``(A_0, A_1, A_2)`` of ``v = A_0 + A_1 f + A_2 f²`` (shortening-positive v, m/s)."""
        return self._coefficients

    @property
    def b(self) -> float:
        return self.a_relative * self.max_shortening_velocity

    def _eccentric_shortening(self, f):
        a0, a1, a2 = self._coefficients
        capped = np.minimum(f, self._f_threshold)
        value = a0 + a1 * capped + a2 * capped**2
        return value + (a1 + 2.0 * a2 * capped) * (f - capped)

    def velocity(self, multiplier, activation=None):
        f = np.asarray(multiplier, dtype=float)
        concentric = _hill_shortening(f, self.a_relative, self.b)
        return -np.where(f <= 1.0, concentric, self._eccentric_shortening(f))

    def multiplier(self, velocity, activation=None):
        shortening = -np.asarray(velocity, dtype=float)
        a0, a1, a2 = self._coefficients
        concentric = _hill_multiplier(shortening, self.a_relative, self.b)
        with np.errstate(divide="ignore", invalid="ignore"):
            if a2 == 0.0:
                eccentric = (shortening - a0) / a1
            else:
                # Root of a2 f² + a1 f + (a0 - v) = 0 on the monotonic branch through (1, 0).
                discriminant = np.maximum(a1 * a1 - 4.0 * a2 * (a0 - shortening), 0.0)
                eccentric = (-a1 - np.sqrt(discriminant)) / (2.0 * a2)
        f_t = self._f_threshold
        if math.isfinite(f_t):
            v_t = a0 + a1 * f_t + a2 * f_t**2
            beyond = f_t + (shortening - v_t) / (a1 + 2.0 * a2 * f_t)
            eccentric = np.where(shortening < v_t, beyond, eccentric)
        return np.where(shortening >= 0.0, concentric, eccentric)


@dataclass(frozen=True)
class DoubleExponentialInverseForceVelocity:
    """Inverse force-velocity of the Aplysia I1/I3 model (seed 004, Eq. 21 and Eq. 37).

    ``ṽ_m = -E1 exp(E2 (FV - E3)) + E4 exp(E5 FV)`` in optimal lengths per second, shortening
    positive; published E = (0.84, 6.37, 1.69, 1.36, -5.07) (Eq. 37, the fit to the median
    data that Section 3.4 combines into the model; none of Table 2's per-animal IFV rows
    equals it, e.g. animal 3 lists 1.17, 13.52, 1.60, 15.36, -10.78). ``max_multiplier`` caps
    FV before the exponential (the fit is used far beyond its data only when activation → 0);
    :meth:`multiplier` inverts the curve by bisection, so inverse and forward agree exactly.
    """

    optimal_length: float
    coefficients: tuple[float, float, float, float, float] = (0.84, 6.37, 1.69, 1.36, -5.07)
    max_multiplier: float = 2.2

    def normalized_shortening(self, multiplier):
        e1, e2, e3, e4, e5 = self.coefficients
        fv = np.minimum(np.asarray(multiplier, dtype=float), self.max_multiplier)
        return -e1 * np.exp(e2 * (fv - e3)) + e4 * np.exp(e5 * fv)

    def velocity(self, multiplier, activation=None):
        return -self.normalized_shortening(multiplier) * self.optimal_length

    def multiplier(self, velocity, activation=None):
        target = -np.asarray(velocity, dtype=float) / self.optimal_length
        low = np.full(target.shape, -1.0)
        high = np.full(target.shape, self.max_multiplier)
        for _ in range(60):  # the curve decreases monotonically in FV over [-1, max_multiplier]
            middle = 0.5 * (low + high)
            too_fast = self.normalized_shortening(middle) > target
            low = np.where(too_fast, middle, low)
            high = np.where(too_fast, high, middle)
        return 0.5 * (low + high)


# ----------------------------------------------------------------------------------------------
# Passive elements
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ThelenPassiveForceLength:
    """Passive fibre force of OpenSim's ``Thelen2003Muscle::calcfpe`` (Thelen 2003, Eq. 2).

    ``f_pe = (exp(k_pe (l̃ - 1)/e_0) - 1)/(exp(k_pe) - 1)`` for ``l̃ > 1``, else 0; OpenSim
    defaults k_pe = KshapePassive = 5, e_0 = FmaxMuscleStrain = 0.6. Acts in parallel with the
    contractile element (along the fibre).
    """

    optimal_length: float
    kshape_passive: float = 5.0
    fmax_muscle_strain: float = 0.6
    placement: str = "fiber"

    def value(self, length):
        from histact.algorithms.muscle_force import thelen_fpe

        normalized = np.asarray(length, dtype=float) / self.optimal_length
        return thelen_fpe(normalized, self.kshape_passive, self.fmax_muscle_strain)


@dataclass(frozen=True)
class AplysiaPassiveForceLength:
    """Passive force of the Aplysia I1/I3 model (seed 004, Eq. 16 and Eq. 34).

    ``f_PE = C1 + C2 exp(C3 l̃_mt - C4)`` for ``l̃_mt >= 0.87`` and 0 below, with
    C = (-1.89, 1.70, 0.75, 0.55) (Table 2, animal 3). A function of the whole muscle length
    ``L_mt/L_mto``: the element is parallel to both CE and SEE (Eq. 1). Clipped at 0.
    """

    optimal_length: float
    coefficients: tuple[float, float, float, float] = (-1.89, 1.70, 0.75, 0.55)
    onset: float = 0.87
    placement: str = "muscle_tendon_unit"

    def value(self, length):
        normalized = np.asarray(length, dtype=float) / self.optimal_length
        c1, c2, c3, c4 = self.coefficients
        curve = c1 + c2 * np.exp(c3 * normalized - c4)
        return np.where(normalized < self.onset, 0.0, np.clip(curve, 0.0, None))


# ----------------------------------------------------------------------------------------------
# Series elements
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ThelenTendonForceLength:
    """Tendon of OpenSim's ``Thelen2003Muscle::calcfse`` (Thelen 2003, Eq. 5, exact constants).

    Exponential toe ``F_toe (exp(k_toe ε/ε_toe) - 1)/(exp(k_toe) - 1)`` up to ``ε_toe`` and linear
    ``k_lin (ε - ε_toe) + F_toe`` above, with F_toe = 0.33, k_toe = 3 and OpenSim's exact
    ``ε_toe = 99 e_0 e³/(166 e³ - 67)``, ``k_lin = 0.67/(e_0 - ε_toe)``; e_0 = FmaxTendonStrain
    (OpenSim 4.6 default 0.04; gait2354 uses 0.033).
    """

    slack_length: float
    max_isometric_force: float
    fmax_tendon_strain: float = 0.04
    k_toe: float = 3.0
    f_toe: float = 0.33

    @property
    def toe_strain(self) -> float:
        e3 = math.exp(3.0)
        return 99.0 * self.fmax_tendon_strain * e3 / (166.0 * e3 - 67.0)

    @property
    def linear_stiffness(self) -> float:
        return 0.67 / (self.fmax_tendon_strain - self.toe_strain)

    def normalized_force(self, strain):
        x = np.asarray(strain, dtype=float)
        e_toe = self.toe_strain
        toe_scale = self.f_toe / (math.exp(self.k_toe) - 1.0)
        toe = toe_scale * np.expm1((self.k_toe / e_toe) * np.minimum(np.maximum(x, 0.0), e_toe))
        linear = self.linear_stiffness * (x - e_toe) + self.f_toe
        return np.where(x > e_toe, linear, toe)

    def force(self, length):
        strain = np.asarray(length, dtype=float) * (1.0 / self.slack_length) - 1.0
        return self.normalized_force(strain) * self.max_isometric_force

    def length(self, force):
        f = np.clip(np.asarray(force, dtype=float) / self.max_isometric_force, 0.0, None)
        e_toe = self.toe_strain
        toe = e_toe / self.k_toe * np.log1p(f * (math.exp(self.k_toe) - 1.0) / self.f_toe)
        linear = e_toe + (f - self.f_toe) / self.linear_stiffness
        strain = np.where(f > self.f_toe, linear, toe)
        return (1.0 + strain) * self.slack_length


@dataclass(frozen=True)
class QuadraticSeriesElement:
    """Undamped series element ``F = k_s Δl²`` of van Ingen Schenau et al. 1988 (seed 002, Eq. 1).

    ``k_s`` in N m⁻² from Table 1; ``Δl`` is the extension beyond ``slack_length``.
    """

    stiffness: float  # k_s, N/m²
    slack_length: float

    def force(self, length):
        extension = np.maximum(np.asarray(length, dtype=float) - self.slack_length, 0.0)
        return self.stiffness * extension**2

    def length(self, force):
        f = np.clip(np.asarray(force, dtype=float), 0.0, None)
        return self.slack_length + np.sqrt(f / self.stiffness)

    def extension_at(self, force: float) -> float:
        """``Δl = √(F/k_s)``: the extension at a given force."""
        return math.sqrt(force / self.stiffness)


@dataclass(frozen=True)
class LinearSeriesElement:
    """Linear series element ``F = k (l - l_slack)`` (seed 003 linear SE; seed 004 Eq. 6).

    Sandercock & Heckman: stiffness normalised by P_o, 0.4-0.7 per mm, k = 0.6 in Fig. 6.
    Aplysia I1/I3: ``f̃_SEE = K_t l̃_t`` with K_t = 11.95 (F_mto per L_mto) and slack 0 (Table 1).
    Compressive forces are clipped to 0.
    """

    stiffness: float  # N/m
    slack_length: float = 0.0

    def force(self, length):
        return self.stiffness * np.maximum(np.asarray(length, dtype=float) - self.slack_length, 0.0)

    def length(self, force):
        return (
            self.slack_length + np.clip(np.asarray(force, dtype=float), 0.0, None) / self.stiffness
        )


@dataclass(frozen=True)
class ExponentialLinearSeriesElement:
    """Piecewise exponential-linear series element, Sandercock & Heckman 1997 Eq. 7.

    ``F = a_e (exp(b_e x) - 1)`` below the transition force ``f_el`` and
    ``F = f_el + k (x - x_el)`` above it, ``x`` the extension. Fig. 6 uses f_el = 0.5 P_o and
    1.0 P_o with the linear part's k = 0.6 P_o/mm; the seed prints no a_e, b_e. Force and
    stiffness are continuous at the transition, which leaves one free constant; it is fixed by
    ``toe_stiffness_ratio`` = (stiffness at zero force)/k (default 0.1, an assumption):
    ``b_e = k (1 - r)/f_el``, ``a_e = r f_el/(1 - r)``.
    """

    transition_force: float  # f_el, N
    stiffness: float  # k of the linear segment, N/m
    slack_length: float = 0.0
    toe_stiffness_ratio: float = 0.1

    @property
    def b_e(self) -> float:
        return self.stiffness * (1.0 - self.toe_stiffness_ratio) / self.transition_force

    @property
    def a_e(self) -> float:
        r = self.toe_stiffness_ratio
        return r * self.transition_force / (1.0 - r)

    @property
    def transition_extension(self) -> float:
        return math.log1p(self.transition_force / self.a_e) / self.b_e

    def force(self, length):
        x = np.maximum(np.asarray(length, dtype=float) - self.slack_length, 0.0)
        x_el = self.transition_extension
        toe = self.a_e * np.expm1(self.b_e * np.minimum(x, x_el))
        linear = self.transition_force + self.stiffness * (x - x_el)
        return np.where(x > x_el, linear, toe)

    def length(self, force):
        f = np.clip(np.asarray(force, dtype=float), 0.0, None)
        toe = np.log1p(np.minimum(f, self.transition_force) / self.a_e) / self.b_e
        linear = self.transition_extension + (f - self.transition_force) / self.stiffness
        return self.slack_length + np.where(f > self.transition_force, linear, toe)


@dataclass(frozen=True)
class DampedSeriesPart:
    """Visco-elastic part in series with the undamped SE, van Ingen Schenau et al. 1988 (Fig. 2).

    A quadratic spring ``k_v e²`` in parallel with a linear dashpot ``k_d ė``; Results: a slight
    improvement with ``k_d = 200 N s m⁻¹`` and ``k_v = 5·10⁶ N m⁻²``. (The Results sentence swaps
    the two names; the units decide which is which.) State: the extension ``e``;
    ``ė = (F - k_v e|e|)/k_d`` with ``F`` the force through the series chain.
    """

    spring_constant: float = 5.0e6  # k_v, N/m²
    damping: float = 200.0  # k_d, N s/m

    def extension_rate(self, force, extension):
        e = np.asarray(extension, dtype=float)
        return (
            np.asarray(force, dtype=float) - self.spring_constant * e * np.abs(e)
        ) / self.damping

    def static_extension(self, force):
        return np.sqrt(np.clip(np.asarray(force, dtype=float), 0.0, None) / self.spring_constant)


# ----------------------------------------------------------------------------------------------
# Activation dynamics and the stimulation-to-drive map
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ThelenActivationDynamics:
    """First-order activation of OpenSim's ``MuscleFirstOrderActivationDynamicModel``.

    ``da/dt = (u - a)/τ`` with ``τ = τ_a (0.5 + 1.5a)`` when ``u > a`` and ``τ_d/(0.5 + 1.5a)``
    otherwise, ``a`` clamped to [a_min, 1] (Thelen 2003 Eq. 1; OpenSim 4.6 defaults
    τ_a = 0.015 s, τ_d = 0.05 s, a_min = 0.01). The state is the activation itself.
    """

    activation_time_constant: float = 0.015
    deactivation_time_constant: float = 0.050
    minimum_activation: float = 0.01

    def activation(self, state):
        return np.minimum(np.maximum(state, self.minimum_activation), 1.0)

    def derivative(self, state, excitation):
        a = self.activation(state)
        u = np.asarray(excitation, dtype=float)
        tau = np.where(
            u > a,
            self.activation_time_constant * (0.5 + 1.5 * a),
            self.deactivation_time_constant / (0.5 + 1.5 * a),
        )
        return (u - a) / tau

    def steady_state(self, excitation):
        return np.clip(np.asarray(excitation, dtype=float), self.minimum_activation, 1.0)

    def excitation(self, activation, activation_rate):
        """Invert :meth:`derivative`: the excitation that produces ``activation_rate``."""
        a = np.clip(np.asarray(activation, dtype=float), self.minimum_activation, 1.0)
        rate = np.asarray(activation_rate, dtype=float)
        rising = a + rate * self.activation_time_constant * (0.5 + 1.5 * a)
        falling = a + rate * self.deactivation_time_constant / (0.5 + 1.5 * a)
        return np.where(rate > 0.0, rising, falling)


@dataclass(frozen=True)
class ThresholdActivationDynamics:
    """Activation of the Aplysia I1/I3 model (seed 004, Eqs. 30-31; Table 1).

    ``da'/dt = (u - [β + (1 - β) u] a')/τ`` and ``a = g (a' - a_0)`` clipped to [0, 1]; the time
    constant of ``a'`` is τ at full drive (u = 1) and τ/β with no drive (u = 0). Table 1:
    τ = 0.60 s, β = 0.15, a_0 = 0.74, g = 3.82 (Table 2 lists g = 3.85 for the animal whose
    force-frequency fit Eq. 38 is; Table 1 is used). The state is ``a'``.
    """

    time_constant: float = 0.60
    beta: float = 0.15
    threshold: float = 0.74
    gain: float = 3.82

    def activation(self, state):
        return np.minimum(np.maximum(self.gain * (np.asarray(state) - self.threshold), 0.0), 1.0)

    def derivative(self, state, drive):
        u = np.asarray(drive, dtype=float)
        a_prior = np.asarray(state, dtype=float)
        return (u - (self.beta + (1.0 - self.beta) * u) * a_prior) / self.time_constant

    def steady_state(self, drive):
        u = np.asarray(drive, dtype=float)
        return u / (self.beta + (1.0 - self.beta) * u)

    def prior_activation(self, activation):
        """``a' = a/g + a_0`` (valid where 0 < a < 1)."""
        return np.asarray(activation, dtype=float) / self.gain + self.threshold

    def excitation(self, prior_activation, prior_activation_rate):
        """Invert Eq. 30 for the drive ``u`` given ``a'`` and ``da'/dt``."""
        a_prior = np.asarray(prior_activation, dtype=float)
        rate = np.asarray(prior_activation_rate, dtype=float)
        return (self.time_constant * rate + self.beta * a_prior) / (
            1.0 - (1.0 - self.beta) * a_prior
        )


@dataclass(frozen=True)
class SigmoidForceFrequency:
    """Force-frequency sigmoid ``u_f(f) = A1/(A1 + A2 exp(-A3 (f - A4)))`` (seed 004, Eq. 7, 38).

    Published A = (1.55, 7.90, 0.33, 8.33) (Eq. 38; Table 2, animal 8). The fit spans 2-38 Hz;
    with no stimulation (f <= 0) the drive is 0, the paper's "no neural drive" (Discussion 4.3),
    rather than the sigmoid's 0.012 at 0 Hz.
    """

    coefficients: tuple[float, float, float, float] = (1.55, 7.90, 0.33, 8.33)

    def drive(self, frequency):
        f = np.asarray(frequency, dtype=float)
        a1, a2, a3, a4 = self.coefficients
        return np.where(f > 0.0, a1 / (a1 + a2 * np.exp(-a3 * (f - a4))), 0.0)

    def frequency(self, drive):
        """Inverse of :meth:`drive` for 0 < u < 1 (NaN elsewhere)."""
        u = np.asarray(drive, dtype=float)
        a1, a2, a3, a4 = self.coefficients
        with np.errstate(divide="ignore", invalid="ignore"):
            f = a4 - np.log(a1 * (1.0 - u) / (a2 * u)) / a3
        return np.where((u > 0.0) & (u < 1.0), f, np.nan)


# ----------------------------------------------------------------------------------------------
# History modifier
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class McGowanForceDepression:
    """Shortening-induced force depression of McGowan et al. 2010 (seed 000, Eqs. 1-6).

    A named part around :func:`histact.muscle.depression.force_depression` (the project's one
    implementation of the seed's equations; see that module for each equation and its quote):
    ``W_net`` accumulates the work ``F·(-v)·dt`` while active (Eqs. 2-3),
    ``ΔF_static = c·W_net`` with c = 9.43 N/J (Eq. 1), a transient ``ΔF_trans`` starts when
    the shortening velocity rises (Eqs. 4-5) and ``F' = F - ΔF_static - ΔF_trans`` (Eq. 6).
    In forward simulation it is step-wise: the depression computed at ``t_n`` from the state at
    ``t_n`` is subtracted from the contractile force during ``[t_n, t_n+1]``.

    ``work_on``: whose force and velocity make W_i, ``"mtu"`` (the unit's force and
    lengthening velocity: the ergometer's work, on which Herzog et al. 2000 regressed c) or
    ``"fiber"`` (the fibre's). The seed says only "muscle force and velocity". With a compliant
    tendon the fibre keeps shortening, ever more slowly, while force recovers after a ramp, so
    its shortening episode ends later than the unit's; ``"mtu"`` is the default for forward
    simulation. The transient starts at the end of an active shortening episode (velocity back
    above ``-shortening_speed``) and recovers with ``tau_transient·(1 + tau_work_gain·
    ΔF_static/F)``; ``tau_transient`` (0.2 s) and ``tau_work_gain`` (5) are the plug-in's
    assumptions, not published values.
    """

    c_fd: float = 9.43  # N/J
    activation_threshold: float = 0.05
    tau_transient: float = 0.2  # s
    transient: bool = True
    work_on: str = "mtu"
    shortening_speed: float = DEFAULT_SHORTENING_SPEED  # m/s
    tau_work_gain: float = DEFAULT_TAU_WORK_GAIN

    def __post_init__(self) -> None:
        if self.work_on not in ("mtu", "fiber"):
            raise ValueError(f"work_on must be 'mtu' or 'fiber', not {self.work_on!r}")

    @classmethod
    def scaled_to(
        cls,
        optimal_fiber_length: float,
        *,
        c_fd: float = 9.43,
        reference_fiber_length: float = 0.036,
        **kwargs,
    ) -> McGowanForceDepression:
        """The seed's depression for a muscle of another size (not a published rule).

        c = 9.43 N/J was regressed on one cat soleus (l_opt 36 mm, Methods 2.3.1). Read in that
        muscle's own normalised units, ``ΔF/F0 = c·l_ref · W/(F0·l_opt)``: depression as a
        fraction of F0 per unit of work normalised by ``F0·l_opt`` (c·l_ref = 0.339). For
        another muscle this gives ``c' = c·l_ref/l_opt`` in N/J (F0 cancels); for the cat
        soleus itself ``c' = c``. Used for the seed's human knee extension (Results 3.2),
        where the unscaled c depresses the quadriceps by about c × (MTU shortening), ~16 %.
        """
        return cls(c_fd=c_fd * reference_fiber_length / optimal_fiber_length, **kwargs)

    def initial_state(self) -> DepressionState:
        return DepressionState()

    def _parameters(self) -> dict:
        return {
            "c_fd": self.c_fd,
            "activation_threshold": self.activation_threshold,
            "tau_transient": self.tau_transient,
            "transient": self.transient,
            "shortening_speed": self.shortening_speed,
            "tau_work_gain": self.tau_work_gain,
        }

    def series(self, time, activation, lengthening_velocity, force, work_force, force_scale=None):
        """The whole trial at once (frames × muscles; ``c_fd`` may be one per muscle):
        :func:`histact.muscle.depression.force_depression_series` with these parameters."""
        return force_depression_series(
            time, activation, lengthening_velocity, force, work_force=work_force,
            force_scale=force_scale, **self._parameters(),
        )  # fmt: skip

    def step(
        self, state, time, activation, lengthening_velocity, force, work_force, force_scale=None
    ):
        """One step: returns ``(depression, new_state)``; ``depression.total`` in newtons.

        ``force`` is the contractile force without depression (N); ``work_force`` (N) and
        ``lengthening_velocity`` (m/s) are those of :attr:`work_on`.
        """
        return force_depression(
            state,
            time,
            activation,
            lengthening_velocity,
            force,
            work_force=work_force,
            force_scale=force_scale,
            **self._parameters(),
        )


@dataclass(frozen=True)
class KosterinaWorkHistory:
    """Work-based force enhancement and depression of Kosterina et al. 2013 (seed 001, Eqs. 4, 6).

    ``dF_mod = K_hist·W·A`` (Eq. 4) with the running work ``W(t_k) = Σ_{j<=k} F_j·l̇_j·Δt_j``
    (Eq. 6, the paper's right-end-point sum from the trial's first frame; ``integration``
    ``trapezoid`` for the mean power of each interval): ``F`` the unit's force along the
    tendon (the paper's F ≈ F*) and ``l̇`` the fibre's lengthening velocity, so W > 0 is net work
    done *on* the muscle and gives enhancement, W < 0 depression. ``k_hist`` (1/m) is one value
    or one per muscle of a stacked unit; seed 001 assumed 10 m⁻¹ for every muscle. The
    modification acts along the tendon, in parallel with the fibre's force
    (``F+ = F + dF_mod``, Eq. 2). Used by :func:`histact.muscle.simulation.inverse_activation`
    (the activation that, with this modification, meets a demanded force: Eqs. 5 and 7);
    forward simulation with it is not implemented.
    """

    k_hist: float | np.ndarray = 10.0  # 1/m
    integration: str = "rectangle"

    def __post_init__(self) -> None:
        if self.integration not in ("rectangle", "trapezoid"):
            raise ValueError(
                f"integration must be rectangle or trapezoid, not {self.integration!r}"
            )

    def work(self, time, force, fiber_velocity):
        """Eq. (6) at every frame (J): frames × muscles (or frames,) arrays in."""
        power = np.asarray(force, dtype=float) * np.asarray(fiber_velocity, dtype=float)
        if power.ndim == 1:
            return np.cumsum(work_increments(time, power[:, None], self.integration), axis=0)[:, 0]
        return np.cumsum(work_increments(time, power, self.integration), axis=0)

    def modification(self, work, activation):
        """Eq. (4): ``K_hist·W·A`` (N)."""
        return np.asarray(self.k_hist, dtype=float) * work * activation
