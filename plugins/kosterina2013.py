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
* W accumulates over the whole trial from its first frame, enhancement and depression alike:
  "the same function for FE and FD have been incorporated here" and "the hypothesis that
  shortening following stretch eliminates initial FE was neglected".
* An inactive muscle (A = 0) has dF_mod = 0: "We scaled the force modification to muscle
  activation A in order to eliminate the history effect when the muscle is destimulated".
"""

from __future__ import annotations

import numpy as np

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
    "W = cumulative sum of F*dl/dt*dt from the first frame (J); > 0: net work done on the "
    "muscle (net lengthening)"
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

PARAMETERS = (K_HIST, BALANCE, WORK_LENGTH, WORK_FORCE, INTEGRATION)


def running_work(table: MuscleTable, params: ParameterValues) -> np.ndarray:
    """Eq. (6): W(t_k) for every frame and muscle (J, > 0 = net work done on the muscle)."""
    power = work_power(table, params)
    return np.cumsum(work_increments(table.time, power, params["integration"]), axis=0)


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
