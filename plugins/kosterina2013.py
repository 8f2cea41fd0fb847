"""``kosterina2013``: work-based force enhancement/depression and the activation that absorbs it.

Kosterina, Wang, Eriksson & Gutierrez-Farewik (2013), "Force enhancement and force depression
in a modified muscle model used for muscle activation prediction", J Electromyogr Kinesiol
23:759–765, doi:10.1016/j.jelekin.2013.02.008 (seed 001), Eqs. (2)–(7).

What is computed, frame by frame for every muscle (vectorised over frames with ``np.cumsum``):

1. Work, Eq. (6): "The mechanical work was evaluated at a current time by a numerical
   integration over the passed time range of the force multiplied by shortening velocity:
   W = Σ F·l̇·Δt, where F and l̇ are quantities in the time series of intervals Δt."
   ``W(t_k) = Σ_{j=1..k} F_j·l̇_j·(t_j − t_{j−1})`` (``integration=rectangle``, the paper's
   sum, right end point, so only the current and past samples count) or the trapezoid of the
   same power (``integration=trapezoid``); ``W(t_0) = 0``.
2. Modification, Eq. (4): "dF_mod = K_hist·W·A, where K_hist is the history coefficient, and
   W is the mechanical work performed by or on the muscle during the dynamic movement
   (described by the sign of W)"; "the value K_hist = 10 m⁻¹ was assumed to be appropriate for
   all muscles" and "A more correct value for K_hist in human muscle ... may differ for
   different muscles" (hence per-muscle overrides ``K_hist.<muscle>=...``).
3. Activation, Eqs. (3), (5), (7): "A_mod = A − dA_mod = A − dF_mod/(cos(α)·F_lv)" with the
   balance of Eq. (7), "F* + (1 − c)·dF_mod = ((A − c·dA_mod)·F_lv + F_passive)·cos(α) where
   c ∈ [0, 1] ... In the current study the value c = 1 was assumed", so
   ``A_mod = A − c·dF_mod/(cos α·F_lv)``, clipped to [0, 1] (clipped fraction reported per
   muscle), and the total force ``F* + (1 − c)·dF_mod``; with c = 0 this is Eq. (2),
   "F+ = F + dF_mod".

Interpretations where the paper leaves a choice (each a parameter where reasonable):

* Sign of l̇. Eq. (6) says "shortening velocity", but Eq. (1) defines "l̇ denotes time
  derivative of length" and the results fix the sign: "muscle shortening induces FD, and
  muscle lengthening induces FE; dFmod ≥ 0 during stretch–shortening and dFmod ≤ 0 during
  shortening–stretch contraction". So l̇ is the lengthening velocity (> 0 lengthening) and
  W > 0 is net work done *on* the muscle; W > 0 gives enhancement. Not a parameter.
* What F* is: "a force F* (any of the forces in the studied system) is needed to create the
  recorded kinematics" — here the muscle force of static optimization, the table's ``force``;
  A is the activation computed from it ("an activation would be calculated by CMC, which is
  the inverse of Eq. (1)"), the table's ``activation``.
* Which force F. Eq. (6)'s F is the muscle force of Eq. (1), "F = (A·F_lv + F_passive)·cos(α)",
  and the paper "assumed F ≈ F*" (the force computed by CMC/static optimization). Default
  ``work_force=total``: the table's force F* (passive part included); ``work_force=active``
  uses ``A·F_lv·cos α`` only.
* Which length l. Eq. (1)'s l is "the steady-state muscle length l" on which F_lv(l, l̇) and
  F_passive(l) depend, i.e. the fiber. Default ``work_length=fiber``;
  ``work_length=muscle_tendon`` uses the muscle-tendon length.
* The force is not corrected for its own modification inside W (F ≈ F*, as the paper).
* The work window (``work_window``, issue 13). ``cumulative`` (default, the paper's): W
  accumulates over the whole trial from its first frame, enhancement and depression alike:
  "the same function for FE and FD have been incorporated here" and "the hypothesis that
  shortening following stretch eliminates initial FE was neglected". Over long or cyclic
  trials this never forgets (dF/F reached 0.88 in a walking trial's rectus femoris), so:
  ``active`` restarts W at zero whenever the muscle falls inactive (A ≤
  ``activation_threshold``), as seed 000's W_net ("set to zero when the muscle is
  inactive"); ``moving`` keeps only the work of the last ``work_window_s`` seconds,
  ``W(t_k) = Σ_{t_j ∈ (t_k − L, t_k]} F_j·l̇_j·Δt_j``. The choice is recorded in the
  parameters.
* Where |dF_mod|/F* passes 30 % (the range the paper cites: "force enhancement and force
  depression reaches up to 30% of maximum isometric force") the result carries a warning
  (:func:`histact.plugins.base.modification_warnings`) that the report repeats.
* An inactive muscle (A = 0) has dF_mod = 0: "We scaled the force modification to muscle
  activation A in order to eliminate the history effect when the muscle is destimulated".
"""

from __future__ import annotations

import numpy as np

from histact.muscle.depression import DEFAULT_ACTIVATION_THRESHOLD, active_cumsum
from histact.muscle_table import MuscleTable
from histact.plugins.base import (
    BALANCE,
    INTEGRATION,
    WORK_FORCE,
    WORK_LENGTH,
    HistoryPlugin,
    HistoryResult,
    Parameter,
    ParameterValues,
    correct_activation,
    modification_warnings,
    register,
    work_increments,
    work_power,
)

VERSION = "1.0"
CITATION = (
    "Kosterina N, Wang R, Eriksson A, Gutierrez-Farewik EM (2013) Force enhancement and force "
    "depression in a modified muscle model used for muscle activation prediction. "
    "J Electromyogr Kinesiol 23:759-765. doi:10.1016/j.jelekin.2013.02.008 (Eqs. 2-7)"
)
WORK_CONVENTION = (
    "W = sum of F*dl/dt*dt over the work window (work_window: from the first frame by "
    "default) (J); > 0: net work done on the muscle (net lengthening)"
)

K_HIST = Parameter(
    "K_hist",
    float,
    10.0,
    "1/m",
    "history coefficient of Eq. 4, dF_mod = K_hist*W*A (paper: 10 1/m for all muscles)",
    minimum=0.0,
    per_muscle=True,
)

WORK_WINDOWS = ("cumulative", "active", "moving")
WORK_WINDOW = Parameter(
    "work_window",
    str,
    "cumulative",
    "",
    "which work W remembers: 'cumulative' from the trial's first frame (the paper's), "
    "'active' restarted whenever A <= activation_threshold (W_net of McGowan et al. 2010), "
    "'moving' the "
    "last work_window_s seconds",
    choices=WORK_WINDOWS,
)
WORK_WINDOW_S = Parameter(
    "work_window_s",
    float,
    1.0,
    "s",
    "length of the moving work window (work_window=moving only)",
    minimum=1e-6,
)
ACTIVATION_THRESHOLD = Parameter(
    "activation_threshold",
    float,
    DEFAULT_ACTIVATION_THRESHOLD,
    "1",
    "the muscle is inactive while A <= activation_threshold (work_window=active only)",
    minimum=0.0,
    maximum=1.0,
)

PARAMETERS = (
    K_HIST,
    BALANCE,
    WORK_LENGTH,
    WORK_FORCE,
    INTEGRATION,
    WORK_WINDOW,
    WORK_WINDOW_S,
    ACTIVATION_THRESHOLD,
)


def running_work(table: MuscleTable, params: ParameterValues) -> np.ndarray:
    """Eq. (6): W(t_k) for every frame and muscle (J, > 0 = net work done on the muscle),
    over the work window of ``params["work_window"]`` (module docstring)."""
    power = work_power(table, params)
    increments = work_increments(table.time, power, params["integration"])
    window = params["work_window"]
    if window == "active":
        return active_cumsum(increments, table.activation > params["activation_threshold"])
    cumulative = np.cumsum(increments, axis=0)
    if window == "cumulative":
        return cumulative
    # moving: W(t_k) = C(t_k) − C(t_j), t_j the last frame at or before t_k − L.
    time = np.asarray(table.time, dtype=float)
    # (1 ns slack: a frame exactly L earlier is outside despite rounding of t_k − L)
    earlier = np.searchsorted(time, time - params["work_window_s"] + 1e-9, side="right") - 1
    base = np.where(earlier[:, None] >= 0, cumulative[np.maximum(earlier, 0)], 0.0)
    return cumulative - base


def run(table: MuscleTable, params: ParameterValues) -> HistoryResult:
    """Eqs. (4)–(7) on a whole trial; see the module docstring for every choice."""
    work = running_work(table, params)
    k_hist = params.per_muscle("K_hist", table.muscles)
    dF_mod = k_hist[None, :] * work * table.activation  # Eq. (4)
    correction = correct_activation(table, dF_mod, params["c"])  # Eqs. (3), (5), (7)
    return HistoryResult(
        plugin=PLUGIN.name,
        version=VERSION,
        time=table.time,
        muscles=table.muscles,
        activation_mod=correction.activation_mod,
        dF_mod=dF_mod,
        work=work,
        force_total=correction.force_total,
        clip_fraction=correction.clip_fraction(table.muscles),
        params=params.as_dict(),
        work_convention=WORK_CONVENTION,
        warnings=modification_warnings(table, dF_mod),
    )


PLUGIN = register(
    HistoryPlugin(
        name="kosterina2013",
        version=VERSION,
        citation=CITATION,
        summary=(
            "force enhancement/depression dF_mod = K_hist*W*A from the running work W, "
            "absorbed by the activation A_mod = A - c*dF_mod/(cos(alpha)*F_lv)"
        ),
        parameters=PARAMETERS,
        function=run,
    )
)
